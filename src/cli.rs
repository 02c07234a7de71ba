//! The command line: `saccade scene` renders what the rig's cameras see.

use crate::error::{Error, Result};
use crate::scene_file::{load_scene, save_scene};
use crate::sim::difficulty::{SceneDifficulty, measure};
use crate::sim::{Knobs, Preset, SceneRenderer, SimWideCamera, generate, truth_at};
use clap::{Args, Parser, Subcommand};
use glam::DVec2;
use saccade_components::{
    CameraTiming, Frame, GazeBox, MirrorMove, RigTime, Scene, SearchOptics, WideCalibration,
    WideCamera,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Parser, Debug)]
#[command(
    name = "saccade",
    version,
    about = "Wide-area multi-object search with a steerable high-speed camera"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Render what the simulated rig's cameras see, and save or measure scenes.
    Scene(SceneArgs),
    /// Run a search on the simulated rig and score it against ground truth.
    Run(crate::run_cli::RunArgs),
    /// Show what an MCAP file holds: channels, message counts, log-time
    /// span, run metadata, and whether the file is complete.
    Inspect(InspectArgs),
    /// Re-run a recorded run from its file: the recorded frames drive the
    /// search, everything above Acquire recomputes; `--verify` compares
    /// every decision with the recording bit for bit.
    Replay(crate::replay_cli::ReplayArgs),
    /// Reproduce the paper's experiments: recall against gazes and rig
    /// time, Table I, Table II, deviation; writes results.json, CSV files
    /// and report.md.
    Bench(crate::bench::BenchArgs),
    /// Emulate a device so the rig runs without hardware.
    #[command(subcommand)]
    Emulate(crate::emulate_cli::EmulateCommand),
    /// List the serial ports and GenICam cameras a rig may use.
    Devices,
    /// Rig files: check one against its devices, or print the default.
    #[command(subcommand)]
    Rig(crate::rig_cli::RigCommand),
    /// Fit the wide camera's calibration (wide px ↔ gaze) on the rig: gaze
    /// at a grid, find each search frame in the panorama, fit the lens.
    Calibrate(crate::calibrate_cli::CalibrateArgs),
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Print one JSON object instead of the report.
    #[arg(long)]
    pub json: bool,
}

/// Where the scene comes from: a preset with knobs, or a TOML file.
#[derive(Args, Debug, Clone)]
pub struct SceneSource {
    /// Built-in scene generator.
    #[arg(long, value_enum, default_value_t = Preset::PaperOutdoor)]
    pub preset: Preset,
    /// Seed of the scene generator.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub scene_seed: u64,
    /// Number of targets (1 to 60).
    #[arg(long, value_name = "N")]
    pub targets: Option<usize>,
    /// Fraction of targets that move.
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    pub moving: Option<f64>,
    /// Fraction of targets at least half hidden behind occluders.
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    pub occluded: Option<f64>,
    /// Share of the field covered by high-probability regions (0.15 to 0.75).
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    pub high_prob: Option<f64>,
    /// Load the scene from a TOML file instead of generating it.
    #[arg(long, value_name = "FILE.toml", conflicts_with_all = ["preset", "scene_seed", "targets", "moving", "occluded", "high_prob"])]
    pub scene: Option<PathBuf>,
}

impl SceneSource {
    pub fn knobs(&self) -> Knobs {
        Knobs {
            targets: self.targets,
            moving: self.moving,
            occluded: self.occluded,
            high_prob: self.high_prob,
        }
    }

    pub fn load(&self) -> Result<Scene> {
        match &self.scene {
            Some(path) => load_scene(path),
            None => generate(self.preset, self.scene_seed, &self.knobs()).map_err(Error::Usage),
        }
    }
}

#[derive(Args, Debug)]
pub struct SceneArgs {
    #[command(flatten)]
    pub source: SceneSource,
    /// Save the scene as TOML.
    #[arg(long, value_name = "FILE.toml")]
    pub save: Option<PathBuf>,
    /// Write the panorama (wide camera) as PNG.
    #[arg(long, value_name = "OUT.png")]
    pub wide: Option<PathBuf>,
    /// Mirror gaze of the search frame, degrees: H,V.
    #[arg(long, value_name = "H,V", allow_hyphen_values = true, value_parser = parse_gaze)]
    pub gaze: Option<DVec2>,
    /// Write the search frame at --gaze as PNG.
    #[arg(long, value_name = "OUT.png", requires = "gaze")]
    pub search: Option<PathBuf>,
    /// Overlay ground-truth boxes (green: visible, orange: at least half hidden).
    #[arg(long)]
    pub truth: bool,
    /// Rig time of the render, seconds.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "SECONDS",
        allow_negative_numbers = true
    )]
    pub time: f64,
    /// Print the scene's measured difficulty.
    #[arg(long)]
    pub stats: bool,
    /// With --stats: also summarise scene seeds 0..N of the preset.
    #[arg(long, value_name = "N", requires = "stats")]
    pub stats_seeds: Option<u64>,
}

