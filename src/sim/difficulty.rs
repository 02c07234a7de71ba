//! Measures how hard a scene is, so the simulator's honesty is a number
//! (issue: difficulty calibration) rather than a claim.
//!
//! * sizes: each target's length in wide and search pixels;
//! * panorama-hard: at least half hidden, or in the rendered panorama too
//!   small (< 60 visible wide pixels) or too faint (mean colour within 25 DN
//!   of its surroundings) to be found from the panorama alone;
//! * fast: leaves a 224-px search frame centred on it within 100 gazes of rig
//!   time (100 frame periods), found by stepping its motion;
//! * colour-confusable distractors: non-targets whose colour is within 40 DN
//!   of some target's.

use super::render::SceneRenderer;
use super::truth::visible_fraction;
use glam::DVec2;
use saccade_components::{CameraTiming, Frame, SizeClass};

/// One target's measured difficulty.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetDifficulty {
    pub id: u32,
    pub size: SizeClass,
    pub wide_length_px: f64,
    pub search_length_px: f64,
    pub visible_fraction: f64,
    pub wide_visible_px: usize,
    pub wide_contrast: f64,
    pub panorama_hard: bool,
    pub speed_dps: f64,
    /// Seconds until it leaves a frame centred on it, if within 1 s.
    pub leaves_frame_s: Option<f64>,
    pub fast: bool,
}

/// A scene's measured difficulty.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneDifficulty {
    pub targets: Vec<TargetDifficulty>,
    pub high_prob_share: f64,
    pub distractors: usize,
    pub confusable_distractors: usize,
}

impl SceneDifficulty {
    pub fn hard_share(&self) -> f64 {
        share(&self.targets, |t| t.panorama_hard)
    }
    pub fn fast_share(&self) -> f64 {
        share(&self.targets, |t| t.fast)
    }
    /// The longest small car in the panorama, px.
    pub fn smallest_class_max_wide_px(&self) -> f64 {
        self.targets
            .iter()
            .filter(|t| t.size == SizeClass::Small)
            .map(|t| t.wide_length_px)
            .fold(0.0, f64::max)
    }
    /// The shortest large car as a share of the search frame's width.
    pub fn largest_class_min_search_share(&self, frame_width: f64) -> f64 {
        self.targets
            .iter()
            .filter(|t| t.size == SizeClass::Large)
            .map(|t| t.search_length_px / frame_width)
            .fold(f64::INFINITY, f64::min)
    }
}

fn share(ts: &[TargetDifficulty], f: impl Fn(&TargetDifficulty) -> bool) -> f64 {
    if ts.is_empty() {
        0.0
    } else {
        ts.iter().filter(|t| f(t)).count() as f64 / ts.len() as f64
    }
}

/// Measures the scene at rig time 0 against `panorama`, its rendered wide frame.
pub fn measure(r: &SceneRenderer, panorama: &Frame) -> SceneDifficulty {
    let scene = &r.scene;
    let horizon = 100.0 * CameraTiming::SEARCH.frame_period().as_secs_f64();
    let targets = scene
        .targets
        .iter()
        .map(|t| {
            let pose = t.pose_at(0.0);
            let e = t.extent();
            let (s, c) = pose.heading_deg.to_radians().sin_cos();
            let half = DVec2::new(c, s) * e.x * 0.5;
            let wide_length_px = (r.wide.gaze_to_wide(pose.centre + half)
                - r.wide.gaze_to_wide(pose.centre - half))
            .length();
            let (visible_px, contrast) = panorama_contrast(r, panorama, t);
            let vis = visible_fraction(scene, t, 0.0);
            let leaves = time_to_leave_frame(r, t, 1.0);
            TargetDifficulty {
                id: t.id,
                size: t.size,
                wide_length_px,
                search_length_px: e.x / r.optics.alpha_deg_per_px,
                visible_fraction: vis,
                wide_visible_px: visible_px,
                wide_contrast: contrast,
                panorama_hard: vis <= 0.5 || visible_px < 60 || contrast < 25.0,
                speed_dps: t.motion.speed_dps(),
                leaves_frame_s: leaves,
                fast: leaves.is_some_and(|s| s <= horizon),
            }
        })
        .collect::<Vec<_>>();
    let field = scene.field.as_box();
    let (mut inside, mut high) = (0usize, 0usize);
    let coarse = &r.world.coarse;
    for j in 0..coarse.height {
        for i in 0..coarse.width {
            let g = coarse.origin + coarse.deg_per_px * DVec2::new(i as f64, j as f64);
            if field.contains(g) {
                inside += 1;
                if r.world.coarse_labels[j * coarse.width + i].is_high_probability() {
                    high += 1;
                }
            }
        }
    }
    let confusable = scene
        .distractors
        .iter()
        .filter(|d| {
            scene
                .targets
                .iter()
                .any(|t| t.colour.distance(d.colour) < 40.0)
        })
        .count();
    SceneDifficulty {
        targets,
        high_prob_share: high as f64 / inside.max(1) as f64,
        distractors: scene.distractors.len(),
        confusable_distractors: confusable,
    }
}

