//! The ground of each preset: outdoors roads, parking lots with their
//! stall lines, sidewalks, grass, trees, buildings, water and sky, steered
//! to the asked high-probability share; indoors a floor, walls and
//! furniture.

use super::Builder;
use super::geometry::{Lot, Road, band, blob, rect_polygon};
use glam::DVec2;
use rand::Rng;
use saccade_components::scene::rect_bounds;
use saccade_components::{GazeBox, Label, Rgb};

impl Builder {
    pub(super) fn outdoor_ground(&mut self, high_prob: f64) {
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

    pub(super) fn indoor_ground(&mut self, high_prob: f64) {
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
}
