//! Visual ceiling landmarks, Eqs. (25)–(31): pose fixes from mark detections.
//!
//! ## Image convention
//! A detection gives the mark's centre `(u, v)` (px) relative to the principal point, along the
//! camera's x and y axes, and the mark's orientation `ψ` (rad) (the angle of the mark's x axis
//! from the camera's x axis, positive towards the camera's y axis). The camera frame is parallel
//! to the floor: its x axis is the robot's forward axis turned by the camera's mounting yaw, and
//! its y axis is 90° clockwise from x seen from above, like the body FRD frame. An upward-looking
//! camera sees the ceiling mirrored; the detector must flip its image v axis to obey this
//! convention. The ceiling is assumed horizontal: fixes observe x, y and heading, not z.

use crate::Real;
use crate::fusion::wrap_angle;
use crate::math::{sin_cos, tan};
use crate::pose::Mat4;

/// The side of the image footprint on the ceiling, Eq. (25): `L_cam = 2·h_cam·tan(θ/2)` (m),
/// the largest landmark spacing that keeps a mark always in view.
pub fn footprint_m(camera_to_ceiling_m: Real, field_of_view_rad: Real) -> Real {
    2.0 * camera_to_ceiling_m * tan(field_of_view_rad / 2.0)
}

/// A landmark of the map: its id and its pose on the ceiling in world coordinates, Eq. (27).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mark {
    /// The id the detector reports (a code's payload or a table index).
    pub id: u32,
    /// North position (m).
    pub x_m: Real,
    /// East position (m).
    pub y_m: Real,
    /// Orientation of the mark's x axis from north (rad), clockwise seen from above.
    pub yaw_rad: Real,
}

/// Camera calibration and mounting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraParams {
    /// `C_cam` (m/px) at the ceiling distance, Eq. (29) (a calibration value; a pinhole camera
    /// gives `h_cam / f_px`).
    pub m_per_px: Real,
    /// Side `a_mark` of the square mark (m), Eq. (31).
    pub mark_size_m: Real,
    /// Camera position in the body frame, forward (m) (`robot_from_camera`).
    pub x_m: Real,
    /// Camera position in the body frame, right (m).
    pub y_m: Real,
    /// Camera mounting yaw relative to the body (rad).
    pub yaw_rad: Real,
}

/// One detection of a mark in the image, Eq. (28).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// The mark's id.
    pub id: u32,
    /// Centre along the camera's x axis (px) from the principal point.
    pub u_px: Real,
    /// Centre along the camera's y axis (px) from the principal point.
    pub v_px: Real,
    /// Orientation of the mark in the image (rad).
    pub psi_rad: Real,
}

/// A planar pose fix of the robot (x, y, heading) with its MSEs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkFix {
    /// North position (m).
    pub x_m: Real,
    /// East position (m).
    pub y_m: Real,
    /// Heading (rad).
    pub yaw_rad: Real,
    /// MSE of x (m²).
    pub mse_x_m2: Real,
    /// MSE of y (m²).
    pub mse_y_m2: Real,
    /// MSE of the heading (rad²).
    pub mse_yaw_rad2: Real,
}

/// Why a detection could not become a fix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum LandmarkError {
    /// The id is not in the map.
    UnknownMark(u32),
    /// A coordinate or angle of the detection is not finite.
    NonFinite,
    /// The ray through the detection's pixel does not rise to the ceiling (the camera looks
    /// down or sideways, or is above the ceiling), or the pixel lies outside the range of the
    /// camera's distortion model ([`crate::camera`]).
    RayMissesCeiling,
}

impl core::fmt::Display for LandmarkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::UnknownMark(id) => write!(f, "mark id {id} is not in the landmark map"),
            Self::NonFinite => f.write_str("the detection has a non-finite coordinate"),
            Self::RayMissesCeiling => {
                f.write_str("the ray through the detection does not meet the ceiling in front of the camera")
            }
        }
    }
}

impl core::error::Error for LandmarkError {}

/// A planar rigid transform as the spatial matrices of Eqs. (27)–(28).
#[rustfmt::skip]
pub fn planar(x_m: Real, y_m: Real, yaw_rad: Real) -> Mat4 {
    let (s, c) = sin_cos(yaw_rad);
    Mat4::new(
        c,   -s,  0.0, x_m,
        s,   c,   0.0, y_m,
        0.0, 0.0, 1.0, 0.0,
        0.0, 0.0, 0.0, 1.0,
    )
}

/// The robot's pose from a detection of a known mark, Eq. (26):
/// `world_from_robot = world_from_mark · (camera_from_mark)⁻¹ · (robot_from_camera)⁻¹`,
/// with MSEs by Eqs. (30)–(31) for one pixel of detection error (`MSE(u) = MSE(v) = 1 px²`),
/// plus the heading error acting on the lever arm from the mark to the robot (Eq. (8)).
///
/// # Errors
/// [`LandmarkError::UnknownMark`] for an id missing from `map`, [`LandmarkError::NonFinite`]
/// for a non-finite coordinate.
pub fn fix_from_detection(
    det: &Detection,
    map: &[Mark],
    cam: &CameraParams,
) -> Result<LandmarkFix, LandmarkError> {
    if !(det.u_px.is_finite() && det.v_px.is_finite() && det.psi_rad.is_finite()) {
        return Err(LandmarkError::NonFinite);
    }
    let mark = map.iter().find(|m| m.id == det.id).ok_or(LandmarkError::UnknownMark(det.id))?;
    let c = cam.m_per_px;
    let world_from_mark = planar(mark.x_m, mark.y_m, mark.yaw_rad); // Eq. (27)
    let camera_from_mark = planar(c * det.u_px, c * det.v_px, det.psi_rad); // Eq. (28)
    let robot_from_camera = planar(cam.x_m, cam.y_m, cam.yaw_rad);
    let w = world_from_mark * inverse_planar(&camera_from_mark) * inverse_planar(&robot_from_camera);
    let yaw = wrap_angle(mark.yaw_rad - det.psi_rad - cam.yaw_rad);
    let mse_xy = c * c; // Eq. (30)
    let mse_yaw = 2.0 * c * c / (cam.mark_size_m * cam.mark_size_m); // Eq. (31)
    // Lever arm: the robot origin relative to the mark, in world axes; a heading error δγ moves
    // the robot by δγ × lever.
    let (lx, ly) = (w[(0, 3)] - mark.x_m, w[(1, 3)] - mark.y_m);
    Ok(LandmarkFix {
        x_m: w[(0, 3)],
        y_m: w[(1, 3)],
        yaw_rad: yaw,
        mse_x_m2: mse_xy + ly * ly * mse_yaw,
        mse_y_m2: mse_xy + lx * lx * mse_yaw,
        mse_yaw_rad2: mse_yaw,
    })
}

