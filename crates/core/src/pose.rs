//! The pose as a spatial matrix and its element-wise MSE, Eqs. (1)–(11).
//!
//! `T = world_from_body = [R p; 0 1]` with `R = Rz(γ)·Ry(β)·Rx(α)` (Eq. (1)). The MSE of a pose
//! is a 4×4 matrix holding the MSE of each element of `T`; it propagates through products by
//! the rule of Eq. (8) ([`mse_of_product`]).
//!
//! ## Near |β| = 90°
//! Eqs. (5)–(7) and (9)–(11) are singular when the pitch reaches ±90° (roll and heading are
//! then not separable). The code never returns NaN there:
//! - Eq. (6) clamps its argument to `[−1, 1]`, so β saturates at ±π/2;
//! - Eqs. (5) and (7) use `atan2`, which is 0 for `atan2(0, 0)`;
//! - the denominators of (9)–(11), `cos²β` in effect, are floored at [`COS2_PITCH_FLOOR`]
//!   (as if |β| ≤ 89.99°), so the MSEs of roll, pitch and heading stay finite but become very large,
//!   which tells a fusion step that these angles carry no information.

use crate::Real;
use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};

use crate::math::{asin_clamped, atan2, atan2_near, sin_cos, sqrt};

/// A 4×4 matrix of `Real`: a spatial matrix `T` (its element-wise MSE is an [`ElementMse`], its
/// element-wise square a [`Squared`]).
pub type Mat4 = Matrix4<Real>;

/// The element-wise MSE of a spatial matrix: entry (i, j) is the MSE of `T`'s entry (i, j),
/// dimensionless in the rotation, m² in the position column (Eq. (8)). Not a transform: a type
/// of its own, so that it cannot stand where a `T` (or a `T∘2`) is meant. `.0` is the matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElementMse(pub Mat4);

/// The element-wise square `T∘2` of a spatial matrix, the weight of an MSE in a product
/// (Eq. (8)). `.0` is the matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Squared(pub Mat4);

impl ElementMse {
    /// All zero: an exactly known `T`.
    pub fn zeros() -> Self {
        Self(Mat4::zeros())
    }
}

impl Squared {
    /// `t∘2`.
    pub fn of(t: &Mat4) -> Self {
        Self(t.component_mul(t))
    }
}

impl core::ops::Index<(usize, usize)> for ElementMse {
    type Output = Real;
    fn index(&self, ij: (usize, usize)) -> &Real {
        &self.0[ij]
    }
}

impl core::ops::Index<(usize, usize)> for Squared {
    type Output = Real;
    fn index(&self, ij: (usize, usize)) -> &Real {
        &self.0[ij]
    }
}

impl core::fmt::Display for ElementMse {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::Display::fmt(&self.0, f)
    }
}

/// Floor of `cos²β` in the denominators of Eqs. (9)–(11): `cos²(89.99°) ≈ 3.0e-8`.
pub const COS2_PITCH_FLOOR: Real = 3.0e-8;

/// Z-Y-X Euler angles of `world_from_body` (rad): roll α about body x, pitch β about y,
/// heading (yaw) γ about z; positive yaw turns the nose right (NED/FRD).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Euler {
    /// Roll α (rad), positive right side down.
    pub roll_rad: Real,
    /// Pitch β (rad), positive nose up.
    pub pitch_rad: Real,
    /// Heading γ (rad), positive nose right, 0 = north (x of the world).
    pub yaw_rad: Real,
}

impl Euler {
    /// Angles from roll, pitch and yaw in radians.
    pub const fn new(roll_rad: Real, pitch_rad: Real, yaw_rad: Real) -> Self {
        Self { roll_rad, pitch_rad, yaw_rad }
    }
}

/// The rotation `R = Rz(γ)·Ry(β)·Rx(α)` of Eq. (1) (`world_from_body`).
pub fn rotation_from_euler(e: Euler) -> Matrix3<Real> {
    rotation_sc(&SinCos::of(e))
}

