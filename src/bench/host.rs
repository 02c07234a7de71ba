//! The host's share of rig time in the benches (DESIGN §2,
//! `docs/timing.md`): per detector, rig gazes per second and the rig time
//! to recall 0.90, 0.95 and 0.99 with the host's work charged
//! (`--host-time model`, the default) beside a free host
//! (`--host-time none`), and the cost model's figures as this machine
//! measures them, in the rig file's syntax.

use crate::run::RunReport;
use serde::Serialize;
use std::fmt::Write as _;

/// The recalls whose rig time is reported.
pub const RECALLS: [f64; 3] = [0.90, 0.95, 0.99];

/// Rig seconds at the end of the first stage whose recall reached `x`;
/// when the panorama alone did, when its map took effect; none when the
/// run never did.
pub fn time_to_recall(r: &RunReport, x: f64) -> Option<f64> {
    if r.panorama_recall >= x {
        return Some(super::run::first_map_s(r));
    }
    r.per_stage
        .iter()
        .find(|row| row.recall.is_some_and(|v| v >= x))
        .map(|row| row.rig_time_s)
}

/// Rig gazes per second of a run.
pub fn rig_gazes_per_s(r: &RunReport) -> f64 {
    r.particles_used as f64 / r.rig_time_s.max(1e-9)
}

/// One detector's runs with the host charged and on a free host.
#[derive(Clone, Debug, Serialize)]
pub struct HostRow {
    pub detector: String,
    pub runs: usize,
    /// Mean rig gazes per second: host charged, free host.
    pub rig_gazes_per_s: [f64; 2],
    /// Mean rig time to each of [`RECALLS`] over the runs that reached
    /// it, and how many did: host charged, free host.
    pub time_to_recall_s: [[Option<f64>; 3]; 2],
    pub reached: [[usize; 3]; 2],
    /// Mean rig seconds the host added (host charged).
    pub host_charged_s: f64,
    pub map_wait_s: f64,
}

impl HostRow {
    pub fn of(detector: &str, charged: &[&RunReport], free: &[&RunReport]) -> HostRow {
        let mean = |rs: &[&RunReport], f: &dyn Fn(&RunReport) -> f64| {
            rs.iter().map(|r| f(r)).sum::<f64>() / rs.len().max(1) as f64
        };
        let to_recall = |rs: &[&RunReport]| {
            let mut times = [None; 3];
            let mut reached = [0; 3];
            for (k, &x) in RECALLS.iter().enumerate() {
                let ts: Vec<f64> = rs.iter().filter_map(|r| time_to_recall(r, x)).collect();
                reached[k] = ts.len();
                times[k] = (!ts.is_empty()).then(|| ts.iter().sum::<f64>() / ts.len() as f64);
            }
            (times, reached)
        };
        let (tc, rc) = to_recall(charged);
        let (tf, rf) = to_recall(free);
        HostRow {
            detector: detector.into(),
            runs: charged.len().min(free.len()),
            rig_gazes_per_s: [
                mean(charged, &rig_gazes_per_s),
                mean(free, &rig_gazes_per_s),
            ],
            time_to_recall_s: [tc, tf],
            reached: [rc, rf],
            host_charged_s: mean(charged, &|r| r.host_charged.total_s),
            map_wait_s: mean(charged, &|r| r.host_charged.map_wait_s),
        }
    }
}

