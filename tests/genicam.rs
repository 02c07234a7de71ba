//! GenICam cameras through Aravis against GigE Vision fake cameras running
//! in the test process (Aravis's `GvFakeCamera`, opened by IP address).
#![cfg(feature = "aravis")]

use saccade::devices::genicam::{CameraSettings, GenicamCamera};
use saccade_components::{DeviceError, MirrorMove, RigTime, SearchCamera};
use std::sync::Mutex;

/// One fake camera per address, and Aravis set up one at a time.
static FAKES: Mutex<()> = Mutex::new(());

fn still() -> MirrorMove {
    MirrorMove::still(glam::DVec2::ZERO, RigTime::ZERO)
}

#[test]
fn a_fake_gige_camera_delivers_cropped_software_triggered_frames() {
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let fake = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("SACCADE1"));
    let mut cam = GenicamCamera::open(CameraSettings::search("127.0.0.1"), "search camera")
        .expect("the fake camera opens by IP");
    assert_eq!(cam.info.region[2..], [264, 224]);
    assert_eq!(cam.size(), (224, 224));
    let period = cam.timing().frame_period();
    let mut t = RigTime::ZERO;
    let mut ids = Vec::new();
    for _ in 0..5 {
        let f = cam.capture(t, &still()).expect("a frame");
        assert_eq!((f.width, f.height), (224, 224));
        assert_eq!(f.rgb.len(), 224 * 224 * 3);
        ids.push(f.sequence);
        t += period;
    }
    assert!(
        ids.windows(2).all(|w| w[1] > w[0]),
        "frame ids rise: {ids:?}"
    );
    assert_eq!(cam.health().frames, 5);
    drop(cam);
    drop(fake);
}

#[test]
fn a_camera_that_stops_sending_is_counted_then_reported_down() {
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let fake = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("SACCADE2"));
    let settings = CameraSettings {
        timeout: std::time::Duration::from_millis(150),
        ..CameraSettings::search("127.0.0.1")
    };
    let mut cam = GenicamCamera::open(settings, "search camera").unwrap();
    let period = cam.timing().frame_period();
    let mut t = RigTime::ZERO;
    cam.capture(t, &still()).expect("a first frame");
    // Every stream packet lost from here on.
    fake.set_gvsp_lost_ratio(1.0);
    let mut errors = Vec::new();
    for _ in 0..3 {
        t += period;
        errors.push(cam.capture(t, &still()).unwrap_err());
    }
    assert!(
        errors[..2]
            .iter()
            .all(|e| matches!(e, DeviceError::FrameDropped { .. })),
        "{errors:?}"
    );
    assert!(errors[2].is_down(), "{}", errors[2]);
    assert_eq!(cam.health().timeouts + cam.health().faults, 3);
    assert_eq!(cam.health().frames, 1);
    drop(cam);
    drop(fake);
}

#[test]
fn frames_with_lost_packets_are_counted_as_faults_and_the_camera_goes_on() {
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let fake = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("SACCADE4"));
    let settings = CameraSettings {
        packet_resend: false,
        timeout: std::time::Duration::from_millis(300),
        ..CameraSettings::search("127.0.0.1")
    };
    let mut cam = GenicamCamera::open(settings, "search camera").unwrap();
    // About a packet in ten lost, never resent: most frames (43 packets
    // each) arrive incomplete.
    fake.set_gvsp_lost_ratio(0.1);
    let period = cam.timing().frame_period();
    let mut t = RigTime::ZERO;
    let (mut ok, mut dropped) = (0, 0);
    for _ in 0..20 {
        match cam.capture(t, &still()) {
            Ok(_) => ok += 1,
            Err(DeviceError::FrameDropped { .. }) => dropped += 1,
            Err(e) => panic!("an incomplete frame is survived, not {e}"),
        }
        t += period;
    }
    assert!(dropped > 0 && cam.health().faults > 0, "{:?}", cam.health());
    assert!(
        cam.last_fault
            .as_deref()
            .is_some_and(|f| f.contains("incomplete")),
        "{:?}",
        cam.last_fault
    );
    assert_eq!(ok + dropped, 20);
    fake.set_gvsp_lost_ratio(0.0);
    t += period;
    assert!(cam.capture(t, &still()).is_ok(), "it recovers");
    drop(cam);
    drop(fake);
}

#[test]
fn a_trigger_before_the_camera_is_ready_is_refused() {
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let fake = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("SACCADE3"));
    let mut cam =
        GenicamCamera::open(CameraSettings::search("127.0.0.1"), "search camera").unwrap();
    cam.capture(RigTime(1_000_000), &still()).unwrap();
    let early = cam.capture(RigTime(2_000_000), &still()).unwrap_err();
    assert!(matches!(early, DeviceError::NotReady { .. }), "{early}");
    drop(cam);
    drop(fake);
}

