//! `locfuse simulate`: a complete log directory from the simulator.

use std::path::Path;

use locfuse_sim::config::LandmarkMode;
use locfuse_sim::{Event, SimConfig, Simulator};

use crate::log::LogError;
use crate::log::columns;
use crate::log::robot::{
    AccelSection, CameraSection, GyroSection, InitialSection, LandmarkSection, MagSection, MarkEntry,
    OdometrySection, RobotConfig, RobotSection,
};
use crate::log::write::{AtomicFile, write_text};
use locfuse_core::Euler;
use locfuse_core::camera::PinholeCamera;
use locfuse_core::params::{AccelParams, GyroParams, MagParams};
use locfuse_sim::camera::{RenderParams, Renderer};
use nalgebra::Vector3;

/// The `robot.toml` an estimator should use for a simulation: the true geometry, the noise
/// figures of the sensor models, and the initial pose as the paper's experiments imply it was
/// known: true position and heading, roll and pitch 0 (the robot is not told the slope it
/// starts on), with an RMS of the terrain's largest slope.
pub fn robot_config(sim: &Simulator) -> RobotConfig {
    let c = sim.config();
    let t0 = sim.initial_truth();
    let slope = match c.scenario {
        locfuse_sim::Scenario::Flat => 0.0,
        locfuse_sim::Scenario::Slope30 => c.plane_slope_rad,
        locfuse_sim::Scenario::Hills => c.hills_max_slope_rad,
    };
    let marks = c.landmark_mode != LandmarkMode::Fixes;
    RobotConfig {
        robot: Some(RobotSection {
            wheel_radius_m: c.wheel_radius_m,
            axle_width_m: c.axle_width_m,
            ticks_per_turn: f64::from(c.ticks_per_turn),
            counter_bits: None,
            max_wheel_speed_m_per_s: None,
            wheel_radius_left_m: None,
            wheel_radius_right_m: None,
        }),
        odometry: Some(OdometrySection {
            relative_error: c.slip_rms,
            speed_window: None,
            right_scale: None,
            slip_correlation_s: Some(c.slip_correlation_s),
        }),
        gyro: Some(GyroSection {
            params: GyroParams {
                rms_rad_per_s: c.gyro.rms_error(),
                // Uniform in ±b has the RMS b/√3; the simulated bias is constant.
                bias_rms_rad_per_s: c.gyro.bias_max / 3f64.sqrt(),
                bias_walk_rad_per_s_per_sqrt_s: 0.0,
                scale_rms: c.gyro.sensitivity_error_max / 3f64.sqrt(),
            },
            bias_rad_per_s: None,
            rest_calibration_s: None,
            range_rad_per_s: Some(c.gyro.range),
        }),
        accelerometer: Some(AccelSection {
            params: AccelParams { rms_m_per_s2: c.accel.rms_error(), ..AccelParams::default() },
            weight_by_norm: None,
            weight_by_innovation: None,
        }),
        magnetometer: Some(MagSection {
            params: MagParams {
                rms_ut: c.mag.rms_error(),
                inclination_rad: Some(c.field_inclination_rad),
                declination_rad: c.field_declination_rad,
                field_ut: Some(c.field_total_ut),
            },
            hard_iron_ut: None,
            soft_iron: None,
        }),
        landmarks: Some(LandmarkSection {
            position_rms_m: c.landmark_position_rms_m,
            heading_rms_rad: c.landmark_heading_rms_rad,
        }),
        camera: marks.then(|| {
            if c.landmark_mode == LandmarkMode::Camera {
                return pinhole_section(&c.pinhole());
            }
            let cam = sim.camera();
            CameraSection {
                m_per_px: Some(cam.m_per_px),
                mark_size_m: cam.mark_size_m,
                x_m: cam.x_m,
                y_m: cam.y_m,
                yaw_rad: cam.yaw_rad,
                ..CameraSection::default()
            }
        }),
        marks: sim
            .marks()
            .iter()
            .map(|m| MarkEntry { id: m.id, x_m: m.x_m, y_m: m.y_m, yaw_rad: m.yaw_rad })
            .collect(),
        initial: InitialSection {
            x_m: t0.position_m.x,
            y_m: t0.position_m.y,
            z_m: t0.position_m.z,
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: t0.attitude.yaw_rad,
            position_rms_m: 0.0,
            roll_pitch_rms_rad: slope,
            yaw_rms_rad: 0.0,
            align_from_sensors: false,
        },
        imu_mount: None,
        magnetometer_mount: None,
        time_offsets: None,
    }
}

