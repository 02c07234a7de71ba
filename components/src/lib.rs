//! saccade's data: everything the search reasons about, and the contracts
//! that plugins and device drivers implement.
//!
//! This crate holds no behaviour beyond small pure functions of its own data
//! (geometry, unit conversions, the mirror's timing model), so the systems,
//! the simulator and the real drivers all agree on one definition of each
//! quantity. One exception: the active detector's worker thread
//! ([`worker`]), which both the sources (which hand it frames) and Detect
//! (which collects its answers) reach through the one resource. Units follow DESIGN §1: gaze in degrees of mirror angle, wide
//! pixels in the panorama, search pixels in one search frame.

pub mod calibration;
pub mod coverage;
pub mod detect;
pub mod devices;
pub mod frame;
pub mod geometry;
pub mod host;
pub mod limits;
pub mod method;
pub mod rig;
pub mod scene;
pub mod search;
pub mod segment;
pub mod time;
pub mod worker;

pub use calibration::{SearchOptics, WideCalibration};
pub use devices::{
    CameraTiming, DeviceError, DeviceHealth, Mirror, MirrorModel, MirrorMove, SearchCamera,
    WideCamera, gaze_cost,
};
pub use frame::Frame;
pub use geometry::{FieldOfRegard, Gaze, GazeBox, chebyshev};
pub use host::{HostCharge, HostCost, HostCosts, HostMeter, HostTime, HostTimeMode};
pub use scene::{
    Distractor, DistractorKind, Label, Motion, Occluder, OccluderKind, Pose, Region, Rgb, Scene,
    Shape, SizeClass, Target, TargetClass,
};
pub use time::{CameraClock, RigClock, RigDuration, RigTime};
