//! The EKF baseline of the paper's evaluation, Eqs. (70)–(81).
//!
//! State `x = [x, y, z, φ, θ, ψ]` (70) (position in the world, Z-Y-X Euler angles), extended
//! beyond the paper by the gyro's bias `b_g` (three states, rad/s) and the relative scale error
//! `s_z` of its body-z axis, the one a ground robot turns about: the paper's 6 states treat a
//! constant bias and a constant scale error as white noise and become over-confident within
//! seconds (on the default simulation, a bias of up to 0.1°/s leaves only 27 % of the yaw errors
//! within the reported 3σ). The measured rate is `w = (1 + s_z·e_z e_zᵀ)·ω + b_g`. With
//! [`GyroParams::bias_rms_rad_per_s`](crate::params::GyroParams::bias_rms_rad_per_s) and [`GyroParams::scale_rms`](crate::params::GyroParams::scale_rms) 0 and no
//! bias walk (the defaults), these states stay zero and the filter is the paper's. Input `u = [ΔsL, ΔsR, ωx, ωy, ωz]` (71). The prediction (72) moves the position by the wheel
//! increments along the body axes (the ε-branch of Eqs. (15)–(16)) and the angles by the Euler
//! rates `E(φ, θ)·ω·Δt`; without a gyro, the body yaw rate is the odometric `Δγ/Δt` of Eq. (13),
//! so the odometer-only rows of both methods are the same model. Covariance by (76), updates by
//! (77)–(81) in Joseph form, one sensor after the other:
//!
//! - **accelerometer**, Eq. (73) with the sign fixed (docs/method.md, the note under (73)): the
//!   measurement is the gravity direction `−a/|a|`, the model `Rᵀ·[0, 0, 1]`, so a level robot at
//!   rest has zero innovation. As in the fusion method, the own acceleration from odometry
//!   (Eqs. (60)–(63)) is subtracted from `a` first when the odometer works. Noise: `a_RMS/|a|` per
//!   component of the unit vector, plus, without odometry, the own-acceleration bound on x and y
//!   (the counterpart of Eqs. (40)–(41)).
//! - **magnetometer**, Eq. (74): `B/|B|` against `Rᵀ·[cos δ·cos D, cos δ·sin D, sin δ]` with the
//!   inclination δ and the declination D; noise `B_RMS/|B|` per component.
//! - **landmarks**, Eq. (75): `[x, y, ψ]` with their MSEs; the heading innovation is wrapped by
//!   (58).
//!
//! A sample stamped before the step's end gets its noise aged by Eq. (51), as in the fusion method.

use crate::Real;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use crate::estimator::{Estimator, Innovations, Nis, SensorKind, SensorSet, StepInput};
use crate::fusion::{angle_diff, wrap_angle};
use crate::gate::{self, Gate, Verdict};
use crate::math::{AnchoredSinCos, PI, sin_cos, sq, sqrt};
#[cfg(doc)]
use crate::mse_fusion::MseFusionParams;
use crate::mse_fusion::validate_pose;
#[cfg(doc)]
use crate::params::MagParams;
use crate::params::{DEFAULT_INCLINATION_RAD, ParamError, RobotParams};
use crate::pose::{Euler, PoseMse, SinCos, rotation_partials_sc, rotation_sc};

/// Index of x in the state (70).
pub const IDX_X: usize = 0;
/// Index of y.
pub const IDX_Y: usize = 1;
/// Index of z.
pub const IDX_Z: usize = 2;
/// Index of roll φ.
pub const IDX_ROLL: usize = 3;
/// Index of pitch θ.
pub const IDX_PITCH: usize = 4;
/// Index of yaw ψ.
pub const IDX_YAW: usize = 5;
/// Index of the gyro bias about body x (then y, z) (rad/s).
pub const IDX_BIAS: usize = 6;
/// Index of the relative scale error of the gyro's body-z axis (-).
pub const IDX_SCALE_Z: usize = 9;
/// The state's dimension: the paper's six of (70), the gyro bias and the z scale error.
pub const STATE_DIM: usize = 10;

/// `cos θ` is floored at this in `E(φ, θ)` (Eq. (72)), |θ| ≤ 89.99°.
const COS_PITCH_FLOOR: Real = 1.7e-4;
/// An unknown (infinite) initial variance enters P as this (m² or rad²).
const UNKNOWN_VARIANCE: Real = 1e6;

/// Parameters of the EKF: the same sensor figures as the fusion method, plus the Earth field's
/// inclination that Eq. (74) needs and the gyro bias model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EkfParams {
    /// The robot's geometry and sensor models, shared with the stream and the fusion method;
    /// the field's inclination δ of Eq. (74) is [`MagParams::inclination_rad`], or
    /// [`DEFAULT_INCLINATION_RAD`] without it.
    pub robot: RobotParams,
    /// Without odometry, weigh each accelerometer sample also by how far its norm is from
    /// gravity, as the fusion method does ([`MseFusionParams::accel_weight_by_norm`]). Default
    /// `true`.
    pub accel_weight_by_norm: bool,
    /// Without odometry, add to the accelerometer's tilt variance the part of its squared
    /// innovation that the variances do not explain, as the fusion method does
    /// ([`MseFusionParams::accel_weight_by_innovation`]). Default `true`.
    pub accel_weight_by_innovation: bool,
}

impl Default for EkfParams {
    fn default() -> Self {
        Self { robot: RobotParams::default(), accel_weight_by_norm: true, accel_weight_by_innovation: true }
    }
}

/// The state (70) and the gyro bias.
pub type StateVector = SVector<Real, STATE_DIM>;
/// The states a direction measurement depends on (its Jacobian's non-zero columns).
const ANGLES: [usize; 3] = [IDX_ROLL, IDX_PITCH, IDX_YAW];

/// The largest variance the prediction leaves an angle (rad²): π², an angle known no better than
/// to within ±π (beyond the paper). Without a sensor of the tilt, the first-order transition
/// `F = I + J·Δt` turns the roll and pitch variances into each other at the yaw rate and lengthens
/// them by `1 + (ω·Δt)²` each step: with odometry alone they overflowed f32 after 957.8 s of the
/// simulated 30° slope (`reproduce --duration 2000 --trajectories 2 --precision f32`), f64 after
/// 1 336 s with the gyro, and the stream refused every later step.
const MAX_ANGLE_VARIANCE_RAD2: Real = PI * PI;

/// Cap the angles' variances at [`MAX_ANGLE_VARIANCE_RAD2`] by scaling each one's row and
/// column (`D·P·D` with a diagonal `D ≤ I`: the covariance stays symmetric positive
/// semi-definite, and the correlations stay as they were).
fn cap_angle_variances(p: &mut StateCovariance) {
    for i in ANGLES {
        let v = p[(i, i)];
        if v > MAX_ANGLE_VARIANCE_RAD2 {
            let s = sqrt(MAX_ANGLE_VARIANCE_RAD2 / v);
            for j in 0..STATE_DIM {
                p[(i, j)] *= s;
                p[(j, i)] *= s;
            }
        }
    }
}

/// The state's covariance P.
pub type StateCovariance = SMatrix<Real, STATE_DIM, STATE_DIM>;
type Mat9x5 = SMatrix<Real, STATE_DIM, 5>;
type Mat3x9 = SMatrix<Real, 3, STATE_DIM>;

/// The EKF of Eqs. (70)–(81).
#[derive(Clone, Copy, Debug)]
pub struct Ekf {
    p: EkfParams,
    x: StateVector,
    cov: StateCovariance,
    field_dir_world: Vector3<Real>,
    /// Gates of the magnetometer, of landmark fixes and of the accelerometer ([`crate::gate`]).
    gates: [Gate; 3],
    /// The innovations of the last step ([`Estimator::innovations`]).
    innovations: Innovations,
    /// The sines and cosines of roll, pitch and heading, which the prediction and the two
    /// direction updates of a step need at angles that differ by little
    /// ([`AnchoredSinCos`]: about an ulp from `libm`'s, at a third of the cost).
    trig: [AnchoredSinCos; 3],
}

/// The Euler-rate matrix `E(φ, θ)` of Eq. (72) and its partial derivatives by φ and θ.
pub fn euler_rate_matrix(roll_rad: Real, pitch_rad: Real) -> (Matrix3<Real>, Matrix3<Real>, Matrix3<Real>) {
    euler_rate_matrix_sc(sin_cos(roll_rad), sin_cos(pitch_rad))
}

