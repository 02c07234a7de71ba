//! The procedural scene generator: named presets plus knobs, seeded and
//! deterministic.
//!
//! The generator makes scenes honest by construction: the counts of moving,
//! occluded and off-road ("outlier") targets are exact shares of the target
//! count, not random draws, so every seed has the same difficulty mix; the
//! high-probability share of the field (road + parking, or floor) is steered
//! to the requested value and measured; distractors take car colours and car
//! sizes, so colour alone cannot find targets.

use glam::DVec2;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use saccade_components::scene::rect_bounds;
use saccade_components::{
    Distractor, DistractorKind, FieldOfRegard, GazeBox, Label, Motion, Occluder, OccluderKind,
    Region, Rgb, Scene, Shape, SizeClass, Target, TargetClass,
};

use super::truth::visible_fraction;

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
                return Err(format!("{flag} is a fraction in [0, 1], found {v}"));
            }
        }
        if !(0.15..=0.75).contains(&k.high_prob) {
            return Err(format!(
                "--high-prob is the share of the field covered by high-probability regions, \
                 0.15 to 0.75 (the paper uses 0.27 to 0.63), found {}",
                k.high_prob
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

/// A label grid over the field (0.1° cells) that mirrors the painter's order
/// while the scene is built, to steer the high-probability share.
struct Grid {
    field: FieldOfRegard,
    cell: f64,
    cols: usize,
    rows: usize,
    labels: Vec<Label>,
}

impl Grid {
    fn new(field: FieldOfRegard, background: Label) -> Self {
        let cell = 0.1;
        let cols = ((field.h[1] - field.h[0]) / cell).round() as usize;
        let rows = ((field.v[1] - field.v[0]) / cell).round() as usize;
        Grid {
            field,
            cell,
            cols,
            rows,
            labels: vec![background; cols * rows],
        }
    }

    fn centre(&self, i: usize, j: usize) -> DVec2 {
        DVec2::new(
            self.field.h[0] + (i as f64 + 0.5) * self.cell,
            self.field.v[0] + (j as f64 + 0.5) * self.cell,
        )
    }

    /// Paints `label` into cells inside `polygon` whose label `keep` allows.
    fn paint(&mut self, polygon: &[[f64; 2]], label: Label, keep: impl Fn(Label) -> bool) {
        let pts: Vec<DVec2> = polygon.iter().map(|&p| DVec2::from(p)).collect();
        let Some(b) = GazeBox::enclosing(pts.iter().copied()) else {
            return;
        };
        let to_i = |x: f64| ((x - self.field.h[0]) / self.cell).floor();
        let to_j = |y: f64| ((y - self.field.v[0]) / self.cell).floor();
        let i0 = to_i(b.min.x).max(0.0) as usize;
        let i1 = (to_i(b.max.x) + 1.0).clamp(0.0, self.cols as f64) as usize;
        let j0 = to_j(b.min.y).max(0.0) as usize;
        let j1 = (to_j(b.max.y) + 1.0).clamp(0.0, self.rows as f64) as usize;
        for j in j0..j1 {
            for i in i0..i1 {
                let idx = j * self.cols + i;
                if keep(self.labels[idx]) && point_in_polygon(self.centre(i, j), &pts) {
                    self.labels[idx] = label;
                }
            }
        }
    }

    fn high_prob_share(&self) -> f64 {
        let n = self
            .labels
            .iter()
            .filter(|l| l.is_high_probability())
            .count();
        n as f64 / self.labels.len() as f64
    }

    fn label_at(&self, g: DVec2) -> Option<Label> {
        let i = ((g.x - self.field.h[0]) / self.cell).floor();
        let j = ((g.y - self.field.v[0]) / self.cell).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.cols && (j as usize) < self.rows)
            .then(|| self.labels[j as usize * self.cols + i as usize])
    }

    /// Share of cells under a box that carry one of `labels`.
    fn share_in(&self, b: &GazeBox, ok: impl Fn(Label) -> bool) -> f64 {
        let mut n = 0;
        let mut hit = 0;
        let steps = 6;
        for a in 0..=steps {
            for c in 0..=steps {
                let p = b.min + b.size() * DVec2::new(a as f64, c as f64) / steps as f64;
                n += 1;
                if self.label_at(p).is_some_and(&ok) {
                    hit += 1;
                }
            }
        }
        hit as f64 / n as f64
    }
}

pub fn point_in_polygon(p: DVec2, pts: &[DVec2]) -> bool {
    let mut inside = false;
    let n = pts.len();
    for e in 0..n {
        let (a, b) = (pts[e], pts[(e + 1) % n]);
        if (a.y <= p.y) != (b.y <= p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    inside
}

/// A straight band (road, lane) from `a` to `b` of width `w`, as a quad.
fn band(a: DVec2, b: DVec2, w: f64) -> Vec<[f64; 2]> {
    let n = (b - a).perp().normalize() * (w * 0.5);
    [a + n, b + n, b - n, a - n].map(|p| p.to_array()).to_vec()
}

fn rect_polygon(centre: DVec2, length: f64, width: f64, heading_deg: f64) -> Vec<[f64; 2]> {
    let (s, c) = heading_deg.to_radians().sin_cos();
    let u = DVec2::new(c, s) * (length * 0.5);
    let v = DVec2::new(-s, c) * (width * 0.5);
    [
        centre - u - v,
        centre + u - v,
        centre + u + v,
        centre - u + v,
    ]
    .map(|p| p.to_array())
    .to_vec()
}

/// An irregular blob: a polygon with a wavy rim.
fn blob(rng: &mut ChaCha8Rng, centre: DVec2, radius: DVec2) -> Vec<[f64; 2]> {
    let n = 18;
    let phase: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    (0..n)
        .map(|i| {
            let phi = i as f64 / n as f64 * std::f64::consts::TAU;
            let r = 1.0 + 0.18 * (3.0 * phi + phase).sin() + 0.08 * (7.0 * phi).cos();
            (centre + DVec2::new(phi.cos() * radius.x, phi.sin() * radius.y) * r).to_array()
        })
        .collect()
}

/// A road: centreline from `a` to `b`, its width, and its direction.
#[derive(Clone, Copy)]
struct Road {
    a: DVec2,
    b: DVec2,
    width: f64,
}

impl Road {
    fn dir(&self) -> DVec2 {
        (self.b - self.a).normalize()
    }
    fn heading_deg(&self) -> f64 {
        let d = self.dir();
        d.y.atan2(d.x).to_degrees()
    }
    /// The point at fraction `s` along, shifted `offset` to the right.
    fn at(&self, s: f64, offset: f64) -> DVec2 {
        self.a + (self.b - self.a) * s + self.dir().perp() * offset
    }
}

/// A lot where cars park: centre, size along/across its length, heading.
#[derive(Clone, Copy)]
struct Lot {
    centre: DVec2,
    length: f64,
    depth: f64,
    heading_deg: f64,
}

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

    fn outdoor_ground(&mut self, high_prob: f64) {
        let horizon = self.rng.random_range(-17.6..-16.4);
        self.ground_top = horizon + 2.6;
        let any = |_: Label| true;
        self.painted(
            Label::Sky,
            vec![
                [-30.0, -26.0],
                [30.0, -26.0],
                [30.0, horizon],
                [-30.0, horizon],
            ],
            None,
            any,
        );
        // Skyline: buildings from above the horizon down to the ground line.
        let mut x = -30.0;
        while x < 30.0 {
            let w = self.rng.random_range(2.0..6.5);
            let top = horizon - self.rng.random_range(0.8..4.5);
            if self.rng.random_bool(0.85) {
                let tints = [
                    [148, 124, 106],
                    [170, 160, 150],
                    [124, 96, 84],
                    [190, 178, 150],
                ];
                let tint = tints[self.rng.random_range(0..tints.len())];
                let poly = vec![
                    [x, top],
                    [x + w, top],
                    [x + w, self.ground_top],
                    [x, self.ground_top],
                ];
                // Untinted buildings get window rows; tinted ones are plain.
                let tint = self.rng.random_bool(0.5).then_some(Rgb(tint));
                self.painted(Label::Building, poly, tint, any);
            }
            x += w + self.rng.random_range(0.0..1.2);
        }
        // A sidewalk along the building fronts.
        let front = self.ground_top;
        self.painted(
            Label::Sidewalk,
            vec![
                [-30.0, front - 0.1],
                [30.0, front - 0.1],
                [30.0, front + 0.6],
                [-30.0, front + 0.6],
            ],
            None,
            any,
        );
        self.outdoor_roads(high_prob);
        self.outdoor_lots(high_prob);
        self.outdoor_nature();
        self.paint_roads();
    }

    /// Picks the road network so that roads take about 60 % of the
    /// high-probability share (parking takes the rest).
    fn outdoor_roads(&mut self, high_prob: f64) {
        let top = self.ground_top + 1.5;
        let n_h = if high_prob > 0.45 { 3 } else { 2 };
        let n_v = if self.rng.random_bool(0.5) { 2 } else { 1 };
        let budget = 0.6 * high_prob * self.grid.field.area();
        let ground_h = 20.0 - top;
        let length = 40.0 * n_h as f64 + ground_h * n_v as f64;
        let width = (budget / length).clamp(1.5, 3.2);
        let band_h = (20.5 - top) / n_h as f64;
        for i in 0..n_h {
            let v = top + band_h * (i as f64 + self.rng.random_range(0.35..0.65));
            let tilt = self.rng.random_range(-0.06..0.06);
            self.roads.push(Road {
                a: DVec2::new(-30.0, v - 30.0 * tilt),
                b: DVec2::new(30.0, v + 30.0 * tilt),
                width,
            });
        }
        for i in 0..n_v {
            let x = -16.0 + 32.0 * (i as f64 + self.rng.random_range(0.3..0.7)) / n_v as f64;
            let lean = self.rng.random_range(-0.18..0.18);
            self.roads.push(Road {
                a: DVec2::new(x - lean * (self.ground_top - 0.0), self.ground_top + 0.5),
                b: DVec2::new(x + lean * 25.0, 25.0),
                width,
            });
        }
        for r in self.roads.clone() {
            let walk = band(r.a, r.b, r.width + 0.9);
            self.grid.paint(&walk, Label::Sidewalk, |_| true);
        }
        for r in self.roads.clone() {
            self.grid
                .paint(&band(r.a, r.b, r.width), Label::Road, |_| true);
        }
    }

    /// Adds parking lots beside the roads until the high-probability share
    /// reaches `high_prob`, shrinking the last one to land on it.
    fn outdoor_lots(&mut self, high_prob: f64) {
        let free = |l: Label| matches!(l, Label::Grass);
        for attempt in 0..1200 {
            let share = self.grid.high_prob_share();
            // Later attempts accept lots that overlap others and grow larger.
            let (min_free, grow) = if attempt < 300 {
                (0.8, 1.0)
            } else {
                (0.4, 1.5)
            };
            if share >= high_prob - 0.005 {
                break;
            }
            let road = self.roads[self.rng.random_range(0..self.roads.len())];
            let s = self.rng.random_range(0.1..0.9);
            let side = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let length = self.rng.random_range(4.0..10.0) * grow;
            let mut depth = self.rng.random_range(2.6..6.0) * grow;
            let place = |depth: f64| {
                let offset = side * (road.width * 0.5 + 0.45 + depth * 0.5);
                Lot {
                    centre: road.at(s, offset),
                    length,
                    depth,
                    heading_deg: road.heading_deg(),
                }
            };
            let lot = place(depth);
            let b = rect_bounds(lot.centre, length, depth, lot.heading_deg);
            if !self.grid.field.as_box().expanded(-0.5).contains(lot.centre)
                || b.min.y < self.ground_top + 0.8
                || self.grid.share_in(&b, free) < min_free
            {
                continue;
            }
            // Shrink the last lot so the share lands near the target.
            let cells = length * depth / (self.grid.cell * self.grid.cell);
            let need = (high_prob - share) * self.grid.labels.len() as f64;
            if cells > need * 1.1 {
                depth = (depth * need / cells).max(1.2);
            }
            let lot = place(depth);
            let poly = rect_polygon(lot.centre, lot.length, lot.depth, lot.heading_deg);
            self.painted(Label::Parking, poly, None, free);
            self.stall_lines(&lot);
            self.lots.push(lot);
        }
    }

    /// White stall lines across a lot, one every 0.4°.
    fn stall_lines(&mut self, lot: &Lot) {
        let (s, c) = lot.heading_deg.to_radians().sin_cos();
        let along = DVec2::new(c, s);
        let n = (lot.length / 0.4) as i32;
        for i in 0..=n {
            let u = -lot.length * 0.5 + i as f64 * lot.length / n.max(1) as f64;
            let centre = lot.centre + along * u;
            let poly = rect_polygon(centre, 0.04, lot.depth * 0.8, lot.heading_deg);
            self.region(Label::Parking, poly, Some(Rgb([214, 214, 206])));
        }
    }

    /// Tree clusters and perhaps a pond, on grass only.
    fn outdoor_nature(&mut self) {
        let grass = |l: Label| l == Label::Grass;
        let mut placed = 0;
        for _ in 0..200 {
            if placed >= 8 {
                break;
            }
            let c = DVec2::new(
                self.rng.random_range(-24.0..24.0),
                self.rng.random_range(self.ground_top + 1.0..21.0),
            );
            let r = DVec2::new(
                self.rng.random_range(0.8..2.5),
                self.rng.random_range(0.6..1.8),
            );
            let b = GazeBox::from_centre_size(c, r * 2.6);
            if self.grid.share_in(&b, grass) < 0.95 {
                continue;
            }
            let poly = blob(&mut self.rng, c, r);
            let label = if placed == 0 && self.rng.random_bool(0.6) {
                Label::Water
            } else {
                Label::Tree
            };
            self.painted(label, poly, None, grass);
            placed += 1;
        }
    }

    /// Sidewalks, then roads, then centre-line dashes, over everything.
    fn paint_roads(&mut self) {
        for r in self.roads.clone() {
            self.region(Label::Sidewalk, band(r.a, r.b, r.width + 0.9), None);
        }
        for r in self.roads.clone() {
            self.region(Label::Road, band(r.a, r.b, r.width), None);
        }
        for r in self.roads.clone() {
            let len = (r.b - r.a).length();
            let n = (len / 1.2) as usize;
            for i in 0..n {
                let s0 = i as f64 / n as f64;
                let s1 = s0 + 0.5 / len;
                let poly = band(r.at(s0, 0.0), r.at(s1, 0.0), 0.05);
                self.region(Label::Road, poly, Some(Rgb([212, 210, 196])));
            }
        }
    }

    // ----- indoor ground --------------------------------------------------

    fn indoor_ground(&mut self, high_prob: f64) {
        let wall_base = self.rng.random_range(-11.5..-9.0);
        self.ground_top = wall_base + 0.4;
        let any = |_: Label| true;
        self.painted(
            Label::Wall,
            vec![
                [-30.0, -26.0],
                [30.0, -26.0],
                [30.0, wall_base],
                [-30.0, wall_base],
            ],
            None,
            any,
        );
        self.painted(
            Label::Wall,
            vec![
                [-30.0, wall_base - 0.35],
                [30.0, wall_base - 0.35],
                [30.0, wall_base],
                [-30.0, wall_base],
            ],
            Some(Rgb([120, 96, 72])),
            any,
        );
        // Rugs are floor too (cars drive on them) but look different.
        for _ in 0..2 {
            let c = DVec2::new(
                self.rng.random_range(-14.0..14.0),
                self.rng.random_range(self.ground_top + 4.0..16.0),
            );
            let poly = rect_polygon(
                c,
                self.rng.random_range(5.0..9.0),
                self.rng.random_range(3.0..6.0),
                self.rng.random_range(-10.0..10.0),
            );
            let tints = [[150, 46, 42], [60, 80, 130], [170, 150, 110]];
            let tint = Rgb(tints[self.rng.random_range(0..tints.len())]);
            self.painted(Label::Floor, poly, Some(tint), |l| l == Label::Floor);
        }
        // Furniture until the floor share comes down to `high_prob`.
        let floor = |l: Label| l == Label::Floor;
        for attempt in 0..600 {
            let share = self.grid.high_prob_share();
            if share <= high_prob + 0.005 {
                break;
            }
            let by_wall = self.rng.random_bool(0.5);
            let size = DVec2::new(
                self.rng.random_range(5.0..13.0),
                self.rng.random_range(2.5..6.0),
            );
            let c = if by_wall {
                DVec2::new(
                    self.rng.random_range(-24.0..24.0),
                    self.ground_top + size.y * 0.5,
                )
            } else {
                DVec2::new(
                    self.rng.random_range(-24.0..24.0),
                    self.rng.random_range(self.ground_top + 3.0..22.0),
                )
            };
            // Pieces stand apart at first; later ones may touch others.
            let min_free = if attempt < 300 { 0.9 } else { 0.5 };
            if self
                .grid
                .share_in(&GazeBox::from_centre_size(c, size), floor)
                < min_free
            {
                continue;
            }
            let cells = size.x * size.y / (self.grid.cell * self.grid.cell);
            let need = (share - high_prob) * self.grid.labels.len() as f64;
            let size = if cells > need * 1.1 {
                DVec2::new(size.x, (size.y * need / cells).max(0.8))
            } else {
                size
            };
            let poly = rect_polygon(c, size.x, size.y, 0.0);
            let tints = [[104, 74, 54], [80, 82, 90], [140, 110, 80], [60, 48, 40]];
            let tint = Rgb(tints[self.rng.random_range(0..tints.len())]);
            self.painted(Label::Furniture, poly, Some(tint), floor);
        }
    }

    // ----- targets ----------------------------------------------------------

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

    fn targets(&mut self, k: &ResolvedKnobs) {
        let n = k.targets;
        let n_moving = (k.moving * n as f64).round() as usize;
        let n_occluded = (k.occluded * n as f64).round() as usize;
        let n_outliers = if n >= 6 {
            (1 + n / 15).min(n - n_moving)
        } else {
            0
        };
        let n_fast = (n_moving * 2).div_ceil(3);
        let mut sizes: Vec<SizeClass> = (0..n).map(|i| SizeClass::ALL[i % 3]).collect();
        sizes.shuffle(&mut self.rng);
        let mut occlude_static = Vec::new();
        let mut occlude_moving = Vec::new();
        for (i, &size) in sizes.iter().enumerate() {
            let id = i as u32 + 1;
            let colour = self.car_colour();
            let shade = if self.rng.random_bool(0.15) {
                self.rng.random_range(0.55..0.75)
            } else {
                1.0
            };
            let motion = if i < n_moving {
                let fast = i < n_fast;
                let (lo, hi) = if fast { FAST_DPS } else { SLOW_DPS };
                let speed = self.rng.random_range(lo..hi);
                self.moving_motion(speed, i == n_moving - 1 && n_moving >= 3, size)
            } else {
                let outlier = i < n_moving + n_outliers;
                self.static_motion(size, outlier)
            };
            let v = motion.pose_at(0.0).centre.y;
            let target = Target {
                id,
                class: TargetClass::Car,
                size,
                scale: self.depth_scale(v),
                colour,
                shade,
                motion,
            };
            if target.motion.is_moving() {
                occlude_moving.push(self.scene.targets.len());
            } else {
                occlude_static.push(self.scene.targets.len());
                self.taken.push(target.gaze_box_at(0.0).expanded(0.15));
            }
            self.scene.targets.push(target);
        }
        occlude_static.shuffle(&mut self.rng);
        occlude_moving.shuffle(&mut self.rng);
        let chosen: Vec<usize> = occlude_static
            .iter()
            .chain(occlude_moving.iter())
            .copied()
            .take(n_occluded)
            .collect();
        for idx in chosen {
            self.occlude(idx);
        }
        self.street_furniture();
    }

    /// A mover: along a lane of a road (outdoor), or on a path/circle on the
    /// floor (indoor); one per scene turns on a circle.
    fn moving_motion(&mut self, speed: f64, turning: bool, size: SizeClass) -> Motion {
        let keep_in = 19.0;
        if turning || self.roads.is_empty() {
            let radius: f64 = self.rng.random_range(1.2..2.6);
            let centre = match (self.preset, self.lots.is_empty()) {
                (Preset::PaperOutdoor, false) => {
                    self.lots[self.rng.random_range(0..self.lots.len())].centre
                }
                _ => self.random_point_on(|l| l.is_high_probability(), radius + size.degrees().x),
            };
            let centre = centre.clamp(
                DVec2::splat(-keep_in + radius),
                DVec2::splat(keep_in - radius),
            );
            let sign = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
            return Motion::Turn {
                centre: centre.to_array(),
                radius,
                rate_dps: sign * (speed / radius).to_degrees(),
                phase_deg: self.rng.random_range(0.0..360.0),
            };
        }
        let road = self.roads[self.rng.random_range(0..self.roads.len())];
        let forward = self.rng.random_bool(0.5);
        // Right-hand traffic: the lane right of the direction of travel.
        let lane = road.width * 0.25;
        let (a, b) = (
            road.at(0.0, if forward { lane } else { -lane }),
            road.at(1.0, if forward { lane } else { -lane }),
        );
        let (a, b) = if forward { (a, b) } else { (b, a) };
        let (a, b) = clip_to_box(a, b, keep_in, self.ground_top + 0.5);
        let length = (b - a).length();
        // Start at least 2.5° from either end, so a fast car does not turn
        // round inside the frame it started in.
        let margin = 2.5f64.min(length * 0.25);
        let along = self
            .rng
            .random_range(margin..(length - margin).max(margin + 1e-3));
        let start_deg = if self.rng.random_bool(0.5) {
            along
        } else {
            2.0 * length - along
        };
        Motion::Path {
            points: vec![a.to_array(), b.to_array()],
            speed_dps: speed,
            start_deg,
            closed: false,
        }
    }

    /// A parked car: on a road's kerb lane or in a lot, or (outliers) on
    /// grass, sidewalk or rug-free floor away from where cars are expected.
    fn static_motion(&mut self, size: SizeClass, outlier: bool) -> Motion {
        let extent = size.degrees() * 1.1;
        for _ in 0..400 {
            let (centre, heading) = if outlier {
                let allowed = match self.preset {
                    Preset::PaperOutdoor => |l: Label| matches!(l, Label::Grass | Label::Sidewalk),
                    Preset::PaperIndoor => |l: Label| l == Label::Furniture,
                };
                (
                    self.random_point_on(allowed, extent.x),
                    self.rng.random_range(-180.0..180.0),
                )
            } else {
                self.parking_spot(extent)
            };
            let b = rect_bounds(centre, extent.x, extent.y, heading);
            let inside = self.grid.field.as_box().expanded(-0.6);
            if inside.contains(b.min)
                && inside.contains(b.max)
                && !self.taken.iter().any(|t| t.intersection(&b).is_some())
            {
                return Motion::Static {
                    position: centre.to_array(),
                    heading_deg: heading,
                };
            }
        }
        // A crowded scene: accept an overlapping spot rather than fail.
        let (centre, heading) = self.parking_spot(extent);
        Motion::Static {
            position: centre.to_array(),
            heading_deg: heading,
        }
    }

    /// A place where a car would park, with its heading.
    fn parking_spot(&mut self, extent: DVec2) -> (DVec2, f64) {
        let jitter = self.rng.random_range(-4.0..4.0);
        let flip = if self.rng.random_bool(0.5) {
            180.0
        } else {
            0.0
        };
        let use_lot = !self.lots.is_empty() && self.rng.random_bool(0.5);
        if use_lot {
            let lot = self.lots[self.rng.random_range(0..self.lots.len())];
            let u = self.rng.random_range(-0.45..0.45) * lot.length;
            let w = self.rng.random_range(-0.25..0.25) * lot.depth;
            let (s, c) = lot.heading_deg.to_radians().sin_cos();
            let p = lot.centre + DVec2::new(c, s) * u + DVec2::new(-s, c) * w;
            return (p, lot.heading_deg + 90.0 + flip + jitter * 0.5);
        }
        if !self.roads.is_empty() {
            let road = self.roads[self.rng.random_range(0..self.roads.len())];
            let side = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let kerb = side * (road.width * 0.5 - extent.y * 0.5 - 0.05).max(0.0);
            let p = road.at(self.rng.random_range(0.05..0.95), kerb);
            return (p, road.heading_deg() + flip + jitter * 0.5);
        }
        let p = self.random_point_on(|l| l.is_high_probability(), extent.x);
        (p, self.rng.random_range(-180.0..180.0))
    }

    /// A random point of the field whose label `ok` accepts, `margin` from
    /// the field's edge.
    fn random_point_on(&mut self, ok: fn(Label) -> bool, margin: f64) -> DVec2 {
        let lim = 20.0 - margin.max(0.6);
        let top = (self.ground_top + margin).min(lim - 1.0);
        let mut last = DVec2::new(0.0, (top + lim) * 0.5);
        for _ in 0..2000 {
            let p = DVec2::new(
                self.rng.random_range(-lim..lim),
                self.rng.random_range(top..lim),
            );
            last = p;
            if self.grid.label_at(p).is_some_and(ok) {
                return p;
            }
        }
        last
    }

    /// Hides 50–85 % of a static target behind a canopy, a vehicle or a box;
    /// puts a canopy over a mover's lane.
    fn occlude(&mut self, idx: usize) {
        let target = self.scene.targets[idx].clone();
        let want_hidden = self.rng.random_range(0.5..0.85);
        let pose = target.pose_at(0.0);
        let e = target.extent();
        if target.motion.is_moving() {
            // A canopy over a point of its route, big enough to hide it.
            let t = self.rng.random_range(0.0..2.0);
            let p = target.pose_at(t).centre;
            let radius = e.x * self.rng.random_range(0.7..1.0);
            self.scene.occluders.push(Occluder {
                kind: OccluderKind::Tree,
                shape: Shape::Disc {
                    centre: p.to_array(),
                    radius,
                    lumps: 0.12,
                },
                colour: Rgb([42, 84, 40]),
            });
            return;
        }
        let indoor = self.preset == Preset::PaperIndoor;
        let kind = match (indoor, self.rng.random_range(0..10)) {
            (true, _) => OccluderKind::Box,
            (false, 0..=5) => OccluderKind::Tree,
            (false, _) => OccluderKind::Vehicle,
        };
        let phi: f64 = self.rng.random_range(0.0..std::f64::consts::TAU);
        let dir = DVec2::new(phi.cos(), phi.sin());
        let make = |d: f64| -> Occluder {
            let c = pose.centre + dir * d;
            match kind {
                OccluderKind::Tree => Occluder {
                    kind,
                    shape: Shape::Disc {
                        centre: c.to_array(),
                        radius: e.x * 0.65,
                        lumps: 0.12,
                    },
                    colour: Rgb([42, 84, 40]),
                },
                OccluderKind::Vehicle => Occluder {
                    kind,
                    shape: Shape::Rect {
                        centre: c.to_array(),
                        length: e.x * 1.9,
                        width: e.y * 1.6,
                        heading_deg: pose.heading_deg,
                    },
                    colour: Rgb([196, 198, 200]),
                },
                _ => Occluder {
                    kind,
                    shape: Shape::Rect {
                        centre: c.to_array(),
                        length: e.x * 0.9,
                        width: e.x * 0.7,
                        heading_deg: phi.to_degrees(),
                    },
                    colour: Rgb([168, 128, 86]),
                },
            }
        };
        // Binary search on the offset: visibility grows with distance.
        let (mut lo, mut hi) = (0.0, e.x * 2.5);
        let mut scene = self.scene.clone();
        for _ in 0..30 {
            let mid = 0.5 * (lo + hi);
            scene.occluders = vec![make(mid)];
            let hidden = 1.0 - visible_fraction(&scene, &target, 0.0);
            if hidden > want_hidden {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        self.scene.occluders.push(make(0.5 * (lo + hi)));
    }

    /// Lamp posts and street trees (outdoor), chair legs (indoor): occluders
    /// that are not aimed at any target.
    fn street_furniture(&mut self) {
        match self.preset {
            Preset::PaperOutdoor => {
                for r in self.roads.clone() {
                    let len = (r.b - r.a).length();
                    let n = (len / 6.0) as usize;
                    for i in 0..n {
                        let s = (i as f64 + self.rng.random_range(0.3..0.7)) / n as f64;
                        let side = if i % 2 == 0 { 1.0 } else { -1.0 };
                        let base = r.at(s, side * (r.width * 0.5 + 0.3));
                        if !self.grid.field.as_box().expanded(1.0).contains(base) {
                            continue;
                        }
                        self.scene.occluders.push(Occluder {
                            kind: OccluderKind::Pole,
                            shape: Shape::Segment {
                                a: base.to_array(),
                                b: (base - DVec2::new(0.0, 2.4)).to_array(),
                                width: 0.07,
                            },
                            colour: Rgb([72, 72, 78]),
                        });
                    }
                }
                for _ in 0..4 {
                    let p =
                        self.random_point_on(|l| matches!(l, Label::Sidewalk | Label::Grass), 1.0);
                    self.scene.occluders.push(Occluder {
                        kind: OccluderKind::Tree,
                        shape: Shape::Disc {
                            centre: p.to_array(),
                            radius: self.rng.random_range(0.5..1.0),
                            lumps: 0.12,
                        },
                        colour: Rgb([44, 88, 42]),
                    });
                }
            }
            Preset::PaperIndoor => {
                for _ in 0..6 {
                    let p = self.random_point_on(|l| l == Label::Floor, 1.0);
                    self.scene.occluders.push(Occluder {
                        kind: OccluderKind::Pole,
                        shape: Shape::Segment {
                            a: p.to_array(),
                            b: (p - DVec2::new(0.0, 1.6)).to_array(),
                            width: 0.16,
                        },
                        colour: Rgb([92, 70, 52]),
                    });
                }
            }
        }
    }

    // ----- distractors ------------------------------------------------------

    /// Car-coloured, car-sized things that are not cars.
    fn distractors(&mut self, n_targets: usize) {
        let n = (n_targets / 2).max(4);
        for i in 0..n {
            let colour = self.car_colour();
            let colour = if colour.0[0] < 60 && colour.0[1] < 60 {
                Rgb([176, 26, 28])
            } else {
                colour
            };
            let kind = [
                DistractorKind::Container,
                DistractorKind::Sign,
                DistractorKind::Patch,
            ][i % 3];
            let where_ok = match self.preset {
                Preset::PaperOutdoor => {
                    |l: Label| matches!(l, Label::Sidewalk | Label::Grass | Label::Parking)
                }
                Preset::PaperIndoor => |l: Label| matches!(l, Label::Floor | Label::Furniture),
            };
            let p = self.random_point_on(where_ok, 1.0);
            let size = SizeClass::ALL[self.rng.random_range(0..3)].degrees();
            let shape = match kind {
                DistractorKind::Container => Shape::Rect {
                    centre: p.to_array(),
                    length: size.x * self.rng.random_range(0.9..1.3),
                    width: size.y * self.rng.random_range(1.1..1.6),
                    heading_deg: self.rng.random_range(-90.0..90.0),
                },
                DistractorKind::Sign => Shape::Disc {
                    centre: p.to_array(),
                    radius: self.rng.random_range(0.12..0.3),
                    lumps: 0.0,
                },
                DistractorKind::Patch => Shape::Rect {
                    centre: p.to_array(),
                    length: size.x * self.rng.random_range(0.8..1.4),
                    width: size.y * self.rng.random_range(0.8..1.2),
                    heading_deg: self.rng.random_range(-90.0..90.0),
                },
            };
            self.scene.distractors.push(Distractor {
                kind,
                shape,
                colour,
            });
        }
    }
}

/// Clips segment `a→b` to `|θh| ≤ lim`, `top ≤ θv ≤ lim`.
fn clip_to_box(a: DVec2, b: DVec2, lim: f64, top: f64) -> (DVec2, DVec2) {
    let (lo, hi) = (DVec2::new(-lim, top), DVec2::splat(lim));
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for axis in 0..2 {
        let (p, dp) = (a[axis], d[axis]);
        if dp.abs() < 1e-12 {
            continue;
        }
        let (ta, tb) = ((lo[axis] - p) / dp, (hi[axis] - p) / dp);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    if t1 <= t0 {
        return (a.clamp(lo, hi), b.clamp(lo, hi));
    }
    (a + d * t0, a + d * t1)
}

#[cfg(test)]
mod tests {
    use super::*;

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
