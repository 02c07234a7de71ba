//! `saccade run --live`: a viewer that is not ours (Python's `websockets`,
//! google.protobuf and jsonschema, in scripts/live_client.py) watches a
//! continuous run and decodes what it is served; a viewer that never
//! reads changes nothing in the run's recording and loses what it cannot
//! take; bad addresses are one clear error.

mod common;

use common::{saccade, scratch};
use std::io::Read;
use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

/// A port nothing listens on now.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the saccade binary runs")
}

/// Waits for `child` to end, at most `patience`; its status, stdout and
/// stderr.
fn wait(mut child: Child, patience: Duration) -> (std::process::ExitStatus, String, String) {
    let end = Instant::now() + patience;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > end {
            let _ = child.kill();
            panic!("the run did not end within {patience:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let (mut out, mut err) = (String::new(), String::new());
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (status, out, err)
}

fn interrupt(child: &Child) {
    // SAFETY: sends SIGINT to our own child process.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
}

#[test]
fn an_independent_viewer_decodes_a_search_frame_and_the_targets_of_a_continuous_run() {
    let port = free_port().to_string();
    let rec = scratch("live", "continuous.mcap");
    let rec_s = rec.to_str().unwrap();
    let run = spawn(&[
        "run",
        "--continuous",
        "--live",
        &port,
        "--live-images",
        "all",
        "--quiet",
        "--json",
        "--record",
        rec_s,
        "--record-images",
        "none",
    ]);
    let viewer = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scripts/live_client.py"
        ))
        .arg(format!("ws://127.0.0.1:{port}"))
        .args([
            "/search/image",
            "/saccade/targets",
            "/wide/image",
            "/saccade/stage",
        ])
        .output()
        .expect("python3 runs");
    interrupt(&run);
    let (status, out, err) = wait(run, Duration::from_secs(120));
    let seen = String::from_utf8_lossy(&viewer.stdout);
    assert!(
        viewer.status.success(),
        "the viewer failed: {}\n{seen}\nthe run: {err}",
        String::from_utf8_lossy(&viewer.stderr)
    );
    let seen: serde_json::Value = serde_json::from_str(&seen).unwrap();
    assert_eq!(seen["server"], "saccade");
    // The protocol's newer name, which the test viewer offers first.
    assert_eq!(seen["subprotocol"], "foxglove.sdk.v1");
    assert_eq!(seen["channels"], 12, "{seen}");
    assert_eq!(
        seen["topics"]["/search/image"]["image"],
        serde_json::json!([224, 224, "rgb8"])
    );
    assert_eq!(seen["topics"]["/saccade/targets"]["messages"], 1);
    assert!(seen["time_messages"].as_u64().unwrap() >= 1, "{seen}");
    // The log times are rig time: a search frame comes after the first
    // map, within the run's first minutes.
    let t = seen["topics"]["/search/image"]["first_log_time_ns"]
        .as_u64()
        .unwrap();
    assert!(t > 0 && t < 600_000_000_000, "{t}");

    // SIGINT ends the continuous run cleanly, its recording finished.
    assert!(status.success(), "{err}");
    assert!(err.contains("stopped by a signal"), "{err}");
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    let live = &report["live"];
    assert_eq!(live["address"], format!("127.0.0.1:{port}"));
    assert_eq!(live["clients"], 1, "{live}");
    assert!(live["sent"].as_u64().unwrap() >= 4, "{live}");
    let verify = saccade(&["replay", rec_s, "--verify", "--quiet"]);
    assert!(
        verify.status.success(),
        "{}",
        String::from_utf8_lossy(&verify.stderr)
    );
}

