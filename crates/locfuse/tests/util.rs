//! Running the binary.

use std::path::Path;
use std::process::{Command, Output};

/// Run `locfuse ARGS` in `dir` (or the current directory).
pub fn locfuse(args: &[&str], dir: Option<&Path>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_locfuse"));
    c.args(args);
    if let Some(d) = dir {
        c.current_dir(d);
    }
    c.output().expect("the binary runs")
}

/// Stdout of a successful run; panics with stderr otherwise.
pub fn ok(args: &[&str]) -> String {
    let o = locfuse(args, None);
    assert!(o.status.success(), "locfuse {args:?} failed:\n{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).expect("UTF-8 output")
}

/// Stderr of a failed run; panics if it succeeded or panicked.
pub fn fails(args: &[&str]) -> String {
    let o = locfuse(args, None);
    let err = String::from_utf8(o.stderr).expect("UTF-8 output");
    assert!(!o.status.success(), "locfuse {args:?} should have failed");
    assert_eq!(o.status.code(), Some(1), "a clean error exit, not a panic: {err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// A simulated log of `duration` seconds in a fresh temporary directory.
pub fn simulated_log(duration: &str, extra: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let out = dir.path().to_str().expect("UTF-8 path");
    ok(&[&["simulate", "--duration", duration, "--seed", "3", "--out", out, "--force"], extra].concat());
    dir
}

/// A simulated log of `duration` seconds with extra options and a seed.
pub fn simulated_log_with(duration: &str, extra: &[&str], seed: u64) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let out = dir.path().to_str().expect("UTF-8 path");
    let seed = seed.to_string();
    ok(&[&["simulate", "--duration", duration, "--seed", &seed, "--out", out, "--force"], extra].concat());
    dir
}
