//! Integration tests of the `locfuse` binary: one test binary (ripgrep's layout).

mod reproduce;
mod util;
