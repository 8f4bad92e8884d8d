//! Runs a [`Network`] with every buffer reserved up front: one activation map per
//! inner layer, and a few rows of scratch. The first layer reads the detector's ring of
//! 8-bit frames directly (scaled to [0, 1] row by row, no packed float input tensor);
//! the last layer either fills a caller's tensor or writes `|F_t - prediction|` straight
//! into the error map, one row at a time (no stored prediction).
//!
//! Both kinds of layer are computed output row by output row. A stride-s input row is
//! split into its s phases once, so that every kernel tap becomes a contiguous
//! multiply-add over the row that the compiler vectorises; a transposed convolution
//! accumulates into the s phases of its output row and interleaves them at the end.

use super::network::{Activation, Layer, LayerKind, Network, Quantization};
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
    /// `error[i] = |target[i] / 255 - prediction[i]|` for a one-channel model.
    Error {
        /// The frame being predicted, 8-bit luma `H x W`.
        target: &'a [u8],
        /// The error map, `H x W`.
        error: &'a mut [f32],
    },
}

/// A network with its reserved buffers.
pub struct Executor {
    network: Network,
    /// Output of every layer but the last, `[channels][rows][columns]`.
    activations: Vec<Vec<f32>>,
    /// One padded input row.
    ext: Vec<f32>,
    /// The phases of the padded input row (conv), or of the output rows (transposed).
    phases: Vec<f32>,
    /// One input row of a transposed convolution.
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

impl Executor {
    /// Reserves the buffers for the network.
    pub fn new(network: Network) -> Result<Self> {
        let mut activations = Vec::new();
        let (mut ext, mut phases, mut row, mut last) = (0usize, 0usize, 0usize, 0usize);
        for (index, layer) in network.layers.iter().enumerate() {
            let iw = layer.in_size.1;
            let (oh, ow) = layer.out_size;
            if index + 1 < network.layers.len() {
                activations.push(try_alloc(
                    layer.out_channels * oh * ow,
                    "autoencoder activations",
                )?);
            } else {
                last = layer.out_channels * ow;
            }
            let (sx, kw) = (layer.stride.1, layer.kernel.1);
            match layer.kind {
                LayerKind::Conv => {
                    let ext_w = iw + layer.pads[1] + layer.pads[3] + kw + sx;
                    ext = ext.max(ext_w);
                    phases = phases.max(sx * ext_w.div_ceil(sx));
                }
                LayerKind::ConvTranspose => {
                    let ext_w = (iw - 1) * sx + kw + layer.output_padding.1 + sx;
                    phases = phases.max(layer.out_channels * sx * ext_w.div_ceil(sx));
                    row = row.max(iw);
                }
            }
        }
        Ok(Self {
            activations,
            ext: try_alloc(ext, "autoencoder rows")?,
            phases: try_alloc(phases, "autoencoder rows")?,
            row: try_alloc(row, "autoencoder rows")?,
            last_rows: try_alloc(last, "autoencoder rows")?,
            network,
        })
    }

