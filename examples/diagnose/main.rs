//! Why targets are missed: runs a method on several scene seeds and sorts
//! every ground-truth target into found / never in a frame / seen but not
//! detected / detected with a poor box. A developer's tool:
//! `cargo run --release --example diagnose -- ppm-ps 400 6 [DETECTOR [FIRST_SEED]]`.

mod looks;
mod outputs;

use looks::{frames, hits, looks, poor_boxes, trace};
use outputs::{ap_variants, dump_outputs, false_positives, panorama_objects};
use saccade::models::DEFAULT_DETECTOR;
use saccade::run::*;
use saccade::sim::{Knobs, Preset, generate, visible_box, visible_fraction};
use saccade::source::rig::History;
use saccade_components::search::*;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let text = |k: usize, default: &str| args.get(k).cloned().unwrap_or_else(|| default.into());
    let num = |k: usize, default: u64| args.get(k).and_then(|s| s.parse().ok()).unwrap_or(default);
    match args.first().map(String::as_str) {
        Some("hits") => hits(num(1, 11), &text(2, DEFAULT_DETECTOR)),
        Some("fp") => false_positives(
            &text(1, DEFAULT_DETECTOR),
            num(2, 6),
            num(3, 0),
            text(4, "0.9").parse().expect("a confidence"),
        ),
        Some("dump") => dump_outputs(&text(1, DEFAULT_DETECTOR), num(2, 8), num(3, 100)),
        Some("ap") => ap_variants(&text(1, DEFAULT_DETECTOR), num(2, 8), num(3, 100)),
        Some("poor") => poor_boxes(&text(1, DEFAULT_DETECTOR), num(2, 6), num(3, 100)),
        Some("trace") => trace(&text(1, DEFAULT_DETECTOR), num(2, 0), num(3, 0) as u32),
        Some("looks") => looks(&text(1, DEFAULT_DETECTOR), num(2, 0), num(3, 0) as u32),
        Some("pano") => panorama_objects(&text(1, DEFAULT_DETECTOR), num(2, 11), num(3, 0)),
        Some("frames") => frames(num(1, 0), args.get(2).map(std::path::Path::new)),
        _ => sort_misses(
            Method::from_name(&text(0, "ppm-ps")).expect("a method name"),
            num(1, 400) as u32,
            num(2, 4),
            &text(3, DEFAULT_DETECTOR),
            num(4, 0),
        ),
    }
}

/// Sorts every ground-truth target of scene seeds `first..first + seeds`
/// into found, poor box, never in a frame or not detected.
fn sort_misses(method: Method, budget: u32, seeds: u64, detector: &str, first: u64) {
    let mut tally = std::collections::BTreeMap::new();
    for seed in first..first + seeds {
        let config = SearchConfig {
            method,
            budget,
            ..Default::default()
        };
        let setup = setup_for(seed, detector, config);
        let renderer = setup.renderer.clone();
        let (_, mut search) = run_search(setup, |_| {}).expect("a run");
        let hist = search.app.world().resource::<History>().clone();
        let outs = search.targets();
        for gt in &renderer.scene.targets {
            let vis = visible_fraction(&renderer.scene, gt, 0.0);
            let moving = gt.motion.is_moving();
            let best = outs
                .iter()
                .map(|o| {
                    visible_box(&renderer.scene, gt, o.last_seen.as_secs_f64())
                        .map_or(0.0, |b| b.iou(&o.bbox))
                })
                .fold(0.0, f64::max);
            let covered = hist
                .particles
                .iter()
                .filter(|(_, g, _)| {
                    renderer.optics.footprint(*g).expanded(-0.1).contains(
                        visible_box(&renderer.scene, gt, 0.0)
                            .map_or(gt.pose_at(0.0).centre, |b| b.centre()),
                    )
                })
                .count();
            let kind = if vis <= 0.5 {
                "occluded"
            } else if moving {
                "moving"
            } else {
                "visible"
            };
            let why = if best >= 0.5 {
                "found"
            } else if best > 0.1 {
                "poor box"
            } else if covered == 0 && !moving {
                "never in a frame"
            } else {
                "not detected"
            };
            *tally.entry((kind, why)).or_insert(0) += 1;
            if why != "found" {
                println!(
                    "seed {seed} target {:2} {kind:<8} vis {vis:.2} {why:<16} best IoU {best:.2} frames {covered}",
                    gt.id
                );
            }
        }
    }
    let total: usize = tally.values().sum();
    let found: usize = tally
        .iter()
        .filter(|((_, w), _)| *w == "found")
        .map(|(_, n)| n)
        .sum();
    for ((kind, why), n) in tally {
        println!("{kind:<8} {why:<16} {n}");
    }
    println!(
        "recall {found}/{total} = {:.3}",
        found as f64 / total.max(1) as f64
    );
}

