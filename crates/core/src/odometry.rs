//! Differential-drive odometry, Eqs. (12)–(24) and (69), and the robot's own speed and
//! acceleration from odometry, Eqs. (60)–(63).
//!
//! Signs (FRD): a left wheel that travels further than the right one turns the nose right,
//! which is a positive heading increment (Eq. (13)) and a positive lateral displacement Δy'
//! (Eq. (16)).

use crate::Real;
use nalgebra::Vector3;

use crate::math::{TAU, abs, sin_cos_near};
use crate::pose::{AngleEntries, ElementMse, Mat4, RotationEntries, Squared, mse_of_product};

/// Distance travelled by a wheel for a count of encoder steps, Eqs. (12) and (69):
/// `Δs = R_wheel·Δφ` with `Δφ = 2π·ticks/N_odo`.
pub fn wheel_distance_m(ticks: Real, ticks_per_turn: Real, wheel_radius_m: Real) -> Real {
    TAU * wheel_radius_m * ticks / ticks_per_turn
}

/// A hardware encoder counter of `bits` bits (16, 32 or 64), signed or unsigned, unwrapped into
/// a count that does not wrap: each reading's difference from the previous one is taken modulo
/// 2^bits into `[−2^(bits−1), 2^(bits−1))`, which is the same for a signed and an unsigned
/// counter. A wheel would have to turn 2^(bits−1) counts between two samples to fool it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickCounter {
    bits: u32,
    last_raw: Option<i64>,
    total: i64,
    wraps: u64,
}

/// Why a counter reading cannot be taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TickError {
    /// The width is not 16, 32 or 64 bits.
    Width(u32),
    /// The reading does not fit a counter of this width, signed or unsigned.
    OutOfRange {
        /// The reading.
        raw: i64,
        /// The counter's width.
        bits: u32,
    },
}

impl core::fmt::Display for TickError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Width(b) => write!(f, "a counter of {b} bits: 16, 32 or 64 expected"),
            Self::OutOfRange { raw, bits } => {
                write!(f, "{raw} does not fit a {bits}-bit counter, signed or unsigned")
            }
        }
    }
}

impl core::error::Error for TickError {}

impl TickCounter {
    /// A counter of `bits` bits.
    ///
    /// # Errors
    /// A width other than 16, 32 or 64.
    pub const fn new(bits: u32) -> Result<Self, TickError> {
        match bits {
            16 | 32 | 64 => Ok(Self { bits, last_raw: None, total: 0, wraps: 0 }),
            _ => Err(TickError::Width(bits)),
        }
    }

    /// The unwrapped count after `raw`; the first reading is the origin of the count as it
    /// is (so a log's cumulative counts keep their value).
    ///
    /// # Errors
    /// A reading outside `[−2^(bits−1), 2^bits)`; the counter is unchanged.
    pub fn unwrap(&mut self, raw: i64) -> Result<i64, TickError> {
        if self.bits < 64 {
            let lo = -(1i64 << (self.bits - 1));
            let hi = 1i64 << self.bits;
            if raw < lo || raw >= hi {
                return Err(TickError::OutOfRange { raw, bits: self.bits });
            }
        }
        let Some(last) = self.last_raw.replace(raw) else {
            self.total = raw;
            return Ok(raw);
        };
        let d = raw.wrapping_sub(last);
        let d = if self.bits == 64 {
            d
        } else {
            let m = 1i64 << self.bits;
            let half = m >> 1;
            (d % m + m + half) % m - half
        };
        if raw.checked_sub(last) != Some(d) {
            self.wraps += 1;
        }
        self.total = self.total.wrapping_add(d);
        Ok(self.total)
    }

    /// How many times the counter has wrapped around so far.
    pub const fn wraps(&self) -> u64 {
        self.wraps
    }
}

