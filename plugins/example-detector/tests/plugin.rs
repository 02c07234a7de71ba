//! The plugin registered, a search run with it, and the plugin's own binary.

use saccade::components::search::SearchConfig;
use saccade::models::ModelRegistry;
use saccade::run::{RunSetup, run_search};
use saccade::sim::{Knobs, Preset, generate};
use saccade_example_detector::ContrastDetectorPlugin;

#[test]
fn the_registry_knows_the_plugin_and_a_search_runs_with_it() {
    let registry = ModelRegistry::with_plugins(ContrastDetectorPlugin);
    assert_eq!(
        registry.detector_names(),
        vec!["builtin", "contrast", "onnx"]
    );
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).unwrap();
    let config = SearchConfig {
        budget: 80,
        ..Default::default()
    };
    let setup = RunSetup {
        detector: "contrast:threshold=70".into(),
        registry,
        ..RunSetup::simulated(scene, config)
    };
    let (report, _) = run_search(setup, |_| {}).unwrap();
    assert_eq!(report.particles_used, 80);
    assert_eq!(report.detector, "contrast:threshold=70");
    assert!(report.per_stage.iter().map(|r| r.detections).sum::<u32>() > 0);
}

#[test]
fn the_plugin_binary_runs_the_whole_program_with_it() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_saccade-example"))
        .args([
            "run",
            "--detector",
            "contrast",
            "--budget",
            "70",
            "--json",
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["detector"], "contrast");
    assert_eq!(v["particles_used"], 70);
    // The stock binary does not know it and says which it knows.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_saccade-example"))
        .args(["run", "--detector", "nope", "--budget", "10"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("known: builtin, contrast, onnx"), "{err}");
}
