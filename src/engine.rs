//! Assembly of the search: the stage schedule, the core and method plugins,
//! the simulated source, and the run loop.
//!
//! One update of [`StageSchedule`] is one particle-filter stage. Its system
//! sets run chained (Capture → Map → Sample → Steer → Acquire → Detect →
//! Refine → Reweight → Record) on the single-threaded executor, and the
//! schedule refuses to build if any two systems could run in either order.

use crate::eval::{self, Output};
use crate::recording::{Recorder, RigDescription, record_stage};
use crate::registry::{ModelContext, ModelRegistry};
use crate::sim::{
    SceneRenderer, SimFaults, SimMirror, SimSearchCamera, SimWideCamera, acquire_gaze,
};
use crate::timing::{
    HostTimes, SetClock, SetTimes, TimedCamera, TimedDetector, TimedSegmenter, TimedWide,
    open_set_clock, stamp_set,
};
use crate::vision::palette::LabelSet;
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{LogLevel, ScheduleBuildSettings, ScheduleLabel, SingleThreadedExecutor};
use saccade_components::search::*;
use saccade_components::{
    DeviceHealth, Mirror, RigClock, RigTime, Scene, SearchCamera, SearchOptics, WideCalibration,
    WideCamera,
};
use saccade_systems::stages::{
    StageSet, detect_stage, forget_targets, map_panorama, refine_stage, reweight_stage,
    sample_stage, steer_stage,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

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
            .init_resource::<History>()
            .init_resource::<RigClock>()
            .init_resource::<SetClock>();
        add_set_clock(app);
        app.add_systems(StageSchedule, sample_stage.in_set(StageSet::Sample))
            .add_systems(StageSchedule, steer_stage.in_set(StageSet::Steer))
            .add_systems(StageSchedule, detect_stage.in_set(StageSet::Detect))
            .add_systems(StageSchedule, refine_stage.in_set(StageSet::Refine))
            .add_systems(StageSchedule, reweight_stage.in_set(StageSet::Reweight))
            .add_systems(
                StageSchedule,
                forget_targets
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
            app.add_systems(StageSchedule, map_panorama.in_set(StageSet::Map));
        }
    }
}

/// The simulated rig's devices, driven by Capture and Acquire.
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

/// The simulated source: the rig's devices rendered from a scene. A real
/// mirror (or its emulator) can stand in for the simulated one; the
/// cameras then render what that mirror's moves point them at.
pub struct SimSourcePlugin {
    pub renderer: Arc<SceneRenderer>,
    pub faults: SimFaults,
    pub seed: u64,
    pub times: Arc<HostTimes>,
    /// Taken once, when the plugin is built.
    pub mirror: std::sync::Mutex<Option<Box<dyn Mirror>>>,
    pub search_camera: std::sync::Mutex<Option<Box<dyn SearchCamera>>>,
    pub wide_camera: std::sync::Mutex<Option<Box<dyn WideCamera>>>,
}

impl Plugin for SimSourcePlugin {
    fn build(&self, app: &mut App) {
        let real = take(&self.mirror);
        let search = take(&self.search_camera);
        let wide = take(&self.wide_camera);
        let rig = describe_rig(
            &self.renderer,
            real.as_deref(),
            search.as_deref(),
            wide.as_deref(),
        );
        let camera: Box<dyn SearchCamera> = match search {
            Some(c) => c,
            None => Box::new(SimSearchCamera::new(
                self.renderer.clone(),
                rig.search_timing,
                &self.faults,
                self.seed,
            )),
        };
        let wide: Box<dyn WideCamera> = match wide {
            Some(c) => c,
            None => Box::new(SimWideCamera::new(self.renderer.clone(), rig.wide_timing)),
        };
        let mirror: Box<dyn Mirror> = match real {
            Some(m) => m,
            None => Box::new(SimMirror::new(rig.mirror.clone(), &self.faults, self.seed)),
        };
        app.insert_resource(Rig::timed(mirror, camera, wide, &self.times));
        add_rig(app, &rig);
        app.add_plugins(ScoringPlugin {
            scene: Arc::new(self.renderer.scene.clone()),
            times: self.times.clone(),
        });
    }
}

/// The rig as recorded and planned with: the simulated rig's, with the
/// figures of any real device in its place (a controller's ramp and
/// limits as its HELLO reported them, a camera's frame rate and exposure
/// as it accepted them).
pub fn describe_rig(
    renderer: &SceneRenderer,
    mirror: Option<&dyn Mirror>,
    search: Option<&dyn SearchCamera>,
    wide: Option<&dyn WideCamera>,
) -> RigDescription {
    let mut rig = RigDescription::of(renderer);
    if let Some(m) = mirror {
        rig.mirror = m.model().clone();
    }
    if let Some(c) = search {
        rig.search_timing = c.timing();
    }
    if let Some(c) = wide {
        rig.wide_timing = c.timing();
    }
    rig
}

