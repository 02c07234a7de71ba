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
}
