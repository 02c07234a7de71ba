//! An example plugin crate: copy it to add your own detector or search
//! rule.
//!
//! A plugin is a bevy `Plugin` added to the App of every search the
//! program builds. [`ContrastDetectorPlugin`] registers a detector factory
//! by name; the factory turns the `ARGS` of `--detector NAME[:ARGS]` into a
//! boxed [`Detector`]. [`EdgeMarginPlugin`] adds a system to a stage set: a
//! sampling rule that keeps every gaze a margin inside the field (say the
//! rig's mount blocks the edges). `src/main.rs` builds the whole `saccade`
//! program with both, so `saccade-example run --detector contrast` uses
//! them.
//!
//! The detector itself is deliberately simple and works from pixels only:
//! it marks pixels whose colour is far from the frame's median colour (the
//! ground a search frame mostly shows), joins them into 4-connected blobs,
//! and reports each large enough blob's bounding box. Its score is how
//! much of the box the blob fills; its σ grows for boxes cut by the frame
//! edge, where the object goes on beyond what is seen.

use saccade::prelude::*;

/// Registers the `contrast` detector.
pub struct ContrastDetectorPlugin;

impl Plugin for ContrastDetectorPlugin {
    fn build(&self, app: &mut App) {
        app.register_detector("contrast", |args, _ctx| {
            Ok(Box::new(ContrastDetector::from_args(args)?))
        });
    }
}

/// Keeps every gaze of a stage `margin_deg` inside the field of regard.
pub struct EdgeMarginPlugin {
    pub margin_deg: f64,
}

/// How far inside the field gazes are kept, and how many were moved.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct EdgeMargin {
    pub margin_deg: f64,
    pub moved: u64,
}

impl Plugin for EdgeMarginPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(EdgeMargin {
            margin_deg: self.margin_deg,
            moved: 0,
        });
        // After the stage's particles are drawn, before Steer orders them.
        app.add_systems(
            StageSchedule,
            keep_off_the_edge
                .in_set(StageSet::Sample)
                .after(sample_stage),
        );
    }
}

/// Moves the stage's gazes that lie within the margin of the field's edge
/// to the margin, and says on stderr how many it moved so far.
pub fn keep_off_the_edge(
    geom: Res<RigGeometry>,
    progress: Res<Progress>,
    mut margin: ResMut<EdgeMargin>,
    mut particles: Query<&mut Particle>,
) {
    let inside = geom.field.as_box().expanded(-margin.margin_deg);
    let mut moved = 0;
    for mut p in &mut particles {
        let kept = p.gaze.clamp(inside.min, inside.max);
        if p.stage == progress.stage && kept != p.gaze {
            p.gaze = kept;
            moved += 1;
        }
    }
    margin.moved += moved;
    eprintln!(
        "edge-margin: stage {}: {moved} gazes kept {}° inside the field ({} in all)",
        progress.stage, margin.margin_deg, margin.moved
    );
}

/// Blobs of off-ground colour, as boxes.
#[derive(Clone, Debug, PartialEq)]
pub struct ContrastDetector {
    /// RGB distance from the median colour that marks a pixel.
    pub threshold: f64,
    /// Smallest blob, pixels.
    pub min_area: usize,
}

impl ContrastDetector {
    /// `contrast[:threshold=T][,min_area=N]`.
    pub fn from_args(args: &str) -> Result<ContrastDetector, String> {
        let mut d = ContrastDetector {
            threshold: 60.0,
            min_area: 40,
        };
        let usage = "use contrast[:threshold=T][,min_area=N]";
        for pair in args.split(',').filter(|p| !p.is_empty()) {
            let bad = || format!("contrast detector: bad argument `{pair}`; {usage}");
            match pair.split_once('=').ok_or_else(bad)? {
                ("threshold", v) => d.threshold = v.parse().map_err(|_| bad())?,
                ("min_area", v) => d.min_area = v.parse().map_err(|_| bad())?,
                _ => return Err(bad()),
            }
        }
        Ok(d)
    }

