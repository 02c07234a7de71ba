//! End-to-end tests of `saccade run --record` and `saccade inspect`.

mod common;
use common::saccade;

use saccade::recording::inspect;
use std::path::{Path, PathBuf};
use std::process::Command;

fn temp(name: &str) -> PathBuf {
    common::scratch("recording", name)
}

fn record(path: &Path, extra: &[&str]) {
    let mut args = vec!["run", "--budget", "60", "--quiet", "--record"];
    args.push(path.to_str().unwrap());
    args.extend_from_slice(extra);
    let out = saccade(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn count(inv: &saccade::recording::Inventory, topic: &str) -> u64 {
    inv.channels
        .iter()
        .find(|c| c.topic == topic)
        .map_or(0, |c| c.messages)
}

#[test]
fn the_same_run_records_the_same_bytes_and_inspect_counts_them() {
    let (a, b) = (temp("a.mcap"), temp("b.mcap"));
    record(&a, &[]);
    record(&b, &[]);
    let bytes = std::fs::read(&a).unwrap();
    assert!(bytes == std::fs::read(&b).unwrap(), "two recordings differ");
    let inv = inspect(&bytes).unwrap();
    assert!(inv.complete, "{:?}", inv.stopped);
    assert!(inv.is_saccade_recording());
    // 60 gazes: stage 0 (64 capped to 60) is the only stage.
    let stages = count(&inv, "/saccade/stage");
    assert!(stages >= 1);
    assert_eq!(count(&inv, "/saccade/particles"), stages);
    assert_eq!(count(&inv, "/search/image"), 60);
    assert_eq!(count(&inv, "/search/annotations"), 60);
    assert!(count(&inv, "/wide/image") >= 1);
    assert_eq!(inv.stated_messages, Some(inv.messages));
    // Every chunk holds messages: the schemas and channels come with the
    // first messages of their kind, not in a chunk of their own.
    let (empty, chunks) = common::chunks_without_messages(&bytes);
    assert!(
        empty == 0 && chunks >= 2,
        "{empty} of {chunks} chunks hold no message"
    );
    let run = &inv.metadata["saccade.run"];
    assert_eq!(run["method"], "ppm-ps");
    assert_eq!(run["budget"], "60");
    assert!(run["scene"].contains("paper-outdoor"));
}

#[test]
fn hits_only_keeps_fewer_search_frames() {
    let path = temp("hits.mcap");
    record(&path, &["--record-images", "hits"]);
    let inv = inspect(&std::fs::read(&path).unwrap()).unwrap();
    let frames = count(&inv, "/search/image");
    assert!(frames > 0 && frames < 60, "{frames} frames kept");
    assert_eq!(inv.metadata["saccade.run"]["images"], "hits");
}

#[test]
fn a_recording_cut_anywhere_reads_up_to_the_cut() {
    let path = temp("cut.mcap");
    record(&path, &[]);
    let bytes = std::fs::read(&path).unwrap();
    let whole = inspect(&bytes).unwrap().messages;
    let mut last = 0;
    for pct in 0..100 {
        let cut = 8 + (bytes.len() - 8) * pct / 100;
        let inv = inspect(&bytes[..cut]).unwrap();
        assert!(
            !inv.complete,
            "cut at {cut} of {} reads as complete",
            bytes.len()
        );
        assert!(
            !inv.damaged,
            "a cut at {cut} reads as damage: {:?}",
            inv.stopped
        );
        assert!(inv.stopped.is_some());
        assert!(inv.messages >= last, "fewer messages after a later cut");
        assert!(inv.messages <= whole);
        last = inv.messages;
    }
    // Stages are closed chunk by chunk: the last percent keeps most messages.
    assert!(
        last * 10 >= whole * 8,
        "{last} of {whole} survive a 1 % cut"
    );
}

#[test]
fn inspect_rejects_what_is_not_mcap() {
    let out = saccade(&["inspect", "Cargo.toml"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not an MCAP file"), "{err}");
    let out = saccade(&["inspect", "no/such/file.mcap"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read it"));
    let out = saccade(&["run", "--record-images", "hits"]);
    assert_eq!(out.status.code(), Some(2), "--record-images needs --record");
    let out = saccade(&["run", "--budget", "10", "--record", "/no/such/dir/x.mcap"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot create it"));
}

#[test]
fn an_interrupted_run_finishes_its_recording() {
    let path = temp("interrupted.mcap");
    let child = Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(["run", "--budget", "4000", "--quiet", "--record"])
        .arg(&path)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the first stage to be written, then interrupt.
    let start = std::time::Instant::now();
    while std::fs::metadata(&path).map_or(0, |m| m.len()) < 6_000_000 {
        assert!(start.elapsed().as_secs() < 60, "the run wrote nothing");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // SAFETY: sends SIGINT to our own child process.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("interrupted"), "{err}");
    let inv = inspect(&std::fs::read(&path).unwrap()).unwrap();
    assert!(inv.complete, "{:?}", inv.stopped);
    assert!(count(&inv, "/search/image") < 4000);
}

#[test]
fn a_run_killed_at_any_moment_keeps_every_finished_stage() {
    // SIGKILL while the first, a middle and a late stage are written: the
    // file is cut, not damaged, `inspect` says so with exit 0, and a
    // replay verifies every stage that was finished. (A stage's images
    // come before its decisions; the first stage, 64 frames and a
    // panorama, is about 12 MB.)
    for (k, bytes) in [2_000_000u64, 15_000_000, 30_000_000]
        .into_iter()
        .enumerate()
    {
        let path = temp(&format!("killed-{k}.mcap"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_saccade"))
            .args(["run", "--budget", "4000", "--quiet", "--record"])
            .arg(&path)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let start = std::time::Instant::now();
        while std::fs::metadata(&path).map_or(0, |m| m.len()) < bytes {
            assert!(start.elapsed().as_secs() < 60, "the run wrote nothing");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        let file = std::fs::read(&path).unwrap();
        let inv = inspect(&file).unwrap();
        assert!(!inv.complete && !inv.damaged, "{:?}", inv.stopped);
        let out = saccade(&["inspect", path.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stages = saccade::recording::load::Recording::read(&file)
            .unwrap()
            .complete_stages();
        let out = saccade(&[
            "replay",
            path.to_str().unwrap(),
            "--verify",
            "--quiet",
            "--json",
        ]);
        if stages == 0 {
            // Killed before the first stage was written: nothing to replay.
            assert_eq!(k, 0, "{bytes} bytes hold no finished stage");
            assert_eq!(out.status.code(), Some(2));
            assert!(String::from_utf8_lossy(&out.stderr).contains("no complete stage"));
            continue;
        }
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(r["verified_stages"], stages, "{r}");
    }
}

#[test]
fn a_replay_from_detections_reads_the_decisions_and_leaves_the_image_chunks_out() {
    use saccade::recording::lean::without_chunks_of;
    use saccade::recording::load::Recording;
    use saccade::recording::records::topic;
    let path = temp("lean.mcap");
    record(&path, &[]);
    let bytes = std::fs::read(&path).unwrap();
    // Images and decisions are in chunks of their own: the images' go.
    let lean = without_chunks_of(&bytes, &topic::IMAGES).expect("image chunks to leave out");
    assert!(
        lean.len() * 4 < bytes.len(),
        "{} of {} bytes",
        lean.len(),
        bytes.len()
    );
    let inv = inspect(&lean).unwrap();
    // The statistics record still counts the messages left out.
    assert!(
        inv.stopped
            .as_deref()
            .is_some_and(|s| s.contains("statistics")),
        "{:?}",
        inv.stopped
    );
    for t in topic::IMAGES {
        assert_eq!(count(&inv, t), 0, "{t}");
    }
    assert_eq!(
        count(&inv, topic::DETECTIONS),
        count(&inspect(&bytes).unwrap(), topic::DETECTIONS)
    );
    // The decisions read from it are those of the whole file, byte for byte.
    let (whole, part) = (
        Recording::read(&bytes).unwrap(),
        Recording::read_with(&bytes, false).unwrap(),
    );
    assert_eq!(whole.complete_stages(), part.complete_stages());
    for (s, stage) in &whole.stages {
        let other = &part.stages[s];
        assert_eq!(stage.particles, other.particles);
        assert_eq!(stage.detections, other.detections);
        assert_eq!(stage.targets, other.targets);
    }
    assert_eq!(whole.segmentations, part.segmentations);
    assert!(part.search_pixels.is_empty());
    // A cut file has no summary to say what is where: nothing is left out.
    assert!(without_chunks_of(&bytes[..bytes.len() - 100], &topic::IMAGES).is_none());
    // A summary that points outside the file is not followed.
    let mut lying = bytes.clone();
    let footer = lying.len() - 8 - 20;
    lying[footer..footer + 8].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(without_chunks_of(&lying, &topic::IMAGES).is_none());
    // A cut file still reads without its pixels, as far as it goes.
    let cut = Recording::read_with(&bytes[..bytes.len() * 2 / 3], false).unwrap();
    assert!(!cut.complete && cut.complete_stages() <= whole.complete_stages());
}

/// `saccade` with `args`, its files limited to `bytes`, as a disk that
/// fills there.
fn with_file_limit(args: &[&str], bytes: u64) -> std::process::Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_saccade"));
    cmd.args(args);
    common::limit(&mut cmd, libc::RLIMIT_FSIZE, bytes);
    cmd.output().expect("the saccade binary runs")
}

#[test]
fn a_continuous_run_whose_disk_fills_ends_naming_the_file_and_its_stages_replay() {
    let path = temp("full-disk.mcap");
    let file = path.to_str().unwrap();
    // A continuous run ends only on a signal, or when its recording fails.
    let out = with_file_limit(
        &["run", "--continuous", "--quiet", "--record", file],
        24 << 20,
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].starts_with(&format!("error: cannot write {file}: ")),
        "{err}"
    );
    assert!(lines[0].contains("File too large"), "{err}");
    assert!(
        lines[0].contains("the recording replays every stage before it"),
        "{err}"
    );
    // The file is cut where the disk filled, and every stage before that
    // replays and verifies.
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() as u64 <= 24 << 20);
    let inv = inspect(&bytes).unwrap();
    assert!(
        !inv.complete && !inv.damaged && !inv.is_corrupt(),
        "{inv:?}"
    );
    let verify = saccade(&["replay", file, "--from", "detect", "--verify", "--quiet"]);
    let said = String::from_utf8_lossy(&verify.stderr);
    assert!(verify.status.success(), "{said}");
    let report = String::from_utf8_lossy(&verify.stdout);
    assert!(report.contains("the file is cut"), "{report}");
    assert!(
        report.contains("match the recording bit for bit"),
        "{report}"
    );
}
