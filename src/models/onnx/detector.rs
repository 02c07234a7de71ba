//! The ONNX detector: `--detector onnx:model=FILE.onnx[,layout=…][,class=K]
//! [,score=S][,iou=I][,threads=N][,mirror=on|off]`.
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

use super::decode::{self, Keep, Layout, Letterbox};
use super::input::{letterbox_into, mirror_rows};
use super::outputs::{Outputs, Values, candidates, gaussian_outputs, split_gaussian};
use super::runtime;
use super::session::{
    BATCH_INPUT_BYTES, TensorShape, describe_outlets, input_bytes, load_session, model_bytes,
    tensor_shape,
};
use ort::session::{Session, SessionOutputs};
use ort::value::{Tensor, TensorElementType};
use saccade_components::Frame;
use saccade_components::detect::{DetectError, Detection, Detector};
use std::path::{Path, PathBuf};

/// saccade's learned detector with an uncertainty head
/// (`scripts/train_detector.py`), built into the program: what `--detector
/// onnx` runs when no model is named.
pub const SHIPPED_MODEL: &[u8] = include_bytes!("../../../models/detector.onnx");

/// What `onnx:ARGS` asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct OnnxSpec {
    /// The model file; none for the shipped detector.
    pub model: Option<PathBuf>,
    pub layout: Option<Layout>,
    pub keep: Keep,
    pub threads: usize,
    /// Mirror averaging (test-time augmentation) of a `gaussian` model.
    pub mirror: bool,
}

impl OnnxSpec {
    /// Parses `key=value` pairs separated by commas.
    pub fn parse(args: &str) -> Result<OnnxSpec, String> {
        let mut spec = OnnxSpec {
            model: None,
            layout: None,
            keep: Keep {
                class: 0,
                // The search's own floor (`SearchConfig::min_score`): it
                // uses nothing below.
                min_score: 0.2,
                nms_iou: 0.5,
            },
            threads: 1,
            mirror: false,
        };
        let usage = "use onnx[:model=FILE.onnx][,layout=yolov8|yolo-nas|yolo-nas-flat|gaussian][,class=K][,score=S][,iou=I][,threads=N][,mirror=on|off]";
        for pair in args.split(',').filter(|p| !p.is_empty()) {
            let (k, v) = pair
                .split_once('=')
                .ok_or_else(|| format!("onnx detector: `{pair}` is not key=value; {usage}"))?;
            let number = |what: &str| format!("onnx detector: {k}={v} is not {what}; {usage}");
            match k {
                "model" => spec.model = Some(PathBuf::from(v)),
                "layout" => {
                    spec.layout =
                        Some(Layout::named(v).ok_or_else(|| {
                            format!("onnx detector: unknown layout `{v}`; {usage}")
                        })?)
                }
                "class" => spec.keep.class = v.parse().map_err(|_| number("a class index"))?,
                "score" => {
                    spec.keep.min_score = v
                        .parse()
                        .ok()
                        .filter(|s: &f64| (0.0..=1.0).contains(s))
                        .ok_or_else(|| number("a score in [0, 1]"))?
                }
                "iou" => {
                    spec.keep.nms_iou = v
                        .parse()
                        .ok()
                        .filter(|s: &f64| (0.0..=1.0).contains(s))
                        .ok_or_else(|| number("an IoU in [0, 1]"))?
                }
                "threads" => {
                    spec.threads = super::parse_threads(v).ok_or_else(|| number(super::THREADS))?
                }
                "mirror" => {
                    spec.mirror = match v {
                        "on" => true,
                        "off" => false,
                        _ => return Err(number("on or off")),
                    }
                }
                _ => return Err(format!("onnx detector: unknown argument `{k}`; {usage}")),
            }
        }
        if spec
            .model
            .as_ref()
            .is_some_and(|m| m.as_os_str().is_empty())
        {
            return Err(format!("onnx detector: model= names no file; {usage}"));
        }
        Ok(spec)
    }
}

/// A detector running an ONNX model through ONNX Runtime.
pub struct OnnxDetector {
    name: String,
    session: Session,
    input: String,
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
        let env = runtime::environment(runtime_flag)?;
        let (session, input, size, single) =
            load_session(&env, &bytes, spec.threads).map_err(at)?;
        let layout = pick_layout(&session, spec.layout).map_err(at)?;
        let mirror_cols = mirror_columns(&session, layout, size, spec.mirror).map_err(at)?;
        Ok(OnnxDetector {
            name: format!("onnx {shown}"),
            session,
            input,
            size,
            single,
            layout,
            keep: spec.keep,
            mirror_cols,
        })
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
        let shape = [n as i64, 3, h as i64, w as i64];
        let tensor = Tensor::from_array((shape, data)).map_err(|e| e.to_string())?;
        let outputs = self
            .session
            .run(ort::inputs![self.input.as_str() => tensor])
            .map_err(|e| e.to_string())?;
        Ok(copy_outputs(&outputs))
    }
}

