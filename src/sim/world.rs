//! The scene's ground, painted once into gaze-space rasters.
//!
//! Ground regions do not move, so they are painted once per scene into a
//! raster at the search camera's resolution (one raster pixel per search
//! pixel): a search frame is then a translated, bilinearly sampled window of
//! it, which keeps a 224×224 render well under a millisecond. A 4×4
//! box-filtered copy at about the wide camera's resolution serves the
//! panorama without aliasing. Moving and overlying things (targets,
//! occluders, distractors) are drawn per frame by `render`.

use glam::DVec2;
use saccade_components::{GazeBox, Label, Rgb, Scene};

/// An RGB raster in gaze space: pixel `(i, j)` has its centre at
/// `origin + deg_per_px · (i, j)`.
pub struct Raster {
    pub width: usize,
    pub height: usize,
    pub origin: DVec2,
    pub deg_per_px: f64,
    pub rgb: Vec<u8>,
}

impl Raster {
    /// Continuous raster coordinates of a gaze (integers are pixel centres).
    pub fn coords(&self, g: DVec2) -> DVec2 {
        (g - self.origin) / self.deg_per_px
    }

    /// Bilinear sample at continuous coordinates, clamped to the edges.
    #[inline]
    pub fn sample(&self, c: DVec2) -> [f32; 3] {
        let fx = c.x.clamp(0.0, (self.width - 1) as f64);
        let fy = c.y.clamp(0.0, (self.height - 1) as f64);
        let (i0, j0) = (fx as usize, fy as usize);
        let (i1, j1) = ((i0 + 1).min(self.width - 1), (j0 + 1).min(self.height - 1));
        let (wx, wy) = ((fx - i0 as f64) as f32, (fy - j0 as f64) as f32);
        let at = |i: usize, j: usize, k: usize| self.rgb[3 * (j * self.width + i) + k] as f32;
        let mut out = [0.0; 3];
        for (k, o) in out.iter_mut().enumerate() {
            let top = at(i0, j0, k) * (1.0 - wx) + at(i1, j0, k) * wx;
            let bottom = at(i0, j1, k) * (1.0 - wx) + at(i1, j1, k) * wx;
            *o = top * (1.0 - wy) + bottom * wy;
        }
        out
    }
}

/// The painted ground at two resolutions.
pub struct World {
    /// One pixel per search pixel.
    pub fine: Raster,
    /// 4×4 box-filtered `fine`, for the panorama.
    pub coarse: Raster,
    /// The ground label under each `coarse` pixel centre (ground truth for
    /// scoring a segmenter).
    pub coarse_labels: Vec<Label>,
}

/// The base colour of each label.
pub fn label_colour(label: Label) -> Rgb {
    Rgb(match label {
        Label::Road => [92, 92, 96],
        Label::Sidewalk => [166, 162, 154],
        Label::Parking => [74, 74, 80],
        Label::Grass => [78, 124, 54],
        Label::Tree => [40, 80, 38],
        Label::Building => [148, 124, 106],
        Label::Water => [54, 88, 122],
        Label::Sky => [172, 200, 228],
        Label::Floor => [164, 124, 84],
        Label::Wall => [214, 208, 194],
        Label::Furniture => [104, 74, 54],
    })
}

/// Texture strength per label: (fine grain, coarse blotches), in DN.
fn texture(label: Label) -> (f32, f32) {
    match label {
        Label::Road | Label::Parking => (9.0, 7.0),
        Label::Sidewalk => (7.0, 6.0),
        Label::Grass => (20.0, 16.0),
        Label::Tree => (26.0, 20.0),
        Label::Building => (6.0, 10.0),
        Label::Water => (4.0, 12.0),
        Label::Sky => (1.5, 6.0),
        Label::Floor => (6.0, 8.0),
        Label::Wall => (3.0, 4.0),
        Label::Furniture => (5.0, 6.0),
    }
}

/// A fast, well-mixed 32-bit hash of three integers.
#[inline]
pub fn hash3(a: u64, b: u64, c: u64) -> u32 {
    let mut h = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add(c.wrapping_mul(0x1656_67B1_9E37_79F9));
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 16) as u32
}

/// Value noise on a grid of `cell` pixels, in [−1, 1].
struct ValueNoise {
    cell: usize,
    cols: usize,
    values: Vec<f32>,
}

impl ValueNoise {
    fn new(seed: u64, salt: u64, width: usize, height: usize, cell: usize) -> Self {
        let cols = width / cell + 2;
        let rows = height / cell + 2;
        let values = (0..rows * cols)
            .map(|i| {
                let h = hash3(seed, salt, i as u64);
                h as f32 / u32::MAX as f32 * 2.0 - 1.0
            })
            .collect();
        ValueNoise { cell, cols, values }
    }

