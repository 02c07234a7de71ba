//! Camera frames: pixels plus when and where they were taken.

use crate::geometry::Gaze;
use crate::time::{RigDuration, RigTime};

/// An 8-bit RGB frame from either camera, rows top to bottom, `3·width`
/// bytes a row.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    /// Start of the exposure on the rig clock.
    pub exposure_start: RigTime,
    pub exposure: RigDuration,
    /// For search frames: the mirror's gaze at the start of the exposure.
    /// For panoramas: the wide camera's optical axis.
    pub gaze: Gaze,
    /// The camera's frame counter (dropped frames leave gaps).
    pub sequence: u64,
    /// The camera's own timestamp of the frame, ns on its clock (real
    /// cameras only; `exposure_start` is it mapped onto the rig clock).
    pub device_time_ns: Option<u64>,
}

impl Frame {
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}
