//! Faults that happen on real robots, injected into a simulated log (slope30, 60 s): each must
//! give exit 0, a finite estimate, a warning that names the fault and its time, and an error
//! over the last 10 s within 2× the clean run's + 20 mm / 20 mrad, for both estimators.
//!
//! `cargo test --release -p locfuse --test integration faults -- --nocapture` prints the table
//! of docs/reliability.md.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use serde_json::Value;

use crate::util::{locfuse, ok, simulated_log_with};

fn p(path: &Path) -> &str {
    path.to_str().expect("UTF-8 path")
}

/// Metres per encoder count of the simulated e-puck.
const PER_TICK_M: f64 = 2.0 * std::f64::consts::PI * 0.0205 / 1000.0;

/// Rewrite the data rows of `file` in `dir` with `edit(t, fields)`; `None` drops the row.
fn edit_rows(
    dir: &Path,
    file: &str,
    header: Option<&str>,
    edit: impl Fn(f64, &[f64]) -> Option<Vec<String>>,
) {
    let path = dir.join(file);
    let text = fs::read_to_string(&path).expect("the file");
    let mut out = String::new();
    for (i, l) in text.lines().enumerate() {
        if i == 0 {
            writeln!(out, "{}", header.unwrap_or(l)).expect("a test step");
            continue;
        }
        let (t_text, _) = l.split_once(',').expect("a row");
        let v: Vec<f64> = l.split(',').map(|x| x.parse().expect("a number")).collect();
        if let Some(f) = edit(v[0], &v[1..]) {
            writeln!(out, "{t_text},{}", f.join(",")).expect("a test step");
        }
    }
    fs::write(&path, out).expect("written");
}

fn keep(v: &[f64]) -> Vec<String> {
    v.iter().map(ToString::to_string).collect()
}

/// Odometry as 32-bit tick counters that start `offset` counts below the wrap.
fn as_ticks(dir: &Path, offset: i64, glitch_at_s: Option<f64>) {
    edit_rows(dir, "odometry.csv", Some("t,ticks_left,ticks_right"), |t, v| {
        let wrap = |n: i64| (n + (1 << 31)).rem_euclid(1 << 32) - (1 << 31);
        let start = (1i64 << 31) - 1 - offset;
        #[expect(clippy::cast_possible_truncation, reason = "a few thousand counts")]
        let c = |d: f64| start + (d / PER_TICK_M).round() as i64;
        let (l, mut r) = (c(v[0]), c(v[1]));
        if glitch_at_s.is_some_and(|g| (t - g).abs() < 1e-6) {
            r += 1_000_000;
        }
        Some(vec![wrap(l).to_string(), wrap(r).to_string()])
    });
}

struct Fault {
    name: &'static str,
    inject: fn(&Path),
    /// Words the warnings must contain (the fault and its time).
    warning: &'static [&'static str],
}

const FAULTS: &[Fault] = &[
    Fault {
        name: "32-bit tick counter wraps",
        inject: |d| as_ticks(d, 50, None),
        warning: &["counter wrapped at t = ", "odometry.csv"],
    },
    Fault {
        name: "one tick sample jumps by 1e6",
        inject: |d| as_ticks(d, 1_000_000_000, Some(30.0)),
        warning: &["implausible wheel speed", "at 30.0 s"],
    },
    Fault {
        name: "magnetometer +200 µT for 10 s",
        inject: |d| {
            edit_rows(d, "magnetometer.csv", None, |t, v| {
                let mut v = v.to_vec();
                if (20.0..30.0).contains(&t) {
                    v[0] += 200.0;
                }
                Some(keep(&v))
            });
        },
        warning: &["magnetic field disturbed", "from 20."],
    },
    Fault {
        name: "gyro saturated (34.9 rad/s) for 1 s",
        inject: |d| {
            edit_rows(d, "imu.csv", None, |t, v| {
                let mut v = v.to_vec();
                if (30.0..31.0).contains(&t) {
                    v[2] = 34.906_585;
                }
                Some(keep(&v))
            });
        },
        warning: &["gyro saturated", "from 30.0"],
    },
    Fault {
        name: "odometry silent 30 s",
        inject: |d| edit_rows(d, "odometry.csv", None, |t, v| (!(20.0..50.0).contains(&t)).then(|| keep(v))),
        warning: &["odometry.csv", "gap of 30.0"],
    },
    Fault {
        name: "one landmark fix 5 m off",
        inject: |d| {
            edit_rows(d, "landmarks.csv", None, |t, v| {
                let mut v = v.to_vec();
                if (t - 30.0).abs() < 1e-6 {
                    v[0] += 5.0;
                }
                Some(keep(&v))
            });
        },
        warning: &["landmark fix at 30.0 s", "gated"],
    },
    Fault {
        name: "IMU silent 10 s",
        inject: |d| edit_rows(d, "imu.csv", None, |t, v| (!(20.0..30.0).contains(&t)).then(|| keep(v))),
        warning: &["imu.csv", "gap of 10.0"],
    },
    Fault {
        name: "landmarks silent 30 s",
        inject: |d| edit_rows(d, "landmarks.csv", None, |t, v| (!(20.0..50.0).contains(&t)).then(|| keep(v))),
        warning: &["landmarks.csv", "gap of 3"],
    },
];

