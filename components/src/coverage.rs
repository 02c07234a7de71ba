//! Probability mass on a square gaze grid, and the PPM posterior held on
//! one (DESIGN §5): the regions' density binned into squares, and what
//! gazes that found nothing have left of it. The coverage planner draws
//! from it and counts each planned frame as seen.

use crate::geometry::{FieldOfRegard, Gaze, GazeBox};
use crate::time::RigTime;
use glam::DVec2;

/// Probability mass on a square grid over the field.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CoverageMap {
    pub origin: DVec2,
    pub cell: f64,
    pub cols: usize,
    pub rows: usize,
    pub mass: Vec<f64>,
}

impl CoverageMap {
    /// Bins weighted points (map cells) into `cell`-degree squares.
    pub fn from_points(
        field: &FieldOfRegard,
        cell: f64,
        points: impl IntoIterator<Item = (DVec2, f64)>,
    ) -> Self {
        let b = field.as_box();
        let cols = (b.size().x / cell).ceil() as usize;
        let rows = (b.size().y / cell).ceil() as usize;
        let mut map = CoverageMap {
            origin: b.min,
            cell,
            cols,
            rows,
            mass: vec![0.0; cols * rows],
        };
        for (g, w) in points {
            if let Some(i) = map.index(g) {
                map.mass[i] += w;
            }
        }
        map
    }

    /// The square holding `g`, if it is on the map.
    pub fn index(&self, g: DVec2) -> Option<usize> {
        let c = ((g - self.origin) / self.cell).floor();
        (c.x >= 0.0 && c.y >= 0.0 && (c.x as usize) < self.cols && (c.y as usize) < self.rows)
            .then(|| c.y as usize * self.cols + c.x as usize)
    }

    /// The cells whose centres lie in a box, as index ranges.
    fn span(&self, b: GazeBox) -> (usize, usize, usize, usize) {
        let lo = ((b.min - self.origin) / self.cell - 0.5)
            .ceil()
            .max(DVec2::ZERO);
        let hi = ((b.max - self.origin) / self.cell - 0.5).floor() + 1.0;
        let x1 = (hi.x.max(0.0) as usize).min(self.cols);
        let y1 = (hi.y.max(0.0) as usize).min(self.rows);
        (lo.x as usize, lo.y as usize, x1, y1)
    }

    /// Mass whose cell centres lie inside `b`.
    pub fn mass_in(&self, b: GazeBox) -> f64 {
        let (x0, y0, x1, y1) = self.span(b);
        let mut sum = 0.0;
        for y in y0..y1 {
            for x in x0..x1 {
                sum += self.mass[y * self.cols + x];
            }
        }
        sum
    }

    /// Scales the mass inside `b` by `keep`.
    pub fn scale_in(&mut self, b: GazeBox, keep: f64) {
        let (x0, y0, x1, y1) = self.span(b);
        for y in y0..y1 {
            for x in x0..x1 {
                self.mass[y * self.cols + x] *= keep;
            }
        }
    }

    pub fn total(&self) -> f64 {
        self.mass.iter().sum()
    }

    /// Mixes `share` of a box blur of `radius` cells into the mass: what
    /// lies next to likely ground is somewhat likely too (a car under a
    /// tree's canopy stands on the road beside it, not in the tree).
    pub fn spread(&mut self, radius: usize, share: f64) {
        let (w, h) = (self.cols, self.rows);
        if w == 0 || h == 0 {
            return;
        }
        let total = self.total();
        // The box is separable: blur rows from prefix sums, then columns
        // with a running window sum; divide by the window's length
        // (clipped at the border).
        let inv_len = |n: usize| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    let (a, b) = window(i, radius, n);
                    1.0 / (b - a) as f64
                })
                .collect()
        };
        let (inv_x, inv_y) = (inv_len(w), inv_len(h));
        let mut rows_blurred = vec![0.0; w * h];
        let mut prefix = vec![0.0; w + 1];
        for (row, out) in self
            .mass
            .chunks_exact(w)
            .zip(rows_blurred.chunks_exact_mut(w))
        {
            let mut acc = 0.0;
            for (p, m) in prefix[1..].iter_mut().zip(row) {
                acc += m;
                *p = acc;
            }
            for (x, o) in out.iter_mut().enumerate() {
                let (x0, x1) = window(x, radius, w);
                *o = (prefix[x1] - prefix[x0]) * inv_x[x];
            }
        }
        let mut column_sum = vec![0.0; w];
        for y in 0..radius.min(h) {
            add_row(&mut column_sum, &rows_blurred[y * w..(y + 1) * w], 1.0);
        }
        let mut blurred = vec![0.0; w * h];
        for y in 0..h {
            if y + radius < h {
                let enter = y + radius;
                add_row(
                    &mut column_sum,
                    &rows_blurred[enter * w..(enter + 1) * w],
                    1.0,
                );
            }
            if y > radius {
                let leave = y - radius - 1;
                add_row(
                    &mut column_sum,
                    &rows_blurred[leave * w..(leave + 1) * w],
                    -1.0,
                );
            }
            for (b, c) in blurred[y * w..(y + 1) * w].iter_mut().zip(&column_sum) {
                *b = c * inv_y[y];
            }
        }
        let blurred_total: f64 = blurred.iter().sum();
        let norm = if blurred_total > 0.0 {
            total / blurred_total
        } else {
            0.0
        };
        for (m, b) in self.mass.iter_mut().zip(blurred) {
            *m = (1.0 - share) * *m + share * b * norm;
        }
    }
}

