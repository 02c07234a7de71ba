//! The particle weight update `w_k = w_{k−1}·p(z|x_k)` with its
//! likelihood `p(z|x)`, normalisation `ŵ_k = w'_k / Σ w'_k` (paper eqs. for
//! w_k and ŵ_k), and the spread σ of the next stage's children.

use glam::DVec2;

/// The likelihood floor for a gaze that saw nothing: small but not zero, so
/// one miss does not end a particle's line for good.
pub const MISS_LIKELIHOOD: f64 = 0.02;

/// `p(z|x)`: the best score among a frame's detections at or above the
/// score floor, or [`MISS_LIKELIHOOD`] when it has none.
pub fn likelihood(scores: impl IntoIterator<Item = f64>, min_score: f64) -> f64 {
    scores
        .into_iter()
        .filter(|s| *s >= min_score)
        .reduce(f64::max)
        .unwrap_or(MISS_LIKELIHOOD)
}

/// The σ of a target's children in the next stage: its refined σ widened
/// by how far it moves in 30 ms (`speed · 0.03`), at least 0.01°, or the
/// method's fixed spread.
pub fn next_sigma(sigma: DVec2, speed_dps: f64, fixed: Option<f64>) -> DVec2 {
    match fixed {
        Some(s) => DVec2::splat(s),
        None => (sigma + DVec2::splat(speed_dps * 0.03)).max(DVec2::splat(0.01)),
    }
}

/// `w_k = w_{k−1} · p(z|x_k)`.
pub fn update_weight(previous: f64, likelihood: f64) -> f64 {
    previous * likelihood
}

/// `ŵ_k^i = w'_k^i / Σ_j w'_k^j`; all equal if the sum is zero.
pub fn normalise(weights: &[f64]) -> Vec<f64> {
    let total: f64 = weights.iter().sum();
    if total <= 0.0 {
        return vec![1.0 / weights.len().max(1) as f64; weights.len()];
    }
    weights.iter().map(|w| w / total).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_update_by_hand() {
        assert!((update_weight(0.5, 0.8) - 0.4).abs() < 1e-15);
    }

    #[test]
    fn the_likelihood_is_the_best_score_over_the_floor() {
        assert_eq!(likelihood([0.3, 0.7, 0.5], 0.2), 0.7);
        // Below the floor, or no detection: the miss likelihood.
        assert_eq!(likelihood([0.1, 0.15], 0.2), MISS_LIKELIHOOD);
        assert_eq!(likelihood([], 0.2), 0.02);
    }

    #[test]
    fn the_next_sigma_widens_with_speed() {
        // σ 0.02° moving 2 °/s: 0.02 + 0.06 = 0.08°; a still one keeps
        // 0.02°; a tiny σ is raised to 0.01°; a fixed spread overrides.
        let s = next_sigma(DVec2::new(0.02, 0.005), 2.0, None);
        assert!((s - DVec2::new(0.08, 0.065)).length() < 1e-15, "{s}");
        assert_eq!(
            next_sigma(DVec2::splat(0.02), 0.0, None),
            DVec2::splat(0.02)
        );
        assert_eq!(
            next_sigma(DVec2::splat(0.001), 0.0, None),
            DVec2::splat(0.01)
        );
        assert_eq!(
            next_sigma(DVec2::splat(0.02), 9.0, Some(0.5)),
            DVec2::splat(0.5)
        );
    }

    #[test]
    fn normalisation_by_hand() {
        assert_eq!(normalise(&[1.0, 3.0]), vec![0.25, 0.75]);
        assert_eq!(normalise(&[0.0, 0.0]), vec![0.5, 0.5]);
    }
}
