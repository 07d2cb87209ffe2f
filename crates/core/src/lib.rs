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
//!   exactly; durations handed to the equations are `Real` seconds (`dt_secs`).
//!
//! ## Precision
//! Every real is a [`Real`]: `f64`, or `f32` with the crate's `f32` feature for FPUs that have
//! single precision only (the sibling package `locfuse-core-f32` is this crate built with it;
//! the repository's `docs/precision.md` measures what it changes).
//!
//! ## What the crate does not do
//! No allocation, no I/O, no clock, no random numbers. All transcendental functions come from the
//! pure-Rust [`libm`] crate, so the same inputs give the same bits on every platform.
#![no_std]
#![warn(clippy::std_instead_of_core, clippy::alloc_instead_of_core)]

#[cfg(any(test, feature = "__leak_std_for_guard_test"))]
extern crate std;

/// The core's real number: `f64`, or `f32` with the `f32` feature (for single-precision FPUs;
/// the sibling package `locfuse-core-f32` is this crate built with it).
#[cfg(not(feature = "f32"))]
pub type Real = f64;
/// The core's real number: `f64`, or `f32` with the `f32` feature (for single-precision FPUs;
/// the sibling package `locfuse-core-f32` is this crate built with it).
#[cfg(feature = "f32")]
pub type Real = f32;

// The sibling package `locfuse-core-f32` builds these sources; without its `f32` feature it
// would be the double-precision core under a single-precision name.
const _: () = assert!(
    cfg!(feature = "f32") || !str_eq(env!("CARGO_CRATE_NAME"), "locfuse_core_f32"),
    "locfuse-core-f32 needs its `f32` feature"
);

/// `a == b` in a constant.
const fn str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// A number for a message, in the fewest digits that read back as it: as Rust writes it
/// (`-1200`, `0.0205`), with an exponent where that would take more than about 20 digits
/// (`1e308`, not its 309 digits; `1e-300`). No allocation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Short(pub f64);

impl core::fmt::Display for Short {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let v = self.0;
        if v == 0.0 || !v.is_finite() || (1e-5..1e16).contains(&v.abs()) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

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
    Correction, Estimator, Measurement, Outcome, Propagation, Rejection, SensorKind, SensorSet, StepInput,
    StepOutput, Stream,
};
pub use fusion::Estimate;
pub use params::RobotParams;
pub use pose::{Euler, PoseMse};

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use std::string::ToString;

    use super::Short;

    proptest! {
        /// A number in a message reads back as itself and is short, however large or small.
        #[test]
        fn a_short_number_reads_back_and_is_short(bits in any::<u64>()) {
            let v = f64::from_bits(bits);
            prop_assume!(v.is_finite());
            let s = Short(v).to_string();
            prop_assert_eq!(s.parse::<f64>().map(f64::to_bits), Ok(v.to_bits()), "{}", s);
            prop_assert!(s.len() <= 24, "{}", s);
        }
    }

    #[test]
    fn short_numbers_are_written_as_rust_writes_them_or_with_an_exponent() {
        for (v, text) in [
            (-1200.0, "-1200"),
            (0.0205, "0.0205"),
            (1e9, "1000000000"),
            (1e308, "1e308"),
            (-1e-300, "-1e-300"),
            (f64::NAN, "NaN"),
        ] {
            assert_eq!(Short(v).to_string(), text);
        }
    }
}
