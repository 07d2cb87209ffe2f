//! Gating and re-acceptance of absolute measurements (beyond the paper, which fuses every
//! sample): a landmark fix or a magnetometer heading whose innovation the predicted and the
//! measured uncertainty cannot explain is not used; a disagreement that persists is not locked
//! out forever.
//!
//! The test is the normalised squared innovation `d² = Σ eᵢ² / Sᵢ` (the EKF: the Mahalanobis
//! distance `eᵀ S⁻¹ e` with `S = H·P·Hᵀ + R`; the fusion method: each component's innovation over
//! the sum of the two MSEs) against a χ² quantile at a false-alarm rate of 10⁻⁶ per sample, so
//! a consistent estimator almost never gates good data. If every sample of a sensor has been
//! gated for [`REACCEPT_AFTER_SECS`] (the robot was carried, or the estimate is wrong and the
//! sensor right), the next one is re-accepted: the estimator first adds the squared innovation
//! to its own MSE, so it converges at once instead of creeping towards the sensor.

use crate::Real;

/// χ² with 1 degree of freedom at 1 − 10⁻⁶ (a heading).
pub const CHI2_1DOF: Real = 23.93;
/// χ² with 2 degrees of freedom at 1 − 10⁻⁶ (a landmark's x, y).
pub const CHI2_2DOF: Real = 27.63;
/// χ² with 3 degrees of freedom at 1 − 10⁻⁶ (a field direction).
pub const CHI2_3DOF: Real = 30.66;

/// How much the fusion method's propagated position MSE, Eq. (24), under-estimates the true
/// MSE (about 40× after 100 steps: `docs/equations.md`, test
/// `propagated_position_mse_under_estimates`). Its landmark gate is widened by this factor so
/// that it does not gate good fixes for its own over-confidence; the EKF's is not.
pub const POSITION_MSE_UNDERESTIMATE: Real = 40.0;

/// The accelerometer gates (both estimators) are widened by this factor: the tilt's reported
/// MSE is too small on the simulations of the reproduction too (`docs/reliability.md`), and at
/// χ² alone a few good samples per run are gated. A shock or a bump of several m/s² still is.
pub const TILT_MSE_UNDERESTIMATE: Real = 40.0;

/// After this long with every sample of a sensor gated, the next is re-accepted (s).
pub const REACCEPT_AFTER_SECS: Real = 3.0;

/// What to do with one sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Fuse it.
    Use,
    /// Do not use it.
    Gated,
    /// Fuse it after adding the squared innovation to the estimator's MSE.
    Reaccept,
}

/// The gate of one sensor: when its samples started being gated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Gate {
    gated_since: Option<i64>,
}

impl Gate {
    /// The verdict on a sample at `t_nanos` with normalised squared innovation `d2` against the
    /// quantile `threshold`.
    pub fn check(&mut self, t_nanos: i64, d2: Real, threshold: Real) -> Verdict {
        if d2 <= threshold {
            self.gated_since = None;
            return Verdict::Use;
        }
        let since = *self.gated_since.get_or_insert(t_nanos);
        if (t_nanos - since) as Real * 1e-9 >= REACCEPT_AFTER_SECS {
            self.gated_since = None;
            Verdict::Reaccept
        } else {
            Verdict::Gated
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_outlier_is_gated_and_a_persistent_disagreement_reaccepted() {
        let s = 1_000_000_000;
        let mut g = Gate::default();
        assert_eq!(g.check(0, 1.0, CHI2_2DOF), Verdict::Use);
        assert_eq!(g.check(s, 1e4, CHI2_2DOF), Verdict::Gated);
        assert_eq!(g.check(2 * s, 2.0, CHI2_2DOF), Verdict::Use, "one outlier, then back");
        for k in 3..6 {
            assert_eq!(g.check(k * s, 1e4, CHI2_2DOF), Verdict::Gated, "{k}");
        }
        assert_eq!(g.check(6 * s, 1e4, CHI2_2DOF), Verdict::Reaccept, "3 s of disagreement");
        assert_eq!(g.check(7 * s, 1e4, CHI2_2DOF), Verdict::Gated, "a new episode starts");
    }

    #[test]
    fn the_quantiles_are_those_of_chi_square_at_one_in_a_million() {
        // P(χ²₂ > x) = exp(−x/2); P(χ²₁ > x) = erfc(√(x/2)) ≈ 1e-6 at 23.93.
        assert!((libm::exp(-CHI2_2DOF / 2.0) - 1e-6).abs() < 1e-8);
        assert!((libm::erfc(libm::sqrt(CHI2_1DOF / 2.0)) - 1e-6).abs() < 2e-8);
        // P(χ²₃ > x) = erfc(√(x/2)) + √(2x/π)·exp(−x/2).
        let x = CHI2_3DOF;
        let p3 = libm::erfc(libm::sqrt(x / 2.0))
            + libm::sqrt(2.0 * x / core::f64::consts::PI) * libm::exp(-x / 2.0);
        assert!((p3 - 1e-6).abs() < 2e-8, "{p3}");
    }
}