#[test]
fn cameras_that_cannot_be_opened_or_read_get_one_clear_error() {
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let missing = GenicamCamera::open(CameraSettings::search("127.0.0.77"), "search camera")
        .err()
        .expect("nothing answers there");
    assert!(
        missing.contains("127.0.0.77") && missing.contains("saccade devices"),
        "{missing}"
    );
    let odd = CameraSettings {
        pixel_format: "YUV422_8".into(),
        ..CameraSettings::search("127.0.0.1")
    };
    let e = GenicamCamera::open(odd, "search camera").err().unwrap();
    assert!(e.contains("YUV422_8") && e.contains("Mono8"), "{e}");
}

mod common;

/// The mirror emulator on a pseudo-terminal: the process and its port.
fn emulated_mirror() -> (std::process::Child, String) {
    use std::io::BufRead;
    let mut emulator = std::process::Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(["emulate", "mirror", "--pty"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut port = String::new();
    std::io::BufReader::new(emulator.stdout.take().unwrap())
        .read_line(&mut port)
        .unwrap();
    (emulator, port.trim().to_string())
}

/// Messages on a topic of a recording, as `saccade inspect` counts them.
fn messages_on(file: &std::path::Path, topic: &str) -> u64 {
    let i = common::saccade(&["inspect", file.to_str().unwrap(), "--json"]);
    assert!(i.status.success());
    let v: serde_json::Value = serde_json::from_slice(&i.stdout).unwrap();
    v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == topic)
        .map_or(0, |c| c["messages"].as_u64().unwrap())
}

fn assert_replays(file: &std::path::Path) {
    let verify = common::saccade(&["replay", file.to_str().unwrap(), "--verify", "--quiet"]);
    assert!(
        verify.status.success(),
        "the recording replays bit for bit: {}",
        String::from_utf8_lossy(&verify.stderr)
    );
}

#[test]
fn a_whole_search_runs_on_fake_gige_cameras_and_the_emulated_mirror_and_replays() {
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let search = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("SEARCH"));
    let wide = aravis::GvFakeCamera::new(Some("127.0.0.2"), Some("WIDE"));
    let (mut emulator, port) = emulated_mirror();
    let file = common::scratch("genicam", "rig.mcap");
    let o = common::saccade(&[
        "run",
        "--mirror",
        &port,
        "--search-camera",
        "127.0.0.1",
        "--wide-camera",
        "127.0.0.2",
        "--budget",
        "104",
        "--quiet",
        "--json",
        "--record",
        file.to_str().unwrap(),
    ]);
    let _ = emulator.kill();
    let _ = emulator.wait();
    drop((search, wide));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["particles_used"], 104);
    assert_eq!(r["stages"], 2);
    // Its gazes per rig second, and where the rig time went: the parts add
    // up to the clock (the host's as the cost model charged it).
    let rig = r["rig_time_s"].as_f64().unwrap();
    let t = &r["time_spent"];
    let part = |k: &str| t[k].as_f64().unwrap();
    eprintln!(
        "fake cameras: {:.0} gazes a rig second; mirror {:.3} s, camera wait {:.3} s, exposure \
         {:.3} s, host {:.3} s, other {:.3} s of {rig:.3} s",
        104.0 / rig,
        part("mirror_s"),
        part("camera_wait_s"),
        part("exposure_s"),
        part("host_s"),
        part("other_s")
    );
    for k in ["mirror_s", "camera_wait_s", "exposure_s", "host_s"] {
        assert!(part(k) >= 0.0, "{t}");
    }
    assert!(part("mirror_s") > 0.0 && part("host_s") > 0.0, "{t}");
    let sum: f64 = [
        "mirror_s",
        "camera_wait_s",
        "exposure_s",
        "host_s",
        "other_s",
    ]
    .iter()
    .map(|k| part(k))
    .sum();
    assert!((sum - rig).abs() < 1e-6, "{t} against {rig}");
    // Every mirror command acknowledged with a move; frames from both
    // cameras, with the cameras' own timestamps.
    let d = &r["devices"];
    assert_eq!(d["mirror"]["commands"], 104, "{d}");
    assert_eq!(d["mirror"]["faults"], 0, "{d}");
    let frames = d["search_camera"]["frames"].as_u64().unwrap();
    assert!(frames >= 100, "{d}");
    assert!(messages_on(&file, "/search/image") >= 100);
    assert!(messages_on(&file, "/wide/image") >= 1);
    let dump = common::saccade(&[
        "replay",
        file.to_str().unwrap(),
        "--until",
        "1",
        "--dump",
        "--json",
        "--quiet",
    ]);
    assert!(
        dump.status.success(),
        "{}",
        String::from_utf8_lossy(&dump.stderr)
    );
    assert_replays(&file);
}

