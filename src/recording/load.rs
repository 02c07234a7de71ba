//! A recording read into memory (DESIGN §8): its run's description, each
//! stage's decision records, the mirror commands, and the frames. The file
//! is read front to back with bounded lengths ([`super::read`]), so a cut
//! recording loads up to its last complete stage and says where it stops;
//! the recorded config, rig and scene pass the same checks as files named
//! on the command line.

use super::integrity::{CorruptChunk, Crc, Sections};
use super::keyframe;
use super::names::{MODELS_METADATA, PROFILE, RUN_METADATA, SEGMENT_METADATA, label_set_named};
use super::read::Records;
use super::records::{FrameRecord, MirrorRecord, SegmentationRecord, Stamped, topic};
use crate::models::vision::palette::LabelSet;
use foxglove::Decode;
use foxglove::messages::RawImage;
use mcap::records::Record;
use saccade_components::Frame;
use saccade_components::rig::RigDescription;
use saccade_components::search::SearchConfig;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;

/// The run a recording describes (its `saccade.run` metadata).
#[derive(Clone, Debug)]
pub struct RunMeta {
    pub version: String,
    pub config: SearchConfig,
    pub detector: String,
    pub segmenter: String,
    pub images: String,
    pub rig: RigDescription,
    pub labels: LabelSet,
    pub scene_toml: Option<String>,
}

/// The models built for the run (its `saccade.models` metadata; recordings
/// made before it was written have none).
#[derive(Clone, Debug, PartialEq)]
pub struct ModelsMeta {
    /// The detector gives its own σ per box edge.
    pub learned_sigma: bool,
    /// The engines that ran the detector and the segmenter (`tract`,
    /// `ort`), or `none`.
    pub detector_engine: String,
    pub segmenter_engine: String,
}

/// One stage's decision records as the file holds them (raw JSON).
#[derive(Clone, Debug, Default)]
pub struct RecordedStage {
    pub particles: Option<Vec<u8>>,
    pub mirror: Option<Vec<u8>>,
    pub detections: Option<Vec<u8>>,
    pub targets: Option<Vec<u8>>,
    pub stage: Option<Vec<u8>>,
}

impl RecordedStage {
    pub fn complete(&self) -> bool {
        self.particles.is_some()
            && self.mirror.is_some()
            && self.detections.is_some()
            && self.targets.is_some()
            && self.stage.is_some()
    }
}

/// A recording read into memory.
pub struct Recording {
    pub run: RunMeta,
    pub stages: BTreeMap<u32, RecordedStage>,
    /// Mirror commands in the order they were given, with their stage.
    pub commands: Vec<(u32, MirrorRecord)>,
    /// Each command's outcome by trigger time: (stage, particle, frame).
    pub by_trigger: BTreeMap<u64, (u32, u32, Option<FrameRecord>)>,
    /// Search frames' pixels by exposure start.
    pub search_pixels: BTreeMap<u64, Vec<u8>>,
    /// Panoramas by exposure start.
    pub panoramas: BTreeMap<u64, Frame>,
    /// What the segmenter made of each panorama, by its exposure start.
    pub segmentations: BTreeMap<u64, SegmentationRecord>,
    /// The models built for the run, where the file says.
    pub models: Option<ModelsMeta>,
    /// The file ended properly (summary, footer, closing magic).
    pub complete: bool,
    /// Why the read stopped early, where it did.
    pub stopped: Option<String>,
    /// It stopped at a malformed record, not at a cut.
    pub damaged: bool,
    /// The chunks skipped as corrupt, placed in their stages.
    pub corrupt: Vec<CorruptChunk>,
    /// What the data and summary sections' CRCs say.
    pub crc: Sections,
    /// Where it is a segment after a set's first: its place and the state
    /// its first stage starts from.
    pub segment: Option<SegmentMeta>,
}

