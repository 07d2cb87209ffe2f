//! `locfuse fuse --live`: merged measurement lines from standard input through either
//! estimator, each pose written and flushed as soon as it is computed, for piping a robot's
//! sensors through it; and `locfuse fuse DIR --emit-live`, a log directory as that line stream.
//!
//! The line format (`docs/log-format.md`, "The live stream"): each line is `SENSOR,t,...` where
//! `SENSOR` is the stem of a sensor file of the log format (`odometry`, `imu`, `magnetometer`,
//! `landmarks`, `markers`) and the rest is a row of that file, with its columns. A line
//! `SENSOR,t,COLUMN,...` (the second field is `t`) declares the columns of that sensor's
//! later lines, as a file's header does (`odometry,t,ticks_left,ticks_right` for encoder
//! counts); without one a sensor has the first column set of its file. Blank lines and lines
//! starting with `#` are ignored. The lines are fused in the order they arrive.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use locfuse_core::{SensorKind, SensorSet};

use crate::fuse::{Formatted, FuseError, Fusion, Options, RowWriter, Rows, Summary};
use crate::log::csvfile::parse_row;
use crate::log::write::push_secs;
use crate::log::{FILE_KINDS, LogDir, LogError, RobotConfig, RowPlace};

/// The name the live stream's errors give standard input.
pub const STDIN: &str = "stdin";

/// What a live run did beyond the fusion's summary.
#[derive(Clone, Debug, Default)]
pub struct LiveSummary {
    /// The fusion's summary.
    pub summary: Summary,
    /// Lines read.
    pub lines: u64,
    /// Bad lines skipped (`--skip-bad`).
    pub skipped: u64,
    /// For each line after which rows were written: the time from having read the line to the
    /// rows flushed (ns); empty unless asked for.
    pub latency_ns: Vec<u64>,
}

/// The sensors a live run fuses: `requested`, or those `robot.toml` describes.
///
/// # Errors
/// A requested sensor whose section `robot.toml` lacks.
fn live_sensors(
    robot: &RobotConfig,
    robot_path: &Path,
    requested: Option<SensorSet>,
) -> Result<SensorSet, FuseError> {
    let sections = [
        (SensorKind::Odometry, "odometry", robot.odometry.is_some() && robot.robot.is_some()),
        (SensorKind::Gyro, "gyro", robot.gyro.is_some()),
        (SensorKind::Accel, "accelerometer", robot.accelerometer.is_some()),
        (SensorKind::Mag, "magnetometer", robot.magnetometer.is_some()),
        (SensorKind::Landmarks, "landmarks", robot.landmarks.is_some() || robot.camera.is_some()),
    ];
    let mut set = SensorSet::NONE;
    for (k, section, configured) in sections {
        match requested {
            Some(r) if r.contains(k) && !configured => {
                return Err(FuseError::Param {
                    path: robot_path.display().to_string(),
                    reason: format!("--sensors {}: section [{section}] is required for it", k.name()),
                });
            }
            Some(r) if r.contains(k) => set = set.with(k),
            None if configured => set = set.with(k),
            _ => {}
        }
    }
    Ok(set)
}

/// A line of the live stream, for its errors.
struct LineAt<'a> {
    path: &'a Path,
    line: u64,
    columns: &'a [&'a str],
    t_nanos: i64,
}

impl RowPlace for LineAt<'_> {
    fn path(&self) -> &Path {
        self.path
    }
    fn line(&self) -> u64 {
        self.line
    }
    fn last_stamp(&self) -> Option<i64> {
        Some(self.t_nanos)
    }
    fn row_error(&self, reason: String) -> LogError {
        LogError::Row { path: self.path.to_path_buf(), line: self.line, reason }
    }
    fn field_error(&self, index: usize, reason: String) -> LogError {
        field_error(self.path, self.line, self.columns, index, reason)
    }
}

fn field_error(path: &Path, line: u64, columns: &[&str], index: usize, reason: String) -> LogError {
    LogError::Field {
        path: path.to_path_buf(),
        line,
        column: columns.get(index).map(|c| (*c).to_owned()).unwrap_or_default(),
        reason,
    }
}

