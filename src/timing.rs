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

    fn learned_sigma(&self) -> bool {
        self.inner.learned_sigma()
    }

    fn engine(&self) -> Option<&str> {
        self.inner.engine()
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

    fn engine(&self) -> Option<&str> {
        self.inner.engine()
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
    fn line_triggered(&self) -> bool {
        self.inner.line_triggered()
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

/// Host time of each system set, per schedule update: a stamp system runs
/// before Capture and after each set, and books the time since the last
/// stamp to the set that just ran (deferred commands applied at the sync
/// point after a set count towards it).
#[derive(bevy_ecs::prelude::Resource, Debug, Default)]
pub struct SetClock {
    last: Option<Instant>,
    /// Nanoseconds per set in `StageSet::ORDER`, one row per update.
    pub updates: Vec<[u64; 9]>,
}

/// The stamp before Capture: opens an update's row.
pub fn open_set_clock(mut clock: bevy_ecs::prelude::ResMut<SetClock>) {
    clock.updates.push([0; 9]);
    clock.last = Some(Instant::now());
}

/// The stamp after set `K` of `StageSet::ORDER`.
pub fn stamp_set<const K: usize>(mut clock: bevy_ecs::prelude::ResMut<SetClock>) {
    let now = Instant::now();
    let spent = clock.last.map_or(0, |t| (now - t).as_nanos() as u64);
    if let Some(row) = clock.updates.last_mut() {
        row[K] += spent;
    }
    clock.last = Some(now);
}

/// Host seconds of one stage (or a whole run) in each set, named as the
/// sets are.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SetTimes {
    pub capture: f64,
    pub map: f64,
    pub sample: f64,
    pub steer: f64,
    pub acquire: f64,
    pub detect: f64,
    pub refine: f64,
    pub reweight: f64,
    pub record: f64,
}

impl SetTimes {
    pub const NAMES: [&'static str; 9] = [
        "capture", "map", "sample", "steer", "acquire", "detect", "refine", "reweight", "record",
    ];

    pub fn from_ns(ns: &[u64; 9]) -> SetTimes {
        let s = ns.map(|v| v as f64 * 1e-9);
        SetTimes::from_array(s)
    }

    pub fn from_array(s: [f64; 9]) -> SetTimes {
        SetTimes {
            capture: s[0],
            map: s[1],
            sample: s[2],
            steer: s[3],
            acquire: s[4],
            detect: s[5],
            refine: s[6],
            reweight: s[7],
            record: s[8],
        }
    }

    pub fn to_array(&self) -> [f64; 9] {
        [
            self.capture,
            self.map,
            self.sample,
            self.steer,
            self.acquire,
            self.detect,
            self.refine,
            self.reweight,
            self.record,
        ]
    }

    pub fn total(&self) -> f64 {
        self.to_array().iter().sum()
    }
}
