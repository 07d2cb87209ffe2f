//! `locfuse check`: a log directory's convention, unit, timing and calibration mistakes, found
//! from the data before they cost a day (docs/check.md lists every check, its statistic, its
//! threshold and why).
//!
//! Every check compares two things that must agree in a correct log of a wheeled robot in FRD:
//! the accelerometer's mean with gravity (`az ≈ −g`), the gyro's yaw rate with the odometry's
//! turn rate `(Δs_L − Δs_R)/(b·Δt)` (Eq. (13)), the change of the magnetic and of the gravity
//! vector in the body with the gyro's rotation (`ḃ = b × ω`), the magnetometer's norm and dip
//! with `[magnetometer]`. Each estimate carries a standard error (Newey–West for series); a
//! finding of severity warning or error is raised only when the evidence is many standard
//! errors away from a correct log and the deviation matters.

mod bias;
mod ellipsoid;
mod landmarks;
pub mod stats;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix2, Vector2, Vector3};
use serde::Serialize;
use serde_json::{Value, json};

use crate::log::csvfile::CsvFile;
use crate::log::robot::RobotConfig;
use crate::log::{LogError, columns, input, limits};
use stats::{Cumulative, HAC_LAG, median, ols, vector_slope};

/// How bad a finding is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    /// An estimate worth knowing; nothing wrong.
    Info,
    /// Something is probably wrong and degrades the estimate.
    Warning,
    /// A convention or unit mistake: the estimate will be garbage.
    Error,
}

/// One finding.
#[derive(Clone, Debug, Serialize)]
pub struct Finding {
    /// The check's name (docs/check.md).
    pub check: String,
    /// How bad.
    pub severity: Severity,
    /// The file the evidence comes from.
    pub file: String,
    /// What was found and its likely cause.
    pub message: String,
    /// The numbers (finite, or null).
    pub evidence: Value,
    /// The fix: the `robot.toml` key or the column to change.
    pub suggestion: String,
    /// Whether [`check`] undid it before its next pass.
    #[serde(skip)]
    fixes: bool,
}

/// What `check` found.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Report {
    /// The findings, most severe first.
    pub findings: Vec<Finding>,
    /// Every estimate, with its standard error and unit (null with a reason when it could
    /// not be made).
    pub estimates: BTreeMap<String, Value>,
    /// `robot.toml` keys to change: `section` → `key` → TOML value text.
    #[serde(skip)]
    pub suggest: BTreeMap<String, BTreeMap<String, String>>,
    /// The gyro bias per axis that the findings so far measured (added to the configured one).
    #[serde(skip)]
    gyro_bias: [Option<f64>; 3],
    /// The mistakes found whose correction is certain (a unit's factor, a sign, swapped wheels):
    /// [`check`] undoes them and checks again.
    #[serde(skip)]
    undo: Vec<Fix>,
}

/// The columns a correction changes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stream {
    /// `gx, gy, gz` of `imu.csv`.
    Gyro,
    /// `ax, ay, az` of `imu.csv`.
    Accel,
    /// `mx, my, mz` of `magnetometer.csv`.
    Mag,
    /// `left, right` of `odometry.csv` (distances).
    Wheels,
}

/// A correction of a finding, applied to the log in memory before [`check`]'s next pass.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Fix {
    /// Multiply every column of the stream by the factor (a unit).
    Scale(Stream, f64),
    /// Negate one column of the stream (its index: x, y, z; left, right).
    Negate(Stream, usize),
    /// Swap the columns left and right.
    SwapWheels,
    /// Multiply left and right by their factors (encoder counts to metres).
    WheelFactors(f64, f64),
}

impl Fix {
    fn apply(self, d: &mut Data) {
        let (stream, cols, factor): (Stream, &[usize], f64) = match self {
            Fix::Scale(s, f) => (s, &[0, 1, 2], f),
            Fix::Negate(s, i) => (s, &[0, 1, 2][i..=i], -1.0),
            Fix::SwapWheels => {
                d.odo.iter_mut().flat_map(|s| s.v.iter_mut()).for_each(|v| v.swap(0, 1));
                return;
            }
            Fix::WheelFactors(l, r) => {
                d.odo.iter_mut().flat_map(|s| s.v.iter_mut()).for_each(|v| *v = [v[0] * l, v[1] * r]);
                return;
            }
        };
        let scale = |v: &mut [f64]| {
            let n = v.len();
            for &c in cols.iter().filter(|&&c| c < n) {
                v[c] *= factor;
            }
        };
        match stream {
            Stream::Gyro => d.imu.iter_mut().flat_map(|s| s.v.iter_mut()).for_each(|v| scale(&mut v[0..3])),
            Stream::Accel => d.imu.iter_mut().flat_map(|s| s.v.iter_mut()).for_each(|v| scale(&mut v[3..6])),
            Stream::Mag => d.mag.iter_mut().flat_map(|s| s.v.iter_mut()).for_each(|v| scale(v)),
            Stream::Wheels => d.odo.iter_mut().flat_map(|s| s.v.iter_mut()).for_each(|v| scale(v)),
        }
    }
}

impl Report {
    /// Whether a finding of severity warning or error was raised.
    pub fn has_problems(&self) -> bool {
        self.findings.iter().any(|f| f.severity >= Severity::Warning)
    }

    /// The corrected `robot.toml` fragment of `--suggest` (empty when nothing to change).
    pub fn suggested_toml(&self) -> String {
        let mut s = String::new();
        for (section, keys) in &self.suggest {
            let _ = writeln!(s, "[{section}]");
            for (k, v) in keys {
                let _ = writeln!(s, "{k} = {v}");
            }
            s.push('\n');
        }
        s
    }

    fn add(
        &mut self,
        check: &str,
        severity: Severity,
        file: &Path,
        message: String,
        evidence: Value,
        suggestion: String,
    ) {
        self.findings.push(Finding {
            check: check.into(),
            severity,
            file: file.display().to_string(),
            message,
            evidence: finite(evidence),
            suggestion,
            fixes: false,
        });
    }

    /// The last finding's correction is certain: [`check`] undoes it before its next pass.
    fn undo_last(&mut self, fixes: &[Fix]) {
        if let Some(f) = self.findings.last_mut() {
            f.fixes = true;
            self.undo.extend_from_slice(fixes);
        }
    }

    fn estimate(&mut self, name: &str, v: Value) {
        self.estimates.insert(name.into(), finite(v));
    }

    fn key(&mut self, section: &str, key: &str, value: String) {
        self.suggest.entry(section.into()).or_default().insert(key.into(), value);
    }

    /// Record a measured gyro bias on some axes (the later finding wins on an axis) and write
    /// `[gyro] bias_rad_per_s` from the configured one and every axis measured so far; the
    /// suggestion's text.
    fn gyro_bias_key(&mut self, d: &Data, delta: [Option<f64>; 3]) -> String {
        for (b, x) in self.gyro_bias.iter_mut().zip(delta) {
            if x.is_some() {
                *b = x;
            }
        }
        let old = d.robot.gyro.and_then(|g| g.bias_rad_per_s).unwrap_or_default();
        let new: Vec<String> =
            (0..3).map(|j| format!("{:.6}", old[j] + self.gyro_bias[j].unwrap_or(0.0))).collect();
        let v = format!("[{}]", new.join(", "));
        self.key("gyro", "bias_rad_per_s", v.clone());
        format!("[gyro] bias_rad_per_s = {v} (or rest_calibration_s)")
    }
}

/// Replace every non-finite number in `v` by null (JSON has no NaN).
fn finite(v: Value) -> Value {
    match v {
        Value::Number(n) if n.as_f64().is_some_and(|x| !x.is_finite()) => Value::Null,
        Value::Array(a) => Value::Array(a.into_iter().map(finite).collect()),
        Value::Object(o) => Value::Object(o.into_iter().map(|(k, v)| (k, finite(v))).collect()),
        other => other,
    }
}

/// A value with its standard error and unit.
fn est(value: f64, se: f64, unit: &str) -> Value {
    json!({"value": num(value), "se": num(se), "unit": unit})
}

