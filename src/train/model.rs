//! The ResNet family (BasicBlock: ResNet-18 `[2, 2, 2, 2]`, ResNet-34 `[3, 4, 6, 3]`, and
//! shallower CPU variants) with a configurable base width, input size and output count.
//!
//! Input `[N, 3, S, S]` normalised RGB (see [`crate::track::image_to_chw`]), output `[N, P]`
//! standardised targets. Stem: 7x7 conv stride 2, batch norm, ReLU, 3x3 max pool stride 2; four
//! stages of widths `w, 2w, 4w, 8w` (strides 1, 2, 2, 2); global average pool; linear head.
//! Parameter paths are torchvision's (`conv1`, `bn1`, `layer1.0.conv1`, ...,
//! `layer2.0.downsample.conv` for torchvision's `downsample.0`), so ImageNet weights load with a
//! two-rule key remapping when the width is 64.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig, MaxPool2d, MaxPool2dConfig};
use burn::nn::{
    BatchNorm, BatchNormConfig, Initializer, Linear, LinearConfig, PaddingConfig2d, Relu,
};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// The network's shape.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Blocks per stage (`[2, 2, 2, 2]`: ResNet-18; `[3, 4, 6, 3]`: ResNet-34).
    pub blocks: [usize; 4],
    /// Channels of the stem and first stage (64 in torchvision).
    pub width: usize,
    /// Input side, pixels.
    pub input_size: usize,
    /// Outputs.
    pub outputs: usize,
}

impl NetConfig {
    /// Checks sizes.
    pub fn validate(&self) -> Result<(), String> {
        if self.blocks.iter().any(|&b| b == 0 || b > 16) {
            return Err(format!("blocks {:?} must each be 1..=16", self.blocks));
        }
        if !(4..=256).contains(&self.width) {
            return Err(format!("width {} must be 4..=256", self.width));
        }
        if !(32..=1024).contains(&self.input_size) {
            return Err(format!("input size {} must be 32..=1024", self.input_size));
        }
        if !(1..=4096).contains(&self.outputs) {
            return Err(format!("outputs {} must be 1..=4096", self.outputs));
        }
        Ok(())
    }

    /// A short name, e.g. `resnet18-w16-128`.
    pub fn name(&self) -> String {
        let depth = 2 + 2 * self.blocks.iter().sum::<usize>();
        format!("resnet{depth}-w{}-{}", self.width, self.input_size)
    }
}

/// A projection shortcut (torchvision's `downsample`: 1x1 conv + batch norm).
#[derive(Module, Debug)]
pub struct Downsample {
    conv: Conv2d,
    bn: BatchNorm,
}

/// The two-3x3-convolution residual block.
#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    relu: Relu,
    conv2: Conv2d,
    bn2: BatchNorm,
    downsample: Option<Downsample>,
}

fn conv3x3(i: usize, o: usize, s: usize, d: &Device) -> Conv2d {
    Conv2dConfig::new([i, o], [3, 3])
        .with_stride([s, s])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .with_bias(false)
        .with_initializer(Initializer::KaimingNormal {
            gain: core::f64::consts::SQRT_2,
            fan_out_only: true,
        })
        .init(d)
}

impl BasicBlock {
    fn new(i: usize, o: usize, s: usize, d: &Device) -> Self {
        BasicBlock {
            conv1: conv3x3(i, o, s, d),
            bn1: BatchNormConfig::new(o).init(d),
            relu: Relu::new(),
            conv2: conv3x3(o, o, 1, d),
            bn2: BatchNormConfig::new(o).init(d),
            downsample: (i != o || s != 1).then(|| Downsample {
                conv: Conv2dConfig::new([i, o], [1, 1])
                    .with_stride([s, s])
                    .with_bias(false)
                    .init(d),
                bn: BatchNormConfig::new(o).init(d),
            }),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let id = match &self.downsample {
            Some(ds) => ds.bn.forward(ds.conv.forward(x.clone())),
            None => x.clone(),
        };
        let out = self.relu.forward(self.bn1.forward(self.conv1.forward(x)));
        let out = self.bn2.forward(self.conv2.forward(out));
        self.relu.forward(out + id)
    }
}

/// The network.
#[derive(Module, Debug)]
pub struct ResNet {
    conv1: Conv2d,
    bn1: BatchNorm,
    relu: Relu,
    maxpool: MaxPool2d,
    layer1: Vec<BasicBlock>,
    layer2: Vec<BasicBlock>,
    layer3: Vec<BasicBlock>,
    layer4: Vec<BasicBlock>,
    avgpool: AdaptiveAvgPool2d,
    fc: Linear,
}

impl ResNet {
    /// A freshly initialised network on `device`.
    pub fn new(cfg: &NetConfig, device: &Device) -> ResNet {
        let w = cfg.width;
        let stage = |i: usize, o: usize, s: usize, n: usize| -> Vec<BasicBlock> {
            (0..n)
                .map(|k| {
                    if k == 0 {
                        BasicBlock::new(i, o, s, device)
                    } else {
                        BasicBlock::new(o, o, 1, device)
                    }
                })
                .collect()
        };
        ResNet {
            conv1: Conv2dConfig::new([3, w], [7, 7])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(3, 3, 3, 3))
                .with_bias(false)
                .init(device),
            bn1: BatchNormConfig::new(w).init(device),
            relu: Relu::new(),
            maxpool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            layer1: stage(w, w, 1, cfg.blocks[0]),
            layer2: stage(w, 2 * w, 2, cfg.blocks[1]),
            layer3: stage(2 * w, 4 * w, 2, cfg.blocks[2]),
            layer4: stage(4 * w, 8 * w, 2, cfg.blocks[3]),
            avgpool: AdaptiveAvgPool2dConfig::new([1, 1]).init(),
            fc: LinearConfig::new(8 * w, cfg.outputs).init(device),
        }
    }

    /// `[N, 3, S, S]` to `[N, P]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let mut x = self
            .maxpool
            .forward(self.relu.forward(self.bn1.forward(self.conv1.forward(x))));
        for b in self
            .layer1
            .iter()
            .chain(&self.layer2)
            .chain(&self.layer3)
            .chain(&self.layer4)
        {
            x = b.forward(x);
        }
        self.fc.forward(self.avgpool.forward(x).flatten::<2>(1, 3))
    }
}

impl ResNet {
    /// The stem convolution's weights `[w, 3, 7, 7]`, flattened (for checks of initialisation).
    pub fn stem_weights(&self) -> Vec<f32> {
        self.conv1
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default()
    }
}