/// The unit quaternion of `R = Rz(γ)·Ry(β)·Rx(α)` (`world_from_body`), `q = q_z(γ)·q_y(β)·q_x(α)`
/// from the half angles, with `w ≥ 0`: the rotation ↔ quaternion conversion of the project (TUM
/// files, the orientation error of `eval`), in one place.
pub fn quaternion_from_euler(e: Euler) -> UnitQuaternion<Real> {
    let (sr, cr) = sin_cos(0.5 * e.roll_rad);
    let (sp, cp) = sin_cos(0.5 * e.pitch_rad);
    let (sy, cy) = sin_cos(0.5 * e.yaw_rad);
    let q = Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    );
    let q = if q.w < 0.0 { -q } else { q };
    UnitQuaternion::new_unchecked(q)
}

/// The Z-Y-X Euler angles of a unit quaternion (`world_from_body`), by Eqs. (5)–(7) on its
/// rotation matrix (so the same clamping near |β| = 90°).
pub fn euler_from_quaternion(q: &UnitQuaternion<Real>) -> Euler {
    let r = q.to_rotation_matrix().into_inner();
    euler_of(&spatial_from_rotation(&r, Vector3::zeros()))
}

/// Sines and cosines of roll, pitch and yaw, computed once for Eq. (1) and its partials.
#[derive(Clone, Copy, Debug)]
pub struct SinCos {
    /// `(sin α, cos α)`.
    pub roll: (Real, Real),
    /// `(sin β, cos β)`.
    pub pitch: (Real, Real),
    /// `(sin γ, cos γ)`.
    pub yaw: (Real, Real),
}

impl SinCos {
    /// Of the angles `e`.
    pub fn of(e: Euler) -> Self {
        Self { roll: sin_cos(e.roll_rad), pitch: sin_cos(e.pitch_rad), yaw: sin_cos(e.yaw_rad) }
    }
}

/// [`rotation_from_euler`] from precomputed sines and cosines.
#[rustfmt::skip]
pub fn rotation_sc(sc: &SinCos) -> Matrix3<Real> {
    let ((sa, ca), (sb, cb), (sg, cg)) = (sc.roll, sc.pitch, sc.yaw);
    Matrix3::new(
        cb * cg, sa * sb * cg - ca * sg, ca * sb * cg + sa * sg,
        cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - sa * cg,
        -sb,     sa * cb,                ca * cb,
    )
}

/// The spatial matrix of Eq. (1) from Euler angles and the position `p` (m) (world NED).
pub fn spatial_from_euler(e: Euler, position_m: Vector3<Real>) -> Mat4 {
    spatial_from_rotation(&rotation_from_euler(e), position_m)
}

/// `[R p; 0 1]`.
pub fn spatial_from_rotation(r: &Matrix3<Real>, position_m: Vector3<Real>) -> Mat4 {
    let mut t = Mat4::identity();
    t.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    t.fixed_view_mut::<3, 1>(0, 3).copy_from(&position_m);
    t
}

/// Position `[T14, T24, T34]` (m), Eqs. (2)–(4).
pub fn position_of(t: &Mat4) -> Vector3<Real> {
    Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)])
}

/// Euler angles of a spatial matrix, Eqs. (5)–(7). Never NaN for finite input: see the module
/// docs for the behaviour near |β| = 90°.
pub fn euler_of(t: &Mat4) -> Euler {
    euler_of_entries(&RotationEntries::of(t))
}

/// [`euler_of`] from the entries it reads.
pub fn euler_of_entries(t: &RotationEntries) -> Euler {
    let [t11, t21, t31, t32, t33] = t.0;
    Euler {
        roll_rad: atan2(t32, t33),     // Eq. (5)
        pitch_rad: asin_clamped(-t31), // Eq. (6)
        yaw_rad: atan2(t21, t11),      // Eq. (7)
    }
}

/// [`euler_of`] for a `t` whose angles are near `near`, with the sines and cosines `sc` of
/// `near`: each angle as `near`'s plus a small difference ([`crate::math::atan2_near`]), which
/// is a fraction of the cost where the angles moved little, as they do in one step; the pitch
/// as `atan2(−T31, √(T11² + T21²))`, equal to Eq. (6) for an orthonormal rotation. Agrees with
/// [`euler_of`] to a few ulp.
pub fn euler_of_near(t: &RotationEntries, near: Euler, sc: &SinCos) -> Euler {
    let [t11, t21, t31, t32, t33] = t.0;
    Euler {
        roll_rad: atan2_near(t32, t33, near.roll_rad, sc.roll), // Eq. (5)
        pitch_rad: atan2_near(-t31, sqrt(t11 * t11 + t21 * t21), near.pitch_rad, sc.pitch), // Eq. (6)
        yaw_rad: atan2_near(t21, t11, near.yaw_rad, sc.yaw),    // Eq. (7)
    }
}

