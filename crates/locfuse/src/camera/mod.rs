//! Camera images of ceiling marks (`docs/landmarks.md`): the `camera/` directory of a log
//! (`frames.csv` and PNG frames), the AprilTag `tag36h11` detector that turns frames into
//! `markers.csv`, and the tags' printed patterns for the simulator's renderer.
//!
//! The detector is the AprilTag 3 C library through the `apriltag` crate (the comparison with
//! the pure-Rust `kornia-apriltag` is in `docs/landmarks.md`). Its pixel coordinates put the
//! top-left pixel's centre at (0.5, 0.5); ours, OpenCV's, at (0, 0): detections are shifted by
//! half a pixel.

pub mod tag36h11;

use std::collections::{BTreeSet, HashSet};
use std::path::{Path, PathBuf};

use locfuse_sim::camera::{GreyImage, TagImage};

use crate::log::LogError;
use crate::log::csvfile::{parse_stamp_nanos, read_header};
use crate::log::write::AtomicFile;

/// The columns of `camera/frames.csv`.
pub const FRAME_COLUMNS: [&str; 2] = ["t", "file"];

/// Cells per side of a printed tag36h11 tag: the 8-cell black square and a one-cell white
/// margin around it.
pub const TAG_CELLS: usize = 10;
/// Cells per side of the black square (`mark_size_m` spans them).
pub const TAG_BLACK_CELLS: usize = 8;

/// The printed pattern of tag36h11 tag `id` as grey cells (0 black, 255 white), with its
/// one-cell white margin; `None` for an id beyond the family's 587.
pub fn tag_image(id: u32) -> Option<TagImage> {
    let code = *tag36h11::CODES.get(usize::try_from(id).ok()?)?;
    let mut grey = vec![255u8; TAG_CELLS * TAG_CELLS];
    for r in 1..=TAG_BLACK_CELLS {
        for c in 1..=TAG_BLACK_CELLS {
            grey[r * TAG_CELLS + c] = 0;
        }
    }
    for i in 0..tag36h11::NBITS {
        if code & (1u64 << (tag36h11::NBITS - 1 - i)) != 0 {
            let (x, y) = (usize::from(tag36h11::BIT_X[i]) + 1, usize::from(tag36h11::BIT_Y[i]) + 1);
            grey[y * TAG_CELLS + x] = 255;
        }
    }
    Some(TagImage { cells: TAG_CELLS, black_cells: TAG_BLACK_CELLS, grey })
}

/// Write an 8-bit grey PNG as every other output ([`AtomicFile`]): a temporary file beside it,
/// renamed when complete, removed on an error or on SIGINT, SIGTERM and SIGHUP. The directory
/// is not searched for the unfinished frames of killed runs: the caller sweeps it once
/// ([`crate::log::write::remove_stale_partials`]) before its frames.
///
/// # Errors
/// The file cannot be written.
pub fn write_png(path: &Path, img: &GreyImage) -> Result<(), LogError> {
    let mut file = AtomicFile::create_in_swept_dir(path, "")?;
    let io =
        |e: png::EncodingError| LogError::Io { path: path.to_path_buf(), error: std::io::Error::other(e) };
    // The encoder writes through `&mut file`, so the file is still ours to finish (a dropped
    // unfinished `AtomicFile` removes its temporary file).
    let mut enc = png::Encoder::new(&mut file, img.width_px, img.height_px);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut writer = enc.write_header().map_err(io)?;
    writer.write_image_data(&img.data).map_err(io)?;
    writer.finish().map_err(io)?;
    file.finish()?;
    Ok(())
}

/// The most pixels of a frame that [`read_png`] decodes: 8192 × 8192, beyond a ceiling camera's
/// frame (64 MB grey, 256 MB as RGBA while decoding). A header declares the size before the data,
/// so a corrupted one (100 000 × 100 000 px) is refused before memory is taken for it.
pub const MAX_FRAME_PIXELS: u64 = 8192 * 8192;
/// The smallest side of a frame (px) given to the detector: a tag36h11 tag is 10 cells across,
/// and the AprilTag C library fails without a word on frames 4 px high (a segmentation fault).
pub const MIN_FRAME_SIDE_PX: u32 = 16;
/// The longest side of a frame (px) given to the detector: the AprilTag C library aborts the
/// process on a side of 65 536 px (`Assertion 'h < 32768' failed` after its decimation by 2),
/// and a 16 × 65 536 frame is within [`MAX_FRAME_PIXELS`]; no ceiling camera's side is longer
/// than this.
pub const MAX_FRAME_SIDE_PX: u32 = 16_384;

