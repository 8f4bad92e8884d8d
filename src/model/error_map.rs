//! The error map's arithmetic, shared by the CPU executor's last layer and the backend
//! path so that both turn a prediction into the same error map: frames as the
//! contract's floats, the (scaled) absolute error per pixel, the mean over channels,
//! and the online fit of a predicted scale to the footage ([`ScaleFit`]).

use crate::cpu::CpuLevel;
use crate::fastmath::{fast_exp2, fast_log2};
use crate::threads::{at_level, share, Disjoint, Pool};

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

/// One 8-bit pixel as the contract's float, `v / 255` (as a product by the rounded
/// `1 / 255`).
#[inline(always)]
pub fn unit(v: u8) -> f32 {
    const SCALE: f32 = 1.0 / 255.0;
    v as f32 * SCALE
}

/// One row of 8-bit pixels as the contract's floats: `dst[i] = unit(src[i])` (the
/// lengths are equal). The executor's first layer and the backend's input tensor both
/// read frames through [`unit`], so they see the same values.
#[inline(always)]
pub fn unit_row(src: &[u8], dst: &mut [f32]) {
    for (d, &v) in dst.iter_mut().zip(src) {
        *d = unit(v);
    }
}

/// One row of the error map for channel `channel` of the model: [`scaled_error`] of the
/// 8-bit `truth` against `prediction`, with the model's `scale` row when it predicts one
/// (the lengths are equal). Channel 0 writes `dst`; the further channels of an RGB model
/// add to it (then [`mean_of_channels`]). Shared by the executor's last layer and the
/// backend path.
#[inline(always)]
pub fn error_row(
    channel: usize,
    truth: &[u8],
    prediction: &[f32],
    scale: Option<&[f32]>,
    dst: &mut [f32],
) {
    if channel == 0 {
        channel_error_row::<false>(truth, prediction, scale, dst);
    } else {
        channel_error_row::<true>(truth, prediction, scale, dst);
    }
}

/// [`error_row`] with the choice between writing and adding made at compile time, so
/// each loop vectorises.
#[inline(always)]
fn channel_error_row<const ADD: bool>(
    truth: &[u8],
    prediction: &[f32],
    scale: Option<&[f32]>,
    dst: &mut [f32],
) {
    const SCALE: f32 = 1.0 / 255.0;
    let pixels = dst.iter_mut().zip(truth).zip(prediction);
    let put = |e: &mut f32, value: f32| *e = if ADD { *e + value } else { value };
    match scale {
        Some(scale) => {
            for (((e, &t), &p), &s) in pixels.zip(scale) {
                put(e, scaled_error(t as f32 * SCALE, p, Some(s)));
            }
        }
        None => {
            for ((e, &t), &p) in pixels {
                put(e, scaled_error(t as f32 * SCALE, p, None));
            }
        }
    }
}

/// One row of `log2(SCALE_FLOOR + scale)` for channel `channel` of a model that
/// predicts its scale: channel 0 writes `dst`, the further channels add to it (then
/// [`mean_of_channels`]). [`ScaleFit`] reads it beside the error map.
#[inline(always)]
pub fn log_scale_row(channel: usize, scale: &[f32], dst: &mut [f32]) {
    let log = |s: f32| fast_log2(SCALE_FLOOR + s.max(0.0));
    if channel == 0 {
        for (d, &s) in dst.iter_mut().zip(scale) {
            *d = log(s);
        }
    } else {
        for (d, &s) in dst.iter_mut().zip(scale) {
            *d += log(s);
        }
    }
}

/// The fitted slope never goes below this: the model's scale keeps at least half of
/// its weight (chosen on the selection sequences, `docs/decisions.md`, "The predicted
/// scale").
pub const SCALE_FIT_MIN_SLOPE: f32 = 0.5;
/// Nor above this.
pub const SCALE_FIT_MAX_SLOPE: f32 = 2.0;
/// Weight of the slope so far against the newest frame's in the running slope.
pub const SCALE_FIT_KEEP: f32 = 0.5;

/// The online fit of a model's predicted scale to the footage at hand: how steeply the
/// error actually grows with the predicted scale, `gamma`, the slope of
/// `log2(error + SCALE_FLOOR / 2)` on `log2(SCALE_FLOOR + scale)` over a frame's
/// pixels (least squares over every fourth block of 1024 pixels; objects are too few
/// pixels to move it), averaged over frames and clamped to [[`SCALE_FIT_MIN_SLOPE`],
/// [`SCALE_FIT_MAX_SLOPE`]]. The error map
/// becomes `error / (SCALE_FLOOR + scale)^gamma`, with the slope of the frames before:
/// where the scale explains this water's error (gamma near or above 1, as on the
/// training video) it counts fully, where it does not (another lake's water, gamma
/// near 0 or below) it counts less. No allocation after [`ScaleFit::new`]; the sums
/// run in a fixed order, so the result does not depend on the threads.
pub struct ScaleFit {
    /// The running slope (1 until a frame was fitted: the plain scaled error).
    pub gamma: f32,
    /// Each fitted block's sums ([`sums_of_block`]), added in order after the blocks
    /// were shared by the threads.
    block_sums: Vec<[f64; 4]>,
}

