//! `saccade scene`: what the simulated rig's cameras see — the panorama,
//! a search frame at a gaze, the ground truth drawn over them — and scene
//! files saved or measured.

use super::args::{SceneSource, parse_gaze};
use crate::error::{Error, Result};
use crate::picture::{overlay_search_truth, overlay_wide_truth, write_png};
use crate::sim::difficulty::{SceneDifficulty, measure};
use crate::sim::scene_file::save_scene;
use crate::sim::{SceneRenderer, SimWideCamera, generate};
use clap::Args;
use glam::DVec2;
use saccade_components::{
    CameraTiming, MirrorMove, RigTime, SearchOptics, WideCalibration, WideCamera,
};
use std::path::PathBuf;
use std::sync::Arc;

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

pub fn scene_command(args: SceneArgs) -> Result<()> {
    if args.save.is_none() && args.wide.is_none() && args.search.is_none() && !args.stats {
        return Err(Error::Usage(
            "nothing to do: give --wide OUT.png, --gaze H,V --search OUT.png, --save FILE.toml or --stats".into(),
        ));
    }
    if !(args.time.is_finite() && args.time >= 0.0) {
        return Err(Error::Usage(format!(
            "--time must be ≥ 0 seconds, found {}",
            saccade_components::limits::Shown(args.time)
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
    saccade_components::rig::check_world(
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
