//! The procedural scene generator: named presets plus knobs, seeded and
//! deterministic.
//!
//! The generator makes scenes honest by construction: the counts of moving,
//! occluded and off-road ("outlier") targets are exact shares of the target
//! count, not random draws, so every seed has the same difficulty mix; the
//! high-probability share of the field (road + parking, or floor) is steered
//! to the requested value and measured; distractors take car colours and car
//! sizes, so colour alone cannot find targets.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use saccade_components::{FieldOfRegard, GazeBox, Label, Region, Rgb, Scene};

mod actors;
mod geometry;
mod ground;

pub use geometry::point_in_polygon;
use geometry::{Grid, Lot, Road};

/// The named scenes of the paper's experiments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// Transportation monitoring: roads, parking, about 15 cars.
    PaperOutdoor,
    /// Toy cars on a floor within 4 m of the rig.
    PaperIndoor,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::PaperOutdoor => "paper-outdoor",
            Preset::PaperIndoor => "paper-indoor",
        }
    }

    /// Default knobs of the preset.
    pub fn defaults(self) -> ResolvedKnobs {
        match self {
            Preset::PaperOutdoor => ResolvedKnobs {
                targets: 15,
                moving: 0.4,
                occluded: 0.3,
                high_prob: 0.41,
            },
            Preset::PaperIndoor => ResolvedKnobs {
                targets: 10,
                moving: 0.4,
                occluded: 0.3,
                high_prob: 0.55,
            },
        }
    }
}

/// Knobs a user may set; `None` keeps the preset's default.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Knobs {
    pub targets: Option<usize>,
    pub moving: Option<f64>,
    pub occluded: Option<f64>,
    pub high_prob: Option<f64>,
}

/// Knobs with every value decided.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResolvedKnobs {
    pub targets: usize,
    pub moving: f64,
    pub occluded: f64,
    pub high_prob: f64,
}

impl Knobs {
    pub fn resolve(&self, preset: Preset) -> Result<ResolvedKnobs, String> {
        let d = preset.defaults();
        let k = ResolvedKnobs {
            targets: self.targets.unwrap_or(d.targets),
            moving: self.moving.unwrap_or(d.moving),
            occluded: self.occluded.unwrap_or(d.occluded),
            high_prob: self.high_prob.unwrap_or(d.high_prob),
        };
        if !(1..=60).contains(&k.targets) {
            return Err(format!("--targets must be 1 to 60, found {}", k.targets));
        }
        for (flag, v) in [("--moving", k.moving), ("--occluded", k.occluded)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!(
                    "{flag} is a fraction in [0, 1], found {}",
                    saccade_components::limits::Shown(v)
                ));
            }
        }
        if !(0.15..=0.75).contains(&k.high_prob) {
            return Err(format!(
                "--high-prob is the share of the field covered by high-probability regions, \
                 0.15 to 0.75 (the paper uses 0.27 to 0.63), found {}",
                saccade_components::limits::Shown(k.high_prob)
            ));
        }
        Ok(k)
    }
}

/// Fast movers leave a 224-px frame within 100 gazes; slow ones stay.
const FAST_DPS: (f64, f64) = (8.0, 11.0);
const SLOW_DPS: (f64, f64) = (1.0, 3.5);

/// Makes the scene of `preset` for `seed` with `knobs`.
pub fn generate(preset: Preset, seed: u64, knobs: &Knobs) -> Result<Scene, String> {
    let k = knobs.resolve(preset)?;
    let mut b = Builder::new(preset, seed);
    match preset {
        Preset::PaperOutdoor => b.outdoor_ground(k.high_prob),
        Preset::PaperIndoor => b.indoor_ground(k.high_prob),
    }
    b.targets(&k);
    b.distractors(k.targets);
    Ok(b.scene)
}

/// Car paint colours with their shares on the road.
const CAR_COLOURS: [([u8; 3], f64); 10] = [
    ([232, 232, 230], 0.20),
    ([178, 180, 184], 0.14),
    ([108, 108, 112], 0.12),
    ([24, 24, 28], 0.15),
    ([176, 26, 28], 0.11),
    ([32, 64, 150], 0.10),
    ([26, 32, 62], 0.06),
    ([40, 92, 52], 0.04),
    ([222, 180, 34], 0.04),
    ([214, 104, 28], 0.04),
];

/// A scene being built: its generator, the steering grid, and the roads,
/// lots and taken ground its parts are placed on.
struct Builder {
    preset: Preset,
    rng: ChaCha8Rng,
    scene: Scene,
    grid: Grid,
    /// Top of the ground (below the skyline or the wall).
    ground_top: f64,
    roads: Vec<Road>,
    lots: Vec<Lot>,
    /// Boxes taken by things already placed on the ground.
    taken: Vec<GazeBox>,
}

