//! The autoencoder as the executor needs it: a chain of convolutions and transposed
//! convolutions with fused activations, read from an ONNX file that follows the model
//! contract (`models/README.md`).
//!
//! The ONNX graph is read node by node (`tract_onnx::pb`), with the weights taken from
//! its initializers; int8 weights behind a `DequantizeLinear` are dequantised here, and
//! `QuantizeLinear -> DequantizeLinear` pairs on activations are recorded so the
//! executor can round activations to the int8 grid as the quantised graph does.
//! The file is also loaded, type-checked and optimised by tract at `mroi_create`, which
//! proves it runs and gives the output shape the parse must agree with.

use crate::status::{code, Error, Result};
use std::collections::HashMap;
use tract_onnx::pb;
use tract_onnx::prelude::*;

/// Model errors are reported with this status.
pub const MODEL_ERROR: i32 = code::MODEL;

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
    /// error of every pixel ([`scaled_error`]).
    pub predicts_scale: bool,
}

/// Added to a model's predicted scale before the error is divided by it (one grey
/// level): keeps the scaled error finite and bounded by `255` whatever the model writes.
pub const SCALE_FLOOR: f32 = 1.0 / 255.0;

/// The error of one pixel: `|truth - prediction|`, divided by `SCALE_FLOOR + scale`
/// when the model predicts its own expected error (`mroi.output = prediction_scale`).
#[inline]
pub fn scaled_error(truth: f32, prediction: f32, scale: Option<f32>) -> f32 {
    let error = (truth - prediction).abs();
    match scale {
        Some(s) => error / (SCALE_FLOOR + s.max(0.0)),
        None => error,
    }
}

/// One row of 8-bit pixels as the contract's floats: `dst[i] = src[i] / 255` (the
/// lengths are equal). The executor's first layer and the backend's input tensor both
/// read frames through it, so they see the same values.
#[inline(always)]
pub fn unit_row(src: &[u8], dst: &mut [f32]) {
    const SCALE: f32 = 1.0 / 255.0;
    for (d, &v) in dst.iter_mut().zip(src) {
        *d = v as f32 * SCALE;
    }
}

/// One row of the error map: [`scaled_error`] of the 8-bit `truth` against `prediction`,
/// with the model's `scale` row when it predicts one (the lengths are equal). Shared by
/// the executor's last layer and the backend path.
#[inline(always)]
pub fn error_row(truth: &[u8], prediction: &[f32], scale: Option<&[f32]>, dst: &mut [f32]) {
    const SCALE: f32 = 1.0 / 255.0;
    let pixels = dst.iter_mut().zip(truth).zip(prediction);
    match scale {
        Some(scale) => {
            for (((e, &t), &p), &s) in pixels.zip(scale) {
                *e = scaled_error(t as f32 * SCALE, p, Some(s));
            }
        }
        None => {
            for ((e, &t), &p) in pixels {
                *e = scaled_error(t as f32 * SCALE, p, None);
            }
        }
    }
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
    /// `1 / (1 + exp(-x))`.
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
            Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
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
        let q = (x / self.scale).round_ties_even() + self.zero_point;
        (q.clamp(self.range.0, self.range.1) - self.zero_point) * self.scale
    }
}

/// One layer of the chain.
#[derive(Clone, Debug)]
pub struct Layer {
    /// Conv or ConvTranspose.
    pub kind: LayerKind,
    /// Input channels.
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
    /// Bias per output channel.
    pub bias: Vec<f32>,
    /// Rounding of the convolution's output to an int8 grid, before the activation
    /// (quantised models).
    pub quantize_conv: Option<Quantization>,
    /// Activation after the layer.
    pub activation: Activation,
    /// Rounding of the activation's output to an int8 grid (quantised models).
    pub quantize_output: Option<Quantization>,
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

/// The parsed model: its contract and its layers.
#[derive(Clone, Debug)]
pub struct Network {
    /// Declared history, channels and size.
    pub info: ModelInfo,
    /// Layers from input to output.
    pub layers: Vec<Layer>,
    /// Rounding of the input to an int8 grid (quantised models).
    pub quantize_input: Option<Quantization>,
}

fn model_error(args: std::fmt::Arguments<'_>) -> Error {
    Error::new(MODEL_ERROR, args)
}

fn attribute<'a>(node: &'a pb::NodeProto, name: &str) -> Option<&'a pb::AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

