//! Zivkovic's adaptive Gaussian mixture (Z. Zivkovic, "Improved adaptive Gaussian
//! mixture model for background subtraction", ICPR 2004), per pixel on luma, with the
//! update rules and defaults of OpenCV's `BackgroundSubtractorMOG2` (nmixtures = 3,
//! no shadow detection).
//!
//! The model is stored as structure-of-arrays and updated without branches (selects
//! only), so the per-pixel loop vectorises; modes are kept sorted by weight with a
//! three-element sorting network. One deliberate difference from OpenCV's loop: a mode
//! whose weight falls below the pruning threshold is removed outright (OpenCV can leave
//! it in place with weight 0 when it is not the last mode).
//!
//! Instead of MOG2's binary mask, the error map is the distance of the pixel to the
//! background model before the update: the smallest Mahalanobis distance (in standard
//! deviations) to a background mode, i.e. to one of the heaviest modes whose weights
//! sum to `background_ratio`. MOG2's mask is this distance compared with
//! `sqrt(varThreshold)` (4 by default; up to modes that are matched but not
//! background), so that threshold has no role here.

use super::FrameRing;
use crate::cpu::CpuLevel;
use crate::error::{try_alloc, Result};
use crate::simd::{Lanes, Mask};

/// Gaussians per pixel.
pub const MODES: usize = 3;

/// Parameters of the mixture; the defaults are OpenCV's.
#[derive(Clone, Copy, Debug)]
pub struct GmmParams {
    /// Frames of history: the learning rate is `1 / min(2 * frames seen, history)`.
    pub history: u32,
    /// Squared distance under which a pixel updates an existing mode (Tg, 9).
    pub var_threshold_gen: f32,
    /// Share of the weight that the background modes hold (TB, 0.9).
    pub background_ratio: f32,
    /// Variance of a new mode (15).
    pub var_init: f32,
    /// Smallest variance (4).
    pub var_min: f32,
    /// Largest variance (75).
    pub var_max: f32,
    /// Complexity-reduction prior that prunes weak modes (cT, 0.05).
    pub complexity_reduction: f32,
}

impl Default for GmmParams {
    fn default() -> Self {
        Self {
            history: 500,
            var_threshold_gen: 9.0,
            background_ratio: 0.9,
            var_init: 15.0,
            var_min: 4.0,
            var_max: 75.0,
            complexity_reduction: 0.05,
        }
    }
}

/// Per-pixel mixtures as structure-of-arrays: weight, mean and variance of each mode,
/// sorted by weight (heaviest first); a weight of 0 marks an unused mode.
struct Mixtures {
    weight: [Vec<f32>; MODES],
    mean: [Vec<f32>; MODES],
    variance: [Vec<f32>; MODES],
}

/// The Gaussian mixture detector.
pub struct Gmm {
    frame: FrameRing,
    mixtures: Mixtures,
    params: GmmParams,
    frames_seen: u64,
    /// Run the SSE kernel (else the portable one; both give the same bits).
    /// Kernels: the intrinsics' four lanes at [`CpuLevel::Baseline`] and above.
    cpu: CpuLevel,
}

impl Gmm {
    /// Reserves one mixture per analysis pixel; `cpu` chooses the kernel's vectors.
    pub fn new(pixels: usize, params: GmmParams, cpu: CpuLevel) -> Result<Self> {
        let plane = || try_alloc::<f32>(pixels, "gaussian mixtures");
        let mut mixtures = Mixtures {
            weight: [plane()?, plane()?, plane()?],
            mean: [plane()?, plane()?, plane()?],
            variance: [plane()?, plane()?, plane()?],
        };
        for variance in &mut mixtures.variance {
            variance.fill(params.var_init);
        }
        Ok(Self {
            frame: FrameRing::new(pixels, 1)?,
            mixtures,
            params,
            frames_seen: 0,
            cpu: cpu.available(),
        })
    }

    /// The largest standard deviation a mode can have, grey levels.
    pub fn max_std_dev(&self) -> f32 {
        self.params.var_max.sqrt()
    }

    /// Where the next frame goes.
    pub fn next_frame_mut(&mut self) -> &mut [u8] {
        self.frame.next_mut()
    }

    /// The newest frame.
    pub fn newest_frame(&self) -> &[u8] {
        self.frame.frame(0)
    }

