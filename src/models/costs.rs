//! The host cost model's figures (DESIGN §2): what the detector, the
//! segmenter and the filter between stages take on the host, per model
//! saccade ships. They were measured by `saccade bench --suite speed` on
//! the reference machine (2 cores; `docs/timing.md` has the runs) and are
//! what a run charges on the rig clock in `--host-time model`, so that the
//! same run makes the same decisions on any host. A rig whose host is
//! faster or slower sets its own figures in the rig file's `[host_time]`
//! table, which the speed suite prints for it.

use saccade_components::HostCosts;
use serde::{Deserialize, Serialize};

/// Figures for a detector: ms a frame.
fn detector_ms(spec: &str) -> f64 {
    match model_key(spec) {
        ("builtin", _) => 0.85,
        ("learned", Engine::Ort) | ("onnx", _) => 1.3,
        // The learned detector on tract, and any other (a plugin's): the
        // default pipeline's figure, until the rig file says better.
        _ => 2.0,
    }
}

/// Figures for a segmenter and the map made from it: ms a panorama.
///
/// tract's figure is ONNX Runtime's times the ratio of the two measured
/// side by side since tract runs the panorama model as the file lays it
/// out (`engine::Layout`): 1.66–1.74 in three runs of the speed suite,
/// 2.4–3.2 before. ONNX Runtime's figure is the slow end of its runs and
/// did not change, so tract's keeps that end too: 160 × 1.74 ≈ 280.
fn segmenter_ms(spec: &str) -> f64 {
    match model_key(spec) {
        ("builtin", _) => 90.0,
        ("learned", Engine::Ort) | ("onnx", _) => 160.0,
        _ => 280.0,
    }
}

/// The label map alone, ms a panorama: the segmenter's first part, the
/// same pixel rules for every shipped segmenter (`BuiltinSegmenter::
/// label_map`), and what `--first-map regions` starts the search from.
/// Measured at 22.9–23.1 ms a 1440×1200 panorama on the reference
/// machine; the figure keeps the allowance ONNX Runtime's segmenter figure
/// has over its own runs (160 against 81–90 ms, about 1.8 times).
const LABEL_MAP_MS: f64 = saccade_components::host::LABEL_MAP_MS;

/// The filter between two stages (refine, reweight, sample, steer), ms.
const STAGE_MS: f64 = 1.2;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    Tract,
    Ort,
}

/// A model spec's name and engine (`learned:backend=ort` → learned, ORT).
fn model_key(spec: &str) -> (&str, Engine) {
    let (name, args) = spec.split_once(':').unwrap_or((spec, ""));
    let ort = args
        .split(',')
        .any(|a| a.trim() == "backend=ort" || a.trim() == "backend=onnxruntime");
    (name, if ort { Engine::Ort } else { Engine::Tract })
}

/// The cost model of a run with these models.
pub fn host_costs(detector: &str, segmenter: &str) -> HostCosts {
    HostCosts {
        detector_ms_per_frame: detector_ms(detector),
        segmenter_ms_per_panorama: segmenter_ms(segmenter),
        label_map_ms_per_panorama: LABEL_MAP_MS,
        stage_ms: STAGE_MS,
    }
}

/// A rig file's `[host_time]` table: the figures of this rig's host, each
/// in place of the built-in one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostCostFigures {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detector_ms_per_frame: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segmenter_ms_per_panorama: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label_map_ms_per_panorama: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stage_ms: Option<f64>,
}

impl HostCostFigures {
    /// `costs` with the figures this table sets.
    pub fn over(&self, costs: HostCosts) -> HostCosts {
        HostCosts {
            detector_ms_per_frame: self
                .detector_ms_per_frame
                .unwrap_or(costs.detector_ms_per_frame),
            segmenter_ms_per_panorama: self
                .segmenter_ms_per_panorama
                .unwrap_or(costs.segmenter_ms_per_panorama),
            label_map_ms_per_panorama: self
                .label_map_ms_per_panorama
                .unwrap_or(costs.label_map_ms_per_panorama),
            stage_ms: self.stage_ms.unwrap_or(costs.stage_ms),
        }
    }
}

/// Fills in a config's cost model for its models where it has none.
pub fn resolve(
    config: &mut saccade_components::search::SearchConfig,
    detector: &str,
    segmenter: &str,
) {
    if config.host_time.costs.is_none() {
        config.host_time.costs = Some(host_costs(detector, segmenter));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_follow_the_model_and_its_engine() {
        let tract = host_costs("learned", "learned");
        let ort = host_costs("learned:backend=ort", "learned:backend=ort");
        assert!(ort.detector_ms_per_frame < tract.detector_ms_per_frame);
        assert_eq!(host_costs("builtin", "builtin").detector_ms_per_frame, 0.85);
        // A rig file's figure replaces the built-in one, the rest stay.
        let rig = HostCostFigures {
            detector_ms_per_frame: Some(5.0),
            ..Default::default()
        };
        let c = rig.over(tract);
        assert_eq!(c.detector_ms_per_frame, 5.0);
        assert_eq!(c.stage_ms, tract.stage_ms);
        // The label map is the same pixel rules under every segmenter, and
        // a small part of the learned one's time.
        assert_eq!(
            tract.label_map_ms_per_panorama,
            ort.label_map_ms_per_panorama
        );
        assert!(tract.label_map_ms_per_panorama < 0.2 * tract.segmenter_ms_per_panorama);
        let rig = HostCostFigures {
            label_map_ms_per_panorama: Some(12.0),
            ..Default::default()
        };
        assert_eq!(rig.over(tract).label_map_ms_per_panorama, 12.0);
    }
}
