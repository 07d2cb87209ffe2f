//! A pinhole camera looking at ceiling marks, and tilt-aware pose fixes (beyond the paper).
//!
//! The paper turns a detection into a fix by Eqs. (26)–(31), which assume a camera whose image
//! plane is parallel to a horizontal ceiling. On a robot tilted by 5° under a 2 m ceiling that
//! assumption moves the fix by `2 m · tan 5° ≈ 17 cm`. Here the detection is a pixel of a real
//! image, and the fix follows the ray from the camera through that pixel, rotated by the
//! estimator's current roll and pitch, to the ceiling plane. With a level robot and a vertical
//! camera the result is that of Eqs. (26)–(31) (the tests check it).
//!
//! ## Conventions
//! - **Camera frame** as in OpenCV: x to the image's right, y down the image, z along the
//!   optical axis, out of the lens.
//! - **Pixels**: `u` along image x, `v` along image y, in pixels from the *centre* of the
//!   top-left pixel (OpenCV's convention: pixel `(i, j)` covers `[i − ½, i + ½] × [j − ½, j + ½]`).
//! - **Projection** of a point `(X, Y, Z)` of the camera frame, `Z > 0`: `x = X/Z`, `y = Y/Z`,
//!   `r² = x² + y²`, `d = 1 + k1·r² + k2·r⁴`, `u = f·d·x + cx`, `v = f·d·y + cy`
//!   (one focal length for both axes: square pixels).
//! - **Mount**: `body_from_camera`, the camera frame's pose in the body (FRD): position
//!   `(x_m, y_m, z_m)` and rotation `Rz(yaw)·Ry(pitch)·Rx(roll)`. An upward camera whose image x
//!   points forward has `roll = π` (camera y then points to the body's left, z up).
//! - **Ceiling**: the plane `z = −ceiling_height_m` of the world (NED, z down).
//! - **Marks**: a mark of yaw `γm` has its tag's x axis (the direction of increasing column, to
//!   the right of the printed tag) along `(cos γm, sin γm, 0)` in the world and its y axis
//!   (increasing row, down the printed tag) along `(sin γm, −cos γm, 0)`, to the left of it: a
//!   level robot of heading `γm` under the mark, with `roll = π, pitch = yaw = 0`, sees the tag
//!   upright and unmirrored. See [`mark_point`].
//! - **A detection** ([`ImageDetection`]): the pixel of the tag's centre, and `ψ`, the direction
//!   in the image of the tag's x axis at its centre, `atan2(dv, du)` (from image x towards
//!   image y, clockwise on the screen).

use crate::Real;
use nalgebra::{Matrix3, Vector3};

use crate::fusion::wrap_angle;
use crate::landmark::{LandmarkError, LandmarkFix, Mark};
use crate::math::{atan2, sin_cos, sq, sqrt};
use crate::pose::{Euler, rotation_from_euler};

/// A pinhole camera with radial distortion, its mount on the robot, and the ceiling it sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px).
    pub height_px: u32,
    /// Focal length (px), the same for both axes.
    pub focal_px: Real,
    /// Principal point along image x (px from the centre of the top-left pixel).
    pub cx_px: Real,
    /// Principal point along image y (px).
    pub cy_px: Real,
    /// Radial distortion `k1` (of `r²`, `r` in units of the focal length).
    pub k1: Real,
    /// Radial distortion `k2` (of `r⁴`).
    pub k2: Real,
    /// Camera position in the body frame (FRD) (m).
    pub position_m: Vector3<Real>,
    /// Camera orientation in the body, `body_from_camera`, Z-Y-X (rad).
    pub mount: Euler,
    /// Height of the ceiling plane above the world origin (m): the plane `z = −h` (NED).
    pub ceiling_height_m: Real,
    /// Side of the tag's black square (m) (AprilTag's tag size).
    pub mark_size_m: Real,
}

