//! A model in tract (`backend=tract`), the pure-Rust engine built into the
//! program.
//!
//! The file is decoded once; its declared inputs and outputs and its
//! metadata are read from the protobuf as written (a dimension named
//! rather than fixed is -1, as ONNX Runtime reports it), and every
//! operator is looked up before anything is built, so a model tract cannot
//! run is refused with the operator's name. tract optimises a model for
//! one input shape: a plan is made the first time a shape is run (tens of
//! milliseconds) and kept, the latest [`PLANS_KEPT`], so a search's few
//! batch sizes and its one panorama size are each optimised once.

use super::session::{Backend, Elem, Layout, Session, TensorInfo};
use super::session::{Outputs, Values};
use std::sync::Arc;
use tract_linalg::multithread::Executor;
use tract_onnx::pb;
use tract_onnx::prelude::*;

/// Input shapes whose optimised plans are kept.
pub const PLANS_KEPT: usize = 8;

/// The edit of tract's detected instruction set that every model runs
/// under (tract's `TRACT_CPU_ISA` knob): no AVX-512 kernels. tract picks
/// its kernels by the CPU, and its AVX-512 ones sum in another order than
/// its AVX2/FMA ones, so the same model on the same frame scores a few ulp
/// apart (6e-8 on the shipped detector), and a recording made on one
/// machine would not verify from its frames on another (DESIGN §7). With
/// the kernels every x86_64 CPU since 2013 has, they agree bit for bit.
/// A `TRACT_CPU_ISA` in the environment is left to say otherwise.
pub const PORTABLE_ISA: &str = "-avx512f";

/// Keeps tract to [`PORTABLE_ISA`], once a process, before its first
/// kernel is chosen.
fn portable_kernels() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("TRACT_CPU_ISA").is_none() {
            tract_linalg::knobs::TRACT_CPU_ISA.set(Some(PORTABLE_ISA.to_string()));
        }
    });
}

type Plan = Arc<TypedRunnableModel>;

/// A model loaded into tract.
pub struct TractSession {
    model: InferenceModel,
    inputs: Vec<TensorInfo>,
    outputs: Vec<TensorInfo>,
    metadata: Vec<(String, String)>,
    /// Plans by input shape, the latest used last.
    plans: Vec<([usize; 4], Plan)>,
    executor: Option<Executor>,
    layout: Layout,
}

impl TractSession {
    /// `bytes` decoded and checked: every operator one tract implements.
    pub fn load(bytes: &[u8], threads: usize, layout: Layout) -> Result<TractSession, String> {
        portable_kernels();
        let onnx = tract_onnx::onnx();
        let proto = onnx
            .proto_model_for_read(&mut &bytes[..])
            .map_err(|e| format!("tract cannot read it (expected an ONNX model file): {e}"))?;
        let graph = proto
            .graph
            .as_ref()
            .ok_or("tract cannot read it: the file holds no graph")?;
        let missing = unsupported_ops(&onnx, graph);
        if !missing.is_empty() {
            return Err(format!(
                "the built-in engine (tract) does not implement the ONNX operator{} {}; \
                 run it with backend=ort",
                if missing.len() > 1 { "s" } else { "" },
                missing.join(", ")
            ));
        }
        check_constant_shapes(graph)?;
        let initialised: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let inputs = graph
            .input
            .iter()
            .filter(|i| !initialised.contains(&i.name.as_str()))
            .map(info)
            .collect();
        let outputs = graph.output.iter().map(info).collect();
        let metadata = proto
            .metadata_props
            .iter()
            .map(|e| (e.key.clone(), e.value.clone()))
            .collect();
        let model = onnx
            .model_for_proto_model(&proto)
            .map_err(|e| format!("tract cannot build it: {e:#}"))?;
        let executor = (threads > 1).then(|| Executor::multithread(threads));
        Ok(TractSession {
            model,
            inputs,
            outputs,
            metadata,
            plans: Vec::new(),
            executor,
            layout,
        })
    }

    /// The plan for `shape`, made if it is new.
    fn plan(&mut self, shape: [usize; 4]) -> Result<Plan, String> {
        if let Some(i) = self.plans.iter().position(|(s, _)| *s == shape) {
            let entry = self.plans.remove(i);
            self.plans.push(entry);
        } else {
            let plan = optimise(&self.model, shape, self.executor.clone(), self.layout)
                .map_err(|e| format!("tract cannot run it on an input {shape:?}: {e}"))?;
            if self.plans.len() == PLANS_KEPT {
                self.plans.remove(0);
            }
            self.plans.push((shape, plan));
        }
        Ok(self.plans.last().expect("just pushed").1.clone())
    }
}

/// The most memory one tensor of a model's computation may take: 1 GiB
/// (the shipped models' largest take a few MB; a 640×640 YOLO export's
/// about 100 MB).
pub const TENSOR_BYTES: u64 = 1 << 30;

