//! `robot.toml`: the robot's geometry, its sensors' noise, the Earth field, the camera and its
//! mark map, and the initial pose. See `docs/log-format.md`.

use std::ops::Range;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use toml::Spanned;
use toml::de::{DeTable, DeValue, ValueDeserializer};

use locfuse_core::camera::PinholeCamera;
use locfuse_core::landmark::CameraParams;
use locfuse_core::params::{AccelParams, GyroParams, MagParams, OdometryParams, ParamError, RobotParams};
use locfuse_core::pose::Euler;

use super::{LogError, limits};

/// `[robot]`: odometer geometry. `axle_width_m` is the core's [`OdometryParams::axle_width_m`]
/// (the rest converts encoder counts and filters glitches before the core).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// Wheel radius (m), > 0.
    pub wheel_radius_m: f64,
    /// Odometric axle width b (m): [`OdometryParams::axle_width_m`].
    pub axle_width_m: f64,
    /// Encoder counts per wheel turn, N_odo of Eq. (69), > 0.
    pub ticks_per_turn: f64,
    /// Width of the encoder counters of `ticks_left`/`ticks_right` (bits): 16, 32 or 64,
    /// signed or unsigned; wrap-arounds are unwrapped. Optional, default 32.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counter_bits: Option<u32>,
    /// A wheel faster than this is an encoder glitch and its sample is rejected (m/s).
    /// Optional, default 20.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_wheel_speed_m_per_s: Option<f64>,
    /// Radius of the left wheel (m), > 0, for encoder counts: overrides `wheel_radius_m`.
    /// Optional, default `wheel_radius_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel_radius_left_m: Option<f64>,
    /// Radius of the right wheel (m), > 0, for encoder counts: overrides `wheel_radius_m`.
    /// Optional, default `wheel_radius_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel_radius_right_m: Option<f64>,
}

impl RobotSection {
    /// Metres per encoder count of the (left, right) wheel, Eq. (69).
    pub fn metres_per_tick(&self) -> (f64, f64) {
        let k = 2.0 * std::f64::consts::PI / self.ticks_per_turn;
        (
            k * self.wheel_radius_left_m.unwrap_or(self.wheel_radius_m),
            k * self.wheel_radius_right_m.unwrap_or(self.wheel_radius_m),
        )
    }
}

/// `[odometry]`: `relative_error` is the core's [`OdometryParams::rel_error`]; the rest are the
/// stream's settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometrySection {
    /// Relative error δ of each wheel distance (-): [`OdometryParams::rel_error`].
    pub relative_error: f64,
    /// Averaging window N of Eqs. (61)–(63) (odometry samples, 1–32). Optional, default 3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_window: Option<u32>,
    /// Factor on the right wheel's distance (-), > 0: the right wheel's effective radius over
    /// the left's, applied to either column form (after the tick conversion). Optional,
    /// default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub right_scale: Option<f64>,
    /// Correlation time τ of the wheels' relative error (s), 0–60: slip that lasts longer than
    /// an odometry sample makes the travelled distance's error grow faster than independent
    /// errors per sample would. Optional, default 0 (independent samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slip_correlation_s: Option<f64>,
}

/// `[gyro]`: the core's error model, [`GyroParams`] (`rms_rad_per_s`, `bias_rms_rad_per_s`,
/// `bias_walk_rad_per_s_per_sqrt_s`, `scale_error_rms`: units and defaults there), beside the
/// corrections that `fuse` applies to the samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GyroSection {
    /// The error model the estimators use.
    #[serde(flatten)]
    pub params: GyroParams,
    /// A known bias, subtracted from every sample (rad/s). Optional, default `[0, 0, 0]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias_rad_per_s: Option<[f64; 3]>,
    /// The robot rests for this long at the start of every log (s): the mean gyro reading over
    /// it is taken as the bias. Optional, default 0 (off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_calibration_s: Option<f64>,
    /// Full scale of the gyro (rad/s): a sample at it is saturated and not used. Optional,
    /// default none (no check).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_rad_per_s: Option<f64>,
}

/// `[accelerometer]`: the core's error model, [`AccelParams`] (`rms_m_per_s2`,
/// `own_accel_bound_m_per_s2`, `gravity_m_per_s2`), beside the weightings of the estimators.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccelSection {
    /// The error model the estimators use.
    #[serde(flatten)]
    pub params: AccelParams,
    /// Without odometry, also weigh each sample by how far its norm is from gravity
    /// (docs/real-data.md). Optional, default true.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_by_norm: Option<bool>,
    /// Without odometry, also add the disagreement with the propagated tilt to the sample's
    /// noise (docs/real-data.md). Optional, default true.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_by_innovation: Option<bool>,
}

/// `[magnetometer]`: the core's error model and Earth field, [`MagParams`] (`rms_ut`,
/// `declination_rad`, `field_ut`, `inclination_rad`), beside the sensor's calibration, which
/// `fuse` applies to the samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagSection {
    /// The error model and the field the estimators use.
    #[serde(flatten)]
    pub params: MagParams,
    /// Hard-iron offset in the sensor frame (µT), subtracted from every sample. Optional,
    /// default `[0, 0, 0]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hard_iron_ut: Option<[f64; 3]>,
    /// Soft-iron matrix in the sensor frame (-), rows; multiplied after the hard-iron offset is
    /// subtracted: `b = S·(m − h)`. Optional, default the identity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub soft_iron: Option<[[f64; 3]; 3]>,
}

impl MagSection {
    /// The calibrated field (µT, sensor frame): `S·(m − h)` with `hard_iron_ut` and
    /// `soft_iron`.
    pub fn calibrate(&self, m_ut: nalgebra::Vector3<f64>) -> nalgebra::Vector3<f64> {
        let h = self.hard_iron_ut.map_or_else(nalgebra::Vector3::zeros, nalgebra::Vector3::from);
        let d = m_ut - h;
        match self.soft_iron {
            Some(s) => nalgebra::Matrix3::from_fn(|i, j| s[i][j]) * d,
            None => d,
        }
    }
}

/// `[time_offsets]`: seconds added to every stamp of a file, to put it on the common clock
/// (`locfuse check` estimates them). Each optional, default 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeOffsets {
    /// Added to `odometry.csv`'s stamps (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odometry_s: Option<f64>,
    /// Added to `imu.csv`'s stamps (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu_s: Option<f64>,
    /// Added to `magnetometer.csv`'s stamps (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub magnetometer_s: Option<f64>,
    /// Added to `landmarks.csv`'s and `markers.csv`'s stamps (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmarks_s: Option<f64>,
}

