//! The two engines agree: the shipped detector and panorama model run on
//! the same rendered frames through the built-in engine (tract) and ONNX
//! Runtime, and every value of every output differs by at most its
//! output's bound in [`BOUNDS`], about ten times the largest difference
//! measured; the detections decoded from them match in number, score and
//! box. And the default run needs no ONNX Runtime at all.

use saccade::components::detect::Detector;
use saccade::components::{CameraTiming, Frame, MirrorMove, RigTime};
use saccade::models::engine::{self, Backend, Layout, Session};
use saccade::models::onnx::decode::Letterbox;
use saccade::models::onnx::detector::SHIPPED_MODEL;
use saccade::models::onnx::input::letterbox_into;
use saccade::models::onnx::outputs::{Outputs, Values};
use saccade::models::onnx::panorama::SHIPPED_PANORAMA_MODEL;
use saccade::models::onnx::{OnnxDetector, OnnxSpec};
use saccade::run::default_renderer;
use saccade::sim::{Knobs, Preset, SimWideCamera, generate};
use std::sync::Arc;

/// The largest absolute difference allowed between the engines, per
/// output, and (in the comment) the largest measured on this project's
/// machine over the frames below; the tests print theirs.
const BOUNDS: [(&str, f32); 4] = [
    // Detection scores in [0, 1]: 6.9e-7.
    ("scores", 1e-5),
    // Log-variances of the box edges, of order −5 to 5: 8.6e-6.
    ("log_var", 1e-4),
    // Box edges in input pixels, 0 to 224: 1.3e-4 px.
    ("boxes", 1e-3),
    // The panorama model's logits and log edge distances: 2.3e-5.
    ("objects", 1e-4),
];

/// The bound of output `name`.
fn bound(name: &str) -> f32 {
    BOUNDS
        .iter()
        .find(|(n, _)| *n == name)
        .unwrap_or_else(|| panic!("no bound for output `{name}`"))
        .1
}

/// Search frames of scene `seed`: on targets, beside them, and on ground.
fn search_frames(seed: u64) -> Vec<Frame> {
    let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).unwrap();
    let r = default_renderer(scene);
    let e = CameraTiming::SEARCH.exposure();
    (0..12)
        .map(|i| {
            let t = &r.scene.targets[i % r.scene.targets.len()];
            let off = glam::DVec2::new(0.6 * (i / 4) as f64, -0.3 * (i / 4) as f64);
            let g = t.pose_at(0.0).centre + off;
            r.render_search(
                &MirrorMove::still(g, RigTime::ZERO),
                RigTime(i as u64 * 2_288_330),
                e,
                i as u64,
            )
        })
        .collect()
}

fn panorama(seed: u64) -> Frame {
    let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).unwrap();
    let r = Arc::new(default_renderer(scene));
    let mut wide = SimWideCamera::new(r, CameraTiming::WIDE);
    use saccade::components::WideCamera;
    wide.capture(RigTime::ZERO).unwrap()
}

/// The model on both engines, laid out as saccade runs it.
fn both(bytes: &[u8], layout: Layout) -> [Box<dyn Session>; 2] {
    [Backend::Tract, Backend::Ort].map(|b| {
        engine::open(b, bytes, 1, layout, None).unwrap_or_else(|e| panic!("{}: {e}", b.name()))
    })
}

/// The panorama's top-left multiple-of-4 pixels as the panorama model's
/// RGB planes in [0, 1], and their shape.
fn panorama_input(pano: &Frame) -> ([usize; 4], Vec<f32>) {
    let (w, h) = (pano.width as usize / 4 * 4, pano.height as usize / 4 * 4);
    (
        [1, 3, h, w],
        saccade::models::onnx::panorama::planes(pano, w, h),
    )
}

/// A detector input of `frames` search frames, letterboxed to 224×224.
fn detector_input(frames: &[Frame]) -> Vec<f32> {
    let size = 224usize;
    let plane = 3 * size * size;
    let mut data = vec![0f32; frames.len() * plane];
    for (f, input) in frames.iter().zip(data.chunks_exact_mut(plane)) {
        let fit = Letterbox::fit(f.width, f.height, size as u32, size as u32);
        letterbox_into(f, &fit, (size as u32, size as u32), input);
    }
    data
}

