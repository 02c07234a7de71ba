//! Running a replay: the search built as the recorded run was, with the
//! replay source feeding its rig, driven to the end of the recording (or
//! the first difference), and what it did.
//!
//! A replay differs from the run it replays only in who produces two
//! tasks' outputs (copper-rs's resim): from the frames (`--from acquire`)
//! the models run again on the recorded frames; from the detections
//! (`--from detect`) the recording's detections and segmentations stand in
//! for them; before a `--start` stage they stand in as well; and to
//! measure drift the models run and are compared while the recorded
//! outputs go on ([`crate::source::recorded`]).

use crate::recording::drift::Drift;
use crate::recording::load::Recording;
use crate::run::{Models, StandIns};
use crate::source::recorded::{
    Feed, RECORDED, RecordedDetector, RecordedMeter, RecordedSegmenter, Resim, ResimDetector,
    ResimSegmenter,
};
use crate::source::replay::Compare;
use crate::source::replay::{ReplayOutcome, ReplaySourcePlugin, ReplayState};
use saccade_components::search::SearchConfig;
use saccade_components::search::{Progress, StageLog};
use serde::Serialize;
use std::sync::{Arc, Mutex};

/// Where a replay starts computing again (`--from`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplayFrom {
    /// From the frames: the detector and the segmenter run again on the
    /// recorded (or re-rendered) frames.
    #[default]
    Acquire,
    /// From the recorded detections and segmentations, which stand in for
    /// Detect and Map: no model, no inference engine, no scene.
    Detect,
}

/// How to replay.
#[derive(Clone, Default)]
pub struct ReplayOptions {
    pub from: ReplayFrom,
    pub verify: bool,
    /// Begin at this recorded stage: the stages before it are reached from
    /// the recorded detections and segmentations (no model run, no frame
    /// rendered), and only the stages from it on are printed and replayed
    /// as `from` says.
    pub start: Option<u32>,
    /// With `verify`, the models' outputs are decisions like any other: a
    /// detection that moved in its last bit is a difference, not drift.
    /// (A replay from recorded detections is always exact.)
    pub exact: bool,
    pub until: Option<u32>,
    /// Ignore the recorded scene: no scoring, no re-rendering.
    pub without_scene: bool,
    /// Where ONNX Runtime is, for a run recorded with an ONNX model.
    pub onnxruntime: Option<std::path::PathBuf>,
    /// The program's plugins (the models the recorded run may name, and
    /// its systems).
    pub plugins: crate::schedule::SearchPlugins,
    /// `--detector`, `--segmenter`: models named on the command line, used
    /// instead of the recorded ones (a replay loads no file the recording
    /// names; see [`replayed_model`]).
    pub detector: Option<String>,
    pub segmenter: Option<String>,
    /// The live view to serve the replay on (`--live`): the first pass
    /// takes it.
    pub live: LiveSlot,
}

/// A live view waiting for the replay pass that serves it.
#[derive(Clone, Default)]
pub struct LiveSlot(Arc<Mutex<Option<crate::live::LiveView>>>);

impl LiveSlot {
    pub fn of(view: crate::live::LiveView) -> LiveSlot {
        LiveSlot(Arc::new(Mutex::new(Some(view))))
    }

    fn take(&self) -> Option<crate::live::LiveView> {
        self.0.lock().expect("live slot").take()
    }
}

/// The model spec a replay builds: the one the user named, else the
/// recorded one when it names no file. A recording is input like any
/// other: a spec in it that names a file (`onnx:model=PATH`), or a
/// plugin's spec with arguments (which may), is not loaded; the replay
/// stops and says which flag names the model on this machine.
pub fn replayed_model(recorded: &str, named: Option<&str>, flag: &str) -> Result<String, String> {
    if let Some(spec) = named {
        return Ok(spec.to_owned());
    }
    let (name, args) = recorded.split_once(':').unwrap_or((recorded, ""));
    let built_in = matches!(name, "builtin" | "onnx" | "learned");
    let names_a_file = args
        .split(',')
        .any(|a| a.split_once('=').is_some_and(|(k, _)| k == "model"));
    if (built_in && !names_a_file) || args.is_empty() {
        return Ok(recorded.to_owned());
    }
    let why = if built_in {
        "names a model file"
    } else {
        "is a plugin's with arguments, which may name files"
    };
    Err(format!(
        "the recorded run's {flag} `{recorded}` {why}, and a replay loads only the files its \
         command line names: pass --{flag} with the same spec and the model's path on this \
         machine (e.g. --{flag} {recorded})"
    ))
}

