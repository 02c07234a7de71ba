//! What several commands share: where a scene comes from, a gaze on the
//! command line, a method by name, the progress line of a stage, and the
//! flag SIGINT and SIGTERM set.

use crate::error::{Error, Result};
use crate::sim::scene_file::load_scene;
use crate::sim::{Knobs, Preset, generate};
use clap::Args;
use glam::DVec2;
use saccade_components::Scene;
use saccade_components::search::Method;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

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

/// A search method by name: ppm-ps, ppm, rpm, mpf or raster.
pub fn parse_method(s: &str) -> std::result::Result<Method, String> {
    Method::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
        format!("unknown method `{s}`; choose one of {}", names.join(", "))
    })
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
