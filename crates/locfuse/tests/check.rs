//! `locfuse check` (issue 14): every check against simulated logs of each scenario with its
//! mistake injected, the clean logs without warnings, the estimates against the simulator's
//! true values, and the calibration keys of robot.toml applied by `fuse`.
#![expect(
    clippy::unwrap_used,
    clippy::too_many_lines,
    reason = "test helpers: a failed step is a failed test"
)]

use std::path::Path;

use locfuse::check::{Options, Report, Severity, check};
use locfuse_sim::{Scenario, SimConfig, Simulator};

use crate::util::locfuse;

const SCENARIOS: [Scenario; 3] = [Scenario::Flat, Scenario::Slope30, Scenario::Hills];

/// A simulated log in a temporary directory.
fn sim(
    scenario: Scenario,
    duration: f64,
    seed: u64,
    tweak: impl FnOnce(&mut SimConfig),
) -> tempfile::TempDir {
    let mut cfg = SimConfig::new(scenario, duration);
    tweak(&mut cfg);
    let dir = tempfile::tempdir().unwrap();
    locfuse::simulate::write_log(&cfg, seed, dir.path(), |_| ()).unwrap();
    dir
}

/// A copy of the log in `src`.
fn copy(src: &Path) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.path().join(p.file_name().unwrap())).unwrap();
    }
    dir
}

/// Rewrite `file` of `dir`: `f(column names, values)` changes each row; `header` renames.
fn rewrite(dir: &Path, file: &str, header: Option<&str>, f: impl Fn(&[&str], &mut Vec<f64>)) {
    let p = dir.join(file);
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines = text.lines();
    let head = lines.next().unwrap().to_owned();
    let names: Vec<&str> = head.split(',').collect();
    let mut out = format!("{}\n", header.unwrap_or(&head));
    for l in lines {
        let mut v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        f(&names, &mut v);
        let s: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
        out.push_str(&s.join(","));
        out.push('\n');
    }
    std::fs::write(&p, out).unwrap();
}

/// Apply `f` to the named columns.
fn cols(dir: &Path, file: &str, names: &[&str], f: impl Fn(f64) -> f64) {
    rewrite(dir, file, None, |h, v| {
        for (i, n) in h.iter().enumerate() {
            if names.contains(n) {
                v[i] = f(v[i]);
            }
        }
    });
}

fn edit_robot(dir: &Path, f: impl Fn(String) -> String) {
    let p = dir.join("robot.toml");
    let s = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, f(s)).unwrap();
}

fn run(dir: &Path, quick: bool) -> Report {
    check(dir, &Options { robot: None, max_seconds: None, quick }).unwrap()
}

fn problems(r: &Report) -> Vec<String> {
    r.findings
        .iter()
        .filter(|f| f.severity >= Severity::Warning)
        .map(|f| format!("{}: {}", f.check, f.message))
        .collect()
}

/// `(value, se)` of a scalar estimate.
fn scalar(r: &Report, name: &str) -> (f64, f64) {
    let v = &r.estimates[name];
    (v["value"].as_f64().unwrap_or_else(|| panic!("{name}: {v}")), v["se"].as_f64().unwrap())
}

#[test]
fn clean_logs_raise_no_warning_in_any_scenario_seed_or_duration() {
    for (i, sc) in SCENARIOS.into_iter().enumerate() {
        for (seed, duration) in [(21, 30.0), (22, 45.0), (23, 60.0)] {
            let dir = sim(sc, duration, seed + 10 * i as u64, |_| ());
            let r = run(dir.path(), false);
            assert!(problems(&r).is_empty(), "{sc:?} seed {seed} {duration} s: {:#?}", problems(&r));
        }
    }
}

/// A mistake: its name, what it does to a log, the check that must find it, and whether the
/// check is one of the costlier ones (`quick` skips them).
type Mistake = (&'static str, fn(&Path), &'static str, bool);

