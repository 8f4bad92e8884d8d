//! A ring of the last few analysis frames, reserved once.

use crate::error::{try_alloc, Result};
use crate::motion::shift_slot;

/// The last `slots` analysis frames in one buffer; age 0 is the newest.
pub struct FrameRing {
    pixels: Vec<u8>,
    frame_len: usize,
    slots: usize,
    /// Slot of the newest frame.
    newest: usize,
    /// Frames stored so far, at most `slots`.
    filled: usize,
    /// A copy of `pixels` from before the last [`FrameRing::shift_history`], for
    /// [`FrameRing::undo_shift`]; empty unless [`FrameRing::reserve_undo`] was called.
    before_shift: Vec<u8>,
    /// Whether `before_shift` holds the history of a shift not yet undone or kept.
    shifted: bool,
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
            before_shift: Vec::new(),
            shifted: false,
        })
    }

    /// Reserves the copy that lets [`FrameRing::undo_shift`] restore the history (for a
    /// detector whose frame can still fail after the shift: a backend hook).
    pub fn reserve_undo(&mut self) -> Result<()> {
        self.before_shift = try_alloc(self.pixels.len(), "frame history before a shift")?;
        Ok(())
    }

    /// Puts back the history as it was before the last [`FrameRing::shift_history`]
    /// (when [`FrameRing::reserve_undo`] was called and no frame was kept since).
    pub fn undo_shift(&mut self) {
        if self.shifted {
            self.pixels.copy_from_slice(&self.before_shift);
            self.shifted = false;
        }
    }

    /// Forgets the copy of the history before the last shift: the frame was kept.
    pub fn keep_shift(&mut self) {
        self.shifted = false;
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

    /// Moves every stored frame but the one in [`FrameRing::next_mut`] by `shift`
    /// ([`shift_plane`], each `plane_len`-pixel plane of a frame on its own, `width`
    /// wide), so that the history is in the coordinates of the next frame; what entered
    /// the view is taken from the next frame, the same pixel of the same plane.
    pub fn shift_history(&mut self, shift: (i32, i32), width: usize, plane_len: usize) {
        if shift == (0, 0) {
            return;
        }
        if !self.before_shift.is_empty() {
            self.before_shift.copy_from_slice(&self.pixels);
            self.shifted = true;
        }
        let next = (self.newest + 1) % self.slots;
        let history = self.filled.min(self.slots - 1);
        for age in 0..history {
            let index = (self.newest + self.slots - age) % self.slots;
            shift_slot(
                &mut self.pixels,
                self.frame_len,
                (index, next),
                plane_len,
                width,
                shift,
            );
        }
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
