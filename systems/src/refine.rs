//! Coordinate refinement (paper §II-B): search pixels → gaze with
//! `ĝ = θ + α·(t − W/2)`, NMS, and variance voting with
//! `p_i = exp(−(1 − IoU(b_i, b_m))² / σ_t)` and weights `p_i / σ_i²`.

use glam::DVec2;
use saccade_components::detect::Detection;
use saccade_components::{Gaze, GazeBox, RigTime, SearchOptics};
use std::collections::BTreeMap;

/// A detection in gaze space.
#[derive(Clone, Debug, PartialEq)]
pub struct GazeDetection {
    pub bbox: GazeBox,
    pub score: f64,
    /// σ of `(min.x, min.y, max.x, max.y)` in degrees.
    pub sigma: [f64; 4],
    pub time: RigTime,
    /// Mirror gaze of the frame it came from.
    pub theta: Gaze,
    /// Which particle saw it.
    pub particle: u32,
}

/// A search-pixel detection on a frame taken at mirror gaze `theta`, in
/// gaze space: both corners through `ĝ = θ + α·(t − W/2)`, σ scaled by α.
pub fn detection_to_gaze(
    d: &Detection,
    theta: Gaze,
    optics: &SearchOptics,
    time: RigTime,
    particle: u32,
) -> GazeDetection {
    let a = optics.alpha_deg_per_px;
    GazeDetection {
        bbox: GazeBox::new(
            optics.refine_to_gaze(theta, d.min),
            optics.refine_to_gaze(theta, d.max),
        ),
        score: d.score,
        sigma: d.sigma.map(|s| s * a),
        time,
        theta,
        particle,
    }
}

/// The paper's voting weight `p_i = exp(−(1 − IoU)² / σ_t)`.
pub fn voting_weight(iou: f64, sigma_t: f64) -> f64 {
    (-(1.0 - iou).powi(2) / sigma_t).exp()
}

/// Variance voting: each coordinate of the refined box is
/// `Σ p_i b_i / σ_i² / Σ p_i / σ_i²` over the boxes overlapping `b_m`
/// (`members`, which include `m`). Returns the box and each coordinate's σ,
/// `1 / sqrt(Σ p_i / σ_i²)`.
pub fn variance_vote(
    dets: &[GazeDetection],
    m: usize,
    members: &[usize],
    sigma_t: f64,
) -> (GazeBox, [f64; 4]) {
    let bm = dets[m].bbox;
    let mut num = [0.0; 4];
    let mut den = [0.0; 4];
    for &i in members {
        let d = &dets[i];
        let p = voting_weight(d.bbox.iou(&bm), sigma_t);
        let coords = [d.bbox.min.x, d.bbox.min.y, d.bbox.max.x, d.bbox.max.y];
        for k in 0..4 {
            let w = p / d.sigma[k].max(1e-9).powi(2);
            num[k] += w * coords[k];
            den[k] += w;
        }
    }
    let c: [f64; 4] = std::array::from_fn(|k| num[k] / den[k]);
    let sigma: [f64; 4] = std::array::from_fn(|k| 1.0 / den[k].sqrt());
    (
        GazeBox::new(DVec2::new(c[0], c[1]), DVec2::new(c[2], c[3])),
        sigma,
    )
}

/// Greedy NMS: the highest-scoring box `m` takes every remaining box that
/// overlaps it at all (`IoU > 0`, the paper's voting set) as its members.
/// Returns `(m, members)` per kept box, in score order (ties by index).
pub fn nms_clusters(dets: &[GazeDetection]) -> Vec<(usize, Vec<usize>)> {
    greedy_groups(dets, |m| m.bbox, |m, i| i.bbox.iou(&m.bbox) > 0.0)
}

/// MPF's merging: boxes whose centres lie within `radius` degrees of a
/// stronger one join it.
pub fn merge_by_distance(dets: &[GazeDetection], radius: f64) -> Vec<(usize, Vec<usize>)> {
    greedy_groups(
        dets,
        |m| GazeBox::from_centre_size(m.bbox.centre(), DVec2::splat(2.0 * radius)),
        |m, i| (i.bbox.centre() - m.bbox.centre()).length() <= radius,
    )
}

