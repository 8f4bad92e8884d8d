//! Zivkovic's adaptive Gaussian mixture (Z. Zivkovic, "Improved adaptive Gaussian
//! mixture model for background subtraction", ICPR 2004), per pixel on luma, with the
//! update rules and defaults of OpenCV's `BackgroundSubtractorMOG2` (nmixtures = 3,
//! no shadow detection).
//!
//! Instead of MOG2's binary mask, the error map is the distance of the pixel to the
//! background model before the update: the smallest Mahalanobis distance (in standard
//! deviations) to a background mode, i.e. to one of the heaviest modes whose weights
//! sum to `background_ratio`. MOG2's mask is this distance compared with
//! `sqrt(var_threshold)` (up to modes that are matched but not background).

use super::FrameRing;
use crate::status::{try_alloc, Result};

/// Gaussians per pixel.
pub const MODES: usize = 3;

/// Parameters of the mixture; the defaults are OpenCV's.
#[derive(Clone, Copy, Debug)]
pub struct GmmParams {
    /// Frames of history: the learning rate is `1 / min(2 * frames seen, history)`.
    pub history: u32,
    /// Squared Mahalanobis distance under which a pixel is background (Tb, 16).
    pub var_threshold: f32,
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
            var_threshold: 16.0,
            var_threshold_gen: 9.0,
            background_ratio: 0.9,
            var_init: 15.0,
            var_min: 4.0,
            var_max: 75.0,
            complexity_reduction: 0.05,
        }
    }
}

/// One Gaussian of a pixel's mixture.
#[derive(Clone, Copy, Debug, Default)]
struct Mode {
    weight: f32,
    mean: f32,
    variance: f32,
}

/// A pixel's mixture: modes sorted by weight, heaviest first.
#[derive(Clone, Copy, Debug, Default)]
struct Mixture {
    modes: [Mode; MODES],
    used: u8,
}

/// The Gaussian mixture detector.
pub struct Gmm {
    frame: FrameRing,
    mixtures: Vec<Mixture>,
    params: GmmParams,
    frames_seen: u64,
}

impl Gmm {
    /// Reserves one mixture per analysis pixel.
    pub fn new(pixels: usize, params: GmmParams) -> Result<Self> {
        Ok(Self {
            frame: FrameRing::new(pixels, 1)?,
            mixtures: try_alloc(pixels, "gaussian mixtures")?,
            params,
            frames_seen: 0,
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

    /// Writes each pixel's distance to the background and updates the model;
    /// `false` for the first frame, which only initialises it.
    pub fn process(&mut self, error: &mut [f32]) -> bool {
        self.frame.advance();
        self.frames_seen += 1;
        let learning_rate = 1.0 / (2 * self.frames_seen).min(self.params.history as u64) as f32;
        let params = &self.params;
        let frame = self.frame.frame(0);
        for ((e, mixture), &value) in error.iter_mut().zip(&mut self.mixtures).zip(frame) {
            let distance2 = background_distance2(mixture, value as f32, params);
            *e = distance2.sqrt();
            update(mixture, value as f32, learning_rate, params);
        }
        self.frames_seen > 1
    }
}

/// Smallest squared Mahalanobis distance to a background mode (0 for an empty model).
fn background_distance2(mixture: &Mixture, value: f32, params: &GmmParams) -> f32 {
    let mut total_weight = 0.0;
    let mut best = f32::INFINITY;
    for mode in &mixture.modes[..mixture.used as usize] {
        if total_weight >= params.background_ratio {
            break;
        }
        let d = value - mode.mean;
        best = best.min(d * d / mode.variance);
        total_weight += mode.weight;
    }
    if best.is_finite() {
        best
    } else {
        0.0
    }
}

/// MOG2's per-pixel update with learning rate `alpha`.
fn update(mixture: &mut Mixture, value: f32, alpha: f32, params: &GmmParams) {
    let keep = 1.0 - alpha;
    let prune = -alpha * params.complexity_reduction;
    let mut used = mixture.used as usize;
    let mut fits = false;
    let mut total_weight = 0.0;
    let mut mode = 0;
    while mode < used {
        let mut weight = keep * mixture.modes[mode].weight + prune;
        let mut slot = mode;
        if !fits {
            let m = &mut mixture.modes[mode];
            let d = value - m.mean;
            let distance2 = d * d;
            if distance2 < params.var_threshold_gen * m.variance {
                fits = true;
                weight += alpha;
                let k = alpha / weight;
                m.mean += k * d;
                m.variance = (m.variance + k * (distance2 - m.variance))
                    .clamp(params.var_min, params.var_max);
                // Keep the modes sorted by weight: move this one up.
                while slot > 0 && weight >= mixture.modes[slot - 1].weight {
                    mixture.modes.swap(slot, slot - 1);
                    slot -= 1;
                }
            }
        }
        if weight < -prune {
            weight = 0.0;
            used -= 1;
        }
        mixture.modes[slot].weight = weight;
        total_weight += weight;
        mode += 1;
    }
    if total_weight > 0.0 {
        let inv = 1.0 / total_weight;
        for m in &mut mixture.modes[..used] {
            m.weight *= inv;
        }
    }
    if !fits {
        // Replace the weakest mode (or add one) with a new mode at this value.
        let slot = if used == MODES { MODES - 1 } else { used };
        if used < MODES {
            used += 1;
        }
        if used == 1 {
            mixture.modes[slot].weight = 1.0;
        } else {
            // The new mode is always the last one in use; the others make room for it.
            mixture.modes[slot].weight = alpha;
            for m in &mut mixture.modes[..used - 1] {
                m.weight *= keep;
            }
        }
        mixture.modes[slot].mean = value;
        mixture.modes[slot].variance = params.var_init;
        let mut slot = slot;
        while slot > 0 && alpha >= mixture.modes[slot - 1].weight {
            mixture.modes.swap(slot, slot - 1);
            slot -= 1;
        }
    }
    mixture.used = used as u8;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(detector: &mut Gmm, value: u8, error: &mut [f32]) -> bool {
        detector.next_frame_mut().fill(value);
        detector.process(error)
    }

    #[test]
    fn stable_background_gives_no_error_and_a_new_object_stands_out() {
        let mut detector = Gmm::new(4, GmmParams::default()).unwrap();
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
    fn weights_stay_normalised_and_sorted() {
        let mut detector = Gmm::new(1, GmmParams::default()).unwrap();
        let mut error = [0.0f32; 1];
        let mut state = 12345u32;
        for _ in 0..500 {
            state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let value = [20u8, 120, 220][(state >> 16) as usize % 3] + (state >> 28) as u8;
            run(&mut detector, value, &mut error);
            let mixture = &detector.mixtures[0];
            let used = mixture.used as usize;
            assert!((1..=MODES).contains(&used));
            let total: f32 = mixture.modes[..used].iter().map(|m| m.weight).sum();
            // As in MOG2, replacing the weakest mode drops its weight until the next
            // normalisation, so the sum may fall a little below 1.
            assert!(total > 0.5 && total < 1.0 + 1e-4, "total {total}");
            for pair in mixture.modes[..used].windows(2) {
                assert!(pair[0].weight >= pair[1].weight);
            }
            for m in &mixture.modes[..used] {
                assert!(m.variance >= 4.0 && m.variance <= 75.0);
            }
        }
    }

    #[test]
    fn a_value_seen_often_becomes_background() {
        // Alternating between two grey levels: both become background modes.
        let mut detector = Gmm::new(1, GmmParams::default()).unwrap();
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