fn mistakes() -> Vec<Mistake> {
    vec![
        ("gz negated", |d| cols(d, "imu.csv", &["gz"], |x| -x), "yaw_sign", false),
        ("az = +9.81 at rest", |d| cols(d, "imu.csv", &["az"], |x| -x), "gravity_direction", false),
        ("IMU in FLU", |d| cols(d, "imu.csv", &["gy", "gz", "ay", "az"], |x| -x), "gravity_direction", false),
        ("wheels swapped", |d| rewrite(d, "odometry.csv", None, |_, v| v.swap(1, 2)), "yaw_sign", false),
        (
            "wheel distances negated",
            |d| cols(d, "odometry.csv", &["left", "right"], |x| -x),
            "odometry_sign_or_yaw_sign",
            false,
        ),
        ("ax negated", |d| cols(d, "imu.csv", &["ax"], |x| -x), "accel_axes_or_handedness", false),
        ("gyro in °/s", |d| cols(d, "imu.csv", &["gx", "gy", "gz"], f64::to_degrees), "gyro_units", false),
        (
            "accelerometer in g",
            |d| cols(d, "imu.csv", &["ax", "ay", "az"], |x| x / 9.806_65),
            "accel_units",
            false,
        ),
        (
            "magnetometer in gauss",
            |d| cols(d, "magnetometer.csv", &["mx", "my", "mz"], |x| x / 100.0),
            "magnetometer_units",
            false,
        ),
        (
            "magnetometer in nT",
            |d| cols(d, "magnetometer.csv", &["mx", "my", "mz"], |x| x * 1000.0),
            "magnetometer_units",
            false,
        ),
        (
            "magnetometer in T",
            |d| cols(d, "magnetometer.csv", &["mx", "my", "mz"], |x| x * 1e-6),
            "magnetometer_units",
            false,
        ),
        (
            "magnetometer y mirrored",
            |d| cols(d, "magnetometer.csv", &["my"], |x| -x),
            "magnetometer_handedness",
            false,
        ),
        (
            "magnetometer x and y swapped",
            |d| rewrite(d, "magnetometer.csv", None, |_, v| v.swap(1, 2)),
            "magnetometer_handedness",
            false,
        ),
        (
            "magnetometer z mirrored",
            |d| cols(d, "magnetometer.csv", &["mz"], |x| -x),
            "magnetometer_dip",
            false,
        ),
        ("ay negated", |d| cols(d, "imu.csv", &["ay"], |x| -x), "accel_handedness", false),
        ("gyro x and z swapped", |d| rewrite(d, "imu.csv", None, |_, v| v.swap(1, 3)), "gyro_axes", false),
        (
            "IMU yawed by 90° (x→y)",
            |d| {
                rewrite(d, "imu.csv", None, |_, v| {
                    let (gx, gy, ax, ay) = (v[1], v[2], v[4], v[5]);
                    (v[1], v[2], v[4], v[5]) = (gy, -gx, ay, -ax);
                });
            },
            "accel_axes_or_handedness",
            false,
        ),
        (
            "stamps in ms",
            |d| {
                for f in ["imu.csv", "odometry.csv", "magnetometer.csv", "landmarks.csv"] {
                    cols(d, f, &["t"], |x| x * 1000.0);
                }
            },
            "stamp_units",
            false,
        ),
        ("IMU stamps in µs", |d| cols(d, "imu.csv", &["t"], |x| x * 1e6), "stamp_units", false),
        (
            "tick counts under a distance header",
            |d| {
                cols(d, "odometry.csv", &["left", "right"], |x| {
                    (x / (std::f64::consts::TAU * 0.0205 / 1000.0)).round()
                });
            },
            "odometry_units",
            false,
        ),
        (
            "distances under a tick header",
            |d| rewrite(d, "odometry.csv", Some("t,ticks_left,ticks_right"), |_, _| ()),
            "odometry_units",
            false,
        ),
        (
            "odometry stamps 0.3 s late",
            |d| cols(d, "odometry.csv", &["t"], |x| x + 0.3),
            "clock_offset",
            true,
        ),
        (
            "right wheel 5 % larger",
            |d| cols(d, "odometry.csv", &["right"], |x| x * 1.05),
            "wheel_ratio",
            false,
        ),
        (
            "axle width 0.07 m instead of 0.053",
            |d| edit_robot(d, |s| s.replace("axle_width_m = 0.053", "axle_width_m = 0.07")),
            "axle_width",
            false,
        ),
        (
            "inclination 0.5 rad instead of 1.13",
            |d| edit_robot(d, |s| s.replace("inclination_rad = 1.1344640137963142", "inclination_rad = 0.5")),
            "magnetometer_dip",
            false,
        ),
        (
            "field_ut 60 instead of 49",
            |d| edit_robot(d, |s| s.replace("field_ut = 49.0", "field_ut = 60.0")),
            "magnetometer_norm",
            false,
        ),
        (
            "hard iron [8, −5, 3] µT",
            |d| {
                rewrite(d, "magnetometer.csv", None, |_, v| {
                    v[1] += 8.0;
                    v[2] -= 5.0;
                    v[3] += 3.0;
                });
            },
            "magnetometer_iron",
            true,
        ),
        (
            "soft iron",
            |d| {
                rewrite(d, "magnetometer.csv", None, |_, v| {
                    let (x, y) = (v[1], v[2]);
                    v[1] = 1.15 * x + 0.05 * y;
                    v[2] = 0.05 * x + 0.9 * y;
                });
            },
            "magnetometer_iron",
            true,
        ),
        ("gyro bias 0.05 rad/s on z", |d| cols(d, "imu.csv", &["gz"], |x| x + 0.05), "gyro_bias", false),
        // Mistakes beyond the list: the same physics, other units, signs and axes.
        (
            "IMU pitched over (180° about y), magnetometer apart",
            |d| cols(d, "imu.csv", &["gx", "gz", "ax", "az"], |x| -x),
            "gravity_direction",
            false,
        ),
        ("gyro in mrad/s", |d| cols(d, "imu.csv", &["gx", "gy", "gz"], |x| x * 1000.0), "gyro_units", false),
        (
            "gyro in rev/s",
            |d| cols(d, "imu.csv", &["gx", "gy", "gz"], |x| x / std::f64::consts::TAU),
            "gyro_units",
            false,
        ),
        (
            "odometry in cm",
            |d| cols(d, "odometry.csv", &["left", "right"], |x| x * 100.0),
            "odometry_units",
            false,
        ),
        ("left wheel negated", |d| cols(d, "odometry.csv", &["left"], |x| -x), "wheel_sign", false),
        ("right wheel negated", |d| cols(d, "odometry.csv", &["right"], |x| -x), "wheel_sign", false),
        ("gyro bias 0.05 rad/s on x", |d| cols(d, "imu.csv", &["gx"], |x| x + 0.05), "gyro_bias", false),
        (
            "accelerometer bias 0.5 m/s² on x",
            |d| cols(d, "imu.csv", &["ax"], |x| x + 0.5),
            "accel_bias",
            false,
        ),
        (
            "accelerometer bias 0.5 m/s² on y",
            |d| cols(d, "imu.csv", &["ay"], |x| x + 0.5),
            "accel_bias",
            false,
        ),
        (
            "the IMU file stops half way",
            |d| {
                let p = d.join("imu.csv");
                let l: Vec<String> =
                    std::fs::read_to_string(&p).unwrap().lines().map(str::to_owned).collect();
                std::fs::write(&p, l[..l.len() / 2].join("\n") + "\n").unwrap();
            },
            "coverage",
            false,
        ),
        ("landmarks 0.3 s late", |d| cols(d, "landmarks.csv", &["t"], |x| x + 0.3), "clock_offset", true),
        (
            "duplicate IMU stamps",
            |d| {
                let p = d.join("imu.csv");
                let mut l: Vec<String> =
                    std::fs::read_to_string(&p).unwrap().lines().map(str::to_owned).collect();
                let dup = l[100].clone();
                l.insert(100, dup);
                std::fs::write(&p, l.join("\n") + "\n").unwrap();
            },
            "duplicate_stamps",
            false,
        ),
        (
            "an IMU gap of 1 s",
            |d| {
                let p = d.join("imu.csv");
                let mut l: Vec<String> =
                    std::fs::read_to_string(&p).unwrap().lines().map(str::to_owned).collect();
                l.drain(1000..1200);
                std::fs::write(&p, l.join("\n") + "\n").unwrap();
            },
            "gaps",
            false,
        ),
    ]
}

/// The seeds of the sweeps: `LOCFUSE_CHECK_SEEDS` (comma-separated) for a longer sweep by hand,
/// else `default`.
fn seeds(default: &[u64]) -> Vec<u64> {
    std::env::var("LOCFUSE_CHECK_SEEDS").map_or_else(
        |_| default.to_vec(),
        |v| v.split(',').map(|s| s.trim().parse().expect("LOCFUSE_CHECK_SEEDS: integers")).collect(),
    )
}

/// The two mistakes that some 40 s logs do not show significantly (docs/check.md, "Known
/// limits"): where one goes unfound, the check must say why with numbers, not err.
/// - A soft iron on the 30° plane (6 µT of horizontal field): the ellipse's estimate agrees with
///   the injected one (its inverse, at determinant 1) within 4 SE, but no entry lies the 5 SE
///   and 5 % from the identity that a finding needs.
/// - `ax` negated on hills: gravity's leak into `ax` swamps the forward acceleration, whose slope
///   is then not significant (below 5 SE), and gravity's rotation in the body not either.
fn unidentified(sc: Scenario, name: &str, r: &Report) -> bool {
    let sig = |v: &serde_json::Value| {
        v["value"].as_f64().zip(v["se"].as_f64()).is_some_and(|(x, se)| x.abs() > 5.0 * se)
    };
    match (sc, name) {
        (Scenario::Slope30, "soft iron") => {
            let e = &r.estimates["magnetometer.soft_iron_xy"];
            let (Some(v), Some(se)) = (e["value"].as_array(), e["se"].as_array()) else { return false };
            // The injected map [[1.15, 0.05], [0.05, 0.9]]: its inverse at determinant 1.
            let det: f64 = 1.15 * 0.9 - 0.05 * 0.05;
            let truth = [[0.9, -0.05], [-0.05, 1.15]].map(|row| row.map(|x| x / det.sqrt()));
            (0..2).all(|i| {
                (0..2).all(|j| {
                    let (x, s) = (v[i][j].as_f64().unwrap(), se[i][j].as_f64().unwrap());
                    let dev = x - if i == j { 1.0 } else { 0.0 };
                    // Right within its error, and short of a finding's bar (5 SE and 5 %).
                    (x - truth[i][j]).abs() < 4.0 * s && !(dev.abs() > 5.0 * s && dev.abs() > 0.05)
                })
            })
        }
        (Scenario::Hills, "ax negated") => {
            !sig(&r.estimates["accel.forward_slope"]) && !sig(&r.estimates["accel.rotation_slope"])
        }
        _ => false,
    }
}

