//! The scene model: what the simulated rig looks at (DESIGN §6).
//!
//! A scene lives in gaze space, the image plane of the mirror. Ground regions
//! are labelled polygons painted in order; targets, occluders and distractors
//! are shapes on top. Scenes are plain data: the generator writes them, users
//! write them in TOML, the renderer and the ground truth read them.

use crate::calibration::NOMINAL_ALPHA_DEG_PER_PX;
use crate::geometry::{FieldOfRegard, Gaze, GazeBox};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Semantic labels of ground regions. Outdoor scenes use the first eight,
/// indoor scenes `floor`, `wall` and `furniture`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Label {
    Road,
    Sidewalk,
    Parking,
    Grass,
    Tree,
    Building,
    Water,
    Sky,
    Floor,
    Wall,
    Furniture,
}

impl Label {
    pub const ALL: [Label; 11] = [
        Label::Road,
        Label::Sidewalk,
        Label::Parking,
        Label::Grass,
        Label::Tree,
        Label::Building,
        Label::Water,
        Label::Sky,
        Label::Floor,
        Label::Wall,
        Label::Furniture,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Label::Road => "road",
            Label::Sidewalk => "sidewalk",
            Label::Parking => "parking",
            Label::Grass => "grass",
            Label::Tree => "tree",
            Label::Building => "building",
            Label::Water => "water",
            Label::Sky => "sky",
            Label::Floor => "floor",
            Label::Wall => "wall",
            Label::Furniture => "furniture",
        }
    }

    pub fn index(self) -> usize {
        Label::ALL.iter().position(|&l| l == self).unwrap_or(0)
    }

    /// Labels where cars are expected: the "high-probability regions" whose
    /// share of the field the paper's Table I varies.
    pub fn is_high_probability(self) -> bool {
        matches!(self, Label::Road | Label::Parking | Label::Floor)
    }
}

/// An sRGB colour `[r, g, b]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Rgb(pub [u8; 3]);

impl Rgb {
    pub fn distance(self, other: Rgb) -> f64 {
        let d = |i: usize| self.0[i] as f64 - other.0[i] as f64;
        (d(0).powi(2) + d(1).powi(2) + d(2).powi(2)).sqrt()
    }
}

/// A labelled ground polygon, vertices in gaze degrees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    pub label: Label,
    pub polygon: Vec<[f64; 2]>,
    /// Paint colour instead of the label's own (lane lines, coloured roofs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tint: Option<Rgb>,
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

/// What stands between the camera and a target.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OccluderKind {
    Tree,
    Pole,
    /// A non-target vehicle (bus, truck, van).
    Vehicle,
    /// Boxes and furniture indoors.
    Box,
}

/// A shape drawn over targets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Occluder {
    pub kind: OccluderKind,
    #[serde(flatten)]
    pub shape: Shape,
    pub colour: Rgb,
}

/// Non-targets that look like targets in colour or size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DistractorKind {
    /// A car-sized container or dumpster in a car colour.
    Container,
    /// A round sign or painted disc in a car colour.
    Sign,
    /// A painted patch on the ground.
    Patch,
}

/// A shape drawn on the ground, under targets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Distractor {
    pub kind: DistractorKind,
    #[serde(flatten)]
    pub shape: Shape,
    pub colour: Rgb,
}

/// A whole scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub name: String,
    /// Seeds the scene's textures and sensor noise.
    pub seed: u64,
    #[serde(default)]
    pub field: FieldOfRegard,
    /// The label of everything no region covers.
    pub background: Label,
    #[serde(default)]
    pub regions: Vec<Region>,
    #[serde(default)]
    pub targets: Vec<Target>,
    #[serde(default)]
    pub occluders: Vec<Occluder>,
    #[serde(default)]
    pub distractors: Vec<Distractor>,
}