/// In score order, each box not yet taken takes the remaining boxes that
/// `joins` it. A box can join `m` only if it touches `reach(m)`; boxes are
/// binned on a grid of the largest box's size, so each `m` looks at the
/// few bins its reach covers instead of every box (near-linear in the
/// number of boxes; the groups are the same as an all-pairs scan's).
fn greedy_groups(
    dets: &[GazeDetection],
    reach: impl Fn(&GazeDetection) -> GazeBox,
    joins: impl Fn(&GazeDetection, &GazeDetection) -> bool,
) -> Vec<(usize, Vec<usize>)> {
    let mut order: Vec<usize> = (0..dets.len()).collect();
    order.sort_by(|&a, &b| dets[b].score.total_cmp(&dets[a].score).then(a.cmp(&b)));
    let mut rank = vec![0; dets.len()];
    for (r, &i) in order.iter().enumerate() {
        rank[i] = r;
    }
    // Bins as large as the largest box or reach: a query covers ≤ 2 × 2.
    let cell = dets
        .iter()
        .map(|d| {
            d.bbox
                .size()
                .max_element()
                .max(reach(d).size().max_element())
        })
        .fold(1e-6, f64::max);
    let span = |b: &GazeBox| {
        let lo = (b.min / cell).floor();
        let hi = (b.max / cell).floor();
        (lo.x as i64, lo.y as i64, hi.x as i64, hi.y as i64)
    };
    let mut bins: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for (i, d) in dets.iter().enumerate() {
        let (x0, y0, x1, y1) = span(&d.bbox);
        for x in x0..=x1 {
            for y in y0..=y1 {
                bins.entry((x, y)).or_default().push(i);
            }
        }
    }
    let mut taken = vec![false; dets.len()];
    let mut out = Vec::new();
    for &m in &order {
        if taken[m] {
            continue;
        }
        let (x0, y0, x1, y1) = span(&reach(&dets[m]));
        let mut members: Vec<usize> = Vec::new();
        for x in x0..=x1 {
            for y in y0..=y1 {
                if let Some(bin) = bins.get(&(x, y)) {
                    members.extend(
                        bin.iter()
                            .copied()
                            .filter(|&i| !taken[i] && (i == m || joins(&dets[m], &dets[i]))),
                    );
                }
            }
        }
        members.sort_by_key(|&i| rank[i]);
        members.dedup();
        for &i in &members {
            taken[i] = true;
        }
        out.push((m, members));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x0: f64, x1: f64, score: f64, sigma: f64) -> GazeDetection {
        GazeDetection {
            bbox: GazeBox::new(DVec2::new(x0, 0.0), DVec2::new(x1, 1.0)),
            score,
            sigma: [sigma; 4],
            time: RigTime::ZERO,
            theta: DVec2::ZERO,
            particle: 0,
        }
    }

    #[test]
    fn p_i_by_hand() {
        // IoU 0.5, σ_t = 0.025: exp(−0.25 / 0.025) = e^−10.
        assert!((voting_weight(0.5, 0.025) - (-10.0f64).exp()).abs() < 1e-15);
        assert_eq!(voting_weight(1.0, 0.025), 1.0);
    }

    #[test]
    fn variance_voting_by_hand() {
        // b_m = [0, 2] (σ 0.1), b_1 = [0.2, 2.2] (σ 0.05): IoU = 1.8 / 2.2.
        // p_1 = exp(−(1 − 9/11)² / 0.025) = exp(−(2/11)²·40) = 0.266…
        // x_min = (0/0.01 + p_1·0.2/0.0025) / (1/0.01 + p_1/0.0025).
        let dets = [det(0.0, 2.0, 0.9, 0.1), det(0.2, 2.2, 0.8, 0.05)];
        let (b, sigma) = variance_vote(&dets, 0, &[0, 1], 0.025);
        let p1 = (-(2.0f64 / 11.0).powi(2) / 0.025).exp();
        let want = (p1 * 0.2 / 0.0025) / (100.0 + p1 / 0.0025);
        assert!((b.min.x - want).abs() < 1e-12, "{} vs {want}", b.min.x);
        assert!((sigma[0] - 1.0 / (100.0 + p1 / 0.0025f64).sqrt()).abs() < 1e-12);
        // Identical y edges stay put.
        assert!((b.min.y - 0.0).abs() < 1e-12 && (b.max.y - 1.0).abs() < 1e-12);
    }

    #[test]
    fn nms_groups_overlapping_boxes_under_the_best() {
        let dets = [
            det(0.0, 1.0, 0.5, 0.1),
            det(0.5, 1.5, 0.9, 0.1),
            det(5.0, 6.0, 0.7, 0.1),
        ];
        let c = nms_clusters(&dets);
        assert_eq!(c, vec![(1, vec![1, 0]), (2, vec![2])]);
    }

    /// The all-pairs greedy grouping the binned one must reproduce.
    fn all_pairs(
        dets: &[GazeDetection],
        joins: impl Fn(&GazeDetection, &GazeDetection) -> bool,
    ) -> Vec<(usize, Vec<usize>)> {
        let mut order: Vec<usize> = (0..dets.len()).collect();
        order.sort_by(|&a, &b| dets[b].score.total_cmp(&dets[a].score).then(a.cmp(&b)));
        let mut taken = vec![false; dets.len()];
        let mut out = Vec::new();
        for &m in &order {
            if taken[m] {
                continue;
            }
            let members: Vec<usize> = order
                .iter()
                .copied()
                .filter(|&i| !taken[i] && (i == m || joins(&dets[m], &dets[i])))
                .collect();
            for &i in &members {
                taken[i] = true;
            }
            out.push((m, members));
        }
        out
    }

    #[test]
    fn binned_grouping_matches_the_all_pairs_scan() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let dets: Vec<GazeDetection> = (0..300)
                .map(|_| {
                    let x = rng.random_range(-5.0..5.0);
                    let y = rng.random_range(-5.0..5.0);
                    let w = rng.random_range(0.05..0.6);
                    let mut d = det(x, x + w, rng.random_range(0.2..1.0), 0.01);
                    d.bbox = GazeBox::new(DVec2::new(x, y), DVec2::new(x + w, y + w * 0.6));
                    d
                })
                .collect();
            assert_eq!(
                nms_clusters(&dets),
                all_pairs(&dets, |m, i| i.bbox.iou(&m.bbox) > 0.0)
            );
            assert_eq!(
                merge_by_distance(&dets, 0.5),
                all_pairs(&dets, |m, i| (i.bbox.centre() - m.bbox.centre()).length()
                    <= 0.5)
            );
        }
    }

    #[test]
    fn refinement_to_gaze_uses_the_paper_equation() {
        let optics = SearchOptics::default();
        let d = Detection {
            min: DVec2::new(112.0, 112.0),
            max: DVec2::new(212.0, 142.0),
            score: 0.9,
            sigma: [2.0; 4],
            class: 0,
        };
        let g = detection_to_gaze(&d, DVec2::new(1.0, -1.0), &optics, RigTime::ZERO, 0);
        assert!((g.bbox.min - DVec2::new(1.0, -1.0)).length() < 1e-12);
        assert!((g.bbox.max - DVec2::new(1.8, -0.76)).length() < 1e-12);
        assert!((g.sigma[0] - 0.016).abs() < 1e-12);
    }
}