impl Builder {
    fn new(preset: Preset, seed: u64) -> Self {
        let field = FieldOfRegard::default();
        let background = match preset {
            Preset::PaperOutdoor => Label::Grass,
            Preset::PaperIndoor => Label::Floor,
        };
        let salt = match preset {
            Preset::PaperOutdoor => 0x0u64,
            Preset::PaperIndoor => 0x1u64,
        };
        Builder {
            preset,
            rng: ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt),
            scene: Scene {
                name: format!("{}-{seed}", preset.name()),
                seed,
                field,
                background,
                regions: Vec::new(),
                targets: Vec::new(),
                occluders: Vec::new(),
                distractors: Vec::new(),
            },
            grid: Grid::new(field, background),
            ground_top: -14.0,
            roads: Vec::new(),
            lots: Vec::new(),
            taken: Vec::new(),
        }
    }

    fn region(&mut self, label: Label, polygon: Vec<[f64; 2]>, tint: Option<Rgb>) {
        self.scene.regions.push(Region {
            label,
            polygon,
            tint,
        });
    }

    /// Adds a region and paints it into the steering grid where `keep` says.
    fn painted(
        &mut self,
        label: Label,
        polygon: Vec<[f64; 2]>,
        tint: Option<Rgb>,
        keep: fn(Label) -> bool,
    ) {
        self.grid.paint(&polygon, label, keep);
        self.region(label, polygon, tint);
    }

    // ----- outdoor ground -------------------------------------------------

    /// Apparent scale from depth: farther (higher in the image) is smaller.
    fn depth_scale(&self, v: f64) -> f64 {
        let s = (v - self.ground_top) / (20.0 - self.ground_top);
        (0.85 + 0.30 * s).clamp(0.85, 1.15)
    }

    fn car_colour(&mut self) -> Rgb {
        let x: f64 = self.rng.random();
        let mut acc = 0.0;
        for (c, w) in CAR_COLOURS {
            acc += w;
            if x < acc {
                return Rgb(c);
            }
        }
        Rgb(CAR_COLOURS[0].0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::truth::visible_fraction;

    #[test]
    fn same_seed_same_scene_other_seed_other_scene() {
        let a = generate(Preset::PaperOutdoor, 4, &Knobs::default()).unwrap();
        let b = generate(Preset::PaperOutdoor, 4, &Knobs::default()).unwrap();
        let c = generate(Preset::PaperOutdoor, 5, &Knobs::default()).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.regions, c.regions);
        assert_ne!(a.targets, c.targets);
    }

    #[test]
    fn counts_follow_the_knobs_exactly() {
        let knobs = Knobs {
            targets: Some(20),
            moving: Some(0.5),
            occluded: Some(0.25),
            high_prob: None,
        };
        for preset in [Preset::PaperOutdoor, Preset::PaperIndoor] {
            let s = generate(preset, 11, &knobs).unwrap();
            s.validate().unwrap();
            assert_eq!(s.targets.len(), 20);
            assert_eq!(
                s.targets.iter().filter(|t| t.motion.is_moving()).count(),
                10
            );
            let half_hidden = s
                .targets
                .iter()
                .filter(|t| !t.motion.is_moving() && visible_fraction(&s, t, 0.0) <= 0.5)
                .count();
            assert!(
                half_hidden >= 4,
                "{preset:?}: {half_hidden} static targets ≥ 50 % hidden"
            );
        }
    }

    #[test]
    fn high_probability_share_is_steered() {
        for want in [0.27, 0.41, 0.63] {
            let knobs = Knobs {
                high_prob: Some(want),
                ..Default::default()
            };
            let mut b = Builder::new(Preset::PaperOutdoor, 2);
            b.outdoor_ground(knobs.resolve(Preset::PaperOutdoor).unwrap().high_prob);
            let got = b.grid.high_prob_share();
            assert!((got - want).abs() < 0.04, "asked {want}, got {got}");
        }
    }

    #[test]
    fn bad_knobs_are_refused_with_the_flag_named() {
        let e = Knobs {
            moving: Some(1.5),
            ..Default::default()
        }
        .resolve(Preset::PaperOutdoor)
        .unwrap_err();
        assert!(e.contains("--moving"));
        let e = Knobs {
            high_prob: Some(0.95),
            ..Default::default()
        }
        .resolve(Preset::PaperIndoor)
        .unwrap_err();
        assert!(e.contains("--high-prob"));
    }

    #[test]
    fn every_target_starts_inside_the_mirror_field() {
        for seed in 0..6 {
            let s = generate(Preset::PaperOutdoor, seed, &Knobs::default()).unwrap();
            for t in &s.targets {
                assert!(
                    s.field.contains(t.pose_at(0.0).centre),
                    "seed {seed} target {}",
                    t.id
                );
            }
        }
    }
}
