//! Writing log files: every file goes to a temporary file beside its destination and is renamed
//! into place only when complete, so a failed or interrupted run leaves nothing that looks
//! finished ([`AtomicFile`]).

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rayon::prelude::*;
use tempfile::NamedTempFile;

use super::LogError;

/// `t` (ns) as seconds with nine decimals: exact, and the same text on every machine.
pub fn secs_text(t_nanos: i64) -> String {
    let mut s = String::new();
    push_secs(&mut s, t_nanos);
    s
}

/// Append [`secs_text`] to `s` without allocating.
pub fn push_secs(s: &mut String, t_nanos: i64) {
    if t_nanos < 0 {
        s.push('-');
    }
    let a = t_nanos.unsigned_abs();
    let mut digits = itoa::Buffer::new();
    s.push_str(digits.format(a / 1_000_000_000));
    s.push('.');
    // The nine digits of the fraction, with its leading zeros: those of 10⁹ + fraction after
    // the leading 1.
    let frac = digits.format(a % 1_000_000_000 + 1_000_000_000);
    s.push_str(frac.get(1..).unwrap_or(frac));
}

/// Append `v` as the shortest text that reads back as the same `f64`, in the format of the `ryu`
/// crate (`0.0`, `-2.5`, `0.00004`, `1.5e-6`, `1e16`; `NaN`, `inf`, `-inf`): the same text on
/// every machine. `−0` is written as `0.0`.
///
/// The digits come from `zmij` (the `ryu` crate's successor by the same author, about twice as
/// fast), which writes the same text but for a `+` in positive exponents (`1e+16`), dropped
/// here; `zmij` writes an exponent only from 1e16 up, so below 1e15 nothing is looked at.
pub fn push_f64(line: &mut String, buf: &mut zmij::Buffer, v: f64) {
    // `+ 0.0` turns −0 into 0.
    let v = v + 0.0;
    let text = buf.format(v);
    if v.abs() < 1e15 {
        line.push_str(text);
    } else {
        match text.split_once("e+") {
            Some((mantissa, exp)) => {
                line.push_str(mantissa);
                line.push('e');
                line.push_str(exp);
            }
            None => line.push_str(text),
        }
    }
}

/// `line` := the stamp then the values, each value as [`push_f64`] writes it, separated by
/// `sep` (no line end).
pub fn format_row(line: &mut String, t_nanos: i64, values: &[f64], sep: char) {
    line.clear();
    push_secs(line, t_nanos);
    let mut buf = zmij::Buffer::new();
    for &v in values {
        line.push(sep);
        // Non-finite values never reach a log.
        push_f64(line, &mut buf, v);
    }
}

/// Where an [`AtomicFile`] writes.
enum Sink {
    /// A temporary file beside the destination, renamed onto it when complete.
    Temp(BufWriter<NamedTempFile>, Registered),
    /// The destination itself: it exists and is not a regular file (a device, a FIFO).
    InPlace(BufWriter<File>),
}

/// A CSV (or any text) file being written atomically.
///
/// - A new or regular file is written to a temporary file beside it, `NAME.XXXXXX.partial`
///   (visible, named after the output), and renamed onto it when complete: a failed or
///   interrupted run leaves nothing that looks finished. A `NAME.*.partial` left by an earlier
///   run that was killed is removed, with a notice ([`take_notices`]).
/// - A symbolic link is followed: its target is replaced atomically, the link stays.
/// - A path that exists and is not a regular file (`/dev/null`, a FIFO, a terminal) is written
///   in place, never replaced.
/// - SIGINT, SIGTERM and SIGHUP remove the temporary files of the process before it exits
///   ([`remove_partial_files_on_signals`]).
pub struct AtomicFile {
    dest: PathBuf,
    sink: Sink,
    line: String,
}

/// The temporary files being written, removed on a signal.
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// Notices for the user (stale temporary files removed).
static NOTICES: Mutex<Vec<String>> = Mutex::new(Vec::new());

fn live() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    LIVE.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The notices gathered so far (stale temporary files that were removed), to print.
pub fn take_notices() -> Vec<String> {
    std::mem::take(&mut *NOTICES.lock().unwrap_or_else(std::sync::PoisonError::into_inner))
}

