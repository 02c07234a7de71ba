//! What both suites share: one `paper-outdoor` run of a method with a
//! detector, and a run's recall read off at a budget or a rig time.

use crate::run::{RunReport, RunSetup, run_search};
use crate::schedule::SearchPlugins;
use crate::sim::{Knobs, Preset, generate};
use saccade_components::search::{Method, SearchConfig};
use std::path::PathBuf;

/// What every bench run is built with besides its job: where ONNX Runtime
/// is, and the program's plugins (so `--detectors` may name theirs).
#[derive(Clone, Default)]
pub struct BenchContext {
    pub onnxruntime: Option<PathBuf>,
    pub plugins: SearchPlugins,
    /// How the runs' rig clocks charge the host (`--host-time`).
    pub host_time: saccade_components::HostTimeMode,
}

/// One `paper-outdoor` run of `method` with `detector` (`DETECTOR[+SEGMENTER]`)
/// on scene `seed`.
pub fn run_outdoor(
    method: Method,
    detector: &str,
    scene_seed: u64,
    budget: u32,
    knobs: &Knobs,
    ctx: &BenchContext,
) -> std::result::Result<RunReport, String> {
    let scene = generate(Preset::PaperOutdoor, scene_seed, knobs)?;
    let mut config = SearchConfig {
        method,
        budget,
        ..Default::default()
    };
    config.host_time.mode = ctx.host_time;
    let (detector, segmenter) = detector
        .split_once('+')
        .unwrap_or((detector, crate::models::DEFAULT_SEGMENTER));
    let setup = RunSetup {
        detector: detector.into(),
        segmenter: segmenter.into(),
        onnxruntime: ctx.onnxruntime.clone(),
        plugins: ctx.plugins.clone(),
        ..RunSetup::simulated(scene, config)
    };
    run_search(setup, |_| {}).map(|(r, _)| r)
}

/// Recall after the last stage within `budget` gazes; before any gaze,
/// what the panorama alone found.
pub fn recall_at_budget(r: &RunReport, budget: u32) -> f64 {
    let mut used = 0;
    let mut recall = r.panorama_recall;
    for row in &r.per_stage {
        used += row.particles;
        if used > budget {
            break;
        }
        recall = row.recall.unwrap_or(recall);
    }
    recall
}

/// Recall after the last stage that ended by rig time `t` seconds; before
/// the first, the panorama's once its map took effect (the first stage
/// waits for it, `StageRow::host`), and nothing before that.
pub fn recall_at_rig_time(r: &RunReport, t: f64) -> f64 {
    let before = if t >= first_map_s(r) {
        r.panorama_recall
    } else {
        0.0
    };
    r.per_stage
        .iter()
        .take_while(|row| row.rig_time_s <= t)
        .filter_map(|row| row.recall)
        .last()
        .unwrap_or(before)
}

/// Rig seconds until the first map took effect: what the first stage
/// waited for it.
pub fn first_map_s(r: &RunReport) -> f64 {
    r.per_stage
        .first()
        .map_or(0.0, |row| row.host.map_wait_ns as f64 * 1e-9)
}
