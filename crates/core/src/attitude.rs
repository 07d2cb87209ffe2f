//! An attitude stage for real IMUs, beyond the paper: a quaternion attitude (no Euler
//! singularity) from gyro, accelerometer and magnetometer, with online gyro bias estimation and
//! magnetic disturbance rejection. The default method ([`crate::mse_fusion::Variant::Consistent`])
//! takes its roll, pitch and heading, with their MSEs, on steps without odometry.
//!
//! The ideas are those published for VQF (D. Laidig, T. Seel, "VQF: Highly accurate IMU
//! orientation estimation with bias estimation and magnetic disturbance rejection", Information
//! Fusion 91, 2023); the code is ours and simpler. The orientation is `q = q_c · q_g`:
//!
//! 1. **Strapdown**: `q_g` (body FRD → an almost-inertial frame I) integrates the bias-corrected
//!    gyro exactly (`q_g ← q_g · exp(ω·Δt/2)`), the first-order step of Eq. (33) made exact.
//! 2. **Tilt**: the specific force is rotated into I, where the body's own acceleration of a
//!    bounded velocity averages out, and low-pass filtered there (second-order Butterworth, time
//!    constant [`AttitudeParams::tau_accel_s`]). Each step, `q_c` (I → world NED) is turned by the
//!    smallest rotation that makes the filtered vector point up (`[0, 0, −1]` in NED): a rotation
//!    about a horizontal axis, which leaves the heading alone. Unlike Eqs. (38)–(44), no bound on
//!    the own acceleration is needed: the filter removes it whatever its size, as long as the
//!    velocity stays bounded.
//! 3. **Heading**: the field rotated into the world by `q` should point north: its horizontal
//!    direction is the heading error, of which a share `Δt/τ_mag` is removed each sample by a
//!    rotation about the vertical only (so the magnetometer never touches the tilt).
//! 4. **Gyro bias**: at rest (gyro below 2 °/s and the specific force within 0.5 m/s² of its
//!    low-pass value for 1.5 s) the bias is the low-pass mean of the gyro; in motion, the
//!    corrections of steps 2 and 3, expressed in the body frame and divided by
//!    [`AttitudeParams::tau_bias_s`] (tilt) and [`AttitudeParams::tau_bias_mag_s`] (heading, a
//!    longer memory: the field is not uniform in space), are added to it (an integral term). No
//!    initial rest is needed: tilt observes the horizontal axes, the magnetometer the vertical
//!    one.
//! 5. **Magnetic disturbances**: a sample is not used when its magnitude differs from the
//!    reference by more than 10 %, its dip by more than 10°, or its heading from the gyro's by
//!    more than three standard deviations of the two and more than 10°. The references are
//!    learned from the first samples and follow the field slowly while it is undisturbed. The
//!    stage rides through on the gyro; its heading MSE grows meanwhile, so that the gyro test
//!    lets a true field back in. A field that stays different for
//!    [`AttitudeParams::mag_max_rejection_s`] becomes the new reference.
//! 6. **Alignment**: the heading, once first found (or after a new reference), is the mean of
//!    the samples' headings over the next [`AttitudeParams::tau_mag_s`] (gain `1/n`), not the
//!    first sample's alone; an unknown heading waits for the first field that passes the tests.
//! 7. **Hard iron**: a magnet fixed to the body (a constant offset in the body frame) is fitted
//!    online from the gyro's rotations by linear least squares, and removed from every sample
//!    when the fit is good, its Earth field passes the tests and the offset exceeds their
//!    tolerance ([`field_matches`]); a field that varies in space does not fit.
//!
//! **MSEs.** The heading MSE is propagated by the fixed-gain filter's own recursion
//! `P ← (1 − k)²·(P + Q) + k²·R`, with `Q` from the gyro noise and the residual bias, `R` the
//! magnetometer heading's MSE by Eqs. (48)–(50) plus any disagreement they do not explain. The
//! tilt MSE is the gyro's share over the filter's memory plus half the recent mean square of the
//! angle between the raw specific force and the vertical (own acceleration that the filter only
//! partly removes): a deliberately conservative figure.

use crate::Real;
use nalgebra::{Matrix3, Quaternion, Unit, UnitQuaternion, Vector3};

use crate::fusion::{Estimate, angle_diff, wrap_angle};
use crate::math::{PI, asin_clamped, atan2, sin_cos, sq, sqrt, tan};
use crate::params::{ParamError, non_negative, positive};

/// Settings of the attitude stage; every value in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeParams {
    /// Gyro noise per axis and sample (rad/s), as in Eq. (34).
    pub gyro_rms_rad_per_s: Real,
    /// Magnetometer noise per axis (µT), Eqs. (48)–(49).
    pub mag_rms_ut: Real,
    /// Declination added to the magnetic heading (rad).
    pub declination_rad: Real,
    /// Time constant of the accelerometer's low-pass filter in the almost-inertial frame (s).
    /// Default 3 (VQF's value).
    pub tau_accel_s: Real,
    /// Time constant of the heading correction (s). Default 9 (VQF's value).
    pub tau_mag_s: Real,
    /// Time constant of the in-motion bias integral of the tilt corrections (s). Default 30.
    pub tau_bias_s: Real,
    /// Time constant of the in-motion bias integral of the heading corrections (s). Default 90.
    /// Longer than [`Self::tau_bias_s`] because the field, unlike gravity, is not uniform in
    /// space: indoors its heading differs by degrees from place to place, an error that changes
    /// as the sensor moves through the room and that a short integral takes for a bias.
    pub tau_bias_mag_s: Real,
    /// Largest gyro bias believed (rad/s); also the bias RMS before any estimate. Default 2 °/s.
    pub bias_max_rad_per_s: Real,
    /// Longest ride-through on the gyro before a different field is accepted (s). Default 60.
    pub mag_max_rejection_s: Real,
    /// The Earth field's magnitude (µT) and inclination (rad), if known: the first references of
    /// the disturbance test, so that a field disturbed from the start is not taken for the
    /// Earth's. `None`: learned from the first samples. Default `None`.
    pub field_ut: Option<Real>,
    /// See [`Self::field_ut`].
    pub inclination_rad: Option<Real>,
}

impl Default for AttitudeParams {
    fn default() -> Self {
        Self {
            gyro_rms_rad_per_s: 0.002,
            mag_rms_ut: 1.0,
            declination_rad: 0.0,
            tau_accel_s: 3.0,
            tau_mag_s: 9.0,
            tau_bias_s: 30.0,
            tau_bias_mag_s: 90.0,
            bias_max_rad_per_s: Real::to_radians(2.0),
            mag_max_rejection_s: 60.0,
            field_ut: None,
            inclination_rad: None,
        }
    }
}

