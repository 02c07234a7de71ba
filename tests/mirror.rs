//! The mirror controller over real pseudo-terminals and TCP: the host
//! driver against the emulated controller, faults on the wire, and whole
//! searches driven through `saccade emulate mirror`, recorded and replayed.

mod common;
use common::{emulator, saccade, scratch, stop};
use glam::DVec2;
use saccade::devices::emulate::PtyEmulator;
use saccade::devices::{Controller, ControllerConfig, ControllerFaults, LinkPolicy, SerialMirror};
use saccade_components::calibration::MirrorDac;
use saccade_components::{DeviceError, Mirror, MirrorModel, RigTime};
use std::time::Duration;

/// The emulated controller on the master end of a pty pair, in a thread;
/// the driver connected to the slave end.
struct Bench {
    mirror: SerialMirror,
    emulator: PtyEmulator,
}

impl Bench {
    fn new(faults: ControllerFaults, policy: LinkPolicy) -> Result<Bench, DeviceError> {
        let config =
            ControllerConfig::for_rig(&MirrorModel::default(), &MirrorDac::default()).unwrap();
        let (emulator, slave) = PtyEmulator::start(Controller::new(config, faults)).unwrap();
        let mirror = SerialMirror::connect(Box::new(slave), MirrorDac::default(), policy)?;
        Ok(Bench { mirror, emulator })
    }

    fn finish(self) -> Controller {
        self.emulator.finish()
    }
}

fn quick() -> LinkPolicy {
    LinkPolicy {
        timeout: Duration::from_millis(30),
        attempts: 4,
        ..LinkPolicy::default()
    }
}

#[test]
fn a_move_over_a_pty_reports_the_controllers_ramp_and_codes() {
    let mut b = Bench::new(ControllerFaults::default(), quick()).unwrap();
    // HELLO told the driver the ramp: 164 codes (0.40042°) every 0.25 ms.
    let model = b.mirror.model().clone();
    assert_eq!(model.step_ms, 0.25);
    assert!((model.step_deg - 164.0 * 40.0 / 16383.0).abs() < 1e-12);
    assert_eq!(model.limits.h, [-20.0, 20.0]);
    let mv = b
        .mirror
        .move_to(DVec2::new(10.0, 0.0), RigTime(1_000_000))
        .unwrap();
    // 0° is code 8192, 10° code 12287: 4095 codes, 25 steps, 6.25 ms.
    assert_eq!(mv.settled, RigTime(1_000_000 + 6_250_000));
    assert!(
        (mv.to.x - 9.999_389_611_182_323).abs() < 1e-9,
        "{:?}",
        mv.to
    );
    assert_eq!(b.mirror.position(), mv.to);
    let refused = b.mirror.move_to(DVec2::new(25.0, 0.0), RigTime(9_000_000));
    assert!(matches!(refused, Err(DeviceError::OutOfLimits { .. })));
    assert_eq!(b.mirror.health().commands, 2);
    let c = b.finish();
    assert_eq!(
        c.moves(),
        1,
        "the refused gaze never reached the controller"
    );
}

#[test]
fn lost_and_corrupt_replies_are_retried_and_no_move_happens_twice() {
    let faults = ControllerFaults {
        drop_every: Some(4),
        corrupt_every: Some(7),
        ..Default::default()
    };
    let mut b = Bench::new(faults, quick()).unwrap();
    let mut t = RigTime::ZERO;
    for k in 0..40 {
        let g = DVec2::new(-15.0 + 0.7 * k as f64, 3.0 - 0.2 * k as f64);
        let mv = b.mirror.move_to(g, t).expect("every move survives");
        assert!((mv.to - g).abs().max_element() < 0.0013);
        t = mv.settled;
    }
    let health = b.mirror.health();
    assert!(health.timeouts >= 8, "lost replies waited out: {health:?}");
    assert!(b.mirror.corrupt_replies >= 4, "bad CRCs seen");
    let c = b.finish();
    assert_eq!(c.moves(), 40, "a retried MOVE is answered, not repeated");
}