/// A number, or null if not finite.
fn num(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// An estimate that could not be made.
fn none(reason: &str) -> Value {
    json!({"value": null, "reason": reason})
}

/// Options of a check.
#[derive(Clone, Debug, Default)]
pub struct Options {
    /// `robot.toml` if not `DIR/robot.toml`.
    pub robot: Option<PathBuf>,
    /// Read only this many seconds from each file's start (`fuse`'s cheap pre-check).
    pub max_seconds: Option<f64>,
    /// Skip the costlier estimates (clock offsets, hard and soft iron): `fuse`'s pre-check.
    pub quick: bool,
}

/// Standard errors an estimate must be away from a correct log's value to raise a finding.
pub const SIGNIFICANCE: f64 = 5.0;

/// One sensor file's samples: stamps (s, on the common clock, `[time_offsets]` applied) and
/// values.
#[derive(Clone)]
struct Series<const N: usize> {
    path: PathBuf,
    /// Stamps as read (ns), for duplicates and the line numbers.
    t_nanos: Vec<i64>,
    t_s: Vec<f64>,
    v: Vec<[f64; N]>,
}

/// The log, read whole (or its first `max_seconds`).
#[derive(Clone)]
struct Data {
    robot: RobotConfig,
    robot_path: PathBuf,
    /// Cumulative wheel distances (m) after the tick conversion and `right_scale`.
    odo: Option<Series<2>>,
    /// Whether the odometry file has the tick header; the raw values.
    odo_ticks: bool,
    odo_raw: Vec<[f64; 2]>,
    imu: Option<Series<6>>,
    mag: Option<Series<3>>,
    /// `landmarks.csv` (x, y, yaw), or `markers.csv` (id, u, v: not poses).
    landmarks: Option<Series<3>>,
    /// Whether `landmarks` holds pose fixes (`landmarks.csv`).
    landmark_fixes: bool,
    /// Samples beyond the physical limits, held (per file).
    glitches: Vec<Glitches>,
}

/// Samples of one file with a value beyond the physical limit that `fuse`'s reader applies
/// (`log::limits`): `fuse` refuses the file at the first, so they are always reported. Where they
/// are few ([`few_glitches`]: a corrupted line, a logger's glitch), [`Data::load`] holds each at
/// the nearest good sample before it (after it, for those at the start), so that one absurd value
/// does not become the mean of a column and mislead the other checks. Where more are beyond the
/// limit, a unit is likely wrong (a gyro in °/s beyond 100 °/s a quarter of the time), the samples
/// stay as they are, and the unit checks say which.
#[derive(Clone, Debug)]
struct Glitches {
    path: PathBuf,
    /// How many samples, of how many.
    count: usize,
    total: usize,
    /// The first: its line, column, value, and the column's limit and unit.
    line: u64,
    column: String,
    value: f64,
    limit: f64,
    unit: &'static str,
    /// Whether they were held for the other checks.
    held: bool,
    /// What `fuse` does with the first ([`REFUSES`], or it rejects each sample).
    fuse_does: &'static str,
}

/// The physical limits of a file's columns after `t`, per accepted header ([`read_series`]):
/// the limit, its unit, and what `fuse` does beyond it.
type Limits<'a> = &'a [&'a [(f64, &'static str, &'static str)]];

/// What `fuse` does with a value beyond a limit of the IMU, the magnetometer, a fix's heading.
const REFUSES: &str = "fuse refuses the file at the first";

/// Odometry's cumulative distances (m) and counts: beyond any map, and beyond the counts an
/// `f64` holds exactly (2⁵³); `fuse` rejects such a sample as an encoder glitch.
const ODOMETRY_LIMITS: [&[(f64, &str, &str)]; 2] = {
    const GLITCH: &str = "fuse rejects each as an encoder glitch";
    const TICKS: f64 = 9_007_199_254_740_992.0;
    [&[(limits::POSITION_M, "m", GLITCH); 2], &[(TICKS, "ticks", GLITCH); 2]]
};

/// Whether `n` samples of `total` beyond a physical limit are few enough to be glitches, held for
/// the other checks: at most 1 % of them, or, in a short file or window, at most 3 and under a
/// tenth (one `1e308` among 99 samples is a glitch; every sample of a file beyond is a unit).
/// Few means fewer than `total`, so a good sample is there to hold them at.
fn few_glitches(n: usize, total: usize) -> bool {
    n <= (total / 100).max((total / 10).min(3))
}

/// `name` in `dir` (the first set of `sets` its header matches, by index), its first
/// `max_seconds`; the samples beyond the limits of its header (`limits[which]`, per column
/// after `t`: the limit and its unit; none for a header without: [`Limits`]) held, and told in
/// `glitches` ([`Glitches`]), with whether `fuse` `refuses` the file at the first.
fn read_series<const N: usize>(
    dir: &Path,
    name: &str,
    sets: &[&[&str]],
    offset_nanos: i64,
    max_seconds: Option<f64>,
    (limits, glitches): (Limits<'_>, &mut Vec<Glitches>),
) -> Result<Option<(Series<N>, usize)>, LogError> {
    let Some(path) = input::find_in(dir, name)? else { return Ok(None) };
    let (mut f, which) = CsvFile::open(&path, sets)?;
    let limits: &[(f64, &str, &str)] = limits.get(which).copied().unwrap_or_default();
    let mut s = Series { path, t_nanos: Vec::new(), t_s: Vec::new(), v: Vec::new() };
    let limit = max_seconds.and_then(crate::log::csvfile::nanos_from_secs);
    // The file's first stamp as written (before its offset), for the window of `max_seconds`.
    let mut t0 = None;
    // The rows beyond a limit, and the first one's line, column index and value.
    let (mut beyond, mut first) = (Vec::new(), None);
    while let Some(row) = f.next_row()? {
        let t0 = *t0.get_or_insert(row.t_nanos);
        if limit.is_some_and(|l| row.t_nanos.saturating_sub(t0) > l) {
            break;
        }
        s.t_nanos.push(crate::log::offset_stamp(row.t_nanos, offset_nanos, &f)?);
        let mut v = [0.0; N];
        v.copy_from_slice(&row.values[..N]);
        if let Some(j) = (0..N.min(limits.len())).find(|&j| v[j].abs() > limits[j].0) {
            first.get_or_insert((f.line(), j, v[j]));
            beyond.push(s.v.len());
        }
        s.v.push(v);
    }
    if let Some((line, j, value)) = first {
        let held = few_glitches(beyond.len(), s.v.len());
        if held {
            // `beyond` ascends: the previous sample is good or already held; a good one exists.
            let first_good = (0..s.v.len()).find(|i| beyond.binary_search(i).is_err()).unwrap_or(0);
            for &i in &beyond {
                s.v[i] = s.v[if i < first_good { first_good } else { i - 1 }];
            }
        }
        glitches.push(Glitches {
            path: s.path.clone(),
            count: beyond.len(),
            total: s.v.len(),
            line,
            column: f.columns().get(j + 1).cloned().unwrap_or_default(),
            value,
            limit: limits[j].0,
            unit: limits[j].1,
            held,
            fuse_does: limits[j].2,
        });
    }
    Ok(Some((s, which)))
}

impl Data {
    fn load(dir: &Path, opts: &Options) -> Result<Self, LogError> {
        let (robot_path, robot) = crate::log::load_robot(dir, opts.robot.as_deref())?;
        // The sections fuse needs for the files present, as fuse reports them (without
        // `[robot]` the wheels' distances in ticks were taken as metres: a unit finding).
        crate::log::require_sections(dir, &robot_path, &robot, locfuse_core::SensorSet::ALL)?;
        let off = robot.time_offsets.unwrap_or_default();
        let max = opts.max_seconds;
        let mut glitches = Vec::new();
        let odo = read_series::<2>(
            dir,
            "odometry.csv",
            &[columns::ODOMETRY_M, columns::ODOMETRY_TICKS],
            off.nanos_for("odometry.csv"),
            max,
            (&ODOMETRY_LIMITS, &mut glitches),
        )?;
        let (mut odo, odo_ticks) = match odo {
            Some((s, w)) => (Some(s), w == 1),
            None => (None, false),
        };
        let mut odo_raw = Vec::new();
        if let Some(o) = odo.as_mut() {
            odo_raw.clone_from(&o.v);
            let (kl, kr) = match (odo_ticks, robot.robot) {
                (true, Some(r)) => r.metres_per_tick(),
                _ => (1.0, 1.0),
            };
            let rs = robot.odometry.and_then(|o| o.right_scale).unwrap_or(1.0);
            for v in &mut o.v {
                *v = [v[0] * kl, v[1] * kr * rs];
            }
        }
        let imu = Self::read_imu(dir, &robot, off.nanos_for("imu.csv"), max, &mut glitches)?;
        let mag = Self::read_mag(dir, &robot, off.nanos_for("magnetometer.csv"), max, &mut glitches)?;
        let lm_off = off.nanos_for("landmarks.csv");
        // A fix's position beyond any map (the stream rejects it) and its heading beyond ±100
        // rad (fuse refuses the file: not radians).
        let world = locfuse_core::estimator::StreamParams::default().max_abs_position_m;
        let outside = "fuse rejects each as outside the plausible world";
        let fix_limits: &[(f64, &str, &str)] =
            &[(world, "m", outside), (world, "m", outside), (limits::ANGLE_RAD, "rad", REFUSES)];
        let fixes = read_series::<3>(
            dir,
            "landmarks.csv",
            &[columns::LANDMARKS],
            lm_off,
            max,
            (&[fix_limits], &mut glitches),
        )?;
        let landmark_fixes = fixes.is_some();
        let landmarks = match fixes {
            Some(s) => Some(s.0),
            None => read_series::<3>(
                dir,
                "markers.csv",
                &[columns::MARKERS, columns::MARKERS_CORNERS],
                lm_off,
                max,
                (&[], &mut glitches),
            )?
            .map(|s| s.0),
        };
        let mut d = Self {
            robot,
            robot_path,
            odo,
            odo_ticks,
            odo_raw,
            imu,
            mag,
            landmarks,
            landmark_fixes,
            glitches,
        };
        // One time origin for all files, so seconds stay precise.
        let t0 = [
            d.odo.as_ref().and_then(|s| s.t_nanos.first()),
            d.imu.as_ref().and_then(|s| s.t_nanos.first()),
            d.mag.as_ref().and_then(|s| s.t_nanos.first()),
            d.landmarks.as_ref().and_then(|s| s.t_nanos.first()),
        ]
        .into_iter()
        .flatten()
        .min()
        .copied()
        .unwrap_or(0);
        let secs = |t: &[i64]| t.iter().map(|&x| (x - t0) as f64 * 1e-9).collect::<Vec<f64>>();
        if let Some(s) = d.odo.as_mut() {
            s.t_s = secs(&s.t_nanos);
        }
        if let Some(s) = d.imu.as_mut() {
            s.t_s = secs(&s.t_nanos);
        }
        if let Some(s) = d.mag.as_mut() {
            s.t_s = secs(&s.t_nanos);
        }
        if let Some(s) = d.landmarks.as_mut() {
            s.t_s = secs(&s.t_nanos);
        }
        Ok(d)
    }

    /// `imu.csv` in the body as fuse turns it: `[imu_mount]`, then the bias (in body axes).
    fn read_imu(
        dir: &Path,
        robot: &RobotConfig,
        offset_nanos: i64,
        max: Option<f64>,
        glitches: &mut Vec<Glitches>,
    ) -> Result<Option<Series<6>>, LogError> {
        let (g, a) = ((limits::GYRO_RAD_PER_S, "rad/s", REFUSES), (limits::ACCEL_M_PER_S2, "m/s²", REFUSES));
        let columns_lim = [g, g, g, a, a, a];
        let lim = (&[&columns_lim[..]][..], glitches);
        let Some((mut i, _)) = read_series::<6>(dir, "imu.csv", &[columns::IMU], offset_nanos, max, lim)?
        else {
            return Ok(None);
        };
        let rot = robot.body_from_imu();
        let b = Vector3::from(robot.gyro.and_then(|g| g.bias_rad_per_s).unwrap_or_default());
        for v in &mut i.v {
            let g = rot * Vector3::new(v[0], v[1], v[2]) - b;
            let a = rot * Vector3::new(v[3], v[4], v[5]);
            *v = [g.x, g.y, g.z, a.x, a.y, a.z];
        }
        Ok(Some(i))
    }

    /// `magnetometer.csv` calibrated in the sensor frame, then turned into the body
    /// (`[magnetometer_mount]`).
    fn read_mag(
        dir: &Path,
        robot: &RobotConfig,
        offset_nanos: i64,
        max: Option<f64>,
        glitches: &mut Vec<Glitches>,
    ) -> Result<Option<Series<3>>, LogError> {
        let columns_lim = [(limits::MAG_UT, "µT", REFUSES); 3];
        let lim = (&[&columns_lim[..]][..], glitches);
        let Some((mut m, _)) =
            read_series::<3>(dir, "magnetometer.csv", &[columns::MAG], offset_nanos, max, lim)?
        else {
            return Ok(None);
        };
        let rot = robot.body_from_magnetometer();
        for v in &mut m.v {
            let raw = Vector3::from(*v);
            let b = rot * robot.magnetometer.map_or(raw, |c| c.calibrate(raw));
            *v = [b.x, b.y, b.z];
        }
        Ok(Some(m))
    }
}

/// Check the log in `dir`.
///
/// # Errors
/// A log that cannot be read (as `fuse` would report it).
pub fn check(dir: &Path, opts: &Options) -> Result<Report, LogError> {
    let mut d = Data::load(dir, opts)?;
    let mut report = check_data(&d, opts);
    // A mistake whose correction is certain (the gyro in °/s, gz negated, …) would hide the
    // log's other mistakes behind it: undo it in memory and check again, so that one run names
    // them all. Each pass undoes what the last one found; a mistake found again (a correction
    // that did not take) ends it.
    let mut undone: Vec<Fix> = Vec::new();
    for _ in 0..MAX_PASSES {
        if report.undo.is_empty() || report.undo.iter().any(|f| undone.contains(f)) {
            break;
        }
        for f in &report.undo {
            f.apply(&mut d);
        }
        undone.extend_from_slice(&report.undo);
        let next = check_data(&d, opts);
        report = merge(report, next);
    }
    glitch_findings(&mut report, &d);
    sort(&mut report);
    Ok(report)
}

/// Passes of [`check`] at most: a unit, then a sign, then what they hid.
const MAX_PASSES: usize = 3;

/// The earlier passes' findings that named a correction, then the next pass's findings (on the
/// log with those undone), each saying so. The estimates are the next pass's: those of the log
/// with the mistakes undone (an estimate on the log as read would measure the mistake again);
/// each finding's evidence stays that of its own pass.
fn merge(earlier: Report, next: Report) -> Report {
    let mut r = Report { estimates: earlier.estimates, ..Report::default() };
    let fixed: Vec<&Finding> = earlier.findings.iter().filter(|f| f.fixes).collect();
    let names: Vec<(String, String)> = fixed.iter().map(|f| (f.check.clone(), f.file.clone())).collect();
    r.findings.extend(fixed.into_iter().cloned());
    r.undo = next.undo;
    for mut f in next.findings {
        // The same check on the same file again: what the correction left (a unit, say, that
        // a second pass reads as fine), not a new mistake.
        if names.contains(&(f.check.clone(), f.file.clone())) {
            continue;
        }
        if !f.message.ends_with(AFTER_UNDO) {
            f.message.push_str(AFTER_UNDO);
        }
        r.findings.push(f);
    }
    r.estimates.extend(next.estimates);
    r.suggest = next.suggest;
    for (section, keys) in earlier.suggest {
        r.suggest.entry(section).or_default().extend(keys);
    }
    sort(&mut r);
    r
}

/// Appended to a finding of a later pass.
const AFTER_UNDO: &str = " (found with the mistakes above undone)";

/// The [`Glitches`] of `d`, once: they were found in the log as read, before any pass.
fn glitch_findings(r: &mut Report, d: &Data) {
    for g in &d.glitches {
        let v = locfuse_core::Short(g.value);
        let (ran, suggest) = if g.held {
            (
                "the other checks ran with each held at the nearest good sample before it (after it, at the \
                 file's start)",
                "repair or remove those lines (a corrupted line or a logger's glitch); if a unit \
                 finding names this file, its unit is the cause",
            )
        } else {
            (
                "too many to be glitches: the other checks ran with them as they are, so a unit is \
                 likely wrong (see the unit findings)",
                "check the column's unit (a gyro in °/s exceeds 100 rad/s above 100 °/s, a \
                 magnetometer in nT exceeds 5 000 µT), or repair those lines",
            )
        };
        r.add(
            "physical_limit",
            Severity::Error,
            &g.path,
            format!(
                "{} of {} samples beyond the physical limit (the first at line {}: {} = {v} {}, beyond ±{} {}); {}; {ran}",
                g.count, g.total, g.line, g.column, g.unit, g.limit, g.unit,
                g.fuse_does
            ),
            json!({"samples": g.count, "of": g.total, "first_line": g.line, "column": g.column, "value": g.value, "limit": g.limit, "held": g.held}),
            suggest.into(),
        );
    }
}

/// One pass of every check over `d`.
fn check_data(d: &Data, opts: &Options) -> Report {
    let mut r = Report::default();
    let mut timing_ok = true;
    // The files whose own rate says their stamps are not in seconds.
    let mut unit_flagged: Vec<&Path> = Vec::new();
    for (name, t, path) in [
        ("odometry", d.odo.as_ref().map(|s| (&s.t_nanos, &s.path))),
        ("imu", d.imu.as_ref().map(|s| (&s.t_nanos, &s.path))),
        ("magnetometer", d.mag.as_ref().map(|s| (&s.t_nanos, &s.path))),
        ("landmarks", d.landmarks.as_ref().map(|s| (&s.t_nanos, &s.path))),
    ]
    .into_iter()
    .filter_map(|(n, x)| x.map(|(t, p)| (n, t, p)))
    {
        if !timing(&mut r, name, t, path) {
            timing_ok = false;
            unit_flagged.push(path.as_path());
        }
    }
    timing_ok &= spans(&mut r, d, &unit_flagged);
    if !timing_ok {
        // Rates and units of time are wrong: the checks below would compare nonsense.
        sort(&mut r);
        return r;
    }
    let imu = d.imu.as_ref().map(Imu::new);
    let odo = d.odo.as_ref().and_then(|s| Odo::new(s, d.robot.robot.map_or(1.0, |r| r.axle_width_m)));
    if let Some(o) = &odo {
        odometry_units(&mut r, d, o);
    }
    let gravity = imu.as_ref().and_then(|i| gravity(&mut r, d, i));
    let g_ok = gravity.as_ref().is_some_and(|g| g.ok);
    // The cross-sensor evidence that names a culprit: the magnetometer's rotation against the
    // gyro, the accelerometer's against the odometry.
    let mag_rot = match (&imu, &d.mag) {
        (Some(i), Some(m)) => mag_rotation(&mut r, d, i, m),
        _ => None,
    };
    let centripetal = match (&imu, &odo) {
        (Some(i), Some(o)) if gravity.as_ref().is_some_and(|g| g.norm_ok) => accel_vs_odometry(&mut r, i, o),
        _ => None,
    };
    let mut turn = None;
    let mut odo_offset = 0.0;
    if let (Some(i), Some(o)) = (&imu, &odo)
        && !wheel_signs(&mut r, i, o)
    {
        turn = turn_rate(&mut r, d, i, o, mag_rot, centripetal.as_ref());
        gyro_bias_at_rest(&mut r, d, i, o);
        let tau = if opts.quick { None } else { clock_offset_odometry(&mut r, d, i, o, turn.as_ref()) };
        odo_offset = tau.unwrap_or(0.0);
        if turn.as_ref().is_some_and(|t| t.column == 2 && (0.5..2.0).contains(&t.k.abs())) {
            geometry(&mut r, d, i, o, odo_offset);
        }
    }
    let mut acc_rot = None;
    if let Some(i) = &imu {
        if g_ok {
            acc_rot = accel_rotation(&mut r, d, i, odo.as_ref());
            // The fit trusts the gyro's and the odometry's units and signs: not after an error.
            if let Some(o) = &odo
                && vote(acc_rot) >= 0
                && !r.findings.iter().any(|f| f.severity == Severity::Error)
            {
                bias::rotation_biases(&mut r, d, i, o);
            }
        }
        if let Some(m) = &d.mag
            && !opts.quick
        {
            clock_offset_mag(&mut r, d, i, m);
        }
        if let (Some(o), Some(l)) = (&odo, &d.landmarks)
            && !opts.quick
        {
            landmarks::clock_offset_landmarks(&mut r, d, i, o, odo_offset, l);
        }
        if let (Some(o), Some(l)) = (&odo, &d.landmarks) {
            landmarks::fix_frame(&mut r, d, i, o, l);
        }
    }
    if let Some(m) = &d.mag {
        mag_field(&mut r, d, m, imu.as_ref(), gravity.as_ref());
        if !opts.quick {
            mag_iron(&mut r, d, m, imu.as_ref());
        }
    }
    if let Some(g) = gravity.as_ref().filter(|g| g.z_up.is_some()) {
        turned_over(&mut r, d, g, turn.as_ref(), mag_rot, centripetal.as_ref());
        sort(&mut r);
        return r;
    }
    let centripetal = centripetal.filter(|_| g_ok);
    handedness(&mut r, d, turn.as_ref(), mag_rot, acc_rot, centripetal.as_ref());
    sort(&mut r);
    r
}

fn sort(r: &mut Report) {
    r.findings.sort_by_key(|f| std::cmp::Reverse(f.severity));
}

// ---------------------------------------------------------------------------------------------
// Timing

/// Rates, gaps, jitter and duplicate stamps of one file; `false` when the stamps look like the
/// wrong unit (the later checks are then skipped).
fn timing(r: &mut Report, name: &str, t: &[i64], path: &Path) -> bool {
    let dts: Vec<f64> = t.windows(2).map(|w| (w[1] - w[0]) as f64 * 1e-9).collect();
    let dup: Vec<usize> = dts.iter().enumerate().filter(|(_, d)| **d == 0.0).map(|(i, _)| i).collect();
    let pos: Vec<f64> = dts.iter().copied().filter(|d| *d > 0.0).collect();
    let Some(med) = median(&pos) else {
        r.estimate(&format!("{name}.rate_hz"), none("fewer than two distinct stamps"));
        return true;
    };
    let gap_limit = (5.0 * med).max(if name == "landmarks" { 10.0 } else { 0.0 });
    let gaps: Vec<(usize, f64)> = dts.iter().copied().enumerate().filter(|(_, d)| *d > gap_limit).collect();
    let normal: Vec<f64> = pos.iter().copied().filter(|d| *d <= gap_limit).collect();
    let jitter = (normal.iter().map(|d| (d - med).powi(2)).sum::<f64>() / normal.len().max(1) as f64).sqrt();
    let span = (t[t.len() - 1] - t[0]) as f64 * 1e-9;
    r.estimate(
        &format!("{name}.timing"),
        json!({"rate_hz": num(1.0 / med), "median_interval_s": num(med), "jitter_s": num(jitter),
               "span_s": num(span), "samples": t.len(), "gaps": gaps.len(), "duplicates": dup.len()}),
    );
    // Stamps in ms, µs or ns read as seconds make a sensor absurdly slow: 200 Hz in ms is
    // "0.2 Hz". A sensor of a moving robot samples at ≥ 1 Hz (landmarks may be rarer).
    let slow = if name == "landmarks" { 1e-3 } else { 0.5 };
    if 1.0 / med < slow && t.len() >= 20 {
        let (factor, unit) = [(1e3, "ms"), (1e6, "µs"), (1e9, "ns")]
            .into_iter()
            .min_by(|a, b| ((a.0 / med).log10() - 2.0).abs().total_cmp(&((b.0 / med).log10() - 2.0).abs()))
            .unwrap_or((1e3, "ms"));
        r.add(
            "stamp_units",
            Severity::Error,
            path,
            format!(
                "{name}: samples {med} s apart ({:.3e} Hz over {span:.0} s): the column t looks like {unit}, not seconds",
                1.0 / med
            ),
            json!({"median_interval_s": med, "rate_hz": 1.0 / med, "span_s": span}),
            format!("write t in seconds: divide the column t by {factor:e}"),
        );
        return false;
    }
    if let Some(&i) = dup.first() {
        r.add(
            "duplicate_stamps",
            Severity::Warning,
            path,
            format!(
                "{name}: {} samples share the stamp of the sample before (first at line {}); the later one wins in fuse",
                dup.len(),
                i + 3
            ),
            json!({"duplicates": dup.len(), "first_line": i + 3}),
            "stamp every sample with its own time (check the logger's clock resolution)".into(),
        );
    }
    if let Some(&(i, g)) = gaps.first() {
        let sev = if name == "landmarks" { Severity::Info } else { Severity::Warning };
        let worst = gaps.iter().map(|x| x.1).fold(0.0, f64::max);
        r.add(
            "gaps",
            sev,
            path,
            format!(
                "{name}: {} gaps longer than {gap_limit:.3} s (5 usual intervals); the first of {g:.3} s before line {}, the longest {worst:.3} s",
                gaps.len(),
                i + 3
            ),
            json!({"gaps": gaps.len(), "longest_s": worst, "limit_s": gap_limit, "median_interval_s": med}),
            "find why the logger dropped samples; fuse treats the odometry and IMU as failed in gaps".into(),
        );
    }
    if jitter > 0.25 * med && normal.len() > 20 {
        r.add(
            "jitter",
            Severity::Warning,
            path,
            format!("{name}: the sample interval varies by {jitter:.4} s RMS around its median {med:.4} s"),
            json!({"jitter_s": jitter, "median_interval_s": med}),
            "stamp samples when they are measured, not when they are logged".into(),
        );
    }
    true
}

/// Files of one log cover the same time: a span a thousand times another's is a unit mistake
/// in one file's stamps, or a file cut short. The file compared against is the one whose span
/// most others agree with (the IMU among equals), and files whose rate already said that their
/// stamps are not seconds (`unit_flagged`) are left out: an IMU in ms named the odometry and
/// the magnetometer, and a truncated IMU the same.
fn spans(r: &mut Report, d: &Data, unit_flagged: &[&Path]) -> bool {
    let files: Vec<(&Path, f64, f64, usize)> = [
        d.odo.as_ref().map(|s| (s.path.as_path(), &s.t_nanos)),
        d.imu.as_ref().map(|s| (s.path.as_path(), &s.t_nanos)),
        d.mag.as_ref().map(|s| (s.path.as_path(), &s.t_nanos)),
    ]
    .into_iter()
    .flatten()
    .filter(|(p, t)| t.len() >= 2 && !unit_flagged.contains(p))
    .map(|(p, t)| (p, t[0] as f64 * 1e-9, t[t.len() - 1] as f64 * 1e-9, t.len()))
    .collect();
    let agree = |a: &(&Path, f64, f64, usize), b: &(&Path, f64, f64, usize)| {
        let ratio = (b.2 - b.1) / (a.2 - a.1);
        ratio > 1.0 / 30.0 && ratio < 30.0
    };
    let is_imu = |p: &Path| d.imu.as_ref().is_some_and(|s| s.path == p);
    let agreeing = |f: &(&Path, f64, f64, usize)| files.iter().filter(|g| g.0 != f.0 && agree(f, g)).count();
    let Some(reference) = files.iter().max_by_key(|f| (agreeing(f), is_imu(f.0))) else {
        return true;
    };
    let (ref_path, a0, a1, _) = *reference;
    coverage(r, &files.iter().map(|f| (f.0, f.1, f.2)).collect::<Vec<_>>());
    if files.len() >= 2 && agreeing(reference) == 0 {
        // No two files agree (two files that disagree): which one is wrong cannot be told.
        let spans: Vec<String> = files
            .iter()
            .map(|f| format!("{:.3} s ({} samples) in {}", f.2 - f.1, f.3, f.0.display()))
            .collect();
        r.add(
            "stamp_units",
            Severity::Error,
            ref_path,
            format!(
                "the files' stamps span different times: {}: one of them is cut short, or its stamps are not in seconds (ms, µs or ns?)",
                spans.join(", ")
            ),
            json!({"spans_s": files.iter().map(|f| f.2 - f.1).collect::<Vec<_>>(), "files": files.iter().map(|f| f.0.display().to_string()).collect::<Vec<_>>()}),
            "write t in seconds in every file, and log the whole run in each".into(),
        );
        return false;
    }
    let mut ok = true;
    for &(p, b0, b1, n) in &files {
        if p == ref_path {
            continue;
        }
        let ratio = (b1 - b0) / (a1 - a0);
        if !(ratio > 1.0 / 30.0 && ratio < 30.0) {
            r.add(
                "stamp_units",
                Severity::Error,
                p,
                format!(
                    "the stamps span {:.3} s here ({n} samples) but {:.3} s in {}: the file is cut short, or its stamps are not in seconds (ms, µs or ns?)",
                    b1 - b0,
                    a1 - a0,
                    ref_path.display()
                ),
                json!({"span_s": b1 - b0, "reference_span_s": a1 - a0, "ratio": ratio, "samples": n}),
                "write t in seconds in every file, and log the whole run in each".into(),
            );
            ok = false;
        } else if b0 > a1 || b1 < a0 {
            r.add(
                "stamp_epoch",
                Severity::Error,
                p,
                format!(
                    "no common time with {}: [{b0:.3}, {b1:.3}] s against [{a0:.3}, {a1:.3}] s",
                    ref_path.display()
                ),
                json!({"start_s": b0, "end_s": b1, "reference_start_s": a0, "reference_end_s": a1}),
                "use one clock (one epoch) for every file, or set [time_offsets]".into(),
            );
            ok = false;
        }
    }
    ok
}

/// A file that starts late or stops early against the others (`(path, start, end)`, s): a
/// truncated file, or a sensor that failed. More than 10 % of the log's span and 2 s missing.
fn coverage(r: &mut Report, files: &[(&Path, f64, f64)]) {
    let (Some(start), Some(end)) =
        (files.iter().map(|f| f.1).min_by(f64::total_cmp), files.iter().map(|f| f.2).max_by(f64::total_cmp))
    else {
        return;
    };
    for &(p, b0, b1) in files {
        let missing = (b0 - start) + (end - b1);
        if missing > 0.1 * (end - start) && missing > 2.0 && b1 > b0 {
            r.add(
                "coverage",
                Severity::Warning,
                p,
                format!(
                    "the samples cover [{:.3}, {:.3}] s of the log's [{:.3}, {:.3}] s ({:.0} % missing): the file is truncated or the sensor stopped; fuse runs without it there",
                    b0 - start,
                    b1 - start,
                    0.0,
                    end - start,
                    100.0 * missing / (end - start)
                ),
                json!({"start_s": b0 - start, "end_s": b1 - start, "log_span_s": end - start}),
                "log the whole run (a file cut off when the logger stopped?), or trim the other files to the common span".into(),
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Derived series

/// The IMU: gyro and accelerometer with their cumulative integrals.
struct Imu<'a> {
    s: &'a Series<6>,
    gyro: Vec<Vector3<f64>>,
    accel: Vec<Vector3<f64>>,
    gyro_cum: Cumulative,
    accel_cum: Cumulative,
    /// Cumulative `|a|²` (x component): with `accel_cum`, the variance over a window.
    accel_sq_cum: Cumulative,
}

/// Gravity: the specific force's norm at rest (m/s²).
const G: f64 = 9.806_65;

impl Imu<'_> {
    /// The mean specific force over `[a, b]` if the IMU was quasi-static there: its norm within
    /// 0.5 m/s² of g and its variance below 0.25 (m/s²)² (no shaking, no fast turns).
    fn quasi_static(&self, a: f64, b: f64) -> Option<Vector3<f64>> {
        let m = self.accel_cum.delta(a, b)? / (b - a);
        let sq = self.accel_sq_cum.delta(a, b)?.x / (b - a);
        ((m.norm() - G).abs() < 0.5 && sq - m.norm_squared() < 0.25).then_some(m)
    }
}

impl<'a> Imu<'a> {
    fn new(s: &'a Series<6>) -> Self {
        let gyro: Vec<Vector3<f64>> = s.v.iter().map(|v| Vector3::new(v[0], v[1], v[2])).collect();
        let accel: Vec<Vector3<f64>> = s.v.iter().map(|v| Vector3::new(v[3], v[4], v[5])).collect();
        let dts: Vec<f64> = s.t_s.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > 0.0).collect();
        let dt_s = median(&dts).unwrap_or(0.005);
        let gap = 5.0 * dt_s;
        Self {
            gyro_cum: Cumulative::new(&s.t_s, &gyro, gap),
            accel_cum: Cumulative::new(&s.t_s, &accel, gap),
            accel_sq_cum: Cumulative::new(
                &s.t_s,
                &accel.iter().map(|a| Vector3::new(a.norm_squared(), 0.0, 0.0)).collect::<Vec<_>>(),
                gap,
            ),
            s,
            gyro,
            accel,
        }
    }
}

/// Odometry intervals: time, duration, wheel increments (m).
struct Odo<'a> {
    s: &'a Series<2>,
    /// `(t_start, t_end, dL, dR)` of each interval without a gap.
    iv: Vec<(f64, f64, f64, f64)>,
    axle_m: f64,
}

impl<'a> Odo<'a> {
    fn new(s: &'a Series<2>, axle_m: f64) -> Option<Self> {
        let dts: Vec<f64> = s.t_s.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > 0.0).collect();
        let med = median(&dts)?;
        let iv: Vec<(f64, f64, f64, f64)> = (1..s.t_s.len())
            .filter(|&k| {
                let dt = s.t_s[k] - s.t_s[k - 1];
                dt > 0.0 && dt <= 3.0 * med
            })
            .map(|k| (s.t_s[k - 1], s.t_s[k], s.v[k][0] - s.v[k - 1][0], s.v[k][1] - s.v[k - 1][1]))
            .collect();
        Some(Self { s, iv, axle_m })
    }

    /// RMS of the turn rate (rad/s).
    fn turn_rms(&self) -> f64 {
        let n = self.iv.len().max(1) as f64;
        (self.iv.iter().map(|(a, b, l, r)| ((l - r) / self.axle_m / (b - a)).powi(2)).sum::<f64>() / n).sqrt()
    }
}

// ---------------------------------------------------------------------------------------------
// Accelerometer: gravity

struct Gravity {
    /// The mean specific force is near −z with a plausible norm.
    ok: bool,
    /// The norm is g (the unit is right; the direction may not be).
    norm_ok: bool,
    /// Gravity reads along +z (the mean specific force, m/s²): an IMU with z up.
    z_up: Option<Vector3<f64>>,
}

const AXES: [&str; 3] = ["x", "y", "z"];

fn gravity(r: &mut Report, d: &Data, imu: &Imu<'_>) -> Option<Gravity> {
    let n = imu.accel.len();
    if n < 20 {
        r.estimate("accel.gravity", none("fewer than 20 IMU samples"));
        return None;
    }
    let path = &imu.s.path;
    let mean = imu.accel.iter().sum::<Vector3<f64>>() / n as f64;
    let norms: Vec<f64> = imu.accel.iter().map(Vector3::norm).collect();
    let norm = median(&norms).unwrap_or(0.0);
    r.estimate(
        "accel.mean_m_per_s2",
        json!({"value": [num(mean.x), num(mean.y), num(mean.z)], "median_norm": num(norm), "unit": "m/s^2"}),
    );
    let g = 9.806_65;
    // Units: the median norm of the specific force of a ground robot is g within a few %.
    for (lo, hi, unit, factor) in [(0.8, 1.25, "g", g), (800.0, 1250.0, "mg", g * 1e-3)] {
        if (lo..hi).contains(&norm) {
            r.add(
                "accel_units",
                Severity::Error,
                path,
                format!("the accelerometer's median norm is {norm:.4}: it reads in {unit}, not m/s²"),
                json!({"median_norm": norm}),
                format!("multiply the columns ax, ay, az by {factor}"),
            );
            r.undo_last(&[Fix::Scale(Stream::Accel, factor)]);
            return Some(Gravity { ok: false, norm_ok: false, z_up: None });
        }
    }
    if !(0.85 * g..1.15 * g).contains(&norm) {
        r.add(
            "accel_scale",
            Severity::Warning,
            path,
            format!("the accelerometer's median norm is {norm:.3} m/s², not g = 9.81 m/s² (±15 %): a unit or scale mistake"),
            json!({"median_norm_m_per_s2": norm}),
            if norm > 0.01 {
                format!("scale the columns ax, ay, az by {:.5}", g / norm)
            } else {
                "the accelerometer reads (almost) nothing: check that it is logged into ax, ay, az".into()
            },
        );
        return Some(Gravity { ok: false, norm_ok: false, z_up: None });
    }
    // Direction: at rest the specific force is −Rᵀ·[0, 0, g]; on any drivable slope (< 60°) the
    // mean points along −z of FRD.
    let (j, big) = (0..3).map(|j| (j, mean[j])).max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    let tilt = (-mean.z / mean.norm()).clamp(-1.0, 1.0).acos();
    r.estimate("accel.mean_tilt_rad", est(tilt, f64::NAN, "rad"));
    if j == 2 && big < 0.0 && tilt < 60f64.to_radians() {
        return Some(Gravity { ok: true, norm_ok: true, z_up: None });
    }
    if j == 2 && big > 0.0 {
        // Turned over or mirrored: the gyro and the odometry tell which (`turned_over`).
        return Some(Gravity { ok: false, norm_ok: true, z_up: Some(mean) });
    }
    // Another axis than z carries gravity: the axes are permuted.
    let sign = if big > 0.0 { "+" } else { "−" };
    let col = ["ax", "ay", "az"][j];
    let _ = d;
    r.add(
        "gravity_direction",
        Severity::Error,
        path,
        format!(
            "the mean specific force is [{:.2}, {:.2}, {:.2}] m/s²: gravity reads along {sign}{} ({col} ≈ {big:.2}); FRD at rest reads az ≈ −9.81. Likely: the IMU's axes are permuted: the body's down axis is the sensor's {sign}{} axis",
            mean.x,
            mean.y,
            mean.z,
            AXES[j],
            AXES[j]
        ),
        json!({"mean_m_per_s2": [mean.x, mean.y, mean.z], "tilt_from_down_rad": tilt}),
        format!("reorder the IMU columns so that az = {sign}{col} of the sensor, negated to read −9.81 at rest"),
    );
    Some(Gravity { ok: false, norm_ok: true, z_up: None })
}

/// Gravity reads along +z. A proper rotation of the whole IMU by 180° about a horizontal axis
/// (mounted upside down) also turns the gyro's z against the odometry, and one of x (pitched
/// over) or y (rolled over) with it; a mirror (az alone, or acceleration logged instead of
/// specific force) leaves the gyro agreeing with the odometry.
fn turned_over(
    r: &mut Report,
    d: &Data,
    g: &Gravity,
    turn: Option<&Turn>,
    mag_rot: Option<(f64, f64)>,
    cen: Option<&Centripetal>,
) {
    let Some(mean) = g.z_up else { return };
    let path = d.imu.as_ref().map(|s| s.path.clone()).unwrap_or_default();
    let go = turn.filter(|t| t.column == 2).map_or(0, |t| vote(Some((t.k, t.k_se))));
    let gm = vote(mag_rot);
    // Which horizontal axis turned with z: `ay ≈ v·ω` (lateral) or `ax ≈ v̇` (forward) has the
    // wrong sign (a slope far from ±1 is gravity leaking in on a slope: no vote).
    let fit = |s: (f64, f64)| if s.0.abs() < 3.0 { vote(Some(s)) } else { 0 };
    let lat = cen.map_or(0, |c| fit(c.lat_odo));
    let fwd = cen.and_then(|c| c.forward).filter(|f| f.0 == 0).map_or(0, |f| fit((f.1, f.2)));
    let evidence = json!({
        "mean_m_per_s2": [mean.x, mean.y, mean.z],
        "gyro_vs_odometry": turn.map(|t| vec![num(t.k), num(t.k_se)]),
        "magnetometer_vs_gyro": mag_rot.map(|(a, b)| vec![num(a), num(b)]),
        "accel_lateral_vs_odometry": cen.map(|c| vec![num(c.lat_odo.0), num(c.lat_odo.1)]),
        "accel_forward": cen.and_then(|c| c.forward).map(|f| vec![num(f.1), num(f.2)]),
    });
    let head = format!(
        "the mean specific force is [{:.2}, {:.2}, {:.2}] m/s²: gravity reads along +z; FRD at rest reads az ≈ −9.81",
        mean.x, mean.y, mean.z
    );
    // A rotation by 180° about x negates ay, about y ax: when both agree with the odometry, no
    // mount explains gz's disagreement, which is then a second mistake beside az's.
    let mount = go < 0 && !(lat > 0 && fwd > 0);
    if mount {
        let pi = std::f64::consts::PI;
        let (axis, key, cols) = match (lat, fwd) {
            (l, f) if l < 0 && f >= 0 => {
                ("rolled over (180° about x: y and z negated)", Some("roll_rad"), "gy, gz, ay, az")
            }
            (l, f) if f < 0 && l >= 0 => {
                ("pitched over (180° about y: x and z negated)", Some("pitch_rad"), "gx, gz, ax, az")
            }
            // On slopes gravity's leak hides the forward and lateral accelerations.
            _ => (
                "rolled or pitched over (180° about x or y; braking from a straight run makes ax negative in FRD: that tells which)",
                None,
                "gy, gz, ay, az (rolled) or gx, gz, ax, az (pitched)",
            ),
        };
        // The magnetometer turned with the gyro: it sits in the IMU and `[magnetometer_mount]`
        // (default `[imu_mount]`) follows; against it: a separate magnetometer, left as it is.
        let mag = match gm {
            1 => " The magnetometer turns with the gyro: it is in the IMU, and the mount applies to it too.",
            -1 => {
                " The magnetometer does not turn with the gyro: it is mounted apart; keep its axes with [magnetometer_mount] = identity."
            }
            _ => "",
        };
        r.add(
            "gravity_direction",
            Severity::Error,
            &path,
            format!(
                "{head}, and gz runs against the odometry's turn rate: the IMU is mounted upside down, {axis}; a rotation, not a mirror.{mag}"
            ),
            evidence,
            format!("[imu_mount] {} = {pi} (or negate the columns {cols})", key.unwrap_or("roll_rad or pitch_rad")),
        );
        if let Some(key) = key {
            r.key("imu_mount", key, format!("{pi}"));
            if gm < 0 {
                r.key("magnetometer_mount", "roll_rad", "0.0".into());
            }
            // The rotation by 180° negates the two axes other than its own, in the gyro, the
            // accelerometer and (when it sits in the IMU) the magnetometer.
            let [a, b] = if key == "roll_rad" { [1, 2] } else { [0, 2] };
            let mut fixes = Vec::new();
            for st in [Stream::Gyro, Stream::Accel].into_iter().chain((gm > 0).then_some(Stream::Mag)) {
                fixes.extend([Fix::Negate(st, a), Fix::Negate(st, b)]);
            }
            r.undo_last(&fixes);
        }
    } else {
        let why = if go < 0 {
            "while ax and ay agree with the odometry (no rotation of the IMU negates z alone): the accelerometer's z axis alone is mirrored, or the log holds acceleration = gravity instead of specific force; gz's disagreement with the odometry is a second mistake, checked with az undone"
        } else {
            "while gz agrees with the odometry: the accelerometer's z axis alone is mirrored, or the log holds acceleration = gravity instead of specific force"
        };
        r.add(
            "gravity_direction",
            Severity::Error,
            &path,
            format!("{head}, {why}"),
            evidence,
            "negate the column az (or all three of ax, ay, az if the log holds gravity instead of specific force)".into(),
        );
        // az first: if ax and ay were negated too, the next pass finds them.
        r.undo_last(&[Fix::Negate(Stream::Accel, 2)]);
    }
}

// ---------------------------------------------------------------------------------------------
// Gyro against odometry

/// The gyro's yaw agreement with the odometry.
struct Turn {
    /// Best gyro column and its slope against the odometry's turn rate, with its error.
    column: usize,
    k: f64,
    k_se: f64,
}

fn turn_rate(
    r: &mut Report,
    _d: &Data,
    imu: &Imu<'_>,
    odo: &Odo<'_>,
    mag_rot: Option<(f64, f64)>,
    cen: Option<&Centripetal>,
) -> Option<Turn> {
    if odo.turn_rms() < 0.05 || odo.iv.len() < 40 {
        r.estimate("gyro.turn_slope", none("the odometry does not turn enough (RMS turn rate < 0.05 rad/s)"));
        return None;
    }
    let path = &imu.s.path;
    let mut fits = Vec::new();
    for j in 0..3 {
        let rows: Vec<(Vec<f64>, f64)> = odo
            .iv
            .iter()
            .filter_map(|&(a, b, l, rr)| {
                let dg = imu.gyro_cum.delta(a, b)?[j] / (b - a);
                Some((vec![1.0, (l - rr) / odo.axle_m / (b - a)], dg))
            })
            .collect();
        fits.push(ols(&rows, HAC_LAG));
    }
    // A column that does not vary has no t (0/0): the least.
    let t_of = |f: &stats::Fit| if f.t(1).is_nan() { 0.0 } else { f.t(1).abs() };
    let (column, fit) = fits
        .iter()
        .enumerate()
        .filter_map(|(j, f)| f.as_ref().map(|f| (j, f)))
        .max_by(|a, b| t_of(a.1).total_cmp(&t_of(b.1)))?;
    let (k, k_se) = (fit.beta[1], fit.se(1));
    r.estimate("gyro.turn_slope", json!({"value": num(k), "se": num(k_se), "column": (["gx", "gy", "gz"][column]), "unit": "-", "r2": num(fit.r2)}));
    if t_of(fit) < SIGNIFICANCE {
        // The odometry turns, and no column follows it: with a slope surely below a half in
        // every column, the gyro does not see the turns (dead, disconnected, a column of noise
        // or zeros), or the odometry's turns are not the robot's. fuse would take the heading
        // from the gyro alone between the magnetometer's and the fixes' corrections.
        let sure = fits.iter().flatten().all(|f| f.beta[1].abs() + 3.0 * f.se(1) < 0.5);
        if sure {
            r.add(
                "gyro_sees_no_turns",
                Severity::Error,
                path,
                format!(
                    "the odometry turns (RMS turn rate {:.3} rad/s), and no gyro column follows it (the closest, {}: slope {k:.3} ± {k_se:.3}): the gyro is dead or disconnected, or its columns hold noise or zeros; or the odometry's turns are not the robot's",
                    odo.turn_rms(),
                    ["gx", "gy", "gz"][column]
                ),
                json!({"turn_rms_rad_per_s": odo.turn_rms(), "column": (["gx", "gy", "gz"][column]), "slope": num(k), "se": num(k_se)}),
                "check the gyro's wiring and the columns of imu.csv (rad/s, FRD); if the gyro is sound, the wheels' distances".into(),
            );
        }
        return None;
    }
    let col = ["gx", "gy", "gz"][column];
    if column != 2 {
        r.add(
            "gyro_axes",
            Severity::Error,
            path,
            format!(
                "the odometry's turn rate shows in the column {col} (slope {k:.3} ± {k_se:.3}), not in gz: the gyro's axes are permuted"
            ),
            json!({"column": col, "slope": k, "se": k_se}),
            format!("put the sensor's {col} (negated if the slope is negative) into the column gz, and reorder the others to FRD"),
        );
    }
    let a = k.abs();
    if column == 2 && !(0.5..2.0).contains(&a) {
        turn_units(r, imu, odo, a, k_se, mag_rot, cen);
    }
    Some(Turn { column, k, k_se })
}

/// The gyro reads `a` times the odometry's turn rate, far from 1: which sensor's unit? A gyro
/// scaled by `f` turns the magnetometer's rotation slope into `1/f` and leaves the
/// accelerometer's `ax ≈ v̇` alone; distances scaled by `f` do the opposite. The factor then
/// names the unit.
fn turn_units(
    r: &mut Report,
    imu: &Imu<'_>,
    odo: &Odo<'_>,
    a: f64,
    a_se: f64,
    mag_rot: Option<(f64, f64)>,
    cen: Option<&Centripetal>,
) {
    let pi = std::f64::consts::PI;
    // (the gyro's or the odometry's factor against the right unit, the unit)
    let gyro_units = [
        (180.0 / pi, "°/s"),
        (1000.0, "mrad/s"),
        (1.0 / (2.0 * pi), "rev/s"),
        (60.0 / (2.0 * pi), "rpm"),
        (180_000.0 / pi, "m°/s"),
    ];
    let odo_units = [(100.0, "cm"), (1000.0, "mm"), (1.0 / 0.0254, "inches")];
    // Votes from a slope `s` that is 1 for a right gyro and `1/a` for a scaled one (the
    // magnetometer's rotation), or 1 for right distances and `a` for scaled ones (`ax ≈ v̇`,
    // whose right value is below 1 where the IMU filters).
    let near = |s: (f64, f64), scaled: f64| -> Option<bool> {
        (s.0 > 0.0 && s.0 > SIGNIFICANCE * s.1).then(|| (s.0 / scaled).ln().abs() < s.0.ln().abs())
    };
    let gyro_by_mag = mag_rot.and_then(|s| near(s, 1.0 / a));
    let odo_by_accel = cen.and_then(|c| c.forward).filter(|f| f.0 == 0).and_then(|f| near((f.1, f.2), a));
    let gyro_says = match (gyro_by_mag, odo_by_accel) {
        (Some(true), Some(false) | None) | (None, Some(false)) => Some(true),
        (Some(false) | None, Some(true)) | (Some(false), None) => Some(false),
        _ => None,
    };
    let within = |f: f64, x: f64| (x / f - 1.0).abs() < 0.2;
    // The ratio names the unit when the odometry's own scale is right; when the other sensors
    // blame the gyro but the ratio names no unit (a wrong axle width beside it, say), the
    // magnetometer's rotation slope, which no wheel enters, may.
    let by_mag = || {
        mag_rot
            .filter(|m| gyro_says == Some(true) && m.0 > SIGNIFICANCE * m.1)
            .and_then(|m| gyro_units.iter().find(|(f, _)| within(*f, 1.0 / m.0)))
    };
    let gyro_unit = gyro_units.iter().find(|(f, _)| within(*f, a)).or_else(by_mag);
    let odo_unit = odo_units.iter().find(|(f, _)| within(*f, 1.0 / a));
    let evidence = json!({"ratio": a, "se": a_se,
        "magnetometer_rotation_slope": mag_rot.map(|(s, e)| vec![num(s), num(e)]),
        "accel_forward_slope": cen.and_then(|c| c.forward).map(|f| vec![num(f.1), num(f.2)])});
    // A unit found: which file, what it is in, who agrees, the columns to scale.
    let unit = match (gyro_says, gyro_unit, odo_unit) {
        (Some(true) | None, Some(&(f, u)), None) | (Some(true), Some(&(f, u)), Some(_)) => Some((
            "gyro_units",
            &imu.s.path,
            format!("it is in {u}, not rad/s"),
            if gyro_says == Some(true) { " (and the other sensors agree with the odometry)" } else { "" },
            format!("multiply the columns gx, gy, gz by {:.9}", 1.0 / f),
            Fix::Scale(Stream::Gyro, 1.0 / f),
        )),
        (Some(false) | None, None, Some(&(f, u))) | (Some(false), Some(_), Some(&(f, u))) => Some((
            "odometry_units",
            &odo.s.path,
            format!("the distances are in {u}, not metres"),
            if gyro_says == Some(false) { " (and the other sensors agree with the gyro)" } else { "" },
            format!("multiply the columns left, right by {:e}", 1.0 / f),
            Fix::Scale(Stream::Wheels, 1.0 / f),
        )),
        _ => None,
    };
    if let Some((check, path, what, agree, suggestion, fix)) = unit {
        r.add(
            check,
            Severity::Error,
            path,
            format!("the gyro reads {a:.4} ± {a_se:.4} times the odometry's turn rate{agree}: {what}"),
            evidence,
            suggestion,
        );
        r.undo_last(&[fix]);
    } else {
        let (who, path) = match gyro_says {
            Some(true) => ("the gyro's (the other sensors agree with the odometry)", &imu.s.path),
            Some(false) => ("the odometry's (the other sensors agree with the gyro)", &odo.s.path),
            None => ("the gyro's or the wheel distances'", &imu.s.path),
        };
        r.add(
            "turn_scale",
            Severity::Error,
            path,
            format!(
                "the gyro reads {a:.4} ± {a_se:.4} times the odometry's turn rate: a unit mistake in {who}, by no common unit"
            ),
            evidence,
            "check the gyro's unit (rad/s) and the odometry's (metres, or ticks with [robot] ticks_per_turn and wheel_radius_m)".into(),
        );
    }
}

/// One wheel's distance negated: the gyro's yaw `∫gz = α·Δs_L + β·Δs_R + c·Δt` needs `α > 0 >
/// β` (Eq. (13)); both of one sign, each significant, is one wheel running backwards (both
/// negative: the left; both positive: the right). `true` when found (the turn checks are
/// skipped then: the odometry's turn rate is its speed).
fn wheel_signs(r: &mut Report, imu: &Imu<'_>, odo: &Odo<'_>) -> bool {
    let rows: Vec<(Vec<f64>, f64)> = odo
        .iv
        .iter()
        .filter_map(|&(a, b, l, rr)| Some((vec![l, rr, b - a], imu.gyro_cum.delta(a, b)?.z)))
        .collect();
    let Some(f) = ols(&rows, HAC_LAG) else { return false };
    let (al, be) = (f.beta[0], f.beta[1]);
    let sig = f.t(0).abs() > SIGNIFICANCE && f.t(1).abs() > SIGNIFICANCE;
    // The two coefficients are ±1/b each: of one size within a factor of 2.
    if !(sig && al * be > 0.0 && (0.5..2.0).contains(&(al / be).abs())) {
        return false;
    }
    let (wheel, col) =
        if al < 0.0 { ("left", "left (ticks_left)") } else { ("right", "right (ticks_right)") };
    r.add(
        "wheel_sign",
        Severity::Error,
        &odo.s.path,
        format!(
            "the gyro's yaw follows {al:.2} ± {:.2} times the left wheel's distance and {be:.2} ± {:.2} times the right's; Eq. (13) needs +1/b and −1/b: the {wheel} wheel's distance is negated (it shrinks when the wheel rolls forward)",
            f.se(0),
            f.se(1)
        ),
        json!({"left_coefficient": al, "left_se": f.se(0), "right_coefficient": be, "right_se": f.se(1)}),
        format!("negate the column {col} of odometry.csv"),
    );
    true
}

/// Effective axle width and right/left wheel scale: `∫gz = α·Δs_L − β·Δs_R + c·Δt` over the
/// odometry intervals, `b_eff = 1/α`, `right_scale = β/α` (Eq. (13) with a scale per wheel).
fn geometry(r: &mut Report, d: &Data, imu: &Imu<'_>, odo: &Odo<'_>, tau: f64) {
    let path = &odo.s.path;
    let rows: Vec<(Vec<f64>, f64)> = odo
        .iv
        .iter()
        .filter_map(|&(a, b, l, rr)| {
            let dg = imu.gyro_cum.delta(a + tau, b + tau)?.z;
            Some((vec![l, -rr, b - a], dg))
        })
        .collect();
    let Some(f) = ols(&rows, HAC_LAG) else { return };
    let (al, be) = (f.beta[0], f.beta[1]);
    if al * be <= 0.0 {
        return; // signs disagree: the handedness checks report it
    }
    let (al, be) = (al.abs(), be.abs());
    let b_eff = 1.0 / al;
    let b_se = f.se(0) / (al * al);
    let ratio = be / al;
    let v = f.cov[(1, 1)] / (al * al) + be * be * f.cov[(0, 0)] / al.powi(4)
        - 2.0 * be * f.cov[(0, 1)] / al.powi(3);
    let ratio_se = v.max(0.0).sqrt();
    r.estimate("geometry.axle_width_m", est(b_eff, b_se, "m"));
    r.estimate("geometry.right_scale", est(ratio, ratio_se, "-"));
    r.estimate("gyro.bias_z_from_turns_rad_per_s", est(f.beta[2], f.se(2), "rad/s"));
    let rms = d.robot.params().gyro.rms_rad_per_s;
    let (c, c_se) = (f.beta[2], f.se(2));
    if c.abs() > SIGNIFICANCE * c_se && c.abs() > 0.5 * rms {
        let fix = r.gyro_bias_key(d, [None, None, Some(c)]);
        r.add(
            "gyro_bias",
            Severity::Warning,
            &imu.s.path,
            format!(
                "gz reads {c:.5} ± {c_se:.5} rad/s more than the odometry's turn rate explains (the intercept of the fit), more than half its configured RMS {rms} rad/s: a gyro bias"
            ),
            json!({"bias_z_rad_per_s": c, "se": c_se}),
            fix,
        );
    }
    let b = odo.axle_m;
    if ((b_eff - b) / b).abs() > 0.03 && ((b_eff - b) / b_se).abs() > SIGNIFICANCE {
        r.add(
            "axle_width",
            Severity::Warning,
            &d.robot_path,
            format!(
                "the gyro's turn rate implies an effective axle width of {b_eff:.5} ± {b_se:.5} m, [robot] axle_width_m is {b} m ({:+.1} %); skid-steer robots often differ from their geometric track",
                100.0 * (b_eff / b - 1.0)
            ),
            json!({"axle_width_m": b_eff, "se": b_se, "configured_m": b}),
            format!("[robot] axle_width_m = {b_eff:.5}"),
        );
        r.key("robot", "axle_width_m", format!("{b_eff:.5}"));
    }
    let old = d.robot.odometry.and_then(|o| o.right_scale).unwrap_or(1.0);
    if (ratio - 1.0).abs() > 0.01 && ((ratio - 1.0) / ratio_se).abs() > SIGNIFICANCE {
        let new = old * ratio;
        let radius = if d.odo_ticks { " (or wheel_radius_right_m for the tick counts)" } else { "" };
        r.add(
            "wheel_ratio",
            Severity::Warning,
            path,
            format!(
                "the right wheel's distance needs a factor {ratio:.4} ± {ratio_se:.4} to match the gyro (from {} intervals): the wheels' effective radii differ",
                f.n
            ),
            json!({"right_scale": ratio, "se": ratio_se, "configured": old}),
            format!("[odometry] right_scale = {new:.5}{radius}"),
        );
        r.key("odometry", "right_scale", format!("{new:.5}"));
    }
}

// How many times its configured RMS a gyro axis may spread while the wheels stand still before
// the robot is taken to be moving: the stream's rule for a rest calibration, the same here.
use locfuse_core::stream::REST_SPREAD_RMS;

/// Gyro bias from the stretches where both wheels stand still for at least 1 s.
fn gyro_bias_at_rest(r: &mut Report, d: &Data, imu: &Imu<'_>, odo: &Odo<'_>) {
    let s = odo.s;
    let mut rest: Vec<(f64, f64)> = Vec::new();
    let mut start: Option<usize> = None;
    for k in 1..=s.t_s.len() {
        // Standing still: the reading did not change at all (bit for bit).
        let still = k < s.t_s.len() && s.v[k].map(f64::to_bits) == s.v[k - 1].map(f64::to_bits);
        match (still, start) {
            (true, None) => start = Some(k - 1),
            (false, Some(i)) => {
                // Leave out 0.2 s at each end: the robot may be stopping or starting.
                let (a, b) = (s.t_s[i] + 0.2, s.t_s[k - 1] - 0.2);
                if b - a >= 0.6 {
                    rest.push((a, b));
                }
                start = None;
            }
            _ => {}
        }
    }
    let samples: Vec<&Vector3<f64>> = imu
        .s
        .t_s
        .iter()
        .zip(&imu.gyro)
        .filter(|(t, _)| rest.iter().any(|(a, b)| (*a..=*b).contains(*t)))
        .map(|(_, g)| g)
        .collect();
    if samples.len() < 100 {
        r.estimate("gyro.bias_at_rest_rad_per_s", none("less than 100 IMU samples with the wheels at rest"));
        return;
    }
    let n = samples.len() as f64;
    let mean = samples.iter().copied().sum::<Vector3<f64>>() / n;
    let var =
        samples.iter().map(|g| (*g - mean).component_mul(&(*g - mean))).sum::<Vector3<f64>>() / (n - 1.0);
    let se = var.map(|v| (v / n).sqrt());
    let rest_s: f64 = rest.iter().map(|(a, b)| b - a).sum();
    r.estimate(
        "gyro.bias_at_rest_rad_per_s",
        json!({"value": [num(mean.x), num(mean.y), num(mean.z)], "se": [num(se.x), num(se.y), num(se.z)],
               "unit": "rad/s", "rest_s": num(rest_s), "samples": samples.len()}),
    );
    let rms = d.robot.params().gyro.rms_rad_per_s;
    // Still wheels with a gyro that turns: the robot moved on wheels that did not (a dead or
    // lifted odometer, the wheels slipping); their mean is a turn, not a bias (a dead odometer
    // while the robot turned suggested a z bias of −0.117 rad/s, which would corrupt fuse).
    let spread = var.map(f64::sqrt);
    if let Some(j) = (0..3).find(|&j| spread[j] > REST_SPREAD_RMS * rms) {
        r.add(
            "moving_at_rest",
            Severity::Warning,
            &s.path,
            format!(
                "both wheels stand still for {rest_s:.1} s while the gyro's {} spreads by {:.5} rad/s, more than {REST_SPREAD_RMS} times its configured RMS {rms} rad/s: the robot moved on wheels that did not (a dead or lifted odometer, slipping wheels); no gyro bias is taken from these stretches",
                ["gx", "gy", "gz"][j],
                spread[j]
            ),
            json!({"rest_s": rest_s, "column": (["gx", "gy", "gz"][j]), "spread_rad_per_s": spread[j], "rms_rad_per_s": rms}),
            "check the odometer (its distances stay constant while the robot turns)".into(),
        );
        return;
    }
    let big = (0..3).any(|i| mean[i].abs() > SIGNIFICANCE * se[i] && mean[i].abs() > 0.5 * rms);
    if big {
        let fix = r.gyro_bias_key(d, [Some(mean.x), Some(mean.y), Some(mean.z)]);
        r.add(
            "gyro_bias",
            Severity::Warning,
            &imu.s.path,
            format!(
                "at rest ({rest_s:.1} s) the gyro reads [{:.5}, {:.5}, {:.5}] ± [{:.5}, {:.5}, {:.5}] rad/s, more than half its configured RMS {rms} rad/s",
                mean.x, mean.y, mean.z, se.x, se.y, se.z
            ),
            json!({"bias_rad_per_s": [mean.x, mean.y, mean.z], "se": [se.x, se.y, se.z], "rest_s": rest_s}),
            fix,
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Clock offsets

/// Why [`best_lag`] found none.
const NO_LAG: &str = "not identifiable within ±2 s: too few overlapping samples, or no lag fits better than the \
                      others (a flat cost, or its least at the edge)";

/// The largest clock offset [`best_lag`] looks for (s).
const MAX_LAG_S: f64 = 2.0;

/// The lag `τ` (s) that best aligns `resid(τ)` (a sum of squares), scanned over ±2 s, refined
/// by a parabola; the standard error from the spread over five segments of the log. `None`
/// where the cost does not vary with the lag, or is least at ±2 s.
fn best_lag(
    t_range: (f64, f64),
    resid: &dyn Fn(f64, (f64, f64)) -> Option<f64>,
) -> Option<(f64, f64, usize)> {
    // A coarse scan over ±2 s in 20 ms, then a fine one in 2 ms around its best, then a
    // parabola through the best three.
    let scan = |seg: (f64, f64)| -> Option<f64> {
        let argmin = |taus: &mut dyn Iterator<Item = f64>| -> Option<Vec<(f64, f64)>> {
            let mut vals = Vec::new();
            for tau in taus {
                vals.push((tau, resid(tau, seg)?));
            }
            Some(vals)
        };
        let coarse = argmin(&mut (-100..=100).map(|i| f64::from(i) * 0.02))?;
        let c = coarse.iter().min_by(|a, b| a.1.total_cmp(&b.1))?.0;
        // A cost that does not vary with the lag (a sensor of zeros) has its "minimum" at the
        // first lag, the edge: no lag is told from the others. A minimum at the edge is not one
        // within the search either.
        let (lo, hi) =
            coarse.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v.1), h.max(v.1)));
        if hi - lo <= 1e-9 * hi.abs() || c.abs() >= MAX_LAG_S - 1e-9 {
            return None;
        }
        let step = 0.002;
        let fine = argmin(&mut (-15..=15).map(|i| c + f64::from(i) * step))?;
        let i = fine.iter().enumerate().min_by(|a, b| a.1.1.total_cmp(&b.1.1))?.0;
        let tau = fine[i].0;
        if i == 0 || i + 1 == fine.len() {
            return Some(tau);
        }
        let (a, b, c) = (fine[i - 1].1, fine[i].1, fine[i + 1].1);
        let den = a - 2.0 * b + c;
        Some(if den > 0.0 { tau + 0.5 * step * (a - c) / den } else { tau })
    };
    let all = scan(t_range)?;
    let k = 8;
    let w = (t_range.1 - t_range.0) / f64::from(k);
    let seg: Vec<f64> = (0..k)
        .filter_map(|i| scan((t_range.0 + f64::from(i) * w, t_range.0 + f64::from(i + 1) * w)))
        .collect();
    let (_, se) = stats::mean_se(&seg)?;
    Some((all, se, seg.len()))
}

/// The odometry's clock offset (s) to apply before the geometry fit: the estimate when it is
/// significant, else 0; `None` when it cannot be estimated.
fn clock_offset_odometry(
    r: &mut Report,
    d: &Data,
    imu: &Imu<'_>,
    odo: &Odo<'_>,
    turn: Option<&Turn>,
) -> Option<f64> {
    let Some(turn) = turn.filter(|t| t.column == 2 && (0.5..2.0).contains(&t.k.abs())) else {
        r.estimate("time_offsets.odometry_s", none("no usable gyro/odometry turn agreement"));
        return None;
    };
    let k = turn.k;
    let resid = |tau: f64, seg: (f64, f64)| -> Option<f64> {
        let mut s = 0.0;
        let mut n = 0;
        for &(a, b, l, rr) in odo.iv.iter().filter(|iv| iv.0 >= seg.0 && iv.1 <= seg.1) {
            if let Some(g) = imu.gyro_cum.delta(a + tau, b + tau) {
                s += (g.z - k * (l - rr) / odo.axle_m).powi(2);
                n += 1;
            }
        }
        (n >= 20).then_some(s / f64::from(n))
    };
    let span = (odo.s.t_s[0] + 2.0, odo.s.t_s[odo.s.t_s.len() - 1] - 2.0);
    if span.1 - span.0 < 10.0 {
        r.estimate("time_offsets.odometry_s", none("the log is too short (< 14 s)"));
        return None;
    }
    let Some((tau, se, _)) = best_lag(span, &resid) else {
        r.estimate("time_offsets.odometry_s", none(NO_LAG));
        return None;
    };
    r.estimate("time_offsets.odometry_s", est(tau, se, "s"));
    let old = d.robot.time_offsets.and_then(|o| o.odometry_s).unwrap_or(0.0);
    if tau.abs() > 0.02 && tau.abs() > SIGNIFICANCE * se {
        let what = "the odometry's turns match the gyro's";
        clock_finding(r, &odo.s.path, "odometry_s", what, (tau, se, old), json!({}));
        return Some(tau);
    }
    Some(0.0)
}

/// A `clock_offset` finding: `what` matches the IMU `tau ± se` s later (or earlier); the
/// suggestion `[time_offsets] key = old + tau`. `extra`: more evidence (an object).
fn clock_finding(
    r: &mut Report,
    path: &Path,
    key: &str,
    what: &str,
    (tau, se, old): (f64, f64, f64),
    extra: Value,
) {
    let mut evidence = json!({"offset_s": tau, "se": se});
    if let (Some(e), Value::Object(x)) = (evidence.as_object_mut(), extra) {
        e.extend(x);
    }
    r.add(
        "clock_offset",
        Severity::Warning,
        path,
        format!(
            "{what} {:.3} ± {se:.3} s {}: the stamps of {} are offset from the IMU's",
            tau.abs(),
            if tau > 0.0 { "later" } else { "earlier" },
            path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned())
        ),
        evidence,
        format!("[time_offsets] {key} = {:.4}", old + tau),
    );
    r.key("time_offsets", key, format!("{:.4}", old + tau));
}

/// Intervals between consecutive magnetometer samples: `(t0, t1, Δm, m̄)`. `m̄` is the mean of the
/// samples over `half_window_s` either side of the interval (at least the two ends), where no gap
/// falls inside. A window symmetric about the interval keeps the noise of `m̄` uncorrelated with
/// that of `Δm`, and averaging it down keeps the regressor `m̄ × θ` of the rotation fits from
/// being diluted by the magnetometer's noise (errors in variables): where little of the field
/// turns in the body (6 µT on the simulated 30° plane, against 2 µT of noise per sample), the
/// two-sample mean shrinks the rotation slope to 0.6–0.75, and a mirrored magnetometer there
/// (slope −0.6 to −0.75 ± 0.17) to below the 5 SE of a finding. Averaging over 0.1 s either
/// side (two more samples each side at 15 Hz) brings it to 0.86–0.97 ± 0.13. A longer window
/// shrinks the part that turns during it instead: on level ground, where the field's
/// horizontal part is large, the slope comes out 2.5–4 % above 1 in fast turns (against
/// 0–1.5 % with one sample either side), which leaves its sign, all the check uses, alone.
fn mag_steps(m: &Series<3>, half_window_s: f64) -> Vec<(f64, f64, Vector3<f64>, Vector3<f64>)> {
    let dts: Vec<f64> = m.t_s.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > 0.0).collect();
    let med = median(&dts).unwrap_or(0.1);
    let n = m.t_s.len();
    // Samples either side of the interval beyond its two ends.
    #[expect(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "a small count of samples")]
    let h = if half_window_s > 0.0 { (half_window_s / med).ceil().clamp(1.0, 1000.0) as usize } else { 0 };
    let mut cum = Vec::with_capacity(n + 1);
    cum.push(Vector3::zeros());
    for v in &m.v {
        let last = cum[cum.len() - 1];
        cum.push(last + Vector3::from(*v));
    }
    (1 + h..n.saturating_sub(h))
        .filter(|&j| {
            let dt = m.t_s[j] - m.t_s[j - 1];
            let (a, b) = (j - 1 - h, j + h);
            dt > 0.0 && dt <= 3.0 * med && m.t_s[b] - m.t_s[a] <= 1.5 * med * (b - a) as f64
        })
        .map(|j| {
            let (a, b) = (j - 1 - h, j + h);
            let mean = (cum[b + 1] - cum[a]) / (b + 1 - a) as f64;
            (m.t_s[j - 1], m.t_s[j], Vector3::from(m.v[j]) - Vector3::from(m.v[j - 1]), mean)
        })
        .collect()
}