    /// The network it runs.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Runs the network once.
    pub fn run(&mut self, input: Input<'_>, output: Output<'_>) {
        #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2. The same code, compiled for 8-lane vectors; no
            // FMA, so every value is bit-identical to the baseline build.
            return unsafe { self.run_avx2(input, output) };
        }
        self.run_portable(input, output)
    }

    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&mut self, input: Input<'_>, output: Output<'_>) {
        self.run_portable(input, output)
    }

    #[inline(always)]
    fn run_portable(&mut self, input: Input<'_>, mut output: Output<'_>) {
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
            let (oh, ow) = layer.out_size;
            if index + 1 < count {
                let out = &mut rest[0];
                for oy in 0..oh {
                    compute_row(
                        layer,
                        &source,
                        oy,
                        RowsOut::Planar(out),
                        &mut self.ext,
                        &mut self.phases,
                        &mut self.row,
                    );
                }
            } else {
                for oy in 0..oh {
                    compute_row(
                        layer,
                        &source,
                        oy,
                        RowsOut::Buffer(&mut self.last_rows),
                        &mut self.ext,
                        &mut self.phases,
                        &mut self.row,
                    );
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
                            for ((e, &t), &p) in
                                dst.iter_mut().zip(truth).zip(&self.last_rows[..ow])
                            {
                                *e = (t as f32 * SCALE - p).abs();
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Where a layer's output row goes.
enum RowsOut<'a> {
    /// Into the planar `[oc][oh][ow]` activation map.
    Planar(&'a mut [f32]),
    /// Into a buffer of `oc * ow` (all channels of the row).
    Buffer(&'a mut [f32]),
}

impl RowsOut<'_> {
    #[inline]
    fn row(&mut self, layer: &Layer, oc: usize, oy: usize) -> &mut [f32] {
        let (oh, ow) = layer.out_size;
        match self {
            RowsOut::Planar(map) => &mut map[(oc * oh + oy) * ow..][..ow],
            RowsOut::Buffer(buffer) => &mut buffer[oc * ow..][..ow],
        }
    }
}

/// Computes output row `oy` of every channel of `layer`, with its activation.
#[inline(always)]
fn compute_row(
    layer: &Layer,
    source: &Source<'_>,
    oy: usize,
    mut out: RowsOut<'_>,
    ext: &mut [f32],
    phases: &mut [f32],
    row: &mut [f32],
) {
    let (ih, iw) = layer.in_size;
    let (_, ow) = layer.out_size;
    let (sy, sx) = layer.stride;
    let (kh, kw) = layer.kernel;
    let [pt, pl, _pb, _pr] = layer.pads;
    match layer.kind {
        LayerKind::Conv => {
            for oc in 0..layer.out_channels {
                out.row(layer, oc, oy).fill(layer.bias[oc]);
            }
            let ext_w = iw + layer.pads[1] + layer.pads[3] + kw + sx;
            let phase_len = ext_w.div_ceil(sx);
            for ic in 0..layer.in_channels {
                for ky in 0..kh {
                    let Some(iy) = (oy * sy + ky).checked_sub(pt).filter(|&iy| iy < ih) else {
                        continue;
                    };
                    // Padded row: zeros, the input row at offset pl, zeros.
                    ext[..ext_w].fill(0.0);
                    source.row(ic, iy, ih, &mut ext[pl..pl + iw]);
                    for p in 0..sx {
                        let phase = &mut phases[p * phase_len..(p + 1) * phase_len];
                        for (j, v) in phase.iter_mut().enumerate() {
                            *v = ext.get(j * sx + p).copied().unwrap_or(0.0);
                        }
                    }
                    for oc in 0..layer.out_channels {
                        let dst = out.row(layer, oc, oy);
                        let tap = |kx: usize| {
                            let start = (kx % sx) * phase_len + kx / sx;
                            &phases[start..start + ow]
                        };
                        if kw == 3 {
                            let (w0, w1, w2) = (
                                layer.weight(oc, ic, ky, 0),
                                layer.weight(oc, ic, ky, 1),
                                layer.weight(oc, ic, ky, 2),
                            );
                            let (a, b, c) = (tap(0), tap(1), tap(2));
                            for i in 0..ow {
                                dst[i] += w0 * a[i] + w1 * b[i] + w2 * c[i];
                            }
                        } else {
                            for kx in 0..kw {
                                let w = layer.weight(oc, ic, ky, kx);
                                let src = tap(kx);
                                for i in 0..ow {
                                    dst[i] += w * src[i];
                                }
                            }
                        }
                    }
                }
            }
        }
        LayerKind::ConvTranspose => {
            let ext_w = (iw - 1) * sx + kw + layer.output_padding.1 + sx;
            let phase_len = ext_w.div_ceil(sx);
            let per_channel = sx * phase_len;
            phases[..layer.out_channels * per_channel].fill(0.0);
            let ext_oy = oy + pt;
            for ky in 0..kh {
                let Some(shifted) = ext_oy.checked_sub(ky) else {
                    continue;
                };
                if shifted % sy != 0 || shifted / sy >= ih {
                    continue;
                }
                let iy = shifted / sy;
                for ic in 0..layer.in_channels {
                    let input = &mut row[..iw];
                    source.row(ic, iy, ih, input);
                    for oc in 0..layer.out_channels {
                        for kx in 0..kw {
                            let w = layer.weight(oc, ic, ky, kx);
                            let start = oc * per_channel + (kx % sx) * phase_len + kx / sx;
                            let dst = &mut phases[start..start + iw];
                            for i in 0..iw {
                                dst[i] += w * input[i];
                            }
                        }
                    }
                }
            }
            for oc in 0..layer.out_channels {
                let bias = layer.bias[oc];
                let dst = out.row(layer, oc, oy);
                let base = oc * per_channel;
                for (ox, d) in dst.iter_mut().enumerate() {
                    let e = ox + pl;
                    *d = bias + phases[base + (e % sx) * phase_len + e / sx];
                }
            }
        }
    }
    for oc in 0..layer.out_channels {
        let dst = out.row(layer, oc, oy);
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
}
