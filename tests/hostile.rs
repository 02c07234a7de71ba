//! Hostile and broken input, end to end: every case must get one clear
//! line on stderr and a non-zero exit (1 or 2, never a panic's 101 or a
//! signal), within 20 s, under a 2 GiB address space (`ulimit -v`).
//!
//! `SACCADE_BIN=/path/to/saccade` runs the cases against another build
//! (builds before the hardening panic, abort or hang on most of them).

mod common;
use common::{emulator_of, scratch, stop};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The binary under test.
fn bin() -> PathBuf {
    std::env::var_os("SACCADE_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| env!("CARGO_BIN_EXE_saccade").into())
}

const MEMORY: u64 = 2 << 30;
const LIMIT: Duration = Duration::from_secs(20);

/// What a run under the caps did: exit code (None for a signal), stdout,
/// stderr, seconds.
struct Outcome {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    secs: f64,
}

/// Runs saccade with `args` under the memory cap, killed after the limit.
fn capped(args: &[&str]) -> Outcome {
    let mut cmd = Command::new(bin());
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .env_remove("RUST_BACKTRACE");
    common::limit(&mut cmd, libc::RLIMIT_AS, MEMORY);
    let start = Instant::now();
    let mut child = cmd.spawn().expect("saccade starts");
    let (out, err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let read = |mut r: Box<dyn std::io::Read + Send>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = r.read_to_string(&mut s);
            s
        })
    };
    let (out, err) = (read(Box::new(out)), read(Box::new(err)));
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("saccade {args:?} ran past {LIMIT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Outcome {
        code: status.code(),
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
        secs: start.elapsed().as_secs_f64(),
    }
}