    /// The detections of one frame.
    pub fn detect_frame(&self, f: &Frame) -> Vec<Detection> {
        let (w, h) = (f.width as usize, f.height as usize);
        let median = median_colour(f);
        let marked: Vec<bool> = f
            .rgb
            .chunks_exact(3)
            .map(|p| colour_distance(p, median) > self.threshold)
            .collect();
        blobs(&marked, w, h)
            .into_iter()
            .filter(|b| b.area >= self.min_area)
            .map(|b| {
                let (min, max) = (b.min, b.max + DVec2::ONE);
                let fill = b.area as f64 / ((max.x - min.x) * (max.y - min.y));
                let cut = |edge: f64, at: f64| if (edge - at).abs() < 0.5 { 8.0 } else { 1.5 };
                Detection {
                    min,
                    max,
                    score: fill.clamp(0.05, 1.0),
                    sigma: [
                        cut(min.x, 0.0),
                        cut(min.y, 0.0),
                        cut(max.x, w as f64),
                        cut(max.y, h as f64),
                    ],
                    class: 0,
                }
            })
            .collect()
    }
}

impl Detector for ContrastDetector {
    fn name(&self) -> &str {
        "contrast"
    }

    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
        Ok(frames.iter().map(|f| self.detect_frame(f)).collect())
    }

    // `learned_sigma` keeps its default, false: this σ is a rule. A model
    // with a trained variance head returns true, and the search then
    // follows moving targets on its well-placed looks.
}

/// The per-channel median colour of a frame.
pub fn median_colour(f: &Frame) -> [f64; 3] {
    let mut hist = [[0usize; 256]; 3];
    for p in f.rgb.chunks_exact(3) {
        for c in 0..3 {
            hist[c][p[c] as usize] += 1;
        }
    }
    let half = f.rgb.len() / 6;
    hist.map(|h| {
        let mut seen = 0;
        h.iter()
            .position(|&n| {
                seen += n;
                seen > half
            })
            .unwrap_or(0) as f64
    })
}

fn colour_distance(p: &[u8], m: [f64; 3]) -> f64 {
    (0..3)
        .map(|c| (p[c] as f64 - m[c]).powi(2))
        .sum::<f64>()
        .sqrt()
}

struct Blob {
    min: DVec2,
    max: DVec2,
    area: usize,
}

/// 4-connected blobs of marked pixels, in scan order of their first pixel.
fn blobs(marked: &[bool], w: usize, h: usize) -> Vec<Blob> {
    let mut seen = vec![false; marked.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..marked.len() {
        if !marked[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut b = Blob {
            min: DVec2::splat(f64::MAX),
            max: DVec2::splat(f64::MIN),
            area: 0,
        };
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            let p = DVec2::new(x as f64, y as f64);
            b.min = b.min.min(p);
            b.max = b.max.max(p);
            b.area += 1;
            let mut visit = |j: usize| {
                if marked[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        out.push(b);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use saccade::components::{RigDuration, RigTime};

    /// A grey 64×48 frame with a red 10×6 rectangle at (20, 30).
    fn frame() -> Frame {
        let (w, h) = (64, 48);
        let mut rgb = vec![120u8; w * h * 3];
        for y in 30..36 {
            for x in 20..30 {
                let i = 3 * (y * w + x);
                rgb[i..i + 3].copy_from_slice(&[200, 30, 30]);
            }
        }
        Frame {
            width: w as u32,
            height: h as u32,
            rgb,
            exposure_start: RigTime::ZERO,
            exposure: RigDuration(0),
            gaze: DVec2::ZERO,
            sequence: 0,
            device_time_ns: None,
        }
    }

    #[test]
    fn a_red_rectangle_on_grey_is_one_box_that_it_fills() {
        let d = ContrastDetector::from_args("").unwrap();
        let dets = d.detect_frame(&frame());
        assert_eq!(dets.len(), 1);
        assert_eq!(dets[0].min, DVec2::new(20.0, 30.0));
        assert_eq!(dets[0].max, DVec2::new(30.0, 36.0));
        assert_eq!(dets[0].score, 1.0);
        assert_eq!(median_colour(&frame()), [120.0; 3]);
    }

    #[test]
    fn small_blobs_and_bad_arguments_are_refused() {
        let d = ContrastDetector::from_args("min_area=61").unwrap();
        assert!(d.detect_frame(&frame()).is_empty(), "the blob is 60 px");
        let e = ContrastDetector::from_args("threshold=x").unwrap_err();
        assert!(e.contains("use contrast[:threshold=T][,min_area=N]"), "{e}");
    }
}
