//! Inference per 224×224 search frame on one core (target ≤ 2.29 ms, the
//! camera's 437 fps), side by side on the built-in engine (tract) and on
//! ONNX Runtime, for the shipped detector (`models/detector.onnx`) and a
//! small convolutional YOLOv8-shaped model (tests/data/onnx/bench_conv.onnx),
//! at batches of 1, 8 and 40 (a stage's frames); then the shipped model's
//! plain sessions at the same batches, which is why the detector runs
//! tract frame by frame, with beside them tract on the model as ONNX lays
//! it out (`nchw`, without the engine's channels-last depthwise
//! convolutions). The columns of a row run in turns, one round of each
//! after the other, so they share the machine's slow and fast seconds (its
//! timings swing by tens of per cent). ONNX Runtime's rows are
//! skipped with the reason when it is not installed
//! (`python3 -m pip install onnxruntime==1.31.1`).
//! Last, the shipped panorama model on a whole panorama through tract in
//! both layouts and ONNX Runtime, which is why the segmenter runs it as
//! the file lays it out (`engine::Layout`).
//! Run: `cargo bench --bench onnx`.

use saccade::components::detect::Detector;
use saccade::components::{CameraTiming, Frame, MirrorMove, RigTime};
use saccade::models::engine::{self, Backend, Layout};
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

/// Per workload, the median over [`ROUNDS`] rounds of about 20 frames in
/// calls of `batch`, ms per frame. The workloads take turns round by round,
/// so a slow second of the machine falls on all of them.
fn medians(batch: usize, work: &mut [&mut dyn FnMut(usize)]) -> Vec<f64> {
    work.iter_mut().for_each(|w| w(0));
    let reps = 20usize.div_ceil(batch);
    let mut rounds = vec![Vec::with_capacity(ROUNDS); work.len()];
    for _ in 0..ROUNDS {
        for (w, r) in work.iter_mut().zip(rounds.iter_mut()) {
            let t = Instant::now();
            for k in 0..reps {
                w(k);
            }
            r.push(t.elapsed().as_secs_f64() / (reps * batch) as f64 * 1e3);
        }
    }
    rounds
        .into_iter()
        .map(|mut r| {
            r.sort_by(f64::total_cmp);
            r[ROUNDS / 2]
        })
        .collect()
}

const ROUNDS: usize = 61;

/// One cell's workload: a call of `batch` frames, given the call's number.
type Work<'a> = Box<dyn FnMut(usize) + 'a>;

/// A row's cells: each loaded workload's median, "—" for one not loaded.
fn row(batch: usize, work: Vec<Option<Work<'_>>>) -> Vec<String> {
    let mut present: Vec<Work<'_>> = Vec::new();
    let loaded: Vec<bool> = work.iter().map(Option::is_some).collect();
    present.extend(work.into_iter().flatten());
    let mut refs: Vec<&mut dyn FnMut(usize)> = present.iter_mut().map(|w| &mut **w as _).collect();
    let mut times = medians(batch, &mut refs).into_iter();
    loaded
        .iter()
        .map(|&l| match l {
            true => format!("{:.3}", times.next().expect("one a workload")),
            false => "—".to_string(),
        })
        .collect()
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
            let refs = &refs;
            let work = loaded
                .iter_mut()
                .map(|d| {
                    d.as_mut().map(|d| {
                        Box::new(move |k: usize| {
                            let start = (k * batch) % (refs.len() - batch + 1);
                            d.detect(&refs[start..start + batch]).expect("detects");
                        }) as Box<dyn FnMut(usize)>
                    })
                })
                .collect();
            let cells = row(batch, work);
            println!("{name:<18} {batch:>5} {:>9} {:>9}", cells[0], cells[1]);
        }
    }
    println!("\nthe shipped model's sessions, whole batches, ms per frame");
    println!(
        "{:<18} {:>5} {:>9} {:>9} {:>9}",
        "model", "batch", "tract", "ort", "nchw"
    );
    let mut sessions: Vec<_> = [Backend::Tract, Backend::Ort]
        .iter()
        .map(|&b| engine::open(b, SHIPPED_MODEL, 1, Layout::ChannelsLastIfDepthwise, None).ok())
        .collect();
    for batch in [1usize, 8, 40] {
        let data = vec![0.5f32; batch * 3 * 224 * 224];
        let shape = [batch, 3, 224, 224];
        let mut work: Vec<Option<Work>> = sessions
            .iter_mut()
            .map(|s| {
                s.as_mut().map(|s| {
                    let data = &data;
                    Box::new(move |_: usize| {
                        s.run(shape, data.clone()).expect("runs");
                    }) as Box<dyn FnMut(usize)>
                })
            })
            .collect();
        work.push(Some(nchw(batch, &data)));
        let cells = row(batch, work);
        println!(
            "{:<18} {batch:>5} {:>9} {:>9} {:>9}",
            "session", cells[0], cells[1], cells[2]
        );
    }
    panorama();
}

