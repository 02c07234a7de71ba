//! Replay speed, side by side: rig time covered over host time for the
//! default run (paper-outdoor, ppm-ps, 400 gazes, the default learned pair)
//! recorded with every search frame, replayed with `--verify` and no scene
//! `--from acquire` (the detector and segmenter run again; target: at least
//! as fast as the live run's compute, reading the file ≤ 10 % of it) and
//! `--from detect` (the recorded detections and segmentations stand in;
//! target ≥ 50× rig time). The two take turns, five rounds each; the best
//! round of each is summed up. Then `--start STAGE` on a 20-stage run (824
//! gazes, every frame kept): a full `--from acquire --verify` replay and
//! replays begun at stages 10, 15, 17 and 19, in turns, three rounds, the
//! best of each (target: under a fifth of the full replay's time).
//! Run: `cargo bench --bench replay`.

use saccade::components::search::SearchConfig;
use saccade::recording::ImageMode;
use saccade::recording::load::Recording;
use saccade::run::recorder_for;
use saccade::run::replay::{ReplayFrom, ReplayOptions, replay};
use saccade::run::{RunSetup, default_renderer, run_search};
use saccade::sim::{Knobs, Preset, generate};
use saccade::timing::HostTimes;
use std::sync::Arc;
use std::time::Instant;

/// One replay's times, seconds.
struct Times {
    read: f64,
    stages: f64,
    models: f64,
    rig: f64,
}

fn replay_once(bytes: &[u8], from: ReplayFrom) -> Times {
    replay_from(bytes, from, None)
}

fn replay_from(bytes: &[u8], from: ReplayFrom, start: Option<u32>) -> Times {
    let options = ReplayOptions {
        from,
        start,
        verify: true,
        without_scene: true,
        ..Default::default()
    };
    let t = Instant::now();
    let recording = Recording::read_with(bytes, from == ReplayFrom::Acquire).expect("a recording");
    let read = t.elapsed().as_secs_f64();
    let (r, search) = replay(Arc::new(recording), &options, |_| {}).expect("replays");
    assert!(r.verified, "{r:?}");
    let times = &search.times;
    Times {
        read,
        stages: r.compute_time_s,
        models: HostTimes::secs(&times.detector_ns) + HostTimes::secs(&times.segmenter_ns),
        rig: r.rig_time_s,
    }
}