/// [`euler_rate_matrix`] from the sines and cosines of roll and pitch.
#[rustfmt::skip]
fn euler_rate_matrix_sc(
    (sf, cf): (Real, Real),
    (st, ct): (Real, Real),
) -> (Matrix3<Real>, Matrix3<Real>, Matrix3<Real>) {
    let ct = if ct.abs() < COS_PITCH_FLOOR { COS_PITCH_FLOOR.copysign(ct) } else { ct };
    let (tt, sec) = (st / ct, 1.0 / ct);
    let e = Matrix3::new(
        1.0, sf * tt, cf * tt,
        0.0, cf,      -sf,
        0.0, sf * sec, cf * sec,
    );
    let de_droll = Matrix3::new(
        0.0, cf * tt,  -sf * tt,
        0.0, -sf,      -cf,
        0.0, cf * sec, -sf * sec,
    );
    // d tanθ/dθ = sec²θ, d secθ/dθ = secθ·tanθ.
    let de_dpitch = Matrix3::new(
        0.0, sf * sec * sec,  cf * sec * sec,
        0.0, 0.0,             0.0,
        0.0, sf * sec * tt,   cf * sec * tt,
    );
    (e, de_droll, de_dpitch)
}

impl Ekf {
    /// The filter with parameters `p`, starting at `initial` (its MSEs become the diagonal of P).
    ///
    /// # Errors
    /// A parameter or the initial pose out of range.
    pub fn new(p: EkfParams, initial: PoseMse) -> Result<Self, ParamError> {
        p.robot.validate()?;
        validate_pose(&initial)?;
        let (si, ci) = sin_cos(p.robot.mag.inclination_rad.unwrap_or(DEFAULT_INCLINATION_RAD));
        let (sd, cd) = sin_cos(p.robot.mag.declination_rad);
        let mut s = Self {
            p,
            x: StateVector::zeros(),
            cov: StateCovariance::zeros(),
            field_dir_world: Vector3::new(ci * cd, ci * sd, si),
            gates: [Gate::default(); 3],
            innovations: Innovations::default(),
            trig: [AnchoredSinCos::ZERO; 3],
        };
        s.set_pose(initial);
        for i in 0..3 {
            s.cov[(IDX_BIAS + i, IDX_BIAS + i)] = sq(p.robot.gyro.bias_rms_rad_per_s);
        }
        s.cov[(IDX_SCALE_Z, IDX_SCALE_Z)] = sq(p.robot.gyro.scale_rms);
        Ok(s)
    }

    /// Replace the pose and its covariance (tests, resets); the gyro's bias and scale estimates
    /// and their covariance stay, their correlations with the pose are dropped.
    pub fn set_pose(&mut self, pose: PoseMse) {
        let a = pose.attitude;
        let pose_state =
            [pose.position_m.x, pose.position_m.y, pose.position_m.z, a.roll_rad, a.pitch_rad, a.yaw_rad];
        self.x.fixed_rows_mut::<6>(0).copy_from_slice(&pose_state);
        let m = pose.mse_attitude_rad2;
        let v = [
            pose.mse_position_m2.x,
            pose.mse_position_m2.y,
            pose.mse_position_m2.z,
            m.roll_rad,
            m.pitch_rad,
            m.yaw_rad,
        ];
        let gyro = self.cov.fixed_view::<4, 4>(IDX_BIAS, IDX_BIAS).into_owned();
        self.cov = StateCovariance::zeros();
        for (i, v) in v.into_iter().enumerate() {
            self.cov[(i, i)] = if v.is_finite() { v } else { UNKNOWN_VARIANCE };
        }
        self.cov.fixed_view_mut::<4, 4>(IDX_BIAS, IDX_BIAS).copy_from(&gyro);
    }

    /// The covariance P.
    pub fn covariance(&self) -> &StateCovariance {
        &self.cov
    }

    /// The covariance of the pose's six parameters, `[x, y, z, roll, pitch, yaw]` (m, rad), with
    /// their correlations: the block of [`Self::covariance`] that [`Estimator::pose`]'s MSEs are
    /// the diagonal of.
    pub fn pose_covariance(&self) -> nalgebra::Matrix6<Real> {
        self.cov.fixed_view::<6, 6>(IDX_X, IDX_X).into_owned()
    }

    /// The state vector: (70) and the gyro bias.
    pub fn state(&self) -> &StateVector {
        &self.x
    }

    /// The estimated gyro bias (rad/s), subtracted from every gyro sample.
    pub fn gyro_bias_rad_per_s(&self) -> Vector3<Real> {
        self.x.fixed_rows::<3>(IDX_BIAS).into_owned()
    }

    /// The estimated relative scale error of the gyro's z axis (-).
    pub fn gyro_scale_error_z(&self) -> Real {
        self.x[IDX_SCALE_Z]
    }

    fn angles(&self) -> Euler {
        Euler::new(self.x[IDX_ROLL], self.x[IDX_PITCH], self.x[IDX_YAW])
    }

    /// The sines and cosines of the state's roll, pitch and heading ([`Self::trig`]).
    fn sin_cos(&mut self) -> SinCos {
        let [r, p, y] = &mut self.trig;
        SinCos { roll: r.of(self.x[IDX_ROLL]), pitch: p.of(self.x[IDX_PITCH]), yaw: y.of(self.x[IDX_YAW]) }
    }

    /// The prediction (72) and its Jacobians: returns `(f(x, u), F, G)` for the wheel increments
    /// and the measured body rate `w` (already the odometric one when there is no gyro;
    /// `dyaw_from_wheels` tells G that ω_z comes from the wheels). A measured rate is corrected
    /// by the state's bias and z scale, `ω = w − b_g` with `ω_z` divided by `1 + s_z`; both are
    /// constant over the step.
    pub fn predict_model(
        &self,
        x: &StateVector,
        ds: (Real, Real),
        w: &Vector3<Real>,
        dt: Real,
        dyaw_from_wheels: bool,
    ) -> (StateVector, StateCovariance, Mat9x5) {
        let sc = SinCos::of(Euler::new(x[IDX_ROLL], x[IDX_PITCH], x[IDX_YAW]));
        let pr = self.predict_blocks(x, &sc, &Motion { ds, w: *w, dt, dyaw_from_wheels });
        let mut f = StateCovariance::identity();
        let mut g = Mat9x5::zeros();
        for i in 0..6 {
            for k in 0..7 {
                f[(i, 3 + k)] += pr.a[k][i];
            }
            for k in 0..5 {
                g[(i, k)] = pr.g[i][k];
            }
        }
        (pr.x, f, g)
    }

