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

#[test]
fn a_whole_search_runs_on_fake_gige_cameras_and_the_emulated_mirror_and_replays() {
    use std::io::BufRead;
    let _one = FAKES.lock().unwrap_or_else(|e| e.into_inner());
    let search = aravis::GvFakeCamera::new(Some("127.0.0.1"), Some("SEARCH"));
    let wide = aravis::GvFakeCamera::new(Some("127.0.0.2"), Some("WIDE"));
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
    let file = common::scratch("genicam", "rig.mcap");
    let o = common::saccade(&[
        "run",
        "--mirror",
        port.trim(),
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
    // What the recording holds: frames from both cameras, and every mirror
    // command acknowledged with a move.
    let i = common::saccade(&["inspect", file.to_str().unwrap(), "--json"]);
    assert!(i.status.success());
    let v: serde_json::Value = serde_json::from_slice(&i.stdout).unwrap();
    let count = |topic: &str| {
        v["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == topic)
            .map_or(0, |c| c["messages"].as_u64().unwrap())
    };
    assert!(count("/search/image") >= 100, "search frames: {v}");
    assert!(count("/wide/image") >= 1, "a panorama: {v}");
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
    let verify = common::saccade(&["replay", file.to_str().unwrap(), "--verify", "--quiet"]);
    assert!(
        verify.status.success(),
        "the recording replays bit for bit: {}",
        String::from_utf8_lossy(&verify.stderr)
    );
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
