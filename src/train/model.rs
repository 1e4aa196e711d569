//! The ResNet family (BasicBlock: ResNet-18 `[2, 2, 2, 2]`, ResNet-34 `[3, 4, 6, 3]`, and
//! shallower CPU variants) with a configurable base width, input size and output count.
//!
//! Input `[N, 3, S, S]` normalised RGB (see [`crate::track::image_to_chw`]), output `[N, P]`
//! standardised targets. Stem: 7x7 conv stride 2, batch norm, ReLU, 3x3 max pool stride 2; four
//! stages of widths `w, 2w, 4w, 8w` (strides 1, 2, 2, 2); then the head: global average pool
//! and a linear layer (torchvision's, [`Head::Pool`]), the last feature map flattened into the
//! linear layer ([`Head::Spatial`]), or the pool, a hidden ReLU layer and the linear layer
//! ([`Head::Mlp`]).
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
    /// How the last feature map reaches the outputs (default [`Head::Pool`]).
    #[serde(default)]
    pub head: Head,
}

/// The network's head.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Head {
    /// Global average pool, then one linear layer `8w -> P` (torchvision).
    #[default]
    Pool,
    /// The last feature map `[8w, m, m]` (`m` = the input side halved five times, rounding
    /// up: 3 at 96 px) flattened into one linear layer `8w m^2 -> P`: the outputs can depend on
    /// where in the crop a feature is (a bend at one end of the object against the other), which
    /// the pool averages away. Costs nothing measurable in compute.
    Spatial,
    /// Global average pool, a hidden linear layer of `32w` units with ReLU, then the linear
    /// layer: an output can be a non-linear function of the pooled features (a shape cue whose
    /// sign depends on the view).
    Mlp,
}

/// Side of the last feature map for an input of side `s`: the stem convolution, the max pool
/// and three strided stages each halve it, rounding up.
pub fn final_side(s: usize) -> usize {
    (0..5).fold(s.max(1), |x, _| (x - 1) / 2 + 1)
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

    /// A short name, e.g. `resnet18-w16-128` (`-spatial`, `-mlp` for the other heads).
    pub fn name(&self) -> String {
        let depth = 2 + 2 * self.blocks.iter().sum::<usize>();
        let head = match self.head {
            Head::Pool => "",
            Head::Spatial => "-spatial",
            Head::Mlp => "-mlp",
        };
        format!("resnet{depth}-w{}-{}{head}", self.width, self.input_size)
    }

    /// Inputs of the head's first linear layer.
    pub fn head_inputs(&self) -> usize {
        match self.head {
            Head::Pool | Head::Mlp => 8 * self.width,
            Head::Spatial => 8 * self.width * final_side(self.input_size).pow(2),
        }
    }

    /// Units of the hidden layer of [`Head::Mlp`] (0 for the other heads).
    pub fn hidden_units(&self) -> usize {
        match self.head {
            Head::Mlp => 32 * self.width,
            Head::Pool | Head::Spatial => 0,
        }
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
    /// The hidden layer of [`Head::Mlp`].
    hidden: Option<Linear>,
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
            hidden: (cfg.hidden_units() > 0)
                .then(|| LinearConfig::new(cfg.head_inputs(), cfg.hidden_units()).init(device)),
            fc: LinearConfig::new(
                match cfg.hidden_units() {
                    0 => cfg.head_inputs(),
                    h => h,
                },
                cfg.outputs,
            )
            .init(device),
        }
    }

    /// `[N, 3, S, S]` to `[N, P]`. The head follows from the layers present: a hidden layer
    /// pools first ([`Head::Mlp`]); otherwise the linear layer's input count decides, the
    /// channel count pools and anything else is the flattened map.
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
        let channels = x.dims()[1];
        if let Some(h) = &self.hidden {
            let pooled = self.avgpool.forward(x).flatten::<2>(1, 3);
            self.fc.forward(self.relu.forward(h.forward(pooled)))
        } else if self.fc.weight.dims()[0] == channels {
            self.fc.forward(self.avgpool.forward(x).flatten::<2>(1, 3))
        } else {
            self.fc.forward(x.flatten::<2>(1, 3))
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spatial_head_sees_the_whole_last_map() {
        assert_eq!(
            [32, 64, 96, 128, 384].map(final_side),
            [1, 2, 3, 4, 12],
            "the stem, the pool and three strided stages each halve the side"
        );
        let dev = Device::flex();
        for head in [Head::Pool, Head::Spatial, Head::Mlp] {
            let cfg = NetConfig {
                blocks: [1, 1, 1, 1],
                width: 4,
                input_size: 96,
                outputs: 5,
                head,
            };
            assert_eq!(
                (cfg.head_inputs(), cfg.hidden_units()),
                match head {
                    Head::Pool => (32, 0),
                    Head::Spatial => (32 * 9, 0),
                    Head::Mlp => (32, 128),
                }
            );
            let net = ResNet::new(&cfg, &dev);
            let x = Tensor::<4>::ones([2, 3, 96, 96], &dev);
            assert_eq!(net.forward(x).dims(), [2, 5]);
        }
        assert!(NetConfig {
            blocks: [1, 1, 1, 1],
            width: 4,
            input_size: 96,
            outputs: 5,
            head: Head::Spatial,
        }
        .name()
        .ends_with("-spatial"));
    }
}
