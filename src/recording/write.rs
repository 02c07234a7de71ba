//! Writing a run as it goes (DESIGN §8): to an MCAP file, to the live
//! view (`--live`), or both.
//!
//! The Record set's `record_stage` makes each stage's decisions on the
//! search's own JSON channels and its frames on Foxglove's well-known
//! schemas ([`super::images`]), all at rig time, once, and hands them to
//! each output: the file closes the stage's chunks, so a run killed
//! mid-way leaves a file readable up to the last finished stage; the live
//! view offers them to its viewers ([`crate::live`]). Nothing from the
//! host's clock goes in, so the same run gives the same bytes, with
//! viewers or without. The channels and their fields are documented in
//! `docs/recording.md`.

use super::channels::{Chan, live_id};
use super::images::{posterior_image, raw_image, search_annotations, wide_annotations};
use super::records::{
    FrameRecord, ImageMode, ParticleRow, SegmentationRecord, stage_particles, stage_records,
};
use super::{MODELS_METADATA, PROFILE, RUN_METADATA};
use crate::live::LiveView;
use crate::timing::HostTimes;
use bevy_ecs::prelude::*;
use foxglove::Encode;
use mcap::records::MessageHeader;
use saccade_components::search::{Panorama, PpmGrid, RigGeometry, SearchConfig, StageLog, Target};
use saccade_components::{RigClock, RigTime};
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

/// An open recording. Each kind's schemas and channels are written just
/// before its first message, into the chunk that holds it: a chunk of
/// schemas and channels alone has no message index, and some readers
/// (Foxglove Studio's, among them) refuse such a file. So the image
/// channels live in the first image chunk and the decision channels in the
/// first decision chunk, and a lean copy without the image chunks still
/// defines every channel it has messages of.
struct Open {
    writer: mcap::Writer<BufWriter<File>>,
    /// The file's ids of the decision channels, once defined.
    decisions: Option<Vec<u16>>,
    /// The file's ids of the image channels, once defined.
    images: Option<Vec<u16>>,
    sequence: u32,
}

