//! The names a recording is known by: its MCAP profile, its metadata
//! records, and how a label set is written in them.

use crate::models::vision::palette::LabelSet;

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
