//! Runs a [`Network`] with every buffer reserved up front: one activation map per
//! inner layer, and a few rows of scratch. The first layer reads the detector's ring of
//! 8-bit frames directly (scaled to [0, 1] row by row, no packed float input tensor);
//! the last layer either fills a caller's tensor or writes `|F_t - prediction|` straight
//! into the error map, one row at a time (no stored prediction).
//!
//! Both kinds of layer are computed output row by output row, and both reduce to the
//! same register-blocked kernel: a sum, over a list of taps, of a weight times a
//! contiguous run of a prepared input row.
//! - Convolution: every input row the output row needs is padded and split into its
//!   `stride` phases once, so tap (`ic`, `ky`, `kx`) is the run starting at column
//!   `kx / stride` of phase `kx % stride`.
//! - Transposed convolution: the output row is computed phase by phase (output columns
//!   `e` with `e % stride == p`); phase `p` takes the taps `kx = p + m * stride`, each the
//!   input row shifted by `m`, so no product is wasted on the zeros a scatter would
//!   insert.
//!
//! The kernel keeps `BLOCK` output channels times `W` columns in registers (16 with
//! AVX2, 32 with AVX-512, 8 otherwise) and walks the taps once. Every output value is `bias + sum` with the taps added in the
//! same order whatever the vector width, so the AVX2 and the baseline builds give
//! bit-identical results (no FMA).

use super::network::{scaled_error, Activation, Layer, LayerKind, Network, Quantization};
use crate::status::{try_alloc, Result};

/// Where the first layer's input comes from.
pub enum Input<'a> {
    /// A `[n*C, H, W]` float tensor in [0, 1].
    Tensor(&'a [f32]),
    /// `n` 8-bit luma frames of `H x W`, oldest first (scaled by 1/255).
    Frames(&'a [&'a [u8]]),
}

/// Where the last layer's output goes.
pub enum Output<'a> {
    /// A `[C, H, W]` float tensor (the prediction).
    Tensor(&'a mut [f32]),
    /// `error[i] = |target[i] / 255 - prediction[i]|` for a one-channel model, divided by
    /// `SCALE_FLOOR + scale[i]` for a model that predicts its scale (see
    /// [`super::network::scaled_error`]).
    Error {
        /// The frame being predicted, 8-bit luma `H x W`.
        target: &'a [u8],
        /// The error map, `H x W`.
        error: &'a mut [f32],
    },
}

/// Stage rows are a multiple of this many columns: every kernel width divides it.
const COLUMNS: usize = 32;
/// Output channels one kernel call computes (layers with a multiple of it).
const BLOCK: usize = 4;

/// One term of the kernel's sum.
#[derive(Clone, Copy, Default)]
struct Tap {
    /// Start of the input run in the prepared rows.
    offset: usize,
    /// Row of the packed weights (`(ic * kh + ky) * kw + kx`).
    weights: usize,
}

/// A layer's weights and scratch geometry, fixed at create.
struct LayerPlan {
    /// Weights as `[(ic * kh + ky) * kw + kx][oc]`, channels padded to `out_padded`.
    packed: Vec<f32>,
    /// Output channels rounded up to the kernel's block.
    out_padded: usize,
    /// Output channels per kernel call: [`BLOCK`] or 1.
    block: usize,
    /// Output phases: the column stride of a transposed convolution, 1 for a
    /// convolution.
    phases: usize,
    /// Columns per phase computed (a multiple of [`COLUMNS`]).
    stage_columns: usize,
    /// Length of one prepared input row (one input channel and kernel row).
    prepared_len: usize,
    /// Convolution: length of one phase of a prepared row. Transposed: the shift `M`
    /// of the row (its first input value's index).
    prepared_phase: usize,
}

