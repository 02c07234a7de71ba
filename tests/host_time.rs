//! The host's work on the rig clock (DESIGN §2): in `--host-time model`
//! the decisions do not depend on how fast the host is; a pipelined
//! detector costs the larger of its time and the camera's a gaze, not
//! their sum; `--host-time measured` recordings say so and replay as they
//! ran; `none` is the clock of a free host.

mod common;

use saccade::prelude::*;
use saccade::run::{RunReport, RunSetup, recorder_for, run_search};
use saccade::sim::{Knobs, Preset, generate};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The pixel-rule detector, taking `sleep` more of the host's time a frame.
struct Sleepy {
    inner: Box<dyn Detector>,
    sleep: Duration,
}

impl Detector for Sleepy {
    fn name(&self) -> &str {
        "sleepy"
    }

    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
        std::thread::sleep(self.sleep * frames.len() as u32);
        self.inner.detect(frames)
    }
}

/// Registers `sleepy`, which sleeps `ms` a frame.
struct SleepyPlugin {
    ms: u64,
}

impl Plugin for SleepyPlugin {
    fn build(&self, app: &mut App) {
        let sleep = Duration::from_millis(self.ms);
        app.register_detector("sleepy", move |_, ctx| {
            let registry = saccade::models::ModelRegistry::default();
            let inner = registry.detector("builtin", ctx)?;
            Ok(Box::new(Sleepy { inner, sleep }))
        });
    }
}

/// A run of `sleepy` (sleeping `ms` a frame) with `host`, recorded to
/// `record` if given.
fn run(ms: u64, host: HostTime, budget: u32, record: Option<&Path>) -> RunReport {
    let config = SearchConfig {
        budget,
        seed: 5,
        host_time: host,
        ..Default::default()
    };
    run_with(ms, config, record)
}

fn run_with(ms: u64, config: SearchConfig, record: Option<&Path>) -> RunReport {
    let scene = generate(Preset::PaperOutdoor, 2, &Knobs::default()).unwrap();
    let mut setup = RunSetup {
        detector: "sleepy".into(),
        segmenter: "builtin".into(),
        plugins: SearchPlugins::new().with(SleepyPlugin { ms }),
        ..RunSetup::simulated(scene, config)
    };
    if let Some(path) = record {
        setup.recorder = Some(
            recorder_for(
                path,
                &setup,
                saccade::recording::ImageMode::All,
                Default::default(),
            )
            .unwrap(),
        );
    }
    let (report, _) = run_search(setup, |_| {}).unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
    report
}

fn model(detector_ms: f64) -> HostTime {
    HostTime {
        mode: HostTimeMode::Model,
        costs: Some(HostCosts {
            detector_ms_per_frame: detector_ms,
            segmenter_ms_per_panorama: 80.0,
            label_map_ms_per_panorama: 10.0,
            stage_ms: 0.9,
        }),
    }
}

#[test]
fn in_model_mode_a_slow_host_makes_the_same_recording() {
    let (fast, slow) = (
        common::scratch("host", "fast.mcap"),
        common::scratch("host", "slow.mcap"),
    );
    let a = run(0, model(1.0), 120, Some(&fast));
    let b = run(3, model(1.0), 120, Some(&slow));
    assert!(
        b.detector_time_s > a.detector_time_s + 0.3,
        "the sleep was real"
    );
    assert_eq!(a.per_stage, b.per_stage);
    assert_eq!(a.rig_time_s, b.rig_time_s);
    let (fa, fb) = (std::fs::read(&fast).unwrap(), std::fs::read(&slow).unwrap());
    assert!(fa == fb, "the two recordings differ");
    // What was charged is in the report: a detector that keeps up adds
    // only its last frame a stage, 1 ms.
    let stages = a.per_stage.len() as f64;
    assert!((a.host_charged.detection_s - stages * 1e-3).abs() < 1e-9);
    assert!((a.host_charged.planning_s - stages * 0.9e-3).abs() < 1e-9);
    assert!(
        a.host_charged.map_wait_s > 0.08,
        "the first map is waited for"
    );
}

