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
//! boxes better, but without it the search finds fewer cars (README, "The
//! learned detector"), so it is off by default.

use super::decode::{self, Keep, Layout, Letterbox};
use super::outputs::{Outputs, Values, candidates, gaussian_outputs, split_gaussian};
use super::runtime;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{Session, SessionOutputs};
use ort::value::{Tensor, TensorElementType, ValueType};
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

/// Each of a model's inputs or outputs as `` `name` [shape] type``.
pub(crate) fn describe_outlets(outlets: &[ort::value::Outlet]) -> String {
    outlets
        .iter()
        .map(|o| format!("`{}` {}", o.name(), describe(o.dtype())))
        .collect::<Vec<_>>()
        .join(", ")
}

fn describe(v: &ValueType) -> String {
    match v {
        ValueType::Tensor { ty, shape, .. } => format!("{:?} {ty}", &shape[..]),
        other => format!("{other:?}"),
    }
}

/// A tensor's element type and shape (-1 where dynamic).
type TensorShape = (TensorElementType, Vec<i64>);

fn tensor_shape(v: &ValueType) -> Option<TensorShape> {
    match v {
        ValueType::Tensor { ty, shape, .. } => Some((*ty, shape.to_vec())),
        _ => None,
    }
}

/// The ONNX IR version a model file declares (field 1 of ModelProto, which
/// exporters write first), if it can be read.
pub fn ir_version(bytes: &[u8]) -> Option<u64> {
    if bytes.first() != Some(&0x08) {
        return None;
    }
    let mut v = 0u64;
    for (i, b) in bytes[1..].iter().take(10).enumerate() {
        v |= ((b & 0x7f) as u64) << (7 * i);
        if b & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

/// The highest IR version ONNX Runtime 1.31 reads.
pub const MAX_IR: u64 = 13;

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

/// The model's input `data` mirrored left-right, rows `w` wide.
fn mirror_rows(data: &[f32], w: usize) -> Vec<f32> {
    let mut out = data.to_vec();
    out.chunks_exact_mut(w).for_each(|row| row.reverse());
    out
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

/// The bytes of the model file named, or of the shipped model (`what`
/// names it) when none is, and how errors name the model. A file that
/// cannot be read is an error prefixed by `kind` and the file.
pub fn model_bytes(
    model: Option<&Path>,
    shipped: &[u8],
    what: &str,
    kind: &str,
) -> Result<(String, Vec<u8>), String> {
    match model {
        Some(path) => {
            let shown = path.display().to_string();
            let bytes = crate::files::read(path, crate::files::FileKind::Model)
                .map_err(|e| format!("{kind} {shown}: {e}"))?;
            Ok((shown, bytes))
        }
        None => Ok((format!("(shipped {what})"), shipped.to_vec())),
    }
}

/// A session on `bytes` (IR checked first, one inter-op thread,
/// deterministic compute) and its checked input: name, size, and whether the
/// batch is fixed at 1.
pub fn load_session(
    env: &ort::environment::Environment,
    bytes: &[u8],
    threads: usize,
) -> Result<(Session, String, (u32, u32), bool), String> {
    let session = build_session(env, bytes, threads)?;
    let (input, size, single) = check_input(&session)?;
    Ok((session, input, size, single))
}

/// A session on `bytes`: IR checked first, `threads` intra-op threads, one
/// inter-op thread, deterministic compute.
pub fn build_session(
    env: &ort::environment::Environment,
    bytes: &[u8],
    threads: usize,
) -> Result<Session, String> {
    if let Some(ir) = ir_version(bytes).filter(|&v| v > MAX_IR) {
        return Err(format!(
            "it is ONNX IR version {ir}, and ONNX Runtime 1.31 reads IR ≤ {MAX_IR}; \
             save it again with `model.ir_version = 9` (opset ≤ 21)"
        ));
    }
    let opt = |e: ort::Error<ort::session::builder::SessionBuilder>| e.to_string();
    let builder = Session::builder(env).map_err(|e| e.to_string())?;
    let builder = builder.with_intra_threads(threads).map_err(opt)?;
    let builder = builder.with_inter_threads(1).map_err(opt)?;
    let builder = builder.with_deterministic_compute(true).map_err(opt)?;
    let mut builder = builder
        .with_optimization_level(GraphOptimizationLevel::Level3)
        .map_err(opt)?;
    builder
        .commit_from_memory(bytes)
        .map_err(|e| format!("ONNX Runtime cannot load it (expected an ONNX model file): {e}"))
}

/// The most memory one frame's input may take, bytes: 64 MiB, a 2048×2048
/// RGB input in float32 and more (224×224 takes 0.6 MB).
pub const FRAME_INPUT_BYTES: u64 = 64 << 20;
/// The most memory one batch's input may take, bytes; a stage's frames
/// beyond it run in further batches (445 frames at 224×224).
pub const BATCH_INPUT_BYTES: u64 = 256 << 20;

/// Bytes of one frame's float32 RGB input of `(w, h)`.
pub fn input_bytes((w, h): (u32, u32)) -> u64 {
    12 * w as u64 * h as u64
}

/// Checks a model input `[batch, 3, h, w]` fits [`FRAME_INPUT_BYTES`],
/// before anything is allocated for it; the error gives the shape.
pub fn check_input_budget(shape: &[i64]) -> Result<(), String> {
    let (h, w) = (shape[2], shape[3]);
    let bytes = 12u64.saturating_mul(h as u64).saturating_mul(w as u64);
    if bytes <= FRAME_INPUT_BYTES {
        return Ok(());
    }
    Err(format!(
        "its input {shape:?} needs {} MiB a frame, more than the {} MiB a frame allowed \
         (3 × H × W float32); export it with a smaller input size",
        bytes >> 20,
        FRAME_INPUT_BYTES >> 20
    ))
}

/// Checks the model takes `[batch, 3, H, W]` float32 within the input
/// budget; its name, size and whether the batch is fixed at 1.
fn check_input(session: &Session) -> Result<(String, (u32, u32), bool), String> {
    let found = || describe_outlets(session.inputs());
    let expected =
        "expected one input [batch, 3, H, W] float32 (RGB, channels first, fixed H and W)";
    let [input] = session.inputs() else {
        return Err(format!("{expected}, found {}", found()));
    };
    let ok = tensor_shape(input.dtype()).filter(|(ty, s)| {
        *ty == TensorElementType::Float32
            && s.len() == 4
            && s[1] == 3
            && (1..=i64::from(u32::MAX)).contains(&s[2])
            && (1..=i64::from(u32::MAX)).contains(&s[3])
    });
    let Some((_, s)) = ok else {
        return Err(format!("{expected}, found {}", found()));
    };
    check_input_budget(&s)?;
    if s[0] > 1 {
        return Err(format!(
            "its batch is fixed at {}; export it with a dynamic batch (or 1)",
            s[0]
        ));
    }
    Ok((
        input.name().to_string(),
        (s[3] as u32, s[2] as u32),
        s[0] == 1,
    ))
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

/// Writes `frame` letterboxed into a `w`×`h` input, RGB in [0, 1], channels
/// first; padding is grey 114 as in ultralytics. Bilinear sampling.
pub fn letterbox_into(frame: &Frame, fit: &Letterbox, (w, h): (u32, u32), out: &mut [f32]) {
    let plane = (w * h) as usize;
    out.fill(114.0 / 255.0);
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let (x0, y0) = (fit.pad.x as usize, fit.pad.y as usize);
    let identity = fit.scale == 1.0 && fit.size == (frame.width, frame.height);
    for y in 0..fit.size.1 as usize {
        for x in 0..fit.size.0 as usize {
            let rgb = if identity {
                let i = 3 * (y * fw + x);
                [frame.rgb[i], frame.rgb[i + 1], frame.rgb[i + 2]].map(|v| v as f32)
            } else {
                let sx = ((x as f64 + 0.5) / fit.scale - 0.5).clamp(0.0, (fw - 1) as f64);
                let sy = ((y as f64 + 0.5) / fit.scale - 0.5).clamp(0.0, (fh - 1) as f64);
                bilinear(frame, sx, sy)
            };
            let o = (y0 + y) * w as usize + x0 + x;
            for (c, v) in rgb.iter().enumerate() {
                out[c * plane + o] = v / 255.0;
            }
        }
    }
}

fn bilinear(f: &Frame, x: f64, y: f64) -> [f32; 3] {
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(f.width - 1), (y0 + 1).min(f.height - 1));
    let (tx, ty) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let p = |x, y| f.pixel(x, y).map(|v| v as f32);
    let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
    std::array::from_fn(|k| {
        let top = a[k] + (b[k] - a[k]) * tx;
        let bottom = c[k] + (d[k] - c[k]) * tx;
        top + (bottom - top) * ty
    })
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

    #[test]
    fn the_ir_version_is_read_from_the_first_field() {
        assert_eq!(ir_version(&[0x08, 0x09, 0x12]), Some(9));
        assert_eq!(ir_version(&[0x08, 0x0e]), Some(14));
        assert_eq!(ir_version(&[0x08, 0x81, 0x01]), Some(129));
        assert_eq!(ir_version(b"this is not"), None);
    }

    #[test]
    fn letterboxing_scales_and_pads_with_grey() {
        let frame = Frame {
            width: 2,
            height: 1,
            rgb: vec![255, 0, 0, 0, 0, 255],
            exposure_start: saccade_components::RigTime::ZERO,
            exposure: saccade_components::RigDuration(0),
            gaze: glam::DVec2::ZERO,
            sequence: 0,
            device_time_ns: None,
        };
        let fit = Letterbox::fit(2, 1, 4, 4);
        assert_eq!(
            (fit.scale, fit.pad, fit.size),
            (2.0, glam::DVec2::new(0.0, 1.0), (4, 2))
        );
        let mut out = vec![0.0; 3 * 16];
        letterbox_into(&frame, &fit, (4, 4), &mut out);
        let grey = 114.0 / 255.0;
        // Row 0 is padding; row 1 starts with the red pixel.
        assert_eq!(out[0], grey);
        assert_eq!((out[4], out[16 + 4], out[32 + 4]), (1.0, 0.0, 0.0));
        // The right end of the row is the blue pixel.
        assert_eq!((out[7], out[32 + 7]), (0.0, 1.0));
    }
}
