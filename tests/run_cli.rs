//! End-to-end tests of `saccade run`.

mod common;
use common::saccade;
use std::process::Output;

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

/// Wall-clock figures of the host; everything else is decided by the seed.
const WALL_CLOCK: [&str; 11] = [
    "compute_time_s",
    "set_time_s",
    "per_stage_set_time_s",
    "setup_time_s",
    "recording_time_s",
    "detector_time_s",
    "segmenter_time_s",
    "render_time_s",
    "scoring_time_s",
    "framework_overhead_per_gaze_time_s",
    "detector_per_frame_time_s",
];

#[test]
fn the_json_report_has_every_field_and_repeats_exactly() {
    let args = ["run", "--budget", "80", "--seed", "5", "--json", "--quiet"];
    let mut a = json(&saccade(&args));
    let mut b = json(&saccade(&args));
    for key in [
        "method",
        "budget",
        "particles_used",
        "targets_total",
        "targets_found",
        "recall",
        "ap",
        "panorama_recall",
        "rig_time_s",
        "compute_time_s",
        "detector_time_s",
        "render_time_s",
        "scoring_time_s",
        "setup_time_s",
        "mean_deviation_px",
        "per_stage",
    ] {
        assert!(a.get(key).is_some(), "missing {key}");
    }
    let row = &a["per_stage"][0];
    for key in [
        "stage",
        "particles",
        "detections",
        "targets",
        "recall",
        "rig_time_s",
    ] {
        assert!(row.get(key).is_some(), "stage row misses {key}");
    }
    assert_eq!(a["method"], "ppm-ps");
    assert_eq!(a["particles_used"], 80);
    for key in WALL_CLOCK {
        a.as_object_mut().unwrap().remove(key);
        b.as_object_mut().unwrap().remove(key);
    }
    assert_eq!(a, b, "same seed, same run");
}

#[test]
fn every_method_runs_from_the_command_line() {
    for method in ["ppm-ps", "ppm", "rpm", "mpf", "raster"] {
        let r = json(&saccade(&[
            "run",
            "--preset",
            "paper-indoor",
            "--method",
            method,
            "--budget",
            "50",
            "--json",
            "--quiet",
        ]));
        assert_eq!(r["method"], method);
        let recall = r["recall"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&recall));
    }
}

#[test]
fn a_snapshot_is_a_panorama_sized_png() {
    let path = std::env::temp_dir().join(format!("saccade-snap-{}.png", std::process::id()));
    let out = saccade(&[
        "run",
        "--budget",
        "40",
        "--quiet",
        "--snapshot",
        path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = image::open(&path).expect("a PNG");
    assert_eq!((img.width(), img.height()), (1440, 1200));
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let cases: [(&[&str], &str); 5] = [
        (&["run", "--method", "magic"], "unknown method"),
        (&["run", "--budget", "0"], "--budget"),
        (&["run", "--preset", "paper-moon"], "paper-moon"),
        (
            &["run", "--detector", "yolo99", "--budget", "5"],
            "unknown detector",
        ),
        (
            &["run", "--scene", "/nonexistent/scene.toml"],
            "cannot read",
        ),
    ];
    for (args, says) in cases {
        let out = saccade(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?} should say {says:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn a_continuous_run_goes_on_until_a_signal_then_finishes_its_recording() {
    let file = common::scratch("run", "continuous.mcap");
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(["run", "--continuous", "--record-images", "none", "--record"])
        .arg(&file)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Past where the default 400-gaze budget would have stopped it.
    let mut progress = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while progress.read_line(&mut line).unwrap() > 0 && !line.starts_with("stage  12:") {
        line.clear();
    }
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut progress, &mut rest).unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{rest}");
    assert!(rest.contains("stopped by a signal"), "{rest}");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("of a continuous run"), "{out}");
    let gazes: u64 = out
        .lines()
        .find(|l| l.starts_with("gazes"))
        .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        .unwrap();
    assert!(gazes > 400, "it went past a budget: {gazes}");
    let v = common::saccade(&["replay", file.to_str().unwrap(), "--verify", "--quiet"]);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
}

/// A long run keeps coming back to what it found: each re-mapped panorama
/// (every rig second) samples its objects' sub-regions again.
#[test]
fn a_long_search_revisits_targets_it_found_early() {
    use saccade::run::{RunSetup, run_search};
    use saccade::sim::{Knobs, Preset, generate};
    use saccade_components::search::SearchConfig;
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).unwrap();
    let config = SearchConfig {
        budget: 2400,
        ..Default::default()
    };
    let (report, mut search) = run_search(RunSetup::simulated(scene, config), |_| {}).unwrap();
    assert!(report.rig_time_s > 6.0, "{}", report.rig_time_s);
    // A target found in the first second is seen again two seconds on.
    let revisited = search
        .targets()
        .iter()
        .filter(|t| t.first_seen.as_secs_f64() < 1.0)
        .filter(|t| (t.last_seen.0 - t.first_seen.0) as f64 * 1e-9 > 2.0)
        .count();
    assert!(revisited >= 5, "{revisited} targets revisited");
}

#[test]
fn a_recorded_run_says_its_data_rate_and_how_long_the_disk_lasts() {
    let file = common::scratch("run", "rate.mcap");
    // 4 400 gazes: past the 10 s of rig time the rate is measured over.
    let out = saccade(&[
        "run",
        "--budget",
        "4400",
        "--detector",
        "builtin",
        "--segmenter",
        "builtin",
        "--record-images",
        "none",
        "--record",
        file.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let notes: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("note: recording"))
        .collect();
    assert_eq!(notes.len(), 1, "{err}");
    assert!(
        notes[0].contains(" MB a second of rig time; the disk has "),
        "{}",
        notes[0]
    );
    assert!(notes[0].ends_with(" minutes of rig time"), "{}", notes[0]);
}