    /// [`Self::predict_model`] as its non-zero blocks ([`Prediction`]), which is what the
    /// covariance's propagation reads, with `sc` the sines and cosines of `x`'s angles.
    fn predict_blocks(&self, x: &StateVector, sc: &SinCos, u: &Motion) -> Prediction {
        let Motion { ds, ref w, dt, dyaw_from_wheels } = *u;
        let scale = 1.0 + x[IDX_SCALE_Z];
        let w = if dyaw_from_wheels {
            *w
        } else {
            let mut c = w - x.fixed_rows::<3>(IDX_BIAS);
            c.z /= scale;
            c
        };
        let b = self.p.robot.odometry.axle_width_m;
        let (l, r) = ds;
        let rot = rotation_sc(sc);
        let ((sa, ca), (sb, cb)) = (sc.roll, sc.pitch);
        // The body-frame displacement d = (d₀, d₁, 0) (the ε-branch of (15)–(16)) moves the
        // position by R·d = R's columns 0 and 1 times d₀ and d₁.
        let (d0, d1) = (0.5 * (l + r), (l * l - r * r) / (4.0 * b));
        let rd: [Real; 3] = core::array::from_fn(|i| rot[(i, 0)] * d0 + rot[(i, 1)] * d1);
        // E(φ, θ)·ω of (72) with q = sin φ·ω_y + cos φ·ω_z and v = cos φ·ω_y − sin φ·ω_z:
        // E·ω = (ω_x + tan θ·q, v, sec θ·q); its partials by φ, (tan θ·v, −q, sec θ·v), and by
        // θ, (sec²θ·q, 0, sec θ·tan θ·q). cos θ is floored as in `euler_rate_matrix`.
        let cf = if cb.abs() < COS_PITCH_FLOOR { COS_PITCH_FLOOR.copysign(cb) } else { cb };
        let (tt, sec) = (sb / cf, 1.0 / cf);
        let (q, v) = (sa * w.y + ca * w.z, ca * w.y - sa * w.z);
        let ew = [w.x + tt * q, v, sec * q];
        let mut out = *x;
        for i in 0..3 {
            out[i] += rd[i];
            out[3 + i] += ew[i] * dt;
        }
        // A = F − I on F's rows 0–5, columns 3–9, by columns: `a[k][i]` is A's entry (i, 3 + k).
        let mut a = [[0.0; 6]; 7];
        // ∂(R·d)/∂φ = R's column 2 times d₁ (R's column 0 does not depend on φ, column 1's
        // partial is column 2); ∂/∂θ: column 0's partial (−sin θ·cos ψ, −sin θ·sin ψ, −cos θ)
        // times d₀ plus sin φ·(column 0) times d₁; ∂/∂ψ = e_z × R·d.
        let (sg, cg) = sc.yaw;
        let dc0 = [-sb * cg, -sb * sg, -cb];
        for i in 0..3 {
            a[0][i] = rot[(i, 2)] * d1;
            a[1][i] = dc0[i] * d0 + sa * rot[(i, 0)] * d1;
        }
        (a[2][0], a[2][1]) = (-rd[1], rd[0]);
        let (dew_droll, dew_dpitch) = ([tt * v, -q, sec * v], [sec * sec * q, 0.0, sec * tt * q]);
        // E's entries, for the bias's columns and G.
        let em = [[1.0, sa * tt, ca * tt], [0.0, ca, -sa], [0.0, sa * sec, ca * sec]];
        for i in 0..3 {
            a[IDX_ROLL - 3][3 + i] = dew_droll[i] * dt;
            a[IDX_PITCH - 3][3 + i] = dew_dpitch[i] * dt;
        }
        if !dyaw_from_wheels {
            // ∂(E·ω·Δt)/∂b = −E·Δt, with ∂ω_z/∂b_z = −1/(1 + s_z); ∂ω_z/∂s_z = −ω_z/(1 + s_z).
            for i in 0..3 {
                for k in 0..3 {
                    a[IDX_BIAS - 3 + k][3 + i] = -em[i][k] * dt;
                }
                a[IDX_BIAS - 3 + 2][3 + i] /= scale;
                a[IDX_SCALE_Z - 3][3 + i] = -em[i][2] * w.z / scale * dt;
            }
        }
        let mut g = [[0.0; 5]; 6];
        let (gl, gr) = (l / (2.0 * b), -r / (2.0 * b));
        for i in 0..3 {
            g[i][0] = rot[(i, 0)] * 0.5 + rot[(i, 1)] * gl;
            g[i][1] = rot[(i, 0)] * 0.5 + rot[(i, 1)] * gr;
        }
        for i in 0..3 {
            if dyaw_from_wheels {
                // ω_z = (ΔsL − ΔsR)/(b·Δt): the angles depend on the wheels through E·e_z/b.
                // There is no gyro input then: its columns are zero.
                g[3 + i] = [em[i][2] / b, -em[i][2] / b, 0.0, 0.0, 0.0];
            } else {
                g[3 + i] = [0.0, 0.0, em[i][0] * dt, em[i][1] * dt, em[i][2] * dt / scale];
            }
        }
        Prediction { x: out, a, g }
    }

    /// A direction measurement `h(x) = Rᵀ·v_world` (Eqs. (73)–(74)) and its Jacobian H.
    pub fn direction_model(x: &StateVector, v_world: &Vector3<Real>) -> (Vector3<Real>, Mat3x9) {
        Self::direction_model_sc(&SinCos::of(Euler::new(x[IDX_ROLL], x[IDX_PITCH], x[IDX_YAW])), v_world)
    }

    /// [`Self::direction_model`] from the sines and cosines of the angles.
    fn direction_model_sc(sc: &SinCos, v_world: &Vector3<Real>) -> (Vector3<Real>, Mat3x9) {
        let rot = rotation_sc(sc);
        let dr = rotation_partials_sc(sc);
        let mut h = Mat3x9::zeros();
        for k in 0..3 {
            // ∂(Rᵀv)_i/∂angle_k = Σ_j ∂R_ji/∂angle_k · v_j
            for i in 0..3 {
                h[(i, 3 + k)] = (0..3).map(|j| dr[j][i][k] * v_world[j]).sum();
            }
        }
        (rot.transpose() * v_world, h)
    }

    /// [`Self::direction_model`] for the gravity direction `e_z` of (73): `Rᵀ·e_z` is R's third
    /// row, which with its partials does not depend on the heading, so it takes the sines and
    /// cosines of roll and pitch only. The same entries as the general model's (where an entry is
    /// zero, its sign may differ); its column of the heading is zero, so its update reads P's
    /// columns of roll and pitch only.
    pub fn gravity_model(x: &StateVector) -> (Vector3<Real>, Mat3x9) {
        Self::gravity_model_sc(sin_cos(x[IDX_ROLL]), sin_cos(x[IDX_PITCH]))
    }

    /// [`Self::gravity_model`] from the sines and cosines of roll and pitch.
    fn gravity_model_sc((sa, ca): (Real, Real), (sb, cb): (Real, Real)) -> (Vector3<Real>, Mat3x9) {
        let mut h = Mat3x9::zeros();
        h[(0, IDX_PITCH)] = -cb;
        h[(1, IDX_ROLL)] = ca * cb;
        h[(1, IDX_PITCH)] = -sa * sb;
        h[(2, IDX_ROLL)] = -sa * cb;
        h[(2, IDX_PITCH)] = -ca * sb;
        (Vector3::new(-sb, sa * cb, ca * cb), h)
    }

    /// One update (77)–(81) with an `h` whose only non-zero columns are `cols`. Skipped
    /// (false) when S is not invertible.
    fn update<const N: usize>(
        &mut self,
        innovation: &Vector3<Real>,
        h: &Mat3x9,
        cols: [usize; N],
        r: &Matrix3<Real>,
    ) -> bool {
        let o = observe(&self.cov, h, cols, r);
        let Some(s_inv) = o.s.try_inverse() else { return false };
        self.update_with(innovation, h, &o, &s_inv);
        true
    }

    /// [`Self::update`] with P's observed columns and `S⁻¹` already at hand ([`observe`]).
    ///
    /// `P·Hᵀ = P_c·H_cᵀ`, with `P_c` the observed columns and `H_c` the same columns of H, so the
    /// gain (79) is `K = P_c·H_cᵀ·S⁻¹`, the state's correction (80) `K·e = P_c·v` with
    /// `v = H_cᵀ·S⁻¹·e`, and (81), written `P − K·S·Kᵀ`, is `P − P_c·W·P_cᵀ` with the N × N
    /// `W = H_cᵀ·S⁻¹·H_c`: N terms, two for the gravity direction (which sees roll and pitch
    /// only), where `K·(P·Hᵀ)ᵀ` sums one term per measurement row, three. For the optimal gain this
    /// equals the Joseph form `(I − KH)·P·(I − KH)ᵀ + K·R·Kᵀ` at a seventh of the cost; the
    /// property tests below hold it to the dense `P − K·H·P` and keep P symmetric positive
    /// semi-definite. Formed on the lower triangle (column j from row j down: contiguous, so
    /// vectorised) and mirrored, so P stays exactly symmetric.
    fn update_with<const N: usize>(
        &mut self,
        e: &Vector3<Real>,
        h: &Mat3x9,
        o: &Observed<N>,
        s_inv: &Matrix3<Real>,
    ) {
        let hc = |r: usize, n: usize| h[(r, o.cols[n])];
        let t = s_inv * e;
        let v: [Real; N] = core::array::from_fn(|n| hc(0, n) * t[0] + hc(1, n) * t[1] + hc(2, n) * t[2]);
        // Column m of S⁻¹·H_c, then column m of W.
        let sh: [[Real; 3]; N] = core::array::from_fn(|m| {
            core::array::from_fn(|r| {
                s_inv[(r, 0)] * hc(0, m) + s_inv[(r, 1)] * hc(1, m) + s_inv[(r, 2)] * hc(2, m)
            })
        });
        let w: [[Real; N]; N] = core::array::from_fn(|m| {
            core::array::from_fn(|n| hc(0, n) * sh[m][0] + hc(1, n) * sh[m][1] + hc(2, n) * sh[m][2])
        });
        // (80): x += P_c·v.
        for (i, xi) in self.x.iter_mut().enumerate() {
            let mut d = o.p_c[0][i] * v[0];
            #[expect(clippy::needless_range_loop, reason = "n indexes the columns and v alike")]
            for n in 1..N {
                d += o.p_c[n][i] * v[n];
            }
            *xi += d;
        }
        // U = P_c·W, column m: Σ_n P_c's column n times W_nm.
        let mut u = [[0.0; STATE_DIM]; N];
        for (um, wm) in u.iter_mut().zip(&w) {
            for (n, pn) in o.p_c.iter().enumerate() {
                for (ui, pi) in um.iter_mut().zip(pn) {
                    *ui += pi * wm[n];
                }
            }
        }
        // (81): P −= U·P_cᵀ, entry (i, j) = Σ_m U_im·P_c[m]_j, on the lower triangle.
        for (j, col) in self.cov.as_mut_slice().chunks_exact_mut(STATE_DIM).enumerate() {
            let b: [Real; N] = core::array::from_fn(|m| o.p_c[m][j]);
            for (i, pi) in col.iter_mut().enumerate().skip(j) {
                let mut d = u[0][i] * b[0];
                for m in 1..N {
                    d += u[m][i] * b[m];
                }
                *pi -= d;
            }
        }
        symmetrise(&mut self.cov);
        self.x[IDX_ROLL] = wrap_angle(self.x[IDX_ROLL]);
        self.x[IDX_YAW] = wrap_angle(self.x[IDX_YAW]);
    }
}