impl LayerPlan {
    fn new(layer: &Layer) -> Result<Self> {
        let (kh, kw) = layer.kernel;
        let sx = layer.stride.1;
        let (_, iw) = layer.in_size;
        let (_, ow) = layer.out_size;
        let block = if layer.out_channels.is_multiple_of(BLOCK) {
            BLOCK
        } else {
            1
        };
        let out_padded = layer.out_channels.div_ceil(block) * block;
        let taps = layer.in_channels * kh * kw;
        let mut packed = try_alloc(taps * out_padded, "autoencoder weights")?;
        for oc in 0..layer.out_channels {
            for ic in 0..layer.in_channels {
                for ky in 0..kh {
                    for kx in 0..kw {
                        packed[((ic * kh + ky) * kw + kx) * out_padded + oc] =
                            layer.weight(oc, ic, ky, kx);
                    }
                }
            }
        }
        let round = |n: usize| n.div_ceil(COLUMNS) * COLUMNS;
        let (phases, stage_columns, prepared_len, prepared_phase) = match layer.kind {
            LayerKind::Conv => {
                let ext_w = layer.pads[1] + iw + layer.pads[3];
                let stage = round(ow);
                let phase = ext_w.div_ceil(sx).max(stage + (kw - 1) / sx);
                (1, stage, sx * phase, phase)
            }
            LayerKind::ConvTranspose => {
                let shift = (kw - 1) / sx;
                let stage = round((ow - 1 + layer.pads[1]) / sx + 1);
                (sx, stage, (shift + iw).max(stage + shift), shift)
            }
        };
        Ok(Self {
            packed,
            out_padded,
            block,
            phases,
            stage_columns,
            prepared_len,
            prepared_phase,
        })
    }
}

/// The vector instructions the executor uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Vectors {
    /// The target's baseline (SSE2 on x86-64, NEON on aarch64), through code the
    /// compiler vectorises.
    Baseline,
    /// AVX2, 8 lanes (x86-64, detected at run time).
    Avx2,
    /// AVX-512F, 16 lanes (x86-64, detected at run time).
    Avx512,
}

impl Vectors {
    /// The widest level this CPU has (the baseline with the `portable` feature).
    pub fn detect() -> Self {
        #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Vectors::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Vectors::Avx2;
            }
        }
        Vectors::Baseline
    }
}

/// A network with its reserved buffers.
pub struct Executor {
    network: Network,
    /// What [`Executor::run`] uses.
    vectors: Vectors,
    plans: Vec<LayerPlan>,
    /// Output of every layer but the last, `[channels][rows][columns]`.
    activations: Vec<Vec<f32>>,
    /// The prepared input rows of one output row, `[ic][ky][prepared_len]`.
    prepared: Vec<f32>,
    /// The kernel's sums for one output row, `[oc][phase][stage_columns]`.
    stage: Vec<f32>,
    /// The taps of one output row (and phase).
    taps: Vec<Tap>,
    /// One input row.
    row: Vec<f32>,
    /// The last layer's output rows (all channels of one row).
    last_rows: Vec<f32>,
}

/// Read access to a layer's input rows.
enum Source<'a> {
    Tensor(&'a [f32]),
    Frames(&'a [&'a [u8]], Option<Quantization>),
}

impl Source<'_> {
    /// Writes input row `iy` of channel `ic` (`dst.len()` columns) into `dst`.
    #[inline]
    fn row(&self, ic: usize, iy: usize, rows: usize, dst: &mut [f32]) {
        let width = dst.len();
        match self {
            Source::Tensor(t) => dst.copy_from_slice(&t[(ic * rows + iy) * width..][..width]),
            Source::Frames(frames, quantize) => {
                let src = &frames[ic][iy * width..][..width];
                const SCALE: f32 = 1.0 / 255.0;
                for (d, &v) in dst.iter_mut().zip(src) {
                    *d = v as f32 * SCALE;
                }
                if let Some(q) = quantize {
                    dst.iter_mut().for_each(|v| *v = q.apply(*v));
                }
            }
        }
    }
}

/// The reserved scratch, borrowed for one layer.
struct Scratch<'a> {
    prepared: &'a mut [f32],
    stage: &'a mut [f32],
    taps: &'a mut [Tap],
    row: &'a mut [f32],
}

impl Executor {
    /// Reserves the buffers for the network.
    pub fn new(network: Network) -> Result<Self> {
        let mut activations = Vec::new();
        let mut plans = Vec::new();
        let (mut prepared, mut stage, mut taps, mut row, mut last) = (0, 0, 0, 0, 0);
        for (index, layer) in network.layers.iter().enumerate() {
            let (oh, ow) = layer.out_size;
            if index + 1 < network.layers.len() {
                activations.push(try_alloc(
                    layer.out_channels * oh * ow,
                    "autoencoder activations",
                )?);
            } else {
                last = layer.out_channels * ow;
            }
            let plan = LayerPlan::new(layer)?;
            let (kh, kw) = layer.kernel;
            prepared = prepared.max(layer.in_channels * kh * plan.prepared_len);
            stage = stage.max(plan.out_padded * plan.phases * plan.stage_columns);
            taps = taps.max(layer.in_channels * kh * kw);
            // Padded input rows (convolutions), joined output phases (transposed).
            row = row
                .max(plan.prepared_len)
                .max(plan.phases * plan.stage_columns);
            plans.push(plan);
        }
        Ok(Self {
            activations,
            plans,
            prepared: try_alloc(prepared, "autoencoder rows")?,
            stage: try_alloc(stage, "autoencoder rows")?,
            taps: try_alloc(taps, "autoencoder rows")?,
            row: try_alloc(row, "autoencoder rows")?,
            last_rows: try_alloc(last, "autoencoder rows")?,
            network,
            vectors: Vectors::detect(),
        })
    }

