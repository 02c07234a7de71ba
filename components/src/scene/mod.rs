//! The scene model: what the simulated rig looks at (DESIGN §6).
//!
//! A scene lives in gaze space, the image plane of the mirror. Ground regions
//! are labelled polygons painted in order; targets, occluders and distractors
//! are shapes on top. Scenes are plain data: the generator writes them, users
//! write them in TOML, the renderer and the ground truth read them.

mod shape;
mod target;

pub use shape::{PreparedShape, Rgb, Shape, lump_factor, rect_bounds, to_local};
pub use target::{Motion, Pose, SizeClass, Target, TargetClass};

use crate::geometry::FieldOfRegard;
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
            crate::limits::points_within(&format!("regions[{i}].polygon"), &r.polygon)?;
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
}
