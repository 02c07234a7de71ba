//! `saccade bench --suite speed`: where a stage's host time goes, how many
//! gazes per second the host and the rig sustain against the search
//! camera's 437 frames per second, and how a stage's cost grows with its
//! particle count (10² to 10⁵).
//!
//! Host figures exclude the simulator's own work (rendering frames and
//! scoring against ground truth), which a real rig does not do; both are
//! reported beside them. Runs are made one at a time, so that no run's
//! timing shares the machine with another's.

use crate::error::Result;
use crate::run::{RunReport, RunSetup, build_search, drive};
use crate::sim::{Knobs, Preset, generate};
use crate::timing::SetTimes;
use saccade_components::search::{Method, SearchConfig};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::Ordering;

/// The search camera's frame rate: the most gazes a second the rig makes.
pub const CAMERA_FPS: f64 = 437.0;

/// Bytes one search frame holds (224 × 224 RGB): a stage keeps its frames
/// until the next stage begins.
const FRAME_BYTES: u64 = 224 * 224 * 3;

/// Mean host seconds per stage in each set, for one method.
#[derive(Clone, Debug, Serialize)]
pub struct StageCost {
    pub method: String,
    pub runs: usize,
    pub stages: usize,
    pub gazes: u32,
    pub per_stage_s: SetTimes,
    /// Of Capture and Acquire: the simulator rendering frames.
    pub render_per_stage_s: f64,
}

/// Throughput of one detector under `ppm-ps`.
#[derive(Clone, Debug, Serialize)]
pub struct Throughput {
    pub detector: String,
    pub runs: usize,
    pub detector_ms_per_frame: f64,
    /// Gazes per host second with the simulator's rendering and scoring
    /// taken out: what the host keeps up with on a real rig.
    pub host_gazes_per_s: f64,
    /// Gazes per rig second: mirror moves, settling and exposures.
    pub rig_gazes_per_s: f64,
    pub error: Option<String>,
}

/// One stage of `particles` gazes (the search's second stage, drawn from
/// the proposal around what the first stage found).
#[derive(Clone, Debug, Serialize)]
pub struct ScalePoint {
    pub particles: u32,
    pub sets_s: SetTimes,
    pub render_s: f64,
    pub detector_s: f64,
    /// Everything but rendering and the detector: the framework's own work.
    pub framework_s: f64,
    pub total_s: f64,
    pub skipped: Option<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SpeedResults {
    pub seeds: u64,
    pub stage_costs: Vec<StageCost>,
    pub throughput: Vec<Throughput>,
    pub scaling: Vec<ScalePoint>,
    /// Least-squares slope of log(cost) against log(particles).
    pub scaling_exponent_total: f64,
    pub scaling_exponent_framework: f64,
    /// Per detector: rig gazes/s and time to recall, host charged and free.
    pub host: Vec<super::host::HostRow>,
    /// Per detector: the cost model's figures as these runs measured them.
    pub measured_costs: Vec<(String, super::host::MeasuredCosts)>,
}

/// Particle counts from 10² up to `max`, half a decade apart.
pub fn particle_grid(max: u32) -> Vec<u32> {
    (0..)
        .map(|k| 10f64.powf(2.0 + 0.5 * k as f64).round() as u32)
        .take_while(|&n| n <= max)
        .collect()
}

/// The slope of `ln y` against `ln x`: 1 for cost that grows linearly.
pub fn log_log_slope(points: &[(f64, f64)]) -> f64 {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return f64::NAN;
    }
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx
}

fn run(
    method: Method,
    seed: u64,
    detector: &str,
    ctx: &super::run::BenchContext,
) -> std::result::Result<RunReport, String> {
    let budget = SearchConfig::default().budget;
    super::run::run_outdoor(method, detector, seed, budget, &Knobs::default(), ctx)
}

/// Host time of the simulator's own work in a run: rendering and scoring.
fn simulator_s(r: &RunReport) -> f64 {
    r.render_time_s + r.scoring_time_s
}