/// Parses `H,V` in degrees.
pub fn parse_gaze(s: &str) -> std::result::Result<DVec2, String> {
    let (h, v) = s
        .split_once(',')
        .ok_or_else(|| format!("expected H,V in degrees (e.g. 3.5,-2), found `{s}`"))?;
    let num = |x: &str| {
        x.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{x}` is not a number of degrees"))
    };
    Ok(DVec2::new(num(h)?, num(v)?))
}

/// Runs the command line with the built-in models only.
pub fn run(cli: Cli) -> Result<()> {
    run_with(cli, crate::registry::ModelRegistry::default())
}

/// Runs the command line with `registry`'s models (`--detector NAME`).
pub fn run_with(cli: Cli, registry: crate::registry::ModelRegistry) -> Result<()> {
    match cli.command {
        Command::Scene(args) => scene_command(args),
        Command::Run(args) => crate::run_cli::run_command(args, registry),
        Command::Inspect(args) => inspect_command(args),
        Command::Replay(args) => crate::replay_cli::replay_command(args, registry),
        Command::Bench(args) => crate::bench::bench_command(args),
        Command::Emulate(cmd) => crate::emulate_cli::emulate_command(cmd),
        Command::Devices => crate::devices_cli::devices_command(),
        Command::Rig(cmd) => crate::rig_cli::rig_command(cmd),
        Command::Calibrate(args) => crate::calibrate_cli::calibrate_command(args),
    }
}

/// The whole `saccade` program with `registry`'s models: what a plugin's
/// own binary calls from `main`
/// (`saccade::cli::main_with(ModelRegistry::with_plugins(MyPlugin))`).
///
/// Exit codes: 0 done, 1 the rig or a replay failed, 2 bad input (flags,
/// files, recordings), [`PANIC_EXIT`] a bug.
pub fn main_with(registry: crate::registry::ModelRegistry) -> std::process::ExitCode {
    crate::keep_freed_memory();
    crate::die_quietly_on_closed_pipe();
    panic_as_one_line();
    let cli = <Cli as clap::Parser>::parse();
    // The backstop: input is checked where it enters, so a panic is a bug;
    // it still ends in one line and an exit code, not a backtrace.
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_with(cli, registry))) {
        Ok(Ok(())) => std::process::ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(e.exit_code())
        }
        Err(_) => std::process::ExitCode::from(PANIC_EXIT),
    }
}

/// The exit code of a panic (as Rust's own).
pub const PANIC_EXIT: u8 = 101;

/// Makes a panic print one line (where, and what), unless `RUST_BACKTRACE`
/// asks for the whole story.
fn panic_as_one_line() {
    if std::env::var_os("RUST_BACKTRACE").is_some() {
        return;
    }
    std::panic::set_hook(Box::new(|info| {
        let what = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into());
        let at = info
            .location()
            .map_or(String::new(), |l| format!(" at {}:{}", l.file(), l.line()));
        eprintln!(
            "error: internal error{at}: {}; this is a bug in saccade, please report it with the \
             command that made it (RUST_BACKTRACE=1 shows more)",
            what.replace('\n', " ")
        );
    }));
}

fn inspect_command(args: InspectArgs) -> Result<()> {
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

fn scene_command(args: SceneArgs) -> Result<()> {
    if args.save.is_none() && args.wide.is_none() && args.search.is_none() && !args.stats {
        return Err(Error::Usage(
            "nothing to do: give --wide OUT.png, --gaze H,V --search OUT.png, --save FILE.toml or --stats".into(),
        ));
    }
    if !(args.time.is_finite() && args.time >= 0.0) {
        return Err(Error::Usage(format!(
            "--time must be ≥ 0 seconds, found {}",
            args.time
        )));
    }
    let scene = args.source.load()?;
    if let Some(path) = &args.save {
        save_scene(&scene, path)?;
        eprintln!("saved scene {} to {}", scene.name, path.display());
    }
    if let Some(g) = args.gaze
        && !scene.field.contains(g)
    {
        return Err(Error::Usage(format!(
            "--gaze {},{} is outside the mirror's field h {:?}, v {:?}",
            g.x, g.y, scene.field.h, scene.field.v
        )));
    }
    if args.wide.is_none() && args.search.is_none() && !args.stats {
        return Ok(());
    }
    crate::sim::check_world(
        &scene.field,
        &WideCalibration::default(),
        &SearchOptics::default(),
    )
    .map_err(Error::Usage)?;
    let renderer = Arc::new(SceneRenderer::new(
        scene,
        WideCalibration::default(),
        SearchOptics::default(),
    ));
    let t = RigTime::from_secs_f64(args.time);
    if let Some(path) = &args.wide {
        let mut camera = SimWideCamera::new(renderer.clone(), CameraTiming::WIDE);
        let mut frame = camera.capture(t)?;
        if args.truth {
            overlay_wide_truth(&renderer, &mut frame, args.gaze);
        }
        write_png(path, &frame)?;
        eprintln!(
            "wrote {} (panorama {}×{}, rig time {:.3} s)",
            path.display(),
            frame.width,
            frame.height,
            args.time
        );
    }
    if let (Some(path), Some(gaze)) = (&args.search, args.gaze) {
        let timing = CameraTiming::SEARCH;
        let mut frame =
            renderer.render_search(&MirrorMove::still(gaze, t), t, timing.exposure(), 0);
        if args.truth {
            overlay_search_truth(&renderer, &mut frame, gaze);
        }
        write_png(path, &frame)?;
        eprintln!(
            "wrote {} (search frame at {:.3}°, {:.3}°)",
            path.display(),
            gaze.x,
            gaze.y
        );
    }
    if args.stats {
        let pano = renderer.render_wide(RigTime::ZERO, CameraTiming::WIDE.exposure(), 0);
        let d = measure(&renderer, &pano);
        print_difficulty(&renderer.scene.name, &d, renderer.optics.width as f64);
        if let Some(n) = args.stats_seeds {
            print_seed_summary(&args.source, n)?;
        }
    }
    Ok(())
}

fn print_difficulty(name: &str, d: &SceneDifficulty, frame_w: f64) {
    println!("scene {name}");
    println!(
        " id  size    wide_px  search_px  visible  wide_vis_px  contrast  hard  speed°/s  leaves_s  fast"
    );
    for t in &d.targets {
        println!(
            "{:3}  {:<6} {:8.1} {:10.1} {:8.2} {:12} {:9.1}  {:<4}  {:8.2}  {:>8}  {}",
            t.id,
            format!("{:?}", t.size).to_lowercase(),
            t.wide_length_px,
            t.search_length_px,
            t.visible_fraction,
            t.wide_visible_px,
            t.wide_contrast,
            if t.panorama_hard { "yes" } else { "no" },
            t.speed_dps,
            t.leaves_frame_s.map_or("-".into(), |s| format!("{s:.3}")),
            if t.fast { "yes" } else { "no" },
        );
    }
    println!(
        "high-probability share of the field: {:.3}",
        d.high_prob_share
    );
    println!(
        "smallest class, longest in the panorama: {:.1} wide px",
        d.smallest_class_max_wide_px()
    );
    println!(
        "largest class, shortest share of a search frame's width: {:.2}",
        d.largest_class_min_search_share(frame_w)
    );
    println!(
        "panorama-hard targets (≥ 50 % hidden, < 60 px or contrast < 25 DN): {:.0} %",
        100.0 * d.hard_share()
    );
    println!(
        "fast targets (leave a 224-px frame within 100 gazes): {:.0} %",
        100.0 * d.fast_share()
    );
    println!(
        "distractors: {} ({} within 40 DN of a target colour)",
        d.distractors, d.confusable_distractors
    );
}

fn print_seed_summary(source: &SceneSource, n: u64) -> Result<()> {
    println!();
    println!(
        "seed  high_prob  small_max_wide_px  large_min_search_share  hard_%  fast_%  confusable"
    );
    let mut worst = (f64::MAX, f64::MAX, 0.0f64, f64::MAX);
    for seed in 0..n {
        let scene = generate(source.preset, seed, &source.knobs()).map_err(Error::Usage)?;
        let r = SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default());
        let pano = r.render_wide(RigTime::ZERO, CameraTiming::WIDE.exposure(), 0);
        let d = measure(&r, &pano);
        let large = d.largest_class_min_search_share(r.optics.width as f64);
        println!(
            "{seed:4}  {:9.3}  {:17.1}  {:22.2}  {:6.0}  {:6.0}  {:10}",
            d.high_prob_share,
            d.smallest_class_max_wide_px(),
            large,
            100.0 * d.hard_share(),
            100.0 * d.fast_share(),
            d.confusable_distractors
        );
        worst = (
            worst.0.min(d.hard_share()),
            worst.1.min(d.fast_share()),
            worst.2.max(d.smallest_class_max_wide_px()),
            worst.3.min(large),
        );
    }
    println!(
        "worst over {n} seeds: hard {:.0} %, fast {:.0} %, small cars up to {:.1} wide px, large cars at least {:.2} of the frame",
        100.0 * worst.0,
        100.0 * worst.1,
        worst.2,
        worst.3
    );
    Ok(())
}

const VISIBLE: [u8; 3] = [40, 230, 60];
const HIDDEN: [u8; 3] = [255, 150, 20];
const FOOTPRINT: [u8; 3] = [40, 220, 255];

fn overlay_wide_truth(r: &SceneRenderer, frame: &mut Frame, gaze: Option<DVec2>) {
    let t = frame.exposure_start.as_secs_f64();
    let to_px = |b: GazeBox| {
        let corners = [
            b.min,
            b.max,
            DVec2::new(b.min.x, b.max.y),
            DVec2::new(b.max.x, b.min.y),
        ];
        GazeBox::enclosing(corners.map(|c| r.wide.gaze_to_wide(c))).expect("four corners")
    };
    for truth in truth_at(&r.scene, t) {
        let colour = if truth.visible_fraction > 0.5 {
            VISIBLE
        } else {
            HIDDEN
        };
        draw_box(frame, to_px(truth.gaze_box).expanded(1.0), colour);
    }
    if let Some(g) = gaze {
        draw_box(frame, to_px(r.optics.footprint(g)), FOOTPRINT);
    }
}

fn overlay_search_truth(r: &SceneRenderer, frame: &mut Frame, gaze: DVec2) {
    let t = frame.exposure_start.as_secs_f64();
    for truth in truth_at(&r.scene, t) {
        let b = truth.gaze_box;
        let px = GazeBox::new(
            r.optics.gaze_to_pixel(gaze, b.min),
            r.optics.gaze_to_pixel(gaze, b.max),
        );
        let colour = if truth.visible_fraction > 0.5 {
            VISIBLE
        } else {
            HIDDEN
        };
        draw_box(frame, px, colour);
    }
}

/// A one-pixel outline of a box given in continuous pixel coordinates.
pub fn draw_box(frame: &mut Frame, b: GazeBox, colour: [u8; 3]) {
    let (w, h) = (frame.width as i64, frame.height as i64);
    let (x0, y0) = (b.min.x.floor() as i64, b.min.y.floor() as i64);
    let (x1, y1) = (b.max.x.ceil() as i64 - 1, b.max.y.ceil() as i64 - 1);
    if x1 < 0 || y1 < 0 || x0 >= w || y0 >= h {
        return;
    }
    let mut put = |x: i64, y: i64| {
        if (0..w).contains(&x) && (0..h).contains(&y) {
            let i = 3 * (y * w + x) as usize;
            frame.rgb[i..i + 3].copy_from_slice(&colour);
        }
    };
    for x in x0..=x1 {
        put(x, y0);
        put(x, y1);
    }
    for y in y0..=y1 {
        put(x0, y);
        put(x1, y);
    }
}

pub fn write_png(path: &Path, frame: &Frame) -> Result<()> {
    image::save_buffer_with_format(
        path,
        &frame.rgb,
        frame.width,
        frame.height,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(|e| Error::Write {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaze_parses_with_signs_and_spaces() {
        assert_eq!(parse_gaze("3.5,-2").unwrap(), DVec2::new(3.5, -2.0));
        assert_eq!(parse_gaze("-1, 0.25").unwrap(), DVec2::new(-1.0, 0.25));
        assert!(parse_gaze("3.5").unwrap_err().contains("H,V"));
        assert!(parse_gaze("a,1").unwrap_err().contains("`a`"));
        assert!(parse_gaze("nan,1").is_err());
    }
}
