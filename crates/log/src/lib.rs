//! The log directory (format v1, `docs/log-format.md`): `robot.toml` and one CSV file per
//! sensor, read as one stream merged by time without loading any file whole.

pub mod csvfile;
pub mod input;
pub mod robot;
pub mod tum;
pub mod write;

use std::collections::BinaryHeap;
use std::path::{Path, PathBuf};

use locfuse_core::camera::ImageDetection;
use locfuse_core::landmark::{CameraParams, Detection, LandmarkError, LandmarkFix, Mark, fix_from_detection};
use locfuse_core::odometry::TickCounter;
use locfuse_core::{Measurement, SensorKind, SensorSet, Short};
use nalgebra::Vector3;

pub use csvfile::{CsvFile, Row};
pub use robot::RobotConfig;
pub use tum::PoseSample;

/// Anything wrong with a log directory, naming the file and where in it.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why. Not the error's `source`: the message says it already, and a chain printed
        /// with its sources (`{:#}`) said it twice.
        error: std::io::Error,
    },
    /// `robot.toml` is malformed or a value is out of range.
    #[error("{}{}: {}{reason}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default(), if key.is_empty() { String::new() } else { format!("key `{key}`: ") })]
    Config {
        /// The file.
        path: PathBuf,
        /// 1-based line, where known.
        line: Option<usize>,
        /// `section.key`, where known.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// A field of a CSV row is wrong.
    #[error("{}:{line}: column `{column}`: {reason}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// Column name.
        column: String,
        /// What is wrong.
        reason: String,
    },
    /// A path is not what it should be (missing, a directory where a file is expected, …).
    #[error("{}: {reason}", path.display())]
    Path {
        /// The path.
        path: PathBuf,
        /// What is wrong, in words.
        reason: String,
    },
    /// A CSV row or the file as a whole is wrong.
    #[error("{}:{line}: {reason}", path.display())]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What is wrong.
        reason: String,
    },
}

/// A measurement with its stamp (ns) and where it came from: `(source, line)`.
pub type Located = (i64, Measurement, (usize, u64));

/// The sensor files of a log directory.
pub const SENSOR_FILES: [(&str, SensorKind); 5] = [
    ("odometry.csv", SensorKind::Odometry),
    ("imu.csv", SensorKind::Gyro),
    ("magnetometer.csv", SensorKind::Mag),
    ("landmarks.csv", SensorKind::Landmarks),
    ("markers.csv", SensorKind::Landmarks),
];

/// Column sets accepted per file (the first is what the simulator writes).
pub mod columns {
    /// `odometry.csv`, cumulative distances (m).
    pub const ODOMETRY_M: &[&str] = &["t", "left", "right"];
    /// `odometry.csv`, cumulative encoder counts.
    pub const ODOMETRY_TICKS: &[&str] = &["t", "ticks_left", "ticks_right"];
    /// `imu.csv`.
    pub const IMU: &[&str] = &["t", "gx", "gy", "gz", "ax", "ay", "az"];
    /// `magnetometer.csv`.
    pub const MAG: &[&str] = &["t", "mx", "my", "mz"];
    /// `landmarks.csv`.
    pub const LANDMARKS: &[&str] = &["t", "x", "y", "yaw"];
    /// `markers.csv`.
    pub const MARKERS: &[&str] = &["t", "id", "u", "v", "psi"];
    /// `markers.csv` as `locfuse detect` writes it: with the black square's corners (px), from
    /// the printed tag's top-left clockwise.
    pub const MARKERS_CORNERS: &[&str] = &MARKER_COLUMNS;
    /// [`MARKERS_CORNERS`] as an array.
    pub const MARKER_COLUMNS: [&str; 13] =
        ["t", "id", "u", "v", "psi", "u0", "v0", "u1", "v1", "u2", "v2", "u3", "v3"];
    /// `ground_truth.csv`, full pose.
    pub const TRUTH: &[&str] = &["t", "x", "y", "z", "roll", "pitch", "yaw"];
    /// `ground_truth.csv`, position only (a GNSS reference; `locfuse eval --fit-2d`).
    pub const TRUTH_POSITION: &[&str] = &["t", "x", "y", "z"];
    /// `ground_truth.csv`, attitude only.
    pub const TRUTH_ATTITUDE: &[&str] = &["t", "roll", "pitch", "yaw"];
    /// Estimates written by `locfuse fuse`.
    pub const ESTIMATE: &[&str] = &[
        "t",
        "x",
        "y",
        "z",
        "roll",
        "pitch",
        "yaw",
        "mse_x",
        "mse_y",
        "mse_z",
        "mse_roll",
        "mse_pitch",
        "mse_yaw",
    ];
}