    #[inline]
    fn at(&self, x: usize, y: usize) -> f32 {
        let (cx, cy) = (x / self.cell, y / self.cell);
        let inv = 1.0 / self.cell as f32;
        let (fx, fy) = ((x % self.cell) as f32 * inv, (y % self.cell) as f32 * inv);
        let v = |i: usize, j: usize| self.values[j * self.cols + i];
        let top = v(cx, cy) * (1.0 - fx) + v(cx + 1, cy) * fx;
        let bottom = v(cx, cy + 1) * (1.0 - fx) + v(cx + 1, cy + 1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// A polygon ready for scanline filling.
struct Fill {
    label: Label,
    colour: Rgb,
    tinted: bool,
    points: Vec<DVec2>,
    v_min: f64,
    v_max: f64,
}

/// Which region paints each pixel of one raster row; `None` is background.
fn row_paint(fills: &[Fill], v: f64, origin_h: f64, res: f64, out: &mut [Option<u16>]) {
    out.fill(None);
    let mut xs: Vec<f64> = Vec::with_capacity(16);
    for (index, fill) in fills.iter().enumerate() {
        if v < fill.v_min || v > fill.v_max {
            continue;
        }
        xs.clear();
        let n = fill.points.len();
        for e in 0..n {
            let (a, b) = (fill.points[e], fill.points[(e + 1) % n]);
            if (a.y <= v) != (b.y <= v) {
                xs.push(a.x + (v - a.y) / (b.y - a.y) * (b.x - a.x));
            }
        }
        xs.sort_by(f64::total_cmp);
        for pair in xs.chunks_exact(2) {
            // Pixel i is inside when its centre origin_h + res·i is in the span.
            let i0 = ((pair[0] - origin_h) / res).ceil().max(0.0) as usize;
            let i1 = (((pair[1] - origin_h) / res).floor() + 1.0).max(0.0) as usize;
            let i1 = i1.min(out.len());
            if i0 < i1 {
                out[i0..i1].fill(Some(index as u16));
            }
        }
    }
}

/// Paints the scene's ground over `extent` at `deg_per_px`.
pub fn paint_world(scene: &Scene, extent: GazeBox, deg_per_px: f64) -> World {
    let width = ((extent.size().x / deg_per_px).ceil() as usize).max(8) / 4 * 4;
    let height = ((extent.size().y / deg_per_px).ceil() as usize).max(8) / 4 * 4;
    let origin = extent.min + DVec2::splat(deg_per_px * 0.5);
    let fills: Vec<Fill> = scene
        .regions
        .iter()
        .map(|r| {
            let points: Vec<DVec2> = r.polygon.iter().map(|&p| DVec2::from(p)).collect();
            let (v_min, v_max) = points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                (lo.min(p.y), hi.max(p.y))
            });
            Fill {
                label: r.label,
                colour: r.tint.unwrap_or_else(|| label_colour(r.label)),
                tinted: r.tint.is_some(),
                points,
                v_min,
                v_max,
            }
        })
        .collect();
    let background = Fill {
        label: scene.background,
        colour: label_colour(scene.background),
        tinted: false,
        points: Vec::new(),
        v_min: 0.0,
        v_max: 0.0,
    };
    let blotches = ValueNoise::new(scene.seed, 1, width, height, 40);
    let patches = ValueNoise::new(scene.seed, 2, width, height, 160);
    let mut rgb = vec![0u8; width * height * 3];
    let mut paint = vec![None; width];
    let cw = width / 4;
    let ch = height / 4;
    let mut coarse_labels = vec![scene.background; cw * ch];
    for j in 0..height {
        let v = origin.y + deg_per_px * j as f64;
        row_paint(&fills, v, origin.x, deg_per_px, &mut paint);
        let row = &mut rgb[3 * j * width..3 * (j + 1) * width];
        for (i, p) in paint.iter().enumerate() {
            let fill = p.map_or(&background, |k| &fills[k as usize]);
            let colour = ground_colour(fill, scene.seed, i, j, &blotches, &patches);
            row[3 * i..3 * i + 3].copy_from_slice(&colour);
        }
        if j % 4 == 1 {
            for (ci, label) in coarse_labels[(j / 4) * cw..(j / 4 + 1) * cw]
                .iter_mut()
                .enumerate()
            {
                let fill = paint[4 * ci + 1].map_or(&background, |k| &fills[k as usize]);
                *label = fill.label;
            }
        }
    }
    let fine = Raster {
        width,
        height,
        origin,
        deg_per_px,
        rgb,
    };
    let coarse = downsample4(&fine);
    World {
        fine,
        coarse,
        coarse_labels,
    }
}

/// One ground pixel: the fill's colour, textured by label.
#[inline]
fn ground_colour(
    fill: &Fill,
    seed: u64,
    i: usize,
    j: usize,
    blotches: &ValueNoise,
    patches: &ValueNoise,
) -> [u8; 3] {
    let (fine_amp, coarse_amp) = texture(fill.label);
    let grain = hash3(seed, i as u64, j as u64);
    let fine = ((grain & 0xFF) as f32 / 255.0 - 0.5) * 2.0 * fine_amp;
    let coarse = (0.65 * blotches.at(i, j) + 0.35 * patches.at(i, j)) * coarse_amp;
    let mut gain = 1.0f32;
    let mut offset = fine + coarse;
    if !fill.tinted {
        match fill.label {
            // Windows in rows and columns.
            Label::Building if (i % 46) > 12 && (i % 46) < 32 && (j % 52) > 14 && (j % 52) < 36 => {
                gain = 0.55;
            }
            // Planks with a dark seam every 16 rows and a tone each.
            Label::Floor => {
                let plank = (j / 16) as u64;
                let tone = (hash3(seed, 7, plank) & 0xFF) as f32 / 255.0 - 0.5;
                offset += tone * 18.0;
                if j.is_multiple_of(16) {
                    gain = 0.7;
                }
            }
            Label::Water => offset += ((j as f32 * 0.35 + coarse * 0.3).sin()) * 5.0,
            Label::Sky => offset += j as f32 * 0.004,
            _ => {}
        }
    }
    let c = fill.colour.0;
    let px = |k: usize| (c[k] as f32 * gain + offset).clamp(0.0, 255.0) as u8;
    [px(0), px(1), px(2)]
}

/// A 4×4 box filter: the wide camera's view of the ground.
fn downsample4(fine: &Raster) -> Raster {
    let (w, h) = (fine.width / 4, fine.height / 4);
    let mut rgb = vec![0u8; w * h * 3];
    let mut acc = vec![0u32; w * 3];
    for cj in 0..h {
        acc.fill(0);
        for dj in 0..4 {
            let row = &fine.rgb[3 * (4 * cj + dj) * fine.width..];
            for ci in 0..w {
                for di in 0..4 {
                    let s = 3 * (4 * ci + di);
                    acc[3 * ci] += row[s] as u32;
                    acc[3 * ci + 1] += row[s + 1] as u32;
                    acc[3 * ci + 2] += row[s + 2] as u32;
                }
            }
        }
        for (o, a) in rgb[3 * cj * w..3 * (cj + 1) * w].iter_mut().zip(&acc) {
            *o = ((a + 8) / 16) as u8;
        }
    }
    Raster {
        width: w,
        height: h,
        origin: fine.origin + DVec2::splat(1.5 * fine.deg_per_px),
        deg_per_px: 4.0 * fine.deg_per_px,
        rgb,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use saccade_components::{FieldOfRegard, Region};

    fn square_scene() -> Scene {
        Scene {
            name: "square".into(),
            seed: 3,
            field: FieldOfRegard::default(),
            background: Label::Grass,
            regions: vec![Region {
                label: Label::Road,
                polygon: vec![[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]],
                tint: None,
            }],
            targets: vec![],
            occluders: vec![],
            distractors: vec![],
        }
    }

    #[test]
    fn regions_land_where_their_polygons_are() {
        let extent = GazeBox::new(DVec2::splat(-2.0), DVec2::splat(2.0));
        let world = paint_world(&square_scene(), extent, 0.01);
        let label_at = |g: DVec2| {
            let c = world.coarse.coords(g).round();
            world.coarse_labels[c.y as usize * world.coarse.width + c.x as usize]
        };
        assert_eq!(label_at(DVec2::ZERO), Label::Road);
        assert_eq!(label_at(DVec2::new(1.5, 0.0)), Label::Grass);
        // Road is grey, grass is green: the painted pixels say so too.
        let road = world.fine.sample(world.fine.coords(DVec2::ZERO));
        let grass = world.fine.sample(world.fine.coords(DVec2::new(1.5, 1.5)));
        assert!((road[0] - road[1]).abs() < 30.0);
        assert!(grass[1] > grass[0] + 20.0);
    }
}