/// P's upper triangle from its lower: after an update that formed only the lower, or a
/// propagation whose two triangles differ by rounding, P is exactly symmetric again.
fn symmetrise(p: &mut StateCovariance) {
    for j in 0..STATE_DIM {
        for i in j + 1..STATE_DIM {
            p[(j, i)] = p[(i, j)];
        }
    }
}

/// What an update with a Jacobian H whose only non-zero columns are `cols` reads of P (a
/// direction sees the three angles, the gravity direction only roll and pitch, a fix x, y and the
/// heading): those columns, copied before the update overwrites them, and `S = H·P·Hᵀ + R` (78).
struct Observed<const N: usize> {
    cols: [usize; N],
    /// `p_c[n]` is P's column `cols[n]`.
    p_c: [[Real; STATE_DIM]; N],
    s: Matrix3<Real>,
}

/// [`Observed`] for `h`, `cols` and the measurement noise `r`: `S = H_c·P_cc·H_cᵀ + R` from the
/// N × N block of P at the observed columns, a small part of the dense products' work.
fn observe<const N: usize>(
    p: &StateCovariance,
    h: &Mat3x9,
    cols: [usize; N],
    r: &Matrix3<Real>,
) -> Observed<N> {
    let p_c: [[Real; STATE_DIM]; N] = core::array::from_fn(|n| core::array::from_fn(|i| p[(i, cols[n])]));
    let dot = |a: &dyn Fn(usize) -> Real, b: &dyn Fn(usize) -> Real| {
        let mut v = a(0) * b(0);
        for n in 1..N {
            v += a(n) * b(n);
        }
        v
    };
    // Row i of H_c·P_cc at the observed column m, then S's entry (i, j).
    let hp: [[Real; N]; 3] =
        core::array::from_fn(|i| core::array::from_fn(|m| dot(&|n| h[(i, cols[n])], &|n| p_c[m][cols[n]])));
    let s = Matrix3::from_fn(|i, j| dot(&|m| hp[i][m], &|m| h[(j, cols[m])])) + r;
    Observed { cols, p_c, s }
}

/// The input of the prediction (72): the wheel increments (m), the body rate (rad/s; the
/// odometric one when `dyaw_from_wheels`) and the step (s).
struct Motion {
    ds: (Real, Real),
    w: Vector3<Real>,
    dt: Real,
    dyaw_from_wheels: bool,
}

/// The prediction (72) with the non-zero blocks of its Jacobians ([`Ekf::predict_model`]): F is
/// the identity but for its rows 0–5, columns 3–9, G is zero below row 5.
struct Prediction {
    /// `f(x, u)`.
    x: StateVector,
    /// `A = F − I` on F's rows 0–5, columns 3–9, by columns: `a[k][i]` is A's entry (i, 3 + k).
    a: [[Real; 6]; 7],
    /// G's rows 0–5.
    g: [[Real; 5]; 6],
}

/// `P ← F·P·Fᵀ + G·diag(u)·Gᵀ` of (76) for the blocks of F and G ([`Prediction`]): F is the identity
/// but for rows 0–5, columns 3–9 (the position's and the angles' dependence on the angles, the
/// gyro's bias and scale), G is zero below row 5. Costs about a third of the dense products.
/// The second product and `G·diag(u)·Gᵀ` are formed on the lower triangle only: the caller
/// mirrors it ([`symmetrise`]).
fn propagate_covariance(
    m: &mut StateCovariance,
    a_cols: &[[Real; 6]; 7],
    g: &[[Real; 5]; 6],
    u: &[Real; 5],
    angles_from_wheels: bool,
) {
    // A = F − I on its non-zero block, rows 0–5 and columns 3–9 (by columns); the position's
    // rows depend on the angles only (A's first three columns), and so does G's on the wheels
    // only (its first two): the sums below skip the terms that are zero, in the order of the
    // dense products.
    // Each sum runs over k in order, as in the dense products; the loops over the other index
    // are of fixed length over contiguous entries (P and M by columns), which the compiler
    // turns into vector instructions without changing any lane's arithmetic.
    // M = F·P = P + A·P, in place: column j of A·P, rows 0–5, from the column's rows 3–9 as they
    // were.
    for j in 0..STATE_DIM {
        let pj: [Real; 7] = core::array::from_fn(|k| m[(3 + k, j)]);
        let mut v: [Real; 6] = core::array::from_fn(|i| a_cols[0][i] * pj[0]);
        for k in 1..3 {
            for i in 0..6 {
                v[i] += a_cols[k][i] * pj[k];
            }
        }
        for k in 3..7 {
            for i in 3..6 {
                v[i] += a_cols[k][i] * pj[k];
            }
        }
        for (i, vi) in v.iter().enumerate() {
            m[(i, j)] += vi;
        }
    }
    // F·P·Fᵀ = M + M·Aᵀ: column l of M·Aᵀ is Σ_k M's column 3 + k times A_lk, from row l down.
    let mut mat = [[0.0; STATE_DIM]; 6];
    for (l, out) in mat.iter_mut().enumerate() {
        let col = |k: usize| &m.as_slice()[(3 + k) * STATE_DIM + l..(4 + k) * STATE_DIM];
        for (o, ci) in out[l..].iter_mut().zip(col(0)) {
            *o = ci * a_cols[0][l];
        }
        // A range, not an iterator with `take` and `skip`: with those the compiler kept a
        // loop at run time (measured without LTO: 6 897 instructions a step against 4 925).
        #[expect(clippy::needless_range_loop, reason = "k indexes A's column and M's alike")]
        for k in 1..(if l < 3 { 3 } else { 7 }) {
            let alk = a_cols[k][l];
            for (o, ci) in out[l..].iter_mut().zip(col(k)) {
                *o += ci * alk;
            }
        }
    }
    for (l, col) in mat.iter().enumerate() {
        for (i, v) in col.iter().enumerate().skip(l) {
            m[(i, l)] += v;
        }
    }
    // G·diag(u)·Gᵀ on rows and columns 0–5: (G_ik·u_k)·G_lk summed over k. The position's rows
    // of G have the wheels' columns only (k < 2); the angles' rows have the gyro's (k ≥ 2), or
    // with `angles_from_wheels` the wheels' instead: the sums skip the zero terms, and the
    // blocks of position and angles are independent unless the angles come from the wheels.
    let (wheels, gyro) = (0..2, if angles_from_wheels { 0..2 } else { 2..5 });
    let add = |m: &mut StateCovariance, i: usize, l: usize, ks: core::ops::Range<usize>| {
        let mut q = g[i][ks.start] * u[ks.start] * g[l][ks.start];
        for k in ks.start + 1..ks.end {
            q += g[i][k] * u[k] * g[l][k];
        }
        m[(i, l)] += q;
    };
    for l in 0..3 {
        for i in l..3 {
            add(m, i, l, wheels.clone());
        }
        if angles_from_wheels {
            for i in 3..6 {
                add(m, i, l, wheels.clone());
            }
        }
    }
    for l in 3..6 {
        for i in l..6 {
            add(m, i, l, gyro.clone());
        }
    }
}

impl Ekf {
    /// [`Self::update`] behind gate `g` ([`crate::gate`]): the Mahalanobis distance of the
    /// innovation against `S = H·P·Hᵀ + R` is tested against `threshold`; on re-acceptance the
    /// squared innovation is first added to the variances of the states it observes. Returns
    /// whether the update was applied.
    fn gated_update<const N: usize>(
        &mut self,
        g: usize,
        t_nanos: i64,
        e: &Vector3<Real>,
        (h, cols): (&Mat3x9, [usize; N]),
        r: &Matrix3<Real>,
        threshold: Real,
    ) -> bool {
        let o = observe(&self.cov, h, cols, r);
        let Some(s_inv) = o.s.try_inverse() else { return false };
        let d2 = (e.transpose() * s_inv * e)[0];
        // The magnetometer and the accelerometer measure a direction: their innovation lies in
        // the plane across it, two degrees of freedom; a landmark fix has three.
        let nis = Some(Nis { value: d2, dof: if g == 1 { 3 } else { 2 } });
        match g {
            0 => self.innovations.mag = nis,
            1 => self.innovations.landmarks = nis,
            _ => self.innovations.accel = nis,
        }
        match self.gates[g].check(t_nanos, d2, threshold) {
            Verdict::Gated => false,
            Verdict::Use => {
                self.update_with(e, h, &o, &s_inv);
                true
            }
            Verdict::Reaccept => {
                // Spread the squared innovation back onto the observed states: P += Hᵀ·diag(e²)·H
                // (H's rows are unit or direction rows here, so this adds e² along each).
                let inflate = h.transpose() * Matrix3::from_diagonal(&e.component_mul(e)) * h;
                self.cov += (inflate + inflate.transpose()) * 0.5;
                self.update(e, h, cols, r)
            }
        }
    }

