//! The ONNX backend end to end: each decoder on a model that emits known
//! tensors, a search with an ONNX detector, and one clear error for each
//! kind of bad model or missing runtime. ONNX Runtime comes from the
//! `onnxruntime` wheel the test command installs.

mod common;
use common::saccade;

use glam::DVec2;
use saccade::components::detect::Detector;
use saccade::components::{Frame, RigDuration, RigTime};
use saccade::models::onnx::{Layout, OnnxDetector, OnnxSpec};
use std::path::{Path, PathBuf};

fn model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/onnx")
        .join(name)
}

fn load(args: &str) -> OnnxDetector {
    let spec = OnnxSpec::onnx(args).unwrap();
    OnnxDetector::load(&spec, None).unwrap_or_else(|e| panic!("{args}: {e}"))
}

fn frames(n: usize) -> Vec<Frame> {
    (0..n)
        .map(|i| Frame {
            width: 224,
            height: 224,
            rgb: vec![(40 * i) as u8; 224 * 224 * 3],
            exposure_start: RigTime(i as u64),
            exposure: RigDuration(800_000),
            gaze: DVec2::ZERO,
            sequence: i as u64,
            device_time_ns: None,
        })
        .collect()
}

fn boxes(dets: &[saccade::components::detect::Detection]) -> Vec<([f64; 2], [f64; 2])> {
    dets.iter()
        .map(|d| (d.min.to_array(), d.max.to_array()))
        .collect()
}

#[test]
fn yolov8_output_is_letterboxed_back_filtered_and_deduplicated() {
    let path = model("yolov8.onnx");
    let mut det = load(&format!("model={},class=2", path.display()));
    assert_eq!(det.layout(), Layout::YoloV8);
    // The fallback σ is a rule, not the model's estimate.
    assert!(!det.learned_sigma());
    let fs = frames(2);
    let refs: Vec<&Frame> = fs.iter().collect();
    let out = det.detect(&refs).unwrap();
    assert_eq!(out.len(), 2, "one list per frame of the batch");
    for dets in &out {
        // 448-px input, 224-px frames: coordinates halve.
        assert_eq!(
            boxes(dets),
            vec![
                ([87.0, 97.0], [137.0, 127.0]),
                ([180.0, 20.0], [220.0, 40.0])
            ]
        );
        assert!((dets[0].score - 0.9).abs() < 1e-6);
        // No variance in YOLOv8: the fallback, 5 % + 20 % × (1 − 0.9) of
        // the 50 × 30 px box = 3.5 and 2.1 px.
        assert!((dets[0].sigma[0] - 3.5).abs() < 1e-4, "{:?}", dets[0].sigma);
        assert!((dets[0].sigma[1] - 2.1).abs() < 1e-4, "{:?}", dets[0].sigma);
    }
}

#[test]
fn yolo_nas_batch_and_flat_exports_decode() {
    let fs = frames(2);
    let refs: Vec<&Frame> = fs.iter().collect();
    let mut batch = load(&format!(
        "model={},class=2",
        model("yolo_nas_batch.onnx").display()
    ));
    assert_eq!(batch.layout(), Layout::YoloNasBatch);
    let out = batch.detect(&refs).unwrap();
    for dets in &out {
        assert_eq!(
            boxes(dets),
            vec![
                ([87.0, 97.0], [137.0, 127.0]),
                ([180.0, 20.0], [220.0, 40.0])
            ]
        );
    }
    let mut flat = load(&format!(
        "model={},class=2",
        model("yolo_nas_flat.onnx").display()
    ));
    assert_eq!(flat.layout(), Layout::YoloNasFlat);
    let out = flat.detect(&refs).unwrap();
    assert_eq!(boxes(&out[0]), vec![([87.0, 97.0], [137.0, 127.0])]);
    assert_eq!(boxes(&out[1]), vec![([180.0, 20.0], [220.0, 40.0])]);
}

#[test]
fn the_gaussian_layout_reports_its_own_sigma() {
    let mut det = load(&format!("model={}", model("gaussian.onnx").display()));
    assert_eq!(det.layout(), Layout::Gaussian);
    // Its σ is the model's own: the search may follow moving targets on it.
    assert!(det.learned_sigma());
    let fs = frames(3);
    let refs: Vec<&Frame> = fs.iter().collect();
    let out = det.detect(&refs).unwrap();
    assert_eq!(out.len(), 3);
    for dets in &out {
        assert_eq!(boxes(dets), vec![([80.0, 90.0], [140.0, 130.0])]);
        for (s, want) in dets[0].sigma.iter().zip([2.0, 3.0, 1.0, 4.0]) {
            assert!((s - want).abs() < 1e-5, "{:?}", dets[0].sigma);
        }
    }
}