fn stage_cost(method: Method, reports: &[RunReport]) -> StageCost {
    let rows: Vec<&SetTimes> = reports
        .iter()
        .flat_map(|r| &r.per_stage_set_time_s)
        .collect();
    let mut sum = [0.0; 9];
    for r in &rows {
        for (s, v) in sum.iter_mut().zip(r.to_array()) {
            *s += v;
        }
    }
    let n = rows.len().max(1) as f64;
    StageCost {
        method: method.name().into(),
        runs: reports.len(),
        stages: rows.len(),
        gazes: reports.iter().map(|r| r.particles_used).sum(),
        per_stage_s: SetTimes::from_array(sum.map(|v| v / n)),
        render_per_stage_s: reports.iter().map(|r| r.render_time_s).sum::<f64>() / n,
    }
}

fn throughput(detector: &str, reports: &[RunReport], error: Option<String>) -> Throughput {
    let n = reports.len().max(1) as f64;
    let mean = |f: &dyn Fn(&RunReport) -> f64| reports.iter().map(f).sum::<f64>() / n;
    Throughput {
        detector: detector.into(),
        runs: reports.len(),
        detector_ms_per_frame: mean(&|r| r.detector_per_frame_time_s * 1e3),
        // Detect's wait replaced by the detector's whole time: a real rig
        // has no rendering for detection to hide behind.
        host_gazes_per_s: mean(&|r| {
            let host = r.compute_time_s - simulator_s(r) - r.recording_time_s + r.detector_time_s
                - r.set_time_s.detect;
            r.particles_used as f64 / host.max(1e-9)
        }),
        rig_gazes_per_s: mean(&|r| r.particles_used as f64 / r.rig_time_s.max(1e-9)),
        error,
    }
}

