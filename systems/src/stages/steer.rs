//! Steer (mirror scheduling, DESIGN §2): the stage's gazes in the order
//! that costs the least rig time, each with its predicted trigger, and the
//! saving against the sampled order in the stage's log row.

use crate::steer::{predicted_triggers, schedule, tour_cost};
use bevy_ecs::prelude::*;
use bevy_ecs::system::SystemParam;
use glam::DVec2;
use saccade_components::search::*;
use saccade_components::{CameraTiming, Gaze, RigClock};

/// What Steer plans with: the mirror's timing, the run's config (its tour
/// search) and the clock the triggers are predicted on.
#[derive(SystemParam)]
pub struct SteerWith<'w> {
    timing: Res<'w, MirrorTiming>,
    cfg: Res<'w, SearchConfig>,
    clock: Res<'w, RigClock>,
}

/// Orders the stage's gazes to minimise rig time and predicts each trigger;
/// logs the saving against the sampled order.
pub fn steer_stage(
    with: SteerWith,
    progress: Res<Progress>,
    devices: Query<(&Device, &DeviceState)>,
    particles: Query<(Entity, &Particle)>,
    mut log: ResMut<StageLog>,
    mut commands: Commands,
) {
    let mut ps: Vec<(Entity, &Particle)> = particles.iter().collect();
    if ps.is_empty() {
        return;
    }
    ps.sort_by_key(|(_, p)| p.index);
    let start = devices
        .iter()
        .find(|(d, _)| **d == Device::Mirror)
        .and_then(|(_, s)| s.position)
        .unwrap_or(DVec2::ZERO);
    let timing = &with.timing;
    let cam = CameraTiming {
        fps: 1e9 / timing.frame_period_ns as f64,
        exposure_ms: timing.exposure_ns as f64 * 1e-6,
    };
    let gazes: Vec<Gaze> = ps.iter().map(|(_, p)| p.gaze).collect();
    let order = schedule(&timing.model, &cam, start, &gazes, with.cfg.tour);
    let sampled: Vec<usize> = (0..gazes.len()).collect();
    let before = tour_cost(&timing.model, &cam, start, &gazes, &sampled);
    let after = tour_cost(&timing.model, &cam, start, &gazes, &order);
    let predicted = predicted_triggers(&timing.model, &cam, start, &gazes, &order);
    for (rank, (&i, t)) in order.iter().zip(predicted).enumerate() {
        commands.entity(ps[i].0).insert(Visit {
            order: rank as u32,
            predicted: with.clock.now() + t,
        });
    }
    log.open(StageRow {
        stage: progress.stage,
        particles: gazes.len() as u32,
        sampled_order_s: before as f64 * 1e-9,
        scheduled_s: after as f64 * 1e-9,
        ..Default::default()
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::system::RunSystemOnce;
    use saccade_components::{MirrorModel, RigTime};

    #[test]
    fn steer_visits_the_gazes_in_a_short_tour_and_logs_the_saving() {
        let mut world = crate::testing::world(SearchConfig::default());
        world.insert_resource(MirrorTiming {
            model: MirrorModel::default(),
            frame_period_ns: 2_288_330,
            exposure_ns: 800_000,
        });
        world.spawn((
            Device::Mirror,
            DeviceState {
                health: Default::default(),
                position: Some(DVec2::ZERO),
                last_frame: None,
            },
        ));
        // Sampled back and forth across the field: 0°, 10°, 1°, 11°.
        for (index, x) in [0.0, 10.0, 1.0, 11.0].into_iter().enumerate() {
            world.spawn(Particle {
                gaze: DVec2::new(x, 0.0),
                weight: 1.0,
                stage: 0,
                sigma: DVec2::splat(0.1),
                origin: Origin::Explore,
                index: index as u32,
            });
        }
        world.run_system_once(steer_stage).unwrap();
        let mut visits: Vec<(u32, f64, RigTime)> = world
            .query::<(&Particle, &Visit)>()
            .iter(&world)
            .map(|(p, v)| (v.order, p.gaze.x, v.predicted))
            .collect();
        visits.sort_by_key(|v| v.0);
        let order: Vec<f64> = visits.iter().map(|v| v.1).collect();
        assert_eq!(order, [0.0, 1.0, 10.0, 11.0], "near to far, one sweep");
        assert!(
            visits.windows(2).all(|w| w[0].2 < w[1].2),
            "triggers in order"
        );
        let row = world.resource::<StageLog>().rows[0].clone();
        assert_eq!((row.stage, row.particles), (0, 4));
        assert!(row.scheduled_s < row.sampled_order_s, "{row:?}");
    }
}
