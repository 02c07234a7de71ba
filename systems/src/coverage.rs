//! Greedy coverage planning: of several candidate gazes drawn from the map,
//! take the one whose frame holds the most not-yet-seen probability mass,
//! then count that frame as seen and pick the next. Random draws, even
//! spread out, leave a third of an area unseen after as many frames as it
//! takes to tile it; greedy coverage tiles it.

use glam::DVec2;
use saccade_components::GazeBox;
pub use saccade_components::coverage::CoverageMap;

/// Picks `n` gazes greedily: each the best of `k` candidates by the mass
/// its footprint (`size` degrees, seen well inside `edge` of its rim) would
/// see, which is then counted as seen with probability `pd`.
pub fn plan_coverage(
    map: &mut CoverageMap,
    n: usize,
    k: usize,
    size: DVec2,
    edge: f64,
    pd: f64,
    mut candidate: impl FnMut() -> DVec2,
) -> Vec<DVec2> {
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let mut best = candidate();
        let mut best_mass = map.mass_in(GazeBox::from_centre_size(best, size));
        for _ in 1..k {
            let c = candidate();
            let m = map.mass_in(GazeBox::from_centre_size(c, size));
            if m > best_mass {
                best = c;
                best_mass = m;
            }
        }
        let fp = GazeBox::from_centre_size(best, size);
        map.scale_in(fp.expanded(-edge), 1.0 - pd);
        out.push(best);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use saccade_components::FieldOfRegard;

    #[test]
    fn greedy_coverage_tiles_a_uniform_strip() {
        // A 10° × 2° strip of uniform mass; frames of 2° × 2°: five frames
        // tile it, and greedy planning sees nearly all of it with five.
        let field = FieldOfRegard::default();
        let pts = (0..100).flat_map(|i| {
            (0..20).map(move |j| {
                (
                    DVec2::new(-5.0 + 0.1 * i as f64 + 0.05, 0.1 * j as f64 + 0.05),
                    1.0,
                )
            })
        });
        let mut map = CoverageMap::from_points(&field, 0.1, pts);
        let before = map.total();
        let mut x = 0u32;
        // Candidates on a fine sweep along the strip.
        let gazes = plan_coverage(&mut map, 5, 40, DVec2::splat(2.0), 0.0, 1.0, || {
            x = (x + 37) % 100;
            DVec2::new(-5.0 + 0.1 * x as f64 + 0.05, 1.0)
        });
        assert_eq!(gazes.len(), 5);
        let seen = 1.0 - map.total() / before;
        assert!(seen > 0.9, "saw {seen}");
    }
}
