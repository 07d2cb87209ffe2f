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

/// The simulator's default tick rate (Hz): the rate of its integration and of the truth.
pub const DEFAULT_TICK_HZ: f64 = 600.0;
/// The most ticks a run may take ([`SimConfig::check`]): 10⁵ s (27.8 hours of robot time) at
/// [`DEFAULT_TICK_HZ`]. A run has a cost per tick, so a longer one (a mistyped `1e8` s, or a
/// `tick_rate` of 10¹⁵ Hz) would not end in any useful time.
pub const MAX_TICKS: f64 = 6e7;

impl SimConfig {
    /// The defaults for a scenario and duration.
    pub fn new(scenario: Scenario, duration_s: f64) -> Self {
        Self {
            scenario,
            plane_slope_rad: 30f64.to_radians(),
            hills_max_slope_rad: 15f64.to_radians(),
            hills_wavelength_m: 1.5,
            duration_s,
            tick_hz: DEFAULT_TICK_HZ,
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
}

/// One named simulation parameter, as [`SimConfig::parameters`] lists it.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameter {
    /// Name, `snake_case`; [`SimConfig::set`] takes it.
    pub name: String,
    /// Value in `unit`.
    pub value: f64,
    /// Unit.
    pub unit: &'static str,
    /// `paper` (Tables 1–3, Section 3), `datasheet`, or `chosen` (unstated in the paper).
    pub source: &'static str,
    /// What it is, and for a derived value what setting it changes.
    pub doc: &'static str,
    /// The values [`SimConfig::set`] accepts, in `unit`, e.g. `(0, ∞)` or `a whole number in [1, 31]`.
    pub range: String,
}

/// The values a parameter may take: an interval, open or closed at either end, optionally of
/// whole numbers only.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// Lower end.
    pub lo: f64,
    /// Whether `lo` itself is allowed.
    pub lo_closed: bool,
    /// Upper end (`f64::INFINITY`: none).
    pub hi: f64,
    /// Whether `hi` itself is allowed.
    pub hi_closed: bool,
    /// Only whole numbers.
    pub whole: bool,
}

impl Range {
    /// `(0, ∞)`.
    const POSITIVE: Self =
        Self { lo: 0.0, lo_closed: false, hi: f64::INFINITY, hi_closed: false, whole: false };
    /// `[0, ∞)`.
    const NON_NEGATIVE: Self = Self { lo_closed: true, ..Self::POSITIVE };
    /// `[lo, hi]`.
    const fn closed(lo: f64, hi: f64) -> Self {
        Self { lo, lo_closed: true, hi, hi_closed: true, whole: false }
    }
    /// `(lo, hi)`.
    const fn open(lo: f64, hi: f64) -> Self {
        Self { lo, lo_closed: false, hi, hi_closed: false, whole: false }
    }
    /// Whole numbers in `[lo, hi]`.
    const fn whole(lo: f64, hi: f64) -> Self {
        Self { whole: true, ..Self::closed(lo, hi) }
    }

    /// Whether `v` lies in the range (a non-finite `v` never does).
    pub fn contains(&self, v: f64) -> bool {
        let above = if self.lo_closed { v >= self.lo } else { v > self.lo };
        let below = if self.hi_closed { v <= self.hi } else { v < self.hi };
        v.is_finite() && above && below && (!self.whole || v.fract() == 0.0)
    }
}

impl core::fmt::Display for Range {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.whole {
            f.write_str("a whole number in ")?;
        }
        let hi = if self.hi == f64::INFINITY { "∞".to_owned() } else { format!("{}", self.hi) };
        write!(
            f,
            "{}{}, {hi}{}",
            if self.lo_closed { '[' } else { '(' },
            self.lo,
            if self.hi_closed && self.hi.is_finite() { ']' } else { ')' }
        )
    }
}

/// Where a parameter's value comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    Paper,
    Datasheet,
    Chosen,
    /// `paper` unless the value is 0 (a figure the paper does not give, so our choice).
    PaperUnlessZero,
}

/// The configurations in which [`SimConfig::parameters`] lists a parameter (it is settable in
/// all of them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Shown {
    Always,
    Slope30,
    Hills,
    MarksOrCamera,
    Marks,
    Camera,
}

