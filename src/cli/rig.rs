//! `saccade rig check FILE` and `saccade rig default`.

use crate::devices::open::{open_mirror, open_search_camera, open_wide_camera};
use crate::devices::rig_file::RigFile;
use crate::error::{Error, Result};
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum RigCommand {
    /// Open every device the rig file names, read its settings back, and
    /// say what is wrong.
    Check {
        /// The rig file.
        file: PathBuf,
    },
    /// Print the default rig file (the simulated paper rig) to start from.
    Default,
}

pub fn rig_command(cmd: RigCommand) -> Result<()> {
    match cmd {
        RigCommand::Default => {
            print!(
                "{}",
                toml::to_string(&RigFile::default()).expect("the default rig serialises")
            );
            let c = crate::models::costs::host_costs(
                crate::models::DEFAULT_DETECTOR,
                crate::models::DEFAULT_SEGMENTER,
            );
            println!(
                "\n# This rig's host, for --host-time model: each figure in place of the built-in\n\
                 # one for the run's models (these are the default pair's). `saccade bench\n\
                 # --suite speed` measures them on this host.\n\
                 # [host_time]\n\
                 # detector_ms_per_frame = {}\n\
                 # segmenter_ms_per_panorama = {}\n\
                 # label_map_ms_per_panorama = {}\n\
                 # stage_ms = {}",
                c.detector_ms_per_frame,
                c.segmenter_ms_per_panorama,
                c.label_map_ms_per_panorama,
                c.stage_ms
            );
            Ok(())
        }
        RigCommand::Check { file } => {
            let rig = RigFile::load(&file).map_err(Error::Usage)?;
            println!("rig file {}", file.display());
            let mut problems = rig.problems();
            // Each device on its own, so that one missing device does not
            // hide what is wrong with the others.
            let mut report = Vec::new();
            let mut missing = Vec::new();
            if let Err(e) = open_mirror(&rig.mirror, &mut report, &mut problems) {
                missing.push(e);
            }
            if let Err(e) = open_search_camera(&rig.search_camera, &mut report, &mut problems) {
                missing.push(e);
            }
            let axis = rig.wide_calibration.axis_gaze.into();
            if let Err(e) = open_wide_camera(&rig.wide_camera, axis, &mut report, &mut problems) {
                missing.push(e);
            }
            for line in &report {
                println!("  ok: {line}");
            }
            problems.extend(missing);
            for p in &problems {
                println!("  problem: {p}");
            }
            if problems.is_empty() {
                println!("every device answered as the rig file says");
                Ok(())
            } else {
                Err(Error::Device(
                    saccade_components::DeviceError::Disconnected {
                        device: "rig",
                        reason: format!("{} problem(s) in {}", problems.len(), file.display()),
                    },
                ))
            }
        }
    }
}