impl AttitudeParams {
    /// Check every value once.
    ///
    /// # Errors
    /// The first parameter out of range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive(self.gyro_rms_rad_per_s, "attitude.gyro_rms_rad_per_s")?;
        positive(self.mag_rms_ut, "attitude.mag_rms_ut")?;
        positive(self.tau_accel_s, "attitude.tau_accel_s")?;
        positive(self.tau_mag_s, "attitude.tau_mag_s")?;
        positive(self.tau_bias_s, "attitude.tau_bias_s")?;
        positive(self.tau_bias_mag_s, "attitude.tau_bias_mag_s")?;
        non_negative(self.bias_max_rad_per_s, "attitude.bias_max_rad_per_s")?;
        positive(self.mag_max_rejection_s, "attitude.mag_max_rejection_s")?;
        if !self.declination_rad.is_finite() {
            return Err(ParamError::NonFinite("attitude.declination_rad"));
        }
        if let Some(f) = self.field_ut {
            positive(f, "attitude.field_ut")?;
        }
        if self.inclination_rad.is_some_and(|i| i.is_nan() || i.abs() > 0.5 * PI) {
            return Err(ParamError::NonFinite("attitude.inclination_rad"));
        }
        Ok(())
    }
}

/// Rest: gyro below this (rad/s) …
const REST_GYRO_RAD_PER_S: Real = 2.0 * PI / 180.0;
/// … and the specific force within this of its low-pass value (m/s²) …
const REST_ACCEL_M_PER_S2: Real = 0.5;
/// … for this long (s).
const REST_MIN_S: Real = 1.5;
/// Time constant of the rest detector's low-pass filters and of the bias average at rest (s).
const TAU_REST_S: Real = 1.0;
/// Relative change of the field's magnitude taken as a disturbance.
const MAG_NORM_TOL: Real = 0.1;
/// Change of the dip taken as a disturbance (rad).
const MAG_DIP_TOL_RAD: Real = 10.0 * PI / 180.0;
/// Smallest heading disagreement with the gyro taken as a disturbance (rad).
const MAG_GYRO_TOL_RAD: Real = 10.0 * PI / 180.0;
/// Time constant with which the references follow an undisturbed field (s).
const TAU_MAG_REF_S: Real = 20.0;
/// Growth of the residual bias's variance in motion ((rad/s)²/s): a bias random walk of
/// 0.002 °/s per √s (0.02 °/s after 100 s), typical of MEMS gyros.
const BIAS_WALK: Real = (0.002 * PI / 180.0) * (0.002 * PI / 180.0);
/// The bias RMS (rad/s) at which the in-motion estimate runs at half its full gain.
const BIAS_REF_RAD_PER_S: Real = 0.1 * PI / 180.0;

/// Memory of the hard-iron fit (s): long enough to span several orientations, short enough
/// that the gyro's frame does not drift within it and that a magnet that is moved is relearned.
const TAU_HARD_IRON_S: Real = 20.0;
/// The fit takes a sample at most this often (s): its memory needs orientations, not rate.
const HARD_IRON_SAMPLE_S: Real = 0.05;
/// The fit is solved at this interval (s).
const HARD_IRON_SOLVE_S: Real = 0.5;
/// Least spread of the orientations within the memory for an offset to be taken: a lower bound
/// of the smallest eigenvalue of `M/W` (below), 0 without rotation, 2/9 for every direction
/// alike. Rotation about one axis only leaves the offset along it unobserved (0).
const HARD_IRON_MIN_SPREAD: Real = 0.05;
/// Largest RMS residual per axis of the fit, in units of the magnetometer's noise: the rest is
/// the attitude error of the gyro's frame over the memory and calibration errors of a few µT.
const HARD_IRON_MAX_RESIDUAL: Real = 4.0;

/// An online hard-iron fit: a magnet (or magnetised steel) fixed to the body adds a constant
/// offset `o` in the body frame, `b_k = R_kᵀ·m + o` with `R_k` the gyro's body → I rotation and
/// `m` the Earth field in I. Both are linear unknowns: least squares with exponential
/// forgetting over the sums `W = Σ1`, `S_R = ΣR_k`, `S_c = ΣR_k·b_k`, `S_b = Σb_k`,
/// `S_bb = Σ|b_k|²` give `(W·I − S_Rᵀ·S_R/W)·o = S_b − S_Rᵀ·S_c/W`, `m = (S_c − S_R·o)/W` and the
/// residual `S_bb − m·S_c − o·S_b`. The simpler model without an offset, `m = S_c/W` with
/// residual `S_bb − |S_c|²/W`, is preferred whenever it fits (small residual, `m` with the Earth
/// field's magnitude and dip): then the offset is zero. Otherwise an offset is taken when the
/// orientations spread, its fit's residual is small (a field that varies in space, like a magnet
/// on the table, does not fit), its `m` is the Earth field's, and the offset is larger than the
/// magnitude test's tolerance (a smaller one is not told from a field that varies in space); it
/// is kept until a fit passes.
#[derive(Clone, Copy, Debug, Default)]
struct HardIron {
    w: Real,
    s_r: Matrix3<Real>,
    s_c: Vector3<Real>,
    s_b: Vector3<Real>,
    s_bb: Real,
    since_sample_s: Real,
    since_solve_s: Real,
    offset_ut: Vector3<Real>,
}

impl HardIron {
    /// Add sample `b` (body, µT) seen at gyro attitude `q_g` after `dt_s` (one every
    /// [`HARD_IRON_SAMPLE_S`]); every [`HARD_IRON_SOLVE_S`] solve and take a fit that passes
    /// `earth(m_I)`.
    fn update(
        &mut self,
        q_g: &UnitQuaternion<Real>,
        b: &Vector3<Real>,
        dt_s: Real,
        max_rms_ut: Real,
        earth: impl Fn(&Vector3<Real>) -> bool,
    ) {
        self.since_sample_s += dt_s;
        if self.w > 0.0 && self.since_sample_s < HARD_IRON_SAMPLE_S {
            return;
        }
        let keep = 1.0 - self.since_sample_s / (TAU_HARD_IRON_S + self.since_sample_s);
        self.since_solve_s += self.since_sample_s;
        self.since_sample_s = 0.0;
        let r = q_g.to_rotation_matrix().into_inner();
        self.w = self.w * keep + 1.0;
        self.s_r = self.s_r * keep + r;
        self.s_c = self.s_c * keep + r * b;
        self.s_b = self.s_b * keep + b;
        self.s_bb = self.s_bb * keep + b.norm_squared();
        if self.since_solve_s < HARD_IRON_SOLVE_S {
            return;
        }
        self.since_solve_s = 0.0;
        let w = self.w;
        let max_res = 3.0 * w * sq(max_rms_ut);
        let plain = self.s_c / w;
        if self.s_bb - plain.dot(&self.s_c) <= max_res && earth(&plain) {
            self.offset_ut = Vector3::zeros();
            return;
        }
        let m = Matrix3::identity() * w - self.s_r.transpose() * self.s_r / w;
        // λ_min ≥ det / e₂, e₂ the sum of the principal 2×2 minors (λ₂λ₃ ≤ e₂).
        let e2 = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)] + m[(0, 0)] * m[(2, 2)]
            - m[(0, 2)] * m[(2, 0)]
            + m[(1, 1)] * m[(2, 2)]
            - m[(1, 2)] * m[(2, 1)];
        let det = m.determinant();
        if !(e2 > 0.0 && det / e2 >= HARD_IRON_MIN_SPREAD * w) {
            return;
        }
        let Some(inv) = m.try_inverse() else { return };
        let o = inv * (self.s_b - self.s_r.transpose() * self.s_c / w);
        let field = (self.s_c - self.s_r * o) / w;
        let res = (self.s_bb - field.dot(&self.s_c) - o.dot(&self.s_b)).max(0.0);
        // An offset within the magnitude test's tolerance is not told from a field that varies.
        if res <= max_res && o.norm() > MAG_NORM_TOL * field.norm() && earth(&field) {
            self.offset_ut = o;
        }
    }
}

