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