/// `frame` mirrored left-right.
fn mirrored(frame: &Frame) -> Frame {
    let w = frame.width as usize;
    let mut rgb = Vec::with_capacity(frame.rgb.len());
    for row in frame.rgb.chunks_exact(3 * w) {
        rgb.extend(row.chunks_exact(3).rev().flatten());
    }
    Frame {
        rgb,
        ..frame.clone()
    }
}

#[test]
fn the_shipped_detector_sees_a_frame_and_its_mirror_alike() {
    use saccade::components::{CameraTiming, MirrorMove};
    let scene =
        saccade::sim::generate(saccade::sim::Preset::PaperOutdoor, 0, &Default::default()).unwrap();
    let car = saccade::sim::visible_box(&scene, &scene.targets[0], 0.0)
        .unwrap()
        .centre();
    let r = saccade::run::default_renderer(scene);
    // The car a quarter of the frame left of its centre, where a cell and
    // its mirror cell are far apart.
    let half_deg = r.optics.half_size() * r.optics.alpha_deg_per_px;
    let gaze = car + glam::DVec2::new(0.5 * half_deg.x, 0.0);
    let frame = r.render_search(
        &MirrorMove::still(gaze, RigTime::ZERO),
        RigTime::ZERO,
        CameraTiming::SEARCH.exposure(),
        0,
    );
    let flipped = mirrored(&frame);
    let w = frame.width as f64;
    // Each frame's detections, the mirrored frame's mirrored back, by x.
    let both = |args: &str| {
        let out = load(args).detect(&[&frame, &flipped]).unwrap();
        let sorted = |mut d: Vec<([f64; 4], f64)>| {
            d.sort_by(|a, b| a.0[0].total_cmp(&b.0[0]));
            d
        };
        let own = out[0]
            .iter()
            .map(|d| ([d.min.x, d.min.y, d.max.x, d.max.y], d.score));
        let back = out[1]
            .iter()
            .map(|d| ([w - d.max.x, d.min.y, w - d.min.x, d.max.y], d.score));
        (sorted(own.collect()), sorted(back.collect()))
    };
    let (own, back) = both("mirror=on");
    let (plain, _) = both("");
    // The car's box is about where one view alone puts it.
    let best = |d: &[([f64; 4], f64)]| d.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
    let iou = |a: [f64; 4], b: [f64; 4]| {
        let i =
            (a[2].min(b[2]) - a[0].max(b[0])).max(0.0) * (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
        i / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - i)
    };
    assert!(!own.is_empty(), "the car is found");
    assert!(
        best(&own)[2] < 0.6 * w,
        "the car is left of the centre: {own:?}"
    );
    assert!(
        iou(best(&own), best(&plain)) > 0.8,
        "{own:?} against {plain:?}"
    );
    assert_eq!(own.len(), back.len(), "{own:?} against {back:?}");
    for ((a, sa), (b, sb)) in own.iter().zip(&back) {
        assert!((sa - sb).abs() < 1e-5, "{own:?} against {back:?}");
        for (u, v) in a.iter().zip(b) {
            assert!((u - v).abs() < 1e-3, "{own:?} against {back:?}");
        }
    }
    // Without the averaging (the default) the two views differ.
    let (own, back) = both("");
    let apart = own
        .iter()
        .zip(&back)
        .map(|((a, _), (b, _))| (a[0] - b[0]).abs().max((a[2] - b[2]).abs()))
        .fold(0.0, f64::max);
    assert!(
        own.len() != back.len() || apart > 0.01,
        "{own:?} against {back:?}"
    );
}

#[test]
fn mirror_averaging_needs_a_gaussian_model_on_a_grid() {
    let refused = |args: String| {
        let spec = OnnxSpec::onnx(&args).unwrap();
        OnnxDetector::load(&spec, None)
            .err()
            .unwrap_or_else(|| panic!("{args} loaded"))
    };
    let e = refused(format!(
        "model={},mirror=on",
        model("yolov8.onnx").display()
    ));
    assert!(
        e.contains("mirror=on averages the cells of a `gaussian` model"),
        "{e}"
    );
    assert!(e.contains("YOLOv8"), "{e}");
    // Two cells do not tile a 224 × 224 input.
    let e = refused(format!(
        "model={},mirror=on",
        model("gaussian.onnx").display()
    ));
    assert!(e.contains("A square cells tiling the 224×224 input"), "{e}");
    assert!(e.contains("leave mirror out"), "{e}");
}

