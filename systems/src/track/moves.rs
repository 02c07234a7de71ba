//! What a panorama box, or a later track, does to a target that has left
//! its place: a box no target holds may continue one that could have
//! driven there ([`panorama_moves`]), and the later track of a car
//! absorbs the earlier target ([`track_joins`]): one car, one output.

use bevy_ecs::prelude::*;
use glam::DVec2;
use saccade_components::search::{Target, Vacated};
use saccade_components::{GazeBox, RigTime};

/// Whether a panorama box taken at `now` holds target `t`: it overlaps the
/// target's predicted box (IoU ≥ 0.3).
pub fn holds(b: &GazeBox, t: &Target, now: RigTime) -> bool {
    t.predicted_box(now).iou(b) >= 0.3
}

/// A target seen before the panorama of `now` that none of its boxes
/// holds has left its place (or is hidden from the wide camera).
pub fn has_left(t: &Target, boxes: &[GazeBox], now: RigTime) -> bool {
    t.last_seen < now && !boxes.iter().any(|b| holds(b, t, now))
}

/// Folds each target that has left its place into the later track that
/// continues it: one car, one output (`track_joins`, `absorb`).
pub fn join_tracks(
    es: &mut Vec<(Entity, Mut<Target>)>,
    vacated: &Vacated,
    learned_sigma: bool,
    commands: &mut Commands,
) {
    if vacated.0.is_empty() {
        return;
    }
    let ts: Vec<&Target> = es.iter().map(|(_, t)| &**t).collect();
    let joins = track_joins(&ts, vacated, learned_sigma);
    let mut gone = Vec::with_capacity(joins.len());
    for (old, young) in joins {
        let old_target = es[old].1.clone();
        absorb(&mut es[young].1, &old_target);
        commands.entity(es[old].0).despawn();
        gone.push(old);
    }
    gone.sort_unstable();
    for k in gone.into_iter().rev() {
        es.remove(k);
    }
}

/// The later track of a car takes the earlier target's looks and the better
/// confidence and keeps its own box (the car's latest). One not yet seen
/// moving takes the motion from the earlier box to its own.
pub fn absorb(young: &mut Target, old: &Target) {
    if young.velocity.length() < 0.5 {
        let dt = (young.last_seen.0 as f64 - old.last_seen.0 as f64) * 1e-9;
        let moved = young.bbox.centre() - old.bbox.centre();
        young.velocity = (moved / dt.max(1e-3)).clamp_length_max(MAX_TARGET_DPS);
    }
    young.confidence = young.confidence.max(old.confidence);
    young.observations += old.observations;
}

/// Pairs (old, young) of one car tracked twice. The old target has left its
/// place and not been seen since; the young one was first seen after it and
/// either has been seen twice and moves, with its motion traced back
/// landing on the old target's box, or (with a learned σ) has not been seen
/// moving and lies within a slow car's reach of the old one
/// (`SLOW_DPS`). Best pairs first; each target in one pair at most.
pub fn track_joins(ts: &[&Target], vacated: &Vacated, learned_sigma: bool) -> Vec<(usize, usize)> {
    let left = |t: &Target| vacated.0.get(&t.id).is_some_and(|&at| t.last_seen < at);
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, old) in ts.iter().enumerate().filter(|(_, t)| left(t)) {
        for (k, young) in ts.iter().enumerate() {
            if young.first_seen <= old.last_seen || young.observations == 0 {
                continue;
            }
            let tracked = young.observations >= 2 && young.velocity.length() >= 0.5;
            let s = if tracked {
                traces_back_to(young, old)
            } else if learned_sigma && young.velocity.length() < 0.5 {
                strayed_match_score(old, &young.bbox, young.last_seen, SLOW_DPS)
            } else {
                0.0
            };
            if s > 0.0 {
                pairs.push((s, i, k));
            }
        }
    }
    let mut used = vec![false; ts.len()];
    best_first(pairs, |i, k| {
        let free = !used[i] && !used[k];
        if free {
            used[i] = true;
            used[k] = true;
        }
        free
    })
}

/// Scored pairs `(score, a, b)` taken best first (ties in index order)
/// while `claim(a, b)` says both are still free and takes them.
pub fn best_first(
    mut pairs: Vec<(f64, usize, usize)>,
    mut claim: impl FnMut(usize, usize) -> bool,
) -> Vec<(usize, usize)> {
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    pairs
        .into_iter()
        .filter(|&(_, a, b)| claim(a, b))
        .map(|(_, a, b)| (a, b))
        .collect()
}

