//! Runs a [`Network`] with every buffer reserved up front: one activation map per
//! inner layer, and a few rows of scratch. The first layer reads the detector's ring of
//! 8-bit frames directly (scaled to [0, 1] row by row, no packed float input tensor),
//! and a layer after a `Concat` reads each channel from the tensor it comes from;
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
//! AVX2, 32 with AVX-512, 8 otherwise) and walks the taps once; a layer of 2 or 1
//! output channels (the last: a prediction and its scale) takes 2 or 4 times the columns
//! per call, so it keeps as many sums in flight. A stride-2 convolution splits each input
//! row into its even and odd columns as it reads it. Every output value is `bias + sum`
//! with the taps added in the same order whatever the vector width, so the AVX2 and the
//! baseline builds give bit-identical results (no FMA).
//!
//! A QDQ int8 model of the form onnxruntime's `quantize_static` writes (a chain, every
//! layer rounded to an int8 grid) runs on the integer path instead ([`Arithmetic`],
//! `int8.rs`): the same row machinery over 32-bit words of four channels' codes, exact
//! integer sums, and the rounding and activations of each output row in f32.

use super::error_map::{error_row, log_scale_row, mean_of_channels, unit, unit_row};
use super::int8::{self, InputCodes, IntLayer};
use super::network::{Activation, Layer, LayerKind, Network, PostOp, Quantization};
use crate::cpu::CpuLevel;
use crate::error::{try_alloc, Result};
use crate::threads::{share, PerPart, Pool};

/// Where the first layer's input comes from.
pub enum Input<'a> {
    /// A `[n*C, H, W]` float tensor in [0, 1].
    Tensor(&'a [f32]),
    /// `n * C` 8-bit planes of `H x W` (scaled by 1/255): the frames oldest first,
    /// each frame's C channels adjacent.
    Frames(&'a [&'a [u8]]),
}

/// Where the last layer's output goes.
pub enum Output<'a> {
    /// A `[C, H, W]` float tensor (the prediction).
    Tensor(&'a mut [f32]),
    /// `error[i] = |target[i] / 255 - prediction[i]|` for a one-channel model, divided by
    /// `SCALE_FLOOR + scale[i]` for a model that predicts its scale (see
    /// [`super::error_map::scaled_error`]); for C channels, the mean over them.
    Error {
        /// The frame being predicted: C 8-bit planes of `H x W`, one after the other.
        target: &'a [u8],
        /// The error map, `H x W`.
        error: &'a mut [f32],
        /// For a model that predicts its scale: `log2(SCALE_FLOOR + scale)` per pixel
        /// (the mean over the channels), `H x W`, for [`super::error_map::ScaleFit`];
        /// `None` or a model without a scale: not written.
        log_scale: Option<&'a mut [f32]>,
    },
}

/// Stage rows are a multiple of this many columns: every kernel width divides it.
const COLUMNS: usize = 32;
/// Output channels one kernel call computes (layers with a multiple of it).
const BLOCK: usize = 4;

/// One term of the kernel's sum.
#[derive(Clone, Copy, Default)]
#[repr(C)]
pub(super) struct Tap {
    /// Start of the input run in the prepared rows.
    pub(super) offset: usize,
    /// Row of the packed weights (`(ic * kh + ky) * kw + kx`, `ic` a channel group on
    /// the int8 path).
    pub(super) weights: usize,
}

// SAFETY: two `usize` fields in C layout (no padding); zero bytes are the default.
unsafe impl crate::error::Zeroable for Tap {}

/// Which arithmetic an [`Executor`] runs a QDQ int8 model with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arithmetic {
    /// Integer kernels for a QDQ int8 model the integer path covers (a chain of
    /// layers, each rounded to an int8 grid: what onnxruntime's `quantize_static`
    /// writes; see `int8.rs`), f32 for every other model.
    Auto,
    /// f32 always: a QDQ model's roundings reproduced in f32 on dequantised weights
    /// (the reference the integer path is compared with).
    Float,
}

impl Arithmetic {
    /// What a pipeline uses: [`Arithmetic::Auto`], or [`Arithmetic::Float`] when the
    /// `MROI_ARITHMETIC` environment variable is `float` (for measuring the integer
    /// path against its reference, and for ruling out a fault in it).
    pub fn for_environment() -> Self {
        match std::env::var("MROI_ARITHMETIC").as_deref() {
            Ok("float") => Arithmetic::Float,
            _ => Arithmetic::Auto,
        }
    }
}

/// A layer's weights and scratch geometry, fixed at create.
struct LayerPlan {
    /// The layer's inputs in channel order: (tensor, channels), see [`Layer::inputs`].
    parts: Vec<(usize, usize)>,
    /// Weights as `[(ic * kh + ky) * kw + kx][oc]`, channels padded to `out_padded`.
    packed: Vec<f32>,
    /// Output channels rounded up to the kernel's block.
    out_padded: usize,
    /// Output channels per kernel call: [`BLOCK`], 2 or 1 (a narrower block spans more
    /// columns per call, so every kernel keeps as many sums in registers).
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
    fn new(layer: &Layer, parts: Vec<(usize, usize)>) -> Result<Self> {
        let (kh, kw) = layer.kernel;
        let sx = layer.stride.1;
        let (_, iw) = layer.in_size;
        let (_, ow) = layer.out_size;
        let block = [BLOCK, 2, 1]
            .into_iter()
            .find(|&b| layer.out_channels.is_multiple_of(b))
            .unwrap_or(1);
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
            parts,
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

/// A network with its reserved buffers.
pub struct Executor {
    /// The threads of [`Executor::run`] (only the caller's for an executor that runs on
    /// its pipeline's pool, [`Executor::for_pool`]). First, so that they are stopped
    /// and joined before the buffers they write are dropped.
    pool: Pool,
    network: Network,
    /// What [`Executor::run`] uses.
    cpu: CpuLevel,
    plans: Vec<LayerPlan>,
    /// The outputs of the layers but the last, `[channels][rows][columns]`: tensor `t`
    /// (the output of layer `t - 1`) is `activations.buffers[activations.of[t]]`, which
    /// it shares with the tensors whose lifetimes do not overlap its own.
    activations: Shared<f32>,
    /// Each thread's scratch rows (part `k` of a layer's rows uses the `k`-th).
    scratch: PerPart<ScratchBuffers>,
    /// The integer path's plans and tensors, when it runs the model.
    int8: Option<Int8State>,
}

/// What the integer path keeps: every layer's integer plan, the input's codes, and
/// every tensor but the output as codes, `[group][rows][columns]` (tensor `t`, as
/// numbered in [`Layer::inputs`], is `codes.buffers[codes.of[t]]`).
struct Int8State {
    layers: Vec<IntLayer>,
    input: InputCodes,
    codes: Shared<u32>,
}

/// Buffers that tensors share: a tensor is written into a buffer whose last tensor no
/// layer reads any more, so a chain of layers needs two buffers, not one per layer
/// (the base model at 960x576: 11.1 MB of activations instead of 22.3 MB).
struct Shared<T> {
    /// The buffers, each as long as the longest tensor it holds.
    buffers: Vec<Vec<T>>,
    /// The buffer of tensor `t` (numbered as [`Layer::inputs`]; `usize::MAX` for a
    /// tensor kept in none).
    of: Vec<usize>,
}

impl<T: crate::error::Zeroable> Shared<T> {
    /// Buffers for the tensors of `network` whose lengths `lengths` gives (`None`: not
    /// kept), tensor `t` written by layer `t - 1` (tensor 0 before the first layer)
    /// and read by the layers whose inputs or `Add` name it.
    fn new(network: &Network, lengths: &[Option<usize>]) -> Result<Self> {
        let mut last_read = vec![0usize; network.layers.len() + 1];
        for (index, layer) in network.layers.iter().enumerate() {
            let adds = layer.post.iter().filter_map(|op| match op {
                PostOp::Add(t) => Some(*t),
                _ => None,
            });
            for t in layer.inputs.iter().copied().chain(adds) {
                last_read[t] = last_read[t].max(index);
            }
        }
        // (length, tensor it holds last) of each buffer.
        let mut planned: Vec<(usize, usize)> = Vec::new();
        let mut of = vec![usize::MAX; lengths.len()];
        for (t, length) in lengths.iter().enumerate() {
            let Some(length) = *length else { continue };
            // Free: its last tensor is read by no layer from t's writer (layer t - 1) on.
            let free = |(_, (_, held)): &(usize, &(usize, usize))| last_read[*held] + 1 < t;
            let fitting = planned
                .iter()
                .enumerate()
                .filter(free)
                .filter(|(_, (len, _))| *len >= length)
                .min_by_key(|(_, (len, _))| *len);
            let chosen = match fitting {
                Some((b, _)) => b,
                // None fits: grow the longest free one, or add one.
                None => match planned
                    .iter()
                    .enumerate()
                    .filter(free)
                    .max_by_key(|(_, (len, _))| *len)
                {
                    Some((b, _)) => b,
                    None => {
                        planned.push((0, t));
                        planned.len() - 1
                    }
                },
            };
            planned[chosen] = (planned[chosen].0.max(length), t);
            of[t] = chosen;
        }
        let buffers = planned
            .iter()
            .map(|&(length, _)| try_alloc(length, "autoencoder activations"))
            .collect::<Result<_>>()?;
        Ok(Self { buffers, of })
    }

    /// No buffers (the path that keeps no tensors of this kind).
    fn none() -> Self {
        Self {
            buffers: Vec::new(),
            of: Vec::new(),
        }
    }

    /// Takes tensor `t`'s buffer out to be written (no allocation: an empty vector is
    /// left in its place); [`Shared::put_back`] returns it.
    fn take(&mut self, t: usize) -> Vec<T> {
        core::mem::take(&mut self.buffers[self.of[t]])
    }

    /// Returns the buffer [`Shared::take`] took for tensor `t`.
    fn put_back(&mut self, t: usize, buffer: Vec<T>) {
        self.buffers[self.of[t]] = buffer;
    }

    /// Tensor `t`, to be read.
    fn tensor(&self, t: usize) -> &[T] {
        &self.buffers[self.of[t]]
    }

    /// Tensor `t`, to be written while no other is read.
    fn tensor_mut(&mut self, t: usize) -> &mut [T] {
        &mut self.buffers[self.of[t]]
    }

    /// Bytes held.
    fn bytes(&self) -> usize {
        self.buffers.iter().map(Vec::len).sum::<usize>() * core::mem::size_of::<T>()
    }
}

/// Read access to the tensors of one run: the network's input and the stored outputs
/// of the layers before the one being computed.
struct Source<'a> {
    input: &'a Input<'a>,
    /// The network's rounding of its input (quantised models).
    quantize_input: Option<Quantization>,
    /// The stored outputs of layers (tensors 1 and on, [`Shared::tensor`]).
    stored: &'a Shared<f32>,
}

impl Source<'_> {
    /// Writes input row `iy` of the layer's input channel `ic` (`dst.len()` columns)
    /// into `dst`: from the input tensor it falls in, through the layer's rounding.
    #[inline(always)]
    fn row(&self, layer: &Layer, plan: &LayerPlan, ic: usize, iy: usize, dst: &mut [f32]) {
        let (tensor, channel) = Self::part(plan, ic);
        self.tensor_row(tensor, channel, iy, layer.in_size.0, dst);
        if let Some(q) = layer.quantize_read {
            dst.iter_mut().for_each(|v| *v = q.apply(*v));
        }
    }

