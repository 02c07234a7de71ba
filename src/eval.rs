//! Scoring a run against ground truth (DESIGN §9).
//!
//! A ground-truth target is found when some output target's box matches its
//! box with IoU ≥ 0.5 at the time of that output's last observation. The
//! ground-truth box is the visible extent of the target (PASCAL VOC and COCO
//! annotate occluded objects so): pixels show nothing of the part behind an
//! occluder. Recall against the full (amodal) outline is reported beside it. AP is
//! AP@0.5 over the output targets ranked by confidence, each ground truth
//! matched at most once (VOC, all-point interpolation).

use crate::sim::visible_box;
use glam::DVec2;
use saccade_components::search::Target;
use saccade_components::{GazeBox, RigTime, Scene};

/// An output target as scoring sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    pub bbox: GazeBox,
    pub confidence: f64,
    pub time: RigTime,
    /// Centre σ (degrees per axis) when first found and at the end.
    pub first_sigma: DVec2,
    pub sigma: DVec2,
}

impl Output {
    /// An output with no σ known (panorama objects, hand-made tests).
    pub fn new(bbox: GazeBox, confidence: f64, time: RigTime) -> Output {
        Output {
            bbox,
            confidence,
            time,
            first_sigma: DVec2::ZERO,
            sigma: DVec2::ZERO,
        }
    }
}

impl From<&Target> for Output {
    fn from(t: &Target) -> Self {
        Output {
            bbox: t.bbox,
            confidence: t.output_score(),
            time: t.last_seen,
            first_sigma: t.first_sigma,
            sigma: t.sigma,
        }
    }
}

/// Which ground-truth box outputs are matched against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TruthBox {
    /// The visible part's box: the metric every report uses.
    Visible,
    /// The whole outline, hidden parts included.
    Full,
}

/// The truth box of every ground-truth target (rows) at every output's
/// time (columns); `None` for a wholly hidden target. A still target's box
/// is worked out once: occluders do not move.
fn truth_table(scene: &Scene, outputs: &[Output], which: TruthBox) -> Vec<Vec<Option<GazeBox>>> {
    let truth_at = |k: usize, t: f64| {
        let target = &scene.targets[k];
        match which {
            TruthBox::Visible => visible_box(scene, target, t),
            TruthBox::Full => Some(target.gaze_box_at(t)),
        }
    };
    (0..scene.targets.len())
        .map(|k| {
            let still = (!scene.targets[k].motion.is_moving()).then(|| truth_at(k, 0.0));
            outputs
                .iter()
                .map(|o| still.unwrap_or_else(|| truth_at(k, o.time.as_secs_f64())))
                .collect()
        })
        .collect()
}

/// IoU of every output with every ground-truth target's box of `truths`.
fn iou_table(truths: &[Vec<Option<GazeBox>>], outputs: &[Output]) -> Vec<Vec<f64>> {
    truths
        .iter()
        .map(|row| {
            row.iter()
                .zip(outputs)
                .map(|(t, o)| t.map_or(0.0, |b| b.iou(&o.bbox)))
                .collect()
        })
        .collect()
}

/// Found ground-truth targets over all of them (visible-extent boxes).
pub fn recall(scene: &Scene, outputs: &[Output]) -> (usize, f64) {
    recall_against(scene, outputs, TruthBox::Visible)
}

/// Found ground-truth targets over all of them, matching `which` box.
pub fn recall_against(scene: &Scene, outputs: &[Output], which: TruthBox) -> (usize, f64) {
    let n = scene.targets.len();
    let found = iou_table(&truth_table(scene, outputs, which), outputs)
        .iter()
        .filter(|row| row.iter().any(|&iou| iou >= 0.5))
        .count();
    (found, if n == 0 { 1.0 } else { found as f64 / n as f64 })
}