/// Whether two boxes are of one size: within 1.5× on each axis.
pub fn same_size(a: &GazeBox, b: &GazeBox) -> bool {
    let ratio = a.size() / b.size().max(DVec2::splat(1e-6));
    ratio.min_element() >= 1.0 / 1.5 && ratio.max_element() <= 1.5
}

/// How well `young`'s motion, traced back to when `old` was last seen,
/// lands on `old`'s box: 1 on its centre, falling to 0 at half its size
/// plus (0.3·speed + 0.5 °/s) per second traced back (the speed's error).
/// Zero when the two differ in size by more than 1.5× on either axis.
pub fn traces_back_to(young: &Target, old: &Target) -> f64 {
    if !same_size(&young.bbox, &old.bbox) {
        return 0.0;
    }
    let dt = (young.last_seen.0 as f64 - old.last_seen.0 as f64) * 1e-9;
    let reach = 0.5 * old.bbox.size().max_element() + (0.3 * young.velocity.length() + 0.5) * dt;
    let d = (young.predicted_box(old.last_seen).centre() - old.bbox.centre()).length();
    if d < reach { 1.0 - d / reach } else { 0.0 }
}

/// Which target each panorama box continues, if any: a box that holds no
/// target, and a target that no box holds (it has left its place) and that
/// could have moved there (`motion_match_score`). Pairs are taken best
/// first, each box and target once.
pub fn panorama_moves(ts: &[&Target], boxes: &[GazeBox], now: RigTime) -> Vec<Option<usize>> {
    let left: Vec<bool> = ts.iter().map(|t| has_left(t, boxes, now)).collect();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, b) in boxes.iter().enumerate() {
        if ts.iter().any(|t| holds(b, t, now)) {
            continue;
        }
        for (k, t) in ts.iter().enumerate().filter(|&(k, _)| left[k]) {
            let s = motion_match_score(t, b, now);
            if s > 0.0 {
                pairs.push((s, i, k));
            }
        }
    }
    let mut moved = vec![None; boxes.len()];
    let mut taken = vec![false; ts.len()];
    best_first(pairs, |i, k| {
        let free = moved[i].is_none() && !taken[k];
        if free {
            moved[i] = Some(k);
            taken[k] = true;
        }
        free
    });
    moved
}

/// A target that moved takes the panorama's box and σ, and the velocity
/// that brought it there; with no look of its own there yet, it is due a
/// gaze (like a fresh panorama target).
pub fn follow_to_panorama(t: &mut Target, b: GazeBox, sigma: DVec2, now: RigTime) {
    let dt = (now.0 as f64 - t.last_seen.0 as f64) * 1e-9;
    t.velocity = ((b.centre() - t.bbox.centre()) / dt).clamp_length_max(MAX_TARGET_DPS);
    t.bbox = b;
    t.sigma = sigma;
    t.last_seen = now;
    t.last_offset_px = None;
}

/// The fastest a target is expected to move, degrees per second.
pub const MAX_TARGET_DPS: f64 = 12.0;
/// Up to this gap a target that left its place may have moved at any speed
/// up to `MAX_TARGET_DPS`; beyond it only `SLOW_DPS` from its prediction:
/// a slow car, or one whose velocity is known.
pub const MOTION_GAP_S: f64 = 0.5;
pub const SLOW_DPS: f64 = 4.0;
/// A box whose centre σ is below this (degrees) is placed well enough to
/// follow a moving target from it.
pub const PLACED_SIGMA_DEG: f64 = 0.05;

/// How well a box seen at `time` continues a target that has left its
/// place: the same size (within 1.5×) and its centre no farther from the
/// prediction than the target could have strayed since last seen; nearer
/// is better (at most 0.3). Zero when it cannot be the same target.
pub fn motion_match_score(t: &Target, bbox: &GazeBox, time: RigTime) -> f64 {
    let dt = (time.0 as f64 - t.last_seen.0 as f64) * 1e-9;
    let stray = if dt <= MOTION_GAP_S {
        MAX_TARGET_DPS
    } else {
        SLOW_DPS
    };
    strayed_match_score(t, bbox, time, stray)
}