fn clock_offset_mag(r: &mut Report, d: &Data, imu: &Imu<'_>, m: &Series<3>) {
    let steps = mag_steps(m, 0.0);
    let resid = |tau: f64, seg: (f64, f64)| -> Option<f64> {
        let mut s = 0.0;
        let mut n = 0;
        for (a, b, dm, mm) in steps.iter().filter(|x| x.0 >= seg.0 && x.1 <= seg.1) {
            if let Some(th) = imu.gyro_cum.delta(a + tau, b + tau) {
                s += (dm - mm.cross(&th)).norm_squared();
                n += 1;
            }
        }
        (n >= 20).then_some(s / f64::from(n))
    };
    if m.t_s.len() < 50 || m.t_s[m.t_s.len() - 1] - m.t_s[0] < 14.0 {
        r.estimate("time_offsets.magnetometer_s", none("the log is too short (< 14 s)"));
        return;
    }
    let span = (m.t_s[0] + 2.0, m.t_s[m.t_s.len() - 1] - 2.0);
    let Some((tau, se, _)) = best_lag(span, &resid) else {
        r.estimate("time_offsets.magnetometer_s", none(NO_LAG));
        return;
    };
    let (Some(r0), Some(rt)) = (resid(0.0, span), resid(tau, span)) else { return };
    if se > 0.1 {
        r.estimate(
            "time_offsets.magnetometer_s",
            json!({"value": null, "se": num(se), "reason": "not identifiable: the field turns too little in the body (a small horizontal part)"}),
        );
        return;
    }
    r.estimate("time_offsets.magnetometer_s", est(tau, se, "s"));
    let old = d.robot.time_offsets.and_then(|o| o.magnetometer_s).unwrap_or(0.0);
    if tau.abs() > 0.05 && tau.abs() > SIGNIFICANCE * se {
        let what = "the magnetometer's rotation matches the gyro's";
        let extra = json!({"residual_at_0": r0, "residual_at_offset": rt});
        clock_finding(r, &m.path, "magnetometer_s", what, (tau, se, old), extra);
    }
}

