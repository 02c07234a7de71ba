//! Targets and how they move: the paper's three car sizes, static cars,
//! cars driving along a path (back and forth, or round a closed one) and
//! turning ones, each a pure function of rig time.

use super::shape::{Rgb, Shape, rect_bounds};
use crate::calibration::NOMINAL_ALPHA_DEG_PER_PX;
use crate::geometry::{Gaze, GazeBox};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// The object classes the search looks for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetClass {
    #[default]
    Car,
}

/// The paper's three car sizes, in search pixels at nominal range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SizeClass {
    /// 94 × 29 px.
    Small,
    /// 101 × 43 px.
    Medium,
    /// 144 × 43 px.
    Large,
}

impl SizeClass {
    pub const ALL: [SizeClass; 3] = [SizeClass::Small, SizeClass::Medium, SizeClass::Large];

    /// Length × width in search pixels at nominal range.
    pub fn pixels(self) -> DVec2 {
        match self {
            SizeClass::Small => DVec2::new(94.0, 29.0),
            SizeClass::Medium => DVec2::new(101.0, 43.0),
            SizeClass::Large => DVec2::new(144.0, 43.0),
        }
    }

    /// Length × width in gaze degrees at nominal range.
    pub fn degrees(self) -> DVec2 {
        self.pixels() * NOMINAL_ALPHA_DEG_PER_PX
    }
}

/// Where a target is and which way it faces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub centre: Gaze,
    pub heading_deg: f64,
}

/// How a target moves; `t` is rig time in seconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Motion {
    Static {
        position: [f64; 2],
        heading_deg: f64,
    },
    /// Constant speed along a polyline (a lane of a road). Open paths are
    /// driven back and forth, closed ones round and round.
    Path {
        points: Vec<[f64; 2]>,
        speed_dps: f64,
        #[serde(default)]
        start_deg: f64,
        #[serde(default)]
        closed: bool,
    },
    /// Turning at a constant rate on a circle; positive `rate_dps` turns
    /// from +θh towards +θv.
    Turn {
        centre: [f64; 2],
        radius: f64,
        rate_dps: f64,
        #[serde(default)]
        phase_deg: f64,
    },
}

impl Motion {
    pub fn pose_at(&self, t: f64) -> Pose {
        match self {
            Motion::Static {
                position,
                heading_deg,
            } => Pose {
                centre: DVec2::from(*position),
                heading_deg: *heading_deg,
            },
            Motion::Path {
                points,
                speed_dps,
                start_deg,
                closed,
            } => path_pose(points, start_deg + speed_dps * t, *closed),
            Motion::Turn {
                centre,
                radius,
                rate_dps,
                phase_deg,
            } => {
                let phi = (phase_deg + rate_dps * t).to_radians();
                let centre = DVec2::from(*centre) + DVec2::new(phi.cos(), phi.sin()) * *radius;
                let tangent = phi.to_degrees() + 90.0f64.copysign(*rate_dps);
                Pose {
                    centre,
                    heading_deg: tangent,
                }
            }
        }
    }

    /// Speed in degrees of gaze per second.
    pub fn speed_dps(&self) -> f64 {
        match self {
            Motion::Static { .. } => 0.0,
            Motion::Path { speed_dps, .. } => speed_dps.abs(),
            Motion::Turn {
                radius, rate_dps, ..
            } => (radius * rate_dps.to_radians()).abs(),
        }
    }

    pub fn is_moving(&self) -> bool {
        self.speed_dps() > 0.0
    }
}

/// The pose at arc length `s` along a polyline: looping if closed, back and
/// forth (turning round at the ends) if open.
fn path_pose(points: &[[f64; 2]], s: f64, closed: bool) -> Pose {
    let pts: Vec<DVec2> = points.iter().map(|&p| DVec2::from(p)).collect();
    match pts.len() {
        0 => {
            return Pose {
                centre: DVec2::ZERO,
                heading_deg: 0.0,
            };
        }
        1 => {
            return Pose {
                centre: pts[0],
                heading_deg: 0.0,
            };
        }
        _ => {}
    }
    let mut legs: Vec<(DVec2, DVec2)> = pts.windows(2).map(|w| (w[0], w[1])).collect();
    if closed {
        legs.push((pts[pts.len() - 1], pts[0]));
    }
    let total: f64 = legs.iter().map(|(a, b)| (*b - *a).length()).sum();
    if total <= 0.0 {
        return Pose {
            centre: pts[0],
            heading_deg: 0.0,
        };
    }
    let (mut s, backwards) = if closed {
        (s.rem_euclid(total), false)
    } else {
        let m = s.rem_euclid(2.0 * total);
        if m > total {
            (2.0 * total - m, true)
        } else {
            (m, false)
        }
    };
    let last = legs.len() - 1;
    for (i, (a, b)) in legs.iter().enumerate() {
        let len = (*b - *a).length();
        if s <= len || i == last {
            let dir = (*b - *a) / len.max(1e-12);
            let dir = if backwards { -dir } else { dir };
            return Pose {
                centre: *a + (*b - *a) * (s / len.max(1e-12)).min(1.0),
                heading_deg: dir.y.atan2(dir.x).to_degrees(),
            };
        }
        s -= len;
    }
    unreachable!("the last leg always returns")
}

