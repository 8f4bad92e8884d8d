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

use super::error_map::{error_row, mean_of_channels, unit, unit_row};
use super::network::{Activation, Layer, LayerKind, Network, PostOp, Quantization};
use super::threads::{Helper, WaitOnDrop, Work};
use crate::cpu::CpuLevel;
use crate::error::{try_alloc, Result};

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
    /// Threads beside the caller's that compute a share of every layer's rows. First,
    /// so that they are stopped and joined before the buffers they write are dropped.
    helpers: Vec<Helper<ScratchBuffers>>,
    network: Network,
    /// What [`Executor::run`] uses.
    cpu: CpuLevel,
    plans: Vec<LayerPlan>,
    /// Output of every layer but the last, `[channels][rows][columns]`.
    activations: Vec<Vec<f32>>,
    /// The calling thread's scratch rows.
    scratch: ScratchBuffers,
}

/// Read access to the tensors of one run: the network's input and the stored outputs
/// of the layers before the one being computed.
struct Source<'a> {
    input: &'a Input<'a>,
    /// The network's rounding of its input (quantised models).
    quantize_input: Option<Quantization>,
    /// Output of layer `k`, `[channels][rows][columns]`, is `stored[k]` (tensor `k + 1`).
    stored: &'a [Vec<f32>],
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
        let (even, odd) = prepared.split_at_mut(phase_len);
        let odd = &mut odd[..phase_len];
        let (rows, width) = (layer.in_size.0, layer.in_size.1);
        // Padded column e = pl + i holds input column i: phase e % 2, index e / 2. The
        // input's even columns land in the phase of pl's parity from index pl / 2, its
        // odd ones in the other phase from index (pl + 1) / 2.
        let (evens, odds) = (width.div_ceil(2), width / 2);
        let (first, second, a, b) = if pl.is_multiple_of(2) {
            (even, odd, pl / 2, pl / 2)
        } else {
            (odd, even, pl / 2, pl / 2 + 1)
        };
        first[..a].fill(0.0);
        first[a + evens..].fill(0.0);
        second[..b].fill(0.0);
        second[b + odds..].fill(0.0);
        let (first, second) = (&mut first[a..a + evens], &mut second[b..b + odds]);
        let at = (c * rows + iy) * width;
        if t > 0 {
            split_phases(&self.stored[t - 1][at..][..width], first, second, |v| v);
        } else if let Input::Frames(frames) = self.input {
            split_phases(&frames[c][iy * width..][..width], first, second, unit);
            if let Some(q) = self.quantize_input {
                first.iter_mut().for_each(|v| *v = q.apply(*v));
                second.iter_mut().for_each(|v| *v = q.apply(*v));
            }
        }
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
            dst.copy_from_slice(&self.stored[t - 1][at..][..width]);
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
    /// The error map `rows x columns` against the 8-bit `target`, `channels` planes
    /// of the same size.
    Error {
        target: *const u8,
        error: *mut f32,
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
}

/// One thread's scratch rows, reserved at create.
struct ScratchBuffers {
    /// The prepared input rows of one output row, `[ic][ky][prepared_len]`.
    prepared: Vec<f32>,
    /// The kernel's sums for one output row, `[oc][phase][stage_columns]`.
    stage: Vec<f32>,
    /// The taps of one output row (and phase).
    taps: Vec<Tap>,
    /// One input row.
    row: Vec<f32>,
    /// The last layer's output rows (all channels of one row), for the error map.
    last_rows: Vec<f32>,
}

/// The sizes of [`ScratchBuffers`] for a network.
#[derive(Clone, Copy)]
struct ScratchSizes {
    prepared: usize,
    stage: usize,
    taps: usize,
    row: usize,
    last_rows: usize,
}

