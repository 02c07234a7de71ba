//! Replaying a recording (DESIGN §7–§8).
//!
//! Replay is a source: devices that answer from the file stand in for the
//! simulator or the rig. The mirror checks each command against the one
//! recorded and answers with the recorded move; the cameras hand back the
//! recorded frames (re-rendered from the recorded scene where the file kept
//! no pixels). Everything above Acquire — the map, sampling, scheduling,
//! detection, refinement, weights — runs again as it did, so a replay that
//! matches the recording bit for bit shows a change altered nothing.
//!
//! The file is read front to back, so a cut recording replays up to its
//! last complete stage and says where it stops.

use super::read::Records;
use super::record::{
    FrameRecord, MirrorRecord, ParticleRow, Stamped, stage_particles, stage_records, topic,
};
use super::{PROFILE, RUN_METADATA, RigDescription, label_set_named};
use crate::engine::{RecordStep, Rig, ScoringPlugin, StageSchedule, add_rig};
use crate::sim::SceneRenderer;
use crate::timing::HostTimes;
use crate::vision::palette::LabelSet;
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use foxglove::Decode;
use foxglove::messages::RawImage;
use mcap::records::Record;
use saccade_components::search::{Progress, SearchConfig, StageLog, Target};
use saccade_components::{
    CameraTiming, DeviceError, DeviceHealth, Frame, Gaze, Mirror, MirrorModel, MirrorMove,
    RigDuration, RigTime, SearchCamera, WideCamera,
};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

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
    fn complete(&self) -> bool {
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
    commands: Vec<(u32, MirrorRecord)>,
    /// Each command's outcome by trigger time: (stage, particle, frame).
    by_trigger: BTreeMap<u64, (u32, u32, Option<FrameRecord>)>,
    /// Search frames' pixels by exposure start.
    search_pixels: BTreeMap<u64, Vec<u8>>,
    /// Panoramas by exposure start.
    panoramas: BTreeMap<u64, Frame>,
    /// The file ended properly (summary, footer, closing magic).
    pub complete: bool,
    /// Why the read stopped early, where it did.
    pub stopped: Option<String>,
    /// It stopped at a malformed record, not at a cut.
    pub damaged: bool,
}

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
        if !buf.starts_with(mcap::MAGIC) {
            return Err("not an MCAP file: it does not start with the MCAP magic bytes".into());
        }
        let reader = Records::new(buf, false);
        let mut profile = String::new();
        let mut meta: Option<BTreeMap<String, String>> = None;
        let mut topics: BTreeMap<u16, String> = BTreeMap::new();
        let mut stages: BTreeMap<u32, RecordedStage> = BTreeMap::new();
        let mut commands = Vec::new();
        let mut frame_heads: BTreeMap<u64, FrameRecord> = BTreeMap::new();
        let mut wide_pixels: BTreeMap<u64, Vec<u8>> = BTreeMap::new();
        let mut search_pixels = BTreeMap::new();
        let (mut stopped, mut footer) = (None, false);
        for record in reader {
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
                Record::Footer(_) => footer = true,
                Record::Message { header, data } => {
                    let Some(t) = topics.get(&header.channel_id) else {
                        continue;
                    };
                    let at = header.log_time;
                    let decision = |s: &mut BTreeMap<u32, RecordedStage>| -> Result<(), String> {
                        let stage = parse::<StageOf>(&data, t)?.stage;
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
        let mut panoramas = BTreeMap::new();
        let wide = (run.rig.wide.width, run.rig.wide.height);
        for (at, head) in frame_heads {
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
            complete: stopped.is_none() && footer && buf.ends_with(mcap::MAGIC),
            damaged: stopped.as_ref().is_some_and(super::read::Stop::is_damage),
            stopped: stopped.map(|s| s.message().to_owned()),
        })
    }

    /// How many stages, from 0 without a gap, hold all their decisions.
    pub fn complete_stages(&self) -> u32 {
        (0..)
            .take_while(|s| self.stages.get(s).is_some_and(RecordedStage::complete))
            .count() as u32
    }

    /// The scene the run looked at, where the file holds one, checked
    /// with the recorded rig as a scene file is checked with a rig file.
    pub fn scene(&self) -> Result<Option<saccade_components::Scene>, String> {
        let Some(text) = self.run.scene_toml.as_deref() else {
            return Ok(None);
        };
        let scene = crate::scene_file::parse_scene(text)
            .map_err(|e| format!("its recorded scene does not load: {e}"))?;
        let rig = &self.run.rig;
        crate::sim::check_world(&scene.field, &rig.wide, &rig.optics)
            .map_err(|e| format!("its recorded scene and rig: {e}"))?;
        Ok(Some(scene))
    }
}