/// Physical plausibility limits of readings (beyond them a value is an error, not a sample).
pub mod limits {
    /// |specific force| per axis: 100 g (m/s²).
    pub const ACCEL_M_PER_S2: f64 = 100.0 * 9.806_65;
    /// |rate| per axis (rad/s): 100 rad/s ≈ 5700 °/s.
    pub const GYRO_RAD_PER_S: f64 = 100.0;
    /// |field| per axis (µT): 5 mT, a hundred times the Earth field.
    pub const MAG_UT: f64 = 5000.0;
    /// |angle| of a landmark fix's heading or a detection's image angle (rad): 100 rad, about
    /// 16 turns; beyond it an angle is not one in radians (and would lose its precision).
    pub const ANGLE_RAD: f64 = 100.0;
    /// |coordinate| of a position compared by `eval` (m): a million kilometres, beyond any map
    /// (Earth-centred coordinates reach 6.4e6 m); the squares of errors within it cannot
    /// overflow, so a metric that did would be a position in other units or a corrupt value.
    pub const POSITION_M: f64 = 1e9;
}

/// Why the position coordinate `c` (m) is not one, if it is beyond [`limits::POSITION_M`].
pub fn implausible_position(c: f64) -> Option<String> {
    let lim = limits::POSITION_M;
    (c.abs() > lim).then(|| format!("{} m is beyond ±{lim:e} m (positions are in metres)", Short(c)))
}

/// The angle `v` (rad) of column `index` of the row at `at`, if within [`limits::ANGLE_RAD`].
///
/// # Errors
/// `v` is beyond it: not an angle in radians (an error naming the row and the column).
pub fn plausible_angle(v: f64, index: usize, at: &dyn RowPlace) -> Result<f64, LogError> {
    if v.abs() > limits::ANGLE_RAD {
        let lim = limits::ANGLE_RAD;
        return Err(
            at.field_error(index, format!("{} rad is beyond ±{lim} rad (angles are in radians)", Short(v)))
        );
    }
    Ok(v)
}

/// Cumulative wheel distances (m) from the encoder counts of a row, `(k_left, k_right)` metres
/// per count:
/// whole numbers that f64 holds exactly and alone (|n| < 2^53), unwrapped by the counters.
fn tick_distances(
    v: &[f64],
    (k_left, k_right): (f64, f64),
    counters: &mut (TickCounter, TickCounter),
    file: &dyn RowPlace,
    warnings: &mut Vec<String>,
) -> Result<(f64, f64), LogError> {
    let count = |j: usize, c: &mut TickCounter, k: f64| -> Result<f64, LogError> {
        let x = v[j];
        if x.fract() != 0.0 {
            return Err(file.field_error(j + 1, format!("{} is not a whole encoder count", Short(x))));
        }
        if x.abs() >= 9_007_199_254_740_992.0 {
            // Read through f64, whose whole numbers are exact below 2^53 only: 2^53 itself is
            // also what 2^53 + 1 reads as, so the value shown might not be the file's.
            let reason = "a count of ±2^53 (9007199254740992) or beyond; the largest read exactly is 2^53 − 1 (a 64-bit counter that started near its end, or stepped back past 0 unsigned)";
            return Err(file.field_error(j + 1, reason.into()));
        }
        #[expect(clippy::cast_possible_truncation, reason = "a whole number below 2^53 in size")]
        let n = c.unwrap(x as i64).map_err(|e| file.field_error(j + 1, e.to_string()))?;
        Ok(n as f64 * k)
    };
    let wraps = counters.0.wraps() + counters.1.wraps();
    let d = (count(0, &mut counters.0, k_left)?, count(1, &mut counters.1, k_right)?);
    // The first wrap of each counter is told; 16-bit counters wrap all the time.
    if counters.0.wraps() + counters.1.wraps() > wraps && wraps < 2 {
        warnings.push(format!(
            "{}:{}: an encoder counter wrapped at t = {} s (unwrapped)",
            file.path().display(),
            file.line(),
            locfuse_core::estimator::Secs(file.last_stamp().unwrap_or_default())
        ));
    }
    Ok(d)
}

/// The stamp `t_nanos` of the row at `at` on the common clock: plus its file's `[time_offsets]`
/// entry (`offset_nanos`).
///
/// # Errors
/// The sum beyond the range of stamps (±9.2·10⁹ s), naming the row's `t`.
pub fn offset_stamp(t_nanos: i64, offset_nanos: i64, at: &dyn RowPlace) -> Result<i64, LogError> {
    t_nanos.checked_add(offset_nanos).ok_or_else(|| {
        at.field_error(
            0,
            format!(
                "{} s plus its [time_offsets] entry, {} s, is beyond the range of stamps (±9.2e9 s)",
                locfuse_core::estimator::Secs(t_nanos),
                locfuse_core::estimator::Secs(offset_nanos)
            ),
        )
    })
}

