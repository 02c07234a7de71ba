//! Mirror scheduling: visiting a stage's gazes in the order that costs the
//! least rig time under the ramp-limited mirror model (Chebyshev moves).
//! Nearest neighbour builds a tour, 2-opt improves it.

use glam::DVec2;
use saccade_components::{CameraTiming, MirrorModel, RigDuration, gaze_cost};

/// Rig time of one gaze from `a` to `b`: `max(frame period, move + exposure)`.
pub fn hop_cost(model: &MirrorModel, timing: &CameraTiming, a: DVec2, b: DVec2) -> u64 {
    gaze_cost(model.move_duration(a, b), timing).0
}

/// Rig time (ns) of visiting `gazes` in `order` from `start`.
pub fn tour_cost(
    model: &MirrorModel,
    timing: &CameraTiming,
    start: DVec2,
    gazes: &[DVec2],
    order: &[usize],
) -> u64 {
    let mut at = start;
    let mut total = 0;
    for &i in order {
        total += hop_cost(model, timing, at, gazes[i]);
        at = gazes[i];
    }
    total
}

/// A visit order of `gazes` from `start`: nearest neighbour, then 2-opt
/// until no reversal of a segment shortens the open tour. Costs come from
/// a matrix computed once (node 0 is the start).
pub fn schedule(
    model: &MirrorModel,
    timing: &CameraTiming,
    start: DVec2,
    gazes: &[DVec2],
) -> Vec<usize> {
    let n = gazes.len();
    let node = |k: usize| if k == 0 { start } else { gazes[k - 1] };
    let m = n + 1;
    let mut cost = vec![0u64; m * m];
    for a in 0..m {
        for b in 0..m {
            cost[a * m + b] = hop_cost(model, timing, node(a), node(b));
        }
    }
    let c = |a: usize, b: usize| cost[a * m + b];
    // Tour of nodes 1..=n after the start node 0.
    let mut tour = Vec::with_capacity(n);
    let mut left: Vec<usize> = (1..=n).collect();
    let mut at = 0;
    while !left.is_empty() {
        let (k, _) = left
            .iter()
            .enumerate()
            .min_by_key(|&(_, &j)| (c(at, j), j))
            .expect("not empty");
        at = left.swap_remove(k);
        tour.push(at);
    }
    let prev = |tour: &[usize], i: usize| if i == 0 { 0 } else { tour[i - 1] };
    let mut improved = true;
    let mut rounds = 0;
    while improved && rounds < 50 {
        improved = false;
        rounds += 1;
        for i in 0..n {
            for j in i + 1..n {
                // Reverse tour[i..=j]: edges (prev, t[i]) and (t[j], t[j+1]).
                let a = prev(&tour, i);
                let (b, d) = (tour[i], tour[j]);
                let next = (j + 1 < n).then(|| tour[j + 1]);
                let before = c(a, b) + next.map_or(0, |e| c(d, e));
                let after = c(a, d) + next.map_or(0, |e| c(b, e));
                if after < before {
                    tour[i..=j].reverse();
                    improved = true;
                }
            }
        }
    }
    tour.into_iter().map(|k| k - 1).collect()
}

/// Predicted trigger offsets (from the stage start) of each visit.
pub fn predicted_triggers(
    model: &MirrorModel,
    timing: &CameraTiming,
    start: DVec2,
    gazes: &[DVec2],
    order: &[usize],
) -> Vec<RigDuration> {
    let mut at = start;
    let mut t = 0u64;
    order
        .iter()
        .map(|&i| {
            // The first move starts now; triggers then follow one gaze cost apart.
            t += if t == 0 {
                model.move_duration(at, gazes[i]).0
            } else {
                hop_cost(model, timing, at, gazes[i])
            };
            at = gazes[i];
            RigDuration(t)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn scheduling_cuts_a_random_stage_by_more_than_three() {
        let (m, t) = (MirrorModel::default(), CameraTiming::SEARCH);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let gazes: Vec<DVec2> = (0..60)
            .map(|_| DVec2::new(rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0)))
            .collect();
        let sampled: Vec<usize> = (0..gazes.len()).collect();
        let order = schedule(&m, &t, DVec2::ZERO, &gazes);
        let mut sorted = order.clone();
        sorted.sort();
        assert_eq!(sorted, sampled, "a permutation");
        let before = tour_cost(&m, &t, DVec2::ZERO, &gazes, &sampled);
        let after = tour_cost(&m, &t, DVec2::ZERO, &gazes, &order);
        assert!(before as f64 / after as f64 >= 3.0, "{before} → {after}");
    }

    #[test]
    fn a_tour_costs_its_hops() {
        let (m, t) = (MirrorModel::default(), CameraTiming::SEARCH);
        let gazes = [DVec2::new(0.2, 0.0), DVec2::new(10.2, 0.0)];
        // 0.2° hop: frame period 2 288 330 ns; 10° hop: 25 steps = 6.25 ms + 0.8 ms.
        assert_eq!(
            tour_cost(&m, &t, DVec2::ZERO, &gazes, &[0, 1]),
            2_288_330 + 7_050_000
        );
    }
}
