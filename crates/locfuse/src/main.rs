//! The `locfuse` command line: simulate, fuse, evaluate, reproduce the paper, benchmark.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

/// Precise localization of small wheeled robots: the MSE-weighted sensor fusion of Nemec et al.
/// (2019) and its EKF baseline, a simulator of the paper's evaluation, and tools to fuse and
/// evaluate recorded logs.
///
/// Frames: world NED, body FRD, Z-Y-X Euler angles (positive yaw turns the nose right); SI units
/// and radians. The log directory format is described in docs/log-format.md.
#[derive(Parser)]
#[command(
    name = "locfuse",
    version,
    about,
    long_about,
    after_help = "Examples:\n  locfuse reproduce                                  the paper's tables on simulated data\n  locfuse simulate --scenario slope30 --out log      a simulated log directory\n  locfuse fuse log --method mse --out est.csv        fuse it (or your robot's log)\n  locfuse eval --truth log/ground_truth.csv --estimate est.csv"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum ScenarioArg {
    /// Level ground (the paper's Table 4).
    Flat,
    /// A plane tilted by 30° (Table 5).
    Slope30,
    /// Rolling hills, slopes up to 15°.
    Hills,
}

#[derive(Clone, Copy, ValueEnum)]
enum LandmarkArg {
    /// Pose fixes with 5 mm / 0.10 rad noise (the paper's experiment): landmarks.csv.
    Fixes,
    /// Ceiling marks on a grid, seen as pixel detections: markers.csv and [[marks]].
    Marks,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a random trajectory and write a complete log directory.
    Simulate {
        /// Terrain.
        #[arg(long, value_enum, default_value = "flat")]
        scenario: ScenarioArg,
        /// Duration (s).
        #[arg(long, default_value_t = 100.0)]
        duration: f64,
        /// Seed of every random process; the same seed gives byte-identical files.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output directory (created if missing; must be empty unless --force).
        #[arg(long)]
        out: PathBuf,
        /// Overwrite the files of a non-empty output directory.
        #[arg(long)]
        force: bool,
        /// How landmarks are observed.
        #[arg(long, value_enum, default_value = "fixes")]
        landmarks: LandmarkArg,
        /// Override a simulation parameter, NAME=VALUE in the unit that --print-params shows
        /// (repeatable), e.g. --set slip_correlation=2.
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// Print every simulation parameter with its unit and source before simulating.
        #[arg(long)]
        print_params: bool,
    },
    /// Fuse a recorded log directory with either estimator and write the estimates.
    ///
    /// Reads robot.toml and the sensor files (docs/log-format.md), merged by time and streamed
    /// (memory does not grow with the log's length), and writes one row per output step (the
    /// IMU rate): t,x,y,z,roll,pitch,yaw,mse_x,mse_y,mse_z,mse_roll,mse_pitch,mse_yaw, or the
    /// TUM format. Without odometry only the attitude is estimated: the position columns are
    /// left empty (CSV) or 0 (TUM).
    Fuse {
        /// The log directory.
        dir: PathBuf,
        /// The estimator: the paper's method (consistent reading), as printed, or the EKF.
        #[arg(long, value_enum, default_value = "mse")]
        method: MethodArg,
        /// Sensors to use, comma separated, from odometry,gyro,accel,mag,landmarks (default:
        /// every sensor with a file in the log).
        #[arg(long)]
        sensors: Option<String>,
        /// Output file, written to a temporary file and renamed when complete (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value = "csv")]
        format: FormatArg,
        /// A gap longer than this in the odometry or IMU stream is reported and the sensor is
        /// treated as failed during it (s).
        #[arg(long, default_value_t = 0.25)]
        gap_limit: f64,
        /// Read the robot description from this file instead of DIR/robot.toml.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Skip the quick checks of the log's first 60 s (`locfuse check`) run before fusing.
        #[arg(long)]
        no_check: bool,
    },
    /// Check a log for convention, unit, timing and calibration mistakes (docs/check.md).
    ///
    /// Compares what must agree in a correct log: the accelerometer's mean with gravity in FRD,
    /// the gyro's yaw rate with the odometry's turn rate, the magnetic and gravity vectors'
    /// rotation in the body with the gyro's, the field's norm and dip with [magnetometer].
    /// Reports each finding with its file, evidence, likely cause and fix; estimates axle
    /// width, wheel ratio, gyro bias at rest, hard and soft iron and clock offsets, each with
    /// its standard error. Exit status: 0 when nothing is wrong, 2 when a finding of severity
    /// warning or error is raised, 1 when the log cannot be read.
    Check {
        /// The log directory.
        dir: PathBuf,
        /// Print one JSON object: {"findings": [...], "estimates": {...}} (docs/check.md).
        #[arg(long)]
        json: bool,
        /// Also print a corrected robot.toml fragment.
        #[arg(long)]
        suggest: bool,
        /// Read the robot description from this file instead of DIR/robot.toml.
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// Compare an estimate with the truth: RMSE of position (Eq. (82)) and angles, orientation
    /// errors, maximum and final errors.
    ///
    /// The estimate is interpolated at the truth's time stamps (position linearly, angles along
    /// the shorter way round); truth outside the estimate's span is skipped. Both files may be
    /// CSV (ground_truth.csv, an estimate of `locfuse fuse`) or TUM. Attitude-only truth
    /// (t,roll,pitch,yaw) gives the angle metrics only.
    Eval {
        /// The truth (e.g. DIR/ground_truth.csv).
        #[arg(long)]
        truth: PathBuf,
        /// The estimate.
        #[arg(long)]
        estimate: PathBuf,
        /// Print one JSON object (docs/evaluation.md has the schema).
        #[arg(long)]
        json: bool,
    },
    /// Convert a pose CSV (ground_truth.csv or an estimate) to the TUM format for other tools.
    ToTum {
        /// The CSV file.
        input: PathBuf,
        /// The TUM file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Reproduce the paper's Tables 4, 5 and 6 on simulated random trajectories.
    ///
    /// For slopes 0° and 30°, the five cumulative sensor sets and the three methods (the EKF,
    /// the paper's method as printed, its consistent reading), the mean over the trajectories of
    /// the RMSE of position and angles, beside the paper's values; then the time each method
    /// takes over one long record (Table 6). The same seed gives the same output whatever the
    /// number of threads.
    Reproduce {
        /// Random trajectories per table cell (the paper: 20).
        #[arg(long, default_value_t = 20)]
        trajectories: u64,
        /// Duration of each trajectory (s) (the paper: 100).
        #[arg(long, default_value_t = 100.0)]
        duration: f64,
        /// Base seed: trajectory k uses seed + k.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Length of the record timed for Table 6 (s); 0 skips it.
        #[arg(long, default_value_t = 10_000.0)]
        record: f64,
        /// Print one JSON object instead of the tables (docs/reproduction.md has the schema).
        #[arg(long)]
        json: bool,
        /// Also write SVG plots into this directory.
        #[arg(long)]
        plots: Option<PathBuf>,
        /// Override a simulation parameter, NAME=VALUE (repeatable); see `simulate --print-params`.
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// Worker threads (default: all cores). The output does not depend on it.
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Time both methods over a simulated record held in memory (the simulation is not timed).
    Bench {
        /// Length of the record (s).
        #[arg(long, default_value_t = 10_000.0)]
        duration: f64,
        /// Which methods.
        #[arg(long, value_enum, default_value = "both")]
        method: BenchMethod,
        /// Passes over the record; the median is reported (and instruction counters see K
        /// passes per run).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Seed of the record.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print one JSON object: steps, mse_ns_per_step, ekf_ns_per_step, ratio.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum MethodArg {
    /// The paper's method, consistent reading (docs/equations.md).
    Mse,
    /// The paper's method as printed.
    MsePaper,
    /// The EKF baseline.
    Ekf,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FormatArg {
    /// CSV with a header.
    Csv,
    /// TUM: t x y z qx qy qz qw.
    Tum,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum BenchMethod {
    /// The fusion method (consistent reading).
    Mse,
    /// The EKF.
    Ekf,
    /// Both, and their ratio.
    Both,
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            let broken_pipe = |c: &(dyn std::error::Error + 'static)| {
                let kind = c.downcast_ref::<std::io::Error>().map(std::io::Error::kind);
                let kind = kind.or_else(|| {
                    c.downcast_ref::<serde_json::Error>().and_then(serde_json::Error::io_error_kind)
                });
                kind == Some(std::io::ErrorKind::BrokenPipe)
            };
            if e.chain().any(broken_pipe) {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A progress bar on a terminal, nothing otherwise.
fn progress_bar(len: u64, unit: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template(&format!(
        "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {unit} (eta {{eta}})"
    ))
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar
}

fn sim_config(
    scenario: ScenarioArg,
    duration: f64,
    landmarks: LandmarkArg,
    set: &[String],
) -> Result<locfuse_sim::SimConfig> {
    if !(duration.is_finite() && duration > 0.0) {
        bail!("--duration must be a positive number of seconds, not {duration}");
    }
    let scenario = match scenario {
        ScenarioArg::Flat => locfuse_sim::Scenario::Flat,
        ScenarioArg::Slope30 => locfuse_sim::Scenario::Slope30,
        ScenarioArg::Hills => locfuse_sim::Scenario::Hills,
    };
    let mut cfg = locfuse_sim::SimConfig::new(scenario, duration);
    cfg.landmark_mode = match landmarks {
        LandmarkArg::Fixes => locfuse_sim::LandmarkMode::Fixes,
        LandmarkArg::Marks => locfuse_sim::LandmarkMode::Marks,
    };
    for (name, v) in parse_sets(set)? {
        cfg.set(&name, v).map_err(|e| anyhow::anyhow!("--set {name}: {e}"))?;
    }
    Ok(cfg)
}

fn parse_sets(set: &[String]) -> Result<Vec<(String, f64)>> {
    set.iter()
        .map(|s| {
            let (name, value) =
                s.split_once('=').with_context(|| format!("--set {s}: expected NAME=VALUE"))?;
            let v: f64 =
                value.trim().parse().with_context(|| format!("--set {s}: `{value}` is not a number"))?;
            Ok((name.trim().to_owned(), v))
        })
        .collect()
}

fn print_params(cfg: &locfuse_sim::SimConfig) -> Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{:<28} {:>14} {:<7} source", "parameter", "value", "unit")?;
    for p in cfg.parameters() {
        writeln!(out, "{:<28} {:>14.6} {:<7} {}", p.name, p.value, p.unit, p.source)?;
    }
    Ok(())
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    if let Command::Check { dir, json, suggest, robot } = &cli.command {
        return check(dir, *json, *suggest, robot.clone());
    }
    match cli.command {
        Command::Simulate { scenario, duration, seed, out, force, landmarks, set, print_params } => {
            simulate(scenario, duration, seed, out, force, landmarks, set, print_params)
        }
        Command::Reproduce { trajectories, duration, seed, record, json, plots, set, threads } => {
            reproduce(trajectories, duration, seed, record, json, plots, set, threads)
        }
        Command::Bench { duration, method, repeat, seed, json } => {
            bench(duration, method, repeat, seed, json)
        }
        Command::Fuse { dir, method, sensors, out, format, gap_limit, robot, no_check } => {
            fuse(&dir, method, sensors.as_deref(), out.as_deref(), format, gap_limit, robot, no_check)
        }
        Command::Eval { truth, estimate, json } => eval(&truth, &estimate, json),
        Command::ToTum { input, out } => to_tum(&input, &out),
        Command::Check { .. } => unreachable!("handled above"),
    }
    .map(|()| ExitCode::SUCCESS)
}

/// Exit status of `check` when a finding of severity warning or error is raised.
const EXIT_FINDINGS: u8 = 2;

fn check(dir: &Path, json: bool, suggest: bool, robot: Option<PathBuf>) -> Result<ExitCode> {
    use locfuse::check::Severity;
    let opts = locfuse::check::Options { robot, max_seconds: None, quick: false };
    let report = locfuse::check::check(dir, &opts)?;
    let mut out = std::io::stdout().lock();
    if json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        let problems = report.findings.iter().filter(|f| f.severity >= Severity::Warning).count();
        writeln!(out, "checked {}: {problems} finding(s) of severity warning or error", dir.display())?;
        for f in &report.findings {
            let sev = match f.severity {
                Severity::Error => "error",
                Severity::Warning => "warning",
                Severity::Info => "info",
            };
            writeln!(
                out,
                "\n{sev} [{}] {}\n  {}\n  evidence: {}\n  fix: {}",
                f.check, f.file, f.message, f.evidence, f.suggestion
            )?;
        }
        writeln!(out, "\nestimates:")?;
        for (k, v) in &report.estimates {
            writeln!(out, "  {k}: {v}")?;
        }
    }
    if suggest {
        let frag = report.suggested_toml();
        if frag.is_empty() {
            writeln!(out, "\n# --suggest: nothing to change in robot.toml")?;
        } else {
            writeln!(
                out,
                "\n# --suggest: corrected robot.toml keys (merge into {})\n{frag}",
                dir.join("robot.toml").display()
            )?;
        }
    }
    Ok(if report.has_problems() { ExitCode::from(EXIT_FINDINGS) } else { ExitCode::SUCCESS })
}

#[expect(clippy::too_many_arguments, clippy::needless_pass_by_value, reason = "the command's options")]
fn simulate(
    scenario: ScenarioArg,
    duration: f64,
    seed: u64,
    out: PathBuf,
    force: bool,
    landmarks: LandmarkArg,
    set: Vec<String>,
    show: bool,
) -> Result<()> {
    let cfg = sim_config(scenario, duration, landmarks, &set)?;
    if show {
        print_params(&cfg)?;
    }
    locfuse::log::write::check_output_dir(&out)?;
    if locfuse::log::write::is_non_empty_dir(&out) && !force {
        bail!("{}: the directory is not empty (use --force to overwrite its files)", out.display());
    }
    locfuse::log::write::create_dir(&out)?;
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "a positive duration in whole seconds"
    )]
    let bar = progress_bar(duration.ceil() as u64, "s simulated");
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "a positive time in whole seconds"
    )]
    let w = locfuse::simulate::write_log(&cfg, seed, &out, |t| bar.set_position(t as u64))?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {}: {} odometry, {} IMU, {} magnetometer, {} landmark and {} truth rows",
        out.display(),
        w.rows[0],
        w.rows[1],
        w.rows[2],
        w.rows[3],
        w.rows[4]
    );
    Ok(())
}

#[expect(clippy::too_many_arguments, clippy::needless_pass_by_value, reason = "the command's options")]
fn reproduce(
    trajectories: u64,
    duration: f64,
    seed: u64,
    record: f64,
    json: bool,
    plots: Option<PathBuf>,
    set: Vec<String>,
    threads: Option<usize>,
) -> Result<()> {
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("--threads")?;
    }
    if trajectories == 0 {
        bail!("--trajectories must be at least 1");
    }
    if !(duration.is_finite() && duration > 0.0 && record.is_finite() && record >= 0.0) {
        bail!("--duration must be > 0 and --record ≥ 0 seconds");
    }
    let overrides = parse_sets(&set)?;
    let opts =
        locfuse::reproduce::Options { trajectories, duration_s: duration, seed, record_s: record, overrides };
    let bar = progress_bar(0, "trajectories");
    let report = locfuse::reproduce::reproduce(&opts, &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .map_err(|e| anyhow::anyhow!("--set: {e}"))?;
    bar.finish_and_clear();
    let mut out = std::io::stdout().lock();
    if json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        write!(out, "{}", locfuse::reproduce::render(&report, &opts))?;
    }
    if let Some(dir) = plots {
        let files = locfuse::plots::write_all(&dir, &report, &opts)?;
        eprintln!("wrote {} plots into {}", files.len(), dir.display());
    }
    Ok(())
}