impl TimeOffsets {
    /// The offset of the sensor file `name` (`odometry.csv`, …) in integer nanoseconds.
    pub fn nanos_for(&self, name: &str) -> i64 {
        let s = match name {
            "odometry.csv" => self.odometry_s,
            "imu.csv" => self.imu_s,
            "magnetometer.csv" => self.magnetometer_s,
            "landmarks.csv" | "markers.csv" => self.landmarks_s,
            _ => None,
        };
        s.and_then(super::csvfile::nanos_from_secs).unwrap_or(0)
    }
}

/// `[landmarks]`: noise of the pose fixes in `landmarks.csv`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkSection {
    /// RMS position error of a fix (m), > 0.
    pub position_rms_m: f64,
    /// RMS heading error of a fix (rad), > 0.
    pub heading_rms_rad: f64,
}

/// `[camera]`: for `markers.csv` and `camera/`. Either the paper's abstract model of
/// Eqs. (26)–(31) (`m_per_px`) or a pinhole camera (`focal_px` and the keys that go with it,
/// `docs/landmarks.md`), not both.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// C_cam, metres per pixel at the ceiling, Eq. (29) (m/px), > 0: the abstract model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m_per_px: Option<f64>,
    /// Side of the tag's black square, a_mark of Eq. (31) (m), > 0.
    pub mark_size_m: f64,
    /// Camera position in the body frame, forward (m) (`body_from_camera`).
    pub x_m: f64,
    /// Camera position in the body frame, right (m).
    pub y_m: f64,
    /// Camera position in the body frame, down (m) (pinhole model; default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z_m: Option<f64>,
    /// Camera roll in the body, Z-Y-X (rad) (pinhole model; default 0; an upward camera whose
    /// image x points forward has π).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roll_rad: Option<f64>,
    /// Camera pitch in the body (rad) (pinhole model; default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pitch_rad: Option<f64>,
    /// Camera yaw relative to the body (rad).
    pub yaw_rad: f64,
    /// Image width (px) (pinhole model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width_px: Option<u32>,
    /// Image height (px) (pinhole model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_px: Option<u32>,
    /// Focal length (px): its presence selects the pinhole model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_px: Option<f64>,
    /// Principal point along image x (px from the centre of the top-left pixel).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cx_px: Option<f64>,
    /// Principal point along image y (px).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cy_px: Option<f64>,
    /// Radial distortion of `r²` (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k1: Option<f64>,
    /// Radial distortion of `r⁴` (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k2: Option<f64>,
    /// The ceiling plane lies at world NED `z = −ceiling_height_m` (m) (pinhole model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ceiling_height_m: Option<f64>,
}

impl CameraSection {
    /// The pinhole camera, when `focal_px` is given (validated: the other keys are there).
    pub fn pinhole(&self) -> Option<PinholeCamera> {
        Some(PinholeCamera {
            width_px: self.width_px?,
            height_px: self.height_px?,
            focal_px: self.focal_px?,
            cx_px: self.cx_px?,
            cy_px: self.cy_px?,
            k1: self.k1.unwrap_or(0.0),
            k2: self.k2.unwrap_or(0.0),
            position_m: nalgebra::Vector3::new(self.x_m, self.y_m, self.z_m.unwrap_or(0.0)),
            mount: Euler::new(self.roll_rad.unwrap_or(0.0), self.pitch_rad.unwrap_or(0.0), self.yaw_rad),
            ceiling_height_m: self.ceiling_height_m?,
            mark_size_m: self.mark_size_m,
        })
    }

    /// The paper's abstract camera, when `m_per_px` is given.
    pub fn abstract_model(&self) -> Option<CameraParams> {
        Some(CameraParams {
            m_per_px: self.m_per_px?,
            mark_size_m: self.mark_size_m,
            x_m: self.x_m,
            y_m: self.y_m,
            yaw_rad: self.yaw_rad,
        })
    }
}

/// One `[[marks]]` entry: a ceiling mark of the map, Eq. (27).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkEntry {
    /// Id reported by the detector.
    pub id: u32,
    /// North (m).
    pub x_m: f64,
    /// East (m).
    pub y_m: f64,
    /// Orientation from north (rad).
    pub yaw_rad: f64,
}

/// `[initial]`: the pose at the first sample, and how well it is known.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSection {
    /// North (m).
    pub x_m: f64,
    /// East (m).
    pub y_m: f64,
    /// Down (m).
    pub z_m: f64,
    /// Roll (rad).
    pub roll_rad: f64,
    /// Pitch (rad).
    pub pitch_rad: f64,
    /// Heading (rad).
    pub yaw_rad: f64,
    /// RMS error of each position component (m), ≥ 0. Optional, default 0.
    #[serde(default)]
    pub position_rms_m: f64,
    /// RMS error of roll and of pitch (rad), ≥ 0. Optional, default 0.
    #[serde(default)]
    pub roll_pitch_rms_rad: f64,
    /// RMS error of the heading (rad), ≥ 0. Optional, default 0.
    #[serde(default)]
    pub yaw_rms_rad: f64,
    /// Take roll and pitch from the first accelerometer sample (Eqs. (36)–(37)) and the heading
    /// from the first magnetometer sample (Eqs. (45)–(47)) instead of the values above (the
    /// RMS values above still apply). Optional, default false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub align_from_sensors: bool,
}

/// `[imu_mount]` and `[magnetometer_mount]`: how a sensor sits in the body, as the rotation
/// `body_from_sensor` (body FRD) in Z-Y-X Euler angles; applied to every sample (gyro,
/// accelerometer, field) before fusion: `v_body = R(roll, pitch, yaw) · v_sensor`. Each angle is
/// optional, default 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountSection {
    /// Rotation about the body's x axis (rad), finite. Optional, default 0.
    #[serde(default)]
    pub roll_rad: f64,
    /// Rotation about the body's y axis (rad), finite. Optional, default 0.
    #[serde(default)]
    pub pitch_rad: f64,
    /// Rotation about the body's z axis (rad), finite. Optional, default 0.
    #[serde(default)]
    pub yaw_rad: f64,
}

impl MountSection {
    /// The rotation `body_from_sensor`.
    pub fn body_from_sensor(&self) -> nalgebra::Matrix3<f64> {
        locfuse_core::pose::rotation_from_euler(locfuse_core::Euler::new(
            self.roll_rad,
            self.pitch_rad,
            self.yaw_rad,
        ))
    }
}