// ---------------------------------------------------------------------------------------------
// Rotation consistency between sensors: a vector fixed in the world changes in the body as
// `ḃ = b × ω`. Slope +1: the sensor's axes agree with the gyro's; −1: mirrored (an odd number of
// axes negated, or two swapped); near 0: permuted.

/// Half the span of the field's mean in the rotation fit (s): [`mag_steps`].
const MAG_ROTATION_HALF_WINDOW_S: f64 = 0.1;

fn mag_rotation(r: &mut Report, _d: &Data, imu: &Imu<'_>, m: &Series<3>) -> Option<(f64, f64)> {
    let obs: Vec<(Vector3<f64>, Vector3<f64>)> = mag_steps(m, MAG_ROTATION_HALF_WINDOW_S)
        .into_iter()
        .filter_map(|(a, b, dm, mm)| Some((dm, mm.cross(&imu.gyro_cum.delta(a, b)?))))
        .collect();
    let res = vector_slope(&obs, HAC_LAG);
    r.estimate(
        "magnetometer.rotation_slope",
        res.map_or_else(|| none("no rotation"), |(s, se)| est(s, se, "-")),
    );
    res
}

/// The gravity part of the specific force over a block `[a, a + BLOCK_S]` where the IMU was
/// quasi-static, with the own acceleration `[v̇, v·ω, 0]` of the odometry taken out where
/// there is one.
struct GravityProbe<'a, 'b> {
    imu: &'a Imu<'b>,
    /// Cumulative `[s, ψ, 0]` of the odometry: distance and turn.
    wheels: Option<Cumulative>,
}