/// Rig time from the first gaze to the end of the last stage, per gaze.
fn per_gaze_s(r: &RunReport) -> f64 {
    let first = &r.per_stage[0];
    let start = first.host.map_wait_ns as f64 * 1e-9;
    (r.rig_time_s - start) / r.particles_used as f64
}

#[test]
fn a_slow_detector_sets_the_pace_instead_of_adding_to_the_camera() {
    let camera = 1.0 / 437.0;
    // 5 ms a frame: a gaze costs about 5 ms (the detector), far from the
    // 5 + 2.29 ms of detecting after acquiring.
    let slow = run(0, model(5.0), 200, None);
    let g = per_gaze_s(&slow);
    assert!(g > 0.0049 && g < 0.0053, "{g}");
    assert!(g < 0.005 + camera - 0.001);
    // Measured: the detector really sleeps 5 ms a frame, and a gaze costs
    // what it took a frame (with the planning between stages), not that
    // and a camera period.
    let measured = HostTime {
        mode: HostTimeMode::Measured,
        costs: None,
    };
    let m = run(5, measured, 200, None);
    let (g, d) = (per_gaze_s(&m), m.detector_per_frame_time_s);
    assert!(
        d > 0.005 && g > d && g < d + 0.0005,
        "{g} a gaze, {d} a frame"
    );
    // A detector that keeps up costs nothing but its last frame a stage:
    // the gaze rate is the free host's, less planning and one frame per stage.
    let free = run(0, HostTime::uncharged(), 200, None);
    let quick = run(0, model(1.0), 200, None);
    let extra = (quick.rig_time_s - free.rig_time_s - quick.host_charged.map_wait_s)
        / quick.per_stage.len() as f64;
    assert!(
        free.host_charged.total_s == 0.0 && extra < 0.0025,
        "{extra} s a stage more than a free host"
    );
}

#[test]
fn a_measured_run_is_marked_and_replays_as_it_ran() {
    let path = common::scratch("host", "measured.mcap");
    let p = path.to_str().unwrap();
    builtin_run(&["--host-time", "measured", "--record", p]);
    let o = common::saccade(&["inspect", p]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("host time   measured"), "{text}");
    let o = common::saccade(&["replay", "--verify", "--quiet", p]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}");
    assert!(text.contains("charged as recorded"), "{text}");
}

#[test]
fn travel_aware_search_exposes_rather_than_slews() {
    let config = |travel_aware| SearchConfig {
        budget: 400,
        seed: 5,
        host_time: model(1.0),
        travel_aware,
        ..Default::default()
    };
    let (plain, travel) = (
        run_with(0, config(false), None),
        run_with(0, config(true), None),
    );
    let rate = |r: &RunReport| 1.0 / per_gaze_s(r);
    assert!(
        rate(&travel) > 1.25 * rate(&plain) && rate(&travel) > 380.0,
        "{} gazes a rig second against {}",
        rate(&travel),
        rate(&plain)
    );
    // The same gazes' worth of mirror time is spent on fewer hops' slewing.
    let mirror_share = |r: &RunReport| r.time_spent.mirror_s / r.rig_time_s;
    assert!(mirror_share(&travel) < mirror_share(&plain));
    assert_eq!(travel.particles_used, 400);
    // Where the time went adds up to the rig clock.
    for r in [&plain, &travel] {
        let t = &r.time_spent;
        assert!(t.other_s.abs() < 1e-6, "{t:?}");
        assert!(t.mirror_s > 0.0 && t.camera_wait_s >= 0.0 && t.exposure_s > 0.0);
    }
}

/// The pixel-rule detector, counting its calls as they begin and taking
/// 1 ms more a call.
struct Counted {
    inner: Box<dyn Detector>,
    calls: Arc<AtomicUsize>,
}

impl Detector for Counted {
    fn name(&self) -> &str {
        "counted"
    }

    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        std::thread::sleep(Duration::from_millis(1));
        self.inner.detect(frames)
    }
}

/// Registers `counted` and notes, each stage, how many of its calls had
/// begun when Acquire was done and when Detect was.
struct WatchPlugin {
    calls: Arc<AtomicUsize>,
    /// `(begun when acquired, begun when detected)` per stage.
    marks: Arc<Mutex<Vec<(usize, usize)>>>,
}