/// Memory a stage of `n` frames needs, and whether the machine has it.
fn memory_check(n: u32) -> Option<String> {
    let need = n as u64 * FRAME_BYTES;
    let available = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| {
            m.lines()
                .find(|l| l.starts_with("MemAvailable:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map(|kb| kb * 1024)?;
    (need + need / 4 > available).then(|| {
        format!(
            "skipped: {n} frames need {:.1} GB, {:.1} GB available",
            need as f64 / 1e9,
            available as f64 / 1e9
        )
    })
}

/// The second stage of a `ppm-ps` search on scene 0 with `n` particles.
pub fn scale_point(n: u32) -> std::result::Result<ScalePoint, String> {
    if let Some(why) = memory_check(n) {
        return Ok(ScalePoint {
            particles: n,
            sets_s: SetTimes::default(),
            render_s: f64::NAN,
            detector_s: f64::NAN,
            framework_s: f64::NAN,
            total_s: f64::NAN,
            skipped: Some(why),
        });
    }
    let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default())?;
    let first = SearchConfig::default().first_stage;
    let config = SearchConfig {
        stage_size: n,
        budget: first + n,
        ..Default::default()
    };
    // The pixel-rule pair: the framework's growth is the point, and a
    // learned detector would spend minutes on the largest stage's frames.
    let setup = RunSetup {
        detector: "builtin".into(),
        segmenter: "builtin".into(),
        ..RunSetup::simulated(scene, config)
    };
    let mut search = build_search(setup)?;
    // Stage 0, then stage 1 with the render and detector clocks read apart.
    search.step();
    let (render0, detect0) = (
        search.times.render_ns.load(Ordering::Relaxed),
        search.times.detector_ns.load(Ordering::Relaxed),
    );
    drive(&mut search, None, &mut |_| {});
    let render_s = (search.times.render_ns.load(Ordering::Relaxed) - render0) as f64 * 1e-9;
    let detector_s = (search.times.detector_ns.load(Ordering::Relaxed) - detect0) as f64 * 1e-9;
    let clock = search.app.world().resource::<crate::timing::SetClock>();
    let sets_s = clock
        .updates
        .get(1)
        .map(SetTimes::from_ns)
        .ok_or("the search ended before its second stage")?;
    let total_s = sets_s.total();
    Ok(ScalePoint {
        particles: n,
        sets_s,
        render_s,
        detector_s,
        // The stage waited for the detector's thread in Detect.
        framework_s: (total_s - render_s - sets_s.detect).max(0.0),
        total_s,
        skipped: None,
    })
}

/// Runs the speed suite.
pub fn run_speed(
    seeds: u64,
    quick: bool,
    detectors: &[String],
    ctx: &super::run::BenchContext,
    max_particles: u32,
) -> std::result::Result<SpeedResults, String> {
    let seeds = if quick { 1 } else { seeds.min(5) };
    let total_steps = Method::ALL.len() as u64 * seeds + 2 * detectors.len() as u64 * seeds;
    let grid = particle_grid(if quick {
        max_particles.min(1000)
    } else {
        max_particles
    });
    let mut step = 0;
    let mut tick = |what: &str| {
        step += 1;
        eprint!("\r[{step}/{}] {what:<40}", total_steps + grid.len() as u64);
    };
    let mut stage_costs = Vec::new();
    for m in Method::ALL {
        let mut reports = Vec::new();
        for seed in 0..seeds {
            tick(&format!("{} seed {seed}", m.name()));
            reports.push(run(m, seed, crate::models::DEFAULT_DETECTOR, ctx)?);
        }
        stage_costs.push(stage_cost(m, &reports));
    }
    let (mut through, mut host, mut measured_costs) = (Vec::new(), Vec::new(), Vec::new());
    let label_map = super::host::label_map_ms(seeds)?;
    let free_ctx = super::run::BenchContext {
        host_time: saccade_components::HostTimeMode::None,
        ..ctx.clone()
    };
    for d in detectors {
        let (mut reports, mut free, mut error) = (Vec::new(), Vec::new(), None);
        for seed in 0..seeds {
            tick(&format!("{d} seed {seed}"));
            let pair = run(Method::PpmPs, seed, d, ctx).and_then(|r| {
                tick(&format!("{d} seed {seed}, free host"));
                Ok((r, run(Method::PpmPs, seed, d, &free_ctx)?))
            });
            match pair {
                Ok((r, f)) => {
                    reports.push(r);
                    free.push(f);
                }
                Err(e) => {
                    error = Some(e);
                    break;
                }
            }
        }
        let (charged, free): (Vec<&RunReport>, Vec<&RunReport>) =
            (reports.iter().collect(), free.iter().collect());
        if !charged.is_empty() {
            host.push(super::host::HostRow::of(d, &charged, &free));
            let costs = super::host::MeasuredCosts::of(&charged, label_map);
            measured_costs.push((d.clone(), costs));
        }
        through.push(throughput(d, &reports, error));
    }
    let mut scaling = Vec::new();
    for &n in &grid {
        tick(&format!("{n} particles"));
        scaling.push(scale_point(n)?);
    }
    eprintln!();
    let measured: Vec<&ScalePoint> = scaling.iter().filter(|p| p.skipped.is_none()).collect();
    let slope = |f: &dyn Fn(&ScalePoint) -> f64| {
        log_log_slope(
            &measured
                .iter()
                .map(|p| (p.particles as f64, f(p)))
                .collect::<Vec<_>>(),
        )
    };
    Ok(SpeedResults {
        seeds,
        scaling_exponent_total: slope(&|p| p.total_s),
        scaling_exponent_framework: slope(&|p| p.framework_s),
        stage_costs,
        throughput: through,
        scaling,
        host,
        measured_costs,
    })
}

fn ms(s: f64) -> String {
    if s.is_finite() {
        format!("{:.3}", s * 1e3)
    } else {
        "–".into()
    }
}

/// Writes speed.json, the CSV files, speed.md and the scaling plot.
pub fn write_speed(results: &SpeedResults, dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(
        dir.join("speed.json"),
        serde_json::to_string_pretty(results).expect("results serialise"),
    )?;
    let mut md = format!(
        "# saccade bench --suite speed\n\npaper-outdoor, scene seeds 0..{}, search seed 0, one run at a time. \
         Host time is wall-clock time on this machine; rendering and scoring are the simulator's and are \
         shown apart.\n",
        results.seeds
    );
    // Per-stage cost.
    let names = SetTimes::NAMES;
    let _ = writeln!(
        md,
        "\n## Host time per stage, ms (mean over stages; the default learned pair, 400 gazes)\n\n| method | {} | total | of which rendering | per gaze, µs |\n| --- |{}",
        names.join(" | "),
        " --- |".repeat(names.len() + 3)
    );
    let mut csv = format!("method,{},total_s,render_s,stages,gazes\n", names.join(","));
    for c in &results.stage_costs {
        let a = c.per_stage_s.to_array();
        let total = c.per_stage_s.total();
        let per_gaze = (total - c.render_per_stage_s) * c.stages as f64 / c.gazes.max(1) as f64;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.0} |",
            c.method,
            a.iter().map(|v| ms(*v)).collect::<Vec<_>>().join(" | "),
            ms(total),
            ms(c.render_per_stage_s),
            per_gaze * 1e6
        );
        let _ = writeln!(
            csv,
            "{},{},{total:.6},{:.6},{},{}",
            c.method,
            a.iter()
                .map(|v| format!("{v:.6}"))
                .collect::<Vec<_>>()
                .join(","),
            c.render_per_stage_s,
            c.stages,
            c.gazes
        );
    }
    std::fs::write(dir.join("stage_cost.csv"), csv)?;
    let _ = writeln!(
        md,
        "\nPer gaze: a stage's host time less rendering, over its gazes."
    );
    // Throughput.
    let _ = writeln!(
        md,
        "\n## Gazes per second, ppm-ps, 400 gazes (camera limit {CAMERA_FPS} /s)\n\n\
         | detector | ms per frame | host gazes/s | host / camera | rig gazes/s | rig / camera |\n\
         | --- | --- | --- | --- | --- | --- |"
    );
    let mut csv = String::from(
        "detector,detector_ms_per_frame,host_gazes_per_s,host_share_of_camera,rig_gazes_per_s,rig_share_of_camera\n",
    );
    for t in &results.throughput {
        if t.runs == 0 {
            let why = t.error.clone().unwrap_or_default();
            let _ = writeln!(md, "| {} | not run: {why} | | | | |", t.detector);
            continue;
        }
        let _ = writeln!(
            md,
            "| {} | {:.2} | {:.0} | {:.0} % | {:.0} | {:.0} % |",
            t.detector,
            t.detector_ms_per_frame,
            t.host_gazes_per_s,
            100.0 * t.host_gazes_per_s / CAMERA_FPS,
            t.rig_gazes_per_s,
            100.0 * t.rig_gazes_per_s / CAMERA_FPS
        );
        let _ = writeln!(
            csv,
            "{},{:.4},{:.1},{:.4},{:.1},{:.4}",
            t.detector,
            t.detector_ms_per_frame,
            t.host_gazes_per_s,
            t.host_gazes_per_s / CAMERA_FPS,
            t.rig_gazes_per_s,
            t.rig_gazes_per_s / CAMERA_FPS
        );
    }
    std::fs::write(dir.join("throughput.csv"), csv)?;
    let _ = writeln!(
        md,
        "\nHost gazes/s leave out rendering and scoring (a rig's cameras deliver the frames); \
         rig gazes/s count mirror moves, settling and exposures, and the host's work as the \
         runs' `--host-time` charged it."
    );
    let csv = super::host::write_rows(&results.host, &mut md);
    std::fs::write(dir.join("host_time.csv"), csv)?;
    super::host::write_costs(&results.measured_costs, &mut md);
    // Scaling.
    let _ = writeln!(
        md,
        "\n## One stage's cost against its particles (ppm-ps, stage 1)\n\n\
         | particles | sample | steer | acquire | of which rendering | detect | refine | reweight | record | framework | total, ms | per particle, µs |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut csv = String::from(
        "particles,sample_s,steer_s,acquire_s,render_s,detect_s,refine_s,reweight_s,record_s,framework_s,total_s\n",
    );
    for p in &results.scaling {
        if let Some(why) = &p.skipped {
            let _ = writeln!(md, "| {} | {why} | | | | | | | | | | |", p.particles);
            continue;
        }
        let s = &p.sets_s;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} |",
            p.particles,
            ms(s.sample),
            ms(s.steer),
            ms(s.acquire),
            ms(p.render_s),
            ms(s.detect),
            ms(s.refine),
            ms(s.reweight),
            ms(s.record),
            ms(p.framework_s),
            ms(p.total_s),
            p.total_s / p.particles as f64 * 1e6
        );
        let _ = writeln!(
            csv,
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            p.particles,
            s.sample,
            s.steer,
            s.acquire,
            p.render_s,
            s.detect,
            s.refine,
            s.reweight,
            s.record,
            p.framework_s,
            p.total_s
        );
    }
    std::fs::write(dir.join("scaling.csv"), csv)?;
    let _ = writeln!(
        md,
        "\nFramework: the stage less rendering and the detector. Growth exponent (slope of log cost \
         against log particles; 1 is linear): total {:.3}, framework {:.3}.",
        results.scaling_exponent_total, results.scaling_exponent_framework
    );
    let measured: Vec<&ScalePoint> = results
        .scaling
        .iter()
        .filter(|p| p.skipped.is_none())
        .collect();
    let line =
        |name: &str, colour: usize, f: &dyn Fn(&ScalePoint) -> f64| crate::bench::plot::Series {
            name: name.into(),
            colour: crate::bench::plot::PALETTE[colour],
            points: measured
                .iter()
                .map(|p| (p.particles as f64, f(p) * 1e3, 0.0))
                .collect(),
            scatter: false,
        };
    let hi = measured.last().map_or(1e5, |p| p.particles as f64);
    let top = measured.iter().map(|p| p.total_s * 1e3).fold(1.0, f64::max);
    let low = measured
        .iter()
        .map(|p| p.framework_s.min(p.detector_s) * 1e3)
        .filter(|v| *v > 0.0)
        .fold(top, f64::min);
    let first = measured.first().map_or(100.0, |p| p.particles as f64);
    let reference = crate::bench::plot::Series {
        name: "linear".into(),
        colour: crate::bench::plot::PALETTE[7],
        points: measured
            .first()
            .map(|p| {
                vec![
                    (first, p.total_s * 1e3, 0.0),
                    (hi, p.total_s * 1e3 * hi / first, 0.0),
                ]
            })
            .unwrap_or_default(),
        scatter: false,
    };
    let chart = crate::bench::plot::Chart {
        title: "One stage's host time against its particles".into(),
        x_label: "particles in the stage".into(),
        y_label: "ms".into(),
        x_range: (first, hi),
        y_range: (low * 0.5, top * 2.0),
        log_axes: true,
        series: vec![
            line("total", 0, &|p| p.total_s),
            line("detector", 1, &|p| p.detector_s),
            line("rendering", 2, &|p| p.render_s),
            line("framework", 3, &|p| p.framework_s),
            reference,
        ],
    };
    crate::bench::plot::draw(&chart)
        .save(dir.join("scaling.png"))
        .map_err(std::io::Error::other)?;
    let _ = writeln!(md, "\n![{}](scaling.png)", chart.title);
    std::fs::write(dir.join("speed.md"), md)
}