/// `[camera]` of a pinhole camera.
pub fn pinhole_section(p: &PinholeCamera) -> CameraSection {
    CameraSection {
        m_per_px: None,
        mark_size_m: p.mark_size_m,
        x_m: p.position_m.x,
        y_m: p.position_m.y,
        z_m: Some(p.position_m.z),
        roll_rad: Some(p.mount.roll_rad),
        pitch_rad: Some(p.mount.pitch_rad),
        yaw_rad: p.mount.yaw_rad,
        width_px: Some(p.width_px),
        height_px: Some(p.height_px),
        focal_px: Some(p.focal_px),
        cx_px: Some(p.cx_px),
        cy_px: Some(p.cy_px),
        k1: Some(p.k1),
        k2: Some(p.k2),
        ceiling_height_m: Some(p.ceiling_height_m),
    }
}

/// The frames of [`LandmarkMode::Camera`]: rendered PNGs in `camera/`, their list, and the
/// ideal detections (`camera/ideal_markers.csv`: the exact projection of the mark nearest the
/// image centre that is wholly in view, the detections a perfect detector would make).
struct CameraOut {
    renderer: Renderer,
    cam: PinholeCamera,
    marks: Vec<locfuse_core::landmark::Mark>,
    dir: std::path::PathBuf,
    frames: AtomicFile,
    ideal: AtomicFile,
    n: u64,
}

impl CameraOut {
    fn new(cfg: &SimConfig, sim: &Simulator, seed: u64, out: &Path) -> Result<Self, LogError> {
        let dir = out.join("camera");
        crate::log::write::create_dir(&dir)?;
        // The unfinished frames of a killed run, before this run's temporary files exist.
        crate::log::write::remove_stale_partials(&dir);
        let cam = cfg.pinhole();
        let tags = sim.marks().iter().filter_map(|m| Some((*m, crate::camera::tag_image(m.id)?))).collect();
        let params = RenderParams {
            noise_rms: cfg.image_noise_rms,
            blur_px: cfg.image_blur_px,
            ..RenderParams::default()
        };
        Ok(Self {
            renderer: Renderer::new(cam, tags, params, seed),
            cam,
            marks: sim.marks().to_vec(),
            frames: AtomicFile::create(&dir.join("frames.csv"), &crate::camera::FRAME_COLUMNS.join(","))?,
            ideal: AtomicFile::create(&dir.join("ideal_markers.csv"), &columns::MARKERS.join(","))?,
            dir,
            n: 0,
        })
    }

    fn frame(&mut self, t_nanos: i64, attitude: Euler, position_m: &Vector3<f64>) -> Result<(), LogError> {
        let name = format!("{:06}.png", self.n);
        self.n += 1;
        let img = self.renderer.render(attitude, position_m);
        crate::camera::write_png(&self.dir.join(&name), &img)?;
        let mut line = String::new();
        crate::log::write::push_secs(&mut line, t_nanos);
        line.push(',');
        line.push_str(&name);
        self.frames.write_line(&line)?;
        if let Some(d) = self.cam.ideal_detection(attitude, position_m, &self.marks) {
            self.ideal.write_row(t_nanos, &[f64::from(d.id), d.u_px, d.v_px, d.psi_rad])?;
        }
        Ok(())
    }

    fn finish(self) -> Result<(), LogError> {
        self.frames.finish()?;
        self.ideal.finish()?;
        Ok(())
    }
}

/// What a simulation wrote.
#[derive(Clone, Debug, Default)]
pub struct Written {
    /// Rows per file, in the order odometry, imu, magnetometer, landmarks or markers, truth.
    pub rows: [u64; 5],
    /// Log files of an earlier log in the directory that this run did not write, removed
    /// (their names): the reader would otherwise take them in beside the new ones.
    pub removed: Vec<String>,
}

