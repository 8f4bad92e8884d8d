//! The paper's main method: a shallow autoencoder predicts the newest frame from the
//! n frames before it; the error map is `|F_t - prediction|`. The model runs in the
//! allocation-free [`Executor`], which reads this detector's ring of frames directly and
//! writes the error map directly, or in a vendor's GPU [`Backend`].

use super::FrameRing;
use crate::backend::{Backend, BackendEngine, TensorDesc};
use crate::cpu::CpuLevel;
use crate::error::{try_alloc, Result};
use crate::model::error_map::ScaleFit;
use crate::model::{Arithmetic, Executor, Input, LoadedModel, Output};
use crate::threads::{Disjoint, Pool};

/// What runs the model (one per context: the variants' sizes do not matter).
#[allow(clippy::large_enum_variant)]
pub enum Engine {
    /// The built-in CPU executor.
    Cpu(Executor),
    /// A vendor's backend.
    Backend(BackendEngine),
}

impl Engine {
    /// `backend` with the model's tensors (`[1, n*C, H, W]` in, `[1, C or 2C, H, W]`
    /// out) after its `init`, or without one the CPU executor, with scratch for
    /// `threads` threads of the pipeline's pool, its kernels at `cpu`.
    fn new(
        model: LoadedModel,
        cpu: CpuLevel,
        threads: u32,
        backend: Option<Box<dyn Backend + Send>>,
    ) -> Result<Self> {
        let info = &model.info;
        match (backend, model.network) {
            (Some(backend), _) => {
                let (h, w) = (info.height as u32, info.width as u32);
                let desc = |channels: usize| TensorDesc {
                    element_type: backend.element_type(),
                    shape: [1, channels as u32, h, w],
                };
                let (input, output) = (
                    desc(info.history * info.channels),
                    desc(info.output_channels()),
                );
                Ok(Engine::Backend(BackendEngine::new(
                    backend,
                    input,
                    output,
                    info.predicts_scale,
                    &model.bytes,
                )?))
            }
            (None, Some(network)) => {
                let mut executor =
                    Executor::for_pool(network, threads as usize, Arithmetic::for_environment())?;
                executor.set_cpu_level(cpu);
                Ok(Engine::Cpu(executor))
            }
            (None, None) => Err(crate::error!(Model, "the model has no CPU plan")),
        }
    }
}

/// The autoencoder detector.
pub struct Autoencoder {
    /// F_t and the n frames before it, each `channels` planes.
    frames: FrameRing,
    engine: Engine,
    history: usize,
    /// Planes per frame: 1 (luma) or 3 (red, green, blue).
    channels: usize,
    /// Pixels per plane.
    pixels: usize,
    /// The model reconstructs the newest frame from inputs that include it.
    reconstructs: bool,
    /// The model predicts its expected error too; the error map is scaled by it.
    predicts_scale: bool,
    /// The frames at the model's size when it is larger than the analysis size.
    padding: Option<Padding>,
    /// With the online fit of the model's scale ([`crate::Config::scale_fit`], a model
    /// that predicts its scale): the fit and its `log2(SCALE_FLOOR + scale)` map at the
    /// model's size.
    scale_fit: Option<(ScaleFit, Vec<f32>)>,
    /// The vector level of the stages around the model.
    cpu: CpuLevel,
}

/// The model's inputs, target and error map at its size (the analysis size rounded up,
/// [`crate::model::padded_size`]): the analysis frames with their last column and row
/// repeated into the extra ones, and the error cropped back.
struct Padding {
    /// Analysis width and height.
    size: (usize, usize),
    /// The model's width and height.
    model_size: (usize, usize),
    /// The history's planes, then the newest frame's, each `model_size` pixels.
    planes: Vec<u8>,
    /// The model's error map.
    error: Vec<f32>,
}

/// The most planes the model reads, its target's included: 64 frames of 3.
const MAX_PLANES: usize = (crate::config::MAX_HISTORY as usize + 1) * 3;
/// Rows fewer than this per thread are copied by fewer threads.
const MIN_ROWS_PER_PART: usize = 16;

impl Padding {
    /// Copies each analysis plane of `sources` (at most [`MAX_PLANES`]) into the next
    /// model-size plane of `planes` ([`pad_rows`]), the rows shared by `pool`'s threads.
    fn pad(&mut self, sources: &[&[u8]], pool: &mut Pool) {
        let (size, (mw, mh)) = (self.size, self.model_size);
        let parts = pool.threads().min(mh / MIN_ROWS_PER_PART).max(1);
        let planes = Disjoint::new(&mut self.planes);
        pool.run(parts, &|part| {
            let rows = crate::threads::share(mh, parts, part);
            for (plane, source) in sources.iter().enumerate() {
                let first = plane * mw * mh;
                // SAFETY: each part writes its own rows of each plane.
                let dst = unsafe { planes.range(first + rows.start * mw..first + rows.end * mw) };
                pad_rows(source, size, mw, rows.clone(), dst);
            }
        });
    }

