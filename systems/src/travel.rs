//! Travel-aware search: a stage's tour spends its rig time exposing, not
//! slewing. A gaze costs `max(frame period, move + exposure)`, so a move
//! of up to [`free_reach`] (2.0° on the paper's rig: five 0.25 ms steps in
//! the 1.49 ms a frame period leaves after the exposure) is free, and a
//! longer hop between two of a stage's gazes wastes camera frames. The
//! search puts gazes on those hops instead ([`waypoints`]), each moved to
//! where the posterior holds the most unseen mass near its place on the
//! way: the exploration a stage would do anyway, where the mirror passes.

use glam::DVec2;
use saccade_components::{CameraTiming, Gaze, MirrorModel, chebyshev};

/// The longest Chebyshev move (degrees) whose gaze costs no more than one
/// frame period: `floor((period − exposure − settle) / step time)` steps.
pub fn free_reach(model: &MirrorModel, timing: &CameraTiming) -> f64 {
    let spare_ms = timing.frame_period().as_ms() - timing.exposure().as_ms() - model.settle_ms;
    let steps = (spare_ms / model.step_ms + 1e-9).floor().max(1.0);
    steps * model.step_deg
}

/// Share of the free reach the waypoints of a hop are spaced at, so that
/// a waypoint can move by [`SLACK`] of it each way and both its hops stay
/// free.
pub const SPACING: f64 = 0.8;
/// How far (a share of the free reach, per axis) a waypoint may move from
/// its place on the line.
pub const SLACK: f64 = 0.1;

/// Places on the hops of a tour for at most `room` more gazes: a hop of
/// Chebyshev length `d` from the tour's start through `tour` (gazes in
/// visit order) gets `ceil(d / (SPACING · reach)) − 1` evenly spaced
/// points, hops taken longest first (the most frames saved for a gaze).
pub fn waypoints(start: Gaze, tour: &[Gaze], reach: f64, room: usize) -> Vec<Gaze> {
    let mut hops: Vec<(f64, Gaze, Gaze)> = std::iter::once(start)
        .chain(tour.iter().copied())
        .zip(tour.iter().copied())
        .map(|(a, b)| (chebyshev(a, b), a, b))
        .filter(|(d, _, _)| *d > reach)
        .collect();
    hops.sort_by(|x, y| y.0.total_cmp(&x.0));
    let mut out = Vec::new();
    for (d, a, b) in hops {
        let m = (d / (SPACING * reach)).ceil() as usize - 1;
        for j in 1..=m {
            if out.len() >= room {
                return out;
            }
            out.push(a + (b - a) * (j as f64 / (m + 1) as f64));
        }
    }
    out
}

/// The square a waypoint at `at` may move within.
pub fn slack_box(at: Gaze, reach: f64) -> (DVec2, DVec2) {
    let s = DVec2::splat(SLACK * reach);
    (at - s, at + s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_free_reach_of_the_paper_rig_is_five_steps() {
        // (2.288 − 0.8) / 0.25 = 5.95 → 5 steps of 0.4°.
        let r = free_reach(&MirrorModel::default(), &CameraTiming::SEARCH);
        assert!((r - 2.0).abs() < 1e-12, "{r}");
    }

    #[test]
    fn long_hops_get_evenly_spaced_waypoints_longest_first() {
        // Hops from 0: to 1° (free), then 1° → 9° (8°: ceil(8 / 1.6) − 1
        // = 4 points, 1.6° apart), then 9° → 12° (3°: 1 point).
        let tour = [
            DVec2::new(1.0, 0.0),
            DVec2::new(9.0, 0.0),
            DVec2::new(12.0, 0.0),
        ];
        let w = waypoints(DVec2::ZERO, &tour, 2.0, 10);
        let xs: Vec<f64> = w.iter().map(|g| g.x).collect();
        let want = [2.6, 4.2, 5.8, 7.4, 10.5];
        assert_eq!(xs.len(), want.len());
        assert!(
            xs.iter().zip(want).all(|(x, w)| (x - w).abs() < 1e-12),
            "{xs:?}"
        );
        // Room for two: the longest hop's first two.
        assert_eq!(waypoints(DVec2::ZERO, &tour, 2.0, 2).len(), 2);
        assert!(waypoints(DVec2::ZERO, &tour[..1], 2.0, 10).is_empty());
    }
}
