//! The GPU training path (cargo feature `gpu`) on whatever adapter wgpu finds: in CI, Mesa's
//! lavapipe (software Vulkan from `mesa-vulkan-drivers`, installed by scripts/setup.sh), so the
//! path is tested on machines without a GPU. On the same seed and batch, the first step's loss
//! matches the CPU backend's; the export of the GPU-trained network runs in ONNX Runtime with
//! the GPU network's outputs; the GPU checkpoint resumes on the CPU.
//!
//! Without an adapter the test says so and passes, unless `VRPROPS_REQUIRE_GPU` is set (CI sets
//! it where it installed lavapipe).
#![cfg(feature = "gpu")]

mod common;

use burn::module::Module;
use std::sync::Arc;
use vrprops::dataset::{DatasetConfig, Generator};
use vrprops::track::{image_to_chw, Predictor, PredictorOptions};
use vrprops::train::{self, device, Data, ResNet, RunOptions, TrainConfig, TrainDevice};

fn tiny_generator(seed: u64) -> Arc<Generator> {
    let cfg = DatasetConfig {
        input_size: 64,
        ..Default::default()
    };
    Arc::new(Generator::new(&common::soft_sponge(), &cfg, seed).unwrap())
}

/// The tiny preset cut to two steps of 8 and 8 validation samples: lavapipe runs every kernel
/// on the CPU.
fn short_config() -> TrainConfig {
    let mut cfg = TrainConfig::preset("tiny").unwrap();
    cfg.epochs = 1;
    cfg.epoch_samples = 16;
    cfg.val_samples = 8;
    cfg.seed = 17;
    cfg
}

/// The first step's loss and the report of a run on `device`.
fn first_step(
    cfg: &TrainConfig,
    g: &Arc<Generator>,
    out: &std::path::Path,
    device: TrainDevice,
    resume: bool,
) -> (Option<f32>, train::TrainReport) {
    let mut first = None;
    let opts = RunOptions {
        resume,
        init: None,
        device,
    };
    let report = train::train(cfg, Data::Online(g.clone()), out, &opts, &mut |p| {
        if let train::Progress::Step { loss, .. } = p {
            first.get_or_insert(loss);
        }
    })
    .unwrap();
    (first, report)
}

#[test]
fn gpu_training_matches_the_cpu_exports_and_resumes_on_the_cpu() {
    let sel = match device::select(TrainDevice::Gpu) {
        Ok(s) => s,
        Err(e) if std::env::var_os("VRPROPS_REQUIRE_GPU").is_none() => {
            eprintln!("SKIPPED: no wgpu adapter here ({e})");
            return;
        }
        Err(e) => panic!("VRPROPS_REQUIRE_GPU is set but {e}"),
    };
    eprintln!("{}", sel.describe());
    let t = tempfile::tempdir().unwrap();
    let cfg = short_config();
    let g = tiny_generator(3);
    let (cpu_loss, _) = first_step(&cfg, &g, &t.path().join("cpu"), TrainDevice::Cpu, false);
    let t0 = std::time::Instant::now();
    let gpu_dir = t.path().join("gpu");
    let (gpu_loss, report) = first_step(&cfg, &g, &gpu_dir, TrainDevice::Gpu, false);
    eprintln!(
        "two steps and validation on the GPU: {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    let (c, w) = (cpu_loss.unwrap(), gpu_loss.unwrap());
    let rel = ((c - w) / c).abs();
    eprintln!("first-step loss: cpu {c}, gpu {w}, relative difference {rel:e}");
    assert!(rel < 1e-3, "cpu {c} gpu {w}");
    assert!(
        report.device.starts_with("training on wgpu"),
        "{}",
        report.device
    );

    // The export (traced on the CPU from the GPU's checkpoint) against the GPU network.
    let mut net = cfg.net.clone();
    net.outputs = report.layout.len();
    let on_gpu = ResNet::new(&net, &sel.device)
        .try_load_file(gpu_dir.join("checkpoint/best.bpk"))
        .unwrap();
    let mut x = Vec::new();
    let mut s = vrprops::dataset::Scratch::default();
    for i in 1000..1004 {
        image_to_chw(&g.sample(i, &mut s).unwrap().image, 64, &mut x).unwrap();
    }
    let gpu_out = train::predict_batches(&on_gpu, &x, 4, 64, net.outputs).unwrap();
    match Predictor::load(
        &gpu_dir.join("model.onnx"),
        &PredictorOptions {
            threads: 1,
            ..Default::default()
        },
    ) {
        Ok(mut p) => {
            let ort_out = p.predict(&x, 4).unwrap();
            let diff = gpu_out
                .iter()
                .zip(&ort_out)
                .map(|(a, b)| (a - b).abs() / a.abs().max(1.0))
                .fold(0f32, f32::max);
            eprintln!("max |GPU network - ONNX Runtime| (relative above 1) = {diff:e}");
            assert!(diff < 1e-3, "{diff}");
        }
        Err(e) if std::env::var_os("VRPROPS_REQUIRE_TOOLS").is_none() => {
            eprintln!("SKIPPED the ONNX Runtime check: {e}")
        }
        Err(e) => panic!("ONNX Runtime: {e}"),
    }

    // The GPU checkpoint goes on on the CPU.
    let mut more = cfg.clone();
    more.epochs = 2;
    let (_, resumed) = first_step(&more, &g, &gpu_dir, TrainDevice::Cpu, true);
    assert_eq!(resumed.history.len(), 2);
    assert_eq!(resumed.history[0], report.history[0]);
    assert!(resumed.device.starts_with("training on cpu"));
}

/// `vrprops train --device gpu` as a user runs it: the progress says where it trains, and
/// `train.json` records it; `--device auto` on a machine with only a software adapter trains on
/// the CPU and says why.
#[test]
fn the_cli_says_where_it_trains() {
    if device::select(TrainDevice::Gpu).is_err()
        && std::env::var_os("VRPROPS_REQUIRE_GPU").is_none()
    {
        eprintln!("SKIPPED: no wgpu adapter here");
        return;
    }
    let t = tempfile::tempdir().unwrap();
    let d = |n: &str| t.path().join(n).to_str().unwrap().to_string();
    let run = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_vrprops"))
            .args(args)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    run(&["demo-object", "box", "-o", &d("box.glb")]);
    for (device, out) in [("gpu", "gpu"), ("auto", "auto")] {
        let stdout = run(&[
            "train",
            "--online",
            &d("box.glb"),
            "--preset",
            "tiny",
            "--epochs",
            "1",
            "--epoch-samples",
            "16",
            "--test-samples",
            "0",
            "--device",
            device,
            "--progress",
            "json",
            "-o",
            &d(out),
        ]);
        let said: Vec<String> = stdout
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|v| v["message"].as_str().map(str::to_string))
            .filter(|m| m.starts_with("training on "))
            .collect();
        eprintln!("--device {device}: {said:?}");
        assert_eq!(said.len(), 1, "{stdout}");
        let report: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(t.path().join(out).join("train.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(report["device"].as_str().unwrap(), said[0]);
        let hardware = device::adapters().iter().any(|a| a.is_hardware());
        match device {
            "gpu" => assert!(said[0].starts_with("training on wgpu: "), "{}", said[0]),
            _ if !hardware => assert!(
                said[0].starts_with("training on cpu: ") && said[0].contains("no GPU"),
                "{}",
                said[0]
            ),
            _ => assert!(said[0].starts_with("training on wgpu: "), "{}", said[0]),
        }
        assert!(t.path().join(out).join("model.onnx").is_file());
    }
}