impl Plugin for WatchPlugin {
    fn build(&self, app: &mut App) {
        let calls = self.calls.clone();
        app.register_detector("counted", move |_, ctx| {
            let registry = saccade::models::ModelRegistry::default();
            let inner = registry.detector("builtin", ctx)?;
            Ok(Box::new(Counted {
                inner,
                calls: calls.clone(),
            }))
        });
        let (calls, marks) = (self.calls.clone(), self.marks.clone());
        let acquired = move || {
            let n = calls.load(Ordering::SeqCst);
            marks.lock().unwrap().push((n, 0));
        };
        let (calls, marks) = (self.calls.clone(), self.marks.clone());
        let detected = move || {
            let n = calls.load(Ordering::SeqCst);
            if let Some(m) = marks.lock().unwrap().last_mut() {
                m.1 = n;
            }
        };
        app.add_systems(
            StageSchedule,
            (
                acquired.in_set(StageSet::Detect).before(detect_stage),
                detected.in_set(StageSet::Detect).after(detect_stage),
            ),
        );
    }
}

#[test]
fn the_detector_works_on_its_own_thread_beside_the_acquisition() {
    // The same pipeline as on a real rig: each frame goes to the
    // detector's thread as Acquire takes it, so by the time a stage's
    // last frame is in, the detector has begun on the stage's first ones
    // (detecting the stage as one batch afterwards would begin none).
    let calls = Arc::new(AtomicUsize::new(0));
    let marks = Arc::new(Mutex::new(Vec::new()));
    let scene = generate(Preset::PaperOutdoor, 2, &Knobs::default()).unwrap();
    let config = SearchConfig {
        budget: 200,
        seed: 5,
        host_time: model(1.0),
        ..Default::default()
    };
    let setup = RunSetup {
        detector: "counted".into(),
        segmenter: "builtin".into(),
        plugins: SearchPlugins::new().with(WatchPlugin {
            calls: calls.clone(),
            marks: marks.clone(),
        }),
        ..RunSetup::simulated(scene, config)
    };
    let (report, _) = run_search(setup, |_| {}).unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
    let marks = marks.lock().unwrap().clone();
    assert_eq!(marks.len(), report.per_stage.len());
    // One call a frame, at most one frame a gaze.
    let n = calls.load(Ordering::SeqCst);
    assert!(n <= report.particles_used as usize && n > 0, "{n} calls");
    let mut before = 0;
    let mut overlapped = 0;
    for &(acquired, detected) in &marks {
        if acquired > before {
            overlapped += 1;
        }
        assert!(detected >= acquired);
        before = detected;
    }
    // Each stage on its own is up to the threads' scheduling; over the
    // run, the overlap is the rule.
    assert!(
        2 * overlapped > marks.len(),
        "the detector began during acquisition in {overlapped} of {} stages",
        marks.len()
    );
}