/// A mark seen in an image: its id, the pixel of its centre and its direction in the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageDetection {
    /// The mark's id.
    pub id: u32,
    /// Centre along image x (px from the centre of the top-left pixel).
    pub u_px: Real,
    /// Centre along image y (px).
    pub v_px: Real,
    /// Direction of the tag's x axis at its centre, `atan2(dv, du)` in the image (rad).
    pub psi_rad: Real,
}

/// The robot's attitude and height as the estimator knows them when a detection arrives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tilt {
    /// Roll (rad).
    pub roll_rad: Real,
    /// Pitch (rad).
    pub pitch_rad: Real,
    /// MSE of the roll (rad²).
    pub mse_roll_rad2: Real,
    /// MSE of the pitch (rad²).
    pub mse_pitch_rad2: Real,
    /// The body origin's world z (NED, m; negative above the origin).
    pub z_m: Real,
}

/// Newton iterations of the inverse of the radial model.
const UNDISTORT_ITERATIONS: usize = 30;
/// Newton's iteration stops at a step below this share of the distorted radius: a few units in
/// the last place of [`Real`].
const UNDISTORT_STEP_TOL: Real = if cfg!(feature = "f32") { 4.0 * Real::EPSILON } else { 1e-15 };
/// The undistorted radius is accepted if it reproduces the distorted one to this share: far
/// above the rounding of [`Real`], far below a pixel.
const UNDISTORT_RESIDUAL_TOL: Real = if cfg!(feature = "f32") { 1e-5 } else { 1e-9 };

/// Pixel step (px) of the central difference that maps the image direction `ψ` to the ceiling.
const PSI_STEP_PX: Real = 0.01;

/// A point on a mark: `a` along its x axis, `b` along its y axis (m, from its centre), on a
/// ceiling of height `ceiling_height_m`, in world NED coordinates.
pub fn mark_point(mark: &Mark, a_m: Real, b_m: Real, ceiling_height_m: Real) -> Vector3<Real> {
    let (s, c) = sin_cos(mark.yaw_rad);
    Vector3::new(mark.x_m + a_m * c + b_m * s, mark.y_m + a_m * s - b_m * c, -ceiling_height_m)
}

/// The mark coordinates `(a, b)` (m) of a world point on the ceiling: the inverse of
/// [`mark_point`] in x and y.
pub fn mark_coordinates(mark: &Mark, point_m: &Vector3<Real>) -> (Real, Real) {
    let (s, c) = sin_cos(mark.yaw_rad);
    let (dx, dy) = (point_m.x - mark.x_m, point_m.y - mark.y_m);
    (dx * c + dy * s, dx * s - dy * c)
}

impl PinholeCamera {
    /// The rotation `body_from_camera`.
    pub fn body_from_camera(&self) -> Matrix3<Real> {
        rotation_from_euler(self.mount)
    }

    /// The radial factor `d = 1 + k1·r² + k2·r⁴` at `r²`, and whether the model is still
    /// monotonic there (`d(r·d)/dr > 0`): beyond, two radii give one pixel.
    fn radial(&self, r2: Real) -> (Real, bool) {
        let d = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        (d, 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2 > 0.0)
    }

    /// The pixel of normalized image coordinates `(x, y) = (X/Z, Y/Z)`; `None` beyond the range
    /// where the distortion model is monotonic.
    pub fn pixel_from_normalized(&self, x: Real, y: Real) -> Option<(Real, Real)> {
        let (d, ok) = self.radial(x * x + y * y);
        ok.then_some((self.focal_px * d * x + self.cx_px, self.focal_px * d * y + self.cy_px))
    }

