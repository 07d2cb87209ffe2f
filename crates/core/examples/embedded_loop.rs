//! A microcontroller-style loop over `locfuse-core` alone: what firmware on the robot would run.
//!
//! The robot drives a circle of radius [`RADIUS_M`] at [`SPEED_M_PER_S`] on level ground, so the
//! truth is known in closed form. "Interrupt handlers" put stamped samples into a fixed-size
//! queue as the sensors produce them (IMU at 200 Hz, odometry at 20 Hz, magnetometer at 15 Hz, a
//! landmark fix every 5 s); the main loop's body, [`fuse_pending`], drains the queue into the
//! [`Stream`] and keeps the latest pose. Everything above `main` is `no_std`-style: no
//! allocation, no I/O, no std float methods (the trigonometry is `lf::math`). The
//! samples carry a small deterministic noise (an xorshift generator), so the estimator has work
//! to do.
//!
//! At the end the pose error against the closed-form truth is printed, and the example exits
//! with status 1 if the largest error over the run (after the first second) exceeds
//! [`MAX_POSITION_ERROR_M`] or [`MAX_ANGLE_ERROR_RAD`]: running it is a test.
//!
//! The same source runs on the double-precision core and, built by the sibling package, on the
//! single-precision one (`Real = f32`), which is what a Cortex-M4F's FPU computes:
//!
//!     cargo run --release -p locfuse-core --example embedded_loop
//!     cargo run --release -p locfuse-core-f32 --example embedded_loop_f32

#[cfg(not(feature = "f32"))]
use locfuse_core as lf;
#[cfg(feature = "f32")]
use locfuse_core_f32 as lf;

use lf::Real;
use lf::estimator::StreamParams;
use lf::landmark::LandmarkFix;
use lf::math::{atan2, cos, sin, sin_cos, sq};
use lf::mse_fusion::{MseFusion, MseFusionParams};
use lf::params::{AccelParams, GyroParams, MagParams, OdometryParams, RobotParams};
use lf::{Euler, Measurement, PoseMse, SensorSet, StepOutput, Stream};
use nalgebra::Vector3;

/// Radius of the circle (m).
const RADIUS_M: Real = 0.5;
/// Forward speed (m/s).
const SPEED_M_PER_S: Real = 0.1;
/// Odometric axle width (m).
const AXLE_WIDTH_M: Real = 0.053;
/// Earth field: total intensity (µT) and inclination (rad), declination 0.
const FIELD_UT: Real = 49.0;
const INCLINATION_RAD: Real = 65.0 * (lf::math::PI / 180.0);
const GRAVITY_M_PER_S2: Real = 9.81;
/// Sample periods (ns).
const IMU_PERIOD_NS: i64 = 5_000_000; // 200 Hz
const ODOMETRY_PERIOD_NS: i64 = 50_000_000; // 20 Hz
const MAG_PERIOD_NS: i64 = 66_666_667; // 15 Hz
const LANDMARK_PERIOD_NS: i64 = 5_000_000_000; // every 5 s
/// Length of the run (ns): two laps (a lap takes 2π·R/v ≈ 31.4 s).
const DURATION_NS: i64 = 63_000_000_000;
/// White noise RMS of the samples (uniform, so ±√3·RMS).
const GYRO_NOISE_RAD_PER_S: Real = 0.01;
const ACCEL_NOISE_M_PER_S2: Real = 0.05;
const MAG_NOISE_UT: Real = 1.0;
const LANDMARK_POSITION_RMS_M: Real = 0.005;
const LANDMARK_HEADING_RMS_RAD: Real = 0.05;
/// Scale error of the left wheel's distance (relative): constant slip, which turns the
/// odometry's heading away from the truth unless the other sensors correct it.
const LEFT_WHEEL_SCALE_ERROR: Real = 0.01;

/// The bounds this example checks, over the run after its first second: largest horizontal
/// position error (m) and largest roll, pitch or yaw error (rad).
const MAX_POSITION_ERROR_M: Real = 0.03;
const MAX_ANGLE_ERROR_RAD: Real = 0.03;

/// Yaw rate of the circle (rad/s): positive turns right (FRD/NED), towards +y (east).
const YAW_RATE_RAD_PER_S: Real = SPEED_M_PER_S / RADIUS_M;

/// The closed-form truth at `t` (s): position (m), yaw (rad). Start at the origin heading north.
fn truth(t_s: Real) -> (Real, Real, Real) {
    let yaw = YAW_RATE_RAD_PER_S * t_s;
    let (s, c) = sin_cos(yaw);
    (RADIUS_M * s, RADIUS_M * (1.0 - c), yaw)
}

/// A deterministic noise source (xorshift64), uniform in ±√3·rms.
struct Noise(u64);
impl Noise {
    fn next(&mut self, rms: Real) -> Real {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        #[expect(clippy::cast_precision_loss, reason = "53 bits of a 64-bit draw are plenty")]
        let u = (self.0 >> 11) as Real / (1u64 << 53) as Real;
        (2.0 * u - 1.0) * lf::math::sqrt(3.0) * rms
    }
}