/// The pose increment of one odometry step in the body frame of the step's start, with its
/// MSEs, Eqs. (13)–(16) and (19)–(21).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OdometryIncrement {
    /// Forward displacement Δx' (m), Eq. (15).
    pub dx_m: Real,
    /// Lateral displacement Δy' (m) (to the right), Eq. (16).
    pub dy_m: Real,
    /// Heading increment Δγ (rad) (nose right positive), Eq. (13).
    pub dyaw_rad: Real,
    /// MSE(Δx') (m²), the bound of Eq. (19).
    pub mse_dx_m2: Real,
    /// MSE(Δy') (m²), the bound of Eq. (20).
    pub mse_dy_m2: Real,
    /// MSE(Δγ) (rad²), Eq. (21).
    pub mse_dyaw_rad2: Real,
    /// `(sin Δγ, cos Δγ)`, computed once for Eqs. (15), (16) and (18).
    pub sin_cos_dyaw: (Real, Real),
}

/// Geometry and error model of the odometer. With the `serde` feature it (de)serialises as
/// [`crate::params`] says: `robot.toml` keeps `axle_width_m` under `[robot]` and the rest under
/// `[odometry]`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct OdometryParams {
    /// Odometric axle width b (m) (distance between the wheel contact points). Default 0.053
    /// (e-puck).
    pub axle_width_m: Real,
    /// Relative error δ of each wheel distance (-), `MSE(Δs) = δ²·Δs²`, Eqs. (19)–(21).
    /// Default 0.027 (the paper's 2.7 %). Key `relative_error`.
    #[cfg_attr(feature = "serde", serde(rename = "relative_error"))]
    pub rel_error: Real,
    /// Threshold ε (m) on `|ΔsL − ΔsR|` below which the straight-line branch of Eqs. (15)–(16)
    /// is used. Default 1e-9 (the arc branch is evaluated without cancellation, so ε only has
    /// to keep `1/Δγ` finite).
    pub epsilon_m: Real,
}

impl Default for OdometryParams {
    fn default() -> Self {
        Self { axle_width_m: 0.053, rel_error: 0.027, epsilon_m: 1e-9 }
    }
}

/// One odometry step from the wheel distances `ds_left_m`, `ds_right_m` (m) travelled since the
/// previous step: Eqs. (13)–(16) with the MSEs (19)–(21).
///
/// The arc branch computes `1 − cos Δγ` as `2·sin²(Δγ/2)`, which is the same quantity without
/// cancellation, so it meets the straight-line branch continuously as `ΔsL → ΔsR`.
/// The MSEs of Δx' and Δy' are the paper's bounds (19)–(20) in both branches; the tests compare
/// them with Monte Carlo estimates (they are exact to first order in the straight branch and
/// over-estimate on tight turns, see `docs/equations.md`).
#[inline]
pub fn increment(ds_left_m: Real, ds_right_m: Real, p: &OdometryParams) -> OdometryIncrement {
    let b = p.axle_width_m;
    let (l, r) = (ds_left_m, ds_right_m);
    let dyaw = (l - r) / b; // Eq. (13)
    // sin Δγ = 2·sin(Δγ/2)·cos(Δγ/2) and 1 − cos Δγ = 2·sin²(Δγ/2): one sincos, no cancellation;
    // a step's Δγ/2 is small, where the series serve (`math::sin_cos_near` from 0).
    let (sh, ch) = sin_cos_near(dyaw / 2.0, 0.0, (0.0, 1.0));
    let (s, one_minus_c) = (2.0 * sh * ch, 2.0 * sh * sh);
    let (dx, dy) = if abs(l - r) >= p.epsilon_m {
        let r_turn = (b / 2.0) * (l + r) / (l - r); // Eq. (14)
        (r_turn * s, r_turn * one_minus_c) // Eqs. (15), (16)
    } else {
        (Real::midpoint(l, r), (l * l - r * r) / (4.0 * b)) // Eqs. (15), (16), ε branch
    };
    let d2 = p.rel_error * p.rel_error;
    OdometryIncrement {
        dx_m: dx,
        dy_m: dy,
        dyaw_rad: dyaw,
        mse_dx_m2: d2 * (l * l + r * r) / 4.0, // Eq. (19)
        mse_dy_m2: d2 * (l * l * l * l + r * r * r * r) / (4.0 * b * b), // Eq. (20)
        mse_dyaw_rad2: d2 * (l * l + r * r) / (b * b), // Eq. (21)
        sin_cos_dyaw: (s, 1.0 - one_minus_c),
    }
}

