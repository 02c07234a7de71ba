//! The plugins in a search's App, a search run with them, and the plugins'
//! own binary: its detector found by name, and its system changing the run
//! end to end through `main_with`.

use saccade::components::search::SearchConfig;
use saccade::prelude::*;
use saccade::recording::load::Recording;
use saccade::recording::records::{ParticleRecord, Stamped};
use saccade::run::{RunSetup, build_search, run_search};
use saccade::sim::{Knobs, Preset, generate};
use saccade_example_detector::{ContrastDetectorPlugin, EdgeMargin, EdgeMarginPlugin};
use std::process::Command;

fn setup(budget: u32, plugins: SearchPlugins) -> RunSetup {
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).unwrap();
    let config = SearchConfig {
        budget,
        ..Default::default()
    };
    RunSetup {
        plugins,
        ..RunSetup::simulated(scene, config)
    }
}

/// 104 gazes with the contrast detector and the edge margin.
fn with_both_plugins() -> RunSetup {
    let plugins = SearchPlugins::new()
        .with(ContrastDetectorPlugin)
        .with(EdgeMarginPlugin { margin_deg: 2.0 });
    // With the pixel-rule segmenter: the learned one puts the first 104
    // gazes on targets away from the field's edge, and the test wants the
    // margin to have moved some.
    RunSetup {
        detector: "contrast:threshold=70".into(),
        segmenter: "builtin".into(),
        ..setup(104, plugins)
    }
}

#[test]
fn a_search_runs_with_the_plugins_detector_and_its_system_in_its_app() {
    let s = with_both_plugins();
    let search = build_search(s).unwrap();
    let registry = search
        .app
        .world()
        .resource::<saccade::models::ModelRegistry>();
    assert_eq!(
        registry.detector_names(),
        vec!["builtin", "contrast", "learned", "onnx"]
    );
    let s = with_both_plugins();
    let (report, search) = run_search(s, |_| {}).unwrap();
    assert_eq!(report.particles_used, 104);
    assert_eq!(report.detector, "contrast:threshold=70");
    assert!(report.per_stage.iter().map(|r| r.detections).sum::<u32>() > 0);
    // The plugin's system ran in the search's own schedule.
    let margin = search.app.world().resource::<EdgeMargin>();
    assert!(margin.moved > 0, "{margin:?}");
}

/// Every gaze of a recording.
fn gazes(path: &std::path::Path) -> Vec<[f64; 2]> {
    let rec = Recording::read(&std::fs::read(path).unwrap()).unwrap();
    rec.stages
        .values()
        .flat_map(|s| {
            let p: Stamped<ParticleRecord> =
                serde_json::from_slice(s.particles.as_deref().unwrap()).unwrap();
            p.items.into_iter().map(|i| i.gaze)
        })
        .collect()
}

#[test]
fn the_plugin_binary_runs_the_whole_program_and_its_system_changes_the_run() {
    let dir = std::env::temp_dir().join(format!("saccade-plugin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (mine, stock) = (dir.join("plugin.mcap"), dir.join("stock.mcap"));
    let args = |file: &std::path::Path| {
        vec![
            "run".to_string(),
            "--budget".into(),
            "200".into(),
            "--json".into(),
            "--record".into(),
            file.to_str().unwrap().into(),
        ]
    };
    let out = Command::new(env!("CARGO_BIN_EXE_saccade-example"))
        .args(args(&mine))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("edge-margin: stage 0:"), "{err}");
    // The stock program on the same run: the same flags, no plugin.
    let saccade =
        std::path::Path::new(env!("CARGO_BIN_EXE_saccade-example")).with_file_name("saccade");
    let stock_out = Command::new(&saccade).args(args(&stock)).output().unwrap();
    assert!(stock_out.status.success());
    assert!(!String::from_utf8_lossy(&stock_out.stderr).contains("edge-margin"));
    // Within 2° of the ±20° field's edge: some stock gazes, none of the
    // plugin's.
    let near_edge = |g: &[f64; 2]| g[0].abs() > 18.0 + 1e-9 || g[1].abs() > 18.0 + 1e-9;
    let stock_near = gazes(&stock).iter().filter(|g| near_edge(g)).count();
    assert!(stock_near > 0, "the stock run never came near the edge");
    assert_eq!(gazes(&mine).iter().filter(|g| near_edge(g)).count(), 0);
    // Its replay verifies only with the plugin: the plugin binary replays
    // it bit for bit, the stock one leaves the recording.
    let replay = |bin: &std::path::Path| {
        Command::new(bin)
            .args(["replay", mine.to_str().unwrap(), "--verify", "--quiet"])
            .output()
            .unwrap()
    };
    let with = replay(std::path::Path::new(env!("CARGO_BIN_EXE_saccade-example")));
    assert!(
        with.status.success(),
        "{}",
        String::from_utf8_lossy(&with.stderr)
    );
    let without = replay(&saccade);
    assert_eq!(without.status.code(), Some(1));
    // An unknown detector names the plugin's among the known ones.
    let out = Command::new(env!("CARGO_BIN_EXE_saccade-example"))
        .args(["run", "--detector", "nope", "--budget", "10"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("known: builtin, contrast, learned, onnx"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
