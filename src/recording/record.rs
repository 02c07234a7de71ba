//! Writing a run to MCAP as it goes (DESIGN §8).
//!
//! The Record set's `record_stage` writes each stage's decisions on the
//! search's own JSON channels and its frames on Foxglove's well-known
//! schemas, all at rig time, then closes the stage's chunk: a run killed
//! mid-way leaves a file readable up to the last finished stage. Nothing
//! from the host's clock goes in, so the same run gives the same bytes.
//! The channels and their fields are documented in `docs/recording.md`.

use super::{PROFILE, RUN_METADATA};
use crate::timing::HostTimes;
use bevy_ecs::prelude::*;
use foxglove::Encode;
use foxglove::messages::{
    Color, ImageAnnotations, Point2, PointsAnnotation, RawImage, Timestamp,
    points_annotation::Type as PointsType,
};
use mcap::records::MessageHeader;
use saccade_components::search::{
    Detections, Observation, Panorama, Particle, RigGeometry, SearchConfig, StageLog, Target, Visit,
};
use saccade_components::{Frame, GazeBox, RigClock, RigTime};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::{Arc, Mutex};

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
    pub const SEARCH_IMAGE: &str = "/search/image";
    pub const SEARCH_ANNOTATIONS: &str = "/search/annotations";
    pub const WIDE_IMAGE: &str = "/wide/image";
    pub const WIDE_ANNOTATIONS: &str = "/wide/annotations";
}

/// The run as the metadata record `saccade.run` describes it.
pub struct RunDescription<'a> {
    pub config: &'a SearchConfig,
    pub detector: &'a str,
    pub segmenter: &'a str,
    /// The scene as a scene file (TOML), where the source is simulated.
    pub scene_toml: Option<String>,
    pub images: ImageMode,
}

struct Channels {
    particles: u16,
    mirror: u16,
    detections: u16,
    targets: u16,
    stage: u16,
    search_image: u16,
    search_annotations: u16,
    wide_image: u16,
    wide_annotations: u16,
}

struct Open {
    writer: mcap::Writer<BufWriter<File>>,
    channels: Channels,
    sequence: u32,
    last_panorama: Option<u64>,
}

/// The recording being written; a resource of the world while the run goes.
#[derive(Resource)]
pub struct Recorder {
    open: Mutex<Option<Open>>,
    images: ImageMode,
    /// The first write error; recording stops there, the run goes on.
    pub error: Mutex<Option<String>>,
    /// Where the time spent recording is booked.
    pub times: Arc<HostTimes>,
}

impl Recorder {
    /// Creates `path` and writes the header, schemas, channels and the run's
    /// metadata.
    pub fn create(path: &Path, run: &RunDescription) -> Result<Recorder, String> {
        let file = File::create(path).map_err(|e| format!("cannot create it: {e}"))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile(PROFILE)
            .library(concat!("saccade ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| e.to_string())?;
        let channels = add_channels(&mut writer).map_err(|e| e.to_string())?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: RUN_METADATA.into(),
                metadata: run_metadata(run),
            })
            .map_err(|e| e.to_string())?;
        Ok(Recorder {
            open: Mutex::new(Some(Open {
                writer,
                channels,
                sequence: 0,
                last_panorama: None,
            })),
            images: run.images,
            error: Mutex::new(None),
            times: Arc::default(),
        })
    }

