//! The search's entities, resources and configuration (DESIGN §4).
//!
//! Everything the search reasons about is an entity: particles, regions and
//! their object sub-regions, targets, and the three devices. Resources hold
//! the run: its configuration, the stage counter, the gaze budget, the
//! current panorama and probability maps.

use crate::detect::Detection;
use crate::devices::{DeviceHealth, MirrorModel};
use crate::frame::Frame;
use crate::geometry::{Gaze, GazeBox};
use crate::scene::Label;
use crate::time::RigTime;
use bevy_ecs::prelude::*;
use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub use crate::method::{
    FirstMap, Method, ParticleSource, RefinePolicy, SamplerPolicy, TourSearch,
};

/// `P(T|S_r)`: how likely a target is on each label.
///
/// The defaults for cars follow the object–region co-occurrence statistics
/// of Visual Genome that the paper uses (cars are annotated on roads most
/// often, then parking and sidewalks; rarely on grass, trees or buildings,
/// never in the sky), rounded; indoor labels follow the same reasoning for
/// toy cars on a floor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Priors(pub BTreeMap<Label, f64>);

impl Default for Priors {
    fn default() -> Self {
        Priors(BTreeMap::from([
            (Label::Road, 0.85),
            (Label::Parking, 0.80),
            (Label::Sidewalk, 0.13),
            (Label::Grass, 0.03),
            (Label::Tree, 0.02),
            (Label::Water, 0.001),
            (Label::Building, 0.002),
            (Label::Sky, 0.0),
            (Label::Floor, 0.85),
            (Label::Furniture, 0.05),
            (Label::Wall, 0.0),
        ]))
    }
}

impl Priors {
    pub fn get(&self, label: Label) -> f64 {
        self.0.get(&label).copied().unwrap_or(0.0)
    }

    pub fn validate(&self) -> Result<(), String> {
        for (label, p) in &self.0 {
            if !(0.0..=1.0).contains(p) {
                return Err(format!(
                    "priors.{}: P(T|S) must be in [0, 1], found {}",
                    label.name(),
                    crate::limits::Shown(*p)
                ));
            }
        }
        if self.0.values().all(|&p| p == 0.0) {
            return Err("priors: every P(T|S) is 0, so no region could be searched".into());
        }
        Ok(())
    }
}

/// How the search runs; a resource.
#[derive(Resource, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchConfig {
    pub method: Method,
    /// Gazes to spend, stage 0 included.
    pub budget: u32,
    /// Seeds every random draw of the search.
    pub seed: u64,
    /// Particles of stage 0 and of each later stage.
    pub first_stage: u32,
    pub stage_size: u32,
    /// Share of a later stage drawn from the map rather than around targets.
    pub exploration: f64,
    /// The paper's `r` (sub-region radius per unit σ_o, wide pixels): 50.
    pub r: f64,
    /// The paper's σ_t of variance voting: 0.025.
    pub sigma_t: f64,
    /// Detections below this score are ignored.
    pub min_score: f64,
    /// How often the wide camera's panorama is re-mapped, rig seconds.
    pub panorama_period_s: f64,
    pub priors: Priors,
    /// How the rig clock charges the host's work (DESIGN §2). A recorded
    /// config without it was made before the host was charged.
    #[serde(default = "crate::host::HostTime::uncharged")]
    pub host_time: crate::host::HostTime,
    /// Travel-aware search (`--travel-aware`): a stage's long mirror hops
    /// carry gazes of their own, placed on the way where the posterior's
    /// unseen mass is (probability searching only;
    /// `saccade_systems::travel`). Off by default: it gains rig time, not
    /// recall at a budget of gazes (`docs/timing.md`).
    #[serde(default)]
    pub travel_aware: bool,
    /// How Steer improves a stage's tour. A recorded config without it
    /// was made with 2-opt alone, and replays so.
    #[serde(default = "TourSearch::two_opt")]
    pub tour: TourSearch,
    /// What the search starts from while its first map is made
    /// (`--first-map`). A recorded config without it waited, and replays
    /// so.
    #[serde(default)]
    pub first_map: FirstMap,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig {
            method: Method::PpmPs,
            budget: 400,
            seed: 0,
            first_stage: 64,
            stage_size: 40,
            exploration: 0.1,
            r: 50.0,
            sigma_t: 0.025,
            min_score: 0.2,
            panorama_period_s: 1.0,
            priors: Priors::default(),
            host_time: crate::host::HostTime::default(),
            travel_aware: false,
            tour: TourSearch::default(),
            first_map: FirstMap::default(),
        }
    }
}

impl SearchConfig {
    /// The budget of a continuous run: no end but a signal.
    pub const CONTINUOUS: u32 = u32::MAX;

