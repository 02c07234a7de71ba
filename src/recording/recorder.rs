//! The recording's file (DESIGN §8): an MCAP file, or a set of segments
//! ([`super::segments`]), written a stage at a time. Each stage's messages
//! go in as two chunks, images then decisions, each closed before the
//! next, so a run killed mid-way leaves a file readable up to its last
//! finished stage. A write error (a full disk) stops the recording and
//! keeps what is written; the run then ends ([`crate::run::drive`]).

use super::channels::Chan;
use super::keyframe::{KEYFRAME, KEYFRAME_MEDIA, Keyframe};
use super::messages::{Msg, StageMessages};
use super::names::{MODELS_METADATA, PROFILE, RUN_METADATA, SEGMENT_METADATA, label_set_name};
use super::records::ImageMode;
use super::segments::SegmentLimits;
use crate::timing::HostTimes;
use bevy_ecs::prelude::*;
use mcap::records::MessageHeader;
use saccade_components::RigTime;
use saccade_components::search::SearchConfig;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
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
    pub rig: &'a saccade_components::rig::RigDescription,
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

/// An open segment of a recording. Each kind's schemas and channels are
/// written just before its first message, into the chunk that holds it: a
/// chunk of schemas and channels alone has no message index, and some
/// readers (Foxglove Studio's, among them) refuse such a file. So the
/// image channels live in the first image chunk and the decision channels
/// in the first decision chunk, and a lean copy without the image chunks
/// still defines every channel it has messages of.
struct Open {
    writer: mcap::Writer<BufWriter<File>>,
    /// The file's ids of the decision channels, once defined.
    decisions: Option<Vec<u16>>,
    /// The file's ids of the image channels, once defined.
    images: Option<Vec<u16>>,
    sequence: u32,
    /// Which segment of the set it is, its file, and the rig time its
    /// first stage began at.
    index: u32,
    path: std::path::PathBuf,
    began: RigTime,
}

/// The recording being written; a resource of the world while the run goes.
#[derive(Resource)]
pub struct Recorder {
    open: Mutex<Option<Open>>,
    images: ImageMode,
    /// The first file of the set ([`super::segments`]).
    path: std::path::PathBuf,
    /// When a segment is closed and the next begun.
    limits: SegmentLimits,
    /// The run's metadata and the models', written again at the head of
    /// every segment.
    run: BTreeMap<String, String>,
    models: Mutex<Option<BTreeMap<String, String>>>,
    /// The segment to begin with the next stage written: its index and
    /// keyframe.
    next: Mutex<Option<(u32, Box<Keyframe>)>>,
    /// Set when a segment begins: its first stage writes the newest
    /// panorama again, so that the segment holds it.
    repeat_panorama: AtomicBool,
    /// The file being written, named in its write errors.
    writing: Mutex<std::path::PathBuf>,
    /// The first write error; recording stops there, the run goes on.
    /// [`Recorder::finish`] names the file with it.
    pub error: Arc<Mutex<Option<String>>>,
    /// Where the time spent recording is booked.
    pub times: Arc<HostTimes>,
}

/// What a segment after the first begins with.
struct SegmentHead<'a> {
    index: u32,
    keyframe: &'a Keyframe,
    models: Option<&'a BTreeMap<String, String>>,
}

