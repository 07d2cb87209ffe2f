//! From a `robot.toml` to configured estimators: one place where the log's figures become the
//! parameters of the fusion method, the EKF and the stream.

use locfuse_core::ekf::{Ekf, EkfParams};
use locfuse_core::estimator::StreamParams;
use locfuse_core::mse_fusion::{MseFusion, MseFusionParams, ParamError, Variant};
use locfuse_core::{Estimator, Euler, PoseMse, RobotParams, SensorSet, StepInput};
use nalgebra::Vector3;

use crate::log::RobotConfig;

/// Which estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The paper's method, Algorithm 1, in one of its readings.
    Mse(Variant),
    /// The EKF baseline.
    Ekf,
}

impl Method {
    /// The name used on the command line and in JSON: `mse`, `mse-paper`, `ekf`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Mse(Variant::Consistent) => "mse",
            Self::Mse(Variant::Paper) => "mse-paper",
            Self::Ekf => "ekf",
        }
    }
}

/// Either estimator behind one type, so a [`locfuse_core::Stream`] can run both.
#[derive(Clone, Debug)]
#[expect(
    clippy::large_enum_variant,
    reason = "one per run, stepped in place; a box would add an indirection to every step"
)]
pub enum AnyEstimator {
    /// The paper's method.
    Mse(MseFusion),
    /// The EKF.
    Ekf(Ekf),
}

impl Estimator for AnyEstimator {
    fn step(&mut self, input: &StepInput) -> SensorSet {
        match self {
            Self::Mse(e) => e.step(input),
            Self::Ekf(e) => e.step(input),
        }
    }
    fn pose(&self) -> PoseMse {
        match self {
            Self::Mse(e) => e.pose(),
            Self::Ekf(e) => e.pose(),
        }
    }
    fn robot(&self) -> &RobotParams {
        match self {
            Self::Mse(e) => e.robot(),
            Self::Ekf(e) => e.robot(),
        }
    }
    fn set_pose(&mut self, pose: PoseMse) {
        match self {
            Self::Mse(e) => Estimator::set_pose(e, pose),
            Self::Ekf(e) => Estimator::set_pose(e, pose),
        }
    }
    fn checked_step(&mut self, input: &StepInput) -> Option<SensorSet> {
        match self {
            Self::Mse(e) => e.checked_step(input),
            Self::Ekf(e) => e.checked_step(input),
        }
    }
    fn screens_magnetometer(&self) -> bool {
        match self {
            Self::Mse(e) => e.screens_magnetometer(),
            Self::Ekf(e) => e.screens_magnetometer(),
        }
    }
    fn innovations(&self) -> locfuse_core::estimator::Innovations {
        match self {
            Self::Mse(e) => e.innovations(),
            Self::Ekf(e) => e.innovations(),
        }
    }
    fn restart_clock(&mut self) {
        match self {
            Self::Mse(e) => e.restart_clock(),
            Self::Ekf(e) => e.restart_clock(),
        }
    }
}

/// The fusion method's parameters from `robot.toml`.
pub fn mse_params(robot: &RobotConfig, variant: Variant) -> MseFusionParams {
    let a = robot.accelerometer;
    MseFusionParams {
        robot: robot.params(),
        variant,
        accel_weight_by_norm: a.and_then(|a| a.weight_by_norm).unwrap_or(true),
        accel_weight_by_innovation: a.and_then(|a| a.weight_by_innovation).unwrap_or(true),
        ..MseFusionParams::default()
    }
}

/// The initial pose of `[initial]`.
pub fn initial_pose(robot: &RobotConfig) -> PoseMse {
    let i = robot.initial;
    let (p2, rp2, y2) = (i.position_rms_m.powi(2), i.roll_pitch_rms_rad.powi(2), i.yaw_rms_rad.powi(2));
    PoseMse {
        position_m: Vector3::new(i.x_m, i.y_m, i.z_m),
        attitude: Euler::new(i.roll_rad, i.pitch_rad, i.yaw_rad),
        mse_position_m2: Vector3::repeat(p2),
        mse_attitude_rad2: Euler::new(rp2, rp2, y2),
    }
}

