//! The `locfuse` command line: simulate, fuse, evaluate, reproduce the paper, benchmark.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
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
#[command(name = "locfuse", version, about, long_about)]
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
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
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
    for s in set {
        let (name, value) = s.split_once('=').with_context(|| format!("--set {s}: expected NAME=VALUE"))?;
        let v: f64 = value.trim().parse().with_context(|| format!("--set {s}: `{value}` is not a number"))?;
        cfg.set(name.trim(), v).map_err(|e| anyhow::anyhow!("--set {s}: {e}"))?;
    }
    Ok(cfg)
}

fn print_params(cfg: &locfuse_sim::SimConfig) -> Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{:<28} {:>14} {:<7} source", "parameter", "value", "unit")?;
    for p in cfg.parameters() {
        writeln!(out, "{:<28} {:>14.6} {:<7} {}", p.name, p.value, p.unit, p.source)?;
    }
    Ok(())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Simulate { scenario, duration, seed, out, force, landmarks, set, print_params: show } => {
            let cfg = sim_config(scenario, duration, landmarks, &set)?;
            if show {
                print_params(&cfg)?;
            }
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
        }
    }
    Ok(())
}
