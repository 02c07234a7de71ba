//! Record → replay: bit-for-bit verification over many runs, a perturbed
//! recording, replay with no scene, cut files, and the shipped replays.

mod common;
use common::saccade;

use saccade::components::search::{Method, SearchConfig};
use saccade::recording::ImageMode;
use saccade::recording::load::Recording;
use saccade::run::recorder_for;
use saccade::run::replay::{ReplayOptions, ReplayReport, replay};
use saccade::run::{RunSetup, default_renderer, run_search};
use saccade::sim::{Knobs, Preset, SceneRenderer, SimFaults, generate};
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn temp(name: &str) -> PathBuf {
    common::scratch("replay", name)
}

fn renderer(preset: Preset, scene_seed: u64) -> Arc<SceneRenderer> {
    let scene = generate(preset, scene_seed, &Knobs::default()).unwrap();
    Arc::new(default_renderer(scene))
}

/// The default search on a preset scene, with `budget` gazes and `seed`.
fn search(preset: Preset, scene_seed: u64, budget: u32, seed: u64) -> RunSetup {
    let config = SearchConfig {
        budget,
        seed,
        ..Default::default()
    };
    RunSetup::on(renderer(preset, scene_seed), config)
}

/// Records a run in process; returns the file's bytes.
fn record(path: &Path, setup: RunSetup, images: ImageMode) -> Vec<u8> {
    let recorder = recorder_for(path, &setup, images, Default::default()).unwrap();
    let (report, _) = run_search(
        RunSetup {
            recorder: Some(recorder),
            ..setup
        },
        |_| {},
    )
    .unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
    std::fs::read(path).unwrap()
}

fn replay_bytes(bytes: &[u8], options: &ReplayOptions) -> ReplayReport {
    let recording = Arc::new(Recording::read(bytes).unwrap());
    replay(recording, options, |_| {}).unwrap().0
}

fn verify() -> ReplayOptions {
    ReplayOptions {
        verify: true,
        ..Default::default()
    }
}

#[test]
fn twenty_recorded_runs_verify_bit_for_bit() {
    let scenes = [
        renderer(Preset::PaperOutdoor, 1),
        renderer(Preset::PaperIndoor, 2),
    ];
    for seed in 0..20u64 {
        let method = Method::ALL[seed as usize % Method::ALL.len()];
        let config = SearchConfig {
            method,
            budget: 110,
            seed,
            ..Default::default()
        };
        let mut setup = RunSetup::on(scenes[seed as usize % 2].clone(), config);
        if seed % 4 == 3 {
            // Refused commands and dropped frames replay too.
            setup.faults = SimFaults {
                mirror_fault_rate: 0.05,
                search_drop_rate: 0.05,
            };
        }
        let path = temp(&format!("seed-{seed}.mcap"));
        let bytes = record(&path, setup, ImageMode::All);
        let r = replay_bytes(&bytes, &verify());
        assert!(
            r.verified && r.difference.is_none() && r.diverged.is_none() && r.ended.is_none(),
            "seed {seed} ({method:?}): {r:?}"
        );
        assert_eq!(r.gazes, 110, "seed {seed}");
        assert_eq!(r.verified_stages, r.recorded_stages);
        std::fs::remove_file(&path).unwrap();
    }
}

/// Copies a recording with one message's JSON changed by `edit`.
fn rewrite(bytes: &[u8], out: &Path, topic: &str, edit: impl Fn(&mut serde_json::Value) -> bool) {
    let mut done = false;
    let copy = common::rewrite_recording(
        bytes,
        true,
        |_, _| {},
        |m| {
            if !done && m.channel.topic == topic {
                let mut v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                if edit(&mut v) {
                    m.data = serde_json::to_vec(&v).unwrap().into();
                    done = true;
                }
            }
        },
    );
    assert!(done, "nothing on {topic} to change");
    std::fs::write(out, copy).unwrap();
}

