//! The synthetic source: the prop rendered along a known smooth trajectory (ground truth for
//! every frame), with sensor-like colour noise and D435-like depth noise and dropouts.
//!
//! Trajectory at time `t = number / fps` (seconds), with phases drawn from the seed: the
//! centroid drifts on a Lissajous path around `(0, 0, 0.5)` m (±6 cm across, ±4 cm up and
//! down, ±8 cm in depth, kept inside the view); the rotation turns about a wandering axis at
//! about 30 degrees per second; each shape coefficient follows `1.6 sin(2 pi f_k t + phi_k)`
//! (s.d.) with `f_k = 0.15 + 0.05 k` Hz. Depth: the object's rendered depth plus noise of
//! `1 + 2 z^2` mm s.d. (z in metres), 2% dropouts (0), and a background wall at 1.5 m.
//!
//! Scenes ([`Scene`]): `studio` is the above; `room` films the prop in a seeded room
//! ([`super::scene`]: clutter, hands, changing light, camera and D435 depth artefacts) and
//! widens the sideways sweep to the border of the view plus 0.8 object radii at its extremes,
//! at 0.05 Hz, so the prop is partly out of view there; `wall:COLOUR` is the studio with a
//! plain wall of another colour. [`SyntheticOptions::away`] takes the
//! prop out of view for a while (it slides 0.8 m sideways in 0.2 s, stays away, and comes back
//! in 0.2 s).
//!
//! Several props ([`SyntheticSource::scene`]): prop `k` of `n` follows its own trajectory
//! (phases from the seed and `k`) in a lane `LANE_M` apart from its neighbours across the view,
//! swept at most `SCENE_SWEEP_M` either side, so that two props of a hand's size stay apart
//! (in the room too: its wide sweep is for one prop); the frame composites them by depth (the
//! nearer surface wins) before the depth noise, and in the room before the clutter, the hands
//! (all of the room's on the first prop, one on each other) and the camera. The room's clutter
//! takes the first prop's colours. One prop is exactly the single-prop source.

use super::scene::{Room, RoomFrameStats, Scene};
use super::{CaptureError, CaptureFrame, FrameSource, GroundTruth};
use crate::dataset::{DatasetConfig, Effect, Generator, Randomisation, Scratch};
use crate::math::{Quat, Vec3};
use crate::mesh::Mesh;
use crate::render::Pose;
use crate::rng::Rng;
use std::time::{Duration, Instant};

/// Settings of the synthetic source.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticOptions {
    /// Seed of the trajectory and the noise.
    pub seed: u64,
    /// Frames to produce (`None`: endless).
    pub frames: Option<u64>,
    /// Frame rate, frames per second.
    pub fps: f32,
    /// Deliver frames at the frame rate (sleeping), as a camera does; off: as fast as rendered.
    pub realtime: bool,
    /// Colour noise s.d., 8-bit sRGB steps (the studio scene; the room has its own camera
    /// model).
    pub noise: f32,
    /// Where the prop is filmed.
    pub scene: Scene,
    /// An interval during which the prop is out of view.
    pub away: Option<Away>,
}

/// The prop taken out of view: it leaves at `start_s` (seconds from the first frame), is fully
/// away for `duration_s`, and comes back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Away {
    /// When it starts to leave, seconds.
    pub start_s: f32,
    /// How long it stays fully out of view, seconds.
    pub duration_s: f32,
}

impl std::str::FromStr for Away {
    type Err = CaptureError;
    /// `START:DURATION`, seconds.
    fn from_str(s: &str) -> Result<Away, CaptureError> {
        let bad = || CaptureError::Invalid(format!("away '{s}': use START:DURATION in seconds"));
        let (a, b) = s.split_once(':').ok_or_else(bad)?;
        let (start_s, duration_s) = (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
        Away {
            start_s,
            duration_s,
        }
        .validated()
    }
}

impl Away {
    /// Checks that both times are finite and non-negative (and under a day).
    pub fn validated(self) -> Result<Away, CaptureError> {
        let ok = |v: f32| v.is_finite() && (0.0..=86_400.0).contains(&v);
        if ok(self.start_s) && ok(self.duration_s) {
            Ok(self)
        } else {
            Err(CaptureError::Invalid(format!(
                "away start {} s and duration {} s must be in [0, 86400]",
                self.start_s, self.duration_s
            )))
        }
    }

