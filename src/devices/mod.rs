//! Real devices: the mirror controller's serial protocol, its host driver
//! and its emulator; GenICam cameras through Aravis (cargo feature
//! `aravis`). Everything here implements or serves the device
//! traits of `saccade_components::devices`, so the search does not know
//! whether a simulated, emulated or real mirror answers.

pub mod camera;
pub mod controller;
pub mod emulate;
#[cfg(feature = "aravis")]
pub mod genicam;
pub mod open;
pub mod pixels;
pub mod protocol;
pub mod replies;
pub mod rig_file;
pub mod serial_mirror;

pub use controller::{Controller, ControllerConfig, ControllerFaults};
pub use serial_mirror::{Link, LinkPolicy, MirrorPort, SerialMirror};