/// What a replay did.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayReport {
    pub from: ReplayFrom,
    /// The stage the replay began at (`--start`).
    pub start: u32,
    /// The recording's first stage: 0, or a segment's first (which it
    /// starts from its keyframe).
    pub first_stage: u32,
    pub method: String,
    pub detector: String,
    pub seed: u64,
    pub recorded_version: String,
    /// How the recorded run charged its host; a measured run's times are
    /// charged again as recorded.
    pub host_time: saccade_components::HostTimeMode,
    /// Stages the recording holds complete, and stages replayed.
    pub recorded_stages: u32,
    pub stages: u32,
    pub gazes: u32,
    pub targets_output: usize,
    /// Recall after the last stage, where the recording holds the scene.
    pub recall: Option<f64>,
    pub rig_time_s: f64,
    pub compute_time_s: f64,
    /// Rig time covered over compute time.
    pub speedup: f64,
    pub verified: bool,
    pub verified_stages: u32,
    pub difference: Option<String>,
    /// How the recomputed models' outputs moved from the recorded ones,
    /// where they did (`--from acquire --verify` without `--exact`).
    pub drift: Option<Drift>,
    /// In a replay that gives the search its own models' outputs, the
    /// first decision that differs from the recording.
    #[serde(skip)]
    pub changed: Option<String>,
    pub diverged: Option<String>,
    pub ended: Option<String>,
    /// The file ended properly.
    pub complete: bool,
    /// What the live view served (`--live`).
    pub live: Option<crate::live::LiveStats>,
}

/// Replays `recording`, calling `on_stage` after each stage.
///
/// `--from acquire --verify` (not `--exact`) replays twice when the models
/// drift. The first replay runs the models on the recorded frames and
/// measures how far their outputs moved from the recorded ones, and feeds
/// the search the recorded outputs, so the search itself is verified over
/// the whole recording; if the outputs moved, a second replay feeds the
/// search its own outputs and finds the first decision that changed
/// because of them.
pub fn replay(
    recording: Arc<Recording>,
    options: &ReplayOptions,
    on_stage: impl FnMut(&saccade_components::search::StageRow),
) -> Result<(ReplayReport, crate::run::Search), String> {
    if recording.complete_stages() == 0 {
        return Err(format!(
            "it holds no complete stage to replay{}",
            recording.cut_note()
        ));
    }
    let scene = if options.without_scene {
        None
    } else {
        recording.scene()?.map(Arc::new)
    };
    let start_stage = options.start.unwrap_or(recording.first_stage());
    check_start(&recording, options)?;
    let start = std::time::Instant::now();
    let checks_drift = options.from == ReplayFrom::Acquire && options.verify && !options.exact;
    let drift = Arc::new(Mutex::new(Drift::default()));
    let (models, compare) = match options.from {
        ReplayFrom::Detect => (recorded_models(&recording, options)?, Compare::All),
        ReplayFrom::Acquire => {
            let feed = match checks_drift {
                true => Feed::Checked(drift.clone()),
                false => Feed::Live,
            };
            (resim(&recording, start_stage, feed), Compare::All)
        }
    };
    let mut on_stage = on_stage;
    let shown = |row: &saccade_components::search::StageRow| {
        if row.stage >= start_stage {
            on_stage(row);
        }
    };
    let pass = Pass::of(models, compare);
    let (mut report, mut search) = replay_pass(&recording, options, &scene, pass, shown)?;
    let drift = drift.lock().expect("drift lock").clone();
    if drift.any() && report.difference.is_some() {
        // The search diverges on the recorded outputs already: that is the
        // finding; the drift is reported beside it.
        report.drift = Some(drift);
        report.verified = false;
    } else if drift.any() {
        // Where the search goes once it is given its own models' outputs.
        let (again, _) = replay_pass(
            &recording,
            options,
            &scene,
            Pass::of(
                resim(&recording, start_stage, Feed::Live),
                Compare::Decisions,
            ),
            |_| {},
        )?;
        report.drift = Some(Drift {
            first_decision: again.changed,
            ..drift
        });
        report.verified = false;
    }
    report.compute_time_s = start.elapsed().as_secs_f64();
    report.speedup = report.rig_time_s / report.compute_time_s.max(1e-12);
    report.targets_output = search.targets().len();
    Ok((report, search))
}

