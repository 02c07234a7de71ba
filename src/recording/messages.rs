//! A stage's messages, made once (`super::write`) for each output that
//! takes them: the file (`super::recorder`) and the live view.

use super::channels::Chan;
use saccade_components::RigTime;

/// A message made once for the outputs that take it.
pub struct Msg {
    pub chan: Chan,
    pub at: RigTime,
    pub data: Vec<u8>,
    pub file: bool,
    pub live: bool,
}

/// A stage's messages: its images (a new panorama, the PPM posterior, the
/// kept search frames, with their overlays), then its decisions (the new
/// panorama's header and segmentation, particles, mirror commands,
/// detections, targets, the stage row). The file writes each kind as a
/// chunk: a replay from recorded detections skips the first kind unread
/// ([`super::lean::without_chunks_of`]), and a cut file keeps every stage
/// whose decisions it holds with its images, which come first.
#[derive(Default)]
pub struct StageMessages {
    pub images: Vec<Msg>,
    pub decisions: Vec<Msg>,
}

impl Msg {
    /// A message for `who`: (the file, the live view).
    pub fn new(chan: Chan, at: RigTime, data: Vec<u8>, who: (bool, bool)) -> Msg {
        let (file, live) = who;
        Msg {
            chan,
            at,
            data,
            file,
            live,
        }
    }
}