/// Read a PNG, grey or colour (RGB, RGBA, grey with alpha: converted to grey by the Rec. 601
/// luma weights; alpha ignored); 16-bit samples keep their high byte, palettes and fewer bits
/// are expanded. `expected`: the frame size `[camera]` gives (`width_px`, `height_px`); a frame
/// of another size is refused, since the intrinsics would not be its own.
///
/// # Errors
/// A missing or unreadable file, a PNG that is not 8-bit, or a palette image; a frame of another
/// size than `expected` or larger than [`MAX_FRAME_PIXELS`]: in words, before the image data is
/// decoded. (A frame too small for a tag is the detector's to refuse: [`Detector::detect`].)
pub fn read_png(path: &Path, expected: Option<(u32, u32)>) -> Result<GreyImage, String> {
    let file = std::fs::File::open(path).map_err(|e| format!("cannot open the image: {e}"))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| format!("not a readable PNG: {e}"))?;
    let (w, h) = (reader.info().width, reader.info().height);
    if let Some((ew, eh)) = expected
        && (w, h) != (ew, eh)
    {
        return Err(format!("a {w}×{h} px frame, where robot.toml's [camera] says {ew}×{eh} px"));
    }
    if u64::from(w) * u64::from(h) > MAX_FRAME_PIXELS {
        return Err(format!(
            "a {w}×{h} px frame: more than {MAX_FRAME_PIXELS} pixels (8192 × 8192), beyond a ceiling \
             camera's (a corrupted header?)"
        ));
    }
    if w.max(h) > MAX_FRAME_SIDE_PX {
        return Err(format!(
            "a {w}×{h} px frame: a side longer than {MAX_FRAME_SIDE_PX} px, beyond a ceiling camera's (a \
             corrupted header?)"
        ));
    }
    let size = reader.output_buffer_size().ok_or("the PNG is too large")?;
    let mut buf = vec![0u8; size];
    let info = reader.next_frame(&mut buf).map_err(|e| format!("not a readable PNG: {e}"))?;
    if info.bit_depth != png::BitDepth::Eight {
        return Err(format!("a {:?}-bit PNG; 8-bit grey or RGB is needed", info.bit_depth));
    }
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err("a palette PNG that could not be expanded".into()),
    };
    let data = buf[..info.buffer_size()]
        .chunks_exact(channels)
        .map(|p| match channels {
            1 | 2 => p[0],
            _ => {
                let y = 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]);
                #[expect(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "in 0–255")]
                let g = y.round() as u8;
                g
            }
        })
        .collect();
    Ok(GreyImage { width_px: info.width, height_px: info.height, data })
}

/// One row of `camera/frames.csv`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameRow {
    /// Stamp (ns).
    pub t_nanos: i64,
    /// The image, `camera/` joined with the row's `file`.
    pub path: PathBuf,
    /// 1-based line in `frames.csv`.
    pub line: u64,
}

