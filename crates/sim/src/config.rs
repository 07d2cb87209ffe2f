//! Every parameter of a simulation, with the paper's values where it gives them and documented
//! defaults where it does not ([`SimConfig::parameters`] lists them with their source).

/// The scenarios of the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scenario {
    /// Level ground (Table 4).
    Flat,
    /// A plane tilted by 30° (Table 5).
    Slope30,
    /// Rolling hills with a maximum slope of 15°.
    Hills,
}

impl Scenario {
    /// The lower-case name used on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Flat => "flat",
            Self::Slope30 => "slope30",
            Self::Hills => "hills",
        }
    }
}

/// A three-axis inertial or magnetic sensor as on its datasheet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorSpec {
    /// Full scale, ± (unit of the sensor).
    pub range: f64,
    /// Bits of the signed output; the resolution is `2·range/2^bits`.
    pub bits: u32,
    /// Residual bias after calibration: each axis draws a constant uniformly in ±this per run.
    pub bias_max: f64,
    /// Residual sensitivity (scale) error after calibration, relative: each axis draws
    /// uniformly in ±this per run.
    pub sensitivity_error_max: f64,
    /// RMS of the white noise.
    pub noise_rms: f64,
    /// Sample rate (Hz).
    pub rate_hz: f64,
}

impl SensorSpec {
    /// The quantisation step (unit of the sensor).
    pub fn resolution(&self) -> f64 {
        2.0 * self.range / f64::from(1u32 << self.bits.min(31))
    }

    /// Table 1: ITG3205 gyroscope, in rad/s. The residual sensitivity error is not in the table;
    /// its nonlinearity (0.2 %) stands in for it.
    pub fn itg3205() -> Self {
        Self {
            range: 2000f64.to_radians(),
            bits: 16,
            bias_max: 0.1f64.to_radians(),
            sensitivity_error_max: 0.002,
            noise_rms: 0.7f64.to_radians(),
            rate_hz: 200.0,
        }
    }

    /// Table 2: ADXL345 accelerometer, in m/s². Residual sensitivity error: its nonlinearity, 0.5 %.
    pub fn adxl345() -> Self {
        Self {
            range: 40.0,
            bits: 11,
            bias_max: 0.01,
            sensitivity_error_max: 0.005,
            noise_rms: 0.11,
            rate_hz: 200.0,
        }
    }

    /// Table 3: HMC5883L magnetometer, in µT. Residual sensitivity error: its nonlinearity, 0.1 %;
    /// residual bias (hard iron): not stated, 0.
    pub fn hmc5883l() -> Self {
        Self {
            range: 120.0,
            bits: 12,
            bias_max: 0.0,
            sensitivity_error_max: 0.001,
            noise_rms: 2.0,
            rate_hz: 15.0,
        }
    }

    /// The RMS error of one axis an estimator should assume: white noise and the residual bias
    /// (uniform in ±b has RMS b/√3) in quadrature.
    pub fn rms_error(&self) -> f64 {
        (self.noise_rms * self.noise_rms + self.bias_max * self.bias_max / 3.0).sqrt()
    }
}

/// How landmarks are observed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LandmarkMode {
    /// Pose fixes (x, y, heading) with Gaussian noise, as in the paper's inverted experiment.
    Fixes,
    /// Ceiling marks on a square grid, seen by an upward camera as pixel detections.
    Marks,
    /// The same marks seen by a pinhole camera ([`SimConfig::pinhole`]): the simulator gives the
    /// true pose of each frame ([`crate::Event::Frame`]) and [`crate::camera`] renders it.
    Camera,
}

