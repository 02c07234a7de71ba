//! What-if replays (`saccade replay FILE --set KEY=VALUE …`): the recorded
//! run again with changed search parameters, compared stage by stage with
//! the recording.
//!
//! A changed search asks for gazes the recorded run never made. Where the
//! file holds the scene, the what-if is a run on that scene with the
//! recorded rig and models: the simulator renders every frame it asks for
//! (the frames the recorded run made come out as recorded, since rendering
//! is deterministic). Without a scene (a rig's recording) the recording is
//! the only source: the what-if goes on while it asks for what the
//! recording holds and stops, saying where, at the first gaze it does not.
//! Either way the what-if is written as a recording of its own (`--record`,
//! else a scratch file) and the two files are compared by their records,
//! so what is compared is what a replay of each would verify.

use super::replay::{ReplayFrom, ReplayOptions, replayed_model};
use super::{RunSetup, run_search};
use crate::recording::load::Recording;
use crate::recording::records::{ImageMode, MirrorRecord, Stamped};
use crate::recording::{Recorder, RunDescription};
use crate::sim::{SceneRenderer, SimFaults, SimMirror, SimSearchCamera, SimWideCamera};
use saccade_components::limits::echo;
use saccade_components::search::{SearchConfig, StageRow};
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;

/// `config` with each `KEY=VALUE` set: a key is a field of the search
/// configuration as its JSON names it (`stage_size`, `method`, `r`,
/// `sigma_t`, `min_score`, `priors.road`, …), a value JSON (`40`, `0.3`,
/// `"rpm"`) or a bare word taken as a string (`rpm`). The result is
/// checked as a configuration from a file is.
pub fn changed_config(config: &SearchConfig, sets: &[String]) -> Result<SearchConfig, String> {
    let mut v = serde_json::to_value(config).expect("a config serialises");
    for set in sets {
        let (key, value) = set.split_once('=').ok_or_else(|| {
            format!(
                "--set {}: expected KEY=VALUE (e.g. --set stage_size=30)",
                echo(set)
            )
        })?;
        let value: Value = serde_json::from_str(value).unwrap_or(Value::String(value.into()));
        let mut slot = &mut v;
        for part in key.split('.') {
            let known: Vec<String> = slot
                .as_object()
                .map(|o| o.keys().cloned().collect())
                .unwrap_or_default();
            slot = match slot.get_mut(part) {
                Some(s) => s,
                None => {
                    return Err(format!(
                        "--set {}: the search configuration has no `{}`; its fields here are {}",
                        echo(set),
                        echo(key),
                        known.join(", ")
                    ));
                }
            };
        }
        *slot = value;
    }
    // A value of the wrong kind is quoted by serde, in full.
    let sets = echo(&sets.join(" "));
    let changed: SearchConfig =
        serde_json::from_value(v).map_err(|e| format!("--set {sets}: {}", echo(&e.to_string())))?;
    changed
        .validate()
        .map_err(|e| format!("--set {sets}: {e}"))?;
    Ok(changed)
}

/// One stage of the recording beside the what-if's.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StageDiff {
    pub stage: u32,
    /// Gazes of the stage in each, and how many of the what-if's are the
    /// recorded ones (same particle, same gaze, bit for bit).
    pub gazes: [usize; 2],
    pub same_gazes: usize,
    /// Each `None` where that run has no such stage.
    pub targets: [Option<u32>; 2],
    pub recall: [Option<f64>; 2],
    pub rig_time_s: [Option<f64>; 2],
}

/// Why a what-if failed: its input (the recording, the changes), or the
/// recording it writes (`out`), which the error must name.
#[derive(Debug)]
pub enum WhatIfError {
    Input(String),
    Output(String),
}

impl From<String> for WhatIfError {
    fn from(e: String) -> WhatIfError {
        WhatIfError::Input(e)
    }
}

/// What a what-if replay did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct WhatIf {
    pub sets: Vec<String>,
    pub stages: Vec<StageDiff>,
    /// Where the what-if stopped before its end: the first gaze the
    /// recording cannot answer, with no scene to render it.
    pub stopped: Option<String>,
    /// The what-if's AP at its end, where the scene is known.
    pub ap: Option<f64>,
}

