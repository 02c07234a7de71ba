//! The rig plugin: whichever source feeds it — the simulator, real
//! devices, a recording — hands it a mirror, a search camera and a wide
//! camera ([`RigDevices`]) and the rig's description, and it drives them:
//! Capture takes a panorama when one is due, Acquire moves the mirror and
//! triggers the camera for each gaze of the stage in visit order
//! ([`acquire_gaze`]). Where there is ground truth, every stage is scored.

use crate::eval::{self, Output};
use crate::schedule::{RecordStep, StageSchedule};
use crate::timing::{HostTimes, TimedCamera, TimedWide};
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use saccade_components::rig::RigDescription;
use saccade_components::search::*;
use saccade_components::{
    DeviceError, DeviceHealth, Frame, Gaze, Mirror, MirrorMove, RigClock, RigDuration, RigTime,
    Scene, SearchCamera, WideCamera,
};
use saccade_systems::stages::StageSet;
use std::sync::{Arc, Mutex};

/// The three devices a source hands the rig.
pub struct RigDevices {
    pub mirror: Box<dyn Mirror>,
    pub camera: Box<dyn SearchCamera>,
    pub wide: Box<dyn WideCamera>,
}

/// The rig of a search: its devices (taken once, when the plugin is
/// built), its description, and the scene to score against where the
/// source has one.
pub struct RigPlugin {
    pub devices: Mutex<Option<RigDevices>>,
    pub description: RigDescription,
    pub truth: Option<Arc<Scene>>,
    pub times: Arc<HostTimes>,
}

impl Plugin for RigPlugin {
    fn build(&self, app: &mut App) {
        let d = self
            .devices
            .lock()
            .ok()
            .and_then(|mut d| d.take())
            .expect("a rig plugin is built once");
        app.insert_resource(Rig::timed(d.mirror, d.camera, d.wide, &self.times));
        add_rig(app, &self.description);
        if let Some(scene) = &self.truth {
            app.add_plugins(ScoringPlugin {
                scene: scene.clone(),
                times: self.times.clone(),
            });
        }
    }
}

/// The rig's devices, driven by Capture and Acquire.
#[derive(Resource)]
pub struct Rig {
    pub mirror: Box<dyn Mirror>,
    pub camera: Box<dyn SearchCamera>,
    pub wide: Box<dyn WideCamera>,
}

/// The scene, for scoring every stage, and where scoring time is booked.
#[derive(Resource, Clone)]
pub struct GroundTruth {
    pub scene: Arc<Scene>,
    pub times: Arc<HostTimes>,
}

impl Rig {
    /// The devices, with the cameras' time booked in `times`.
    pub fn timed(
        mirror: Box<dyn Mirror>,
        camera: impl SearchCamera + 'static,
        wide: impl WideCamera + 'static,
        times: &Arc<HostTimes>,
    ) -> Rig {
        Rig {
            mirror,
            camera: Box::new(TimedCamera {
                inner: camera,
                times: times.clone(),
            }),
            wide: Box::new(TimedWide {
                inner: wide,
                times: times.clone(),
            }),
        }
    }
}

/// The rig's fixed description, the device entities and the systems that
/// drive the devices (Capture, Acquire), whichever source feeds them.
fn add_rig(app: &mut App, rig: &RigDescription) {
    app.init_resource::<History>();
    app.insert_resource(MirrorTiming {
        model: rig.mirror.clone(),
        frame_period_ns: rig.search_timing.frame_period().0,
        exposure_ns: rig.search_timing.exposure().0,
    });
    app.insert_resource(RigGeometry {
        optics: rig.optics,
        wide: rig.wide.clone(),
        field: rig.field,
    });
    for device in [Device::Mirror, Device::SearchCamera, Device::WideCamera] {
        app.world_mut().spawn((
            device,
            DeviceState {
                health: DeviceHealth::default(),
                position: (device == Device::Mirror).then_some(glam::DVec2::ZERO),
                last_frame: None,
            },
        ));
    }
    app.add_systems(StageSchedule, capture_panorama.in_set(StageSet::Capture))
        .add_systems(StageSchedule, acquire_stage.in_set(StageSet::Acquire))
        .add_systems(StageSchedule, keep_history.in_set(RecordStep::Score));
}

/// Per-stage recall against a scene's ground truth.
pub struct ScoringPlugin {
    pub scene: Arc<Scene>,
    pub times: Arc<HostTimes>,
}

impl Plugin for ScoringPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(GroundTruth {
            scene: self.scene.clone(),
            times: self.times.clone(),
        });
        app.add_systems(StageSchedule, score_stage.in_set(RecordStep::Score));
    }
}

/// Takes a panorama at the start and whenever one is due.
fn capture_panorama(
    cfg: Res<SearchConfig>,
    clock: Res<RigClock>,
    progress: Res<Progress>,
    mut rig: ResMut<Rig>,
    mut pano: ResMut<Panorama>,
    mut devices: Query<(&Device, &mut DeviceState)>,
) {
    if progress.done || !cfg.method.uses_map() {
        return;
    }
    let due = pano
        .frame
        .as_ref()
        .is_none_or(|f| clock.now().since(f.exposure_start).as_secs_f64() >= cfg.panorama_period_s);
    if !due {
        return;
    }
    if let Ok(frame) = rig.wide.capture(clock.now()) {
        for (d, mut s) in devices.iter_mut() {
            if *d == Device::WideCamera {
                s.last_frame = Some(frame.sequence);
                s.health = rig.wide.health();
            }
        }
        pano.frame = Some(frame);
        pano.fresh = true;
    }
}

