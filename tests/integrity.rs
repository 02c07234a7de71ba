//! Corrupt recordings: bits flipped inside compressed chunks with every
//! CRC kept, as a disk or a copy flips them. `inspect` must call each one
//! corrupt (exit 4), `replay --verify` must neither verify it nor call it
//! drift, and `--skip-corrupt` replays the stages before the corruption.

mod common;
use common::saccade;

use rand::SeedableRng;
use saccade::fuzz::mutate::{chunk_bits, chunk_data};
use saccade::recording::load::Recording;
use saccade::recording::records::topic::IMAGES;
use std::path::{Path, PathBuf};

fn temp(name: &str) -> PathBuf {
    common::scratch("integrity", name)
}

fn record(path: &Path, budget: &str) -> Vec<u8> {
    let out = saccade(&[
        "run",
        "--budget",
        budget,
        "--quiet",
        "--record",
        path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read(path).unwrap()
}

fn text(out: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn a_hundred_and_twenty_mutants_that_keep_their_crcs_are_all_corrupt() {
    let clean_path = temp("clean.mcap");
    let clean = record(&clean_path, "80");
    // The clean file inspects whole and verifies.
    let out = saccade(&["inspect", clean_path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("chunks' CRCs match; data-section CRC matches"));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x0C2C);
    let path = temp("mutant.mcap");
    let (mut placed, n) = (0, 120);
    for case in 0..n {
        let mut bytes = clean.clone();
        let chunk = chunk_bits(&mut rng, &mut bytes).expect("the recording has chunks");
        std::fs::write(&path, &bytes).unwrap();
        let inv = saccade::recording::inspect(&bytes).unwrap();
        assert!(
            inv.is_corrupt(),
            "case {case}: chunk {chunk} flipped, found whole"
        );
        if inv.corrupt.iter().any(|c| c.chunk == chunk) {
            placed += 1;
        }
        let out = saccade(&["inspect", path.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(4), "case {case}: {}", text(&out));
        assert!(
            text(&out).contains("corrupt"),
            "case {case}: {}",
            text(&out)
        );
        for from in ["acquire", "detect"] {
            let out = saccade(&[
                "replay",
                path.to_str().unwrap(),
                "--verify",
                "--quiet",
                "--from",
                from,
            ]);
            let said = text(&out);
            assert_eq!(
                out.status.code(),
                Some(4),
                "case {case}, --from {from}: {said}"
            );
            assert!(!said.contains("drift"), "case {case}: {said}");
            assert!(!said.contains("match the recording"), "case {case}: {said}");
        }
    }
    // Every flip inside a chunk's compressed records is caught by that
    // chunk's own CRC (or its decompression), not only by the data
    // section's.
    assert_eq!(placed, n, "{placed} of {n} mutants placed in their chunk");
}

/// (stage, log time of its stage row) of a clean recording.
fn stage_ends(bytes: &[u8]) -> Vec<(u32, u64)> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "/saccade/stage")
        .map(|m| {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            (v["stage"].as_u64().unwrap() as u32, m.log_time)
        })
        .collect()
}

#[test]
fn each_corrupt_chunk_is_placed_in_its_stage_and_skip_corrupt_replays_the_stages_before() {
    let clean_path = temp("stages.mcap");
    let clean = record(&clean_path, "200");
    let ends = stage_ends(&clean);
    assert!(ends.len() >= 4, "{ends:?}");
    let summary = mcap::Summary::read(&clean).unwrap().unwrap();
    let path = temp("stages-mutant.mcap");
    let chunks = chunk_data(&clean);
    assert_eq!(chunks.len(), summary.chunk_indexes.len());
    for (k, from, to) in chunks {
        // The stage the chunk's messages end in, by the clean file.
        let end = summary.chunk_indexes[k].message_end_time;
        let stage = ends.iter().find(|(_, t)| *t >= end).map(|(s, _)| *s);
        let mut bytes = clean.clone();
        bytes[(from + to) / 2] ^= 0x04;
        // Whether it held images alone, by the clean file's index.
        let topics: Vec<&str> = summary.chunk_indexes[k]
            .message_index_offsets
            .keys()
            .map(|id| summary.channels[id].topic.as_str())
            .collect();
        let images_only = topics.iter().all(|t| IMAGES.contains(t));
        for pixels in [false, true] {
            let r = Recording::read_with(&bytes, pixels).unwrap();
            let got: Vec<_> = r.corrupt.iter().map(|c| (c.chunk, c.stage)).collect();
            assert_eq!(got, [(k, stage)], "chunk {k}, pixels {pixels}");
            assert_eq!(
                r.corrupt[0].images_only, images_only,
                "chunk {k}: {topics:?}"
            );
        }
        if stage != Some(2) {
            continue;
        }
        std::fs::write(&path, &bytes).unwrap();
        let file = path.to_str().unwrap();
        // Refused without --skip-corrupt, naming the stage and the flag.
        let out = saccade(&["replay", file, "--from", "detect", "--quiet"]);
        assert_eq!(out.status.code(), Some(4), "{}", text(&out));
        assert!(text(&out).contains("stage 2") && text(&out).contains("--skip-corrupt"));
        // With it, the stages before replay and say what is skipped; from
        // the recorded detections, a chunk of images alone skips nothing.
        for from in ["acquire", "detect"] {
            let out = saccade(&["replay", file, "--from", from, "--skip-corrupt", "--json"]);
            assert!(out.status.success(), "{}", text(&out));
            let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            if from == "detect" && images_only {
                assert_eq!(report["stages"], ends.len(), "{report}");
                assert!(
                    text(&out).contains("reads none of its corrupt chunks"),
                    "{}",
                    text(&out)
                );
            } else {
                assert_eq!(report["stages"], 2, "{from}: {report}");
                assert!(
                    text(&out).contains("skipping stages 2 to"),
                    "{}",
                    text(&out)
                );
            }
        }
        // --verify verifies them, and still exits 4.
        let out = saccade(&["replay", file, "--skip-corrupt", "--verify", "--quiet"]);
        assert_eq!(out.status.code(), Some(4), "{}", text(&out));
        assert!(
            text(&out).contains("the 2 stages before it verified"),
            "{}",
            text(&out)
        );
    }
}

#[test]
fn bytes_changed_outside_every_chunk_are_corrupt_and_never_verified() {
    let clean_path = temp("outside.mcap");
    let mut bytes = record(&clean_path, "80");
    // The recorded stage size, in the run's metadata (a record of its
    // own, outside every chunk): one digit changed, the file still well
    // formed, and every stage's decisions now differ from the replay's.
    let field = br#""stage_size":40"#;
    let at = bytes
        .windows(field.len())
        .position(|w| w == field)
        .expect("the stage size is in the metadata");
    bytes[at + field.len() - 1] = b'1';
    let path = temp("outside-mutant.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let file = path.to_str().unwrap();
    let out = saccade(&["inspect", file]);
    assert_eq!(out.status.code(), Some(4), "{}", text(&out));
    assert!(
        text(&out).contains("data-section CRC DIFFERS"),
        "{}",
        text(&out)
    );
    // No stage can be blamed: refused, and with --skip-corrupt replayed
    // but never called verified.
    for from in ["acquire", "detect"] {
        let out = saccade(&["replay", file, "--from", from, "--verify", "--quiet"]);
        assert_eq!(out.status.code(), Some(4), "{}", text(&out));
        let out = saccade(&[
            "replay",
            file,
            "--from",
            from,
            "--verify",
            "--skip-corrupt",
            "--quiet",
        ]);
        assert_eq!(out.status.code(), Some(4), "{}", text(&out));
        assert!(
            text(&out).contains("the file is not verified"),
            "{}",
            text(&out)
        );
        assert!(!text(&out).contains("drift"), "{}", text(&out));
    }
    let out = saccade(&[
        "replay",
        file,
        "--from",
        "detect",
        "--skip-corrupt",
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", text(&out));
}