/// The bytes of an rgb8 frame of `head`'s size; none for an empty or
/// impossible size.
fn rgb8_len(head: &FrameRecord) -> Option<usize> {
    let (w, h) = (head.width as usize, head.height as usize);
    (w > 0 && h > 0)
        .then(|| w.checked_mul(h)?.checked_mul(3))
        .flatten()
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

// ----- Devices -------------------------------------------------------------

/// What the replayed devices share: the file, the scene (if any) and why
/// the replay cannot go on, once it cannot.
pub struct ReplayState {
    pub recording: Arc<Recording>,
    pub scene: Option<Arc<saccade_components::Scene>>,
    /// Painted from the scene the first time a frame must be rendered.
    renderer: std::sync::OnceLock<SceneRenderer>,
    stop: Mutex<Option<Halt>>,
}

/// Why the replayed devices could not answer.
#[derive(Clone, Debug, PartialEq)]
enum Halt {
    /// The recording lacks what was asked for (pixels, a panorama, more
    /// commands): nothing after this point can be compared.
    Missing(String),
    /// The replay asked for something other than what was recorded: a
    /// decision before it differs.
    Mismatch(String),
}

impl ReplayState {
    pub fn new(
        recording: Arc<Recording>,
        scene: Option<Arc<saccade_components::Scene>>,
    ) -> Arc<Self> {
        Arc::new(ReplayState {
            recording,
            scene,
            renderer: std::sync::OnceLock::new(),
            stop: Mutex::new(None),
        })
    }

    /// The renderer of the recorded scene, if there is one.
    fn renderer(&self) -> Option<&SceneRenderer> {
        let scene = self.scene.as_ref()?;
        let rig = &self.recording.run.rig;
        Some(
            self.renderer.get_or_init(|| {
                SceneRenderer::new((**scene).clone(), rig.wide.clone(), rig.optics)
            }),
        )
    }

    /// Records the first reason the replay cannot go on; the error the
    /// device returns.
    fn halt(&self, why: Halt) -> DeviceError {
        let reason = match &why {
            Halt::Missing(r) | Halt::Mismatch(r) => r.clone(),
        };
        let mut slot = self.stop.lock().expect("replay lock");
        if slot.is_none() {
            *slot = Some(why);
        }
        DeviceError::Replay { reason }
    }

    fn stopped(&self) -> Option<Halt> {
        self.stop.lock().expect("replay lock").clone()
    }
}

fn fmt_gaze(g: [f64; 2]) -> String {
    format!("({}, {})", g[0], g[1])
}

/// The mirror as recorded: each command must be the one recorded.
pub struct ReplayMirror {
    state: Arc<ReplayState>,
    model: MirrorModel,
    next: usize,
    position: Gaze,
    health: DeviceHealth,
}

impl Mirror for ReplayMirror {
    fn model(&self) -> &MirrorModel {
        &self.model
    }

    fn position(&self) -> Gaze {
        self.position
    }

    fn move_to(&mut self, target: Gaze, start: RigTime) -> Result<MirrorMove, DeviceError> {
        self.health.commands += 1;
        let commands = &self.state.recording.commands;
        let Some((stage, rec)) = commands.get(self.next) else {
            return Err(self.state.halt(Halt::Missing(format!(
                "the recording holds {} mirror commands and the replay gave one more, to {} at rig time {} ns",
                commands.len(),
                fmt_gaze(target.to_array()),
                start.0
            ))));
        };
        self.next += 1;
        if rec.gaze != target.to_array() {
            return Err(self.state.halt(Halt::Mismatch(format!(
                "stage {stage}, mirror command {} (particle {}): the replay commanded {} where the recording has {}",
                rec.order,
                rec.index,
                fmt_gaze(target.to_array()),
                fmt_gaze(rec.gaze)
            ))));
        }
        if let Some(message) = &rec.down {
            return Err(DeviceError::RecordedDown {
                message: message.clone(),
            });
        }
        let Some(moved) = rec.moved else {
            self.health.faults += 1;
            return Err(DeviceError::MirrorFault {
                at: start,
                reason: "the recorded mirror refused this command".into(),
            });
        };
        if moved.start_ns != start.0 {
            return Err(self.state.halt(Halt::Mismatch(format!(
                "stage {stage}, mirror command {} (particle {}): the replay started the move at rig time {} ns where the recording has {} ns",
                rec.order, rec.index, start.0, moved.start_ns
            ))));
        }
        let to = moved.to.map_or(target, Gaze::from);
        self.position = to;
        Ok(MirrorMove {
            from: moved.from.into(),
            to,
            start,
            settled: RigTime(moved.settled_ns),
        })
    }

    fn health(&self) -> DeviceHealth {
        self.health
    }
}

/// The search camera as recorded: the frame of each trigger, from the file
/// or rendered from the recorded scene.
pub struct ReplayCamera {
    state: Arc<ReplayState>,
    timing: CameraTiming,
    size: (u32, u32),
    last_trigger: Option<RigTime>,
    health: DeviceHealth,
}

impl SearchCamera for ReplayCamera {
    fn timing(&self) -> CameraTiming {
        self.timing
    }

    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn ready_at(&self) -> RigTime {
        self.last_trigger
            .map_or(RigTime::ZERO, |t| t + self.timing.frame_period())
    }

    fn capture(&mut self, trigger: RigTime, pointing: &MirrorMove) -> Result<Frame, DeviceError> {
        saccade_components::devices::check_ready("search camera", trigger, self.ready_at())?;
        self.last_trigger = Some(trigger);
        let rec = &self.state.recording;
        let Some(&(stage, index, head)) = rec.by_trigger.get(&trigger.0) else {
            return Err(self.state.halt(Halt::Mismatch(format!(
                "the replay triggered the search camera at rig time {} ns, when the recording has no trigger",
                trigger.0
            ))));
        };
        let Some(head) = head else {
            self.health.dropped += 1;
            return Err(DeviceError::FrameDropped {
                device: "search camera",
                sequence: 0,
                at: trigger,
            });
        };
        self.health.frames += 1;
        if (head.width, head.height) != self.size {
            return Err(self.state.halt(Halt::Missing(format!(
                "stage {stage}, particle {index}: the recorded frame is {}×{}, and the recorded \
                 rig's search camera {}×{}",
                head.width, head.height, self.size.0, self.size.1
            ))));
        }
        if let Some(rgb) = rec.search_pixels.get(&head.exposure_start_ns) {
            if Some(rgb.len()) != rgb8_len(&head) {
                return Err(self.state.halt(Halt::Missing(format!(
                    "stage {stage}, particle {index}: the recorded frame has {} bytes of pixels, \
                     and its header says {}×{} rgb8",
                    rgb.len(),
                    head.width,
                    head.height
                ))));
            }
            return Ok(head.with_pixels(rgb.clone()));
        }
        match self.state.renderer() {
            Some(r) => {
                // At the recorded exposure start: a real camera's frame may
                // have started after its trigger.
                let mut frame = r.render_search(
                    pointing,
                    RigTime(head.exposure_start_ns),
                    RigDuration(head.exposure_ns),
                    head.sequence,
                );
                frame.device_time_ns = head.device_time_ns;
                Ok(frame)
            }
            None => Err(self.state.halt(Halt::Missing(format!(
                "stage {stage}, particle {index}: the recording keeps no pixels for this frame \
                 (recorded with --record-images {}) and there is no scene to render it from",
                rec.run.images
            )))),
        }
    }

    fn health(&self) -> DeviceHealth {
        self.health
    }
}

/// The wide camera as recorded: the latest panorama at or before the
/// request, within one frame period.
pub struct ReplayWide {
    state: Arc<ReplayState>,
    timing: CameraTiming,
    size: (u32, u32),
    health: DeviceHealth,
}

impl WideCamera for ReplayWide {
    fn timing(&self) -> CameraTiming {
        self.timing
    }

    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn capture(&mut self, at: RigTime) -> Result<Frame, DeviceError> {
        let period = self.timing.frame_period().0.max(1);
        let recorded = self.state.recording.panoramas.range(..=at.0).next_back();
        if let Some((&start, frame)) = recorded
            && at.0 - start < period
        {
            self.health.frames += 1;
            return Ok(frame.clone());
        }
        match self.state.renderer() {
            Some(r) => {
                self.health.frames += 1;
                let sequence = at.0 / period;
                Ok(r.render_wide(
                    RigTime(sequence * period),
                    self.timing.exposure(),
                    sequence,
                ))
            }
            None => Err(self.state.halt(Halt::Missing(format!(
                "the recording holds no panorama for rig time {} ns and there is no scene to render one",
                at.0
            )))),
        }
    }

    fn health(&self) -> DeviceHealth {
        self.health
    }
}

// ----- The source plugin and the check -----------------------------------

/// Feeds Capture and Acquire from a recording; checks every stage.
pub struct ReplaySourcePlugin {
    pub state: Arc<ReplayState>,
    pub times: Arc<HostTimes>,
    pub verify: bool,
    /// Stop after this stage.
    pub until: Option<u32>,
}

/// How the replay went, filled in by the Check step.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct ReplayOutcome {
    /// The first decision that differs from the recording (with --verify).
    pub difference: Option<String>,
    /// Why the replay could not go on (it asked the recording for
    /// something it does not hold), where it could not.
    pub diverged: Option<String>,
    /// Where the recording ended before the run did (a cut file).
    pub ended: Option<String>,
    /// Stages checked against the recording.
    pub verified_stages: u32,
}

