//! `locfuse fuse`: a recorded log directory through either estimator, streamed: memory does
//! not grow with the length of the log.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use locfuse_core::estimator::Secs;
use locfuse_core::estimator::{ClockRestart, Outputs, StreamParams};
use locfuse_core::stream::{REST_SPREAD_RMS, REST_TURN_RAD_PER_S, REST_WHEEL_TRAVEL_M, RestRefusal};
use locfuse_core::{Measurement, Rejection, SensorKind, SensorSet, StepOutput, Stream};

use crate::log::BATCH;
use crate::log::write::{AtomicFile, push_f64, push_secs, secs_text};
use crate::log::{LogDir, LogError, columns};
use crate::setup::{AnyEstimator, Method, estimator, stream_params};

/// Output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// `t,x,y,z,roll,pitch,yaw,mse_x,mse_y,mse_z,mse_roll,mse_pitch,mse_yaw` with a header.
    Csv,
    /// TUM trajectory format: `t x y z qx qy qz qw`, space separated, no header.
    Tum,
}

/// Options of a fusion run.
#[derive(Clone, Debug)]
pub struct Options {
    /// The estimator.
    pub method: Method,
    /// The sensors to use; `None`: every sensor with a file in the log.
    pub sensors: Option<SensorSet>,
    /// Output format.
    pub format: Format,
    /// The robot description, if not `DIR/robot.toml`.
    pub robot: Option<PathBuf>,
    /// A gap longer than this in the odometry or IMU stream (s) is reported, and the sensor is
    /// treated as failed during it. Magnetometer and landmark gaps are reported when longer
    /// than this and five of their usual intervals.
    pub gap_limit_s: f64,
    /// How long IMU steps wait for late odometry (s); odometry later than that is rejected as
    /// late ([`StreamParams::odometry_latency_secs`]).
    pub odometry_latency_s: f64,
    /// Turn camera sightings into fixes as if the robot were level (the paper's assumption;
    /// [`StreamParams::assume_level_camera`]).
    pub level_camera: bool,
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    /// The sensors used.
    pub sensors: SensorSet,
    /// Rows written.
    pub rows: u64,
    /// Whether position was estimated (it is not without odometry).
    pub attitude_only: bool,
    /// Rejected measurements per reason.
    pub rejected: BTreeMap<String, u64>,
    /// Warnings (gaps, rejections; the first few of each kind).
    pub warnings: Vec<String>,
    /// The gyro bias subtracted (rad/s), when `robot.toml` configures one or a rest calibration.
    pub gyro_bias_rad_per_s: Option<[f64; 3]>,
    /// Per sensor, in the order of [`SensorKind::ALL`]: samples used, gated, rejected.
    pub counts: [locfuse_core::estimator::SensorCounts; locfuse_core::SensorKind::COUNT],
}

/// Anything that stops a fusion run.
#[derive(Debug, thiserror::Error)]
pub enum FuseError {
    /// The log is malformed.
    #[error(transparent)]
    Log(#[from] LogError),
    /// A parameter of `robot.toml` is out of range for the estimator.
    #[error("{path}: {reason}")]
    Param {
        /// `robot.toml`.
        path: String,
        /// Why.
        reason: String,
    },
    /// A requested sensor has no file.
    #[error("--sensors {sensor}: {file} is not in {}", dir.display())]
    MissingSensor {
        /// The sensor.
        sensor: String,
        /// Its file.
        file: &'static str,
        /// The log.
        dir: PathBuf,
    },
    /// The output format cannot hold the estimate (`--format tum` without positions).
    #[error("--format tum: {0}")]
    Format(String),
    /// Writing the output failed.
    #[error("writing the estimate to {}", to.as_deref().unwrap_or("the output"))]
    Write {
        /// The output (a path, or standard output), once the caller that knows it has named
        /// it ([`FuseError::naming_output`]).
        to: Option<String>,
        /// What the system said.
        #[source]
        error: std::io::Error,
    },
}

impl From<std::io::Error> for FuseError {
    fn from(error: std::io::Error) -> Self {
        Self::Write { to: None, error }
    }
}

impl FuseError {
    /// A write error named after `out` (standard output for `None`); other errors as they are.
    #[must_use]
    pub fn naming_output(self, out: Option<&Path>) -> Self {
        match self {
            Self::Write { to: None, error } => Self::Write {
                to: Some(out.map_or_else(|| "standard output".to_owned(), |p| p.display().to_string())),
                error,
            },
            e => e,
        }
    }
}

/// Parse `odometry,gyro,accel,mag,landmarks` (any subset, any order).
///
/// # Errors
/// An unknown name, or a set without a sensor that steps the estimate (the IMU's gyro or
/// accelerometer, or odometry): the magnetometer and the landmarks only correct it, so such a
/// run would write no row at all.
pub fn parse_sensors(list: &str) -> Result<SensorSet, String> {
    let mut s = SensorSet::NONE;
    for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
        let k = SensorKind::ALL.iter().find(|k| k.name() == name).ok_or_else(|| {
            format!("unknown sensor `{name}` (expected a comma-separated list of odometry, gyro, accel, mag, landmarks)")
        })?;
        s = s.with(*k);
    }
    if ![SensorKind::Gyro, SensorKind::Accel, SensorKind::Odometry].iter().any(|&k| s.contains(k)) {
        return Err(format!(
            "`{list}` has no sensor that steps the estimate: name gyro, accel or odometry too (mag and landmarks only correct it)"
        ));
    }
    Ok(s)
}

