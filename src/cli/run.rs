//! `saccade run`: a headless search on the simulated rig, scored against
//! ground truth, with progress per stage, a summary, `--json` and
//! `--snapshot`.

use super::args::{SceneSource, interrupt_on_signal, parse_method, print_stage};
use crate::devices::rig_file::{CameraEntry, RigFile};
use crate::error::{Error, Result};
use crate::picture::{paint_map, snapshot, write_png};
use crate::recording::ImageMode;
use crate::run::{RunReport, RunSetup, run_search};
use crate::source::rig::History;
use clap::Args;
use saccade_components::search::{FirstMap, Method, PpmGrid, Priors, Region, SearchConfig};
use saccade_components::{CameraTiming, HostTime, HostTimeMode, RigTime};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub source: SceneSource,
    /// Search method: ppm-ps, ppm, rpm, mpf or raster.
    #[arg(long, default_value = "ppm-ps", value_parser = parse_method)]
    pub method: Method,
    /// Gazes to spend (stage 0 included).
    #[arg(long, default_value_t = 400, value_name = "N")]
    pub budget: u32,
    /// Seed of the search's random draws.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub seed: u64,
    /// Detector, by registered name: learned (the shipped learned detector,
    /// on the built-in engine; learned:backend=ort on ONNX Runtime),
    /// builtin (the pixel rule), onnx:model=FILE.onnx,… (a model of your
    /// own, on ONNX Runtime), or a plugin's.
    #[arg(long, default_value = crate::models::DEFAULT_DETECTOR, value_name = "NAME[:ARGS]")]
    pub detector: String,
    /// Where ONNX Runtime is (libonnxruntime.so, or the folder of the
    /// `onnxruntime` wheel); else $SACCADE_ONNXRUNTIME, else the wheel
    /// python3 imports.
    #[arg(long, value_name = "PATH")]
    pub onnxruntime: Option<PathBuf>,
    /// Panorama segmenter, by registered name: learned (the built-in label
    /// map with the shipped panorama model's objects, on the built-in
    /// engine; learned:backend=ort on ONNX Runtime), builtin (the pixel
    /// rule), onnx:model=FILE.onnx,labels=… (a model of your own), or a
    /// plugin's.
    #[arg(long, default_value = crate::models::DEFAULT_SEGMENTER, value_name = "NAME[:ARGS]")]
    pub segmenter: String,
    /// P(T|S) per label as a TOML table (`road = 0.85`, …).
    #[arg(long, value_name = "FILE.toml")]
    pub priors: Option<PathBuf>,
    /// Print one JSON object with the results on stdout.
    #[arg(long)]
    pub json: bool,
    /// Draw the panorama with regions, PPM heat, particles and targets.
    #[arg(long, value_name = "OUT.png")]
    pub snapshot: Option<PathBuf>,
    /// No progress lines on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Record the run to an MCAP file (viewable in Foxglove).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Which search frames the recording keeps [default: all; with
    /// --continuous, none, so that a day fits a disk: docs/recording.md].
    #[arg(long, value_enum, requires = "record")]
    pub record_images: Option<ImageMode>,
    /// Close the recording's file at this size and go on in the next
    /// segment, numbered beside it (e.g. 512MiB, 2GB; 0: no limit).
    #[arg(long, value_name = "SIZE", default_value = "512MiB",
          value_parser = crate::recording::segments::parse_size, requires = "record")]
    pub max_segment_size: u64,
    /// Close the recording's file after this much rig time and go on in
    /// the next segment (seconds; 0: no limit).
    #[arg(long, value_name = "SECONDS", default_value_t = crate::recording::segments::DEFAULT_SEGMENT_S,
          requires = "record")]
    pub max_segment_duration: u64,
    /// Serve the run live to Foxglove (Open connection → Foxglove
    /// WebSocket, ws://ADDR) on the same channels as --record, at rig time.
    /// ADDR defaults to 127.0.0.1:8765; naming another interface (e.g.
    /// 0.0.0.0:8765) makes the view reachable from the network.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = crate::live::DEFAULT_ADDR, value_parser = crate::live::parse_addr)]
    pub live: Option<std::net::SocketAddr>,
    /// Which search frames the live view gets: hits (those with a
    /// detection), every:N, all or none. The recording keeps what
    /// --record-images says.
    #[arg(long, default_value = "hits", value_parser = crate::live::LiveImages::parse,
          requires = "live", value_name = "MODE")]
    pub live_images: crate::live::LiveImages,
    /// How many viewers the live view serves at once (1 to 64); more are
    /// turned away until one leaves. Connections still in their handshake
    /// do not take a viewer's place.
    #[arg(long, default_value_t = crate::live::MAX_CLIENTS, value_parser = crate::live::parse_viewers,
          requires = "live", value_name = "N")]
    pub live_viewers: usize,
    /// Drive a mirror controller instead of the simulated mirror:
    /// `serial:/dev/ttyUSB0[@921600]` or `tcp:HOST:PORT` (what
    /// `saccade emulate mirror` prints). The cameras stay simulated.
    #[arg(long, value_name = "PORT")]
    pub mirror: Option<String>,
    /// A GenICam search camera (name, serial number or IP address) instead
    /// of the simulated one: 264×224 Mono8 cropped to 224×224, software
    /// triggered. Needs a build with `--features aravis`.
    #[arg(long, value_name = "ID")]
    pub search_camera: Option<String>,
    /// A GenICam wide camera (1440×1200 Mono8) instead of the simulated one.
    #[arg(long, value_name = "ID")]
    pub wide_camera: Option<String>,
    /// Run on the devices and calibration of a rig file (`saccade rig
    /// default` prints one); `--mirror` and the camera flags override it.
    #[arg(long, value_name = "rig.toml")]
    pub rig: Option<PathBuf>,
    /// Run until SIGINT or SIGTERM instead of to a budget: the search
    /// keeps re-mapping the panorama every rig second, exploring, and
    /// coming back to the targets it found.
    #[arg(long, conflicts_with = "budget")]
    pub continuous: bool,
    /// How the rig clock charges the host's own work: model (the cost
    /// model's figures for these models, or the rig file's [host_time];
    /// the same decisions on any host), measured (the wall time this host
    /// takes; not deterministic, and the recording says so) or none (a
    /// free host: only the mirror and the cameras take time).
    #[arg(long, default_value = "model", value_parser = parse_host_time, value_name = "MODE")]
    pub host_time: HostTimeMode,
    /// Travel-aware search (ppm-ps): put gazes on a stage's long mirror
    /// hops, where the posterior's unseen mass is on the way, so the rig
    /// spends its time exposing rather than slewing (docs/timing.md).
    #[arg(long)]
    pub travel_aware: bool,
    /// What the search starts from while its first map is made: wait (the
    /// whole map, panorama objects included) or regions (the label map's
    /// regions as soon as they are made, the objects when the segmenter is
    /// done: the first gaze 240 ms sooner with the default pair, a little
    /// recall at a budget of gazes lost; docs/timing.md, "The first map").
    /// For ppm-ps and ppm, the methods with panorama objects.
    #[arg(long, default_value = "wait", value_parser = parse_first_map, value_name = "FROM")]
    pub first_map: FirstMap,
}

