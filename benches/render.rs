//! Rendering cost of the simulated cameras on one core: a 224×224 search
//! frame (target ≤ 0.5 ms) and the 1440×1200 panorama (target ≤ 100 ms).
//! Run: `cargo bench --bench render`.

use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec2;
use saccade::components::{
    CameraTiming, MirrorMove, RigDuration, RigTime, SearchOptics, WideCalibration,
};
use saccade::sim::{Knobs, Preset, SceneRenderer, generate};
use std::hint::black_box;

fn renderer() -> SceneRenderer {
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).expect("preset scene");
    SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default())
}

fn bench_render(c: &mut Criterion) {
    let r = renderer();
    let e = CameraTiming::SEARCH.exposure();
    // A gaze onto the first target, so the frame draws a car, not only ground.
    let on_target = r.scene.targets[0].pose_at(0.0).centre;
    let mut seq = 0u64;
    c.bench_function("search_frame_224_still_on_target", |b| {
        b.iter(|| {
            seq += 1;
            let t = RigTime(seq * 2_288_330);
            let still = MirrorMove::still(on_target, t);
            black_box(r.render_search(&still, t, e, seq))
        })
    });
    c.bench_function("search_frame_224_mirror_settling", |b| {
        b.iter(|| {
            seq += 1;
            let t = RigTime(seq * 2_288_330);
            // The exposure overlaps the last 0.1° of a move: motion blur.
            let mv = MirrorMove {
                from: on_target - DVec2::new(0.1, 0.0),
                to: on_target,
                start: t,
                settled: t + RigDuration(800_000),
            };
            black_box(r.render_search(&mv, t, e, seq))
        })
    });
    let mut group = c.benchmark_group("panorama");
    group.sample_size(20);
    group.bench_function("wide_frame_1440x1200", |b| {
        b.iter(|| {
            seq += 1;
            black_box(r.render_wide(RigTime(seq * 6_666_667), CameraTiming::WIDE.exposure(), seq))
        })
    });
    group.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
