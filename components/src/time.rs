//! Rig time: the virtual clock every action advances (DESIGN §2, §7).
//!
//! Rig time is kept in integer nanoseconds so that sums of move, exposure and
//! frame times are exact and a replay reproduces them bit for bit. Nothing in
//! saccade reads the wall clock to decide anything.

use bevy_ecs::resource::Resource;
use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign, Sub};

/// An instant on the rig clock, in nanoseconds since the run started.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct RigTime(pub u64);

/// A span of rig time in nanoseconds.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct RigDuration(pub u64);

impl RigTime {
    pub const ZERO: RigTime = RigTime(0);

    pub fn from_secs_f64(secs: f64) -> Self {
        RigTime((secs.max(0.0) * 1e9).round() as u64)
    }

    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// Time elapsed since `earlier`, zero if `earlier` is later.
    pub fn since(self, earlier: RigTime) -> RigDuration {
        RigDuration(self.0.saturating_sub(earlier.0))
    }
}

impl RigDuration {
    pub const ZERO: RigDuration = RigDuration(0);

    pub fn from_ms(ms: f64) -> Self {
        RigDuration((ms.max(0.0) * 1e6).round() as u64)
    }

    pub fn from_secs_f64(secs: f64) -> Self {
        RigDuration((secs.max(0.0) * 1e9).round() as u64)
    }

    pub fn as_ms(self) -> f64 {
        self.0 as f64 * 1e-6
    }

    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }
}

impl Add<RigDuration> for RigTime {
    type Output = RigTime;
    fn add(self, d: RigDuration) -> RigTime {
        RigTime(self.0 + d.0)
    }
}

impl AddAssign<RigDuration> for RigTime {
    fn add_assign(&mut self, d: RigDuration) {
        self.0 += d.0;
    }
}

impl Add for RigDuration {
    type Output = RigDuration;
    fn add(self, d: RigDuration) -> RigDuration {
        RigDuration(self.0 + d.0)
    }
}

impl Sub for RigTime {
    type Output = RigDuration;
    fn sub(self, earlier: RigTime) -> RigDuration {
        self.since(earlier)
    }
}

/// The rig clock of a run. Only sources (simulator, devices, replay) move it,
/// and only forwards.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RigClock {
    now: RigTime,
}

impl RigClock {
    pub fn now(&self) -> RigTime {
        self.now
    }

    /// Moves the clock to `t` if that is later than now; never backwards.
    pub fn advance_to(&mut self, t: RigTime) {
        self.now = self.now.max(t);
    }

    pub fn advance_by(&mut self, d: RigDuration) {
        self.now += d;
    }
}

/// Maps a camera's own timestamps onto the rig clock.
///
/// A real camera stamps each frame with its clock (ns since it powered up).
/// An exposure cannot start before its trigger, and the frame whose stamp
/// lies closest after its trigger shows the two clocks' offset best (the
/// minimum-delay rule of one-way clock synchronisation); so the offset is
/// the largest `trigger − stamp` seen, and a frame's rig time is its stamp
/// plus that offset: never before its trigger, later when the frame
/// really was late (host or camera delay the timing model does not know).
/// Drift between the clocks shows as a slowly growing offset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CameraClock {
    /// `rig ns − camera ns`, once a frame has been seen.
    offset: Option<i128>,
    last_stamp: u64,
}

impl CameraClock {
    /// The rig time of a frame triggered at `trigger` and stamped `stamp_ns`
    /// by the camera. A stamp of 0 (a camera without a clock) or one that
    /// runs backwards (the camera restarted) maps to the trigger and starts
    /// the mapping afresh.
    pub fn map(&mut self, trigger: RigTime, stamp_ns: u64) -> RigTime {
        if stamp_ns == 0 || stamp_ns < self.last_stamp {
            *self = CameraClock::default();
            return trigger;
        }
        self.last_stamp = stamp_ns;
        let seen = trigger.0 as i128 - stamp_ns as i128;
        let offset = self.offset.map_or(seen, |o| o.max(seen));
        self.offset = Some(offset);
        RigTime((stamp_ns as i128 + offset).max(trigger.0 as i128) as u64)
    }

    /// The clocks' offset, `rig ns − camera ns`, once a frame was seen.
    pub fn offset_ns(&self) -> Option<i128> {
        self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_never_runs_backwards() {
        let mut clock = RigClock::default();
        clock.advance_to(RigTime(500));
        clock.advance_to(RigTime(200));
        assert_eq!(clock.now(), RigTime(500));
        clock.advance_by(RigDuration(5));
        assert_eq!(clock.now(), RigTime(505));
    }

    #[test]
    fn millisecond_conversion_is_exact_for_rig_constants() {
        assert_eq!(RigDuration::from_ms(0.25).0, 250_000);
        assert_eq!(RigDuration::from_ms(0.8).0, 800_000);
        assert_eq!(RigTime::from_secs_f64(1.5).0, 1_500_000_000);
    }

    #[test]
    fn camera_stamps_map_onto_the_rig_clock_by_the_least_delayed_frame() {
        let mut c = CameraClock::default();
        // Camera clock at 5 s when the rig's is at 1 ms; 20 µs of latency.
        let a = c.map(RigTime(1_000_000), 5_000_020_000);
        assert_eq!(a, RigTime(1_000_000), "the first frame defines the offset");
        // Next trigger 2.288 ms later, this frame 10 µs less delayed: the
        // offset moves up to it (rig − camera = 2_288_000 + 1_000_000 −
        // 5_002_298_000 = −4_999_010_000) and the frame maps to its trigger.
        let b = c.map(RigTime(3_288_000), 5_002_298_000);
        assert_eq!(b, RigTime(3_288_000));
        assert_eq!(c.offset_ns(), Some(-4_999_010_000));
        // A frame that the camera exposed 1.5 ms after its trigger (the host
        // was late) keeps its lateness: 5_007_076_000 − 4_999_010_000.
        let late = c.map(RigTime(6_566_000), 5_007_076_000);
        assert_eq!(late, RigTime(8_066_000));
        // No clock, or a clock that restarted: the trigger's time.
        assert_eq!(c.map(RigTime(9_000_000), 0), RigTime(9_000_000));
        assert_eq!(c.map(RigTime(9_100_000), 1_000), RigTime(9_100_000));
        assert_eq!(c.map(RigTime(9_200_000), 2_000), RigTime(9_200_000));
    }
}
