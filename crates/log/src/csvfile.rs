//! A CSV file read row by row: header checked against the accepted column sets, every field a
//! finite number, time non-decreasing, the last line complete. The file may be gzip-compressed
//! ([`super::input`]).

use std::fmt::Write as _;
use std::io::Read as _;
use std::path::{Path, PathBuf};

use locfuse_core::estimator::Secs;

use super::LogError;
use super::input::Input;

/// Most columns of any file of the format.
pub const MAX_COLUMNS: usize = 13;

/// The header of a CSV file, each name trimmed.
///
/// # Errors
/// An unreadable header line, naming `path` and line 1.
pub fn read_header<R: std::io::Read>(
    reader: &mut csv::Reader<R>,
    path: &Path,
) -> Result<Vec<String>, LogError> {
    Ok(reader
        .headers()
        .map_err(|e| LogError::Row {
            path: path.to_path_buf(),
            line: 1,
            reason: format!("unreadable header: {e}"),
        })?
        .iter()
        .map(|h| h.trim().to_owned())
        .collect())
}

/// One parsed row: the stamp and the other columns in order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    /// `t` in integer nanoseconds.
    pub t_nanos: i64,
    /// The columns after `t` (only the first `columns − 1` are meaningful).
    pub values: [f64; MAX_COLUMNS],
}

/// A duration given as `f64` seconds (a `robot.toml` value, not a stamp) in integer
/// nanoseconds; `None` out of the i64 range.
pub fn nanos_from_secs(t: f64) -> Option<i64> {
    let n = (t * 1e9).round();
    #[expect(clippy::cast_possible_truncation, reason = "range checked just before")]
    (n.abs() < 9.0e18).then_some(n as i64)
}

/// The error of a stamp beyond the range of `i64` nanoseconds (±9.2·10⁹ s, about 292 years):
/// the column `t` is in seconds, and stamps in ms, µs or ns read as seconds are this large, so
/// the message gives each reading of it and the factor that undoes it.
fn out_of_range(text: &str) -> String {
    let value = text.parse::<f64>().ok();
    // A long text (a thousand digits) is written short.
    let shown = match value {
        Some(v) if text.len() > 24 => locfuse_core::Short(v).to_string(),
        _ => text.to_owned(),
    };
    let mut msg = format!("{shown} s is out of range (beyond ±9.2e9 s: t is in seconds)");
    if let Some(v) = value.map(f64::abs)
        && v.is_finite()
    {
        // Only the readings that are stamps themselves (within ±9.2e9 s).
        let readings: Vec<String> = [("ns", 1e9), ("µs", 1e6), ("ms", 1e3)]
            .iter()
            .filter(|(_, f)| v / f < 9.2e9)
            .map(|(unit, f)| format!("as {unit}, {} (divide the column by {f:e})", human_secs(v / f)))
            .collect();
        if !readings.is_empty() {
            let _ = write!(msg, "; if the stamps are not seconds: {}", readings.join("; "));
        }
    }
    msg
}

/// A duration in s as a person reads it: seconds, hours, days or years.
fn human_secs(s: f64) -> String {
    const DAY: f64 = 86_400.0;
    if s < 3_600.0 {
        format!("{s:.3} s")
    } else if s < DAY {
        format!("{:.1} h", s / 3_600.0)
    } else if s < 365.25 * DAY {
        format!("{:.1} days", s / DAY)
    } else {
        format!("{:.1} years", s / (365.25 * DAY))
    }
}

/// A field's text for a message: whole up to 40 characters, else its first 32 and its length
/// (a glitching line of megabytes, or a number of a thousand digits, is not echoed whole).
pub fn shown_text(text: &str) -> String {
    const WHOLE: usize = 40;
    const HEAD: usize = 32;
    let n = text.chars().count();
    if n <= WHOLE {
        return text.to_owned();
    }
    let head: String = text.chars().take(HEAD).collect();
    format!("{head}… ({n} characters)")
}

