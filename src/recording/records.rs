//! The recording's records: its channels (`topic`), what each stage's
//! decisions look like on them (particles, mirror commands, detections,
//! targets), and how a stage's world becomes them. The writer and the
//! replay's check both use [`stage_records`], so what is compared is what
//! was written. Fields and schemas: `docs/recording.md`.

use bevy_ecs::prelude::*;
use saccade_components::search::{Detections, Observation, Origin, Particle, Target, Visit};
use saccade_components::segment::{LabelMap, PanoramaObject, Segmentation};
use saccade_components::{Frame, Label, RigTime};
use serde::{Deserialize, Serialize};

/// Which search frames go into the recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImageMode {
    /// Every search frame (a replay needs no simulator).
    All,
    /// Frames with a detection.
    Hits,
    /// No search frames (panoramas are always kept).
    None,
}

/// Topics of the recording.
pub mod topic {
    pub const PARTICLES: &str = "/saccade/particles";
    pub const MIRROR: &str = "/saccade/mirror";
    pub const DETECTIONS: &str = "/saccade/detections";
    pub const TARGETS: &str = "/saccade/targets";
    pub const STAGE: &str = "/saccade/stage";
    pub const PANORAMA: &str = "/saccade/panorama";
    pub const SEGMENTATION: &str = "/saccade/segmentation";
    pub const PPM: &str = "/saccade/ppm";
    pub const SEARCH_IMAGE: &str = "/search/image";
    pub const SEARCH_ANNOTATIONS: &str = "/search/annotations";
    pub const WIDE_IMAGE: &str = "/wide/image";
    pub const WIDE_ANNOTATIONS: &str = "/wide/annotations";
    /// The image channels: what a replay from recorded detections does not
    /// read.
    pub const IMAGES: [&str; 5] = [
        PPM,
        SEARCH_IMAGE,
        SEARCH_ANNOTATIONS,
        WIDE_IMAGE,
        WIDE_ANNOTATIONS,
    ];
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(try_from = "ParticleWire", into = "ParticleWire")]
pub struct ParticleRecord {
    pub index: u32,
    pub gaze: [f64; 2],
    pub weight: f64,
    pub sigma: [f64; 2],
    pub origin: Origin,
}

/// A particle as the file holds it: its origin a name, and the region's
/// or object's index beside it (`part`), so that every field has one JSON
/// type (viewers' schema readers want that). Files made before 2026-12-18
/// hold the origin as serde tags it (`{"Region": 3}`); they read the same.
#[derive(Serialize, Deserialize)]
struct ParticleWire {
    index: u32,
    gaze: [f64; 2],
    weight: f64,
    sigma: [f64; 2],
    origin: OriginWire,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    part: Option<u32>,
}

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum OriginWire {
    Name(String),
    Tagged(Origin),
}

impl From<ParticleRecord> for ParticleWire {
    fn from(p: ParticleRecord) -> ParticleWire {
        let (name, part) = match p.origin {
            Origin::Region(r) => ("Region", Some(r)),
            Origin::Object(o) => ("Object", Some(o)),
            Origin::Proposal => ("Proposal", None),
            Origin::Explore => ("Explore", None),
            Origin::Route => ("Route", None),
            Origin::Scan => ("Scan", None),
        };
        ParticleWire {
            index: p.index,
            gaze: p.gaze,
            weight: p.weight,
            sigma: p.sigma,
            origin: OriginWire::Name(name.into()),
            part,
        }
    }
}

impl TryFrom<ParticleWire> for ParticleRecord {
    type Error = String;