/// The model made for one input shape, checked, optimised, and its plan.
///
/// A model is input like any other: a 300-byte file can ask for a tensor
/// of 256 GiB (`ConstantOfShape` of a large constant shape), which tract
/// would allocate while folding constants, and its allocator panics when
/// that fails. So every tensor's size is checked once the shapes are known
/// and before anything is folded or run ([`TENSOR_BYTES`]), and a panic
/// inside tract all the same becomes an error naming the model, not a
/// crash.
fn optimise(
    model: &InferenceModel,
    shape: [usize; 4],
    executor: Option<Executor>,
    layout: Layout,
) -> Result<Plan, String> {
    let build = || -> Result<Plan, String> {
        let typed = model
            .clone()
            .with_input_fact(0, f32::fact(shape).into())
            .and_then(|m| m.into_typed())
            .map_err(|e| format!("{e:#}"))?;
        check_tensor_sizes(&typed)?;
        let mut typed = typed.into_decluttered().map_err(|e| format!("{e:#}"))?;
        if layout == Layout::ChannelsLastIfDepthwise {
            channels_last_if_depthwise(&mut typed).map_err(|e| format!("{e:#}"))?;
        }
        let options = RunOptions {
            executor,
            ..Default::default()
        };
        typed
            .into_optimized()
            .and_then(|m| m.into_runnable_with_options(&options))
            .map_err(|e| format!("{e:#}"))
    };
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(build))
        .unwrap_or_else(|_| Err("tract failed while building it (see the message above)".into()))
}

/// Runs a model with depthwise convolutions channels-last.
///
/// tract's depthwise kernel is vectorised over channels when they are the
/// innermost axis, and walks each channel's plane on its own when they are
/// not (ONNX's NCHW). tract's `conv_nhwc` transform moves every
/// convolution channels-last. Measured side by side
/// (`cargo bench --bench onnx`, columns `tract` and `nchw`), it makes the
/// shipped detector, whose body is depthwise blocks, about 10 % faster at
/// batch 1 and 25 % at batch 8, with bit-identical outputs; moving only
/// the depthwise convolutions gained nothing at batch 1 (the moves around
/// each cost what the kernel saved). A model with no depthwise convolution
/// has nothing to gain. The shipped panorama model, a few depthwise
/// convolutions among plain ones on planes up to 1440×1200, runs 1.6–2.2×
/// slower channels-last at every size measured (bit-identical outputs
/// too), so the panorama segmenter asks for [`Layout::AsWritten`].
fn channels_last_if_depthwise(model: &mut TypedModel) -> TractResult<()> {
    use tract_onnx::tract_core::ops::cnn::Conv;
    let depthwise = model.nodes().iter().any(|n| {
        n.op_as::<Conv>().is_some_and(|c| {
            c.group != 1 && c.group == c.input_channels() && c.group == c.output_channels()
        })
    });
    if depthwise && let Some(t) = tract_onnx::tract_core::transform::get_transform("conv_nhwc")? {
        model.transform(&*t)?;
    }
    Ok(())
}

/// Refuses a model whose operators make a tensor from a constant shape
/// (`ConstantOfShape`, `Expand`, `RandomNormal`, `RandomUniform`) beyond
/// [`TENSOR_BYTES`], read from the file before tract builds anything: tract
/// computes such constants while it works out the shapes.
fn check_constant_shapes(graph: &pb::GraphProto) -> Result<(), String> {
    let int64s = |t: &pb::TensorProto| -> Option<Vec<i64>> {
        if t.data_type != 7 {
            return None;
        }
        if !t.int64_data.is_empty() {
            return Some(t.int64_data.clone());
        }
        Some(
            t.raw_data
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")))
                .collect(),
        )
    };
    let mut constants: Vec<(&str, Vec<i64>)> = graph
        .initializer
        .iter()
        .filter_map(|t| Some((t.name.as_str(), int64s(t)?)))
        .collect();
    for node in graph.node.iter().filter(|n| n.op_type == "Constant") {
        let value = node.attribute.iter().find(|a| a.name == "value");
        if let (Some(out), Some(t)) = (node.output.first(), value.and_then(|a| a.t.as_ref()))
            && let Some(v) = int64s(t)
        {
            constants.push((out.as_str(), v));
        }
    }
    let constant = |name: &str| constants.iter().find(|(n, _)| *n == name).map(|(_, v)| v);
    for node in &graph.node {
        let dims = match node.op_type.as_str() {
            "ConstantOfShape" => node.input.first().and_then(|i| constant(i)).cloned(),
            "Expand" => node.input.get(1).and_then(|i| constant(i)).cloned(),
            "RandomNormal" | "RandomUniform" => node
                .attribute
                .iter()
                .find(|a| a.name == "shape")
                .map(|a| a.ints.clone()),
            _ => None,
        };
        let Some(dims) = dims else { continue };
        let bytes = dims
            .iter()
            .try_fold(4u64, |b, &d| b.checked_mul(d.max(0) as u64))
            .unwrap_or(u64::MAX);
        if bytes > TENSOR_BYTES {
            return Err(format!(
                "its node `{}` ({}) makes a tensor of {dims:?}, {:.1} GiB, beyond the {} GiB a \
                 tensor may take",
                node.name,
                node.op_type,
                bytes as f64 / (1u64 << 30) as f64,
                TENSOR_BYTES >> 30
            ));
        }
    }
    Ok(())
}

