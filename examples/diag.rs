use saccade::engine::*;
use saccade::registry::ModelRegistry;
use saccade::sim::{Knobs, Preset, SimFaults, generate};
use saccade_components::search::*;
use std::sync::Arc;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let method = Method::from_name(args.get(1).map(String::as_str).unwrap_or("ppm-ps")).unwrap();
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).unwrap();
    let labels = labels_for(&scene);
    let renderer = Arc::new(default_renderer(scene));
    let setup = RunSetup {
        config: SearchConfig {
            method,
            ..Default::default()
        },
        renderer: renderer.clone(),
        faults: SimFaults::default(),
        detector: "builtin".into(),
        segmenter: "builtin".into(),
        labels,
        registry: ModelRegistry::default(),
    };
    let mut search = build_search(setup).unwrap();
    search.step();
    {
        let world = search.app.world_mut();
        let mut regions: Vec<Region> = world.query::<&Region>().iter(world).cloned().collect();
        regions.sort_by(|a, b| b.x_r.total_cmp(&a.x_r));
        let mut by_label = std::collections::BTreeMap::new();
        for r in &regions {
            let e = by_label.entry(r.label).or_insert((0usize, 0.0, 0.0, 0.0));
            e.0 += 1;
            e.1 += r.p_area;
            e.2 += r.f;
            e.3 += r.x_r;
        }
        for (l, (n, a, f, x)) in by_label {
            println!(
                "{:<10} regions {n:4} area {a:.3} F {f:.3} x_r {x:.1}",
                l.name()
            );
        }
        let objs: Vec<ObjectRegion> = world
            .query::<&ObjectRegion>()
            .iter(world)
            .cloned()
            .collect();
        println!(
            "objects {}: {:?}",
            objs.len(),
            objs.iter()
                .map(|o| (o.confidence * 100.0).round() / 100.0)
                .collect::<Vec<_>>()
        );
    }
    let mut origins = std::collections::BTreeMap::new();
    for p in search.particles() {
        *origins
            .entry(
                format!("{:?}", p.origin)
                    .split('(')
                    .next()
                    .unwrap()
                    .to_string(),
            )
            .or_insert(0) += 1;
    }
    println!("stage 0 origins {origins:?}");
    while search.step() {
        let mut origins = std::collections::BTreeMap::new();
        for p in search.particles() {
            *origins
                .entry(
                    format!("{:?}", p.origin)
                        .split('(')
                        .next()
                        .unwrap()
                        .to_string(),
                )
                .or_insert(0) += 1;
        }
        println!("stage {} origins {origins:?}", search.progress().stage - 1);
    }
    let hist = search.app.world().resource::<History>().clone();
    let outs = search.targets();
    for gt in &renderer.scene.targets {
        let vis = saccade::sim::visible_fraction(&renderer.scene, gt, 0.0);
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
        let best = outs
            .iter()
            .map(|o| gt.gaze_box_at(o.last_seen.as_secs_f64()).iou(&o.bbox))
            .fold(0.0, f64::max);
        println!(
            "gt {:2} {:?} vis {vis:.2} speed {:.1} covered {covered:3} best iou {best:.2}",
            gt.id,
            gt.size,
            gt.motion.speed_dps()
        );
    }
    for t in outs.iter().filter(|_| false) {
        println!(
            "target {:3} conf {:.2} obs {} pano {} v {:.1} sigma {:.3}",
            t.id,
            t.confidence,
            t.observations,
            t.from_panorama,
            t.velocity.length(),
            t.sigma.max_element()
        );
    }
}
