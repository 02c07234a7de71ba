//! Loading an ONNX model into an engine ([`crate::models::engine`]),
//! checked before anything is allocated for its input: one input
//! `[batch, 3, H, W]` float32 within the memory budget.

use crate::models::engine::{self, Backend, Elem, Session, TensorInfo, describe_all};
use std::path::Path;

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

/// A model loaded into an engine, with its checked input.
pub struct Loaded {
    pub session: Box<dyn Session>,
    /// The input's width and height.
    pub size: (u32, u32),
    /// Whether the batch is fixed at 1.
    pub single: bool,
}

/// A model loaded into `backend` and its input checked.
pub fn load_session(
    backend: Backend,
    bytes: &[u8],
    threads: usize,
    onnxruntime: Option<&Path>,
) -> Result<Loaded, String> {
    let layout = engine::Layout::ChannelsLastIfDepthwise;
    let session = engine::open(backend, bytes, threads, layout, onnxruntime)?;
    let (size, single) = check_input(session.inputs())?;
    Ok(Loaded {
        session,
        size,
        single,
    })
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
/// budget; its size and whether the batch is fixed at 1.
pub fn check_input(inputs: &[TensorInfo]) -> Result<((u32, u32), bool), String> {
    let expected =
        "expected one input [batch, 3, H, W] float32 (RGB, channels first, fixed H and W)";
    let [input] = inputs else {
        return Err(format!("{expected}, found {}", describe_all(inputs)));
    };
    let s = &input.shape;
    let ok = input.elem == Elem::F32
        && s.len() == 4
        && s[1] == 3
        && (1..=i64::from(u32::MAX)).contains(&s[2])
        && (1..=i64::from(u32::MAX)).contains(&s[3]);
    if !ok {
        return Err(format!("{expected}, found {}", describe_all(inputs)));
    }
    check_input_budget(s)?;
    if s[0] > 1 {
        return Err(format!(
            "its batch is fixed at {}; export it with a dynamic batch (or 1)",
            s[0]
        ));
    }
    Ok(((s[3] as u32, s[2] as u32), s[0] == 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(shape: &[i64]) -> Vec<TensorInfo> {
        vec![TensorInfo {
            name: "images".into(),
            elem: Elem::F32,
            shape: shape.to_vec(),
        }]
    }

    #[test]
    fn an_input_is_checked_for_its_layout_its_budget_and_its_batch() {
        assert_eq!(
            check_input(&input(&[-1, 3, 224, 224])),
            Ok(((224, 224), false))
        );
        assert_eq!(
            check_input(&input(&[1, 3, 640, 480])),
            Ok(((480, 640), true))
        );
        let e = check_input(&input(&[1, 3, 8192, 8192])).unwrap_err();
        assert!(
            e.contains("[1, 3, 8192, 8192]") && e.contains("768 MiB"),
            "{e}"
        );
        let e = check_input(&input(&[4, 3, 224, 224])).unwrap_err();
        assert!(e.contains("batch is fixed at 4"), "{e}");
        for bad in [&[-1, 1, 224, 224][..], &[-1, 3, -1, 224], &[3, 224, 224]] {
            let e = check_input(&input(bad)).unwrap_err();
            assert!(e.contains("expected one input [batch, 3, H, W]"), "{e}");
        }
        assert!(check_input(&[]).unwrap_err().contains("found none"));
    }
}