    /// Writes the summary and closes the file; the first error, if any.
    pub fn finish(&self) -> Result<(), String> {
        if let Some(mut open) = self.open.lock().expect("recorder lock").take() {
            let done = HostTimes::time(&self.times.recording_ns, || open.writer.finish())
                .map_err(|e| e.to_string());
            self.fail_on(done);
        }
        match self.error.lock().expect("recorder lock").clone() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn fail_on<T>(&self, r: Result<T, String>) -> Option<T> {
        match r {
            Ok(v) => Some(v),
            Err(e) => {
                let mut slot = self.error.lock().expect("recorder lock");
                if slot.is_none() {
                    *slot = Some(e);
                }
                None
            }
        }
    }
}

fn add_channels(w: &mut mcap::Writer<BufWriter<File>>) -> mcap::McapResult<Channels> {
    let none = BTreeMap::new();
    let json = |w: &mut mcap::Writer<BufWriter<File>>, name: &str, topic: &str| {
        let schema = w.add_schema(
            name,
            "jsonschema",
            super::schemas::json_schema(name).as_bytes(),
        )?;
        w.add_channel(schema, topic, "json", &none)
    };
    let particles = json(w, "saccade.Particles", topic::PARTICLES)?;
    let mirror = json(w, "saccade.MirrorCommands", topic::MIRROR)?;
    let detections = json(w, "saccade.Detections", topic::DETECTIONS)?;
    let targets = json(w, "saccade.Targets", topic::TARGETS)?;
    let stage = json(w, "saccade.Stage", topic::STAGE)?;
    let proto = |w: &mut mcap::Writer<BufWriter<File>>, schema: foxglove::Schema, topic: &str| {
        let id = w.add_schema(&schema.name, &schema.encoding, &schema.data)?;
        w.add_channel(id, topic, "protobuf", &none)
    };
    let image = RawImage::get_schema().expect("RawImage has a schema");
    let notes = ImageAnnotations::get_schema().expect("ImageAnnotations has a schema");
    Ok(Channels {
        particles,
        mirror,
        detections,
        targets,
        stage,
        search_image: proto(w, image.clone(), topic::SEARCH_IMAGE)?,
        search_annotations: proto(w, notes.clone(), topic::SEARCH_ANNOTATIONS)?,
        wide_image: proto(w, image, topic::WIDE_IMAGE)?,
        wide_annotations: proto(w, notes, topic::WIDE_ANNOTATIONS)?,
    })
}

fn run_metadata(run: &RunDescription) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("method".into(), run.config.method.name().into());
    m.insert("seed".into(), run.config.seed.to_string());
    m.insert("budget".into(), run.config.budget.to_string());
    m.insert("detector".into(), run.detector.into());
    m.insert("segmenter".into(), run.segmenter.into());
    m.insert(
        "images".into(),
        serde_json::to_value(run.images)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default(),
    );
    m.insert(
        "config".into(),
        serde_json::to_string(run.config).expect("a config serialises"),
    );
    if let Some(scene) = &run.scene_toml {
        m.insert("scene".into(), scene.clone());
    }
    m
}

// ----- Messages ------------------------------------------------------------

#[derive(Serialize)]
struct ParticleRecord {
    index: u32,
    gaze: [f64; 2],
    weight: f64,
    sigma: [f64; 2],
    origin: saccade_components::search::Origin,
}

#[derive(Serialize)]
struct MirrorRecord {
    index: u32,
    order: u32,
    gaze: [f64; 2],
    predicted_ns: u64,
    trigger_ns: u64,
    /// Sequence number of the frame, or none if it was dropped.
    frame: Option<u64>,
}

#[derive(Serialize)]
struct DetectionRecord {
    index: u32,
    min: [f64; 2],
    max: [f64; 2],
    score: f64,
    sigma: [f64; 4],
    class: u32,
}

#[derive(Serialize)]
struct TargetRecord {
    id: u32,
    min: [f64; 2],
    max: [f64; 2],
    confidence: f64,
    sigma: [f64; 2],
    first_seen_ns: u64,
    last_seen_ns: u64,
    observations: u32,
    velocity: [f64; 2],
    from_panorama: bool,
}

#[derive(Serialize)]
struct Stamped<T: Serialize> {
    stage: u32,
    items: Vec<T>,
}

