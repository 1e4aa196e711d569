//! The dataset directory (docs/design.md): `meta.json`, `images.npy` (`[K, S, S, 3]` u8, the
//! preprocessed crops, HWC sRGB), `labels.npy` (`[K, P]` f32), `poses.npy` (`[K, 12]` f32:
//! `tx ty tz r00 .. r22`).
//!
//! Writing is resumable: samples are made in chunks of [`CHUNK`] (in parallel within a chunk),
//! each chunk written atomically to `DIR/.partial/`; a rerun with `resume` keeps the chunks that
//! are there and makes the rest, and the arrays and `meta.json` (last) are assembled at the end.
//! The settings are recorded in `.partial/settings.json` and a resume with other settings is
//! refused. Sharding: shard `i` of `N` makes samples `[i K / N, (i + 1) K / N)`; [`merge`]
//! joins the shards into the bytes one unsharded run writes.

use super::{DatasetConfig, DatasetError, Generator, Sample, Scratch};
use crate::camera::Intrinsics;
use crate::npy;
use crate::vision::{CropRule, Palette};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Samples per chunk file.
pub const CHUNK: u64 = 256;

/// Largest dataset accepted.
pub const MAX_COUNT: u64 = 10_000_000;

/// Part `index` of `count` of a dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Zero-based part.
    pub index: u64,
    /// Number of parts.
    pub count: u64,
}

