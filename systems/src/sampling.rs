//! Drawing particles: a cumulative table for O(log n) draws from a map, the paper's
//! Gaussian-mixture proposal, and best-candidate spreading so that the
//! particles of one stage do not pile onto each other.

use glam::DVec2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use saccade_components::search::ProposalComponent;

/// A cumulative table: one pass to build, O(log n) per draw by bisection.
/// The search's maps change every stage and serve about a thousand draws
/// each, so building dominates: a prefix sum over a 200 × 200 map builds
/// about fifteen times faster than a Walker–Vose alias table, whose O(1)
/// draws would only pay off over hundreds of thousands of them.
#[derive(Clone, Debug)]
pub struct CdfTable {
    /// `cumulative[i]`: the sum of the usable weights `0..=i`.
    cumulative: Vec<f64>,
    /// The last index with a positive weight (the answer to a draw that
    /// rounds up to the total).
    last: usize,
}

impl CdfTable {
    /// `None` if no weight is positive and finite (or there are none);
    /// negative, NaN and infinite weights count as zero.
    pub fn new(weights: &[f64]) -> Option<CdfTable> {
        let mut cumulative = Vec::with_capacity(weights.len());
        let mut sum = 0.0;
        let mut last = None;
        for (i, &w) in weights.iter().enumerate() {
            if w.is_finite() && w > 0.0 {
                sum += w;
                last = Some(i);
            }
            cumulative.push(sum);
        }
        Some(CdfTable {
            cumulative,
            last: last?,
        })
    }

    pub fn len(&self) -> usize {
        self.cumulative.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cumulative.is_empty()
    }

    pub fn total(&self) -> f64 {
        self.cumulative[self.last]
    }

    /// The index whose slice of `[0, total)` holds `u · total`, for `u` in
    /// `[0, 1)`: zero weights own no slice and are never returned.
    pub fn index_at(&self, u: f64) -> usize {
        let x = u * self.total();
        self.cumulative.partition_point(|&c| c <= x).min(self.last)
    }

    pub fn sample(&self, rng: &mut ChaCha8Rng) -> usize {
        self.index_at(rng.random::<f64>())
    }
}

/// A standard normal pair by Box–Muller.
pub fn normal2(rng: &mut ChaCha8Rng) -> DVec2 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    let r = (-2.0 * u1.ln()).sqrt();
    let phi = std::f64::consts::TAU * u2;
    DVec2::new(r * phi.cos(), r * phi.sin())
}

/// The paper's proposal `q(x_k | x_{k−1}, z) = Σ_i w̃_i · N(·, σ_i² I)`.
/// The paper writes the mean as `w̃_i`; it means the retained particle's
/// gaze (a weight is not a position), so each component is a Gaussian
/// centred on a retained particle, chosen with probability `w̃_i`.
pub fn draw_from_proposal(
    components: &[ProposalComponent],
    table: &CdfTable,
    rng: &mut ChaCha8Rng,
) -> (usize, DVec2) {
    let i = table.sample(rng);
    let c = &components[i];
    (i, c.gaze + normal2(rng) * c.sigma)
}