/// `T_odo` of Eq. (18): the step's rotation about body z and its displacement.
#[rustfmt::skip]
pub fn t_odo(inc: &OdometryIncrement) -> Mat4 {
    let (s, c) = inc.sin_cos_dyaw;
    Mat4::new(
        c,   -s,  0.0, inc.dx_m,
        s,   c,   0.0, inc.dy_m,
        0.0, 0.0, 1.0, 0.0,
        0.0, 0.0, 0.0, 1.0,
    )
}

/// `M_odo` of Eq. (24): the element-wise MSE of `T_odo`, with MSE(sin Δγ) and MSE(cos Δγ) bounded
/// by Eqs. (22)–(23).
#[rustfmt::skip]
pub fn m_odo(inc: &OdometryIncrement) -> ElementMse {
    let mg = inc.mse_dyaw_rad2;
    let mc = inc.dyaw_rad * inc.dyaw_rad * mg; // Eq. (23)
    ElementMse(Mat4::new(
        mc,  mg,  0.0, inc.mse_dx_m2,
        mg,  mc,  0.0, inc.mse_dy_m2,
        0.0, 0.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0,
    ))
}

/// The five entries of the step's term `T∘2·M_odo` of Eq. (24) that Eqs. (9)–(11) read
/// ([`AngleEntries`]), from the structure of `M_odo`: only its upper-left 2×2 block enters
/// them. Equal to `AngleEntries::of_step_term(t2, &m_odo(inc))` at a fraction of its cost.
pub fn increment_angle_entries(t2: &Squared, inc: &OdometryIncrement) -> AngleEntries {
    let mg = inc.mse_dyaw_rad2;
    let mc = inc.dyaw_rad * inc.dyaw_rad * mg; // Eq. (23)
    AngleEntries([
        t2[(0, 0)] * mc + t2[(0, 1)] * mg,
        t2[(1, 0)] * mc + t2[(1, 1)] * mg,
        t2[(2, 0)] * mc + t2[(2, 1)] * mg,
        t2[(2, 0)] * mg + t2[(2, 1)] * mc,
        0.0,
    ])
}

/// The position's MSE after the step, column 4 of Eq. (24): `MSE(T)·T_odo∘2 + T∘2·M_odo`
/// read at `[x, y, z]`, from the structure of `T_odo` (its displacement has no z) and `M_odo`.
pub fn position_mse(t2: &Squared, mse: &ElementMse, inc: &OdometryIncrement) -> Vector3<Real> {
    let (dx2, dy2) = (inc.dx_m * inc.dx_m, inc.dy_m * inc.dy_m);
    Vector3::from_fn(|i, _| {
        mse[(i, 0)] * dx2
            + mse[(i, 1)] * dy2
            + mse[(i, 3)]
            + t2[(i, 0)] * inc.mse_dx_m2
            + t2[(i, 1)] * inc.mse_dy_m2
    })
}

/// Propagate a pose and its MSE by one odometry step, Eqs. (17) and (24):
/// `T ← T·T_odo`, `MSE(T) ← MSE(T)·T_odo∘2 + T∘2·M_odo`.
pub fn propagate(t: &Mat4, mse: &ElementMse, inc: &OdometryIncrement) -> (Mat4, ElementMse) {
    let to = t_odo(inc);
    (apply(t, inc), mse_of_product(t, mse, &to, &m_odo(inc)))
}

/// `T·T_odo` of Eq. (17) using the structure of (18): the first two columns turn by Δγ, the
/// position moves by `Δx'·col₁ + Δy'·col₂`; the third column is unchanged.
pub fn apply(t: &Mat4, inc: &OdometryIncrement) -> Mat4 {
    let (s, c) = inc.sin_cos_dyaw;
    let (c0, c1) = (t.column(0).into_owned(), t.column(1).into_owned());
    let mut out = *t;
    out.set_column(0, &(c0 * c + c1 * s));
    out.set_column(1, &(c1 * c - c0 * s));
    out.set_column(3, &(t.column(3) + c0 * inc.dx_m + c1 * inc.dy_m));
    out
}