/// A second-order Butterworth low-pass filter of a 3-vector (bilinear transform, transposed
/// direct form II), its coefficients kept for the last step length.
#[derive(Clone, Copy, Debug, Default)]
struct LowPass {
    dt_s: Real,
    b0: Real,
    a1: Real,
    a2: Real,
    s1: Vector3<Real>,
    s2: Vector3<Real>,
    y: Vector3<Real>,
}

impl LowPass {
    /// Coefficients for cut-off `√2/(2π·τ)` (the step response of a first-order filter of time
    /// constant τ has about the same settling) at step `dt_s`.
    fn set_step(&mut self, tau_s: Real, dt_s: Real) {
        if (dt_s - self.dt_s).abs() <= 1e-12 * dt_s {
            return;
        }
        let fc = crate::math::consts::SQRT_2 / (2.0 * PI * tau_s);
        // Above a quarter of the sampling rate the filter would not be low-pass: clamp.
        let k = tan(PI * (fc * dt_s).min(0.25));
        let q = crate::math::consts::FRAC_1_SQRT_2;
        let norm = 1.0 / (1.0 + k / q + k * k);
        self.b0 = k * k * norm;
        self.a1 = 2.0 * (k * k - 1.0) * norm;
        self.a2 = (1.0 - k / q + k * k) * norm;
        self.dt_s = dt_s;
    }

    /// Start at the steady state of `x`.
    fn reset(&mut self, x: &Vector3<Real>) {
        self.s1 = x * (1.0 - self.b0);
        self.s2 = x * (self.b0 - self.a2);
        self.y = *x;
    }

    fn filter(&mut self, x: &Vector3<Real>) -> Vector3<Real> {
        let y = x * self.b0 + self.s1;
        self.s1 = x * (2.0 * self.b0) - y * self.a1 + self.s2;
        self.s2 = x * self.b0 - y * self.a2;
        self.y = y;
        y
    }
}

/// What the magnetometer did in one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MagUse {
    /// No sample.
    None,
    /// Fused.
    Fused,
    /// Disturbed: not used.
    Disturbed,
}

/// The attitude stage (module docs).
#[derive(Clone, Copy, Debug)]
pub struct Attitude {
    p: AttitudeParams,
    /// Body → almost-inertial, gyro only.
    q_g: UnitQuaternion<Real>,
    /// Almost-inertial → world NED.
    q_c: UnitQuaternion<Real>,
    acc_lp: LowPass,
    /// Warm-up of the filter: the mean of the first samples (I frame), their count, their span.
    acc_mean: Vector3<Real>,
    acc_n: u32,
    acc_warm_s: Real,
    tilt_started: bool,
    /// The filter restarts at the next sample without aligning the tilt ([`Self::reseed`]).
    lp_restart: bool,
    heading_started: bool,
    bias_rad_per_s: Vector3<Real>,
    /// Variance of the residual bias per axis ((rad/s)²).
    bias_var: Real,
    /// Rest detector: low-pass gyro and specific force, time at rest so far (s).
    rest_gyro: Vector3<Real>,
    rest_acc: Vector3<Real>,
    rest_s: Real,
    /// Mean square of the raw tilt disagreement (rad²).
    tilt_dis2: Real,
    /// Heading MSE (rad²).
    yaw_mse: Real,
    /// Field references: magnitude (µT), dip (rad), samples learned.
    mag_norm_ref: Real,
    mag_dip_ref: Real,
    mag_learned: u32,
    /// Time of the last magnetometer sample (ns), time disturbed so far (s).
    mag_t_nanos: Option<i64>,
    mag_rejected_s: Real,
    /// The heading error's slow part (rad): its 1 s low-pass value, and that value's mean square
    /// over [`AttitudeParams::tau_mag_s`] (rad²). A field that is not uniform (or not quite
    /// calibrated) errs alike for many samples, which the white-noise recursion of the MSE cannot
    /// know; this term adds it to the reported heading MSE.
    mag_slow: Real,
    mag_slow2: Real,
    /// An alignment in progress (heading first found, or a lasting new field): samples averaged
    /// (0: none in progress), their span (s), the mean square of their disagreements (rad²).
    mag_avg_n: u32,
    mag_avg_s: Real,
    mag_avg_e2: Real,
    hard_iron: HardIron,
}

/// The MSE of an angle nothing has observed yet (rad²): that of a uniform heading, π²/3.
const UNKNOWN_RAD2: Real = PI * PI / 3.0;

/// Magnetometer samples averaged before the references are used.
const MAG_LEARN: u32 = 20;

impl Attitude {
    /// A stage that aligns itself from its first samples.
    ///
    /// # Errors
    /// A parameter out of range.
    pub fn new(p: AttitudeParams) -> Result<Self, ParamError> {
        p.validate()?;
        Ok(Self {
            p,
            q_g: UnitQuaternion::identity(),
            q_c: UnitQuaternion::identity(),
            acc_lp: LowPass::default(),
            acc_mean: Vector3::zeros(),
            acc_n: 0,
            acc_warm_s: 0.0,
            tilt_started: false,
            lp_restart: false,
            heading_started: false,
            bias_rad_per_s: Vector3::zeros(),
            bias_var: sq(p.bias_max_rad_per_s),
            rest_gyro: Vector3::zeros(),
            rest_acc: Vector3::zeros(),
            rest_s: 0.0,
            tilt_dis2: 0.0,
            yaw_mse: UNKNOWN_RAD2,
            mag_norm_ref: p.field_ut.unwrap_or(0.0),
            mag_dip_ref: p.inclination_rad.unwrap_or(0.0),
            mag_learned: 0,
            mag_t_nanos: None,
            mag_rejected_s: 0.0,
            mag_slow: 0.0,
            mag_slow2: 0.0,
            mag_avg_n: 0,
            mag_avg_s: 0.0,
            mag_avg_e2: 0.0,
            hard_iron: HardIron::default(),
        })
    }

    /// The orientation, body FRD → world NED.
    pub fn orientation(&self) -> UnitQuaternion<Real> {
        self.q_c * self.q_g
    }

    /// The gyro bias estimate (rad/s, body).
    pub fn bias_rad_per_s(&self) -> Vector3<Real> {
        self.bias_rad_per_s
    }

    /// Whether the rest detector currently sees rest.
    pub fn at_rest(&self) -> bool {
        self.rest_s >= REST_MIN_S
    }

    /// Roll, pitch and heading (Z-Y-X, rad) with their MSEs (rad²).
    pub fn angles(&self) -> (Estimate, Estimate, Estimate) {
        let (roll, pitch, yaw) = euler(&self.orientation());
        let tilt = self.tilt_mse();
        let yaw_mse = (self.yaw_mse + self.mag_slow2).min(UNKNOWN_RAD2);
        (Estimate::new(roll, tilt), Estimate::new(pitch, tilt), Estimate::new(yaw, yaw_mse))
    }