/// Creates `path` and writes the header and the run's metadata, and for a
/// segment after the first its place, the models' metadata and its
/// keyframe.
fn create_file(
    path: &Path,
    run: &BTreeMap<String, String>,
    segment: Option<SegmentHead>,
) -> Result<mcap::Writer<BufWriter<File>>, String> {
    let file = File::create(path).map_err(|e| format!("cannot create it: {e}"))?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile(PROFILE)
        .library(concat!("saccade ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(|e| with_cause(&e))?;
    let metadata = |name: &str, metadata: BTreeMap<String, String>| mcap::records::Metadata {
        name: name.into(),
        metadata,
    };
    writer
        .write_metadata(&metadata(RUN_METADATA, run.clone()))
        .map_err(|e| with_cause(&e))?;
    if let Some(head) = segment {
        let k = head.keyframe;
        let place = BTreeMap::from([
            ("index".to_string(), head.index.to_string()),
            ("first_stage".to_string(), k.stage.to_string()),
            ("began_ns".to_string(), k.clock.0.to_string()),
        ]);
        writer
            .write_metadata(&metadata(SEGMENT_METADATA, place))
            .map_err(|e| with_cause(&e))?;
        if let Some(models) = head.models {
            writer
                .write_metadata(&metadata(MODELS_METADATA, models.clone()))
                .map_err(|e| with_cause(&e))?;
        }
        writer
            .attach(&mcap::Attachment {
                log_time: k.clock.0,
                create_time: k.clock.0,
                name: KEYFRAME.into(),
                media_type: KEYFRAME_MEDIA.into(),
                data: k.encode().into(),
            })
            .map_err(|e| with_cause(&e))?;
        writer.flush().map_err(|e| with_cause(&e))?;
    }
    Ok(writer)
}

impl Recorder {
    /// Creates `path` and writes the header and the run's metadata (the
    /// schemas and channels come with the first messages; [`Open`]). It
    /// goes on in segments beside `path` at the default limits.
    pub fn create(path: &Path, run: &RunDescription) -> Result<Recorder, String> {
        Recorder::create_with(path, run, SegmentLimits::default())
    }

    /// As [`Recorder::create`], with segments closed at `limits`.
    pub fn create_with(
        path: &Path,
        run: &RunDescription,
        limits: SegmentLimits,
    ) -> Result<Recorder, String> {
        let meta = run_metadata(run);
        let writer = create_file(path, &meta, None)?;
        Ok(Recorder {
            open: Mutex::new(Some(Open {
                writer,
                decisions: None,
                images: None,
                sequence: 0,
                index: 0,
                path: path.to_path_buf(),
                began: RigTime::ZERO,
            })),
            images: run.images,
            path: path.to_path_buf(),
            limits,
            run: meta,
            models: Mutex::new(None),
            next: Mutex::new(None),
            repeat_panorama: AtomicBool::new(false),
            writing: Mutex::new(path.to_path_buf()),
            error: Arc::default(),
            times: Arc::default(),
        })
    }

    /// The set's first file.
    pub fn path(&self) -> &Path {
        &self.path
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
            metadata: metadata.clone(),
        });
        drop(guard);
        *self.models.lock().expect("recorder lock") = Some(metadata);
        self.fail_on(written.map_err(|e| with_cause(&e)));
    }

    /// Whether the segment being written is full at rig time `now`: its
    /// file has reached the size limit, or its stages the rig time.
    pub fn segment_due(&self, now: RigTime) -> bool {
        let guard = self.open.lock().expect("recorder lock");
        let Some(open) = guard.as_ref() else {
            return false;
        };
        let bytes = std::fs::metadata(&open.path).map_or(0, |m| m.len());
        self.limits.reached(bytes, now.since(open.began))
    }

    /// Closes the segment being written (its summary); the next, which
    /// starts from `keyframe` (the state before its first stage), is
    /// created when that stage is written, so a run that ends at the
    /// boundary leaves no segment without a stage. On an error, keeps what
    /// is written and writes no more.
    pub fn begin_segment(&self, keyframe: Keyframe) {
        let Some(mut open) = self.open.lock().expect("recorder lock").take() else {
            return;
        };
        let closed = HostTimes::time(&self.times.recording_ns, || open.writer.finish())
            .map_err(|e| with_cause(&e));
        if self.fail_on(closed).is_some() {
            *self.next.lock().expect("recorder lock") = Some((open.index + 1, Box::new(keyframe)));
            self.repeat_panorama.store(true, Ordering::Relaxed);
        }
    }

    /// Creates the segment [`Recorder::begin_segment`] left to begin, if
    /// one waits: its file, its head and keyframe.
    fn open_next(&self) {
        let Some((index, keyframe)) = self.next.lock().expect("recorder lock").take() else {
            return;
        };
        let path = super::segments::segment_path(&self.path, index);
        *self.writing.lock().expect("recorder lock") = path.clone();
        let models = self.models.lock().expect("recorder lock").clone();
        let head = SegmentHead {
            index,
            keyframe: &keyframe,
            models: models.as_ref(),
        };
        let created = HostTimes::time(&self.times.recording_ns, || {
            create_file(&path, &self.run, Some(head))
        });
        let Some(writer) = self.fail_on(created) else {
            return;
        };
        *self.open.lock().expect("recorder lock") = Some(Open {
            writer,
            decisions: None,
            images: None,
            sequence: 0,
            index,
            path,
            began: keyframe.clock,
        });
    }

    /// Whether a segment began since the last stage was written (its
    /// first stage writes the newest panorama again); clears it.
    pub(super) fn take_repeat(&self) -> bool {
        self.repeat_panorama.swap(false, Ordering::Relaxed)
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
    m.insert("labels".into(), label_set_name(run.labels).into());
    if let Some(scene) = &run.scene_toml {
        m.insert("scene".into(), scene.clone());
    }
    m
}

impl Recorder {
    /// The first write error, once one came (a full disk, a file past its
    /// size limit): the file keeps every stage written before it.
    pub fn failed(&self) -> Option<String> {
        let e = self.error.lock().expect("recorder lock").clone()?;
        let path = self.writing.lock().expect("recorder lock");
        Some(format!("cannot write {}: {e}", path.display()))
    }

    /// Which search frames it keeps.
    pub fn images(&self) -> ImageMode {
        self.images
    }

    /// Whether it still writes (a write error closes it): a segment is
    /// open or waits to begin.
    pub(super) fn is_open(&self) -> bool {
        self.open.lock().expect("recorder lock").is_some()
            || self.next.lock().expect("recorder lock").is_some()
    }

    /// Writes a stage's messages as two chunks, images then decisions,
    /// into a new segment if one waits to begin; on an error, keeps what
    /// is written and writes no more.
    pub(super) fn write_stage(&self, msgs: &StageMessages) {
        self.open_next();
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
