//! A log file opened for reading, plain or gzip-compressed. Compression is told by the content
//! (gzip's magic bytes `1f 8b`), not by the name, so `imu.csv.gz` reads exactly as `imu.csv`
//! does; a file named in the format without `.gz` is also found as `NAME.gz`.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use flate2::bufread::MultiGzDecoder;

use super::LogError;

/// Counts the bytes read from what it wraps.
struct Counted<R> {
    inner: R,
    read: u64,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        Ok(n)
    }
}

enum Inner {
    Plain(Counted<File>),
    Gzip(Box<MultiGzDecoder<BufReader<Counted<File>>>>),
}

/// The text of a log file, decompressed if it is gzip, with the last byte it delivered (to tell
/// a truncated last line) and the bytes read from the disk (for progress).
pub struct Input {
    inner: Inner,
    last_byte: Option<u8>,
}

impl Input {
    /// Open `path` as it is (see [`resolve`] for the `.gz` fallback).
    ///
    /// # Errors
    /// It cannot be opened or read.
    pub fn open(path: &Path) -> Result<Self, LogError> {
        let io = |e| LogError::Io { path: path.to_path_buf(), error: e };
        let mut f = File::open(path).map_err(io)?;
        if f.metadata().map_err(io)?.is_dir() {
            return Err(LogError::Path {
                path: path.to_path_buf(),
                reason: "is a directory, not a file".into(),
            });
        }
        let mut magic = [0u8; 2];
        let mut got = 0;
        while got < 2 {
            match f.read(&mut magic[got..]).map_err(io)? {
                0 => break,
                n => got += n,
            }
        }
        f.seek(SeekFrom::Start(0)).map_err(io)?;
        let counted = Counted { inner: f, read: 0 };
        let inner = if got == 2 && magic == [0x1f, 0x8b] {
            Inner::Gzip(Box::new(MultiGzDecoder::new(BufReader::with_capacity(1 << 16, counted))))
        } else {
            Inner::Plain(counted)
        };
        Ok(Self { inner, last_byte: None })
    }

    /// Whether the file is gzip-compressed.
    pub fn is_compressed(&self) -> bool {
        matches!(self.inner, Inner::Gzip(_))
    }

    /// Bytes read from the file on disk so far (compressed bytes for a gzip file).
    pub fn disk_bytes_read(&self) -> u64 {
        match &self.inner {
            Inner::Plain(c) => c.read,
            Inner::Gzip(g) => g.get_ref().get_ref().read,
        }
    }

    /// The last byte of text delivered so far.
    pub fn last_byte(&self) -> Option<u8> {
        self.last_byte
    }
}

impl Read for Input {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = match &mut self.inner {
            Inner::Plain(c) => c.read(buf)?,
            Inner::Gzip(g) => g.read(buf).map_err(|e| {
                std::io::Error::new(e.kind(), format!("the gzip data is truncated or corrupt ({e})"))
            })?,
        };
        if n > 0 {
            self.last_byte = Some(buf[n - 1]);
        }
        Ok(n)
    }
}

/// `path` if it exists, else `path.gz` if that exists, else `path` (whose opening then reports
/// it missing).
pub fn resolve(path: &Path) -> PathBuf {
    if path.exists() {
        return path.to_path_buf();
    }
    let gz = gz_name(path);
    if gz.exists() { gz } else { path.to_path_buf() }
}

/// The file `name` of directory `dir`, plain or as `name.gz`; `None` when neither exists.
///
/// # Errors
/// Both exist: which one is meant is not clear.
pub fn find_in(dir: &Path, name: &str) -> Result<Option<PathBuf>, LogError> {
    let plain = dir.join(name);
    let gz = gz_name(&plain);
    match (plain.exists(), gz.exists()) {
        (true, true) => Err(LogError::Path {
            path: plain,
            reason: format!("both {name} and {name}.gz are present: keep one"),
        }),
        (true, false) => Ok(Some(plain)),
        (false, true) => Ok(Some(gz)),
        (false, false) => Ok(None),
    }
}

fn gz_name(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".gz");
    PathBuf::from(s)
}

#[cfg(test)]
mod tests {
    use std::io::Write as _;

    use flate2::Compression;
    use flate2::write::GzEncoder;

    use super::*;

    fn gzip(bytes: &[u8]) -> Vec<u8> {
        let mut e = GzEncoder::new(Vec::new(), Compression::default());
        e.write_all(bytes).unwrap();
        e.finish().unwrap()
    }

    #[test]
    fn plain_and_gzip_read_the_same_text_and_track_the_last_byte() {
        let dir = tempfile::tempdir().unwrap();
        let text = b"t,a\n0.5,1\n1.0,2\n";
        std::fs::write(dir.path().join("x.csv"), text).unwrap();
        std::fs::write(dir.path().join("y.csv"), gzip(text)).unwrap();
        for (name, compressed) in [("x.csv", false), ("y.csv", true)] {
            let mut f = Input::open(&dir.path().join(name)).unwrap();
            assert_eq!(f.is_compressed(), compressed);
            let mut got = Vec::new();
            f.read_to_end(&mut got).unwrap();
            assert_eq!(got, text);
            assert_eq!(f.last_byte(), Some(b'\n'));
            let on_disk = std::fs::metadata(dir.path().join(name)).unwrap().len();
            assert_eq!(f.disk_bytes_read(), on_disk);
        }
    }

    #[test]
    fn a_truncated_gzip_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let z = gzip(&b"t,a\n0.5,1\n".repeat(1000));
        std::fs::write(dir.path().join("x.csv.gz"), &z[..z.len() / 2]).unwrap();
        let mut f = Input::open(&dir.path().join("x.csv.gz")).unwrap();
        let e = f.read_to_end(&mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("truncated or corrupt"), "{e}");
    }

    #[test]
    fn a_name_is_found_plain_or_compressed_but_not_both() {
        let dir = tempfile::tempdir().unwrap();
        assert!(find_in(dir.path(), "imu.csv").unwrap().is_none());
        std::fs::write(dir.path().join("imu.csv.gz"), gzip(b"t\n")).unwrap();
        assert_eq!(find_in(dir.path(), "imu.csv").unwrap(), Some(dir.path().join("imu.csv.gz")));
        assert_eq!(resolve(&dir.path().join("imu.csv")), dir.path().join("imu.csv.gz"));
        std::fs::write(dir.path().join("imu.csv"), b"t\n").unwrap();
        let e = find_in(dir.path(), "imu.csv").unwrap_err().to_string();
        assert!(e.contains("both imu.csv and imu.csv.gz"), "{e}");
        assert_eq!(resolve(&dir.path().join("imu.csv")), dir.path().join("imu.csv"));
    }
}