    /// The tensor channel `ic` of the layer's input comes from, and its channel there.
    #[inline(always)]
    fn part(plan: &LayerPlan, ic: usize) -> (usize, usize) {
        let (mut tensor, mut channel) = (0, ic);
        for &(t, channels) in &plan.parts {
            tensor = t;
            if channel < channels {
                break;
            }
            channel -= channels;
        }
        (tensor, channel)
    }

    /// For a stride-2 convolution: input row `iy` of channel `ic` (`at`), padded by `pl`
    /// zeros on the left and by zeros to the end, split into its even columns (the first
    /// `phase_len` values of `prepared`) and odd ones (the next) in one pass, through the layer's rounding: the values the
    /// general path (pad, then [`split_phases`]) writes. Reads a stored tensor or a
    /// frame; `false`, writing nothing, for a float input tensor (the general path's).
    #[inline(always)]
    fn split_row(
        &self,
        layer: &Layer,
        plan: &LayerPlan,
        at: (usize, usize),
        pl: usize,
        prepared: &mut [f32],
        phase_len: usize,
    ) -> bool {
        let (ic, iy) = at;
        let (t, c) = Self::part(plan, ic);
        if t == 0 && matches!(self.input, Input::Tensor(_)) {
            return false;
        }
        let (rows, width) = (layer.in_size.0, layer.in_size.1);
        let at = (c * rows + iy) * width;
        let (first, second) = if t > 0 {
            let src = &self.stored.tensor(t)[at..][..width];
            split_padded(src, pl, prepared, phase_len, 0.0, |v| v)
        } else if let Input::Frames(frames) = self.input {
            let src = &frames[c][iy * width..][..width];
            let (first, second) = split_padded(src, pl, prepared, phase_len, 0.0, unit);
            if let Some(q) = self.quantize_input {
                first.iter_mut().for_each(|v| *v = q.apply(*v));
                second.iter_mut().for_each(|v| *v = q.apply(*v));
            }
            (first, second)
        } else {
            return false;
        };
        if let Some(q) = layer.quantize_read {
            first.iter_mut().for_each(|v| *v = q.apply(*v));
            second.iter_mut().for_each(|v| *v = q.apply(*v));
        }
        true
    }

    /// Writes row `iy` of channel `c` of tensor `t` (`rows` rows of `dst.len()`
    /// columns) into `dst`.
    #[inline(always)]
    fn tensor_row(&self, t: usize, c: usize, iy: usize, rows: usize, dst: &mut [f32]) {
        let width = dst.len();
        let at = (c * rows + iy) * width;
        if t > 0 {
            dst.copy_from_slice(&self.stored.tensor(t)[at..][..width]);
            return;
        }
        match self.input {
            Input::Tensor(values) => dst.copy_from_slice(&values[at..][..width]),
            Input::Frames(frames) => unit_row(&frames[c][iy * width..][..width], dst),
        }
        if let Some(q) = self.quantize_input {
            dst.iter_mut().for_each(|v| *v = q.apply(*v));
        }
    }
}

/// Where a layer's output rows go: raw pointers, because several threads write
/// disjoint rows of the same buffer.
#[derive(Clone, Copy)]
enum Dest {
    /// An activation map or the caller's output tensor, `[channels][rows][columns]`.
    Tensor(*mut f32),
    /// The integer path's codes, `[group][rows][columns]`.
    Codes(*mut u32),
    /// The error map `rows x columns` against the 8-bit `target`, `channels` planes
    /// of the same size.
    Error {
        target: *const u8,
        error: *mut f32,
        /// `log2(SCALE_FLOOR + scale)` per pixel, or null.
        log_scale: *mut f32,
        scaled: bool,
        channels: usize,
    },
}

/// One layer's work, shared by the threads that compute its rows.
struct LayerJob<'a> {
    layer: &'a Layer,
    plan: &'a LayerPlan,
    source: Source<'a>,
    dest: Dest,
    /// On the integer path: the layer's integer plan and its input codes.
    int8: Option<(&'a IntLayer, &'a [u32])>,
}

// SAFETY: the threads only read the job; through `dest` each writes the rows of its own
// part, which no other thread reads or writes while the layer runs.
unsafe impl Sync for LayerJob<'_> {}

/// One thread's scratch rows, reserved at create.
struct ScratchBuffers {
    /// The prepared input rows of one output row, `[ic][ky][prepared_len]`.
    prepared: Vec<f32>,
    /// The kernel's sums for one output row, `[oc][phase][stage_columns]`.
    stage: Vec<f32>,
    /// The taps of one output row (and phase).
    taps: Vec<Tap>,
    /// The input row each prepared row (`[unit][slot]`) holds, see [`compute_row`].
    held: Vec<usize>,
    /// One input row.
    row: Vec<f32>,
    /// The last layer's output rows (all channels of one row), for the error map.
    last_rows: Vec<f32>,
    /// The integer path's rows (empty on the f32 path).
    codes: CodeScratch,
}

