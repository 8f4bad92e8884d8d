//! The paper's main method: a shallow autoencoder predicts the newest frame from the
//! n frames before it; the error map is `|F_t - prediction|`. The model runs in the
//! allocation-free [`Executor`], which reads this detector's ring of frames directly and
//! writes the error map directly.

use super::FrameRing;
use crate::model::{Executor, Input, Network, Output};
use crate::status::Result;

/// The autoencoder detector.
pub struct Autoencoder {
    /// F_t and the n frames before it.
    frames: FrameRing,
    executor: Executor,
    history: usize,
}

impl Autoencoder {
    /// Reserves n + 1 frames and the executor's buffers for `network`.
    pub fn new(pixels: usize, network: Network) -> Result<Self> {
        let history = network.info.history;
        Ok(Self {
            frames: FrameRing::new(pixels, history + 1)?,
            executor: Executor::new(network)?,
            history,
        })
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

    /// Writes `|F_t - model(F_t-n .. F_t-1)|`; `false` until n frames precede the newest.
    pub fn process(&mut self, error: &mut [f32]) -> bool {
        self.frames.advance();
        if self.frames.filled() <= self.history {
            return false;
        }
        // Oldest first: ages n, n-1, ..., 1 (at most 64 frames, on the stack).
        let mut inputs: [&[u8]; crate::config::MAX_HISTORY as usize] =
            [&[]; crate::config::MAX_HISTORY as usize];
        for (slot, age) in inputs.iter_mut().zip((1..=self.history).rev()) {
            *slot = self.frames.frame(age);
        }
        self.executor.run(
            Input::Frames(&inputs[..self.history]),
            Output::Error {
                target: self.frames.frame(0),
                error,
            },
        );
        true
    }
}
