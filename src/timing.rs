//! Host compute time of the models and the renderer, measured around them
//! (never inside the stage systems, which only see rig time). These figures
//! are reported, never used to decide anything.

use saccade_components::detect::{DetectError, Detection, Detector};
use saccade_components::segment::{SegmentError, Segmentation, Segmenter};
use saccade_components::{
    CameraTiming, DeviceError, DeviceHealth, Frame, MirrorMove, RigTime, SearchCamera, WideCamera,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Accumulated wall-clock nanoseconds per component.
#[derive(Debug, Default)]
pub struct HostTimes {
    pub detector_ns: AtomicU64,
    pub segmenter_ns: AtomicU64,
    pub render_ns: AtomicU64,
    /// Scoring against the simulator's ground truth: evaluation, not search
    /// work (a real rig has no truth to score against).
    pub scoring_ns: AtomicU64,
    /// Encoding and writing the recording.
    pub recording_ns: AtomicU64,
    pub detector_frames: AtomicU64,
}

impl HostTimes {
    fn add(slot: &AtomicU64, since: Instant) {
        slot.fetch_add(since.elapsed().as_nanos() as u64, Ordering::Relaxed);
    }

    pub fn secs(slot: &AtomicU64) -> f64 {
        slot.load(Ordering::Relaxed) as f64 * 1e-9
    }

    /// Runs `work` and books its time to `slot`.
    pub fn time<T>(slot: &AtomicU64, work: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = work();
        Self::add(slot, t);
        out
    }
}

/// A detector whose calls are timed.
pub struct TimedDetector {
    pub inner: Box<dyn Detector>,
    pub times: Arc<HostTimes>,
}

impl Detector for TimedDetector {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
        let t = Instant::now();
        let out = self.inner.detect(frames);
        HostTimes::add(&self.times.detector_ns, t);
        self.times
            .detector_frames
            .fetch_add(frames.len() as u64, Ordering::Relaxed);
        out
    }
}

/// A segmenter whose calls are timed.
pub struct TimedSegmenter {
    pub inner: Box<dyn Segmenter>,
    pub times: Arc<HostTimes>,
}

impl Segmenter for TimedSegmenter {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn segment(&mut self, panorama: &Frame) -> Result<Segmentation, SegmentError> {
        let t = Instant::now();
        let out = self.inner.segment(panorama);
        HostTimes::add(&self.times.segmenter_ns, t);
        out
    }
}

/// A camera whose captures (rendering, in simulation) are timed.
pub struct TimedCamera<C> {
    pub inner: C,
    pub times: Arc<HostTimes>,
}

impl<C: SearchCamera> SearchCamera for TimedCamera<C> {
    fn timing(&self) -> CameraTiming {
        self.inner.timing()
    }
    fn size(&self) -> (u32, u32) {
        self.inner.size()
    }
    fn ready_at(&self) -> RigTime {
        self.inner.ready_at()
    }
    fn capture(&mut self, trigger: RigTime, pointing: &MirrorMove) -> Result<Frame, DeviceError> {
        let t = Instant::now();
        let out = self.inner.capture(trigger, pointing);
        HostTimes::add(&self.times.render_ns, t);
        out
    }
    fn health(&self) -> DeviceHealth {
        self.inner.health()
    }
}

/// The wide camera, timed the same way.
pub struct TimedWide<C> {
    pub inner: C,
    pub times: Arc<HostTimes>,
}

impl<C: WideCamera> WideCamera for TimedWide<C> {
    fn timing(&self) -> CameraTiming {
        self.inner.timing()
    }
    fn size(&self) -> (u32, u32) {
        self.inner.size()
    }
    fn capture(&mut self, at: RigTime) -> Result<Frame, DeviceError> {
        let t = Instant::now();
        let out = self.inner.capture(at);
        HostTimes::add(&self.times.render_ns, t);
        out
    }
    fn health(&self) -> DeviceHealth {
        self.inner.health()
    }
}