/// Everything a simulation uses.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Terrain kind.
    pub scenario: Scenario,
    /// Slope of [`Scenario::Slope30`] (rad). Default 30°.
    pub plane_slope_rad: f64,
    /// Maximum slope of [`Scenario::Hills`] (rad). Default 15°.
    pub hills_max_slope_rad: f64,
    /// Shortest wavelength of [`Scenario::Hills`] (m). Default 1.5.
    pub hills_wavelength_m: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// Rate of the internal integration and of the truth clock (Hz); every sensor samples at a
    /// tick of it (the nearest tick when its rate does not divide this one). Default 600
    /// (a multiple of 200 and 15).
    pub tick_hz: f64,

    /// Wheel radius (m). Default 0.0205 (e-puck).
    pub wheel_radius_m: f64,
    /// Odometric axle width b (m). Default 0.053 (e-puck).
    pub axle_width_m: f64,
    /// Encoder steps per wheel turn, N_odo of Eq. (69). Default 1000 (e-puck stepper).
    pub ticks_per_turn: u32,
    /// Largest wheel speed (m/s). Default 0.13 (e-puck).
    pub max_wheel_speed_m_per_s: f64,
    /// Largest wheel acceleration (m/s²). Default 0.5 (not stated in the paper).
    pub max_wheel_accel_m_per_s2: f64,
    /// RMS of the target wheel speed, drawn per wheel from a normal distribution clipped to
    /// the largest speed (m/s). Default 0.06 (not stated; calibrated, see `docs/reproduction.md`).
    pub wheel_speed_rms_m_per_s: f64,
    /// Mean time between new target wheel speeds (exponential) (s). Default 1.0 (not stated).
    pub speed_change_mean_s: f64,
    /// Time constant with which a wheel approaches its target speed (s). Default 0.3.
    pub speed_time_constant_s: f64,
    /// Radius of the arena, centred on the start (m): a robot outside it that moves outwards
    /// reverses both wheels' targets. Default 1.0 (not stated).
    pub arena_radius_m: f64,

    /// RMS of the multiplicative slip of each wheel (-). Default 0.027 (the paper's 2.7 %).
    pub slip_rms: f64,
    /// Correlation time of the slip, an Ornstein–Uhlenbeck process per wheel (s). Default 0.04
    /// (the paper says "low-frequency" and gives no figure; calibrated so that the odometer-only
    /// row of Table 4 comes out near the paper's, see `docs/reproduction.md`).
    pub slip_correlation_s: f64,
    /// Odometry sample rate (Hz). Default 20 (not stated; at 200 Hz an e-puck wheel advances
    /// only about two encoder steps per sample, see `docs/reproduction.md`).
    pub odometry_rate_hz: f64,

    /// Gyroscope (Table 1).
    pub gyro: SensorSpec,
    /// Accelerometer (Table 2).
    pub accel: SensorSpec,
    /// Magnetometer (Table 3).
    pub mag: SensorSpec,
    /// Total intensity of the Earth field (µT). Default 49 (central Europe).
    pub field_total_ut: f64,
    /// Magnetic inclination (dip) (rad). Default 65°.
    pub field_inclination_rad: f64,
    /// Declination: angle of magnetic north east of the map's north (rad). Default 0.
    pub field_declination_rad: f64,
    /// Gravity (m/s²). Default 9.81.
    pub gravity_m_per_s2: f64,

    /// How landmarks are observed. Default fixes.
    pub landmark_mode: LandmarkMode,
    /// Landmark observation rate (Hz). Default 1 (not stated).
    pub landmark_rate_hz: f64,
    /// RMS position noise of a fix (m). Default 0.005 (the paper's experiment).
    pub landmark_position_rms_m: f64,
    /// RMS heading noise of a fix (rad). Default 0.10 (the paper's experiment).
    pub landmark_heading_rms_rad: f64,
    /// Camera-to-ceiling height h_cam of Eq. (25) (m). Default 2.0.
    pub camera_height_m: f64,
    /// Camera field of view θ of Eq. (25) (rad). Default 60°.
    pub camera_fov_rad: f64,
    /// C_cam of Eq. (29) (m/px). Default 0.0036 (a 640-px-wide image over the 2.31 m footprint).
    pub camera_m_per_px: f64,
    /// Side of the square mark (m). Default 0.15.
    pub mark_size_m: f64,
    /// RMS pixel noise of a detection (px). Default 1 (Eq. (30)).
    pub pixel_rms_px: f64,
    /// Camera position in the body, forward (m). Default 0.
    pub camera_x_m: f64,
    /// Camera position in the body, right (m). Default 0.
    pub camera_y_m: f64,
    /// Camera mounting yaw (rad). Default 0.
    pub camera_yaw_rad: f64,
    /// Image width of [`LandmarkMode::Camera`] (px). Default 640.
    pub camera_width_px: u32,
    /// Image height (px). Default 480; the field of view `camera_fov_rad` spans it.
    pub camera_height_px: u32,
    /// Radial distortion `k1`. Default 0.
    pub camera_k1: f64,
    /// Radial distortion `k2`. Default 0.
    pub camera_k2: f64,
    /// RMS of the Gaussian noise added to each pixel (grey levels of 255). Default 2.
    pub image_noise_rms: f64,
    /// Standard deviation of the Gaussian blur of the image (px); 0: none. Default 0.
    pub image_blur_px: f64,
}