/// Composition of spatial matrices: `a_from_c = a_from_b · b_from_c`.
pub fn compose(a_from_b: &Mat4, b_from_c: &Mat4) -> Mat4 {
    a_from_b * b_from_c
}

/// Inverse of a rigid transform, `[Rᵀ −Rᵀp; 0 1]` (exact when R is orthonormal).
pub fn inverse_rigid(t: &Mat4) -> Mat4 {
    let rt = t.fixed_view::<3, 3>(0, 0).transpose();
    let p = t.fixed_view::<3, 1>(0, 3).into_owned();
    spatial_from_rotation(&rt, -(rt * p))
}

/// The MSE of a product of independent matrices, the rule of Eq. (8) used by (24) and (34):
/// `MSE(AB) = MSE(A)·B∘2 + A∘2·MSE(B)`.
pub fn mse_of_product(a: &Mat4, mse_a: &ElementMse, b: &Mat4, mse_b: &ElementMse) -> ElementMse {
    ElementMse(mse_a.0 * Squared::of(b).0 + Squared::of(a).0 * mse_b.0)
}

/// `(a²·m_b + b²·m_a)/(a² + b²)²`, the common form of Eqs. (9) and (11) for `atan2(b, a)`,
/// written as `(u·m_b + w·m_a)/d` with `d = a² + b²`, `u = a²/d`, `w = b²/d`, and `d` floored at
/// [`COS2_PITCH_FLOOR`]; identical to the equation above the floor, large and finite below it.
#[inline]
fn atan2_mse(a: Real, b: Real, mse_a: Real, mse_b: Real) -> Real {
    let d = a * a + b * b;
    let (u, w) = if d > 0.0 { (a * a / d, b * b / d) } else { (0.5, 0.5) };
    (u * mse_b + w * mse_a) / if d > COS2_PITCH_FLOOR { d } else { COS2_PITCH_FLOOR }
}

/// The MSE of the Euler angles of `t` from the element-wise MSE of `t`, Eqs. (9)–(11), in rad².
/// Finite for finite input, also near |β| = 90° (module docs).
pub fn euler_mse_of(t: &Mat4, mse: &ElementMse) -> Euler {
    euler_mse_from_entries(&RotationEntries::of(t), &AngleEntries::of(mse))
}

/// The five entries of a spatial matrix that Eqs. (5)–(7) and (9)–(11) read: `[T11, T21, T31,
/// T32, T33]`, the rotation's first column and the last two of its third row. A propagation
/// whose pose is read for its angles only needs to form these
/// ([`crate::gyro::exact_entries`], [`crate::odometry::apply_entries`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RotationEntries(pub [Real; 5]);

impl RotationEntries {
    /// The entries of `t`.
    pub fn of(t: &Mat4) -> Self {
        Self(AngleEntries::IDX.map(|(i, j)| t[(i, j)]))
    }
}

/// The five entries of an MSE matrix that Eqs. (9)–(11) read: `[M11, M21, M31, M32, M33]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AngleEntries(pub [Real; 5]);

impl AngleEntries {
    const IDX: [(usize, usize); 5] = [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2)];

    /// The entries of `m`.
    pub fn of(m: &ElementMse) -> Self {
        Self(Self::IDX.map(|(i, j)| m[(i, j)]))
    }

    /// The entries of the product `a·b`, without forming the whole product.
    fn of_product(a: &Mat4, b: &Mat4) -> Self {
        let e = |i: usize, j: usize| {
            a[(i, 0)] * b[(0, j)] + a[(i, 1)] * b[(1, j)] + a[(i, 2)] * b[(2, j)] + a[(i, 3)] * b[(3, j)]
        };
        Self([e(0, 0), e(1, 0), e(2, 0), e(2, 1), e(2, 2)])
    }

    /// The entries of the step's term `A∘2·MSE(B)` of Eq. (8): what a step `B` of MSE `mse_b`
    /// adds to a pose `A`.
    pub fn of_step_term(a2: &Squared, mse_b: &ElementMse) -> Self {
        Self::of_product(&a2.0, &mse_b.0)
    }

    /// The entries of the carried term `MSE(A)·B∘2` of Eq. (8): the pose's own MSE turned by the
    /// step `B`.
    pub fn of_carried_term(mse_a: &ElementMse, b2: &Squared) -> Self {
        Self::of_product(&mse_a.0, &b2.0)
    }

    /// The entries of `MSE(A·B)` by Eq. (8), `MSE(A)·B∘2 + A∘2·MSE(B)`, given `A∘2` and `B∘2`;
    /// the arguments in the order of [`mse_of_product`]: `A∘2, MSE(A), B∘2, MSE(B)`.
    pub fn of_mse_product(a2: &Squared, mse_a: &ElementMse, b2: &Squared, mse_b: &ElementMse) -> Self {
        let (p, q) = (Self::of_carried_term(mse_a, b2), Self::of_step_term(a2, mse_b));
        Self(core::array::from_fn(|k| p.0[k] + q.0[k]))
    }
}

