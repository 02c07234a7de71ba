//! The built-in vision models: a panorama segmenter and a search-frame
//! detector that work from pixels alone.
//!
//! Both are small hand-built models whose colour and texture prototypes are
//! fitted to the look of the simulated rig — the role training data plays
//! for a learned model. They make honest mistakes (grey cars on grey roads,
//! concrete roofs that look like sidewalks, car-coloured containers), and
//! those mistakes are part of every experiment. Learned models slot in
//! through the `Detector` and `Segmenter` traits.

pub mod detector;
pub mod palette;
pub mod segmenter;

pub use detector::BuiltinDetector;
pub use segmenter::BuiltinSegmenter;