/// Position (m) and yaw (rad) RMSE over the whole run.
fn whole_run(dir: &Path, est: &Path) -> (f64, f64) {
    let truth = dir.join("ground_truth.csv");
    let m: Value = serde_json::from_str(&ok(&["eval", "--truth", p(&truth), "--estimate", p(est), "--json"]))
        .expect("a test step");
    (m["rmse_xyz_m"].as_f64().expect("a test step"), m["rmse_yaw_rad"].as_f64().expect("a test step"))
}

/// Position (m) and yaw (rad) RMSE over the last 10 s, the same over the whole run, and the
/// warnings.
fn run(dir: &Path, method: &str) -> (f64, f64, (f64, f64), String) {
    let est = dir.join(format!("est-{method}.csv"));
    let o = locfuse(&["fuse", p(dir), "--method", method, "--out", p(&est)], None);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{method}: {err}");
    let text = fs::read_to_string(&est).expect("a test step");
    assert!(
        text.lines().skip(1).all(|l| l.split(',').all(|x| x.parse::<f64>().is_ok_and(f64::is_finite))),
        "{method}: a non-finite value in the estimate"
    );
    let truth = fs::read_to_string(dir.join("ground_truth.csv")).expect("a test step");
    let last: String = truth
        .lines()
        .enumerate()
        .filter(|(i, l)| {
            *i == 0 || l.split(',').next().expect("a test step").parse::<f64>().expect("a test step") >= 50.0
        })
        .fold(String::new(), |mut acc, (_, l)| {
            acc.push_str(l);
            acc.push('\n');
            acc
        });
    let last_path = dir.join("truth-last-10s.csv");
    fs::write(&last_path, last).expect("a test step");
    let m: Value =
        serde_json::from_str(&ok(&["eval", "--truth", p(&last_path), "--estimate", p(&est), "--json"]))
            .expect("a test step");
    let whole = whole_run(dir, &est);
    (
        m["rmse_xyz_m"].as_f64().expect("a test step"),
        m["rmse_yaw_rad"].as_f64().expect("a test step"),
        whole,
        err,
    )
}

/// A table cell: position (mm) and yaw (mrad) RMSE.
fn cell((x, y): (f64, f64)) -> String {
    format!("{:.1} mm, {:.1} mrad", 1e3 * x, 1e3 * y)
}

