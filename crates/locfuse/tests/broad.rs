//! The BROAD trials (real IMU + magnetometer recordings with optical truth) in `shared/data/broad`:
//! D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD — A Benchmark for Robust Inertial
//! Orientation Estimation", Data 6(7):72, 2021 (CC BY 4.0). The tolerances catch a sign or frame
//! error (the negative control shows one), not small regressions: docs/real-data.md has the figures.

use std::fs;
use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::util::ok;

fn broad() -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/broad");
    assert!(
        d.is_dir(),
        "{} is missing: the BROAD trials are read from the project's shared data",
        d.display()
    );
    d
}

fn robot() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/broad/robot.toml")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

fn total_deg(trial: &Path, method: &str, work: &Path) -> f64 {
    let est = work.join(format!("{method}.csv"));
    ok(&["fuse", s(trial), "--robot", s(&robot()), "--method", method, "--out", s(&est)]);
    let out = ok(&["eval", "--truth", s(&trial.join("ground_truth.csv")), "--estimate", s(&est), "--json"]);
    let m: Value = serde_json::from_str(&out).expect("JSON");
    assert!(m["rmse_xyz_m"].is_null(), "attitude-only truth has no position metric");
    m["total_rmse_rad"].as_f64().expect("total_rmse_rad").to_degrees()
}

#[test]
fn both_methods_track_the_attitude_of_real_recordings() {
    let work = tempfile::tempdir().expect("a temporary directory");
    for (trial, limit_deg) in [
        ("10_undisturbed_slow_translation_A", 5.0),
        ("15_undisturbed_fast_translation_A", 15.0),
        ("25_disturbed_tapping_B", 5.0),
    ] {
        for method in ["mse", "ekf"] {
            let e = total_deg(&broad().join(trial), method, work.path());
            assert!(e < limit_deg, "{trial} {method}: total RMSE {e:.2}° ≥ {limit_deg}°");
        }
    }
}

/// A frame error — the magnetometer's y axis flipped, as a wrong axis convention would — is
/// caught by the tolerance above.
#[test]
fn a_frame_error_is_caught() {
    let work = tempfile::tempdir().expect("a temporary directory");
    let src = broad().join("10_undisturbed_slow_translation_A");
    let dst = work.path().join("flipped");
    fs::create_dir(&dst).expect("mkdir");
    for f in ["imu.csv", "ground_truth.csv"] {
        fs::copy(src.join(f), dst.join(f)).expect("copy");
    }
    let mag = fs::read_to_string(src.join("magnetometer.csv")).expect("magnetometer.csv");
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
