//! Frame differencing: `E = |F_t - F_{t-1}| / 255`.

use super::FrameRing;
use crate::error::Result;

/// Frame differencing over the last two analysis frames.
pub struct FrameDiff {
    frames: FrameRing,
}

impl FrameDiff {
    /// Reserves two frames of `pixels`.
    pub fn new(pixels: usize) -> Result<Self> {
        Ok(Self {
            frames: FrameRing::new(pixels, 2)?,
        })
    }

    /// Where the next frame goes.
    pub fn next_frame_mut(&mut self) -> &mut [u8] {
        self.frames.next_mut()
    }

    /// The newest frame.
    pub fn newest_frame(&self) -> &[u8] {
        self.frames.frame(0)
    }

    /// Moves the history into the next frame's coordinates (see [`FrameRing::shift_history`]).
    pub fn compensate(&mut self, shift: (i32, i32), width: usize) {
        let pixels = self.frames.next_mut().len();
        self.frames.shift_history(shift, width, pixels);
    }

    /// Writes `|F_t - F_{t-1}| / 255`; `false` for the very first frame.
    #[inline(always)]
    pub fn process(&mut self, error: &mut [f32]) -> bool {
        self.frames.advance();
        if self.frames.filled() < 2 {
            return false;
        }
        absolute_difference(self.frames.frame(0), self.frames.frame(1), error);
        true
    }
}

/// `error[i] = |a[i] - b[i]| / 255`.
pub fn absolute_difference(a: &[u8], b: &[u8], error: &mut [f32]) {
    const SCALE: f32 = 1.0 / 255.0;
    for ((e, &x), &y) in error.iter_mut().zip(a).zip(b) {
        *e = x.abs_diff(y) as f32 * SCALE;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_consecutive_frames() {
        let mut detector = FrameDiff::new(3).unwrap();
        let mut error = [9.0f32; 3];
        detector.next_frame_mut().copy_from_slice(&[10, 200, 0]);
        assert!(!detector.process(&mut error));
        detector.next_frame_mut().copy_from_slice(&[10, 100, 255]);
        assert!(detector.process(&mut error));
        let expected = [0.0, 100.0 / 255.0, 1.0];
        assert!(
            error
                .iter()
                .zip(expected)
                .all(|(e, x)| (e - x).abs() < 1e-6),
            "{error:?}"
        );
        detector.next_frame_mut().copy_from_slice(&[20, 100, 255]);
        assert!(detector.process(&mut error));
        assert!((error[0] - 10.0 / 255.0).abs() < 1e-6 && error[1] == 0.0 && error[2] == 0.0);
        assert_eq!(detector.newest_frame(), &[20, 100, 255]);
    }
}