impl Shard {
    /// Parses `i/N` (zero-based `i < N`).
    pub fn parse(s: &str) -> Result<Shard, DatasetError> {
        let bad =
            || DatasetError::Invalid(format!("shard '{s}' must be i/N with 0 <= i < N, e.g. 0/4"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (u64, u64) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count || count > 100_000 {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The sample indices of this shard of a dataset of `total`.
    pub fn range(&self, total: u64) -> std::ops::Range<u64> {
        let start = (u128::from(self.index) * u128::from(total) / u128::from(self.count)) as u64;
        let end = (u128::from(self.index + 1) * u128::from(total) / u128::from(self.count)) as u64;
        start..end
    }
}

/// An array file of the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArrayFile {
    /// File name in the dataset directory.
    pub file: String,
    /// NumPy dtype.
    pub dtype: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// What the values are.
    pub layout: String,
}

/// `meta.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetMeta {
    /// Always "vrprops-dataset".
    pub format: String,
    /// Format version (1).
    pub version: u32,
    /// Samples in the whole dataset (all shards).
    pub count: u64,
    /// Index of this directory's first sample.
    pub first: u64,
    /// Samples in this directory.
    pub samples: u64,
    /// The shard this directory holds, `None` for a whole dataset.
    pub shard: Option<Shard>,
    /// Seed.
    pub seed: u64,
    /// Hash of the rendered model (positions, triangles, attributes, morph targets).
    pub model_hash: String,
    /// PCA components (blendshape pairs).
    pub components: usize,
    /// Label names, `labels.npy` columns.
    pub parameter_names: Vec<String>,
    /// The camera the frames were rendered with.
    pub intrinsics: Intrinsics,
    /// Frame size, pixels.
    pub image_size: [u32; 2],
    /// Network input side, pixels.
    pub input_size: u32,
    /// Crop rule.
    pub crop: CropRule,
    /// The palette of the preprocessing.
    pub palette: Palette,
    /// Every setting.
    pub config: DatasetConfig,
    /// The images.
    pub images: ArrayFile,
    /// The labels.
    pub labels: ArrayFile,
    /// The poses.
    pub poses: ArrayFile,
}

/// What [`write_dataset`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WriteReport {
    /// Samples in the directory.
    pub samples: u64,
    /// Samples found already made (resume).
    pub resumed: u64,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Samples made per second (not counting resumed ones).
    pub samples_per_second: f64,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn meta_for(g: &Generator, count: u64, shard: Option<Shard>) -> DatasetMeta {
    let range = shard.map_or(0..count, |s| s.range(count));
    let n = (range.end - range.start) as usize;
    let s = g.config.input_size as usize;
    let p = g.parameter_names().len();
    DatasetMeta {
        format: "vrprops-dataset".into(),
        version: 1,
        count,
        first: range.start,
        samples: n as u64,
        shard,
        seed: g.seed,
        model_hash: crate::fem::batch::mesh_hash(&g.mesh),
        components: g.components,
        parameter_names: g.parameter_names().to_vec(),
        intrinsics: g.camera,
        image_size: [g.camera.width, g.camera.height],
        input_size: g.config.input_size,
        crop: g.config.crop,
        palette: g.palette().clone(),
        config: g.config.clone(),
        images: ArrayFile {
            file: "images.npy".into(),
            dtype: "|u1".into(),
            shape: vec![n, s, s, 3],
            layout: "preprocessed crops: flattened palette colours, object pixels painted, the rest black; sRGB, HWC".into(),
        },
        labels: ArrayFile {
            file: "labels.npy".into(),
            dtype: "<f4".into(),
            shape: vec![n, p],
            layout: "columns named by parameter_names".into(),
        },
        poses: ArrayFile {
            file: "poses.npy".into(),
            dtype: "<f4".into(),
            shape: vec![n, 12],
            layout: "tx ty tz (metres, camera frame) then R row-major: x_cam = R x_obj + T".into(),
        },
    }
}

/// The settings a resumed run must share: the meta without the array descriptions.
fn settings_json(m: &DatasetMeta) -> Result<Vec<u8>, DatasetError> {
    serde_json::to_vec_pretty(m).map_err(|e| DatasetError::Invalid(e.to_string()))
}

const MAGIC: &[u8; 8] = b"VRPCHK01";

fn chunk_path(dir: &Path, start: u64) -> PathBuf {
    dir.join(format!("chunk-{start:010}.bin"))
}

fn encode_chunk(start: u64, samples: &[Sample], s: usize, p: usize) -> Vec<u8> {
    let mut b = Vec::with_capacity(32 + samples.len() * (s * s * 3 + 4 * (p + 12)));
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&start.to_le_bytes());
    b.extend_from_slice(&(samples.len() as u32).to_le_bytes());
    b.extend_from_slice(&(s as u32).to_le_bytes());
    b.extend_from_slice(&(p as u32).to_le_bytes());
    for x in samples {
        b.extend_from_slice(&x.image);
    }
    for x in samples {
        for v in &x.labels {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    for x in samples {
        for v in &x.pose {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    b
}

/// A chunk file's parts: images, labels, poses (byte slices).
struct Chunk {
    bytes: Vec<u8>,
    n: usize,
    s: usize,
    p: usize,
}

impl Chunk {
    fn read(path: &Path, start: u64, n: usize, s: usize, p: usize) -> Result<Chunk, DatasetError> {
        let bytes = std::fs::read(path).map_err(io(path))?;
        let want = 28 + n * (s * s * 3 + 4 * (p + 12));
        let head_ok = bytes.len() == want
            && &bytes[..8] == MAGIC
            && bytes[8..16] == start.to_le_bytes()
            && bytes[16..20] == (n as u32).to_le_bytes()
            && bytes[20..24] == (s as u32).to_le_bytes()
            && bytes[24..28] == (p as u32).to_le_bytes();
        if !head_ok {
            return Err(DatasetError::Format {
                path: path.to_path_buf(),
                message: format!(
                    "not the chunk of {n} samples from {start} expected ({} bytes, {want} expected); delete it and resume",
                    bytes.len()
                ),
            });
        }
        Ok(Chunk { bytes, n, s, p })
    }
    fn images(&self) -> &[u8] {
        &self.bytes[28..28 + self.n * self.s * self.s * 3]
    }
    fn labels(&self) -> &[u8] {
        let a = 28 + self.n * self.s * self.s * 3;
        &self.bytes[a..a + 4 * self.n * self.p]
    }
    fn poses(&self) -> &[u8] {
        let a = 28 + self.n * self.s * self.s * 3 + 4 * self.n * self.p;
        &self.bytes[a..a + 48 * self.n]
    }
}

/// Writes `count` samples (or the part `shard` of them) of `g` to `dir`.
///
/// `progress(done, total)` is called after each chunk, from the calling thread. Threading:
/// samples are made on the rayon pool (`RAYON_NUM_THREADS` or the CLI's `--threads`).
pub fn write_dataset(
    g: &Generator,
    count: u64,
    dir: &Path,
    shard: Option<Shard>,
    resume: bool,
    progress: &dyn Fn(u64, u64),
) -> Result<WriteReport, DatasetError> {
    if count == 0 || count > MAX_COUNT {
        return Err(DatasetError::Invalid(format!(
            "count {count} must be between 1 and {MAX_COUNT}"
        )));
    }
    let t0 = std::time::Instant::now();
    let meta = meta_for(g, count, shard);
    let meta_path = dir.join("meta.json");
    let partial = dir.join(".partial");
    let settings_path = partial.join("settings.json");
    let settings = settings_json(&meta)?;
    if meta_path.exists() {
        if resume {
            let old = std::fs::read(&meta_path).map_err(io(&meta_path))?;
            if old == settings {
                return Ok(WriteReport {
                    samples: meta.samples,
                    resumed: meta.samples,
                    seconds: 0.0,
                    samples_per_second: 0.0,
                });
            }
        }
        return Err(DatasetError::Invalid(format!(
            "'{}' already holds a dataset{}; choose another directory or delete it",
            dir.display(),
            if resume {
                " made with other settings"
            } else {
                ""
            }
        )));
    }
    std::fs::create_dir_all(&partial).map_err(io(&partial))?;
    match std::fs::read(&settings_path) {
        Ok(old) if old == settings => {
            if !resume {
                return Err(DatasetError::Invalid(format!(
                    "'{}' holds an unfinished dataset: pass --resume to finish it, or delete it",
                    dir.display()
                )));
            }
        }
        Ok(_) => {
            return Err(DatasetError::Invalid(format!(
                "'{}' holds an unfinished dataset made with other settings (seed, count, shard, \
                 model or config); delete it or use the same settings",
                dir.display()
            )))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            crate::fsio::write_atomic(&settings_path, &settings).map_err(io(&settings_path))?;
        }
        Err(e) => return Err(io(&settings_path)(e)),
    }
    let range = meta.first..meta.first + meta.samples;
    let (s, p) = (g.config.input_size as usize, g.parameter_names().len());
    let starts: Vec<u64> = (range.start..range.end).step_by(CHUNK as usize).collect();
    let mut done = 0u64;
    let mut resumed = 0u64;
    for &start in &starts {
        let end = (start + CHUNK).min(range.end);
        let n = (end - start) as usize;
        let path = chunk_path(&partial, start);
        if path.exists() && Chunk::read(&path, start, n, s, p).is_ok() {
            resumed += n as u64;
        } else {
            let samples: Vec<Sample> = (start..end)
                .into_par_iter()
                .map_init(Scratch::default, |sc, i| g.sample(i, sc))
                .collect::<Result<_, _>>()?;
            crate::fsio::write_atomic(&path, &encode_chunk(start, &samples, s, p))
                .map_err(io(&path))?;
        }
        done += n as u64;
        progress(done, meta.samples);
    }
    assemble(dir, &partial, &meta, &starts, range.end)?;
    crate::fsio::write_atomic(&meta_path, &settings).map_err(io(&meta_path))?;
    std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
    let seconds = t0.elapsed().as_secs_f64();
    let made = meta.samples - resumed;
    Ok(WriteReport {
        samples: meta.samples,
        resumed,
        seconds,
        samples_per_second: made as f64 / seconds.max(1e-9),
    })
}

fn assemble(
    dir: &Path,
    partial: &Path,
    meta: &DatasetMeta,
    starts: &[u64],
    end: u64,
) -> Result<(), DatasetError> {
    let s = meta.input_size as usize;
    let p = meta.parameter_names.len();
    let read = |start: u64| {
        let n = ((start + CHUNK).min(end) - start) as usize;
        Chunk::read(&chunk_path(partial, start), start, n, s, p)
    };
    for (file, shape, dtype, part) in [
        (&meta.images.file, &meta.images.shape, "|u1", 0),
        (&meta.labels.file, &meta.labels.shape, "<f4", 1),
        (&meta.poses.file, &meta.poses.shape, "<f4", 2),
    ] {
        let path = dir.join(file);
        let mut failure: Option<DatasetError> = None;
        crate::fsio::write_atomic_with(&path, |w: &mut dyn Write| {
            w.write_all(&npy::header_dtype(dtype, shape))?;
            for &st in starts {
                match read(st) {
                    Ok(c) => w.write_all(match part {
                        0 => c.images(),
                        1 => c.labels(),
                        _ => c.poses(),
                    })?,
                    Err(e) => {
                        failure = Some(e);
                        return Err(std::io::Error::other("chunk"));
                    }
                }
            }
            Ok(())
        })
        .map_err(|e| failure.take().unwrap_or_else(|| io(&path)(e)))?;
    }
    Ok(())
}

/// A dataset read back.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// `meta.json`.
    pub meta: DatasetMeta,
    /// `[K, S, S, 3]` u8.
    pub images: Vec<u8>,
    /// `[K, P]`.
    pub labels: Vec<f32>,
    /// `[K, 12]`.
    pub poses: Vec<f32>,
}

/// Reads a dataset directory, checking every array against `meta.json`.
pub fn read_dataset(dir: &Path) -> Result<Dataset, DatasetError> {
    let meta_path = dir.join("meta.json");
    let text = std::fs::read(&meta_path).map_err(io(&meta_path))?;
    let meta: DatasetMeta = serde_json::from_slice(&text).map_err(|e| DatasetError::Format {
        path: meta_path.clone(),
        message: format!("line {}, column {}: {e}", e.line(), e.column()),
    })?;
    if meta.format != "vrprops-dataset" || meta.version != 1 {
        return Err(DatasetError::Format {
            path: meta_path,
            message: format!(
                "format '{}' version {} is not a vrprops dataset version 1; regenerate it with this version",
                meta.format, meta.version
            ),
        });
    }
    let check = |file: &ArrayFile, shape: &[usize]| -> Result<(), DatasetError> {
        if shape != file.shape.as_slice() {
            return Err(DatasetError::Format {
                path: dir.join(&file.file),
                message: format!("shape {shape:?}, meta.json says {:?}", file.shape),
            });
        }
        Ok(())
    };
    let images = npy::read_u8(&dir.join(&meta.images.file))?;
    check(&meta.images, &images.shape)?;
    let labels = npy::read(&dir.join(&meta.labels.file))?;
    check(&meta.labels, &labels.shape)?;
    let poses = npy::read(&dir.join(&meta.poses.file))?;
    check(&meta.poses, &poses.shape)?;
    Ok(Dataset {
        meta,
        images: images.data,
        labels: labels.data,
        poses: poses.data,
    })
}

/// Joins shard directories into one dataset at `out`: the same bytes as one unsharded run.
pub fn merge(parts: &[PathBuf], out: &Path) -> Result<DatasetMeta, DatasetError> {
    let mut metas = Vec::new();
    for d in parts {
        let p = d.join("meta.json");
        let text = std::fs::read(&p).map_err(io(&p))?;
        let m: DatasetMeta = serde_json::from_slice(&text).map_err(|e| DatasetError::Format {
            path: p.clone(),
            message: e.to_string(),
        })?;
        metas.push((d.clone(), m));
    }
    metas.sort_by_key(|(_, m)| m.shard.map_or(u64::MAX, |s| s.index));
    let Some((_, first)) = metas.first() else {
        return Err(DatasetError::Invalid(
            "merge: no shard directories given".into(),
        ));
    };
    let n = first.shard.map_or(0, |s| s.count);
    if n as usize != metas.len() {
        return Err(DatasetError::Invalid(format!(
            "merge: {} directories given but the dataset has {n} shards (all shards are needed, once each)",
            metas.len()
        )));
    }
    let strip = |m: &DatasetMeta| {
        let mut m = m.clone();
        m.shard = None;
        m.first = 0;
        m.samples = 0;
        m.images.shape.clear();
        m.labels.shape.clear();
        m.poses.shape.clear();
        m
    };
    let common = strip(first);
    for (i, (d, m)) in metas.iter().enumerate() {
        if m.shard
            != Some(Shard {
                index: i as u64,
                count: n,
            })
        {
            return Err(DatasetError::Invalid(format!(
                "merge: '{}' is not shard {i}/{n}",
                d.display()
            )));
        }
        if strip(m) != common {
            return Err(DatasetError::Invalid(format!(
                "merge: '{}' was made with other settings (seed, count, model or config) than '{}'",
                d.display(),
                parts[0].display()
            )));
        }
    }
    let mut whole = common.clone();
    whole.samples = whole.count;
    let k = whole.count as usize;
    let s = whole.input_size as usize;
    let p = whole.parameter_names.len();
    whole.images.shape = vec![k, s, s, 3];
    whole.labels.shape = vec![k, p];
    whole.poses.shape = vec![k, 12];
    std::fs::create_dir_all(out).map_err(io(out))?;
    for (file, shape, dtype) in [
        (whole.images.file.clone(), whole.images.shape.clone(), "|u1"),
        (whole.labels.file.clone(), whole.labels.shape.clone(), "<f4"),
        (whole.poses.file.clone(), whole.poses.shape.clone(), "<f4"),
    ] {
        let path = out.join(&file);
        let mut failure: Option<DatasetError> = None;
        crate::fsio::write_atomic_with(&path, |w: &mut dyn Write| {
            w.write_all(&npy::header_dtype(dtype, &shape))?;
            for (d, _) in &metas {
                let src = d.join(&file);
                let bytes = std::fs::read(&src)?;
                let body = if dtype == "|u1" {
                    npy::u8_from_bytes(&bytes, &src).map(|a| a.data)
                } else {
                    npy::from_bytes(&bytes, &src)
                        .map(|a| a.data.iter().flat_map(|v| v.to_le_bytes()).collect())
                };
                match body {
                    Ok(b) => w.write_all(&b)?,
                    Err(e) => {
                        failure = Some(e.into());
                        return Err(std::io::Error::other("part"));
                    }
                }
            }
            Ok(())
        })
        .map_err(|e| failure.take().unwrap_or_else(|| io(&path)(e)))?;
    }
    let meta_path = out.join("meta.json");
    crate::fsio::write_atomic(&meta_path, &settings_json(&whole)?).map_err(io(&meta_path))?;
    Ok(whole)
}

/// A contact sheet of samples `0..n`: for each, the degraded frame around the crop (left) next to
/// the preprocessed network input (right), `tile` pixels each, four pairs per row.
pub fn preview_sheet(g: &Generator, n: u64, tile: u32) -> Result<image::RgbImage, DatasetError> {
    let cols = 4u32;
    let rows = (n as u32).div_ceil(cols).max(1);
    let mut sheet = image::RgbImage::from_pixel(
        cols * 2 * tile + (cols - 1) * 8,
        rows * tile,
        image::Rgb([255, 255, 255]),
    );
    let samples: Vec<(Sample, image::RgbImage)> = (0..n)
        .into_par_iter()
        .map_init(Scratch::default, |sc, i| {
            let smp = g.sample(i, sc)?;
            let f = sc
                .frame()
                .ok_or_else(|| DatasetError::Invalid("no frame".into()))?;
            let names = g.parameter_names();
            let col = |name: &str| {
                names
                    .iter()
                    .position(|x| x == name)
                    .map_or(0.0, |c| smp.labels[c])
            };
            let (u, v, side) = (col("crop_u"), col("crop_v"), col("crop_side"));
            let raw = image::RgbImage::from_fn(tile, tile, |x, y| {
                let fx = (u - side / 2.0 + (x as f32 + 0.5) * side / tile as f32).floor();
                let fy = (v - side / 2.0 + (y as f32 + 0.5) * side / tile as f32).floor();
                if fx < 0.0 || fy < 0.0 || fx >= f.width as f32 || fy >= f.height as f32 {
                    return image::Rgb([0, 0, 0]);
                }
                let i = 3 * (fy as usize * f.width as usize + fx as usize);
                image::Rgb([f.rgb[i], f.rgb[i + 1], f.rgb[i + 2]])
            });
            Ok((smp, raw))
        })
        .collect::<Result<_, DatasetError>>()?;
    let s = g.config.input_size;
    for (k, (smp, raw)) in samples.iter().enumerate() {
        let (cx, cy) = ((k as u32 % cols) * (2 * tile + 8), (k as u32 / cols) * tile);
        image::imageops::overlay(&mut sheet, raw, i64::from(cx), i64::from(cy));
        let crop = image::RgbImage::from_raw(s, s, smp.image.clone())
            .ok_or_else(|| DatasetError::Invalid("bad crop size".into()))?;
        let big = image::imageops::resize(&crop, tile, tile, image::imageops::FilterType::Nearest);
        image::imageops::overlay(&mut sheet, &big, i64::from(cx + tile), i64::from(cy));
    }
    Ok(sheet)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_indices() {
        let total = 1001;
        let mut next = 0;
        for i in 0..7 {
            let r = Shard { index: i, count: 7 }.range(total);
            assert_eq!(r.start, next);
            next = r.end;
        }
        assert_eq!(next, total);
        assert!(Shard::parse("3/2").is_err());
        assert!(Shard::parse("a/2").is_err());
        assert_eq!(Shard::parse("1/4").unwrap(), Shard { index: 1, count: 4 });
    }
}
