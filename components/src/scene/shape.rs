//! The shapes scenes are drawn with: discs (with a canopy's lumpy rim),
//! oriented rectangles and thick segments, in gaze degrees, with their
//! exact signed distances for rendering and visibility.

use crate::geometry::{Gaze, GazeBox};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// An sRGB colour `[r, g, b]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Rgb(pub [u8; 3]);

impl Rgb {
    pub fn distance(self, other: Rgb) -> f64 {
        let d = |i: usize| self.0[i] as f64 - other.0[i] as f64;
        (d(0).powi(2) + d(1).powi(2) + d(2).powi(2)).sqrt()
    }
}

/// A planar shape in gaze degrees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Shape {
    /// A disc; `lumps` > 0 gives a canopy-like wavy rim.
    Disc {
        centre: [f64; 2],
        radius: f64,
        #[serde(default)]
        lumps: f64,
    },
    /// An oriented rectangle; `heading_deg` turns its length axis from +θh
    /// towards +θv.
    Rect {
        centre: [f64; 2],
        length: f64,
        width: f64,
        heading_deg: f64,
    },
    /// A thick segment from `a` to `b`.
    Segment {
        a: [f64; 2],
        b: [f64; 2],
        width: f64,
    },
}

impl Shape {
    /// Signed distance in degrees from `p` to the shape's edge (negative inside).
    pub fn signed_distance(&self, p: Gaze) -> f64 {
        PreparedShape::new(self).signed_distance(p)
    }

    pub fn contains(&self, p: Gaze) -> bool {
        self.signed_distance(p) <= 0.0
    }

    /// A box that holds the whole shape.
    pub fn bounds(&self) -> GazeBox {
        match *self {
            Shape::Disc {
                centre,
                radius,
                lumps,
            } => GazeBox::from_centre_size(
                DVec2::from(centre),
                DVec2::splat(2.0 * radius * (1.0 + lumps.abs())),
            ),
            Shape::Rect {
                centre,
                length,
                width,
                heading_deg,
            } => rect_bounds(DVec2::from(centre), length, width, heading_deg),
            Shape::Segment { a, b, width } => {
                GazeBox::new(DVec2::from(a), DVec2::from(b)).expanded(width * 0.5)
            }
        }
    }
}

/// The radius multiplier of a lumpy disc at polar angle `phi`.
pub fn lump_factor(lumps: f64, phi: f64) -> f64 {
    if lumps == 0.0 {
        1.0
    } else {
        1.0 + lumps * (0.6 * (5.0 * phi).sin() + 0.4 * (11.0 * phi + 1.3).sin())
    }
}

/// A shape with its trigonometry done once, for evaluating it at many points
/// (every pixel of a frame, every sample of a visibility test).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PreparedShape {
    Disc {
        c: DVec2,
        r: f64,
        lumps: f64,
    },
    Rect {
        c: DVec2,
        half: DVec2,
        cos: f64,
        sin: f64,
    },
    Segment {
        a: DVec2,
        ab: DVec2,
        inv_len2: f64,
        half_w: f64,
        normal: DVec2,
    },
}

impl PreparedShape {
    pub fn new(s: &Shape) -> Self {
        match *s {
            Shape::Disc {
                centre,
                radius,
                lumps,
            } => PreparedShape::Disc {
                c: DVec2::from(centre),
                r: radius,
                lumps,
            },
            Shape::Rect {
                centre,
                length,
                width,
                heading_deg,
            } => PreparedShape::rect(
                DVec2::from(centre),
                heading_deg,
                DVec2::new(length, width) * 0.5,
            ),
            Shape::Segment { a, b, width } => {
                let (a, b) = (DVec2::from(a), DVec2::from(b));
                let ab = b - a;
                PreparedShape::Segment {
                    a,
                    ab,
                    inv_len2: 1.0 / ab.length_squared().max(1e-18),
                    half_w: width * 0.5,
                    normal: ab.perp().normalize_or_zero(),
                }
            }
        }
    }

    /// An oriented rectangle of half-extents `half`.
    pub fn rect(centre: DVec2, heading_deg: f64, half: DVec2) -> Self {
        let (sin, cos) = heading_deg.to_radians().sin_cos();
        PreparedShape::Rect {
            c: centre,
            half,
            cos,
            sin,
        }
    }

    /// `p` in a rectangle's own frame (unchanged for other shapes).
    #[inline]
    pub fn local(&self, p: DVec2) -> DVec2 {
        match *self {
            PreparedShape::Rect { c, cos, sin, .. } => {
                let d = p - c;
                DVec2::new(d.x * cos + d.y * sin, -d.x * sin + d.y * cos)
            }
            _ => p,
        }
    }

