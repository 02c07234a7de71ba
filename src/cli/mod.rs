//! The command line: one module per subcommand, this one only parses and
//! dispatches. Exit codes: 0 done, 1 the rig or a replay failed, 2 bad
//! input, 3 a replay whose models drifted, 4 a corrupt recording, 101 a
//! bug (a panic, printed as one line).

use crate::error::Result;
use crate::schedule::SearchPlugins;
use clap::{Parser, Subcommand};

pub mod args;
pub mod calibrate;
pub mod corrupt;
pub mod devices;
pub mod disk;
pub mod emulate;
pub mod inspect;
pub mod replay;
pub mod replay_args;
pub mod rig;
pub mod run;
pub mod scene;
pub mod set;

#[derive(Parser, Debug)]
#[command(
    name = "saccade",
    version,
    about = "Wide-area multi-object search with a steerable high-speed camera"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Render what the simulated rig's cameras see, and save or measure scenes.
    Scene(scene::SceneArgs),
    /// Run a search on the simulated rig and score it against ground truth.
    Run(run::RunArgs),
    /// Show what an MCAP file holds: channels, message counts, log-time
    /// span, run metadata, and whether the file is complete.
    Inspect(inspect::InspectArgs),
    /// Re-run a recorded run from its file: the recorded frames drive the
    /// search, everything above Acquire recomputes; `--verify` compares
    /// every decision with the recording bit for bit.
    Replay(replay::ReplayArgs),
    /// Reproduce the paper's experiments: recall against gazes and rig
    /// time, Table I, Table II, deviation; writes results.json, CSV files
    /// and report.md.
    Bench(crate::bench::BenchArgs),
    /// Emulate a device so the rig runs without hardware.
    #[command(subcommand)]
    Emulate(emulate::EmulateCommand),
    /// List the serial ports and GenICam cameras a rig may use.
    Devices,
    /// Rig files: check one against its devices, or print the default.
    #[command(subcommand)]
    Rig(rig::RigCommand),
    /// Fit the wide camera's calibration (wide px ↔ gaze) on the rig: gaze
    /// at a grid, find each search frame in the panorama, fit the lens.
    Calibrate(calibrate::CalibrateArgs),
}

/// Runs the command line with no plugins.
pub fn run(cli: Cli) -> Result<()> {
    run_with(cli, SearchPlugins::default())
}

/// Runs the command line with `plugins` added to every search.
pub fn run_with(cli: Cli, plugins: SearchPlugins) -> Result<()> {
    match cli.command {
        Command::Scene(args) => scene::scene_command(args),
        Command::Run(args) => run::run_command(args, plugins),
        Command::Inspect(args) => inspect::inspect_command(args),
        Command::Replay(args) => set::replay_command(args, plugins),
        Command::Bench(args) => crate::bench::bench_command(args, plugins),
        Command::Emulate(cmd) => emulate::emulate_command(cmd),
        Command::Devices => devices::devices_command(),
        Command::Rig(cmd) => rig::rig_command(cmd),
        Command::Calibrate(args) => calibrate::calibrate_command(args),
    }
}

/// The whole `saccade` program, as `src/main.rs` runs it.
pub fn main() -> std::process::ExitCode {
    main_with_plugins(SearchPlugins::default())
}

/// The whole `saccade` program with `plugin` added to every search it
/// builds: what a plugin's own binary calls from `main`
/// (`saccade::cli::main_with(MyPlugin)`).
pub fn main_with(plugin: impl bevy_app::Plugin) -> std::process::ExitCode {
    main_with_plugins(SearchPlugins::new().with(plugin))
}

/// [`main_with`] for several plugins.
///
/// Exit codes: 0 done, 1 the rig or a replay failed, 2 bad input (flags,
/// files, recordings), [`PANIC_EXIT`] a bug.
pub fn main_with_plugins(plugins: SearchPlugins) -> std::process::ExitCode {
    crate::keep_freed_memory();
    crate::die_quietly_on_closed_pipe();
    panic_as_one_line();
    let cli = <Cli as clap::Parser>::parse();
    // The backstop: input is checked where it enters, so a panic is a bug;
    // it still ends in one line and an exit code, not a backtrace.
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_with(cli, plugins))) {
        Ok(Ok(())) => std::process::ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(e.exit_code())
        }
        Err(_) => std::process::ExitCode::from(PANIC_EXIT),
    }
}

/// The exit code of a panic (as Rust's own).
pub const PANIC_EXIT: u8 = 101;

/// Makes a panic print one line (where, and what), unless `RUST_BACKTRACE`
/// asks for the whole story.
fn panic_as_one_line() {
    if std::env::var_os("RUST_BACKTRACE").is_some() {
        return;
    }
    std::panic::set_hook(Box::new(|info| {
        let what = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into());
        let at = info
            .location()
            .map_or(String::new(), |l| format!(" at {}:{}", l.file(), l.line()));
        eprintln!(
            "error: internal error{at}: {}; this is a bug in saccade, please report it with the \
             command that made it (RUST_BACKTRACE=1 shows more)",
            what.replace('\n', " ")
        );
    }));
}
