//! A model in ONNX Runtime (`backend=ort`): the IR version checked before
//! the runtime sees the file, one inter-op thread, deterministic compute.

use super::session::{Backend, Elem, Session, TensorInfo};
use super::session::{Outputs, Values};
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{Session as OrtRun, SessionOutputs};
use ort::value::{Tensor, TensorElementType, ValueType};

/// The highest IR version ONNX Runtime 1.31 reads.
pub const MAX_IR: u64 = 13;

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

/// A model loaded into ONNX Runtime.
pub struct OrtSession {
    session: OrtRun,
    inputs: Vec<TensorInfo>,
    outputs: Vec<TensorInfo>,
}

impl OrtSession {
    /// A session on `bytes`: IR checked first, `threads` intra-op threads,
    /// one inter-op thread, deterministic compute.
    pub fn load(
        env: &ort::environment::Environment,
        bytes: &[u8],
        threads: usize,
    ) -> Result<OrtSession, String> {
        if let Some(ir) = ir_version(bytes).filter(|&v| v > MAX_IR) {
            return Err(format!(
                "it is ONNX IR version {ir}, and ONNX Runtime 1.31 reads IR ≤ {MAX_IR}; \
                 save it again with `model.ir_version = 9` (opset ≤ 21), or run it with backend=tract"
            ));
        }
        let opt = |e: ort::Error<ort::session::builder::SessionBuilder>| e.to_string();
        let builder = OrtRun::builder(env).map_err(|e| e.to_string())?;
        let builder = builder.with_intra_threads(threads).map_err(opt)?;
        let builder = builder.with_inter_threads(1).map_err(opt)?;
        let builder = builder.with_deterministic_compute(true).map_err(opt)?;
        let mut builder = builder
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(opt)?;
        let session = builder.commit_from_memory(bytes).map_err(|e| {
            format!("ONNX Runtime cannot load it (expected an ONNX model file): {e}")
        })?;
        let infos = |outlets: &[ort::value::Outlet]| {
            outlets
                .iter()
                .map(|o| info(o.name(), o.dtype()))
                .collect::<Vec<_>>()
        };
        Ok(OrtSession {
            inputs: infos(session.inputs()),
            outputs: infos(session.outputs()),
            session,
        })
    }
}

fn info(name: &str, v: &ValueType) -> TensorInfo {
    let (elem, shape) = match v {
        ValueType::Tensor { ty, shape, .. } => {
            let elem = match ty {
                TensorElementType::Float32 => Elem::F32,
                TensorElementType::Int64 => Elem::I64,
                other => Elem::Other(other.to_string()),
            };
            (elem, shape.to_vec())
        }
        other => (Elem::Other(format!("{other:?}")), Vec::new()),
    };
    TensorInfo {
        name: name.to_owned(),
        elem,
        shape,
    }
}

impl Session for OrtSession {
    fn backend(&self) -> Backend {
        Backend::Ort
    }

    fn inputs(&self) -> &[TensorInfo] {
        &self.inputs
    }

    fn outputs(&self) -> &[TensorInfo] {
        &self.outputs
    }

    fn metadata(&self, key: &str) -> Option<String> {
        self.session.metadata().ok()?.custom(key)
    }

    fn run(&mut self, shape: [usize; 4], data: Vec<f32>) -> Result<Outputs, String> {
        let name = self
            .inputs
            .first()
            .map(|i| i.name.clone())
            .ok_or("the model has no input")?;
        let shape = shape.map(|d| d as i64);
        let tensor = Tensor::from_array((shape, data)).map_err(|e| e.to_string())?;
        let outputs = self
            .session
            .run(ort::inputs![name.as_str() => tensor])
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