    /// A run without a gaze budget (`saccade run --continuous`).
    pub fn is_continuous(&self) -> bool {
        self.budget == Self::CONTINUOUS
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.budget == 0 {
            return Err("--budget must be at least 1 gaze".into());
        }
        let max = crate::limits::STAGE_PARTICLES_MAX;
        if !((1..=max).contains(&self.first_stage) && (1..=max).contains(&self.stage_size)) {
            return Err(format!(
                "first_stage and stage_size must be 1 to {max}, found {} and {}",
                self.first_stage, self.stage_size
            ));
        }
        for (what, x) in [
            ("exploration", self.exploration),
            ("min_score", self.min_score),
        ] {
            if !(0.0..=1.0).contains(&x) {
                return Err(format!(
                    "{what} must be in [0, 1], found {}",
                    crate::limits::Shown(x)
                ));
            }
        }
        crate::limits::positive("r", self.r, 1.0e4)?;
        crate::limits::positive("sigma_t", self.sigma_t, 10.0)?;
        if !(1e-3..=1e6).contains(&self.panorama_period_s) {
            return Err(format!(
                "panorama_period_s must be 0.001 to 1000000 s, found {}",
                crate::limits::Shown(self.panorama_period_s)
            ));
        }
        self.host_time.validate()?;
        if self.first_map == FirstMap::Regions
            && self.host_time.mode == crate::host::HostTimeMode::Measured
        {
            return Err(
                "--first-map regions needs the label map's own time, which --host-time \
                 measured does not take apart from the segmenter's; use --host-time model (a rig \
                 file's [host_time] can set label_map_ms_per_panorama) or --first-map wait"
                    .into(),
            );
        }
        self.priors.validate()
    }
}

/// Where a particle was drawn from (regions and objects by their index in
/// the map, which is stable across runs, unlike entity ids).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Origin {
    /// The remainder `S_rm` of a region.
    Region(u32),
    /// An object sub-region `S_ro`.
    Object(u32),
    /// The proposal around a retained particle of the previous stage.
    Proposal,
    /// The exploration share (map or uniform).
    Explore,
    /// A gaze on a long hop of the tour (travel-aware search).
    Route,
    /// A systematic scan position.
    Scan,
}

/// A particle: one gaze of one stage.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct Particle {
    pub gaze: Gaze,
    pub weight: f64,
    pub stage: u32,
    /// Spread (degrees per axis) of its children in the next stage.
    pub sigma: DVec2,
    pub origin: Origin,
    /// Order of drawing within the stage (stable tie-break).
    pub index: u32,
}

/// Where a particle sits in the stage's visit order, set by Steer.
#[derive(Component, Clone, Copy, Debug, PartialEq)]
pub struct Visit {
    pub order: u32,
    /// Predicted trigger time under the mirror model.
    pub predicted: RigTime,
}

/// The frame a particle's gaze produced (none if it was dropped).
#[derive(Component, Clone, Debug)]
pub struct Observation {
    pub trigger: RigTime,
    pub frame: Option<Frame>,
    /// The mirror's move, or none if the command was refused.
    pub pointing: Option<crate::MirrorMove>,
    /// The error of a device that went down at this gaze, ending the run.
    pub down: Option<String>,
}

/// The detector's output on a particle's frame, in search pixels.
#[derive(Component, Clone, Debug, Default)]
pub struct Detections(pub Vec<Detection>);

/// A segmented region `S_r`.
#[derive(Component, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Region {
    pub index: u32,
    pub label: Label,
    /// Cells (indices into the PPM grid) of the region.
    pub cells: Vec<u32>,
    /// `P(S_r)`: share of the reachable panorama.
    pub p_area: f64,
    /// `P(T|S_r)`.
    pub prior: f64,
    /// `F(S_r, T)`.
    pub f: f64,
    /// `x_r`, `x_rm` of stage 0.
    pub x_r: f64,
    pub x_rm: f64,
}

/// An object sub-region `S_ro` around a panorama object in region `parent`.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct ObjectRegion {
    pub index: u32,
    pub parent: Entity,
    pub centre: Gaze,
    /// Radius `r·σ_o` in wide pixels, and in gaze degrees.
    pub radius_px: f64,
    pub radius_deg: f64,
    pub sigma_o: f64,
    pub confidence: f64,
    /// `x_ro` of stage 0.
    pub x_ro: f64,
}

/// A target the search has found.
#[derive(Component, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Target {
    pub id: u32,
    /// Refined gaze box at `last_seen`.
    pub bbox: GazeBox,
    /// The best score any look gave it (the panorama's confidence before
    /// the first), halved by each frame that should have seen it and did
    /// not.
    pub confidence: f64,
    /// Uncertainty of the box centre, degrees per axis.
    pub sigma: DVec2,
    /// `sigma` when the target was first found, before any voting or later
    /// observation refined it (an evaluation figure; not recorded).
    pub first_sigma: DVec2,
    pub first_seen: RigTime,
    pub last_seen: RigTime,
    pub observations: u32,
    /// Estimated motion, degrees per second.
    pub velocity: DVec2,
    /// First found in the panorama (before any gaze).
    pub from_panorama: bool,
    /// Search-pixel offset of its centre from the frame centre in its last
    /// gazed observation.
    pub last_offset_px: Option<DVec2>,
}

