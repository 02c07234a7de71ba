//! The `saccade` command.

use clap::Parser;
use saccade::cli::{Cli, run};
use std::process::ExitCode;

fn main() -> ExitCode {
    saccade::keep_freed_memory();
    saccade::die_quietly_on_closed_pipe();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
