//! Simulated devices: the mirror, the search camera and the wide camera of
//! the rig, behind the same traits real drivers implement.
//!
//! Timing follows DESIGN §2 exactly; faults (mirror faults, dropped frames)
//! are drawn from seeded generators so a faulty run replays identically.

use super::render::SceneRenderer;
use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use saccade_components::{
    CameraTiming, DeviceError, DeviceHealth, Frame, Gaze, Mirror, MirrorModel, MirrorMove, RigTime,
    SearchCamera, WideCamera,
};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Fault rates of the simulated devices (all 0 by default).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimFaults {
    /// Chance that a mirror command faults (the mirror stays put).
    pub mirror_fault_rate: f64,
    /// Chance that a search frame is lost.
    pub search_drop_rate: f64,
}

impl SimFaults {
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in [
            ("mirror_fault_rate", self.mirror_fault_rate),
            ("search_drop_rate", self.search_drop_rate),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!(
                    "faults.{name} must be in [0, 1], found {}",
                    saccade_components::limits::Shown(p)
                ));
            }
        }
        Ok(())
    }
}

/// A ramp-limited mirror that follows [`MirrorModel`].
pub struct SimMirror {
    model: MirrorModel,
    position: Gaze,
    fault_rate: f64,
    rng: ChaCha8Rng,
    health: DeviceHealth,
}

impl SimMirror {
    pub fn new(model: MirrorModel, faults: &SimFaults, seed: u64) -> Self {
        SimMirror {
            model,
            position: DVec2::ZERO,
            fault_rate: faults.mirror_fault_rate,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x0031_3303),
            health: DeviceHealth::default(),
        }
    }
}

impl Mirror for SimMirror {
    fn model(&self) -> &MirrorModel {
        &self.model
    }

    fn position(&self) -> Gaze {
        self.position
    }

    fn move_to(&mut self, target: Gaze, start: RigTime) -> Result<MirrorMove, DeviceError> {
        self.health.commands += 1;
        self.model.check_limits(target)?;
        if self.fault_rate > 0.0 && self.rng.random::<f64>() < self.fault_rate {
            self.health.faults += 1;
            return Err(DeviceError::MirrorFault {
                at: start,
                reason: "simulated driver fault (no move)".into(),
            });
        }
        let mv = MirrorMove {
            from: self.position,
            to: target,
            start,
            settled: start + self.model.move_duration(self.position, target),
        };
        self.position = target;
        Ok(mv)
    }

    fn health(&self) -> DeviceHealth {
        self.health
    }
}

/// The search camera: renders what the mirror points it at.
pub struct SimSearchCamera {
    renderer: Arc<SceneRenderer>,
    timing: CameraTiming,
    last_trigger: Option<RigTime>,
    sequence: u64,
    drop_rate: f64,
    rng: ChaCha8Rng,
    health: DeviceHealth,
}

impl SimSearchCamera {
    pub fn new(
        renderer: Arc<SceneRenderer>,
        timing: CameraTiming,
        faults: &SimFaults,
        seed: u64,
    ) -> Self {
        SimSearchCamera {
            renderer,
            timing,
            last_trigger: None,
            sequence: 0,
            drop_rate: faults.search_drop_rate,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5EA4_C4A0),
            health: DeviceHealth::default(),
        }
    }
}

impl SearchCamera for SimSearchCamera {
    fn timing(&self) -> CameraTiming {
        self.timing
    }

    fn size(&self) -> (u32, u32) {
        (self.renderer.optics.width, self.renderer.optics.height)
    }

    fn ready_at(&self) -> RigTime {
        self.last_trigger
            .map_or(RigTime::ZERO, |t| t + self.timing.frame_period())
    }

    fn capture(&mut self, trigger: RigTime, pointing: &MirrorMove) -> Result<Frame, DeviceError> {
        saccade_components::devices::check_ready("search camera", trigger, self.ready_at())?;
        self.last_trigger = Some(trigger);
        let sequence = self.sequence;
        self.sequence += 1;
        if self.drop_rate > 0.0 && self.rng.random::<f64>() < self.drop_rate {
            self.health.dropped += 1;
            return Err(DeviceError::FrameDropped {
                device: "search camera",
                sequence,
                at: trigger,
            });
        }
        self.health.frames += 1;
        Ok(self
            .renderer
            .render_search(pointing, trigger, self.timing.exposure(), sequence))
    }

