//! Recordings: MCAP files a run writes and `saccade inspect` reads
//! (DESIGN §8).

pub mod channels;
pub mod drift;
pub mod images;
pub mod inspect;
pub mod integrity;
pub mod keyframe;
pub mod lean;
pub mod lengths;
pub mod load;
pub mod messages;
pub mod modes;
pub mod read;
pub mod recorder;
pub mod records;
pub mod schemas;
pub mod segments;
pub mod verify;
pub mod write;

use crate::models::vision::palette::LabelSet;
pub use saccade_components::rig::RigDescription;

pub use inspect::{ChannelCount, Inventory, inspect};
pub use recorder::{ModelsDescription, Recorder, RunDescription};
pub use records::ImageMode;
pub use write::record_stage;

/// The MCAP header profile of saccade recordings.
pub const PROFILE: &str = "saccade";
/// The metadata record that describes the run.
pub const RUN_METADATA: &str = "saccade.run";
/// The metadata record that describes the models built for it.
pub const MODELS_METADATA: &str = "saccade.models";
/// The metadata record of a segment after a recording's first: its place
/// in the set and the stage it starts at (`docs/recording.md#segments`).
pub const SEGMENT_METADATA: &str = "saccade.segment";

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
