//! Ceiling landmarks from camera images (docs/landmarks.md): the detector on rendered frames,
//! tilt-aware fixes against the vertical-camera model, `locfuse detect` on bad input.
//! See: issue 16.

use std::f64::consts::PI;

use locfuse::camera::{Detector, tag_image};
use locfuse::run::measurement;
use locfuse::setup::{Method, estimator, stream_params};
use locfuse::simulate::robot_config;
use locfuse_core::camera::{PinholeCamera, Tilt, mark_point};
use locfuse_core::fusion::angle_diff;
use locfuse_core::landmark::Mark;
use locfuse_core::mse_fusion::Variant;
use locfuse_core::pose::{Euler, rotation_from_euler};
use locfuse_core::{Measurement, Rejection, SensorSet, Stream};
use locfuse_sim::camera::{GreyImage, RenderParams, Renderer};
use locfuse_sim::{Event, LandmarkMode, Scenario, SimConfig, Simulator};
use nalgebra::Vector3;

use crate::util::locfuse;

/// The simulator's camera (640×480, 60° across the height, looking up), mounted 10 cm above
/// and 5 cm ahead of the body origin, 2.2 m under the ceiling.
fn camera(mark_size_m: f64) -> PinholeCamera {
    PinholeCamera {
        position_m: Vector3::new(0.05, 0.0, -0.1),
        ceiling_height_m: 2.2,
        mark_size_m,
        ..SimConfig::new(Scenario::Flat, 1.0).pinhole()
    }
}

/// A low-discrepancy sequence in [0, 1): frame `k`, coordinate `d`.
fn spread(k: usize, d: usize) -> f64 {
    let a = [0.754_877_666, 0.569_840_291, 0.618_033_988, 0.414_213_562, 0.732_050_808][d];
    (0.5 + a * (k as f64 + 1.0)).fract()
}

/// The shortest side of the mark's black square in the image (px), if wholly in view.
fn side_px(cam: &PinholeCamera, att: Euler, pos: &Vector3<f64>, mark: &Mark) -> Option<f64> {
    let r = rotation_from_euler(att);
    let h = 0.5 * cam.mark_size_m;
    let c: Vec<(f64, f64)> = [(-h, -h), (h, -h), (h, h), (-h, h)]
        .iter()
        .map(|&(a, b)| cam.pixel_of_world_point(&r, pos, &mark_point(mark, a, b, cam.ceiling_height_m)))
        .collect::<Option<_>>()?;
    c.iter().all(|&(u, v)| cam.in_image(u, v)).then_some(())?;
    (0..4).map(|i| (c[i].0 - c[(i + 1) % 4].0).hypot(c[i].1 - c[(i + 1) % 4].1)).reduce(f64::min)
}

/// Detection rate, centre RMS (px) and angle RMS (rad) of the detector on `frames` rendered
/// frames of one tag from spread poses (tilts up to 10°), against the camera model's exact
/// projection.
fn detector_on_rendered_frames(params: RenderParams, frames: usize) -> (f64, f64, f64) {
    let cam = camera(0.22);
    let mark = Mark { id: 42, x_m: 1.0, y_m: -2.0, yaw_rad: 0.6 };
    let mut renderer = Renderer::new(cam, vec![(mark, tag_image(42).expect("a tag36h11 id"))], params, 9);
    let mut detector = Detector::new().expect("a detector");
    let (mut n, mut found, mut e_centre, mut e_angle) = (0u32, 0u32, 0.0, 0.0);
    for k in 0..frames {
        let tilt = 10f64.to_radians();
        let att = Euler::new(
            tilt * (2.0 * spread(k, 0) - 1.0),
            tilt * (2.0 * spread(k, 1) - 1.0),
            PI * (2.0 * spread(k, 2) - 1.0),
        );
        let pos = Vector3::new(
            mark.x_m + 0.5 * (2.0 * spread(k, 3) - 1.0),
            mark.y_m + 0.5 * (2.0 * spread(k, 4) - 1.0),
            0.0,
        );
        if side_px(&cam, att, &pos, &mark).is_none_or(|s| s < 40.0) {
            continue;
        }
        n += 1;
        let truth = cam.detection_of_mark(att, &pos, &mark).expect("in view");
        let img = renderer.render(att, &pos);
        if let Some(d) = detector.detect(&img).expect("a frame").iter().find(|d| d.id == 42) {
            found += 1;
            e_centre += (d.u_px - truth.u_px).powi(2) + (d.v_px - truth.v_px).powi(2);
            e_angle += angle_diff(d.psi_rad, truth.psi_rad).powi(2);
        }
    }
    assert!(
        n as usize >= frames / 2,
        "only {n} of {frames} frames have the tag wholly in view, with a side of 40 px"
    );
    let f = f64::from(found);
    (f / f64::from(n), (e_centre / f).sqrt(), (e_angle / f).sqrt())
}

