//! saccade's behaviour: the staged systems of the search (DESIGN §5).
//!
//! Systems here are pure functions of the world: no I/O, no clocks, no global
//! RNG. The search engine's stages (Map, Sample, Steer, Detect, Refine,
//! Reweight) land here; the rig and its simulator live in the `saccade`
//! crate, which assembles them.

pub use saccade_components as components;
