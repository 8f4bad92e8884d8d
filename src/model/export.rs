//! Writes ONNX files of the paper's architecture with deterministic random weights:
//! for tests, benchmarks and as a template for trainers (`models/README.md`). The
//! encoder is 3x3 stride-2 convolutions, the decoder mirrors it with 3x3 stride-2
//! transposed convolutions whose `output_padding` restores each encoder size exactly
//! (so any analysis resolution works), LeakyReLU between layers, sigmoid at the end.

use super::network::Activation;
use super::onnx as pb;
use prost::Message;

/// The architecture to write.
#[derive(Clone, Debug)]
pub struct Architecture {
    /// Frames of history n.
    pub history: usize,
    /// Channels per frame (1 = luma).
    pub channels: usize,
    /// Input width.
    pub width: usize,
    /// Input height.
    pub height: usize,
    /// Output channels of the encoder's convolutions (the decoder mirrors them).
    pub encoder: Vec<usize>,
    /// Activation between layers.
    pub hidden: Activation,
    /// Activation of the output.
    pub output: Activation,
    /// Kernel of the decoder's stride-2 transposed convolutions: 3 (the paper's, 3x3
    /// with overlapping taps) or 2 (2x2, no overlap, half the multiply-adds).
    pub decoder_kernel: usize,
    /// Seed of the weights.
    pub seed: u64,
    /// Write a QDQ int8 graph (int8 weights behind DequantizeLinear, QuantizeLinear ->
    /// DequantizeLinear on the input and on every inner tensor, as onnxruntime's
    /// `quantize_static` does), with fixed scales instead of calibrated ones.
    pub int8: bool,
    /// Also predict the expected error of every pixel (`mroi.output = prediction_scale`:
    /// twice the channels out).
    pub predicts_scale: bool,
    /// Skip connections from the encoder to the decoder.
    pub skips: Skips,
}

/// Skip connections from the encoder to the decoder (U-Net style): every decoder
/// layer but the last restores the size and channels of one encoder layer's output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Skips {
    /// None: the paper's chain.
    None,
    /// Such a decoder layer adds that encoder output after its activation (ONNX `Add`).
    Add,
    /// As `Add`, before its activation.
    AddBeforeActivation,
    /// The next decoder layer reads both, concatenated on channels (ONNX `Concat`).
    Concat,
}

impl Architecture {
    /// The paper's base model on luma: 6 stride-2 convolutions 16-16-8-8-4-4 and back.
    pub fn base(width: usize, height: usize) -> Self {
        Self {
            history: 4,
            channels: 1,
            width,
            height,
            encoder: vec![16, 16, 8, 8, 4, 4],
            hidden: Activation::LeakyRelu(0.1),
            output: Activation::Sigmoid,
            decoder_kernel: 3,
            seed: 1,
            int8: false,
            predicts_scale: false,
            skips: Skips::None,
        }
    }
}

fn attr_ints(name: &str, values: &[i64]) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        r#type: pb::attribute_proto::AttributeType::Ints as i32,
        ints: values.to_vec(),
        ..Default::default()
    }
}