#[test]
fn every_injected_mistake_is_found_in_every_scenario() {
    let mut missed = Vec::new();
    for (i, sc) in SCENARIOS.into_iter().enumerate() {
        for seed in seeds(&[41, 101, 201]) {
            let clean = sim(sc, 40.0, seed + i as u64, |_| ());
            for (name, inject, expect, full) in mistakes() {
                let dir = copy(clean.path());
                inject(dir.path());
                let r = run(dir.path(), !full);
                if name.starts_with("IMU yawed") && sc != Scenario::Flat {
                    // A proper yaw rotation of the whole IMU keeps gravity, the yaw rate and the
                    // accelerometer/gyro agreement; only the odometry's forward acceleration shows
                    // it, and on slopes gravity's variation hides that (docs/check.md).
                    continue;
                }
                let hit = r.findings.iter().any(|f| {
                f.severity >= Severity::Warning
                    && (f.check == expect
                        || (expect == "accel_axes_or_handedness"
                            && ["accel_axes", "accel_handedness", "gyro_axes"].contains(&f.check.as_str()))
                    // On slopes the forward acceleration is hidden: the odometry is still blamed.
                    || (expect == "odometry_sign_or_yaw_sign"
                        && (f.check == "odometry_sign"
                            || (sc != Scenario::Flat && f.check == "yaw_sign" && f.file.ends_with("odometry.csv")))))
            });
                // The file named, where the mistake is in one file only.
                let file = [
                    ("left wheel negated", "odometry.csv"),
                    ("right wheel negated", "odometry.csv"),
                    ("odometry in cm", "odometry.csv"),
                    ("landmarks 0.3 s late", "landmarks.csv"),
                ]
                .into_iter()
                .find(|(k, _)| name == *k)
                .map_or("", |(_, f)| f);
                let named =
                    file.is_empty() || r.findings.iter().any(|f| f.check == expect && f.file.ends_with(file));
                if !hit && unidentified(sc, name, &r) {
                    continue;
                }
                if !hit || !named {
                    missed.push(format!(
                        "{sc:?} seed {seed} / {name}: expected {expect}, got {:?}",
                        problems(&r)
                    ));
                }
            }
        }
    }
    assert!(missed.is_empty(), "{missed:#?}");
}

#[test]
fn a_late_magnetometer_clock_is_found_where_the_field_has_a_horizontal_part() {
    // On the 30° plane (uphill to the north, 65° dip) only ~6 µT of the field lies in the
    // body's plane: the offset's standard error is 0.1–0.2 s there, so no finding is due; on
    // flat ground and hills it is ~0.02 s (docs/check.md).
    for (i, sc) in SCENARIOS.into_iter().enumerate() {
        let dir = sim(sc, 40.0, 51 + i as u64, |_| ());
        cols(dir.path(), "magnetometer.csv", &["t"], |x| x - 0.3);
        let r = run(dir.path(), false);
        let e = &r.estimates["time_offsets.magnetometer_s"];
        let found = r.findings.iter().any(|f| f.check == "clock_offset");
        if sc == Scenario::Slope30 {
            // Not identifiable there: no value, a standard error above 0.1 s, no finding.
            assert!(e["value"].is_null() && e["se"].as_f64().unwrap() > 0.1 && !found, "{e}");
        } else {
            let (tau, se) = scalar(&r, "time_offsets.magnetometer_s");
            assert!((tau - 0.3).abs() < 4.0 * se, "{sc:?}: {tau} ± {se} vs 0.3");
            assert!(found, "{sc:?}: {tau} ± {se}: {:#?}", problems(&r));
        }
    }
}

#[test]
fn estimates_match_the_simulators_truth_within_their_uncertainty() {
    for (i, sc) in SCENARIOS.into_iter().enumerate() {
        let seed = 61 + i as u64;
        let cfg = SimConfig::new(sc, 40.0);
        let truth = Simulator::new(&cfg, seed).sensor_errors();
        let gyro_scale_z = truth[0].1.z;
        let dir = sim(sc, 40.0, seed, |_| ());
        // Axle width as the gyro sees it: b/(1 + its scale error), configured wrong.
        edit_robot(dir.path(), |s| s.replace("axle_width_m = 0.053", "axle_width_m = 0.07"));
        cols(dir.path(), "odometry.csv", &["right"], |x| x * 1.05);
        cols(dir.path(), "odometry.csv", &["t"], |x| x + 0.3);
        cols(dir.path(), "landmarks.csv", &["t"], |x| x + 0.25);
        rewrite(dir.path(), "magnetometer.csv", None, |_, v| {
            v[1] += 8.0;
            v[2] -= 5.0;
        });
        let r = run(dir.path(), false);
        // The landmarks' clock against the IMU's (with the odometry's offset taken out).
        let (tau, tau_se) = scalar(&r, "time_offsets.landmarks_s");
        assert!((tau + 0.25).abs() < 4.0 * tau_se, "{sc:?} landmark offset {tau} ± {tau_se}");
        let lm = r.findings.iter().any(|f| f.check == "clock_offset" && f.file.ends_with("landmarks.csv"));
        assert!(lm, "{sc:?}: {:#?}", problems(&r));
        let (b, b_se) = scalar(&r, "geometry.axle_width_m");
        let b_true = 0.053 / (1.0 + gyro_scale_z);
        assert!((b - b_true).abs() < 4.0 * b_se, "{sc:?} axle {b} ± {b_se} vs {b_true}");
        let (k, k_se) = scalar(&r, "geometry.right_scale");
        assert!((k - 1.0 / 1.05).abs() < 4.0 * k_se, "{sc:?} right_scale {k} ± {k_se}");
        let (tau, tau_se) = scalar(&r, "time_offsets.odometry_s");
        assert!((tau + 0.3).abs() < 4.0 * tau_se + 0.002, "{sc:?} odometry offset {tau} ± {tau_se}");
        let h = &r.estimates["magnetometer.hard_iron_ut"];
        for (j, want) in [(0, 8.0), (1, -5.0)] {
            let (v, se) = (h["value"][j].as_f64().unwrap(), h["se"][j].as_f64().unwrap());
            // The simulator's scale error (±0.1 %) shifts nothing at the centre.
            assert!((v - want).abs() < 4.0 * se, "{sc:?} hard iron {j}: {v} ± {se} vs {want}");
        }
        let (dip, dip_se) = scalar(&r, "magnetometer.dip_rad");
        assert!((dip - 65f64.to_radians()).abs() < 4.0 * dip_se + 0.005, "{sc:?} dip {dip} ± {dip_se}");
    }
}

