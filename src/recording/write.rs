//! Writing a run to MCAP as it goes (DESIGN §8).
//!
//! The Record set's `record_stage` writes each stage's decisions on the
//! search's own JSON channels and its frames on Foxglove's well-known
//! schemas, all at rig time, then closes the stage's chunk: a run killed
//! mid-way leaves a file readable up to the last finished stage. Nothing
//! from the host's clock goes in, so the same run gives the same bytes.
//! The channels and their fields are documented in `docs/recording.md`.

use super::records::{
    FrameRecord, ImageMode, ParticleRow, SegmentationRecord, stage_particles, stage_records, topic,
};
use super::{MODELS_METADATA, PROFILE, RUN_METADATA};
use crate::timing::HostTimes;
use bevy_ecs::prelude::*;
use foxglove::Encode;
use foxglove::messages::{
    Color, ImageAnnotations, Point2, PointsAnnotation, RawImage, Timestamp,
    points_annotation::Type as PointsType,
};
use mcap::records::MessageHeader;
use saccade_components::search::{Panorama, PpmGrid, RigGeometry, SearchConfig, StageLog, Target};
use saccade_components::{Frame, GazeBox, RigClock, RigTime};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// The run as the metadata record `saccade.run` describes it.
pub struct RunDescription<'a> {
    pub config: &'a SearchConfig,
    pub detector: &'a str,
    pub segmenter: &'a str,
    /// The scene as a scene file (TOML), where the source is simulated.
    pub scene_toml: Option<String>,
    pub images: ImageMode,
    /// The rig's optics, calibration, mirror model and camera timing.
    pub rig: &'a super::RigDescription,
    /// The label set the detector and segmenter work with.
    pub labels: crate::models::vision::palette::LabelSet,
}

/// The models of a run as the metadata record `saccade.models` describes
/// them.
pub struct ModelsDescription<'a> {
    pub learned_sigma: bool,
    pub detector_engine: Option<&'a str>,
    pub segmenter_engine: Option<&'a str>,
}

/// The decisions' channels (JSON).
#[derive(Clone, Copy)]
struct Decisions {
    particles: u16,
    mirror: u16,
    detections: u16,
    targets: u16,
    stage: u16,
    panorama: u16,
    segmentation: u16,
}

/// The images' channels (protobuf).
#[derive(Clone, Copy)]
struct Images {
    ppm: u16,
    search_image: u16,
    search_annotations: u16,
    wide_image: u16,
    wide_annotations: u16,
}

/// An open recording. Each kind's schemas and channels are written just
/// before its first message, into the chunk that holds it: a chunk of
/// schemas and channels alone has no message index, and some readers
/// (Foxglove Studio's, among them) refuse such a file. So the image
/// channels live in the first image chunk and the decision channels in the
/// first decision chunk, and a lean copy without the image chunks still
/// defines every channel it has messages of.
struct Open {
    writer: mcap::Writer<BufWriter<File>>,
    decisions: Option<Decisions>,
    images: Option<Images>,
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
    /// Creates `path` and writes the header and the run's metadata (the
    /// schemas and channels come with the first messages; [`Open`]).
    pub fn create(path: &Path, run: &RunDescription) -> Result<Recorder, String> {
        let file = File::create(path).map_err(|e| format!("cannot create it: {e}"))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile(PROFILE)
            .library(concat!("saccade ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| e.to_string())?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: RUN_METADATA.into(),
                metadata: run_metadata(run),
            })
            .map_err(|e| e.to_string())?;
        Ok(Recorder {
            open: Mutex::new(Some(Open {
                writer,
                decisions: None,
                images: None,
                sequence: 0,
                last_panorama: None,
            })),
            images: run.images,
            error: Mutex::new(None),
            times: Arc::default(),
        })
    }