fn file_of(k: SensorKind) -> &'static str {
    match k {
        SensorKind::Odometry => "odometry.csv",
        SensorKind::Gyro | SensorKind::Accel => "imu.csv",
        SensorKind::Mag => "magnetometer.csv",
        SensorKind::Landmarks => "landmarks.csv or markers.csv",
    }
}

/// Where the estimate's rows go: formatted and written as they come ([`Formatted`]), or handed
/// to the thread that does it ([`ToWriter`]).
pub(crate) trait Rows {
    /// One row (the stream's output of a stamp, or of a step when live).
    ///
    /// # Errors
    /// Writing failed.
    fn row(&mut self, o: &StepOutput) -> std::io::Result<()>;
    /// The end of the rows: everything written and flushed (or handed on).
    ///
    /// # Errors
    /// Writing failed.
    fn flush(&mut self) -> std::io::Result<()>;
}

/// Rows formatted by [`RowWriter`] and written to `out` as they come.
pub(crate) struct Formatted<'a> {
    /// The formatting.
    pub(crate) rows: RowWriter,
    /// Where the text goes.
    pub(crate) out: &'a mut dyn Write,
}

impl Rows for Formatted<'_> {
    fn row(&mut self, o: &StepOutput) -> std::io::Result<()> {
        self.rows.write(self.out, o)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Rows sent in batches of [`BATCH`] to the writing thread of [`fuse`], which formats and writes
/// them while this one estimates. When that thread has stopped (a write error, which it
/// returns), a row is refused with a stand-in error.
struct ToWriter {
    batch: Vec<StepOutput>,
    tx: std::sync::mpsc::SyncSender<Vec<StepOutput>>,
}

impl ToWriter {
    fn send(&mut self) -> std::io::Result<()> {
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH));
        self.tx.send(batch).map_err(|_| std::io::Error::other("the writing thread stopped"))
    }
}

impl Rows for ToWriter {
    fn row(&mut self, o: &StepOutput) -> std::io::Result<()> {
        self.batch.push(*o);
        if self.batch.len() == BATCH { self.send() } else { Ok(()) }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        if self.batch.is_empty() { Ok(()) } else { self.send() }
    }
}

/// The estimate's rows: the stream's outputs (one per stamp, or every step's when live),
/// checked and handed to the [`Rows`]; the first write error is kept (and ends the run).
struct Output {
    written: u64,
    err: Option<std::io::Error>,
}

impl Output {
    fn write(&mut self, sink: &mut dyn Rows, o: &StepOutput) {
        if self.err.is_none() && !o.pose.is_finite() {
            // The stream refuses such steps; this is the last line of defence: never write one.
            self.err = Some(std::io::Error::other(format!(
                "a non-finite estimate at t = {} s; nothing was written",
                secs_text(o.t_nanos)
            )));
        }
        if self.err.is_none() {
            match sink.row(o) {
                Ok(()) => self.written += 1,
                Err(e) => self.err = Some(e),
            }
        }
    }
}

/// Formats output rows into one reused line buffer (no allocation per row).
pub(crate) struct RowWriter {
    format: Format,
    attitude_only: bool,
    line: String,
    buf: zmij::Buffer,
}

impl RowWriter {
    /// The rows of `format` for an estimate from `sensors` (without odometry: attitude only).
    pub(crate) fn new(format: Format, sensors: SensorSet) -> Self {
        let attitude_only = !sensors.contains(SensorKind::Odometry);
        Self { format, attitude_only, line: String::new(), buf: zmij::Buffer::new() }
    }

