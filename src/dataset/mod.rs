//! The synthetic training set (the paper's Algorithm 2, with domain randomisation): random pose
//! and shape, rendered as the D435 sees it, degraded like a real frame, and preprocessed by the
//! shared [`crate::vision::preprocess`] so that training sees what tracking will see.
//!
//! Sampling (per sample `i`, ChaCha8 stream `i` of the seed: the same seed gives the same bytes
//! whatever the thread count, chunking or sharding):
//! - shape: one coefficient `a_k` per PCA component in standard deviations, from which the
//!   blend weights follow (`w+ = clamp(a/2, 0, 1)`, `w- = clamp(-a/2, 0, 1)`, docs/design.md).
//!   Default [`ShapeSampling::Gaussian`]: `a ~ N(0, widen^2)` clipped to `[-2, 2]`. By
//!   construction of the PCA the FEM samples' coefficients have unit variance per component and
//!   concentrate near 0, so this covers what the FEM produced, widened (default 1.25) so that the
//!   tails are seen too. [`ShapeSampling::Uniform`] (`a ~ U(-2, 2)`) spends as many samples on
//!   the extreme shapes as on common ones, closer to the paper's uniform weights.
//! - rotation: uniform on SO(3) (Shoemake) by default; the paper's independent uniform Euler
//!   angles as an option (not uniform: it over-samples some orientations).
//! - position: uniform over the part of the camera frustum, between `near` and `far` (depth of
//!   the object's centroid, metres), where the object's bounding sphere is fully in view with a
//!   margin: depth by rejection with density proportional to the allowed cross-section, then
//!   uniform in the image.
//!
//! Labels per sample (`labels.npy` `[K, P]`, names in `meta.json`): the coefficients `a1..aC`,
//! the weights `pc1+, pc1-, ...`, the quaternion `qx qy qz qw` (w >= 0), the row-major rotation
//! `r00..r22`, the translation `tx ty tz` (metres, camera frame), the crop centre `crop_u crop_v`
//! and side `crop_side` (pixels of the full frame) and `visible`, the share of the object's
//! pixels not hidden by an occluder.

pub mod augment;
pub mod writer;

pub use augment::{Effect, Randomisation};
pub use writer::{
    merge, preview_sheet, read_dataset, write_dataset, Dataset, DatasetMeta, Shard, WriteReport,
};

use crate::camera::Intrinsics;
use crate::math::{Quat, Vec3};
use crate::mesh::Mesh;
use crate::render::{self, Frame, Pose, RenderOptions};
use crate::rng::Rng;
use crate::vision::{self, Classifier, CropRule, Paint, Palette};
use serde::{Deserialize, Serialize};

/// Errors of dataset generation.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// Settings or inputs that cannot be used.
    #[error("dataset: {0}")]
    Invalid(String),
    /// A file could not be read or written.
    #[error("dataset: '{path}': {source} (check the path, permissions and free space)")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A dataset file is not what it should be.
    #[error("dataset: '{path}': {message}")]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong and what to do.
        message: String,
    },
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] render::RenderError),
    /// Preprocessing failed.
    #[error(transparent)]
    Vision(#[from] vision::VisionError),
    /// An array file failed.
    #[error(transparent)]
    Npy(#[from] crate::npy::NpyError),
}

/// How rotations are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RotationSampling {
    /// Uniform on SO(3).
    Uniform,
    /// The paper's independent uniform Euler angles (x, y, z in `[-pi, pi)`), not uniform.
    Euler,
}

/// How shape coefficients are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeSampling {
    /// `N(0, widen^2)` per component, clipped to `[-2, 2]` s.d. (default).
    Gaussian,
    /// `U(-2, 2)` per component.
    Uniform,
}

/// The network input side of the default (compact) training preset, pixels: the dataset's
/// default, so that `vrprops dataset` then `vrprops train --dataset` agree out of the box.
pub const DEFAULT_INPUT_SIZE: u32 = 96;

