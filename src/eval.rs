//! Scoring a run against ground truth (DESIGN §9).
//!
//! A ground-truth target is found when some output target's box matches its
//! box with IoU ≥ 0.5 at the time of that output's last observation. AP is
//! AP@0.5 over the output targets ranked by confidence, each ground truth
//! matched at most once (VOC, all-point interpolation).

use glam::DVec2;
use saccade_components::search::Target;
use saccade_components::{GazeBox, RigTime, Scene};

/// An output target as scoring sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    pub bbox: GazeBox,
    pub confidence: f64,
    pub time: RigTime,
}

impl From<&Target> for Output {
    fn from(t: &Target) -> Self {
        Output {
            bbox: t.bbox,
            confidence: t.confidence,
            time: t.last_seen,
        }
    }
}

/// IoU of an output with ground-truth target `k` at the output's time.
fn iou_with(scene: &Scene, k: usize, o: &Output) -> f64 {
    scene.targets[k]
        .gaze_box_at(o.time.as_secs_f64())
        .iou(&o.bbox)
}

/// Found ground-truth targets over all of them.
pub fn recall(scene: &Scene, outputs: &[Output]) -> (usize, f64) {
    let n = scene.targets.len();
    let found = (0..n)
        .filter(|&k| outputs.iter().any(|o| iou_with(scene, k, o) >= 0.5))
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
    let mut used = vec![false; n];
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut points: Vec<(f64, f64)> = Vec::new(); // (recall, precision)
    for i in order {
        let o = &outputs[i];
        let best = (0..n)
            .filter(|&k| !used[k])
            .map(|k| (k, iou_with(scene, k, o)))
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

/// Mean distance (search pixels) of found targets' true centres from their
/// refined centres: how far off-centre the camera would be gazing at them.
pub fn mean_deviation_px(scene: &Scene, outputs: &[Output], alpha: f64) -> Option<f64> {
    let mut devs = Vec::new();
    for (k, t) in scene.targets.iter().enumerate() {
        let best = outputs
            .iter()
            .filter(|o| iou_with(scene, k, o) >= 0.5)
            .max_by(|a, b| iou_with(scene, k, a).total_cmp(&iou_with(scene, k, b)));
        if let Some(o) = best {
            let truth: DVec2 = t.pose_at(o.time.as_secs_f64()).centre;
            devs.push((truth - o.bbox.centre()).length() / alpha);
        }
    }
    (!devs.is_empty()).then(|| devs.iter().sum::<f64>() / devs.len() as f64)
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
        Output {
            bbox: s.targets[k].gaze_box_at(0.0),
            confidence,
            time: RigTime::ZERO,
        }
    }

    #[test]
    fn recall_and_ap_by_hand() {
        let s = scene(2);
        let miss = Output {
            bbox: GazeBox::new(DVec2::splat(10.0), DVec2::splat(11.0)),
            confidence: 0.9,
            time: RigTime::ZERO,
        };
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
