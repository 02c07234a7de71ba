//! Recordings: MCAP files a run writes and `saccade inspect` reads
//! (DESIGN §8).

pub mod inspect;
pub mod read;
pub mod record;
pub mod replay;
pub mod schemas;

use crate::sim::SceneRenderer;
use crate::vision::palette::LabelSet;
use saccade_components::{CameraTiming, FieldOfRegard, MirrorModel, SearchOptics, WideCalibration};
use serde::{Deserialize, Serialize};

pub use inspect::{ChannelCount, Inventory, inspect};
pub use record::{ImageMode, Recorder, RunDescription, record_stage};

/// The MCAP header profile of saccade recordings.
pub const PROFILE: &str = "saccade";
/// The metadata record that describes the run.
pub const RUN_METADATA: &str = "saccade.run";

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
        crate::sim::check_world(&self.field, &self.wide, &self.optics)
    }

    /// The simulated rig that renders `renderer`'s scene.
    pub fn of(renderer: &SceneRenderer) -> RigDescription {
        RigDescription {
            optics: renderer.optics,
            wide: renderer.wide.clone(),
            mirror: MirrorModel {
                limits: renderer.scene.field,
                ..Default::default()
            },
            search_timing: CameraTiming::SEARCH,
            wide_timing: CameraTiming::WIDE,
            field: renderer.scene.field,
        }
    }
}

/// The name a label set is recorded under.
pub fn label_set_name(labels: LabelSet) -> &'static str {
    match labels {
        LabelSet::Outdoor => "outdoor",
        LabelSet::Indoor => "indoor",
    }
}

/// The label set a recorded name stands for.
pub fn label_set_named(name: &str) -> Option<LabelSet> {
    [LabelSet::Outdoor, LabelSet::Indoor]
        .into_iter()
        .find(|l| label_set_name(*l) == name)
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
