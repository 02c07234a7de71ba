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
