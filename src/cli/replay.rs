//! `saccade replay`: re-runs a recording, checks it with `--verify`, and
//! dumps one stage's world with `--until STAGE --dump`.

use crate::error::{Error, Result};
use crate::recording::load::Recording;
use crate::recording::records::{Stamped, TargetRecord};
use crate::run::replay::{ReplayFrom, ReplayOptions, ReplayReport, replay};
use clap::Args;
use saccade_components::search::{Particle, Target};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// A recording made by `saccade run --record`.
    pub file: PathBuf,
    /// Where the replay computes again: `acquire` runs the detector and the
    /// segmenter on the recorded frames (re-rendered from the recorded
    /// scene where the file kept no pixels); `detect` stands the recorded
    /// detections and segmentations in for them, so everything above them
    /// (Refine, Reweight, Sample, Steer, the mirror commands) runs again
    /// with no model, no inference engine and no scene, fast and on any
    /// machine.
    #[arg(long, value_enum, default_value_t = ReplayFrom::Acquire)]
    pub from: ReplayFrom,
    /// Compare every decision with the recording, bit for bit. Exit codes:
    /// 0 every stage matches; 1 a search decision differs while what it
    /// was made from did not (a divergence: the search's code or
    /// configuration changed), or the replay asked the recording for what
    /// it does not hold; 2 the file cannot be read or used; 3 the
    /// recomputed detector or segmenter outputs differ from the recorded
    /// ones (drift: another processor, engine or thread count), with how
    /// far they moved and the first search decision that changed because
    /// of it; 4 the file's checksums say part of it changed after it was
    /// written (corrupt: no stage of it is called verified or drift).
    #[arg(long)]
    pub verify: bool,
    /// With --verify, treat the models' outputs as decisions: the first
    /// bit of a detection that differs is a divergence (exit 1), not drift.
    /// A replay --from detect is always exact.
    #[arg(long, requires = "verify")]
    pub exact: bool,
    /// Begin at this recorded stage: the stages before it are reached from
    /// the recorded detections and segmentations in milliseconds (no model
    /// run, no frame rendered), and only the stages from it on are printed
    /// and replayed as --from says.
    #[arg(long, value_name = "STAGE")]
    pub start: Option<u32>,
    /// Stop after this stage.
    #[arg(long, value_name = "STAGE")]
    pub until: Option<u32>,
    /// Print the world's particles and targets where the replay stops.
    #[arg(long)]
    pub dump: bool,
    /// Ignore the scene the recording holds: no scoring, no re-rendering of
    /// frames the recording did not keep.
    #[arg(long)]
    pub without_scene: bool,
    /// The detector to replay with, instead of the recorded one. A replay
    /// loads no model file a recording names: a run recorded with
    /// `onnx:model=FILE` replays only with `--detector onnx:model=PATH`.
    #[arg(long, value_name = "NAME[:ARGS]")]
    pub detector: Option<String>,
    /// The segmenter to replay with, instead of the recorded one (as
    /// `--detector`).
    #[arg(long, value_name = "NAME[:ARGS]")]
    pub segmenter: Option<String>,
    /// Where ONNX Runtime is, for a run recorded with an ONNX model.
    #[arg(long, value_name = "PATH")]
    pub onnxruntime: Option<PathBuf>,
    /// A what-if: re-run the search with this search parameter changed
    /// (a field of the recorded configuration: `stage_size=30`,
    /// `method=rpm`, `r=40`, `sigma_t=0.05`, `min_score=0.3`,
    /// `priors.road=0.5`, …; repeat for more) and print, stage by stage, how
    /// it differs from the recording. Frames the recording lacks are
    /// rendered from its scene; without one the what-if stops at the first
    /// and says so.
    #[arg(long = "set", value_name = "KEY=VALUE", conflicts_with_all = ["verify", "start", "dump"])]
    pub sets: Vec<String>,
    /// With --set: write the what-if as a recording of its own.
    #[arg(long, value_name = "OUT.mcap", requires = "sets")]
    pub record: Option<PathBuf>,
    /// Serve the replay live to Foxglove (ws://ADDR), on the same channels
    /// as the recording, at the pace --pace says; ADDR as for `run --live`
    /// (default 127.0.0.1:8765).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, conflicts_with = "sets",
          default_missing_value = crate::live::DEFAULT_ADDR, value_parser = crate::live::parse_addr)]
    pub live: Option<std::net::SocketAddr>,
    /// Which search frames the live view gets: hits, every:N, all or none.
    #[arg(long, default_value = "hits", value_parser = crate::live::LiveImages::parse,
          requires = "live", value_name = "MODE")]
    pub live_images: crate::live::LiveImages,
    /// How many viewers the live view serves at once (1 to 64); more are
    /// turned away until one leaves. Connections still in their handshake
    /// do not take a viewer's place.
    #[arg(long, default_value_t = crate::live::MAX_CLIENTS, value_parser = crate::live::parse_viewers,
          requires = "live", value_name = "N")]
    pub live_viewers: usize,
    /// How fast a served replay goes against rig time: 1x (as the rig
    /// ran; the default with --live), Nx (N times as fast, e.g. 0.25x or
    /// 4x) or max (as fast as it computes).
    #[arg(long, value_parser = parse_pace, requires = "live", value_name = "PACE")]
    pub pace: Option<Pace>,
    /// Replay a corrupt recording (one whose checksums say its bytes
    /// changed after they were written; exit 4 without this flag) up to
    /// its first corrupt stage, saying which stages are skipped: every
    /// stage is computed from the ones before it, so none after a lost one
    /// can be replayed. With --from detect, chunks of images alone are
    /// gone past (that replay reads no image). With --verify it still
    /// exits 4, having verified the stages before the corruption.
    #[arg(long)]
    pub skip_corrupt: bool,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// No progress lines on stderr.
    #[arg(long)]
    pub quiet: bool,
}

