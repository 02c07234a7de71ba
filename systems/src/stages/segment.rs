//! Map's first half: the segmenter on a fresh panorama, in the
//! background of the search (DESIGN §2). The segmentation is computed when
//! the panorama is taken (so the recording holds it beside its panorama)
//! and takes effect when the host would be done with it, which
//! [`super::map::map_panorama`] waits for. With `--first-map regions` the
//! first panorama's label map takes effect sooner, on its own: the
//! segmenter's first part, so the search can start on the regions while
//! the objects are made (`docs/timing.md`, "The first map").

use bevy_ecs::prelude::*;
use saccade_components::search::*;
use saccade_components::{HostCharge, HostCost, HostTimeMode};

/// Segments a fresh panorama and checks what the segmenter gave; the map
/// takes effect when the host would be done with it (`Panorama::pending`):
/// at once on a free host, else the end of the panorama's exposure plus the
/// segmenter's cost; and, for the first map with `--first-map regions`,
/// when its label map alone does (`Panorama::early`). A segmenter that
/// fails ends the run with its reason.
pub fn segment_panorama(
    mut pano: ResMut<Panorama>,
    mut segmenter: ResMut<ActiveSegmenter>,
    mut progress: ResMut<Progress>,
    mut charge: ResMut<HostCharge>,
    host: Res<HostCost>,
    first: FirstMapOf,
) {
    if !pano.fresh || progress.done {
        return;
    }
    pano.fresh = false;
    let Some(frame) = pano.frame.as_ref() else {
        return;
    };
    let segmenter = &mut segmenter.0;
    let checked = segmenter
        .segment(frame)
        .map_err(|e| e.to_string())
        .and_then(|mut s| {
            let dropped = s
                .check(frame.width, frame.height)
                .map_err(|e| format!("segmenter {}: {e}", segmenter.name()))?;
            Ok((s, dropped))
        });
    match checked {
        Ok((s, dropped)) => {
            progress.invalid_outputs += dropped as u64;
            let cost = host.0.segmenter(progress.stage);
            if host.0.mode() == HostTimeMode::Measured {
                charge.segmenter_ns = cost.map_or(0, |d| d.0);
            }
            let ready = cost.map_or(frame.exposure_start, |d| {
                frame.exposure_start + frame.exposure + d
            });
            pano.early = first.early(frame, host.0.label_map(progress.stage), ready);
            pano.segmentation = Some(std::sync::Arc::new(s));
            pano.pending = Some(ready);
        }
        Err(e) => {
            progress.error = Some(e);
            progress.done = true;
        }
    }
}

/// What decides whether a panorama's label map takes effect before its
/// objects: the run's `first_map`, and whether the search has a map yet.
#[derive(bevy_ecs::system::SystemParam)]
pub struct FirstMapOf<'w> {
    cfg: Res<'w, SearchConfig>,
    grid: Res<'w, PpmGrid>,
}