/// The frames listed in `DIR/camera/frames.csv`, in file order; a row that cannot be used (a
/// bad stamp, an empty file name, a frame listed twice, a stamp not after the previous one) is
/// reported in the warnings with its file and line and skipped.
///
/// # Errors
/// A missing or unreadable `frames.csv`, or one whose header is not `t,file`.
pub fn read_frame_list(dir: &Path) -> Result<(Vec<FrameRow>, Vec<String>), LogError> {
    let path = dir.join("camera").join("frames.csv");
    let file = std::fs::File::open(&path).map_err(|e| LogError::Io { path: path.clone(), error: e })?;
    let mut reader = csv::ReaderBuilder::new().has_headers(true).flexible(true).from_reader(file);
    let header = read_header(&mut reader, &path)?;
    if header != FRAME_COLUMNS {
        return Err(LogError::Row {
            path,
            line: 1,
            reason: format!("header `{}` is not {}", header.join(","), FRAME_COLUMNS.join(",")),
        });
    }
    let (mut frames, mut warnings) = (Vec::new(), Vec::new());
    let (mut files, mut last_t) = (HashSet::new(), None::<i64>);
    for record in reader.records() {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                let line = e.position().map_or(0, csv::Position::line);
                warnings.push(format!("{}:{line}: unreadable row ({e}); skipped", path.display()));
                continue;
            }
        };
        let line = record.position().map_or(0, csv::Position::line);
        let at = |what: String| format!("{}:{line}: {what}; frame skipped", path.display());
        if record.len() != 2 {
            warnings.push(at(format!("{} fields, expected 2 (t,file)", record.len())));
            continue;
        }
        let t_nanos = match parse_stamp_nanos(record[0].trim()) {
            Ok(t) => t,
            Err(e) => {
                warnings.push(at(format!("column `t`: {e}")));
                continue;
            }
        };
        let name = record[1].trim();
        if name.is_empty() {
            warnings.push(at("column `file`: empty".into()));
            continue;
        }
        if !files.insert(name.to_owned()) {
            warnings.push(at(format!("column `file`: {name} is listed twice")));
            continue;
        }
        if let Some(last) = last_t
            && t_nanos <= last
        {
            warnings.push(at("column `t`: not after the previous frame's stamp".into()));
            continue;
        }
        last_t = Some(t_nanos);
        frames.push(FrameRow { t_nanos, path: dir.join("camera").join(name), line });
    }
    Ok((frames, warnings))
}

/// One tag found in a frame, in our pixel convention (OpenCV's: the top-left pixel's centre
/// at (0, 0)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagSighting {
    /// The tag's id in tag36h11.
    pub id: u32,
    /// Centre along image x (px).
    pub u_px: f64,
    /// Centre along image y (px).
    pub v_px: f64,
    /// Direction of the tag's x axis in the image, `atan2(dv, du)` (rad).
    pub psi_rad: f64,
    /// The black square's corners (px): top-left, top-right, bottom-right, bottom-left of the
    /// printed tag.
    pub corners_px: [[f64; 2]; 4],
    /// The decoder's decision margin (larger is surer).
    pub decision_margin: f64,
    /// Bits corrected in decoding.
    pub hamming: u32,
}

/// The tag36h11 detector with the settings `docs/landmarks.md` measures.
pub struct Detector {
    inner: apriltag::Detector,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Detector(tag36h11)")
    }
}

/// Quad decimation of the detector (the AprilTag default).
const DECIMATE: f32 = 2.0;
/// Gaussian smoothing before segmentation (px): pixel noise otherwise makes many small quads
/// to reject, which costs time (`docs/landmarks.md`).
const SIGMA_PX: f32 = 0.8;

impl Detector {
    /// A detector of tag36h11 correcting up to one bit, single-threaded.
    ///
    /// # Errors
    /// The C library refuses to build the detector (out of memory).
    pub fn new() -> Result<Self, String> {
        let mut inner = apriltag::Detector::builder()
            .add_family_bits(apriltag::Family::tag_36h11(), 1)
            .build()
            .map_err(|e| format!("cannot build the AprilTag detector: {e}"))?;
        inner.set_decimation(DECIMATE);
        inner.set_sigma(SIGMA_PX);
        inner.set_thread_number(1);
        Ok(Self { inner })
    }