    fn num(&mut self, sep: char, v: f64) {
        self.line.push(sep);
        push_f64(&mut self.line, &mut self.buf, v);
    }

    /// Three position (or position-MSE) columns, empty when only the attitude is estimated.
    fn position(&mut self, v: nalgebra::Vector3<f64>) {
        if self.attitude_only {
            self.line.push_str(",,,");
        } else {
            for c in [v.x, v.y, v.z] {
                self.num(',', c);
            }
        }
    }

    /// One output row (the last output at its stamp).
    fn write(&mut self, out: &mut dyn Write, o: &StepOutput) -> std::io::Result<()> {
        let p = o.pose;
        self.line.clear();
        push_secs(&mut self.line, o.t_nanos);
        match self.format {
            Format::Csv => {
                let (a, m) = (p.attitude, p.mse_attitude_rad2);
                self.position(p.position_m);
                for v in [a.roll_rad, a.pitch_rad, a.yaw_rad] {
                    self.num(',', v);
                }
                self.position(p.mse_position_m2);
                for v in [m.roll_rad, m.pitch_rad, m.yaw_rad] {
                    self.num(',', v);
                }
            }
            Format::Tum => {
                let q = locfuse_core::pose::quaternion_from_euler(p.attitude);
                // (Refused without positions: `Fusion::new`.)
                let pos = p.position_m;
                for v in [pos.x, pos.y, pos.z, q.i, q.j, q.k, q.w] {
                    self.num(' ', v);
                }
            }
        }
        self.line.push('\n');
        out.write_all(self.line.as_bytes())
    }
}

