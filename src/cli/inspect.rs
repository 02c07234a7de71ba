//! `saccade inspect FILE`: what an MCAP file holds, read front to back.

use crate::error::{Error, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Print one JSON object instead of the report.
    #[arg(long)]
    pub json: bool,
}

pub fn inspect_command(args: InspectArgs) -> Result<()> {
    let fail = |message: String| Error::Recording {
        path: args.file.clone(),
        message,
    };
    let buf = crate::files::read(&args.file, crate::files::FileKind::Recording).map_err(fail)?;
    let inv = crate::recording::inspect(&buf).map_err(fail)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&inv).expect("an inventory serialises")
        );
    } else {
        print!("{}", inv.report(&args.file.display().to_string()));
    }
    // A cut file is reported as such (a crash leaves one); a damaged one
    // is an error once what survived is shown.
    match &inv.stopped {
        Some(why) if inv.damaged => Err(fail(format!(
            "damaged: {why}; what comes before the damage is reported above"
        ))),
        _ => Ok(()),
    }
}
