//! Mirror scheduling: visiting a stage's gazes in the order that costs the
//! least rig time under the ramp-limited mirror model (Chebyshev moves).
//! Nearest neighbour builds a tour, 2-opt and Or-opt improve it. All are
//! quadratic (and the cost matrix is n² in memory), so stages of more than
//! [`EXACT_LIMIT`] gazes take a Hilbert-curve order improved by 2-opt
//! within a sliding window instead: O(n log n) time, O(n) memory.

use glam::DVec2;
use saccade_components::search::TourSearch;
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

/// The largest stage scheduled with the full cost matrix.
pub const EXACT_LIMIT: usize = 256;

/// Segment lengths the windowed 2-opt of large stages tries.
const WINDOW: usize = 24;

/// A visit order of `gazes` from `start` that keeps rig time low, the
/// tour improved as `search` says.
pub fn schedule(
    model: &MirrorModel,
    timing: &CameraTiming,
    start: DVec2,
    gazes: &[DVec2],
    search: TourSearch,
) -> Vec<usize> {
    if gazes.len() <= EXACT_LIMIT {
        schedule_exact(model, timing, start, gazes, search)
    } else {
        schedule_large(model, timing, start, gazes)
    }
}

/// Nearest neighbour, then 2-opt (and Or-opt, if `search` says) until
/// nothing shortens the open tour. Costs come from a matrix computed once
/// (node 0 is the start).
pub fn schedule_exact(
    model: &MirrorModel,
    timing: &CameraTiming,
    start: DVec2,
    gazes: &[DVec2],
    search: TourSearch,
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
    let mut rounds = 0;
    let or = search == TourSearch::OrOpt;
    while rounds < 50 && (two_opt(&c, &mut tour) | (or && or_opt(&c, &mut tour))) {
        rounds += 1;
    }
    tour.into_iter().map(|k| k - 1).collect()
}

/// One sweep of 2-opt over an open tour of nodes after node 0: every
/// segment reversal that shortens it. Whether any did.
fn two_opt(c: &impl Fn(usize, usize) -> u64, tour: &mut [usize]) -> bool {
    let n = tour.len();
    let mut improved = false;
    for i in 0..n {
        for j in i + 1..n {
            // Reverse tour[i..=j]: edges (prev, t[i]) and (t[j], t[j+1]).
            let prev = if i == 0 { 0 } else { tour[i - 1] };
            let next = (j + 1 < n).then(|| tour[j + 1]);
            if reversal_shortens(c, prev, tour[i], tour[j], next) {
                tour[i..=j].reverse();
                improved = true;
            }
        }
    }
    improved
}

/// Longest run of visits [`or_opt`] moves.
const OR_OPT_RUN: usize = 3;

/// One sweep of Or-opt over an open tour of nodes after node 0: every run
/// of up to [`OR_OPT_RUN`] consecutive visits moved, either way round, to
/// the gap where it shortens the tour most, if any does. 2-opt only
/// reverses, so it leaves a gaze stranded on the far side of a hop that
/// moving it would save. Whether any move was made.
fn or_opt(c: &impl Fn(usize, usize) -> u64, tour: &mut Vec<usize>) -> bool {
    // The cost of a hop to a node, or to the tour's open end (free).
    let to = |a: usize, b: Option<usize>| b.map_or(0, |b| c(a, b) as i64);
    let mut improved = false;
    for len in 1..=OR_OPT_RUN {
        let mut i = 0;
        while i + len <= tour.len() {
            let run: Vec<usize> = tour[i..i + len].to_vec();
            let prev = if i == 0 { 0 } else { tour[i - 1] };
            let next = tour.get(i + len).copied();
            let freed = c(prev, run[0]) as i64 + to(run[len - 1], next) - to(prev, next);
            let rest: Vec<usize> = [&tour[..i], &tour[i + len..]].concat();
            // Gap g is between rest[g − 1] (node 0 for g = 0) and rest[g].
            let mut best: Option<(i64, usize, bool)> = None;
            for g in (0..=rest.len()).filter(|&g| g != i) {
                let a = if g == 0 { 0 } else { rest[g - 1] };
                let b = rest.get(g).copied();
                for reversed in [false, true] {
                    let (first, last) = match reversed {
                        false => (run[0], run[len - 1]),
                        true => (run[len - 1], run[0]),
                    };
                    let added = c(a, first) as i64 + to(last, b) - to(a, b);
                    let gain = freed - added;
                    if gain > 0 && best.is_none_or(|(g0, _, _)| gain > g0) {
                        best = Some((gain, g, reversed));
                    }
                }
            }
            match best {
                Some((_, g, reversed)) => {
                    let mut moved = run;
                    if reversed {
                        moved.reverse();
                    }
                    let mut next_tour = rest;
                    next_tour.splice(g..g, moved);
                    *tour = next_tour;
                    improved = true;
                }
                None => i += 1,
            }
        }
    }
    improved
}

