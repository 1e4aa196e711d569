//! Training batches made ahead of the training step, so a GPU does not wait for the CPU.
//!
//! A feeder thread (`vrprops-feed`) assembles whole batches: the images as normalised
//! `[batch, 3, S, S]` f32 (CHW) and the targets as standardised `[batch, P]`, in the order of the
//! run (the epoch's permutation of a dataset, or the online sample indices in sequence), into a
//! bounded queue of [`QUEUE_BATCHES`]. Online, `producers` more threads render the samples
//! (`dataset::Generator::sample`) into a bounded channel of `4 * batch`, which the feeder puts
//! back into index order, so batches do not depend on the threads' timing. The curriculum's
//! rotation range is applied per epoch here too.
//!
//! Ownership: the feeder owns its source; dropping it stops and joins every thread it started
//! (draining the queues so no sender stays blocked), which takes at most one sample's rendering.

use super::{TrainConfig, TrainError};
use crate::dataset::{self, DatasetError, Generator, Scratch};
use crate::track::{image_to_chw, ParamLayout};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

/// Batches assembled ahead of the step: enough to cover a step's jitter, few enough that a
/// paper-preset batch queue (16 x 3 x 384 x 384 f32 = 28 MB each) stays small.
pub const QUEUE_BATCHES: usize = 3;

/// One batch: `x` `[batch, 3, S, S]` normalised (CHW), `y` `[batch, P]` standardised targets.
pub struct Batch {
    /// The images.
    pub x: Vec<f32>,
    /// The targets.
    pub y: Vec<f32>,
}

/// A dataset read into memory, with its training split.
pub struct Offline {
    /// `[k, S, S, 3]` RGB8.
    pub images: Vec<u8>,
    /// `[k, labels]` raw labels.
    pub raw: Vec<f32>,
    /// The training split's sample indices.
    pub train: Vec<usize>,
    /// The image side.
    pub size: usize,
}

/// Where the batches come from.
#[derive(Clone)]
pub enum Source {
    /// A dataset in memory.
    Offline(Arc<Offline>),
    /// Samples rendered online.
    Online(Arc<Generator>),
}

/// What turns a sample into a row of a batch.
#[derive(Clone)]
pub struct Rows {
    /// The target layout (with its statistics).
    pub layout: ParamLayout,
    /// The label names of the samples.
    pub label_names: Vec<String>,
    /// The camera the samples were rendered with.
    pub camera: crate::camera::Intrinsics,
}

impl Rows {
    fn push(
        &self,
        image: &[u8],
        labels: &[f32],
        size: usize,
        b: &mut Batch,
    ) -> Result<(), TrainError> {
        image_to_chw(image, size, &mut b.x).map_err(|e| TrainError::Invalid(e.to_string()))?;
        let mut t = self
            .layout
            .raw_targets(&self.label_names, labels, &self.camera)
            .map_err(TrainError::Invalid)?;
        self.layout.standardise(&mut t);
        b.y.extend(t);
        Ok(())
    }
}

/// Optimiser steps in one epoch.
pub fn steps_per_epoch(cfg: &TrainConfig, source: &Source) -> usize {
    match source {
        Source::Offline(o) => o.train.len() / cfg.batch,
        Source::Online(_) => cfg.epoch_samples / cfg.batch,
    }
}

/// The epoch's order of the training split (deterministic in the seed and the epoch).
pub fn permutation(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng = crate::rng::Rng::new(seed ^ 0x5348_5546, epoch as u64);
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.index(i + 1);
        p.swap(i, j);
    }
    p
}

/// The running feeder.
pub struct Feeder {
    rx: Receiver<Result<Batch, TrainError>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Feeder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            while !t.is_finished() {
                while self.rx.try_recv().is_ok() {}
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            let _ = t.join();
        }
    }
}