    /// The accelerometer update (73): the gravity direction `−(a − own)/|a − own|` against
    /// `Rᵀ·e_z`; without odometry the noise grows with the own-acceleration bound, the norm
    /// deviation and the innovation, as in the fusion method. Returns whether it was applied.
    fn update_accel(&mut self, t_nanos: i64, a: &Vector3<Real>, own: Option<Vector3<Real>>) -> bool {
        let (sp, rp) = (self.p, self.p.robot);
        let g = -(a - own.unwrap_or_else(Vector3::zeros));
        let n = g.norm();
        if n <= 1e-3 {
            return false;
        }
        let y = g / n;
        let (sc_roll, sc_pitch) = (self.trig[0].of(self.x[IDX_ROLL]), self.trig[1].of(self.x[IDX_PITCH]));
        let (h_x, h) = Self::gravity_model_sc(sc_roll, sc_pitch);
        let s2 = sq(rp.accel.rms_m_per_s2 / n);
        let (own_xy, own_z) = match own {
            Some(_) => (0.0, 0.0),
            None if sp.accel_weight_by_norm => {
                let d2 = sq(n - rp.accel.gravity_m_per_s2);
                ((sq(rp.accel.own_accel_bound_m_per_s2) + d2) / (n * n), d2 / (n * n))
            }
            None => (sq(rp.accel.own_accel_bound_m_per_s2 / n), 0.0),
        };
        let e = y - h_x;
        let r0 = Vector3::new(s2 + own_xy, s2 + own_xy, s2 + own_z);
        let tilt = [IDX_ROLL, IDX_PITCH];
        // Without odometry: the part of each squared innovation that S = H·P·Hᵀ + R does not
        // explain is taken as own acceleration and added to R.
        let robust = if own.is_none() && sp.accel_weight_by_innovation {
            let s_pred = observe(&self.cov, &h, tilt, &Matrix3::from_diagonal(&r0)).s.diagonal();
            Vector3::from_fn(|i, _| (e[i] * e[i] - s_pred[i]).max(0.0))
        } else {
            Vector3::zeros()
        };
        let r = Matrix3::from_diagonal(&(r0 + robust));
        self.gated_update(2, t_nanos, &e, (&h, tilt), &r, gate::CHI2_3DOF * gate::TILT_MSE_UNDERESTIMATE)
    }
}

impl Estimator for Ekf {
    fn step(&mut self, input: &StepInput) -> SensorSet {
        let rp = self.p.robot;
        let dt = input.dt_secs;
        let mut fused = SensorSet::NONE;
        self.innovations = Innovations::default();
        let prev_pos = Vector3::new(self.x[IDX_X], self.x[IDX_Y], self.x[IDX_Z]);
        let prev_yaw = self.x[IDX_YAW];

        // Prediction (72), (76).
        if input.wheels.is_some() || input.gyro_rad_per_s.is_some() {
            let ds = input.wheels.map_or((0.0, 0.0), |w| (w.ds_left_m, w.ds_right_m));
            let b = rp.odometry.axle_width_m;
            let from_wheels = input.gyro_rad_per_s.is_none();
            let w = match input.gyro_rad_per_s {
                Some(w) => w,
                None if dt > 0.0 => Vector3::new(0.0, 0.0, (ds.0 - ds.1) / (b * dt)), // Eq. (13)
                None => Vector3::zeros(),
            };
            // With dt = 0 and no gyro, the odometric heading increment enters as a rotation
            // over a nominal unit step so it is not lost.
            let (w, dt_model) = if from_wheels && dt <= 0.0 {
                (Vector3::new(0.0, 0.0, (ds.0 - ds.1) / b), 1.0)
            } else {
                (w, dt)
            };
            let sc = self.sin_cos();
            let pr = self.predict_blocks(
                &self.x,
                &sc,
                &Motion { ds, w, dt: dt_model, dyaw_from_wheels: from_wheels },
            );
            let d2 =
                rp.odometry.rel_error * rp.odometry.rel_error * input.wheels.map_or(1.0, |w| w.mse_scale);
            let q = rp.gyro.rms_rad_per_s * rp.gyro.rms_rad_per_s;
            let u = [d2 * ds.0 * ds.0, d2 * ds.1 * ds.1, q, q, q];
            propagate_covariance(&mut self.cov, &pr.a, &pr.g, &u, from_wheels); // (76)
            let walk = sq(rp.gyro.bias_walk_rad_per_s_per_sqrt_s) * dt.max(0.0);
            for i in IDX_BIAS..STATE_DIM {
                self.cov[(i, i)] += walk;
            }
            symmetrise(&mut self.cov);
            cap_angle_variances(&mut self.cov);
            self.x = pr.x;
            self.x[IDX_ROLL] = wrap_angle(self.x[IDX_ROLL]);
            self.x[IDX_YAW] = wrap_angle(self.x[IDX_YAW]);
            if input.wheels.is_some() {
                fused = fused.with(SensorKind::Odometry);
            }
            if input.gyro_rad_per_s.is_some() {
                fused = fused.with(SensorKind::Gyro);
            }
        }
        if input.wheels.is_none() && input.position_noise_m2 > 0.0 {
            // Unobserved motion along the ground: in the plane whose normal is the body's z
            // axis, Q = q·(I − n·nᵀ), so that a later landmark fix on x, y also moves z.
            let n = rotation_sc(&SinCos::of(self.angles())).column(2).into_owned();
            let q = (Matrix3::identity() - n * n.transpose()) * input.position_noise_m2;
            for (a, i) in [IDX_X, IDX_Y, IDX_Z].into_iter().enumerate() {
                for (b, j) in [IDX_X, IDX_Y, IDX_Z].into_iter().enumerate() {
                    self.cov[(i, j)] += q[(a, b)];
                }
            }
        }
        let yaw_rate = if dt > 0.0 { angle_diff(self.x[IDX_YAW], prev_yaw) / dt } else { 0.0 };

        // Accelerometer (73), gravity direction with the own acceleration removed.
        if let Some(a) = input.accel_m_per_s2
            && self.update_accel(input.t_nanos, &a, input.own_accel.map(|o| o.body_m_per_s2()))
        {
            fused = fused.with(SensorKind::Accel);
        }

        // Magnetometer (74), aged by (51) with the heading rate.
        if let Some((b, age)) = input.mag {
            let n = b.norm();
            if n > 1e-6 {
                let sc = self.sin_cos();
                let (h_x, h) = Self::direction_model_sc(&sc, &self.field_dir_world);
                let s2 = sq(rp.mag.rms_ut / n) + sq(yaw_rate * age);
                let (e, r) = (b / n - h_x, Matrix3::from_diagonal_element(s2));
                if self.gated_update(0, input.t_nanos, &e, (&h, ANGLES), &r, gate::CHI2_3DOF) {
                    fused = fused.with(SensorKind::Mag);
                }
            }
        }

        // Landmarks (75), aged by (51) with the step's velocity and heading rate.
        if let Some((fix, age)) = input.landmark {
            let v = if dt > 0.0 {
                (Vector3::new(self.x[IDX_X], self.x[IDX_Y], self.x[IDX_Z]) - prev_pos) / dt
            } else {
                Vector3::zeros()
            };
            let mut h = Mat3x9::zeros();
            h[(0, IDX_X)] = 1.0;
            h[(1, IDX_Y)] = 1.0;
            h[(2, IDX_YAW)] = 1.0;
            let e = Vector3::new(
                fix.x_m - self.x[IDX_X],
                fix.y_m - self.x[IDX_Y],
                angle_diff(fix.yaw_rad, self.x[IDX_YAW]),
            );
            let r = Matrix3::from_diagonal(&Vector3::new(
                fix.mse_x_m2 + sq(v.x * age),
                fix.mse_y_m2 + sq(v.y * age),
                fix.mse_yaw_rad2 + sq(yaw_rate * age),
            ));
            if self.gated_update(1, input.t_nanos, &e, (&h, [IDX_X, IDX_Y, IDX_YAW]), &r, gate::CHI2_3DOF) {
                fused = fused.with(SensorKind::Landmarks);
            }
        }
        fused
    }

