//! `locfuse reproduce`: the paper's Tables 4, 5 and 6 on simulated data, and `locfuse bench`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use locfuse_core::mse_fusion::Variant;
use locfuse_core::{Measurement, SensorSet, Stream};
use locfuse_sim::{Scenario, SimConfig, Simulator};
use rayon::prelude::*;
use serde::Serialize;

use crate::run::{Consistency, ErrorSums, Precision, measurement, run_sim_in};
use crate::setup::{Method, estimator, stream_params};
use crate::simulate::robot_config;
use crate::single::Stream32;

/// The methods of the tables: the EKF, the paper's method as printed, and our consistent reading.
pub const METHODS: [Method; 3] = [Method::Ekf, Method::Mse(Variant::Paper), Method::Mse(Variant::Consistent)];

/// Row names of Tables 4–5, cumulative sensor sets 1..=5.
pub const SENSOR_ROWS: [&str; 5] = ["odometer", "+gyro", "+accel", "+mag", "+landmarks"];

/// The paper's Tables 4 and 5 (10⁻³ m, 10⁻³ rad): `[slope][row] = (EKF, paper's method)` each
/// as `[xyz, roll, pitch, yaw]`.
pub const PAPER: [[([f64; 4], [f64; 4]); 5]; 2] = [
    [
        ([14.8, 0.0, 0.0, 68.5], [14.8, 0.0, 0.0, 68.5]),
        ([10.0, 13.6, 13.3, 50.6], [9.2, 3.8, 3.7, 47.7]),
        ([9.1, 1.9, 1.8, 40.6], [9.2, 2.3, 2.4, 47.7]),
        ([2.8, 1.9, 1.8, 15.8], [8.2, 2.3, 2.4, 41.7]),
        ([2.3, 1.9, 1.8, 15.8], [4.4, 2.3, 2.4, 41.3]),
    ],
    [
        ([82.9, 375.7, 368.6, 90.2], [82.9, 375.7, 368.6, 90.2]),
        ([81.6, 373.0, 366.6, 76.4], [81.9, 347.8, 367.8, 74.0]),
        ([7.3, 2.6, 4.3, 43.6], [9.5, 3.4, 4.3, 48.5]),
        ([2.6, 2.6, 4.3, 14.6], [8.3, 3.4, 4.3, 41.9]),
        ([2.5, 2.6, 4.3, 14.5], [4.3, 3.4, 4.3, 41.5]),
    ],
];

/// The paper's Table 6: processing a 10 000 s record (s): EKF, its method.
pub const PAPER_TIMING_S: (f64, f64) = (17.33, 4.01);

/// Options of a reproduction.
#[derive(Clone, Debug)]
pub struct Options {
    /// Random trajectories per table cell.
    pub trajectories: u64,
    /// Duration of each (s).
    pub duration_s: f64,
    /// Base seed; trajectory k of every cell uses seed `seed + k` (the same trajectories for
    /// every sensor set and method).
    pub seed: u64,
    /// Length of the record of Table 6 (s); 0 skips the timing.
    pub record_s: f64,
    /// Simulation parameters set on top of the defaults (`SimConfig::set`).
    pub overrides: Vec<(String, f64)>,
    /// The core's precision (docs/precision.md).
    pub precision: Precision,
}

/// One row of a table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// `odometer`, `+gyro`, `+accel`, `+mag` or `+landmarks`.
    pub sensors: &'static str,
    /// `ekf`, `mse-paper` (the paper's method as printed) or `mse` (the consistent reading).
    pub method: &'static str,
    /// Mean over the trajectories of the RMSE of position (10⁻³ m).
    pub rmse_xyz_mm: f64,
    /// … of roll (10⁻³ rad).
    pub rmse_roll_mrad: f64,
    /// … of pitch (10⁻³ rad).
    pub rmse_pitch_mrad: f64,
    /// … of yaw (10⁻³ rad).
    pub rmse_yaw_mrad: f64,
    /// The paper's values for this row (EKF for `ekf`, its method for `mse-paper` and `mse`):
    /// `[xyz, roll, pitch, yaw]`.
    pub paper: [f64; 4],
    /// Measurements the stream refused over the row's trajectories for a reason other than an
    /// estimator's verdict on the sample: steps whose estimate would have been non-finite (the
    /// estimate then stays the last finite one). 0 in a sound run.
    pub refused_steps: u64,
    /// When the first of them came, in the trajectory's time (s).
    pub first_refused_s: Option<f64>,
}

