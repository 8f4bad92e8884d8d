//! Frame momentum: the mean of the last `m` error maps, so that wave and glint errors,
//! which flicker, fade against objects, which persist.

use crate::cpu::CpuLevel;
use crate::error::{try_alloc, Result};
use crate::threads::{at_level, share, Disjoint, Pool};

/// Pixels fewer than this per thread are averaged by fewer threads.
const MIN_PIXELS_PER_PART: usize = 4096;

/// A ring of the last `m` error maps.
pub struct Momentum {
    maps: Vec<f32>,
    pixels: usize,
    slots: usize,
    /// Slot the next error map goes into.
    next: usize,
    /// Maps stored, at most `slots`.
    filled: usize,
}

impl Momentum {
    /// Reserves `m` maps of `pixels`.
    pub fn new(pixels: usize, m: usize) -> Result<Self> {
        Ok(Self {
            maps: try_alloc(pixels * m, "momentum maps")?,
            pixels,
            slots: m,
            next: 0,
            filled: 0,
        })
    }

    /// Where the detector writes the next error map.
    pub fn next_map_mut(&mut self) -> &mut [f32] {
        let start = self.next * self.pixels;
        &mut self.maps[start..start + self.pixels]
    }

    /// Moves the stored maps (not the next one) by `shift` into the next map's
    /// coordinates ([`crate::motion::shift_plane`], `width` wide); where the view
    /// entered, they take the next map's values.
    pub fn shift_history(&mut self, shift: (i32, i32), width: usize) {
        if shift == (0, 0) {
            return;
        }
        let pixels = self.pixels;
        for age in 1..=self.filled.min(self.slots - 1) {
            let slot = (self.next + self.slots - age) % self.slots;
            let slots = (slot, self.next);
            crate::motion::shift_slot(&mut self.maps, pixels, slots, pixels, width, shift);
        }
    }

    /// Keeps the map written into [`Momentum::next_map_mut`] and writes the mean of the
    /// stored maps (up to `m`) into `out`, its pixels shared by `pool`'s threads
    /// (compiled for `cpu`; the same sums whatever their number).
    #[inline(always)]
    pub fn push_and_average(&mut self, out: &mut [f32], pool: &mut Pool, cpu: CpuLevel) {
        self.next = (self.next + 1) % self.slots;
        self.filled = (self.filled + 1).min(self.slots);
        let newest = (self.next + self.slots - 1) % self.slots;
        let (slots, filled, pixels) = (self.slots, self.filled, self.pixels);
        let maps = &self.maps;
        let parts = pool.threads().min(pixels / MIN_PIXELS_PER_PART).max(1);
        let out = Disjoint::new(out);
        pool.run(parts, &|part| {
            at_level(
                cpu,
                #[inline(always)]
                || {
                    let range = share(pixels, parts, part);
                    let map = |slot: usize| &maps[slot * pixels..][range.clone()];
                    // SAFETY: each part writes its own pixels.
                    let out = unsafe { out.range(range.clone()) };
                    out.copy_from_slice(map(newest));
                    if filled == 1 {
                        return;
                    }
                    for age in 1..filled {
                        let slot = (newest + slots - age) % slots;
                        for (sum, &value) in out.iter_mut().zip(map(slot)) {
                            *sum += value;
                        }
                    }
                    let inv = 1.0 / filled as f32;
                    out.iter_mut().for_each(|v| *v *= inv);
                },
            )
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_the_last_m_maps() {
        let mut momentum = Momentum::new(2, 2).unwrap();
        let mut out = [0.0f32; 2];
        momentum.next_map_mut().copy_from_slice(&[1.0, 0.0]);
        momentum.push_and_average(&mut out, &mut Pool::none(), CpuLevel::Portable);
        assert_eq!(out, [1.0, 0.0]);
        momentum.next_map_mut().copy_from_slice(&[3.0, 2.0]);
        momentum.push_and_average(&mut out, &mut Pool::none(), CpuLevel::Portable);
        assert_eq!(out, [2.0, 1.0]);
        momentum.next_map_mut().copy_from_slice(&[5.0, 0.0]);
        momentum.push_and_average(&mut out, &mut Pool::none(), CpuLevel::Portable);
        assert_eq!(out, [4.0, 1.0]);
    }

    #[test]
    fn momentum_of_one_passes_the_map_through() {
        let mut momentum = Momentum::new(3, 1).unwrap();
        let mut out = [0.0f32; 3];
        for value in [1.0f32, 7.0] {
            momentum.next_map_mut().fill(value);
            momentum.push_and_average(&mut out, &mut Pool::none(), CpuLevel::Portable);
            assert_eq!(out, [value; 3]);
        }
    }
}
