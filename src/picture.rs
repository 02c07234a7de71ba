//! Pictures a run leaves for people: PNG files, ground-truth boxes and the
//! search frame's footprint over the panorama, and the run's snapshot
//! (regions, the PPM's heat, the gazes and the targets on the panorama).

use crate::error::{Error, Result};
use crate::sim::{SceneRenderer, truth_at};
use crate::source::rig::History;
use glam::DVec2;
use saccade_components::search::{PpmGrid, Region, Target};
use saccade_components::{Frame, GazeBox};
use std::path::Path;

const VISIBLE: [u8; 3] = [40, 230, 60];
const HIDDEN: [u8; 3] = [255, 150, 20];
const FOOTPRINT: [u8; 3] = [40, 220, 255];

pub fn overlay_wide_truth(r: &SceneRenderer, frame: &mut Frame, gaze: Option<DVec2>) {
    let t = frame.exposure_start.as_secs_f64();
    let to_px = |b: GazeBox| {
        let corners = [
            b.min,
            b.max,
            DVec2::new(b.min.x, b.max.y),
            DVec2::new(b.max.x, b.min.y),
        ];
        GazeBox::enclosing(corners.map(|c| r.wide.gaze_to_wide(c))).expect("four corners")
    };
    for truth in truth_at(&r.scene, t) {
        let colour = if truth.visible_fraction > 0.5 {
            VISIBLE
        } else {
            HIDDEN
        };
        draw_box(frame, to_px(truth.gaze_box).expanded(1.0), colour);
    }
    if let Some(g) = gaze {
        draw_box(frame, to_px(r.optics.footprint(g)), FOOTPRINT);
    }
}

pub fn overlay_search_truth(r: &SceneRenderer, frame: &mut Frame, gaze: DVec2) {
    let t = frame.exposure_start.as_secs_f64();
    for truth in truth_at(&r.scene, t) {
        let b = truth.gaze_box;
        let px = GazeBox::new(
            r.optics.gaze_to_pixel(gaze, b.min),
            r.optics.gaze_to_pixel(gaze, b.max),
        );
        let colour = if truth.visible_fraction > 0.5 {
            VISIBLE
        } else {
            HIDDEN
        };
        draw_box(frame, px, colour);
    }
}

/// A one-pixel outline of a box given in continuous pixel coordinates.
pub fn draw_box(frame: &mut Frame, b: GazeBox, colour: [u8; 3]) {
    let (w, h) = (frame.width as i64, frame.height as i64);
    let (x0, y0) = (b.min.x.floor() as i64, b.min.y.floor() as i64);
    let (x1, y1) = (b.max.x.ceil() as i64 - 1, b.max.y.ceil() as i64 - 1);
    if x1 < 0 || y1 < 0 || x0 >= w || y0 >= h {
        return;
    }
    let mut put = |x: i64, y: i64| {
        if (0..w).contains(&x) && (0..h).contains(&y) {
            let i = 3 * (y * w + x) as usize;
            frame.rgb[i..i + 3].copy_from_slice(&colour);
        }
    };
    for x in x0..=x1 {
        put(x, y0);
        put(x, y1);
    }
    for y in y0..=y1 {
        put(x0, y);
        put(x1, y);
    }
}

