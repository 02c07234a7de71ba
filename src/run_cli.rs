//! `saccade run`: a headless search on the simulated rig, scored against
//! ground truth, with progress per stage, a summary, `--json` and
//! `--snapshot`.

use crate::cli::{SceneSource, write_png};
use crate::engine::{History, RunReport, RunSetup, run_search};
use crate::error::{Error, Result};
use crate::recording::{ImageMode, Recorder};
use crate::rig_file::{CameraEntry, RigFile};
use clap::Args;
use glam::DVec2;
use saccade_components::search::{Method, PpmGrid, Priors, Region, SearchConfig, Target};
use saccade_components::{CameraTiming, Frame, GazeBox, RigTime};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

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
    /// Detector, by registered name: builtin, onnx (the shipped learned
    /// detector, or onnx:model=FILE.onnx,…), or a plugin's.
    #[arg(long, default_value = "builtin", value_name = "NAME[:ARGS]")]
    pub detector: String,
    /// Where ONNX Runtime is (libonnxruntime.so, or the folder of the
    /// `onnxruntime` wheel); else $SACCADE_ONNXRUNTIME, else the wheel
    /// python3 imports.
    #[arg(long, value_name = "PATH")]
    pub onnxruntime: Option<PathBuf>,
    /// Panorama segmenter, by registered name: builtin, learned (its label
    /// map with the shipped learned panorama detector's objects), onnx
    /// (onnx:model=FILE.onnx,labels=…), or a plugin's.
    #[arg(long, default_value = "builtin", value_name = "NAME[:ARGS]")]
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
    /// Which search frames the recording keeps.
    #[arg(long, value_enum, default_value_t = ImageMode::All, requires = "record")]
    pub record_images: ImageMode,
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
}

pub fn parse_method(s: &str) -> std::result::Result<Method, String> {
    Method::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
        format!("unknown method `{s}`; choose one of {}", names.join(", "))
    })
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