impl<'a, 'b> GravityProbe<'a, 'b> {
    fn new(imu: &'a Imu<'b>, odo: Option<&Odo<'_>>) -> Self {
        let wheels = odo.map(|o| {
            let cum =
                o.s.v
                    .iter()
                    .map(|v| Vector3::new(0.5 * (v[0] + v[1]), (v[0] - v[1]) / o.axle_m, 0.0))
                    .collect();
            Cumulative::from_cumulative(&o.s.t_s, cum)
        });
        Self { imu, wheels }
    }

    fn at(&self, a: f64) -> Option<Vector3<f64>> {
        let w = BLOCK_S;
        let own = match &self.wheels {
            None => Vector3::zeros(),
            Some(c) => {
                let (p, m, n) =
                    (c.delta(a - w, a)? / w, c.delta(a, a + w)? / w, c.delta(a + w, a + 2.0 * w)? / w);
                Vector3::new((n.x - p.x) / (2.0 * w), m.x * m.y, 0.0)
            }
        };
        Some(self.imu.quasi_static(a, a + w)? - own)
    }
}

/// Consecutive [`BLOCK_S`] blocks where the IMU was quasi-static: the gravity part of the
/// specific force at the start and the end, `(f0, f1)` ([`GravityProbe`]), and the gyro's
/// rotation `θ` between the blocks' centres.
fn gravity_blocks(imu: &Imu<'_>, odo: Option<&Odo<'_>>) -> Vec<(Vector3<f64>, Vector3<f64>, Vector3<f64>)> {
    let t = &imu.s.t_s;
    let (Some(&t0), Some(&t1)) = (t.first(), t.last()) else { return Vec::new() };
    let w = BLOCK_S;
    let probe = GravityProbe::new(imu, odo);
    let mut out = Vec::new();
    let mut a = t0 + w;
    while a + 3.0 * w <= t1 {
        if let (Some(f0), Some(f1), Some(th)) =
            (probe.at(a), probe.at(a + w), imu.gyro_cum.delta(a + 0.5 * w, a + 1.5 * w))
        {
            out.push((f0, f1, th));
        }
        a += w;
    }
    out
}

