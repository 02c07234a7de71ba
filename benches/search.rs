//! Search costs on one core: the built-in detector per 224×224 frame
//! (target ≤ 1 ms), and the framework's overhead per gaze — compute time
//! less detector, segmenter and render time (target ≤ 50 µs).
//! Run: `cargo bench --bench search`.

use criterion::{Criterion, criterion_group};
use saccade::components::detect::Detector;
use saccade::components::search::{Method, SearchConfig};
use saccade::components::{CameraTiming, MirrorMove, RigTime};
use saccade::models::vision::BuiltinDetector;
use saccade::models::vision::palette::LabelSet;
use saccade::run::{RunSetup, default_renderer, run_search};
use saccade::sim::{Knobs, Preset, generate};
use std::hint::black_box;

fn bench_detector(c: &mut Criterion) {
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).expect("preset");
    let r = default_renderer(scene);
    let e = CameraTiming::SEARCH.exposure();
    // A stage's worth of frames: on each target and between them.
    let frames: Vec<_> = r
        .scene
        .targets
        .iter()
        .flat_map(|t| {
            let g = t.pose_at(0.0).centre;
            [g, g + glam::DVec2::new(0.9, 0.4)]
        })
        .enumerate()
        .map(|(i, g)| {
            r.render_search(
                &MirrorMove::still(g, RigTime::ZERO),
                RigTime(i as u64 * 2_288_330),
                e,
                i as u64,
            )
        })
        .collect();
    let refs: Vec<_> = frames.iter().collect();
    let mut det = BuiltinDetector::new(LabelSet::Outdoor);
    let mut group = c.benchmark_group("detector");
    group.throughput(criterion::Throughput::Elements(refs.len() as u64));
    group.bench_function("builtin_224_batch_of_30", |b| {
        b.iter(|| black_box(det.detect(&refs).expect("detects")))
    });
    group.finish();
}

/// Runs whole searches and prints where the host's time goes.
fn report_overhead() {
    for method in [Method::PpmPs, Method::Mpf] {
        let mut per_gaze = Vec::new();
        let mut det_ms = Vec::new();
        for seed in 0..3 {
            let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).expect("preset");
            let config = SearchConfig {
                method,
                budget: 400,
                ..Default::default()
            };
            let setup = RunSetup::simulated(scene, config);
            let (r, _) = run_search(setup, |_| {}).expect("a run");
            per_gaze.push(r.framework_overhead_per_gaze_time_s * 1e6);
            det_ms.push(r.detector_per_frame_time_s * 1e3);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{:<7} framework overhead {:6.1} µs per gaze, detector {:.3} ms per frame (400 gazes, scene seeds 0–2)",
            method.name(),
            mean(&per_gaze),
            mean(&det_ms)
        );
    }
}

criterion_group!(benches, bench_detector);

fn main() {
    // As the `saccade` binary does.
    saccade::keep_freed_memory();
    report_overhead();
    benches();
    Criterion::default().configure_from_args().final_summary();
}
