//! One camera shared by several trackers: one capture thread reads the source and hands each
//! frame (shared, not copied) to the mailbox of every tracker running on it, each tracker with
//! its own inference thread, so two props (one in each hand) need one D435. The props are told
//! apart by their palettes and by depth: each tracker's segmentation keeps the depth component
//! of its own colours near its own last position ([`crate::vision::segment`]).
//!
//! Lifecycle: [`Camera::open`] opens the device (a recording, an image folder) at once. A
//! synthetic camera is a scene: it renders the props of the trackers opened on it, in the
//! order they were opened (tracker `k` tracks the scene's prop `k`, whose trajectory is its
//! ground truth), and is made when the first of them starts; open every tracker before
//! starting any. The capture thread runs while at least one tracker on the camera runs; it
//! ends (returning the source to the camera) within one frame wait of the last one stopping.
//! A recording or a finite synthetic run delivers every frame to every running tracker
//! (lossless: capture waits for the slowest); a live camera's newest frame wins for each.
//!
//! Threading: [`Camera`] is `Send + Sync + Clone` (a handle); trackers keep the camera alive,
//! so it may be dropped while they run.

use super::feed::{capture_loop, panic_message, panicked, Feed, LoopEnd, Shared};
use super::tracker::{TrackError, TrackStatus};
use crate::capture::{CaptureError, FrameSource, SourceSpec};
use crate::prop::Prop;
use crate::vision::segment::Prior;
use parking_lot::Mutex;
use std::sync::{Arc, Weak};
use std::time::Duration;

/// A camera that several trackers share ([`super::Tracker::on_camera`]).
#[derive(Clone)]
pub struct Camera {
    pub(crate) core: Arc<CameraCore>,
}

impl std::fmt::Debug for Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Camera")
            .field("source", &self.core.describe)
            .finish()
    }
}

/// Where the camera's source is.
enum Slot {
    /// A synthetic scene waiting for its props (made at the first start).
    Scene {
        spec: SourceSpec,
        members: Vec<(Arc<Prop>, Arc<Shared>)>,
    },
    /// Open, not capturing.
    Idle(Box<dyn FrameSource>),
    /// On the capture thread.
    Capturing,
    /// Lost with a capture thread that panicked or could not start.
    Broken(String),
}

struct Inner {
    slot: Slot,
    /// The trackers running on the camera now.
    running: Vec<Arc<Shared>>,
    /// Trackers opened on the camera so far (the next one's prop index in a scene).
    opened: usize,
}

pub(crate) struct CameraCore {
    inner: Mutex<Inner>,
    describe: String,
    /// Capture waits for every tracker (recordings, finite synthetic runs).
    lossless: bool,
    /// How long capture waits for a frame.
    timeout: Duration,
    /// The camera is a synthetic scene: trackers join only before its first start.
    scene: bool,
    /// Every tracker joined, with its prop, for [`Peers`].
    joined: Joined,
}

/// A tracker joined to a camera, weakly: one that goes away drops out.
struct Member {
    shared: Weak<Shared>,
    prop: Weak<Prop>,
    /// Its prop's radius, metres.
    radius_m: f32,
}

/// Every tracker joined to a camera.
type Joined = Arc<Mutex<Vec<Member>>>;

/// The trackers on one camera as each one's acquisition sees the others: where their props
/// are tracked now, so that a tracker acquiring its prop does not take another tracked prop
/// of similar colours and size for it. `Send + Sync`.
#[derive(Clone)]
pub(crate) struct Peers {
    all: Joined,
    me: Weak<Shared>,
}

/// The exclusion gate around another tracked prop, in its radii.
const PEER_GATE_RADII: f32 = 1.2;

impl Peers {
    /// Gates around the props the other trackers measure or coast on now (states not stale).
    pub(crate) fn tracked_elsewhere(&self) -> Vec<Prior> {
        let others: Vec<(Arc<Shared>, f32)> = {
            let all = self.all.lock();
            all.iter()
                .filter(|m| !Weak::ptr_eq(&m.shared, &self.me))
                .filter_map(|m| Some((m.shared.upgrade()?, m.radius_m)))
                .collect()
        };
        others
            .iter()
            .filter_map(|(sh, radius)| {
                let g = sh.latest.lock();
                let p = g.as_ref()?;
                let (valid, status, _) = p.seen();
                (valid || status == TrackStatus::Coasting).then(|| Prior {
                    position: p.state.position.into(),
                    gate_m: PEER_GATE_RADII * radius,
                })
            })
            .collect()
    }