/// Eqs. (9)–(11) from the five entries of `MSE(T)` that they use.
pub fn euler_mse_from_entries(t: &RotationEntries, m: &AngleEntries) -> Euler {
    let [t11, t21, t31, t32, t33] = t.0;
    let [m11, m21, m31, m32, m33] = m.0;
    let c2 = (1.0 - t31 * t31).max(COS2_PITCH_FLOOR);
    Euler {
        roll_rad: atan2_mse(t33, t32, m33, m32), // Eq. (9)
        pitch_rad: m31 / c2,                     // Eq. (10)
        yaw_rad: atan2_mse(t11, t21, m11, m21),  // Eq. (11)
    }
}

/// Eq. (11) alone: the yaw MSE of [`euler_mse_from_entries`], for a propagation of which only
/// the heading is weighed.
pub fn yaw_mse_from_entries(t: &RotationEntries, m: &AngleEntries) -> Real {
    atan2_mse(t.0[0], t.0[1], m.0[0], m.0[1])
}

/// Partial derivatives of the nine entries of `R(α, β, γ)` (Eq. (1)) with respect to α, β and
/// γ, row-major: `out[i][j] = [∂R_ij/∂α, ∂R_ij/∂β, ∂R_ij/∂γ]`.
pub fn rotation_partials(e: Euler) -> [[[Real; 3]; 3]; 3] {
    rotation_partials_sc(&SinCos::of(e))
}

/// [`rotation_partials`] from precomputed sines and cosines.
#[rustfmt::skip]
pub fn rotation_partials_sc(sc: &SinCos) -> [[[Real; 3]; 3]; 3] {
    let ((sa, ca), (sb, cb), (sg, cg)) = (sc.roll, sc.pitch, sc.yaw);
    [
        [
            [0.0,                      -sb * cg,      -cb * sg],
            [ca * sb * cg + sa * sg,   sa * cb * cg,  -sa * sb * sg - ca * cg],
            [-sa * sb * cg + ca * sg,  ca * cb * cg,  -ca * sb * sg + sa * cg],
        ],
        [
            [0.0,                      -sb * sg,      cb * cg],
            [ca * sb * sg - sa * cg,   sa * cb * sg,  sa * sb * cg - ca * sg],
            [-sa * sb * sg - ca * cg,  ca * cb * sg,  ca * sb * cg + sa * sg],
        ],
        [
            [0.0,       -cb,       0.0],
            [ca * cb,   -sa * sb,  0.0],
            [-sa * cb,  -ca * sb,  0.0],
        ],
    ]
}

/// The element-wise MSE of the spatial matrix of Eq. (1), rebuilt from the MSEs of the Euler
/// angles (rad²) and of the position (m²) by Eq. (8) (angles and position independent).
/// This is how the fusion method rebuilds `MSE(T)` after its step 6.
pub fn mse_from_euler(e: Euler, mse_angles_rad2: Euler, mse_position_m2: Vector3<Real>) -> ElementMse {
    mse_from_euler_sc(&SinCos::of(e), mse_angles_rad2, mse_position_m2)
}

