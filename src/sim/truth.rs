//! Ground truth: where every target is at any rig time and how much of it
//! the cameras can see, so every run can be scored (DESIGN §9).

use glam::DVec2;
use saccade_components::scene::to_local;
use saccade_components::{GazeBox, Scene, Target};

/// One target's truth at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetTruth {
    pub id: u32,
    /// The axis-aligned gaze box of its outline.
    pub gaze_box: GazeBox,
    /// The box of its visible part (what scoring matches), `None` when
    /// wholly hidden.
    pub visible_box: Option<GazeBox>,
    pub centre: DVec2,
    pub heading_deg: f64,
    /// Share of its outline neither hidden by an occluder nor outside the
    /// mirror's field of regard, in [0, 1].
    pub visible_fraction: f64,
    pub speed_dps: f64,
}

/// Every target's truth at rig time `t` (seconds).
pub fn truth_at(scene: &Scene, t: f64) -> Vec<TargetTruth> {
    scene
        .targets
        .iter()
        .map(|target| {
            let pose = target.pose_at(t);
            TargetTruth {
                id: target.id,
                gaze_box: target.gaze_box_at(t),
                visible_box: visible_box(scene, target, t),
                centre: pose.centre,
                heading_deg: pose.heading_deg,
                visible_fraction: visible_fraction(scene, target, t),
                speed_dps: target.motion.speed_dps(),
            }
        })
        .collect()
}

/// Samples a 24 × 8 grid over the target's outline and counts the points no
/// occluder covers and the mirror can reach.
pub fn visible_fraction(scene: &Scene, target: &Target, t: f64) -> f64 {
    if in_plain_view(scene, &target.gaze_box_at(t)) {
        return 1.0;
    }
    let (seen, _) = visible_grid(scene, target, t, 24, 8);
    seen.iter().filter(|&&v| v).count() as f64 / seen.len() as f64
}

/// The axis-aligned gaze box of the target's visible part, `None` when it
/// is wholly hidden. Scoring matches against this box, as PASCAL VOC and
/// COCO annotate the visible extent of an occluded object: what is behind
/// an occluder is not in any pixel, so no detector can be asked for it.
pub fn visible_box(scene: &Scene, target: &Target, t: f64) -> Option<GazeBox> {
    const NU: usize = 48;
    const NW: usize = 16;
    let full = target.gaze_box_at(t);
    if in_plain_view(scene, &full) {
        return Some(full);
    }
    let (seen, points) = visible_grid(scene, target, t, NU, NW);
    if seen.iter().all(|&v| v) {
        return Some(full);
    }
    let inner = GazeBox::enclosing((0..NU * NW).filter(|&k| seen[k]).map(|k| points[k]))?;
    // Samples sit at cell centres: grow by half a cell, turned to the axes.
    let heading = target.pose_at(t).heading_deg.to_radians();
    let (s, c) = heading.sin_cos();
    let cell = target.extent() / DVec2::new(NU as f64, NW as f64) * 0.5;
    let pad = DVec2::new(
        cell.x * c.abs() + cell.y * s.abs(),
        cell.x * s.abs() + cell.y * c.abs(),
    );
    GazeBox::new(inner.min - pad, inner.max + pad).intersection(&full)
}

/// No occluder near the box and all of it within the mirror's reach.
fn in_plain_view(scene: &Scene, b: &GazeBox) -> bool {
    let field = scene.field.as_box();
    field.contains(b.min)
        && field.contains(b.max)
        && !scene
            .occluders
            .iter()
            .any(|o| o.shape.bounds().intersection(b).is_some())
}