    /// Moves every pixel's mixture into the next frame's coordinates; where the view
    /// entered, the pixel gets one mode of full weight at the next frame's value (so it
    /// is background until it changes), as a fresh mode would be.
    pub fn compensate(&mut self, shift: (i32, i32), width: usize) {
        use crate::motion::shift_plane;
        let frame = self.frame.next_mut();
        let var_init = self.params.var_init;
        let Mixtures {
            weight,
            mean,
            variance,
        } = &mut self.mixtures;
        for (mode, plane) in weight.iter_mut().enumerate() {
            let value = if mode == 0 { 1.0 } else { 0.0 };
            shift_plane(plane, width, shift, |_| value);
        }
        for (mode, plane) in mean.iter_mut().enumerate() {
            shift_plane(plane, width, shift, |i| {
                if mode == 0 {
                    frame[i] as f32
                } else {
                    0.0
                }
            });
        }
        for plane in variance.iter_mut() {
            shift_plane(plane, width, shift, |_| var_init);
        }
    }

    /// Writes each pixel's distance to the background and updates the model;
    /// `false` for the first frame, which only initialises it.
    pub fn process(&mut self, error: &mut [f32]) -> bool {
        self.frame.advance();
        self.frames_seen += 1;
        let alpha = 1.0 / (2 * self.frames_seen).min(self.params.history as u64) as f32;
        let step = Step::new(&self.params, alpha);
        let frame = self.frame.frame(0);
        let n = frame.len();
        let Mixtures {
            weight,
            mean,
            variance,
        } = &mut self.mixtures;
        let [w0, w1, w2] = weight;
        let [m0, m1, m2] = mean;
        let [v0, v1, v2] = variance;
        let mut planes = [
            &mut w0[..n],
            &mut w1[..n],
            &mut w2[..n],
            &mut m0[..n],
            &mut m1[..n],
            &mut m2[..n],
            &mut v0[..n],
            &mut v1[..n],
            &mut v2[..n],
        ];
        let error = &mut error[..n];
        // The baseline level is only available where the build has its kernel.
        if self.cpu >= CpuLevel::Baseline {
            #[cfg(x86_kernels)]
            {
                step.frame::<crate::simd::sse::F4>(frame, &mut planes, error);
                return self.frames_seen > 1;
            }
            #[cfg(neon_kernels)]
            {
                step.frame::<crate::simd::neon::F4>(frame, &mut planes, error);
                return self.frames_seen > 1;
            }
        }
        step.frame::<crate::simd::portable::F4>(frame, &mut planes, error);
        self.frames_seen > 1
    }
}

/// The constants of one frame's update.
struct Step {
    alpha: f32,
    keep: f32,
    prune: f32,
    tg: f32,
    ratio: f32,
    var_init: f32,
    var_min: f32,
    var_max: f32,
}

impl Step {
    fn new(params: &GmmParams, alpha: f32) -> Self {
        Self {
            alpha,
            keep: 1.0 - alpha,
            prune: -alpha * params.complexity_reduction,
            tg: params.var_threshold_gen,
            ratio: params.background_ratio,
            var_init: params.var_init,
            var_min: params.var_min,
            var_max: params.var_max,
        }
    }

    /// Updates every pixel of `frame`: four at a time through the kernel, the last few
    /// through the same kernel on a padded copy, so every pixel gets the same arithmetic.
    fn frame<V: Lanes>(&self, frame: &[u8], planes: &mut [&mut [f32]; 9], error: &mut [f32]) {
        let n = frame.len();
        let body = n - n % 4;
        for start in (0..body).step_by(4) {
            self.four_pixels::<V>(
                &frame[start..start + 4],
                planes,
                start,
                &mut error[start..start + 4],
            );
        }
        let rest = n - body;
        if rest > 0 {
            let mut values = [0u8; 4];
            values[..rest].copy_from_slice(&frame[body..]);
            let mut padded = [[0.0f32; 4]; 9];
            for (lanes, plane) in padded.iter_mut().zip(planes.iter()) {
                lanes[..rest].copy_from_slice(&plane[body..]);
            }
            let [a, b, c, d, e, f, g, h, i] = &mut padded;
            let mut lanes: [&mut [f32]; 9] = [a, b, c, d, e, f, g, h, i];
            let mut out = [0.0f32; 4];
            self.four_pixels::<V>(&values, &mut lanes, 0, &mut out);
            for (plane, lanes) in planes.iter_mut().zip(&padded) {
                plane[body..].copy_from_slice(&lanes[..rest]);
            }
            error[body..].copy_from_slice(&out[..rest]);
        }
    }

