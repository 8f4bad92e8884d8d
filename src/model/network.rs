//! The autoencoder as the executor needs it: convolutions and transposed
//! convolutions with their activations, roundings and skip additions folded in, and
//! `Concat` skips as lists of inputs, read from an ONNX file that follows the model
//! contract (`models/README.md`).
//!
//! The ONNX graph is read node by node (`tract_onnx::pb`), with the weights taken from
//! its initializers; int8 weights behind a `DequantizeLinear` are dequantised here, and
//! `QuantizeLinear -> DequantizeLinear` pairs on activations are recorded so the
//! executor can round activations to the int8 grid as the quantised graph does.
//! The file is also loaded, type-checked and optimised by tract when the pipeline is created, which
//! proves it runs and gives the output shape the parse must agree with.

use crate::error::{Error, ErrorKind, Result};
use std::collections::HashMap;
use tract_onnx::pb;
use tract_onnx::prelude::*;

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

/// A tensor of the graph as the parse knows it.
#[derive(Clone, Debug)]
enum Value {
    /// Tensor `t`, numbered as [`Layer::inputs`].
    Tensor(usize),
    /// The channels of several tensors, concatenated, read through an optional rounding.
    Concat(Vec<usize>, Option<Quantization>),
}

/// Channels and size (rows, columns) of tensor `t` (numbered as [`Layer::inputs`]) of
/// the network declared by `info` whose first layers are `layers`.
fn tensor_shape(info: &ModelInfo, layers: &[Layer], t: usize) -> (usize, (usize, usize)) {
    match t {
        0 => (info.history * info.channels, (info.height, info.width)),
        t => (layers[t - 1].out_channels, layers[t - 1].out_size),
    }
}

