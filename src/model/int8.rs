//! The executor's integer arithmetic for QDQ int8 models (`QuantizeLinear ->
//! DequantizeLinear` on the input and after every layer, int8 weights with one scale
//! per output channel, as onnxruntime's `quantize_static` writes them).
//!
//! Every tensor is kept as codes: a byte per value, its quantised value counted from
//! the grid's start (0..=255 for uint8 and int8 grids alike), four channels in one
//! `u32` (channel `4g + k` in byte `k` of group `g`), so a group's pixel is one 4-byte
//! element and the row machinery of the f32 path (padding, stride phases, taps) serves
//! unchanged. A layer's sum is exact in `i32`:
//! `acc = bias + sum over taps and channels of (code - input zero) * weight`, with
//! the input's zero code subtracted once per output row through the weights' sums,
//! so padding is the zero code. The sum is then rounded to the grid of the layer's
//! first `QuantizeLinear` as onnxruntime's `QLinearConv` does
//! (`round_half_even(clamp(acc * input scale * weight scale / output scale))` in
//! f32), and what the graph does next (an activation and the next rounding, or the
//! last layer's sigmoid) is computed on that grid's values with the f32 path's own
//! operations: where the rounded sum equals the f32 path's, so do all the values after
//! it, bit for bit. The last layer reads them from a table of its grid's 256 steps,
//! made at create by those operations. Between two layers, the activation and the
//! next rounding of a step `k` of the output grid are one multiply per sign of `k`
//! (no division), with factors checked at create against the operations on every
//! step of the grid (a few hundred), so the codes stay those of the operations; the
//! factor is chosen by the sign of the sum, and the clamp of the sum's steps to the
//! grid is left out where the code beyond each end of the grid is the end's.
//!
//! Kernels: AVX-512 VNNI (`vpdpbusd`, four byte products per lane), AVX2
//! (`vpmaddwd` on 16-bit halves: exact, no saturating `vpmaddubsw`), and plain code
//! for the rest (NEON on aarch64). Integer sums are exact, so every level and thread
//! count gives the same codes.

use super::executor::{Input, Tap};
use super::network::{Activation, Layer, Network, PostOp, Quantization};
use crate::error::{try_alloc, Result};

/// A layer's integer weights and rounding, fixed at create.
pub(super) struct IntLayer {
    /// Input channels in groups of 4 (the last group padded with zero weights).
    pub in_groups: usize,
    /// Output channels per row of `packed` (the f32 plan's `out_padded`).
    pub out_padded: usize,
    /// `[(g * kh + ky) * kw + kx][oc]`: the 4 int8 weights of input group `g` for
    /// output channel `oc`, channel `4g + k` in byte `k`.
    pub packed: Vec<u32>,
    /// The same weights as two pairs of 16-bit values (bytes 0 and 2; 1 and 3), for
    /// the AVX2 kernel.
    #[cfg(x86_kernels)]
    pub pairs: Vec<[u32; 2]>,
    /// The sum of each entry's 4 weights.
    pub sums: Vec<i32>,
    /// Bias per output channel in units of input scale x weight scale (an int32 bias
    /// as onnxruntime writes it, exactly; a float bias rounded to them).
    pub bias: Vec<i32>,
    /// The code of 0.0 in the input's grid.
    pub input_zero: i32,
    /// Per output channel: input scale x weight scale / output scale.
    pub multiplier: Vec<f32>,
    /// The grid the layer's sum is rounded to (its first post-operation).
    pub output: Quantization,
    /// The post-operations after that rounding (activations and roundings).
    pub post: Vec<PostOp>,
    /// An inner layer: the rounding the next layer reads (the last of `post`), whose
    /// codes it stores.
    pub next: Option<Quantization>,
    /// An inner layer whose post-operations have the fused form: that form.
    pub requantize: Option<Requantize>,
    /// The last layer, where its output grid has [`STEPS`] steps: the value its
    /// post-operations give each step (`steps - low`, the same for every channel).
    pub values_of_steps: Option<[f32; STEPS]>,
}

/// The steps of an 8-bit grid.
pub(super) const STEPS: usize = 256;

/// The input's grid and its codes of 8-bit frame values.
pub(super) struct InputCodes {
    /// The input's rounding.
    pub grid: Quantization,
    /// Channels of the input (`n * C`).
    pub channels: usize,
    /// Channel groups of the input.
    pub groups: usize,
    /// The code of frame value `v` (`v / 255` rounded to the grid).
    pub of_frame_value: [u8; 256],
    /// Whether every frame value is its own code (a grid of step 1/255 from 0, as
    /// calibration on frames gives): the input is then packed without the table.
    pub frame_values_are_codes: bool,
}

/// The grid each layer of `network` reads, or `None` where a layer is outside what
/// the integer path runs: a chain of layers whose weights are int8 with a scale per
/// output channel, whose input and outputs are rounded to int8 grids, each layer's
/// post-operations starting with the rounding of its sum and (but the last layer's)
/// ending with the rounding the next layer reads. Models with `Add` or `Concat`
/// skips, float weights or other roundings run on the f32 path, which reproduces the
/// roundings in f32.
fn grids(network: &Network) -> Option<Vec<Quantization>> {
    let mut grid = network.quantize_input?;
    let mut grids = Vec::with_capacity(network.layers.len());
    let count = network.layers.len();
    for (index, layer) in network.layers.iter().enumerate() {
        if layer.inputs != [index] || layer.quantize_read.is_some() {
            return None;
        }
        layer.weight_scales.as_ref()?;
        grids.push(grid);
        let Some(PostOp::Quantize(_)) = layer.post.first() else {
            return None;
        };
        if layer.post.iter().any(|op| matches!(op, PostOp::Add(_))) {
            return None;
        }
        if index + 1 < count {
            let Some(&PostOp::Quantize(next)) = layer.post.last() else {
                return None;
            };
            grid = next;
        }
    }
    Some(grids)
}

