//! The synthetic source: the prop rendered along a known smooth trajectory (ground truth for
//! every frame), with sensor-like colour noise and D435-like depth noise and dropouts.
//!
//! Trajectory at time `t = number / fps` (seconds), with phases drawn from the seed: the
//! centroid drifts on a Lissajous path around `(0, 0, 0.5)` m (±6 cm across, ±4 cm up and
//! down, ±8 cm in depth, kept inside the view); the rotation turns about a wandering axis at
//! about 30 degrees per second; each shape coefficient follows `1.6 sin(2 pi f_k t + phi_k)`
//! (s.d.) with `f_k = 0.15 + 0.05 k` Hz. Depth: the object's rendered depth plus noise of
//! `1 + 2 z^2` mm s.d. (z in metres), 2% dropouts (0), and a background wall at 1.5 m.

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
    /// Colour noise s.d., 8-bit sRGB steps.
    pub noise: f32,
}

impl Default for SyntheticOptions {
    fn default() -> Self {
        SyntheticOptions {
            seed: 0,
            frames: None,
            fps: 30.0,
            realtime: false,
            noise: 3.0,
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
}

/// Renders the prop along the trajectory. Threading: `Send`, one user at a time.
pub struct SyntheticSource {
    generator: Generator,
    opt: SyntheticOptions,
    trajectory: Trajectory,
    scratch: Scratch,
    noise: DepthNoise,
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

/// The s.d. of the D435-like depth noise at distance `z` metres, millimetres: `1 + 2 z^2`.
pub fn depth_sigma_mm(z: f32) -> f32 {
    1.0 + 2.0 * z * z
}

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
        let cfg = DatasetConfig {
            randomise: Randomisation {
                noise_sigma: Effect {
                    probability: if opt.noise > 0.0 { 1.0 } else { 0.0 },
                    min: opt.noise,
                    max: opt.noise,
                },
                background: config.randomise.background,
                ..Randomisation::none()
            },
            ..config.clone()
        };
        let generator = Generator::new(model, &cfg, opt.seed)
            .map_err(|e| CaptureError::Invalid(e.to_string()))?;
        let mut rng = Rng::new(opt.seed, u64::MAX);
        let phases = std::array::from_fn(|_| rng.range(0.0, std::f32::consts::TAU));
        let trajectory = Trajectory {
            camera: *generator.camera(),
            radius: generator.radius(),
            components: generator.components(),
            fps: opt.fps,
            phases,
        };
        let noise = DepthNoise::new(&mut rng);
        Ok(SyntheticSource {
            generator,
            opt,
            trajectory,
            noise,
            scratch: Scratch::default(),
            next: 0,
            started: None,
        })
    }

    /// The state at frame `number`.
    pub fn state(&self, number: u64) -> GroundTruth {
        self.trajectory.state(number)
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
        let x = cx + (0.06f32).min(half_w) * (tau * 0.11 * t + ph[0]).sin();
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
        GroundTruth {
            rotation: q,
            translation: Vec3::new(x, y, z),
            coefficients,
            weights,
        }
    }
}

impl FrameSource for SyntheticSource {
    fn next_frame(&mut self, _timeout: Duration) -> Result<CaptureFrame, CaptureError> {
        let number = self.next;
        if self.opt.frames.is_some_and(|n| number >= n) {
            return Err(CaptureError::EndOfStream(number));
        }
        let gt = self.state(number);
        let pose = Pose {
            rotation: gt.rotation,
            translation: gt.translation,
        };
        let mut rng = Rng::new(self.opt.seed, number);
        self.generator
            .render_frame(&gt.coefficients, &pose, &mut rng, &mut self.scratch)
            .map_err(|e| CaptureError::Invalid(e.to_string()))?;
        let f = self
            .scratch
            .frame()
            .ok_or_else(|| CaptureError::Invalid("no frame rendered".into()))?;
        let mut depth = f.depth.clone();
        self.noise.apply(&mut depth, &f.mask, &mut rng);
        let frame = CaptureFrame {
            width: f.width,
            height: f.height,
            rgb: f.rgb.clone(),
            depth,
            depth_scale: 0.001,
            intrinsics: *self.generator.camera(),
            timestamp_s: number as f64 / f64::from(self.opt.fps),
            number,
        };
        self.next += 1;
        if self.opt.realtime {
            let start = *self.started.get_or_insert_with(Instant::now);
            let due = Duration::from_secs_f64(frame.timestamp_s);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        Ok(frame)
    }

    fn fps(&self) -> f32 {
        self.opt.fps
    }

    fn describe(&self) -> String {
        format!(
            "synthetic (seed {}, {} fps, {})",
            self.opt.seed,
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
        Some(self.trajectory.clone())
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
