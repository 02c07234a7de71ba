//! The rig as a run describes it (DESIGN §6): the search camera's optics,
//! the wide camera's calibration, the mirror's ramp and limits, both
//! cameras' timing and the field. A recording carries it, a replay
//! rebuilds the search's timing and geometry from it, and every one that
//! enters from outside passes [`RigDescription::validate`], the one check
//! of what a rig may ask of the host.

use crate::calibration::{SearchOptics, WideCalibration};
use crate::devices::{CameraTiming, MirrorModel};
use crate::geometry::{FieldOfRegard, GazeBox};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// The rig a run used: what a replay needs to rebuild Steer's timing and the
/// geometry of gazes without the source that made the frames.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigDescription {
    pub optics: SearchOptics,
    pub wide: WideCalibration,
    pub mirror: MirrorModel,
    pub search_timing: CameraTiming,
    pub wide_timing: CameraTiming,
    pub field: FieldOfRegard,
}

impl RigDescription {
    /// The one check every description of a rig passes, wherever it comes
    /// from (a rig file, a recording, a controller's INFO): each part's own
    /// checks, then the sizes they make together (the simulated world).
    pub fn validate(&self) -> Result<(), String> {
        self.optics.validate()?;
        self.wide.validate()?;
        self.mirror.validate()?;
        self.search_timing
            .validate()
            .map_err(|e| format!("search {e}"))?;
        self.wide_timing
            .validate()
            .map_err(|e| format!("wide {e}"))?;
        self.field.validate()?;
        check_world(&self.field, &self.wide, &self.optics)
    }
}

/// The gaze box the simulator paints: the mirror's reach (the field and
/// most of a frame around it) and what the wide camera sees.
pub fn world_extent(
    field: &FieldOfRegard,
    wide: &WideCalibration,
    optics: &SearchOptics,
) -> GazeBox {
    let margin = optics.footprint(DVec2::ZERO).size().max_element() * 0.75 + 0.25;
    let reach = field.as_box().expanded(margin);
    let seen = wide.visible_gaze_box().expanded(0.25);
    GazeBox::new(reach.min.min(seen.min), reach.max.max(seen.max))
}

/// Checks the world these cameras need fits
/// [`WORLD_PIXELS_MAX`](crate::limits::WORLD_PIXELS_MAX): its
/// gaze box at the search camera's resolution. The field, the wide
/// calibration and the optics must each have passed their own checks.
pub fn check_world(
    field: &FieldOfRegard,
    wide: &WideCalibration,
    optics: &SearchOptics,
) -> Result<(), String> {
    let size = world_extent(field, wide, optics).size() / optics.alpha_deg_per_px;
    let pixels = size.x.ceil() * size.y.ceil();
    let max = crate::limits::WORLD_PIXELS_MAX;
    if pixels.is_finite() && pixels <= max as f64 {
        return Ok(());
    }
    Err(format!(
        "the field and the wide camera's view at the search camera's α = {}°/px make a world of \
         {:.0}×{:.0} pixels to simulate, more than the {} Mpx allowed; use a larger α, a smaller \
         field or a narrower wide camera",
        optics.alpha_deg_per_px,
        size.x,
        size.y,
        max >> 20
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> RigDescription {
        RigDescription {
            optics: SearchOptics::default(),
            wide: WideCalibration::default(),
            mirror: MirrorModel::default(),
            search_timing: CameraTiming::SEARCH,
            wide_timing: CameraTiming::WIDE,
            field: FieldOfRegard::default(),
        }
    }

    #[test]
    fn every_part_of_a_rig_description_is_checked() {
        assert_eq!(paper().validate(), Ok(()));
        let mut r = paper();
        r.search_timing.fps = f64::NAN;
        assert!(r.validate().unwrap_err().starts_with("search camera needs"));
        let mut r = paper();
        r.wide.width = 200_000;
        assert!(r.validate().unwrap_err().contains("200000×1200"));
        let mut r = paper();
        r.mirror.step_ms = 0.0;
        assert!(r.validate().unwrap_err().contains("step_ms"));
        // Each part fine, together a world of 13 Gpx to paint.
        let mut r = paper();
        r.optics = SearchOptics {
            width: 4096,
            height: 4,
            alpha_deg_per_px: 4e-4,
        };
        assert!(r.optics.validate().is_ok());
        assert!(r.validate().unwrap_err().contains("world"));
    }
}