/// A decimal number of seconds (`12`, `-0.5`, `1700000000.005`, `1.5e-3`) as integer
/// nanoseconds, exactly: the text is read digit by digit, never through `f64` (which would turn
/// `1700000000.005` into `1700000000.005000192`). Digits below the nanosecond are rounded to the
/// nearest nanosecond, halves away from zero.
///
/// # Errors
/// Not a decimal number, or out of the range of `i64` nanoseconds (about ±292 years).
pub fn parse_stamp_nanos(text: &str) -> Result<i64, String> {
    if let Some(ns) = plain_stamp_nanos(text.as_bytes()) {
        return Ok(ns);
    }
    let bad = || format!("`{}` is not a number of seconds", shown_text(text));
    let (neg, rest) = match text.as_bytes().first() {
        Some(b'-') => (true, &text[1..]),
        Some(b'+') => (false, &text[1..]),
        _ => (false, text),
    };
    let (mantissa, exp) = match rest.find(['e', 'E']) {
        Some(i) => (&rest[..i], rest[i + 1..].parse::<i32>().map_err(|_| bad())?),
        None => (rest, 0),
    };
    let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    if (int.is_empty() && frac.is_empty()) || !int.bytes().chain(frac.bytes()).all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let frac = frac.trim_end_matches('0');
    let digits = int.trim_start_matches('0').bytes().chain(frac.bytes());
    // value = D · 10^(exp − |frac|) s = D · 10^scale ns
    let scale = i64::from(exp) - i64::try_from(frac.len()).map_err(|_| bad())? + 9;
    let range = || out_of_range(text);
    let mut d: u128 = 0;
    for b in digits {
        d = d.checked_mul(10).and_then(|x| x.checked_add(u128::from(b - b'0'))).ok_or_else(range)?;
    }
    let ns = if d == 0 {
        0
    } else if scale >= 0 {
        let p = 10u128.checked_pow(u32::try_from(scale).map_err(|_| range())?).ok_or_else(range)?;
        d.checked_mul(p).ok_or_else(range)?
    } else if scale < -38 {
        0
    } else {
        let p = 10u128.pow(u32::try_from(-scale).map_err(|_| range())?);
        (d + p / 2) / p
    };
    let ns = i128::try_from(ns).map_err(|_| range())?;
    i64::try_from(if neg { -ns } else { ns }).map_err(|_| range())
}

/// The common case of [`parse_stamp_nanos`], in one pass: `SECONDS.FRACTION` with at most ten
/// digits of seconds (Unix time has ten) and nine of fraction (what every writer of the format
/// writes); `None` for anything else (signs, exponents, longer numbers, a stamp beyond the
/// range of `i64` nanoseconds, what is not a number), which the general reading then takes.
fn plain_stamp_nanos(text: &[u8]) -> Option<i64> {
    let dot = text.iter().position(|&b| b == b'.')?;
    let (int, frac) = (&text[..dot], &text[dot + 1..]);
    if int.is_empty() || int.len() > 10 || frac.len() > 9 {
        return None;
    }
    let digits =
        |d: &[u8]| d.iter().try_fold(0i64, |n, &b| b.is_ascii_digit().then(|| n * 10 + i64::from(b - b'0')));
    // The digits alone fit (below 10^10 s, below 10^9 ns); the seconds in nanoseconds do up to
    // 9.2e9 s, which is checked.
    let scale = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000, 10_000_000, 100_000_000, 1_000_000_000];
    digits(int)?.checked_mul(1_000_000_000)?.checked_add(digits(frac)? * scale[9 - frac.len()])
}

/// `field` without leading and trailing white space ([`str::trim`]), the common case (a field
/// that starts and ends with a visible ASCII character) without looking further.
fn trim(field: &str) -> &str {
    match (field.as_bytes().first(), field.as_bytes().last()) {
        (Some(a), Some(b)) if a.is_ascii_graphic() && b.is_ascii_graphic() => field,
        _ => field.trim(),
    }
}

/// A field of a plain line ([`Plain`]: visible ASCII and spaces) without its leading and
/// trailing spaces: what [`trim`] gives for such a field.
fn trim_plain(field: &[u8]) -> &[u8] {
    match (field.first(), field.last()) {
        (Some(a), Some(b)) if a.is_ascii_graphic() && b.is_ascii_graphic() => field,
        _ => field.trim_ascii(),
    }
}

/// A number as [`str::parse::<f64>`] reads it (the same grammar, `inf` and `nan` included, and
/// the same correctly rounded value), by `fast-float2`, which takes about two thirds of the time.
fn parse_f64(field: &[u8]) -> Result<f64, ()> {
    fast_float2::parse(field).map_err(|_| ())
}

/// The fields of one row (`t` first) parsed: `t` to the nanosecond and not before `last_t`
/// (which it then becomes), every other field a finite number (or, with `allow_empty`, empty:
/// NaN). `err(column, reason)` makes the errors.
///
/// # Errors
/// A field that is not a number or not finite, time going backwards.
pub fn parse_row<'a>(
    fields: impl Iterator<Item = &'a str>,
    allow_empty: bool,
    last_t: &mut Option<i64>,
    err: &dyn Fn(usize, String) -> LogError,
) -> Result<Row, LogError> {
    parse_fields(fields.map(|f| trim(f).as_bytes()), allow_empty, last_t, err)
}