/// On SIGINT, SIGTERM or SIGHUP remove every temporary file this process is writing, then exit
/// with status 128 + the signal's number. Call once, early in `main`.
///
/// # Errors
/// The handlers cannot be installed.
pub fn remove_partial_files_on_signals() -> std::io::Result<()> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])?;
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            // The registry stays locked until the exit: a file is created under the same lock,
            // so none can appear after the removal (a frame of `simulate` every few ms).
            let files = live();
            for p in files.iter() {
                let _ = std::fs::remove_file(p);
            }
            std::process::exit(128 + sig);
        }
    });
    Ok(())
}

/// Remove `NAME.XXXXXX.partial` files of `dest` left by runs that were killed.
fn remove_stale(dir: &Path, dest: &Path) {
    let Some(name) = dest.file_name().and_then(|n| n.to_str()) else { return };
    let prefix = format!("{name}.");
    remove_stale_where(dir, |f| f.strip_prefix(&prefix).and_then(|r| r.strip_suffix(".partial")));
}

/// Remove every `NAME.XXXXXX.partial` file in `dir`, whatever `NAME`, left by runs that were
/// killed (each removal a notice): once for a directory of many outputs that are then created
/// by [`AtomicFile::create_in_swept_dir`] (a search of the directory for each of them would
/// take time in the square of their number).
pub fn remove_stale_partials(dir: &Path) {
    remove_stale_where(dir, |f| {
        f.strip_suffix(".partial")
            .and_then(|r| r.rsplit_once('.'))
            .filter(|(name, _)| !name.is_empty())
            .map(|(_, mid)| mid)
    });
}

/// Remove the files of `dir` for whose names `random` gives a part of `PARTIAL_RANDOM_LEN`
/// letters and digits (the random part of a temporary file's name).
fn remove_stale_where(dir: &Path, random: impl Fn(&str) -> Option<&str>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let f = e.file_name();
        let Some(f) = f.to_str() else { continue };
        let stale = random(f).is_some_and(|mid| {
            mid.len() == PARTIAL_RANDOM_LEN && mid.bytes().all(|b| b.is_ascii_alphanumeric())
        });
        if stale && std::fs::remove_file(e.path()).is_ok() {
            NOTICES.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push(format!(
                "removed {}, the unfinished output of an earlier run that was killed",
                e.path().display()
            ));
        }
    }
}

const PARTIAL_RANDOM_LEN: usize = 6;

impl AtomicFile {
    /// Start writing `dest` (its directory must exist), with `header` as the first line if
    /// not empty. See the type's docs for links, devices and FIFOs.
    ///
    /// # Errors
    /// A bad path ([`check_output`]), or the file cannot be created.
    pub fn create(dest: &Path, header: &str) -> Result<Self, LogError> {
        Self::create_sweeping(dest, header, true)
    }

    /// [`Self::create`] without looking for the unfinished outputs of killed runs beside
    /// `dest`: for one of many outputs in a directory swept once by [`remove_stale_partials`].
    ///
    /// # Errors
    /// As [`Self::create`].
    pub fn create_in_swept_dir(dest: &Path, header: &str) -> Result<Self, LogError> {
        Self::create_sweeping(dest, header, false)
    }

    fn create_sweeping(dest: &Path, header: &str, sweep: bool) -> Result<Self, LogError> {
        check_output(dest)?;
        let io = |e| LogError::Io { path: dest.to_path_buf(), error: e };
        // Follow a symbolic link to the file it names (which may not exist yet).
        let target = match std::fs::symlink_metadata(dest) {
            Ok(m) if m.file_type().is_symlink() => {
                let t = std::fs::read_link(dest).map_err(io)?;
                let base = dest.parent().unwrap_or(Path::new("."));
                let t = base.join(t);
                std::fs::canonicalize(&t).unwrap_or(t)
            }
            _ => dest.to_path_buf(),
        };
        let sink = match std::fs::metadata(&target) {
            Ok(m) if !m.is_file() && !m.is_dir() => {
                let f = std::fs::OpenOptions::new().write(true).open(&target).map_err(io)?;
                Sink::InPlace(BufWriter::with_capacity(1 << 16, f))
            }
            _ => {
                let dir = check_output(&target)?;
                if sweep {
                    remove_stale(&dir, &target);
                }
                let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                let prefix = format!("{name}.");
                let mut builder = tempfile::Builder::new();
                builder.prefix(&prefix).suffix(".partial").rand_bytes(PARTIAL_RANDOM_LEN);
                #[cfg(unix)]
                {
                    use std::os::unix::fs::PermissionsExt;
                    builder.permissions(std::fs::Permissions::from_mode(0o644));
                }
                // The file is created and registered under the registry's lock: a signal between
                // the two would otherwise find the file but not its name (the handler takes the
                // same lock, so it waits for the registration and then removes the file).
                let mut registry = live();
                // tempfile's error names the temporary file; the user named the destination.
                let tmp = builder.tempfile_in(&dir).map_err(|e| LogError::Path {
                    path: dest.to_path_buf(),
                    reason: format!("cannot create a file in {}: {}", dir.display(), e.kind()),
                })?;
                let reg = Registered::new_locked(&mut registry, tmp.path());
                drop(registry);
                Sink::Temp(BufWriter::with_capacity(1 << 16, tmp), reg)
            }
        };
        let mut f = Self { dest: target, sink, line: String::new() };
        if !header.is_empty() {
            f.write_line(header)?;
        }
        Ok(f)
    }

