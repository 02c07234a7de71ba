//! Recordings: MCAP files a run writes and `saccade inspect` reads
//! (DESIGN §8).

pub mod inspect;
pub mod record;
pub mod schemas;

pub use inspect::{ChannelCount, Inventory, inspect};
pub use record::{ImageMode, Recorder, RunDescription, record_stage};

/// The MCAP header profile of saccade recordings.
pub const PROFILE: &str = "saccade";
/// The metadata record that describes the run.
pub const RUN_METADATA: &str = "saccade.run";