#[test]
fn the_gyro_bias_at_rest_matches_the_simulators() {
    for (i, sc) in SCENARIOS.into_iter().enumerate() {
        let seed = 71 + i as u64;
        let rest = |c: &mut SimConfig| c.wheel_speed_rms_m_per_s = 0.0;
        let mut cfg = SimConfig::new(sc, 30.0);
        rest(&mut cfg);
        let simulator = Simulator::new(&cfg, seed);
        let bias = simulator.sensor_errors()[0].0;
        // At rest the field in the body is constant: its norm as the magnetometer, with its
        // per-axis scale errors, reads it.
        let field =
            simulator.initial_truth().field_ut.component_mul(&simulator.sensor_errors()[2].1.add_scalar(1.0));
        let dir = sim(sc, 30.0, seed, rest);
        let r = run(dir.path(), false);
        assert!(problems(&r).is_empty(), "{:#?}", problems(&r));
        let e = &r.estimates["gyro.bias_at_rest_rad_per_s"];
        for j in 0..3 {
            let (v, se) = (e["value"][j].as_f64().unwrap(), e["se"][j].as_f64().unwrap());
            assert!((v - bias[j]).abs() < 4.0 * se, "{sc:?} axis {j}: {v} ± {se} vs {}", bias[j]);
        }
        let (n, n_se) = scalar(&r, "magnetometer.norm_ut");
        assert!((n - field.norm()).abs() < 4.0 * n_se, "{sc:?} norm {n} ± {n_se} vs {}", field.norm());
        // A bias well above the configured RMS is a finding, and its suggestion fixes it.
        cols(dir.path(), "imu.csv", &["gx"], |x| x + 0.02);
        let r = run(dir.path(), false);
        assert!(r.findings.iter().any(|f| f.check == "gyro_bias"), "{:#?}", problems(&r));
        apply_suggestion(dir.path(), &r);
        let r = run(dir.path(), false);
        assert!(problems(&r).is_empty(), "after the suggestion: {:#?}", problems(&r));
    }
}

/// Merge the `--suggest` keys into the log's robot.toml.
fn apply_suggestion(dir: &Path, r: &Report) {
    let p = dir.join("robot.toml");
    let mut doc: toml::Table = std::fs::read_to_string(&p).unwrap().parse().unwrap();
    let frag: toml::Table = r.suggested_toml().parse().unwrap();
    for (section, keys) in frag {
        let t = doc.entry(section).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        for (k, v) in keys.as_table().unwrap() {
            t.as_table_mut().unwrap().insert(k.clone(), v.clone());
        }
    }
    std::fs::write(&p, toml::to_string(&doc).unwrap()).unwrap();
}

#[test]
fn the_suggested_robot_toml_fixes_the_calibration_findings() {
    for (i, sc) in SCENARIOS.into_iter().enumerate() {
        let dir = sim(sc, 40.0, 81 + i as u64, |_| ());
        edit_robot(dir.path(), |s| s.replace("axle_width_m = 0.053", "axle_width_m = 0.07"));
        cols(dir.path(), "odometry.csv", &["right"], |x| x * 1.05);
        cols(dir.path(), "odometry.csv", &["t"], |x| x + 0.3);
        cols(dir.path(), "landmarks.csv", &["t"], |x| x - 0.2);
        rewrite(dir.path(), "magnetometer.csv", None, |_, v| {
            v[1] += 8.0;
            v[2] -= 5.0;
        });
        let r = run(dir.path(), false);
        assert!(r.suggested_toml().contains("landmarks_s"), "{sc:?}: {}", r.suggested_toml());
        let found: Vec<&str> = r.findings.iter().map(|f| f.check.as_str()).collect();
        for c in ["axle_width", "wheel_ratio", "clock_offset", "magnetometer_iron"] {
            assert!(found.contains(&c), "{sc:?}: {c} missing from {found:?}");
        }
        apply_suggestion(dir.path(), &r);
        let r = run(dir.path(), false);
        assert!(problems(&r).is_empty(), "{sc:?} after the suggestion: {:#?}", problems(&r));
    }
}

#[test]
fn an_imu_turned_over_is_told_from_a_mirror_and_its_mount_fixes_it() {
    // On level ground the forward (`ax ≈ v̇`) and lateral (`ay ≈ v·ω`) accelerations tell a
    // roll from a pitch; the magnetometer tells whether it sits in the IMU.
    let clean = sim(Scenario::Flat, 30.0, 111, |_| ());
    // (what, the mistake, the [imu_mount] key due, whether [magnetometer_mount] is due too)
    let cases: [Mistake; 3] = [
        (
            "rolled over, magnetometer in the IMU",
            |d| {
                cols(d, "imu.csv", &["gy", "gz", "ay", "az"], |x| -x);
                cols(d, "magnetometer.csv", &["my", "mz"], |x| -x);
            },
            "roll_rad",
            false,
        ),
        (
            "pitched over, magnetometer apart",
            |d| cols(d, "imu.csv", &["gx", "gz", "ax", "az"], |x| -x),
            "pitch_rad",
            true,
        ),
        ("az alone negated", |d| cols(d, "imu.csv", &["az"], |x| -x), "", false),
    ];
    for (name, inject, key, also) in cases {
        let dir = copy(clean.path());
        inject(dir.path());
        let r = run(dir.path(), false);
        let f = r
            .findings
            .iter()
            .find(|f| f.check == "gravity_direction")
            .unwrap_or_else(|| panic!("{name}: {:#?}", problems(&r)));
        assert_eq!(f.severity, Severity::Error, "{name}");
        let mount = r.suggest.get("imu_mount");
        if key.is_empty() {
            // A mirror is no rotation: no mount to suggest, the column to negate.
            assert!(
                mount.is_none() && f.suggestion.contains("negate the column az"),
                "{name}: {}",
                f.suggestion
            );
            continue;
        }
        assert!(mount.is_some_and(|m| m.contains_key(key)), "{name}: {}", r.suggested_toml());
        assert_eq!(r.suggest.contains_key("magnetometer_mount"), also, "{name}: {}", r.suggested_toml());
        apply_suggestion(dir.path(), &r);
        let r = run(dir.path(), false);
        assert!(problems(&r).is_empty(), "{name} after the suggestion: {:#?}", problems(&r));
    }
}

