//! A CSV file read row by row: header checked against the accepted column sets, every field a
//! finite number, time non-decreasing, the last line complete.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use super::LogError;

/// Most columns of any file of the format.
pub const MAX_COLUMNS: usize = 13;

/// One parsed row: the stamp and the other columns in order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    /// `t` in integer nanoseconds.
    pub t_nanos: i64,
    /// The columns after `t` (only the first `columns − 1` are meaningful).
    pub values: [f64; MAX_COLUMNS],
}

/// Seconds to integer nanoseconds; `None` out of the i64 range.
pub fn nanos_from_secs(t: f64) -> Option<i64> {
    let n = (t * 1e9).round();
    #[expect(clippy::cast_possible_truncation, reason = "range checked just before")]
    (n.abs() < 9.0e18).then_some(n as i64)
}

/// A CSV file of the log format, read one row at a time.
pub struct CsvFile {
    path: PathBuf,
    reader: csv::Reader<BufReader<File>>,
    columns: Vec<String>,
    record: csv::StringRecord,
    last_t: Option<i64>,
    line: u64,
    len: u64,
    ends_with_newline: bool,
    rows: u64,
    allow_empty: bool,
}

impl CsvFile {
    /// Open `path`, whose header must be one of `accepted` (column names, in order); returns
    /// the file and the index of the matching set.
    ///
    /// # Errors
    /// A missing or empty file, or a header that is none of the accepted ones.
    pub fn open(path: &Path, accepted: &[&[&str]]) -> Result<(Self, usize), LogError> {
        let io = |e| LogError::Io { path: path.to_path_buf(), source: e };
        let mut f = File::open(path).map_err(io)?;
        let len = f.metadata().map_err(io)?.len();
        if len == 0 {
            return Err(LogError::Row {
                path: path.to_path_buf(),
                line: 1,
                reason: "the file is empty (expected a header line)".into(),
            });
        }
        let mut last = [0u8; 1];
        f.seek(SeekFrom::End(-1)).map_err(io)?;
        f.read_exact(&mut last).map_err(io)?;
        f.seek(SeekFrom::Start(0)).map_err(io)?;
        let mut reader =
            csv::ReaderBuilder::new().has_headers(true).from_reader(BufReader::with_capacity(1 << 16, f));
        let header: Vec<String> = reader
            .headers()
            .map_err(|e| LogError::Row {
                path: path.to_path_buf(),
                line: 1,
                reason: format!("unreadable header: {e}"),
            })?
            .iter()
            .map(|h| h.trim().to_owned())
            .collect();
        let which = accepted
            .iter()
            .position(|set| set.len() == header.len() && set.iter().zip(&header).all(|(a, b)| a == b));
        let Some(which) = which else {
            let want: Vec<String> = accepted.iter().map(|s| s.join(",")).collect();
            let missing: Vec<&str> =
                accepted[0].iter().filter(|c| !header.iter().any(|h| h == *c)).copied().collect();
            let extra: Vec<&str> = header
                .iter()
                .filter(|h| !accepted.iter().any(|s| s.contains(&h.as_str())))
                .map(String::as_str)
                .collect();
            let mut reason = format!("header `{}` is not {}", header.join(","), want.join(" or "));
            if !missing.is_empty() {
                let _ = write!(reason, "; missing column(s) {}", missing.join(", "));
            }
            if !extra.is_empty() {
                let _ = write!(reason, "; unexpected column(s) {}", extra.join(", "));
            }
            return Err(LogError::Row { path: path.to_path_buf(), line: 1, reason });
        };
        Ok((
            Self {
                path: path.to_path_buf(),
                reader,
                columns: header,
                record: csv::StringRecord::new(),
                last_t: None,
                line: 1,
                len,
                ends_with_newline: last[0] == b'\n',
                rows: 0,
                allow_empty: false,
            },
            which,
        ))
    }

    /// Let empty fields other than `t` through as NaN (the position columns of an
    /// attitude-only estimate).
    pub fn allow_empty(&mut self, yes: bool) {
        self.allow_empty = yes;
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// The 1-based line of the last row read.
    pub fn line(&self) -> u64 {
        self.line
    }
    /// The file's size (bytes).
    pub fn len_bytes(&self) -> u64 {
        self.len
    }
    /// Bytes read so far.
    pub fn position_bytes(&self) -> u64 {
        self.reader.position().byte()
    }

    /// An error about the current row.
    pub fn row_error(&self, reason: String) -> LogError {
        LogError::Row { path: self.path.clone(), line: self.line, reason }
    }
    /// An error about column `index` of the current row.
    pub fn field_error(&self, index: usize, reason: String) -> LogError {
        LogError::Field {
            path: self.path.clone(),
            line: self.line,
            column: self.columns.get(index).cloned().unwrap_or_default(),
            reason,
        }
    }

    /// The next row, `None` at the end.
    ///
    /// # Errors
    /// A row with the wrong number of fields, a field that is not a finite number, time going
    /// backwards, a last line without its line end (a truncated file), or a file with no rows.
    pub fn next_row(&mut self) -> Result<Option<Row>, LogError> {
        let more = self.reader.read_record(&mut self.record).map_err(|e| {
            let line = e.position().map_or(self.line + 1, csv::Position::line);
            let reason = match e.kind() {
                csv::ErrorKind::UnequalLengths { expected_len, len, .. } => {
                    format!(
                        "{len} fields where the header has {expected_len} (a truncated or malformed line)"
                    )
                }
                _ => e.to_string(),
            };
            LogError::Row { path: self.path.clone(), line, reason }
        })?;
        if !more {
            if self.rows == 0 {
                return Err(LogError::Row {
                    path: self.path.clone(),
                    line: self.line,
                    reason: "no data rows after the header".into(),
                });
            }
            return Ok(None);
        }
        self.line = self.record.position().map_or(self.line + 1, csv::Position::line);
        if !self.ends_with_newline && self.reader.position().byte() >= self.len {
            return Err(self.row_error("the last line has no line end: the file looks truncated".into()));
        }
        let mut values = [0.0; MAX_COLUMNS];
        let mut t = 0.0;
        for (i, field) in self.record.iter().map(str::trim).enumerate() {
            if i > 0 && self.allow_empty && field.is_empty() {
                values[i - 1] = f64::NAN;
                continue;
            }
            let v: f64 =
                field.parse().map_err(|_| self.field_error(i, format!("`{field}` is not a number")))?;
            if !v.is_finite() {
                return Err(self.field_error(i, format!("`{field}` is not finite")));
            }
            if i == 0 {
                t = v;
            } else {
                values[i - 1] = v;
            }
        }
        let t_nanos =
            nanos_from_secs(t).ok_or_else(|| self.field_error(0, format!("{t} s is out of range")))?;
        if let Some(last) = self.last_t
            && t_nanos < last
        {
            return Err(
                self.field_error(0, format!("time goes backwards: {t} s after {} s", last as f64 * 1e-9))
            );
        }
        self.last_t = Some(t_nanos);
        self.rows += 1;
        Ok(Some(Row { t_nanos, values }))
    }
}