fn ints(node: &pb::NodeProto, name: &str) -> Option<Vec<usize>> {
    attribute(node, name).map(|a| a.ints.iter().map(|&v| v.max(0) as usize).collect())
}

/// Reads a constant tensor as f32 (float, int8 or uint8 data, raw or typed).
fn tensor_values(t: &pb::TensorProto) -> Result<Vec<f32>> {
    use pb::tensor_proto::DataType;
    let count: usize = t.dims.iter().map(|&d| d.max(0) as usize).product();
    let data_type = DataType::try_from(t.data_type)
        .map_err(|_| model_error(format_args!("tensor {} has an unknown type", t.name)))?;
    let values: Vec<f32> = match data_type {
        DataType::Float if !t.raw_data.is_empty() => t
            .raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        DataType::Float => t.float_data.clone(),
        DataType::Int8 if !t.raw_data.is_empty() => {
            t.raw_data.iter().map(|&b| b as i8 as f32).collect()
        }
        DataType::Uint8 if !t.raw_data.is_empty() => t.raw_data.iter().map(|&b| b as f32).collect(),
        DataType::Int32 if !t.raw_data.is_empty() => t
            .raw_data
            .chunks_exact(4)
            .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32)
            .collect(),
        DataType::Int8 | DataType::Uint8 | DataType::Int32 => {
            t.int32_data.iter().map(|&v| v as f32).collect()
        }
        other => {
            return Err(model_error(format_args!(
                "tensor {} has unsupported type {other:?}",
                t.name
            )))
        }
    };
    if values.len() != count.max(1) && !(count == 0 && values.len() == 1) {
        return Err(model_error(format_args!(
            "tensor {} holds {} values for shape {:?}",
            t.name,
            values.len(),
            t.dims
        )));
    }
    Ok(values)
}

