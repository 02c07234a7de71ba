//! Rendering the two cameras' views of a scene at any gaze and rig time.
//!
//! Ground comes from the pre-painted [`World`] rasters; targets, distractors
//! and occluders are drawn per frame from their shapes, at their poses during
//! the exposure, with anti-aliased edges. The mirror's or a target's motion
//! during the exposure is integrated by sub-sampling the exposure in time
//! (motion blur). Then optics (a binomial blur) and the sensor (read and shot
//! noise, seeded by the frame) finish the frame. Everything is a pure
//! function of the scene, the pointing and the rig time, so a frame can be
//! rendered again and comes out identical.

use super::world::{World, hash3, paint_world};
use glam::DVec2;
use saccade_components::scene::PreparedShape as Prepared;
use saccade_components::rig::RigDescription;
use saccade_components::{
    CameraTiming, DistractorKind, MirrorModel, Frame, GazeBox, MirrorMove, OccluderKind, RigDuration, RigTime, Scene,
    SearchOptics, WideCalibration,
};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;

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

/// Everything needed to render a scene: the painted ground, both cameras'
/// geometry and sensors.
pub struct SceneRenderer {
    pub scene: Scene,
    pub world: World,
    pub wide: WideCalibration,
    pub optics: SearchOptics,
    pub search_sensor: SensorModel,
    pub wide_sensor: SensorModel,
    /// Gaze of every wide pixel centre.
    wide_lut: Vec<[f32; 2]>,
    gauss: Vec<f32>,
}

/// Normal deviates in the noise table; rows read contiguous runs of it.
const GAUSS_TABLE: usize = 1 << 18;

impl SceneRenderer {
    /// Paints `scene` for these cameras. The sizes must have passed
    /// [`check_world`](saccade_components::rig::check_world) (every
    /// description from outside does, in `RigDescription::validate` or the
    /// rig file's checks): the world raster is as large as they say.
    pub fn new(scene: Scene, wide: WideCalibration, optics: SearchOptics) -> Self {
        let extent = saccade_components::rig::world_extent(&scene.field, &wide, &optics);
        let world = paint_world(&scene, extent, optics.alpha_deg_per_px);
        let wide_lut = (0..wide.height)
            .flat_map(|v| (0..wide.width).map(move |u| (u, v)))
            .map(|(u, v)| {
                let g = wide.wide_to_gaze(DVec2::new(u as f64 + 0.5, v as f64 + 0.5));
                [g.x as f32, g.y as f32]
            })
            .collect();
        SceneRenderer {
            gauss: gaussian_table(scene.seed),
            scene,
            world,
            wide,
            optics,
            search_sensor: SensorModel::SEARCH,
            wide_sensor: SensorModel::WIDE,
            wide_lut,
        }
    }

    /// The simulated rig that renders this scene: the paper's mirror and
    /// cameras with these optics.
    pub fn rig_description(&self) -> RigDescription {
        RigDescription {
            optics: self.optics,
            wide: self.wide.clone(),
            mirror: MirrorModel {
                limits: self.scene.field,
                ..Default::default()
            },
            search_timing: CameraTiming::SEARCH,
            wide_timing: CameraTiming::WIDE,
            field: self.scene.field,
        }
    }