#[test]
fn faults_are_reported_and_ridden_through() {
    let clean = simulated_log_with("60", &["--scenario", "slope30"], 5);
    let base: Vec<(f64, f64, (f64, f64))> = ["mse", "ekf"]
        .iter()
        .map(|m| {
            let (x, y, w, _) = run(clean.path(), m);
            (x, y, w)
        })
        .collect();
    let mut table = String::from(
        "| fault | mse: last 10 s | mse: whole run | ekf: last 10 s | ekf: whole run |\n|---|---|---|---|---|\n",
    );
    writeln!(
        table,
        "| none (clean) | {} | {} | {} | {} |",
        cell((base[0].0, base[0].1)),
        cell(base[0].2),
        cell((base[1].0, base[1].1)),
        cell(base[1].2)
    )
    .expect("a test step");
    let mut failures = Vec::new();
    for f in FAULTS {
        let dir = simulated_log_with("60", &["--scenario", "slope30"], 5);
        (f.inject)(dir.path());
        let mut cells = Vec::new();
        for (k, method) in ["mse", "ekf"].iter().enumerate() {
            let (x, y, whole, warnings) = run(dir.path(), method);
            let (lim_x, lim_y) = (2.0 * base[k].0 + 0.020, 2.0 * base[k].1 + 0.020);
            let pass = x <= lim_x && y <= lim_y;
            let warned = f.warning.iter().all(|w| warnings.contains(w));
            cells.push(format!(
                "{}{}{} | {}",
                cell((x, y)),
                if pass { "" } else { " **(over the target)**" },
                if warned { "" } else { " **(no warning)**" },
                cell(whole)
            ));
            if !pass || !warned {
                failures.push(format!(
                    "{} / {method}: {x:.4} m (≤ {lim_x:.4}), {y:.4} rad (≤ {lim_y:.4}), warned {warned}:\n{warnings}",
                    f.name
                ));
            }
        }
        writeln!(table, "| {} | {} | {} |", f.name, cells[0], cells[1]).expect("a test step");
    }
    println!("{table}");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Every stamp of the log's files `by_s` whole seconds later (on the text: exact).
fn shift_stamps(dir: &Path, by_s: u64) {
    for file in ["imu.csv", "odometry.csv", "magnetometer.csv", "landmarks.csv", "ground_truth.csv"] {
        let path = dir.join(file);
        let text = fs::read_to_string(&path).expect("the file");
        let mut out = String::new();
        for (i, l) in text.lines().enumerate() {
            if i == 0 {
                writeln!(out, "{l}").expect("a test step");
                continue;
            }
            let (whole, rest) = l.split_once('.').expect("a stamp with decimals");
            let whole: u64 = whole.parse().expect("whole seconds");
            writeln!(out, "{}.{rest}", whole + by_s).expect("a test step");
        }
        fs::write(&path, out).expect("written");
    }
}

/// The IMU's first row stamped on another clock (0 s) than the rest of the log (10⁹ s on): the
/// stream restarts on the log's clock after ten samples, the warning says where, and the
/// estimate over the run is within 2× the clean log's error + 20 mm / 20 mrad, for both
/// estimators. Before the restart existed, every later sample was rejected and the estimate had
/// one row.
#[test]
fn a_first_row_on_another_clock_restarts_the_stream() {
    let clean = simulated_log_with("60", &["--scenario", "slope30"], 5);
    shift_stamps(clean.path(), 1_000_000_000);
    let dir = simulated_log_with("60", &["--scenario", "slope30"], 5);
    shift_stamps(dir.path(), 1_000_000_000);
    let imu = dir.path().join("imu.csv");
    let text = fs::read_to_string(&imu).expect("the file");
    let mut lines: Vec<&str> = text.lines().collect();
    let first = lines[1].split_once(',').expect("a row").1.to_owned();
    let first = format!("0.000000000,{first}");
    lines[1] = &first;
    fs::write(&imu, lines.join("\n") + "\n").expect("written");
    for method in ["mse", "ekf"] {
        let (_, _, base, _) = run(clean.path(), method);
        let (_, _, (x, y), warnings) = run(dir.path(), method);
        assert!(warnings.contains("the stamps moved to another clock from 0.0 s"), "{method}: {warnings}");
        let rows = |d: &Path| {
            fs::read_to_string(d.join(format!("est-{method}.csv"))).expect("a test step").lines().count()
        };
        // The first row, then all but the nine rejected samples' stamps.
        assert!(
            rows(dir.path()) + 9 >= rows(clean.path()),
            "{method}: {} rows of {}",
            rows(dir.path()),
            rows(clean.path())
        );
        assert!(
            x <= 2.0 * base.0 + 0.020 && y <= 2.0 * base.1 + 0.020,
            "{method}: {x:.4} m, {y:.4} rad against {:.4} m, {:.4} rad",
            base.0,
            base.1
        );
    }
}