fn tensor(name: &str, dims: &[usize], values: Vec<f32>) -> pb::TensorProto {
    pb::TensorProto {
        name: name.into(),
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: pb::tensor_proto::DataType::Float as i32,
        raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

fn value_info(name: &str, dims: &[usize]) -> pb::ValueInfoProto {
    use pb::tensor_shape_proto::{dimension::Value, Dimension};
    pb::ValueInfoProto {
        name: name.into(),
        r#type: Some(pb::TypeProto {
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: pb::tensor_proto::DataType::Float as i32,
                shape: Some(pb::TensorShapeProto {
                    dim: dims
                        .iter()
                        .map(|&d| Dimension {
                            value: Some(Value::DimValue(d as i64)),
                            ..Default::default()
                        })
                        .collect(),
                }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn scalar(name: &str, data_type: pb::tensor_proto::DataType, raw: Vec<u8>) -> pb::TensorProto {
    pb::TensorProto {
        name: name.into(),
        dims: vec![],
        data_type: data_type as i32,
        raw_data: raw,
        ..Default::default()
    }
}

fn simple_node(op: &str, inputs: &[&str], output: &str) -> pb::NodeProto {
    pb::NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: format!("{op}_{output}"),
        op_type: op.into(),
        ..Default::default()
    }
}

/// Appends `QuantizeLinear -> DequantizeLinear` of `input`; returns the dequantised name.
fn qdq(
    nodes: &mut Vec<pb::NodeProto>,
    initializers: &mut Vec<pb::TensorProto>,
    input: &str,
    scale: f32,
    unsigned: bool,
) -> String {
    use pb::tensor_proto::DataType;
    let (s, z) = (format!("{input}_scale"), format!("{input}_zero"));
    initializers.push(scalar(&s, DataType::Float, scale.to_le_bytes().to_vec()));
    initializers.push(scalar(
        &z,
        if unsigned {
            DataType::Uint8
        } else {
            DataType::Int8
        },
        vec![0],
    ));
    let (q, dq) = (format!("{input}_q"), format!("{input}_dq"));
    nodes.push(simple_node("QuantizeLinear", &[input, &s, &z], &q));
    nodes.push(simple_node("DequantizeLinear", &[&q, &s, &z], &dq));
    dq
}

/// Deterministic uniform values in [-1, 1).
struct Random(u64);

impl Random {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

fn activation_node(activation: Activation, input: &str, output: &str) -> Option<pb::NodeProto> {
    let (op, alpha) = match activation {
        Activation::Identity => return None,
        Activation::Relu => ("Relu", None),
        Activation::LeakyRelu(alpha) => ("LeakyRelu", Some(alpha)),
        Activation::Sigmoid => ("Sigmoid", None),
    };
    Some(pb::NodeProto {
        input: vec![input.into()],
        output: vec![output.into()],
        name: format!("{op}_{output}"),
        op_type: op.into(),
        attribute: alpha
            .map(|a| {
                vec![pb::AttributeProto {
                    name: "alpha".into(),
                    r#type: pb::attribute_proto::AttributeType::Float as i32,
                    f: a,
                    ..Default::default()
                }]
            })
            .unwrap_or_default(),
        ..Default::default()
    })
}

/// The ONNX bytes of the architecture (opset 17, one self-contained file).
pub fn onnx_bytes(arch: &Architecture) -> Vec<u8> {
    let mut writer = Writer::new(arch);
    let plan = layer_plan(arch);
    let mut current = "frames".to_string();
    if arch.int8 {
        current = writer.qdq(&current, 1.0 / 255.0, true);
    }
    // The final name of every encoder layer's output, for the skips.
    let mut encoder_outputs: Vec<String> = Vec::new();
    for (index, &(transposed, cin, cout)) in plan.iter().enumerate() {
        let last = index + 1 == plan.len();
        let depth = arch.encoder.len();
        // Decoder layer j (from 0) restores the output of encoder layer depth - 2 - j.
        let partner = (transposed && !last).then(|| encoder_outputs[2 * depth - 2 - index].clone());
        let mut cin = cin;
        if transposed && index > depth && arch.skips == Skips::Concat {
            current = writer.concat(index, &current, &encoder_outputs[2 * depth - 1 - index]);
            cin *= 2;
        }
        current = writer.layer(
            index,
            transposed,
            last,
            (cin, cout),
            &current,
            partner.as_deref(),
        );
        if !transposed {
            encoder_outputs.push(current.clone());
        }
    }
    let input_channels = arch.history * arch.channels;
    let graph = pb::GraphProto {
        node: writer.nodes,
        name: "maritime_roi_autoencoder".into(),
        initializer: writer.initializers,
        input: vec![value_info(
            "frames",
            &[1, input_channels, arch.height, arch.width],
        )],
        output: vec![value_info(
            "prediction",
            &[1, output_channels(arch), arch.height, arch.width],
        )],
        ..Default::default()
    };
    model(arch, graph).encode_to_vec()
}

/// Channels of the output: C, or 2C with a predicted scale.
fn output_channels(arch: &Architecture) -> usize {
    arch.channels * (1 + usize::from(arch.predicts_scale))
}

/// Every layer as (transposed, input channels, output channels): the encoder, then the
/// decoder mirroring it down to the output.
fn layer_plan(arch: &Architecture) -> Vec<(bool, usize, usize)> {
    let mut plan = Vec::new();
    let mut channels = arch.history * arch.channels;
    for &c in &arch.encoder {
        plan.push((false, channels, c));
        channels = c;
    }
    let mut decoder: Vec<usize> = arch.encoder.iter().rev().skip(1).copied().collect();
    decoder.push(output_channels(arch));
    for c in decoder {
        plan.push((true, channels, c));
        channels = c;
    }
    plan
}

/// The model around the graph: opset, producer and the contract's metadata.
fn model(arch: &Architecture, graph: pb::GraphProto) -> pb::ModelProto {
    let entry = |key: &str, value: String| pb::StringStringEntryProto {
        key: key.into(),
        value,
    };
    pb::ModelProto {
        ir_version: 8,
        opset_import: vec![pb::OperatorSetIdProto {
            domain: String::new(),
            version: 17,
        }],
        producer_name: "maritime-roi".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        graph: Some(graph),
        metadata_props: vec![
            entry("mroi.history", arch.history.to_string()),
            entry("mroi.channels", arch.channels.to_string()),
            entry(
                "mroi.color",
                if arch.channels == 1 { "luma" } else { "rgb" }.into(),
            ),
            entry("mroi.width", arch.width.to_string()),
            entry("mroi.height", arch.height.to_string()),
            entry(
                "mroi.output",
                if arch.predicts_scale {
                    "prediction_scale"
                } else {
                    "prediction"
                }
                .into(),
            ),
        ],
        ..Default::default()
    }
}

/// The graph being written: its nodes and initializers, and the weights' random source.
struct Writer<'a> {
    arch: &'a Architecture,
    nodes: Vec<pb::NodeProto>,
    initializers: Vec<pb::TensorProto>,
    random: Random,
    /// Encoder sizes (rows, columns), input first, so the decoder can restore them.
    sizes: Vec<(usize, usize)>,
}

impl<'a> Writer<'a> {
    fn new(arch: &'a Architecture) -> Self {
        let mut sizes = vec![(arch.height, arch.width)];
        for _ in &arch.encoder {
            let (h, w) = *sizes.last().unwrap();
            sizes.push((h.div_ceil(2), w.div_ceil(2)));
        }
        Self {
            arch,
            nodes: Vec::new(),
            initializers: Vec::new(),
            random: Random(arch.seed ^ 0x9e37_79b9_7f4a_7c15),
            sizes,
        }
    }

    /// A QuantizeLinear -> DequantizeLinear pair on `input`; returns the rounded tensor.
    fn qdq(&mut self, input: &str, scale: f32, unsigned: bool) -> String {
        qdq(
            &mut self.nodes,
            &mut self.initializers,
            input,
            scale,
            unsigned,
        )
    }

    /// The int8 rounding of an inner tensor in an int8 graph; the tensor itself otherwise.
    fn inner_qdq(&mut self, input: String) -> String {
        if self.arch.int8 {
            self.qdq(&input, 0.05, false)
        } else {
            input
        }
    }

    /// A Concat of `current` and the encoder output `partner` on channels, before layer
    /// `index`.
    fn concat(&mut self, index: usize, current: &str, partner: &str) -> String {
        let joined = format!("concat{index}");
        let mut node = simple_node("Concat", &[current, partner], &joined);
        node.attribute.push(pb::AttributeProto {
            name: "axis".into(),
            r#type: pb::attribute_proto::AttributeType::Int as i32,
            i: 1,
            ..Default::default()
        });
        self.nodes.push(node);
        self.inner_qdq(joined)
    }

    /// An Add of `input` and the encoder output `partner` (a residual skip) in layer
    /// `index`.
    fn add(&mut self, index: usize, input: &str, partner: &str) -> String {
        let sum = format!("skip{index}");
        self.nodes.push(simple_node("Add", &[input, partner], &sum));
        self.inner_qdq(sum)
    }

    /// Layer `index`'s weights `[dims]` (He-uniform random) and bias: float constants, or
    /// symmetric per-tensor int8 weights behind a DequantizeLinear. Returns the names the
    /// convolution reads.
    fn weights(&mut self, index: usize, dims: [usize; 4], cout: usize) -> (String, String) {
        let count: usize = dims.iter().product();
        let fan_in = (count / cout) as f32;
        let scale = (6.0 / fan_in).sqrt();
        let weights: Vec<f32> = (0..count).map(|_| self.random.next() * scale).collect();
        let bias: Vec<f32> = (0..cout).map(|_| self.random.next() * 0.1).collect();
        let (mut w_name, b_name) = (format!("w{index}"), format!("b{index}"));
        if self.arch.int8 {
            use pb::tensor_proto::DataType;
            let max = weights.iter().fold(0.0f32, |m, w| m.max(w.abs())).max(1e-8);
            let scale = max / 127.0;
            let quantised: Vec<u8> = weights
                .iter()
                .map(|w| (w / scale).round().clamp(-127.0, 127.0) as i8 as u8)
                .collect();
            let q_name = format!("{w_name}_int8");
            self.initializers.push(pb::TensorProto {
                name: q_name.clone(),
                dims: dims.iter().map(|&d| d as i64).collect(),
                data_type: DataType::Int8 as i32,
                raw_data: quantised,
                ..Default::default()
            });
            let (s_name, z_name) = (format!("{w_name}_scale"), format!("{w_name}_zero"));
            self.initializers.push(scalar(
                &s_name,
                DataType::Float,
                scale.to_le_bytes().to_vec(),
            ));
            self.initializers
                .push(scalar(&z_name, DataType::Int8, vec![0]));
            let dq = format!("{w_name}_dq");
            self.nodes.push(simple_node(
                "DequantizeLinear",
                &[&q_name, &s_name, &z_name],
                &dq,
            ));
            w_name = dq;
        } else {
            self.initializers.push(tensor(&w_name, &dims, weights));
        }
        self.initializers.push(tensor(&b_name, &[cout], bias));
        (w_name, b_name)
    }

    /// Kernel, strides and pads of layer `index`: stride 2 everywhere; a transposed
    /// convolution pads (kernel 3) or crops (kernel 2) to restore its encoder size.
    fn conv_attributes(&self, index: usize, transposed: bool, k: usize) -> Vec<pb::AttributeProto> {
        let mut attributes = vec![
            attr_ints("kernel_shape", &[k as i64, k as i64]),
            attr_ints("strides", &[2, 2]),
        ];
        if transposed {
            // Decoder layer k restores encoder size depth - 1 - k.
            let depth = self.arch.encoder.len();
            let level = depth - 1 - (index - depth);
            let (ih, iw) = self.sizes[level + 1];
            let (th, tw) = self.sizes[level];
            if k == 2 {
                // Output 2 * input, cropped at the end to an odd target.
                let crop = |input: usize, target: usize| (2 * input - target) as i64;
                attributes.push(attr_ints("pads", &[0, 0, crop(ih, th), crop(iw, tw)]));
            } else {
                attributes.push(attr_ints("pads", &[1, 1, 1, 1]));
                let pad = |input: usize, target: usize| (target + 1 - 2 * input) as i64;
                attributes.push(attr_ints("output_padding", &[pad(ih, th), pad(iw, tw)]));
            }
        } else {
            attributes.push(attr_ints("pads", &[1, 1, 1, 1]));
        }
        attributes
    }

    /// Layer `index` reading `current`: its convolution, roundings, activation and Add
    /// skip with `partner`. Returns the layer's output tensor.
    fn layer(
        &mut self,
        index: usize,
        transposed: bool,
        last: bool,
        (cin, cout): (usize, usize),
        current: &str,
        partner: Option<&str>,
    ) -> String {
        let arch = self.arch;
        let k = if transposed { arch.decoder_kernel } else { 3 };
        let dims = if transposed {
            [cin, cout, k, k]
        } else {
            [cout, cin, k, k]
        };
        let (w_name, b_name) = self.weights(index, dims, cout);
        let attributes = self.conv_attributes(index, transposed, k);
        let conv_out = if last && arch.output == Activation::Identity && !arch.int8 {
            "prediction".to_string()
        } else {
            format!("conv{index}")
        };
        self.nodes.push(pb::NodeProto {
            input: vec![current.to_string(), w_name, b_name],
            output: vec![conv_out.clone()],
            name: format!("layer{index}"),
            op_type: if transposed { "ConvTranspose" } else { "Conv" }.into(),
            attribute: attributes,
            ..Default::default()
        });
        let activation = if last { arch.output } else { arch.hidden };
        let activated = if last {
            "prediction".to_string()
        } else {
            format!("act{index}")
        };
        let mut conv_result = self.inner_qdq(conv_out);
        if let (Some(partner), Skips::AddBeforeActivation) = (partner, arch.skips) {
            conv_result = self.add(index, &conv_result, partner);
        }
        let mut output = match activation_node(activation, &conv_result, &activated) {
            Some(node) => {
                self.nodes.push(node);
                activated
            }
            None if last && conv_result != "prediction" => {
                self.nodes
                    .push(simple_node("Identity", &[&conv_result], "prediction"));
                "prediction".to_string()
            }
            None => conv_result,
        };
        if !last {
            output = self.inner_qdq(output);
        }
        if let (Some(partner), Skips::Add) = (partner, arch.skips) {
            output = self.add(index, &output, partner);
        }
        output
    }
}
