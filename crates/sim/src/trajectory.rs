//! Random trajectories of a differential-drive robot on a terrain, and the sensor stream.
//!
//! ## Motion model
//! Each wheel has a target speed, redrawn at exponentially distributed times
//! ([`SimConfig::speed_change_mean_s`]) from a normal distribution of RMS
//! [`SimConfig::wheel_speed_rms_m_per_s`] clipped to the largest speed. A wheel approaches its
//! target with time constant [`SimConfig::speed_time_constant_s`], its acceleration clipped to
//! [`SimConfig::max_wheel_accel_m_per_s2`]. Outside the arena, moving outwards, both targets are
//! reversed (the robot backs in).
//!
//! The state is integrated at the tick rate with the midpoint rule: forward speed
//! `v = (vL + vR)/2` along body x (tangent to the surface), body yaw rate `ω_z = (vL − vR)/b`
//! (Eq. (13) per unit time), the heading rate γ̇ that produces this ω_z on the surface, and the
//! roll and pitch that the surface imposes. The truth at a tick is exact for that state: body
//! rates from the Euler-angle rates, the specific force from the rigid-body acceleration
//! `[v̇, v·ω_z, −v·ω_y]` minus gravity, wheel distances from the integrated wheel speeds.
//! On curved terrain the wheels' rolling is taken as that of a flat contact (the terrain's
//! curvature over the axle width is neglected).

use locfuse_core::landmark::{CameraParams, Detection, LandmarkFix, Mark, detection_from_pose};
use locfuse_core::math::{cos, sin, sin_cos, sqrt};
use locfuse_core::pose::{Euler, rotation_from_euler};
use locfuse_core::{fusion::wrap_angle, mag::earth_field_ned_ut};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::{LandmarkMode, Scenario, SimConfig};
use crate::sensors::{Axis3, OrnsteinUhlenbeck};
use crate::terrain::Terrain;

/// The true state at a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthSample {
    /// Stamp (ns).
    pub t_nanos: i64,
    /// Position, world NED (m).
    pub position_m: Vector3<f64>,
    /// Attitude, Z-Y-X Euler angles (rad).
    pub attitude: Euler,
    /// Body angular rate (rad/s).
    pub rate_rad_per_s: Vector3<f64>,
    /// Specific force in body axes (m/s²).
    pub specific_force_m_per_s2: Vector3<f64>,
    /// Earth field in body axes (µT).
    pub field_ut: Vector3<f64>,
    /// True cumulative wheel distances (m).
    pub wheels_m: (f64, f64),
}

/// One simulated sample, in time order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    /// The true pose (at the IMU rate).
    Truth(TruthSample),
    /// Encoder reading: cumulative distances, quantised to encoder steps (m).
    Odometry {
        /// Stamp (ns).
        t_nanos: i64,
        /// Left (m).
        left_m: f64,
        /// Right (m).
        right_m: f64,
    },
    /// Gyro and accelerometer sampled together.
    Imu {
        /// Stamp (ns).
        t_nanos: i64,
        /// Gyro (rad/s).
        gyro_rad_per_s: Vector3<f64>,
        /// Accelerometer (m/s²).
        accel_m_per_s2: Vector3<f64>,
    },
    /// Magnetometer (µT).
    Mag {
        /// Stamp (ns).
        t_nanos: i64,
        /// Field (µT).
        field_ut: Vector3<f64>,
    },
    /// A landmark pose fix.
    Landmark {
        /// Stamp (ns).
        t_nanos: i64,
        /// The fix with its MSEs.
        fix: LandmarkFix,
    },
    /// A ceiling mark seen by the camera.
    Marker {
        /// Stamp (ns).
        t_nanos: i64,
        /// The detection.
        detection: Detection,
    },
    /// A camera frame of [`LandmarkMode::Camera`]: the true pose it is taken from, to render.
    Frame {
        /// Stamp (ns).
        t_nanos: i64,
        /// True position of the body origin (NED, m).
        position_m: Vector3<f64>,
        /// True attitude (rad).
        attitude: Euler,
    },
}

