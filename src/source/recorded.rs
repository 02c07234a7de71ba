//! The recorded models: a replay `--from detect` stands the recording's
//! detections and segmentations in for the detector and the segmenter, as
//! copper-rs's resim substitutes a task's recorded output for the task.
//! Everything above Detect and Map (Refine, NMS, voting, Reweight, Sample,
//! Steer and the mirror commands) runs again, and no model, inference
//! engine or scene is needed: this is the replay a search developer runs
//! after changing search logic, and it verifies on any machine, since the
//! floats an engine gives are the recorded ones.

use crate::recording::drift::Drift;
use crate::recording::load::Recording;
use crate::recording::modes::learned_sigma;
use crate::recording::records::{DetectionRecord, SegmentationRecord, Stamped};
use saccade_components::Frame;
use saccade_components::detect::{DetectError, Detection, Detector};
use saccade_components::segment::{SegmentError, Segmentation, Segmenter};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

/// The name the recorded models go by in errors and reports.
pub const RECORDED: &str = "recorded";

/// The detector as recorded: each search frame's detections, found by the
/// frame's exposure start.
pub struct RecordedDetector {
    by_exposure: BTreeMap<u64, Vec<Detection>>,
    /// Each recorded search frame's stage, by exposure start.
    stage_of: BTreeMap<u64, u32>,
    learned_sigma: bool,
}

impl RecordedDetector {
    /// The recorded detections of every stage the file holds complete.
    /// Whether the recorded detector gave its own σ matters only where
    /// this one stands in for it (`--from detect`, which checks first that
    /// the file says); a replay from the frames asks the model itself.
    pub fn new(recording: &Recording) -> Result<RecordedDetector, String> {
        let learned_sigma = learned_sigma(recording).unwrap_or(false);
        // Every frame the detector saw has a list, empty if it found nothing.
        let mut by_particle: BTreeMap<(u32, u32), u64> = BTreeMap::new();
        let mut by_exposure: BTreeMap<u64, Vec<Detection>> = BTreeMap::new();
        let mut stage_of = BTreeMap::new();
        for (stage, c) in &recording.commands {
            if let Some(f) = &c.frame {
                by_particle.insert((*stage, c.index), f.exposure_start_ns);
                by_exposure.insert(f.exposure_start_ns, Vec::new());
                stage_of.insert(f.exposure_start_ns, *stage);
            }
        }
        for (&stage, recorded) in &recording.stages {
            let Some(bytes) = &recorded.detections else {
                continue;
            };
            let dets: Stamped<DetectionRecord> = serde_json::from_slice(bytes)
                .map_err(|e| format!("stage {stage}, the recorded detections: {e}"))?;
            for d in dets.items {
                let at = by_particle.get(&(stage, d.index)).ok_or_else(|| {
                    format!(
                        "stage {stage}: the recording has a detection in particle {}'s frame, \
                         and no frame of particle {}",
                        d.index, d.index
                    )
                })?;
                by_exposure
                    .get_mut(at)
                    .expect("every frame has a list")
                    .push(Detection {
                        min: d.min.into(),
                        max: d.max.into(),
                        score: d.score,
                        sigma: d.sigma,
                        class: d.class,
                    });
            }
        }
        Ok(RecordedDetector {
            by_exposure,
            stage_of,
            learned_sigma,
        })
    }
}

impl Detector for RecordedDetector {
    fn name(&self) -> &str {
        RECORDED
    }

    fn learned_sigma(&self) -> bool {
        self.learned_sigma
    }

    fn engine(&self) -> Option<&str> {
        Some(RECORDED)
    }

    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
        frames
            .iter()
            .map(|f| {
                self.by_exposure
                    .get(&f.exposure_start.0)
                    .cloned()
                    .ok_or_else(|| DetectError {
                        detector: RECORDED.into(),
                        message: format!(
                            "the recording holds no detections for the search frame exposed at \
                             rig time {} ns",
                            f.exposure_start.0
                        ),
                    })
            })
            .collect()
    }
}

/// The segmenter as recorded: each panorama's label map and objects, found
/// by the panorama's exposure start.
pub struct RecordedSegmenter {
    recording: Arc<Recording>,
}

impl RecordedSegmenter {
    pub fn new(recording: Arc<Recording>) -> RecordedSegmenter {
        RecordedSegmenter { recording }
    }
}

impl Segmenter for RecordedSegmenter {
    fn name(&self) -> &str {
        RECORDED
    }

    fn engine(&self) -> Option<&str> {
        Some(RECORDED)
    }