/// AP@0.5 with one match per ground truth.
pub fn average_precision(scene: &Scene, outputs: &[Output]) -> f64 {
    let n = scene.targets.len();
    if n == 0 {
        return if outputs.is_empty() { 1.0 } else { 0.0 };
    }
    let mut order: Vec<usize> = (0..outputs.len()).collect();
    order.sort_by(|&a, &b| {
        outputs[b]
            .confidence
            .total_cmp(&outputs[a].confidence)
            .then(a.cmp(&b))
    });
    let ious = iou_table(&truth_table(scene, outputs, TruthBox::Visible), outputs);
    let mut used = vec![false; n];
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut points: Vec<(f64, f64)> = Vec::new(); // (recall, precision)
    for i in order {
        let best = (0..n)
            .filter(|&k| !used[k])
            .map(|k| (k, ious[k][i]))
            .filter(|(_, iou)| *iou >= 0.5)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((k, _)) => {
                used[k] = true;
                tp += 1;
            }
            None => fp += 1,
        }
        points.push((tp as f64 / n as f64, tp as f64 / (tp + fp) as f64));
    }
    // All-point interpolation: precision made monotone from the right.
    let mut ap = 0.0;
    let mut prev_recall = 0.0;
    for i in 0..points.len() {
        let p_max = points[i..].iter().map(|p| p.1).fold(0.0, f64::max);
        ap += (points[i].0 - prev_recall) * p_max;
        prev_recall = points[i].0;
    }
    ap
}

/// Mean distance (search pixels) of found targets' true (visible) centres from their
/// refined centres: how far off-centre the camera would be gazing at them.
pub fn mean_deviation_px(scene: &Scene, outputs: &[Output], alpha: f64) -> Option<f64> {
    let devs = deviations(scene, outputs, alpha);
    (!devs.is_empty())
        .then(|| devs.iter().map(|d| d.offset_px.length()).sum::<f64>() / devs.len() as f64)
}

/// One found target's deviation: where its refined box centre is from the
/// truth's, in search pixels (the offset of the target from the frame
/// centre when the camera gazes at the refined coordinates).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Deviation {
    pub target: u32,
    pub offset_px: DVec2,
    pub moving: bool,
    /// The matched output's centre σ, search px per axis, when first found
    /// (the detector's own, before voting) and after the search.
    pub sigma_before_px: DVec2,
    pub sigma_after_px: DVec2,
}

/// The deviation of every found target (best-matching output, IoU ≥ 0.5).
pub fn deviations(scene: &Scene, outputs: &[Output], alpha: f64) -> Vec<Deviation> {
    let truths = truth_table(scene, outputs, TruthBox::Visible);
    let ious = iou_table(&truths, outputs);
    let mut devs = Vec::new();
    for (k, target) in scene.targets.iter().enumerate() {
        let best = (0..outputs.len())
            .filter(|&i| ious[k][i] >= 0.5)
            .max_by(|&a, &b| ious[k][a].total_cmp(&ious[k][b]).then(b.cmp(&a)));
        if let Some((i, truth)) = best.and_then(|i| truths[k][i].map(|b| (i, b))) {
            devs.push(Deviation {
                target: target.id,
                offset_px: (outputs[i].bbox.centre() - truth.centre()) / alpha,
                moving: target.motion.is_moving(),
                sigma_before_px: outputs[i].first_sigma / alpha,
                sigma_after_px: outputs[i].sigma / alpha,
            });
        }
    }
    devs
}

#[cfg(test)]
mod tests {
    use super::*;
    use saccade_components::{FieldOfRegard, Label, Motion, Rgb, SizeClass, TargetClass};

    fn scene(n: usize) -> Scene {
        Scene {
            name: "s".into(),
            seed: 0,
            field: FieldOfRegard::default(),
            background: Label::Road,
            regions: vec![],
            targets: (0..n)
                .map(|i| saccade_components::Target {
                    id: i as u32 + 1,
                    class: TargetClass::Car,
                    size: SizeClass::Medium,
                    scale: 1.0,
                    colour: Rgb([1, 2, 3]),
                    shade: 1.0,
                    motion: Motion::Static {
                        position: [i as f64 * 5.0, 0.0],
                        heading_deg: 0.0,
                    },
                })
                .collect(),
            occluders: vec![],
            distractors: vec![],
        }
    }