#[derive(Resource)]
struct Replaying {
    state: Arc<ReplayState>,
    verify: bool,
    until: Option<u32>,
}

impl Plugin for ReplaySourcePlugin {
    fn build(&self, app: &mut App) {
        let rig = &self.state.recording.run.rig;
        let state = &self.state;
        let mirror = ReplayMirror {
            state: state.clone(),
            model: rig.mirror.clone(),
            next: 0,
            position: Gaze::ZERO,
            health: DeviceHealth::default(),
        };
        let camera = ReplayCamera {
            state: state.clone(),
            timing: rig.search_timing,
            size: (rig.optics.width, rig.optics.height),
            last_trigger: None,
            health: DeviceHealth::default(),
        };
        let wide = ReplayWide {
            state: state.clone(),
            timing: rig.wide_timing,
            size: (rig.wide.width, rig.wide.height),
            health: DeviceHealth::default(),
        };
        app.insert_resource(Rig::timed(Box::new(mirror), camera, wide, &self.times));
        add_rig(app, rig);
        if let Some(scene) = &state.scene {
            app.add_plugins(ScoringPlugin {
                scene: scene.clone(),
                times: self.times.clone(),
            });
        }
        app.insert_resource(Replaying {
            state: state.clone(),
            verify: self.verify,
            until: self.until,
        });
        app.init_resource::<ReplayOutcome>();
        app.add_systems(StageSchedule, check_stage.in_set(RecordStep::Check));
    }
}

