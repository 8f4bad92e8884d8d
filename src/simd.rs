//! A four-lane f32 vector for the kernels that the compiler does not vectorise by itself
//! (the Gaussian mixture's per-pixel update), behind the [`Lanes`] trait with three
//! implementations: `sse::F4` on x86-64 (SSE2 is part of its baseline), `neon::F4` on
//! aarch64 (NEON is part of its baseline), and [`portable::F4`], a plain `[f32; 4]` with
//! per-lane loops, on every target. Kernels are generic over [`Lanes`]; which one runs
//! is chosen per context at run time ([`crate::cpu::CpuLevel`]: the baseline level and
//! above take the intrinsics), and all give bit-identical results: every operation is a
//! single IEEE-754 operation per lane (no fused multiply-add, no approximations), with
//! SSE's semantics for `min` and `max`.

use core::ops::{Add, Div, Mul, Sub};

/// Four f32 lanes.
pub trait Lanes:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    /// Lane masks of this vector type.
    type Mask: Mask<Self>;
    /// All four lanes `v`.
    fn splat(v: f32) -> Self;
    /// The first four values of `s`.
    fn load(s: &[f32]) -> Self;
    /// Writes the lanes to the first four values of `s`.
    fn store(self, s: &mut [f32]);
    /// Per lane: `o` unless `self < o` (SSE's `minps`).
    fn min(self, o: Self) -> Self;
    /// Per lane: `o` unless `self > o` (SSE's `maxps`).
    fn max(self, o: Self) -> Self;
    /// Per-lane square root.
    fn sqrt(self) -> Self;
    /// `self < o` per lane.
    fn lt(self, o: Self) -> Self::Mask;
    /// `self > o` per lane.
    fn gt(self, o: Self) -> Self::Mask;
    /// `self >= o` per lane.
    fn ge(self, o: Self) -> Self::Mask;
    /// `self == o` per lane.
    fn eq(self, o: Self) -> Self::Mask;
    /// The first four bytes of `b` as floats.
    #[inline(always)]
    fn from_bytes(b: &[u8]) -> Self {
        Self::load(&[b[0] as f32, b[1] as f32, b[2] as f32, b[3] as f32])
    }
}

/// Four lane masks of the vector type `V`.
pub trait Mask<V>: Copy {
    /// Both.
    fn and(self, o: Self) -> Self;
    /// Either.
    fn or(self, o: Self) -> Self;
    /// `self && !o`.
    fn and_not(self, o: Self) -> Self;
    /// No lane.
    fn none() -> Self;
    /// Every lane.
    fn all() -> Self;
    /// `if self { a } else { b }` per lane.
    fn select(self, a: V, b: V) -> V;
}

/// Implements the arithmetic operators of a vector type through its `lane_*` functions.
macro_rules! operators {
    ($t:ty) => {
        impl Add for $t {
            type Output = $t;
            #[inline(always)]
            fn add(self, o: $t) -> $t {
                self.lane_add(o)
            }
        }
        impl Sub for $t {
            type Output = $t;
            #[inline(always)]
            fn sub(self, o: $t) -> $t {
                self.lane_sub(o)
            }
        }
        impl Mul for $t {
            type Output = $t;
            #[inline(always)]
            fn mul(self, o: $t) -> $t {
                self.lane_mul(o)
            }
        }
        impl Div for $t {
            type Output = $t;
            #[inline(always)]
            fn div(self, o: $t) -> $t {
                self.lane_div(o)
            }
        }
    };
}

/// SSE2 lanes (x86-64 only).
#[cfg(x86_kernels)]
pub mod sse {
    use super::*;
    use core::arch::x86_64::*;

    /// Four f32 lanes in an SSE register.
    #[derive(Clone, Copy, Debug)]
    pub struct F4(__m128);
    /// Four lane masks (all bits set = true).
    #[derive(Clone, Copy, Debug)]
    pub struct M4(__m128);