pub fn replay_command(args: ReplayArgs, plugins: crate::schedule::SearchPlugins) -> Result<()> {
    let fail = |message: String| Error::Recording {
        path: args.file.clone(),
        message,
    };
    let bytes = crate::files::read(&args.file, crate::files::FileKind::Recording).map_err(fail)?;
    let pixels = args.from != ReplayFrom::Detect;
    let recording = Arc::new(Recording::read_with(&bytes, pixels).map_err(fail)?);
    drop(bytes);
    if !args.quiet && !recording.complete {
        eprintln!(
            "note: the file is incomplete ({}); replaying the {} complete stages it holds",
            recording
                .stopped
                .as_deref()
                .unwrap_or("no summary or footer"),
            recording.complete_stages()
        );
    }
    let skipped = corrupt_stages(&args, &recording)?;
    let options = ReplayOptions {
        from: args.from,
        verify: args.verify,
        start: args.start,
        exact: args.exact,
        until: match (args.until, &skipped) {
            (u, None) => u,
            (u, Some(s)) => Some(u.map_or(s.before, |u| u.min(s.before))),
        },
        without_scene: args.without_scene,
        onnxruntime: args.onnxruntime.clone(),
        plugins,
        detector: args.detector.clone(),
        segmenter: args.segmenter.clone(),
        live: Default::default(),
    };
    if !args.sets.is_empty() {
        return what_if_command(&args, recording, &options);
    }
    let mut options = options;
    if let Some(addr) = args.live {
        options.live = serve(
            addr,
            &recording,
            args.live_images,
            args.live_viewers,
            args.quiet,
        )?;
    }
    let quiet = args.quiet;
    // --pace needs --live; a served replay goes at the rig's pace unless told.
    let pace = match args.live {
        Some(_) => args.pace.unwrap_or(Pace::Times(1.0)),
        None => Pace::Max,
    };
    let begun = std::time::Instant::now();
    let recording_corrupt = recording.is_corrupt();
    let corruption = recording.describe_corruption();
    let damage = recording
        .damaged
        .then(|| recording.stopped.clone().unwrap_or_default());
    let (mut report, mut search) = replay(recording, &options, |row| {
        if !quiet {
            crate::cli::args::print_stage(row);
        }
        pace.wait(begun, row.rig_time_s);
    })
    .map_err(fail)?;
    // Stages of a corrupt file that match are not called verified (the
    // error line says what matched).
    report.verified &= !recording_corrupt;
    if args.dump {
        print_dump(&mut search, args.json, &report);
    } else if args.json {
        println!(
            "{}",
            serde_json::to_string(&report).expect("a report serialises")
        );
    } else {
        print_summary(&report);
    }
    // A corrupt file's changed bytes may be what any difference comes
    // from: it is never called drift or a divergence, nor verified.
    let differed =
        report.difference.is_some() || report.diverged.is_some() || report.drift.is_some();
    if recording_corrupt && (args.verify || differed) {
        return Err(corrupt_outcome(
            &args.file,
            &report,
            &corruption,
            skipped.is_some(),
        ));
    }
    let failed = |message: String| Error::Replay {
        path: args.file.clone(),
        message,
    };
    if let Some(d) = report.difference {
        return Err(failed(format!("verification failed at {d}")));
    }
    if let Some(drift) = &report.drift {
        return Err(Error::Drift {
            path: args.file.clone(),
            message: format!(
                "detector drift: {} (replay --from detect verifies the search on its own)",
                drift.describe()
            ),
        });
    }
    if let Some(d) = report.diverged {
        return Err(failed(format!("the replay left the recording: {d}")));
    }
    if let Some(why) = damage {
        return Err(fail(format!(
            "damaged: {why}; the {} complete stages before the damage replayed",
            report.stages
        )));
    }
    Ok(())
}

