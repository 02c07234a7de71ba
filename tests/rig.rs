//! Rig files: `saccade rig default`, `saccade rig check` against real
//! (emulated) devices and missing ones, and `saccade run --rig`.

mod common;
use common::{emulator, saccade, scratch};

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
    let (mut child, port) = emulator(&["--pty"]);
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

#[test]
fn calibration_on_the_simulator_recovers_its_lens_and_writes_it_into_the_rig_file() {
    // A guess 20 px off, with the wrong scale and distortion; the simulated
    // rig's lens is the paper's: principal (720, 600), 30 px/°, k1 −0.02.
    let path = write_rig(
        "calibrate.toml",
        "[wide_calibration]\nprincipal_px = [735.0, 588.0]\npx_per_deg = 29.0\nk1 = -0.005\n",
    );
    let o = saccade(&["calibrate", "--rig", path.to_str().unwrap(), "--write"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains("wrote [wide_calibration]"), "{out}");
    let rig: toml::Value = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let cal = &rig["wide_calibration"];
    let p = cal["principal_px"].as_array().unwrap();
    let (x, y) = (p[0].as_float().unwrap(), p[1].as_float().unwrap());
    assert!(
        (x - 720.0).abs() < 0.5 && (y - 600.0).abs() < 0.5,
        "principal ({x}, {y})"
    );
    let scale = cal["px_per_deg"].as_float().unwrap();
    assert!((scale - 30.0).abs() < 0.1, "{scale} px/°");
    // The written file is a valid rig file that checks clean.
    let c = saccade(&["rig", "check", path.to_str().unwrap()]);
    assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stdout));
    let bad = saccade(&[
        "calibrate",
        "--rig",
        path.to_str().unwrap(),
        "--grid",
        "2x2",
    ]);
    assert_eq!(bad.status.code(), Some(2));
}