/// A simulation parameter: the one place its name, unit, source, range, reading and writing
/// are written. [`SimConfig::parameters`] and [`SimConfig::set`] both derive from [`TABLE`].
#[derive(Clone, Copy)]
struct Descriptor {
    name: &'static str,
    unit: &'static str,
    source: Source,
    shown: Shown,
    range: Range,
    doc: &'static str,
    get: fn(&SimConfig) -> f64,
    /// Called with a value in `range` only.
    set: fn(&mut SimConfig, f64),
}

/// A whole number that [`Range::whole`] checked to lie in `[0, u32::MAX]`.
#[expect(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "checked by the range")]
fn whole_u32(v: f64) -> u32 {
    v as u32
}

/// The seven parameters of a [`SensorSpec`] field of [`SimConfig`]: range, bits, resolution
/// (derived), bias, sensitivity error, noise, rate (its setter given, since gyro and
/// accelerometer share one rate).
macro_rules! sensor_params {
    ($field:ident, $prefix:literal, $unit:literal, $what:literal, $set_rate:expr, $rate_range:expr, $rate_doc:literal) => {
        [
            Descriptor {
                name: concat!($prefix, "_range"),
                unit: $unit,
                source: Source::Paper,
                shown: Shown::Always,
                range: Range::POSITIVE,
                doc: concat!("Full scale ± of the ", $what, "."),
                get: |c| c.$field.range,
                set: |c, v| c.$field.range = v,
            },
            Descriptor {
                name: concat!($prefix, "_bits"),
                unit: "-",
                source: Source::Paper,
                shown: Shown::Always,
                range: Range::whole(1.0, 31.0),
                doc: concat!("Bits of the ", $what, "'s signed output."),
                get: |c| f64::from(c.$field.bits),
                set: |c, v| c.$field.bits = whole_u32(v),
            },
            Descriptor {
                name: concat!($prefix, "_resolution"),
                unit: $unit,
                source: Source::Paper,
                shown: Shown::Always,
                range: Range::POSITIVE,
                doc: concat!(
                    "Quantisation step, derived: 2·range/2^bits. Setting it sets ",
                    $prefix,
                    "_range to resolution·2^bits/2 (bits kept)."
                ),
                get: |c| c.$field.resolution(),
                set: |c, v| c.$field.range = 0.5 * v * f64::from(1u32 << c.$field.bits.min(31)),
            },
            Descriptor {
                name: concat!($prefix, "_bias_max"),
                unit: $unit,
                source: Source::PaperUnlessZero,
                shown: Shown::Always,
                range: Range::NON_NEGATIVE,
                doc: "Residual bias after calibration: each axis draws a constant uniformly in ±this per run.",
                get: |c| c.$field.bias_max,
                set: |c, v| c.$field.bias_max = v,
            },
            Descriptor {
                name: concat!($prefix, "_sensitivity_error_max"),
                unit: "-",
                source: Source::Chosen,
                shown: Shown::Always,
                range: Range { hi_closed: false, ..Range::closed(0.0, 1.0) },
                doc: "Residual relative sensitivity error: each axis draws uniformly in ±this per run.",
                get: |c| c.$field.sensitivity_error_max,
                set: |c, v| c.$field.sensitivity_error_max = v,
            },
            Descriptor {
                name: concat!($prefix, "_noise_rms"),
                unit: $unit,
                source: Source::Paper,
                shown: Shown::Always,
                range: Range::NON_NEGATIVE,
                doc: concat!("RMS of the ", $what, "'s white noise per axis."),
                get: |c| c.$field.noise_rms,
                set: |c, v| c.$field.noise_rms = v,
            },
            Descriptor {
                name: concat!($prefix, "_rate"),
                unit: "Hz",
                source: Source::Paper,
                shown: Shown::Always,
                range: $rate_range,
                doc: $rate_doc,
                get: |c| c.$field.rate_hz,
                set: $set_rate,
            },
        ]
    };
}

/// Both IMU sensors sample together (the simulator schedules them at `gyro.rate_hz`).
fn set_imu_rate(c: &mut SimConfig, v: f64) {
    c.gyro.rate_hz = v;
    c.accel.rate_hz = v;
}