    fn segment(&mut self, panorama: &Frame) -> Result<Segmentation, SegmentError> {
        let fail = |message| SegmentError {
            segmenter: RECORDED.into(),
            message,
        };
        let at = panorama.exposure_start.0;
        match self.recording.segmentations.get(&at) {
            Some(s) => s.segmentation().map_err(fail),
            None => Err(fail(format!(
                "the recording holds no segmentation of the panorama at rig time {at} ns (it \
                 was made before recordings carried them, or by a method without a map): \
                 replay it with --from acquire"
            ))),
        }
    }
}

/// The stage a panorama exposed at `at` (ns) was used in: that of the
/// first recorded command triggered at or after it.
pub fn stage_at(recording: &Recording, at: u64) -> u32 {
    let commands = &recording.commands;
    let i = commands.partition_point(|(_, c)| c.trigger_ns < at);
    commands
        .get(i)
        .or(commands.last())
        .map_or(0, |(stage, _)| *stage)
}

/// What the search is given from stage [`Resim::start`] on.
#[derive(Clone)]
pub enum Feed {
    /// The model's own outputs.
    Live,
    /// The recorded outputs, the model's compared with them ([`Drift`]):
    /// the search's decisions are then verified over the whole recording
    /// whatever the models do on this machine.
    Checked(Arc<Mutex<Drift>>),
}

/// How a model stands in a replay: the recorded outputs before stage
/// `start` (a replay `--start STAGE` reaches it from them, with no model
/// run and no frame rendered), then `feed`.
#[derive(Clone)]
pub struct Resim {
    pub start: u32,
    pub feed: Feed,
}

/// The detector in a replay from the frames: the recorded detections before
/// the start, then the model, its outputs given to the search or compared
/// with the recorded ones ([`Feed`]).
pub struct ResimDetector {
    live: Box<dyn Detector>,
    recorded: RecordedDetector,
    resim: Resim,
}

impl ResimDetector {
    pub fn new(
        live: Box<dyn Detector>,
        recording: Arc<Recording>,
        resim: Resim,
    ) -> Result<ResimDetector, String> {
        Ok(ResimDetector {
            live,
            recorded: RecordedDetector::new(&recording)?,
            resim,
        })
    }
}

/// Detections as the recording writes them (of one frame: no particle).
fn as_records(dets: &[Detection]) -> Vec<DetectionRecord> {
    dets.iter()
        .map(|d| DetectionRecord {
            index: 0,
            min: d.min.to_array(),
            max: d.max.to_array(),
            score: d.score,
            sigma: d.sigma,
            class: d.class,
        })
        .collect()
}

impl Detector for ResimDetector {
    fn name(&self) -> &str {
        self.live.name()
    }

    fn learned_sigma(&self) -> bool {
        self.live.learned_sigma()
    }

    fn engine(&self) -> Option<&str> {
        self.live.engine()
    }

    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
        let Some(first) = frames.first() else {
            return Ok(Vec::new());
        };
        // Detect gives the detector one stage's frames.
        let at = first.exposure_start.0;
        let stage = self.recorded.stage_of.get(&at).copied().unwrap_or(u32::MAX);
        if stage < self.resim.start {
            return self.recorded.detect(frames);
        }
        let live = self.live.detect(frames)?;
        let Feed::Checked(drift) = &self.resim.feed else {
            return Ok(live);
        };
        if live.len() != frames.len() {
            // Detect says what is wrong with that.
            return Ok(live);
        }
        let recorded = self.recorded.detect(frames)?;
        let mut drift = drift.lock().expect("drift lock");
        for (mut mine, theirs) in live.into_iter().zip(&recorded) {
            // As Detect keeps them.
            mine.retain(Detection::is_valid);
            drift.add_detections(stage, &as_records(theirs), &as_records(&mine));
        }
        Ok(recorded)
    }
}

/// The segmenter in a replay from the frames, as [`ResimDetector`].
pub struct ResimSegmenter {
    live: Box<dyn Segmenter>,
    recorded: RecordedSegmenter,
    resim: Resim,
}

impl ResimSegmenter {
    pub fn new(
        live: Box<dyn Segmenter>,
        recording: Arc<Recording>,
        resim: Resim,
    ) -> ResimSegmenter {
        ResimSegmenter {
            live,
            recorded: RecordedSegmenter::new(recording),
            resim,
        }
    }
}

impl Segmenter for ResimSegmenter {
    fn name(&self) -> &str {
        self.live.name()
    }

    fn engine(&self) -> Option<&str> {
        self.live.engine()
    }

