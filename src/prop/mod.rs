//! The prop package `NAME.vrprop/`: what the run-time loads (docs/design.md).
//!
//! A directory holding `prop.json` (the [`PropManifest`]: format version, parameter layout and
//! target statistics, input normalisation, palette, crop rule, input size, training intrinsics,
//! the surface-to-centroid depth offset, training metrics), `model.glb` (the mean mesh with its
//! `pc1+`, `pc1-`, ... morph targets) and `model.onnx` (input `image` `[N,3,S,S]`, output
//! `params` `[N,P]`). [`package`] writes one from a model and a training run; [`load`] reads and
//! checks one. Unknown or newer format versions are refused before anything else is parsed.

use crate::camera::Intrinsics;
use crate::dataset::{DatasetConfig, DatasetError, Generator, Scratch};
use crate::mesh::{self, Mesh};
use crate::vision::{Classifier, CropRule, Paint, Palette};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub mod params;
pub mod settings;
pub use params::ParamLayout;
pub use settings::{Correspondence, TrackSettings};

/// Per-channel mean of the network's input normalisation (ImageNet), RGB in `[0, 1]`: what
/// training uses and [`package`] records in `prop.json` (`image_mean`), which the run time
/// reads back.
pub const IMAGE_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// Per-channel s.d. of the input normalisation (ImageNet), RGB (`image_std`).
pub const IMAGE_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// `prop.json`'s `format` value.
pub const PROP_FORMAT: &str = "vrprops-prop";
/// The `prop.json` format version this build reads and writes.
pub const PROP_VERSION: u32 = 1;

/// Errors of the prop stage.
#[derive(Debug, thiserror::Error)]
pub enum PropError {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A file's content is malformed or of an unsupported version.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong and what to do.
        message: String,
    },
    /// Inconsistent inputs.
    #[error("cannot package the prop: {0}")]
    Invalid(String),
    /// From the dataset stage (palette, renderer).
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

/// `prop.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PropManifest {
    /// Always [`PROP_FORMAT`].
    pub format: String,
    /// [`PROP_VERSION`].
    pub version: u32,
    /// The prop's name.
    pub name: String,
    /// The network's outputs and their standardisation.
    pub layout: ParamLayout,
    /// Blend weight names, in the order of the weights (`pc1+`, `pc1-`, ...).
    pub blendshapes: Vec<String>,
    /// Input normalisation: `(x / 255 - mean) / std` per RGB channel, CHW.
    pub image_mean: [f32; 3],
    /// See `image_mean`.
    pub image_std: [f32; 3],
    /// Network input side, pixels.
    pub input_size: u32,
    /// The crop rule used in training (the runtime must use the same).
    pub crop: CropRule,
    /// How object pixels were painted in training (the runtime must do the same; props written
    /// before this field existed were flat).
    #[serde(default)]
    pub paint: Paint,
    /// Colour classes and thresholds of the segmentation.
    pub palette: Palette,
    /// The camera the training images were rendered with.
    pub intrinsics: Intrinsics,
    /// Median over views of (centroid depth - median visible surface depth), metres: added to
    /// the measured surface depth to place the object's centroid.
    pub centroid_offset_m: f32,
    /// Largest distance of a vertex from the centroid over the extreme shapes, metres.
    pub radius_m: f32,
    /// The training preset.
    pub preset: String,
    /// The test-set metrics of the training run (`test.json`), if it has them.
    #[serde(default)]
    pub metrics: Option<serde_json::Value>,
    /// The mesh file, relative to the package.
    pub model: String,
    /// The network file, relative to the package.
    pub network: String,
    /// The tracker's depth-fit settings (build.toml `[track]`; defaults for props written
    /// before this field existed).
    #[serde(default)]
    pub track: TrackSettings,
    /// SHA-256 of the files, checked by [`load`]: a package mixed from two writes, or edited
    /// by hand, is refused. Absent in packages written before it existed (not checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sha256: Option<FileHashes>,
}

/// SHA-256 (lower-case hex) of a package's files.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileHashes {
    /// Of `model`.
    pub model: String,
    /// Of `network`.
    pub network: String,
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Checks the bytes of the package file `p` against its recorded hash.
fn check_hash(p: &Path, bytes: &[u8], want: &str) -> Result<(), PropError> {
    if sha256_hex(bytes) != want {
        return Err(PropError::Format {
            path: p.to_path_buf(),
            message: "does not match the sha256 prop.json records: the package is half-written \
                      or was edited; build or package the prop again"
                .into(),
        });
    }
    Ok(())
}