/// Every sample of a sensor at `rate_hz` lands on the tick nearest to `k/rate_hz`.
#[derive(Clone, Copy, Debug)]
struct Schedule {
    rate_hz: f64,
    next: u64,
}

impl Schedule {
    fn new(rate_hz: f64) -> Self {
        Self { rate_hz, next: 0 }
    }
    /// Whether tick `tick` (at `tick_hz`) carries a sample; advances the schedule.
    fn due(&mut self, tick: u64, tick_hz: f64) -> bool {
        if self.rate_hz <= 0.0 {
            return false;
        }
        let at = whole(self.next as f64 * tick_hz / self.rate_hz);
        if at <= tick {
            self.next += 1;
            true
        } else {
            false
        }
    }
}

/// `x` rounded to a whole number ≥ 0 (saturating; the inputs are tick counts and times).
#[expect(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    reason = "rounded, clamped to ≥ 0, saturating cast"
)]
fn whole(x: f64) -> u64 {
    x.round().max(0.0) as u64
}

/// The streams of one seed (ChaCha8 stream numbers).
mod stream {
    pub const TRAJECTORY: u64 = 1;
    pub const TERRAIN: u64 = 2;
    pub const SLIP_LEFT: u64 = 3;
    pub const SLIP_RIGHT: u64 = 4;
    pub const GYRO: u64 = 5;
    pub const ACCEL: u64 = 6;
    pub const MAG: u64 = 7;
    pub const LANDMARKS: u64 = 8;
}

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// The simulator: an iterator of [`Event`]s in time order.
#[derive(Clone, Debug)]
pub struct Simulator {
    cfg: SimConfig,
    terrain: Terrain,
    traj_rng: ChaCha8Rng,
    lm_rng: ChaCha8Rng,
    slip: [OrnsteinUhlenbeck; 2],
    gyro: Axis3,
    accel: Axis3,
    mag: Axis3,
    marks: Vec<Mark>,
    field_ned_ut: Vector3<f64>,
    tick: u64,
    last_tick: u64,
    dt: f64,
    // state
    x: f64,
    y: f64,
    yaw: f64,
    v_wheel: [f64; 2],
    a_wheel: [f64; 2],
    target: [f64; 2],
    next_change_s: [f64; 2],
    s_true: [f64; 2],
    s_meas: [f64; 2],
    sched_truth: Schedule,
    sched_odo: Schedule,
    sched_imu: Schedule,
    sched_mag: Schedule,
    sched_lm: Schedule,
    pending: [Option<Event>; 6],
    pending_len: usize,
    pending_pos: usize,
}

