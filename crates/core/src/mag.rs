//! Tilt-compensated magnetic heading, Eqs. (45)–(50).

use crate::Real;
use nalgebra::Vector3;

use crate::fusion::{Estimate, wrap_angle};
use crate::math::{atan2, sin_cos, sqrt};

/// Below this squared horizontal field (µT²) the heading is not observable (infinite MSE).
const MIN_H2: Real = 1e-12;

/// The heading (rad) from a magnetometer reading `b_body_ut` (body FRD, µT), tilt-compensated
/// with the roll and pitch estimates (and their MSEs), Eqs. (45)–(50).
///
/// `b_rms_ut` is the RMS noise per magnetometer axis; `declination_rad` is added to the magnetic
/// heading (positive when magnetic north lies east of the map's north), the result wrapped by
/// Eq. (59).
pub fn heading(
    b_body_ut: &Vector3<Real>,
    roll: Estimate,
    pitch: Estimate,
    b_rms_ut: Real,
    declination_rad: Real,
) -> Estimate {
    heading_sc(
        b_body_ut,
        sin_cos(roll.value),
        sin_cos(pitch.value),
        roll.mse,
        pitch.mse,
        b_rms_ut,
        declination_rad,
    )
}

/// [`heading`] with the roll and pitch given as `(sin, cos)` pairs and their MSEs (rad²).
pub fn heading_sc(
    b_body_ut: &Vector3<Real>,
    (sa, ca): (Real, Real),
    (sb, cb): (Real, Real),
    mse_roll_rad2: Real,
    mse_pitch_rad2: Real,
    b_rms_ut: Real,
    declination_rad: Real,
) -> Estimate {
    let (bx, by) = horizontal(b_body_ut, (sa, ca), (sb, cb));
    let gamma = atan2(-by, bx); // Eq. (45)
    let mse = heading_mse_sc(b_body_ut, (sa, ca), (sb, cb), mse_roll_rad2, mse_pitch_rad2, b_rms_ut);
    Estimate::new(wrap_angle(gamma + declination_rad), mse)
}

/// The field's horizontal components `(B_x, B_y)` for roll and pitch given as `(sin, cos)`
/// pairs, Eqs. (46)–(47).
fn horizontal(b: &Vector3<Real>, (sa, ca): (Real, Real), (sb, cb): (Real, Real)) -> (Real, Real) {
    (b.x * cb + b.y * sa * sb + b.z * ca * sb, b.y * ca - b.z * sa)
}

/// The field's dip (rad, positive down) for roll and pitch given as `(sin, cos)` pairs: the
/// angle of the tilt-compensated field below the horizontal.
pub fn dip_sc(b: &Vector3<Real>, (sa, ca): (Real, Real), (sb, cb): (Real, Real)) -> Real {
    let (bx, by) = horizontal(b, (sa, ca), (sb, cb));
    let down = -b.x * sb + (b.y * sa + b.z * ca) * cb;
    atan2(down, sqrt(bx * bx + by * by))
}

/// The MSE of [`heading_sc`]'s heading alone, Eqs. (46)–(50) (rad²).
pub fn heading_mse_sc(
    b_body_ut: &Vector3<Real>,
    (sa, ca): (Real, Real),
    (sb, cb): (Real, Real),
    mse_roll_rad2: Real,
    mse_pitch_rad2: Real,
    b_rms_ut: Real,
) -> Real {
    let (x, y, z) = (b_body_ut.x, b_body_ut.y, b_body_ut.z);
    let (bx, by) = horizontal(b_body_ut, (sa, ca), (sb, cb));
    let n2 = b_rms_ut * b_rms_ut;
    let d_bx_roll = (y * ca - z * sa) * sb;
    let d_bx_pitch = -x * sb + y * sa * cb + z * ca * cb;
    let d_by_roll = y * sa + z * ca;
    let mse_bx = n2 + mse_roll_rad2 * d_bx_roll * d_bx_roll + mse_pitch_rad2 * d_bx_pitch * d_bx_pitch; // Eq. (48)
    let mse_by = n2 + mse_roll_rad2 * d_by_roll * d_by_roll; // Eq. (49)
    let h2 = bx * bx + by * by;
    if h2 < MIN_H2 || !mse_bx.is_finite() || !mse_by.is_finite() {
        Real::INFINITY
    } else {
        (by * by * mse_bx + bx * bx * mse_by) / (h2 * h2) // Eq. (50)
    }
}

