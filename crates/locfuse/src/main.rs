//! The `locfuse` command line (in progress).
fn main() {}