/// Compares the stage with the recording (with --verify) and ends the
/// replay where the recording, or the replay's agreement with it, ends.
fn check_stage(
    replay: Res<Replaying>,
    log: Res<StageLog>,
    particles: Query<ParticleRow>,
    targets: Query<&Target>,
    mut progress: ResMut<Progress>,
    mut outcome: ResMut<ReplayOutcome>,
) {
    let Some(row) = log.rows.last() else {
        return;
    };
    let stage = row.stage;
    let rec = &replay.state.recording;
    let recorded = rec.stages.get(&stage).filter(|s| s.complete());
    let halted = replay.state.stopped();
    if let Some(Halt::Missing(reason)) = halted {
        // What follows from the missing data is not a difference.
        outcome.diverged = Some(reason);
        progress.done = true;
        return;
    }
    let Some(recorded) = recorded else {
        outcome.ended = Some(format!(
            "the recording holds no complete stage {stage}{}",
            cut_note(rec)
        ));
        progress.done = true;
        return;
    };
    if replay.verify {
        let ps = stage_particles(stage, &particles);
        let mut ts: Vec<&Target> = targets.iter().collect();
        ts.sort_by_key(|t| t.id);
        if let Some(d) = compare_stage(stage, recorded, &stage_records(stage, &ps, &ts), row) {
            outcome.difference = Some(d);
            progress.done = true;
            return;
        }
        if halted.is_none() {
            outcome.verified_stages += 1;
        }
    }
    if let Some(Halt::Mismatch(reason)) = halted {
        outcome.diverged = Some(reason);
        progress.done = true;
        return;
    }
    let next_recorded = rec.stages.get(&(stage + 1)).is_some_and(|s| s.complete());
    if progress.done && next_recorded && replay.verify {
        outcome.difference = Some(format!(
            "stage {stage}: the replay's run ended here; the recording goes on to stage {}",
            rec.complete_stages().saturating_sub(1)
        ));
    } else if !progress.done && !next_recorded {
        outcome.ended = Some(format!(
            "the recording ends after stage {stage}{}",
            cut_note(rec)
        ));
        progress.done = true;
    } else if replay.until == Some(stage) {
        progress.done = true;
    }
}

