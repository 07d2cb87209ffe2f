//! ROS conventions ↔ locfuse conventions, in one place.
//!
//! ROS (REP 103, REP 105) uses an **ENU** world (x east, y north, z up; `odom` and `map` are
//! "ENU-like": x forward at the start, y left, z up), a **FLU** body (`base_link`: x forward,
//! y left, z up) and unit quaternions stored `(x, y, z, w)`. locfuse uses a **NED** world and a
//! **FRD** body (crate docs). Both pairs are right-handed, so each change is a proper rotation:
//!
//! ```text
//! ned_from_enu = [0 1 0; 1 0 0; 0 0 −1]   (an involution: enu_from_ned is the same matrix)
//! frd_from_flu = [1 0 0; 0 −1 0; 0 0 −1]  (a turn by π about x; also an involution)
//! R_ned_from_frd = ned_from_enu · R_enu_from_flu · flu_from_frd
//! ```
//!
//! A vector keeps its meaning (a specific force, an angular rate, a field) and only changes
//! axes, so ROS's IMU `linear_acceleration` (+g up at rest) becomes locfuse's `−g` along the
//! down axis, and a positive ROS yaw rate (counter-clockwise, to the left) a negative FRD one.
//!
//! Sensor mounts: a ROS static transform `base_link → imu_link` is the rotation
//! `R_flu_from_imu`; the mount locfuse wants (`body_from_imu`, body FRD, the sensor's own axes
//! unchanged) is `frd_from_flu · R_flu_from_imu` ([`body_frd_from_ros_mount`]). ROS's
//! `static_transform_publisher x y z yaw pitch roll` builds its rotation as
//! `Rz(yaw)·Ry(pitch)·Rx(roll)` (tf2's `setRPY`), the same Z-Y-X order as
//! [`crate::pose::rotation_from_euler`].
//!
//! GNSS fixes become a local tangent frame, NED about a reference fix, on the WGS 84 ellipsoid
//! ([`ned_from_geodetic`]).

use crate::Real;
use nalgebra::{Matrix3, Vector3};

use crate::math::{atan2, sin_cos, sqrt};

/// `ned_from_enu`: world axes, ROS ENU → locfuse NED (the same matrix maps NED → ENU).
#[rustfmt::skip]
pub const NED_FROM_ENU: Matrix3<Real> = Matrix3::new(
    0.0, 1.0,  0.0,
    1.0, 0.0,  0.0,
    0.0, 0.0, -1.0,
);

/// `frd_from_flu`: body axes, ROS FLU → locfuse FRD (the same matrix maps FRD → FLU).
#[rustfmt::skip]
pub const FRD_FROM_FLU: Matrix3<Real> = Matrix3::new(
    1.0,  0.0,  0.0,
    0.0, -1.0,  0.0,
    0.0,  0.0, -1.0,
);

/// A world vector in ROS ENU → NED: `(y, x, −z)`.
pub fn ned_from_enu(v_enu: &Vector3<Real>) -> Vector3<Real> {
    Vector3::new(v_enu.y, v_enu.x, -v_enu.z)
}

/// A world vector in NED → ROS ENU: `(y, x, −z)`.
pub fn enu_from_ned(v_ned: &Vector3<Real>) -> Vector3<Real> {
    Vector3::new(v_ned.y, v_ned.x, -v_ned.z)
}

/// A body vector in ROS FLU → FRD: `(x, −y, −z)`.
pub fn frd_from_flu(v_flu: &Vector3<Real>) -> Vector3<Real> {
    Vector3::new(v_flu.x, -v_flu.y, -v_flu.z)
}

/// A body vector in FRD → ROS FLU: `(x, −y, −z)`.
pub fn flu_from_frd(v_frd: &Vector3<Real>) -> Vector3<Real> {
    Vector3::new(v_frd.x, -v_frd.y, -v_frd.z)
}

/// The attitude `R_ned_from_frd` of a ROS attitude `R_enu_from_flu`.
pub fn ned_frd_from_enu_flu(enu_from_flu: &Matrix3<Real>) -> Matrix3<Real> {
    NED_FROM_ENU * enu_from_flu * FRD_FROM_FLU
}

/// The ROS attitude `R_enu_from_flu` of `R_ned_from_frd`.
pub fn enu_flu_from_ned_frd(ned_from_frd: &Matrix3<Real>) -> Matrix3<Real> {
    NED_FROM_ENU * ned_from_frd * FRD_FROM_FLU
}

/// The locfuse mount `body_from_sensor` (body FRD, sensor axes as they are) of a ROS mount
/// `R_flu_from_sensor` (the rotation of a `base_link → sensor` transform).
pub fn body_frd_from_ros_mount(flu_from_sensor: &Matrix3<Real>) -> Matrix3<Real> {
    FRD_FROM_FLU * flu_from_sensor
}

