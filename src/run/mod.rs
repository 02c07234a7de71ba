//! Running a search: build the world and the schedule for a source, drive
//! it stage by stage, and report. [`RunSetup`] says what a simulated (or
//! device) run needs; [`build_with`] is what every source shares, so that a
//! replay builds the same App as the run it replays and differs only in
//! who feeds the rig.

pub mod replay;
pub mod report;
pub mod search;
pub mod whatif;

use report::make_report;
pub use report::{DevicesReport, RunReport};
pub use search::{ROWS_KEPT, Search};

use crate::live::LiveView;
use crate::models::vision::palette::LabelSet;
use crate::models::{ModelContext, ModelRegistry};
use crate::recording::{ImageMode, Recorder, RunDescription, record_stage};
use crate::schedule::{MethodPlugin, RecordStep, SearchCorePlugin, SearchPlugins, StageSchedule};
use crate::sim::{SceneRenderer, SimFaults};
use crate::source::sim::SimSourcePlugin;
use crate::timing::{HostTimes, MeasuredMeter, TimedDetector, TimedSegmenter};
use bevy_app::App;
use bevy_ecs::prelude::*;
use saccade_components::host::ModelMeter;
use saccade_components::search::*;
use saccade_components::{HostCost, HostTimeMode};
use saccade_components::{Mirror, Scene, SearchCamera, SearchOptics, WideCalibration, WideCamera};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Everything a simulated run needs.
pub struct RunSetup {
    pub config: SearchConfig,
    pub renderer: Arc<SceneRenderer>,
    pub faults: SimFaults,
    pub detector: String,
    pub segmenter: String,
    pub labels: LabelSet,
    /// Plugins added to the search's App (models, systems).
    pub plugins: SearchPlugins,
    /// Where to record the run, if anywhere.
    pub recorder: Option<Recorder>,
    /// The live view to serve the run on (`--live`), if any.
    pub live: Option<LiveView>,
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
            detector: crate::models::DEFAULT_DETECTOR.into(),
            segmenter: crate::models::DEFAULT_SEGMENTER.into(),
            plugins: SearchPlugins::default(),
            recorder: None,
            live: None,
            interrupt: None,
            onnxruntime: None,
            mirror: None,
            search_camera: None,
            wide_camera: None,
        }
    }
}