/// One named simulation parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameter {
    /// Name, `snake_case`.
    pub name: String,
    /// Value in `unit`.
    pub value: f64,
    /// Unit.
    pub unit: &'static str,
    /// `paper` (Tables 1–3, Section 3), `datasheet`, or `chosen` (unstated in the paper).
    pub source: &'static str,
}

impl SimConfig {
    /// The defaults for a scenario and duration.
    pub fn new(scenario: Scenario, duration_s: f64) -> Self {
        Self {
            scenario,
            plane_slope_rad: 30f64.to_radians(),
            hills_max_slope_rad: 15f64.to_radians(),
            hills_wavelength_m: 1.5,
            duration_s,
            tick_hz: 600.0,
            wheel_radius_m: 0.0205,
            axle_width_m: 0.053,
            ticks_per_turn: 1000,
            max_wheel_speed_m_per_s: 0.13,
            max_wheel_accel_m_per_s2: 0.5,
            wheel_speed_rms_m_per_s: 0.06,
            speed_change_mean_s: 1.0,
            speed_time_constant_s: 0.3,
            arena_radius_m: 1.0,
            slip_rms: 0.027,
            slip_correlation_s: 0.04,
            odometry_rate_hz: 20.0,
            gyro: SensorSpec::itg3205(),
            accel: SensorSpec::adxl345(),
            mag: SensorSpec::hmc5883l(),
            field_total_ut: 49.0,
            field_inclination_rad: 65f64.to_radians(),
            field_declination_rad: 0.0,
            gravity_m_per_s2: 9.81,
            landmark_mode: LandmarkMode::Fixes,
            landmark_rate_hz: 1.0,
            landmark_position_rms_m: 0.005,
            landmark_heading_rms_rad: 0.10,
            camera_height_m: 2.0,
            camera_fov_rad: 60f64.to_radians(),
            camera_m_per_px: 0.0036,
            mark_size_m: 0.15,
            pixel_rms_px: 1.0,
            camera_x_m: 0.0,
            camera_y_m: 0.0,
            camera_yaw_rad: 0.0,
            camera_width_px: 640,
            camera_height_px: 480,
            camera_k1: 0.0,
            camera_k2: 0.0,
            image_noise_rms: 2.0,
            image_blur_px: 0.0,
        }
    }

    /// The encoder step (m), Eq. (69).
    pub fn encoder_step_m(&self) -> f64 {
        2.0 * core::f64::consts::PI * self.wheel_radius_m / f64::from(self.ticks_per_turn)
    }

    /// Spacing of the ceiling marks: the footprint L_cam of Eq. (25) (m).
    pub fn mark_spacing_m(&self) -> f64 {
        locfuse_core::landmark::footprint_m(self.camera_height_m, self.camera_fov_rad)
    }

    /// The pinhole camera of [`LandmarkMode::Camera`]: looking up (roll π), image x forward
    /// turned by `camera_yaw_rad`, the field of view `camera_fov_rad` over the image height, the
    /// principal point at the image centre, the ceiling `camera_height_m` above the camera
    /// (mounted at the body origin's height).
    pub fn pinhole(&self) -> locfuse_core::camera::PinholeCamera {
        let (w, h) = (f64::from(self.camera_width_px), f64::from(self.camera_height_px));
        locfuse_core::camera::PinholeCamera {
            width_px: self.camera_width_px,
            height_px: self.camera_height_px,
            focal_px: 0.5 * h / libm::tan(0.5 * self.camera_fov_rad),
            cx_px: 0.5 * (w - 1.0),
            cy_px: 0.5 * (h - 1.0),
            k1: self.camera_k1,
            k2: self.camera_k2,
            position_m: nalgebra::Vector3::new(self.camera_x_m, self.camera_y_m, 0.0),
            mount: locfuse_core::Euler::new(core::f64::consts::PI, 0.0, self.camera_yaw_rad),
            ceiling_height_m: self.camera_height_m,
            mark_size_m: self.mark_size_m,
        }
    }

