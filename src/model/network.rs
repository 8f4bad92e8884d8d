//! The autoencoder as the executor needs it: convolutions and transposed
//! convolutions with their activations, roundings and skip additions folded in, and
//! `Concat` skips as lists of inputs, read from an ONNX file that follows the model
//! contract (`models/README.md`).
//!
//! The ONNX graph is decoded with the library's own protobuf messages ([`super::onnx`])
//! and read node by node (one method per operator in `parse.rs`), with the weights taken
//! from its initializers; int8 weights behind a `DequantizeLinear` are dequantised here,
//! and `QuantizeLinear -> DequantizeLinear` pairs on activations are recorded so the
//! executor can round activations to the int8 grid as the quantised graph does. The
//! parse infers every layer's shape itself and checks the output against the contract.
//! With the `tract` feature (tests, `mroi check-model`), `tract_plan` loads the same
//! file with tract, the reference the executor is compared against.

use super::onnx as pb;
use crate::error::{Error, ErrorKind, Result};

/// What the model's `metadata_props` declare.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelInfo {
    /// Frames of history n (`mroi.history`).
    pub history: usize,
    /// Channels per frame C (`mroi.channels`): 1 = luma.
    pub channels: usize,
    /// Colour space (`mroi.color`): `luma` or `rgb`.
    pub color: String,
    /// Input width (`mroi.width`), the analysis resolution.
    pub width: usize,
    /// Input height (`mroi.height`).
    pub height: usize,
    /// What the output is (`mroi.target`): `next` (default), the frame after the
    /// inputs, so the newest frame is predicted from the n before it; or `newest`, a
    /// reconstruction of the newest input frame (the paper's plain-reconstruction
    /// baseline, which sees the frame it is judged on).
    pub reconstructs: bool,
    /// What the output holds (`mroi.output`): `prediction` (default), C channels; or
    /// `prediction_scale`, 2C channels: the prediction, then the expected absolute
    /// error of every pixel ([`super::error_map::scaled_error`]).
    pub predicts_scale: bool,
}

impl ModelInfo {
    /// Channels of the output tensor: C, or 2C with a predicted scale.
    pub fn output_channels(&self) -> usize {
        self.channels * (1 + usize::from(self.predicts_scale))
    }
}

/// Activation applied to a layer's output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Activation {
    /// None.
    Identity,
    /// `max(x, 0)`.
    Relu,
    /// `x` for `x >= 0`, else `alpha * x`.
    LeakyRelu(f32),
    /// `1 / (1 + exp(-x))`, `exp` as [`crate::fastmath::fast_exp2`] (about 2e-7
    /// relative; it vectorises, `f32::exp` is a library call per value).
    Sigmoid,
}

impl Activation {
    /// Applies the activation.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Identity => x,
            Activation::Relu => x.max(0.0),
            Activation::LeakyRelu(alpha) => {
                if x >= 0.0 {
                    x
                } else {
                    alpha * x
                }
            }
            Activation::Sigmoid => {
                1.0 / (1.0 + crate::fastmath::fast_exp2(-x * core::f32::consts::LOG2_E))
            }
        }
    }
}

/// Convolution or transposed convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LayerKind {
    /// ONNX `Conv`.
    Conv,
    /// ONNX `ConvTranspose`.
    ConvTranspose,
}

/// Uniform quantisation of an activation (`QuantizeLinear -> DequantizeLinear`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quantization {
    /// Scale.
    pub scale: f32,
    /// Zero point.
    pub zero_point: f32,
    /// Smallest and largest quantised value (-128..127 or 0..255).
    pub range: (f32, f32),
}

impl Quantization {
    /// The value after quantising and dequantising (round half to even, as ONNX).
    #[inline]
    pub fn apply(&self, x: f32) -> f32 {
        (self.quantize(x) - self.zero_point) * self.scale
    }

    /// The quantised value of `x` (`QuantizeLinear`), in `range`.
    #[inline]
    pub fn quantize(&self, x: f32) -> f32 {
        let q = (x / self.scale).round_ties_even() + self.zero_point;
        q.clamp(self.range.0, self.range.1)
    }

    /// `x`'s code: its quantised value counted from the range's start, 0..=255 (the
    /// int8 executor stores signed and unsigned grids alike as bytes).
    #[inline]
    pub fn code(&self, x: f32) -> u8 {
        (self.quantize(x) - self.range.0) as u8
    }

    /// The code of 0.0 (the zero point counted from the range's start).
    pub fn zero_code(&self) -> u8 {
        (self.zero_point.clamp(self.range.0, self.range.1) - self.range.0) as u8
    }

