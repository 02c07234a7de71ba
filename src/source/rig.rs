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
    // No new panorama while the last one's map is being made.
    if progress.done || !cfg.method.uses_map() || pano.pending.is_some() {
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
        pano.segmentation = None;
    }
}

/// Moves the mirror and triggers the camera for each particle in visit
/// order; every attempt spends one gaze of the budget. Each frame goes to
/// the detector's thread as soon as it is taken, so it is detected while
/// the mirror moves on (Detect collects the answers).
fn acquire_stage(
    mut rig: ResMut<Rig>,
    mut clock: ResMut<RigClock>,
    mut progress: ResMut<Progress>,
    mut detector: Option<ResMut<ActiveDetector>>,
    particles: Query<(Entity, &Particle, &Visit)>,
    mut devices: Query<(&Device, &mut DeviceState)>,
    mut commands: Commands,
) {
    let mut ps: Vec<(Entity, &Particle, &Visit)> = particles.iter().collect();
    ps.sort_by_key(|(_, _, v)| v.order);
    let mut now = clock.now();
    let rig = &mut *rig;
    let mut stopped = false;
    for (e, p, visit) in ps {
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
                // The frame goes to the detector's thread now, and Detect
                // puts it back into the observation with its answer.
                frame: match (&mut detector, o.frame) {
                    (Some(detector), Ok(frame)) => {
                        detector.0.hand(visit.order, frame);
                        None
                    }
                    (None, frame) => frame.ok(),
                    (Some(_), Err(_)) => None,
                },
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
    if let Some(row) = log.current_mut() {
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
    // A continuous run keeps the latest gazes only, in room taken at once
    // (see `run::keep_latest`).
    let room = 2 * HISTORY_LIMIT + ps.len();
    if cfg.is_continuous() && history.particles.capacity() < room {
        let more = room - history.particles.len();
        history.particles.reserve_exact(more);
    }
    for (p, d) in ps {
        let found = d.is_some_and(|d| d.0.iter().any(|x| x.score >= cfg.min_score));
        history.particles.push((p.stage, p.gaze, found));
    }
    let len = history.particles.len();
    if len > 2 * HISTORY_LIMIT {
        history.particles.drain(..len - HISTORY_LIMIT);
    }
}

/// Gazes the history keeps for pictures: between this many and twice as
/// many of the latest (32 bytes each); 50 000 gazes are 1 250 stages.
pub const HISTORY_LIMIT: usize = 50_000;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{SimFaults, SimMirror};
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;
    use saccade_components::{CameraTiming, MirrorModel};

    /// A camera that is always ready and gives black frames.
    struct Black(u64);

    fn black(w: u32, h: u32, start: RigTime, gaze: Gaze, sequence: u64) -> Frame {
        Frame {
            width: w,
            height: h,
            rgb: vec![0; (3 * w * h) as usize],
            exposure_start: start,
            exposure: CameraTiming::SEARCH.exposure(),
            gaze,
            sequence,
            device_time_ns: None,
        }
    }

    impl SearchCamera for Black {
        fn timing(&self) -> CameraTiming {
            CameraTiming::SEARCH
        }
        fn size(&self) -> (u32, u32) {
            (8, 8)
        }
        fn ready_at(&self) -> RigTime {
            RigTime::ZERO
        }
        fn capture(
            &mut self,
            trigger: RigTime,
            pointing: &MirrorMove,
        ) -> Result<Frame, DeviceError> {
            self.0 += 1;
            Ok(black(8, 8, trigger, pointing.position_at(trigger), self.0))
        }
        fn health(&self) -> DeviceHealth {
            DeviceHealth::default()
        }
    }

    impl WideCamera for Black {
        fn timing(&self) -> CameraTiming {
            CameraTiming::WIDE
        }
        fn size(&self) -> (u32, u32) {
            (16, 12)
        }
        fn capture(&mut self, at: RigTime) -> Result<Frame, DeviceError> {
            self.0 += 1;
            Ok(black(16, 12, at, Gaze::ZERO, self.0))
        }
        fn health(&self) -> DeviceHealth {
            DeviceHealth::default()
        }
    }

    /// A world with the rig plugin's resources and entities, and devices
    /// that answer at once.
    fn world() -> World {
        let mut app = App::empty();
        app.insert_resource(SearchConfig::default());
        app.init_resource::<Progress>()
            .init_resource::<Panorama>()
            .init_resource::<RigClock>();
        let faults = SimFaults::default();
        let description = RigDescription {
            optics: Default::default(),
            wide: Default::default(),
            mirror: MirrorModel::default(),
            search_timing: CameraTiming::SEARCH,
            wide_timing: CameraTiming::WIDE,
            field: Default::default(),
        };
        app.add_plugins(RigPlugin {
            devices: Mutex::new(Some(RigDevices {
                mirror: Box::new(SimMirror::new(MirrorModel::default(), &faults, 0)),
                camera: Box::new(Black(0)),
                wide: Box::new(Black(0)),
            })),
            description,
            truth: None,
            times: Arc::default(),
        });
        std::mem::take(app.world_mut())
    }

    #[test]
    fn capture_takes_a_panorama_when_one_is_due() {
        let mut world = world();
        world.run_system_once(capture_panorama).unwrap();
        let pano = world.resource::<Panorama>();
        assert!(pano.fresh && pano.frame.as_ref().is_some_and(|f| f.sequence == 1));
        // 0.5 s later none is due (one a rig second); 1 s later one is.
        world.resource_mut::<Panorama>().fresh = false;
        world
            .resource_mut::<RigClock>()
            .advance_to(RigTime::from_secs_f64(0.5));
        world.run_system_once(capture_panorama).unwrap();
        assert!(!world.resource::<Panorama>().fresh);
        world
            .resource_mut::<RigClock>()
            .advance_to(RigTime::from_secs_f64(1.0));
        world.run_system_once(capture_panorama).unwrap();
        assert!(world.resource::<Panorama>().fresh);
    }

    #[test]
    fn acquire_gazes_in_visit_order_and_spends_one_gaze_each() {
        let mut world = world();
        // Drawn at 4°, 0.4°; visited 0.4° first.
        for (index, (x, order)) in [(4.0, 1), (0.4, 0)].into_iter().enumerate() {
            world.spawn((
                Particle {
                    gaze: DVec2::new(x, 0.0),
                    weight: 1.0,
                    stage: 0,
                    sigma: DVec2::splat(0.1),
                    origin: Origin::Explore,
                    index: index as u32,
                },
                Visit {
                    order,
                    predicted: RigTime::ZERO,
                },
            ));
        }
        world.run_system_once(acquire_stage).unwrap();
        let mut seen: Vec<(f64, u64, RigTime)> = world
            .query::<(&Particle, &Observation)>()
            .iter(&world)
            .map(|(p, o)| (p.gaze.x, o.frame.as_ref().unwrap().sequence, o.trigger))
            .collect();
        seen.sort_by_key(|s| s.1);
        assert_eq!((seen[0].0, seen[1].0), (0.4, 4.0), "visit order");
        // 0.4° is one step (0.25 ms) from 0°; then 3.6° is nine steps.
        assert_eq!(seen[0].2, RigTime(250_000));
        assert_eq!(seen[1].2, RigTime(1_050_000 + 2_250_000));
        assert_eq!(world.resource::<Progress>().gazes_used, 2);
        assert_eq!(
            world.resource::<RigClock>().now(),
            RigTime(3_300_000 + 800_000)
        );
    }

    #[test]
    fn scoring_sets_the_stage_rows_recall_and_history_keeps_the_gazes() {
        use crate::sim::{Knobs, Preset, generate};
        let mut world = world();
        let scene = generate(Preset::PaperIndoor, 1, &Knobs::default()).unwrap();
        // A target on the scene's first car, where it is at rig time 0.
        let truth = crate::sim::truth_at(&scene, 0.0);
        let car = truth.iter().find(|t| t.visible_fraction > 0.9).unwrap();
        world.insert_resource(GroundTruth {
            scene: Arc::new(scene.clone()),
            times: Arc::default(),
        });
        world.init_resource::<StageLog>();
        world
            .resource_mut::<StageLog>()
            .rows
            .push(Default::default());
        world.spawn(Target {
            id: 1,
            bbox: car.visible_box.unwrap(),
            confidence: 0.9,
            sigma: DVec2::splat(0.01),
            first_sigma: DVec2::splat(0.01),
            first_seen: RigTime::ZERO,
            last_seen: RigTime::ZERO,
            observations: 1,
            velocity: DVec2::ZERO,
            from_panorama: false,
            last_offset_px: None,
        });
        world.run_system_once(score_stage).unwrap();
        let recall = world.resource::<StageLog>().rows[0].recall.unwrap();
        assert!(
            (recall - 1.0 / scene.targets.len() as f64).abs() < 1e-12,
            "{recall}"
        );
        world.spawn(Particle {
            gaze: DVec2::new(1.0, 2.0),
            weight: 1.0,
            stage: 3,
            sigma: DVec2::splat(0.1),
            origin: Origin::Explore,
            index: 0,
        });
        world.run_system_once(keep_history).unwrap();
        assert_eq!(
            world.resource::<History>().particles,
            vec![(3, DVec2::new(1.0, 2.0), false)]
        );
    }
}
