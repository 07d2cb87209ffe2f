//! `locfuse fuse` and `locfuse eval` on simulated logs, and on bad input.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use serde_json::Value;

use crate::util::{fails, locfuse, ok, simulated_log};

fn p(path: &Path) -> &str {
    path.to_str().expect("UTF-8 path")
}

fn eval_json(truth: &Path, est: &Path) -> Value {
    serde_json::from_str(&ok(&["eval", "--truth", p(truth), "--estimate", p(est), "--json"])).expect("JSON")
}

#[test]
fn both_methods_fuse_a_simulated_log_and_eval_reports_small_errors() {
    let dir = simulated_log("20", &[]);
    let d = dir.path();
    let truth = d.join("ground_truth.csv");
    let imu_rows = fs::read_to_string(d.join("imu.csv")).unwrap().lines().count() - 1;
    for method in ["mse", "mse-paper", "ekf"] {
        let est = d.join(format!("{method}.csv"));
        ok(&["fuse", p(d), "--method", method, "--out", p(&est)]);
        let text = fs::read_to_string(&est).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("t,x,y,z,roll,pitch,yaw,mse_x,mse_y,mse_z,mse_roll,mse_pitch,mse_yaw"));
        assert_eq!(lines.count(), imu_rows, "{method}: one row per IMU sample");
        let m = eval_json(&truth, &est);
        assert_eq!(m["samples"].as_u64(), Some(u64::try_from(imu_rows).unwrap()));
        let xyz = m["rmse_xyz_m"].as_f64().unwrap();
        let yaw = m["rmse_yaw_rad"].as_f64().unwrap();
        assert!(xyz < 0.02 && yaw < 0.05, "{method}: {m}");
        for k in
            ["total_rmse_rad", "heading_rmse_rad", "inclination_rmse_rad", "rmse_roll_rad", "rmse_pitch_rad"]
        {
            assert!(m[k].as_f64().unwrap() < 0.05, "{method} {k}: {m}");
        }
        // The total orientation error bounds its parts.
        let tot = m["total_rmse_rad"].as_f64().unwrap();
        assert!(
            tot + 1e-12 >= m["heading_rmse_rad"].as_f64().unwrap()
                && tot + 1e-12 >= m["inclination_rmse_rad"].as_f64().unwrap()
        );
    }
}

#[test]
fn tum_output_gives_the_same_position_rmse() {
    let dir = simulated_log("10", &[]);
    let d = dir.path();
    let (csv, tum, truth_tum) = (d.join("e.csv"), d.join("e.tum"), d.join("t.tum"));
    ok(&["fuse", p(d), "--out", p(&csv)]);
    ok(&["fuse", p(d), "--format", "tum", "--out", p(&tum)]);
    ok(&["to-tum", p(&d.join("ground_truth.csv")), "--out", p(&truth_tum)]);
    let a = eval_json(&d.join("ground_truth.csv"), &csv);
    let b = eval_json(&truth_tum, &tum);
    let (x, y) = (a["rmse_xyz_m"].as_f64().unwrap(), b["rmse_xyz_m"].as_f64().unwrap());
    assert!((x - y).abs() < 1e-9 * x.max(1e-9), "{x} vs {y}");
    let (x, y) = (a["total_rmse_rad"].as_f64().unwrap(), b["total_rmse_rad"].as_f64().unwrap());
    assert!((x - y).abs() < 1e-9, "{x} vs {y}");
    let first = fs::read_to_string(&tum).unwrap();
    assert_eq!(first.lines().next().unwrap().split(' ').count(), 8);
}

#[test]
fn without_odometry_only_the_attitude_is_estimated() {
    let dir = simulated_log("10", &[]);
    let d = dir.path();
    let est = d.join("att.csv");
    let o = locfuse(&["fuse", p(d), "--sensors", "gyro,accel,mag", "--out", p(&est)], None);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("attitude only"));
    let text = fs::read_to_string(&est).unwrap();
    let row = text.lines().nth(5).unwrap();
    assert!(row.split(',').nth(1) == Some("") && row.split(',').nth(3) == Some(""), "{row}");
    let m = eval_json(&d.join("ground_truth.csv"), &est);
    assert!(m["rmse_xyz_m"].is_null());
    assert!(m["total_rmse_rad"].as_f64().unwrap() < 0.05);
    // Attitude-only truth: angle metrics only.
    let truth = fs::read_to_string(d.join("ground_truth.csv")).unwrap();
    let att: Vec<String> = truth
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            [f[0], f[4], f[5], f[6]].join(",")
        })
        .collect();
    let att_path = d.join("attitude_truth.csv");
    fs::write(&att_path, att.join("\n") + "\n").unwrap();
    let est_full = d.join("full.csv");
    ok(&["fuse", p(d), "--out", p(&est_full)]);
    let m = eval_json(&att_path, &est_full);
    assert!(m["rmse_xyz_m"].is_null() && m["rmse_yaw_rad"].as_f64().unwrap() > 0.0);

    // TUM holds a position and an attitude in every row: what the input lacks is not made up
    // (0 and the identity quaternion were written, with exit 0, and `eval` scored them: a
    // position RMSE of 165 mm for an attitude-only run), and no output is left.
    let tum = d.join("att.tum");
    let err = fails(&["fuse", p(d), "--sensors", "gyro,accel,mag", "--format", "tum", "--out", p(&tum)]);
    assert!(err.contains("--format tum: no odometry") && err.contains("write CSV"), "{err}");
    assert!(!tum.exists());
    let err = fails(&["to-tum", p(&est), "--out", p(&tum)]);
    assert!(err.contains("att.csv:2: has no position") && err.contains("not converted"), "{err}");
    assert!(!tum.exists());
    let err = fails(&["to-tum", p(&att_path), "--out", p(&tum)]);
    assert!(err.contains("attitude_truth.csv:1: has no position"), "{err}");
    let position_truth: Vec<String> =
        truth.lines().map(|l| l.split(',').take(4).collect::<Vec<_>>().join(",")).collect();
    let pos_path = d.join("position_truth.csv");
    fs::write(&pos_path, position_truth.join("\n") + "\n").unwrap();
    let err = fails(&["to-tum", p(&pos_path), "--out", p(&tum)]);
    assert!(err.contains("position_truth.csv:1: has no attitude (a position-only reference"), "{err}");
    assert!(!tum.exists());
}

