//! `locfuse fuse --live`: the rows of the batch run, errors naming stdin and the line, and a
//! pose before the input ends.

use std::fmt::Write as _;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

use crate::util::{ok, simulated_log};

/// Run `locfuse ARGS` with `input` on standard input: (exit code, stdout, stderr).
fn with_stdin(args: &[&str], input: &str) -> (Option<i32>, String, String) {
    with_stdin_bytes(args, input.as_bytes())
}

fn with_stdin_bytes(args: &[&str], input: &[u8]) -> (Option<i32>, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_locfuse"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let mut stdin = child.stdin.take().expect("stdin");
    let text = input.to_owned();
    // Written from a thread: the child's output pipe must be read meanwhile.
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(&text);
    });
    let out = child.wait_with_output().expect("the binary ends");
    writer.join().expect("writer");
    let text = |b: Vec<u8>| String::from_utf8(b).expect("UTF-8");
    (out.status.code(), text(out.stdout), text(out.stderr))
}

/// Rows keyed by stamp, keeping the last row of each stamp (what the batch run writes).
fn last_per_stamp(csv: &str) -> Vec<&str> {
    let mut rows: Vec<&str> = Vec::new();
    for line in csv.lines() {
        let t = line.split(',').next();
        if rows.last().is_some_and(|l| l.split(',').next() == t) {
            rows.pop();
        }
        rows.push(line);
    }
    rows
}

#[test]
fn live_rows_are_the_batch_rows() {
    let dir = simulated_log("20", &[]);
    let d = dir.path().to_str().expect("UTF-8 path");
    let robot = dir.path().join("robot.toml");
    let robot = robot.to_str().expect("UTF-8 path");
    for method in ["mse", "ekf"] {
        let batch = ok(&["fuse", d, "--method", method, "--no-check"]);
        let stream = ok(&["fuse", d, "--emit-live"]);
        assert!(stream.starts_with("odometry,t,left,right\nodometry,0.000000000,"), "{}", &stream[..200]);
        let (code, live, err) =
            with_stdin(&["fuse", "--live", "--robot", robot, "--method", method], &stream);
        assert_eq!(code, Some(0), "{err}");
        assert!(err.contains("fused stdin with") && err.contains(" rows"), "the summary on stderr: {err}");
        // Live writes every output step at once; batch the last one of each stamp (a stamp gives
        // several outputs when more than one magnetometer sample or fix is due at a step, or at
        // the start). With the superseded rows dropped they agree to the byte.
        let (b, l): (Vec<&str>, Vec<&str>) = (batch.lines().collect(), last_per_stamp(&live));
        assert!(b.len() > 2000, "20 s at 200 Hz: {}", b.len());
        assert_eq!(b.len(), l.len(), "{method}");
        for (i, (x, y)) in b.iter().zip(&l).enumerate() {
            assert_eq!(x, y, "{method}: row {i}");
        }
        let extra = live.lines().count() - b.len();
        assert!(extra <= 5, "{method}: {extra} superseded rows");
    }
}

