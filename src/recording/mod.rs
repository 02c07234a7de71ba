//! Recordings: MCAP files a run writes and `saccade inspect` reads
//! (DESIGN §8).

pub mod inspect;
pub mod record;
pub mod replay;
pub mod schemas;

use crate::sim::SceneRenderer;
use crate::vision::palette::LabelSet;
use saccade_components::{CameraTiming, FieldOfRegard, MirrorModel, SearchOptics, WideCalibration};
use serde::{Deserialize, Serialize};

pub use inspect::{ChannelCount, Inventory, inspect};
pub use record::{ImageMode, Recorder, RunDescription, record_stage};

/// The MCAP header profile of saccade recordings.
pub const PROFILE: &str = "saccade";
/// The metadata record that describes the run.
pub const RUN_METADATA: &str = "saccade.run";

/// The rig a run used: what a replay needs to rebuild Steer's timing and the
/// geometry of gazes without the source that made the frames.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigDescription {
    pub optics: SearchOptics,
    pub wide: WideCalibration,
    pub mirror: MirrorModel,
    pub search_timing: CameraTiming,
    pub wide_timing: CameraTiming,
    pub field: FieldOfRegard,
}

impl RigDescription {
    /// The simulated rig that renders `renderer`'s scene.
    pub fn of(renderer: &SceneRenderer) -> RigDescription {
        RigDescription {
            optics: renderer.optics,
            wide: renderer.wide.clone(),
            mirror: MirrorModel {
                limits: renderer.scene.field,
                ..Default::default()
            },
            search_timing: CameraTiming::SEARCH,
            wide_timing: CameraTiming::WIDE,
            field: renderer.scene.field,
        }
    }
}

/// The name a label set is recorded under.
pub fn label_set_name(labels: LabelSet) -> &'static str {
    match labels {
        LabelSet::Outdoor => "outdoor",
        LabelSet::Indoor => "indoor",
    }
}

/// The label set a recorded name stands for.
pub fn label_set_named(name: &str) -> Option<LabelSet> {
    [LabelSet::Outdoor, LabelSet::Indoor]
        .into_iter()
        .find(|l| label_set_name(*l) == name)
}
