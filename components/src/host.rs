//! The host's own work on the rig clock (DESIGN §2).
//!
//! A real rig waits for its host: for the detector before a stage's
//! detections can steer the next one, for the segmenter before a new map
//! can guide the search, for the filter's own arithmetic between stages.
//! The simulated rig charges that wait where a real rig would feel it, and
//! the cost of each piece comes from a [`HostMeter`]: fixed figures
//! ([`HostCosts`], measured once by `saccade bench --suite speed` and
//! settable in a rig file), so that a run is the same whatever the host's
//! speed and its replay verifies; or the wall time just measured (not
//! deterministic, and the recording says so); or nothing, the clock of a
//! rig whose host is free (and of every recording made before the host was
//! charged).

use crate::time::RigDuration;
use bevy_ecs::resource::Resource;
use serde::{Deserialize, Serialize};

/// How the rig clock charges the host's work (`--host-time`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HostTimeMode {
    /// The cost model's figures: deterministic.
    #[default]
    Model,
    /// The wall time the host really took: not deterministic.
    Measured,
    /// Nothing: the host is free, only the mirror and cameras take time.
    None,
}

impl HostTimeMode {
    pub const ALL: [HostTimeMode; 3] = [
        HostTimeMode::Model,
        HostTimeMode::Measured,
        HostTimeMode::None,
    ];

    pub fn name(self) -> &'static str {
        match self {
            HostTimeMode::Model => "model",
            HostTimeMode::Measured => "measured",
            HostTimeMode::None => "none",
        }
    }

    pub fn from_name(s: &str) -> Option<HostTimeMode> {
        Self::ALL.into_iter().find(|m| m.name() == s)
    }
}

/// The cost model: host milliseconds of each piece of work.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostCosts {
    /// The detector, per frame (frames are detected one after another while
    /// the mirror moves on).
    pub detector_ms_per_frame: f64,
    /// The segmenter and the map built from its output, per panorama (in
    /// the background: the search goes on with the map it has).
    pub segmenter_ms_per_panorama: f64,
    /// The label map alone, the segmenter's first part (what `--first-map
    /// regions` starts from), without Map's own building of regions from
    /// it. A recorded config without it ran before the figure existed;
    /// a what-if replay of it with `first_map=regions` takes the built-in
    /// figure.
    #[serde(default = "HostCosts::label_map_builtin")]
    pub label_map_ms_per_panorama: f64,
    /// The filter between two stages: refining and reweighting one stage,
    /// sampling and scheduling the next (what no gaze can overlap).
    pub stage_ms: f64,
}

/// The most milliseconds a cost figure may say (one figure of a rig file
/// or a recording): a minute.
pub const HOST_COST_MS_MAX: f64 = 60_000.0;

/// The built-in figure for the label map alone, ms a panorama
/// (`saccade::models::costs` says how it was measured).
pub const LABEL_MAP_MS: f64 = 40.0;

impl HostCosts {
    /// What a recorded config without a label-map figure reads as.
    pub fn label_map_builtin() -> f64 {
        LABEL_MAP_MS
    }

    /// Each figure a number of milliseconds the clock can add up.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("detector_ms_per_frame", self.detector_ms_per_frame),
            ("segmenter_ms_per_panorama", self.segmenter_ms_per_panorama),
            ("label_map_ms_per_panorama", self.label_map_ms_per_panorama),
            ("stage_ms", self.stage_ms),
        ] {
            if !(0.0..=HOST_COST_MS_MAX).contains(&v) {
                return Err(format!(
                    "host_time.{name} must be 0 to {HOST_COST_MS_MAX} ms, found {}",
                    crate::limits::Shown(v)
                ));
            }
        }
        Ok(())
    }
}

/// How a run charges the host: the mode, and the cost model's figures
/// (filled in for the run's models before it starts, and recorded).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostTime {
    pub mode: HostTimeMode,
    /// `None` until the run's models are known; then the figures of the
    /// cost model the run used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub costs: Option<HostCosts>,
}

impl Default for HostTime {
    fn default() -> Self {
        HostTime {
            mode: HostTimeMode::Model,
            costs: None,
        }
    }
}

