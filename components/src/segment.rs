//! The segmenter contract: a panorama in, a label map and the targets it
//! can already see ("panorama objects", each with a confidence) out — the
//! paper's `S_1 ∪ … ∪ S_n = SemSegModel(I_w)` and `B_O`.

use crate::frame::Frame;
use crate::scene::Label;
use glam::DVec2;

/// Labels on a grid of `cell`×`cell` wide pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelMap {
    pub cols: usize,
    pub rows: usize,
    /// Wide pixels per cell side.
    pub cell: usize,
    pub labels: Vec<Label>,
}

impl LabelMap {
    pub fn at(&self, col: usize, row: usize) -> Label {
        self.labels[row * self.cols + col]
    }

    /// Wide-pixel centre of a cell.
    pub fn cell_centre(&self, col: usize, row: usize) -> DVec2 {
        (DVec2::new(col as f64, row as f64) + 0.5) * self.cell as f64
    }
}

/// A target seen in the panorama: its box in wide pixels and the
/// segmenter's confidence in it.
#[derive(Clone, Debug, PartialEq)]
pub struct PanoramaObject {
    pub min: DVec2,
    pub max: DVec2,
    pub confidence: f64,
}

/// What a segmenter makes of one panorama.
#[derive(Clone, Debug, PartialEq)]
pub struct Segmentation {
    pub map: LabelMap,
    pub objects: Vec<PanoramaObject>,
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("segmenter {segmenter}: {message}")]
pub struct SegmentError {
    pub segmenter: String,
    pub message: String,
}

/// A semantic segmenter of panoramas.
pub trait Segmenter: Send + Sync {
    fn name(&self) -> &str;
    fn segment(&mut self, panorama: &Frame) -> Result<Segmentation, SegmentError>;
}