    fn io(&self, e: std::io::Error) -> LogError {
        LogError::Io { path: self.dest.clone(), error: e }
    }

    /// Write one line (the line end is added).
    ///
    /// # Errors
    /// A write error.
    pub fn write_line(&mut self, text: &str) -> Result<(), LogError> {
        self.write_all(text.as_bytes()).and_then(|()| self.write_all(b"\n")).map_err(|e| self.io(e))
    }

    /// Write a CSV row: the stamp then the values, comma separated, each value as the shortest
    /// text that reads back as the same `f64` ([`push_f64`]), so the text is the same on every
    /// machine.
    ///
    /// # Errors
    /// A write error.
    pub fn write_row(&mut self, t_nanos: i64, values: &[f64]) -> Result<(), LogError> {
        self.write_row_sep(t_nanos, values, ',')
    }

    /// Write `n` rows, `row(i)` giving row i's stamp and values: the same bytes as
    /// [`Self::write_row`] row after row, formatted in blocks on every thread (in a long import
    /// the text formatting costs as much as the decoding). Memory: at most 256 Ki rows of text
    /// at a time.
    ///
    /// # Errors
    /// A write error.
    pub fn write_rows<const N: usize>(
        &mut self,
        n: usize,
        row: impl Fn(usize) -> (i64, [f64; N]) + Sync,
    ) -> Result<(), LogError> {
        const BLOCK: usize = 4096;
        const BLOCKS_AT_ONCE: usize = 64;
        let blocks = n.div_ceil(BLOCK);
        for first in (0..blocks).step_by(BLOCKS_AT_ONCE) {
            let texts: Vec<String> = (first..blocks.min(first + BLOCKS_AT_ONCE))
                .into_par_iter()
                .map(|b| {
                    let (mut text, mut line) = (String::new(), String::new());
                    for i in b * BLOCK..n.min((b + 1) * BLOCK) {
                        let (t, v) = row(i);
                        format_row(&mut line, t, &v, ',');
                        text.push_str(&line);
                        text.push('\n');
                    }
                    text
                })
                .collect();
            for t in texts {
                self.write_all(t.as_bytes()).map_err(|e| self.io(e))?;
            }
        }
        Ok(())
    }

    /// [`Self::write_row`] with another separator.
    ///
    /// # Errors
    /// A write error.
    pub fn write_row_sep(&mut self, t_nanos: i64, values: &[f64], sep: char) -> Result<(), LogError> {
        let mut line = std::mem::take(&mut self.line);
        format_row(&mut line, t_nanos, values, sep);
        let r = self.write_line(&line);
        self.line = line;
        r
    }

    /// Flush and rename into place (or just flush, in place). (No fsync: the rename guarantees
    /// that no partial file ever carries the final name; surviving a power cut is not promised.)
    ///
    /// # Errors
    /// A write or rename error (the temporary file is then removed).
    pub fn finish(self) -> Result<PathBuf, LogError> {
        let dest = self.dest.clone();
        let io = |e| LogError::Io { path: dest.clone(), error: e };
        match self.sink {
            Sink::InPlace(mut f) => f.flush().map_err(io)?,
            Sink::Temp(w, _registered) => {
                let tmp = w.into_inner().map_err(|e| io(e.into_error()))?;
                tmp.persist(&dest).map_err(|e| io(e.error))?;
            }
        }
        Ok(dest)
    }
}

