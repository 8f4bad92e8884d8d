//! From an ONNX graph to a [`Network`]: the graph's lookups ([`Graph`]: constants,
//! readers, producers, dequantised weights), then one method per supported operator
//! ([`Builder`]), which folds activations, roundings and `Add` skips into the layer that
//! computed their input and turns a `Concat` into a layer's list of inputs.

use super::network::{
    attribute, ints, metadata, model_error, tensor_shape, Activation, Layer, LayerKind, ModelInfo,
    Network, PostOp, Quantization,
};
use super::onnx as pb;
use crate::error::Result;
use std::collections::HashMap;

/// A tensor of the graph as the parse knows it.
#[derive(Clone, Debug)]
enum Value {
    /// Tensor `t`, numbered as [`Layer::inputs`].
    Tensor(usize),
    /// The channels of several tensors, concatenated, read through an optional rounding.
    Concat(Vec<usize>, Option<Quantization>),
}

/// The graph's lookups the parse needs: its constants, who reads and who computes each
/// tensor.
struct Graph<'a> {
    initializers: HashMap<&'a str, &'a pb::TensorProto>,
    consumers: HashMap<&'a str, Vec<&'a pb::NodeProto>>,
    producers: HashMap<&'a str, &'a pb::NodeProto>,
}

impl<'a> Graph<'a> {
    fn new(graph: &'a pb::GraphProto) -> Self {
        let initializers = graph
            .initializer
            .iter()
            .map(|t| (t.name.as_str(), t))
            .collect();
        let mut consumers: HashMap<&str, Vec<&pb::NodeProto>> = HashMap::new();
        for node in &graph.node {
            for input in &node.input {
                consumers.entry(input.as_str()).or_default().push(node);
            }
        }
        let producers = graph
            .node
            .iter()
            .flat_map(|n| n.output.iter().map(move |o| (o.as_str(), n)))
            .collect();
        Self {
            initializers,
            consumers,
            producers,
        }
    }

