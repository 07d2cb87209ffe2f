//! A CSV file read row by row: header checked against the accepted column sets, every field a
//! finite number, time non-decreasing, the last line complete. The file may be gzip-compressed
//! ([`super::input`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::LogError;
use super::input::Input;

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

/// A decimal `[+-]digits[.digits]` (no exponent) read exactly to the nanosecond, digits past the
/// ninth rounded half away from zero; `None` for any other text or out of the i64 range.
/// Absolute stamps such as `1432235498.025043042` have more digits than an `f64` holds.
pub fn exact_nanos_from_text(text: &str) -> Option<i64> {
    let (neg, rest) = match text.as_bytes().first()? {
        b'-' => (true, &text[1..]),
        b'+' => (false, &text[1..]),
        _ => (false, text),
    };
    let (int, frac) = rest.split_once('.').unwrap_or((rest, ""));
    if (int.is_empty() && frac.is_empty()) || !int.bytes().chain(frac.bytes()).all(|b| b.is_ascii_digit()) {
        return None;
    }
    let mut n: i64 = 0;
    for b in int.bytes() {
        n = n.checked_mul(10)?.checked_add(i64::from(b - b'0'))?;
    }
    let mut f: i64 = 0;
    for i in 0..9 {
        f = f * 10 + frac.as_bytes().get(i).map_or(0, |b| i64::from(b - b'0'));
    }
    if frac.as_bytes().get(9).is_some_and(|b| *b >= b'5') {
        f += 1;
    }
    let t = n.checked_mul(1_000_000_000)?.checked_add(f)?;
    Some(if neg { -t } else { t })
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
    reader: csv::Reader<Input>,
    columns: Vec<String>,
    record: csv::StringRecord,
    /// The row after `record`, read ahead so that the last row is known to be the last (and its
    /// line end checked) before it is handed out; `None` before the first read.
    ahead: Option<(bool, csv::StringRecord)>,
    last_t: Option<i64>,
    line: u64,
    len: u64,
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
        let input = Input::open(path)?;
        let len =
            std::fs::metadata(path).map_err(|e| LogError::Io { path: path.to_path_buf(), source: e })?.len();
        let mut reader =
            csv::ReaderBuilder::new().has_headers(true).buffer_capacity(1 << 16).from_reader(input);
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
        if header.is_empty() {
            return Err(LogError::Row {
                path: path.to_path_buf(),
                line: 1,
                reason: "the file is empty (expected a header line)".into(),
            });
        }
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
                ahead: None,
                last_t: None,
                line: 1,
                len,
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
    /// The file's size on disk (bytes).
    pub fn len_bytes(&self) -> u64 {
        self.len
    }
    /// Bytes read from the disk so far (compressed bytes for a gzip file).
    pub fn position_bytes(&self) -> u64 {
        self.reader.get_ref().disk_bytes_read()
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
        let ahead = match self.ahead.take() {
            Some(a) => a,
            None => self.read_ahead()?,
        };
        let (more, record) = ahead;
        if !more {
            self.ahead = Some((false, record));
            if self.rows == 0 {
                return Err(LogError::Row {
                    path: self.path.clone(),
                    line: self.line,
                    reason: "no data rows after the header".into(),
                });
            }
            return Ok(None);
        }
        // The row handed out now is `record`; the one after it is read first.
        let spare = std::mem::replace(&mut self.record, record);
        self.line = self.record.position().map_or(self.line + 1, csv::Position::line);
        let next = self.read_ahead_into(spare)?;
        if !next.0 && self.reader.get_ref().last_byte() != Some(b'\n') {
            return Err(self.row_error("the last line has no line end: the file looks truncated".into()));
        }
        self.ahead = Some(next);
        let mut values = [0.0; MAX_COLUMNS];
        let mut t = 0.0;
        let mut exact_t = None;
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
                exact_t = exact_nanos_from_text(field);
            } else {
                values[i - 1] = v;
            }
        }
        let t_nanos = exact_t
            .or_else(|| nanos_from_secs(t))
            .ok_or_else(|| self.field_error(0, format!("{t} s is out of range")))?;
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

    fn read_ahead(&mut self) -> Result<(bool, csv::StringRecord), LogError> {
        self.read_ahead_into(csv::StringRecord::new())
    }

    /// Read the next record into `record`; `false` at the end of the file.
    fn read_ahead_into(
        &mut self,
        mut record: csv::StringRecord,
    ) -> Result<(bool, csv::StringRecord), LogError> {
        let more = self.reader.read_record(&mut record).map_err(|e| {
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
        Ok((more, record))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn exact_stamps() {
        assert_eq!(exact_nanos_from_text("1432235498.025043042"), Some(1_432_235_498_025_043_042));
        assert_eq!(exact_nanos_from_text("-0.5"), Some(-500_000_000));
        assert_eq!(exact_nanos_from_text("+2"), Some(2_000_000_000));
        assert_eq!(exact_nanos_from_text(".000000001"), Some(1));
        assert_eq!(exact_nanos_from_text("0.0000000015"), Some(2), "rounded half away from zero");
        assert_eq!(exact_nanos_from_text("1e3"), None, "exponents take the f64 path");
        assert_eq!(exact_nanos_from_text("."), None);
        assert_eq!(exact_nanos_from_text("99999999999999999999"), None);
    }

    proptest! {
        /// The text `secs_text` writes reads back to the very nanosecond.
        #[test]
        fn stamps_round_trip(t in -4_000_000_000_000_000_000i64..4_000_000_000_000_000_000) {
            prop_assert_eq!(exact_nanos_from_text(&crate::log::write::secs_text(t)), Some(t));
        }
    }
}
