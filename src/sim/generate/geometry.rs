//! Plane geometry for the generator: the steering grid that measures the
//! high-probability share, polygons of bands, rectangles and blobs, roads
//! and parking lots.

use glam::DVec2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use saccade_components::{FieldOfRegard, GazeBox, Label};

/// A label grid over the field (0.1° cells) that mirrors the painter's order
/// while the scene is built, to steer the high-probability share.
pub(super) struct Grid {
    pub(super) field: FieldOfRegard,
    pub(super) cell: f64,
    pub(super) cols: usize,
    pub(super) rows: usize,
    pub(super) labels: Vec<Label>,
}

impl Grid {
    pub(super) fn new(field: FieldOfRegard, background: Label) -> Self {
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

    pub(super) fn centre(&self, i: usize, j: usize) -> DVec2 {
        DVec2::new(
            self.field.h[0] + (i as f64 + 0.5) * self.cell,
            self.field.v[0] + (j as f64 + 0.5) * self.cell,
        )
    }

    /// Paints `label` into cells inside `polygon` whose label `keep` allows.
    pub(super) fn paint(
        &mut self,
        polygon: &[[f64; 2]],
        label: Label,
        keep: impl Fn(Label) -> bool,
    ) {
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

    pub(super) fn high_prob_share(&self) -> f64 {
        let n = self
            .labels
            .iter()
            .filter(|l| l.is_high_probability())
            .count();
        n as f64 / self.labels.len() as f64
    }

    pub(super) fn label_at(&self, g: DVec2) -> Option<Label> {
        let i = ((g.x - self.field.h[0]) / self.cell).floor();
        let j = ((g.y - self.field.v[0]) / self.cell).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.cols && (j as usize) < self.rows)
            .then(|| self.labels[j as usize * self.cols + i as usize])
    }

    /// Share of cells under a box that carry one of `labels`.
    pub(super) fn share_in(&self, b: &GazeBox, ok: impl Fn(Label) -> bool) -> f64 {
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
pub(super) fn band(a: DVec2, b: DVec2, w: f64) -> Vec<[f64; 2]> {
    let n = (b - a).perp().normalize() * (w * 0.5);
    [a + n, b + n, b - n, a - n].map(|p| p.to_array()).to_vec()
}

pub(super) fn rect_polygon(
    centre: DVec2,
    length: f64,
    width: f64,
    heading_deg: f64,
) -> Vec<[f64; 2]> {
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
pub(super) fn blob(rng: &mut ChaCha8Rng, centre: DVec2, radius: DVec2) -> Vec<[f64; 2]> {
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
pub(super) struct Road {
    pub(super) a: DVec2,
    pub(super) b: DVec2,
    pub(super) width: f64,
}

impl Road {
    pub(super) fn dir(&self) -> DVec2 {
        (self.b - self.a).normalize()
    }
    pub(super) fn heading_deg(&self) -> f64 {
        let d = self.dir();
        d.y.atan2(d.x).to_degrees()
    }
    /// The point at fraction `s` along, shifted `offset` to the right.
    pub(super) fn at(&self, s: f64, offset: f64) -> DVec2 {
        self.a + (self.b - self.a) * s + self.dir().perp() * offset
    }
}

/// A lot where cars park: centre, size along/across its length, heading.
#[derive(Clone, Copy)]
pub(super) struct Lot {
    pub(super) centre: DVec2,
    pub(super) length: f64,
    pub(super) depth: f64,
    pub(super) heading_deg: f64,
}

/// Clips segment `a→b` to `|θh| ≤ lim`, `top ≤ θv ≤ lim`.
pub(super) fn clip_to_box(a: DVec2, b: DVec2, lim: f64, top: f64) -> (DVec2, DVec2) {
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