/// How a replay of a corrupt file (`--skip-corrupt`) ends: exit 4, saying
/// what matched and what differed, and that neither tells anything of
/// the models or the search. `placed`: the corruption lies in stages,
/// and the replay stopped before the first of them.
fn corrupt_outcome(
    path: &std::path::Path,
    report: &crate::run::replay::ReplayReport,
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
struct Skipped {
    before: u32,
}

/// Refuses a corrupt recording unless `--skip-corrupt`, and then says
/// which stages the replay skips; none where the file is not corrupt or
/// no corrupt chunk can be placed in a stage.
fn corrupt_stages(args: &ReplayArgs, recording: &Recording) -> Result<Option<Skipped>> {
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
    if first == 0 {
        return Err(corrupt(format!(
            "corrupt: {what}: stage 0 is corrupt, and every stage is computed from it: \
             nothing can be replayed"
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
            "note: the file is corrupt ({what}); replaying stages 0 to {}, skipping stages \
             {first} to {last} (each stage is computed from the ones before it)",
            first - 1
        );
    }
    Ok(Some(Skipped { before: first - 1 }))
}

/// How fast a served replay goes (`--pace`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// This many rig seconds a wall second.
    Times(f64),
    /// As fast as it computes.
    Max,
}

impl Pace {
    /// Waits until `rig_s` of rig time is due, counted from `begun`.
    fn wait(self, begun: std::time::Instant, rig_s: f64) {
        if let Pace::Times(k) = self {
            let due = std::time::Duration::from_secs_f64((rig_s / k).clamp(0.0, 1e6));
            if let Some(left) = due.checked_sub(begun.elapsed()) {
                std::thread::sleep(left);
            }
        }
    }
}

/// Reads `--pace`: `max`, or `Nx` with 0.01 ≤ N ≤ 1000.
fn parse_pace(s: &str) -> std::result::Result<Pace, String> {
    if s == "max" {
        return Ok(Pace::Max);
    }
    s.strip_suffix('x')
        .and_then(|n| n.parse::<f64>().ok())
        .filter(|n| (0.01..=1000.0).contains(n))
        .map(Pace::Times)
        .ok_or_else(|| {
            format!("--pace {s:?}: give 1x, Nx (N from 0.01 to 1000, e.g. 0.25x or 4x) or max")
        })
}

/// Starts the live view of a replay, its `serverInfo` naming the file's
/// run.
fn serve(
    addr: std::net::SocketAddr,
    recording: &Recording,
    images: crate::live::LiveImages,
    viewers: usize,
    quiet: bool,
) -> Result<crate::run::replay::LiveSlot> {
    let run = &recording.run;
    let mut metadata = crate::cli::run::live_metadata(&run.config, &run.detector, &run.segmenter);
    metadata.push(("replay".into(), "true".into()));
    let view = crate::cli::run::start_live(addr, &metadata, images, viewers, quiet)?;
    Ok(crate::run::replay::LiveSlot::of(view))
}

/// `--set`: the what-if, its table (or JSON), and where it stopped.
fn what_if_command(
    args: &ReplayArgs,
    recording: Arc<Recording>,
    options: &ReplayOptions,
) -> Result<()> {
    use crate::run::whatif;
    whatif::check_from(args.from).map_err(Error::Usage)?;
    let out = args.record.clone().unwrap_or_else(whatif::scratch_path);
    let result = whatif::what_if(recording, options, &args.sets, &out);
    if args.record.is_none() {
        std::fs::remove_file(&out).ok();
    }
    let w = result.map_err(|e| match e {
        whatif::WhatIfError::Input(message) => Error::Recording {
            path: args.file.clone(),
            message,
        },
        whatif::WhatIfError::Output(message) => Error::Write { path: out, message },
    })?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&w).expect("a what-if serialises")
        );
    } else {
        print!("{}", w.report());
    }
    match &w.stopped {
        Some(why) => Err(Error::Replay {
            path: args.file.clone(),
            message: format!(
                "the what-if stopped in stage {}, where the changed search asked for what the \
                 recording does not hold and no scene can render: {why}",
                w.stages
                    .iter()
                    .rfind(|d| d.targets[1].is_some())
                    .map_or(0, |d| d.stage)
            ),
        }),
        None => Ok(()),
    }
}