/// `saccade bench --suite speed`.
pub fn speed_command(
    seeds: u64,
    quick: bool,
    detectors: &[String],
    ctx: &super::run::BenchContext,
    max_particles: u32,
    out: &Path,
) -> Result<()> {
    let start = std::time::Instant::now();
    let results = run_speed(seeds, quick, detectors, ctx, max_particles)
        .map_err(crate::error::Error::Usage)?;
    write_speed(&results, out).map_err(|e| crate::error::Error::Write {
        path: out.to_path_buf(),
        message: e.to_string(),
    })?;
    eprintln!(
        "speed suite in {:.0} s; wrote {}",
        start.elapsed().as_secs_f64(),
        out.join("speed.md").display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_particle_grid_steps_half_a_decade_from_a_hundred() {
        assert_eq!(
            particle_grid(100_000),
            vec![100, 316, 1000, 3162, 10_000, 31_623, 100_000]
        );
        assert_eq!(particle_grid(999), vec![100, 316]);
    }

    #[test]
    fn the_log_log_slope_of_a_power_law_is_its_exponent() {
        let linear: Vec<(f64, f64)> = [1.0, 10.0, 100.0].iter().map(|&x| (x, 3.0 * x)).collect();
        assert!((log_log_slope(&linear) - 1.0).abs() < 1e-12);
        let square: Vec<(f64, f64)> = [2.0, 4.0, 8.0].iter().map(|&x| (x, x * x)).collect();
        assert!((log_log_slope(&square) - 2.0).abs() < 1e-12);
        assert!(log_log_slope(&[(1.0, 1.0)]).is_nan());
    }
}
