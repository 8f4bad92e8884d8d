//! Local noise remover: each pixel multiplied by its four direct neighbours, repeated
//! (paper: 3 passes); isolated specks of error vanish, blobs are amplified. Pixels at
//! the border use themselves for their missing neighbours.
//!
//! The products cannot be formed in floating point: three passes raise the errors to
//! the 125th power, so an error range of 100:1 becomes 1e250:1, beyond f32 (1e38) and
//! even f64; multiplying directly underflows to zero everywhere but at the strongest
//! blob (measured on the synthetic clip: after the third pass the whole map was 0), and
//! rescaling between passes cannot help. So the remover works on `log2` of the error,
//! where a product is a sum of the five neighbours' logarithms: exact, no underflow,
//! no denormals, the same ranking of pixels. The grid then averages the products per
//! cell through a log-sum-exp ([`crate::grid`]), so cell scores equal the paper's
//! means of products without ever forming them.
//!
//! A single exact zero vetoes every pixel within three steps of it, and detectors on
//! 8-bit frames give exact zeros wherever two frames agree to the grey level. So the
//! remover starts from `log2(error + floor)`, with the detector's floor (for frame
//! differencing half a grey level, the quantisation step's uncertainty): "no measurable
//! difference" weighs like a small one instead of erasing its neighbourhood.

use crate::cpu::CpuLevel;
use crate::error::{try_alloc, Result};
use crate::fastmath::fast_log2;
use crate::threads::{at_level, share, Disjoint, Pool};

/// The noise remover with its log-domain maps.
pub struct NoiseRemover {
    log: Vec<f32>,
    scratch: Vec<f32>,
    width: usize,
    height: usize,
    passes: u32,
}

impl NoiseRemover {
    /// Reserves the log-domain maps for `width x height`.
    pub fn new(width: usize, height: usize, passes: u32) -> Result<Self> {
        Ok(Self {
            log: try_alloc(width * height, "noise remover")?,
            scratch: try_alloc(if passes > 0 { width * height } else { 0 }, "noise remover")?,
            width,
            height,
            passes,
        })
    }

    /// The power its passes raise an error to: `5^passes` (each pass multiplies a pixel
    /// by its four neighbours), the degree whose root the grid takes of cell scores.
    pub fn degree(&self) -> f32 {
        5f32.powi(self.passes as i32)
    }

    /// Writes `log2(map + floor)` and runs the passes on it; the result is
    /// [`NoiseRemover::log_map`] (log2 of the products). Each pass's rows are shared by
    /// `pool`'s threads (the same sums whatever their number), compiled for `cpu`.
    #[inline(always)]
    pub fn run(&mut self, map: &[f32], floor: f32, pool: &mut Pool, cpu: CpuLevel) {
        let (width, height) = (self.width, self.height);
        let parts = pool.threads().min(height / MIN_ROWS_PER_PART).max(1);
        let pixels = |part: usize| {
            let rows = share(height, parts, part);
            rows.start * width..rows.end * width
        };
        let log = Disjoint::new(&mut self.log);
        pool.run(parts, &|part| {
            at_level(
                cpu,
                #[inline(always)]
                || {
                    // SAFETY: each part writes its own rows.
                    let dst = unsafe { log.range(pixels(part)) };
                    for (dst, &v) in dst.iter_mut().zip(&map[pixels(part)]) {
                        *dst = fast_log2(v + floor);
                    }
                },
            )
        });
        for _ in 0..self.passes {
            let (src, dst) = (&self.log, Disjoint::new(&mut self.scratch));
            pool.run(parts, &|part| {
                at_level(
                    cpu,
                    #[inline(always)]
                    || {
                        // SAFETY: each part writes its own rows.
                        let out = unsafe { dst.range(pixels(part)) };
                        sum_rows(src, out, (width, height), share(height, parts, part));
                    },
                )
            });
            core::mem::swap(&mut self.log, &mut self.scratch);
        }
    }

    /// `log2` of the noise-removed error of the last [`NoiseRemover::run`], row-major;
    /// pixels may later be set to `-inf` (no error at all) by the sky mask.
    pub fn log_map(&self) -> &[f32] {
        &self.log
    }

    /// Mutable access for the sky mask.
    pub fn log_map_mut(&mut self) -> &mut [f32] {
        &mut self.log
    }
}

/// Rows of a pass fewer than this per thread run on fewer threads.
const MIN_ROWS_PER_PART: usize = 16;

