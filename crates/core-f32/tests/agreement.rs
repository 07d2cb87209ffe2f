//! The single-precision core (`locfuse_core_f32`, `Real = f32`) against the double-precision one
//! (`locfuse_core`) and against closed-form truth: its functions agree to a few units in f32's
//! last place, its camera model inverts its distortion, and both estimators fed the same samples
//! follow the same track.
#![expect(clippy::cast_possible_truncation, reason = "rounding f64 inputs to f32 is what is tested")]

use locfuse_core as d;
use locfuse_core_f32 as s;

/// f32's unit in the last place at 1.
const EPS32: f64 = f32::EPSILON as f64;

/// `n` points spread evenly over `[lo, hi]`.
fn grid(lo: f64, hi: f64, n: u32) -> impl Iterator<Item = f64> {
    (0..=n).map(move |k| lo + (hi - lo) * f64::from(k) / f64::from(n))
}

/// A sensor set crosses between the two cores by its bits, kind for kind; bits beyond the kinds
/// are dropped.
#[test]
fn sensor_sets_cross_between_the_cores() {
    for bits in 0..32_u8 {
        let a = d::SensorSet::from_bits(bits);
        let b = s::SensorSet::from_bits(a.bits());
        for (ka, kb) in d::SensorKind::ALL.into_iter().zip(s::SensorKind::ALL) {
            assert_eq!(a.contains(ka), b.contains(kb), "{bits:#b} {ka}");
            assert_eq!(a.contains(ka), bits & (1 << ka.index()) != 0, "{bits:#b} {ka}");
        }
    }
    assert_eq!(d::SensorSet::from_bits(0xff), d::SensorSet::ALL);
}

#[test]
fn the_real_type_is_single_precision() {
    assert_eq!(size_of::<s::Real>(), 4);
    assert_eq!(size_of::<d::Real>(), 8);
}

/// The short series of the small-difference readings hold in f32 as in f64: within a few f32
/// ulp of the double-precision `libm` values.
#[test]
fn the_near_angle_readings_agree_with_double_precision() {
    let mut worst = (0.0_f64, 0.0_f64);
    for theta in grid(-3.1, 3.1, 400) {
        for dr in grid(-0.2, 0.2, 40) {
            let r = d::fusion::wrap_angle(theta - dr);
            let (rf, tf) = (r as f32, theta as f32);
            let (y, x) = (f64::from(tf).sin(), f64::from(tf).cos());
            let a = s::math::atan2_near(y as f32, x as f32, rf, s::math::sin_cos(rf));
            let e = d::fusion::angle_diff(f64::from(a), f64::from(tf)).abs() / (std::f64::consts::PI * EPS32);
            worst.0 = worst.0.max(e);
            let (sn, cs) = s::math::sin_cos_near(tf, rf, s::math::sin_cos(rf));
            let e =
                (f64::from(sn) - f64::from(tf).sin()).abs().max((f64::from(cs) - f64::from(tf).cos()).abs());
            worst.1 = worst.1.max(e / EPS32);
        }
    }
    assert!(worst.0 <= 4.0, "atan2_near: {} ulp of π", worst.0);
    assert!(worst.1 <= 4.0, "sin_cos_near: {} ulp", worst.1);
}

/// T → Euler → T in f32 returns the angles to a few f32 ulp of π, away from gimbal lock.
#[test]
fn euler_round_trip_in_single_precision() {
    let mut worst = 0.0_f64;
    for roll in grid(-3.0, 3.0, 24) {
        for pitch in grid(-1.4, 1.4, 24) {
            for yaw in grid(-3.0, 3.0, 24) {
                let e = s::Euler::new(roll as f32, pitch as f32, yaw as f32);
                let back = s::pose::euler_of(&s::pose::spatial_from_euler(e, nalgebra::Vector3::zeros()));
                for (a, b) in
                    [(back.roll_rad, e.roll_rad), (back.pitch_rad, e.pitch_rad), (back.yaw_rad, e.yaw_rad)]
                {
                    worst = worst.max(d::fusion::angle_diff(f64::from(a), f64::from(b)).abs());
                }
            }
        }
    }
    // Near |pitch| = 1.4 rad the roll and yaw are read from entries scaled by cos(pitch) ≈ 0.17,
    // so the error there is a few times f32's.
    assert!(worst <= 64.0 * EPS32, "{worst} rad");
}

