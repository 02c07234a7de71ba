//! Gaze-space geometry: points, boxes, IoU and the field of regard.
//!
//! Gaze is `(θh, θv)` in degrees of mirror angle. θv grows downwards, like
//! image rows, so that the paper's refinement `ĝ = θ + α·(t − W/2)` holds on
//! both axes with the same sign.

use glam::DVec2;
use serde::{Deserialize, Serialize};

/// A gaze direction `(θh, θv)` in degrees.
pub type Gaze = DVec2;

/// Chebyshev distance `max(|Δθh|, |Δθv|)`: what a two-axis mirror whose axes
/// move at once pays for a move.
pub fn chebyshev(a: Gaze, b: Gaze) -> f64 {
    let d = (a - b).abs();
    d.x.max(d.y)
}

/// An axis-aligned box in gaze degrees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GazeBox {
    pub min: Gaze,
    pub max: Gaze,
}

impl GazeBox {
    pub fn new(min: Gaze, max: Gaze) -> Self {
        GazeBox {
            min: min.min(max),
            max: min.max(max),
        }
    }

    pub fn from_centre_size(centre: Gaze, size: DVec2) -> Self {
        let half = size.abs() * 0.5;
        GazeBox {
            min: centre - half,
            max: centre + half,
        }
    }

    /// The smallest box holding every point.
    pub fn enclosing(points: impl IntoIterator<Item = Gaze>) -> Option<Self> {
        let mut it = points.into_iter();
        let first = it.next()?;
        let (min, max) = it.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p)));
        Some(GazeBox { min, max })
    }

    pub fn centre(&self) -> Gaze {
        (self.min + self.max) * 0.5
    }

    pub fn size(&self) -> DVec2 {
        self.max - self.min
    }

    pub fn area(&self) -> f64 {
        let s = self.size();
        s.x.max(0.0) * s.y.max(0.0)
    }

    pub fn contains(&self, p: Gaze) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    pub fn intersection(&self, other: &GazeBox) -> Option<GazeBox> {
        let min = self.min.max(other.min);
        let max = self.max.min(other.max);
        (max.x > min.x && max.y > min.y).then_some(GazeBox { min, max })
    }

    /// Intersection over union; 0 for disjoint or empty boxes.
    pub fn iou(&self, other: &GazeBox) -> f64 {
        let inter = self.intersection(other).map_or(0.0, |b| b.area());
        let union = self.area() + other.area() - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }

    pub fn expanded(&self, margin: f64) -> GazeBox {
        GazeBox {
            min: self.min - DVec2::splat(margin),
            max: self.max + DVec2::splat(margin),
        }
    }
}

/// The part of gaze space the mirror can reach, `[h_min, h_max] × [v_min, v_max]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldOfRegard {
    pub h: [f64; 2],
    pub v: [f64; 2],
}

impl Default for FieldOfRegard {
    fn default() -> Self {
        FieldOfRegard {
            h: [-20.0, 20.0],
            v: [-20.0, 20.0],
        }
    }
}

impl FieldOfRegard {
    pub fn as_box(&self) -> GazeBox {
        GazeBox::new(
            DVec2::new(self.h[0], self.v[0]),
            DVec2::new(self.h[1], self.v[1]),
        )
    }

    pub fn contains(&self, g: Gaze) -> bool {
        self.as_box().contains(g)
    }

    pub fn clamp(&self, g: Gaze) -> Gaze {
        let b = self.as_box();
        g.clamp(b.min, b.max)
    }

    pub fn area(&self) -> f64 {
        self.as_box().area()
    }

    /// Checks the bounds are finite, ordered and within
    /// ±[`FIELD_MAX_DEG`](crate::limits::FIELD_MAX_DEG); says which is wrong.
    pub fn validate(&self) -> Result<(), String> {
        let max = crate::limits::FIELD_MAX_DEG;
        for (name, [lo, hi]) in [("h", self.h), ("v", self.v)] {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!(
                    "field.{name} must be [min, max] with min < max, found [{lo}, {hi}]"
                ));
            }
            if lo < -max || hi > max {
                return Err(format!(
                    "field.{name} is [{lo}, {hi}]; a field of regard lies within ±{max}°"
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_half_overlapping_boxes() {
        // Two 2×2 boxes overlapping in a 1×2 strip: 2 / (4 + 4 − 2) = 1/3.
        let a = GazeBox::new(DVec2::new(0.0, 0.0), DVec2::new(2.0, 2.0));
        let b = GazeBox::new(DVec2::new(1.0, 0.0), DVec2::new(3.0, 2.0));
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(a.iou(&a), 1.0);
        let far = GazeBox::new(DVec2::new(5.0, 5.0), DVec2::new(6.0, 6.0));
        assert_eq!(a.iou(&far), 0.0);
    }

    #[test]
    fn chebyshev_takes_the_longer_axis() {
        assert_eq!(chebyshev(DVec2::new(0.0, 0.0), DVec2::new(3.0, -4.0)), 4.0);
    }

    #[test]
    fn field_validation_names_the_axis() {
        let f = FieldOfRegard {
            h: [1.0, -1.0],
            v: [-1.0, 1.0],
        };
        assert!(f.validate().unwrap_err().contains("field.h"));
    }
}
