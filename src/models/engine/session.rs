//! What an engine is and gives: which one (`Backend`), a model's declared
//! tensors, the `Session` both engines implement, and a model's outputs as
//! plain tensors (`Outputs`), whichever engine ran it.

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

/// The values of one output tensor.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

/// A model's outputs by name, in the model's order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outputs(pub Vec<(String, Vec<i64>, Values)>);

impl Outputs {
    pub fn push(&mut self, name: &str, shape: Vec<i64>, values: Values) {
        self.0.push((name.to_owned(), shape, values));
    }

    /// The first output's name (the one output of the YOLO layouts).
    pub fn first(&self) -> Result<&str, String> {
        self.0
            .first()
            .map(|(n, _, _)| n.as_str())
            .ok_or_else(|| "the model gave no output".to_string())
    }

    pub fn get(&self, name: &str) -> Result<(&[i64], &Values), String> {
        self.0
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, s, v)| (s.as_slice(), v))
            .ok_or_else(|| format!("the model gave no output `{name}`"))
    }

    /// A float32 output's shape and values.
    pub fn f32(&self, name: &str) -> Result<(&[i64], &[f32]), String> {
        match self.get(name)? {
            (s, Values::F32(v)) => Ok((s, v)),
            _ => Err(format!("output `{name}` is not float32")),
        }
    }

    /// An int64 output's shape and values.
    pub fn i64(&self, name: &str) -> Result<(&[i64], &[i64]), String> {
        match self.get(name)? {
            (s, Values::I64(v)) => Ok((s, v)),
            _ => Err(format!("output `{name}` is not int64")),
        }
    }
}