/// Runs the what-if of `recording` with `config`, writing it to `out`.
pub fn what_if(
    recording: Arc<Recording>,
    options: &ReplayOptions,
    sets: &[String],
    out: &Path,
) -> Result<WhatIf, WhatIfError> {
    let run = &recording.run;
    let config = changed_config(&run.config, sets)?;
    let detector = replayed_model(&run.detector, options.detector.as_deref(), "detector")?;
    let segmenter = replayed_model(&run.segmenter, options.segmenter.as_deref(), "segmenter")?;
    let scene = match options.without_scene {
        true => None,
        false => recording.scene()?,
    };
    let written;
    let (stopped, ap) = match scene {
        Some(scene) => {
            let rig = &run.rig;
            let renderer = Arc::new(SceneRenderer::new(scene, rig.wide.clone(), rig.optics));
            let faults = SimFaults::default();
            let camera = SimSearchCamera::new(renderer.clone(), rig.search_timing, &faults, 0);
            let mut setup = RunSetup {
                detector,
                segmenter,
                labels: run.labels,
                plugins: options.plugins.clone(),
                onnxruntime: options.onnxruntime.clone(),
                mirror: Some(Box::new(SimMirror::new(rig.mirror.clone(), &faults, 0))),
                search_camera: Some(Box::new(camera)),
                wide_camera: Some(Box::new(SimWideCamera::new(
                    renderer.clone(),
                    rig.wide_timing,
                ))),
                ..RunSetup::on(renderer, config)
            };
            let recorder = super::recorder_for(out, &setup, ImageMode::None, Default::default())
                .map_err(WhatIfError::Output)?;
            written = recorder.error.clone();
            setup.recorder = Some(recorder);
            let (report, _) = run_search(setup, |_| {})?;
            (report.error, Some(report.ap))
        }
        None => {
            let description = RunDescription {
                config: &config,
                detector: &run.detector,
                segmenter: &run.segmenter,
                scene_toml: None,
                images: ImageMode::None,
                rig: &run.rig,
                labels: run.labels,
            };
            let recorder = Recorder::create(out, &description).map_err(WhatIfError::Output)?;
            written = recorder.error.clone();
            let options = ReplayOptions {
                verify: false,
                ..options.clone()
            };
            let (r, _) = super::replay::replay_with(recording.clone(), &options, config, recorder)?;
            (r.diverged, None)
        }
    };
    // A write error (a full disk) is the output's, not the recording's.
    if let Some(e) = written.lock().expect("recorder lock").clone() {
        return Err(WhatIfError::Output(e));
    }
    let bytes =
        crate::files::read(out, crate::files::FileKind::Recording).map_err(WhatIfError::Output)?;
    let mine = Recording::read_with(&bytes, false).map_err(WhatIfError::Output)?;
    Ok(WhatIf {
        sets: sets.to_vec(),
        stages: compare(&recording, &mine)?,
        stopped,
        ap,
    })
}

/// The two recordings' stages side by side, as far as both go.
fn compare(theirs: &Recording, mine: &Recording) -> Result<Vec<StageDiff>, String> {
    let n = theirs.complete_stages().max(mine.complete_stages());
    let row = |r: &Recording, s: u32| -> Result<Option<StageRow>, String> {
        let bytes = r.stages.get(&s).and_then(|st| st.stage.clone());
        bytes
            .map(|b| serde_json::from_slice(&b).map_err(|e| format!("stage {s}: {e}")))
            .transpose()
    };
    let gazes = |r: &Recording, s: u32| -> Result<Vec<MirrorRecord>, String> {
        let bytes = r.stages.get(&s).and_then(|st| st.mirror.clone());
        Ok(bytes
            .map(|b| serde_json::from_slice::<Stamped<MirrorRecord>>(&b))
            .transpose()
            .map_err(|e| format!("stage {s}: {e}"))?
            .map_or(Vec::new(), |m| m.items))
    };
    let mut out = Vec::new();
    for s in 0..n {
        let (a, b) = (row(theirs, s)?, row(mine, s)?);
        if a.is_none() && b.is_none() {
            break;
        }
        let (ga, gb) = (gazes(theirs, s)?, gazes(mine, s)?);
        let same = gb
            .iter()
            .filter(|m| ga.iter().any(|r| r.index == m.index && r.gaze == m.gaze))
            .count();
        let pick = |r: &Option<StageRow>| match r {
            Some(r) => (Some(r.targets), r.recall, Some(r.rig_time_s)),
            None => (None, None, None),
        };
        let ((ta, ra, ca), (tb, rb, cb)) = (pick(&a), pick(&b));
        out.push(StageDiff {
            stage: s,
            gazes: [ga.len(), gb.len()],
            same_gazes: same,
            targets: [ta, tb],
            recall: [ra, rb],
            rig_time_s: [ca, cb],
        });
    }
    Ok(out)
}

impl WhatIf {
    /// The table `saccade replay --set` prints.
    pub fn report(&self) -> String {
        let decimal = |r: Option<f64>| r.map_or("—".to_string(), |v| format!("{v:.3}"));
        let count = |n: Option<u32>| n.map_or("—".to_string(), |v| v.to_string());
        let mut out = format!(
            "what-if     {} against the recording\nstage  gazes (same as recorded)  targets      recall           rig time, s\n",
            self.sets.join(" ")
        );
        for d in &self.stages {
            out += &format!(
                "{:5}  {:>4} → {:<4} ({:>4})      {:>4} → {:<4}  {:>6} → {:<6}  {:>6} → {}\n",
                d.stage,
                d.gazes[0],
                d.gazes[1],
                d.same_gazes,
                count(d.targets[0]),
                count(d.targets[1]),
                decimal(d.recall[0]),
                decimal(d.recall[1]),
                decimal(d.rig_time_s[0]),
                decimal(d.rig_time_s[1])
            );
        }
        if let Some(ap) = self.ap {
            out += &format!("AP          {ap:.3} for the what-if at its end\n");
        }
        out
    }
}

/// Where a what-if without `--record` writes itself.
pub fn scratch_path() -> std::path::PathBuf {
    std::env::temp_dir().join(format!("saccade-what-if-{}.mcap", std::process::id()))
}

/// Whether `from` suits a what-if: the changed search needs frames, not
/// recorded detections, since its gazes are not the recorded ones.
pub fn check_from(from: ReplayFrom) -> Result<(), String> {
    match from {
        ReplayFrom::Acquire => Ok(()),
        ReplayFrom::Detect => Err(
            "--set re-runs the search with changed parameters: its gazes are not the recorded \
             ones, so their detections are not in the file; drop --from detect"
                .into(),
        ),
    }
}
