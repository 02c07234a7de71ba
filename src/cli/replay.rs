//! `saccade replay`: re-runs a recording, checks it with `--verify`, and
//! dumps one stage's world with `--until STAGE --dump`.

use super::corrupt::{corrupt_outcome, corrupt_stages};
use super::replay_args::Pace;
pub use super::replay_args::ReplayArgs;
use crate::error::{Error, Result};
use crate::recording::keyframe::Keyframe;
use crate::recording::load::Recording;
use crate::recording::records::{Stamped, TargetRecord};
use crate::run::replay::{ReplayFrom, ReplayOptions, ReplayReport, replay};
use saccade_components::search::{Particle, Target};
use std::sync::Arc;

/// Where a segment stands in the set being replayed: its place, and the
/// state the replay of the segment before it ended in, which its keyframe
/// must be.
pub struct InSet {
    pub index: u32,
    pub previous: Option<crate::recording::keyframe::Keyframe>,
}

/// Replays one file as `args` say; in a set, checks its place first and
/// gives the state its replay ended in.
pub fn replay_file(
    args: &ReplayArgs,
    plugins: crate::schedule::SearchPlugins,
    set: Option<InSet>,
) -> Result<Option<crate::recording::keyframe::Keyframe>> {
    let fail = |message: String| Error::Recording {
        path: args.file.clone(),
        message,
    };
    let bytes = crate::files::read(&args.file, crate::files::FileKind::Recording).map_err(fail)?;
    let pixels = args.from != ReplayFrom::Detect;
    let recording = Arc::new(Recording::read_with(&bytes, pixels).map_err(fail)?);
    drop(bytes);
    let in_set = set.is_some();
    if let Some(place) = set {
        check_place(args, &recording, place)?;
        if recording.complete_stages() == 0 {
            // Cut before its first stage was written (a crash as it began).
            eprintln!(
                "note: {} holds no complete stage{}; the set goes on past it",
                args.file.display(),
                recording.cut_note()
            );
            return Ok(None);
        }
    }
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
    let skipped = corrupt_stages(args, &recording)?;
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
        if recording.first_stage() > 0 {
            return Err(Error::Usage(format!(
                "{}: a what-if runs the search again from stage 0, and this segment starts at \
                 stage {}: name the set's first file (the one without a number)",
                args.file.display(),
                recording.first_stage()
            )));
        }
        return what_if_command(args, recording, &options).map(|_| None);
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
    Ok(in_set.then(|| end_state(&mut search)))
}

/// Refuses a segment out of its place: another index than its place in
/// the set, or (with `--verify`) a keyframe other than the state the
/// segment before it ended in.
pub fn check_place(args: &ReplayArgs, recording: &Recording, place: InSet) -> Result<()> {
    let index = recording.segment.as_ref().map_or(0, |s| s.index);
    if index != place.index {
        return Err(Error::Recording {
            path: args.file.clone(),
            message: format!(
                "it is segment {index} of its set, where segment {} was expected: a segment is \
                 missing or renamed",
                place.index
            ),
        });
    }
    let segment = recording.segment.as_ref();
    let kept = segment.and_then(|s| s.keyframe.as_deref());
    let (Some(ended), Some(segment), Some(kept), true) =
        (&place.previous, segment, kept, args.verify)
    else {
        return Ok(());
    };
    let recorded = serde_json::to_value(kept).expect("a keyframe serialises");
    let replayed = serde_json::to_value(ended).expect("a keyframe serialises");
    match crate::recording::verify::first_difference(&recorded, &replayed, String::new()) {
        None => Ok(()),
        Some((field, a, b)) => Err(Error::Replay {
            path: args.file.clone(),
            message: format!(
                "verification failed at its keyframe (stage {}): it is not the state the replay \
                 of the segment before it ended in: field `{field}`: recorded {}, replayed {}",
                segment.first_stage,
                saccade_components::limits::echo(&a),
                saccade_components::limits::echo(&b)
            ),
        }),
    }
}

/// The state a replay ended in, as the next segment's keyframe holds it.
pub fn end_state(search: &mut crate::run::Search) -> Keyframe {
    let world = search.app.world_mut();
    let now = world.resource::<saccade_components::RigClock>().now();
    let ready = world
        .get_resource::<crate::source::rig::Rig>()
        .map_or(now, |rig| rig.camera.ready_at());
    Keyframe::take(world, ready)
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
    if r.first_stage > 0 {
        println!(
            "segment     starts at stage {} from its keyframe",
            r.first_stage
        );
    }
    if r.start > r.first_stage {
        println!(
            "started     at stage {}: stages {} to {} from the recorded detections and \
             segmentations",
            r.start,
            r.first_stage,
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
