//! Where training runs: burn's `flex` CPU backend, its `wgpu` backend (Vulkan, Metal, DirectX 12;
//! cargo feature `gpu`) or its CUDA backend (cargo feature `cuda`).
//!
//! burn 0.22's tensors carry no backend type: the device picks the backend, so the model, the
//! training step and the checkpoints are the same code and the same files on every backend.
//! The network is always initialised on the CPU from the run's seed and then moved, so a run
//! starts from the same weights whatever it trains on, and the ONNX export is always traced on
//! the CPU from the best checkpoint.
//!
//! [`TrainDevice::Auto`] takes a hardware GPU when one is usable and the CPU otherwise. Software
//! adapters (Mesa's lavapipe/llvmpipe, WARP, SwiftShader) are never taken by `auto`: they are
//! slower than the flex backend. [`TrainDevice::Gpu`] takes whatever adapter wgpu offers, a
//! software one included: that is how CI tests the GPU path on machines without a GPU.
//!
//! Threading: [`select`] may be called from any thread; the wgpu runtime is initialised once per
//! process and shared by every later selection.

#[cfg(any(feature = "gpu", feature = "cuda"))]
use super::guarded;
use super::TrainError;
pub use crate::stages::train::TrainDevice;
use burn::tensor::Device;
#[cfg(any(feature = "gpu", feature = "cuda"))]
use burn::tensor::Tensor;

/// The backend a selected device runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// burn's pure-Rust CPU backend, on the global rayon pool.
    Flex,
    /// burn's wgpu backend.
    Wgpu,
    /// burn's CUDA backend.
    Cuda,
}

impl Backend {
    /// Its name in `train.json` and messages.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Flex => "cpu",
            Backend::Wgpu => "wgpu",
            Backend::Cuda => "cuda",
        }
    }
}

/// A device to train on, with what it is.
#[derive(Debug, Clone)]
pub struct Selected {
    /// The device, without autodiff.
    pub device: Device,
    /// Its backend.
    pub backend: Backend,
    /// The adapter: `"CPU (flex, N threads)"`, or the GPU's name with its API and type.
    pub name: String,
    /// Why `auto` took the CPU, or a caveat about the adapter taken (a software rasteriser).
    pub note: Option<String>,
}

/// Two selections are equal when they name the same backend, adapter and note.
impl PartialEq for Selected {
    fn eq(&self, other: &Selected) -> bool {
        (self.backend, &self.name, &self.note) == (other.backend, &other.name, &other.note)
    }
}

impl Selected {
    /// The CPU.
    pub fn cpu(note: Option<String>) -> Selected {
        Selected {
            device: Device::flex(),
            backend: Backend::Flex,
            name: format!("CPU (flex, {} threads)", rayon::current_num_threads()),
            note,
        }
    }

    /// One line for the user: the backend, the adapter and the note.
    pub fn describe(&self) -> String {
        let mut s = format!("training on {}: {}", self.backend.name(), self.name);
        if let Some(n) = &self.note {
            s.push_str(" (");
            s.push_str(n);
            s.push(')');
        }
        s
    }
}

/// What a graphics adapter is, as wgpu reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Adapter {
    /// Its name, e.g. `"NVIDIA GeForce GTX 1070"` or `"llvmpipe (LLVM 15.0.6, 256 bits)"`.
    pub name: String,
    /// Its graphics API: `"Vulkan"`, `"Metal"`, `"Dx12"`, `"Gl"`.
    pub api: String,
    /// `"discrete"`, `"integrated"`, `"virtual"`, `"cpu"` or `"other"`.
    pub kind: String,
}

impl Adapter {
    /// Whether it is real GPU hardware (not a software rasteriser).
    pub fn is_hardware(&self) -> bool {
        matches!(self.kind.as_str(), "discrete" | "integrated" | "virtual")
    }

    /// `name (api, kind)`.
    pub fn describe(&self) -> String {
        format!("{} ({}, {})", self.name, self.api, self.kind)
    }
}

/// The graphics adapters wgpu finds (empty without the `gpu` feature).
pub fn adapters() -> Vec<Adapter> {
    #[cfg(feature = "gpu")]
    {
        wgpu_adapters()
    }
    #[cfg(not(feature = "gpu"))]
    {
        Vec::new()
    }
}

#[cfg(feature = "gpu")]
fn wgpu_adapters() -> Vec<Adapter> {
    use burn::tensor::wgpu::wgpu;
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let found = block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    found
        .into_iter()
        .map(|a| {
            let info = a.get_info();
            Adapter {
                name: info.name,
                api: format!("{:?}", info.backend),
                kind: match info.device_type {
                    wgpu::DeviceType::DiscreteGpu => "discrete",
                    wgpu::DeviceType::IntegratedGpu => "integrated",
                    wgpu::DeviceType::VirtualGpu => "virtual",
                    wgpu::DeviceType::Cpu => "cpu",
                    wgpu::DeviceType::Other => "other",
                }
                .into(),
            }
        })
        .collect()
}

