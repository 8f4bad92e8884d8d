//! A four-lane f32 vector for the kernels that the compiler does not vectorise by itself
//! (the Gaussian mixture's per-pixel update). On x86-64 it is SSE2 (part of the
//! baseline, so always present); elsewhere, or with the `portable` cargo feature, it is
//! a plain `[f32; 4]` whose per-lane loops the compiler maps to NEON or scalar code.
//! Both give bit-identical results: every operation is a single IEEE-754 operation per
//! lane (no fused multiply-add, no approximations).

use core::ops::{Add, Div, Mul, Sub};

#[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
mod imp {
    use core::arch::x86_64::*;

    /// Four f32 lanes.
    #[derive(Clone, Copy, Debug)]
    pub struct F4(pub(super) __m128);
    /// Four lane masks (all bits set = true).
    #[derive(Clone, Copy, Debug)]
    pub struct M4(pub(super) __m128);

    // SAFETY (all functions): SSE and SSE2 are part of the x86-64 baseline.
    impl F4 {
        #[inline(always)]
        pub fn splat(v: f32) -> Self {
            Self(unsafe { _mm_set1_ps(v) })
        }
        #[inline(always)]
        pub fn load(s: &[f32]) -> Self {
            assert!(s.len() >= 4);
            Self(unsafe { _mm_loadu_ps(s.as_ptr()) })
        }
        #[inline(always)]
        pub fn store(self, s: &mut [f32]) {
            assert!(s.len() >= 4);
            unsafe { _mm_storeu_ps(s.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        pub fn lane_add(self, o: Self) -> Self {
            Self(unsafe { _mm_add_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn lane_sub(self, o: Self) -> Self {
            Self(unsafe { _mm_sub_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn lane_mul(self, o: Self) -> Self {
            Self(unsafe { _mm_mul_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn lane_div(self, o: Self) -> Self {
            Self(unsafe { _mm_div_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn min(self, o: Self) -> Self {
            Self(unsafe { _mm_min_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn max(self, o: Self) -> Self {
            Self(unsafe { _mm_max_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn sqrt(self) -> Self {
            Self(unsafe { _mm_sqrt_ps(self.0) })
        }
        #[inline(always)]
        pub fn lt(self, o: Self) -> M4 {
            M4(unsafe { _mm_cmplt_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn gt(self, o: Self) -> M4 {
            M4(unsafe { _mm_cmpgt_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn ge(self, o: Self) -> M4 {
            M4(unsafe { _mm_cmpge_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn eq(self, o: Self) -> M4 {
            M4(unsafe { _mm_cmpeq_ps(self.0, o.0) })
        }
    }

    impl M4 {
        #[inline(always)]
        pub fn and(self, o: Self) -> Self {
            Self(unsafe { _mm_and_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn or(self, o: Self) -> Self {
            Self(unsafe { _mm_or_ps(self.0, o.0) })
        }
        #[inline(always)]
        pub fn and_not(self, o: Self) -> Self {
            // self & !o
            Self(unsafe { _mm_andnot_ps(o.0, self.0) })
        }
        #[inline(always)]
        pub fn none() -> Self {
            Self(unsafe { _mm_setzero_ps() })
        }
        #[inline(always)]
        pub fn all() -> Self {
            Self(unsafe { _mm_castsi128_ps(_mm_set1_epi32(-1)) })
        }
        /// `if self { a } else { b }` per lane.
        #[inline(always)]
        pub fn select(self, a: F4, b: F4) -> F4 {
            F4(unsafe { _mm_or_ps(_mm_and_ps(self.0, a.0), _mm_andnot_ps(self.0, b.0)) })
        }
    }
}

#[cfg(not(all(target_arch = "x86_64", not(feature = "portable"))))]
mod imp {
    /// Four f32 lanes.
    #[derive(Clone, Copy, Debug)]
    pub struct F4(pub(super) [f32; 4]);
    /// Four lane masks.
    #[derive(Clone, Copy, Debug)]
    pub struct M4(pub(super) [bool; 4]);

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
        pub fn splat(v: f32) -> Self {
            Self([v; 4])
        }
        #[inline(always)]
        pub fn load(s: &[f32]) -> Self {
            Self([s[0], s[1], s[2], s[3]])
        }
        #[inline(always)]
        pub fn store(self, s: &mut [f32]) {
            s[..4].copy_from_slice(&self.0);
        }
        #[inline(always)]
        pub fn lane_add(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| a + b))
        }
        #[inline(always)]
        pub fn lane_sub(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| a - b))
        }
        #[inline(always)]
        pub fn lane_mul(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| a * b))
        }
        #[inline(always)]
        pub fn lane_div(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| a / b))
        }
        /// As SSE's `minps`: the second operand when the first is not smaller.
        #[inline(always)]
        pub fn min(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| if a < b { a } else { b }))
        }
        /// As SSE's `maxps`: the second operand when the first is not larger.
        #[inline(always)]
        pub fn max(self, o: Self) -> Self {
            Self(map(self.0, o.0, |a, b| if a > b { a } else { b }))
        }
        #[inline(always)]
        pub fn sqrt(self) -> Self {
            Self(self.0.map(f32::sqrt))
        }
        #[inline(always)]
        pub fn lt(self, o: Self) -> M4 {
            M4(test(self.0, o.0, |a, b| a < b))
        }
        #[inline(always)]
        pub fn gt(self, o: Self) -> M4 {
            M4(test(self.0, o.0, |a, b| a > b))
        }
        #[inline(always)]
        pub fn ge(self, o: Self) -> M4 {
            M4(test(self.0, o.0, |a, b| a >= b))
        }
        #[inline(always)]
        pub fn eq(self, o: Self) -> M4 {
            M4(test(self.0, o.0, |a, b| a == b))
        }
    }

    impl M4 {
        #[inline(always)]
        pub fn and(self, o: Self) -> Self {
            Self(core::array::from_fn(|i| self.0[i] & o.0[i]))
        }
        #[inline(always)]
        pub fn or(self, o: Self) -> Self {
            Self(core::array::from_fn(|i| self.0[i] | o.0[i]))
        }
        #[inline(always)]
        pub fn and_not(self, o: Self) -> Self {
            Self(core::array::from_fn(|i| self.0[i] & !o.0[i]))
        }
        #[inline(always)]
        pub fn none() -> Self {
            Self([false; 4])
        }
        #[inline(always)]
        pub fn all() -> Self {
            Self([true; 4])
        }
        #[inline(always)]
        pub fn select(self, a: F4, b: F4) -> F4 {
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

pub use imp::{F4, M4};

impl Add for F4 {
    type Output = F4;
    #[inline(always)]
    fn add(self, o: F4) -> F4 {
        F4::lane_add(self, o)
    }
}
impl Sub for F4 {
    type Output = F4;
    #[inline(always)]
    fn sub(self, o: F4) -> F4 {
        F4::lane_sub(self, o)
    }
}
impl Mul for F4 {
    type Output = F4;
    #[inline(always)]
    fn mul(self, o: F4) -> F4 {
        F4::lane_mul(self, o)
    }
}
impl Div for F4 {
    type Output = F4;
    #[inline(always)]
    fn div(self, o: F4) -> F4 {
        F4::lane_div(self, o)
    }
}

impl F4 {
    /// Four bytes as floats.
    #[inline(always)]
    pub fn from_bytes(b: &[u8]) -> F4 {
        F4::load(&[b[0] as f32, b[1] as f32, b[2] as f32, b[3] as f32])
    }
}

/// Whether this build uses a SIMD instruction set for [`F4`] (false with `portable`).
pub const ENABLED: bool = cfg!(all(target_arch = "x86_64", not(feature = "portable")));

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_compute_ieee_results() {
        let a = F4::load(&[1.0, -2.0, 9.0, 0.5]);
        let b = F4::load(&[3.0, 4.0, 3.0, 0.5]);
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
        mask.select(F4::splat(1.0), F4::splat(0.0)).store(&mut out);
        assert_eq!(out, [1.0, 1.0, 0.0, 0.0]);
        F4::from_bytes(&[0, 7, 255, 128]).store(&mut out);
        assert_eq!(out, [0.0, 7.0, 255.0, 128.0]);
    }
}