    fn health(&self) -> DeviceHealth {
        self.health
    }
}

/// The wide camera: free-running at its frame rate.
pub struct SimWideCamera {
    renderer: Arc<SceneRenderer>,
    timing: CameraTiming,
    health: DeviceHealth,
}

impl SimWideCamera {
    pub fn new(renderer: Arc<SceneRenderer>, timing: CameraTiming) -> Self {
        SimWideCamera {
            renderer,
            timing,
            health: DeviceHealth::default(),
        }
    }
}

impl WideCamera for SimWideCamera {
    fn timing(&self) -> CameraTiming {
        self.timing
    }

    fn size(&self) -> (u32, u32) {
        (self.renderer.wide.width, self.renderer.wide.height)
    }

    fn capture(&mut self, at: RigTime) -> Result<Frame, DeviceError> {
        let period = self.timing.frame_period().0.max(1);
        let sequence = at.0 / period;
        let start = RigTime(sequence * period);
        self.health.frames += 1;
        Ok(self
            .renderer
            .render_wide(start, self.timing.exposure(), sequence))
    }

    fn health(&self) -> DeviceHealth {
        self.health
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{Knobs, Preset, generate};
    use crate::source::rig::acquire_gaze;
    use saccade_components::RigDuration;
    use saccade_components::{SearchOptics, WideCalibration};

    fn rig(faults: SimFaults) -> (SimMirror, SimSearchCamera) {
        let scene = generate(Preset::PaperIndoor, 0, &Knobs::default()).unwrap();
        let r = Arc::new(SceneRenderer::new(
            scene,
            WideCalibration::default(),
            SearchOptics::default(),
        ));
        (
            SimMirror::new(MirrorModel::default(), &faults, 1),
            SimSearchCamera::new(r, CameraTiming::SEARCH, &faults, 1),
        )
    }

    #[test]
    fn gazes_cost_the_frame_period_or_the_move_plus_exposure() {
        let (mut mirror, mut camera) = rig(SimFaults::default());
        let mut now = RigTime::ZERO;
        let period = CameraTiming::SEARCH.frame_period();
        let a = acquire_gaze(&mut mirror, &mut camera, &mut now, DVec2::new(0.4, 0.0)).unwrap();
        assert_eq!(a.trigger, RigTime(250_000));
        assert_eq!(now, RigTime(1_050_000));
        // A short move: the camera's frame period binds.
        let b = acquire_gaze(&mut mirror, &mut camera, &mut now, DVec2::new(0.8, 0.1)).unwrap();
        assert_eq!(b.trigger - a.trigger, period);
        // A 20° move: 50 steps = 12.5 ms, then 0.8 ms of exposure.
        let c = acquire_gaze(&mut mirror, &mut camera, &mut now, DVec2::new(-19.2, 0.0)).unwrap();
        assert_eq!(c.trigger - b.trigger, RigDuration(12_500_000 + 800_000));
        let frame = c.frame.unwrap();
        assert_eq!((frame.width, frame.height), (224, 224));
        assert_eq!(frame.gaze, DVec2::new(-19.2, 0.0));
        assert_eq!(camera.health().frames, 3);
    }

    /// The simulated rig with the camera on a trigger line the mirror
    /// pulses, and each pulse's delay kept.
    struct Wired(SimMirror, Vec<RigDuration>);
    struct OnLine(SimSearchCamera);

    impl Mirror for Wired {
        fn model(&self) -> &MirrorModel {
            self.0.model()
        }
        fn position(&self) -> Gaze {
            self.0.position()
        }
        fn move_to(&mut self, target: Gaze, start: RigTime) -> Result<MirrorMove, DeviceError> {
            self.0.move_to(target, start)
        }
        fn health(&self) -> DeviceHealth {
            self.0.health()
        }
        fn pulse_trigger(&mut self, after_settle: RigDuration) -> Result<(), DeviceError> {
            self.1.push(after_settle);
            Ok(())
        }
    }

    impl SearchCamera for OnLine {
        fn timing(&self) -> CameraTiming {
            self.0.timing()
        }
        fn size(&self) -> (u32, u32) {
            self.0.size()
        }
        fn ready_at(&self) -> RigTime {
            self.0.ready_at()
        }
        fn capture(
            &mut self,
            trigger: RigTime,
            pointing: &MirrorMove,
        ) -> Result<Frame, DeviceError> {
            self.0.capture(trigger, pointing)
        }
        fn health(&self) -> DeviceHealth {
            self.0.health()
        }
        fn line_triggered(&self) -> bool {
            true
        }
    }

    #[test]
    fn a_line_triggered_camera_gets_one_pulse_a_gaze_timed_from_the_settled_mirror() {
        let (mirror, camera) = rig(SimFaults::default());
        let (mut mirror, mut camera) = (Wired(mirror, Vec::new()), OnLine(camera));
        let mut now = RigTime::ZERO;
        acquire_gaze(&mut mirror, &mut camera, &mut now, DVec2::new(0.4, 0.0)).unwrap();
        // A 0.4° move settles at 1.30 ms; the camera, triggered at 0.25 ms,
        // is ready again at 0.25 + 2.288 ms: the pulse waits 1.238 ms.
        acquire_gaze(&mut mirror, &mut camera, &mut now, DVec2::new(0.8, 0.1)).unwrap();
        assert_eq!(mirror.1, vec![RigDuration(0), RigDuration(1_238_330)]);
        // Without a trigger output the gaze fails and says why.
        let (mut plain, camera) = rig(SimFaults::default());
        let mut camera = OnLine(camera);
        let mut now = RigTime::ZERO;
        let o = acquire_gaze(&mut plain, &mut camera, &mut now, DVec2::new(0.4, 0.0)).unwrap();
        let e = o.frame.unwrap_err();
        assert!(e.to_string().contains("no trigger output"), "{e}");
    }

    #[test]
    fn targets_outside_the_limits_are_refused_not_clamped() {
        let (mut mirror, mut camera) = rig(SimFaults::default());
        let mut now = RigTime::ZERO;
        let e =
            acquire_gaze(&mut mirror, &mut camera, &mut now, DVec2::new(25.0, 0.0)).unwrap_err();
        assert!(matches!(e, DeviceError::OutOfLimits { .. }));
        assert_eq!(mirror.position(), DVec2::ZERO);
        assert_eq!(
            now,
            RigTime(250_000),
            "a refused command still costs a step"
        );
    }

    #[test]
    fn faults_and_drops_are_reported_and_counted() {
        let (mut mirror, mut camera) = rig(SimFaults {
            mirror_fault_rate: 1.0,
            search_drop_rate: 1.0,
        });
        let mut now = RigTime::ZERO;
        let e = acquire_gaze(&mut mirror, &mut camera, &mut now, DVec2::new(1.0, 0.0)).unwrap_err();
        assert!(matches!(e, DeviceError::MirrorFault { .. }));
        assert_eq!(mirror.health().faults, 1);
        let mv = MirrorMove::still(DVec2::ZERO, now);
        let e = camera.capture(now, &mv).unwrap_err();
        assert!(matches!(e, DeviceError::FrameDropped { sequence: 0, .. }));
        assert_eq!(camera.health().dropped, 1);
        // The camera cannot be triggered again within one frame period.
        let early = camera.capture(now + RigDuration(1_000), &mv).unwrap_err();
        assert!(matches!(early, DeviceError::NotReady { .. }));
    }

    #[test]
    fn the_wide_camera_free_runs_at_its_frame_rate() {
        let scene = generate(Preset::PaperIndoor, 0, &Knobs::default()).unwrap();
        let r = Arc::new(SceneRenderer::new(
            scene,
            WideCalibration::default(),
            SearchOptics::default(),
        ));
        let mut wide = SimWideCamera::new(r, CameraTiming::WIDE);
        let period = CameraTiming::WIDE.frame_period();
        let a = wide.capture(RigTime(period.0 * 3 + 10)).unwrap();
        assert_eq!(a.sequence, 3);
        assert_eq!(a.exposure_start, RigTime(period.0 * 3));
        assert_eq!((a.width, a.height), (1440, 1200));
    }
}