/// The integer path's scratch rows: as [`ScratchBuffers`]' in codes and sums.
struct CodeScratch {
    /// Prepared input rows, `[group][ky][prepared_len]`.
    prepared: Vec<u32>,
    /// One padded input row.
    padded: Vec<u32>,
    /// The exact sums of one output row, `[oc][phase][stage_columns]`.
    stage: Vec<i32>,
    /// One channel's sums with the phases joined.
    joined: Vec<i32>,
    /// The codes of one channel group's row, phase after phase (transposed layers).
    phase_words: Vec<u32>,
}

/// The sizes of [`ScratchBuffers`] for a network.
#[derive(Clone, Copy)]
struct ScratchSizes {
    prepared: usize,
    stage: usize,
    taps: usize,
    /// Prepared rows: input units (channels) x kernel rows.
    prepared_rows: usize,
    row: usize,
    last_rows: usize,
    /// Whether the integer path runs (its scratch is reserved).
    int8: bool,
}

impl ScratchBuffers {
    fn new(sizes: ScratchSizes) -> Result<Self> {
        Ok(Self {
            prepared: try_alloc(sizes.prepared, "autoencoder rows")?,
            stage: try_alloc(sizes.stage, "autoencoder rows")?,
            taps: try_alloc(sizes.taps, "autoencoder rows")?,
            held: try_alloc(sizes.prepared_rows, "autoencoder rows")?,
            row: try_alloc(sizes.row, "autoencoder rows")?,
            last_rows: try_alloc(sizes.last_rows, "autoencoder rows")?,
            codes: {
                let n = |len: usize| if sizes.int8 { len } else { 0 };
                CodeScratch {
                    prepared: try_alloc(n(sizes.prepared), "autoencoder rows")?,
                    padded: try_alloc(n(sizes.row), "autoencoder rows")?,
                    stage: try_alloc(n(sizes.stage), "autoencoder rows")?,
                    joined: try_alloc(n(sizes.row), "autoencoder rows")?,
                    phase_words: try_alloc(n(sizes.row), "autoencoder rows")?,
                }
            },
        })
    }
}

/// The reserved scratch, borrowed for one layer.
struct Scratch<'a> {
    prepared: &'a mut [f32],
    stage: &'a mut [f32],
    taps: &'a mut [Tap],
    row: &'a mut [f32],
}

/// Layers with fewer rows than this per thread run on the caller's thread alone (the
/// hand-over costs more than the rows).
const MIN_ROWS_PER_THREAD: usize = 8;

/// The most threads one executor uses.
pub const MAX_THREADS: usize = crate::config::MAX_THREADS as usize;

impl Executor {
    /// Reserves the buffers for the network; it runs on the caller's thread.
    pub fn new(network: Network) -> Result<Self> {
        Self::with_threads(network, 1)
    }

    /// Reserves the buffers for the network, and `threads - 1` helper threads
    /// (1..=[`MAX_THREADS`]) that compute a share of every layer's rows while the
    /// caller's thread computes its own share; between layers and frames they spin a
    /// moment, then sleep on a condition variable, and nothing is allocated per run. The results are
    /// bit-identical whatever the number of threads. A QDQ int8 model runs on the
    /// integer path where it can ([`Arithmetic::Auto`]).
    pub fn with_threads(network: Network, threads: usize) -> Result<Self> {
        Self::build(network, threads, Arithmetic::Auto)
    }

    /// As [`Executor::with_threads`], with the arithmetic for a QDQ int8 model chosen.
    pub fn build(network: Network, threads: usize, arithmetic: Arithmetic) -> Result<Self> {
        let threads = threads.clamp(1, MAX_THREADS);
        let mut executor = Self::for_pool(network, threads, arithmetic)?;
        executor.pool = Pool::new(threads)?;
        Ok(executor)
    }

    /// Reserves the buffers for the network, with scratch for `threads` threads
    /// (1..=[`MAX_THREADS`]), to run on its pipeline's [`Pool`] ([`Executor::run_on`]);
    /// [`Executor::run`] then runs on the caller's thread alone.
    pub(crate) fn for_pool(
        network: Network,
        threads: usize,
        arithmetic: Arithmetic,
    ) -> Result<Self> {
        let mut plans = Vec::new();
        let mut sizes = ScratchSizes {
            prepared: 0,
            stage: 0,
            taps: 0,
            prepared_rows: 0,
            row: 0,
            last_rows: 0,
            int8: false,
        };
        for (index, layer) in network.layers.iter().enumerate() {
            let (_, ow) = layer.out_size;
            if index + 1 == network.layers.len() {
                sizes.last_rows = layer.out_channels * ow;
            }
            let parts = layer
                .inputs
                .iter()
                .map(|&t| (t, network.tensor_channels(t)))
                .collect();
            let plan = LayerPlan::new(layer, parts)?;
            let (kh, kw) = layer.kernel;
            sizes.prepared = sizes
                .prepared
                .max(layer.in_channels * kh * plan.prepared_len);
            sizes.stage = sizes
                .stage
                .max(plan.out_padded * plan.phases * plan.stage_columns);
            sizes.taps = sizes.taps.max(layer.in_channels * kh * kw);
            sizes.prepared_rows = sizes.prepared_rows.max(layer.in_channels * kh);
            // Padded input rows (convolutions), joined output phases (transposed).
            sizes.row = sizes
                .row
                .max(plan.prepared_len)
                .max(plan.phases * plan.stage_columns);
            plans.push(plan);
        }
        let out_padded: Vec<usize> = plans.iter().map(|p| p.out_padded).collect();
        let int8 = match arithmetic {
            Arithmetic::Auto => int8::plans(&network, &out_padded)?,
            Arithmetic::Float => None,
        };
        // On the integer path, tensor `t` (layer `t`'s input) as codes, 4 channels per
        // word; else the float outputs of every layer but the last (tensor 0 is the input).
        let layers = &network.layers;
        let (activations, codes) = match int8 {
            Some(_) => {
                let lengths: Vec<Option<usize>> = layers
                    .iter()
                    .map(|l| Some(l.in_channels.div_ceil(4) * l.in_size.0 * l.in_size.1))
                    .collect();
                (Shared::none(), Shared::new(&network, &lengths)?)
            }
            None => {
                let lengths: Vec<Option<usize>> = (0..layers.len())
                    .map(|t| t.checked_sub(1).map(|k| &layers[k]))
                    .map(|l| l.map(|l| l.out_channels * l.out_size.0 * l.out_size.1))
                    .collect();
                (Shared::new(&network, &lengths)?, Shared::none())
            }
        };
        sizes.int8 = int8.is_some();
        let scratch = PerPart::new(threads.clamp(1, MAX_THREADS), || ScratchBuffers::new(sizes))?;
        Ok(Self {
            activations,
            plans,
            scratch,
            pool: Pool::new(1)?,
            network,
            cpu: CpuLevel::detect(),
            int8: int8.map(|(layers, input)| Int8State {
                layers,
                input,
                codes,
            }),
        })
    }

    /// Bytes of the tensors kept between layers (float activations, or int8 codes on
    /// the integer path), in the buffers they share.
    pub fn tensor_bytes(&self) -> usize {
        self.activations.bytes() + self.int8.as_ref().map_or(0, |state| state.codes.bytes())
    }

    /// Whether the model runs on the integer path.
    pub fn runs_int8(&self) -> bool {
        self.int8.is_some()
    }

    /// The network it runs.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Threads that compute each run, the caller's included.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// Makes [`Executor::run`] use the kernels of `cpu` (by default the highest level
    /// the CPU has).
    pub fn set_cpu_level(&mut self, cpu: CpuLevel) {
        self.cpu = cpu;
    }

    /// The level [`Executor::run`] uses.
    pub fn cpu_level(&self) -> CpuLevel {
        self.cpu
    }

    /// Runs the network once at the level set (by default the highest the CPU has).
    pub fn run(&mut self, input: Input<'_>, output: Output<'_>) {
        self.run_with(self.cpu, input, output)
    }

    /// Runs the network once at the given level (a level the CPU lacks falls back
    /// to the baseline). Every level gives bit-identical results.
    ///
    /// # Panics
    /// If the input or the output is smaller than the network's shapes.
    pub fn run_with(&mut self, cpu: CpuLevel, input: Input<'_>, output: Output<'_>) {
        // The executor's own pool, lent to `run_on` (moving it allocates nothing).
        let mut pool = core::mem::replace(&mut self.pool, Pool::none());
        self.run_on(&mut pool, cpu, input, output);
        self.pool = pool;
    }