    /// Normalized image coordinates of pixel `(u, v)`, the radial model inverted by Newton's
    /// method; `None` if it does not converge (a pixel outside the model's range).
    pub fn normalized_from_pixel(&self, u_px: Real, v_px: Real) -> Option<(Real, Real)> {
        let (xd, yd) = ((u_px - self.cx_px) / self.focal_px, (v_px - self.cy_px) / self.focal_px);
        let rd = sqrt(xd * xd + yd * yd);
        if rd == 0.0 {
            return Some((0.0, 0.0));
        }
        // Solve g(r) = r·(1 + k1·r² + k2·r⁴) − rd = 0.
        let mut r = rd;
        for _ in 0..UNDISTORT_ITERATIONS {
            let r2 = r * r;
            let g = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd;
            let dg = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
            if dg <= 0.0 {
                return None;
            }
            let step = g / dg;
            r -= step;
            if step.abs() <= UNDISTORT_STEP_TOL * rd.max(Real::MIN_POSITIVE) {
                break;
            }
        }
        let r2 = r * r;
        let (_, ok) = self.radial(r2);
        let residual = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd;
        (ok && r > 0.0 && residual.abs() <= UNDISTORT_RESIDUAL_TOL * rd).then(|| (xd * r / rd, yd * r / rd))
    }

    /// The pixel of a point in the camera frame (m); `None` behind the camera or outside the
    /// distortion model's range (the pixel may lie outside the image).
    pub fn pixel_of_camera_point(&self, p_camera_m: &Vector3<Real>) -> Option<(Real, Real)> {
        (p_camera_m.z > 0.0).then_some(())?;
        self.pixel_from_normalized(p_camera_m.x / p_camera_m.z, p_camera_m.y / p_camera_m.z)
    }

    /// The pixel of a world point seen from the body pose `world_from_body` (rotation, position).
    pub fn pixel_of_world_point(
        &self,
        world_from_body: &Matrix3<Real>,
        body_position_m: &Vector3<Real>,
        p_world_m: &Vector3<Real>,
    ) -> Option<(Real, Real)> {
        let p_body = world_from_body.transpose() * (p_world_m - body_position_m);
        let p_camera = self.body_from_camera().transpose() * (p_body - self.position_m);
        self.pixel_of_camera_point(&p_camera)
    }

    /// Whether a pixel lies inside the image (pixel centres from 0 to width − 1).
    pub fn in_image(&self, u_px: Real, v_px: Real) -> bool {
        let (w, h) = (crate::math::real_of_u32(self.width_px), crate::math::real_of_u32(self.height_px));
        (-0.5..w - 0.5).contains(&u_px) && (-0.5..h - 0.5).contains(&v_px)
    }

    /// The detection an ideal detector makes of `mark` from the body pose `attitude`,
    /// `position_m` (world NED): the inverse of [`Self::fix`], for simulation and tests. `None`
    /// when the centre is behind the camera or outside the distortion model's range (it may
    /// lie outside the image: check [`Self::in_image`]).
    pub fn detection_of_mark(
        &self,
        attitude: Euler,
        position_m: &Vector3<Real>,
        mark: &Mark,
    ) -> Option<ImageDetection> {
        let r = rotation_from_euler(attitude);
        let h = self.ceiling_height_m;
        let at = |a: Real| self.pixel_of_world_point(&r, position_m, &mark_point(mark, a, 0.0, h));
        let (u, v) = at(0.0)?;
        // The image of the tag's x axis through the centre: a central difference over a step
        // small against the mark.
        let step_m = 1e-5 * self.mark_size_m;
        let ((u1, v1), (u0, v0)) = (at(step_m)?, at(-step_m)?);
        Some(ImageDetection { id: mark.id, u_px: u, v_px: v, psi_rad: atan2(v1 - v0, u1 - u0) })
    }

    /// Whether the whole black square of `mark` is in the image from the body pose `attitude`,
    /// `position_m` (its four corners inside the image).
    pub fn mark_in_view(&self, attitude: Euler, position_m: &Vector3<Real>, mark: &Mark) -> bool {
        let r = rotation_from_euler(attitude);
        let half = 0.5 * self.mark_size_m;
        [(-half, -half), (half, -half), (half, half), (-half, half)].iter().all(|&(a, b)| {
            self.pixel_of_world_point(&r, position_m, &mark_point(mark, a, b, self.ceiling_height_m))
                .is_some_and(|(u, v)| self.in_image(u, v))
        })
    }