/// A segment's place in its set (its `saccade.segment` metadata) and its
/// keyframe.
#[derive(Clone, Debug)]
pub struct SegmentMeta {
    pub index: u32,
    pub first_stage: u32,
    /// The rig time its first stage began at, ns.
    pub began_ns: u64,
    /// None where its keyframe attachment is corrupt (its CRC differs):
    /// the segment is then refused as corrupt from its first stage.
    pub keyframe: Option<std::sync::Arc<super::keyframe::Keyframe>>,
}

/// Corrupt chunks named in a message; the rest are counted.
const SHOWN: usize = 3;

/// Why a file cannot be replayed: it is not MCAP, or not ours.
pub fn not_ours(profile: &str) -> String {
    if profile == PROFILE {
        return format!(
            "the file ends before its `{RUN_METADATA}` metadata (cut right after it was created): \
             it holds no stage to replay"
        );
    }
    format!(
        "not a saccade recording: its profile is `{profile}` and it has no `{RUN_METADATA}` metadata; \
         replay reads files written by `saccade run --record` (`saccade inspect` reads any MCAP file)"
    )
}

#[derive(serde::Deserialize)]
struct StageOf {
    stage: u32,
}

fn parse<T: DeserializeOwned>(data: &[u8], what: &str) -> Result<T, String> {
    serde_json::from_slice(data).map_err(|e| format!("{what}: {e}"))
}

impl Recording {
    /// Reads `buf`; fails if it is not a saccade recording or its
    /// description cannot be used.
    pub fn read(buf: &[u8]) -> Result<Recording, String> {
        Recording::read_with(buf, true)
    }