/// [`parse_row`] of fields already trimmed, as bytes of UTF-8 text (a plain line's are read
/// without checking that they are: they are ASCII).
fn parse_fields<'a>(
    fields: impl Iterator<Item = &'a [u8]>,
    allow_empty: bool,
    last_t: &mut Option<i64>,
    err: &dyn Fn(usize, String) -> LogError,
) -> Result<Row, LogError> {
    let text = |field: &[u8]| shown_text(&String::from_utf8_lossy(field));
    let mut values = [0.0; MAX_COLUMNS];
    let mut t_nanos = 0;
    for (i, field) in fields.enumerate() {
        if i == 0 {
            t_nanos = match plain_stamp_nanos(field) {
                Some(ns) => ns,
                None => parse_stamp_nanos(&String::from_utf8_lossy(field)).map_err(|e| err(0, e))?,
            };
            continue;
        }
        if allow_empty && field.is_empty() {
            values[i - 1] = f64::NAN;
            continue;
        }
        let v = parse_f64(field).map_err(|()| err(i, format!("`{}` is not a number", text(field))))?;
        if !v.is_finite() {
            return Err(err(i, format!("`{}` is not finite", text(field))));
        }
        values[i - 1] = v;
    }
    if let Some(last) = *last_t
        && t_nanos < last
    {
        return Err(err(0, format!("time goes backwards: {} s after {} s", Secs(t_nanos), Secs(last))));
    }
    *last_t = Some(t_nanos);
    Ok(Row { t_nanos, values })
}

/// What [`Plain::scan`] found at a place of the text.
enum Scan {
    /// A plain line of the expected number of fields: its length (without the `\n`) and the
    /// end of each field, from the line's start.
    Line(usize, [usize; MAX_COLUMNS]),
    /// The clean end of the text.
    End,
    /// Anything else: for the csv crate's reader.
    Odd,
}

/// The reading of the rows of a CSV file while its lines are plain: visible ASCII and spaces,
/// no quotes, no `\r`, not empty, the header's number of fields, each ended by `\n`. For such
/// lines the csv crate's reader returns the text between the commas, so this reading gives the
/// same rows, at a fraction of the cost; at the first line that is not plain, or an I/O error,
/// [`CsvFile`] hands the rest of the file to the csv crate's reader, which then reports what is
/// wrong exactly as before.
struct Plain {
    input: Input,
    buf: Vec<u8>,
    /// The unread text is `buf[start..end]`.
    start: usize,
    end: usize,
    eof: bool,
    /// The line after the current one, already scanned (its length and field ends).
    next: Option<(usize, [usize; MAX_COLUMNS])>,
    /// The 1-based line of the next row.
    line: u64,
    /// The rows read so far (given out or refused).
    records: u64,
}

/// The plain line at the start of `text` with `n` fields (see [`Scan::Line`]); `None` when
/// `text` holds no complete line.
fn scan_line(text: &[u8], n: usize) -> Option<Scan> {
    let len = memchr::memchr(b'\n', text)?;
    let line = &text[..len];
    // One pass without branches over the line (which the compiler vectorises).
    let odd = line.iter().fold(0, |odd, &b| odd | u8::from(!(b' '..=b'~').contains(&b) || b == b'"'));
    if len == 0 || odd != 0 {
        return Some(Scan::Odd);
    }
    let mut ends = [0; MAX_COLUMNS];
    let mut k = 0;
    // The commas, eight bytes at a time (the fields are short: a search per comma would cost
    // more than this pass).
    let (words, tail) = line.as_chunks::<8>();
    let mut last = [0; 8];
    last[..tail.len()].copy_from_slice(tail);
    for (j, w) in words.iter().chain(core::iter::once(&last)).enumerate() {
        let mut commas = bytes_equal(u64::from_le_bytes(*w), b',');
        while commas != 0 {
            if k + 1 >= n {
                return Some(Scan::Odd);
            }
            ends[k] = 8 * j + (commas.trailing_zeros() / 8) as usize;
            k += 1;
            commas &= commas - 1;
        }
    }
    if k + 1 != n {
        return Some(Scan::Odd);
    }
    ends[k] = len;
    Some(Scan::Line(len, ends))
}

/// The bytes of `w` that equal `b`: bit 7 of each such byte set, every other bit clear (no
/// carry crosses a byte, so there are no false positives).
fn bytes_equal(w: u64, b: u8) -> u64 {
    const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    let x = w ^ (u64::from(b) * 0x0101_0101_0101_0101);
    // A byte's bit 7 ends up clear iff the byte of `x` is non-zero: its low seven bits carry
    // into bit 7 when added to 0x7f, or bit 7 is set already.
    !(((x & LOW7) + LOW7) | x | LOW7)
}

impl Plain {
    /// The text after the header (`header_bytes` long, ending with `\n` and not `\r\n`), the
    /// next row being on line `line`; `None` for any other header.
    fn after_header(path: &Path, header_bytes: u64, line: u64) -> Option<Self> {
        let mut p = Self {
            input: Input::open(path).ok()?,
            buf: vec![0; 1 << 16],
            start: 0,
            end: 0,
            eof: false,
            next: None,
            line,
            records: 0,
        };
        if !std::fs::metadata(path).ok()?.is_file() {
            // A pipe cannot be read again from its start.
            return None;
        }
        let header = usize::try_from(header_bytes).ok()?;
        while p.end < header && !p.eof {
            p.more().ok()?;
        }
        let text = p.buf.get(..header)?;
        if !text.ends_with(b"\n") || text.ends_with(b"\r\n") {
            return None;
        }
        p.start = header;
        Some(p)
    }

