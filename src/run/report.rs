//! What a run reports (DESIGN §9): recall, AP and the panorama's recall
//! against ground truth, rig and compute time with where the host's time
//! went, the devices' health, and every stage's row.

use super::search::Search;
use crate::eval::{self, Output};
use crate::sim::SceneRenderer;
use crate::timing::{HostTimes, SetClock, SetTimes};
use saccade_components::search::*;
use saccade_components::{DeviceHealth, RigClock, RigTime, Scene};

/// The result of a whole run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunReport {
    pub method: String,
    /// The detector and segmenter as named (`--detector`, `--segmenter`).
    pub detector: String,
    pub segmenter: String,
    /// The inference engines that ran their models (`tract`, `ort`); none
    /// for a model without one (the pixel rules, most plugins).
    pub detector_engine: Option<String>,
    pub segmenter_engine: Option<String>,
    pub scene: String,
    pub seed: u64,
    pub budget: u32,
    pub particles_used: u32,
    pub stages: u32,
    pub targets_total: usize,
    pub targets_found: usize,
    pub targets_output: usize,
    /// Found targets over all, matched on their visible extent (DESIGN §9).
    pub recall: f64,
    /// The same against whole outlines, hidden parts included.
    pub recall_full: f64,
    pub ap: f64,
    pub panorama_recall: f64,
    pub rig_time_s: f64,
    /// How the rig clock charged the host's work, with the cost model's
    /// figures (DESIGN §2).
    pub host_time: saccade_components::HostTime,
    /// Rig seconds the host's work added, over the run: planning between
    /// stages, detection after a stage's last exposure, waiting for the
    /// first map.
    pub host_charged: HostChargedReport,
    /// Where the rig time went.
    pub time_spent: TimeSpentReport,
    pub compute_time_s: f64,
    pub detector_time_s: f64,
    pub segmenter_time_s: f64,
    /// Panoramas the segmenter was given.
    pub panoramas: u64,
    pub render_time_s: f64,
    /// Per-stage recall against the simulator's ground truth.
    pub scoring_time_s: f64,
    /// Building the world once before the first stage: the detector's and
    /// segmenter's tables, the schedule.
    pub setup_time_s: f64,
    /// Encoding and writing the recording (`--record`), and offering it
    /// to the live view's viewers (`--live`).
    pub recording_time_s: f64,
    /// Compute time less setup, recording, Detect's wait for the detector's
    /// thread (the Detect set's time; the detector works beside Acquire),
    /// segmenter, render and scoring time, per gaze: the search's own work
    /// in steady state (every wall-clock figure is named `*_time_s`).
    pub framework_overhead_per_gaze_time_s: f64,
    pub detector_per_frame_time_s: f64,
    pub mean_deviation_px: Option<f64>,
    /// Each found target's refined-centre offset from the truth, px.
    pub deviations: Vec<eval::Deviation>,
    /// Host seconds in each system set: the whole run and each stage.
    pub set_time_s: SetTimes,
    /// What the live view served (`--live`): viewers, messages sent and
    /// dropped.
    pub live: Option<crate::live::LiveStats>,
    pub per_stage_set_time_s: Vec<SetTimes>,
    /// Rig time of the stages in sampled order over the scheduled order.
    pub steer_saving: f64,
    /// What each device did and how often it failed.
    pub devices: DevicesReport,
    /// Detections and panorama objects dropped for numbers the search
    /// cannot use (not finite, a score outside [0, 1]).
    pub invalid_outputs: u64,
    pub error: Option<String>,
    pub per_stage: Vec<StageRow>,
}

/// Rig seconds the host's work added to a run, by kind.
#[derive(serde::Serialize, Clone, Copy, Debug, Default, PartialEq)]
pub struct HostChargedReport {
    pub planning_s: f64,
    pub detection_s: f64,
    pub map_wait_s: f64,
    pub total_s: f64,
}

impl HostChargedReport {
    fn of(rows: &[StageRow]) -> HostChargedReport {
        let mut sum = saccade_components::HostCharge::default();
        for r in rows {
            sum.add(&r.host);
        }
        let s = |ns: u64| ns as f64 * 1e-9;
        HostChargedReport {
            planning_s: s(sum.planning_ns),
            detection_s: s(sum.detection_ns),
            map_wait_s: s(sum.map_wait_ns),
            total_s: s(sum.total_ns()),
        }
    }
}

/// Where a run's rig time went, rig seconds: the mirror moving, the
/// camera waited for (its next frame period, or a late frame), the
/// exposures, the host's work, and the rest (a refused move's step, the
/// gap a device left).
#[derive(serde::Serialize, Clone, Copy, Debug, Default, PartialEq)]
pub struct TimeSpentReport {
    pub mirror_s: f64,
    pub camera_wait_s: f64,
    pub exposure_s: f64,
    pub host_s: f64,
    pub other_s: f64,
}

impl TimeSpentReport {
    fn of(g: &crate::timing::GazeTime, host_s: f64, rig_s: f64) -> TimeSpentReport {
        let s = |ns: u64| ns as f64 * 1e-9;
        let (mirror_s, camera_wait_s, exposure_s) =
            (s(g.mirror_ns), s(g.camera_wait_ns), s(g.exposure_ns));
        TimeSpentReport {
            mirror_s,
            camera_wait_s,
            exposure_s,
            host_s,
            other_s: rig_s - mirror_s - camera_wait_s - exposure_s - host_s,
        }
    }
}

