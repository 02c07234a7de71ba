//! The two engines an ONNX model runs on, behind one small interface.
//!
//! - **tract** (`backend=tract`), pure Rust and built into the program:
//!   the shipped models run with nothing installed, so the default
//!   pipeline needs no Python, no wheel and no system library.
//! - **ONNX Runtime** (`backend=ort`), loaded at run time from a library
//!   the user installs ([`library`]): faster, and it runs every operator
//!   of the ONNX standard, so it is the default for users' own models.
//!
//! Both give a model's declared inputs and outputs, its metadata, and its
//! outputs on one float32 input, as [`Outputs`]; the decoders, the
//! detectors and the segmenters above know nothing of which engine ran.
//! Both run on the threads they are given (one by default), so a run gives
//! the same outputs each time on one machine; the two engines agree to
//! about 1e-6 (tests/backends.rs), not bit for bit, and a recording says
//! which one ran.

pub mod library;
pub mod onnxruntime;
pub mod session;
pub mod tract;

pub use session::{Backend, Elem, Layout, Outputs, Session, TensorInfo, Values, describe_all};
use std::path::Path;

/// `bytes` (an ONNX model file) loaded into `backend` on `threads` threads,
/// laid out as `layout` says where the engine lets us choose;
/// `onnxruntime` is where the user said ONNX Runtime is, if they did.
pub fn open(
    backend: Backend,
    bytes: &[u8],
    threads: usize,
    layout: Layout,
    onnxruntime: Option<&Path>,
) -> Result<Box<dyn Session>, String> {
    match backend {
        Backend::Tract => Ok(Box::new(tract::TractSession::load(bytes, threads, layout)?)),
        Backend::Ort => {
            let env = library::environment(onnxruntime)?;
            Ok(Box::new(onnxruntime::OrtSession::load(
                &env, bytes, threads,
            )?))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backends_are_named_as_users_type_them() {
        for b in [Backend::Tract, Backend::Ort] {
            assert_eq!(Backend::named(b.name()), Some(b));
        }
        assert_eq!(Backend::named("onnxruntime"), None);
        let t = TensorInfo {
            name: "images".into(),
            elem: Elem::F32,
            shape: vec![-1, 3, 224, 224],
        };
        assert_eq!(t.describe(), "`images` [-1, 3, 224, 224] float32");
        assert_eq!(describe_all(&[]), "none");
    }
}