    /// A search frame exposed from `start` for `exposure` while the mirror
    /// does `pointing`.
    pub fn render_search(
        &self,
        pointing: &MirrorMove,
        start: RigTime,
        exposure: RigDuration,
        sequence: u64,
    ) -> Frame {
        let (w, h) = (self.optics.width as usize, self.optics.height as usize);
        let alpha = self.optics.alpha_deg_per_px;
        let sweep = pointing.position_at(start + exposure) - pointing.position_at(start);
        let k = subsamples(sweep.length() / alpha);
        let thetas: Vec<DVec2> = (0..k)
            .map(|i| pointing.position_at(sub_time(start, exposure, i, k)))
            .collect();
        with_scratch(w * h * 3, |img| {
            for theta in &thetas {
                self.accumulate_search_ground(img, *theta, 1.0 / k as f32);
            }
            let view = View::Search {
                thetas: &thetas,
                alpha,
                half: self.optics.half_size(),
                width: w,
                height: h,
            };
            self.draw_things(img, &view, start, exposure);
            let seed = hash3(self.scene.seed ^ 0x5EA4C4, start.0, sequence) as u64;
            let frame = Frame {
                width: w as u32,
                height: h as u32,
                rgb: Vec::new(),
                exposure_start: start,
                exposure,
                gaze: thetas[0],
                sequence,
                device_time_ns: None,
            };
            self.finish(img, frame, &self.search_sensor, seed)
        })
    }

    /// The panorama exposed from `start` for `exposure`.
    pub fn render_wide(&self, start: RigTime, exposure: RigDuration, sequence: u64) -> Frame {
        let (w, h) = (self.wide.width as usize, self.wide.height as usize);
        with_scratch(w * h * 3, |img| {
            let coarse = &self.world.coarse;
            for (px, g) in img.chunks_exact_mut(3).zip(&self.wide_lut) {
                let c = coarse.coords(DVec2::new(g[0] as f64, g[1] as f64));
                px.copy_from_slice(&coarse.sample(c));
            }
            let view = View::Wide {
                lut: &self.wide_lut,
                cal: &self.wide,
                width: w,
                height: h,
            };
            self.draw_things(img, &view, start, exposure);
            let seed = hash3(self.scene.seed ^ 0x3ADE, start.0, sequence) as u64;
            let frame = Frame {
                width: w as u32,
                height: h as u32,
                rgb: Vec::new(),
                exposure_start: start,
                exposure,
                gaze: DVec2::from(self.wide.axis_gaze),
                sequence,
                device_time_ns: None,
            };
            self.finish(img, frame, &self.wide_sensor, seed)
        })
    }

    /// Adds `weight` × the ground seen at mirror gaze `theta`.
    fn accumulate_search_ground(&self, img: &mut [f32], theta: DVec2, weight: f32) {
        let (w, h) = (self.optics.width as usize, self.optics.height as usize);
        let fine = &self.world.fine;
        let alpha = self.optics.alpha_deg_per_px;
        let step = alpha / fine.deg_per_px;
        let first = self.optics.refine_to_gaze(theta, DVec2::new(0.5, 0.5));
        let c0 = fine.coords(first);
        let unit_step = (step - 1.0).abs() < 1e-9;
        for y in 0..h {
            let cy = c0.y + step * y as f64;
            let row = &mut img[3 * y * w..3 * (y + 1) * w];
            let interior = cy >= 0.0
                && cy < (fine.height - 1) as f64
                && c0.x >= 0.0
                && c0.x + step * w as f64 + 1.0 < (fine.width - 1) as f64;
            if unit_step && interior {
                sample_row_unit_step(fine, c0.x, cy, row, weight);
            } else {
                for (x, px) in row.chunks_exact_mut(3).enumerate() {
                    let s = fine.sample(DVec2::new(c0.x + step * x as f64, cy));
                    for c in 0..3 {
                        px[c] += s[c] * weight;
                    }
                }
            }
        }
    }

