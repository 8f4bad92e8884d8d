//! A ring of the last few analysis frames, reserved once.

use crate::error::{try_alloc, Result};

/// The last `slots` analysis frames in one buffer; age 0 is the newest.
pub struct FrameRing {
    pixels: Vec<u8>,
    frame_len: usize,
    slots: usize,
    /// Slot of the newest frame.
    newest: usize,
    /// Frames stored so far, at most `slots`.
    filled: usize,
}

impl FrameRing {
    /// Reserves `slots` frames of `frame_len` pixels.
    pub fn new(frame_len: usize, slots: usize) -> Result<Self> {
        let slots = slots.max(1);
        Ok(Self {
            pixels: try_alloc(frame_len * slots, "frame history")?,
            frame_len,
            slots,
            newest: slots - 1,
            filled: 0,
        })
    }

    fn slot(&self, index: usize) -> core::ops::Range<usize> {
        index * self.frame_len..(index + 1) * self.frame_len
    }

    /// The slot the next frame goes into (it holds the oldest frame until [`FrameRing::advance`]).
    pub fn next_mut(&mut self) -> &mut [u8] {
        let range = self.slot((self.newest + 1) % self.slots);
        &mut self.pixels[range]
    }

    /// Makes the frame written into [`FrameRing::next_mut`] the newest; returns whether
    /// the ring grew (for [`FrameRing::retreat`]).
    pub fn advance(&mut self) -> bool {
        self.newest = (self.newest + 1) % self.slots;
        let grew = self.filled < self.slots;
        self.filled = (self.filled + 1).min(self.slots);
        grew
    }

    /// Undoes the last [`FrameRing::advance`]: the frame before becomes the newest again.
    /// The slot it wrote held only the oldest frame, which no later frame needs.
    pub fn retreat(&mut self, grew: bool) {
        self.newest = (self.newest + self.slots - 1) % self.slots;
        if grew {
            self.filled -= 1;
        }
    }

    /// Frame `age` steps back (0 = newest); `age` must be below [`FrameRing::filled`].
    pub fn frame(&self, age: usize) -> &[u8] {
        debug_assert!(age < self.filled.max(1));
        let index = (self.newest + self.slots - age % self.slots) % self.slots;
        &self.pixels[self.slot(index)]
    }

    /// Frames stored so far (at most the number of slots).
    pub fn filled(&self) -> usize {
        self.filled
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ages_count_back_from_the_newest() {
        let mut ring = FrameRing::new(2, 3).unwrap();
        for value in 1..=5u8 {
            ring.next_mut().fill(value);
            ring.advance();
        }
        assert_eq!(ring.filled(), 3);
        assert_eq!(ring.frame(0), &[5, 5]);
        assert_eq!(ring.frame(1), &[4, 4]);
        assert_eq!(ring.frame(2), &[3, 3]);
        ring.next_mut().fill(6);
        ring.advance();
        assert_eq!(ring.frame(0), &[6, 6]);
        assert_eq!(ring.frame(2), &[4, 4]);
    }
}
