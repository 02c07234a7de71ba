//! `saccade bench --suite paper --quick`: every table and file is there,
//! numbers are in range, and raster's recall never falls as its budget grows.
//! Structural checks only: the figures themselves are reported, not tested.

mod common;
use common::saccade;

#[test]
fn the_quick_paper_suite_writes_every_table_and_file() {
    let out = common::scratch("bench", "quick");
    let o = saccade(&[
        "bench",
        "--suite",
        "paper",
        "--quick",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "results.json",
        "report.md",
        "recall_vs_gazes.csv",
        "recall_vs_rig_time.csv",
        "recall_vs_high_prob.csv",
        "detectors.csv",
        "host_time.csv",
        "deviation.csv",
        "recall_vs_gazes.png",
        "recall_vs_rig_time.png",
        "recall_vs_high_prob.png",
        "deviation.png",
        "sigma.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for png in ["recall_vs_gazes.png", "deviation.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{png} is a PNG");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("![Recall against gazes"),
        "report.md links its plots"
    );
    for section in [
        "## Recall against gazes",
        "## Recall against rig time",
        "(Table I)",
        "(Table II)",
        "## The host's work in rig time",
        "## Deviation",
    ] {
        assert!(md.contains(section), "report.md lacks {section}");
    }
    for m in ["ppm-ps", "ppm", "rpm", "mpf", "raster"] {
        assert!(md.contains(&format!("| {m} |")), "report.md lacks {m}");
    }
    assert!(md.contains("σ after the search"), "report.md lacks σ");
    // Table II has every default detector: the learned pair on both
    // engines, the pixel rule with the learned segmenter and the
    // pixel-rule pair.
    for d in [
        "learned",
        "learned:backend=ort+learned:backend=ort",
        "builtin",
        "builtin+builtin",
    ] {
        let row = format!("| {d} | yes (ppm-ps) | ");
        assert!(md.contains(&row), "Table II lacks {d}");
        assert!(!md.contains(&format!("{row}not run")), "{d} did not run");
    }
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    let runs = v["runs"].as_array().unwrap();
    assert!(!runs.is_empty());
    for run in runs {
        let Some(r) = run["report"].as_object() else {
            panic!("a run failed: {}", run["error"]);
        };
        for key in ["recall", "recall_full", "ap", "panorama_recall"] {
            let x = r[key].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x), "{key} = {x}");
        }
        // The sets' host time is part of the run's compute time.
        let sets: f64 = r["set_time_s"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_f64().unwrap())
            .sum();
        assert!(sets > 0.0 && sets <= r["compute_time_s"].as_f64().unwrap());
        if run["job"]["method"] == "raster" {
            let mut last = 0.0;
            for row in r["per_stage"].as_array().unwrap() {
                let recall = row["recall"].as_f64().unwrap();
                assert!(recall >= last, "raster recall fell: {last} → {recall}");
                last = recall;
            }
        }
    }
    // Every CSV mean is within [0, 1] where it is a recall.
    let csv = std::fs::read_to_string(out.join("recall_vs_gazes.csv")).unwrap();
    for line in csv.lines().skip(1) {
        let mean: f64 = line.split(',').nth(2).unwrap().parse().unwrap();
        assert!((0.0..=1.0).contains(&mean), "{line}");
    }
}

#[test]
fn the_quick_speed_suite_writes_its_tables_and_plot() {
    let out = common::scratch("bench", "speed");
    let o = saccade(&[
        "bench",
        "--suite",
        "speed",
        "--quick",
        "--detectors",
        "builtin",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "speed.json",
        "speed.md",
        "stage_cost.csv",
        "throughput.csv",
        "scaling.csv",
        "scaling.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let md = std::fs::read_to_string(out.join("speed.md")).unwrap();
    for m in ["ppm-ps", "ppm", "rpm", "mpf", "raster", "builtin"] {
        assert!(md.contains(&format!("| {m} |")), "speed.md lacks {m}");
    }
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("speed.json")).unwrap()).unwrap();
    let points = v["scaling"].as_array().unwrap();
    let counts: Vec<u64> = points
        .iter()
        .map(|p| p["particles"].as_u64().unwrap())
        .collect();
    assert_eq!(counts, [100, 316, 1000]);
    for p in points {
        let f = |k: &str| p[k].as_f64().unwrap();
        assert!(f("total_s") > 0.0);
        // The detector works on its thread during Acquire's rendering: what
        // the stage waited for it is the Detect set's time.
        let detect_wait = p["sets_s"]["detect"].as_f64().unwrap();
        assert!(f("render_s") + detect_wait <= f("total_s"), "{p}");
        assert!(f("detector_s") > 0.0 && f("framework_s") >= 0.0, "{p}");
    }
    for t in v["throughput"].as_array().unwrap() {
        assert!(t["host_gazes_per_s"].as_f64().unwrap() > 0.0);
        let rig = t["rig_gazes_per_s"].as_f64().unwrap();
        assert!(
            rig > 0.0 && rig <= 437.0 + 1e-6,
            "the rig cannot outrun its camera: {rig}"
        );
    }
    // The host's work: charged, the rig is slower than a free host's, and
    // the cost model as measured is a rig file's table.
    let h = &v["host"][0];
    let (charged, free) = (
        h["rig_gazes_per_s"][0].as_f64().unwrap(),
        h["rig_gazes_per_s"][1].as_f64().unwrap(),
    );
    assert!(charged < free, "{charged} against a free host's {free}");
    assert!(h["host_charged_s"].as_f64().unwrap() > 0.0);
    assert!(md.contains("[host_time]\ndetector_ms_per_frame = "), "{md}");
    assert!(md.contains("\nlabel_map_ms_per_panorama = "), "{md}");
    assert!(out.join("host_time.csv").is_file());
}

#[test]
fn a_scaling_range_below_a_hundred_is_refused() {
    let o = saccade(&["bench", "--suite", "speed", "--max-particles", "50"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--max-particles"));
}

#[test]
fn zero_seeds_is_refused() {
    let o = saccade(&["bench", "--seeds", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--seeds must be at least 1"));
}