    /// Distractors, then targets, then occluders, each anti-aliased and
    /// motion-blurred over the exposure.
    fn draw_things(&self, img: &mut [f32], view: &View, start: RigTime, exposure: RigDuration) {
        let seed = self.scene.seed;
        let foot = view.footprint_deg();
        let mirror_k = view.time_samples();
        let t0 = start.as_secs_f64();
        let t1 = (start + exposure).as_secs_f64();
        for d in &self.scene.distractors {
            let shapes = vec![Prepared::new(&d.shape); mirror_k];
            let paint = Paint::Ground(d.kind, rgbf(d.colour.0));
            draw_thing(img, view, &shapes, &paint, d.shape.bounds(), foot, seed);
        }
        for t in &self.scene.targets {
            let (a, b) = (t.gaze_box_at(t0), t.gaze_box_at(t1));
            let moved = (b.centre() - a.centre()).length();
            let bounds = GazeBox::new(a.min.min(b.min), a.max.max(b.max));
            if view.pixel_box(bounds.expanded(foot)).is_none() {
                continue;
            }
            let k = subsamples(moved / foot).max(mirror_k);
            let half = t.extent() * 0.5;
            let shapes: Vec<Prepared> = (0..k)
                .map(|i| {
                    let pose = t.pose_at(t0 + (t1 - t0) * (i as f64 + 0.5) / k as f64);
                    Prepared::rect(pose.centre, pose.heading_deg, half)
                })
                .collect();
            let paint = Paint::Car {
                half,
                body: rgbf(t.colour.0),
                shade: t.shade as f32,
            };
            draw_thing(img, view, &shapes, &paint, bounds, foot, seed);
        }
        for o in &self.scene.occluders {
            let shapes = vec![Prepared::new(&o.shape); mirror_k];
            let paint = Paint::Over(o.kind, rgbf(o.colour.0));
            draw_thing(img, view, &shapes, &paint, o.shape.bounds(), foot, seed);
        }
    }

    /// Optics and sensor, then 8 bits into `frame`.
    fn finish(&self, img: &mut [f32], mut frame: Frame, sensor: &SensorModel, seed: u64) -> Frame {
        let (w, h) = (frame.width as usize, frame.height as usize);
        for _ in 0..sensor.blur_passes {
            binomial_blur(img, w, h);
        }
        if sensor.read_noise > 0.0 || sensor.shot_gain > 0.0 {
            add_noise(img, w, sensor, seed, &self.gauss);
        }
        frame.rgb = quantise(img);
        frame
    }

    /// Gaze of a wide pixel's centre.
    pub fn wide_pixel_gaze(&self, u: u32, v: u32) -> DVec2 {
        let g = self.wide_lut[(v * self.wide.width + u) as usize];
        DVec2::new(g[0] as f64, g[1] as f64)
    }
}

thread_local! {
    /// The frame being rendered, kept between frames: a fresh 600 kB (search)
    /// or 20 MB (panorama) buffer per frame costs more in page faults than
    /// the rendering.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` on a zeroed scratch buffer of `len` floats.
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|cell| {
        let mut buf = cell.borrow_mut();
        buf.clear();
        buf.resize(len, 0.0);
        f(&mut buf)
    })
}

/// Bilinear samples along a row whose raster step is exactly one pixel: the
/// weights are the same for every pixel, so this is four shifted slices
/// blended element by element (and vectorises).
#[inline]
fn sample_row_unit_step(
    fine: &super::world::Raster,
    cx: f64,
    cy: f64,
    row: &mut [f32],
    weight: f32,
) {
    let (i0, j0) = (cx.floor() as usize, cy.floor() as usize);
    let (wx, wy) = ((cx - i0 as f64) as f32, (cy - j0 as f64) as f32);
    let w00 = (1.0 - wx) * (1.0 - wy) * weight;
    let w10 = wx * (1.0 - wy) * weight;
    let w01 = (1.0 - wx) * wy * weight;
    let w11 = wx * wy * weight;
    let n = row.len();
    let base = 3 * (j0 * fine.width + i0);
    let stride = 3 * fine.width;
    let t0 = &fine.rgb[base..base + n];
    let t1 = &fine.rgb[base + 3..base + 3 + n];
    let b0 = &fine.rgb[base + stride..base + stride + n];
    let b1 = &fine.rgb[base + stride + 3..base + stride + 3 + n];
    for ((((o, &a), &b), &c), &d) in row.iter_mut().zip(t0).zip(t1).zip(b0).zip(b1) {
        *o += a as f32 * w00 + b as f32 * w10 + c as f32 * w01 + d as f32 * w11;
    }
}