    // SAFETY (every `unsafe` below): SSE and SSE2 are part of the x86-64 baseline.
    impl F4 {
        #[inline(always)]
        fn lane_add(self, o: Self) -> Self {
            Self(unsafe { _mm_add_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn lane_sub(self, o: Self) -> Self {
            Self(unsafe { _mm_sub_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn lane_mul(self, o: Self) -> Self {
            Self(unsafe { _mm_mul_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn lane_div(self, o: Self) -> Self {
            Self(unsafe { _mm_div_ps(self.0, o.0) })
        }
    }
    operators!(F4);

    impl Lanes for F4 {
        type Mask = M4;
        #[inline(always)]
        fn splat(v: f32) -> Self {
            Self(unsafe { _mm_set1_ps(v) })
        }
        #[inline(always)]
        fn load(s: &[f32]) -> Self {
            assert!(s.len() >= 4);
            Self(unsafe { _mm_loadu_ps(s.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, s: &mut [f32]) {
            assert!(s.len() >= 4);
            unsafe { _mm_storeu_ps(s.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            Self(unsafe { _mm_min_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            Self(unsafe { _mm_max_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            Self(unsafe { _mm_sqrt_ps(self.0) })
        }
        #[inline(always)]
        fn lt(self, o: Self) -> M4 {
            M4(unsafe { _mm_cmplt_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn gt(self, o: Self) -> M4 {
            M4(unsafe { _mm_cmpgt_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn ge(self, o: Self) -> M4 {
            M4(unsafe { _mm_cmpge_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn eq(self, o: Self) -> M4 {
            M4(unsafe { _mm_cmpeq_ps(self.0, o.0) })
        }
    }

    impl Mask<F4> for M4 {
        #[inline(always)]
        fn and(self, o: Self) -> Self {
            Self(unsafe { _mm_and_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn or(self, o: Self) -> Self {
            Self(unsafe { _mm_or_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn and_not(self, o: Self) -> Self {
            Self(unsafe { _mm_andnot_ps(o.0, self.0) })
        }
        #[inline(always)]
        fn none() -> Self {
            Self(unsafe { _mm_setzero_ps() })
        }
        #[inline(always)]
        fn all() -> Self {
            Self(unsafe { _mm_castsi128_ps(_mm_set1_epi32(-1)) })
        }
        #[inline(always)]
        fn select(self, a: F4, b: F4) -> F4 {
            F4(unsafe { _mm_or_ps(_mm_and_ps(self.0, a.0), _mm_andnot_ps(self.0, b.0)) })
        }
    }
}

/// NEON lanes (aarch64 only: NEON is part of its baseline). The same IEEE-754 operation
/// per lane as SSE (FDIV and FSQRT are correctly rounded, no fused multiply-add), and
/// `min`/`max` written as SSE defines them (the second operand unless the comparison
/// holds), not as NEON's `fmin`/`fmax`, which treat NaN and signed zeros otherwise.
#[cfg(neon_kernels)]
pub mod neon {
    use super::*;
    use core::arch::aarch64::*;

    /// Four f32 lanes in a NEON register.
    #[derive(Clone, Copy, Debug)]
    pub struct F4(float32x4_t);
    /// Four lane masks (all bits set = true).
    #[derive(Clone, Copy, Debug)]
    pub struct M4(uint32x4_t);

    // SAFETY (every `unsafe` below): NEON is part of the aarch64 baseline; loads and
    // stores are preceded by a length check.
    impl F4 {
        #[inline(always)]
        fn lane_add(self, o: Self) -> Self {
            Self(unsafe { vaddq_f32(self.0, o.0) })
        }
        #[inline(always)]
        fn lane_sub(self, o: Self) -> Self {
            Self(unsafe { vsubq_f32(self.0, o.0) })
        }
        #[inline(always)]
        fn lane_mul(self, o: Self) -> Self {
            Self(unsafe { vmulq_f32(self.0, o.0) })
        }
        #[inline(always)]
        fn lane_div(self, o: Self) -> Self {
            Self(unsafe { vdivq_f32(self.0, o.0) })
        }
    }
    operators!(F4);

    impl Lanes for F4 {
        type Mask = M4;
        #[inline(always)]
        fn splat(v: f32) -> Self {
            Self(unsafe { vdupq_n_f32(v) })
        }
        #[inline(always)]
        fn load(s: &[f32]) -> Self {
            assert!(s.len() >= 4);
            Self(unsafe { vld1q_f32(s.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, s: &mut [f32]) {
            assert!(s.len() >= 4);
            unsafe { vst1q_f32(s.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            Self(unsafe { vbslq_f32(vcltq_f32(self.0, o.0), self.0, o.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            Self(unsafe { vbslq_f32(vcgtq_f32(self.0, o.0), self.0, o.0) })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            Self(unsafe { vsqrtq_f32(self.0) })
        }
        #[inline(always)]
        fn lt(self, o: Self) -> M4 {
            M4(unsafe { vcltq_f32(self.0, o.0) })
        }
        #[inline(always)]
        fn gt(self, o: Self) -> M4 {
            M4(unsafe { vcgtq_f32(self.0, o.0) })
        }
        #[inline(always)]
        fn ge(self, o: Self) -> M4 {
            M4(unsafe { vcgeq_f32(self.0, o.0) })
        }
        #[inline(always)]
        fn eq(self, o: Self) -> M4 {
            M4(unsafe { vceqq_f32(self.0, o.0) })
        }
    }

    impl Mask<F4> for M4 {
        #[inline(always)]
        fn and(self, o: Self) -> Self {
            Self(unsafe { vandq_u32(self.0, o.0) })
        }
        #[inline(always)]
        fn or(self, o: Self) -> Self {
            Self(unsafe { vorrq_u32(self.0, o.0) })
        }
        #[inline(always)]
        fn and_not(self, o: Self) -> Self {
            Self(unsafe { vbicq_u32(self.0, o.0) })
        }
        #[inline(always)]
        fn none() -> Self {
            Self(unsafe { vdupq_n_u32(0) })
        }
        #[inline(always)]
        fn all() -> Self {
            Self(unsafe { vdupq_n_u32(u32::MAX) })
        }
        #[inline(always)]
        fn select(self, a: F4, b: F4) -> F4 {
            F4(unsafe { vbslq_f32(self.0, a.0, b.0) })
        }
    }
}

/// Portable lanes: plain arrays, on every target.
pub mod portable {
    use super::*;

    /// Four f32 lanes.
    #[derive(Clone, Copy, Debug)]
    pub struct F4([f32; 4]);
    /// Four lane masks.
    #[derive(Clone, Copy, Debug)]
    pub struct M4([bool; 4]);

    #[inline(always)]
    fn map(a: [f32; 4], b: [f32; 4], f: impl Fn(f32, f32) -> f32) -> [f32; 4] {
        [f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])]
    }
    #[inline(always)]
    fn test(a: [f32; 4], b: [f32; 4], f: impl Fn(f32, f32) -> bool) -> [bool; 4] {
        [f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])]
    }

    impl F4 {
        #[inline(always)]
        fn lane_add(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| a + b))
        }
        #[inline(always)]
        fn lane_sub(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| a - b))
        }
        #[inline(always)]
        fn lane_mul(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| a * b))
        }
        #[inline(always)]
        fn lane_div(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| a / b))
        }
    }
    operators!(F4);

    impl Lanes for F4 {
        type Mask = M4;
        #[inline(always)]
        fn splat(v: f32) -> Self {
            Self([v; 4])
        }
        #[inline(always)]
        fn load(s: &[f32]) -> Self {
            Self([s[0], s[1], s[2], s[3]])
        }
        #[inline(always)]
        fn store(self, s: &mut [f32]) {
            s[..4].copy_from_slice(&self.0);
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| if a < b { a } else { b }))
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| if a > b { a } else { b }))
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            Self(self.0.map(f32::sqrt))
        }
        #[inline(always)]
        fn lt(self, o: Self) -> M4 {
            M4(test(self.0, o.0, |a, b| a < b))
        }
        #[inline(always)]
        fn gt(self, o: Self) -> M4 {
            M4(test(self.0, o.0, |a, b| a > b))
        }
        #[inline(always)]
        fn ge(self, o: Self) -> M4 {
            M4(test(self.0, o.0, |a, b| a >= b))
        }
        #[inline(always)]
        fn eq(self, o: Self) -> M4 {
            M4(test(self.0, o.0, |a, b| a == b))
        }
    }

    impl Mask<F4> for M4 {
        #[inline(always)]
        fn and(self, o: Self) -> Self {
            Self(core::array::from_fn(|i| self.0[i] & o.0[i]))
        }
        #[inline(always)]
        fn or(self, o: Self) -> Self {
            Self(core::array::from_fn(|i| self.0[i] | o.0[i]))
        }
        #[inline(always)]
        fn and_not(self, o: Self) -> Self {
            Self(core::array::from_fn(|i| self.0[i] & !o.0[i]))
        }
        #[inline(always)]
        fn none() -> Self {
            Self([false; 4])
        }
        #[inline(always)]
        fn all() -> Self {
            Self([true; 4])
        }
        #[inline(always)]
        fn select(self, a: F4, b: F4) -> F4 {
            F4(core::array::from_fn(|i| {
                if self.0[i] {
                    a.0[i]
                } else {
                    b.0[i]
                }
            }))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lanes_compute_ieee_results<V: Lanes>() {
        let a = V::load(&[1.0, -2.0, 9.0, 0.5]);
        let b = V::load(&[3.0, 4.0, 3.0, 0.5]);
        let mut out = [0.0f32; 4];
        (a + b).store(&mut out);
        assert_eq!(out, [4.0, 2.0, 12.0, 1.0]);
        (a / b).store(&mut out);
        assert_eq!(out, [1.0 / 3.0, -0.5, 3.0, 1.0]);
        a.min(b).store(&mut out);
        assert_eq!(out, [1.0, -2.0, 3.0, 0.5]);
        b.sqrt().store(&mut out);
        assert_eq!(out, [3f32.sqrt(), 2.0, 3f32.sqrt(), 0.5f32.sqrt()]);
        let mask = a.lt(b).and_not(a.eq(b));
        mask.select(V::splat(1.0), V::splat(0.0)).store(&mut out);
        assert_eq!(out, [1.0, 1.0, 0.0, 0.0]);
        V::from_bytes(&[0, 7, 255, 128]).store(&mut out);
        assert_eq!(out, [0.0, 7.0, 255.0, 128.0]);
        // min/max with NaN take the second operand, as SSE does.
        let nan = V::splat(f32::NAN);
        nan.min(b).store(&mut out);
        assert_eq!(out, [3.0, 4.0, 3.0, 0.5]);
        nan.max(b).store(&mut out);
        assert_eq!(out, [3.0, 4.0, 3.0, 0.5]);
    }

    #[test]
    fn portable_lanes_compute_ieee_results() {
        lanes_compute_ieee_results::<portable::F4>();
    }

    #[cfg(x86_kernels)]
    #[test]
    fn sse_lanes_compute_ieee_results() {
        lanes_compute_ieee_results::<sse::F4>();
    }

    #[cfg(neon_kernels)]
    #[test]
    fn neon_lanes_compute_ieee_results() {
        lanes_compute_ieee_results::<neon::F4>();
    }
}