impl Scene {
    /// Checks what serde cannot: finite numbers everywhere, positive sizes,
    /// unique ids, and the caps of [`crate::limits`] on counts and
    /// coordinates. Errors name the field (`targets[3].motion.speed_dps`).
    pub fn validate(&self) -> Result<(), String> {
        use crate::limits::{SHAPES_MAX, TARGETS_MAX, count};
        self.field.validate()?;
        count("regions", self.regions.len(), SHAPES_MAX)?;
        count("targets", self.targets.len(), TARGETS_MAX)?;
        count("occluders", self.occluders.len(), SHAPES_MAX)?;
        count("distractors", self.distractors.len(), SHAPES_MAX)?;
        let points: usize = self.regions.iter().map(|r| r.polygon.len()).sum::<usize>()
            + self
                .targets
                .iter()
                .map(|t| match &t.motion {
                    Motion::Path { points, .. } => points.len(),
                    _ => 1,
                })
                .sum::<usize>();
        count("polygon and path points", points, crate::limits::POINTS_MAX)?;
        for (i, r) in self.regions.iter().enumerate() {
            if r.polygon.len() < 3 {
                return Err(format!(
                    "regions[{i}] ({}) needs at least 3 polygon points, found {}",
                    r.label.name(),
                    r.polygon.len()
                ));
            }
            points_within(&format!("regions[{i}].polygon"), &r.polygon)?;
        }
        let mut ids: Vec<u32> = self.targets.iter().map(|t| t.id).collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("targets: id {} is used twice", w[0]));
        }
        for (i, t) in self.targets.iter().enumerate() {
            t.validate(&format!("targets[{i}]"))?;
        }
        let shapes = (self.occluders.iter().map(|o| &o.shape).enumerate())
            .map(|(i, s)| (format!("occluders[{i}]"), s))
            .chain(
                (self.distractors.iter().map(|d| &d.shape).enumerate())
                    .map(|(i, s)| (format!("distractors[{i}]"), s)),
            );
        for (what, s) in shapes {
            s.validate(&what)?;
        }
        Ok(())
    }
}

/// Checks every point is finite and within ±[`COORD_MAX_DEG`](crate::limits::COORD_MAX_DEG).
fn points_within(what: &str, points: &[[f64; 2]]) -> Result<(), String> {
    let max = crate::limits::COORD_MAX_DEG;
    match points
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite() && c.abs() <= max))
    {
        None => Ok(()),
        Some(k) => Err(format!(
            "{what}[{k}] must be two numbers within ±{max}°, found {:?}",
            points[k]
        )),
    }
}