/// Pixels per block of [`ScaleFit::apply`].
const BLOCK: usize = 1024;
/// The fit reads every `FIT_EVERY`-th block of pixels (a quarter of a 960x540 frame is
/// 130 000 pixels, plenty for one slope); the map is scaled everywhere.
const FIT_EVERY: usize = 4;
/// Blocks fewer than this per thread are scaled by fewer threads.
const MIN_BLOCKS_PER_PART: usize = 16;

impl ScaleFit {
    /// The fit for error maps of up to `pixels` (reserves its sums).
    pub fn new(pixels: usize) -> crate::error::Result<Self> {
        let blocks = pixels.div_ceil(BLOCK).div_ceil(FIT_EVERY);
        Ok(Self {
            gamma: 1.0,
            block_sums: crate::error::try_alloc(blocks, "autoencoder scale fit")?,
        })
    }

    /// Turns `error` (the scaled error, [`scaled_error`]) into
    /// `error * (SCALE_FLOOR + scale)^(1 - gamma)`, `log_scale` holding
    /// `log2(SCALE_FLOOR + scale)` per pixel ([`log_scale_row`]), then fits this frame
    /// and updates `gamma`. The blocks are shared by `pool`'s threads (compiled for
    /// `cpu`); their sums are added in the blocks' order, so the slope does not depend
    /// on the number of threads.
    #[inline(always)]
    pub fn apply(&mut self, error: &mut [f32], log_scale: &[f32], pool: &mut Pool, cpu: CpuLevel) {
        let exponent = 1.0 - self.gamma;
        let capacity = self.block_sums.len() * FIT_EVERY * BLOCK;
        let count = error.len().min(log_scale.len()).min(capacity);
        let blocks = count.div_ceil(BLOCK);
        let parts = pool.threads().min(blocks / MIN_BLOCKS_PER_PART).max(1);
        let (error, log_scale) = (Disjoint::new(&mut error[..count]), &log_scale[..count]);
        let block_sums = Disjoint::new(&mut self.block_sums);
        pool.run(parts, &|part| {
            at_level(
                cpu,
                #[inline(always)]
                || {
                    let mut y_row = [0f32; BLOCK];
                    for block in share(blocks, parts, part) {
                        let pixels = block * BLOCK..((block + 1) * BLOCK).min(count);
                        // SAFETY: each part takes its own blocks, and their own sums.
                        let errors = unsafe { error.range(pixels.clone()) };
                        let logs = &log_scale[pixels];
                        if block.is_multiple_of(FIT_EVERY) {
                            // The fit reads the block before it is scaled.
                            let at = block / FIT_EVERY;
                            // SAFETY: as above.
                            let sums = unsafe { &mut block_sums.range(at..at + 1)[0] };
                            *sums = [0.0; 4];
                            sums_of_block(errors, logs, &mut y_row, sums);
                        }
                        for (e, &x) in errors.iter_mut().zip(logs) {
                            *e *= fast_exp2(exponent * x);
                        }
                    }
                },
            )
        });
        let fitted_blocks = blocks.div_ceil(FIT_EVERY);
        if fitted_blocks == 0 {
            return;
        }
        // Every fitted block is whole but perhaps the last.
        let last_start = (fitted_blocks - 1) * FIT_EVERY * BLOCK;
        let fitted = (fitted_blocks - 1) * BLOCK + (count - last_start).min(BLOCK);
        let mut sums = [0f64; 4];
        for block in &self.block_sums[..fitted_blocks] {
            for (total, &value) in sums.iter_mut().zip(block) {
                *total += value;
            }
        }
        let n = fitted as f64;
        let [sx, sy, sxy, sxx] = sums;
        let variance = sxx / n - (sx / n) * (sx / n);
        if variance.is_finite() && variance > 1e-6 {
            let slope = ((sxy / n - (sx / n) * (sy / n)) / variance) as f32;
            if slope.is_finite() {
                let clamped = slope.clamp(SCALE_FIT_MIN_SLOPE, SCALE_FIT_MAX_SLOPE);
                self.gamma = SCALE_FIT_KEEP * self.gamma + (1.0 - SCALE_FIT_KEEP) * clamped;
            }
        }
    }
}