/// The next stage's children of the retained particles, at most `most`,
/// as `(gaze, weight, σ)`. Probability searching (`ppm-ps`) looks again
/// where each target was refined: the first child of every component at
/// its centre itself (the refined, predicted centre), a second for a wide
/// spread (σ > 0.15°) drawn from `N(centre, σ²)`. With `proportional`
/// (MPF's resampling, `rpm`) each child is a draw from the mixture `q`
/// ([`draw_from_proposal`]), so heavier particles get more.
pub fn place_children(
    components: &[ProposalComponent],
    proportional: bool,
    most: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<(DVec2, f64, DVec2)> {
    let mut out = Vec::new();
    if proportional {
        let weights: Vec<f64> = components.iter().map(|c| c.weight).collect();
        if let Some(table) = CdfTable::new(&weights) {
            for _ in 0..most {
                let (i, g) = draw_from_proposal(components, &table, rng);
                out.push((g, components[i].weight, components[i].sigma));
            }
        }
        return out;
    }
    for c in components {
        let children = if c.sigma.max_element() > 0.15 { 2 } else { 1 };
        for k in 0..children {
            if out.len() >= most {
                return out;
            }
            let g = if k == 0 {
                c.gaze
            } else {
                c.gaze + normal2(rng) * c.sigma
            };
            out.push((g, c.weight, c.sigma));
        }
    }
    out
}

/// Mitchell's best candidate: of `k` draws, the one farthest (Chebyshev)
/// from every gaze already chosen. Keeps a stage's particles apart.
pub fn best_candidate(mut draw: impl FnMut() -> DVec2, chosen: &[DVec2], k: usize) -> DVec2 {
    let mut best = draw();
    if chosen.is_empty() {
        return best;
    }
    let far = |p: DVec2| {
        chosen
            .iter()
            .map(|c| (p - *c).abs().max_element())
            .fold(f64::MAX, f64::min)
    };
    let mut best_d = far(best);
    for _ in 1..k {
        let p = draw();
        let d = far(p);
        if d > best_d {
            best = p;
            best_d = d;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn table_slices_follow_the_weights() {
        // Weights 1, 0, 3 own [0, 1), nothing and [1, 4) of the total 4.
        let t = CdfTable::new(&[1.0, 0.0, 3.0]).unwrap();
        assert_eq!(t.total(), 4.0);
        assert_eq!(t.index_at(0.0), 0);
        assert_eq!(t.index_at(0.249), 0);
        assert_eq!(t.index_at(0.25), 2);
        assert_eq!(t.index_at(0.999_999), 2);
        // Trailing zeros and unusable weights are never drawn.
        let z = CdfTable::new(&[0.0, 2.0, f64::NAN, -1.0, 0.0]).unwrap();
        assert_eq!(z.index_at(0.0), 1);
        assert_eq!(z.index_at(1.0 - f64::EPSILON), 1);
        assert!(CdfTable::new(&[0.0, 0.0]).is_none());
        assert!(CdfTable::new(&[]).is_none());
    }

    #[test]
    fn draws_follow_the_weights() {
        let t = CdfTable::new(&[1.0, 0.0, 3.0]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut counts = [0usize; 3];
        for _ in 0..40_000 {
            counts[t.sample(&mut rng)] += 1;
        }
        assert_eq!(counts[1], 0);
        let share = counts[2] as f64 / 40_000.0;
        assert!((share - 0.75).abs() < 0.01, "{share}");
    }

    #[test]
    fn proposal_centres_on_the_retained_particles() {
        let comps = [
            component(DVec2::new(1.0, 2.0), 0.9, 0.01),
            component(DVec2::new(-5.0, 0.0), 0.1, 0.01),
        ];
        let table = CdfTable::new(&[0.9, 0.1]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut near_first = 0;
        for _ in 0..1000 {
            let (i, g) = draw_from_proposal(&comps, &table, &mut rng);
            assert!((g - comps[i].gaze).length() < 0.1);
            near_first += (i == 0) as usize;
        }
        assert!((850..950).contains(&near_first));
    }

    fn component(gaze: DVec2, weight: f64, sigma: f64) -> ProposalComponent {
        ProposalComponent {
            gaze,
            weight,
            sigma: DVec2::splat(sigma),
            target: 0,
        }
    }

    #[test]
    fn probability_searching_looks_again_at_each_refined_centre() {
        let comps = [
            component(DVec2::new(1.0, 2.0), 0.7, 0.05),
            component(DVec2::new(-5.0, 0.0), 0.3, 0.3),
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let kids = place_children(&comps, false, 10, &mut rng);
        // One child on the first centre; the wide one (σ 0.3° > 0.15°)
        // has two: on its centre, and one drawn around it.
        assert_eq!(kids.len(), 3);
        assert_eq!(kids[0], (DVec2::new(1.0, 2.0), 0.7, DVec2::splat(0.05)));
        assert_eq!(kids[1], (DVec2::new(-5.0, 0.0), 0.3, DVec2::splat(0.3)));
        assert_ne!(kids[2].0, DVec2::new(-5.0, 0.0));
        assert!((kids[2].0 - DVec2::new(-5.0, 0.0)).length() < 2.0);
        // At most `most`, in component order.
        assert_eq!(place_children(&comps, false, 2, &mut rng).len(), 2);
        // Proportional: `most` draws from the mixture.
        let drawn = place_children(&comps, true, 50, &mut rng);
        assert_eq!(drawn.len(), 50);
        assert!(
            drawn
                .iter()
                .all(|(g, w, _)| (*w == 0.7) == ((*g - DVec2::new(1.0, 2.0)).length() < 1.0))
        );
    }

    #[test]
    fn best_candidate_keeps_away_from_chosen() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let chosen = [DVec2::ZERO];
        let p = best_candidate(|| DVec2::new(rng.random_range(-1.0..1.0), 0.0), &chosen, 16);
        assert!(p.x.abs() > 0.7);
    }
}