/// Run `cfg` with `seed` and write the log directory `out` (which must exist). `progress` is
/// called with the simulated time (s) now and then.
///
/// # Errors
/// A file that cannot be written; nothing is left under a final name then.
pub fn write_log(
    cfg: &SimConfig,
    seed: u64,
    out: &Path,
    mut progress: impl FnMut(f64),
) -> Result<Written, LogError> {
    let mut sim = Simulator::new(cfg, seed);
    let robot = robot_config(&sim);
    let mut camera = if cfg.landmark_mode == LandmarkMode::Camera {
        Some(CameraOut::new(cfg, &sim, seed, out)?)
    } else {
        None
    };
    let mut odo = AtomicFile::create(&out.join("odometry.csv"), &columns::ODOMETRY_M.join(","))?;
    let mut imu = AtomicFile::create(&out.join("imu.csv"), &columns::IMU.join(","))?;
    let mut mag = AtomicFile::create(&out.join("magnetometer.csv"), &columns::MAG.join(","))?;
    let mut lm = match cfg.landmark_mode {
        LandmarkMode::Marks => {
            Some(AtomicFile::create(&out.join("markers.csv"), &columns::MARKERS.join(","))?)
        }
        LandmarkMode::Fixes => {
            Some(AtomicFile::create(&out.join("landmarks.csv"), &columns::LANDMARKS.join(","))?)
        }
        // `camera/` instead.
        LandmarkMode::Camera => None,
    };
    let mut truth = AtomicFile::create(&out.join("ground_truth.csv"), &columns::TRUTH.join(","))?;
    let no_file =
        || LogError::Path { path: out.to_path_buf(), reason: "a landmark event without its file".into() };
    let mut w = Written::default();
    let mut next_progress = 0i64;
    while let Some(e) = sim.next_event() {
        match e {
            Event::Odometry { t_nanos, left_m, right_m } => {
                odo.write_row(t_nanos, &[left_m, right_m])?;
                w.rows[0] += 1;
            }
            Event::Imu { t_nanos, gyro_rad_per_s: g, accel_m_per_s2: a } => {
                imu.write_row(t_nanos, &[g.x, g.y, g.z, a.x, a.y, a.z])?;
                w.rows[1] += 1;
            }
            Event::Mag { t_nanos, field_ut: b } => {
                mag.write_row(t_nanos, &[b.x, b.y, b.z])?;
                w.rows[2] += 1;
            }
            Event::Landmark { t_nanos, fix } => {
                lm.as_mut().ok_or_else(no_file)?.write_row(t_nanos, &[fix.x_m, fix.y_m, fix.yaw_rad])?;
                w.rows[3] += 1;
            }
            Event::Marker { t_nanos, detection: d } => {
                lm.as_mut()
                    .ok_or_else(no_file)?
                    .write_row(t_nanos, &[f64::from(d.id), d.u_px, d.v_px, d.psi_rad])?;
                w.rows[3] += 1;
            }
            Event::Frame { t_nanos, position_m, attitude } => {
                if let Some(c) = camera.as_mut() {
                    c.frame(t_nanos, attitude, &position_m)?;
                    w.rows[3] += 1;
                }
            }
            Event::Truth(t) => {
                let (p, e) = (t.position_m, t.attitude);
                truth.write_row(t.t_nanos, &[p.x, p.y, p.z, e.roll_rad, e.pitch_rad, e.yaw_rad])?;
                w.rows[4] += 1;
                if t.t_nanos >= next_progress {
                    progress(t.t_nanos as f64 * 1e-9);
                    next_progress = t.t_nanos + 1_000_000_000;
                }
            }
        }
    }
    let toml = robot.to_toml().map_err(|e| LogError::Config {
        path: out.join("robot.toml"),
        line: None,
        key: String::new(),
        reason: e.to_string(),
    })?;
    let header = format!(
        "# locfuse simulate: scenario {}, duration {} s, seed {seed}.\n# The true geometry and the noise figures an estimator should assume (docs/log-format.md).\n",
        cfg.scenario.name(),
        cfg.duration_s
    );
    for f in [Some(odo), Some(imu), Some(mag), lm, Some(truth)].into_iter().flatten() {
        f.finish()?;
    }
    if let Some(c) = camera {
        c.finish()?;
    }
    write_text(&out.join("robot.toml"), &(header + &toml))?;
    w.removed = remove_stale(out, cfg.landmark_mode)?;
    Ok(w)
}

