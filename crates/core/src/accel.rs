//! Roll and pitch from the accelerometer, Eqs. (35)–(44), with the robot's own acceleration
//! from odometry removed, Eqs. (64)–(66).
//!
//! The accelerometer reads the specific force `a' = −g' + a'_robot + noise` (Eq. (35)), body
//! FRD: a level robot at rest reads `[0, 0, −9.81]` m/s².

use crate::Real;
use nalgebra::Vector3;

use crate::fusion::Estimate;
use crate::math::{atan2, atan2_near, sqrt};
use crate::pose::{Euler, SinCos};

/// Below this squared norm (m²/s⁴) of the gravity estimate (|g'| < 1 mm/s², free fall or a dead
/// sensor) the tilt is not observable: the estimates get an infinite MSE.
const MIN_G2: Real = 1e-6;

/// Roll and pitch (rad) of the gravity direction `g'` in body axes, Eqs. (36)–(37).
pub fn tilt_from_gravity(g: &Vector3<Real>) -> (Real, Real) {
    let roll = atan2(g.y, g.z); // Eq. (36)
    let pitch = atan2(-g.x, sqrt(g.y * g.y + g.z * g.z)); // Eq. (37)
    (roll, pitch)
}

/// A roll and pitch near which the accelerometer's are expected, with their sines and cosines
/// (the previous step's attitude): [`tilt_from_gravity_near`] reads the angles as small
/// differences from them, at a fraction of the cost of `atan2`.
#[derive(Clone, Copy, Debug)]
pub struct TiltNear<'a> {
    /// The angles (only roll and pitch are read).
    pub angles: Euler,
    /// Their sines and cosines.
    pub sc: &'a SinCos,
}

/// [`tilt_from_gravity`] read near `near` ([`crate::math::atan2_near`]): the same angles to a
/// few ulp; without `near`, [`tilt_from_gravity`] itself.
pub fn tilt_from_gravity_near(g: &Vector3<Real>, near: Option<TiltNear<'_>>) -> (Real, Real) {
    let Some(n) = near else { return tilt_from_gravity(g) };
    let roll = atan2_near(g.y, g.z, n.angles.roll_rad, n.sc.roll); // Eq. (36)
    let pitch = atan2_near(-g.x, sqrt(g.y * g.y + g.z * g.z), n.angles.pitch_rad, n.sc.pitch); // Eq. (37)
    (roll, pitch)
}

/// The MSE of roll and pitch from the per-axis MSE of `g'`, Eqs. (43)–(44) (rad²).
pub fn tilt_mse(g: &Vector3<Real>, mse_g: &Vector3<Real>) -> (Real, Real) {
    let (gx2, gy2, gz2) = (g.x * g.x, g.y * g.y, g.z * g.z);
    let r2 = gy2 + gz2;
    let n2 = gx2 + r2;
    if r2 < MIN_G2 || n2 < MIN_G2 {
        return (Real::INFINITY, Real::INFINITY);
    }
    let roll = (gz2 * mse_g.y + gy2 * mse_g.z) / (r2 * r2); // Eq. (43)
    let pitch = (r2 * mse_g.x + (gx2 / r2) * (gy2 * mse_g.y + gz2 * mse_g.z)) / (n2 * n2); // Eq. (44)
    (roll, pitch)
}

/// Roll and pitch ignoring the own acceleration, Eqs. (38) and (40)–(44): `g'_a = −a'`, with the
/// per-axis MSE of `g'_a` given by the noise `a_rms` and an assumed magnitude of the own
/// acceleration along x (`a_fwd`) and y (`a_rad`), Eqs. (40)–(42).
pub fn tilt_ignoring_own_accel(
    specific_force_m_per_s2: &Vector3<Real>,
    a_rms_m_per_s2: Real,
    a_fwd_m_per_s2: Real,
    a_rad_m_per_s2: Real,
    near: Option<TiltNear<'_>>,
) -> (Estimate, Estimate) {
    let g = -specific_force_m_per_s2; // Eq. (38)
    let n2 = a_rms_m_per_s2 * a_rms_m_per_s2;
    let mse_g = Vector3::new(
        a_fwd_m_per_s2 * a_fwd_m_per_s2 + n2, // Eq. (40)
        a_rad_m_per_s2 * a_rad_m_per_s2 + n2, // Eq. (41)
        n2,                                   // Eq. (42)
    );
    tilt_estimates(&g, &mse_g, near)
}