impl FirstMapOf<'_> {
    /// When the label map of `frame` alone takes effect: with `--first-map
    /// regions`, for the run's first map, the end of the exposure plus the
    /// label map's cost, if that is before the whole map (`ready`).
    fn early(
        &self,
        frame: &saccade_components::Frame,
        label_map: Option<saccade_components::RigDuration>,
        ready: saccade_components::RigTime,
    ) -> Option<saccade_components::RigTime> {
        let objects = self.cfg.method.uses_objects();
        if self.cfg.first_map != FirstMap::Regions || !objects || !self.grid.gaze.is_empty() {
            return None;
        }
        let at = frame.exposure_start + frame.exposure + label_map?;
        (at < ready).then_some(at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::map::map_panorama;
    use crate::stages::map::tests::world;
    use bevy_ecs::system::RunSystemOnce;
    use saccade_components::{RigClock, RigTime};

    /// The map test world, its host charged 100 ms a panorama (10 ms for
    /// the label map alone), its panorama exposed for 5 ms.
    fn charged_world() -> World {
        use saccade_components::host::ModelMeter;
        use saccade_components::{HostCosts, RigDuration};
        let mut world = world();
        world.insert_resource(HostCost(Box::new(ModelMeter {
            mode: HostTimeMode::Model,
            costs: HostCosts {
                detector_ms_per_frame: 1.0,
                segmenter_ms_per_panorama: 100.0,
                label_map_ms_per_panorama: 10.0,
                stage_ms: 1.0,
            },
        })));
        let mut pano = world.resource_mut::<Panorama>();
        pano.frame.as_mut().unwrap().exposure = RigDuration(5_000_000);
        world
    }

    #[test]
    fn a_map_takes_effect_when_the_segmenter_is_done() {
        let mut world = charged_world();
        world.run_system_once(segment_panorama).unwrap();
        let ready = RigTime(105_000_000);
        assert_eq!(world.resource::<Panorama>().pending, Some(ready));
        // The first map: the search waits for it.
        world.run_system_once(map_panorama).unwrap();
        assert_eq!(world.resource::<RigClock>().now(), ready);
        assert_eq!(world.resource::<HostCharge>().map_wait_ns, 105_000_000);
        assert_eq!(world.query::<&Region>().iter(&world).count(), 2);
        // A later one, taken at 1 s: the search goes on until 1.105 s.
        let mut pano = world.resource_mut::<Panorama>();
        pano.frame.as_mut().unwrap().exposure_start = RigTime(1_000_000_000);
        pano.fresh = true;
        world
            .resource_mut::<RigClock>()
            .advance_to(RigTime(1_000_000_000));
        world.run_system_once(segment_panorama).unwrap();
        world.run_system_once(map_panorama).unwrap();
        assert!(world.resource::<Panorama>().pending.is_some(), "not yet");
        assert_eq!(world.resource::<RigClock>().now(), RigTime(1_000_000_000));
        world
            .resource_mut::<RigClock>()
            .advance_to(RigTime(1_105_000_000));
        world.run_system_once(map_panorama).unwrap();
        assert!(world.resource::<Panorama>().pending.is_none(), "applied");
        assert_eq!(world.resource::<HostCharge>().map_wait_ns, 105_000_000);
    }

    #[test]
    fn with_first_map_regions_the_label_map_leads_and_the_objects_follow() {
        let mut world = charged_world();
        world.resource_mut::<SearchConfig>().first_map = FirstMap::Regions;
        world.run_system_once(segment_panorama).unwrap();
        // The label map at 5 + 10 ms, the whole map at 5 + 100 ms.
        let pano = world.resource::<Panorama>();
        assert_eq!(pano.early, Some(RigTime(15_000_000)));
        assert_eq!(pano.pending, Some(RigTime(105_000_000)));
        world.run_system_once(map_panorama).unwrap();
        assert_eq!(world.resource::<RigClock>().now(), RigTime(15_000_000));
        assert_eq!(world.resource::<HostCharge>().map_wait_ns, 15_000_000);
        assert_eq!(world.query::<&Region>().iter(&world).count(), 2);
        let objects = |w: &mut World| w.query::<&ObjectRegion>().iter(w).count();
        let targets = |w: &mut World| w.query::<&Target>().iter(w).count();
        assert_eq!((objects(&mut world), targets(&mut world)), (0, 0));
        // The search goes on; the objects are not waited for...
        world.run_system_once(map_panorama).unwrap();
        assert_eq!(world.resource::<RigClock>().now(), RigTime(15_000_000));
        assert_eq!(objects(&mut world), 0);
        // ...and take effect once the clock reaches them.
        world
            .resource_mut::<RigClock>()
            .advance_to(RigTime(105_000_000));
        world.run_system_once(map_panorama).unwrap();
        assert_eq!((objects(&mut world), targets(&mut world)), (1, 1));
        assert_eq!(world.resource::<HostCharge>().map_wait_ns, 15_000_000);
        // A later panorama's map has no early part.
        let mut pano = world.resource_mut::<Panorama>();
        pano.frame.as_mut().unwrap().exposure_start = RigTime(1_000_000_000);
        pano.fresh = true;
        world.run_system_once(segment_panorama).unwrap();
        assert_eq!(world.resource::<Panorama>().early, None);
    }

    #[test]
    fn a_method_without_panorama_objects_has_no_early_map() {
        let mut world = charged_world();
        let mut cfg = world.resource_mut::<SearchConfig>();
        cfg.first_map = FirstMap::Regions;
        cfg.method = Method::Rpm;
        world.run_system_once(segment_panorama).unwrap();
        assert_eq!(world.resource::<Panorama>().early, None);
        world.run_system_once(map_panorama).unwrap();
        assert_eq!(world.resource::<RigClock>().now(), RigTime(105_000_000));
    }

    #[test]
    fn a_free_host_maps_at_once_whatever_the_first_map() {
        let mut world = world();
        world.resource_mut::<SearchConfig>().first_map = FirstMap::Regions;
        world.run_system_once(segment_panorama).unwrap();
        assert_eq!(world.resource::<Panorama>().early, None);
        world.run_system_once(map_panorama).unwrap();
        assert_eq!(world.query::<&ObjectRegion>().iter(&world).count(), 1);
    }
}