    /// Copies the analysis part of the model's error map into `error`, the rows shared
    /// by `pool`'s threads.
    fn crop(&self, error: &mut [f32], pool: &mut Pool) {
        let ((w, h), (mw, _)) = (self.size, self.model_size);
        let parts = pool.threads().min(h / MIN_ROWS_PER_PART).max(1);
        let error = Disjoint::new(error);
        pool.run(parts, &|part| {
            let rows = crate::threads::share(h, parts, part);
            // SAFETY: each part writes its own rows.
            let dst = unsafe { error.range(rows.start * w..rows.end * w) };
            let src = &self.error[rows.start * mw..];
            for (dst, src) in dst.chunks_exact_mut(w).zip(src.chunks_exact(mw)) {
                dst.copy_from_slice(&src[..w]);
            }
        });
    }
}

/// Rows `rows` of the `w` x `h` plane `src` padded to `model_width` columns, into `dst`
/// (those rows of the padded plane): its last column repeated to the right, its last
/// row below.
fn pad_rows(
    src: &[u8],
    (w, h): (usize, usize),
    model_width: usize,
    rows: core::ops::Range<usize>,
    dst: &mut [u8],
) {
    for (y, row) in rows.zip(dst.chunks_exact_mut(model_width)) {
        let source = &src[y.min(h - 1) * w..][..w];
        row[..w].copy_from_slice(source);
        row[w..].fill(source[w - 1]);
    }
}

impl Autoencoder {
    /// Reserves n + 1 frames of the model's planes of `pixels` for its history of n
    /// frames (n for a model that reconstructs the newest of its inputs), and the engine
    /// that runs it: `backend`, or the CPU executor on `threads` threads at `cpu`; with
    /// `scale_fit`, the online fit of a predicted scale ([`ScaleFit`]).
    pub fn new(
        (width, height): (usize, usize),
        model: LoadedModel,
        cpu: CpuLevel,
        threads: u32,
        backend: Option<Box<dyn Backend + Send>>,
        scale_fit: bool,
    ) -> Result<Self> {
        let (channels, history) = (model.info.channels, model.info.history);
        let (reconstructs, predicts_scale) = (model.info.reconstructs, model.info.predicts_scale);
        let pixels = width * height;
        let model_size = (model.info.width, model.info.height);
        let padding = match model_size == (width, height) {
            true => None,
            false => {
                let model_pixels = model_size.0 * model_size.1;
                let planes = (history + 1) * channels * model_pixels;
                Some(Padding {
                    size: (width, height),
                    model_size,
                    planes: try_alloc(planes, "autoencoder padded frames")?,
                    error: try_alloc(model_pixels, "autoencoder padded error map")?,
                })
            }
        };
        let scale_fit = match scale_fit && predicts_scale {
            true => Some((
                ScaleFit::new(model_size.0 * model_size.1)?,
                try_alloc(model_size.0 * model_size.1, "autoencoder log-scale map")?,
            )),
            false => None,
        };
        let engine = Engine::new(model, cpu, threads, backend)?;
        let mut frames = FrameRing::new(pixels * channels, history + usize::from(!reconstructs))?;
        if matches!(engine, Engine::Backend(_)) {
            // A hook can fail after the history was moved: keep what undoes it.
            frames.reserve_undo()?;
        }
        Ok(Self {
            frames,
            engine,
            history,
            channels,
            pixels,
            reconstructs,
            predicts_scale,
            padding,
            scale_fit,
            cpu,
        })
    }

    /// Half a grey level in the error map's units: divided by the largest scale
    /// (`SCALE_FLOOR + 1`) when the model predicts its scale.
    pub fn error_floor(&self) -> f32 {
        let half_level = 0.5 / 255.0;
        if self.predicts_scale {
            half_level / (crate::model::error_map::SCALE_FLOOR + 1.0)
        } else {
            half_level
        }
    }

    /// Frames one error map depends on: the newest and the inputs.
    pub fn frames_compared(&self) -> usize {
        self.history + usize::from(!self.reconstructs)
    }

    /// Whether the model predicts its own expected error (the error map is scaled by it).
    pub fn predicts_scale(&self) -> bool {
        self.predicts_scale
    }

    /// Where the next frame goes (its planes one after the other).
    pub fn next_frame_mut(&mut self) -> &mut [u8] {
        self.frames.next_mut()
    }

