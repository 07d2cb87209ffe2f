//! Writing log files: every file goes to a temporary file beside its destination and is renamed
//! into place only when complete, so a failed run leaves nothing that looks finished.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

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
    let mut int = itoa::Buffer::new();
    s.push_str(int.format(a / 1_000_000_000));
    s.push('.');
    let frac = a % 1_000_000_000;
    let mut digits = [b'0'; 9];
    let mut f = frac;
    for d in digits.iter_mut().rev() {
        *d = b'0' + u8::try_from(f % 10).unwrap_or(0);
        f /= 10;
    }
    s.push_str(std::str::from_utf8(&digits).unwrap_or("000000000"));
}

/// A CSV (or any text) file being written atomically.
pub struct AtomicFile {
    dest: PathBuf,
    tmp: BufWriter<NamedTempFile>,
    line: String,
}

impl AtomicFile {
    /// Start writing `dest` (its directory must exist), with `header` as the first line if
    /// not empty.
    ///
    /// # Errors
    /// The temporary file cannot be created.
    pub fn create(dest: &Path, header: &str) -> Result<Self, LogError> {
        let dir = check_output(dest)?;
        let mut builder = tempfile::Builder::new();
        builder.prefix(".locfuse-").suffix(".partial");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            builder.permissions(std::fs::Permissions::from_mode(0o644));
        }
        // tempfile's error names the temporary file; the user named the destination.
        let tmp = builder.tempfile_in(&dir).map_err(|e| LogError::Path {
            path: dest.to_path_buf(),
            reason: format!("cannot create a file in {}: {}", dir.display(), e.kind()),
        })?;
        let mut f = Self {
            dest: dest.to_path_buf(),
            tmp: BufWriter::with_capacity(1 << 16, tmp),
            line: String::new(),
        };
        if !header.is_empty() {
            f.write_line(header)?;
        }
        Ok(f)
    }

    fn io(&self, e: std::io::Error) -> LogError {
        LogError::Io { path: self.dest.clone(), source: e }
    }

    /// Write one line (the line end is added).
    ///
    /// # Errors
    /// A write error.
    pub fn write_line(&mut self, text: &str) -> Result<(), LogError> {
        self.tmp.write_all(text.as_bytes()).and_then(|()| self.tmp.write_all(b"\n")).map_err(|e| self.io(e))
    }

    /// Write a CSV row: the stamp then the values, comma separated, each value as the shortest
    /// text that reads back as the same `f64` (ryu), so the text is the same on every machine.
    ///
    /// # Errors
    /// A write error.
    pub fn write_row(&mut self, t_nanos: i64, values: &[f64]) -> Result<(), LogError> {
        self.write_row_sep(t_nanos, values, ',')
    }

    /// [`Self::write_row`] with another separator.
    ///
    /// # Errors
    /// A write error.
    pub fn write_row_sep(&mut self, t_nanos: i64, values: &[f64], sep: char) -> Result<(), LogError> {
        let mut line = std::mem::take(&mut self.line);
        line.clear();
        push_secs(&mut line, t_nanos);
        let mut buf = ryu::Buffer::new();
        for v in values {
            line.push(sep);
            // `+ 0.0` turns −0 into 0; non-finite values never reach a log.
            line.push_str(buf.format(v + 0.0));
        }
        let r = self.write_line(&line);
        self.line = line;
        r
    }

    /// Flush and rename into place. (No fsync: the rename guarantees that no partial file ever
    /// carries the final name; surviving a power cut is not promised.)
    ///
    /// # Errors
    /// A write or rename error (the temporary file is then removed).
    pub fn finish(self) -> Result<PathBuf, LogError> {
        let dest = self.dest.clone();
        let io = |e| LogError::Io { path: dest.clone(), source: e };
        let tmp = self.tmp.into_inner().map_err(|e| io(e.into_error()))?;
        tmp.persist(&dest).map_err(|e| io(e.error))?;
        Ok(dest)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.tmp.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.tmp.flush()
    }
}

/// Write a whole text file atomically.
///
/// # Errors
/// A write or rename error.
pub fn write_text(dest: &Path, text: &str) -> Result<PathBuf, LogError> {
    let mut f = AtomicFile::create(dest, "")?;
    f.tmp.write_all(text.as_bytes()).map_err(|e| f.io(e))?;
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

/// Whether `dir` exists and holds anything.
pub fn is_non_empty_dir(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some())
}

/// Create `dir` (and parents).
///
/// # Errors
/// It cannot be created.
pub fn create_dir(dir: &Path) -> Result<(), LogError> {
    std::fs::create_dir_all(dir).map_err(|e| LogError::Io { path: dir.to_path_buf(), source: e })
}

/// Open a file for reading, with the error naming it.
///
/// # Errors
/// It cannot be opened.
pub fn open(path: &Path) -> Result<File, LogError> {
    File::open(path).map_err(|e| LogError::Io { path: path.to_path_buf(), source: e })
}
