//! Drawing a target, distractor or occluder into a frame: each shape's
//! paint (a car's body, windows and shading; a tree's canopy; a sign), its
//! edge anti-aliased by coverage, averaged over the exposure's time and
//! pixel sub-samples.

use super::super::world::hash3;
use super::view::View;
use glam::DVec2;
use saccade_components::scene::PreparedShape as Prepared;
use saccade_components::{DistractorKind, GazeBox, OccluderKind};

/// Something drawn over the ground, with its colours decided.
pub(super) enum Paint {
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
pub(super) fn draw_thing(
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
pub(super) fn coverage(sd: f64, foot: f64) -> f32 {
    (0.5 - sd / foot).clamp(0.0, 1.0) as f32
}

#[inline]
pub(super) fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    [c[0] * k, c[1] * k, c[2] * k]
}

/// Coverage and colour of a thing at gaze `g`.
#[inline]
pub(super) fn paint_at(
    paint: &Paint,
    shape: &Prepared,
    g: DVec2,
    foot: f64,
    seed: u64,
) -> (f32, [f32; 3]) {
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
pub(super) fn paint_car(local: DVec2, half: DVec2, body: [f32; 3], shade: f32) -> [f32; 3] {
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

pub(super) fn rgbf(c: [u8; 3]) -> [f32; 3] {
    [c[0] as f32, c[1] as f32, c[2] as f32]
}