/// A target the search must find.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    pub id: u32,
    #[serde(default)]
    pub class: TargetClass,
    pub size: SizeClass,
    /// Apparent size relative to nominal range (farther is smaller).
    #[serde(default = "one")]
    pub scale: f64,
    pub colour: Rgb,
    /// Illumination, 1 in full light, lower in shadow.
    #[serde(default = "one")]
    pub shade: f64,
    pub motion: Motion,
}

fn one() -> f64 {
    1.0
}

impl Target {
    /// Length × width in gaze degrees.
    pub fn extent(&self) -> DVec2 {
        self.size.degrees() * self.scale
    }

    pub fn pose_at(&self, t: f64) -> Pose {
        self.motion.pose_at(t)
    }

    /// The target's outline at `t`.
    pub fn footprint_at(&self, t: f64) -> Shape {
        let pose = self.pose_at(t);
        let e = self.extent();
        Shape::Rect {
            centre: pose.centre.to_array(),
            length: e.x,
            width: e.y,
            heading_deg: pose.heading_deg,
        }
    }

    /// The axis-aligned gaze box a perfect detector would report at `t`.
    pub fn gaze_box_at(&self, t: f64) -> GazeBox {
        let pose = self.pose_at(t);
        let e = self.extent();
        rect_bounds(pose.centre, e.x, e.y, pose.heading_deg)
    }
}

impl Target {
    /// Checks scale, shade and motion; `what` names the target.
    pub(super) fn validate(&self, what: &str) -> Result<(), String> {
        use crate::limits::{SIZE_MAX_DEG, positive};
        positive(&format!("{what}.scale"), self.scale, SIZE_MAX_DEG)?;
        if !(self.shade.is_finite() && (0.0..=1.5).contains(&self.shade)) {
            return Err(format!(
                "{what}.shade must be in [0, 1.5], found {}",
                self.shade
            ));
        }
        self.motion.validate(&format!("{what}.motion"))
    }
}

impl Motion {
    /// Checks positions, speeds, radii and angles are finite and capped.
    fn validate(&self, what: &str) -> Result<(), String> {
        use crate::limits::{ANGLE_MAX_DEG, COORD_MAX_DEG, SPEED_MAX_DPS, bounded};
        let at = |field: &str| format!("{what}.{field}");
        match self {
            Motion::Static {
                position,
                heading_deg,
            } => {
                crate::limits::points_within(&at("position"), std::slice::from_ref(position))?;
                bounded(&at("heading_deg"), *heading_deg, ANGLE_MAX_DEG)
            }
            Motion::Path {
                points,
                speed_dps,
                start_deg,
                ..
            } => {
                if points.len() < 2 {
                    return Err(format!(
                        "{what}: a path needs at least 2 points, found {}",
                        points.len()
                    ));
                }
                crate::limits::points_within(&at("points"), points)?;
                bounded(&at("speed_dps"), *speed_dps, SPEED_MAX_DPS)?;
                bounded(&at("start_deg"), *start_deg, ANGLE_MAX_DEG)
            }
            Motion::Turn {
                centre,
                radius,
                rate_dps,
                phase_deg,
            } => {
                crate::limits::points_within(&at("centre"), std::slice::from_ref(centre))?;
                bounded(&at("radius"), *radius, COORD_MAX_DEG)?;
                if *radius < 0.0 {
                    return Err(format!("{} must be ≥ 0, found {radius}", at("radius")));
                }
                bounded(&at("rate_dps"), *rate_dps, ANGLE_MAX_DEG)?;
                bounded(&at("phase_deg"), *phase_deg, ANGLE_MAX_DEG)?;
                bounded(
                    &at("speed (radius × rate)"),
                    self.speed_dps(),
                    SPEED_MAX_DPS,
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_sizes_in_degrees() {
        // 144 px × 0.008 °/px = 1.152°.
        assert!((SizeClass::Large.degrees().x - 1.152).abs() < 1e-12);
        assert!((SizeClass::Small.degrees().y - 0.232).abs() < 1e-12);
    }

    #[test]
    fn open_paths_are_driven_back_and_forth() {
        let m = Motion::Path {
            points: vec![[0.0, 0.0], [2.0, 0.0]],
            speed_dps: 1.0,
            start_deg: 0.0,
            closed: false,
        };
        let p = m.pose_at(1.5);
        assert!((p.centre.x - 1.5).abs() < 1e-12 && p.heading_deg.abs() < 1e-9);
        let back = m.pose_at(2.5);
        assert!((back.centre.x - 1.5).abs() < 1e-12);
        assert!((back.heading_deg.abs() - 180.0).abs() < 1e-9);
    }

    #[test]
    fn turning_targets_stay_on_their_circle_facing_along_it() {
        let m = Motion::Turn {
            centre: [1.0, 1.0],
            radius: 2.0,
            rate_dps: 90.0,
            phase_deg: 0.0,
        };
        let p = m.pose_at(1.0); // a quarter turn: from (3, 1) to (1, 3)
        assert!((p.centre - DVec2::new(1.0, 3.0)).length() < 1e-9);
        assert!((p.heading_deg - 180.0).abs() < 1e-9);
        assert!((m.speed_dps() - std::f64::consts::PI).abs() < 1e-12);
    }
}