fn parse_first_map(s: &str) -> std::result::Result<FirstMap, String> {
    FirstMap::ALL
        .into_iter()
        .find(|f| f.name() == s)
        .ok_or_else(|| format!("unknown first map `{s}`; choose wait or regions"))
}

fn parse_host_time(s: &str) -> std::result::Result<HostTimeMode, String> {
    HostTimeMode::from_name(s)
        .ok_or_else(|| format!("unknown host-time mode `{s}`; choose model, measured or none"))
}

fn load_priors(path: &Path) -> Result<Priors> {
    let text = crate::files::read_text(path, crate::files::FileKind::Priors)
        .map_err(|e| Error::Usage(format!("priors {}: {e}", path.display())))?;
    let priors: Priors = toml::from_str(&text)
        .map_err(|e| Error::Usage(format!("priors {}: {}", path.display(), e.message().trim())))?;
    let mut all = Priors::default();
    all.0.extend(priors.0);
    Ok(all)
}

pub fn run_command(args: RunArgs, plugins: crate::schedule::SearchPlugins) -> Result<()> {
    let scene = args.source.load()?;
    let mut config = SearchConfig {
        method: args.method,
        budget: if args.continuous {
            SearchConfig::CONTINUOUS
        } else {
            args.budget
        },
        seed: args.seed,
        travel_aware: args.travel_aware,
        first_map: args.first_map,
        // The mode now, so that the config's check sees it; the figures
        // once the rig file is read.
        host_time: HostTime {
            mode: args.host_time,
            costs: None,
        },
        ..Default::default()
    };
    if let Some(p) = &args.priors {
        config.priors = load_priors(p)?;
    }
    config.validate().map_err(Error::Usage)?;
    let mut rig = match &args.rig {
        Some(path) => RigFile::load(path).map_err(Error::Usage)?,
        None => RigFile::default(),
    };
    if let Some(port) = &args.mirror {
        rig.mirror.port = port.clone();
    }
    if let Some(id) = &args.search_camera {
        rig.search_camera = CameraEntry {
            id: id.clone(),
            ..Default::default()
        };
    }
    if let Some(id) = &args.wide_camera {
        rig.wide_camera = CameraEntry {
            id: id.clone(),
            ..Default::default()
        };
    }
    let costs = crate::models::costs::host_costs(&args.detector, &args.segmenter);
    config.host_time = HostTime {
        mode: args.host_time,
        costs: Some(rig.host_time.over(costs)),
    };
    // Checked with the flags applied: `--mirror` may give a line-triggered
    // camera the controller it needs.
    let problems = rig.problems();
    if !problems.is_empty() {
        let file = args
            .rig
            .as_ref()
            .map_or("the rig".into(), |p| format!("rig file {}", p.display()));
        return Err(Error::Usage(format!("{file}: {}", problems.join("; "))));
    }
    saccade_components::rig::check_world(&scene.field, &rig.wide_calibration, &rig.search_optics)
        .map_err(|e| Error::Usage(format!("the scene on this rig: {e}")))?;
    let renderer = std::sync::Arc::new(crate::sim::SceneRenderer::new(
        scene,
        rig.wide_calibration.clone(),
        rig.search_optics,
    ));
    let mut setup = RunSetup {
        detector: args.detector.clone(),
        segmenter: args.segmenter.clone(),
        onnxruntime: args.onnxruntime.clone(),
        plugins,
        ..RunSetup::on(renderer, config)
    };
    let devices = crate::devices::open::open_rig(&rig).map_err(Error::Usage)?;
    if !devices.problems.is_empty() {
        return Err(Error::Usage(devices.problems.join("; ")));
    }
    setup.mirror = devices.mirror;
    setup.search_camera = devices.search_camera;
    setup.wide_camera = devices.wide_camera;
    let renderer = setup.renderer.clone();
    // The server first: a port in use ends the run before a file is made.
    if let Some(addr) = args.live {
        let metadata = live_metadata(&setup.config, &setup.detector, &setup.segmenter);
        setup.live = Some(start_live(
            addr,
            &metadata,
            args.live_images,
            args.live_viewers,
            args.quiet,
        )?);
    }
    if let Some(path) = &args.record {
        let images = args.record_images.unwrap_or(match args.continuous {
            true => ImageMode::None,
            false => ImageMode::All,
        });
        let limits = crate::recording::segments::SegmentLimits {
            bytes: args.max_segment_size,
            rig: saccade_components::RigDuration(
                args.max_segment_duration.saturating_mul(1_000_000_000),
            ),
        };
        let recorder =
            crate::run::recorder_for(path, &setup, images, limits).map_err(|message| {
                Error::Write {
                    path: path.clone(),
                    message,
                }
            })?;
        if args.continuous && !args.quiet {
            eprintln!("{}", super::disk::at_start(path, images, &limits));
        }
        setup.recorder = Some(recorder);
    }
    // A recorded run finishes its file on a signal, a served one closes
    // its viewers' connections; a continuous one ends.
    if args.record.is_some() || args.live.is_some() || args.continuous {
        setup.interrupt = Some(interrupt_on_signal());
    }
    let quiet = args.quiet;
    let mut rate = args
        .record
        .as_deref()
        .filter(|_| !quiet)
        .map(super::disk::RateNote::new);
    let (report, mut search) = run_search(setup, |row| {
        if !quiet {
            print_stage(row);
        }
        if let Some(note) = &mut rate {
            note.after(row.rig_time_s);
        }
    })
    .map_err(Error::Usage)?;
    match &report.error {
        // A continuous run ends when it is told to.
        Some(err) if args.continuous && err == crate::run::INTERRUPTED => eprintln!(
            "stopped by a signal after {} stages, {} gazes",
            report.stages, report.particles_used
        ),
        // A disk that filled: the error names the file, and what it kept.
        Some(err) if let Some(why) = err.strip_prefix(crate::run::RECORDING_FAILED) => {
            return Err(Error::Usage(format!(
                "{why}; the run stopped after the stage it could not write (stage {}), and the \
                 recording replays every stage before it (each segment written whole)",
                report.stages.saturating_sub(1)
            )));
        }
        Some(err) if let Some(why) = err.strip_prefix(crate::run::RECORDING_UNFINISHED) => {
            return Err(Error::Usage(format!(
                "{why}; the run ended, every stage is in the file and it replays, without the \
                 summary that indexes it"
            )));
        }
        Some(err) => return Err(Error::Usage(format!("the run stopped early: {err}"))),
        None => {}
    }
    if let Some(path) = &args.snapshot {
        let history = search.app.world().resource::<History>().clone();
        let grid = search.app.world().resource::<PpmGrid>().clone();
        let world = search.app.world_mut();
        let regions: Vec<Region> = world.query::<&Region>().iter(world).cloned().collect();
        let targets = search.targets();
        let mut pano = renderer.render_wide(RigTime::ZERO, CameraTiming::WIDE.exposure(), 0);
        paint_map(&renderer, &mut pano, &grid, &regions);
        let frame = snapshot(&renderer, pano, &history, &targets);
        write_png(path, &frame)?;
        if !quiet {
            eprintln!("wrote {}", path.display());
        }
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&report).expect("a report serialises")
        );
    } else {
        print_summary(&report);
    }
    Ok(())
}

