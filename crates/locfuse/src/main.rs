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
        /// Duration (s), at most 1e5.
        #[arg(long, default_value_t = 100.0)]
        duration: f64,
        /// Seed of every random process; the same seed gives byte-identical files.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output directory (created if missing; must be empty unless --force).
        #[arg(long)]
        out: PathBuf,
        /// Write into a non-empty output directory: the log's files are replaced, and the log
        /// files this run does not write (the other landmark files, compressed copies) removed.
        #[arg(long)]
        force: bool,
        /// How landmarks are observed.
        #[arg(long, value_enum, default_value = "fixes")]
        landmarks: LandmarkArg,
        /// Ceiling marks seen by a pinhole camera: write camera/ (frames.csv and PNG frames at
        /// the landmark rate, rendered from the true pose; camera/ideal_markers.csv, the exact
        /// projections) instead of landmarks.csv, and the pinhole [camera] and [[marks]] in
        /// robot.toml (docs/landmarks.md). Overrides --landmarks.
        #[arg(long)]
        camera: bool,
        /// Override a simulation parameter, NAME=VALUE in the unit that --print-params shows
        /// (repeatable), e.g. --set slip_correlation=2. Every listed name is settable; a value
        /// outside the range --print-params shows is an error, not clamped.
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// Print every simulation parameter with its value, unit, source and valid range
        /// before simulating.
        #[arg(long)]
        print_params: bool,
    },
    /// Fuse a recorded log directory with either estimator and write the estimates.
    ///
    /// Reads robot.toml and the sensor files (docs/log-format.md), merged by time and streamed
    /// (memory does not grow with the log's length), and writes one row per output step (the
    /// IMU rate): t,x,y,z,roll,pitch,yaw,mse_x,mse_y,mse_z,mse_roll,mse_pitch,mse_yaw, or the
    /// TUM format. Without odometry only the attitude is estimated: the position columns are
    /// left empty (CSV; TUM, which has no empty field, is refused then).
    Fuse {
        /// The log directory (with --live: optional, for its robot.toml).
        #[arg(required_unless_present = "live")]
        dir: Option<PathBuf>,
        /// The estimator: the paper's method (consistent reading), as printed, or the EKF.
        #[arg(long, value_enum, default_value = "mse")]
        method: MethodArg,
        /// Sensors to use, comma separated, from odometry,gyro,accel,mag,landmarks (default:
        /// every sensor with a file in the log).
        #[arg(long)]
        sensors: Option<String>,
        /// Output file (`-` or none: standard output). A file is written to
        /// `FILE.XXXXXX.partial` beside it and renamed when complete (a symbolic link's target
        /// is replaced); a device or FIFO is written in place.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value = "csv")]
        format: FormatArg,
        /// A gap longer than this in the odometry or IMU stream is reported and the sensor is
        /// treated as failed during it (s).
        #[arg(long, default_value_t = 0.25)]
        gap_limit: f64,
        /// How long IMU samples wait for an odometry sample of their time (s): odometry that
        /// arrives later than this is rejected as late and reported (its distance then enters
        /// with the next sample in time). At most 128 IMU samples wait, whatever this says.
        #[arg(long, default_value_t = 0.25)]
        odometry_latency: f64,
        /// Read the robot description from this file instead of DIR/robot.toml.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Skip the quick checks of the log's first 60 s (`locfuse check`) run before fusing.
        #[arg(long)]
        no_check: bool,
        /// Turn camera detections into fixes as if the robot were level (the paper's
        /// vertical-camera assumption), instead of with the estimated roll and pitch.
        #[arg(long)]
        level_camera: bool,
        /// Live mode: read merged measurement lines from standard input (SENSOR,t,... with
        /// SENSOR a sensor file's stem, odometry, imu, magnetometer, landmarks or markers, and
        /// that file's columns; docs/log-format.md, "The live stream") and write each pose to
        /// standard output as soon as it is computed, flushed after each row. Needs --robot FILE
        /// or DIR (its robot.toml). A bad line is an error naming stdin, the line and the
        /// column; end of input ends the run with the summary on standard error.
        #[arg(long, conflicts_with_all = ["out", "emit_live", "no_check"])]
        live: bool,
        /// With --live: report a bad line on standard error and go on, instead of stopping.
        #[arg(long, requires = "live")]
        skip_bad: bool,
        /// With --live: print the per-line latency on standard error at the end: from having
        /// read a line to the rows it completed flushed (median, 99th percentile, largest; µs).
        #[arg(long, requires = "live")]
        latency: bool,
        /// Write the log in DIR as the live line stream (what --live reads) to standard
        /// output instead of fusing it: each sensor's header line, then every row in the order
        /// `fuse` reads them. `locfuse fuse DIR --emit-live | locfuse fuse --live --robot
        /// DIR/robot.toml` gives the rows of `locfuse fuse DIR`.
        #[arg(long, conflicts_with = "out")]
        emit_live: bool,
    },
    /// Detect AprilTag tag36h11 marks in camera frames and write markers.csv.
    ///
    /// Reads DIR/camera/frames.csv (t,file; file relative to camera/) and the images (8-bit
    /// grey or RGB PNG), and writes the detections in the markers.csv format with the tags'
    /// corners (docs/log-format.md, docs/landmarks.md): the tag's centre pixel u, v (OpenCV
    /// convention: the top-left pixel's centre is 0,0), its direction psi in the image, and the
    /// corners u0,v0 … u3,v3 from the printed tag's top-left, clockwise. A missing or unreadable
    /// image, a frame listed twice, a tag not in robot.toml's [[marks]] (when DIR/robot.toml
    /// exists) or with a low decision margin is reported with file and line and skipped; the
    /// run goes on. `fuse` runs this itself when camera/ is present and markers.csv is not.
    Detect {
        /// The log directory.
        dir: PathBuf,
        /// Output file (default DIR/markers.csv), written through a temporary file.
        #[arg(long)]
        out: Option<PathBuf>,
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
        /// Instead: fit the estimate's horizontal track rigidly (rotation about the vertical and
        /// translation, no scale) onto the truth's positions and report the RMS of what is
        /// left: for references in another frame, such as GNSS (t,x,y,z) against odometry.
        #[arg(long)]
        fit_2d: bool,
    },
    /// Turn a ROS 2 bag (a rosbag2 directory with MCAP storage, or an .mcap file) into a log
    /// directory with a robot.toml skeleton (docs/ros.md).
    ///
    /// Reads sensor_msgs/msg/Imu, sensor_msgs/msg/MagneticField, sensor_msgs/msg/JointState or
    /// nav_msgs/msg/Odometry (wheels), geometry_msgs/msg/PoseStamped, sensor_msgs/msg/NavSatFix
    /// (reference) and /tf_static (mounts). Topics are found by type when one topic has it;
    /// otherwise name them with --topic. Sensor data stay in the sensor's axes; the mounts go
    /// into robot.toml ([imu_mount], [magnetometer_mount]).
    RosImport {
        /// The bag: a rosbag2 directory or an .mcap file.
        bag: PathBuf,
        /// The log directory to write (must not exist, or be empty).
        #[arg(long)]
        out: PathBuf,
        /// Which topic to use for KIND (imu, mag, wheels, truth, tf), e.g.
        /// --topic wheels=/odom; TOPIC `none` leaves the kind out (repeatable).
        #[arg(long = "topic", value_name = "KIND=TOPIC")]
        topics: Vec<String>,
        /// A sensor mount, in the argument order of ROS's static_transform_publisher (angles in
        /// rad): PARENT CHILD X Y Z YAW PITCH ROLL, e.g. base_link imu_link 0 -0.3 0.52
        /// -1.5707963 0 1.5707963 (repeatable; wins over /tf_static).
        #[arg(long = "static-tf", num_args = 8, value_names = ["PARENT", "CHILD", "X", "Y", "Z", "YAW", "PITCH", "ROLL"], allow_negative_numbers = true)]
        static_tf: Vec<String>,
        /// Track (axle width) of the robot (m): for wheels made from an Odometry twist
        /// (default 0.5; it cancels out of the heading and enters only the error model), and
        /// required for JointState wheels.
        #[arg(long)]
        track_m: Option<f64>,
        /// The left and right wheel joints of a JointState topic (default: the joints whose
        /// names contain `left` and `right`, averaged per side).
        #[arg(long, value_name = "LEFT,RIGHT")]
        joint_names: Option<String>,
        /// Wheel radius (m): required for JointState wheels (joint angle × radius).
        #[arg(long)]
        wheel_radius_m: Option<f64>,
    },
    /// Write an estimate of `locfuse fuse` (CSV) as an MCAP bag in ROS 2 conventions:
    /// nav_msgs/msg/Odometry on /locfuse/odometry (pose covariance from the MSEs) and /tf
    /// (FRAME → CHILD), ENU/FLU, CDR-encoded with ros2msg schemas (Foxglove, ros2 bag).
    RosExport {
        /// The estimate CSV.
        estimate: PathBuf,
        /// The .mcap file to write.
        #[arg(long)]
        out: PathBuf,
        /// Copy every message of this bag beside the estimate, so one file shows both.
        #[arg(long)]
        with_input: Option<PathBuf>,
        /// The world frame of the poses.
        #[arg(long, default_value = "odom")]
        frame_id: String,
        /// The body frame (renamed CHILD_locfuse when the input bag's /tf already has it).
        #[arg(long, default_value = "base_link")]
        child_frame_id: String,
    },
    /// Fit each estimate rigidly onto a reference (as `eval --fit-2d`) and draw them on it: an
    /// SVG, north up, equal scale, the reference as dots; the RMS of each fit is printed and
    /// shown in the legend.
    PlotFit {
        /// The reference (e.g. DIR/ground_truth.csv from GNSS).
        #[arg(long)]
        truth: PathBuf,
        /// An estimate, NAME=FILE (repeatable), e.g. --estimate "fused=est.csv".
        #[arg(long = "estimate", value_name = "NAME=FILE", required = true)]
        estimates: Vec<String>,
        /// The title.
        #[arg(long, default_value = "Estimates fitted rigidly (2-D) onto the reference")]
        title: String,
        /// The legend entry of the reference.
        #[arg(long, default_value = "reference")]
        truth_name: String,
        /// The SVG file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Convert a pose CSV (ground_truth.csv or an estimate) to the TUM format for other tools.
    ToTum {
        /// The CSV file.
        input: PathBuf,
        /// The TUM file to write (`-`: standard output).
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
        /// Duration of each trajectory (s) (the paper: 100), at most 1e5.
        #[arg(long, default_value_t = 100.0)]
        duration: f64,
        /// Base seed: trajectory k uses seed + k.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Length of the record timed for Table 6 (s), at most 1e5 (it is held in memory); 0 skips it.
        #[arg(long, default_value_t = 10_000.0)]
        record: f64,
        /// Print one JSON object instead of the tables (docs/reproduction.md has the schema).
        #[arg(long)]
        json: bool,
        /// Also write SVG plots into this directory.
        #[arg(long)]
        plots: Option<PathBuf>,
        /// Override a simulation parameter, NAME=VALUE (repeatable); `simulate --print-params`
        /// lists the names, units and valid ranges (a value outside its range is an error).
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// Worker threads (default: all cores). The output does not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// The core's real number: f64 (locfuse-core) or f32 (locfuse-core-f32, what an FPU
        /// without doubles computes; the samples are rounded to f32 where they enter the core).
        #[arg(long, value_enum, default_value = "f64")]
        precision: PrecisionArg,
    },
    /// Time both methods over a simulated record held in memory (the simulation is not timed).
    Bench {
        /// Length of the record (s), from 1 to 1e5 (it is held in memory).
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
        /// The core's real number (as for `reproduce`).
        #[arg(long, value_enum, default_value = "f64")]
        precision: PrecisionArg,
        /// Print one JSON object: steps, mse_ns_per_step, ekf_ns_per_step, ratio, precision.
        #[arg(long)]
        json: bool,
        /// Instead: time `ros-import` on a synthetic bag of N messages (IMU 100 Hz, odometry
        /// 50 Hz, zstd-compressed and uncompressed chunks), written first into a temporary
        /// directory (not timed): decoding alone and the whole import with its files.
        #[arg(long, value_name = "N")]
        ros_import: Option<u64>,
        /// Instead: time `locfuse detect`'s AprilTag detector on N rendered 640×480 frames of a
        /// tag36h11 tag 52 px wide (pixel noise 2, blur 0.8 px; rendering not timed), single
        /// threaded: the median and the slowest frame. At most 1000 (rendered into memory first).
        #[arg(long, value_name = "N")]
        detect: Option<usize>,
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
enum PrecisionArg {
    /// Double precision (locfuse-core).
    F64,
    /// Single precision (locfuse-core-f32).
    F32,
}

impl From<PrecisionArg> for locfuse::run::Precision {
    fn from(p: PrecisionArg) -> Self {
        match p {
            PrecisionArg::F64 => Self::F64,
            PrecisionArg::F32 => Self::F32,
        }
    }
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
    if let Err(e) = locfuse::log::write::remove_partial_files_on_signals() {
        eprintln!("warning: cannot install the signal handlers that remove unfinished files: {e}");
    }
    let result = run();
    for n in locfuse::log::write::take_notices() {
        eprintln!("notice: {n}");
    }
    match result {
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

/// The longest simulation (s): 27.8 hours of robot time, the simulator's limit of ticks
/// (`locfuse_sim::MAX_TICKS`) at its default tick rate, short of a run that would not end (a
/// mistyped `1e8`). `simulate` writes about 40 kB a simulated second (docs/evaluation.md).
const MAX_SIM_S: f64 = locfuse_sim::MAX_TICKS / locfuse_sim::DEFAULT_TICK_HZ;
const SIM_WHY: &str = "27.8 hours of robot time; simulate writes about 40 kB a second, 4 GB at the limit";
/// The longest record held in memory (`bench`, Table 6's): about 19 kB a simulated second, 30 kB
/// with `--precision f32` (docs/reliability.md).
const MAX_RECORD_S: f64 = 1e5;
const RECORD_WHY: &str =
    "the record is held in memory, about 19 kB a second (30 kB in f32): 3 GB at the limit";
/// `bench --duration`'s shortest record (s): 200 IMU steps, so that a time per step is a figure.
const MIN_BENCH_S: f64 = 1.0;
/// `bench --detect`'s most frames: they are rendered into memory first, 307 kB each.
const MAX_DETECT_FRAMES: usize = 1000;

/// `value` of option `flag` as a duration: positive, at least `min` and at most `max` seconds
/// (`why` says why).
fn seconds(flag: &str, value: f64, (min, max): (f64, f64), why: &str) -> Result<()> {
    use locfuse_core::Short;
    if !(value.is_finite() && value > 0.0) {
        bail!("{flag} {}: must be a positive number of seconds", Short(value));
    }
    if value < min {
        bail!("{flag} {} s: at least {} s", Short(value), Short(min));
    }
    if value > max {
        bail!("{flag} {} s: at most {} s ({why})", Short(value), Short(max));
    }
    Ok(())
}

fn sim_config(
    scenario: ScenarioArg,
    duration: f64,
    landmarks: LandmarkArg,
    set: &[String],
) -> Result<locfuse_sim::SimConfig> {
    seconds("--duration", duration, (0.0, MAX_SIM_S), SIM_WHY)?;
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
    cfg.check().map_err(|e| anyhow::anyhow!("--set: {e}"))?;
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
    writeln!(out, "{:<28} {:>14} {:<7} {:<9} valid range (--set)", "parameter", "value", "unit", "source")?;
    for p in cfg.parameters() {
        writeln!(out, "{:<28} {:>14.6} {:<7} {:<9} {}", p.name, p.value, p.unit, p.source, p.range)?;
    }
    Ok(())
}

#[expect(clippy::too_many_lines, reason = "one arm per command, each handing its options on")]
fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    if let Command::Check { dir, json, suggest, robot } = &cli.command {
        return check(dir, *json, *suggest, robot.clone());
    }
    match cli.command {
        Command::Simulate { scenario, duration, seed, out, force, landmarks, camera, set, print_params } => {
            simulate(scenario, duration, seed, out, force, (landmarks, camera), set, print_params)
        }
        Command::Reproduce { trajectories, duration, seed, record, json, plots, set, threads, precision } => {
            reproduce(trajectories, duration, seed, record, json, plots, set, threads, precision.into())
        }
        Command::Bench { duration, method, repeat, seed, precision, json, ros_import, detect } => {
            match (ros_import, detect) {
                (Some(n), _) => bench_ros_import(n, repeat, json),
                (None, Some(n)) => bench_detect(n, seed, json),
                (None, None) => bench(duration, method, repeat, seed, precision.into(), json),
            }
        }
        Command::Fuse {
            dir,
            method,
            sensors,
            format,
            gap_limit,
            odometry_latency,
            robot,
            level_camera,
            live,
            skip_bad,
            latency,
            emit_live,
            ..
        } if live || emit_live => live_cmd(
            dir.as_deref(),
            method,
            sensors.as_deref(),
            format,
            (gap_limit, odometry_latency),
            robot,
            level_camera,
            (emit_live, skip_bad, latency),
        ),
        Command::Fuse {
            dir: Some(dir),
            method,
            sensors,
            out,
            format,
            gap_limit,
            odometry_latency,
            robot,
            no_check,
            level_camera,
            ..
        } => fuse(
            &dir,
            method,
            sensors.as_deref(),
            out.as_deref().filter(|p| p.as_os_str() != "-"),
            format,
            (gap_limit, odometry_latency),
            robot,
            (no_check, level_camera),
        ),
        Command::Fuse { dir: None, .. } => bail!("fuse: the log directory DIR is required (unless --live)"),
        Command::Detect { dir, out } => detect(&dir, out.as_deref()),

        Command::Eval { truth, estimate, json, fit_2d } => {
            if fit_2d {
                eval_fit_2d(&truth, &estimate, json)
            } else {
                eval(&truth, &estimate, json)
            }
        }
        Command::RosImport { bag, out, topics, static_tf, track_m, joint_names, wheel_radius_m } => {
            ros_import(&bag, &out, &topics, &static_tf, track_m, joint_names.as_deref(), wheel_radius_m)
        }
        Command::RosExport { estimate, out, with_input, frame_id, child_frame_id } => {
            let frame = frame_id.clone();
            let opts = locfuse::ros::export::Options { with_input, frame_id, child_frame_id };
            let r = locfuse::ros::export::export(&estimate, &out, &opts)?;
            eprintln!(
                "wrote {}: {} poses as nav_msgs/msg/Odometry on {} and /tf ({} → {}){}",
                out.display(),
                r.poses,
                locfuse::ros::export::ODOMETRY_TOPIC,
                frame,
                r.child_frame_id,
                if r.copied > 0 {
                    format!(", and {} messages of the input bag", r.copied)
                } else {
                    String::new()
                }
            );
            Ok(())
        }
        Command::ToTum { input, out } => to_tum(&input, &out),
        Command::PlotFit { truth, estimates, title, truth_name, out } => {
            plot_fit(&truth, &estimates, &title, &truth_name, &out)
        }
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
    (landmarks, camera): (LandmarkArg, bool),
    set: Vec<String>,
    show: bool,
) -> Result<()> {
    let mut cfg = sim_config(scenario, duration, landmarks, &set)?;
    if camera {
        cfg.landmark_mode = locfuse_sim::LandmarkMode::Camera;
    }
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
    if !w.removed.is_empty() {
        eprintln!("removed the earlier log's {} (not written by this run)", w.removed.join(", "));
    }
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
    precision: locfuse::run::Precision,
) -> Result<()> {
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("--threads")?;
    }
    if trajectories == 0 {
        bail!("--trajectories must be at least 1");
    }
    seconds("--duration", duration, (0.0, MAX_SIM_S), SIM_WHY)?;
    if record != 0.0 {
        seconds("--record", record, (0.0, MAX_RECORD_S), RECORD_WHY)?;
    }
    let overrides = parse_sets(&set)?;
    let opts = locfuse::reproduce::Options {
        trajectories,
        duration_s: duration,
        seed,
        record_s: record,
        overrides,
        precision,
    };
    let bar = progress_bar(0, "trajectories");
    let report = locfuse::reproduce::reproduce(&opts, &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .map_err(|e| anyhow::anyhow!(e))?;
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

fn bench_detect(n: usize, seed: u64, json: bool) -> Result<()> {
    if !(1..=MAX_DETECT_FRAMES).contains(&n) {
        bail!(
            "--detect {n}: from 1 to {MAX_DETECT_FRAMES} frames (they are rendered into memory first, 307 kB each)"
        );
    }
    eprintln!("rendering {n} frames (not timed)…");
    let frames = locfuse::camera::bench_frames(n, seed);
    if frames.is_empty() {
        bail!("--detect: the benchmark's tag could not be rendered");
    }
    let mut detector = locfuse::camera::Detector::new().map_err(|e| anyhow::anyhow!(e))?;
    let (mut ms, mut found) = (Vec::with_capacity(n), 0usize);
    for f in &frames {
        let t0 = std::time::Instant::now();
        let d = detector.detect(f).map_err(|e| anyhow::anyhow!(e))?;
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
        found += usize::from(!d.is_empty());
    }
    ms.sort_by(f64::total_cmp);
    let (median, max) = (ms[ms.len() / 2], ms[ms.len() - 1]);
    if json {
        println!("{{\"frames\":{n},\"with_a_tag\":{found},\"median_ms\":{median},\"max_ms\":{max}}}");
    } else {
        println!(
            "detect: {n} frames of 640×480, a tag found in {found}; {median:.2} ms per frame (median), {max:.2} ms the slowest"
        );
    }
    Ok(())
}

fn bench_ros_import(n: u64, repeat: usize, json: bool) -> Result<()> {
    if n == 0 || repeat == 0 {
        bail!("--ros-import and --repeat must be at least 1");
    }
    let dir = tempfile::tempdir().context("a temporary directory")?;
    let mut results = Vec::new();
    for (name, c) in [("zstd", Some(mcap::Compression::Zstd)), ("uncompressed", None)] {
        let bag = dir.path().join(format!("{name}.mcap"));
        eprintln!("writing a synthetic bag of {n} messages ({name} chunks; not timed)…");
        locfuse::ros::synthetic_bag(&bag, n, c)?;
        let median = |f: &mut dyn FnMut() -> Result<()>| -> Result<f64> {
            let mut t = Vec::new();
            for _ in 0..repeat {
                let s = std::time::Instant::now();
                f()?;
                t.push(s.elapsed().as_secs_f64());
            }
            t.sort_by(f64::total_cmp);
            Ok(t[t.len() / 2])
        };
        let files = locfuse::ros::bag_files(&bag)?;
        let read = median(&mut || {
            let mut k = 0u64;
            locfuse::ros::for_each_message(&files, |_, _, m| {
                k += m.data.len() as u64;
                Ok(())
            })?;
            std::hint::black_box(k);
            Ok(())
        })?;
        let decode = median(&mut || {
            locfuse::ros::import::decode_only(&bag)?;
            Ok(())
        })?;
        let mut k = 0;
        let import = median(&mut || {
            k += 1;
            let out = dir.path().join(format!("log-{name}-{k}"));
            locfuse::ros::import::import(&bag, &out, &locfuse::ros::import::Options::default())?;
            std::fs::remove_dir_all(&out)?;
            Ok(())
        })?;
        results.push((name, n as f64 / read, n as f64 / decode, n as f64 / import));
    }
    let mut out = std::io::stdout().lock();
    if json {
        let v: Vec<_> = results
            .iter()
            .map(|(n, r, d, i)| serde_json::json!({"chunks": n, "read_messages_per_s": r, "decode_messages_per_s": d, "import_messages_per_s": i}))
            .collect();
        writeln!(out, "{}", serde_json::json!({"messages": n, "repeat": repeat, "results": v}))?;
    } else {
        writeln!(out, "ros-import of a synthetic bag of {n} messages; median of {repeat} passes")?;
        for (name, r, d, i) in results {
            writeln!(
                out,
                "{name:>12} chunks: MCAP only {:6.2}, + CDR decoding {:6.2}, whole import (CSV files) {:6.2} M messages/s",
                r * 1e-6,
                d * 1e-6,
                i * 1e-6
            )?;
        }
    }
    Ok(())
}

fn bench(
    duration: f64,
    method: BenchMethod,
    repeat: usize,
    seed: u64,
    precision: locfuse::run::Precision,
    json: bool,
) -> Result<()> {
    seconds("--duration", duration, (MIN_BENCH_S, MAX_RECORD_S), RECORD_WHY)?;
    let cfg = locfuse_sim::SimConfig::new(locfuse_sim::Scenario::Flat, duration);
    eprintln!("simulating a {duration} s record (not timed)…");
    let rec = locfuse::reproduce::record(&cfg, seed, duration);
    let steps = rec.steps as f64;
    let ns = |m| locfuse::reproduce::time_method(precision, &rec, m, repeat) * 1e9 / steps;
    let mse = (method != BenchMethod::Ekf)
        .then(|| ns(locfuse::setup::Method::Mse(locfuse_core::mse_fusion::Variant::Consistent)));
    let ekf = (method != BenchMethod::Mse).then(|| ns(locfuse::setup::Method::Ekf));
    let ratio = mse.zip(ekf).map(|(m, e)| e / m);
    let mut out = std::io::stdout().lock();
    if json {
        let v = serde_json::json!({"steps": rec.steps, "mse_ns_per_step": mse, "ekf_ns_per_step": ekf, "ratio": ratio, "repeat": repeat, "record_s": duration, "precision": precision.name()});
        writeln!(out, "{v}")?;
    } else {
        writeln!(
            out,
            "record: {duration} s, {} steps (IMU samples), every sensor on; median of {repeat} passes; core {}",
            rec.steps,
            precision.name()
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
    (gap_limit, latency): (f64, f64),
    robot: Option<PathBuf>,
    (no_check, level_camera): (bool, bool),
) -> Result<()> {
    if dir.join("camera").is_dir() && !dir.join("markers.csv").exists() {
        eprintln!("{}: camera/ and no markers.csv: detecting the marks first", dir.display());
        detect(dir, None)?;
    }
    let opts = fuse_options(method, sensors, format, (gap_limit, latency), robot, level_camera)?;
    if !no_check {
        // The quick checks: the first 60 s of every file (docs/check.md).
        let opts =
            locfuse::check::Options { robot: opts.robot.clone(), max_seconds: Some(60.0), quick: true };
        let report = locfuse::check::check(dir, &opts)?;
        for f in report.findings.iter().filter(|f| f.severity >= locfuse::check::Severity::Warning) {
            eprintln!("warning: check [{}] {}: {} (fix: {})", f.check, f.file, f.message, f.suggestion);
        }
    }
    let bar = progress_bar(0, "bytes");
    let summary = locfuse::fuse::fuse(dir, &opts, out, &mut |read, total| {
        bar.set_length(total);
        bar.set_position(read);
    })?;
    bar.finish_and_clear();
    report_summary(&summary, &dir.display().to_string(), opts.method.name(), out);
    Ok(())
}

/// The summary of a fusion run on standard error: warnings, per-sensor counts, the run.
fn report_summary(summary: &locfuse::fuse::Summary, input: &str, method: &str, out: Option<&Path>) {
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    let per_sensor: Vec<String> = locfuse_core::SensorKind::ALL
        .iter()
        .zip(summary.counts)
        .filter(|(k, c)| summary.sensors.contains(**k) && (c.used + c.gated + c.rejected + c.nis_count) > 0)
        .map(|(k, c)| {
            // The NIS (normalised innovation squared): about its dof when the MSEs are honest.
            let nis = c.mean_nis().map(|m| format!("mean NIS {m:.2} ({} dof)", c.nis_dof));
            // The accelerometer's samples are counted with the gyro's (one IMU sample): its own
            // counts are those the estimator gated (its "0 used" read as none used).
            let with_gyro = *k == locfuse_core::SensorKind::Accel
                && summary.sensors.contains(locfuse_core::SensorKind::Gyro)
                && c.used == 0
                && c.rejected == 0;
            match nis {
                Some(nis) if c.used + c.gated + c.rejected == 0 => format!("{k} {nis}"),
                _ if with_gyro => {
                    let nis = nis.map_or_else(String::new, |n| format!(", {n}"));
                    format!("{k} {} gated (of the IMU samples counted with the gyro's){nis}", c.gated)
                }
                Some(nis) => {
                    format!("{k} {} used, {} gated, {} rejected, {nis}", c.used, c.gated, c.rejected)
                }
                None => format!("{k} {} used, {} gated, {} rejected", c.used, c.gated, c.rejected),
            }
        })
        .collect();
    if !per_sensor.is_empty() {
        eprintln!("samples: {}", per_sensor.join("; "));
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
        input,
        method,
        names.join(","),
        summary.rows,
        out.map(|p| format!(" into {}", p.display())).unwrap_or_default(),
        if rejected.is_empty() { String::new() } else { format!("; reported: {}", rejected.join(", ")) }
    );
}

/// The options of `fuse`, checked.
fn fuse_options(
    method: MethodArg,
    sensors: Option<&str>,
    format: FormatArg,
    (gap_limit, latency): (f64, f64),
    robot: Option<PathBuf>,
    level_camera: bool,
) -> Result<locfuse::fuse::Options> {
    use locfuse::fuse::{Format, Options, parse_sensors};
    if !(gap_limit.is_finite() && gap_limit > 0.0) {
        bail!("--gap-limit must be a positive number of seconds");
    }
    if !(latency.is_finite() && latency >= 0.0) {
        bail!("--odometry-latency must be a number of seconds ≥ 0");
    }
    let sensors = sensors.map(parse_sensors).transpose().map_err(|e| anyhow::anyhow!("--sensors: {e}"))?;
    let method = match method {
        MethodArg::Mse => locfuse::setup::Method::Mse(locfuse_core::mse_fusion::Variant::Consistent),
        MethodArg::MsePaper => locfuse::setup::Method::Mse(locfuse_core::mse_fusion::Variant::Paper),
        MethodArg::Ekf => locfuse::setup::Method::Ekf,
    };
    let format = if format == FormatArg::Csv { Format::Csv } else { Format::Tum };
    Ok(Options {
        method,
        sensors,
        format,
        gap_limit_s: gap_limit,
        odometry_latency_s: latency,
        robot,
        level_camera,
    })
}

/// `fuse --live` (standard input to standard output) and `fuse DIR --emit-live`.
#[expect(clippy::too_many_arguments, reason = "the command's options")]
fn live_cmd(
    dir: Option<&Path>,
    method: MethodArg,
    sensors: Option<&str>,
    format: FormatArg,
    limits: (f64, f64),
    robot: Option<PathBuf>,
    level_camera: bool,
    (emit, skip_bad, latency): (bool, bool, bool),
) -> Result<()> {
    let opts = fuse_options(method, sensors, format, limits, robot.clone(), level_camera)?;
    let stdout = std::io::stdout();
    if emit {
        let dir = dir.context("--emit-live needs the log directory DIR")?;
        let n = locfuse::live::emit(
            dir,
            robot.as_deref(),
            opts.sensors.unwrap_or(locfuse_core::SensorSet::ALL),
            &mut stdout.lock(),
        )?;
        eprintln!("{}: {n} live lines written", dir.display());
        return Ok(());
    }
    let robot_path = match (robot, dir) {
        (Some(r), _) => r,
        (None, Some(d)) => d.join("robot.toml"),
        (None, None) => bail!("--live needs the robot description: --robot FILE or a log directory DIR"),
    };
    let stdin = std::io::stdin();
    let s = locfuse::live::live(
        &robot_path,
        &opts,
        skip_bad,
        latency,
        &mut stdin.lock(),
        &mut stdout.lock(),
        &mut |e| {
            eprintln!("skipped: {e}");
        },
    )
    .map_err(|e| e.naming_output(None))?;
    report_summary(&s.summary, locfuse::live::STDIN, opts.method.name(), None);
    if latency {
        match locfuse::live::percentiles(&s.latency_ns) {
            Some((p50, p99, max)) => eprintln!(
                "latency from a line read to its rows flushed, over {} lines that completed rows: median {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                s.latency_ns.len(),
                p50 as f64 * 1e-3,
                p99 as f64 * 1e-3,
                max as f64 * 1e-3
            ),
            None => eprintln!("latency: no line completed a row"),
        }
    }
    Ok(())
}

fn detect(dir: &Path, out: Option<&Path>) -> Result<()> {
    const SHOWN: usize = 20;
    let robot_path = dir.join("robot.toml");
    let (known, size) = if robot_path.exists() {
        let robot = locfuse::log::RobotConfig::load(&robot_path)?;
        let size = robot.camera.as_ref().and_then(|c| c.width_px.zip(c.height_px));
        (Some(robot.marks.iter().map(|m| m.id).collect::<std::collections::BTreeSet<u32>>()), size)
    } else {
        (None, None)
    };
    let default_out = dir.join("markers.csv");
    let out = out.unwrap_or(&default_out);
    let s = locfuse::camera::detect_dir(dir, out, known.as_ref(), size)?;
    for w in s.warnings.iter().take(SHOWN) {
        eprintln!("warning: {w}");
    }
    if s.warnings.len() > SHOWN {
        eprintln!("warning: … and {} more", s.warnings.len() - SHOWN);
    }
    eprintln!(
        "detected {} marks in {} frames into {} ({} frames skipped, {} detections dropped; {:.1} ms per frame)",
        s.detections,
        s.frames,
        out.display(),
        s.skipped_frames,
        s.dropped,
        1e3 * s.detect_secs / s.frames.max(1) as f64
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
    writeln!(
        out,
        "samples compared: {} of {} truth samples ({:.1} % of the truth's time span){}",
        m.samples,
        m.truth_samples,
        100.0 * m.overlap_fraction,
        if m.samples_in_gaps > 0 {
            format!(
                "; {} in gaps of the estimate (longer than {} s and {} of its usual intervals) not compared",
                m.samples_in_gaps,
                locfuse::eval::MAX_GAP_S,
                locfuse::eval::GAP_INTERVALS
            )
        } else {
            String::new()
        }
    )?;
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

fn eval_fit_2d(truth: &Path, estimate: &Path, json: bool) -> Result<()> {
    let f = locfuse::eval::evaluate_fit_2d(truth, estimate)?;
    let mut out = std::io::stdout().lock();
    if json {
        serde_json::to_writer(&mut out, &f)?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(out, "samples compared: {}", f.samples)?;
    writeln!(out, "rigid 2-D fit: RMS {:.3} m   max {:.3} m", f.rms_m, f.max_m)?;
    writeln!(
        out,
        "  (rotation {:.2}°, translation north {:.3} m, east {:.3} m)",
        f.rotation_rad.to_degrees(),
        f.translation_m[0],
        f.translation_m[1]
    )?;
    Ok(())
}

fn plot_fit(truth: &Path, estimates: &[String], title: &str, truth_name: &str, out: &Path) -> Result<()> {
    locfuse::log::write::check_output(out)?;
    let files = estimates.iter().map(|e| Path::new(e.split_once('=').map_or(e.as_str(), |(_, f)| f)));
    let inputs: Vec<&Path> = [truth].into_iter().chain(files).collect();
    locfuse::log::write::check_not_an_input(out, &inputs)?;
    let reference = locfuse::eval::track_2d(truth)?;
    let mut tracks = Vec::new();
    let mut stdout = std::io::stdout().lock();
    for e in estimates {
        let (name, file) =
            e.split_once('=').with_context(|| format!("--estimate {e}: expected NAME=FILE"))?;
        let f = locfuse::eval::evaluate_fit_2d(truth, Path::new(file))?;
        let fitted: Vec<[f64; 2]> =
            locfuse::eval::track_2d(Path::new(file))?.into_iter().map(|p| f.apply(p)).collect();
        writeln!(stdout, "{name}: rigid 2-D fit RMS {:.3} m over {} samples ({file})", f.rms_m, f.samples)?;
        tracks.push((format!("{name} ({:.2} m RMS)", f.rms_m), fitted));
    }
    locfuse::plots::tracks_svg(out, title, (truth_name, &reference), &tracks)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

fn ros_import(
    bag: &Path,
    out: &Path,
    topics: &[String],
    static_tf: &[String],
    track_m: Option<f64>,
    joint_names: Option<&str>,
    wheel_radius_m: Option<f64>,
) -> Result<()> {
    use locfuse::ros::import::{Options, StaticTf};
    let topics = topics
        .iter()
        .map(|t| {
            t.split_once('=')
                .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
                .with_context(|| format!("--topic {t}: expected KIND=TOPIC"))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut static_tfs = Vec::new();
    for a in static_tf.chunks(8) {
        let num = |i: usize| -> Result<f64> {
            let v: f64 = a[i].parse().with_context(|| format!("--static-tf: `{}` is not a number", a[i]))?;
            if !v.is_finite() {
                bail!("--static-tf: `{}` is not finite", a[i]);
            }
            Ok(v)
        };
        static_tfs.push(StaticTf {
            parent: a[0].clone(),
            child: a[1].clone(),
            translation_m: [num(2)?, num(3)?, num(4)?],
            yaw_rad: num(5)?,
            pitch_rad: num(6)?,
            roll_rad: num(7)?,
        });
    }
    let joint_names = joint_names
        .map(|j| {
            j.split_once(',')
                .map(|(l, r)| (l.trim().to_owned(), r.trim().to_owned()))
                .with_context(|| format!("--joint-names {j}: expected LEFT,RIGHT"))
        })
        .transpose()?;
    let opts = Options { topics, static_tfs, track_m, joint_names, wheel_radius_m };
    let r = locfuse::ros::import::import(bag, out, &opts)?;
    for l in &r.lines {
        eprintln!("{l}");
    }
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    eprintln!("imported {} messages of {} into {}", r.messages, bag.display(), out.display());
    let c = r.checks;
    if c.samples_at_rest > 0 || c.intervals > 0 {
        let [x, y, z] = c.specific_force_body_m_per_s2;
        eprintln!(
            "check: mean specific force in the body (FRD, after [imu_mount]) {}: ({x:.2}, {y:.2}, {z:.2}) m/s² (level: (0, 0, -9.81))",
            if c.samples_at_rest > 0 {
                format!("over {} samples at rest", c.samples_at_rest)
            } else {
                "over the whole log (never at rest)".to_owned()
            }
        );
    }
    if let Some(r) = c.yaw_rate_correlation {
        eprintln!(
            "check: gyro yaw rate against the wheels' turn rate over {} odometry intervals: correlation {r:.3} (same sign: > 0)",
            c.intervals
        );
    }
    Ok(())
}

fn to_tum(input: &Path, out: &Path) -> Result<()> {
    let to_stdout = out.as_os_str() == "-";
    if !to_stdout {
        locfuse::log::write::check_output(out)?;
        locfuse::log::write::check_not_an_input(out, &[input])?;
    }
    let mut r = locfuse::eval::PoseReader::open(input)?;
    // TUM has a position and an attitude in every row: one that is not in the input would be
    // made up (0 and the identity), and read as real by every tool and by `eval`.
    let missing = |what: &str, line: u64| -> anyhow::Error {
        locfuse::log::LogError::Row {
            path: input.to_path_buf(),
            line,
            reason: format!("has no {what}, which every row of the TUM format holds: not converted"),
        }
        .into()
    };
    if !r.has_attitude() {
        return Err(missing("attitude (a position-only reference, t,x,y,z)", 1));
    }
    let mut f = if to_stdout { None } else { Some(locfuse::log::write::AtomicFile::create(out, "")?) };
    let mut stdout = std::io::stdout().lock();
    let mut line = String::new();
    let mut n = 0u64;
    while let Some(s) = r.next_sample()? {
        let q = locfuse_core::pose::quaternion_from_euler(s.attitude);
        let Some(p) = s.position else {
            return Err(missing(
                "position (an attitude-only estimate or truth)",
                if r.has_position() { r.line() } else { 1 },
            ));
        };
        let row = [p.x, p.y, p.z, q.i, q.j, q.k, q.w];
        if let Some(f) = f.as_mut() {
            f.write_row_sep(s.t_nanos, &row, ' ')?;
        } else {
            locfuse::log::write::format_row(&mut line, s.t_nanos, &row, ' ');
            writeln!(stdout, "{line}")?;
        }
        n += 1;
    }
    if let Some(f) = f {
        f.finish()?;
        eprintln!("wrote {n} poses to {}", out.display());
    }
    Ok(())
}