/// The stream's parameters for `robot.toml` and a sensor set.
pub fn stream_params(robot: &RobotConfig, sensors: SensorSet) -> StreamParams {
    StreamParams {
        sensors,
        gyro_bias_rad_per_s: robot
            .gyro
            .and_then(|g| g.bias_rad_per_s)
            .map_or_else(Vector3::zeros, Vector3::from),
        gyro_rest_calibration_secs: robot.gyro.and_then(|g| g.rest_calibration_s).unwrap_or(0.0),
        speed_window: robot
            .odometry
            .and_then(|o| o.speed_window)
            .and_then(|n| usize::try_from(n).ok())
            .unwrap_or(StreamParams::default().speed_window),
        max_wheel_speed_m_per_s: robot
            .robot
            .and_then(|r| r.max_wheel_speed_m_per_s)
            .unwrap_or(StreamParams::default().max_wheel_speed_m_per_s),
        odometry_error_correlation_secs: robot.odometry.and_then(|o| o.slip_correlation_s).unwrap_or(0.0),
        gyro_range_rad_per_s: robot.gyro.and_then(|g| g.range_rad_per_s).unwrap_or(f64::INFINITY),
        camera: robot.camera.and_then(|c| c.pinhole()),
        ..StreamParams::default()
    }
}

/// The EKF's parameters for `robot.toml`.
pub fn ekf_params(robot: &RobotConfig) -> EkfParams {
    let m = mse_params(robot, Variant::Consistent);
    EkfParams {
        robot: m.robot,
        accel_weight_by_norm: m.accel_weight_by_norm,
        accel_weight_by_innovation: m.accel_weight_by_innovation,
    }
}

/// A configured estimator.
///
/// # Errors
/// A parameter out of range.
pub fn estimator(robot: &RobotConfig, method: Method) -> Result<AnyEstimator, ParamError> {
    let init = initial_pose(robot);
    Ok(match method {
        Method::Mse(v) => AnyEstimator::Mse(MseFusion::new(mse_params(robot, v), init)?),
        Method::Ekf => AnyEstimator::Ekf(Ekf::new(ekf_params(robot), init)?),
    })
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    /// `AnyEstimator` hands the clock restart on to its estimator (the trait's default, which
    /// does nothing, would leave the gates' timers of the old clock): both estimators end up as
    /// their own `restart_clock` leaves them, and that differs from before it.
    #[test]
    fn any_estimator_forwards_the_clock_restart() {
        let text =
            "[initial]\nx_m = 0.0\ny_m = 0.0\nz_m = 0.0\nroll_rad = 0.0\npitch_rad = 0.0\nyaw_rad = 0.0\n";
        let robot = RobotConfig::parse(text, Path::new("robot.toml")).expect("a robot description");
        let input = StepInput {
            t_nanos: 1_000_000_000,
            dt_secs: 0.005,
            gyro_rad_per_s: Some(Vector3::new(0.0, 0.0, 0.1)),
            accel_m_per_s2: Some(Vector3::new(0.0, 0.0, 9.81)),
            // A heading far from the estimate's: the EKF's gate refuses it and starts its timer.
            mag: Some((Vector3::new(-20.0, 0.0, 40.0), 0.0)),
            ..StepInput::default()
        };
        for method in [Method::Mse(Variant::Consistent), Method::Ekf] {
            let mut any = estimator(&robot, method).expect("an estimator");
            any.step(&input);
            let before = format!("{any:?}");
            let mut own = any.clone();
            match &mut own {
                AnyEstimator::Mse(e) => e.restart_clock(),
                AnyEstimator::Ekf(e) => e.restart_clock(),
            }
            any.restart_clock();
            assert_eq!(format!("{any:?}"), format!("{own:?}"));
            assert_ne!(format!("{any:?}"), before, "the restart changes something");
        }
    }
}