    fn segment(&mut self, panorama: &Frame) -> Result<Segmentation, SegmentError> {
        let rec = self.recorded.recording.clone();
        let at = panorama.exposure_start.0;
        let stage = stage_at(&rec, at);
        let theirs = rec.segmentations.get(&at);
        if stage < self.resim.start && theirs.is_some() {
            return self.recorded.segment(panorama);
        }
        let mut live = self.live.segment(panorama)?;
        let (Feed::Checked(drift), Some(theirs)) = (&self.resim.feed, theirs) else {
            // Live, or a recording made before segmentations were
            // recorded: nothing to compare with.
            return Ok(live);
        };
        // As Map checks it; a map that fails the check differs in its grid.
        let _ = live.check(panorama.width, panorama.height);
        let mine = SegmentationRecord::of(panorama, &live);
        drift
            .lock()
            .expect("drift lock")
            .add_segmentation(stage, theirs, &mine);
        self.recorded.segment(panorama)
    }
}

/// The host as recorded: a run made with `--host-time measured` charged
/// the wall time its host took, which no replay can take again; its stage
/// rows hold what was charged, and this meter charges it again, so that a
/// measured run replays as it ran (the same decisions, on any machine).
pub struct RecordedMeter {
    by_stage: BTreeMap<u32, saccade_components::HostCharge>,
}

impl RecordedMeter {
    /// The charges of every stage the recording holds a row for.
    pub fn new(recording: &Recording) -> RecordedMeter {
        let by_stage = recording
            .stages
            .iter()
            .filter_map(|(&k, s)| {
                let row: saccade_components::search::StageRow =
                    serde_json::from_slice(s.stage.as_deref()?).ok()?;
                Some((k, row.host))
            })
            .collect();
        RecordedMeter { by_stage }
    }

    /// The stage's charges, each figure capped at what a cost model may say
    /// ([`HOST_COST_MS_MAX`](saccade_components::host::HOST_COST_MS_MAX)):
    /// a recording is input, and a tampered one must not run the clock
    /// past its range.
    fn of(&self, stage: u32) -> saccade_components::HostCharge {
        let cap = (saccade_components::host::HOST_COST_MS_MAX * 1e6) as u64;
        let mut c = self.by_stage.get(&stage).copied().unwrap_or_default();
        for v in [
            &mut c.planning_ns,
            &mut c.detector_ns_per_frame,
            &mut c.segmenter_ns,
        ] {
            *v = (*v).min(cap);
        }
        c
    }
}

impl saccade_components::HostMeter for RecordedMeter {
    fn mode(&self) -> saccade_components::HostTimeMode {
        saccade_components::HostTimeMode::Measured
    }

    fn detector_per_frame(&self, stage: u32) -> saccade_components::RigDuration {
        saccade_components::RigDuration(self.of(stage).detector_ns_per_frame)
    }

    fn segmenter(&self, stage: u32) -> Option<saccade_components::RigDuration> {
        Some(saccade_components::RigDuration(self.of(stage).segmenter_ns))
    }

    fn planning(&self, stage: u32) -> saccade_components::RigDuration {
        saccade_components::RigDuration(self.of(stage).planning_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use saccade_components::{HostCharge, HostMeter, RigDuration};

    #[test]
    fn recorded_host_times_are_charged_again_and_capped() {
        let mut by_stage = BTreeMap::new();
        let honest = HostCharge {
            planning_ns: 700_000,
            detector_ns_per_frame: 1_600_000,
            segmenter_ns: 210_000_000,
            ..Default::default()
        };
        by_stage.insert(0, honest);
        by_stage.insert(
            1,
            HostCharge {
                planning_ns: u64::MAX,
                detector_ns_per_frame: u64::MAX,
                segmenter_ns: u64::MAX,
                ..Default::default()
            },
        );
        let meter = RecordedMeter { by_stage };
        assert_eq!(meter.planning(0), RigDuration(700_000));
        assert_eq!(meter.detector_per_frame(0), RigDuration(1_600_000));
        assert_eq!(meter.segmenter(0), Some(RigDuration(210_000_000)));
        // A tampered row: a minute at most, not the clock's whole range.
        let minute = RigDuration(60_000_000_000);
        assert_eq!(meter.planning(1), minute);
        assert_eq!(meter.detector_per_frame(1), minute);
        assert_eq!(meter.segmenter(1), Some(minute));
        // A stage the recording has no row for charges nothing.
        assert_eq!(meter.planning(7), RigDuration::ZERO);
    }
}