/// How fast a target's output score falls with its centre σ, per degree.
pub const SCORE_PER_SIGMA_DEG: f64 = 10.0;

impl Target {
    /// The score outputs are ranked by (and AP is measured on): how sure
    /// the search is that the target is real, discounted by how loosely its
    /// box is placed, `confidence / (1 + 10 °⁻¹ · max σ)`. A box whose
    /// centre is 0.1° (12 search px) uncertain counts half: it is less
    /// likely to overlap the object well. The rate was chosen on scene seeds
    /// 100–107, away from the report seeds.
    pub fn output_score(&self) -> f64 {
        self.confidence / (1.0 + SCORE_PER_SIGMA_DEG * self.sigma.max_element().max(0.0))
    }

    /// Where its box is expected at `t`.
    pub fn predicted_box(&self, t: RigTime) -> GazeBox {
        let dt = (t.0 as f64 - self.last_seen.0 as f64) * 1e-9;
        let shift = self.velocity * dt;
        GazeBox::new(self.bbox.min + shift, self.bbox.max + shift)
    }
}

/// Which device an entity stands for.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Device {
    Mirror,
    SearchCamera,
    WideCamera,
}

/// A device's last known state.
#[derive(Component, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeviceState {
    pub health: DeviceHealth,
    /// The mirror's angle, or the camera's last frame number.
    pub position: Option<Gaze>,
    pub last_frame: Option<u64>,
}

/// The mirror's timing model, for Steer.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct MirrorTiming {
    pub model: MirrorModel,
    pub frame_period_ns: u64,
    pub exposure_ns: u64,
}

/// The stage counter and the budget.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Progress {
    pub stage: u32,
    pub gazes_used: u32,
    pub done: bool,
    /// Why the run stopped early, if it did.
    pub error: Option<String>,
    /// Detections and panorama objects dropped because a model gave
    /// numbers the search cannot use (not finite, a score outside [0, 1]).
    pub invalid_outputs: u64,
}

/// The newest panorama, whether Map has used it, and what the segmenter
/// made of it.
#[derive(Resource, Clone, Debug, Default)]
pub struct Panorama {
    pub frame: Option<Frame>,
    pub fresh: bool,
    /// The checked segmentation of `frame`, once Map has used it: the
    /// recorder writes it, so that a replay from recorded detections can
    /// stand it in for the segmenter.
    pub segmentation: Option<std::sync::Arc<crate::segment::Segmentation>>,
    /// When `segmentation` takes effect: the rig time its computation ends
    /// (DESIGN §2); none once Map has applied it. The search goes on with
    /// the map it has meanwhile, and no panorama is taken while one waits.
    pub pending: Option<RigTime>,
    /// With `--first-map regions`, when the first panorama's label map
    /// alone takes effect, before its objects (`pending`); none once Map
    /// has applied it, and for every later panorama.
    pub early: Option<RigTime>,
}

/// The rig's fixed geometry: the search camera's optics, the wide camera's
/// calibration and the mirror's field.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct RigGeometry {
    pub optics: crate::calibration::SearchOptics,
    pub wide: crate::calibration::WideCalibration,
    pub field: crate::geometry::FieldOfRegard,
}

/// The map the search samples from: one cell per 4×4 wide pixels inside the
/// mirror's field, with the stage-0 mass (`F(S_r,T)` spread over the
/// region, plus object sub-regions) and, for probability searching, a
/// posterior mass that gazes which found nothing lower.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct PpmGrid {
    /// Gaze of each cell's centre (fixed for a run, so shared, not copied).
    pub gaze: std::sync::Arc<[Gaze]>,
    /// Region index of each cell.
    pub region: Vec<u32>,
    pub prior: Vec<f64>,
    /// The posterior the coverage planner draws from: the regions'
    /// density binned on a square gaze grid, lowered where gazes looked.
    pub posterior: crate::coverage::Posterior,
    /// Half the cell's side, degrees (for jitter).
    pub half_cell_deg: f64,
}

/// The proposal for the next stage: the retained particles.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Proposal {
    pub components: Vec<ProposalComponent>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProposalComponent {
    pub gaze: Gaze,
    pub weight: f64,
    pub sigma: DVec2,
    pub target: u32,
}

/// Which particle fed which target this stage (particle index, target
/// id): Refine's associations, for Reweight.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Associations(pub Vec<(u32, u32)>);

/// Targets the latest panorama showed had left their place (no panorama
/// box held them), by id, with that panorama's time.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Vacated(pub BTreeMap<u32, RigTime>);

