//! The BROAD trials (real IMU + magnetometer recordings with optical truth):
//! D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD — A Benchmark for Robust Inertial
//! Orientation Estimation", Data 6(7):72, 2021 (CC BY 4.0). Three trials ship in `data/broad`
//! (gzip-compressed, `data/broad/README.md`); the full converted set is used when
//! `LOCFUSE_BROAD_DIR` points at it. The default method's tolerances catch regressions of about
//! a quarter; the EKF's only a sign or frame error (the negative control shows one):
//! docs/real-data.md has the figures.

use std::fs;
use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::util::ok;

/// The trials shipped with the repository.
fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/broad")
}

/// The full set, when `LOCFUSE_BROAD_DIR` names it; `None` (and a line on the terminal saying
/// that `test` did not run) otherwise. A variable that names no directory is an error.
fn full_set(test: &str) -> Option<PathBuf> {
    match std::env::var_os("LOCFUSE_BROAD_DIR") {
        Some(d) if !d.is_empty() => {
            let d = PathBuf::from(d);
            assert!(d.is_dir(), "LOCFUSE_BROAD_DIR={} is not a directory", d.display());
            Some(d)
        }
        _ => {
            // Straight to the terminal: libtest captures only the print macros.
            let _ = writeln!(
                std::io::stderr().lock(),
                "NOT RUN: {test}: needs the full BROAD set; set LOCFUSE_BROAD_DIR to its directory"
            );
            None
        }
    }
}

/// The trial directories under `dir` (those with an `imu.csv` or `imu.csv.gz`), sorted.
fn trials(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = fs::read_dir(dir)
        .expect("a readable directory")
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.join("imu.csv").exists() || p.join("imu.csv.gz").exists())
        .collect();
    v.sort();
    v
}