/// What a source plugin's device slot holds, taken out once.
fn take<T: ?Sized>(slot: &std::sync::Mutex<Option<Box<T>>>) -> Option<Box<T>> {
    slot.lock().ok().and_then(|mut s| s.take())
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
pub fn add_rig(app: &mut App, rig: &RigDescription) {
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

/// The steps of the Record set: score the stage, write it, check it.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RecordStep {
    Score,
    Write,
    Check,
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

/// Everything a simulated run needs.
pub struct RunSetup {
    pub config: SearchConfig,
    pub renderer: Arc<SceneRenderer>,
    pub faults: SimFaults,
    pub detector: String,
    pub segmenter: String,
    pub labels: LabelSet,
    pub registry: ModelRegistry,
    /// Where to record the run, if anywhere.
    pub recorder: Option<Recorder>,
    /// Set (by a signal handler) to end the run after the current stage.
    pub interrupt: Option<Arc<AtomicBool>>,
    /// Where ONNX Runtime is (`--onnxruntime`), for ONNX models.
    pub onnxruntime: Option<std::path::PathBuf>,
    /// Devices to drive instead of the simulated ones (`--mirror`,
    /// `--search-camera`, `--wide-camera`).
    pub mirror: Option<Box<dyn Mirror>>,
    pub search_camera: Option<Box<dyn SearchCamera>>,
    pub wide_camera: Option<Box<dyn WideCamera>>,
}

impl RunSetup {
    /// A run of `config` on the paper's simulated rig looking at `scene`,
    /// with the built-in detector and segmenter and no device faults.
    pub fn simulated(scene: Scene, config: SearchConfig) -> Self {
        RunSetup::on(Arc::new(default_renderer(scene)), config)
    }

    /// As [`RunSetup::simulated`], on a renderer already built (painting a
    /// scene's world is the costly part of a renderer).
    pub fn on(renderer: Arc<SceneRenderer>, config: SearchConfig) -> Self {
        RunSetup {
            config,
            labels: labels_for(&renderer.scene),
            renderer,
            faults: SimFaults::default(),
            detector: "builtin".into(),
            segmenter: "builtin".into(),
            registry: ModelRegistry::default(),
            recorder: None,
            interrupt: None,
            onnxruntime: None,
            mirror: None,
            search_camera: None,
            wide_camera: None,
        }
    }
}

/// A built search, ready to run stage by stage.
pub struct Search {
    pub app: App,
    pub times: Arc<HostTimes>,
}

/// Builds the world and the schedule; checks the schedule (no ambiguity).
pub fn build_search(setup: RunSetup) -> Result<Search, String> {
    let (renderer, faults, seed) = (setup.renderer, setup.faults, setup.config.seed);
    let (mirror, search_camera, wide_camera) =
        (setup.mirror, setup.search_camera, setup.wide_camera);
    let models = Models {
        config: setup.config,
        detector: setup.detector,
        segmenter: setup.segmenter,
        labels: setup.labels,
        registry: setup.registry,
        recorder: setup.recorder,
        onnxruntime: setup.onnxruntime,
    };
    build_with(models, |app, times| {
        app.add_plugins(SimSourcePlugin {
            renderer,
            faults,
            seed,
            times: times.clone(),
            mirror: std::sync::Mutex::new(mirror),
            search_camera: std::sync::Mutex::new(search_camera),
            wide_camera: std::sync::Mutex::new(wide_camera),
        });
    })
}

/// What a search runs with, whatever its source.
pub struct Models {
    pub config: SearchConfig,
    pub detector: String,
    pub segmenter: String,
    pub labels: LabelSet,
    pub registry: ModelRegistry,
    pub recorder: Option<Recorder>,
    /// Where ONNX Runtime is (`--onnxruntime`), for ONNX models.
    pub onnxruntime: Option<std::path::PathBuf>,
}

/// Builds the world with `add_source` adding the plugin that feeds Capture
/// and Acquire; checks the schedule (no ambiguity).
pub fn build_with(
    models: Models,
    add_source: impl FnOnce(&mut App, &Arc<HostTimes>),
) -> Result<Search, String> {
    models.config.validate()?;
    let times = Arc::new(HostTimes::default());
    let ctx = ModelContext {
        labels: models.labels,
        onnxruntime: models.onnxruntime.clone(),
    };
    let detector = models.registry.detector(&models.detector, &ctx)?;
    let segmenter = models.registry.segmenter(&models.segmenter, &ctx)?;
    let mut app = App::empty();
    app.insert_resource(models.config.clone());
    app.insert_resource(LearnedSigma(detector.learned_sigma()));
    app.insert_resource(ActiveDetector(Box::new(TimedDetector {
        inner: detector,
        times: times.clone(),
    })));
    app.insert_resource(ActiveSegmenter(Box::new(TimedSegmenter {
        inner: segmenter,
        times: times.clone(),
    })));
    app.insert_resource(models.registry);
    app.add_plugins(SearchCorePlugin);
    app.add_plugins(MethodPlugin(models.config.method));
    add_source(&mut app, &times);
    if let Some(mut recorder) = models.recorder {
        recorder.times = times.clone();
        app.insert_resource(recorder);
        app.add_systems(StageSchedule, record_stage.in_set(RecordStep::Write));
    }
    app.world_mut()
        .schedule_scope(StageSchedule, |world, schedule| {
            schedule.initialize(world).map(|_| ())
        })
        .map_err(|e| format!("the stage schedule does not build: {e:?}"))?;
    Ok(Search { app, times })
}

impl Search {
    /// Runs one stage; false once the run is over.
    pub fn step(&mut self) -> bool {
        if self.app.world().resource::<Progress>().done {
            return false;
        }
        self.app.world_mut().run_schedule(StageSchedule);
        !self.app.world().resource::<Progress>().done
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

/// The result of a whole run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunReport {
    pub method: String,
    pub detector: String,
    pub scene: String,
    pub seed: u64,
    pub budget: u32,
    pub particles_used: u32,
    pub stages: u32,
    pub targets_total: usize,
    pub targets_found: usize,
    pub targets_output: usize,
    /// Found targets over all, matched on their visible extent (DESIGN §9).
    pub recall: f64,
    /// The same against whole outlines, hidden parts included.
    pub recall_full: f64,
    pub ap: f64,
    pub panorama_recall: f64,
    pub rig_time_s: f64,
    pub compute_time_s: f64,
    pub detector_time_s: f64,
    pub segmenter_time_s: f64,
    pub render_time_s: f64,
    /// Per-stage recall against the simulator's ground truth.
    pub scoring_time_s: f64,
    /// Building the world once before the first stage: the detector's and
    /// segmenter's tables, the schedule.
    pub setup_time_s: f64,
    /// Encoding and writing the recording (`--record`).
    pub recording_time_s: f64,
    /// Compute time less setup, recording, detector, segmenter, render and
    /// scoring time, per gaze: the search's own work in steady state (every
    /// wall-clock figure is named `*_time_s`).
    pub framework_overhead_per_gaze_time_s: f64,
    pub detector_per_frame_time_s: f64,
    pub mean_deviation_px: Option<f64>,
    /// Each found target's refined-centre offset from the truth, px.
    pub deviations: Vec<eval::Deviation>,
    /// Host seconds in each system set: the whole run and each stage.
    pub set_time_s: SetTimes,
    pub per_stage_set_time_s: Vec<SetTimes>,
    /// Rig time of the stages in sampled order over the scheduled order.
    pub steer_saving: f64,
    /// What each device did and how often it failed.
    pub devices: DevicesReport,
    /// Detections and panorama objects dropped for numbers the search
    /// cannot use (not finite, a score outside [0, 1]).
    pub invalid_outputs: u64,
    pub error: Option<String>,
    pub per_stage: Vec<StageRow>,
}

/// The rig's health at the end of a run: commands and trigger pulses
/// acknowledged, frames delivered, and what was dropped, timed out or
/// faulted.
#[derive(serde::Serialize, Clone, Copy, Debug, Default, PartialEq)]
pub struct DevicesReport {
    pub mirror: DeviceHealth,
    pub search_camera: DeviceHealth,
    pub wide_camera: DeviceHealth,
}

/// The devices' counters as the world holds them.
fn devices_report(search: &mut Search) -> DevicesReport {
    let world = search.app.world_mut();
    let mut q = world.query::<(&Device, &DeviceState)>();
    let mut out = DevicesReport::default();
    for (d, s) in q.iter(world) {
        match d {
            Device::Mirror => out.mirror = s.health,
            Device::SearchCamera => out.search_camera = s.health,
            Device::WideCamera => out.wide_camera = s.health,
        }
    }
    out
}

/// Runs a search to its end, calling `on_stage` after each stage.
pub fn run_search(
    setup: RunSetup,
    mut on_stage: impl FnMut(&StageRow),
) -> Result<(RunReport, Search), String> {
    let detector = setup.detector.clone();
    let renderer = setup.renderer.clone();
    let config = setup.config.clone();
    let interrupt = setup.interrupt.clone();
    let start = Instant::now();
    let mut search = build_search(setup)?;
    let setup = start.elapsed().as_secs_f64();
    drive(&mut search, interrupt.as_deref(), &mut on_stage);
    let compute = start.elapsed().as_secs_f64();
    finish_recording(&mut search);
    let report = make_report(&config, &detector, &renderer, &mut search, compute, setup);
    Ok((report, search))
}

/// Runs stages until the run is over or `interrupt` is set, calling
/// `on_stage` after each.
pub fn drive(
    search: &mut Search,
    interrupt: Option<&AtomicBool>,
    on_stage: &mut impl FnMut(&StageRow),
) {
    let mut reported = 0;
    loop {
        let more = search.step();
        let rows = &search.log().rows;
        for row in &rows[reported..] {
            on_stage(row);
        }
        reported = rows.len();
        let interrupted = interrupt.is_some_and(|f| f.load(Ordering::Relaxed));
        if interrupted {
            search.app.world_mut().resource_mut::<Progress>().error = Some(INTERRUPTED.into());
        }
        if !more || interrupted {
            break;
        }
    }
}

/// The error of a run ended by SIGINT or SIGTERM.
pub const INTERRUPTED: &str = "interrupted by a signal";

/// Closes the recording whatever happened: what was written stays.
pub fn finish_recording(search: &mut Search) {
    if let Some(recorder) = search.app.world_mut().remove_resource::<Recorder>()
        && let Err(e) = recorder.finish()
    {
        let mut progress = search.app.world_mut().resource_mut::<Progress>();
        if progress.error.is_none() {
            progress.error = Some(format!("the recording failed: {e}"));
        }
    }
}

/// The set clock's rows of the updates that ran a stage, and their sum.
fn set_times(search: &Search, stages: usize) -> (SetTimes, Vec<SetTimes>) {
    let clock = search.app.world().resource::<SetClock>();
    let rows: Vec<SetTimes> = clock
        .updates
        .iter()
        .take(stages)
        .map(SetTimes::from_ns)
        .collect();
    let mut total = [0.0; 9];
    for r in &rows {
        for (t, v) in total.iter_mut().zip(r.to_array()) {
            *t += v;
        }
    }
    (SetTimes::from_array(total), rows)
}

fn make_report(
    config: &SearchConfig,
    detector: &str,
    renderer: &SceneRenderer,
    search: &mut Search,
    compute: f64,
    setup: f64,
) -> RunReport {
    let scene: &Scene = &renderer.scene;
    let targets = search.targets();
    let outputs: Vec<Output> = targets.iter().map(Output::from).collect();
    let (found, recall) = eval::recall(scene, &outputs);
    let (_, recall_full) = eval::recall_against(scene, &outputs, eval::TruthBox::Full);
    let ap = eval::average_precision(scene, &outputs);
    let log = search.log().clone();
    let pano_outputs: Vec<Output> = log
        .panorama_targets
        .iter()
        .map(|(_, b, c)| Output::new(*b, *c, RigTime::ZERO))
        .collect();
    let (_, panorama_recall) = eval::recall(scene, &pano_outputs);
    let progress = search.progress().clone();
    let (set_time_s, per_stage_set_time_s) = set_times(search, log.rows.len());
    let devices = devices_report(search);
    let times = &search.times;
    let detector_s = HostTimes::secs(&times.detector_ns);
    let segmenter_s = HostTimes::secs(&times.segmenter_ns);
    let render_s = HostTimes::secs(&times.render_ns);
    let scoring_s = HostTimes::secs(&times.scoring_ns);
    let recording_s = HostTimes::secs(&times.recording_ns);
    let frames = times
        .detector_frames
        .load(std::sync::atomic::Ordering::Relaxed)
        .max(1) as f64;
    let gazes = progress.gazes_used.max(1) as f64;
    let (sampled, scheduled) = log.rows.iter().fold((0.0, 0.0), |(a, b), r| {
        (a + r.sampled_order_s, b + r.scheduled_s)
    });
    RunReport {
        method: config.method.name().into(),
        detector: detector.into(),
        scene: scene.name.clone(),
        seed: config.seed,
        budget: config.budget,
        particles_used: progress.gazes_used,
        stages: progress.stage,
        targets_total: scene.targets.len(),
        targets_found: found,
        targets_output: targets.len(),
        recall,
        recall_full,
        ap,
        panorama_recall,
        rig_time_s: search
            .app
            .world()
            .resource::<RigClock>()
            .now()
            .as_secs_f64(),
        compute_time_s: compute,
        detector_time_s: detector_s,
        segmenter_time_s: segmenter_s,
        render_time_s: render_s,
        scoring_time_s: scoring_s,
        setup_time_s: setup,
        recording_time_s: recording_s,
        framework_overhead_per_gaze_time_s: (compute
            - setup
            - recording_s
            - detector_s
            - segmenter_s
            - render_s
            - scoring_s)
            .max(0.0)
            / gazes,
        detector_per_frame_time_s: detector_s / frames,
        mean_deviation_px: eval::mean_deviation_px(
            scene,
            &outputs,
            renderer.optics.alpha_deg_per_px,
        ),
        deviations: eval::deviations(scene, &outputs, renderer.optics.alpha_deg_per_px),
        set_time_s,
        per_stage_set_time_s,
        steer_saving: if scheduled > 0.0 {
            sampled / scheduled
        } else {
            1.0
        },
        devices,
        invalid_outputs: progress.invalid_outputs,
        error: progress.error,
        per_stage: log.rows,
    }
}

/// The label set a scene's ground belongs to.
pub fn labels_for(scene: &Scene) -> LabelSet {
    let indoor = scene
        .regions
        .iter()
        .map(|r| r.label)
        .chain([scene.background])
        .any(|l| {
            matches!(
                l,
                saccade_components::Label::Floor | saccade_components::Label::Wall
            )
        });
    if indoor {
        LabelSet::Indoor
    } else {
        LabelSet::Outdoor
    }
}

/// The default rig for a scene: the paper's cameras and mirror.
pub fn default_renderer(scene: Scene) -> SceneRenderer {
    SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{Knobs, Preset, generate};

    fn setup(method: Method, budget: u32) -> RunSetup {
        let scene = generate(Preset::PaperIndoor, 1, &Knobs::default()).unwrap();
        let config = SearchConfig {
            method,
            budget,
            seed: 3,
            ..Default::default()
        };
        RunSetup::simulated(scene, config)
    }

    #[test]
    fn every_method_builds_an_unambiguous_schedule_and_spends_its_budget() {
        for method in Method::ALL {
            let (report, mut search) = run_search(setup(method, 90), |_| {}).unwrap();
            assert_eq!(report.particles_used, 90, "{method:?}");
            assert!(report.error.is_none());
            assert!((0.0..=1.0).contains(&report.recall) && (0.0..=1.0).contains(&report.ap));
            // Devices and targets are entities.
            let world = search.app.world_mut();
            assert_eq!(world.query::<&Device>().iter(world).count(), 3);
            let targets = search.targets().len();
            assert_eq!(targets, report.targets_output);
            if method.uses_map() {
                let world = search.app.world_mut();
                assert!(
                    world.query::<&Region>().iter(world).count() > 0,
                    "{method:?} has regions"
                );
            }
        }
    }

    fn ambiguous_a(mut p: ResMut<Progress>) {
        p.stage += 0;
    }
    fn ambiguous_b(mut p: ResMut<Progress>) {
        p.stage += 0;
    }

    #[test]
    fn an_ambiguous_pair_of_systems_is_refused() {
        let s = setup(Method::PpmPs, 10);
        let mut search = build_search(s).unwrap();
        search.app.add_systems(
            StageSchedule,
            (ambiguous_a, ambiguous_b).in_set(StageSet::Refine),
        );
        let result = search
            .app
            .world_mut()
            .schedule_scope(StageSchedule, |world, schedule| {
                schedule.initialize(world).map(|_| ())
            });
        assert!(
            result.is_err(),
            "two unordered writers of Progress must not build"
        );
    }

    #[test]
    fn the_same_seed_makes_the_same_decisions() {
        let run = || {
            let (r, mut search) = run_search(setup(Method::PpmPs, 120), |_| {}).unwrap();
            (
                r.per_stage.clone(),
                r.recall,
                r.ap,
                search.targets(),
                search.particles(),
            )
        };
        let (a, b) = (run(), run());
        assert_eq!(a.0, b.0);
        assert_eq!((a.1, a.2), (b.1, b.2));
        assert_eq!(a.3, b.3);
        assert_eq!(a.4, b.4);
    }

    #[test]
    fn budget_zero_and_unknown_models_are_refused() {
        let mut s = setup(Method::PpmPs, 0);
        assert!(build_search(s).err().unwrap().contains("--budget"));
        s = setup(Method::PpmPs, 10);
        s.detector = "nope".into();
        let e = build_search(s).err().unwrap();
        assert!(
            e.contains("unknown detector `nope`") && e.contains("builtin"),
            "{e}"
        );
    }
}