#[test]
fn the_detector_meets_the_targets_on_noise_free_frames() {
    let (rate, centre_px, angle_rad) =
        detector_on_rendered_frames(RenderParams { noise_rms: 0.0, ..RenderParams::default() }, 24);
    println!(
        "noise-free: detected {:.1} %, centre RMS {centre_px:.3} px, angle RMS {:.3}°",
        100.0 * rate,
        angle_rad.to_degrees()
    );
    assert!(rate >= 0.99, "{rate}");
    assert!(centre_px <= 0.3, "{centre_px}");
    assert!(angle_rad.to_degrees() <= 0.5, "{}", angle_rad.to_degrees());
}

#[test]
fn the_detector_finds_tags_in_noisy_blurred_frames() {
    let (rate, centre_px, angle_rad) = detector_on_rendered_frames(
        RenderParams { noise_rms: 4.0, blur_px: 0.8, ..RenderParams::default() },
        24,
    );
    println!(
        "noise 4, blur 0.8 px: detected {:.1} %, centre RMS {centre_px:.3} px, angle RMS {:.3}°",
        100.0 * rate,
        angle_rad.to_degrees()
    );
    assert!(rate >= 0.99, "{rate}");
    assert!(centre_px <= 0.5 && angle_rad.to_degrees() <= 1.0);
}

#[test]
fn every_rendered_tag_id_reads_back() {
    // The code-word table against the C library's own: tags rendered from the table decode
    // to their ids (a few across the family).
    let cam = camera(0.3);
    let mut detector = Detector::new().unwrap();
    for id in [0u32, 1, 17, 100, 299, 586] {
        let mark = Mark { id, x_m: 0.0, y_m: 0.0, yaw_rad: 0.0 };
        let params = RenderParams { noise_rms: 0.0, supersample: 2, ..RenderParams::default() };
        let mut r = Renderer::new(cam, vec![(mark, tag_image(id).unwrap())], params, 1);
        let img = r.render(Euler::new(0.0, 0.0, 0.3), &Vector3::zeros());
        let ids: Vec<u32> = detector.detect(&img).unwrap().iter().map(|d| d.id).collect();
        assert_eq!(ids, [id]);
    }
    assert!(tag_image(587).is_none());
}