    /// The props of the camera's other trackers, tracked or not, whose palettes claim what is
    /// theirs ([`crate::vision::segment::drop_rivals`]).
    pub(crate) fn rivals(&self) -> Vec<Arc<Prop>> {
        let all = self.all.lock();
        all.iter()
            .filter(|m| !Weak::ptr_eq(&m.shared, &self.me) && m.shared.strong_count() > 0)
            .filter_map(|m| m.prop.upgrade())
            .collect()
    }
}

/// Most trackers one camera feeds.
pub const MAX_TRACKERS_PER_CAMERA: usize = 8;

impl Camera {
    /// Opens the camera of `spec` (a synthetic one waits for its props: module doc); frames
    /// wait at most `timeout` each.
    pub fn open(spec: &SourceSpec, timeout: Duration) -> Result<Camera, TrackError> {
        let lossless = !spec.is_live();
        if let SourceSpec::Synthetic(o) = spec {
            let describe = format!("synthetic scene (seed {}, {} scene)", o.seed, o.scene);
            return Ok(Camera::with_slot(
                Slot::Scene {
                    spec: spec.clone(),
                    members: Vec::new(),
                },
                describe,
                lossless,
                timeout,
                true,
            ));
        }
        let source = spec.open_scene(&[])?;
        Ok(Camera::from_source(source, lossless, timeout))
    }

    /// A camera on an open `source`; `lossless`: capture waits for every tracker instead of
    /// dropping frames. A synthetic source's prop `k` is the `k`-th tracker's truth.
    pub fn from_source(source: Box<dyn FrameSource>, lossless: bool, timeout: Duration) -> Camera {
        let describe = source.describe();
        Camera::with_slot(Slot::Idle(source), describe, lossless, timeout, false)
    }

    fn with_slot(
        slot: Slot,
        describe: String,
        lossless: bool,
        timeout: Duration,
        scene: bool,
    ) -> Camera {
        Camera {
            core: Arc::new(CameraCore {
                inner: Mutex::new(Inner {
                    slot,
                    running: Vec::new(),
                    opened: 0,
                }),
                describe,
                lossless,
                timeout,
                scene,
                joined: Arc::new(Mutex::new(Vec::new())),
            }),
        }
    }

    /// A one-line description.
    pub fn describe(&self) -> &str {
        &self.core.describe
    }

    /// How many trackers run on the camera now.
    pub fn running(&self) -> usize {
        self.core.inner.lock().running.len()
    }
}

impl CameraCore {
    /// Registers a new tracker of `prop` (its state `sh`): a scene's next prop, or a further
    /// reader of an open camera (its truth, for a synthetic source, that source's prop of the
    /// same index). Returns its view of the camera's other trackers.
    pub(crate) fn join(&self, prop: &Arc<Prop>, sh: &Arc<Shared>) -> Result<Peers, TrackError> {
        let mut g = self.inner.lock();
        // Trackers alive now, not all ever opened: a prop enabled and disabled again and again
        // must not use the camera up.
        let alive = {
            let mut joined = self.joined.lock();
            joined.retain(|m| m.shared.strong_count() > 0);
            joined.len()
        };
        if alive >= MAX_TRACKERS_PER_CAMERA {
            return Err(TrackError::Invalid(format!(
                "a camera feeds at most {MAX_TRACKERS_PER_CAMERA} trackers at once"
            )));
        }
        let index = g.opened;
        match &mut g.slot {
            Slot::Scene { members, .. } => members.push((Arc::clone(prop), Arc::clone(sh))),
            _ if self.scene => {
                return Err(TrackError::State(
                    "this synthetic scene started with the props it had: open every tracker on \
                     a synthetic camera before starting any"
                        .into(),
                ))
            }
            Slot::Idle(source) => *sh.truth.lock() = source.trajectory_of(index),
            Slot::Capturing => {}
            Slot::Broken(why) => return Err(TrackError::Internal(why.clone())),
        }
        g.opened += 1;
        self.joined.lock().push(Member {
            shared: Arc::downgrade(sh),
            prop: Arc::downgrade(prop),
            radius_m: prop.manifest.radius_m,
        });
        Ok(Peers {
            all: Arc::clone(&self.joined),
            me: Arc::downgrade(sh),
        })
    }