/// The Earth field in world NED (µT) for a total intensity and an inclination (dip, positive
/// downwards, as in the northern hemisphere), referred to magnetic north.
pub fn earth_field_ned_ut(total_ut: Real, inclination_rad: Real) -> Vector3<Real> {
    let (s, c) = sin_cos(inclination_rad);
    Vector3::new(total_ut * c, 0.0, total_ut * s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::angle_diff;
    use crate::pose::{Euler, rotation_from_euler};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn reading(e: Euler) -> Vector3<f64> {
        rotation_from_euler(e).transpose() * earth_field_ned_ut(49.0, 65f64.to_radians())
    }

    #[test]
    fn heading_does_not_change_with_roll_and_pitch() {
        for yaw in [-3.0, -1.0, 0.0, 0.7, 2.9] {
            for (roll, pitch) in [(0.0, 0.0), (0.3, 0.0), (0.0, -0.4), (0.5, 0.5), (-0.6, 0.2)] {
                let e = Euler::new(roll, pitch, yaw);
                let h = heading(&reading(e), Estimate::new(roll, 0.0), Estimate::new(pitch, 0.0), 2.0, 0.0);
                assert!(angle_diff(h.value, yaw).abs() < 1e-12, "{e:?} → {}", h.value);
            }
        }
    }

    #[test]
    fn turning_right_increases_the_heading_and_declination_adds() {
        let h1 = heading(
            &reading(Euler::new(0.0, 0.0, 0.1)),
            Estimate::new(0.0, 0.0),
            Estimate::new(0.0, 0.0),
            2.0,
            0.0,
        );
        let h2 = heading(
            &reading(Euler::new(0.0, 0.0, 0.2)),
            Estimate::new(0.0, 0.0),
            Estimate::new(0.0, 0.0),
            2.0,
            0.05,
        );
        assert!((h1.value - 0.1).abs() < 1e-12 && (h2.value - 0.25).abs() < 1e-12);
    }

    #[test]
    fn vertical_field_gives_no_heading() {
        let h = heading(
            &Vector3::new(0.0, 0.0, 45.0),
            Estimate::new(0.0, 0.0),
            Estimate::new(0.0, 0.0),
            2.0,
            0.0,
        );
        assert!(h.mse.is_infinite() && h.value.is_finite());
    }

    /// Eqs. (48)–(50) against Monte Carlo: noise on each axis and on the roll and pitch used.
    #[test]
    fn heading_mse_against_monte_carlo() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let e = Euler::new(0.3, -0.25, 1.1);
        let b = reading(e);
        let (sr, sp, sb) = (0.01, 0.02, 2.0);
        let pred =
            heading(&b, Estimate::new(e.roll_rad, sr * sr), Estimate::new(e.pitch_rad, sp * sp), sb, 0.0);
        let n = 100_000;
        let mut acc = 0.0;
        for _ in 0..n {
            let bp = b + Vector3::from_fn(|_, _| sb * normal.sample(&mut rng));
            let r = Estimate::new(e.roll_rad + sr * normal.sample(&mut rng), 0.0);
            let p = Estimate::new(e.pitch_rad + sp * normal.sample(&mut rng), 0.0);
            acc += angle_diff(heading(&bp, r, p, sb, 0.0).value, e.yaw_rad).powi(2);
        }
        let mc = acc / f64::from(n);
        assert!((mc / pred.mse - 1.0).abs() < 0.04, "MC {mc} vs Eq. (50) {}", pred.mse);
    }
}