    /// The tilt MSE (module docs).
    fn tilt_mse(&self) -> Real {
        if !self.tilt_started {
            return UNKNOWN_RAD2;
        }
        let tau = self.p.tau_accel_s;
        sq(self.p.gyro_rms_rad_per_s) * tau * self.acc_lp.dt_s
            + self.bias_var * tau * tau
            + 0.5 * self.tilt_dis2
    }

    /// Turn the heading to `yaw_rad` with MSE `mse_rad2` (a landmark fix fused by the caller),
    /// keeping the tilt.
    pub fn set_heading(&mut self, yaw: Estimate) {
        let now = yaw_of(&self.orientation());
        let turn = about_z(angle_diff(yaw.value, now));
        self.q_c = turn * self.q_c;
        self.yaw_mse = yaw.mse;
        self.heading_started = true;
        self.mag_avg_n = 0;
    }

    /// Take `attitude` (heading MSE `yaw_mse_rad2`) as the orientation, keeping the bias; the
    /// accelerometer's filter restarts at its next sample. An unknown heading (MSE above
    /// 0.1 rad²) is aligned by the next magnetometer sample instead.
    pub fn reseed(&mut self, attitude: crate::pose::Euler, yaw_mse_rad2: Real) {
        let q = from_euler(attitude);
        self.q_c = q * self.q_g.inverse();
        self.heading_started = yaw_mse_rad2 < 0.1;
        self.yaw_mse = if self.heading_started { yaw_mse_rad2 } else { UNKNOWN_RAD2 };
        // A first heading (before any sample: an alignment from one magnetometer sample) counts
        // as one sample of the alignment's mean; a later one (after steps with odometry) stands.
        let first = !self.tilt_started && self.heading_started;
        (self.mag_avg_n, self.mag_avg_s, self.mag_avg_e2) = (u32::from(first), 0.0, self.yaw_mse);
        self.lp_restart = true;
    }

    /// Whether a first specific force has aligned the tilt.
    pub fn started(&self) -> bool {
        self.tilt_started
    }

    /// One step: the mean body rate over `dt_s` (rad/s), the specific force at its end (m/s²),
    /// a magnetometer sample (µT) at `t_nanos`.
    pub fn update(
        &mut self,
        t_nanos: i64,
        dt_s: Real,
        gyro_rad_per_s: Option<&Vector3<Real>>,
        accel_m_per_s2: Option<&Vector3<Real>>,
        mag_ut: Option<&Vector3<Real>>,
    ) -> MagUse {
        if let Some(w) = gyro_rad_per_s
            && dt_s > 0.0
        {
            self.rest_update(dt_s, w, accel_m_per_s2);
            let rate = w - self.bias_rad_per_s;
            self.q_g *= exp(&(rate * dt_s));
            self.q_g.renormalize_fast();
            let q_rate = sq(self.p.gyro_rms_rad_per_s) * dt_s * dt_s;
            self.yaw_mse =
                (self.yaw_mse + q_rate + 2.0 * self.bias_var * self.p.tau_mag_s * dt_s).min(UNKNOWN_RAD2);
            if !self.at_rest() {
                self.bias_var = (self.bias_var + BIAS_WALK * dt_s).min(sq(self.p.bias_max_rad_per_s));
            }
        }
        if let Some(a) = accel_m_per_s2 {
            self.tilt_update(dt_s, a);
        }
        match mag_ut {
            Some(b) if self.tilt_started => self.mag_update(t_nanos, b),
            _ => MagUse::None,
        }
    }

    /// The rest detector and the bias at rest.
    fn rest_update(&mut self, dt_s: Real, w: &Vector3<Real>, a: Option<&Vector3<Real>>) {
        let k = dt_s / (TAU_REST_S + dt_s);
        let Some(a) = a else {
            self.rest_s = 0.0;
            return;
        };
        if self.rest_s == 0.0 && self.rest_acc == Vector3::zeros() {
            (self.rest_gyro, self.rest_acc) = (*w, *a);
        }
        self.rest_gyro += (w - self.rest_gyro) * k;
        self.rest_acc += (a - self.rest_acc) * k;
        let still = w.norm() < REST_GYRO_RAD_PER_S && (a - self.rest_acc).norm() < REST_ACCEL_M_PER_S2;
        self.rest_s = if still { self.rest_s + dt_s } else { 0.0 };
        if self.at_rest() {
            self.bias_rad_per_s = self.rest_gyro;
            // The variance of an exponential mean of white noise of variance σ²: σ²·Δt/(2τ).
            self.bias_var = self.bias_var.min(sq(self.p.gyro_rms_rad_per_s) * dt_s / (2.0 * TAU_REST_S));
        }
    }

    /// Add the in-motion share of a world-frame correction `c_world_rad` to the bias, with the
    /// integral's time constant `tau_s`.
    fn bias_from_correction(&mut self, c_world_rad: &Vector3<Real>, tau_s: Real) {
        if self.at_rest() {
            return;
        }
        let c_body = self.orientation().inverse_transform_vector(c_world_rad);
        let m = self.p.bias_max_rad_per_s;
        // A Kalman-like gain: full (1/τ) while the bias is unknown, small once it is known to
        // better than BIAS_REF (after a rest), so that own acceleration does not move it.
        let share = self.bias_var / (self.bias_var + sq(BIAS_REF_RAD_PER_S));
        self.bias_rad_per_s = (self.bias_rad_per_s - c_body * (share / tau_s)).map(|b| b.clamp(-m, m));
    }

    fn tilt_update(&mut self, dt_s: Real, a: &Vector3<Real>) {
        let n = a.norm();
        if n.is_nan() || n <= 1e-3 {
            return;
        }
        let up = -Vector3::z();
        if self.lp_restart && self.tilt_started {
            self.acc_lp.set_step(self.p.tau_accel_s, dt_s.max(1e-3));
            self.acc_lp.reset(&self.q_g.transform_vector(a));
            self.lp_restart = false;
            return;
        }
        if !self.tilt_started {
            self.acc_lp.set_step(self.p.tau_accel_s, dt_s.max(1e-3));
            // Align: the first sample points up, by a turn about a horizontal axis (the heading stays).
            let a_i = self.q_g.transform_vector(a);
            self.acc_lp.reset(&a_i);
            (self.acc_mean, self.acc_n, self.acc_warm_s) = (a_i, 1, 0.0);
            let c = shortest_rotation(&self.q_c.transform_vector(&a_i), &up);
            self.q_c = c.unwrap_or_else(UnitQuaternion::identity) * self.q_c;
            self.tilt_started = true;
            return;
        }
        if dt_s <= 0.0 {
            return;
        }
        self.acc_lp.set_step(self.p.tau_accel_s, dt_s);
        let a_i = self.q_g.transform_vector(a);
        if self.acc_warm_s < self.p.tau_accel_s {
            // Warm-up: for the filter's first time constant, its state is the plain mean of the
            // samples so far (the first sample alone carries its full noise).
            self.acc_n += 1;
            self.acc_mean += (a_i - self.acc_mean) / crate::math::real_of_u32(self.acc_n);
            self.acc_warm_s += dt_s;
            self.acc_lp.reset(&self.acc_mean);
        }
        let raw = self.q_c.transform_vector(&a_i) / n;
        // The squared chord: the squared angle to within 1 % up to 20°.
        let dis2 = (raw - up).norm_squared();
        let k = dt_s / (self.p.tau_accel_s + dt_s);
        self.tilt_dis2 += (dis2 - self.tilt_dis2) * k;
        let lp = self.acc_lp.filter(&a_i);
        let v = self.q_c.transform_vector(&lp);
        if let Some(c) = shortest_rotation(&v, &up) {
            self.q_c = c * self.q_c;
            self.q_c.renormalize_fast();
            self.bias_from_correction(&small_rotation_vector(&c), self.p.tau_bias_s);
        }
    }

