//! Integration tests of the `locfuse` binary: one test binary (ripgrep's layout).

mod broad;
mod check;
mod cli;
mod faults;
mod fuse;
mod fuzz;
mod landmarks;
mod live;
mod output;
mod reproduce;
mod ros;
mod util;
