//! The trainer (feature `train`): a tiny-preset run on samples rendered online from the demo
//! sponge with one blendshape pair. The loss falls, the checkpoint resumes, the exported ONNX
//! passes onnx.checker and ONNX Runtime gives burn's outputs, ImageNet-style initial weights load.
#![cfg(feature = "train")]

mod common;

use burn::module::Module;
use std::path::Path;
use std::sync::Arc;
use vrprops::dataset::{DatasetConfig, Generator};
use vrprops::track::{image_to_chw, Predictor, PredictorOptions};
use vrprops::train::{self, Data, NetConfig, ResNet, RunOptions, TrainConfig, TrainDevice};

/// A run on the CPU, fresh or resumed.
fn cpu(resume: bool) -> RunOptions<'static> {
    RunOptions {
        resume,
        init: None,
        device: TrainDevice::Cpu,
    }
}

fn tiny_generator(seed: u64) -> Arc<Generator> {
    let cfg = DatasetConfig {
        input_size: 64,
        ..DatasetConfig::default()
    };
    Arc::new(Generator::new(&common::soft_sponge(), &cfg, seed).unwrap())
}

#[test]
fn tiny_run_learns_exports_and_ort_agrees_with_burn() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("run");
    let mut cfg = TrainConfig::preset("tiny").unwrap();
    cfg.epochs = 4;
    let g = tiny_generator(3);
    let mut steps = 0;
    let report = train::train(&cfg, Data::Online(g.clone()), &out, &cpu(false), &mut |p| {
        if let train::Progress::Step { .. } = p {
            steps += 1;
        }
    })
    .unwrap();
    assert_eq!(steps, 4 * 12);
    let h = &report.history;
    eprintln!(
        "train loss by epoch: {:?}",
        h.iter().map(|m| m.train_loss).collect::<Vec<_>>()
    );
    assert!(
        h.last().unwrap().train_loss < h[0].train_loss,
        "the loss falls"
    );
    assert_eq!(report.layout.len(), 1 + 6);
    assert!(out.join("model.onnx").is_file() && out.join("train.json").is_file());

    ort_agrees_with_burn(&cfg, &report, &out, &g);
    // onnx.checker full check (when the onnx Python package is there; required in CI).
    let py = format!(
        "import onnx\nm=onnx.load('{}')\nonnx.checker.check_model(m, full_check=True)\nprint([i.name for i in m.graph.input], [o.name for o in m.graph.output])",
        out.join("model.onnx").display()
    );
    match std::process::Command::new("python3")
        .arg("-c")
        .arg(&py)
        .output()
    {
        Ok(o) if o.status.success() => {
            let s = String::from_utf8_lossy(&o.stdout);
            assert!(s.contains("['image'] ['params']"), "{s}");
        }
        Ok(o)
            if String::from_utf8_lossy(&o.stderr).contains("No module named 'onnx'")
                && std::env::var_os("VRPROPS_REQUIRE_TOOLS").is_none() =>
        {
            eprintln!("SKIPPED onnx.checker: the onnx Python package is not installed")
        }
        Ok(o) => panic!("onnx.checker: {}", String::from_utf8_lossy(&o.stderr)),
        Err(e) => eprintln!("SKIPPED onnx.checker: no python3 ({e})"),
    }

    // Resume: two more epochs continue the history; other settings are refused.
    cfg.epochs = 6;
    let r2 = train::train(&cfg, Data::Online(g.clone()), &out, &cpu(true), &mut |_| {}).unwrap();
    assert_eq!(r2.history.len(), 6);
    let key = |m: &train::EpochMetrics| (m.epoch, m.train_loss, m.mse_per_param);
    assert_eq!(
        r2.history[..4].iter().map(key).collect::<Vec<_>>(),
        report.history.iter().map(key).collect::<Vec<_>>()
    );
    assert!(r2.history[5].elapsed_s > report.history[3].elapsed_s);
    let mut other = cfg.clone();
    other.batch = 4;
    assert!(train::train(&other, Data::Online(g), &out, &cpu(true), &mut |_| {}).is_err());
}