/// A loaded prop. Threading: immutable after loading, `Send + Sync`.
#[derive(Debug)]
pub struct Prop {
    /// The package directory.
    pub dir: PathBuf,
    /// `prop.json`.
    pub manifest: PropManifest,
    /// `model.glb`, recentred on its vertex centroid (the pose origin).
    pub mesh: Mesh,
    /// The palette's classifier.
    pub classifier: Classifier,
    /// Triangle centres and area-weighted normals of the mean shape (object frame), for the
    /// view-dependent centroid offset.
    surface: Vec<(crate::math::Vec3, crate::math::Vec3)>,
}

impl Prop {
    /// Path of the network.
    pub fn network_path(&self) -> PathBuf {
        self.dir.join(&self.manifest.network)
    }

    /// Distance, metres, along the viewing direction `dir` (unit, camera frame) from the visible
    /// surface to the centroid when the object has rotation `r`: the area-weighted median depth
    /// of the triangles facing the camera, relative to the centroid (convex approximation, mean
    /// shape). Falls back to the manifest's `centroid_offset_m` when nothing faces the camera.
    pub fn centroid_offset(&self, r: &crate::math::Mat3, dir: &crate::math::Vec3) -> f32 {
        let mut v: Vec<(f32, f32)> = self
            .surface
            .iter()
            .filter_map(|(c, n)| {
                let w = -(r * n).dot(dir);
                (w > 0.0).then(|| ((r * c).dot(dir), w))
            })
            .collect();
        let total: f32 = v.iter().map(|x| x.1).sum();
        if !(total > 0.0 && total.is_finite()) {
            return self.manifest.centroid_offset_m;
        }
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut acc = 0.0;
        for (s, w) in &v {
            acc += w;
            if acc >= total / 2.0 {
                return -s;
            }
        }
        self.manifest.centroid_offset_m
    }

    /// Dataset settings that render this prop as it was trained (for the synthetic source).
    pub fn dataset_config(&self) -> DatasetConfig {
        DatasetConfig {
            input_size: self.manifest.input_size,
            crop: self.manifest.crop,
            paint: self.manifest.paint,
            palette: Some(self.manifest.palette.clone()),
            intrinsics: Some(self.manifest.intrinsics),
            ..Default::default()
        }
    }
}

/// prop.json holds a palette, statistics and metrics: kilobytes. Anything over 16 MB is not one.
const MAX_MANIFEST_BYTES: u64 = 16 << 20;

fn read_json(path: &Path) -> Result<serde_json::Value, PropError> {
    let bytes = crate::fsio::read_limited(path, MAX_MANIFEST_BYTES).map_err(|e| PropError::Io {
        path: path.to_path_buf(),
        message: format!("cannot read: {e}"),
    })?;
    serde_json::from_slice(&bytes).map_err(|e| PropError::Format {
        path: path.to_path_buf(),
        message: format!("not JSON at line {}, column {}: {e}", e.line(), e.column()),
    })
}

/// Parses and checks a `prop.json` (`path` names it in messages): format and version, layout,
/// normalisation, tracker settings, names and sizes. The files it names are not read.
pub fn parse_manifest(bytes: &[u8], path: &Path) -> Result<PropManifest, PropError> {
    let path = path.to_path_buf();
    let v: serde_json::Value = serde_json::from_slice(bytes).map_err(|e| PropError::Format {
        path: path.clone(),
        message: format!("not JSON at line {}, column {}: {e}", e.line(), e.column()),
    })?;
    let fmt = |message: String| PropError::Format {
        path: path.clone(),
        message,
    };
    let format = v.get("format").and_then(|f| f.as_str()).unwrap_or("");
    let version = v.get("version").and_then(|f| f.as_u64());
    if format != PROP_FORMAT {
        return Err(fmt(format!(
            "format is '{format}', not '{PROP_FORMAT}': this is not a vrprops prop package"
        )));
    }
    if version != Some(u64::from(PROP_VERSION)) {
        return Err(fmt(format!(
            "format version {} is not supported (this build reads version {PROP_VERSION}); \
             rebuild the prop with this version of vrprops or use a matching library",
            version.map_or("missing".to_string(), |v| v.to_string())
        )));
    }
    let manifest: PropManifest = serde_json::from_value(v).map_err(|e| fmt(e.to_string()))?;
    manifest.layout.validate().map_err(fmt)?;
    let norm_ok = manifest.image_mean.iter().all(|v| v.is_finite())
        && manifest
            .image_std
            .iter()
            .all(|v| v.is_finite() && *v > 1e-6);
    if !norm_ok {
        return Err(fmt(format!(
            "image_mean {:?} and image_std {:?} must be finite, the s.d. positive",
            manifest.image_mean, manifest.image_std
        )));
    }
    manifest
        .track
        .validate()
        .map_err(|e| fmt(format!("track: {e}")))?;
    if manifest.blendshapes.len() != 2 * manifest.layout.components {
        return Err(fmt(format!(
            "{} blendshape names for {} components (expected two per component)",
            manifest.blendshapes.len(),
            manifest.layout.components
        )));
    }
    if !(manifest.input_size > 0 && manifest.input_size <= 4096) {
        return Err(fmt(format!(
            "input_size {} is outside 1..=4096",
            manifest.input_size
        )));
    }
    if !(manifest.centroid_offset_m.is_finite() && manifest.radius_m.is_finite()) {
        return Err(fmt("centroid_offset_m and radius_m must be finite".into()));
    }
    for f in [&manifest.model, &manifest.network] {
        let mut parts = Path::new(f).components();
        let plain = matches!(
            (parts.next(), parts.next()),
            (Some(std::path::Component::Normal(_)), None)
        );
        if !plain {
            return Err(fmt(format!(
                "'{f}' must be a plain file name inside the package"
            )));
        }
    }
    Ok(manifest)
}

