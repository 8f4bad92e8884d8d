//! Local noise remover: each pixel multiplied by its four direct neighbours, repeated
//! (paper: 3 passes); isolated specks of error vanish, blobs are amplified. Pixels at
//! the border use themselves for their missing neighbours.
//!
//! Products of small values underflow: five factors below 1 per pass, three passes,
//! give powers of 125. Each pass therefore first divides the map by its maximum (the
//! product is homogeneous of degree 5, so this multiplies the output by one constant and
//! keeps every ratio and ranking) and sets values below [`FLOOR`] of the maximum to 0:
//! five factors of at least `FLOOR` stay above `f32::MIN_POSITIVE`, so no denormal ever
//! arises, and what is cut would be below f32's resolution relative to the maximum anyway.
//! The output is relative: its maximum is at most 1.

use crate::status::{try_alloc, Result};

/// Relative floor under which a value counts as 0 (`FLOOR^5 > f32::MIN_POSITIVE`).
pub const FLOOR: f32 = 1e-7;

/// The noise remover with its scratch map.
pub struct NoiseRemover {
    scratch: Vec<f32>,
    width: usize,
    height: usize,
    passes: u32,
}

impl NoiseRemover {
    /// Reserves a scratch map of `width x height`.
    pub fn new(width: usize, height: usize, passes: u32) -> Result<Self> {
        Ok(Self {
            scratch: try_alloc(if passes > 0 { width * height } else { 0 }, "noise remover")?,
            width,
            height,
            passes,
        })
    }

    /// Runs the passes on `map` in place (the buffers are swapped, never reallocated).
    pub fn run(&mut self, map: &mut Vec<f32>) {
        for _ in 0..self.passes {
            let max = map.iter().fold(0.0f32, |m, &v| m.max(v));
            if max <= 0.0 {
                return;
            }
            normalise(map, 1.0 / max);
            product_pass(map, &mut self.scratch, self.width, self.height);
            core::mem::swap(map, &mut self.scratch);
        }
    }
}

/// Scales `map` by `scale` and zeroes values that end below [`FLOOR`].
fn normalise(map: &mut [f32], scale: f32) {
    for v in map.iter_mut() {
        let scaled = *v * scale;
        *v = if scaled < FLOOR { 0.0 } else { scaled };
    }
}

/// `dst = src * left * right * up * down`, borders replicated.
fn product_pass(src: &[f32], dst: &mut [f32], width: usize, height: usize) {
    for y in 0..height {
        let row = |r: usize| &src[r * width..(r + 1) * width];
        let up = row(y.saturating_sub(1));
        let cur = row(y);
        let down = row((y + 1).min(height - 1));
        let out = &mut dst[y * width..(y + 1) * width];
        if width == 1 {
            out[0] = cur[0] * cur[0] * cur[0] * up[0] * down[0];
            continue;
        }
        out[0] = cur[0] * cur[0] * cur[1] * up[0] * down[0];
        let last = width - 1;
        out[last] = cur[last] * cur[last - 1] * cur[last] * up[last] * down[last];
        let inner = width - 2;
        let (left, centre, right) = (&cur[..inner], &cur[1..=inner], &cur[2..]);
        let (up, down) = (&up[1..=inner], &down[1..=inner]);
        let out = &mut out[1..=inner];
        for i in 0..inner {
            out[i] = centre[i] * left[i] * right[i] * up[i] * down[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plain_passes(map: &[f64], width: usize, height: usize, passes: u32) -> Vec<f64> {
        let mut current = map.to_vec();
        for _ in 0..passes {
            let at = |x: usize, y: usize| current[y * width + x];
            let mut next = vec![0.0; current.len()];
            for y in 0..height {
                for x in 0..width {
                    next[y * width + x] = at(x, y)
                        * at(x.saturating_sub(1), y)
                        * at((x + 1).min(width - 1), y)
                        * at(x, y.saturating_sub(1))
                        * at(x, (y + 1).min(height - 1));
                }
            }
            current = next;
        }
        current
    }

    #[test]
    fn matches_plain_products_up_to_one_scale() {
        let (w, h) = (9, 7);
        let map: Vec<f32> = (0..w * h)
            .map(|i| 0.5 + ((i * 37) % 11) as f32 / 10.0)
            .collect();
        let reference = plain_passes(&map.iter().map(|&v| v as f64).collect::<Vec<_>>(), w, h, 3);
        let mut fast = map.clone();
        NoiseRemover::new(w, h, 3).unwrap().run(&mut fast);
        let ratio = reference[0] / fast[0] as f64;
        for (r, f) in reference.iter().zip(&fast) {
            assert!(
                ((r / ratio) - *f as f64).abs() < 1e-5 * (r / ratio).abs().max(1e-30),
                "{r} {f}"
            );
        }
        assert!(fast.iter().all(|&v| v <= 1.0));
    }

    #[test]
    fn removes_isolated_specks_and_keeps_blobs() {
        let (w, h) = (20, 20);
        let mut map = vec![0.01f32; w * h];
        map[3 * w + 3] = 1.0; // a glint
        for y in 8..14 {
            for x in 8..14 {
                map[y * w + x] = 0.5; // an object
            }
        }
        NoiseRemover::new(w, h, 3).unwrap().run(&mut map);
        let blob = map[11 * w + 11];
        assert!(
            blob > 1e3 * map[3 * w + 3],
            "blob {blob} speck {}",
            map[3 * w + 3]
        );
    }

    #[test]
    fn tiny_values_never_become_denormal() {
        let (w, h) = (16, 16);
        let mut map: Vec<f32> = (0..w * h).map(|i| (i % 5) as f32 * 1e-3).collect();
        map[100] = 1.0;
        NoiseRemover::new(w, h, 3).unwrap().run(&mut map);
        assert!(map.iter().all(|v| *v == 0.0 || v.is_normal()));
    }
}
