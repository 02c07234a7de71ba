//! What the bench suite runs and what it keeps: one job per run, its
//! outcome, and the whole suite's results, which the report writers read.

use crate::run::RunReport;
use serde::Serialize;

/// The paper's Table I shares of high-probability regions.
pub const HIGH_PROB: [f64; 5] = [0.27, 0.35, 0.41, 0.49, 0.63];

/// One run to make.
#[derive(Clone, Debug, Serialize)]
pub struct Job {
    pub experiment: &'static str,
    pub method: String,
    pub detector: String,
    pub scene_seed: u64,
    pub budget: u32,
    pub high_prob: Option<f64>,
    pub host_time: saccade_components::HostTimeMode,
}

/// A finished run.
#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    pub job: Job,
    pub report: Option<RunReport>,
    pub error: Option<String>,
}

/// Everything the suite measured.
#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub seeds: u64,
    pub budgets: Vec<u32>,
    pub rig_times_s: Vec<f64>,
    pub runs: Vec<Outcome>,
}
