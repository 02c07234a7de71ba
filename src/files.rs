//! Reading the files a user names, with a size cap per kind of file.
//!
//! Every input is read whole, so without a cap `/dev/zero` named as a scene
//! reads until memory runs out, and a FIFO blocks forever. Only regular
//! files are read; a file larger than its kind's cap is refused before a
//! byte is read, and the buffer is reserved fallibly, so a file that does
//! not fit in memory is an error too, never an abort. The caps are stated
//! in `docs/hardening.md`.

use std::io::Read;
use std::path::Path;

/// What a file is for, which sets how large it may be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileKind {
    /// An MCAP recording (`replay`, `inspect`).
    Recording,
    /// A scene in TOML.
    Scene,
    /// A rig file in TOML.
    Rig,
    /// Priors in TOML.
    Priors,
    /// An ONNX model.
    Model,
}

impl FileKind {
    /// The largest file of this kind that is read, bytes.
    pub const fn cap(self) -> u64 {
        match self {
            // A whole recording has no cap: a set is read a segment at a time,
            // and each record within its own cap (src/recording/read.rs).
            FileKind::Recording => u64::MAX,
            FileKind::Scene => 64 << 20,
            FileKind::Rig | FileKind::Priors => 1 << 20,
            FileKind::Model => 1 << 30,
        }
    }

    /// The kind in words, for messages.
    pub const fn name(self) -> &'static str {
        match self {
            FileKind::Recording => "recording",
            FileKind::Scene => "scene file",
            FileKind::Rig => "rig file",
            FileKind::Priors => "priors file",
            FileKind::Model => "model",
        }
    }
}

/// Reads `path` whole if it is a regular file within `kind`'s cap. The
/// error says why not, without the path (callers name it).
pub fn read(path: &Path, kind: FileKind) -> Result<Vec<u8>, String> {
    // Opened without blocking: opening a FIFO would otherwise wait for a
    // writer. Reads of a regular file ignore the flag.
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::custom_flags(&mut options, libc::O_NONBLOCK);
    let file = options
        .open(path)
        .map_err(|e| format!("cannot read it: {e}"))?;
    let meta = file
        .metadata()
        .map_err(|e| format!("cannot read it: {e}"))?;
    if !meta.is_file() {
        let what = if meta.is_dir() {
            "a directory"
        } else {
            "not a regular file (a device, FIFO or socket)"
        };
        return Err(format!(
            "it is {what}; a {} must be a regular file",
            kind.name()
        ));
    }
    let cap = kind.cap();
    if meta.len() > cap {
        return Err(format!(
            "it is {} bytes, more than the {} a {} may be",
            meta.len(),
            describe_bytes(cap),
            kind.name()
        ));
    }
    let mut buf = Vec::new();
    buf.try_reserve_exact(meta.len() as usize).map_err(|_| {
        format!(
            "it is {} and does not fit in this process's memory",
            describe_bytes(meta.len())
        )
    })?;
    // The file may grow while it is read: never read past the cap.
    file.take(cap.saturating_add(1))
        .read_to_end(&mut buf)
        .map_err(|e| format!("cannot read it: {e}"))?;
    if buf.len() as u64 > cap {
        return Err(format!(
            "it grew past the {} a {} may be while it was read",
            describe_bytes(cap),
            kind.name()
        ));
    }
    Ok(buf)
}

/// Reads `path` as UTF-8 text (see [`read`]).
pub fn read_text(path: &Path, kind: FileKind) -> Result<String, String> {
    String::from_utf8(read(path, kind)?).map_err(|e| {
        format!(
            "it is not UTF-8 text (byte {})",
            e.utf8_error().valid_up_to()
        )
    })
}

/// `4 GiB`, `64 MiB`, `1 MiB`.
fn describe_bytes(n: u64) -> String {
    match n {
        n if n >= 1 << 30 && n.is_multiple_of(1 << 30) => format!("{} GiB", n >> 30),
        n if n >= 1 << 20 => format!("{:.0} MiB", n as f64 / (1 << 20) as f64),
        n => format!("{n} bytes"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_and_directories_are_refused_without_reading() {
        let e = read(Path::new("/dev/zero"), FileKind::Scene).unwrap_err();
        assert!(e.contains("not a regular file"), "{e}");
        let fifo = std::env::temp_dir().join(format!("saccade-fifo-{}", std::process::id()));
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo reads the NUL-terminated path only.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read(&fifo, FileKind::Recording).unwrap_err();
        assert!(e.contains("not a regular file"), "{e}");
        std::fs::remove_file(&fifo).unwrap();
        let e = read(Path::new("/"), FileKind::Rig).unwrap_err();
        assert!(e.contains("a directory"), "{e}");
        let e = read(Path::new("/no/such/file"), FileKind::Model).unwrap_err();
        assert!(e.starts_with("cannot read it"), "{e}");
    }

    #[test]
    fn a_file_over_its_cap_is_refused_by_its_size() {
        let path = std::env::temp_dir().join(format!("saccade-cap-{}.toml", std::process::id()));
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(FileKind::Rig.cap() + 1).unwrap();
        let e = read(&path, FileKind::Rig).unwrap_err();
        assert!(e.contains("more than the 1 MiB a rig file may be"), "{e}");
        std::fs::write(&path, "a = 1\n").unwrap();
        assert_eq!(read_text(&path, FileKind::Rig).unwrap(), "a = 1\n");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn sizes_are_written_in_binary_units() {
        assert_eq!(describe_bytes(4 << 30), "4 GiB");
        assert_eq!(describe_bytes(64 << 20), "64 MiB");
        assert_eq!(describe_bytes(512), "512 bytes");
    }
}
