//! # locfuse
//!
//! The library behind the `locfuse` command line: the log directory format ([`log`], the crate
//! `locfuse-log`), the
//! simulator's output ([`simulate`]), checking logs for convention mistakes ([`check`]), fusing logs with either estimator, evaluation and the
//! reproduction of the paper's tables. The estimators themselves live in `locfuse-core`.

pub mod camera;
pub mod check;
pub mod eval;
pub mod fuse;
pub mod live;
/// The log directory format: the crate `locfuse-log`, which has none of the command line's
/// dependencies.
pub use locfuse_log as log;
pub mod plots;
pub mod reproduce;
pub mod ros;
pub mod run;
pub mod setup;
pub mod simulate;
pub mod single;