fn cut_note(rec: &Recording) -> String {
    rec.stopped
        .as_ref()
        .map_or(String::new(), |e| format!(" (the file is cut: {e})"))
}

/// The first difference between a stage's recorded and replayed records.
fn compare_stage(
    stage: u32,
    recorded: &RecordedStage,
    replayed: &super::record::StageRecords,
    row: &saccade_components::search::StageRow,
) -> Option<String> {
    let channels: [(&str, &Option<Vec<u8>>, Value); 5] = [
        (
            topic::PARTICLES,
            &recorded.particles,
            to_value(&replayed.particles),
        ),
        (topic::MIRROR, &recorded.mirror, to_value(&replayed.mirror)),
        (
            topic::DETECTIONS,
            &recorded.detections,
            to_value(&replayed.detections),
        ),
        (
            topic::TARGETS,
            &recorded.targets,
            to_value(&replayed.targets),
        ),
        (topic::STAGE, &recorded.stage, to_value(row)),
    ];
    for (channel, bytes, mut mine) in channels {
        let mut theirs: Value = match serde_json::from_slice(bytes.as_deref().unwrap_or(b"null")) {
            Ok(v) => v,
            Err(e) => {
                return Some(format!(
                    "stage {stage}, {channel}: the record does not parse: {e}"
                ));
            }
        };
        if channel == topic::STAGE {
            // Recall is a score against ground truth, not a decision.
            for v in [&mut theirs, &mut mine] {
                if let Some(o) = v.as_object_mut() {
                    o.remove("recall");
                }
            }
        }
        if let Some((path, a, b)) = first_difference(&theirs, &mine, String::new()) {
            let item = describe_item(channel, &theirs, &path);
            return Some(format!(
                "stage {stage}, {channel}{item}, field `{path}`: recorded {a}, replayed {b}"
            ));
        }
    }
    None
}

fn to_value(v: &impl Serialize) -> Value {
    serde_json::to_value(v).expect("records serialise")
}

/// Names the item a path points into: the particle, command, detection or
/// target by its own index or id.
fn describe_item(channel: &str, recorded: &Value, path: &str) -> String {
    let Some(rest) = path.strip_prefix("items[") else {
        return String::new();
    };
    let Some(i) = rest.split(']').next().and_then(|n| n.parse::<usize>().ok()) else {
        return String::new();
    };
    let item = &recorded["items"][i];
    let index = &item["index"];
    match channel {
        topic::PARTICLES => format!(" particle {index}"),
        topic::MIRROR => format!(" command {} (particle {index})", item["order"]),
        topic::DETECTIONS => format!(" detection {i} (particle {index})"),
        topic::TARGETS => format!(" target {}", item["id"]),
        _ => String::new(),
    }
}