/// Writes this stage to the recording.
#[allow(clippy::too_many_arguments)]
pub fn record_stage(
    recorder: Res<Recorder>,
    clock: Res<RigClock>,
    log: Res<StageLog>,
    pano: Res<Panorama>,
    geom: Res<RigGeometry>,
    particles: Query<ParticleRow>,
    targets: Query<&Target>,
) {
    let mut guard = recorder.open.lock().expect("recorder lock");
    let Some(open) = guard.as_mut() else {
        return;
    };
    let Some(row) = log.rows.last() else {
        return;
    };
    let stage = row.stage;
    let mut ps: Vec<_> = particles
        .iter()
        .filter(|(p, ..)| p.stage == stage)
        .collect();
    ps.sort_by_key(|(p, ..)| p.index);
    let mut ts: Vec<&Target> = targets.iter().collect();
    ts.sort_by_key(|t| t.id);
    let result = HostTimes::time(&recorder.times.recording_ns, || {
        write_stage(
            open,
            recorder.images,
            stage,
            &clock,
            row,
            &pano,
            &geom,
            &ps,
            &ts,
        )
    });
    drop(guard);
    if recorder
        .fail_on(result.map_err(|e| e.to_string()))
        .is_none()
    {
        // Keep what is written; write no more.
        if let Some(mut open) = recorder.open.lock().expect("recorder lock").take() {
            let _ = open.writer.finish();
        }
    }
}

type ParticleRow<'a> = (
    &'a Particle,
    Option<&'a Visit>,
    Option<&'a Observation>,
    Option<&'a Detections>,
);

#[allow(clippy::too_many_arguments)]
fn write_stage(
    open: &mut Open,
    images: ImageMode,
    stage: u32,
    clock: &RigClock,
    row: &saccade_components::search::StageRow,
    pano: &Panorama,
    geom: &RigGeometry,
    ps: &[ParticleRow],
    ts: &[&Target],
) -> mcap::McapResult<()> {
    let now = clock.now();
    if let Some(frame) = &pano.frame
        && open.last_panorama != Some(frame.sequence)
    {
        open.last_panorama = Some(frame.sequence);
        let ch = open.channels.wide_image;
        write_proto(open, ch, frame.exposure_start, &raw_image(frame, "wide"))?;
        let notes = wide_annotations(frame, geom, ps, ts);
        let ch = open.channels.wide_annotations;
        write_proto(open, ch, frame.exposure_start, &notes)?;
    }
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
    let ch = open.channels.particles;
    write_json(
        open,
        ch,
        now,
        &Stamped {
            stage,
            items: particles,
        },
    )?;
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
                frame: o.frame.as_ref().map(|f| f.sequence),
            })
        })
        .collect();
    let ch = open.channels.mirror;
    write_json(
        open,
        ch,
        now,
        &Stamped {
            stage,
            items: mirror,
        },
    )?;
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
    let ch = open.channels.detections;
    write_json(
        open,
        ch,
        now,
        &Stamped {
            stage,
            items: detections,
        },
    )?;
    let targets = ts
        .iter()
        .map(|t| TargetRecord {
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
        })
        .collect();
    let ch = open.channels.targets;
    write_json(
        open,
        ch,
        now,
        &Stamped {
            stage,
            items: targets,
        },
    )?;
    let ch = open.channels.stage;
    write_json(open, ch, now, row)?;
    // Search frames after the stage's records, in visit order.
    let mut visits: Vec<_> = ps
        .iter()
        .filter_map(|(p, v, o, d)| Some(((*v)?.order, p, (*o)?.frame.as_ref()?, *d)))
        .collect();
    visits.sort_by_key(|(order, ..)| *order);
    for (_, p, frame, d) in visits {
        let hits = d.map(|d| d.0.as_slice()).unwrap_or(&[]);
        let keep = match images {
            ImageMode::All => true,
            ImageMode::Hits => !hits.is_empty(),
            ImageMode::None => false,
        };
        if !keep {
            continue;
        }
        let ch = open.channels.search_image;
        write_proto(
            open,
            ch,
            frame.exposure_start,
            &raw_image(frame, &format!("search/{}", p.index)),
        )?;
        let ch = open.channels.search_annotations;
        write_proto(
            open,
            ch,
            frame.exposure_start,
            &search_annotations(frame, hits),
        )?;
    }
    // One chunk per stage: a cut file keeps every finished stage.
    open.writer.flush()
}