    /// Sideways offset of the prop at time `t`, metres (0 in view, 0.8 fully away).
    fn offset_m(&self, t: f32) -> f32 {
        let ramp = AWAY_RAMP_S;
        let smooth = |x: f32| {
            let x = x.clamp(0.0, 1.0);
            x * x * (3.0 - 2.0 * x)
        };
        let leave = smooth((t - self.start_s) / ramp);
        let back = smooth((t - self.start_s - ramp - self.duration_s) / ramp);
        AWAY_M * (leave - back)
    }
}

/// How long the prop takes to leave or come back, seconds.
const AWAY_RAMP_S: f32 = 0.2;
/// How far sideways the prop goes when away, metres.
const AWAY_M: f32 = 0.8;

impl Default for SyntheticOptions {
    fn default() -> Self {
        SyntheticOptions {
            seed: 0,
            frames: None,
            fps: 30.0,
            realtime: false,
            noise: 3.0,
            scene: Scene::Studio,
            away: None,
        }
    }
}

/// The known path of pose and shape (module doc): a pure function of the frame number.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    camera: crate::camera::Intrinsics,
    radius: f32,
    components: usize,
    fps: f32,
    phases: [f32; 16],
    /// The room's wide sweep.
    wide: bool,
    away: Option<Away>,
    /// Sideways offset of the lane's centre, metres (0 for a single prop).
    lane_m: f32,
    /// Largest sideways sweep either side of the lane's centre, metres.
    sweep_m: f32,
}

/// Most props one synthetic scene renders.
pub const MAX_SCENE_PROPS: usize = 4;
/// Distance between the lanes of a scene's props, metres.
const LANE_M: f32 = 0.24;
/// Sideways sweep either side of a lane in a scene of several props, metres.
const SCENE_SWEEP_M: f32 = 0.04;
/// Sideways sweep of a single prop, metres.
const SWEEP_M: f32 = 0.06;

/// One prop of the scene: its renderer, its path and its buffers.
struct Actor {
    generator: Generator,
    trajectory: Trajectory,
    scratch: Scratch,
}

/// Renders the props along their trajectories. Threading: `Send`, one user at a time.
pub struct SyntheticSource {
    /// At least one; the first is the source's own prop ([`FrameSource::trajectory`]).
    actors: Vec<Actor>,
    opt: SyntheticOptions,
    noise: DepthNoise,
    room: Option<Room>,
    room_stats: Option<RoomFrameStats>,
    next: u64,
    started: Option<Instant>,
}

impl std::fmt::Debug for SyntheticSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SyntheticSource")
            .field("opt", &self.opt)
            .field("next", &self.next)
            .finish()
    }
}

/// Wall distance behind the object, millimetres.
pub const WALL_MM: f32 = 1500.0;
/// Size of the table of normal samples (a power of two).
const NORMALS: usize = 1 << 16;
/// Depth dropout probability.
const DROPOUT: f64 = 0.02;

/// D435-like depth degradation: where `mask` is 0 the wall at [`WALL_MM`], then noise of
/// `1 + 2 z^2` mm s.d. (z in metres) and 2% dropouts (0). Threading: immutable, `Sync`.
#[derive(Debug, Clone)]
pub struct DepthNoise {
    /// N(0, 1) samples drawn once; per-pixel noise indexes them with a fast hash.
    normals: Vec<f32>,
}

pub use crate::camera::depth_sigma_mm;

impl DepthNoise {
    /// The table of normal samples, drawn from `rng`.
    pub fn new(rng: &mut Rng) -> DepthNoise {
        DepthNoise {
            normals: (0..NORMALS).map(|_| rng.normal()).collect(),
        }
    }

    /// Degrades `depth` (u16 mm, the rendered object) in place; `mask` (same length, extra
    /// entries ignored) marks the object. The per-pixel stream is seeded from `rng`: the same
    /// state, the same noise.
    pub fn apply(&self, depth: &mut [u16], mask: &[u8], rng: &mut Rng) {
        // xorshift64* per pixel.
        let mut x = rng.next_u64() | 1;
        let drop_below = (DROPOUT * u32::MAX as f64) as u32;
        for (d, &m) in depth.iter_mut().zip(mask) {
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            let h = x.wrapping_mul(0x2545_f491_4f6c_dd1d);
            let base = if m != 0 { f32::from(*d) } else { WALL_MM };
            let n = self.normals[(h >> 48) as usize & (NORMALS - 1)];
            *d = if (h as u32) < drop_below {
                0
            } else {
                (base + depth_sigma_mm(base / 1000.0) * n)
                    .round()
                    .clamp(1.0, 65535.0) as u16
            };
        }
    }
}