fn main() {
    saccade::keep_freed_memory();
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).expect("preset");
    let setup = RunSetup::on(Arc::new(default_renderer(scene)), SearchConfig::default());
    let path = std::env::temp_dir().join(format!("saccade-bench-{}.mcap", std::process::id()));
    let recorder =
        recorder_for(&path, &setup, ImageMode::All, Default::default()).expect("creates");
    let setup = RunSetup {
        recorder: Some(recorder),
        ..setup
    };
    let (run, search) = run_search(setup, |_| {}).expect("runs");
    // The live run's compute, less the simulator's rendering and scoring (a
    // rig's cameras deliver the frames; a replay reads them) and the
    // writing of the recording.
    let t = &search.times;
    let sim = HostTimes::secs(&t.render_ns)
        + HostTimes::secs(&t.scoring_ns)
        + HostTimes::secs(&t.recording_ns);
    let live = run.compute_time_s - sim;
    let bytes = std::fs::read(&path).expect("reads");
    std::fs::remove_file(&path).ok();
    let lean = lean_recording(&path);
    println!(
        "the run: {:.3} s of rig time, {} gazes, {:.1} MB file; live compute {:.3} s \
         ({:.3} s less rendering, scoring and recording)",
        run.rig_time_s,
        run.particles_used,
        bytes.len() as f64 / 1e6,
        run.compute_time_s,
        live
    );
    println!(
        "{:<8} {:>6} {:>8} {:>8} {:>8} {:>8} {:>9}",
        "from", "round", "read s", "stages s", "models s", "total s", "×rig time"
    );
    let mut best = [f64::INFINITY; 2];
    let mut read_best = [f64::INFINITY; 2];
    for round in 0..5 {
        for (k, from) in [ReplayFrom::Acquire, ReplayFrom::Detect]
            .into_iter()
            .enumerate()
        {
            let t = replay_once(&bytes, from);
            let total = t.read + t.stages;
            println!(
                "{:<8} {round:>6} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>9.1}",
                format!("{from:?}").to_lowercase(),
                t.read,
                t.stages,
                t.models,
                total,
                t.rig / total
            );
            best[k] = best[k].min(total);
            read_best[k] = read_best[k].min(t.read);
        }
    }
    println!(
        "best: --from acquire ×{:.1} rig time ({:.3} s, of which reading {:.3} s = {:.0} % of the \
         live compute; target: total ≤ live compute {:.3} s, reading ≤ 10 %)",
        run.rig_time_s / best[0],
        best[0],
        read_best[0],
        100.0 * read_best[0] / live,
        live
    );
    println!(
        "best: --from detect ×{:.1} rig time ({:.3} s, of which reading {:.3} s; target ≥ 50×); \
         the stages alone ×{:.1}",
        run.rig_time_s / best[1],
        best[1],
        read_best[1],
        run.rig_time_s / (best[1] - read_best[1])
    );
    let mut lean_best = f64::INFINITY;
    let mut lean_read = f64::INFINITY;
    for _ in 0..5 {
        let t = replay_once(&lean, ReplayFrom::Detect);
        lean_best = lean_best.min(t.read + t.stages);
        lean_read = lean_read.min(t.read);
    }
    println!(
        "best: --from detect of the same run recorded with --record-images none ({:.1} MB): \
         ×{:.1} rig time ({:.3} s, of which reading {:.3} s)",
        lean.len() as f64 / 1e6,
        run.rig_time_s / lean_best,
        lean_best,
        lean_read
    );
    starts(&path);
}

/// `--start` against a full replay on a 20-stage run.
fn starts(path: &std::path::Path) {
    let config = SearchConfig {
        budget: 824,
        ..Default::default()
    };
    let bytes = recording(path, config, ImageMode::All);
    let starts = [None, Some(10), Some(15), Some(17), Some(19)];
    let mut best = [(f64::INFINITY, f64::INFINITY); 5];
    for _ in 0..3 {
        for (k, start) in starts.iter().enumerate() {
            let t = replay_from(&bytes, ReplayFrom::Acquire, *start);
            best[k].0 = best[k].0.min(t.read + t.stages);
            best[k].1 = best[k].1.min(t.stages);
        }
    }
    println!(
        "--start on a 20-stage run ({:.1} MB, every frame), --from acquire --verify, best of 3:",
        bytes.len() as f64 / 1e6
    );
    for (k, start) in starts.iter().enumerate() {
        let name = start.map_or("the whole replay".to_string(), |s| format!("--start {s}"));
        println!(
            "  {name:<18} {:.3} s with reading ({:.0} % of the whole), {:.3} s without ({:.0} %)",
            best[k].0,
            100.0 * best[k].0 / best[0].0,
            best[k].1,
            100.0 * best[k].1 / best[0].1
        );
    }
}

/// The same run recorded without search frames.
fn lean_recording(path: &std::path::Path) -> Vec<u8> {
    recording(path, SearchConfig::default(), ImageMode::None)
}

/// The default run on paper-outdoor 0 with `config`, recorded with `images`.
fn recording(path: &std::path::Path, config: SearchConfig, images: ImageMode) -> Vec<u8> {
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).expect("preset");
    let setup = RunSetup::on(Arc::new(default_renderer(scene)), config);
    let recorder = recorder_for(path, &setup, images, Default::default()).expect("creates");
    let setup = RunSetup {
        recorder: Some(recorder),
        ..setup
    };
    run_search(setup, |_| {}).expect("runs");
    let bytes = std::fs::read(path).expect("reads");
    std::fs::remove_file(path).ok();
    bytes
}