    /// The network it runs.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Makes [`Executor::run`] use `vectors` (by default the widest the CPU has).
    pub fn set_vectors(&mut self, vectors: Vectors) {
        self.vectors = vectors;
    }

    /// Runs the network once with the vectors set (by default the widest the CPU has).
    pub fn run(&mut self, input: Input<'_>, output: Output<'_>) {
        self.run_with(self.vectors, input, output)
    }

    /// Runs the network once with the given vectors (a level the CPU lacks falls back
    /// to the baseline). Every level gives bit-identical results.
    pub fn run_with(&mut self, vectors: Vectors, input: Input<'_>, output: Output<'_>) {
        #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
        match vectors {
            Vectors::Avx512 if std::arch::is_x86_feature_detected!("avx512f") => {
                // SAFETY: the CPU has AVX-512F. No FMA, so every value is bit-identical
                // to the baseline build.
                return unsafe { self.run_avx512(input, output) };
            }
            Vectors::Avx2 if std::arch::is_x86_feature_detected!("avx2") => {
                // SAFETY: the CPU has AVX2 (8 lanes; no FMA, as above).
                return unsafe { self.run_avx2(input, output) };
            }
            _ => {}
        }
        let _ = vectors;
        self.run_portable::<8>(input, output)
    }

    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&mut self, input: Input<'_>, output: Output<'_>) {
        self.run_portable::<16>(input, output)
    }

    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    #[target_feature(enable = "avx512f")]
    unsafe fn run_avx512(&mut self, input: Input<'_>, output: Output<'_>) {
        self.run_portable::<{ avx512::COLUMNS }>(input, output)
    }

    /// Runs the network with a kernel `W` columns wide.
    #[inline(always)]
    fn run_portable<const W: usize>(&mut self, input: Input<'_>, mut output: Output<'_>) {
        let count = self.network.layers.len();
        for index in 0..count {
            let (done, rest) = self.activations.split_at_mut(index.min(count - 1));
            let source = if index == 0 {
                match &input {
                    Input::Tensor(t) => Source::Tensor(t),
                    Input::Frames(frames) => Source::Frames(frames, self.network.quantize_input),
                }
            } else {
                Source::Tensor(&done[index - 1])
            };
            let layer = &self.network.layers[index];
            let plan = &self.plans[index];
            let mut scratch = Scratch {
                prepared: &mut self.prepared,
                stage: &mut self.stage,
                taps: &mut self.taps,
                row: &mut self.row,
            };
            let (oh, ow) = layer.out_size;
            if index + 1 < count {
                let out = &mut rest[0];
                for oy in 0..oh {
                    compute_row::<W>(layer, plan, &source, oy, &mut scratch);
                    for oc in 0..layer.out_channels {
                        let dst = &mut out[(oc * oh + oy) * ow..][..ow];
                        finish_row(layer, plan, scratch.stage, scratch.row, oc, dst);
                    }
                }
            } else {
                for oy in 0..oh {
                    compute_row::<W>(layer, plan, &source, oy, &mut scratch);
                    for oc in 0..layer.out_channels {
                        let dst = &mut self.last_rows[oc * ow..][..ow];
                        finish_row(layer, plan, scratch.stage, scratch.row, oc, dst);
                    }
                    match &mut output {
                        Output::Tensor(t) => {
                            for oc in 0..layer.out_channels {
                                t[(oc * oh + oy) * ow..][..ow]
                                    .copy_from_slice(&self.last_rows[oc * ow..][..ow]);
                            }
                        }
                        Output::Error { target, error } => {
                            const SCALE: f32 = 1.0 / 255.0;
                            let dst = &mut error[oy * ow..][..ow];
                            let truth = &target[oy * ow..][..ow];
                            let (mean, scale) = self.last_rows.split_at(ow);
                            if self.network.info.predicts_scale {
                                for (((e, &t), &p), &s) in
                                    dst.iter_mut().zip(truth).zip(mean).zip(&scale[..ow])
                                {
                                    *e = scaled_error(t as f32 * SCALE, p, Some(s));
                                }
                            } else {
                                for ((e, &t), &p) in dst.iter_mut().zip(truth).zip(mean) {
                                    *e = scaled_error(t as f32 * SCALE, p, None);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Computes the sums of output row `oy` of every channel into `scratch.stage`.
#[inline(always)]
fn compute_row<const W: usize>(
    layer: &Layer,
    plan: &LayerPlan,
    source: &Source<'_>,
    oy: usize,
    scratch: &mut Scratch<'_>,
) {
    let (ih, iw) = layer.in_size;
    let (sy, sx) = layer.stride;
    let (kh, kw) = layer.kernel;
    let pt = layer.pads[0];
    let len = plan.prepared_len;
    match layer.kind {
        LayerKind::Conv => {
            let pl = layer.pads[1];
            let phase_len = plan.prepared_phase;
            let mut count = 0;
            for ky in 0..kh {
                let Some(iy) = (oy * sy + ky).checked_sub(pt).filter(|&iy| iy < ih) else {
                    continue;
                };
                for ic in 0..layer.in_channels {
                    let base = (ic * kh + ky) * len;
                    let prepared = &mut scratch.prepared[base..base + len];
                    if sx == 1 {
                        prepared[..pl].fill(0.0);
                        prepared[pl + iw..].fill(0.0);
                        source.row(ic, iy, ih, &mut prepared[pl..pl + iw]);
                    } else {
                        // The padded row, then its phases: phase p holds the padded
                        // columns e = p, p + sx, ...
                        let padded = &mut scratch.row[..sx * phase_len];
                        padded[..pl].fill(0.0);
                        padded[pl + iw..].fill(0.0);
                        source.row(ic, iy, ih, &mut padded[pl..pl + iw]);
                        if sx == 2 {
                            let (even, odd) = prepared.split_at_mut(phase_len);
                            deinterleave(padded, &mut even[..phase_len], &mut odd[..phase_len]);
                        } else {
                            for (j, group) in padded.chunks_exact(sx).enumerate() {
                                for (phase, &v) in group.iter().enumerate() {
                                    prepared[phase * phase_len + j] = v;
                                }
                            }
                        }
                    }
                    for kx in 0..kw {
                        scratch.taps[count] = Tap {
                            offset: base + (kx % sx) * phase_len + kx / sx,
                            weights: (ic * kh + ky) * kw + kx,
                        };
                        count += 1;
                    }
                }
            }
            accumulate::<W>(
                plan,
                scratch.prepared,
                &scratch.taps[..count],
                0,
                scratch.stage,
            );
        }
        LayerKind::ConvTranspose => {
            let shift = plan.prepared_phase;
            let ext_oy = oy + pt;
            let rows = |ky: usize| {
                ext_oy
                    .checked_sub(ky)
                    .filter(|s| s % sy == 0 && s / sy < ih)
                    .map(|s| s / sy)
            };
            for ky in 0..kh {
                let Some(iy) = rows(ky) else { continue };
                for ic in 0..layer.in_channels {
                    let base = (ic * kh + ky) * len;
                    let prepared = &mut scratch.prepared[base..base + len];
                    prepared[..shift].fill(0.0);
                    prepared[shift + iw..].fill(0.0);
                    source.row(ic, iy, ih, &mut prepared[shift..shift + iw]);
                }
            }
            for phase in 0..sx {
                let mut count = 0;
                for ky in (0..kh).filter(|&ky| rows(ky).is_some()) {
                    for ic in 0..layer.in_channels {
                        let base = (ic * kh + ky) * len;
                        for kx in (phase..kw).step_by(sx) {
                            scratch.taps[count] = Tap {
                                offset: base + shift - (kx - phase) / sx,
                                weights: (ic * kh + ky) * kw + kx,
                            };
                            count += 1;
                        }
                    }
                }
                accumulate::<W>(
                    plan,
                    scratch.prepared,
                    &scratch.taps[..count],
                    phase,
                    scratch.stage,
                );
            }
        }
    }
}

/// `stage[oc][phase][q] = sum over taps of weight[tap][oc] * prepared[tap.offset + q]`
/// for every output channel and every computed column `q`, `W` columns at a time.
#[inline(always)]
fn accumulate<const W: usize>(
    plan: &LayerPlan,
    prepared: &[f32],
    taps: &[Tap],
    phase: usize,
    stage: &mut [f32],
) {
    let columns = plan.stage_columns;
    // The kernel reads without bounds checks: prove every read in bounds once here.
    for tap in taps {
        assert!(tap.offset + columns <= prepared.len());
        assert!((tap.weights + 1) * plan.out_padded <= plan.packed.len());
    }
    assert!(columns.is_multiple_of(W));
    for oc0 in (0..plan.out_padded).step_by(plan.block) {
        for q0 in (0..columns).step_by(W) {
            #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
            if W == avx512::COLUMNS && plan.block == BLOCK {
                let start = (oc0 * plan.phases + phase) * columns + q0;
                let stride = plan.phases * columns;
                assert!(start + (BLOCK - 1) * stride + W <= stage.len());
                // SAFETY: reads checked above, writes just now; W = 32 is only run by
                // `run_avx512`, on a CPU with AVX-512F.
                unsafe {
                    avx512::kernel(prepared, taps, plan, oc0, q0, &mut stage[start..], stride)
                };
                continue;
            }
            if plan.block == BLOCK {
                // SAFETY: checked above (q0 + W <= columns, oc0 + BLOCK <= out_padded).
                let sums = unsafe { kernel::<BLOCK, W>(prepared, taps, plan, oc0, q0) };
                for (b, sum) in sums.iter().enumerate() {
                    let start = ((oc0 + b) * plan.phases + phase) * columns + q0;
                    stage[start..start + W].copy_from_slice(sum);
                }
            } else {
                // SAFETY: as above, with one channel.
                let [sum] = unsafe { kernel::<1, W>(prepared, taps, plan, oc0, q0) };
                let start = (oc0 * plan.phases + phase) * columns + q0;
                stage[start..start + W].copy_from_slice(&sum);
            }
        }
    }
}

/// The sums of `B` output channels from `oc0` over `W` columns from `q0`, kept in
/// registers while the taps are walked once.
///
/// # Safety
/// For every tap, `tap.offset + q0 + W <= prepared.len()` and
/// `tap.weights * plan.out_padded + oc0 + B <= plan.packed.len()`.
#[inline(always)]
unsafe fn kernel<const B: usize, const W: usize>(
    prepared: &[f32],
    taps: &[Tap],
    plan: &LayerPlan,
    oc0: usize,
    q0: usize,
) -> [[f32; W]; B] {
    let mut sums = [[0.0f32; W]; B];
    for tap in taps {
        // SAFETY: in bounds by the caller's contract; arrays of f32 need no alignment
        // beyond f32's.
        let (src, weights) = unsafe {
            (
                &*(prepared.as_ptr().add(tap.offset + q0) as *const [f32; W]),
                &*(plan
                    .packed
                    .as_ptr()
                    .add(tap.weights * plan.out_padded + oc0)
                    as *const [f32; B]),
            )
        };
        for (sum, &w) in sums.iter_mut().zip(weights) {
            for (s, &x) in sum.iter_mut().zip(src) {
                *s += w * x;
            }
        }
    }
    sums
}

/// The kernel for AVX-512: [`BLOCK`] channels times 32 columns in eight 16-lane
/// registers (the compiler keeps `[f32; 32]` arrays in 8-lane halves, which spill).
#[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
mod avx512 {
    use super::{LayerPlan, Tap, BLOCK};
    use std::arch::x86_64::*;

    /// Columns per call.
    pub const COLUMNS: usize = 32;

    /// Writes the sums of channels `oc0..oc0 + BLOCK` over columns `q0..q0 + 32` to
    /// `stage[b * stride..][..32]` for channel `oc0 + b`; the same additions in the same
    /// order as the portable kernel, so the same values.
    ///
    /// # Safety
    /// The CPU has AVX-512F; the reads are in bounds as for the portable kernel, and
    /// `(BLOCK - 1) * stride + 32 <= stage.len()`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub unsafe fn kernel(
        prepared: &[f32],
        taps: &[Tap],
        plan: &LayerPlan,
        oc0: usize,
        q0: usize,
        stage: &mut [f32],
        stride: usize,
    ) {
        let mut sums = [_mm512_setzero_ps(); 2 * BLOCK];
        for tap in taps {
            // SAFETY: in bounds by the caller's contract.
            unsafe {
                let src = prepared.as_ptr().add(tap.offset + q0);
                let (low, high) = (_mm512_loadu_ps(src), _mm512_loadu_ps(src.add(16)));
                let weights = plan
                    .packed
                    .as_ptr()
                    .add(tap.weights * plan.out_padded + oc0);
                for b in 0..BLOCK {
                    let w = _mm512_set1_ps(*weights.add(b));
                    sums[2 * b] = _mm512_add_ps(sums[2 * b], _mm512_mul_ps(w, low));
                    sums[2 * b + 1] = _mm512_add_ps(sums[2 * b + 1], _mm512_mul_ps(w, high));
                }
            }
        }
        for b in 0..BLOCK {
            // SAFETY: in bounds by the caller's contract.
            unsafe {
                let dst = stage.as_mut_ptr().add(b * stride);
                _mm512_storeu_ps(dst, sums[2 * b]);
                _mm512_storeu_ps(dst.add(16), sums[2 * b + 1]);
            }
        }
    }
}

/// `even[j] = pairs[2j]`, `odd[j] = pairs[2j + 1]` (indexed loops of known length
/// vectorise into shuffles; iterator chains did not).
#[inline(always)]
fn deinterleave(pairs: &[f32], even: &mut [f32], odd: &mut [f32]) {
    let n = even.len().min(odd.len()).min(pairs.len() / 2);
    let (pairs, even, odd) = (&pairs[..2 * n], &mut even[..n], &mut odd[..n]);
    for j in 0..n {
        even[j] = pairs[2 * j];
        odd[j] = pairs[2 * j + 1];
    }
}

/// `pairs[2j] = even[j]`, `pairs[2j + 1] = odd[j]`.
#[inline(always)]
fn interleave(even: &[f32], odd: &[f32], pairs: &mut [f32]) {
    let n = even.len().min(odd.len()).min(pairs.len() / 2);
    let (pairs, even, odd) = (&mut pairs[..2 * n], &even[..n], &odd[..n]);
    for j in 0..n {
        pairs[2 * j] = even[j];
        pairs[2 * j + 1] = odd[j];
    }
}

/// Writes output row `dst` of channel `oc` from the stage: bias plus sums, in output
/// column order, then the int8 rounding and the activation.
#[inline(always)]
fn finish_row(
    layer: &Layer,
    plan: &LayerPlan,
    stage: &[f32],
    row: &mut [f32],
    oc: usize,
    dst: &mut [f32],
) {
    let bias = layer.bias[oc];
    let columns = plan.stage_columns;
    let sums = &stage[oc * plan.phases * columns..(oc + 1) * plan.phases * columns];
    if plan.phases == 1 {
        for (d, &s) in dst.iter_mut().zip(sums) {
            *d = bias + s;
        }
    } else {
        // Interleave the phases (column e of the uncropped output is column e / sx of
        // phase e % sx), then crop: output column ox is e = ox + pl.
        let (sx, pl) = (plan.phases, layer.pads[1]);
        let joined = &mut row[..sx * columns];
        if sx == 2 {
            let (even, odd) = sums.split_at(columns);
            interleave(&even[..columns], &odd[..columns], joined);
        } else {
            for (j, group) in joined.chunks_exact_mut(sx).enumerate() {
                for (phase, v) in group.iter_mut().enumerate() {
                    *v = sums[phase * columns + j];
                }
            }
        }
        for (d, &s) in dst.iter_mut().zip(&joined[pl..]) {
            *d = bias + s;
        }
    }
    if let Some(q) = layer.quantize_conv {
        dst.iter_mut().for_each(|v| *v = q.apply(*v));
    }
    // One loop per activation, so each vectorises.
    match layer.activation {
        Activation::Identity => {}
        Activation::Relu => dst.iter_mut().for_each(|v| *v = v.max(0.0)),
        Activation::LeakyRelu(alpha) => dst
            .iter_mut()
            .for_each(|v| *v = if *v >= 0.0 { *v } else { alpha * *v }),
        Activation::Sigmoid => dst
            .iter_mut()
            .for_each(|v| *v = Activation::Sigmoid.apply(*v)),
    }
    if let Some(q) = layer.quantize_output {
        dst.iter_mut().for_each(|v| *v = q.apply(*v));
    }
}
