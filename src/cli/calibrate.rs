//! `saccade calibrate`: fits the wide camera's calibration on the rig and
//! writes it into the rig file.

use crate::calibrate::{calibrate, grid};
use crate::cli::args::SceneSource;
use crate::devices::rig_file::RigFile;
use crate::error::{Error, Result};
use crate::sim::{SceneRenderer, SimFaults, SimMirror, SimSearchCamera, SimWideCamera};
use clap::Args;
use glam::DVec2;
use saccade_components::{
    CameraTiming, Mirror, MirrorModel, SearchCamera, WideCalibration, WideCamera,
};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// The rig file: its devices are used, its wide_calibration is the
    /// starting guess (it must be within 60 px).
    #[arg(long, value_name = "rig.toml")]
    pub rig: PathBuf,
    /// Gazes: COLSxROWS over the span.
    #[arg(long, default_value = "7x5", value_name = "COLSxROWS")]
    pub grid: String,
    /// Half the grid's extent, degrees: H,V.
    #[arg(long, default_value = "14,10", value_name = "H,V")]
    pub span: String,
    /// Write the fitted calibration into the rig file.
    #[arg(long)]
    pub write: bool,
    /// The scene simulated cameras look at.
    #[command(flatten)]
    pub source: SceneSource,
}

fn parse_pair<T: std::str::FromStr>(s: &str, sep: char, what: &str) -> Result<(T, T)> {
    let bad = || {
        Error::Usage(format!(
            "{what} {s:?}: expected two numbers separated by '{sep}'"
        ))
    };
    let (a, b) = s.split_once(sep).ok_or_else(bad)?;
    Ok((
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    ))
}

pub fn calibrate_command(args: CalibrateArgs) -> Result<()> {
    let (cols, rows): (usize, usize) = parse_pair(&args.grid, 'x', "--grid")?;
    let (sh, sv): (f64, f64) = parse_pair(&args.span, ',', "--span")?;
    if !(1..=100).contains(&cols) || !(1..=100).contains(&rows) || cols * rows < 6 {
        return Err(Error::Usage(
            "--grid needs at least 6 gazes, at most 100 a side".into(),
        ));
    }
    let mut rig = RigFile::load(&args.rig).map_err(Error::Usage)?;
    let problems = rig.problems();
    if !problems.is_empty() {
        return Err(Error::Usage(format!(
            "rig file {}: {}",
            args.rig.display(),
            problems.join("; ")
        )));
    }
    let devices = crate::devices::open::open_rig(&rig).map_err(Error::Usage)?;
    // Simulated cameras are the paper's rig whatever the file says, so that
    // the fit can be checked against a known lens; the scene is painted
    // only if a camera is simulated.
    let renderer = if devices.search_camera.is_none() || devices.wide_camera.is_none() {
        let scene = args.source.load()?;
        let wide = WideCalibration::default();
        saccade_components::rig::check_world(&scene.field, &wide, &rig.search_optics)
            .map_err(|e| Error::Usage(format!("the scene on this rig: {e}")))?;
        Some(std::sync::Arc::new(SceneRenderer::new(
            scene,
            wide,
            rig.search_optics,
        )))
    } else {
        None
    };
    let sim = || renderer.clone().expect("painted for simulated cameras");
    let faults = SimFaults::default();
    let mut mirror: Box<dyn Mirror> = devices
        .mirror
        .unwrap_or_else(|| Box::new(SimMirror::new(MirrorModel::default(), &faults, 0)));
    let mut camera: Box<dyn SearchCamera> = devices.search_camera.unwrap_or_else(|| {
        Box::new(SimSearchCamera::new(
            sim(),
            CameraTiming::SEARCH,
            &faults,
            0,
        ))
    });
    let mut wide: Box<dyn WideCamera> = devices
        .wide_camera
        .unwrap_or_else(|| Box::new(SimWideCamera::new(sim(), CameraTiming::WIDE)));
    let gazes = grid(cols, rows, DVec2::new(sh, sv));
    let out = calibrate(
        mirror.as_mut(),
        camera.as_mut(),
        wide.as_mut(),
        &rig.wide_calibration,
        &rig.search_optics,
        &gazes,
    )
    .map_err(Error::Usage)?;
    let c = &out.calibration;
    println!(
        "{} of {} gazes found in the panorama ({} left out)",
        out.pairs.len(),
        gazes.len(),
        out.rejected
    );
    println!(
        "fitted: principal ({:.2}, {:.2}) px, {:.4} px/°, k1 {:.5}",
        c.principal_px[0], c.principal_px[1], c.px_per_deg, c.k1
    );
    println!(
        "rms {:.2} px (the file's calibration: {:.2} px)",
        out.rms_px, out.rms_before_px
    );
    if args.write {
        rig.wide_calibration = out.calibration;
        let text = toml::to_string(&rig).expect("a rig file serialises");
        std::fs::write(&args.rig, text).map_err(|e| Error::Write {
            path: args.rig.clone(),
            message: e.to_string(),
        })?;
        println!("wrote [wide_calibration] into {}", args.rig.display());
    }
    Ok(())
}