#[test]
fn fuse_applies_the_calibration_keys() {
    let clean = sim(Scenario::Hills, 10.0, 91, |_| ());
    let fused = |dir: &Path| -> Vec<Vec<f64>> {
        let o = locfuse(&["fuse", dir.to_str().unwrap(), "--no-check"], None);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
            .collect()
    };
    let want = fused(clean.path());
    let close = |got: &[Vec<f64>], what: &str| {
        assert_eq!(got.len(), want.len(), "{what}");
        let worst = got
            .iter()
            .zip(&want)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{what}: differs by {worst}");
    };
    // A late odometry clock, undone by [time_offsets].
    let d = copy(clean.path());
    cols(d.path(), "odometry.csv", &["t"], |x| x + 0.25);
    edit_robot(d.path(), |s| s + "\n[time_offsets]\nodometry_s = -0.25\n");
    close(&fused(d.path()), "time_offsets");
    // Late landmark fixes, undone by [time_offsets] landmarks_s.
    let d = copy(clean.path());
    cols(d.path(), "landmarks.csv", &["t"], |x| x + 0.25);
    edit_robot(d.path(), |s| s + "\n[time_offsets]\nlandmarks_s = -0.25\n");
    close(&fused(d.path()), "time_offsets landmarks_s");
    // Hard and soft iron, undone by [magnetometer].
    let d = copy(clean.path());
    rewrite(d.path(), "magnetometer.csv", None, |_, v| {
        for x in &mut v[1..4] {
            *x = 2.0 * *x + 3.0;
        }
    });
    edit_robot(d.path(), |s| {
        s.replace(
            "field_ut = 49.0",
            "field_ut = 49.0\nhard_iron_ut = [3.0, 3.0, 3.0]\nsoft_iron = [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.5]]",
        )
    });
    close(&fused(d.path()), "hard and soft iron");
    // A larger right wheel, undone by right_scale.
    let d = copy(clean.path());
    cols(d.path(), "odometry.csv", &["right"], |x| x * 1.25);
    edit_robot(d.path(), |s| s.replace("relative_error =", "right_scale = 0.8\nrelative_error ="));
    close(&fused(d.path()), "right_scale");
    // Encoder counts with a radius per wheel.
    let d = copy(clean.path());
    let step = std::f64::consts::TAU * 0.0205 / 1000.0;
    // The simulator's distances are whole counts; the reader takes only whole counts.
    rewrite(d.path(), "odometry.csv", Some("t,ticks_left,ticks_right"), |_, v| {
        v[1] = (v[1] / step).round();
        v[2] = (v[2] / (step * 0.5)).round();
    });
    edit_robot(d.path(), |s| {
        s.replace("ticks_per_turn =", "wheel_radius_right_m = 0.01025\nticks_per_turn =")
    });
    close(&fused(d.path()), "wheel radii");
}

#[test]
fn the_command_exits_0_2_or_1_and_prints_valid_json() {
    let dir = sim(Scenario::Flat, 30.0, 101, |_| ());
    let d = dir.path().to_str().unwrap();
    let o = locfuse(&["check", d, "--json"], None);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["findings"].is_array() && v["estimates"].is_object());
    cols(dir.path(), "imu.csv", &["gz"], |x| -x);
    let o = locfuse(&["check", d, "--json", "--suggest"], None);
    assert_eq!(o.status.code(), Some(2));
    let text = String::from_utf8(o.stdout).unwrap();
    let json_part = text.split("\n# --suggest").next().unwrap();
    let v: serde_json::Value = serde_json::from_str(json_part).unwrap();
    let f = &v["findings"][0];
    for k in ["check", "severity", "file", "message", "evidence", "suggestion"] {
        assert!(!f[k].is_null(), "{k}: {f}");
    }
    assert!(f["file"].as_str().unwrap().ends_with("imu.csv"), "{f}");
    // fuse warns, --no-check silences.
    let o = locfuse(&["fuse", d, "--out", &format!("{d}/est.csv")], None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.contains("check [yaw_sign]"), "{err}");
    let o = locfuse(&["fuse", d, "--no-check", "--out", &format!("{d}/est2.csv")], None);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("check ["));
    // Unreadable input: exit 1 with the file and line.
    std::fs::write(dir.path().join("imu.csv"), "t,gx,gy,gz,ax,ay,az\n0,1,2\n").unwrap();
    let o = locfuse(&["check", d], None);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("imu.csv:2") && !err.contains("panicked"), "{err}");
}

#[test]
fn the_shipped_broad_recordings_check_without_convention_errors() {
    // Real IMU data (no odometry): gravity and units must pass; the board rests and rotates by
    // hand, so only the checks that need no odometry run.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/broad");
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if !p.is_dir() {
            continue;
        }
        let r = check(&p, &Options { robot: Some(dir.join("robot.toml")), max_seconds: None, quick: false })
            .unwrap();
        let errors: Vec<String> =
            r.findings.iter().filter(|f| f.severity == Severity::Error).map(|f| f.message.clone()).collect();
        assert!(errors.is_empty(), "{}: {errors:#?}", p.display());
    }
}

/// Replace field `col` (0: `t`) of data row `row` (0: the first after the header) of `file`.
fn set_field(dir: &Path, file: &str, row: usize, col: usize, text: &str) {
    let p = dir.join(file);
    let mut lines: Vec<String> = std::fs::read_to_string(&p).unwrap().lines().map(str::to_owned).collect();
    let mut fields: Vec<String> = lines[row + 1].split(',').map(str::to_owned).collect();
    text.clone_into(&mut fields[col]);
    lines[row + 1] = fields.join(",");
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
}

/// A few samples beyond the physical limits (a corrupted line) are named with their line and
/// column, and held, so the other checks see the log as it is: without the hold, az = 1e308 in
/// one of 6 000 samples makes the mean specific force point up (`gravity_direction`), and the
/// estimates move with it. Where more are beyond a limit (2 %, or every sample: a unit), they
/// are still named, but not held, and a unit is the likely cause.
#[test]
fn samples_beyond_the_physical_limits_are_named_and_do_not_mislead_the_other_checks() {
    let clean = sim(Scenario::Flat, 30.0, 61, |_| ());
    let dir = copy(clean.path());
    // Rows 0 and 1 (no sample before them), 2 500 and 2 501 (one after the other).
    for (row, col, text) in [(0, 6, "1e308"), (1, 1, "-1e9"), (2500, 6, "1e308"), (2501, 4, "-2000")] {
        set_field(dir.path(), "imu.csv", row, col, text);
    }
    set_field(dir.path(), "magnetometer.csv", 100, 2, "6000");
    let r = run(dir.path(), false);
    let p = problems(&r);
    assert_eq!(p.len(), 2, "{p:#?}");
    let imu = r.findings.iter().find(|f| f.check == "physical_limit" && f.file.ends_with("imu.csv")).unwrap();
    assert_eq!(imu.severity, Severity::Error);
    assert!(imu.message.starts_with("4 of 6001 samples"), "{}", imu.message);
    assert!(imu.message.contains("line 2: az = 1e308 m/s², beyond ±980.665 m/s²"), "{}", imu.message);
    let mag = r
        .findings
        .iter()
        .find(|f| f.check == "physical_limit" && f.file.ends_with("magnetometer.csv"))
        .unwrap();
    assert!(mag.message.contains("line 102: my = 6000 µT"), "{}", mag.message);
    // The estimates of the log as read, against the clean log's: four held samples of 6 001.
    let base = run(clean.path(), false);
    let (a, b) =
        (&r.estimates["accel.mean_m_per_s2"]["value"], &base.estimates["accel.mean_m_per_s2"]["value"]);
    for k in 0..3 {
        let (x, y) = (a[k].as_f64().unwrap(), b[k].as_f64().unwrap());
        assert!((x - y).abs() < 0.01, "the mean specific force [{k}]: {x} against {y} m/s²");
    }
    for name in ["accel.lateral_slope_gyro", "gyro.turn_slope", "gyro.bias_z_from_turns_rad_per_s"] {
        let ((x, se), (y, _)) = (scalar(&r, name), scalar(&base, name));
        assert!((x - y).abs() < 0.5 * se, "{name}: {x} against {y} (SE {se})");
    }
    assert_eq!(imu.evidence["held"], true);
    // 2 % of the rows beyond: named, not held, so the mean is theirs.
    let many = copy(clean.path());
    for row in (0..120).map(|k| 40 + 50 * k) {
        set_field(many.path(), "imu.csv", row, 6, "1e308");
    }
    let r = run(many.path(), false);
    let f = r.findings.iter().find(|f| f.check == "physical_limit").expect("a physical_limit finding");
    assert!(f.message.starts_with("120 of 6001 samples"), "{}", f.message);
    assert!(f.message.contains("too many to be glitches"), "{}", f.message);
    assert_eq!(f.evidence["held"], false);
    // The magnetometer in nT: every sample is beyond 5 000 µT; named, not held, and the unit
    // found.
    let nt = copy(clean.path());
    cols(nt.path(), "magnetometer.csv", &["mx", "my", "mz"], |x| x * 1000.0);
    let r = run(nt.path(), false);
    let f = r.findings.iter().find(|f| f.check == "physical_limit").expect("a physical_limit finding");
    assert_eq!(f.evidence["held"], false, "{}", f.message);
    assert!(r.findings.iter().any(|f| f.check == "magnetometer_units"), "{:#?}", problems(&r));
}