/// Refuses a model with a tensor of known shape beyond [`TENSOR_BYTES`].
fn check_tensor_sizes(model: &TypedModel) -> Result<(), String> {
    for node in model.nodes() {
        for out in &node.outputs {
            let Some(dims) = out.fact.shape.as_concrete() else {
                continue;
            };
            let bytes = dims
                .iter()
                .try_fold(out.fact.datum_type.size_of() as u64, |b, &d| {
                    b.checked_mul(d as u64)
                })
                .unwrap_or(u64::MAX);
            if bytes > TENSOR_BYTES {
                return Err(format!(
                    "its node `{}` ({}) makes a tensor of {dims:?} {:?}, {:.1} GiB, beyond the \
                     {} GiB a tensor may take",
                    node.name,
                    node.op.name(),
                    out.fact.datum_type,
                    bytes as f64 / (1u64 << 30) as f64,
                    TENSOR_BYTES >> 30
                ));
            }
        }
    }
    Ok(())
}

/// The operators of `graph` (and of its subgraphs) tract has no builder
/// for, by name, each once.
fn unsupported_ops(onnx: &tract_onnx::Onnx, graph: &pb::GraphProto) -> Vec<String> {
    let mut missing = Vec::new();
    let mut graphs = vec![graph];
    while let Some(g) = graphs.pop() {
        for node in &g.node {
            if !onnx.op_register.0.contains_key(&node.op_type) && !missing.contains(&node.op_type) {
                missing.push(node.op_type.clone());
            }
            for attr in &node.attribute {
                graphs.extend(attr.g.iter());
                graphs.extend(attr.graphs.iter());
            }
        }
    }
    missing.sort();
    missing
}

/// A declared input or output as written in the file.
fn info(v: &pb::ValueInfoProto) -> TensorInfo {
    use pb::tensor_shape_proto::dimension::Value as Dim;
    let tensor = v.r#type.as_ref().and_then(|t| match &t.value {
        Some(pb::type_proto::Value::TensorType(t)) => Some(t),
        _ => None,
    });
    let elem = match tensor.map(|t| t.elem_type) {
        Some(1) => Elem::F32,
        Some(7) => Elem::I64,
        Some(other) => Elem::Other(
            pb::tensor_proto::DataType::try_from(other)
                .map(|d| format!("{d:?}").to_lowercase())
                .unwrap_or_else(|_| format!("element type {other}")),
        ),
        None => Elem::Other("not a tensor".into()),
    };
    let shape = tensor
        .and_then(|t| t.shape.as_ref())
        .map(|s| {
            s.dim
                .iter()
                .map(|d| match d.value {
                    Some(Dim::DimValue(v)) if v >= 0 => v,
                    _ => -1,
                })
                .collect()
        })
        .unwrap_or_default();
    TensorInfo {
        name: v.name.clone(),
        elem,
        shape,
    }
}

impl Session for TractSession {
    fn backend(&self) -> Backend {
        Backend::Tract
    }

    fn inputs(&self) -> &[TensorInfo] {
        &self.inputs
    }

    fn outputs(&self) -> &[TensorInfo] {
        &self.outputs
    }

    fn metadata(&self, key: &str) -> Option<String> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.clone())
    }

    fn run(&mut self, shape: [usize; 4], data: Vec<f32>) -> Result<Outputs, String> {
        let plan = self.plan(shape)?;
        let input = tract_ndarray::Array4::from_shape_vec(shape, data)
            .map_err(|e| e.to_string())?
            .into_tensor();
        let results = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            plan.run(tvec![input.into()])
        }))
        .map_err(|_| "tract failed while running it (see the message above)".to_string())?
        .map_err(|e| format!("tract: {e:#}"))?;
        let mut out = Outputs::default();
        for (info, t) in self.outputs.iter().zip(results.iter()) {
            let shape = t.shape().iter().map(|&d| d as i64).collect();
            let values = if t.datum_type() == f32::datum_type() {
                t.to_plain_array_view::<f32>()
                    .map(|v| Values::F32(v.iter().copied().collect()))
            } else if t.datum_type() == i64::datum_type() {
                t.to_plain_array_view::<i64>()
                    .map(|v| Values::I64(v.iter().copied().collect()))
            } else {
                continue;
            };
            out.push(&info.name, shape, values.map_err(|e| e.to_string())?);
        }
        Ok(out)
    }
}