#[test]
fn a_requested_sensor_without_a_file_is_an_error() {
    let dir = simulated_log("2", &[]);
    fs::remove_file(dir.path().join("magnetometer.csv")).unwrap();
    let err = fails(&["fuse", p(dir.path()), "--sensors", "odometry,mag"]);
    assert!(err.contains("magnetometer.csv"), "{err}");
    let err = fails(&["fuse", p(dir.path()), "--sensors", "odometry,compass"]);
    assert!(err.contains("unknown sensor `compass`"), "{err}");
    // Sensors that only correct the estimate, or none: no row would be written.
    let out = dir.path().join("estimate.csv");
    for list in ["landmarks", "mag,landmarks", ",,"] {
        let err = fails(&["fuse", p(dir.path()), "--sensors", list, "--out", p(&out)]);
        assert!(err.contains("no sensor that steps the estimate"), "{list}: {err}");
        assert!(!out.exists());
    }
}

#[test]
fn a_gap_is_reported_and_the_run_goes_on() {
    let dir = simulated_log("6", &[]);
    let imu = dir.path().join("imu.csv");
    let text = fs::read_to_string(&imu).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| {
            l.starts_with('t')
                || !l.split(',').next().unwrap().parse::<f64>().is_ok_and(|t| (2.0..3.0).contains(&t))
        })
        .collect();
    fs::write(&imu, kept.join("\n") + "\n").unwrap();
    let est = dir.path().join("e.csv");
    let o = locfuse(&["fuse", p(dir.path()), "--out", p(&est)], None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("gap of 1.00") && err.contains("imu.csv"), "{err}");
}

