//! Opening the devices a rig file names: the mirror controller over its
//! link (with the file's patience, within the caps), GenICam cameras when
//! saccade is built with them, and what their own figures contradict in
//! the file. `sim` opens nothing: the simulator's device stands in.

use super::rig_file::{CameraEntry, MirrorEntry, RigFile};
use super::{LinkPolicy, MirrorPort, SerialMirror};
use saccade_components::{Mirror, SearchCamera, WideCamera};
use std::time::Duration;

/// The devices of a rig; `None` where the rig file says `sim`.
#[derive(Default)]
pub struct RigDevices {
    pub mirror: Option<Box<dyn Mirror>>,
    pub search_camera: Option<Box<dyn SearchCamera>>,
    pub wide_camera: Option<Box<dyn WideCamera>>,
    /// One line per device: what it is, as it reported itself.
    pub report: Vec<String>,
    /// What the devices' own figures contradict in the file.
    pub problems: Vec<String>,
}

/// Connects to the controller `entry` names, or `None` for `sim`.
pub fn open_mirror(
    entry: &MirrorEntry,
    report: &mut Vec<String>,
    problems: &mut Vec<String>,
) -> std::result::Result<Option<Box<dyn Mirror>>, String> {
    if entry.port == "sim" {
        report.push("mirror (sim): simulated".into());
        return Ok(None);
    }
    let link = MirrorPort::parse(&entry.port).and_then(|p| p.open())?;
    // Within the caps even when the file's figures are not (they are
    // reported as problems): `rig check` must not wait for hours.
    let policy = LinkPolicy {
        timeout: Duration::from_millis(
            entry
                .timeout_ms
                .clamp(1, super::rig_file::MIRROR_TIMEOUT_MS_MAX),
        ),
        attempts: entry
            .attempts
            .clamp(1, super::rig_file::MIRROR_ATTEMPTS_MAX),
        ..LinkPolicy::default()
    };
    let mirror = SerialMirror::connect(link, entry.dac, policy).map_err(|e| {
        format!(
            "the mirror controller at {} did not answer HELLO: {e} \
             (is `saccade emulate mirror` or the controller running there?)",
            entry.port
        )
    })?;
    let m = mirror.model();
    report.push(format!(
        "mirror ({}): ramp {:.4}° every {:.3} ms (+{:.3} ms settle), limits h [{:.3}, {:.3}]° v [{:.3}, {:.3}]°",
        entry.port, m.step_deg, m.step_ms, m.settle_ms, m.limits.h[0], m.limits.h[1], m.limits.v[0], m.limits.v[1]
    ));
    let (want, have) = (entry.limits, m.limits);
    let tol = entry.dac.h.resolution_deg().abs();
    if want.h[0] < have.h[0] - tol
        || want.h[1] > have.h[1] + tol
        || want.v[0] < have.v[0] - tol
        || want.v[1] > have.v[1] + tol
    {
        problems.push(format!(
            "mirror: the rig file's limits h {:?}° v {:?}° reach beyond the controller's h [{:.3}, {:.3}]° v [{:.3}, {:.3}]°",
            want.h, want.v, have.h[0], have.h[1], have.v[0], have.v[1]
        ));
    }
    Ok(Some(Box::new(mirror)))
}

#[cfg(feature = "aravis")]
mod cameras {
    use super::*;
    use crate::devices::camera::CameraSettings;
    use crate::devices::genicam::{GenicamCamera, GenicamWide};