/// How many time samples a motion of `px` pixels during the exposure needs.
fn subsamples(px: f64) -> usize {
    if px <= 0.5 {
        1
    } else {
        ((px.ceil() as usize) + 1).min(24)
    }
}

fn sub_time(start: RigTime, exposure: RigDuration, i: usize, k: usize) -> RigTime {
    start + RigDuration(exposure.0 * (2 * i as u64 + 1) / (2 * k as u64))
}

/// How a camera sees gaze space.
enum View<'a> {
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
    fn width(&self) -> usize {
        match self {
            View::Search { width, .. } | View::Wide { width, .. } => *width,
        }
    }

    /// Time samples the mirror's motion needs.
    fn time_samples(&self) -> usize {
        match self {
            View::Search { thetas, .. } => thetas.len(),
            View::Wide { .. } => 1,
        }
    }

    /// Degrees one pixel spans (the anti-aliasing width).
    fn footprint_deg(&self) -> f64 {
        match self {
            View::Search { alpha, .. } => *alpha,
            View::Wide { cal, .. } => 1.0 / cal.px_per_deg,
        }
    }

    /// Spatial sub-samples per pixel, as offsets in pixels.
    fn spatial_offsets(&self) -> &'static [(f64, f64)] {
        match self {
            View::Search { .. } => &[(0.0, 0.0)],
            View::Wide { .. } => &[(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)],
        }
    }

    /// Gaze of pixel `(x, y)` offset by `o` pixels, at time sample `k` of `n`.
    #[inline]
    fn gaze(&self, x: usize, y: usize, o: (f64, f64), k: usize, n: usize) -> DVec2 {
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
    fn pixel_box(&self, b: GazeBox) -> Option<(usize, usize, usize, usize)> {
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

/// Something drawn over the ground, with its colours decided.
enum Paint {
    /// Distractors: painted on or standing on the ground.
    Ground(DistractorKind, [f32; 3]),
    Car {
        half: DVec2,
        body: [f32; 3],
        shade: f32,
    },
    /// Occluders: in front of everything.
    Over(OccluderKind, [f32; 3]),
}

/// Draws one thing into `img` with coverage-weighted averaging over time and
/// pixel sub-samples.
fn draw_thing(
    img: &mut [f32],
    view: &View,
    shapes: &[Prepared],
    paint: &Paint,
    bounds: GazeBox,
    foot: f64,
    seed: u64,
) {
    let Some((x0, y0, x1, y1)) = view.pixel_box(bounds.expanded(foot)) else {
        return;
    };
    let k = shapes.len();
    let offsets = view.spatial_offsets();
    let n = (k * offsets.len()) as f32;
    let width = view.width();
    for y in y0..y1 {
        for x in x0..x1 {
            let mut cover = 0.0f32;
            let mut colour = [0.0f32; 3];
            for (i, shape) in shapes.iter().enumerate() {
                for &o in offsets {
                    let g = view.gaze(x, y, o, i, k);
                    let (a, c) = paint_at(paint, shape, g, foot, seed);
                    if a > 0.0 {
                        cover += a;
                        for ch in 0..3 {
                            colour[ch] += a * c[ch];
                        }
                    }
                }
            }
            if cover <= 0.0 {
                continue;
            }
            let cover = cover / n;
            let px = &mut img[3 * (y * width + x)..3 * (y * width + x) + 3];
            for ch in 0..3 {
                px[ch] = px[ch] * (1.0 - cover) + colour[ch] / n;
            }
        }
    }
}

/// Coverage of a pixel `foot` degrees wide whose centre is `sd` degrees from
/// an edge (negative inside).
#[inline]
fn coverage(sd: f64, foot: f64) -> f32 {
    (0.5 - sd / foot).clamp(0.0, 1.0) as f32
}

#[inline]
fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    [c[0] * k, c[1] * k, c[2] * k]
}

/// Coverage and colour of a thing at gaze `g`.
#[inline]
fn paint_at(paint: &Paint, shape: &Prepared, g: DVec2, foot: f64, seed: u64) -> (f32, [f32; 3]) {
    let a = coverage(shape.signed_distance_within(g, foot), foot);
    if a <= 0.0 {
        return (0.0, [0.0; 3]);
    }
    let c = match *paint {
        Paint::Car { half, body, shade } => paint_car(shape.local(g), half, body, shade),
        Paint::Ground(kind, col) => match (kind, shape) {
            (DistractorKind::Container, Prepared::Rect { half, .. }) => {
                let u = shape.local(g).x / half.x;
                if (u * 7.0).rem_euclid(1.0) < 0.18 {
                    scale(col, 0.78)
                } else {
                    col
                }
            }
            (DistractorKind::Sign, Prepared::Disc { c, r, .. }) => {
                if (g - *c).length() > 0.8 * r {
                    [236.0, 236.0, 236.0]
                } else {
                    col
                }
            }
            (DistractorKind::Patch, _) => return (a * 0.85, col),
            _ => col,
        },
        Paint::Over(kind, col) => match (kind, shape) {
            (OccluderKind::Tree, Prepared::Disc { c, r, .. }) => {
                let rim = ((g - *c).length() / r).min(1.2) as f32;
                let q = (g / 0.02).floor();
                let leaf =
                    (hash3(seed, q.x as i64 as u64, q.y as i64 as u64) & 0xFF) as f32 / 255.0;
                scale(col, (0.70 + 0.55 * leaf) * (1.1 - 0.35 * rim))
            }
            (
                OccluderKind::Pole,
                Prepared::Segment {
                    a: p,
                    half_w,
                    normal,
                    ..
                },
            ) => {
                let across = ((g - *p).dot(*normal) / half_w).clamp(-1.0, 1.0) as f32;
                scale(col, 0.75 + 0.35 * (1.0 - across * across))
            }
            (OccluderKind::Vehicle, Prepared::Rect { half, .. }) => {
                let l = shape.local(g);
                let (u, w) = ((l.x / half.x) as f32, (l.y / half.y) as f32);
                if u > 0.78 && w.abs() < 0.85 {
                    [50.0, 58.0, 66.0]
                } else if w.abs() < 0.35 {
                    scale(col, 1.12)
                } else if u.abs() > 0.95 || w.abs() > 0.93 {
                    scale(col, 0.72)
                } else {
                    col
                }
            }
            (OccluderKind::Box, Prepared::Rect { half, .. }) => {
                let w = shape.local(g).y / half.y;
                if w.abs() < 0.12 {
                    scale(col, 1.25)
                } else {
                    col
                }
            }
            _ => col,
        },
    };
    (a, c)
}

/// A car seen from above at a slant: body with rounded shading, windscreen,
/// roof, rear window, side glass, head- and tail-lights.
#[inline]
fn paint_car(local: DVec2, half: DVec2, body: [f32; 3], shade: f32) -> [f32; 3] {
    let u = (local.x / half.x) as f32;
    let w = (local.y / half.y) as f32;
    let glass = [46.0, 56.0, 70.0];
    let mut c = scale(body, 0.80 + 0.20 * (1.0 - w * w));
    let aw = w.abs();
    if (0.12..0.40).contains(&u) && aw < 0.80 {
        c = scale(glass, 1.0 + 0.6 * (0.40 - u)); // windscreen, brighter at the top
    } else if ((-0.52..-0.32).contains(&u) && aw < 0.75)
        || ((-0.32..0.12).contains(&u) && (0.72..0.88).contains(&aw))
    {
        c = glass; // rear window, side windows
    } else if u > 0.93 && (0.45..0.85).contains(&aw) {
        c = [235.0, 232.0, 205.0];
    } else if u < -0.95 && (0.45..0.85).contains(&aw) {
        c = [185.0, 24.0, 24.0];
    }
    if aw > 0.92 || u.abs() > 0.97 {
        c = scale(c, 0.7);
    }
    scale(c, shade)
}

fn rgbf(c: [u8; 3]) -> [f32; 3] {
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

/// One pass of the separable [1 2 1]/4 blur, edges clamped, in place.
fn binomial_blur(img: &mut [f32], w: usize, h: usize) {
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
fn gaussian_table(seed: u64) -> Vec<f32> {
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
fn add_noise(img: &mut [f32], w: usize, sensor: &SensorModel, seed: u64, gauss: &[f32]) {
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
fn quantise(img: &[f32]) -> Vec<u8> {
    img.iter()
        .map(|v| (v.clamp(0.0, 255.0) + 0.5) as u8)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use saccade_components::{
        CameraTiming, FieldOfRegard, Label, Motion, Rgb, SizeClass, Target, TargetClass,
    };

    fn lone_target_scene(with_target: bool, heading_deg: f64) -> Scene {
        Scene {
            name: "lone".into(),
            seed: 5,
            field: FieldOfRegard::default(),
            background: Label::Road,
            regions: vec![],
            targets: if with_target {
                vec![Target {
                    id: 1,
                    class: TargetClass::Car,
                    size: SizeClass::Medium,
                    scale: 1.0,
                    colour: Rgb([176, 26, 28]),
                    shade: 1.0,
                    motion: Motion::Static {
                        position: [0.31, -0.12],
                        heading_deg,
                    },
                }]
            } else {
                vec![]
            },
            occluders: vec![],
            distractors: vec![],
        }
    }

    fn renderer(scene: Scene) -> SceneRenderer {
        SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default())
    }

    /// Pixels whose bytes differ between two frames.
    fn changed(a: &Frame, b: &Frame) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for y in 0..a.height {
            for x in 0..a.width {
                if a.pixel(x, y) != b.pixel(x, y) {
                    out.push((x, y));
                }
            }
        }
        out
    }

    #[test]
    fn a_lone_target_lands_inside_its_search_frame_box() {
        let with = renderer(lone_target_scene(true, 20.0));
        let without = renderer(lone_target_scene(false, 20.0));
        let theta = DVec2::new(0.2, 0.0);
        let still = MirrorMove::still(theta, RigTime(7_000));
        let e = CameraTiming::SEARCH.exposure();
        let a = with.render_search(&still, RigTime(7_000), e, 3);
        let b = without.render_search(&still, RigTime(7_000), e, 3);
        let gbox = with.scene.targets[0].gaze_box_at(0.007);
        let o = &with.optics;
        // Anti-aliasing (½ px) and one blur pass (1 px) may spill 2 px.
        let px = GazeBox::new(
            o.gaze_to_pixel(theta, gbox.min),
            o.gaze_to_pixel(theta, gbox.max),
        )
        .expanded(2.0);
        let diff = changed(&a, &b);
        let outside: Vec<_> = diff
            .iter()
            .filter(|&&(x, y)| !px.contains(DVec2::new(x as f64 + 0.5, y as f64 + 0.5)))
            .collect();
        assert!(
            outside.is_empty(),
            "{} changed pixels outside the box, e.g. {:?}",
            outside.len(),
            &outside[..outside.len().min(5)]
        );
        // And the target really is there: its outline area, 101 × 43 px.
        assert!(
            diff.len() as f64 > 0.9 * 101.0 * 43.0,
            "only {} pixels changed",
            diff.len()
        );
    }

    #[test]
    fn a_lone_target_lands_inside_its_panorama_box() {
        let with = renderer(lone_target_scene(true, 0.0));
        let without = renderer(lone_target_scene(false, 0.0));
        let e = CameraTiming::WIDE.exposure();
        let a = with.render_wide(RigTime::ZERO, e, 0);
        let b = without.render_wide(RigTime::ZERO, e, 0);
        let gbox = with.scene.targets[0].gaze_box_at(0.0);
        let lo = with.wide.gaze_to_wide(gbox.min);
        let hi = with.wide.gaze_to_wide(gbox.max);
        let px = GazeBox::new(lo, hi).expanded(2.5);
        let diff = changed(&a, &b);
        assert!(
            diff.iter()
                .all(|&(x, y)| px.contains(DVec2::new(x as f64 + 0.5, y as f64 + 0.5)))
        );
        // Small in the panorama: 101 px × 0.008 °/px × 30 px/° ≈ 24 px long.
        let (w, h) = ((hi.x - lo.x), (hi.y - lo.y));
        assert!(
            (w - 24.24).abs() < 0.5 && (h - 10.32).abs() < 0.5,
            "{w} × {h}"
        );
        assert!(diff.len() as f64 > 0.8 * w * h);
    }

    #[test]
    fn renders_are_pure_functions_of_pointing_and_time() {
        let r = renderer(lone_target_scene(true, 0.0));
        let still = MirrorMove::still(DVec2::new(0.3, 0.0), RigTime(1_000_000));
        let e = CameraTiming::SEARCH.exposure();
        let a = r.render_search(&still, RigTime(1_000_000), e, 1);
        let b = r.render_search(&still, RigTime(1_000_000), e, 1);
        let c = r.render_search(&still, RigTime(1_000_000), e, 2);
        assert_eq!(a, b);
        assert_ne!(a.rgb, c.rgb, "another frame gets other sensor noise");
    }

    /// Sum of absolute horizontal differences: falls when the image blurs.
    fn sharpness(f: &Frame) -> f64 {
        let mut s = 0.0;
        for y in 0..f.height {
            for x in 1..f.width {
                s += (f.pixel(x, y)[0] as f64 - f.pixel(x - 1, y)[0] as f64).abs();
            }
        }
        s
    }

    #[test]
    fn a_mirror_moving_during_the_exposure_blurs_the_frame() {
        let mut r = renderer(lone_target_scene(true, 0.0));
        r.search_sensor = SensorModel::IDEAL;
        let e = CameraTiming::SEARCH.exposure();
        let t = RigTime(2_000_000);
        let still = MirrorMove::still(DVec2::new(0.3, -0.1), t);
        // Sweeps 0.2° (25 px) during the exposure.
        let sweeping = MirrorMove {
            from: DVec2::new(0.2, -0.1),
            to: DVec2::new(0.4, -0.1),
            start: t,
            settled: t + e,
        };
        let sharp = sharpness(&r.render_search(&still, t, e, 0));
        let blurred = sharpness(&r.render_search(&sweeping, t, e, 0));
        assert!(blurred < 0.7 * sharp, "sharp {sharp}, blurred {blurred}");
    }

    #[test]
    fn a_fast_target_smears_along_its_motion() {
        let mut scene = lone_target_scene(true, 0.0);
        scene.targets[0].motion = Motion::Path {
            points: vec![[-5.0, -0.12], [5.0, -0.12]],
            speed_dps: 40.0, // 0.032° = 4 px during 0.8 ms
            start_deg: 5.31,
            closed: false,
        };
        let mut r = renderer(scene);
        r.search_sensor = SensorModel::IDEAL;
        let e = CameraTiming::SEARCH.exposure();
        let still = MirrorMove::still(DVec2::new(0.3, -0.12), RigTime::ZERO);
        let f = r.render_search(&still, RigTime::ZERO, e, 0);
        // The front edge row through the centre: a ramp several pixels wide
        // instead of a one-pixel step.
        let y = 112;
        let ramp = (100..224)
            .filter(|&x| {
                let v = f.pixel(x, y)[0] as i32;
                v > 100 && v < 165
            })
            .count();
        assert!(ramp >= 3, "edge ramp of {ramp} px");
    }
}