impl Feeder {
    /// Starts feeding the batches of epochs `first_epoch..=cfg.epochs`; online samples start at
    /// index `first_sample`.
    pub fn start(
        cfg: &TrainConfig,
        source: Source,
        rows: Rows,
        first_epoch: usize,
        first_sample: u64,
    ) -> Result<Feeder, TrainError> {
        let (tx, rx) = sync_channel(QUEUE_BATCHES);
        let stop = Arc::new(AtomicBool::new(false));
        let (cfg, flag) = (cfg.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("vrprops-feed".into())
            .spawn(move || {
                let mut send = |b: Result<Batch, TrainError>| {
                    !flag.load(Ordering::SeqCst) && tx.send(b).is_ok()
                };
                let r = match &source {
                    Source::Offline(o) => feed_offline(&cfg, o, &rows, first_epoch, &mut send),
                    Source::Online(g) => {
                        feed_online(&cfg, g, &rows, first_epoch, first_sample, &mut send)
                    }
                };
                if let Err(e) = r {
                    send(Err(e));
                }
            })
            .map_err(|e| TrainError::Invalid(format!("cannot start the batch feeder: {e}")))?;
        Ok(Feeder {
            rx,
            stop,
            thread: Some(thread),
        })
    }

    /// The next batch, waiting for it.
    pub fn next(&self) -> Result<Batch, TrainError> {
        self.rx
            .recv()
            .map_err(|_| TrainError::Invalid("the batch feeder stopped".into()))?
    }
}

fn empty_batch(cfg: &TrainConfig, p: usize) -> Batch {
    let s = cfg.net.input_size;
    Batch {
        x: Vec::with_capacity(cfg.batch * 3 * s * s),
        y: Vec::with_capacity(cfg.batch * p),
    }
}

/// Sends the batches of a dataset's epochs; stops early when `send` says so.
fn feed_offline(
    cfg: &TrainConfig,
    o: &Offline,
    rows: &Rows,
    first_epoch: usize,
    send: &mut dyn FnMut(Result<Batch, TrainError>) -> bool,
) -> Result<(), TrainError> {
    let (p, per, labels) = (
        rows.layout.len(),
        o.size * o.size * 3,
        rows.label_names.len(),
    );
    for epoch in first_epoch..=cfg.epochs {
        let order = permutation(o.train.len(), cfg.seed, epoch);
        for chunk in order.chunks_exact(cfg.batch) {
            let mut b = empty_batch(cfg, p);
            for &k in chunk {
                let i = o.train[k];
                rows.push(
                    &o.images[i * per..(i + 1) * per],
                    &o.raw[i * labels..(i + 1) * labels],
                    o.size,
                    &mut b,
                )?;
            }
            if !send(Ok(b)) {
                return Ok(());
            }
        }
    }
    Ok(())
}

/// Sends the batches of online epochs, each epoch's samples rendered with its curriculum range.
fn feed_online(
    cfg: &TrainConfig,
    g: &Arc<Generator>,
    rows: &Rows,
    first_epoch: usize,
    first_sample: u64,
    send: &mut dyn FnMut(Result<Batch, TrainError>) -> bool,
) -> Result<(), TrainError> {
    let steps = cfg.epoch_samples / cfg.batch;
    let size = cfg.net.input_size;
    let (mut angle, mut online) = (None, None::<Online>);
    let mut next = first_sample;
    for epoch in first_epoch..=cfg.epochs {
        let a = cfg.curriculum_angle(epoch, g.config().max_angle_deg);
        if angle != Some(a) {
            drop(online.take());
            online = Some(Online::start(
                epoch_generator(g, a)?,
                next,
                cfg.producers,
                4 * cfg.batch,
            ));
            angle = Some(a);
        }
        let on = online
            .as_mut()
            .ok_or_else(|| TrainError::Invalid("internal: no sample producers".into()))?;
        for _ in 0..steps {
            let mut b = empty_batch(cfg, rows.layout.len());
            for _ in 0..cfg.batch {
                let s = on.next()?;
                rows.push(&s.image, &s.labels, size, &mut b)?;
            }
            next = on.next;
            if !send(Ok(b)) {
                return Ok(());
            }
        }
    }
    Ok(())
}

/// The generator for a rotation range of `angle` degrees: `g` itself at its full range.
fn epoch_generator(g: &Arc<Generator>, angle: f32) -> Result<Arc<Generator>, TrainError> {
    if angle >= g.config().max_angle_deg {
        return Ok(g.clone());
    }
    let dc = dataset::DatasetConfig {
        max_angle_deg: angle,
        palette: Some(g.palette().clone()),
        ..g.config().clone()
    };
    Ok(Arc::new(Generator::new(g.mesh(), &dc, g.seed())?))
}

/// Online samples rendered by producer threads, handed out in index order.
struct Online {
    rx: Receiver<(u64, Result<dataset::Sample, DatasetError>)>,
    pending: std::collections::BTreeMap<u64, dataset::Sample>,
    next: u64,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Drop for Online {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // Drain so producers blocked on a full channel see the stop flag.
        for t in self.threads.drain(..) {
            while !t.is_finished() {
                while self.rx.try_recv().is_ok() {}
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            let _ = t.join();
        }
    }
}

impl Online {
    fn start(g: Arc<Generator>, first: u64, producers: usize, capacity: usize) -> Online {
        let (tx, rx) = sync_channel(capacity);
        let stop = Arc::new(AtomicBool::new(false));
        let counter = Arc::new(AtomicU64::new(first));
        let threads = (0..producers.max(1))
            .filter_map(|k| {
                let (g, tx, stop, counter) = (g.clone(), tx.clone(), stop.clone(), counter.clone());
                std::thread::Builder::new()
                    .name(format!("vrprops-render-{k}"))
                    .spawn(move || {
                        let mut s = Scratch::default();
                        while !stop.load(Ordering::SeqCst) {
                            let i = counter.fetch_add(1, Ordering::SeqCst);
                            let r = g.sample(i, &mut s);
                            if tx.send((i, r)).is_err() {
                                break;
                            }
                        }
                    })
                    .ok()
            })
            .collect();
        Online {
            rx,
            pending: Default::default(),
            next: first,
            stop,
            threads,
        }
    }

    /// The next sample in index order (deterministic whatever the producers' timing).
    fn next(&mut self) -> Result<dataset::Sample, TrainError> {
        loop {
            if let Some(s) = self.pending.remove(&self.next) {
                self.next += 1;
                return Ok(s);
            }
            let (i, r) = self
                .rx
                .recv()
                .map_err(|_| TrainError::Invalid("the sample producers stopped".into()))?;
            self.pending.insert(i, r?);
        }
    }
}