    /// As [`Executor::run_with`], every layer's rows shared by the threads of `pool` (as
    /// many as this executor has scratch for).
    ///
    /// # Panics
    /// If the input or the output is smaller than the network's shapes.
    pub(crate) fn run_on(
        &mut self,
        pool: &mut Pool,
        cpu: CpuLevel,
        input: Input<'_>,
        output: Output<'_>,
    ) {
        let cpu = cpu.available();
        let count = self.network.layers.len();
        let last = &self.network.layers[count - 1];
        let (oh, ow) = last.out_size;
        let dest_last = match output {
            Output::Tensor(t) => {
                assert!(
                    t.len() >= last.out_channels * oh * ow,
                    "output tensor too small"
                );
                Dest::Tensor(t.as_mut_ptr())
            }
            Output::Error {
                target,
                error,
                log_scale,
            } => {
                let channels = self.network.info.channels;
                assert!(
                    target.len() >= channels * oh * ow && error.len() >= oh * ow,
                    "error map too small"
                );
                let scaled = self.network.info.predicts_scale;
                let log_scale = match log_scale {
                    Some(map) if scaled => {
                        assert!(map.len() >= oh * ow, "log-scale map too small");
                        map.as_mut_ptr()
                    }
                    _ => core::ptr::null_mut(),
                };
                Dest::Error {
                    target: target.as_ptr(),
                    error: error.as_mut_ptr(),
                    log_scale,
                    scaled,
                    channels,
                }
            }
        };
        if let Some(state) = self.int8.as_mut() {
            let (rows, columns) = self.network.layers[0].in_size;
            int8::pack_input(
                &input,
                &state.input,
                rows * columns,
                state.codes.tensor_mut(0),
            );
        }
        for index in 0..count {
            // The layer's output tensor (`index + 1`), taken out of the buffers it shares
            // while the layer reads the others, on the float or the integer path.
            // (Empty vectors hold nothing: no allocation.)
            let stored = index + 1 < count;
            let (mut floats, mut codes) = (Vec::new(), Vec::new());
            let mut dest = dest_last;
            if stored {
                match self.int8.as_mut() {
                    Some(state) => {
                        codes = state.codes.take(index + 1);
                        dest = Dest::Codes(codes.as_mut_ptr());
                    }
                    None => {
                        floats = self.activations.take(index + 1);
                        dest = Dest::Tensor(floats.as_mut_ptr());
                    }
                }
            }
            let source = Source {
                input: &input,
                quantize_input: self.network.quantize_input,
                stored: &self.activations,
            };
            // On the integer path: the layer's input codes.
            let int8 = self
                .int8
                .as_ref()
                .map(|state| (&state.layers[index], state.codes.tensor(index)));
            let layer = &self.network.layers[index];
            let job = LayerJob {
                layer,
                plan: &self.plans[index],
                source,
                dest,
                int8,
            };
            let rows = layer.out_size.0;
            let parts = pool
                .threads()
                .min(self.scratch.len())
                .min(rows / MIN_ROWS_PER_THREAD)
                .max(1);
            let scratch = &self.scratch;
            pool.run(parts, &|part| {
                // SAFETY: the destinations hold the layer's output (checked above and at
                // create); the parts' row ranges are disjoint and each reaches its own
                // scratch; `cpu` is available.
                unsafe { run_rows(cpu, &job, share(rows, parts, part), scratch.get(part)) };
            });
            if stored {
                match self.int8.as_mut() {
                    Some(state) => state.codes.put_back(index + 1, codes),
                    None => self.activations.put_back(index + 1, floats),
                }
            }
        }
    }
}

/// Computes output rows `rows` of `job` with the widest kernel `cpu` allows.
///
/// # Safety
/// `job.dest` points to buffers of the layer's output size; no other thread writes the
/// same rows; the CPU has `cpu` ([`CpuLevel::available`]).
unsafe fn run_rows(
    cpu: CpuLevel,
    job: &LayerJob<'_>,
    rows: core::ops::Range<usize>,
    buffers: &mut ScratchBuffers,
) {
    if let Some((int, input)) = job.int8 {
        #[cfg(x86_kernels)]
        match cpu {
            // SAFETY (all three): the CPU has the level, by the caller's contract, and
            // VNNI where detected (a cached flag: no allocation).
            CpuLevel::Avx512 if std::arch::is_x86_feature_detected!("avx512vnni") => {
                return unsafe { code_rows_vnni(job, int, input, rows, buffers) }
            }
            CpuLevel::Avx512 | CpuLevel::Avx2 => {
                return unsafe { code_rows_avx2(job, int, input, rows, buffers) }
            }
            CpuLevel::Portable | CpuLevel::Baseline => {}
        }
        #[cfg(neon_kernels)]
        if cpu >= CpuLevel::Baseline {
            // SAFETY (both): the build's baseline has NEON; the dot-product extension
            // where the CPU reports it.
            if crate::cpu::has_dotprod() {
                return unsafe { code_rows_dot(job, int, input, rows, buffers) };
            }
            return unsafe { code_rows_neon(job, int, input, rows, buffers) };
        }
        // SAFETY: the caller's contract.
        return unsafe { code_rows::<int8::Portable>(job, int, input, rows, buffers) };
    }
    #[cfg(x86_kernels)]
    match cpu {
        // SAFETY (both): the CPU has the level, by the caller's contract.
        CpuLevel::Avx512 => return unsafe { rows_avx512(job, rows, buffers) },
        CpuLevel::Avx2 => return unsafe { rows_avx2(job, rows, buffers) },
        CpuLevel::Portable | CpuLevel::Baseline => {}
    }
    let _ = cpu;
    // SAFETY: the caller's contract.
    unsafe { layer_rows::<8>(job, rows, buffers) }
}

#[cfg(x86_kernels)]
#[target_feature(enable = "avx2")]
unsafe fn code_rows_avx2(
    job: &LayerJob<'_>,
    int: &IntLayer,
    input: &[u32],
    rows: core::ops::Range<usize>,
    b: &mut ScratchBuffers,
) {
    // SAFETY: the caller's contract.
    unsafe { code_rows::<int8::Avx2>(job, int, input, rows, b) }
}

#[cfg(x86_kernels)]
#[target_feature(enable = "avx512f,avx512vnni")]
unsafe fn code_rows_vnni(
    job: &LayerJob<'_>,
    int: &IntLayer,
    input: &[u32],
    rows: core::ops::Range<usize>,
    b: &mut ScratchBuffers,
) {
    // SAFETY: the caller's contract.
    unsafe { code_rows::<int8::Vnni>(job, int, input, rows, b) }
}

#[cfg(neon_kernels)]
#[target_feature(enable = "neon")]
unsafe fn code_rows_neon(
    job: &LayerJob<'_>,
    int: &IntLayer,
    input: &[u32],
    rows: core::ops::Range<usize>,
    b: &mut ScratchBuffers,
) {
    // SAFETY: the caller's contract.
    unsafe { code_rows::<int8::Smlal>(job, int, input, rows, b) }
}

#[cfg(neon_kernels)]
#[target_feature(enable = "neon,dotprod")]
unsafe fn code_rows_dot(
    job: &LayerJob<'_>,
    int: &IntLayer,
    input: &[u32],
    rows: core::ops::Range<usize>,
    b: &mut ScratchBuffers,
) {
    // SAFETY: the caller's contract.
    unsafe { code_rows::<int8::Dot>(job, int, input, rows, b) }
}

/// The integer path's rows: from the input codes `input`.
struct CodeRows<'a> {
    codes: &'a [u32],
    size: (usize, usize),
    /// The input's zero code in every byte.
    pad: u32,
}

impl Rows for CodeRows<'_> {
    type Value = u32;
    #[inline(always)]
    fn pad(&self) -> u32 {
        self.pad
    }
    #[inline(always)]
    fn row(&self, group: usize, iy: usize, dst: &mut [u32]) {
        let (rows, width) = self.size;
        dst.copy_from_slice(&self.codes[(group * rows + iy) * width..][..width]);
    }
    #[inline(always)]
    fn split_row(&self, at: (usize, usize), pl: usize, prepared: &mut [u32], len: usize) -> bool {
        let (rows, width) = self.size;
        let src = &self.codes[(at.0 * rows + at.1) * width..][..width];
        split_padded(src, pl, prepared, len, self.pad, |v| v);
        true
    }
}

