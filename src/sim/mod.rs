//! The simulated rig: scenes, their rendering, ground truth and devices
//! (DESIGN §6). It is the default source of a run until real hardware is
//! attached, and it must be honest: see `generate` for how difficulty is
//! built in.

pub mod devices;
pub mod difficulty;
pub mod generate;
pub mod render;
pub mod scene_file;
pub mod truth;
pub mod world;

pub use devices::{SimFaults, SimMirror, SimSearchCamera, SimWideCamera};
pub use generate::{Knobs, Preset, generate};
pub use render::{SceneRenderer, SensorModel};
pub use truth::{TargetTruth, truth_at, visible_box, visible_fraction};
