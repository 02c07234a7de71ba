//! The host's own work on the rig clock (DESIGN §2): the filter's planning
//! between stages, which no gaze overlaps, and the detector, which works
//! through a stage's frames while the mirror moves on and so adds only
//! what is left after the last exposure. The figures come from the run's
//! [`HostCost`] meter; what is charged goes into the stage's row.

use bevy_ecs::prelude::*;
use saccade_components::host::pipeline_end;
use saccade_components::search::*;
use saccade_components::{HostCharge, HostCost, HostTimeMode, RigClock};

/// Charges the filter's planning before the stage's first move: the
/// previous stage's refining and reweighting, this one's sampling and
/// scheduling.
pub fn charge_planning(
    host: Res<HostCost>,
    mut clock: ResMut<RigClock>,
    mut charge: ResMut<HostCharge>,
    progress: Res<Progress>,
) {
    if progress.done {
        return;
    }
    let d = host.0.planning(progress.stage);
    clock.advance_by(d);
    charge.planning_ns += d.0;
}

/// Moves the clock to when a pipelined detector is done with the stage's
/// frames ([`pipeline_end`]): each frame from the end of its exposure, in
/// visit order.
pub fn charge_detection(
    host: Res<HostCost>,
    mut clock: ResMut<RigClock>,
    mut charge: ResMut<HostCharge>,
    progress: Res<Progress>,
    particles: Query<(&Visit, &Observation)>,
) {
    let mut seen: Vec<(u32, saccade_components::RigTime)> = particles
        .iter()
        .filter_map(|(v, o)| Some((v.order, o.frame.as_ref()?)))
        .map(|(order, f)| (order, f.exposure_start + f.exposure))
        .collect();
    if seen.is_empty() {
        return;
    }
    seen.sort_unstable();
    let per_frame = host.0.detector_per_frame(progress.stage);
    host.0.detected();
    if host.0.mode() == HostTimeMode::Measured {
        charge.detector_ns_per_frame = per_frame.0;
    }
    if let Some(end) = pipeline_end(seen.into_iter().map(|(_, e)| e), per_frame) {
        charge.detection_ns += end.since(clock.now()).0;
        clock.advance_to(end);
    }
}

/// Moves what the host added to the stage into its row.
pub fn log_charge(mut charge: ResMut<HostCharge>, mut log: ResMut<StageLog>) {
    if let Some(row) = log.current_mut() {
        row.host.add(&charge);
    }
    *charge = HostCharge::default();
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::system::RunSystemOnce;
    use saccade_components::host::ModelMeter;
    use saccade_components::{Gaze, HostCosts, RigDuration, RigTime};

    fn world(detector_ms: f64) -> World {
        let mut world = World::new();
        world.insert_resource(HostCost(Box::new(ModelMeter {
            mode: HostTimeMode::Model,
            costs: HostCosts {
                detector_ms_per_frame: detector_ms,
                segmenter_ms_per_panorama: 100.0,
                label_map_ms_per_panorama: 10.0,
                stage_ms: 0.5,
            },
        })));
        world.init_resource::<RigClock>();
        world.init_resource::<HostCharge>();
        world.init_resource::<Progress>();
        world.init_resource::<StageLog>();
        world
    }

    /// Three frames exposed 0.8 ms from triggers 2.29 ms apart; the clock
    /// at the end of the last exposure.
    fn three_frames(world: &mut World) {
        for k in 0..3u64 {
            let mut frame = crate::testing::frame(4, 4, Gaze::ZERO);
            frame.exposure_start = RigTime(k * 2_290_000);
            frame.exposure = RigDuration(800_000);
            world.spawn((
                Visit {
                    order: k as u32,
                    predicted: RigTime::ZERO,
                },
                Observation {
                    trigger: frame.exposure_start,
                    frame: Some(frame),
                    pointing: None,
                    down: None,
                },
            ));
        }
        let end = RigTime(2 * 2_290_000 + 800_000);
        world.resource_mut::<RigClock>().advance_to(end);
    }

    #[test]
    fn a_detector_that_keeps_up_adds_only_its_last_frame() {
        let mut world = world(0.9);
        three_frames(&mut world);
        world.run_system_once(charge_detection).unwrap();
        assert_eq!(world.resource::<HostCharge>().detection_ns, 900_000);
        assert_eq!(
            world.resource::<RigClock>().now(),
            RigTime(5_380_000 + 900_000)
        );
    }

    #[test]
    fn a_slow_detector_sets_the_pace() {
        // 5 ms a frame: done 3 × 5 ms after the first exposure ends (0.8 ms).
        let mut world = world(5.0);
        three_frames(&mut world);
        world.run_system_once(charge_detection).unwrap();
        assert_eq!(world.resource::<RigClock>().now(), RigTime(15_800_000));
        assert_eq!(
            world.resource::<HostCharge>().detection_ns,
            15_800_000 - 5_380_000
        );
    }

    #[test]
    fn planning_is_charged_and_logged_with_the_stage() {
        let mut world = world(0.9);
        world.run_system_once(charge_planning).unwrap();
        assert_eq!(world.resource::<RigClock>().now(), RigTime(500_000));
        world.resource_mut::<StageLog>().open(StageRow::default());
        world.run_system_once(log_charge).unwrap();
        let row = &world.resource::<StageLog>().rows[0];
        assert_eq!(row.host.planning_ns, 500_000);
        assert!(world.resource::<HostCharge>().is_zero());
    }
}
