//! Mutation fuzzing that runs on stable Rust (DESIGN §6: every input is
//! validated at the boundary).
//!
//! `cargo fuzz` needs a nightly toolchain this project does not have, so
//! this is a seeded mutator instead: each target takes a valid input of
//! its kind ([`targets::Corpus`]), breaks it ([`mutate`]) and feeds it in
//! where the program would. A case that panics is counted, its input kept
//! and the campaign goes on; a case that runs past the hang limit stops the
//! process (a thread cannot be stopped), naming the case. Every case has
//! its own seed, so `--target T --case N` replays one exactly.
//!
//! The test suite runs a bounded campaign (`tests/fuzz.rs`); the long run
//! is `cargo run --release --example fuzz -- --minutes 30`
//! (`docs/hardening.md`).

pub mod keyframe;
pub mod mutate;
pub mod targets;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One boundary to fuzz: `run` builds a case from its generator and feeds
/// it in, leaving the input it made in the buffer (kept when it fails).
pub struct Target {
    pub name: &'static str,
    pub run: fn(&mut ChaCha8Rng, &targets::Corpus, &mut Vec<u8>),
}

/// Every target, in the order a campaign runs them.
pub const TARGETS: [Target; 10] = [
    Target {
        name: "mcap",
        run: targets::mcap_file,
    },
    Target {
        name: "replay-metadata",
        run: targets::replay_metadata,
    },
    Target {
        name: "scene",
        run: targets::scene_file,
    },
    Target {
        name: "rig",
        run: targets::rig_file,
    },
    Target {
        name: "onnx-outputs",
        run: targets::onnx_outputs,
    },
    Target {
        name: "protocol",
        run: targets::protocol,
    },
    Target {
        name: "mirror-host",
        run: targets::mirror_host,
    },
    Target {
        name: "live-viewer",
        run: targets::live_viewer,
    },
    Target {
        name: "mcap-crc",
        run: targets::mcap_crc,
    },
    Target {
        name: "keyframe",
        run: keyframe::keyframe,
    },
];

/// What a campaign does.
#[derive(Clone, Debug)]
pub struct Campaign {
    pub seed: u64,
    /// Time per target.
    pub per_target: Duration,
    /// The targets by name; all when empty.
    pub only: Vec<String>,
    /// Run just this case of each target (with its seed).
    pub case: Option<u64>,
    /// A case running longer than this is a hang.
    pub hang_after: Duration,
    /// Where failing inputs are written.
    pub keep: Option<PathBuf>,
}

/// What one target's cases did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tally {
    pub target: String,
    pub cases: u64,
    pub panics: u64,
    /// The first panic: its case number and message.
    pub first_panic: Option<(u64, String)>,
    pub slowest: Duration,
}

/// A case's seed: the campaign's, the target's place and the case number.
fn case_seed(seed: u64, target: usize, case: u64) -> u64 {
    seed ^ ((target as u64) << 56) ^ case.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// The case in flight, for the watchdog.
type InFlight = Arc<Mutex<Option<(String, u64, Instant)>>>;

/// Runs `campaign`, calling `progress` after each target.
pub fn run(campaign: &Campaign, mut progress: impl FnMut(&Tally)) -> Result<Vec<Tally>, String> {
    let mut corpus = targets::Corpus::build()?;
    (corpus.segment, corpus.keyframe) = keyframe::corpus()?;
    let in_flight: InFlight = Arc::default();
    let _watchdog = watchdog(in_flight.clone(), campaign.hang_after);
    let message: Arc<Mutex<Option<String>>> = Arc::default();
    let hook_message = message.clone();
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let what = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        let at = info
            .location()
            .map_or(String::new(), |l| format!(" at {l}"));
        *hook_message.lock().unwrap_or_else(|e| e.into_inner()) = Some(format!("{what}{at}"));
    }));
    let mut tallies = Vec::new();
    for (index, target) in TARGETS.iter().enumerate() {
        if !campaign.only.is_empty() && !campaign.only.iter().any(|n| n == target.name) {
            continue;
        }
        let mut tally = Tally {
            target: target.name.into(),
            ..Default::default()
        };
        let started = Instant::now();
        let mut case = campaign.case.unwrap_or(0);
        loop {
            let seed = case_seed(campaign.seed, index, case);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut input = Vec::new();
            let t = Instant::now();
            *in_flight.lock().unwrap_or_else(|e| e.into_inner()) =
                Some((target.name.into(), case, t));
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                (target.run)(&mut rng, &corpus, &mut input)
            }));
            *in_flight.lock().unwrap_or_else(|e| e.into_inner()) = None;
            tally.slowest = tally.slowest.max(t.elapsed());
            tally.cases += 1;
            if outcome.is_err() {
                tally.panics += 1;
                let m = message
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .take()
                    .unwrap_or_default();
                if let Some(dir) = &campaign.keep {
                    let _ = std::fs::create_dir_all(dir);
                    let _ = std::fs::write(dir.join(format!("{}-{case}", target.name)), &input);
                }
                tally.first_panic.get_or_insert((case, m));
            }
            case += 1;
            if campaign.case.is_some() || started.elapsed() >= campaign.per_target {
                break;
            }
        }
        progress(&tally);
        tallies.push(tally);
    }
    std::panic::set_hook(previous);
    Ok(tallies)
}

/// A thread that ends the process when a case runs past `limit`: the case
/// is named so it can be run again alone.
fn watchdog(in_flight: InFlight, limit: Duration) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        // Ends with the campaign, when it alone holds the case in flight.
        while Arc::strong_count(&in_flight) > 1 {
            std::thread::sleep(Duration::from_millis(200));
            let flight = in_flight.lock().unwrap_or_else(|e| e.into_inner()).clone();
            if let Some((target, case, started)) = flight
                && started.elapsed() > limit
            {
                eprintln!(
                    "fuzz: HANG: target {target} case {case} has run {:.1} s (limit {:.0} s); \
                     run it alone with --target {target} --case {case}",
                    started.elapsed().as_secs_f64(),
                    limit.as_secs_f64()
                );
                std::process::exit(3);
            }
        }
    })
}

/// Limits this process's address space to `bytes` (`ulimit -v`), so that
/// an allocation a bound failed to stop aborts here instead of swapping.
pub fn limit_memory(bytes: u64) -> Result<(), String> {
    #[cfg(unix)]
    {
        let lim = libc::rlimit {
            rlim_cur: bytes as libc::rlim_t,
            rlim_max: bytes as libc::rlim_t,
        };
        // SAFETY: setrlimit reads the struct only.
        if unsafe { libc::setrlimit(libc::RLIMIT_AS, &lim) } != 0 {
            return Err(format!(
                "cannot limit memory: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    Ok(())
}
