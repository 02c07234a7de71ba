//! Which replays a recording supports (`saccade inspect`): from the frames
//! (`--from acquire`, which needs each search frame's pixels or a scene to
//! render them from), from the recorded detections (`--from detect`, which
//! needs the segmentations of the panoramas and to know whether the
//! detector gave its own σ), and begun at a later stage (`--start`, which
//! needs what `--from detect` does).

use super::load::Recording;
use serde::Serialize;

/// Whether the recorded detector gave its own σ: the `saccade.models`
/// metadata says; a recording made before it was written says by its
/// detector's name where that name fixes it.
pub fn learned_sigma(recording: &Recording) -> Result<bool, String> {
    if let Some(m) = &recording.models {
        return Ok(m.learned_sigma);
    }
    let spec = recording.run.detector.as_str();
    let (name, args) = spec.split_once(':').unwrap_or((spec, ""));
    let names_a_file = args.split(',').any(|a| a.starts_with("model="));
    match name {
        "builtin" => Ok(false),
        "learned" | "onnx" if !names_a_file => Ok(true),
        _ => Err(format!(
            "the recording does not say whether its detector `{spec}` gives its own σ (it was \
             made before recordings said so): replay it with --from acquire"
        )),
    }
}

/// Whether the recording can stand in for Detect and Map: one line saying
/// what it lacks, where it cannot.
pub fn supports_from_detect(recording: &Recording) -> Result<(), String> {
    learned_sigma(recording)?;
    let uses_map = recording.run.config.method.uses_map();
    if uses_map && !recording.panoramas.is_empty() && recording.segmentations.is_empty() {
        return Err(
            "the recording holds no segmentations of its panoramas (it was made before \
             recordings carried them): replay it with --from acquire"
                .into(),
        );
    }
    Ok(())
}

/// One replay mode: whether the file supports it, and why (not).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Mode {
    pub supported: bool,
    pub why: String,
}

/// The replays a recording supports.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ReplayModes {
    /// Complete stages, search frames taken and of them kept with pixels,
    /// segmentations, whether the scene is in the file.
    pub stages: u32,
    pub frames: usize,
    pub frames_kept: usize,
    pub segmentations: usize,
    pub scene: bool,
    pub from_acquire: Mode,
    pub from_detect: Mode,
    /// `--start STAGE` past stage 0: the stages before it are reached from
    /// the recorded outputs, so it needs what `--from detect` needs (no
    /// keyframe is stored: what the world holds at a stage boundary is
    /// what the search computes from them).
    pub start: Mode,
    /// How the recorded run's rig clock charged its host, in words.
    pub host_time: String,
}

/// How a recorded run's rig clock charged its host (`--host-time`), in
/// words.
pub fn describe_host_time(host: &saccade_components::HostTime) -> String {
    use saccade_components::HostTimeMode;
    match (host.mode, host.costs) {
        (HostTimeMode::Model, Some(c)) => format!(
            "model (detector {} ms a frame, segmenter {} ms a panorama, {} ms a stage): the same \
             on any host",
            c.detector_ms_per_frame, c.segmenter_ms_per_panorama, c.stage_ms
        ),
        (HostTimeMode::Model, None) => "model".into(),
        (HostTimeMode::Measured, _) => {
            "measured (the recording host's wall time: not deterministic; a replay charges the \
             recorded times)"
                .into()
        }
        (HostTimeMode::None, _) => {
            "none (a free host: only the mirror and cameras took time)".into()
        }
    }
}

/// The modes `recording` supports; `frames_kept` is the count of search
/// images in the file (read without their pixels).
pub fn replay_modes(recording: &Recording, frames_kept: usize) -> ReplayModes {
    let frames = recording
        .commands
        .iter()
        .filter(|(_, c)| c.frame.is_some())
        .count();
    let scene = recording.run.scene_toml.is_some();
    let from_acquire = if frames_kept >= frames {
        Mode {
            supported: true,
            why: "every search frame is in the file".into(),
        }
    } else if scene {
        Mode {
            supported: true,
            why: format!(
                "{frames_kept} of {frames} search frames are in the file; the rest are rendered \
                 again from the recorded scene"
            ),
        }
    } else {
        Mode {
            supported: false,
            why: format!(
                "{frames_kept} of {frames} search frames are in the file and there is no scene to \
                 render the rest: the replay stops at the first missing one"
            ),
        }
    };
    let from_detect = match supports_from_detect(recording) {
        Ok(()) => Mode {
            supported: true,
            why: format!(
                "the detections of {frames} search frames and {} segmentations",
                recording.segmentations.len()
            ),
        },
        Err(why) => Mode {
            supported: false,
            why,
        },
    };
    let stages = recording.complete_stages();
    let start = match from_detect.supported {
        true => Mode {
            supported: true,
            why: format!(
                "at any of {}, the stages before it reached from the recorded detections",
                recording.describe_stages()
            ),
        },
        false => Mode {
            supported: false,
            why: "only at stage 0: the stages before a start are reached from what --from \
                  detect needs"
                .into(),
        },
    };
    ReplayModes {
        stages,
        frames,
        frames_kept,
        segmentations: recording.segmentations.len(),
        scene,
        from_acquire,
        from_detect,
        start,
        host_time: describe_host_time(&recording.run.config.host_time),
    }
}

impl ReplayModes {
    /// The lines `saccade inspect` prints.
    pub fn report(&self) -> String {
        let line = |m: &Mode| format!("{} ({})", if m.supported { "yes" } else { "no" }, m.why);
        format!(
            "host time   {}\nreplay      {} complete stages; scene {}\n  --from acquire  {}\n  \
             --from detect   {}\n  --start         {}\n",
            self.host_time,
            self.stages,
            if self.scene {
                "in the file"
            } else {
                "not in the file"
            },
            line(&self.from_acquire),
            line(&self.from_detect),
            line(&self.start)
        )
    }
}