#[test]
fn a_bad_line_is_an_error_naming_stdin_the_line_and_the_column() {
    let dir = simulated_log("1", &[]);
    let robot = dir.path().join("robot.toml");
    let robot = robot.to_str().expect("UTF-8 path");
    let good = "imu,0.0,0,0,0,0,0,-9.81\nodometry,0.0,0,0\n";
    for (bad, want) in [
        ("imu,0.005,0,abc,0,0,0,-9.81\n", "stdin:3: column `gy`: `abc` is not a number"),
        (
            "imu,0.005,0,0,0,0,-9.81\n",
            "stdin:3: 6 fields after `imu` where its columns t,gx,gy,gz,ax,ay,az are 7",
        ),
        ("lidar,0.005,1,2\n", "stdin:3: unknown sensor `lidar`"),
        // Named short: the first 32 characters and the length (it was echoed whole).
        (
            &*format!("{}\n", "x".repeat(5000)),
            "stdin:3: unknown sensor `xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx… (5000 characters)`",
        ),
        // A line without a line end for 100 000 bytes (a glitching serial line): not kept whole.
        (
            &*format!("{}\n", "7".repeat(100_000)),
            "stdin:3: a line of 100001 bytes, longer than 65536: not a sample",
        ),
        ("imu,0.005,0,0,0,0,0,inf\n", "stdin:3: column `az`: `inf` is not finite"),
        (
            "odometry,t,left,rihgt\n",
            "stdin:3: header `odometry,t,left,rihgt` is not odometry,t,left,right or",
        ),
    ] {
        let (code, out, err) =
            with_stdin(&["fuse", "--live", "--robot", robot], &format!("{good}{bad}imu,1,0,0,0,0,0,-9.81\n"));
        assert_eq!(code, Some(1), "{bad}: {err}");
        assert!(err.contains(want), "{bad}: {err}");
        assert!(!err.contains("panicked") && !out.contains("NaN"), "{err}");
    }
    // A comment longer than the line limit is a comment too.
    let long_comment = format!("{good}#{}\nimu,1,0,0,0,0,0,-9.81\n", "c".repeat(70_000));
    let (code, _, err) = with_stdin(&["fuse", "--live", "--robot", robot], &long_comment);
    assert_eq!(code, Some(0), "{err}");
    // A comment after spaces is a comment (it was a bad line: "unknown sensor `# note`").
    let (code, _, err) = with_stdin(
        &["fuse", "--live", "--robot", robot],
        &format!("{good}   # a note\nimu,1,0,0,0,0,0,-9.81\n"),
    );
    assert_eq!(code, Some(0), "{err}");
    // --skip-bad reports the line and goes on.
    let input = format!("{good}imu,0.005,0,abc,0,0,0,-9.81\nimu,0.01,0,0,0,0,0,-9.81\nodometry,0.01,0,0\n");
    let (code, out, err) = with_stdin(&["fuse", "--live", "--skip-bad", "--robot", robot], &input);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("skipped: stdin:3: column `gy`") && err.contains("1 × bad line"), "{err}");
    assert!(out.lines().any(|l| l.starts_with("0.010000000,")), "the row after the bad line: {out}");
    // A line that is not UTF-8 text: the same, naming the line (it ended the run, naming none).
    let mut input = good.as_bytes().to_vec();
    input.extend_from_slice(b"imu,0.005,\xff\xfe,0,0,0,0,-9.81\n");
    input.extend_from_slice(b"imu,0.01,0,0,0,0,0,-9.81\nodometry,0.01,0,0\n");
    let (code, _, err) = with_stdin_bytes(&["fuse", "--live", "--robot", robot], &input);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("stdin:3: not UTF-8 text (an invalid byte after 10 valid ones)"), "{err}");
    let (code, out, err) = with_stdin_bytes(&["fuse", "--live", "--skip-bad", "--robot", robot], &input);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("skipped: stdin:3: not UTF-8") && err.contains("1 × bad line"), "{err}");
    assert!(out.lines().any(|l| l.starts_with("0.010000000,")), "the row after the bad line: {out}");
}

/// A sensor board that restarts mid-run (every sensor's stamps start again from 0 after 10 s):
/// the samples of the new clock are rejected as not newer, with warnings naming their lines and
/// exit 0, until the stream follows the new clock and the rows go on. (A line stamped before
/// its sensor's previous one was a bad line that ended the run.)
#[test]
fn a_sensor_clock_reset_in_the_live_stream_is_ridden_through() {
    let dir = simulated_log("1", &[]);
    let robot = dir.path().join("robot.toml");
    let robot = robot.to_str().expect("UTF-8 path");
    let mut input = String::new();
    for k in 0..400u32 {
        // 10.000–10.995 s, then 0.000–0.995 s.
        let t = f64::from(k % 200) * 0.005 + if k < 200 { 10.0 } else { 0.0 };
        writeln!(input, "imu,{t:.3},0,0,0,0,0,-9.81").expect("a test step");
        if k % 10 == 0 {
            writeln!(input, "odometry,{t:.3},0,0").expect("a test step");
        }
    }
    let (code, out, err) = with_stdin(&["fuse", "--live", "--robot", robot], &input);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("stdin:221: rejected") && err.contains("not newer"), "{err}");
    assert!(err.contains("the stamps moved to another clock from 10.995 s to 0.04 s"), "{err}");
    assert!(!err.contains("gap"), "{err}");
    let stamps: Vec<f64> = out
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().and_then(|t| t.parse().ok()).expect("a stamp"))
        .collect();
    let restart = stamps.iter().position(|&t| t < 5.0).expect("rows on the new clock");
    assert!(stamps[..restart].iter().all(|&t| t >= 10.0), "{stamps:?}");
    // Every IMU stamp of the new clock from the restart at 0.04 s on.
    let new: Vec<f64> = stamps[restart..].to_vec();
    assert!(new.len() >= 192 && new.iter().all(|&t| (0.04 - 1e-9..1.0).contains(&t)), "{new:?}");
}