const GYRO: [Descriptor; 7] = sensor_params!(
    gyro,
    "gyro",
    "rad/s",
    "gyroscope",
    set_imu_rate,
    Range::POSITIVE,
    "IMU sample rate; gyroscope and accelerometer sample together, so setting it sets accel_rate too."
);
const ACCEL: [Descriptor; 7] = sensor_params!(
    accel,
    "accel",
    "m/s^2",
    "accelerometer",
    set_imu_rate,
    Range::POSITIVE,
    "IMU sample rate; gyroscope and accelerometer sample together, so setting it sets gyro_rate too."
);
const MAG: [Descriptor; 7] = sensor_params!(
    mag,
    "mag",
    "uT",
    "magnetometer",
    |c, v| c.mag.rate_hz = v,
    Range::NON_NEGATIVE,
    "Magnetometer sample rate; 0: no samples."
);

/// A descriptor of a parameter listed in every configuration.
const fn always(
    name: &'static str,
    unit: &'static str,
    source: Source,
    range: Range,
    doc: &'static str,
    get: fn(&SimConfig) -> f64,
    set: fn(&mut SimConfig, f64),
) -> Descriptor {
    Descriptor { name, unit, source, shown: Shown::Always, range, doc, get, set }
}

/// `d`, listed only in `shown`.
const fn when(shown: Shown, d: Descriptor) -> Descriptor {
    Descriptor { shown, ..d }
}

const HALF_PI: f64 = core::f64::consts::FRAC_PI_2;

const BASE: &[Descriptor] = &[
    always(
        "duration",
        "s",
        Source::Paper,
        Range::POSITIVE,
        "Duration of the run.",
        |c| c.duration_s,
        |c, v| {
            c.duration_s = v;
        },
    ),
    always(
        "tick_rate",
        "Hz",
        Source::Chosen,
        Range::POSITIVE,
        "Rate of the internal integration and the truth clock; every sensor samples on a tick of it.",
        |c| c.tick_hz,
        |c, v| c.tick_hz = v,
    ),
    always(
        "wheel_radius",
        "m",
        Source::Paper,
        Range::POSITIVE,
        "Wheel radius.",
        |c| c.wheel_radius_m,
        |c, v| {
            c.wheel_radius_m = v;
        },
    ),
    always(
        "axle_width",
        "m",
        Source::Paper,
        Range::POSITIVE,
        "Odometric axle width b.",
        |c| c.axle_width_m,
        |c, v| {
            c.axle_width_m = v;
        },
    ),
    always(
        "ticks_per_turn",
        "-",
        Source::Paper,
        Range::whole(1.0, 4_294_967_295.0),
        "Encoder steps per wheel turn, N_odo of Eq. (69).",
        |c| f64::from(c.ticks_per_turn),
        |c, v| c.ticks_per_turn = whole_u32(v),
    ),
    always(
        "max_wheel_speed",
        "m/s",
        Source::Datasheet,
        Range::POSITIVE,
        "Largest wheel speed.",
        |c| c.max_wheel_speed_m_per_s,
        |c, v| c.max_wheel_speed_m_per_s = v,
    ),
    always(
        "max_wheel_accel",
        "m/s^2",
        Source::Chosen,
        Range::POSITIVE,
        "Largest wheel acceleration.",
        |c| c.max_wheel_accel_m_per_s2,
        |c, v| c.max_wheel_accel_m_per_s2 = v,
    ),
    always(
        "wheel_speed_rms",
        "m/s",
        Source::Chosen,
        Range::NON_NEGATIVE,
        "RMS of the target wheel speed (normal, clipped to the largest speed); 0: the robot stands.",
        |c| c.wheel_speed_rms_m_per_s,
        |c, v| c.wheel_speed_rms_m_per_s = v,
    ),
    always(
        "speed_change_mean",
        "s",
        Source::Chosen,
        Range::POSITIVE,
        "Mean time between new target wheel speeds (exponential).",
        |c| c.speed_change_mean_s,
        |c, v| c.speed_change_mean_s = v,
    ),
    always(
        "speed_time_constant",
        "s",
        Source::Chosen,
        Range::POSITIVE,
        "Time constant with which a wheel approaches its target speed.",
        |c| c.speed_time_constant_s,
        |c, v| c.speed_time_constant_s = v,
    ),
    always(
        "arena_radius",
        "m",
        Source::Chosen,
        Range::POSITIVE,
        "Radius of the arena around the start; outside it a robot moving outwards reverses.",
        |c| c.arena_radius_m,
        |c, v| c.arena_radius_m = v,
    ),
    always(
        "slip_rms",
        "-",
        Source::Paper,
        Range::NON_NEGATIVE,
        "RMS of each wheel's multiplicative slip (the paper's 2.7 %).",
        |c| c.slip_rms,
        |c, v| c.slip_rms = v,
    ),
    always(
        "slip_correlation",
        "s",
        Source::Chosen,
        Range::NON_NEGATIVE,
        "Correlation time of the slip (Ornstein-Uhlenbeck per wheel); fitted, docs/reproduction.md.",
        |c| c.slip_correlation_s,
        |c, v| c.slip_correlation_s = v,
    ),
    always(
        "odometry_rate",
        "Hz",
        Source::Chosen,
        Range::POSITIVE,
        "Odometry sample rate.",
        |c| c.odometry_rate_hz,
        |c, v| c.odometry_rate_hz = v,
    ),
];

