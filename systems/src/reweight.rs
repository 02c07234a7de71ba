//! The particle weight update `w_k = w_{k−1}·p(z|x_k)` and normalisation
//! `ŵ_k = w'_k / Σ w'_k` (paper eqs. for w_k and ŵ_k).

/// The likelihood floor for a gaze that saw nothing: small but not zero, so
/// one miss does not end a particle's line for good.
pub const MISS_LIKELIHOOD: f64 = 0.02;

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
    fn normalisation_by_hand() {
        assert_eq!(normalise(&[1.0, 3.0]), vec![0.25, 0.75]);
        assert_eq!(normalise(&[0.0, 0.0]), vec![0.5, 0.5]);
    }
}
