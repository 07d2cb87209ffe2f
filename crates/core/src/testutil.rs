//! Exact (noise-free) sensor data of closed-form motions, for the estimators' tests.

use nalgebra::{Matrix3, Vector3};

use crate::estimator::{Estimator, Measurement, Stream, StreamParams};
use crate::mag::earth_field_ned_ut;
use crate::pose::{Euler, PoseMse, euler_of, rotation_from_euler, spatial_from_rotation};

pub const G: f64 = 9.81;
pub const B: f64 = 0.053;

/// A robot driving a circle of radius `r` (m) (to the right) at speed `v` (m/s) on a plane tilted
/// by `slope` (rad) about world y (rising towards north), starting at the origin facing north up
/// the slope.
#[derive(Clone, Copy)]
pub struct SlopeCircle {
    pub slope_rad: f64,
    pub radius_m: f64,
    pub speed_m_per_s: f64,
}

pub struct Truth {
    pub r: Matrix3<f64>,
    pub p: Vector3<f64>,
    pub rate: Vector3<f64>,
    pub specific_force: Vector3<f64>,
    pub field_ut: Vector3<f64>,
    pub left_m: f64,
    pub right_m: f64,
}

impl SlopeCircle {
    pub fn at(&self, t: f64) -> Truth {
        let w = self.speed_m_per_s / self.radius_m;
        let th = w * t;
        let plane = rotation_from_euler(Euler::new(0.0, self.slope_rad, 0.0));
        let r = plane * rotation_from_euler(Euler::new(0.0, 0.0, th));
        let p = plane * Vector3::new(self.radius_m * th.sin(), self.radius_m * (1.0 - th.cos()), 0.0);
        let centripetal_body = Vector3::new(0.0, self.radius_m * w * w, 0.0);
        Truth {
            r,
            p,
            rate: Vector3::new(0.0, 0.0, w),
            specific_force: centripetal_body - r.transpose() * Vector3::new(0.0, 0.0, G),
            field_ut: r.transpose() * earth_field_ned_ut(49.0, 65f64.to_radians()),
            left_m: (self.radius_m + B / 2.0) * th,
            right_m: (self.radius_m - B / 2.0) * th,
        }
    }

    pub fn pose(&self, t: f64, mse: f64) -> PoseMse {
        let tr = self.at(t);
        PoseMse {
            position_m: tr.p,
            attitude: euler_of(&spatial_from_rotation(&tr.r, tr.p)),
            mse_position_m2: Vector3::repeat(mse),
            mse_attitude_rad2: Euler::new(mse, mse, mse),
        }
    }
}

/// Feed `steps` samples at `rate_hz` of the motion's exact data into `stream`: odometry, IMU,
/// magnetometer every `mag_every` samples and a landmark fix every 200 (0 = neither). Returns the worst position (m) and angle (rad) errors.
pub fn run_exact<E: Estimator>(
    stream: &mut Stream<E>,
    motion: &SlopeCircle,
    steps: usize,
    rate_hz: f64,
    mag_every: usize,
) -> (f64, f64) {
    let (mut worst_p, mut worst_a) = (0.0f64, 0.0f64);
    for k in 0..steps {
        let t = k as f64 / rate_hz;
        #[expect(clippy::cast_possible_truncation, reason = "a sample period in ns fits in i64")]
        let tn = i64::try_from(k).unwrap() * (1e9 / rate_hz).round() as i64;
        let tr = motion.at(t);
        let mut check = |o: &crate::StepOutput| {
            let truth = motion.at(o.t_nanos as f64 / 1e9);
            let te = euler_of(&spatial_from_rotation(&truth.r, truth.p));
            worst_p = worst_p.max((o.pose.position_m - truth.p).norm());
            for (a, b) in [
                (o.pose.attitude.roll_rad, te.roll_rad),
                (o.pose.attitude.pitch_rad, te.pitch_rad),
                (o.pose.attitude.yaw_rad, te.yaw_rad),
            ] {
                worst_a = worst_a.max(crate::fusion::angle_diff(a, b).abs());
            }
        };
        stream
            .push(tn, &Measurement::Odometry { left_m: tr.left_m, right_m: tr.right_m }, &mut check)
            .unwrap();
        stream
            .push(
                tn,
                &Measurement::Imu { gyro_rad_per_s: Some(tr.rate), accel_m_per_s2: Some(tr.specific_force) },
                &mut check,
            )
            .unwrap();
        if mag_every > 0 && k % mag_every == 0 {
            stream.push(tn, &Measurement::Mag { field_ut: tr.field_ut }, &mut check).unwrap();
        }
        // An exact landmark fix once a second, with the paper's 5 mm / 0.10 rad MSE.
        if mag_every > 0 && k % 200 == 100 {
            let e = euler_of(&spatial_from_rotation(&tr.r, tr.p));
            let fix = crate::landmark::LandmarkFix {
                x_m: tr.p.x,
                y_m: tr.p.y,
                yaw_rad: e.yaw_rad,
                mse_x_m2: 2.5e-5,
                mse_y_m2: 2.5e-5,
                mse_yaw_rad2: 0.01,
            };
            stream.push(tn, &Measurement::Landmark(fix), &mut check).unwrap();
        }
    }
    (worst_p, worst_a)
}

pub fn stream_params() -> StreamParams {
    StreamParams::default()
}

/// The paper's robot with the test circle's axle width [`B`].
pub fn robot() -> crate::params::RobotParams {
    let mut r = crate::params::RobotParams::default();
    r.odometry.axle_width_m = B;
    r
}