/// Hilbert-curve order from whichever end lies nearer `start`, then
/// 2-opt over segments of at most [`WINDOW`] visits, a few sweeps.
pub fn schedule_large(
    model: &MirrorModel,
    timing: &CameraTiming,
    start: DVec2,
    gazes: &[DVec2],
) -> Vec<usize> {
    let n = gazes.len();
    if n == 0 {
        return Vec::new();
    }
    let (lo, hi) = gazes
        .iter()
        .fold((gazes[0], gazes[0]), |(lo, hi), g| (lo.min(*g), hi.max(*g)));
    let span = (hi - lo).max_element().max(1e-9);
    let cells = 1u32 << 16;
    let key = |g: DVec2| {
        let q = ((g - lo) / span * (cells - 1) as f64).round();
        hilbert_index(cells, q.x as u32, q.y as u32)
    };
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (key(gazes[i]), i));
    let c = |a: DVec2, b: DVec2| hop_cost(model, timing, a, b);
    if c(start, gazes[order[n - 1]]) < c(start, gazes[order[0]]) {
        order.reverse();
    }
    let at = |tour: &[usize], k: usize| if k == 0 { start } else { gazes[tour[k - 1]] };
    for _ in 0..4 {
        let mut improved = false;
        for i in 0..n {
            for j in i + 1..(i + WINDOW).min(n) {
                let (b, d) = (gazes[order[i]], gazes[order[j]]);
                let next = (j + 1 < n).then(|| gazes[order[j + 1]]);
                if reversal_shortens(&c, at(&order, i), b, d, next) {
                    order[i..=j].reverse();
                    improved = true;
                }
            }
        }
        if !improved {
            break;
        }
    }
    order
}

/// Whether reversing the tour segment `b … d` (entered from `a`, left to
/// `next`, if any) shortens the open tour: edges (a, b) and (d, next)
/// become (a, d) and (b, next).
fn reversal_shortens<N: Copy>(c: &impl Fn(N, N) -> u64, a: N, b: N, d: N, next: Option<N>) -> bool {
    let before = c(a, b) + next.map_or(0, |e| c(d, e));
    let after = c(a, d) + next.map_or(0, |e| c(b, e));
    after < before
}