/// Edit one file of a fresh log, run fuse, expect a clean failure whose message contains each
/// of `expect`, and no output file.
fn bad(file: &str, edit: impl Fn(&str) -> String, expect: &[&str]) {
    let dir = simulated_log("2", &[]);
    let path = dir.path().join(file);
    if let Ok(text) = fs::read_to_string(&path) {
        let new = edit(&text);
        if new.is_empty() && file == "robot.toml" {
            fs::remove_file(&path).expect("remove robot.toml");
        } else {
            fs::write(&path, new).expect("write the edited file");
        }
    }
    let out = dir.path().join("estimate.csv");
    let err = fails(&["fuse", p(dir.path()), "--out", p(&out)]);
    for e in expect {
        assert!(err.contains(e), "expected `{e}` in: {err}");
    }
    let longest_digits = err.split(|c: char| !c.is_ascii_digit()).map(str::len).max().unwrap_or(0);
    assert!(longest_digits < 40, "a number written out in {longest_digits} digits: {err}");
    assert!(!out.exists(), "a failed run left {}", out.display());
    let leftovers: Vec<_> = fs::read_dir(dir.path())
        .expect("the log directory")
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

fn replace_line(text: &str, n: usize, with: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    with.clone_into(&mut lines[n]);
    lines.join("\n") + "\n"
}

#[test]
fn bad_csv_input_fails_cleanly_naming_file_line_and_column() {
    bad(
        "imu.csv",
        |t| t.replacen("t,gx,gy,gz,ax,ay,az", "t,gx,gy,gz,ax,ay", 1),
        &["imu.csv:1", "missing column(s) az"],
    );
    bad(
        "imu.csv",
        |t| t.replacen("t,gx,gy,gz,ax,ay,az", "t,gx,gy,gz,ax,ay,az,temp", 1),
        &["imu.csv:1", "unexpected column(s) temp"],
    );
    bad(
        "imu.csv",
        |t| replace_line(t, 5, "0.020000000,0.1,abc,0,0,0,-9.81"),
        &["imu.csv:6", "column `gy`", "`abc` is not a number"],
    );
    bad(
        "imu.csv",
        |t| replace_line(t, 7, "0.030000000,0.1,0,NaN,0,0,-9.81"),
        &["imu.csv:8", "column `gz`", "not finite"],
    );
    bad(
        "odometry.csv",
        |t| replace_line(t, 4, "0.001,0,0"),
        &["odometry.csv:5", "column `t`", "time goes backwards"],
    );
    bad("magnetometer.csv", |_| String::new(), &["magnetometer.csv:1", "empty"]);
    bad("landmarks.csv", |t| t.lines().next().unwrap().to_owned() + "\n", &["landmarks.csv", "no data rows"]);
    // A heading that is not one in radians (it was fused, wrapped to noise).
    let huge_yaw = |t: &str| {
        let row = t.lines().nth(1).unwrap();
        let (head, _) = row.rsplit_once(',').unwrap();
        replace_line(t, 1, &format!("{head},1e300"))
    };
    bad("landmarks.csv", huge_yaw, &["landmarks.csv:2", "column `yaw`", "1e300 rad is beyond ±100 rad"]);
    bad(
        "imu.csv",
        |t| {
            let mut s = t.trim_end().to_owned();
            s.truncate(s.len() - 7);
            s
        },
        &["imu.csv:", "truncated"],
    );
    bad(
        "imu.csv",
        |t| replace_line(t, 3, "0.010000000,0.1,0"),
        &["imu.csv:4", "3 fields where the header has 7"],
    );
    bad(
        "imu.csv",
        |t| replace_line(t, 9, "0.040000000,0.1,0,0,0,0,-1200"),
        &["imu.csv:10", "column `az`", "-1200 m/s² is beyond the physical limit ±980.665 m/s²"],
    );
    // An absurd value is written in its shortest form, not in its 309 digits; `check`, which
    // `fuse` runs first, names the glitch and is not misled by it (the mean of az).
    bad(
        "imu.csv",
        |t| replace_line(t, 9, "0.040000000,1e308,0,0,0,0,-9.81"),
        &[
            "imu.csv:10",
            "column `gx`",
            "1e308 rad/s is beyond the physical limit ±100 rad/s",
            "check [physical_limit]",
        ],
    );
}

/// A stamp that `[time_offsets]` takes beyond the range of stamps is an error naming its row,
/// not a stamp clamped to the range (every later one then equal to it: one row of estimate,
/// exit 0).
#[test]
fn a_time_offset_beyond_the_range_of_stamps_is_an_error_naming_the_row() {
    let dir = simulated_log("2", &[]);
    let imu = dir.path().join("imu.csv");
    let text = fs::read_to_string(&imu).unwrap();
    // The last row, stamped 9.22e9 s (in range), and 1e6 s added to it (not).
    let rows = text.lines().count();
    let (_, rest) = text.lines().last().unwrap().split_once(',').unwrap();
    fs::write(&imu, replace_line(&text, rows - 1, &format!("9223372000,{rest}"))).unwrap();
    let robot = dir.path().join("robot.toml");
    let toml = fs::read_to_string(&robot).unwrap();
    fs::write(&robot, toml + "\n[time_offsets]\nimu_s = 1000000\n").unwrap();
    let out = dir.path().join("estimate.csv");
    let err = fails(&["fuse", p(dir.path()), "--out", p(&out)]);
    let line = format!("imu.csv:{rows}");
    for e in [line.as_str(), "column `t`", "9223372000", "[time_offsets]", "1000000", "beyond the range"] {
        assert!(err.contains(e), "expected `{e}` in: {err}");
    }
    assert!(!out.exists());
    // `check` reads the stamps the same way (it clamped them to the range's end).
    let err = fails(&["check", p(dir.path())]);
    assert!(err.contains(&format!("{line}: column `t`")) && err.contains("beyond the range"), "{err}");
}

/// An output path that is one of the run's inputs is refused before any work, and the input
/// is left as it was (the output would have replaced it).
#[test]
fn an_output_that_is_an_input_is_refused() {
    let dir = simulated_log("2", &[]);
    let imu = dir.path().join("imu.csv");
    let before = fs::read(&imu).unwrap();
    // The same file by another name, too.
    let other_name = dir.path().join("..").join(dir.path().file_name().unwrap()).join("imu.csv");
    for out in [imu.clone(), other_name, dir.path().join("robot.toml")] {
        let err = fails(&["fuse", p(dir.path()), "--out", p(&out)]);
        assert!(err.contains("is an input of this run"), "{err}");
    }
    // A hard link is the same file under another name (the canonical paths differ).
    #[cfg(unix)]
    {
        let link = dir.path().join("imu-link.csv");
        fs::hard_link(&imu, &link).unwrap();
        let err = fails(&["fuse", p(dir.path()), "--out", p(&link)]);
        assert!(err.contains("imu-link.csv: is an input of this run"), "{err}");
        fs::remove_file(&link).unwrap();
    }
    assert_eq!(fs::read(&imu).unwrap(), before);
    let truth = dir.path().join("ground_truth.csv");
    let truth_before = fs::read(&truth).unwrap();
    let err = fails(&["to-tum", p(&truth), "--out", p(&truth)]);
    assert!(err.contains("is an input of this run"), "{err}");
    assert_eq!(fs::read(&truth).unwrap(), truth_before);
    // The log's files that a run does not read: its truth (overwritten with exit 0), a sensor
    // left out by --sensors.
    let err = fails(&["fuse", p(dir.path()), "--out", p(&truth)]);
    assert!(err.contains("ground_truth.csv: is a file of the log"), "{err}");
    let mag = dir.path().join("magnetometer.csv");
    let mag_before = fs::read(&mag).unwrap();
    let err = fails(&["fuse", p(dir.path()), "--sensors", "gyro,accel,odometry", "--out", p(&mag)]);
    assert!(err.contains("magnetometer.csv: is a file of the log"), "{err}");
    assert_eq!(fs::read(&truth).unwrap(), truth_before);
    assert_eq!(fs::read(&mag).unwrap(), mag_before);
}

#[test]
fn bad_robot_toml_fails_cleanly_naming_the_key() {
    bad("robot.toml", |_| String::new(), &["robot.toml", "missing"]);
    bad("robot.toml", |t| t.replacen("[gyro]", "[gyro", 1), &["robot.toml:"]);
    bad(
        "robot.toml",
        |t| t.replacen("[gyro]\n", "[gyro]\noffset_rad_per_s = 0.1\n", 1),
        &["robot.toml:", "unknown field `offset_rad_per_s`"],
    );
    bad(
        "robot.toml",
        |t| t.replacen("wheel_radius_m = 0.0205", "wheel_radius_m = -0.0205", 1),
        &["robot.toml:4", "robot.wheel_radius_m", "out of range"],
    );
    bad("robot.toml", |t| t.replacen("rms_ut = 2.0\n", "", 1), &["robot.toml", "rms_ut"]);
    bad(
        "robot.toml",
        |t| t.replacen("relative_error = 0.027", "relative_error = \"lots\"", 1),
        &["robot.toml:", "relative_error"],
    );
    // Values that pass "finite and > 0" but no robot or sensor has: each names key and range.
    for (name, value, key) in [
        ("rms_m_per_s2", "1e308", "accelerometer.rms_m_per_s2"),
        ("rms_m_per_s2", "1e-300", "accelerometer.rms_m_per_s2"),
        ("rms_ut", "1e308", "magnetometer.rms_ut"),
        ("rms_rad_per_s", "1e10", "gyro.rms_rad_per_s"),
        ("axle_width_m", "1e-300", "robot.axle_width_m"),
        ("wheel_radius_m", "1e10", "robot.wheel_radius_m"),
        ("ticks_per_turn", "1e-10", "robot.ticks_per_turn"),
    ] {
        let set = |t: &str| {
            t.lines()
                .map(|l| {
                    if l.starts_with(&format!("{name} = ")) {
                        format!("{name} = {value}")
                    } else {
                        l.to_owned()
                    }
                })
                .collect::<Vec<_>>()
                .join("\n")
                + "\n"
        };
        bad("robot.toml", set, &["robot.toml:", key, "out of range: must be in ["]);
    }
    bad(
        "robot.toml",
        |t| t.replacen("[robot]\n", "[robot]\ncounter_bits = 24\n", 1),
        &["robot.toml:", "robot.counter_bits", "24 is not 16, 32 or 64"],
    );
}

#[test]
fn a_duplicate_mark_id_is_an_error_naming_its_entry() {
    let dir = simulated_log("3", &["--landmarks", "marks"]);
    let robot = dir.path().join("robot.toml");
    let text = fs::read_to_string(&robot).unwrap();
    let first = text.find("[[marks]]").expect("a mark map");
    let second = first + 9 + text[first + 9..].find("[[marks]]").expect("two marks");
    let id_line = text[second..].lines().find(|l| l.starts_with("id = ")).unwrap().to_owned();
    let first_id = text[first..].lines().find(|l| l.starts_with("id = ")).unwrap().to_owned();
    let dup = format!("{}{}", &text[..second], text[second..].replacen(&id_line, &first_id, 1));
    fs::write(&robot, dup).unwrap();
    let err = fails(&["fuse", p(dir.path()), "--out", p(&dir.path().join("e.csv"))]);
    assert!(err.contains("marks.id") && err.contains("appears twice (entries 1 and 2"), "{err}");
}

#[test]
fn tick_counters_wrap_and_glitch_without_harm() {
    // A straight run at 0.1 m/s with 32-bit tick counters starting just below 2^31 − 1, so
    // they wrap to −2^31 mid-log; one sample of the right wheel then jumps by 10^6 counts.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fs::write(
        d.join("robot.toml"),
        "[robot]\nwheel_radius_m = 0.0205\naxle_width_m = 0.053\nticks_per_turn = 1000\n\
         [odometry]\nrelative_error = 0.027\n[initial]\nx_m = 0.0\ny_m = 0.0\nz_m = 0.0\n\
         roll_rad = 0.0\npitch_rad = 0.0\nyaw_rad = 0.0\n",
    )
    .unwrap();
    // 0.1 m/s for 50 ms is 0.005 m = 38.8 counts of 2π·0.0205/1000 m: 39 per sample.
    let start = 2_147_483_647i64 - 300;
    let mut text = String::from("t,ticks_left,ticks_right\n");
    for k in 0..=200i64 {
        let ticks = start + 39 * k;
        let wrap = |n: i64| (n + (1 << 31)).rem_euclid(1 << 32) - (1 << 31);
        let right = if k == 120 { wrap(ticks + 1_000_000) } else { wrap(ticks) };
        writeln!(text, "{}.{:03},{},{}", k / 20, (k % 20) * 50, wrap(ticks), right).unwrap();
    }
    assert!(text.contains(",-2147483"), "the counters wrap in this log");
    fs::write(d.join("odometry.csv"), text).unwrap();
    let est = d.join("e.csv");
    let o = locfuse(&["fuse", p(d), "--out", p(&est)], None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("odometry sample at 6.0 s implies a wheel speed of"), "{err}");
    let last = fs::read_to_string(&est).unwrap().lines().last().unwrap().to_owned();
    let f: Vec<f64> = last.split(',').map(|x| x.parse().unwrap()).collect();
    let travelled = 39.0 * 200.0 * 2.0 * std::f64::consts::PI * 0.0205 / 1000.0;
    assert!((f[1] - travelled).abs() < 1e-9 && f[2].abs() < 1e-9 && f[6].abs() < 1e-9, "{last}");
    // A count that f64 does not hold exactly is an error saying so (it was shown rounded, as
    // a number the file did not hold).
    // 2^53 + 1 reads as 2^53: refused as well.
    for count in ["18446744073709551612", "9007199254740993"] {
        fs::write(d.join("odometry.csv"), format!("t,ticks_left,ticks_right\n0,{count},0\n0.05,0,0\n"))
            .unwrap();
        let err = fails(&["fuse", p(d), "--out", p(&est)]);
        assert!(
            err.contains(
                "odometry.csv:2: column `ticks_left`: a count of ±2^53 (9007199254740992) or beyond"
            ),
            "{err}"
        );
    }
}

