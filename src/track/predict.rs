//! The network at run time: `model.onnx` through ONNX Runtime (`ort`, loaded at run time).
//!
//! Input `image` `[N, 3, H, W]` f32: the preprocessed crop (RGB8, HWC) scaled to `[0, 1]` and
//! normalised per channel with the ImageNet mean and s.d. ([`IMAGE_MEAN`], [`IMAGE_STD`]), CHW;
//! output `params` `[N, P]` standardised targets (the prop manifest holds their mean and s.d.).
//!
//! The ONNX Runtime shared library is found, in order: `$ORT_DYLIB_PATH`; beside the running
//! executable; beside the loaded vrprops cdylib (from `/proc/self/maps`); the project-local copy
//! `scripts/setup.sh` installs from the PyPI wheel (`.tools/onnxruntime/lib`). A missing or too old
//! library is an error saying what to install. Loading it is process-wide (the library stays
//! loaded until the process ends, as any dlopen'ed runtime; the first successful path wins).
//!
//! Threading: a [`Predictor`] is `Send`; `predict` takes `&mut self` (one inference at a time per
//! predictor); make one per thread for parallel inference.

use ort::session::Session;
use ort::value::TensorRef;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use crate::prop::{IMAGE_MEAN, IMAGE_STD};
/// The ONNX Runtime version `scripts/setup.sh` installs.
pub const ORT_VERSION: &str = "1.32.0";

/// Errors of the predictor.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    /// ONNX Runtime could not be loaded.
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
    /// The model could not be loaded or is not what vrprops exports.
    #[error("model '{path}': {message}")]
    Model {
        /// The model file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Bad input.
    #[error("predict: {0}")]
    Invalid(String),
    /// ONNX Runtime failed while running.
    #[error("ONNX Runtime run failed: {0}")]
    Run(String),
}

/// Converts an RGB8 HWC image of `size x size` into the network's normalised CHW f32 layout
/// with the training normalisation ([`IMAGE_MEAN`], [`IMAGE_STD`]), appending to `out`.
pub fn image_to_chw(rgb: &[u8], size: usize, out: &mut Vec<f32>) -> Result<(), PredictError> {
    image_to_chw_with(rgb, size, &IMAGE_MEAN, &IMAGE_STD, out)
}

/// [`image_to_chw`] with the normalisation `mean`, `std` (per channel, RGB in `[0, 1]`; a
/// prop's `image_mean` and `image_std`).
pub fn image_to_chw_with(
    rgb: &[u8],
    size: usize,
    mean: &[f32; 3],
    std: &[f32; 3],
    out: &mut Vec<f32>,
) -> Result<(), PredictError> {
    if rgb.len() != 3 * size * size {
        return Err(PredictError::Invalid(format!(
            "{} bytes are not a {size}x{size} RGB8 image",
            rgb.len()
        )));
    }
    let base = out.len();
    out.resize(base + 3 * size * size, 0.0);
    let plane = size * size;
    let lut: [[f32; 256]; 3] =
        std::array::from_fn(|c| std::array::from_fn(|v| (v as f32 / 255.0 - mean[c]) / std[c]));
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[base + c * plane + i] = lut[c][px[c] as usize];
        }
    }
    Ok(())
}

/// Where the ONNX Runtime library is looked for, in order (existing files only).
pub fn runtime_candidates() -> Vec<PathBuf> {
    let name = format!("libonnxruntime.so.{ORT_VERSION}");
    let mut c = Vec::new();
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        c.push(PathBuf::from(p));
    }
    let beside = |dir: &Path, c: &mut Vec<PathBuf>| {
        for n in [
            name.as_str(),
            "libonnxruntime.so",
            "libonnxruntime.dylib",
            "onnxruntime.dll",
        ] {
            c.push(dir.join(n));
        }
    };
    if let Ok(exe) = std::env::current_exe() {
        if let Some(d) = exe.parent() {
            beside(d, &mut c);
        }
    }
    if let Ok(maps) = std::fs::read_to_string("/proc/self/maps") {
        if let Some(lib) = maps
            .lines()
            .filter_map(|l| l.split_whitespace().nth(5))
            .find(|p| p.contains("libvrprops"))
        {
            if let Some(d) = Path::new(lib).parent() {
                beside(d, &mut c);
            }
        }
    }
    c.push(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(".tools/onnxruntime/lib")
            .join(&name),
    );
    c
}

static ENVIRONMENT: std::sync::Mutex<Option<ort::environment::Environment>> =
    std::sync::Mutex::new(None);

