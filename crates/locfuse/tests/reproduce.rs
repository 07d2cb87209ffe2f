//! `locfuse reproduce` on a small run: the qualitative findings of Tables 4 and 5, the JSON
//! schema, and thread-count independence.

use serde_json::Value;

use crate::util::ok;

fn row<'a>(table: &'a Value, sensors: &str, method: &str) -> &'a Value {
    let rows = table["rows"].as_array().expect("rows");
    rows.iter().find(|r| r["sensors"] == sensors && r["method"] == method).expect("the row exists")
}

fn f(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn tables_show_what_each_sensor_adds_and_do_not_depend_on_threads() {
    let args =
        ["reproduce", "--trajectories", "4", "--duration", "40", "--record", "20", "--json", "--seed", "7"];
    let one = ok(&[&args[..], &["--threads", "1"]].concat());
    let two = ok(&[&args[..], &["--threads", "2"]].concat());
    let a: Value = serde_json::from_str(&one).unwrap();
    let b: Value = serde_json::from_str(&two).unwrap();
    assert_eq!(a["tables"], b["tables"], "the thread count changed the tables");
    assert_eq!(a["parameters"], b["parameters"]);

    let tables = a["tables"].as_array().unwrap();
    assert_eq!(tables.len(), 2);
    for r in tables.iter().flat_map(|t| t["rows"].as_array().unwrap()) {
        assert_eq!(r["refused_steps"].as_u64(), Some(0), "{r}");
    }
    assert!(f(&tables[0], "slope_deg").abs() < f64::EPSILON);
    assert!((f(&tables[1], "slope_deg") - 30.0).abs() < 1e-9);
    for (i, t) in tables.iter().enumerate() {
        // The odometer-only rows agree between the methods; at 0° roll and pitch errors are 0.
        let (e, m) = (row(t, "odometer", "ekf"), row(t, "odometer", "mse"));
        for k in ["rmse_xyz_mm", "rmse_roll_mrad", "rmse_pitch_mrad", "rmse_yaw_mrad"] {
            assert!((f(e, k) - f(m, k)).abs() <= 0.01 * f(e, k).max(0.1), "{k}: {} vs {}", f(e, k), f(m, k));
        }
        if i == 0 {
            assert!(
                f(e, "rmse_roll_mrad").abs() < f64::EPSILON && f(e, "rmse_pitch_mrad").abs() < f64::EPSILON
            );
        }
        for method in ["ekf", "mse"] {
            let g = |s: &str, k: &str| f(row(t, s, method), k);
            assert!(
                g("+gyro", "rmse_yaw_mrad") < g("odometer", "rmse_yaw_mrad"),
                "{method}: the gyro lowers the heading error"
            );
            assert!(
                g("+mag", "rmse_yaw_mrad") < g("+accel", "rmse_yaw_mrad"),
                "{method}: the magnetometer lowers the heading error"
            );
            assert!(
                g("+landmarks", "rmse_xyz_mm") < g("+mag", "rmse_xyz_mm"),
                "{method}: landmarks lower the position error"
            );
            if i == 1 {
                for k in ["rmse_roll_mrad", "rmse_pitch_mrad"] {
                    assert!(
                        g("+accel", k) * 10.0 < g("+gyro", k),
                        "{method} {k}: the accelerometer lowers the tilt error > 10x at 30°"
                    );
                }
            }
        }
    }
    let timing = &a["timing"];
    for k in ["record_s", "mse_s", "ekf_s", "ratio"] {
        assert!(f(timing, k) > 0.0, "{k}");
    }
    let params = a["parameters"].as_array().unwrap();
    assert!(params.iter().any(|p| p["name"] == "slip_correlation" && p["source"] == "fitted"));
    assert!(params.iter().any(|p| p["name"] == "gyro_noise_rms" && p["source"] == "paper"));
}

/// The single-precision core (`--precision f32`) gives Tables 4 and 5 within 1 % of the
/// double-precision core in every cell (docs/reproduction.md: 0.17 % at most with the default
/// run), though not with the same bits: the f32 path does run.
#[test]
fn the_single_precision_core_reproduces_the_tables() {
    let args =
        ["reproduce", "--trajectories", "2", "--duration", "40", "--record", "0", "--json", "--seed", "3"];
    let a: Value = serde_json::from_str(&ok(&[&args[..], &["--precision", "f64"]].concat())).unwrap();
    let b: Value = serde_json::from_str(&ok(&[&args[..], &["--precision", "f32"]].concat())).unwrap();
    assert_eq!((a["precision"].as_str(), b["precision"].as_str()), (Some("f64"), Some("f32")));
    let (mut cells, mut differ) = (0, 0);
    for (ta, tb) in a["tables"].as_array().unwrap().iter().zip(b["tables"].as_array().unwrap()) {
        for (ra, rb) in ta["rows"].as_array().unwrap().iter().zip(tb["rows"].as_array().unwrap()) {
            for k in ["rmse_xyz_mm", "rmse_roll_mrad", "rmse_pitch_mrad", "rmse_yaw_mrad"] {
                let (x, y) = (f(ra, k), f(rb, k));
                assert!(
                    (x - y).abs() <= 0.01 * x,
                    "{} {} {k}: f64 {x}, f32 {y}",
                    ra["sensors"],
                    ra["method"]
                );
                cells += 1;
                differ += usize::from(x.to_bits() != y.to_bits());
            }
        }
    }
    assert_eq!(cells, 2 * 15 * 4);
    // Roll and pitch are exactly 0 on flat ground in both; most other cells differ in their bits.
    assert!(differ > cells / 2, "only {differ} of {cells} cells differ: is the f32 core used?");
}

/// Steps the stream refuses in a simulated run are reported, not dropped: with a gyro bias of
/// up to 0.3 rad/s and no accelerometer, the paper's method as printed drifts to a pitch of 90°
/// within a minute, where its Euler-angle MSEs are singular (`docs/reliability.md`). Every
/// other row refuses nothing.
#[test]
fn refused_steps_are_reported_beside_the_tables() {
    let args = [
        "reproduce",
        "--trajectories",
        "1",
        "--duration",
        "60",
        "--record",
        "0",
        "--set",
        "gyro_bias_max=0.3",
    ];
    let a: Value = serde_json::from_str(&ok(&[&args[..], &["--json"]].concat())).unwrap();
    for t in a["tables"].as_array().unwrap() {
        for r in t["rows"].as_array().unwrap() {
            let n = r["refused_steps"].as_u64().expect("refused_steps");
            if r["sensors"] == "+gyro" && r["method"] == "mse-paper" {
                assert!(n > 0, "{r}");
                let first = f(r, "first_refused_s");
                assert!(first > 1.0 && first < 60.0, "{r}");
            } else {
                assert_eq!(n, 0, "{r}");
                assert!(r["first_refused_s"].is_null(), "{r}");
            }
        }
    }
    let text = ok(&args);
    assert!(text.contains("REFUSED STEPS") && text.contains("+gyro       mse-paper"), "{text}");
    assert!(!ok(&args[..7]).contains("REFUSED"), "the default simulation refuses nothing");
}

#[test]
fn text_tables_show_the_papers_values() {
    let out = ok(&["reproduce", "--trajectories", "1", "--duration", "10", "--record", "0"]);
    assert!(out.contains("Table 4") && out.contains("Table 5") && !out.contains("Table 6"));
    // The paper's odometer-only values beside ours.
    assert!(out.contains("[  14.8]") && out.contains("[  68.5]") && out.contains("[ 375.7]"), "{out}");
}
