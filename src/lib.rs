//! saccade: wide-area multi-object search with a steerable high-speed camera.
//!
//! This crate assembles the product: the simulated rig, scene files, the
//! command line. Plugin authors depend on it alone; it re-exports the data
//! crate ([`components`]) and the behaviour crate ([`systems`]).

pub use saccade_components as components;
pub use saccade_systems as systems;

pub mod cli;
pub mod engine;
pub mod error;
pub mod eval;
pub mod registry;
pub mod run_cli;
pub mod scene_file;
pub mod sim;
pub mod timing;
pub mod vision;