impl SyntheticSource {
    /// A source rendering `model` (a prop mesh with `pcK+`/`pcK-` pairs) with the camera,
    /// palette and crop of `config` (its randomisation is replaced by sensor noise only).
    pub fn new(
        model: &Mesh,
        config: &DatasetConfig,
        opt: SyntheticOptions,
    ) -> Result<SyntheticSource, CaptureError> {
        Self::scene(&[(model, config)], opt)
    }

    /// A source rendering every prop of `props` (each a mesh and its dataset config, as in
    /// [`SyntheticSource::new`]) in one scene, each along its own trajectory (module
    /// doc); the first prop's config gives the camera and the background. 1 to
    /// [`MAX_SCENE_PROPS`] props, all with the same camera.
    pub fn scene(
        props: &[(&Mesh, &DatasetConfig)],
        opt: SyntheticOptions,
    ) -> Result<SyntheticSource, CaptureError> {
        check_options(&opt)?;
        let n = props.len();
        if n == 0 || n > MAX_SCENE_PROPS {
            return Err(CaptureError::Invalid(format!(
                "a synthetic scene renders 1 to {MAX_SCENE_PROPS} props, not {n}"
            )));
        }
        let away = opt.away.map(Away::validated).transpose()?;
        let mut actors = Vec::with_capacity(n);
        let mut noise = None;
        for (k, &(model, config)) in props.iter().enumerate() {
            let generator = Generator::new(model, &studio_config(config, &opt), opt.seed)
                .map_err(|e| CaptureError::Invalid(e.to_string()))?;
            if let Some(first) = actors.first().map(|a: &Actor| a.generator.camera()) {
                if generator.camera() != first {
                    return Err(CaptureError::Invalid(format!(
                        "the props of one synthetic scene share its camera: prop {k}'s {:?} \
                         differs from {first:?}",
                        generator.camera()
                    )));
                }
            }
            // Prop 0 draws exactly what a single-prop source draws.
            let mut rng = Rng::new(opt.seed, u64::MAX - k as u64);
            let phases = std::array::from_fn(|_| rng.range(0.0, std::f32::consts::TAU));
            let (lane_m, sweep_m) = if n == 1 {
                (0.0, SWEEP_M)
            } else {
                (LANE_M * (k as f32 - (n - 1) as f32 / 2.0), SCENE_SWEEP_M)
            };
            let trajectory = Trajectory {
                camera: *generator.camera(),
                radius: generator.radius(),
                components: generator.components(),
                fps: opt.fps,
                phases,
                wide: opt.scene == Scene::Room && n == 1,
                away,
                lane_m,
                sweep_m,
            };
            if k == 0 {
                noise = Some(DepthNoise::new(&mut rng));
            }
            actors.push(Actor {
                generator,
                trajectory,
                scratch: Scratch::default(),
            });
        }
        let (Some(noise), Some(main)) = (noise, actors.first()) else {
            return Err(CaptureError::Invalid(
                "a synthetic scene without a prop".into(),
            ));
        };
        let room = (opt.scene == Scene::Room).then(|| {
            let colours: Vec<[u8; 3]> = main
                .generator
                .palette()
                .classes
                .iter()
                .map(|c| c.albedo)
                .collect();
            Room::new(main.generator.camera(), &colours, opt.seed)
        });
        Ok(SyntheticSource {
            actors,
            opt,
            noise,
            room,
            room_stats: None,
            next: 0,
            started: None,
        })
    }

    /// The state of the first prop at frame `number`.
    pub fn state(&self, number: u64) -> GroundTruth {
        self.actors[0].trajectory.state(number)
    }

    /// How many props the scene renders.
    pub fn props(&self) -> usize {
        self.actors.len()
    }

    /// The scene with prop `index` alone, on the path it has in the scene: the baseline of a
    /// prop tracked among others. Its ground truth is [`FrameSource::trajectory`].
    pub fn keep_only(mut self, index: usize) -> Result<SyntheticSource, CaptureError> {
        if index >= self.actors.len() {
            return Err(CaptureError::Invalid(format!(
                "prop {index} of a scene of {}",
                self.actors.len()
            )));
        }
        self.actors.swap(0, index);
        self.actors.truncate(1);
        Ok(self)
    }