/// A simulated run of `config` on `paper-outdoor` scene `seed` with
/// `detector`.
/// `detector` may name a segmenter too, as `DETECTOR+SEGMENTER`
/// (`builtin+builtin`); the default segmenter otherwise.
fn setup_for(seed: u64, detector: &str, config: SearchConfig) -> RunSetup {
    let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).expect("preset");
    let (detector, segmenter) = detector
        .split_once('+')
        .unwrap_or((detector, saccade::models::DEFAULT_SEGMENTER));
    RunSetup {
        detector: detector.into(),
        segmenter: segmenter.into(),
        ..RunSetup::simulated(scene, config)
    }
}

/// The default search on scene `seed` with `detector`: its renderer (and
/// scene) and the finished search.
fn default_run(seed: u64, detector: &str) -> (std::sync::Arc<saccade::sim::SceneRenderer>, Search) {
    let setup = setup_for(seed, detector, SearchConfig::default());
    let r = setup.renderer.clone();
    let (_, search) = run_search(setup, |_| {}).expect("a run");
    (r, search)
}

/// The registry's detector `spec` for `scene`'s labels.
fn detector_for(
    scene: &saccade::components::Scene,
    spec: &str,
) -> Box<dyn saccade::components::detect::Detector> {
    let ctx = saccade::models::ModelContext {
        labels: labels_for(scene),
        onnxruntime: None,
    };
    let name = spec.split('+').next().unwrap_or(spec);
    saccade::models::ModelRegistry::default()
        .detector(name, &ctx)
        .expect("a detector")
}

/// The still targets with something in view, and their visible boxes.
fn still_targets(
    scene: &saccade::components::Scene,
) -> impl Iterator<Item = (&saccade::components::Target, saccade::components::GazeBox)> {
    scene
        .targets
        .iter()
        .filter(|gt| !gt.motion.is_moving())
        .filter_map(|gt| visible_box(scene, gt, 0.0).map(|vb| (gt, vb)))
}

/// The ground truth whose visible box at `t` overlaps `b` most: (IoU, index);
/// (0, 0) when none does.
fn best_truth(
    scene: &saccade::components::Scene,
    b: &saccade::components::GazeBox,
    t: f64,
) -> (f64, usize) {
    scene
        .targets
        .iter()
        .enumerate()
        .map(|(k, gt)| (visible_box(scene, gt, t).map_or(0.0, |v| v.iou(b)), k))
        .fold((0.0, 0), |a, c| if c.0 > a.0 { c } else { a })
}

/// Runs the default search on scene `seed` one stage at a time and hands
/// each finished stage, with the renderer and ground-truth target `id`'s
/// visible box, to `show`.
fn follow(
    detector: &str,
    seed: u64,
    id: u32,
    mut show: impl FnMut(u32, &mut Search, &saccade::sim::SceneRenderer, &saccade::components::GazeBox),
) {
    let setup = setup_for(seed, detector, SearchConfig::default());
    let r = setup.renderer.clone();
    let gt = r
        .scene
        .targets
        .iter()
        .find(|t| t.id == id)
        .expect("a target id")
        .clone();
    let vb = visible_box(&r.scene, &gt, 0.0).expect("visible");
    println!("visible {:.3?}..{:.3?}", vb.min, vb.max);
    let mut search = build_search(setup).expect("a search");
    let mut stage = 0;
    loop {
        let more = search.step();
        show(stage, &mut search, &r, &vb);
        stage += 1;
        if !more {
            break;
        }
    }
}