    /// Read more text after `end`, moving the unread text to the front first.
    fn more(&mut self) -> std::io::Result<()> {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        if self.end == self.buf.len() {
            self.buf.resize(2 * self.buf.len(), 0);
        }
        let n = self.input.read(&mut self.buf[self.end..])?;
        self.end += n;
        self.eof = n == 0;
        Ok(())
    }

    /// What the text holds `from` bytes after the unread start: a plain line of `n` fields, the
    /// clean end, or something else.
    fn scan(&mut self, from: usize, n: usize) -> Scan {
        loop {
            if let Some(s) = scan_line(&self.buf[self.start + from..self.end], n) {
                return s;
            }
            if self.eof {
                return if self.start + from == self.end { Scan::End } else { Scan::Odd };
            }
            if self.more().is_err() {
                return Scan::Odd;
            }
        }
    }
}

/// The input of the csv crate's reader, noting where its lines end: the crate's own line
/// numbers lag by one after a line ended by `\r\n` (BurntSushi/rust-csv#395: every error of a
/// CRLF file named the line before), so a record's line is taken from its byte offset here.
struct Lines {
    input: Input,
    /// Bytes handed to the reader so far.
    offset: u64,
    /// The offsets of the `\r` and `\n` bytes handed over (and whether each is `\n`) that no
    /// query has passed yet.
    ends: std::collections::VecDeque<(u64, bool)>,
    /// The `\n`s passed.
    counted: u64,
}

impl std::io::Read for Lines {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.input.read(buf)?;
        let (offset, text) = (self.offset, &buf[..n]);
        self.ends
            .extend(memchr::memchr2_iter(b'\r', b'\n', text).map(|i| (offset + i as u64, text[i] == b'\n')));
        self.offset += n as u64;
        Ok(n)
    }
}

impl Lines {
    /// The 1-based line of a record the csv crate places at byte `at` (at or after the last
    /// such query's): the crate may place it on the line ends before it (the `\n` of a `\r\n`
    /// line, a blank line), so its text starts at the first byte from `at` on that is neither
    /// `\r` nor `\n`, and its line is one more than the `\n`s before that.
    fn line_at(&mut self, at: u64) -> u64 {
        let mut start = at;
        while let Some(&(o, newline)) = self.ends.front() {
            if o > start {
                break;
            }
            if o == start {
                start += 1;
            }
            self.counted += u64::from(newline);
            self.ends.pop_front();
        }
        self.counted + 1
    }
}

/// A CSV file of the log format, read one row at a time.
pub struct CsvFile {
    path: PathBuf,
    reader: csv::Reader<Lines>,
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
    /// The reading of plain lines ([`Plain`]), while they are; the csv crate's `reader` then
    /// takes over after the rows it gave.
    plain: Option<Box<Plain>>,
}