pub fn write_png(path: &Path, frame: &Frame) -> Result<()> {
    image::save_buffer_with_format(
        path,
        &frame.rgb,
        frame.width,
        frame.height,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(|e| Error::Write {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// Particles by stage (yellow where they found something), ground truth
/// (white) and the output targets (green if they match, red if not) over
/// the tinted panorama.
pub fn snapshot(
    r: &crate::sim::SceneRenderer,
    mut pano: Frame,
    history: &History,
    targets: &[Target],
) -> Frame {
    let to_px = |g: DVec2| r.wide.gaze_to_wide(g);
    let boxed = |b: GazeBox| GazeBox::new(to_px(b.min), to_px(b.max));
    let stages = history.particles.iter().map(|p| p.0).max().unwrap_or(0) + 1;
    for &(stage, g, found) in &history.particles {
        let hue = stage as f64 / stages as f64;
        let colour = if found {
            [255, 255, 0]
        } else {
            hue_colour(hue)
        };
        let p = to_px(g);
        for d in -2i64..=2 {
            put(&mut pano, p.x as i64 + d, p.y as i64, colour);
            put(&mut pano, p.x as i64, p.y as i64 + d, colour);
        }
    }
    for t in &r.scene.targets {
        draw_outline(
            &mut pano,
            boxed(t.gaze_box_at(0.0)).expanded(1.0),
            [255, 255, 255],
        );
    }
    for t in targets {
        let matched = r
            .scene
            .targets
            .iter()
            .any(|g| g.gaze_box_at(t.last_seen.as_secs_f64()).iou(&t.bbox) >= 0.5);
        let colour = if matched {
            [40, 230, 60]
        } else {
            [255, 40, 40]
        };
        draw_outline(&mut pano, boxed(t.bbox).expanded(2.0), colour);
    }
    pano
}

/// Tints each map cell by its region's label and reddens it by its share
/// of the PPM's stage-0 mass (the heat map).
pub fn paint_map(
    r: &crate::sim::SceneRenderer,
    pano: &mut Frame,
    grid: &PpmGrid,
    regions: &[Region],
) {
    let peak = grid.prior.iter().copied().fold(0.0, f64::max);
    if peak <= 0.0 {
        return;
    }
    let mut label = vec![None; grid.gaze.len()];
    for reg in regions {
        for &c in &reg.cells {
            label[c as usize] = Some(reg.label);
        }
    }
    for (c, g) in grid.gaze.iter().enumerate() {
        let p = r.wide.gaze_to_wide(*g);
        let tint = label[c].map_or([0.0; 3], |l| {
            let rgb = crate::sim::world::label_colour(l).0;
            [rgb[0] as f64, rgb[1] as f64, rgb[2] as f64]
        });
        let heat = (grid.prior[c] / peak).sqrt();
        for dy in -2i64..2 {
            for dx in -2i64..2 {
                let (x, y) = (p.x as i64 + dx, p.y as i64 + dy);
                if x < 0 || y < 0 || x as u32 >= pano.width || y as u32 >= pano.height {
                    continue;
                }
                let i = 3 * (y as usize * pano.width as usize + x as usize);
                for (k, (px, t)) in pano.rgb[i..i + 3].iter_mut().zip(tint).enumerate() {
                    let v = *px as f64 * 0.7 + t * 0.3;
                    let hot = if k == 0 { 255.0 } else { 0.0 };
                    *px = (v * (1.0 - 0.5 * heat) + hot * 0.5 * heat).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

fn hue_colour(h: f64) -> [u8; 3] {
    let x = (h * 6.0) % 6.0;
    let f = |k: f64| {
        let v = (1.0 - ((x - k).rem_euclid(6.0) - 3.0).abs()).clamp(0.0, 1.0);
        (80.0 + 175.0 * v) as u8
    };
    [f(0.0), f(2.0), f(4.0)]
}

fn put(f: &mut Frame, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < f.width && (y as u32) < f.height {
        let i = 3 * (y as usize * f.width as usize + x as usize);
        f.rgb[i..i + 3].copy_from_slice(&c);
    }
}

fn draw_outline(f: &mut Frame, b: GazeBox, c: [u8; 3]) {
    let (x0, y0, x1, y1) = (
        b.min.x as i64,
        b.min.y as i64,
        b.max.x as i64,
        b.max.y as i64,
    );
    for x in x0..=x1 {
        put(f, x, y0, c);
        put(f, x, y1, c);
    }
    for y in y0..=y1 {
        put(f, x0, y, c);
        put(f, x1, y, c);
    }
}
