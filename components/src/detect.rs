//! The detector contract: a batch of search frames in, per frame the boxes
//! with their score `p(z|x)` and per-coordinate uncertainty σ out (the
//! paper's `p(z|x), σ = Detector(Img(x))`).
//!
//! Detectors are chosen by name from a registry, so plugins slot in beside
//! the built-in one.

use crate::frame::Frame;
use glam::DVec2;

/// One detection in search-frame pixels (continuous coordinates).
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    pub min: DVec2,
    pub max: DVec2,
    /// Confidence that this is a target, the likelihood `p(z|x)` in [0, 1].
    pub score: f64,
    /// Standard deviation of each box coordinate `(x_min, y_min, x_max,
    /// y_max)`, in pixels: larger for partial, occluded, blurred or faint
    /// objects.
    pub sigma: [f64; 4],
    /// Class index; 0 is `car`.
    pub class: u32,
}

impl Detection {
    pub fn centre(&self) -> DVec2 {
        (self.min + self.max) * 0.5
    }

    pub fn centre_sigma(&self) -> DVec2 {
        centre_sigma(self.sigma)
    }

    /// Whether the search can use it: a finite box with `min ≤ max`, a
    /// score in [0, 1] and finite σ ≥ 0. A detector is a device like any
    /// other: the Detect stage drops (and counts) what fails this.
    pub fn is_valid(&self) -> bool {
        self.min.is_finite()
            && self.max.is_finite()
            && self.min.cmple(self.max).all()
            && (0.0..=1.0).contains(&self.score)
            && self.sigma.iter().all(|s| s.is_finite() && *s >= 0.0)
    }
}

/// σ of a box's centre per axis from the σ of its edges `(x_min, y_min,
/// x_max, y_max)`: the centre is the mean of two independent edges.
pub fn centre_sigma(edges: [f64; 4]) -> DVec2 {
    let [x0, y0, x1, y1] = edges;
    DVec2::new(
        (x0 * x0 + x1 * x1).sqrt() * 0.5,
        (y0 * y0 + y1 * y1).sqrt() * 0.5,
    )
}

/// Why a detector could not run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("detector {detector}: {message}")]
pub struct DetectError {
    pub detector: String,
    pub message: String,
}

/// A detector of targets in search frames.
pub trait Detector: Send + Sync {
    fn name(&self) -> &str;
    /// Detects in every frame of a stage at once (batched); returns one list
    /// per frame, in order.
    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError>;
    /// Whether each detection's `sigma` is the model's own estimate of its
    /// edges' error (a variance head trained with the boxes), not a rule or
    /// a fallback. The search follows moving targets only on such a σ.
    fn learned_sigma(&self) -> bool {
        false
    }
    /// The inference engine that runs the detector's model (`tract`,
    /// `ort`), if it has one.
    fn engine(&self) -> Option<&str> {
        None
    }
}
