//! The GPU backend: vendors run the autoencoder with their own engine (TensorRT on the
//! Xavier) behind the [`Backend`] trait (C callers give function pointers, which the C
//! API wraps in it). The library owns and reserves both tensors, fills the input
//! from its ring of frames, calls the backend on the caller's thread, and turns the
//! output into the error map.

use crate::error;
use crate::error::{try_alloc, Result};
use crate::model::error_map::{error_row, log_scale_row, mean_of_channels, unit_row};
use half::f16;

/// Element type of the hook's tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ElementType {
    /// 32-bit IEEE floats.
    F32,
    /// 16-bit IEEE floats.
    F16,
}

/// Shape and element type of one tensor, NCHW.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TensorDesc {
    /// Element type.
    pub element_type: ElementType,
    /// N, C, H, W.
    pub shape: [u32; 4],
}

impl TensorDesc {
    /// Elements in the tensor.
    pub fn len(&self) -> usize {
        self.shape.iter().map(|&d| d as usize).product()
    }

    /// Whether the tensor has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A tensor the library lends a [`Backend`] for one call: its input, read-only.
#[derive(Debug)]
pub enum Tensor<'a> {
    /// 32-bit floats.
    F32(&'a [f32]),
    /// 16-bit floats.
    F16(&'a [f16]),
}

/// A tensor the library lends a [`Backend`] for one call: its output, to be written.
#[derive(Debug)]
pub enum TensorMut<'a> {
    /// 32-bit floats.
    F32(&'a mut [f32]),
    /// 16-bit floats.
    F16(&'a mut [f16]),
}

/// An engine that runs the autoencoder's model instead of the built-in CPU executor (a
/// vendor's GPU engine: TensorRT on the Xavier). The library owns both tensors and
/// calls the backend on the thread that pushes the frame; a backend is dropped with
/// its pipeline. The C API implements it over a C caller's function pointers.
pub trait Backend {
    /// Element type of both tensors (fixed for the backend's life).
    fn element_type(&self) -> ElementType;
    /// Prepares the engine for tensors of these descriptions and the model's ONNX
    /// bytes; called once, when the pipeline is created; may allocate.
    fn init(&mut self, input: &TensorDesc, output: &TensorDesc, model: &[u8]) -> Result<()>;
    /// Reads `input` (the history of frames, values in [0, 1]) and writes the
    /// prediction to `output`; called per frame. An error drops the frame (the pipeline
    /// stays as it was before the push).
    fn infer(&mut self, input: Tensor<'_>, output: TensorMut<'_>) -> Result<()>;
}

/// Reserved tensors of one element type.
enum Tensors {
    F32 { input: Vec<f32>, output: Vec<f32> },
    F16 { input: Vec<f16>, output: Vec<f16> },
}

/// A [`Backend`] after a successful `init`, with its tensors.
pub struct BackendEngine {
    backend: Box<dyn Backend + Send>,
    tensors: Tensors,
    /// The output holds a scale plane after the prediction (`mroi.output =
    /// prediction_scale`: two channels for a luma model).
    predicts_scale: bool,
}

impl BackendEngine {
    /// Reserves the tensors and calls the backend's `init` with their descriptions and
    /// the model's bytes; `predicts_scale`: the output's second half is the model's scale.
    pub fn new(
        mut backend: Box<dyn Backend + Send>,
        input: TensorDesc,
        output: TensorDesc,
        predicts_scale: bool,
        model: &[u8],
    ) -> Result<Self> {
        let tensors = match backend.element_type() {
            ElementType::F32 => Tensors::F32 {
                input: try_alloc(input.len(), "backend input tensor")?,
                output: try_alloc(output.len(), "backend output tensor")?,
            },
            ElementType::F16 => Tensors::F16 {
                input: try_alloc(input.len(), "backend input tensor")?,
                output: try_alloc(output.len(), "backend output tensor")?,
            },
        };
        backend.init(&input, &output, model)?;
        Ok(Self {
            backend,
            tensors,
            predicts_scale,
        })
    }

    /// Packs `frames` (the 8-bit planes of the input frames, oldest first, each frame's
    /// channels adjacent) into the input tensor, runs `infer`, and writes
    /// `|target / 255 - prediction|` into `error` (divided by the scale plane's
    /// `SCALE_FLOOR + scale` for a model that predicts it; for C channels, `target` holds
    /// C planes and the error is the mean over them).
    #[inline(always)]
    /// With `log_scale` (and a model that predicts its scale), also writes
    /// `log2(SCALE_FLOOR + scale)` per pixel into it, as the CPU executor does.
    pub fn run(
        &mut self,
        frames: &[&[u8]],
        target: &[u8],
        error: &mut [f32],
        log_scale: Option<&mut [f32]>,
    ) -> Result<()> {
        let finite = match &mut self.tensors {
            Tensors::F32 { input, output } => {
                pack_frames(input, frames);
                self.backend
                    .infer(Tensor::F32(input), TensorMut::F32(output))?;
                write_error(output, target, error, self.predicts_scale, log_scale)
            }
            Tensors::F16 { input, output } => {
                pack_frames(input, frames);
                self.backend
                    .infer(Tensor::F16(input), TensorMut::F16(output))?;
                write_error(output, target, error, self.predicts_scale, log_scale)
            }
        };
        if !finite {
            return Err(error!(
                Backend,
                "backend infer wrote a non-finite prediction; the frame was not taken"
            ));
        }
        Ok(())
    }
}

/// Pixels converted at a time through a stack buffer.
const CHUNK: usize = 256;

/// An element type of the hook's tensors.
trait Element: Copy {
    /// `dst[i] = src[i]` as f32 (the lengths are equal).
    fn to_f32_slice(src: &[Self], dst: &mut [f32]);
    /// `dst[i] = src[i] / 255` (as [`unit_row`], rounded to this type).
    fn pack(src: &[u8], dst: &mut [Self]);
}

impl Element for f32 {
    #[inline]
    fn to_f32_slice(src: &[f32], dst: &mut [f32]) {
        dst.copy_from_slice(src);
    }
    #[inline(always)]
    fn pack(src: &[u8], dst: &mut [f32]) {
        unit_row(src, dst);
    }
}

impl Element for f16 {
    /// Through `half`'s slice conversion (F16C where the CPU has it).
    #[inline]
    fn to_f32_slice(src: &[f16], dst: &mut [f32]) {
        half::slice::HalfFloatSliceExt::convert_to_f32_slice(src, dst);
    }
    /// A look-up in [`F16_UNIT`].
    #[inline(always)]
    fn pack(src: &[u8], dst: &mut [f16]) {
        for (d, &v) in dst.iter_mut().zip(src) {
            *d = F16_UNIT[v as usize];
        }
    }
}

/// `v / 255` as f16 for every byte value, rounded to nearest (`half`'s const conversion,
/// the same rounding as its run-time one: tested).
static F16_UNIT: [f16; 256] = {
    let mut table = [f16::ZERO; 256];
    let mut v = 0;
    while v < 256 {
        table[v] = f16::from_f32_const(v as f32 * (1.0 / 255.0));
        v += 1;
    }
    table
};

/// Packs the frames' planes into the input tensor of element type `T`.
#[inline(always)]
fn pack_frames<T: Element>(input: &mut [T], frames: &[&[u8]]) {
    let pixels = input.len() / frames.len().max(1);
    for (plane, frame) in input.chunks_exact_mut(pixels).zip(frames) {
        T::pack(&frame[..pixels], plane);
    }
}

/// Writes the error map of the hook's `output` against `target`'s C planes (scaled by
/// the output's scale planes when the model predicts its scale; the mean over the
/// channels); `false` if a value was not finite.
#[inline(always)]
fn write_error<T: Element>(
    output: &[T],
    target: &[u8],
    error: &mut [f32],
    scaled: bool,
    log_scale: Option<&mut [f32]>,
) -> bool {
    let mut log_scale = log_scale.filter(|_| scaled);
    let pixels = error.len();
    let channels = target.len() / pixels.max(1);
    let mut finite = true;
    // The C prediction planes, then the C scale planes.
    let (predictions, scales) = output.split_at(channels * pixels);
    let (mut p, mut s) = ([0.0f32; CHUNK], [0.0f32; CHUNK]);
    for start in (0..pixels).step_by(CHUNK) {
        let range = start..CHUNK.min(pixels - start) + start;
        let (p, s) = (&mut p[..range.len()], &mut s[..range.len()]);
        // Not `all`: it stops early, so it does not vectorise.
        let all_finite = |values: &[f32]| values.iter().fold(true, |ok, v| ok & v.is_finite());
        let dst = &mut error[range.clone()];
        for c in 0..channels {
            let plane = c * pixels + range.start..c * pixels + range.end;
            T::to_f32_slice(&predictions[plane.clone()], p);
            finite &= all_finite(p);
            if scaled {
                T::to_f32_slice(&scales[plane.clone()], s);
                finite &= all_finite(s);
            }
            error_row(c, &target[plane], p, scaled.then_some(&*s), dst);
            if let Some(logs) = log_scale.as_deref_mut() {
                log_scale_row(c, s, &mut logs[range.clone()]);
            }
        }
        mean_of_channels(channels, dst);
        if let Some(logs) = log_scale.as_deref_mut() {
            mean_of_channels(channels, &mut logs[range.clone()]);
        }
    }
    finite
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f16_packing_rounds_every_byte_value_as_a_scalar_conversion_does() {
        let bytes: Vec<u8> = (0..=255).cycle().take(3 * CHUNK + 7).collect();
        let mut packed = vec![f16::ZERO; bytes.len()];
        f16::pack(&bytes, &mut packed);
        for (&v, p) in bytes.iter().zip(&packed) {
            assert_eq!(
                p.to_bits(),
                f16::from_f32(v as f32 * (1.0 / 255.0)).to_bits()
            );
        }
    }
}