/// Fuse the log in `dir` into `out` (a file written atomically, or stdout for `None`);
/// `progress(read, total)` in bytes now and then.
///
/// # Errors
/// A malformed log (nothing is left under the output name then), a parameter out of range, a
/// requested sensor without a file, a write error.
pub fn fuse(
    dir: &Path,
    opts: &Options,
    out: Option<&Path>,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Summary, FuseError> {
    fuse_to(dir, opts, out, progress).map_err(|e| e.naming_output(out))
}

/// [`fuse`], its write errors not yet named after the output.
fn fuse_to(
    dir: &Path,
    opts: &Options,
    out: Option<&Path>,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Summary, FuseError> {
    if let Some(p) = out {
        crate::log::write::check_output(p)?;
    }
    let wanted = opts.sensors.unwrap_or(SensorSet::ALL);
    let mut log = LogDir::open_with(dir, opts.robot.as_deref(), wanted)?;
    if let Some(req) = opts.sensors {
        for k in SensorKind::ALL {
            if req.contains(k) && !log.present.contains(k) {
                return Err(FuseError::MissingSensor {
                    sensor: k.name().into(),
                    file: file_of(k),
                    dir: dir.to_path_buf(),
                });
            }
        }
    }
    if let Some(p) = out {
        let robot = opts.robot.clone().unwrap_or_else(|| dir.join("robot.toml"));
        let files = log.files();
        let inputs: Vec<&Path> = files.iter().map(PathBuf::as_path).chain([robot.as_path()]).collect();
        crate::log::write::check_not_an_input(p, &inputs)?;
        // The log's other files (its truth, the sensors not fused, the camera's list): not
        // read, but an output over them would destroy the log.
        let others: Vec<PathBuf> = crate::log::FILE_KINDS
            .iter()
            .map(|(stem, _)| *stem)
            .chain(["ground_truth"])
            .flat_map(|stem| [format!("{stem}.csv"), format!("{stem}.csv.gz")])
            .map(|name| dir.join(name))
            .chain([dir.join("robot.toml"), dir.join("camera").join("frames.csv")])
            .collect();
        let others: Vec<&Path> = others.iter().map(PathBuf::as_path).collect();
        crate::log::write::check_not_one_of(p, &others, "a file of the log")?;
    }
    let sensors = log.present;
    if log.robot.initial.align_from_sensors {
        align_initial_attitude(dir, opts.robot.as_deref(), &mut log.robot)?;
    }
    let robot_path = opts.robot.clone().unwrap_or_else(|| dir.join("robot.toml"));
    let paths: Vec<PathBuf> = (0..log.files().len()).map(|i| log.source_path(i).to_path_buf()).collect();
    let mut fusion = Fusion::new(&log.robot, &robot_path, sensors, opts, paths, false)?;
    let header = if opts.format == Format::Csv { columns::ESTIMATE.join(",") } else { String::new() };
    let mut file = out.map(|p| AtomicFile::create(p, &header)).transpose()?;
    let format = opts.format;
    // Three threads: one parses the files, one fuses, one formats and writes, in that order;
    // batches through bounded channels keep the memory constant, and the rows are written in
    // the order the one fusing thread made them.
    let (summary, (rejected_markers, marker_warnings)) =
        std::thread::scope(|scope| -> Result<(Summary, (u64, Vec<String>)), FuseError> {
            let (rows_tx, rows_rx) = std::sync::mpsc::sync_channel::<Vec<StepOutput>>(4);
            let file = file.as_mut();
            let writer = scope.spawn(move || write_rows(file, format, sensors, &rows_rx));
            let (rx, reader) = log.read_in_batches(scope);
            let mut sink = ToWriter { batch: Vec::with_capacity(BATCH), tx: rows_tx };
            let fused = (|| {
                for batch in &rx {
                    let batch = batch?;
                    progress(batch.read, batch.total);
                    for (t, m, (src, line)) in batch.items {
                        fusion.push(&mut sink, t, &m, src, line)?;
                    }
                }
                fusion.finish(&mut sink)
            })();
            // The writing thread ends when the rows do; its own error is the one to report.
            drop(sink);
            drop(rx);
            let written =
                writer.join().unwrap_or_else(|_| Err(std::io::Error::other("the writing thread panicked")));
            written?;
            let summary = fused?;
            let markers = reader.join().map(|log| (log.conv.rejected_markers, log.conv.marker_warnings));
            Ok((summary, markers.unwrap_or_default()))
        })?;
    let mut summary = summary;
    summary.warnings.extend(marker_warnings);
    if rejected_markers > 0 {
        summary.rejected.insert("unknown mark id".into(), rejected_markers);
    }
    if let Some(f) = file {
        f.finish()?;
    }
    Ok(summary)
}

/// The writing thread of [`fuse`]: the rows of the batches from `rx` formatted and written to
/// `file`, or to standard output (with the header of `format`) for `None`, then flushed.
fn write_rows(
    file: Option<&mut AtomicFile>,
    format: Format,
    sensors: SensorSet,
    rx: &std::sync::mpsc::Receiver<Vec<StepOutput>>,
) -> std::io::Result<()> {
    let stdout = std::io::stdout();
    let mut lock;
    let out: &mut dyn Write = if let Some(f) = file {
        f
    } else {
        lock = stdout.lock();
        if format == Format::Csv {
            writeln!(lock, "{}", columns::ESTIMATE.join(","))?;
        }
        &mut lock
    };
    let mut rows = Formatted { rows: RowWriter::new(format, sensors), out };
    for batch in rx {
        for o in &batch {
            rows.row(o)?;
        }
    }
    rows.flush()
}

/// A fusion run between its input and its output: the stream, the output rows, the gap and
/// rejection bookkeeping. The batch run over a log directory and the live run over standard
/// input drive it alike.
pub(crate) struct Fusion {
    stream: Stream<AnyEstimator>,
    out: Output,
    gaps: GapWatch,
    episodes: Episodes,
    summary: Summary,
    /// The input's sources (files; `stdin` for the live run), by the `src` of [`Self::push`].
    paths: Vec<PathBuf>,
    /// The magnetometer's source: the estimator's own verdicts on its samples arrive with the
    /// sample that completed the step (an IMU sample); their episodes are reported under it.
    mag_src: Option<usize>,
    /// The latest pushes: stamp, sensor, source, line. A step that a later push completes
    /// (an IMU sample waits for odometry) rejects its sample there; this names its own line.
    recent: std::collections::VecDeque<(i64, SensorKind, usize, u64)>,
    sp: StreamParams,
    speed_window_default: bool,
    calibrated: bool,
    /// The stream's clock restarts reported so far.
    clock_restarts: u64,
}

impl Fusion {
    /// The estimator of `robot` (read from `robot_path`) for `sensors`, with `opts`; rows to
    /// be written for every output (`immediate`) or the last of each stamp.
    pub(crate) fn new(
        robot: &crate::log::RobotConfig,
        robot_path: &Path,
        sensors: SensorSet,
        opts: &Options,
        paths: Vec<PathBuf>,
        immediate: bool,
    ) -> Result<Self, FuseError> {
        let est = estimator(robot, opts.method).map_err(|e| FuseError::Param {
            path: robot_path.display().to_string(),
            reason: e.to_string(),
        })?;
        let sp = StreamParams {
            odometry_timeout_secs: opts.gap_limit_s,
            imu_timeout_secs: opts.gap_limit_s,
            odometry_latency_secs: opts.odometry_latency_s,
            assume_level_camera: opts.level_camera,
            // Live, each step's pose is written as soon as it is computed; a batch run writes
            // the estimate of each stamp once.
            outputs: if immediate { Outputs::PerStep } else { Outputs::PerStamp },
            ..stream_params(robot, sensors)
        };
        let attitude_only = !sensors.contains(SensorKind::Odometry);
        if attitude_only && opts.format == Format::Tum {
            // TUM has no empty field: a position of 0 would be read as real (by `eval` too).
            return Err(FuseError::Format(
                "no odometry, so only the attitude is estimated, and every row of the TUM format holds a \
                 position: write CSV (its position columns are left empty)"
                    .into(),
            ));
        }
        let mut summary = Summary { sensors, attitude_only, ..Summary::default() };
        if attitude_only {
            summary.warnings.push("no odometry: attitude only; the position columns are left empty".into());
        }
        let mag_src = paths
            .iter()
            .position(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("magnetometer")));
        Ok(Self {
            stream: Stream::new(est, sp),
            out: Output { written: 0, err: None },
            gaps: GapWatch::new(opts.gap_limit_s),
            episodes: Episodes::default(),
            summary,
            paths,
            mag_src,
            recent: std::collections::VecDeque::with_capacity(RECENT),
            sp,
            speed_window_default: robot.odometry.is_some_and(|o| o.speed_window.is_none()),
            calibrated: robot
                .gyro
                .is_some_and(|g| g.bias_rad_per_s.is_some() || g.rest_calibration_s.is_some()),
            clock_restarts: 0,
        })
    }

    /// `file:line: ` of the sample `rej` is about: the pushed one (`src`, `line`) when it has no
    /// stamp of its own, else the latest push of its stamp and sensor; empty when that push has
    /// left [`Self::recent`].
    fn place_of(&self, rej: &Rejection, src: usize, line: u64) -> String {
        let Some(t) = rej.t_nanos() else { return format!("{}:{line}: ", self.paths[src].display()) };
        let same = |k: SensorKind| match (k, rejected_sensor(rej)) {
            // One IMU row holds both; a step's own refusal has no sensor.
            (SensorKind::Gyro | SensorKind::Accel, Some(SensorKind::Gyro | SensorKind::Accel))
            | (_, None) => true,
            (k, Some(r)) => k == r,
        };
        self.recent
            .iter()
            .rev()
            .find(|&&(tt, k, _, _)| tt == t && same(k))
            .map_or_else(String::new, |&(_, _, s, l)| format!("{}:{l}: ", self.paths[s].display()))
    }

    /// Rows written so far.
    pub(crate) fn rows(&self) -> u64 {
        self.out.written
    }

    /// One measurement from line `line` of source `src`; its outputs written to `sink`.
    ///
    /// # Errors
    /// Writing failed, or an estimate was not finite.
    pub(crate) fn push(
        &mut self,
        sink: &mut dyn Rows,
        t: i64,
        m: &Measurement,
        src: usize,
        line: u64,
    ) -> Result<(), FuseError> {
        if let Some(w) = self.gaps.see(m, t, &self.paths[src]) {
            push_warning(&mut self.summary, "gap", w);
        }
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back((t, m.kind(), src, line));
        let out = &mut self.out;
        let r = self.stream.push(t, m, |o| out.write(sink, o));
        if let Some(e) = self.out.err.take() {
            return Err(e.into());
        }
        // Every restart, also one whose push was rejected for another reason.
        if let (n, Some(ClockRestart { from_nanos, to_nanos, rejected_before })) =
            self.stream.clock_restarts()
            && n > self.clock_restarts
        {
            self.clock_restarts = n;
            self.gaps.forget();
            let from = from_nanos.map_or_else(String::new, |f| format!(" from {} s", Secs(f)));
            push_warning(
                &mut self.summary,
                "clock restart",
                format!(
                    "{}:{line}: the stamps moved to another clock{from} to {} s; the estimate goes on from here on \
                     the new clock (the {} samples in a row before this one, off the old clock, stay rejected)",
                    self.paths[src].display(),
                    Secs(to_nanos),
                    rejected_before
                ),
            );
        }
        if let Err(rej) = r {
            // A disturbed field comes in intervals: the stream's screen or the estimator's own
            // detector (gated magnetometer samples).
            let episodic = matches!(
                rej,
                Rejection::MagDisturbed { .. }
                    | Rejection::GyroSaturated { .. }
                    | Rejection::Gated { sensor: SensorKind::Mag, .. }
            );
            match rej.t_nanos() {
                Some(t) if episodic => {
                    let file = match rej {
                        Rejection::Gated { .. } => self.mag_src.unwrap_or(src),
                        _ => src,
                    };
                    self.episodes.see(rej.reason(), t, &self.paths[file]);
                }
                _ => {
                    let place = self.place_of(&rej, src, line);
                    push_warning(
                        &mut self.summary,
                        rej.reason(),
                        format!("{place}{}: {rej}", rej_word(&rej)),
                    );
                }
            }
        }
        Ok(())
    }

    /// The end of the input: the outputs held written, `sink` flushed, the summary.
    ///
    /// # Errors
    /// Writing failed, or an estimate was not finite.
    pub(crate) fn finish(mut self, sink: &mut dyn Rows) -> Result<Summary, FuseError> {
        let out = &mut self.out;
        self.stream.flush(|o| out.write(sink, o));
        if let Some(e) = self.out.err.take() {
            return Err(e.into());
        }
        sink.flush()?;
        let mut summary = self.summary;
        summary.rows = self.out.written;
        summary.counts = self.stream.counts();
        for (reason, file, list) in self.episodes.0 {
            for (k, (a, b, n)) in list.iter().enumerate() {
                if k == 5 {
                    summary.warnings.push(format!(
                        "{}: {reason}: {} more episodes",
                        file.display(),
                        list.len() - 5
                    ));
                    break;
                }
                summary.warnings.push(format!(
                    "{}: {reason} from {} s to {} s ({n} samples not used)",
                    file.display(),
                    Secs(*a),
                    Secs(*b)
                ));
            }
            summary.rejected.insert(reason.to_owned(), list.iter().map(|e| e.2).sum());
        }
        if let Some(w) = speed_window_notice(
            self.speed_window_default,
            self.sp.speed_window,
            self.gaps.odometry_interval_s(),
        ) {
            summary.warnings.push(w);
        }
        if let Some(r) = self.stream.rest_refusal() {
            let axis = |a: usize| ["x", "y", "z"][a];
            let why = match r {
                RestRefusal::Spread { axis: a, spread_rad_per_s } => format!(
                    "the gyro's {} spread by {spread_rad_per_s:.4} rad/s in it, more than {REST_SPREAD_RMS} times its RMS",
                    axis(a)
                ),
                RestRefusal::Turning { axis: a, mean_rad_per_s } => format!(
                    "without odometry in it, the gyro's {} read {mean_rad_per_s:.4} rad/s on average, beyond {REST_TURN_RAD_PER_S} rad/s: a turn",
                    axis(a)
                ),
                RestRefusal::WheelsMoved { t_nanos } => {
                    format!(
                        "the wheels moved more than {REST_WHEEL_TRAVEL_M} m in it (by {} s)",
                        Secs(t_nanos)
                    )
                }
            };
            summary.warnings.push(format!(
                "[gyro] rest_calibration_s = {} s: refused, the robot was not at rest: {why}; only the configured bias was \
                 subtracted from then on (the estimate before it used the window's running mean)",
                self.sp.gyro_rest_calibration_secs
            ));
        }
        if self.calibrated {
            let b = self.stream.gyro_bias_estimate();
            summary.gyro_bias_rad_per_s = Some([b.x, b.y, b.z]);
        }
        Ok(summary)
    }
}

/// `[initial] align_from_sensors`: roll and pitch from the first accelerometer sample, the
/// heading from the first magnetometer sample after it (tilt-compensated with that roll and
/// pitch, plus the declination). Reads the log's first rows again; the main pass is untouched.
/// A first field whose magnitude or dip is not that of `[magnetometer] field_ut` and
/// `inclination_rad` (a magnet, steel: disturbed from the first sample) still gives the best
/// guess there is, but not a known heading: `yaw_rms_rad` becomes that of a uniform heading
/// (π/√3), and the estimator aligns to the first undisturbed samples.
fn align_initial_attitude(
    dir: &Path,
    robot: Option<&Path>,
    cfg: &mut crate::log::RobotConfig,
) -> Result<(), LogError> {
    let mut log =
        LogDir::open_with(dir, robot, SensorSet::NONE.with(SensorKind::Accel).with(SensorKind::Mag))?;
    let mut tilt: Option<(f64, f64)> = None;
    let mut yaw = None;
    while let Some((_, m)) = log.next_measurement()? {
        match m {
            Measurement::Imu { accel_m_per_s2: Some(a), .. } if tilt.is_none() => {
                tilt = Some(locfuse_core::accel::tilt_from_gravity(&-a));
            }
            Measurement::Mag { field_ut } => {
                if let Some((r, p)) = tilt {
                    let e = |v| locfuse_core::Estimate::new(v, 0.0);
                    let decl = cfg.magnetometer.map_or(0.0, |m| m.params.declination_rad);
                    let (sc_r, sc_p) = (locfuse_core::math::sin_cos(r), locfuse_core::math::sin_cos(p));
                    let dip = locfuse_core::mag::dip_sc(&field_ut, sc_r, sc_p);
                    let earth = cfg.magnetometer.is_none_or(|m| {
                        locfuse_core::attitude::field_matches(
                            field_ut.norm(),
                            dip,
                            m.params.field_ut,
                            m.params.inclination_rad,
                        )
                    });
                    yaw = Some((locfuse_core::mag::heading(&field_ut, e(r), e(p), 1.0, decl).value, earth));
                }
            }
            _ => {}
        }
        if tilt.is_some() && (yaw.is_some() || !log.present.contains(SensorKind::Mag)) {
            break;
        }
    }
    if let Some((r, p)) = tilt {
        cfg.initial.roll_rad = r;
        cfg.initial.pitch_rad = p;
    }
    if let Some((y, earth)) = yaw {
        cfg.initial.yaw_rad = y;
        if !earth {
            cfg.initial.yaw_rms_rad = core::f64::consts::PI / 3f64.sqrt();
        }
    }
    Ok(())
}

/// The span Eqs. (61)–(63) want of the own-speed window (s): long enough to average the encoder
/// quantisation, short enough to follow the robot's accelerations.
const SPEED_WINDOW_SPAN_S: (f64, f64) = (0.1, 0.2);

/// A notice when the default `[odometry] speed_window` (samples) spans a time outside
/// [`SPEED_WINDOW_SPAN_S`] at the log's odometry interval `dt_s`, with the value to set.
fn speed_window_notice(is_default: bool, window: usize, dt_s: Option<f64>) -> Option<String> {
    let dt = dt_s.filter(|_| is_default)?;
    let span = window as f64 * dt;
    let (lo, hi) = SPEED_WINDOW_SPAN_S;
    if (lo..=hi).contains(&span) {
        return None;
    }
    let max = locfuse_core::odometry::MAX_SPEED_WINDOW as f64;
    let better = (0.5 * (lo + hi) / dt).round().clamp(1.0, max);
    Some(format!(
        "[odometry] speed_window: the default {window} samples span {span:.3} s at this log's odometry rate \
         ({:.1} Hz), outside the {lo}–{hi} s that the own-speed estimate of Eqs. (61)–(63) needs; \
         set speed_window = {better} in robot.toml",
        1.0 / dt
    ))
}

/// Pushes [`Fusion::recent`] remembers: more than the stream holds back (128 IMU samples
/// waiting for odometry, with the other sensors' samples between them).
const RECENT: usize = 1024;

/// The sensor whose sample `r` is about; `None` for a step (its result not finite).
fn rejected_sensor(r: &Rejection) -> Option<SensorKind> {
    match *r {
        Rejection::NonFinite(k)
        | Rejection::NotNewer { sensor: k, .. }
        | Rejection::Late { sensor: k, .. }
        | Rejection::TimeJump { sensor: k, .. }
        | Rejection::Gated { sensor: k, .. }
        | Rejection::Overflow { sensor: k, .. } => Some(k),
        Rejection::BeforeEstimatorTime { .. } | Rejection::GyroSaturated { .. } => Some(SensorKind::Gyro),
        Rejection::WheelSpeed { .. } => Some(SensorKind::Odometry),
        Rejection::NoFix { .. } | Rejection::FixOutOfBounds { .. } => Some(SensorKind::Landmarks),
        Rejection::MagDisturbed { .. } => Some(SensorKind::Mag),
        _ => None,
    }
}

/// "gated" for samples an estimator did not use, "rejected" for the others.
fn rej_word(r: &Rejection) -> &'static str {
    if matches!(r, Rejection::Gated { .. }) { "gated" } else { "rejected" }
}