const REST: &[Descriptor] = &[
    always(
        "field_total",
        "uT",
        Source::Chosen,
        Range::POSITIVE,
        "Total intensity of the Earth field.",
        |c| c.field_total_ut,
        |c, v| {
            c.field_total_ut = v;
        },
    ),
    always(
        "field_inclination",
        "rad",
        Source::Chosen,
        Range::closed(-HALF_PI, HALF_PI),
        "Magnetic inclination (dip), ±π/2.",
        |c| c.field_inclination_rad,
        |c, v| c.field_inclination_rad = v,
    ),
    always(
        "field_declination",
        "rad",
        Source::Chosen,
        Range::closed(-core::f64::consts::PI, core::f64::consts::PI),
        "Declination: magnetic north east of the map's north, ±π.",
        |c| c.field_declination_rad,
        |c, v| c.field_declination_rad = v,
    ),
    always(
        "gravity",
        "m/s^2",
        Source::Chosen,
        Range::closed(1.5, 30.0),
        "Gravity (robot.toml's range: the Moon's 1.62 to beyond Jupiter's 24.8).",
        |c| c.gravity_m_per_s2,
        |c, v| {
            c.gravity_m_per_s2 = v;
        },
    ),
    always(
        "landmark_rate",
        "Hz",
        Source::Chosen,
        Range::NON_NEGATIVE,
        "Landmark observation rate; 0: none.",
        |c| c.landmark_rate_hz,
        |c, v| c.landmark_rate_hz = v,
    ),
    always(
        "landmark_position_rms",
        "m",
        Source::Paper,
        Range::POSITIVE,
        "RMS position noise of a fix.",
        |c| c.landmark_position_rms_m,
        |c, v| c.landmark_position_rms_m = v,
    ),
    always(
        "landmark_heading_rms",
        "rad",
        Source::Paper,
        Range::POSITIVE,
        "RMS heading noise of a fix.",
        |c| c.landmark_heading_rms_rad,
        |c, v| c.landmark_heading_rms_rad = v,
    ),
    when(
        Shown::Slope30,
        always(
            "plane_slope",
            "rad",
            Source::Paper,
            Range::open(-HALF_PI, HALF_PI),
            "Slope of the slope30 scenario's plane.",
            |c| c.plane_slope_rad,
            |c, v| c.plane_slope_rad = v,
        ),
    ),
    when(
        Shown::Hills,
        always(
            "hills_max_slope",
            "rad",
            Source::Chosen,
            Range::open(0.0, HALF_PI),
            "Largest slope of the hills scenario.",
            |c| c.hills_max_slope_rad,
            |c, v| c.hills_max_slope_rad = v,
        ),
    ),
    when(
        Shown::Hills,
        always(
            "hills_wavelength",
            "m",
            Source::Chosen,
            Range::POSITIVE,
            "Shortest wavelength of the hills.",
            |c| c.hills_wavelength_m,
            |c, v| c.hills_wavelength_m = v,
        ),
    ),
    when(
        Shown::MarksOrCamera,
        always(
            "camera_height",
            "m",
            Source::Chosen,
            Range::POSITIVE,
            "Camera-to-ceiling height h_cam of Eq. (25).",
            |c| c.camera_height_m,
            |c, v| c.camera_height_m = v,
        ),
    ),
    when(
        Shown::MarksOrCamera,
        always(
            "camera_fov",
            "rad",
            Source::Chosen,
            Range { lo_closed: false, ..Range::closed(0.0, 3.0) },
            "Camera field of view θ of Eq. (25) (over the image height for the pinhole camera).",
            |c| c.camera_fov_rad,
            |c, v| c.camera_fov_rad = v,
        ),
    ),
    when(
        Shown::Marks,
        always(
            "camera_m_per_px",
            "m/px",
            Source::Chosen,
            Range::POSITIVE,
            "C_cam of Eq. (29).",
            |c| c.camera_m_per_px,
            |c, v| c.camera_m_per_px = v,
        ),
    ),
    when(
        Shown::Camera,
        always(
            "camera_width",
            "px",
            Source::Chosen,
            Range::whole(1.0, 65_536.0),
            "Image width of the pinhole camera.",
            |c| f64::from(c.camera_width_px),
            |c, v| c.camera_width_px = whole_u32(v),
        ),
    ),
    when(
        Shown::Camera,
        always(
            "camera_height_px",
            "px",
            Source::Chosen,
            Range::whole(1.0, 65_536.0),
            "Image height of the pinhole camera (camera_fov spans it).",
            |c| f64::from(c.camera_height_px),
            |c, v| c.camera_height_px = whole_u32(v),
        ),
    ),
    when(
        Shown::Camera,
        always(
            "camera_k1",
            "-",
            Source::Chosen,
            Range::closed(-1.0, 1.0),
            "Radial distortion k1.",
            |c| c.camera_k1,
            |c, v| {
                c.camera_k1 = v;
            },
        ),
    ),
    when(
        Shown::Camera,
        always(
            "camera_k2",
            "-",
            Source::Chosen,
            Range::closed(-1.0, 1.0),
            "Radial distortion k2.",
            |c| c.camera_k2,
            |c, v| {
                c.camera_k2 = v;
            },
        ),
    ),
    when(
        Shown::MarksOrCamera,
        always(
            "mark_size",
            "m",
            Source::Chosen,
            Range::POSITIVE,
            "Side of the square mark.",
            |c| c.mark_size_m,
            |c, v| {
                c.mark_size_m = v;
            },
        ),
    ),
    when(
        Shown::MarksOrCamera,
        always(
            "mark_spacing",
            "m",
            Source::Chosen,
            Range::POSITIVE,
            "Spacing of the ceiling marks, derived: the footprint L_cam = 2·h_cam·tan(θ/2) of Eq. (25). \
             Setting it sets camera_height to spacing/(2·tan(θ/2)) (camera_fov kept).",
            SimConfig::mark_spacing_m,
            |c, v| c.camera_height_m = v / locfuse_core::landmark::footprint_m(1.0, c.camera_fov_rad),
        ),
    ),
    when(
        Shown::Marks,
        always(
            "pixel_rms",
            "px",
            Source::Paper,
            Range::NON_NEGATIVE,
            "RMS pixel noise of a detection, Eq. (30).",
            |c| c.pixel_rms_px,
            |c, v| c.pixel_rms_px = v,
        ),
    ),
    when(
        Shown::Camera,
        always(
            "image_noise",
            "-",
            Source::Chosen,
            Range::NON_NEGATIVE,
            "RMS of the Gaussian noise added to each pixel (grey levels of 255).",
            |c| c.image_noise_rms,
            |c, v| c.image_noise_rms = v,
        ),
    ),
    when(
        Shown::Camera,
        always(
            "image_blur",
            "px",
            Source::Chosen,
            Range::closed(0.0, 10.0),
            "Standard deviation of the Gaussian blur of the image; 0: none.",
            |c| c.image_blur_px,
            |c, v| c.image_blur_px = v,
        ),
    ),
];

