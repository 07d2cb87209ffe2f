//! Where `fuse`, `to-tum` and `simulate` write: standard output, devices and FIFOs in place,
//! symbolic links followed, temporary files visible and removed on signals.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::util::{locfuse, ok, simulated_log};

fn p(path: &Path) -> &str {
    path.to_str().expect("UTF-8 path")
}

fn partials(dir: &Path) -> Vec<PathBuf> {
    fs::read_dir(dir)
        .expect("a directory")
        .map(|e| e.expect("an entry").path())
        .filter(|p| p.to_string_lossy().ends_with(".partial"))
        .collect()
}

#[test]
fn dash_writes_the_estimate_to_standard_output() {
    let dir = simulated_log("2", &[]);
    let d = dir.path();
    let est = d.join("e.csv");
    ok(&["fuse", p(d), "--out", p(&est)]);
    let stdout = ok(&["fuse", p(d), "--out", "-"]);
    assert_eq!(stdout, fs::read_to_string(&est).unwrap());
    assert!(!d.join("-").exists());
    let tum = ok(&["to-tum", p(&est), "--out", "-"]);
    assert_eq!(tum.lines().count(), stdout.lines().count() - 1, "one TUM line per pose");
}

#[test]
fn a_symbolic_link_is_followed_and_its_target_replaced() {
    let dir = simulated_log("2", &[]);
    let d = dir.path();
    let target = d.join("target.csv");
    fs::write(&target, "old\n").unwrap();
    let link = d.join("link.csv");
    std::os::unix::fs::symlink("target.csv", &link).unwrap();
    ok(&["fuse", p(d), "--out", p(&link)]);
    assert!(fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link stays a link");
    let text = fs::read_to_string(&target).unwrap();
    assert!(text.starts_with("t,x,y,z"), "the target holds the estimate: {}", &text[..20.min(text.len())]);
    assert!(partials(d).is_empty());
}

#[test]
fn a_device_is_written_in_place_never_replaced() {
    // /dev/null stands for any device: it must stay a character device.
    use std::os::unix::fs::FileTypeExt;
    let dir = simulated_log("2", &[]);
    ok(&["fuse", p(dir.path()), "--out", "/dev/null"]);
    assert!(fs::metadata("/dev/null").unwrap().file_type().is_char_device());
    assert!(partials(Path::new("/dev")).is_empty());
    // A full device: the write error once, in words (it was printed twice).
    if Path::new("/dev/full").exists() {
        let err = crate::util::fails(&["fuse", p(dir.path()), "--out", "/dev/full"]);
        assert_eq!(err.matches("No space left on device").count(), 1, "{err}");
        assert!(err.contains("writing the estimate to /dev/full: No space left on device"), "{err}");
    }
}

/// The result of the thread `reader` that opened a FIFO for reading, once `writer` has ended:
/// a failure, not a hang, if the writer never opened it (the thread then stays blocked).
fn joined<T>(reader: std::thread::JoinHandle<T>, writer: &str) -> T {
    // A bound on the wait (2 000 polls of 5 ms), not a timing assertion.
    let mut polls = 0;
    while !reader.is_finished() {
        polls += 1;
        assert!(polls < 2000, "{writer} ended without opening the FIFO");
        std::thread::sleep(Duration::from_millis(5));
    }
    reader.join().expect("the reading thread")
}

#[test]
fn a_fifo_is_written_in_place() {
    use std::io::Read as _;
    use std::os::unix::fs::FileTypeExt;
    let dir = simulated_log("2", &[]);
    let d = dir.path();
    let fifo = d.join("pipe");
    let made = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo runs");
    assert!(made.success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut s = String::new();
            fs::File::open(fifo).unwrap().read_to_string(&mut s).unwrap();
            s
        })
    };
    ok(&["fuse", p(d), "--out", p(&fifo)]);
    let got = joined(reader, "fuse");
    assert!(got.starts_with("t,x,y,z") && got.lines().count() > 100, "{} lines", got.lines().count());
    assert!(fs::metadata(&fifo).unwrap().file_type().is_fifo(), "still a FIFO");
    // An MCAP bag cannot go into a FIFO (its writer seeks back): an error in the system's words.
    let est = d.join("e.csv");
    ok(&["fuse", p(d), "--out", p(&est)]);
    let drain = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            fs::File::open(fifo).unwrap().read_to_end(&mut bytes).unwrap();
        })
    };
    let err = crate::util::fails(&["ros-export", p(&est), "--out", p(&fifo)]);
    joined(drain, "ros-export");
    assert!(err.contains("pipe: writing MCAP: Illegal seek"), "{err}");
    assert!(fs::metadata(&fifo).unwrap().file_type().is_fifo(), "still a FIFO");
}

