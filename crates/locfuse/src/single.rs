//! The single-precision core (`locfuse-core-f32`, `Real = f32`) on double-precision data: the
//! conversions at its boundary and a stream of either estimator, for `reproduce --precision f32`
//! (docs/precision.md). Every value is rounded to f32 once, where it enters the core, as a
//! firmware on an FPU without doubles would hold it; the poses come back widened to f64.

use locfuse_core as d;
use locfuse_core::mse_fusion::Variant;
use locfuse_core_f32 as s;
use nalgebra::Vector3;

use crate::log::RobotConfig;
use crate::setup::{Method, ekf_params, initial_pose, mse_params};

/// Rounded to f32 (the boundary's only narrowing).
#[expect(clippy::cast_possible_truncation, reason = "the rounding to single precision is the point")]
fn r(x: f64) -> f32 {
    x as f32
}

fn v3(v: &Vector3<f64>) -> Vector3<f32> {
    v.map(r)
}

fn euler(e: d::Euler) -> s::Euler {
    s::Euler::new(r(e.roll_rad), r(e.pitch_rad), r(e.yaw_rad))
}

fn euler_back(e: s::Euler) -> d::Euler {
    d::Euler::new(e.roll_rad.into(), e.pitch_rad.into(), e.yaw_rad.into())
}

fn pose(p: &d::PoseMse) -> s::PoseMse {
    s::PoseMse {
        position_m: v3(&p.position_m),
        attitude: euler(p.attitude),
        mse_position_m2: v3(&p.mse_position_m2),
        mse_attitude_rad2: euler(p.mse_attitude_rad2),
    }
}

fn pose_back(p: &s::PoseMse) -> d::PoseMse {
    d::PoseMse {
        position_m: p.position_m.map(f64::from),
        attitude: euler_back(p.attitude),
        mse_position_m2: p.mse_position_m2.map(f64::from),
        mse_attitude_rad2: euler_back(p.mse_attitude_rad2),
    }
}

fn sensors(set: d::SensorSet) -> s::SensorSet {
    s::SensorSet::from_bits(set.bits())
}

fn sensors_back(set: s::SensorSet) -> d::SensorSet {
    d::SensorSet::from_bits(set.bits())
}

fn robot(p: &d::RobotParams) -> s::RobotParams {
    let (o, g, a, m) = (&p.odometry, &p.gyro, &p.accel, &p.mag);
    s::RobotParams {
        odometry: s::params::OdometryParams {
            axle_width_m: r(o.axle_width_m),
            rel_error: r(o.rel_error),
            epsilon_m: r(o.epsilon_m),
        },
        gyro: s::params::GyroParams {
            rms_rad_per_s: r(g.rms_rad_per_s),
            bias_rms_rad_per_s: r(g.bias_rms_rad_per_s),
            bias_walk_rad_per_s_per_sqrt_s: r(g.bias_walk_rad_per_s_per_sqrt_s),
            scale_rms: r(g.scale_rms),
        },
        accel: s::params::AccelParams {
            rms_m_per_s2: r(a.rms_m_per_s2),
            own_accel_bound_m_per_s2: r(a.own_accel_bound_m_per_s2),
            gravity_m_per_s2: r(a.gravity_m_per_s2),
        },
        mag: s::params::MagParams {
            rms_ut: r(m.rms_ut),
            declination_rad: r(m.declination_rad),
            field_ut: m.field_ut.map(r),
            inclination_rad: m.inclination_rad.map(r),
        },
    }
}

fn camera(c: &d::camera::PinholeCamera) -> s::camera::PinholeCamera {
    s::camera::PinholeCamera {
        width_px: c.width_px,
        height_px: c.height_px,
        focal_px: r(c.focal_px),
        cx_px: r(c.cx_px),
        cy_px: r(c.cy_px),
        k1: r(c.k1),
        k2: r(c.k2),
        position_m: v3(&c.position_m),
        mount: euler(c.mount),
        ceiling_height_m: r(c.ceiling_height_m),
        mark_size_m: r(c.mark_size_m),
    }
}

fn stream_params(p: &d::estimator::StreamParams) -> s::estimator::StreamParams {
    s::estimator::StreamParams {
        sensors: sensors(p.sensors),
        speed_window: p.speed_window,
        odometry_timeout_secs: r(p.odometry_timeout_secs),
        imu_timeout_secs: r(p.imu_timeout_secs),
        gyro_bias_rad_per_s: v3(&p.gyro_bias_rad_per_s),
        gyro_rest_calibration_secs: r(p.gyro_rest_calibration_secs),
        odometry_latency_secs: r(p.odometry_latency_secs),
        max_wheel_speed_m_per_s: r(p.max_wheel_speed_m_per_s),
        max_abs_position_m: r(p.max_abs_position_m),
        max_time_jump_secs: r(p.max_time_jump_secs),
        odometry_error_correlation_secs: r(p.odometry_error_correlation_secs),
        mag_disturbance_tolerance: r(p.mag_disturbance_tolerance),
        gyro_range_rad_per_s: r(p.gyro_range_rad_per_s),
        camera: p.camera.as_ref().map(camera),
        assume_level_camera: p.assume_level_camera,
        outputs: match p.outputs {
            d::estimator::Outputs::PerStamp => s::estimator::Outputs::PerStamp,
            d::estimator::Outputs::PerStep => s::estimator::Outputs::PerStep,
        },
        clock_restart_samples: p.clock_restart_samples,
    }
}

