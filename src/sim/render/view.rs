//! How a camera sees gaze space: the search camera's affine view per time
//! sample, and the wide camera's through its calibration.

use glam::DVec2;
use saccade_components::{GazeBox, WideCalibration};

/// How a camera sees gaze space.
pub(super) enum View<'a> {
    /// Affine per time sample: pixel `t` at mirror gaze `θ` sees `θ + α(t − W/2)`.
    Search {
        thetas: &'a [DVec2],
        alpha: f64,
        half: DVec2,
        width: usize,
        height: usize,
    },
    /// Through the calibration; the wide camera does not move.
    Wide {
        lut: &'a [[f32; 2]],
        cal: &'a WideCalibration,
        width: usize,
        height: usize,
    },
}

impl View<'_> {
    pub(super) fn width(&self) -> usize {
        match self {
            View::Search { width, .. } | View::Wide { width, .. } => *width,
        }
    }

    /// Time samples the mirror's motion needs.
    pub(super) fn time_samples(&self) -> usize {
        match self {
            View::Search { thetas, .. } => thetas.len(),
            View::Wide { .. } => 1,
        }
    }

    /// Degrees one pixel spans (the anti-aliasing width).
    pub(super) fn footprint_deg(&self) -> f64 {
        match self {
            View::Search { alpha, .. } => *alpha,
            View::Wide { cal, .. } => 1.0 / cal.px_per_deg,
        }
    }

    /// Spatial sub-samples per pixel, as offsets in pixels.
    pub(super) fn spatial_offsets(&self) -> &'static [(f64, f64)] {
        match self {
            View::Search { .. } => &[(0.0, 0.0)],
            View::Wide { .. } => &[(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)],
        }
    }

    /// Gaze of pixel `(x, y)` offset by `o` pixels, at time sample `k` of `n`.
    #[inline]
    pub(super) fn gaze(&self, x: usize, y: usize, o: (f64, f64), k: usize, n: usize) -> DVec2 {
        match self {
            View::Search {
                thetas,
                alpha,
                half,
                ..
            } => {
                let theta = thetas[(k * thetas.len()) / n];
                theta + *alpha * (DVec2::new(x as f64 + 0.5 + o.0, y as f64 + 0.5 + o.1) - *half)
            }
            View::Wide {
                lut, width, cal, ..
            } => {
                let g = lut[y * width + x];
                DVec2::new(g[0] as f64, g[1] as f64) + DVec2::new(o.0, o.1) / cal.px_per_deg
            }
        }
    }

    /// The pixels a gaze box may touch, `(x0, y0, x1, y1)` exclusive.
    pub(super) fn pixel_box(&self, b: GazeBox) -> Option<(usize, usize, usize, usize)> {
        let (lo, hi, width, height) = match self {
            View::Search {
                thetas,
                alpha,
                half,
                width,
                height,
            } => {
                let mut lo = DVec2::splat(f64::MAX);
                let mut hi = DVec2::splat(f64::MIN);
                for th in thetas.iter() {
                    lo = lo.min((b.min - *th) / *alpha + *half);
                    hi = hi.max((b.max - *th) / *alpha + *half);
                }
                (lo - 1.0, hi + 1.0, *width, *height)
            }
            View::Wide {
                cal, width, height, ..
            } => {
                let c = b.centre();
                let pts = [
                    b.min,
                    b.max,
                    DVec2::new(b.min.x, b.max.y),
                    DVec2::new(b.max.x, b.min.y),
                    DVec2::new(c.x, b.min.y),
                    DVec2::new(c.x, b.max.y),
                    DVec2::new(b.min.x, c.y),
                    DVec2::new(b.max.x, c.y),
                ];
                let px: Vec<DVec2> = pts.iter().map(|&p| cal.gaze_to_wide(p)).collect();
                let lo = px.iter().fold(DVec2::splat(f64::MAX), |a, &p| a.min(p));
                let hi = px.iter().fold(DVec2::splat(f64::MIN), |a, &p| a.max(p));
                (lo - 2.0, hi + 2.0, *width, *height)
            }
        };
        let x0 = lo.x.floor().max(0.0) as usize;
        let y0 = lo.y.floor().max(0.0) as usize;
        let x1 = (hi.x.ceil().max(0.0) as usize).min(width);
        let y1 = (hi.y.ceil().max(0.0) as usize).min(height);
        (x0 < x1 && y0 < y1).then_some((x0, y0, x1, y1))
    }
}
