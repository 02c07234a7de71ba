//! The `threads=N` argument every ONNX model spec takes.

/// What `threads=` takes, for messages.
pub const THREADS: &str = "a thread count from 1 to 64";

/// A `threads=N` argument: 1 to
/// [`THREADS_MAX`](saccade_components::limits::THREADS_MAX).
pub fn parse_threads(v: &str) -> Option<usize> {
    v.parse()
        .ok()
        .filter(|n| (1..=saccade_components::limits::THREADS_MAX).contains(n))
}