/// ONNX Runtime's outputs copied out as [`Outputs`] (float32 and int64
/// tensors; others are left out, and a decoder that needs one names it).
fn copy_outputs(outputs: &SessionOutputs<'_>) -> Outputs {
    let mut out = Outputs::default();
    for (name, value) in outputs.iter() {
        let values = if let Ok((shape, d)) = value.try_extract_tensor::<f32>() {
            Some((shape.to_vec(), Values::F32(d.to_vec())))
        } else if let Ok((shape, d)) = value.try_extract_tensor::<i64>() {
            Some((shape.to_vec(), Values::I64(d.to_vec())))
        } else {
            None
        };
        if let Some((shape, values)) = values {
            out.push(name, shape, values);
        }
    }
    out
}

/// The grid's columns if each batch is also to be run mirrored
/// (`mirror`): only a `gaussian` model with square cells tiling its input.
fn mirror_columns(
    session: &Session,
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
        .find(|o| o.name() == "boxes")
        .and_then(|o| tensor_shape(o.dtype()))
        .and_then(|(_, s)| usize::try_from(*s.get(1)?).ok());
    match cells.and_then(|c| decode::cell_grid(c, size)) {
        Some((cols, _)) => Ok(Some(cols)),
        None => Err(format!(
            "mirror=on needs `boxes` [batch, A, 4] with A fixed and A square cells tiling the \
             {}×{} input, found {}; leave mirror out",
            size.0,
            size.1,
            describe_outlets(session.outputs())
        )),
    }
}

/// The layout asked for, checked against the outputs, or the one they show.
fn pick_layout(session: &Session, asked: Option<Layout>) -> Result<Layout, String> {
    let outs: Vec<(String, Option<TensorShape>)> = session
        .outputs()
        .iter()
        .map(|o| (o.name().to_string(), tensor_shape(o.dtype())))
        .collect();
    let has = |name: &str| outs.iter().any(|(n, _)| n == name);
    let single = |rank: usize| match outs.as_slice() {
        [(_, Some((TensorElementType::Float32, s)))] if s.len() == rank => Some(s.clone()),
        _ => None,
    };
    let fits = |l: Layout| match l {
        Layout::YoloNasBatch | Layout::Gaussian => l.outputs().iter().all(|n| has(n)),
        Layout::YoloV8 => single(3).is_some_and(|s| s[1] >= 5),
        Layout::YoloNasFlat => single(2).is_some_and(|s| s[1] == 7),
    };
    let found = outs
        .iter()
        .map(|(n, t)| match t {
            Some((ty, s)) => format!("`{n}` {s:?} {ty}"),
            None => format!("`{n}` (not a tensor)"),
        })
        .collect::<Vec<_>>()
        .join(", ");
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
        // own sizes), one frame at a time for a batch fixed at 1.
        let per_batch = if self.single {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_parse_and_bad_ones_say_how_to_write_them() {
        let s = OnnxSpec::parse("model=m.onnx,layout=yolov8,class=2,score=0.4,iou=0.6,threads=2")
            .unwrap();
        assert_eq!(s.model, Some(PathBuf::from("m.onnx")));
        assert_eq!(s.layout, Some(Layout::YoloV8));
        assert_eq!(
            (s.keep.class, s.keep.min_score, s.keep.nms_iou, s.threads),
            (2, 0.4, 0.6, 2)
        );
        assert_eq!(
            OnnxSpec::parse("").unwrap().model,
            None,
            "the shipped model"
        );
        assert!(!OnnxSpec::parse("").unwrap().mirror, "off by default");
        assert!(OnnxSpec::parse("mirror=on").unwrap().mirror);
        assert!(!OnnxSpec::parse("mirror=off").unwrap().mirror);
        for bad in [
            "model=",
            "model=m.onnx,score=2",
            "mirror=yes",
            "model=m.onnx,layout=ssd",
            "model",
        ] {
            let e = OnnxSpec::parse(bad).unwrap_err();
            assert!(e.contains("use onnx[:model=FILE.onnx]"), "{bad}: {e}");
        }
    }
}