    fn open(
        entry: &CameraEntry,
        defaults: CameraSettings,
        role: &'static str,
        report: &mut Vec<String>,
        problems: &mut Vec<String>,
    ) -> std::result::Result<GenicamCamera, String> {
        let s = entry.settings(defaults);
        let cam = GenicamCamera::open(s.clone(), role)?;
        let i = &cam.info;
        report.push(format!(
            "{role} ({}): {} {} serial {}, region {}×{}+{}+{}, {}, {:.1} fps, {:.0} µs",
            entry.id,
            i.vendor,
            i.model,
            i.serial,
            i.region[2],
            i.region[3],
            i.region[0],
            i.region[1],
            i.pixel_format,
            i.fps,
            i.exposure_us
        ));
        if let Some(r) = s.region
            && r != i.region
        {
            problems.push(format!(
                "{role}: asked for region {:?}, the camera set {:?}",
                r, i.region
            ));
        }
        let off = |a: f64, b: f64| (a - b).abs() > 0.01 * a.abs().max(1e-9);
        if off(s.fps, i.fps) {
            problems.push(format!(
                "{role}: asked for {} fps, the camera runs at {:.2} fps",
                s.fps, i.fps
            ));
        }
        if off(s.exposure_us, i.exposure_us) {
            problems.push(format!(
                "{role}: asked for {} µs exposure, the camera set {:.1} µs",
                s.exposure_us, i.exposure_us
            ));
        }
        Ok(cam)
    }

    pub fn search(
        entry: &CameraEntry,
        report: &mut Vec<String>,
        problems: &mut Vec<String>,
    ) -> std::result::Result<Box<dyn SearchCamera>, String> {
        let d = CameraSettings::search(&entry.id);
        Ok(Box::new(open(entry, d, "search camera", report, problems)?))
    }

    pub fn wide(
        entry: &CameraEntry,
        axis_gaze: glam::DVec2,
        report: &mut Vec<String>,
        problems: &mut Vec<String>,
    ) -> std::result::Result<Box<dyn WideCamera>, String> {
        let d = CameraSettings::wide(&entry.id);
        let camera = open(entry, d, "wide camera", report, problems)?;
        Ok(Box::new(GenicamWide { camera, axis_gaze }))
    }
}

#[cfg(not(feature = "aravis"))]
mod cameras {
    use super::*;

    fn none(entry: &CameraEntry) -> String {
        format!(
            "camera {:?}: this saccade was built without GenICam cameras; build it with \
             `cargo build --release --features aravis` (needs libaravis-dev)",
            entry.id
        )
    }

    pub fn search(
        entry: &CameraEntry,
        _: &mut Vec<String>,
        _: &mut Vec<String>,
    ) -> std::result::Result<Box<dyn SearchCamera>, String> {
        Err(none(entry))
    }

    pub fn wide(
        entry: &CameraEntry,
        _: glam::DVec2,
        _: &mut Vec<String>,
        _: &mut Vec<String>,
    ) -> std::result::Result<Box<dyn WideCamera>, String> {
        Err(none(entry))
    }
}

/// Opens the search camera `entry` names, or `None` for `sim`.
pub fn open_search_camera(
    entry: &CameraEntry,
    report: &mut Vec<String>,
    problems: &mut Vec<String>,
) -> std::result::Result<Option<Box<dyn SearchCamera>>, String> {
    if entry.id == "sim" {
        report.push("search camera (sim): simulated".into());
        return Ok(None);
    }
    cameras::search(entry, report, problems).map(Some)
}

/// Opens the wide camera `entry` names, or `None` for `sim`.
pub fn open_wide_camera(
    entry: &CameraEntry,
    axis_gaze: glam::DVec2,
    report: &mut Vec<String>,
    problems: &mut Vec<String>,
) -> std::result::Result<Option<Box<dyn WideCamera>>, String> {
    if entry.id == "sim" {
        report.push("wide camera (sim): simulated".into());
        return Ok(None);
    }
    cameras::wide(entry, axis_gaze, report, problems).map(Some)
}

/// Opens every device of `rig`; the first that cannot be opened is the
/// error, naming it.
pub fn open_rig(rig: &RigFile) -> std::result::Result<RigDevices, String> {
    let mut d = RigDevices::default();
    d.mirror = open_mirror(&rig.mirror, &mut d.report, &mut d.problems)?;
    d.search_camera = open_search_camera(&rig.search_camera, &mut d.report, &mut d.problems)?;
    let axis = rig.wide_calibration.axis_gaze.into();
    d.wide_camera = open_wide_camera(&rig.wide_camera, axis, &mut d.report, &mut d.problems)?;
    Ok(d)
}
