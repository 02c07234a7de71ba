//! The device contracts and the rig's timing model (DESIGN §2, §6).
//!
//! The simulator, real drivers and replay all implement [`Mirror`],
//! [`SearchCamera`] and [`WideCamera`], so nothing above the Acquire and
//! Capture stages knows which source drives the rig. Everything is in gaze
//! degrees and rig time; drivers convert to volts or DAC codes themselves.

use crate::frame::Frame;
use crate::geometry::{FieldOfRegard, Gaze, chebyshev};
use crate::time::{RigDuration, RigTime};
use serde::{Deserialize, Serialize};

/// The ramp-limited galvano-mirror: it moves in steps of `step_deg` (1 % of
/// full range on the paper's rig) every `step_ms`, then settles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MirrorModel {
    pub step_deg: f64,
    pub step_ms: f64,
    /// Extra time after the last step before the mirror is still; 0 on the
    /// paper's rig, whose 0.25 ms step response already includes it.
    pub settle_ms: f64,
    pub limits: FieldOfRegard,
}

impl Default for MirrorModel {
    fn default() -> Self {
        MirrorModel {
            step_deg: 0.4,
            step_ms: 0.25,
            settle_ms: 0.0,
            limits: FieldOfRegard::default(),
        }
    }
}

impl MirrorModel {
    /// Steps a move of Chebyshev distance `d` needs: `max(1, ceil(d / step))`.
    pub fn steps(&self, d: f64) -> u64 {
        // The tolerance keeps exact multiples (40° / 0.4°) from rounding up.
        let steps = (d / self.step_deg - 1e-9).ceil();
        steps.max(1.0) as u64
    }

    /// Time from command to a still mirror:
    /// `step_ms · max(1, ceil(d / step_deg)) + settle_ms`.
    pub fn move_duration(&self, from: Gaze, to: Gaze) -> RigDuration {
        let ramp = RigDuration::from_ms(self.step_ms).0 * self.steps(chebyshev(from, to));
        RigDuration(ramp) + RigDuration::from_ms(self.settle_ms)
    }

    /// Refuses a target outside the limits (never clamps it).
    pub fn check_limits(&self, target: Gaze) -> Result<(), DeviceError> {
        let lim = self.limits;
        if lim.contains(target) {
            return Ok(());
        }
        Err(DeviceError::OutOfLimits {
            target,
            lim_h: lim.h,
            lim_v: lim.v,
        })
    }

    /// Checks the ramp is finite and within the caps of
    /// [`crate::limits`] (a step of at least 10⁻⁴°, so that a move takes a
    /// bounded number of steps), and the limits.
    pub fn validate(&self) -> Result<(), String> {
        use crate::limits::{FIELD_MAX_DEG, MIRROR_MS_MAX};
        let ok = (1e-4..=2.0 * FIELD_MAX_DEG).contains(&self.step_deg)
            && self.step_ms > 0.0
            && self.step_ms <= MIRROR_MS_MAX
            && (0.0..=MIRROR_MS_MAX).contains(&self.settle_ms);
        if !ok {
            return Err(format!(
                "mirror step_deg must be 0.0001 to {}°, step_ms > 0 and settle_ms ≥ 0, both at \
                 most {MIRROR_MS_MAX} ms; found {}, {}, {}",
                2.0 * FIELD_MAX_DEG,
                crate::limits::Shown(self.step_deg),
                crate::limits::Shown(self.step_ms),
                crate::limits::Shown(self.settle_ms)
            ));
        }
        self.limits.validate()
    }
}

/// A camera's timing: frame period and exposure.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraTiming {
    pub fps: f64,
    pub exposure_ms: f64,
}

impl CameraTiming {
    /// The paper's search camera: 437 fps, 0.8 ms exposure.
    pub const SEARCH: CameraTiming = CameraTiming {
        fps: 437.0,
        exposure_ms: 0.8,
    };
    /// The paper's wide camera runs at 150 fps; 2 ms exposure.
    pub const WIDE: CameraTiming = CameraTiming {
        fps: 150.0,
        exposure_ms: 2.0,
    };

    pub fn frame_period(&self) -> RigDuration {
        RigDuration::from_secs_f64(1.0 / self.fps)
    }

    pub fn exposure(&self) -> RigDuration {
        RigDuration::from_ms(self.exposure_ms)
    }