/// Loads ONNX Runtime (once per process) and returns its environment.
pub fn environment() -> Result<ort::environment::Environment, PredictError> {
    let mut guard = ENVIRONMENT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(e) = guard.as_ref() {
        return Ok(e.clone());
    }
    let candidates = runtime_candidates();
    let explicit = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from);
    let mut tried = Vec::new();
    for path in &candidates {
        if !path.is_file() {
            tried.push(format!("{} (not there)", path.display()));
            if explicit.as_ref() == Some(path) {
                return Err(PredictError::Runtime(format!(
                    "ORT_DYLIB_PATH={} does not exist; point it at libonnxruntime.so.{ORT_VERSION} \
                     (from the PyPI wheel onnxruntime=={ORT_VERSION}: onnxruntime/capi/)",
                    path.display()
                )));
            }
            continue;
        }
        let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.clone());
        let loaded = std::panic::catch_unwind(|| {
            ort::init_from(&abs)
                .map_err(|e| e.to_string())
                .and_then(|b| b.with_name("vrprops").build().map_err(|e| e.to_string()))
        });
        match loaded {
            Ok(Ok(env)) => {
                *guard = Some(env.clone());
                return Ok(env);
            }
            Ok(Err(e)) => tried.push(format!("{} ({e})", abs.display())),
            Err(_) => tried.push(format!("{} (loading it panicked)", abs.display())),
        }
    }
    Err(PredictError::Runtime(format!(
        "no usable ONNX Runtime library (>= 1.{} needed). Tried: {}. Install it with \
         `bash scripts/setup.sh` (takes libonnxruntime.so.{ORT_VERSION} from the PyPI wheel \
         onnxruntime=={ORT_VERSION}), or set ORT_DYLIB_PATH to the library, or put it beside the \
         executable or libvrprops",
        ort::MINOR_VERSION,
        tried.join("; ")
    )))
}

/// Where ONNX Runtime runs the network. A provider that the loaded ONNX Runtime library lacks
/// (the PyPI `onnxruntime` wheel's library is CPU-only; CUDA needs the `onnxruntime-gpu` one
/// with CUDA and cuDNN, DirectML the Windows `onnxruntime-directml` one), or that fails to start,
/// falls back to the CPU, and [`Predictor::provider_note`] says why.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum ExecutionProvider {
    /// ONNX Runtime's CPU provider.
    #[default]
    Cpu,
    /// NVIDIA CUDA (`CUDAExecutionProvider`), device 0.
    Cuda,
    /// DirectML on Windows (`DmlExecutionProvider`): any DirectX 12 GPU.
    #[value(name = "directml")]
    #[serde(rename = "directml")]
    DirectMl,
}

impl ExecutionProvider {
    /// ONNX Runtime's name for it.
    pub fn ort_name(self) -> &'static str {
        match self {
            ExecutionProvider::Cpu => "CPUExecutionProvider",
            ExecutionProvider::Cuda => "CUDAExecutionProvider",
            ExecutionProvider::DirectMl => "DmlExecutionProvider",
        }
    }

    /// The fixed number of the C API (`VRP_PROVIDER_*`): 0 CPU, 1 CUDA, 2 DirectML.
    pub fn from_code(code: i32) -> Option<ExecutionProvider> {
        match code {
            0 => Some(ExecutionProvider::Cpu),
            1 => Some(ExecutionProvider::Cuda),
            2 => Some(ExecutionProvider::DirectMl),
            _ => None,
        }
    }
}

/// ONNX Runtime intra-op threads by default: one. The compact network runs fastest on one
/// (bench_track, room: 0.45 ms a frame against 0.52 ms on two, and 4.5 against 5.0 ms of CPU a
/// tracked frame), and a tracker then never takes more than the inference thread's core from
/// the game; a large network (the `paper` preset) gains from more (0: all cores).
pub const DEFAULT_THREADS: usize = 1;

/// Settings of a [`Predictor`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PredictorOptions {
    /// ONNX Runtime intra-op threads (0: ONNX Runtime's default, all cores). Default 1
    /// ([`DEFAULT_THREADS`]).
    pub threads: usize,
    /// Where the network runs (falling back to the CPU, see [`ExecutionProvider`]).
    pub provider: ExecutionProvider,
}

impl Default for PredictorOptions {
    fn default() -> Self {
        PredictorOptions {
            threads: DEFAULT_THREADS,
            provider: ExecutionProvider::Cpu,
        }
    }
}

