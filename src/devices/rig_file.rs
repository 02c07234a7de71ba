//! Rig files (`rig.toml`): which cameras and mirror controller the rig
//! has, how they are set up, and its calibration (wide px ↔ gaze, gaze ↔
//! DAC). `saccade rig check` opens every device a file names and says in
//! words what is wrong; `saccade run --rig` runs on those devices.
//!
//! A device named `sim` is the simulator's, so one file can mix real and
//! simulated devices (a real mirror in front of simulated cameras, say).

use super::camera::{CameraSettings, Trigger, parse_trigger};
use crate::models::costs::HostCostFigures;
use saccade_components::calibration::MirrorDac;
use saccade_components::{FieldOfRegard, SearchOptics, WideCalibration};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A camera of the rig; unset fields take the role's defaults (the
/// paper's cameras).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraEntry {
    /// `sim`, or a GenICam name, serial number or IP address.
    pub id: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub region: Option<[u32; 4]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub crop: Option<[u32; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixel_format: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
    /// `software`, `free-run` or `line:NAME` (a hardware trigger input).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trigger: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timeout_ms: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub packet_size: Option<u32>,
}

/// The longest wait for one controller reply a rig file may set, ms.
pub const MIRROR_TIMEOUT_MS_MAX: u64 = 1_000;
/// The most sends of one request a rig file may set.
pub const MIRROR_ATTEMPTS_MAX: u32 = 10;
/// The longest wait for one camera frame a rig file may set, ms.
pub const CAMERA_TIMEOUT_MS_MAX: u64 = 10_000;

/// The mirror controller and its DAC.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MirrorEntry {
    /// `sim`, `serial:PATH[@BAUD]` or `tcp:HOST:PORT`.
    pub port: String,
    pub timeout_ms: u64,
    pub attempts: u32,
    /// Gazes the search may use; must lie inside the controller's limits.
    pub limits: FieldOfRegard,
    pub dac: MirrorDac,
}

impl Default for MirrorEntry {
    fn default() -> Self {
        MirrorEntry {
            port: "sim".into(),
            timeout_ms: 50,
            attempts: 4,
            limits: FieldOfRegard::default(),
            dac: MirrorDac::default(),
        }
    }
}

/// A whole rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigFile {
    pub search_camera: CameraEntry,
    pub wide_camera: CameraEntry,
    pub mirror: MirrorEntry,
    pub wide_calibration: WideCalibration,
    pub search_optics: SearchOptics,
    /// This rig's host: the cost model's figures (`--host-time model`),
    /// each in place of the built-in one for the run's models.
    #[serde(skip_serializing_if = "is_default")]
    pub host_time: HostCostFigures,
}

fn is_default(f: &HostCostFigures) -> bool {
    *f == HostCostFigures::default()
}

impl Default for RigFile {
    fn default() -> Self {
        let sim = CameraEntry {
            id: "sim".into(),
            ..Default::default()
        };
        RigFile {
            search_camera: sim.clone(),
            wide_camera: sim,
            mirror: MirrorEntry::default(),
            wide_calibration: WideCalibration::default(),
            search_optics: SearchOptics::default(),
            host_time: HostCostFigures::default(),
        }
    }
}

impl RigFile {
    pub fn load(path: &Path) -> Result<RigFile, String> {
        let text = crate::files::read_text(path, crate::files::FileKind::Rig)
            .map_err(|e| format!("rig file {}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| {
            format!(
                "rig file {}: {} (`saccade rig default` prints a complete one)",
                path.display(),
                e.message().trim()
            )
        })
    }

