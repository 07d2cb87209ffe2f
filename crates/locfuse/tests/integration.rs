//! Integration tests of the `locfuse` binary: one test binary (ripgrep's layout).

mod broad;
mod check;
mod cli;
mod fuse;
mod reproduce;
mod util;