/// [`ScaleFit::apply`]'s sums over one block: `y = log2(error * 2^x + SCALE_FLOOR / 2)`
/// into `y_row`, then x, y, x * y and x * x added to `sums`, in 8 lanes of f32 (each loop
/// vectorises) added in f64 in a fixed order.
#[inline(always)]
fn sums_of_block(errors: &[f32], logs: &[f32], y_row: &mut [f32], sums: &mut [f64; 4]) {
    let y = &mut y_row[..errors.len()];
    for ((y, &e), &x) in y.iter_mut().zip(errors).zip(logs) {
        *y = fast_log2(e * fast_exp2(x) + SCALE_FLOOR * 0.5);
    }
    let mut lanes = [[0f32; 8]; 4];
    let mut xs = logs.chunks_exact(8);
    let mut ys = y.chunks_exact(8);
    for (x, y) in (&mut xs).zip(&mut ys) {
        for l in 0..8 {
            lanes[0][l] += x[l];
            lanes[1][l] += y[l];
            lanes[2][l] += x[l] * y[l];
            lanes[3][l] += x[l] * x[l];
        }
    }
    for (l, (&x, &y)) in xs.remainder().iter().zip(ys.remainder()).enumerate() {
        lanes[0][l] += x;
        lanes[1][l] += y;
        lanes[2][l] += x * y;
        lanes[3][l] += x * x;
    }
    for (total, lane) in sums.iter_mut().zip(lanes) {
        *total += lane.iter().map(|&v| f64::from(v)).sum::<f64>();
    }
}

/// Turns the sum of `channels` channels' [`error_row`]s in `dst` into their mean: the
/// error map of an RGB model is the mean of its channels' errors, in the same units as
/// a luma model's.
#[inline(always)]
pub fn mean_of_channels(channels: usize, dst: &mut [f32]) {
    if channels > 1 {
        let inverse = 1.0 / channels as f32;
        dst.iter_mut().for_each(|v| *v *= inverse);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame of `n` pixels whose scale runs over a decade and whose residual is
    /// `residual(scale)`: the scaled error map and the log-scale map.
    fn frame(n: usize, residual: impl Fn(f32) -> f32) -> (Vec<f32>, Vec<f32>) {
        let scales: Vec<f32> = (0..n).map(|i| 0.05 + 0.4 * i as f32 / n as f32).collect();
        let error = scales
            .iter()
            .map(|&s| scaled_error(0.0, residual(s), Some(s)))
            .collect();
        let mut logs = vec![0.0; n];
        log_scale_row(0, &scales, &mut logs);
        (error, logs)
    }

    #[test]
    fn the_fit_learns_how_steeply_the_error_grows_with_the_scale() {
        // The residual proportional to (floor + scale)^1.5: the slope is 1.5.
        let mut fit = ScaleFit::new(5000).unwrap();
        let (mut error, logs) = frame(5000, |s| 2.0 * (SCALE_FLOOR + s).powf(1.5));
        let before = error.clone();
        fit.apply(&mut error, &logs, &mut Pool::none(), CpuLevel::Portable);
        assert_eq!(
            error, before,
            "the first frame is divided by the scale itself"
        );
        assert!(
            (fit.gamma - 1.25).abs() < 0.02,
            "1 -> halfway to 1.5: {}",
            fit.gamma
        );
        // A residual that does not grow with the scale: the slope is 0, clamped to 0.5.
        let mut fit = ScaleFit::new(5000).unwrap();
        for _ in 0..12 {
            let (mut error, logs) = frame(5000, |_| 0.02);
            fit.apply(&mut error, &logs, &mut Pool::none(), CpuLevel::Portable);
        }
        assert!(
            (fit.gamma - SCALE_FIT_MIN_SLOPE).abs() < 1e-3,
            "{}",
            fit.gamma
        );
    }

    #[test]
    fn threads_share_the_blocks_and_give_the_same_map_and_slope() {
        // 70 blocks and a short one: several fitted blocks per part, the last short.
        let n = 70 * BLOCK + 333;
        let (error, logs) = frame(n, |s| 0.3 * (SCALE_FLOOR + s).powf(1.3));
        let mut alone = ScaleFit::new(n).unwrap();
        let mut shared = ScaleFit::new(n).unwrap();
        let mut pool = Pool::new(3).unwrap();
        let (mut a, mut b) = (error.clone(), error.clone());
        for _ in 0..3 {
            alone.apply(&mut a, &logs, &mut Pool::none(), CpuLevel::detect());
            shared.apply(&mut b, &logs, &mut pool, CpuLevel::detect());
            assert_eq!(alone.gamma.to_bits(), shared.gamma.to_bits());
            let bits = |m: &[f32]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b));
        }
        assert!(alone.gamma > 1.0, "{}", alone.gamma);
    }

    #[test]
    fn the_map_is_divided_by_the_scale_to_the_fitted_power() {
        let mut fit = ScaleFit::new(5).unwrap();
        fit.gamma = 0.75;
        let scales = [0.0f32, 0.01, 0.1, 0.5, 1.0];
        let residual = 0.03;
        let mut error: Vec<f32> = scales
            .iter()
            .map(|&s| scaled_error(0.0, residual, Some(s)))
            .collect();
        let mut logs = vec![0.0; scales.len()];
        log_scale_row(0, &scales, &mut logs);
        fit.apply(&mut error, &logs, &mut Pool::none(), CpuLevel::Portable);
        for (&e, &s) in error.iter().zip(&scales) {
            let expected = residual / (SCALE_FLOOR + s).powf(0.75);
            assert!(
                (e - expected).abs() <= 1e-5 * expected,
                "scale {s}: {e} vs {expected}"
            );
        }
    }
}