/// The camera's distortion inverts in f32: its Newton iteration stops at f32's rounding, not at
/// f64's (with the double-precision tolerance it never converged and every pixel was refused).
#[test]
fn the_distortion_model_inverts_in_single_precision() {
    let cam = s::camera::PinholeCamera {
        width_px: 640,
        height_px: 480,
        focal_px: 400.0,
        cx_px: 319.5,
        cy_px: 239.5,
        k1: -0.28,
        k2: 0.07,
        position_m: nalgebra::Vector3::zeros(),
        mount: s::Euler::new(std::f32::consts::PI, 0.0, 0.0),
        ceiling_height_m: 3.0,
        mark_size_m: 0.1,
    };
    let mut n = 0;
    for u in grid(0.0, 639.0, 32) {
        for v in grid(0.0, 479.0, 24) {
            let (x, y) = cam.normalized_from_pixel(u as f32, v as f32).expect("inverts");
            let (u2, v2) = cam.pixel_from_normalized(x, y).expect("projects");
            assert!(
                (f64::from(u2) - u).abs() < 1e-3 && (f64::from(v2) - v).abs() < 1e-3,
                "{u} {v}: {u2} {v2}"
            );
            n += 1;
        }
    }
    assert_eq!(n, 33 * 25);
}

/// `(t_nanos, kind, values)` in f64: kind 0 odometry (left, right m), 1 IMU (gyro rad/s, accel
/// m/s²), 2 magnetometer (µT), 3 landmark fix (x m, y m, yaw rad).
type Sample = (i64, u8, [f64; 6]);

/// Samples of a robot driving a circle of radius 1 m at 0.3 m/s on level ground, with small
/// deterministic noise: cumulative wheel distances at 20 Hz, IMU at 200 Hz, magnetometer at
/// 25 Hz, a landmark fix every 4 s, as [`Sample`]s; and the truth `t (s) → (x, y, yaw)`.
fn circle_samples(duration_s: i64) -> (Vec<Sample>, impl Fn(f64) -> (f64, f64, f64)) {
    const R: f64 = 1.0;
    const V: f64 = 0.3;
    const B: f64 = 0.2;
    let w = V / R;
    let truth = move |t: f64| (R * (w * t).sin(), R * (1.0 - (w * t).cos()), w * t);
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut noise = move |rms: f64| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 12f64.sqrt() * rms
    };
    let (f, inc) = (49.0_f64, 65f64.to_radians());
    let mut out = Vec::new();
    for k in 0..=duration_s * 200 {
        let t_nanos = k * 5_000_000;
        let t = t_nanos as f64 * 1e-9;
        let (x, y, yaw) = truth(t);
        if k % 10 == 0 {
            let left = (V + 0.5 * w * B) * t * 1.003;
            let right = (V - 0.5 * w * B) * t;
            out.push((t_nanos, 0, [left, right, 0.0, 0.0, 0.0, 0.0]));
        }
        out.push((
            t_nanos,
            1,
            [
                noise(0.005),
                noise(0.005),
                w + noise(0.005),
                noise(0.03),
                V * w + noise(0.03),
                -9.81 + noise(0.03),
            ],
        ));
        if k % 8 == 0 {
            let h = f * inc.cos();
            let b = [h * yaw.cos() + noise(0.5), -h * yaw.sin() + noise(0.5), f * inc.sin() + noise(0.5)];
            out.push((t_nanos, 2, [b[0], b[1], b[2], 0.0, 0.0, 0.0]));
        }
        if k % 800 == 0 && k > 0 {
            out.push((t_nanos, 3, [x + noise(0.01), y + noise(0.01), yaw + noise(0.02), 0.0, 0.0, 0.0]));
        }
    }
    (out, truth)
}

/// One estimator of one precision over the samples: the last pose of every output stamp as
/// `(t_nanos, x, y, yaw, mse_x, mse_yaw)` in f64.
macro_rules! run {
    ($lf:ident, $samples:expr, $ekf:expr) => {{
        use nalgebra::Vector3;
        type R = $lf::Real;
        let robot = $lf::params::RobotParams {
            odometry: $lf::params::OdometryParams {
                axle_width_m: 0.2,
                rel_error: 0.01,
                ..Default::default()
            },
            gyro: $lf::params::GyroParams { rms_rad_per_s: 0.005, ..Default::default() },
            accel: $lf::params::AccelParams { rms_m_per_s2: 0.03, ..Default::default() },
            mag: $lf::params::MagParams {
                rms_ut: 0.5,
                field_ut: Some(49.0),
                inclination_rad: Some(R::to_radians(65.0)),
                ..Default::default()
            },
        };
        let init = $lf::PoseMse {
            position_m: Vector3::zeros(),
            attitude: $lf::Euler::new(0.0, 0.0, 0.0),
            mse_position_m2: Vector3::repeat(1e-6),
            mse_attitude_rad2: $lf::Euler::new(1e-4, 1e-4, 1e-4),
        };
        let sp = $lf::estimator::StreamParams::default();
        let mut poses = Vec::new();
        let mut keep = |o: &$lf::StepOutput| {
            let p = o.pose;
            poses.push((
                o.t_nanos,
                f64::from(p.position_m.x),
                f64::from(p.position_m.y),
                f64::from(p.attitude.yaw_rad),
                f64::from(p.mse_position_m2.x),
                f64::from(p.mse_attitude_rad2.yaw_rad),
            ));
        };
        let measurement = |kind: u8, v: &[f64; 6]| {
            let v = v.map(|x| x as R);
            match kind {
                0 => $lf::Measurement::Odometry { left_m: v[0], right_m: v[1] },
                1 => $lf::Measurement::Imu {
                    gyro_rad_per_s: Some(Vector3::new(v[0], v[1], v[2])),
                    accel_m_per_s2: Some(Vector3::new(v[3], v[4], v[5])),
                },
                2 => $lf::Measurement::Mag { field_ut: Vector3::new(v[0], v[1], v[2]) },
                _ => $lf::Measurement::Landmark($lf::landmark::LandmarkFix {
                    x_m: v[0],
                    y_m: v[1],
                    yaw_rad: v[2],
                    mse_x_m2: 1e-4,
                    mse_y_m2: 1e-4,
                    mse_yaw_rad2: 4e-4,
                }),
            }
        };
        if $ekf {
            let p = $lf::ekf::EkfParams { robot, ..Default::default() };
            let mut st = $lf::Stream::new($lf::ekf::Ekf::new(p, init).unwrap(), sp);
            for (t, k, v) in $samples {
                st.push(*t, &measurement(*k, v), &mut keep).unwrap();
            }
            st.flush(&mut keep);
        } else {
            let p = $lf::mse_fusion::MseFusionParams { robot, ..Default::default() };
            let mut st = $lf::Stream::new($lf::mse_fusion::MseFusion::new(p, init).unwrap(), sp);
            for (t, k, v) in $samples {
                st.push(*t, &measurement(*k, v), &mut keep).unwrap();
            }
            st.flush(&mut keep);
        }
        poses
    }};
}

