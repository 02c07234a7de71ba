//! The MCAP project's own conformance files (`tests/data/mcap-conformance`,
//! rebuilt byte for byte from their record lists by
//! `scripts/build_conformance.py`): `inspect` finds exactly the messages
//! each file's `.json` lists, and replay refuses every one plainly.

use saccade::recording::inspect;
use saccade::recording::load::Recording;
use std::path::{Path, PathBuf};

fn conformance_files() -> Vec<(PathBuf, PathBuf)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mcap-conformance");
    let mut pairs = Vec::new();
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    for dir in dirs {
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "json"))
            .collect();
        files.sort();
        for json in files {
            pairs.push((json.with_extension("mcap"), json));
        }
    }
    pairs
}

fn listed_messages(json: &Path) -> u64 {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(json).unwrap()).unwrap();
    v["records"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["type"] == "Message")
        .count() as u64
}

#[test]
fn inspect_counts_exactly_the_listed_messages_and_replay_refuses_each_file() {
    let pairs = conformance_files();
    assert!(pairs.len() >= 200, "{} conformance files", pairs.len());
    for (mcap, json) in &pairs {
        let bytes = std::fs::read(mcap).unwrap();
        let name = mcap.file_name().unwrap().to_string_lossy();
        let inv = inspect(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(inv.complete, "{name}: {:?}", inv.stopped);
        assert_eq!(inv.messages, listed_messages(json), "{name}");
        assert!(!inv.is_saccade_recording(), "{name}");
        let err = Recording::read(&bytes)
            .err()
            .unwrap_or_else(|| panic!("{name} replays"));
        assert!(err.starts_with("not a saccade recording"), "{name}: {err}");
    }
}

#[test]
fn the_replay_command_says_a_conformance_file_is_not_a_saccade_recording() {
    let (mcap, _) = conformance_files()
        .into_iter()
        .find(|(m, _)| m.ends_with("TenMessages-ch-chx-mx-st-sum.mcap"))
        .expect("the TenMessages file");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(["replay", mcap.to_str().unwrap(), "--verify"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("not a saccade recording"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
