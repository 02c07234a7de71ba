//! `saccade bench --suite paper`: the paper's section III in one command —
//! recall against gazes and rig time for every method, recall against the
//! share of high-probability regions (Table I), every detector with and
//! without the PPM (Table II), and the deviation of found targets from the
//! frame centre — written as `results.json`, CSV files and `report.md`.
//!
//! Runs go to a pool of threads, one run per thread at a time; each run is
//! deterministic on its own and results are kept in job order, so the
//! output does not depend on the number of threads. Recall at a budget is
//! read off a run's per-stage log: the recall after the last stage that
//! fits within the budget (runs of one method differ only in where they
//! stop, so one run of the largest budget gives every smaller one).

pub mod host;
pub mod jobs;
pub mod plot;
pub mod report;
pub mod run;
pub mod speed;

pub use jobs::{HIGH_PROB, Job, Outcome, Results};
pub use report::write_outputs;
pub use run::{BenchContext, recall_at_budget, recall_at_rig_time, run_outdoor};

use crate::error::{Error, Result};
use crate::models::DEFAULT_DETECTOR;
use crate::sim::Knobs;
use clap::Args;
use saccade_components::search::Method;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Which experiments: `paper` (section III) or `speed` (host time per
    /// stage and set, gazes per second, a stage's cost from 10² to 10⁵
    /// particles).
    #[arg(long, default_value = "paper", value_parser = ["paper", "speed"])]
    pub suite: String,
    /// Scene seeds 0..N of each experiment.
    #[arg(long, default_value_t = 11, value_name = "N")]
    pub seeds: u64,
    /// Where to write results.json, the CSV files and report.md.
    #[arg(long, default_value = "bench", value_name = "DIR")]
    pub out: PathBuf,
    /// Two seeds, budgets to 400, one seed per Table I row: for CI.
    #[arg(long)]
    pub quick: bool,
    /// Threads (default: the machine's cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Detectors for Table II and the speed suite's throughput, by
    /// registered name; `DETECTOR+SEGMENTER` pairs one with a segmenter
    /// (`builtin+builtin`, the pixel-rule pair), the default segmenter
    /// (`learned`) otherwise. The default list: the default pair on each
    /// engine, then the pixel-rule detector with the default segmenter and
    /// the pixel-rule pair. Names are separated by spaces
    /// (`--detectors learned builtin+builtin`), since arguments have commas.
    #[arg(
        long,
        num_args = 1..,
        default_values = [
            "learned",
            "learned:backend=ort+learned:backend=ort",
            "builtin",
            "builtin+builtin",
        ],
        value_name = "NAME[:ARGS][+SEGMENTER]"
    )]
    pub detectors: Vec<String>,
    /// Where ONNX Runtime is, for ONNX detectors.
    #[arg(long, value_name = "PATH")]
    pub onnxruntime: Option<PathBuf>,
    /// The largest stage of the speed suite's scaling runs (each particle
    /// holds a 150 KB frame until the next stage).
    #[arg(long, default_value_t = 100_000, value_name = "N")]
    pub max_particles: u32,
    /// How the runs' rig clocks charge the host's work: model (default),
    /// measured or none (docs/timing.md). Each detector is also run on a
    /// free host (none) for the comparison of the two.
    #[arg(long, default_value = "model", value_parser = parse_host_time, value_name = "MODE")]
    pub host_time: saccade_components::HostTimeMode,
}

fn parse_host_time(s: &str) -> std::result::Result<saccade_components::HostTimeMode, String> {
    saccade_components::HostTimeMode::from_name(s)
        .ok_or_else(|| format!("unknown host-time mode `{s}`; choose model, measured or none"))
}

/// The experiments' jobs.
pub fn plan(
    seeds: u64,
    quick: bool,
    detectors: &[String],
    host_time: saccade_components::HostTimeMode,
) -> (Vec<Job>, Vec<u32>) {
    let budgets: Vec<u32> = if quick {
        vec![100, 200, 300, 400]
    } else {
        vec![100, 200, 300, 400, 600, 800]
    };
    let top = *budgets.last().expect("budgets");
    let mut jobs = Vec::new();
    let job = |experiment, method: Method, detector: &str, seed, budget, high_prob| Job {
        experiment,
        method: method.name().into(),
        detector: detector.into(),
        scene_seed: seed,
        budget,
        high_prob,
        host_time,
    };
    for method in Method::ALL {
        for seed in 0..seeds {
            jobs.push(job("recall", method, DEFAULT_DETECTOR, seed, top, None));
        }
    }
    let table_seeds = if quick { 1 } else { seeds };
    for p in HIGH_PROB {
        for method in [Method::PpmPs, Method::Rpm, Method::Mpf] {
            for seed in 0..table_seeds {
                jobs.push(job(
                    "high-prob",
                    method,
                    DEFAULT_DETECTOR,
                    seed,
                    400,
                    Some(p),
                ));
            }
        }
    }
    for d in detectors {
        for method in [Method::PpmPs, Method::Mpf] {
            for seed in 0..seeds {
                jobs.push(job("detectors", method, d, seed, 400, None));
            }
        }
    }
    // The detectors' ppm-ps runs again on a free host, beside them.
    let free = saccade_components::HostTimeMode::None;
    if host_time != free {
        for d in detectors {
            for seed in 0..seeds {
                jobs.push(Job {
                    host_time: free,
                    ..job("host-time", Method::PpmPs, d, seed, 400, None)
                });
            }
        }
    }
    (jobs, budgets)
}