fn is_signed(t: &pb::TensorProto) -> bool {
    t.data_type == pb::tensor_proto::DataType::Int8 as i32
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
/// `output_padding` do, which are set so every decoder layer restores the size of the
/// encoder level it mirrors (as the exporters write them). Used for the built-in model,
/// so it serves every analysis resolution.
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
        if kind == "Conv" {
            levels.push(size);
            for a in 0..2 {
                let padded = size[a] + pads[a] + pads[a + 2];
                if padded < kernel[a] {
                    return Err(model_error(format_args!(
                        "a {width}x{height} input is too small for the model"
                    )));
                }
                size[a] = (padded - kernel[a]) / strides[a] + 1;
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

/// Decodes ONNX bytes.
pub fn decode(bytes: &[u8]) -> Result<pb::ModelProto> {
    tract_onnx::onnx()
        .proto_model_for_read(&mut &bytes[..])
        .map_err(|e| model_error(format_args!("not a valid ONNX model: {e}")))
}

impl Network {
    /// Parses and checks a model against the contract.
    pub fn parse(model: &pb::ModelProto) -> Result<Self> {
        let info = metadata(model)?;
        if info.history == 0 || info.history > 64 || !(info.channels == 1 || info.channels == 3) {
            return Err(model_error(format_args!(
                "model declares history {} and {} channels; 1..64 frames of 1 or 3 channels are supported",
                info.history,
                info.channels
            )));
        }
        if info.width == 0 || info.height == 0 || info.width > 16384 || info.height > 16384 {
            return Err(model_error(format_args!(
                "model declares a {}x{} input",
                info.width, info.height
            )));
        }
        let graph = model
            .graph
            .as_ref()
            .ok_or_else(|| model_error(format_args!("ONNX model has no graph")))?;
        let initializers: HashMap<&str, &pb::TensorProto> = graph
            .initializer
            .iter()
            .map(|t| (t.name.as_str(), t))
            .collect();
        let constant = |name: &str| initializers.get(name).copied();
        let inputs: Vec<&pb::ValueInfoProto> = graph
            .input
            .iter()
            .filter(|i| constant(&i.name).is_none())
            .collect();
        if inputs.len() != 1 || inputs[0].name != "frames" {
            return Err(model_error(format_args!(
                "model must have one input named \"frames\""
            )));
        }
        if graph.output.len() != 1 || graph.output[0].name != "prediction" {
            return Err(model_error(format_args!(
                "model must have one output named \"prediction\""
            )));
        }
        // Every node has the inputs and the output the parse below indexes.
        for node in &graph.node {
            let inputs = match node.op_type.as_str() {
                "Conv" | "ConvTranspose" | "QuantizeLinear" | "DequantizeLinear" => 2,
                _ => 1,
            };
            if node.input.len() < inputs || node.output.is_empty() {
                return Err(model_error(format_args!(
                    "node {} ({}) has {} inputs and {} outputs",
                    node.name,
                    node.op_type,
                    node.input.len(),
                    node.output.len()
                )));
            }
        }
        // Producer of every tensor, to follow the chain.
        let mut consumers: HashMap<&str, Vec<&pb::NodeProto>> = HashMap::new();
        for node in &graph.node {
            for input in &node.input {
                consumers.entry(input.as_str()).or_default().push(node);
            }
        }
        let producers: HashMap<&str, &pb::NodeProto> = graph
            .node
            .iter()
            .flat_map(|n| n.output.iter().map(move |o| (o.as_str(), n)))
            .collect();
        // Weights: a constant, or DequantizeLinear of constants.
        let weight_of = |name: &str| -> Result<Vec<f32>> {
            if let Some(t) = constant(name) {
                return tensor_values(t);
            }
            let node = producers
                .get(name)
                .filter(|n| n.op_type == "DequantizeLinear")
                .ok_or_else(|| {
                    model_error(format_args!(
                        "weight {name} is neither a constant nor a dequantised constant"
                    ))
                })?;
            let q = constant(&node.input[0]).ok_or_else(|| {
                model_error(format_args!(
                    "quantised weight {} is not a constant",
                    node.input[0]
                ))
            })?;
            let values = tensor_values(q)?;
            let scales = tensor_values(
                constant(&node.input[1])
                    .ok_or_else(|| model_error(format_args!("weight scale is not a constant")))?,
            )?;
            let zeros = match node.input.get(2).filter(|n| !n.is_empty()) {
                Some(z) => tensor_values(constant(z).ok_or_else(|| {
                    model_error(format_args!("weight zero point is not a constant"))
                })?)?,
                None => vec![0.0],
            };
            let per_channel = scales.len() > 1;
            let axis = attribute(node, "axis").map(|a| a.i).unwrap_or(1);
            let dims: Vec<usize> = q.dims.iter().map(|&d| d as usize).collect();
            let inner: usize = dims.iter().skip(axis.max(0) as usize + 1).product();
            Ok(values
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    let c = if per_channel {
                        (i / inner.max(1)) % scales.len()
                    } else {
                        0
                    };
                    (v - zeros[c.min(zeros.len() - 1)]) * scales[c]
                })
                .collect())
        };
        let quantization_of = |node: &pb::NodeProto| -> Result<Quantization> {
            let scale =
                tensor_values(constant(&node.input[1]).ok_or_else(|| {
                    model_error(format_args!("activation scale is not a constant"))
                })?)?;
            let zero_tensor = node
                .input
                .get(2)
                .filter(|n| !n.is_empty())
                .and_then(|z| constant(z));
            let zero = match zero_tensor {
                Some(z) => tensor_values(z)?[0],
                None => 0.0,
            };
            let signed = zero_tensor.is_some_and(is_signed);
            Ok(Quantization {
                scale: scale[0],
                zero_point: zero,
                range: if signed {
                    (-128.0, 127.0)
                } else {
                    (0.0, 255.0)
                },
            })
        };

        let mut layers: Vec<Layer> = Vec::new();
        let mut quantize_input = None;
        let mut current = "frames".to_string();
        let mut size = (info.height, info.width);
        let mut channels = info.history * info.channels;
        loop {
            let next: Vec<&pb::NodeProto> =
                consumers.get(current.as_str()).cloned().unwrap_or_default();
            if next.is_empty() {
                break;
            }
            if next.len() > 1 {
                return Err(model_error(format_args!(
                    "tensor {current} feeds {} nodes; only a chain of layers is supported (skip connections are not yet)",
                    next.len()
                )));
            }
            let node = next[0];
            match node.op_type.as_str() {
                "Conv" | "ConvTranspose" => {
                    let kind = if node.op_type == "Conv" { LayerKind::Conv } else { LayerKind::ConvTranspose };
                    let dims: Vec<usize> = {
                        let w = &node.input[1];
                        let t = constant(w).or_else(|| producers.get(w.as_str()).and_then(|p| constant(&p.input[0])));
                        t.ok_or_else(|| model_error(format_args!("weights of {} are not constant", node.name)))?
                            .dims
                            .iter()
                            .map(|&d| d as usize)
                            .collect()
                    };
                    if dims.len() != 4 {
                        return Err(model_error(format_args!("{} {} is not 2-D", node.op_type, node.name)));
                    }
                    let group = attribute(node, "group").map(|a| a.i).unwrap_or(1);
                    let dilations = ints(node, "dilations").unwrap_or_else(|| vec![1, 1]);
                    if group != 1 || dilations.iter().any(|&d| d != 1) {
                        return Err(model_error(format_args!("{} {}: groups and dilations are not supported", node.op_type, node.name)));
                    }
                    if attribute(node, "auto_pad").is_some_and(|a| !a.s.is_empty() && a.s != b"NOTSET") {
                        return Err(model_error(format_args!("{} {}: auto_pad is not supported, use pads", node.op_type, node.name)));
                    }
                    let (in_c, out_c) = match kind {
                        LayerKind::Conv => (dims[1], dims[0]),
                        LayerKind::ConvTranspose => (dims[0], dims[1]),
                    };
                    if in_c != channels {
                        return Err(model_error(format_args!(
                            "{} {} takes {in_c} channels, its input has {channels}",
                            node.op_type, node.name
                        )));
                    }
                    let kernel = (dims[2], dims[3]);
                    let stride = ints(node, "strides").unwrap_or_else(|| vec![1, 1]);
                    let pads = ints(node, "pads").unwrap_or_else(|| vec![0, 0, 0, 0]);
                    let output_padding = ints(node, "output_padding").unwrap_or_else(|| vec![0, 0]);
                    if stride.len() != 2 || pads.len() != 4 || output_padding.len() != 2 || stride.contains(&0) {
                        return Err(model_error(format_args!("{} {}: bad strides or pads", node.op_type, node.name)));
                    }
                    let raw = weight_of(&node.input[1])?;
                    let mut weights = vec![0.0f32; raw.len()];
                    let taps = kernel.0 * kernel.1;
                    for oc in 0..out_c {
                        for ic in 0..in_c {
                            let src = match kind {
                                LayerKind::Conv => (oc * in_c + ic) * taps,
                                LayerKind::ConvTranspose => (ic * out_c + oc) * taps,
                            };
                            let dst = (oc * in_c + ic) * taps;
                            weights[dst..dst + taps].copy_from_slice(&raw[src..src + taps]);
                        }
                    }
                    let bias = match node.input.get(2).filter(|b| !b.is_empty()) {
                        Some(b) => weight_of(b)?,
                        None => vec![0.0; out_c],
                    };
                    if bias.len() != out_c {
                        return Err(model_error(format_args!("{} {}: bias has {} values", node.op_type, node.name, bias.len())));
                    }
                    let out_size = match kind {
                        LayerKind::Conv => {
                            let rows = (size.0 + pads[0] + pads[2]).checked_sub(kernel.0).map(|v| v / stride[0] + 1);
                            let cols = (size.1 + pads[1] + pads[3]).checked_sub(kernel.1).map(|v| v / stride[1] + 1);
                            rows.zip(cols)
                        }
                        LayerKind::ConvTranspose => {
                            let rows = ((size.0 - 1) * stride[0] + kernel.0 + output_padding[0]).checked_sub(pads[0] + pads[2]);
                            let cols = ((size.1 - 1) * stride[1] + kernel.1 + output_padding[1]).checked_sub(pads[1] + pads[3]);
                            rows.zip(cols)
                        }
                    }
                    .filter(|&(r, c)| r > 0 && c > 0)
                    .ok_or_else(|| model_error(format_args!("{} {} gives an empty output", node.op_type, node.name)))?;
                    layers.push(Layer {
                        kind,
                        in_channels: in_c,
                        out_channels: out_c,
                        kernel,
                        stride: (stride[0], stride[1]),
                        pads: [pads[0], pads[1], pads[2], pads[3]],
                        output_padding: (output_padding[0], output_padding[1]),
                        weights,
                        bias,
                        quantize_conv: None,
                        activation: Activation::Identity,
                        quantize_output: None,
                        in_size: size,
                        out_size,
                    });
                    size = out_size;
                    channels = out_c;
                }
                "Relu" | "LeakyRelu" | "Sigmoid" => {
                    let layer = layers
                        .last_mut()
                        .filter(|l| l.activation == Activation::Identity && l.quantize_output.is_none())
                        .ok_or_else(|| model_error(format_args!("{} {} does not follow a convolution", node.op_type, node.name)))?;
                    layer.activation = match node.op_type.as_str() {
                        "Relu" => Activation::Relu,
                        "Sigmoid" => Activation::Sigmoid,
                        _ => Activation::LeakyRelu(attribute(node, "alpha").map(|a| a.f).unwrap_or(0.01)),
                    };
                }
                "Identity" => {}
                "QuantizeLinear" => {
                    let q = quantization_of(node)?;
                    let dq = consumers
                        .get(node.output[0].as_str())
                        .and_then(|c| c.first().copied())
                        .filter(|c| c.op_type == "DequantizeLinear")
                        .ok_or_else(|| model_error(format_args!("QuantizeLinear {} is not followed by DequantizeLinear", node.name)))?;
                    match layers.last_mut() {
                        Some(layer) if layer.quantize_output.is_some() || (layer.quantize_conv.is_some() && layer.activation == Activation::Identity) => {
                            return Err(model_error(format_args!("QuantizeLinear {} quantises a tensor twice", node.name)));
                        }
                        Some(layer) if layer.activation == Activation::Identity => layer.quantize_conv = Some(q),
                        Some(layer) => layer.quantize_output = Some(q),
                        None => quantize_input = Some(q),
                    }
                    current = dq.output[0].clone();
                    continue;
                }
                other => {
                    return Err(model_error(format_args!(
                        "operator {other} ({}) is outside the supported family \
                         (Conv, ConvTranspose, Relu, LeakyRelu, Sigmoid, Identity, QuantizeLinear/DequantizeLinear)",
                        node.name
                    )))
                }
            }
            current = node.output[0].clone();
        }
        if current != "prediction" {
            return Err(model_error(format_args!(
                "the chain from \"frames\" ends at {current}, not at \"prediction\""
            )));
        }
        let expected = info.output_channels();
        if layers.is_empty() || channels != expected || size != (info.height, info.width) {
            return Err(model_error(format_args!(
                "model predicts {channels} channels of {}x{}, the contract needs {expected} channels of {}x{}",
                size.1, size.0, info.width, info.height
            )));
        }
        Ok(Self {
            info,
            layers,
            quantize_input,
        })
    }

    /// Multiply-adds per run.
    pub fn macs(&self) -> usize {
        self.layers.iter().map(Layer::macs).sum()
    }
}

/// Loads, type-checks and optimises the model with tract for the contract's input shape
/// (`[1, n*C, H, W]` f32), returning the runnable plan and its output shape.
pub fn tract_plan(
    model: &pb::ModelProto,
    info: &ModelInfo,
) -> Result<(std::sync::Arc<TypedRunnableModel>, Vec<usize>)> {
    let shape = [1, info.history * info.channels, info.height, info.width];
    let plan = tract_onnx::onnx()
        .model_for_proto_model(model)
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