/// The markdown section and CSV of host rows.
pub fn write_rows(rows: &[HostRow], md: &mut String) -> String {
    let _ = writeln!(
        md,
        "\n## The host's work in rig time, ppm-ps, 400 gazes\n\n\
         Charged: `--host-time model` (the default); free: `--host-time none`. Time to a recall: \
         mean rig seconds over the runs that reached it (how many in brackets). \
         [docs/timing.md](../docs/timing.md) says what is charged.\n\n\
         | detector | rig gazes/s charged | free | host added, s | of which the first map | \
         to 0.90 charged | free | to 0.95 charged | free | to 0.99 charged | free |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut csv = String::from(
        "detector,runs,rig_gazes_per_s_charged,rig_gazes_per_s_free,host_charged_s,map_wait_s,\
         to_090_charged_s,to_090_free_s,to_095_charged_s,to_095_free_s,to_099_charged_s,to_099_free_s\n",
    );
    let cell = |t: Option<f64>, n: usize, runs: usize| {
        t.map_or("–".into(), |t| format!("{t:.3} ({n}/{runs})"))
    };
    for r in rows {
        let mut cells = Vec::new();
        let mut fields = Vec::new();
        for k in 0..3 {
            for side in 0..2 {
                cells.push(cell(
                    r.time_to_recall_s[side][k],
                    r.reached[side][k],
                    r.runs,
                ));
                fields
                    .push(r.time_to_recall_s[side][k].map_or(String::new(), |t| format!("{t:.4}")));
            }
        }
        let _ = writeln!(
            md,
            "| {} | {:.0} | {:.0} | {:.3} | {:.3} | {} |",
            r.detector,
            r.rig_gazes_per_s[0],
            r.rig_gazes_per_s[1],
            r.host_charged_s,
            r.map_wait_s,
            cells.join(" | ")
        );
        let _ = writeln!(
            csv,
            "{},{},{:.1},{:.1},{:.4},{:.4},{}",
            r.detector,
            r.runs,
            r.rig_gazes_per_s[0],
            r.rig_gazes_per_s[1],
            r.host_charged_s,
            r.map_wait_s,
            fields.join(",")
        );
    }
    csv
}

/// The cost model's figures as a run measured them: the detector a frame,
/// the segmenter a panorama, the filter between stages (Sample, Steer,
/// Refine and Reweight a stage).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct MeasuredCosts {
    pub detector_ms_per_frame: f64,
    pub segmenter_ms_per_panorama: f64,
    pub label_map_ms_per_panorama: f64,
    pub stage_ms: f64,
}

