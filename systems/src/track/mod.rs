//! What a look does to a target: match it, update it, continue it when it
//! moved, and forget it in a continuous run; what a panorama box does is
//! in [`moves`] (follow a target that left its place, join two tracks of
//! one car). The Map and Refine stages call these; each rule is a small
//! function tested on a few hand-made targets.

mod moves;

pub use moves::{
    MAX_TARGET_DPS, MOTION_GAP_S, PLACED_SIGMA_DEG, SLOW_DPS, absorb, best_first,
    follow_to_panorama, has_left, holds, join_tracks, motion_match_score, panorama_moves,
    same_size, strayed_match_score, traces_back_to, track_joins,
};

use bevy_ecs::prelude::*;
use glam::DVec2;
use saccade_components::search::{Detections, Observation, Particle, Target};
use saccade_components::{FieldOfRegard, Gaze, GazeBox, RigTime, SearchOptics};

/// Targets less sure than this get no more gazes.
pub const DROP_CONFIDENCE: f64 = 0.05;

/// A refined look at a target this stage: a cluster of detections after
/// NMS and voting, in gaze.
#[derive(Clone, Debug)]
pub struct Look {
    pub bbox: GazeBox,
    pub sigma: DVec2,
    /// The detector's own σ of the cluster's best detection, before voting.
    pub raw_sigma: DVec2,
    pub score: f64,
    pub time: RigTime,
    pub theta: Gaze,
    pub particles: Vec<u32>,
}

/// The untouched target that a look scores best for (above 0), the
/// first one on a tie.
pub fn best_target(
    ts: &[Mut<Target>],
    touched: &[bool],
    score: impl Fn(usize, &Target) -> f64,
) -> Option<usize> {
    ts.iter()
        .enumerate()
        .filter(|(k, _)| !touched[*k])
        .map(|(k, t)| (k, score(k, t)))
        .filter(|(_, s)| *s > 0.0)
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
        .map(|(k, _)| k)
}

/// Whether a frame of this stage held the target's predicted centre well
/// inside it (and so should have seen it).
pub fn was_missed(
    t: &Target,
    ps: &[(&Particle, &Observation, Option<&Detections>)],
    optics: &SearchOptics,
) -> bool {
    ps.iter().any(|(p, obs, _)| {
        obs.frame.is_some()
            && optics
                .footprint(p.gaze)
                .expanded(-0.25 * t.bbox.size().max_element().min(0.8))
                .contains(t.predicted_box(obs.trigger).centre())
    })
}

/// A missed target takes the look that continues it: the look's box, not
/// the one held (it moved), and a speed of at most `MAX_TARGET_DPS`.
pub fn continue_moved_target(t: &mut Target, o: &Look, offset: DVec2) {
    take_box(t, o, offset);
    t.velocity = t.velocity.clamp_length_max(MAX_TARGET_DPS);
    count_look(t, o);
}

/// How well a stage object matches a target: IoU with the target's
/// predicted box, or for a moving target nearness of centres.
pub fn match_score(t: &Target, o: &Look) -> f64 {
    let predicted = t.predicted_box(o.time);
    let iou = predicted.iou(&o.bbox);
    if iou >= 0.3 {
        return iou;
    }
    let reach = 0.5 * o.bbox.size().max_element();
    let d = (predicted.centre() - o.bbox.centre()).length();
    if t.velocity.length() > 0.5 && d < reach {
        0.3 * (1.0 - d / reach)
    } else {
        0.0
    }
}

/// Below this speed a target stays put, degrees per second.
pub const STILL_DEG_PER_S: f64 = 0.05;

/// A target takes a new observation: the box is the latest state (fused
/// with the prediction when close in time) unless the target stays put and
/// the new look is less certain than the box held, confidence is the best
/// look's score, and two observations far enough apart give a velocity.
pub fn update_target(t: &mut Target, o: &Look, offset: DVec2) {
    // A less certain look at a target that stays put (cut by the frame's
    // edge, half hidden, blurred) confirms it but keeps the box of the most
    // certain look.
    let still = t.velocity.length() < STILL_DEG_PER_S;
    let keeps_box = still && t.observations > 0 && o.sigma.max_element() > t.sigma.max_element();
    if !keeps_box {
        take_box(t, o, offset);
    }
    count_look(t, o);
}

/// A look confirms the target: the best score so far, the latest time.
pub fn count_look(t: &mut Target, o: &Look) {
    t.confidence = t.confidence.max(o.score);
    t.last_seen = t.last_seen.max(o.time);
    t.observations += 1;
}

/// The target's velocity, box and σ from the look `o`.
pub fn take_box(t: &mut Target, o: &Look, offset: DVec2) {
    let dt = (o.time.0 as f64 - t.last_seen.0 as f64) * 1e-9;
    let old_centre = t.predicted_box(o.time).centre();
    let new_centre = o.bbox.centre();
    if t.observations > 0 && dt > 0.02 {
        let moved = new_centre - t.bbox.centre();
        let v = moved / dt;
        let noise = 3.0 * (t.sigma.length() + o.sigma.length());
        if moved.length() > noise && v.length() < 25.0 {
            t.velocity = if t.velocity == DVec2::ZERO {
                v
            } else {
                (t.velocity + v) * 0.5
            };
        } else if moved.length() <= noise {
            t.velocity *= 0.5;
        }
    }
    let (centre, sigma) = if dt.abs() < 0.05 && t.observations > 0 {
        let wa = 1.0 / t.sigma.max(DVec2::splat(1e-4)).powf(2.0);
        let wb = 1.0 / o.sigma.max(DVec2::splat(1e-4)).powf(2.0);
        (
            (old_centre * wa + new_centre * wb) / (wa + wb),
            (1.0 / (wa + wb)).powf(0.5),
        )
    } else {
        (new_centre, o.sigma)
    };
    t.bbox = GazeBox::from_centre_size(centre, o.bbox.size());
    t.sigma = sigma;
    t.last_offset_px = Some(offset);
}