/// The models built by name, standing in from stage `start` on with `feed`
/// and the recorded outputs before it.
fn resim(recording: &Arc<Recording>, start: u32, feed: Feed) -> Models {
    if start == recording.first_stage() && matches!(feed, Feed::Live) {
        return Models::Named;
    }
    let recording = recording.clone();
    let resim = Resim { start, feed };
    Models::Wrapped(Box::new(move |m: StandIns| {
        Ok(StandIns {
            detector: Box::new(ResimDetector::new(
                m.detector,
                recording.clone(),
                resim.clone(),
            )?),
            segmenter: Box::new(ResimSegmenter::new(m.segmenter, recording, resim)),
        })
    }))
}

/// Refuses a start the recording cannot give: past its stages, after
/// `--until`, or one whose earlier stages' model outputs it does not hold.
fn check_start(recording: &Recording, options: &ReplayOptions) -> Result<(), String> {
    let Some(start) = options.start else {
        return Ok(());
    };
    let first = recording.first_stage();
    if start < first || start >= first + recording.complete_stages() {
        return Err(format!(
            "--start {start}: the recording holds {}",
            recording.describe_stages()
        ));
    }
    if options.until.is_some_and(|u| u < start) {
        return Err(format!("--until comes before --start {start}"));
    }
    if start > first && options.from == ReplayFrom::Acquire {
        // The stages before the start are reached from the recorded outputs.
        crate::recording::modes::supports_from_detect(recording)
            .map_err(|e| format!("--start needs what --from detect does: {e}"))?;
    }
    Ok(())
}

/// The recorded detections and segmentations, standing in for the models
/// (`--from detect`).
fn recorded_models(recording: &Arc<Recording>, options: &ReplayOptions) -> Result<Models, String> {
    if options.detector.is_some() || options.segmenter.is_some() {
        return Err(
            "--from detect replays the recorded detections and segmentations: it runs \
             no model, so it takes no --detector or --segmenter (use --from acquire)"
                .into(),
        );
    }
    crate::recording::modes::supports_from_detect(recording)?;
    Ok(Models::Given(StandIns {
        detector: Box::new(RecordedDetector::new(recording)?),
        segmenter: Box::new(RecordedSegmenter::new(recording.clone())),
    }))
}

/// What one replay pass runs with.
struct Pass {
    models: Models,
    /// How its stages are compared with the recording (with --verify).
    compare: Compare,
    /// The search's configuration, where it is not the recorded one (a
    /// what-if).
    config: Option<SearchConfig>,
    /// Where the pass is recorded, if it is.
    recorder: Option<crate::recording::Recorder>,
}

impl Pass {
    fn of(models: Models, compare: Compare) -> Pass {
        Pass {
            models,
            compare,
            config: None,
            recorder: None,
        }
    }
}

/// A replay of `recording` with its search configured by `config`,
/// recorded by `recorder`, the models run on the recorded frames: a
/// what-if without a scene ([`super::whatif`]). It stops where the search
/// asks for a gaze the recording does not hold.
pub fn replay_with(
    recording: Arc<Recording>,
    options: &ReplayOptions,
    config: SearchConfig,
    recorder: crate::recording::Recorder,
) -> Result<(ReplayReport, crate::run::Search), String> {
    let pass = Pass {
        models: Models::Named,
        compare: Compare::All,
        config: Some(config),
        recorder: Some(recorder),
    };
    let (report, mut search) = replay_pass(&recording, options, &None, pass, |_| {})?;
    crate::run::finish_recording(&mut search);
    Ok((report, search))
}