    /// The stamps restarted on another clock: the next magnetometer sample's interval from the
    /// previous one is not known, and is taken as zero.
    pub fn restart_clock(&mut self) {
        self.mag_t_nanos = None;
    }

    /// The hard-iron offset taken (µT, body; zero until a fit passes).
    pub fn hard_iron_ut(&self) -> Vector3<Real> {
        self.hard_iron.offset_ut
    }

    fn mag_update(&mut self, t_nanos: i64, b_raw: &Vector3<Real>) -> MagUse {
        let dt_s = self.mag_t_nanos.map_or(0.0, |t| (t_nanos - t).max(0) as Real * 1e-9);
        self.mag_t_nanos = Some(t_nanos);
        if b_raw.iter().all(|x| x.is_finite()) {
            let (q_c, refs) =
                (self.q_c, (self.p.field_ut.or(Some(self.mag_norm_ref)), Some(self.mag_dip_ref)));
            let learned = self.mag_learned >= MAG_LEARN || self.p.field_ut.is_some();
            let earth = |m_i: &Vector3<Real>| {
                let m = q_c.transform_vector(m_i);
                let dip = atan2(m.z, sqrt(m.x * m.x + m.y * m.y));
                learned && field_matches(m.norm(), dip, refs.0, refs.1)
            };
            self.hard_iron.update(&self.q_g, b_raw, dt_s, HARD_IRON_MAX_RESIDUAL * self.p.mag_rms_ut, earth);
        }
        let b = &(b_raw - self.hard_iron.offset_ut);
        let q = self.orientation();
        let m = q.transform_vector(b);
        let norm = m.norm();
        let h = sqrt(m.x * m.x + m.y * m.y);
        if norm.is_nan() || norm <= 1e-6 || h.is_nan() || h <= 1e-6 {
            return MagUse::Disturbed;
        }
        let dip = atan2(m.z, h);
        if self.mag_learned < MAG_LEARN {
            let n = crate::math::real_of_u32(self.mag_learned);
            if self.p.field_ut.is_none() {
                self.mag_norm_ref = (self.mag_norm_ref * n + norm) / (n + 1.0);
            }
            if self.p.inclination_rad.is_none() {
                self.mag_dip_ref = (self.mag_dip_ref * n + dip) / (n + 1.0);
            }
            self.mag_learned += 1;
        }
        let bad_field = !field_matches(norm, dip, Some(self.mag_norm_ref), Some(self.mag_dip_ref));
        let err = wrap_angle(atan2(m.y, m.x) - self.p.declination_rad);
        let (sc_roll, sc_pitch) = tilt_sc(&q);
        let tilt = self.tilt_mse();
        let r = crate::mag::heading_mse_sc(b, sc_roll, sc_pitch, tilt, tilt, self.p.mag_rms_ut);
        if !r.is_finite() {
            return MagUse::Disturbed;
        }
        let long = self.mag_rejected_s >= self.p.mag_max_rejection_s;
        if !self.heading_started || long {
            // Align to the first field that passes the configured references, or to a field
            // that stayed different for long (then the new reference): this sample first, then
            // the mean of the samples over the next τ_mag.
            let known = self.p.field_ut.is_some() || self.p.inclination_rad.is_some();
            if !long && known && bad_field {
                self.mag_rejected_s += dt_s;
                return MagUse::Disturbed;
            }
            if long {
                self.mag_norm_ref = norm;
                self.mag_dip_ref = dip;
            }
            self.mag_rejected_s = 0.0;
            self.set_heading(Estimate::new(wrap_angle(yaw_of(&q) - err), r));
            (self.mag_avg_n, self.mag_avg_s, self.mag_avg_e2) = (1, 0.0, r);
            return MagUse::Fused;
        }
        if self.mag_avg_n > 0 {
            return self.mag_average(dt_s, err, r, bad_field);
        }
        let bad_heading = err.abs() > MAG_GYRO_TOL_RAD && sq(err) > 9.0 * (self.yaw_mse + r);
        if bad_field || bad_heading {
            self.mag_rejected_s += dt_s;
            return MagUse::Disturbed;
        }
        let k = dt_s / (self.p.tau_mag_s + dt_s);
        let km = dt_s / (TAU_MAG_REF_S + dt_s);
        self.mag_norm_ref += (norm - self.mag_norm_ref) * km;
        self.mag_dip_ref += (dip - self.mag_dip_ref) * km;
        self.mag_rejected_s = 0.0;
        self.mag_slow += (err - self.mag_slow) * (dt_s / (TAU_REST_S + dt_s));
        self.mag_slow2 += (sq(self.mag_slow) - self.mag_slow2) * k;
        // Disagreement beyond what the two MSEs explain counts as measurement error.
        let r_eff = r + (sq(err) - (self.yaw_mse + r)).max(0.0);
        self.yaw_mse = sq(1.0 - k) * self.yaw_mse + k * k * r_eff;
        let turn = -k * err;
        self.q_c = about_z(turn) * self.q_c;
        self.q_c.renormalize_fast();
        self.bias_from_correction(&Vector3::new(0.0, 0.0, turn), self.p.tau_bias_mag_s);
        MagUse::Fused
    }

    /// One sample of an alignment: the heading becomes the mean of the samples' headings so far
    /// (each carried to the present by the gyro), gain `1/n`, without the test against the gyro
    /// (whose heading is what is being found). Its MSE is the mean square of the disagreements,
    /// not that over `n`: samples from nearby places in a field that is not uniform err alike.
    /// After τ_mag the fixed-gain filter of the same memory takes over.
    fn mag_average(&mut self, dt_s: Real, err: Real, r: Real, bad_field: bool) -> MagUse {
        if bad_field {
            self.mag_rejected_s += dt_s;
            return MagUse::Disturbed;
        }
        self.mag_rejected_s = 0.0;
        self.mag_avg_n += 1;
        let k = 1.0 / crate::math::real_of_u32(self.mag_avg_n);
        self.mag_avg_e2 += (sq(err) - self.mag_avg_e2) * k;
        self.yaw_mse = self.mag_avg_e2.max(r);
        self.q_c = about_z(-k * err) * self.q_c;
        self.q_c.renormalize_fast();
        self.mag_avg_s += dt_s;
        if self.mag_avg_s >= self.p.tau_mag_s {
            self.mag_avg_n = 0;
        }
        MagUse::Fused
    }
}