/// Asserts `args` is refused as every hostile input must be; the line.
fn refused(args: &[&str]) -> String {
    let o = capped(args);
    let lines: Vec<&str> = o.stderr.lines().collect();
    assert!(
        // 4: a recording whose changed bytes its checksums catch first.
        matches!(o.code, Some(1 | 2 | 4)),
        "saccade {args:?}: exit {:?} after {:.1} s (a signal if None); stderr:\n{}",
        o.code,
        o.secs,
        o.stderr
    );
    assert!(
        lines.len() == 1 && lines[0].starts_with("error: "),
        "saccade {args:?}: expected one error line, got:\n{}",
        o.stderr
    );
    lines[0].to_string()
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A short recording with every frame kept, made once per test process.
fn recording() -> PathBuf {
    static MADE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    MADE.get_or_init(|| {
        let p = scratch("hostile", "run.mcap");
        let out = Command::new(env!("CARGO_BIN_EXE_saccade"))
            .args(["run", "--budget", "104", "--quiet", "--record", path(&p)])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        p
    })
    .clone()
}

// ----- Recordings ----------------------------------------------------------

#[test]
fn the_25_byte_file_of_a_huge_header_is_refused() {
    let p = scratch("hostile", "a25.mcap");
    let mut b = b"\x89MCAP0\r\n".to_vec();
    b.push(0x01);
    b.extend(u64::MAX.to_le_bytes());
    b.extend([0; 8]);
    assert_eq!(b.len(), 25);
    std::fs::write(&p, &b).unwrap();
    let e = refused(&["inspect", path(&p)]);
    assert!(e.contains("damaged") && e.contains("exceeds limit"), "{e}");
    let e = refused(&["replay", path(&p), "--verify", "--quiet"]);
    assert!(e.contains("not a saccade recording"), "{e}");
}

/// The recording re-written with uncompressed chunks, so that a record's
/// length inside a chunk can be changed.
fn uncompressed(bytes: &[u8]) -> Vec<u8> {
    common::rewrite_recording(bytes, false, |_, _| {}, |_| {})
}

/// The top-level records: (offset, opcode, length).
fn records(buf: &[u8]) -> Vec<(usize, u8, u64)> {
    saccade::fuzz::mutate::mcap_records(buf)
}

#[test]
fn lengths_of_2_to_the_32_and_40_are_refused_without_allocating() {
    let plain = uncompressed(&std::fs::read(recording()).unwrap());
    let recs = records(&plain);
    // A chunk with messages (the first holds only schemas and channels):
    // its first record's length, 9 + 8 + 8 + 8 + 4 + 4 + 0 + 8 bytes in.
    let (chunk, _, _) = recs
        .iter()
        .copied()
        .filter(|r| r.1 == 0x06)
        .nth(2)
        .expect("chunks");
    let inner = chunk + 9 + 40 + 1;
    let (meta, _, _) = *recs.iter().find(|r| r.1 == 0x0C).expect("metadata");
    for (what, at) in [
        ("inner", inner),
        ("chunk", chunk + 1),
        ("metadata", meta + 1),
    ] {
        for len in [1u64 << 32, 1 << 40] {
            let mut b = plain.clone();
            b[at..at + 8].copy_from_slice(&len.to_le_bytes());
            let p = scratch("hostile", &format!("len-{what}-{len}.mcap"));
            std::fs::write(&p, &b).unwrap();
            let e = refused(&["inspect", path(&p)]);
            if what == "inner" {
                // The chunk's CRC catches it before its records are read.
                assert!(e.contains("corrupt"), "{what} {len}: {e}");
                refused(&["replay", path(&p), "--verify", "--quiet"]);
                // Without its CRC (zero: not computed), the length itself
                // is refused, as damage.
                b[chunk + 9 + 24..chunk + 9 + 28].fill(0);
                std::fs::write(&p, &b).unwrap();
            }
            let e = refused(&["inspect", path(&p)]);
            assert!(e.contains("damaged"), "{what} {len}: {e}");
            refused(&["replay", path(&p), "--verify", "--quiet"]);
        }
    }
}

#[test]
fn an_output_that_cannot_be_written_is_named_and_hostile_values_are_echoed_short() {
    let rec = recording();
    let folder = scratch("hostile", "a-folder");
    std::fs::create_dir_all(&folder).unwrap();
    let rec = path(&rec);
    for out in [path(&folder), "/dev/full"] {
        // A what-if's own recording, and a run's.
        let what_if = ["replay", rec, "--set", "r=40", "--record", out, "--quiet"];
        let run = ["run", "--budget", "80", "--record", out, "--quiet"];
        for args in [&what_if[..], &run[..]] {
            let e = refused(args);
            assert!(
                e.starts_with(&format!("error: cannot write {out}: ")),
                "{e}"
            );
            assert!(!e.contains(rec), "{e}");
        }
    }
    // A 100 KB value and a 301-digit number, each echoed in about 100
    // characters with its length.
    let long = format!("r={}", "7".repeat(100_000));
    for set in [
        long.as_str(),
        "r=1e300",
        "stage_size=99999999999999999999999999999",
    ] {
        let e = refused(&["replay", rec, "--set", set, "--quiet"]);
        assert!(
            e.len() < 600,
            "{} bytes: {}",
            e.len(),
            e.chars().take(600).collect::<String>()
        );
    }
    let e = refused(&["replay", rec, "--set", &long, "--quiet"]);
    assert!(e.contains("(100002 bytes)"), "{e}");
}

/// The recording with its run metadata's `key` changed by `edit`.
fn tampered(name: &str, key: &str, edit: impl Fn(&str) -> String) -> PathBuf {
    let bytes = std::fs::read(recording()).unwrap();
    let copy = common::rewrite_recording(
        &bytes,
        true,
        |n, m| {
            if n == "saccade.run" {
                let v = m.get_mut(key).expect("the run metadata has the key");
                *v = edit(v);
            }
        },
        |_| {},
    );
    let p = scratch("hostile", name);
    std::fs::write(&p, copy).unwrap();
    p
}

/// `json` with the value at `pointer` set to `value`.
fn set_json(json: &str, pointer: &str, value: serde_json::Value) -> String {
    let mut v: serde_json::Value = serde_json::from_str(json).unwrap();
    *v.pointer_mut(pointer).unwrap() = value;
    v.to_string()
}

#[test]
fn a_tampered_recorded_rig_scene_or_detector_is_refused() {
    use serde_json::json;
    let cases = [
        ("rig", "/field/h", json!([-1e6, 1e6]), "field.h"),
        ("rig", "/wide/width", json!(200000), "200000×1200"),
        (
            "rig",
            "/optics/alpha_deg_per_px",
            json!(0.0),
            "alpha_deg_per_px",
        ),
        ("rig", "/mirror/step_deg", json!(1e-300), "step_deg"),
        ("config", "/stage_size", json!(200_000), "stage_size"),
    ];
    for (i, (key, pointer, value, named)) in cases.into_iter().enumerate() {
        let p = tampered(&format!("meta-{i}.mcap"), key, |v| {
            set_json(v, pointer, value.clone())
        });
        let e = refused(&["replay", path(&p), "--verify", "--quiet"]);
        assert!(e.contains(named), "{key}{pointer}: {e}");
    }
    let p = tampered("scene.mcap", "scene", |t| {
        t.replacen("h = [-20.0, 20.0]", "h = [-1000000.0, 1000000.0]", 1)
    });
    let e = refused(&["replay", path(&p), "--verify", "--quiet"]);
    assert!(e.contains("recorded scene") && e.contains("field.h"), "{e}");
    let p = tampered("threads.mcap", "detector", |_| "onnx:threads=100000".into());
    let e = refused(&["replay", path(&p), "--verify", "--quiet"]);
    assert!(e.contains("threads=100000"), "{e}");
    // A recorded model path is not loaded; the command line names one.
    let p = tampered("model.mcap", "detector", |_| {
        "onnx:model=/etc/passwd".into()
    });
    let e = refused(&["replay", path(&p), "--verify", "--quiet"]);
    assert!(
        e.contains("names a model file") && e.contains("--detector"),
        "{e}"
    );
    let o = capped(&[
        "replay",
        path(&p),
        "--verify",
        "--quiet",
        "--detector",
        "learned",
    ]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(o.stdout.contains("verified"), "{}", o.stdout);
}

// ----- Scene and rig files -------------------------------------------------

fn scene_text() -> String {
    let p = scratch("hostile", "scene.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(["scene", "--scene-seed", "1", "--save", path(&p)])
        .output()
        .unwrap();
    assert!(out.status.success());
    std::fs::read_to_string(&p).unwrap()
}

#[test]
fn scenes_with_huge_zero_nan_and_infinite_values_are_refused() {
    let text = scene_text();
    let field = "h = [-20.0, 20.0]";
    assert!(text.contains(field));
    let first_position = text.find("position = [").expect("a static target");
    let position =
        &text[first_position..first_position + text[first_position..].find('\n').unwrap()];
    let speed = text.find("speed_dps = ").expect("a moving target");
    let speed = &text[speed..speed + text[speed..].find('\n').unwrap()];
    let occluders = text.find("[[occluders]]").expect("occluders");
    let radius = occluders + text[occluders..].find("radius = ").expect("a disc");
    let radius = &text[radius..radius + text[radius..].find('\n').unwrap()];
    let heading = text.find("heading_deg = ").expect("a heading");
    let heading = &text[heading..heading + text[heading..].find('\n').unwrap()];
    let cases: [(&str, String, &str); 10] = [
        (field, "h = [-1e6, 1e6]".into(), "field.h"),
        (field, "h = [-1e300, 1e300]".into(), "field.h"),
        (field, "h = [-200.0, 200.0]".into(), "field.h"),
        (field, "h = [0.0, 0.0]".into(), "field.h"),
        (position, "position = [nan, 1.0]".into(), "position"),
        (position, "position = [inf, 1.0]".into(), "position"),
        (speed, "speed_dps = inf".into(), "speed_dps"),
        (radius, "radius = nan".into(), "radius"),
        (radius, "radius = 0.0".into(), "radius"),
        (heading, "heading_deg = -inf".into(), "heading_deg"),
    ];
    for (i, (from, to, named)) in cases.iter().enumerate() {
        let p = scratch("hostile", &format!("scene-{i}.toml"));
        std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
        let e = refused(&["run", "--scene", path(&p), "--budget", "10", "--quiet"]);
        assert!(e.contains(named), "{to}: {e}");
        let png = scratch("hostile", "w.png");
        refused(&["scene", "--scene", path(&p), "--wide", path(&png)]);
    }
}

fn rig_text() -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(["rig", "default"])
        .output()
        .unwrap();
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn rigs_with_impossible_optics_are_refused_by_run_and_rig_check() {
    let text = rig_text();
    let optics = "[search_optics]\nwidth = 224\nheight = 224\nalpha_deg_per_px = 0.008";
    assert!(text.contains(optics), "{text}");
    let cases = [
        ("width = 0\nheight = 224\nalpha_deg_per_px = 0.008", "0×224"),
        (
            "width = 224\nheight = 224\nalpha_deg_per_px = 0.0",
            "alpha_deg_per_px",
        ),
        (
            "width = 224\nheight = 224\nalpha_deg_per_px = 1e-5",
            "must span 0.01°",
        ),
        (
            "width = 4096\nheight = 1\nalpha_deg_per_px = 2.5e-4",
            "world",
        ),
        (
            "width = 100000\nheight = 224\nalpha_deg_per_px = 0.008",
            "100000×224",
        ),
        (
            "width = 224\nheight = 224\nalpha_deg_per_px = nan",
            "alpha_deg_per_px",
        ),
    ];
    for (i, (body, named)) in cases.iter().enumerate() {
        let p = scratch("hostile", &format!("rig-{i}.toml"));
        std::fs::write(
            &p,
            text.replacen(optics, &format!("[search_optics]\n{body}"), 1),
        )
        .unwrap();
        let e = refused(&["run", "--rig", path(&p), "--budget", "10", "--quiet"]);
        assert!(e.contains(named), "{body}: {e}");
        let o = capped(&["rig", "check", path(&p)]);
        assert_eq!(o.code, Some(1), "{}", o.stderr);
        assert!(
            o.stdout.contains(named),
            "rig check missed {body}:\n{}",
            o.stdout
        );
    }
    let wide = text.replacen("width = 1440", "width = 200000", 1);
    let p = scratch("hostile", "rig-wide.toml");
    std::fs::write(&p, wide).unwrap();
    let e = refused(&["run", "--rig", path(&p), "--budget", "10", "--quiet"]);
    assert!(e.contains("200000×1200"), "{e}");
}

#[test]
fn rig_check_on_a_silent_controller_with_huge_waits_ends_in_seconds() {
    // A controller that takes the connection and never answers.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let hold = std::thread::spawn(move || listener.accept().map(|(s, _)| s));
    let text = rig_text()
        .replacen("port = \"sim\"", &format!("port = \"tcp:{addr}\""), 1)
        .replacen("timeout_ms = 50", "timeout_ms = 18446744073709551615", 1)
        .replacen("attempts = 4", "attempts = 4294967295", 1);
    let p = scratch("hostile", "silent.toml");
    std::fs::write(&p, text).unwrap();
    let o = capped(&["rig", "check", path(&p)]);
    assert_eq!(o.code, Some(1), "{}", o.stderr);
    assert!(
        o.stdout.contains("timeout_ms must be 1 to 1000"),
        "{}",
        o.stdout
    );
    assert!(o.stdout.contains("did not answer HELLO"), "{}", o.stdout);
    assert!(o.secs < 15.0, "{:.1} s", o.secs);
    drop(hold);
}

// ----- Models and special files --------------------------------------------

/// Protobuf: a field's key, a varint, a length-delimited value.
fn key(field: u32, wire: u8, out: &mut Vec<u8>) {
    varint(((field as u64) << 3) | wire as u64, out);
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(field: u32, b: &[u8], out: &mut Vec<u8>) {
    key(field, 2, out);
    varint(b.len() as u64, out);
    out.extend(b);
}

fn int_field(field: u32, v: u64, out: &mut Vec<u8>) {
    key(field, 0, out);
    varint(v, out);
}

/// An ONNX model (IR 8, opset 13) of one Identity node whose input and
/// output are float32 `[1, 3, side, side]`: a few hundred bytes that
/// declare an input of 12·side² bytes a frame.
fn identity_model(side: u64) -> Vec<u8> {
    let value_info = |name: &str| {
        let mut shape = Vec::new();
        for d in [1, 3, side, side] {
            let mut dim = Vec::new();
            int_field(1, d, &mut dim);
            bytes_field(1, &dim, &mut shape);
        }
        let mut tensor = Vec::new();
        int_field(1, 1, &mut tensor); // FLOAT
        bytes_field(2, &shape, &mut tensor);
        let mut ty = Vec::new();
        bytes_field(1, &tensor, &mut ty);
        let mut vi = Vec::new();
        bytes_field(1, name.as_bytes(), &mut vi);
        bytes_field(2, &ty, &mut vi);
        vi
    };
    let mut node = Vec::new();
    bytes_field(1, b"images", &mut node);
    bytes_field(2, b"out", &mut node);
    bytes_field(4, b"Identity", &mut node);
    let mut graph = Vec::new();
    bytes_field(1, &node, &mut graph);
    bytes_field(2, b"g", &mut graph);
    bytes_field(11, &value_info("images"), &mut graph);
    bytes_field(12, &value_info("out"), &mut graph);
    let mut opset = Vec::new();
    bytes_field(1, b"", &mut opset);
    int_field(2, 13, &mut opset);
    let mut model = Vec::new();
    int_field(1, 8, &mut model);
    bytes_field(7, &graph, &mut model);
    bytes_field(8, &opset, &mut model);
    model
}

#[test]
fn a_model_declaring_an_8192_square_input_is_refused_with_its_shape() {
    let p = scratch("hostile", "huge-input.onnx");
    let model = identity_model(8192);
    assert!(model.len() < 600, "{} bytes", model.len());
    std::fs::File::create(&p)
        .unwrap()
        .write_all(&model)
        .unwrap();
    let spec = format!("onnx:model={}", path(&p));
    let e = refused(&["run", "--detector", &spec, "--budget", "10", "--quiet"]);
    assert!(
        e.contains("[1, 3, 8192, 8192]") && e.contains("768 MiB a frame"),
        "{e}"
    );
    let spec = format!("onnx:model={},labels=road", path(&p));
    let e = refused(&["run", "--segmenter", &spec, "--budget", "10", "--quiet"]);
    assert!(e.contains("[1, 3, 8192, 8192]"), "{e}");
    // The same on the built-in engine.
    let spec = format!("onnx:model={},backend=tract", path(&p));
    let e = refused(&["run", "--detector", &spec, "--budget", "10", "--quiet"]);
    assert!(e.contains("[1, 3, 8192, 8192]"), "{e}");
}

#[test]
fn a_model_that_builds_a_256_gib_constant_is_refused_by_the_built_in_engine() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/onnx/huge_constant.onnx");
    assert!(std::fs::metadata(&model).unwrap().len() < 600);
    let spec = format!("onnx:model={},backend=tract,layout=yolov8", path(&model));
    let e = refused(&["run", "--detector", &spec, "--budget", "10", "--quiet"]);
    assert!(
        e.contains("[65536, 65536, 16]") && e.contains("beyond the 1 GiB a tensor may take"),
        "{e}"
    );
}

#[test]
fn dev_zero_as_every_kind_of_file_is_refused_without_reading() {
    let z = "/dev/zero";
    let model = format!("onnx:model={z}");
    let cases: [&[&str]; 10] = [
        &["inspect", z],
        &["replay", z, "--quiet"],
        &["run", "--scene", z, "--quiet"],
        &["scene", "--scene", z, "--stats"],
        &["run", "--rig", z, "--quiet"],
        &["rig", "check", z],
        &["run", "--priors", z, "--quiet"],
        &["run", "--detector", &model, "--budget", "10", "--quiet"],
        &[
            "run",
            "--segmenter",
            "learned:model=/dev/zero",
            "--budget",
            "10",
            "--quiet",
        ],
        &["calibrate", "--rig", z],
    ];
    for args in cases {
        let e = refused(args);
        assert!(e.contains("not a regular file"), "{args:?}: {e}");
    }
}

// ----- The mirror link -----------------------------------------------------

fn run_through(port: &str, budget: &str) -> std::process::Output {
    Command::new(bin())
        .args(["run", "--budget", budget, "--quiet", "--mirror", port])
        .output()
        .unwrap()
}

#[test]
fn two_runs_back_to_back_through_the_emulator_both_succeed() {
    // 255 gazes and the HELLO and STATUS leave the controller's last reply
    // under a seq the next session starts with.
    let (child, port) = emulator_of(&bin(), &["--tcp", "127.0.0.1:0"]);
    for run in 0..2 {
        let out = run_through(&port, "255");
        assert!(
            out.status.success(),
            "run {run}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    stop(child);
}

#[test]
fn an_idle_client_does_not_lock_out_the_next() {
    let (child, port) = emulator_of(&bin(), &["--tcp", "127.0.0.1:0"]);
    let addr = port.strip_prefix("tcp:").unwrap();
    let idle = std::net::TcpStream::connect(addr).unwrap();
    let start = Instant::now();
    let out = run_through(&port, "40");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(start.elapsed() < Duration::from_secs(15));
    drop(idle);
    stop(child);
}