impl HostTime {
    /// What a recording made before host time was charged ran with.
    pub fn uncharged() -> HostTime {
        HostTime {
            mode: HostTimeMode::None,
            costs: None,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        self.costs.as_ref().map_or(Ok(()), HostCosts::validate)
    }
}

/// What the host's work costs on the rig clock, stage by stage.
pub trait HostMeter: Send + Sync {
    fn mode(&self) -> HostTimeMode;
    /// The detector's rig time for each frame of the batch it has just
    /// answered in `stage`.
    fn detector_per_frame(&self, stage: u32) -> RigDuration;
    /// The segmenter's rig time for the panorama it has just segmented in
    /// `stage`, or `None` when a map takes effect at once (mode `none`).
    fn segmenter(&self, stage: u32) -> Option<RigDuration>;
    /// The rig time of the label map alone, the segmenter's first part,
    /// when this meter knows it: what `--first-map regions` waits for.
    /// `None`: the label map takes effect with the objects.
    fn label_map(&self, _stage: u32) -> Option<RigDuration> {
        None
    }
    /// The filter's own time between the previous stage's detections and
    /// the first move of `stage`.
    fn planning(&self, stage: u32) -> RigDuration;
    /// The stage's detections are in: a measuring meter times the next
    /// planning from here.
    fn detected(&self) {}
}

/// The cost model's meter (modes `model` and `none`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelMeter {
    pub mode: HostTimeMode,
    pub costs: HostCosts,
}

impl HostMeter for ModelMeter {
    fn mode(&self) -> HostTimeMode {
        self.mode
    }

    fn detector_per_frame(&self, _stage: u32) -> RigDuration {
        match self.mode {
            HostTimeMode::None => RigDuration::ZERO,
            _ => RigDuration::from_ms(self.costs.detector_ms_per_frame),
        }
    }

    fn segmenter(&self, _stage: u32) -> Option<RigDuration> {
        match self.mode {
            HostTimeMode::None => None,
            _ => Some(RigDuration::from_ms(self.costs.segmenter_ms_per_panorama)),
        }
    }

    fn label_map(&self, _stage: u32) -> Option<RigDuration> {
        match self.mode {
            HostTimeMode::None => None,
            _ => Some(RigDuration::from_ms(self.costs.label_map_ms_per_panorama)),
        }
    }

    fn planning(&self, _stage: u32) -> RigDuration {
        match self.mode {
            HostTimeMode::None => RigDuration::ZERO,
            _ => RigDuration::from_ms(self.costs.stage_ms),
        }
    }
}

/// The run's meter; a resource.
#[derive(Resource)]
pub struct HostCost(pub Box<dyn HostMeter>);

impl HostCost {
    /// A host that costs nothing (mode `none`).
    pub fn free() -> HostCost {
        HostCost(Box::new(ModelMeter {
            mode: HostTimeMode::None,
            costs: HostCosts {
                detector_ms_per_frame: 0.0,
                segmenter_ms_per_panorama: 0.0,
                label_map_ms_per_panorama: 0.0,
                stage_ms: 0.0,
            },
        }))
    }
}

impl Default for HostCost {
    fn default() -> Self {
        HostCost::free()
    }
}

/// Rig time the host's work added to a stage: what did not overlap the
/// mirror and cameras. Nanoseconds; all zero on a free host.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HostCharge {
    /// The filter between the previous stage and this one's first move.
    #[serde(default)]
    pub planning_ns: u64,
    /// The detector after the stage's last exposure (the rest overlapped
    /// the moves and exposures).
    #[serde(default)]
    pub detection_ns: u64,
    /// Waiting for the first map.
    #[serde(default)]
    pub map_wait_ns: u64,
    /// In `--host-time measured`, the figures measured: the detector's per
    /// frame, and the segmenter's for a panorama taken in the stage. A
    /// replay charges them again, so a measured run replays as it ran.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub detector_ns_per_frame: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub segmenter_ns: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

impl HostCharge {
    pub fn is_zero(&self) -> bool {
        *self == HostCharge::default()
    }

