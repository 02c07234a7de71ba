//! Recordings as long as the rig runs (`docs/recording.md#segments`): a
//! recording closes its file once it reaches a size or a span of rig time
//! and goes on in the next, as rosbag2's `--max-bag-size` and
//! `--max-bag-duration` split a bag. Each segment is a whole MCAP file
//! with the run's metadata; every one after the first starts with a
//! [`Keyframe`](super::keyframe::Keyframe), so it inspects, replays and
//! verifies alone, and a reader holds one segment at a time however long
//! the run.
//!
//! The first segment is the file named; the n-th after it is numbered
//! beside it: `run.mcap`, `run.0001.mcap`, `run.0002.mcap`, ….

use saccade_components::RigDuration;
use std::path::{Path, PathBuf};

/// When a segment is closed and the next begun: after the stage that
/// takes it to `bytes` or to `rig` time since its first stage (zero: no
/// limit).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SegmentLimits {
    pub bytes: u64,
    pub rig: RigDuration,
}

/// The default size of a segment: 512 MiB, which a replay holds in
/// memory at once (`docs/recording.md#segments`).
pub const DEFAULT_SEGMENT_BYTES: u64 = 512 << 20;
/// The default rig time of a segment: 10 minutes.
pub const DEFAULT_SEGMENT_S: u64 = 600;

impl Default for SegmentLimits {
    fn default() -> SegmentLimits {
        SegmentLimits {
            bytes: DEFAULT_SEGMENT_BYTES,
            rig: RigDuration(DEFAULT_SEGMENT_S * 1_000_000_000),
        }
    }
}

impl SegmentLimits {
    /// Whether a segment of `bytes` that began `rig` ago is full.
    pub fn reached(&self, bytes: u64, rig: RigDuration) -> bool {
        (self.bytes > 0 && bytes >= self.bytes) || (self.rig.0 > 0 && rig >= self.rig)
    }
}

/// The file of segment `index` of the set whose first file is `first`.
pub fn segment_path(first: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = first
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    first.with_file_name(format!("{stem}.{index:04}{ext}"))
}

/// The files of the set that `path` names, in segment order: the first
/// file and the segments numbered beside it (which it is alone when it has
/// none), or a folder's, which must hold one set.
pub fn set_files(path: &Path) -> Result<Vec<PathBuf>, String> {
    if !path.is_dir() {
        return Ok(beside(path));
    }
    let entries = std::fs::read_dir(path).map_err(|e| format!("cannot list it: {e}"))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap") && p.is_file())
        .collect();
    files.sort();
    let firsts: Vec<&PathBuf> = files.iter().filter(|p| number_of(p).is_none()).collect();
    let first = match firsts.as_slice() {
        [] if files.is_empty() => return Err("it is a folder with no .mcap file in it".into()),
        [] => {
            return Err(format!(
                "it is a folder of {} segments without the first file of their set (the one \
                 with no number)",
                files.len()
            ));
        }
        [one] => (*one).clone(),
        many => {
            let names: Vec<String> = many
                .iter()
                .take(3)
                .map(|p| {
                    p.file_name()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .into_owned()
                })
                .collect();
            return Err(format!(
                "it is a folder of {} recordings ({}{}): name one's first file",
                many.len(),
                names.join(", "),
                if many.len() > 3 { ", …" } else { "" }
            ));
        }
    };
    let set = beside(&first);
    if let Some(stray) = files.iter().find(|f| !set.contains(f)) {
        return Err(format!(
            "it holds {}, which is not a segment of {}'s set (a segment before it is missing, or \
             it belongs to another run)",
            stray.display(),
            first.display()
        ));
    }
    Ok(set)
}

/// The first file and the segments numbered beside it, up to the first
/// number missing.
fn beside(first: &Path) -> Vec<PathBuf> {
    let mut files = vec![first.to_path_buf()];
    for index in 1.. {
        let next = segment_path(first, index);
        if !next.is_file() {
            break;
        }
        files.push(next);
    }
    files
}

/// The segment number in a file's name (`run.0003.mcap`: 3), if it has one.
fn number_of(path: &Path) -> Option<u32> {
    let stem = path.file_stem()?.to_str()?;
    let (_, number) = stem.rsplit_once('.')?;
    (number.len() >= 4 && number.bytes().all(|b| b.is_ascii_digit()))
        .then(|| number.parse().ok())
        .flatten()
}