/// What the interrupt handlers leave for the main loop: a fixed-size FIFO, no allocation.
struct Queue {
    items: [Option<(i64, Measurement)>; 8],
    len: usize,
}
impl Queue {
    const fn new() -> Self {
        Self { items: [None; 8], len: 0 }
    }
    /// Called from an "interrupt handler"; a full queue drops the sample (and says so).
    fn push(&mut self, t_nanos: i64, m: Measurement) -> bool {
        if self.len == self.items.len() {
            return false;
        }
        self.items[self.len] = Some((t_nanos, m));
        self.len += 1;
        true
    }
}

/// The main loop's body: every queued sample into the stream, each pose that comes out to
/// `on_pose` (an IMU sample waits for the odometry of its time, so one push may give several).
/// Returns how many samples the stream refused (an implausible value, a gated sample).
fn fuse_pending(
    stream: &mut Stream<MseFusion>,
    queue: &mut Queue,
    mut on_pose: impl FnMut(&StepOutput),
) -> u32 {
    let mut refused = 0;
    for slot in &mut queue.items[..queue.len] {
        if let Some((t, m)) = slot.take()
            && stream.push(t, &m, &mut on_pose).is_err()
        {
            refused += 1;
        }
    }
    queue.len = 0;
    refused
}

/// The sensors' handlers for the instant `t` (ns): each pushes its sample when it is due.
fn interrupts(t: i64, noise: &mut Noise, queue: &mut Queue) -> bool {
    #[expect(clippy::cast_precision_loss, reason = "stamps below 2^53 ns")]
    let t_s = t as Real * 1e-9;
    let (x, y, yaw) = truth(t_s);
    let mut ok = true;
    if t % ODOMETRY_PERIOD_NS == 0 {
        // Cumulative wheel distances; the left wheel is outside the right turn.
        let half = 0.5 * YAW_RATE_RAD_PER_S * AXLE_WIDTH_M;
        let left = (SPEED_M_PER_S + half) * t_s * (1.0 + LEFT_WHEEL_SCALE_ERROR);
        let right = (SPEED_M_PER_S - half) * t_s;
        ok &= queue.push(t, Measurement::Odometry { left_m: left, right_m: right });
    }
    if t % IMU_PERIOD_NS == 0 {
        let g = Vector3::new(
            noise.next(GYRO_NOISE_RAD_PER_S),
            noise.next(GYRO_NOISE_RAD_PER_S),
            YAW_RATE_RAD_PER_S + noise.next(GYRO_NOISE_RAD_PER_S),
        );
        // Specific force in FRD: the centripetal v²/R to the right (+y), minus gravity (down).
        let a = Vector3::new(
            noise.next(ACCEL_NOISE_M_PER_S2),
            sq(SPEED_M_PER_S) / RADIUS_M + noise.next(ACCEL_NOISE_M_PER_S2),
            -GRAVITY_M_PER_S2 + noise.next(ACCEL_NOISE_M_PER_S2),
        );
        ok &= queue.push(t, Measurement::Imu { gyro_rad_per_s: Some(g), accel_m_per_s2: Some(a) });
    }
    if t % MAG_PERIOD_NS < IMU_PERIOD_NS {
        // The NED field [F cos I, 0, F sin I] in the level body turned by yaw.
        let h = FIELD_UT * cos(INCLINATION_RAD);
        let (s, c) = sin_cos(yaw);
        let b = Vector3::new(h * c, -h * s, FIELD_UT * sin(INCLINATION_RAD))
            + Vector3::new(noise.next(MAG_NOISE_UT), noise.next(MAG_NOISE_UT), noise.next(MAG_NOISE_UT));
        ok &= queue.push(t, Measurement::Mag { field_ut: b });
    }
    if t % LANDMARK_PERIOD_NS == 0 && t > 0 {
        let fix = LandmarkFix {
            x_m: x + noise.next(LANDMARK_POSITION_RMS_M),
            y_m: y + noise.next(LANDMARK_POSITION_RMS_M),
            yaw_rad: yaw + noise.next(LANDMARK_HEADING_RMS_RAD),
            mse_x_m2: sq(LANDMARK_POSITION_RMS_M),
            mse_y_m2: sq(LANDMARK_POSITION_RMS_M),
            mse_yaw_rad2: sq(LANDMARK_HEADING_RMS_RAD),
        };
        ok &= queue.push(t, Measurement::Landmark(fix));
    }
    ok
}