/// [`mse_from_euler`] from precomputed sines and cosines.
pub fn mse_from_euler_sc(sc: &SinCos, mse_angles_rad2: Euler, mse_position_m2: Vector3<Real>) -> ElementMse {
    let d = rotation_partials_sc(sc);
    let m = [mse_angles_rad2.roll_rad, mse_angles_rad2.pitch_rad, mse_angles_rad2.yaw_rad];
    let mut out = Mat4::zeros();
    for (i, row) in d.iter().enumerate() {
        for (j, g) in row.iter().enumerate() {
            out[(i, j)] = g[0] * g[0] * m[0] + g[1] * g[1] * m[1] + g[2] * g[2] * m[2];
        }
        out[(i, 3)] = mse_position_m2[i];
    }
    ElementMse(out)
}

/// The first two columns of [`mse_from_euler_sc`]'s rotation part and its position column (the
/// third rotation column zero), given `R` of Eq. (1) from the same `sc`: the partials of
/// those six entries are entries of `R` or short products (`∂R₁₂/∂α = R₁₃`, `∂R₁₂/∂γ = −R₂₂`,
/// …), for a caller that reads no more of `MSE(T)`. Equal to those entries of
/// [`mse_from_euler_sc`] to rounding.
#[rustfmt::skip]
pub fn mse_from_euler_sc_xy(
    r: &Matrix3<Real>,
    sc: &SinCos,
    mse_angles_rad2: Euler,
    mse_position_m2: Vector3<Real>,
) -> ElementMse {
    let ((sa, _), (sb, cb), (sg, cg)) = (sc.roll, sc.pitch, sc.yaw);
    let (ma, mb, mg) = (mse_angles_rad2.roll_rad, mse_angles_rad2.pitch_rad, mse_angles_rad2.yaw_rad);
    let sq = |x: Real| x * x;
    let (sbcg, sbsg, sacb) = (sb * cg, sb * sg, sa * cb);
    let mp = mse_position_m2;
    ElementMse(Mat4::new(
        sq(sbcg) * mb + sq(r[(1, 0)]) * mg, sq(r[(0, 2)]) * ma + sq(sacb * cg) * mb + sq(r[(1, 1)]) * mg, 0.0, mp.x,
        sq(sbsg) * mb + sq(r[(0, 0)]) * mg, sq(r[(1, 2)]) * ma + sq(sacb * sg) * mb + sq(r[(0, 1)]) * mg, 0.0, mp.y,
        sq(cb) * mb,                        sq(r[(2, 2)]) * ma + sq(sa * sb) * mb,                          0.0, mp.z,
        0.0,                                0.0,                                                             0.0, 0.0,
    ))
}

/// A pose `T = world_from_body` with the MSEs of its six parameters, the form in which the
/// estimators report their state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseMse {
    /// Position of the body origin in the world (NED) (m).
    pub position_m: Vector3<Real>,
    /// Attitude, Z-Y-X Euler angles (rad).
    pub attitude: Euler,
    /// MSE of the position components (m²).
    pub mse_position_m2: Vector3<Real>,
    /// MSE of the Euler angles (rad²).
    pub mse_attitude_rad2: Euler,
}

impl PoseMse {
    /// Whether every value and every MSE is finite.
    pub fn is_finite(&self) -> bool {
        let (p, q, a, m) = (self.position_m, self.mse_position_m2, self.attitude, self.mse_attitude_rad2);
        // A sum is finite only if every term is, unless finite terms overflow: then the terms
        // are checked one by one (rare; no false verdict either way).
        let sum = p.x + p.y + p.z + q.x + q.y + q.z;
        let angles = a.roll_rad + a.pitch_rad + a.yaw_rad + m.roll_rad + m.pitch_rad + m.yaw_rad;
        if (sum + angles).is_finite() {
            return true;
        }
        [p.x, p.y, p.z, q.x, q.y, q.z, a.roll_rad, a.pitch_rad, a.yaw_rad, m.roll_rad, m.pitch_rad, m.yaw_rad]
            .iter()
            .all(|v| v.is_finite())
    }