    /// The value code `code` stands for.
    #[inline]
    pub fn value(&self, code: u8) -> f32 {
        (f32::from(code) + self.range.0 - self.zero_point) * self.scale
    }
}

/// What follows a layer's convolution, applied in order to every output value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PostOp {
    /// An activation.
    Activate(Activation),
    /// Rounding to an int8 grid (a `QuantizeLinear -> DequantizeLinear` pair).
    Quantize(Quantization),
    /// Adds tensor `t` of the same channels and size (an ONNX `Add`: a residual skip);
    /// `t` numbers tensors as [`Layer::inputs`] does and is never 0.
    Add(usize),
}

/// One layer of the network: a convolution or transposed convolution of the
/// concatenated channels of earlier tensors, then its post-operations.
#[derive(Clone, Debug)]
pub struct Layer {
    /// Conv or ConvTranspose.
    pub kind: LayerKind,
    /// The tensors whose channels, concatenated in this order, are the layer's input
    /// (one, or several after an ONNX `Concat`): 0 is the network's input, `k` the output
    /// of layer `k - 1`. All have the layer's input size.
    pub inputs: Vec<usize>,
    /// Rounding of the concatenated input to an int8 grid, as the layer reads it (a
    /// `QuantizeLinear -> DequantizeLinear` pair after a `Concat`).
    pub quantize_read: Option<Quantization>,
    /// Input channels (of all inputs together).
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Kernel height and width.
    pub kernel: (usize, usize),
    /// Strides (rows, columns).
    pub stride: (usize, usize),
    /// Padding: top, left, bottom, right.
    pub pads: [usize; 4],
    /// Extra output rows and columns of a transposed convolution.
    pub output_padding: (usize, usize),
    /// Weights as `[out][in][ky][kx]` (transposed convolutions' `[in][out]` swapped).
    pub weights: Vec<f32>,
    /// For int8 weights (a `DequantizeLinear` with zero points 0): the scale of each
    /// output channel's weights, so `weights / scale` are the int8 values; `None` for
    /// float weights.
    pub weight_scales: Option<Vec<f32>>,
    /// Bias per output channel.
    pub bias: Vec<f32>,
    /// Activations, int8 roundings and residual additions after the convolution, in
    /// graph order.
    pub post: Vec<PostOp>,
    /// Input size (rows, columns).
    pub in_size: (usize, usize),
    /// Output size (rows, columns).
    pub out_size: (usize, usize),
}

impl Layer {
    /// Weight of output channel `oc`, input channel `ic`, tap (`ky`, `kx`).
    #[inline]
    pub fn weight(&self, oc: usize, ic: usize, ky: usize, kx: usize) -> f32 {
        self.weights[((oc * self.in_channels + ic) * self.kernel.0 + ky) * self.kernel.1 + kx]
    }

    /// Multiply-adds per run.
    pub fn macs(&self) -> usize {
        let (h, w) = if self.kind == LayerKind::Conv {
            self.out_size
        } else {
            self.in_size
        };
        h * w * self.in_channels * self.out_channels * self.kernel.0 * self.kernel.1
    }
}

/// The parsed model: its contract and its layers, in an order where every layer's
/// inputs come before it (a chain, or a graph with `Add` and `Concat` skips).
#[derive(Clone, Debug)]
pub struct Network {
    /// Declared history, channels and size.
    pub info: ModelInfo,
    /// Layers from input to output; the last one computes the output.
    pub layers: Vec<Layer>,
    /// Rounding of the input to an int8 grid (quantised models), wherever it is read.
    pub quantize_input: Option<Quantization>,
}

/// Channels and size (rows, columns) of tensor `t` (numbered as [`Layer::inputs`]) of
/// the network declared by `info` whose first layers are `layers`.
pub(super) fn tensor_shape(
    info: &ModelInfo,
    layers: &[Layer],
    t: usize,
) -> (usize, (usize, usize)) {
    match t {
        0 => (info.history * info.channels, (info.height, info.width)),
        t => (layers[t - 1].out_channels, layers[t - 1].out_size),
    }
}

pub(super) fn model_error(args: std::fmt::Arguments<'_>) -> Error {
    Error::new(ErrorKind::Model, args)
}

pub(super) fn attribute<'a>(node: &'a pb::NodeProto, name: &str) -> Option<&'a pb::AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

pub(super) fn ints(node: &pb::NodeProto, name: &str) -> Option<Vec<usize>> {
    attribute(node, name).map(|a| a.ints.iter().map(|&v| v.max(0) as usize).collect())
}