/// Reads and checks `dir/prop.json`, the files' hashes, the mesh and the palette. The network
/// is loaded by the tracker ([`Prop::network_path`]).
pub fn load(dir: &Path) -> Result<Prop, PropError> {
    let path = dir.join("prop.json");
    let bytes =
        crate::fsio::read_limited(&path, MAX_MANIFEST_BYTES).map_err(|e| PropError::Io {
            path: path.clone(),
            message: format!("cannot read: {e}"),
        })?;
    let manifest = parse_manifest(&bytes, &path)?;
    let fmt = |message: String| PropError::Format {
        path: path.clone(),
        message,
    };
    let mesh_path = dir.join(&manifest.model);
    let mesh_err = |e: mesh::MeshError| PropError::Format {
        path: mesh_path.clone(),
        message: e.to_string(),
    };
    // Read once: the bytes hashed are the bytes parsed.
    let glb = mesh::read_file(&mesh_path).map_err(mesh_err)?;
    if let Some(h) = &manifest.sha256 {
        check_hash(&mesh_path, &glb, &h.model)?;
        let onnx = dir.join(&manifest.network);
        let bytes = crate::fsio::read_limited(&onnx, 1 << 30).map_err(|e| PropError::Io {
            path: onnx.clone(),
            message: format!("cannot read: {e}"),
        })?;
        check_hash(&onnx, &bytes, &h.network)?;
    }
    let mut mesh = mesh::load_bytes(&glb, &mesh_path, &mesh::ImportOptions::default())
        .map_err(mesh_err)?
        .mesh;
    let names: Vec<&str> = mesh.morph_targets.iter().map(|t| t.name.as_str()).collect();
    if names
        != manifest
            .blendshapes
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
    {
        return Err(PropError::Format {
            path: mesh_path,
            message: format!(
                "morph targets {names:?} do not match prop.json's blendshapes {:?}",
                manifest.blendshapes
            ),
        });
    }
    if mesh.positions.is_empty() {
        return Err(PropError::Format {
            path: mesh_path,
            message: "the mesh has no vertices".into(),
        });
    }
    let n = mesh.positions.len() as f32;
    let c = mesh
        .positions
        .iter()
        .fold(crate::math::Vec3::zeros(), |a, p| a + p)
        / n;
    mesh.translate(-c);
    let classifier = Classifier::new(&manifest.palette).map_err(|e| fmt(e.to_string()))?;
    let mut surface = Vec::with_capacity(mesh.triangles.len());
    for t in &mesh.triangles {
        let p = t.map(|i| {
            mesh.vertex_position
                .get(i as usize)
                .and_then(|&k| mesh.positions.get(k as usize))
                .copied()
        });
        if let [Some(a), Some(b), Some(c)] = p {
            surface.push(((a + b + c) / 3.0, (b - a).cross(&(c - a)) / 2.0));
        }
    }
    Ok(Prop {
        dir: dir.to_path_buf(),
        manifest,
        mesh,
        classifier,
        surface,
    })
}

/// Views rendered to measure the surface-to-centroid offset.
const OFFSET_VIEWS: u64 = 64;

