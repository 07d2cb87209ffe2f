//! Mutation fuzzing of every reader and of `robot.toml` (seeded, bounded): whatever a log's
//! files hold, `fuse` and `eval` exit 0 or 1, never panic, and never exit 0 with a non-finite
//! value in their output.

use std::fs;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestRunner};

use crate::util::{locfuse, simulated_log};

/// Values that break naive readers: huge, tiny, non-finite, not numbers, near integer limits.
const TOKENS: &[&str] = &[
    "1e100",
    "-1e300",
    "1e-300",
    "NaN",
    "inf",
    "-inf",
    "",
    "abc",
    "0",
    "-0",
    "4294967296",
    "2147483648",
    "-2147483649",
    "9e18",
    "1e308",
    "1.7976931348623157e309",
    "0x10",
    "1,5",
    "\"\"",
    "1.5.2",
    "12345678901234567890123456789012345678901234567890",
];

#[derive(Clone, Debug)]
enum Mutation {
    /// Replace field `field` of line `line` by a token.
    Field { line: usize, field: usize, token: usize },
    /// Delete line `line`.
    DeleteLine(usize),
    /// Repeat line `line`.
    RepeatLine(usize),
    /// Swap lines `a` and `b`.
    Swap(usize, usize),
    /// Cut the file at a fraction of its length.
    Truncate(f64),
    /// Add a multiple of 1e9 s to every stamp from line `line` on (a clock jump).
    Jump { line: usize, by: i64 },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        4 => (0usize..400, 0usize..13, 0..TOKENS.len()).prop_map(|(line, field, token)| Mutation::Field { line, field, token }),
        1 => (0usize..400).prop_map(Mutation::DeleteLine),
        1 => (0usize..400).prop_map(Mutation::RepeatLine),
        1 => (0usize..400, 0usize..400).prop_map(|(a, b)| Mutation::Swap(a, b)),
        1 => (0.0f64..1.0).prop_map(Mutation::Truncate),
        1 => (1usize..400, 1i64..10).prop_map(|(line, by)| Mutation::Jump { line, by }),
    ]
}

fn apply(text: &str, m: &Mutation, sep: char) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let n = lines.len().max(1);
    match *m {
        Mutation::Field { line, field, token } => {
            let l = &mut lines[line % n];
            let mut f: Vec<String> = l.split(sep).map(str::to_owned).collect();
            let k = field % f.len();
            if sep == ',' {
                TOKENS[token].clone_into(&mut f[k]);
            } else if let Some((key, _)) = l.split_once('=') {
                // robot.toml: a value replaced.
                *l = format!("{key}= {}", TOKENS[token]);
                return lines.join("\n") + "\n";
            }
            *l = f.join(&sep.to_string());
        }
        Mutation::DeleteLine(i) => {
            lines.remove(i % n);
        }
        Mutation::RepeatLine(i) => {
            let l = lines[i % n].clone();
            lines.insert(i % n, l);
        }
        Mutation::Swap(a, b) => lines.swap(a % n, b % n),
        Mutation::Truncate(f) => {
            #[expect(
                clippy::cast_possible_truncation,
                clippy::cast_sign_loss,
                reason = "a fraction of a length"
            )]
            let cut = (text.len() as f64 * f) as usize;
            let mut cut = cut.min(text.len());
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            return text[..cut].to_owned();
        }
        Mutation::Jump { line, by } => {
            for l in lines.iter_mut().skip(line % n).filter(|l| !l.starts_with('t')) {
                if let Some((t, rest)) = l.split_once(',')
                    && let Ok(t) = t.parse::<f64>()
                {
                    *l = format!("{:.9},{rest}", t + (by * 1_000_000_000) as f64);
                }
            }
        }
    }
    lines.join("\n") + "\n"
}

/// Every value of a CSV output finite (empty position columns of an attitude-only estimate
/// are allowed).
fn all_finite(text: &str) -> bool {
    text.lines()
        .skip(1)
        .all(|l| l.split(',').all(|x| x.is_empty() || x.parse::<f64>().is_ok_and(f64::is_finite)))
}

fn check_run(args: &[&str]) -> Result<Option<()>, TestCaseError> {
    let o = locfuse(args, None);
    let err = String::from_utf8_lossy(&o.stderr);
    prop_assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    prop_assert!(matches!(o.status.code(), Some(0 | 1)), "{args:?}: exit {:?}: {err}", o.status.code());
    Ok(o.status.success().then_some(()))
}

#[test]
fn mutated_logs_never_panic_nor_give_non_finite_output() {
    let files = [
        "odometry.csv",
        "imu.csv",
        "magnetometer.csv",
        "landmarks.csv",
        "markers.csv",
        "ground_truth.csv",
        "robot.toml",
    ];
    let logs = [simulated_log("4", &[]), simulated_log("4", &["--landmarks", "marks"])];
    let mut runner = TestRunner::new(Config {
        cases: 120,
        rng_seed: RngSeed::Fixed(2026),
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = (
        0usize..2,
        0..files.len(),
        proptest::collection::vec(mutation(), 1..4),
        prop_oneof![Just("mse"), Just("ekf")],
    );
    runner
        .run(&strategy, |(log, file, mutations, method)| {
            let src = logs[log].path();
            let dir = tempfile::tempdir().expect("a temporary directory");
            for e in fs::read_dir(src).expect("the log") {
                let e = e.expect("an entry");
                fs::copy(e.path(), dir.path().join(e.file_name())).expect("copied");
            }
            let target = dir.path().join(files[file]);
            if let Ok(text) = fs::read_to_string(&target) {
                let sep = if files[file] == "robot.toml" { '=' } else { ',' };
                let text = mutations.iter().fold(text, |t, m| apply(&t, m, sep));
                fs::write(&target, text).expect("written");
            }
            let d = dir.path().to_str().expect("UTF-8");
            let est = dir.path().join("est.csv");
            let e = est.to_str().expect("UTF-8");
            if check_run(&["fuse", d, "--method", method, "--out", e])?.is_some() {
                let text = fs::read_to_string(&est).expect("the estimate");
                prop_assert!(
                    all_finite(&text),
                    "exit 0 with a non-finite value after {mutations:?} of {}",
                    files[file]
                );
                let truth = dir.path().join("ground_truth.csv");
                let t = truth.to_str().expect("UTF-8");
                check_run(&["eval", "--truth", t, "--estimate", e, "--json"])?;
            } else {
                let partial = fs::read_dir(dir.path())
                    .expect("the log")
                    .any(|f| f.expect("an entry").file_name().to_string_lossy().ends_with(".partial"));
                prop_assert!(!est.exists() && !partial, "a failed run left a file behind");
            }
            Ok(())
        })
        .map_err(|e| e.to_string())
        .expect("no failing case");
}