    /// Forgets a tracker that goes away: a scene not made yet no longer renders its prop.
    pub(crate) fn leave(&self, sh: &Arc<Shared>) {
        let mut g = self.inner.lock();
        g.running.retain(|x| !Arc::ptr_eq(x, sh));
        if let Slot::Scene { members, .. } = &mut g.slot {
            members.retain(|(_, m)| !Arc::ptr_eq(m, sh));
        }
    }

    /// Starts feeding `sh` (its run begun): the scene is made and the capture thread started
    /// when they are not yet.
    pub(crate) fn attach(self: &Arc<Self>, sh: &Arc<Shared>) -> Result<(), TrackError> {
        let mut g = self.inner.lock();
        if g.running.len() >= MAX_TRACKERS_PER_CAMERA {
            return Err(TrackError::Invalid(format!(
                "a camera feeds at most {MAX_TRACKERS_PER_CAMERA} trackers"
            )));
        }
        let slot = std::mem::replace(&mut g.slot, Slot::Capturing);
        let source = match slot {
            Slot::Capturing => None,
            Slot::Idle(s) => Some(s),
            Slot::Broken(why) => {
                g.slot = Slot::Broken(why.clone());
                return Err(TrackError::Internal(why));
            }
            Slot::Scene { spec, members } => match make_scene(&spec, &members) {
                Ok(s) => Some(s),
                Err(e) => {
                    g.slot = Slot::Scene { spec, members };
                    return Err(e.into());
                }
            },
        };
        g.running.push(Arc::clone(sh));
        if let Some(source) = source {
            let core = Arc::clone(self);
            let spawned = std::thread::Builder::new()
                .name("vrprops-camera".into())
                .spawn(move || core.run(source));
            if let Err(e) = spawned {
                let m = format!("cannot start the camera's capture thread: {e}");
                g.running.clear();
                g.slot = Slot::Broken(m.clone());
                return Err(TrackError::Internal(m));
            }
        }
        Ok(())
    }

    /// Stops feeding `sh`; the capture thread ends when no tracker is left.
    pub(crate) fn detach(&self, sh: &Arc<Shared>) {
        self.inner.lock().running.retain(|x| !Arc::ptr_eq(x, sh));
    }

    /// The capture thread: the loop until no tracker is left or the source ends, then the
    /// source back in the slot (under the lock that `attach` takes, so a tracker that starts
    /// meanwhile is fed, never forgotten).
    fn run(self: Arc<Self>, mut source: Box<dyn FrameSource>) {
        loop {
            let end = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                capture_loop(&mut *source, &*self, self.timeout, self.lossless)
            }));
            let mut g = self.inner.lock();
            match end {
                Ok(LoopEnd::Stopped) if g.running.iter().any(|sh| !sh.stopping()) => continue,
                Ok(LoopEnd::Stopped) => {
                    g.slot = Slot::Idle(source);
                    return;
                }
                Ok(LoopEnd::Finished) => {
                    // A tracker that attached after the loop told the others is told too (it
                    // saw the camera capturing, so it started no thread of its own).
                    for sh in &g.running {
                        sh.end_capture();
                    }
                    g.slot = Slot::Idle(source);
                    return;
                }
                Err(p) => {
                    let m = panicked("camera", &panic_message(&*p));
                    for sh in g.running.drain(..) {
                        sh.fail(m.clone());
                        sh.end_capture();
                    }
                    g.slot = Slot::Broken(m);
                    return;
                }
            }
        }
    }
}

/// The synthetic source of a scene of `members`' props; tells each member its truth.
fn make_scene(
    spec: &SourceSpec,
    members: &[(Arc<Prop>, Arc<Shared>)],
) -> Result<Box<dyn FrameSource>, CaptureError> {
    let configs: Vec<_> = members.iter().map(|(p, _)| p.dataset_config()).collect();
    let props: Vec<_> = members
        .iter()
        .zip(&configs)
        .map(|((p, _), c)| (&p.mesh, c))
        .collect();
    let source = spec.open_scene(&props)?;
    for (k, (_, sh)) in members.iter().enumerate() {
        *sh.truth.lock() = source.trajectory_of(k);
    }
    Ok(source)
}

impl Feed for CameraCore {
    fn stopping(&self) -> bool {
        self.inner.lock().running.iter().all(|sh| sh.stopping())
    }

    fn each(&self, f: &mut dyn FnMut(&Shared)) {
        // A copy, so that a lossless wait on one tracker never holds the camera's lock.
        let running: Vec<Arc<Shared>> = self.inner.lock().running.clone();
        for sh in running.iter().filter(|sh| !sh.stopping()) {
            f(sh);
        }
    }
}