/// `b` with the provider `want` appended, or `b` as it was with why not: the provider is not in
/// the loaded library, or it failed to start (a missing CUDA or cuDNN library, no device).
fn with_provider(
    b: ort::session::builder::SessionBuilder,
    want: ExecutionProvider,
) -> (
    ort::session::builder::SessionBuilder,
    ExecutionProvider,
    Option<String>,
) {
    use ort::ep::ExecutionProvider as _;
    let (available, dispatch) = match want {
        ExecutionProvider::Cpu => return (b, want, None),
        ExecutionProvider::Cuda => (
            ort::ep::CUDA::is_available(),
            ort::ep::CUDA::default().build().error_on_failure(),
        ),
        ExecutionProvider::DirectMl => (
            ort::ep::DirectML::is_available(),
            ort::ep::DirectML::default().build().error_on_failure(),
        ),
    };
    let name = want.ort_name();
    match available {
        Ok(true) => {}
        Ok(false) => {
            return (
                b,
                ExecutionProvider::Cpu,
                Some(format!(
                    "{name} is not in the loaded ONNX Runtime library (a CPU-only build): the \
                     network runs on the CPU. For CUDA point ORT_DYLIB_PATH at the library of the \
                     onnxruntime-gpu wheel (with CUDA 12 and cuDNN 9 installed); for DirectML, at \
                     onnxruntime-directml's onnxruntime.dll"
                )),
            )
        }
        Err(e) => {
            return (
                b,
                ExecutionProvider::Cpu,
                Some(format!(
                    "cannot ask ONNX Runtime for its providers ({e}): the network runs on the CPU"
                )),
            )
        }
    }
    match b.with_execution_providers([dispatch]) {
        Ok(b) => (b, want, None),
        Err(e) => {
            let msg = e.to_string();
            (
                e.recover(),
                ExecutionProvider::Cpu,
                Some(format!(
                    "{name} did not start ({msg}): the network runs on the CPU"
                )),
            )
        }
    }
}

/// A loaded `model.onnx`.
#[derive(Debug)]
pub struct Predictor {
    session: Session,
    run_options: Arc<RunFlag>,
    path: PathBuf,
    input: String,
    output: String,
    size: usize,
    params: usize,
    provider: ExecutionProvider,
    provider_note: Option<String>,
}

/// Cancels the runs of one [`Predictor`] from another thread (ONNX Runtime's terminate flag): a
/// run in progress returns an error soon after, and every later run fails at once until
/// [`Canceller::reset`]. `Send + Sync + Clone`.
#[derive(Clone, Debug)]
pub struct Canceller(Arc<RunFlag>);

impl Canceller {
    /// Makes the run in progress, and every later one, fail.
    pub fn cancel(&self) {
        let _ = self.0 .0.terminate();
    }

    /// Lets runs run again.
    pub fn reset(&self) {
        let _ = self.0 .0.unterminate();
    }
}

/// The run options every run of a predictor uses: their terminate flag cancels.
struct RunFlag(ort::session::RunOptions);

impl std::fmt::Debug for RunFlag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RunFlag")
    }
}

/// Largest model file read: 1 GB (ResNet-34 in f32 is 85 MB; ONNX protobufs stop at 2 GB).
const MAX_MODEL_BYTES: u64 = 1 << 30;

impl Predictor {
    /// Loads `model` (input `image` `[N, 3, S, S]`, output `params` `[N, P]`).
    pub fn load(model: &Path, opt: &PredictorOptions) -> Result<Predictor, PredictError> {
        let env = environment()?;
        let merr = |message: String| PredictError::Model {
            path: model.to_path_buf(),
            message,
        };
        if !model.is_file() {
            return Err(merr(
                "no such file; build the prop first (vrprops train / build)".into(),
            ));
        }
        // No spinning: ONNX Runtime's pool otherwise busy-waits for the next frame's work,
        // burning the cores a game needs (about 10 ms of CPU per 33 ms camera frame).
        let mut b = Session::builder(&env)
            .map_err(|e| merr(e.to_string()))?
            .with_intra_op_spinning(false)
            .map_err(|e| merr(e.to_string()))?
            .with_inter_op_spinning(false)
            .map_err(|e| merr(e.to_string()))?;
        if opt.threads > 0 {
            b = b
                .with_intra_threads(opt.threads)
                .map_err(|e| merr(e.to_string()))?;
        }
        let (mut b, provider, provider_note) = with_provider(b, opt.provider);
        // From memory: a bounded read of a regular file, and no external-data files, whose
        // names inside the graph could point anywhere.
        let bytes = crate::fsio::read_limited(model, MAX_MODEL_BYTES)
            .map_err(|e| merr(format!("cannot read it: {e}")))?;
        let session = b
            .commit_from_memory(&bytes)
            .map_err(|e| merr(format!("ONNX Runtime cannot load it: {e}")))?;
        let (Some(inp), Some(out)) = (session.inputs().first(), session.outputs().first()) else {
            return Err(merr("the graph has no input or no output".into()));
        };
        let (input, output) = (inp.name().to_string(), out.name().to_string());
        let dims = |o: &ort::value::Outlet| -> Option<Vec<i64>> {
            o.dtype()
                .tensor_shape()
                .map(|s| s.iter().copied().collect())
        };
        let ishape = dims(inp).ok_or_else(|| merr("the input is not a tensor".into()))?;
        let oshape = dims(out).ok_or_else(|| merr("the output is not a tensor".into()))?;
        if ishape.len() != 4 || ishape[1] != 3 || ishape[2] <= 0 || ishape[2] != ishape[3] {
            return Err(merr(format!(
                "input '{input}' has shape {ishape:?}; expected [N, 3, S, S]"
            )));
        }
        if oshape.len() != 2 || oshape[1] <= 0 {
            return Err(merr(format!(
                "output '{output}' has shape {oshape:?}; expected [N, P]"
            )));
        }
        let run_options = ort::session::RunOptions::new()
            .map_err(|e| merr(format!("ONNX Runtime run options: {e}")))?;
        Ok(Predictor {
            session,
            run_options: Arc::new(RunFlag(run_options)),
            path: model.to_path_buf(),
            input,
            output,
            size: ishape[2] as usize,
            params: oshape[1] as usize,
            provider,
            provider_note,
        })
    }

