//! A segment's keyframe: the search's whole state between two stages, so
//! that a segment of a long recording replays alone
//! (`docs/recording.md#segments`).
//!
//! Every stage draws its random numbers from generators seeded by the
//! search seed and the stage (DESIGN §7), so no generator state crosses a
//! stage boundary. What does is the world: the targets and their voting
//! sums, the PPM (its regions, grid and posterior), the newest panorama
//! and its segmentation, the proposal, the clocks, the stage counter and
//! budget, the devices' last state. A stage's particles do not: Sample
//! replaces them before anything reads them. The keyframe holds that
//! state exactly (floats as the shortest decimal that reads back to the
//! same `f64`), as zstd-compressed JSON in an MCAP attachment, and
//! [`Keyframe::restore`] puts it into a fresh world: a replay from it makes
//! the decisions the run made, bit for bit, which `replay --verify` of
//! every segment checks.

use super::records::{FrameRecord, SegmentationRecord};
use crate::timing::GazeTime;
use bevy_ecs::prelude::*;
use saccade_components::geometry::GazeBox;
use saccade_components::search::*;
use saccade_components::{Gaze, HostCharge, RigClock, RigTime};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Read;
use std::sync::Arc;

/// The name of a segment's keyframe attachment.
pub const KEYFRAME: &str = "saccade.keyframe";
/// Its media type: JSON, zstd-compressed.
pub const KEYFRAME_MEDIA: &str = "application/json+zstd";
/// The largest keyframe read, decompressed (a day-long run's is a few MB).
pub const KEYFRAME_LIMIT: usize = 256 << 20;

/// The search's state before a stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// The stage the segment starts at ([`Progress::stage`]).
    pub stage: u32,
    pub gazes_used: u32,
    pub invalid_outputs: u64,
    pub clock: RigTime,
    /// When the search camera can next be triggered (its last trigger and
    /// one frame period): a replay's camera starts there.
    pub camera_ready: RigTime,
    pub panorama: PanoramaState,
    pub grid: GridState,
    pub proposal: Vec<ProposalComponent>,
    pub scan: u32,
    pub next_target_id: u32,
    pub panorama_targets: Vec<(u32, GazeBox, f64)>,
    pub associations: Vec<(u32, u32)>,
    pub vacated: BTreeMap<u32, RigTime>,
    pub charge: HostCharge,
    pub gaze_time: GazeTime,
    /// In the world's order, which later stages visit them in.
    pub targets: Vec<Target>,
    pub regions: Vec<Region>,
    pub objects: Vec<ObjectState>,
    pub devices: Vec<(Device, DeviceState)>,
}

/// The newest panorama: its header (its pixels are in the segment's first
/// stage), its segmentation, and where Map stands with it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PanoramaState {
    pub frame: Option<FrameRecord>,
    pub fresh: bool,
    pub segmentation: Option<SegmentationRecord>,
    pub pending: Option<RigTime>,
    pub early: Option<RigTime>,
}

/// The PPM grid ([`PpmGrid`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GridState {
    pub gaze: Vec<Gaze>,
    pub region: Vec<u32>,
    pub prior: Vec<f64>,
    pub posterior: saccade_components::coverage::Posterior,
    pub half_cell_deg: f64,
}

/// An object sub-region ([`ObjectRegion`]), its parent named by the
/// region's index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectState {
    pub parent: u32,
    pub index: u32,
    pub centre: Gaze,
    pub radius_px: f64,
    pub radius_deg: f64,
    pub sigma_o: f64,
    pub confidence: f64,
    pub x_ro: f64,
}