    fn exact(s: &Scene, k: usize, confidence: f64) -> Output {
        Output::new(s.targets[k].gaze_box_at(0.0), confidence, RigTime::ZERO)
    }

    #[test]
    fn recall_and_ap_by_hand() {
        let s = scene(2);
        let miss = Output::new(
            GazeBox::new(DVec2::splat(10.0), DVec2::splat(11.0)),
            0.9,
            RigTime::ZERO,
        );
        // Ranked: false (0.9), true (0.8): points (0, 0), (0.5, 0.5) → AP 0.25.
        let outputs = [miss, exact(&s, 0, 0.8)];
        assert_eq!(recall(&s, &outputs), (1, 0.5));
        assert!((average_precision(&s, &outputs) - 0.25).abs() < 1e-12);
        // Both found, no false ones: AP 1.
        let perfect = [exact(&s, 0, 0.8), exact(&s, 1, 0.7)];
        assert!((average_precision(&s, &perfect) - 1.0).abs() < 1e-12);
        assert_eq!(mean_deviation_px(&s, &perfect, 0.008), Some(0.0));
    }

    #[test]
    fn an_occluded_target_is_matched_by_its_visible_part() {
        let mut s = scene(1);
        // A box over the front half (θh ≥ 0) of the car centred at 0.
        s.occluders.push(saccade_components::Occluder {
            kind: saccade_components::OccluderKind::Box,
            shape: saccade_components::Shape::Rect {
                centre: [1.0, 0.0],
                length: 2.0,
                width: 2.0,
                heading_deg: 0.0,
            },
            colour: Rgb([9, 9, 9]),
        });
        let full = s.targets[0].gaze_box_at(0.0);
        let rear = GazeBox::new(full.min, DVec2::new(0.0, full.max.y));
        let seen = [Output::new(rear, 0.9, RigTime::ZERO)];
        // IoU with the visible half is 1, with the whole outline 0.5 − ε.
        assert_eq!(recall(&s, &seen), (1, 1.0));
        let shrunk = [Output {
            bbox: GazeBox::new(full.min, DVec2::new(-0.01, full.max.y)),
            ..seen[0].clone()
        }];
        assert_eq!(recall_against(&s, &shrunk, TruthBox::Full), (0, 0.0));
        assert_eq!(
            recall_against(&s, &[exact(&s, 0, 0.9)], TruthBox::Full),
            (1, 1.0)
        );
    }

    #[test]
    fn a_deviation_carries_sigma_before_and_after_in_search_pixels() {
        let s = scene(1);
        let mut out = exact(&s, 0, 0.9);
        out.bbox =
            GazeBox::from_centre_size(out.bbox.centre() + DVec2::new(0.016, 0.0), out.bbox.size());
        out.first_sigma = DVec2::new(0.04, 0.08);
        out.sigma = DVec2::new(0.008, 0.016);
        let d = deviations(&s, &[out], 0.008);
        assert_eq!(d.len(), 1);
        // 0.016° / 0.008°/px = 2 px; σ 0.04° = 5 px, 0.008° = 1 px.
        assert!((d[0].offset_px - DVec2::new(2.0, 0.0)).length() < 1e-9);
        assert!((d[0].sigma_before_px - DVec2::new(5.0, 10.0)).length() < 1e-9);
        assert!((d[0].sigma_after_px - DVec2::new(1.0, 2.0)).length() < 1e-9);
    }

    #[test]
    fn a_duplicate_counts_once_for_recall_and_against_ap() {
        let s = scene(1);
        let outputs = [exact(&s, 0, 0.9), exact(&s, 0, 0.8)];
        assert_eq!(recall(&s, &outputs).0, 1);
        assert!(
            (average_precision(&s, &outputs) - 1.0).abs() < 1e-12,
            "the duplicate ranks after the hit"
        );
    }
}
