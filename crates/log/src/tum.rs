//! TUM trajectory files: `t x y z qx qy qz qw` per line, space separated; `#` starts a comment.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use locfuse_core::pose::{Euler, euler_from_quaternion};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::LogError;
use super::csvfile::parse_stamp_nanos;

/// A pose sample of a truth or estimate file; `position` is `None` for attitude only.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSample {
    /// Stamp (ns).
    pub t_nanos: i64,
    /// Position (m), if the file has one.
    pub position: Option<Vector3<f64>>,
    /// Attitude.
    pub attitude: Euler,
}

/// A TUM file read line by line.
pub struct TumFile {
    path: PathBuf,
    lines: std::io::Lines<BufReader<super::input::Input>>,
    line: u64,
    last_t: Option<i64>,
}

impl TumFile {
    /// Open `path` (plain or gzip-compressed).
    ///
    /// # Errors
    /// It cannot be opened.
    pub fn open(path: &Path) -> Result<Self, LogError> {
        let f = super::input::Input::open(path)?;
        Ok(Self { path: path.to_path_buf(), lines: BufReader::new(f).lines(), line: 0, last_t: None })
    }

    fn err(&self, reason: String) -> LogError {
        LogError::Row { path: self.path.clone(), line: self.line, reason }
    }

    /// The 1-based line of the last sample read.
    pub fn line(&self) -> u64 {
        self.line
    }

    /// The next pose.
    ///
    /// # Errors
    /// A line that is not eight finite numbers with a unit quaternion, or time going backwards.
    pub fn next_sample(&mut self) -> Result<Option<PoseSample>, LogError> {
        loop {
            let Some(l) = self.lines.next() else { return Ok(None) };
            self.line += 1;
            let l = l.map_err(|e| LogError::Io { path: self.path.clone(), error: e })?;
            let l = l.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let t =
                l.split_whitespace().next().map(parse_stamp_nanos).transpose().map_err(|e| self.err(e))?;
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|f| f.parse::<f64>().ok().filter(|x| x.is_finite()))
                .collect::<Option<_>>()
                .ok_or_else(|| {
                    self.err(format!("`{l}` is not eight finite numbers (t x y z qx qy qz qw)"))
                })?;
            if v.len() != 8 {
                return Err(self.err(format!("{} fields where TUM has 8 (t x y z qx qy qz qw)", v.len())));
            }
            let t = t.unwrap_or_default();
            if self.last_t.is_some_and(|l| t < l) {
                return Err(self.err("time goes backwards".into()));
            }
            self.last_t = Some(t);
            let q = Quaternion::new(v[7], v[4], v[5], v[6]);
            let Some(q) = UnitQuaternion::try_new(q, 1e-9) else {
                return Err(self.err("the quaternion is zero".into()));
            };
            let e: Euler = euler_from_quaternion(&q);
            for (name, &c) in ["x", "y", "z"].iter().zip(&v[1..4]) {
                if let Some(reason) = crate::implausible_position(c) {
                    return Err(self.err(format!("{name} = {reason}")));
                }
            }
            return Ok(Some(PoseSample {
                t_nanos: t,
                position: Some(Vector3::new(v[1], v[2], v[3])),
                attitude: e,
            }));
        }
    }
}