/// Computes output rows `rows` of `job` on the integer path with kernel family `K`.
///
/// # Safety
/// As [`run_rows`], and the CPU has `K`'s instructions.
#[inline(always)]
unsafe fn code_rows<K: int8::Kernel>(
    job: &LayerJob<'_>,
    int: &IntLayer,
    input: &[u32],
    rows: core::ops::Range<usize>,
    buffers: &mut ScratchBuffers,
) {
    let LayerJob {
        layer, plan, dest, ..
    } = job;
    let (oh, ow) = layer.out_size;
    let source = CodeRows {
        codes: input,
        size: layer.in_size,
        pad: (int.input_zero as u32) * 0x0101_0101,
    };
    let geometry = (plan.stage_columns, plan.phases, plan.block);
    let CodeScratch {
        prepared,
        padded,
        stage,
        joined,
        phase_words,
    } = &mut buffers.codes;
    // Inner layers' values before their codes: the f32 path's row (unused here, at
    // least as long as an output row).
    let values = &mut buffers.row[..ow];
    buffers.held.fill(usize::MAX);
    for oy in rows {
        compute_row(
            layer,
            plan,
            int.in_groups,
            &source,
            oy,
            RowScratch {
                prepared,
                padded,
                taps: &mut buffers.taps,
                held: &mut buffers.held,
            },
            &mut CodeSums::<K> {
                int,
                geometry,
                stage,
                kernel: core::marker::PhantomData,
            },
        );
        if let (Dest::Codes(out), Some(requantize)) = (*dest, int.requantize) {
            for group in 0..layer.out_channels.div_ceil(4) {
                // SAFETY: row `oy` of group `group` is inside the next layer's input
                // codes, and only this thread writes it.
                let words =
                    unsafe { core::slice::from_raw_parts_mut(out.add((group * oh + oy) * ow), ow) };
                let sums = (&stage[..], group);
                finish_group(layer, plan, (int, requantize), sums, phase_words, words);
            }
            continue;
        }
        for oc in 0..layer.out_channels {
            let dst = match *dest {
                Dest::Codes(out) => {
                    // SAFETY: row `oy` of group `oc / 4` is inside the next layer's
                    // input codes, and only this thread writes it.
                    let words = unsafe {
                        core::slice::from_raw_parts_mut(out.add((oc / 4 * oh + oy) * ow), ow)
                    };
                    let sums = ordered_row(layer, plan, &stage[..], oc, joined);
                    int8::finish_row(int, oc, sums, values, Some(words));
                    continue;
                }
                // SAFETY: row `oy` of channel `oc` is inside the destination, and only
                // this thread writes it.
                Dest::Tensor(out) => unsafe {
                    core::slice::from_raw_parts_mut(out.add((oc * oh + oy) * ow), ow)
                },
                Dest::Error { .. } => &mut buffers.last_rows[oc * ow..][..ow],
            };
            if let Some(table) = &int.values_of_steps {
                // Each sum's step, then the step's value from the table (the phases
                // joined on the way).
                let (columns, phases) = (plan.stage_columns, plan.phases);
                let indices = &mut phase_words[..phases * columns];
                let sums = &stage[oc * phases * columns..][..phases * columns];
                int8::step_indices(int, oc, sums, indices);
                look_up(table, indices, (columns, phases), layer.pads[1], dst);
            } else {
                let sums = ordered_row(layer, plan, &stage[..], oc, joined);
                int8::finish_row(int, oc, sums, dst, None);
            }
        }
        if let Dest::Error { .. } = *dest {
            // SAFETY: as `write_error_row` asks (checked by `run_with`).
            unsafe { write_error_row(*dest, &buffers.last_rows, (oy, oh, ow)) }
        }
    }
}

/// Sums of channel `oc` of one output row in output column order: the stage's row, or
/// (transposed convolutions) its phases joined into `joined` and cropped.
#[inline(always)]
fn ordered_row<'a, T: Copy>(
    layer: &Layer,
    plan: &LayerPlan,
    stage: &'a [T],
    oc: usize,
    joined: &'a mut [T],
) -> &'a [T] {
    let (columns, ow) = (plan.stage_columns, layer.out_size.1);
    let sums = &stage[oc * plan.phases * columns..(oc + 1) * plan.phases * columns];
    if plan.phases == 1 {
        return &sums[..ow];
    }
    join_phases(
        sums,
        (columns, plan.phases),
        layer.pads[1],
        &mut joined[..ow],
    );
    &joined[..ow]
}

/// Writes the codes of output channels `4 * group ..` (at most 4, as many as the layer
/// has) of one output row into `words` (one word per column, channel `4 * group + k` in
/// byte `k`) from their sums `stage`: in output column order, or (transposed
/// convolutions) phase after phase into `phase_words`, then joined and cropped as
/// [`ordered_row`] joins sums.
#[inline(always)]
fn finish_group(
    layer: &Layer,
    plan: &LayerPlan,
    (int, requantize): (&IntLayer, int8::Requantize),
    (stage, group): (&[i32], usize),
    phase_words: &mut [u32],
    words: &mut [u32],
) {
    let (columns, phases) = (plan.stage_columns, plan.phases);
    let channels = (4 * group, (layer.out_channels - 4 * group).min(4));
    // Channels past the layer's read its first channel's row (their bytes are zero).
    let rows = |phase: usize| -> [&[i32]; 4] {
        core::array::from_fn(|k| {
            let oc = channels.0 + k.min(channels.1 - 1);
            &stage[(oc * phases + phase) * columns..][..columns]
        })
    };
    if phases == 1 {
        int8::finish_group(int, requantize, channels, rows(0), words);
        return;
    }
    // The phase columns the cropped row reads.
    let needed = (words.len() + layer.pads[1]).div_ceil(phases);
    let phase_words = &mut phase_words[..phases * columns];
    for (phase, dst) in phase_words.chunks_exact_mut(columns).enumerate() {
        int8::finish_group(int, requantize, channels, rows(phase), &mut dst[..needed]);
    }
    join_phases(phase_words, (columns, phases), layer.pads[1], words);
}

/// `dst[ox]` = `table[indices[ox]]`, or (transposed convolutions) the same of the
/// phases' indices joined and cropped as [`join_phases`] joins them: one scalar load
/// per value (a function of its own, built without the vector extensions: inlined into
/// the AVX2 code, the loads became gathers, slower on Zen 3; `docs/decisions.md`).
#[inline(never)]
fn look_up(
    table: &[f32; int8::STEPS],
    indices: &[u32],
    (columns, phases): (usize, usize),
    crop: usize,
    dst: &mut [f32],
) {
    let value = |index: u32| table[index as usize % int8::STEPS];
    if phases == 1 {
        for (d, &index) in dst.iter_mut().zip(indices) {
            *d = value(index);
        }
        return;
    }
    join_phases_with(indices, (columns, phases), crop, dst, value);
}

/// `dst[ox]` = column `ox + crop` of the row whose column `e` is column `e / sx` of
/// phase `e % sx` (`phases` holds the `sx` phases of `columns` values each, one after
/// the other).
#[inline(always)]
fn join_phases<T: Copy>(phases: &[T], geometry: (usize, usize), crop: usize, dst: &mut [T]) {
    join_phases_with(phases, geometry, crop, dst, |v| v)
}

/// [`join_phases`] with `f` applied to every value.
#[inline(always)]
fn join_phases_with<S: Copy, T: Copy>(
    phases: &[S],
    (columns, sx): (usize, usize),
    crop: usize,
    dst: &mut [T],
    f: impl Fn(S) -> T,
) {
    if sx == 2 {
        let (even, odd) = phases[..2 * columns].split_at(columns);
        // The phases of output columns 0, 2, 4, ... and of 1, 3, 5, ...
        let (first, second) = if crop.is_multiple_of(2) {
            (&even[crop / 2..], &odd[crop / 2..])
        } else {
            (&odd[crop / 2..], &even[crop / 2 + 1..])
        };
        interleave(first, second, dst, &f);
        if dst.len() % 2 == 1 {
            let last = dst.len() - 1;
            dst[last] = f(first[last / 2]);
        }
        return;
    }
    for (ox, d) in dst.iter_mut().enumerate() {
        let e = ox + crop;
        *d = f(phases[(e % sx) * columns + e / sx]);
    }
}

