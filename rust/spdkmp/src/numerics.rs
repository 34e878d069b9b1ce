//! Scalar numerics shared by the GMM (EM) and GMR.

/// $\ln(2\pi)$.
pub(crate) const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// `exp(x)` for `x <= 0`, flushing what would underflow to 0 without libm's slow error path.
#[inline]
pub(crate) fn exp_or_zero(x: f64) -> f64 {
    if x < -708.0 {
        0.0
    } else {
        x.exp()
    }
}

/// Runs `f` with subnormal floats flushed to zero (x86-64: the MXCSR FTZ and DAZ bits, this
/// thread only, restored afterwards; other targets run `f` as it is).
///
/// KMP's kernel $e^{-r\|\xi_i-\xi_j\|^2}$ with a short length scale and the triangular
/// solves against it produce many values below $2.2\cdot10^{-308}$; Intel cores take a
/// microcode assist on each such operand, which made a closed-loop decision 1.8× slower on an
/// AVX-512 Xeon (`benchmarks/bench_replan.py`). Flushing changes results by less than
/// $10^{-300}$ absolute per operation.
#[inline]
pub(crate) fn without_subnormals<T>(f: impl FnOnce() -> T) -> T {
    #[cfg(target_arch = "x86_64")]
    {
        /// Restores the caller's MXCSR even when `f` unwinds.
        struct Restore(u32);
        impl Drop for Restore {
            fn drop(&mut self) {
                set_mxcsr(self.0);
            }
        }
        const FTZ_DAZ: u32 = 0x8040;
        let saved = Restore(mxcsr());
        set_mxcsr(saved.0 | FTZ_DAZ);
        f()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        f()
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(deprecated)] // `_mm_getcsr` is deprecated in favour of inline assembly, same effect
fn mxcsr() -> u32 {
    // SAFETY: reading MXCSR has no preconditions on x86-64 (SSE is part of the base ISA).
    unsafe { std::arch::x86_64::_mm_getcsr() }
}

#[cfg(target_arch = "x86_64")]
#[allow(deprecated)]
fn set_mxcsr(value: u32) {
    // SAFETY: only the FTZ/DAZ bits differ from a value read from MXCSR on this thread; the
    // rounding mode and exception masks the compiler assumes are left as they were.
    unsafe { std::arch::x86_64::_mm_setcsr(value) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subnormals_are_flushed_inside_and_kept_outside() {
        let tiny = std::hint::black_box(1e-300_f64);
        let inside = without_subnormals(|| std::hint::black_box(tiny) * 1e-10);
        let outside = std::hint::black_box(tiny) * 1e-10;
        #[cfg(target_arch = "x86_64")]
        assert_eq!(inside, 0.0);
        #[cfg(not(target_arch = "x86_64"))]
        assert_eq!(inside, outside);
        assert!(outside > 0.0 && outside < f64::MIN_POSITIVE);
    }
}

/// How this process runs the KMP numerics: the instruction set of the kernel loops (`pulp`'s
/// run-time dispatch), the threads faer may use for systems of ≥ 2048 rows, and whether
/// subnormals are flushed (see `numerics::without_subnormals`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NumericsInfo {
    /// `"x86-64-v3 (AVX2, FMA)"` or `"scalar"`.
    pub kernel_simd: &'static str,
    /// Threads of faer's dense algebra (1 in a forked child, see [`crate::Kmp`]).
    pub threads: usize,
    /// True where KMP flushes subnormals to zero (x86-64).
    pub subnormals_flushed: bool,
}

/// See [`NumericsInfo`].
pub fn numerics_info() -> NumericsInfo {
    let kernel_simd = match pulp::Arch::new() {
        pulp::Arch::Scalar => "scalar",
        #[cfg(target_arch = "x86_64")]
        pulp::Arch::V3(_) => "x86-64-v3 (AVX2, FMA)",
        #[allow(unreachable_patterns)]
        _ => "other",
    };
    let threads = crate::kmp::parallel_threads();
    NumericsInfo {
        kernel_simd,
        threads,
        subnormals_flushed: cfg!(target_arch = "x86_64"),
    }
}