/// Every simulation parameter, in the order [`SimConfig::parameters`] lists them.
const TABLE: [&[Descriptor]; 5] = [BASE, &GYRO, &ACCEL, &MAG, REST];

fn descriptors() -> impl Iterator<Item = &'static Descriptor> {
    TABLE.iter().flat_map(|group| group.iter())
}

impl SimConfig {
    /// Every parameter of this configuration (those of its scenario and landmark mode), with
    /// its value, unit, source (`paper`: Tables 1–3 and Section 3; `datasheet`; `chosen`:
    /// unstated in the paper, our default or the caller's), description and valid range. Each
    /// name is accepted by [`SimConfig::set`].
    pub fn parameters(&self) -> Vec<Parameter> {
        descriptors()
            .filter(|d| match d.shown {
                Shown::Always => true,
                Shown::Slope30 => self.scenario == Scenario::Slope30,
                Shown::Hills => self.scenario == Scenario::Hills,
                Shown::MarksOrCamera => self.landmark_mode != LandmarkMode::Fixes,
                Shown::Marks => self.landmark_mode == LandmarkMode::Marks,
                Shown::Camera => self.landmark_mode == LandmarkMode::Camera,
            })
            .map(|d| {
                let value = (d.get)(self);
                let source = match d.source {
                    Source::PaperUnlessZero if value == 0.0 => "chosen",
                    Source::Paper | Source::PaperUnlessZero => "paper",
                    Source::Datasheet => "datasheet",
                    Source::Chosen => "chosen",
                };
                Parameter {
                    name: d.name.to_owned(),
                    value,
                    unit: d.unit,
                    source,
                    doc: d.doc,
                    range: d.range.to_string(),
                }
            })
            .collect()
    }

