//! Fast, branch-free `log2` and `2^x` for the noise remover's log domain and the grid's
//! log-sum-exp: plain arithmetic that vectorises on every target.

/// `log2(x)` for normal positive `x`, accurate to about 1e-7 (branch-free, vectorises).
#[inline]
pub fn fast_log2(x: f32) -> f32 {
    const SQRT2: f32 = core::f32::consts::SQRT_2;
    let bits = x.to_bits();
    let mut exponent = ((bits >> 23) & 0xff) as i32 - 127;
    let mut mantissa = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    // Bring the mantissa into [sqrt(1/2), sqrt(2)).
    let high = mantissa >= SQRT2;
    mantissa = if high { mantissa * 0.5 } else { mantissa };
    exponent += high as i32;
    // ln(m) = 2 atanh(t), t = (m - 1) / (m + 1), |t| < 0.172.
    let t = (mantissa - 1.0) / (mantissa + 1.0);
    let t2 = t * t;
    let series = t * (2.0 + t2 * (2.0 / 3.0 + t2 * (2.0 / 5.0 + t2 * (2.0 / 7.0))));
    exponent as f32 + series * core::f32::consts::LOG2_E
}

/// `2^x`, accurate to about 2e-7 relative; 0 below -126 (branch-free; only SSE2-level
/// operations, so it vectorises on every x86-64 and aarch64).
#[inline]
pub fn fast_exp2(x: f32) -> f32 {
    // Adding 1.5 * 2^23 rounds to the nearest integer, which then sits in the low bits.
    const MAGIC: f32 = 12_582_912.0;
    let clamped = x.clamp(-126.0, 127.0);
    let shifted = clamped + MAGIC;
    let whole = shifted - MAGIC;
    let exponent = (shifted.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    let y = (clamped - whole) * core::f32::consts::LN_2;
    let poly = 1.0
        + y * (1.0
            + y * (0.5
                + y * (1.0 / 6.0 + y * (1.0 / 24.0 + y * (1.0 / 120.0 + y * (1.0 / 720.0))))));
    let scale = f32::from_bits(((exponent + 127) as u32) << 23);
    if x < -126.0 {
        0.0
    } else {
        poly * scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_log2_and_exp2_are_accurate() {
        for i in 1..2000 {
            let x = i as f32 * 0.37e-3 * (i as f32).powi(2);
            assert!(
                (fast_log2(x) - x.log2()).abs() < 3e-6 * x.log2().abs().max(1.0),
                "log2 {x}"
            );
        }
        for i in -1200..1200 {
            let x = i as f32 * 0.1;
            let exact = 2f64.powf(x as f64);
            assert!(
                ((fast_exp2(x) as f64 - exact) / exact).abs() < 1e-6,
                "exp2 {x}"
            );
        }
        assert_eq!(fast_exp2(-200.0), 0.0);
        assert_eq!(fast_exp2(f32::NEG_INFINITY), 0.0);
    }
}
