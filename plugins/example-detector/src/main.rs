//! `saccade-example`: the `saccade` program with the contrast detector
//! plugin added. Try `saccade-example run --detector contrast`.

use saccade::models::ModelRegistry;
use saccade_example_detector::ContrastDetectorPlugin;
use std::process::ExitCode;

fn main() -> ExitCode {
    saccade::cli::main_with(ModelRegistry::with_plugins(ContrastDetectorPlugin))
}