/// Both estimators in f32 follow the f64 ones over 120 s (four laps, 2 400 odometry, 24 000
/// IMU, 3 000 magnetometer samples, 30 fixes): the poses agree to a millimetre and a
/// milliradian and the reported MSEs to a few per cent, and both stay as close to the
/// closed-form truth as the f64 ones.
#[test]
fn both_estimators_in_f32_follow_the_f64_ones_on_a_circle() {
    let (samples, truth) = circle_samples(120);
    for ekf in [false, true] {
        let a = run!(d, &samples, ekf);
        let b = run!(s, &samples, ekf);
        assert_eq!(a.len(), b.len());
        assert!(a.len() >= 24_000, "{}", a.len());
        let (mut dp, mut dyaw, mut dmse, mut err64, mut err32) =
            (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
        for (p, q) in a.iter().zip(&b) {
            assert_eq!(p.0, q.0);
            dp = dp.max((p.1 - q.1).abs()).max((p.2 - q.2).abs());
            dyaw = dyaw.max(d::fusion::angle_diff(p.3, q.3).abs());
            dmse = dmse.max(((p.4 - q.4) / p.4).abs()).max(((p.5 - q.5) / p.5).abs());
            let (x, y, _) = truth(p.0 as f64 * 1e-9);
            err64 = err64.max(((p.1 - x).powi(2) + (p.2 - y).powi(2)).sqrt());
            err32 = err32.max(((q.1 - x).powi(2) + (q.2 - y).powi(2)).sqrt());
        }
        let name = if ekf { "ekf" } else { "mse" };
        eprintln!(
            "{name}: f32 − f64 at most {dp:.2e} m, {dyaw:.2e} rad, MSE {dmse:.2e} rel; error {err64:.4} / {err32:.4} m"
        );
        assert!(dp <= 2.5e-4 && dyaw <= 2.5e-4 && dmse <= 1e-3, "{name}: {dp} m {dyaw} rad {dmse}");
        assert!(err64 < 0.05 && err32 <= err64 + 1e-3, "{name}: {err64} {err32}");
    }
}

/// The EKF in f32 turning in place on odometry alone for 1 000 s: its unobserved roll and pitch
/// variances stop at π² instead of overflowing f32 (they did after about 290 s here, and the
/// stream refused every later step).
#[test]
fn the_f32_ekf_survives_unobserved_angles() {
    let sp = s::estimator::StreamParams::default();
    let init = s::PoseMse {
        position_m: nalgebra::Vector3::zeros(),
        attitude: s::Euler::new(0.0, 0.0, 0.0),
        mse_position_m2: nalgebra::Vector3::repeat(1e-4),
        mse_attitude_rad2: s::Euler::new(1e-4, 1e-4, 1e-4),
    };
    let mut st = s::Stream::new(s::ekf::Ekf::new(s::ekf::EkfParams::default(), init).unwrap(), sp);
    let v = 0.5 * 2.6 * 0.053_f32;
    for k in 0..=20_000_i64 {
        let d = v * k as f32 * 0.05;
        st.push(k * 50_000_000, &s::Measurement::Odometry { left_m: d, right_m: -d }, |_| ()).unwrap();
    }
    let p = s::Estimator::pose(st.estimator());
    assert!(p.is_finite(), "{p:?}");
    let m = p.mse_attitude_rad2;
    assert!(m.roll_rad > 1.0 && m.roll_rad <= 9.87 && m.pitch_rad <= 9.87, "{m:?}");
}