fn header(open: &mut Open, channel_id: u16, at: RigTime) -> MessageHeader {
    open.sequence += 1;
    MessageHeader {
        channel_id,
        sequence: open.sequence,
        log_time: at.0,
        publish_time: at.0,
    }
}

fn write_json(open: &mut Open, ch: u16, at: RigTime, v: &impl Serialize) -> mcap::McapResult<()> {
    let data = serde_json::to_vec(v).expect("records serialise");
    let h = header(open, ch, at);
    open.writer.write_to_known_channel(&h, &data)
}

fn write_proto(open: &mut Open, ch: u16, at: RigTime, v: &impl Encode) -> mcap::McapResult<()> {
    let mut data = Vec::with_capacity(v.encoded_len().unwrap_or(1024));
    v.encode(&mut data).expect("a Vec grows");
    let h = header(open, ch, at);
    open.writer.write_to_known_channel(&h, &data)
}

fn stamp(t: RigTime) -> Option<Timestamp> {
    Some(Timestamp::new(
        (t.0 / 1_000_000_000) as u32,
        (t.0 % 1_000_000_000) as u32,
    ))
}

fn raw_image(frame: &Frame, frame_id: &str) -> RawImage {
    RawImage {
        timestamp: stamp(frame.exposure_start),
        frame_id: frame_id.into(),
        width: frame.width,
        height: frame.height,
        encoding: "rgb8".into(),
        step: 3 * frame.width,
        data: frame.rgb.clone().into(),
    }
}

fn outline(
    t: RigTime,
    min: [f64; 2],
    max: [f64; 2],
    color: Color,
    thickness: f64,
) -> PointsAnnotation {
    let p = |x: f64, y: f64| Point2 { x, y };
    PointsAnnotation {
        timestamp: stamp(t),
        r#type: PointsType::LineLoop as i32,
        points: vec![
            p(min[0], min[1]),
            p(max[0], min[1]),
            p(max[0], max[1]),
            p(min[0], max[1]),
        ],
        outline_color: Some(color),
        outline_colors: Vec::new(),
        fill_color: None,
        thickness,
        metadata: Vec::new(),
    }
}

const GREEN: Color = Color {
    r: 0.2,
    g: 1.0,
    b: 0.3,
    a: 1.0,
};
const YELLOW: Color = Color {
    r: 1.0,
    g: 0.9,
    b: 0.1,
    a: 1.0,
};

/// Detection boxes on a search frame.
fn search_annotations(
    frame: &Frame,
    hits: &[saccade_components::detect::Detection],
) -> ImageAnnotations {
    ImageAnnotations {
        timestamp: stamp(frame.exposure_start),
        points: hits
            .iter()
            .map(|d| {
                outline(
                    frame.exposure_start,
                    d.min.to_array(),
                    d.max.to_array(),
                    GREEN,
                    2.0,
                )
            })
            .collect(),
        ..Default::default()
    }
}

/// Particles (points) and targets (boxes) on the panorama, in its pixels.
fn wide_annotations(
    frame: &Frame,
    geom: &RigGeometry,
    ps: &[ParticleRow],
    ts: &[&Target],
) -> ImageAnnotations {
    let to_px = |g: saccade_components::Gaze| {
        let p = geom.wide.gaze_to_wide(g);
        Point2 { x: p.x, y: p.y }
    };
    let mut points = vec![PointsAnnotation {
        timestamp: stamp(frame.exposure_start),
        r#type: PointsType::Points as i32,
        points: ps.iter().map(|(p, ..)| to_px(p.gaze)).collect(),
        outline_color: Some(YELLOW),
        outline_colors: Vec::new(),
        fill_color: Some(YELLOW),
        thickness: 4.0,
        metadata: Vec::new(),
    }];
    for t in ts {
        let b: GazeBox = t.bbox;
        let (a, c) = (to_px(b.min), to_px(b.max));
        points.push(outline(
            frame.exposure_start,
            [a.x, a.y],
            [c.x, c.y],
            GREEN,
            2.0,
        ));
    }
    ImageAnnotations {
        timestamp: stamp(frame.exposure_start),
        points,
        ..Default::default()
    }
}