    fn robot(&self) -> &RobotParams {
        &self.p.robot
    }

    /// The magnetometer's and the accelerometer's directions (2 degrees of freedom each) and a
    /// landmark fix (3) against `S = H·P·Hᵀ + R`.
    fn innovations(&self) -> Innovations {
        self.innovations
    }

    /// The gates forget since when they refused samples.
    fn restart_clock(&mut self) {
        self.gates = [Gate::default(); 3];
    }

    fn set_pose(&mut self, pose: PoseMse) {
        Ekf::set_pose(self, pose);
    }

    fn pose(&self) -> PoseMse {
        let d = self.cov.diagonal();
        PoseMse {
            position_m: Vector3::new(self.x[IDX_X], self.x[IDX_Y], self.x[IDX_Z]),
            attitude: self.angles(),
            mse_position_m2: Vector3::new(d[IDX_X], d[IDX_Y], d[IDX_Z]),
            mse_attitude_rad2: Euler::new(d[IDX_ROLL], d[IDX_PITCH], d[IDX_YAW]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::{Measurement, Stream, StreamParams, WheelStep};
    use crate::mse_fusion::{MseFusion, MseFusionParams};
    use crate::testutil::{B, G, SlopeCircle, robot, run_exact, stream_params};
    use proptest::prelude::*;

    fn params() -> EkfParams {
        EkfParams { robot: robot(), ..EkfParams::default() }
    }

    fn pose0(mse: f64) -> PoseMse {
        PoseMse {
            position_m: Vector3::zeros(),
            attitude: Euler::default(),
            mse_position_m2: Vector3::repeat(mse),
            mse_attitude_rad2: Euler::new(mse, mse, mse),
        }
    }

    /// Driven as a filter, `propagate` and then one `correct` per fresh measurement
    /// (accelerometer, magnetometer, landmark) leave the EKF in the same state, covariance and
    /// all, bit for bit, as the one step that carries them all; and they report the same
    /// sensors, a gated measurement included.
    #[test]
    fn propagate_then_correct_is_the_step() {
        use crate::estimator::{Correction, Propagation};
        use crate::landmark::LandmarkFix;
        let mut a = Ekf::new(params(), pose0(1e-3)).unwrap();
        let mut b = a;
        let (mut mags, mut fixes) = (0, 0);
        for k in 1..=2_000_i64 {
            let t = k * 5_000_000;
            let x = 0.0005 * k as f64;
            let wheels = Some(WheelStep::new(0.0005, 0.0005));
            let gyro = Some(Vector3::new(0.002, -0.001, 0.0005 * ((k % 7) as f64 - 3.0)));
            let accel = Vector3::new(0.05 * (k % 3) as f64, -0.02, -G);
            // The default field (49 µT, 65° down) seen level, heading north, with some noise;
            // every 250th sample points elsewhere and is gated.
            let mag = if k % 250 == 0 {
                Vector3::new(-30.0, 30.0, 10.0)
            } else {
                Vector3::new(20.7 + 0.3 * (k % 5) as f64, 0.2, 44.4)
            };
            let fix = (k % 100 == 0).then(|| LandmarkFix {
                x_m: x + 0.003,
                y_m: -0.002,
                yaw_rad: 0.01,
                mse_x_m2: 1e-4,
                mse_y_m2: 1e-4,
                mse_yaw_rad2: 1e-3,
            });
            let full = StepInput {
                t_nanos: t,
                dt_secs: 0.005,
                wheels,
                gyro_rad_per_s: gyro,
                accel_m_per_s2: Some(accel),
                own_accel: None,
                mag: Some((mag, 0.0)),
                landmark: fix.map(|f| (f, 0.0)),
                position_noise_m2: 0.0,
                odometry_in_set: true,
            };
            let fa = a.step(&full);
            let p = Propagation {
                t_nanos: t,
                dt_secs: 0.005,
                wheels,
                gyro_rad_per_s: gyro,
                position_noise_m2: 0.0,
                odometry_in_set: true,
            };
            let mut fb = b.propagate(&p);
            fb = fb.union(b.correct(
                t,
                &Correction::Accel { specific_force_m_per_s2: accel, own_accel: None },
                true,
            ));
            fb = fb.union(b.correct(t, &Correction::Mag(mag), true));
            if let Some(f) = fix {
                fb = fb.union(b.correct(t, &Correction::Landmark(f), true));
            }
            assert_eq!(fa, fb, "step {k}");
            assert_eq!(a.state(), b.state(), "step {k}");
            assert_eq!(a.pose_covariance(), b.pose_covariance(), "step {k}");
            mags += usize::from(fa.contains(SensorKind::Mag));
            fixes += usize::from(fa.contains(SensorKind::Landmarks));
        }
        // Most samples were fused, the odd ones gated: both paths were exercised.
        assert!((1_900..2_000).contains(&mags) && fixes == 20, "{mags} {fixes}");
    }

    /// Turning in place on odometry alone (2.6 rad/s in 50 ms steps, an hour), the unobserved
    /// roll and pitch variances grow by `1 + (ω·Δt)²` a step through the first-order transition;
    /// they stop at π² and the covariance stays finite and positive semi-definite. Without the
    /// cap they overflowed (f64 after 2 145 s here; `reproduce --duration 2000 --trajectories 2`
    /// refused the EKF's steps from 1 336 s on).
    #[test]
    fn unobserved_angle_variances_stop_at_their_cap() {
        let sp = StreamParams { sensors: SensorSet::ALL, ..StreamParams::default() };
        let mut s = Stream::new(Ekf::new(params(), pose0(1e-4)).unwrap(), sp);
        let v = 0.5 * 2.6 * B; // wheel speed (m/s) for a yaw rate of 2.6 rad/s
        for k in 0..=72_000_i64 {
            let d = v * k as f64 * 0.05;
            s.push(k * 50_000_000, &Measurement::Odometry { left_m: d, right_m: -d }, |_| ()).unwrap();
        }
        let p = s.estimator().pose();
        assert!(p.is_finite(), "{p:?}");
        for m in [p.mse_attitude_rad2.roll_rad, p.mse_attitude_rad2.pitch_rad] {
            assert!(m > 1.0 && m <= MAX_ANGLE_VARIANCE_RAD2 * (1.0 + 1e-12), "{m}");
        }
        let eig = s.estimator().pose_covariance().symmetric_eigenvalues();
        assert!(eig.iter().all(|&e| e >= -1e-9 * eig.max()), "{eig}");
    }

    fn state() -> impl Strategy<Value = StateVector> {
        (
            (-1.0..1.0f64, -1.0..1.0f64, -0.5..0.5f64, -1.0..1.0f64, -1.2..1.2f64, -3.0..3.0f64),
            (-0.05..0.05f64, -0.05..0.05f64, -0.05..0.05f64, -0.05..0.05f64),
        )
            .prop_map(|((a, b, c, d, e, f), (g, h, i, j))| StateVector::from([a, b, c, d, e, f, g, h, i, j]))
    }

    proptest! {
        /// The structured covariance propagation equals the dense `F·P·Fᵀ + G·U·Gᵀ`.
        #[test]
        fn structured_propagation_equals_the_dense_product(
            x in state(), l in -0.002..0.002f64, r in -0.002..0.002f64,
            wx in -1.0..1.0f64, wz in -3.0..3.0f64, seed in 0u64..1000, from_wheels in any::<bool>(),
        ) {
            let ekf = Ekf::new(params(), pose0(1e-4)).unwrap();
            let w = Vector3::new(wx, 0.2, wz);
            let (_, f, g) = ekf.predict_model(&x, (l, r), &w, 0.005, from_wheels);
            let sc = SinCos::of(Euler::new(x[IDX_ROLL], x[IDX_PITCH], x[IDX_YAW]));
            let pr = ekf.predict_blocks(&x, &sc, &Motion { ds: (l, r), w, dt: 0.005, dyaw_from_wheels: from_wheels });
            // A random symmetric positive definite P.
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
            let normal = rand_distr::Normal::new(0.0, 1.0).unwrap();
            let b = StateCovariance::from_fn(|_, _| rand_distr::Distribution::sample(&normal, &mut rng));
            let p = b * b.transpose() + StateCovariance::identity() * 1e-3;
            let u = [1e-8, 2e-8, 1e-4, 2e-4, 3e-4];
            let dense = f * p * f.transpose()
                + g * SMatrix::<f64, 5, 5>::from_diagonal(&nalgebra::Vector5::from(u)) * g.transpose();
            let mut fast = p;
            propagate_covariance(&mut fast, &pr.a, &pr.g, &u, from_wheels);
            symmetrise(&mut fast);
            prop_assert!((fast - dense).norm() <= 1e-12 * dense.norm(), "{}", (fast - dense).norm());
        }

        /// F and G of (76) against central differences of the prediction (72).
        #[test]
        fn prediction_jacobians_match_finite_differences(
            x in state(), l in -0.002..0.002f64, r in -0.002..0.002f64,
            wx in -1.0..1.0f64, wy in -1.0..1.0f64, wz in -3.0..3.0f64, from_wheels in any::<bool>(),
        ) {
            let ekf = Ekf::new(params(), pose0(1e-4)).unwrap();
            let dt = 0.005;
            let w_of = |l: f64, r: f64, w: Vector3<f64>| if from_wheels { Vector3::new(0.0, 0.0, (l - r) / (B * dt)) } else { w };
            let w = Vector3::new(wx, wy, wz);
            let (_, f, g) = ekf.predict_model(&x, (l, r), &w_of(l, r, w), dt, from_wheels);
            let h = 1e-6;
            for k in 0..STATE_DIM {
                let mut xp = x; xp[k] += h;
                let mut xm = x; xm[k] -= h;
                let d = (ekf.predict_model(&xp, (l, r), &w_of(l, r, w), dt, from_wheels).0
                    - ekf.predict_model(&xm, (l, r), &w_of(l, r, w), dt, from_wheels).0) / (2.0 * h);
                for i in 0..STATE_DIM { prop_assert!((d[i] - f[(i, k)]).abs() < 1e-6, "F[{},{}]: {} vs {}", i, k, d[i], f[(i, k)]); }
            }
            for k in 0..5 {
                let mut u = [l, r, wx, wy, wz];
                let mut um = u;
                u[k] += h; um[k] -= h;
                let eval = |u: [f64; 5]| {
                    let w = Vector3::new(u[2], u[3], u[4]);
                    ekf.predict_model(&x, (u[0], u[1]), &w_of(u[0], u[1], w), dt, from_wheels).0
                };
                let d = (eval(u) - eval(um)) / (2.0 * h);
                for i in 0..STATE_DIM { prop_assert!((d[i] - g[(i, k)]).abs() < 1e-5, "G[{},{}]: {} vs {}", i, k, d[i], g[(i, k)]); }
            }
        }

        /// H of (73)–(74) against central differences.
        #[test]
        fn direction_jacobian_matches_finite_differences(x in state(), vx in -1.0..1.0f64, vz in -1.0..1.0f64) {
            let v = Vector3::new(vx, 0.3, vz);
            let (_, hm) = Ekf::direction_model(&x, &v);
            let h = 1e-6;
            for k in 0..STATE_DIM {
                let mut xp = x; xp[k] += h;
                let mut xm = x; xm[k] -= h;
                let d = (Ekf::direction_model(&xp, &v).0 - Ekf::direction_model(&xm, &v).0) / (2.0 * h);
                for i in 0..3 { prop_assert!((d[i] - hm[(i, k)]).abs() < 1e-7); }
            }
            // The gravity direction's own model gives the general model's entries (`==`: a zero's
            // sign aside).
            prop_assert_eq!(Ekf::gravity_model(&x), Ekf::direction_model(&x, &Vector3::z()));
        }

        /// The rank-N update of [`Ekf::update_with`] against the textbook one, `K = P·Hᵀ·S⁻¹`,
        /// `x + K·e`, `P − K·H·P`, with dense products, for the column sets the filter uses.
        #[test]
        fn the_update_equals_the_dense_kalman_update(
            seed in 0u64..1000, which in 0usize..3,
            hs in proptest::array::uniform9(-1.0..1.0f64), es in proptest::array::uniform3(-0.1..0.1f64),
            rs in proptest::array::uniform3(1e-4..1e-1f64),
        ) {
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
            let normal = rand_distr::Normal::new(0.0, 1.0).unwrap();
            let b = StateCovariance::from_fn(|_, _| rand_distr::Distribution::sample(&normal, &mut rng));
            let p = b * b.transpose() * 1e-2 + StateCovariance::identity() * 1e-3;
            let x = StateVector::from_fn(|i, _| 0.01 * f64::from(u8::try_from(i).unwrap()));
            let (e, r) = (Vector3::from(es), Matrix3::from_diagonal(&Vector3::from(rs)));
            let cols: &[usize] = [&[IDX_ROLL, IDX_PITCH][..], &ANGLES[..], &[IDX_X, IDX_Y, IDX_YAW][..]][which];
            let mut h = Mat3x9::zeros();
            for (row, chunk) in hs.chunks(3).enumerate() {
                for (&c, &v) in cols.iter().zip(chunk) {
                    h[(row, c)] = v;
                }
            }
            let mut ekf = Ekf::new(params(), pose0(1e-4)).unwrap();
            (ekf.x, ekf.cov) = (x, p);
            let applied = match which {
                0 => ekf.update(&e, &h, [IDX_ROLL, IDX_PITCH], &r),
                1 => ekf.update(&e, &h, ANGLES, &r),
                _ => ekf.update(&e, &h, [IDX_X, IDX_Y, IDX_YAW], &r),
            };
            prop_assert!(applied);
            let k = p * h.transpose() * (h * p * h.transpose() + r).try_inverse().unwrap();
            let (x_dense, p_dense) = (x + k * e, p - k * h * p);
            prop_assert!((ekf.x - x_dense).norm() <= 1e-12 * x_dense.norm(), "{}", (ekf.x - x_dense).norm());
            prop_assert!((ekf.cov - p_dense).norm() <= 1e-12 * p_dense.norm(), "{}", (ekf.cov - p_dense).norm());
            prop_assert_eq!(ekf.cov, ekf.cov.transpose());
        }

        /// P stays symmetric positive semi-definite over random steps and updates.
        #[test]
        fn covariance_stays_symmetric_psd(
            steps in proptest::collection::vec(
                (-0.003..0.003f64, -0.003..0.003f64, -2.0..2.0f64, -9.0..9.0f64, 0u8..8), 1..60),
        ) {
            let mut ekf = Ekf::new(params(), pose0(1e-2)).unwrap();
            for (k, (l, r, w, a, which)) in steps.into_iter().enumerate() {
                let input = StepInput {
                    t_nanos: i64::try_from(k).unwrap() * 5_000_000,
                    dt_secs: 0.005,
                    wheels: (which & 1 == 0).then_some(WheelStep::new(l, r)),
                    gyro_rad_per_s: (which & 2 == 0).then_some(Vector3::new(0.1 * w, -0.2 * w, w)),
                    accel_m_per_s2: (which & 4 == 0).then_some(Vector3::new(a * 0.1, 0.3, -G + 0.1 * a)),
                    mag: (which == 7).then_some((Vector3::new(20.0, 3.0 * w, 44.0), 0.01)),
                    landmark: (which == 5).then_some((crate::landmark::LandmarkFix {
                        x_m: l * 100.0, y_m: r * 100.0, yaw_rad: w, mse_x_m2: 1e-4, mse_y_m2: 1e-4, mse_yaw_rad2: 1e-2,
                    }, 0.0)),
                    own_accel: None,
                    position_noise_m2: 0.0,
                    odometry_in_set: false,
                };
                ekf.step(&input);
                let p = ekf.covariance();
                prop_assert!((p - p.transpose()).norm() <= 1e-15 * p.norm());
                let eig = p.symmetric_eigen().eigenvalues;
                prop_assert!(eig.min() >= -1e-12 * p.trace().max(1e-300), "eigenvalues {:?}", eig);
            }
        }
    }

    #[test]
    fn level_robot_at_rest_has_zero_accelerometer_innovation() {
        let a = Vector3::new(0.0, 0.0, -G);
        let y = -a / a.norm();
        let (h, _) = Ekf::direction_model(&StateVector::zeros(), &Vector3::z());
        assert!((y - h).norm() < 1e-15, "{y} vs {h}");
        // And through a whole step: the state does not move.
        let mut ekf = Ekf::new(params(), pose0(1e-2)).unwrap();
        ekf.step(&StepInput { accel_m_per_s2: Some(a), ..StepInput::default() });
        assert!(ekf.state().norm() < 1e-15);
    }

    /// A robot at rest with every sensor, `gyro_bias_z` (rad/s) added to its gyro's z: the
    /// final pose and the estimated gyro bias.
    fn at_rest(p: EkfParams, gyro_bias_z: f64, steps: i64) -> (PoseMse, Vector3<f64>) {
        let mut s = Stream::new(Ekf::new(p, pose0(1e-4)).unwrap(), stream_params());
        let field = crate::mag::earth_field_ned_ut(49.0, 65f64.to_radians());
        for k in 0..steps {
            let t = k * 5_000_000 + 1;
            let mut push = |m: Measurement| s.push(t, &m, |_| ()).unwrap();
            push(Measurement::Odometry { left_m: 0.0, right_m: 0.0 });
            push(Measurement::Imu {
                gyro_rad_per_s: Some(Vector3::new(0.0, 0.0, gyro_bias_z)),
                accel_m_per_s2: Some(Vector3::new(0.0, 0.0, -G)),
            });
            if k % 13 == 0 {
                push(Measurement::Mag { field_ut: field });
            }
            if k % 200 == 0 {
                push(Measurement::Landmark(crate::landmark::LandmarkFix {
                    x_m: 0.0,
                    y_m: 0.0,
                    yaw_rad: 0.0,
                    mse_x_m2: 2.5e-5,
                    mse_y_m2: 2.5e-5,
                    mse_yaw_rad2: 0.01,
                }));
            }
        }
        (s.pose(), s.estimator().gyro_bias_rad_per_s())
    }

    /// The paper's six states (no bias model): the default.
    fn paper_states() -> EkfParams {
        params()
    }

    /// With the gyro's bias and z scale estimated, a MEMS gyro's figures.
    fn gyro_states() -> EkfParams {
        let mut p = params();
        p.robot.gyro.bias_rms_rad_per_s = 0.0087;
        p.robot.gyro.bias_walk_rad_per_s_per_sqrt_s = 1e-5;
        p.robot.gyro.scale_rms = 0.01;
        p
    }

    #[test]
    fn robot_at_rest_with_all_sensors_stays_put() {
        // The paper's model, and with the gyro's bias and scale estimated: exact data leave the
        // pose and the bias at exactly zero; the heading's variance is bounded by the
        // magnetometer (wider when the bias is unknown too: σ 10 mrad, 20 mrad).
        for (p, bound) in [(paper_states(), 1e-4), (gyro_states(), 4e-4)] {
            let (p, bias) = at_rest(p, 0.0, 2000);
            assert!(
                p.position_m.norm() < 1e-12
                    && p.attitude.yaw_rad.abs() < 1e-12
                    && p.attitude.roll_rad.abs() < 1e-12
                    && bias.norm() < 1e-12,
                "{p:?} {bias}"
            );
            assert!(
                p.mse_attitude_rad2.yaw_rad < bound,
                "the magnetometer must keep the heading known: {p:?}"
            );
        }
    }

    /// A constant gyro bias of 0.3°/s on z: the 6-state filter of the paper holds the heading
    /// off by the bias times the magnetometer's time constant, beyond its reported 3σ; the bias
    /// states learn it and the heading error falls within the reported uncertainty.
    #[test]
    #[expect(clippy::float_cmp, reason = "the same numbers read from the same matrix")]
    fn the_pose_covariance_is_the_pose_block_with_the_pose_mses_on_its_diagonal() {
        let mut e = Ekf::new(params(), pose0(1e-3)).unwrap();
        let input = StepInput {
            dt_secs: 0.01,
            wheels: Some(crate::estimator::WheelStep::new(0.001, 0.0012)),
            gyro_rad_per_s: Some(Vector3::new(0.01, 0.0, 0.2)),
            ..StepInput::default()
        };
        for _ in 0..50 {
            e.step(&input);
        }
        let (c, p) = (e.pose_covariance(), e.pose());
        let m = p.mse_position_m2;
        let a = p.mse_attitude_rad2;
        assert_eq!([c[(0, 0)], c[(1, 1)], c[(2, 2)]], [m.x, m.y, m.z]);
        assert_eq!([c[(3, 3)], c[(4, 4)], c[(5, 5)]], [a.roll_rad, a.pitch_rad, a.yaw_rad]);
        // Driving turns heading error into position error: x and y are correlated with yaw.
        assert!(c[(1, 5)].abs() > 0.0 && c[(1, 5)] == c[(5, 1)], "{c}");
    }

    #[test]
    fn a_constant_gyro_bias_is_learned() {
        let b = 0.3f64.to_radians();
        let (paper, _) = at_rest(paper_states(), b, 12_000);
        let (p, bias) = at_rest(gyro_states(), b, 12_000);
        let (e_paper, e) = (paper.attitude.yaw_rad, p.attitude.yaw_rad);
        assert!(e_paper * e_paper > 9.0 * paper.mse_attitude_rad2.yaw_rad, "{paper:?}");
        assert!((bias.z - b).abs() < 0.02 * b && bias.xy().norm() < 1e-6, "bias {bias} against {b}");
        assert!(e * e <= 9.0 * p.mse_attitude_rad2.yaw_rad && e.abs() < 0.1 * e_paper.abs(), "{p:?}");
    }

    /// The z scale state against finite differences is in the Jacobian test; here its effect: a
    /// gyro that reads 3 % high on z while the robot turns back and forth, ω = 1.5·sin(2πt/8)
    /// rad/s, under a magnetometer.
    #[test]
    fn a_gyro_scale_error_is_learned() {
        let mut p = gyro_states();
        p.robot.gyro.scale_rms = 0.05;
        let mut s = Stream::new(Ekf::new(p, pose0(1e-4)).unwrap(), stream_params());
        let (amp, w0, scale) = (1.5, core::f64::consts::TAU / 8.0, 0.03);
        for k in 0..12_000i64 {
            let t = k * 5_000_000 + 1;
            let ts = t as f64 * 1e-9;
            let (rate, yaw) = (amp * (w0 * ts).sin(), amp / w0 * (1.0 - (w0 * ts).cos()));
            let field = crate::mag::earth_field_ned_ut(49.0, 65f64.to_radians());
            let (sy, cy) = yaw.sin_cos();
            let body = Vector3::new(cy * field.x + sy * field.y, -sy * field.x + cy * field.y, field.z);
            let mut push = |m: Measurement| s.push(t, &m, |_| ()).unwrap();
            push(Measurement::Imu {
                gyro_rad_per_s: Some(Vector3::new(0.0, 0.0, rate * (1.0 + scale))),
                accel_m_per_s2: Some(Vector3::new(0.0, 0.0, -G)),
            });
            if k % 13 == 0 {
                push(Measurement::Mag { field_ut: body });
            }
        }
        let est = s.estimator();
        let var = est.covariance()[(IDX_SCALE_Z, IDX_SCALE_Z)];
        assert!(
            (est.gyro_scale_error_z() - scale).abs() < 3e-3,
            "scale {} (σ {})",
            est.gyro_scale_error_z(),
            var.sqrt()
        );
    }

    #[test]
    fn exact_circle_on_a_15_degree_slope_is_followed_closely() {
        let motion = SlopeCircle { slope_rad: 15f64.to_radians(), radius_m: 0.3, speed_m_per_s: 0.1 };
        let mut s = Stream::new(Ekf::new(params(), motion.pose(0.0, 1e-6)).unwrap(), stream_params());
        let (dp, da) = run_exact(&mut s, &motion, 5_600, 200.0, 13);
        assert!(dp < 3e-3 && da < 3e-3, "position {dp} m, angle {da} rad");
    }

    /// The odometer-only estimates of both methods are the same model: they agree closely.
    #[test]
    fn odometer_only_rows_agree_with_the_fusion_method() {
        let sensors = SensorSet::cumulative(1);
        let sp = StreamParams { sensors, ..stream_params() };
        let mut ekf = Stream::new(Ekf::new(params(), pose0(0.0)).unwrap(), sp);
        let mut mse = Stream::new(
            MseFusion::new(MseFusionParams { robot: robot(), ..MseFusionParams::default() }, pose0(0.0))
                .unwrap(),
            sp,
        );
        let (mut l, mut r) = (0.0, 0.0);
        for k in 0..20_000i64 {
            let t = f64::from(i32::try_from(k).unwrap()) * 0.005;
            l += 0.0005 * (1.0 + (0.7 * t).sin());
            r += 0.0005 * (1.0 + (0.3 * t).cos());
            let m = Measurement::Odometry { left_m: l, right_m: r };
            ekf.push(k * 5_000_000, &m, |_| ()).unwrap();
            mse.push(k * 5_000_000, &m, |_| ()).unwrap();
        }
        let (a, b) = (ekf.pose(), mse.pose());
        assert!((a.position_m - b.position_m).norm() < 1e-5, "{a:?}\n{b:?}");
        assert!(angle_diff(a.attitude.yaw_rad, b.attitude.yaw_rad).abs() < 1e-9);
        assert!(a.position_m.norm() > 1.0);
    }
}