/// The length of [`gravity_blocks`]' blocks (s).
const BLOCK_S: f64 = 0.1;

fn accel_rotation(r: &mut Report, _d: &Data, imu: &Imu<'_>, odo: Option<&Odo<'_>>) -> Option<(f64, f64)> {
    // Means over 0.1 s blocks smooth the noise; the gravity part rotates like any fixed vector.
    // Only where gravity has a horizontal part: on level ground what remains of the own
    // acceleration, which is not fixed in the world, would dominate.
    let min_xy = if odo.is_some() { 0.5 } else { 1.5 };
    let obs: Vec<(Vector3<f64>, Vector3<f64>)> = gravity_blocks(imu, odo)
        .into_iter()
        .filter_map(|(f0, f1, th)| {
            let f = 0.5 * (f0 + f1);
            (f.xy().norm() > min_xy).then(|| (f1 - f0, f.cross(&th)))
        })
        .collect();
    let res = vector_slope(&obs, HAC_LAG);
    r.estimate(
        "accel.rotation_slope",
        res.map_or_else(|| none("no rotation of gravity in the body"), |(s, se)| est(s, se, "-")),
    );
    res
}

/// The accelerometer's forward and lateral axes against the odometry: `ax ≈ v̇`, `ay ≈ v·ω`
/// (the centripetal term of the simulator's and any rigid body's specific force).
struct Centripetal {
    /// Slope and error of `ay` on `v·ω_odo`.
    lat_odo: (f64, f64),
    /// Slope and error of `ay` on `v·gz`.
    lat_gyro: (f64, f64),
    /// The accelerometer column with the strongest fit to the odometry's `v̇`: index, slope,
    /// standard error.
    forward: Option<(usize, f64, f64)>,
}

fn accel_vs_odometry(r: &mut Report, imu: &Imu<'_>, odo: &Odo<'_>) -> Option<Centripetal> {
    let mut fwd = Vec::new();
    let mut lat_o = Vec::new();
    let mut lat_g = Vec::new();
    let mut cols: [Vec<(Vec<f64>, f64)>; 3] = Default::default();
    for w in odo.iv.windows(2) {
        let ((a0, b0, l0, r0), (a1, b1, l1, r1)) = (w[0], w[1]);
        if (a1 - b0).abs() > 1e-9 {
            continue;
        }
        let v0 = 0.5 * (l0 + r0) / (b0 - a0);
        let v1 = 0.5 * (l1 + r1) / (b1 - a1);
        let (m0, m1) = (0.5 * (a0 + b0), 0.5 * (a1 + b1));
        let vdot = (v1 - v0) / (m1 - m0);
        let Some(acc) = imu.accel_cum.delta(m0, m1).map(|x| x / (m1 - m0)) else { continue };
        let Some(gz) = imu.gyro_cum.delta(a1, b1).map(|x| x.z / (b1 - a1)) else { continue };
        let v = v1;
        let w_odo = (l1 - r1) / odo.axle_m / (b1 - a1);
        let Some(acc1) = imu.accel_cum.delta(a1, b1).map(|x| x / (b1 - a1)) else { continue };
        fwd.push((vec![1.0, vdot], acc.x));
        lat_o.push((vec![1.0, v * w_odo], acc1.y));
        lat_g.push((vec![1.0, v * gz], acc1.y));
        for (j, c) in cols.iter_mut().enumerate() {
            c.push((vec![1.0, vdot], acc[j]));
        }
    }
    let f = ols(&fwd, HAC_LAG)?;
    let lo = ols(&lat_o, HAC_LAG)?;
    let lg = ols(&lat_g, HAC_LAG)?;
    r.estimate("accel.forward_slope", est(f.beta[1], f.se(1), "-"));
    r.estimate("accel.lateral_slope_odometry", est(lo.beta[1], lo.se(1), "-"));
    r.estimate("accel.lateral_slope_gyro", est(lg.beta[1], lg.se(1), "-"));
    // Which accelerometer column carries the forward acceleration?
    let best = cols
        .iter()
        .enumerate()
        .filter_map(|(j, c)| ols(c, HAC_LAG).map(|f| (j, f)))
        .max_by(|a, b| a.1.t(1).abs().total_cmp(&b.1.t(1).abs()));
    let forward = best.filter(|(_, f)| f.t(1).abs() > SIGNIFICANCE).map(|(j, f)| (j, f.beta[1], f.se(1)));
    Some(Centripetal { lat_odo: (lo.beta[1], lo.se(1)), lat_gyro: (lg.beta[1], lg.se(1)), forward })
}

/// The sign of a slope with its error: +1, −1, or 0 when not significant.
fn vote(s: Option<(f64, f64)>) -> i32 {
    match s {
        Some((v, se)) if v.abs() > SIGNIFICANCE * se && v.abs() > 0.3 => {
            if v > 0.0 {
                1
            } else {
                -1
            }
        }
        _ => 0,
    }
}