/// The integer plans of every layer of `network` (`out_padded[i]`: the f32 plan's
/// padded output channels of layer `i`) and the input's codes, or `None` where the
/// network is outside the integer path (see [`grids`]).
pub(super) fn plans(
    network: &Network,
    out_padded: &[usize],
) -> Result<Option<(Vec<IntLayer>, InputCodes)>> {
    let Some(grids) = grids(network) else {
        return Ok(None);
    };
    let mut layers = Vec::with_capacity(network.layers.len());
    for ((layer, &grid), &padded) in network.layers.iter().zip(&grids).zip(out_padded) {
        let last = layers.len() + 1 == network.layers.len();
        match layer_plan(layer, grid, padded, last)? {
            Some(plan) => layers.push(plan),
            None => return Ok(None),
        }
    }
    let grid = grids[0];
    let mut of_frame_value = [0u8; 256];
    for (v, code) in of_frame_value.iter_mut().enumerate() {
        *code = grid.code(super::error_map::unit(v as u8));
    }
    let channels = network.layers[0].in_channels;
    Ok(Some((
        layers,
        InputCodes {
            grid,
            channels,
            groups: channels.div_ceil(4),
            frame_values_are_codes: (0..=255u8).all(|v| of_frame_value[usize::from(v)] == v),
            of_frame_value,
        },
    )))
}

/// One layer's integer plan reading the grid `input`, or `None` if a weight or bias
/// does not fit the integers.
fn layer_plan(
    layer: &Layer,
    input: Quantization,
    out_padded: usize,
    last: bool,
) -> Result<Option<IntLayer>> {
    let (kh, kw) = layer.kernel;
    let in_groups = layer.in_channels.div_ceil(4);
    let Some(scales) = layer.weight_scales.as_ref() else {
        return Ok(None);
    };
    let Some(&PostOp::Quantize(output)) = layer.post.first() else {
        return Ok(None);
    };
    let rows = in_groups * kh * kw;
    let mut packed = try_alloc(rows * out_padded, "autoencoder int8 weights")?;
    #[cfg(x86_kernels)]
    let mut pairs = try_alloc(rows * out_padded, "autoencoder int8 weights")?;
    let mut sums = try_alloc(rows * out_padded, "autoencoder int8 weights")?;
    for (oc, &scale) in scales.iter().enumerate().take(layer.out_channels) {
        for g in 0..in_groups {
            for ky in 0..kh {
                for kx in 0..kw {
                    let mut bytes = [0i8; 4];
                    for (k, byte) in bytes.iter_mut().enumerate() {
                        let ic = 4 * g + k;
                        if ic < layer.in_channels {
                            let q = (layer.weight(oc, ic, ky, kx) / scale).round();
                            if !(-128.0..=127.0).contains(&q) {
                                return Ok(None);
                            }
                            *byte = q as i8;
                        }
                    }
                    let at = ((g * kh + ky) * kw + kx) * out_padded + oc;
                    packed[at] = u32::from_le_bytes(bytes.map(|b| b as u8));
                    #[cfg(x86_kernels)]
                    {
                        let pair = |a: i8, b: i8| {
                            (a as i16 as u16 as u32) | ((b as i16 as u16 as u32) << 16)
                        };
                        pairs[at] = [pair(bytes[0], bytes[2]), pair(bytes[1], bytes[3])];
                    }
                    sums[at] = bytes.iter().map(|&b| i32::from(b)).sum();
                }
            }
        }
    }
    let mut bias = try_alloc(out_padded, "autoencoder int8 weights")?;
    let mut multiplier = try_alloc(out_padded, "autoencoder int8 weights")?;
    for oc in 0..layer.out_channels {
        let unit = input.scale * scales[oc];
        let b = (layer.bias[oc] / unit).round_ties_even();
        if !b.is_finite() || b.abs() > (1 << 30) as f32 {
            return Ok(None);
        }
        bias[oc] = b as i32;
        multiplier[oc] = unit / output.scale;
    }
    let next = match layer.post.last() {
        Some(&PostOp::Quantize(next)) if !last => Some(next),
        _ => None,
    };
    // The fused form selects its factor by the sign of the sum: for multipliers >= 0.
    let requantize = next
        .filter(|_| multiplier.iter().all(|&m| m >= 0.0 && m.is_finite()))
        .and_then(|next| Requantize::find(output, &layer.post[1..layer.post.len() - 1], next));
    let full_grid = output.range.1 - output.range.0 == (STEPS - 1) as f32;
    let values_of_steps =
        (last && full_grid && multiplier.iter().all(|m| m.is_finite())).then(|| {
            let low = output.range.0 - output.zero_point;
            core::array::from_fn(|k| {
                // The operations of `finish_row` on one value: the step's value, then
                // the post-operations.
                let mut one = [(low + k as f32) * output.scale];
                for op in &layer.post[1..] {
                    super::executor::apply_elementwise(*op, &mut one);
                }
                one[0]
            })
        });
    Ok(Some(IntLayer {
        in_groups,
        out_padded,
        packed,
        #[cfg(x86_kernels)]
        pairs,
        sums,
        bias,
        input_zero: i32::from(input.zero_code()),
        multiplier,
        output,
        post: layer.post[1..].to_vec(),
        next,
        requantize,
        values_of_steps,
    }))
}