    /// The newest frame (its planes one after the other).
    pub fn newest_frame(&self) -> &[u8] {
        self.frames.frame(0)
    }

    /// Moves the history into the next frame's coordinates, each colour plane on its own
    /// (see [`FrameRing::shift_history`]).
    pub fn compensate(&mut self, shift: (i32, i32), width: usize) {
        self.frames.shift_history(shift, width, self.pixels);
    }

    /// Writes `|F_t - model(F_t-n .. F_t-1)|` (divided by the model's predicted scale
    /// when it has one; for RGB, the mean over the channels); `false` until n frames
    /// precede the newest.
    /// When the backend fails, the frame is dropped from the history again.
    #[inline(always)]
    pub fn process(&mut self, error: &mut [f32], pool: &mut Pool) -> Result<bool> {
        let grew = self.frames.advance();
        if self.frames.filled() < self.frames_compared() {
            self.frames.keep_shift();
            return Ok(false);
        }
        // The input planes, oldest frame first: ages n, n-1, ..., 1 (n-1, ..., 0 for a
        // reconstruction), each frame's channels adjacent; at most 64 frames of 3
        // planes, on the stack.

        let mut inputs: [&[u8]; MAX_PLANES] = [&[]; MAX_PLANES];
        let newest_input = usize::from(!self.reconstructs);
        let ages = (newest_input..self.history + newest_input).rev();
        let planes = ages.flat_map(|age| {
            let frame = self.frames.frame(age);
            frame.chunks_exact(self.pixels).take(self.channels)
        });
        for (slot, plane) in inputs.iter_mut().zip(planes) {
            *slot = plane;
        }
        let input_planes = self.history * self.channels;
        let mut target = self.frames.frame(0);
        let mut model_error = &mut *error;
        if let Some(padding) = &mut self.padding {
            let model_pixels = padding.model_size.0 * padding.model_size.1;
            let mut sources: [&[u8]; MAX_PLANES] = [&[]; MAX_PLANES];
            let planes = inputs[..input_planes]
                .iter()
                .copied()
                .chain(target.chunks_exact(self.pixels).take(self.channels));
            for (slot, plane) in sources.iter_mut().zip(planes) {
                *slot = plane;
            }
            padding.pad(&sources[..input_planes + self.channels], pool);
            for (slot, plane) in inputs
                .iter_mut()
                .zip(padding.planes.chunks_exact(model_pixels))
            {
                *slot = plane;
            }
            target = &padding.planes[input_planes * model_pixels..];
            model_error = &mut padding.error;
        }
        let inputs = &inputs[..input_planes];
        let log_scale = self.scale_fit.as_mut().map(|(_, map)| map.as_mut_slice());
        let result = match &mut self.engine {
            Engine::Cpu(executor) => {
                let cpu = executor.cpu_level();
                executor.run_on(
                    pool,
                    cpu,
                    Input::Frames(inputs),
                    Output::Error {
                        target,
                        error: &mut *model_error,
                        log_scale,
                    },
                );
                Ok(())
            }
            Engine::Backend(backend) => backend.run(inputs, target, &mut *model_error, log_scale),
        };
        if let (Ok(()), Some((fit, log_scale))) = (&result, &mut self.scale_fit) {
            fit.apply(model_error, log_scale, pool, self.cpu);
        }
        if let (Ok(()), Some(padding)) = (&result, &self.padding) {
            padding.crop(error, pool);
        }
        if let Err(err) = result {
            self.frames.retreat(grew);
            self.frames.undo_shift();
            return Err(err);
        }
        self.frames.keep_shift();
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::Padding;
    use crate::threads::Pool;

    #[test]
    fn padding_repeats_the_last_column_and_row_and_the_crop_takes_the_frame_back() {
        let mut padding = Padding {
            size: (3, 2),
            model_size: (5, 4),
            planes: vec![0; 20],
            error: (0..20).map(|i| i as f32).collect(),
        };
        let frame = [1, 2, 3, 4, 5, 6];
        padding.pad(&[&frame[..]], &mut Pool::none());
        let padded = &padding.planes[..];
        #[rustfmt::skip]
        let expected = [
            1, 2, 3, 3, 3,
            4, 5, 6, 6, 6,
            4, 5, 6, 6, 6,
            4, 5, 6, 6, 6,
        ];
        assert_eq!(padded, expected);
        let mut error = [0.0f32; 6];
        padding.crop(&mut error, &mut Pool::none());
        assert_eq!(error, [0.0, 1.0, 2.0, 5.0, 6.0, 7.0]);
    }
}