    /// The ideal detection of the mark of `marks` wholly in view nearest to the image's
    /// centre, from the body pose `attitude`, `position_m`: what a perfect detector reports.
    pub fn ideal_detection(
        &self,
        attitude: Euler,
        position_m: &Vector3<Real>,
        marks: &[Mark],
    ) -> Option<ImageDetection> {
        let (cu, cv) = (
            0.5 * (crate::math::real_of_u32(self.width_px) - 1.0),
            0.5 * (crate::math::real_of_u32(self.height_px) - 1.0),
        );
        marks
            .iter()
            .filter(|m| self.mark_in_view(attitude, position_m, m))
            .filter_map(|m| self.detection_of_mark(attitude, position_m, m))
            .min_by(|a, b| {
                let d = |x: &ImageDetection| sq(x.u_px - cu) + sq(x.v_px - cv);
                d(a).total_cmp(&d(b))
            })
    }

    /// The ceiling point (heading frame: world axes turned back by the unknown heading; metres
    /// from the body origin, x and y) seen at pixel `(u, v)`, and the distance along the ray.
    fn ceiling_point(
        &self,
        u_px: Real,
        v_px: Real,
        heading_from_body: &Matrix3<Real>,
        z_m: Real,
    ) -> Option<(Real, Real, Real)> {
        let (x, y) = self.normalized_from_pixel(u_px, v_px)?;
        let ray = heading_from_body * self.body_from_camera() * Vector3::new(x, y, 1.0);
        let origin = heading_from_body * self.position_m;
        // The ceiling lies at z = −h; up is −z.
        let rise_m = -self.ceiling_height_m - (z_m + origin.z);
        if !(rise_m < 0.0 && ray.z < 0.0) {
            return None;
        }
        let lambda = rise_m / ray.z;
        Some((origin.x + lambda * ray.x, origin.y + lambda * ray.y, lambda * ray.norm()))
    }