#[test]
fn a_controller_that_stops_answering_is_reported_down() {
    let faults = ControllerFaults {
        silent_after: Some(4),
        ..Default::default()
    };
    let mut b = Bench::new(faults, quick()).unwrap();
    // HELLO and STATUS were replies 1 and 2.
    for k in 0..2 {
        b.mirror
            .move_to(DVec2::new(k as f64, 0.0), RigTime::ZERO)
            .unwrap();
    }
    let e = b
        .mirror
        .move_to(DVec2::new(5.0, 0.0), RigTime::ZERO)
        .unwrap_err();
    assert!(
        matches!(
            e,
            DeviceError::Timeout {
                device: "mirror",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.is_down());
    assert_eq!(b.mirror.health().timeouts, 4, "every attempt waited out");
}

#[test]
fn a_latched_axis_fault_is_cleared_and_the_move_retried() {
    let faults = ControllerFaults {
        fault_at_move: Some(3),
        ..Default::default()
    };
    let mut b = Bench::new(faults, quick()).unwrap();
    for k in 0..5 {
        b.mirror
            .move_to(DVec2::new(k as f64, 1.0), RigTime::ZERO)
            .expect("the fault is cleared");
    }
    assert_eq!(b.mirror.health().faults, 1);
}

#[test]
fn a_search_through_the_emulator_on_a_pty_records_and_replays_bit_for_bit() {
    let (child, port) = emulator(&["--pty"]);
    assert!(port.starts_with("serial:/dev/"), "{port}");
    let file = scratch("mirror", "pty.mcap");
    let o = saccade(&[
        "run",
        "--mirror",
        &port,
        "--budget",
        "150",
        "--quiet",
        "--json",
        "--record",
        file.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["particles_used"], 150);
    assert!(
        r["targets_found"].as_u64().unwrap() > 0,
        "it found something"
    );
    assert!(
        stop(child).success(),
        "the emulator stops cleanly on SIGTERM"
    );
    let v = saccade(&["replay", file.to_str().unwrap(), "--verify", "--quiet"]);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
}

#[test]
fn a_search_through_the_emulator_over_tcp_matches_the_pty_run() {
    let (child, port) = emulator(&["--tcp", "127.0.0.1:0"]);
    assert!(port.starts_with("tcp:127.0.0.1:"), "{port}");
    let run = |mirror: Option<&str>| {
        let mut args = vec!["run", "--budget", "104", "--quiet", "--json"];
        if let Some(m) = mirror {
            args.extend(["--mirror", m]);
        }
        let o = saccade(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let emulated = run(Some(&port));
    stop(child);
    let simulated = run(None);
    assert_eq!(emulated["particles_used"], 104);
    // Quantised to DAC codes, the emulated run's gazes land within 0.0013°
    // of the simulated mirror's; the search is the same size and finds
    // targets as well.
    assert_eq!(emulated["stages"], simulated["stages"]);
    assert!(emulated["targets_found"].as_u64().unwrap() > 0);
}

#[test]
fn lost_replies_during_a_search_are_counted_in_the_summary() {
    let (child, port) = emulator(&["--pty", "--drop-every", "9"]);
    let o = saccade(&["run", "--mirror", &port, "--budget", "104", "--quiet"]);
    stop(child);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let line = out
        .lines()
        .find(|l| l.starts_with("devices"))
        .unwrap_or_else(|| panic!("a devices line: {out}"));
    // About one reply in nine lost, each waited out once and re-sent.
    assert!(line.contains("mirror 104 commands ("), "{line}");
    let lost: u32 = line
        .split(" timed out")
        .next()
        .and_then(|s| s.rsplit('(').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("a count of timeouts: {line}"));
    assert!((5..=30).contains(&lost), "{line}");
    assert!(line.contains("search camera 104 frames;"), "{line}");
}

#[test]
fn a_mirror_that_goes_silent_ends_the_run_with_a_clear_error_and_a_readable_recording() {
    let (child, port) = emulator(&["--pty", "--silent-after", "90"]);
    let file = scratch("mirror", "silent.mcap");
    let o = saccade(&[
        "run",
        "--mirror",
        &port,
        "--budget",
        "300",
        "--quiet",
        "--record",
        file.to_str().unwrap(),
    ]);
    stop(child);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("mirror: timed out"), "{err}");
    assert!(err.contains("the run stops"), "{err}");
    let i = saccade(&["inspect", file.to_str().unwrap(), "--json"]);
    assert!(i.status.success(), "{}", String::from_utf8_lossy(&i.stderr));
    let v: serde_json::Value = serde_json::from_slice(&i.stdout).unwrap();
    assert_eq!(v["complete"], true, "the recording was finished: {v}");
    let replay = saccade(&["replay", file.to_str().unwrap(), "--verify", "--quiet"]);
    assert!(
        replay.status.success(),
        "what was recorded replays: {}",
        String::from_utf8_lossy(&replay.stderr)
    );
}

#[test]
fn bad_mirror_ports_get_one_clear_error() {
    let o = saccade(&["run", "--mirror", "usb:thing", "--budget", "10"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("expected serial:"));
    let o = saccade(&[
        "run",
        "--mirror",
        "serial:/dev/no-such-port",
        "--budget",
        "10",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("/dev/no-such-port") && err.contains("saccade devices"),
        "{err}"
    );
    // A port nobody listens on.
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = free.local_addr().unwrap();
    drop(free);
    let o = saccade(&["run", "--mirror", &format!("tcp:{addr}"), "--budget", "10"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot reach"));
}