/// `sum += sign · row`, element by element.
fn add_row(sum: &mut [f64], row: &[f64], sign: f64) {
    for (s, r) in sum.iter_mut().zip(row) {
        *s += sign * r;
    }
}

/// The window `[i − radius, i + radius]` clipped to `0..n`, half-open.
fn window(i: usize, radius: usize, n: usize) -> (usize, usize) {
    (i.saturating_sub(radius), (i + radius + 1).min(n))
}

/// The PPM posterior on the coverage grid: `prior` is the regions'
/// density `F(S_r, T) / |S_r|` binned into squares; `seen` (the same grid)
/// is per square the factor by which gazes lowered it (1 = never seen).
/// The posterior is their product.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Posterior {
    pub prior: CoverageMap,
    pub seen: CoverageMap,
    /// Rig time the posterior was last relaxed towards the prior.
    pub updated: RigTime,
}

impl Posterior {
    /// Whether a map was ever binned (a method without one has none).
    pub fn is_empty(&self) -> bool {
        self.prior.mass.is_empty()
    }

    /// The posterior mass, `prior · seen`, on a map of its own.
    pub fn map(&self) -> CoverageMap {
        CoverageMap {
            mass: self
                .prior
                .mass
                .iter()
                .zip(&self.seen.mass)
                .map(|(p, s)| p * s)
                .collect(),
            ..self.prior.clone_empty()
        }
    }

    /// A new prior of the same grid; what was seen is kept, unless the grid
    /// changed.
    pub fn set_prior(&mut self, prior: CoverageMap) {
        if self.seen.mass.len() != prior.mass.len() {
            self.seen = CoverageMap {
                mass: vec![1.0; prior.mass.len()],
                ..prior.clone_empty()
            };
        }
        self.prior = prior;
    }
}

impl CoverageMap {
    /// The same grid with no mass.
    pub fn clone_empty(&self) -> CoverageMap {
        CoverageMap {
            origin: self.origin,
            cell: self.cell,
            cols: self.cols,
            rows: self.rows,
            mass: Vec::new(),
        }
    }

    /// The gaze of square `i`'s corner nearest the origin.
    pub fn corner(&self, i: usize) -> Gaze {
        self.origin + DVec2::new((i % self.cols) as f64, (i / self.cols) as f64) * self.cell
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreading_keeps_the_total_and_reaches_neighbours() {
        let field = FieldOfRegard::default();
        let mut map = CoverageMap::from_points(&field, 1.0, [(DVec2::new(0.5, 0.5), 9.0)]);
        map.spread(1, 0.5);
        assert!((map.total() - 9.0).abs() < 1e-9);
        assert!(map.mass_in(GazeBox::new(DVec2::new(1.0, 0.0), DVec2::new(2.0, 1.0))) > 0.0);
    }

    #[test]
    fn spreading_equals_a_direct_box_blur() {
        // A 7 × 5 map blurred with radius 1 against the sums written out.
        let field = FieldOfRegard::default();
        let mut map = CoverageMap::from_points(&field, 1.0, []);
        map.cols = 7;
        map.rows = 5;
        map.mass = (0..35).map(|i| ((i * 7) % 11) as f64).collect();
        let before = map.clone();
        map.spread(1, 1.0);
        let direct = |x: usize, y: usize| {
            let (x0, x1) = (x.saturating_sub(1), (x + 2).min(7));
            let (y0, y1) = (y.saturating_sub(1), (y + 2).min(5));
            let sum: f64 = (y0..y1)
                .flat_map(|yy| (x0..x1).map(move |xx| (xx, yy)))
                .map(|(xx, yy)| before.mass[yy * 7 + xx])
                .sum();
            sum / ((x1 - x0) * (y1 - y0)) as f64
        };
        let direct_all: Vec<f64> = (0..35).map(|i| direct(i % 7, i / 7)).collect();
        let norm = before.total() / direct_all.iter().sum::<f64>();
        for (i, d) in direct_all.iter().enumerate() {
            assert!((map.mass[i] - d * norm).abs() < 1e-12, "cell {i}");
        }
    }

    #[test]
    fn mass_in_counts_cell_centres() {
        let field = FieldOfRegard::default();
        let map = CoverageMap::from_points(
            &field,
            1.0,
            [(DVec2::new(0.5, 0.5), 2.0), (DVec2::new(3.5, 0.5), 1.0)],
        );
        assert_eq!(
            map.mass_in(GazeBox::new(DVec2::ZERO, DVec2::splat(1.0))),
            2.0
        );
        assert_eq!(
            map.mass_in(GazeBox::new(DVec2::ZERO, DVec2::new(4.0, 1.0))),
            3.0
        );
    }
    #[test]
    fn the_posterior_is_the_prior_times_what_is_unseen() {
        let field = FieldOfRegard {
            h: [0.0, 2.0],
            v: [0.0, 1.0],
        };
        let mut p = Posterior::default();
        assert!(p.is_empty());
        p.set_prior(CoverageMap::from_points(
            &field,
            1.0,
            [(DVec2::new(0.5, 0.5), 4.0), (DVec2::new(1.5, 0.5), 2.0)],
        ));
        assert_eq!(p.seen.mass, [1.0, 1.0]);
        p.seen.mass[0] = 0.25;
        assert_eq!(p.map().mass, [1.0, 2.0]);
        // A new prior on the same grid keeps what was seen.
        p.set_prior(CoverageMap::from_points(
            &field,
            1.0,
            [(DVec2::new(0.5, 0.5), 8.0)],
        ));
        assert_eq!(p.map().mass, [2.0, 0.0]);
        assert_eq!(p.prior.corner(1), DVec2::new(1.0, 0.0));
    }
}