/// The estimator and its stream with fixed parameters (what firmware would compile in).
fn build() -> Result<Stream<MseFusion>, lf::mse_fusion::ParamError> {
    // The robot, once: the stream and the estimator read the same values.
    let robot = RobotParams {
        odometry: OdometryParams { axle_width_m: AXLE_WIDTH_M, rel_error: 0.02, ..OdometryParams::default() },
        gyro: GyroParams { rms_rad_per_s: GYRO_NOISE_RAD_PER_S, ..GyroParams::default() },
        accel: AccelParams {
            rms_m_per_s2: ACCEL_NOISE_M_PER_S2,
            gravity_m_per_s2: GRAVITY_M_PER_S2,
            ..AccelParams::default()
        },
        mag: MagParams {
            rms_ut: MAG_NOISE_UT,
            field_ut: Some(FIELD_UT),
            inclination_rad: Some(INCLINATION_RAD),
            ..MagParams::default()
        },
    };
    let params = MseFusionParams { robot, ..MseFusionParams::default() };
    let initial = PoseMse {
        position_m: Vector3::zeros(),
        attitude: Euler::new(0.0, 0.0, 0.0),
        mse_position_m2: Vector3::repeat(1e-6),
        mse_attitude_rad2: Euler::new(1e-4, 1e-4, 1e-4),
    };
    let stream_params = StreamParams { sensors: SensorSet::ALL, ..StreamParams::default() };
    Ok(Stream::new(MseFusion::new(params, initial)?, stream_params))
}

/// The largest errors so far: horizontal position (m), angle (rad).
#[derive(Default)]
struct Worst {
    position_m: Real,
    angle_rad: Real,
    poses: u64,
}

impl Worst {
    fn see(&mut self, o: &StepOutput) {
        #[expect(clippy::cast_precision_loss, reason = "stamps below 2^53 ns")]
        let t_s = o.t_nanos as Real * 1e-9;
        let (x, y, yaw) = truth(t_s);
        let p = o.pose;
        let dp = lf::math::sqrt(sq(p.position_m.x - x) + sq(p.position_m.y - y));
        let dyaw = atan2(sin(p.attitude.yaw_rad - yaw), cos(p.attitude.yaw_rad - yaw));
        let da = lf::math::abs(dyaw)
            .max(lf::math::abs(p.attitude.roll_rad))
            .max(lf::math::abs(p.attitude.pitch_rad));
        self.poses += 1;
        if t_s >= 1.0 {
            self.position_m = self.position_m.max(dp);
            self.angle_rad = self.angle_rad.max(da);
        }
    }
}

fn main() -> std::process::ExitCode {
    let mut stream = match build() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("embedded_loop: the fixed parameters are out of range: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let (mut queue, mut noise, mut worst) = (Queue::new(), Noise(0x9E37_79B9_7F4A_7C15), Worst::default());
    let (mut refused, mut dropped, mut latest) = (0u32, 0u32, None::<StepOutput>);
    // The firmware's timer: one tick per IMU period; the handlers fire, then the loop body runs.
    let mut t = 0;
    while t <= DURATION_NS {
        if !interrupts(t, &mut noise, &mut queue) {
            dropped += 1;
        }
        refused += fuse_pending(&mut stream, &mut queue, |o| {
            worst.see(o);
            latest = Some(*o);
        });
        t += IMU_PERIOD_NS;
    }
    stream.flush(|o| {
        worst.see(o);
        latest = Some(*o);
    });
    let Some(last) = latest else {
        eprintln!("embedded_loop: no pose came out");
        return std::process::ExitCode::FAILURE;
    };
    #[expect(clippy::cast_precision_loss, reason = "stamps below 2^53 ns")]
    let (x, y, yaw) = truth(last.t_nanos as Real * 1e-9);
    let yaw = atan2(sin(yaw), cos(yaw));
    let p = last.pose;
    println!(
        "embedded_loop: {} poses over {} s of a {RADIUS_M} m circle at {SPEED_M_PER_S} m/s",
        worst.poses,
        DURATION_NS / 1_000_000_000
    );
    println!(
        "  last pose at t = {:.3} s: x {:.4} m (true {x:.4}), y {:.4} m (true {y:.4}), yaw {:.4} rad (true {yaw:.4})",
        last.t_nanos as Real * 1e-9,
        p.position_m.x,
        p.position_m.y,
        p.attitude.yaw_rad,
    );
    println!(
        "  largest error after 1 s: position {:.4} m (bound {MAX_POSITION_ERROR_M}), roll/pitch/yaw {:.4} rad (bound {MAX_ANGLE_ERROR_RAD}); samples refused {refused}, dropped {dropped}",
        worst.position_m, worst.angle_rad
    );
    let pass = worst.position_m <= MAX_POSITION_ERROR_M
        && worst.angle_rad <= MAX_ANGLE_ERROR_RAD
        && refused == 0
        && dropped == 0
        && worst.poses > 0;
    if pass {
        println!("  ok");
        std::process::ExitCode::SUCCESS
    } else {
        eprintln!("embedded_loop: FAILED: an error beyond its bound, or samples refused or dropped");
        std::process::ExitCode::FAILURE
    }
}