    /// Reads `buf`, keeping the frames' pixels only if `pixels`: a replay
    /// from recorded detections needs none, and its panoramas are their
    /// headers.
    pub fn read_with(buf: &[u8], pixels: bool) -> Result<Recording, String> {
        // The image chunks are left unread only where the data section's
        // CRC vouches for them and the summary's for the index that finds
        // them (so the chunks and offsets named are the file's own);
        // otherwise every chunk is read, so a corrupt one is found and
        // placed.
        let crc = super::integrity::sections(buf);
        let lean = (!pixels && crc.data == Crc::Matches && crc.summary != Crc::Differs)
            .then(|| super::lean::without_chunks_of(buf, &topic::IMAGES))
            .flatten();
        let buf = lean.as_deref().unwrap_or(buf);
        if !buf.starts_with(mcap::MAGIC) {
            return Err("not an MCAP file: it does not start with the MCAP magic bytes".into());
        }
        let mut reader = Records::new(buf);
        let mut ends: BTreeMap<u32, u64> = BTreeMap::new();
        let mut profile = String::new();
        let mut meta: Option<BTreeMap<String, String>> = None;
        let mut topics: BTreeMap<u16, String> = BTreeMap::new();
        let mut stages: BTreeMap<u32, RecordedStage> = BTreeMap::new();
        let mut commands = Vec::new();
        let mut frame_heads: BTreeMap<u64, FrameRecord> = BTreeMap::new();
        let mut wide_pixels: BTreeMap<u64, Vec<u8>> = BTreeMap::new();
        let mut search_pixels = BTreeMap::new();
        let mut segmentations = BTreeMap::new();
        let mut models = None;
        let (mut place, mut kept) = (None, None);
        let (mut stopped, mut footer) = (None, false);
        for record in reader.by_ref() {
            let record = match record {
                Ok(r) => r,
                Err(e) => {
                    stopped = Some(e);
                    break;
                }
            };
            match record {
                Record::Header(h) => profile = h.profile,
                Record::Channel(c) => {
                    topics.insert(c.id, c.topic);
                }
                Record::Metadata(m) if m.name == RUN_METADATA => meta = Some(m.metadata),
                Record::Metadata(m) if m.name == MODELS_METADATA => {
                    models = Some(models_meta(&m.metadata)?)
                }
                Record::Metadata(m) if m.name == SEGMENT_METADATA => place = Some(m.metadata),
                Record::Attachment { header, data, .. } if header.name == keyframe::KEYFRAME => {
                    kept = Some(keyframe::Keyframe::decode(&data)?);
                }
                Record::Footer(_) => footer = true,
                Record::Message { header, data } => {
                    let Some(t) = topics.get(&header.channel_id) else {
                        continue;
                    };
                    let at = header.log_time;
                    let mut decision =
                        |s: &mut BTreeMap<u32, RecordedStage>| -> Result<(), String> {
                            let stage = parse::<StageOf>(&data, t)?.stage;
                            if t == topic::STAGE {
                                ends.insert(stage, at);
                            }
                            let slot = s.entry(stage).or_default();
                            let field = match t.as_str() {
                                topic::PARTICLES => &mut slot.particles,
                                topic::MIRROR => &mut slot.mirror,
                                topic::DETECTIONS => &mut slot.detections,
                                topic::TARGETS => &mut slot.targets,
                                _ => &mut slot.stage,
                            };
                            *field = Some(data.to_vec());
                            Ok(())
                        };
                    match t.as_str() {
                        topic::PARTICLES | topic::DETECTIONS | topic::TARGETS | topic::STAGE => {
                            decision(&mut stages)?
                        }
                        topic::MIRROR => {
                            decision(&mut stages)?;
                            let m: Stamped<MirrorRecord> = parse(&data, t)?;
                            let mut items = m.items;
                            items.sort_by_key(|c| c.order);
                            commands.extend(items.into_iter().map(|c| (m.stage, c)));
                        }
                        topic::PANORAMA => {
                            frame_heads.insert(at, parse(&data, t)?);
                        }
                        topic::SEGMENTATION => {
                            let s: SegmentationRecord = parse(&data, t)?;
                            segmentations.insert(s.exposure_start_ns, s);
                        }
                        topic::WIDE_IMAGE | topic::SEARCH_IMAGE if !pixels => {}
                        topic::WIDE_IMAGE | topic::SEARCH_IMAGE => {
                            let image = RawImage::decode(data.as_ref())
                                .map_err(|e| format!("{t} at {at} ns: {e}"))?;
                            let map = if t == topic::WIDE_IMAGE {
                                &mut wide_pixels
                            } else {
                                &mut search_pixels
                            };
                            map.insert(at, image.data.to_vec());
                        }
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        let Some(meta) = meta.filter(|_| profile == PROFILE) else {
            return Err(not_ours(&profile));
        };
        let run = run_meta(&meta)?;
        let mut corrupt = std::mem::take(&mut reader.corrupt);
        let lost_keyframe = corrupt
            .iter()
            .any(|c| c.attachment.as_deref() == Some(keyframe::KEYFRAME));
        let segment = segment_meta(place, kept, lost_keyframe)?;
        let stage_channel = topics
            .iter()
            .find(|(_, t)| t.as_str() == topic::STAGE)
            .map(|(id, _)| *id);
        super::integrity::place(&mut corrupt, &ends, stage_channel);
        for c in corrupt.iter_mut().filter(|c| c.attachment.is_some()) {
            // What a segment starts from: its first stage and all after.
            c.stage = Some(segment.as_ref().map_or(0, |s| s.first_stage));
        }
        let image = |id: &u16| {
            topics
                .get(id)
                .is_some_and(|t| topic::IMAGES.contains(&t.as_str()))
        };
        for c in &mut corrupt {
            c.images_only = !c.channels.is_empty() && c.channels.iter().all(image);
        }
        let mut panoramas = BTreeMap::new();
        let wide = (run.rig.wide.width, run.rig.wide.height);
        for (at, head) in frame_heads {
            if !pixels {
                panoramas.insert(at, head.with_pixels(Vec::new()));
                continue;
            }
            let Some(rgb) = wide_pixels.remove(&at) else {
                continue;
            };
            if (head.width, head.height) != wide {
                return Err(format!(
                    "the panorama at {at} ns is {}×{}, and the recorded rig's wide camera {}×{}",
                    head.width, head.height, wide.0, wide.1
                ));
            }
            if Some(rgb.len()) != rgb8_len(&head) {
                return Err(format!(
                    "the panorama at {at} ns has {} bytes of pixels, and its header says {}×{} rgb8",
                    rgb.len(),
                    head.width,
                    head.height
                ));
            }
            panoramas.insert(at, head.with_pixels(rgb));
        }
        let by_trigger = commands
            .iter()
            .filter(|(_, c)| c.moved.is_some())
            .map(|(s, c)| (c.trigger_ns, (*s, c.index, c.frame)))
            .collect();
        Ok(Recording {
            run,
            stages,
            commands,
            by_trigger,
            search_pixels,
            panoramas,
            segmentations,
            models,
            complete: stopped.is_none() && footer && buf.ends_with(mcap::MAGIC),
            damaged: stopped.as_ref().is_some_and(super::read::Stop::is_damage),
            stopped: stopped.map(|s| s.message().to_owned()),
            corrupt,
            crc,
            segment,
        })
    }

    /// The stage it starts at: 0, or a segment's first.
    pub fn first_stage(&self) -> u32 {
        self.segment.as_ref().map_or(0, |s| s.first_stage)
    }

    /// How many stages, from its first without a gap, hold all their
    /// decisions.
    pub fn complete_stages(&self) -> u32 {
        (self.first_stage()..)
            .take_while(|s| self.stages.get(s).is_some_and(RecordedStage::complete))
            .count() as u32
    }

    /// The stages it holds complete, in words: `stages 0 to 9`.
    pub fn describe_stages(&self) -> String {
        let first = self.first_stage();
        match self.complete_stages() {
            0 => "no complete stage".into(),
            n => format!("stages {first} to {}", first + n - 1),
        }
    }

    /// Whether a checksum says the file changed after it was written
    /// ([`super::integrity::is_corrupt`]).
    pub fn is_corrupt(&self) -> bool {
        super::integrity::is_corrupt(&self.corrupt, self.crc, self.damaged)
    }

    /// The first stage a corrupt chunk belongs to; none where no chunk is
    /// corrupt or none can be placed. Without `images`, chunks of images
    /// alone do not count (a replay from recorded detections reads none).
    pub fn first_corrupt_stage(&self, images: bool) -> Option<u32> {
        self.corrupt
            .iter()
            .filter(|c| images || !c.images_only)
            .filter_map(|c| c.stage)
            .min()
    }

    /// The corruption in words: each corrupt chunk with its stage, or
    /// where the data section's or the summary's CRC differs with no chunk
    /// to blame, that.
    pub fn describe_corruption(&self) -> String {
        // A few chunks by name: a file may hold thousands of them.
        let mut parts: Vec<String> = self
            .corrupt
            .iter()
            .take(SHOWN)
            .map(CorruptChunk::describe)
            .collect();
        if self.corrupt.len() > SHOWN {
            parts.push(format!("and {} more chunks", self.corrupt.len() - SHOWN));
        }
        if self.corrupt.is_empty() && self.crc.data == Crc::Differs {
            parts.push(
                "the data section differs from its CRC outside every chunk's records (the run's \
                 metadata, a chunk's header or a message index): which stage it touches cannot \
                 be told"
                    .into(),
            );
        }
        if self.crc.summary == Crc::Differs {
            parts.push("the summary section differs from its CRC".into());
        }
        parts.join("; ")
    }

    /// ` (the file is cut: …)` where it is, for messages.
    pub fn cut_note(&self) -> String {
        self.stopped
            .as_ref()
            .map_or(String::new(), |e| format!(" (the file is cut: {e})"))
    }

    /// The scene the run looked at, where the file holds one, checked
    /// with the recorded rig as a scene file is checked with a rig file.
    pub fn scene(&self) -> Result<Option<saccade_components::Scene>, String> {
        let Some(text) = self.run.scene_toml.as_deref() else {
            return Ok(None);
        };
        let scene = crate::sim::scene_file::parse_scene(text)
            .map_err(|e| format!("its recorded scene does not load: {e}"))?;
        let rig = &self.run.rig;
        saccade_components::rig::check_world(&scene.field, &rig.wide, &rig.optics)
            .map_err(|e| format!("its recorded scene and rig: {e}"))?;
        Ok(Some(scene))
    }
}

/// The bytes of an rgb8 frame of `head`'s size; none for an empty or
/// impossible size.
pub fn rgb8_len(head: &FrameRecord) -> Option<usize> {
    let (w, h) = (head.width as usize, head.height as usize);
    (w > 0 && h > 0)
        .then(|| w.checked_mul(h)?.checked_mul(3))
        .flatten()
}

/// A segment's place and keyframe, which come together or not at all.
fn segment_meta(
    place: Option<BTreeMap<String, String>>,
    kept: Option<keyframe::Keyframe>,
    lost: bool,
) -> Result<Option<SegmentMeta>, String> {
    let (place, keyframe) = match (place, kept) {
        (None, None) => return Ok(None),
        (Some(p), Some(k)) => (p, Some(k)),
        (Some(p), None) if lost => (p, None),
        (Some(_), None) => {
            return Err(format!(
                "its `{SEGMENT_METADATA}` metadata says it is a segment, and it has no `{}` \
                 attachment to start from",
                keyframe::KEYFRAME
            ));
        }
        (None, Some(_)) => {
            return Err(format!(
                "it has a `{}` attachment and no `{SEGMENT_METADATA}` metadata",
                keyframe::KEYFRAME
            ));
        }
    };
    let number = |k: &str| -> Result<u64, String> {
        let v = place
            .get(k)
            .ok_or_else(|| format!("its `{SEGMENT_METADATA}` metadata has no `{k}`"))?;
        v.parse().map_err(|_| {
            format!(
                "its `{SEGMENT_METADATA}` metadata has {k} `{}`, not a number",
                saccade_components::limits::echo(v)
            )
        })
    };
    let index = u32::try_from(number("index")?).map_err(|_| "its segment index is too large")?;
    let first_stage =
        u32::try_from(number("first_stage")?).map_err(|_| "its first stage is too large")?;
    if let Some(k) = keyframe.as_ref().filter(|k| k.stage != first_stage) {
        return Err(format!(
            "its segment starts at stage {first_stage}, and its keyframe at stage {}",
            k.stage
        ));
    }
    Ok(Some(SegmentMeta {
        index,
        first_stage,
        began_ns: number("began_ns")?,
        keyframe: keyframe.map(std::sync::Arc::new),
    }))
}

fn models_meta(m: &BTreeMap<String, String>) -> Result<ModelsMeta, String> {
    let get = |k: &str| {
        m.get(k)
            .cloned()
            .ok_or_else(|| format!("its `{MODELS_METADATA}` metadata has no `{k}`"))
    };
    let learned_sigma = match get("learned_sigma")?.as_str() {
        "true" => true,
        "false" => false,
        other => {
            return Err(format!(
                "its `{MODELS_METADATA}` metadata has learned_sigma `{other}`; expected true or false"
            ));
        }
    };
    Ok(ModelsMeta {
        learned_sigma,
        detector_engine: get("detector_engine")?,
        segmenter_engine: get("segmenter_engine")?,
    })
}

fn run_meta(m: &BTreeMap<String, String>) -> Result<RunMeta, String> {
    let get = |k: &str| {
        m.get(k)
            .cloned()
            .ok_or_else(|| format!("its `{RUN_METADATA}` metadata has no `{k}`"))
    };
    let config: SearchConfig = parse(get("config")?.as_bytes(), "the recorded config")?;
    config
        .validate()
        .map_err(|e| format!("the recorded config: {e}"))?;
    let rig: RigDescription = parse(get("rig")?.as_bytes(), "the recorded rig")?;
    rig.validate()
        .map_err(|e| format!("the recorded rig: {e}"))?;
    let labels = get("labels")?;
    Ok(RunMeta {
        version: get("version")?,
        config,
        detector: get("detector")?,
        segmenter: get("segmenter")?,
        images: get("images")?,
        rig,
        labels: label_set_named(&labels)
            .ok_or_else(|| format!("unknown label set `{labels}` in the recording"))?,
        scene_toml: m.get("scene").cloned(),
    })
}