/// The log directory `dir` checked to be one, and its robot description (`robot`, or
/// `dir/robot.toml`) read: the path and the configuration.
///
/// # Errors
/// `dir` is not a directory, the robot description is missing or invalid.
pub fn load_robot(dir: &Path, robot: Option<&Path>) -> Result<(PathBuf, RobotConfig), LogError> {
    if !dir.is_dir() {
        let reason = if dir.exists() { "is not a directory" } else { "the log directory does not exist" };
        return Err(LogError::Path { path: dir.to_path_buf(), reason: reason.into() });
    }
    let robot_path = robot.map_or_else(|| dir.join("robot.toml"), Path::to_path_buf);
    if !robot_path.exists() {
        return Err(LogError::Config {
            path: robot_path,
            line: None,
            key: String::new(),
            reason: "missing: every log directory needs a robot.toml".into(),
        });
    }
    let robot = RobotConfig::load(&robot_path)?;
    Ok((robot_path, robot))
}

/// One source file and its next sample.
struct Source {
    file: CsvFile,
    kind: Kind,
    next: Option<(i64, Measurement, u64)>,
    /// The row `next` was made from, as read (for [`LogDir::next_raw`]).
    raw: Option<Row>,
    /// Order among sources for equal stamps.
    rank: usize,
    /// `[time_offsets]` of this file (ns), added to every stamp.
    offset_nanos: i64,
}

/// What a row of a sensor file is, by its file and header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `odometry.csv` with distances (m).
    OdometryM,
    /// `odometry.csv` with encoder counts.
    OdometryTicks,
    /// `imu.csv`.
    Imu,
    /// `magnetometer.csv`.
    Mag,
    /// `landmarks.csv`.
    Landmarks,
    /// `markers.csv` (with or without the corners).
    Markers,
}

/// A header a sensor file may have and what its rows are.
pub type ColumnSet = (&'static [&'static str], Kind);

/// A row as read by [`LogDir::next_raw`]: its file's stem, the file's header, the row.
pub type RawRow = (&'static str, Vec<String>, Row);

/// The sensor files by their stem (`imu` for `imu.csv`, the name a live line starts with), with
/// their accepted headers and what each makes a row (the first header is the default).
pub const FILE_KINDS: [(&str, &[ColumnSet]); 5] = [
    ("odometry", &[(columns::ODOMETRY_M, Kind::OdometryM), (columns::ODOMETRY_TICKS, Kind::OdometryTicks)]),
    ("imu", &[(columns::IMU, Kind::Imu)]),
    ("magnetometer", &[(columns::MAG, Kind::Mag)]),
    ("landmarks", &[(columns::LANDMARKS, Kind::Landmarks)]),
    ("markers", &[(columns::MARKERS, Kind::Markers), (columns::MARKERS_CORNERS, Kind::Markers)]),
];

/// Where a row came from, for its errors: a line of a CSV file or of the live stream.
pub trait RowPlace {
    /// The file (`stdin` for the live stream).
    fn path(&self) -> &Path;
    /// The 1-based line.
    fn line(&self) -> u64;
    /// The stamp of the row (ns), as read.
    fn last_stamp(&self) -> Option<i64>;
    /// An error about the row.
    fn row_error(&self, reason: String) -> LogError;
    /// An error about column `index` of the row (0: `t`).
    fn field_error(&self, index: usize, reason: String) -> LogError;
}

impl RowPlace for CsvFile {
    fn path(&self) -> &Path {
        CsvFile::path(self)
    }
    fn line(&self) -> u64 {
        CsvFile::line(self)
    }
    fn last_stamp(&self) -> Option<i64> {
        CsvFile::last_stamp(self)
    }
    fn row_error(&self, reason: String) -> LogError {
        CsvFile::row_error(self, reason)
    }
    fn field_error(&self, index: usize, reason: String) -> LogError {
        CsvFile::field_error(self, index, reason)
    }
}

/// A heap entry: the earliest stamp first, then the source rank.
#[derive(PartialEq, Eq)]
struct Next(i64, usize, usize);
impl Ord for Next {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (o.0, o.1).cmp(&(self.0, self.1))
    }
}
impl PartialOrd for Next {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}

/// How `markers.csv` rows become measurements.
#[derive(Clone, Copy, Debug)]
enum MarkerModel {
    /// The paper's Eqs. (26)–(31): a fix right away.
    Abstract(CameraParams),
    /// Image pixels of the pinhole camera: a sighting, which the stream turns into a fix.
    Pinhole,
}

/// A log directory opened for streaming.
pub struct LogDir {
    /// The directory.
    pub dir: PathBuf,
    /// `robot.toml`.
    pub robot: RobotConfig,
    /// The sensors with a file in the directory.
    pub present: SensorSet,
    sources: Vec<Source>,
    heap: BinaryHeap<Next>,
    /// Rows into measurements.
    pub conv: Converter,
}