#[test]
fn stamps_keep_every_nanosecond() {
    // Unix-epoch stamps with nanosecond digits survive the trip through fuse unchanged.
    let dir = simulated_log("2", &[]);
    let d = dir.path();
    for f in ["odometry.csv", "imu.csv", "magnetometer.csv", "landmarks.csv", "ground_truth.csv"] {
        let text = fs::read_to_string(d.join(f)).unwrap();
        let mut shifted = String::new();
        for (i, l) in text.lines().enumerate() {
            if i == 0 {
                writeln!(shifted, "{l}").unwrap();
                continue;
            }
            let (t, rest) = l.split_once(',').unwrap();
            let (s, ns) = t.split_once('.').unwrap();
            writeln!(shifted, "{}.{ns},{rest}", 1_700_000_000 + s.parse::<i64>().unwrap()).unwrap();
        }
        fs::write(d.join(f), shifted).unwrap();
    }
    let est = d.join("e.csv");
    ok(&["fuse", p(d), "--out", p(&est)]);
    let stamps = |f: &Path| -> Vec<String> {
        fs::read_to_string(f)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap().to_owned())
            .collect()
    };
    let (imu, out) = (stamps(&d.join("imu.csv")), stamps(&est));
    assert_eq!(imu, out, "one output row per IMU stamp, the same text");
    assert!(out.iter().any(|t| t == "1700000000.005000000"), "{:?}", &out[..3]);
}