/// Per sensor file kind: the column set in use, the `[time_offsets]` offset.
struct Lanes {
    set: [usize; FILE_KINDS.len()],
    offset_nanos: [i64; FILE_KINDS.len()],
}

/// The longest line of the live stream (bytes): a sample's line is about a hundred.
pub const MAX_LINE_BYTES: u64 = 1 << 16;

/// How a line read by [`read_line`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LineEnd {
    /// With its line end.
    Newline,
    /// Without one: the input ended within it.
    CutOff,
    /// Longer than [`MAX_LINE_BYTES`]: its length (bytes), the rest of it read and dropped
    /// (`bytes` holds its first [`MAX_LINE_BYTES`]).
    TooLong(u64),
    /// No line: the end of the input.
    Eof,
}

/// Read the next line into `bytes`, keeping at most [`MAX_LINE_BYTES`] of it: a serial line that
/// glitches into bytes without a line end would grow the memory without bound.
fn read_line(input: &mut dyn BufRead, bytes: &mut Vec<u8>) -> std::io::Result<LineEnd> {
    bytes.clear();
    let n = std::io::Read::take(&mut *input, MAX_LINE_BYTES).read_until(b'\n', bytes)?;
    if n == 0 {
        return Ok(LineEnd::Eof);
    }
    if bytes.ends_with(b"\n") {
        return Ok(LineEnd::Newline);
    }
    if (n as u64) < MAX_LINE_BYTES {
        return Ok(LineEnd::CutOff);
    }
    let (mut total, mut rest) = (n as u64, Vec::new());
    loop {
        rest.clear();
        let m = std::io::Read::take(&mut *input, MAX_LINE_BYTES).read_until(b'\n', &mut rest)?;
        if m == 0 && total == n as u64 {
            // Exactly MAX_LINE_BYTES, then the end of the input.
            return Ok(LineEnd::CutOff);
        }
        total += m as u64;
        if m == 0 || rest.ends_with(b"\n") {
            return Ok(LineEnd::TooLong(total));
        }
    }
}

/// Whether sensor file `stem`'s measurements are among `sensors`.
fn wanted(stem: &str, sensors: SensorSet) -> bool {
    match stem {
        "odometry" => sensors.contains(SensorKind::Odometry),
        "imu" => sensors.contains(SensorKind::Gyro) || sensors.contains(SensorKind::Accel),
        "magnetometer" => sensors.contains(SensorKind::Mag),
        _ => sensors.contains(SensorKind::Landmarks),
    }
}

