//! The PPM posterior probability searching explores (DESIGN §5): the
//! regions' density on the coverage grid, lowered where frames looked and
//! found nothing, relaxed back towards the prior as rig time passes (cars
//! drive in), and spread a little before it is drawn from (a car under a
//! tree's canopy stands on the road beside it).

use saccade_components::coverage::{CoverageMap, Posterior};
use saccade_components::{GazeBox, RigTime};

/// The probability that a gaze that found nothing would have found a target
/// well inside its frame; cells there keep `1 − P_D` of their posterior,
/// cells near the frame's edge (where a target is only partly seen) half.
pub const DETECTION_PROBABILITY: f64 = 0.95;
/// How far inside the frame's edge a target counts as well inside, degrees.
pub const EDGE_DEG: f64 = 0.2;
/// How fast seen cells return to their prior as targets move in, seconds.
pub const RELAX_S: f64 = 8.0;
/// Squares of the coverage grid, degrees, and candidates per planned gaze.
pub const COVERAGE_CELL_DEG: f64 = 0.2;
pub const COVERAGE_CANDIDATES: usize = 24;
/// Share of the planning mass spread over a neighbourhood of ±1°.
pub const SPREAD_CELLS: usize = 5;
pub const SPREAD_SHARE: f64 = 0.3;

/// Lowers what a frame of `footprint` saw: the rim (partly seen targets)
/// keeps half, the inside `1 − P_D`.
pub fn lower_posterior(posterior: &mut Posterior, footprint: GazeBox) {
    let seen = &mut posterior.seen;
    seen.scale_in(footprint, 0.5);
    seen.scale_in(
        footprint.expanded(-EDGE_DEG),
        2.0 * (1.0 - DETECTION_PROBABILITY),
    );
}

/// Relaxes what was seen towards never seen: a square seen to `s` returns
/// to `1 − (1 − s)·e^(−Δt / RELAX_S)` after `Δt` seconds.
pub fn relax_posterior(posterior: &mut Posterior, now: RigTime) {
    let dt = now.since(posterior.updated).as_secs_f64();
    if dt <= 0.0 {
        return;
    }
    let keep = (-dt / RELAX_S).exp();
    for s in posterior.seen.mass.iter_mut() {
        *s = 1.0 - (1.0 - *s) * keep;
    }
    posterior.updated = now;
}

/// The coverage planner's map: the posterior, a share of it spread to the
/// neighbourhood.
pub fn planning_map(posterior: &Posterior) -> CoverageMap {
    let mut map = posterior.map();
    map.spread(SPREAD_CELLS, SPREAD_SHARE);
    map
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;
    use saccade_components::FieldOfRegard;

    /// A 4° × 4° field of 1° squares, each of mass 1, never seen.
    fn posterior() -> Posterior {
        let field = FieldOfRegard {
            h: [0.0, 4.0],
            v: [0.0, 4.0],
        };
        let points = (0..16).map(|i| (DVec2::new((i % 4) as f64 + 0.5, (i / 4) as f64 + 0.5), 1.0));
        let mut p = Posterior::default();
        p.set_prior(CoverageMap::from_points(&field, 1.0, points));
        p
    }

    #[test]
    fn a_frame_lowers_its_inside_to_one_minus_p_d_and_its_rim_to_half() {
        let mut p = posterior();
        // A 3° frame on (1.5°, 1.5°): squares with centres in [0, 3]² are
        // seen; those more than 0.2° inside its edge ([0.2, 2.8]²) are all
        // of them, so each keeps 0.5 · 2 · 0.05 = 0.05.
        lower_posterior(
            &mut p,
            GazeBox::from_centre_size(DVec2::splat(1.5), DVec2::splat(3.0)),
        );
        let m = p.map().mass;
        assert!(
            (m[0] - 0.05).abs() < 1e-12 && (m[10] - 0.05).abs() < 1e-12,
            "{m:?}"
        );
        assert_eq!(m[3], 1.0, "the square at 3.5° is outside");
        // A frame whose edge runs through centres 0.1° inside it: rim only.
        let mut p = posterior();
        lower_posterior(
            &mut p,
            GazeBox::new(DVec2::new(0.4, 0.4), DVec2::new(0.6, 0.6)),
        );
        assert_eq!(p.map().mass[0], 0.5);
    }

    #[test]
    fn what_was_seen_relaxes_towards_the_prior() {
        let mut p = posterior();
        p.seen.mass[0] = 0.2;
        // 8 s (RELAX_S) later: 1 − 0.8 · e⁻¹.
        relax_posterior(&mut p, RigTime::from_secs_f64(8.0));
        assert!((p.seen.mass[0] - (1.0 - 0.8 * (-1.0f64).exp())).abs() < 1e-12);
        assert_eq!(p.updated, RigTime::from_secs_f64(8.0));
        // No time passed: nothing changes.
        let before = p.clone();
        relax_posterior(&mut p, RigTime::from_secs_f64(8.0));
        assert_eq!(p, before);
    }

    #[test]
    fn the_planning_map_keeps_the_mass_and_spreads_some() {
        let mut p = posterior();
        p.seen.mass.iter_mut().skip(1).for_each(|s| *s = 0.0);
        let map = planning_map(&p);
        assert!((map.total() - 1.0).abs() < 1e-12);
        assert!(map.mass[0] < 1.0 && map.mass[1] > 0.0);
    }
}