    /// The tags in `img`.
    ///
    /// # Errors
    /// An image the C library cannot hold.
    pub fn detect(&mut self, img: &GreyImage) -> Result<Vec<TagSighting>, String> {
        if img.width_px.min(img.height_px) < MIN_FRAME_SIDE_PX {
            return Err(format!(
                "a {}×{} px frame: too small for a tag (at least {MIN_FRAME_SIDE_PX} px a side)",
                img.width_px, img.height_px
            ));
        }
        if img.width_px.max(img.height_px) > MAX_FRAME_SIDE_PX {
            return Err(format!(
                "a {}×{} px frame: a side longer than {MAX_FRAME_SIDE_PX} px, which the detector cannot hold",
                img.width_px, img.height_px
            ));
        }
        let (w, h) = (img.width_px as usize, img.height_px as usize);
        if img.data.len() != w * h {
            return Err(format!("{} bytes for a {w}×{h} px frame", img.data.len()));
        }
        let mut buf = apriltag::Image::zeros_with_alignment(w, h, apriltag::image_buf::DEFAULT_ALIGNMENT_U8)
            .map_err(|e| format!("cannot allocate a {w}×{h} image: {e}"))?;
        let stride = buf.stride();
        let dst = buf.as_slice_mut();
        for (j, row) in img.data.chunks_exact(w).enumerate() {
            dst[j * stride..j * stride + w].copy_from_slice(row);
        }
        let found = self.inner.detect(&buf);
        Ok(found
            .iter()
            .filter_map(|d| {
                let id = u32::try_from(d.id()).ok()?;
                let c = d.center();
                // AprilTag's corners wrap the tag from its bottom-left: (−1, 1), (1, 1), (1, −1),
                // (−1, −1) of its frame, whose y points up the printed tag.
                let q = d.corners().map(|p| [p[0] - 0.5, p[1] - 0.5]);
                let corners_px = [q[3], q[2], q[1], q[0]];
                let (rx, ry) = (q[1][0] + q[2][0] - q[0][0] - q[3][0], q[1][1] + q[2][1] - q[0][1] - q[3][1]);
                Some(TagSighting {
                    id,
                    u_px: c[0] - 0.5,
                    v_px: c[1] - 0.5,
                    psi_rad: ry.atan2(rx),
                    corners_px,
                    decision_margin: f64::from(d.decision_margin()),
                    hamming: u32::try_from(d.hamming()).unwrap_or(u32::MAX),
                })
            })
            .collect())
    }
}

/// `n` frames for `locfuse bench --detect`: a 640×480 upward camera 2 m under the ceiling, one
/// tag36h11 tag 0.25 m wide (52 px), poses spread over ±0.5 m, any heading and tilts up to 5°,
/// pixel noise 2 and a 0.8 px blur, from `seed`.
pub fn bench_frames(n: usize, seed: u64) -> Vec<GreyImage> {
    use locfuse_core::Euler;
    use locfuse_core::landmark::Mark;
    use nalgebra::Vector3;
    // The simulator's camera: 640×480, 60° across the height, looking up, 2 m under the ceiling.
    let cam = locfuse_core::camera::PinholeCamera {
        mark_size_m: 0.25,
        ..locfuse_sim::SimConfig::new(locfuse_sim::Scenario::Flat, 1.0).pinhole()
    };
    let mark = Mark { id: 3, x_m: 0.0, y_m: 0.0, yaw_rad: 0.4 };
    let Some(tag) = tag_image(mark.id) else { return Vec::new() };
    let params = locfuse_sim::camera::RenderParams { noise_rms: 2.0, blur_px: 0.8, ..Default::default() };
    let mut r = locfuse_sim::camera::Renderer::new(cam, vec![(mark, tag)], params, seed);
    // An additive recurrence: evenly spread, deterministic poses.
    let spread = |k: usize, a: f64| (0.5 + a * (k as f64 + 1.0)).fract() * 2.0 - 1.0;
    (0..n)
        .map(|k| {
            let tilt = 5f64.to_radians();
            let att = Euler::new(
                tilt * spread(k, 0.7549),
                tilt * spread(k, 0.5698),
                std::f64::consts::PI * spread(k, 0.618),
            );
            r.render(att, &Vector3::new(0.5 * spread(k, 0.4142), 0.5 * spread(k, 0.7320), 0.0))
        })
        .collect()
}

/// A decision margin below this is not trusted: the detection is reported and dropped.
pub const MIN_DECISION_MARGIN: f64 = 20.0;

/// What `detect` did.
#[derive(Clone, Debug, Default)]
pub struct DetectSummary {
    /// Frames listed, read and given to the detector.
    pub frames: u64,
    /// Detections written.
    pub detections: u64,
    /// Frames skipped (unreadable, listed twice, …).
    pub skipped_frames: u64,
    /// Detections dropped (an id not in the map, a low margin, a tag seen twice in a frame).
    pub dropped: u64,
    /// Every problem, with file and line (one per frame or detection).
    pub warnings: Vec<String>,
    /// Seconds spent in the detector.
    pub detect_secs: f64,
}