/// Writes the network's input as codes, `[group][rows][columns]` (`plane` pixels per
/// group): the frames through their table, a float tensor through the grid; the
/// channels of the last group beyond the input's hold the zero code.
pub(super) fn pack_input(input: &Input<'_>, codes: &InputCodes, plane: usize, dst: &mut [u32]) {
    let zero = u32::from(codes.grid.zero_code()) * 0x0101_0101;
    for (g, group) in dst.chunks_exact_mut(plane).take(codes.groups).enumerate() {
        if let (Input::Frames(frames), true) = (input, 4 * g + 4 <= codes.channels) {
            // A whole group of frames: each word in one pass (the usual case).
            let [a, b, c, d] = core::array::from_fn(|k| &frames[4 * g + k][..plane]);
            if codes.frame_values_are_codes {
                pack_words(group, [a, b, c, d], |v| v);
            } else {
                let table = &codes.of_frame_value;
                pack_words(group, [a, b, c, d], |v| table[usize::from(v)]);
            }
            continue;
        }
        group.fill(zero);
        for k in 0..4 {
            let c = 4 * g + k;
            if c >= codes.channels {
                break;
            }
            let (shift, mask) = (8 * k, !(0xffu32 << (8 * k)));
            let put = |word: &mut u32, code: u8| *word = (*word & mask) | u32::from(code) << shift;
            match input {
                Input::Frames(frames) => {
                    for (word, &v) in group.iter_mut().zip(&frames[c][..plane]) {
                        put(word, codes.of_frame_value[usize::from(v)]);
                    }
                }
                Input::Tensor(values) => {
                    for (word, &x) in group.iter_mut().zip(&values[c * plane..][..plane]) {
                        put(word, codes.grid.code(x));
                    }
                }
            }
        }
    }
}

/// `words[i]` = the codes of pixel `i` of the four planes, plane `k` in byte `k`.
#[inline(always)]
fn pack_words(words: &mut [u32], [a, b, c, d]: [&[u8]; 4], code: impl Fn(u8) -> u8) {
    let n = words.len();
    let (a, b, c, d) = (&a[..n], &b[..n], &c[..n], &d[..n]);
    for (i, word) in words.iter_mut().enumerate() {
        *word = u32::from_le_bytes([code(a[i]), code(b[i]), code(c[i]), code(d[i])]);
    }
}

/// `2^23 + 2^22`: adding and subtracting it rounds an f32 of magnitude below `2^22` to
/// the nearest integer, ties to even (in the default rounding mode), in any vector
/// width (onnxruntime's requantisation rounds so).
const ROUNDING_MAGIC: f32 = 12_582_912.0;

/// The values of output channel `oc` of one output row from its exact sums (in
/// column order): rounded to the layer's output grid, then through the layer's other
/// post-operations. The last layer writes them into `values`; an inner layer writes
/// their codes into byte `oc % 4` of `words` (the row of the next layer's input
/// group; byte 0 sets the word, the others add their byte to it), using `values` as
/// scratch where it needs it. (An inner layer with a fused rounding writes each word
/// once, through [`finish_group`].)
#[inline(always)]
pub(super) fn finish_row(
    layer: &IntLayer,
    oc: usize,
    sums: &[i32],
    values: &mut [f32],
    words: Option<&mut [u32]>,
) {
    let step = Step::new(layer.output, layer.multiplier[oc]);
    let (Some(next), Some(words)) = (layer.next, words) else {
        for (v, &s) in values.iter_mut().zip(sums) {
            *v = step.value(s);
        }
        for op in &layer.post {
            super::executor::apply_elementwise(*op, values);
        }
        return;
    };
    let shift = 8 * (oc % 4);
    for (v, &s) in values.iter_mut().zip(sums) {
        *v = step.value(s);
    }
    // The next layer's rounding is the last operation; `code` rounds to the same grid,
    // so that operation is left to it.
    for op in &layer.post[..layer.post.len() - 1] {
        super::executor::apply_elementwise(*op, values);
    }
    if shift == 0 {
        for (w, &v) in words.iter_mut().zip(&*values) {
            *w = code(next, v);
        }
    } else {
        for (w, &v) in words.iter_mut().zip(&*values) {
            *w |= code(next, v) << shift;
        }
    }
}

/// `indices[i]` = the step (counted from the grid's start) of output channel `oc`'s
/// sum `sums[i]` rounded to the layer's output grid, for [`IntLayer::values_of_steps`].
#[inline(always)]
pub(super) fn step_indices(layer: &IntLayer, oc: usize, sums: &[i32], indices: &mut [u32]) {
    let step = Step::new(layer.output, layer.multiplier[oc]);
    // `steps + ROUNDING_MAGIC` is the magic's bits plus the integral steps.
    let offset = (ROUNDING_MAGIC.to_bits() as i32).wrapping_add(step.low as i32);
    for (index, &sum) in indices.iter_mut().zip(sums) {
        let bits = (step.clamped(sum) + ROUNDING_MAGIC).to_bits() as i32;
        *index = bits.wrapping_sub(offset) as u32 & (STEPS as u32 - 1);
    }
}

/// The codes of output channels `oc0 .. oc0 + count` (`count` 1 to 4) of an inner
/// layer whose rounding between layers has its fused form, from their exact sums
/// (`sums[k]`: channel `oc0 + k`, in column order; any row of the right length for
/// `k >= count`): `words[i]` holds channel `oc0 + k`'s code of column `i` in byte `k`
/// (bytes past `count` zero), each word written once.
#[inline(always)]
pub(super) fn finish_group(
    layer: &IntLayer,
    requantize: Requantize,
    (oc0, count): (usize, usize),
    sums: [&[i32]; 4],
    words: &mut [u32],
) {
    let steps: [Step; 4] =
        core::array::from_fn(|k| Step::new(layer.output, layer.multiplier[oc0 + k.min(count - 1)]));
    if requantize.unclamped {
        group_codes::<false>(requantize, steps, count, sums, words);
    } else {
        group_codes::<true>(requantize, steps, count, sums, words);
    }
}

