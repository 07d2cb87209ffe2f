//! One step of each estimator (the paper's method and the EKF) with every sensor present, at
//! 200 Hz.
//!
//! `cargo bench -p locfuse-core --bench step`. The allocation profiler reports the heap
//! allocations per step (there must be none). Each sample times 200 steps, so the timer's
//! resolution (about 20 ns here) does not dominate.

use divan::{AllocProfiler, Bencher, black_box};
use locfuse_core::ekf::{Ekf, EkfParams};
use locfuse_core::estimator::{Measurement, Stream, StreamParams, WheelStep};
use locfuse_core::landmark::LandmarkFix;
use locfuse_core::mse_fusion::{MseFusion, MseFusionParams, Variant};
use locfuse_core::odometry::OwnAcceleration;
use locfuse_core::{Estimator, Euler, PoseMse, StepInput};
use nalgebra::Vector3;

#[global_allocator]
static ALLOC: AllocProfiler = AllocProfiler::system();

fn main() {
    divan::main();
}

const N: usize = 1024;
const DT: f64 = 0.005;

fn initial() -> PoseMse {
    PoseMse {
        position_m: Vector3::zeros(),
        attitude: Euler::new(0.1, -0.2, 0.3),
        mse_position_m2: Vector3::repeat(1e-4),
        mse_attitude_rad2: Euler::new(1e-4, 1e-4, 1e-4),
    }
}

/// Inputs of a robot turning gently on a slope, every sensor present in every step (the worst
/// case: the magnetometer and landmarks normally arrive in a fraction of the steps).
fn inputs() -> Vec<StepInput> {
    (0..N)
        .map(|k| {
            let t = k as f64 * DT;
            StepInput {
                t_nanos: i64::try_from(k).unwrap_or(0) * 5_000_000,
                dt_secs: DT,
                wheels: Some(WheelStep::new(0.00052, 0.00048)),
                gyro_rad_per_s: Some(Vector3::new(0.01, -0.02, 0.15 + 0.01 * (t * 3.0).sin())),
                accel_m_per_s2: Some(Vector3::new(0.5, -1.7, -9.6)),
                own_accel: Some(OwnAcceleration {
                    speed_m_per_s: 0.1,
                    forward_m_per_s2: 0.01,
                    radial_m_per_s2: 0.015,
                    yaw_rate_rad_per_s: 0.15,
                }),
                mag: Some((Vector3::new(18.0, -6.0, 44.0), 0.002)),
                landmark: Some((
                    LandmarkFix {
                        x_m: 0.1 * t,
                        y_m: 0.001,
                        yaw_rad: 0.3,
                        mse_x_m2: 2.5e-5,
                        mse_y_m2: 2.5e-5,
                        mse_yaw_rad2: 0.01,
                    },
                    0.01,
                )),
                position_noise_m2: 0.0,
                odometry_in_set: true,
            }
        })
        .collect()
}

#[divan::bench(args = [Variant::Consistent, Variant::Paper], name = "step/mse_fusion", sample_size = 200, sample_count = 500)]
fn mse_fusion_step(bencher: Bencher<'_, '_>, variant: Variant) {
    let inputs = inputs();
    let mut f = MseFusion::new(MseFusionParams { variant, ..MseFusionParams::default() }, initial())
        .expect("default parameters are valid");
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % N;
        black_box(f.step(black_box(&inputs[k])))
    });
}

/// The default method's attitude stage: gyro, accelerometer, magnetometer and a landmark fix
/// in every step, no odometry (the steps it serves).
#[divan::bench(name = "step/mse_fusion_attitude_stage", sample_size = 200, sample_count = 500)]
fn mse_fusion_stage_step(bencher: Bencher<'_, '_>) {
    let inputs: Vec<StepInput> = inputs()
        .into_iter()
        .map(|i| StepInput { wheels: None, own_accel: None, odometry_in_set: false, ..i })
        .collect();
    let mut f = MseFusion::new(MseFusionParams::default(), initial()).expect("default parameters are valid");
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % N;
        black_box(f.step(black_box(&inputs[k])))
    });
}

#[divan::bench(name = "step/ekf", sample_size = 200, sample_count = 500)]
fn ekf_step(bencher: Bencher<'_, '_>) {
    let inputs = inputs();
    let mut f = Ekf::new(EkfParams::default(), initial()).expect("default parameters are valid");
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % N;
        black_box(f.step(black_box(&inputs[k])))
    });
}

/// The same through the [`Stream`]: odometry and IMU sample pushed, one step out.
#[divan::bench(name = "stream/mse_fusion_odometry_imu", sample_size = 200, sample_count = 500)]
fn mse_fusion_stream(bencher: Bencher<'_, '_>) {
    let f = MseFusion::new(MseFusionParams::default(), initial()).expect("default parameters are valid");
    let mut s = Stream::new(f, StreamParams::default());
    let mut k: i64 = 0;
    bencher.bench_local(|| {
        k += 1;
        let t = k * 5_000_000;
        let d = k as f64 * 0.0005;
        let _ = s.push(t, &Measurement::Odometry { left_m: d * 1.04, right_m: d * 0.96 }, |o| {
            black_box(o);
        });
        let imu = Measurement::Imu {
            gyro_rad_per_s: Some(Vector3::new(0.01, -0.02, 0.15)),
            accel_m_per_s2: Some(Vector3::new(0.5, -1.7, -9.6)),
        };
        let _ = s.push(t, &imu, |o| {
            black_box(o);
        });
    });
}