/// Roll and pitch of `g` (Eqs. (36)–(37)) with their MSEs from the per-axis MSE (43)–(44).
fn tilt_estimates(
    g: &Vector3<Real>,
    mse_g: &Vector3<Real>,
    near: Option<TiltNear<'_>>,
) -> (Estimate, Estimate) {
    let (roll, pitch) = tilt_from_gravity_near(g, near);
    let (mr, mp) = tilt_mse(g, mse_g);
    (Estimate::new(roll, mr), Estimate::new(pitch, mp))
}

/// Roll and pitch without odometry, weighted by how far the reading's norm is from gravity:
/// Eqs. (38) and (43)–(44) with the per-axis MSE of Eqs. (40)–(42) extended by the deviation
/// `d = |a'| − g`, a measured lower bound on the own acceleration of this sample:
/// `MSE(g'x) = MSE(g'y) = a_RMS² + bound² + d²`, `MSE(g'z) = a_RMS² + d²`. At rest `d ≈ 0` and
/// this is (40)–(42); under a shock or a sharp turn the accelerometer loses its weight.
pub fn tilt_weighted_by_norm(
    specific_force_m_per_s2: &Vector3<Real>,
    a_rms_m_per_s2: Real,
    own_accel_bound_m_per_s2: Real,
    gravity_m_per_s2: Real,
    near: Option<TiltNear<'_>>,
) -> (Estimate, Estimate) {
    let g = -specific_force_m_per_s2;
    let d = g.norm() - gravity_m_per_s2;
    let (n2, b2, d2) =
        (a_rms_m_per_s2 * a_rms_m_per_s2, own_accel_bound_m_per_s2 * own_accel_bound_m_per_s2, d * d);
    let mse_g = Vector3::new(n2 + b2 + d2, n2 + b2 + d2, n2 + d2);
    tilt_estimates(&g, &mse_g, near)
}