/// Horizontal RMS error (m) of the fixes from each sighting of a hills run, with the
/// estimator's roll and pitch and with the vertical-camera assumption.
fn fix_errors_on_hills() -> (f64, f64) {
    let mut cfg = SimConfig::new(Scenario::Hills, 60.0);
    cfg.landmark_mode = LandmarkMode::Camera;
    cfg.mark_size_m = 0.25;
    let mut sim = Simulator::new(&cfg, 4);
    let robot = robot_config(&sim);
    let cam = cfg.pinhole();
    let est = estimator(&robot, Method::Mse(Variant::Consistent)).expect("valid parameters");
    let mut stream = Stream::new(est, stream_params(&robot, SensorSet::ALL));
    let (mut n, mut tilted, mut level) = (0.0, 0.0, 0.0);
    while let Some(e) = sim.next_event() {
        let m = match e {
            Event::Frame { t_nanos, position_m, attitude } => {
                let Some(d) = cam.ideal_detection(attitude, &position_m, sim.marks()) else { continue };
                let mark = *sim.marks().iter().find(|m| m.id == d.id).expect("a mark of the map");
                let p = stream.pose();
                let z_m = p.position_m.z;
                let t = Tilt {
                    roll_rad: p.attitude.roll_rad,
                    pitch_rad: p.attitude.pitch_rad,
                    z_m,
                    ..Tilt::default()
                };
                let err = |f: locfuse_core::landmark::LandmarkFix| {
                    (f.x_m - position_m.x).powi(2) + (f.y_m - position_m.y).powi(2)
                };
                tilted += err(cam.fix(&d, &mark, &t).expect("a fix"));
                level += err(cam.fix(&d, &mark, &Tilt { z_m, ..Tilt::default() }).expect("a fix"));
                n += 1.0;
                (t_nanos, Measurement::Sighting { mark, detection: d })
            }
            e => match measurement(&sim, &e) {
                Some(m) => m,
                None => continue,
            },
        };
        // The stream may refuse a sighting whose ray misses the ceiling or a fix the estimator
        // gates; anything else is a defect.
        let r = stream.push(m.0, &m.1, |_| ());
        assert!(
            matches!(r, Ok(_) | Err(Rejection::NoFix { .. } | Rejection::Gated { .. })),
            "{r:?} at {} ns",
            m.0
        );
    }
    assert!(n > 40.0, "{n} sightings");
    ((tilted / n).sqrt(), (level / n).sqrt())
}

#[test]
fn tilt_aware_fixes_beat_the_vertical_camera_on_hills() {
    let (tilted_m, level_m) = fix_errors_on_hills();
    println!(
        "hills fixes: tilt-aware {:.1} mm RMS, vertical camera {:.1} mm RMS ({:.1}×)",
        1e3 * tilted_m,
        1e3 * level_m,
        level_m / tilted_m
    );
    assert!(level_m >= 3.0 * tilted_m, "{tilted_m} {level_m}");
}

#[test]
fn detect_reports_bad_frames_and_goes_on_and_fuse_detects_by_itself() {
    let dir = crate::util::simulated_log("4", &["--camera", "--set", "mark_size=0.25"]);
    let d = dir.path();
    let cam = d.join("camera");
    // A missing image, one listed twice, an unreadable one.
    std::fs::write(cam.join("broken.png"), b"not a png").unwrap();
    // Frames of the wrong size: 4×4 px (the C library's segmentation fault), 320×240 px where
    // [camera] says 640×480, and a header that declares 100 000 × 100 000 px (40 GB).
    for (name, w, h) in [("tiny.png", 4, 4), ("small.png", 320, 240)] {
        let img = GreyImage { width_px: w, height_px: h, data: vec![128; (w * h) as usize] };
        locfuse::camera::write_png(&cam.join(name), &img).unwrap();
    }
    std::fs::write(cam.join("huge.png"), png_header_only(100_000, 100_000)).unwrap();
    let mut list = std::fs::read_to_string(cam.join("frames.csv")).unwrap();
    list.push_str("10.0,missing.png\n11.0,000001.png\n12.0,broken.png\nnot-a-time,000002.png\n");
    list.push_str("13.0,tiny.png\n14.0,small.png\n15.0,huge.png\n");
    std::fs::write(cam.join("frames.csv"), list).unwrap();
    // A tag not in the map: drop every mark from robot.toml but one.
    let robot = std::fs::read_to_string(d.join("robot.toml")).unwrap();
    let first_mark = robot.find("[[marks]]").unwrap();
    let kept = robot[..first_mark].to_owned() + "[[marks]]\nid = 1\nx_m = -2.0\ny_m = -2.0\nyaw_rad = 0.0\n";
    let initial = &robot[robot.find("[initial]").unwrap()..];
    std::fs::write(d.join("robot.toml"), kept + "\n" + initial).unwrap();
    let o = locfuse(&["detect", d.to_str().unwrap()], None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("panicked"));
    assert!(err.contains("frames.csv:7:") && err.contains("missing.png: cannot open the image"), "{err}");
    assert!(err.contains("frames.csv:8: column `file`: 000001.png is listed twice"), "{err}");
    assert!(err.contains("frames.csv:9:") && err.contains("broken.png: not a readable PNG"), "{err}");
    assert!(err.contains("frames.csv:10: column `t`"), "{err}");
    assert!(err.contains("tiny.png: a 4×4 px frame, where robot.toml's [camera] says 640×480 px"), "{err}");
    assert!(err.contains("small.png: a 320×240 px frame, where robot.toml's [camera] says 640×480"), "{err}");
    assert!(err.contains("huge.png: a 100000×100000 px frame, where"), "{err}");
    assert!(err.contains("is not in robot.toml's [[marks]]; detection dropped"), "{err}");
    // Nothing is fused from a map that lacks the seen tags, but the run goes on; with the map
    // back, `fuse` detects by itself when markers.csv is missing.
    std::fs::write(d.join("robot.toml"), robot).unwrap();
    std::fs::remove_file(d.join("markers.csv")).unwrap();
    let out = d.join("est.csv");
    let o = locfuse(&["fuse", d.to_str().unwrap(), "--out", out.to_str().unwrap()], None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("detecting the marks first"), "{err}");
    let markers = std::fs::read_to_string(d.join("markers.csv")).unwrap();
    assert!(markers.starts_with("t,id,u,v,psi,u0,v0") && markers.lines().count() >= 5, "{markers}");
    assert!(err.contains("landmarks 5 used"), "{err}");
}

