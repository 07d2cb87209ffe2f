//! The robot and its sensors, once: [`RobotParams`] is the one source of the geometry and the
//! noise models that the [`crate::Stream`] and both estimators read (each estimator holds it and
//! hands it to the stream through [`crate::Estimator::robot`]). The settings of each method
//! (which reading of Algorithm 1, its weightings) live beside it in the method's own parameters;
//! the stream's own settings (timeouts, plausibility limits) in [`crate::estimator::StreamParams`].
//!
//! Every value is in SI units and radians; the defaults are the paper's robot (e-puck odometry,
//! Tables 1–3).
//!
//! With the `serde` feature each struct (de)serialises under the names of `robot.toml`'s keys
//! (`docs/log-format.md`): a key left out takes the default here, an unknown key is an error.
//! Where a field's name differs from its key the key is given (`accel` is `accelerometer`,
//! `GyroParams::scale_rms` is `scale_error_rms`, …); [`RobotParams::validate`] names a value by
//! that key path.

use crate::Real;
pub use crate::odometry::OdometryParams;

/// The gyro's error model, Eq. (34) and beyond.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct GyroParams {
    /// RMS error per axis, bias included (rad/s), Eq. (34). Default 0.7 °/s of noise and
    /// 0.1 °/s of calibrated bias error in quadrature ≈ 0.01234 rad/s (Table 1).
    pub rms_rad_per_s: Real,
    /// RMS of the residual bias per axis at the start (rad/s): with it, the EKF carries the bias
    /// as three states and the method (consistent reading) the body-z bias, learned from the
    /// absolute headings (beyond the paper). Default 0 (known: the paper's model); a MEMS gyro's
    /// turn-on bias is about 0.0087 (0.5 °/s).
    pub bias_rms_rad_per_s: Real,
    /// Random-walk density of that bias (rad/s per √s): its variance grows by the square times
    /// the time. Default 0; a MEMS gyro drifts by about 1e-5.
    pub bias_walk_rad_per_s_per_sqrt_s: Real,
    /// RMS of the relative scale error of the body-z axis (-), estimated like the bias. Default 0
    /// (known); a MEMS gyro's datasheet gives about 0.01. Key `scale_error_rms`.
    #[cfg_attr(feature = "serde", serde(rename = "scale_error_rms"))]
    pub scale_rms: Real,
}

impl Default for GyroParams {
    fn default() -> Self {
        Self {
            rms_rad_per_s: crate::math::hypot(Real::to_radians(0.7), Real::to_radians(0.1)),
            bias_rms_rad_per_s: 0.0,
            bias_walk_rad_per_s_per_sqrt_s: 0.0,
            scale_rms: 0.0,
        }
    }
}

/// The accelerometer's error model, Eqs. (40)–(44) and (65)–(66).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct AccelParams {
    /// RMS noise a_RMS (m/s²). Default 0.11 (Table 2).
    pub rms_m_per_s2: Real,
    /// The own acceleration assumed along x and y when no odometry can remove it (a_fwd and
    /// a_rad of Eqs. (40)–(41)) (m/s²). Default [`DEFAULT_OWN_ACCEL_BOUND_M_PER_S2`].
    pub own_accel_bound_m_per_s2: Real,
    /// Gravity (m/s²), for weighing a sample by how far its norm is from it. Default 9.81.
    pub gravity_m_per_s2: Real,
}

/// The default of [`AccelParams::own_accel_bound_m_per_s2`] (m/s²): a slow indoor robot's
/// accelerations.
pub const DEFAULT_OWN_ACCEL_BOUND_M_PER_S2: Real = 0.5;

impl Default for AccelParams {
    fn default() -> Self {
        Self {
            rms_m_per_s2: 0.11,
            own_accel_bound_m_per_s2: DEFAULT_OWN_ACCEL_BOUND_M_PER_S2,
            gravity_m_per_s2: 9.81,
        }
    }
}

/// The magnetometer's error model, Eqs. (48)–(49), and the Earth field it measures.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct MagParams {
    /// RMS noise per axis B_RMS (µT). Default 2 (Table 3).
    pub rms_ut: Real,
    /// Magnetic declination added to the magnetic heading (rad). Default 0.
    pub declination_rad: Real,
    /// The Earth field's magnitude (µT), if known: the reference of the stream's and the
    /// attitude stage's disturbance tests. `None`: the stream learns it from the first
    /// [`crate::estimator::MAG_LEARN_SAMPLES`] samples. Default `None`.
    pub field_ut: Option<Real>,
    /// The field's inclination, positive down (rad), if known: the dip test's reference, and the
    /// EKF's field direction, Eq. (74) (which takes [`DEFAULT_INCLINATION_RAD`] without it).
    /// Default `None`.
    pub inclination_rad: Option<Real>,
}

/// The EKF's field inclination when none is configured (rad): 65°, mid-latitudes.
pub const DEFAULT_INCLINATION_RAD: Real = 65.0 * (crate::math::consts::PI / 180.0);

impl Default for MagParams {
    fn default() -> Self {
        Self { rms_ut: 2.0, declination_rad: 0.0, field_ut: None, inclination_rad: None }
    }
}