fn bench(duration: f64, method: BenchMethod, repeat: usize, seed: u64, json: bool) -> Result<()> {
    if !(duration.is_finite() && duration > 0.0) {
        bail!("--duration must be a positive number of seconds");
    }
    let cfg = locfuse_sim::SimConfig::new(locfuse_sim::Scenario::Flat, duration);
    eprintln!("simulating a {duration} s record (not timed)…");
    let rec = locfuse::reproduce::record(&cfg, seed, duration);
    let steps = rec.steps as f64;
    let ns = |m| locfuse::reproduce::time_method(&rec, m, repeat) * 1e9 / steps;
    let mse = (method != BenchMethod::Ekf)
        .then(|| ns(locfuse::setup::Method::Mse(locfuse_core::mse_fusion::Variant::Consistent)));
    let ekf = (method != BenchMethod::Mse).then(|| ns(locfuse::setup::Method::Ekf));
    let ratio = mse.zip(ekf).map(|(m, e)| e / m);
    let mut out = std::io::stdout().lock();
    if json {
        let v = serde_json::json!({"steps": rec.steps, "mse_ns_per_step": mse, "ekf_ns_per_step": ekf, "ratio": ratio, "repeat": repeat, "record_s": duration});
        writeln!(out, "{v}")?;
    } else {
        writeln!(
            out,
            "record: {duration} s, {} steps (IMU samples), every sensor on; median of {repeat} passes",
            rec.steps
        )?;
        if let Some(m) = mse {
            writeln!(out, "mse: {m:8.1} ns per step")?;
        }
        if let Some(e) = ekf {
            writeln!(out, "ekf: {e:8.1} ns per step")?;
        }
        if let Some(r) = ratio {
            writeln!(out, "ratio ekf/mse: {r:.2} (the paper's Table 6: 17.33 s / 4.01 s = 4.32)")?;
        }
    }
    Ok(())
}