/// A PNG whose header declares an 8-bit grey `w`×`h` px frame, followed by the first bytes of
/// a zlib stream and its end: what a corrupted header looks like to a reader that trusts it.
fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().expect("a PNG header in memory");
    writer.write_chunk(png::chunk::IDAT, &[0x78, 0x01]).expect("a chunk in memory");
    drop(writer); // writes IEND
    out
}

/// The detector refuses frames too small for a tag, or whose bytes do not fill their size,
/// instead of handing them to the C library (a 4 px high frame was a segmentation fault), and
/// a frame beyond 8192² px is refused before it is decoded.
#[test]
fn frames_too_small_or_too_large_are_refused_not_crashed_on() {
    let mut det = Detector::new().unwrap();
    for (w, h) in [(1, 1), (4, 4), (640, 4), (480, 1), (2, 480), (15, 640)] {
        let img = GreyImage { width_px: w, height_px: h, data: vec![0; (w * h) as usize] };
        let e = det.detect(&img).unwrap_err();
        assert!(e.contains("too small for a tag"), "{w}×{h}: {e}");
    }
    let short = GreyImage { width_px: 640, height_px: 480, data: vec![0; 640 * 479] };
    assert!(det.detect(&short).unwrap_err().contains("bytes for a 640×480 px frame"));
    let ok = GreyImage { width_px: 16, height_px: 16, data: vec![0; 256] };
    assert_eq!(det.detect(&ok).unwrap(), vec![]);
    // A side of 65 536 px within the pixel limit: the C library aborted the process
    // (`Assertion 'h < 32768' failed`); refused in words, by the detector and by the reader.
    for (w, h) in [(16, 65_536), (65_536, 16), (16, 16_385)] {
        let img = GreyImage { width_px: w, height_px: h, data: vec![0; (w * h) as usize] };
        let e = det.detect(&img).unwrap_err();
        assert!(e.contains("a side longer than 16384 px"), "{w}×{h}: {e}");
    }
    let tall = GreyImage { width_px: 16, height_px: 16_384, data: vec![0; 16 * 16_384] };
    assert_eq!(det.detect(&tall).unwrap(), vec![]);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("huge.png");
    std::fs::write(&p, png_header_only(100_000, 100_000)).unwrap();
    let e = locfuse::camera::read_png(&p, None).unwrap_err();
    assert!(e.contains("a 100000×100000 px frame: more than 67108864 pixels"), "{e}");
    let e = locfuse::camera::read_png(&p, Some((100_000, 100_000))).unwrap_err();
    assert!(e.contains("more than 67108864 pixels"), "{e}");
    std::fs::write(&p, png_header_only(640, 480)).unwrap();
    let e = locfuse::camera::read_png(&p, None).unwrap_err();
    assert!(e.contains("not a readable PNG"), "{e}");
    std::fs::write(&p, png_header_only(16, 65_536)).unwrap();
    let e = locfuse::camera::read_png(&p, None).unwrap_err();
    assert!(e.contains("a 16×65536 px frame: a side longer than 16384 px"), "{e}");
}