/// Settings of a dataset (`dataset.toml`; every key optional, defaults below).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// Network input side, pixels (default [`DEFAULT_INPUT_SIZE`], the compact preset's; `vrprops
    /// build` sets it from its preset).
    pub input_size: u32,
    /// Crop rule (default adaptive, 1.3 x the mask's larger extent).
    pub crop: CropRule,
    /// How object pixels are painted (default `flat`, the paper's flattening; `shaded` keeps
    /// the shading).
    pub paint: Paint,
    /// Nearest depth of the object's centroid, metres (default 0.3).
    pub near: f32,
    /// Farthest depth, metres (default 0.8).
    pub far: f32,
    /// Margin kept between the object's bounding circle and the image border, pixels (8).
    pub margin_px: f32,
    /// Rotation sampling (default uniform).
    pub rotation: RotationSampling,
    /// Largest rotation angle from the model's own orientation, degrees (default 180: all of
    /// SO(3)). Below 180, uniform rotations only: axis uniform on the sphere, angle
    /// `max * cbrt(u)` (rotation vectors uniform in a ball), for curricula and diagnostics.
    pub max_angle_deg: f32,
    /// Shape sampling (default gaussian).
    pub shape: ShapeSampling,
    /// Standard deviation of the gaussian shape sampling, in PCA s.d. (default 1.25).
    pub widen: f32,
    /// Domain randomisation.
    pub randomise: Randomisation,
    /// The palette; `None` calibrates one from the model's texture or colours.
    pub palette: Option<Palette>,
    /// The camera; `None`: the D435 colour stream at 848x480.
    pub intrinsics: Option<Intrinsics>,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            input_size: DEFAULT_INPUT_SIZE,
            crop: CropRule::Adaptive(1.3),
            paint: Paint::Flat,
            near: 0.3,
            far: 0.8,
            margin_px: 8.0,
            rotation: RotationSampling::Uniform,
            max_angle_deg: 180.0,
            shape: ShapeSampling::Gaussian,
            widen: 1.25,
            randomise: Randomisation::default(),
            palette: None,
            intrinsics: None,
        }
    }
}

impl DatasetConfig {
    /// Reads a TOML config; errors name the file, line and column.
    pub fn from_toml(path: &std::path::Path) -> Result<DatasetConfig, DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| {
            let at = e
                .span()
                .map(|s| {
                    let line = text[..s.start].matches('\n').count() + 1;
                    format!("line {line}: ")
                })
                .unwrap_or_default();
            DatasetError::Format {
                path: path.to_path_buf(),
                message: format!("{at}{}", e.message()),
            }
        })
    }

    fn validate(&self) -> Result<(), DatasetError> {
        let bad = |m: String| Err(DatasetError::Invalid(m));
        if !(8..=1024).contains(&self.input_size) {
            return bad(format!(
                "input_size {} must be in 8..=1024",
                self.input_size
            ));
        }
        if !(self.near.is_finite()
            && self.far.is_finite()
            && self.near > 0.05
            && self.near < self.far)
        {
            return bad(format!(
                "near {} and far {} must satisfy 0.05 < near < far",
                self.near, self.far
            ));
        }
        if !(self.widen.is_finite() && self.widen > 0.0 && self.widen <= 4.0) {
            return bad(format!("widen {} must be in (0, 4]", self.widen));
        }
        if !(self.max_angle_deg.is_finite()
            && self.max_angle_deg > 0.0
            && self.max_angle_deg <= 180.0)
        {
            return bad(format!(
                "max_angle_deg {} must be in (0, 180]",
                self.max_angle_deg
            ));
        }
        if self.max_angle_deg < 180.0 && self.rotation == RotationSampling::Euler {
            return bad("max_angle_deg applies to rotation = \"uniform\" only".into());
        }
        if !(self.margin_px.is_finite() && self.margin_px >= 0.0) {
            return bad(format!("margin_px {} must be >= 0", self.margin_px));
        }
        self.randomise.validate().map_err(DatasetError::Invalid)
    }
}