/// A quaternion that is not a rotation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum QuaternionError {
    /// A component is NaN or infinite.
    NotFinite,
    /// Its norm is (close to) zero: ROS uses all zeros for "no orientation".
    ZeroNorm,
}

impl core::fmt::Display for QuaternionError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NotFinite => f.write_str("a quaternion component is not finite"),
            Self::ZeroNorm => f.write_str("the quaternion's norm is zero (no orientation)"),
        }
    }
}

impl core::error::Error for QuaternionError {}

/// The rotation matrix of the quaternion `(x, y, z, w)` (ROS order), normalised first.
///
/// # Errors
/// A non-finite component, or a norm below 1e-6.
#[rustfmt::skip]
pub fn rotation_from_quaternion(x: Real, y: Real, z: Real, w: Real) -> Result<Matrix3<Real>, QuaternionError> {
    if ![x, y, z, w].iter().all(|c| c.is_finite()) {
        return Err(QuaternionError::NotFinite);
    }
    let n = sqrt(x * x + y * y + z * z + w * w);
    if n < 1e-6 {
        return Err(QuaternionError::ZeroNorm);
    }
    let (x, y, z, w) = (x / n, y / n, z / n, w / n);
    Ok(Matrix3::new(
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w),       2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),       1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),       2.0 * (y * z + x * w),       1.0 - 2.0 * (x * x + y * y),
    ))
}

/// The unit quaternion `(x, y, z, w)` (ROS order, `w ≥ 0`) of a rotation matrix, by the branch
/// of Shepperd's method with the largest pivot (S. W. Shepperd, "Quaternion from rotation
/// matrix", J. Guidance and Control 1(3), 1978, 223–224), so it is accurate for every angle.
pub fn quaternion_from_rotation(r: &Matrix3<Real>) -> [Real; 4] {
    let (m00, m11, m22) = (r[(0, 0)], r[(1, 1)], r[(2, 2)]);
    let trace = m00 + m11 + m22;
    let q = if trace >= m00.max(m11).max(m22) {
        let s = 2.0 * sqrt((1.0 + trace).max(0.0));
        [(r[(2, 1)] - r[(1, 2)]) / s, (r[(0, 2)] - r[(2, 0)]) / s, (r[(1, 0)] - r[(0, 1)]) / s, 0.25 * s]
    } else if m00 >= m11 && m00 >= m22 {
        let s = 2.0 * sqrt((1.0 + m00 - m11 - m22).max(0.0));
        [0.25 * s, (r[(0, 1)] + r[(1, 0)]) / s, (r[(0, 2)] + r[(2, 0)]) / s, (r[(2, 1)] - r[(1, 2)]) / s]
    } else if m11 >= m22 {
        let s = 2.0 * sqrt((1.0 + m11 - m00 - m22).max(0.0));
        [(r[(0, 1)] + r[(1, 0)]) / s, 0.25 * s, (r[(1, 2)] + r[(2, 1)]) / s, (r[(0, 2)] - r[(2, 0)]) / s]
    } else {
        let s = 2.0 * sqrt((1.0 + m22 - m00 - m11).max(0.0));
        [(r[(0, 2)] + r[(2, 0)]) / s, (r[(1, 2)] + r[(2, 1)]) / s, 0.25 * s, (r[(1, 0)] - r[(0, 1)]) / s]
    };
    let n = sqrt(q.iter().map(|c| c * c).sum());
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    [sign * q[0] / n, sign * q[1] / n, sign * q[2] / n, sign * q[3] / n]
}

/// The yaw of a ROS ENU attitude, counter-clockwise from the x axis (rad), as ROS tools show it.
pub fn ros_yaw_rad(enu_from_flu: &Matrix3<Real>) -> Real {
    atan2(enu_from_flu[(1, 0)], enu_from_flu[(0, 0)])
}

/// A point on the WGS 84 ellipsoid: latitude and longitude (rad), height above it (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geodetic {
    /// Latitude, north positive (rad).
    pub lat_rad: Real,
    /// Longitude, east positive (rad).
    pub lon_rad: Real,
    /// Height above the ellipsoid (m).
    pub height_m: Real,
}

/// WGS 84 semi-major axis (m).
pub const WGS84_A_M: Real = 6_378_137.0;
/// WGS 84 flattening.
#[cfg_attr(
    feature = "f32",
    expect(clippy::excessive_precision, reason = "the defining figure, rounded to f32")
)]
pub const WGS84_F: Real = 1.0 / 298.257_223_563;

/// Earth-centred, Earth-fixed coordinates of `p` (m), WGS 84.
pub fn ecef_from_geodetic(p: &Geodetic) -> Vector3<Real> {
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let (sl, cl) = sin_cos(p.lat_rad);
    let (so, co) = sin_cos(p.lon_rad);
    let n = WGS84_A_M / sqrt(1.0 - e2 * sl * sl);
    Vector3::new((n + p.height_m) * cl * co, (n + p.height_m) * cl * so, (n * (1.0 - e2) + p.height_m) * sl)
}