    /// Every parameter as `(name, value, unit, source)`, source being `paper` (Tables 1–3 and
    /// Section 3), `datasheet`, or `chosen` (unstated in the paper; our default or the caller's).
    pub fn parameters(&self) -> Vec<Parameter> {
        let p = |name: &str, value: f64, unit: &'static str, source: &'static str| Parameter {
            name: name.to_owned(),
            value,
            unit,
            source,
        };
        let mut v = vec![
            p("duration", self.duration_s, "s", "paper"),
            p("tick_rate", self.tick_hz, "Hz", "chosen"),
            p("wheel_radius", self.wheel_radius_m, "m", "paper"),
            p("axle_width", self.axle_width_m, "m", "paper"),
            p("ticks_per_turn", f64::from(self.ticks_per_turn), "-", "paper"),
            p("max_wheel_speed", self.max_wheel_speed_m_per_s, "m/s", "datasheet"),
            p("max_wheel_accel", self.max_wheel_accel_m_per_s2, "m/s^2", "chosen"),
            p("wheel_speed_rms", self.wheel_speed_rms_m_per_s, "m/s", "chosen"),
            p("speed_change_mean", self.speed_change_mean_s, "s", "chosen"),
            p("speed_time_constant", self.speed_time_constant_s, "s", "chosen"),
            p("arena_radius", self.arena_radius_m, "m", "chosen"),
            p("slip_rms", self.slip_rms, "-", "paper"),
            p("slip_correlation", self.slip_correlation_s, "s", "chosen"),
            p("odometry_rate", self.odometry_rate_hz, "Hz", "chosen"),
        ];
        for (name, s, unit) in
            [("gyro", &self.gyro, "rad/s"), ("accel", &self.accel, "m/s^2"), ("mag", &self.mag, "uT")]
        {
            let src = "paper";
            let n = |field: &str| format!("{name}_{field}");
            v.extend([
                p(&n("range"), s.range, unit, src),
                p(&n("bits"), f64::from(s.bits), "-", src),
                p(&n("resolution"), s.resolution(), unit, src),
                p(&n("bias_max"), s.bias_max, unit, if s.bias_max == 0.0 { "chosen" } else { src }),
                p(&n("sensitivity_error_max"), s.sensitivity_error_max, "-", "chosen"),
                p(&n("noise_rms"), s.noise_rms, unit, src),
                p(&n("rate"), s.rate_hz, "Hz", src),
            ]);
        }
        v.extend([
            p("field_total", self.field_total_ut, "uT", "chosen"),
            p("field_inclination", self.field_inclination_rad, "rad", "chosen"),
            p("field_declination", self.field_declination_rad, "rad", "chosen"),
            p("gravity", self.gravity_m_per_s2, "m/s^2", "chosen"),
            p("landmark_rate", self.landmark_rate_hz, "Hz", "chosen"),
            p("landmark_position_rms", self.landmark_position_rms_m, "m", "paper"),
            p("landmark_heading_rms", self.landmark_heading_rms_rad, "rad", "paper"),
        ]);
        match self.scenario {
            Scenario::Flat => {}
            Scenario::Slope30 => v.push(p("plane_slope", self.plane_slope_rad, "rad", "paper")),
            Scenario::Hills => v.extend([
                p("hills_max_slope", self.hills_max_slope_rad, "rad", "chosen"),
                p("hills_wavelength", self.hills_wavelength_m, "m", "chosen"),
            ]),
        }
        if self.landmark_mode == LandmarkMode::Marks {
            v.extend([
                p("camera_height", self.camera_height_m, "m", "chosen"),
                p("camera_fov", self.camera_fov_rad, "rad", "chosen"),
                p("camera_m_per_px", self.camera_m_per_px, "m/px", "chosen"),
                p("mark_size", self.mark_size_m, "m", "chosen"),
                p("mark_spacing", self.mark_spacing_m(), "m", "chosen"),
                p("pixel_rms", self.pixel_rms_px, "px", "paper"),
            ]);
        }
        if self.landmark_mode == LandmarkMode::Camera {
            v.extend([
                p("camera_height", self.camera_height_m, "m", "chosen"),
                p("camera_fov", self.camera_fov_rad, "rad", "chosen"),
                p("camera_width", f64::from(self.camera_width_px), "px", "chosen"),
                p("camera_height_px", f64::from(self.camera_height_px), "px", "chosen"),
                p("camera_k1", self.camera_k1, "-", "chosen"),
                p("camera_k2", self.camera_k2, "-", "chosen"),
                p("mark_size", self.mark_size_m, "m", "chosen"),
                p("mark_spacing", self.mark_spacing_m(), "m", "chosen"),
                p("image_noise", self.image_noise_rms, "-", "chosen"),
                p("image_blur", self.image_blur_px, "px", "chosen"),
            ]);
        }
        v
    }
}