/// Whether a field of magnitude `norm_ut` (µT) and dip `dip_rad` is that of the references,
/// where given: its magnitude within 10 % and its dip within 10°. The stage's disturbance test
/// by magnitude and dip; `fuse` applies it to the first sample before it aligns the heading.
pub fn field_matches(
    norm_ut: Real,
    dip_rad: Real,
    ref_norm_ut: Option<Real>,
    ref_dip_rad: Option<Real>,
) -> bool {
    ref_norm_ut.is_none_or(|r| (norm_ut - r).abs() <= MAG_NORM_TOL * r)
        && ref_dip_rad.is_none_or(|r| (dip_rad - r).abs() <= MAG_DIP_TOL_RAD)
}

// Quaternion helpers on the crate's `libm` wrappers: nalgebra's own would take the platform's
// maths library whenever `std` is linked, and the results must be the same bits everywhere.

/// `exp` of a rotation vector (rad): the exact rotation by `|v|` about `v`.
fn exp(v: &Vector3<Real>) -> UnitQuaternion<Real> {
    let th = v.norm();
    if th < 1e-12 {
        let q = Quaternion::new(1.0, 0.5 * v.x, 0.5 * v.y, 0.5 * v.z);
        return Unit::try_new(q, 0.0).unwrap_or_else(UnitQuaternion::identity);
    }
    let (s, c) = sin_cos(0.5 * th);
    let a = v * (s / th);
    UnitQuaternion::new_unchecked(Quaternion::new(c, a.x, a.y, a.z))
}

/// A rotation by `angle_rad` about world z (down: positive turns the heading to the right).
fn about_z(angle_rad: Real) -> UnitQuaternion<Real> {
    let (s, c) = sin_cos(0.5 * angle_rad);
    UnitQuaternion::new_unchecked(Quaternion::new(c, 0.0, 0.0, s))
}

/// `R = Rz(γ)·Ry(β)·Rx(α)` as a quaternion.
fn from_euler(e: crate::pose::Euler) -> UnitQuaternion<Real> {
    let (sr, cr) = sin_cos(0.5 * e.roll_rad);
    let (sp, cp) = sin_cos(0.5 * e.pitch_rad);
    let qx = UnitQuaternion::new_unchecked(Quaternion::new(cr, sr, 0.0, 0.0));
    let qy = UnitQuaternion::new_unchecked(Quaternion::new(cp, 0.0, sp, 0.0));
    about_z(e.yaw_rad) * qy * qx
}

/// Roll, pitch and heading by Eqs. (5)–(7) from the entries of the rotation matrix.
fn euler(q: &UnitQuaternion<Real>) -> (Real, Real, Real) {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let r31 = 2.0 * (x * z - w * y);
    let r32 = 2.0 * (y * z + w * x);
    let r33 = 1.0 - 2.0 * (x * x + y * y);
    let r21 = 2.0 * (x * y + w * z);
    let r11 = 1.0 - 2.0 * (y * y + z * z);
    (atan2(r32, r33), asin_clamped(-r31), atan2(r21, r11))
}

/// The heading alone, Eq. (7).
fn yaw_of(q: &UnitQuaternion<Real>) -> Real {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
}

/// `(sin, cos)` of roll and of pitch straight from the rotation matrix's third row, without the
/// angles: `sin α = R32/cβ`, `cos α = R33/cβ`, `sin β = −R31`, `cos β = √(R32² + R33²)`.
fn tilt_sc(q: &UnitQuaternion<Real>) -> ((Real, Real), (Real, Real)) {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let r31 = 2.0 * (x * z - w * y);
    let r32 = 2.0 * (y * z + w * x);
    let r33 = 1.0 - 2.0 * (x * x + y * y);
    let cp = sqrt(r32 * r32 + r33 * r33);
    let roll = if cp > 0.0 { (r32 / cp, r33 / cp) } else { (0.0, 1.0) };
    (roll, (-r31, cp))
}

/// The smallest rotation that turns the direction of `v` into `to` (a unit vector); `None` when
/// they are opposite (or `v` is zero).
fn shortest_rotation(v: &Vector3<Real>, to: &Vector3<Real>) -> Option<UnitQuaternion<Real>> {
    let n = v.norm();
    if n.is_nan() || n <= 0.0 {
        return None;
    }
    let u = v / n;
    let w = 1.0 + u.dot(to);
    if w <= 1e-9 {
        return None;
    }
    let a = u.cross(to);
    Unit::try_new(Quaternion::new(w, a.x, a.y, a.z), 0.0)
}

