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
pub mod names;
pub mod read;
pub mod recorder;
pub mod records;
pub mod schemas;
pub mod segments;
pub mod verify;
pub mod write;

pub use saccade_components::rig::RigDescription;

pub use inspect::{ChannelCount, Inventory, inspect};
pub use names::{
    MODELS_METADATA, PROFILE, RUN_METADATA, SEGMENT_METADATA, label_set_name, label_set_named,
};
pub use recorder::{ModelsDescription, Recorder, RunDescription};
pub use records::ImageMode;
pub use write::record_stage;