/// The whole `robot.toml`. A section is needed only when its sensor's file is in the log
/// (checked by the log reader); `[initial]` always.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// `[robot]`.
    pub robot: Option<RobotSection>,
    /// `[odometry]`.
    pub odometry: Option<OdometrySection>,
    /// `[gyro]`.
    pub gyro: Option<GyroSection>,
    /// `[accelerometer]`.
    pub accelerometer: Option<AccelSection>,
    /// `[magnetometer]`.
    pub magnetometer: Option<MagSection>,
    /// `[landmarks]`.
    pub landmarks: Option<LandmarkSection>,
    /// `[camera]`.
    pub camera: Option<CameraSection>,
    /// `[[marks]]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub marks: Vec<MarkEntry>,
    /// `[initial]`.
    pub initial: InitialSection,
    /// `[imu_mount]`: `body_from_imu`. Optional, default identity (the IMU's axes are the
    /// body's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu_mount: Option<MountSection>,
    /// `[magnetometer_mount]`: `body_from_magnetometer`. Optional, default `[imu_mount]` (the
    /// magnetometer of a 9-axis IMU shares its axes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub magnetometer_mount: Option<MountSection>,
    /// `[time_offsets]`. Optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_offsets: Option<TimeOffsets>,
}

impl RobotConfig {
    /// `body_from_imu`: `[imu_mount]`, or the identity.
    pub fn body_from_imu(&self) -> nalgebra::Matrix3<f64> {
        self.imu_mount.unwrap_or_default().body_from_sensor()
    }
    /// `body_from_magnetometer`: `[magnetometer_mount]`, or else `[imu_mount]`, or else the
    /// identity.
    pub fn body_from_magnetometer(&self) -> nalgebra::Matrix3<f64> {
        self.magnetometer_mount.or(self.imu_mount).unwrap_or_default().body_from_sensor()
    }
}

/// A checked value: finite and within its range.
struct Check<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Check<'_> {
    fn err(&self, section: &str, key: &str, reason: String) -> LogError {
        LogError::Config {
            path: self.path.to_path_buf(),
            line: find_key_line(self.text, section, key),
            key: format!("{section}.{key}"),
            reason,
        }
    }
    /// `v` must be finite and within `[lo, hi]`.
    fn within(&self, section: &str, key: &str, v: f64, range: (f64, f64)) -> Result<(), LogError> {
        self.within_entry(section, 0, key, v, range).map_err(|mut e| {
            if let LogError::Config { key: k, .. } = &mut e {
                *k = format!("{section}.{key}");
            }
            e
        })
    }
    /// [`Self::within`] for `key` of the `entry`-th (0-based) `[[section]]` table, named
    /// `section[entry].key` at that entry's line.
    fn within_entry(
        &self,
        section: &str,
        entry: usize,
        key: &str,
        v: f64,
        (lo, hi): (f64, f64),
    ) -> Result<(), LogError> {
        if v.is_finite() && (lo..=hi).contains(&v) {
            return Ok(());
        }
        Err(LogError::Config {
            path: self.path.to_path_buf(),
            line: find_key_line_in(self.text, section, key, entry),
            key: format!("{section}[{entry}].{key}"),
            reason: format!("{} is out of range: must be in [{lo}, {hi}]", locfuse_core::Short(v)),
        })
    }
}

/// The physical range of each numeric `robot.toml` key, inclusive (units in the names). Wide
/// enough for any wheeled robot from a 1 cm toy to a truck, and any sensor from a MEMS chip to
/// a navigation-grade unit; narrow enough that the estimators' arithmetic cannot overflow.
pub mod ranges {
    use std::f64::consts::PI;

    /// `[robot] wheel_radius_m`.
    pub const WHEEL_RADIUS_M: (f64, f64) = (1e-3, 5.0);
    /// `[robot] axle_width_m`.
    pub const AXLE_WIDTH_M: (f64, f64) = (1e-3, 20.0);
    /// `[robot] ticks_per_turn`.
    pub const TICKS_PER_TURN: (f64, f64) = (1.0, 1e9);
    /// `[robot] max_wheel_speed_m_per_s`.
    pub const WHEEL_SPEED_M_PER_S: (f64, f64) = (0.01, 1000.0);
    /// `[gyro] rms_rad_per_s`.
    pub const GYRO_RMS_RAD_PER_S: (f64, f64) = (1e-7, 10.0);
    /// Each of `[gyro] bias_rad_per_s`.
    pub const GYRO_BIAS_RAD_PER_S: (f64, f64) = (-10.0, 10.0);
    /// `[gyro] rest_calibration_s`.
    pub const DURATION_S: (f64, f64) = (0.0, 3600.0);
    /// `[gyro] bias_rms_rad_per_s`.
    pub const GYRO_BIAS_RMS_RAD_PER_S: (f64, f64) = (0.0, 1.0);
    /// `[gyro] bias_walk_rad_per_s_per_sqrt_s`.
    pub const GYRO_BIAS_WALK: (f64, f64) = (0.0, 0.1);
    /// `[gyro] scale_error_rms`.
    pub const GYRO_SCALE_RMS: (f64, f64) = (0.0, 0.5);
    /// `[odometry] slip_correlation_s`.
    pub const SLIP_CORRELATION_S: (f64, f64) = (0.0, 60.0);
    /// `[gyro] range_rad_per_s`.
    pub const GYRO_RANGE_RAD_PER_S: (f64, f64) = (0.1, 1000.0);
    /// `[magnetometer] field_ut`: the Earth field is 22–67 µT; a robot's steel may scale it.
    pub const FIELD_UT: (f64, f64) = (1.0, 1000.0);
    /// `[accelerometer] rms_m_per_s2`.
    pub const ACCEL_RMS_M_PER_S2: (f64, f64) = (1e-6, 100.0);
    /// `[accelerometer] own_accel_bound_m_per_s2`.
    pub const OWN_ACCEL_M_PER_S2: (f64, f64) = (0.0, 100.0);
    /// `[accelerometer] gravity_m_per_s2`: from the Moon's 1.62 to beyond Jupiter's 24.8 m/s²
    /// (Earth's surface: 9.78 at the equator to 9.83 at the poles); a value in g (1) or an
    /// absurd one (1e300, with which every accelerometer sample was gated) is refused.
    pub const GRAVITY_M_PER_S2: (f64, f64) = (1.5, 30.0);
    /// `[magnetometer] rms_ut`.
    pub const MAG_RMS_UT: (f64, f64) = (1e-4, 1000.0);
    /// `[landmarks] position_rms_m`.
    pub const FIX_RMS_M: (f64, f64) = (1e-6, 1000.0);
    /// `[landmarks] heading_rms_rad`.
    pub const FIX_RMS_RAD: (f64, f64) = (1e-6, PI);
    /// `[camera] m_per_px`.
    pub const M_PER_PX: (f64, f64) = (1e-6, 1.0);
    /// `[camera] mark_size_m`.
    pub const MARK_SIZE_M: (f64, f64) = (1e-3, 10.0);
    /// `[camera] width_px`, `height_px`.
    pub const IMAGE_SIDE_PX: (f64, f64) = (1.0, 100_000.0);
    /// `[camera] focal_px`: from a fish-eye's few pixels to a telephoto's.
    pub const FOCAL_PX: (f64, f64) = (1.0, 1e6);
    /// `[camera] cx_px`, `cy_px`: the principal point may lie off the image of a cropped sensor.
    pub const PRINCIPAL_POINT_PX: (f64, f64) = (-1e5, 1e5);
    /// `[camera] k1`, `k2`.
    pub const DISTORTION: (f64, f64) = (-10.0, 10.0);
    /// `[camera] ceiling_height_m`.
    pub const CEILING_HEIGHT_M: (f64, f64) = (0.05, 1000.0);
    /// `[camera] x_m`, `y_m`, `z_m`: a mount on the robot.
    pub const MOUNT_M: (f64, f64) = (-100.0, 100.0);
    /// Positions in the world (`[[marks]]`, `[initial]`): 10 000 km, enough for projected
    /// coordinates (UTM northings reach 10⁷ m).
    pub const WORLD_M: (f64, f64) = (-1e7, 1e7);
    /// Angles (yaw, roll, pitch, declination): two turns either way.
    pub const ANGLE_RAD: (f64, f64) = (-2.0 * PI, 2.0 * PI);
    /// `[initial] position_rms_m`.
    pub const INITIAL_RMS_M: (f64, f64) = (0.0, 1e6);
    /// `[initial] roll_pitch_rms_rad`, `yaw_rms_rad`.
    pub const INITIAL_RMS_RAD: (f64, f64) = (0.0, 2.0 * PI);
}