impl CsvFile {
    /// Open `path`, whose header must be one of `accepted` (column names, in order); returns
    /// the file and the index of the matching set.
    ///
    /// # Errors
    /// A missing or empty file, or a header that is none of the accepted ones.
    pub fn open(path: &Path, accepted: &[&[&str]]) -> Result<(Self, usize), LogError> {
        let input = Lines {
            input: Input::open(path)?,
            offset: 0,
            ends: std::collections::VecDeque::new(),
            counted: 0,
        };
        let len =
            std::fs::metadata(path).map_err(|e| LogError::Io { path: path.to_path_buf(), error: e })?.len();
        let mut reader =
            csv::ReaderBuilder::new().has_headers(true).buffer_capacity(1 << 16).from_reader(input);
        let header = read_header(&mut reader, path)?;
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
        let after = reader.position();
        let plain = Plain::after_header(path, after.byte(), after.line()).map(Box::new);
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
                plain,
            },
            which,
        ))
    }

    /// Let empty fields other than `t` through as NaN (the position columns of an
    /// attitude-only estimate).
    pub fn allow_empty(&mut self, yes: bool) {
        self.allow_empty = yes;
    }

    /// The header's column names.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }
    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// The stamp of the last row read (ns).
    pub fn last_stamp(&self) -> Option<i64> {
        self.last_t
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
        match &self.plain {
            Some(p) => p.input.disk_bytes_read(),
            None => self.reader.get_ref().input.disk_bytes_read(),
        }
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
        if self.plain.is_some() {
            if let Some(row) = self.next_plain() {
                return row;
            }
            self.leave_plain()?;
        }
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
        self.line = match self.record.position() {
            Some(p) => self.reader.get_mut().line_at(p.byte()),
            None => self.line + 1,
        };
        let next = self.read_ahead_into(spare)?;
        if !next.0 && self.reader.get_ref().input.last_byte() != Some(b'\n') {
            return Err(self.row_error("the last line has no line end: the file looks truncated".into()));
        }
        self.ahead = Some(next);
        let mut last_t = self.last_t;
        let row =
            parse_row(self.record.iter(), self.allow_empty, &mut last_t, &|i, e| self.field_error(i, e))?;
        self.last_t = last_t;
        self.rows += 1;
        Ok(Some(row))
    }

    /// The next row by [`Plain`], `None` where its lines end: the next line, or the one after
    /// it, is not plain (the csv crate's reader reads a row ahead, and reports what is wrong
    /// with that one first). A row whose fields are wrong fails here as it would there.
    fn next_plain(&mut self) -> Option<Result<Option<Row>, LogError>> {
        let n = self.columns.len();
        let p = self.plain.as_mut()?;
        let (len, ends) = match p.next.take() {
            Some(line) => line,
            None => match p.scan(0, n) {
                Scan::Line(len, ends) => (len, ends),
                Scan::End if self.rows > 0 => return Some(Ok(None)),
                Scan::End | Scan::Odd => return None,
            },
        };
        match p.scan(len + 1, n) {
            Scan::Line(len, ends) => p.next = Some((len, ends)),
            Scan::End => {}
            Scan::Odd => return None,
        }
        self.line = p.line;
        let p = self.plain.as_ref()?;
        let text = &p.buf[p.start..p.start + len];
        let mut from = 0;
        let fields = ends[..n].iter().map(|&end| {
            let field = trim_plain(&text[from..end]);
            from = end + 1;
            field
        });
        let mut last_t = self.last_t;
        let row = parse_fields(fields, self.allow_empty, &mut last_t, &|i, e| self.field_error(i, e));
        let p = self.plain.as_mut()?;
        p.start += len + 1;
        p.line += 1;
        p.records += 1;
        if row.is_ok() {
            self.last_t = last_t;
            self.rows += 1;
        }
        Some(row.map(Some))
    }

    /// Hand the file to the csv crate's reader: it skips the rows [`Plain`] gave.
    fn leave_plain(&mut self) -> Result<(), LogError> {
        let records = self.plain.take().map_or(0, |p| p.records);
        let mut record = std::mem::take(&mut self.record);
        for k in 0..records {
            record = self.read_ahead_into(record)?.1;
            // The line ends of the rows skipped are counted as they go, not kept (they grew
            // with the file: 130 MB for 4 M rows before a quoted field).
            if k % 4096 == 4095 || k + 1 == records {
                let at = self.reader.position().byte();
                self.reader.get_mut().line_at(at);
            }
        }
        self.record = record;
        Ok(())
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
            if let csv::ErrorKind::Io(io) = e.kind() {
                // The input failed (a gzip stream cut short), not a line: named after the last
                // line read (it named the line after the file's last).
                return LogError::Row {
                    path: self.path.clone(),
                    line: self.line,
                    reason: format!("after this line, {io}"),
                };
            }
            let line = match e.position() {
                Some(p) => self.reader.get_mut().line_at(p.byte()),
                None => self.line + 1,
            };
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
    use super::parse_stamp_nanos;
    use proptest::prelude::*;

    /// `parse_f64` and `str::parse::<f64>` agree on `text`: the same bits, or both refuse it.
    fn reads_as_std(text: &str) -> Result<(), TestCaseError> {
        let std = text.parse::<f64>().map(f64::to_bits).map_err(|_| ());
        prop_assert_eq!(super::parse_f64(text.as_bytes()).map(f64::to_bits), std, "{:?}", text);
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        /// `parse_f64` accepts what `str::parse::<f64>` accepts, with the same bits, and
        /// refuses what it refuses: text made of the characters of numbers and their
        /// near misses.
        #[test]
        fn parse_f64_reads_as_std_does(text in "[0-9.eE+-]{0,24}|[-+]?(inf|infinity|nan|NaN|INF|Infinity|in|na|1e|e1|\\.e1|0x1|1_0)") {
            reads_as_std(&text)?;
        }

        /// The one-pass reading of a stamp agrees with the general one wherever it reads one,
        /// and leaves to it only what is beyond `i64`'s nanoseconds: seconds of up to eleven
        /// digits (Unix time has ten), fractions of up to ten.
        #[test]
        fn plain_stamps_read_as_the_general_reading_does(int in "[0-9]{1,11}", frac in "[0-9]{0,10}") {
            let text = format!("{int}.{frac}");
            let general = parse_stamp_nanos(&format!("+{text}"));
            match super::plain_stamp_nanos(text.as_bytes()) {
                Some(ns) => prop_assert_eq!(Ok(ns), general, "{}", text),
                None => prop_assert!(
                    int.len() > 10 || frac.len() > 9 || general.is_err(),
                    "{} left to the general reading, which gives {:?}", text, general
                ),
            }
        }

        /// The same for well-formed numbers of every size.
        #[test]
        fn parse_f64_reads_numbers_as_std_does(bits in any::<u64>(), digits in 1usize..25) {
            let v = f64::from_bits(bits);
            for text in [format!("{v}"), format!("{v:e}"), format!("{v:.digits$e}"), format!("{:.digits$}", v % 1e6)] {
                reads_as_std(&text)?;
            }
        }
    }

    /// Errors name the same line in a file with `\r\n` line ends as with `\n` (the csv crate's
    /// line numbers lag by one after a `\r\n` line: every error of such a file named the line
    /// before, a bad first row the header), for a bad field, a wrong number of fields, a stamp
    /// going back, and a bad row after a blank line.
    #[test]
    fn errors_name_the_same_line_with_crlf_line_ends() {
        let dir = tempfile::tempdir().unwrap();
        let rows: Vec<String> = (0..1200).map(|i| format!("{i}.0,{i}")).collect();
        let cases: [(usize, &str, u64); 4] =
            [(999, "999.0,abc", 1001), (0, "0.0,abc", 2), (500, "500.0", 502), (700, "1.0,7", 702)];
        for (row, text, line) in cases {
            let mut lines = rows.clone();
            lines[row] = text.to_owned();
            for end in ["\n", "\r\n"] {
                let path = dir.path().join("f.csv");
                std::fs::write(&path, format!("t,a{end}{}{end}", lines.join(end))).unwrap();
                let (mut f, _) = super::CsvFile::open(&path, &[&["t", "a"]]).unwrap();
                let e = loop {
                    match f.next_row() {
                        Ok(Some(_)) => {}
                        Ok(None) => panic!("{text:?} {end:?}: no error"),
                        Err(e) => break e,
                    }
                };
                let want = format!("f.csv:{line}:");
                assert!(e.to_string().contains(&want), "{text:?} {end:?}: {e} (want line {line})");
            }
        }
        // A blank line before the bad row.
        for end in ["\n", "\r\n"] {
            let path = dir.path().join("g.csv");
            std::fs::write(&path, format!("t,a{end}1.0,1{end}{end}2.0,x{end}")).unwrap();
            let (mut f, _) = super::CsvFile::open(&path, &[&["t", "a"]]).unwrap();
            let e = std::iter::from_fn(|| Some(f.next_row())).find_map(Result::err).unwrap();
            assert!(e.to_string().contains("g.csv:4:"), "{end:?}: {e}");
        }
    }

    /// A gzip file cut in its trailer (every line read, the end of the stream missing) is
    /// named after its last line, not at the line after it (`:8003` of an 8 002-line file).
    #[test]
    fn a_cut_gzip_stream_is_named_after_the_last_line() {
        use std::io::Write as _;
        let dir = tempfile::tempdir().unwrap();
        let rows = (0..999).map(|i| format!("{i}.0,{i}")).collect::<Vec<_>>().join("\n") + "\n";
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        enc.write_all(format!("t,a\n{rows}").as_bytes()).unwrap();
        let z = enc.finish().unwrap();
        let path = dir.path().join("f.csv.gz");
        std::fs::write(&path, &z[..z.len() - 4]).unwrap();
        let (mut f, _) = super::CsvFile::open(&path, &[&["t", "a"]]).unwrap();
        let e = std::iter::from_fn(|| Some(f.next_row())).find_map(Result::err).unwrap().to_string();
        assert!(e.contains("f.csv.gz:1000: after this line, the gzip data is truncated or corrupt"), "{e}");
    }

    /// A long field is named short in its error (a 400-digit number was echoed whole, and a
    /// glitching line of megabytes would be); a long stamp is still read whole.
    #[test]
    fn long_fields_are_named_short() {
        let err =
            |i: usize, reason: String| super::LogError::Row { path: "f.csv".into(), line: i as u64, reason };
        let digits = "9".repeat(400);
        let mut last = None;
        let e = super::parse_row(["1.0", digits.as_str()].into_iter(), false, &mut last, &err).unwrap_err();
        let e = e.to_string();
        assert!(e.contains(&format!("`{}… (400 characters)` is not finite", &digits[..32])), "{e}");
        assert!(e.len() < 200, "{e}");
        let e =
            super::parse_row(["x".repeat(50).as_str(), "1"].into_iter(), false, &mut last, &err).unwrap_err();
        assert!(e.to_string().contains("… (50 characters)` is not a number of seconds"), "{e}");
        // 12 + 39 digits: beyond the one-pass reading, rounded to the nanosecond.
        let long_stamp = format!("12.{}", "0".repeat(39));
        assert!(long_stamp.len() > 40);
        let row = super::parse_row([long_stamp.as_str(), "1"].into_iter(), false, &mut None, &err).unwrap();
        assert_eq!(row.t_nanos, 12_000_000_000);
        assert_eq!(super::shown_text("short"), "short");
    }

    #[test]
    fn stamps_are_read_to_the_nanosecond_without_floating_point() {
        for (text, ns) in [
            ("0", 0),
            ("12", 12_000_000_000),
            ("-0.5", -500_000_000),
            ("+.25", 250_000_000),
            ("7.", 7_000_000_000),
            ("1700000000.005", 1_700_000_000_005_000_000),
            ("1700000000.123456789", 1_700_000_000_123_456_789),
            ("1.5e-3", 1_500_000),
            ("2E2", 200_000_000_000),
            ("0.0000000014", 1),
            ("0.0000000015", 2),
            ("-0.0000000015", -2),
            ("1.000000000000000000000000000000000000000000000", 1_000_000_000),
            ("9223372036.854775807", i64::MAX),
            ("-9223372036.854775808", i64::MIN),
            ("1e-60", 0),
        ] {
            assert_eq!(parse_stamp_nanos(text), Ok(ns), "{text}");
        }
        // The one-pass reading of the common form agrees with the general one.
        for text in [
            "0.0",
            "0.005000000",
            "999999999.999999999",
            "12.5",
            "000000001.000000001",
            "3.",
            "1000000000.0",
            "1700000000.123456789",
            "9223372036.854775807",
        ] {
            let general = super::parse_stamp_nanos(&format!("+{text}"));
            assert_eq!(super::plain_stamp_nanos(text.as_bytes()).map(Ok), Some(general), "{text}");
        }
        // Beyond i64's nanoseconds, longer, or not the plain form: the general reading's.
        for other in [
            ".5",
            "1",
            "1e3",
            "-1.0",
            "9223372036.854775808",
            "9999999999.999999999",
            "10000000000.0",
            "1.0000000001",
            "1.2.3",
            "1.a",
            "a.1",
        ] {
            assert_eq!(super::plain_stamp_nanos(other.as_bytes()), None, "{other}");
        }
        // What f64 would do: 1700000000.005 is not representable, so its text differs.
        let via_f64: f64 = "1700000000.005".parse().unwrap();
        assert_ne!(format!("{via_f64:.9}"), "1700000000.005000000");
        for bad in ["", "-", ".", "1.2.3", "1e", "abc", "1,5", "nan", "inf", "0x10", " 1"] {
            assert!(parse_stamp_nanos(bad).is_err(), "{bad:?}");
        }
        for out in ["9223372036.854775808", "1e30", "99999999999999999999999999999999999999999"] {
            assert!(parse_stamp_nanos(out).unwrap_err().contains("out of range"), "{out}");
        }
        // Stamps in ns of a log 9.2 s long, and in ms, µs, ns since 1970: each reading is named.
        let e = parse_stamp_nanos("9225000000").unwrap_err();
        assert!(e.contains("as ns, 9.225 s (divide the column by 1e9)"), "{e}");
        assert!(e.contains("as ms, 106.8 days"), "{e}");
        for (text, reading) in [
            ("1700000000000", "as ms, 53.9 years"),
            ("1700000000000000", "as µs, 53.9 years"),
            ("1700000000000000000", "as ns, 53.9 years (divide the column by 1e9)"),
        ] {
            let e = parse_stamp_nanos(text).unwrap_err();
            assert!(e.contains(reading), "{text}: {e}");
        }
        // Beyond every reading: none is offered (as ns, 1e300 s was an 80-digit count of
        // years), and a long text is written short.
        let e = parse_stamp_nanos("1e300").unwrap_err();
        assert_eq!(e, "1e300 s is out of range (beyond ±9.2e9 s: t is in seconds)");
        let e = parse_stamp_nanos("99999999999999999999999999999999999999999").unwrap_err();
        assert!(e.starts_with("1e41 s is out of range") && !e.contains("as ns"), "{e}");
    }
}