/// Turns rows of the sensor files into measurements with `robot.toml`'s calibrations and
/// mounts; the log directory's reader and the live stream's share it.
pub struct Converter {
    marks: Vec<Mark>,
    camera: Option<MarkerModel>,
    /// The left and right encoder counters of `ticks_left`/`ticks_right`, unwrapped.
    counters: (TickCounter, TickCounter),
    /// Detections whose id is not in the map, and why (the first few).
    pub rejected_markers: u64,
    /// Warnings of the reader with file and line: the first few unknown mark ids, the first
    /// wrap of each encoder counter.
    pub marker_warnings: Vec<String>,
    /// `[imu_mount]`: rotates gyro and accelerometer samples into the body.
    body_from_imu: nalgebra::Matrix3<f64>,
    /// `[magnetometer_mount]` (default: the IMU's): rotates field samples into the body.
    body_from_mag: nalgebra::Matrix3<f64>,
}

impl Converter {
    /// The converter of `robot` (read from `robot_path`, for its errors).
    ///
    /// # Errors
    /// `[robot] counter_bits` out of range.
    pub fn new(robot: &RobotConfig, robot_path: &Path) -> Result<Self, LogError> {
        let bits = robot.robot.and_then(|r| r.counter_bits).unwrap_or(32);
        let counter = TickCounter::new(bits).map_err(|e| LogError::Config {
            path: robot_path.to_path_buf(),
            line: None,
            key: "robot.counter_bits".into(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            marks: robot
                .marks
                .iter()
                .map(|m| Mark { id: m.id, x_m: m.x_m, y_m: m.y_m, yaw_rad: m.yaw_rad })
                .collect(),
            camera: robot.camera.map(|c| match c.abstract_model() {
                Some(a) => MarkerModel::Abstract(a),
                None => MarkerModel::Pinhole,
            }),
            counters: (counter, counter),
            rejected_markers: 0,
            marker_warnings: Vec::new(),
            body_from_imu: robot.body_from_imu(),
            body_from_mag: robot.body_from_magnetometer(),
        })
    }

    /// The measurement of a row of `kind` (the values after `t`), with `robot.toml`'s
    /// calibrations (per-wheel radii and `[odometry] right_scale`, `[magnetometer]` hard and
    /// soft iron) and mounts (`[imu_mount]`, `[magnetometer_mount]`: sensor axes into the body);
    /// `None` for a detection of a mark that is not in the map (counted and warned about).
    ///
    /// # Errors
    /// A value beyond its physical limit, a section of `robot.toml` the row needs, an encoder
    /// count that is not whole; each naming `at`'s file, line and column.
    #[expect(clippy::too_many_lines, reason = "one conversion per file kind, with its checks")]
    pub fn convert(
        &mut self,
        robot: &RobotConfig,
        kind: Kind,
        v: &[f64; csvfile::MAX_COLUMNS],
        at: &dyn RowPlace,
    ) -> Result<Option<Measurement>, LogError> {
        let right_scale = robot.odometry.and_then(|o| o.right_scale).unwrap_or(1.0);
        Ok(Some(match kind {
            Kind::OdometryM => Measurement::Odometry { left_m: v[0], right_m: v[1] * right_scale },
            Kind::OdometryTicks => {
                let r =
                    robot.robot.ok_or_else(|| at.row_error("[robot] is needed for encoder counts".into()))?;
                let (kl, kr) = r.metres_per_tick();
                let (l, r) = tick_distances(
                    v,
                    (kl, kr * right_scale),
                    &mut self.counters,
                    at,
                    &mut self.marker_warnings,
                )?;
                Measurement::Odometry { left_m: l, right_m: r }
            }
            Kind::Imu => {
                for (j, (lim, unit)) in [
                    (0, (limits::GYRO_RAD_PER_S, "rad/s")),
                    (1, (limits::GYRO_RAD_PER_S, "rad/s")),
                    (2, (limits::GYRO_RAD_PER_S, "rad/s")),
                    (3, (limits::ACCEL_M_PER_S2, "m/s²")),
                    (4, (limits::ACCEL_M_PER_S2, "m/s²")),
                    (5, (limits::ACCEL_M_PER_S2, "m/s²")),
                ] {
                    if v[j].abs() > lim {
                        let reason =
                            format!("{} {unit} is beyond the physical limit ±{lim} {unit}", Short(v[j]));
                        return Err(at.field_error(j + 1, reason));
                    }
                }
                let (gyro_imu, accel_imu) = (Vector3::new(v[0], v[1], v[2]), Vector3::new(v[3], v[4], v[5]));
                Measurement::Imu {
                    gyro_rad_per_s: Some(self.body_from_imu * gyro_imu),
                    accel_m_per_s2: Some(self.body_from_imu * accel_imu),
                }
            }
            Kind::Mag => {
                for (j, b) in v.iter().take(3).enumerate() {
                    if b.abs() > limits::MAG_UT {
                        let reason =
                            format!("{} µT is beyond the physical limit ±{} µT", Short(*b), limits::MAG_UT);
                        return Err(at.field_error(j + 1, reason));
                    }
                }
                // Calibrated in the sensor frame ([magnetometer] hard/soft iron), then turned
                // into the body ([magnetometer_mount]).
                let raw = Vector3::new(v[0], v[1], v[2]);
                let field_ut = robot.magnetometer.map_or(raw, |c| c.calibrate(raw));
                Measurement::Mag { field_ut: self.body_from_mag * field_ut }
            }
            Kind::Landmarks => {
                let l = robot.landmarks.ok_or_else(|| at.row_error("[landmarks] is needed".into()))?;
                let (p2, h2) = (l.position_rms_m * l.position_rms_m, l.heading_rms_rad * l.heading_rms_rad);
                Measurement::Landmark(LandmarkFix {
                    x_m: v[0],
                    y_m: v[1],
                    yaw_rad: plausible_angle(v[2], 3, at)?,
                    mse_x_m2: p2,
                    mse_y_m2: p2,
                    mse_yaw_rad2: h2,
                })
            }
            Kind::Markers => {
                let id = v[0];
                if id.fract() != 0.0 || !(0.0..=f64::from(u32::MAX)).contains(&id) {
                    let max = u32::MAX;
                    return Err(
                        at.field_error(1, format!("{id} is not a mark id (a whole number from 0 to {max})"))
                    );
                }
                #[expect(
                    clippy::cast_possible_truncation,
                    clippy::cast_sign_loss,
                    reason = "checked to be a whole number in range"
                )]
                let det = Detection {
                    id: id as u32,
                    u_px: v[1],
                    v_px: v[2],
                    psi_rad: plausible_angle(v[3], 4, at)?,
                };
                let cam = self.camera.ok_or_else(|| at.row_error("[camera] is needed".into()))?;
                let m = match cam {
                    MarkerModel::Abstract(cam) => {
                        fix_from_detection(&det, &self.marks, &cam).map(Measurement::Landmark)
                    }
                    // The stream turns it into a fix with the estimator's tilt.
                    MarkerModel::Pinhole => self
                        .marks
                        .iter()
                        .find(|m| m.id == det.id)
                        .map(|&mark| Measurement::Sighting {
                            mark,
                            detection: ImageDetection {
                                id: det.id,
                                u_px: det.u_px,
                                v_px: det.v_px,
                                psi_rad: det.psi_rad,
                            },
                        })
                        .ok_or(LandmarkError::UnknownMark(det.id)),
                };
                match m {
                    Ok(m) => m,
                    Err(e) => {
                        self.rejected_markers += 1;
                        if self.rejected_markers <= 5 {
                            let w = format!("{}:{}: {e}; detection skipped", at.path().display(), at.line());
                            self.marker_warnings.push(w);
                        }
                        return Ok(None);
                    }
                }
            }
        }))
    }
}