#[test]
fn marker_detections_are_fused_and_an_unknown_mark_is_reported_not_fatal() {
    let dir = simulated_log("20", &["--landmarks", "marks"]);
    let d = dir.path();
    let markers = d.join("markers.csv");
    let text = fs::read_to_string(&markers).unwrap();
    assert!(text.lines().count() > 5, "the simulated robot saw marks");
    // Give the third detection an id that is not in [[marks]].
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut f: Vec<String> = lines[3].split(',').map(str::to_owned).collect();
    f[1] = "99999".into();
    lines[3] = f.join(",");
    fs::write(&markers, lines.join("\n") + "\n").unwrap();
    let est = d.join("e.csv");
    let o = locfuse(&["fuse", p(d), "--out", p(&est)], None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("markers.csv:4") && err.contains("mark id 99999 is not in the landmark map"),
        "{err}"
    );
    let m = eval_json(&d.join("ground_truth.csv"), &est);
    assert!(m["rmse_xyz_m"].as_f64().unwrap() < 0.02, "{m}");
}

/// gzip `src` into `dst` (the test's own encoder: an independent writer of the format).
fn gzip_file(src: &Path, dst: &Path) {
    use std::io::Write as _;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(&fs::read(src).expect("readable")).expect("in memory");
    fs::write(dst, e.finish().expect("in memory")).expect("writable");
}

#[test]
fn a_compressed_log_fuses_exactly_as_the_plain_one() {
    let plain = simulated_log("10", &["--landmarks", "marks"]);
    let packed = tempfile::tempdir().unwrap();
    fs::copy(plain.path().join("robot.toml"), packed.path().join("robot.toml")).unwrap();
    let mut compressed = 0;
    for e in fs::read_dir(plain.path()).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_some_and(|x| x == "csv") {
            let name = path.file_name().unwrap().to_str().unwrap();
            gzip_file(&path, &packed.path().join(format!("{name}.gz")));
            compressed += 1;
        }
    }
    assert_eq!(compressed, 5, "odometry, imu, magnetometer, markers, ground truth");
    let (a, b) = (plain.path().join("est.csv"), packed.path().join("est.csv"));
    for method in ["mse", "ekf"] {
        ok(&["fuse", p(plain.path()), "--method", method, "--out", p(&a)]);
        ok(&["fuse", p(packed.path()), "--method", method, "--out", p(&b)]);
        assert_eq!(fs::read(&a).unwrap(), fs::read(&b).unwrap(), "{method}: the same bytes");
    }
    // `eval` finds ground_truth.csv as ground_truth.csv.gz.
    let m = eval_json(&packed.path().join("ground_truth.csv"), &b);
    assert_eq!(m, eval_json(&plain.path().join("ground_truth.csv"), &a));

    // A plain and a compressed copy of the same file: which one is meant is not clear.
    fs::copy(plain.path().join("imu.csv"), packed.path().join("imu.csv")).unwrap();
    let err = fails(&["fuse", p(packed.path()), "--out", p(&b)]);
    assert!(err.contains("both imu.csv and imu.csv.gz"), "{err}");
    fs::remove_file(packed.path().join("imu.csv")).unwrap();

    // A truncated compressed file is an error naming it, and leaves no output behind.
    fs::remove_file(&b).unwrap();
    let imu = packed.path().join("imu.csv.gz");
    let bytes = fs::read(&imu).unwrap();
    fs::write(&imu, &bytes[..bytes.len() / 2]).unwrap();
    let err = fails(&["fuse", p(packed.path()), "--out", p(&b)]);
    assert!(err.contains("imu.csv.gz") && err.contains("truncated or corrupt"), "{err}");
    assert!(!b.exists());
    assert!(
        fs::read_dir(packed.path()).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains("partial"))
    );
}