pub fn run_command(args: RunArgs, registry: crate::registry::ModelRegistry) -> Result<()> {
    let scene = args.source.load()?;
    let mut config = SearchConfig {
        method: args.method,
        budget: if args.continuous {
            SearchConfig::CONTINUOUS
        } else {
            args.budget
        },
        seed: args.seed,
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
    crate::sim::check_world(&scene.field, &rig.wide_calibration, &rig.search_optics)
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
        registry,
        ..RunSetup::on(renderer, config)
    };
    let devices = crate::rig_cli::open_rig(&rig).map_err(Error::Usage)?;
    if !devices.problems.is_empty() {
        return Err(Error::Usage(devices.problems.join("; ")));
    }
    setup.mirror = devices.mirror;
    setup.search_camera = devices.search_camera;
    setup.wide_camera = devices.wide_camera;
    let renderer = setup.renderer.clone();
    if let Some(path) = &args.record {
        let recorder = Recorder::for_run(path, &setup, args.record_images).map_err(|message| {
            Error::Write {
                path: path.clone(),
                message,
            }
        })?;
        setup.recorder = Some(recorder);
    }
    // A recorded run finishes its file on a signal; a continuous one ends.
    if args.record.is_some() || args.continuous {
        setup.interrupt = Some(interrupt_on_signal());
    }
    let quiet = args.quiet;
    let (report, mut search) = run_search(setup, |row| {
        if !quiet {
            print_stage(row);
        }
    })
    .map_err(Error::Usage)?;
    match &report.error {
        // A continuous run ends when it is told to.
        Some(err) if args.continuous && err == crate::engine::INTERRUPTED => eprintln!(
            "stopped by a signal after {} stages, {} gazes",
            report.stages, report.particles_used
        ),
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

/// One progress line on stderr.
pub fn print_stage(row: &saccade_components::search::StageRow) {
    eprintln!(
        "stage {:3}: {:3} gazes, {:3} detections, {:3} targets, recall {}, rig {:.3} s (scheduling ×{:.1})",
        row.stage,
        row.particles,
        row.detections,
        row.targets,
        row.recall.map_or("-".into(), |r| format!("{r:.2}")),
        row.rig_time_s,
        row.sampled_order_s / row.scheduled_s.max(1e-12),
    );
}

/// A flag SIGINT/SIGTERM set, so a recorded run ends after the stage in
/// progress and its file is finished properly.
pub fn interrupt_on_signal() -> Arc<AtomicBool> {
    let interrupt = Arc::new(AtomicBool::new(false));
    let flag = interrupt.clone();
    // Only the first handler of a process can be set; a second run in one
    // process keeps the first's.
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed));
    interrupt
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
    println!(
        "rig time    {:.3} s ({:.0} gazes per rig second)",
        r.rig_time_s,
        r.particles_used as f64 / r.rig_time_s.max(1e-9)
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
    if r.invalid_outputs > 0 {
        println!(
            "models      {} detections or panorama objects dropped: not finite, or a score \
             outside [0, 1]",
            r.invalid_outputs
        );
    }
}

/// What each device did, and what went wrong, in one line.
fn devices_line(d: &crate::engine::DevicesReport) -> String {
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

/// Particles by stage (yellow where they found something), ground truth
/// (white) and the output targets (green if they match, red if not) over
/// the tinted panorama.
fn snapshot(
    r: &crate::sim::SceneRenderer,
    mut pano: Frame,
    history: &History,
    targets: &[Target],
) -> Frame {
    let to_px = |g: DVec2| r.wide.gaze_to_wide(g);
    let boxed = |b: GazeBox| GazeBox::new(to_px(b.min), to_px(b.max));
    let stages = history.particles.iter().map(|p| p.0).max().unwrap_or(0) + 1;
    for &(stage, g, found) in &history.particles {
        let hue = stage as f64 / stages as f64;
        let colour = if found {
            [255, 255, 0]
        } else {
            hue_colour(hue)
        };
        let p = to_px(g);
        for d in -2i64..=2 {
            put(&mut pano, p.x as i64 + d, p.y as i64, colour);
            put(&mut pano, p.x as i64, p.y as i64 + d, colour);
        }
    }
    for t in &r.scene.targets {
        draw_outline(
            &mut pano,
            boxed(t.gaze_box_at(0.0)).expanded(1.0),
            [255, 255, 255],
        );
    }
    for t in targets {
        let matched = r
            .scene
            .targets
            .iter()
            .any(|g| g.gaze_box_at(t.last_seen.as_secs_f64()).iou(&t.bbox) >= 0.5);
        let colour = if matched {
            [40, 230, 60]
        } else {
            [255, 40, 40]
        };
        draw_outline(&mut pano, boxed(t.bbox).expanded(2.0), colour);
    }
    pano
}

/// Tints each map cell by its region's label and reddens it by its share
/// of the PPM's stage-0 mass (the heat map).
fn paint_map(r: &crate::sim::SceneRenderer, pano: &mut Frame, grid: &PpmGrid, regions: &[Region]) {
    let peak = grid.prior.iter().copied().fold(0.0, f64::max);
    if peak <= 0.0 {
        return;
    }
    let mut label = vec![None; grid.gaze.len()];
    for reg in regions {
        for &c in &reg.cells {
            label[c as usize] = Some(reg.label);
        }
    }
    for (c, g) in grid.gaze.iter().enumerate() {
        let p = r.wide.gaze_to_wide(*g);
        let tint = label[c].map_or([0.0; 3], |l| {
            let rgb = crate::sim::world::label_colour(l).0;
            [rgb[0] as f64, rgb[1] as f64, rgb[2] as f64]
        });
        let heat = (grid.prior[c] / peak).sqrt();
        for dy in -2i64..2 {
            for dx in -2i64..2 {
                let (x, y) = (p.x as i64 + dx, p.y as i64 + dy);
                if x < 0 || y < 0 || x as u32 >= pano.width || y as u32 >= pano.height {
                    continue;
                }
                let i = 3 * (y as usize * pano.width as usize + x as usize);
                for (k, (px, t)) in pano.rgb[i..i + 3].iter_mut().zip(tint).enumerate() {
                    let v = *px as f64 * 0.7 + t * 0.3;
                    let hot = if k == 0 { 255.0 } else { 0.0 };
                    *px = (v * (1.0 - 0.5 * heat) + hot * 0.5 * heat).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

fn hue_colour(h: f64) -> [u8; 3] {
    let x = (h * 6.0) % 6.0;
    let f = |k: f64| {
        let v = (1.0 - ((x - k).rem_euclid(6.0) - 3.0).abs()).clamp(0.0, 1.0);
        (80.0 + 175.0 * v) as u8
    };
    [f(0.0), f(2.0), f(4.0)]
}

fn put(f: &mut Frame, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < f.width && (y as u32) < f.height {
        let i = 3 * (y as usize * f.width as usize + x as usize);
        f.rgb[i..i + 3].copy_from_slice(&c);
    }
}

fn draw_outline(f: &mut Frame, b: GazeBox, c: [u8; 3]) {
    let (x0, y0, x1, y1) = (
        b.min.x as i64,
        b.min.y as i64,
        b.max.x as i64,
        b.max.y as i64,
    );
    for x in x0..=x1 {
        put(f, x, y0, c);
        put(f, x, y1, c);
    }
    for y in y0..=y1 {
        put(f, x0, y, c);
        put(f, x1, y, c);
    }
}
