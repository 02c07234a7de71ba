//! A built search and its stages: one update of the stage schedule a
//! stage, and between two stages what a long run needs to go on for days —
//! the recording's next segment begun where one is full, and the rows a
//! continuous run keeps cut to the latest.

use crate::recording::Recorder;
use crate::schedule::StageSchedule;
use crate::timing::HostTimes;
use bevy_app::App;
use bevy_ecs::prelude::*;
use saccade_components::search::*;
use std::sync::Arc;

/// A built search, ready to run stage by stage.
pub struct Search {
    pub app: App,
    pub times: Arc<HostTimes>,
}

impl Search {
    /// Runs one stage; false once the run is over.
    pub fn step(&mut self) -> bool {
        if self.app.world().resource::<Progress>().done {
            return false;
        }
        let world = self.app.world_mut();
        world.run_schedule(StageSchedule);
        // The schedule runs without `App::update`, which would clear the
        // trackers of removed components: every despawned particle would
        // be remembered for good (a continuous run grew 160 MB an hour).
        // Nothing reads them; decisions do not change.
        world.clear_trackers();
        next_segment(world);
        if world.resource::<SearchConfig>().is_continuous() {
            keep_latest(&mut world.resource_mut::<StageLog>().rows);
            keep_latest(&mut world.resource_mut::<crate::timing::SetClock>().updates);
        }
        !world.resource::<Progress>().done
    }

    pub fn progress(&self) -> &Progress {
        self.app.world().resource::<Progress>()
    }

    pub fn log(&self) -> &StageLog {
        self.app.world().resource::<StageLog>()
    }

    /// The targets, in id order.
    pub fn targets(&mut self) -> Vec<Target> {
        let world = self.app.world_mut();
        let mut ts: Vec<Target> = world.query::<&Target>().iter(world).cloned().collect();
        ts.sort_by_key(|t| t.id);
        ts
    }

    /// Particles of the last stage, in draw order.
    pub fn particles(&mut self) -> Vec<Particle> {
        let world = self.app.world_mut();
        let mut ps: Vec<Particle> = world.query::<&Particle>().iter(world).cloned().collect();
        ps.sort_by_key(|p| p.index);
        ps
    }
}

/// Between two stages: where the recording's segment is full and the run
/// goes on, closes it and begins the next with the state the next stage
/// starts from ([`crate::recording::segments`]).
fn next_segment(world: &mut World) {
    let now = world.resource::<saccade_components::RigClock>().now();
    let due = world
        .get_resource::<Recorder>()
        .is_some_and(|r| r.segment_due(now));
    if !due || world.resource::<Progress>().done {
        return;
    }
    let ready = world
        .get_resource::<crate::source::rig::Rig>()
        .map_or(now, |rig| rig.camera.ready_at());
    let keyframe = crate::recording::keyframe::Keyframe::take(world, ready);
    world.resource::<Recorder>().begin_segment(keyframe);
}

/// Stage rows a continuous run keeps (in its log and its set clock): the
/// latest, between this many and twice as many (each under 200 bytes), so
/// that hours of stages do not pile up. 2 000 stages are about 280 s of
/// rig time.
pub const ROWS_KEPT: usize = 2_000;

/// Drops all but the latest [`ROWS_KEPT`] once there are twice as many.
/// The room for them is taken at once: a vector left to double would grow
/// in steps, which a soak run cannot tell from a leak. (The room's pages
/// are still touched only as rows are written, so resident memory rises
/// until the first 2 × [`ROWS_KEPT`] stages are done: the soak's warm-up.)
fn keep_latest<T>(rows: &mut Vec<T>) {
    if rows.capacity() <= 2 * ROWS_KEPT {
        rows.reserve_exact(2 * ROWS_KEPT + 1 - rows.len());
    }
    if rows.len() > 2 * ROWS_KEPT {
        rows.drain(..rows.len() - ROWS_KEPT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_continuous_log_keeps_the_latest_rows_in_room_taken_once() {
        let mut rows: Vec<u32> = Vec::new();
        keep_latest(&mut rows);
        let room = rows.capacity();
        assert!(room > 2 * ROWS_KEPT);
        for i in 0..(5 * ROWS_KEPT) as u32 {
            rows.push(i);
            keep_latest(&mut rows);
            assert!(rows.len() <= 2 * ROWS_KEPT);
        }
        assert_eq!(rows.capacity(), room);
        assert_eq!(*rows.last().unwrap(), 5 * ROWS_KEPT as u32 - 1);
    }
}
