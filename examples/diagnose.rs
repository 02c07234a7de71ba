//! Why targets are missed: runs a method on several scene seeds and sorts
//! every ground-truth target into found / never in a frame / seen but not
//! detected / detected with a poor box. A developer's tool:
//! `cargo run --release --example diagnose -- ppm-ps 400 6`.

use saccade::engine::*;
use saccade::sim::{Knobs, Preset, generate, visible_fraction};
use saccade_components::search::*;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let method = Method::from_name(args.get(1).map(String::as_str).unwrap_or("ppm-ps"))
        .expect("a method name");
    let budget: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(400);
    let seeds: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(4);
    let mut tally = std::collections::BTreeMap::new();
    for seed in 0..seeds {
        let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).expect("preset");
        let setup = RunSetup::simulated(
            scene,
            SearchConfig {
                method,
                budget,
                ..Default::default()
            },
        );
        let renderer = setup.renderer.clone();
        let (_, mut search) = run_search(setup, |_| {}).expect("a run");
        let hist = search.app.world().resource::<History>().clone();
        let outs = search.targets();
        for gt in &renderer.scene.targets {
            let vis = visible_fraction(&renderer.scene, gt, 0.0);
            let moving = gt.motion.is_moving();
            let best = outs
                .iter()
                .map(|o| gt.gaze_box_at(o.last_seen.as_secs_f64()).iou(&o.bbox))
                .fold(0.0, f64::max);
            let covered = hist
                .particles
                .iter()
                .filter(|(_, g, _)| {
                    renderer
                        .optics
                        .footprint(*g)
                        .expanded(-0.1)
                        .contains(gt.pose_at(0.0).centre)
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
    for ((kind, why), n) in tally {
        println!("{kind:<8} {why:<16} {n}");
    }
}