/// A viewer that subscribes to everything and then never reads.
fn stalled_viewer(
    port: &str,
) -> tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<std::net::TcpStream>> {
    let end = Instant::now() + Duration::from_secs(60);
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    let mut ws = loop {
        match tungstenite::connect(request.clone()) {
            Ok((ws, _)) => break ws,
            Err(_) if Instant::now() < end => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => panic!("no live view: {e}"),
        }
    };
    for _ in 0..2 {
        assert!(matches!(ws.read().unwrap(), Message::Text(_)));
    }
    let subscriptions: Vec<String> = (1..=12)
        .map(|c| format!(r#"{{"id":{c},"channelId":{c}}}"#))
        .collect();
    ws.send(Message::text(format!(
        r#"{{"op":"subscribe","subscriptions":[{}]}}"#,
        subscriptions.join(",")
    )))
    .unwrap();
    ws
}

#[test]
fn a_viewer_that_never_reads_changes_nothing_and_its_losses_are_counted() {
    // Long enough that the frames outgrow the viewer's queue and sockets
    // (about 150 KB a frame, 64 MB of queue).
    let args = ["run", "--budget", "1200", "--quiet", "--json", "--record"];
    let alone = scratch("live", "alone.mcap");
    let quiet = saccade(&[&args[..], &[alone.to_str().unwrap()]].concat());
    assert!(quiet.status.success());

    let port = free_port().to_string();
    let watched = scratch("live", "watched.mcap");
    // The server is up before the first stage: the viewer connects while
    // the run starts, and then reads nothing.
    let run = spawn(
        &[
            &args[..],
            &[
                watched.to_str().unwrap(),
                "--live",
                &port,
                "--live-images",
                "all",
            ],
        ]
        .concat(),
    );
    let viewer = stalled_viewer(&port);
    let (status, out, err) = wait(run, Duration::from_secs(300));
    drop(viewer);
    assert!(status.success(), "{err}");
    // The same decisions: the same file, byte for byte.
    assert!(
        std::fs::read(&alone).unwrap() == std::fs::read(&watched).unwrap(),
        "a viewer changed the recording"
    );
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    let live = &report["live"];
    assert_eq!(live["clients"], 1, "{live}");
    assert!(live["dropped"].as_u64().unwrap() > 0, "{live}");
    let base: serde_json::Value = serde_json::from_slice(&quiet.stdout).unwrap();
    for key in ["particles_used", "recall", "rig_time_s", "ap"] {
        assert_eq!(report[key], base[key], "{key}");
    }
    eprintln!(
        "compute {:.2} s alone, {:.2} s with a viewer that never reads; {live}",
        base["compute_time_s"].as_f64().unwrap(),
        report["compute_time_s"].as_f64().unwrap()
    );
}

#[test]
fn bad_addresses_are_one_clear_error_and_make_no_file() {
    let rec = scratch("live", "refused.mcap");
    let out = saccade(&[
        "run",
        "--budget",
        "40",
        "--live",
        "nowhere",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is not an address; give IP:PORT"), "{err}");

    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = saccade(&[
        "run",
        "--budget",
        "40",
        "--live",
        &addr,
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("cannot serve the live view on {addr}")),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        !rec.exists(),
        "a file was made for a run that did not start"
    );

    // Any interface but loopback is served with a warning.
    let out = saccade(&["run", "--budget", "40", "--live", "0.0.0.0:0", "--quiet"]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is reachable from the network"), "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("live view   0.0.0.0:"));
}

#[test]
fn a_replay_is_served_paced_against_rig_time_and_still_verifies() {
    let port = free_port().to_string();
    let replay = concat!(env!("CARGO_MANIFEST_DIR"), "/replays/paper-outdoor.mcap");
    let begun = Instant::now();
    // A quarter of the rig's pace: the golden run's 1.07 rig seconds take
    // about 4.3 s, time for the viewer to connect and see a stage.
    let run = spawn(&[
        "replay", replay, "--verify", "--live", &port, "--pace", "0.25x", "--quiet", "--json",
    ]);
    let viewer = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scripts/live_client.py"
        ))
        .arg(format!("ws://127.0.0.1:{port}"))
        .args(["/saccade/targets", "/saccade/particles"])
        .output()
        .expect("python3 runs");
    let (status, out, err) = wait(run, Duration::from_secs(120));
    let took = begun.elapsed();
    assert!(
        viewer.status.success(),
        "the viewer failed: {}",
        String::from_utf8_lossy(&viewer.stderr)
    );
    assert!(status.success(), "{err}");
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["verified"], true, "{report}");
    assert_eq!(report["live"]["clients"], 1, "{report}");
    // Paced: not faster than the rig time at a quarter.
    let rig = report["rig_time_s"].as_f64().unwrap();
    assert!(took.as_secs_f64() >= rig / 0.25, "{took:?} for {rig} rig s");

    let bad = saccade(&["replay", replay, "--live", &port, "--pace", "fast"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("give 1x, Nx"));
    let alone = saccade(&["replay", replay, "--pace", "2x"]);
    assert_eq!(alone.status.code(), Some(2), "--pace needs --live");
}