    fn try_from(w: ParticleWire) -> Result<ParticleRecord, String> {
        let origin = match (w.origin, w.part) {
            (OriginWire::Tagged(o), None) => o,
            (OriginWire::Name(n), part) => match (n.as_str(), part) {
                ("Region", Some(r)) => Origin::Region(r),
                ("Object", Some(o)) => Origin::Object(o),
                ("Proposal", None) => Origin::Proposal,
                ("Explore", None) => Origin::Explore,
                ("Route", None) => Origin::Route,
                ("Scan", None) => Origin::Scan,
                (n, part) => return Err(format!("no particle origin `{n}` with part {part:?}")),
            },
            (OriginWire::Tagged(o), Some(part)) => {
                return Err(format!("origin {o:?} with a part ({part}) besides"));
            }
        };
        Ok(ParticleRecord {
            index: w.index,
            gaze: w.gaze,
            weight: w.weight,
            sigma: w.sigma,
            origin,
        })
    }
}

/// One mirror command and what the devices did with it.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct MirrorRecord {
    pub index: u32,
    pub order: u32,
    pub gaze: [f64; 2],
    pub predicted_ns: u64,
    pub trigger_ns: u64,
    /// The move; left out if the mirror refused the command (files made
    /// before 2026-12-18 hold a null instead).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moved: Option<MoveRecord>,
    /// The frame; left out if it was dropped (or never triggered).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<FrameRecord>,
    /// The error of a mirror that went down at this command, ending the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub down: Option<String>,
}

#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct MoveRecord {
    pub from: [f64; 2],
    /// Where the mirror went, when that is not the commanded gaze (a real
    /// controller goes to its DAC's nearest code).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<[f64; 2]>,
    pub start_ns: u64,
    pub settled_ns: u64,
}

/// A frame's header; its pixels are on an image channel at
/// `exposure_start_ns`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct FrameRecord {
    pub sequence: u64,
    pub exposure_start_ns: u64,
    pub exposure_ns: u64,
    pub gaze: [f64; 2],
    pub width: u32,
    pub height: u32,
    /// The camera's own timestamp, ns on its clock (real cameras only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device_time_ns: Option<u64>,
}

impl FrameRecord {
    pub fn of(f: &Frame) -> FrameRecord {
        FrameRecord {
            sequence: f.sequence,
            exposure_start_ns: f.exposure_start.0,
            exposure_ns: f.exposure.0,
            gaze: f.gaze.to_array(),
            width: f.width,
            height: f.height,
            device_time_ns: f.device_time_ns,
        }
    }

    /// The frame with these pixels.
    pub fn with_pixels(&self, rgb: Vec<u8>) -> Frame {
        Frame {
            width: self.width,
            height: self.height,
            rgb,
            exposure_start: RigTime(self.exposure_start_ns),
            exposure: saccade_components::RigDuration(self.exposure_ns),
            gaze: self.gaze.into(),
            sequence: self.sequence,
            device_time_ns: self.device_time_ns,
        }
    }
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct DetectionRecord {
    pub index: u32,
    pub min: [f64; 2],
    pub max: [f64; 2],
    pub score: f64,
    pub sigma: [f64; 4],
    pub class: u32,
}

/// What the segmenter made of one panorama, as Map used it (checked): its
/// label map and its panorama objects. A replay from recorded detections
/// stands it in for the segmenter.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct SegmentationRecord {
    /// The panorama's frame counter and exposure start (the record's log
    /// time).
    pub sequence: u64,
    pub exposure_start_ns: u64,
    pub cols: usize,
    pub rows: usize,
    /// Wide pixels per cell side.
    pub cell: usize,
    /// One label per cell, row by row, as its place in [`Label::ALL`].
    pub labels: Vec<u8>,
    pub objects: Vec<ObjectRecord>,
}

/// A panorama object: its box in wide pixels and the segmenter's
/// confidence.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct ObjectRecord {
    pub min: [f64; 2],
    pub max: [f64; 2],
    pub confidence: f64,
}

