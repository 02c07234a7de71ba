//! The paper suite's outputs: `results.json`, one CSV file per experiment,
//! the charts and `report.md` with every table.

use super::jobs::{HIGH_PROB, Job, Outcome, Results};
use super::run::{recall_at_budget, recall_at_rig_time};
use crate::run::RunReport;
use saccade_components::search::Method;
use std::fmt::Write as _;

fn mean_sd(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

fn reports<'a>(
    runs: &'a [Outcome],
    pick: impl Fn(&Job) -> bool + 'a,
) -> impl Iterator<Item = &'a RunReport> + 'a {
    runs.iter()
        .filter(move |o| pick(&o.job))
        .filter_map(|o| o.report.as_ref())
}

/// One recall curve of every method: a Markdown table (mean ± sd at each
/// point) appended to `md`, and its CSV.
fn recall_curve(
    runs: &[Outcome],
    md: &mut String,
    title: &str,
    column: &str,
    points: &[(String, f64)],
    plotted: &[f64],
    at: impl Fn(&RunReport, f64) -> f64,
) -> (String, Vec<crate::bench::plot::Series>) {
    let mut csv = format!("method,{column},recall_mean,recall_sd\n");
    let mut series = Vec::new();
    let names: Vec<&str> = points.iter().map(|(n, _)| n.as_str()).collect();
    let _ = writeln!(
        md,
        "\n## {title}\n\n| method | {} |\n| --- |{}",
        names.join(" | "),
        " --- |".repeat(points.len())
    );
    for (i, m) in Method::ALL.into_iter().enumerate() {
        let rs: Vec<&RunReport> =
            reports(runs, |j| j.experiment == "recall" && j.method == m.name()).collect();
        let mut cells = Vec::new();
        let mut line = Vec::new();
        for (_, x) in points {
            let (mean, sd) = mean_sd(&rs.iter().map(|r| at(r, *x)).collect::<Vec<_>>());
            cells.push(format!("{mean:.2} ± {sd:.2}"));
        }
        for x in plotted {
            let (mean, sd) = mean_sd(&rs.iter().map(|r| at(r, *x)).collect::<Vec<_>>());
            let _ = writeln!(csv, "{},{x},{mean:.4},{sd:.4}", m.name());
            line.push((*x, mean, sd));
        }
        let _ = writeln!(md, "| {} | {} |", m.name(), cells.join(" | "));
        series.push(crate::bench::plot::Series {
            name: m.name().into(),
            colour: crate::bench::plot::PALETTE[i],
            points: line,
            scatter: false,
        });
    }
    (csv, series)
}

/// Writes `chart` to `dir/name` and links it from the report.
fn write_chart(
    dir: &std::path::Path,
    name: &str,
    chart: &crate::bench::plot::Chart,
    md: &mut String,
) -> std::io::Result<()> {
    crate::bench::plot::draw(chart)
        .save(dir.join(name))
        .map_err(std::io::Error::other)?;
    let _ = writeln!(md, "\n![{}]({name})", chart.title);
    Ok(())
}

fn chart(
    title: &str,
    x: &str,
    y: &str,
    xs: (f64, f64),
    ys: (f64, f64),
    series: Vec<crate::bench::plot::Series>,
) -> crate::bench::plot::Chart {
    crate::bench::plot::Chart {
        title: title.into(),
        x_label: x.into(),
        y_label: y.into(),
        x_range: xs,
        y_range: ys,
        log_axes: false,
        series,
    }
}