/// A yaw gyro that does not see the turns is an error: `gz` replaced by noise passed with exit
/// 0 (fuse's heading then 93° off), and a gyro of zeros gave only a made-up clock offset of the
/// magnetometer (−1.999 ± 0.004 s, the edge of a flat search).
#[test]
fn a_gyro_that_does_not_see_the_turns_is_named() {
    let clean = sim(Scenario::Flat, 40.0, 1, |_| ());
    assert!(problems(&run(clean.path(), false)).is_empty(), "{:#?}", problems(&run(clean.path(), false)));
    let noise = copy(clean.path());
    // A deterministic noise of σ ≈ 0.012 rad/s (a uniform spread of ±0.0208).
    let state = std::cell::Cell::new(12_345_u64);
    cols(noise.path(), "imu.csv", &["gz"], |_| {
        let x = state.get().wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        state.set(x);
        ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.0416
    });
    let zeros = copy(clean.path());
    cols(zeros.path(), "imu.csv", &["gx", "gy", "gz"], |_| 0.0);
    for (dir, what) in [(&noise, "noise"), (&zeros, "zeros")] {
        let r = run(dir.path(), false);
        let f = r.findings.iter().find(|f| f.check == "gyro_sees_no_turns");
        let f = f.unwrap_or_else(|| panic!("{what}: {:#?}", problems(&r)));
        assert_eq!(f.severity, Severity::Error, "{what}");
        assert!(f.message.contains("no gyro column follows it"), "{what}: {}", f.message);
        assert!(!r.findings.iter().any(|f| f.check == "clock_offset"), "{what}: {:#?}", problems(&r));
    }
    // A dead odometer (both distances constant) while the robot turns: "at rest" by the
    // wheels, the gyro's turns were taken for a bias (a z bias of −0.117 rad/s suggested).
    let dead = copy(clean.path());
    cols(dead.path(), "odometry.csv", &["left", "right"], |_| 0.0);
    let r = run(dead.path(), false);
    assert!(r.findings.iter().any(|f| f.check == "moving_at_rest"), "{:#?}", problems(&r));
    assert!(!r.findings.iter().any(|f| f.check == "gyro_bias"), "{:#?}", problems(&r));
}

/// Fixes in another frame than the map's NED are named: their heading negated, or x and y
/// swapped (the position RMSE of fuse went from 1 mm to 42 mm), passed with exit 0.
#[test]
fn fixes_in_another_frame_are_named() {
    for scenario in [Scenario::Flat, Scenario::Hills] {
        let clean = sim(scenario, 40.0, 1, |_| ());
        let r = run(clean.path(), false);
        assert!(!r.findings.iter().any(|f| f.check == "landmark_frame"), "{scenario:?}: {:#?}", problems(&r));
        let c = &r.estimates["landmarks.frame"];
        assert!(c["axial_coherence"].as_f64().unwrap() > 0.7, "{scenario:?}: {c}");
        assert!((c["heading_slope"].as_f64().unwrap() - 1.0).abs() < 0.1, "{scenario:?}: {c}");
        let negated = copy(clean.path());
        cols(negated.path(), "landmarks.csv", &["yaw"], |x| -x);
        let swapped = copy(clean.path());
        rewrite(swapped.path(), "landmarks.csv", None, |_, v| v.swap(1, 2));
        for (dir, what) in [(negated, "yaw negated"), (swapped, "x and y swapped")] {
            let r = run(dir.path(), false);
            let f = r.findings.iter().find(|f| f.check == "landmark_frame");
            let f = f.unwrap_or_else(|| {
                panic!("{scenario:?} {what}: {:#?} {}", problems(&r), r.estimates["landmarks.frame"])
            });
            assert_eq!(f.severity, Severity::Error);
            assert!(f.file.ends_with("landmarks.csv"), "{}", f.file);
        }
    }
}

/// Stamp mistakes and truncation are named on the file that has them: an IMU in ms named the
/// odometry and the magnetometer too (their spans against the IMU's), an IMU cut to 25 samples
/// the same, and one of 19 samples passed with exit 0.
#[test]
fn stamp_and_span_findings_name_the_file_at_fault() {
    let clean = sim(Scenario::Flat, 40.0, 1, |_| ());
    let ms = copy(clean.path());
    cols(ms.path(), "imu.csv", &["t"], |x| x * 1000.0);
    let cut = |rows: usize| {
        let dir = copy(clean.path());
        let text = std::fs::read_to_string(dir.path().join("imu.csv")).unwrap();
        let kept: Vec<&str> = text.lines().take(rows + 1).collect();
        std::fs::write(dir.path().join("imu.csv"), kept.join("\n") + "\n").unwrap();
        dir
    };
    // Two files only, one cut short: which is wrong cannot be told; both are named, in one
    // finding (the complete odometry was blamed).
    let two = cut(25);
    std::fs::remove_file(two.path().join("magnetometer.csv")).unwrap();
    edit_robot(two.path(), |t| {
        let start = t.find("[magnetometer]").unwrap();
        let end = t[start + 1..].find("\n[").map_or(t.len(), |e| start + 1 + e + 1);
        format!("{}{}", &t[..start], &t[end..])
    });
    let r = run(two.path(), false);
    let f: Vec<_> = r.findings.iter().filter(|f| f.check == "stamp_units").collect();
    assert_eq!(f.len(), 1, "{:#?}", problems(&r));
    assert!(f[0].message.contains("imu.csv") && f[0].message.contains("odometry.csv"), "{}", f[0].message);
    for (dir, what) in [(ms, "in ms"), (cut(25), "25 samples"), (cut(19), "19 samples")] {
        let r = run(dir.path(), false);
        let named: Vec<&str> = r
            .findings
            .iter()
            .filter(|f| f.check == "stamp_units" || f.check == "coverage")
            .map(|f| f.file.as_str())
            .collect();
        assert!(!named.is_empty(), "{what}: {:#?}", problems(&r));
        assert!(named.iter().all(|f| f.ends_with("imu.csv")), "{what}: {named:?} {:#?}", problems(&r));
        assert!(r.findings.iter().any(|f| f.severity == Severity::Error), "{what}: {:#?}", problems(&r));
    }
}