    /// What is wrong with the file itself, before any device is opened:
    /// the checks every rig description passes (the optics, the wide
    /// calibration, the field and the world they make), then what only a
    /// file can get wrong.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        let mut check = |r: Result<(), String>| {
            if let Err(e) = r {
                out.push(e);
            }
        };
        let wide = self.wide_calibration.validate();
        let optics = self.search_optics.validate();
        let limits = self.mirror.limits.validate();
        if wide.is_ok() && optics.is_ok() && limits.is_ok() {
            check(saccade_components::rig::check_world(
                &self.mirror.limits,
                &self.wide_calibration,
                &self.search_optics,
            ));
        }
        check(wide);
        check(optics);
        check(limits);
        check(self.mirror.dac.validate());
        check(
            self.host_time
                .over(crate::models::costs::host_costs("", ""))
                .validate(),
        );
        let lim = self.mirror.limits;
        for (h, v) in [(lim.h[0], lim.v[0]), (lim.h[1], lim.v[1])] {
            if self.mirror.dac.codes(glam::DVec2::new(h, v)).is_none() {
                check(Err(format!(
                    "mirror limit ({h}°, {v}°) lies outside the DAC's span ({:.3}° to {:.3}° horizontally, {:.3}° to {:.3}° vertically)",
                    self.mirror.dac.h.degrees(0),
                    self.mirror
                        .dac
                        .h
                        .degrees(self.mirror.dac.h.top_code() as u16),
                    self.mirror.dac.v.degrees(0),
                    self.mirror
                        .dac
                        .v
                        .degrees(self.mirror.dac.v.top_code() as u16)
                )));
            }
        }
        let (t, a) = (self.mirror.timeout_ms, self.mirror.attempts);
        if !(1..=MIRROR_TIMEOUT_MS_MAX).contains(&t) || !(1..=MIRROR_ATTEMPTS_MAX).contains(&a) {
            check(Err(format!(
                "mirror timeout_ms must be 1 to {MIRROR_TIMEOUT_MS_MAX} and attempts 1 to \
                 {MIRROR_ATTEMPTS_MAX}, found {t} and {a}"
            )));
        }
        let (sw, sh) = (self.search_optics.width, self.search_optics.height);
        if let Some(size) = frame_size(&self.search_camera)
            && size != [sw, sh]
        {
            check(Err(format!(
                "the search camera's frames are {}×{} but search_optics says {sw}×{sh}",
                size[0], size[1]
            )));
        }
        let (ww, wh) = (self.wide_calibration.width, self.wide_calibration.height);
        if let Some(size) = frame_size(&self.wide_camera)
            && size != [ww, wh]
        {
            check(Err(format!(
                "the wide camera's frames are {}×{} but wide_calibration says {ww}×{wh}",
                size[0], size[1]
            )));
        }
        for (role, c) in [
            ("search camera", &self.search_camera),
            ("wide camera", &self.wide_camera),
        ] {
            if let Some(t) = &c.trigger
                && parse_trigger(t).is_none()
            {
                check(Err(format!(
                    "{role}: trigger {t:?}; use software, free-run or line:NAME"
                )));
            }
            check(c.validate(role));
            if let (Some(fps), Some(e)) = (c.fps, c.exposure_us)
                && !(fps > 0.0 && e > 0.0 && e * 1e-6 <= 1.0 / fps)
            {
                check(Err(format!(
                    "{role}: an exposure of {e} µs does not fit a frame period at {fps} fps"
                )));
            }
        }
        // The controller's trigger output is wired to the search camera.
        if let Some(name) = trigger_line(&self.search_camera)
            && self.mirror.port == "sim"
        {
            check(Err(format!(
                "search camera: trigger line:{name} needs a mirror controller to pulse it; set \
                 [mirror] port = \"serial:PATH\" or \"tcp:HOST:PORT\" (or pass --mirror), or \
                 use a software trigger"
            )));
        }
        if let Some(name) = trigger_line(&self.wide_camera) {
            check(Err(format!(
                "wide camera: trigger line:{name}, but the mirror controller's trigger output \
                 drives the search camera; use software or free-run"
            )));
        }
        out
    }
}

impl CameraEntry {
    /// Checks what sizes the camera's buffers and waits: region, crop,
    /// frame rate, exposure and timeout within the caps.
    fn validate(&self, role: &str) -> Result<(), String> {
        use saccade_components::limits::{FPS_MAX, WIDE_PIXELS_MAX, WIDE_SIDE_MAX, positive};
        for (what, size) in [
            ("region", self.region.map(|r| [r[2], r[3]])),
            ("crop", self.crop),
        ] {
            if let Some([w, h]) = size {
                saccade_components::limits::image_size(
                    &format!("{role}: {what}"),
                    w,
                    h,
                    WIDE_SIDE_MAX,
                    WIDE_PIXELS_MAX,
                )?;
            }
        }
        if let Some(fps) = self.fps {
            positive(&format!("{role}: fps"), fps, FPS_MAX)?;
        }
        if let Some(e) = self.exposure_us {
            positive(&format!("{role}: exposure_us"), e, 1e7)?;
        }
        if let Some(t) = self.timeout_ms
            && !(1..=CAMERA_TIMEOUT_MS_MAX).contains(&t)
        {
            return Err(format!(
                "{role}: timeout_ms must be 1 to {CAMERA_TIMEOUT_MS_MAX}, found {t}"
            ));
        }
        Ok(())
    }
}