/// Writes results.json, the CSV files and report.md into `dir`.
pub fn write_outputs(results: &Results, dir: &std::path::Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(
        dir.join("results.json"),
        serde_json::to_string_pretty(results).expect("results serialise"),
    )?;
    let runs = &results.runs;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# saccade bench --suite paper\n\npaper-outdoor, scene seeds 0..{}, search seed 0, the default pair (`{}`) unless said. \
         Mean ± sd over seeds.",
        results.seeds,
        crate::models::DEFAULT_DETECTOR
    );
    // 1. Recall against gazes and against rig time.
    let budgets: Vec<(String, f64)> = results
        .budgets
        .iter()
        .map(|&b| (format!("@{b}"), b as f64))
        .collect();
    let top = budgets.last().map_or(800.0, |b| b.1);
    let every_25: Vec<f64> = (0..=(top as u32) / 25).map(|k| k as f64 * 25.0).collect();
    let (csv, series) = recall_curve(
        runs,
        &mut md,
        "Recall against gazes",
        "budget",
        &budgets,
        &every_25,
        |r, b| recall_at_budget(r, b as u32),
    );
    std::fs::write(dir.join("recall_vs_gazes.csv"), csv)?;
    let c = chart(
        "Recall against gazes (mean ± sd)",
        "gazes",
        "recall",
        (0.0, top),
        (0.0, 1.0),
        series,
    );
    write_chart(dir, "recall_vs_gazes.png", &c, &mut md)?;
    let times: Vec<(String, f64)> = results
        .rig_times_s
        .iter()
        .map(|&t| (format!("{t} s"), t))
        .collect();
    let top = times.last().map_or(2.5, |t| t.1);
    let every_50ms: Vec<f64> = (0..=(top * 20.0).round() as u32)
        .map(|k| k as f64 * 0.05)
        .collect();
    let (csv, series) = recall_curve(
        runs,
        &mut md,
        "Recall against rig time",
        "rig_time_s",
        &times,
        &every_50ms,
        recall_at_rig_time,
    );
    std::fs::write(dir.join("recall_vs_rig_time.csv"), csv)?;
    let c = chart(
        "Recall against rig time (mean ± sd)",
        "rig time, s",
        "recall",
        (0.0, top),
        (0.0, 1.0),
        series,
    );
    write_chart(dir, "recall_vs_rig_time.png", &c, &mut md)?;
    // 2. Table I.
    let mut csv = String::from("high_prob,method,recall_mean,recall_sd\n");
    let table_methods = [Method::PpmPs, Method::Rpm, Method::Mpf];
    let mut lines: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); table_methods.len()];
    let _ = writeln!(
        md,
        "\n## Recall @400 against the share of high-probability regions (Table I)\n"
    );
    let _ = writeln!(
        md,
        "| share | ppm-ps | rpm | mpf |\n| --- | --- | --- | --- |"
    );
    for p in HIGH_PROB {
        let mut cells = Vec::new();
        for (i, m) in table_methods.into_iter().enumerate() {
            let v: Vec<f64> = reports(runs, |j| {
                j.experiment == "high-prob" && j.method == m.name() && j.high_prob == Some(p)
            })
            .map(|r| r.recall)
            .collect();
            let (mean, sd) = mean_sd(&v);
            let _ = writeln!(csv, "{p},{},{mean:.4},{sd:.4}", m.name());
            cells.push(format!("{mean:.2} ± {sd:.2}"));
            lines[i].push((p * 100.0, mean, sd));
        }
        let _ = writeln!(md, "| {:.0} % | {} |", p * 100.0, cells.join(" | "));
    }
    std::fs::write(dir.join("recall_vs_high_prob.csv"), csv)?;
    let series = table_methods
        .iter()
        .zip(lines)
        .map(|(m, points)| crate::bench::plot::Series {
            name: m.name().into(),
            colour: crate::bench::plot::PALETTE
                [Method::ALL.iter().position(|x| x == m).unwrap_or(0)],
            points,
            scatter: false,
        })
        .collect();
    let c = chart(
        "Recall @400 against the share of high-probability regions",
        "high-probability regions, % of the field",
        "recall",
        (20.0, 70.0),
        (0.0, 1.0),
        series,
    );
    write_chart(dir, "recall_vs_high_prob.png", &c, &mut md)?;
    // 3. Table II.
    let mut csv = String::from("detector,method,recall,ap,host_gazes_per_s,rig_gazes_per_s,runs\n");
    let _ = writeln!(
        md,
        "\n## Detectors with and without the PPM, 400 gazes (Table II)\n"
    );
    let _ = writeln!(
        md,
        "| detector | PPM | recall | AP | host gazes/s | rig gazes/s |\n| --- | --- | --- | --- | --- | --- |"
    );
    let mut detectors: Vec<&str> = Vec::new();
    for o in runs.iter().filter(|o| o.job.experiment == "detectors") {
        if !detectors.contains(&o.job.detector.as_str()) {
            detectors.push(&o.job.detector);
        }
    }
    for d in detectors {
        for (m, ppm) in [(Method::PpmPs, "yes (ppm-ps)"), (Method::Mpf, "no (mpf)")] {
            let pick =
                |j: &Job| j.experiment == "detectors" && j.detector == d && j.method == m.name();
            let rs: Vec<&RunReport> = reports(runs, pick).collect();
            if rs.is_empty() {
                let why = runs
                    .iter()
                    .find(|o| pick(&o.job))
                    .and_then(|o| o.error.clone())
                    .unwrap_or_default();
                let _ = writeln!(md, "| {d} | {ppm} | not run: {why} | | | |");
                continue;
            }
            let f = |g: &dyn Fn(&RunReport) -> f64| {
                mean_sd(&rs.iter().map(|r| g(r)).collect::<Vec<_>>()).0
            };
            let (recall, ap) = (f(&|r| r.recall), f(&|r| r.ap));
            let host = f(&|r| r.particles_used as f64 / r.compute_time_s.max(1e-9));
            let rig = f(&|r| r.particles_used as f64 / r.rig_time_s.max(1e-9));
            let _ = writeln!(
                csv,
                "{d},{},{recall:.4},{ap:.4},{host:.1},{rig:.1},{}",
                m.name(),
                rs.len()
            );
            // Three decimals: a recall of 0.945 must not read as 0.95.
            let _ = writeln!(
                md,
                "| {d} | {ppm} | {recall:.3} | {ap:.3} | {host:.0} | {rig:.0} |"
            );
        }
    }
    std::fs::write(dir.join("detectors.csv"), csv)?;
    // 3b. The host's work: the detectors' ppm-ps runs beside a free host's.
    let mut names: Vec<&str> = Vec::new();
    for o in runs.iter().filter(|o| o.job.experiment == "host-time") {
        if !names.contains(&o.job.detector.as_str()) {
            names.push(&o.job.detector);
        }
    }
    let rows: Vec<crate::bench::host::HostRow> = names
        .iter()
        .map(|&d| {
            let of = |experiment: &'static str| {
                reports(runs, move |j: &Job| {
                    j.experiment == experiment && j.detector == d && j.method == "ppm-ps"
                })
                .collect::<Vec<_>>()
            };
            crate::bench::host::HostRow::of(d, &of("detectors"), &of("host-time"))
        })
        .collect();
    if !rows.is_empty() {
        let csv = crate::bench::host::write_rows(&rows, &mut md);
        std::fs::write(dir.join("host_time.csv"), csv)?;
    }
    // 4. Deviation.
    let mut csv = String::from(
        "method,scene_seed,target,moving,dx_px,dy_px,sigma_before_x_px,sigma_before_y_px,sigma_after_x_px,sigma_after_y_px\n",
    );
    let mut scatter = Vec::new();
    let mut sigmas = Vec::new();
    let _ = writeln!(
        md,
        "\n## Deviation of found targets from the frame centre, px\n"
    );
    let _ = writeln!(
        md,
        "| method | targets | mean \\|offset\\| | static | moving | σ when first found | σ after the search |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for m in [Method::PpmPs, Method::Ppm] {
        let mut all = Vec::new();
        for o in runs
            .iter()
            .filter(|o| o.job.experiment == "recall" && o.job.method == m.name())
        {
            for d in o.report.iter().flat_map(|r| &r.deviations) {
                let _ = writeln!(
                    csv,
                    "{},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}",
                    m.name(),
                    o.job.scene_seed,
                    d.target,
                    d.moving,
                    d.offset_px.x,
                    d.offset_px.y,
                    d.sigma_before_px.x,
                    d.sigma_before_px.y,
                    d.sigma_after_px.x,
                    d.sigma_after_px.y
                );
                all.push(*d);
            }
        }
        let len = |ds: &[&crate::eval::Deviation]| {
            mean_sd(&ds.iter().map(|d| d.offset_px.length()).collect::<Vec<_>>()).0
        };
        for (moving, name) in [(false, "static"), (true, "moving")] {
            scatter.push(crate::bench::plot::Series {
                name: format!("{} {name}", m.name()),
                colour: crate::bench::plot::PALETTE
                    [2 * (m == Method::Ppm) as usize + moving as usize],
                points: all
                    .iter()
                    .filter(|d| d.moving == moving)
                    .map(|d| (d.offset_px.x, d.offset_px.y, 0.0))
                    .collect(),
                scatter: true,
            });
        }
        let every: Vec<_> = all.iter().collect();
        let still: Vec<_> = all.iter().filter(|d| !d.moving).collect();
        let moving: Vec<_> = all.iter().filter(|d| d.moving).collect();
        // A target's σ as one number: the mean of its two axes.
        let sigma = |v: glam::DVec2| 0.5 * (v.x + v.y);
        let known: Vec<_> = all
            .iter()
            .filter(|d| d.sigma_before_px != glam::DVec2::ZERO)
            .collect();
        let before = mean_sd(
            &known
                .iter()
                .map(|d| sigma(d.sigma_before_px))
                .collect::<Vec<_>>(),
        )
        .0;
        let after = mean_sd(
            &known
                .iter()
                .map(|d| sigma(d.sigma_after_px))
                .collect::<Vec<_>>(),
        )
        .0;
        let _ = writeln!(
            md,
            "| {} | {} | {:.1} | {:.1} | {:.1} | {before:.1} | {after:.1} |",
            m.name(),
            all.len(),
            len(&every),
            len(&still),
            len(&moving)
        );
        sigmas.push(crate::bench::plot::Series {
            name: m.name().into(),
            colour: crate::bench::plot::PALETTE
                [Method::ALL.iter().position(|x| *x == m).unwrap_or(0)],
            points: known
                .iter()
                .map(|d| (sigma(d.sigma_before_px), sigma(d.sigma_after_px), 0.0))
                .collect(),
            scatter: true,
        });
    }
    std::fs::write(dir.join("deviation.csv"), csv)?;
    let c = chart(
        "Found targets' offset from the frame centre, px",
        "x offset, px",
        "y offset, px",
        (-15.0, 15.0),
        (-15.0, 15.0),
        scatter,
    );
    write_chart(dir, "deviation.png", &c, &mut md)?;
    let _ = writeln!(
        md,
        "\nσ: a found target's centre uncertainty, px (mean of the two axes), when it was first \
         found (the detector's own, or the panorama's) and after the search; points below the \
         diagonal were narrowed."
    );
    sigmas.push(crate::bench::plot::Series {
        name: "no change".into(),
        colour: crate::bench::plot::PALETTE[7],
        points: vec![(0.0, 0.0, 0.0), (30.0, 30.0, 0.0)],
        scatter: false,
    });
    let c = chart(
        "Found targets' σ before and after the search, px",
        "σ when first found, px",
        "σ after the search, px",
        (0.0, 30.0),
        (0.0, 30.0),
        sigmas,
    );
    write_chart(dir, "sigma.png", &c, &mut md)?;
    let failed: Vec<&Outcome> = runs.iter().filter(|o| o.error.is_some()).collect();
    if !failed.is_empty() {
        let _ = writeln!(md, "\n{} runs did not run; see results.json.", failed.len());
    }
    std::fs::write(dir.join("report.md"), md)
}
