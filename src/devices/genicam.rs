//! GenICam cameras (GigE Vision, USB3 Vision) through Aravis, as the
//! rig's search and wide cameras.
//!
//! Aravis objects are not thread-safe, so each camera lives on a thread of
//! its own that opens it, configures it (region, pixel format, exposure,
//! frame rate, trigger), keeps a pool of buffers queued on its stream, and
//! answers grab requests over a channel. The device traits only see
//! frames. A frame that times out or arrives incomplete is counted and
//! reported as dropped; three timeouts in a row mean the camera is down.
//! A search frame's exposure start is the camera's timestamp mapped onto
//! the rig clock (`CameraClock`), so a late frame makes the rig late too.
//! A line-triggered camera exposes on the mirror controller's pulse.

use super::pixels::{PixelLayout, crop_centre, to_rgb};
use aravis::glib::prelude::Cast;
use aravis::prelude::*;
use saccade_components::devices::check_ready;
use saccade_components::{
    CameraClock, CameraTiming, DeviceError, DeviceHealth, Frame, MirrorMove, RigDuration, RigTime,
    SearchCamera, WideCamera,
};
use std::sync::Mutex;
use std::sync::mpsc::{Receiver, Sender, channel};

/// Serialises device creation: Aravis's device list is global state.
static OPENING: Mutex<()> = Mutex::new(());

pub use super::camera::{CameraSettings, Trigger};

/// What the opened camera reports about itself.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    pub vendor: String,
    pub model: String,
    pub serial: String,
    /// The region the camera accepted, `[x, y, width, height]`.
    pub region: [u32; 4],
    pub pixel_format: String,
    pub exposure_us: f64,
    pub fps: f64,
}

enum Request {
    Grab,
    Stop,
}

struct Grabbed {
    data: Vec<u8>,
    width: usize,
    height: usize,
    frame_id: u64,
    /// The camera's timestamp, ns on its clock (0 if it has none).
    stamp_ns: u64,
}

enum GrabError {
    Timeout,
    Incomplete(String),
    Failed(String),
}

/// A GenICam camera on its own thread.
pub struct GenicamCamera {
    requests: Sender<Request>,
    replies: Mutex<Receiver<Result<Grabbed, GrabError>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    pub info: CameraInfo,
    settings: CameraSettings,
    layout: PixelLayout,
    name: &'static str,
    health: DeviceHealth,
    last_trigger: Option<RigTime>,
    /// The camera's timestamps on the rig clock.
    clock: CameraClock,
    timeouts_in_a_row: u32,
    /// The last incomplete or unreadable frame's reason.
    pub last_fault: Option<String>,
}

fn glib(what: &str, id: &str) -> impl Fn(aravis::glib::Error) -> String {
    let (what, id) = (what.to_string(), id.to_string());
    move |e| format!("camera {id}: cannot {what}: {e}")
}

