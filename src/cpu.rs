//! The CPU's vector level, the one choice every kernel family follows: detected once
//! when a pipeline is created ([`CpuLevel::for_config`]), lowered by
//! [`crate::config::Simd::Off`] and by the `MROI_CPU_LEVEL` environment variable (for
//! tests and for ruling out a vector-unit fault), and handed to the mixture, the
//! executor and the per-frame stages. Every level gives bit-identical results: the
//! kernels do the same IEEE-754 operations in the same order, only more lanes at once.
//!
//! Which kernels a build has is decided once, in `build.rs`: the `x86_kernels` cfg on
//! x86-64 and `neon_kernels` on aarch64, neither with the `portable` feature (then the
//! only level is [`CpuLevel::Portable`]).

use crate::config::Simd;

/// Whether the CPU has Armv8.2's dot-product extension (`SDOT`; the Xavier's Carmel
/// cores do), as the kernel reports it in `getauxval(AT_HWCAP)` (`HWCAP_ASIMDDP`). At
/// [`CpuLevel::Baseline`] the integer executor then takes its `SDOT` kernel, else its
/// `SMLAL` one; both give the portable code's sums. A read of the process's auxiliary
/// vector: no allocation, no system call.
#[cfg(neon_kernels)]
pub fn has_dotprod() -> bool {
    #[cfg(any(target_os = "linux", target_os = "android"))]
    {
        // SAFETY: getauxval has no preconditions.
        unsafe { libc::getauxval(libc::AT_HWCAP) & libc::HWCAP_ASIMDDP != 0 }
    }
    #[cfg(not(any(target_os = "linux", target_os = "android")))]
    {
        false
    }
}

/// Vector instructions the kernels may use, from the least to the most.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum CpuLevel {
    /// Plain per-lane code only (the compiler vectorises what it can for the target's
    /// baseline): `simd = off`.
    Portable,
    /// The target's baseline vector unit through its intrinsics: SSE2 on x86-64, NEON
    /// on aarch64 (the mixture's four-lane kernel; on aarch64 the integer executor's
    /// `SMLAL` or `SDOT` kernel, [`has_dotprod`]; else the executor's plain code).
    Baseline,
    /// AVX2, 8 lanes (x86-64, detected at run time).
    Avx2,
    /// AVX-512F, 16 lanes (x86-64, detected at run time).
    Avx512,
}

impl CpuLevel {
    /// The highest level this CPU and build have.
    pub fn detect() -> Self {
        #[cfg(x86_kernels)]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return CpuLevel::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return CpuLevel::Avx2;
            }
            CpuLevel::Baseline
        }
        #[cfg(neon_kernels)]
        {
            CpuLevel::Baseline
        }
        #[cfg(not(any(x86_kernels, neon_kernels)))]
        {
            CpuLevel::Portable
        }
    }

    /// This level if the CPU has it, else the highest it has below.
    pub fn available(self) -> Self {
        self.min(Self::detect())
    }

    /// The level a pipeline with this `simd` setting uses: the detected one, lowered to
    /// [`CpuLevel::Portable`] by `Simd::Off` and to at most `MROI_CPU_LEVEL` (`portable`,
    /// `baseline`, `avx2` or `avx512`; other values are ignored) when that is set.
    pub fn for_config(simd: Simd) -> Self {
        let level = match simd {
            Simd::Auto => Self::detect(),
            Simd::Off => CpuLevel::Portable,
        };
        match std::env::var("MROI_CPU_LEVEL")
            .ok()
            .and_then(|v| Self::from_name(&v))
        {
            Some(cap) => level.min(cap),
            None => level,
        }
    }

    /// The level named `portable`, `baseline`, `avx2` or `avx512`.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "portable" => CpuLevel::Portable,
            "baseline" => CpuLevel::Baseline,
            "avx2" => CpuLevel::Avx2,
            "avx512" => CpuLevel::Avx512,
            _ => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_is_portable_and_levels_never_exceed_the_cpu() {
        assert_eq!(CpuLevel::for_config(Simd::Off), CpuLevel::Portable);
        let detected = CpuLevel::detect();
        for level in [
            CpuLevel::Portable,
            CpuLevel::Baseline,
            CpuLevel::Avx2,
            CpuLevel::Avx512,
        ] {
            assert!(level.available() <= detected);
            assert!(level.available() <= level);
        }
        assert_eq!(CpuLevel::from_name("avx2"), Some(CpuLevel::Avx2));
        assert_eq!(CpuLevel::from_name("sse9"), None);
    }
}