/// Who is mirrored: the gyro's yaw, the odometry's turn, the magnetometer, the accelerometer's
/// lateral axis; decided by the pairwise signs.
#[expect(clippy::too_many_lines, reason = "one decision table over the four rotation sensors")]
fn handedness(
    r: &mut Report,
    d: &Data,
    turn: Option<&Turn>,
    mag_rot: Option<(f64, f64)>,
    acc_rot: Option<(f64, f64)>,
    cen: Option<&Centripetal>,
) {
    let imu_path = d.imu.as_ref().map(|s| s.path.clone()).unwrap_or_default();
    let odo_path = d.odo.as_ref().map(|s| s.path.clone()).unwrap_or_default();
    let mag_path = d.mag.as_ref().map(|s| s.path.clone()).unwrap_or_default();
    let go = turn.filter(|t| t.column == 2).map_or(0, |t| vote(Some((t.k, t.k_se))));
    let gm = vote(mag_rot);
    let ga = vote(acc_rot);
    // The centripetal votes count only where gravity does not rotate in the body (the rotation
    // test is silent: level ground) and the model fits (a slope far from ±1 is gravity leaking
    // in, not a mirror).
    let centripetal = |s: (f64, f64)| if ga == 0 && s.0.abs() < 3.0 { vote(Some(s)) } else { 0 };
    let ao = cen.map_or(0, |c| centripetal(c.lat_odo));
    let ag = cen.map_or(0, |c| centripetal(c.lat_gyro));
    let evidence = json!({
        "gyro_vs_odometry": turn.map(|t| vec![num(t.k), num(t.k_se)]),
        "magnetometer_vs_gyro": mag_rot.map(|(a, b)| vec![num(a), num(b)]),
        "accel_vs_gyro": acc_rot.map(|(a, b)| vec![num(a), num(b)]),
        "accel_lateral_vs_odometry": cen.map(|c| vec![num(c.lat_odo.0), num(c.lat_odo.1)]),
        "accel_lateral_vs_gyro": cen.map(|c| vec![num(c.lat_gyro.0), num(c.lat_gyro.1)]),
    });
    // The forward axis: `ax ≈ v̇` with slope +1.
    let fwd = cen.and_then(|c| c.forward).filter(|f| ga == 0 && f.1.abs() < 3.0);
    let fo = fwd.filter(|f| f.0 == 0).map_or(0, |f| vote(Some((f.1, f.2))));
    // The gyro and the odometry turn opposite ways: which one is wrong? A single mistake leaves
    // the gyro agreeing with the magnetometer or the accelerometer, or not.
    let (gyro_ok, gyro_bad) = (gm > 0 || ga > 0, gm < 0 || ga < 0);
    // `Some(true)`: the gyro agrees with another rotation sensor; `Some(false)`: it disagrees;
    // `None`: no (or contradicting) evidence, and the centripetal term decides.
    let gyro_agrees = match (gyro_ok, gyro_bad) {
        (true, false) => Some(true),
        (false, true) => Some(false),
        _ => None,
    };
    // The centripetal term against the rotation sensors: `ay` siding with the odometry against
    // a gyro that the magnetometer backs (or the other way round) takes two mistakes either way,
    // and names no culprit.
    let conflict = match gyro_agrees {
        Some(true) => ag < 0 && ao > 0,
        Some(false) => ag > 0 && ao < 0,
        None => false,
    };
    let backwards = go < 0 && fo < 0 && gyro_agrees.unwrap_or(ao > 0 && ag < 0);
    if backwards {
        r.add(
            "odometry_sign",
            Severity::Error,
            &odo_path,
            "the odometry runs backwards: its turn rate is against the gyro's (which agrees with the other sensors) and its speed changes against the accelerometer's ax: both wheel distances are negated".into(),
            evidence,
            "negate the columns left and right of odometry.csv (forward travel must make them grow)".into(),
        );
        r.undo_last(&[Fix::Negate(Stream::Wheels, 0), Fix::Negate(Stream::Wheels, 1)]);
        return;
    }
    if let Some((j, k, se)) = fwd
        && (j != 0 || k < 0.0)
        && k.abs() > 0.5
    {
        let col = ["ax", "ay", "az"][j];
        r.add(
            "accel_axes",
            Severity::Error,
            &imu_path,
            format!(
                "the odometry's forward acceleration shows in {col} with slope {k:.2} ± {se:.2} (FRD: ax with slope +1): the accelerometer's x axis is {}",
                if j == 0 { "negated" } else { "elsewhere (axes permuted)" }
            ),
            json!({"column": col, "slope": k, "se": se}),
            format!("put the sensor's {}{col} into the column ax", if k < 0.0 { "−" } else { "" }),
        );
        if j == 0 {
            r.undo_last(&[Fix::Negate(Stream::Accel, 0)]);
        }
    }
    if go < 0 {
        let gyro_wrong = !conflict && gyro_agrees.map_or(ao > 0 && ag < 0, |a| !a);
        let odo_wrong = !conflict && gyro_agrees.unwrap_or(ag > 0 && ao < 0);
        let (msg, fix, path) = if gyro_wrong && !odo_wrong {
            (
                "the gyro's yaw rate runs against the odometry's turn rate and against the magnetometer's or accelerometer's rotation: gz is negated (an IMU with z up, e.g. FLU/ENU, negates gy and gz)",
                "negate the column gz (for an FLU IMU: negate gy, gz, ay and az)".to_owned(),
                &imu_path,
            )
        } else if odo_wrong && !gyro_wrong {
            (
                "the odometry's turn rate runs against the gyro, which agrees with the magnetometer's or accelerometer's rotation: the left and right wheels are swapped (or both distances negated, if forward travel makes them shrink)",
                "swap the columns left and right of odometry.csv (ticks_left and ticks_right); if forward travel makes them shrink, negate both instead".to_owned(),
                &odo_path,
            )
        } else {
            (
                if conflict && gyro_agrees == Some(true) {
                    "the gyro's yaw rate runs against the odometry's turn rate; the magnetometer sides with the gyro, the accelerometer's centripetal term with the odometry: two mistakes, gz negated and the magnetometer mirrored, or the wheels swapped and ay negated"
                } else if conflict {
                    "the gyro's yaw rate runs against the odometry's turn rate; the magnetometer sides with the odometry, the accelerometer's centripetal term with the gyro: two mistakes, gz and ay negated, or the wheels swapped and the magnetometer mirrored"
                } else {
                    "the gyro's yaw rate runs against the odometry's turn rate, and no third sensor decides which is wrong: gz is negated, or the left and right wheels are swapped"
                },
                "turn the robot right in place: gz must be positive and the left wheel's distance grow; negate gz or swap the columns left and right accordingly".to_owned(),
                &imu_path,
            )
        };
        r.add("yaw_sign", Severity::Error, path, msg.into(), evidence, fix);
        match (gyro_wrong, odo_wrong) {
            (true, false) => r.undo_last(&[Fix::Negate(Stream::Gyro, 2)]),
            (false, true) => r.undo_last(&[Fix::SwapWheels]),
            _ => {}
        }
        return;
    }
    if gm < 0 && go > 0 && ga == 0 && ao < 0 && ag < 0 {
        // The accelerometer's centripetal term turns against the gyro and the odometry too: two
        // against two, which one mistake cannot make.
        r.add(
            "magnetometer_handedness",
            Severity::Error,
            &mag_path,
            "the magnetic field and the accelerometer's centripetal term both turn against the gyro and the odometry, which agree: two mistakes, either the magnetometer's axes are mirrored and ay is negated, or gz is negated and the left and right wheels are swapped".into(),
            evidence,
            "turn the robot right in place: gz must be positive and the left wheel's distance grow; if they do, negate the mirrored column of magnetometer.csv and the column ay".into(),
        );
        return;
    }
    if gm < 0 && (go > 0 || ga > 0) {
        r.add(
            "magnetometer_handedness",
            Severity::Error,
            &mag_path,
            "the magnetic field turns in the body against the gyro's rotation (ḃ = −b × ω) while the gyro agrees with the odometry: the magnetometer's axes are mirrored (one axis negated, or x and y swapped)".into(),
            evidence,
            "negate the mirrored column of magnetometer.csv (often my or mz of a sensor mounted upside down), or swap mx and my".into(),
        );
        return;
    }
    if (ga < 0 && (go > 0 || gm > 0)) || (ao < 0 && ag < 0 && go >= 0) {
        r.add(
            "accel_handedness",
            Severity::Error,
            &imu_path,
            "the accelerometer's axes are mirrored against the gyro's: gravity turns the wrong way in the body, or the centripetal acceleration has the wrong sign (ay negated, or ax and ay swapped)".into(),
            evidence,
            "negate the column ay (or swap ax and ay) so that a right turn at speed gives a positive ay".into(),
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Magnetometer: units, norm, dip, hard and soft iron

#[expect(clippy::too_many_lines, reason = "units, norm and dip of one sensor read best together")]
fn mag_field(r: &mut Report, d: &Data, m: &Series<3>, imu: Option<&Imu<'_>>, gravity: Option<&Gravity>) {
    let norms: Vec<f64> = m.v.iter().map(|v| Vector3::from(*v).norm()).collect();
    let Some(norm) = median(&norms) else { return };
    let (mean_n, se_n) = stats::mean_hac(&norms, 30).unwrap_or((norm, f64::NAN));
    r.estimate(
        "magnetometer.norm_ut",
        json!({"value": num(mean_n), "se": num(se_n), "median": num(norm), "unit": "uT"}),
    );
    let cfg = d.robot.magnetometer;
    let expected = cfg.and_then(|c| c.params.field_ut);
    // The Earth field is 22–67 µT everywhere (IGRF); a unit mistake is a factor of 100 (gauss),
    // 1000 (nT), 10⁶ (T) or 10 (mG).
    let lo_hi = expected.map_or((20.0, 70.0), |e| (0.5 * e, 1.5 * e));
    if !(lo_hi.0..lo_hi.1).contains(&norm) {
        let cands = [(100.0, "gauss"), (1e-3, "nT"), (1e6, "T"), (0.1, "mG"), (1.0, "µT")];
        let unit = cands.iter().find(|(f, _)| (lo_hi.0..lo_hi.1).contains(&(norm * f)));
        let (sev, msg, fix) = match unit {
            Some((f, u)) if *u != "µT" => (
                Severity::Error,
                format!("the magnetometer's median norm is {norm:.4e}: it reads in {u}, not µT"),
                format!("multiply the columns mx, my, mz by {f:e}"),
            ),
            _ => (
                Severity::Warning,
                format!(
                    "the magnetometer's median norm is {norm:.2} µT, outside {:.0}–{:.0} µT{}: a unit or calibration mistake, or a disturbed field",
                    lo_hi.0,
                    lo_hi.1,
                    if expected.is_some() { " ([magnetometer] field_ut ± 50 %)" } else { " (the Earth field)" }
                ),
                "check the unit (µT) and the hard-iron offset; set [magnetometer] field_ut to the site's field".into(),
            ),
        };
        r.add(
            "magnetometer_units",
            sev,
            &m.path,
            msg,
            json!({"median_norm": norm, "expected_ut": expected}),
            fix,
        );
        if let (Severity::Error, Some((f, _))) = (sev, unit) {
            r.undo_last(&[Fix::Scale(Stream::Mag, *f)]);
        }
        return;
    }
    if let Some(e) = expected
        && ((mean_n - e) / e).abs() > 0.1
        && ((mean_n - e) / se_n).abs() > SIGNIFICANCE
    {
        r.add(
            "magnetometer_norm",
            Severity::Warning,
            &m.path,
            format!("the field's mean norm is {mean_n:.2} ± {se_n:.2} µT, [magnetometer] field_ut is {e} µT (more than 10 % off)"),
            json!({"norm_ut": mean_n, "se": se_n, "field_ut": e}),
            format!("[magnetometer] field_ut = {mean_n:.1}, or calibrate hard and soft iron"),
        );
    }
    // Dip: the angle of the field below the horizontal, with "down" from the accelerometer
    // averaged over ±0.25 s.
    let (Some(imu), Some(g)) = (imu, gravity) else { return };
    if !g.ok {
        return;
    }
    let dips: Vec<f64> = m
        .t_s
        .iter()
        .zip(&m.v)
        .filter_map(|(t, v)| {
            let f = imu.quasi_static(t - 0.25, t + 0.25)?;
            let down = -f / f.norm();
            let b = Vector3::from(*v);
            let n = b.norm();
            (n > 0.0).then(|| (b.dot(&down) / n).clamp(-1.0, 1.0).asin())
        })
        .collect();
    // Neighbouring samples share the accelerometer's 0.5 s window and the robot's tilt: a
    // Newey–West lag of 2 s of samples.
    let lag = (2.0 * m.t_s.len() as f64 / (m.t_s[m.t_s.len() - 1] - m.t_s[0]).max(1e-9)).ceil();
    #[expect(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "a small positive count")]
    let lag = lag.clamp(1.0, 200.0) as usize;
    let Some((dip, dip_se)) = stats::mean_hac(&dips, lag) else { return };
    r.estimate("magnetometer.dip_rad", est(dip, dip_se, "rad"));
    if let Some(inclination_rad) = cfg.and_then(|c| c.params.inclination_rad) {
        let diff = dip - inclination_rad;
        if diff.abs() > 5f64.to_radians() && diff.abs() > SIGNIFICANCE * dip_se {
            let flipped = (dip + inclination_rad).abs() < 5f64.to_radians();
            let cause = if flipped {
                "the opposite sign: the magnetometer's z axis is negated (or the inclination's sign: positive is down, the northern hemisphere)"
            } else {
                "a wrong [magnetometer] inclination_rad, a magnetometer axis permuted, or an uncalibrated hard iron"
            };
            r.add(
                "magnetometer_dip",
                Severity::Warning,
                &m.path,
                format!(
                    "the field dips {:.1}° ± {:.1}° below the horizontal, [magnetometer] inclination_rad says {:.1}°: {cause}",
                    dip.to_degrees(),
                    dip_se.to_degrees(),
                    inclination_rad.to_degrees()
                ),
                json!({"dip_rad": dip, "se": dip_se, "inclination_rad": inclination_rad}),
                if flipped {
                    "negate the column mz".into()
                } else {
                    format!("[magnetometer] inclination_rad = {dip:.4} if the sensor is right")
                },
            );
        }
    }
}

/// A fit of the horizontal field: centre (µT), soft iron, radius (µT).
type IronFit = (Vector2<f64>, Matrix2<f64>, f64);
/// Centre and soft iron of one subset.
type IronSub = (Vector2<f64>, Matrix2<f64>);

/// A conic `A x² + B xy + C y² + D x + E y = 1` through the horizontal field: its centre is the
/// hard-iron offset (x, y), its shape the soft iron. Returns `(centre, S)` with `S` symmetric,
/// determinant 1, mapping the ellipse to a circle.
fn ellipse_fit(pts: &[Vector2<f64>]) -> Option<IronFit> {
    let rows: Vec<(Vec<f64>, f64)> =
        pts.iter().map(|p| (vec![p.x * p.x, p.x * p.y, p.y * p.y, p.x, p.y], 1.0)).collect();
    let f = ols(&rows, 0)?;
    let b = &f.beta;
    let m = Matrix2::new(b[0], 0.5 * b[1], 0.5 * b[1], b[2]);
    let c: Vector2<f64> = -0.5 * (m.try_inverse()? * Vector2::new(b[3], b[4]));
    let s = 1.0 + c.dot(&(m * c));
    let q = m / s;
    let eig = q.symmetric_eigen();
    if eig.eigenvalues.iter().any(|l| *l <= 0.0) {
        return None;
    }
    let det = eig.eigenvalues.product();
    let r0 = det.powf(-0.25);
    let sq = eig.eigenvectors
        * Matrix2::from_diagonal(&eig.eigenvalues.map(f64::sqrt))
        * eig.eigenvectors.transpose();
    Some((c, sq * r0, r0))
}

/// A circle `x² + y² = 2a·x + 2b·y + c` (the hard iron only, for data too noisy for an
/// ellipse): `(centre, I, radius)`.
fn circle_fit(pts: &[Vector2<f64>]) -> Option<IronFit> {
    let rows: Vec<(Vec<f64>, f64)> =
        pts.iter().map(|p| (vec![2.0 * p.x, 2.0 * p.y, 1.0], p.norm_squared())).collect();
    let f = ols(&rows, 0)?;
    let c = Vector2::new(f.beta[0], f.beta[1]);
    let r2 = f.beta[2] + c.norm_squared();
    (r2 > 0.0).then(|| (c, Matrix2::identity(), r2.sqrt()))
}

#[expect(clippy::too_many_lines, reason = "coverage, both fits, their errors and the suggestion")]
fn mag_iron(r: &mut Report, d: &Data, m: &Series<3>, imu: Option<&Imu<'_>>) {
    let pts3: Vec<Vector3<f64>> = m.v.iter().map(|v| Vector3::from(*v)).collect();
    let spread = ellipsoid::spread(&pts3, d.robot.params().mag.rms_ut);
    if pts3.len() >= 200 && spread >= MIN_SPREAD_3D && mag_iron_3d(r, d, m, &pts3, spread) {
        return;
    }
    let pts: Vec<Vector2<f64>> = m.v.iter().map(|v| Vector2::new(v[0], v[1])).collect();
    if pts.len() < 60 {
        r.estimate("magnetometer.hard_iron_ut", none("fewer than 60 samples"));
        return;
    }
    // Coverage: how much of the circle the heading swept, in 30° bins: of the gyro's
    // integrated yaw where there is an IMU, else of the points around their centroid (which
    // noise alone fills when the robot stands still: then the radius must exceed the noise).
    let centre0 = pts.iter().sum::<Vector2<f64>>() / pts.len() as f64;
    let spread = (pts.iter().map(|p| (p - centre0).norm_squared()).sum::<f64>() / pts.len() as f64).sqrt();
    let rms = d.robot.params().mag.rms_ut;
    let mut bins = [0usize; 12];
    let mut bin_of: Vec<Option<usize>> = vec![None; pts.len()];
    for (j, p) in pts.iter().enumerate() {
        let a = match imu {
            Some(i) => match i.gyro_cum.at(m.t_s[j]) {
                Some(th) => th.z.rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI,
                None => continue,
            },
            None if spread > 3.0 * rms => (p - centre0).y.atan2((p - centre0).x),
            None => continue,
        };
        let i = ((a + std::f64::consts::PI) / (std::f64::consts::PI / 6.0)).floor();
        #[expect(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "0..12 by construction")]
        let i = (i.max(0.0) as usize).min(11);
        bins[i] += 1;
        bin_of[j] = Some(i);
    }
    let covers = |range: std::ops::Range<usize>| {
        let mut b = [0usize; 12];
        for i in bin_of[range].iter().flatten() {
            b[*i] += 1;
        }
        b.iter().filter(|&&n| n >= 3).count() >= 10
    };
    let covered = bins.iter().filter(|&&n| n >= 3).count();
    let coverage = covered as f64 / 12.0;
    if covered < 10 {
        r.estimate(
            "magnetometer.hard_iron_ut",
            json!({"value": null, "reason": "the log did not turn through at least 300° of heading", "coverage": coverage}),
        );
        return;
    }
    // Standard errors from eight interleaved subsets (each with the same coverage). The
    // ellipse when it fits the whole and every subset, else the circle (hard iron only).
    let k = 8;
    let fit_all = |f: &dyn Fn(&[Vector2<f64>]) -> Option<IronFit>| {
        let whole = f(&pts)?;
        let subs: Option<Vec<IronSub>> = (0..k)
            .map(|i| {
                let sub: Vec<Vector2<f64>> = pts.iter().skip(i).step_by(k).copied().collect();
                f(&sub).map(|(c, s, _)| (c, s))
            })
            .collect();
        // Four consecutive quarters too: they see different tilts, so their spread holds the
        // model's error (the field's vertical part leaking into x and y on slopes) as well.
        // (Only quarters that turned through ≥ 300° themselves: a partial arc fits wildly.)
        let q = pts.len() / 4;
        let quarters: Vec<IronSub> = (0..4)
            .filter(|i| covers(i * q..(i + 1) * q))
            .filter_map(|i| f(&pts[i * q..(i + 1) * q]).map(|(c, s, _)| (c, s)))
            .collect();
        Some((whole, subs?, quarters))
    };
    let fitted =
        fit_all(&ellipse_fit).map(|x| (true, x)).or_else(|| fit_all(&circle_fit).map(|x| (false, x)));
    let Some((ellipse, ((c, s, radius), subs, quarters))) = fitted else {
        r.estimate(
            "magnetometer.hard_iron_ut",
            json!({"value": null, "reason": "the fit failed", "coverage": coverage}),
        );
        return;
    };
    // The larger of the two standard errors.
    let sd = |f: &dyn Fn(&IronSub) -> f64| subset_se(&subs, f).max(subset_se(&quarters, f));
    let se = Vector2::new(sd(&|x| x.0.x), sd(&|x| x.0.y));
    let s_se = [sd(&|x| x.1[(0, 0)]), sd(&|x| x.1[(0, 1)]), sd(&|x| x.1[(1, 1)])];
    r.estimate(
        "magnetometer.hard_iron_ut",
        json!({"value": [num(c.x), num(c.y), null], "se": [num(se.x), num(se.y), null], "unit": "uT",
               "coverage": coverage, "horizontal_radius_ut": num(radius),
               "note": "z is not observable from rotations about the body's z axis"}),
    );
    if !ellipse {
        r.estimate(
            "magnetometer.soft_iron_xy",
            none("the field's horizontal part is too small against the noise for an ellipse"),
        );
    }
    if ellipse {
        r.estimate(
        "magnetometer.soft_iron_xy",
        json!({"value": [[num(s[(0,0)]), num(s[(0,1)])], [num(s[(1,0)]), num(s[(1,1)])]],
               "se": [[num(s_se[0]), num(s_se[1])], [num(s_se[1]), num(s_se[2])]], "unit": "-", "coverage": coverage}),
    );
    }
    let rms = d.robot.params().mag.rms_ut;
    let hard =
        c.norm() > rms.max(2.0) && (c.x.abs() > SIGNIFICANCE * se.x || c.y.abs() > SIGNIFICANCE * se.y);
    let soft_dev = (s - Matrix2::identity()).abs().max();
    let soft = ellipse
        && soft_dev > 0.05
        && (0..3).any(|i| {
            let (v, e) = [(s[(0, 0)] - 1.0, s_se[0]), (s[(0, 1)], s_se[1]), (s[(1, 1)] - 1.0, s_se[2])][i];
            v.abs() > SIGNIFICANCE * e && v.abs() > 0.05
        });
    if hard || soft {
        let mut s3 = nalgebra::Matrix3::identity();
        s3.fixed_view_mut::<2, 2>(0, 0).copy_from(&s);
        let fix = iron_keys(r, d, &Vector3::new(c.x, c.y, 0.0), &s3, soft);
        r.add(
            "magnetometer_iron",
            Severity::Warning,
            &m.path,
            format!(
                "the horizontal field traces an ellipse centred at [{:.2} ± {:.2}, {:.2} ± {:.2}] µT with axis ratio {:.3} (coverage {:.0} % of the heading circle): uncalibrated hard{} iron",
                c.x,
                se.x,
                c.y,
                se.y,
                {
                    let e = s.symmetric_eigen().eigenvalues;
                    e.max() / e.min()
                },
                100.0 * coverage,
                if soft { " and soft" } else { "" }
            ),
            json!({"centre_ut": [c.x, c.y], "se": [se.x, se.y], "soft_iron_xy": [[s[(0,0)], s[(0,1)]], [s[(1,0)], s[(1,1)]]], "coverage": coverage}),
            fix + " (z offset not observable on level ground: turn the robot over by hand for a 3-D calibration)",
        );
    }
}

/// The least spread of the field's directions ([`ellipsoid::spread`]: 1/3 for every direction
/// alike, 0 for turns about one axis) for the 3-D fit; below it, the horizontal ellipse. 0.02:
/// the weakest direction swings by 0.14 of the field's magnitude (7 µT of 49) RMS, well above the
/// noise. The BROAD rotation trials spread 0.035–0.14, the simulated ground robots below 0.001.
const MIN_SPREAD_3D: f64 = 0.02;

/// The `robot.toml` keys for a fitted iron `(c, s)` left in the data, set on `r`, and the fix's
/// text. The data are `b = S0·(m − h0)` (the configured calibration applied) and `s·(b − c)` is
/// the clean field: `h = h0 + S0⁻¹·c`, `S = s·S0`.
fn iron_keys(r: &mut Report, d: &Data, c: &Vector3<f64>, s: &nalgebra::Matrix3<f64>, soft: bool) -> String {
    let cfg = d.robot.magnetometer;
    let old_h = Vector3::from(cfg.and_then(|c| c.hard_iron_ut).unwrap_or_default());
    let old_s = cfg
        .and_then(|c| c.soft_iron)
        .map_or_else(nalgebra::Matrix3::identity, |s| nalgebra::Matrix3::from_fn(|i, j| s[i][j]));
    let h = old_h + old_s.try_inverse().unwrap_or_else(nalgebra::Matrix3::identity) * c;
    let s_new = s * old_s;
    let mut fix = format!("[magnetometer] hard_iron_ut = [{:.3}, {:.3}, {:.3}]", h.x, h.y, h.z);
    r.key("magnetometer", "hard_iron_ut", format!("[{:.3}, {:.3}, {:.3}]", h.x, h.y, h.z));
    if soft {
        let _ = write!(fix, ", soft_iron = {}", fmt_matrix3(&s_new));
        r.key("magnetometer", "soft_iron", fmt_matrix3(&s_new));
    }
    fix
}

/// The standard error of a quantity `f` fitted on each of `set`'s parts of a log, as of its fit
/// on the whole: the parts' standard deviation over √n (0 with fewer than two parts).
fn subset_se<T>(set: &[T], f: &dyn Fn(&T) -> f64) -> f64 {
    if set.len() < 2 {
        return 0.0;
    }
    let ns = set.len() as f64;
    let mean = set.iter().map(f).sum::<f64>() / ns;
    (set.iter().map(|x| (f(x) - mean).powi(2)).sum::<f64>() / (ns - 1.0)).sqrt() / ns.sqrt()
}

/// `[[a, b, c], …]` with four decimals, as `robot.toml` takes a 3 × 3 matrix.
fn fmt_matrix3(m: &nalgebra::Matrix3<f64>) -> String {
    let row = |i: usize| format!("[{:.4}, {:.4}, {:.4}]", m[(i, 0)], m[(i, 1)], m[(i, 2)]);
    format!("[{}, {}, {}]", row(0), row(1), row(2))
}

/// Hard and soft iron from an ellipsoid through the field, for a log that turned through every
/// direction ([`ellipsoid`]). Standard errors as for the ellipse: the larger of the spreads of
/// eight interleaved subsets and of the consecutive quarters whose directions spread at least
/// 0.8 times as much as the whole log's (these carry the model's error: a field that is not
/// quite uniform; a quarter that covers less fits wildly).
///
/// `false` when no ellipsoid fits (the horizontal ellipse is tried instead).
fn mag_iron_3d(r: &mut Report, d: &Data, m: &Series<3>, pts: &[Vector3<f64>], spread: f64) -> bool {
    let k = 8;
    let whole = ellipsoid::fit(pts);
    let subs: Option<Vec<ellipsoid::Fit3>> =
        (0..k).map(|i| ellipsoid::fit(&pts.iter().skip(i).step_by(k).copied().collect::<Vec<_>>())).collect();
    let (Some((c, s, radius)), Some(subs)) = (whole, subs) else {
        return false;
    };
    let rms = d.robot.params().mag.rms_ut;
    // An ellipsoid that no sensor makes: a sphere far from the Earth field's magnitude, or a
    // soft iron that bends the field by more than half (a degenerate fit of a partial cover).
    let expected = d.robot.magnetometer.and_then(|c| c.params.field_ut);
    let (lo, hi) = expected.map_or((20.0, 70.0), |e| (0.5 * e, 1.5 * e));
    let ratio = {
        let e = s.symmetric_eigen().eigenvalues;
        e.max() / e.min()
    };
    if !(lo..hi).contains(&radius) || ratio > 1.5 {
        r.estimate(
            "magnetometer.hard_iron_ut",
            json!({"value": null, "reason": format!("no plausible ellipsoid: radius {radius:.1} µT (expected {lo:.0}–{hi:.0}), axis ratio {ratio:.2} (at most 1.5)"),
                   "spread_3d": num(spread)}),
        );
        return true;
    }
    // A field that varies in space (a magnet on the table, steel) fits some ellipsoid too, but
    // not to within the sensor's noise: then no iron is estimated.
    let resid =
        (pts.iter().map(|p| ((s * (p - c)).norm() - radius).powi(2)).sum::<f64>() / pts.len() as f64).sqrt();
    if resid > 4.0 * rms.max(0.5) {
        r.estimate(
            "magnetometer.hard_iron_ut",
            json!({"value": null, "reason": format!("the field is not uniform: the ellipsoid fits to {resid:.2} µT RMS against {rms} µT of noise (a magnet or steel near the path?)"),
                   "spread_3d": num(spread), "residual_ut": num(resid)}),
        );
        return true;
    }
    let q = pts.len() / 4;
    let quarters: Vec<ellipsoid::Fit3> = (0..4)
        .map(|i| &pts[i * q..(i + 1) * q])
        .filter(|p| ellipsoid::spread(p, rms) >= 0.8 * spread)
        .filter_map(ellipsoid::fit)
        .collect();
    let sd = |f: &dyn Fn(&ellipsoid::Fit3) -> f64| subset_se(&subs, f).max(subset_se(&quarters, f));
    let se = Vector3::from_fn(|i, _| sd(&|x| x.0[i]));
    let s_se = nalgebra::Matrix3::from_fn(|i, j| sd(&|x| x.1[(i, j)]));
    r.estimate(
        "magnetometer.hard_iron_ut",
        json!({"value": [num(c.x), num(c.y), num(c.z)], "se": [num(se.x), num(se.y), num(se.z)], "unit": "uT",
               "spread_3d": num(spread), "radius_ut": num(radius), "residual_ut": num(resid), "method": "ellipsoid (3-D)"}),
    );
    let rows = |a: &nalgebra::Matrix3<f64>| -> Vec<Vec<Value>> {
        (0..3).map(|i| (0..3).map(|j| num(a[(i, j)])).collect()).collect()
    };
    r.estimate(
        "magnetometer.soft_iron",
        json!({"value": rows(&s), "se": rows(&s_se), "unit": "-", "spread_3d": num(spread)}),
    );
    let hard = c.norm() > rms.max(2.0) && (0..3).any(|i| c[i].abs() > SIGNIFICANCE * se[i]);
    let dev = s - nalgebra::Matrix3::identity();
    let soft = (0..3)
        .any(|i| (0..3).any(|j| dev[(i, j)].abs() > 0.05 && dev[(i, j)].abs() > SIGNIFICANCE * s_se[(i, j)]));
    if !(hard || soft) {
        return true;
    }
    let fix = iron_keys(r, d, &c, &s, soft);
    r.add(
        "magnetometer_iron",
        Severity::Warning,
        &m.path,
        format!(
            "the field traces an ellipsoid centred at [{:.2} ± {:.2}, {:.2} ± {:.2}, {:.2} ± {:.2}] µT with axis ratio {ratio:.3} (directions spread {spread:.2}, 1/3 for all alike): uncalibrated hard{} iron",
            c.x,
            se.x,
            c.y,
            se.y,
            c.z,
            se.z,
            if soft { " and soft" } else { "" }
        ),
        json!({"centre_ut": [c.x, c.y, c.z], "se": [se.x, se.y, se.z], "soft_iron": rows(&s), "spread_3d": spread}),
        fix,
    );
    true
}

// ---------------------------------------------------------------------------------------------
// Odometry units

fn odometry_units(r: &mut Report, d: &Data, odo: &Odo<'_>) {
    let path = &odo.s.path;
    let n = d.odo_raw.len();
    if n < 20 {
        return;
    }
    let whole = d.odo_raw.iter().flatten().filter(|x| (*x - x.round()).abs() < 1e-9).count();
    let frac_whole = whole as f64 / (2 * n) as f64;
    let max_abs = d.odo_raw.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    let speeds: Vec<f64> = odo.iv.iter().map(|(a, b, l, rr)| (0.5 * (l + rr) / (b - a)).abs()).collect();
    let vmax = speeds.iter().copied().fold(0.0, f64::max);
    let v95 = {
        let mut s = speeds.clone();
        s.sort_by(f64::total_cmp);
        s.get(s.len() * 95 / 100).copied().unwrap_or(0.0)
    };
    r.estimate(
        "odometry.speed_m_per_s",
        json!({"p95": num(v95), "max": num(vmax), "whole_number_fraction": num(frac_whole), "unit": "m/s"}),
    );
    if d.odo_ticks {
        if frac_whole < 0.5 {
            r.add(
                "odometry_units",
                Severity::Error,
                path,
                format!(
                    "the columns ticks_left, ticks_right hold fractions in {:.0} % of the values: these are distances, not encoder counts",
                    100.0 * (1.0 - frac_whole)
                ),
                json!({"whole_number_fraction": frac_whole}),
                "name the columns t,left,right (metres)".into(),
            );
        }
    } else if frac_whole > 0.99 && max_abs > 50.0 {
        r.add(
            "odometry_units",
            Severity::Error,
            path,
            format!(
                "the columns left, right hold whole numbers up to {max_abs:.0} (speed up to {vmax:.1} \"m/s\"): these are encoder counts, not metres"
            ),
            json!({"whole_number_fraction": frac_whole, "max_abs": max_abs, "max_speed": vmax}),
            "name the columns t,ticks_left,ticks_right and set [robot] ticks_per_turn and wheel_radius_m".into(),
        );
        if let Some(robot) = d.robot.robot {
            let (l, rr) = robot.metres_per_tick();
            r.undo_last(&[Fix::WheelFactors(l, rr)]);
        }
    } else if v95 > 10.0 {
        r.add(
            "odometry_units",
            Severity::Warning,
            path,
            format!("the wheels move at {v95:.1} m/s (95th percentile): too fast for a wheeled robot; a unit mistake (mm? counts?)"),
            json!({"p95_speed_m_per_s": v95}),
            "write the cumulative distances in metres".into(),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Few glitches: 1 % of a long file, at most 3 (under a tenth) of a short one, never all.
    #[test]
    fn few_glitches_are_a_hundredth_or_three_and_never_the_whole_file() {
        for (n, total, few) in [
            (60, 6001, true),
            (61, 6001, false),
            (1, 99, true),
            (3, 99, true),
            (4, 99, false),
            (1, 10, true),
            (1, 9, false),
            (1, 1, false),
            (0, 0, true),
        ] {
            assert_eq!(few_glitches(n, total), few, "{n} of {total}");
        }
        for total in 1..1000 {
            assert!(!few_glitches(total, total), "all {total}");
        }
    }

    #[test]
    fn the_ellipse_fit_recovers_centre_and_shape() {
        let s_true = Matrix2::new(1.1, 0.05, 0.05, 0.92);
        let inv = s_true.try_inverse().unwrap();
        let c_true = Vector2::new(5.0, -3.0);
        let pts: Vec<Vector2<f64>> = (0..200)
            .map(|i| {
                let a = f64::from(i) * 0.0314;
                c_true + inv * Vector2::new(20.0 * a.cos(), 20.0 * a.sin())
            })
            .collect();
        let (c, s, _) = ellipse_fit(&pts).unwrap();
        assert!((c - c_true).norm() < 1e-6, "{c}");
        // S is the true one up to a scale (determinant 1).
        let k = s[(0, 0)] / s_true[(0, 0)];
        assert!((s - s_true * k).abs().max() < 1e-6, "{s}");
        assert!((s.determinant() - 1.0).abs() < 1e-9);
    }

    const ROBOT: &str = "[robot]\nwheel_radius_m = 0.02\naxle_width_m = 0.05\nticks_per_turn = 1000\n[odometry]\nrelative_error = 0.03\n[gyro]\nrms_rad_per_s = 0.01\n[accelerometer]\nrms_m_per_s2 = 0.1\n[magnetometer]\nrms_ut = 2.0\ninclination_rad = 1.1\ndeclination_rad = 0.0\n[initial]\nx_m = 0.0\ny_m = 0.0\nz_m = 0.0\nroll_rad = 0.0\npitch_rad = 0.0\nyaw_rad = 0.0\n";

    /// Degenerate logs (one row, constant or zero values, a robot that never moves, equal
    /// stamps) give a report, never a panic, and its JSON has only finite numbers.
    #[test]
    fn degenerate_logs_give_a_report_with_finite_json() {
        let cases: [(usize, f64, f64); 5] =
            [(1, 0.0, 0.0), (2, 0.0, 0.0), (300, 0.0, 0.0), (300, 0.005, 0.0), (300, 0.005, 1.0)];
        for (n, dt, motion) in cases {
            let dir = tempfile::tempdir().unwrap();
            std::fs::write(dir.path().join("robot.toml"), ROBOT).unwrap();
            let mut imu = String::from("t,gx,gy,gz,ax,ay,az\n");
            let mut odo = String::from("t,left,right\n");
            let mut mag = String::from("t,mx,my,mz\n");
            for i in 0..n {
                let t = i as f64 * dt;
                let _ = writeln!(imu, "{t},0,0,{motion},0,0,0");
                let _ = writeln!(odo, "{t},{},{}", t * motion, -t * motion);
                let _ = writeln!(mag, "{t},0,0,0");
            }
            std::fs::write(dir.path().join("imu.csv"), imu).unwrap();
            std::fs::write(dir.path().join("odometry.csv"), odo).unwrap();
            std::fs::write(dir.path().join("magnetometer.csv"), mag).unwrap();
            let r = check(dir.path(), &Options::default()).unwrap();
            let text = serde_json::to_string(&r).unwrap();
            let v: Value = serde_json::from_str(&text).unwrap();
            assert!(v["findings"].is_array(), "{text}");
            let inf = text.match_indices("inf").any(|(i, _)| !text[i..].starts_with("info"));
            assert!(!text.contains("NaN") && !inf, "{text}");
        }
    }

    #[test]
    fn non_finite_evidence_becomes_null() {
        let v = finite(json!({"a": [1.0, f64::NAN], "b": f64::INFINITY}));
        assert_eq!(v.to_string(), r#"{"a":[1.0,null],"b":null}"#);
    }
}