/// [`finish_group`]'s loop, with or without the clamp of the sums' steps (`CLAMP`).
#[inline(always)]
fn group_codes<const CLAMP: bool>(
    requantize: Requantize,
    steps: [Step; 4],
    count: usize,
    sums: [&[i32]; 4],
    words: &mut [u32],
) {
    let mask = u32::MAX >> (8 * (4 - count));
    let n = words.len();
    let [a, b, c, d] = sums.map(|s| &s[..n]);
    let code = |k: usize, sum: i32| requantize.code_of_sum::<CLAMP>(steps[k], sum);
    for (i, word) in words.iter_mut().enumerate() {
        let codes = code(0, a[i]) | code(1, b[i]) << 8 | code(2, c[i]) << 16 | code(3, d[i]) << 24;
        *word = codes & mask;
    }
}

/// A sum's rounding to a layer's output grid.
#[derive(Clone, Copy)]
struct Step {
    multiplier: f32,
    /// The grid's range in steps from its zero point.
    low: f32,
    high: f32,
    scale: f32,
}

impl Step {
    fn new(q: Quantization, multiplier: f32) -> Self {
        Self {
            multiplier,
            low: q.range.0 - q.zero_point,
            high: q.range.1 - q.zero_point,
            scale: q.scale,
        }
    }

    /// The steps from the grid's zero point nearest `sum * multiplier`, as an integral
    /// f32: clamped to the range first (integer bounds: the same as clamping after
    /// rounding).
    #[inline(always)]
    fn steps(self, sum: i32) -> f32 {
        (self.clamped(sum) + ROUNDING_MAGIC) - ROUNDING_MAGIC
    }

    /// `sum * multiplier` clamped to the grid's range, not yet rounded.
    #[inline(always)]
    fn clamped(self, sum: i32) -> f32 {
        (sum as f32 * self.multiplier).clamp(self.low, self.high)
    }

    /// The grid's value nearest `sum * multiplier`.
    #[inline(always)]
    fn value(self, sum: i32) -> f32 {
        self.steps(sum) * self.scale
    }
}

/// What an inner layer does between the rounding of its sum and the rounding the next
/// layer reads (an identity, ReLU or LeakyReLU, then `x / next scale`), as one
/// multiply per sign of the steps: the codes of every step of the output grid equal
/// the operations' own, checked for each step at create ([`Requantize::find`]).
#[derive(Clone, Copy)]
pub(super) struct Requantize {
    /// Next steps per output step, for steps >= 0 and < 0.
    positive: f32,
    negative: f32,
    /// The next grid's range in steps from its zero point.
    low: f32,
    high: f32,
    /// The bits that turn `steps + ROUNDING_MAGIC` into the code.
    offset: i32,
    /// Whether a sum's steps need no clamp to the output grid's range: the code is a
    /// non-decreasing function of the steps that is, at each end of the range, what
    /// it is beyond it (checked at create).
    pub unclamped: bool,
}

impl Requantize {
    /// The code in the next grid of output step `steps` (an integral f32).
    #[inline(always)]
    fn code(self, steps: f32) -> u32 {
        self.code_by(steps, steps < 0.0)
    }

    /// The code in the next grid of output step `steps`, with the factor for steps
    /// below 0 where `negative`.
    #[inline(always)]
    fn code_by(self, steps: f32, negative: bool) -> u32 {
        let factor = if negative {
            self.negative
        } else {
            self.positive
        };
        let next = (steps * factor).clamp(self.low, self.high);
        ((next + ROUNDING_MAGIC).to_bits() as i32).wrapping_add(self.offset) as u32 & 0xff
    }

    /// The code in the next grid of `sum` rounded by `step` ([`Step::steps`], the clamp
    /// left out unless `CLAMP`), the factor chosen by the sign of the sum: the steps'
    /// sign or zero, since the multiplier is >= 0 and the range holds 0, and a zero step
    /// gives the same code with either factor, so the code of [`Requantize::code`]
    /// without its comparison.
    #[inline(always)]
    fn code_of_sum<const CLAMP: bool>(self, step: Step, sum: i32) -> u32 {
        let x = if CLAMP {
            step.clamped(sum)
        } else {
            sum as f32 * step.multiplier
        };
        self.code_by((x + ROUNDING_MAGIC) - ROUNDING_MAGIC, sum < 0)
    }