#[cfg(test)]
mod plain_tests {
    use std::fmt::Write as _;
    use std::io::Write as _;
    use std::path::Path;

    use proptest::prelude::*;

    use super::CsvFile;

    /// Every row of `path` (columns `t,a,b`) with the line it was on, and the error that ended
    /// the reading; with the plain reading (`plain`) or the csv crate's alone.
    /// A row as compared: the stamp, the bits of the values (NaN for empty fields), the line.
    type Read = Result<(i64, [u64; super::MAX_COLUMNS], u64), String>;

    fn read_all(path: &Path, plain: bool) -> Vec<Read> {
        let (mut f, _) = match CsvFile::open(path, &[&["t", "a", "b"]]) {
            Ok(f) => f,
            Err(e) => return vec![Err(e.to_string())],
        };
        if !plain {
            f.plain = None;
        }
        f.allow_empty(true);
        let mut out = Vec::new();
        loop {
            match f.next_row() {
                Ok(Some(r)) => out.push(Ok((r.t_nanos, r.values.map(f64::to_bits), f.line()))),
                Ok(None) => return out,
                Err(e) => {
                    out.push(Err(e.to_string()));
                    return out;
                }
            }
        }
    }

    fn same_both_ways(text: &[u8]) -> Result<(), TestCaseError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.csv");
        std::fs::write(&path, text).unwrap();
        let want = read_all(&path, false);
        prop_assert_eq!(&read_all(&path, true), &want, "{:?}", String::from_utf8_lossy(text));
        let mut z = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        z.write_all(text).unwrap();
        std::fs::write(&path, z.finish().unwrap()).unwrap();
        prop_assert_eq!(read_all(&path, true), want, "gzip: {:?}", String::from_utf8_lossy(text));
        Ok(())
    }

    /// Lines that are plain and lines that are not: quotes, `\r`, empty lines, other field
    /// counts, bad numbers, white space, tabs, non-ASCII text, time going backwards.
    fn line() -> impl Strategy<Value = String> {
        const ODD: [&str; 13] = [
            "\"1.0\",2,3\n",
            "1.0,\"2\n3\",4\n",
            "7,1,2\r\n",
            "7,1,2\r",
            "\n",
            "7,1\n",
            "7,1,2,3\n",
            "7,x,2\n",
            "7, 1 ,\t2\n",
            "7,,2\n",
            "7,é,2\n",
            "7,inf,2\n",
            "7,1,2",
        ];
        prop_oneof![
            2 => (0u32..50, -9.0..9.0f64).prop_map(|(t, a)| format!("{t}.5,{a},-1e-3\n")),
            1 => proptest::sample::select(&ODD[..]).prop_map(str::to_owned),
        ]
    }

    #[test]
    fn bytes_equal_marks_exactly_the_equal_bytes() {
        // Every byte value against every target, at every place of the word, beside bytes
        // that differ from the target by one bit (where a carry would show).
        for b in 0..=255u8 {
            for x in 0..=255u8 {
                for at in 0..8 {
                    let mut w = [b ^ 1; 8];
                    w[(at + 1) % 8] = b ^ 0x80;
                    w[at] = x;
                    let want =
                        w.iter().enumerate().fold(0u64, |m, (i, &y)| m | (u64::from(y == b) << (8 * i + 7)));
                    assert_eq!(super::bytes_equal(u64::from_le_bytes(w), b), want, "{b:#x} {x:#x} {at}");
                }
            }
        }
    }

    #[test]
    fn plain_lines_split_where_the_commas_are() {
        // Fields of 0 to 17 bytes: commas at every place of the eight-byte words and in the
        // last, partial one.
        for n in 1..=super::MAX_COLUMNS {
            for len in 0..18 {
                let fields: Vec<String> = (0..n).map(|i| "7".repeat((len + 3 * i) % 18)).collect();
                let line = format!("{}\n", fields.join(","));
                let want: Vec<usize> = fields
                    .iter()
                    .scan(0, |at, f| {
                        *at += f.len() + 1;
                        Some(*at - 1)
                    })
                    .collect();
                match super::scan_line(line.as_bytes(), n) {
                    Some(super::Scan::Line(l, ends)) if l + 1 == line.len() => {
                        assert_eq!(&ends[..n], &want[..], "{line:?}");
                    }
                    _ if line == "\n" => {}
                    _ => panic!("{line:?} is a plain line of {n} fields"),
                }
                // One field more or fewer than the header's is not a plain line of it.
                assert!(!matches!(super::scan_line(line.as_bytes(), n + 1), Some(super::Scan::Line(..))));
                if n > 1 {
                    assert!(!matches!(super::scan_line(line.as_bytes(), n - 1), Some(super::Scan::Line(..))));
                }
            }
        }
    }

    #[test]
    fn plain_reading_matches_the_csv_crate_on_known_files() {
        for text in [
            "t,a,b\n",
            "t,a,b",
            "t,a,b\n1,2,3",
            "t,a,b\n1,2,3\n",
            "t,a,b\r\n1,2,3\r\n2,3,4\r\n",
            "\u{feff}t,a,b\n1,2,3\n",
            "t,a,b\n1,2,3\n\n",
            "t,a,b\n\n1,2,3\n",
            "t,a,b\n1,2,3\n0,2,3\n",
            "t,a,b\n1,2,3\n2,3\n",
            "t,a,b\n1,2,x\n2,3\n",
            "t,a,b\n1,2,3\n2,\"3\",4\n3,1,1\n",
            "\"t\",a,b\n1,2,3\n",
            "t,a,b\n1,2,3\n2,3,4\n3,4,5,6\n",
        ] {
            same_both_ways(text.as_bytes()).unwrap();
        }
        same_both_ways(b"t,a,b\n1,2,3\n2,\xff,3\n").unwrap();
        // Lines longer than the buffer, and many rows across its refills.
        let long = format!("t,a,b\n1,{},2\n2,1,1\n", "1".repeat(200_000));
        same_both_ways(long.as_bytes()).unwrap();
        let many = (0..20_000).fold(String::new(), |mut s, i| {
            let _ = writeln!(s, "{i}.25,{},-{i}e-7", f64::from(i).sqrt());
            s
        });
        same_both_ways(format!("t,a,b\n{many}").as_bytes()).unwrap();
        // Which is read the plain way to its end.
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("x.csv"), format!("t,a,b\n{many}")).unwrap();
        let (mut f, _) = CsvFile::open(&dir.path().join("x.csv"), &[&["t", "a", "b"]]).unwrap();
        while f.next_row().unwrap().is_some() {}
        assert!(f.plain.is_some());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// The plain reading gives the rows, lines and errors of the csv crate's reading.
        #[test]
        fn plain_reading_matches_the_csv_crate(lines in proptest::collection::vec(line(), 0..12)) {
            same_both_ways(format!("t,a,b\n{}", lines.concat()).as_bytes())?;
        }
    }
}
