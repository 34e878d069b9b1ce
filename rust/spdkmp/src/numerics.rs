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