/// One generated sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Its index in the dataset.
    pub index: u64,
    /// The preprocessed network input, `input_size^2 x 3` RGB8.
    pub image: Vec<u8>,
    /// The labels, [`Generator::parameter_names`] order.
    pub labels: Vec<f32>,
    /// `tx ty tz r00 .. r22`.
    pub pose: [f32; 12],
}

/// Per-thread buffers of a [`Generator`].
#[derive(Debug, Default)]
pub struct Scratch {
    frame: Option<Frame>,
    zbuf: Vec<f32>,
}

impl Scratch {
    /// The last rendered frame, for callers that degrade it themselves.
    pub fn frame_mut(&mut self) -> Option<&mut Frame> {
        self.frame.as_mut()
    }

    /// The last rendered and degraded frame (what [`Generator::sample`] preprocessed).
    pub fn frame(&self) -> Option<&Frame> {
        self.frame.as_ref()
    }
}

/// Makes samples of one model. Threading: immutable, `Sync`; give each thread its own
/// [`Scratch`].
#[derive(Debug)]
pub struct Generator {
    mesh: Mesh,
    config: DatasetConfig,
    classifier: Classifier,
    camera: Intrinsics,
    components: usize,
    seed: u64,
    /// Largest distance of a vertex from the centroid over the extreme shapes, metres.
    radius: f32,
    names: Vec<String>,
}

/// Sample attempts before giving up (the object hidden by an occluder, say).
const ATTEMPTS: u64 = 16;

impl Generator {
    /// A generator for `model` (a mean mesh with morph targets `pc1+`, `pc1-`, ... as written
    /// by the blendshape stage; a rigid prop has none). The model is recentred on its vertex
    /// centroid: poses refer to that origin (docs/design.md).
    pub fn new(model: &Mesh, config: &DatasetConfig, seed: u64) -> Result<Generator, DatasetError> {
        config.validate()?;
        model
            .validate()
            .map_err(|e| DatasetError::Invalid(format!("the model: {e}")))?;
        let t = &model.morph_targets;
        if t.len() % 2 != 0 {
            return Err(DatasetError::Invalid(format!(
                "the model has {} morph targets: expected pairs pc1+, pc1-, ... from `vrprops blendshapes`",
                t.len()
            )));
        }
        for (k, pair) in t.chunks_exact(2).enumerate() {
            let (p, m) = (format!("pc{}+", k + 1), format!("pc{}-", k + 1));
            if pair[0].name != p || pair[1].name != m {
                return Err(DatasetError::Invalid(format!(
                    "morph targets {} and {} are named '{}' and '{}', expected '{p}' and '{m}'",
                    2 * k,
                    2 * k + 1,
                    pair[0].name,
                    pair[1].name
                )));
            }
        }
        let components = t.len() / 2;
        let mut mesh = model.clone();
        let n = mesh.positions.len() as f32;
        let c = mesh.positions.iter().fold(Vec3::zeros(), |a, p| a + p) / n;
        mesh.translate(-c);
        let mut radius = 0f32;
        for p in &mesh.positions {
            radius = radius.max(p.norm());
        }
        // The extreme shapes: each target at full weight.
        for tgt in &mesh.morph_targets {
            for (p, d) in mesh.positions.iter().zip(&tgt.deltas) {
                radius = radius.max((p + d).norm());
            }
        }
        let palette = match &config.palette {
            Some(p) => p.clone(),
            None => {
                vision::calibrate_from_mesh(
                    &mesh,
                    &vision::CalibrateOptions {
                        background: config.randomise.background,
                        ..Default::default()
                    },
                )?
                .palette
            }
        };
        let classifier = Classifier::new(&palette).map_err(vision::VisionError::Palette)?;
        let camera = config.intrinsics.unwrap_or_else(Intrinsics::d435_colour);
        camera
            .validate()
            .map_err(|e| DatasetError::Invalid(e.to_string()))?;
        let mut names: Vec<String> = (1..=components).map(|k| format!("a{k}")).collect();
        names.extend(t.iter().map(|t| t.name.clone()));
        for s in [
            "qx",
            "qy",
            "qz",
            "qw",
            "r00",
            "r01",
            "r02",
            "r10",
            "r11",
            "r12",
            "r20",
            "r21",
            "r22",
            "tx",
            "ty",
            "tz",
            "crop_u",
            "crop_v",
            "crop_side",
            "visible",
        ] {
            names.push(s.into());
        }
        let g = Generator {
            mesh,
            config: config.clone(),
            classifier,
            camera,
            components,
            seed,
            radius,
            names,
        };
        // Fail now, not in sample 1000, when the object cannot fit in view.
        g.max_area_depth()?;
        Ok(g)
    }