impl Keyframe {
    /// The state of `world` between two stages; `camera_ready` is the
    /// search camera's (the device, not the world, knows it).
    pub fn take(world: &mut World, camera_ready: RigTime) -> Keyframe {
        let targets = world.query::<&Target>().iter(world).cloned().collect();
        let regions: Vec<(Entity, Region)> = world
            .query::<(Entity, &Region)>()
            .iter(world)
            .map(|(e, r)| (e, r.clone()))
            .collect();
        let index_of: BTreeMap<Entity, u32> = regions.iter().map(|(e, r)| (*e, r.index)).collect();
        let objects = world
            .query::<&ObjectRegion>()
            .iter(world)
            .map(|o| ObjectState {
                parent: index_of.get(&o.parent).copied().unwrap_or(u32::MAX),
                index: o.index,
                centre: o.centre,
                radius_px: o.radius_px,
                radius_deg: o.radius_deg,
                sigma_o: o.sigma_o,
                confidence: o.confidence,
                x_ro: o.x_ro,
            })
            .collect();
        let devices = world
            .query::<(&Device, &DeviceState)>()
            .iter(world)
            .map(|(d, s)| (*d, s.clone()))
            .collect();
        let progress = world.resource::<Progress>();
        let pano = world.resource::<Panorama>();
        let panorama = PanoramaState {
            frame: pano.frame.as_ref().map(FrameRecord::of),
            fresh: pano.fresh,
            segmentation: pano
                .frame
                .as_ref()
                .zip(pano.segmentation.as_deref())
                .map(|(f, s)| SegmentationRecord::of(f, s)),
            pending: pano.pending,
            early: pano.early,
        };
        let grid = world.resource::<PpmGrid>();
        let log = world.resource::<StageLog>();
        Keyframe {
            stage: progress.stage,
            gazes_used: progress.gazes_used,
            invalid_outputs: progress.invalid_outputs,
            clock: world.resource::<RigClock>().now(),
            camera_ready,
            panorama,
            grid: GridState {
                gaze: grid.gaze.to_vec(),
                region: grid.region.clone(),
                prior: grid.prior.clone(),
                posterior: grid.posterior.clone(),
                half_cell_deg: grid.half_cell_deg,
            },
            proposal: world.resource::<Proposal>().components.clone(),
            scan: world.resource::<ScanCursor>().0,
            next_target_id: log.next_target_id,
            panorama_targets: log.panorama_targets.clone(),
            associations: world.resource::<Associations>().0.clone(),
            vacated: world.resource::<Vacated>().0.clone(),
            charge: *world.resource::<HostCharge>(),
            gaze_time: *world.resource::<GazeTime>(),
            targets,
            regions: regions.into_iter().map(|(_, r)| r).collect(),
            objects,
            devices,
        }
    }

    /// Puts this state into `world`, a search built as the run's was and
    /// not yet stepped: its resources, its targets and map, its devices'
    /// state. Fails on a keyframe whose parts do not fit together.
    pub fn restore(&self, world: &mut World) -> Result<(), String> {
        self.check()?;
        let mut progress = world.resource_mut::<Progress>();
        progress.stage = self.stage;
        progress.gazes_used = self.gazes_used;
        progress.invalid_outputs = self.invalid_outputs;
        world.resource_mut::<RigClock>().advance_to(self.clock);
        let p = &self.panorama;
        let segmentation = match &p.segmentation {
            Some(s) => Some(Arc::new(s.segmentation()?)),
            None => None,
        };
        *world.resource_mut::<Panorama>() = Panorama {
            frame: p.frame.map(|f| f.with_pixels(Vec::new())),
            fresh: p.fresh,
            segmentation,
            pending: p.pending,
            early: p.early,
        };
        *world.resource_mut::<PpmGrid>() = PpmGrid {
            gaze: self.grid.gaze.clone().into(),
            region: self.grid.region.clone(),
            prior: self.grid.prior.clone(),
            posterior: self.grid.posterior.clone(),
            half_cell_deg: self.grid.half_cell_deg,
        };
        world.resource_mut::<Proposal>().components = self.proposal.clone();
        world.resource_mut::<ScanCursor>().0 = self.scan;
        let mut log = world.resource_mut::<StageLog>();
        log.next_target_id = self.next_target_id;
        log.panorama_targets = self.panorama_targets.clone();
        world.resource_mut::<Associations>().0 = self.associations.clone();
        world.resource_mut::<Vacated>().0 = self.vacated.clone();
        *world.resource_mut::<HostCharge>() = self.charge;
        *world.resource_mut::<GazeTime>() = self.gaze_time;
        for t in &self.targets {
            world.spawn(t.clone());
        }
        let mut parents = BTreeMap::new();
        for r in &self.regions {
            parents.insert(r.index, world.spawn(r.clone()).id());
        }
        for o in &self.objects {
            world.spawn(ObjectRegion {
                index: o.index,
                parent: parents[&o.parent],
                centre: o.centre,
                radius_px: o.radius_px,
                radius_deg: o.radius_deg,
                sigma_o: o.sigma_o,
                confidence: o.confidence,
                x_ro: o.x_ro,
            });
        }
        let mut devices = world.query::<(&Device, &mut DeviceState)>();
        for (d, mut s) in devices.iter_mut(world) {
            if let Some((_, kept)) = self.devices.iter().find(|(k, _)| k == d) {
                *s = kept.clone();
            }
        }
        Ok(())
    }