/// Builds the world and the schedule; checks the schedule (no ambiguity).
pub fn build_search(setup: RunSetup) -> Result<Search, String> {
    let (renderer, faults, seed) = (setup.renderer, setup.faults, setup.config.seed);
    let (mirror, search_camera, wide_camera) =
        (setup.mirror, setup.search_camera, setup.wide_camera);
    let spec = SearchSpec {
        config: setup.config,
        detector: setup.detector,
        segmenter: setup.segmenter,
        labels: setup.labels,
        plugins: setup.plugins,
        recorder: setup.recorder,
        live: setup.live,
        onnxruntime: setup.onnxruntime,
        models: Models::Named,
    };
    build_with(spec, |app, times| {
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
pub struct SearchSpec {
    pub config: SearchConfig,
    pub detector: String,
    pub segmenter: String,
    pub labels: LabelSet,
    pub plugins: SearchPlugins,
    pub recorder: Option<Recorder>,
    /// The live view, if the run is served (`--live`).
    pub live: Option<LiveView>,
    /// Where ONNX Runtime is (`--onnxruntime`), for ONNX spec.
    pub onnxruntime: Option<std::path::PathBuf>,
    /// Where the detector and the segmenter come from.
    pub models: Models,
}

/// Where a search's detector and segmenter come from.
pub enum Models {
    /// The registry builds the spec's `detector` and `segmenter`.
    Named,
    /// These stand in for them (a replay's recorded detections and
    /// segmentations); the spec's names are then only names.
    Given(StandIns),
    /// The registry builds them, and this wraps them (a replay that checks
    /// their outputs against the recorded ones).
    Wrapped(Box<dyn FnOnce(StandIns) -> Result<StandIns, String>>),
}

/// A detector and a segmenter built elsewhere, used instead of looking the
/// spec's names up.
pub struct StandIns {
    pub detector: Box<dyn saccade_components::detect::Detector>,
    pub segmenter: Box<dyn saccade_components::segment::Segmenter>,
}

/// Builds the world with `add_source` adding the plugin that feeds Capture
/// and Acquire; checks the schedule (no ambiguity). The order matters: the
/// schedule and its sets first, then the program's plugins (which may
/// register models and add systems), then the models named, the method and
/// the source.
pub fn build_with(
    spec: SearchSpec,
    add_source: impl FnOnce(&mut App, &Arc<HostTimes>),
) -> Result<Search, String> {
    let mut config = spec.config.clone();
    crate::models::costs::resolve(&mut config, &spec.detector, &spec.segmenter);
    config.validate()?;
    let times = Arc::new(HostTimes::default());
    let mut app = App::empty();
    app.insert_resource(config.clone());
    app.insert_resource(ModelRegistry::default());
    app.add_plugins(SearchCorePlugin);
    spec.plugins.add_to(&mut app);
    let ctx = ModelContext {
        labels: spec.labels,
        onnxruntime: spec.onnxruntime.clone(),
    };
    let named = |app: &App| -> Result<StandIns, String> {
        let registry = app.world().resource::<ModelRegistry>();
        Ok(StandIns {
            detector: registry.detector(&spec.detector, &ctx)?,
            segmenter: registry.segmenter(&spec.segmenter, &ctx)?,
        })
    };
    let StandIns {
        detector,
        segmenter,
    } = match spec.models {
        Models::Named => named(&app)?,
        Models::Given(s) => s,
        Models::Wrapped(wrap) => wrap(named(&app)?)?,
    };
    app.insert_resource(LearnedSigma(detector.learned_sigma()));
    app.insert_resource(ActiveDetector::new(Box::new(TimedDetector {
        inner: detector,
        times: times.clone(),
    })));
    app.insert_resource(ActiveSegmenter(Box::new(TimedSegmenter {
        inner: segmenter,
        times: times.clone(),
    })));
    app.add_plugins(MethodPlugin(config.method));
    add_source(&mut app, &times);
    let writes = spec.recorder.is_some() || spec.live.is_some();
    if let Some(mut live) = spec.live {
        live.times = times.clone();
        app.insert_resource(live);
    }
    if let Some(mut recorder) = spec.recorder {
        recorder.times = times.clone();
        let world = app.world();
        let detector_engine = world.resource::<ActiveDetector>().0.engine();
        recorder.describe_models(&crate::recording::ModelsDescription {
            learned_sigma: world.resource::<LearnedSigma>().0,
            detector_engine: detector_engine.as_deref(),
            segmenter_engine: world.resource::<ActiveSegmenter>().0.engine(),
        });
        app.insert_resource(recorder);
    }
    if writes {
        app.add_systems(StageSchedule, record_stage.in_set(RecordStep::Write));
    }
    app.world_mut()
        .schedule_scope(StageSchedule, |world, schedule| {
            schedule.initialize(world).map(|_| ())
        })
        .map_err(|e| format!("the stage schedule does not build: {e:?}"))?;
    app.insert_resource(host_meter(&config, &times));
    Ok(Search { app, times })
}

/// The run's meter of the host's work (DESIGN §2): the cost model's
/// figures, or the wall time measured.
fn host_meter(config: &SearchConfig, times: &Arc<HostTimes>) -> HostCost {
    let host = config.host_time;
    match (host.mode, host.costs) {
        (HostTimeMode::Measured, _) => HostCost(Box::new(MeasuredMeter::new(times.clone()))),
        (mode, Some(costs)) => HostCost(Box::new(ModelMeter { mode, costs })),
        (_, None) => HostCost::free(),
    }
}

/// Runs a search to its end, calling `on_stage` after each stage.
pub fn run_search(
    setup: RunSetup,
    mut on_stage: impl FnMut(&StageRow),
) -> Result<(RunReport, Search), String> {
    let models = report::ModelNames {
        detector: setup.detector.clone(),
        segmenter: setup.segmenter.clone(),
    };
    let renderer = setup.renderer.clone();
    let config = setup.config.clone();
    let interrupt = setup.interrupt.clone();
    let start = Instant::now();
    let mut search = build_search(setup)?;
    let setup = start.elapsed().as_secs_f64();
    drive(&mut search, interrupt.as_deref(), &mut on_stage);
    let compute = start.elapsed().as_secs_f64();
    finish_recording(&mut search);
    let live = stop_live(&mut search);
    let mut report = make_report(&config, &models, &renderer, &mut search, compute, setup);
    report.live = live;
    Ok((report, search))
}

/// Runs stages until the run is over, `interrupt` is set or the recording
/// fails, calling `on_stage` after each. A recording that fails (a disk
/// that fills) ends the run as a signal does, after the stage in
/// progress: a run that goes on unrecorded would lose what it sees.
pub fn drive(
    search: &mut Search,
    interrupt: Option<&AtomicBool>,
    on_stage: &mut impl FnMut(&StageRow),
) {
    let mut next = 0;
    loop {
        let more = search.step();
        let rows = &search.log().rows;
        for row in rows.iter().filter(|r| r.stage >= next) {
            on_stage(row);
        }
        next = rows.last().map_or(next, |r| r.stage + 1);
        let interrupted = interrupt.is_some_and(|f| f.load(Ordering::Relaxed));
        let failed = search
            .app
            .world()
            .get_resource::<Recorder>()
            .and_then(Recorder::failed);
        let mut progress = search.app.world_mut().resource_mut::<Progress>();
        if let Some(e) = &failed {
            progress.error = Some(format!("{RECORDING_FAILED}{e}"));
        } else if interrupted {
            progress.error = Some(INTERRUPTED.into());
        }
        if !more || interrupted || failed.is_some() {
            break;
        }
    }
}

/// How the error of a run whose recording failed begins.
pub const RECORDING_FAILED: &str = "the recording failed: ";
/// How the error of a run whose recording failed only as it was closed
/// (its summary) begins: every stage is in the file.
pub const RECORDING_UNFINISHED: &str = "the recording could not be finished: ";

/// The error of a run ended by SIGINT or SIGTERM.
pub const INTERRUPTED: &str = "interrupted by a signal";

/// Closes the recording whatever happened: what was written stays.
pub fn finish_recording(search: &mut Search) {
    if let Some(recorder) = search.app.world_mut().remove_resource::<Recorder>()
        && let Err(e) = recorder.finish()
    {
        let mut progress = search.app.world_mut().resource_mut::<Progress>();
        if progress.error.is_none() {
            progress.error = Some(format!("{RECORDING_UNFINISHED}{e}"));
        }
    }
}

/// Stops the live view, if the run was served: its viewers get a close
/// frame; what it served.
pub fn stop_live(search: &mut Search) -> Option<crate::live::LiveStats> {
    let live = search.app.world_mut().remove_resource::<LiveView>()?;
    Some(live.server.stop())
}

/// A recorder writing to `path` the run `setup` describes: the recorder
/// is given the description, and knows nothing of how a run is set up.
pub fn recorder_for(
    path: &Path,
    setup: &RunSetup,
    images: ImageMode,
    limits: crate::recording::segments::SegmentLimits,
) -> Result<Recorder, String> {
    let rig = crate::source::sim::describe_rig(
        &setup.renderer,
        setup.mirror.as_deref(),
        setup.search_camera.as_deref(),
        setup.wide_camera.as_deref(),
    );
    let mut config = setup.config.clone();
    crate::models::costs::resolve(&mut config, &setup.detector, &setup.segmenter);
    let run = RunDescription {
        config: &config,
        detector: &setup.detector,
        segmenter: &setup.segmenter,
        scene_toml: Some(crate::sim::scene_file::scene_to_toml(&setup.renderer.scene)),
        images,
        rig: &rig,
        labels: setup.labels,
    };
    Recorder::create_with(path, &run, limits)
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
    use saccade_systems::stages::StageSet;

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
