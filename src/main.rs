//! The `saccade` command.

use saccade::registry::ModelRegistry;
use std::process::ExitCode;

fn main() -> ExitCode {
    saccade::cli::main_with(ModelRegistry::default())
}
