//! `saccade inspect FILE`: what an MCAP file holds, read front to back,
//! and for a saccade recording which replays it supports.

use crate::error::{Error, Result};
use crate::recording::load::Recording;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// The MCAP file, or a segmented recording's set (its first file, or
    /// the folder that holds it).
    pub file: PathBuf,
    /// Report the file alone, not the set of segments it begins.
    #[arg(long)]
    pub one: bool,
    /// Print one JSON object instead of the report.
    #[arg(long)]
    pub json: bool,
}

pub fn inspect_command(args: InspectArgs) -> Result<()> {
    let fail = |message: String| Error::Recording {
        path: args.file.clone(),
        message,
    };
    if !args.one {
        let files = crate::recording::segments::set_files(&args.file).map_err(fail)?;
        if files.len() > 1 || args.file.is_dir() {
            return super::set::inspect_set(&args.file, &files, args.json);
        }
    }
    let buf = crate::files::read(&args.file, crate::files::FileKind::Recording).map_err(fail)?;
    let mut inv = crate::recording::inspect(&buf).map_err(fail)?;
    // A saccade recording: which replays it supports, and the stages its
    // corrupt chunks held.
    let recording = inv
        .is_saccade_recording()
        .then(|| crate::recording::load::Recording::read_with(&buf, false))
        .and_then(Result::ok);
    if let Some(r) = &recording
        && r.corrupt.len() == inv.corrupt.len()
    {
        inv.corrupt = r.corrupt.clone();
    }
    let first = recording.as_ref().map_or(0, Recording::first_stage);
    let modes = recording.map(|r| {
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
        v["intact"] = serde_json::Value::Bool(!inv.is_corrupt() && !inv.damaged);
        if let Some(m) = &modes {
            v["replay"] = serde_json::to_value(m).expect("modes serialise");
        }
        println!("{v}");
    } else {
        print!("{}", inv.report(&args.file.display().to_string()));
        if let Some(m) = &modes {
            print!("{}", m.report());
            if inv.is_corrupt() {
                println!(
                    "  corrupt         every replay refuses it (exit 4): {}",
                    skip_hint(&inv, first)
                );
            }
        }
    }
    // A cut file is reported as such (a crash leaves one); a damaged or
    // corrupt one is an error once what survived is shown.
    if inv.is_corrupt() {
        let what = match inv.corrupt.len() {
            0 => "a section differs from its CRC".to_string(),
            1 if inv.corrupt[0].attachment.is_some() => "an attachment differs from its CRC".into(),
            1 => "1 chunk differs from its CRC".to_string(),
            n => format!("{n} chunks or attachments differ from their CRCs"),
        };
        return Err(Error::Corrupt {
            path: args.file.clone(),
            message: format!(
                "corrupt: {what} (listed above): the bytes changed after they were written; \
                 copy the file again from where it was recorded ({})",
                skip_hint(&inv, first)
            ),
        });
    }
    match &inv.stopped {
        Some(why) if inv.damaged => Err(fail(format!(
            "damaged: {why}; what comes before the damage is reported above"
        ))),
        _ => Ok(()),
    }
}

/// What `replay --skip-corrupt` can do with a corrupt file: replay the
/// stages before its first corrupt one.
fn skip_hint(inv: &crate::recording::inspect::Inventory, first: u32) -> String {
    match inv.corrupt.iter().filter_map(|c| c.stage).min() {
        Some(s) if s <= first => format!(
            "stage {first}, its first, is corrupt, and every stage is computed from it: no \
             stage can be replayed"
        ),
        Some(s) if s == first + 1 => {
            format!("`saccade replay --skip-corrupt` replays stage {first}, the one before it")
        }
        Some(s) => format!(
            "`saccade replay --skip-corrupt` replays stages {first} to {}, the ones before it",
            s - 1
        ),
        None if inv.is_saccade_recording() => {
            "`saccade replay --skip-corrupt` replays it all the same, unverified".into()
        }
        None => "it is not a saccade recording, so no replay reads it".into(),
    }
}