/// `p` in the local tangent frame at `origin`: north, east, down (m). Exact (through ECEF), not
/// a flat-Earth approximation.
#[rustfmt::skip]
pub fn ned_from_geodetic(origin: &Geodetic, p: &Geodetic) -> Vector3<Real> {
    let d = ecef_from_geodetic(p) - ecef_from_geodetic(origin);
    let (sl, cl) = sin_cos(origin.lat_rad);
    let (so, co) = sin_cos(origin.lon_rad);
    let ned_from_ecef = Matrix3::new(
        -sl * co, -sl * so,  cl,
        -so,       co,       0.0,
        -cl * co, -cl * so, -sl,
    );
    ned_from_ecef * d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{Euler, rotation_from_euler};
    use core::f64::consts::{FRAC_PI_2, PI};
    use proptest::prelude::*;

    fn close(a: &Matrix3<f64>, b: &Matrix3<f64>, tol: f64) -> bool {
        (a - b).abs().max() <= tol
    }

    #[test]
    fn axis_maps_are_proper_involutions() {
        for m in [NED_FROM_ENU, FRD_FROM_FLU] {
            assert!(close(&(m * m), &Matrix3::identity(), 0.0));
            assert!((m.determinant() - 1.0).abs() < 1e-15, "a proper rotation, not a reflection");
        }
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(ned_from_enu(&v), NED_FROM_ENU * v);
        assert_eq!(frd_from_flu(&v), FRD_FROM_FLU * v);
        assert_eq!(enu_from_ned(&ned_from_enu(&v)), v);
        assert_eq!(flu_from_frd(&frd_from_flu(&v)), v);
    }

    /// Closed-form cases: east in ENU is east in NED; up is −down; a robot at rest reads +g up
    /// (ROS) and −g along down (locfuse); a left turn (ROS ω_z > 0) is a negative FRD yaw rate.
    #[test]
    fn closed_form_vectors() {
        assert_eq!(ned_from_enu(&Vector3::new(1.0, 0.0, 0.0)), Vector3::new(0.0, 1.0, 0.0));
        assert_eq!(ned_from_enu(&Vector3::new(0.0, 0.0, 1.0)), Vector3::new(0.0, 0.0, -1.0));
        assert_eq!(frd_from_flu(&Vector3::new(0.0, 0.0, 9.81)), Vector3::new(0.0, 0.0, -9.81));
        assert_eq!(frd_from_flu(&Vector3::new(0.0, 0.0, 0.5)), Vector3::new(0.0, 0.0, -0.5));
    }

    /// A ROS robot facing east (yaw 0 in ENU) faces east in NED: heading +π/2; facing north
    /// (ROS yaw +π/2) is heading 0; the level identity in ROS is level in locfuse.
    #[test]
    fn closed_form_attitudes() {
        let ros = |yaw: f64| rotation_from_euler(Euler::new(0.0, 0.0, yaw));
        let e = crate::pose::euler_of(&crate::pose::spatial_from_rotation(
            &ned_frd_from_enu_flu(&ros(0.0)),
            Vector3::zeros(),
        ));
        assert!(
            (e.yaw_rad - FRAC_PI_2).abs() < 1e-12 && e.roll_rad.abs() < 1e-12 && e.pitch_rad.abs() < 1e-12
        );
        let n = ned_frd_from_enu_flu(&ros(FRAC_PI_2));
        assert!(close(&n, &Matrix3::identity(), 1e-12));
        // ROS yaw ψ (CCW from east) ↔ NED heading π/2 − ψ.
        for psi in [-2.0, -0.3, 0.0, 0.7, 3.0] {
            let m = ned_frd_from_enu_flu(&ros(psi));
            let expect = rotation_from_euler(Euler::new(0.0, 0.0, FRAC_PI_2 - psi));
            assert!(close(&m, &expect, 1e-12));
            assert!((ros_yaw_rad(&enu_flu_from_ned_frd(&m)) - psi).abs() < 1e-12);
        }
    }

    /// The Husky's IMU mount (robot_localization's launch file: yaw −π/2, pitch 0, roll +π/2):
    /// the IMU's +y (where it reads +g at rest) is the body's up, so −g along FRD z.
    #[test]
    fn husky_mount_puts_gravity_down() {
        let flu_from_imu = rotation_from_euler(Euler::new(FRAC_PI_2, 0.0, -FRAC_PI_2));
        let body_from_imu = body_frd_from_ros_mount(&flu_from_imu);
        let g = body_from_imu * Vector3::new(0.0, 9.81, 0.0);
        assert!((g - Vector3::new(0.0, 0.0, -9.81)).norm() < 1e-12, "{g}");
    }

    #[test]
    fn quaternion_closed_forms() {
        let r = rotation_from_quaternion(0.0, 0.0, 0.0, 1.0).unwrap();
        assert!(close(&r, &Matrix3::identity(), 0.0));
        // π/2 about z: x → y.
        let h = core::f64::consts::FRAC_1_SQRT_2;
        let r = rotation_from_quaternion(0.0, 0.0, h, h).unwrap();
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-15);
        // π about x: y → −y, z → −z (FRD_FROM_FLU), and unnormalised input is accepted.
        let r = rotation_from_quaternion(3.0, 0.0, 0.0, 0.0).unwrap();
        assert!(close(&r, &FRD_FROM_FLU, 1e-15));
        assert_eq!(rotation_from_quaternion(0.0, 0.0, 0.0, 0.0), Err(QuaternionError::ZeroNorm));
        assert_eq!(rotation_from_quaternion(f64::NAN, 0.0, 0.0, 1.0), Err(QuaternionError::NotFinite));
        let q = quaternion_from_rotation(&FRD_FROM_FLU);
        assert!((q[0].abs() - 1.0).abs() < 1e-15 && q[3].abs() < 1e-15);
    }

    /// One arc-second of latitude and of longitude, and a height step, against the closed forms
    /// of the meridian and prime-vertical radii of curvature (to first order in the step).
    #[test]
    fn geodetic_closed_forms() {
        let o = Geodetic { lat_rad: 41.0_f64.to_radians(), lon_rad: -71.0_f64.to_radians(), height_m: 30.0 };
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let s2 = libm::sin(o.lat_rad).powi(2);
        let m = WGS84_A_M * (1.0 - e2) / (1.0 - e2 * s2).powf(1.5);
        let n = WGS84_A_M / (1.0 - e2 * s2).sqrt();
        let d = (1.0 / 3600.0_f64).to_radians();
        let north = ned_from_geodetic(&o, &Geodetic { lat_rad: o.lat_rad + d, ..o });
        assert!((north.x - (m + o.height_m) * d).abs() < 1e-4 && north.y.abs() < 1e-9, "{north}");
        let east = ned_from_geodetic(&o, &Geodetic { lon_rad: o.lon_rad + d, ..o });
        let e_expect = (n + o.height_m) * libm::cos(o.lat_rad) * d;
        assert!((east.y - e_expect).abs() < 1e-4 && east.x.abs() < 1e-3, "{east}");
        let up = ned_from_geodetic(&o, &Geodetic { height_m: o.height_m + 10.0, ..o });
        assert!((up - Vector3::new(0.0, 0.0, -10.0)).norm() < 1e-9, "{up}");
        assert_eq!(ned_from_geodetic(&o, &o), Vector3::zeros());
    }

    proptest! {
        /// quaternion → matrix → quaternion gives the same rotation (up to the sign of q), the
        /// matrix stays orthonormal with determinant 1, and the frame changes round-trip.
        #[test]
        fn quaternion_round_trip(x in -1.0..1.0f64, y in -1.0..1.0f64, z in -1.0..1.0f64, w in -1.0..1.0f64) {
            prop_assume!(x * x + y * y + z * z + w * w > 1e-3);
            let r = rotation_from_quaternion(x, y, z, w).unwrap();
            prop_assert!(close(&(r.transpose() * r), &Matrix3::identity(), 1e-12));
            prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
            let q = quaternion_from_rotation(&r);
            let n = (x * x + y * y + z * z + w * w).sqrt();
            let s = if w < 0.0 { -1.0 } else { 1.0 };
            for (a, b) in q.iter().zip([x, y, z, w]) {
                prop_assert!((a - s * b / n).abs() < 1e-9 || w.abs() < 1e-9, "{q:?} vs {:?}", [x, y, z, w]);
            }
            let r2 = rotation_from_quaternion(q[0], q[1], q[2], q[3]).unwrap();
            prop_assert!(close(&r, &r2, 1e-12));
            prop_assert!(close(&enu_flu_from_ned_frd(&ned_frd_from_enu_flu(&r)), &r, 1e-12));
        }

        /// Euler → matrix → quaternion → matrix: the same rotation, for angles of all sizes
        /// (Shepperd's branches).
        #[test]
        fn euler_quaternion_round_trip(a in -PI..PI, b in -1.5..1.5f64, c in -PI..PI) {
            let r = rotation_from_euler(Euler::new(a, b, c));
            let q = quaternion_from_rotation(&r);
            prop_assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
            prop_assert!(q[3] >= 0.0);
            prop_assert!(close(&rotation_from_quaternion(q[0], q[1], q[2], q[3]).unwrap(), &r, 1e-12));
        }
    }
}