impl Simulator {
    /// A run of `cfg` with `seed`.
    pub fn new(cfg: &SimConfig, seed: u64) -> Self {
        let dt = 1.0 / cfg.tick_hz;
        let terrain = match cfg.scenario {
            Scenario::Flat => Terrain::Flat,
            Scenario::Slope30 => Terrain::Plane { slope_rad: cfg.plane_slope_rad, uphill_azimuth_rad: 0.0 },
            Scenario::Hills => Terrain::hills(
                &mut rng(seed, stream::TERRAIN),
                cfg.hills_max_slope_rad,
                cfg.hills_wavelength_m,
            ),
        };
        let mut traj_rng = rng(seed, stream::TRAJECTORY);
        let yaw = traj_rng.random_range(-core::f64::consts::PI..core::f64::consts::PI);
        let marks = if cfg.landmark_mode == LandmarkMode::Fixes { Vec::new() } else { mark_grid(cfg) };
        let mut s = Self {
            terrain,
            lm_rng: rng(seed, stream::LANDMARKS),
            slip: [
                OrnsteinUhlenbeck::new(
                    cfg.slip_rms,
                    cfg.slip_correlation_s,
                    dt,
                    rng(seed, stream::SLIP_LEFT),
                ),
                OrnsteinUhlenbeck::new(
                    cfg.slip_rms,
                    cfg.slip_correlation_s,
                    dt,
                    rng(seed, stream::SLIP_RIGHT),
                ),
            ],
            gyro: Axis3::new(cfg.gyro, rng(seed, stream::GYRO)),
            accel: Axis3::new(cfg.accel, rng(seed, stream::ACCEL)),
            mag: Axis3::new(cfg.mag, rng(seed, stream::MAG)),
            marks,
            field_ned_ut: {
                // The field points to magnetic north, `declination` east of the map's north.
                let f = earth_field_ned_ut(cfg.field_total_ut, cfg.field_inclination_rad);
                let (s, c) = sin_cos(cfg.field_declination_rad);
                Vector3::new(c * f.x, s * f.x, f.z)
            },
            tick: 0,
            last_tick: whole(cfg.duration_s * cfg.tick_hz),
            dt,
            x: 0.0,
            y: 0.0,
            yaw,
            v_wheel: [0.0; 2],
            a_wheel: [0.0; 2],
            target: [0.0; 2],
            next_change_s: [0.0; 2],
            s_true: [0.0; 2],
            s_meas: [0.0; 2],
            sched_truth: Schedule::new(cfg.gyro.rate_hz.max(cfg.odometry_rate_hz)),
            sched_odo: Schedule::new(cfg.odometry_rate_hz),
            sched_imu: Schedule::new(cfg.gyro.rate_hz),
            sched_mag: Schedule::new(cfg.mag.rate_hz),
            sched_lm: Schedule::new(cfg.landmark_rate_hz),
            pending: [None; 6],
            pending_len: 0,
            pending_pos: 0,
            traj_rng,
            cfg: cfg.clone(),
        };
        s.new_targets(0.0, [true, true]);
        s
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The terrain of this run.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// The mark map (empty unless [`LandmarkMode::Marks`]).
    pub fn marks(&self) -> &[Mark] {
        &self.marks
    }

    /// The true pose at the start (the first truth sample), for an estimator's initial pose.
    pub fn initial_truth(&self) -> TruthSample {
        self.truth(0)
    }

    /// The per-run errors drawn for the gyro, accelerometer and magnetometer: (bias,
    /// sensitivity error) per axis.
    pub fn sensor_errors(&self) -> [(Vector3<f64>, Vector3<f64>); 3] {
        [
            (self.gyro.bias, self.gyro.sensitivity_error),
            (self.accel.bias, self.accel.sensitivity_error),
            (self.mag.bias, self.mag.sensitivity_error),
        ]
    }

    /// The camera of [`LandmarkMode::Marks`].
    pub fn camera(&self) -> CameraParams {
        CameraParams {
            m_per_px: self.cfg.camera_m_per_px,
            mark_size_m: self.cfg.mark_size_m,
            x_m: self.cfg.camera_x_m,
            y_m: self.cfg.camera_y_m,
            yaw_rad: self.cfg.camera_yaw_rad,
        }
    }

    /// The next event, `None` after the last tick.
    pub fn next_event(&mut self) -> Option<Event> {
        loop {
            if self.pending_pos < self.pending_len {
                let e = self.pending[self.pending_pos].take();
                self.pending_pos += 1;
                return e;
            }
            if self.tick > self.last_tick {
                return None;
            }
            self.sample_tick();
            self.advance();
        }
    }

    fn t_nanos(&self, tick: u64) -> i64 {
        i64::try_from(whole(tick as f64 * 1e9 / self.cfg.tick_hz)).unwrap_or(i64::MAX)
    }

    fn new_targets(&mut self, now_s: f64, which: [bool; 2]) {
        for (i, w) in which.iter().enumerate() {
            if *w {
                let n: f64 = self.traj_rng.sample(StandardNormal);
                let vmax = self.cfg.max_wheel_speed_m_per_s;
                self.target[i] = (n * self.cfg.wheel_speed_rms_m_per_s).clamp(-vmax, vmax);
                let u: f64 = self.traj_rng.random_range(f64::MIN_POSITIVE..1.0);
                self.next_change_s[i] = now_s - self.cfg.speed_change_mean_s * libm::log(u);
            }
        }
    }

    /// Attitude on the surface at (x, y) with heading `yaw`.
    fn attitude(&self, x: f64, y: f64, yaw: f64) -> Euler {
        let (r, p) = self.terrain.roll_pitch(x, y, yaw);
        Euler::new(r, p, yaw)
    }

    /// Rates of (x, y, γ, α, β) for wheel speeds (vL, vR): returns (ẋ, ẏ, γ̇, α̇, β̇).
    fn rates(&self, x: f64, y: f64, yaw: f64, vl: f64, vr: f64) -> [f64; 5] {
        let b = self.cfg.axle_width_m;
        let v = 0.5 * (vl + vr);
        let wz = (vl - vr) / b;
        let a = self.terrain.attitude(x, y, yaw);
        let (sa, ca) = sin_cos(a.roll_rad);
        let (_, cb) = sin_cos(a.pitch_rad);
        let (sg, cg) = sin_cos(yaw);
        let (xd, yd) = (v * cb * cg, v * cb * sg);
        // ω_z = −sα·β̇ + cα·cβ·γ̇ with β̇ = β_xy + β_γ·γ̇: solve for γ̇.
        let b_xy = a.d_pitch[0] * xd + a.d_pitch[1] * yd;
        let yaw_rate = (wz + sa * b_xy) / (ca * cb - sa * a.d_pitch[2]);
        let roll_rate = a.d_roll[0] * xd + a.d_roll[1] * yd + a.d_roll[2] * yaw_rate;
        let pitch_rate = b_xy + a.d_pitch[2] * yaw_rate;
        [xd, yd, yaw_rate, roll_rate, pitch_rate]
    }

    fn truth(&self, tick: u64) -> TruthSample {
        let e = self.attitude(self.x, self.y, self.yaw);
        let (z, _, _) = self.terrain.surface(self.x, self.y);
        let [vl, vr] = self.v_wheel;
        let [_, _, gd, ad, bd] = self.rates(self.x, self.y, self.yaw, vl, vr);
        let (sa, ca) = sin_cos(e.roll_rad);
        let (sb, cb) = sin_cos(e.pitch_rad);
        // Body rates from Euler rates (the inverse of E in Eq. (72)).
        let w = Vector3::new(ad - sb * gd, ca * bd + sa * cb * gd, -sa * bd + ca * cb * gd);
        let v = 0.5 * (vl + vr);
        let vdot = 0.5 * (self.a_wheel[0] + self.a_wheel[1]);
        let r = rotation_from_euler(e);
        let accel_body = Vector3::new(vdot, v * w.z, -v * w.y);
        let g = Vector3::new(0.0, 0.0, self.cfg.gravity_m_per_s2);
        TruthSample {
            t_nanos: self.t_nanos(tick),
            position_m: Vector3::new(self.x, self.y, z),
            attitude: e,
            rate_rad_per_s: w,
            specific_force_m_per_s2: accel_body - r.transpose() * g,
            field_ut: r.transpose() * self.field_ned_ut,
            wheels_m: (self.s_true[0], self.s_true[1]),
        }
    }

    fn push(&mut self, e: Event) {
        self.pending[self.pending_len] = Some(e);
        self.pending_len += 1;
    }

    fn sample_tick(&mut self) {
        self.pending_len = 0;
        self.pending_pos = 0;
        let tick = self.tick;
        let hz = self.cfg.tick_hz;
        let due_truth = self.sched_truth.due(tick, hz);
        let due_odo = self.sched_odo.due(tick, hz);
        let due_imu = self.sched_imu.due(tick, hz);
        let due_mag = self.sched_mag.due(tick, hz);
        let due_lm = self.sched_lm.due(tick, hz);
        if !(due_truth || due_odo || due_imu || due_mag || due_lm) {
            return;
        }
        let tr = self.truth(tick);
        let t_nanos = tr.t_nanos;
        if due_truth {
            self.push(Event::Truth(tr));
        }
        if due_odo {
            let step = self.cfg.encoder_step_m();
            // Cumulative encoder counts, Eq. (69); floor keeps a count until the next step edge.
            let q = |s: f64| (s / step).floor() * step;
            self.push(Event::Odometry { t_nanos, left_m: q(self.s_meas[0]), right_m: q(self.s_meas[1]) });
        }
        if due_imu {
            let gyro = self.gyro.read(&tr.rate_rad_per_s);
            let accel = self.accel.read(&tr.specific_force_m_per_s2);
            self.push(Event::Imu { t_nanos, gyro_rad_per_s: gyro, accel_m_per_s2: accel });
        }
        if due_mag {
            let field = self.mag.read(&tr.field_ut);
            self.push(Event::Mag { t_nanos, field_ut: field });
        }
        if due_lm && let Some(e) = self.landmark(&tr) {
            self.push(e);
        }
    }

    fn landmark(&mut self, tr: &TruthSample) -> Option<Event> {
        let n = |rng: &mut ChaCha8Rng| -> f64 { rng.sample(StandardNormal) };
        let t_nanos = tr.t_nanos;
        match self.cfg.landmark_mode {
            LandmarkMode::Fixes => {
                let (sp, sh) = (self.cfg.landmark_position_rms_m, self.cfg.landmark_heading_rms_rad);
                let fix = LandmarkFix {
                    x_m: tr.position_m.x + sp * n(&mut self.lm_rng),
                    y_m: tr.position_m.y + sp * n(&mut self.lm_rng),
                    yaw_rad: wrap_angle(tr.attitude.yaw_rad + sh * n(&mut self.lm_rng)),
                    mse_x_m2: sp * sp,
                    mse_y_m2: sp * sp,
                    mse_yaw_rad2: sh * sh,
                };
                Some(Event::Landmark { t_nanos, fix })
            }
            LandmarkMode::Marks => {
                let cam = self.camera();
                let half = 0.5 * self.cfg.mark_spacing_m();
                let (x, y, yaw) = (tr.position_m.x, tr.position_m.y, tr.attitude.yaw_rad);
                // The mark nearest to the camera, if it is inside the image's footprint.
                let (s, c) = sin_cos(yaw);
                let (cx, cy) = (x + c * cam.x_m - s * cam.y_m, y + s * cam.x_m + c * cam.y_m);
                let mark = self
                    .marks
                    .iter()
                    .min_by(|a, b| {
                        let da = (a.x_m - cx).powi(2) + (a.y_m - cy).powi(2);
                        let db = (b.x_m - cx).powi(2) + (b.y_m - cy).powi(2);
                        da.total_cmp(&db)
                    })
                    .copied()?;
                let mut d = detection_from_pose(x, y, yaw, &mark, &cam);
                let half_px = half / cam.m_per_px;
                if d.u_px.abs() > half_px || d.v_px.abs() > half_px {
                    return None;
                }
                let rms = self.cfg.pixel_rms_px;
                d.u_px += rms * n(&mut self.lm_rng);
                d.v_px += rms * n(&mut self.lm_rng);
                // Eq. (31): the orientation from the corners, a_mark/C_cam pixels apart.
                d.psi_rad = wrap_angle(
                    d.psi_rad + rms * sqrt(2.0) * cam.m_per_px / cam.mark_size_m * n(&mut self.lm_rng),
                );
                Some(Event::Marker { t_nanos, detection: d })
            }
            LandmarkMode::Camera => {
                Some(Event::Frame { t_nanos, position_m: tr.position_m, attitude: tr.attitude })
            }
        }
    }

    /// One tick of the motion: wheel speeds, midpoint integration, odometry with slip.
    fn advance(&mut self) {
        let dt = self.dt;
        let now = self.tick as f64 * dt;
        let due = [now >= self.next_change_s[0], now >= self.next_change_s[1]];
        if due[0] || due[1] {
            self.new_targets(now, due);
        }
        // Arena: moving outwards outside it, back in.
        let r2 = self.x * self.x + self.y * self.y;
        let v = 0.5 * (self.v_wheel[0] + self.v_wheel[1]);
        let outward = self.x * cos(self.yaw) + self.y * sin(self.yaw);
        if r2 > self.cfg.arena_radius_m.powi(2) && v * outward > 0.0 && self.target[0] + self.target[1] != 0.0
        {
            let mean = 0.5 * (self.target[0] + self.target[1]);
            if mean * outward > 0.0 {
                self.target = [-self.target[0], -self.target[1]];
            }
        }
        let amax = self.cfg.max_wheel_accel_m_per_s2;
        for i in 0..2 {
            self.a_wheel[i] =
                ((self.target[i] - self.v_wheel[i]) / self.cfg.speed_time_constant_s).clamp(-amax, amax);
        }
        let [vl0, vr0] = self.v_wheel;
        let (vlm, vrm) = (vl0 + 0.5 * dt * self.a_wheel[0], vr0 + 0.5 * dt * self.a_wheel[1]);
        // Midpoint rule for (x, y, γ).
        let k1 = self.rates(self.x, self.y, self.yaw, vl0, vr0);
        let (xm, ym, gm) =
            (self.x + 0.5 * dt * k1[0], self.y + 0.5 * dt * k1[1], self.yaw + 0.5 * dt * k1[2]);
        let k2 = self.rates(xm, ym, gm, vlm, vrm);
        self.x += dt * k2[0];
        self.y += dt * k2[1];
        self.yaw = wrap_angle(self.yaw + dt * k2[2]);
        let vmax = self.cfg.max_wheel_speed_m_per_s;
        for i in 0..2 {
            let ds = dt * [vlm, vrm][i];
            self.s_true[i] += ds;
            let slip = self.slip[i].step();
            self.s_meas[i] += ds * (1.0 + slip);
            self.v_wheel[i] = (self.v_wheel[i] + dt * self.a_wheel[i]).clamp(-vmax, vmax);
        }
        self.tick += 1;
    }
}

impl Iterator for Simulator {
    type Item = Event;
    fn next(&mut self) -> Option<Event> {
        self.next_event()
    }
}

/// Ceiling marks on a square grid spaced by L_cam (Eq. (25)) covering the arena, ids `1..`.
fn mark_grid(cfg: &SimConfig) -> Vec<Mark> {
    let l = cfg.mark_spacing_m();
    let n = i32::try_from(whole((cfg.arena_radius_m * 1.5 / l).ceil())).unwrap_or(1000);
    let mut marks = Vec::new();
    let mut id = 1;
    for i in -n..=n {
        for j in -n..=n {
            marks.push(Mark { id, x_m: f64::from(i) * l, y_m: f64::from(j) * l, yaw_rad: 0.0 });
            id += 1;
        }
    }
    marks
}

#[cfg(test)]
mod tests {
    use super::*;
    use locfuse_core::fusion::angle_diff;
    use locfuse_core::odometry::{OdometryParams, increment, t_odo};
    use locfuse_core::pose::{euler_of, position_of, spatial_from_euler, spatial_from_rotation};