fn run_job(job: &Job, ctx: &BenchContext) -> Outcome {
    let knobs = Knobs {
        high_prob: job.high_prob,
        ..Default::default()
    };
    let method = Method::from_name(&job.method).expect("a planned method");
    let ctx = BenchContext {
        host_time: job.host_time,
        ..ctx.clone()
    };
    let result = run_outdoor(
        method,
        &job.detector,
        job.scene_seed,
        job.budget,
        &knobs,
        &ctx,
    );
    match result {
        Ok(report) => Outcome {
            job: job.clone(),
            report: Some(report),
            error: None,
        },
        Err(e) => Outcome {
            job: job.clone(),
            report: None,
            error: Some(e),
        },
    }
}

/// Runs `jobs` on `threads` threads; outcomes in job order.
pub fn run_all(jobs: &[Job], threads: usize, ctx: &BenchContext, progress: bool) -> Vec<Outcome> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<Outcome>>> = jobs.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let outcome = run_job(job, ctx);
                    *slots[i].lock().expect("slot") = Some(outcome);
                    let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                    if progress {
                        progress_bar(n, jobs.len());
                    }
                }
            });
        }
    });
    if progress {
        eprintln!();
    }
    slots
        .into_iter()
        .map(|m| m.into_inner().expect("slot").expect("every job ran"))
        .collect()
}

fn progress_bar(done: usize, total: usize) {
    let width = 40;
    let filled = done * width / total.max(1);
    eprint!(
        "\r[{}{}] {done}/{total} runs",
        "#".repeat(filled),
        "-".repeat(width - filled)
    );
}

pub fn bench_command(args: BenchArgs, plugins: crate::schedule::SearchPlugins) -> Result<()> {
    let ctx = BenchContext {
        onnxruntime: args.onnxruntime.clone(),
        plugins,
        host_time: args.host_time,
    };
    if args.seeds == 0 {
        return Err(Error::Usage("--seeds must be at least 1".into()));
    }
    if args.suite == "speed" {
        if args.max_particles < 100 {
            return Err(Error::Usage(
                "--max-particles must be at least 100 (the scaling runs start there)".into(),
            ));
        }
        return crate::bench::speed::speed_command(
            args.seeds,
            args.quick,
            &args.detectors,
            &ctx,
            args.max_particles,
            &args.out,
        );
    }
    let seeds = if args.quick {
        args.seeds.min(2)
    } else {
        args.seeds
    };
    let (jobs, budgets) = plan(seeds, args.quick, &args.detectors, args.host_time);
    let threads = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let start = std::time::Instant::now();
    let runs = run_all(&jobs, threads, &ctx, true);
    let results = Results {
        seeds,
        budgets,
        rig_times_s: vec![0.25, 0.5, 1.0, 1.5, 2.0, 2.5],
        runs,
    };
    write_outputs(&results, &args.out).map_err(|e| Error::Write {
        path: args.out.clone(),
        message: e.to_string(),
    })?;
    eprintln!(
        "{} runs in {:.0} s on {threads} threads; wrote {}",
        jobs.len(),
        start.elapsed().as_secs_f64(),
        args.out.join("report.md").display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::{RunReport, RunSetup, run_search};
    use crate::sim::{Preset, generate};
    use saccade_components::search::SearchConfig;
    use saccade_components::search::StageRow;

    fn report(rows: &[(u32, f64, f64)]) -> RunReport {
        let scene = generate(Preset::PaperIndoor, 0, &Knobs::default()).unwrap();
        let setup = RunSetup::simulated(
            scene,
            SearchConfig {
                budget: 10,
                ..Default::default()
            },
        );
        let (mut r, _) = run_search(setup, |_| {}).unwrap();
        r.panorama_recall = 0.1;
        r.per_stage = rows
            .iter()
            .map(|&(particles, recall, rig)| StageRow {
                particles,
                recall: Some(recall),
                rig_time_s: rig,
                ..Default::default()
            })
            .collect();
        r
    }

    #[test]
    fn recall_at_a_budget_is_the_last_stage_within_it() {
        let r = report(&[(64, 0.2, 0.2), (40, 0.4, 0.35), (40, 0.5, 0.5)]);
        assert_eq!(recall_at_budget(&r, 0), 0.1, "the panorama's");
        assert_eq!(recall_at_budget(&r, 50), 0.1);
        assert_eq!(recall_at_budget(&r, 64), 0.2);
        assert_eq!(recall_at_budget(&r, 143), 0.4);
        assert_eq!(recall_at_budget(&r, 144), 0.5);
        assert_eq!(recall_at_rig_time(&r, 0.1), 0.1);
        assert_eq!(recall_at_rig_time(&r, 0.4), 0.4);
    }
}