    /// Label names, `labels.npy` column order.
    pub fn parameter_names(&self) -> &[String] {
        &self.names
    }

    /// Number of PCA components (blendshape pairs).
    pub fn components(&self) -> usize {
        self.components
    }

    /// The palette used.
    pub fn palette(&self) -> &Palette {
        self.classifier.palette()
    }

    /// The classifier used.
    pub fn classifier(&self) -> &Classifier {
        &self.classifier
    }

    /// The camera.
    pub fn camera(&self) -> &Intrinsics {
        &self.camera
    }

    /// The configuration.
    pub fn config(&self) -> &DatasetConfig {
        &self.config
    }

    /// The recentred model that is rendered.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Allowed cross-section (m^2) at depth `z`, where the bounding circle fits with the margin.
    fn area_at(&self, z: f32) -> f32 {
        let k = &self.camera;
        let rx = k.fx * self.radius / z + self.config.margin_px;
        let ry = k.fy * self.radius / z + self.config.margin_px;
        let wx = (k.width as f32 - 2.0 * rx).max(0.0);
        let wy = (k.height as f32 - 2.0 * ry).max(0.0);
        wx * wy * (z / k.fx) * (z / k.fy)
    }

    fn max_area_depth(&self) -> Result<f32, DatasetError> {
        let (n, f) = (self.config.near, self.config.far);
        let best = (0..=64)
            .map(|i| self.area_at(n + (f - n) * i as f32 / 64.0))
            .fold(0f32, f32::max);
        if best <= 0.0 {
            return Err(DatasetError::Invalid(format!(
                "the object (radius {:.3} m) never fits in the image between near {n} m and far {f} m: increase far",
                self.radius
            )));
        }
        Ok(best)
    }

