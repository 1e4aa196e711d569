//! ONNX export of a trained [`ResNet`]: input `image` `[N, 3, S, S]`, output `params` `[N, P]`,
//! dynamic batch (burn-onnx, opset 18, weights embedded). burn-onnx names graph inputs and
//! outputs `tensor_<id>`; they are renamed here through the ONNX protobuf.

use super::model::ResNet;
use super::TrainError;
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use burn_onnx::export::{AxisSpec, InputSpec, OnnxExporter};
use onnx_ir::{Message, ModelProto};

/// Name of the graph input.
pub const INPUT_NAME: &str = "image";
/// Name of the graph output.
pub const OUTPUT_NAME: &str = "params";

/// The ONNX bytes of `model` (its inference snapshot is taken here) for inputs of side `size`.
pub fn to_onnx(model: &ResNet, size: usize) -> Result<Vec<u8>, TrainError> {
    let m = model.valid();
    let d = Device::flex();
    let specs = [InputSpec::new([
        AxisSpec::dynamic("batch"),
        AxisSpec::Static,
        AxisSpec::Static,
        AxisSpec::Static,
    ])];
    let onnx = OnnxExporter::new()
        .export_dynamic(
            &m,
            Tensor::<4>::zeros([1, 3, size, size], &d),
            Tensor::<4>::zeros([2, 3, size, size], &d),
            &specs,
            ResNet::forward,
        )
        .map_err(|e| TrainError::Export(format!("{e:?}")))?;
    rename_io(&onnx.into_bytes(), INPUT_NAME, OUTPUT_NAME)
}

/// Renames the first graph input and output (and every reference to them).
pub fn rename_io(bytes: &[u8], input: &str, output: &str) -> Result<Vec<u8>, TrainError> {
    let mut m = ModelProto::parse_from_bytes(bytes)
        .map_err(|e| TrainError::Export(format!("re-reading the exported model: {e}")))?;
    let g = m
        .graph
        .as_mut()
        .ok_or_else(|| TrainError::Export("the exported model has no graph".into()))?;
    let (Some(i0), Some(o0)) = (
        g.input.first().map(|v| v.name.clone()),
        g.output.first().map(|v| v.name.clone()),
    ) else {
        return Err(TrainError::Export(
            "the exported graph has no input or output".into(),
        ));
    };
    for n in g.node.iter_mut() {
        for s in n.input.iter_mut().chain(n.output.iter_mut()) {
            if *s == i0 {
                *s = input.to_string();
            } else if *s == o0 {
                *s = output.to_string();
            }
        }
    }
    g.input[0].name = input.to_string();
    g.output[0].name = output.to_string();
    m.write_to_bytes()
        .map_err(|e| TrainError::Export(format!("writing the renamed model: {e}")))
}