    fn truths(cfg: &SimConfig, seed: u64) -> Vec<TruthSample> {
        Simulator::new(cfg, seed)
            .filter_map(|e| match e {
                Event::Truth(t) => Some(t),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn rates_and_counts_match_the_presets() {
        let cfg = SimConfig::new(Scenario::Flat, 10.0);
        let (mut imu, mut odo, mut mag, mut lm, mut truth) = (vec![], 0, vec![], 0, 0);
        let mut last = i64::MIN;
        for e in Simulator::new(&cfg, 3) {
            let t = match e {
                Event::Imu { t_nanos, .. } => {
                    imu.push(t_nanos);
                    t_nanos
                }
                Event::Odometry { t_nanos, .. } => {
                    odo += 1;
                    t_nanos
                }
                Event::Mag { t_nanos, .. } => {
                    mag.push(t_nanos);
                    t_nanos
                }
                Event::Landmark { t_nanos, .. }
                | Event::Marker { t_nanos, .. }
                | Event::Frame { t_nanos, .. } => {
                    lm += 1;
                    t_nanos
                }
                Event::Truth(t) => {
                    truth += 1;
                    t.t_nanos
                }
            };
            assert!(t >= last, "events out of time order");
            last = t;
        }
        assert_eq!((imu.len(), odo, truth, mag.len(), lm), (2001, 201, 2001, 151, 11));
        assert!(imu.windows(2).all(|w| w[1] - w[0] == 5_000_000));
        // 15 Hz on a 600 Hz clock: exactly every 40 ticks.
        assert!(mag.windows(2).all(|w| (w[1] - w[0] - 66_666_667).abs() <= 1));
    }

    #[test]
    fn wheel_speeds_and_accelerations_stay_bounded_and_robot_stays_near_the_arena() {
        let cfg = SimConfig::new(Scenario::Flat, 300.0);
        let tr = truths(&cfg, 5);
        let b = cfg.axle_width_m;
        for w in tr.windows(2) {
            let dt = (w[1].t_nanos - w[0].t_nanos) as f64 * 1e-9;
            for side in 0..2 {
                let s = |t: &TruthSample| if side == 0 { t.wheels_m.0 } else { t.wheels_m.1 };
                assert!(((s(&w[1]) - s(&w[0])) / dt).abs() <= cfg.max_wheel_speed_m_per_s + 1e-9);
            }
            let r = w[1].position_m.xy().norm();
            assert!(r < cfg.arena_radius_m + 0.3, "left the arena: {r}");
        }
        // On flat ground the body yaw rate is the wheel difference over b.
        let t = &tr[1000];
        let wz = t.rate_rad_per_s.z;
        let k = &tr[999];
        let dsl = (t.wheels_m.0 - k.wheels_m.0) / 0.005;
        let dsr = (t.wheels_m.1 - k.wheels_m.1) / 0.005;
        assert!((wz - (dsl - dsr) / b).abs() < 0.05, "{wz} vs {}", (dsl - dsr) / b);
    }

    /// Integrating the true wheel distances by Eqs. (13)–(18) reproduces the true path.
    #[test]
    fn true_wheel_distances_reproduce_the_flat_path() {
        let cfg = SimConfig::new(Scenario::Flat, 100.0);
        let tr = truths(&cfg, 7);
        let p = OdometryParams { axle_width_m: cfg.axle_width_m, ..OdometryParams::default() };
        let mut t = spatial_from_euler(tr[0].attitude, tr[0].position_m);
        let mut worst: f64 = 0.0;
        for w in tr.windows(2) {
            let inc = increment(w[1].wheels_m.0 - w[0].wheels_m.0, w[1].wheels_m.1 - w[0].wheels_m.1, &p);
            t *= t_odo(&inc);
            worst = worst.max((position_of(&t) - w[1].position_m).norm());
            worst = worst.max(angle_diff(euler_of(&t).yaw_rad, w[1].attitude.yaw_rad).abs());
        }
        assert!(worst < 1e-4, "{worst}");
    }

    /// Integrating the true body rates (exact rotation steps, trapezoidal rates) reproduces the
    /// true attitude, on hills where all three rates are non-zero.
    #[test]
    fn true_body_rates_reproduce_the_attitude_on_hills() {
        let cfg = SimConfig::new(Scenario::Hills, 60.0);
        let tr = truths(&cfg, 9);
        let mut r = locfuse_core::pose::rotation_from_euler(tr[0].attitude);
        let mut worst: f64 = 0.0;
        let mut max_roll: f64 = 0.0;
        for w in tr.windows(2) {
            let dt = (w[1].t_nanos - w[0].t_nanos) as f64 * 1e-9;
            let phi = 0.5 * (w[0].rate_rad_per_s + w[1].rate_rad_per_s) * dt;
            let step = nalgebra::Rotation3::new(phi);
            r *= step.matrix();
            let e = euler_of(&spatial_from_rotation(&r, Vector3::zeros()));
            for (a, b) in [
                (e.roll_rad, w[1].attitude.roll_rad),
                (e.pitch_rad, w[1].attitude.pitch_rad),
                (e.yaw_rad, w[1].attitude.yaw_rad),
            ] {
                worst = worst.max(angle_diff(a, b).abs());
            }
            max_roll = max_roll.max(w[1].attitude.roll_rad.abs());
        }
        assert!(max_roll > 0.02, "hills should tilt the robot");
        assert!(worst < 2e-3, "{worst}");
    }

    /// On the 30° plane, driven in all headings, the RMS of roll and of pitch is 0.52/√2 rad.
    #[test]
    fn tilt_on_the_30_degree_plane() {
        let cfg = SimConfig::new(Scenario::Slope30, 1000.0);
        let (mut sr, mut sp, mut n) = (0.0, 0.0, 0.0);
        for seed in 0..4 {
            for t in truths(&cfg, seed) {
                sr += t.attitude.roll_rad.powi(2);
                sp += t.attitude.pitch_rad.powi(2);
                n += 1.0;
            }
        }
        let (rr, rp) = ((sr / n).sqrt(), (sp / n).sqrt());
        let expect = core::f64::consts::FRAC_PI_6 / 2f64.sqrt();
        assert!((rr - expect).abs() < 0.05 && (rp - expect).abs() < 0.05, "{rr} {rp} vs {expect}");
    }

    #[test]
    fn same_seed_same_events_other_seed_other_events() {
        let cfg = SimConfig::new(Scenario::Hills, 5.0);
        let a: Vec<Event> = Simulator::new(&cfg, 42).collect();
        let b: Vec<Event> = Simulator::new(&cfg, 42).collect();
        let c: Vec<Event> = Simulator::new(&cfg, 43).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn static_accelerometer_truth_is_gravity_up() {
        // At the first tick the robot is at rest: specific force = −g in body axes.
        let cfg = SimConfig::new(Scenario::Slope30, 1.0);
        let s = Simulator::new(&cfg, 1);
        let t = s.initial_truth();
        let (r, p) = locfuse_core::accel::tilt_from_gravity(&-t.specific_force_m_per_s2);
        assert!((r - t.attitude.roll_rad).abs() < 1e-12 && (p - t.attitude.pitch_rad).abs() < 1e-12);
        assert!((t.specific_force_m_per_s2.norm() - 9.81).abs() < 1e-12);
    }

    #[test]
    fn marks_are_seen_when_under_the_camera() {
        let mut cfg = SimConfig::new(Scenario::Flat, 30.0);
        cfg.landmark_mode = LandmarkMode::Marks;
        cfg.landmark_rate_hz = 10.0;
        let sim = Simulator::new(&cfg, 2);
        let cam = sim.camera();
        let marks = sim.marks().to_vec();
        let mut last_truth = None;
        let mut seen = 0;
        for e in sim {
            match e {
                Event::Truth(t) => last_truth = Some(t),
                Event::Marker { t_nanos, detection } => {
                    let t = last_truth.unwrap();
                    assert_eq!(t.t_nanos, t_nanos);
                    let fix = locfuse_core::landmark::fix_from_detection(&detection, &marks, &cam).unwrap();
                    // One pixel of noise (3.6 mm) and the heading noise on a lever of < 1.6 m.
                    assert!(
                        (fix.x_m - t.position_m.x).abs() < 0.05 && (fix.y_m - t.position_m.y).abs() < 0.05
                    );
                    seen += 1;
                }
                _ => {}
            }
        }
        assert!(seen > 250, "{seen} of 301 opportunities");
    }
}