/// Writes `out/` (created; files replaced atomically) from `model` (the model.glb the network
/// was trained on), the training run directory `run` (`model.onnx`, `train.json`, optional
/// `test.json`) and the dataset settings the run used. Returns the manifest.
pub fn package(
    model: &Path,
    run: &Path,
    dataset: &DatasetConfig,
    name: &str,
    out: &Path,
    track: &TrackSettings,
) -> Result<PropManifest, PropError> {
    track
        .validate()
        .map_err(|e| PropError::Invalid(format!("[track]: {e}")))?;
    let io = |path: &Path, e: &dyn std::fmt::Display| PropError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let train_path = run.join("train.json");
    let train = read_json(&train_path)?;
    let layout: ParamLayout = train
        .get("layout")
        .cloned()
        .ok_or_else(|| PropError::Format {
            path: train_path.clone(),
            message: "no 'layout': is this a `vrprops train` output?".into(),
        })
        .and_then(|l| {
            serde_json::from_value(l).map_err(|e| PropError::Format {
                path: train_path.clone(),
                message: format!("layout: {e}"),
            })
        })?;
    layout.validate().map_err(|message| PropError::Format {
        path: train_path.clone(),
        message,
    })?;
    let config = train.get("config");
    let input_size = config
        .and_then(|c| c.pointer("/net/input_size"))
        .and_then(|v| v.as_u64())
        .and_then(|v| u32::try_from(v).ok())
        .ok_or_else(|| PropError::Format {
            path: train_path.clone(),
            message: "no config.net.input_size".into(),
        })?;
    let preset = config
        .and_then(|c| c.get("preset"))
        .and_then(|v| v.as_str())
        .unwrap_or("custom")
        .to_string();
    let onnx = run.join("model.onnx");
    let onnx_bytes = crate::fsio::read_limited(&onnx, 1 << 30).map_err(|e| io(&onnx, &e))?;
    let metrics = match crate::fsio::read_limited(&run.join("test.json"), MAX_MANIFEST_BYTES) {
        Ok(b) => serde_json::from_slice(&b).ok(),
        Err(_) => None,
    };
    let mesh = mesh::load(model, &mesh::ImportOptions::default())
        .map_err(|e| PropError::Format {
            path: model.to_path_buf(),
            message: e.to_string(),
        })?
        .mesh;
    let cfg = DatasetConfig {
        input_size,
        ..dataset.clone()
    };
    let g = Generator::new(&mesh, &cfg, 0x5eed_0ff5)?;
    if g.components() != layout.components {
        return Err(PropError::Invalid(format!(
            "the model has {} components, the network was trained for {}: package the model \
             the run was trained on",
            g.components(),
            layout.components
        )));
    }
    // Surface-to-centroid offset: clean views, median over views of tz - median surface depth.
    let clean = DatasetConfig {
        randomise: crate::dataset::Randomisation::none(),
        palette: Some(g.palette().clone()),
        ..cfg.clone()
    };
    let gc = Generator::new(&mesh, &clean, 0x000f_f5e7)?;
    let tz = g
        .parameter_names()
        .iter()
        .position(|n| n == "tz")
        .ok_or_else(|| PropError::Invalid("no tz label".into()))?;
    let mut scratch = Scratch::default();
    let mut offsets = Vec::new();
    for i in 0..OFFSET_VIEWS {
        let s = gc.sample(i, &mut scratch)?;
        if let Some(f) = scratch.frame() {
            if let Some(d) = crate::camera::robust_depth_m(&f.depth, &f.mask, 0.001) {
                offsets.push(s.labels[tz] - d);
            }
        }
    }
    offsets.sort_by(f32::total_cmp);
    let centroid_offset_m = offsets.get(offsets.len() / 2).copied().unwrap_or(0.0);
    let manifest = PropManifest {
        format: PROP_FORMAT.into(),
        version: PROP_VERSION,
        name: name.into(),
        layout,
        blendshapes: mesh.morph_targets.iter().map(|t| t.name.clone()).collect(),
        image_mean: IMAGE_MEAN,
        image_std: IMAGE_STD,
        input_size,
        crop: cfg.crop,
        paint: cfg.paint,
        palette: g.palette().clone(),
        intrinsics: *g.camera(),
        centroid_offset_m,
        radius_m: g.radius(),
        preset,
        metrics,
        model: "model.glb".into(),
        network: "model.onnx".into(),
        track: *track,
        sha256: None,
    };
    // The mesh is written recentred: its frame is the pose's (origin at the vertex centroid).
    let glb = mesh::write_glb_bytes(g.mesh()).map_err(|e| io(out, &e))?;
    let manifest = PropManifest {
        sha256: Some(FileHashes {
            model: sha256_hex(&glb),
            network: sha256_hex(&onnx_bytes),
        }),
        ..manifest
    };
    let json =
        serde_json::to_vec_pretty(&manifest).map_err(|e| PropError::Invalid(e.to_string()))?;
    crate::fsio::write_dir_atomic(
        out,
        &[
            ("model.glb", &glb),
            ("model.onnx", &onnx_bytes),
            ("prop.json", &json),
        ],
    )
    .map_err(|e| io(out, &e))?;
    Ok(manifest)
}