/// Remove the log files of `out` that a run with `mode` does not write: the other landmark
/// files (`landmarks.csv`, `markers.csv`, `camera/`) and compressed copies of any log file.
fn remove_stale(out: &Path, mode: LandmarkMode) -> Result<Vec<String>, LogError> {
    let written = match mode {
        LandmarkMode::Marks => "markers.csv",
        LandmarkMode::Fixes => "landmarks.csv",
        LandmarkMode::Camera => "camera",
    };
    let logs = ["odometry", "imu", "magnetometer", "landmarks", "markers", "ground_truth"];
    let stale = ["landmarks.csv", "markers.csv", "camera"]
        .into_iter()
        .filter(|n| *n != written)
        .map(str::to_owned)
        .chain(logs.iter().map(|n| format!("{n}.csv.gz")));
    let mut removed = Vec::new();
    for name in stale {
        let path = out.join(&name);
        let gone = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else if path.exists() {
            std::fs::remove_file(&path)
        } else {
            continue;
        };
        gone.map_err(|error| LogError::Io { path: path.clone(), error })?;
        removed.push(name);
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::LogDir;
    use locfuse_core::{Measurement, SensorSet};
    use locfuse_sim::{LandmarkMode, Scenario};

    fn tmp() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    #[test]
    fn a_log_written_and_read_back_gives_the_same_samples() {
        for mode in [LandmarkMode::Fixes, LandmarkMode::Marks] {
            let mut cfg = SimConfig::new(Scenario::Hills, 4.0);
            cfg.landmark_mode = mode;
            cfg.landmark_rate_hz = 5.0;
            let dir = tmp();
            write_log(&cfg, 11, dir.path(), |_| ()).unwrap();
            let mut log = LogDir::open(dir.path(), SensorSet::ALL).unwrap();
            let sim = Simulator::new(&cfg, 11);
            let cam = sim.camera();
            let marks = sim.marks().to_vec();
            assert_eq!(log.robot, robot_config(&sim));
            let mut n = 0;
            for e in sim {
                let expected = match e {
                    Event::Truth(_) | Event::Frame { .. } => continue,
                    Event::Odometry { t_nanos, left_m, right_m } => {
                        (t_nanos, Measurement::Odometry { left_m, right_m })
                    }
                    Event::Imu { t_nanos, gyro_rad_per_s, accel_m_per_s2 } => (
                        t_nanos,
                        Measurement::Imu {
                            gyro_rad_per_s: Some(gyro_rad_per_s),
                            accel_m_per_s2: Some(accel_m_per_s2),
                        },
                    ),
                    Event::Mag { t_nanos, field_ut } => (t_nanos, Measurement::Mag { field_ut }),
                    Event::Landmark { t_nanos, fix } => (t_nanos, Measurement::Landmark(fix)),
                    Event::Marker { t_nanos, detection } => (
                        t_nanos,
                        Measurement::Landmark(
                            locfuse_core::landmark::fix_from_detection(&detection, &marks, &cam).unwrap(),
                        ),
                    ),
                };
                let got = log.next_measurement().unwrap().expect("the log ended early");
                assert_eq!(got, expected, "sample {n}");
                n += 1;
            }
            assert!(log.next_measurement().unwrap().is_none());
            assert!(n > 900, "{n}");
        }
    }

    #[test]
    fn the_same_seed_gives_byte_identical_files() {
        let cfg = SimConfig::new(Scenario::Slope30, 3.0);
        let (a, b) = (tmp(), tmp());
        write_log(&cfg, 5, a.path(), |_| ()).unwrap();
        write_log(&cfg, 5, b.path(), |_| ()).unwrap();
        for f in
            ["robot.toml", "odometry.csv", "imu.csv", "magnetometer.csv", "landmarks.csv", "ground_truth.csv"]
        {
            assert_eq!(
                std::fs::read(a.path().join(f)).unwrap(),
                std::fs::read(b.path().join(f)).unwrap(),
                "{f}"
            );
        }
        let c = tmp();
        write_log(&cfg, 6, c.path(), |_| ()).unwrap();
        assert_ne!(
            std::fs::read(a.path().join("imu.csv")).unwrap(),
            std::fs::read(c.path().join("imu.csv")).unwrap()
        );
    }
}