/// The sections of `robot` (read from `robot_path`) that the sensor files of `dir` among `wanted`
/// need: `[odometry]` and `[robot]` for `odometry.csv`, `[gyro]` and `[accelerometer]` for
/// `imu.csv`, `[magnetometer]`, `[landmarks]` for `landmarks.csv`, `[camera]` and `[[marks]]` for
/// `markers.csv` (what `fuse` reads; `check` holds a log to the same).
///
/// # Errors
/// The first section missing, naming the file that needs it.
pub fn require_sections(
    dir: &Path,
    robot_path: &Path,
    robot: &RobotConfig,
    wanted: SensorSet,
) -> Result<(), LogError> {
    let needs: [(&str, SensorKind, &str, bool); 8] = [
        ("odometry.csv", SensorKind::Odometry, "odometry", robot.odometry.is_some()),
        ("odometry.csv", SensorKind::Odometry, "robot", robot.robot.is_some()),
        ("imu.csv", SensorKind::Gyro, "gyro", robot.gyro.is_some()),
        ("imu.csv", SensorKind::Accel, "accelerometer", robot.accelerometer.is_some()),
        ("magnetometer.csv", SensorKind::Mag, "magnetometer", robot.magnetometer.is_some()),
        ("landmarks.csv", SensorKind::Landmarks, "landmarks", robot.landmarks.is_some()),
        ("markers.csv", SensorKind::Landmarks, "camera", robot.camera.is_some()),
        ("markers.csv", SensorKind::Landmarks, "marks", !robot.marks.is_empty()),
    ];
    for (file, kind, section, ok) in needs {
        if !ok && wanted.contains(kind) && input::find_in(dir, file)?.is_some() {
            return Err(LogError::Config {
                path: robot_path.to_path_buf(),
                line: None,
                key: section.to_owned(),
                reason: format!("section [{section}] is required because {file} is present"),
            });
        }
    }
    Ok(())
}

/// A batch of located measurements and the reader's progress then ([`LogDir::read_in_batches`]).
pub struct Batch {
    /// The measurements, in time order.
    pub items: Vec<Located>,
    /// Bytes read so far, of `total` ([`LogDir::progress_bytes`]).
    pub read: u64,
    /// Bytes of the log's files.
    pub total: u64,
}

