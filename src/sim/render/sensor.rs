//! What the optics and the sensor do to a rendered frame: a binomial blur,
//! read and shot noise from a seeded table, quantisation to 8 bits.

use serde::{Deserialize, Serialize};

/// A camera's optics and sensor: blur and noise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorModel {
    /// Passes of a 3×3 binomial blur (σ ≈ 0.7 px each).
    pub blur_passes: u32,
    /// Read noise, DN.
    pub read_noise: f32,
    /// Shot noise: variance grows by this many DN² per DN of signal.
    pub shot_gain: f32,
}

impl SensorModel {
    /// The search camera: short exposures, so noisier.
    pub const SEARCH: SensorModel = SensorModel {
        blur_passes: 1,
        read_noise: 3.0,
        shot_gain: 0.10,
    };
    pub const WIDE: SensorModel = SensorModel {
        blur_passes: 1,
        read_noise: 2.0,
        shot_gain: 0.05,
    };
    /// No blur, no noise: for tests and ground-truth overlays.
    pub const IDEAL: SensorModel = SensorModel {
        blur_passes: 0,
        read_noise: 0.0,
        shot_gain: 0.0,
    };
}

use crate::sim::world::hash3;

/// Normal deviates in the noise table; rows read contiguous runs of it.
pub(super) const GAUSS_TABLE: usize = 1 << 18;

/// One pass of the separable [1 2 1]/4 blur, edges clamped, in place.
pub(super) fn binomial_blur(img: &mut [f32], w: usize, h: usize) {
    let stride = 3 * w;
    if w < 2 || h < 2 {
        return;
    }
    let mut line = vec![0f32; stride + 6];
    for row in img.chunks_exact_mut(stride) {
        line[3..3 + stride].copy_from_slice(row);
        line.copy_within(3..6, 0);
        line.copy_within(stride..stride + 3, stride + 3);
        let (l, m, r) = (&line[..stride], &line[3..3 + stride], &line[6..6 + stride]);
        for (((o, &a), &b), &c) in row.iter_mut().zip(l).zip(m).zip(r) {
            *o = 0.25 * a + 0.5 * b + 0.25 * c;
        }
    }
    let mut prev = img[..stride].to_vec();
    let mut cur = vec![0f32; stride];
    for y in 0..h {
        cur.copy_from_slice(&img[y * stride..(y + 1) * stride]);
        let (head, tail) = img.split_at_mut((y + 1) * stride);
        let out = &mut head[y * stride..];
        let next: &[f32] = if y + 1 < h { &tail[..stride] } else { &cur };
        for (((o, &a), &b), &c) in out.iter_mut().zip(&prev).zip(&cur).zip(next) {
            *o = 0.25 * a + 0.5 * b + 0.25 * c;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
}

/// A table of standard normal deviates (Box–Muller on a hash stream).
pub(super) fn gaussian_table(seed: u64) -> Vec<f32> {
    (0..GAUSS_TABLE / 2)
        .flat_map(|i| {
            let u1 = (hash3(seed, 0x6A55, i as u64) as f64 + 1.0) / (u32::MAX as f64 + 2.0);
            let u2 = hash3(seed, 0x6A56, i as u64) as f64 / (u32::MAX as f64 + 1.0);
            let r = (-2.0 * u1.ln()).sqrt();
            let phi = std::f64::consts::TAU * u2;
            [(r * phi.cos()) as f32, (r * phi.sin()) as f32]
        })
        .collect()
}

/// Read noise plus shot noise, `σ² = read² + gain·I`, each row reading a
/// contiguous run of the table from a frame- and row-seeded offset.
pub(super) fn add_noise(img: &mut [f32], w: usize, sensor: &SensorModel, seed: u64, gauss: &[f32]) {
    let read2 = sensor.read_noise * sensor.read_noise;
    let gain = sensor.shot_gain;
    let span = GAUSS_TABLE - 3 * w;
    for (y, row) in img.chunks_exact_mut(3 * w).enumerate() {
        let offset = hash3(seed, y as u64, 0x0FF5E7) as usize % span;
        for (v, &n) in row.iter_mut().zip(&gauss[offset..offset + 3 * w]) {
            *v += (read2 + gain * v.max(0.0)).sqrt() * n;
        }
    }
}

/// Rounds to 8 bits; float-to-int casts saturate at 0 and 255.
pub(super) fn quantise(img: &[f32]) -> Vec<u8> {
    img.iter()
        .map(|v| (v.clamp(0.0, 255.0) + 0.5) as u8)
        .collect()
}