/// The entries of [`apply`]'s result that the angles and their MSEs are read from
/// ([`RotationEntries`]) and its position, formed alone and with the same arithmetic, so they
/// are equal to those of the whole product bit for bit.
pub fn apply_entries(t: &Mat4, inc: &OdometryIncrement) -> (RotationEntries, Vector3<Real>) {
    let (s, c) = inc.sin_cos_dyaw;
    let c0 = |i: usize| t[(i, 0)] * c + t[(i, 1)] * s;
    let position = Vector3::from_fn(|i, _| t[(i, 3)] + t[(i, 0)] * inc.dx_m + t[(i, 1)] * inc.dy_m);
    (RotationEntries([c0(0), c0(1), c0(2), t[(2, 1)] * c - t[(2, 0)] * s, t[(2, 2)]]), position)
}

/// Largest averaging window N of [`OwnMotion`].
pub const MAX_SPEED_WINDOW: usize = 32;
const RING: usize = MAX_SPEED_WINDOW + 1;

/// Forward speed and own acceleration of the robot from odometry, Eqs. (60)–(63).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OwnAcceleration {
    /// Forward speed v̄_fwd over the window (m/s), Eq. (61).
    pub speed_m_per_s: Real,
    /// Forward acceleration a_fwd (m/s²), Eq. (62) (see [`OwnMotion`] for the lag used).
    pub forward_m_per_s2: Real,
    /// Radial (centripetal, +y when turning right) acceleration a_rad (m/s²), Eq. (63).
    pub radial_m_per_s2: Real,
    /// Yaw rate ω̄ over the window (rad/s).
    pub yaw_rate_rad_per_s: Real,
}

impl OwnAcceleration {
    /// `[a_fwd, a_rad, 0]` of Eq. (39), body FRD (m/s²).
    pub fn body_m_per_s2(&self) -> Vector3<Real> {
        Vector3::new(self.forward_m_per_s2, self.radial_m_per_s2, 0.0)
    }
}

/// Sliding-window estimator of the robot's own motion from cumulative wheel distances,
/// Eqs. (60)–(63), for jittery sample times (the window spans actual time stamps rather than
/// `N·Δt_odo`).
///
/// Eq. (62) as printed differences two consecutive window means; their difference holds only the
/// encoder quantisation of two single samples, so its noise is about N times that of the mean.
/// Here the two window means are N samples apart, `a_fwd[k] = (v̄[k] − v̄[k−N])/(t̄[k] − t̄[k−N])`
/// (t̄ the window's mid-time), which is the same estimate of the derivative with N times less
/// quantisation noise, at a lag of N samples. With N = 1 both forms coincide.
#[derive(Clone, Copy, Debug)]
pub struct OwnMotion {
    window: usize,
    axle_width_m: Real,
    t: [Real; RING],
    s_left: [Real; RING],
    s_right: [Real; RING],
    v: [Real; RING],
    v_t: [Real; RING],
    count: usize,
    v_count: usize,
    head: usize,
    v_head: usize,
    latest: Option<OwnAcceleration>,
}

impl OwnMotion {
    /// An estimator with window `N` (clamped to `1..=MAX_SPEED_WINDOW`).
    pub fn new(window: usize, axle_width_m: Real) -> Self {
        Self {
            window: window.clamp(1, MAX_SPEED_WINDOW),
            axle_width_m,
            t: [0.0; RING],
            s_left: [0.0; RING],
            s_right: [0.0; RING],
            v: [0.0; RING],
            v_t: [0.0; RING],
            count: 0,
            v_count: 0,
            head: 0,
            v_head: 0,
            latest: None,
        }
    }

    /// Forget all samples (after a gap in the odometry).
    pub fn reset(&mut self) {
        *self = Self::new(self.window, self.axle_width_m);
    }