    /// Draws the shape coefficients, pose and translation of sample `index`.
    fn draw_pose(&self, rng: &mut Rng, max_area: f32) -> (Vec<f32>, Quat, Vec3) {
        let a: Vec<f32> = (0..self.components)
            .map(|_| match self.config.shape {
                ShapeSampling::Gaussian => (rng.normal() * self.config.widen).clamp(-2.0, 2.0),
                ShapeSampling::Uniform => rng.range(-2.0, 2.0),
            })
            .collect();
        let q = match self.config.rotation {
            RotationSampling::Uniform if self.config.max_angle_deg < 180.0 => {
                let axis = nalgebra::Unit::new_normalize(rng.direction());
                let angle = self.config.max_angle_deg.to_radians() * (rng.uniform() as f32).cbrt();
                Quat::from_axis_angle(&axis, angle)
            }
            RotationSampling::Uniform => rng.rotation(),
            RotationSampling::Euler => {
                let pi = std::f32::consts::PI;
                Quat::from_euler_angles(rng.range(-pi, pi), rng.range(-pi, pi), rng.range(-pi, pi))
            }
        };
        let (n, f) = (self.config.near, self.config.far);
        let mut z = f;
        for _ in 0..256 {
            let cand = rng.range(n, f);
            if rng.uniform() as f32 * max_area <= self.area_at(cand) {
                z = cand;
                break;
            }
        }
        let k = &self.camera;
        let rx = k.fx * self.radius / z + self.config.margin_px;
        let ry = k.fy * self.radius / z + self.config.margin_px;
        let u = rng.range(rx, (k.width as f32 - rx).max(rx));
        let v = rng.range(ry, (k.height as f32 - ry).max(ry));
        let t = Vec3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z);
        (a, q, t)
    }

    /// Generates sample `index`. Deterministic in `(seed, index)`.
    pub fn sample(&self, index: u64, scratch: &mut Scratch) -> Result<Sample, DatasetError> {
        let max_area = self.max_area_depth()?;
        let mut rng = Rng::new(self.seed, index);
        let mut last_err = None;
        for _ in 0..ATTEMPTS {
            let (a, q, t) = self.draw_pose(&mut rng, max_area);
            let q = if q.w < 0.0 {
                Quat::from_quaternion(-q.into_inner())
            } else {
                q
            };
            let weights: Vec<f32> = crate::blendshape::weights_of(&a);
            let pose = Pose {
                rotation: q,
                translation: t,
            };
            let (object_px, hidden) = self.render_degraded(
                &weights,
                &pose,
                &mut rng,
                &mut scratch.frame,
                &mut scratch.zbuf,
            )?;
            if object_px == 0 {
                last_err = Some("the object was not rendered".to_string());
                continue;
            }
            let Some(frame) = scratch.frame.as_ref() else {
                return Err(DatasetError::Invalid("no frame rendered".into()));
            };
            let visible = 1.0 - hidden as f32 / object_px as f32;
            let pre = match vision::preprocess(
                &frame.rgb,
                frame.width,
                frame.height,
                &self.classifier,
                self.config.crop,
                self.config.paint,
                self.config.input_size,
            ) {
                Ok(p) => p,
                Err(e) => {
                    last_err = Some(e.to_string());
                    continue;
                }
            };
            let r = q.to_rotation_matrix();
            let m = r.matrix();
            let mut labels = Vec::with_capacity(self.names.len());
            labels.extend_from_slice(&a);
            labels.extend_from_slice(&weights);
            labels.extend_from_slice(&[q.i, q.j, q.k, q.w]);
            let mut pose12 = [0f32; 12];
            pose12[..3].copy_from_slice(&[t.x, t.y, t.z]);
            for i in 0..3 {
                for j in 0..3 {
                    labels.push(m[(i, j)]);
                    pose12[3 + 3 * i + j] = m[(i, j)];
                }
            }
            labels.extend_from_slice(&[t.x, t.y, t.z]);
            labels.extend_from_slice(&[pre.centroid.x, pre.centroid.y, pre.crop_side, visible]);
            return Ok(Sample {
                index,
                image: pre.image,
                labels,
                pose: pose12,
            });
        }
        Err(DatasetError::Invalid(format!(
            "sample {index}: no usable frame in {ATTEMPTS} attempts ({}); check the palette \
             against the model's colours and the occluder settings",
            last_err.unwrap_or_default()
        )))
    }

    /// Renders the model with shape coefficients `coefficients` (s.d., one per component) at
    /// `pose` and degrades it with one draw of the configured randomisation from `rng`, into
    /// `scratch` (read it with [`Scratch::frame`]): what [`Generator::sample`] does before
    /// preprocessing, for callers that choose the state themselves (the synthetic capture
    /// source). Returns the object's pixel count before occlusion.
    pub fn render_frame(
        &self,
        coefficients: &[f32],
        pose: &Pose,
        rng: &mut Rng,
        scratch: &mut Scratch,
    ) -> Result<usize, DatasetError> {
        let weights = self.weights_of(coefficients)?;
        let (object_px, _) =
            self.render_degraded(&weights, pose, rng, &mut scratch.frame, &mut scratch.zbuf)?;
        Ok(object_px)
    }

    /// The blend weights of `coefficients` (one per component, s.d.); an error for a wrong
    /// count.
    fn weights_of(&self, coefficients: &[f32]) -> Result<Vec<f32>, DatasetError> {
        if coefficients.len() != self.components {
            return Err(DatasetError::Invalid(format!(
                "{} shape coefficients for a model of {} components",
                coefficients.len(),
                self.components
            )));
        }
        Ok(crate::blendshape::weights_of(coefficients))
    }

    /// Renders the model with shape coefficients `coefficients` at `pose` under `light`, with
    /// no randomisation, into `scratch`: for scenes that degrade frames themselves (the room
    /// scene of the synthetic source). Returns the object's pixel count.
    pub fn render_lit(
        &self,
        coefficients: &[f32],
        pose: &Pose,
        light: &RenderOptions,
        scratch: &mut Scratch,
    ) -> Result<usize, DatasetError> {
        let weights = self.weights_of(coefficients)?;
        let positions = render::deform(&self.mesh, &weights)?;
        let frame = scratch.frame.get_or_insert_with(Frame::default);
        render::render_into(
            &self.mesh,
            Some(&positions),
            pose,
            &self.camera,
            light,
            frame,
            &mut scratch.zbuf,
        )?;
        Ok(frame.mask.iter().filter(|&&m| m != 0).count())
    }

    /// Renders with morph-target `weights` at `pose` into `frame` and, when the object is
    /// visible, applies one draw of the randomisation from `rng`: the shared core of
    /// [`Generator::sample`] and [`Generator::render_frame`]. Returns the object's pixel count
    /// and how many of them the degradations hid.
    fn render_degraded(
        &self,
        weights: &[f32],
        pose: &Pose,
        rng: &mut Rng,
        frame: &mut Option<Frame>,
        zbuf: &mut Vec<f32>,
    ) -> Result<(usize, usize), DatasetError> {
        let looks = self.config.randomise.draw(rng);
        let positions = render::deform(&self.mesh, weights)?;
        let frame = frame.get_or_insert_with(Frame::default);
        let opt = RenderOptions {
            light: looks.light,
            ambient: looks.ambient,
            diffuse: looks.diffuse,
            background: looks.background,
            light_colour: looks.light_colour,
            specular: looks.specular,
            shininess: 24.0,
        };
        render::render_into(
            &self.mesh,
            Some(&positions),
            pose,
            &self.camera,
            &opt,
            frame,
            zbuf,
        )?;
        let object_px = frame.mask.iter().filter(|&&m| m != 0).count();
        let hidden = if object_px > 0 {
            augment::apply(frame, &looks, rng, self.crop_hint())
        } else {
            0
        };
        Ok((object_px, hidden))
    }

    /// Largest distance of a vertex from the centroid over the extreme shapes, metres.
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// Factor from the mask's extent to the region that degradations must cover.
    fn crop_hint(&self) -> augment::Roi {
        match self.config.crop {
            CropRule::Fixed(s) => augment::Roi::Fixed(s as f32),
            CropRule::Adaptive(f) => augment::Roi::Factor(f),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_object_stays_in_view_and_labels_are_consistent() {
        let m = crate::mesh::demo::DemoObject::Box.mesh();
        let g = Generator::new(&m, &DatasetConfig::default(), 3).unwrap();
        let mut s = Scratch::default();
        let names = g.parameter_names().to_vec();
        let col = |n: &str| names.iter().position(|x| x == n).unwrap();
        for i in 0..20 {
            let smp = g.sample(i, &mut s).unwrap();
            assert_eq!(smp.labels.len(), names.len());
            let z = smp.labels[col("tz")];
            assert!((0.3..=0.8).contains(&z), "{z}");
            let q = Quat::from_quaternion(nalgebra::Quaternion::new(
                smp.labels[col("qw")],
                smp.labels[col("qx")],
                smp.labels[col("qy")],
                smp.labels[col("qz")],
            ));
            let r = q.to_rotation_matrix();
            assert!((r.matrix()[(1, 2)] - smp.labels[col("r12")]).abs() < 1e-5);
            assert!(smp.labels[col("qw")] >= 0.0);
            // Fully in view: no mask pixel on the border.
            let f = s.frame().unwrap();
            let (w, h) = (f.width as usize, f.height as usize);
            for x in 0..w {
                assert_eq!(f.mask[x], 0);
                assert_eq!(f.mask[(h - 1) * w + x], 0);
            }
        }
        let tight = DatasetConfig {
            far: 0.06,
            near: 0.055,
            ..Default::default()
        };
        assert!(Generator::new(&m, &tight, 0).is_err());
    }
}