/// Checks two runs' outputs have the same names, shapes and types and
/// values within each output's bound; prints each output's largest
/// difference.
fn assert_agree(a: &Outputs, b: &Outputs) {
    assert_eq!(a.0.len(), b.0.len());
    for ((na, sa, va), (nb, sb, vb)) in a.0.iter().zip(&b.0) {
        assert_eq!((na, sa), (nb, sb));
        match (va, vb) {
            (Values::F32(x), Values::F32(y)) => {
                let mut worst = 0f32;
                for (p, q) in x.iter().zip(y) {
                    assert!(p.is_finite() && q.is_finite(), "{na}: {p} against {q}");
                    worst = worst.max((p - q).abs());
                }
                println!("{na} {sa:?}: largest difference {worst:e}");
                assert!(worst <= bound(na), "{na}: the engines differ by {worst}");
            }
            (Values::I64(x), Values::I64(y)) => assert_eq!(x, y, "{na}"),
            _ => panic!("{na}: the engines give different types"),
        }
    }
}

#[test]
fn the_engines_agree_on_every_output_of_the_shipped_detector() {
    let mut sessions = both(SHIPPED_MODEL, Layout::ChannelsLastIfDepthwise);
    let size = 224usize;
    for seed in [0, 7] {
        let frames = search_frames(seed);
        let plane = 3 * size * size;
        let data = detector_input(&frames);
        // The whole batch, and one frame alone (another plan in tract).
        for n in [frames.len(), 1] {
            let shape = [n, 3, size, size];
            let [tract, ort] = &mut sessions;
            let a = tract.run(shape, data[..n * plane].to_vec()).unwrap();
            let b = ort.run(shape, data[..n * plane].to_vec()).unwrap();
            assert_agree(&a, &b);
        }
    }
}

#[test]
fn the_engines_agree_on_every_output_of_the_shipped_panorama_model() {
    let mut sessions = both(SHIPPED_PANORAMA_MODEL, Layout::AsWritten);
    for seed in [0, 7] {
        let (shape, data) = panorama_input(&panorama(seed));
        let [tract, ort] = &mut sessions;
        let a = tract.run(shape, data.clone()).unwrap();
        let b = ort.run(shape, data).unwrap();
        assert_agree(&a, &b);
    }
}

/// Every output value's bits, by output name.
fn bits(o: &Outputs, names: &[String]) -> Vec<Vec<u32>> {
    names
        .iter()
        .map(|n| o.f32(n).unwrap().1.iter().map(|v| v.to_bits()).collect())
        .collect()
}

#[test]
fn tracts_two_layouts_give_the_same_bits_on_both_shipped_models() {
    // The layout is chosen for speed alone (engine::Layout): the detector
    // channels-last, the panorama model as written. Both ways give every
    // output bit for bit, so the choice cannot change a decision.
    let frames = search_frames(0);
    let detector = ([frames.len(), 3, 224, 224], detector_input(&frames));
    let panorama = panorama_input(&panorama(0));
    for (bytes, (shape, data)) in [
        (SHIPPED_MODEL, detector),
        (SHIPPED_PANORAMA_MODEL, panorama),
    ] {
        let outs: Vec<Vec<Vec<u32>>> = [Layout::AsWritten, Layout::ChannelsLastIfDepthwise]
            .into_iter()
            .map(|layout| {
                let mut s = engine::open(Backend::Tract, bytes, 1, layout, None).unwrap();
                let names: Vec<String> = s.outputs().iter().map(|o| o.name.clone()).collect();
                bits(&s.run(shape, data.clone()).unwrap(), &names)
            })
            .collect();
        assert!(outs[0].iter().all(|o| !o.is_empty()));
        assert!(outs[0] == outs[1], "the layouts disagree on {shape:?}");
    }
}