/// The label map alone (the pixel rules every shipped segmenter starts
/// with, what `--first-map regions` waits for), ms a panorama: the median
/// over the first `seeds` paper-outdoor scenes' panoramas at rig time 0.
pub fn label_map_ms(seeds: u64) -> Result<f64, String> {
    use crate::models::vision::{BuiltinSegmenter, palette::LabelSet};
    use crate::sim::{Knobs, Preset, generate};
    use saccade_components::{CameraTiming, RigTime};
    let ground = BuiltinSegmenter::new(LabelSet::Outdoor);
    let mut ms = Vec::new();
    for seed in 0..seeds.max(1) {
        let scene = generate(Preset::PaperOutdoor, seed, &Knobs::default())?;
        let pano = crate::run::default_renderer(scene).render_wide(
            RigTime::ZERO,
            CameraTiming::WIDE.exposure(),
            0,
        );
        let t = std::time::Instant::now();
        ground.label_map(&pano).map_err(|e| e.to_string())?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    Ok(ms[ms.len() / 2])
}

impl MeasuredCosts {
    /// The means over `reports`, beside the label map's figure (the same
    /// pixel rules whatever the detector: [`label_map_ms`], timed once).
    pub fn of(reports: &[&RunReport], label_map_ms: f64) -> MeasuredCosts {
        let n = reports.len().max(1) as f64;
        let mut c = MeasuredCosts {
            label_map_ms_per_panorama: label_map_ms,
            ..Default::default()
        };
        for r in reports {
            c.detector_ms_per_frame += r.detector_per_frame_time_s * 1e3 / n;
            c.segmenter_ms_per_panorama += r.segmenter_time_s * 1e3 / r.panoramas.max(1) as f64 / n;
            let rows = &r.per_stage_set_time_s;
            let planning: f64 = rows
                .iter()
                .map(|s| s.sample + s.steer + s.refine + s.reweight)
                .sum();
            c.stage_ms += planning * 1e3 / rows.len().max(1) as f64 / n;
        }
        c
    }

    /// The figures as a rig file's `[host_time]` table.
    pub fn rig_table(&self) -> String {
        format!(
            "[host_time]\ndetector_ms_per_frame = {:.2}\nsegmenter_ms_per_panorama = {:.0}\n\
             label_map_ms_per_panorama = {:.0}\nstage_ms = {:.2}\n",
            self.detector_ms_per_frame,
            self.segmenter_ms_per_panorama,
            self.label_map_ms_per_panorama,
            self.stage_ms
        )
    }
}

/// The cost model's figures each detector's runs measured, and the
/// rig-file table of the first (the default pair's).
pub fn write_costs(costs: &[(String, MeasuredCosts)], md: &mut String) {
    let _ = writeln!(
        md,
        "\n## The cost model as measured here\n\n\
         What `--host-time model` charges, as these runs took it on this machine (the built-in \
         figures: `src/models/costs.rs`).\n\n\
         | detector | detector, ms a frame | segmenter, ms a panorama | label map, ms a panorama | planning, ms a stage |\n\
         | --- | --- | --- | --- | --- |"
    );
    for (d, c) in costs {
        let _ = writeln!(
            md,
            "| {d} | {:.2} | {:.0} | {:.0} | {:.2} |",
            c.detector_ms_per_frame,
            c.segmenter_ms_per_panorama,
            c.label_map_ms_per_panorama,
            c.stage_ms
        );
    }
    if let Some((d, c)) = costs.first() {
        let _ = writeln!(
            md,
            "\nFor this host's rig file (`{d}`):\n\n```toml\n{}```",
            c.rig_table()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_to_recall_is_the_end_of_the_first_stage_that_reached_it() {
        let scene =
            crate::sim::generate(crate::sim::Preset::PaperIndoor, 0, &Default::default()).unwrap();
        let setup = crate::run::RunSetup::simulated(
            scene,
            saccade_components::search::SearchConfig {
                budget: 10,
                ..Default::default()
            },
        );
        let (mut r, _) = crate::run::run_search(setup, |_| {}).unwrap();
        r.panorama_recall = 0.5;
        r.per_stage = [(0.2, 0.8), (0.4, 0.95), (0.6, 0.99)]
            .into_iter()
            .map(|(t, recall)| saccade_components::search::StageRow {
                rig_time_s: t,
                recall: Some(recall),
                ..Default::default()
            })
            .collect();
        assert_eq!(time_to_recall(&r, 0.90), Some(0.4));
        assert_eq!(time_to_recall(&r, 0.95), Some(0.4));
        assert_eq!(time_to_recall(&r, 0.99), Some(0.6));
        assert_eq!(time_to_recall(&r, 1.0), None);
        r.panorama_recall = 0.95;
        assert_eq!(time_to_recall(&r, 0.9), Some(0.0));
        // The panorama's targets count once its map took effect.
        r.per_stage[0].host.map_wait_ns = 125_000_000;
        assert_eq!(time_to_recall(&r, 0.9), Some(0.125));
        assert_eq!(super::super::run::recall_at_rig_time(&r, 0.1), 0.0);
        assert_eq!(super::super::run::recall_at_rig_time(&r, 0.16), 0.95);
    }

    #[test]
    fn the_measured_label_map_goes_into_a_rig_files_table() {
        let costs = MeasuredCosts::of(&[], label_map_ms(1).unwrap());
        let ms = costs.label_map_ms_per_panorama;
        assert!(ms > 0.0 && ms < 10_000.0, "{ms}");
        let rig: crate::devices::rig_file::RigFile = toml::from_str(&costs.rig_table()).unwrap();
        let back = rig.host_time.label_map_ms_per_panorama.unwrap();
        assert!((back - ms).abs() <= 0.5, "{back} against {ms}");
    }
}