/// The first place two JSON values differ: its path and both values.
fn first_difference(a: &Value, b: &Value, path: String) -> Option<(String, String, String)> {
    let join = |key: &str| {
        if path.is_empty() {
            key.to_string()
        } else {
            format!("{path}.{key}")
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                match y.get(k) {
                    Some(vb) => {
                        if let Some(d) = first_difference(va, vb, join(k)) {
                            return Some(d);
                        }
                    }
                    None => return Some((join(k), va.to_string(), "nothing".into())),
                }
            }
            y.iter()
                .find(|(k, _)| !x.contains_key(*k))
                .map(|(k, vb)| (join(k), "nothing".into(), vb.to_string()))
        }
        (Value::Array(x), Value::Array(y)) => {
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                if let Some(d) = first_difference(va, vb, format!("{path}[{i}]")) {
                    return Some(d);
                }
            }
            (x.len() != y.len()).then(|| {
                (
                    path.clone(),
                    format!("{} entries", x.len()),
                    format!("{} entries", y.len()),
                )
            })
        }
        _ => (a != b).then(|| (path, a.to_string(), b.to_string())),
    }
}

// ----- Running a replay --------------------------------------------------

/// How to replay.
#[derive(Clone, Default)]
pub struct ReplayOptions {
    pub verify: bool,
    pub until: Option<u32>,
    /// Ignore the recorded scene: no scoring, no re-rendering.
    pub without_scene: bool,
    /// Where ONNX Runtime is, for a run recorded with an ONNX model.
    pub onnxruntime: Option<std::path::PathBuf>,
    /// The models the recorded run may name.
    pub registry: crate::registry::ModelRegistry,
    /// `--detector`, `--segmenter`: models named on the command line, used
    /// instead of the recorded ones (a replay loads no file the recording
    /// names; see [`replayed_model`]).
    pub detector: Option<String>,
    pub segmenter: Option<String>,
}

/// The model spec a replay builds: the one the user named, else the
/// recorded one when it names no file. A recording is input like any
/// other: a spec in it that names a file (`onnx:model=PATH`), or a
/// plugin's spec with arguments (which may), is not loaded; the replay
/// stops and says which flag names the model on this machine.
pub fn replayed_model(recorded: &str, named: Option<&str>, flag: &str) -> Result<String, String> {
    if let Some(spec) = named {
        return Ok(spec.to_owned());
    }
    let (name, args) = recorded.split_once(':').unwrap_or((recorded, ""));
    let built_in = matches!(name, "builtin" | "onnx" | "learned");
    let names_a_file = args
        .split(',')
        .any(|a| a.split_once('=').is_some_and(|(k, _)| k == "model"));
    if (built_in && !names_a_file) || args.is_empty() {
        return Ok(recorded.to_owned());
    }
    let why = if built_in {
        "names a model file"
    } else {
        "is a plugin's with arguments, which may name files"
    };
    Err(format!(
        "the recorded run's {flag} `{recorded}` {why}, and a replay loads only the files its \
         command line names: pass --{flag} with the same spec and the model's path on this \
         machine (e.g. --{flag} {recorded})"
    ))
}

/// What a replay did.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayReport {
    pub method: String,
    pub detector: String,
    pub seed: u64,
    pub recorded_version: String,
    /// Stages the recording holds complete, and stages replayed.
    pub recorded_stages: u32,
    pub stages: u32,
    pub gazes: u32,
    pub targets_output: usize,
    /// Recall after the last stage, where the recording holds the scene.
    pub recall: Option<f64>,
    pub rig_time_s: f64,
    pub compute_time_s: f64,
    /// Rig time covered over compute time.
    pub speedup: f64,
    pub verified: bool,
    pub verified_stages: u32,
    pub difference: Option<String>,
    pub diverged: Option<String>,
    pub ended: Option<String>,
    /// The file ended properly.
    pub complete: bool,
}