#[test]
fn frame_timestamps_from_the_camera_set_the_rig_clock() {
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let fake = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("STAMPS"));
    let mut cam =
        GenicamCamera::open(CameraSettings::search("127.0.0.1"), "search camera").unwrap();
    let period = cam.timing().frame_period();
    let mut t = RigTime::ZERO;
    let mut frames = Vec::new();
    for i in 0..6 {
        if i == 3 {
            // The host is 40 ms late: the camera's clock says so.
            std::thread::sleep(std::time::Duration::from_millis(40));
        }
        let f = cam.capture(t, &still()).unwrap();
        assert!(f.exposure_start >= t, "never before its trigger");
        frames.push((t, f));
        t += period;
    }
    drop(cam);
    drop(fake);
    let stamps: Vec<u64> = frames
        .iter()
        .map(|(_, f)| f.device_time_ns.unwrap())
        .collect();
    assert!(stamps.windows(2).all(|w| w[1] > w[0]), "{stamps:?}");
    // Stamp differences carry over to the rig clock one for one.
    for w in frames.windows(2) {
        let (a, b) = (&w[0].1, &w[1].1);
        let rig = b.exposure_start.0 as i128 - a.exposure_start.0 as i128;
        let cam = b.device_time_ns.unwrap() as i128 - a.device_time_ns.unwrap() as i128;
        assert!(rig <= cam.max(period.0 as i128), "{rig} vs {cam}");
    }
    let (trigger, late) = &frames[3];
    let lateness = late.exposure_start.since(*trigger).as_ms();
    assert!(
        lateness >= 35.0,
        "the late frame is {lateness} ms after its trigger"
    );
}

#[test]
fn a_line_triggered_camera_is_pulsed_by_the_mirror_controller() {
    use saccade::devices::controller::{
        Controller, ControllerConfig, ControllerFaults, TriggerOutput,
    };
    use std::sync::atomic::{AtomicBool, Ordering};
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let search = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("LINE"));
    let wide = aravis::GvFakeCamera::new(Some("127.0.0.2"), Some("LINEWIDE"));
    // Aravis's fake camera sends nothing while it waits on a line; the
    // controller's output is wired to it as a pulse would be: each pulse
    // exposes one frame (the fake's trigger-source and trigger registers).
    struct OnThisThread(aravis::FakeCamera);
    // SAFETY: the controller, and with it this handle, is only used on
    // this test's thread, where the fake camera was made.
    unsafe impl Send for OnThisThread {}
    let fake = OnThisThread(search.fake_camera().unwrap());
    let pulses = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
    let seen = pulses.clone();
    let config = ControllerConfig::for_rig(
        &saccade_components::MirrorModel::default(),
        &saccade_components::calibration::MirrorDac::default(),
    )
    .unwrap();
    let mut controller = Controller::new(config, ControllerFaults::default());
    controller.trigger_output = Some(TriggerOutput(Box::new(move |_delay_us| {
        let fake = &fake;
        fake.0.write_register(0x304, 1); // TriggerSource: software
        fake.0.write_register(0x30c, 1); // TriggerSoftware
        seen.fetch_add(1, Ordering::Relaxed);
    })));
    let rig = common::scratch("genicam", "line.toml");
    let file = common::scratch("genicam", "line.mcap");
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let mut run = None;
    saccade::devices::emulate::serve_pty(&mut controller, &stop, |port| {
        std::fs::write(
            &rig,
            format!(
                "[search_camera]\nid = \"127.0.0.1\"\ntrigger = \"line:Line0\"\n\
                 [wide_camera]\nid = \"127.0.0.2\"\n[mirror]\nport = \"serial:{port}\"\n"
            ),
        )
        .unwrap();
        let child = std::process::Command::new(env!("CARGO_BIN_EXE_saccade"))
            .args([
                "run",
                "--rig",
                rig.to_str().unwrap(),
                "--budget",
                "60",
                "--quiet",
            ])
            .args(["--json", "--record", file.to_str().unwrap()])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let stop = stop.clone();
        run = Some(std::thread::spawn(move || {
            let out = child.wait_with_output();
            stop.store(true, Ordering::Relaxed);
            out
        }));
    })
    .unwrap();
    let o = run.unwrap().join().unwrap().unwrap();
    drop((search, wide));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let d = &r["devices"];
    // One pulse per gaze, each acknowledged, and a frame for each.
    assert_eq!(d["mirror"]["triggers"], r["particles_used"], "{d}");
    let pulses = pulses.load(Ordering::Relaxed);
    assert_eq!(pulses as u64, r["particles_used"].as_u64().unwrap());
    assert_eq!(controller.triggers(), pulses);
    assert!(d["search_camera"]["frames"].as_u64().unwrap() >= 55, "{d}");
    assert_replays(&file);
}

#[test]
fn rig_check_reads_a_gige_cameras_settings_back_and_names_a_missing_one() {
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let fake = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("RIGCHECK"));
    let path = common::scratch("genicam", "rig.toml");
    std::fs::write(
        &path,
        "[search_camera]\nid = \"127.0.0.1\"\n[wide_camera]\nid = \"NO-SUCH-CAMERA\"\n",
    )
    .unwrap();
    let c = common::saccade(&["rig", "check", path.to_str().unwrap()]);
    drop(fake);
    let out = String::from_utf8_lossy(&c.stdout);
    assert_eq!(c.status.code(), Some(1), "{out}");
    assert!(out.contains("ok: search camera (127.0.0.1)"), "{out}");
    assert!(out.contains("region 264×224+0+0"), "{out}");
    assert!(
        out.contains("problem: no GenICam camera \"NO-SUCH-CAMERA\"")
            && out.contains("saccade devices"),
        "{out}"
    );
}