    /// Add a sample of the cumulative wheel distances (m) at `t_secs`.
    pub fn push(&mut self, t_secs: Real, left_m: Real, right_m: Real) {
        let n = self.window;
        self.head = (self.head + 1) % RING;
        self.t[self.head] = t_secs;
        self.s_left[self.head] = left_m;
        self.s_right[self.head] = right_m;
        self.count = (self.count + 1).min(RING);
        if self.count <= n {
            return;
        }
        let old = (self.head + RING - n) % RING;
        let span = t_secs - self.t[old];
        if span <= 0.0 {
            return;
        }
        let dl = left_m - self.s_left[old];
        let dr = right_m - self.s_right[old];
        let v = (dl + dr) / (2.0 * span); // Eq. (61)
        let t_mid = 0.5 * (t_secs + self.t[old]);
        self.v_head = (self.v_head + 1) % RING;
        self.v[self.v_head] = v;
        self.v_t[self.v_head] = t_mid;
        self.v_count = (self.v_count + 1).min(RING);
        let yaw_rate = (dl - dr) / (self.axle_width_m * span);
        let mut a = OwnAcceleration {
            speed_m_per_s: v,
            forward_m_per_s2: self.latest.map_or(0.0, |l| l.forward_m_per_s2),
            // Eq. (63): ω̄·v̄ = (ΔsL² − ΔsR²)/(2b·Δt²) over the window.
            radial_m_per_s2: (dl * dl - dr * dr) / (2.0 * self.axle_width_m * span * span),
            yaw_rate_rad_per_s: yaw_rate,
        };
        if self.v_count > n {
            let vo = (self.v_head + RING - n) % RING;
            let dt = t_mid - self.v_t[vo];
            if dt > 0.0 {
                a.forward_m_per_s2 = (v - self.v[vo]) / dt; // Eq. (62), lag N
            }
        }
        self.latest = Some(a);
    }