/// Opens and configures the camera, queues the buffers, starts acquisition.
fn open(s: &CameraSettings) -> Result<(aravis::Camera, aravis::Stream, CameraInfo), String> {
    let camera = {
        let _guard = OPENING.lock().unwrap_or_else(|e| e.into_inner());
        aravis::Camera::new(Some(&s.id)).map_err(|e| {
            format!(
                "no GenICam camera {:?} ({e}); `saccade devices` lists the cameras Aravis sees — \
                 open one by its name, serial number or IP address",
                s.id
            )
        })?
    };
    let id = &s.id;
    if camera.is_gv_device() {
        match s.packet_size {
            Some(p) => camera
                .gv_set_packet_size(p as i32)
                .map_err(glib("set the packet size", id))?,
            None => camera
                .gv_auto_packet_size()
                .map_err(glib("negotiate the packet size", id))?,
        }
    }
    camera
        .set_pixel_format_from_string(&s.pixel_format)
        .map_err(glib(&format!("use pixel format {}", s.pixel_format), id))?;
    if let Some([x, y, w, h]) = s.region {
        camera
            .set_region(x as i32, y as i32, w as i32, h as i32)
            .map_err(glib(&format!("set the region {w}×{h}+{x}+{y}"), id))?;
    }
    camera.set_exposure_time(s.exposure_us).map_err(glib(
        &format!("set the exposure to {} µs", s.exposure_us),
        id,
    ))?;
    // The rate bounds triggered frames too; a camera that refuses a rate
    // while triggered keeps its own, read back below.
    let _ = camera.set_frame_rate(s.fps);
    match &s.trigger {
        Trigger::Software => camera
            .set_trigger("Software")
            .map_err(glib("use a software trigger", id))?,
        Trigger::Line(line) => camera.set_trigger(line).map_err(|e| {
            let offered = camera
                .dup_available_trigger_sources()
                .map(|v| {
                    v.iter()
                        .map(|s| s.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                })
                .unwrap_or_default();
            format!("camera {id}: cannot trigger on {line} ({e}); its trigger sources: {offered}")
        })?,
        Trigger::FreeRun => {
            camera
                .clear_triggers()
                .map_err(glib("clear the triggers", id))?;
            camera
                .set_frame_rate(s.fps)
                .map_err(glib(&format!("run at {} fps", s.fps), id))?;
        }
    }
    camera
        .set_acquisition_mode(aravis::AcquisitionMode::Continuous)
        .map_err(glib("acquire continuously", id))?;
    let payload = camera
        .payload()
        .map_err(glib("read the payload size", id))? as usize;
    let stream = camera
        .create_stream()
        .map_err(glib("create a stream", id))?;
    if let Ok(gv) = stream.clone().downcast::<aravis::GvStream>() {
        // A fixed socket buffer: the default one loses frames as non-root.
        gv.set_socket_buffer(aravis::GvStreamSocketBuffer::Fixed);
        gv.set_socket_buffer_size(4 << 20);
        gv.set_packet_resend(if s.packet_resend {
            aravis::GvStreamPacketResend::Always
        } else {
            aravis::GvStreamPacketResend::Never
        });
    }
    for _ in 0..s.buffers.max(2) {
        stream.push_buffer(aravis::Buffer::new_allocate(payload));
    }
    camera
        .start_acquisition()
        .map_err(glib("start acquiring", id))?;
    let (x, y, w, h) = camera.region().map_err(glib("read the region", id))?;
    let text = |r: Result<aravis::glib::GString, aravis::glib::Error>| {
        r.map(|s| s.to_string()).unwrap_or_default()
    };
    let info = CameraInfo {
        vendor: text(camera.vendor_name()),
        model: text(camera.model_name()),
        serial: text(camera.device_serial_number()),
        region: [x as u32, y as u32, w as u32, h as u32],
        pixel_format: text(camera.pixel_format_as_string()),
        exposure_us: camera.exposure_time().unwrap_or(s.exposure_us),
        fps: camera.frame_rate().unwrap_or(s.fps),
    };
    Ok((camera, stream, info))
}

/// One frame: a software trigger if asked, then the next buffer.
fn grab(
    camera: &aravis::Camera,
    stream: &aravis::Stream,
    s: &CameraSettings,
) -> Result<Grabbed, GrabError> {
    if s.trigger == Trigger::Software {
        camera
            .software_trigger()
            .map_err(|e| GrabError::Failed(format!("software trigger: {e}")))?;
    }
    let Some(buffer) = stream.timeout_pop_buffer(s.timeout.as_micros() as u64) else {
        return Err(GrabError::Timeout);
    };
    let status = buffer.status();
    let out = if status == aravis::BufferStatus::Success {
        Ok(Grabbed {
            data: buffer.image_data(),
            width: buffer.image_width().max(0) as usize,
            height: buffer.image_height().max(0) as usize,
            frame_id: buffer.frame_id(),
            stamp_ns: buffer.timestamp(),
        })
    } else {
        Err(GrabError::Incomplete(format!("{status:?}")))
    };
    stream.push_buffer(buffer);
    out
}

fn serve(
    settings: CameraSettings,
    opened: Sender<Result<CameraInfo, String>>,
    requests: Receiver<Request>,
    replies: Sender<Result<Grabbed, GrabError>>,
) {
    let (camera, stream) = match open(&settings) {
        Ok((c, s, info)) => {
            let _ = opened.send(Ok(info));
            (c, s)
        }
        Err(e) => {
            let _ = opened.send(Err(e));
            return;
        }
    };
    while let Ok(Request::Grab) = requests.recv() {
        if replies.send(grab(&camera, &stream, &settings)).is_err() {
            break;
        }
    }
    let _ = camera.stop_acquisition();
}

impl GenicamCamera {
    /// Opens the camera `settings.id` for the rig's `name`d role.
    pub fn open(settings: CameraSettings, name: &'static str) -> Result<GenicamCamera, String> {
        let layout = PixelLayout::from_name(&settings.pixel_format).ok_or_else(|| {
            format!(
                "{name}: pixel format {:?} is not one saccade reads; use Mono8, RGB8 or \
                 BayerRG8/BG8/GR8/GB8",
                settings.pixel_format
            )
        })?;
        let (open_tx, open_rx) = channel();
        let (req_tx, req_rx) = channel();
        let (rep_tx, rep_rx) = channel();
        let s = settings.clone();
        let thread = std::thread::Builder::new()
            .name(format!("camera {}", settings.id))
            .spawn(move || serve(s, open_tx, req_rx, rep_tx))
            .map_err(|e| format!("{name}: cannot start its thread: {e}"))?;
        let info = open_rx
            .recv()
            .map_err(|_| format!("{name}: the camera thread ended while opening"))??;
        Ok(GenicamCamera {
            requests: req_tx,
            replies: Mutex::new(rep_rx),
            thread: Some(thread),
            info,
            settings,
            layout,
            name,
            health: DeviceHealth::default(),
            last_trigger: None,
            clock: CameraClock::default(),
            timeouts_in_a_row: 0,
            last_fault: None,
        })
    }

    /// The frame size after the crop.
    fn frame_size(&self) -> (u32, u32) {
        match self.settings.crop {
            Some([w, h]) => (w, h),
            None => (self.info.region[2], self.info.region[3]),
        }
    }

    /// One frame's RGB pixels, frame id and timestamp, or why there is none.
    fn next_pixels(&mut self, at: RigTime) -> Result<(Vec<u8>, u64, u64), DeviceError> {
        let dropped = |h: &mut DeviceHealth, name| {
            h.dropped += 1;
            DeviceError::FrameDropped {
                device: name,
                sequence: h.frames + h.dropped,
                at,
            }
        };
        let reply = self
            .requests
            .send(Request::Grab)
            .ok()
            .and_then(|_| self.replies.lock().ok()?.recv().ok());
        let grabbed = match reply {
            None => {
                return Err(DeviceError::Disconnected {
                    device: self.name,
                    reason: "the camera thread has stopped".into(),
                });
            }
            Some(Err(GrabError::Timeout)) => {
                self.health.timeouts += 1;
                self.timeouts_in_a_row += 1;
                if self.timeouts_in_a_row >= 3 {
                    return Err(DeviceError::Timeout {
                        device: self.name,
                        waited: RigDuration(
                            self.settings.timeout.as_nanos() as u64 * self.timeouts_in_a_row as u64,
                        ),
                    });
                }
                return Err(dropped(&mut self.health, self.name));
            }
            Some(Err(GrabError::Incomplete(why))) => {
                self.last_fault = Some(format!("incomplete frame: {why}"));
                self.health.faults += 1;
                self.timeouts_in_a_row = 0;
                return Err(dropped(&mut self.health, self.name));
            }
            Some(Err(GrabError::Failed(reason))) => {
                return Err(DeviceError::Disconnected {
                    device: self.name,
                    reason,
                });
            }
            Some(Ok(g)) => g,
        };
        self.timeouts_in_a_row = 0;
        let rgb = to_rgb(&grabbed.data, grabbed.width, grabbed.height, self.layout);
        let rgb = match rgb {
            Ok(rgb) => rgb,
            Err(why) => {
                self.last_fault = Some(why);
                self.health.faults += 1;
                return Err(dropped(&mut self.health, self.name));
            }
        };
        let (w, h) = self.frame_size();
        let rgb = if (w as usize, h as usize) == (grabbed.width, grabbed.height) {
            rgb
        } else if (w as usize) <= grabbed.width && (h as usize) <= grabbed.height {
            crop_centre(&rgb, grabbed.width, grabbed.height, w as usize, h as usize)
        } else {
            self.last_fault = Some(format!(
                "a {}×{} frame cannot be cropped to {w}×{h}",
                grabbed.width, grabbed.height
            ));
            self.health.faults += 1;
            return Err(dropped(&mut self.health, self.name));
        };
        self.health.frames += 1;
        Ok((rgb, grabbed.frame_id, grabbed.stamp_ns))
    }

    fn timing_now(&self) -> CameraTiming {
        CameraTiming {
            fps: self.info.fps.max(1e-3),
            exposure_ms: self.info.exposure_us * 1e-3,
        }
    }
}

impl Drop for GenicamCamera {
    fn drop(&mut self) {
        let _ = self.requests.send(Request::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl SearchCamera for GenicamCamera {
    fn timing(&self) -> CameraTiming {
        self.timing_now()
    }

    fn size(&self) -> (u32, u32) {
        self.frame_size()
    }

    fn ready_at(&self) -> RigTime {
        self.last_trigger
            .map_or(RigTime::ZERO, |t| t + self.timing_now().frame_period())
    }

    fn capture(&mut self, trigger: RigTime, pointing: &MirrorMove) -> Result<Frame, DeviceError> {
        check_ready(self.name, trigger, self.ready_at())?;
        self.last_trigger = Some(trigger);
        let (rgb, sequence, stamp) = self.next_pixels(trigger)?;
        let (width, height) = self.frame_size();
        let exposure_start = self.clock.map(trigger, stamp);
        Ok(Frame {
            width,
            height,
            rgb,
            exposure_start,
            exposure: self.timing_now().exposure(),
            gaze: pointing.position_at(exposure_start),
            sequence,
            device_time_ns: (stamp != 0).then_some(stamp),
        })
    }

    fn health(&self) -> DeviceHealth {
        self.health
    }

    fn line_triggered(&self) -> bool {
        matches!(self.settings.trigger, Trigger::Line(_))
    }
}

/// The wide camera's frames are taken when the rig asks for a panorama.
pub struct GenicamWide {
    pub camera: GenicamCamera,
    pub axis_gaze: saccade_components::Gaze,
}

impl WideCamera for GenicamWide {
    fn timing(&self) -> CameraTiming {
        self.camera.timing_now()
    }

    fn size(&self) -> (u32, u32) {
        self.camera.frame_size()
    }

    fn capture(&mut self, at: RigTime) -> Result<Frame, DeviceError> {
        // A panorama is filed at the rig time it was asked for (replays
        // look it up so); the camera's own stamp is kept with it.
        let (rgb, sequence, stamp) = self.camera.next_pixels(at)?;
        let (width, height) = self.camera.frame_size();
        Ok(Frame {
            width,
            height,
            rgb,
            exposure_start: at,
            exposure: self.camera.timing_now().exposure(),
            gaze: self.axis_gaze,
            sequence,
            device_time_ns: (stamp != 0).then_some(stamp),
        })
    }

    fn health(&self) -> DeviceHealth {
        self.camera.health
    }
}

/// The GenICam cameras Aravis sees: `(id, vendor, model, protocol, address)`.
pub fn list_cameras() -> Vec<[String; 5]> {
    let _guard = OPENING.lock().unwrap_or_else(|e| e.into_inner());
    // SAFETY: device enumeration is serialised by OPENING, the only place
    // this program touches Aravis's global device list.
    let list = unsafe { aravis::get_device_list() };
    list.into_iter()
        .map(|d| {
            let s = |c: std::ffi::CString| c.to_string_lossy().into_owned();
            [
                s(d.id),
                s(d.vendor),
                s(d.model),
                s(d.protocol),
                s(d.address),
            ]
        })
        .collect()
}
