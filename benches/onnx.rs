//! Inference per 224×224 search frame on one core (target ≤ 2.29 ms, the
//! camera's 437 fps), side by side on the built-in engine (tract) and on
//! ONNX Runtime, for the shipped detector (`models/detector.onnx`) and a
//! small convolutional YOLOv8-shaped model (tests/data/onnx/bench_conv.onnx),
//! at batches of 1, 8 and 40 (a stage's frames); then the shipped model's
//! plain sessions at the same batches, which is why the detector runs
//! tract frame by frame. ONNX Runtime's rows are
//! skipped with the reason when it is not installed
//! (`python3 -m pip install onnxruntime==1.31.1`).
//! Run: `cargo bench --bench onnx`.

use saccade::components::detect::Detector;
use saccade::components::{CameraTiming, Frame, MirrorMove, RigTime};
use saccade::models::engine::{self, Backend};
use saccade::models::onnx::detector::SHIPPED_MODEL;
use saccade::models::onnx::{OnnxDetector, OnnxSpec};
use saccade::run::default_renderer;
use saccade::sim::{Knobs, Preset, generate};
use std::time::Instant;

fn frames() -> Vec<Frame> {
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).expect("preset");
    let r = default_renderer(scene);
    let e = CameraTiming::SEARCH.exposure();
    (0..40)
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
        .collect()
}

/// The median over [`ROUNDS`] rounds of `work` on about 80 frames in
/// calls of `batch`, ms per frame (the median, as this machine's timings
/// vary by tens of per cent from one second to the next).
fn median_ms(batch: usize, mut work: impl FnMut(usize)) -> f64 {
    work(0);
    let reps = 80usize.div_ceil(batch);
    let mut rounds: Vec<f64> = (0..ROUNDS)
        .map(|_| {
            let t = Instant::now();
            for k in 0..reps {
                work(k);
            }
            t.elapsed().as_secs_f64() / (reps * batch) as f64 * 1e3
        })
        .collect();
    rounds.sort_by(f64::total_cmp);
    rounds[ROUNDS / 2]
}

const ROUNDS: usize = 7;

fn time(det: &mut OnnxDetector, refs: &[&Frame], batch: usize) -> f64 {
    median_ms(batch, |k| {
        let start = (k * batch) % (refs.len() - batch + 1);
        det.detect(&refs[start..start + batch]).expect("detects");
    })
}

fn main() {
    let frames = frames();
    let refs: Vec<_> = frames.iter().collect();
    let conv = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/onnx/bench_conv.onnx"
    );
    let models = [
        ("shipped detector", String::new()),
        ("bench_conv", format!("model={conv},")),
    ];
    println!("ms per 224×224 frame, one thread, median of {ROUNDS} rounds (target ≤ 2.29 ms)");
    println!("{:<18} {:>5} {:>9} {:>9}", "model", "batch", "tract", "ort");
    for (name, model) in &models {
        let mut loaded = Vec::new();
        for backend in ["tract", "ort"] {
            let spec =
                OnnxSpec::onnx(&format!("{model}backend={backend},threads=1")).expect("spec");
            let t = Instant::now();
            match OnnxDetector::load(&spec, None) {
                Ok(d) => {
                    println!(
                        "{name}: loaded on {backend} in {:.0} ms",
                        t.elapsed().as_secs_f64() * 1e3
                    );
                    loaded.push(Some(d));
                }
                Err(e) => {
                    println!("{name} on {backend}: skipped: {e}");
                    loaded.push(None);
                }
            }
        }
        for batch in [1usize, 8, 40] {
            let cell = |d: &mut Option<OnnxDetector>| match d {
                Some(d) => format!("{:.3}", time(d, &refs, batch)),
                None => "—".to_string(),
            };
            let (a, b) = loaded.split_at_mut(1);
            let (ta, tb) = (cell(&mut a[0]), cell(&mut b[0]));
            println!("{name:<18} {batch:>5} {ta:>9} {tb:>9}");
        }
    }
    println!("\nthe shipped model's sessions, whole batches, ms per frame");
    println!("{:<18} {:>5} {:>9} {:>9}", "model", "batch", "tract", "ort");
    let mut sessions: Vec<_> = [Backend::Tract, Backend::Ort]
        .iter()
        .map(|&b| engine::open(b, SHIPPED_MODEL, 1, None).ok())
        .collect();
    for batch in [1usize, 8, 40] {
        let data = vec![0.5f32; batch * 3 * 224 * 224];
        let mut cells = Vec::new();
        for s in sessions.iter_mut() {
            cells.push(match s {
                Some(s) => {
                    let shape = [batch, 3, 224, 224];
                    let ms = median_ms(batch, |_| {
                        s.run(shape, data.clone()).expect("runs");
                    });
                    format!("{ms:.3}")
                }
                None => "—".to_string(),
            });
        }
        println!(
            "{:<18} {batch:>5} {:>9} {:>9}",
            "session", cells[0], cells[1]
        );
    }
}