/// The rotation vector of a small rotation (rad): `2·(x, y, z)·sign(w)`, within `θ³/24` of the
/// exact one (the corrections it serves are below a degree per step).
fn small_rotation_vector(q: &UnitQuaternion<Real>) -> Vector3<Real> {
    let v = q.imag() * 2.0;
    if q.w < 0.0 { -v } else { v }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mag::earth_field_ned_ut;
    use crate::testutil::G;

    /// Step of the exact test runs (s): 100 Hz.
    const DT: f64 = 0.01;

    fn deg(x: f64) -> f64 {
        x.to_radians()
    }

    /// A motion: the orientation (body FRD → world NED) and the world-frame acceleration of the
    /// body at time t.
    type Motion = fn(f64) -> (UnitQuaternion<f64>, Vector3<f64>);

    /// Turning and rocking: heading at 0.3 rad/s, pitch ±11°, roll ±11°.
    fn rocking(t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let q = UnitQuaternion::from_euler_angles(0.2 * (0.4 * t).cos(), 0.2 * (0.5 * t).sin(), 0.3 * t);
        (q, Vector3::zeros())
    }

    /// Level, facing 30° east of north, shaken north-south at 1 Hz with ±5 m/s².
    fn shaken(t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, deg(30.0));
        (q, Vector3::new(5.0 * (2.0 * PI * t).sin(), 0.0, 0.0))
    }

    /// The angle (rad) between two orientations.
    fn err(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
        a.angle_to(b)
    }

    /// Exact samples of `motion` at steps `k0` to `k1` of [`DT`]: the body rate that turns `q(t)` into
    /// `q(t + Δt)` in one step, a gyro bias `bias(t)`, the specific force plus `shock(t)` (body),
    /// the field plus `field(t)` (world); `check(t, stage, truth)` after every step.
    #[expect(clippy::too_many_arguments, reason = "a test harness: each perturbation is its own closure")]
    fn run(
        s: &mut Attitude,
        motion: Motion,
        (k0, k1): (i64, i64),
        bias: impl Fn(f64) -> Vector3<f64>,
        shock: impl Fn(f64) -> Vector3<f64>,
        field: impl Fn(f64) -> Vector3<f64>,
        mut check: impl FnMut(f64, &Attitude, &UnitQuaternion<f64>, MagUse),
        start: bool,
    ) {
        let earth = earth_field_ned_ut(49.0, deg(65.0));
        for k in k0..=k1 {
            let t = k as f64 * DT;
            let (q, acc_w) = motion(t);
            let (q_prev, _) = motion(t - DT);
            let rate = (q_prev.inverse() * q).scaled_axis() / DT + bias(t);
            let f = q.inverse_transform_vector(&(acc_w - Vector3::new(0.0, 0.0, G))) + shock(t);
            let b = q.inverse_transform_vector(&(earth + field(t)));
            let dt = if start && k == k0 { 0.0 } else { DT };
            let used = s.update(k * 10_000_000, dt, Some(&rate), Some(&f), Some(&b));
            check(t, s, &q, used);
        }
    }

    fn none(_: f64) -> Vector3<f64> {
        Vector3::zeros()
    }

    fn stage() -> Attitude {
        Attitude::new(AttitudeParams { mag_rms_ut: 2.0, ..AttitudeParams::default() }).unwrap()
    }

    #[test]
    fn quaternion_helpers_agree_with_nalgebra() {
        let e = crate::pose::Euler::new(0.3, -1.1, 2.5);
        let q = from_euler(e);
        let n = UnitQuaternion::from_euler_angles(0.3, -1.1, 2.5);
        assert!(q.angle_to(&n) < 1e-12);
        let (r, p, y) = euler(&q);
        assert!((r - 0.3).abs() < 1e-12 && (p + 1.1).abs() < 1e-12 && (y - 2.5).abs() < 1e-12);
        assert!((yaw_of(&q) - 2.5).abs() < 1e-12);
        let ((sr, cr), (sp, cp)) = tilt_sc(&q);
        let close = |a: (f64, f64), x: f64| (a.0 - x.sin()).abs() < 1e-12 && (a.1 - x.cos()).abs() < 1e-12;
        assert!(close((sr, cr), 0.3) && close((sp, cp), -1.1));
        let v = Vector3::new(0.2, -0.4, 0.9);
        assert!(exp(&v).angle_to(&UnitQuaternion::from_scaled_axis(v)) < 1e-12);
        let to = -Vector3::z();
        let c = shortest_rotation(&v, &to).unwrap();
        assert!((c.transform_vector(&(v / v.norm())) - to).norm() < 1e-12);
        assert!(c.angle_to(&UnitQuaternion::rotation_between(&v, &to).unwrap()) < 1e-9);
        let small = exp(&Vector3::new(1e-3, -2e-3, 5e-4));
        // θ = 2.3 mrad: θ³/24 = 5e-10.
        assert!((small_rotation_vector(&small) - Vector3::new(1e-3, -2e-3, 5e-4)).norm() < 1e-9);
    }

    #[test]
    fn low_pass_has_unit_gain_and_starts_steady() {
        let mut f = LowPass::default();
        f.set_step(3.0, 0.005);
        let x = Vector3::new(1.0, -2.0, 9.81);
        f.reset(&x);
        for _ in 0..100 {
            let y = f.filter(&x);
            assert!((y - x).norm() < 1e-9 * x.norm(), "{y:?}");
        }
    }

    #[test]
    fn a_bias_that_appears_in_motion_is_learned_without_any_rest() {
        // Moving from the first sample; at 20 s a bias of 0.5 °/s on every axis appears.
        let b = Vector3::repeat(deg(0.5));
        let bias = move |t: f64| if t >= 20.0 { b } else { Vector3::zeros() };
        let mut s = stage();
        let mut worst_late = 0.0f64;
        run(
            &mut s,
            rocking,
            (0, 40_000),
            bias,
            none,
            none,
            |t, s, q, _| {
                if t > 300.0 {
                    worst_late = worst_late.max(err(&s.orientation(), q));
                }
            },
            true,
        );
        let e = s.bias_rad_per_s() - b;
        assert!(e.norm() < deg(0.05), "bias error {:?} °/s", e.map(f64::to_degrees));
        assert!(worst_late < deg(0.5), "error after 300 s {:.3}°", worst_late.to_degrees());
        // Without the bias estimate, the same bias would be worth 0.5 °/s · τ_mag = 4.5° of
        // heading and more: a control that the test can fail.
        let mut off = stage();
        off.p.tau_bias_s = 1e12;
        off.p.tau_bias_mag_s = 1e12;
        let mut worst_off = 0.0f64;
        run(
            &mut off,
            rocking,
            (0, 40_000),
            bias,
            none,
            none,
            |t, s, q, _| {
                if t > 300.0 {
                    worst_off = worst_off.max(err(&s.orientation(), q));
                }
            },
            true,
        );
        assert!(worst_off > 4.0 * worst_late.max(deg(0.1)), "{:.3}°", worst_off.to_degrees());
    }

    #[test]
    fn a_bias_is_learned_in_a_rest_of_two_seconds() {
        // 2 s at rest, then moving, with a bias of 0.5 °/s from the start.
        let b = Vector3::new(deg(0.5), deg(-0.3), deg(0.4));
        let still = |_: f64| rocking(0.0);
        let mut s = stage();
        run(&mut s, still, (0, 200), move |_| b, none, none, |_, _, _, _| {}, true);
        assert!(s.at_rest());
        let e = s.bias_rad_per_s() - b;
        assert!(e.norm() < deg(0.02), "bias error {:?} °/s", e.map(f64::to_degrees));
        // The 1.5 s before the detector saw rest left up to 0.75° of drift, which the
        // accelerometer and magnetometer remove.
        let mut worst = 0.0f64;
        run(
            &mut s,
            rocking,
            (0, 6000),
            move |_| b,
            none,
            none,
            |t, s, q, _| {
                if t > 30.0 {
                    worst = worst.max(err(&s.orientation(), q));
                }
            },
            false,
        );
        assert!(worst < deg(0.2), "{:.3}°", worst.to_degrees());
    }

    #[test]
    fn a_field_step_of_30_ut_for_10_s_is_ridden_through_on_the_gyro() {
        // +30 µT towards east from 60 s to 70 s: the field's heading moves by 55° and its
        // magnitude by 23 %.
        let step =
            |t: f64| if (60.0..70.0).contains(&t) { Vector3::new(0.0, 30.0, 0.0) } else { Vector3::zeros() };
        let mut s = stage();
        let (mut disturbed, mut worst, mut late) = (0, 0.0f64, 0.0f64);
        run(
            &mut s,
            rocking,
            (0, 10_000),
            none,
            none,
            step,
            |t, s, q, used| {
                let e = err(&s.orientation(), q);
                if (60.0..70.0).contains(&t) {
                    disturbed += usize::from(used == MagUse::Disturbed);
                }
                if t > 10.0 {
                    worst = worst.max(e);
                }
                if t > 80.0 {
                    late = late.max(e);
                }
            },
            true,
        );
        assert!(disturbed >= 990, "only {disturbed} of 1000 disturbed samples detected");
        assert!(worst < deg(0.5), "error during the step {:.3}°", worst.to_degrees());
        assert!(late < deg(0.1), "after it {:.3}°", late.to_degrees());
    }

    #[test]
    fn a_2g_shock_does_not_tilt_the_estimate() {
        // 20 ms of 2 g to the right at 30 s.
        let shock = |t: f64| {
            if (30.0..30.02).contains(&t) { Vector3::new(0.0, 2.0 * G, 0.0) } else { Vector3::zeros() }
        };
        let mut s = stage();
        let mut worst = 0.0f64;
        run(
            &mut s,
            rocking,
            (0, 6000),
            none,
            shock,
            none,
            |t, s, q, _| {
                if t > 25.0 {
                    worst = worst.max(err(&s.orientation(), q));
                }
            },
            true,
        );
        // A tilt from those samples alone would be atan(2) = 63°; through the low-pass filter
        // (3 s) the impulse of 0.39 m/s leaves about 0.5°.
        assert!(worst < deg(1.0), "{:.3}°", worst.to_degrees());
    }

    #[test]
    fn a_1_hz_translation_of_5_m_s2_does_not_tilt_the_estimate() {
        // Raw tilt swings by ±atan(5/9.81) = ±27°.
        let mut s = stage();
        let mut worst = 0.0f64;
        run(
            &mut s,
            shaken,
            (0, 6000),
            none,
            none,
            none,
            |t, s, q, _| {
                if t > 10.0 {
                    worst = worst.max(err(&s.orientation(), q));
                }
            },
            true,
        );
        assert!(worst < deg(0.5), "{:.3}°", worst.to_degrees());
    }

    /// Tumbling: every body axis turns through large angles (heading ±70°, pitch ±34°, roll ±46°).
    fn tumbling(t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let q = UnitQuaternion::from_euler_angles(
            0.8 * (0.5 * t).sin(),
            0.6 * (0.37 * t).sin(),
            1.2 * (0.23 * t).sin(),
        );
        (q, Vector3::zeros())
    }

    /// A stage that knows the Earth field of [`run`] (49 µT, dip 65°) from the first sample.
    fn known_field_stage() -> Attitude {
        Attitude::new(AttitudeParams {
            mag_rms_ut: 2.0,
            field_ut: Some(49.0),
            inclination_rad: Some(deg(65.0)),
            ..AttitudeParams::default()
        })
        .unwrap()
    }

    #[test]
    fn a_magnet_fixed_to_the_body_is_learned_as_hard_iron() {
        // An offset of (10, −5, 30) µT in the body frame from the first sample: the field's
        // magnitude and dip are wrong from the start, its heading by up to 60°.
        let o = Vector3::new(10.0, -5.0, 30.0);
        let earth = earth_field_ned_ut(49.0, deg(65.0));
        let mut s = known_field_stage();
        let (mut worst_raw, mut late) = (0.0f64, 0.0f64);
        for k in 0..=12_000i64 {
            let t = k as f64 * DT;
            let (q, _) = tumbling(t);
            let (q_prev, _) = tumbling(t - DT);
            let rate = (q_prev.inverse() * q).scaled_axis() / DT;
            let f = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, -G));
            let b = q.inverse_transform_vector(&earth) + o;
            let dt = if k == 0 { 0.0 } else { DT };
            s.update(k * 10_000_000, dt, Some(&rate), Some(&f), Some(&b));
            // What the raw field says of the heading: the control that the test can fail.
            let m = q.transform_vector(&b);
            worst_raw = worst_raw.max(m.y.atan2(m.x).abs());
            if t > 90.0 {
                late = late.max(err(&s.orientation(), &q));
            }
        }
        let e = s.hard_iron_ut() - o;
        assert!(e.norm() < 0.5, "offset error {e:?} µT");
        assert!(late < deg(0.5), "error after 90 s {:.3}°", late.to_degrees());
        assert!(worst_raw > deg(20.0), "the raw field errs by {:.1}° only", worst_raw.to_degrees());
    }

    #[test]
    fn a_field_that_varies_in_space_is_not_taken_for_hard_iron() {
        // A magnet on the table: its field (up to 20 µT) depends on where the body is, not on its
        // attitude. No offset may be fitted to it, and none is needed once it is gone.
        let mut s = known_field_stage();
        let near = |t: f64| {
            let d = 20.0 * (0.3 * t).sin().max(0.0);
            Vector3::new(d * (0.7 * t).cos(), d * (0.7 * t).sin(), 0.5 * d)
        };
        let mut worst = 0.0f64;
        run(
            &mut s,
            tumbling,
            (0, 12_000),
            none,
            none,
            near,
            |_, s, _, _| worst = worst.max(s.hard_iron_ut().norm()),
            true,
        );
        assert!(worst < 1e-12, "an offset of {worst:.2} µT was taken");
    }

    #[test]
    fn a_field_whose_heading_varies_across_the_room_is_not_taken_for_a_bias() {
        // No bias; the field's heading varies by ±3° as the body moves through the room (period
        // 40 s), as indoors. The heading corrections follow it, and their bias integral would
        // turn it into a bias of the vertical axis: the longer memory of the heading's integral
        // keeps that small. The bias is unknown throughout (no rest).
        let earth = earth_field_ned_ut(49.0, deg(65.0));
        let swirl = move |t: f64| {
            let d = deg(3.0) * (2.0 * PI * t / 40.0).sin();
            UnitQuaternion::from_euler_angles(0.0, 0.0, d).transform_vector(&earth) - earth
        };
        let worst_bias = |tau_bias_mag_s: f64| {
            let mut s = stage();
            s.p.tau_bias_mag_s = tau_bias_mag_s;
            let mut worst = 0.0f64;
            run(
                &mut s,
                rocking,
                (0, 30_000),
                none,
                none,
                swirl,
                |t, s, _, _| {
                    if t > 60.0 {
                        worst = worst.max(s.bias_rad_per_s().norm());
                    }
                },
                true,
            );
            worst
        };
        let ours = worst_bias(AttitudeParams::default().tau_bias_mag_s);
        let short = worst_bias(AttitudeParams::default().tau_bias_s);
        // 0.030 °/s against 0.068 °/s with the tilt's 30 s (as before the heading had its own).
        assert!(ours < deg(0.045), "bias {:.3} °/s", ours.to_degrees());
        assert!(
            short > 1.8 * ours,
            "τ = 30 s: {:.3} °/s, ours {:.3} °/s",
            short.to_degrees(),
            ours.to_degrees()
        );
    }

    #[test]
    fn the_heading_is_the_mean_of_the_first_samples_not_the_first_alone() {
        // The first sample carries +8 µT towards east (its heading 21° off, magnitude and dip
        // within the tests); the rest are exact. Aligned to that sample alone, the gyro test would
        // then refuse the true field (21° > 10° and > 3σ) for a whole minute.
        let first = |t: f64| if t < 0.5 * DT { Vector3::new(0.0, 8.0, 0.0) } else { Vector3::zeros() };
        let mut s = stage();
        let (mut at_2s, mut refused) = (f64::NAN, 0usize);
        run(
            &mut s,
            rocking,
            (0, 1000),
            none,
            none,
            first,
            |t, s, q, used| {
                refused += usize::from(used == MagUse::Disturbed);
                if (t - 2.0).abs() < 0.5 * DT {
                    at_2s = err(&s.orientation(), q);
                }
            },
            true,
        );
        assert!(at_2s < deg(0.5), "error after 2 s {:.3}°", at_2s.to_degrees());
        assert_eq!(refused, 0);
        let mut late = 0.0f64;
        run(
            &mut s,
            rocking,
            (1001, 3000),
            none,
            none,
            none,
            |_, s, q, _| late = late.max(err(&s.orientation(), q)),
            false,
        );
        assert!(late < deg(0.1), "{:.3}°", late.to_degrees());
    }
}
