//! The built-in detector on rendered frames whose cars are known.

use super::*;
use crate::sim::{Knobs, Preset, SceneRenderer, generate, truth_at};
use saccade_components::{
    CameraTiming, GazeBox, MirrorMove, RigTime, SearchOptics, WideCalibration,
};

/// Gazes centred on every target of a few scenes: most visible cars are
/// detected with a box that matches, and few detections are spurious.
#[test]
fn box_filter_matches_a_direct_window() {
    let (w, h) = (9, 7);
    let src: Vec<bool> = (0..w * h).map(|i| (i * 7919) % 5 == 0).collect();
    for r in [1, 2, 3] {
        for dilate in [true, false] {
            let fast = box_filter(&src, w, h, r, dilate);
            for y in 0..h {
                for x in 0..w {
                    let mut vals = Vec::new();
                    for yy in y.saturating_sub(r)..=(y + r).min(h - 1) {
                        for xx in x.saturating_sub(r)..=(x + r).min(w - 1) {
                            vals.push(src[yy * w + xx]);
                        }
                    }
                    let want = if dilate {
                        vals.iter().any(|&v| v)
                    } else {
                        vals.iter().all(|&v| v)
                    };
                    assert_eq!(fast[y * w + x], want, "r {r} dilate {dilate} at ({x}, {y})");
                }
            }
        }
    }
}

#[test]
fn detects_cars_centred_in_the_frame() {
    let mut det = BuiltinDetector::new(LabelSet::Outdoor);
    let (mut hits, mut visible, mut false_pos) = (0, 0, 0);
    for seed in 0..3 {
        let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).unwrap();
        let r = SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default());
        for t in truth_at(&r.scene, 0.0) {
            let g = t.centre;
            if !r.scene.field.contains(g) {
                continue;
            }
            let still = MirrorMove::still(g, RigTime::ZERO);
            let f = r.render_search(&still, RigTime::ZERO, CameraTiming::SEARCH.exposure(), 0);
            let dets = det.detect(&[&f]).unwrap().remove(0);
            let o = &r.optics;
            let truth_px = GazeBox::new(
                o.gaze_to_pixel(g, t.gaze_box.min),
                o.gaze_to_pixel(g, t.gaze_box.max),
            );
            let good = dets
                .iter()
                .any(|d| d.score > 0.3 && GazeBox::new(d.min, d.max).iou(&truth_px) >= 0.5);
            if t.visible_fraction > 0.5 {
                visible += 1;
                hits += good as usize;
            }
            // Spurious: overlapping no car at all (neighbours count as cars).
            let cars: Vec<GazeBox> = truth_at(&r.scene, 0.0)
                .iter()
                .map(|o| {
                    GazeBox::new(
                        r.optics.gaze_to_pixel(g, o.gaze_box.min),
                        r.optics.gaze_to_pixel(g, o.gaze_box.max),
                    )
                })
                .collect();
            false_pos += dets
                .iter()
                .filter(|d| {
                    d.score > 0.3 && cars.iter().all(|c| GazeBox::new(d.min, d.max).iou(c) < 0.1)
                })
                .count();
        }
    }
    let recall = hits as f64 / visible as f64;
    println!("recall {recall} ({hits}/{visible}), false positives {false_pos}");
    assert!(
        false_pos <= visible / 2,
        "{false_pos} false positives for {visible} cars"
    );
    assert!(
        recall >= 0.8,
        "recall {recall} ({hits}/{visible}), false positives {false_pos}"
    );
}

/// Frames centred on what shows of half-hidden cars: the box follows
/// the visible part, and its σ is larger than on cars in full view.
#[test]
fn boxes_what_shows_of_hidden_cars_with_a_larger_sigma() {
    let mut det = BuiltinDetector::new(LabelSet::Outdoor);
    let (mut hits, mut hidden) = (0, 0);
    let (mut sigma_hidden, mut sigma_open) = (Vec::new(), Vec::new());
    for seed in 0..4 {
        let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).unwrap();
        let r = SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default());
        for t in truth_at(&r.scene, 0.0) {
            let Some(vis) = t.visible_box else { continue };
            let g = vis.centre();
            let still = MirrorMove::still(g, RigTime::ZERO);
            let f = r.render_search(&still, RigTime::ZERO, CameraTiming::SEARCH.exposure(), 0);
            let o = &r.optics;
            let truth_px = GazeBox::new(o.gaze_to_pixel(g, vis.min), o.gaze_to_pixel(g, vis.max));
            let best = det
                .detect(&[&f])
                .unwrap()
                .remove(0)
                .into_iter()
                .filter(|d| d.score >= 0.2 && GazeBox::new(d.min, d.max).iou(&truth_px) >= 0.5)
                .max_by(|a, b| a.score.total_cmp(&b.score));
            // The least certain edge: the one the occluder cuts.
            let sigma = best
                .as_ref()
                .map(|d| d.sigma.iter().cloned().fold(0.0, f64::max));
            if t.visible_fraction <= 0.5 && t.speed_dps == 0.0 {
                hidden += 1;
                hits += best.is_some() as usize;
                sigma_hidden.extend(sigma);
            } else if t.visible_fraction == 1.0 {
                sigma_open.extend(sigma);
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    println!(
        "hidden cars boxed {hits}/{hidden}; mean largest σ {:.1} px hidden, {:.1} px in view",
        mean(&sigma_hidden),
        mean(&sigma_open)
    );
    assert!(
        hits * 5 >= hidden,
        "only {hits} of {hidden} half-hidden cars boxed"
    );
    assert!(
        mean(&sigma_hidden) > 2.0 * mean(&sigma_open),
        "σ hidden {:?} vs in view {:?}",
        sigma_hidden,
        sigma_open
    );
}