/// When no frame listed can be read, `detect` fails and writes no `markers.csv` (an empty one
/// read as "no mark seen", with exit 0); a missing `frames.csv` is named once.
#[test]
fn detect_fails_without_a_readable_frame_and_leaves_no_markers() {
    let dir = crate::util::simulated_log("2", &["--camera", "--set", "mark_size=0.25"]);
    let d = dir.path();
    let cam = d.join("camera");
    std::fs::write(cam.join("frames.csv"), "t,file\n0.5,gone1.png\n1.0,gone2.png\n").unwrap();
    let _ = std::fs::remove_file(d.join("markers.csv"));
    let e = crate::util::fails(&["detect", d.to_str().unwrap()]);
    assert!(e.contains("frames.csv: none of the 2 frames listed could be read"), "{e}");
    assert!(e.contains("gone1.png: cannot open the image"), "{e}");
    assert!(!d.join("markers.csv").exists());
    // Frames that read but that the detector refuses (too small for a tag) are no frame to
    // detect in either (the run wrote an empty markers.csv, with exit 0), nor is a list of none.
    // (Without robot.toml, whose [camera] size would refuse the frame first.)
    std::fs::remove_file(d.join("robot.toml")).unwrap();
    let tiny = GreyImage { width_px: 1, height_px: 1, data: vec![128] };
    locfuse::camera::write_png(&cam.join("tiny.png"), &tiny).unwrap();
    std::fs::write(cam.join("frames.csv"), "t,file\n0.5,tiny.png\n").unwrap();
    let e = crate::util::fails(&["detect", d.to_str().unwrap()]);
    assert!(
        e.contains("none of the 1 frames listed could be read") && e.contains("too small for a tag"),
        "{e}"
    );
    assert!(!d.join("markers.csv").exists());
    std::fs::write(cam.join("frames.csv"), "t,file\n").unwrap();
    let e = crate::util::fails(&["detect", d.to_str().unwrap()]);
    assert!(e.contains("frames.csv: lists no frame (a header only)"), "{e}");
    assert!(!d.join("markers.csv").exists());
    std::fs::remove_file(cam.join("frames.csv")).unwrap();
    let e = crate::util::fails(&["detect", d.to_str().unwrap()]);
    assert_eq!(e.matches("No such file or directory").count(), 1, "{e}");
}

#[test]
fn a_bad_camera_section_is_an_error_naming_key_and_line() {
    let dir = crate::util::simulated_log("2", &["--camera"]);
    let d = dir.path();
    let robot = std::fs::read_to_string(d.join("robot.toml")).unwrap();
    let line_of = |key: &str| robot.lines().position(|l| l.starts_with(&format!("{key} ="))).unwrap() + 1;
    for (edit, expected) in [
        (
            robot.replacen("focal_px = ", "focal_px = -", 1),
            format!("robot.toml:{}: key `camera.focal_px`", line_of("focal_px")),
        ),
        (
            robot.replacen("ceiling_height_m = 2.0", "ceiling_height_m = 1e9", 1),
            "key `camera.ceiling_height_m`: 1000000000 is out of range".to_owned(),
        ),
        (robot.replacen("cx_px = 319.5\n", "", 1), "the pinhole model needs `cx_px` too".to_owned()),
        (
            robot.replacen("[camera]\n", "[camera]\nm_per_px = 0.003\n", 1),
            "both m_per_px (the abstract model) and focal_px".to_owned(),
        ),
        (robot.replacen("k1 = 0.0", "k1 = 1e6", 1), "key `camera.k1`".to_owned()),
    ] {
        std::fs::write(d.join("robot.toml"), edit).unwrap();
        let err = crate::util::fails(&[
            "fuse",
            d.to_str().unwrap(),
            "--no-check",
            "--out",
            d.join("e.csv").to_str().unwrap(),
        ]);
        assert!(err.contains(&expected), "{expected}\n{err}");
    }
}
