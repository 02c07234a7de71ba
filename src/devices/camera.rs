//! A camera's settings and trigger, as a rig file gives them and the
//! GenICam driver applies them; nothing here needs Aravis, so rig files
//! are read and checked by every build.

use std::time::Duration;

/// What to open and how to set it up.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSettings {
    /// Name, serial number or IP address (an IP opens without discovery).
    pub id: String,
    /// Sensor region `[x, y, width, height]`; the camera's own if none.
    pub region: Option<[u32; 4]>,
    /// Centre crop of the region to `[width, height]` (the search camera:
    /// 264×224 cropped to 224×224).
    pub crop: Option<[u32; 2]>,
    pub pixel_format: String,
    pub exposure_us: f64,
    pub fps: f64,
    pub trigger: Trigger,
    /// Buffers queued on the stream.
    pub buffers: usize,
    pub timeout: Duration,
    /// GigE Vision packet size in bytes; negotiated when none.
    pub packet_size: Option<u32>,
    /// Ask a GigE Vision camera to resend lost packets (off: a frame with
    /// a lost packet arrives incomplete and is dropped).
    pub packet_resend: bool,
}

impl CameraSettings {
    /// The paper's search camera: 264×224 at 437 fps, 0.8 ms, cropped to
    /// 224×224, software-triggered.
    pub fn search(id: &str) -> CameraSettings {
        CameraSettings {
            id: id.into(),
            region: Some([0, 0, 264, 224]),
            crop: Some([224, 224]),
            pixel_format: "Mono8".into(),
            exposure_us: 800.0,
            fps: 437.0,
            trigger: Trigger::Software,
            buffers: 8,
            timeout: Duration::from_millis(500),
            packet_size: Some(1400),
            packet_resend: true,
        }
    }

    /// The paper's wide camera: 1440×1200 at 150 fps, 2 ms.
    pub fn wide(id: &str) -> CameraSettings {
        CameraSettings {
            region: Some([0, 0, 1440, 1200]),
            crop: None,
            exposure_us: 2000.0,
            fps: 150.0,
            ..CameraSettings::search(id)
        }
    }
}

/// `software`, `free-run` or `line:NAME`.
pub fn parse_trigger(s: &str) -> Option<Trigger> {
    match s {
        "software" => Some(Trigger::Software),
        "free-run" => Some(Trigger::FreeRun),
        _ => s
            .strip_prefix("line:")
            .filter(|l| !l.is_empty())
            .map(|l| Trigger::Line(l.into())),
    }
}

/// How a camera starts a frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Trigger {
    /// A software trigger per frame, sent when the rig asks for one.
    Software,
    /// A hardware line (e.g. "Line1", wired to the mirror controller).
    Line(String),
    /// No trigger: the camera runs at its frame rate.
    FreeRun,
}
