//! `saccade emulate mirror`: the mirror controller without hardware.

use crate::devices::emulate::{serve_pty, serve_tcp};
use crate::devices::{Controller, ControllerConfig, ControllerFaults};
use crate::error::{Error, Result};
use clap::{Args, Subcommand};
use saccade_components::MirrorModel;
use saccade_components::calibration::MirrorDac;
use std::io::Write;

#[derive(Subcommand, Debug)]
pub enum EmulateCommand {
    /// The galvano-mirror controller (docs/mirror-protocol.md), with the
    /// paper's rig: ±20°, 14-bit DAC, 0.4° ramp steps every 0.25 ms.
    Mirror(MirrorEmulatorArgs),
}

#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("link").required(true).args(["pty", "tcp"])))]
pub struct MirrorEmulatorArgs {
    /// Serve on a new pseudo-terminal; its path is printed on stdout.
    #[arg(long)]
    pub pty: bool,
    /// Serve on a TCP address (port 0 picks one); printed on stdout.
    #[arg(long, value_name = "HOST:PORT")]
    pub tcp: Option<String>,
    /// Lose every Nth reply (the request is still carried out).
    #[arg(long, value_name = "N")]
    pub drop_every: Option<u64>,
    /// Send every Nth reply with a broken CRC.
    #[arg(long, value_name = "N")]
    pub corrupt_every: Option<u64>,
    /// Stop answering after N replies.
    #[arg(long, value_name = "N")]
    pub silent_after: Option<u64>,
    /// Latch an axis fault at the Nth move.
    #[arg(long, value_name = "N")]
    pub fault_at_move: Option<u32>,
    /// With --tcp: let a client go after this many milliseconds without a
    /// request, so that the next one can connect.
    #[arg(long, value_name = "MS", default_value_t = crate::devices::emulate::IDLE_TIMEOUT.as_millis() as u64)]
    pub idle_timeout_ms: u64,
}

pub fn emulate_command(cmd: EmulateCommand) -> Result<()> {
    let EmulateCommand::Mirror(args) = cmd;
    let config = ControllerConfig::for_rig(&MirrorModel::default(), &MirrorDac::default())
        .map_err(Error::Usage)?;
    let faults = ControllerFaults {
        drop_every: args.drop_every,
        corrupt_every: args.corrupt_every,
        silent_after: args.silent_after,
        fault_at_move: args.fault_at_move,
    };
    let mut controller = Controller::new(config, faults);
    if args.idle_timeout_ms == 0 {
        return Err(Error::Usage("--idle-timeout-ms must be at least 1".into()));
    }
    let idle = std::time::Duration::from_millis(args.idle_timeout_ms);
    let stop = crate::cli::args::interrupt_on_signal();
    // The first line of stdout is the port, for scripts and tests to read.
    let announce = |port: &str| {
        println!("{port}");
        let _ = std::io::stdout().flush();
        eprintln!("mirror controller emulator on {port}; SIGINT or SIGTERM stops it");
    };
    let served = match &args.tcp {
        Some(addr) => serve_tcp(&mut controller, addr, idle, &stop, |a| {
            announce(&format!("tcp:{a}"))
        }),
        None => serve_pty(&mut controller, &stop, |p| announce(&format!("serial:{p}"))),
    };
    served.map_err(Error::Usage)?;
    eprintln!("served {} moves", controller.moves());
    Ok(())
}
