//! Segmented recordings: a run recorded in segments makes the same
//! decisions as one recorded whole, every segment inspects, replays and
//! verifies alone from its keyframe, the set verifies as one run (each
//! keyframe the state the segment before it ended in), and a set out of
//! order, a forged keyframe or a disk that fills in a later segment are
//! told apart.

mod common;
use common::saccade;

use saccade::recording::keyframe::{KEYFRAME, Keyframe};
use saccade::recording::load::Recording;
use saccade::recording::segments::segment_path;
use std::path::{Path, PathBuf};
use std::process::Output;

fn temp(name: &str) -> PathBuf {
    common::scratch("segments", name)
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `run --budget 800` recorded into `first`, closing a segment every rig
/// second (about 3 s of rig time: three or four segments).
fn record_split(first: &Path) -> Vec<PathBuf> {
    let out = saccade(&[
        "run",
        "--budget",
        "800",
        "--quiet",
        "--record",
        s(first),
        "--max-segment-duration",
        "1",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    saccade::recording::segments::set_files(first).unwrap()
}

fn read(path: &Path) -> Recording {
    Recording::read(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn a_run_in_segments_decides_as_one_file_and_each_segment_verifies_alone() {
    let dir = temp("split");
    std::fs::create_dir_all(&dir).unwrap();
    let first = dir.join("r.mcap");
    let files = record_split(&first);
    assert!(files.len() >= 3, "{files:?}");
    let whole = temp("whole.mcap");
    let out = saccade(&["run", "--budget", "800", "--quiet", "--record", s(&whole)]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        !segment_path(&whole, 1).exists(),
        "the default keeps a short run whole"
    );
    // The segments hold the whole file's stages, each once, with the same
    // decisions, one after another.
    let whole = read(&whole);
    let mut next = 0;
    for (i, f) in files.iter().enumerate() {
        let r = read(f);
        assert!(r.complete, "{f:?}");
        assert_eq!(r.segment.as_ref().map_or(0, |s| s.index), i as u32);
        assert_eq!(r.first_stage(), next, "{f:?}");
        for stage in next..next + r.complete_stages() {
            let (a, b) = (&r.stages[&stage], &whole.stages[&stage]);
            assert_eq!(a.particles, b.particles, "stage {stage}");
            assert_eq!(a.mirror, b.mirror, "stage {stage}");
            assert_eq!(a.targets, b.targets, "stage {stage}");
            assert_eq!(a.stage, b.stage, "stage {stage}");
        }
        next += r.complete_stages();
        // A later segment holds the panorama its first stage searches with.
        if i > 0 {
            assert!(
                !r.panoramas.is_empty() && !r.segmentations.is_empty(),
                "{f:?}"
            );
        }
    }
    assert_eq!(next, whole.complete_stages());
    // Each segment alone: it inspects complete and verifies both ways.
    for f in &files {
        says(&saccade(&["inspect", "--one", s(f)]), 0, "complete");
        says(&verify(f), 0, "match the recording bit for bit");
        let out = saccade(&["replay", s(f), "--from", "acquire", "--verify", "--quiet"]);
        says(&out, 0, "match the recording bit for bit");
    }
    // The set, named by its first file or its folder.
    for named in [&first, &dir] {
        let out = verify(named);
        says(&out, 0, &format!("{} segments replayed", files.len()));
        says(
            &out,
            0,
            "each keyframe is the state the segment before it ended in",
        );
        let out = saccade(&["inspect", s(named)]);
        says(&out, 0, &format!("{} segments", files.len()));
    }
    let out = saccade(&["replay", s(&first), "--until", "3"]);
    says(&out, 2, "name the segment's file");
}

#[test]
fn a_segment_out_of_place_a_forged_or_a_corrupt_keyframe_is_refused() {
    let dir = temp("forged");
    std::fs::create_dir_all(&dir).unwrap();
    let first = dir.join("r.mcap");
    let files = record_split(&first);
    // Segments 1 and 2 swapped: each is refused by its place.
    let (a, b) = (segment_path(&first, 1), segment_path(&first, 2));
    let swap = dir.join("swap");
    let exchange = || {
        std::fs::rename(&a, &swap).unwrap();
        std::fs::rename(&b, &a).unwrap();
        std::fs::rename(&swap, &b).unwrap();
    };
    exchange();
    let expected = "where segment 1 was expected";
    says(
        &saccade(&["replay", s(&first), "--from", "detect"]),
        2,
        expected,
    );
    says(&saccade(&["inspect", s(&first)]), 2, expected);
    exchange();
    // Segment 2's keyframe written again with one more target id: the file
    // is whole and its CRCs match, and the set's verification finds it.
    let bytes = std::fs::read(&files[2]).unwrap();
    let forged = with_keyframe(&bytes, |k| k.next_target_id += 1000);
    std::fs::write(&files[2], forged).unwrap();
    let out = verify(&first);
    says(&out, 1, "verification failed at its keyframe");
    says(&out, 1, "next_target_id");
    // Segment 1's keyframe with one bit flipped, its CRC kept: corrupt
    // from the segment's first stage on (exit 4), the chunks still read.
    let mut bytes = std::fs::read(&files[1]).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let at = &summary.attachment_indexes[0];
    bytes[(at.offset + at.length / 2) as usize] ^= 0x10;
    std::fs::write(&files[1], &bytes).unwrap();
    let out = saccade(&["inspect", "--one", s(&files[1])]);
    says(
        &out,
        4,
        "chunks' CRCs match; attachment `saccade.keyframe` CORRUPT",
    );
    says(&verify(&files[1]), 4, "attachment `saccade.keyframe`");
    says(&saccade(&["inspect", s(&first)]), 4, "corrupt");
}

/// A copy of a segment whose keyframe `change` has changed.
fn with_keyframe(bytes: &[u8], change: impl Fn(&mut Keyframe)) -> Vec<u8> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let attachment = mcap::read::attachment(bytes, &summary.attachment_indexes[0]).unwrap();
    assert_eq!(attachment.name, KEYFRAME);
    let mut k = Keyframe::decode(&attachment.data).unwrap();
    change(&mut k);
    saccade::fuzz::keyframe::with_keyframe(bytes, &k)
}

/// Asserts `out` exited with `code` and says `needle`.
fn says(out: &Output, code: i32, needle: &str) {
    let t = text(out);
    assert_eq!(out.status.code(), Some(code), "{t}");
    assert!(t.contains(needle), "{needle:?} not in: {t}");
}

/// `replay PATH --from detect --verify --quiet`.
fn verify(path: &Path) -> Output {
    saccade(&["replay", s(path), "--from", "detect", "--verify", "--quiet"])
}

#[test]
fn a_disk_that_fills_in_a_later_segment_leaves_the_earlier_ones_whole() {
    let dir = temp("full");
    std::fs::create_dir_all(&dir).unwrap();
    let first = dir.join("r.mcap");
    // Segment 0 (about 28 MB) fits under the file-size limit, segment 1
    // (about 39 MB) does not.
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_saccade"));
    cmd.args(["run", "--budget", "800", "--quiet", "--record", s(&first)])
        .args(["--max-segment-duration", "1"]);
    common::limit(&mut cmd, libc::RLIMIT_FSIZE, 33 << 20);
    let out = cmd.output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let t = text(&out);
    let second = segment_path(&first, 1);
    assert!(
        t.contains(&format!("cannot write {}", second.display())),
        "{t}"
    );
    assert_eq!(t.trim().lines().count(), 1, "{t}");
    // The first segment is whole and verifies; the second keeps its
    // complete stages, which replay.
    says(&verify(&first), 0, "match the recording bit for bit");
    says(&saccade(&["inspect", "--one", s(&first)]), 0, "complete");
    let cut = read(&second);
    assert!(!cut.complete && cut.complete_stages() > 0);
    says(&verify(&second), 0, "match the recording bit for bit");
}

#[test]
fn a_keyframe_restored_into_a_fresh_search_is_the_state_it_was_taken_from() {
    use saccade::run::{RunSetup, build_search};
    use saccade::sim::{Knobs, Preset, generate};
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).unwrap();
    let config = saccade_components::search::SearchConfig {
        budget: 400,
        ..Default::default()
    };
    let mut search = build_search(RunSetup::simulated(scene.clone(), config.clone())).unwrap();
    for _ in 0..4 {
        assert!(search.step());
    }
    let ready = saccade_components::RigTime(123);
    let taken = Keyframe::take(search.app.world_mut(), ready);
    assert!(!taken.targets.is_empty() && !taken.regions.is_empty());
    let decoded = Keyframe::decode(&taken.encode()).unwrap();
    assert_eq!(decoded, taken, "the keyframe reads back bit for bit");
    let mut fresh = build_search(RunSetup::simulated(scene, config)).unwrap();
    decoded.restore(fresh.app.world_mut()).unwrap();
    assert_eq!(Keyframe::take(fresh.app.world_mut(), ready), taken);
    // Parts that do not fit together are refused, not restored.
    let mut refused = |change: &dyn Fn(&mut Keyframe), what: &str| {
        let mut bad = taken.clone();
        change(&mut bad);
        let e = bad.restore(fresh.app.world_mut()).unwrap_err();
        assert!(e.contains(what), "{e}");
    };
    refused(
        &|k| {
            k.grid.prior.pop();
        },
        "grid",
    );
    refused(&|k| k.regions[0].cells.push(u32::MAX), "cell");
    assert!(Keyframe::decode(b"not zstd").is_err());
}

#[test]
fn a_continuous_run_stopped_by_a_signal_leaves_a_set_that_verifies() {
    // Continuous: the panorama re-mapped every rig second, targets
    // followed, forgotten and found again across the segments' seams.
    let dir = temp("continuous");
    std::fs::create_dir_all(&dir).unwrap();
    let first = dir.join("c.mcap");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(["run", "--continuous", "--quiet", "--record", s(&first)])
        .args(["--max-segment-duration", "1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Until the fourth segment is begun.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !segment_path(&first, 3).exists() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert!(common::stop(child).success());
    let files = saccade::recording::segments::set_files(&first).unwrap();
    assert!(files.len() >= 4, "{files:?}");
    assert_eq!(
        read(&files[0]).run.images,
        "none",
        "continuous runs keep no search frame"
    );
    let out = saccade(&[
        "replay",
        s(&first),
        "--from",
        "detect",
        "--verify",
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let out = saccade(&[
        "replay",
        s(&files[2]),
        "--from",
        "acquire",
        "--verify",
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", text(&out));
}