    /// Checks `0 < fps ≤` [`FPS_MAX`](crate::limits::FPS_MAX) and an exposure
    /// of at least a microsecond that fits the frame period.
    pub fn validate(&self) -> Result<(), String> {
        let fps_ok = self.fps > 0.0 && self.fps <= crate::limits::FPS_MAX;
        if !(fps_ok && self.exposure_ms >= 1e-3 && self.exposure_ms * 1e-3 <= 1.0 / self.fps) {
            return Err(format!(
                "camera needs 0 < fps ≤ {} and 1 µs ≤ exposure ≤ frame period, found {} fps, {} ms",
                crate::limits::FPS_MAX,
                crate::limits::Shown(self.fps),
                crate::limits::Shown(self.exposure_ms)
            ));
        }
        Ok(())
    }
}

/// What one gaze costs in rig time when the host keeps up:
/// `max(frame period, move + exposure)` (DESIGN §2).
pub fn gaze_cost(mirror_move: RigDuration, timing: &CameraTiming) -> RigDuration {
    timing.frame_period().max(mirror_move + timing.exposure())
}

/// One commanded mirror move: where from and to, when it started and when the
/// mirror was still. Frames carry it so the gaze of every pixel is known.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MirrorMove {
    pub from: Gaze,
    pub to: Gaze,
    pub start: RigTime,
    pub settled: RigTime,
}

impl MirrorMove {
    /// A mirror that stays where it is.
    pub fn still(at: Gaze, t: RigTime) -> Self {
        MirrorMove {
            from: at,
            to: at,
            start: t,
            settled: t,
        }
    }

    /// Where the mirror points at `t`: a linear ramp from `from` to `to`
    /// between `start` and `settled`.
    pub fn position_at(&self, t: RigTime) -> Gaze {
        if t <= self.start {
            return self.from;
        }
        if t >= self.settled {
            return self.to;
        }
        let s = (t.0 - self.start.0) as f64 / (self.settled.0 - self.start.0) as f64;
        self.from + (self.to - self.from) * s
    }
}

/// Counters every device keeps, so a run can report its rig's health.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeviceHealth {
    pub commands: u64,
    pub frames: u64,
    pub dropped: u64,
    pub timeouts: u64,
    pub faults: u64,
    /// Camera trigger pulses a mirror controller acknowledged.
    #[serde(default)]
    pub triggers: u64,
}

/// Why a device did not do what was asked.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DeviceError {
    #[error(
        "mirror target ({h:.3}°, {v:.3}°) is outside its limits h {lim_h:?}, v {lim_v:?}",
        h = .target.x, v = .target.y
    )]
    OutOfLimits {
        target: Gaze,
        lim_h: [f64; 2],
        lim_v: [f64; 2],
    },
    #[error("mirror fault at rig time {:.6} s: {reason}", .at.as_secs_f64())]
    MirrorFault { at: RigTime, reason: String },
    #[error("{device}: frame {sequence} dropped at rig time {:.6} s", .at.as_secs_f64())]
    FrameDropped {
        device: &'static str,
        sequence: u64,
        at: RigTime,
    },
    #[error("{device}: triggered at {:.6} s, before it is ready at {:.6} s", .at.as_secs_f64(), .ready.as_secs_f64())]
    NotReady {
        device: &'static str,
        at: RigTime,
        ready: RigTime,
    },
    /// A replayed device asked for something its recording does not hold.
    #[error("replay: {reason}")]
    Replay { reason: String },
    #[error("{device}: timed out after {:.3} ms", .waited.as_ms())]
    Timeout {
        device: &'static str,
        waited: RigDuration,
    },
    /// The link to a device is gone (closed, unplugged, unwritable).
    #[error("{device}: {reason}")]
    Disconnected {
        device: &'static str,
        reason: String,
    },
    /// A replayed device that was down at this point of the recording,
    /// with the recorded error.
    #[error("{message}")]
    RecordedDown { message: String },
}

impl DeviceError {
    /// A device that stopped answering: retrying at once will not help,
    /// so the run ends rather than spend its budget on empty gazes.
    pub fn is_down(&self) -> bool {
        matches!(
            self,
            DeviceError::Timeout { .. }
                | DeviceError::Disconnected { .. }
                | DeviceError::RecordedDown { .. }
        )
    }
}

/// A two-axis steering mirror.
pub trait Mirror: Send + Sync {
    fn model(&self) -> &MirrorModel;
    /// Where the mirror points when still.
    fn position(&self) -> Gaze;
    /// Starts a move at rig time `start`; returns it with its settle time.
    /// A target outside the limits is refused, never clamped.
    fn move_to(&mut self, target: Gaze, start: RigTime) -> Result<MirrorMove, DeviceError>;
    fn health(&self) -> DeviceHealth;
    /// Pulses the search camera's trigger line `after_settle` after the
    /// last move is still (a controller wired to a line-triggered camera).
    fn pulse_trigger(&mut self, after_settle: RigDuration) -> Result<(), DeviceError> {
        let _ = after_settle;
        Err(DeviceError::Disconnected {
            device: "mirror",
            reason: "this mirror has no trigger output for a line-triggered search camera".into(),
        })
    }
}