    /// Where the network runs: the provider asked for, or the CPU after a fallback.
    pub fn provider(&self) -> ExecutionProvider {
        self.provider
    }

    /// Why the provider asked for is not the one used (`None`: it is).
    pub fn provider_note(&self) -> Option<&str> {
        self.provider_note.as_deref()
    }

    /// A handle that cancels this predictor's runs from another thread.
    pub fn canceller(&self) -> Canceller {
        Canceller(Arc::clone(&self.run_options))
    }

    /// Input side, pixels.
    pub fn input_size(&self) -> usize {
        self.size
    }

    /// Outputs per image.
    pub fn output_count(&self) -> usize {
        self.params
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs a batch: `input` is `n x 3 x S x S` normalised f32 (see [`image_to_chw`]); returns
    /// `n x P` standardised outputs.
    pub fn predict(&mut self, input: &[f32], n: usize) -> Result<Vec<f32>, PredictError> {
        let per = 3 * self.size * self.size;
        if n == 0 || input.len() != n * per {
            return Err(PredictError::Invalid(format!(
                "{} values are not {n} images of 3x{s}x{s}",
                input.len(),
                s = self.size
            )));
        }
        let t = TensorRef::from_array_view(([n, 3, self.size, self.size], input))
            .map_err(|e| PredictError::Run(e.to_string()))?;
        let outputs = self
            .session
            .run_with_options(ort::inputs![self.input.as_str() => t], &self.run_options.0)
            .map_err(|e| PredictError::Run(e.to_string()))?;
        let v = outputs
            .get(&self.output)
            .ok_or_else(|| PredictError::Run(format!("no output '{}'", self.output)))?;
        let (shape, data) = v
            .try_extract_tensor::<f32>()
            .map_err(|e| PredictError::Run(e.to_string()))?;
        if data.len() != n * self.params {
            return Err(PredictError::Run(format!(
                "output shape {shape:?}, expected [{n}, {}]",
                self.params
            )));
        }
        Ok(data.to_vec())
    }

    /// Runs one preprocessed RGB8 crop (`S x S x 3`).
    pub fn predict_image(&mut self, rgb: &[u8]) -> Result<Vec<f32>, PredictError> {
        let mut x = Vec::with_capacity(3 * self.size * self.size);
        image_to_chw(rgb, self.size, &mut x)?;
        self.predict(&x, 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_is_chw_imagenet() {
        let img = [255u8, 0, 128, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        let mut v = Vec::new();
        image_to_chw(&img, 2, &mut v).unwrap();
        assert_eq!(v.len(), 12);
        assert!((v[0] - (1.0 - 0.485) / 0.229).abs() < 1e-6);
        assert!((v[4] - (0.0 - 0.456) / 0.224).abs() < 1e-6);
        assert!((v[8] - (128.0 / 255.0 - 0.406) / 0.225).abs() < 1e-6);
        assert!(image_to_chw(&img[..11], 2, &mut v).is_err());
    }

    #[test]
    fn a_missing_model_is_an_error_not_a_panic() {
        match Predictor::load(
            Path::new("/nonexistent/model.onnx"),
            &PredictorOptions::default(),
        ) {
            Err(PredictError::Model { .. }) | Err(PredictError::Runtime(_)) => {}
            other => panic!("{other:?}"),
        }
    }
}