/// `[camera]`: one of the two models, complete, every key in range.
fn validate_camera(cam: &CameraSection, c: &Check<'_>) -> Result<(), LogError> {
    use ranges as r;
    c.within("camera", "mark_size_m", cam.mark_size_m, r::MARK_SIZE_M)?;
    c.within("camera", "x_m", cam.x_m, r::MOUNT_M)?;
    c.within("camera", "y_m", cam.y_m, r::MOUNT_M)?;
    c.within("camera", "yaw_rad", cam.yaw_rad, r::ANGLE_RAD)?;
    let pinhole_keys: [(&str, Option<f64>, (f64, f64)); 11] = [
        ("z_m", cam.z_m, r::MOUNT_M),
        ("roll_rad", cam.roll_rad, r::ANGLE_RAD),
        ("pitch_rad", cam.pitch_rad, r::ANGLE_RAD),
        ("width_px", cam.width_px.map(f64::from), r::IMAGE_SIDE_PX),
        ("height_px", cam.height_px.map(f64::from), r::IMAGE_SIDE_PX),
        ("focal_px", cam.focal_px, r::FOCAL_PX),
        ("cx_px", cam.cx_px, r::PRINCIPAL_POINT_PX),
        ("cy_px", cam.cy_px, r::PRINCIPAL_POINT_PX),
        ("k1", cam.k1, r::DISTORTION),
        ("k2", cam.k2, r::DISTORTION),
        ("ceiling_height_m", cam.ceiling_height_m, r::CEILING_HEIGHT_M),
    ];
    for (key, v, range) in pinhole_keys {
        if let Some(v) = v {
            c.within("camera", key, v, range)?;
        }
    }
    match (cam.m_per_px, cam.focal_px) {
        (Some(m), None) => {
            c.within("camera", "m_per_px", m, r::M_PER_PX)?;
            if let Some((key, _, _)) = pinhole_keys.iter().find(|k| k.1.is_some()) {
                return Err(c.err(
                    "camera",
                    key,
                    "a key of the pinhole model beside m_per_px (the abstract model): give focal_px and the pinhole keys, or m_per_px alone".into(),
                ));
            }
        }
        (None, Some(_)) => {
            let required = [
                ("width_px", cam.width_px.is_some()),
                ("height_px", cam.height_px.is_some()),
                ("cx_px", cam.cx_px.is_some()),
                ("cy_px", cam.cy_px.is_some()),
                ("ceiling_height_m", cam.ceiling_height_m.is_some()),
            ];
            if let Some((key, _)) = required.iter().find(|k| !k.1) {
                return Err(c.err("camera", "focal_px", format!("the pinhole model needs `{key}` too")));
            }
        }
        (Some(_), Some(_)) => {
            return Err(c.err(
                "camera",
                "m_per_px",
                "both m_per_px (the abstract model) and focal_px (the pinhole model): keep one".into(),
            ));
        }
        (None, None) => {
            return Err(c.err(
                "camera",
                "mark_size_m",
                "neither m_per_px (the abstract model) nor focal_px (the pinhole model) is given".into(),
            ));
        }
    }
    Ok(())
}

/// The sections that flatten a core parameter struct beside the file's own keys: how to read
/// the core's keys, and those of them that `robot.toml` requires (`docs/log-format.md`; the
/// others take the core's defaults).
const CORE_SECTIONS: [(&str, ReadKeys, &[&str]); 3] = [
    ("gyro", read_keys::<GyroParams>, &["rms_rad_per_s"]),
    ("accelerometer", read_keys::<AccelParams>, &["rms_m_per_s2"]),
    ("magnetometer", read_keys::<MagParams>, &["rms_ut", "inclination_rad", "declination_rad"]),
];

type ReadKeys = fn(&DeTable<'_>, Range<usize>) -> Result<(), toml::de::Error>;

/// The required core keys of [`CORE_SECTIONS`] are there, and each core key reads. serde's
/// `flatten` hands the core's keys over from a buffer that has lost where they stood, so a value
/// of the wrong type would be reported at its section's header, without its key; read here on
/// their own, with their places, an error names the key and its line. A syntax error is left to
/// the full parse.
fn check_core_keys(text: &str, path: &Path) -> Result<(), LogError> {
    let Ok(doc) = DeTable::parse(text) else { return Ok(()) };
    for (section, read, required) in CORE_SECTIONS {
        let Some(value) = doc.get_ref().get(section) else { continue };
        let DeValue::Table(table) = value.get_ref() else { continue };
        if let Some(key) = required.iter().find(|k| table.get(**k).is_none()) {
            return Err(LogError::Config {
                path: path.to_path_buf(),
                line: Some(line_of(text, value.span().start)),
                key: format!("{section}.{key}"),
                reason: format!("missing field `{key}`"),
            });
        }
        read(table, value.span()).map_err(|e| toml_error(&e, text, path))?;
    }
    Ok(())
}

/// Read the keys of `table` that `P` has into `P` (the rest are the file's own).
fn read_keys<P: DeserializeOwned>(table: &DeTable<'_>, span: Range<usize>) -> Result<(), toml::de::Error> {
    let keys = serde_keys::<P>();
    let mut own = DeTable::new();
    for (k, v) in table.iter().filter(|(k, _)| keys.contains(&k.get_ref().as_ref())) {
        own.insert(k.clone(), v.clone());
    }
    P::deserialize(ValueDeserializer::from(Spanned::new(span, DeValue::Table(own)))).map(drop)
}

/// The keys of a struct with derived `Deserialize`: the field names it asks the deserializer
/// for (empty for anything else).
fn serde_keys<P: DeserializeOwned>() -> &'static [&'static str] {
    use serde::de::Visitor;
    #[derive(Debug)]
    struct Keys(&'static [&'static str]);
    impl std::fmt::Display for Keys {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("only the keys are asked for")
        }
    }
    impl std::error::Error for Keys {}
    impl serde::de::Error for Keys {
        fn custom<T: std::fmt::Display>(_: T) -> Self {
            Self(&[])
        }
    }
    struct Probe;
    impl<'de> serde::Deserializer<'de> for Probe {
        type Error = Keys;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Keys> {
            Err(Keys(&[]))
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Keys> {
            Err(Keys(fields))
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
            option unit unit_struct newtype_struct seq tuple tuple_struct map enum identifier
            ignored_any
        }
    }
    P::deserialize(Probe).err().map_or(&[], |k| k.0)
}