/// What a viewer is told of the run in `serverInfo`: its method, seed and
/// models.
pub(super) fn live_metadata(
    config: &SearchConfig,
    detector: &str,
    segmenter: &str,
) -> Vec<(String, String)> {
    [
        ("method", config.method.name().to_string()),
        ("seed", config.seed.to_string()),
        ("detector", detector.to_string()),
        ("segmenter", segmenter.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// Starts the live view's server on `addr` for `viewers` viewers, warning
/// when it is reachable from the network; `metadata` (the run's method,
/// seed and models) goes to each viewer in `serverInfo`.
pub(super) fn start_live(
    addr: std::net::SocketAddr,
    metadata: &[(String, String)],
    images: crate::live::LiveImages,
    viewers: usize,
    quiet: bool,
) -> Result<crate::live::LiveView> {
    if !addr.ip().is_loopback() {
        eprintln!(
            "warning: the live view on {addr} is reachable from the network: anyone who can \
             reach this port can watch the run"
        );
    }
    let mut metadata = metadata.to_vec();
    metadata.push(("time".into(), "rig time, ns from the run's start".into()));
    let server = crate::live::LiveServer::start(
        addr,
        &crate::recording::channels::live_channels(),
        &metadata,
        viewers,
    )
    .map_err(Error::Usage)?;
    if !quiet {
        eprintln!(
            "live view on ws://{} (Foxglove: Open connection → Foxglove WebSocket)",
            server.addr()
        );
    }
    Ok(crate::live::LiveView::new(server, images))
}

/// The summary's line on what the live view served.
pub(super) fn print_live(l: &crate::live::LiveStats) {
    println!(
        "live view   {}: {} viewers ({} refused), {} messages sent, {} dropped",
        l.address, l.clients, l.refused, l.sent, l.dropped
    );
}

fn print_summary(r: &RunReport) {
    println!("method      {}", r.method);
    println!("scene       {} (search seed {})", r.scene, r.seed);
    let budget = if r.budget == SearchConfig::CONTINUOUS {
        "a continuous run".to_string()
    } else {
        r.budget.to_string()
    };
    println!(
        "gazes       {} of {budget} in {} stages",
        r.particles_used, r.stages
    );
    println!(
        "recall      {:.3} ({} of {} targets; {} output targets; {:.3} on whole outlines)",
        r.recall, r.targets_found, r.targets_total, r.targets_output, r.recall_full
    );
    println!("AP@0.5      {:.3}", r.ap);
    println!(
        "panorama    recall {:.3} before any gaze",
        r.panorama_recall
    );
    let t = &r.time_spent;
    println!(
        "rig time    {:.3} s ({:.0} gazes per rig second): mirror {:.3} s, camera wait {:.3} s, \
         exposures {:.3} s, host {:.3} s (host time {})",
        r.rig_time_s,
        r.particles_used as f64 / r.rig_time_s.max(1e-9),
        t.mirror_s,
        t.camera_wait_s,
        t.exposure_s,
        t.host_s,
        r.host_time.mode.name()
    );
    println!(
        "compute     {:.3} s: setup {:.3} s, recording {:.3} s, detector {:.3} s, segmenter {:.3} s, render {:.3} s, scoring {:.3} s, framework {:.1} µs per gaze",
        r.compute_time_s,
        r.setup_time_s,
        r.recording_time_s,
        r.detector_time_s,
        r.segmenter_time_s,
        r.render_time_s,
        r.scoring_time_s,
        r.framework_overhead_per_gaze_time_s * 1e6
    );
    println!(
        "steering    ×{:.2} less rig time than the sampled order",
        r.steer_saving
    );
    if let Some(d) = r.mean_deviation_px {
        println!("deviation   {d:.1} px mean offset of found targets from the frame centre");
    }
    println!("devices     {}", devices_line(&r.devices));
    if let Some(l) = &r.live {
        print_live(l);
    }
    if r.invalid_outputs > 0 {
        println!(
            "models      {} detections or panorama objects dropped: not finite, or a score \
             outside [0, 1]",
            r.invalid_outputs
        );
    }
}

/// What each device did, and what went wrong, in one line.
fn devices_line(d: &crate::run::DevicesReport) -> String {
    let troubles = |h: &saccade_components::DeviceHealth| {
        let t: Vec<String> = [
            (h.dropped, "dropped"),
            (h.timeouts, "timed out"),
            (h.faults, "faults"),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        if t.is_empty() {
            String::new()
        } else {
            format!(" ({})", t.join(", "))
        }
    };
    let m = &d.mirror;
    let pulses = if m.triggers > 0 {
        format!(", {} trigger pulses", m.triggers)
    } else {
        String::new()
    };
    format!(
        "mirror {} commands{pulses}{}; search camera {} frames{}; wide camera {} frames{}",
        m.commands,
        troubles(m),
        d.search_camera.frames,
        troubles(&d.search_camera),
        d.wide_camera.frames,
        troubles(&d.wide_camera)
    )
}