/// The bytes the set's files hold so far.
pub fn set_bytes(first: &Path) -> u64 {
    (0..)
        .map_while(|i| std::fs::metadata(segment_path(first, i)).ok())
        .map(|m| m.len())
        .sum()
}

/// A size in bytes as given on the command line: `512MiB`, `2GB`,
/// `1000000`, `0` (no limit).
pub fn parse_size(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let digits = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (number, unit) = t.split_at(digits);
    let n: u64 = number.parse().map_err(|_| {
        format!(
            "`{}` is not a size (e.g. 512MiB, 2GB, 0 for none)",
            saccade_components::limits::echo(s)
        )
    })?;
    let scale: u64 = match unit.trim() {
        "" | "B" => 1,
        "kB" | "KB" => 1_000,
        "MB" => 1_000_000,
        "GB" => 1_000_000_000,
        "KiB" => 1 << 10,
        "MiB" => 1 << 20,
        "GiB" => 1 << 30,
        other => {
            return Err(format!(
                "`{}`: unknown unit `{}` (B, kB, MB, GB, KiB, MiB, GiB)",
                saccade_components::limits::echo(s),
                saccade_components::limits::echo(other)
            ));
        }
    };
    n.checked_mul(scale).ok_or_else(|| {
        format!(
            "`{}` is more bytes than a disk holds",
            saccade_components::limits::echo(s)
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_numbered_beside_the_first_file() {
        let first = Path::new("/data/run.mcap");
        assert_eq!(segment_path(first, 0), first);
        assert_eq!(segment_path(first, 1), Path::new("/data/run.0001.mcap"));
        assert_eq!(
            segment_path(first, 12345),
            Path::new("/data/run.12345.mcap")
        );
        assert_eq!(segment_path(Path::new("r"), 2), Path::new("r.0002"));
    }

    #[test]
    fn a_segment_is_full_at_either_limit_and_zero_is_none() {
        let l = SegmentLimits {
            bytes: 100,
            rig: RigDuration(50),
        };
        assert!(!l.reached(99, RigDuration(49)));
        assert!(l.reached(100, RigDuration(0)));
        assert!(l.reached(0, RigDuration(50)));
        let none = SegmentLimits {
            bytes: 0,
            rig: RigDuration(0),
        };
        assert!(!none.reached(u64::MAX, RigDuration(u64::MAX)));
    }

    #[test]
    fn sizes_read_with_their_units() {
        assert_eq!(parse_size("512MiB").unwrap(), 512 << 20);
        assert_eq!(parse_size("2GB").unwrap(), 2_000_000_000);
        assert_eq!(parse_size("1000").unwrap(), 1000);
        assert_eq!(parse_size("0").unwrap(), 0);
        assert!(parse_size("12XB").unwrap_err().contains("unknown unit"));
        assert!(parse_size("MB").is_err());
        assert!(parse_size("99999999999999999999GB").is_err());
        assert!(parse_size("18446744073709551615GiB").is_err());
    }

    #[test]
    fn a_set_is_the_first_file_and_its_numbered_segments_or_a_folder() {
        let dir = std::env::temp_dir().join(format!("saccade-set-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let first = dir.join("run.mcap");
        for i in [0, 1, 2, 4] {
            std::fs::write(segment_path(&first, i), b"x").unwrap();
        }
        // Segment 3 is missing: the set read from the first file stops
        // there, and the folder's segment 4 belongs to none.
        assert_eq!(set_files(&first).unwrap().len(), 3);
        assert_eq!(set_bytes(&first), 3);
        let e = set_files(&dir).unwrap_err();
        assert!(e.contains("run.0004.mcap") && e.contains("missing"), "{e}");
        std::fs::write(segment_path(&first, 3), b"x").unwrap();
        let set = set_files(&dir).unwrap();
        assert_eq!(set.len(), 5);
        assert_eq!(set[0], first);
        assert_eq!(set[4], segment_path(&first, 4));
        std::fs::write(dir.join("other.mcap"), b"x").unwrap();
        assert!(set_files(&dir).unwrap_err().contains("2 recordings"));
        let empty = dir.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        assert!(set_files(&empty).unwrap_err().contains("no .mcap"));
        assert_eq!(number_of(Path::new("a.0012.mcap")), Some(12));
        assert_eq!(number_of(Path::new("a.12.mcap")), None);
        assert_eq!(number_of(Path::new("a.mcap")), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