/// One run of rejections: first and last stamp (ns), how many.
type Episode = (i64, i64, u64);

/// Runs of one kind of rejection (a disturbed field, a saturated gyro), merged while less than
/// [`EPISODE_GAP_S`] apart: `(reason, file, runs)`.
#[derive(Default)]
struct Episodes(Vec<(&'static str, PathBuf, Vec<Episode>)>);

/// Rejections of one kind closer than this (s) belong to one episode.
const EPISODE_GAP_S: f64 = 1.0;

impl Episodes {
    fn see(&mut self, reason: &'static str, t: i64, file: &Path) {
        let i = self.0.iter().position(|(r, _, _)| *r == reason).unwrap_or_else(|| {
            self.0.push((reason, file.to_path_buf(), Vec::new()));
            self.0.len() - 1
        });
        let list = &mut self.0[i].2;
        match list.last_mut() {
            Some((_, last, n)) if (t - *last) as f64 * 1e-9 <= EPISODE_GAP_S => {
                *last = t;
                *n += 1;
            }
            _ => list.push((t, t, 1)),
        }
    }
}

fn push_warning(s: &mut Summary, kind: &str, text: String) {
    let n = s.rejected.entry(kind.to_owned()).or_insert(0);
    *n += 1;
    if *n <= 5 {
        s.warnings.push(text);
    }
}

/// Watches each stream for gaps.
struct GapWatch {
    limit_s: f64,
    last: [Option<i64>; 4],
    /// Sum (s) and count of the intervals that are not gaps.
    intervals: [(f64, u64); 4],
    usual_s: [Option<f64>; 4],
}

impl GapWatch {
    fn new(limit_s: f64) -> Self {
        Self { limit_s, last: [None; 4], intervals: [(0.0, 0); 4], usual_s: [None; 4] }
    }

    /// The mean interval of the odometry stream (s) outside its gaps.
    /// The stream restarted on another clock: its intervals start again.
    fn forget(&mut self) {
        self.last = [None; 4];
    }

    fn odometry_interval_s(&self) -> Option<f64> {
        let (sum, n) = self.intervals[0];
        (n > 0 && sum > 0.0).then(|| sum / n as f64)
    }

    fn see(&mut self, m: &Measurement, t: i64, path: &Path) -> Option<String> {
        let i = match m {
            Measurement::Odometry { .. } => 0,
            Measurement::Imu { .. } => 1,
            Measurement::Mag { .. } => 2,
            Measurement::Landmark(_) | Measurement::Sighting { .. } => 3,
        };
        let Some(prev) = self.last[i] else {
            self.last[i] = Some(t);
            return None;
        };
        if t <= prev {
            // A repeated or earlier stamp (a live stream's reordered line, a clock that went
            // back) is not an interval, and the intervals go on from the latest stamp (taking
            // it made the next sample's interval look like a gap): the stream judges the
            // sample. A clock that went back for good is followed by [`Self::forget`].
            return None;
        }
        self.last[i] = Some(t);
        let gap = (t - prev) as f64 * 1e-9;
        let usual = *self.usual_s[i].get_or_insert(gap);
        if gap < usual {
            self.usual_s[i] = Some(gap);
        }
        let limit = if i < 2 { self.limit_s } else { self.limit_s.max(5.0 * usual) };
        if gap <= limit {
            self.intervals[i].0 += gap;
            self.intervals[i].1 += 1;
        }
        (gap > limit).then(|| {
            let what = if i < 2 { "; the sensor is treated as failed during it" } else { "" };
            format!("{}: a gap of {gap:.3} s before t = {} s{what}", path.display(), secs_text(t))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stamp that goes back (a reordered live line, a clock set back) is no interval: it
    /// neither reports a gap nor spoils the usual interval by which later gaps are judged.
    #[test]
    fn stamps_that_go_back_are_not_intervals() {
        let mut g = GapWatch::new(0.25);
        let mag = Measurement::Mag { field_ut: nalgebra::Vector3::new(20.0, 0.0, 40.0) };
        let path = Path::new("magnetometer.csv");
        let s = 1_000_000_000;
        for k in 0..10 {
            assert_eq!(g.see(&mag, k * s, path), None);
        }
        // Back by 9 s, then on from there at 1 Hz: no gap while behind the latest stamp, and
        // the usual interval stays 1 s.
        assert_eq!(g.see(&mag, 0, path), None);
        for k in 1..5 {
            assert_eq!(g.see(&mag, k * s, path), None, "{k}");
        }
        assert_eq!(g.usual_s[2], Some(1.0));
        // The intervals go on from the latest stamp (9 s), not from a late one: the next at
        // 10 s is none (it was 10 s − 4 s, a gap after a late line); a real gap still shows.
        assert_eq!(g.see(&mag, 10 * s, path), None);
        assert!(g.see(&mag, 20 * s, path).is_some_and(|w| w.contains("a gap of 10.000 s")));
        // After a restart of the stream's clock, the intervals start again.
        g.forget();
        assert_eq!(g.see(&mag, 0, path), None);
        assert_eq!(g.see(&mag, s, path), None);
    }
}