    /// The latest estimate, once the window is full.
    pub fn latest(&self) -> Option<OwnAcceleration> {
        self.latest
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{Euler, euler_mse_of, euler_of, spatial_from_euler};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    const P: OdometryParams = OdometryParams { axle_width_m: 0.053, rel_error: 0.027, epsilon_m: 1e-9 };

    #[test]
    fn the_structured_products_are_those_of_the_whole_matrices() {
        let t = spatial_from_euler(Euler::new(0.3, -0.5, 2.0), nalgebra::Vector3::new(1.0, 2.0, 3.0));
        let mse = crate::pose::mse_from_euler(
            Euler::new(0.3, -0.5, 2.0),
            Euler::new(1e-3, 2e-3, 3e-3),
            nalgebra::Vector3::new(1e-2, 2e-2, 3e-2),
        );
        let t2 = Squared::of(&t);
        let inc = increment(0.012, 0.009, &P);
        let full = AngleEntries::of_step_term(&t2, &m_odo(&inc));
        let fast = increment_angle_entries(&t2, &inc);
        for (a, b) in fast.0.iter().zip(full.0) {
            assert!((a - b).abs() <= 1e-15 * b.abs(), "{fast:?} vs {full:?}");
        }
        let whole = mse_of_product(&t, &mse, &t_odo(&inc), &m_odo(&inc));
        let pos = position_mse(&t2, &mse, &inc);
        for i in 0..3 {
            assert!((pos[i] - whole[(i, 3)]).abs() <= 1e-15 * whole[(i, 3)], "{pos:?} vs {whole}");
        }
        // The entries read for the angles, and the position, are those of the whole product.
        let moved = apply(&t, &inc);
        assert_eq!(apply_entries(&t, &inc), (RotationEntries::of(&moved), crate::pose::position_of(&moved)));
    }

    #[test]
    fn straight_line() {
        let inc = increment(0.01, 0.01, &P);
        assert_eq!((inc.dx_m, inc.dy_m, inc.dyaw_rad), (0.01, 0.0, 0.0));
        let mut t = Mat4::identity();
        for _ in 0..100 {
            t *= t_odo(&inc);
        }
        assert!((t[(0, 3)] - 1.0).abs() < 1e-12 && t[(1, 3)].abs() < 1e-15);
    }

    #[test]
    fn turn_in_place_right_increases_heading() {
        let b = P.axle_width_m;
        // Left forward, right backward by a quarter of the circumference of radius b/2: 90° right.
        let s = core::f64::consts::FRAC_PI_2 * b / 2.0;
        let inc = increment(s, -s, &P);
        assert!((inc.dyaw_rad - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(inc.dx_m.abs() < 1e-15 && inc.dy_m.abs() < 1e-15);
        let e = euler_of(&t_odo(&inc));
        assert!((e.yaw_rad - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn circle_returns_to_start() {
        // Radius 0.2 m to the right, in 1000 steps.
        let (radius, b, n) = (0.2, P.axle_width_m, 1000);
        let dyaw = core::f64::consts::TAU / f64::from(n);
        let (l, r) = ((radius + b / 2.0) * dyaw, (radius - b / 2.0) * dyaw);
        let inc = increment(l, r, &P);
        let mut t = Mat4::identity();
        let mut max_y: f64 = 0.0;
        for _ in 0..n {
            t *= t_odo(&inc);
            max_y = max_y.max(t[(1, 3)]);
        }
        assert!((t - Mat4::identity()).norm() < 1e-9, "{t}");
        // Turning right from heading 0 (north) goes east: the far side is y = 2R.
        assert!((max_y - 2.0 * radius).abs() < 1e-6, "{max_y}");
    }

    #[test]
    fn branches_meet_as_wheels_equalise() {
        let l = 0.003;
        let mut prev_gap = f64::INFINITY;
        for k in 2..12 {
            let r = l - 10f64.powi(-k);
            let arc = increment(l, r, &OdometryParams { epsilon_m: 0.0, ..P });
            let line = increment(l, r, &OdometryParams { epsilon_m: 1.0, ..P });
            let gap = (arc.dx_m - line.dx_m).abs() + (arc.dy_m - line.dy_m).abs();
            assert!(gap <= prev_gap * 1.0001 + 1e-18, "k={k}: {gap} after {prev_gap}");
            prev_gap = gap;
        }
        assert!(prev_gap < 1e-15);
    }

    #[test]
    fn counters_unwrap_across_their_wrap_signed_and_unsigned() {
        // A signed 32-bit counter going forward through 2^31 − 1 → −2^31.
        let mut c = TickCounter::new(32).unwrap();
        assert_eq!(c.unwrap(2_147_483_000), Ok(2_147_483_000));
        assert_eq!(c.unwrap(2_147_483_647), Ok(2_147_483_647));
        assert_eq!(c.unwrap(-2_147_483_648), Ok(2_147_483_648));
        assert_eq!(c.unwrap(-2_147_483_000), Ok(2_147_484_296));
        // ... and back.
        assert_eq!(c.unwrap(2_147_483_600), Ok(2_147_483_600));
        assert_eq!(c.wraps(), 2, "forward through the wrap and back");
        // An unsigned 16-bit counter going backwards through 0 → 65535.
        let mut c = TickCounter::new(16).unwrap();
        assert_eq!(c.unwrap(3), Ok(3));
        assert_eq!(c.unwrap(65_530), Ok(-6), "3 → 0 → 65 535 → 65 530: nine counts back");
        assert_eq!(c.unwrap(65_535), Ok(-1));
        assert_eq!(c.unwrap(10), Ok(10));
        assert_eq!(c.unwrap(70_000), Err(TickError::OutOfRange { raw: 70_000, bits: 16 }));
        assert_eq!(c.unwrap(11), Ok(11), "a bad reading leaves the counter as it was");
        // 64 bits: differences as they are.
        let mut c = TickCounter::new(64).unwrap();
        assert_eq!(c.unwrap(i64::MAX - 1), Ok(i64::MAX - 1));
        assert_eq!(c.unwrap(i64::MAX), Ok(i64::MAX));
        assert_eq!(TickCounter::new(24), Err(TickError::Width(24)));
    }

    #[test]
    fn encoder_distance() {
        // e-puck: 1000 steps per turn of a 20.5 mm wheel.
        let d = wheel_distance_m(1000.0, 1000.0, 0.0205);
        assert!((d - core::f64::consts::TAU * 0.0205).abs() < 1e-15);
    }

    /// Monte Carlo check of Eqs. (19)–(21): each wheel distance gets an independent relative
    /// error of RMS δ. 2·10⁴ samples (1 % standard error); tolerance 6 %.
    ///
    /// Finding (docs/equations.md): for the increments of one step (turns up to 0.15 rad here)
    /// the "bounds" (19) and (20) are in fact the first-order MSEs, within a few per cent, and
    /// (21) is exact to first order; they only become loose bounds as Δγ grows.
    #[test]
    fn increment_mse_against_monte_carlo() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let n = 20_000;
        for (l, r) in [(0.004, 0.004), (0.0045, 0.0035), (0.004, -0.004)] {
            let inc = increment(l, r, &P);
            let (mut sx, mut sy, mut sg) = (0.0, 0.0, 0.0);
            for _ in 0..n {
                let lp = l * (1.0 + P.rel_error * normal.sample(&mut rng));
                let rp = r * (1.0 + P.rel_error * normal.sample(&mut rng));
                let i = increment(lp, rp, &P);
                sx += (i.dx_m - inc.dx_m).powi(2);
                sy += (i.dy_m - inc.dy_m).powi(2);
                sg += (i.dyaw_rad - inc.dyaw_rad).powi(2);
            }
            let nf = f64::from(n);
            let (mx, my, mg) = (sx / nf, sy / nf, sg / nf);
            assert!((mg / inc.mse_dyaw_rad2 - 1.0).abs() < 0.05, "Δγ: {mg} vs {}", inc.mse_dyaw_rad2);
            assert!((mx / inc.mse_dx_m2 - 1.0).abs() < 0.06, "Δx': {mx} vs {}", inc.mse_dx_m2);
            assert!((my / inc.mse_dy_m2 - 1.0).abs() < 0.06, "Δy': {my} vs {}", inc.mse_dy_m2);
        }
    }

    /// Eqs. (22)–(23) against Monte Carlo: the first-order MSEs `cos²Δγ·MSE(Δγ)` and
    /// `sin²Δγ·MSE(Δγ)` hold; the bounds used in `M_odo` over-estimate by `1/cos²Δγ` and
    /// `Δγ²/sin²Δγ` (documented; both → 1 for small steps).
    #[test]
    fn sin_and_cos_of_the_turn_against_monte_carlo() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(15);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let (g, sd) = (0.6f64, 1e-3f64);
        let n = 100_000;
        let (mut ss, mut sc) = (0.0, 0.0);
        for _ in 0..n {
            let gp = g + sd * normal.sample(&mut rng);
            ss += (gp.sin() - g.sin()).powi(2);
            sc += (gp.cos() - g.cos()).powi(2);
        }
        let (ms, mc) = (ss / f64::from(n), sc / f64::from(n));
        let m = sd * sd;
        assert!((ms / (g.cos().powi(2) * m) - 1.0).abs() < 0.02, "(22) first order");
        assert!((mc / (g.sin().powi(2) * m) - 1.0).abs() < 0.02, "(23) first order");
        // The bounds: MSE(Δγ) for sin, Δγ²·MSE(Δγ) for cos.
        assert!(m > ms * 1.4 && g * g * m > mc * 1.05, "{} {}", m / ms, g * g * m / mc);
    }

    /// Runs `n` Monte Carlo odometry paths of `steps` equal steps from heading `yaw0`; returns
    /// (MC heading MSE, (24)+(11) prediction, MC MSE of y, (24) prediction of y).
    fn heading_mc(yaw0: f64, steps: usize, n: u32, seed: u64) -> (f64, f64, f64, f64) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let (l, r) = (0.0012, 0.0010);
        let t0 = spatial_from_euler(Euler::new(0.0, 0.0, yaw0), Vector3::zeros());
        let inc = increment(l, r, &P);
        let (mut t, mut m) = (t0, ElementMse::zeros());
        for _ in 0..steps {
            (t, m) = propagate(&t, &m, &inc);
        }
        let (mut sg, mut sy) = (0.0, 0.0);
        for _ in 0..n {
            let mut tp = t0;
            for _ in 0..steps {
                let lp = l * (1.0 + P.rel_error * normal.sample(&mut rng));
                let rp = r * (1.0 + P.rel_error * normal.sample(&mut rng));
                tp *= t_odo(&increment(lp, rp, &P));
            }
            sg += (euler_of(&tp).yaw_rad - euler_of(&t).yaw_rad).powi(2);
            sy += (tp[(1, 3)] - t[(1, 3)]).powi(2);
        }
        let nf = f64::from(n);
        (sg / nf, euler_mse_of(&t, &m).yaw_rad, sy / nf, m[(1, 3)])
    }

    /// MSE(γ) after 50 odometry steps (a 0.19 rad turn) by (24) and (11) against Monte Carlo.
    #[test]
    fn propagated_heading_mse_against_monte_carlo() {
        // Centred on heading 0, (24) + (11) predicts the heading MSE to a few per cent.
        let (mc, pred, _, _) = heading_mc(-0.095, 50, 5_000, 12);
        assert!((mc / pred - 1.0).abs() < 0.08, "{mc} vs {pred}");
        // Near 45° the element-wise MSE loses the correlation of T11 and T21 errors and (11)
        // returns about MSE(γ)·(cos⁴γ + sin⁴γ) = MSE(γ)/2: a documented under-estimate that
        // the consistent variant of the fusion method avoids.
        let (mc, pred, _, _) = heading_mc(core::f64::consts::FRAC_PI_4 - 0.095, 50, 5_000, 13);
        assert!(pred / mc > 0.4 && pred / mc < 0.65, "{pred} / {mc}");
    }

    /// The position MSE of (24) ignores the correlation of successive heading errors: the true
    /// lateral MSE grows like steps³, (24)'s like steps². A documented under-estimate: after
    /// 100 steps by a factor of about 40 (steps/3 from the growth laws).
    #[test]
    fn propagated_position_mse_under_estimates() {
        let (_, _, mc, pred) = heading_mc(0.0, 100, 3_000, 14);
        let ratio = mc / pred;
        assert!(ratio > 15.0 && ratio < 100.0, "(24) {pred} vs MC {mc}");
    }

    #[test]
    fn own_motion_on_an_accelerating_arc() {
        // Constant forward acceleration 0.2 m/s² on a circle of radius 0.5 m, 200 Hz.
        let (b, radius, a0) = (P.axle_width_m, 0.5, 0.2);
        let mut om = OwnMotion::new(10, b);
        let dt = 0.005;
        let mut last = None;
        for k in 0..200 {
            let t = f64::from(k) * dt;
            let s = 0.05 * t + 0.5 * a0 * t * t; // path length of the centre
            om.push(t, s * (1.0 + b / (2.0 * radius)), s * (1.0 - b / (2.0 * radius)));
            last = om.latest();
        }
        let est = last.unwrap();
        // The window mean of speed lags by N/2 samples, the acceleration by N samples.
        let t_end = 199.0 * dt;
        let v_mid = 0.05 + a0 * (t_end - 5.0 * dt);
        assert!((est.speed_m_per_s - v_mid).abs() < 1e-9, "{est:?}");
        assert!((est.forward_m_per_s2 - a0).abs() < 1e-9, "{est:?}");
        // Eq. (63): a_rad = ω̄·v̄ = v̄²/R for a circle.
        assert!((est.radial_m_per_s2 - v_mid * v_mid / radius).abs() < 1e-4, "{est:?}");
        assert!((est.yaw_rate_rad_per_s - v_mid / radius).abs() < 1e-9);
    }
}