/// Moves the mirror and triggers the camera for each particle in visit
/// order; every attempt spends one gaze of the budget.
fn acquire_stage(
    mut rig: ResMut<Rig>,
    mut clock: ResMut<RigClock>,
    mut progress: ResMut<Progress>,
    particles: Query<(Entity, &Particle, &Visit)>,
    mut devices: Query<(&Device, &mut DeviceState)>,
    mut commands: Commands,
) {
    let mut ps: Vec<(Entity, &Particle, &Visit)> = particles.iter().collect();
    ps.sort_by_key(|(_, _, v)| v.order);
    let mut now = clock.now();
    let rig = &mut *rig;
    let mut stopped = false;
    for (e, p, _) in ps {
        if stopped {
            // A device went down earlier in the stage: nothing was gazed at.
            commands.entity(e).insert(Observation {
                trigger: now,
                frame: None,
                pointing: None,
                down: None,
            });
            continue;
        }
        let outcome = acquire_gaze(rig.mirror.as_mut(), rig.camera.as_mut(), &mut now, p.gaze);
        progress.gazes_used += 1;
        let failed = match &outcome {
            Err(e) => Some(e),
            Ok(o) => o.frame.as_ref().err(),
        };
        let down = failed.filter(|e| e.is_down()).map(|e| e.to_string());
        if let Some(e) = &down {
            progress.error = Some(format!(
                "{e}; the run stops (the device did not answer its retries)"
            ));
            progress.done = true;
            stopped = true;
        }
        let observation = match outcome {
            Ok(o) => Observation {
                trigger: o.trigger,
                frame: o.frame.ok(),
                pointing: Some(o.mirror),
                down,
            },
            Err(_) => Observation {
                trigger: now,
                frame: None,
                pointing: None,
                down,
            },
        };
        commands.entity(e).insert(observation);
    }
    clock.advance_to(now);
    for (d, mut s) in devices.iter_mut() {
        match d {
            Device::Mirror => {
                s.position = Some(rig.mirror.position());
                s.health = rig.mirror.health();
            }
            Device::SearchCamera => s.health = rig.camera.health(),
            Device::WideCamera => {}
        }
    }
}

/// Recall after each stage, against the simulator's ground truth.
fn score_stage(truth: Res<GroundTruth>, targets: Query<&Target>, mut log: ResMut<StageLog>) {
    let outputs: Vec<Output> = targets.iter().map(Output::from).collect();
    let (_, recall) = HostTimes::time(&truth.times.scoring_ns, || {
        eval::recall(&truth.scene, &outputs)
    });
    if let Some(row) = log.rows.last_mut() {
        row.recall = Some(recall);
    }
}

/// Every stage's particles, kept for pictures and summaries.
#[derive(Resource, Clone, Debug, Default)]
pub struct History {
    /// `(stage, gaze, found something)` per particle.
    pub particles: Vec<(u32, glam::DVec2, bool)>,
}

fn keep_history(
    mut history: ResMut<History>,
    cfg: Res<SearchConfig>,
    particles: Query<(&Particle, Option<&saccade_components::search::Detections>)>,
) {
    let mut ps: Vec<_> = particles.iter().collect();
    ps.sort_by_key(|(p, _)| p.index);
    for (p, d) in ps {
        let found = d.is_some_and(|d| d.0.iter().any(|x| x.score >= cfg.min_score));
        history.particles.push((p.stage, p.gaze, found));
    }
    // A continuous run keeps the latest gazes only.
    let len = history.particles.len();
    if len > 2 * HISTORY_LIMIT {
        history.particles.drain(..len - HISTORY_LIMIT);
    }
}

/// Gazes the history keeps for pictures: between this many and twice as
/// many of the latest (32 bytes each).
pub const HISTORY_LIMIT: usize = 100_000;

/// What one gaze did: the move, the trigger and the frame (or why not).
#[derive(Debug)]
pub struct GazeOutcome {
    pub mirror: MirrorMove,
    pub trigger: RigTime,
    pub frame: Result<Frame, DeviceError>,
}

/// One gaze on any rig: move the mirror from rig time `now`, trigger the
/// camera once the mirror is still and the camera ready, and advance the
/// clock to the end of the exposure, when the next move may start. So one
/// gaze costs `max(frame period, move + exposure)` trigger to trigger.
///
/// A line-triggered camera is triggered by the mirror controller's pulse,
/// timed from the end of the move; a host-triggered one by the host. A
/// real camera's frame may start later than its trigger (its timestamp on
/// the rig clock, `CameraClock`): the clock then follows the frame.
pub fn acquire_gaze(
    mirror: &mut dyn Mirror,
    camera: &mut dyn SearchCamera,
    now: &mut RigTime,
    target: Gaze,
) -> Result<GazeOutcome, DeviceError> {
    let mv = match mirror.move_to(target, *now) {
        Ok(mv) => mv,
        Err(e) => {
            // A refused command still costs the time of one step.
            *now += RigDuration::from_ms(mirror.model().step_ms);
            return Err(e);
        }
    };
    let trigger = mv.settled.max(camera.ready_at());
    let frame = if camera.line_triggered() {
        mirror
            .pulse_trigger(trigger.since(mv.settled))
            .and_then(|()| camera.capture(trigger, &mv))
    } else {
        camera.capture(trigger, &mv)
    };
    let exposed = frame
        .as_ref()
        .map_or(trigger, |f| f.exposure_start.max(trigger));
    *now = (*now).max(exposed + camera.timing().exposure());
    Ok(GazeOutcome {
        mirror: mv,
        trigger,
        frame,
    })
}