    /// The constant (initializer) of that name.
    fn constant(&self, name: &str) -> Option<&'a pb::TensorProto> {
        self.initializers.get(name).copied()
    }

    /// The nodes that read tensor `name`.
    fn readers(&self, name: &str) -> &[&'a pb::NodeProto] {
        self.consumers
            .get(name)
            .map(Vec::as_slice)
            .unwrap_or_default()
    }

    /// A weight's values: a constant, or DequantizeLinear of constants.
    fn weight(&self, name: &str) -> Result<Vec<f32>> {
        Ok(self.weight_with_scales(name)?.0)
    }

    /// A weight's values, and for a DequantizeLinear of int8 values with zero points 0
    /// its scales and the axis they run along (`None` for float weights).
    fn weight_with_scales(&self, name: &str) -> Result<(Vec<f32>, Option<WeightScales>)> {
        if let Some(t) = self.constant(name) {
            return Ok((tensor_values(t)?, None));
        }
        let node = self
            .producers
            .get(name)
            .filter(|n| n.op_type == "DequantizeLinear")
            .ok_or_else(|| {
                model_error(format_args!(
                    "weight {name} is neither a constant nor a dequantised constant"
                ))
            })?;
        let q = self.constant(&node.input[0]).ok_or_else(|| {
            model_error(format_args!(
                "quantised weight {} is not a constant",
                node.input[0]
            ))
        })?;
        let values = tensor_values(q)?;
        let scales = tensor_values(
            self.constant(&node.input[1])
                .ok_or_else(|| model_error(format_args!("weight scale is not a constant")))?,
        )?;
        let zeros = match node.input.get(2).filter(|n| !n.is_empty()) {
            Some(z) => tensor_values(self.constant(z).ok_or_else(|| {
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
        let dequantised = values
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
            .collect();
        let symmetric_int8 = is_signed(q) && zeros.iter().all(|&z| z == 0.0);
        Ok((dequantised, symmetric_int8.then_some((scales, axis))))
    }

    /// Dimensions of a weight: a constant, or the constant behind a DequantizeLinear.
    fn dims(&self, name: &str) -> Option<Vec<usize>> {
        let t = self.constant(name).or_else(|| {
            self.producers
                .get(name)
                .filter(|p| p.op_type == "DequantizeLinear")
                .and_then(|p| self.constant(&p.input[0]))
        })?;
        Some(t.dims.iter().map(|&d| d.max(0) as usize).collect())
    }

    /// The rounding a QuantizeLinear node describes (scale, zero point, int8 or uint8).
    fn quantization(&self, node: &pb::NodeProto) -> Result<Quantization> {
        let scale = tensor_values(
            self.constant(&node.input[1])
                .ok_or_else(|| model_error(format_args!("activation scale is not a constant")))?,
        )?;
        let zero_tensor = node
            .input
            .get(2)
            .filter(|n| !n.is_empty())
            .and_then(|z| self.constant(z));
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
    }
}

/// The scales of int8 weights and the axis they run along.
type WeightScales = (Vec<f32>, i64);

/// The network as the nodes read so far make it.
struct Builder<'g, 'a> {
    graph: &'g Graph<'a>,
    info: &'g ModelInfo,
    layers: Vec<Layer>,
    quantize_input: Option<Quantization>,
    /// What each tensor name computed so far holds.
    values: HashMap<&'a str, Value>,
    /// QuantizeLinear outputs whose DequantizeLinear is folded into a rounding.
    quantized: Vec<&'a str>,
}

impl<'g, 'a> Builder<'g, 'a> {
    fn shape_of(&self, t: usize) -> (usize, (usize, usize)) {
        tensor_shape(self.info, &self.layers, t)
    }

    /// What `input`, read by `node`, holds.
    fn value_of(&self, node: &pb::NodeProto, input: &str) -> Result<Value> {
        self.values.get(input).cloned().ok_or_else(|| {
            model_error(format_args!(
                "{} {} reads {input}, which no supported node computed before it",
                node.op_type, node.name
            ))
        })
    }

    /// An element-wise node is folded into the layer that computes its input, so nothing
    /// else may read that input before it.
    fn only_reader(&self, node: &pb::NodeProto, input: &str) -> Result<()> {
        let readers = self.graph.readers(input).len();
        if readers != 1 || input == "prediction" {
            return Err(model_error(format_args!(
                "{} {} changes {input}, which {readers} nodes read: \
                 element-wise nodes must be the only reader of their input",
                node.op_type, node.name
            )));
        }
        Ok(())
    }

    /// Reads one node.
    fn node(&mut self, node: &'a pb::NodeProto) -> Result<()> {
        let op = node.op_type.as_str();
        match op {
            "DequantizeLinear" => self.dequantize(node),
            "QuantizeLinear" => self.quantize(node),
            "Conv" | "ConvTranspose" => self.convolve(node),
            "Relu" | "LeakyRelu" | "Sigmoid" | "Identity" => self.activate(node),
            "Add" => self.add(node),
            "Concat" => self.concat(node),
            other => Err(model_error(format_args!(
                "operator {other} ({}) is outside the supported family \
                 (Conv, ConvTranspose, Relu, LeakyRelu, Sigmoid, Identity, Add, Concat, \
                 QuantizeLinear/DequantizeLinear)",
                node.name
            ))),
        }
    }

    /// A DequantizeLinear: of a weight (read by the layer), or the second half of a
    /// rounding already recorded by its QuantizeLinear.
    fn dequantize(&mut self, node: &pb::NodeProto) -> Result<()> {
        let input = node.input[0].as_str();
        if self.graph.constant(input).is_some() || self.quantized.contains(&input) {
            return Ok(());
        }
        Err(model_error(format_args!(
            "DequantizeLinear {} follows neither a constant nor a QuantizeLinear",
            node.name
        )))
    }

    /// A QuantizeLinear -> DequantizeLinear pair: a rounding of the input, of a layer's
    /// output or of a Concat.
    fn quantize(&mut self, node: &'a pb::NodeProto) -> Result<()> {
        let name = &node.name;
        let input = node.input[0].as_str();
        let output = node.output[0].as_str();
        let value = self.value_of(node, input)?;
        self.only_reader(node, input)?;
        let dq = match self.graph.readers(output) {
            [dq] if dq.op_type == "DequantizeLinear" => *dq,
            _ => {
                return Err(model_error(format_args!(
                    "QuantizeLinear {name} is not followed by one DequantizeLinear"
                )))
            }
        };
        let q = self.graph.quantization(node)?;
        let value = match value {
            Value::Tensor(0) if self.quantize_input.is_none() => {
                self.quantize_input = Some(q);
                value
            }
            Value::Tensor(0) => {
                return Err(model_error(format_args!(
                    "QuantizeLinear {name} quantises the input twice"
                )))
            }
            Value::Tensor(t) => {
                self.layers[t - 1].post.push(PostOp::Quantize(q));
                value
            }
            Value::Concat(parts, None) => Value::Concat(parts, Some(q)),
            Value::Concat(_, Some(_)) => {
                return Err(model_error(format_args!(
                    "QuantizeLinear {name} quantises a Concat twice"
                )))
            }
        };
        self.quantized.push(output);
        self.values.insert(dq.output[0].as_str(), value);
        Ok(())
    }

    /// A Conv or ConvTranspose: a new layer, reading one tensor or a Concat's list.
    fn convolve(&mut self, node: &'a pb::NodeProto) -> Result<()> {
        let (inputs, quantize_read) = match self.value_of(node, &node.input[0])? {
            Value::Tensor(t) => (vec![t], None),
            Value::Concat(parts, q) => (parts, q),
        };
        let size = self.shape_of(inputs[0]).1;
        let mut channels = 0;
        for &t in &inputs {
            let (c, s) = self.shape_of(t);
            if s != size {
                return Err(model_error(format_args!(
                    "{} {} concatenates tensors of {}x{} and {}x{}",
                    node.op_type, node.name, size.1, size.0, s.1, s.0
                )));
            }
            channels += c;
        }
        let layer = convolution(node, inputs, quantize_read, channels, size, self.graph)?;
        self.layers.push(layer);
        self.values
            .insert(node.output[0].as_str(), Value::Tensor(self.layers.len()));
        Ok(())
    }

    /// An activation (Identity included), folded into the layer that computed its input.
    fn activate(&mut self, node: &'a pb::NodeProto) -> Result<()> {
        let op = node.op_type.as_str();
        let input = node.input[0].as_str();
        let t = match self.value_of(node, input)? {
            Value::Tensor(t) if t > 0 => t,
            _ => {
                return Err(model_error(format_args!(
                    "{op} {} does not follow a convolution",
                    node.name
                )))
            }
        };
        self.only_reader(node, input)?;
        let activation = match op {
            "Relu" => Some(Activation::Relu),
            "Sigmoid" => Some(Activation::Sigmoid),
            "LeakyRelu" => Some(Activation::LeakyRelu(
                attribute(node, "alpha").map(|a| a.f).unwrap_or(0.01),
            )),
            _ => None,
        };
        if let Some(activation) = activation {
            self.layers[t - 1].post.push(PostOp::Activate(activation));
        }
        self.values
            .insert(node.output[0].as_str(), Value::Tensor(t));
        Ok(())
    }

    /// An Add of two layers' outputs (a residual skip), folded into the later layer.
    fn add(&mut self, node: &'a pb::NodeProto) -> Result<()> {
        let name = &node.name;
        let operands = [
            self.value_of(node, &node.input[0])?,
            self.value_of(node, &node.input[1])?,
        ];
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
        self.only_reader(node, &node.input[usize::from(b > a)])?;
        if self.shape_of(later) != self.shape_of(earlier) {
            return Err(model_error(format_args!(
                "Add {name} adds tensors of different shapes"
            )));
        }
        self.layers[later - 1].post.push(PostOp::Add(earlier));
        self.values
            .insert(node.output[0].as_str(), Value::Tensor(later));
        Ok(())
    }

    /// A Concat on channels: the list of tensors a later layer reads.
    fn concat(&mut self, node: &'a pb::NodeProto) -> Result<()> {
        let name = &node.name;
        let axis = attribute(node, "axis").map(|a| a.i);
        if axis != Some(1) && axis != Some(-3) {
            return Err(model_error(format_args!(
                "Concat {name} must join channels (axis 1), not axis {axis:?}"
            )));
        }
        let mut parts = Vec::new();
        for input in &node.input {
            match self.value_of(node, input)? {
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
        self.values
            .insert(node.output[0].as_str(), Value::Concat(parts, None));
        Ok(())
    }

    /// The finished network: "prediction" must be the last layer's output, of the
    /// contract's shape.
    fn finish(self) -> Result<Network> {
        let last = match self.values.get("prediction") {
            Some(Value::Tensor(t)) if *t == self.layers.len() && *t > 0 => *t,
            _ => {
                return Err(model_error(format_args!(
                    "\"prediction\" is not the output of the graph's last layer"
                )))
            }
        };
        let (channels, size) = self.shape_of(last);
        let info = self.info;
        let expected = info.output_channels();
        if channels != expected || size != (info.height, info.width) {
            return Err(model_error(format_args!(
                "model predicts {channels} channels of {}x{}, the contract needs {expected} channels of {}x{}",
                size.1, size.0, info.width, info.height
            )));
        }
        Ok(Network {
            info: info.clone(),
            layers: self.layers,
            quantize_input: self.quantize_input,
        })
    }
}

impl Network {
    /// Parses and checks a model against the contract.
    pub fn parse(model: &pb::ModelProto) -> Result<Self> {
        let info = metadata(model)?;
        check_declared_shape(&info)?;
        let graph = model
            .graph
            .as_ref()
            .ok_or_else(|| model_error(format_args!("ONNX model has no graph")))?;
        check_graph_names(graph)?;
        let lookups = Graph::new(graph);
        check_signature(graph, &lookups)?;
        let mut builder = Builder {
            graph: &lookups,
            info: &info,
            layers: Vec::new(),
            quantize_input: None,
            values: HashMap::from([("frames", Value::Tensor(0))]),
            quantized: Vec::new(),
        };
        for node in &graph.node {
            builder.node(node)?;
        }
        builder.finish()
    }
}

/// Node names, where given, are unique, and every input a node names is a graph input,
/// an initializer or another node's output. Runtimes that build an engine from the same
/// file (tract, the reference; a vendor's TensorRT) refuse a file that breaks either, so
/// the library refuses it too rather than run what they cannot.
fn check_graph_names(graph: &pb::GraphProto) -> Result<()> {
    let mut names = std::collections::HashSet::new();
    for node in &graph.node {
        if !node.name.is_empty() && !names.insert(node.name.as_str()) {
            return Err(model_error(format_args!(
                "two nodes are named {:?}; node names must be unique",
                node.name
            )));
        }
    }
    let defined: std::collections::HashSet<&str> = graph
        .input
        .iter()
        .map(|i| i.name.as_str())
        .chain(graph.initializer.iter().map(|t| t.name.as_str()))
        .chain(
            graph
                .node
                .iter()
                .flat_map(|n| n.output.iter().map(String::as_str)),
        )
        .collect();
    for node in &graph.node {
        if let Some(missing) = node
            .input
            .iter()
            .find(|input| !input.is_empty() && !defined.contains(input.as_str()))
        {
            return Err(model_error(format_args!(
                "node {:?} reads {missing:?}, which no input, initializer or node defines",
                node.name
            )));
        }
    }
    Ok(())
}

/// The history, channels and size the metadata declares are ones the executor runs.
fn check_declared_shape(info: &ModelInfo) -> Result<()> {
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
    Ok(())
}

/// One input "frames", one output "prediction", and every node with the inputs and the
/// output the operator methods index.
fn check_signature(graph: &pb::GraphProto, lookups: &Graph<'_>) -> Result<()> {
    let inputs: Vec<&pb::ValueInfoProto> = graph
        .input
        .iter()
        .filter(|i| lookups.constant(&i.name).is_none())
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
    Ok(())
}

/// The layer of a `Conv` or `ConvTranspose` node reading `channels` channels of
/// `size` (rows, columns) from `inputs`.
fn convolution(
    node: &pb::NodeProto,
    inputs: Vec<usize>,
    quantize_read: Option<Quantization>,
    channels: usize,
    size: (usize, usize),
    graph: &Graph<'_>,
) -> Result<Layer> {
    let (op, name) = (node.op_type.as_str(), node.name.as_str());
    let fail = |what: std::fmt::Arguments<'_>| model_error(format_args!("{op} {name}: {what}"));
    let kind = if op == "Conv" {
        LayerKind::Conv
    } else {
        LayerKind::ConvTranspose
    };
    let dims = graph
        .dims(&node.input[1])
        .ok_or_else(|| fail(format_args!("weights are not constant")))?;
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
    let (raw, scales) = graph.weight_with_scales(&node.input[1])?;
    // The int8 executor needs one scale per output channel (axis 0 of a Conv's
    // weights, 1 of a ConvTranspose's) or one for all.
    let out_axis = i64::from(kind == LayerKind::ConvTranspose);
    let weight_scales = scales.and_then(|(scales, axis)| match scales.len() {
        1 => Some(vec![scales[0]; out_c]),
        n if n == out_c && axis == out_axis => Some(scales),
        _ => None,
    });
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
        Some(b) => graph.weight(b)?,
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
        weight_scales,
        bias,
        post: Vec::new(),
        in_size: size,
        out_size,
    })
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
