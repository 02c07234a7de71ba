//! ONNX models: saccade's own uncertainty detector and panorama model
//! (shipped inside the program), detectors users export themselves
//! (YOLOv8 / YOLO11, YOLO-NAS), and segmenters that give per-pixel logits;
//! each on either engine ([`crate::models::engine`]). This module reads
//! what the models say: their inputs, their outputs in each layout, their
//! class names.

pub mod classes;
pub mod decode;
pub mod detector;
pub mod input;
pub mod outputs;
pub mod panorama;
pub mod segmenter;
pub mod session;
pub mod spec;
pub mod threads;

pub use decode::Layout;
pub use detector::OnnxDetector;
pub use panorama::{LearnedSegmenter, PanoramaSpec};
pub use segmenter::{OnnxSegmenter, SegmenterSpec};
pub use spec::OnnxSpec;
pub use threads::{THREADS, parse_threads};

#[cfg(test)]
mod tests {
    #[test]
    fn thread_counts_are_capped_as_their_message_says() {
        let max = saccade_components::limits::THREADS_MAX;
        assert!(super::THREADS.ends_with(&format!("1 to {max}")));
        assert_eq!(super::parse_threads("1"), Some(1));
        assert_eq!(super::parse_threads(&max.to_string()), Some(max));
        for bad in ["0", "65", "100000", "-1", "x"] {
            assert_eq!(super::parse_threads(bad), None, "{bad}");
        }
    }
}