impl SegmentationRecord {
    pub fn of(frame: &Frame, s: &Segmentation) -> SegmentationRecord {
        let place = |l: &Label| Label::ALL.iter().position(|k| k == l).unwrap_or(0) as u8;
        SegmentationRecord {
            sequence: frame.sequence,
            exposure_start_ns: frame.exposure_start.0,
            cols: s.map.cols,
            rows: s.map.rows,
            cell: s.map.cell,
            labels: s.map.labels.iter().map(place).collect(),
            objects: s
                .objects
                .iter()
                .map(|o| ObjectRecord {
                    min: o.min.to_array(),
                    max: o.max.to_array(),
                    confidence: o.confidence,
                })
                .collect(),
        }
    }

    /// The segmentation it records; an error naming what is wrong with a
    /// label that names no label. (Its size and its objects are checked
    /// against the panorama as a segmenter's output is, by Map.)
    pub fn segmentation(&self) -> Result<Segmentation, String> {
        let labels = self
            .labels
            .iter()
            .map(|&i| {
                Label::ALL.get(i as usize).copied().ok_or_else(|| {
                    format!(
                        "the segmentation of the panorama at {} ns has label {i}; labels are 0 to {}",
                        self.exposure_start_ns,
                        Label::ALL.len() - 1
                    )
                })
            })
            .collect::<Result<Vec<Label>, String>>()?;
        Ok(Segmentation {
            map: LabelMap {
                cols: self.cols,
                rows: self.rows,
                cell: self.cell,
                labels,
            },
            objects: self
                .objects
                .iter()
                .map(|o| PanoramaObject {
                    min: o.min.into(),
                    max: o.max.into(),
                    confidence: o.confidence,
                })
                .collect(),
        })
    }
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct TargetRecord {
    pub id: u32,
    pub min: [f64; 2],
    pub max: [f64; 2],
    pub confidence: f64,
    pub sigma: [f64; 2],
    pub first_seen_ns: u64,
    pub last_seen_ns: u64,
    pub observations: u32,
    pub velocity: [f64; 2],
    pub from_panorama: bool,
}

impl TargetRecord {
    pub fn of(t: &Target) -> TargetRecord {
        TargetRecord {
            id: t.id,
            min: t.bbox.min.to_array(),
            max: t.bbox.max.to_array(),
            confidence: t.confidence,
            sigma: t.sigma.to_array(),
            first_seen_ns: t.first_seen.0,
            last_seen_ns: t.last_seen.0,
            observations: t.observations,
            velocity: t.velocity.to_array(),
            from_panorama: t.from_panorama,
        }
    }
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Stamped<T> {
    pub stage: u32,
    pub items: Vec<T>,
}

/// A stage's decisions as the recording holds them, in the order the
/// channels are written.
pub struct StageRecords {
    pub particles: Stamped<ParticleRecord>,
    pub mirror: Stamped<MirrorRecord>,
    pub detections: Stamped<DetectionRecord>,
    pub targets: Stamped<TargetRecord>,
}

/// The stage's records from its particles (in index order) and the
/// targets (in id order).
pub fn stage_records(stage: u32, ps: &[ParticleRow], ts: &[&Target]) -> StageRecords {
    let particles = ps
        .iter()
        .map(|(p, ..)| ParticleRecord {
            index: p.index,
            gaze: p.gaze.to_array(),
            weight: p.weight,
            sigma: p.sigma.to_array(),
            origin: p.origin,
        })
        .collect();
    let mirror = ps
        .iter()
        .filter_map(|(p, v, o, _)| {
            let (v, o) = ((*v)?, (*o)?);
            Some(MirrorRecord {
                index: p.index,
                order: v.order,
                gaze: p.gaze.to_array(),
                predicted_ns: v.predicted.0,
                trigger_ns: o.trigger.0,
                moved: o.pointing.map(|m| MoveRecord {
                    from: m.from.to_array(),
                    to: (m.to != p.gaze).then(|| m.to.to_array()),
                    start_ns: m.start.0,
                    settled_ns: m.settled.0,
                }),
                frame: o.frame.as_ref().map(FrameRecord::of),
                down: o.down.clone(),
            })
        })
        .collect();
    let mut detections = Vec::new();
    for (p, _, _, d) in ps {
        for d in d.map(|d| d.0.as_slice()).unwrap_or(&[]) {
            detections.push(DetectionRecord {
                index: p.index,
                min: d.min.to_array(),
                max: d.max.to_array(),
                score: d.score,
                sigma: d.sigma,
                class: d.class,
            });
        }
    }
    let targets = ts.iter().map(|t| TargetRecord::of(t)).collect();
    StageRecords {
        particles: Stamped {
            stage,
            items: particles,
        },
        mirror: Stamped {
            stage,
            items: mirror,
        },
        detections: Stamped {
            stage,
            items: detections,
        },
        targets: Stamped {
            stage,
            items: targets,
        },
    }
}

/// A stage's particles (index order) with their visits, observations and
/// detections.
pub fn stage_particles<'a>(stage: u32, particles: &'a Query<ParticleRow>) -> Vec<ParticleRow<'a>> {
    let mut ps: Vec<_> = particles
        .iter()
        .filter(|(p, ..)| p.stage == stage)
        .collect();
    ps.sort_by_key(|(p, ..)| p.index);
    ps
}