/// A section that fuse requires for a file present is required by check too, in fuse's words:
/// without `[robot]` the wheels' distances were checked as they stood (a wrong `turn_scale`
/// error, exit 2), without `[gyro]` the log passed (exit 0).
#[test]
fn check_requires_the_sections_fuse_requires() {
    let clean = sim(Scenario::Flat, 10.0, 62, |_| ());
    let robot = std::fs::read_to_string(clean.path().join("robot.toml")).unwrap();
    for (section, file) in
        [("robot", "odometry.csv"), ("gyro", "imu.csv"), ("magnetometer", "magnetometer.csv")]
    {
        let dir = copy(clean.path());
        let start = robot.find(&format!("[{section}]\n")).unwrap();
        let end = robot[start + 1..].find("\n[").map_or(robot.len(), |e| start + 1 + e + 1);
        std::fs::write(dir.path().join("robot.toml"), format!("{}{}", &robot[..start], &robot[end..]))
            .unwrap();
        let e = check(dir.path(), &Options { robot: None, max_seconds: None, quick: false }).unwrap_err();
        let want = format!("section [{section}] is required because {file} is present");
        assert!(e.to_string().contains(&want), "{section}: {e}");
    }
}

/// Odometry and landmark fixes are held to their limits too: one distance of 1e300 m made the
/// wheels' speed 1e301 m/s in the report and silenced every check of the gyro against the
/// wheels (a negated `gz` then passed with exit 0); a fix's heading in degrees passed, where
/// `fuse` refuses the file.
#[test]
fn odometry_and_fixes_beyond_their_limits_are_named_and_held() {
    let clean = sim(Scenario::Flat, 30.0, 61, |_| ());
    let base = run(clean.path(), false);
    let dir = copy(clean.path());
    set_field(dir.path(), "odometry.csv", 300, 1, "1e300");
    let r = run(dir.path(), false);
    let p = problems(&r);
    assert_eq!(p.len(), 1, "{p:#?}");
    let f = r.findings.iter().find(|f| f.check == "physical_limit").expect("a physical_limit finding");
    assert!(f.file.ends_with("odometry.csv"), "{}", f.file);
    assert!(f.message.contains("line 302: left = 1e300 m, beyond ±1000000000 m"), "{}", f.message);
    assert!(f.message.contains("fuse rejects each as an encoder glitch"), "{}", f.message);
    // (A cumulative distance held at the sample before it doubles the next increment: within
    // two standard errors of the clean log's, where the glitch made them absurd.)
    for name in ["gyro.turn_slope", "gyro.bias_z_from_turns_rad_per_s"] {
        let ((x, se), (y, _)) = (scalar(&r, name), scalar(&base, name));
        assert!((x - y).abs() < 2.0 * se, "{name}: {x} against {y} (SE {se})");
    }
    // With gz negated beside the glitch, the gyro's sign is still found.
    let neg = copy(dir.path());
    cols(neg.path(), "imu.csv", &["gz"], |x| -x);
    let p = problems(&run(neg.path(), false));
    assert!(p.iter().any(|f| f.starts_with("yaw_sign")), "{p:#?}");
    // A fix's heading in degrees: beyond ±100 rad where it turns past 100°.
    let deg = copy(clean.path());
    cols(deg.path(), "landmarks.csv", &["yaw"], f64::to_degrees);
    let r = run(deg.path(), false);
    let f = r.findings.iter().find(|f| f.check == "physical_limit").expect("a physical_limit finding");
    assert!(f.file.ends_with("landmarks.csv") && f.message.contains("rad, beyond ±100 rad"), "{}", f.message);
    assert!(f.message.contains("fuse refuses the file at the first"), "{}", f.message);
    // A fix beyond the stream's plausible world (10⁷ m): fuse rejects the sample, not the file.
    let far = copy(clean.path());
    set_field(far.path(), "landmarks.csv", 3, 1, "5e7");
    let r = run(far.path(), false);
    let f = r.findings.iter().find(|f| f.check == "physical_limit").expect("a physical_limit finding");
    assert!(f.message.contains("x = 50000000 m, beyond ±10000000 m"), "{}", f.message);
    assert!(f.message.contains("fuse rejects each as outside the plausible world"), "{}", f.message);
}