/// `saccade run` of 120 gazes with the pixel-rule pair and `extra` flags,
/// which must succeed; its stdout.
fn builtin_run(extra: &[&str]) -> Vec<u8> {
    let mut args = vec![
        "run",
        "--quiet",
        "--budget",
        "120",
        "--detector",
        "builtin",
        "--segmenter",
        "builtin",
    ];
    args.extend_from_slice(extra);
    let o = common::saccade(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o.stdout
}

/// [`builtin_run`] with `--json`, read.
fn run_json(extra: &[&str]) -> serde_json::Value {
    let out = builtin_run(&[&["--json"], extra].concat());
    serde_json::from_slice(&out).unwrap()
}

#[test]
fn first_map_regions_starts_on_the_label_map_and_replays() {
    let wait = run_json(&[]);
    let path = common::scratch("host", "regions.mcap");
    let p = path.to_str().unwrap();
    let regions = run_json(&["--first-map", "regions", "--record", p]);
    let waited = |r: &serde_json::Value| r["host_charged"]["map_wait_s"].as_f64().unwrap();
    // The built-in figures: the label map 40 ms, the whole map 90 ms, each
    // after the panorama's exposure.
    let gap = waited(&wait) - waited(&regions);
    assert!((gap - 0.050).abs() < 1e-6, "{gap}");
    // Before its objects the map has none: no target is found before a gaze.
    assert_eq!(regions["panorama_recall"].as_f64(), Some(0.0));
    assert!(wait["panorama_recall"].as_f64().unwrap() > 0.0);
    let o = common::saccade(&["replay", "--verify", "--quiet", p]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    // Measured mode cannot time the label map apart: one clear line.
    let o = common::saccade(&["run", "--first-map", "regions", "--host-time", "measured"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--first-map regions needs"), "{err}");
}

/// `scripts/gaze_census.py` (docs/timing.md's census of where the gazes
/// and the slew go) counts each gaze of a recording once, under its
/// origin, route gazes under their own.
#[test]
fn the_gaze_census_counts_every_gaze_of_a_recording_once() {
    let path = common::scratch("host", "census.mcap");
    let p = path.to_str().unwrap();
    let report = run_json(&["--travel-aware", "--record", p, "--record-images", "none"]);
    let used = report["particles_used"].as_u64().unwrap();
    assert_eq!(used, 120);
    let o = std::process::Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scripts/gaze_census.py"
        ))
        .arg(p)
        .output()
        .expect("python3 runs");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{}\n{text}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.starts_with("1 runs, 120 gazes"), "{text}");
    let by_origin: Vec<(&str, u64)> = text
        .lines()
        .filter(|l| l.contains(" gazes ("))
        .map(|l| {
            let mut w = l.split_whitespace();
            (w.next().unwrap(), w.next().unwrap().parse().unwrap())
        })
        .collect();
    assert_eq!(
        by_origin.iter().map(|(_, n)| n).sum::<u64>(),
        used,
        "{text}"
    );
    assert!(
        by_origin.iter().any(|(o, n)| *o == "Route" && *n > 0),
        "{text}"
    );
    // The rig time beyond frame periods is split without remainder: the
    // stage boundaries, the short hops and each kind of long hop add up
    // to the whole (to the rounding of the printed figures).
    let ms = |l: &str| -> f64 { l.split_whitespace().last().unwrap().parse().unwrap() };
    let lines: Vec<&str> = text.lines().collect();
    let row = |name: &str| {
        let l = lines.iter().find(|l| l.trim_start().starts_with(name));
        l.unwrap_or_else(|| panic!("no {name} row: {text}"))
    };
    let all = ms(row("all "));
    let first = |l: &&str| l.trim_start().starts_with("long hops by where");
    let long: Vec<f64> = lines
        .iter()
        .skip_while(|l| !first(l))
        .skip(1)
        .take_while(|l| !l.starts_with("at "))
        .map(|l| ms(l))
        .collect();
    let words: Vec<&str> = row("stage boundaries").split_whitespace().collect();
    let boundaries: f64 = words[2].parse().unwrap();
    // One boundary before each stage after the first, each counted.
    let stages = report["stages"].as_u64().unwrap();
    assert!(stages >= 2, "{report}");
    assert_eq!(words[3], format!("({}", stages - 1), "{text}");
    assert!(boundaries > 0.0, "{text}");
    let parts = boundaries + ms(row("short hops")) + long.iter().sum::<f64>();
    // Each printed part and the whole are rounded to 0.05 ms.
    let rounding = 0.05 * (long.len() + 3) as f64 + 1e-9;
    assert!(
        all > 0.0 && (parts - all).abs() <= rounding,
        "{parts} against {all}: {text}"
    );
    // And the whole is the run's own rig time from its first gaze, less
    // its frame periods, to within what lies outside the census: the
    // first gaze's move after the map wait and the run's end (the last
    // exposure, the detector's tail), against the one period it counts:
    // 3.3 ms on this run. (A census without its one boundary, 2.3 ms,
    // would be 5.6 ms off.)
    let wait = report["host_charged"]["map_wait_s"].as_f64().unwrap();
    let searched_ms = (report["rig_time_s"].as_f64().unwrap() - wait) * 1e3;
    let periods_ms = used as f64 * 1e3 / 437.0;
    let off = searched_ms - periods_ms - all;
    assert!((0.0..4.0).contains(&off), "{off} ms off: {text}");
}