/// Fuse the live stream `input` with the robot of `robot_path`, writing each row to `out` as
/// soon as it is computed and flushing after it; `warn` gets the lines skipped with
/// `skip_bad`. With `record_latency` each row's latency is kept for
/// [`LiveSummary::latency_ns`] (8 bytes a line; without it a run of any length keeps nothing).
/// Every step's output is written (`Outputs::PerStep`; a batch run writes one per stamp:
/// where one stamp gives several outputs, the later row supersedes the earlier).
///
/// # Errors
/// A bad line (naming `stdin`, the line and the column) unless `skip_bad`; a bad `robot.toml`;
/// `[initial] align_from_sensors` (it reads the log's first samples before fusing); a write error.
pub fn live(
    robot_path: &Path,
    opts: &Options,
    skip_bad: bool,
    record_latency: bool,
    input: &mut dyn BufRead,
    out: &mut dyn Write,
    warn: &mut dyn FnMut(&LogError),
) -> Result<LiveSummary, FuseError> {
    let robot = RobotConfig::load(robot_path)?;
    if robot.initial.align_from_sensors {
        return Err(FuseError::Param {
            path: robot_path.display().to_string(),
            reason: "[initial] align_from_sensors reads the log's first samples before fusing; \
                     it cannot be used with --live (set the initial attitude instead)"
                .into(),
        });
    }
    let sensors = live_sensors(&robot, robot_path, opts.sensors)?;
    let stdin = PathBuf::from(STDIN);
    let mut fusion = Fusion::new(&robot, robot_path, sensors, opts, vec![stdin.clone()], true)?;
    let mut conv = crate::log::Converter::new(&robot, robot_path)?;
    let offsets = robot.time_offsets.unwrap_or_default();
    let mut lanes = Lanes {
        set: [0; FILE_KINDS.len()],
        offset_nanos: FILE_KINDS.map(|(stem, _)| offsets.nanos_for(&format!("{stem}.csv"))),
    };
    if opts.format == crate::fuse::Format::Csv {
        writeln!(out, "{}", crate::log::columns::ESTIMATE.join(","))?;
        out.flush()?;
    }
    let mut sink = Formatted { rows: RowWriter::new(opts.format, sensors), out };
    let mut s = LiveSummary::default();
    let mut bytes = Vec::new();
    loop {
        let line_end =
            read_line(input, &mut bytes).map_err(|e| LogError::Io { path: stdin.clone(), error: e })?;
        if line_end == LineEnd::Eof {
            break;
        }
        let read_at = Instant::now();
        s.lines += 1;
        let bad = |reason: String| LogError::Row { path: stdin.clone(), line: s.lines, reason };
        match line_end {
            // A comment may be as long as it likes.
            LineEnd::TooLong(_) if bytes.trim_ascii_start().starts_with(b"#") => continue,
            LineEnd::TooLong(n) => {
                let e = bad(format!("a line of {n} bytes, longer than {MAX_LINE_BYTES}: not a sample"));
                if !skip_bad {
                    return Err(e.into());
                }
                warn(&e);
                s.skipped += 1;
                continue;
            }
            LineEnd::CutOff => {
                // The input ended within a line: its last number may be cut (`-10.0` read as `-1`).
                // A comment is a comment, ended or not.
                let comment = bytes.trim_ascii_start().starts_with(b"#");
                if !comment && !bytes.iter().all(u8::is_ascii_whitespace) {
                    warn(&bad("the input ended within this line (it has no line end): it may be cut off, \
                               so it is not used"
                        .into()));
                    s.skipped += 1;
                }
                break;
            }
            LineEnd::Eof | LineEnd::Newline => {}
        }
        let rows = fusion.rows();
        // A line that is not text (a glitch on a serial line) is a bad line like any other.
        let res = match std::str::from_utf8(&bytes) {
            Ok(text) => line(text, s.lines, &stdin, &robot, sensors, &mut lanes, &mut conv),
            Err(e) => Err(LogError::Row {
                path: stdin.clone(),
                line: s.lines,
                reason: format!("not UTF-8 text (an invalid byte after {} valid ones)", e.valid_up_to()),
            }),
        };
        match res {
            Ok(Some((t, m))) => fusion.push(&mut sink, t, &m, 0, s.lines)?,
            Ok(None) => {}
            Err(e) if skip_bad => {
                warn(&e);
                s.skipped += 1;
            }
            Err(e) => return Err(e.into()),
        }
        if fusion.rows() > rows {
            sink.flush()?;
            if record_latency {
                s.latency_ns.push(u64::try_from(read_at.elapsed().as_nanos()).unwrap_or(u64::MAX));
            }
        }
    }
    s.summary = fusion.finish(&mut sink)?;
    s.summary.warnings.extend(conv.marker_warnings);
    if conv.rejected_markers > 0 {
        s.summary.rejected.insert("unknown mark id".into(), conv.rejected_markers);
    }
    if s.skipped > 0 {
        s.summary.rejected.insert("bad line".into(), s.skipped);
    }
    Ok(s)
}