/// One replay of `recording` as `pass` says.
fn replay_pass(
    recording: &Arc<Recording>,
    options: &ReplayOptions,
    scene: &Option<Arc<saccade_components::Scene>>,
    pass: Pass,
    mut on_stage: impl FnMut(&saccade_components::search::StageRow),
) -> Result<(ReplayReport, crate::run::Search), String> {
    let Pass {
        models,
        compare,
        config,
        recorder,
    } = pass;
    let run = recording.run.clone();
    let pixels_from = match options.from {
        ReplayFrom::Detect => u32::MAX,
        ReplayFrom::Acquire => options.start.unwrap_or(recording.first_stage()),
    };
    let state = ReplayState::new(recording.clone(), scene.clone(), pixels_from);
    let (detector, segmenter) = match models {
        Models::Given(_) => (RECORDED.to_string(), RECORDED.to_string()),
        _ => (
            replayed_model(&run.detector, options.detector.as_deref(), "detector")?,
            replayed_model(&run.segmenter, options.segmenter.as_deref(), "segmenter")?,
        ),
    };
    let config = config.unwrap_or_else(|| run.config.clone());
    // A measured run's host times are charged again as recorded.
    let measured = saccade_components::HostTimeMode::Measured;
    let recorded_host = (run.config.host_time.mode == measured
        && config.host_time.mode == measured)
        .then(|| saccade_components::HostCost(Box::new(RecordedMeter::new(recording))));
    let spec = crate::run::SearchSpec {
        config,
        detector,
        segmenter,
        labels: run.labels,
        plugins: options.plugins.clone(),
        recorder,
        live: options.live.take(),
        onnxruntime: options.onnxruntime.clone(),
        models,
    };
    let start = std::time::Instant::now();
    let mut search = crate::run::build_with(spec, |app, times| {
        app.add_plugins(ReplaySourcePlugin {
            state,
            times: times.clone(),
            verify: options.verify,
            compare,
            until: options.until,
        });
    })?;
    if let Some(host) = recorded_host {
        search.app.insert_resource(host);
    }
    if let Some(keyframe) = recording.segment.as_ref().and_then(|s| s.keyframe.as_ref()) {
        keyframe.restore(search.app.world_mut())?;
    }
    crate::run::drive(&mut search, None, &mut on_stage);
    let compute = start.elapsed().as_secs_f64();
    let live = crate::run::stop_live(&mut search);
    let world = search.app.world();
    let outcome = world.resource::<ReplayOutcome>().clone();
    let progress = world.resource::<Progress>().clone();
    let log = world.resource::<StageLog>();
    let rig_time_s = world
        .resource::<saccade_components::RigClock>()
        .now()
        .as_secs_f64();
    let report = ReplayReport {
        from: options.from,
        start: options.start.unwrap_or(recording.first_stage()),
        first_stage: recording.first_stage(),
        method: run.config.method.name().into(),
        detector: run.detector,
        seed: run.config.seed,
        recorded_version: run.version,
        host_time: run.config.host_time.mode,
        recorded_stages: recording.complete_stages(),
        stages: log.rows.len() as u32,
        gazes: progress.gazes_used,
        targets_output: 0,
        recall: log.rows.last().and_then(|r| r.recall),
        rig_time_s,
        compute_time_s: compute,
        speedup: rig_time_s / compute.max(1e-12),
        verified: options.verify && outcome.difference.is_none() && outcome.diverged.is_none(),
        verified_stages: outcome.verified_stages,
        difference: outcome.difference,
        drift: None,
        changed: outcome.difference_after_drift,
        diverged: outcome.diverged,
        ended: outcome.ended,
        complete: recording.complete,
        live,
    };
    Ok((report, search))
}