/// The input ending within a line: the line is reported and not used (its last number may be
/// cut: `-10.0` read as `-1` was fused, with exit 0 and no word). A line stamped before its
/// sensor's previous one does not make the next interval look like a gap (`a gap of 9.050 s`
/// was reported for a stream at 20 Hz), nor does a clock restart.
#[test]
fn a_cut_off_last_line_is_not_used_and_a_late_line_is_no_gap() {
    let dir = simulated_log("1", &[]);
    let robot = dir.path().join("robot.toml");
    let robot = robot.to_str().expect("UTF-8 path");
    let mut input = String::new();
    for k in 0..400u32 {
        let t = f64::from(k) * 0.005;
        writeln!(input, "imu,{t:.3},0,0,0,0,0,-9.81").expect("a test step");
        if k % 10 == 0 {
            writeln!(input, "odometry,{t:.3},0,0").expect("a test step");
        }
        if k == 300 {
            // Late: stamped 1.45 s before the odometry's previous line (the next interval,
            // 0.05 s, was taken from it: 1.5 s, beyond the gap limit of 0.5 s).
            writeln!(input, "odometry,0.050,0,0").expect("a test step");
        }
    }
    let (code, whole, err) = with_stdin(&["fuse", "--live", "--robot", robot], &input);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("not newer") && !err.contains("gap"), "{err}");
    // Cut within the last line's last number.
    let cut = format!("{input}imu,2.000,0,0,0,0,0,-1");
    let (code, out, err) = with_stdin(&["fuse", "--live", "--robot", robot], &cut);
    assert_eq!(code, Some(0), "{err}");
    let lines = input.lines().count() + 1;
    assert!(err.contains(&format!("stdin:{lines}: the input ended within this line")), "{err}");
    assert!(err.contains("not used"), "{err}");
    assert_eq!(out, whole, "the cut line gave a row");
    // A last comment without its line end is a comment.
    let (code, out, err) = with_stdin(&["fuse", "--live", "--robot", robot], &format!("{input}# end of log"));
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("not used") && !err.contains("bad line"), "{err}");
    assert_eq!(out, whole);
}

#[test]
fn a_pose_comes_out_while_stdin_is_still_open() {
    let dir = simulated_log("2", &[]);
    let d = dir.path().to_str().expect("UTF-8 path");
    let stream = ok(&["fuse", d, "--emit-live"]);
    let mut child = Command::new(env!("CARGO_BIN_EXE_locfuse"))
        .args(["fuse", "--live", d])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the binary runs");
    let mut stdin = child.stdin.take().expect("stdin");
    // The first 0.1 s: odometry at 0, 0.05 and 0.1 s completes the IMU steps up to 0.1 s.
    let mut first = String::new();
    for l in stream.lines().take_while(|l| {
        l.split(',').nth(1).is_none_or(|t| t == "t" || t.parse::<f64>().is_ok_and(|t| t <= 0.1))
    }) {
        first.push_str(l);
        first.push('\n');
    }
    stdin.write_all(first.as_bytes()).expect("write");
    stdin.flush().expect("flush");
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().expect("stdout");
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        let header = lines.next();
        let row = lines.next();
        let _ = tx.send((header, row));
        for _ in lines {}
    });
    let (header, row) =
        rx.recv_timeout(std::time::Duration::from_secs(20)).expect("a row within 20 s, stdin open");
    assert!(header.expect("header").expect("text").starts_with("t,x,y,z,roll"));
    let row = row.expect("a row").expect("text");
    assert!(row.starts_with("0.000000000,"), "{row}");
    // stdin is open still; closing it ends the run cleanly.
    drop(stdin);
    assert!(child.wait().expect("ends").success());
}
