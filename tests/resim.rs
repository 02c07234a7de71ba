//! Replay as a debugger: from the recorded detections (`--from detect`),
//! with no model, engine or scene; detector drift told from a divergence
//! (`--from acquire --verify`, exit 3 against 1); recordings made before
//! segmentations were recorded; what `inspect` says a file supports.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn temp(name: &str) -> PathBuf {
    common::scratch("resim", name)
}

/// The binary with ONNX Runtime impossible to find (a path that is not
/// there comes before every other way of finding it).
fn without_ort(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(args)
        .env("SACCADE_ONNXRUNTIME", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `saccade run` recording to `path` with `args`.
fn record(path: &Path, args: &[&str]) {
    let mut all = vec!["run", "--record", path.to_str().unwrap(), "--quiet"];
    all.extend(args);
    let o = common::saccade(&all);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn from_detect_verifies_with_no_model_no_engine_and_no_scene() {
    let path = temp("lean.mcap");
    // No search frames in the file: only the recorded detections can stand
    // in for the detector without the scene.
    record(&path, &["--budget", "160", "--record-images", "none"]);
    let p = path.to_str().unwrap();
    let o = without_ort(&[
        "replay",
        p,
        "--from",
        "detect",
        "--verify",
        "--without-scene",
        "--quiet",
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["from"], "detect");
    assert_eq!(r["verified"], true);
    assert_eq!(r["gazes"], 160);
    assert_eq!(r["verified_stages"], r["recorded_stages"]);
    // The same file from the frames needs the scene to render them.
    let o = without_ort(&["replay", p, "--verify", "--without-scene", "--quiet"]);
    assert!(
        !o.status.success() && text(&o).contains("keeps no pixels"),
        "{}",
        text(&o)
    );
    // A replay from the recorded detections runs no model.
    let o = without_ort(&["replay", p, "--from", "detect", "--detector", "builtin"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("takes no --detector"), "{}", text(&o));
}

#[test]
fn a_recording_from_one_engine_replays_from_detect_on_another_and_drifts_from_acquire() {
    let path = temp("ort.mcap");
    record(
        &path,
        &[
            "--budget",
            "120",
            "--record-images",
            "none",
            "--detector",
            "learned:backend=ort",
            "--segmenter",
            "learned:backend=ort",
        ],
    );
    let p = path.to_str().unwrap();
    // From the recorded detections: bit for bit, with no ONNX Runtime.
    let o = without_ort(&["replay", p, "--from", "detect", "--verify", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("match the recording bit for bit"),
        "{}",
        text(&o)
    );
    // From the frames on the built-in engine: the models drift (exit 3),
    // the search given the recorded outputs still matches, and the first
    // decision their own outputs changed is named apart.
    let tract = [
        "replay",
        p,
        "--verify",
        "--quiet",
        "--detector",
        "learned",
        "--segmenter",
        "learned",
    ];
    let o = without_ort(&tract);
    let said = text(&o);
    assert_eq!(o.status.code(), Some(3), "{said}");
    assert!(
        said.contains("detector drift") && said.contains("detections moved"),
        "{said}"
    );
    assert!(
        said.contains("given the recorded models' outputs"),
        "{said}"
    );
    assert!(
        said.contains("The first search decision that changed: stage ")
            || said.contains("No search decision changed"),
        "{said}"
    );
    assert_eq!(
        said.lines().filter(|l| l.starts_with("error")).count(),
        1,
        "{said}"
    );
    let mut json = tract.to_vec();
    json.push("--json");
    let o = without_ort(&json);
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let drift = &r["drift"];
    assert!(drift["moved"].as_u64().unwrap() > 0, "{r}");
    let score = drift["max_score"].as_f64().unwrap();
    assert!(
        score > 0.0 && score < 1e-4,
        "engines agree to about 1e-6: {r}"
    );
    assert_eq!(r["verified"], false);
    assert!(r["difference"].is_null(), "drift is not a divergence: {r}");
    // --exact keeps the first-bit check: a divergence, exit 1.
    let mut exact = tract.to_vec();
    exact.push("--exact");
    let o = without_ort(&exact);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("verification failed at stage 0"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_changed_recorded_detection_fails_from_detect_naming_stage_item_and_field() {
    let path = temp("source.mcap");
    record(&path, &["--budget", "160", "--record-images", "none"]);
    let bytes = std::fs::read(&path).unwrap();
    let bad = temp("changed.mcap");
    let mut done = false;
    let copy = common::rewrite_recording(
        &bytes,
        true,
        |_, _| {},
        |m| {
            if done || m.channel.topic != "/saccade/detections" {
                return;
            }
            let mut v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            if v["stage"] != 1 || v["items"].as_array().is_none_or(|a| a.is_empty()) {
                return;
            }
            let s = v["items"][0]["score"].as_f64().unwrap();
            v["items"][0]["score"] = serde_json::json!(f64::from_bits(s.to_bits() ^ 1));
            m.data = serde_json::to_vec(&v).unwrap().into();
            done = true;
        },
    );
    assert!(done);
    std::fs::write(&bad, copy).unwrap();
    let o = without_ort(&[
        "replay",
        path.to_str().unwrap(),
        "--from",
        "detect",
        "--verify",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = without_ort(&[
        "replay",
        bad.to_str().unwrap(),
        "--from",
        "detect",
        "--verify",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("verification failed at stage 1, /saccade/")
            && err.contains("field `")
            && err.contains("recorded")
            && err.contains("replayed"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "one clear message: {err}");
}

/// A copy of a recording without the channels `topics` and the metadata
/// records `names`: what a recording made before they existed holds.
fn without(bytes: &[u8], topics: &[&str], names: &[&str]) -> Vec<u8> {
    let inv = saccade::recording::inspect(bytes).unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .profile(inv.profile.clone())
        .create(&mut out)
        .unwrap();
    for (name, m) in inv
        .metadata
        .iter()
        .filter(|(n, _)| !names.contains(&n.as_str()))
    {
        let record = mcap::records::Metadata {
            name: name.clone(),
            metadata: m.clone(),
        };
        w.write_metadata(&record).unwrap();
    }
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        if !topics.contains(&m.channel.topic.as_str()) {
            w.write(&m).unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    out.into_inner()
}

#[test]
fn an_older_recording_replays_from_the_frames_and_says_why_not_from_detect() {
    let path = temp("new.mcap");
    record(&path, &["--budget", "120", "--record-images", "none"]);
    let old = temp("old.mcap");
    let bytes = std::fs::read(&path).unwrap();
    let stripped = without(&bytes, &["/saccade/segmentation"], &["saccade.models"]);
    std::fs::write(&old, stripped).unwrap();
    let o = common::saccade(&["replay", old.to_str().unwrap(), "--verify", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = common::saccade(&[
        "replay",
        old.to_str().unwrap(),
        "--from",
        "detect",
        "--verify",
    ]);
    let said = text(&o);
    assert_eq!(o.status.code(), Some(2), "{said}");
    assert!(
        said.contains("no segmentations") && said.contains("--from acquire"),
        "{said}"
    );
    assert_eq!(said.lines().count(), 1, "one line: {said}");
    // inspect says which replays each file supports.
    let o = common::saccade(&["inspect", path.to_str().unwrap()]);
    let said = text(&o);
    assert!(
        said.contains("--from acquire  yes") && said.contains("--from detect   yes"),
        "{said}"
    );
    let o = common::saccade(&["inspect", old.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["replay"]["from_acquire"]["supported"], true, "{v}");
    assert_eq!(v["replay"]["from_detect"]["supported"], false, "{v}");
    assert_eq!(v["replay"]["start"]["supported"], false, "{v}");
    let o = common::saccade(&["inspect", path.to_str().unwrap()]);
    assert!(
        text(&o).contains("--start         yes (at any of stages 0 to 2"),
        "{}",
        text(&o)
    );
}

#[test]
fn start_begins_at_a_recorded_stage_and_verifies_the_rest() {
    let path = temp("start.mcap");
    // 7 stages: 64 gazes, then 40 a stage.
    record(&path, &["--budget", "304", "--record-images", "none"]);
    let p = path.to_str().unwrap();
    let o = without_ort(&["replay", p, "--verify", "--start", "4", "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["start"], 4);
    assert_eq!(r["verified"], true);
    assert_eq!(
        r["verified_stages"], 7,
        "the stages before it are checked too"
    );
    // Only the stages from the start on are shown.
    let progress = String::from_utf8_lossy(&o.stderr);
    let shown: Vec<&str> = progress
        .lines()
        .filter(|l| l.starts_with("stage"))
        .collect();
    assert_eq!(shown.len(), 3, "{progress}");
    assert!(shown[0].starts_with("stage   4:"), "{progress}");
    // A start the file cannot give is refused with one line.
    for (args, says) in [
        (vec!["--start", "7"], "holds stages 0 to 6"),
        (
            vec!["--start", "5", "--until", "3"],
            "--until comes before --start 5",
        ),
    ] {
        let mut all = vec!["replay", p];
        all.extend(args);
        let o = without_ort(&all);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains(says), "{}", text(&o));
    }
}

#[test]
fn a_what_if_prints_a_stage_by_stage_diff_and_records_itself() {
    let path = temp("what-if-source.mcap");
    record(&path, &["--budget", "184", "--record-images", "none"]);
    let out = temp("what-if.mcap");
    let o = common::saccade(&[
        "replay",
        path.to_str().unwrap(),
        "--set",
        "stage_size=30",
        "--record",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let stages = w["stages"].as_array().unwrap();
    // Stage 0 is drawn before the change matters; later stages are 30.
    assert_eq!(stages[0]["gazes"], serde_json::json!([64, 64]));
    assert_eq!(stages[0]["same_gazes"], 64);
    assert_eq!(stages[1]["gazes"], serde_json::json!([40, 30]));
    // 184 gazes: 64 + 3 × 40 recorded; 64 + 4 × 30 in the what-if.
    assert_eq!(stages.len(), 5, "{w}");
    assert!(stages[4]["targets"][0].is_null() && stages[4]["targets"][1].is_u64());
    assert!(stages[1]["recall"][1].is_f64(), "the scene scores it: {w}");
    assert!(w["stopped"].is_null() && w["ap"].is_f64());
    // The table says the same for people.
    let o = common::saccade(&["replay", path.to_str().unwrap(), "--set", "stage_size=30"]);
    let table = text(&o);
    assert!(
        o.status.success() && table.contains("what-if     stage_size=30"),
        "{table}"
    );
    assert!(table.contains("64 → 64   (  64)"), "{table}");
    // The what-if is a recording of its own, with its own configuration.
    let o = common::saccade(&["replay", out.to_str().unwrap(), "--verify", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = common::saccade(&["inspect", out.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let config: serde_json::Value =
        serde_json::from_str(v["metadata"]["saccade.run"]["config"].as_str().unwrap()).unwrap();
    assert_eq!(config["stage_size"], 30);
    // A key the configuration does not have is refused, naming those it has.
    let o = common::saccade(&["replay", path.to_str().unwrap(), "--set", "stage=3"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("no `stage`") && text(&o).contains("stage_size"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_what_if_without_a_scene_stops_at_the_first_gaze_the_recording_cannot_answer() {
    let path = temp("what-if-all.mcap");
    record(&path, &["--budget", "184"]);
    let o = common::saccade(&[
        "replay",
        path.to_str().unwrap(),
        "--set",
        "min_score=0.3",
        "--without-scene",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "one clear message: {err}");
    assert!(
        err.contains("the what-if stopped in stage ") && err.contains("the replay commanded"),
        "{err}"
    );
    // How far it got is in the table before it.
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("what-if     min_score=0.3"), "{table}");
}
