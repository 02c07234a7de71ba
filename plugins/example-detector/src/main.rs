//! `saccade-example`: the `saccade` program with the example plugins
//! added. Try `saccade-example run --detector contrast`.

use saccade::prelude::*;
use saccade_example_detector::{ContrastDetectorPlugin, EdgeMarginPlugin};
use std::process::ExitCode;

fn main() -> ExitCode {
    main_with_plugins(
        SearchPlugins::new()
            .with(ContrastDetectorPlugin)
            .with(EdgeMarginPlugin { margin_deg: 2.0 }),
    )
}