#[expect(clippy::too_many_arguments, reason = "the command's options")]
fn fuse(
    dir: &Path,
    method: MethodArg,
    sensors: Option<&str>,
    out: Option<&Path>,
    format: FormatArg,
    gap_limit: f64,
    robot: Option<PathBuf>,
    no_check: bool,
) -> Result<()> {
    use locfuse::fuse::{Format, Options, parse_sensors};
    if !(gap_limit.is_finite() && gap_limit > 0.0) {
        bail!("--gap-limit must be a positive number of seconds");
    }
    if !no_check {
        // The quick checks: the first 60 s of every file (docs/check.md).
        let opts = locfuse::check::Options { robot: robot.clone(), max_seconds: Some(60.0), quick: true };
        let report = locfuse::check::check(dir, &opts)?;
        for f in report.findings.iter().filter(|f| f.severity >= locfuse::check::Severity::Warning) {
            eprintln!("warning: check [{}] {}: {} (fix: {})", f.check, f.file, f.message, f.suggestion);
        }
    }
    let sensors = sensors.map(parse_sensors).transpose().map_err(|e| anyhow::anyhow!("--sensors: {e}"))?;
    let method = match method {
        MethodArg::Mse => locfuse::setup::Method::Mse(locfuse_core::mse_fusion::Variant::Consistent),
        MethodArg::MsePaper => locfuse::setup::Method::Mse(locfuse_core::mse_fusion::Variant::Paper),
        MethodArg::Ekf => locfuse::setup::Method::Ekf,
    };
    let format = if format == FormatArg::Csv { Format::Csv } else { Format::Tum };
    let opts = Options { method, sensors, format, gap_limit_s: gap_limit, robot };
    let bar = progress_bar(0, "bytes");
    let summary = locfuse::fuse::fuse(dir, &opts, out, &mut |read, total| {
        bar.set_length(total);
        bar.set_position(read);
    })?;
    bar.finish_and_clear();
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    if let Some([x, y, z]) = summary.gyro_bias_rad_per_s {
        eprintln!("gyro bias subtracted: [{x:.5}, {y:.5}, {z:.5}] rad/s");
    }
    let rejected: Vec<String> = summary.rejected.iter().map(|(k, n)| format!("{n} × {k}")).collect();
    let names: Vec<&str> = locfuse_core::SensorKind::ALL
        .iter()
        .filter(|k| summary.sensors.contains(**k))
        .map(|k| k.name())
        .collect();
    eprintln!(
        "fused {} with {} ({}): {} rows{}{}",
        dir.display(),
        method.name(),
        names.join(","),
        summary.rows,
        out.map(|p| format!(" into {}", p.display())).unwrap_or_default(),
        if rejected.is_empty() { String::new() } else { format!("; reported: {}", rejected.join(", ")) }
    );
    Ok(())
}

