//! `replay` and `inspect` of a segmented recording's whole set
//! (`docs/recording.md#segments`): the segments in order, one in memory at
//! a time. Each replays from its own keyframe; with `--verify`, each
//! keyframe must also be the state the replay of the segment before it
//! ended in, so the set is verified as one run, whatever its length.

use super::replay::{InSet, ReplayArgs, replay_file};
use crate::error::{Error, Result};
use crate::recording::load::Recording;
use std::path::{Path, PathBuf};

/// `saccade replay`: a file alone, or a set a segment at a time (a
/// what-if against its first file).
pub fn replay_command(args: ReplayArgs, plugins: crate::schedule::SearchPlugins) -> Result<()> {
    let files =
        crate::recording::segments::set_files(&args.file).map_err(|message| Error::Recording {
            path: args.file.clone(),
            message,
        })?;
    match files.as_slice() {
        // A what-if runs the search again from stage 0: against the
        // first segment's stages.
        [first, ..] if !args.sets.is_empty() => {
            let args = ReplayArgs {
                file: first.clone(),
                ..args
            };
            replay_file(&args, plugins, None).map(|_| ())
        }
        [one] => {
            let args = ReplayArgs {
                file: one.clone(),
                ..args
            };
            replay_file(&args, plugins, None).map(|_| ())
        }
        _ => replay_set(&args, &files, plugins),
    }
}

/// Replays the set's segments in order as `args` say.
pub fn replay_set(
    args: &ReplayArgs,
    files: &[PathBuf],
    plugins: crate::schedule::SearchPlugins,
) -> Result<()> {
    let one_only = [
        (args.dump, "--dump"),
        (args.start.is_some(), "--start"),
        (args.until.is_some(), "--until"),
        (args.live.is_some(), "--live"),
    ];
    if let Some((_, flag)) = one_only.iter().find(|(given, _)| *given) {
        return Err(Error::Usage(format!(
            "{} is a set of {} segments, and {flag} replays one: name the segment's file (e.g. {})",
            args.file.display(),
            files.len(),
            files[files.len() / 2].display()
        )));
    }
    let mut previous = None;
    for (index, file) in files.iter().enumerate() {
        if !args.quiet {
            eprintln!("segment {index} of {}: {}", files.len(), file.display());
        }
        let one = ReplayArgs {
            file: file.clone(),
            ..args.clone()
        };
        let place = InSet {
            index: index as u32,
            previous: previous.take(),
        };
        previous = replay_file(&one, plugins.clone(), Some(place))?;
    }
    if !args.json {
        let checked = match args.verify {
            true => ", and each keyframe is the state the segment before it ended in",
            false => "",
        };
        println!(
            "set         {} segments replayed, {} to {}{checked}",
            files.len(),
            files[0].display(),
            files[files.len() - 1].display()
        );
    }
    Ok(())
}

/// One segment as `inspect` of a set reports it.
#[derive(serde::Serialize)]
struct SegmentRow {
    file: String,
    index: u32,
    bytes: u64,
    state: &'static str,
    stages: String,
    first_stage: u32,
    complete_stages: u32,
    log_time_s: [f64; 2],
}

/// What `inspect` says of each segment of a set, and of the set.
pub fn inspect_set(path: &Path, files: &[PathBuf], json: bool) -> Result<()> {
    let mut rows = Vec::new();
    let mut worst: Option<Error> = None;
    let (mut bytes, mut stages) = (0u64, 0u64);
    let mut next_stage = 0;
    for (index, file) in files.iter().enumerate() {
        let fail = |message: String| Error::Recording {
            path: file.clone(),
            message,
        };
        let buf = crate::files::read(file, crate::files::FileKind::Recording).map_err(fail)?;
        let inv = crate::recording::inspect(&buf).map_err(fail)?;
        let recording = Recording::read_with(&buf, false).map_err(fail)?;
        drop(buf);
        let place = recording.segment.as_ref().map_or(0, |s| s.index);
        let state = if inv.is_corrupt() {
            "corrupt"
        } else if inv.damaged {
            "damaged"
        } else if inv.complete {
            "complete"
        } else {
            "cut"
        };
        let first = recording.first_stage();
        let problem = if place != index as u32 {
            Some(fail(format!(
                "it is segment {place} of its set, where segment {index} was expected"
            )))
        } else if first != next_stage {
            Some(fail(format!(
                "it starts at stage {first}, and the segment before it ends before stage \
                 {next_stage}: stages are missing between them"
            )))
        } else if inv.is_corrupt() {
            Some(Error::Corrupt {
                path: file.clone(),
                message: format!("corrupt: {}", recording.describe_corruption()),
            })
        } else if inv.damaged {
            Some(fail(format!(
                "damaged: {}",
                inv.stopped.clone().unwrap_or_default()
            )))
        } else {
            None
        };
        if let Some(p) = problem
            && worst.as_ref().is_none_or(|w| w.exit_code() < p.exit_code())
        {
            worst = Some(p);
        }
        bytes += inv.bytes;
        stages += recording.complete_stages() as u64;
        next_stage = first + recording.complete_stages();
        let (from, to) = inv.log_time_ns.unwrap_or((0, 0));
        rows.push(SegmentRow {
            file: file.display().to_string(),
            index: place,
            bytes: inv.bytes,
            state,
            stages: recording.describe_stages(),
            first_stage: recording.first_stage(),
            complete_stages: recording.complete_stages(),
            log_time_s: [from as f64 * 1e-9, to as f64 * 1e-9],
        });
    }
    if json {
        let v = serde_json::json!({
            "set": path.display().to_string(),
            "segments": rows,
            "bytes": bytes,
            "complete_stages": stages,
        });
        println!("{v}");
    } else {
        println!(
            "set         {}: {} segments, {bytes} bytes",
            path.display(),
            files.len()
        );
        for r in &rows {
            println!(
                "  {:>4}  {}: {} bytes, {}, {}, rig time {:.3} s – {:.3} s",
                r.index, r.file, r.bytes, r.state, r.stages, r.log_time_s[0], r.log_time_s[1],
            );
        }
        println!(
            "replay      the set, a segment at a time (`saccade replay {}`), or one segment by its \
             file; `saccade inspect --one FILE` reports a file alone",
            path.display()
        );
    }
    worst.map_or(Ok(()), Err)
}