impl ScratchBuffers {
    fn new(sizes: ScratchSizes) -> Result<Self> {
        Ok(Self {
            prepared: try_alloc(sizes.prepared, "autoencoder rows")?,
            stage: try_alloc(sizes.stage, "autoencoder rows")?,
            taps: try_alloc(sizes.taps, "autoencoder rows")?,
            row: try_alloc(sizes.row, "autoencoder rows")?,
            last_rows: try_alloc(sizes.last_rows, "autoencoder rows")?,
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
    /// caller's thread computes its own share; they wait on a condition variable
    /// between layers and frames, and nothing is allocated per run. The results are
    /// bit-identical whatever the number of threads.
    pub fn with_threads(network: Network, threads: usize) -> Result<Self> {
        let mut activations = Vec::new();
        let mut plans = Vec::new();
        let mut sizes = ScratchSizes {
            prepared: 0,
            stage: 0,
            taps: 0,
            row: 0,
            last_rows: 0,
        };
        for (index, layer) in network.layers.iter().enumerate() {
            let (oh, ow) = layer.out_size;
            if index + 1 < network.layers.len() {
                activations.push(try_alloc(
                    layer.out_channels * oh * ow,
                    "autoencoder activations",
                )?);
            } else {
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
            // Padded input rows (convolutions), joined output phases (transposed).
            sizes.row = sizes
                .row
                .max(plan.prepared_len)
                .max(plan.phases * plan.stage_columns);
            plans.push(plan);
        }
        let helpers = (1..threads.clamp(1, MAX_THREADS))
            .map(|_| Helper::spawn(ScratchBuffers::new(sizes)?))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            activations,
            plans,
            scratch: ScratchBuffers::new(sizes)?,
            helpers,
            network,
            cpu: CpuLevel::detect(),
        })
    }

    /// The network it runs.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Threads that compute each run, the caller's included.
    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// Makes [`Executor::run`] use the kernels of `cpu` (by default the highest level
    /// the CPU has).
    pub fn set_cpu_level(&mut self, cpu: CpuLevel) {
        self.cpu = cpu;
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
            Output::Error { target, error } => {
                let channels = self.network.info.channels;
                assert!(
                    target.len() >= channels * oh * ow && error.len() >= oh * ow,
                    "error map too small"
                );
                Dest::Error {
                    target: target.as_ptr(),
                    error: error.as_mut_ptr(),
                    scaled: self.network.info.predicts_scale,
                    channels,
                }
            }
        };
        for index in 0..count {
            let (done, rest) = self.activations.split_at_mut(index.min(count - 1));
            let source = Source {
                input: &input,
                quantize_input: self.network.quantize_input,
                stored: done,
            };
            let dest = if index + 1 < count {
                Dest::Tensor(rest[0].as_mut_ptr())
            } else {
                dest_last
            };
            let layer = &self.network.layers[index];
            let job = LayerJob {
                layer,
                plan: &self.plans[index],
                source,
                dest,
            };
            let rows = layer.out_size.0;
            let threads = (self.helpers.len() + 1)
                .min(rows / MIN_ROWS_PER_THREAD)
                .max(1);
            let share = |k: usize| k * rows / threads..(k + 1) * rows / threads;
            let started = &self.helpers[..threads - 1];
            let erased = (&job as *const LayerJob<'_>).cast::<LayerJob<'static>>();
            for (k, helper) in started.iter().enumerate() {
                // SAFETY: `waiting` below keeps the job alive until every helper is
                // done; the shares are disjoint; `cpu` is available.
                unsafe { helper.start(erased, share(k + 1), cpu) };
            }
            // Waits for the helpers even if this thread unwinds, so that no helper
            // outlives the job it reads or writes into freed buffers.
            let waiting = WaitOnDrop(started);
            // SAFETY: the destinations hold the layer's output (checked above and at
            // create); the threads' row ranges are disjoint; `cpu` is available.
            unsafe { run_rows(cpu, &job, share(0), &mut self.scratch) };
            drop(waiting);
            // A panic in a helper is a bug in the executor; report it on the caller's
            // thread (the C API turns it into an error status).
            assert!(
                started.iter().all(|h| !h.panicked()),
                "an executor thread panicked"
            );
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
    } = job;
    let (oh, ow) = layer.out_size;
    let mut scratch = Scratch {
        prepared: &mut buffers.prepared,
        stage: &mut buffers.stage,
        taps: &mut buffers.taps,
        row: &mut buffers.row,
    };
    for oy in rows {
        compute_row::<W>(layer, plan, source, oy, &mut scratch);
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
            Dest::Error {
                target,
                error,
                scaled,
                channels,
            } => {
                for oc in 0..layer.out_channels {
                    let dst = &mut buffers.last_rows[oc * ow..][..ow];
                    finish_row(job, &mut scratch, (oc, oy), dst);
                }
                // SAFETY: row `oy` of the error map is inside it (checked by `run_with`),
                // and only this thread writes it.
                let dst = unsafe { core::slice::from_raw_parts_mut(error.add(oy * ow), ow) };
                // The channels' rows, then their scales' rows.
                let (predictions, scales) = buffers.last_rows.split_at(channels * ow);
                for c in 0..channels {
                    // SAFETY: row `oy` of plane `c` is inside the target (checked by
                    // `run_with`); it is only read.
                    let truth =
                        unsafe { core::slice::from_raw_parts(target.add((c * oh + oy) * ow), ow) };
                    let prediction = &predictions[c * ow..][..ow];
                    let scale = scaled.then(|| &scales[c * ow..][..ow]);
                    error_row(c, truth, prediction, scale, dst);
                }
                mean_of_channels(channels, dst);
            }
        }
    }
}

// SAFETY: `run_rows`'s contract is the one `Work::run` asks of its callers.
unsafe impl Work for ScratchBuffers {
    type Job = LayerJob<'static>;
    unsafe fn run(
        &mut self,
        job: &LayerJob<'static>,
        rows: core::ops::Range<usize>,
        cpu: CpuLevel,
    ) {
        // SAFETY: the caller's contract.
        unsafe { run_rows(cpu, job, rows, self) }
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
                        source.row(layer, plan, ic, iy, &mut prepared[pl..pl + iw]);
                    } else if sx != 2
                        || !source.split_row(layer, plan, (ic, iy), pl, prepared, phase_len)
                    {
                        // The padded row, then its phases: phase p holds the padded
                        // columns e = p, p + sx, ...
                        let padded = &mut scratch.row[..sx * phase_len];
                        padded[..pl].fill(0.0);
                        padded[pl + iw..].fill(0.0);
                        source.row(layer, plan, ic, iy, &mut padded[pl..pl + iw]);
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
                    source.row(layer, plan, ic, iy, &mut prepared[shift..shift + iw]);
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

/// `first[j] = f(src[2j])`, `second[j] = f(src[2j + 1])` (`first` holds
/// `ceil(len / 2)` values, `second` `floor(len / 2)`; indexed loops of known length
/// vectorise into shuffles, iterator chains did not).
#[inline(always)]
fn split_phases<T: Copy>(src: &[T], first: &mut [f32], second: &mut [f32], f: impl Fn(T) -> f32) {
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
    let (stage, row) = (&*scratch.stage, &mut *scratch.row);
    let (oc, oy) = at;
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
    for op in &layer.post {
        // One loop per operation, so each vectorises.
        match *op {
            PostOp::Quantize(q) => dst.iter_mut().for_each(|v| *v = q.apply(*v)),
            PostOp::Activate(Activation::Identity) => {}
            PostOp::Activate(Activation::Relu) => dst.iter_mut().for_each(|v| *v = v.max(0.0)),
            PostOp::Activate(Activation::LeakyRelu(alpha)) => dst
                .iter_mut()
                .for_each(|v| *v = if *v >= 0.0 { *v } else { alpha * *v }),
            PostOp::Activate(Activation::Sigmoid) => dst
                .iter_mut()
                .for_each(|v| *v = Activation::Sigmoid.apply(*v)),
            PostOp::Add(t) => {
                let (oh, ow) = layer.out_size;
                let skip = &source.stored[t - 1][(oc * oh + oy) * ow..][..ow];
                dst.iter_mut().zip(skip).for_each(|(v, &s)| *v += s);
            }
        }
    }
}