/// A temporary file's place in [`LIVE`], for as long as it exists (tempfile removes an
/// unfinished one when dropped).
struct Registered(PathBuf);

impl Registered {
    /// Register `path` in the registry `live` (locked by the caller).
    fn new_locked(live: &mut Vec<PathBuf>, path: &Path) -> Self {
        live.push(path.to_path_buf());
        Self(path.to_path_buf())
    }
}

impl Drop for Registered {
    fn drop(&mut self) {
        live().retain(|p| *p != self.0);
    }
}

/// Seeking flushes the buffer first (for writers that patch what they wrote, as an MCAP
/// writer does its chunk headers). A device written in place may refuse it.
impl Seek for AtomicFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        match &mut self.sink {
            Sink::Temp(w, _) => w.seek(pos),
            Sink::InPlace(w) => w.seek(pos),
        }
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.sink {
            Sink::Temp(w, _) => w.write(buf),
            Sink::InPlace(w) => w.write(buf),
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.sink {
            Sink::Temp(w, _) => w.flush(),
            Sink::InPlace(w) => w.flush(),
        }
    }
}

/// Write a whole text file atomically.
///
/// # Errors
/// A write or rename error.
pub fn write_text(dest: &Path, text: &str) -> Result<PathBuf, LogError> {
    let mut f = AtomicFile::create(dest, "")?;
    f.write_all(text.as_bytes()).map_err(|e| f.io(e))?;
    f.finish()
}

/// Check that `dest` can be an output file: not a directory, in a directory that exists.
/// Returns that directory. Call it before any long work, so that a bad path fails at once.
///
/// # Errors
/// What is wrong with the path, in words.
pub fn check_output(dest: &Path) -> Result<PathBuf, LogError> {
    let err = |reason: String| Err(LogError::Path { path: dest.to_path_buf(), reason });
    if dest.as_os_str().is_empty() {
        return err("an empty output path".into());
    }
    if dest.is_dir() {
        return err("is a directory; give the output file's name (e.g. DIR/estimate.csv)".into());
    }
    let dir = dest.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.exists() {
        return err(format!("the directory {} does not exist (create it first)", dir.display()));
    }
    if !dir.is_dir() {
        return err(format!("{} is not a directory", dir.display()));
    }
    Ok(dir.to_path_buf())
}

/// Check that the output `dest` is none of `inputs`: replacing an input with the output would
/// destroy the data it was computed from. Paths are compared as the files they name (on Unix
/// by device and inode, so a symbolic or hard link, or `..`, names the same file; elsewhere by
/// the canonical path); a `dest` that does not exist yet names no input.
///
/// # Errors
/// `dest` is one of the inputs.
pub fn check_not_an_input(dest: &Path, inputs: &[&Path]) -> Result<(), LogError> {
    check_not_one_of(dest, inputs, "an input of this run")
}

/// [`check_not_an_input`] for `files` that are `what` (e.g. "a file of the log": its ground
/// truth, which a run does not read but an output over it would destroy).
///
/// # Errors
/// `dest` is one of `files`.
pub fn check_not_one_of(dest: &Path, files: &[&Path], what: &str) -> Result<(), LogError> {
    #[cfg(unix)]
    let id = |p: &Path| {
        use std::os::unix::fs::MetadataExt;
        std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()))
    };
    #[cfg(not(unix))]
    let id = |p: &Path| std::fs::canonicalize(p).ok();
    let Some(d) = id(dest) else { return Ok(()) };
    for input in files {
        if id(input).is_some_and(|i| i == d) {
            return Err(LogError::Path {
                path: dest.to_path_buf(),
                reason: format!(
                    "is {what} ({}): writing the output there would destroy it; give another output path",
                    input.display()
                ),
            });
        }
    }
    Ok(())
}

/// Check that `dir` can be an output directory: a directory or nothing yet, not a file.
///
/// # Errors
/// It is a file.
pub fn check_output_dir(dir: &Path) -> Result<(), LogError> {
    if dir.exists() && !dir.is_dir() {
        return Err(LogError::Path {
            path: dir.to_path_buf(),
            reason: "exists and is not a directory".into(),
        });
    }
    Ok(())
}

