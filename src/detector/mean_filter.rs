//! Mean filter: `E = |F_t - mean(F_{t-1}, ..., F_{t-k})| / 255`, with a running sum
//! so the cost per frame does not grow with k.

use super::FrameRing;
use crate::error::{try_alloc, Result};

/// Mean filter over the previous `k` analysis frames.
pub struct MeanFilter {
    /// F_t and the k frames before it.
    frames: FrameRing,
    /// Per pixel, the sum of the k frames before the newest (k <= 64, so it fits u16).
    sums: Vec<u16>,
    k: usize,
}

impl MeanFilter {
    /// Reserves k + 1 frames and the running sums.
    pub fn new(pixels: usize, k: usize) -> Result<Self> {
        Ok(Self {
            frames: FrameRing::new(pixels, k + 1)?,
            sums: try_alloc(pixels, "mean filter sums")?,
            k,
        })
    }

    /// Frames averaged (k).
    pub fn history(&self) -> usize {
        self.k
    }

    /// Where the next frame goes.
    pub fn next_frame_mut(&mut self) -> &mut [u8] {
        self.frames.next_mut()
    }

    /// The newest frame.
    pub fn newest_frame(&self) -> &[u8] {
        self.frames.frame(0)
    }

    /// Moves the history and the running sums into the next frame's coordinates (see
    /// [`FrameRing::shift_history`]); where the view entered, the k frames before are
    /// taken to be the next frame, and their sum k times its pixel.
    pub fn compensate(&mut self, shift: (i32, i32), width: usize) {
        let pixels = self.sums.len();
        self.frames.shift_history(shift, width, pixels);
        let stored = self.frames.filled().min(self.k) as u16;
        let next = self.frames.next_mut();
        crate::motion::shift_plane(&mut self.sums, width, shift, |i| next[i] as u16 * stored);
    }

    /// Writes the error against the mean of the previous k frames; `false` until
    /// k frames precede the newest one.
    #[inline(always)]
    pub fn process(&mut self, error: &mut [f32]) -> bool {
        self.frames.advance();
        let stored = self.frames.filled();
        let newest = self.frames.frame(0);
        let ready = stored > self.k;
        if ready {
            // sums = F_{t-1} + ... + F_{t-k}; afterwards F_t + ... + F_{t-k+1}.
            let oldest = self.frames.frame(self.k);
            let inv_k = 1.0 / self.k as f32;
            const SCALE: f32 = 1.0 / 255.0;
            for (((e, sum), &new), &old) in
                error.iter_mut().zip(&mut self.sums).zip(newest).zip(oldest)
            {
                let mean = *sum as f32 * inv_k;
                *e = (new as f32 - mean).abs() * SCALE;
                *sum = *sum + new as u16 - old as u16;
            }
        } else {
            for (sum, &new) in self.sums.iter_mut().zip(newest) {
                *sum += new as u16;
            }
        }
        ready
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compares_against_the_mean_of_the_previous_k_frames() {
        let mut detector = MeanFilter::new(2, 3).unwrap();
        let mut error = [0.0f32; 2];
        let frames = [[0u8, 30], [30, 30], [60, 30], [90, 0], [120, 255], [0, 0]];
        let mut results = Vec::new();
        for frame in &frames {
            detector.next_frame_mut().copy_from_slice(frame);
            results.push(detector.process(&mut error).then_some(error));
        }
        assert!(results[..3].iter().all(Option::is_none));
        let close = |got: [f32; 2], want: [f32; 2]| {
            got.iter()
                .zip(want)
                .all(|(g, w)| (g - w / 255.0).abs() < 1e-6)
        };
        // Frame 3: mean of 0, 30, 60 = 30 -> |90 - 30| = 60; |0 - 30| = 30.
        assert!(close(results[3].unwrap(), [60.0, 30.0]), "{:?}", results[3]);
        // Frame 4: mean of 30, 60, 90 = 60 -> 60; mean of 30, 30, 0 = 20 -> 235.
        assert!(
            close(results[4].unwrap(), [60.0, 235.0]),
            "{:?}",
            results[4]
        );
        // Frame 5: mean of 60, 90, 120 = 90; mean of 30, 0, 255 = 95.
        assert!(close(results[5].unwrap(), [90.0, 95.0]), "{:?}", results[5]);
    }
}
