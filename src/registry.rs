//! Detectors and segmenters by name, so plugins slot in beside the
//! built-in ones: `--detector NAME[:ARGS]`, `--segmenter NAME[:ARGS]`.

use crate::vision::palette::LabelSet;
use crate::vision::{BuiltinDetector, BuiltinSegmenter};
use bevy_ecs::resource::Resource;
use saccade_components::detect::Detector;
use saccade_components::segment::Segmenter;
use std::collections::BTreeMap;

/// What a factory knows about the run it builds for.
#[derive(Clone, Copy, Debug)]
pub struct ModelContext {
    pub labels: LabelSet,
}

pub type DetectorFactory = fn(args: &str, ctx: &ModelContext) -> Result<Box<dyn Detector>, String>;
pub type SegmenterFactory =
    fn(args: &str, ctx: &ModelContext) -> Result<Box<dyn Segmenter>, String>;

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
        r.register_segmenter("builtin", |_, ctx| {
            Ok(Box::new(BuiltinSegmenter::new(ctx.labels)))
        });
        r
    }
}

impl ModelRegistry {
    pub fn register_detector(&mut self, name: &str, factory: DetectorFactory) {
        self.detectors.insert(name.to_owned(), factory);
    }

    pub fn register_segmenter(&mut self, name: &str, factory: SegmenterFactory) {
        self.segmenters.insert(name.to_owned(), factory);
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