#[cfg(x86_kernels)]
#[target_feature(enable = "avx2")]
unsafe fn rows_avx2(job: &LayerJob<'_>, rows: core::ops::Range<usize>, b: &mut ScratchBuffers) {
    // SAFETY: the caller's contract (8 lanes; no FMA, so the baseline's values).
    unsafe { layer_rows::<16>(job, rows, b) }
}

#[cfg(x86_kernels)]
#[target_feature(enable = "avx512f")]
unsafe fn rows_avx512(job: &LayerJob<'_>, rows: core::ops::Range<usize>, b: &mut ScratchBuffers) {
    // SAFETY: the caller's contract (AVX-512F; no FMA, as above).
    unsafe { layer_rows::<{ avx512::COLUMNS }>(job, rows, b) }
}

/// Computes output rows `rows` of `job` with a kernel `W` columns wide.
///
/// # Safety
/// As [`run_rows`].
#[inline(always)]
unsafe fn layer_rows<const W: usize>(
    job: &LayerJob<'_>,
    rows: core::ops::Range<usize>,
    buffers: &mut ScratchBuffers,
) {
    let LayerJob {
        layer,
        plan,
        source,
        dest,
        ..
    } = job;
    let (oh, ow) = layer.out_size;
    let mut scratch = Scratch {
        prepared: &mut buffers.prepared,
        stage: &mut buffers.stage,
        taps: &mut buffers.taps,
        row: &mut buffers.row,
    };
    buffers.held.fill(usize::MAX);
    for oy in rows {
        let rows = FloatRows {
            layer,
            plan,
            source,
        };
        compute_row(
            layer,
            plan,
            layer.in_channels,
            &rows,
            oy,
            RowScratch {
                prepared: scratch.prepared,
                padded: scratch.row,
                taps: scratch.taps,
                held: &mut buffers.held,
            },
            &mut FloatSums::<W> {
                plan,
                stage: scratch.stage,
            },
        );
        match *dest {
            Dest::Tensor(out) => {
                for oc in 0..layer.out_channels {
                    // SAFETY: row `oy` of channel `oc` is inside the destination, and
                    // only this thread writes it.
                    let dst = unsafe {
                        core::slice::from_raw_parts_mut(out.add((oc * oh + oy) * ow), ow)
                    };
                    finish_row(job, &mut scratch, (oc, oy), dst);
                }
            }
            Dest::Error { .. } => {
                for oc in 0..layer.out_channels {
                    let dst = &mut buffers.last_rows[oc * ow..][..ow];
                    finish_row(job, &mut scratch, (oc, oy), dst);
                }
                // SAFETY: as `write_error_row` asks (checked by `run_with`).
                unsafe { write_error_row(*dest, &buffers.last_rows, (oy, oh, ow)) }
            }
            Dest::Codes(_) => unreachable!("the f32 path writes no codes"),
        }
    }
}

/// Writes row `oy` of the error map of `dest` (a [`Dest::Error`]) from the last
/// layer's output rows `last_rows` (`[channel][ow]`: the predictions, then their
/// scales).
///
/// # Safety
/// The error map and target of `dest` hold `oh x ow` pixels (C planes of the target),
/// and no other thread writes row `oy`.
#[inline(always)]
unsafe fn write_error_row(dest: Dest, last_rows: &[f32], (oy, oh, ow): (usize, usize, usize)) {
    let Dest::Error {
        target,
        error,
        log_scale,
        scaled,
        channels,
    } = dest
    else {
        return;
    };
    // SAFETY: row `oy` of the error map is inside it, and only this thread writes it.
    let dst = unsafe { core::slice::from_raw_parts_mut(error.add(oy * ow), ow) };
    // The channels' rows, then their scales' rows.
    let (predictions, scales) = last_rows.split_at(channels * ow);
    for c in 0..channels {
        // SAFETY: row `oy` of plane `c` is inside the target; it is only read.
        let truth = unsafe { core::slice::from_raw_parts(target.add((c * oh + oy) * ow), ow) };
        let prediction = &predictions[c * ow..][..ow];
        let scale = scaled.then(|| &scales[c * ow..][..ow]);
        error_row(c, truth, prediction, scale, dst);
    }
    mean_of_channels(channels, dst);
    if !log_scale.is_null() {
        // SAFETY: row `oy` of the log-scale map is inside it (checked by `run_with`), and
        // only this thread writes it.
        let logs = unsafe { core::slice::from_raw_parts_mut(log_scale.add(oy * ow), ow) };
        for c in 0..channels {
            log_scale_row(c, &scales[c * ow..][..ow], logs);
        }
        mean_of_channels(channels, logs);
    }
}

/// What [`compute_row`] reads: rows of one unit of a layer's input (a channel of
/// floats, or the codes of 4 channels in one `u32` on the int8 path), and the value
/// padding stands for.
trait Rows {
    /// One unit's value at one pixel.
    type Value: Copy;
    /// The value of a padded pixel (0.0, or the code of 0.0).
    fn pad(&self) -> Self::Value;
    /// Writes input row `iy` of unit `unit` (`dst.len()` columns) into `dst`.
    fn row(&self, unit: usize, iy: usize, dst: &mut [Self::Value]);
    /// For a stride-2 convolution: input row `at.1` of unit `at.0`, padded by `pl`
    /// pixels on the left and to the end, split into its even columns (the first
    /// `phase_len` values of `prepared`) and odd ones (the next) in one pass; `false`,
    /// writing nothing, where only the general path (pad, then split) can.
    fn split_row(
        &self,
        at: (usize, usize),
        pl: usize,
        prepared: &mut [Self::Value],
        phase_len: usize,
    ) -> bool;
}

/// The f32 path's rows: from the tensors of [`Source`], through the layer's roundings.
struct FloatRows<'a> {
    layer: &'a Layer,
    plan: &'a LayerPlan,
    source: &'a Source<'a>,
}

impl Rows for FloatRows<'_> {
    type Value = f32;
    #[inline(always)]
    fn pad(&self) -> f32 {
        0.0
    }
    #[inline(always)]
    fn row(&self, unit: usize, iy: usize, dst: &mut [f32]) {
        self.source.row(self.layer, self.plan, unit, iy, dst)
    }
    #[inline(always)]
    fn split_row(&self, at: (usize, usize), pl: usize, prepared: &mut [f32], len: usize) -> bool {
        self.source
            .split_row(self.layer, self.plan, at, pl, prepared, len)
    }
}

/// What [`compute_row`] hands each list of taps to: the kernel that sums them into the
/// stage. A trait with inlined methods, not a closure: a closure is compiled with the
/// target features of the function it is written in, so a kernel called from one
/// written in a generic row loop would miss the AVX2 of the function that runs the loop
/// (it did: SSE code with spilled sums, at half the speed).
trait Sums<T> {
    /// Adds the products of `taps` over `prepared` into output phase `phase`.
    fn accumulate(&mut self, prepared: &[T], taps: &[Tap], phase: usize);
}

/// The f32 path's sums: [`accumulate`] with a kernel `W` columns wide.
struct FloatSums<'a, const W: usize> {
    plan: &'a LayerPlan,
    stage: &'a mut [f32],
}

impl<const W: usize> Sums<f32> for FloatSums<'_, W> {
    #[inline(always)]
    fn accumulate(&mut self, prepared: &[f32], taps: &[Tap], phase: usize) {
        accumulate::<W>(self.plan, prepared, taps, phase, self.stage)
    }
}

/// The integer path's sums: [`int8::accumulate`] with kernel `K`.
struct CodeSums<'a, K> {
    int: &'a IntLayer,
    /// Stage columns, phases and channels per kernel call, as the f32 plan has them.
    geometry: (usize, usize, usize),
    stage: &'a mut [i32],
    kernel: core::marker::PhantomData<K>,
}

impl<K: int8::Kernel> Sums<u32> for CodeSums<'_, K> {
    #[inline(always)]
    fn accumulate(&mut self, prepared: &[u32], taps: &[Tap], phase: usize) {
        int8::accumulate::<K>(self.int, self.geometry, prepared, taps, phase, self.stage)
    }
}