    /// The spatial matrix of Eq. (1).
    pub fn world_from_body(&self) -> Mat4 {
        spatial_from_euler(self.attitude, self.position_m)
    }
    /// The element-wise MSE of [`Self::world_from_body`], rebuilt by Eq. (8).
    pub fn mse_matrix(&self) -> ElementMse {
        mse_from_euler(self.attitude, self.mse_attitude_rad2, self.mse_position_m2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const DEG: f64 = core::f64::consts::PI / 180.0;

    proptest! {
        #[test]
        fn the_first_two_columns_of_the_mse_are_those_of_the_whole(
            e in angles(), m in (0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64), p in (0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64),
        ) {
            let (ma, mp) = (Euler::new(m.0, m.1, m.2), Vector3::new(p.0, p.1, p.2));
            let sc = SinCos::of(e);
            let (xy, whole) = (mse_from_euler_sc_xy(&rotation_sc(&sc), &sc, ma, mp), mse_from_euler_sc(&sc, ma, mp));
            for (i, j) in [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1), (0, 3), (1, 3), (2, 3)] {
                prop_assert!((xy[(i, j)] - whole[(i, j)]).abs() <= 1e-15, "({i}, {j}): {xy} vs {whole}");
            }
        }

        #[test]
        fn a_pose_is_finite_only_if_every_value_is(k in 0usize..12, bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]) {
            let mut v = [1e308; 12];
            prop_assert!(pose_of(&v).is_finite(), "huge finite values overflow their sum, not the test");
            v[k] = bad;
            prop_assert!(!pose_of(&v).is_finite());
        }

        #[test]
        fn euler_of_near_agrees_with_euler_of(e in angles(), d in (-0.1..0.1f64, -0.1..0.1f64, -0.1..0.1f64)) {
            let t = spatial_from_euler(e, Vector3::zeros());
            let near = Euler::new(e.roll_rad - d.0, e.pitch_rad - d.1, e.yaw_rad - d.2);
            let (a, b) = (euler_of_near(&RotationEntries::of(&t), near, &SinCos::of(near)), euler_of(&t));
            for (x, y) in [(a.roll_rad, b.roll_rad), (a.pitch_rad, b.pitch_rad), (a.yaw_rad, b.yaw_rad)] {
                let diff = crate::fusion::angle_diff(x, y).abs();
                prop_assert!(diff < 1e-14, "{e:?} near {near:?}: {a:?} vs {b:?}");
            }
        }
    }

    fn pose_of(v: &[f64; 12]) -> PoseMse {
        PoseMse {
            position_m: Vector3::new(v[0], v[1], v[2]),
            mse_position_m2: Vector3::new(v[3], v[4], v[5]),
            attitude: Euler::new(v[6], v[7], v[8]),
            mse_attitude_rad2: Euler::new(v[9], v[10], v[11]),
        }
    }

    fn angles() -> impl Strategy<Value = Euler> {
        (-179.9..179.9f64, -89.0..89.0f64, -179.9..179.9f64)
            .prop_map(|(a, b, g)| Euler::new(a * DEG, b * DEG, g * DEG))
    }

    proptest! {
        #[test]
        fn euler_matrix_round_trip(e in angles(), x in -50.0..50.0f64, y in -50.0..50.0f64) {
            let t = spatial_from_euler(e, Vector3::new(x, y, -x));
            let back = euler_of(&t);
            prop_assert!((back.roll_rad - e.roll_rad).abs() < 1e-9);
            prop_assert!((back.pitch_rad - e.pitch_rad).abs() < 1e-9);
            prop_assert!((back.yaw_rad - e.yaw_rad).abs() < 1e-9);
            prop_assert!((position_of(&t) - Vector3::new(x, y, -x)).norm() < 1e-12);
        }

        #[test]
        fn quaternions_agree_with_the_rotation_matrix(e in angles()) {
            let q = quaternion_from_euler(e);
            prop_assert!(q.w >= 0.0);
            prop_assert!((q.into_inner().norm() - 1.0).abs() < 1e-15);
            let r = q.to_rotation_matrix().into_inner();
            prop_assert!((r - rotation_from_euler(e)).norm() < 1e-14);
            let back = euler_from_quaternion(&q);
            let r_back = rotation_from_euler(back);
            prop_assert!((r_back - rotation_from_euler(e)).norm() < 1e-12);
        }

        #[test]
        fn rotation_is_orthonormal(e in angles()) {
            let r = rotation_from_euler(e);
            prop_assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
            prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
        }

        #[test]
        fn inverse_composes_to_identity(e in angles(), x in -5.0..5.0f64) {
            let t = spatial_from_euler(e, Vector3::new(x, 2.0 * x, 1.0));
            prop_assert!((compose(&t, &inverse_rigid(&t)) - Mat4::identity()).norm() < 1e-12);
            prop_assert!((compose(&inverse_rigid(&t), &t) - Mat4::identity()).norm() < 1e-12);
        }

        #[test]
        fn rotation_partials_match_finite_differences(e in angles()) {
            let d = rotation_partials(e);
            let h = 1e-6;
            for (k, _) in d[0][0].iter().enumerate() {
                let mut plus = e;
                let mut minus = e;
                match k {
                    0 => { plus.roll_rad += h; minus.roll_rad -= h; }
                    1 => { plus.pitch_rad += h; minus.pitch_rad -= h; }
                    _ => { plus.yaw_rad += h; minus.yaw_rad -= h; }
                }
                let num = (rotation_from_euler(plus) - rotation_from_euler(minus)) / (2.0 * h);
                for i in 0..3 { for j in 0..3 {
                    prop_assert!((num[(i, j)] - d[i][j][k]).abs() < 1e-8);
                }}
            }
        }
    }

