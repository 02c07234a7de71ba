//! Models: the learned pair shipped inside the program and users' ONNX
//! models ([`onnx`]) on two engines ([`engine`]: tract built in, ONNX
//! Runtime loaded at run time), the pixel-rule detector and segmenter
//! ([`vision`]), and the registry that finds detectors and segmenters by
//! name, so plugins slot in beside the built-in ones: `--detector
//! NAME[:ARGS]`, `--segmenter NAME[:ARGS]`. The default is the learned
//! pair on tract ([`DEFAULT_DETECTOR`], [`DEFAULT_SEGMENTER`]).
//!
//! A plugin is a bevy `Plugin` whose `build` registers factories with
//! [`RegisterModels`] on the App of a search; a program that wants it hands
//! it to [`crate::cli::main_with`], which adds it to every search it builds
//! ([`crate::schedule::SearchPlugins`]). `plugins/example-detector` is a
//! complete one.

pub mod costs;
pub mod engine;
pub mod onnx;
pub mod vision;

/// The detector a run uses unless told otherwise: the shipped learned
/// detector on the built-in engine.
pub const DEFAULT_DETECTOR: &str = "learned";
/// The segmenter a run uses unless told otherwise: the built-in label map
/// with the shipped panorama model's objects, on the built-in engine.
pub const DEFAULT_SEGMENTER: &str = "learned";

use bevy_app::App;
use bevy_ecs::resource::Resource;
use saccade_components::detect::Detector;
use saccade_components::segment::Segmenter;
use std::collections::BTreeMap;
use std::sync::Arc;
use vision::palette::LabelSet;
use vision::{BuiltinDetector, BuiltinSegmenter};

/// What a factory knows about the run it builds for.
#[derive(Clone, Debug)]
pub struct ModelContext {
    pub labels: LabelSet,
    /// `--onnxruntime`: where ONNX Runtime is, if the user said.
    pub onnxruntime: Option<std::path::PathBuf>,
}

/// Builds a detector from the `ARGS` of `NAME[:ARGS]`.
pub trait DetectorFn:
    Fn(&str, &ModelContext) -> Result<Box<dyn Detector>, String> + Send + Sync + 'static
{
}
impl<F> DetectorFn for F where
    F: Fn(&str, &ModelContext) -> Result<Box<dyn Detector>, String> + Send + Sync + 'static
{
}

/// Builds a segmenter from the `ARGS` of `NAME[:ARGS]`.
pub trait SegmenterFn:
    Fn(&str, &ModelContext) -> Result<Box<dyn Segmenter>, String> + Send + Sync + 'static
{
}
impl<F> SegmenterFn for F where
    F: Fn(&str, &ModelContext) -> Result<Box<dyn Segmenter>, String> + Send + Sync + 'static
{
}

pub type DetectorFactory = Arc<dyn DetectorFn>;
pub type SegmenterFactory = Arc<dyn SegmenterFn>;

/// The registered models, in name order.
#[derive(Resource, Clone)]
pub struct ModelRegistry {
    detectors: BTreeMap<String, DetectorFactory>,
    segmenters: BTreeMap<String, SegmenterFactory>,
}

impl Default for ModelRegistry {
    fn default() -> Self {
        let mut r = ModelRegistry {
            detectors: BTreeMap::new(),
            segmenters: BTreeMap::new(),
        };
        r.register_detector("builtin", |_, ctx| {
            Ok(Box::new(BuiltinDetector::new(ctx.labels)))
        });
        r.register_detector("learned", |args, ctx| {
            let spec = onnx::OnnxSpec::learned(args)?;
            Ok(Box::new(onnx::OnnxDetector::load(
                &spec,
                ctx.onnxruntime.as_deref(),
            )?))
        });
        r.register_detector("onnx", |args, ctx| {
            let spec = onnx::OnnxSpec::onnx(args)?;
            Ok(Box::new(onnx::OnnxDetector::load(
                &spec,
                ctx.onnxruntime.as_deref(),
            )?))
        });
        r.register_segmenter("builtin", |_, ctx| {
            Ok(Box::new(BuiltinSegmenter::new(ctx.labels)))
        });
        r.register_segmenter("learned", |args, ctx| {
            let spec = onnx::PanoramaSpec::parse(args)?;
            Ok(Box::new(onnx::LearnedSegmenter::load(
                &spec,
                ctx.labels,
                ctx.onnxruntime.as_deref(),
            )?))
        });
        r.register_segmenter("onnx", |args, ctx| {
            let spec = onnx::SegmenterSpec::parse(args)?;
            Ok(Box::new(onnx::OnnxSegmenter::load(
                &spec,
                ctx.onnxruntime.as_deref(),
            )?))
        });
        r
    }
}

impl ModelRegistry {
    /// Registers (or replaces) the detector `name`.
    pub fn register_detector(&mut self, name: &str, factory: impl DetectorFn) {
        self.detectors.insert(name.to_owned(), Arc::new(factory));
    }

    /// Registers (or replaces) the segmenter `name`.
    pub fn register_segmenter(&mut self, name: &str, factory: impl SegmenterFn) {
        self.segmenters.insert(name.to_owned(), Arc::new(factory));
    }

    pub fn detector_names(&self) -> Vec<&str> {
        self.detectors.keys().map(String::as_str).collect()
    }

    /// Builds `NAME[:ARGS]`; an unknown name lists the known ones.
    pub fn detector(&self, spec: &str, ctx: &ModelContext) -> Result<Box<dyn Detector>, String> {
        let (name, args) = spec.split_once(':').unwrap_or((spec, ""));
        let f = self.detectors.get(name).ok_or_else(|| {
            format!(
                "unknown detector `{name}`; known: {}",
                self.detector_names().join(", ")
            )
        })?;
        f(args, ctx)
    }

    pub fn segmenter(&self, spec: &str, ctx: &ModelContext) -> Result<Box<dyn Segmenter>, String> {
        let (name, args) = spec.split_once(':').unwrap_or((spec, ""));
        let f = self.segmenters.get(name).ok_or_else(|| {
            let known: Vec<&str> = self.segmenters.keys().map(String::as_str).collect();
            format!("unknown segmenter `{name}`; known: {}", known.join(", "))
        })?;
        f(args, ctx)
    }
}

/// Registration from a plugin's `build`: `app.register_detector(…)`.
pub trait RegisterModels {
    fn register_detector(&mut self, name: &str, factory: impl DetectorFn) -> &mut Self;

    fn register_segmenter(&mut self, name: &str, factory: impl SegmenterFn) -> &mut Self;
}

impl RegisterModels for App {
    fn register_detector(&mut self, name: &str, factory: impl DetectorFn) -> &mut Self {
        self.world_mut()
            .get_resource_or_insert_with(ModelRegistry::default)
            .register_detector(name, factory);
        self
    }

    fn register_segmenter(&mut self, name: &str, factory: impl SegmenterFn) -> &mut Self {
        self.world_mut()
            .get_resource_or_insert_with(ModelRegistry::default)
            .register_segmenter(name, factory);
        self
    }
}
