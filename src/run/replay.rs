//! Running a replay: the search built as the recorded run was, with the
//! replay source feeding its rig, driven to the end of the recording (or
//! the first difference), and what it did.

use crate::recording::load::Recording;
use crate::source::replay::{ReplayOutcome, ReplaySourcePlugin, ReplayState};
use saccade_components::search::{Progress, StageLog};
use serde::Serialize;
use std::sync::Arc;

/// How to replay.
#[derive(Clone, Default)]
pub struct ReplayOptions {
    pub verify: bool,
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
    pub method: String,
    pub detector: String,
    pub seed: u64,
    pub recorded_version: String,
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
    pub diverged: Option<String>,
    pub ended: Option<String>,
    /// The file ended properly.
    pub complete: bool,
}

/// Replays `recording`, calling `on_stage` after each stage.
pub fn replay(
    recording: Arc<Recording>,
    options: &ReplayOptions,
    mut on_stage: impl FnMut(&saccade_components::search::StageRow),
) -> Result<(ReplayReport, crate::run::Search), String> {
    let run = recording.run.clone();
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
    let start = std::time::Instant::now();
    let state = ReplayState::new(recording.clone(), scene);
    let spec = crate::run::SearchSpec {
        config: run.config.clone(),
        detector: replayed_model(&run.detector, options.detector.as_deref(), "detector")?,
        segmenter: replayed_model(&run.segmenter, options.segmenter.as_deref(), "segmenter")?,
        labels: run.labels,
        plugins: options.plugins.clone(),
        recorder: None,
        onnxruntime: options.onnxruntime.clone(),
    };
    let mut search = crate::run::build_with(spec, |app, times| {
        app.add_plugins(ReplaySourcePlugin {
            state,
            times: times.clone(),
            verify: options.verify,
            until: options.until,
        });
    })?;
    crate::run::drive(&mut search, None, &mut on_stage);
    let compute = start.elapsed().as_secs_f64();
    let world = search.app.world();
    let outcome = world.resource::<ReplayOutcome>().clone();
    let progress = world.resource::<Progress>().clone();
    let log = world.resource::<StageLog>();
    let rig_time_s = world
        .resource::<saccade_components::RigClock>()
        .now()
        .as_secs_f64();
    let report = ReplayReport {
        method: run.config.method.name().into(),
        detector: run.detector,
        seed: run.config.seed,
        recorded_version: run.version,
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
        diverged: outcome.diverged,
        ended: outcome.ended,
        complete: recording.complete,
    };
    let targets = search.targets().len();
    Ok((
        ReplayReport {
            targets_output: targets,
            ..report
        },
        search,
    ))
}
