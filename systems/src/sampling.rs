//! Drawing particles: an alias table for O(1) draws from a map, the paper's
//! Gaussian-mixture proposal, and best-candidate spreading so that the
//! particles of one stage do not pile onto each other.

use glam::DVec2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Walker–Vose alias table: O(n) to build, O(1) per draw.
#[derive(Clone, Debug)]
pub struct AliasTable {
    prob: Vec<f64>,
    alias: Vec<u32>,
}

impl AliasTable {
    /// `None` if every weight is zero (or there are none).
    pub fn new(weights: &[f64]) -> Option<AliasTable> {
        let n = weights.len();
        let total: f64 = weights.iter().filter(|w| w.is_finite() && **w > 0.0).sum();
        if n == 0 || total <= 0.0 {
            return None;
        }
        let mut prob: Vec<f64> = weights
            .iter()
            .map(|&w| {
                if w.is_finite() && w > 0.0 {
                    w * n as f64 / total
                } else {
                    0.0
                }
            })
            .collect();
        let mut alias = vec![0u32; n];
        let (mut small, mut large): (Vec<usize>, Vec<usize>) = (0..n).partition(|&i| prob[i] < 1.0);
        while let (Some(s), Some(&l)) = (small.pop(), large.last()) {
            alias[s] = l as u32;
            prob[l] -= 1.0 - prob[s];
            if prob[l] < 1.0 {
                large.pop();
                small.push(l);
            }
        }
        for i in large.into_iter().chain(small) {
            prob[i] = 1.0;
        }
        Some(AliasTable { prob, alias })
    }

    pub fn len(&self) -> usize {
        self.prob.len()
    }

    pub fn is_empty(&self) -> bool {
        self.prob.is_empty()
    }

    pub fn sample(&self, rng: &mut ChaCha8Rng) -> usize {
        let i = rng.random_range(0..self.prob.len());
        if rng.random::<f64>() < self.prob[i] {
            i
        } else {
            self.alias[i] as usize
        }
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

/// One component of the proposal: a retained particle's gaze, normalised
/// weight and spread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Component {
    pub centre: DVec2,
    pub weight: f64,
    pub sigma: DVec2,
}

/// The paper's proposal `q(x_k | x_{k−1}, z) = Σ_i w̃_i · N(·, σ_i² I)`.
/// The paper writes the mean as `w̃_i`; it means the retained particle's
/// gaze (a weight is not a position), so each component is a Gaussian
/// centred on a retained particle, chosen with probability `w̃_i`.
pub fn draw_from_proposal(
    components: &[Component],
    table: &AliasTable,
    rng: &mut ChaCha8Rng,
) -> (usize, DVec2) {
    let i = table.sample(rng);
    let c = components[i];
    (i, c.centre + normal2(rng) * c.sigma)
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
    fn alias_draws_follow_the_weights() {
        let t = AliasTable::new(&[1.0, 0.0, 3.0]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut counts = [0usize; 3];
        for _ in 0..40_000 {
            counts[t.sample(&mut rng)] += 1;
        }
        assert_eq!(counts[1], 0);
        let share = counts[2] as f64 / 40_000.0;
        assert!((share - 0.75).abs() < 0.01, "{share}");
        assert!(AliasTable::new(&[0.0, 0.0]).is_none());
    }

    #[test]
    fn proposal_centres_on_the_retained_particles() {
        let comps = [
            Component {
                centre: DVec2::new(1.0, 2.0),
                weight: 0.9,
                sigma: DVec2::splat(0.01),
            },
            Component {
                centre: DVec2::new(-5.0, 0.0),
                weight: 0.1,
                sigma: DVec2::splat(0.01),
            },
        ];
        let table = AliasTable::new(&[0.9, 0.1]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut near_first = 0;
        for _ in 0..1000 {
            let (i, g) = draw_from_proposal(&comps, &table, &mut rng);
            assert!((g - comps[i].centre).length() < 0.1);
            near_first += (i == 0) as usize;
        }
        assert!((850..950).contains(&near_first));
    }

    #[test]
    fn best_candidate_keeps_away_from_chosen() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let chosen = [DVec2::ZERO];
        let p = best_candidate(|| DVec2::new(rng.random_range(-1.0..1.0), 0.0), &chosen, 16);
        assert!(p.x.abs() > 0.7);
    }
}
