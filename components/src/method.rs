//! The search methods as data: what each draws its particles from and how
//! it merges detections (DESIGN §5). Every method runs the same schedule;
//! [`Method::policies`] is the one table that tells them apart, so a
//! comparison of methods is like for like. Beside them, the choices every
//! method's run makes the same way: how Steer improves a tour
//! ([`TourSearch`]) and what the first stage starts from ([`FirstMap`]).

use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// The search methods compared in the paper's experiments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// PPM + probability searching + variance voting: the full method.
    PpmPs,
    /// PPM sampling every stage, no probability searching, plain NMS.
    Ppm,
    /// Region priors only (no panorama objects), a particle filter with a
    /// fixed spread, plain NMS (RPM-guided PF).
    Rpm,
    /// Uniform global sampling; 90 % confidence-proportional resampling
    /// around detections and 10 % global; merging by distance (MPF).
    Mpf,
    /// A systematic coverage scan of the field.
    Raster,
}

impl Method {
    pub const ALL: [Method; 5] = [
        Method::PpmPs,
        Method::Ppm,
        Method::Rpm,
        Method::Mpf,
        Method::Raster,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::PpmPs => "ppm-ps",
            Method::Ppm => "ppm",
            Method::Rpm => "rpm",
            Method::Mpf => "mpf",
            Method::Raster => "raster",
        }
    }

    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Whether the method builds a map from the panorama.
    pub fn uses_map(self) -> bool {
        matches!(self, Method::PpmPs | Method::Ppm | Method::Rpm)
    }

    /// Whether the map includes panorama objects and their sub-regions.
    pub fn uses_objects(self) -> bool {
        matches!(self, Method::PpmPs | Method::Ppm)
    }
}

/// How a method samples.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct SamplerPolicy {
    pub first: ParticleSource,
    pub explore: ParticleSource,
    /// Share of a later stage drawn from the proposal, at most.
    pub proposal_share: f64,
    /// Spread of children: the detector's σ (probability searching) or a
    /// fixed spread in degrees.
    pub fixed_sigma: Option<f64>,
    /// Stop revisiting targets seen centred with a small σ.
    pub settle: bool,
    /// Children per retained particle in proportion to its weight (MPF's
    /// resampling) rather than one each (probability searching).
    pub proportional_children: bool,
    /// Place map draws by greedy coverage of the unseen mass rather than
    /// spread-out random draws.
    pub coverage: bool,
}

/// Where a stage's particles are drawn from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParticleSource {
    /// Stage-0 allocation `x_r`, `x_ro`, `x_rm` of the PPM.
    PpmAllocation,
    /// The PPM as a static map.
    PpmMap,
    /// The PPM posterior (lowered where gazes found nothing).
    Posterior,
    /// Uniform over the field.
    Uniform,
    /// The systematic scan.
    Scan,
}

/// How a method merges detections.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefinePolicy {
    /// NMS with variance voting (probability searching).
    VarianceVoting,
    /// NMS keeping the best box.
    Nms,
    /// MPF's merging by centre distance.
    MergeByDistance,
}

impl Method {
    /// How the method samples and merges. `exploration` is the share of a
    /// later stage `ppm-ps` draws from the map rather than around targets.
    pub fn policies(self, exploration: f64) -> (SamplerPolicy, RefinePolicy) {
        use ParticleSource::*;
        let sampler = |first, explore, proposal_share, fixed_sigma| SamplerPolicy {
            first,
            explore,
            proposal_share,
            fixed_sigma,
            settle: false,
            proportional_children: false,
            coverage: false,
        };
        match self {
            Method::PpmPs => (
                SamplerPolicy {
                    settle: true,
                    coverage: true,
                    ..sampler(PpmAllocation, Posterior, 1.0 - exploration, None)
                },
                RefinePolicy::VarianceVoting,
            ),
            Method::Ppm => (
                sampler(PpmAllocation, PpmMap, 0.0, Some(0.1)),
                RefinePolicy::Nms,
            ),
            Method::Rpm => (
                SamplerPolicy {
                    proportional_children: true,
                    ..sampler(PpmAllocation, PpmMap, 0.5, Some(0.5))
                },
                RefinePolicy::Nms,
            ),
            Method::Mpf => (
                SamplerPolicy {
                    proportional_children: true,
                    ..sampler(Uniform, Uniform, 0.9, Some(0.6))
                },
                RefinePolicy::MergeByDistance,
            ),
            Method::Raster => (sampler(Scan, Scan, 0.0, Some(0.1)), RefinePolicy::Nms),
        }
    }
}

/// How Steer improves a stage's tour after nearest neighbour built it
/// (`saccade_systems::steer`; `docs/timing.md`, "The tour").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TourSearch {
    /// 2-opt alone: what every run did before 2026-12-18's Or-opt.
    TwoOpt,
    /// 2-opt and Or-opt in turn until neither shortens the tour.
    #[default]
    OrOpt,
}

impl TourSearch {
    /// What a recorded config without the field was made with.
    pub fn two_opt() -> TourSearch {
        TourSearch::TwoOpt
    }
}

/// What the first stage starts from (`docs/timing.md`, "The first map").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FirstMap {
    /// The whole first map, label map and panorama objects: the search
    /// waits for the segmenter.
    #[default]
    Wait,
    /// The label map's regions as soon as they are made (the cost model's
    /// `label_map_ms_per_panorama`); the panorama objects take effect when
    /// the segmenter is done, as a later panorama's map does. Only for the
    /// methods with panorama objects (`ppm-ps`, `ppm`): the others' map is
    /// the label map's already. A label map figure no smaller than the
    /// segmenter's is the same as waiting.
    Regions,
}

impl FirstMap {
    pub const ALL: [FirstMap; 2] = [FirstMap::Wait, FirstMap::Regions];

    pub fn name(self) -> &'static str {
        match self {
            FirstMap::Wait => "wait",
            FirstMap::Regions => "regions",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_ppm_ps_searches_probabilistically() {
        let (s, r) = Method::PpmPs.policies(0.1);
        assert_eq!(
            (s.first, s.explore),
            (ParticleSource::PpmAllocation, ParticleSource::Posterior)
        );
        assert_eq!(
            (s.proposal_share, s.fixed_sigma, s.settle, s.coverage),
            (0.9, None, true, true)
        );
        assert_eq!(r, RefinePolicy::VarianceVoting);
        for m in [Method::Ppm, Method::Rpm, Method::Mpf, Method::Raster] {
            let (s, r) = m.policies(0.1);
            assert!(s.fixed_sigma.is_some() && !s.settle && !s.coverage, "{m:?}");
            assert_ne!(r, RefinePolicy::VarianceVoting, "{m:?}");
        }
        assert_eq!(Method::Mpf.policies(0.1).1, RefinePolicy::MergeByDistance);
        assert!(Method::Rpm.policies(0.1).0.proportional_children);
    }

    #[test]
    fn names_read_back() {
        for m in Method::ALL {
            assert_eq!(Method::from_name(m.name()), Some(m));
        }
        assert_eq!(Method::from_name("nope"), None);
    }
}