/// Measurements per [`Batch`].
pub const BATCH: usize = 4096;

impl LogDir {
    /// Read the log on a thread of `scope`, in batches of [`BATCH`] measurements through a
    /// bounded channel (at most four batches wait, so the memory stays small): for a caller
    /// whose own work (fusing, checking) should not wait on the parsing. A malformed row ends
    /// the reading: the batch before it, then the error. The thread ends when the log does or
    /// when the receiver is dropped, and gives the `LogDir` back (its converter's counts).
    pub fn read_in_batches<'scope>(
        mut self,
        scope: &'scope std::thread::Scope<'scope, '_>,
    ) -> (std::sync::mpsc::Receiver<Result<Batch, LogError>>, std::thread::ScopedJoinHandle<'scope, Self>)
    {
        let (tx, rx) = std::sync::mpsc::sync_channel(4);
        let reader = scope.spawn(move || {
            loop {
                let mut items = Vec::with_capacity(BATCH);
                let end = loop {
                    match self.next_located() {
                        Ok(Some(x)) => items.push(x),
                        Ok(None) => break Ok(()),
                        Err(e) => break Err(e),
                    }
                    if items.len() == BATCH {
                        break Ok(());
                    }
                };
                let last = items.len() < BATCH;
                let (total, read) = self.progress_bytes();
                if tx.send(Ok(Batch { items, read, total })).is_err() {
                    break; // the receiver stopped
                }
                if let Err(e) = end {
                    let _ = tx.send(Err(e));
                    break;
                }
                if last {
                    break;
                }
            }
            self
        });
        (rx, reader)
    }

    /// Open `dir`: read `robot.toml`, open the sensor files of `wanted` that are present.
    ///
    /// # Errors
    /// A missing or invalid `robot.toml`, a section missing for a present sensor, a file whose
    /// header or first row is wrong.
    pub fn open(dir: &Path, wanted: SensorSet) -> Result<Self, LogError> {
        Self::open_with(dir, None, wanted)
    }

    /// [`Self::open`] with the robot description read from `robot` instead of
    /// `dir/robot.toml` (for logs in a read-only place).
    ///
    /// # Errors
    /// As [`Self::open`].
    pub fn open_with(dir: &Path, robot: Option<&Path>, wanted: SensorSet) -> Result<Self, LogError> {
        let (robot_path, robot) = load_robot(dir, robot)?;
        require_sections(dir, &robot_path, &robot, wanted)?;
        let mut sources = Vec::new();
        let mut present = SensorSet::NONE;
        let open =
            |name: &str, sets: &[&[&str]], kinds: &[Kind]| -> Result<Option<(CsvFile, Kind)>, LogError> {
                let Some(p) = input::find_in(dir, name)? else { return Ok(None) };
                let (f, which) = CsvFile::open(&p, sets)?;
                Ok(Some((f, kinds[which])))
            };
        let offsets = robot.time_offsets.unwrap_or_default();
        let add = |f: Option<(CsvFile, Kind)>, sources: &mut Vec<Source>| {
            if let Some((file, kind)) = f {
                let rank = sources.len();
                let name = match kind {
                    Kind::OdometryM | Kind::OdometryTicks => "odometry.csv",
                    Kind::Imu => "imu.csv",
                    Kind::Mag => "magnetometer.csv",
                    Kind::Landmarks | Kind::Markers => "landmarks.csv",
                };
                let offset_nanos = offsets.nanos_for(name);
                sources.push(Source { file, kind, next: None, raw: None, rank, offset_nanos });
            }
        };
        let has = |k| wanted.contains(k);
        if has(SensorKind::Odometry) {
            let f = open(
                "odometry.csv",
                &[columns::ODOMETRY_M, columns::ODOMETRY_TICKS],
                &[Kind::OdometryM, Kind::OdometryTicks],
            )?;
            if f.is_some() {
                present = present.with(SensorKind::Odometry);
            }
            add(f, &mut sources);
        }
        if has(SensorKind::Gyro) || has(SensorKind::Accel) {
            let f = open("imu.csv", &[columns::IMU], &[Kind::Imu])?;
            if f.is_some() {
                for k in [SensorKind::Gyro, SensorKind::Accel] {
                    if has(k) {
                        present = present.with(k);
                    }
                }
            }
            add(f, &mut sources);
        }
        if has(SensorKind::Mag) {
            let f = open("magnetometer.csv", &[columns::MAG], &[Kind::Mag])?;
            if f.is_some() {
                present = present.with(SensorKind::Mag);
            }
            add(f, &mut sources);
        }
        if has(SensorKind::Landmarks) {
            let f = open("landmarks.csv", &[columns::LANDMARKS], &[Kind::Landmarks])?;
            if f.is_some() {
                present = present.with(SensorKind::Landmarks);
            }
            add(f, &mut sources);
            let f = open(
                "markers.csv",
                &[columns::MARKERS, columns::MARKERS_CORNERS],
                &[Kind::Markers, Kind::Markers],
            )?;
            if f.is_some() {
                present = present.with(SensorKind::Landmarks);
            }
            add(f, &mut sources);
        }
        let conv = Converter::new(&robot, &robot_path)?;
        let mut log = Self { dir: dir.to_path_buf(), robot, present, sources, heap: BinaryHeap::new(), conv };
        for i in 0..log.sources.len() {
            log.fill(i)?;
        }
        Ok(log)
    }

    /// The paths of the sensor files being read.
    pub fn files(&self) -> Vec<PathBuf> {
        self.sources.iter().map(|s| s.file.path().to_path_buf()).collect()
    }

    /// Total size of the sensor files (bytes) and the bytes read so far, for progress.
    pub fn progress_bytes(&self) -> (u64, u64) {
        self.sources.iter().fold((0, 0), |(t, r), s| (t + s.file.len_bytes(), r + s.file.position_bytes()))
    }

    fn fill(&mut self, i: usize) -> Result<(), LogError> {
        let s = &mut self.sources[i];
        s.next = None;
        while let Some(row) = s.file.next_row()? {
            // `[time_offsets]` (docs/log-format.md); the other calibrations in the converter.
            let t = offset_stamp(row.t_nanos, s.offset_nanos, &s.file)?;
            let Some(m) = self.conv.convert(&self.robot, s.kind, &row.values, &s.file)? else { continue };
            s.next = Some((t, m, s.file.line()));
            s.raw = Some(row);
            self.heap.push(Next(t, s.rank, i));
            break;
        }
        Ok(())
    }

    /// The next measurement in time order (ties broken by file order: odometry, IMU,
    /// magnetometer, landmarks).
    ///
    /// # Errors
    /// A malformed row in any file.
    pub fn next_measurement(&mut self) -> Result<Option<(i64, Measurement)>, LogError> {
        Ok(self.next_located()?.map(|(t, m, _)| (t, m)))
    }

    /// [`Self::next_measurement`] with where it came from: `(source, line)`, the source's
    /// file being [`Self::source_path`].
    ///
    /// # Errors
    /// A malformed row in any file.
    pub fn next_located(&mut self) -> Result<Option<Located>, LogError> {
        let Some(Next(_, _, i)) = self.heap.pop() else { return Ok(None) };
        let next = self.sources[i].next.take();
        self.fill(i)?;
        Ok(next.map(|(t, m, line)| (t, m, (i, line))))
    }

    /// [`Self::next_located`] as read: the source's file stem and header (see [`FILE_KINDS`]),
    /// and the row before `[time_offsets]` and any calibration; in the same order (by stamp
    /// with the offsets, then file). Rows that the reader skips (detections of marks not in the
    /// map) are skipped here too.
    ///
    /// # Errors
    /// A malformed row in any file.
    pub fn next_raw(&mut self) -> Result<Option<RawRow>, LogError> {
        let Some(&Next(_, _, i)) = self.heap.peek() else { return Ok(None) };
        let raw = self.sources[i].raw.take();
        self.next_located()?;
        let s = &self.sources[i];
        let stem =
            FILE_KINDS.iter().find(|(_, sets)| sets.iter().any(|(_, k)| *k == s.kind)).map_or("", |f| f.0);
        Ok(raw.map(|r| (stem, s.file.columns().to_vec(), r)))
    }

    /// The file of source `i` of [`Self::next_located`].
    pub fn source_path(&self, i: usize) -> &Path {
        self.sources[i].file.path()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::fmt::Write as _;

    const ROBOT: &str = "[robot]\nwheel_radius_m = 0.02\naxle_width_m = 0.05\nticks_per_turn = 1000\n[odometry]\nrelative_error = 0.03\n[gyro]\nrms_rad_per_s = 0.01\n[accelerometer]\nrms_m_per_s2 = 0.1\n[magnetometer]\nrms_ut = 2.0\ninclination_rad = 1.1\ndeclination_rad = 0.0\n[landmarks]\nposition_rms_m = 0.005\nheading_rms_rad = 0.1\n[initial]\nx_m = 0.0\ny_m = 0.0\nz_m = 0.0\nroll_rad = 0.0\npitch_rad = 0.0\nyaw_rad = 0.0\n";

    /// Text that looks almost like the format: digits, separators, signs, letters, line ends.
    fn near_csv() -> impl Strategy<Value = String> {
        proptest::collection::vec(
            prop_oneof![
                Just("t,gx,gy,gz,ax,ay,az\n".to_owned()),
                Just("t,left,right\n".to_owned()),
                "[0-9.eE+-]{1,12}",
                Just(",".to_owned()),
                Just("\n".to_owned()),
                Just("\r\n".to_owned()),
                Just("\"".to_owned()),
                "[a-zA-Z ]{0,4}",
                Just("NaN".to_owned()),
                Just("inf".to_owned()),
            ],
            0..60,
        )
        .prop_map(|v| v.concat())
    }

    /// `[imu_mount]` rotates gyro and accelerometer samples, `[magnetometer_mount]` defaults to
    /// it and may differ: the Husky's mount (yaw −π/2, roll +π/2 from FLU, i.e. body FRD from
    /// the IMU: roll −π/2, yaw +π/2) turns +g along the IMU's y into −g along the body's z.
    #[test]
    fn mounts_rotate_samples_into_the_body() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("imu.csv"), "t,gx,gy,gz,ax,ay,az\n0,0,0,1,0,9.81,0\n").unwrap();
        std::fs::write(dir.path().join("magnetometer.csv"), "t,mx,my,mz\n0,0,20,0\n").unwrap();
        let body_from_imu =
            locfuse_core::frames::body_frd_from_ros_mount(&locfuse_core::pose::rotation_from_euler(
                locfuse_core::Euler::new(std::f64::consts::FRAC_PI_2, 0.0, -std::f64::consts::FRAC_PI_2),
            ));
        let e = locfuse_core::pose::euler_of(&locfuse_core::pose::spatial_from_rotation(
            &body_from_imu,
            Vector3::zeros(),
        ));
        let mount = format!(
            "[imu_mount]\nroll_rad = {}\npitch_rad = {}\nyaw_rad = {}\n",
            e.roll_rad, e.pitch_rad, e.yaw_rad
        );
        for (extra, field) in
            [("", Vector3::new(0.0, 0.0, -20.0)), ("[magnetometer_mount]\n", Vector3::new(0.0, 20.0, 0.0))]
        {
            std::fs::write(dir.path().join("robot.toml"), format!("{ROBOT}{mount}{extra}")).unwrap();
            let mut log = LogDir::open(dir.path(), SensorSet::ALL).unwrap();
            let mut seen = 0;
            while let Some((_, m)) = log.next_measurement().unwrap() {
                match m {
                    Measurement::Imu { gyro_rad_per_s: Some(g), accel_m_per_s2: Some(a) } => {
                        assert!((a - Vector3::new(0.0, 0.0, -9.81)).norm() < 1e-12, "{a}");
                        // The IMU's z lies along the body's −x (its y is the body's up).
                        assert!((g - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12, "{g}");
                    }
                    Measurement::Mag { field_ut } => assert!((field_ut - field).norm() < 1e-12, "{field_ut}"),
                    _ => unreachable!(),
                }
                seen += 1;
            }
            assert_eq!(seen, 2);
        }
    }

    fn drain(dir: &Path) -> Result<usize, LogError> {
        let mut log = LogDir::open(dir, SensorSet::ALL)?;
        let mut n = 0;
        while log.next_measurement()?.is_some() {
            n += 1;
        }
        Ok(n)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// No input makes the readers panic: they return samples or an error.
        #[test]
        fn readers_never_panic(imu in near_csv(), odo in near_csv(), robot_cut in 0usize..400, junk in "[ -~\n]{0,40}") {
            let dir = tempfile::tempdir().unwrap();
            std::fs::write(dir.path().join("imu.csv"), &imu).unwrap();
            std::fs::write(dir.path().join("odometry.csv"), &odo).unwrap();
            let cut = robot_cut.min(ROBOT.len());
            std::fs::write(dir.path().join("robot.toml"), format!("{}{junk}", &ROBOT[..cut])).unwrap();
            let _ = drain(dir.path());
            std::fs::write(dir.path().join("robot.toml"), ROBOT).unwrap();
            let _ = drain(dir.path());
        }

        /// Well-formed rows are read back exactly.
        #[test]
        fn well_formed_rows_round_trip(rows in proptest::collection::vec((0u32..1000, -50.0..50.0f64, -50.0..50.0f64), 1..30)) {
            let dir = tempfile::tempdir().unwrap();
            let mut t = 0i64;
            let mut text = String::from("t,mx,my,mz\n");
            let mut expect = Vec::new();
            for (dt, a, b) in rows {
                t += i64::from(dt) + 1;
                let _ = writeln!(text, "{},{a},{b},40", write::secs_text(t * 1_000_000));
                expect.push((t * 1_000_000, Vector3::new(a, b, 40.0)));
            }
            std::fs::write(dir.path().join("magnetometer.csv"), text).unwrap();
            std::fs::write(dir.path().join("robot.toml"), ROBOT).unwrap();
            let mut log = LogDir::open(dir.path(), SensorSet::ALL).unwrap();
            for (t, b) in expect {
                let (tt, m) = log.next_measurement().unwrap().unwrap();
                prop_assert_eq!(tt, t);
                prop_assert_eq!(m, Measurement::Mag { field_ut: b });
            }
            prop_assert!(log.next_measurement().unwrap().is_none());
        }
    }
}
