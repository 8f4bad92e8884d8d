//! Detectors: each turns the newest analysis frame (and its own history) into a
//! one-channel error map, high where the frame is not ordinary sea.
//!
//! The interface every detector follows:
//! 1. the pipeline's ingest writes the new analysis frame into [`Detector::next_frame_mut`];
//! 2. [`Detector::process`] consumes it and writes the error map, returning `false` while
//!    the detector is still filling its history (no error map for that frame).
//!
//! A detector owns its history (a [`FrameRing`] of past frames, or a background model),
//! reserved when it is created; nothing is allocated per frame.

mod autoencoder;
mod frame_diff;
mod gmm;
mod mean_filter;
mod ring;

pub use autoencoder::Autoencoder;
pub use frame_diff::FrameDiff;
pub use gmm::{Gmm, GmmParams};
pub use mean_filter::MeanFilter;
pub use ring::FrameRing;

use crate::backend::Backend;
use crate::config::{Config, DetectorKind, Layout};
use crate::cpu::CpuLevel;
use crate::error::Result;
use crate::model::LoadedModel;
use crate::threads::Pool;

/// The configured detector (static dispatch; no allocation per frame). It lives once
/// per context, so the variants' different sizes cost nothing worth a box.
#[allow(clippy::large_enum_variant)]
pub enum Detector {
    /// Frame differencing.
    FrameDiff(FrameDiff),
    /// Mean filter over the last k frames.
    MeanFilter(MeanFilter),
    /// Zivkovic's adaptive Gaussian mixture.
    Gmm(Gmm),
    /// Future-frame prediction by an autoencoder.
    Autoencoder(Autoencoder),
}

impl Detector {
    /// Creates the configured detector with all of its history reserved, its kernels at
    /// `cpu`; `model` is the loaded model of the autoencoder detector, run by `backend`
    /// when there is one.
    pub fn new(
        config: &Config,
        layout: &Layout,
        cpu: CpuLevel,
        model: Option<LoadedModel>,
        backend: Option<Box<dyn Backend + Send>>,
    ) -> Result<Self> {
        let pixels = layout.analysis_pixels();
        Ok(match config.detector {
            DetectorKind::FrameDiff => Detector::FrameDiff(FrameDiff::new(pixels)?),
            DetectorKind::MeanFilter => {
                Detector::MeanFilter(MeanFilter::new(pixels, config.history as usize)?)
            }
            DetectorKind::Gmm => Detector::Gmm(Gmm::new(
                pixels,
                GmmParams {
                    history: config.gmm_history,
                    ..GmmParams::default()
                },
                cpu,
            )?),
            DetectorKind::Autoencoder => {
                let model = model.ok_or_else(|| {
                    crate::error!(Model, "the autoencoder detector needs a model")
                })?;
                Detector::Autoencoder(Autoencoder::new(
                    (layout.analysis_width, layout.analysis_height),
                    model,
                    cpu,
                    config.threads,
                    backend,
                    config.scale_fit,
                )?)
            }
        })
    }

    /// Where the ingest writes the next analysis frame.
    pub fn next_frame_mut(&mut self) -> &mut [u8] {
        match self {
            Detector::FrameDiff(d) => d.next_frame_mut(),
            Detector::MeanFilter(d) => d.next_frame_mut(),
            Detector::Gmm(d) => d.next_frame_mut(),
            Detector::Autoencoder(d) => d.next_frame_mut(),
        }
    }

    /// Moves the detector's history into the coordinates of the frame written into
    /// [`Detector::next_frame_mut`], which the camera's motion `shift` (analysis pixels,
    /// [`crate::motion::MotionEstimator::estimate`]) carried it to; `width` is the
    /// analysis width. Call before [`Detector::process`].
    pub fn compensate(&mut self, shift: (i32, i32), width: usize) {
        if shift == (0, 0) {
            return;
        }
        match self {
            Detector::FrameDiff(d) => d.compensate(shift, width),
            Detector::MeanFilter(d) => d.compensate(shift, width),
            Detector::Gmm(d) => d.compensate(shift, width),
            Detector::Autoencoder(d) => d.compensate(shift, width),
        }
    }

    /// Consumes the frame written into [`Detector::next_frame_mut`]; writes `error`
    /// and returns `true` once the history is full, else returns `false`; the
    /// autoencoder's CPU executor shares the model's layers among `pool`'s threads.
    /// Only a backend hook can fail; the detector's history is then as before the call.
    #[inline(always)]
    pub fn process(&mut self, error: &mut [f32], pool: &mut Pool) -> Result<bool> {
        Ok(match self {
            Detector::FrameDiff(d) => d.process(error),
            Detector::MeanFilter(d) => d.process(error),
            Detector::Gmm(d) => d.process(error),
            Detector::Autoencoder(d) => return d.process(error, pool),
        })
    }

    /// Frames whose pixels one error map depends on directly (the newest and those it is
    /// compared with); the sky of each of them is masked out of the error map.
    pub fn frames_compared(&self) -> usize {
        match self {
            Detector::FrameDiff(_) => 2,
            Detector::MeanFilter(d) => d.history() + 1,
            Detector::Gmm(_) => 2,
            Detector::Autoencoder(d) => d.frames_compared(),
        }
    }

    /// The smallest error that the detector can resolve, added before the noise remover
    /// multiplies neighbours: half a grey level for the intensity detectors; for the
    /// mixture, half a grey level over the largest standard deviation; for an
    /// autoencoder that predicts its scale, half a grey level over the largest scale.
    pub fn error_floor(&self) -> f32 {
        match self {
            Detector::FrameDiff(_) | Detector::MeanFilter(_) => 0.5 / 255.0,
            Detector::Autoencoder(d) => d.error_floor(),
            Detector::Gmm(d) => 0.5 / d.max_std_dev(),
        }
    }

    /// Whether the error map is a difference of intensities in [0, 1] (not a distance
    /// in standard deviations or in the model's predicted scale).
    pub fn error_is_intensity(&self) -> bool {
        match self {
            Detector::FrameDiff(_) | Detector::MeanFilter(_) => true,
            Detector::Gmm(_) => false,
            Detector::Autoencoder(d) => !d.predicts_scale(),
        }
    }

    /// The newest analysis frame (after [`Detector::process`]): luma, or for an RGB
    /// model its red, green and blue planes one after the other.
    pub fn newest_frame(&self) -> &[u8] {
        match self {
            Detector::FrameDiff(d) => d.newest_frame(),
            Detector::MeanFilter(d) => d.newest_frame(),
            Detector::Gmm(d) => d.newest_frame(),
            Detector::Autoencoder(d) => d.newest_frame(),
        }
    }
}
