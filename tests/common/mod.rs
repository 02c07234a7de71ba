//! What every end-to-end test needs: the binary, a scratch folder, and
//! the mirror emulator.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};

/// Limits `resource` (`libc::RLIMIT_AS`, `RLIMIT_FSIZE`, …) of the child
/// `cmd` starts to `bytes`; a file-size limit makes a write past it fail
/// with EFBIG (SIGXFSZ is ignored), as a disk that fills there.
pub fn limit(cmd: &mut Command, resource: libc::__rlimit_resource_t, bytes: u64) {
    use std::os::unix::process::CommandExt;
    // SAFETY: between fork and exec, only async-signal-safe calls, which
    // touch only this child.
    unsafe {
        cmd.pre_exec(move || {
            if resource == libc::RLIMIT_FSIZE {
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            }
            let lim = libc::rlimit {
                rlim_cur: bytes,
                rlim_max: bytes,
            };
            if libc::setrlimit(resource, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// Runs the `saccade` binary with `args`.
pub fn saccade(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_saccade"))
        .args(args)
        .output()
        .expect("the saccade binary runs")
}

/// A path in this test process's own scratch folder for `suite`.
pub fn scratch(suite: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("saccade-{suite}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// `saccade emulate mirror` with `args`, and the port it printed.
pub fn emulator(args: &[&str]) -> (Child, String) {
    emulator_of(env!("CARGO_BIN_EXE_saccade").as_ref(), args)
}

/// [`emulator`] of another build of saccade.
pub fn emulator_of(bin: &std::path::Path, args: &[&str]) -> (Child, String) {
    let mut child = Command::new(bin)
        .args(["emulate", "mirror"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the emulator starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    (child, line.trim().to_string())
}

/// Stops a child with SIGTERM, as a user would, and waits for it.
pub fn stop(mut child: Child) -> std::process::ExitStatus {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    child.wait().unwrap()
}

/// A recording copied through the mcap writer: `metadata` may change each
/// metadata record (by name), `message` each message; chunks compressed
/// with zstd or not at all.
pub fn rewrite_recording(
    bytes: &[u8],
    compress: bool,
    metadata: impl Fn(&str, &mut std::collections::BTreeMap<String, String>),
    mut message: impl FnMut(&mut mcap::Message),
) -> Vec<u8> {
    let inv = saccade::recording::inspect(bytes).unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    let compression = compress.then_some(mcap::Compression::Zstd);
    let mut w = mcap::WriteOptions::new()
        .profile(inv.profile.clone())
        .compression(compression)
        .create(&mut out)
        .unwrap();
    for (name, m) in &inv.metadata {
        let mut m = m.clone();
        metadata(name, &mut m);
        w.write_metadata(&mcap::records::Metadata {
            name: name.clone(),
            metadata: m,
        })
        .unwrap();
    }
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let mut m = m.unwrap();
        message(&mut m);
        w.write(&m).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    out.into_inner()
}

/// The chunks of an MCAP file (from its summary's chunk indexes) that hold
/// no message: readers such as Foxglove Studio's refuse a chunk without a
/// message index. Panics on a file without a summary.
#[allow(dead_code)]
pub fn chunks_without_messages(bytes: &[u8]) -> (usize, usize) {
    let summary = mcap::Summary::read(bytes)
        .expect("a summary")
        .expect("the file has a summary");
    let empty = summary
        .chunk_indexes
        .iter()
        .filter(|c| c.message_index_offsets.is_empty())
        .count();
    (empty, summary.chunk_indexes.len())
}