#[test]
fn the_engines_give_the_same_detections() {
    let frames = search_frames(3);
    let refs: Vec<&Frame> = frames.iter().collect();
    let detect = |backend: &str| {
        let spec = OnnxSpec::learned(&format!("backend={backend}")).unwrap();
        let mut d = OnnxDetector::load(&spec, None).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(d.engine(), Some(backend));
        d.detect(&refs).unwrap()
    };
    let (a, b) = (detect("tract"), detect("ort"));
    let mut count = 0;
    for (fa, fb) in a.iter().zip(&b) {
        assert_eq!(fa.len(), fb.len(), "{fa:?} against {fb:?}");
        for (da, db) in fa.iter().zip(fb) {
            count += 1;
            assert!((da.score - db.score).abs() <= 1e-5, "{da:?} {db:?}");
            for k in 0..2 {
                assert!((da.min[k] - db.min[k]).abs() <= 1e-3, "{da:?} {db:?}");
                assert!((da.max[k] - db.max[k]).abs() <= 1e-3, "{da:?} {db:?}");
            }
        }
    }
    assert!(count > 0, "the frames on targets give detections");
}

#[test]
fn the_default_run_needs_no_onnx_runtime() {
    // ONNX Runtime made impossible to find: a path that is not there comes
    // before every other way of finding it.
    let missing = "/nonexistent/libonnxruntime.so";
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_saccade"))
            .args(args)
            .env("SACCADE_ONNXRUNTIME", missing)
            .output()
            .unwrap()
    };
    let o = run(&["run", "--budget", "104", "--quiet", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["detector"], "learned");
    assert_eq!(v["segmenter"], "learned");
    assert_eq!(v["detector_engine"], "tract");
    assert_eq!(v["segmenter_engine"], "tract");
    assert!(v["recall"].as_f64().unwrap() > 0.0);
    // Asking for ONNX Runtime then fails, saying how to install it.
    let o = run(&[
        "run",
        "--budget",
        "104",
        "--detector",
        "learned:backend=ort",
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains(missing) && e.contains("pip install"), "{e}");
}

#[test]
fn frames_detected_one_at_a_time_give_the_batchs_detections_bit_for_bit() {
    // Detect hands the detector's worker one frame at a time as Acquire
    // takes them (DESIGN §5); recordings made when a stage was one batch
    // must still verify, so each frame's detections cannot depend on the
    // batch it came in.
    let frames = search_frames(5);
    let refs: Vec<&Frame> = frames.iter().collect();
    for backend in ["tract", "ort"] {
        let spec = OnnxSpec::learned(&format!("backend={backend}")).unwrap();
        let mut d = OnnxDetector::load(&spec, None).unwrap_or_else(|e| panic!("{e}"));
        let batch = d.detect(&refs).unwrap();
        let single: Vec<_> = refs
            .iter()
            .map(|f| d.detect(&[*f]).unwrap().remove(0))
            .collect();
        assert_eq!(batch.len(), single.len());
        let mut count = 0;
        for (b, s) in batch.iter().zip(&single) {
            assert_eq!(b.len(), s.len(), "{backend}: {b:?} against {s:?}");
            for (x, y) in b.iter().zip(s) {
                count += 1;
                assert_eq!(
                    x.score.to_bits(),
                    y.score.to_bits(),
                    "{backend}: {x:?} {y:?}"
                );
                assert_eq!(x.min, y.min, "{backend}");
                assert_eq!(x.max, y.max, "{backend}");
                for k in 0..4 {
                    assert_eq!(x.sigma[k].to_bits(), y.sigma[k].to_bits(), "{backend}");
                }
            }
        }
        assert!(
            count > 0,
            "{backend}: the frames on targets give detections"
        );
    }
}

/// tract runs without its AVX-512 kernels, which sum in another order than
/// the AVX2/FMA ones every x86_64 machine has: the shipped detector scores
/// a few ulp apart on an AVX-512 CPU, and a recording made elsewhere would
/// not verify from its frames (on such a CPU `the_shipped_replays_verify`
/// in tests/replay.rs fails without this). A `TRACT_CPU_ISA` in the
/// environment is the user's to set.
#[test]
fn tract_keeps_to_the_kernels_every_x86_64_machine_has() {
    engine::open(
        Backend::Tract,
        SHIPPED_MODEL,
        1,
        Layout::ChannelsLastIfDepthwise,
        None,
    )
    .unwrap();
    let isa = tract_linalg::knobs::TRACT_CPU_ISA.get();
    match std::env::var("TRACT_CPU_ISA") {
        Ok(own) => assert_eq!(isa, Some(own)),
        Err(_) => assert_eq!(
            isa.as_deref(),
            Some(saccade::models::engine::tract::PORTABLE_ISA)
        ),
    }
}