/// `motion_match_score` for a target that strays at most `stray` °/s.
pub fn strayed_match_score(t: &Target, bbox: &GazeBox, time: RigTime, stray: f64) -> f64 {
    let dt = (time.0 as f64 - t.last_seen.0 as f64) * 1e-9;
    if dt < 0.0 {
        return 0.0;
    }
    // A loosely placed box (a fragment, a half-hidden car) does not say
    // where the car went, and a car seen still twice is parked: a miss
    // there is the detector's, not the car's.
    let parked = t.observations >= 2 && t.velocity.length() < 0.5;
    if t.sigma.max_element() > PLACED_SIGMA_DEG || parked {
        return 0.0;
    }
    if !same_size(bbox, &t.bbox) {
        return 0.0;
    }
    let reach = stray * dt + 0.5 * t.bbox.size().max_element();
    let d = (t.predicted_box(time).centre() - bbox.centre()).length();
    if d < reach {
        0.3 * (1.0 - d / reach)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{seen_once, square_at, target};
    use std::collections::BTreeMap;

    /// A second track of the car held at 19° (0.4° square, last seen at
    /// 1 s): at `x` when last seen at 2 s, moving at 2 °/s along x.
    fn later_track(x: f64) -> Target {
        Target {
            id: 2,
            bbox: GazeBox::from_centre_size(DVec2::new(x, 0.0), DVec2::splat(0.4)),
            first_seen: RigTime::from_secs_f64(1.5),
            last_seen: RigTime::from_secs_f64(2.0),
            observations: 2,
            ..target(0.8, DVec2::new(2.0, 0.0), 2.0)
        }
    }

    #[test]
    fn a_later_track_traced_back_onto_a_target_continues_it() {
        let old = target(0.6, DVec2::ZERO, 1.0);
        // 21° − 2 °/s · 1 s lands on 19°: a full match.
        assert!((traces_back_to(&later_track(21.0), &old) - 1.0).abs() < 1e-9);
        // Landing on 19.3°, within 0.2° + (0.3 · 2 + 0.5) °/s · 1 s = 1.3°:
        // 1 − 0.3 / 1.3.
        let s = traces_back_to(&later_track(21.3), &old);
        assert!((s - (1.0 - 0.3 / 1.3)).abs() < 1e-9, "{s}");
        // Landing 1.4° away, or twice the size: another car.
        assert_eq!(traces_back_to(&later_track(22.4), &old), 0.0);
        let big = Target {
            bbox: GazeBox::from_centre_size(DVec2::new(21.0, 0.0), DVec2::new(0.8, 0.4)),
            ..later_track(21.0)
        };
        assert_eq!(traces_back_to(&big, &old), 0.0);
    }

    #[test]
    fn only_a_target_that_left_its_place_joins_a_later_track() {
        let old = target(0.6, DVec2::ZERO, 1.0);
        let young = later_track(21.0);
        let left_at = |at: f64| Vacated(BTreeMap::from([(1, RigTime::from_secs_f64(at))]));
        assert_eq!(
            track_joins(&[&old, &young], &left_at(1.2), false),
            vec![(0, 1)]
        );
        // Still held by the panorama, or seen again after it: no join.
        assert!(track_joins(&[&old, &young], &Vacated::default(), false).is_empty());
        assert!(track_joins(&[&old, &young], &left_at(0.9), false).is_empty());
        // A later target seen once, one that stays put, or one first seen
        // before the old one was last seen is not a track of the same car.
        let once = Target {
            observations: 1,
            ..later_track(21.0)
        };
        let still = Target {
            velocity: DVec2::ZERO,
            ..later_track(19.0)
        };
        let early = Target {
            first_seen: RigTime::from_secs_f64(0.5),
            ..later_track(21.0)
        };
        for y in [once, still, early] {
            assert!(track_joins(&[&old, &y], &left_at(1.2), false).is_empty());
        }
    }

    #[test]
    fn a_box_within_reach_of_a_targets_speed_may_continue_it() {
        let t = seen_once();
        let at = RigTime::from_secs_f64;
        // 0.2 s later: within 12 °/s · 0.2 s + 0.5 · 0.4° = 2.6°. 1.3° away
        // is halfway: 0.3 · (1 − 1.3 / 2.6) = 0.15; 2.7° is out of reach.
        let s = motion_match_score(&t, &square_at(20.3), at(1.2));
        assert!((s - 0.15).abs() < 1e-9, "{s}");
        assert_eq!(motion_match_score(&t, &square_at(21.7), at(1.2)), 0.0);
        // 0.5 s later the reach is 6.2°: 0.3 · (1 − 2.7 / 6.2). Past the
        // 0.5 s gap only 4 °/s: 4 · 0.6 + 0.2 = 2.6° at 0.6 s.
        let s = motion_match_score(&t, &square_at(21.7), at(1.5));
        assert!((s - 0.3 * (1.0 - 2.7 / 6.2)).abs() < 1e-9, "{s}");
        assert_eq!(motion_match_score(&t, &square_at(21.7), at(1.6)), 0.0);
        // At a slow car's 4 °/s, 0.2 s gives 1.0°: 1.3° is out of reach.
        assert_eq!(
            strayed_match_score(&t, &square_at(20.3), at(1.2), SLOW_DPS),
            0.0
        );
        // Twice the size, before the last look, a car seen still twice
        // (parked) or a loosely placed one (σ 0.06°): never.
        let wide = GazeBox::from_centre_size(DVec2::new(20.3, 0.0), DVec2::new(0.8, 0.4));
        assert_eq!(motion_match_score(&t, &wide, at(1.2)), 0.0);
        assert_eq!(motion_match_score(&t, &square_at(19.1), at(0.9)), 0.0);
        let parked = Target {
            observations: 2,
            ..seen_once()
        };
        let loose = Target {
            sigma: DVec2::splat(0.06),
            ..seen_once()
        };
        for t in [parked, loose] {
            assert_eq!(motion_match_score(&t, &square_at(20.3), at(1.2)), 0.0);
        }
    }

    #[test]
    fn a_panorama_box_no_target_holds_moves_a_target_that_left() {
        let now = RigTime::from_secs_f64(1.2);
        let gone = seen_once();
        let held = Target {
            id: 2,
            bbox: square_at(10.0),
            ..seen_once()
        };
        // The box at 10° holds target 2; the one at 20.3° holds none and
        // target 1 left 19° and can reach it (score 0.15).
        let boxes = [square_at(10.0), square_at(20.3)];
        assert_eq!(
            panorama_moves(&[&gone, &held], &boxes, now),
            vec![None, Some(0)]
        );
        // A box on 19° still holds it: it has not left.
        let boxes = [square_at(19.0), square_at(20.3)];
        assert_eq!(
            panorama_moves(&[&gone, &held], &boxes, now),
            vec![None, None]
        );
        // A parked car does not move.
        let parked = Target {
            observations: 2,
            ..seen_once()
        };
        let boxes = [square_at(10.0), square_at(20.3)];
        assert_eq!(
            panorama_moves(&[&parked, &held], &boxes, now),
            vec![None, None]
        );
        // Following takes the box, 1.3° / 0.2 s = 6.5 °/s, and awaits a look.
        let mut t = seen_once();
        follow_to_panorama(&mut t, square_at(20.3), DVec2::splat(0.02), now);
        assert!((t.velocity.x - 6.5).abs() < 1e-6, "{}", t.velocity);
        assert_eq!((t.last_seen, t.last_offset_px), (now, None));
    }

    /// A target of the car's size seen once, still, at `x` at 2 s.
    fn seen_once_later(x: f64) -> Target {
        Target {
            id: 2,
            bbox: square_at(x),
            confidence: 0.8,
            first_seen: RigTime::from_secs_f64(2.0),
            last_seen: RigTime::from_secs_f64(2.0),
            observations: 1,
            ..target(0.8, DVec2::ZERO, 2.0)
        }
    }

    #[test]
    fn with_a_learned_sigma_a_later_look_in_a_slow_cars_reach_joins() {
        let old = seen_once();
        let left = Vacated(BTreeMap::from([(1, RigTime::from_secs_f64(1.2))]));
        // 1 s later a slow car reaches 4 °/s · 1 s + 0.2° = 4.2°: 2° away
        // joins (with a learned σ only), 4.5° away does not.
        let near = seen_once_later(21.0);
        assert_eq!(track_joins(&[&old, &near], &left, true), vec![(0, 1)]);
        assert!(track_joins(&[&old, &near], &left, false).is_empty());
        assert!(track_joins(&[&old, &seen_once_later(23.5)], &left, true).is_empty());
        // The later target takes the motion 2° / 1 s, the better
        // confidence and the looks; its box stays.
        let mut y = near.clone();
        absorb(&mut y, &old);
        assert!(
            (y.velocity - DVec2::new(2.0, 0.0)).length() < 1e-9,
            "{}",
            y.velocity
        );
        assert_eq!((y.confidence, y.observations, y.bbox), (0.8, 2, near.bbox));
        // A track already moving keeps its own velocity.
        let mut moving = later_track(21.0);
        absorb(&mut moving, &old);
        assert_eq!(moving.velocity, DVec2::new(2.0, 0.0));
    }
}