#[test]
fn a_bad_output_path_or_log_directory_fails_at_once_in_words() {
    let dir = simulated_log("3", &[]);
    let d = dir.path();
    // A directory as the output: said before any fusing, once, in words.
    let err = fails(&["fuse", p(d), "--out", p(d)]);
    assert!(err.contains("is a directory; give the output file's name"), "{err}");
    assert!(!err.contains("os error"), "{err}");
    // An output in a directory that does not exist: named, without the temporary file's name.
    let missing = d.join("nodir").join("est.csv");
    let err = fails(&["fuse", p(d), "--out", p(&missing)]);
    assert!(err.contains("nodir") && err.contains("does not exist"), "{err}");
    assert!(!err.contains("partial") && !err.contains("os error"), "{err}");
    let err = fails(&["to-tum", p(&d.join("ground_truth.csv")), "--out", p(d)]);
    assert!(err.contains("is a directory"), "{err}");
    // A log directory that does not exist is said to be one, not a missing robot.toml.
    let err = fails(&["fuse", p(&d.join("nope")), "--out", p(&d.join("e.csv"))]);
    assert!(err.contains("the log directory does not exist"), "{err}");
    assert!(!err.contains("robot.toml"), "{err}");
    // simulate's output must be a directory.
    let file = d.join("imu.csv");
    let err = fails(&["simulate", "--duration", "1", "--out", p(&file), "--force"]);
    assert!(err.contains("exists and is not a directory"), "{err}");
}

#[test]
fn warnings_give_times_in_seconds() {
    let dir = simulated_log("3", &[]);
    let d = dir.path();
    let imu = d.join("imu.csv");
    let text = fs::read_to_string(&imu).unwrap();
    // Repeat the row of t = 0.99 s: the second one is not newer than the first.
    let row = text.lines().find(|l| l.starts_with("0.990000000,")).expect("a row at 0.99 s").to_owned();
    fs::write(&imu, text.replace(&format!("{row}\n"), &format!("{row}\n{row}\n"))).unwrap();
    let o = locfuse(&["fuse", p(d), "--out", p(&d.join("e.csv"))], None);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("sample at 0.99 s is not newer than the previous one at 0.99 s"), "{err}");
    assert!(!err.contains(" ns"), "{err}");
}

#[test]
fn a_default_speed_window_that_does_not_fit_the_odometry_rate_is_noticed() {
    // 50 Hz odometry: the default window of 3 samples spans 0.06 s.
    let dir = simulated_log("3", &["--set", "odometry_rate=50"]);
    let d = dir.path();
    let o = locfuse(&["fuse", p(d), "--out", p(&d.join("e.csv"))], None);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("speed_window: the default 3 samples span 0.060 s")
            && err.contains("set speed_window = 7"),
        "{err}"
    );
    // The simulator's 20 Hz fits (0.15 s), and a window set in robot.toml is the user's choice.
    let dir = simulated_log("3", &[]);
    let o = locfuse(&["fuse", p(dir.path()), "--out", p(&dir.path().join("e.csv"))], None);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("speed_window"));
}

