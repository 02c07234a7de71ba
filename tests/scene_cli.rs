//! End-to-end tests of `saccade scene`: what a user runs and what they get.

mod common;
use common::saccade;

use std::path::{Path, PathBuf};
use std::process::Output;

fn scratch(name: &str) -> PathBuf {
    common::scratch("scene-cli", name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Pixel spread of a PNG: a picture of a scene is not one flat colour.
fn decoded(path: &Path) -> (u32, u32, f64) {
    let img = image::open(path).expect("a valid PNG").to_rgb8();
    let n = img.as_raw().len() as f64;
    let mean = img.as_raw().iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = img
        .as_raw()
        .iter()
        .map(|&v| (v as f64 - mean).powi(2))
        .sum::<f64>()
        / n;
    (img.width(), img.height(), var.sqrt())
}

#[test]
fn the_readme_command_writes_a_panorama_and_a_search_frame() {
    let (w, srch) = (scratch("w.png"), scratch("s.png"));
    let out = saccade(&[
        "scene",
        "--preset",
        "paper-outdoor",
        "--wide",
        s(&w),
        "--gaze",
        "3.5,-2",
        "--search",
        s(&srch),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let (ww, wh, wspread) = decoded(&w);
    assert_eq!((ww, wh), (1440, 1200));
    assert!(wspread > 20.0, "panorama looks flat: σ = {wspread}");
    let (sw, sh, sspread) = decoded(&srch);
    assert_eq!((sw, sh), (224, 224));
    assert!(sspread > 5.0, "search frame looks flat: σ = {sspread}");
}

#[test]
fn same_seed_gives_identical_bytes_and_another_seed_another_scene() {
    let render = |seed: &str, name: &str| {
        let (w, srch) = (
            scratch(&format!("{name}-w.png")),
            scratch(&format!("{name}-s.png")),
        );
        let out = saccade(&[
            "scene",
            "--scene-seed",
            seed,
            "--wide",
            s(&w),
            "--gaze=-4,6",
            "--search",
            s(&srch),
            "--truth",
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        (std::fs::read(w).unwrap(), std::fs::read(srch).unwrap())
    };
    let a = render("7", "a");
    let b = render("7", "b");
    let c = render("8", "c");
    assert_eq!(a, b, "same seed, same bytes");
    assert_ne!(a.0, c.0, "another seed, another panorama");
}

#[test]
fn a_saved_scene_loads_back_and_renders_the_same() {
    let (toml, from_preset, from_file) =
        (scratch("rt.toml"), scratch("rt-a.png"), scratch("rt-b.png"));
    let out = saccade(&[
        "scene",
        "--preset",
        "paper-indoor",
        "--scene-seed",
        "3",
        "--save",
        s(&toml),
        "--wide",
        s(&from_preset),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = saccade(&["scene", "--scene", s(&toml), "--wide", s(&from_file)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        std::fs::read(from_preset).unwrap(),
        std::fs::read(from_file).unwrap()
    );
}

#[test]
fn a_malformed_scene_file_names_the_field_and_line_and_exits_2() {
    let good = scratch("good.toml");
    let out = saccade(&["scene", "--save", s(&good)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&good).unwrap();
    let line = text
        .lines()
        .position(|l| l.starts_with("scale = "))
        .expect("a target scale")
        + 1;
    let broken: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i + 1 == line {
                "scale = \"big\"".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let bad = scratch("bad.toml");
    std::fs::write(&bad, broken).unwrap();
    let out = saccade(&[
        "scene",
        "--scene",
        s(&bad),
        "--wide",
        s(&scratch("never.png")),
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("line {line}")), "{err}");
    assert!(err.contains("scale"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one clear line: {err}");
    assert!(!scratch("never.png").exists());
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let missing = scratch("does-not-exist.toml");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["scene", "--scene", s(&missing), "--stats"],
            "cannot read",
        ),
        (
            vec!["scene", "--preset", "paper-moon", "--stats"],
            "paper-moon",
        ),
        (vec!["scene"], "nothing to do"),
        (
            vec!["scene", "--gaze", "25,0", "--search", "x.png"],
            "outside the mirror's field",
        ),
        (vec!["scene", "--gaze", "3.5", "--search", "x.png"], "H,V"),
        (vec!["scene", "--moving", "2", "--stats"], "--moving"),
        (
            vec!["scene", "--high-prob", "0.9", "--stats"],
            "--high-prob",
        ),
        (vec!["scene", "--time", "-1", "--stats"], "--time"),
    ];
    for (args, says) in cases {
        let out = saccade(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?} should say {says:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn stats_report_the_difficulty_calibration() {
    let out = saccade(&["scene", "--preset", "paper-outdoor", "--stats"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "high-probability share",
        "panorama-hard targets",
        "fast targets",
        "distractors",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
}
