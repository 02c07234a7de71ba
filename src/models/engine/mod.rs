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
pub mod tract;

use super::onnx::outputs::Outputs;
use std::path::Path;

/// Which engine runs a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// tract, built in.
    Tract,
    /// ONNX Runtime, loaded at run time.
    Ort,
}

impl Backend {
    /// `tract` or `ort`.
    pub fn named(v: &str) -> Option<Backend> {
        match v {
            "tract" => Some(Backend::Tract),
            "ort" => Some(Backend::Ort),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Backend::Tract => "tract",
            Backend::Ort => "ort",
        }
    }
}

/// How tract lays a model's tensors out while it runs it (ONNX Runtime
/// picks its own). Both give the same outputs bit for bit on the shipped
/// models (`tests/backends.rs`); only the speed differs, and it differs
/// by model, measured side by side (docs/models.md, "Two inference engines"):
/// the shipped detector runs about 10 % faster channels-last, the shipped
/// panorama model 1.6–2.2× slower (224×224 to 1440×1200).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Channels first, as the ONNX file has it: the panorama model's.
    AsWritten,
    /// Channels last when the model has a depthwise convolution: the
    /// detector's.
    ChannelsLastIfDepthwise,
}

/// A tensor's element type, as far as the decoders care.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Elem {
    F32,
    I64,
    /// Any other type, by its name.
    Other(String),
}

impl std::fmt::Display for Elem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Elem::F32 => f.write_str("float32"),
            Elem::I64 => f.write_str("int64"),
            Elem::Other(s) => f.write_str(s),
        }
    }
}

/// A declared input or output: its name, element type and shape (-1 where
/// a dimension is not fixed).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorInfo {
    pub name: String,
    pub elem: Elem,
    pub shape: Vec<i64>,
}

impl TensorInfo {
    /// `` `name` [1, 3, 224, 224] float32``.
    pub fn describe(&self) -> String {
        format!("`{}` {:?} {}", self.name, self.shape, self.elem)
    }
}

/// Each of a model's inputs or outputs described, for errors.
pub fn describe_all(infos: &[TensorInfo]) -> String {
    if infos.is_empty() {
        return "none".into();
    }
    infos
        .iter()
        .map(TensorInfo::describe)
        .collect::<Vec<_>>()
        .join(", ")
}

/// A model loaded into an engine.
pub trait Session: Send + Sync {
    fn backend(&self) -> Backend;
    fn inputs(&self) -> &[TensorInfo];
    fn outputs(&self) -> &[TensorInfo];
    /// A metadata entry of the model file (`metadata_props`), e.g. the
    /// class `names` of an ultralytics export.
    fn metadata(&self, key: &str) -> Option<String>;
    /// The model's outputs on its one input, float32 of `shape`.
    fn run(&mut self, shape: [usize; 4], data: Vec<f32>) -> Result<Outputs, String>;
}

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
