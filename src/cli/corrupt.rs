//! A corrupt recording's replay (`docs/recording.md#checksums`): refused
//! with exit 4 unless `--skip-corrupt`, which replays the stages before the
//! first corrupt one and says which it skips; whatever it finds is reported
//! with the corruption, never as drift or a divergence.

use super::replay_args::ReplayArgs;
use crate::error::{Error, Result};
use crate::recording::load::Recording;
use crate::run::replay::{ReplayFrom, ReplayReport};
use std::path::Path;

/// How a replay of a corrupt file (`--skip-corrupt`) ends: exit 4, saying
/// what matched and what differed, and that neither tells anything of
/// the models or the search. `placed`: the corruption lies in stages,
/// and the replay stopped before the first of them.
pub fn corrupt_outcome(
    path: &Path,
    report: &ReplayReport,
    corruption: &str,
    placed: bool,
) -> Error {
    let n = report.verified_stages;
    let stages = if n == 1 { "stage" } else { "stages" };
    let mut message = match placed {
        true => format!(
            "corrupt: {corruption}; the {n} {stages} before it verified, and no stage from it on \
             is verified"
        ),
        false => {
            format!("corrupt: {corruption}; {n} {stages} matched, and the file is not verified")
        }
    };
    let differed = report
        .difference
        .as_ref()
        .map(ToString::to_string)
        .or_else(|| report.diverged.as_ref().map(ToString::to_string))
        .or_else(|| report.drift.as_ref().map(|d| d.describe()));
    if let Some(d) = differed {
        message += &format!(
            "; the replay differed from it ({d}), which the changed bytes may explain: it is \
             neither drift nor a divergence"
        );
    }
    Error::Corrupt {
        path: path.to_path_buf(),
        message,
    }
}

/// Where a corrupt recording's replay stops: before `before + 1`, the
/// first corrupt stage.
pub struct Skipped {
    pub before: u32,
}

/// Refuses a corrupt recording unless `--skip-corrupt`, and then says
/// which stages the replay skips; none where the file is not corrupt or
/// no corrupt chunk can be placed in a stage.
pub fn corrupt_stages(args: &ReplayArgs, recording: &Recording) -> Result<Option<Skipped>> {
    if !recording.is_corrupt() {
        return Ok(None);
    }
    let corrupt = |message: String| Error::Corrupt {
        path: args.file.clone(),
        message,
    };
    let what = recording.describe_corruption();
    // From the recorded detections, a chunk of images alone is not read.
    let images = args.from == ReplayFrom::Acquire;
    let first = recording.first_corrupt_stage(images);
    if !args.skip_corrupt {
        let verb = if args.verify { "verified" } else { "replayed" };
        let hint = match first {
            Some(0) => "no stage comes before it".to_string(),
            Some(1) => "--skip-corrupt replays stage 0, the one before it".to_string(),
            Some(s) => format!("--skip-corrupt replays the {s} stages before it"),
            None if args.verify => {
                "--skip-corrupt replays it all the same, and still exits 4".to_string()
            }
            None => "--skip-corrupt replays it all the same".to_string(),
        };
        return Err(corrupt(format!(
            "corrupt: {what}: its bytes changed after they were written, so it is not {verb} \
             (copy it again from where it was recorded; {hint})"
        )));
    }
    let Some(first) = first else {
        if !args.quiet {
            let why = match !images && recording.corrupt.iter().any(|c| c.images_only) {
                true => {
                    ": a replay from the recorded detections reads none of its corrupt chunks, \
                         which hold images alone"
                }
                false => "",
            };
            eprintln!("note: the file is corrupt ({what}); replaying every stage{why}");
        }
        return Ok(None);
    };
    if let Some(start) = args.start.filter(|&s| s >= first) {
        return Err(corrupt(format!(
            "corrupt: {what}: --start {start} is at or past the first corrupt stage, {first}, \
             and every stage is computed from the ones before it"
        )));
    }
    let begins = recording.first_stage();
    if first <= begins {
        return Err(corrupt(format!(
            "corrupt: {what}: stage {begins}, its first, is corrupt, and every stage is \
             computed from it: nothing can be replayed"
        )));
    }
    if !args.quiet {
        let last = recording
            .stages
            .keys()
            .copied()
            .chain(recording.corrupt.iter().filter_map(|c| c.stage))
            .max()
            .unwrap_or(first);
        eprintln!(
            "note: the file is corrupt ({what}); replaying stages {begins} to {}, skipping \
             stages {first} to {last} (each stage is computed from the ones before it)",
            first - 1
        );
    }
    Ok(Some(Skipped { before: first - 1 }))
}