/// Reads the contract's `metadata_props`.
pub fn metadata(model: &pb::ModelProto) -> Result<ModelInfo> {
    let get = |key: &str| {
        model
            .metadata_props
            .iter()
            .find(|p| p.key == key)
            .map(|p| p.value.as_str())
    };
    let number = |key: &str| -> Result<usize> {
        let text = get(key)
            .ok_or_else(|| model_error(format_args!("model metadata_props lacks {key}")))?;
        text.trim().parse().map_err(|_| {
            model_error(format_args!(
                "model metadata {key} = {text:?} is not a number"
            ))
        })
    };
    // A key with two values: `false` for `default` (also when the key is absent), `true`
    // for `other`.
    let choice = |key: &str, default: &str, other: &str| -> Result<bool> {
        match get(key).unwrap_or(default) {
            value if value == default => Ok(false),
            value if value == other => Ok(true),
            value => Err(model_error(format_args!(
                "model metadata {key} = {value:?}: expected {default} or {other}"
            ))),
        }
    };
    Ok(ModelInfo {
        history: number("mroi.history")?,
        channels: number("mroi.channels")?,
        color: get("mroi.color").unwrap_or("luma").to_string(),
        width: number("mroi.width")?,
        height: number("mroi.height")?,
        reconstructs: choice("mroi.target", "next", "newest")?,
        predicts_scale: choice("mroi.output", "prediction", "prediction_scale")?,
    })
}

/// Re-targets a model of the executor's family to another input size: its weights do
/// not depend on the size, only the declared shapes and the transposed convolutions'
/// `output_padding` do, which are set so every strided decoder layer restores the size
/// of the strided encoder level it mirrors (as the exporters write them); a stride-1
/// layer (the blind-spot family's, models/README.md) keeps its own arithmetic. Used for
/// the built-in model, so it serves every analysis resolution.
pub fn retarget(model: &mut pb::ModelProto, width: usize, height: usize) -> Result<()> {
    use pb::tensor_shape_proto::dimension::Value;
    let graph = model
        .graph
        .as_mut()
        .ok_or_else(|| model_error(format_args!("the model has no graph")))?;
    for value in graph.input.iter_mut().chain(graph.output.iter_mut()) {
        if let Some(pb::type_proto::Value::TensorType(t)) =
            value.r#type.as_mut().and_then(|t| t.value.as_mut())
        {
            if let Some(shape) = t.shape.as_mut().filter(|s| s.dim.len() == 4) {
                shape.dim[2].value = Some(Value::DimValue(height as i64));
                shape.dim[3].value = Some(Value::DimValue(width as i64));
            }
        }
    }
    graph.value_info.clear();
    let mut size = [height, width];
    let mut levels: Vec<[usize; 2]> = Vec::new();
    for node in graph.node.iter_mut() {
        let kind = node.op_type.as_str();
        if kind != "Conv" && kind != "ConvTranspose" {
            continue;
        }
        let kernel = ints(node, "kernel_shape").unwrap_or_default();
        let strides = ints(node, "strides").unwrap_or_else(|| vec![1, 1]);
        let pads = ints(node, "pads").unwrap_or_else(|| vec![0; 4]);
        if kernel.len() != 2 || strides.len() != 2 || pads.len() != 4 {
            return Err(model_error(format_args!(
                "{} {}: cannot re-target a layer without 2-D kernel, strides and pads",
                kind, node.name
            )));
        }
        let strided = strides.iter().any(|&s| s > 1);
        if kind == "Conv" {
            if strided {
                levels.push(size);
            }
            for a in 0..2 {
                let padded = size[a] + pads[a] + pads[a + 2];
                if padded < kernel[a] {
                    return Err(model_error(format_args!(
                        "a {width}x{height} input is too small for the model"
                    )));
                }
                size[a] = (padded - kernel[a]) / strides[a] + 1;
            }
        } else if !strided {
            for a in 0..2 {
                size[a] = (size[a] - 1 + kernel[a])
                    .checked_sub(pads[a] + pads[a + 2])
                    .filter(|&s| s > 0)
                    .ok_or_else(|| {
                        model_error(format_args!("{}: gives an empty output", node.name))
                    })?;
            }
        } else {
            let target = levels.pop().ok_or_else(|| {
                model_error(format_args!(
                    "{}: more decoder than encoder layers",
                    node.name
                ))
            })?;
            let mut padding = [0i64; 2];
            for a in 0..2 {
                let plain = (size[a] - 1) * strides[a] + kernel[a];
                let extra = (target[a] + pads[a] + pads[a + 2]).checked_sub(plain);
                match extra.filter(|&e| e < strides[a]) {
                    Some(e) => padding[a] = e as i64,
                    None => {
                        return Err(model_error(format_args!(
                            "{}: cannot restore {}x{} from {}x{}",
                            node.name, target[1], target[0], size[1], size[0]
                        )))
                    }
                }
            }
            node.attribute.retain(|a| a.name != "output_padding");
            node.attribute.push(pb::AttributeProto {
                name: "output_padding".into(),
                r#type: pb::attribute_proto::AttributeType::Ints as i32,
                ints: padding.to_vec(),
                ..Default::default()
            });
            size = target;
        }
    }
    if size != [height, width] {
        return Err(model_error(format_args!(
            "the model's output would be {}x{}, not {width}x{height}",
            size[1], size[0]
        )));
    }
    for prop in model.metadata_props.iter_mut() {
        match prop.key.as_str() {
            "mroi.width" => prop.value = width.to_string(),
            "mroi.height" => prop.value = height.to_string(),
            _ => {}
        }
    }
    Ok(())
}

