//! Renders training frames for the learned detector
//! (`scripts/train_detector.py`): search frames around each target of many
//! generated scenes and at random gazes, with the visible extent of every
//! target in them as the label (in search pixels, not clipped to the frame,
//! so a cut edge is learnt as uncertain), and frames on the scenes'
//! car-coloured distractors as hard negatives. Scene seeds start at 1000, away
//! from the seeds the reports are measured on (0–10).
//!
//! `cargo run --release --example training_data -- OUT_DIR SCENES [FIRST_SEED]`
//! writes `OUT_DIR/images.u8` (N × 224 × 224 × 3) and `OUT_DIR/labels.json`.

use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use saccade::components::{CameraTiming, MirrorMove, RigTime};
use saccade::run::default_renderer;
use saccade::sim::{Knobs, Preset, generate, visible_box, visible_fraction};
use std::io::Write;

/// Frames on each distractor: most spurious targets that outranked hits
/// lay on them. 12 and 20 both gave AP +0.03 in the search over 4, level
/// with each other (docs/RESULTS.md, "Hard negatives").
const DISTRACTOR_LOOKS: usize = 20;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).expect("OUT_DIR"));
    let scenes: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(40);
    let first: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1000);
    std::fs::create_dir_all(&out).expect("creates OUT_DIR");
    let mut images = std::io::BufWriter::new(std::fs::File::create(out.join("images.u8")).unwrap());
    let mut labels: Vec<Vec<[f64; 4]>> = Vec::new();
    let exposure = CameraTiming::SEARCH.exposure();
    for seed in first..first + scenes {
        let preset = if seed % 3 == 2 {
            Preset::PaperIndoor
        } else {
            Preset::PaperOutdoor
        };
        let scene = generate(preset, seed, &Knobs::default()).expect("preset");
        let r = default_renderer(scene);
        let o = r.optics;
        let half_deg = o.half_size() * o.alpha_deg_per_px;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let field = r.scene.field;
        let mut gazes: Vec<(DVec2, f64)> = Vec::new();
        for target in &r.scene.targets {
            // Half-hidden targets are the hard ones: twice the frames.
            let looks = if visible_fraction(&r.scene, target, 0.0) <= 0.5 {
                12
            } else {
                6
            };
            for _ in 0..looks {
                let t = rng.random_range(0.0..1.5);
                let centre = visible_box(&r.scene, target, t)
                    .map_or(target.pose_at(t).centre, |b| b.centre());
                let jitter = DVec2::new(
                    rng.random_range(-0.8..0.8) * half_deg.x,
                    rng.random_range(-0.8..0.8) * half_deg.y,
                );
                gazes.push((centre + jitter, t));
            }
        }
        // Car-coloured distractors are the hard negatives.
        for d in &r.scene.distractors {
            let centre = d.shape.bounds().centre();
            for _ in 0..DISTRACTOR_LOOKS {
                let jitter = DVec2::new(
                    rng.random_range(-0.6..0.6) * half_deg.x,
                    rng.random_range(-0.6..0.6) * half_deg.y,
                );
                gazes.push((centre + jitter, rng.random_range(0.0..1.5)));
            }
        }
        for _ in 0..12 {
            let g = DVec2::new(
                rng.random_range(field.h[0]..field.h[1]),
                rng.random_range(field.v[0]..field.v[1]),
            );
            gazes.push((g, rng.random_range(0.0..1.5)));
        }
        for (i, (g, t)) in gazes.into_iter().enumerate() {
            let at = RigTime((t * 1e9) as u64);
            let frame = r.render_search(&MirrorMove::still(g, at), at, exposure, i as u64);
            images.write_all(&frame.rgb).unwrap();
            let size = DVec2::new(o.width as f64, o.height as f64);
            let boxes = r
                .scene
                .targets
                .iter()
                .filter_map(|target| {
                    let b = visible_box(&r.scene, target, t)?;
                    let (p, q) = (
                        o.gaze_to_pixel(frame.gaze, b.min),
                        o.gaze_to_pixel(frame.gaze, b.max),
                    );
                    let (lo, hi) = (p.min(q), p.max(q));
                    let (clo, chi) = (lo.max(DVec2::ZERO), hi.min(size));
                    let seen = (chi - clo).max(DVec2::ZERO);
                    let whole = hi - lo;
                    // Enough of it in the frame to be found there.
                    (seen.x >= 4.0 && seen.y >= 4.0 && seen.x * seen.y >= 0.15 * whole.x * whole.y)
                        .then_some([lo.x, lo.y, hi.x, hi.y])
                })
                .collect();
            labels.push(boxes);
        }
        eprintln!("scene {seed}: {} frames so far", labels.len());
    }
    images.flush().unwrap();
    std::fs::write(
        out.join("labels.json"),
        serde_json::to_string(&labels).unwrap(),
    )
    .unwrap();
    println!("{} frames in {}", labels.len(), out.display());
}