    /// Set a parameter by its name in [`SimConfig::parameters`], in that list's unit. Every
    /// parameter of the table is settable whatever the scenario and landmark mode (the list
    /// shows those that the configuration uses).
    ///
    /// # Errors
    /// An unknown name, or a value that is not finite or outside the parameter's range; the
    /// message names the parameter, the value and the range. The configuration is unchanged then.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), String> {
        let Some(d) = descriptors().find(|d| d.name == name) else {
            let names: Vec<&str> = descriptors().map(|d| d.name).collect();
            return Err(format!("unknown parameter `{name}`; the parameters are {}", names.join(", ")));
        };
        let shown = locfuse_core::Short(value);
        if !value.is_finite() {
            return Err(format!("{name} = {shown}: not a finite number (valid: {} {})", d.range, d.unit));
        }
        if !d.range.contains(value) {
            return Err(format!("{name} = {shown} {}: out of range (valid: {} {})", d.unit, d.range, d.unit));
        }
        (d.set)(self, value);
        Ok(())
    }

    /// The checks between parameters that [`Self::set`] cannot make one value at a time (call it
    /// after the last `set`): every sample lands on a simulator tick, so no sensor's rate may
    /// exceed `tick_rate`, where it would silently run at the tick rate; and the run has at most
    /// [`MAX_TICKS`] ticks.
    ///
    /// # Errors
    /// A run of more than [`MAX_TICKS`] ticks, or the first rate above `tick_rate`, named with
    /// both values.
    pub fn check(&self) -> Result<(), String> {
        // NaN where the fields were written directly (`set` keeps them finite and positive).
        let ticks = self.duration_s * self.tick_hz;
        if ticks.is_nan() || ticks > MAX_TICKS {
            let short = locfuse_core::Short;
            return Err(format!(
                "duration × tick_rate = {} s × {} Hz = {} ticks, more than the {} a run may take \
                 ({} s at the default {} Hz): it would run for hours; shorten duration or lower tick_rate",
                short(self.duration_s),
                short(self.tick_hz),
                short(ticks),
                short(MAX_TICKS),
                short(MAX_TICKS / DEFAULT_TICK_HZ),
                short(DEFAULT_TICK_HZ),
            ));
        }
        let rates = [
            ("gyro_rate", self.gyro.rate_hz),
            ("accel_rate", self.accel.rate_hz),
            ("mag_rate", self.mag.rate_hz),
            ("odometry_rate", self.odometry_rate_hz),
            ("landmark_rate", self.landmark_rate_hz),
        ];
        for (name, rate) in rates {
            if rate > self.tick_hz {
                let (rate, tick) = (locfuse_core::Short(rate), locfuse_core::Short(self.tick_hz));
                return Err(format!(
                    "{name} = {rate} Hz exceeds tick_rate = {tick} Hz: every sample lands on a simulator tick, so \
                     it would silently run at {tick} Hz; raise tick_rate (--set tick_rate=...) or lower {name}"
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
#[expect(clippy::float_cmp, reason = "set values are stored exactly; the tests check that")]
mod tests {
    use super::*;

    /// A rate above the tick rate is an error naming both, whatever order they are set in.
    #[test]
    fn a_rate_above_the_tick_rate_is_refused() {
        let mut c = SimConfig::new(Scenario::Flat, 10.0);
        assert!(c.check().is_ok());
        c.set("gyro_rate", 1e9).unwrap();
        let e = c.check().unwrap_err();
        assert!(e.contains("gyro_rate = 1000000000 Hz") && e.contains("tick_rate = 600 Hz"), "{e}");
        c.set("gyro_rate", 1000.0).unwrap();
        c.set("tick_rate", 2000.0).unwrap();
        assert!(c.check().is_ok());
        c.set("landmark_rate", 3000.0).unwrap();
        assert!(c.check().unwrap_err().starts_with("landmark_rate"));
    }

    /// A run of more ticks than [`MAX_TICKS`] is refused, by duration or by tick rate: each
    /// would not end in any useful time. The limit itself is allowed.
    #[test]
    fn a_run_of_too_many_ticks_is_refused() {
        let mut c = SimConfig::new(Scenario::Flat, 1e5);
        assert!(c.check().is_ok());
        c.set("duration", 1e308).unwrap();
        let e = c.check().unwrap_err();
        assert!(
            e.starts_with("duration × tick_rate = 1e308 s × 600 Hz = inf ticks, more than the 60000000"),
            "{e}"
        );
        c.set("duration", 1.0).unwrap();
        c.set("tick_rate", 1e15).unwrap();
        let e = c.check().unwrap_err();
        assert!(e.contains("1 s × 1000000000000000 Hz"), "{e}");
        c.set("tick_rate", 6e7).unwrap();
        assert!(c.check().is_ok());
    }

    /// Every scenario with every landmark mode: together they list every parameter.
    fn all_configs() -> Vec<SimConfig> {
        let mut v = Vec::new();
        for s in [Scenario::Flat, Scenario::Slope30, Scenario::Hills] {
            for m in [LandmarkMode::Fixes, LandmarkMode::Marks, LandmarkMode::Camera] {
                let mut c = SimConfig::new(s, 100.0);
                c.landmark_mode = m;
                v.push(c);
            }
        }
        v
    }

    /// A value in `r` other than `v`, found without the table's setters.
    fn other_value(r: &Range, v: f64) -> f64 {
        let candidates = [v * 1.5, v * 0.5, v + 1.0, v - 1.0, 0.5 * (v + r.lo), 0.1, 1.0, 2.0];
        candidates
            .into_iter()
            .find(|&x| x != v && r.contains(x))
            .unwrap_or_else(|| panic!("no other value in {r} than {v}"))
    }

    /// Values outside `r`: beyond each finite end, a fraction for whole numbers, non-finite ones.
    fn outside(r: &Range) -> Vec<f64> {
        let mut v = vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        if r.lo.is_finite() {
            v.push(r.lo - 1.0);
            if !r.lo_closed {
                v.push(r.lo);
            }
        }
        if r.hi.is_finite() {
            v.push(r.hi + 1.0);
            if !r.hi_closed {
                v.push(r.hi);
            }
        }
        if r.whole {
            v.push(r.lo + 0.5);
        }
        v
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
    }

    #[test]
    fn every_listed_parameter_round_trips_through_set() {
        let mut names = std::collections::BTreeSet::new();
        for cfg in all_configs() {
            for p in cfg.parameters() {
                names.insert(p.name.clone());
                // Its own value: the same configuration (the derived mark spacing recomputes the
                // camera height, which may move by an ulp).
                let mut same = cfg.clone();
                same.set(&p.name, p.value).unwrap_or_else(|e| panic!("{}: {e}", p.name));
                if p.name == "mark_spacing" {
                    assert!(close(same.camera_height_m, cfg.camera_height_m), "{}", p.name);
                    same.camera_height_m = cfg.camera_height_m;
                }
                assert_eq!(same, cfg, "{} = {}", p.name, p.value);
                // Another value in range: listed afterwards.
                let r = descriptors().find(|d| d.name == p.name).expect("in the table").range;
                let x = other_value(&r, p.value);
                let mut changed = cfg.clone();
                changed.set(&p.name, x).unwrap_or_else(|e| panic!("{} = {x}: {e}", p.name));
                assert_ne!(changed, cfg, "{} = {x}", p.name);
                let shown =
                    changed.parameters().into_iter().find(|q| q.name == p.name).expect("still listed");
                assert!(close(shown.value, x), "{}: set {x}, listed {}", p.name, shown.value);
            }
        }
        // The union over the configurations is the whole table, and no name is there twice.
        let table: Vec<&str> = descriptors().map(|d| d.name).collect();
        assert_eq!(names.len(), table.len(), "{table:?}");
        assert!(table.iter().all(|n| names.contains(*n)), "{table:?}");
    }

    #[test]
    fn out_of_range_and_non_finite_values_are_rejected_naming_parameter_value_and_range() {
        for d in descriptors() {
            for x in outside(&d.range) {
                let mut c = SimConfig::new(Scenario::Hills, 10.0);
                let before = c.clone();
                let e = c.set(d.name, x).expect_err(&format!("{} = {x} accepted", d.name));
                assert!(e.contains(d.name) && e.contains(&format!("{x}")), "{} = {x}: {e}", d.name);
                assert!(e.contains(&d.range.to_string()), "{e}");
                assert_eq!(c, before, "{} = {x} changed the configuration", d.name);
            }
        }
    }

    #[test]
    fn the_cases_of_the_issue() {
        let mut c = SimConfig::new(Scenario::Flat, 10.0);
        c.set("gyro_rate", 100.0).expect("gyro_rate is listed, so settable");
        // One rate for the IMU: the accelerometer follows (the simulator samples both together).
        assert_eq!((c.gyro.rate_hz, c.accel.rate_hz), (100.0, 100.0));
        let e = c.set("field_inclination", 7.0).expect_err("7 rad is no inclination");
        assert_eq!(
            e,
            "field_inclination = 7 rad: out of range (valid: [-1.5707963267948966, 1.5707963267948966] rad)"
        );
        assert_eq!(c.field_inclination_rad, 65f64.to_radians(), "not clamped");
        let e = c.set("gyro_bits", 12.5).expect_err("bits are whole");
        assert!(e.contains("a whole number in [1, 31]"), "{e}");
        let e = c.set("warp_speed", 9.0).expect_err("no such parameter");
        assert!(e.contains("`warp_speed`") && e.contains("gyro_rate"), "{e}");
        // The derived values set what they derive from.
        c.set("accel_resolution", 0.0625).expect("in range");
        assert_eq!(c.accel.range, 64.0, "0.0625 · 2^11 / 2");
        c.set("mark_spacing", 4.0).expect("in range");
        assert!(close(c.camera_height_m, 2.0 / (30f64.to_radians()).tan()), "{}", c.camera_height_m);
    }
}

#[cfg(test)]
mod docs {
    use super::*;
    use std::fmt::Write as _;

    /// The table of `docs/simulation-parameters.md`, from [`TABLE`].
    fn markdown() -> String {
        let mut s = String::from(
            "| parameter | unit | valid range | source | listed for | what it is |\n|---|---|---|---|---|---|\n",
        );
        for d in descriptors() {
            let source = match d.source {
                Source::Paper => "paper",
                Source::Datasheet => "datasheet",
                Source::Chosen => "chosen",
                Source::PaperUnlessZero => "paper (chosen when 0)",
            };
            let shown = match d.shown {
                Shown::Always => "all",
                Shown::Slope30 => "slope30",
                Shown::Hills => "hills",
                Shown::MarksOrCamera => "marks, camera",
                Shown::Marks => "marks",
                Shown::Camera => "camera",
            };
            let _ =
                writeln!(s, "| `{}` | {} | {} | {source} | {shown} | {} |", d.name, d.unit, d.range, d.doc);
        }
        s
    }

    /// The documented table is the code's (regenerate it from this test's message when it is not).
    #[test]
    fn the_documented_parameters_are_the_table() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/simulation-parameters.md");
        let text = std::fs::read_to_string(path).unwrap_or_default();
        let want = markdown();
        assert!(text.contains(&want), "{path} should hold this table, between its markers:\n{want}");
    }
}