impl Target {
    /// Checks scale, shade and motion; `what` names the target.
    fn validate(&self, what: &str) -> Result<(), String> {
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

/// The largest |angle| or arc length a motion may start from, degrees.
const PHASE_MAX_DEG: f64 = 1.0e9;

impl Motion {
    /// Checks positions, speeds, radii and angles are finite and capped.
    fn validate(&self, what: &str) -> Result<(), String> {
        use crate::limits::{COORD_MAX_DEG, SPEED_MAX_DPS, bounded};
        let at = |field: &str| format!("{what}.{field}");
        match self {
            Motion::Static {
                position,
                heading_deg,
            } => {
                points_within(&at("position"), std::slice::from_ref(position))?;
                bounded(&at("heading_deg"), *heading_deg, PHASE_MAX_DEG)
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
                points_within(&at("points"), points)?;
                bounded(&at("speed_dps"), *speed_dps, SPEED_MAX_DPS)?;
                bounded(&at("start_deg"), *start_deg, PHASE_MAX_DEG)
            }
            Motion::Turn {
                centre,
                radius,
                rate_dps,
                phase_deg,
            } => {
                points_within(&at("centre"), std::slice::from_ref(centre))?;
                bounded(&at("radius"), *radius, COORD_MAX_DEG)?;
                if *radius < 0.0 {
                    return Err(format!("{} must be ≥ 0, found {radius}", at("radius")));
                }
                bounded(&at("rate_dps"), *rate_dps, PHASE_MAX_DEG)?;
                bounded(&at("phase_deg"), *phase_deg, PHASE_MAX_DEG)?;
                bounded(
                    &at("speed (radius × rate)"),
                    self.speed_dps(),
                    SPEED_MAX_DPS,
                )
            }
        }
    }
}

impl Shape {
    /// Checks the shape's position is finite and its size positive.
    fn validate(&self, what: &str) -> Result<(), String> {
        use crate::limits::{SIZE_MAX_DEG, bounded, positive};
        let at = |field: &str| format!("{what}.{field}");
        match self {
            Shape::Disc {
                centre,
                radius,
                lumps,
            } => {
                points_within(&at("centre"), std::slice::from_ref(centre))?;
                positive(&at("radius"), *radius, SIZE_MAX_DEG)?;
                bounded(&at("lumps"), *lumps, 1.0)
            }
            Shape::Rect {
                centre,
                length,
                width,
                heading_deg,
            } => {
                points_within(&at("centre"), std::slice::from_ref(centre))?;
                positive(&at("length"), *length, SIZE_MAX_DEG)?;
                positive(&at("width"), *width, SIZE_MAX_DEG)?;
                bounded(&at("heading_deg"), *heading_deg, PHASE_MAX_DEG)
            }
            Shape::Segment { a, b, width } => {
                points_within(&at("a"), std::slice::from_ref(a))?;
                points_within(&at("b"), std::slice::from_ref(b))?;
                positive(&at("width"), *width, SIZE_MAX_DEG)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Edit = Box<dyn FnOnce(&mut Scene)>;

    /// A scene of one target of each motion, a disc, a rect and a
    /// segment, with `edit` applied.
    fn scene(edit: impl FnOnce(&mut Scene)) -> Result<(), String> {
        let target = |id, motion| Target {
            id,
            class: TargetClass::Car,
            size: SizeClass::Small,
            scale: 1.0,
            colour: Rgb([200, 20, 20]),
            shade: 1.0,
            motion,
        };
        let mut s = Scene {
            name: "t".into(),
            seed: 0,
            field: FieldOfRegard::default(),
            background: Label::Grass,
            regions: vec![Region {
                label: Label::Road,
                polygon: vec![[-25.0, 0.0], [25.0, 0.0], [25.0, 3.0]],
                tint: None,
            }],
            targets: vec![
                target(
                    1,
                    Motion::Static {
                        position: [1.0, 1.0],
                        heading_deg: 0.0,
                    },
                ),
                target(
                    2,
                    Motion::Path {
                        points: vec![[0.0, 0.0], [5.0, 0.0]],
                        speed_dps: 8.0,
                        start_deg: 0.0,
                        closed: false,
                    },
                ),
                target(
                    3,
                    Motion::Turn {
                        centre: [0.0, 0.0],
                        radius: 2.0,
                        rate_dps: 10.0,
                        phase_deg: 0.0,
                    },
                ),
            ],
            occluders: vec![Occluder {
                kind: OccluderKind::Tree,
                shape: Shape::Disc {
                    centre: [2.0, 2.0],
                    radius: 0.5,
                    lumps: 0.1,
                },
                colour: Rgb([40, 80, 40]),
            }],
            distractors: vec![
                Distractor {
                    kind: DistractorKind::Patch,
                    shape: Shape::Rect {
                        centre: [0.0, 0.0],
                        length: 1.0,
                        width: 0.5,
                        heading_deg: 10.0,
                    },
                    colour: Rgb([0, 0, 0]),
                },
                Distractor {
                    kind: DistractorKind::Patch,
                    shape: Shape::Segment {
                        a: [0.0, 0.0],
                        b: [1.0, 1.0],
                        width: 0.1,
                    },
                    colour: Rgb([0, 0, 0]),
                },
            ],
        };
        edit(&mut s);
        s.validate()
    }

    #[test]
    fn nan_infinite_and_huge_numbers_are_refused_wherever_they_are() {
        assert_eq!(scene(|_| {}), Ok(()));
        let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300];
        for x in bad {
            let cases: Vec<(&str, Edit)> = vec![
                ("field.h", Box::new(move |s: &mut Scene| s.field.h[1] = x)),
                (
                    "regions[0].polygon[1]",
                    Box::new(move |s: &mut Scene| s.regions[0].polygon[1][0] = x),
                ),
                (
                    "targets[0].scale",
                    Box::new(move |s: &mut Scene| s.targets[0].scale = x),
                ),
                (
                    "targets[0].motion.position",
                    Box::new(move |s: &mut Scene| {
                        s.targets[0].motion = Motion::Static {
                            position: [x, 0.0],
                            heading_deg: 0.0,
                        }
                    }),
                ),
                (
                    "targets[0].motion.heading_deg",
                    Box::new(move |s: &mut Scene| {
                        s.targets[0].motion = Motion::Static {
                            position: [0.0, 0.0],
                            heading_deg: x,
                        }
                    }),
                ),
                (
                    "targets[1].motion.speed_dps",
                    Box::new(move |s: &mut Scene| {
                        if let Motion::Path { speed_dps, .. } = &mut s.targets[1].motion {
                            *speed_dps = x
                        }
                    }),
                ),
                (
                    "targets[1].motion.points[0]",
                    Box::new(move |s: &mut Scene| {
                        if let Motion::Path { points, .. } = &mut s.targets[1].motion {
                            points[0][1] = x
                        }
                    }),
                ),
                (
                    "targets[2].motion.radius",
                    Box::new(move |s: &mut Scene| {
                        if let Motion::Turn { radius, .. } = &mut s.targets[2].motion {
                            *radius = x
                        }
                    }),
                ),
                (
                    "targets[2].motion.rate_dps",
                    Box::new(move |s: &mut Scene| {
                        if let Motion::Turn { rate_dps, .. } = &mut s.targets[2].motion {
                            *rate_dps = x
                        }
                    }),
                ),
                (
                    "occluders[0].radius",
                    Box::new(move |s: &mut Scene| {
                        s.occluders[0].shape = Shape::Disc {
                            centre: [0.0, 0.0],
                            radius: x,
                            lumps: 0.0,
                        }
                    }),
                ),
                (
                    "occluders[0].centre",
                    Box::new(move |s: &mut Scene| {
                        s.occluders[0].shape = Shape::Disc {
                            centre: [x, 0.0],
                            radius: 1.0,
                            lumps: 0.0,
                        }
                    }),
                ),
                (
                    "distractors[0].heading_deg",
                    Box::new(move |s: &mut Scene| {
                        s.distractors[0].shape = Shape::Rect {
                            centre: [0.0, 0.0],
                            length: 1.0,
                            width: 1.0,
                            heading_deg: x,
                        }
                    }),
                ),
                (
                    "distractors[1].width",
                    Box::new(move |s: &mut Scene| {
                        s.distractors[1].shape = Shape::Segment {
                            a: [0.0, 0.0],
                            b: [1.0, 0.0],
                            width: x,
                        }
                    }),
                ),
            ];
            for (named, edit) in cases {
                let e = scene(edit).unwrap_err();
                assert!(e.contains(named), "{x} at {named}: {e}");
            }
        }
        // Zero sizes and a field beyond the cap.
        assert!(
            scene(|s| s.targets[0].scale = 0.0)
                .unwrap_err()
                .contains("scale")
        );
        let e = scene(|s| s.field.h = [-200.0, 200.0]).unwrap_err();
        assert!(e.contains("within ±60°"), "{e}");
        let e = scene(|s| {
            s.targets = (0..1001)
                .map(|i| {
                    let mut t = s.targets[0].clone();
                    t.id = i;
                    t
                })
                .collect()
        })
        .unwrap_err();
        assert!(e.contains("1001 is more than the 1000"), "{e}");
    }

    #[test]
    fn paper_sizes_in_degrees() {
        // 144 px × 0.008 °/px = 1.152°.
        assert!((SizeClass::Large.degrees().x - 1.152).abs() < 1e-12);
        assert!((SizeClass::Small.degrees().y - 0.232).abs() < 1e-12);
    }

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