fn robot() -> PathBuf {
    shipped().join("robot.toml")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

fn total_deg(trial: &Path, method: &str, work: &Path) -> f64 {
    let est = work.join(format!("{method}.csv"));
    ok(&["fuse", s(trial), "--robot", s(&robot()), "--method", method, "--out", s(&est)]);
    // `ground_truth.csv` is found as `ground_truth.csv.gz` too.
    let out = ok(&["eval", "--truth", s(&trial.join("ground_truth.csv")), "--estimate", s(&est), "--json"]);
    let m: Value = serde_json::from_str(&out).expect("JSON");
    assert!(m["rmse_xyz_m"].is_null(), "attitude-only truth has no position metric");
    let e = m["total_rmse_rad"].as_f64().expect("total_rmse_rad").to_degrees();
    assert!(e.is_finite(), "{}: {method}: a non-finite RMSE", trial.display());
    e
}

/// A trial file's text, plain or compressed.
fn read_text(dir: &Path, name: &str) -> String {
    let plain = dir.join(name);
    if plain.exists() {
        return fs::read_to_string(plain).expect("readable");
    }
    let f = fs::File::open(dir.join(format!("{name}.gz"))).expect("NAME or NAME.gz");
    let mut text = String::new();
    flate2::read::GzDecoder::new(f).read_to_string(&mut text).expect("gzip text");
    text
}

/// The default method within about 25 % of its figures (docs/real-data.md: 1.97°, 2.72°,
/// 1.38°; VQF 1.80°, 2.31°, 1.62°), with no gyro rest calibration; the EKF, with its gyro bias
/// and scale states, within looser bounds (3.44°, 14.13°, 2.78°; without the states 8.0°,
/// 34.0°, 17.9°).
#[test]
fn both_methods_track_the_attitude_of_real_recordings() {
    let work = tempfile::tempdir().expect("a temporary directory");
    for (trial, mse_deg, ekf_deg) in [
        ("10_undisturbed_slow_translation_A", 2.5, 5.0),
        ("15_undisturbed_fast_translation_A", 3.5, 20.0),
        ("25_disturbed_tapping_B", 1.8, 5.0),
    ] {
        for (method, limit_deg) in [("mse", mse_deg), ("ekf", ekf_deg)] {
            let e = total_deg(&shipped().join(trial), method, work.path());
            assert!(e < limit_deg, "{trial} {method}: total RMSE {e:.2}° ≥ {limit_deg}°");
        }
    }
}

/// `trial` with its IMU and magnetometer samples from 2 s before the truth's first stamp (the
/// movement phase), written under `work`: `scripts/vqf-compare.py --short-rest`'s cut.
fn short_rest(trial: &Path, work: &Path) -> PathBuf {
    let dst = work.join(trial.file_name().expect("a trial directory"));
    fs::create_dir_all(&dst).expect("mkdir");
    let truth = read_text(trial, "ground_truth.csv");
    let first: f64 =
        truth.lines().nth(1).and_then(|l| l.split(',').next()).expect("a stamp").parse().expect("a number");
    fs::write(dst.join("ground_truth.csv"), &truth).expect("write");
    for name in ["imu.csv", "magnetometer.csv"] {
        let text = read_text(trial, name);
        let kept: Vec<&str> = text
            .lines()
            .enumerate()
            .filter(|(i, l)| {
                *i == 0
                    || l.split(',')
                        .next()
                        .and_then(|t| t.parse::<f64>().ok())
                        .is_some_and(|t| t >= first - 2.0)
            })
            .map(|(_, l)| l)
            .collect();
        fs::write(dst.join(name), kept.join("\n") + "\n").expect("write");
    }
    dst
}

/// With 2 s of rest before the movement instead of 30–45 s, the default method meets the issue's
/// targets for robot-like trials against VQF 2.1.2 on the same cut (docs/real-data.md: VQF
/// 0.84°, 2.14°, 3.84°): no trial above 2× VQF + 0.5°, the mean within 1.2× VQF's (2.74°).
/// Ours: 1.93°, 2.66°, 2.86°; before the heading's bias integral had its own, longer memory,
/// trial 10 had 2.30°.
#[test]
fn the_robot_like_trials_need_no_initial_rest() {
    let work = tempfile::tempdir().expect("a temporary directory");
    let mut ours = Vec::new();
    for (trial, vqf_deg) in [
        ("10_undisturbed_slow_translation_A", 0.84),
        ("15_undisturbed_fast_translation_A", 2.14),
        ("25_disturbed_tapping_B", 3.84),
    ] {
        let cut = short_rest(&shipped().join(trial), work.path());
        let e = total_deg(&cut, "mse", work.path());
        assert!(e <= 2.0 * vqf_deg + 0.5, "{trial}, 2 s of rest: total RMSE {e:.2}° > 2 × {vqf_deg}° + 0.5°");
        ours.push(e);
    }
    let mean = ours.iter().sum::<f64>() / 3.0;
    assert!(mean <= 1.2 * (0.84 + 2.14 + 3.84) / 3.0, "mean {mean:.2}° ({ours:?})");
}

/// A frame error — the magnetometer's y axis flipped, as a wrong axis convention would — is
/// caught by the tolerance above.
#[test]
fn a_frame_error_is_caught() {
    let work = tempfile::tempdir().expect("a temporary directory");
    let src = shipped().join("10_undisturbed_slow_translation_A");
    let dst = work.path().join("flipped");
    fs::create_dir(&dst).expect("mkdir");
    // The compressed files as they are, beside a plain one: the reader takes both.
    for f in ["imu.csv.gz", "ground_truth.csv.gz"] {
        fs::copy(src.join(f), dst.join(f)).expect("copy");
    }
    let mag = read_text(&src, "magnetometer.csv");
    let flipped: Vec<String> = mag
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                return l.to_owned();
            }
            let mut f: Vec<String> = l.split(',').map(str::to_owned).collect();
            let y: f64 = f[2].parse().expect("a number");
            f[2] = (-y).to_string();
            f.join(",")
        })
        .collect();
    fs::write(dst.join("magnetometer.csv"), flipped.join("\n") + "\n").expect("write");
    for method in ["mse", "ekf"] {
        let e = total_deg(&dst, method, work.path());
        assert!(e > 15.0, "{method}: a flipped magnetometer axis gave only {e:.2}°");
    }
}

/// Every trial of the full set fuses, with both methods, to a finite orientation error: the
/// default method below 10°, the EKF below a bound that only a broken estimator or a frame
/// error exceeds (docs/real-data.md has the figures of each trial).
#[test]
fn every_trial_of_the_full_set_fuses() {
    let Some(dir) = full_set("broad::every_trial_of_the_full_set_fuses") else { return };
    let work = tempfile::tempdir().expect("a temporary directory");
    let all = trials(&dir);
    assert!(!all.is_empty(), "no trial directories in {}", dir.display());
    let mut failures = Vec::new();
    for trial in &all {
        for (method, limit_deg) in [("mse", MSE_FULL_SET_LIMIT_DEG), ("ekf", FULL_SET_LIMIT_DEG)] {
            let e = total_deg(trial, method, work.path());
            if e >= limit_deg {
                failures.push(format!("{} {method}: {e:.2}°", trial.display()));
            }
        }
    }
    assert!(failures.is_empty(), "total RMSE at or above the bound: {failures:?}");
}

/// The EKF's bound in [`every_trial_of_the_full_set_fuses`].
const FULL_SET_LIMIT_DEG: f64 = 80.0;
/// The default method's bound there: the 10° for every trial (the worst is 5.6°).
const MSE_FULL_SET_LIMIT_DEG: f64 = 10.0;