#[test]
fn eval_refuses_overflow_and_little_overlap_and_reads_every_estimate_row() {
    let dir = simulated_log("10", &[]);
    let d = dir.path();
    let (truth, est) = (d.join("ground_truth.csv"), d.join("e.csv"));
    ok(&["fuse", p(d), "--out", p(&est)]);
    let m = eval_json(&truth, &est);
    assert_eq!(m["samples"], m["truth_samples"]);
    assert!((m["overlap_fraction"].as_f64().unwrap() - 1.0).abs() < 1e-12, "{m}");

    // Truth x = 1e200 at one sample: its error would overflow (an error, not `null`, named
    // "rmse_xyz_m is inf"); a position beyond ±1e9 m is refused, naming the row and column.
    let text = fs::read_to_string(&truth).unwrap();
    let bad_truth = d.join("bad_truth.csv");
    fs::write(&bad_truth, replace_line(&text, 50, "0.245000000,1e200,0,0,0,0,0")).unwrap();
    let err = fails(&["eval", "--truth", p(&bad_truth), "--estimate", p(&est), "--json"]);
    assert!(err.contains("bad_truth.csv:51: column `x`: 1e200 m is beyond ±1e9 m"), "{err}");
    // The same in a TUM estimate.
    let tum = d.join("bad.tum");
    fs::write(&tum, "0 0 0 0 0 0 0 1\n0.1 0 -3e12 0 0 0 0 1\n").unwrap();
    let err = fails(&["eval", "--truth", p(&truth), "--estimate", p(&tum)]);
    assert!(err.contains("bad.tum:2: y = -3000000000000 m is beyond ±1e9 m"), "{err}");
    // An estimate's yaw of 1e16 rad: an error naming the row and column (the yaw's RMSE stayed
    // as it was while the heading's and the total's jumped).
    let est_text = fs::read_to_string(&est).unwrap();
    let row: Vec<&str> = est_text.lines().nth(60).unwrap().split(',').collect();
    let bad_row = [&row[..6], &["1e16"], &row[7..]].concat().join(",");
    let bad_est = d.join("bad_est.csv");
    fs::write(&bad_est, replace_line(&est_text, 60, &bad_row)).unwrap();
    let err = fails(&["eval", "--truth", p(&truth), "--estimate", p(&bad_est)]);
    assert!(err.contains("bad_est.csv:61: column `yaw`: 1e16 rad is beyond ±100 rad"), "{err}");

    // Truth stamped in ns against an estimate in s: one sample overlaps; refused.
    let mut ns = String::new();
    for (i, l) in text.lines().enumerate() {
        if i == 0 {
            writeln!(ns, "{l}").unwrap();
            continue;
        }
        let (t, rest) = l.split_once(',').unwrap();
        let t: i64 = t.replace('.', "").parse().unwrap();
        writeln!(ns, "{t},{rest}").unwrap();
    }
    let ns_truth = d.join("ns_truth.csv");
    let first_5_s: Vec<&str> = ns.lines().take(1001).collect();
    fs::write(&ns_truth, first_5_s.join("\n") + "\n").unwrap();
    let err = fails(&["eval", "--truth", p(&ns_truth), "--estimate", p(&est)]);
    assert!(err.contains("less than half") && err.contains("same clock"), "{err}");
    // Every truth row is read: of a 10 s log, the stamps beyond 9.2 s read as ns are beyond
    // the range of seconds, and the error says how to read them.
    fs::write(&ns_truth, ns).unwrap();
    let err = fails(&["eval", "--truth", p(&ns_truth), "--estimate", p(&est)]);
    assert!(err.contains("ns_truth.csv:1847: column `t`") && err.contains("as ns, 9.225 s"), "{err}");

    // A malformed estimate row after the truth's end is found.
    let est_text = fs::read_to_string(&est).unwrap();
    let long = d.join("long.csv");
    fs::write(&long, format!("{est_text}99.000000000,0,0,0,0,0,zero,0,0,0,0,0,0\n")).unwrap();
    let err = fails(&["eval", "--truth", p(&truth), "--estimate", p(&long)]);
    assert!(err.contains("long.csv") && err.contains("`zero` is not a number"), "{err}");
}

/// A rest calibration over a window in which the robot moved is refused, with a warning: the
/// simulated robot drives off at once, and `rest_calibration_s = 2` learned a gyro bias of
/// 0.88 rad/s (yaw RMSE 81°), `= 3600` on a 20 s log took the whole drive for rest; both silently.
#[test]
fn a_rest_calibration_while_moving_is_refused() {
    let dir = simulated_log("20", &[]);
    let d = dir.path();
    let robot = fs::read_to_string(d.join("robot.toml")).unwrap();
    for window in ["2.0", "3600.0"] {
        let edited = robot.replacen("[gyro]\n", &format!("[gyro]\nrest_calibration_s = {window}\n"), 1);
        assert_ne!(edited, robot);
        fs::write(d.join("robot.toml"), edited).unwrap();
        let est = d.join("e.csv");
        let o = locfuse(&["fuse", p(d), "--out", p(&est)], None);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(
            err.contains(&format!(
                "rest_calibration_s = {} s: refused, the robot was not at rest",
                window.trim_end_matches(".0")
            )),
            "{err}"
        );
        let m = eval_json(&d.join("ground_truth.csv"), &est);
        let yaw = m["rmse_yaw_rad"].as_f64().unwrap();
        assert!(yaw < 0.1, "{window}: yaw RMSE {yaw} rad");
    }
}