/// The scratch [`compute_row`] prepares rows and taps in.
struct RowScratch<'a, T> {
    /// The prepared input rows, `[unit][slot][prepared_len]`.
    prepared: &'a mut [T],
    /// One padded input row.
    padded: &'a mut [T],
    /// The taps of one output row (and phase).
    taps: &'a mut [Tap],
    /// The input row each prepared row holds.
    held: &'a mut [usize],
}

/// Computes the sums of output row `oy` of every output channel: prepares the input
/// rows the row needs (`units` units of the input: channels, or channel groups), lists
/// the taps, and hands each list (one per output phase) to `sums` with the
/// phase's index.
///
/// Input row `iy` of a unit is prepared into slot `iy % kh` of the unit's `kh` prepared
/// rows (the rows one output row reads are at most `kh` consecutive ones, so they never
/// share a slot); `held[unit * kh + slot]` says which input row a slot holds, so that
/// the next output row of the same layer prepares only the rows it does not share with
/// this one (the caller fills `held` with `usize::MAX` before a layer's first row).
#[inline(always)]
fn compute_row<R: Rows>(
    layer: &Layer,
    plan: &LayerPlan,
    units: usize,
    rows: &R,
    oy: usize,
    scratch: RowScratch<'_, R::Value>,
    sums: &mut impl Sums<R::Value>,
) {
    let RowScratch {
        prepared: prepared_rows,
        padded: padded_row,
        taps: tap_list,
        held,
    } = scratch;
    let (ih, iw) = layer.in_size;
    let (sy, sx) = layer.stride;
    let (kh, kw) = layer.kernel;
    let pt = layer.pads[0];
    let len = plan.prepared_len;
    let pad = rows.pad();
    match layer.kind {
        LayerKind::Conv => {
            let pl = layer.pads[1];
            let phase_len = plan.prepared_phase;
            let mut count = 0;
            for ky in 0..kh {
                let Some(iy) = (oy * sy + ky).checked_sub(pt).filter(|&iy| iy < ih) else {
                    continue;
                };
                for unit in 0..units {
                    let slot = unit * kh + iy % kh;
                    let base = slot * len;
                    let prepared = &mut prepared_rows[base..base + len];
                    if held[slot] == iy {
                        // Prepared for the output row before.
                    } else if sx == 1 {
                        prepared[..pl].fill(pad);
                        prepared[pl + iw..].fill(pad);
                        rows.row(unit, iy, &mut prepared[pl..pl + iw]);
                    } else if sx != 2 || !rows.split_row((unit, iy), pl, prepared, phase_len) {
                        // The padded row, then its phases: phase p holds the padded
                        // columns e = p, p + sx, ...
                        let padded = &mut padded_row[..sx * phase_len];
                        padded[..pl].fill(pad);
                        padded[pl + iw..].fill(pad);
                        rows.row(unit, iy, &mut padded[pl..pl + iw]);
                        if sx == 2 {
                            let (even, odd) = prepared.split_at_mut(phase_len);
                            split_phases(padded, even, &mut odd[..phase_len], |v| v);
                        } else {
                            for (j, group) in padded.chunks_exact(sx).enumerate() {
                                for (phase, &v) in group.iter().enumerate() {
                                    prepared[phase * phase_len + j] = v;
                                }
                            }
                        }
                    }
                    held[slot] = iy;
                    for kx in 0..kw {
                        tap_list[count] = Tap {
                            offset: base + (kx % sx) * phase_len + kx / sx,
                            weights: (unit * kh + ky) * kw + kx,
                        };
                        count += 1;
                    }
                }
            }
            sums.accumulate(prepared_rows, &tap_list[..count], 0);
        }
        LayerKind::ConvTranspose => {
            let shift = plan.prepared_phase;
            let ext_oy = oy + pt;
            let input_row = |ky: usize| {
                ext_oy
                    .checked_sub(ky)
                    .filter(|s| s % sy == 0 && s / sy < ih)
                    .map(|s| s / sy)
            };
            for ky in 0..kh {
                let Some(iy) = input_row(ky) else { continue };
                for unit in 0..units {
                    let slot = unit * kh + iy % kh;
                    if held[slot] == iy {
                        continue;
                    }
                    let prepared = &mut prepared_rows[slot * len..(slot + 1) * len];
                    prepared[..shift].fill(pad);
                    prepared[shift + iw..].fill(pad);
                    rows.row(unit, iy, &mut prepared[shift..shift + iw]);
                    held[slot] = iy;
                }
            }
            for phase in 0..sx {
                let mut count = 0;
                for ky in 0..kh {
                    let Some(iy) = input_row(ky) else { continue };
                    for unit in 0..units {
                        let base = (unit * kh + iy % kh) * len;
                        for kx in (phase..kw).step_by(sx) {
                            tap_list[count] = Tap {
                                offset: base + shift - (kx - phase) / sx,
                                weights: (unit * kh + ky) * kw + kx,
                            };
                            count += 1;
                        }
                    }
                }
                sums.accumulate(prepared_rows, &tap_list[..count], phase);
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
    match plan.block {
        BLOCK => accumulate_block::<BLOCK, W, 1>(plan, prepared, taps, phase, stage),
        2 => accumulate_block::<2, W, 2>(plan, prepared, taps, phase, stage),
        _ => accumulate_block::<1, W, 4>(plan, prepared, taps, phase, stage),
    }
}

/// [`accumulate`] for blocks of `B` output channels: `N` runs of `W` columns per kernel
/// call (`B * N` = [`BLOCK`], the same number of sums in registers for every block),
/// then single runs for the columns left.
#[inline(always)]
fn accumulate_block<const B: usize, const W: usize, const N: usize>(
    plan: &LayerPlan,
    prepared: &[f32],
    taps: &[Tap],
    phase: usize,
    stage: &mut [f32],
) {
    let columns = plan.stage_columns;
    let stride = plan.phases * columns;
    for oc0 in (0..plan.out_padded).step_by(B) {
        let first = oc0 * stride + phase * columns;
        let mut q0 = 0;
        while q0 < columns {
            let wide = q0 + N * W <= columns;
            let span = if wide { N * W } else { W };
            #[cfg(x86_kernels)]
            if W == avx512::COLUMNS {
                // The AVX-512 kernel keeps B x 2N 16-lane sums (B * N = BLOCK).
                assert!(first + q0 + (B - 1) * stride + span <= stage.len());
                let at = &mut stage[first + q0..];
                // SAFETY: reads checked by `accumulate`, writes just now; W = 32 is only
                // run by `rows_avx512`, on a CPU with AVX-512F.
                unsafe {
                    if wide {
                        avx512::kernel::<B, N>(prepared, taps, plan, oc0, q0, at, stride)
                    } else {
                        avx512::kernel::<B, 1>(prepared, taps, plan, oc0, q0, at, stride)
                    }
                };
                q0 += span;
                continue;
            }
            if wide {
                // SAFETY: checked by `accumulate` (q0 + N * W <= columns, oc0 + B <=
                // out_padded).
                let sums = unsafe { kernel::<B, W, N>(prepared, taps, plan, oc0, q0) };
                store(&sums, stage, first + q0, stride);
            } else {
                // SAFETY: as above, one run.
                let sums = unsafe { kernel::<B, W, 1>(prepared, taps, plan, oc0, q0) };
                store(&sums, stage, first + q0, stride);
            }
            q0 += span;
        }
    }
}

/// Writes channel `b`'s runs of `sums` to `stage[start + b * stride..]`, one after the
/// other.
#[inline(always)]
fn store<const B: usize, const W: usize, const N: usize>(
    sums: &[[[f32; W]; N]; B],
    stage: &mut [f32],
    start: usize,
    stride: usize,
) {
    for (b, runs) in sums.iter().enumerate() {
        let dst = &mut stage[start + b * stride..][..N * W];
        for (d, run) in dst.chunks_exact_mut(W).zip(runs) {
            d.copy_from_slice(run);
        }
    }
}

/// The sums of `B` output channels from `oc0` over `N` runs of `W` columns from `q0`,
/// kept in registers while the taps are walked once.
///
/// # Safety
/// For every tap, `tap.offset + q0 + N * W <= prepared.len()` and
/// `tap.weights * plan.out_padded + oc0 + B <= plan.packed.len()`.
#[inline(always)]
unsafe fn kernel<const B: usize, const W: usize, const N: usize>(
    prepared: &[f32],
    taps: &[Tap],
    plan: &LayerPlan,
    oc0: usize,
    q0: usize,
) -> [[[f32; W]; N]; B] {
    let mut sums = [[[0.0f32; W]; N]; B];
    for tap in taps {
        // SAFETY: in bounds by the caller's contract; arrays of f32 need no alignment
        // beyond f32's.
        let (src, weights) = unsafe {
            (
                &*(prepared.as_ptr().add(tap.offset + q0) as *const [[f32; W]; N]),
                &*(plan
                    .packed
                    .as_ptr()
                    .add(tap.weights * plan.out_padded + oc0)
                    as *const [f32; B]),
            )
        };
        for (runs, &w) in sums.iter_mut().zip(weights) {
            for (sum, run) in runs.iter_mut().zip(src) {
                for (s, &x) in sum.iter_mut().zip(run) {
                    *s += w * x;
                }
            }
        }
    }
    sums
}

/// The kernel for AVX-512: `B` channels times `N` runs of 32 columns in `2 * B * N`
/// 16-lane registers (the compiler keeps `[f32; 32]` arrays in 8-lane halves, which
/// spill).
#[cfg(x86_kernels)]
mod avx512 {
    use super::{LayerPlan, Tap};
    use std::arch::x86_64::*;

    /// Columns per run.
    pub const COLUMNS: usize = 32;

    /// Writes the sums of channels `oc0..oc0 + B` over columns `q0..q0 + 32 * N` to
    /// `stage[b * stride..][..32 * N]` for channel `oc0 + b`; the same additions in the
    /// same order as the portable kernel, so the same values.
    ///
    /// # Safety
    /// The CPU has AVX-512F; the reads are in bounds as for the portable kernel, and
    /// `(B - 1) * stride + 32 * N <= stage.len()`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub unsafe fn kernel<const B: usize, const N: usize>(
        prepared: &[f32],
        taps: &[Tap],
        plan: &LayerPlan,
        oc0: usize,
        q0: usize,
        stage: &mut [f32],
        stride: usize,
    ) {
        let mut sums = [[[_mm512_setzero_ps(); 2]; N]; B];
        for tap in taps {
            // SAFETY: in bounds by the caller's contract.
            unsafe {
                let src = prepared.as_ptr().add(tap.offset + q0);
                let mut runs = [[_mm512_setzero_ps(); 2]; N];
                for (n, run) in runs.iter_mut().enumerate() {
                    *run = [
                        _mm512_loadu_ps(src.add(32 * n)),
                        _mm512_loadu_ps(src.add(32 * n + 16)),
                    ];
                }
                let weights = plan
                    .packed
                    .as_ptr()
                    .add(tap.weights * plan.out_padded + oc0);
                for (b, channel) in sums.iter_mut().enumerate() {
                    let w = _mm512_set1_ps(*weights.add(b));
                    for (sum, run) in channel.iter_mut().zip(&runs) {
                        sum[0] = _mm512_add_ps(sum[0], _mm512_mul_ps(w, run[0]));
                        sum[1] = _mm512_add_ps(sum[1], _mm512_mul_ps(w, run[1]));
                    }
                }
            }
        }
        for (b, channel) in sums.iter().enumerate() {
            for (n, sum) in channel.iter().enumerate() {
                // SAFETY: in bounds by the caller's contract.
                unsafe {
                    let dst = stage.as_mut_ptr().add(b * stride + 32 * n);
                    _mm512_storeu_ps(dst, sum[0]);
                    _mm512_storeu_ps(dst.add(16), sum[1]);
                }
            }
        }
    }
}

/// Input row `src` padded by `pl` values `pad` on the left and by `pad` to the end,
/// split into its even columns (the first `phase_len` values of `prepared`) and odd
/// ones (the next) in one pass, each value through `f`; returns the parts holding the
/// input's even and odd columns (for roundings after).
#[inline(always)]
fn split_padded<'a, S: Copy, T: Copy>(
    src: &[S],
    pl: usize,
    prepared: &'a mut [T],
    phase_len: usize,
    pad: T,
    f: impl Fn(S) -> T,
) -> (&'a mut [T], &'a mut [T]) {
    let (even, odd) = prepared.split_at_mut(phase_len);
    let odd = &mut odd[..phase_len];
    let width = src.len();
    // Padded column e = pl + i holds input column i: phase e % 2, index e / 2. The
    // input's even columns land in the phase of pl's parity from index pl / 2, its
    // odd ones in the other phase from index (pl + 1) / 2.
    let (evens, odds) = (width.div_ceil(2), width / 2);
    let (first, second, a, b) = if pl.is_multiple_of(2) {
        (even, odd, pl / 2, pl / 2)
    } else {
        (odd, even, pl / 2, pl / 2 + 1)
    };
    first[..a].fill(pad);
    first[a + evens..].fill(pad);
    second[..b].fill(pad);
    second[b + odds..].fill(pad);
    let (first, second) = (&mut first[a..a + evens], &mut second[b..b + odds]);
    split_phases(src, first, second, f);
    (first, second)
}

/// `first[j] = f(src[2j])`, `second[j] = f(src[2j + 1])` (`first` holds
/// `ceil(len / 2)` values, `second` `floor(len / 2)`; indexed loops of known length
/// vectorise into shuffles, iterator chains did not).
#[inline(always)]
fn split_phases<S: Copy, T>(src: &[S], first: &mut [T], second: &mut [T], f: impl Fn(S) -> T) {
    let pairs = second.len().min(src.len() / 2).min(first.len());
    let (head, tail) = src.split_at(2 * pairs);
    for j in 0..pairs {
        first[j] = f(head[2 * j]);
        second[j] = f(head[2 * j + 1]);
    }
    if let (Some(&last), Some(slot)) = (tail.first(), first.get_mut(pairs)) {
        *slot = f(last);
    }
}

/// `pairs[2j] = f(even[j])`, `pairs[2j + 1] = f(odd[j])`.
#[inline(always)]
fn interleave<S: Copy, T>(even: &[S], odd: &[S], pairs: &mut [T], f: impl Fn(S) -> T) {
    let n = even.len().min(odd.len()).min(pairs.len() / 2);
    let (pairs, even, odd) = (&mut pairs[..2 * n], &even[..n], &odd[..n]);
    for j in 0..n {
        pairs[2 * j] = f(even[j]);
        pairs[2 * j + 1] = f(odd[j]);
    }
}

/// Writes output row `dst` of channel `at.0`, row `at.1` from the stage: bias plus
/// sums, in output column order, then the layer's post-operations in order.
#[inline(always)]
fn finish_row(job: &LayerJob<'_>, scratch: &mut Scratch<'_>, at: (usize, usize), dst: &mut [f32]) {
    let LayerJob {
        layer,
        plan,
        source,
        ..
    } = job;
    let (oc, oy) = at;
    let bias = layer.bias[oc];
    let sums = ordered_row(layer, plan, scratch.stage, oc, scratch.row);
    for (d, &s) in dst.iter_mut().zip(sums) {
        *d = bias + s;
    }
    for op in &layer.post {
        if let PostOp::Add(t) = *op {
            let (oh, ow) = layer.out_size;
            let skip = &source.stored.tensor(t)[(oc * oh + oy) * ow..][..ow];
            dst.iter_mut().zip(skip).for_each(|(v, &s)| *v += s);
        } else {
            apply_elementwise(*op, dst);
        }
    }
}

/// Applies an activation or rounding to every value of `row`, one loop per operation
/// so each vectorises (an `Add` needs its tensor: the caller's).
#[inline(always)]
pub(super) fn apply_elementwise(op: PostOp, row: &mut [f32]) {
    match op {
        PostOp::Quantize(q) => row.iter_mut().for_each(|v| *v = q.apply(*v)),
        PostOp::Activate(Activation::Identity) | PostOp::Add(_) => {}
        PostOp::Activate(Activation::Relu) => row.iter_mut().for_each(|v| *v = v.max(0.0)),
        // A factor and an unconditional store: written as "store alpha * v where v < 0",
        // the loop becomes masked stores, which cost AMD's cores a dozen cycles each.
        PostOp::Activate(Activation::LeakyRelu(alpha)) => row
            .iter_mut()
            .for_each(|v| *v *= if *v >= 0.0 { 1.0 } else { alpha }),
        PostOp::Activate(Activation::Sigmoid) => row
            .iter_mut()
            .for_each(|v| *v = Activation::Sigmoid.apply(*v)),
    }
}
