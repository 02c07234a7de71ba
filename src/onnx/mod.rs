//! The ONNX Runtime backend: detectors users export themselves (YOLOv8 /
//! YOLO11, YOLO-NAS) and saccade's own uncertainty detector, run through
//! `ort` with the runtime library loaded at run time, and segmenters that
//! give per-pixel logits, and a learned panorama object detector.

pub mod decode;
pub mod detector;
pub mod panorama;
pub mod runtime;
pub mod segmenter;

pub use decode::Layout;
pub use detector::{OnnxDetector, OnnxSpec};
pub use panorama::{LearnedSegmenter, PanoramaSpec};
pub use segmenter::{OnnxSegmenter, SegmenterSpec};