    #[test]
    fn single_axis_rotations_follow_ned_frd_signs() {
        // Yaw +90°: body x (forward) points east (world +y): nose turned right.
        let r = rotation_from_euler(Euler::new(0.0, 0.0, 90.0 * DEG));
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-12);
        // Pitch +90°: body x points up (world −z): nose up.
        let r = rotation_from_euler(Euler::new(0.0, 90.0 * DEG, 0.0));
        assert!((r * Vector3::x() + Vector3::z()).norm() < 1e-12);
        // Roll +90°: body y (right) points down (world +z): right side down.
        let r = rotation_from_euler(Euler::new(90.0 * DEG, 0.0, 0.0));
        assert!((r * Vector3::y() - Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn euler_near_gimbal_lock_is_finite() {
        for b in [89.999, 90.0, 90.0 + 1e-9, -90.0] {
            let e = Euler::new(0.3, b * DEG, -0.7);
            let mut t = spatial_from_euler(e, Vector3::zeros());
            // Rounding may push |T31| just beyond 1.
            t[(2, 0)] *= 1.0 + 1e-15;
            let back = euler_of(&t);
            let mse = euler_mse_of(&t, &ElementMse(Mat4::from_element(1e-6)));
            for v in [back.roll_rad, back.pitch_rad, back.yaw_rad, mse.roll_rad, mse.pitch_rad, mse.yaw_rad] {
                assert!(v.is_finite(), "β = {b}°: {back:?} {mse:?}");
            }
            assert!((back.pitch_rad.abs() - 90.0 * DEG).abs() < 0.01);
            // Near the singularity roll and heading are unobservable: a huge, finite MSE.
            assert!(mse.roll_rad > 1.0 && mse.yaw_rad > 1.0);
        }
    }

    #[test]
    fn zero_mse_gives_zero_angle_mse() {
        let t = spatial_from_euler(Euler::new(0.1, 0.2, 0.3), Vector3::zeros());
        let m = euler_mse_of(&t, &ElementMse::zeros());
        assert_eq!((m.roll_rad, m.pitch_rad, m.yaw_rad), (0.0, 0.0, 0.0));
    }

    /// Eqs. (9)–(11) against a Monte Carlo propagation: perturb each element of T independently
    /// with Gaussian noise of the stated MSE, extract the angles by (5)–(7), and compare the
    /// sample MSE of the angles with the linearised prediction. 10⁵ samples: the sample MSE has
    /// a relative standard error of √(2/10⁵) ≈ 0.45 %; the linearisation error is O(σ²) ≈ 1e-6
    /// relative. Tolerance 3 %.
    #[test]
    fn euler_mse_matches_monte_carlo() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let normal = Normal::new(0.0, 1.0).unwrap();
        for e in [Euler::new(0.2, -0.4, 2.5), Euler::new(-1.0, 1.2, -0.3), Euler::new(0.0, 0.0, 0.0)] {
            let t = spatial_from_euler(e, Vector3::zeros());
            let mut mse = Mat4::zeros();
            for i in 0..3 {
                for j in 0..3 {
                    mse[(i, j)] = (1e-3 * (1.0 + (i * 3 + j) as f64 * 0.3)).powi(2);
                }
            }
            let pred = euler_mse_of(&t, &ElementMse(mse));
            let n = 100_000;
            let (mut sa, mut sb, mut sg) = (0.0, 0.0, 0.0);
            for _ in 0..n {
                let mut tp = t;
                for i in 0..3 {
                    for j in 0..3 {
                        tp[(i, j)] += mse[(i, j)].sqrt() * normal.sample(&mut rng);
                    }
                }
                let d = euler_of(&tp);
                sa += (d.roll_rad - e.roll_rad).powi(2);
                sb += (d.pitch_rad - e.pitch_rad).powi(2);
                sg += (d.yaw_rad - e.yaw_rad).powi(2);
            }
            let nf = f64::from(n);
            for (mc, p) in [(sa / nf, pred.roll_rad), (sb / nf, pred.pitch_rad), (sg / nf, pred.yaw_rad)] {
                assert!((mc / p - 1.0).abs() < 0.03, "{e:?}: MC {mc:e} vs Eq. {p:e}");
            }
        }
    }

    /// Eq. (8) for a product against Monte Carlo with independent element noise in both factors.
    #[test]
    fn product_mse_matches_monte_carlo() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let a = spatial_from_euler(Euler::new(0.3, -0.2, 1.0), Vector3::new(1.0, -2.0, 0.5));
        let b = spatial_from_euler(Euler::new(-0.1, 0.4, -2.0), Vector3::new(0.2, 0.1, 0.0));
        let ma = ElementMse(Mat4::from_fn(|i, j| if i < 3 { 1e-4 * (1 + i + j) as f64 } else { 0.0 }));
        let mb = ElementMse(Mat4::from_fn(|i, j| if i < 3 { 2e-4 * (1 + 2 * i + j) as f64 } else { 0.0 }));
        let pred = mse_of_product(&a, &ma, &b, &mb);
        let entries = AngleEntries::of_mse_product(&Squared::of(&a), &ma, &Squared::of(&b), &mb);
        for (x, y) in entries.0.iter().zip(AngleEntries::of(&pred).0) {
            assert!((x - y).abs() <= 1e-15 * y.abs(), "{x} against {y}");
        }
        let n = 50_000;
        let mut acc = Mat4::zeros();
        for _ in 0..n {
            let ap = a + Mat4::from_fn(|i, j| ma[(i, j)].sqrt() * normal.sample(&mut rng));
            let bp = b + Mat4::from_fn(|i, j| mb[(i, j)].sqrt() * normal.sample(&mut rng));
            let d = ap * bp - a * b;
            acc += d.component_mul(&d);
        }
        acc /= f64::from(n);
        for i in 0..3 {
            for j in 0..4 {
                // Eq. (8) drops the product of the two noises, O(MSE(A)·MSE(B)): 2e-3 relative here.
                assert!(
                    (acc[(i, j)] / pred[(i, j)] - 1.0).abs() < 0.04,
                    "({i},{j}) {} vs {}",
                    acc[(i, j)],
                    pred[(i, j)]
                );
            }
        }
    }