/// ONNX Runtime on `out/model.onnx` against burn on `out/checkpoint/best.bpk`, on five samples
/// of `g`: max abs difference < 1e-4, and batch 1 equals the first of the batch.
fn ort_agrees_with_burn(cfg: &TrainConfig, report: &train::TrainReport, out: &Path, g: &Generator) {
    let mut net = cfg.net.clone();
    net.outputs = report.layout.len();
    let best = ResNet::new(&net, &burn::tensor::Device::flex())
        .try_load_file(out.join("checkpoint/best.bpk"))
        .unwrap();
    let mut x = Vec::new();
    let mut s = vrprops::dataset::Scratch::default();
    for i in 1000..1005 {
        image_to_chw(&g.sample(i, &mut s).unwrap().image, 64, &mut x).unwrap();
    }
    let burn_out = train::predict_batches(&best, &x, 5, 64, net.outputs).unwrap();
    match Predictor::load(
        &out.join("model.onnx"),
        &PredictorOptions {
            threads: 1,
            ..Default::default()
        },
    ) {
        Ok(mut p) => {
            assert_eq!((p.input_size(), p.output_count()), (64, 7));
            let ort_out = p.predict(&x, 5).unwrap();
            let one = p.predict(&x[..3 * 64 * 64], 1).unwrap();
            let diff = burn_out
                .iter()
                .zip(&ort_out)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            eprintln!("max |burn - ONNX Runtime| = {diff:e}");
            assert!(diff < 1e-4, "{diff}");
            assert_eq!(
                &one[..],
                &ort_out[..7],
                "batch 1 equals the first of the batch"
            );
        }
        Err(e) if std::env::var_os("VRPROPS_REQUIRE_TOOLS").is_none() => {
            eprintln!("SKIPPED the ONNX Runtime comparison: {e}")
        }
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn the_spatial_and_mlp_heads_export_and_ort_agrees_with_burn() {
    for head in [train::Head::Spatial, train::Head::Mlp] {
        let t = tempfile::tempdir().unwrap();
        let out = t.path().join("run");
        let mut cfg = TrainConfig::preset("tiny").unwrap();
        cfg.epochs = 1;
        cfg.net.head = head;
        let g = tiny_generator(5);
        let report = train::train(
            &cfg,
            Data::Online(g.clone()),
            &out,
            &cpu(false),
            &mut |_| {},
        )
        .unwrap();
        eprintln!("{head:?}:");
        ort_agrees_with_burn(&cfg, &report, &out, &g);
    }
}

/// A safetensors file with torchvision's key names for a width-8 `[1, 1, 1, 1]` ResNet.
fn write_torchvision_like(path: &Path, outputs: usize) {
    let w = 8usize;
    let mut tensors: Vec<(String, Vec<usize>, f32)> =
        vec![("conv1.weight".into(), vec![w, 3, 7, 7], 0.125)];
    let bn = |name: &str, c: usize, t: &mut Vec<(String, Vec<usize>, f32)>| {
        t.push((format!("{name}.weight"), vec![c], 1.0));
        t.push((format!("{name}.bias"), vec![c], 0.0));
        t.push((format!("{name}.running_mean"), vec![c], 0.0));
        t.push((format!("{name}.running_var"), vec![c], 1.0));
    };
    bn("bn1", w, &mut tensors);
    let widths = [(w, w), (w, 2 * w), (2 * w, 4 * w), (4 * w, 8 * w)];
    for (l, &(i, o)) in widths.iter().enumerate() {
        let p = format!("layer{}.0", l + 1);
        tensors.push((format!("{p}.conv1.weight"), vec![o, i, 3, 3], 0.01));
        bn(&format!("{p}.bn1"), o, &mut tensors);
        tensors.push((format!("{p}.conv2.weight"), vec![o, o, 3, 3], 0.01));
        bn(&format!("{p}.bn2"), o, &mut tensors);
        if i != o {
            tensors.push((format!("{p}.downsample.0.weight"), vec![o, i, 1, 1], 0.02));
            bn(&format!("{p}.downsample.1"), o, &mut tensors);
        }
    }
    // A 1000-class ImageNet head, which must be skipped.
    tensors.push(("fc.weight".into(), vec![1000, 8 * w], 0.0));
    tensors.push(("fc.bias".into(), vec![1000], 0.0));
    let _ = outputs;
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (name, shape, v) in &tensors {
        let n: usize = shape.iter().product();
        let start = data.len();
        for _ in 0..n {
            data.extend_from_slice(&v.to_le_bytes());
        }
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [start, data.len()]}),
        );
    }
    let mut h = serde_json::to_vec(&header).unwrap();
    while h.len() % 8 != 0 {
        h.push(b' ');
    }
    let mut bytes = (h.len() as u64).to_le_bytes().to_vec();
    bytes.extend(h);
    bytes.extend(data);
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn imagenet_style_weights_initialise_the_network() {
    let t = tempfile::tempdir().unwrap();
    let f = t.path().join("resnet.safetensors");
    write_torchvision_like(&f, 7);
    let net = NetConfig {
        blocks: [1, 1, 1, 1],
        width: 8,
        input_size: 64,
        outputs: 7,
        head: train::Head::Pool,
    };
    let dev = burn::tensor::Device::flex();
    let fresh = ResNet::new(&net, &dev);
    assert!(fresh.stem_weights().iter().any(|&v| v != 0.125));
    let loaded = train::load_init(fresh, &f).unwrap();
    let w = loaded.stem_weights();
    assert_eq!(w.len(), 8 * 3 * 7 * 7);
    assert!(
        w.iter().all(|&v| v == 0.125),
        "the stem took the file's weights"
    );
    // Not a weights file: an error, not a panic.
    std::fs::write(t.path().join("bad.safetensors"), b"nonsense").unwrap();
    assert!(train::load_init(ResNet::new(&net, &dev), &t.path().join("bad.safetensors")).is_err());
}