#[test]
fn a_search_runs_with_an_onnx_detector_and_repeats_itself() {
    let arg = format!("onnx:model={},class=2", model("yolov8.onnx").display());
    let run = || {
        let out = saccade(&[
            "run",
            "--budget",
            "70",
            "--detector",
            &arg,
            "--json",
            "--quiet",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let o = v.as_object_mut().unwrap();
        o.retain(|k, _| !k.ends_with("_time_s"));
        for row in o["per_stage"].as_array_mut().unwrap() {
            row.as_object_mut()
                .unwrap()
                .retain(|k, _| !k.ends_with("_time_s") || k == "rig_time_s");
        }
        v
    };
    let a = run();
    assert_eq!(a["particles_used"], 70);
    assert!(a["per_stage"][0]["detections"].as_u64().unwrap() > 0);
    assert_eq!(a, run(), "same seed, same decisions");
}

/// `saccade run` with `args`; its one error line.
fn refused(args: &[&str]) -> String {
    let mut all = vec!["run", "--budget", "10", "--quiet"];
    all.extend_from_slice(args);
    let out = saccade(&all);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn detector(name: &str) -> String {
    format!("onnx:model={}", model(name).display())
}

#[test]
fn each_bad_model_gets_one_error_naming_what_was_expected_and_found() {
    let e = refused(&["--detector", &detector("bad_input.onnx")]);
    assert!(
        e.contains("expected one input [batch, 3, H, W] float32") && e.contains("[-1, 1, 64, 64]"),
        "{e}"
    );
    let e = refused(&["--detector", &detector("unknown_layout.onnx")]);
    assert!(
        e.contains("unknown output layout") && e.contains("[-1, 3, 224]"),
        "{e}"
    );
    let e = refused(&[
        "--detector",
        &format!("{},layout=yolo-nas", detector("yolov8.onnx")),
    ]);
    assert!(e.contains("not the yolo-nas layout"), "{e}");
    let e = refused(&["--detector", &detector("ir14.onnx")]);
    assert!(e.contains("IR version 14") && e.contains("IR ≤ 13"), "{e}");
    let e = refused(&["--detector", &detector("missing.onnx")]);
    assert!(
        e.contains("missing.onnx") && e.contains("cannot read it"),
        "{e}"
    );
    let e = refused(&["--detector", &detector("not_onnx.onnx")]);
    assert!(
        e.contains("cannot load it (expected an ONNX model file)"),
        "{e}"
    );
    let e = refused(&["--detector", "onnx:model="]);
    assert!(e.contains("model= names no file"), "{e}");
}

#[test]
fn a_missing_runtime_says_how_to_install_it() {
    let e = refused(&[
        "--detector",
        &detector("yolov8.onnx"),
        "--onnxruntime",
        "/nonexistent/libonnxruntime.so",
    ]);
    assert!(
        e.contains("--onnxruntime names /nonexistent")
            && e.contains("pip install onnxruntime==1.31.1"),
        "{e}"
    );
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args([
            "run",
            "--budget",
            "10",
            "--quiet",
            "--detector",
            &detector("yolov8.onnx"),
        ])
        .env("SACCADE_ONNXRUNTIME", "/nonexistent/lib")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("SACCADE_ONNXRUNTIME names /nonexistent/lib"),
        "{err}"
    );
}

#[test]
fn an_onnx_segmenter_labels_the_panorama_and_finds_the_car_blob() {
    use saccade::components::WideCamera;
    use saccade::components::segment::Segmenter;
    use saccade::models::onnx::{OnnxSegmenter, SegmenterSpec};
    let spec = SegmenterSpec::parse(&format!(
        "model={},labels=road;tree;car",
        model("segmenter.onnx").display()
    ))
    .unwrap();
    let mut seg = OnnxSegmenter::load(&spec, None).unwrap();
    let scene =
        saccade::sim::generate(saccade::sim::Preset::PaperOutdoor, 0, &Default::default()).unwrap();
    let r = std::sync::Arc::new(saccade::run::default_renderer(scene));
    let mut wide = saccade::sim::SimWideCamera::new(r, saccade::components::CameraTiming::WIDE);
    let pano = wide.capture(RigTime::ZERO).unwrap();
    let s = seg.segment(&pano).unwrap();
    // 1440 × 1200 in 4-px cells; each output pixel covers 240 × 200 px.
    assert_eq!((s.map.cols, s.map.rows), (360, 300));
    use saccade::components::Label;
    assert_eq!(s.map.at(10, 10), Label::Road);
    assert_eq!(s.map.at(10, 290), Label::Tree);
    assert_eq!(s.objects.len(), 1);
    let o = &s.objects[0];
    assert_eq!(
        (o.min.to_array(), o.max.to_array()),
        ([960.0, 200.0], [1200.0, 400.0])
    );
    // A search runs with it.
    let out = saccade(&[
        "run",
        "--budget",
        "70",
        "--quiet",
        "--segmenter",
        &format!(
            "onnx:model={},labels=road;tree;car",
            model("segmenter.onnx").display()
        ),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let e = refused(&[
        "--segmenter",
        &format!(
            "onnx:model={},labels=road;tree",
            model("segmenter.onnx").display()
        ),
    ]);
    assert!(e.contains("3 channels and labels= names 2"), "{e}");
}

#[test]
fn the_shipped_detector_needs_no_argument() {
    let out = saccade(&[
        "run",
        "--budget",
        "70",
        "--detector",
        "onnx",
        "--json",
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["detector"], "onnx");
    assert!(v["per_stage"][0]["detections"].as_u64().unwrap() > 0);
}

#[test]
fn the_learned_segmenter_finds_the_targets_the_colour_rule_misses() {
    use saccade::components::WideCamera;
    use saccade::components::segment::Segmenter;
    use saccade::models::onnx::{LearnedSegmenter, PanoramaSpec};
    use saccade::models::vision::BuiltinSegmenter;
    let scene =
        saccade::sim::generate(saccade::sim::Preset::PaperOutdoor, 0, &Default::default()).unwrap();
    let labels = saccade::run::labels_for(&scene);
    let r = std::sync::Arc::new(saccade::run::default_renderer(scene));
    let mut wide =
        saccade::sim::SimWideCamera::new(r.clone(), saccade::components::CameraTiming::WIDE);
    let pano = wide.capture(RigTime::ZERO).unwrap();
    let mut learned =
        LearnedSegmenter::load(&PanoramaSpec::parse("").unwrap(), labels, None).unwrap();
    let ours = learned.segment(&pano).unwrap();
    let colour = BuiltinSegmenter::new(labels).segment(&pano).unwrap();
    assert_eq!(
        ours.map, colour.map,
        "the ground labels are the built-in ones"
    );
    // Targets with an object centred within 0.5° of their visible part.
    let near = |objects: &[saccade::components::segment::PanoramaObject]| {
        r.scene
            .targets
            .iter()
            .filter_map(|t| saccade::sim::visible_box(&r.scene, t, 0.0))
            .filter(|vb| {
                objects.iter().any(|o| {
                    let c = r.wide.wide_to_gaze((o.min + o.max) * 0.5);
                    (c - vb.centre()).length() <= 0.5
                })
            })
            .count()
    };
    let (n_ours, n_colour) = (near(&ours.objects), near(&colour.objects));
    // Measured: 15 of 15 against 7 for the colour rule.
    assert!(n_ours >= 13, "learned objects near {n_ours} of 15 targets");
    assert!(n_ours > n_colour + 4, "{n_ours} against {n_colour}");
    assert!(
        ours.objects
            .iter()
            .all(
                |o| (saccade::models::onnx::panorama::DEFAULT_PANORAMA_SCORE..=1.0)
                    .contains(&o.confidence)
            ),
        "confidences at or above the default score"
    );
}

#[test]
fn each_bad_panorama_model_gets_one_error() {
    let seg = |name: &str| format!("learned:model={}", model(name).display());
    let e = refused(&["--segmenter", &seg("yolov8.onnx")]);
    assert!(
        e.contains("expected one output [1, 5, H/4, W/4]") && e.contains("found `"),
        "{e}"
    );
    let e = refused(&["--segmenter", &seg("bad_input.onnx")]);
    assert!(
        e.contains("expected one input [1, 3, H, W]") && e.contains("[-1, 1, 64, 64]"),
        "{e}"
    );
    let e = refused(&["--segmenter", &seg("missing.onnx")]);
    assert!(
        e.contains("missing.onnx") && e.contains("cannot read it"),
        "{e}"
    );
    // IR 14 is newer than ONNX Runtime 1.31 reads; tract reads it, and
    // finds the outputs are not a panorama model's.
    let e = refused(&["--segmenter", &format!("{},backend=ort", seg("ir14.onnx"))]);
    assert!(e.contains("IR version 14"), "{e}");
    let e = refused(&["--segmenter", &seg("ir14.onnx")]);
    assert!(e.contains("expected one output [1, 5, H/4, W/4]"), "{e}");
    let e = refused(&["--segmenter", "learned:score=2"]);
    assert!(e.contains("score=2 is not a score in [0, 1]"), "{e}");
}

/// An Ultralytics-style export (`imgsz=640`, `batch=1`) on `backend`,
/// keeping `classes`.
fn yolov8_640(backend: &str, classes: &str) -> Result<OnnxDetector, String> {
    let spec = OnnxSpec::onnx(&format!(
        "model={},backend={backend},{classes}",
        model("yolov8_640.onnx").display()
    ))?;
    OnnxDetector::load(&spec, None)
}

#[test]
fn a_fixed_batch_640_export_runs_frame_by_frame_on_both_engines_with_its_class_names() {
    let fs = frames(3);
    let refs: Vec<&Frame> = fs.iter().collect();
    for backend in ["tract", "ort"] {
        // Class names from the model's `names` metadata: person 0,
        // bicycle 1, car 2.
        let mut det =
            yolov8_640(backend, "classes=car,person").unwrap_or_else(|e| panic!("{backend}: {e}"));
        assert_eq!(det.classes(), &[0, 2], "{backend}");
        assert_eq!(det.layout(), Layout::YoloV8);
        assert_eq!(det.engine(), Some(backend));
        // Three frames through a model that takes one at a time.
        let out = det
            .detect(&refs)
            .unwrap_or_else(|e| panic!("{backend}: {e:?}"));
        assert_eq!(out.len(), 3, "{backend}: one list per frame");
        for dets in &out {
            // 640-px input, 224-px frames: coordinates × 224/640 = 0.35.
            // The car (320, 320, 160 × 100) is (84, 94.5)–(140, 129.5);
            // its weaker twin overlaps it by IoU 0.84 and is suppressed;
            // the person (100, 120, 40 × 80) is (28, 28)–(42, 56); the
            // bicycle is not asked for.
            let got = boxes(dets);
            let want = [([84.0, 94.5], [140.0, 129.5]), ([28.0, 28.0], [42.0, 56.0])];
            assert_eq!(got.len(), 2, "{backend}: {got:?}");
            for ((gmin, gmax), (wmin, wmax)) in got.iter().zip(want) {
                for (g, w) in gmin.iter().chain(gmax).zip(wmin.iter().chain(&wmax)) {
                    assert!((g - w).abs() < 1e-3, "{backend}: {got:?}");
                }
            }
            assert!((dets[0].score - 0.9).abs() < 1e-6);
            assert!((dets[1].score - 0.85).abs() < 1e-6);
        }
    }
}

#[test]
fn a_class_the_model_does_not_name_is_refused_with_its_names() {
    let e = yolov8_640("tract", "classes=car,truck").err().unwrap();
    assert!(
        e.contains("no class `truck`") && e.contains("person, bicycle, car"),
        "{e}"
    );
    // A model without names takes indices, and says so for a name.
    let spec = OnnxSpec::onnx(&format!(
        "model={},classes=car",
        model("yolov8.onnx").display()
    ))
    .unwrap();
    let e = OnnxDetector::load(&spec, None).err().unwrap();
    assert!(e.contains("carries no class names"), "{e}");
}

#[test]
fn an_operator_the_built_in_engine_lacks_is_named_and_onnx_runtime_runs_it() {
    let path = model("unsupported_op.onnx");
    let spec = OnnxSpec::onnx(&format!("model={},backend=tract", path.display())).unwrap();
    let e = OnnxDetector::load(&spec, None).err().unwrap();
    assert!(
        e.contains("does not implement the ONNX operator Det") && e.contains("backend=ort"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    // What the error suggests works.
    let mut det = load(&format!("model={},class=2", path.display()));
    let fs = frames(2);
    let refs: Vec<&Frame> = fs.iter().collect();
    let out = det.detect(&refs).unwrap();
    assert_eq!(out[0].len(), 1, "{:?}", out[0]);
    assert!((out[0][0].score - 0.9).abs() < 1e-6);
}