/// Visible wide pixels of a target and the colour distance between their
/// mean and the mean of a ring of surrounding pixels.
fn panorama_contrast(
    r: &SceneRenderer,
    pano: &Frame,
    t: &saccade_components::Target,
) -> (usize, f64) {
    let outline = t.footprint_at(0.0);
    let b = t.gaze_box_at(0.0).expanded(0.25);
    let (lo, hi) = (r.wide.gaze_to_wide(b.min), r.wide.gaze_to_wide(b.max));
    let (x0, y0) = (lo.x.floor().max(0.0) as u32, lo.y.floor().max(0.0) as u32);
    let (x1, y1) = (
        (hi.x.ceil() as u32).min(pano.width),
        (hi.y.ceil() as u32).min(pano.height),
    );
    let mut inner = ([0.0; 3], 0usize);
    let mut ring = ([0.0; 3], 0usize);
    for y in y0..y1 {
        for x in x0..x1 {
            let g = r.wide_pixel_gaze(x, y);
            let hidden = r
                .scene
                .occluders
                .iter()
                .any(|o| o.shape.signed_distance(g) < 0.02);
            if hidden {
                continue;
            }
            let d = outline.signed_distance(g);
            let acc = if d < -0.02 {
                &mut inner
            } else if d > 0.06 {
                &mut ring
            } else {
                continue;
            };
            let p = pano.pixel(x, y);
            for (sum, &v) in acc.0.iter_mut().zip(&p) {
                *sum += v as f64;
            }
            acc.1 += 1;
        }
    }
    if inner.1 == 0 || ring.1 == 0 {
        return (inner.1, 0.0);
    }
    let dist = (0..3)
        .map(|k| (inner.0[k] / inner.1 as f64 - ring.0[k] / ring.1 as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    (inner.1, dist)
}

/// When a target first no longer overlaps a search frame centred on where it
/// was at time 0 (stepped every millisecond up to `limit_s`).
fn time_to_leave_frame(
    r: &SceneRenderer,
    t: &saccade_components::Target,
    limit_s: f64,
) -> Option<f64> {
    if !t.motion.is_moving() {
        return None;
    }
    let frame = r.optics.footprint(t.pose_at(0.0).centre);
    let steps = (limit_s * 1000.0) as usize;
    (1..=steps)
        .map(|i| i as f64 * 1e-3)
        .find(|&s| t.gaze_box_at(s).intersection(&frame).is_none())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{Knobs, Preset, generate};
    use saccade_components::{RigTime, SearchOptics, WideCalibration};

    /// The difficulty calibration, on the default and other seeds.
    #[test]
    fn paper_outdoor_is_as_hard_as_promised() {
        for seed in [0, 1, 2, 3] {
            let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default()).unwrap();
            let r = SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default());
            let pano = r.render_wide(RigTime::ZERO, CameraTiming::WIDE.exposure(), 0);
            let d = measure(&r, &pano);
            assert!(d.smallest_class_max_wide_px() <= 30.0, "seed {seed}: {d:?}");
            assert!(
                d.largest_class_min_search_share(224.0) >= 0.5,
                "seed {seed}"
            );
            assert!(
                d.hard_share() >= 0.2,
                "seed {seed}: hard {}",
                d.hard_share()
            );
            assert!(
                d.fast_share() >= 0.2,
                "seed {seed}: fast {}",
                d.fast_share()
            );
            assert!(d.confusable_distractors >= 1, "seed {seed}");
            assert!(
                (d.high_prob_share - 0.41).abs() < 0.04,
                "seed {seed}: {}",
                d.high_prob_share
            );
        }
    }
}