    pub fn total_ns(&self) -> u64 {
        self.planning_ns + self.detection_ns + self.map_wait_ns
    }

    /// Adds what `other` charged; its measured figures replace these.
    pub fn add(&mut self, other: &HostCharge) {
        self.planning_ns += other.planning_ns;
        self.detection_ns += other.detection_ns;
        self.map_wait_ns += other.map_wait_ns;
        self.detector_ns_per_frame = other.detector_ns_per_frame;
        self.segmenter_ns = other.segmenter_ns;
    }
}

/// When a pipelined detector is done with a stage's frames: each frame is
/// detected once its exposure has ended and the detector is free, in visit
/// order, taking `per_frame` each. So a stage of frames one camera period
/// apart costs `max(camera period, per_frame)` a frame, not their sum.
pub fn pipeline_end(
    exposure_ends: impl IntoIterator<Item = crate::time::RigTime>,
    per_frame: RigDuration,
) -> Option<crate::time::RigTime> {
    exposure_ends
        .into_iter()
        .fold(None, |free: Option<crate::time::RigTime>, end| {
            Some(free.map_or(end, |f| f.max(end)) + per_frame)
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::RigTime;

    #[test]
    fn a_pipelined_detector_costs_the_larger_of_its_time_and_the_cameras() {
        // Frames end 2.29 ms apart; a 0.9 ms detector keeps up: done 0.9 ms
        // after the last exposure.
        let ends = (0..4).map(|k| RigTime(1_000_000 + k * 2_290_000));
        let end = pipeline_end(ends.clone(), RigDuration::from_ms(0.9)).unwrap();
        assert_eq!(end, RigTime(1_000_000 + 3 * 2_290_000 + 900_000));
        // A 5 ms detector falls behind: first exposure end + 4 × 5 ms.
        let end = pipeline_end(ends, RigDuration::from_ms(5.0)).unwrap();
        assert_eq!(end, RigTime(1_000_000 + 20_000_000));
        assert_eq!(pipeline_end([], RigDuration::from_ms(5.0)), None);
    }

    #[test]
    fn mode_none_charges_nothing_and_maps_at_once() {
        let costs = HostCosts {
            detector_ms_per_frame: 2.0,
            segmenter_ms_per_panorama: 100.0,
            label_map_ms_per_panorama: 10.0,
            stage_ms: 1.0,
        };
        let none = ModelMeter {
            mode: HostTimeMode::None,
            costs,
        };
        assert_eq!(none.detector_per_frame(0), RigDuration::ZERO);
        assert_eq!(none.segmenter(0), None);
        let model = ModelMeter {
            mode: HostTimeMode::Model,
            costs,
        };
        assert_eq!(model.segmenter(0), Some(RigDuration(100_000_000)));
        assert_eq!(model.planning(0), RigDuration(1_000_000));
    }

    #[test]
    fn cost_figures_are_checked_and_old_configs_read_as_uncharged() {
        let mut c = HostCosts {
            detector_ms_per_frame: 1.0,
            segmenter_ms_per_panorama: 1.0,
            label_map_ms_per_panorama: 10.0,
            stage_ms: f64::NAN,
        };
        assert!(c.validate().unwrap_err().contains("stage_ms"));
        c.stage_ms = 1e9;
        assert!(c.validate().is_err());
        c.stage_ms = 1.0;
        for bad in [f64::NAN, -1.0, f64::INFINITY, 6.0e4 + 1.0] {
            c.label_map_ms_per_panorama = bad;
            let e = c.validate().unwrap_err();
            assert!(e.contains("label_map_ms_per_panorama"), "{bad}: {e}");
        }
        // A recorded figure table from before the label map had a figure.
        let old: HostCosts = serde_json::from_str(
            r#"{"detector_ms_per_frame":2.0,"segmenter_ms_per_panorama":280.0,"stage_ms":1.2}"#,
        )
        .unwrap();
        assert_eq!(old.label_map_ms_per_panorama, LABEL_MAP_MS);
        assert_eq!(
            HostTimeMode::from_name("measured"),
            Some(HostTimeMode::Measured)
        );
        assert_eq!(HostTimeMode::from_name("fast"), None);
    }
}