/// An estimate that ends early, or has a long gap, covers less of the truth than its first and
/// last rows span: both were compared as a full overlap (an estimate of the first 2 s of 10 s,
/// or of its first and last rows only, passed with exit 0). Every truth row is read, also after
/// the estimate's end; of estimate rows with the same stamp the last is compared.
#[test]
fn eval_counts_only_what_the_estimate_covers_and_reads_every_truth_row() {
    let dir = simulated_log("10", &[]);
    let d = dir.path();
    let (truth, est) = (d.join("ground_truth.csv"), d.join("e.csv"));
    ok(&["fuse", p(d), "--out", p(&est)]);
    let est_text = fs::read_to_string(&est).unwrap();
    let lines: Vec<&str> = est_text.lines().collect();
    let write = |name: &str, rows: &[&str]| {
        let f = d.join(name);
        fs::write(&f, rows.join("\n") + "\n").unwrap();
        f
    };
    // The first 2 s of 10 s (401 of 2 001 rows at 200 Hz).
    let short = write("short.csv", &lines[..402]);
    let err = fails(&["eval", "--truth", p(&truth), "--estimate", p(&short)]);
    assert!(err.contains("only 401 of 2001 samples") && err.contains("less than half"), "{err}");
    // The first and last rows only: every truth sample between them lies in a gap.
    let ends = write("ends.csv", &[lines[0], lines[1], lines[lines.len() - 1]]);
    let err = fails(&["eval", "--truth", p(&truth), "--estimate", p(&ends)]);
    assert!(err.contains("1999 more fall in gaps of the estimate, longer than 1 s"), "{err}");
    // A gap of 1.5 s in the middle: its samples are not compared, the rest is.
    let gapped: Vec<&str> =
        lines.iter().enumerate().filter(|(i, _)| !(1000..1300).contains(i)).map(|(_, l)| *l).collect();
    let gapped = write("gapped.csv", &gapped);
    let m = eval_json(&truth, &gapped);
    assert_eq!(m["samples_in_gaps"], 300, "{m}");
    assert_eq!(m["samples"].as_u64().unwrap() + 300, m["truth_samples"].as_u64().unwrap(), "{m}");
    // Estimates at 1 Hz with jitter (1.005 s apart) and of keyframes every 2 s: interpolated,
    // no gap (a fixed limit of 1 s refused them).
    for every in [201, 400] {
        let sparse: Vec<&str> = lines
            .iter()
            .enumerate()
            .filter(|(i, _)| *i == 0 || (i - 1) % every == 0)
            .map(|(_, l)| *l)
            .collect();
        let sparse = write("sparse.csv", &sparse);
        let m = eval_json(&truth, &sparse);
        assert_eq!(m["samples_in_gaps"], 0, "every {every}: {m}");
        assert!(m["overlap_fraction"].as_f64().unwrap() > 0.9, "every {every}: {m}");
    }
    // Keyframes every 1.005 s, each with a second row 5 ms after it (prediction and update):
    // no gap (the least of the recent intervals, 5 ms, made every keyframe interval one).
    let paired: Vec<&str> = lines
        .iter()
        .enumerate()
        .filter(|(i, _)| *i == 0 || (i - 1) % 201 == 0 || (i - 1) % 201 == 1)
        .map(|(_, l)| *l)
        .collect();
    let paired = write("paired.csv", &paired);
    let m = eval_json(&truth, &paired);
    assert_eq!(m["samples_in_gaps"], 0, "{m}");
    // A malformed truth row after the estimate's end is an error (it was never read).
    let truth_text = fs::read_to_string(&truth).unwrap();
    let bad_truth = d.join("bad_truth.csv");
    fs::write(&bad_truth, replace_line(&truth_text, 1900, "9.495000000,0,0,0,0,0,zero")).unwrap();
    let err = fails(&["eval", "--truth", p(&bad_truth), "--estimate", p(&short)]);
    assert!(err.contains("bad_truth.csv:1901") && err.contains("`zero` is not a number"), "{err}");
    // Each row repeated with a yaw 0.5 rad off before it, at the same stamp: the later row
    // supersedes, so the result is that of the estimate itself (the earlier was compared).
    let mut repeated = vec![lines[0].to_owned()];
    for l in &lines[1..] {
        let mut f: Vec<String> = l.split(',').map(str::to_owned).collect();
        let yaw: f64 = f[6].parse().unwrap();
        f[6] = format!("{}", locfuse_core::fusion::wrap_angle(yaw + 0.5));
        repeated.push(f.join(","));
        repeated.push((*l).to_owned());
    }
    let repeated_refs: Vec<&str> = repeated.iter().map(String::as_str).collect();
    let repeated = write("repeated.csv", &repeated_refs);
    assert_eq!(eval_json(&truth, &repeated), eval_json(&truth, &est));
    // --fit-2d on a few rows: two points fit exactly (rms 6e-6 m, exit 0); refused.
    let tiny = write("tiny.csv", &lines[..3]);
    let err = fails(&["eval", "--fit-2d", "--truth", p(&truth), "--estimate", p(&tiny)]);
    assert!(err.contains("only 2 of the 2001 positions") && err.contains("at least 10"), "{err}");
}

/// A sample that a later push's step rejects is named by its own file and line: an IMU sample
/// waits for the odometry of its time, so an accelerometer sample gated there was reported at
/// the odometry's line (`odometry.csv:302: gated: accel sample at 14.995 s`), with both methods.
#[test]
fn a_gated_sample_is_named_by_its_own_line_not_the_one_that_completed_its_step() {
    let dir = simulated_log("30", &[]);
    let imu = dir.path().join("imu.csv");
    let text = std::fs::read_to_string(&imu).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    // Lines 3001–3003 (14.995, 15.0, 15.005 s): az = +60 m/s², within the physical limit.
    for l in &mut lines[3000..3003] {
        let mut f: Vec<&str> = l.split(',').collect();
        f[6] = "60";
        *l = f.join(",");
    }
    std::fs::write(&imu, lines.join("\n") + "\n").unwrap();
    for method in ["mse", "ekf"] {
        let out = dir.path().join(format!("est-{method}.csv"));
        let o = locfuse(
            &["fuse", dir.path().to_str().unwrap(), "--method", method, "--out", out.to_str().unwrap()],
            None,
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{method}: {err}");
        for (line, t) in [(3001, "14.995"), (3002, "15.0"), (3003, "15.005")] {
            assert!(
                err.contains(&format!("imu.csv:{line}: gated: accel sample at {t} s gated")),
                "{method}: {err}"
            );
        }
        assert!(!err.contains("odometry.csv:30"), "{method}: {err}");
        // The accelerometer's own counts are those gated ("accel 0 used, 3 gated" read as none
        // used): its used samples are the gyro's.
        assert!(err.contains(" gated (of the IMU samples counted with the gyro's)"), "{method}: {err}");
        assert!(!err.contains("accel 0 used"), "{method}: {err}");
    }
}
