//! What passes between a capture thread and the inference threads it feeds: a tracker's
//! [`Shared`] state (its one-frame mailbox, its latest published state, its run state), the
//! capture loop that fills the mailboxes of one tracker or of every tracker on a shared
//! camera ([`Feed`]), and the inference loop that empties one.
//!
//! Threading: everything here is `Send + Sync`; locks are held only for a copy or a swap,
//! never across a capture or an inference.

use super::clock;
use super::tracker::{Pipeline, RunState, TrackState, TrackStatus, STALE_AFTER};
use crate::capture::synthetic::Trajectory;
use crate::capture::{CaptureError, CaptureFrame, FrameSource};
use parking_lot::{Condvar, Mutex};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A frame as a capture thread hands it over. Shared by every tracker on the camera.
pub(crate) struct Arrived {
    /// The frame.
    pub frame: Arc<CaptureFrame>,
    /// Time spent waiting for and reading it, milliseconds.
    pub capture_ms: f32,
    /// When the capture call returned it, on the library's clock ([`clock::now_ns`]).
    pub arrival_ns: u64,
}

/// A published state and when it was published.
pub(crate) struct Published {
    pub state: TrackState,
    at: Instant,
    /// When its frame arrived, on the library's clock.
    pub arrival_ns: u64,
}

impl Published {
    /// `state` published now, of a frame that arrived at `arrival_ns` (the library's clock):
    /// its `latency.total_ms` becomes the time between the two.
    pub fn now(mut state: TrackState, arrival_ns: u64) -> Published {
        let at_ns = clock::now_ns();
        state.latency.total_ms = at_ns.saturating_sub(arrival_ns) as f32 * 1e-6;
        Published {
            state,
            at: Instant::now(),
            arrival_ns,
        }
    }

    /// The state's `valid`, `status` and `age_s` as of now.
    pub fn seen(&self) -> (bool, TrackStatus, f64) {
        let age = self.at.elapsed();
        let s = &self.state;
        if age > STALE_AFTER && s.status != TrackStatus::Lost {
            (false, TrackStatus::Stale, age.as_secs_f64())
        } else {
            (s.valid, s.status, age.as_secs_f64())
        }
    }

    /// Copies the state as of now into `out`, reusing its buffers.
    pub fn copy_into(&self, out: &mut TrackState) {
        out.clone_from(&self.state);
        (out.valid, out.status, out.age_s) = self.seen();
    }
}

/// One tracker's state shared between its threads and its readers.
pub(crate) struct Shared {
    pub latest: Mutex<Option<Published>>,
    mailbox: Mutex<Option<Arrived>>,
    cv: Condvar,
    pub stop: AtomicBool,
    capture_done: AtomicBool,
    pub dropped: AtomicU64,
    pub state: Mutex<RunState>,
    pub error: Mutex<Option<String>>,
    /// The synthetic source's trajectory of this tracker's prop (ground truth).
    pub truth: Mutex<Option<Trajectory>>,
}

impl Shared {
    /// A stopped tracker's state.
    pub fn new(truth: Option<Trajectory>) -> Shared {
        Shared {
            latest: Mutex::new(None),
            mailbox: Mutex::new(None),
            cv: Condvar::new(),
            stop: AtomicBool::new(false),
            capture_done: AtomicBool::new(false),
            dropped: AtomicU64::new(0),
            state: Mutex::new(RunState::Stopped),
            error: Mutex::new(None),
            truth: Mutex::new(truth),
        }
    }

    /// Readies a run: flags cleared, mailbox empty, `Running`.
    pub fn begin(&self) {
        self.stop.store(false, Ordering::SeqCst);
        self.capture_done.store(false, Ordering::SeqCst);
        *self.mailbox.lock() = None;
        *self.error.lock() = None;
        *self.state.lock() = RunState::Running;
    }

    /// Asks both loops to stop and wakes them.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
        self.cv.notify_all();
    }

    /// Whether a stop was asked for.
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    /// Hands `item` to the inference thread. Newest wins (the waiting frame is dropped and
    /// counted) unless `lossless`, which waits (in 50 ms steps, until a stop) for the mailbox
    /// to empty.
    pub fn deliver(&self, item: Arrived, lossless: bool) {
        let mut m = self.mailbox.lock();
        if lossless {
            while m.is_some() && !self.stopping() {
                self.cv.wait_for(&mut m, Duration::from_millis(50));
            }
        }
        if m.replace(item).is_some() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        drop(m);
        self.cv.notify_all();
    }

    /// The source has no more frames (ended or failed): the inference thread ends once the
    /// mailbox is empty.
    pub fn end_capture(&self) {
        self.capture_done.store(true, Ordering::SeqCst);
        self.cv.notify_all();
    }

    /// The next frame for the inference thread, waiting in 100 ms steps; `None` at a stop or
    /// once capture ended and the mailbox is empty.
    fn take(&self) -> Option<Arrived> {
        let mut m = self.mailbox.lock();
        let item = loop {
            if let Some(x) = m.take() {
                break Some(x);
            }
            if self.stopping() || self.capture_done.load(Ordering::SeqCst) {
                break None;
            }
            self.cv.wait_for(&mut m, Duration::from_millis(100));
        };
        drop(m);
        self.cv.notify_all();
        item
    }

    /// Publishes `state` of a frame that arrived at `arrival_ns`.
    pub fn publish(&self, mut state: TrackState, arrival_ns: u64) {
        state.dropped = self.dropped.load(Ordering::Relaxed);
        *self.latest.lock() = Some(Published::now(state, arrival_ns));
    }

    /// Ends the run as FAILED with `message`; the last published state is no longer valid (no
    /// frozen pose may pass for tracking).
    pub fn fail(&self, message: String) {
        *self.error.lock() = Some(message);
        *self.state.lock() = RunState::Failed;
        if let Some(Published { state: st, .. }) = self.latest.lock().as_mut() {
            st.valid = false;
            st.status = TrackStatus::Lost;
        }
    }
}