    /// The fused form of `between` (the post-operations between the layer's rounding to
    /// `output` and the next layer's rounding to `next`), or `None` where no factor
    /// pair gives every step's code exactly: the nearest factors and their neighbours
    /// within 8 units in the last place are tried, each against every step.
    fn find(output: Quantization, between: &[PostOp], next: Quantization) -> Option<Self> {
        let slope = match *between {
            [] | [PostOp::Activate(Activation::Identity)] => 1.0,
            [PostOp::Activate(Activation::Relu)] => 0.0,
            [PostOp::Activate(Activation::LeakyRelu(alpha))] => alpha,
            _ => return None,
        };
        let (output_steps, next_steps) = (Step::new(output, 1.0), Step::new(next, 1.0));
        let reference = |steps: f32| {
            let mut value = [steps * output.scale];
            for op in between {
                super::executor::apply_elementwise(*op, &mut value);
            }
            code(next, value[0])
        };
        let mut fused = Self {
            positive: 0.0,
            negative: 0.0,
            low: next_steps.low,
            high: next_steps.high,
            offset: ((next.zero_point - next.range.0) as i32)
                .wrapping_sub(ROUNDING_MAGIC.to_bits() as i32),
            unclamped: false,
        };
        // The first of `nearest` and its neighbours (0, +1, -1, +2, ... units in the
        // last place) that gives every step of `steps` its code, with `set` placing it.
        let search =
            |fused: Self, nearest: f32, steps: core::ops::Range<i32>, set: fn(&mut Self, f32)| {
                (0..=16).find_map(|i: i32| {
                    let delta = if i % 2 == 0 { i / 2 } else { -(i + 1) / 2 };
                    let factor =
                        f32::from_bits((nearest.to_bits() as i32).wrapping_add(delta) as u32);
                    let mut trial = fused;
                    set(&mut trial, factor);
                    steps
                        .clone()
                        .all(|k| trial.code(k as f32) == reference(k as f32))
                        .then_some(factor)
                })
            };
        let ratio = output.scale / next.scale;
        let (low, high) = (output_steps.low as i32, output_steps.high as i32);
        fused.positive = search(fused, ratio, 0..high + 1, |f, v| f.positive = v)?;
        fused.negative = search(fused, slope * ratio, low..0, |f, v| f.negative = v)?;
        if !(fused.positive.is_finite() && fused.negative.is_finite()) {
            return None;
        }
        // With factors >= 0 the code does not decrease with the steps (rounding does
        // not), so it is the same beyond each end of the range as at that end where it
        // is the same at the largest magnitudes an f32 has.
        let unclamped = |x: f32| fused.code((x + ROUNDING_MAGIC) - ROUNDING_MAGIC);
        fused.unclamped = fused.positive >= 0.0
            && fused.negative >= 0.0
            && unclamped(f32::MAX) == fused.code(high as f32)
            && unclamped(f32::MIN) == fused.code(low as f32);
        Some(fused)
    }
}

/// [`Quantization::code`] in integer vector operations: the steps clamped to the
/// grid's range (integer bounds: the same as clamping after rounding), rounded by
/// [`ROUNDING_MAGIC`] and read from the float's bits (a saturating `as` cast compiles
/// to a scalar conversion per value).
#[inline(always)]
fn code(q: Quantization, x: f32) -> u32 {
    let steps = (x / q.scale).clamp(q.range.0 - q.zero_point, q.range.1 - q.zero_point);
    let rounded = ((steps + ROUNDING_MAGIC).to_bits() as i32)
        .wrapping_sub(ROUNDING_MAGIC.to_bits() as i32)
        .wrapping_add((q.zero_point - q.range.0) as i32);
    // One byte, whatever a degenerate grid (a zero or NaN scale) made of the value.
    rounded as u32 & 0xff
}

/// A kernel family: the sums of `B` output channels over `N` runs of [`Kernel::COLUMNS`]
/// columns from `q0`, starting from `init`, written to `stage[b * stride..]`.
pub(super) trait Kernel {
    /// Columns per run.
    const COLUMNS: usize;
    /// # Safety
    /// For every tap, `tap.offset + q0 + N * COLUMNS <= prepared.len()` and
    /// `tap.weights * layer.out_padded + oc0 + B <= layer.packed.len()`;
    /// `(B - 1) * stride + N * COLUMNS <= stage.len()`; the CPU has the family's
    /// instructions.
    unsafe fn run<const B: usize, const N: usize>(
        prepared: &[u32],
        taps: &[Tap],
        layer: &IntLayer,
        at: (usize, usize),
        init: [i32; B],
        stage: &mut [i32],
        stride: usize,
    );
}

/// Plain code, 8 columns per run (the compiler vectorises it for the target).
pub(super) struct Portable;

impl Kernel for Portable {
    const COLUMNS: usize = 8;
    #[inline(always)]
    unsafe fn run<const B: usize, const N: usize>(
        prepared: &[u32],
        taps: &[Tap],
        layer: &IntLayer,
        (oc0, q0): (usize, usize),
        init: [i32; B],
        stage: &mut [i32],
        stride: usize,
    ) {
        const W: usize = Portable::COLUMNS;
        let mut sums = init.map(|i| [[i; W]; N]);
        for tap in taps {
            // SAFETY: in bounds by the caller's contract.
            let (src, weights) = unsafe {
                (
                    &*(prepared.as_ptr().add(tap.offset + q0) as *const [[u32; W]; N]),
                    &*(layer
                        .packed
                        .as_ptr()
                        .add(tap.weights * layer.out_padded + oc0)
                        as *const [u32; B]),
                )
            };
            for (runs, &w) in sums.iter_mut().zip(weights) {
                let w = w.to_le_bytes().map(|b| i32::from(b as i8));
                for (sum, run) in runs.iter_mut().zip(src) {
                    for (s, &x) in sum.iter_mut().zip(run) {
                        *s += (x & 0xff) as i32 * w[0]
                            + (x >> 8 & 0xff) as i32 * w[1]
                            + (x >> 16 & 0xff) as i32 * w[2]
                            + (x >> 24) as i32 * w[3];
                    }
                }
            }
        }
        for (b, runs) in sums.iter().enumerate() {
            let dst = &mut stage[b * stride..][..N * W];
            for (d, run) in dst.chunks_exact_mut(W).zip(&runs[..]) {
                d.copy_from_slice(run);
            }
        }
    }
}

#[cfg(x86_kernels)]
pub(super) use x86::{Avx2, Vnni};

