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

impl Segmentation {
    /// Checks the label map covers a `w`×`h` panorama as a grid can (at
    /// most one cell over on each axis) and holds a label per cell; drops
    /// the objects that are not finite boxes with a confidence in [0, 1].
    /// Returns how many it dropped.
    pub fn check(&mut self, w: u32, h: u32) -> Result<usize, String> {
        let m = &self.map;
        let fits = |n: usize, side: u32| {
            n.checked_mul(m.cell)
                .is_some_and(|px| px <= side as usize + m.cell)
        };
        if m.cell == 0 || !fits(m.cols, w) || !fits(m.rows, h) || m.labels.len() != m.cols * m.rows
        {
            return Err(format!(
                "its label map is {}×{} cells of {} px with {} labels, which does not cover a \
                 {w}×{h} panorama",
                m.cols,
                m.rows,
                m.cell,
                m.labels.len()
            ));
        }
        let before = self.objects.len();
        self.objects.retain(PanoramaObject::is_valid);
        Ok(before - self.objects.len())
    }
}

impl PanoramaObject {
    /// A finite box with `min ≤ max` and a confidence in [0, 1].
    pub fn is_valid(&self) -> bool {
        self.min.is_finite()
            && self.max.is_finite()
            && self.min.cmple(self.max).all()
            && (0.0..=1.0).contains(&self.confidence)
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
    /// The inference engine that runs the segmenter's model (`tract`,
    /// `ort`), if it has one.
    fn engine(&self) -> Option<&str> {
        None
    }
}

#[cfg(test)]
mod checks {
    use super::*;

    fn segmentation(cols: usize, rows: usize, labels: usize) -> Segmentation {
        Segmentation {
            map: LabelMap {
                cols,
                rows,
                cell: 4,
                labels: vec![Label::Road; labels],
            },
            objects: vec![
                PanoramaObject {
                    min: DVec2::ZERO,
                    max: DVec2::splat(8.0),
                    confidence: 0.9,
                },
                PanoramaObject {
                    min: DVec2::ZERO,
                    max: DVec2::new(f64::NAN, 8.0),
                    confidence: 0.9,
                },
                PanoramaObject {
                    min: DVec2::ZERO,
                    max: DVec2::splat(8.0),
                    confidence: 1.5,
                },
            ],
        }
    }

    #[test]
    fn a_map_must_cover_its_panorama_and_bad_objects_are_dropped() {
        // 40×30 px in 4-px cells: 10×7 (floor) or 10×8 (one over) cells.
        let mut s = segmentation(10, 7, 70);
        assert_eq!(s.check(40, 30), Ok(2));
        assert_eq!(s.objects.len(), 1);
        assert!(segmentation(10, 8, 80).check(40, 30).is_ok());
        let e = segmentation(10, 7, 69).check(40, 30).unwrap_err();
        assert!(e.contains("10×7 cells of 4 px with 69 labels"), "{e}");
        assert!(segmentation(12, 7, 84).check(40, 30).is_err());
        assert!(segmentation(usize::MAX, 2, 0).check(40, 30).is_err());
    }
}
