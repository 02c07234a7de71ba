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
    const NU: usize = 24;
    const NW: usize = 8;
    let pose = target.pose_at(t);
    let half = target.extent() * 0.5;
    let (s, c) = pose.heading_deg.to_radians().sin_cos();
    let bounds = target.gaze_box_at(t);
    let near: Vec<_> = scene
        .occluders
        .iter()
        .filter(|o| o.shape.bounds().intersection(&bounds).is_some())
        .collect();
    let mut visible = 0;
    for i in 0..NU {
        for j in 0..NW {
            let u = ((i as f64 + 0.5) / NU as f64 * 2.0 - 1.0) * half.x;
            let w = ((j as f64 + 0.5) / NW as f64 * 2.0 - 1.0) * half.y;
            let p = pose.centre + DVec2::new(u * c - w * s, u * s + w * c);
            debug_assert!(
                (to_local(p, pose.centre, pose.heading_deg) - DVec2::new(u, w)).length() < 1e-9
            );
            let hidden = !scene.field.contains(p) || near.iter().any(|o| o.shape.contains(p));
            if !hidden {
                visible += 1;
            }
        }
    }
    visible as f64 / (NU * NW) as f64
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

    #[test]
    fn an_occluder_over_the_front_half_hides_half() {
        // The car spans θh ∈ [−0.576, 0.576]; a rect over θh ≥ 0 hides half.
        let wall = Occluder {
            kind: OccluderKind::Box,
            shape: Shape::Rect {
                centre: [1.0, 0.0],
                length: 2.0,
                width: 2.0,
                heading_deg: 0.0,
            },
            colour: Rgb([90, 60, 40]),
        };
        let scene = scene_with(vec![wall]);
        let truth = truth_at(&scene, 0.0);
        assert!((truth[0].visible_fraction - 0.5).abs() < 1e-12);
        assert!((truth[0].gaze_box.size().x - 1.152).abs() < 1e-12);
    }

    #[test]
    fn an_unoccluded_target_is_fully_visible() {
        assert_eq!(truth_at(&scene_with(vec![]), 0.0)[0].visible_fraction, 1.0);
    }
}