#[cfg(x86_kernels)]
mod x86 {
    use super::{IntLayer, Kernel, Tap};
    use std::arch::x86_64::*;

    /// AVX2: each word's bytes split into two pairs of 16-bit values, multiplied and
    /// added pairwise into 32 bits (`vpmaddwd`, exact), 16 columns per run.
    pub struct Avx2;

    impl Kernel for Avx2 {
        const COLUMNS: usize = 16;
        #[target_feature(enable = "avx2")]
        #[inline]
        unsafe fn run<const B: usize, const N: usize>(
            prepared: &[u32],
            taps: &[Tap],
            layer: &IntLayer,
            (oc0, q0): (usize, usize),
            init: [i32; B],
            stage: &mut [i32],
            stride: usize,
        ) {
            let mut sums = init.map(|i| [[_mm256_set1_epi32(i); 2]; N]);
            let low_bytes = _mm256_set1_epi32(0x00ff_00ff);
            for tap in taps {
                // SAFETY: in bounds by the caller's contract.
                unsafe {
                    let src = prepared.as_ptr().add(tap.offset + q0);
                    let mut even = [[_mm256_setzero_si256(); 2]; N];
                    let mut odd = even;
                    for n in 0..N {
                        for h in 0..2 {
                            let x = _mm256_loadu_si256(src.add(16 * n + 8 * h) as *const __m256i);
                            even[n][h] = _mm256_and_si256(x, low_bytes);
                            odd[n][h] = _mm256_srli_epi16::<8>(x);
                        }
                    }
                    let pairs = layer
                        .pairs
                        .as_ptr()
                        .add(tap.weights * layer.out_padded + oc0);
                    for (b, channel) in sums.iter_mut().enumerate() {
                        let [e, o] = *pairs.add(b);
                        let (we, wo) = (_mm256_set1_epi32(e as i32), _mm256_set1_epi32(o as i32));
                        for (n, run) in channel.iter_mut().enumerate() {
                            for h in 0..2 {
                                let products = _mm256_add_epi32(
                                    _mm256_madd_epi16(even[n][h], we),
                                    _mm256_madd_epi16(odd[n][h], wo),
                                );
                                run[h] = _mm256_add_epi32(run[h], products);
                            }
                        }
                    }
                }
            }
            for (b, channel) in sums.iter().enumerate() {
                for (n, run) in channel.iter().enumerate() {
                    for (h, &sum) in run.iter().enumerate() {
                        // SAFETY: in bounds by the caller's contract.
                        unsafe {
                            let dst = stage.as_mut_ptr().add(b * stride + 16 * n + 8 * h);
                            _mm256_storeu_si256(dst as *mut __m256i, sum);
                        }
                    }
                }
            }
        }
    }

    /// AVX-512 VNNI: four byte products per lane added into 32 bits (`vpdpbusd`), 32
    /// columns per run.
    pub struct Vnni;

    impl Kernel for Vnni {
        const COLUMNS: usize = 32;
        #[target_feature(enable = "avx512f,avx512vnni")]
        #[inline]
        unsafe fn run<const B: usize, const N: usize>(
            prepared: &[u32],
            taps: &[Tap],
            layer: &IntLayer,
            (oc0, q0): (usize, usize),
            init: [i32; B],
            stage: &mut [i32],
            stride: usize,
        ) {
            let mut sums = init.map(|i| [[_mm512_set1_epi32(i); 2]; N]);
            for tap in taps {
                // SAFETY: in bounds by the caller's contract.
                unsafe {
                    let src = prepared.as_ptr().add(tap.offset + q0);
                    let mut x = [[_mm512_setzero_si512(); 2]; N];
                    for (n, run) in x.iter_mut().enumerate() {
                        for (h, half) in run.iter_mut().enumerate() {
                            *half = _mm512_loadu_si512(src.add(32 * n + 16 * h) as *const __m512i);
                        }
                    }
                    let weights = layer
                        .packed
                        .as_ptr()
                        .add(tap.weights * layer.out_padded + oc0);
                    for (b, channel) in sums.iter_mut().enumerate() {
                        let w = _mm512_set1_epi32(*weights.add(b) as i32);
                        for (run, xs) in channel.iter_mut().zip(&x) {
                            run[0] = _mm512_dpbusd_epi32(run[0], xs[0], w);
                            run[1] = _mm512_dpbusd_epi32(run[1], xs[1], w);
                        }
                    }
                }
            }
            for (b, channel) in sums.iter().enumerate() {
                for (n, run) in channel.iter().enumerate() {
                    // SAFETY: in bounds by the caller's contract.
                    unsafe {
                        let dst = stage.as_mut_ptr().add(b * stride + 32 * n);
                        _mm512_storeu_si512(dst as *mut __m512i, run[0]);
                        _mm512_storeu_si512(dst.add(16) as *mut __m512i, run[1]);
                    }
                }
            }
        }
    }
}

#[cfg(neon_kernels)]
pub(super) use neon::{Dot, Smlal};

#[cfg(neon_kernels)]
mod neon {
    use super::{IntLayer, Kernel, Tap};
    use std::arch::aarch64::*;

    /// NEON: the bytes of 8 words deinterleaved by channel (`LD4`), widened to 16 bits
    /// and multiplied by each channel's weight into 32-bit sums (`SMLAL`, `SMLAL2`),
    /// exact; 8 columns per run.
    pub struct Smlal;

