//! What the output targets are: one JSON line each for offline study,
//! the false positives AP counts against, AP under ranking variants, and
//! the panorama's objects against the truth.

use super::*;

/// One JSON line per output target of scene seeds `first..first + seeds`:
/// what ranking sees (confidence, σ, looks, size), its box, time and
/// speed, the ground truths it overlaps at IoU ≥ 0.5, its best IoU with
/// any, and how far the nearest truth, distractor and occluder lie, so
/// ranking rules (`scripts/ranking_study.py`) and what AP loses to
/// (`scripts/ap_costs.py`) can be studied offline. Each scene's line gives
/// its truths' speeds. `diagnose dump DETECTOR SEEDS FIRST`.
pub fn dump_outputs(detector: &str, seeds: u64, first: u64) {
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
pub fn false_positives(detector: &str, seeds: u64, first: u64, shown: f64) {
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
/// AP of the same outputs under other rankings: by confidence alone, by
/// `Target::output_score` (what reports use), and a few alternatives, on
/// scene seeds FIRST.. (100 by default, away from the report seeds).
/// `diagnose ap DETECTOR SEEDS [FIRST]`.
pub fn ap_variants(detector: &str, seeds: u64, first: u64) {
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
pub fn panorama_objects(segmenter: &str, seeds: u64, first: u64) {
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