/// A continuous run forgets a target unseen for this long that it no longer
/// trusts, rig seconds.
pub const FORGET_S: f64 = 10.0;

/// Whether a continuous run should forget `t` at `now`: its prediction has
/// left the field of regard (it drove away), or it has gone unseen for
/// `FORGET_S` with its confidence below the point where it gets gazes.
pub fn is_gone(t: &Target, now: RigTime, field: &FieldOfRegard) -> bool {
    let unseen_s = now.since(t.last_seen).as_secs_f64();
    let left = t.velocity.length() > 0.0 && !field.contains(t.predicted_box(now).centre());
    left || (unseen_s >= FORGET_S && t.confidence < DROP_CONFIDENCE)
}

/// Still, and seen centred with a small σ (or seen four times): no more
/// gazes needed.
pub fn is_settled(t: &Target) -> bool {
    let still = t.velocity.length() < 0.5;
    let centred = t.last_offset_px.is_some_and(|o| o.length() < 30.0);
    still
        && ((t.observations >= 1 && centred && t.sigma.max_element() < 0.03) || t.observations >= 4)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{seen_once, square_at, target};

    fn look_at(x: f64, at: f64) -> Look {
        Look {
            bbox: square_at(x),
            sigma: DVec2::splat(0.01),
            raw_sigma: DVec2::splat(0.01),
            score: 0.8,
            time: RigTime::from_secs_f64(at),
            theta: DVec2::new(x, 0.0),
            particles: vec![],
        }
    }

    #[test]
    fn a_continuous_run_forgets_targets_that_left_or_faded() {
        let field = FieldOfRegard::default(); // ±20°
        let now = RigTime::from_secs_f64(40.0);
        // Static and trusted: kept however long unseen.
        assert!(!is_gone(&target(0.9, DVec2::ZERO, 1.0), now, &field));
        // Static, distrusted, unseen 39 s ≥ 10 s: forgotten; unseen 5 s: kept.
        assert!(is_gone(&target(0.04, DVec2::ZERO, 1.0), now, &field));
        assert!(!is_gone(&target(0.04, DVec2::ZERO, 35.0), now, &field));
        // Moving at 0.5°/s from 19° for 1 s reaches 19.5°: still in;
        // for 3 s, 20.5°: it left the field.
        let moving = target(0.9, DVec2::new(0.5, 0.0), 39.0);
        assert!(!is_gone(&moving, now, &field));
        let moving = target(0.9, DVec2::new(0.5, 0.0), 37.0);
        assert!(is_gone(&moving, now, &field));
    }

    #[test]
    fn a_still_target_keeps_the_box_of_its_most_certain_look() {
        let look = |sigma: f64, dx: f64, at: f64| Look {
            bbox: GazeBox::from_centre_size(DVec2::new(19.0 + dx, 0.0), DVec2::new(0.4, 0.3)),
            sigma: DVec2::splat(sigma),
            raw_sigma: DVec2::splat(sigma),
            score: 0.5,
            time: RigTime::from_secs_f64(at),
            theta: DVec2::new(19.0, 0.0),
            particles: vec![],
        };
        // σ 0.03° > the held 0.01°: the box stays, confidence stays the
        // better score (0.6 against 0.5), one observation more.
        let mut t = target(0.6, DVec2::ZERO, 1.0);
        let held = t.bbox;
        update_target(&mut t, &look(0.03, 0.05, 2.0), DVec2::ZERO);
        assert_eq!(
            (t.bbox, t.sigma, t.observations),
            (held, DVec2::splat(0.01), 4)
        );
        assert_eq!(t.confidence, 0.6);
        assert_eq!(t.last_seen, RigTime::from_secs_f64(2.0));
        // σ 0.005°, more certain, 1 s later: its box (centre 19.05°,
        // 0.4 × 0.3) and σ.
        update_target(&mut t, &look(0.005, 0.05, 3.0), DVec2::ZERO);
        assert!((t.bbox.centre().x - 19.05).abs() < 1e-9);
        assert!((t.bbox.size() - DVec2::new(0.4, 0.3)).length() < 1e-9);
        assert_eq!(t.sigma, DVec2::splat(0.005));
        // A moving target always takes the latest look.
        let mut m = target(0.6, DVec2::new(0.5, 0.0), 1.0);
        update_target(&mut m, &look(0.03, 0.5, 2.0), DVec2::ZERO);
        assert!((m.bbox.centre().x - 19.5).abs() < 1e-9);
    }

    #[test]
    fn a_missed_target_continued_by_a_look_takes_its_box_and_speed() {
        let mut t = seen_once();
        continue_moved_target(&mut t, &look_at(20.3, 1.2), DVec2::ZERO);
        // 1.3° in 0.2 s: 6.5 °/s, under the 12 °/s cap.
        assert!((t.bbox.centre().x - 20.3).abs() < 1e-9);
        assert!((t.velocity.x - 6.5).abs() < 1e-6, "{}", t.velocity);
        assert_eq!((t.confidence, t.observations), (0.8, 2));
        assert_eq!(t.last_seen, RigTime::from_secs_f64(1.2));
    }
}