/// One table (a slope).
#[derive(Clone, Debug, Serialize)]
pub struct Table {
    /// Slope of the plane (degrees).
    pub slope_deg: f64,
    /// Rows, by sensor set then method.
    pub rows: Vec<Row>,
}

/// Table 6.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// Length of the record (s).
    pub record_s: f64,
    /// Steps (IMU samples) in it.
    pub steps: u64,
    /// Wall time of the fusion method (the `mse` reading) over the record (s).
    pub mse_s: f64,
    /// Wall time of the paper's reading (`mse-paper`) (s).
    pub mse_paper_s: f64,
    /// Wall time of the EKF (s).
    pub ekf_s: f64,
    /// `ekf_s / mse_s`.
    pub ratio: f64,
    /// The paper's Table 6: EKF and its method (s).
    pub paper_ekf_s: f64,
    /// The paper's method (s).
    pub paper_mse_s: f64,
}

/// One parameter as reported.
#[derive(Clone, Debug, Serialize)]
pub struct ParamOut {
    /// Name.
    pub name: String,
    /// Value.
    pub value: f64,
    /// Unit.
    pub unit: &'static str,
    /// `paper`, `datasheet`, `chosen`, `fitted` (chosen to bring the odometer-only row of
    /// Table 4 near the paper's; everything else is then a prediction), or `derived` (what the
    /// estimators are told, computed from the others).
    pub source: &'static str,
}

/// The whole reproduction.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// The core's real number: `f64` (`locfuse-core`) or `f32` (`locfuse-core-f32`).
    pub precision: &'static str,
    /// Every simulation value used (of the 0° and 30° configurations; they differ only in the
    /// slope), and the run's own settings.
    pub parameters: Vec<ParamOut>,
    /// Tables 4 (0°) and 5 (30°).
    pub tables: Vec<Table>,
    /// Table 6, if timed.
    pub timing: Option<Timing>,
    /// How honest each method's reported uncertainty is on Table 4's runs with every sensor.
    pub consistency: Vec<ConsistencyOut>,
}

/// The consistency of one method (the `consistency` entries of the JSON).
#[derive(Clone, Debug, Serialize)]
pub struct ConsistencyOut {
    /// The method.
    pub method: &'static str,
    /// Steps compared (after each run's first second).
    pub steps: u64,
    /// Shares of the steps whose true error lies within 3 reported σ, in x, y and yaw.
    pub within_3_sigma_x_y_yaw: [f64; 3],
    /// Mean NEES of (x, y, ψ) with the reported variances (3 when consistent).
    pub nees_x_y_yaw: f64,
}

/// The parameters fitted to the odometer-only row of Table 4.
pub const FITTED: [&str; 1] = ["slip_correlation"];

/// The simulation configuration of a table.
///
/// # Errors
/// An override that `SimConfig::set` or `SimConfig::check` refuses.
pub fn config(scenario: Scenario, opts: &Options) -> Result<SimConfig, String> {
    let mut cfg = SimConfig::new(scenario, opts.duration_s);
    for (k, v) in &opts.overrides {
        cfg.set(k, *v).map_err(|e| format!("--set {k}: {e}"))?;
    }
    cfg.check().map_err(|e| format!("--set: {e}"))?;
    Ok(cfg)
}

/// The consistency of each method, merged over the runs (in job order).
fn consistency_out(results: &[(Vec<ErrorSums>, Vec<Consistency>)]) -> Vec<ConsistencyOut> {
    let mut merged = vec![Consistency::default(); METHODS.len()];
    for (_, cons) in results {
        for (a, b) in merged.iter_mut().zip(cons) {
            a.merge(b);
        }
    }
    METHODS
        .iter()
        .zip(&merged)
        .map(|(m, c)| ConsistencyOut {
            method: m.name(),
            steps: c.n,
            within_3_sigma_x_y_yaw: c.coverage(),
            nees_x_y_yaw: c.nees(),
        })
        .collect()
}