    /// What the room did to the last frame (`None` in the studio).
    pub fn last_room_stats(&self) -> Option<RoomFrameStats> {
        self.room_stats
    }

    /// The studio frame of `number`: every prop rendered with sensor noise at its state,
    /// composited by depth (the nearer surface wins), then the wall and [`DepthNoise`].
    fn studio_frame(
        &mut self,
        number: u64,
        rng: &mut Rng,
    ) -> Result<(Vec<u8>, Vec<u16>), CaptureError> {
        let mut out: Option<(Vec<u8>, Vec<u16>, Vec<u8>)> = None;
        for actor in &mut self.actors {
            let gt = actor.trajectory.state(number);
            let pose = Pose {
                rotation: gt.rotation,
                translation: gt.translation,
            };
            actor
                .generator
                .render_frame(&gt.coefficients, &pose, rng, &mut actor.scratch)
                .map_err(|e| CaptureError::Invalid(e.to_string()))?;
            let f = actor
                .scratch
                .frame()
                .ok_or_else(|| CaptureError::Invalid("no frame rendered".into()))?;
            match &mut out {
                None => out = Some((f.rgb.clone(), f.depth.clone(), f.mask.clone())),
                Some((rgb, depth, mask)) => composite(f, rgb, depth, mask, None),
            }
        }
        let (rgb, mut depth, mask) =
            out.ok_or_else(|| CaptureError::Invalid("a synthetic scene without a prop".into()))?;
        self.noise.apply(&mut depth, &mask, rng);
        Ok((rgb, depth))
    }

    /// The room frame of `number`: every prop lit and rendered at its state, composited by
    /// depth into the first prop's frame (the nearer surface wins), then the room's clutter,
    /// hands, light and camera ([`Room::compose`]).
    fn room_frame(
        &mut self,
        number: u64,
        rng: &mut Rng,
    ) -> Result<(Vec<u8>, Vec<u16>), CaptureError> {
        let Some(room) = &self.room else {
            return Err(CaptureError::Invalid("the room scene has no room".into()));
        };
        let t = number as f32 / self.opt.fps;
        let options = room.render_options(t);
        let mut motions = Vec::with_capacity(self.actors.len());
        for actor in &mut self.actors {
            let gt = actor.trajectory.state(number);
            let pose = Pose {
                rotation: gt.rotation,
                translation: gt.translation,
            };
            let cam = *actor.generator.camera();
            actor
                .generator
                .render_lit(&gt.coefficients, &pose, &options, &mut actor.scratch)
                .map_err(|e| CaptureError::Invalid(e.to_string()))?;
            let before = actor.trajectory.state(number.saturating_sub(1)).translation;
            motions.push(match (cam.project(&gt.translation), cam.project(&before)) {
                (Some(a), Some(b)) => a - b,
                _ => crate::math::Vec2::zeros(),
            });
        }
        let no_frame = || CaptureError::Invalid("no frame rendered".into());
        let (first, others) = self.actors.split_first_mut().ok_or_else(no_frame)?;
        let f = first.scratch.frame_mut().ok_or_else(no_frame)?;
        let w = f.width as usize;
        let mut owner: Vec<u8> = f.mask.iter().map(|&m| u8::from(m != 0)).collect();
        for (k, actor) in others.iter().enumerate() {
            let g = actor.scratch.frame().ok_or_else(no_frame)?;
            // Prop numbers fit a byte: a scene has at most MAX_SCENE_PROPS.
            let id = u8::try_from(k + 2)
                .map_err(|_| CaptureError::Invalid(format!("a room of {} props", k + 2)))?;
            composite(
                g,
                &mut f.rgb,
                &mut f.depth,
                &mut f.mask,
                Some((&mut owner, id)),
            );
        }
        let held = super::scene::held_props(&owner, w, &motions);
        let (rgb, depth, stats) = room.compose(f, t, &held, rng)?;
        self.room_stats = Some(stats);
        Ok((rgb, depth))
    }
}

/// Checks the rate and the noise.
fn check_options(opt: &SyntheticOptions) -> Result<(), CaptureError> {
    if !(opt.fps.is_finite() && opt.fps > 0.0 && opt.fps <= 1000.0) {
        return Err(CaptureError::Invalid(format!(
            "fps {} must be in (0, 1000]",
            opt.fps
        )));
    }
    if !(opt.noise.is_finite() && (0.0..=64.0).contains(&opt.noise)) {
        return Err(CaptureError::Invalid(format!(
            "noise {} must be in [0, 64]",
            opt.noise
        )));
    }
    Ok(())
}