/// One line of the live stream: `None` for a blank, comment or header line, or a sensor not
/// fused; otherwise the measurement and its stamp (ns) with `[time_offsets]`.
fn line(
    text: &str,
    number: u64,
    stdin: &Path,
    robot: &RobotConfig,
    sensors: SensorSet,
    lanes: &mut Lanes,
    conv: &mut crate::log::Converter,
) -> Result<Option<(i64, locfuse_core::Measurement)>, LogError> {
    let text = text.trim_end_matches(['\n', '\r']);
    if text.trim().is_empty() || text.trim_start().starts_with('#') {
        return Ok(None);
    }
    let row_error = |reason: String| LogError::Row { path: stdin.to_path_buf(), line: number, reason };
    let (stem, rest) = text.split_once(',').unwrap_or((text, ""));
    let stem = stem.trim();
    let Some(fi) = FILE_KINDS.iter().position(|(n, _)| *n == stem) else {
        let names: Vec<&str> = FILE_KINDS.iter().map(|f| f.0).collect();
        return Err(row_error(format!(
            "unknown sensor `{}` (a line is SENSOR,t,... with SENSOR one of {})",
            crate::log::csvfile::shown_text(stem),
            names.join(", ")
        )));
    };
    let sets = FILE_KINDS[fi].1;
    let fields = rest.split(',').map(str::trim);
    if rest.split(',').next().map(str::trim) == Some("t") {
        let k = sets.iter().position(|(cols, _)| cols.iter().copied().eq(fields.clone()));
        let Some(k) = k else {
            let want: Vec<String> = sets.iter().map(|(c, _)| format!("{stem},{}", c.join(","))).collect();
            return Err(row_error(format!(
                "header `{}` is not {}",
                crate::log::csvfile::shown_text(text),
                want.join(" or ")
            )));
        };
        lanes.set[fi] = k;
        return Ok(None);
    }
    let (cols, kind) = sets[lanes.set[fi]];
    let count = fields.clone().count();
    if count != cols.len() {
        return Err(row_error(format!(
            "{count} fields after `{stem}` where its columns {} are {}",
            cols.join(","),
            cols.len()
        )));
    }
    if !wanted(stem, sensors) {
        return Ok(None);
    }
    // A stamp before its sensor's previous one is not the line's fault here, as it is in a
    // file: a sensor board restarts, a clock is set. The stream rejects such a sample as not
    // newer (a warning naming the line) and follows a clock that was reset
    // (`StreamParams::clock_restart_samples`).
    let row = parse_row(fields, false, &mut None, &|i, e| field_error(stdin, number, cols, i, e))?;
    let at = LineAt { path: stdin, line: number, columns: cols, t_nanos: row.t_nanos };
    let Some(m) = conv.convert(robot, kind, &row.values, &at)? else { return Ok(None) };
    Ok(Some((locfuse_log::offset_stamp(row.t_nanos, lanes.offset_nanos[fi], &at)?, m)))
}

/// Write the log in `dir` (robot description `robot`, or `dir/robot.toml`) as the live stream:
/// every row of its sensor files of `sensors` in the order `locfuse fuse` reads them, each
/// sensor's header line before its first row; returns the lines written. Stamps and values as
/// in the files (the stamp to the nanosecond, values in their shortest exact form), so a
/// `--live` run on the output fuses what `fuse DIR` fuses.
///
/// # Errors
/// A malformed log, a write error.
pub fn emit(
    dir: &Path,
    robot: Option<&Path>,
    sensors: SensorSet,
    out: &mut dyn Write,
) -> Result<u64, FuseError> {
    let mut log = LogDir::open_with(dir, robot, sensors)?;
    let mut seen: Vec<&'static str> = Vec::new();
    let (mut line, mut buf, mut n) = (String::new(), ryu::Buffer::new(), 0);
    while let Some((stem, columns, row)) = log.next_raw()? {
        line.clear();
        if !seen.contains(&stem) {
            seen.push(stem);
            line.push_str(stem);
            for c in &columns {
                line.push(',');
                line.push_str(c);
            }
            line.push('\n');
            n += 1;
        }
        line.push_str(stem);
        line.push(',');
        push_secs(&mut line, row.t_nanos);
        for v in &row.values[..columns.len() - 1] {
            line.push(',');
            line.push_str(buf.format(*v));
        }
        line.push('\n');
        out.write_all(line.as_bytes())?;
        n += 1;
    }
    out.flush()?;
    Ok(n)
}

/// The median, 99th percentile and largest of `ns` (ns), `None` when empty.
pub fn percentiles(ns: &[u64]) -> Option<(u64, u64, u64)> {
    let mut v = ns.to_vec();
    v.sort_unstable();
    let at = |q: f64| {
        #[expect(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "an index in 0..len")]
        let i = ((v.len() - 1) as f64 * q).round() as usize;
        v[i]
    };
    (!v.is_empty()).then(|| (at(0.5), at(0.99), at(1.0)))
}