fn model_error(args: std::fmt::Arguments<'_>) -> Error {
    Error::new(ErrorKind::Model, args)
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
    let count = t
        .dims
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d.max(0) as usize))
        .ok_or_else(|| model_error(format_args!("tensor {} is too large", t.name)))?;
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
                "Conv" | "ConvTranspose" | "QuantizeLinear" | "DequantizeLinear" | "Add" => 2,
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
        // Readers of every tensor, to fold element-wise nodes into layers.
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
            let dims: Vec<usize> = q.dims.iter().map(|&d| d.max(0) as usize).collect();
            let inner = dims
                .iter()
                .skip(axis.max(0) as usize + 1)
                .fold(1usize, |n, &d| n.saturating_mul(d));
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
        // Dimensions of a weight: a constant, or the constant behind a DequantizeLinear.
        let dims_of = |name: &str| -> Option<Vec<usize>> {
            let t = constant(name).or_else(|| {
                producers
                    .get(name)
                    .filter(|p| p.op_type == "DequantizeLinear")
                    .and_then(|p| constant(&p.input[0]))
            })?;
            Some(t.dims.iter().map(|&d| d.max(0) as usize).collect())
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
        let mut values: HashMap<&str, Value> = HashMap::new();
        values.insert("frames", Value::Tensor(0));
        let shape_of = |layers: &[Layer], t: usize| tensor_shape(&info, layers, t);
        // Q outputs whose DequantizeLinear is folded into a rounding.
        let mut quantized: Vec<&str> = Vec::new();
        for node in &graph.node {
            let op = node.op_type.as_str();
            let name = &node.name;
            let value_of = |input: &str| {
                values.get(input).cloned().ok_or_else(|| {
                    model_error(format_args!(
                        "{op} {name} reads {input}, which no supported node computed before it"
                    ))
                })
            };
            // An element-wise node is folded into the layer that computes its input, so
            // nothing else may read that input before it.
            let only_reader = |input: &str| -> Result<()> {
                let readers = consumers.get(input).map_or(0, Vec::len);
                if readers != 1 || input == "prediction" {
                    return Err(model_error(format_args!(
                        "{op} {name} changes {input}, which {readers} nodes read: \
                         element-wise nodes must be the only reader of their input"
                    )));
                }
                Ok(())
            };
            let output = node.output[0].as_str();
            match op {
                "DequantizeLinear" if constant(&node.input[0]).is_some() => {} // a weight
                "DequantizeLinear" if quantized.contains(&node.input[0].as_str()) => {}
                "DequantizeLinear" => {
                    return Err(model_error(format_args!(
                        "DequantizeLinear {name} follows neither a constant nor a QuantizeLinear"
                    )))
                }
                "QuantizeLinear" => {
                    let input = node.input[0].as_str();
                    let value = value_of(input)?;
                    only_reader(input)?;
                    let readers = consumers.get(output).map(Vec::as_slice).unwrap_or_default();
                    let dq = match readers {
                        [dq] if dq.op_type == "DequantizeLinear" => *dq,
                        _ => {
                            return Err(model_error(format_args!(
                                "QuantizeLinear {name} is not followed by one DequantizeLinear"
                            )))
                        }
                    };
                    let q = quantization_of(node)?;
                    let value = match value {
                        Value::Tensor(0) if quantize_input.is_none() => {
                            quantize_input = Some(q);
                            value
                        }
                        Value::Tensor(0) => {
                            return Err(model_error(format_args!(
                                "QuantizeLinear {name} quantises the input twice"
                            )))
                        }
                        Value::Tensor(t) => {
                            layers[t - 1].post.push(PostOp::Quantize(q));
                            value
                        }
                        Value::Concat(parts, None) => Value::Concat(parts, Some(q)),
                        Value::Concat(_, Some(_)) => {
                            return Err(model_error(format_args!(
                                "QuantizeLinear {name} quantises a Concat twice"
                            )))
                        }
                    };
                    quantized.push(output);
                    values.insert(dq.output[0].as_str(), value);
                }
                "Conv" | "ConvTranspose" => {
                    let (inputs, quantize_read) = match value_of(&node.input[0])? {
                        Value::Tensor(t) => (vec![t], None),
                        Value::Concat(parts, q) => (parts, q),
                    };
                    let size = shape_of(&layers, inputs[0]).1;
                    let mut channels = 0;
                    for &t in &inputs {
                        let (c, s) = shape_of(&layers, t);
                        if s != size {
                            return Err(model_error(format_args!(
                                "{op} {name} concatenates tensors of {}x{} and {}x{}",
                                size.1, size.0, s.1, s.0
                            )));
                        }
                        channels += c;
                    }
                    let layer = convolution(
                        node,
                        inputs,
                        quantize_read,
                        channels,
                        size,
                        &dims_of,
                        &weight_of,
                    )?;
                    layers.push(layer);
                    values.insert(output, Value::Tensor(layers.len()));
                }
                "Relu" | "LeakyRelu" | "Sigmoid" | "Identity" => {
                    let input = node.input[0].as_str();
                    let t = match value_of(input)? {
                        Value::Tensor(t) if t > 0 => t,
                        _ => {
                            return Err(model_error(format_args!(
                                "{op} {name} does not follow a convolution"
                            )))
                        }
                    };
                    only_reader(input)?;
                    let activation = match op {
                        "Relu" => Some(Activation::Relu),
                        "Sigmoid" => Some(Activation::Sigmoid),
                        "LeakyRelu" => Some(Activation::LeakyRelu(
                            attribute(node, "alpha").map(|a| a.f).unwrap_or(0.01),
                        )),
                        _ => None,
                    };
                    if let Some(activation) = activation {
                        layers[t - 1].post.push(PostOp::Activate(activation));
                    }
                    values.insert(output, Value::Tensor(t));
                }
                "Add" => {
                    let operands = [value_of(&node.input[0])?, value_of(&node.input[1])?];
                    let (a, b) = match operands {
                        [Value::Tensor(a), Value::Tensor(b)] if a != b && a.min(b) > 0 => (a, b),
                        _ => {
                            return Err(model_error(format_args!(
                                "Add {name} must add the outputs of two different layers"
                            )))
                        }
                    };
                    // Folded into the later layer, which reads the earlier one's output.
                    let (later, earlier) = (a.max(b), a.min(b));
                    only_reader(&node.input[usize::from(b > a)])?;
                    if shape_of(&layers, later) != shape_of(&layers, earlier) {
                        return Err(model_error(format_args!(
                            "Add {name} adds tensors of different shapes"
                        )));
                    }
                    layers[later - 1].post.push(PostOp::Add(earlier));
                    values.insert(output, Value::Tensor(later));
                }
                "Concat" => {
                    let axis = attribute(node, "axis").map(|a| a.i);
                    if axis != Some(1) && axis != Some(-3) {
                        return Err(model_error(format_args!(
                            "Concat {name} must join channels (axis 1), not axis {axis:?}"
                        )));
                    }
                    let mut parts = Vec::new();
                    for input in &node.input {
                        match value_of(input)? {
                            Value::Tensor(t) => parts.push(t),
                            Value::Concat(inner, None) => parts.extend(inner),
                            Value::Concat(_, Some(_)) => {
                                return Err(model_error(format_args!(
                                    "Concat {name} joins a quantised Concat"
                                )))
                            }
                        }
                    }
                    if parts.is_empty() {
                        return Err(model_error(format_args!("Concat {name} has no inputs")));
                    }
                    values.insert(output, Value::Concat(parts, None));
                }
                other => {
                    return Err(model_error(format_args!(
                        "operator {other} ({name}) is outside the supported family \
                         (Conv, ConvTranspose, Relu, LeakyRelu, Sigmoid, Identity, Add, Concat, \
                         QuantizeLinear/DequantizeLinear)"
                    )))
                }
            }
        }
        let last = match values.get("prediction") {
            Some(Value::Tensor(t)) if *t == layers.len() && *t > 0 => *t,
            _ => {
                return Err(model_error(format_args!(
                    "\"prediction\" is not the output of the graph's last layer"
                )))
            }
        };
        let (channels, size) = shape_of(&layers, last);
        let expected = info.output_channels();
        if channels != expected || size != (info.height, info.width) {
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

    /// Channels of tensor `t` (numbered as [`Layer::inputs`]).
    pub fn tensor_channels(&self, t: usize) -> usize {
        tensor_shape(&self.info, &self.layers, t).0
    }
}

/// The layer of a `Conv` or `ConvTranspose` node reading `channels` channels of
/// `size` (rows, columns) from `inputs`.
fn convolution(
    node: &pb::NodeProto,
    inputs: Vec<usize>,
    quantize_read: Option<Quantization>,
    channels: usize,
    size: (usize, usize),
    dims_of: &dyn Fn(&str) -> Option<Vec<usize>>,
    weight_of: &dyn Fn(&str) -> Result<Vec<f32>>,
) -> Result<Layer> {
    let (op, name) = (node.op_type.as_str(), node.name.as_str());
    let fail = |what: std::fmt::Arguments<'_>| model_error(format_args!("{op} {name}: {what}"));
    let kind = if op == "Conv" {
        LayerKind::Conv
    } else {
        LayerKind::ConvTranspose
    };
    let dims =
        dims_of(&node.input[1]).ok_or_else(|| fail(format_args!("weights are not constant")))?;
    if dims.len() != 4 {
        return Err(fail(format_args!("not 2-D")));
    }
    let group = attribute(node, "group").map(|a| a.i).unwrap_or(1);
    let dilations = ints(node, "dilations").unwrap_or_else(|| vec![1, 1]);
    if group != 1 || dilations.iter().any(|&d| d != 1) {
        return Err(fail(format_args!("groups and dilations are not supported")));
    }
    if attribute(node, "auto_pad").is_some_and(|a| !a.s.is_empty() && a.s != b"NOTSET") {
        return Err(fail(format_args!("auto_pad is not supported, use pads")));
    }
    let (in_c, out_c) = match kind {
        LayerKind::Conv => (dims[1], dims[0]),
        LayerKind::ConvTranspose => (dims[0], dims[1]),
    };
    if in_c != channels {
        return Err(fail(format_args!(
            "takes {in_c} channels, its input has {channels}"
        )));
    }
    let kernel = (dims[2], dims[3]);
    let stride = ints(node, "strides").unwrap_or_else(|| vec![1, 1]);
    let pads = ints(node, "pads").unwrap_or_else(|| vec![0, 0, 0, 0]);
    let output_padding = ints(node, "output_padding").unwrap_or_else(|| vec![0, 0]);
    if stride.len() != 2 || pads.len() != 4 || output_padding.len() != 2 || stride.contains(&0) {
        return Err(fail(format_args!("bad strides or pads")));
    }
    let raw = weight_of(&node.input[1])?;
    let taps = kernel.0 * kernel.1;
    let expected = in_c.checked_mul(out_c).and_then(|n| n.checked_mul(taps));
    if expected != Some(raw.len()) || taps == 0 {
        return Err(fail(format_args!(
            "{} weights for shape {dims:?}",
            raw.len()
        )));
    }
    let mut weights = vec![0.0f32; raw.len()];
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
        return Err(fail(format_args!("bias has {} values", bias.len())));
    }
    let kernel_of = |a: usize| if a == 0 { kernel.0 } else { kernel.1 };
    let out_size = match kind {
        LayerKind::Conv => {
            let extent = |a: usize, size: usize| {
                let padded = size.checked_add(pads[a])?.checked_add(pads[a + 2])?;
                Some(padded.checked_sub(kernel_of(a))? / stride[a] + 1)
            };
            extent(0, size.0).zip(extent(1, size.1))
        }
        LayerKind::ConvTranspose => {
            let extent = |a: usize, size: usize| {
                (size - 1)
                    .checked_mul(stride[a])?
                    .checked_add(kernel_of(a))?
                    .checked_add(output_padding[a])?
                    .checked_sub(pads[a].checked_add(pads[a + 2])?)
            };
            extent(0, size.0).zip(extent(1, size.1))
        }
    }
    .filter(|&(r, c)| r > 0 && c > 0)
    .ok_or_else(|| fail(format_args!("gives an empty output")))?;
    Ok(Layer {
        kind,
        inputs,
        quantize_read,
        in_channels: in_c,
        out_channels: out_c,
        kernel,
        stride: (stride[0], stride[1]),
        pads: [pads[0], pads[1], pads[2], pads[3]],
        output_padding: (output_padding[0], output_padding[1]),
        weights,
        bias,
        post: Vec::new(),
        in_size: size,
        out_size,
    })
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