/// Refuses a trigger before the camera is ready.
pub fn check_ready(
    device: &'static str,
    trigger: RigTime,
    ready: RigTime,
) -> Result<(), DeviceError> {
    if trigger < ready {
        return Err(DeviceError::NotReady {
            device,
            at: trigger,
            ready,
        });
    }
    Ok(())
}

/// The high-speed search camera behind the mirror.
pub trait SearchCamera: Send + Sync {
    fn timing(&self) -> CameraTiming;
    fn size(&self) -> (u32, u32);
    /// Earliest rig time the next trigger is accepted (one frame period after
    /// the last one).
    fn ready_at(&self) -> RigTime;
    /// Triggers an exposure at `trigger` while the mirror does `pointing`.
    fn capture(&mut self, trigger: RigTime, pointing: &MirrorMove) -> Result<Frame, DeviceError>;
    fn health(&self) -> DeviceHealth;
    /// Whether the camera exposes on a pulse of its trigger line (sent by
    /// the mirror controller) rather than on the host's command.
    fn line_triggered(&self) -> bool {
        false
    }
}

/// The wide-angle camera that sees the whole field.
pub trait WideCamera: Send + Sync {
    fn timing(&self) -> CameraTiming;
    fn size(&self) -> (u32, u32);
    /// The latest frame whose exposure started at or before `at`.
    fn capture(&mut self, at: RigTime) -> Result<Frame, DeviceError>;
    fn health(&self) -> DeviceHealth;
}

impl<T: SearchCamera + ?Sized> SearchCamera for Box<T> {
    fn timing(&self) -> CameraTiming {
        (**self).timing()
    }
    fn size(&self) -> (u32, u32) {
        (**self).size()
    }
    fn ready_at(&self) -> RigTime {
        (**self).ready_at()
    }
    fn capture(&mut self, trigger: RigTime, pointing: &MirrorMove) -> Result<Frame, DeviceError> {
        (**self).capture(trigger, pointing)
    }
    fn health(&self) -> DeviceHealth {
        (**self).health()
    }
    fn line_triggered(&self) -> bool {
        (**self).line_triggered()
    }
}

impl<T: WideCamera + ?Sized> WideCamera for Box<T> {
    fn timing(&self) -> CameraTiming {
        (**self).timing()
    }
    fn size(&self) -> (u32, u32) {
        (**self).size()
    }
    fn capture(&mut self, at: RigTime) -> Result<Frame, DeviceError> {
        (**self).capture(at)
    }
    fn health(&self) -> DeviceHealth {
        (**self).health()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    #[test]
    fn a_step_sized_move_costs_one_step() {
        let m = MirrorModel::default();
        let d = m.move_duration(DVec2::ZERO, DVec2::new(0.4, -0.1));
        assert_eq!(d, RigDuration(250_000));
    }

    #[test]
    fn a_jump_across_the_field_costs_25_ms() {
        let m = MirrorModel::default();
        let d = m.move_duration(DVec2::new(-20.0, 0.0), DVec2::new(20.0, 5.0));
        assert_eq!(d, RigDuration(25_000_000));
    }

    #[test]
    fn even_a_zero_move_costs_one_step_and_a_bit_more_costs_two() {
        let m = MirrorModel::default();
        assert_eq!(m.steps(0.0), 1);
        assert_eq!(m.steps(0.41), 2);
    }

    #[test]
    fn gaze_cost_is_frame_period_or_move_plus_exposure() {
        let t = CameraTiming::SEARCH;
        // Short move: 0.25 + 0.8 = 1.05 ms < 2.288 ms frame period.
        assert_eq!(gaze_cost(RigDuration(250_000), &t), t.frame_period());
        assert_eq!(t.frame_period(), RigDuration(2_288_330));
        // Long move: 5 ms + 0.8 ms.
        assert_eq!(
            gaze_cost(RigDuration(5_000_000), &t),
            RigDuration(5_800_000)
        );
    }

    #[test]
    fn mirror_ramps_linearly_between_start_and_settle() {
        let mv = MirrorMove {
            from: DVec2::ZERO,
            to: DVec2::new(2.0, -1.0),
            start: RigTime(1000),
            settled: RigTime(3000),
        };
        assert_eq!(mv.position_at(RigTime(0)), DVec2::ZERO);
        assert_eq!(mv.position_at(RigTime(2000)), DVec2::new(1.0, -0.5));
        assert_eq!(mv.position_at(RigTime(9000)), DVec2::new(2.0, -1.0));
    }
}
