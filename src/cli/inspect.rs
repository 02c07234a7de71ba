//! `saccade inspect FILE`: what an MCAP file holds, read front to back,
//! and for a saccade recording which replays it supports.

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
    // A saccade recording: which replays it supports.
    let modes = inv
        .is_saccade_recording()
        .then(|| crate::recording::load::Recording::read_with(&buf, false))
        .and_then(Result::ok)
        .map(|r| {
            let kept = inv
                .channels
                .iter()
                .filter(|c| c.topic == crate::recording::records::topic::SEARCH_IMAGE)
                .map(|c| c.messages as usize)
                .sum();
            crate::recording::modes::replay_modes(&r, kept)
        });
    if args.json {
        let mut v = serde_json::to_value(&inv).expect("an inventory serialises");
        if let Some(m) = &modes {
            v["replay"] = serde_json::to_value(m).expect("modes serialise");
        }
        println!("{v}");
    } else {
        print!("{}", inv.report(&args.file.display().to_string()));
        if let Some(m) = &modes {
            print!("{}", m.report());
        }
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
