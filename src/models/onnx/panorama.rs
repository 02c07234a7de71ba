//! The learned panorama segmenter: `--segmenter learned[:model=FILE.onnx]
//! [,backend=tract|ort][,score=S][,iou=I][,threads=N]`, on the built-in
//! engine unless `backend=ort` says otherwise.
//!
//! The built-in segmenter's label map, with the panorama objects found by a
//! small fully convolutional net instead of by colour blobs
//! (`scripts/train_panorama.py`, trained on simulated panoramas). Half the
//! targets the search misses were never gazed at, and most of those were
//! cars the colour rule cannot see in the panorama (half hidden, grey on
//! asphalt); a panorama object gives its target a sub-region `S_ro` and its
//! first particles, so finding more of them in the panorama is where the
//! search gains most.
//!
//! The model takes the whole panorama, `[1, 3, H, W]` RGB in [0, 1] (H and W
//! cut down to multiples of 4), and gives `[1, 5, H/4, W/4]`: per 4×4-pixel
//! cell the logit that a target's centre region covers it, then the log
//! distances, in cells, from the cell's centre to the target's left, top,
//! right and bottom edges. Cells scoring at least `score` become boxes;
//! greedy NMS keeps the best of each overlapping group. The shipped model's
//! scores are calibrated on held-out tiles, so the confidence reads as the
//! chance that the object is a target.

use super::session::model_bytes;
use crate::models::engine::{self, Backend, Elem, Session, TensorInfo, describe_all};
use crate::models::vision::BuiltinSegmenter;
use crate::models::vision::palette::LabelSet;
use glam::DVec2;
use saccade_components::segment::{PanoramaObject, SegmentError, Segmentation, Segmenter};
use saccade_components::{Frame, GazeBox};
use std::path::{Path, PathBuf};

/// The learned panorama detector built into the program: what `--segmenter
/// learned` runs when no model is named.
pub const SHIPPED_PANORAMA_MODEL: &[u8] = include_bytes!("../../../models/panorama.onnx");

/// Wide pixels per output cell.
const STRIDE: usize = 4;

/// The lowest panorama-object confidence kept by default. Low: an object
/// only opens a sub-region that gazes then confirm or not, and a floor of
/// 0.05 found more half-hidden cars than 0.15 on scene seeds 100–115
/// (docs/RESULTS.md, "A detector that sees the whole frame").
pub const DEFAULT_PANORAMA_SCORE: f64 = 0.05;

/// What `learned:ARGS` asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct PanoramaSpec {
    /// The model file; none for the shipped one.
    pub model: Option<PathBuf>,
    pub backend: Backend,
    pub min_score: f64,
    pub nms_iou: f64,
    pub threads: usize,
}

impl PanoramaSpec {
    /// Parses `key=value` pairs separated by commas.
    pub fn parse(args: &str) -> Result<PanoramaSpec, String> {
        let usage =
            "use learned[:model=FILE.onnx][,backend=tract|ort][,score=S][,iou=I][,threads=N]";
        let mut spec = PanoramaSpec {
            model: None,
            backend: Backend::Tract,
            min_score: DEFAULT_PANORAMA_SCORE,
            nms_iou: 0.3,
            threads: 1,
        };
        for pair in args.split(',').filter(|p| !p.is_empty()) {
            let (k, v) = pair
                .split_once('=')
                .ok_or_else(|| format!("learned segmenter: `{pair}` is not key=value; {usage}"))?;
            let bad = |what: &str| format!("learned segmenter: {k}={v} is not {what}; {usage}");
            let unit = |what: &str| {
                v.parse::<f64>()
                    .ok()
                    .filter(|s| (0.0..=1.0).contains(s))
                    .ok_or_else(|| bad(what))
            };
            match k {
                "model" if !v.is_empty() => spec.model = Some(PathBuf::from(v)),
                "backend" => spec.backend = Backend::named(v).ok_or_else(|| bad("tract or ort"))?,
                "score" => spec.min_score = unit("a score in [0, 1]")?,
                "iou" => spec.nms_iou = unit("an IoU in [0, 1]")?,
                "threads" => {
                    spec.threads = super::threads::parse_threads(v)
                        .ok_or_else(|| bad(super::threads::THREADS))?
                }
                _ => return Err(format!("learned segmenter: bad argument `{pair}`; {usage}")),
            }
        }
        Ok(spec)
    }
}

