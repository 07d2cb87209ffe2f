//! Import speed from MCAP (the target: ≥ 1 M messages per second).
//!
//! `cargo bench -p locfuse --bench ros_import`. A synthetic bag of 200 000 messages (IMU at
//! 100 Hz and wheel odometry at 50 Hz, as `ros2 bag record` writes them: zstd-compressed chunks,
//! and the same uncompressed) is written once; `decode` times reading, decompressing and
//! decoding every message; `import` the whole `ros-import` with its CSV files. Throughput is in
//! messages per second (divan's `item/s`).

use std::path::{Path, PathBuf};

use divan::{Bencher, black_box, counter::ItemsCount};
use locfuse::ros::import;

fn main() {
    divan::main();
}

const MESSAGES: usize = 200_000;

fn bag(dir: &Path, compression: Option<mcap::Compression>) -> PathBuf {
    let path = dir.join(if compression.is_some() { "zstd.mcap" } else { "plain.mcap" });
    locfuse::ros::synthetic_bag(&path, MESSAGES as u64, compression).expect("a bag");
    path
}

fn bags() -> &'static (tempfile::TempDir, PathBuf, PathBuf) {
    static BAGS: std::sync::OnceLock<(tempfile::TempDir, PathBuf, PathBuf)> = std::sync::OnceLock::new();
    BAGS.get_or_init(|| {
        let d = tempfile::tempdir().expect("a temporary directory");
        let z = bag(d.path(), Some(mcap::Compression::Zstd));
        let p = bag(d.path(), None);
        (d, z, p)
    })
}

#[divan::bench(args = ["zstd", "uncompressed"], sample_count = 10)]
fn decode(b: Bencher<'_, '_>, which: &str) {
    let (_, z, p) = bags();
    let path = if which == "zstd" { z } else { p };
    b.counter(ItemsCount::new(MESSAGES)).bench(|| {
        let n = import::decode_only(black_box(path)).expect("decoded");
        assert_eq!(n, MESSAGES as u64);
    });
}

#[divan::bench(args = ["zstd", "uncompressed"], sample_count = 10)]
fn import(b: Bencher<'_, '_>, which: &str) {
    let (d, z, p) = bags();
    let path = if which == "zstd" { z } else { p };
    let mut k = 0;
    b.counter(ItemsCount::new(MESSAGES)).bench_local(|| {
        k += 1;
        let out = d.path().join(format!("log-{which}-{k}"));
        import::import(black_box(path), &out, &import::Options::default()).expect("imported");
        std::fs::remove_dir_all(&out).expect("removed");
    });
}
