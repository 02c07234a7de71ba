//! Map's first half: the segmenter on a fresh panorama, in the
//! background of the search (DESIGN §2). The segmentation is computed when
//! the panorama is taken (so the recording holds it beside its panorama)
//! and takes effect when the host would be done with it, which
//! [`super::map::map_panorama`] waits for.

use bevy_ecs::prelude::*;
use saccade_components::search::*;
use saccade_components::{HostCharge, HostCost, HostTimeMode};

/// Segments a fresh panorama and checks what the segmenter gave; the map
/// takes effect when the host would be done with it (`Panorama::pending`):
/// at once on a free host, else the end of the panorama's exposure plus the
/// segmenter's cost. A segmenter that fails ends the run with its reason.
pub fn segment_panorama(
    mut pano: ResMut<Panorama>,
    mut segmenter: ResMut<ActiveSegmenter>,
    mut progress: ResMut<Progress>,
    mut charge: ResMut<HostCharge>,
    host: Res<HostCost>,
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
            pano.segmentation = Some(std::sync::Arc::new(s));
            pano.pending = Some(ready);
        }
        Err(e) => {
            progress.error = Some(e);
            progress.done = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::map::map_panorama;
    use crate::stages::map::tests::world;
    use bevy_ecs::system::RunSystemOnce;
    use saccade_components::{RigClock, RigTime};

    #[test]
    fn a_map_takes_effect_when_the_segmenter_is_done() {
        use saccade_components::host::ModelMeter;
        use saccade_components::{HostCosts, RigDuration};
        let mut world = world();
        world.insert_resource(HostCost(Box::new(ModelMeter {
            mode: HostTimeMode::Model,
            costs: HostCosts {
                detector_ms_per_frame: 1.0,
                segmenter_ms_per_panorama: 100.0,
                stage_ms: 1.0,
            },
        })));
        world
            .resource_mut::<Panorama>()
            .frame
            .as_mut()
            .unwrap()
            .exposure = RigDuration(5_000_000);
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
}
