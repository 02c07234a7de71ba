//! What stands on the ground: targets (moving, static, off-road, half
//! hidden in exact shares), occluders over them, street furniture and
//! distractors in car colours and sizes.

use super::geometry::clip_to_box;
use super::{Builder, FAST_DPS, Preset, ResolvedKnobs, SLOW_DPS};
use crate::sim::truth::visible_fraction;
use glam::DVec2;
use rand::Rng;
use rand::seq::SliceRandom;
use saccade_components::scene::rect_bounds;
use saccade_components::{
    Distractor, DistractorKind, Label, Motion, Occluder, OccluderKind, Rgb, Shape, SizeClass,
    Target, TargetClass,
};

impl Builder {
    pub(super) fn targets(&mut self, k: &ResolvedKnobs) {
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
    pub(super) fn distractors(&mut self, n_targets: usize) {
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