/// `config` with its randomisation replaced by the source's sensor noise (and a plain wall's
/// colour).
fn studio_config(config: &DatasetConfig, opt: &SyntheticOptions) -> DatasetConfig {
    DatasetConfig {
        randomise: Randomisation {
            noise_sigma: Effect {
                probability: if opt.noise > 0.0 { 1.0 } else { 0.0 },
                min: opt.noise,
                max: opt.noise,
            },
            background: match opt.scene {
                Scene::Wall(c) => c,
                _ => config.randomise.background,
            },
            ..Randomisation::none()
        },
        ..config.clone()
    }
}

/// Puts the object pixels of `f` that are nearer than what `rgb`/`depth`/`mask` hold (or where
/// they hold no object) over them.
fn composite(
    f: &crate::render::Frame,
    rgb: &mut [u8],
    depth: &mut [u16],
    mask: &mut [u8],
    mut owner: Option<(&mut [u8], u8)>,
) {
    for (i, (&m, &d)) in f.mask.iter().zip(&f.depth).enumerate() {
        let Some(here) = depth.get(i).copied() else {
            break;
        };
        if m != 0 && (mask.get(i) == Some(&0) || d < here) {
            depth[i] = d;
            if let Some(x) = mask.get_mut(i) {
                *x = m;
            }
            if let Some((o, id)) = owner.as_mut() {
                if let Some(x) = o.get_mut(i) {
                    *x = *id;
                }
            }
            if let (Some(dst), Some(src)) =
                (rgb.get_mut(3 * i..3 * i + 3), f.rgb.get(3 * i..3 * i + 3))
            {
                dst.copy_from_slice(src);
            }
        }
    }
}

impl Trajectory {
    /// The state at frame `number`.
    pub fn state(&self, number: u64) -> GroundTruth {
        let t = number as f32 / self.fps;
        let ph = &self.phases;
        let tau = std::f32::consts::TAU;
        let cam = &self.camera;
        let r = self.radius;
        // Keep the bounding sphere in view at the nearest depth of the path.
        let z = 0.5 + 0.08 * (tau * 0.05 * t + ph[2]).sin();
        let half_w = ((cam.width as f32 / 2.0 - 12.0) * z / cam.fx - r).max(0.0);
        let half_h = ((cam.height as f32 / 2.0 - 12.0) * z / cam.fy - r).max(0.0);
        let cx = (cam.width as f32 / 2.0 - cam.cx) * z / cam.fx;
        let cy = (cam.height as f32 / 2.0 - cam.cy) * z / cam.fy;
        let x = if self.wide {
            cx + (half_w + 0.8 * r) * (tau * 0.05 * t + ph[0]).sin()
        } else {
            let sweep = self.sweep_m.min((half_w - self.lane_m.abs()).max(0.0));
            cx + self.lane_m + sweep * (tau * 0.11 * t + ph[0]).sin()
        } + self.away.map_or(0.0, |a| a.offset_m(t));
        let y = cy + (0.04f32).min(half_h) * (tau * 0.07 * t + ph[1]).sin();
        let q0 = Quat::from_euler_angles(ph[3], ph[4] / 2.0, ph[5]);
        let axis = nalgebra::Unit::new_normalize(Vec3::new(
            (0.13 * t + ph[6]).sin(),
            (0.17 * t + ph[7]).cos(),
            0.5 * (0.11 * t + ph[8]).sin(),
        ));
        let spin = Quat::from_axis_angle(&nalgebra::Vector3::y_axis(), 0.5 * t)
            * Quat::from_axis_angle(&axis, 0.4 * (0.3 * t).sin());
        let mut q = spin * q0;
        if q.w < 0.0 {
            q = Quat::from_quaternion(-q.into_inner());
        }
        let coefficients: Vec<f32> = (0..self.components)
            .map(|k| 1.6 * (tau * (0.15 + 0.05 * k as f32) * t + ph[9 + k % 7]).sin())
            .collect();
        let weights = coefficients
            .iter()
            .flat_map(|&a| {
                let (p, m) = crate::blendshape::pair_weights(f64::from(a));
                [p as f32, m as f32]
            })
            .collect();
        let translation = Vec3::new(x, y, z);
        let px = cam.project(&translation);
        let in_view = px.is_some_and(|p| cam.contains(&p));
        // Some of the bounding sphere in the image: the centroid within its projected radius
        // of the frame.
        let visible = px.is_some_and(|p| {
            let m = cam.fx * r / z.max(1e-3);
            p.x > -m && p.y > -m && p.x < cam.width as f32 + m && p.y < cam.height as f32 + m
        });
        GroundTruth {
            rotation: q,
            translation,
            coefficients,
            weights,
            in_view,
            visible,
        }
    }
}