/// The robot's geometry and its sensors' error models: one value shared by the stream and the
/// estimators, so that a figure set in one place is the figure every part uses.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct RobotParams {
    /// Odometer geometry and error.
    pub odometry: OdometryParams,
    /// The gyro.
    pub gyro: GyroParams,
    /// The accelerometer. Key `accelerometer`.
    #[cfg_attr(feature = "serde", serde(rename = "accelerometer"))]
    pub accel: AccelParams,
    /// The magnetometer and the field. Key `magnetometer`.
    #[cfg_attr(feature = "serde", serde(rename = "magnetometer"))]
    pub mag: MagParams,
}

impl RobotParams {
    /// Check every value once.
    ///
    /// # Errors
    /// The first parameter out of range, by its key path (`gyro.rms_rad_per_s`,
    /// `accelerometer.rms_m_per_s2`: the names of the module docs).
    pub fn validate(&self) -> Result<(), ParamError> {
        positive(self.odometry.axle_width_m, "odometry.axle_width_m")?;
        non_negative(self.odometry.rel_error, "odometry.relative_error")?;
        non_negative(self.odometry.epsilon_m, "odometry.epsilon_m")?;
        let g = &self.gyro;
        positive(g.rms_rad_per_s, "gyro.rms_rad_per_s")?;
        non_negative(g.bias_rms_rad_per_s, "gyro.bias_rms_rad_per_s")?;
        non_negative(g.bias_walk_rad_per_s_per_sqrt_s, "gyro.bias_walk_rad_per_s_per_sqrt_s")?;
        non_negative(g.scale_rms, "gyro.scale_error_rms")?;
        positive(self.accel.rms_m_per_s2, "accelerometer.rms_m_per_s2")?;
        non_negative(self.accel.own_accel_bound_m_per_s2, "accelerometer.own_accel_bound_m_per_s2")?;
        positive(self.accel.gravity_m_per_s2, "accelerometer.gravity_m_per_s2")?;
        let m = &self.mag;
        positive(m.rms_ut, "magnetometer.rms_ut")?;
        if !m.declination_rad.is_finite() {
            return Err(ParamError::NonFinite("magnetometer.declination_rad"));
        }
        if let Some(f) = m.field_ut {
            positive(f, "magnetometer.field_ut")?;
        }
        if let Some(i) = m.inclination_rad
            && !(i.is_finite() && i.abs() <= crate::math::consts::FRAC_PI_2)
        {
            return Err(ParamError::OutOfRange("magnetometer.inclination_rad", "[-pi/2, pi/2]"));
        }
        Ok(())
    }
}

/// A parameter out of its physical range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ParamError {
    /// The named parameter must be finite and > 0.
    NotPositive(&'static str),
    /// The named parameter must be finite and ≥ 0.
    Negative(&'static str),
    /// The named value is not finite.
    NonFinite(&'static str),
    /// The named value lies outside the stated range.
    OutOfRange(&'static str, &'static str),
}

impl ParamError {
    /// The key path of the parameter (`gyro.rms_rad_per_s`).
    pub const fn key(&self) -> &'static str {
        match self {
            Self::NotPositive(n) | Self::Negative(n) | Self::NonFinite(n) | Self::OutOfRange(n, _) => n,
        }
    }
}

impl core::fmt::Display for ParamError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NotPositive(n) => write!(f, "{n} must be a finite number > 0"),
            Self::Negative(n) => write!(f, "{n} must be a finite number ≥ 0"),
            Self::NonFinite(n) => write!(f, "{n} must be finite"),
            Self::OutOfRange(n, range) => write!(f, "{n} must be a finite number in {range}"),
        }
    }
}

impl core::error::Error for ParamError {}

pub(crate) fn positive(v: Real, name: &'static str) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(ParamError::NotPositive(name)) }
}
pub(crate) fn non_negative(v: Real, name: &'static str) -> Result<(), ParamError> {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(ParamError::Negative(name)) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::ToString;

    type Spoil = fn(&mut RobotParams);

    #[test]
    fn the_defaults_are_valid_and_every_check_bites() {
        assert_eq!(RobotParams::default().validate(), Ok(()));
        let cases: [(Spoil, &str); 8] = [
            (|p| p.odometry.axle_width_m = 0.0, "odometry.axle_width_m"),
            (|p| p.odometry.rel_error = -0.1, "odometry.relative_error"),
            (|p| p.gyro.rms_rad_per_s = f64::NAN, "gyro.rms_rad_per_s"),
            (|p| p.gyro.scale_rms = -1.0, "gyro.scale_error_rms"),
            (|p| p.accel.gravity_m_per_s2 = f64::INFINITY, "accelerometer.gravity_m_per_s2"),
            (|p| p.mag.declination_rad = f64::NAN, "magnetometer.declination_rad"),
            (|p| p.mag.field_ut = Some(-3.0), "magnetometer.field_ut"),
            (|p| p.mag.inclination_rad = Some(2.0), "magnetometer.inclination_rad"),
        ];
        for (spoil, name) in cases {
            let mut p = RobotParams::default();
            spoil(&mut p);
            let e = p.validate().expect_err(name);
            assert!(e.to_string().starts_with(name), "{e}");
        }
    }
}