pub type ParticleRow<'a> = (
    &'a Particle,
    Option<&'a Visit>,
    Option<&'a Observation>,
    Option<&'a Detections>,
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_particle_is_written_with_one_type_a_field_and_read_in_either_form() {
        let p = ParticleRecord {
            index: 3,
            gaze: [1.5, -2.0],
            weight: 0.25,
            sigma: [0.5, 0.5],
            origin: Origin::Region(7),
        };
        let text = serde_json::to_string(&p).unwrap();
        assert_eq!(
            text,
            r#"{"index":3,"gaze":[1.5,-2.0],"weight":0.25,"sigma":[0.5,0.5],"origin":"Region","part":7}"#
        );
        assert_eq!(serde_json::from_str::<ParticleRecord>(&text).unwrap(), p);
        // As files made before 2026-12-18 hold it.
        let old = r#"{"index":3,"gaze":[1.5,-2.0],"weight":0.25,"sigma":[0.5,0.5],"origin":{"Region":7}}"#;
        assert_eq!(serde_json::from_str::<ParticleRecord>(old).unwrap(), p);
        let plain = ParticleRecord {
            origin: Origin::Explore,
            ..p.clone()
        };
        let text = serde_json::to_string(&plain).unwrap();
        assert!(text.ends_with(r#""origin":"Explore"}"#), "{text}");
        assert_eq!(
            serde_json::from_str::<ParticleRecord>(&text).unwrap(),
            plain
        );
        // What names no origin is refused.
        for bad in [
            r#""origin":"Region""#,
            r#""origin":"Nowhere""#,
            r#""origin":"Explore","part":1"#,
        ] {
            let text =
                format!(r#"{{"index":3,"gaze":[1.5,-2.0],"weight":0.25,"sigma":[0.5,0.5],{bad}}}"#);
            assert!(
                serde_json::from_str::<ParticleRecord>(&text).is_err(),
                "{text}"
            );
        }
        // A mirror command that moved nothing leaves the move out.
        let m = MirrorRecord {
            index: 0,
            order: 0,
            gaze: [0.0, 0.0],
            predicted_ns: 1,
            trigger_ns: 2,
            moved: None,
            frame: None,
            down: None,
        };
        let text = serde_json::to_string(&m).unwrap();
        assert!(!text.contains("null") && !text.contains("moved"), "{text}");
        let old = r#"{"index":0,"order":0,"gaze":[0.0,0.0],"predicted_ns":1,"trigger_ns":2,"moved":null,"frame":null}"#;
        assert_eq!(serde_json::from_str::<MirrorRecord>(old).unwrap(), m);
    }
}
