//! Why targets are missed: runs a method on several scene seeds and sorts
//! every ground-truth target into found / never in a frame / seen but not
//! detected / detected with a poor box. A developer's tool:
//! `cargo run --release --example diagnose -- ppm-ps 400 6 [DETECTOR [FIRST_SEED]]`.

use saccade::run::*;
use saccade::source::rig::History;
use saccade::sim::{Knobs, Preset, generate, visible_box, visible_fraction};
use saccade_components::search::*;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let text = |k: usize, default: &str| args.get(k).cloned().unwrap_or_else(|| default.into());
    let num = |k: usize, default: u64| args.get(k).and_then(|s| s.parse().ok()).unwrap_or(default);
    match args.first().map(String::as_str) {
        Some("hits") => hits(num(1, 11), &text(2, "builtin")),
        Some("fp") => false_positives(
            &text(1, "builtin"),
            num(2, 6),
            num(3, 0),
            text(4, "0.9").parse().expect("a confidence"),
        ),
        Some("dump") => dump_outputs(&text(1, "builtin"), num(2, 8), num(3, 100)),
        Some("ap") => ap_variants(&text(1, "builtin"), num(2, 8), num(3, 100)),
        Some("poor") => poor_boxes(&text(1, "builtin"), num(2, 6), num(3, 100)),
        Some("trace") => trace(&text(1, "builtin"), num(2, 0), num(3, 0) as u32),
        Some("looks") => looks(&text(1, "builtin"), num(2, 0), num(3, 0) as u32),
        Some("pano") => panorama_objects(&text(1, "builtin"), num(2, 11), num(3, 0)),
        Some("frames") => frames(num(1, 0), args.get(2).map(std::path::Path::new)),
        _ => sort_misses(
            Method::from_name(&text(0, "ppm-ps")).expect("a method name"),
            num(1, 400) as u32,
            num(2, 4),
            &text(3, "builtin"),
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
/// (`onnx+learned`).
fn setup_for(seed: u64, detector: &str, config: SearchConfig) -> RunSetup {
    let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).expect("preset");
    let (detector, segmenter) = detector.split_once('+').unwrap_or((detector, "builtin"));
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

/// One JSON line per output target of scene seeds `first..first + seeds`:
/// what ranking sees (confidence, σ, looks, size), its box, time and
/// speed, the ground truths it overlaps at IoU ≥ 0.5, its best IoU with
/// any, and how far the nearest truth, distractor and occluder lie, so
/// ranking rules (`scripts/ranking_study.py`) and what AP loses to
/// (`scripts/ap_costs.py`) can be studied offline. Each scene's line gives
/// its truths' speeds. `diagnose dump DETECTOR SEEDS FIRST`.
fn dump_outputs(detector: &str, seeds: u64, first: u64) {
    use serde_json::json;
    for seed in first..first + seeds {
        let (r, mut search) = default_run(seed, detector);
        let speeds: Vec<f64> = r
            .scene
            .targets
            .iter()
            .map(|gt| gt.motion.speed_dps())
            .collect();
        println!(
            "{}",
            json!({"seed": seed, "truths": r.scene.targets.len(), "speeds": speeds})
        );
        for o in search.targets() {
            let t = o.last_seen.as_secs_f64();
            let visible: Vec<Option<saccade::components::GazeBox>> = r
                .scene
                .targets
                .iter()
                .map(|gt| visible_box(&r.scene, gt, t))
                .collect();
            let ious: Vec<f64> = visible
                .iter()
                .map(|v| v.map_or(0.0, |b| b.iou(&o.bbox)))
                .collect();
            let matches: Vec<(usize, f64)> = ious
                .iter()
                .copied()
                .enumerate()
                .filter(|(_, iou)| *iou >= 0.5)
                .collect();
            let best_iou = ious.iter().copied().fold(0.0, f64::max);
            let near = visible
                .iter()
                .flatten()
                .map(|b| (b.centre() - o.bbox.centre()).length())
                .fold(f64::INFINITY, f64::min);
            let c = o.bbox.centre();
            let distractor = r
                .scene
                .distractors
                .iter()
                .map(|d| {
                    (
                        (d.shape.bounds().centre() - c).length(),
                        format!("{:?}", d.kind),
                    )
                })
                .fold((f64::INFINITY, String::new()), |a, b| {
                    if b.0 < a.0 { b } else { a }
                });
            let occluder = r
                .scene
                .occluders
                .iter()
                .map(|d| (d.shape.bounds().centre() - c).length())
                .fold(f64::INFINITY, f64::min);
            let size = o.bbox.size();
            let row = json!({
                "seed": seed,
                "id": o.id,
                "conf": o.confidence,
                "score": o.output_score(),
                "obs": o.observations,
                "sigma": o.sigma.max_element(),
                "first_sigma": o.first_sigma.max_element(),
                "pano": o.from_panorama,
                "w": size.x,
                "h": size.y,
                "box": [o.bbox.min.x, o.bbox.min.y, o.bbox.max.x, o.bbox.max.y],
                "t": t,
                "speed": o.velocity.length(),
                "matches": matches,
                "best_iou": best_iou,
                "near": near,
                "distractor": distractor,
                "occluder": occluder,
            });
            println!("{row}");
        }
    }
}

/// What AP counts against: the output targets in confidence order, each a
/// hit (first match of a truth), a duplicate of a truth already matched, a
/// poor box or spurious; prints each false positive at or above `shown`.
/// `diagnose fp DETECTOR SEEDS [FIRST [SHOWN]]`.
fn false_positives(detector: &str, seeds: u64, first: u64, shown: f64) {
    let mut tally = std::collections::BTreeMap::new();
    for seed in first..first + seeds {
        let (r, mut search) = default_run(seed, detector);
        let mut outs = search.targets();
        outs.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
        let mut matched = vec![false; r.scene.targets.len()];
        for o in &outs {
            let t = o.last_seen.as_secs_f64();
            let (best, k) = best_truth(&r.scene, &o.bbox, t);
            let kind = if best >= 0.5 && !matched[k] {
                matched[k] = true;
                "hit"
            } else if best >= 0.5 {
                "duplicate"
            } else if best > 0.1 {
                "poor box"
            } else {
                "spurious"
            };
            let band = if o.confidence >= 0.9 {
                "conf ≥ 0.9"
            } else if o.confidence >= 0.5 {
                "conf 0.5–0.9"
            } else {
                "conf < 0.5"
            };
            if kind == "spurious" && o.confidence >= shown {
                let size = o.bbox.max - o.bbox.min;
                println!(
                    "seed {seed} spurious target {} conf {:.2} observations {} size {:.2}×{:.2}° best IoU {best:.2} with truth {}, {:.2}° from the nearest truth",
                    o.id,
                    o.confidence,
                    o.observations,
                    size.x,
                    size.y,
                    r.scene.targets[k].id,
                    r.scene
                        .targets
                        .iter()
                        .filter_map(|gt| visible_box(&r.scene, gt, o.last_seen.as_secs_f64()))
                        .map(|b| (b.centre() - o.bbox.centre()).length())
                        .fold(f64::INFINITY, f64::min)
                );
            }
            *tally.entry((kind, band, o.from_panorama)).or_insert(0) += 1;
        }
    }
    for ((kind, band, pano), n) in tally {
        println!(
            "{kind:<10} {band:<13} {} {n}",
            if pano { "panorama" } else { "search  " }
        );
    }
}

/// Centres a frame on each hidden-in-part static target's visible part and
/// prints what the built-in detector reports there; with a folder, writes
/// the frames with the visible box (green) and detections (red).
fn frames(seed: u64, out: Option<&std::path::Path>) {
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
fn poor_boxes(detector: &str, seeds: u64, first: u64) {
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

/// Stage by stage, the output targets whose box touches ground-truth
/// target `id`'s visible box. `diagnose trace DETECTOR SEED ID`.
fn trace(detector: &str, seed: u64, id: u32) {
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
fn looks(detector: &str, seed: u64, id: u32) {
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
fn hits(seeds: u64, detector: &str) {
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

/// AP of the same outputs under other rankings: by confidence alone, by
/// `Target::output_score` (what reports use), and a few alternatives, on
/// scene seeds FIRST.. (100 by default, away from the report seeds).
/// `diagnose ap DETECTOR SEEDS [FIRST]`.
fn ap_variants(detector: &str, seeds: u64, first: u64) {
    use saccade::eval::{Output, average_precision, recall};
    use saccade_components::search::Target;
    type Rank = fn(&Target) -> Option<f64>;
    let ranks: [(&str, Rank); 6] = [
        ("confidence", |t| Some(t.confidence)),
        ("output score", |t| Some(t.output_score())),
        ("panorama-only ×0.3", |t| {
            Some(t.confidence * if t.observations == 0 { 0.3 } else { 1.0 })
        }),
        ("panorama-only dropped", |t| {
            (t.observations > 0).then_some(t.confidence)
        }),
        ("by observations", |t| {
            Some(t.confidence * (1.0 - (-(t.observations as f64 + 0.5)).exp()))
        }),
        ("σ at 20/°", |t| {
            Some(t.confidence / (1.0 + 20.0 * t.sigma.max_element()))
        }),
    ];
    let mut sums = [0.0f64; 6];
    let mut rec = 0.0;
    for seed in first..first + seeds {
        let (r, mut search) = default_run(seed, detector);
        let ts = search.targets();
        for (sum, (_, rank)) in sums.iter_mut().zip(&ranks) {
            let outs: Vec<Output> = ts
                .iter()
                .filter_map(|t| {
                    rank(t).map(|c| Output {
                        confidence: c,
                        ..Output::from(t)
                    })
                })
                .collect();
            *sum += average_precision(&r.scene, &outs);
        }
        let outs: Vec<Output> = ts.iter().map(Output::from).collect();
        rec += recall(&r.scene, &outs).1;
    }
    let n = seeds as f64;
    println!("mean recall {:.3}; AP ranked by", rec / n);
    for (sum, (name, _)) in sums.iter().zip(&ranks) {
        println!("  {name:<22} {:.3}", sum / n);
    }
}

/// How many targets a segmenter already puts a panorama object on (centre
/// within 0.5° of the visible centre), by kind, and how many objects lie on
/// no target. `diagnose pano SEGMENTER SEEDS [FIRST]`.
fn panorama_objects(segmenter: &str, seeds: u64, first: u64) {
    use saccade::components::{CameraTiming, GazeBox, RigTime};
    let mut tally = std::collections::BTreeMap::new();
    let mut spurious = 0usize;
    let mut objects = 0usize;
    for seed in first..first + seeds {
        let r = setup_for(seed, "builtin", SearchConfig::default()).renderer;
        let ctx = saccade::models::ModelContext {
            labels: labels_for(&r.scene),
            onnxruntime: None,
        };
        let mut seg = saccade::models::ModelRegistry::default()
            .segmenter(segmenter, &ctx)
            .expect("a segmenter");
        let f = r.render_wide(RigTime::ZERO, CameraTiming::WIDE.exposure(), 0);
        let s = seg.segment(&f).expect("segment");
        let boxes: Vec<(GazeBox, f64)> = s
            .objects
            .iter()
            .map(|o| {
                (
                    GazeBox::new(r.wide.wide_to_gaze(o.min), r.wide.wide_to_gaze(o.max)),
                    o.confidence,
                )
            })
            .filter(|(b, _)| r.scene.field.contains(b.centre()))
            .collect();
        objects += boxes.len();
        let truths: Vec<GazeBox> = r
            .scene
            .targets
            .iter()
            .filter_map(|t| visible_box(&r.scene, t, 0.0))
            .collect();
        spurious += boxes
            .iter()
            .filter(|(b, _)| {
                truths
                    .iter()
                    .all(|t| (t.centre() - b.centre()).length() > 0.5)
            })
            .count();
        for gt in &r.scene.targets {
            let vis = visible_fraction(&r.scene, gt, 0.0);
            let kind = if vis <= 0.5 {
                "occluded"
            } else if gt.motion.is_moving() {
                "moving"
            } else {
                "visible"
            };
            let near = visible_box(&r.scene, gt, 0.0).and_then(|vb| {
                boxes
                    .iter()
                    .filter(|(b, _)| (b.centre() - vb.centre()).length() <= 0.5)
                    .map(|(b, c)| (b.iou(&vb), *c))
                    .max_by(|a, b| a.0.total_cmp(&b.0))
            });
            let why = match near {
                Some((iou, _)) if iou >= 0.5 => "object, IoU >= 0.5",
                Some(_) => "object, poor box",
                None => "no object",
            };
            *tally.entry((kind, why)).or_insert(0usize) += 1;
        }
    }
    for ((kind, why), n) in &tally {
        println!("{kind:<9} {why:<20} {n}");
    }
    println!("objects {objects}, on no target {spurious}");
}
