//! The ONNX detector: `--detector learned[:ARGS]` (the shipped model) and
//! `--detector onnx:model=FILE.onnx[,ARGS]` (a user's), on either engine
//! ([`crate::models::engine`]); the arguments are in [`super::spec`].
//!
//! A stage's frames go to the model as one batch (one at a time where the
//! model's batch dimension is fixed at 1), letterboxed into its input and
//! scaled to [0, 1] RGB, channels first, as ultralytics and super-gradients
//! exports expect. One intra-op thread by default, so runs are deterministic.
//! With `mirror=on` a `gaussian` model also sees each batch mirrored
//! left-right, and each cell's outputs are averaged with its mirror cell's
//! ([`decode::average_mirror_views`]), for twice the model's time: with the
//! learned panorama the shipped detector then ranks cars above spurious
//! boxes better, but without it the search finds fewer cars (docs/models.md,
//! "Mirror averaging"), so it is off by default.

use super::classes;
use super::decode::{self, Keep, Layout, Letterbox};
use super::input::{letterbox_into, mirror_rows};
use super::outputs::{Outputs, candidates, gaussian_outputs, split_gaussian};
use super::session::{BATCH_INPUT_BYTES, Loaded, input_bytes, load_session, model_bytes};
use super::spec::OnnxSpec;
use crate::models::engine::{Backend, Elem, Session, describe_all};
use saccade_components::Frame;
use saccade_components::detect::{DetectError, Detection, Detector};
use std::path::Path;

/// saccade's learned detector with an uncertainty head
/// (`scripts/train_detector.py`), built into the program: what `--detector
/// learned` runs.
pub const SHIPPED_MODEL: &[u8] = include_bytes!("../../../models/detector.onnx");

/// A detector running an ONNX model.
pub struct OnnxDetector {
    name: String,
    session: Box<dyn Session>,
    /// Input width and height, and whether the batch size is fixed at 1.
    size: (u32, u32),
    single: bool,
    layout: Layout,
    keep: Keep,
    /// The grid's columns where each batch is also run mirrored.
    mirror_cols: Option<usize>,
}

impl OnnxDetector {
    pub fn load(spec: &OnnxSpec, runtime_flag: Option<&Path>) -> Result<OnnxDetector, String> {
        let (shown, bytes) = model_bytes(
            spec.model.as_deref(),
            SHIPPED_MODEL,
            "detector",
            "onnx model",
        )?;
        let at = |m: String| format!("onnx model {shown}: {m}");
        let Loaded {
            session,
            size,
            single,
        } = load_session(spec.backend, &bytes, spec.threads, runtime_flag).map_err(at)?;
        let layout = pick_layout(session.as_ref(), spec.layout).map_err(at)?;
        let mirror_cols =
            mirror_columns(session.as_ref(), layout, size, spec.mirror).map_err(at)?;
        let names = session.metadata("names");
        let classes = classes::resolve(&spec.classes, names.as_deref()).map_err(at)?;
        Ok(OnnxDetector {
            name: format!("onnx {shown} on {}", spec.backend.name()),
            session,
            size,
            single,
            layout,
            keep: spec.keep(classes),
            mirror_cols,
        })
    }

