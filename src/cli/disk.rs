//! What a recording costs the disk, said while there is time to act: a
//! continuous run with every search frame writes tens of MB a second, and
//! a disk that fills ends the run. Once the run has covered
//! [`MEASURED_AFTER_S`] of rig time, `run --record` measures the file's
//! rate and says how long the disk's free space lasts at it.

use std::path::{Path, PathBuf};

/// Rig seconds after which the rate is measured: long enough that the
/// first stage's panorama and schemas weigh little in it.
pub const MEASURED_AFTER_S: f64 = 10.0;

/// The note, once said.
pub struct RateNote {
    path: PathBuf,
    said: bool,
}

impl RateNote {
    pub fn new(path: &Path) -> RateNote {
        RateNote {
            path: path.to_path_buf(),
            said: false,
        }
    }

    /// After a stage that ended at `rig_time_s`: says the rate once it is
    /// measured, where the file and its disk can be asked.
    pub fn after(&mut self, rig_time_s: f64) {
        if self.said || rig_time_s < MEASURED_AFTER_S {
            return;
        }
        self.said = true;
        let bytes = crate::recording::segments::set_bytes(&self.path);
        if bytes == 0 {
            return;
        }
        let free = free_bytes(&self.path);
        eprintln!("{}", describe(&self.path, bytes as f64 / rig_time_s, free));
    }
}

/// `note: recording P at R MB a second of rig time; the disk has F GB
/// free, about M minutes of it`.
pub fn describe(path: &Path, bytes_per_s: f64, free: Option<u64>) -> String {
    let rate = format!(
        "note: recording {} at {:.1} MB a second of rig time",
        path.display(),
        bytes_per_s / 1e6
    );
    match free {
        Some(free) if bytes_per_s > 0.0 => format!(
            "{rate}; the disk has {:.1} GB free, about {:.0} minutes of rig time",
            free as f64 / 1e9,
            free as f64 / bytes_per_s / 60.0
        ),
        _ => rate,
    }
}

/// What a continuous recording says as it begins: what it keeps, how it
/// is split, and the disk's free space (its rate follows once measured,
/// [`RateNote`]).
pub fn at_start(
    path: &Path,
    images: crate::recording::ImageMode,
    limits: &crate::recording::segments::SegmentLimits,
) -> String {
    let images = match images {
        crate::recording::ImageMode::All => "every search frame",
        crate::recording::ImageMode::Hits => "the search frames with a detection",
        crate::recording::ImageMode::None => "no search frame",
    };
    let size = match limits.bytes {
        0 => "no size limit".to_string(),
        b => format!("{:.0} MB", b as f64 / 1e6),
    };
    let time = match limits.rig.0 {
        0 => "no time limit".to_string(),
        ns => format!("{:.0} s of rig time", ns as f64 * 1e-9),
    };
    let free = free_bytes(path).map_or(String::new(), |f| {
        format!("; the disk has {:.1} GB free", f as f64 / 1e9)
    });
    format!(
        "note: recording {} with {images} (--record-images), in segments of {size} or {time} \
         (--max-segment-size, --max-segment-duration){free}; the rate follows after {:.0} s of \
         rig time",
        path.display(),
        MEASURED_AFTER_S
    )
}

/// The bytes free to this user on the file system that holds `path`.
fn free_bytes(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    // SAFETY: `c` is a NUL-terminated path; `stat` is written by the call
    // and read only when it succeeds.
    let stat = unsafe {
        let mut stat: libc::statvfs = std::mem::zeroed();
        (libc::statvfs(c.as_ptr(), &mut stat) == 0).then_some(stat)
    }?;
    Some((stat.f_bavail as u64).saturating_mul(stat.f_frsize as u64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_note_says_the_rate_and_how_long_the_free_space_lasts() {
        let p = Path::new("run.mcap");
        // 34 MB a second with 122.4 GB free: 60 minutes.
        let line = describe(p, 34e6, Some(122_400_000_000));
        assert_eq!(
            line,
            "note: recording run.mcap at 34.0 MB a second of rig time; the disk has 122.4 GB \
             free, about 60 minutes of rig time"
        );
        assert!(!describe(p, 34e6, None).contains("free"));
    }

    #[test]
    fn free_space_is_read_from_the_disk_that_holds_the_file() {
        assert!(free_bytes(&std::env::temp_dir()).is_some_and(|b| b > 0));
        assert_eq!(free_bytes(Path::new("/no/such/folder/x.mcap")), None);
    }
}