impl SimConfig {
    /// Set a parameter by its name in [`SimConfig::parameters`] (the unstated ones, and the
    /// rates and noise figures), in that list's unit.
    ///
    /// # Errors
    /// An unknown name, or a value that is not finite or out of its range.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), String> {
        if !value.is_finite() {
            return Err(format!("{name}: {value} is not finite"));
        }
        let positive = |v: f64| if v > 0.0 { Ok(v) } else { Err(format!("{name}: {v} must be > 0")) };
        let non_negative = |v: f64| if v >= 0.0 { Ok(v) } else { Err(format!("{name}: {v} must be ≥ 0")) };
        match name {
            "tick_rate" => self.tick_hz = positive(value)?,
            "max_wheel_speed" => self.max_wheel_speed_m_per_s = positive(value)?,
            "max_wheel_accel" => self.max_wheel_accel_m_per_s2 = positive(value)?,
            "wheel_speed_rms" => self.wheel_speed_rms_m_per_s = non_negative(value)?,
            "speed_change_mean" => self.speed_change_mean_s = positive(value)?,
            "speed_time_constant" => self.speed_time_constant_s = positive(value)?,
            "arena_radius" => self.arena_radius_m = positive(value)?,
            "slip_rms" => self.slip_rms = non_negative(value)?,
            "slip_correlation" => self.slip_correlation_s = non_negative(value)?,
            "odometry_rate" => self.odometry_rate_hz = positive(value)?,
            "imu_rate" => {
                self.gyro.rate_hz = positive(value)?;
                self.accel.rate_hz = value;
            }
            "mag_rate" => self.mag.rate_hz = non_negative(value)?,
            "landmark_rate" => self.landmark_rate_hz = non_negative(value)?,
            "landmark_position_rms" => self.landmark_position_rms_m = positive(value)?,
            "landmark_heading_rms" => self.landmark_heading_rms_rad = positive(value)?,
            "field_total" => self.field_total_ut = positive(value)?,
            "field_inclination" => {
                self.field_inclination_rad =
                    value.clamp(-core::f64::consts::FRAC_PI_2, core::f64::consts::FRAC_PI_2);
            }
            "field_declination" => self.field_declination_rad = value,
            "plane_slope" => self.plane_slope_rad = value,
            "hills_max_slope" => self.hills_max_slope_rad = positive(value)?,
            "hills_wavelength" => self.hills_wavelength_m = positive(value)?,
            "gyro_noise_rms" => self.gyro.noise_rms = non_negative(value)?,
            "gyro_bias_max" => self.gyro.bias_max = non_negative(value)?,
            "accel_noise_rms" => self.accel.noise_rms = non_negative(value)?,
            "accel_bias_max" => self.accel.bias_max = non_negative(value)?,
            "mag_noise_rms" => self.mag.noise_rms = non_negative(value)?,
            "mag_bias_max" => self.mag.bias_max = non_negative(value)?,
            "gyro_sensitivity_error_max" => self.gyro.sensitivity_error_max = non_negative(value)?,
            "accel_sensitivity_error_max" => self.accel.sensitivity_error_max = non_negative(value)?,
            "mag_sensitivity_error_max" => self.mag.sensitivity_error_max = non_negative(value)?,
            "camera_height" => self.camera_height_m = positive(value)?,
            "camera_fov" => self.camera_fov_rad = positive(value)?.min(3.0),
            "camera_k1" => self.camera_k1 = value.clamp(-1.0, 1.0),
            "camera_k2" => self.camera_k2 = value.clamp(-1.0, 1.0),
            "mark_size" => self.mark_size_m = positive(value)?,
            "image_noise" => self.image_noise_rms = non_negative(value)?,
            "image_blur" => self.image_blur_px = non_negative(value)?.min(10.0),
            _ => return Err(format!("unknown or fixed parameter `{name}`")),
        }
        Ok(())
    }
}
