//! `saccade run --live`: a viewer that is not ours (Python's `websockets`,
//! google.protobuf and jsonschema, in scripts/live_client.py) watches a
//! continuous run and decodes what it is served; a viewer that never
//! reads changes nothing in the run's recording and loses what it cannot
//! take; slow and idle connections from many addresses keep no viewer
//! out; bad addresses are one clear error.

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

/// What the test viewer printed, once it succeeded; `run_err` is the
/// run's stderr, for the failure's message.
fn viewer_report(viewer: &std::process::Output, run_err: &str) -> serde_json::Value {
    let seen = String::from_utf8_lossy(&viewer.stdout);
    assert!(
        viewer.status.success(),
        "the viewer failed: {}\n{seen}\nthe run: {run_err}",
        String::from_utf8_lossy(&viewer.stderr)
    );
    serde_json::from_str(&seen).unwrap()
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
    let seen = viewer_report(&viewer, &err);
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

/// A TCP connection to `port` on loopback from the source address
/// `from` (any of 127.0.0.0/8 is this host's on Linux), so the server
/// sees many peers.
fn connect_from(from: std::net::Ipv4Addr, port: u16) -> std::io::Result<std::net::TcpStream> {
    use std::os::fd::FromRawFd;
    let sockaddr = |ip: std::net::Ipv4Addr, port: u16| libc::sockaddr_in {
        sin_family: libc::AF_INET as libc::sa_family_t,
        sin_port: port.to_be(),
        sin_addr: libc::in_addr {
            s_addr: u32::from(ip).to_be(),
        },
        sin_zero: [0; 8],
    };
    let len = std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t;
    // SAFETY: a new socket, owned by the TcpStream made from it (or
    // closed here when bind or connect fails); the addresses live across
    // the calls that read them.
    unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM | libc::SOCK_CLOEXEC, 0);
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let local = sockaddr(from, 0);
        let remote = sockaddr(std::net::Ipv4Addr::LOCALHOST, port);
        if libc::bind(fd, (&raw const local).cast(), len) != 0
            || libc::connect(fd, (&raw const remote).cast(), len) != 0
        {
            let e = std::io::Error::last_os_error();
            libc::close(fd);
            return Err(e);
        }
        Ok(std::net::TcpStream::from_raw_fd(fd))
    }
}

/// One hostile peer: from its own address, a connection that trickles a
/// handshake one byte each 100 ms (`slow`) or sends nothing, opened again
/// each time the server cuts it, until `stop`. Counts its cuts.
fn hostile_peer(
    from: std::net::Ipv4Addr,
    port: u16,
    slow: bool,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    open: std::sync::Arc<std::sync::atomic::AtomicUsize>,
) -> std::thread::JoinHandle<u32> {
    use std::io::Write;
    use std::sync::atomic::Ordering;
    std::thread::spawn(move || {
        let mut cuts = 0;
        while !stop.load(Ordering::Relaxed) {
            let Ok(mut s) = connect_from(from, port) else {
                std::thread::sleep(Duration::from_millis(50));
                continue;
            };
            open.fetch_add(1, Ordering::Relaxed);
            s.set_read_timeout(Some(Duration::from_millis(100)))
                .unwrap();
            let mut request = b"GET / HTTP/1.1\r\nHost: rig\r\nX-Slow: ".iter().copied();
            let mut byte = [0u8; 1];
            let cut = loop {
                if stop.load(Ordering::Relaxed) {
                    break false;
                }
                if slow {
                    let b = request.next().unwrap_or(b'a');
                    if s.write_all(&[b]).is_err() {
                        break true;
                    }
                }
                match s.read(&mut byte) {
                    Ok(0) => break true,
                    Ok(_) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(_) => break true,
                }
            };
            open.fetch_sub(1, Ordering::Relaxed);
            cuts += u32::from(cut);
        }
        cuts
    })
}

#[test]
fn slow_and_idle_connections_from_a_hundred_addresses_keep_no_viewer_out() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let port = free_port();
    let port_s = port.to_string();
    let run = spawn(&[
        "run",
        "--continuous",
        "--live",
        &port_s,
        "--quiet",
        "--json",
    ]);
    // The server is up once a connection is taken.
    let up = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            up.elapsed() < Duration::from_secs(60),
            "the live view never came up"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let stop = Arc::new(AtomicBool::new(false));
    let open = Arc::new(AtomicUsize::new(0));
    let peers: Vec<_> = (0..100u8)
        .map(|i| {
            let from = std::net::Ipv4Addr::new(127, 0, 1, i + 1);
            hostile_peer(from, port, i < 50, stop.clone(), open.clone())
        })
        .collect();
    let held = Instant::now();
    while open.load(Ordering::Relaxed) < 100 {
        assert!(
            held.elapsed() < Duration::from_secs(10),
            "the hostile connections did not open"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(500));
    let before = open.load(Ordering::Relaxed);
    let viewer = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scripts/live_client.py"
        ))
        .arg(format!("ws://127.0.0.1:{port}"))
        .args(["/saccade/stage", "--patience", "10"])
        .output()
        .expect("python3 runs");
    let after = open.load(Ordering::Relaxed);
    // Held past the handshake deadline, every slow peer has been cut.
    std::thread::sleep(Duration::from_secs(4));
    stop.store(true, Ordering::Relaxed);
    let cuts: Vec<u32> = peers.into_iter().map(|p| p.join().unwrap()).collect();
    interrupt(&run);
    let (status, out, err) = wait(run, Duration::from_secs(120));
    let seen = viewer_report(&viewer, &err);
    let first = seen["first_message_s"].as_f64().unwrap();
    eprintln!(
        "the viewer's first message after {first:.3} s; {before} and {after} hostile connections open"
    );
    assert!(first < 1.0, "the viewer's first message took {first} s");
    // The hostile connections were there all along (each cut one opens
    // again at once), and the slow ones were cut at their deadline.
    assert!(before >= 95 && after >= 95, "{before} and {after} held");
    assert!(cuts[..50].iter().all(|&c| c >= 1), "{cuts:?}");
    assert!(status.success(), "{err}");
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["live"]["clients"], 1, "{}", report["live"]);
    assert!(
        report["live"]["refused"].as_u64().unwrap() >= 100,
        "{}",
        report["live"]
    );
}
