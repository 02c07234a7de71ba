//! saccade's behaviour: the staged systems of the search (DESIGN §5).
//!
//! Systems here are pure functions of the world: no I/O, no clocks, no global
//! RNG. Each paper equation is one small function with a test against a
//! hand-computed value: `F(S_r, T)`, `x_r`, `x_ro`/`x_rm` and `S_ro` in
//! [`ppm`]; the proposal `q` in [`sampling`]; `ĝ`, `p_i` and variance voting
//! in [`refine`]; the weight update and normalisation in [`reweight`].
//! Mirror scheduling is [`steer`]; the regions `S_r` of a label map are
//! [`labelling`]; the stage systems themselves are [`stages`].

pub use saccade_components as components;

pub mod coverage;
pub mod labelling;
pub mod posterior;
pub mod ppm;
pub mod refine;
pub mod reweight;
pub mod sampling;
pub mod stages;
pub mod steer;
#[cfg(test)]
mod testing;
pub mod track;
pub mod travel;
