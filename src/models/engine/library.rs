//! Finding and loading ONNX Runtime.
//!
//! `ort` is built with `load-dynamic`: nothing is downloaded at build time
//! and the shared library is opened when a model is first loaded. It comes
//! from the `onnxruntime` wheel (`python3 -m pip install onnxruntime==1.31.1`,
//! which ships `onnxruntime/capi/libonnxruntime.so.1.31.1`). The library is
//! looked for, in order, where `--onnxruntime` says, where the
//! `SACCADE_ONNXRUNTIME` variable says, and in the wheel that `python3`
//! imports. `ort::init_from` is always given a path that exists, because a
//! missing library through ort's own variable panics.

use ort::environment::Environment;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// The environment variable naming the library (or its folder).
pub const ENV_VAR: &str = "SACCADE_ONNXRUNTIME";
/// The wheel the project is tested with.
pub const WHEEL: &str = "onnxruntime==1.31.1";

fn install_hint() -> String {
    format!(
        "install it with `python3 -m pip install {WHEEL}` (saccade finds the wheel through python3), \
         or point --onnxruntime or {ENV_VAR} at its libonnxruntime.so"
    )
}

/// The library file in `path`, a file or a folder holding one (the wheel's
/// package folder or its `capi/`).
fn library_in(path: &Path) -> Option<PathBuf> {
    if path.is_file() {
        return Some(path.to_path_buf());
    }
    for dir in [path.to_path_buf(), path.join("capi")] {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut libs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                    n.starts_with("libonnxruntime.so") || n == "libonnxruntime.dylib"
                })
            })
            .collect();
        libs.sort();
        if let Some(lib) = libs.pop() {
            return Some(lib);
        }
    }
    None
}

/// The package folder of the `onnxruntime` wheel `python3` imports.
fn wheel_folder() -> Option<PathBuf> {
    let out = Command::new("python3")
        .args([
            "-c",
            "import os, onnxruntime; print(os.path.dirname(onnxruntime.__file__))",
        ])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let dir = String::from_utf8(out.stdout).ok()?;
    Some(PathBuf::from(dir.trim()))
}

/// Where the library is: the flag, the variable, then the wheel.
pub fn find_library(flag: Option<&Path>) -> Result<PathBuf, String> {
    let named = |path: &Path, by: &str| {
        library_in(path).ok_or_else(|| {
            format!(
                "ONNX Runtime: {by} names {}, which is not a libonnxruntime library or a folder holding one; {}",
                path.display(),
                install_hint()
            )
        })
    };
    if let Some(path) = flag {
        return named(path, "--onnxruntime");
    }
    if let Some(v) = std::env::var_os(ENV_VAR).filter(|v| !v.is_empty()) {
        return named(Path::new(&v), ENV_VAR);
    }
    wheel_folder()
        .and_then(|d| library_in(&d))
        .ok_or_else(|| format!("ONNX Runtime is not installed: {}", install_hint()))
}

/// The process's one ONNX Runtime environment (ONNX Runtime allows one);
/// the first successful load wins, later flags are not looked at.
pub fn environment(flag: Option<&Path>) -> Result<Environment, String> {
    static ENV: Mutex<Option<Environment>> = Mutex::new(None);
    let mut slot = ENV
        .lock()
        .map_err(|_| "ONNX Runtime: a load panicked".to_string())?;
    if let Some(env) = slot.as_ref() {
        return Ok(env.clone());
    }
    let path = find_library(flag)?;
    let env = ort::init_from(&path)
        .map_err(|e| {
            format!(
                "ONNX Runtime at {}: {e}; {}",
                path.display(),
                install_hint()
            )
        })?
        .with_name("saccade")
        .build()
        .map_err(|e| format!("ONNX Runtime at {}: {e}", path.display()))?;
    *slot = Some(env.clone());
    Ok(env)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flag_naming_nothing_says_what_to_install() {
        let e = find_library(Some(Path::new("/nonexistent/libonnxruntime.so"))).unwrap_err();
        assert!(e.contains("--onnxruntime names /nonexistent"), "{e}");
        assert!(e.contains("pip install onnxruntime==1.31.1"), "{e}");
    }

    #[test]
    fn a_folder_is_searched_for_the_library() {
        let dir = std::env::temp_dir().join(format!("saccade-ort-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("capi")).unwrap();
        let lib = dir.join("capi/libonnxruntime.so.1.31.1");
        std::fs::write(&lib, b"").unwrap();
        assert_eq!(library_in(&dir), Some(lib.clone()));
        assert_eq!(library_in(&lib), Some(lib));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