/// The shipped panorama model on the wide camera's 1440×1200 panorama, ms:
/// tract as the file lays it out (what the segmenter runs), tract
/// channels-last (what the detector runs), and ONNX Runtime, in turns,
/// median of [`PANORAMA_ROUNDS`].
fn panorama() {
    use saccade::models::onnx::panorama::SHIPPED_PANORAMA_MODEL;
    let (h, w) = (1200usize, 1440usize);
    let data = vec![0.4f32; 3 * h * w];
    let mut sessions: Vec<Option<Box<dyn engine::Session>>> = [
        (Backend::Tract, Layout::AsWritten),
        (Backend::Tract, Layout::ChannelsLastIfDepthwise),
        (Backend::Ort, Layout::AsWritten),
    ]
    .iter()
    .map(|&(b, l)| engine::open(b, SHIPPED_PANORAMA_MODEL, 1, l, None).ok())
    .collect();
    let mut times = vec![Vec::new(); sessions.len()];
    for round in 0..=PANORAMA_ROUNDS {
        for (s, t) in sessions.iter_mut().zip(times.iter_mut()) {
            if let Some(s) = s {
                let start = Instant::now();
                s.run([1, 3, h, w], data.clone()).expect("runs");
                // The first round makes the plans.
                if round > 0 {
                    t.push(start.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
    }
    let cell = |mut t: Vec<f64>| match t.is_empty() {
        true => "—".to_string(),
        false => {
            t.sort_by(f64::total_cmp);
            format!("{:.1}", t[t.len() / 2])
        }
    };
    println!(
        "\nthe shipped panorama model, one 1440×1200 panorama, ms, median of {PANORAMA_ROUNDS}"
    );
    println!(
        "{:>16} {:>16} {:>9}",
        "tract as written", "tract chan-last", "ort"
    );
    let c: Vec<String> = times.into_iter().map(cell).collect();
    println!("{:>16} {:>16} {:>9}", c[0], c[1], c[2]);
}

const PANORAMA_ROUNDS: usize = 9;

/// The shipped detector in tract on `data`, `batch` frames, optimised by
/// tract alone: the layout ONNX gives it, channels first throughout.
fn nchw(batch: usize, data: &[f32]) -> Box<dyn FnMut(usize)> {
    use tract_onnx::prelude::*;
    let plan = tract_onnx::onnx()
        .model_for_read(&mut &SHIPPED_MODEL[..])
        .and_then(|m| m.with_input_fact(0, f32::fact([batch, 3, 224, 224]).into()))
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .expect("tract builds the shipped detector");
    let data = data.to_vec();
    Box::new(move |_| {
        // The same copy of the input a session's run makes.
        let input: Tensor =
            tract_ndarray::Array4::from_shape_vec([batch, 3, 224, 224], data.clone())
                .expect("shape")
                .into();
        plan.run(tvec![input.into()]).expect("runs");
    })
}