/// Replays `recording`, calling `on_stage` after each stage.
pub fn replay(
    recording: Arc<Recording>,
    options: &ReplayOptions,
    mut on_stage: impl FnMut(&saccade_components::search::StageRow),
) -> Result<(ReplayReport, crate::engine::Search), String> {
    let run = recording.run.clone();
    if recording.complete_stages() == 0 {
        return Err(format!(
            "it holds no complete stage to replay{}",
            cut_note(&recording)
        ));
    }
    let scene = if options.without_scene {
        None
    } else {
        recording.scene()?.map(Arc::new)
    };
    let start = std::time::Instant::now();
    let state = ReplayState::new(recording.clone(), scene);
    let models = crate::engine::Models {
        config: run.config.clone(),
        detector: replayed_model(&run.detector, options.detector.as_deref(), "detector")?,
        segmenter: replayed_model(&run.segmenter, options.segmenter.as_deref(), "segmenter")?,
        labels: run.labels,
        registry: options.registry.clone(),
        recorder: None,
        onnxruntime: options.onnxruntime.clone(),
    };
    let mut search = crate::engine::build_with(models, |app, times| {
        app.add_plugins(ReplaySourcePlugin {
            state,
            times: times.clone(),
            verify: options.verify,
            until: options.until,
        });
    })?;
    crate::engine::drive(&mut search, None, &mut on_stage);
    let compute = start.elapsed().as_secs_f64();
    let world = search.app.world();
    let outcome = world.resource::<ReplayOutcome>().clone();
    let progress = world.resource::<Progress>().clone();
    let log = world.resource::<StageLog>();
    let rig_time_s = world
        .resource::<saccade_components::RigClock>()
        .now()
        .as_secs_f64();
    let report = ReplayReport {
        method: run.config.method.name().into(),
        detector: run.detector,
        seed: run.config.seed,
        recorded_version: run.version,
        recorded_stages: recording.complete_stages(),
        stages: log.rows.len() as u32,
        gazes: progress.gazes_used,
        targets_output: 0,
        recall: log.rows.last().and_then(|r| r.recall),
        rig_time_s,
        compute_time_s: compute,
        speedup: rig_time_s / compute.max(1e-12),
        verified: options.verify && outcome.difference.is_none() && outcome.diverged.is_none(),
        verified_stages: outcome.verified_stages,
        difference: outcome.difference,
        diverged: outcome.diverged,
        ended: outcome.ended,
        complete: recording.complete,
    };
    let targets = search.targets().len();
    Ok((
        ReplayReport {
            targets_output: targets,
            ..report
        },
        search,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_first_difference_is_found_with_its_path() {
        let a =
            json!({"stage": 1, "items": [{"index": 4, "score": 0.5}, {"index": 7, "score": 0.25}]});
        let mut b = a.clone();
        b["items"][1]["score"] = json!(0.25000000000000006);
        let (path, x, y) = first_difference(&a, &b, String::new()).unwrap();
        assert_eq!(path, "items[1].score");
        assert_eq!((x.as_str(), y.as_str()), ("0.25", "0.25000000000000006"));
        assert_eq!(describe_item(topic::PARTICLES, &a, &path), " particle 7");
        assert!(first_difference(&a, &a.clone(), String::new()).is_none());
        b["items"].as_array_mut().unwrap().pop();
        let (path, x, y) = first_difference(&a, &b, String::new()).unwrap();
        assert_eq!(
            (path.as_str(), x.as_str(), y.as_str()),
            ("items", "2 entries", "1 entries")
        );
    }

    #[test]
    fn a_float_survives_the_text_round_trip_exactly() {
        for x in [
            0.1f64,
            1.0 / 3.0,
            2.2250738585072014e-308,
            1e300 / 7.0,
            0.8123456789012345,
        ] {
            let v: Value = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
            assert_eq!(v.as_f64().unwrap().to_bits(), x.to_bits());
        }
    }
}