/// The recording being written; a resource of the world while the run goes.
#[derive(Resource)]
pub struct Recorder {
    open: Mutex<Option<Open>>,
    images: ImageMode,
    /// The file, named in its write errors.
    path: std::path::PathBuf,
    /// The first write error; recording stops there, the run goes on.
    /// [`Recorder::finish`] names the file with it.
    pub error: Arc<Mutex<Option<String>>>,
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
            .map_err(|e| with_cause(&e))?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: RUN_METADATA.into(),
                metadata: run_metadata(run),
            })
            .map_err(|e| with_cause(&e))?;
        Ok(Recorder {
            open: Mutex::new(Some(Open {
                writer,
                decisions: None,
                images: None,
                sequence: 0,
            })),
            images: run.images,
            path: path.to_path_buf(),
            error: Arc::default(),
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
        self.fail_on(written.map_err(|e| with_cause(&e)));
    }

    /// Writes the summary and closes the file; the first error, if any.
    pub fn finish(&self) -> Result<(), String> {
        if let Some(mut open) = self.open.lock().expect("recorder lock").take() {
            let done = HostTimes::time(&self.times.recording_ns, || open.writer.finish())
                .map_err(|e| with_cause(&e));
            self.fail_on(done);
        }
        self.failed().map_or(Ok(()), Err)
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

/// Defines the channels of one kind (images or decisions), in the table's
/// order; their ids in the file.
fn add_channels(w: &mut mcap::Writer<BufWriter<File>>, images: bool) -> mcap::McapResult<Vec<u16>> {
    let none = BTreeMap::new();
    let mut ids = Vec::new();
    for chan in Chan::ALL.into_iter().filter(|c| c.is_image() == images) {
        let s = chan.schema();
        let schema = w.add_schema(&s.name, &s.encoding, &s.data)?;
        ids.push(w.add_channel(schema, chan.topic(), chan.message_encoding(), &none)?);
    }
    Ok(ids)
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

/// Where a stage goes: the file, the live view, either or both.
#[derive(bevy_ecs::system::SystemParam)]
pub struct StageOutputs<'w, 's> {
    recorder: Option<Res<'w, Recorder>>,
    live: Option<Res<'w, LiveView>>,
    /// The sequence number of the last panorama written.
    last_panorama: Local<'s, Option<u64>>,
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

/// What an output takes of a stage.
struct Takers<'a> {
    /// The file, and which search frames it keeps.
    file: Option<ImageMode>,
    live: Option<&'a LiveView>,
}

impl Takers<'_> {
    /// Who takes a message on `chan`: (the file, the live view).
    fn of(&self, chan: Chan) -> (bool, bool) {
        let live = self.live.is_some_and(|l| l.server.wants(live_id(chan)));
        (self.file.is_some(), live)
    }

    /// Who takes a search frame and its overlay.
    fn of_frame(&self, has_hits: bool) -> (bool, bool) {
        let file = match self.file {
            Some(ImageMode::All) => true,
            Some(ImageMode::Hits) => has_hits,
            Some(ImageMode::None) | None => false,
        };
        let live = self.live.is_some_and(|l| {
            l.takes_frame(has_hits)
                && [Chan::SearchImage, Chan::SearchAnnotations]
                    .iter()
                    .any(|c| l.server.wants(live_id(*c)))
        });
        (file, live)
    }
}

/// A message made once for the outputs that take it.
struct Msg {
    chan: Chan,
    at: RigTime,
    data: Vec<u8>,
    file: bool,
    live: bool,
}

/// A stage's messages: its images (a new panorama, the PPM posterior, the
/// kept search frames, with their overlays), then its decisions (the new
/// panorama's header and segmentation, particles, mirror commands,
/// detections, targets, the stage row). The file writes each kind as a
/// chunk: a replay from recorded detections skips the first kind unread
/// ([`super::lean::without_chunks_of`]), and a cut file keeps every stage
/// whose decisions it holds with its images, which come first.
#[derive(Default)]
struct StageMessages {
    images: Vec<Msg>,
    decisions: Vec<Msg>,
}

impl Msg {
    /// A message for `who`: (the file, the live view).
    fn new(chan: Chan, at: RigTime, data: Vec<u8>, who: (bool, bool)) -> Msg {
        let (file, live) = who;
        Msg {
            chan,
            at,
            data,
            file,
            live,
        }
    }
}

impl StageMessages {
    fn json(&mut self, takers: &Takers, chan: Chan, at: RigTime, v: &impl Serialize) {
        let who = takers.of(chan);
        if who.0 || who.1 {
            let data = serde_json::to_vec(v).expect("records serialise");
            self.decisions.push(Msg::new(chan, at, data, who));
        }
    }

    fn proto<E: Encode>(
        &mut self,
        who: (bool, bool),
        chan: Chan,
        at: RigTime,
        v: impl FnOnce() -> Option<E>,
    ) {
        if !(who.0 || who.1) {
            return;
        }
        if let Some(v) = v() {
            let mut data = Vec::with_capacity(v.encoded_len().unwrap_or(1024));
            v.encode(&mut data).expect("a Vec grows");
            self.images.push(Msg::new(chan, at, data, who));
        }
    }
}

/// Writes this stage to the recording and offers it to the live view.
pub fn record_stage(mut out: StageOutputs, world: StageWorld) {
    let recorder = out.recorder.as_deref().filter(|r| r.is_open());
    let live = out.live.as_deref();
    if recorder.is_none() && live.is_none() {
        return;
    }
    let Some(row) = world.log.rows.last() else {
        return;
    };
    let times = recorder
        .map(|r| &r.times)
        .or(live.map(|l| &l.times))
        .expect("an output");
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
    let takers = Takers {
        file: recorder.map(|r| r.images),
        live,
    };
    HostTimes::time(&times.recording_ns, || {
        let msgs = stage_messages(&takers, &view, &mut out.last_panorama);
        if let Some(recorder) = recorder {
            recorder.write_stage(&msgs);
        }
        if let Some(live) = live {
            publish(live, msgs, view.now);
        }
    });
}

/// Makes a stage's messages for the outputs that take them.
fn stage_messages(who: &Takers, v: &StageView, last_panorama: &mut Option<u64>) -> StageMessages {
    let mut m = StageMessages::default();
    let (now, ps, ts) = (v.now, v.ps, v.ts);
    let new_panorama = v
        .pano
        .frame
        .as_ref()
        .filter(|f| *last_panorama != Some(f.sequence));
    if let Some(frame) = new_panorama {
        let at = frame.exposure_start;
        // A frame without its pixels (a replay from recorded detections
        // reads none) is no image; its overlay still is.
        m.proto(who.of(Chan::WideImage), Chan::WideImage, at, || {
            (!frame.rgb.is_empty()).then(|| raw_image(frame, "wide"))
        });
        m.proto(
            who.of(Chan::WideAnnotations),
            Chan::WideAnnotations,
            at,
            || Some(wide_annotations(frame, v.geom, ps, ts)),
        );
    }
    m.proto(who.of(Chan::Ppm), Chan::Ppm, now, || {
        posterior_image(v.grid, now)
    });
    // Search frames in visit order.
    let mut visits: Vec<_> = ps
        .iter()
        .filter_map(|(p, v, o, d)| Some(((*v)?.order, p, (*o)?.frame.as_ref()?, *d)))
        .collect();
    visits.sort_by_key(|(order, ..)| *order);
    for (_, p, frame, d) in visits {
        let hits = d.map(|d| d.0.as_slice()).unwrap_or(&[]);
        let who = who.of_frame(!hits.is_empty());
        let at = frame.exposure_start;
        m.proto(who, Chan::SearchImage, at, || {
            (!frame.rgb.is_empty()).then(|| raw_image(frame, &format!("search/{}", p.index)))
        });
        m.proto(who, Chan::SearchAnnotations, at, || {
            Some(search_annotations(frame, hits))
        });
    }
    if let Some(frame) = new_panorama {
        *last_panorama = Some(frame.sequence);
        let at = frame.exposure_start;
        m.json(who, Chan::Panorama, at, &FrameRecord::of(frame));
        if let Some(seg) = &v.pano.segmentation {
            let record = SegmentationRecord::of(frame, seg);
            m.json(who, Chan::Segmentation, at, &record);
        }
    }
    let records = stage_records(v.row.stage, ps, ts);
    m.json(who, Chan::Particles, now, &records.particles);
    m.json(who, Chan::Mirror, now, &records.mirror);
    m.json(who, Chan::Detections, now, &records.detections);
    m.json(who, Chan::Targets, now, &records.targets);
    m.json(who, Chan::Stage, now, v.row);
    m
}

/// Offers a stage's messages to the live view's viewers, then the rig
/// clock's time.
fn publish(live: &LiveView, msgs: StageMessages, now: RigTime) {
    for m in msgs
        .images
        .into_iter()
        .chain(msgs.decisions)
        .filter(|m| m.live)
    {
        live.server
            .publish(live_id(m.chan), m.at.0, Arc::new(m.data));
    }
    live.server.time(now.0);
}

impl Recorder {
    /// The first write error, once one came (a full disk, a file past its
    /// size limit): the file keeps every stage written before it.
    pub fn failed(&self) -> Option<String> {
        let e = self.error.lock().expect("recorder lock").clone()?;
        Some(format!("cannot write {}: {e}", self.path.display()))
    }

    /// Whether it still writes (a write error closes it).
    fn is_open(&self) -> bool {
        self.open.lock().expect("recorder lock").is_some()
    }

    /// Writes a stage's messages as two chunks, images then decisions;
    /// on an error, keeps what is written and writes no more.
    fn write_stage(&self, msgs: &StageMessages) {
        let mut guard = self.open.lock().expect("recorder lock");
        let Some(open) = guard.as_mut() else {
            return;
        };
        let written =
            write_chunk(open, &msgs.images).and_then(|_| write_chunk(open, &msgs.decisions));
        drop(guard);
        if self.fail_on(written.map_err(|e| with_cause(&e))).is_none()
            && let Some(mut open) = self.open.lock().expect("recorder lock").take()
        {
            let _ = open.writer.finish();
        }
    }
}

/// Writes the messages the file takes and closes the chunk; a kind's
/// channels are defined with its first message.
fn write_chunk(open: &mut Open, msgs: &[Msg]) -> mcap::McapResult<()> {
    for m in msgs.iter().filter(|m| m.file) {
        let id = channel_id(open, m.chan)?;
        let h = header(open, id, m.at);
        open.writer.write_to_known_channel(&h, &m.data)?;
    }
    // A cut file keeps every finished chunk.
    open.writer.flush()
}

/// The file's id of `chan`, its kind's channels defined first if it is
/// the kind's first message.
fn channel_id(open: &mut Open, chan: Chan) -> mcap::McapResult<u16> {
    let image = chan.is_image();
    let slot = if image {
        &mut open.images
    } else {
        &mut open.decisions
    };
    let ids = match slot {
        Some(ids) => ids,
        None => slot.insert(add_channels(&mut open.writer, image)?),
    };
    let first = if image { Chan::DECISIONS } else { 0 };
    Ok(ids[chan.index() - first])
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

/// An error in words with what caused it (the mcap crate's I/O error says
/// "I/O error from writing" and keeps the reason, e.g. a full disk, as its
/// source).
fn with_cause(e: &dyn std::error::Error) -> String {
    match e.source() {
        Some(cause) => format!("{e}: {cause}"),
        None => e.to_string(),
    }
}
