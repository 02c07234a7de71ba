//! ONNX inference per 224×224 search frame on one core (target ≤ 2.29 ms,
//! the camera's 437 fps), batched as a stage's frames are, with a small
//! convolutional YOLOv8-shaped model (tests/data/onnx/bench_conv.onnx).
//! Needs ONNX Runtime (`python3 -m pip install onnxruntime==1.31.1`).
//! Run: `cargo bench --bench onnx`.

use saccade::components::detect::Detector;
use saccade::components::{CameraTiming, MirrorMove, RigTime};
use saccade::models::onnx::{OnnxDetector, OnnxSpec};
use saccade::run::default_renderer;
use saccade::sim::{Knobs, Preset, generate};
use std::time::Instant;

fn main() {
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/onnx/bench_conv.onnx"
    );
    let spec = OnnxSpec::parse(&format!("model={model},threads=1")).expect("spec");
    let mut det = match OnnxDetector::load(&spec, None) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("onnx bench skipped: {e}");
            return;
        }
    };
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).expect("preset");
    let r = default_renderer(scene);
    let e = CameraTiming::SEARCH.exposure();
    let frames: Vec<_> = (0..40)
        .map(|i| {
            let t = &r.scene.targets[i % r.scene.targets.len()];
            let g = t.pose_at(0.0).centre + glam::DVec2::new(0.1 * (i / 10) as f64, 0.0);
            r.render_search(
                &MirrorMove::still(g, RigTime::ZERO),
                RigTime(i as u64 * 2_288_330),
                e,
                i as u64,
            )
        })
        .collect();
    let refs: Vec<_> = frames.iter().collect();
    for batch in [40usize, 8, 1] {
        det.detect(&refs[..batch]).expect("warm-up");
        let reps = 200 / batch;
        let t = Instant::now();
        for k in 0..reps {
            let start = (k * batch) % (40 - batch + 1);
            det.detect(&refs[start..start + batch]).expect("detects");
        }
        let per = t.elapsed().as_secs_f64() / (reps * batch) as f64;
        println!(
            "onnx bench_conv, batch of {batch:2}: {:.3} ms per 224×224 frame, one intra-op thread (target ≤ 2.29 ms)",
            per * 1e3
        );
    }
}
