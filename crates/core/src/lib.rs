//! # locfuse-core
//!
//! The `no_std` core of locfuse: the pose as a spatial matrix with mean-square-error (MSE)
//! propagation, the sensor subsystems and the estimators of
//! D. Nemec, V. Šimák, A. Janota, M. Hruboš, E. Bubeníková, *Precise localization of the mobile
//! wheeled robot using sensor fusion of odometry, visual artificial landmarks and inertial
//! sensors*, Robotics and Autonomous Systems 112 (2019) 168–177,
//! doi:10.1016/j.robot.2018.11.019.
//!
//! Equation numbers in the docs (`Eq. (24)`) are those of the paper, restated one by one in the
//! repository's `docs/method.md`; `docs/equations.md` maps each to the item and the test.
//!
//! ## Frames, angles, units
//! - The world frame is **NED** (x north, y east, z down); the body frame is **FRD** (x forward,
//!   y right, z down) with its origin in the middle of the odometric axle.
//! - Attitude is given by **Z-Y-X Euler angles**: roll α about x, pitch β about y, heading
//!   (yaw) γ about z, `R = Rz(γ)·Ry(β)·Rx(α)`. A positive γ turns the nose to the right
//!   (clockwise seen from above).
//! - A spatial matrix `T = [R p; 0 1]` is `world_from_body`: it maps body coordinates to world
//!   coordinates. Transforms are named `a_from_b` and compose right to left.
//! - Units are SI and radians everywhere; names carry the unit (`_m`, `_rad`, `_rad_per_s`,
//!   `_m_per_s2`, `_ut`, `_px`); MSEs carry the squared unit (`mse_yaw_rad2`).
//! - Time stamps are integer nanoseconds (`t_nanos: i64`), so streams at 15 Hz and 200 Hz merge
//!   exactly; durations handed to the equations are `f64` seconds (`dt_secs`).
//!
//! ## What the crate does not do
//! No allocation, no I/O, no clock, no random numbers. All transcendental functions come from the
//! pure-Rust [`libm`] crate, so the same inputs give the same bits on every platform.
#![no_std]
#![warn(clippy::std_instead_of_core, clippy::alloc_instead_of_core)]

#[cfg(any(test, feature = "__leak_std_for_guard_test"))]
extern crate std;

pub mod accel;
pub mod attitude;
pub mod camera;
pub mod ekf;
pub mod estimator;
pub mod frames;
pub mod fusion;
pub mod gate;
pub mod gyro;
pub mod landmark;
pub mod mag;
pub mod math;
pub mod measurement;
pub mod mse_fusion;
pub mod odometry;
pub mod params;
pub mod pose;
pub mod stream;
#[cfg(test)]
mod testutil;

pub use estimator::{
    Estimator, Measurement, Outcome, Rejection, SensorKind, SensorSet, StepInput, StepOutput, Stream,
};
pub use fusion::Estimate;
pub use params::RobotParams;
pub use pose::{Euler, PoseMse};