/// A measurement rounded to f32.
pub fn measurement(m: &d::Measurement) -> s::Measurement {
    match m {
        d::Measurement::Odometry { left_m, right_m } => {
            s::Measurement::Odometry { left_m: r(*left_m), right_m: r(*right_m) }
        }
        d::Measurement::Imu { gyro_rad_per_s, accel_m_per_s2 } => s::Measurement::Imu {
            gyro_rad_per_s: gyro_rad_per_s.as_ref().map(v3),
            accel_m_per_s2: accel_m_per_s2.as_ref().map(v3),
        },
        d::Measurement::Mag { field_ut } => s::Measurement::Mag { field_ut: v3(field_ut) },
        d::Measurement::Landmark(f) => s::Measurement::Landmark(s::landmark::LandmarkFix {
            x_m: r(f.x_m),
            y_m: r(f.y_m),
            yaw_rad: r(f.yaw_rad),
            mse_x_m2: r(f.mse_x_m2),
            mse_y_m2: r(f.mse_y_m2),
            mse_yaw_rad2: r(f.mse_yaw_rad2),
        }),
        d::Measurement::Sighting { mark, detection } => s::Measurement::Sighting {
            mark: s::landmark::Mark {
                id: mark.id,
                x_m: r(mark.x_m),
                y_m: r(mark.y_m),
                yaw_rad: r(mark.yaw_rad),
            },
            detection: s::camera::ImageDetection {
                id: detection.id,
                u_px: r(detection.u_px),
                v_px: r(detection.v_px),
                psi_rad: r(detection.psi_rad),
            },
        },
    }
}

/// An output widened to f64.
fn output_back(o: &s::StepOutput) -> d::StepOutput {
    d::StepOutput { t_nanos: o.t_nanos, pose: pose_back(&o.pose), fused: sensors_back(o.fused) }
}

/// Either single-precision estimator behind its stream.
pub enum Stream32 {
    /// The paper's method.
    Mse(s::Stream<s::mse_fusion::MseFusion>),
    /// The EKF.
    Ekf(s::Stream<s::ekf::Ekf>),
}

impl Stream32 {
    /// `method` for `robot.toml`, with the stream parameters `params` (both rounded to f32).
    ///
    /// # Errors
    /// A parameter out of range (after rounding).
    pub fn new(
        robot: &RobotConfig,
        method: Method,
        params: &d::estimator::StreamParams,
    ) -> Result<Self, String> {
        let (init, sp) = (pose(&initial_pose(robot)), stream_params(params));
        Ok(match method {
            Method::Mse(v) => {
                let p = mse_params(robot, v);
                let p = s::mse_fusion::MseFusionParams {
                    robot: self::robot(&p.robot),
                    accel_weight_by_norm: p.accel_weight_by_norm,
                    accel_weight_by_innovation: p.accel_weight_by_innovation,
                    variant: match v {
                        Variant::Paper => s::mse_fusion::Variant::Paper,
                        Variant::Consistent => s::mse_fusion::Variant::Consistent,
                    },
                    attitude_stage: p.attitude_stage,
                };
                Self::Mse(s::Stream::new(
                    s::mse_fusion::MseFusion::new(p, init).map_err(|e| e.to_string())?,
                    sp,
                ))
            }
            Method::Ekf => {
                let p = ekf_params(robot);
                let p = s::ekf::EkfParams {
                    robot: self::robot(&p.robot),
                    accel_weight_by_norm: p.accel_weight_by_norm,
                    accel_weight_by_innovation: p.accel_weight_by_innovation,
                };
                Self::Ekf(s::Stream::new(s::ekf::Ekf::new(p, init).map_err(|e| e.to_string())?, sp))
            }
        })
    }

    /// Push one measurement (rounded to f32); `on_output` sees each output widened to f64.
    /// Returns the rejection, if any, as text, and whether it is an estimator's verdict on the
    /// sample (a gate, a disturbed field) rather than a defect.
    pub fn push(
        &mut self,
        t_nanos: i64,
        m: &d::Measurement,
        mut on_output: impl FnMut(&d::StepOutput),
    ) -> Option<(String, bool)> {
        self.push_f32(t_nanos, &measurement(m), |o| on_output(&output_back(o))).err().map(|e| {
            let verdict = matches!(e, s::Rejection::Gated { .. } | s::Rejection::MagDisturbed { .. });
            (format!("{e:?}"), verdict)
        })
    }

    /// Push one measurement already in f32 (what Table 6 times).
    ///
    /// # Errors
    /// The stream's rejection.
    pub fn push_f32(
        &mut self,
        t_nanos: i64,
        m: &s::Measurement,
        on_output: impl FnMut(&s::StepOutput),
    ) -> Result<s::Outcome, s::Rejection> {
        match self {
            Self::Mse(st) => st.push(t_nanos, m, on_output),
            Self::Ekf(st) => st.push(t_nanos, m, on_output),
        }
    }

    /// Every output still held.
    pub fn flush(&mut self, on_output: impl FnMut(&s::StepOutput)) {
        let on = on_output;
        match self {
            Self::Mse(st) => st.flush(on),
            Self::Ekf(st) => st.flush(on),
        }
    }
}