/// The built-in label map with learned panorama objects.
pub struct LearnedSegmenter {
    name: String,
    ground: BuiltinSegmenter,
    session: Box<dyn Session>,
    min_score: f64,
    nms_iou: f64,
}

impl LearnedSegmenter {
    pub fn load(
        spec: &PanoramaSpec,
        labels: LabelSet,
        runtime_flag: Option<&Path>,
    ) -> Result<LearnedSegmenter, String> {
        let (shown, bytes) = model_bytes(
            spec.model.as_deref(),
            SHIPPED_PANORAMA_MODEL,
            "panorama model",
            "learned segmenter model",
        )?;
        let at = |m: String| format!("learned segmenter model {shown}: {m}");
        let layout = engine::Layout::AsWritten;
        let session =
            engine::open(spec.backend, &bytes, spec.threads, layout, runtime_flag).map_err(at)?;
        check_shapes(session.inputs(), session.outputs()).map_err(at)?;
        Ok(LearnedSegmenter {
            name: format!("learned {shown} on {}", spec.backend.name()),
            ground: BuiltinSegmenter::new(labels),
            session,
            min_score: spec.min_score,
            nms_iou: spec.nms_iou,
        })
    }

    fn objects(&mut self, pano: &Frame) -> Result<Vec<PanoramaObject>, String> {
        let (w, h) = (pano.width as usize, pano.height as usize);
        let (cw, ch) = (w / STRIDE * STRIDE, h / STRIDE * STRIDE);
        if cw == 0 || ch == 0 || pano.rgb.len() != w * h * 3 {
            return Err(format!(
                "panorama of {w}×{h} pixels is too small or malformed"
            ));
        }
        let outputs = self.session.run([1, 3, ch, cw], planes(pano, cw, ch))?;
        let name = self.session.outputs()[0].name.clone();
        let (shape, raw) = outputs.f32(&name)?;
        let (rows, cols) = (ch / STRIDE, cw / STRIDE);
        if shape != [1, 5, rows as i64, cols as i64] || raw.len() < 5 * rows * cols {
            return Err(format!(
                "for a {cw}×{ch} panorama the output has shape {shape:?}; expected [1, 5, {rows}, {cols}]"
            ));
        }
        Ok(decode_objects(
            raw,
            rows,
            cols,
            self.min_score,
            self.nms_iou,
        ))
    }
}

/// The panorama's top-left `w`×`h` pixels as RGB planes in [0, 1]: the
/// panorama model's input.
pub fn planes(pano: &Frame, w: usize, h: usize) -> Vec<f32> {
    let plane = w * h;
    let mut data = vec![0f32; 3 * plane];
    let stride = pano.width as usize * 3;
    for y in 0..h {
        let row = &pano.rgb[y * stride..y * stride + w * 3];
        for (x, px) in row.chunks_exact(3).enumerate() {
            for (c, &v) in px.iter().enumerate() {
                data[c * plane + y * w + x] = v as f32 / 255.0;
            }
        }
    }
    data
}

