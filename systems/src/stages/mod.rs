//! The stage systems: Map, Sample, Steer, Detect, Refine and Reweight
//! (DESIGN §5), one file per set, and the host's work on the rig clock
//! (`host`). Capture, Acquire and Record belong to the source and
//! recording plugins, which do I/O.
//!
//! Every random draw comes from a generator seeded by the run seed, the
//! stage and the purpose ([`stage_rng`]); entities are always visited in a
//! stable order (particle index, visit order, target id), never in query
//! order.

pub mod detect;
pub mod host;
pub mod map;
pub mod refine;
pub mod reweight;
pub mod rng;
pub mod sample;
pub mod segment;
pub mod steer;

pub use detect::detect_stage;
pub use host::{charge_detection, charge_planning, log_charge};
pub use map::map_panorama;
pub use refine::refine_stage;
pub use reweight::{forget_targets, reweight_stage};
pub use rng::stage_rng;
pub use sample::sample_stage;
pub use segment::segment_panorama;
pub use steer::steer_stage;

use bevy_ecs::prelude::*;

/// The named, chained system sets of one stage.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StageSet {
    Capture,
    Map,
    Sample,
    Steer,
    Acquire,
    Detect,
    Refine,
    Reweight,
    Record,
}

impl StageSet {
    pub const ORDER: [StageSet; 9] = [
        StageSet::Capture,
        StageSet::Map,
        StageSet::Sample,
        StageSet::Steer,
        StageSet::Acquire,
        StageSet::Detect,
        StageSet::Refine,
        StageSet::Reweight,
        StageSet::Record,
    ];
}
