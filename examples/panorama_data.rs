//! Renders training tiles for the learned panorama detector
//! (`scripts/train_panorama.py`): 128×128 crops of the wide camera's
//! panorama around each target, on the car-coloured distractors (hard
//! negatives) and at random places, each labelled with the visible extent
//! of every target in it (wide pixels, not clipped to the tile). Two
//! panoramas per scene, at rig time 0 and at a random time, so moving
//! targets are seen in more places. Scene seeds start at 1000, away from
//! the seeds the reports are measured on (0–10) and tuned on (100–115).
//!
//! `cargo run --release --example panorama_data -- OUT_DIR SCENES [FIRST_SEED]`
//! writes `OUT_DIR/images.u8` (N × 128 × 128 × 3) and `OUT_DIR/labels.json`.

use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use saccade::components::{CameraTiming, Frame, RigTime};
use saccade::run::default_renderer;
use saccade::sim::{Knobs, Preset, SceneRenderer, generate, visible_box};
use std::io::Write;

const TILE: i64 = 128;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).expect("OUT_DIR"));
    let scenes: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(120);
    let first: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1000);
    std::fs::create_dir_all(&out).expect("creates OUT_DIR");
    let mut images = std::io::BufWriter::new(std::fs::File::create(out.join("images.u8")).unwrap());
    let mut labels: Vec<Vec<[f64; 4]>> = Vec::new();
    for seed in first..first + scenes {
        let preset = if seed % 3 == 2 {
            Preset::PaperIndoor
        } else {
            Preset::PaperOutdoor
        };
        let scene = generate(preset, seed, &Knobs::default()).expect("preset");
        let r = default_renderer(scene);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for (k, t) in [0.0, rng.random_range(0.3..2.0)].into_iter().enumerate() {
            let at = RigTime((t * 1e9) as u64);
            let pano = r.render_wide(at, CameraTiming::WIDE.exposure(), k as u64);
            let boxes = wide_boxes(&r, t);
            let mut centres: Vec<DVec2> = Vec::new();
            for b in &boxes {
                let c = DVec2::new(b[0] + b[2], b[1] + b[3]) * 0.5;
                for _ in 0..2 {
                    centres.push(c + jitter(&mut rng, 40.0));
                }
            }
            for d in &r.scene.distractors {
                let c = r.wide.gaze_to_wide(d.shape.bounds().centre());
                centres.push(c + jitter(&mut rng, 30.0));
            }
            let field = r.scene.field.as_box();
            for _ in 0..16 {
                let g = DVec2::new(
                    rng.random_range(field.min.x..field.max.x),
                    rng.random_range(field.min.y..field.max.y),
                );
                centres.push(r.wide.gaze_to_wide(g));
            }
            for c in centres {
                let x0 = (c.x as i64 - TILE / 2).clamp(0, pano.width as i64 - TILE);
                let y0 = (c.y as i64 - TILE / 2).clamp(0, pano.height as i64 - TILE);
                write_tile(&mut images, &pano, x0, y0);
                labels.push(tile_labels(&boxes, x0 as f64, y0 as f64));
            }
        }
        eprintln!("scene {seed}: {} tiles so far", labels.len());
    }
    images.flush().unwrap();
    std::fs::write(
        out.join("labels.json"),
        serde_json::to_string(&labels).unwrap(),
    )
    .unwrap();
    println!("{} tiles in {}", labels.len(), out.display());
}

fn jitter(rng: &mut ChaCha8Rng, px: f64) -> DVec2 {
    DVec2::new(rng.random_range(-px..px), rng.random_range(-px..px))
}

/// The visible extent of every target at rig time `t`, in wide pixels.
fn wide_boxes(r: &SceneRenderer, t: f64) -> Vec<[f64; 4]> {
    r.scene
        .targets
        .iter()
        .filter_map(|target| {
            let b = visible_box(&r.scene, target, t)?;
            let corners = [
                b.min,
                b.max,
                DVec2::new(b.min.x, b.max.y),
                DVec2::new(b.max.x, b.min.y),
            ]
            .map(|g| r.wide.gaze_to_wide(g));
            let lo = corners.iter().fold(DVec2::INFINITY, |a, c| a.min(*c));
            let hi = corners.iter().fold(DVec2::NEG_INFINITY, |a, c| a.max(*c));
            let size = hi - lo;
            (size.x >= 1.5 && size.y >= 1.5).then_some([lo.x, lo.y, hi.x, hi.y])
        })
        .collect()
}

/// The boxes with enough of them inside the tile at (x0, y0), in tile pixels.
fn tile_labels(boxes: &[[f64; 4]], x0: f64, y0: f64) -> Vec<[f64; 4]> {
    let t = TILE as f64;
    boxes
        .iter()
        .map(|b| [b[0] - x0, b[1] - y0, b[2] - x0, b[3] - y0])
        .filter(|b| {
            let seen =
                (b[2].min(t) - b[0].max(0.0)).max(0.0) * (b[3].min(t) - b[1].max(0.0)).max(0.0);
            seen >= 0.4 * (b[2] - b[0]) * (b[3] - b[1])
        })
        .collect()
}

fn write_tile(out: &mut impl Write, pano: &Frame, x0: i64, y0: i64) {
    let w = pano.width as usize;
    for y in y0 as usize..(y0 + TILE) as usize {
        let row = (y * w + x0 as usize) * 3;
        out.write_all(&pano.rgb[row..row + TILE as usize * 3])
            .unwrap();
    }
}