/// Checks the model takes one `[1, 3, H, W]` float32 and gives one output
/// with 5 channels.
fn check_shapes(inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Result<(), String> {
    let f32_of_rank_4 = |t: &TensorInfo| t.elem == Elem::F32 && t.shape.len() == 4;
    match inputs {
        [i] if f32_of_rank_4(i) && i.shape[1] == 3 && i.shape[0] <= 1 => {}
        _ => {
            return Err(format!(
                "expected one input [1, 3, H, W] float32 (RGB in [0, 1], any H and W), found {}",
                describe_all(inputs)
            ));
        }
    }
    match outputs {
        [o] if f32_of_rank_4(o) && o.shape[1] == 5 => Ok(()),
        _ => Err(format!(
            "expected one output [1, 5, H/4, W/4] (a logit and four log edge distances per 4×4 cell), found {}",
            describe_all(outputs)
        )),
    }
}

/// Boxes of the cells of `raw` (`[5, rows, cols]`) scoring at least
/// `min_score`, best first, none overlapping a better one by more than
/// `nms_iou`; wide pixels.
pub fn decode_objects(
    raw: &[f32],
    rows: usize,
    cols: usize,
    min_score: f64,
    nms_iou: f64,
) -> Vec<PanoramaObject> {
    let plane = rows * cols;
    let mut cells: Vec<(f64, usize)> = (0..plane)
        .map(|i| (sigmoid(raw[i] as f64), i))
        .filter(|&(p, _)| p >= min_score)
        .collect();
    cells.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut kept: Vec<PanoramaObject> = Vec::new();
    for (p, i) in cells {
        let centre = DVec2::new((i % cols) as f64 + 0.5, (i / cols) as f64 + 0.5) * STRIDE as f64;
        let d = |k: usize| (raw[k * plane + i] as f64).clamp(-4.0, 4.0).exp() * STRIDE as f64;
        let o = PanoramaObject {
            min: centre - DVec2::new(d(1), d(2)),
            max: centre + DVec2::new(d(3), d(4)),
            confidence: p,
        };
        if kept.iter().all(|k| box_iou(k, &o) <= nms_iou) {
            kept.push(o);
        }
    }
    kept
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

fn box_iou(a: &PanoramaObject, b: &PanoramaObject) -> f64 {
    GazeBox::new(a.min, a.max).iou(&GazeBox::new(b.min, b.max))
}

impl Segmenter for LearnedSegmenter {
    fn name(&self) -> &str {
        &self.name
    }

    fn segment(&mut self, panorama: &Frame) -> Result<Segmentation, SegmentError> {
        let map = self.ground.label_map(panorama)?;
        let objects = self.objects(panorama).map_err(|message| SegmentError {
            segmenter: self.name.clone(),
            message,
        })?;
        Ok(Segmentation { map, objects })
    }

    fn engine(&self) -> Option<&str> {
        Some(self.session.backend().name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_parse_and_bad_ones_say_how_to_write_them() {
        let s = PanoramaSpec::parse("score=0.5,threads=2").unwrap();
        assert_eq!((s.model, s.min_score, s.threads), (None, 0.5, 2));
        assert_eq!(s.backend, Backend::Tract, "built in by default");
        assert_eq!(
            PanoramaSpec::parse("backend=ort").unwrap().backend,
            Backend::Ort
        );
        for bad in [
            "score=2",
            "threads=0",
            "colour=red",
            "model",
            "model=",
            "backend=gpu",
        ] {
            let e = PanoramaSpec::parse(bad).unwrap_err();
            assert!(e.contains("use learned["), "{bad}: {e}");
        }
    }

    #[test]
    fn cells_above_the_score_become_boxes_and_overlaps_are_suppressed() {
        // 2 rows × 3 cols, 4 px cells. Cell 1 (logit 2, p 0.881) is 1 cell
        // (e^0) from each edge: centre (6, 2), box (2, −2)–(10, 6), area 64.
        // Cell 2 (logit 1, p 0.731), centre (10, 2), left 1 cell, top 0.5,
        // right 1.5, bottom 0.5: box (6, 0)–(16, 4), area 40; IoU with the
        // first 16 / (64 + 40 − 16) = 0.18, kept at 0.3, suppressed at 0.1.
        // Cell 3 (logit −1, p 0.269), centre (2, 6), box (−2, 2)–(6, 10),
        // is below a score of 0.5 and kept at 0.2 (IoU 0.14 and 0).
        let (rows, cols) = (2, 3);
        let mut raw = vec![0f32; 5 * rows * cols];
        raw[..6].copy_from_slice(&[-9.0, 2.0, 1.0, -1.0, -9.0, -9.0]);
        let half = 0.5f32.ln();
        let onehalf = 1.5f32.ln();
        for (k, v) in [(1, 0.0), (2, half), (3, onehalf), (4, half)] {
            raw[k * 6 + 2] = v;
        }
        let kept = decode_objects(&raw, rows, cols, 0.5, 0.3);
        assert_eq!(kept.len(), 2);
        assert!((kept[0].confidence - 0.8808).abs() < 1e-4);
        assert_eq!(
            (kept[0].min, kept[0].max),
            (DVec2::new(2.0, -2.0), DVec2::new(10.0, 6.0))
        );
        assert!((kept[1].min - DVec2::new(6.0, 0.0)).length() < 1e-5);
        assert!((kept[1].max - DVec2::new(16.0, 4.0)).length() < 1e-5);
        assert!((box_iou(&kept[0], &kept[1]) - 16.0 / 88.0).abs() < 1e-6);
        assert_eq!(decode_objects(&raw, rows, cols, 0.5, 0.1).len(), 1);
        assert_eq!(decode_objects(&raw, rows, cols, 0.2, 0.3).len(), 3);
    }
}
