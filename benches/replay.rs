//! Replay speed: rig time covered over host time (target ≥ 50×), for the
//! default run (paper-outdoor, ppm-ps, 400 gazes) recorded with every
//! search frame, replayed with `--verify` and no scene. Prints where the
//! time goes. Run: `cargo bench --bench replay`.

use saccade::components::search::SearchConfig;
use saccade::recording::ImageMode;
use saccade::recording::load::Recording;
use saccade::run::recorder_for;
use saccade::run::replay::{ReplayOptions, replay};
use saccade::run::{RunSetup, default_renderer, run_search};
use saccade::sim::{Knobs, Preset, generate};
use saccade::timing::HostTimes;
use std::sync::Arc;
use std::time::Instant;

fn main() {
    saccade::keep_freed_memory();
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).expect("preset");
    let setup = RunSetup::on(Arc::new(default_renderer(scene)), SearchConfig::default());
    let path = std::env::temp_dir().join(format!("saccade-bench-{}.mcap", std::process::id()));
    let recorder = recorder_for(&path, &setup, ImageMode::All).expect("creates");
    let setup = RunSetup {
        recorder: Some(recorder),
        ..setup
    };
    let (run, _) = run_search(setup, |_| {}).expect("runs");
    let bytes = std::fs::read(&path).expect("reads");
    std::fs::remove_file(&path).ok();
    let options = ReplayOptions {
        verify: true,
        without_scene: true,
        ..Default::default()
    };
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let recording = Arc::new(Recording::read(&bytes).expect("a recording"));
        let read = t.elapsed().as_secs_f64();
        let (r, search) = replay(recording, &options, |_| {}).expect("replays");
        assert!(r.verified, "{r:?}");
        let total = t.elapsed().as_secs_f64();
        let times = &search.times;
        let detector = HostTimes::secs(&times.detector_ns);
        let segmenter = HostTimes::secs(&times.segmenter_ns);
        println!(
            "replay: {:.3} s of rig time ({} gazes, {:.1} MB file) in {:.3} s: read {:.3} s, \
             stages {:.3} s (detector {:.3} s, segmenter {:.3} s, rest {:.3} s) — ×{:.1} rig time (target ≥ 50×)",
            r.rig_time_s,
            r.gazes,
            bytes.len() as f64 / 1e6,
            total,
            read,
            r.compute_time_s,
            detector,
            segmenter,
            r.compute_time_s - detector - segmenter,
            r.rig_time_s / total
        );
        best = best.min(total);
    }
    println!(
        "replay best: ×{:.1} rig time (the recorded run: {:.3} s of compute)",
        run.rig_time_s / best,
        run.compute_time_s
    );
}