#[test]
fn a_perturbed_detection_score_fails_verification_naming_stage_and_field() {
    let path = temp("perturbed-source.mcap");
    let setup = search(Preset::PaperOutdoor, 0, 120, 0);
    let bytes = record(&path, setup, ImageMode::All);
    let bad = temp("perturbed.mcap");
    rewrite(&bytes, &bad, "/saccade/detections", |v| {
        if v["stage"] != 1 || v["items"].as_array().is_none_or(|a| a.is_empty()) {
            return false;
        }
        let s = v["items"][0]["score"].as_f64().unwrap();
        v["items"][0]["score"] = serde_json::json!(f64::from_bits(s.to_bits() ^ 1));
        true
    });
    // The untouched copy verifies; the one-bit change does not.
    let out = saccade(&["replay", path.to_str().unwrap(), "--verify", "--quiet"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // --exact: the detections are compared as decisions (without it, a
    // recomputed detection that differs from the recorded one is drift;
    // tests/resim.rs).
    let out = saccade(&[
        "replay",
        bad.to_str().unwrap(),
        "--verify",
        "--exact",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("stage 1, /saccade/detections detection 0")
            && err.contains("field `items[0].score`")
            && err.contains("recorded")
            && err.contains("replayed"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "one clear message: {err}");
}

#[test]
fn a_recording_with_every_frame_replays_without_the_scene() {
    let path = temp("all.mcap");
    let setup = search(Preset::PaperIndoor, 0, 110, 5);
    let bytes = record(&path, setup, ImageMode::All);
    let no_scene = ReplayOptions {
        verify: true,
        without_scene: true,
        ..Default::default()
    };
    let r = replay_bytes(&bytes, &no_scene);
    assert!(r.verified, "{r:?}");
    assert_eq!(r.recall, None, "no scene, no scoring");
    // Without search frames the scene must render them; without it the
    // replay says what is missing.
    let hits = temp("none.mcap");
    let setup = search(Preset::PaperIndoor, 0, 110, 5);
    let bytes = record(&hits, setup, ImageMode::None);
    assert!(replay_bytes(&bytes, &verify()).verified);
    let r = replay_bytes(&bytes, &no_scene);
    let why = r
        .diverged
        .clone()
        .unwrap_or_else(|| panic!("cannot replay without pixels: {r:?}"));
    assert!(
        why.contains("keeps no pixels") && why.contains("--record-images none"),
        "{why}"
    );
}

#[test]
fn until_and_dump_stop_at_the_stage_and_print_the_world() {
    let path = temp("until.mcap");
    let setup = search(Preset::PaperOutdoor, 0, 150, 0);
    record(&path, setup, ImageMode::All);
    let out = saccade(&[
        "replay",
        path.to_str().unwrap(),
        "--until",
        "1",
        "--dump",
        "--json",
        "--verify",
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let dump: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(dump["stage"], 1);
    assert_eq!(dump["particles"].as_array().unwrap().len(), 40);
    assert!(!dump["targets"]["items"].as_array().unwrap().is_empty());
}

#[test]
fn cut_recordings_replay_up_to_their_last_complete_stage() {
    let path = temp("cut.mcap");
    let setup = search(Preset::PaperOutdoor, 0, 150, 0);
    let bytes = record(&path, setup, ImageMode::All);
    // Every frame is in the file: no scene to paint for each of 99 replays.
    let verify = || ReplayOptions {
        verify: true,
        without_scene: true,
        ..Default::default()
    };
    let whole = replay_bytes(&bytes, &verify());
    assert!(whole.verified && whole.ended.is_none(), "{whole:?}");
    let mut replayed_some = 0;
    for percent in 1..100 {
        let cut = &bytes[..bytes.len() * percent / 100];
        let recording = match Recording::read(cut) {
            Ok(r) => r,
            Err(e) => {
                assert!(e.contains("metadata"), "{percent}%: {e}");
                continue;
            }
        };
        assert!(!recording.complete);
        let held = recording.complete_stages();
        let r = match replay(Arc::new(recording), &verify(), |_| {}) {
            Ok((r, _)) => r,
            Err(e) => {
                assert!(
                    held == 0 && e.contains("no complete stage"),
                    "{percent}%: {e}"
                );
                continue;
            }
        };
        assert!(r.difference.is_none(), "{percent}%: {r:?}");
        assert!(r.verified_stages <= held);
        if held > 0 {
            replayed_some += 1;
            assert!(r.verified_stages >= held - 1, "{percent}%: {r:?}");
        }
        if r.verified_stages < whole.verified_stages {
            let said = r.ended.clone().or(r.diverged.clone()).unwrap_or_default();
            assert!(
                said.contains("ends after stage") || said.contains("recording"),
                "{percent}%: says where it stops: {r:?}"
            );
        }
    }
    assert!(replayed_some > 10);
}

#[test]
fn the_shipped_replays_verify() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("replays");
    for name in [
        "paper-outdoor.mcap",
        "paper-indoor.mcap",
        "paper-outdoor-builtin.mcap",
    ] {
        let file = root.join(name);
        let size = std::fs::metadata(&file).unwrap().len();
        assert!(size <= 5 << 20, "{name} is {size} bytes");
        let (empty, chunks) = common::chunks_without_messages(&std::fs::read(&file).unwrap());
        assert_eq!(
            empty, 0,
            "{name}: {empty} of {chunks} chunks hold no message"
        );
        // From the frames (the models run again) and from the recorded
        // detections and segmentations (the search alone).
        for from in ["acquire", "detect"] {
            assert_verifies(&file, &["--from", from]);
        }
        // Made with the host's work on the rig clock.
        let out = saccade(&["inspect", file.to_str().unwrap()]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("host time   model"), "{name}: {text}");
    }
}

/// `saccade replay FILE --verify` with `args` matches the recording.
fn assert_verifies(file: &Path, args: &[&str]) {
    let f = file.to_str().unwrap();
    let out = saccade(&[&["replay", f, "--verify", "--quiet"], args].concat());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("match the recording bit for bit"),
        "{f} {args:?}: {}{text}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_recording_of_an_earlier_version_still_verifies() {
    // Made on 2026-12-17 by the version before the host's work was on the
    // rig clock: no host time in its config (it replays as a free host), no
    // segmentations, a first chunk of schemas and channels alone.
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("replays/earlier/paper-outdoor-builtin.mcap");
    let f = file.to_str().unwrap();
    assert_verifies(&file, &[]);
    let out = saccade(&["inspect", f]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("host time   none"), "{text}");
    // It holds no recorded segmentations: only the frames can replay it.
    let out = saccade(&["replay", f, "--verify", "--quiet", "--from", "detect"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn bad_files_get_one_clear_error() {
    let missing = saccade(&["replay", "/nonexistent/x.mcap"]);
    assert_eq!(missing.status.code(), Some(2));
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(err.contains("cannot read it"), "{err}");
    let junk = temp("junk.mcap");
    std::fs::write(&junk, b"hello").unwrap();
    let out = saccade(&["replay", junk.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains("not an MCAP file") && !err.contains("panicked"),
        "{err}"
    );
}
