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

mod paint;
mod sensor;
#[cfg(test)]
mod tests;
mod view;

use super::world::{World, hash3, paint_world};
use glam::DVec2;
use paint::{Paint, draw_thing, rgbf};
use saccade_components::rig::RigDescription;
use saccade_components::scene::PreparedShape as Prepared;
use saccade_components::{
    CameraTiming, Frame, GazeBox, MirrorModel, MirrorMove, RigDuration, RigTime, Scene,
    SearchOptics, WideCalibration,
};
pub use sensor::SensorModel;
use sensor::{add_noise, binomial_blur, gaussian_table, quantise};
use std::cell::RefCell;
use view::View;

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
