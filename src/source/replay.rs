//! The replay source: devices that answer from a recording stand in for
//! the simulator or the rig (DESIGN §7). The mirror checks each command
//! against the one recorded and answers with the recorded move; the
//! cameras hand back the recorded frames (re-rendered from the recorded
//! scene where the file kept no pixels). Everything above Acquire runs
//! again as it did; with `--verify` the Check step compares every stage
//! with the recording, bit for bit. A replay from recorded detections
//! (`--from detect`, [`super::recorded`]) asks the cameras for no pixels.

use super::rig::{RigDevices, RigPlugin};
use crate::recording::load::RecordedStage;
use crate::recording::load::{Recording, rgb8_len};
use crate::recording::records::{ParticleRow, stage_particles, stage_records};
use crate::recording::verify::{DECISIONS, compare_channels, compare_stage};
use crate::schedule::{RecordStep, StageSchedule};
use crate::sim::SceneRenderer;
use crate::timing::HostTimes;
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use saccade_components::search::{Device, Progress, StageLog, Target};
use saccade_components::{
    CameraTiming, DeviceError, DeviceHealth, Frame, Gaze, Mirror, MirrorModel, MirrorMove,
    RigDuration, RigTime, SearchCamera, WideCamera,
};
use std::sync::{Arc, Mutex};

/// What the replayed devices share: the file, the scene (if any) and why
/// the replay cannot go on, once it cannot.
pub struct ReplayState {
    pub recording: Arc<Recording>,
    pub scene: Option<Arc<saccade_components::Scene>>,
    /// The first stage whose frames need their pixels (a detector runs on
    /// them): 0 from the frames, the start of a replay `--start STAGE`, and
    /// never (`u32::MAX`) from the recorded detections. Before it the
    /// cameras hand out frames without pixels (their headers are what the
    /// search reads) and render nothing.
    pub pixels_from: u32,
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
        pixels_from: u32,
    ) -> Arc<Self> {
        Arc::new(ReplayState {
            recording,
            scene,
            pixels_from,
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
    /// When it is ready before its first trigger (a segment's camera, as
    /// its keyframe says).
    ready: RigTime,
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
            .map_or(self.ready, |t| t + self.timing.frame_period())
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
        if stage < self.state.pixels_from {
            return Ok(head.with_pixels(Vec::new()));
        }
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
            let stage = super::recorded::stage_at(&self.state.recording, start);
            if stage < self.state.pixels_from && !frame.rgb.is_empty() {
                // Its header is what Map and the search read.
                return Ok(saccade_components::Frame {
                    rgb: Vec::new(),
                    ..*frame
                });
            }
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

/// Feeds Capture and Acquire from a recording; checks every stage.
pub struct ReplaySourcePlugin {
    pub state: Arc<ReplayState>,
    pub times: Arc<HostTimes>,
    pub verify: bool,
    /// What `verify` compares.
    pub compare: Compare,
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
    /// With [`Compare::Decisions`]: the first decision that differs.
    pub difference_after_drift: Option<String>,
}

#[derive(Resource)]
struct Replaying {
    state: Arc<ReplayState>,
    verify: bool,
    compare: Compare,
    until: Option<u32>,
}

impl Plugin for ReplaySourcePlugin {
    fn build(&self, app: &mut App) {
        let rig = &self.state.recording.run.rig;
        let state = &self.state;
        // A segment's devices start where the run's were before its first
        // stage.
        let keyframe = state
            .recording
            .segment
            .as_ref()
            .and_then(|s| s.keyframe.as_deref());
        let kept = |d: Device| keyframe.and_then(|k| k.device(d));
        let health = |d: Device| kept(d).map(|s| s.health).unwrap_or_default();
        let mirror = ReplayMirror {
            state: state.clone(),
            model: rig.mirror.clone(),
            next: 0,
            position: kept(Device::Mirror)
                .and_then(|s| s.position)
                .unwrap_or(Gaze::ZERO),
            health: health(Device::Mirror),
        };
        let camera = ReplayCamera {
            state: state.clone(),
            timing: rig.search_timing,
            size: (rig.optics.width, rig.optics.height),
            last_trigger: None,
            ready: keyframe.map_or(RigTime::ZERO, |k| k.camera_ready),
            health: health(Device::SearchCamera),
        };
        let wide = ReplayWide {
            state: state.clone(),
            timing: rig.wide_timing,
            size: (rig.wide.width, rig.wide.height),
            health: health(Device::WideCamera),
        };
        app.add_plugins(RigPlugin {
            devices: Mutex::new(Some(RigDevices {
                mirror: Box::new(mirror),
                camera: Box::new(camera),
                wide: Box::new(wide),
            })),
            description: rig.clone(),
            truth: state.scene.clone(),
            times: self.times.clone(),
        });
        app.insert_resource(Replaying {
            state: state.clone(),
            verify: self.verify,
            compare: self.compare,
            until: self.until,
        });
        app.init_resource::<ReplayOutcome>();
        app.add_systems(StageSchedule, check_stage.in_set(RecordStep::Check));
    }
}

/// What a stage's check reads of the world.
#[derive(bevy_ecs::system::SystemParam)]
struct StageWorld<'w, 's> {
    log: Res<'w, StageLog>,
    particles: Query<'w, 's, ParticleRow<'static>>,
    targets: Query<'w, 's, &'static Target>,
}

/// How a replay compares its stages with the recording (with --verify).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compare {
    /// Every channel, bit for bit: the search's decisions and the
    /// detections it was given.
    All,
    /// The search's decisions only: a replay that gives the search its own
    /// models' outputs, which have drifted, to find the first decision
    /// that changed because of them.
    Decisions,
}

/// The first difference of a stage's records from the recorded ones, on
/// the channels `compare` names.
fn judge(
    compare: Compare,
    stage: u32,
    recorded: &RecordedStage,
    world: &StageWorld,
) -> Option<String> {
    let row = world.log.rows.last().expect("a stage was logged");
    let ps = stage_particles(stage, &world.particles);
    let mut ts: Vec<&Target> = world.targets.iter().collect();
    ts.sort_by_key(|t| t.id);
    let records = stage_records(stage, &ps, &ts);
    match compare {
        Compare::All => compare_stage(stage, recorded, &records, row),
        Compare::Decisions => compare_channels(stage, recorded, &records, row, &DECISIONS),
    }
}

/// Compares the stage with the recording (with --verify) and ends the
/// replay where the recording, or the replay's agreement with it, ends.
fn check_stage(
    replay: Res<Replaying>,
    world: StageWorld,
    mut progress: ResMut<Progress>,
    mut outcome: ResMut<ReplayOutcome>,
) {
    let log = &world.log;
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
            rec.cut_note()
        ));
        progress.done = true;
        return;
    };
    if replay.verify {
        if let Some(d) = judge(replay.compare, stage, recorded, &world) {
            match replay.compare {
                Compare::All => outcome.difference = Some(d),
                Compare::Decisions => outcome.difference_after_drift = Some(d),
            }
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
            (rec.first_stage() + rec.complete_stages()).saturating_sub(1)
        ));
    } else if !progress.done && !next_recorded {
        outcome.ended = Some(format!(
            "the recording ends after stage {stage}{}",
            rec.cut_note()
        ));
        progress.done = true;
    } else if replay.until == Some(stage) {
        progress.done = true;
    }
}
