//! Looking closer at single targets: frames centred on hidden cars, the
//! best per-frame box of a missed one, its outputs and raw detections
//! stage by stage, and detector-level recall.

use super::*;

/// Centres a frame on each hidden-in-part static target's visible part and
/// prints what the built-in detector reports there; with a folder, writes
/// the frames with the visible box (green) and detections (red).
pub fn frames(seed: u64, out: Option<&std::path::Path>) {
    use saccade::components::detect::Detector;
    use saccade::components::{CameraTiming, GazeBox, MirrorMove, RigTime};
    let r = setup_for(seed, "builtin", SearchConfig::default()).renderer;
    let mut det = saccade::models::vision::BuiltinDetector::new(labels_for(&r.scene));
    for gt in &r.scene.targets {
        let vis = visible_fraction(&r.scene, gt, 0.0);
        if vis > 0.5 || gt.motion.is_moving() {
            continue;
        }
        let Some(vb) = visible_box(&r.scene, gt, 0.0) else {
            continue;
        };
        let g = vb.centre();
        let still = MirrorMove::still(g, RigTime::ZERO);
        let mut f = r.render_search(&still, RigTime::ZERO, CameraTiming::SEARCH.exposure(), 0);
        let dets = det.detect(&[&f]).expect("detect").remove(0);
        let o = &r.optics;
        let px = |b: GazeBox| GazeBox::new(o.gaze_to_pixel(g, b.min), o.gaze_to_pixel(g, b.max));
        let (vpx, fpx) = (px(vb), px(gt.gaze_box_at(0.0)));
        println!(
            "target {:2} vis {vis:.2} visible px {:?}..{:?}",
            gt.id,
            vpx.min.as_ivec2(),
            vpx.max.as_ivec2()
        );
        for d in &dets {
            let b = GazeBox::new(d.min, d.max);
            println!(
                "    det score {:.2} iou vis {:.2} full {:.2} box {:?}..{:?} σ {:.1?}",
                d.score,
                b.iou(&vpx),
                b.iou(&fpx),
                d.min.as_ivec2(),
                d.max.as_ivec2(),
                d.sigma
            );
        }
        if let Some(dir) = out {
            saccade::picture::draw_box(&mut f, vpx, [0, 255, 0]);
            for d in &dets {
                saccade::picture::draw_box(&mut f, GazeBox::new(d.min, d.max), [255, 0, 0]);
            }
            let path = dir.join(format!("seed{seed}_t{}.png", gt.id));
            saccade::picture::write_png(&path, &f).expect("png");
        }
    }
}
/// Still targets the search missed though frames covered them: how good
/// the best per-frame box was (re-rendered at each covering gaze) against
/// the box the search kept. `diagnose poor DETECTOR SEEDS FIRST`.
pub fn poor_boxes(detector: &str, seeds: u64, first: u64) {
    use saccade::components::{CameraTiming, GazeBox, MirrorMove, RigTime};
    for seed in first..first + seeds {
        let (r, mut search) = default_run(seed, detector);
        let hist = search.app.world().resource::<History>().clone();
        let outs = search.targets();
        let mut det = detector_for(&r.scene, detector);
        for (gt, vb) in still_targets(&r.scene) {
            let kept = outs
                .iter()
                .map(|o| (vb.iou(&o.bbox), o))
                .max_by(|a, b| a.0.total_cmp(&b.0));
            if kept.is_some_and(|(iou, _)| iou >= 0.5) {
                continue;
            }
            let covering: Vec<_> = hist
                .particles
                .iter()
                .filter(|(_, g, _)| r.optics.footprint(*g).expanded(-0.1).contains(vb.centre()))
                .collect();
            if covering.is_empty() {
                continue;
            }
            let mut ious = Vec::new();
            for (_, g, _) in &covering {
                let still = MirrorMove::still(*g, RigTime::ZERO);
                let f = r.render_search(&still, RigTime::ZERO, CameraTiming::SEARCH.exposure(), 0);
                let dets = det.detect(&[&f]).expect("detect").remove(0);
                let best = dets
                    .iter()
                    .filter(|d| d.score >= 0.2)
                    .map(|d| {
                        let b = GazeBox::new(
                            r.optics.refine_to_gaze(*g, d.min),
                            r.optics.refine_to_gaze(*g, d.max),
                        );
                        (b.iou(&vb), d.score, (b.centre() - *g).length())
                    })
                    .max_by(|a, b| a.0.total_cmp(&b.0));
                ious.push(best.unwrap_or((0.0, 0.0, 0.0)));
            }
            let good = ious.iter().filter(|x| x.0 >= 0.5).count();
            let (kiou, kbox) = kept.map_or((0.0, None), |(i, o)| (i, Some(o.bbox)));
            println!(
                "seed {seed} t {:2} vis {:.2} frames {:2} good {:2} best {:.2} kept {:.2} | {}",
                gt.id,
                visible_fraction(&r.scene, gt, 0.0),
                covering.len(),
                good,
                ious.iter().map(|x| x.0).fold(0.0, f64::max),
                kiou,
                ious.iter()
                    .map(|(i, s, d)| format!("{i:.2}/{s:.2}/{d:.2}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            if let Some(b) = kbox {
                println!(
                    "      visible {:.3?}..{:.3?} kept {:.3?}..{:.3?}",
                    vb.min, vb.max, b.min, b.max
                );
            }
        }
    }
}
/// Stage by stage, the output targets whose box touches ground-truth
/// target `id`'s visible box. `diagnose trace DETECTOR SEED ID`.
pub fn trace(detector: &str, seed: u64, id: u32) {
    follow(detector, seed, id, |stage, search, _, vb| {
        for t in search.targets() {
            if t.bbox.expanded(0.05).iou(vb) > 0.0 {
                println!(
                    "stage {stage:2} target {:3} iou {:.2} conf {:.2} obs {} σ {:.3?} box {:.3?}..{:.3?}",
                    t.id,
                    t.bbox.iou(vb),
                    t.confidence,
                    t.observations,
                    t.sigma,
                    t.bbox.min,
                    t.bbox.max
                );
            }
        }
    });
}
/// Stage by stage, the run's own raw detections (in gaze space) whose box
/// touches ground-truth target `id`'s visible box, with the frame's gaze
/// and the box centre's distance from it. `diagnose looks DETECTOR SEED ID`.
pub fn looks(detector: &str, seed: u64, id: u32) {
    use saccade::components::GazeBox;
    follow(detector, seed, id, |stage, search, r, vb| {
        let world = search.app.world_mut();
        let mut rows: Vec<_> = world
            .query::<(&Particle, &Observation, Option<&Detections>)>()
            .iter(world)
            .filter(|(p, _, _)| p.stage == stage)
            .map(|(p, o, d)| (p.index, o.frame.as_ref().map(|f| f.gaze), d.cloned()))
            .collect();
        rows.sort_by_key(|r| r.0);
        for (index, gaze, d) in rows {
            let (Some(g), Some(d)) = (gaze, d) else {
                continue;
            };
            for det in &d.0 {
                let b = GazeBox::new(
                    r.optics.refine_to_gaze(g, det.min),
                    r.optics.refine_to_gaze(g, det.max),
                );
                if b.expanded(0.05).iou(vb) > 0.0 {
                    println!(
                        "stage {stage:2} particle {index:3} gaze {:.3?} iou {:.2} score {:.2} σpx {:.1?} off {:.2}",
                        g,
                        b.iou(vb),
                        det.score,
                        det.sigma,
                        (b.centre() - g).length()
                    );
                }
            }
        }
    });
}
/// Detector-level recall: frames centred on, and 0.3° either side of, each
/// static target's visible part; a hit is a detection with IoU ≥ 0.5 with
/// the visible box (score ≥ 0.2), split by visibility.
pub fn hits(seeds: u64, detector: &str) {
    use saccade::components::{CameraTiming, GazeBox, MirrorMove, RigTime};
    let mut tally = [[0usize; 2]; 2]; // [occluded][hit]
    let mut spurious = 0usize;
    for seed in 0..seeds {
        let r = setup_for(seed, "builtin", SearchConfig::default()).renderer;
        let mut det = detector_for(&r.scene, detector);
        for (gt, vb) in still_targets(&r.scene) {
            let occluded = (visible_fraction(&r.scene, gt, 0.0) <= 0.5) as usize;
            for off in [[0.0, 0.0], [0.3, 0.0], [-0.3, 0.0], [0.0, 0.3], [0.0, -0.3]] {
                let g = vb.centre() + glam::DVec2::from(off);
                let still = MirrorMove::still(g, RigTime::ZERO);
                let f = r.render_search(&still, RigTime::ZERO, CameraTiming::SEARCH.exposure(), 0);
                let dets = det.detect(&[&f]).expect("detect").remove(0);
                let o = &r.optics;
                let vpx = GazeBox::new(o.gaze_to_pixel(g, vb.min), o.gaze_to_pixel(g, vb.max));
                let hit = dets
                    .iter()
                    .any(|d| d.score >= 0.2 && GazeBox::new(d.min, d.max).iou(&vpx) >= 0.5);
                tally[occluded][hit as usize] += 1;
                if !hit && std::env::var_os("SHOW").is_some() {
                    let best = dets
                        .iter()
                        .map(|d| (GazeBox::new(d.min, d.max).iou(&vpx), d.score))
                        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
                    println!(
                        "miss seed {seed} t {:2} occ {occluded} off {off:?} best iou {:.2} score {:.2} ndet {}",
                        gt.id,
                        best.0,
                        best.1,
                        dets.len()
                    );
                }
                let cars: Vec<GazeBox> = r
                    .scene
                    .targets
                    .iter()
                    .filter_map(|t| visible_box(&r.scene, t, 0.0))
                    .map(|b| GazeBox::new(o.gaze_to_pixel(g, b.min), o.gaze_to_pixel(g, b.max)))
                    .collect();
                spurious += dets
                    .iter()
                    .filter(|d| d.score >= 0.2)
                    .filter(|d| cars.iter().all(|c| GazeBox::new(d.min, d.max).iou(c) < 0.1))
                    .count();
            }
        }
    }
    for (k, name) in ["visible", "occluded"].iter().enumerate() {
        let [miss, hit] = tally[k];
        println!(
            "{name:<9} {hit:4} of {:4} frames hit ({:.3})",
            hit + miss,
            hit as f64 / (hit + miss).max(1) as f64
        );
    }
    println!("spurious  {spurious}");
}
