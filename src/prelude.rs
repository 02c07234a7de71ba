//! What a plugin author needs, in one import: `use saccade::prelude::*;`.
//!
//! A plugin is a bevy [`Plugin`]: in `build` it may register detectors and
//! segmenters ([`RegisterModels`]) and add systems to the stage sets
//! ([`StageSchedule`], [`StageSet`]), ordered against the stage systems it
//! shares data with (the schedule refuses ambiguous pairs). Its binary
//! calls [`main_with`] from `main`. `plugins/example-detector` does both.

pub use crate::cli::{main_with, main_with_plugins};
pub use crate::models::{ModelContext, RegisterModels};
pub use crate::schedule::{RecordStep, SearchPlugins, StageSchedule};
pub use bevy_app::{App, Plugin};
pub use bevy_ecs::prelude::*;
pub use glam::DVec2;
pub use saccade_components::detect::{DetectError, Detection, Detector};
pub use saccade_components::search::{
    Detections, Observation, Origin, Particle, Progress, RigGeometry, SearchConfig, StageLog,
    StageRow, Target, Visit,
};
pub use saccade_components::segment::{
    LabelMap, PanoramaObject, SegmentError, Segmentation, Segmenter,
};
pub use saccade_components::{
    FieldOfRegard, Frame, Gaze, GazeBox, HostCosts, HostTime, HostTimeMode, RigClock, RigTime,
};
pub use saccade_systems::stages::{
    StageSet, charge_detection, charge_planning, detect_stage, forget_targets, map_panorama,
    refine_stage, reweight_stage, sample_stage, segment_panorama, steer_stage,
};