/// The detection that a camera would make of `mark` from the robot pose (x, y, yaw): the inverse
/// of Eq. (26), for simulation and tests.
pub fn detection_from_pose(
    x_m: Real,
    y_m: Real,
    yaw_rad: Real,
    mark: &Mark,
    cam: &CameraParams,
) -> Detection {
    let world_from_camera = planar(x_m, y_m, yaw_rad) * planar(cam.x_m, cam.y_m, cam.yaw_rad);
    let camera_from_mark = inverse_planar(&world_from_camera) * planar(mark.x_m, mark.y_m, mark.yaw_rad);
    Detection {
        id: mark.id,
        u_px: camera_from_mark[(0, 3)] / cam.m_per_px,
        v_px: camera_from_mark[(1, 3)] / cam.m_per_px,
        psi_rad: wrap_angle(mark.yaw_rad - yaw_rad - cam.yaw_rad),
    }
}

fn inverse_planar(t: &Mat4) -> Mat4 {
    crate::pose::inverse_rigid(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::angle_diff;

    const CAM: CameraParams =
        CameraParams { m_per_px: 0.002, mark_size_m: 0.1, x_m: 0.03, y_m: -0.01, yaw_rad: 0.2 };
    const MAP: [Mark; 2] = [
        Mark { id: 7, x_m: 1.0, y_m: 2.0, yaw_rad: 0.5 },
        Mark { id: 9, x_m: -1.0, y_m: 0.5, yaw_rad: -2.0 },
    ];

    #[test]
    fn detection_from_a_known_pose_gives_the_pose_back() {
        for (x, y, yaw) in [(1.1, 1.9, 0.0), (0.8, 2.3, 2.5), (1.0, 2.0, -3.1)] {
            let det = detection_from_pose(x, y, yaw, &MAP[0], &CAM);
            let fix = fix_from_detection(&det, &MAP, &CAM).unwrap();
            assert!((fix.x_m - x).abs() < 1e-12 && (fix.y_m - y).abs() < 1e-12, "{fix:?}");
            assert!(angle_diff(fix.yaw_rad, yaw).abs() < 1e-12);
        }
    }

    #[test]
    fn mark_straight_overhead_in_the_robot_frame() {
        // A camera at the robot's origin, aligned with it, directly under a mark aligned with
        // north: the mark is at the image centre with ψ = −γ.
        let cam = CameraParams { x_m: 0.0, y_m: 0.0, yaw_rad: 0.0, ..CAM };
        let d = detection_from_pose(1.0, 2.0, 0.3, &Mark { id: 1, x_m: 1.0, y_m: 2.0, yaw_rad: 0.0 }, &cam);
        assert!(d.u_px.abs() < 1e-9 && d.v_px.abs() < 1e-9 && (d.psi_rad + 0.3).abs() < 1e-12);
        // The mark 0.1 m ahead of a north-facing robot is on the camera's +x axis.
        let d = detection_from_pose(0.9, 2.0, 0.0, &Mark { id: 1, x_m: 1.0, y_m: 2.0, yaw_rad: 0.0 }, &cam);
        assert!((d.u_px - 50.0).abs() < 1e-9 && d.v_px.abs() < 1e-9);
    }

    #[test]
    fn unknown_and_non_finite_are_rejected() {
        let det = Detection { id: 3, u_px: 0.0, v_px: 0.0, psi_rad: 0.0 };
        assert_eq!(fix_from_detection(&det, &MAP, &CAM), Err(LandmarkError::UnknownMark(3)));
        let det = Detection { id: 7, u_px: f64::NAN, v_px: 0.0, psi_rad: 0.0 };
        assert_eq!(fix_from_detection(&det, &MAP, &CAM), Err(LandmarkError::NonFinite));
    }

    #[test]
    fn mse_follows_eqs_30_31() {
        let cam = CameraParams { x_m: 0.0, y_m: 0.0, ..CAM };
        let det = Detection { id: 7, u_px: 0.0, v_px: 0.0, psi_rad: 0.1 };
        let f = fix_from_detection(&det, &MAP, &cam).unwrap();
        assert!((f.mse_x_m2 - 4e-6).abs() < 1e-18 && (f.mse_yaw_rad2 - 2.0 * 4e-6 / 0.01).abs() < 1e-15);
    }

    #[test]
    fn footprint() {
        assert!((footprint_m(2.0, core::f64::consts::FRAC_PI_2) - 4.0).abs() < 1e-12);
    }
}
