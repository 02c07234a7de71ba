//! Rig files: `saccade rig default`, `saccade rig check` against real
//! (emulated) devices and missing ones, and `saccade run --rig`.

mod common;
use common::{saccade, scratch};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

fn emulator() -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(["emulate", "mirror", "--pty"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    (child, line.trim().to_string())
}

fn write_rig(name: &str, text: &str) -> std::path::PathBuf {
    let path = scratch("rig", name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn the_default_rig_checks_clean() {
    let o = saccade(&["rig", "default"]);
    assert!(o.status.success());
    let path = write_rig("default.toml", &String::from_utf8_lossy(&o.stdout));
    let c = saccade(&["rig", "check", path.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&c.stdout);
    assert!(c.status.success(), "{out}");
    assert!(out.contains("mirror (sim): simulated"), "{out}");
    assert!(out.contains("every device answered"), "{out}");
}

#[test]
fn a_rig_with_the_emulated_controller_checks_and_runs() {
    let (mut child, port) = emulator();
    let path = write_rig(
        "emulated.toml",
        &format!(
            "[mirror]\nport = \"{port}\"\n[search_camera]\nid = \"sim\"\n[wide_camera]\nid = \"sim\"\n"
        ),
    );
    let c = saccade(&["rig", "check", path.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&c.stdout);
    assert!(c.status.success(), "{out}");
    assert!(out.contains("ramp 0.4004° every 0.250 ms"), "{out}");
    let r = saccade(&[
        "run",
        "--rig",
        path.to_str().unwrap(),
        "--budget",
        "64",
        "--quiet",
        "--json",
    ]);
    let _ = child.kill();
    let _ = child.wait();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn a_missing_device_is_named_with_how_to_find_the_right_one() {
    let path = write_rig(
        "missing.toml",
        "[mirror]\nport = \"serial:/dev/ttyNOPE0\"\n[search_camera]\nid = \"sim\"\n[wide_camera]\nid = \"sim\"\n",
    );
    let c = saccade(&["rig", "check", path.to_str().unwrap()]);
    assert_eq!(c.status.code(), Some(1));
    let out = String::from_utf8_lossy(&c.stdout);
    assert!(
        out.contains("problem:") && out.contains("/dev/ttyNOPE0"),
        "{out}"
    );
    assert!(out.contains("saccade devices"), "{out}");
    let r = saccade(&["run", "--rig", path.to_str().unwrap(), "--budget", "10"]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("/dev/ttyNOPE0"));
}

#[test]
fn a_rig_file_that_contradicts_itself_is_refused_in_words() {
    let path = write_rig(
        "sizes.toml",
        "[search_camera]\nid = \"sim\"\ncrop = [200, 200]\n[wide_camera]\nid = \"sim\"\n",
    );
    let c = saccade(&["rig", "check", path.to_str().unwrap()]);
    assert_eq!(c.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&c.stdout).contains("200×200 but search_optics says 224×224"));
    let bad = write_rig("typo.toml", "[mirror]\nprot = \"sim\"\n");
    let c = saccade(&["rig", "check", bad.to_str().unwrap()]);
    assert_eq!(c.status.code(), Some(2));
    let err = String::from_utf8_lossy(&c.stderr);
    assert!(
        err.contains("prot") && err.contains("saccade rig default"),
        "{err}"
    );
}
