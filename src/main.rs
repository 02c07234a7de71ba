//! The `saccade` command.

use saccade::models::ModelRegistry;
use std::process::ExitCode;

fn main() -> ExitCode {
    saccade::cli::main_with(ModelRegistry::default())
}
