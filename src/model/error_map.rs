//! The error map's arithmetic, shared by the CPU executor's last layer and the backend
//! path so that both turn a prediction into the same error map: frames as the
//! contract's floats, the (scaled) absolute error per pixel, the mean over channels.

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