/// The 1-based line of byte `offset` of `text`.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// A TOML error, with the key at its line. serde's `flatten` reports an unknown key at its
/// section's header: that key's own line is looked up.
fn toml_error(e: &toml::de::Error, text: &str, path: &Path) -> LogError {
    let mut line = e.span().map(|s| line_of(text, s.start));
    let mut key = line.map(|l| key_at_line(text, l)).unwrap_or_default();
    let unknown = e.message().strip_prefix("unknown field `").and_then(|m| m.split('`').next());
    if let (Some(l), Some(name)) = (line, unknown)
        && let Some((section, _)) = text.lines().nth(l - 1).and_then(header_of)
        && let Some(at) = find_key_line(text, section, name)
    {
        line = Some(at);
        key = format!("{section}.{name}");
    }
    LogError::Config { path: path.to_path_buf(), line, key, reason: e.message().to_owned() }
}

/// An error of [`RobotParams::validate`] at its key and line (the axle width is `[robot]`'s).
fn core_error(e: ParamError, c: &Check<'_>) -> LogError {
    let (section, key) = match e.key() {
        "odometry.axle_width_m" => ("robot", "axle_width_m"),
        k => k.split_once('.').unwrap_or(("", k)),
    };
    let text = e.to_string();
    let reason = text.strip_prefix(e.key()).unwrap_or(&text).trim_start();
    c.err(section, key, reason.to_owned())
}

/// The lines of `text` (0-based index, text) that are not inside a value spread over lines (the
/// rows of a multi-line array such as `soft_iron = [`, which start with `[` too).
fn top_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    let mut depth = 0i32;
    text.lines().enumerate().filter(move |(_, l)| {
        let outside = depth == 0;
        // The value's brackets, outside strings and comments (a header's are not a value's).
        if outside && header_of(l).is_some() {
            return true;
        }
        let mut quote = None;
        let mut escaped = false;
        for c in l.chars() {
            match (quote, c) {
                // `\` escapes the next character in a basic string ("a \"[x").
                (Some('"'), '\\') if !escaped => {
                    escaped = true;
                    continue;
                }
                (Some(_), _) if escaped => {}
                (None, '#') => break,
                (None, '"' | '\'') => quote = Some(c),
                (Some(q), c) if c == q => quote = None,
                (None, '[') => depth += 1,
                (None, ']') => depth = (depth - 1).max(0),
                _ => {}
            }
            escaped = false;
        }
        outside
    })
}

/// The table a header line names (`[gyro]`, `[[marks]]`, `[ gyro ]   # a comment`), with
/// whether it is an entry of an array of tables; `None` for any other line (also a row of a
/// multi-line array: its `]` is followed by more than a comment, or its name is not a key).
fn header_of(line: &str) -> Option<(&str, bool)> {
    let l = line.trim_start();
    let (rest, array) = match l.strip_prefix("[[") {
        Some(r) => (r, true),
        None => (l.strip_prefix('[')?, false),
    };
    let (name, after) = rest.split_once(if array { "]]" } else { "]" })?;
    let after = after.trim_start();
    if !(after.is_empty() || after.starts_with('#')) {
        return None;
    }
    let name = name.trim();
    // A bare or dotted key (spaces around its dots), or a quoted one (anything inside); not a
    // row of values (`0.0, 1.0`).
    let key_like = !name.is_empty() && name.chars().all(|c| c.is_alphanumeric() || "_-. \"'".contains(c));
    key_like.then_some((name.trim_matches(|c| c == '"' || c == '\''), array))
}

/// The key a line assigns (`rms_rad_per_s = 0.02`, `"rms_rad_per_s" = 0.02`); `None` for a
/// header, a comment or a blank line.
fn key_of(line: &str) -> Option<&str> {
    let l = line.trim_start();
    if l.starts_with('[') || l.starts_with('#') {
        return None;
    }
    let (k, _) = l.split_once('=')?;
    Some(k.trim().trim_matches(|c| c == '"' || c == '\''))
}

/// The 1-based line of the header of the `k`-th (0-based) `[[section]]` entry.
fn find_nth_entry_line(text: &str, section: &str, k: usize) -> Option<usize> {
    top_lines(text).filter(|(_, l)| header_of(l) == Some((section, true))).nth(k).map(|(i, _)| i + 1)
}

/// `section.key` of the assignment on 1-based `line`; the table's name on a header line (a
/// duplicated table is reported there); empty otherwise.
fn key_at_line(text: &str, line: usize) -> String {
    let mut section = "";
    // The key of the last assignment: a line inside its value (a row of a multi-line array)
    // is that key's.
    let mut last = String::new();
    for (i, l) in top_lines(text) {
        if i + 1 > line {
            return last;
        }
        if let Some((name, _)) = header_of(l) {
            section = name;
            last.clear();
            if i + 1 == line {
                return name.to_owned();
            }
            continue;
        }
        last = key_of(l).map_or_else(String::new, |k| format!("{section}.{k}"));
        if i + 1 == line {
            return last;
        }
    }
    last
}

/// The 1-based line of `key = …` inside `[section]` (or the first `[[section]]` entry), if
/// found.
fn find_key_line(text: &str, section: &str, key: &str) -> Option<usize> {
    find_key_line_in(text, section, key, 0)
}

