//! Loading an ONNX model into an ONNX Runtime session, checked before
//! anything is allocated for it: the IR version the runtime reads, one
//! input `[batch, 3, H, W]` float32 within the memory budget, the thread
//! count; and how a model's inputs and outputs are described in errors.

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{TensorElementType, ValueType};
use std::path::Path;

/// Each of a model's inputs or outputs as `` `name` [shape] type``.
pub(crate) fn describe_outlets(outlets: &[ort::value::Outlet]) -> String {
    outlets
        .iter()
        .map(|o| format!("`{}` {}", o.name(), describe(o.dtype())))
        .collect::<Vec<_>>()
        .join(", ")
}

pub(crate) fn describe(v: &ValueType) -> String {
    match v {
        ValueType::Tensor { ty, shape, .. } => format!("{:?} {ty}", &shape[..]),
        other => format!("{other:?}"),
    }
}

/// A tensor's element type and shape (-1 where dynamic).
pub(crate) type TensorShape = (TensorElementType, Vec<i64>);

pub(crate) fn tensor_shape(v: &ValueType) -> Option<TensorShape> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ir_version_is_read_from_the_first_field() {
        assert_eq!(ir_version(&[0x08, 0x09, 0x12]), Some(9));
        assert_eq!(ir_version(&[0x08, 0x0e]), Some(14));
        assert_eq!(ir_version(&[0x08, 0x81, 0x01]), Some(129));
        assert_eq!(ir_version(b"this is not"), None);
    }
}
