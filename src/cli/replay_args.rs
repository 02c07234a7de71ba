//! `saccade replay`'s flags, and how fast a served replay goes.

use crate::run::replay::ReplayFrom;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Clone, Debug)]
pub struct ReplayArgs {
    /// A recording made by `saccade run --record`: a file, or a segmented
    /// recording's set (its first file, or the folder that holds it),
    /// replayed a segment at a time.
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
    pub fn wait(self, begun: std::time::Instant, rig_s: f64) {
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