    /// The rebuilt MSE(T) of Eq. (8) on Eq. (1) against Monte Carlo over the Euler angles.
    #[test]
    fn mse_from_euler_matches_monte_carlo() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let e = Euler::new(0.4, -0.3, 2.0);
        let me = Euler::new(1e-6, 4e-6, 9e-6);
        let pred = mse_from_euler(e, me, Vector3::new(1.0, 2.0, 3.0));
        let r = rotation_from_euler(e);
        let n = 50_000;
        let mut acc = Matrix3::zeros();
        for _ in 0..n {
            let ep = Euler::new(
                e.roll_rad + me.roll_rad.sqrt() * normal.sample(&mut rng),
                e.pitch_rad + me.pitch_rad.sqrt() * normal.sample(&mut rng),
                e.yaw_rad + me.yaw_rad.sqrt() * normal.sample(&mut rng),
            );
            let d = rotation_from_euler(ep) - r;
            acc += d.component_mul(&d);
        }
        acc /= f64::from(n);
        for i in 0..3 {
            for j in 0..3 {
                assert!((acc[(i, j)] / pred[(i, j)] - 1.0).abs() < 0.03);
            }
            assert!((pred[(i, 3)] - [1.0, 2.0, 3.0][i]).abs() < f64::EPSILON);
        }
    }
}