/// The systematic scan's next position.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq)]
pub struct ScanCursor(pub u32);

/// What one stage did, for the summary and the recording.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct StageRow {
    pub stage: u32,
    pub particles: u32,
    pub detections: u32,
    pub targets: u32,
    pub rig_time_s: f64,
    /// Rig time of the stage's gazes in the sampled order and as scheduled.
    pub sampled_order_s: f64,
    pub scheduled_s: f64,
    /// Recall after the stage, where ground truth is known (left out of
    /// the JSON where it is not: a viewer's schema reader takes no null).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recall: Option<f64>,
    /// Rig time the host's work added to the stage.
    #[serde(default, skip_serializing_if = "crate::host::HostCharge::is_zero")]
    pub host: crate::host::HostCharge,
}

/// The run's log of stages.
///
/// A stage's row is opened by Steer (`open`), which knows the stage's gazes
/// and their tour, and filled in by the sets that run after it in the same
/// stage (`current_mut`): Refine its detections, Reweight its targets and
/// rig time, the scorer its recall. The order is the schedule's, so the row
/// is complete when the recorder reads it after Reweight.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct StageLog {
    pub rows: Vec<StageRow>,
    pub next_target_id: u32,
    pub panorama_targets: Vec<(u32, GazeBox, f64)>,
}

impl StageLog {
    /// Opens the row of a new stage.
    pub fn open(&mut self, row: StageRow) {
        self.rows.push(row);
    }

    /// The row of the stage in progress (none before Steer's first).
    pub fn current_mut(&mut self) -> Option<&mut StageRow> {
        self.rows.last_mut()
    }
}

/// The active detector, on its worker thread ([`crate::worker`]): Acquire
/// hands it each frame as it is exposed, Detect collects the answers.
#[derive(Resource)]
pub struct ActiveDetector(pub crate::worker::DetectorWorker);

impl ActiveDetector {
    pub fn new(detector: Box<dyn crate::detect::Detector>) -> ActiveDetector {
        ActiveDetector(crate::worker::DetectorWorker::new(detector))
    }
}

/// Whether the active detector's σ is its own estimate (a variance head
/// trained with its boxes, `Detector::learned_sigma`). Only such a σ says
/// that a look is placed well enough for Map and Refine to follow a target
/// that moved on to it; a hand rule's or a fallback's σ does not, and a
/// detector that misses often would move targets onto other cars.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LearnedSigma(pub bool);

/// The active segmenter.
#[derive(Resource)]
pub struct ActiveSegmenter(pub Box<dyn crate::segment::Segmenter>);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_recorded_before_or_opt_replays_with_2_opt_alone() {
        let new = SearchConfig::default();
        assert_eq!(new.tour, TourSearch::OrOpt, "new runs use Or-opt");
        let json = serde_json::to_value(&new).unwrap();
        assert_eq!(json["tour"], "or-opt");
        let back: SearchConfig = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(back, new);
        let mut old = json;
        old.as_object_mut().unwrap().remove("tour");
        let old: SearchConfig = serde_json::from_value(old).unwrap();
        assert_eq!(old.tour, TourSearch::TwoOpt);
    }

    #[test]
    fn a_config_recorded_before_first_map_waited_for_it() {
        let mut cfg = SearchConfig {
            first_map: FirstMap::Regions,
            ..Default::default()
        };
        let mut json = serde_json::to_value(&cfg).unwrap();
        assert_eq!(json["first_map"], "regions");
        assert_eq!(
            serde_json::from_value::<SearchConfig>(json.clone()).unwrap(),
            cfg
        );
        json.as_object_mut().unwrap().remove("first_map");
        cfg = serde_json::from_value(json).unwrap();
        assert_eq!(cfg.first_map, FirstMap::Wait);
        assert_eq!(SearchConfig::default().first_map, FirstMap::Wait);
        // Measured host time cannot time the label map apart.
        cfg.first_map = FirstMap::Regions;
        cfg.host_time.mode = crate::host::HostTimeMode::Measured;
        assert!(cfg.validate().unwrap_err().contains("--first-map regions"));
    }

    #[test]
    fn output_score_discounts_a_loosely_placed_box() {
        let t = Target {
            id: 1,
            bbox: GazeBox::new(DVec2::ZERO, DVec2::ONE),
            confidence: 0.9,
            sigma: DVec2::new(0.02, 0.05),
            first_sigma: DVec2::ZERO,
            first_seen: RigTime::ZERO,
            last_seen: RigTime::ZERO,
            observations: 2,
            velocity: DVec2::ZERO,
            from_panorama: false,
            last_offset_px: None,
        };
        // 0.9 / (1 + 10 · 0.05) = 0.6
        assert!((t.output_score() - 0.6).abs() < 1e-12);
    }
}
