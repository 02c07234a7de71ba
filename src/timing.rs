//! Host compute time of the models and the renderer, measured around them
//! (never inside the stage systems, which only see rig time). These figures
//! are reported, and decide nothing, except in `--host-time measured`,
//! where [`MeasuredMeter`] charges them on the rig clock (DESIGN §2) and
//! the run is not deterministic.

use saccade_components::detect::{DetectError, Detection, Detector};
use saccade_components::segment::{SegmentError, Segmentation, Segmenter};
use saccade_components::{
    CameraTiming, DeviceError, DeviceHealth, Frame, HostMeter, HostTimeMode, MirrorMove,
    RigDuration, RigTime, SearchCamera, WideCamera,
};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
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
    /// The latest segmenter call's nanoseconds, and the calls so far.
    pub last_segment_ns: AtomicU64,
    pub segmenter_calls: AtomicU64,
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
        let spent = t.elapsed().as_nanos() as u64;
        self.times.detector_ns.fetch_add(spent, Ordering::Relaxed);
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
        let spent = t.elapsed().as_nanos() as u64;
        self.times.segmenter_ns.fetch_add(spent, Ordering::Relaxed);
        self.times.last_segment_ns.store(spent, Ordering::Relaxed);
        self.times.segmenter_calls.fetch_add(1, Ordering::Relaxed);
        out
    }
}

/// `--host-time measured`: charges the wall time the host just took. The
/// planning between two stages is the wall time from the previous stage's
/// detections (or from the build, for the first) to the stage's first
/// move, less what a real rig does not do on the search's path: the
/// simulator's rendering and scoring, the recorder, and the segmenter
/// (which works in the background).
pub struct MeasuredMeter {
    times: Arc<HostTimes>,
    /// Where the figures stood when the last stage's detections were in.
    mark: Mutex<Mark>,
}

/// [`MeasuredMeter`]'s figures at the end of a stage's detection.
#[derive(Clone, Copy)]
struct Mark {
    /// When planning began.
    at: Instant,
    /// The time not charged to planning until then.
    aside_ns: u64,
    /// The detector's nanoseconds and frames until then.
    detector_ns: u64,
    detector_frames: u64,
}

impl MeasuredMeter {
    pub fn new(times: Arc<HostTimes>) -> MeasuredMeter {
        let mark = Self::mark(&times);
        MeasuredMeter {
            times,
            mark: Mutex::new(mark),
        }
    }

    fn mark(t: &HostTimes) -> Mark {
        Mark {
            at: Instant::now(),
            aside_ns: Self::aside(t),
            detector_ns: t.detector_ns.load(Ordering::Relaxed),
            detector_frames: t.detector_frames.load(Ordering::Relaxed),
        }
    }

    /// Nanoseconds booked so far to work that is not planning.
    fn aside(t: &HostTimes) -> u64 {
        [
            &t.segmenter_ns,
            &t.render_ns,
            &t.scoring_ns,
            &t.recording_ns,
        ]
        .iter()
        .map(|a| a.load(Ordering::Relaxed))
        .sum()
    }
}

impl HostMeter for MeasuredMeter {
    fn mode(&self) -> HostTimeMode {
        HostTimeMode::Measured
    }

    /// The mean of the stage's calls (one a frame, on the detector's
    /// thread).
    fn detector_per_frame(&self, _stage: u32) -> RigDuration {
        let m = *self.mark.lock().expect("meter lock");
        let ns = self.times.detector_ns.load(Ordering::Relaxed) - m.detector_ns;
        let n = self.times.detector_frames.load(Ordering::Relaxed) - m.detector_frames;
        RigDuration(ns / n.max(1))
    }

    fn segmenter(&self, _stage: u32) -> Option<RigDuration> {
        Some(RigDuration(
            self.times.last_segment_ns.load(Ordering::Relaxed),
        ))
    }

    fn planning(&self, _stage: u32) -> RigDuration {
        let m = *self.mark.lock().expect("meter lock");
        let spent = m.at.elapsed().as_nanos() as u64;
        RigDuration(spent.saturating_sub(Self::aside(&self.times) - m.aside_ns))
    }

    fn detected(&self) {
        *self.mark.lock().expect("meter lock") = Self::mark(&self.times);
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

/// Where a run's rig time went, over its gazes (nanoseconds): the mirror
/// moving, the camera waited for (its next frame period, or a frame later
/// than its trigger), the exposures. The host's share is in the stage rows
/// (`StageRow::host`).
#[derive(
    bevy_ecs::prelude::Resource,
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
)]
pub struct GazeTime {
    pub mirror_ns: u64,
    pub camera_wait_ns: u64,
    pub exposure_ns: u64,
}

/// Adds the stage's gazes to [`GazeTime`].
pub fn account_gazes(
    mut spent: bevy_ecs::prelude::ResMut<GazeTime>,
    gazes: bevy_ecs::prelude::Query<&saccade_components::search::Observation>,
) {
    for o in &gazes {
        let (Some(mv), Some(f)) = (o.pointing.as_ref(), o.frame.as_ref()) else {
            continue;
        };
        spent.mirror_ns += mv.settled.since(mv.start).0;
        spent.camera_wait_ns += f.exposure_start.max(o.trigger).since(mv.settled).0;
        spent.exposure_ns += f.exposure.0;
    }
}

/// Host time of each system set, per schedule update: a stamp system runs
/// before Capture and after each set, and books the time since the last
/// stamp to the set that just ran (deferred commands applied at the sync
/// point after a set count towards it).
#[derive(bevy_ecs::prelude::Resource, Debug, Default)]
pub struct SetClock {
    last: Option<Instant>,
    /// Nanoseconds per set in `StageSet::ORDER`, one row per update (a
    /// continuous run keeps the latest).
    pub updates: Vec<[u64; 9]>,
    /// Nanoseconds per set over the whole run.
    pub totals: [u64; 9],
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
    clock.totals[K] += spent;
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