    /// Writes the `saccade.models` metadata: what the models built for the
    /// run are, which the spec alone does not say (the engines that ran
    /// them; whether the detector gives its own σ, which a replay from
    /// recorded detections must know).
    pub fn describe_models(&self, models: &ModelsDescription) {
        let mut guard = self.open.lock().expect("recorder lock");
        let Some(open) = guard.as_mut() else {
            return;
        };
        let mut metadata = BTreeMap::new();
        metadata.insert("learned_sigma".into(), models.learned_sigma.to_string());
        for (key, engine) in [
            ("detector_engine", models.detector_engine),
            ("segmenter_engine", models.segmenter_engine),
        ] {
            metadata.insert(key.into(), engine.unwrap_or("none").into());
        }
        let written = open.writer.write_metadata(&mcap::records::Metadata {
            name: MODELS_METADATA.into(),
            metadata,
        });
        drop(guard);
        self.fail_on(written.map_err(|e| e.to_string()));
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

fn add_decisions(w: &mut mcap::Writer<BufWriter<File>>) -> mcap::McapResult<Decisions> {
    let none = BTreeMap::new();
    let mut json = |name: &str, topic: &str| {
        let schema = w.add_schema(
            name,
            "jsonschema",
            super::schemas::json_schema(name).as_bytes(),
        )?;
        w.add_channel(schema, topic, "json", &none)
    };
    Ok(Decisions {
        particles: json("saccade.Particles", topic::PARTICLES)?,
        mirror: json("saccade.MirrorCommands", topic::MIRROR)?,
        detections: json("saccade.Detections", topic::DETECTIONS)?,
        targets: json("saccade.Targets", topic::TARGETS)?,
        stage: json("saccade.Stage", topic::STAGE)?,
        panorama: json("saccade.Panorama", topic::PANORAMA)?,
        segmentation: json("saccade.Segmentation", topic::SEGMENTATION)?,
    })
}

fn add_images(w: &mut mcap::Writer<BufWriter<File>>) -> mcap::McapResult<Images> {
    let none = BTreeMap::new();
    let mut proto = |schema: &foxglove::Schema, topic: &str| {
        let id = w.add_schema(&schema.name, &schema.encoding, &schema.data)?;
        w.add_channel(id, topic, "protobuf", &none)
    };
    let image = RawImage::get_schema().expect("RawImage has a schema");
    let notes = ImageAnnotations::get_schema().expect("ImageAnnotations has a schema");
    Ok(Images {
        ppm: proto(&image, topic::PPM)?,
        search_image: proto(&image, topic::SEARCH_IMAGE)?,
        search_annotations: proto(&notes, topic::SEARCH_ANNOTATIONS)?,
        wide_image: proto(&image, topic::WIDE_IMAGE)?,
        wide_annotations: proto(&notes, topic::WIDE_ANNOTATIONS)?,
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
    m.insert(
        "rig".into(),
        serde_json::to_string(run.rig).expect("a rig serialises"),
    );
    m.insert("labels".into(), super::label_set_name(run.labels).into());
    if let Some(scene) = &run.scene_toml {
        m.insert("scene".into(), scene.clone());
    }
    m
}

/// What a stage's records are made of: the world as the Record set sees
/// it.
#[derive(bevy_ecs::system::SystemParam)]
pub struct StageWorld<'w, 's> {
    clock: Res<'w, RigClock>,
    log: Res<'w, StageLog>,
    pano: Res<'w, Panorama>,
    geom: Res<'w, RigGeometry>,
    grid: Res<'w, PpmGrid>,
    particles: Query<'w, 's, ParticleRow<'static>>,
    targets: Query<'w, 's, &'static Target>,
}

/// One stage to write: its row, the panorama, the map and its particles
/// (index order) and targets (id order).
struct StageView<'a> {
    now: RigTime,
    row: &'a saccade_components::search::StageRow,
    pano: &'a Panorama,
    geom: &'a RigGeometry,
    grid: &'a PpmGrid,
    ps: &'a [ParticleRow<'a>],
    ts: &'a [&'a Target],
}

/// Writes this stage to the recording.
pub fn record_stage(recorder: Res<Recorder>, world: StageWorld) {
    let mut guard = recorder.open.lock().expect("recorder lock");
    let Some(open) = guard.as_mut() else {
        return;
    };
    let Some(row) = world.log.rows.last() else {
        return;
    };
    let ps = stage_particles(row.stage, &world.particles);
    let mut ts: Vec<&Target> = world.targets.iter().collect();
    ts.sort_by_key(|t| t.id);
    let view = StageView {
        now: world.clock.now(),
        row,
        pano: &world.pano,
        geom: &world.geom,
        grid: &world.grid,
        ps: &ps,
        ts: &ts,
    };
    let result = HostTimes::time(&recorder.times.recording_ns, || {
        write_stage(open, recorder.images, &view)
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

/// Writes a stage as two chunks: its images (a new panorama, the PPM
/// posterior, the kept search frames, with their overlays), then its
/// decisions (the new panorama's header and segmentation, particles,
/// mirror commands, detections, targets, the stage row). A replay from
/// recorded detections skips the first kind unread
/// ([`super::read::without_chunks_of`]); a cut file keeps every stage
/// whose decisions it holds with its images, which come first.
fn write_stage(open: &mut Open, images: ImageMode, v: &StageView) -> mcap::McapResult<()> {
    let (now, row, pano, geom, grid, ps, ts) = (v.now, v.row, v.pano, v.geom, v.grid, v.ps, v.ts);
    let stage = row.stage;
    let new_panorama = pano
        .frame
        .as_ref()
        .filter(|f| open.last_panorama != Some(f.sequence));
    if let Some(frame) = new_panorama {
        let at = frame.exposure_start;
        write_proto(open, |c| c.wide_image, at, &raw_image(frame, "wide"))?;
        let notes = wide_annotations(frame, geom, ps, ts);
        write_proto(open, |c| c.wide_annotations, at, &notes)?;
    }
    if let Some(image) = posterior_image(grid, now) {
        write_proto(open, |c| c.ppm, now, &image)?;
    }
    // Search frames in visit order.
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
        write_proto(
            open,
            |c| c.search_image,
            frame.exposure_start,
            &raw_image(frame, &format!("search/{}", p.index)),
        )?;
        write_proto(
            open,
            |c| c.search_annotations,
            frame.exposure_start,
            &search_annotations(frame, hits),
        )?;
    }
    open.writer.flush()?;
    if let Some(frame) = new_panorama {
        open.last_panorama = Some(frame.sequence);
        let at = frame.exposure_start;
        write_json(open, |c| c.panorama, at, &FrameRecord::of(frame))?;
        if let Some(seg) = &pano.segmentation {
            let record = SegmentationRecord::of(frame, seg);
            write_json(open, |c| c.segmentation, at, &record)?;
        }
    }
    let records = stage_records(stage, ps, ts);
    write_json(open, |c| c.particles, now, &records.particles)?;
    write_json(open, |c| c.mirror, now, &records.mirror)?;
    write_json(open, |c| c.detections, now, &records.detections)?;
    write_json(open, |c| c.targets, now, &records.targets)?;
    write_json(open, |c| c.stage, now, row)?;
    // A cut file keeps every finished stage.
    open.writer.flush()
}

/// The probability searching posterior (prior density × what gazes left
/// unseen) on its square gaze grid, as a 32-bit float image.
fn posterior_image(grid: &PpmGrid, at: RigTime) -> Option<RawImage> {
    let post = &grid.posterior;
    let (cols, rows) = (post.prior.cols, post.prior.rows);
    if post.is_empty() || post.prior.mass.len() != cols * rows {
        return None;
    }
    // Scaled to its own largest cell: a cell holds about 1e-4 of the mass,
    // which an image viewer shows as black; where the mass lies is what
    // the image is for.
    let mass = post.map().mass;
    let top = mass.iter().copied().fold(0.0, f64::max);
    let scale = if top > 0.0 && top.is_finite() {
        1.0 / top
    } else {
        0.0
    };
    let mut data = Vec::with_capacity(4 * cols * rows);
    for m in mass {
        data.extend_from_slice(&((m * scale) as f32).to_le_bytes());
    }
    Some(RawImage {
        timestamp: stamp(at),
        frame_id: "ppm".into(),
        width: cols as u32,
        height: rows as u32,
        encoding: "32FC1".into(),
        step: 4 * cols as u32,
        data: data.into(),
    })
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

/// Writes a decision on the channel `pick` names, the decision channels
/// first if it is the first.
fn write_json(
    open: &mut Open,
    pick: fn(&Decisions) -> u16,
    at: RigTime,
    v: &impl Serialize,
) -> mcap::McapResult<()> {
    let data = serde_json::to_vec(v).expect("records serialise");
    let channels = match open.decisions {
        Some(c) => c,
        None => *open.decisions.insert(add_decisions(&mut open.writer)?),
    };
    let h = header(open, pick(&channels), at);
    open.writer.write_to_known_channel(&h, &data)
}

/// Writes an image or its overlay on the channel `pick` names, the image
/// channels first if it is the first.
fn write_proto(
    open: &mut Open,
    pick: fn(&Images) -> u16,
    at: RigTime,
    v: &impl Encode,
) -> mcap::McapResult<()> {
    let mut data = Vec::with_capacity(v.encoded_len().unwrap_or(1024));
    v.encode(&mut data).expect("a Vec grows");
    let channels = match open.images {
        Some(c) => c,
        None => *open.images.insert(add_images(&mut open.writer)?),
    };
    let h = header(open, pick(&channels), at);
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