/// The 1-based line of `key = …` inside the `entry`-th (0-based) table named `section` (for
/// `[section]`, entry 0; for `[[section]]`, each entry in turn), if found.
fn find_key_line_in(text: &str, section: &str, key: &str, entry: usize) -> Option<usize> {
    let mut seen = 0;
    let mut in_section = false;
    for (i, line) in top_lines(text) {
        if let Some((name, _)) = header_of(line) {
            in_section = name == section && {
                seen += 1;
                seen == entry + 1
            };
        } else if in_section && key_of(line) == Some(key) {
            return Some(i + 1);
        }
    }
    None
}

impl RobotConfig {
    /// Read and check `path`.
    ///
    /// # Errors
    /// A missing file, a TOML syntax error, an unknown or missing key (with its line), or a
    /// value out of physical range (with its key and line).
    pub fn load(path: &Path) -> Result<Self, LogError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| LogError::Io { path: path.to_path_buf(), error: e })?;
        Self::parse(&text, path)
    }

    /// Parse and check the text of a `robot.toml` read from `path`.
    ///
    /// # Errors
    /// As [`RobotConfig::load`].
    pub fn parse(text: &str, path: &Path) -> Result<Self, LogError> {
        check_core_keys(text, path)?;
        let cfg: Self = toml::from_str(text).map_err(|e| toml_error(&e, text, path))?;
        let c = Check { path, text };
        cfg.validate(&c)?;
        cfg.params().validate().map_err(|e| core_error(e, &c))?;
        Ok(cfg)
    }

    /// The robot's geometry and its sensors' error models, the one value that the stream and
    /// both estimators read: each section's core part. A section left out keeps the core's
    /// defaults (its sensor is not in the log).
    pub fn params(&self) -> RobotParams {
        let d = RobotParams::default();
        RobotParams {
            // robot.toml splits the odometer: its geometry under [robot], its error under
            // [odometry]; `epsilon_m` is not a key.
            odometry: OdometryParams {
                axle_width_m: self.robot.map_or(d.odometry.axle_width_m, |r| r.axle_width_m),
                rel_error: self.odometry.map_or(d.odometry.rel_error, |o| o.relative_error),
                ..d.odometry
            },
            gyro: self.gyro.map_or(d.gyro, |g| g.params),
            accel: self.accelerometer.map_or(d.accel, |a| a.params),
            mag: self.magnetometer.map_or(d.mag, |m| m.params),
        }
    }

    /// The mounts' angles against their range.
    fn validate_mounts(&self, c: &Check<'_>) -> Result<(), LogError> {
        for (section, m) in [("imu_mount", self.imu_mount), ("magnetometer_mount", self.magnetometer_mount)] {
            if let Some(m) = m {
                c.within(section, "roll_rad", m.roll_rad, ranges::ANGLE_RAD)?;
                c.within(section, "pitch_rad", m.pitch_rad, ranges::ANGLE_RAD)?;
                c.within(section, "yaw_rad", m.yaw_rad, ranges::ANGLE_RAD)?;
            }
        }
        Ok(())
    }

    /// Every numeric key against its physical range (`docs/log-format.md` lists them): values
    /// that pass "finite and > 0" but no sensor or robot has (an accelerometer noise of 1e308,
    /// an axle of 1e-300 m) are errors too, since they drive the estimators to overflow.
    #[expect(clippy::too_many_lines, reason = "one range check per key, in the format's order")]
    fn validate(&self, c: &Check<'_>) -> Result<(), LogError> {
        use ranges as r;
        if let Some(x) = &self.robot {
            c.within("robot", "wheel_radius_m", x.wheel_radius_m, r::WHEEL_RADIUS_M)?;
            c.within("robot", "axle_width_m", x.axle_width_m, r::AXLE_WIDTH_M)?;
            c.within("robot", "ticks_per_turn", x.ticks_per_turn, r::TICKS_PER_TURN)?;
            if let Some(b) = x.counter_bits
                && ![16, 32, 64].contains(&b)
            {
                return Err(c.err("robot", "counter_bits", format!("{b} is not 16, 32 or 64")));
            }
            if let Some(v) = x.max_wheel_speed_m_per_s {
                c.within("robot", "max_wheel_speed_m_per_s", v, r::WHEEL_SPEED_M_PER_S)?;
            }
            if let Some(v) = x.wheel_radius_left_m {
                c.within("robot", "wheel_radius_left_m", v, r::WHEEL_RADIUS_M)?;
            }
            if let Some(v) = x.wheel_radius_right_m {
                c.within("robot", "wheel_radius_right_m", v, r::WHEEL_RADIUS_M)?;
            }
        }
        if let Some(o) = &self.odometry {
            if !(0.0..1.0).contains(&o.relative_error) {
                return Err(c.err(
                    "odometry",
                    "relative_error",
                    format!("{} is out of range: must be ≥ 0 and < 1", o.relative_error),
                ));
            }
            let max = f64::from(u32::try_from(locfuse_core::odometry::MAX_SPEED_WINDOW).unwrap_or(32));
            c.within("odometry", "speed_window", f64::from(o.speed_window.unwrap_or(3)), (1.0, max))?;
            c.within("odometry", "right_scale", o.right_scale.unwrap_or(1.0), (0.5, 2.0))?;
            c.within(
                "odometry",
                "slip_correlation_s",
                o.slip_correlation_s.unwrap_or(0.0),
                r::SLIP_CORRELATION_S,
            )?;
        }
        if let Some(g) = &self.gyro {
            let p = &g.params;
            c.within("gyro", "rms_rad_per_s", p.rms_rad_per_s, r::GYRO_RMS_RAD_PER_S)?;
            for b in g.bias_rad_per_s.unwrap_or_default() {
                c.within("gyro", "bias_rad_per_s", b, r::GYRO_BIAS_RAD_PER_S)?;
            }
            c.within("gyro", "rest_calibration_s", g.rest_calibration_s.unwrap_or(0.0), r::DURATION_S)?;
            if let Some(v) = g.range_rad_per_s {
                c.within("gyro", "range_rad_per_s", v, r::GYRO_RANGE_RAD_PER_S)?;
            }
            c.within("gyro", "bias_rms_rad_per_s", p.bias_rms_rad_per_s, r::GYRO_BIAS_RMS_RAD_PER_S)?;
            let walk = p.bias_walk_rad_per_s_per_sqrt_s;
            c.within("gyro", "bias_walk_rad_per_s_per_sqrt_s", walk, r::GYRO_BIAS_WALK)?;
            c.within("gyro", "scale_error_rms", p.scale_rms, r::GYRO_SCALE_RMS)?;
        }
        if let Some(a) = &self.accelerometer {
            let p = &a.params;
            c.within("accelerometer", "rms_m_per_s2", p.rms_m_per_s2, r::ACCEL_RMS_M_PER_S2)?;
            let bound = p.own_accel_bound_m_per_s2;
            c.within("accelerometer", "own_accel_bound_m_per_s2", bound, r::OWN_ACCEL_M_PER_S2)?;
            c.within("accelerometer", "gravity_m_per_s2", p.gravity_m_per_s2, r::GRAVITY_M_PER_S2)?;
        }
        if let Some(m) = &self.magnetometer {
            let p = &m.params;
            c.within("magnetometer", "rms_ut", p.rms_ut, r::MAG_RMS_UT)?;
            if let Some(v) = p.inclination_rad {
                let half = std::f64::consts::FRAC_PI_2;
                c.within("magnetometer", "inclination_rad", v, (-half, half))?;
            }
            c.within("magnetometer", "declination_rad", p.declination_rad, r::ANGLE_RAD)?;
            if let Some(v) = p.field_ut {
                c.within("magnetometer", "field_ut", v, r::FIELD_UT)?;
            }
            for h in m.hard_iron_ut.unwrap_or_default() {
                c.within("magnetometer", "hard_iron_ut", h, (-limits::MAG_UT, limits::MAG_UT))?;
            }
            if let Some(s) = m.soft_iron {
                for v in s.iter().flatten() {
                    c.within("magnetometer", "soft_iron", *v, (-100.0, 100.0))?;
                }
                let det = nalgebra::Matrix3::from_fn(|i, j| s[i][j]).determinant();
                if det.abs() < 1e-6 {
                    return Err(c.err(
                        "magnetometer",
                        "soft_iron",
                        format!("the matrix is singular (determinant {det:e})"),
                    ));
                }
            }
        }
        if let Some(l) = &self.landmarks {
            c.within("landmarks", "position_rms_m", l.position_rms_m, r::FIX_RMS_M)?;
            c.within("landmarks", "heading_rms_rad", l.heading_rms_rad, r::FIX_RMS_RAD)?;
        }
        if let Some(cam) = &self.camera {
            validate_camera(cam, c)?;
        }
        let mut ids = std::collections::BTreeMap::new();
        for (k, m) in self.marks.iter().enumerate() {
            c.within_entry("marks", k, "x_m", m.x_m, r::WORLD_M)?;
            c.within_entry("marks", k, "y_m", m.y_m, r::WORLD_M)?;
            c.within_entry("marks", k, "yaw_rad", m.yaw_rad, ranges::ANGLE_RAD)?;
            if let Some(first) = ids.insert(m.id, k) {
                return Err(LogError::Config {
                    path: c.path.to_path_buf(),
                    line: find_nth_entry_line(c.text, "marks", k),
                    key: "marks.id".into(),
                    reason: format!(
                        "mark id {} appears twice (entries {} and {} of [[marks]]); every mark needs its own id",
                        m.id,
                        first + 1,
                        k + 1
                    ),
                });
            }
        }
        self.validate_mounts(c)?;
        if let Some(o) = &self.time_offsets {
            for (k, v) in [
                ("odometry_s", o.odometry_s),
                ("imu_s", o.imu_s),
                ("magnetometer_s", o.magnetometer_s),
                ("landmarks_s", o.landmarks_s),
            ] {
                c.within("time_offsets", k, v.unwrap_or(0.0), (-1e6, 1e6))?;
            }
        }
        let i = &self.initial;
        for (k, v) in [("x_m", i.x_m), ("y_m", i.y_m), ("z_m", i.z_m)] {
            c.within("initial", k, v, r::WORLD_M)?;
        }
        for (k, v) in [("roll_rad", i.roll_rad), ("pitch_rad", i.pitch_rad), ("yaw_rad", i.yaw_rad)] {
            c.within("initial", k, v, r::ANGLE_RAD)?;
        }
        c.within("initial", "position_rms_m", i.position_rms_m, r::INITIAL_RMS_M)?;
        c.within("initial", "roll_pitch_rms_rad", i.roll_pitch_rms_rad, r::INITIAL_RMS_RAD)?;
        c.within("initial", "yaw_rms_rad", i.yaw_rms_rad, r::INITIAL_RMS_RAD)?;
        Ok(())
    }

    /// The TOML text.
    ///
    /// # Errors
    /// Never for a valid config (serialisation of plain numbers).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const INITIAL: &str =
        "[initial]\nx_m = 0.0\ny_m = 0.0\nz_m = 0.0\nroll_rad = 0.0\npitch_rad = 0.0\nyaw_rad = 0.0\n";

    fn parse(text: &str) -> Result<RobotConfig, String> {
        RobotConfig::parse(text, Path::new("robot.toml")).map_err(|e| e.to_string())
    }

    /// Every key that reaches the core, none at its default.
    const EVERY_KEY: &str = "[robot]\nwheel_radius_m = 0.03\naxle_width_m = 0.061\nticks_per_turn = 2048\n\
        [odometry]\nrelative_error = 0.031\n\
        [gyro]\nrms_rad_per_s = 0.02\nbias_rms_rad_per_s = 0.004\nbias_walk_rad_per_s_per_sqrt_s = 2e-5\n\
        scale_error_rms = 0.015\nbias_rad_per_s = [0.001, -0.002, 0.003]\n\
        [accelerometer]\nrms_m_per_s2 = 0.2\nown_accel_bound_m_per_s2 = 0.7\ngravity_m_per_s2 = 9.80665\n\
        weight_by_norm = false\n\
        [magnetometer]\nrms_ut = 1.5\ninclination_rad = 1.1\ndeclination_rad = 0.05\nfield_ut = 48.5\n\
        hard_iron_ut = [1.0, 2.0, 3.0]\n";

    #[test]
    fn every_key_reads_into_the_core_parameters() {
        let cfg = parse(&format!("{EVERY_KEY}{INITIAL}")).unwrap();
        let want = RobotParams {
            odometry: OdometryParams { axle_width_m: 0.061, rel_error: 0.031, epsilon_m: 1e-9 },
            gyro: GyroParams {
                rms_rad_per_s: 0.02,
                bias_rms_rad_per_s: 0.004,
                bias_walk_rad_per_s_per_sqrt_s: 2e-5,
                scale_rms: 0.015,
            },
            accel: AccelParams {
                rms_m_per_s2: 0.2,
                own_accel_bound_m_per_s2: 0.7,
                gravity_m_per_s2: 9.80665,
            },
            mag: MagParams {
                rms_ut: 1.5,
                declination_rad: 0.05,
                field_ut: Some(48.5),
                inclination_rad: Some(1.1),
            },
        };
        assert_eq!(cfg.params(), want);
        // The file's own keys beside them.
        assert_eq!(cfg.gyro.unwrap().bias_rad_per_s, Some([0.001, -0.002, 0.003]));
        assert_eq!(cfg.accelerometer.unwrap().weight_by_norm, Some(false));
        assert_eq!(cfg.magnetometer.unwrap().hard_iron_ut, Some([1.0, 2.0, 3.0]));
        // Written and read again: the same.
        let again = parse(&cfg.to_toml().unwrap()).unwrap();
        assert_eq!(again, cfg);
    }

    #[test]
    fn left_out_sections_and_optional_keys_take_the_core_defaults() {
        assert_eq!(parse(INITIAL).unwrap().params(), RobotParams::default());
        let text = format!(
            "[gyro]\nrms_rad_per_s = 0.02\n[accelerometer]\nrms_m_per_s2 = 0.2\n\
             [magnetometer]\nrms_ut = 1.5\ninclination_rad = 1.1\ndeclination_rad = 0.0\n{INITIAL}"
        );
        let p = parse(&text).unwrap().params();
        assert_eq!(
            p.gyro,
            GyroParams {
                rms_rad_per_s: 0.02,
                bias_rms_rad_per_s: 0.0,
                bias_walk_rad_per_s_per_sqrt_s: 0.0,
                scale_rms: 0.0
            }
        );
        assert_eq!(
            p.accel,
            AccelParams { rms_m_per_s2: 0.2, own_accel_bound_m_per_s2: 0.5, gravity_m_per_s2: 9.81 }
        );
        assert_eq!(p.mag.field_ut, None);
        assert_eq!(p.odometry, OdometryParams { axle_width_m: 0.053, rel_error: 0.027, epsilon_m: 1e-9 });
    }

    #[test]
    fn bad_keys_are_errors_naming_file_key_and_line() {
        let cases = [
            // An unknown key beside the core's.
            (
                "[gyro]\nrms_rad_per_s = 0.02\nbias_rms = 0.1\n",
                "robot.toml:3: key `gyro.bias_rms`: unknown field `bias_rms`",
            ),
            // A wrong type in a core key.
            (
                "[accelerometer]\nrms_m_per_s2 = 0.2\ngravity_m_per_s2 = \"g\"\n",
                "robot.toml:3: key `accelerometer.gravity_m_per_s2`: invalid type",
            ),
            // A negative RMS.
            (
                "[gyro]\nrms_rad_per_s = -0.02\n",
                "robot.toml:2: key `gyro.rms_rad_per_s`: -0.02 is out of range",
            ),
            // Gravity within the file's range (a negative one, 1 in g, and 1e300, with which
            // every accelerometer sample was gated).
            (
                "[accelerometer]\nrms_m_per_s2 = 0.2\ngravity_m_per_s2 = -9.81\n",
                "robot.toml:3: key `accelerometer.gravity_m_per_s2`: -9.81 is out of range",
            ),
            (
                "[accelerometer]\nrms_m_per_s2 = 0.2\ngravity_m_per_s2 = 1.0\n",
                "robot.toml:3: key `accelerometer.gravity_m_per_s2`: 1 is out of range",
            ),
            (
                "[accelerometer]\nrms_m_per_s2 = 0.2\ngravity_m_per_s2 = 1e300\n",
                "robot.toml:3: key `accelerometer.gravity_m_per_s2`: 1e300 is out of range",
            ),
            // A key the file requires.
            (
                "[magnetometer]\nrms_ut = 1.5\ndeclination_rad = 0.0\n",
                "robot.toml:1: key `magnetometer.inclination_rad`: missing field `inclination_rad`",
            ),
            // A comment after a section header (the docs' own style), a quoted key, a
            // duplicated table: the line and key as without them (they named no line, or the
            // key `gyro] # x.range_rad_per_sx`).
            (
                "[gyro]   # the IMU's\nrms_rad_per_s = -0.02\n",
                "robot.toml:2: key `gyro.rms_rad_per_s`: -0.02 is out of range",
            ),
            (
                "[gyro] # x\nrms_rad_per_s = 0.02\nrange_rad_per_sx = 1.0\n",
                "robot.toml:3: key `gyro.range_rad_per_sx`: unknown field `range_rad_per_sx`",
            ),
            (
                "[gyro]\n\"rms_rad_per_s\" = -0.02\n",
                "robot.toml:2: key `gyro.rms_rad_per_s`: -0.02 is out of range",
            ),
            (
                "[gyro]\nrms_rad_per_s = 0.02\n[gyro]\nrms_rad_per_s = 0.02\n",
                "robot.toml:3: key `gyro`: duplicate key",
            ),
            // A multi-line array: its rows are not headers (`[0.0, 1.0, "x"],` was the table
            // `0.0, 1.0, "x`), an error inside it is the array's, and a key after it is found.
            (
                "[magnetometer]\nrms_ut = 1.5\ninclination_rad = 1.0\ndeclination_rad = 0.0\nsoft_iron = [\n  [1.0, 0.0, 0.0],\n  [0.0, 1.0, \"x\"],\n  [0.0, 0.0, 1.0],\n]\n",
                "robot.toml:7: key `magnetometer.soft_iron`: invalid type",
            ),
            (
                "[magnetometer]\nrms_ut = 1.5\ninclination_rad = 1.0\ndeclination_rad = 0.0\nsoft_iron = [\n  [1.0, 0.0, 0.0],\n  [0.0, 1.0, 0.0],\n  [0.0, 0.0, 1.0],\n]\nrms_utx = 3\n",
                "robot.toml:10: key `magnetometer.rms_utx`: unknown field `rms_utx`",
            ),
        ];
        for (section, want) in cases {
            let err = parse(&format!("{section}{INITIAL}")).unwrap_err();
            assert!(err.starts_with(want), "{err}\nwanted: {want}");
        }
        // A value of the fourth of four [[marks]]: at its own line, named by its entry (it was
        // named at the first entry's line).
        let mark = |id: u32, x: &str| {
            format!("[[marks]]   # mark {id}\nid = {id}\nx_m = {x}\ny_m = 0.0\nyaw_rad = 0.0\n")
        };
        let text =
            format!("{}{}{}{}{INITIAL}", mark(1, "0.0"), mark(2, "1.0"), mark(3, "2.0"), mark(4, "nan"));
        let err = parse(&text).unwrap_err();
        assert!(err.starts_with("robot.toml:18: key `marks[3].x_m`: NaN is out of range"), "{err}");
    }

    #[test]
    fn the_core_keys_are_the_serde_names() {
        assert_eq!(
            serde_keys::<GyroParams>(),
            ["rms_rad_per_s", "bias_rms_rad_per_s", "bias_walk_rad_per_s_per_sqrt_s", "scale_error_rms"]
        );
        assert!(serde_keys::<f64>().is_empty());
    }
}