    /// Updates the mixtures of the four pixels from `start` (planes: weights, means and
    /// variances of modes 0..3) with `values`, and writes each pixel's distance to the
    /// background before the update. Branch-free: every decision is a lane mask.
    #[inline(always)]
    fn four_pixels<V: Lanes>(
        &self,
        values: &[u8],
        planes: &mut [&mut [f32]; 9],
        start: usize,
        error: &mut [f32],
    ) {
        let load = |k: usize| V::load(&planes[k][start..]);
        let mut w = [load(0), load(1), load(2)];
        let mut mean = [load(3), load(4), load(5)];
        let mut var = [load(6), load(7), load(8)];
        let x = V::from_bytes(values);
        let (zero, one) = (V::splat(0.0), V::splat(1.0));
        let (alpha, keep) = (V::splat(self.alpha), V::splat(self.keep));

        // Distance to the background: the heaviest modes whose weights before them sum
        // to less than the background ratio. The smallest distance2 / variance is kept as
        // a fraction (cross-multiplied comparisons) to need one division, not three.
        let ratio = V::splat(self.ratio);
        let mut before = zero;
        let (mut best_num, mut best_den) = (one, zero);
        let mut delta = [zero; MODES];
        let mut distance2 = [zero; MODES];
        for k in 0..MODES {
            delta[k] = x - mean[k];
            distance2[k] = delta[k] * delta[k];
            let background = w[k].gt(zero).and(before.lt(ratio));
            let closer = background.and((distance2[k] * best_den).lt(best_num * var[k]));
            best_num = closer.select(distance2[k], best_num);
            best_den = closer.select(var[k], best_den);
            before = before + w[k];
        }
        let known = best_den.gt(zero);
        known
            .select(best_num / known.select(best_den, one), zero)
            .sqrt()
            .store(error);

        // The first mode within Tg standard deviations learns the value; all decay;
        // modes that fall below the pruning threshold are removed.
        let (prune, tg) = (V::splat(self.prune), V::splat(self.tg));
        let (var_min, var_max) = (V::splat(self.var_min), V::splat(self.var_max));
        let mut fitted = V::Mask::none();
        let mut fits = [V::Mask::none(); MODES];
        let mut weight = [zero; MODES];
        let mut fitted_weight = alpha;
        for k in 0..MODES {
            let used = w[k].gt(zero);
            fits[k] = used.and(distance2[k].lt(tg * var[k])).and_not(fitted);
            fitted = fitted.or(fits[k]);
            weight[k] = keep * w[k] + prune + fits[k].select(alpha, zero);
            fitted_weight = fits[k].select(weight[k], fitted_weight);
            w[k] = used.and(weight[k].ge(zero - prune)).select(weight[k], zero);
        }
        // Only the fitted mode learns, at rate alpha / its new weight: one division.
        let rate = alpha / fitted_weight.max(alpha);
        let mut total = zero;
        for k in 0..MODES {
            mean[k] = fits[k].select(mean[k] + rate * delta[k], mean[k]);
            let learned = (var[k] + rate * (distance2[k] - var[k]))
                .max(var_min)
                .min(var_max);
            var[k] = fits[k].select(learned, var[k]);
            total = total + w[k];
        }
        let inv = total
            .gt(zero)
            .select(one / total.gt(zero).select(total, one), zero);
        for weight in &mut w {
            *weight = *weight * inv;
        }

        // No mode fits: a new one takes the first free slot, or replaces the weakest.
        let free0 = w[0].eq(zero);
        let free1 = w[1].eq(zero);
        let slot = [
            free0,
            free1.and_not(free0),
            V::Mask::all().and_not(free0).and_not(free1),
        ];
        let new_weight = free0.select(one, alpha);
        let var_init = V::splat(self.var_init);
        for k in 0..MODES {
            let replace = slot[k].and_not(fitted);
            let decayed = fitted.select(w[k], w[k] * keep);
            w[k] = replace.select(new_weight, decayed);
            mean[k] = replace.select(x, mean[k]);
            var[k] = replace.select(var_init, var[k]);
        }

        // Sort the three modes by weight, heaviest first (a sorting network).
        for (a, b) in [(0, 1), (1, 2), (0, 1)] {
            let swap = w[b].gt(w[a]);
            for quantity in [&mut w, &mut mean, &mut var] {
                let (p, q) = (quantity[a], quantity[b]);
                quantity[a] = swap.select(q, p);
                quantity[b] = swap.select(p, q);
            }
        }
        for k in 0..MODES {
            w[k].store(&mut planes[k][start..]);
            mean[k].store(&mut planes[3 + k][start..]);
            var[k].store(&mut planes[6 + k][start..]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Simd;

    fn run(detector: &mut Gmm, value: u8, error: &mut [f32]) -> bool {
        detector.next_frame_mut().fill(value);
        detector.process(error)
    }

    #[test]
    fn stable_background_gives_no_error_and_a_new_object_stands_out() {
        let mut detector = Gmm::new(4, GmmParams::default(), CpuLevel::detect()).unwrap();
        let mut error = [0.0f32; 4];
        assert!(!run(&mut detector, 100, &mut error));
        for _ in 0..50 {
            assert!(run(&mut detector, 100, &mut error));
            assert!(error.iter().all(|&e| e < 1e-3), "{error:?}");
        }
        // Background variance is var_min (4), so 40 grey levels away is 20 sigmas.
        assert!(run(&mut detector, 140, &mut error));
        assert!(error.iter().all(|&e| (e - 20.0).abs() < 1e-3), "{error:?}");
    }

    #[test]
    fn simd_off_selects_the_portable_kernel_with_the_same_results() {
        let params = GmmParams::default();
        let mut fast = Gmm::new(7, params, CpuLevel::for_config(Simd::Auto)).unwrap();
        let mut portable = Gmm::new(7, params, CpuLevel::for_config(Simd::Off)).unwrap();
        assert_eq!(fast.cpu, CpuLevel::detect());
        assert_eq!(portable.cpu, CpuLevel::Portable);
        let (mut a, mut b) = ([0.0f32; 7], [0.0f32; 7]);
        let mut state = 99u32;
        for _ in 0..300 {
            for (x, y) in fast
                .next_frame_mut()
                .iter_mut()
                .zip(portable.next_frame_mut())
            {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
                (*x, *y) = ((state >> 24) as u8, (state >> 24) as u8);
            }
            fast.process(&mut a);
            portable.process(&mut b);
            assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits));
        }
    }

    #[test]
    fn weights_stay_normalised_and_sorted() {
        let mut detector = Gmm::new(1, GmmParams::default(), CpuLevel::detect()).unwrap();
        let mut error = [0.0f32; 1];
        let mut state = 12345u32;
        for _ in 0..500 {
            state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let value = [20u8, 120, 220][(state >> 16) as usize % 3] + (state >> 28) as u8;
            run(&mut detector, value, &mut error);
            let m = &detector.mixtures;
            let weights: Vec<f32> = (0..MODES).map(|k| m.weight[k][0]).collect();
            let variances: Vec<f32> = (0..MODES).map(|k| m.variance[k][0]).collect();
            let used = weights.iter().filter(|&&w| w > 0.0).count();
            assert!((1..=MODES).contains(&used));
            let total: f32 = weights.iter().sum();
            // As in MOG2, replacing the weakest mode drops its weight until the next
            // normalisation, so the sum may fall a little below 1.
            assert!(total > 0.5 && total < 1.0 + 1e-4, "total {total}");
            for pair in weights.windows(2) {
                assert!(pair[0] >= pair[1]);
            }
            for variance in &variances[..used] {
                assert!((4.0..=75.0).contains(variance));
            }
        }
    }

    #[test]
    fn a_value_seen_often_becomes_background() {
        // Alternating between two grey levels: both become background modes.
        let mut detector = Gmm::new(1, GmmParams::default(), CpuLevel::detect()).unwrap();
        let mut error = [0.0f32; 1];
        for i in 0..200 {
            run(&mut detector, if i % 2 == 0 { 50 } else { 200 }, &mut error);
        }
        run(&mut detector, 50, &mut error);
        assert!(error[0] < 1.0, "{error:?}");
        run(&mut detector, 200, &mut error);
        assert!(error[0] < 1.0, "{error:?}");
        run(&mut detector, 125, &mut error);
        assert!(error[0] > 4.0, "{error:?}");
    }
}