/// Detect tags in the frames of `DIR/camera/` and write them to `out` in the `markers.csv`
/// format, plus the corner columns (`docs/log-format.md`), written through a temporary file.
/// `known` is the map's ids: a tag not in it is reported and dropped; `None` keeps every id.
/// `size`: the frame size of `robot.toml`'s `[camera]` (`width_px`, `height_px`), if it gives
/// one; a frame of another size is skipped (see [`read_png`]).
///
/// # Errors
/// A missing or malformed `frames.csv` header, no frame listed that can be read, or an output
/// that cannot be written; a bad frame or detection is a warning, and the run goes on.
pub fn detect_dir(
    dir: &Path,
    out: &Path,
    known: Option<&BTreeSet<u32>>,
    size: Option<(u32, u32)>,
) -> Result<DetectSummary, LogError> {
    let (frames, mut warnings) = read_frame_list(dir)?;
    let mut s = DetectSummary { skipped_frames: warnings.len() as u64, ..DetectSummary::default() };
    let mut detector = Detector::new().map_err(|e| LogError::Path { path: dir.join("camera"), reason: e })?;
    let mut file = AtomicFile::create(out, &MARKER_COLUMNS.join(","))?;
    let list = dir.join("camera").join("frames.csv");
    for f in &frames {
        let at = |what: String| format!("{}:{}: {}: {what}", list.display(), f.line, f.path.display());
        let img = match read_png(&f.path, size) {
            Ok(i) => i,
            Err(e) => {
                warnings.push(at(format!("{e}; frame skipped")));
                s.skipped_frames += 1;
                continue;
            }
        };
        let t0 = std::time::Instant::now();
        let found = match detector.detect(&img) {
            Ok(v) => v,
            Err(e) => {
                warnings.push(at(format!("{e}; frame skipped")));
                s.skipped_frames += 1;
                continue;
            }
        };
        s.detect_secs += t0.elapsed().as_secs_f64();
        // A frame the detector looked at (one it refused is a skipped frame).
        s.frames += 1;
        let mut seen = HashSet::new();
        for d in &found {
            let problem = if known.is_some_and(|k| !k.contains(&d.id)) {
                Some(format!("tag {} is not in robot.toml's [[marks]]", d.id))
            } else if d.decision_margin < MIN_DECISION_MARGIN {
                Some(format!(
                    "tag {}: decision margin {:.1} below {MIN_DECISION_MARGIN}",
                    d.id, d.decision_margin
                ))
            } else if found.iter().filter(|o| o.id == d.id).count() > 1 {
                // Every copy is dropped; the warning is given once.
                Some(if seen.insert(d.id) {
                    format!("tag {} appears more than once in the frame", d.id)
                } else {
                    String::new()
                })
            } else {
                None
            };
            if let Some(p) = problem {
                if !p.is_empty() {
                    warnings.push(at(format!("{p}; detection dropped")));
                }
                s.dropped += 1;
                continue;
            }
            let c = &d.corners_px;
            let values = [
                f64::from(d.id),
                d.u_px,
                d.v_px,
                d.psi_rad,
                c[0][0],
                c[0][1],
                c[1][0],
                c[1][1],
                c[2][0],
                c[2][1],
                c[3][0],
                c[3][1],
            ];
            file.write_row(f.t_nanos, &values)?;
            s.detections += 1;
        }
    }
    if s.frames == 0 {
        // Nothing to detect in: an empty markers.csv would read as "no mark seen".
        if s.skipped_frames == 0 {
            return Err(LogError::Path {
                path: list,
                reason: "lists no frame (a header only), so no markers.csv was written".into(),
            });
        }
        let shown: Vec<&str> = warnings.iter().take(3).map(String::as_str).collect();
        return Err(LogError::Path {
            path: list,
            reason: format!(
                "none of the {} frames listed could be read, so no markers.csv was written: {}{}",
                s.skipped_frames,
                shown.join("; "),
                if warnings.len() > 3 { "; …" } else { "" }
            ),
        });
    }
    file.finish()?;
    s.warnings = warnings;
    Ok(s)
}

/// `markers.csv` with the corners `locfuse detect` writes.
pub use crate::log::columns::MARKER_COLUMNS;