#[test]
fn a_stale_partial_file_is_reported_and_removed() {
    let dir = simulated_log("2", &[]);
    let d = dir.path();
    let stale = d.join("e.csv.Ab12Cd.partial");
    fs::write(&stale, "half an estimate").unwrap();
    let o = locfuse(&["fuse", p(d), "--out", p(&d.join("e.csv"))], None);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("removed") && err.contains("e.csv.Ab12Cd.partial"), "{err}");
    assert!(!stale.exists());
}

/// Start `locfuse ARGS`, wait until it has a temporary file in `watch`, send `signal`, and
/// return its exit code.
fn interrupt(args: &[&str], watch: &Path, signal: &str) -> Option<i32> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_locfuse"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the binary runs");
    // A bound on the wait (12 000 polls of 5 ms), not a timing assertion.
    let mut polls = 0;
    while partials(watch).is_empty() {
        polls += 1;
        assert!(polls < 12_000, "no temporary file appeared");
        assert!(child.try_wait().expect("waitable").is_none(), "finished before it could be interrupted");
        std::thread::sleep(Duration::from_millis(5));
    }
    let sent = Command::new("kill").args([&format!("-{signal}"), &child.id().to_string()]).status();
    assert!(sent.expect("kill runs").success());
    child.wait().expect("waitable").code()
}

#[test]
fn signals_remove_the_temporary_files() {
    let dir = simulated_log("600", &[]);
    let d = dir.path();
    let est = d.join("e.csv");
    for (signal, code) in [("INT", 130), ("TERM", 143), ("HUP", 129)] {
        let got = interrupt(&["fuse", p(d), "--out", p(&est)], d, signal);
        assert_eq!(got, Some(code), "SIG{signal}");
        assert!(partials(d).is_empty(), "SIG{signal} left {:?}", partials(d));
        assert!(!est.exists());
    }
    // simulate too; a re-run into the same directory then works without --force.
    let out = tempfile::tempdir().unwrap();
    let got = interrupt(&["simulate", "--duration", "3000", "--out", p(out.path())], out.path(), "TERM");
    assert_eq!(got, Some(143));
    assert!(partials(out.path()).is_empty(), "{:?}", partials(out.path()));
    ok(&["simulate", "--duration", "1", "--out", p(out.path())]);
    // simulate's camera frames too: interrupted while a frame is being written (its temporary
    // file seen in camera/), it leaves no unfinished frame (each was `NAME.partial`, which the
    // signal left behind).
    let out = tempfile::tempdir().unwrap();
    let cam = out.path().join("camera");
    let mut child = Command::new(env!("CARGO_BIN_EXE_locfuse"))
        .args(["simulate", "--camera", "--duration", "3000", "--out", p(out.path())])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the binary runs");
    // A bound on the wait (a tight poll, to catch a frame's short-lived temporary file), not a
    // timing assertion.
    let mut polls = 0u32;
    while !cam.is_dir() || partials(&cam).iter().all(|f| !f.to_string_lossy().contains(".png.")) {
        polls += 1;
        assert!(polls < 2_000_000, "no frame's temporary file appeared");
        assert!(child.try_wait().expect("waitable").is_none(), "finished before it could be interrupted");
    }
    let sent = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    assert!(sent.expect("kill runs").success());
    assert_eq!(child.wait().expect("waitable").code(), Some(143));
    assert!(partials(&cam).is_empty(), "{:?}", partials(&cam));
    assert!(partials(out.path()).is_empty(), "{:?}", partials(out.path()));
}