fn eval(truth: &Path, estimate: &Path, json: bool) -> Result<()> {
    let m = locfuse::eval::evaluate(truth, estimate)?;
    let mut out = std::io::stdout().lock();
    if json {
        serde_json::to_writer(&mut out, &m)?;
        writeln!(out)?;
        return Ok(());
    }
    let mm = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{:.2} mm", 1e3 * x));
    let mr = |v: f64| format!("{:.2} mrad ({:.3}°)", 1e3 * v, v.to_degrees());
    writeln!(out, "samples compared: {}", m.samples)?;
    writeln!(
        out,
        "RMSE position (Eq. 82): {}   max {}   final {}",
        mm(m.rmse_xyz_m),
        mm(m.max_xyz_m),
        mm(m.final_xyz_m)
    )?;
    writeln!(out, "RMSE roll:  {}   max {}", mr(m.rmse_roll_rad), mr(m.max_roll_pitch_yaw_rad[0]))?;
    writeln!(out, "RMSE pitch: {}   max {}", mr(m.rmse_pitch_rad), mr(m.max_roll_pitch_yaw_rad[1]))?;
    writeln!(out, "RMSE yaw:   {}   max {}", mr(m.rmse_yaw_rad), mr(m.max_roll_pitch_yaw_rad[2]))?;
    writeln!(
        out,
        "orientation RMSE: total {}, heading {}, inclination {}",
        mr(m.total_rmse_rad),
        mr(m.heading_rmse_rad),
        mr(m.inclination_rmse_rad)
    )?;
    Ok(())
}

fn to_tum(input: &Path, out: &Path) -> Result<()> {
    locfuse::log::write::check_output(out)?;
    let mut r = locfuse::eval::PoseReader::open(input)?;
    let mut f = locfuse::log::write::AtomicFile::create(out, "")?;
    let mut n = 0u64;
    while let Some(s) = r.next_sample()? {
        let rot = locfuse_core::pose::rotation_from_euler(s.attitude);
        let q =
            nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(rot));
        let p = s.position.unwrap_or_else(nalgebra::Vector3::zeros);
        f.write_row_sep(s.t_nanos, &[p.x, p.y, p.z, q.i, q.j, q.k, q.w], ' ')?;
        n += 1;
    }
    f.finish()?;
    eprintln!("wrote {n} poses to {}", out.display());
    Ok(())
}