/// Whether `dir` exists and holds anything (other than the `*.partial` files of a killed run,
/// which the next write removes).
pub fn is_non_empty_dir(dir: &Path) -> bool {
    std::fs::read_dir(dir)
        .is_ok_and(|d| d.flatten().any(|e| !e.file_name().to_string_lossy().ends_with(".partial")))
}

/// Create `dir` (and parents).
///
/// # Errors
/// It cannot be created.
pub fn create_dir(dir: &Path) -> Result<(), LogError> {
    std::fs::create_dir_all(dir).map_err(|e| LogError::Io { path: dir.to_path_buf(), error: e })
}

/// Open a file for reading, with the error naming it.
///
/// # Errors
/// It cannot be opened.
pub fn open(path: &Path) -> Result<File, LogError> {
    File::open(path).map_err(|e| LogError::Io { path: path.to_path_buf(), error: e })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Stamps as seconds with nine decimals: cases by hand, then random stamps read back to the
    /// nanosecond.
    #[test]
    fn stamps_are_written_to_the_nanosecond() {
        for (ns, text) in [
            (0, "0.000000000"),
            (1, "0.000000001"),
            (-1, "-0.000000001"),
            (1_500_000_000, "1.500000000"),
            (-2_000_000_007, "-2.000000007"),
            (1_700_000_000_005_000_000, "1700000000.005000000"),
            (i64::MAX, "9223372036.854775807"),
            (i64::MIN, "-9223372036.854775808"),
        ] {
            assert_eq!(secs_text(ns), text);
        }
        let mut x = 0x2545_f491_4f6c_dd1d_u64;
        for _ in 0..100_000 {
            // xorshift64: stamps of every size and sign.
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let ns = i64::from_ne_bytes(x.to_ne_bytes()) >> (x % 64);
            let text = secs_text(ns);
            assert_eq!(crate::csvfile::parse_stamp_nanos(&text), Ok(ns), "{text}");
            assert_eq!(text.split_once('.').map(|(_, f)| f.len()), Some(9), "{text}");
        }
    }

    /// `push_f64` writes what the `ryu` crate writes (which the logs and estimates were written
    /// with before), `−0` as `0.0`: edge cases, then random bit patterns of every exponent.
    #[test]
    fn push_f64_writes_the_text_of_ryu() {
        let mut edges = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            1e-5,
            9.999e-6,
            1e-6,
            1e15,
            9.999_999_999_999_998e15,
            1e16,
            -1e16,
            1.5e16,
            1e17,
            1e21,
            1e22,
            1e100,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
            f64::EPSILON,
            123_456_789.0,
            2f64.powi(53),
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        edges.extend((-330..=310).map(|e| 10f64.powi(e)));
        edges.extend((-330..=310).map(|e| 10f64.powi(e).next_down()));
        edges.extend((-330..=310).map(|e| -10f64.powi(e).next_up()));
        let mut x = 0x9e37_79b9_7f4a_7c15_u64;
        for _ in 0..2_000_000 {
            // xorshift64*: every exponent, every sign.
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            edges.push(f64::from_bits(x.wrapping_mul(0x2545_f491_4f6c_dd1d)));
        }
        let (mut buf, mut line) = (zmij::Buffer::new(), String::new());
        for v in edges {
            line.clear();
            push_f64(&mut line, &mut buf, v);
            assert_eq!(line, ryu::Buffer::new().format(v + 0.0), "{:e} ({:#x})", v, v.to_bits());
        }
    }

    /// The block-parallel writer gives the same bytes as the row-by-row one, across blocks.
    #[test]
    fn write_rows_equals_row_by_row() {
        let dir = tempfile::tempdir().unwrap();
        let row = |i: usize| {
            let x = i as f64;
            (i64::try_from(i).unwrap() * 5_000_123 - 7, [x.sin(), -x * 1e-7, 1.0 / (x + 0.5)])
        };
        let n = 3 * 4096 + 17;
        let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
        let mut f = AtomicFile::create(&a, "t,u,v,w").unwrap();
        for i in 0..n {
            let (t, v) = row(i);
            f.write_row(t, &v).unwrap();
        }
        f.finish().unwrap();
        let mut f = AtomicFile::create(&b, "t,u,v,w").unwrap();
        f.write_rows(n, row).unwrap();
        f.finish().unwrap();
        let (a, b) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
        assert_eq!(String::from_utf8_lossy(&a).lines().count(), n + 1);
        assert!(a == b);
    }
}
