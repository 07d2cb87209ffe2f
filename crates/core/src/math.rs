//! Real-number functions for the `no_std` core, all from the pure-Rust [`libm`] crate.
//!
//! Using `libm` on every platform (instead of the platform's own `libm` through `std`) gives
//! bit-identical results across operating systems, which the simulator's determinism relies on.

pub use core::f64::consts::PI;

/// `2π`.
pub const TAU: f64 = 2.0 * PI;

/// Sine of an angle in radians.
#[inline]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}
/// Cosine of an angle in radians.
#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}
/// Sine and cosine together.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}
/// Tangent of an angle in radians.
#[inline]
pub fn tan(x: f64) -> f64 {
    libm::tan(x)
}
/// Four-quadrant arctangent of `y/x` in `[−π, π]`; `atan2(0, 0) = 0`.
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}
/// Arcsine in `[−π/2, π/2]`; the argument is clamped to `[−1, 1]` first, so rounding just
/// outside the domain gives ±π/2 instead of NaN.
#[inline]
pub fn asin_clamped(x: f64) -> f64 {
    libm::asin(x.clamp(-1.0, 1.0))
}
/// Square root; `sqrt` of a negative number is NaN, so callers pass squares or sums of squares.
#[inline]
pub fn sqrt(x: f64) -> f64 {
    libm::sqrt(x)
}
/// Round half away from zero.
#[inline]
pub fn round(x: f64) -> f64 {
    libm::round(x)
}
/// Absolute value.
#[inline]
pub fn abs(x: f64) -> f64 {
    libm::fabs(x)
}
/// `x²`.
#[inline]
pub fn sq(x: f64) -> f64 {
    x * x
}
