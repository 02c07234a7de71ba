//! The stage schedule (DESIGN §5): one update of [`StageSchedule`] is one
//! particle-filter stage. Its system sets run chained (Capture → Map →
//! Sample → Steer → Acquire → Detect → Refine → Reweight → Record) on the
//! single-threaded executor, and the schedule refuses to build if any two
//! systems could run in either order. [`SearchCorePlugin`] holds what every
//! method shares; [`MethodPlugin`] what tells one from another, as data
//! ([`Method::policies`]).

use crate::timing::{GazeTime, SetClock, account_gazes, open_set_clock, stamp_set};
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{LogLevel, ScheduleBuildSettings, ScheduleLabel, SingleThreadedExecutor};
use saccade_components::search::*;
use saccade_components::{HostCharge, HostCost, RigClock};
use saccade_systems::stages::{
    StageSet, charge_detection, charge_planning, detect_stage, forget_targets, log_charge,
    map_panorama, refine_stage, reweight_stage, sample_stage, segment_panorama, steer_stage,
};
use std::sync::Arc;

/// The schedule one update of which is one stage.
#[derive(ScheduleLabel, Debug, Clone, PartialEq, Eq, Hash)]
pub struct StageSchedule;

/// Resources, the chained sets and the method-independent systems.
pub struct SearchCorePlugin;

impl Plugin for SearchCorePlugin {
    fn build(&self, app: &mut App) {
        let mut schedule = Schedule::new(StageSchedule);
        schedule.set_executor(SingleThreadedExecutor::new());
        schedule.set_build_settings(ScheduleBuildSettings {
            ambiguity_detection: LogLevel::Error,
            ..Default::default()
        });
        app.add_schedule(schedule);
        for pair in StageSet::ORDER.windows(2) {
            app.configure_sets(StageSchedule, pair[0].before(pair[1]));
        }
        let steps = [RecordStep::Score, RecordStep::Write, RecordStep::Check];
        for step in steps {
            app.configure_sets(StageSchedule, step.in_set(StageSet::Record));
        }
        for pair in steps.windows(2) {
            app.configure_sets(StageSchedule, pair[0].before(pair[1]));
        }
        app.init_resource::<Progress>()
            .init_resource::<Panorama>()
            .init_resource::<PpmGrid>()
            .init_resource::<Proposal>()
            .init_resource::<ScanCursor>()
            .init_resource::<StageLog>()
            .init_resource::<Associations>()
            .init_resource::<Vacated>()
            .init_resource::<LearnedSigma>()
            .init_resource::<RigClock>()
            .init_resource::<HostCharge>()
            .init_resource::<HostCost>()
            .init_resource::<SetClock>()
            .init_resource::<GazeTime>();
        add_set_clock(app);
        app.add_systems(StageSchedule, account_gazes.in_set(RecordStep::Score));
        app.add_systems(StageSchedule, sample_stage.in_set(StageSet::Sample))
            .add_systems(
                StageSchedule,
                (charge_planning, steer_stage)
                    .chain()
                    .in_set(StageSet::Steer),
            )
            .add_systems(
                StageSchedule,
                (detect_stage, charge_detection)
                    .chain()
                    .in_set(StageSet::Detect),
            )
            .add_systems(StageSchedule, refine_stage.in_set(StageSet::Refine))
            .add_systems(StageSchedule, reweight_stage.in_set(StageSet::Reweight))
            .add_systems(
                StageSchedule,
                (forget_targets, log_charge)
                    .chain()
                    .in_set(StageSet::Reweight)
                    .after(reweight_stage),
            );
    }
}

/// Stamps around every set, for the host time each set takes.
fn add_set_clock(app: &mut App) {
    let o = StageSet::ORDER;
    app.add_systems(
        StageSchedule,
        (
            open_set_clock.before(o[0]),
            stamp_set::<0>.after(o[0]).before(o[1]),
            stamp_set::<1>.after(o[1]).before(o[2]),
            stamp_set::<2>.after(o[2]).before(o[3]),
            stamp_set::<3>.after(o[3]).before(o[4]),
            stamp_set::<4>.after(o[4]).before(o[5]),
            stamp_set::<5>.after(o[5]).before(o[6]),
            stamp_set::<6>.after(o[6]).before(o[7]),
            stamp_set::<7>.after(o[7]).before(o[8]),
            stamp_set::<8>.after(o[8]),
        ),
    );
}

/// A search method: its sampling and merging policies, and the map if it
/// uses one. All methods share the rest of the schedule.
pub struct MethodPlugin(pub Method);

impl Plugin for MethodPlugin {
    fn build(&self, app: &mut App) {
        let exploration = app.world().resource::<SearchConfig>().exploration;
        let (sampler, refine) = self.0.policies(exploration);
        app.insert_resource(sampler).insert_resource(refine);
        if self.0.uses_map() {
            app.add_systems(
                StageSchedule,
                (segment_panorama, map_panorama)
                    .chain()
                    .in_set(StageSet::Map),
            );
        }
    }
}

/// The steps of the Record set: score the stage, write it, check it.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RecordStep {
    Score,
    Write,
    Check,
}

/// The plugins every search of a program is built with (what
/// [`crate::cli::main_with`] is given): each is added to the App that runs
/// the search, after the stage schedule and its sets exist and before the
/// models are looked up, so a plugin can register detectors and segmenters
/// (`app.register_detector`) and add systems to the stage sets. Its
/// systems must be ordered against the others they share data with: the
/// schedule refuses ambiguous pairs (DESIGN §7).
#[derive(Clone, Default)]
pub struct SearchPlugins(Vec<Arc<dyn Plugin>>);

impl SearchPlugins {
    pub fn new() -> SearchPlugins {
        SearchPlugins::default()
    }

    /// These plugins and `plugin`.
    pub fn with(mut self, plugin: impl Plugin) -> SearchPlugins {
        self.0.push(Arc::new(plugin));
        self
    }

    /// Adds every plugin to `app`.
    pub fn add_to(&self, app: &mut App) {
        for p in &self.0 {
            app.add_plugins(Shared(p.clone()));
        }
    }
}

/// A plugin shared by every App a program builds (a bench builds many).
struct Shared(Arc<dyn Plugin>);

impl Plugin for Shared {
    fn build(&self, app: &mut App) {
        self.0.build(app);
    }

    fn ready(&self, app: &App) -> bool {
        self.0.ready(app)
    }

    fn finish(&self, app: &mut App) {
        self.0.finish(app);
    }

    fn cleanup(&self, app: &mut App) {
        self.0.cleanup(app);
    }

    fn name(&self) -> &str {
        self.0.name()
    }

    fn is_unique(&self) -> bool {
        self.0.is_unique()
    }
}