    /// The device state it holds for `device`.
    pub fn device(&self, device: Device) -> Option<&DeviceState> {
        self.devices
            .iter()
            .find(|(d, _)| *d == device)
            .map(|(_, s)| s)
    }

    /// Refuses parts that do not fit together (a keyframe from a file
    /// whose checksums were not written, or were forged): every index
    /// into the grid or to a region must hold.
    fn check(&self) -> Result<(), String> {
        let g = &self.grid;
        let cells = g.gaze.len();
        if g.region.len() != cells || g.prior.len() != cells {
            return Err(format!(
                "its keyframe's grid has {cells} cells, {} region indices and {} priors",
                g.region.len(),
                g.prior.len()
            ));
        }
        for (name, m) in [("prior", &g.posterior.prior), ("seen", &g.posterior.seen)] {
            if m.cols.checked_mul(m.rows) != Some(m.mass.len()) {
                return Err(format!(
                    "its keyframe's posterior {name} is {}×{} with {} cells",
                    m.cols,
                    m.rows,
                    m.mass.len()
                ));
            }
        }
        let mut indices = std::collections::BTreeSet::new();
        for r in &self.regions {
            if !indices.insert(r.index) {
                return Err(format!("its keyframe has region {} twice", r.index));
            }
            if let Some(c) = r.cells.iter().find(|&&c| c as usize >= cells) {
                return Err(format!(
                    "its keyframe's region {} has cell {c} of a grid of {cells}",
                    r.index
                ));
            }
        }
        if let Some(o) = self.objects.iter().find(|o| !indices.contains(&o.parent)) {
            return Err(format!(
                "its keyframe's object region {} belongs to region {}, which it does not hold",
                o.index, o.parent
            ));
        }
        Ok(())
    }

    /// The attachment's bytes: zstd-compressed JSON.
    pub fn encode(&self) -> Vec<u8> {
        let json = serde_json::to_vec(self).expect("a keyframe serialises");
        zstd::encode_all(json.as_slice(), 3).expect("compressing into memory")
    }

    /// A keyframe from an attachment's bytes, decompressed within
    /// [`KEYFRAME_LIMIT`].
    pub fn decode(data: &[u8]) -> Result<Keyframe, String> {
        let decoder =
            zstd::Decoder::new(data).map_err(|e| format!("its keyframe does not open: {e}"))?;
        let mut json = Vec::new();
        decoder
            .take(KEYFRAME_LIMIT as u64 + 1)
            .read_to_end(&mut json)
            .map_err(|e| format!("its keyframe does not decompress: {e}"))?;
        if json.len() > KEYFRAME_LIMIT {
            return Err(format!(
                "its keyframe decompresses to more than the {} MiB a keyframe may be",
                KEYFRAME_LIMIT >> 20
            ));
        }
        serde_json::from_slice(&json).map_err(|e| format!("its keyframe does not parse: {e}"))
    }
}
