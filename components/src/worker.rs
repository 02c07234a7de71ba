//! The detector on a thread of its own (DESIGN §2): Acquire hands it each
//! search frame as soon as the frame is exposed, so on a real rig the host
//! detects frame k while the mirror moves to frame k+1 and the camera
//! exposes it; Detect then collects the answers. The simulated rig charges
//! the same overlap from the cost model (`charge_detection`).
//!
//! Why a thread and not a batch at the end of the stage: a batch leaves the
//! mirror and the camera idle while the host detects, and it is the same
//! work. Why the decisions still do not depend on the host's speed: the
//! detector sees the frames one at a time in the order they were handed
//! over, whatever the timing, and Detect waits for every answer before any
//! system reads one. Only the wall time changes.
//!
//! The frame itself goes to the thread and comes back with its answer, so
//! its pixels are never copied; while the thread has it, the particle's
//! observation holds none, and Detect puts it back.

use crate::Frame;
use crate::detect::{DetectError, Detection, Detector};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;

/// What the detector said of one frame: its lists of detections (one,
/// from a detector that keeps its contract) or why not.
pub type Answer = Result<Vec<Vec<Detection>>, DetectError>;

/// A frame handed over, as [`DetectorWorker::collect`] gives it back: its
/// tag, the frame (none only if the thread was lost with it) and the
/// answer.
pub type Detected = (u32, Option<Frame>, Answer);

/// A frame handed over: with the thread, or detected in place (when no
/// thread could be started).
enum Handed {
    Sent(u32),
    Done(Detected),
}

/// A detector and the thread that runs it, fed one frame at a time.
///
/// The thread starts with the first frame handed over and ends when the
/// worker is dropped (after the frame in progress; frames not yet begun
/// are let go).
pub struct DetectorWorker {
    detector: Arc<Mutex<Box<dyn Detector>>>,
    name: String,
    /// Frames to the thread, each with its tag (the particle's visit order).
    jobs: Option<Sender<(u32, Frame)>>,
    answers: Mutex<Option<Receiver<Detected>>>,
    thread: Option<JoinHandle<()>>,
    /// Whether the thread was asked for (it starts once, if it can).
    started: bool,
    stop: Arc<AtomicBool>,
    /// Frames handed over and not yet collected, in the order handed.
    pending: Vec<Handed>,
}

impl DetectorWorker {
    pub fn new(detector: Box<dyn Detector>) -> DetectorWorker {
        DetectorWorker {
            name: detector.name().to_string(),
            detector: Arc::new(Mutex::new(detector)),
            jobs: None,
            answers: Mutex::new(None),
            thread: None,
            started: false,
            stop: Arc::new(AtomicBool::new(false)),
            pending: Vec::new(),
        }
    }

    /// The detector's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Runs `f` on the detector (waiting for the frame in progress).
    pub fn with<R>(&self, f: impl FnOnce(&dyn Detector) -> R) -> R {
        let d = self.detector.lock().unwrap_or_else(PoisonError::into_inner);
        f(d.as_ref())
    }

    /// The detector's engine (`Detector::engine`).
    pub fn engine(&self) -> Option<String> {
        self.with(|d| d.engine().map(str::to_string))
    }

    /// Whether the detector's σ is its own (`Detector::learned_sigma`).
    pub fn learned_sigma(&self) -> bool {
        self.with(|d| d.learned_sigma())
    }

    /// Hands `frame` to the thread under `tag`; the thread detects it
    /// while the caller goes on. Without a thread (none could be started,
    /// or it is gone) the frame is detected here and now.
    pub fn hand(&mut self, tag: u32, frame: Frame) {
        if !self.started {
            self.start();
        }
        let frame = match &self.jobs {
            Some(jobs) => match jobs.send((tag, frame)) {
                Ok(()) => {
                    self.pending.push(Handed::Sent(tag));
                    return;
                }
                Err(back) => back.0.1,
            },
            None => frame,
        };
        let mut d = self.detector.lock().unwrap_or_else(PoisonError::into_inner);
        let answer = detect_one(d.as_mut(), &self.name, &frame);
        drop(d);
        self.pending.push(Handed::Done((tag, Some(frame), answer)));
    }

    /// Whether a frame under `tag` waits to be collected.
    pub fn is_pending(&self, tag: u32) -> bool {
        self.pending.iter().any(|h| match h {
            Handed::Sent(t) | Handed::Done((t, ..)) => *t == tag,
        })
    }

    /// Waits for the answer to every frame handed over since the last call
    /// and returns them, with their frames, in the order handed.
    pub fn collect(&mut self) -> Vec<Detected> {
        let pending = std::mem::take(&mut self.pending);
        let answers = self
            .answers
            .get_mut()
            .unwrap_or_else(PoisonError::into_inner);
        let mut out = Vec::with_capacity(pending.len());
        for handed in pending {
            let tag = match handed {
                Handed::Done(done) => {
                    out.push(done);
                    continue;
                }
                Handed::Sent(tag) => tag,
            };
            match answers.as_ref().map(|a| a.recv()) {
                Some(Ok(done)) if done.0 == tag => out.push(done),
                _ => out.push((
                    tag,
                    None,
                    Err(DetectError {
                        detector: self.name.clone(),
                        message: "its thread stopped without answering".into(),
                    }),
                )),
            }
        }
        out
    }