fn print_summary(r: &ReplayReport) {
    println!(
        "method      {} (search seed {}, recorded by saccade {}), replayed from {}",
        r.method,
        r.seed,
        r.recorded_version,
        match r.from {
            ReplayFrom::Acquire => "the frames (the models run again)",
            ReplayFrom::Detect => "the recorded detections and segmentations",
        }
    );
    println!(
        "replayed    {} of {} recorded stages, {} gazes, {} output targets",
        r.stages, r.recorded_stages, r.gazes, r.targets_output
    );
    if r.start > 0 {
        println!(
            "started     at stage {}: stages 0 to {} from the recorded detections and \
             segmentations",
            r.start,
            r.start - 1
        );
    }
    if let Some(recall) = r.recall {
        println!("recall      {recall:.3}");
    }
    if r.host_time == saccade_components::HostTimeMode::Measured {
        println!(
            "host time   measured on the recording host (not deterministic): charged as recorded"
        );
    }
    println!(
        "speed       {:.3} s of rig time in {:.3} s (×{:.1})",
        r.rig_time_s, r.compute_time_s, r.speedup
    );
    if r.verified {
        println!(
            "verified    {} stages match the recording bit for bit",
            r.verified_stages
        );
    }
    if r.drift.is_some() && r.difference.is_none() {
        println!(
            "search      {} stages of decisions match the recording, given the recorded \
             models' outputs",
            r.verified_stages
        );
        println!("drift       the models' outputs differ from the recorded ones (below)");
    }
    if let Some(e) = &r.ended {
        println!("stopped     {e}");
    }
    if let Some(l) = &r.live {
        crate::cli::run::print_live(l);
    }
}

/// The world's particles (last stage, draw order) and targets (id order).
fn print_dump(search: &mut crate::run::Search, json: bool, r: &ReplayReport) {
    let stage = r.stages.saturating_sub(1);
    let particles: Vec<Particle> = search.particles();
    let targets: Vec<Target> = search.targets();
    if json {
        let dump = serde_json::json!({
            "stage": stage,
            "particles": particles.iter().map(|p| serde_json::json!({
                "index": p.index,
                "gaze": p.gaze.to_array(),
                "weight": p.weight,
                "sigma": p.sigma.to_array(),
                "origin": p.origin,
            })).collect::<Vec<_>>(),
            "targets": Stamped { stage, items: targets.iter().map(TargetRecord::of).collect() },
        });
        println!("{dump}");
        return;
    }
    println!(
        "stage {stage}: {} particles, {} targets",
        particles.len(),
        targets.len()
    );
    println!("particle  gaze h°     gaze v°      weight        σ h°    σ v°  origin");
    for p in &particles {
        println!(
            "{:8}  {:9.4}  {:9.4}  {:10.4e}  {:7.4} {:7.4}  {:?}",
            p.index, p.gaze.x, p.gaze.y, p.weight, p.sigma.x, p.sigma.y, p.origin
        );
    }
    println!("target  min h°     min v°     max h°     max v°     conf    seen");
    for t in &targets {
        println!(
            "{:6}  {:9.4}  {:9.4}  {:9.4}  {:9.4}  {:6.3}  {}×",
            t.id,
            t.bbox.min.x,
            t.bbox.min.y,
            t.bbox.max.x,
            t.bbox.max.y,
            t.confidence,
            t.observations
        );
    }
}
