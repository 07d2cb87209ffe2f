//! Integration tests of the `locfuse` binary: one test binary (ripgrep's layout).

mod broad;
mod cli;
mod fuse;
mod reproduce;
mod ros;
mod util;