/// Two mistakes in one log (flat ground and hills, 40 s): `check` undoes a mistake whose
/// correction is certain and checks again, so both are named, or, where two mistakes leave two
/// rotation sensors against two, the finding says that it takes two and names both pairs. Every
/// pair of fifteen mistakes of different kinds (docs/check.md lists the outcomes):
/// - both found, each by its own check;
/// - the yaw sign against the odometry with the magnetometer or `ay` mirrored beside it:
///   `yaw_sign` naming the two pairs of mistakes (on hills: `yaw_sign` naming no culprit);
/// - `gz` and the wheels, or the magnetometer and `ay`: `magnetometer_handedness` naming both
///   pairs (on hills: as a mirrored magnetometer);
/// - `az` negated with the wheels swapped: the IMU upside down (the one mistake that reads the
///   same: a mount);
/// - `gz` and `az` on hills, where gravity's leak hides the accelerations that would tell a
///   rotation from two mirrors: `gravity_direction` alone.
#[test]
fn two_mistakes_at_once_are_both_named() {
    let names = [
        "gz negated",
        "az = +9.81 at rest",
        "wheels swapped",
        "gyro in °/s",
        "accelerometer in g",
        "magnetometer in gauss",
        "magnetometer y mirrored",
        "odometry stamps 0.3 s late",
        "right wheel 5 % larger",
        "hard iron [8, −5, 3] µT",
        "gyro bias 0.05 rad/s on z",
        "ay negated",
        "tick counts under a distance header",
        "field_ut 60 instead of 49",
        "axle width 0.07 m instead of 0.053",
    ];
    let all = mistakes();
    let pick: Vec<&Mistake> = names.iter().map(|n| all.iter().find(|m| m.0 == *n).unwrap()).collect();
    let pair = |a: &str, b: &str, x: &str, y: &str| (a == x && b == y) || (a == y && b == x);
    let mut wrong = Vec::new();
    for sc in [Scenario::Flat, Scenario::Hills] {
        let clean = sim(sc, 40.0, 41, |_| ());
        for (i, a) in pick.iter().enumerate() {
            for b in &pick[i + 1..] {
                // The bias is written in the file's unit: after the gyro's °/s it is 0.05 °/s.
                if pair(a.0, b.0, "gyro in °/s", "gyro bias 0.05 rad/s on z") {
                    continue;
                }
                let dir = copy(clean.path());
                (a.1)(dir.path());
                (b.1)(dir.path());
                let r = run(dir.path(), false);
                let found = |check: &str| {
                    r.findings.iter().any(|f| {
                        f.severity >= Severity::Warning
                            && (f.check == check
                                || (check == "accel_axes_or_handedness" && f.check.starts_with("accel_")))
                    })
                };
                let says = |check: &str, words: &str| {
                    r.findings.iter().any(|f| f.check == check && f.message.contains(words))
                };
                let signs = ["gz negated", "wheels swapped"];
                let mirrors = ["magnetometer y mirrored", "ay negated"];
                // On hills gravity's leak hides the centripetal term: the yaw sign is then found
                // with no culprit, and two mistakes that leave the gyro and the odometry agreeing
                // read as a mirrored magnetometer (docs/check.md, "Known limits").
                let flat = sc == Scenario::Flat;
                let ok = if signs.iter().any(|s| *s == a.0 || *s == b.0)
                    && mirrors.iter().any(|m| *m == a.0 || *m == b.0)
                {
                    if flat { says("yaw_sign", "two mistakes") } else { found("yaw_sign") }
                } else if pair(a.0, b.0, signs[0], signs[1]) || pair(a.0, b.0, mirrors[0], mirrors[1]) {
                    if flat {
                        says("magnetometer_handedness", "two mistakes")
                    } else {
                        found("magnetometer_handedness")
                    }
                } else if pair(a.0, b.0, "az = +9.81 at rest", "wheels swapped") {
                    says("gravity_direction", "upside down")
                } else if sc == Scenario::Hills && pair(a.0, b.0, "gz negated", "az = +9.81 at rest") {
                    found("gravity_direction")
                } else {
                    found(a.2) && found(b.2)
                };
                if !ok {
                    wrong.push(format!("{sc:?}: {} + {}: {:#?}", a.0, b.0, problems(&r)));
                }
            }
        }
    }
    assert!(wrong.is_empty(), "{} pairs: {wrong:#?}", wrong.len());
}

/// A magnetometer turned through every direction (the robot turned over by hand, a hand-held
/// IMU): `check` fits the 3-D ellipsoid, and finds the hard iron's z and a full soft iron that a
/// ground robot's turns cannot show. Its suggestion, merged into `robot.toml`, leaves no iron.
#[test]
fn a_field_turned_through_every_direction_gives_the_3d_iron() {
    use nalgebra::{Matrix3, UnitQuaternion, Vector3};
    let dir = sim(Scenario::Flat, 40.0, 81, |_| ());
    let h = Vector3::new(6.0, -4.0, 12.0);
    let a = Matrix3::new(1.12, 0.04, 0.03, 0.04, 0.93, -0.02, 0.03, -0.02, 1.0);
    // 49 µT dipping 65° (the simulator's field), seen by a body tumbling about three axes.
    let dip = 65f64.to_radians();
    let m_w = Vector3::new(dip.cos(), 0.0, dip.sin()) * 49.0;
    rewrite(dir.path(), "magnetometer.csv", None, |_, v| {
        let t = v[0];
        let q = UnitQuaternion::from_euler_angles(0.9 * t, 0.37 * t, 0.61 * t);
        // Noise of 1.5 µT RMS per axis (uniform), deterministic in the stamp: splitmix64 of its
        // bits and the axis.
        let n = |axis: u64| {
            let mut z = t.to_bits().wrapping_add(axis.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1.5 * 12f64.sqrt()
        };
        let b = a * q.inverse_transform_vector(&m_w) + h + Vector3::new(n(1), n(2), n(3));
        v[1..4].copy_from_slice(b.as_slice());
    });
    let r = run(dir.path(), false);
    let e = &r.estimates["magnetometer.hard_iron_ut"];
    assert_eq!(e["method"], "ellipsoid (3-D)", "{e}");
    for i in 0..3 {
        let (v, se) = (e["value"][i].as_f64().unwrap(), e["se"][i].as_f64().unwrap());
        assert!((v - h[i]).abs() < 4.0 * se, "axis {i}: {v} ± {se} against {}", h[i]);
    }
    let s = &r.estimates["magnetometer.soft_iron"];
    let truth = a.try_inverse().unwrap() * a.determinant().cbrt();
    for i in 0..3 {
        for j in 0..3 {
            let (v, se) = (s["value"][i][j].as_f64().unwrap(), s["se"][i][j].as_f64().unwrap());
            assert!(
                (v - truth[(i, j)]).abs() < 4.0 * se,
                "S[{i}][{j}]: {v} ± {se} against {}",
                truth[(i, j)]
            );
        }
    }
    let iron = r.findings.iter().find(|f| f.check == "magnetometer_iron").expect("a finding");
    assert!(iron.suggestion.contains("soft_iron"), "{}", iron.suggestion);
    // The suggestion applied: the field is a sphere at the origin.
    apply_suggestion(dir.path(), &r);
    let again = run(dir.path(), false);
    let e = &again.estimates["magnetometer.hard_iron_ut"];
    for i in 0..3 {
        let (v, se) = (e["value"][i].as_f64().unwrap(), e["se"][i].as_f64().unwrap());
        assert!(v.abs() < 4.0 * se, "hard iron left on axis {i}: {e}");
    }
    assert!(!again.findings.iter().any(|f| f.check == "magnetometer_iron"), "{:#?}", problems(&again));
}

/// The quick checks' window (`max_seconds`, `fuse`'s pre-check) runs from each file's own first
/// stamp, whatever `[time_offsets]` adds: with the same offset on every file the report is the
/// one of the log without. The window was measured from the first stamp plus the offset, so
/// −100 s read one sample of each file and +100 s read all of them.
#[test]
fn the_quick_window_starts_at_each_files_first_stamp_whatever_its_offset() {
    let clean = sim(Scenario::Flat, 40.0, 71, |_| ());
    let opts = Options { robot: None, max_seconds: Some(20.0), quick: true };
    let base = check(clean.path(), &opts).unwrap();
    let mean = |r: &Report| -> Vec<f64> {
        let v = &r.estimates["accel.mean_m_per_s2"]["value"];
        (0..3).map(|k| v[k].as_f64().unwrap()).collect()
    };
    for off in [-100.0, 100.0] {
        let d = copy(clean.path());
        edit_robot(d.path(), |s| {
            s + &format!(
                "\n[time_offsets]\nodometry_s = {off}\nimu_s = {off}\nmagnetometer_s = {off}\nlandmarks_s = {off}\n"
            )
        });
        let r = check(d.path(), &opts).unwrap();
        assert_eq!(problems(&r), problems(&base), "offset {off} s");
        let (a, b) = (mean(&r), mean(&base));
        for k in 0..3 {
            assert!(
                (a[k] - b[k]).abs() < 1e-9,
                "offset {off} s, mean specific force [{k}]: {} against {}",
                a[k],
                b[k]
            );
        }
    }
}