    /// The robot's pose fix from a detection of `mark`, using the estimator's roll, pitch and
    /// height `tilt`: the ray through the mark's centre pixel meets the ceiling at a point whose
    /// offset from the robot, in a frame turned by the robot's heading, is known once roll and
    /// pitch are; the image direction `ψ` maps to the direction of the mark's x axis in the same
    /// frame, which gives the heading from the mark's yaw; the position follows as in Eq. (26).
    ///
    /// MSEs as Eqs. (30)–(31) with `C_cam = D/f` (`D` the distance to the mark along the ray),
    /// plus the tilt's MSE acting over the height of the camera below the ceiling, and the
    /// heading error acting on the lever arm from the mark to the robot.
    ///
    /// # Errors
    /// [`LandmarkError::NonFinite`] for a non-finite detection, [`LandmarkError::RayMissesCeiling`]
    /// when the ray through the pixel does not rise to the ceiling (or the pixel lies outside the
    /// distortion model's range).
    pub fn fix(&self, det: &ImageDetection, mark: &Mark, tilt: &Tilt) -> Result<LandmarkFix, LandmarkError> {
        if !(det.u_px.is_finite() && det.v_px.is_finite() && det.psi_rad.is_finite()) {
            return Err(LandmarkError::NonFinite);
        }
        let heading_from_body = rotation_from_euler(Euler::new(tilt.roll_rad, tilt.pitch_rad, 0.0));
        let at = |u: Real, v: Real| {
            self.ceiling_point(u, v, &heading_from_body, tilt.z_m).ok_or(LandmarkError::RayMissesCeiling)
        };
        let (qx, qy, distance_m) = at(det.u_px, det.v_px)?;
        let (s, c) = sin_cos(det.psi_rad);
        let e = PSI_STEP_PX;
        let (x1, y1, _) = at(det.u_px + e * c, det.v_px + e * s)?;
        let (x0, y0, _) = at(det.u_px - e * c, det.v_px - e * s)?;
        // The mark's x axis, in the heading frame, is at angle φ; in the world at γm = γ + φ.
        let phi = atan2(y1 - y0, x1 - x0);
        let yaw = wrap_angle(mark.yaw_rad - phi);
        let (sy, cy) = sin_cos(yaw);
        let (x, y) = (mark.x_m - (cy * qx - sy * qy), mark.y_m - (sy * qx + cy * qy));
        let c_cam = distance_m / self.focal_px;
        let mse_xy = c_cam * c_cam; // Eq. (30), one pixel of error
        let mse_yaw = 2.0 * mse_xy / (self.mark_size_m * self.mark_size_m); // Eq. (31)
        // A tilt error δ turns the ray by δ: the ceiling point moves by about h·δ, pitch along
        // the heading, roll across it.
        let h2 = sq(-self.ceiling_height_m - tilt.z_m);
        let (mp, mr) = (h2 * tilt.mse_pitch_rad2, h2 * tilt.mse_roll_rad2);
        let (lx, ly) = (x - mark.x_m, y - mark.y_m);
        Ok(LandmarkFix {
            x_m: x,
            y_m: y,
            yaw_rad: yaw,
            mse_x_m2: mse_xy + cy * cy * mp + sy * sy * mr + ly * ly * mse_yaw,
            mse_y_m2: mse_xy + sy * sy * mp + cy * cy * mr + lx * lx * mse_yaw,
            mse_yaw_rad2: mse_yaw,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::angle_diff;
    use crate::landmark::{CameraParams, Detection, fix_from_detection};
    use core::f64::consts::PI;

    fn camera(k1: f64, k2: f64) -> PinholeCamera {
        PinholeCamera {
            width_px: 640,
            height_px: 480,
            focal_px: 400.0,
            cx_px: 321.5,
            cy_px: 238.25,
            k1,
            k2,
            position_m: Vector3::new(0.05, -0.02, -0.1),
            mount: Euler::new(PI, 0.0, 0.0),
            ceiling_height_m: 2.5,
            mark_size_m: 0.16,
        }
    }

    const MARK: Mark = Mark { id: 4, x_m: 3.0, y_m: -1.0, yaw_rad: 0.7 };

    #[test]
    fn distortion_round_trip() {
        let cam = camera(-0.28, 0.07);
        for (x, y) in [(0.0, 0.0), (0.3, -0.2), (-0.7, 0.5), (0.01, 0.9)] {
            let (u, v) = cam.pixel_from_normalized(x, y).unwrap();
            let (x2, y2) = cam.normalized_from_pixel(u, v).unwrap();
            assert!((x - x2).abs() < 1e-12 && (y - y2).abs() < 1e-12, "{x} {y} → {x2} {y2}");
        }
        // Closed form: r = 0.5 on the x axis, d = 1 − 0.28·0.25 + 0.07·0.0625.
        let (u, v) = cam.pixel_from_normalized(0.5, 0.0).unwrap();
        assert!(
            (u - (321.5 + 400.0 * 0.5 * (1.0 - 0.07 + 0.004_375))).abs() < 1e-9 && (v - 238.25).abs() < 1e-12
        );
        // Beyond the monotonic range (here r² > 1/(3·0.28) with k2 = 0) there is no pixel.
        assert!(camera(-0.28, 0.0).pixel_from_normalized(1.2, 0.0).is_none());
    }

    #[test]
    fn mark_axes_follow_the_convention() {
        // A level robot of the mark's heading under the mark, camera up with roll π: the tag's
        // x axis runs along image x (upright, ψ = 0), its y axis down the image (unmirrored).
        let mut cam = camera(0.0, 0.0);
        cam.position_m = Vector3::zeros();
        let att = Euler::new(0.0, 0.0, MARK.yaw_rad);
        let pos = Vector3::new(MARK.x_m, MARK.y_m, 0.0);
        let d = cam.detection_of_mark(att, &pos, &MARK).unwrap();
        assert!(
            (d.u_px - cam.cx_px).abs() < 1e-9 && (d.v_px - cam.cy_px).abs() < 1e-9 && d.psi_rad.abs() < 1e-9
        );
        let r = rotation_from_euler(att);
        let (u, v) = cam.pixel_of_world_point(&r, &pos, &mark_point(&MARK, 0.0, 0.08, 2.5)).unwrap();
        assert!((u - cam.cx_px).abs() < 1e-9 && (v - (cam.cy_px + 400.0 * 0.08 / 2.5)).abs() < 1e-9);
        let p = mark_point(&MARK, 0.03, -0.05, 2.5);
        let (a, b) = mark_coordinates(&MARK, &p);
        assert!((a - 0.03).abs() < 1e-12 && (b + 0.05).abs() < 1e-12 && (p.z + 2.5).abs() < 1e-15);
    }

    #[test]
    fn projection_then_fix_gives_the_pose_back() {
        for (k1, k2) in [(0.0, 0.0), (-0.25, 0.06), (0.1, 0.01)] {
            for mount in [
                Euler::new(PI, 0.0, 0.0),
                Euler::new(PI - 0.05, 0.08, 1.2),
                Euler::new(-PI + 0.1, -0.03, -2.0),
            ] {
                let cam = PinholeCamera { mount, ..camera(k1, k2) };
                for (roll, pitch, yaw, dx, dy, z) in [
                    (0.0, 0.0, 0.3, 0.2, -0.1, 0.0),
                    (0.08, -0.05, -2.9, -0.4, 0.3, -0.2),
                    (-0.15, 0.12, 1.5, 0.5, 0.6, 0.3),
                ] {
                    let att = Euler::new(roll, pitch, yaw);
                    let pos = Vector3::new(MARK.x_m + dx, MARK.y_m + dy, z);
                    let det = cam.detection_of_mark(att, &pos, &MARK).unwrap();
                    let tilt = Tilt { roll_rad: roll, pitch_rad: pitch, z_m: z, ..Tilt::default() };
                    let f = cam.fix(&det, &MARK, &tilt).unwrap();
                    let err = (f.x_m - pos.x).hypot(f.y_m - pos.y);
                    assert!(
                        err < 1e-7 && angle_diff(f.yaw_rad, yaw).abs() < 1e-7,
                        "{k1} {mount:?} {att:?}: {f:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn level_vertical_camera_is_the_papers_eqs_26_to_31() {
        // Level robot, camera up (roll π) turned by a mount yaw: the paper's model with
        // C_cam = D/f, v flipped and ψ negated (its camera frame is FRD-like, seen from above).
        let cam = PinholeCamera { mount: Euler::new(PI, 0.0, 0.4), ..camera(0.0, 0.0) };
        let z = -0.05;
        let distance_m = 2.5 - 0.1 - 0.05; // ceiling − camera above the body − body above ground
        let paper = CameraParams {
            m_per_px: distance_m / 400.0,
            mark_size_m: 0.16,
            x_m: cam.position_m.x,
            y_m: cam.position_m.y,
            yaw_rad: 0.4,
        };
        for (u, v, psi) in [(321.5, 238.25, 0.0), (100.0, 400.0, 1.0), (600.0, 20.0, -2.5)] {
            let det = ImageDetection { id: MARK.id, u_px: u, v_px: v, psi_rad: psi };
            let ours = cam.fix(&det, &MARK, &Tilt { z_m: z, ..Tilt::default() }).unwrap();
            let d = Detection { id: MARK.id, u_px: u - cam.cx_px, v_px: -(v - cam.cy_px), psi_rad: -psi };
            let theirs = fix_from_detection(&d, &[MARK], &paper).unwrap();
            assert!(
                (ours.x_m - theirs.x_m).abs() < 1e-9 && (ours.y_m - theirs.y_m).abs() < 1e-9,
                "{ours:?} {theirs:?}"
            );
            assert!(angle_diff(ours.yaw_rad, theirs.yaw_rad).abs() < 1e-9);
            if (u, v) == (321.5, 238.25) {
                // Eqs. (30)–(31) at the image centre, where the ray is vertical.
                assert!((ours.mse_x_m2 - theirs.mse_x_m2).abs() < 1e-15);
                assert!((ours.mse_yaw_rad2 - theirs.mse_yaw_rad2).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn tilt_closed_form_and_the_vertical_camera_error() {
        // Camera at the body origin, up; the robot pitched nose up by β right under the mark:
        // the mark appears f·tan β ahead of the principal point along image x.
        let cam = PinholeCamera { position_m: Vector3::zeros(), ..camera(0.0, 0.0) };
        let beta = 5f64.to_radians();
        let att = Euler::new(0.0, beta, MARK.yaw_rad);
        let pos = Vector3::new(MARK.x_m, MARK.y_m, 0.0);
        let det = cam.detection_of_mark(att, &pos, &MARK).unwrap();
        assert!(
            (det.u_px - (cam.cx_px + 400.0 * beta.tan())).abs() < 1e-9 && (det.v_px - cam.cy_px).abs() < 1e-9
        );
        let tilted = cam.fix(&det, &MARK, &Tilt { pitch_rad: beta, ..Tilt::default() }).unwrap();
        assert!((tilted.x_m - pos.x).hypot(tilted.y_m - pos.y) < 1e-9);
        // The vertical-camera model (pitch taken as 0) misses by h·tan β (≈ 22 cm at 2.5 m).
        let level = cam.fix(&det, &MARK, &Tilt::default()).unwrap();
        let miss = (level.x_m - pos.x).hypot(level.y_m - pos.y);
        assert!((miss - 2.5 * beta.tan()).abs() < 1e-9, "{miss}");
    }

    #[test]
    fn one_pixel_moves_the_fix_by_about_c_cam() {
        // Finite difference of the fix against the centre pixel, against √MSE of Eq. (30).
        let cam = PinholeCamera { position_m: Vector3::zeros(), ..camera(0.0, 0.0) };
        let det = ImageDetection { id: MARK.id, u_px: cam.cx_px, v_px: cam.cy_px, psi_rad: 0.3 };
        let f0 = cam.fix(&det, &MARK, &Tilt::default()).unwrap();
        let f1 = cam.fix(&ImageDetection { u_px: det.u_px + 1e-3, ..det }, &MARK, &Tilt::default()).unwrap();
        let per_px = (f1.x_m - f0.x_m).hypot(f1.y_m - f0.y_m) / 1e-3;
        assert!((per_px - f0.mse_x_m2.sqrt()).abs() < 1e-6 * per_px, "{per_px} {}", f0.mse_x_m2.sqrt());
        assert!((per_px - 2.5 / 400.0).abs() < 1e-9);
    }

    #[test]
    fn rays_that_miss_the_ceiling_are_errors() {
        let cam = camera(0.0, 0.0);
        let det = ImageDetection { id: MARK.id, u_px: 300.0, v_px: 200.0, psi_rad: 0.0 };
        // Upside down: the camera looks at the floor.
        let flipped = Tilt { roll_rad: PI, ..Tilt::default() };
        assert_eq!(cam.fix(&det, &MARK, &flipped), Err(LandmarkError::RayMissesCeiling));
        // Above the ceiling.
        let high = Tilt { z_m: -3.0, ..Tilt::default() };
        assert_eq!(cam.fix(&det, &MARK, &high), Err(LandmarkError::RayMissesCeiling));
        let nan = ImageDetection { u_px: f64::NAN, ..det };
        assert_eq!(cam.fix(&nan, &MARK, &Tilt::default()), Err(LandmarkError::NonFinite));
    }
}