/// The input a camera entry is triggered on, if a line.
fn trigger_line(c: &CameraEntry) -> Option<String> {
    match c.trigger.as_deref().and_then(parse_trigger) {
        Some(Trigger::Line(name)) => Some(name),
        _ => None,
    }
}

/// The frames a camera entry produces, where the file says.
fn frame_size(c: &CameraEntry) -> Option<[u32; 2]> {
    c.crop.or(c.region.map(|r| [r[2], r[3]]))
}

impl CameraEntry {
    /// The driver's settings: the role's defaults with the file's fields.
    pub fn settings(&self, defaults: CameraSettings) -> CameraSettings {
        let d = defaults;
        CameraSettings {
            id: self.id.clone(),
            region: self.region.or(d.region),
            crop: self
                .crop
                .or(if self.region.is_some() { None } else { d.crop }),
            pixel_format: self.pixel_format.clone().unwrap_or(d.pixel_format),
            exposure_us: self.exposure_us.unwrap_or(d.exposure_us),
            fps: self.fps.unwrap_or(d.fps),
            trigger: self
                .trigger
                .as_deref()
                .and_then(parse_trigger)
                .unwrap_or(d.trigger),
            buffers: d.buffers,
            timeout: self
                .timeout_ms
                .map_or(d.timeout, std::time::Duration::from_millis),
            packet_size: self.packet_size.or(d.packet_size),
            packet_resend: d.packet_resend,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_rig_is_the_simulated_paper_rig_and_reads_back() {
        let rig = RigFile::default();
        assert!(rig.problems().is_empty(), "{:?}", rig.problems());
        let text = toml::to_string(&rig).unwrap();
        assert_eq!(toml::from_str::<RigFile>(&text).unwrap(), rig);
    }

    #[test]
    fn sizes_that_disagree_with_the_calibration_are_problems() {
        let mut rig = RigFile::default();
        rig.search_camera.region = Some([0, 0, 264, 224]);
        rig.wide_camera.crop = Some([1280, 1024]);
        rig.mirror.limits.h = [-25.0, 20.0];
        rig.search_camera.trigger = Some("sometimes".into());
        let p = rig.problems().join("\n");
        assert!(
            p.contains("search camera's frames are 264×224 but search_optics says 224×224"),
            "{p}"
        );
        assert!(p.contains("wide camera's frames are 1280×1024"), "{p}");
        assert!(p.contains("outside the DAC's span"), "{p}");
        assert!(p.contains("trigger \"sometimes\""), "{p}");
        rig.search_camera.crop = Some([224, 224]);
        assert!(!rig.problems().join("\n").contains("search_optics"));
    }

    #[test]
    fn a_line_trigger_needs_a_controller_to_pulse_it() {
        let mut rig = RigFile::default();
        rig.search_camera.trigger = Some("line:Line1".into());
        let p = rig.problems().join("; ");
        assert!(
            p.contains("line:Line1 needs a mirror controller") && p.contains("--mirror"),
            "{p}"
        );
        rig.mirror.port = "tcp:127.0.0.1:7000".into();
        assert!(rig.problems().is_empty(), "{:?}", rig.problems());
        rig.wide_camera.trigger = Some("line:Line2".into());
        let p = rig.problems().join("; ");
        assert!(p.contains("wide camera: trigger line:Line2"), "{p}");
    }

    #[test]
    fn triggers_are_named_in_words() {
        assert_eq!(parse_trigger("software"), Some(Trigger::Software));
        assert_eq!(
            parse_trigger("line:Line1"),
            Some(Trigger::Line("Line1".into()))
        );
        assert_eq!(parse_trigger("line:"), None);
    }

    #[test]
    fn an_unknown_field_names_itself() {
        let e = toml::from_str::<RigFile>("[mirror]\nprot = \"sim\"\n").unwrap_err();
        assert!(e.message().contains("prot"), "{}", e.message());
    }
}