    fn start(&mut self) {
        self.started = true;
        let (jobs, inbox) = channel::<(u32, Frame)>();
        let (outbox, answers) = channel();
        let detector = self.detector.clone();
        let stop = self.stop.clone();
        let name = self.name.clone();
        let spawned = std::thread::Builder::new()
            .name("detector".into())
            .spawn(move || work(&detector, &name, &stop, inbox, outbox));
        // A thread that cannot start leaves the detection to `hand`.
        if let Ok(thread) = spawned {
            self.jobs = Some(jobs);
            *self
                .answers
                .get_mut()
                .unwrap_or_else(PoisonError::into_inner) = Some(answers);
            self.thread = Some(thread);
        }
    }
}

/// The thread: each frame in turn, sent back with its answer.
fn work(
    detector: &Mutex<Box<dyn Detector>>,
    name: &str,
    stop: &AtomicBool,
    inbox: Receiver<(u32, Frame)>,
    outbox: Sender<Detected>,
) {
    for (tag, frame) in inbox {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        let mut d = detector.lock().unwrap_or_else(PoisonError::into_inner);
        let answer = detect_one(d.as_mut(), name, &frame);
        drop(d);
        if outbox.send((tag, Some(frame), answer)).is_err() {
            return;
        }
    }
}

/// One detector call on one frame. A detector that panics answers with the
/// panic's message instead of taking the process down.
fn detect_one(d: &mut dyn Detector, name: &str, frame: &Frame) -> Answer {
    catch_unwind(AssertUnwindSafe(|| d.detect(&[frame]))).unwrap_or_else(|p| {
        let why = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        Err(DetectError {
            detector: name.to_string(),
            message: format!("it panicked: {why}"),
        })
    })
}

impl Drop for DetectorWorker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.jobs = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Gaze, RigDuration, RigTime};
    use glam::DVec2;

    /// Answers each frame with one detection whose score is its sequence
    /// number over 100, after sleeping `sleep_ms`; panics on sequence 13.
    struct Counting {
        sleep_ms: u64,
        calls: Arc<Mutex<Vec<usize>>>,
    }

    impl Detector for Counting {
        fn name(&self) -> &str {
            "counting"
        }

        fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
            std::thread::sleep(std::time::Duration::from_millis(self.sleep_ms));
            self.calls.lock().unwrap().push(frames.len());
            if frames[0].sequence == 13 {
                panic!("unlucky frame");
            }
            Ok(frames
                .iter()
                .map(|f| {
                    vec![Detection {
                        min: DVec2::ZERO,
                        max: DVec2::ONE,
                        score: f.sequence as f64 / 100.0,
                        sigma: [1.0; 4],
                        class: 0,
                    }]
                })
                .collect())
        }
    }

    fn frame(sequence: u64) -> Frame {
        Frame {
            width: 2,
            height: 2,
            rgb: vec![0; 12],
            exposure_start: RigTime::ZERO,
            exposure: RigDuration(800_000),
            gaze: Gaze::ZERO,
            sequence,
            device_time_ns: None,
        }
    }

    fn worker(sleep_ms: u64) -> (DetectorWorker, Arc<Mutex<Vec<usize>>>) {
        let calls = Arc::new(Mutex::new(Vec::new()));
        let d = Counting {
            sleep_ms,
            calls: calls.clone(),
        };
        (DetectorWorker::new(Box::new(d)), calls)
    }

    #[test]
    fn answers_come_back_in_the_order_handed_one_call_a_frame() {
        let (mut w, calls) = worker(2);
        for (tag, seq) in [(4, 1), (0, 2), (9, 3)] {
            w.hand(tag, frame(seq));
        }
        assert!(w.is_pending(0) && !w.is_pending(1));
        let got: Vec<(u32, u64, f64)> = w
            .collect()
            .into_iter()
            .map(|(t, f, a)| (t, f.unwrap().sequence, a.unwrap()[0][0].score))
            .collect();
        // Each frame comes back with its own answer.
        assert_eq!(got, [(4, 1, 0.01), (0, 2, 0.02), (9, 3, 0.03)]);
        assert_eq!(*calls.lock().unwrap(), [1, 1, 1]);
        assert!(!w.is_pending(4), "collected");
        assert!(w.collect().is_empty(), "nothing handed since");
        assert_eq!(w.name(), "counting");
    }

    #[test]
    fn a_panicking_detector_answers_with_the_reason_and_goes_on() {
        let (mut w, _) = worker(0);
        w.hand(0, frame(13));
        w.hand(1, frame(14));
        let got = w.collect();
        let e = got[0].2.as_ref().unwrap_err().to_string();
        assert!(e.contains("panicked: unlucky frame"), "{e}");
        let kept = got[0].1.as_ref().map(|f| f.sequence);
        assert_eq!(kept, Some(13), "the frame is not lost with it");
        assert_eq!(got[1].2.as_ref().unwrap()[0][0].score, 0.14);
        // The detector is still there to be asked about.
        assert_eq!(w.engine(), None);
    }

    #[test]
    fn dropping_the_worker_does_not_wait_for_frames_not_begun() {
        let (mut w, calls) = worker(50);
        for seq in 0..20 {
            w.hand(seq as u32, frame(seq));
        }
        drop(w);
        // The frame in progress is finished; the rest are let go.
        let done = calls.lock().unwrap().len();
        assert!(done < 20, "{done} of 20 frames detected after the drop");
    }
}