    /// Exact signed distance to the edge (negative inside).
    #[inline]
    pub fn signed_distance(&self, p: DVec2) -> f64 {
        self.signed_distance_within(p, f64::INFINITY)
    }

    /// Signed distance, exact within `tolerance` of the edge; farther away
    /// only its sign and a bound are kept. A lumpy disc's wavy rim then
    /// costs its trigonometry only near the rim.
    #[inline]
    pub fn signed_distance_within(&self, p: DVec2, tolerance: f64) -> f64 {
        match *self {
            PreparedShape::Disc { c, r, lumps } => {
                let d = p - c;
                let dist = d.length();
                if lumps == 0.0 {
                    return dist - r;
                }
                let (inner, outer) = (r * (1.0 - lumps.abs()), r * (1.0 + lumps.abs()));
                if dist > outer + tolerance {
                    dist - outer
                } else if dist < inner - tolerance {
                    dist - inner
                } else {
                    dist - r * lump_factor(lumps, d.y.atan2(d.x))
                }
            }
            PreparedShape::Rect { half, .. } => {
                let q = self.local(p).abs() - half;
                q.max(DVec2::ZERO).length() + q.x.max(q.y).min(0.0)
            }
            PreparedShape::Segment {
                a,
                ab,
                inv_len2,
                half_w,
                ..
            } => {
                let s = ((p - a).dot(ab) * inv_len2).clamp(0.0, 1.0);
                (p - (a + ab * s)).length() - half_w
            }
        }
    }
}

/// `p` in the frame of a rectangle at `centre` turned by `heading_deg`.
pub fn to_local(p: Gaze, centre: Gaze, heading_deg: f64) -> DVec2 {
    let (s, c) = heading_deg.to_radians().sin_cos();
    let d = p - centre;
    DVec2::new(d.x * c + d.y * s, -d.x * s + d.y * c)
}

/// The axis-aligned box of an oriented rectangle.
pub fn rect_bounds(centre: Gaze, length: f64, width: f64, heading_deg: f64) -> GazeBox {
    let (s, c) = heading_deg.to_radians().sin_cos();
    let half = DVec2::new(
        0.5 * (length * c.abs() + width * s.abs()),
        0.5 * (length * s.abs() + width * c.abs()),
    );
    GazeBox::new(centre - half, centre + half)
}

impl Shape {
    /// Checks the shape's position is finite and its size positive.
    pub(super) fn validate(&self, what: &str) -> Result<(), String> {
        use crate::limits::{ANGLE_MAX_DEG, SIZE_MAX_DEG, bounded, positive};
        let at = |field: &str| format!("{what}.{field}");
        match self {
            Shape::Disc {
                centre,
                radius,
                lumps,
            } => {
                crate::limits::points_within(&at("centre"), std::slice::from_ref(centre))?;
                positive(&at("radius"), *radius, SIZE_MAX_DEG)?;
                bounded(&at("lumps"), *lumps, 1.0)
            }
            Shape::Rect {
                centre,
                length,
                width,
                heading_deg,
            } => {
                crate::limits::points_within(&at("centre"), std::slice::from_ref(centre))?;
                positive(&at("length"), *length, SIZE_MAX_DEG)?;
                positive(&at("width"), *width, SIZE_MAX_DEG)?;
                bounded(&at("heading_deg"), *heading_deg, ANGLE_MAX_DEG)
            }
            Shape::Segment { a, b, width } => {
                crate::limits::points_within(&at("a"), std::slice::from_ref(a))?;
                crate::limits::points_within(&at("b"), std::slice::from_ref(b))?;
                positive(&at("width"), *width, SIZE_MAX_DEG)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rect_box_of_a_quarter_turn_swaps_axes() {
        let b = rect_bounds(DVec2::ZERO, 2.0, 1.0, 90.0);
        assert!((b.size() - DVec2::new(1.0, 2.0)).length() < 1e-12);
    }

    #[test]
    fn signed_distance_of_a_rect() {
        let r = Shape::Rect {
            centre: [0.0, 0.0],
            length: 2.0,
            width: 1.0,
            heading_deg: 0.0,
        };
        assert!((r.signed_distance(DVec2::new(2.0, 0.0)) - 1.0).abs() < 1e-12);
        assert!((r.signed_distance(DVec2::ZERO) + 0.5).abs() < 1e-12);
    }
}