    /// The model's classes that are kept as targets.
    pub fn classes(&self) -> &[u32] {
        &self.keep.classes
    }

    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Runs the model on `frames` (one batch) and decodes each frame; with
    /// mirror averaging, on their mirror images too.
    fn run_batch(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, String> {
        let n = frames.len();
        let (data, fits) = self.input(frames);
        let per_frame = match self.mirror_cols {
            None => candidates(self.layout, &self.run(data, n)?, n)?,
            Some(cols) => {
                let mirrored = mirror_rows(&data, self.size.0 as usize);
                let mut own = gaussian_outputs(&self.run(data, n)?, n)?;
                let other = gaussian_outputs(&self.run(mirrored, n)?, n)?;
                decode::average_mirror_views(&mut own, &other, cols, self.size.0 as f32);
                split_gaussian(&own, n)
            }
        };
        Ok(per_frame
            .into_iter()
            .zip(frames.iter().zip(&fits))
            .map(|(c, (f, fit))| decode::finish(c, &self.keep, fit, (f.width, f.height)))
            .collect())
    }

    /// The model's input for `frames`, each letterboxed, and how each was
    /// fitted.
    fn input(&self, frames: &[&Frame]) -> (Vec<f32>, Vec<Letterbox>) {
        let (w, h) = self.size;
        let plane = (w * h) as usize;
        let mut data = vec![0f32; frames.len() * 3 * plane];
        let mut fits = Vec::with_capacity(frames.len());
        for (f, input) in frames.iter().zip(data.chunks_exact_mut(3 * plane)) {
            let fit = Letterbox::fit(f.width, f.height, w, h);
            letterbox_into(f, &fit, (w, h), input);
            fits.push(fit);
        }
        (data, fits)
    }

    /// The model's outputs on the input `data` of `n` frames.
    fn run(&mut self, data: Vec<f32>, n: usize) -> Result<Outputs, String> {
        let (w, h) = self.size;
        self.session.run([n, 3, h as usize, w as usize], data)
    }
}

/// The grid's columns if each batch is also to be run mirrored
/// (`mirror`): only a `gaussian` model with square cells tiling its input.
fn mirror_columns(
    session: &dyn Session,
    layout: Layout,
    size: (u32, u32),
    mirror: bool,
) -> Result<Option<usize>, String> {
    if !mirror {
        return Ok(None);
    }
    if layout != Layout::Gaussian {
        return Err(format!(
            "mirror=on averages the cells of a `gaussian` model, and this model's layout is {} \
             (no grid of cells); leave mirror out",
            layout_help(layout)
        ));
    }
    let cells = session
        .outputs()
        .iter()
        .find(|o| o.name == "boxes")
        .and_then(|o| usize::try_from(*o.shape.get(1)?).ok());
    match cells.and_then(|c| decode::cell_grid(c, size)) {
        Some((cols, _)) => Ok(Some(cols)),
        None => Err(format!(
            "mirror=on needs `boxes` [batch, A, 4] with A fixed and A square cells tiling the \
             {}×{} input, found {}; leave mirror out",
            size.0,
            size.1,
            describe_all(session.outputs())
        )),
    }
}

/// The layout asked for, checked against the outputs, or the one they show.
fn pick_layout(session: &dyn Session, asked: Option<Layout>) -> Result<Layout, String> {
    let outs = session.outputs();
    let has = |name: &str| outs.iter().any(|o| o.name == name);
    let single = |rank: usize| match outs {
        [o] if o.elem == Elem::F32 && o.shape.len() == rank => Some(o.shape.clone()),
        _ => None,
    };
    let fits = |l: Layout| match l {
        Layout::YoloNasBatch | Layout::Gaussian => l.outputs().iter().all(|n| has(n)),
        Layout::YoloV8 => single(3).is_some_and(|s| s[1] >= 5),
        Layout::YoloNasFlat => single(2).is_some_and(|s| s[1] == 7),
    };
    let found = describe_all(outs);
    match asked {
        Some(l) if fits(l) => Ok(l),
        Some(l) => Err(format!(
            "its outputs ({found}) are not the {} layout ({})",
            l.name(),
            layout_help(l)
        )),
        None => [
            Layout::Gaussian,
            Layout::YoloNasBatch,
            Layout::YoloNasFlat,
            Layout::YoloV8,
        ]
        .into_iter()
        .find(|&l| fits(l))
        .ok_or_else(|| {
            format!(
                "unknown output layout: found {found}; expected {}, {}, {} or {}",
                layout_help(Layout::YoloV8),
                layout_help(Layout::YoloNasBatch),
                layout_help(Layout::YoloNasFlat),
                layout_help(Layout::Gaussian)
            )
        }),
    }
}

fn layout_help(l: Layout) -> &'static str {
    match l {
        Layout::YoloV8 => "YOLOv8/YOLO11 one output [batch, 4 + classes, anchors]",
        Layout::YoloNasBatch => {
            "YOLO-NAS `num_predictions`, `pred_boxes`, `pred_scores`, `pred_classes`"
        }
        Layout::YoloNasFlat => "YOLO-NAS flat one output [N, 7]",
        Layout::Gaussian => "saccade's `boxes`, `scores`, `log_var`",
    }
}

impl Detector for OnnxDetector {
    fn name(&self) -> &str {
        &self.name
    }

    /// A `gaussian` model's σ is its trained log-variance head; the YOLO
    /// layouts' is the fallback.
    fn learned_sigma(&self) -> bool {
        self.layout == Layout::Gaussian
    }

    fn engine(&self) -> Option<&str> {
        Some(self.session.backend().name())
    }

    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
        let name = self.name.clone();
        let fail = |message| DetectError {
            detector: name.clone(),
            message,
        };
        if frames.is_empty() {
            return Ok(Vec::new());
        }
        // One batch up to the input budget (a whole stage at the search's
        // own sizes) on ONNX Runtime; one frame at a time for a batch fixed
        // at 1, and on tract, which is fastest frame by frame (the shipped
        // detector, one thread: 1.7–1.8 ms a frame alone, 1.9–2.1 in
        // batches of 8, 2.4–3.4 in batches of 40; `cargo bench --bench onnx`).
        let per_batch = if self.single || self.session.backend() == Backend::Tract {
            1
        } else {
            (BATCH_INPUT_BYTES / input_bytes(self.size)).max(1) as usize
        };
        let mut all = Vec::with_capacity(frames.len());
        for batch in frames.chunks(per_batch) {
            all.extend(self.run_batch(batch).map_err(fail)?);
        }
        Ok(all)
    }
}