/// Roll and pitch with the own acceleration `[a_fwd, a_rad, 0]` from odometry removed,
/// Eqs. (64)–(66): `g'_ao = −(a' − [a_fwd, a_rad, 0])`.
pub fn tilt_with_own_accel(
    specific_force_m_per_s2: &Vector3<Real>,
    own_accel_body_m_per_s2: &Vector3<Real>,
    a_rms_m_per_s2: Real,
    near: Option<TiltNear<'_>>,
) -> (Estimate, Estimate) {
    let g = -(specific_force_m_per_s2 - own_accel_body_m_per_s2); // Eq. (64)
    let (roll, pitch) = tilt_from_gravity_near(&g, near);
    let r2 = g.y * g.y + g.z * g.z;
    let n2 = r2 + g.x * g.x;
    let a2 = a_rms_m_per_s2 * a_rms_m_per_s2;
    let mse_roll = if r2 < MIN_G2 { Real::INFINITY } else { a2 / r2 }; // Eq. (65)
    let mse_pitch = if n2 < MIN_G2 { Real::INFINITY } else { a2 / n2 }; // Eq. (66)
    (Estimate::new(roll, mse_roll), Estimate::new(pitch, mse_pitch))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::rotation_from_euler;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    const G: f64 = 9.81;

    /// Specific force of a robot at rest with attitude `e` (Eq. (35) without noise).
    fn at_rest(e: Euler) -> Vector3<f64> {
        -(rotation_from_euler(e).transpose() * Vector3::new(0.0, 0.0, G))
    }

    #[test]
    fn level_static_imu_gives_zero_tilt() {
        let (r, p) = tilt_ignoring_own_accel(&Vector3::new(0.0, 0.0, -G), 0.11, 0.0, 0.0, None);
        assert_eq!((r.value, p.value), (0.0, 0.0));
        // Eq. (65)–(66) at rest: MSE = a_rms²/g².
        let (r, p) = tilt_with_own_accel(&Vector3::new(0.0, 0.0, -G), &Vector3::zeros(), 0.11, None);
        assert!((r.mse - (0.11f64 / G).powi(2)).abs() < 1e-15 && (p.mse - r.mse).abs() < 1e-15);
    }

    #[test]
    fn the_tilt_read_near_a_reference_is_the_tilt() {
        for (e, d) in [
            (Euler::new(0.3, -0.2, 1.0), 0.01),
            (Euler::new(-2.9, 0.7, 0.0), -0.05),
            (Euler::new(0.1, 0.1, 0.0), 1.5),
        ] {
            let g = -at_rest(e);
            let near = Euler::new(e.roll_rad + d, e.pitch_rad - d, 0.0);
            let sc = SinCos::of(near);
            let (r, p) = tilt_from_gravity_near(&g, Some(TiltNear { angles: near, sc: &sc }));
            let (r0, p0) = tilt_from_gravity(&g);
            assert!((r - r0).abs() < 1e-14 && (p - p0).abs() < 1e-14, "{e:?} {d}: {r} {p} vs {r0} {p0}");
            assert!((r - e.roll_rad).abs() < 1e-12 && (p - e.pitch_rad).abs() < 1e-12);
        }
    }

    #[test]
    fn known_tilt_is_recovered() {
        for (roll, pitch) in [(0.3, -0.2), (-0.5, 0.52), (0.0, 0.2), (1.0, -1.2)] {
            let e = Euler::new(roll, pitch, 2.0);
            let (r, p) = tilt_with_own_accel(&at_rest(e), &Vector3::zeros(), 0.11, None);
            assert!((r.value - roll).abs() < 1e-12 && (p.value - pitch).abs() < 1e-12);
        }
    }

    #[test]
    fn own_acceleration_is_removed() {
        let e = Euler::new(0.1, -0.3, 0.0);
        let own = Vector3::new(0.4, -0.7, 0.0);
        let a = at_rest(e) + own;
        let (r, p) = tilt_with_own_accel(&a, &own, 0.11, None);
        assert!((r.value - 0.1).abs() < 1e-12 && (p.value + 0.3).abs() < 1e-12);
        let (r0, _) = tilt_ignoring_own_accel(&a, 0.11, 0.0, 0.0, None);
        assert!((r0.value - 0.1).abs() > 0.05, "own acceleration must bias the naive tilt");
    }

    #[test]
    fn norm_weighting_distrusts_a_shock_and_matches_eqs_40_42_at_rest() {
        let a = at_rest(Euler::new(0.2, -0.1, 0.0));
        let (r0, p0) = tilt_ignoring_own_accel(&a, 0.11, 0.5, 0.5, None);
        let (r1, p1) = tilt_weighted_by_norm(&a, 0.11, 0.5, G, None);
        // At rest (|a| = g) the z-axis MSE differs only by the bound: close to (40)–(42).
        assert!((r1.value - r0.value).abs() < 1e-12 && (p1.mse / p0.mse - 1.0).abs() < 0.05);
        let shock = a * 3.0;
        let (r2, p2) = tilt_weighted_by_norm(&shock, 0.11, 0.5, G, None);
        assert!(r2.mse > 50.0 * r1.mse && p2.mse > 50.0 * p1.mse, "{r2:?} {p2:?}");
    }

    #[test]
    fn zero_reading_is_uninformative_not_nan() {
        let (r, p) = tilt_with_own_accel(&Vector3::zeros(), &Vector3::zeros(), 0.11, None);
        assert!(r.mse.is_infinite() && p.mse.is_infinite());
        assert!(r.value.is_finite() && p.value.is_finite());
        let (r, p) = tilt_ignoring_own_accel(&Vector3::zeros(), 0.11, 0.0, 0.0, None);
        assert!(r.mse.is_infinite() && p.mse.is_infinite());
    }

    /// Eqs. (43)–(44) against Monte Carlo with per-axis noise of different sizes.
    #[test]
    fn tilt_mse_against_monte_carlo() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let e = Euler::new(0.4, -0.5, 0.0);
        let g = -at_rest(e);
        let sd = Vector3::new(0.3, 0.2, 0.11);
        let (pr, pp) = tilt_mse(&g, &sd.component_mul(&sd));
        let n = 100_000;
        let (mut sr, mut sp) = (0.0, 0.0);
        for _ in 0..n {
            let gp = g + Vector3::from_fn(|i, _| sd[i] * normal.sample(&mut rng));
            let (r, p) = tilt_from_gravity(&gp);
            sr += (r - 0.4f64).powi(2);
            sp += (p + 0.5f64).powi(2);
        }
        let nf = f64::from(n);
        assert!((sr / nf / pr - 1.0).abs() < 0.03, "roll {} vs {pr}", sr / nf);
        assert!((sp / nf / pp - 1.0).abs() < 0.03, "pitch {} vs {pp}", sp / nf);
    }
}