/// Position of cell `(x, y)` along the Hilbert curve over a `side`×`side`
/// grid (`side` a power of two).
pub fn hilbert_index(side: u32, mut x: u32, mut y: u32) -> u64 {
    let mut d = 0u64;
    let mut s = side / 2;
    while s > 0 {
        let rx = u32::from(x & s > 0);
        let ry = u32::from(y & s > 0);
        d += s as u64 * s as u64 * ((3 * rx) ^ ry) as u64;
        if ry == 0 {
            if rx == 1 {
                x = side - 1 - x;
                y = side - 1 - y;
            }
            std::mem::swap(&mut x, &mut y);
        }
        s /= 2;
    }
    d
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

    fn random_gazes(seed: u64, n: usize) -> Vec<DVec2> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| DVec2::new(rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0)))
            .collect()
    }

    /// The schedule is a permutation and cuts the sampled order's rig time
    /// at least three times.
    fn assert_saves_three_times(gazes: &[DVec2]) {
        let (m, t) = (MirrorModel::default(), CameraTiming::SEARCH);
        let sampled: Vec<usize> = (0..gazes.len()).collect();
        let order = schedule(&m, &t, DVec2::ZERO, gazes, TourSearch::OrOpt);
        let mut sorted = order.clone();
        sorted.sort();
        assert_eq!(sorted, sampled, "a permutation");
        let before = tour_cost(&m, &t, DVec2::ZERO, gazes, &sampled);
        let after = tour_cost(&m, &t, DVec2::ZERO, gazes, &order);
        assert!(before as f64 / after as f64 >= 3.0, "{before} → {after}");
    }

    #[test]
    fn scheduling_cuts_a_random_stage_by_more_than_three() {
        assert_saves_three_times(&random_gazes(9, 60));
    }

    #[test]
    fn the_hilbert_curve_visits_a_4x4_grid_in_its_order() {
        // The order-2 curve as drawn by hand, d = 0..15.
        let cells = [
            (0, 0),
            (1, 0),
            (1, 1),
            (0, 1),
            (0, 2),
            (0, 3),
            (1, 3),
            (1, 2),
            (2, 2),
            (2, 3),
            (3, 3),
            (3, 2),
            (3, 1),
            (2, 1),
            (2, 0),
            (3, 0),
        ];
        for (d, &(x, y)) in cells.iter().enumerate() {
            assert_eq!(hilbert_index(4, x, y), d as u64, "cell ({x}, {y})");
        }
        // On a larger grid every step is to a neighbouring cell.
        let mut by_d = vec![(0u32, 0u32); 64];
        for x in 0..8 {
            for y in 0..8 {
                by_d[hilbert_index(8, x, y) as usize] = (x, y);
            }
        }
        for w in by_d.windows(2) {
            let step = w[0].0.abs_diff(w[1].0) + w[0].1.abs_diff(w[1].1);
            assert_eq!(step, 1, "{:?} → {:?}", w[0], w[1]);
        }
    }

    #[test]
    fn large_stages_are_scheduled_in_linear_memory_and_still_save_three_times() {
        assert_saves_three_times(&random_gazes(4, 5000));
    }

    #[test]
    fn the_large_scheduler_is_close_to_the_exact_one_at_the_limit() {
        let (m, t) = (MirrorModel::default(), CameraTiming::SEARCH);
        let gazes = random_gazes(5, EXACT_LIMIT);
        let exact = schedule_exact(&m, &t, DVec2::ZERO, &gazes, TourSearch::OrOpt);
        let large = schedule_large(&m, &t, DVec2::ZERO, &gazes);
        let (e, l) = (
            tour_cost(&m, &t, DVec2::ZERO, &gazes, &exact),
            tour_cost(&m, &t, DVec2::ZERO, &gazes, &large),
        );
        assert!((l as f64) < 1.25 * e as f64, "exact {e} ns, large {l} ns");
    }

    #[test]
    fn or_opt_moves_a_stranded_visit_to_where_it_saves_most() {
        // Nodes on a line at their own numbers, the tour 0 → 2 → 3 → 1
        // (2 + 1 + 2 = 5). Moving 1 to between 0 and 2 frees its hop of 2
        // and adds 1 + 1 − 2 = 0: 0 → 1 → 2 → 3, cost 3. Moving 3 to the
        // end or 2 anywhere saves nothing.
        let c = |a: usize, b: usize| a.abs_diff(b) as u64;
        let mut tour = vec![2, 3, 1];
        assert!(or_opt(&c, &mut tour));
        assert_eq!(tour, [1, 2, 3]);
        assert!(!or_opt(&c, &mut tour), "nothing left to move");
    }

    #[test]
    fn or_opt_shortens_tours_two_opt_has_finished_with() {
        let (m, t) = (MirrorModel::default(), CameraTiming::SEARCH);
        let mut shorter = 0;
        for seed in 0..20 {
            let gazes = random_gazes(100 + seed, 40);
            let node = |k: usize| if k == 0 { DVec2::ZERO } else { gazes[k - 1] };
            let c = |a: usize, b: usize| hop_cost(&m, &t, node(a), node(b));
            let mut tour: Vec<usize> = (1..=40).collect();
            while two_opt(&c, &mut tour) {}
            let cost = |tour: &[usize]| {
                let order: Vec<usize> = tour.iter().map(|k| k - 1).collect();
                tour_cost(&m, &t, DVec2::ZERO, &gazes, &order)
            };
            let before = cost(&tour);
            or_opt(&c, &mut tour);
            let mut sorted = tour.clone();
            sorted.sort();
            assert_eq!(sorted, (1..=40).collect::<Vec<_>>(), "a permutation");
            let after = cost(&tour);
            assert!(after <= before, "seed {seed}: {before} → {after}");
            shorter += usize::from(after < before);
        }
        assert!(shorter >= 10, "{shorter} of 20 shortened");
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