/// Run the reproduction; `progress(done, total)` after each trajectory.
///
/// # Errors
/// An override that the simulator refuses.
pub fn reproduce(opts: &Options, progress: &(dyn Fn(u64, u64) + Sync)) -> Result<Report, String> {
    let scenarios = [Scenario::Flat, Scenario::Slope30];
    let cfgs = [config(scenarios[0], opts)?, config(scenarios[1], opts)?];
    let jobs: Vec<(usize, usize, u64)> = (0..2)
        .flat_map(|s| (0..5).flat_map(move |r| (0..opts.trajectories).map(move |k| (s, r, k))))
        .collect();
    let total = jobs.len() as u64;
    let done = AtomicU64::new(0);
    // Each job is deterministic in its own seed; results are collected in job order and summed
    // in that order, so the thread count cannot change a bit of the output.
    let results: Vec<(Vec<ErrorSums>, Vec<Consistency>)> = jobs
        .par_iter()
        .map(|&(s, r, k)| {
            let mut cons = vec![Consistency::default(); METHODS.len()];
            let with_all = s == 0 && r == 4;
            let sums = run_sim_in(
                opts.precision,
                &cfgs[s],
                opts.seed.wrapping_add(k),
                SensorSet::cumulative(r + 1),
                &METHODS,
                |i, o, tr| {
                    if with_all {
                        cons[i].add(o, tr);
                    }
                },
            );
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            (sums, cons)
        })
        .collect();
    let consistency = consistency_out(&results);
    let mut tables = Vec::new();
    for (s, cfg) in cfgs.iter().enumerate() {
        let slope_deg = if s == 0 { 0.0 } else { (cfg.plane_slope_rad.to_degrees() * 1e6).round() / 1e6 };
        let mut rows = Vec::new();
        for (r, name) in SENSOR_ROWS.iter().enumerate() {
            for (m, method) in METHODS.iter().enumerate() {
                let mut acc = [0.0; 4];
                let (mut refused_steps, mut first_refused_s) = (0, None::<f64>);
                for (job, (res, _)) in jobs.iter().zip(&results) {
                    if job.0 == s && job.1 == r {
                        refused_steps += res[m].refused;
                        if let Some(t) = res[m].first_refused_nanos {
                            let t = t as f64 * 1e-9;
                            first_refused_s = Some(first_refused_s.map_or(t, |f| f.min(t)));
                        }
                        let e = res[m].rmse();
                        for (a, v) in acc.iter_mut().zip([e.xyz_m, e.roll_rad, e.pitch_rad, e.yaw_rad]) {
                            *a += v;
                        }
                    }
                }
                let n = opts.trajectories.max(1) as f64;
                let paper = if *method == Method::Ekf { PAPER[s][r].0 } else { PAPER[s][r].1 };
                rows.push(Row {
                    sensors: name,
                    method: method.name(),
                    rmse_xyz_mm: 1e3 * acc[0] / n,
                    rmse_roll_mrad: 1e3 * acc[1] / n,
                    rmse_pitch_mrad: 1e3 * acc[2] / n,
                    rmse_yaw_mrad: 1e3 * acc[3] / n,
                    paper,
                    refused_steps,
                    first_refused_s,
                });
            }
        }
        tables.push(Table { slope_deg, rows });
    }
    let mut parameters: Vec<ParamOut> = cfgs[1]
        .parameters()
        .into_iter()
        .map(|p| ParamOut {
            source: if FITTED.contains(&p.name.as_str()) { "fitted" } else { p.source },
            name: p.name,
            value: p.value,
            unit: p.unit,
        })
        .collect();
    for (name, value, unit) in [
        ("trajectories", opts.trajectories as f64, "-"),
        ("seed", opts.seed as f64, "-"),
        ("speed_window", locfuse_core::estimator::StreamParams::default().speed_window as f64, "samples"),
    ] {
        parameters.push(ParamOut { name: name.into(), value, unit, source: "chosen" });
    }
    // What the estimators are told (robot.toml of the simulation): the noise figures of the
    // sensor models, derived from the values above.
    let robot = robot_config(&Simulator::new(&cfgs[1], opts.seed));
    let mse = crate::setup::mse_params(&robot, Variant::Consistent);
    for (name, value, unit) in [
        ("estimator_relative_error", mse.robot.odometry.rel_error, "-"),
        ("estimator_gyro_rms", mse.robot.gyro.rms_rad_per_s, "rad/s"),
        ("estimator_accel_rms", mse.robot.accel.rms_m_per_s2, "m/s^2"),
        ("estimator_own_accel_bound", mse.robot.accel.own_accel_bound_m_per_s2, "m/s^2"),
        ("estimator_mag_rms", mse.robot.mag.rms_ut, "uT"),
        ("estimator_initial_tilt_rms", robot.initial.roll_pitch_rms_rad, "rad"),
    ] {
        parameters.push(ParamOut { name: name.into(), value, unit, source: "derived" });
    }
    let timing = (opts.record_s > 0.0).then(|| timing(opts.precision, &cfgs[0], opts.seed, opts.record_s, 1));
    Ok(Report { precision: opts.precision.name(), parameters, tables, timing, consistency })
}