impl FrameSource for SyntheticSource {
    fn next_frame(&mut self, timeout: Duration) -> Result<CaptureFrame, CaptureError> {
        let number = self.next;
        if self.opt.frames.is_some_and(|n| number >= n) {
            return Err(CaptureError::EndOfStream(number));
        }
        // Paced as a camera, but never waiting past `timeout` (a slow rate must not make a
        // stop wait): a frame not due by then is a timeout, as a camera's would be.
        if self.opt.realtime {
            let start = *self.started.get_or_insert_with(Instant::now);
            let due = Duration::from_secs_f64(number as f64 / f64::from(self.opt.fps));
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                if wait > timeout {
                    std::thread::sleep(timeout);
                    return Err(CaptureError::Timeout(timeout));
                }
            }
        }
        let mut rng = Rng::new(self.opt.seed, number);
        let (rgb, depth) = if self.room.is_some() {
            self.room_frame(number, &mut rng)?
        } else {
            self.studio_frame(number, &mut rng)?
        };
        let cam = *self.actors[0].generator.camera();
        let frame = CaptureFrame {
            width: cam.width,
            height: cam.height,
            rgb,
            depth,
            depth_scale: 0.001,
            intrinsics: cam,
            timestamp_s: number as f64 / f64::from(self.opt.fps),
            number,
        };
        self.next += 1;
        if let Some(start) = self.started.filter(|_| self.opt.realtime) {
            let due = Duration::from_secs_f64(frame.timestamp_s);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait.min(timeout));
            }
        }
        Ok(frame)
    }

    fn fps(&self) -> f32 {
        self.opt.fps
    }

    fn describe(&self) -> String {
        let props = match self.actors.len() {
            1 => String::new(),
            n => format!(", {n} props"),
        };
        format!(
            "synthetic (seed {}, {} scene{props}, {} fps, {})",
            self.opt.seed,
            self.opt.scene,
            self.opt.fps,
            self.opt
                .frames
                .map_or("endless".to_string(), |n| format!("{n} frames"))
        )
    }

    fn ground_truth(&self, number: u64) -> Option<GroundTruth> {
        Some(self.state(number))
    }

    fn trajectory(&self) -> Option<Trajectory> {
        self.trajectory_of(0)
    }

    fn trajectory_of(&self, index: usize) -> Option<Trajectory> {
        self.actors.get(index).map(|a| a.trajectory.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_follow_the_trajectory_and_stay_in_view() {
        let m = crate::mesh::demo::DemoObject::Box.mesh();
        let mut s = SyntheticSource::new(
            &m,
            &DatasetConfig::default(),
            SyntheticOptions {
                frames: Some(3),
                ..Default::default()
            },
        )
        .unwrap();
        for i in 0..3 {
            let f = s.next_frame(Duration::from_secs(1)).unwrap();
            f.validate().unwrap();
            assert_eq!(f.number, i);
            let gt = s.ground_truth(i).unwrap();
            // The depth at the projected centroid is the surface in front of it: a little
            // nearer than the centroid, never the wall.
            let px = f.intrinsics.project(&gt.translation).unwrap();
            let d = f.depth[px.y as usize * f.width as usize + px.x as usize];
            assert!(d == 0 || (f32::from(d) / 1000.0) < gt.translation.z, "{d}");
        }
        assert_eq!(
            s.next_frame(Duration::from_secs(1)),
            Err(CaptureError::EndOfStream(3))
        );
        // The trajectory is smooth: under 3 degrees and 1 cm per frame at 30 fps.
        for i in 0..100 {
            let (a, b) = (s.state(i), s.state(i + 1));
            assert!(a.rotation.angle_to(&b.rotation).to_degrees() < 3.0);
            assert!((a.translation - b.translation).norm() < 0.01);
        }
    }
}
