//! saccade: wide-area multi-object search with a steerable high-speed camera.
//!
//! This crate assembles the product: the simulated rig, scene files, the
//! command line. Plugin authors depend on it alone; it re-exports the data
//! crate ([`components`]) and the behaviour crate ([`systems`]).

pub use saccade_components as components;
pub use saccade_systems as systems;

pub mod bench;
pub mod calibrate;
pub mod cli;
pub mod devices;
pub mod error;
pub mod eval;
pub mod files;
pub mod fuzz;
pub mod live;
pub mod models;
pub mod picture;
pub mod prelude;
pub mod recording;
pub mod run;
pub mod schedule;
pub mod sim;
pub mod source;
pub mod timing;

/// Keeps freed memory in the process instead of handing it back to the
/// kernel. The stage systems allocate map-sized buffers (a few hundred KB)
/// every stage; glibc's defaults return such blocks to the kernel on free
/// and fault fresh pages in on the next allocation, which on a virtual
/// machine costs more than the work done in them. Call once at start-up.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator thresholds; it is called before
    // any other thread exists.
    unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
    }
}

/// Ends the process without a message when stdout is a closed pipe
/// (`saccade replay … --dump | head`), as other Unix tools do, instead of
/// panicking in `println!`.
pub fn die_quietly_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: restores the default disposition of SIGPIPE before any other
    // thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
