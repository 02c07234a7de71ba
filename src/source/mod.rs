//! Sources (DESIGN §6): what feeds the rig. The simulator ([`sim`]), real
//! devices (standing in for simulated ones in [`sim`]) and a recording
//! ([`replay`]) differ only in the devices and the ground truth they hand
//! to one [`rig::RigPlugin`]; nothing above Capture and Acquire knows
//! which. A replay from recorded detections also stands the recording in
//! for the detector and the segmenter ([`recorded`]).

pub mod recorded;
pub mod replay;
pub mod rig;
pub mod sim;
