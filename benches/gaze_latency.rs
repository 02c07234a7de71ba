//! Host latency of one gaze through the real device stacks, against the
//! emulated mirror controller on a pseudo-terminal and (built with
//! `--features aravis`) Aravis's GigE Vision fake camera on 127.0.0.1:
//!
//! * MOVE sent and acknowledged with its ramp time (serial driver,
//!   protocol, pty, emulator);
//! * MOVE and TRIGGER acknowledged: the controller's share of a gaze with
//!   a line-triggered camera (a wired camera's frame then follows the
//!   pulse; the fake camera has no trigger input to time it by);
//! * MOVE acknowledged, then the camera's software trigger and the frame
//!   back through Aravis's GVSP stream, cropped to 224×224.
//!
//! The fake camera is set to look for triggers every 50 µs (it polls).
//! Prints the median, p90, p99 and worst host time per gaze. Run:
//! `cargo bench --bench gaze_latency --features aravis`.

use glam::DVec2;
use saccade::devices::emulate::PtyEmulator;
use saccade::devices::{Controller, ControllerConfig, ControllerFaults, LinkPolicy, SerialMirror};
use saccade_components::calibration::MirrorDac;
use saccade_components::{Mirror, MirrorModel, RigDuration, RigTime};
use std::time::Instant;

const GAZES: usize = 400;

/// The emulated controller on a pty, the driver on its other end.
struct Emulated {
    mirror: SerialMirror,
    _emulator: PtyEmulator,
}

impl Emulated {
    fn start() -> Emulated {
        let config =
            ControllerConfig::for_rig(&MirrorModel::default(), &MirrorDac::default()).unwrap();
        let controller = Controller::new(config, ControllerFaults::default());
        let (emulator, slave) = PtyEmulator::start(controller).expect("a pseudo-terminal");
        let mirror =
            SerialMirror::connect(Box::new(slave), MirrorDac::default(), LinkPolicy::default())
                .expect("the emulator answers HELLO");
        Emulated {
            mirror,
            _emulator: emulator,
        }
    }
}

/// Gazes that hop 0.5–2° about the field, as a scheduled stage does.
fn gazes() -> Vec<DVec2> {
    (0..GAZES)
        .map(|i| {
            let a = i as f64 * 2.399_963;
            DVec2::new(10.0 * (a * 0.37).sin(), 8.0 * (a * 0.23).cos())
        })
        .collect()
}

fn report(what: &str, mut us: Vec<f64>) {
    us.sort_by(f64::total_cmp);
    let q = |p: f64| us[((us.len() - 1) as f64 * p).round() as usize];
    println!(
        "{what:<46} {:>8.0} {:>8.0} {:>8.0} {:>8.0}   ({} gazes)",
        q(0.5),
        q(0.9),
        q(0.99),
        us[us.len() - 1],
        us.len()
    );
}

/// MOVE acknowledged, and with `pulse` a TRIGGER after it too (what a
/// line-triggered camera's gaze asks of the controller).
fn mirror_only(pulse: bool) -> Vec<f64> {
    let mut e = Emulated::start();
    let mut now = RigTime::ZERO;
    gazes()
        .into_iter()
        .map(|g| {
            let t = Instant::now();
            let mv = e.mirror.move_to(g, now).expect("the move is acknowledged");
            if pulse {
                e.mirror
                    .pulse_trigger(RigDuration::ZERO)
                    .expect("the pulse is acknowledged");
            }
            now = mv.settled;
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect()
}

fn main() {
    println!(
        "host time of one gaze, µs {:>21} {:>8} {:>8} {:>8}",
        "median", "p90", "p99", "max"
    );
    report("MOVE ack (pty emulator)", mirror_only(false));
    report("MOVE + TRIGGER acks (pty emulator)", mirror_only(true));
    #[cfg(feature = "aravis")]
    cameras::run();
    #[cfg(not(feature = "aravis"))]
    println!("(build with --features aravis for the camera rows)");
}

#[cfg(feature = "aravis")]
mod cameras {
    use super::*;
    use saccade::devices::genicam::{CameraSettings, GenicamCamera};
    use saccade::source::rig::acquire_gaze;

    pub fn run() {
        let fake = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("LATENCY"));
        // The fake looks for a trigger at this rate (25 Hz by default): up
        // to 50 µs of each gaze is its polling, not the stack's.
        fake.fake_camera()
            .expect("the fake's camera")
            .set_trigger_frequency(20_000.0);
        let mut e = Emulated::start();
        let mut camera = GenicamCamera::open(CameraSettings::search("127.0.0.1"), "search camera")
            .expect("the fake opens");
        let mut now = RigTime::ZERO;
        // The fake idles in 100 ms polls until its first frame is out.
        for g in gazes().into_iter().take(5) {
            let _ = acquire_gaze(&mut e.mirror, &mut camera, &mut now, g);
        }
        let us = gazes()
            .into_iter()
            .map(|g| {
                let t = Instant::now();
                let o = acquire_gaze(&mut e.mirror, &mut camera, &mut now, g).expect("a gaze");
                o.frame.expect("a frame");
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        report("MOVE ack + software-triggered frame (GV fake)", us);
        drop(camera);
        drop(fake);
    }
}