/// Visibility of an `nu × nw` grid of points over the target's outline
/// (index `i * nw + j`), and the points: a point is visible when no
/// occluder covers it and the mirror can reach it.
fn visible_grid(
    scene: &Scene,
    target: &Target,
    t: f64,
    nu: usize,
    nw: usize,
) -> (Vec<bool>, Vec<DVec2>) {
    let pose = target.pose_at(t);
    let half = target.extent() * 0.5;
    let (s, c) = pose.heading_deg.to_radians().sin_cos();
    let bounds = target.gaze_box_at(t);
    let near: Vec<_> = scene
        .occluders
        .iter()
        .filter(|o| o.shape.bounds().intersection(&bounds).is_some())
        .collect();
    let mut seen = Vec::with_capacity(nu * nw);
    let mut points = Vec::with_capacity(nu * nw);
    for i in 0..nu {
        for j in 0..nw {
            let u = ((i as f64 + 0.5) / nu as f64 * 2.0 - 1.0) * half.x;
            let w = ((j as f64 + 0.5) / nw as f64 * 2.0 - 1.0) * half.y;
            let p = pose.centre + DVec2::new(u * c - w * s, u * s + w * c);
            debug_assert!(
                (to_local(p, pose.centre, pose.heading_deg) - DVec2::new(u, w)).length() < 1e-9
            );
            let hidden = !scene.field.contains(p) || near.iter().any(|o| o.shape.contains(p));
            seen.push(!hidden);
            points.push(p);
        }
    }
    (seen, points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use saccade_components::{
        FieldOfRegard, Label, Motion, Occluder, OccluderKind, Rgb, Shape, SizeClass, TargetClass,
    };

    fn scene_with(occluders: Vec<Occluder>) -> Scene {
        Scene {
            name: "t".into(),
            seed: 1,
            field: FieldOfRegard::default(),
            background: Label::Road,
            regions: vec![],
            targets: vec![Target {
                id: 1,
                class: TargetClass::Car,
                size: SizeClass::Large,
                scale: 1.0,
                colour: Rgb([200, 0, 0]),
                shade: 1.0,
                motion: Motion::Static {
                    position: [0.0, 0.0],
                    heading_deg: 0.0,
                },
            }],
            occluders,
            distractors: vec![],
        }
    }

    /// A square box of side `side` centred at (`h`, 0).
    fn wall(h: f64, side: f64) -> Occluder {
        Occluder {
            kind: OccluderKind::Box,
            shape: Shape::Rect {
                centre: [h, 0.0],
                length: side,
                width: side,
                heading_deg: 0.0,
            },
            colour: Rgb([90, 60, 40]),
        }
    }

    #[test]
    fn an_occluder_over_the_front_half_hides_half() {
        // The car spans θh ∈ [−0.576, 0.576]; a rect over θh ≥ 0 hides half.
        let scene = scene_with(vec![wall(1.0, 2.0)]);
        let truth = truth_at(&scene, 0.0);
        assert!((truth[0].visible_fraction - 0.5).abs() < 1e-12);
        assert!((truth[0].gaze_box.size().x - 1.152).abs() < 1e-12);
        // The visible box is the rear half: θh ∈ [−0.576, 0], θv as before.
        let vis = truth[0].visible_box.expect("half is visible");
        assert!((vis.min.x + 0.576).abs() < 1e-9, "{vis:?}");
        assert!(vis.max.x.abs() < 1e-9, "{vis:?}");
        assert_eq!(vis.min.y, truth[0].gaze_box.min.y);
        assert_eq!(vis.max.y, truth[0].gaze_box.max.y);
    }

    #[test]
    fn a_wholly_hidden_target_has_no_visible_box() {
        let truth = truth_at(&scene_with(vec![wall(0.0, 3.0)]), 0.0);
        assert_eq!(truth[0].visible_fraction, 0.0);
        assert_eq!(truth[0].visible_box, None);
    }

    #[test]
    fn an_unoccluded_target_is_fully_visible() {
        let truth = truth_at(&scene_with(vec![]), 0.0);
        assert_eq!(truth[0].visible_fraction, 1.0);
        assert_eq!(truth[0].visible_box, Some(truth[0].gaze_box));
    }
}