    impl Kernel for Smlal {
        const COLUMNS: usize = 8;
        #[target_feature(enable = "neon")]
        #[inline]
        unsafe fn run<const B: usize, const N: usize>(
            prepared: &[u32],
            taps: &[Tap],
            layer: &IntLayer,
            (oc0, q0): (usize, usize),
            init: [i32; B],
            stage: &mut [i32],
            stride: usize,
        ) {
            let mut sums = init.map(|i| [[vdupq_n_s32(i); 2]; N]);
            for tap in taps {
                // SAFETY: in bounds by the caller's contract.
                unsafe {
                    let src = prepared.as_ptr().add(tap.offset + q0) as *const u8;
                    // x[n][c]: channel c of the run's 8 columns, as 16-bit values.
                    let mut x = [[vdupq_n_s16(0); 4]; N];
                    for (n, channels) in x.iter_mut().enumerate() {
                        let bytes = vld4_u8(src.add(32 * n));
                        let planes = [bytes.0, bytes.1, bytes.2, bytes.3];
                        for (channel, plane) in channels.iter_mut().zip(planes) {
                            *channel = vreinterpretq_s16_u16(vmovl_u8(plane));
                        }
                    }
                    let weights = layer
                        .packed
                        .as_ptr()
                        .add(tap.weights * layer.out_padded + oc0);
                    for (b, channel) in sums.iter_mut().enumerate() {
                        let w = (*weights.add(b)).to_le_bytes().map(|v| i16::from(v as i8));
                        for (run, xs) in channel.iter_mut().zip(&x) {
                            for (xc, &wc) in xs.iter().zip(&w) {
                                run[0] = vmlal_n_s16(run[0], vget_low_s16(*xc), wc);
                                run[1] = vmlal_high_n_s16(run[1], *xc, wc);
                            }
                        }
                    }
                }
            }
            for (b, channel) in sums.iter().enumerate() {
                for (n, run) in channel.iter().enumerate() {
                    // SAFETY: in bounds by the caller's contract.
                    unsafe {
                        let dst = stage.as_mut_ptr().add(b * stride + 8 * n);
                        vst1q_s32(dst, run[0]);
                        vst1q_s32(dst.add(4), run[1]);
                    }
                }
            }
        }
    }

    /// NEON with the dot-product extension (`SDOT`, Armv8.2; the Xavier's Carmel cores
    /// have it): four byte products per lane added into 32 bits, 16 columns per run.
    /// `SDOT` multiplies signed bytes, so the input codes (0..255) enter less 128 and
    /// the sums start 128 times the taps' weights higher: the same exact sums.
    pub struct Dot;

    /// `acc += ` the dot products of `x`'s and `w`'s signed bytes, lane by lane (written
    /// out: the intrinsic is not stable in this toolchain).
    #[target_feature(enable = "neon,dotprod")]
    #[inline]
    fn sdot(mut acc: int32x4_t, x: int8x16_t, w: int8x16_t) -> int32x4_t {
        // SAFETY: one register-only instruction of the CPU's dot-product extension.
        unsafe {
            core::arch::asm!(
                "sdot {acc:v}.4s, {x:v}.16b, {w:v}.16b",
                acc = inout(vreg) acc,
                x = in(vreg) x,
                w = in(vreg) w,
                options(pure, nomem, nostack, preserves_flags)
            );
        }
        acc
    }

    impl Kernel for Dot {
        const COLUMNS: usize = 16;
        #[target_feature(enable = "neon,dotprod")]
        #[inline]
        unsafe fn run<const B: usize, const N: usize>(
            prepared: &[u32],
            taps: &[Tap],
            layer: &IntLayer,
            (oc0, q0): (usize, usize),
            init: [i32; B],
            stage: &mut [i32],
            stride: usize,
        ) {
            let mut sums: [[[int32x4_t; 4]; N]; B] = core::array::from_fn(|b| {
                let weights: i32 = taps
                    .iter()
                    .map(|t| layer.sums[t.weights * layer.out_padded + oc0 + b])
                    .sum();
                [[vdupq_n_s32(init[b].wrapping_add(weights.wrapping_mul(128))); 4]; N]
            });
            let flip = vdupq_n_u8(0x80);
            for tap in taps {
                // SAFETY: in bounds by the caller's contract.
                unsafe {
                    let src = prepared.as_ptr().add(tap.offset + q0);
                    let mut x = [[vdupq_n_s8(0); 4]; N];
                    for (n, run) in x.iter_mut().enumerate() {
                        for (k, quarter) in run.iter_mut().enumerate() {
                            let words = vld1q_u32(src.add(16 * n + 4 * k));
                            *quarter =
                                vreinterpretq_s8_u8(veorq_u8(vreinterpretq_u8_u32(words), flip));
                        }
                    }
                    let weights = layer
                        .packed
                        .as_ptr()
                        .add(tap.weights * layer.out_padded + oc0);
                    for (b, channel) in sums.iter_mut().enumerate() {
                        let w = vreinterpretq_s8_u32(vdupq_n_u32(*weights.add(b)));
                        for (run, xs) in channel.iter_mut().zip(&x) {
                            for (sum, &quarter) in run.iter_mut().zip(xs) {
                                *sum = sdot(*sum, quarter, w);
                            }
                        }
                    }
                }
            }
            for (b, channel) in sums.iter().enumerate() {
                for (n, run) in channel.iter().enumerate() {
                    for (k, &sum) in run.iter().enumerate() {
                        // SAFETY: in bounds by the caller's contract.
                        unsafe {
                            vst1q_s32(stage.as_mut_ptr().add(b * stride + 16 * n + 4 * k), sum)
                        };
                    }
                }
            }
        }
    }
}