/// Polls a future that native wgpu resolves at once (adapter enumeration) to its end, for at most
/// ten seconds; `None`-like empty results on a timeout are the caller's "no adapter".
#[cfg(feature = "gpu")]
fn block_on<T: Default>(f: impl std::future::Future<Output = T>) -> T {
    let mut f = std::pin::pin!(f);
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    let t0 = std::time::Instant::now();
    loop {
        if let std::task::Poll::Ready(v) = f.as_mut().poll(&mut cx) {
            return v;
        }
        if t0.elapsed() > std::time::Duration::from_secs(10) {
            return T::default();
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

/// Checks that `device` computes: a tiny sum, run and read back. A backend that cannot start
/// (no driver, no adapter) fails here with burn's message instead of in the first step.
#[cfg(any(feature = "gpu", feature = "cuda"))]
fn probe(device: &Device, what: &str) -> Result<(), TrainError> {
    let v = guarded(what, || {
        Tensor::<1>::from_floats([1.0, 2.0, 3.5], device)
            .sum()
            .into_scalar::<f32>()
    })?;
    if (v - 6.5).abs() > 1e-6 {
        return Err(TrainError::Burn(format!("{what}: 1 + 2 + 3.5 gave {v}")));
    }
    Ok(())
}

#[cfg(feature = "gpu")]
fn wgpu_device() -> Result<Device, TrainError> {
    static RUNTIME: std::sync::OnceLock<Result<Device, String>> = std::sync::OnceLock::new();
    RUNTIME
        .get_or_init(|| {
            let d = guarded("starting wgpu", || Device::wgpu_options().init())
                .map_err(|e| e.to_string())?
                .map_err(|e| format!("starting wgpu: {e}"))?;
            probe(&d, "a first computation on wgpu").map_err(|e| e.to_string())?;
            Ok(d)
        })
        .clone()
        .map_err(TrainError::Burn)
}

#[cfg(feature = "cuda")]
fn cuda_device() -> Result<Device, TrainError> {
    static RUNTIME: std::sync::OnceLock<Result<Device, String>> = std::sync::OnceLock::new();
    RUNTIME
        .get_or_init(|| {
            let d = Device::cuda(0);
            probe(&d, "a first computation on CUDA device 0").map_err(|e| e.to_string())?;
            Ok(d)
        })
        .clone()
        .map_err(TrainError::Burn)
}

/// The device `choice` names on this machine, or why there is none.
pub fn select(choice: TrainDevice) -> Result<Selected, TrainError> {
    if choice == TrainDevice::Cpu {
        return Ok(Selected::cpu(None));
    }
    let mut tried: Vec<String> = Vec::new();
    #[cfg(feature = "cuda")]
    match cuda_device() {
        Ok(device) => {
            return Ok(Selected {
                device,
                backend: Backend::Cuda,
                name: "CUDA device 0".into(),
                note: None,
            })
        }
        Err(e) => tried.push(format!("CUDA: {e}")),
    }
    #[cfg(feature = "gpu")]
    {
        let found = adapters();
        let hardware = found.iter().find(|a| a.is_hardware());
        let usable = match (choice, hardware) {
            (_, Some(a)) => Some((a.clone(), None)),
            (TrainDevice::Gpu, None) => found.first().map(|a| {
                let note = (!a.is_hardware()).then(|| {
                    "a software rasteriser: much slower than the CPU backend, for tests".to_string()
                });
                (a.clone(), note)
            }),
            _ => None,
        };
        match usable {
            Some((a, note)) => match wgpu_device() {
                Ok(device) => {
                    return Ok(Selected {
                        device,
                        backend: Backend::Wgpu,
                        name: a.describe(),
                        note,
                    })
                }
                Err(e) => tried.push(format!("wgpu on {}: {e}", a.describe())),
            },
            None if found.is_empty() => tried.push(
                "wgpu: no graphics adapter (install the GPU's Vulkan, Metal or DirectX 12 \
                 driver)"
                    .into(),
            ),
            None => tried.push(format!(
                "wgpu: only software adapters ({})",
                found
                    .iter()
                    .map(Adapter::describe)
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
        }
    }
    #[cfg(not(any(feature = "gpu", feature = "cuda")))]
    tried.push(
        "this vrprops was built without GPU training: build it with `--features gpu` (wgpu: \
         Vulkan, Metal, DirectX 12) or `--features cuda`"
            .into(),
    );
    match choice {
        TrainDevice::Auto => Ok(Selected::cpu(Some(format!("no GPU: {}", tried.join("; "))))),
        _ => Err(TrainError::Invalid(format!(
            "--device gpu: no usable GPU: {}; use --device cpu or auto",
            tried.join("; ")
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_is_always_there_and_says_so() {
        let s = select(TrainDevice::Cpu).unwrap();
        assert_eq!(s.backend, Backend::Flex);
        assert!(s.describe().starts_with("training on cpu: CPU (flex, "));
        // auto never fails: a GPU or the CPU with the reason.
        let a = select(TrainDevice::Auto).unwrap();
        assert!(a.backend != Backend::Flex || a.note.is_some(), "{a:?}");
    }

    #[test]
    fn software_adapters_are_not_hardware() {
        let a = |kind: &str| Adapter {
            name: "x".into(),
            api: "Vulkan".into(),
            kind: kind.into(),
        };
        assert!(a("discrete").is_hardware() && a("integrated").is_hardware());
        assert!(!a("cpu").is_hardware() && !a("other").is_hardware());
    }
}