/// A record held in memory: the measurements of one simulation.
pub struct Record {
    /// The simulation's `robot.toml`.
    pub robot: crate::log::RobotConfig,
    /// Every measurement in time order.
    pub measurements: Vec<(i64, Measurement)>,
    /// IMU samples (steps of the estimators).
    pub steps: u64,
}

/// Simulate `record_s` seconds of `cfg` into memory (flat ground, every sensor).
pub fn record(cfg: &SimConfig, seed: u64, record_s: f64) -> Record {
    let mut c = cfg.clone();
    c.duration_s = record_s;
    let mut sim = Simulator::new(&c, seed);
    let robot = robot_config(&sim);
    let mut measurements = Vec::new();
    let mut steps = 0;
    while let Some(e) = sim.next_event() {
        if let Some(m) = measurement(&sim, &e) {
            if matches!(m.1, Measurement::Imu { .. }) {
                steps += 1;
            }
            measurements.push(m);
        }
    }
    Record { robot, measurements, steps }
}

/// Wall time (s) of `method` over the record in the core of `precision`, every sensor on: the
/// median of `repeat` passes. The f32 core gets the record rounded to f32 beforehand (not timed).
///
/// # Panics
/// Never for a simulated record (its parameters are valid).
pub fn time_method(precision: Precision, rec: &Record, method: Method, repeat: usize) -> f64 {
    let params = stream_params(&rec.robot, SensorSet::ALL);
    let single: Vec<_> = match precision {
        Precision::F64 => Vec::new(),
        Precision::F32 => rec.measurements.iter().map(|(t, m)| (*t, crate::single::measurement(m))).collect(),
    };
    let mut times: Vec<f64> = (0..repeat.max(1))
        .map(|_| {
            let mut sink = 0.0;
            let dt = match precision {
                Precision::F64 => {
                    let e = estimator(&rec.robot, method).unwrap_or_else(|e| panic!("{e}"));
                    let mut s = Stream::new(e, params);
                    let t0 = Instant::now();
                    for (t, m) in &rec.measurements {
                        let _ = s.push(*t, m, |o| sink += o.pose.position_m.x);
                    }
                    s.flush(|o| sink += o.pose.position_m.x);
                    t0.elapsed().as_secs_f64()
                }
                Precision::F32 => {
                    let mut s = Stream32::new(&rec.robot, method, &params).unwrap_or_else(|e| panic!("{e}"));
                    let t0 = Instant::now();
                    for (t, m) in &single {
                        let _ = s.push_f32(*t, m, |o| sink += f64::from(o.pose.position_m.x));
                    }
                    s.flush(|o| sink += f64::from(o.pose.position_m.x));
                    t0.elapsed().as_secs_f64()
                }
            };
            std::hint::black_box(sink);
            dt
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Table 6: both methods over one record of `record_s` seconds (simulation not timed).
pub fn timing(precision: Precision, cfg: &SimConfig, seed: u64, record_s: f64, repeat: usize) -> Timing {
    let rec = record(cfg, seed, record_s);
    let mse_s = time_method(precision, &rec, Method::Mse(Variant::Consistent), repeat);
    let mse_paper_s = time_method(precision, &rec, Method::Mse(Variant::Paper), repeat);
    let ekf_s = time_method(precision, &rec, Method::Ekf, repeat);
    Timing {
        record_s,
        steps: rec.steps,
        mse_s,
        mse_paper_s,
        ekf_s,
        ratio: ekf_s / mse_s,
        paper_ekf_s: PAPER_TIMING_S.0,
        paper_mse_s: PAPER_TIMING_S.1,
    }
}

/// The rows with refused steps, if any, under the tables.
fn render_refused(s: &mut String, r: &Report) {
    use std::fmt::Write as _;
    let refused: Vec<(usize, &Row)> = r
        .tables
        .iter()
        .enumerate()
        .flat_map(|(i, t)| t.rows.iter().map(move |row| (i, row)))
        .filter(|(_, row)| row.refused_steps > 0)
        .collect();
    if !refused.is_empty() {
        let _ = writeln!(
            *s,
            "\n  REFUSED STEPS - these rows' estimates became non-finite and stayed at their last finite value"
        );
        let _ = writeln!(*s, "  from then on (their errors above are those of the frozen estimate):");
        for (i, row) in refused {
            let _ = writeln!(
                *s,
                "    Table {} {:<11} {:<10} {} measurements refused, the first at {:.1} s",
                4 + i,
                row.sensors,
                row.method,
                row.refused_steps,
                row.first_refused_s.unwrap_or(f64::NAN)
            );
        }
    }
}

/// The report as text: the parameters, Tables 4 and 5 with the paper's values beside ours, and
/// Table 6.
pub fn render(r: &Report, opts: &Options) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    if opts.precision == Precision::F32 {
        let _ = writeln!(s, "Core in single precision (locfuse-core-f32, Real = f32; docs/precision.md)\n");
    }
    let _ = writeln!(
        s,
        "Simulation parameters (source: paper = Tables 1-3 and Section 3; chosen = unstated, our default;"
    );
    let _ = writeln!(
        s,
        "fitted = chosen to bring the odometer-only row at 0 deg near 14.8 mm and 68.5 mrad; every other"
    );
    let _ = writeln!(s, "number below is then a prediction; derived = what the estimators are told):");
    for p in &r.parameters {
        let _ = writeln!(s, "  {:<28} {:>14.6} {:<8} {}", p.name, p.value, p.unit, p.source);
    }
    for (i, t) in r.tables.iter().enumerate() {
        let _ = writeln!(
            s,
            "\nTable {} - slope {:.0} deg: mean over {} trajectories of {} s of the RMSE, 1e-3 m and 1e-3 rad; [paper]",
            4 + i,
            t.slope_deg,
            opts.trajectories,
            opts.duration_s
        );
        let _ = writeln!(
            s,
            "  {:<11} {:<10} {:>17} {:>17} {:>17} {:>17}",
            "sensors", "method", "xyz", "roll", "pitch", "yaw"
        );
        for row in &t.rows {
            let v = [row.rmse_xyz_mm, row.rmse_roll_mrad, row.rmse_pitch_mrad, row.rmse_yaw_mrad];
            let cells: Vec<String> =
                v.iter().zip(row.paper).map(|(o, p)| format!("{o:7.1} [{p:6.1}]")).collect();
            let _ = writeln!(
                s,
                "  {:<11} {:<10} {:>17} {:>17} {:>17} {:>17}",
                row.sensors, row.method, cells[0], cells[1], cells[2], cells[3]
            );
        }
    }
    render_refused(&mut s, r);
    let _ = writeln!(
        s,
        "\n  methods: ekf = the EKF baseline; mse-paper = the paper's method as printed (compare with [paper]);"
    );
    let _ = writeln!(
        s,
        "  mse = its consistent reading (the default of `locfuse fuse`). [paper] is the paper's EKF for ekf rows."
    );
    let _ = writeln!(
        s,
        "\nConsistency - Table 4's runs with every sensor, after each run's first second: the share of steps whose"
    );
    let _ = writeln!(
        s,
        "true error lies within 3 reported sigma (consistent: about 0.997), and the mean NEES of (x, y, yaw) with"
    );
    let _ = writeln!(s, "the reported variances (consistent: 3):");
    let _ = writeln!(s, "  {:<10} {:>8} {:>8} {:>8} {:>12}", "method", "x", "y", "yaw", "NEES");
    for c in &r.consistency {
        let [x, y, w] = c.within_3_sigma_x_y_yaw;
        let _ = writeln!(s, "  {:<10} {x:>8.3} {y:>8.3} {w:>8.3} {:>12.1}", c.method, c.nees_x_y_yaw);
    }
    if let Some(t) = &r.timing {
        let _ = writeln!(
            s,
            "\nTable 6 - processing a {} s record ({} IMU steps), every sensor on, one thread:",
            t.record_s, t.steps
        );
        let _ = writeln!(s, "  {:<12} {:>10} {:>12}", "", "ours (s)", "paper (s)");
        let _ = writeln!(s, "  {:<12} {:>10.3} {:>12.2}", "EKF", t.ekf_s, t.paper_ekf_s);
        let _ = writeln!(s, "  {:<12} {:>10.3} {:>12.2}", "mse", t.mse_s, t.paper_mse_s);
        let _ = writeln!(s, "  {:<12} {:>10.3} {:>12}", "mse-paper", t.mse_paper_s, "");
        let _ = writeln!(s, "  {:<12} {:>10.2} {:>12.2}", "ratio", t.ratio, t.paper_ekf_s / t.paper_mse_s);
    }
    s
}