/// The rig's health at the end of a run: commands and trigger pulses
/// acknowledged, frames delivered, and what was dropped, timed out or
/// faulted.
#[derive(serde::Serialize, Clone, Copy, Debug, Default, PartialEq)]
pub struct DevicesReport {
    pub mirror: DeviceHealth,
    pub search_camera: DeviceHealth,
    pub wide_camera: DeviceHealth,
}

/// The devices' counters as the world holds them.
pub(super) fn devices_report(search: &mut Search) -> DevicesReport {
    let world = search.app.world_mut();
    let mut q = world.query::<(&Device, &DeviceState)>();
    let mut out = DevicesReport::default();
    for (d, s) in q.iter(world) {
        match d {
            Device::Mirror => out.mirror = s.health,
            Device::SearchCamera => out.search_camera = s.health,
            Device::WideCamera => out.wide_camera = s.health,
        }
    }
    out
}

/// The set clock's rows of the updates that ran a stage, and their sum.
fn set_times(search: &Search, stages: usize) -> (SetTimes, Vec<SetTimes>) {
    let clock = search.app.world().resource::<SetClock>();
    let rows: Vec<SetTimes> = clock
        .updates
        .iter()
        .take(stages)
        .map(SetTimes::from_ns)
        .collect();
    (SetTimes::from_ns(&clock.totals), rows)
}

/// The detector and segmenter a run was asked for, as named.
pub(super) struct ModelNames {
    pub detector: String,
    pub segmenter: String,
}

pub(super) fn make_report(
    config: &SearchConfig,
    models: &ModelNames,
    renderer: &SceneRenderer,
    search: &mut Search,
    compute: f64,
    setup: f64,
) -> RunReport {
    let scene: &Scene = &renderer.scene;
    let targets = search.targets();
    let outputs: Vec<Output> = targets.iter().map(Output::from).collect();
    let (found, recall) = eval::recall(scene, &outputs);
    let (_, recall_full) = eval::recall_against(scene, &outputs, eval::TruthBox::Full);
    let ap = eval::average_precision(scene, &outputs);
    let log = search.log().clone();
    let pano_outputs: Vec<Output> = log
        .panorama_targets
        .iter()
        .map(|(_, b, c)| Output::new(*b, *c, RigTime::ZERO))
        .collect();
    let (_, panorama_recall) = eval::recall(scene, &pano_outputs);
    let progress = search.progress().clone();
    let (set_time_s, per_stage_set_time_s) = set_times(search, log.rows.len());
    let devices = devices_report(search);
    let world = search.app.world();
    let rig_s = world.resource::<RigClock>().now().as_secs_f64();
    let host_charged = HostChargedReport::of(&log.rows);
    let time_spent = TimeSpentReport::of(
        world.resource::<crate::timing::GazeTime>(),
        host_charged.total_s,
        rig_s,
    );
    let detector_engine = world.resource::<ActiveDetector>().0.engine();
    let segmenter_engine = world
        .resource::<ActiveSegmenter>()
        .0
        .engine()
        .map(String::from);
    let times = &search.times;
    let detector_s = HostTimes::secs(&times.detector_ns);
    let segmenter_s = HostTimes::secs(&times.segmenter_ns);
    let render_s = HostTimes::secs(&times.render_ns);
    let scoring_s = HostTimes::secs(&times.scoring_ns);
    let recording_s = HostTimes::secs(&times.recording_ns);
    let frames = times
        .detector_frames
        .load(std::sync::atomic::Ordering::Relaxed)
        .max(1) as f64;
    let gazes = progress.gazes_used.max(1) as f64;
    let (sampled, scheduled) = log.rows.iter().fold((0.0, 0.0), |(a, b), r| {
        (a + r.sampled_order_s, b + r.scheduled_s)
    });
    RunReport {
        method: config.method.name().into(),
        detector: models.detector.clone(),
        segmenter: models.segmenter.clone(),
        detector_engine,
        segmenter_engine,
        scene: scene.name.clone(),
        seed: config.seed,
        budget: config.budget,
        particles_used: progress.gazes_used,
        stages: progress.stage,
        targets_total: scene.targets.len(),
        targets_found: found,
        targets_output: targets.len(),
        recall,
        recall_full,
        ap,
        panorama_recall,
        rig_time_s: rig_s,
        host_time: world.resource::<SearchConfig>().host_time,
        host_charged,
        time_spent,
        compute_time_s: compute,
        detector_time_s: detector_s,
        segmenter_time_s: segmenter_s,
        panoramas: times
            .segmenter_calls
            .load(std::sync::atomic::Ordering::Relaxed),
        render_time_s: render_s,
        scoring_time_s: scoring_s,
        setup_time_s: setup,
        recording_time_s: recording_s,
        live: None,
        framework_overhead_per_gaze_time_s: (compute
            - setup
            - recording_s
            - set_time_s.detect
            - segmenter_s
            - render_s
            - scoring_s)
            .max(0.0)
            / gazes,
        detector_per_frame_time_s: detector_s / frames,
        mean_deviation_px: eval::mean_deviation_px(
            scene,
            &outputs,
            renderer.optics.alpha_deg_per_px,
        ),
        deviations: eval::deviations(scene, &outputs, renderer.optics.alpha_deg_per_px),
        set_time_s,
        per_stage_set_time_s,
        steer_saving: if scheduled > 0.0 {
            sampled / scheduled
        } else {
            1.0
        },
        devices,
        invalid_outputs: progress.invalid_outputs,
        error: progress.error,
        per_stage: log.rows,
    }
}
