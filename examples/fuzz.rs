//! The long fuzzing run (`docs/hardening.md`): every input boundary of
//! saccade fed mutated inputs for as long as asked, under a memory cap.
//!
//! ```sh
//! cargo run --release --example fuzz -- --minutes 30
//! cargo run --release --example fuzz -- --target mcap --case 1234   # one case again
//! ```
//!
//! It prints each target's cases, panics and slowest case, and exits 1 if
//! any case panicked (3 if one hung, from the watchdog).

use clap::Parser;
use saccade::fuzz::{Campaign, TARGETS, limit_memory, run};
use std::time::Duration;

#[derive(Parser)]
struct Args {
    /// Minutes in all, shared between the targets.
    #[arg(long, default_value_t = 1.0)]
    minutes: f64,
    /// Only this target (repeatable): mcap, replay-metadata, scene, rig,
    /// onnx-outputs, protocol, mirror-host.
    #[arg(long)]
    target: Vec<String>,
    /// Run one case of each target (with the campaign's seed).
    #[arg(long)]
    case: Option<u64>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Address-space cap of the process, MiB.
    #[arg(long, default_value_t = 2048)]
    memory_mb: u64,
    /// A case running longer than this is a hang, seconds.
    #[arg(long, default_value_t = 20.0)]
    hang_s: f64,
    /// Where failing inputs are kept.
    #[arg(long, default_value = "target/fuzz-failures")]
    keep: std::path::PathBuf,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    if let Err(e) = limit_memory(args.memory_mb << 20) {
        eprintln!("fuzz: {e}");
        return std::process::ExitCode::from(2);
    }
    let targets = if args.target.is_empty() {
        TARGETS.len()
    } else {
        args.target.len()
    };
    let campaign = Campaign {
        seed: args.seed,
        per_target: Duration::from_secs_f64(args.minutes * 60.0 / targets as f64),
        only: args.target,
        case: args.case,
        hang_after: Duration::from_secs_f64(args.hang_s),
        keep: Some(args.keep),
    };
    println!(
        "fuzz: seed {}, {:.1} s a target, {} MiB address space, hang after {} s",
        campaign.seed,
        campaign.per_target.as_secs_f64(),
        args.memory_mb,
        args.hang_s
    );
    let tallies = match run(&campaign, |t| {
        println!(
            "  {:<16} {:>9} cases  {:>3} panics  slowest {:>7.1} ms{}",
            t.target,
            t.cases,
            t.panics,
            t.slowest.as_secs_f64() * 1e3,
            t.first_panic
                .as_ref()
                .map_or(String::new(), |(c, m)| format!("  first: case {c}: {m}"))
        )
    }) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("fuzz: cannot build the corpus: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let cases: u64 = tallies.iter().map(|t| t.cases).sum();
    let panics: u64 = tallies.iter().map(|t| t.panics).sum();
    println!("fuzz: {cases} cases, {panics} panics, 0 hangs, 0 aborts");
    if panics > 0 {
        std::process::ExitCode::from(1)
    } else {
        std::process::ExitCode::SUCCESS
    }
}