/// The trackers a capture loop feeds: one tracker's [`Shared`], or every tracker running on a
/// shared camera.
pub(crate) trait Feed {
    /// Whether the loop should stop (no one to feed).
    fn stopping(&self) -> bool;
    /// Runs `f` on every tracker fed now.
    fn each(&self, f: &mut dyn FnMut(&Shared));
}

impl Feed for Shared {
    fn stopping(&self) -> bool {
        Shared::stopping(self)
    }

    fn each(&self, f: &mut dyn FnMut(&Shared)) {
        f(self)
    }
}

/// How a capture loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LoopEnd {
    /// Asked to stop ([`Feed::stopping`]).
    Stopped,
    /// The source ended or failed; every tracker fed was told.
    Finished,
}

/// The message of a panic payload.
pub(crate) fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// The message a thread's panic ends the run with.
pub(crate) fn panicked(name: &str, what: &str) -> String {
    format!(
        "internal error: the {name} thread panicked ({what}); stop and open the tracker again, and report it"
    )
}

/// Runs a worker's loop so that a panic ends the run as FAILED with its message and stops the
/// other worker, instead of leaving the run RUNNING with a frozen pose. True if it panicked.
pub(crate) fn guarded(sh: &Shared, name: &str, f: impl FnOnce()) -> bool {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(()) => false,
        Err(p) => {
            sh.fail(panicked(name, &panic_message(&*p)));
            sh.end_capture();
            sh.request_stop();
            true
        }
    }
}

/// Reads `source` into the mailboxes of `feed` until it stops, the source ends or fails:
/// waits of at most 200 ms, so that a stop is seen well within the tracker's stop bound (a
/// timeout only loops); a disconnected camera is reopened every 250 ms, its trackers
/// `Disconnected` meanwhile.
pub(crate) fn capture_loop(
    source: &mut dyn FrameSource,
    feed: &dyn Feed,
    timeout: Duration,
    lossless: bool,
) -> LoopEnd {
    let wait = timeout.min(Duration::from_millis(200));
    let finish = |message: Option<String>| {
        feed.each(&mut |sh| {
            if let Some(m) = &message {
                sh.fail(m.clone());
            }
            sh.end_capture();
        });
        LoopEnd::Finished
    };
    while !feed.stopping() {
        let t0 = Instant::now();
        match source.next_frame(wait) {
            Ok(f) => {
                let arrival_ns = clock::now_ns();
                let capture_ms = t0.elapsed().as_secs_f32() * 1000.0;
                let frame = Arc::new(f);
                feed.each(&mut |sh| {
                    let item = Arrived {
                        frame: Arc::clone(&frame),
                        capture_ms,
                        arrival_ns,
                    };
                    sh.deliver(item, lossless)
                });
            }
            Err(CaptureError::Timeout(_)) => continue,
            Err(CaptureError::Disconnected(why)) => {
                feed.each(&mut |sh| {
                    *sh.state.lock() = RunState::Disconnected;
                    *sh.error.lock() = Some(format!("camera disconnected: {why}"));
                });
                while !feed.stopping() {
                    match source.reopen() {
                        Ok(true) => {
                            feed.each(&mut |sh| *sh.state.lock() = RunState::Running);
                            break;
                        }
                        Ok(false) => std::thread::sleep(Duration::from_millis(250)),
                        Err(e) => return finish(Some(format!("{}: {e}", source.describe()))),
                    }
                }
            }
            Err(CaptureError::EndOfStream(_)) => return finish(None),
            Err(e) => return finish(Some(format!("{}: {e}", source.describe()))),
        }
    }
    LoopEnd::Stopped
}

/// Processes the frames of `sh`'s mailbox with `pipeline` and publishes each state, until a
/// stop, the end of the source (the run `Ended`) or an error (the run `Failed`).
pub(crate) fn inference_loop(pipeline: &mut Pipeline, sh: &Shared) {
    loop {
        let Some(item) = sh.take() else {
            if sh.capture_done.load(Ordering::SeqCst) {
                let mut st = sh.state.lock();
                if *st == RunState::Running {
                    *st = RunState::Ended;
                }
            }
            return;
        };
        let queue_ms = clock::now_ns().saturating_sub(item.arrival_ns) as f32 * 1e-6;
        match pipeline.process(&item.frame, item.capture_ms) {
            Ok(mut st) => {
                st.latency.queue_ms = queue_ms;
                sh.publish(st, item.arrival_ns);
            }
            // Cancelled by stop: not a failure, but the frame's state is not to be continued.
            Err(_) if sh.stopping() => {
                pipeline.reset();
                return;
            }
            Err(e) => {
                sh.fail(e.to_string());
                sh.request_stop();
                return;
            }
        }
    }
}