/// Rows `rows` of `dst = src + left + right + up + down` (the log of the five-point
/// product), borders replicated; `dst` holds those rows of the `width x height` map.
#[inline(always)]
fn sum_rows(
    src: &[f32],
    dst: &mut [f32],
    (width, height): (usize, usize),
    rows: core::ops::Range<usize>,
) {
    let first = rows.start;
    for y in rows {
        let row = |r: usize| &src[r * width..(r + 1) * width];
        let up = row(y.saturating_sub(1));
        let cur = row(y);
        let down = row((y + 1).min(height - 1));
        let out = &mut dst[(y - first) * width..(y - first + 1) * width];
        if width == 1 {
            out[0] = 3.0 * cur[0] + up[0] + down[0];
            continue;
        }
        let last = width - 1;
        out[0] = (cur[0] + cur[0] + cur[1]) + (up[0] + down[0]);
        out[last] = (cur[last] + cur[last - 1] + cur[last]) + (up[last] + down[last]);
        let inner = width - 2;
        let (left, centre, right) = (&cur[..inner], &cur[1..=inner], &cur[2..]);
        let (up, down) = (&up[1..=inner], &down[1..=inner]);
        let out = &mut out[1..=inner];
        for i in 0..inner {
            out[i] = (centre[i] + left[i] + right[i]) + (up[i] + down[i]);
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
    fn matches_plain_products_in_the_log_domain() {
        let (w, h) = (9, 7);
        let map: Vec<f32> = (0..w * h)
            .map(|i| 0.05 + ((i * 37) % 11) as f32 / 10.0)
            .collect();
        let reference = plain_passes(&map.iter().map(|&v| v as f64).collect::<Vec<_>>(), w, h, 3);
        let mut remover = NoiseRemover::new(w, h, 3).unwrap();
        remover.run(&map, 0.0, &mut Pool::none(), CpuLevel::Portable);
        for (r, l) in reference.iter().zip(remover.log_map()) {
            assert!((r.log2() - *l as f64).abs() < 1e-3, "{} vs {l}", r.log2());
        }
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
        let mut remover = NoiseRemover::new(w, h, 3).unwrap();
        remover.run(&map, 0.0, &mut Pool::none(), CpuLevel::Portable);
        let log = remover.log_map();
        // 2^10 times stronger at the object's centre than at the glint.
        assert!(log[11 * w + 11] > log[3 * w + 3] + 10.0);
    }

    #[test]
    fn a_floor_keeps_exact_zeros_from_erasing_an_object() {
        // An object whose error has exact zeros inside (two frames agreeing there).
        let (w, h) = (24, 24);
        let mut map = vec![0.0f32; w * h];
        for y in 8..16 {
            for x in 8..16 {
                map[y * w + x] = if (x + y) % 3 == 0 { 0.0 } else { 0.4 };
            }
        }
        let mut remover = NoiseRemover::new(w, h, 3).unwrap();
        remover.run(&map, 0.5 / 255.0, &mut Pool::none(), CpuLevel::Portable);
        let log = remover.log_map();
        assert!(log.iter().all(|v| v.is_finite()));
        assert!(log[12 * w + 12] > log[2 * w + 2] + 20.0);
    }

    #[test]
    fn threads_share_the_rows_and_give_the_same_bits() {
        let (w, h) = (37, 101);
        let map: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 1013) as f32 / 1013.0)
            .collect();
        let mut alone = NoiseRemover::new(w, h, 3).unwrap();
        alone.run(&map, 0.5 / 255.0, &mut Pool::none(), CpuLevel::detect());
        for threads in [2, 3, 8] {
            let mut pool = Pool::new(threads).unwrap();
            let mut shared = NoiseRemover::new(w, h, 3).unwrap();
            shared.run(&map, 0.5 / 255.0, &mut pool, CpuLevel::detect());
            let bits =
                |m: &NoiseRemover| m.log_map().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&alone), bits(&shared), "{threads} threads");
        }
    }

    #[test]
    fn no_passes_is_the_plain_log() {
        let map = [0.25f32, 1.0, 4.0];
        let mut remover = NoiseRemover::new(3, 1, 0).unwrap();
        remover.run(&map, 0.0, &mut Pool::none(), CpuLevel::Portable);
        let log = remover.log_map();
        assert!((log[0] + 2.0).abs() < 1e-6 && log[1].abs() < 1e-6 && (log[2] - 2.0).abs() < 1e-6);
    }
}
