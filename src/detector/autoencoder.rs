//! The paper's main method: a shallow autoencoder predicts the newest frame from the
//! n frames before it; the error map is `|F_t - prediction|`. The model runs in the
//! allocation-free [`Executor`], which reads this detector's ring of frames directly and
//! writes the error map directly, or in a vendor's GPU backend hook.

use super::FrameRing;
use crate::backend::HookEngine;
use crate::model::{Executor, Input, Output};
use crate::status::Result;

/// What runs the model (one per context: the variants' sizes do not matter).
#[allow(clippy::large_enum_variant)]
pub enum Engine {
    /// The built-in CPU executor.
    Cpu(Executor),
    /// A vendor's backend hook.
    Hook(HookEngine),
}

/// The autoencoder detector.
pub struct Autoencoder {
    /// F_t and the n frames before it.
    frames: FrameRing,
    engine: Engine,
    history: usize,
    /// The model reconstructs the newest frame from inputs that include it.
    reconstructs: bool,
    /// The model predicts its expected error too; the error map is scaled by it.
    predicts_scale: bool,
}

impl Autoencoder {
    /// Reserves n + 1 frames for a model of `history` frames run by `engine` (n for a
    /// model that `reconstructs` the newest of its inputs); `predicts_scale`: the model
    /// writes its expected error beside the prediction.
    pub fn new(
        pixels: usize,
        history: usize,
        reconstructs: bool,
        predicts_scale: bool,
        engine: Engine,
    ) -> Result<Self> {
        Ok(Self {
            frames: FrameRing::new(pixels, history + usize::from(!reconstructs))?,
            engine,
            history,
            reconstructs,
            predicts_scale,
        })
    }

    /// Half a grey level in the error map's units: divided by the largest scale
    /// (`SCALE_FLOOR + 1`) when the model predicts its scale.
    pub fn error_floor(&self) -> f32 {
        let half_level = 0.5 / 255.0;
        if self.predicts_scale {
            half_level / (crate::model::network::SCALE_FLOOR + 1.0)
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

    /// Frames of history n.
    pub fn history(&self) -> usize {
        self.history
    }

    /// Where the next frame goes.
    pub fn next_frame_mut(&mut self) -> &mut [u8] {
        self.frames.next_mut()
    }

    /// The newest frame.
    pub fn newest_frame(&self) -> &[u8] {
        self.frames.frame(0)
    }

    /// Writes `|F_t - model(F_t-n .. F_t-1)|` (divided by the model's predicted scale
    /// when it has one); `false` until n frames precede the newest.
    /// When the backend fails, the frame is dropped from the history again.
    #[inline(always)]
    pub fn process(&mut self, error: &mut [f32]) -> Result<bool> {
        let grew = self.frames.advance();
        if self.frames.filled() < self.frames_compared() {
            return Ok(false);
        }
        // Oldest first: ages n, n-1, ..., 1 (n-1, ..., 0 for a reconstruction; at most
        // 64 frames, on the stack).
        let mut inputs: [&[u8]; crate::config::MAX_HISTORY as usize] =
            [&[]; crate::config::MAX_HISTORY as usize];
        let newest_input = usize::from(!self.reconstructs);
        let ages = (newest_input..self.history + newest_input).rev();
        for (slot, age) in inputs.iter_mut().zip(ages) {
            *slot = self.frames.frame(age);
        }
        let target = self.frames.frame(0);
        let result = match &mut self.engine {
            Engine::Cpu(executor) => {
                executor.run(
                    Input::Frames(&inputs[..self.history]),
                    Output::Error { target, error },
                );
                Ok(())
            }
            Engine::Hook(hook) => hook.run(&inputs[..self.history], target, error),
        };
        if let Err(err) = result {
            self.frames.retreat(grew);
            return Err(err);
        }
        Ok(true)
    }
}
