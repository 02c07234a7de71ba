//! The errors a user can meet, each saying what was wrong and how to fix it.

use saccade_components::DeviceError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A flag or argument that cannot be used as given.
    #[error("{0}")]
    Usage(String),
    /// A scene file that cannot be read or does not describe a valid scene.
    #[error("scene file {}: {message}", .path.display())]
    SceneFile { path: PathBuf, message: String },
    /// An output that cannot be written.
    #[error("cannot write {}: {message}", .path.display())]
    Write { path: PathBuf, message: String },
    /// A recording that cannot be read or used as asked.
    #[error("recording {}: {message}", .path.display())]
    Recording { path: PathBuf, message: String },
    /// A replay that does not reproduce its recording.
    #[error("replay of {}: {message}", .path.display())]
    Replay { path: PathBuf, message: String },
    /// A replay whose recomputed models' outputs differ from the recorded
    /// ones (another processor, engine or thread count), the search's
    /// decisions compared apart.
    #[error("replay of {}: {message}", .path.display())]
    Drift { path: PathBuf, message: String },
    /// A recording whose checksums say its bytes changed after they were
    /// written.
    #[error("recording {}: {message}", .path.display())]
    Corrupt { path: PathBuf, message: String },
    #[error("device: {0}")]
    Device(#[from] DeviceError),
}

impl Error {
    /// 2 for bad input (flags, files), 1 for failures of the rig and for
    /// a replay that does not reproduce its recording, 3 for a replay whose
    /// models drifted, 4 for a corrupt recording (`saccade replay --help`
    /// states them).
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Usage(_)
            | Error::SceneFile { .. }
            | Error::Write { .. }
            | Error::Recording { .. } => 2,
            Error::Device(_) | Error::Replay { .. } => 1,
            Error::Drift { .. } => 3,
            Error::Corrupt { .. } => 4,
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