/// The model in `bytes` re-targeted to `width x height` ([`retarget`]) and encoded
/// again, or `None` where it already declares that size.
pub fn retargeted_bytes(bytes: &[u8], width: usize, height: usize) -> Result<Option<Vec<u8>>> {
    let mut proto = decode(bytes)?;
    let declared = metadata(&proto)?;
    if (declared.width, declared.height) == (width, height) {
        return Ok(None);
    }
    retarget(&mut proto, width, height)?;
    Ok(Some(prost::Message::encode_to_vec(&proto)))
}

/// Decodes ONNX bytes.
pub fn decode(bytes: &[u8]) -> Result<pb::ModelProto> {
    <pb::ModelProto as prost::Message>::decode(bytes)
        .map_err(|e| model_error(format_args!("not a valid ONNX model: {e}")))
}

impl Network {
    /// Multiply-adds per run.
    pub fn macs(&self) -> usize {
        self.layers.iter().map(Layer::macs).sum()
    }

    /// Channels of tensor `t` (numbered as [`Layer::inputs`]).
    pub fn tensor_channels(&self, t: usize) -> usize {
        tensor_shape(&self.info, &self.layers, t).0
    }
}

/// Loads, type-checks and optimises the model with tract for the contract's input shape
/// (`[1, n*C, H, W]` f32), returning the runnable plan and its output shape. The model
/// reaches tract as its encoded bytes, decoded by tract's own protobuf messages.
#[cfg(feature = "tract")]
pub fn tract_plan(
    model: &pb::ModelProto,
    info: &ModelInfo,
) -> Result<(
    std::sync::Arc<tract_onnx::prelude::TypedRunnableModel>,
    Vec<usize>,
)> {
    use tract_onnx::prelude::*;
    let shape = [1, info.history * info.channels, info.height, info.width];
    let bytes = prost::Message::encode_to_vec(model);
    let onnx = tract_onnx::onnx();
    let plan = onnx
        .proto_model_for_read(&mut &bytes[..])
        .and_then(|proto| onnx.model_for_proto_model(&proto))
        .and_then(|m| m.with_input_fact(0, f32::fact(shape).into()))
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .map_err(|e| model_error(format_args!("tract cannot load the model: {e}")))?;
    let output = plan
        .model()
        .output_fact(0)
        .ok()
        .and_then(|f| f.shape.as_concrete().map(|s| s.to_vec()))
        .ok_or_else(|| model_error(format_args!("tract gives no concrete output shape")))?;
    Ok((plan, output))
}

/// Runs tract's plan ([`tract_plan`]) on one `[1, n*C, H, W]` f32 input (`input` in
/// that order) and returns its first output, flattened.
#[cfg(feature = "tract")]
pub fn tract_run(
    plan: &std::sync::Arc<tract_onnx::prelude::TypedRunnableModel>,
    info: &ModelInfo,
    input: &[f32],
) -> Result<Vec<f32>> {
    use tract_onnx::prelude::*;
    let shape = (1, info.history * info.channels, info.height, info.width);
    let tensor = tract_ndarray::Array4::from_shape_vec(shape, input.to_vec())
        .map_err(|e| model_error(format_args!("input for tract: {e}")))?;
    let outputs = plan
        .run(tvec!(Tensor::from(tensor).into_tvalue()))
        .map_err(|e| model_error(format_args!("tract cannot run the model: {e}")))?;
    let output = outputs[0]
        .to_plain_array_view::<f32>()
        .map_err(|e| model_error(format_args!("tract's output: {e}")))?;
    Ok(output.iter().copied().collect())
}