/// `stage[oc][phase][q]` = the layer's exact sum for every output channel and
/// computed column `q` of one output phase: bias, minus the input's zero code times
/// the taps' weights, plus the kernel's products; `columns` per phase, `phases`
/// phases, `block` channels per kernel call as the f32 plan has them.
#[inline(always)]
pub(super) fn accumulate<K: Kernel>(
    layer: &IntLayer,
    (columns, phases, block): (usize, usize, usize),
    prepared: &[u32],
    taps: &[Tap],
    phase: usize,
    stage: &mut [i32],
) {
    // The kernels read without bounds checks: prove every read in bounds once here.
    for tap in taps {
        assert!(tap.offset + columns <= prepared.len());
        assert!((tap.weights + 1) * layer.out_padded <= layer.packed.len());
    }
    assert!(columns.is_multiple_of(K::COLUMNS) && layer.out_padded.is_multiple_of(block));
    let geometry = (columns, phases * columns, phase);
    match block {
        4 => accumulate_block::<K, 4, 1>(layer, geometry, prepared, taps, stage),
        2 => accumulate_block::<K, 2, 2>(layer, geometry, prepared, taps, stage),
        _ => accumulate_block::<K, 1, 4>(layer, geometry, prepared, taps, stage),
    }
}

/// [`accumulate`] for blocks of `B` channels, `N` runs per call, single runs for the
/// columns left.
#[inline(always)]
fn accumulate_block<K: Kernel, const B: usize, const N: usize>(
    layer: &IntLayer,
    (columns, stride, phase): (usize, usize, usize),
    prepared: &[u32],
    taps: &[Tap],
    stage: &mut [i32],
) {
    for oc0 in (0..layer.out_padded).step_by(B) {
        let init: [i32; B] = core::array::from_fn(|b| {
            let weights: i32 = taps
                .iter()
                .map(|t| layer.sums[t.weights * layer.out_padded + oc0 + b])
                .sum();
            layer.bias[oc0 + b] - layer.input_zero * weights
        });
        let first = oc0 * stride + phase * columns;
        let mut q0 = 0;
        while q0 < columns {
            let wide = q0 + N * K::COLUMNS <= columns;
            let span = if wide { N * K::COLUMNS } else { K::COLUMNS };
            assert!(first + q0 + (B - 1) * stride + span <= stage.len());
            let at = &mut stage[first + q0..];
            // SAFETY: reads checked by `accumulate`, writes just now; the caller runs
            // `K` only on a CPU that has its instructions.
            unsafe {
                if wide {
                    K::run::<B, N>(prepared, taps, layer, (oc0, q0), init, at, stride)
                } else {
                    K::run::<B, 1>(prepared, taps, layer, (oc0, q0), init, at, stride)
                }
            }
            q0 += span;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid of `range` with its zero point at `zero` steps from its start.
    fn grid(scale: f32, zero: f32, signed: bool) -> Quantization {
        let range = if signed {
            (-128.0, 127.0)
        } else {
            (0.0, 255.0)
        };
        Quantization {
            scale,
            zero_point: range.0 + zero,
            range,
        }
    }

    #[test]
    fn fused_requantization_gives_the_codes_of_the_operations() {
        // Random grids and sums (far beyond the grid's range too): the fused form,
        // where it is found, gives the code of the sum's rounding, the activation and
        // the next rounding, as the operations themselves give it; so does its loop's
        // form (the factor by the sum's sign), and without the clamp of the steps where
        // the form says it needs none.
        let mut state = 1u64;
        let mut next_u32 = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 32) as u32
        };
        let (mut found, mut tried, mut unclamped) = (0, 0, 0);
        for trial in 0..300 {
            let unit = |bits: u32| 1e-4 + (bits % 10_000) as f32 * 1e-5;
            let output = grid(unit(next_u32()), (next_u32() % 256) as f32, trial % 2 == 0);
            let next = grid(unit(next_u32()), (next_u32() % 256) as f32, trial % 3 == 0);
            let between = match trial % 4 {
                0 => vec![],
                1 => vec![PostOp::Activate(Activation::Relu)],
                2 => vec![PostOp::Activate(Activation::LeakyRelu(0.1))],
                _ => vec![PostOp::Activate(Activation::LeakyRelu(
                    0.01 * (trial % 50) as f32,
                ))],
            };
            tried += 1;
            let Some(fused) = Requantize::find(output, &between, next) else {
                continue;
            };
            found += 1;
            unclamped += usize::from(fused.unclamped);
            let step = Step::new(output, 1e-3 + (next_u32() % 1000) as f32 * 1e-4);
            for _ in 0..2000 {
                let sum = (next_u32() as i32) >> (next_u32() % 24);
                let mut value = [step.value(sum)];
                for op in &between {
                    crate::model::executor::apply_elementwise(*op, &mut value);
                }
                let reference = code(next, value[0]);
                assert_eq!(
                    fused.code(step.steps(sum)),
                    reference,
                    "trial {trial}, {sum}"
                );
                assert_eq!(fused.code_of_sum::<true>(step, sum), reference, "{trial}");
                if fused.unclamped {
                    assert_eq!(fused.code_of_sum::<false>(step, sum), reference, "{trial}");
                }
            }
        }
        // Both loops are exercised.
        assert!(0 < unclamped && unclamped < found, "{unclamped} of {found}");
        // The fused form is the fast path: it must exist for nearly every grid.
        assert!(
            found * 100 >= tried * 95,
            "found for {found} of {tried} grids"
        );
    }

    #[test]
    fn no_fused_form_for_other_operations() {
        let q = grid(0.01, 0.0, false);
        let sigmoid = [PostOp::Activate(Activation::Sigmoid)];
        assert!(Requantize::find(q, &sigmoid, q).is_none());
        assert!(Requantize::find(q, &[], q).is_some());
    }
}
