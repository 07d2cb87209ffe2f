//! The stream: stamped measurements in one at a time, [`Estimator`] steps and fused poses out at
//! the rate of the fastest propagation sensor.
//!
//! An [`Estimator`] (the paper's method, [`crate::mse_fusion::MseFusion`], or the EKF) advances by
//! *steps*: one [`StepInput`] holds everything that happened over one interval `dt`
//! ([`crate::estimator`]). A [`Stream`] turns a time-ordered sequence of stamped
//! [`Measurement`]s from sensors running at different, jittery rates into such steps:
//!
//! - **Steps follow the IMU** (gyro and accelerometer) while it is alive: each IMU sample at `t`
//!   is one step ending at `t`. The odometer's cumulative wheel distances are interpolated
//!   linearly to `t`, so the wheel increments of a step cover exactly its interval. An IMU
//!   sample whose time the odometer has not reached yet waits in a fixed queue
//!   ([`IMU_QUEUE_LEN`]) until the next odometry sample arrives; with equal stamps the order in
//!   which the two samples arrive does not matter.
//! - **Without an IMU** (switched off, or silent for longer than
//!   [`StreamParams::imu_timeout_secs`]) each odometry sample is one step.
//! - **A sensor that stops sending is simply not fused.** Odometry silent for longer than
//!   [`StreamParams::odometry_timeout_secs`] is treated as failed: IMU steps go on without wheel
//!   increments. When it comes back, its first sample becomes the new reference (the distance
//!   travelled during the gap cannot be placed in time and is dropped).
//! - **Magnetometer samples and landmark fixes** are fused in the first step that ends at or
//!   after their stamp; one stamped before the estimator's time (camera latency) goes into the
//!   next step, its MSE aged by Eq. (51) over the age.
//! - **Every magnetometer sample and landmark fix is used**: up to [`PENDING_LEN`] of each
//!   may wait for the next step; when more than one is due at a step, the oldest goes into the
//!   step and each further one into a step of `dt = 0` at the same stamp after it.
//! - **A switched-off sensor** ([`StreamParams::sensors`]) is not used: [`Outcome::SwitchedOff`],
//!   not an error.
//! - **Rejected** with a [`Rejection`] and no change of state: a measurement with a non-finite
//!   value, one not newer than the previous one of its sensor, an
//!   implausible one (a wheel faster than [`StreamParams::max_wheel_speed_m_per_s`], a fix
//!   farther than [`StreamParams::max_abs_position_m`] from the origin, a stamp more than
//!   [`StreamParams::max_time_jump_secs`] ahead of the estimator), odometry that arrives after
//!   the estimator has stepped past its stamp (late by more than
//!   [`StreamParams::odometry_latency_secs`]), and any measurement whose step would make the
//!   estimate non-finite (the estimator's state before the step is kept).
//! - **A clock that jumps for good** is followed: after
//!   [`StreamParams::clock_restart_samples`] samples in a row rejected for their stamps alone,
//!   whose stamps agree with one another, the stream restarts on their clock
//!   ([`Outcome::ClockRestarted`]) and the estimate goes on.
//! - **Odometry that jumps** (a counter glitch: an increment no wheel could make) is rejected;
//!   if the next sample agrees with the jumped one rather than with the last accepted one (the
//!   counter was reset), that sample becomes the new reference, as after a failure.

use crate::Real;
use nalgebra::Vector3;

use crate::camera::{ImageDetection, PinholeCamera, Tilt};
use crate::estimator::{Estimator, StepInput, StepOutput, WheelStep};
use crate::landmark::{LandmarkError, LandmarkFix, Mark};
use crate::math::sin_cos;
use crate::measurement::{Measurement, SensorKind, SensorSet};
use crate::odometry::OwnMotion;
use crate::pose::PoseMse;

/// What became of a measurement that [`Stream::push`] did not reject.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Taken: fused in the steps this push completed, or waiting for the step it belongs to.
    Accepted,
    /// Its sensor is switched off in [`StreamParams::sensors`]: not used, by request, and not an
    /// error (the part of an IMU sample whose sensor is on is still taken: [`Self::Accepted`]).
    SwitchedOff,
    /// Taken, on a new clock: this sample completed a run of at least
    /// [`StreamParams::clock_restart_samples`] in a row whose stamps agreed with one another but
    /// not with the estimator's time (a sensor clock that was reset or set, or a first sample
    /// stamped on another clock). The stream stepped what waited on the old clock, then
    /// restarted its time from this sample; the estimate carries over. The samples of the run
    /// before this one stay rejected. A restart whose push is rejected after all (a step that
    /// waited is gated or refused) is told by [`Stream::clock_restarts`] only.
    ClockRestarted(ClockRestart),
}

/// Why a measurement was not used. The estimator's state is unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Rejection {
    /// A value is NaN or infinite (or an MSE is negative).
    NonFinite(SensorKind),
    /// The stamp is not later than the previous accepted sample of the same sensor.
    NotNewer {
        /// The sensor.
        sensor: SensorKind,
        /// The rejected stamp (ns).
        t_nanos: i64,
        /// The previous stamp (ns).
        last_nanos: i64,
    },
    /// An IMU sample stamped before the estimator's current time.
    BeforeEstimatorTime {
        /// The rejected stamp (ns).
        t_nanos: i64,
        /// The estimator's time (ns).
        state_nanos: i64,
    },
    /// An odometry sample that arrived after the estimator had stepped past its stamp (by
    /// more than the latency tolerance the stream waits for odometry).
    Late {
        /// The sensor.
        sensor: SensorKind,
        /// The rejected stamp (ns).
        t_nanos: i64,
        /// The estimator's time (ns).
        state_nanos: i64,
    },
    /// A wheel moved faster than any wheel of the robot can (m/s): an encoder glitch.
    WheelSpeed {
        /// The rejected stamp (ns).
        t_nanos: i64,
        /// The larger of the two wheel speeds since the last accepted sample (m/s).
        speed_m_per_s: Real,
        /// The limit (m/s).
        limit_m_per_s: Real,
    },
    /// A stamp far ahead of the estimator's time: a clock jump.
    TimeJump {
        /// The sensor.
        sensor: SensorKind,
        /// The rejected stamp (ns).
        t_nanos: i64,
        /// The estimator's time (ns).
        state_nanos: i64,
    },
    /// A mark sighting that gives no fix: no camera configured, or its ray misses the ceiling.
    NoFix {
        /// The sighting's stamp (ns).
        t_nanos: i64,
        /// Why (`None`: no camera in [`StreamParams::camera`]).
        reason: Option<LandmarkError>,
    },
    /// A landmark fix outside the plausible world.
    FixOutOfBounds {
        /// The rejected stamp (ns).
        t_nanos: i64,
    },
    /// The step this measurement completed would have made the estimate non-finite; the
    /// estimator kept its state from before the step.
    NonFiniteResult {
        /// The step's stamp (ns).
        t_nanos: i64,
    },
    /// A magnetometer sample of a disturbed field (magnitude or dip far from the Earth field's).
    MagDisturbed {
        /// The sample's stamp (ns).
        t_nanos: i64,
        /// Its magnitude (µT).
        norm_ut: Real,
        /// The field's magnitude (µT).
        expected_ut: Real,
        /// Its dip with the current roll and pitch (rad), if checked.
        dip_rad: Real,
    },
    /// A gyro sample at the end of the gyro's range: its rate is unknown.
    GyroSaturated {
        /// The sample's stamp (ns).
        t_nanos: i64,
    },
    /// The estimator did not use the sample: it disagreed with the prediction beyond what the
    /// uncertainties explain ([`crate::gate`]).
    Gated {
        /// The sensor.
        sensor: SensorKind,
        /// The sample's stamp (ns).
        t_nanos: i64,
    },
    /// More magnetometer samples or landmark fixes arrived between two steps than the stream
    /// holds ([`PENDING_LEN`]); the oldest waiting one was dropped.
    Overflow {
        /// The sensor.
        sensor: SensorKind,
        /// The stamp of the dropped sample (ns).
        t_nanos: i64,
    },
}

impl Rejection {
    /// A short name of the reason, the same for every instance (for counting).
    pub const fn reason(&self) -> &'static str {
        match self {
            Self::NonFinite(_) => "non-finite value",
            Self::NotNewer { .. } => "stamp not newer than the previous one",
            Self::BeforeEstimatorTime { .. } => "IMU sample older than the estimator",
            Self::Late { .. } => "late odometry",
            Self::WheelSpeed { .. } => "implausible wheel speed (encoder glitch)",
            Self::TimeJump { .. } => "time jump",
            Self::FixOutOfBounds { .. } => "landmark fix out of bounds",
            Self::NoFix { .. } => "mark sighting without a fix",
            Self::NonFiniteResult { .. } => "step refused: non-finite result",
            Self::Overflow { .. } => "too many samples between two steps",
            Self::MagDisturbed { .. } => "magnetic field disturbed",
            Self::GyroSaturated { .. } => "gyro saturated",
            Self::Gated { sensor: SensorKind::Landmarks, .. } => "landmark fix gated",
            Self::Gated { sensor: SensorKind::Accel, .. } => "accelerometer sample gated",
            Self::Gated { .. } => "magnetometer sample gated",
        }
    }

    /// The stamp of the rejected measurement (ns), where it has one.
    pub const fn t_nanos(&self) -> Option<i64> {
        match *self {
            Self::NonFinite(_) => None,
            Self::NotNewer { t_nanos, .. }
            | Self::BeforeEstimatorTime { t_nanos, .. }
            | Self::Late { t_nanos, .. }
            | Self::WheelSpeed { t_nanos, .. }
            | Self::TimeJump { t_nanos, .. }
            | Self::FixOutOfBounds { t_nanos }
            | Self::NoFix { t_nanos, .. }
            | Self::NonFiniteResult { t_nanos }
            | Self::Overflow { t_nanos, .. }
            | Self::MagDisturbed { t_nanos, .. }
            | Self::GyroSaturated { t_nanos }
            | Self::Gated { t_nanos, .. } => Some(t_nanos),
        }
    }
}

impl core::fmt::Display for Rejection {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite(k) => write!(f, "{k} sample has a non-finite value or a negative MSE"),
            Self::NotNewer { sensor, t_nanos, last_nanos } => write!(
                f,
                "{sensor} sample at {} s is not newer than the previous one at {} s",
                Secs(*t_nanos),
                Secs(*last_nanos)
            ),
            Self::BeforeEstimatorTime { t_nanos, state_nanos } => write!(
                f,
                "IMU sample at {} s is older than the estimator's time {} s",
                Secs(*t_nanos),
                Secs(*state_nanos)
            ),
            Self::Late { sensor, t_nanos, state_nanos } => write!(
                f,
                "{sensor} sample at {} s arrived after the estimator had reached {} s (late by more than the latency tolerance)",
                Secs(*t_nanos),
                Secs(*state_nanos)
            ),
            Self::WheelSpeed { t_nanos, speed_m_per_s, limit_m_per_s } => write!(
                f,
                "odometry sample at {} s implies a wheel speed of {speed_m_per_s:.3e} m/s, above the limit {limit_m_per_s} m/s (an encoder glitch?)",
                Secs(*t_nanos)
            ),
            Self::TimeJump { sensor, t_nanos, state_nanos } => write!(
                f,
                "{sensor} sample at {} s is {:.3e} s ahead of the estimator's time {} s (a clock jump?)",
                Secs(*t_nanos),
                (*t_nanos - *state_nanos) as Real * 1e-9,
                Secs(*state_nanos)
            ),
            Self::FixOutOfBounds { t_nanos } => {
                write!(f, "landmark fix at {} s lies outside the plausible world", Secs(*t_nanos))
            }
            Self::NoFix { t_nanos, reason: Some(e) } => {
                write!(f, "mark sighting at {} s gives no fix: {e}", Secs(*t_nanos))
            }
            Self::NoFix { t_nanos, reason: None } => {
                write!(f, "mark sighting at {} s gives no fix: no camera model is configured", Secs(*t_nanos))
            }
            Self::NonFiniteResult { t_nanos } => write!(
                f,
                "the step at {} s would have made the estimate non-finite; the estimator kept its state",
                Secs(*t_nanos)
            ),
            Self::MagDisturbed { t_nanos, norm_ut, expected_ut, dip_rad } => write!(
                f,
                "magnetometer sample at {} s: the field is disturbed (|B| = {norm_ut:.1} µT against {expected_ut:.1} µT, dip {:.1}°); not used",
                Secs(*t_nanos),
                dip_rad.to_degrees()
            ),
            Self::GyroSaturated { t_nanos } => write!(
                f,
                "gyro sample at {} s is at the end of the gyro's range (saturated); the step goes on without it",
                Secs(*t_nanos)
            ),
            Self::Gated { sensor: SensorKind::Landmarks, t_nanos } => write!(
                f,
                "landmark fix at {} s gated: it disagrees with the estimate beyond both uncertainties",
                Secs(*t_nanos)
            ),
            Self::Gated { sensor, t_nanos } => write!(
                f,
                "{sensor} sample at {} s gated: it disagrees with the estimate beyond both uncertainties",
                Secs(*t_nanos)
            ),
            Self::Overflow { sensor, t_nanos } => write!(
                f,
                "{sensor} sample at {} s dropped: more than {PENDING_LEN} waited for one step",
                Secs(*t_nanos)
            ),
        }
    }
}

impl core::error::Error for Rejection {}

/// A stamp in integer nanoseconds shown as exact decimal seconds, trailing zeros dropped
/// (`990000000` → `0.99`, `-1500000000` → `-1.5`, `3000000000` → `3.0`), for messages a person
/// reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Secs(pub i64);

impl core::fmt::Display for Secs {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let a = self.0.unsigned_abs();
        let (whole, mut frac) = (a / 1_000_000_000, a % 1_000_000_000);
        let mut digits = 9;
        while digits > 1 && frac % 10 == 0 {
            frac /= 10;
            digits -= 1;
        }
        let sign = if self.0 < 0 { "-" } else { "" };
        write!(f, "{sign}{whole}.{frac:0digits$}")
    }
}

/// Which of its steps' outputs a [`Stream`] gives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Outputs {
    /// One per stamp (the default): a stamp can see more than one step (an odometry sample
    /// that arrives before the IMU sample of the same instant makes a step of its own, the IMU
    /// sample then refines it with `dt = 0`; extra magnetometer samples or fixes step with
    /// `dt = 0`). The stream holds a stamp's output until a step of a later stamp, or
    /// [`Stream::release`] or [`Stream::flush`], and gives the last one, with the sensors of all
    /// of the stamp's steps: the estimate of that instant.
    #[default]
    PerStamp,
    /// Every step's output as soon as it is computed, at times several per stamp (a live
    /// consumer that cannot wait for the next stamp).
    PerStep,
}

/// Settings of a [`Stream`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamParams {
    /// The sensors to fuse. Default: all.
    pub sensors: SensorSet,
    /// Averaging window N of Eqs. (61)–(63) (odometry samples). Default 3 (0.15 s at 20 Hz;
    /// choose N·Δt_odo ≈ 0.1–0.2 s).
    pub speed_window: usize,
    /// Odometry silent for longer than this is failed (s). Default 0.25.
    pub odometry_timeout_secs: Real,
    /// An IMU silent for longer than this is failed, and odometry drives the steps (s).
    /// Default 0.25.
    pub imu_timeout_secs: Real,
    /// A known gyro bias subtracted from every gyro sample (rad/s). Default 0.
    pub gyro_bias_rad_per_s: Vector3<Real>,
    /// If > 0: the robot is at rest for this long from its first gyro sample (s), and the mean
    /// gyro reading over that time is its bias (on top of [`Self::gyro_bias_rad_per_s`]). The
    /// running mean so far is subtracted meanwhile, so the estimate is causal. A window in
    /// which the robot moved is refused ([`RestRefusal`], [`Stream::rest_refusal`]): from then
    /// on only the known bias is subtracted. Default 0 (off).
    pub gyro_rest_calibration_secs: Real,
    /// How long IMU steps wait for a late odometry sample (s): up to this, odometry that
    /// arrives after the IMU samples of its time is still used; later, it is rejected as late.
    /// Default 0.25; at most [`IMU_QUEUE_LEN`] IMU samples wait.
    pub odometry_latency_secs: Real,
    /// A wheel faster than this is an encoder glitch (m/s). Default 20.
    pub max_wheel_speed_m_per_s: Real,
    /// A landmark fix farther than this from the origin along x or y is implausible (m).
    /// Default 10⁷ (10 000 km).
    pub max_abs_position_m: Real,
    /// A sample stamped more than this ahead of the estimator's time is a clock jump (s).
    /// Default 3600.
    pub max_time_jump_secs: Real,
    /// Correlation time τ of the wheels' relative error (slip) (s): over a long run the error
    /// of the travelled distance grows as if each odometry sample of length Δt_odo had an
    /// independent error `δ·√(max(Δt_odo, 2τ)/Δt_odo)`. Default 0 (independent samples).
    pub odometry_error_correlation_secs: Real,
    /// A magnetometer sample whose magnitude differs from the field's by more than this share
    /// of it, or whose dip (with the current roll and pitch) differs from the inclination by
    /// more than this many radians, is taken as a disturbed field and not used. Default 0.2
    /// (with a field of 49 µT and 2 µT of noise per axis, five standard deviations of either).
    pub mag_disturbance_tolerance: Real,
    /// The gyro's full scale (rad/s): a sample with an axis at 99.5 % of it or beyond is
    /// saturated, and the step goes on without the gyro (heading from odometry). Default ∞.
    pub gyro_range_rad_per_s: Real,
    /// The camera that turns [`Measurement::Sighting`]s into fixes. Default `None`: sightings
    /// are rejected.
    pub camera: Option<PinholeCamera>,
    /// Turn sightings into fixes as if the robot were level (roll and pitch 0): the paper's
    /// vertical-camera assumption, for comparison. Default false.
    pub assume_level_camera: bool,
    /// One output per stamp, or one per step. Default [`Outputs::PerStamp`].
    pub outputs: Outputs,
    /// After this many samples in a row rejected for their stamps alone (ahead of the
    /// estimator by a clock jump, or at least [`CLOCK_RESET_MIN_SECS`] behind its time or their
    /// sensor's last sample), with stamps within [`Self::max_time_jump_secs`] of one another,
    /// the stream restarts on their clock ([`Outcome::ClockRestarted`],
    /// [`Stream::clock_restarts`]), once the run holds a sample of every sensor heard in the
    /// last [`CLOCK_RESET_MIN_SECS`] of the old clock; one accepted sample in between ends the
    /// run.
    /// 0: never. Default 10 (at 200 Hz about 0.05 s of samples lost; a single glitched stamp
    /// does not move the clock).
    pub clock_restart_samples: u32,
}

impl Default for StreamParams {
    fn default() -> Self {
        Self {
            sensors: SensorSet::ALL,
            speed_window: 3,
            odometry_timeout_secs: 0.25,
            imu_timeout_secs: 0.25,
            gyro_bias_rad_per_s: Vector3::zeros(),
            gyro_rest_calibration_secs: 0.0,
            odometry_latency_secs: 0.25,
            max_wheel_speed_m_per_s: 20.0,
            max_abs_position_m: 1e7,
            max_time_jump_secs: 3600.0,
            odometry_error_correlation_secs: 0.0,
            mag_disturbance_tolerance: 0.2,
            gyro_range_rad_per_s: Real::INFINITY,
            camera: None,
            assume_level_camera: false,
            outputs: Outputs::PerStamp,
            clock_restart_samples: 10,
        }
    }
}

/// A sample stamped at least this far behind its sensor's last one or the estimator's time
/// counts towards a restart of the clock ([`StreamParams::clock_restart_samples`]); closer, it is
/// a repeated, late or reordered sample (s).
pub const CLOCK_RESET_MIN_SECS: Real = 1.0;

/// Magnetometer samples averaged for the field's magnitude when it is not configured.
pub const MAG_LEARN_SAMPLES: u32 = 20;

/// How many IMU samples may wait for the odometer at most (at 200 Hz: 0.64 s); the wait itself
/// is [`StreamParams::odometry_latency_secs`].
pub const IMU_QUEUE_LEN: usize = 128;

/// How many magnetometer samples, and how many landmark fixes, may wait for one step.
pub const PENDING_LEN: usize = 8;

/// A small FIFO of stamped samples (no allocation).
#[derive(Clone, Copy, Debug)]
struct Pending<T: Copy> {
    items: [Option<(i64, T)>; PENDING_LEN],
    len: usize,
}

impl<T: Copy> Pending<T> {
    const EMPTY: Self = Self { items: [None; PENDING_LEN], len: 0 };

    /// Append; returns the stamp of the oldest sample if it had to be dropped.
    fn push(&mut self, t_nanos: i64, v: T) -> Option<i64> {
        let mut dropped = None;
        if self.len == PENDING_LEN {
            dropped = self.items[0].map(|(t, _)| t);
            self.items.copy_within(1.., 0);
            self.len -= 1;
        }
        self.items[self.len] = Some((t_nanos, v));
        self.len += 1;
        dropped
    }

    /// Take the oldest sample stamped at or before `t_nanos`.
    fn pop_due(&mut self, t_nanos: i64) -> Option<(i64, T)> {
        let first = self.items[0].filter(|(t, _)| *t <= t_nanos)?;
        self.items.copy_within(1.., 0);
        self.items[PENDING_LEN - 1] = None;
        self.len -= 1;
        Some(first)
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct ImuSample {
    t_nanos: i64,
    gyro: Option<Vector3<Real>>,
    accel: Option<Vector3<Real>>,
}

#[derive(Clone, Copy, Debug)]
struct OdoSample {
    t_nanos: i64,
    left_m: Real,
    right_m: Real,
}

const NANOS: Real = 1e9;

fn secs(d_nanos: i64) -> Real {
    d_nanos as Real / NANOS
}

#[expect(clippy::cast_possible_truncation, reason = "ages of samples, far inside i64 ns")]
fn secs_to_nanos(s: Real) -> i64 {
    crate::math::round(s * NANOS) as i64
}

/// Turns stamped measurements into estimator steps (see the module docs). No allocation.
#[derive(Clone, Debug)]
pub struct Stream<E> {
    estimator: E,
    params: StreamParams,
    own: OwnMotion,
    t_state: Option<i64>,
    last: [Option<i64>; SensorKind::COUNT],
    odo_prev: Option<OdoSample>,
    odo_last: Option<OdoSample>,
    odo_used: (Real, Real),
    queue: [ImuSample; IMU_QUEUE_LEN],
    q_head: usize,
    q_len: usize,
    imu_last: Option<i64>,
    gyro_prev: Option<(i64, Vector3<Real>)>,
    /// Rest calibration: first gyro stamp, sum and count of the samples in the window.
    gyro_rest: Option<(i64, Vector3<Real>, u32)>,
    /// The sum of the squares of the same samples, whether the window was judged, and why it
    /// was refused.
    gyro_rest_sq: Vector3<Real>,
    gyro_rest_judged: bool,
    rest_refusal: Option<RestRefusal>,
    /// The wheels' distances at the first odometry sample of the rest window.
    rest_wheels0: Option<(Real, Real)>,
    pending_mag: Pending<Vector3<Real>>,
    pending_landmark: Pending<LandmarkFix>,
    /// An odometry sample rejected as a jump, kept to tell a glitch from a counter reset.
    odo_jumped: Option<OdoSample>,
    /// The stamp of a step refused because its result was not finite, since the last push.
    refused: Option<i64>,
    /// The field magnitude being learned: sum and count of the first samples' norms.
    mag_learn: (Real, u32),
    /// Samples gated by the estimator since the last push (stamps of mag, landmark, accel).
    gated: (Option<i64>, Option<i64>, Option<i64>),
    /// Per sensor (in [`SensorKind::ALL`]'s order): samples used, gated, rejected.
    counts: [SensorCounts; SensorKind::COUNT],
    /// The output of the latest stamp, held until a later stamp ([`Outputs::PerStamp`]).
    held: Option<StepOutput>,
    /// The samples rejected in a row for their stamps alone: the latest stamp, how many, and
    /// of which sensors.
    off_clock: Option<(i64, u32, SensorSet)>,
    /// How many times the clock was restarted, and the last restart.
    restarts: (u64, Option<ClockRestart>),
}

/// Why a rest calibration ([`StreamParams::gyro_rest_calibration_secs`]) was refused: the robot
/// was not at rest in its window, so the mean gyro reading there is a turn, not a bias (a robot
/// that drove off at once learned a bias of 0.88 rad/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RestRefusal {
    /// A gyro axis (0–2) spread by more than [`REST_SPREAD_RMS`] times the gyro's RMS (rad/s).
    Spread {
        /// The axis.
        axis: usize,
        /// Its standard deviation in the window (rad/s).
        spread_rad_per_s: Real,
    },
    /// No odometry sample in the window (no wheels to say the robot stood still), and the mean
    /// reading of an axis beyond [`REST_TURN_RAD_PER_S`]: a steady turn (rad/s).
    Turning {
        /// The axis.
        axis: usize,
        /// Its mean in the window (rad/s).
        mean_rad_per_s: Real,
    },
    /// The wheels moved more than [`REST_WHEEL_TRAVEL_M`] from where they were at the window's
    /// first odometry sample, at the odometry sample stamped `t_nanos`.
    WheelsMoved {
        /// The stamp (ns).
        t_nanos: i64,
    },
}

/// How many times the gyro's RMS an axis may spread in a rest window: at rest the spread is
/// the noise, about the RMS.
pub const REST_SPREAD_RMS: Real = 4.0;

/// Without odometry in the window, the largest mean gyro reading taken for a bias (rad/s):
/// 29 °/s, several times any MEMS gyro's turn-on bias (which the calibration is for).
pub const REST_TURN_RAD_PER_S: Real = 0.5;

/// The samples of a rest window from which on it is judged as they come.
const REST_JUDGED_FROM: u32 = 20;

/// The wheels' travel from the window's first odometry sample beyond which the robot moved
/// (m, both wheels' together): more than a tick of any encoder's jitter, less than any drive
/// off. (A steady turn on still wheels, with a gyro that does not spread, cannot be told from a
/// bias: a large bias is what the calibration is for.)
pub const REST_WHEEL_TRAVEL_M: Real = 0.01;

/// A restart of the stream's clock ([`Outcome::ClockRestarted`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ClockRestart {
    /// The estimator's time on the old clock (ns), after the steps that waited on it.
    pub from_nanos: Option<i64>,
    /// The stamp of the first sample of the new clock (ns).
    pub to_nanos: i64,
    /// The samples of the run before it, rejected (at least
    /// [`StreamParams::clock_restart_samples`] − 1; more while a sensor heard in the old
    /// clock's last second had not yet sent one).
    pub rejected_before: u32,
}

/// What became of one sensor's samples, and how well the estimate predicted them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorCounts {
    /// Accepted by the stream (and, for the magnetometer and landmarks, fused).
    pub used: u64,
    /// Not fused: disturbed, saturated, or gated by the estimator.
    pub gated: u64,
    /// Rejected by the stream (a [`Rejection`] other than the above).
    pub rejected: u64,
    /// The sum of the NIS of the samples the estimator tested ([`crate::estimator::Nis`]).
    pub nis_sum: Real,
    /// How many samples the estimator tested.
    pub nis_count: u64,
    /// The degrees of freedom of their NIS (0 when none was tested).
    pub nis_dof: u8,
}

impl SensorCounts {
    /// The mean NIS of the tested samples, if there were any: about [`Self::nis_dof`] when the
    /// estimator's MSEs are honest.
    pub fn mean_nis(&self) -> Option<Real> {
        #[expect(clippy::cast_precision_loss, reason = "a count of samples, far below 2^52")]
        (self.nis_count > 0).then(|| self.nis_sum / self.nis_count as Real)
    }
}

impl<E: Estimator> Stream<E> {
    /// A stream feeding `estimator`.
    pub fn new(estimator: E, params: StreamParams) -> Self {
        Self {
            own: OwnMotion::new(params.speed_window, estimator.robot().odometry.axle_width_m),
            estimator,
            params,
            t_state: None,
            last: [None; SensorKind::COUNT],
            odo_prev: None,
            odo_last: None,
            odo_used: (0.0, 0.0),
            queue: [ImuSample::default(); IMU_QUEUE_LEN],
            q_head: 0,
            q_len: 0,
            imu_last: None,
            gyro_prev: None,
            gyro_rest: None,
            gyro_rest_sq: Vector3::zeros(),
            gyro_rest_judged: false,
            rest_refusal: None,
            rest_wheels0: None,
            pending_mag: Pending::EMPTY,
            pending_landmark: Pending::EMPTY,
            odo_jumped: None,
            refused: None,
            mag_learn: (0.0, 0),
            gated: (None, None, None),
            counts: [SensorCounts::default(); SensorKind::COUNT],
            held: None,
            off_clock: None,
            restarts: (0, None),
        }
    }

    /// Per sensor, in the order of [`SensorKind::ALL`]: how many samples were used, gated and
    /// rejected so far.
    pub fn counts(&self) -> [SensorCounts; SensorKind::COUNT] {
        self.counts
    }

    /// How many times the stream restarted on a new clock, and the last restart. Each restart
    /// is also the [`Outcome::ClockRestarted`] of its push, unless that push is rejected for
    /// another reason (the sample that completed the run fails a check of its own, or a step
    /// that waited is refused or gated).
    pub fn clock_restarts(&self) -> (u64, Option<ClockRestart>) {
        self.restarts
    }

    /// The estimator.
    pub fn estimator(&self) -> &E {
        &self.estimator
    }

    /// The estimator's current pose.
    pub fn pose(&self) -> PoseMse {
        self.estimator.pose()
    }

    /// Replace the estimator's pose and its MSEs ([`Estimator::set_pose`]): a reset or a
    /// relocalisation between two measurements. The stream's own state (the odometry's
    /// reference, the queued samples, the counts) stays: the next odometry increment moves the
    /// new pose.
    pub fn set_pose(&mut self, pose: PoseMse) {
        self.estimator.set_pose(pose);
    }

    /// The time of the estimator's state (ns), once it has one.
    pub fn time_nanos(&self) -> Option<i64> {
        self.t_state
    }

    /// Feed one measurement stamped `t_nanos`; `on_step` receives every step it completes
    /// (none, one, or several queued IMU steps at once). A measurement of a switched-off sensor
    /// is [`Outcome::SwitchedOff`], not an error.
    ///
    /// # Errors
    /// A [`Rejection`] when the measurement is not used; the state is then unchanged.
    pub fn push(
        &mut self,
        t_nanos: i64,
        m: &Measurement,
        on_step: impl FnMut(&StepOutput),
    ) -> Result<Outcome, Rejection> {
        let mut part = None;
        let Some(m) = self.filter(m, &mut part) else {
            return Ok(Outcome::SwitchedOff);
        };
        let kind = m.kind().index();
        let r = self.push_inner(t_nanos, m, on_step);
        let c = &mut self.counts[kind];
        match r {
            Ok(_) => {
                c.used += 1;
                if self.off_clock.is_some() {
                    self.off_clock = None;
                }
            }
            Err(Rejection::MagDisturbed { .. } | Rejection::GyroSaturated { .. }) => c.gated += 1,
            Err(_) => c.rejected += 1,
        }
        // Samples an estimator gated in the steps this push completed (they were counted as
        // used when they arrived).
        if self.gated == (None, None, None) {
            return r;
        }
        let (gm, gl, ga) = (self.gated.0.take(), self.gated.1.take(), self.gated.2.take());
        for (g, k) in [(gm, SensorKind::Mag), (gl, SensorKind::Landmarks), (ga, SensorKind::Accel)] {
            if g.is_some() {
                let c = &mut self.counts[k.index()];
                c.used = c.used.saturating_sub(1);
                c.gated += 1;
            }
        }
        let gated = [(gl, SensorKind::Landmarks), (gm, SensorKind::Mag), (ga, SensorKind::Accel)]
            .into_iter()
            .find_map(|(g, sensor)| g.map(|t_nanos| Rejection::Gated { sensor, t_nanos }));
        match (r, gated) {
            (Err(e), _) => Err(e),
            // A restart is then told by `clock_restarts` only.
            (Ok(_), Some(g)) => Err(g),
            (Ok(o), None) => Ok(o),
        }
    }

    /// Whether rejection `e` of the sample stamped `t_nanos` completes a run of
    /// [`StreamParams::clock_restart_samples`] rejected for their stamps alone (and counts it).
    fn restarts_clock(&mut self, t_nanos: i64, kind: SensorKind, e: &Rejection) -> bool {
        let n = self.params.clock_restart_samples;
        // Behind the clock by less than a second: a repeated, late or reordered sample.
        let behind = |by: i64| secs(by) >= CLOCK_RESET_MIN_SECS;
        let off = match *e {
            Rejection::TimeJump { .. } => true,
            Rejection::BeforeEstimatorTime { t_nanos, state_nanos } => behind(state_nanos - t_nanos),
            Rejection::NotNewer { t_nanos, last_nanos, .. } => behind(last_nanos - t_nanos),
            _ => false,
        };
        if n == 0 || !off {
            return false;
        }
        let agrees =
            |last: i64| secs(t_nanos.saturating_sub(last).saturating_abs()) <= self.params.max_time_jump_secs;
        let (count, kinds) = match self.off_clock {
            Some((last, k, kinds)) if agrees(last) => (k + 1, kinds.with(kind)),
            _ => (1, SensorSet::NONE.with(kind)),
        };
        self.off_clock = Some((t_nanos, count, kinds));
        // Every sensor heard in the last second of the old clock must have moved: one sensor
        // whose clock alone went back (an IMU ten times as fast as the odometer sends ten
        // samples between two odometry samples) stays rejected, the others fuse on.
        let heard = |k: &SensorKind| {
            self.last[k.index()]
                .is_some_and(|l| self.t_state.is_none_or(|ts| secs(ts - l) <= CLOCK_RESET_MIN_SECS))
        };
        count >= n && SensorKind::ALL.iter().filter(|k| heard(k)).all(|&k| kinds.contains(k))
    }

    /// Restart the stream's time for a new clock whose first sample is stamped `t_nanos`: the
    /// IMU steps that waited are stepped on the old clock and the held output given; the
    /// samples waiting for a step of the old clock are dropped (counted as rejected); the
    /// odometer's reference, the gyro's previous sample and the sensors' last stamps are
    /// forgotten, as at the start. The estimate, the learned biases and the counts stay; a rest
    /// calibration still running goes on for the rest of its window. Returns the estimator's
    /// time on the old clock, after those steps.
    fn restart_clock(&mut self, t_nanos: i64, on_step: &mut impl FnMut(&StepOutput)) -> Option<i64> {
        while let Some(s) = self.pop() {
            let wheels = self.wheels_to(s.t_nanos);
            self.emit(s.t_nanos, wheels, s.gyro, s.accel, on_step);
        }
        self.release(&mut *on_step);
        let from = self.t_state;
        for (n, kind) in
            [(self.pending_mag.len, SensorKind::Mag), (self.pending_landmark.len, SensorKind::Landmarks)]
        {
            let c = &mut self.counts[kind.index()];
            let n = u64::try_from(n).unwrap_or(u64::MAX);
            c.used = c.used.saturating_sub(n);
            c.rejected += n;
        }
        self.pending_mag = Pending::EMPTY;
        self.pending_landmark = Pending::EMPTY;
        if let (Some((t0, _, _)), Some(old)) = (&mut self.gyro_rest, self.t_state) {
            *t0 = t0.saturating_add(t_nanos.saturating_sub(old));
        }
        self.t_state = None;
        self.last = [None; SensorKind::COUNT];
        self.odo_prev = None;
        self.odo_last = None;
        self.odo_jumped = None;
        self.imu_last = None;
        self.gyro_prev = None;
        self.own.reset();
        self.off_clock = None;
        self.estimator.restart_clock();
        from
    }

    fn push_inner(
        &mut self,
        t_nanos: i64,
        m: &Measurement,
        mut on_step: impl FnMut(&StepOutput),
    ) -> Result<Outcome, Rejection> {
        let fix;
        let m = if let Measurement::Sighting { mark, detection } = m {
            fix = Measurement::Landmark(self.sighting_fix(t_nanos, mark, detection)?);
            &fix
        } else {
            m
        };
        let kind = m.kind();
        if !m.is_finite() {
            return Err(Rejection::NonFinite(kind));
        }
        let slot = kind.index();
        let mut outcome = Outcome::Accepted;
        if let Err(e) = self.on_the_clock(t_nanos, m) {
            outcome = self.restart_or(e, t_nanos, kind, &mut on_step)?;
        }
        match *m {
            Measurement::Odometry { left_m, right_m } => {
                let s = OdoSample { t_nanos, left_m, right_m };
                if let Some(r) = self.implausible_odometry(s) {
                    return Err(r);
                }
                self.last[slot] = Some(t_nanos);
                self.on_odometry(s, &mut on_step);
            }
            Measurement::Imu { gyro_rad_per_s, accel_m_per_s2 } => {
                self.last[slot] = Some(t_nanos);
                let limit = 0.995 * self.params.gyro_range_rad_per_s;
                let saturated = limit.is_finite()
                    && gyro_rad_per_s.is_some_and(|w| w.x.abs().max(w.y.abs()).max(w.z.abs()) >= limit);
                let gyro = gyro_rad_per_s.filter(|_| !saturated);
                self.on_imu(ImuSample { t_nanos, gyro, accel: accel_m_per_s2 }, &mut on_step);
                if saturated {
                    return Err(Rejection::GyroSaturated { t_nanos });
                }
            }
            Measurement::Mag { field_ut } => {
                self.last[slot] = Some(t_nanos);
                if let Some(r) =
                    self.disturbed(t_nanos, &field_ut).filter(|_| self.estimator.screens_magnetometer())
                {
                    return Err(r);
                }
                if let Some(t) = self.pending_mag.push(t_nanos, field_ut) {
                    return Err(Rejection::Overflow { sensor: kind, t_nanos: t });
                }
            }
            // Turned into a fix above.
            Measurement::Sighting { .. } => return Err(Rejection::NoFix { t_nanos, reason: None }),
            Measurement::Landmark(fix) => {
                let bound = self.params.max_abs_position_m;
                if fix.x_m.abs() > bound || fix.y_m.abs() > bound {
                    return Err(Rejection::FixOutOfBounds { t_nanos });
                }
                self.last[slot] = Some(t_nanos);
                if let Some(t) = self.pending_landmark.push(t_nanos, fix) {
                    return Err(Rejection::Overflow { sensor: kind, t_nanos: t });
                }
            }
        }
        match self.refused.take() {
            Some(t) => Err(Rejection::NonFiniteResult { t_nanos: t }),
            None => Ok(outcome),
        }
    }

    /// Whether the stamp of `m` fits the clock: newer than its sensor's last sample, not more
    /// than [`StreamParams::max_time_jump_secs`] ahead of the estimator, and, for an IMU sample
    /// (or an odometry sample once the odometer has a reference), not behind it.
    #[inline]
    fn on_the_clock(&self, t_nanos: i64, m: &Measurement) -> Result<(), Rejection> {
        let kind = m.kind();
        if let Some(last) = self.last[kind.index()]
            && t_nanos <= last
        {
            return Err(Rejection::NotNewer { sensor: kind, t_nanos, last_nanos: last });
        }
        if let Some(ts) = self.t_state {
            if secs(t_nanos.saturating_sub(ts)) > self.params.max_time_jump_secs {
                return Err(Rejection::TimeJump { sensor: kind, t_nanos, state_nanos: ts });
            }
            match m {
                Measurement::Imu { .. } if t_nanos < ts => {
                    return Err(Rejection::BeforeEstimatorTime { t_nanos, state_nanos: ts });
                }
                Measurement::Odometry { .. } if t_nanos < ts && self.odo_last.is_some() => {
                    return Err(Rejection::Late { sensor: kind, t_nanos, state_nanos: ts });
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The rejection `e` of a sample stamped `t_nanos` off the clock, or, if it completes the
    /// run of [`StreamParams::clock_restart_samples`], the stream restarted on its clock.
    #[cold]
    #[inline(never)]
    fn restart_or(
        &mut self,
        e: Rejection,
        t_nanos: i64,
        kind: SensorKind,
        on_step: &mut impl FnMut(&StepOutput),
    ) -> Result<Outcome, Rejection> {
        if !self.restarts_clock(t_nanos, kind, &e) {
            return Err(e);
        }
        let rejected_before = self.off_clock.map_or(0, |(_, n, _)| n.saturating_sub(1));
        let from_nanos = self.restart_clock(t_nanos, on_step);
        let restart = ClockRestart { from_nanos, to_nanos: t_nanos, rejected_before };
        self.restarts = (self.restarts.0 + 1, Some(restart));
        Ok(Outcome::ClockRestarted(restart))
    }

    /// A rejection if magnetometer sample `b` is not of the Earth field: its magnitude far from
    /// the configured (or learned) one, or its dip, with the estimator's roll and pitch, far
    /// from the inclination.
    fn disturbed(&mut self, t_nanos: i64, b: &Vector3<Real>) -> Option<Rejection> {
        let n = b.norm();
        let tol = self.params.mag_disturbance_tolerance;
        let field = self.estimator.robot().mag;
        let expected = if let Some(f) = field.field_ut {
            f
        } else if self.mag_learn.1 < MAG_LEARN_SAMPLES {
            self.mag_learn = (self.mag_learn.0 + n, self.mag_learn.1 + 1);
            return None;
        } else {
            self.mag_learn.0 / crate::math::real_of_u32(self.mag_learn.1)
        };
        let a = self.estimator.pose().attitude;
        let dip = crate::mag::dip_sc(b, sin_cos(a.roll_rad), sin_cos(a.pitch_rad));
        let bad_norm = (n - expected).abs() > tol * expected;
        let bad_dip = field.inclination_rad.is_some_and(|i| (dip - i).abs() > tol);
        (bad_norm || bad_dip).then_some(Rejection::MagDisturbed {
            t_nanos,
            norm_ut: n,
            expected_ut: expected,
            dip_rad: dip,
        })
    }

    /// A rejection if odometry sample `s` moves a wheel faster than the limit since the last
    /// accepted sample; a sample that agrees with an earlier jumped one (a counter reset) is
    /// accepted and becomes the new reference.
    fn implausible_odometry(&mut self, s: OdoSample) -> Option<Rejection> {
        let speed = |a: OdoSample| {
            let dt = secs(s.t_nanos - a.t_nanos).max(1e-9);
            (s.left_m - a.left_m).abs().max((s.right_m - a.right_m).abs()) / dt
        };
        let limit = self.params.max_wheel_speed_m_per_s;
        let last = self.odo_last?;
        let v = speed(last);
        if v <= limit {
            self.odo_jumped = None;
            return None;
        }
        if let Some(j) = self.odo_jumped.replace(s)
            && speed(j) <= limit
        {
            // Two samples that agree with each other and not with the past: the counter was
            // reset (or the sensor restarted). Start again from here, as after a failure.
            self.odo_jumped = None;
            self.odo_last = None;
            return None;
        }
        Some(Rejection::WheelSpeed { t_nanos: s.t_nanos, speed_m_per_s: v, limit_m_per_s: limit })
    }

    /// Emit the IMU steps still waiting for the odometer (at the end of a log).
    pub fn flush(&mut self, mut on_step: impl FnMut(&StepOutput)) {
        while let Some(s) = self.pop() {
            let wheels = self.wheels_to(s.t_nanos);
            self.emit(s.t_nanos, wheels, s.gyro, s.accel, &mut on_step);
        }
        self.release(on_step);
    }

    /// Give the output held for the latest stamp ([`Outputs::PerStamp`]) now, for a consumer
    /// that knows no more samples of that stamp will come (at the end of its input, or when its
    /// input is idle). A later step at the same stamp then gives a second output for it.
    pub fn release(&mut self, mut on_step: impl FnMut(&StepOutput)) {
        if let Some(o) = self.held.take() {
            on_step(&o);
        }
    }

    /// The fix of a mark sighting with the estimator's current roll, pitch and height.
    fn sighting_fix(
        &self,
        t_nanos: i64,
        mark: &Mark,
        det: &ImageDetection,
    ) -> Result<LandmarkFix, Rejection> {
        let cam = self.params.camera.ok_or(Rejection::NoFix { t_nanos, reason: None })?;
        let pose = self.estimator.pose();
        let tilt = if self.params.assume_level_camera {
            Tilt { z_m: pose.position_m.z, ..Tilt::default() }
        } else {
            Tilt {
                roll_rad: pose.attitude.roll_rad,
                pitch_rad: pose.attitude.pitch_rad,
                mse_roll_rad2: pose.mse_attitude_rad2.roll_rad,
                mse_pitch_rad2: pose.mse_attitude_rad2.pitch_rad,
                z_m: pose.position_m.z,
            }
        };
        cam.fix(det, mark, &tilt).map_err(|e| match e {
            LandmarkError::NonFinite => Rejection::NonFinite(SensorKind::Landmarks),
            e => Rejection::NoFix { t_nanos, reason: Some(e) },
        })
    }

    /// The measurement without the parts whose sensor is off; `None` if nothing is left.
    /// The measurement as it is when every part of it is on (no copy: the common case), else
    /// the part that is on, written to `part`; `None` if nothing is left.
    fn filter<'a>(&self, m: &'a Measurement, part: &'a mut Option<Measurement>) -> Option<&'a Measurement> {
        if self.params.sensors == SensorSet::ALL {
            // Every sensor on: only an IMU sample with neither part has nothing in it.
            return (!matches!(m, Measurement::Imu { gyro_rad_per_s: None, accel_m_per_s2: None }))
                .then_some(m);
        }
        let on = |k| self.params.sensors.contains(k);
        match *m {
            Measurement::Imu { gyro_rad_per_s, accel_m_per_s2 } => {
                let g = gyro_rad_per_s.filter(|_| on(SensorKind::Gyro));
                let a = accel_m_per_s2.filter(|_| on(SensorKind::Accel));
                if g.is_none() && a.is_none() {
                    None
                } else if g.is_some() == gyro_rad_per_s.is_some() && a.is_some() == accel_m_per_s2.is_some() {
                    Some(m)
                } else {
                    Some(&*part.insert(Measurement::Imu { gyro_rad_per_s: g, accel_m_per_s2: a }))
                }
            }
            _ => on(m.kind()).then_some(m),
        }
    }

    fn imu_alive_at(&self, t_nanos: i64) -> bool {
        self.imu_last.is_some_and(|l| secs(t_nanos - l) <= self.params.imu_timeout_secs)
    }

    fn odometry_covers(&self, t_nanos: i64) -> bool {
        self.odo_last.is_some_and(|o| o.t_nanos >= t_nanos)
    }

    fn odometry_alive_at(&self, t_nanos: i64) -> bool {
        self.odo_last.is_some_and(|o| secs(t_nanos - o.t_nanos) <= self.params.odometry_timeout_secs)
    }

    fn on_odometry(&mut self, s: OdoSample, on_step: &mut impl FnMut(&StepOutput)) {
        let restart = match self.odo_last {
            None => true,
            Some(l) => secs(s.t_nanos - l.t_nanos) > self.params.odometry_timeout_secs,
        };
        self.odo_prev = if restart { None } else { self.odo_last };
        if self.gyro_rest.is_some() && !self.gyro_rest_judged {
            self.rest_wheels(s);
        }
        self.odo_last = Some(s);
        if restart {
            // The first sample, or the first after a failure: the new reference.
            self.odo_used = (s.left_m, s.right_m);
            self.own.reset();
        }
        self.own.push(secs(s.t_nanos), s.left_m, s.right_m);
        // Queued IMU steps the odometer now covers.
        while self.next_stamp().is_some_and(|t| t <= s.t_nanos)
            && let Some(q) = self.pop()
        {
            let wheels = self.wheels_to(q.t_nanos);
            self.emit(q.t_nanos, wheels, q.gyro, q.accel, on_step);
        }
        if !self.imu_alive_at(s.t_nanos) && self.t_state.is_none_or(|t| s.t_nanos > t) {
            let wheels = self.wheels_to(s.t_nanos);
            self.emit(s.t_nanos, wheels, None, None, on_step);
        }
    }

    /// The gyro bias to subtract at `t_nanos`, after learning from sample `w` (see
    /// [`StreamParams::gyro_rest_calibration_secs`]).
    fn gyro_bias(&mut self, t_nanos: i64, w: &Vector3<Real>) -> Vector3<Real> {
        if self.params.gyro_rest_calibration_secs <= 0.0 {
            return self.params.gyro_bias_rad_per_s;
        }
        self.rest_bias(t_nanos, w)
    }

    /// Refuse the rest window if the wheels moved in it (odometry sample `s`).
    #[cold]
    #[inline(never)]
    fn rest_wheels(&mut self, s: OdoSample) {
        let (Some((t0, _, _)), None) = (self.gyro_rest, self.rest_refusal) else { return };
        if secs(s.t_nanos - t0) > self.params.gyro_rest_calibration_secs {
            return;
        }
        let (l0, r0) = *self.rest_wheels0.get_or_insert((s.left_m, s.right_m));
        if (s.left_m - l0).abs() + (s.right_m - r0).abs() > REST_WHEEL_TRAVEL_M {
            self.rest_refusal = Some(RestRefusal::WheelsMoved { t_nanos: s.t_nanos });
        }
    }

    /// [`Self::gyro_bias`] with a rest calibration: learned, judged, or refused.
    #[inline(never)]
    fn rest_bias(&mut self, t_nanos: i64, w: &Vector3<Real>) -> Vector3<Real> {
        let fixed = self.params.gyro_bias_rad_per_s;
        let (t0, sum, n) = self.gyro_rest.get_or_insert((t_nanos, Vector3::zeros(), 0));
        if secs(t_nanos - *t0) <= self.params.gyro_rest_calibration_secs {
            if self.rest_refusal.is_none() {
                let d = w - fixed;
                *sum += d;
                self.gyro_rest_sq += d.component_mul(&d);
                *n += 1;
                // Judged as the samples come (the running mean is subtracted meanwhile).
                if *n >= REST_JUDGED_FROM {
                    self.rest_refusal = self.judge_rest();
                }
            }
        } else if !self.gyro_rest_judged {
            self.gyro_rest_judged = true;
            if self.rest_refusal.is_none() {
                self.rest_refusal = self.judge_rest();
            }
        }
        if self.rest_refusal.is_some() {
            return fixed;
        }
        let (_, sum, n) = self.gyro_rest.unwrap_or_default();
        fixed + sum / crate::math::real_of_u32(n.max(1))
    }

    /// Whether the gyro says that the robot moved in the rest window (its samples so far).
    #[cold]
    fn judge_rest(&self) -> Option<RestRefusal> {
        let (_, sum, n) = self.gyro_rest?;
        if n < 2 {
            return None;
        }
        let k = crate::math::real_of_u32(n);
        let mean = sum / k;
        let rms = self.estimator.robot().gyro.rms_rad_per_s;
        let no_wheels = self.rest_wheels0.is_none();
        (0..3).find_map(|axis| {
            let var = ((self.gyro_rest_sq[axis] - k * mean[axis] * mean[axis]) / (k - 1.0)).max(0.0);
            let spread = crate::math::sqrt(var);
            if spread > REST_SPREAD_RMS * rms {
                Some(RestRefusal::Spread { axis, spread_rad_per_s: spread })
            } else if no_wheels && mean[axis].abs() > REST_TURN_RAD_PER_S {
                Some(RestRefusal::Turning { axis, mean_rad_per_s: mean[axis] })
            } else {
                None
            }
        })
    }

    /// Why the rest calibration was refused, if it was (only the known bias is subtracted from
    /// then on); a window still open (the input ended within it) is judged as it stands.
    pub fn rest_refusal(&self) -> Option<RestRefusal> {
        self.rest_refusal.or_else(|| if self.gyro_rest_judged { None } else { self.judge_rest() })
    }

    /// The learned gyro bias so far (rad/s), configured plus rest calibration (none if refused).
    pub fn gyro_bias_estimate(&self) -> Vector3<Real> {
        let learned = match (self.rest_refusal(), self.gyro_rest) {
            (None, Some((_, s, n))) => s / crate::math::real_of_u32(n.max(1)),
            _ => Vector3::zeros(),
        };
        self.params.gyro_bias_rad_per_s + learned
    }

    fn on_imu(&mut self, mut s: ImuSample, on_step: &mut impl FnMut(&StepOutput)) {
        self.imu_last = Some(s.t_nanos);
        if let Some(w) = s.gyro {
            s.gyro = Some(w - self.gyro_bias(s.t_nanos, &w));
        }
        if !self.params.sensors.contains(SensorKind::Odometry) || !self.odometry_alive_at(s.t_nanos) {
            // No odometer to wait for: release what waited for it, then step.
            while let Some(q) = self.pop() {
                let wheels = self.wheels_to(q.t_nanos);
                self.emit(q.t_nanos, wheels, q.gyro, q.accel, on_step);
            }
            self.emit(s.t_nanos, None, s.gyro, s.accel, on_step);
        } else if self.q_len == 0 && self.odometry_covers(s.t_nanos) {
            let wheels = self.wheels_to(s.t_nanos);
            self.emit(s.t_nanos, wheels, s.gyro, s.accel, on_step);
        } else {
            // Samples that waited longer than the latency tolerance step without the odometer
            // (it holds its last distance); a full queue releases its oldest too.
            let latency = self.params.odometry_latency_secs;
            while self
                .next_stamp()
                .is_some_and(|t| self.q_len == IMU_QUEUE_LEN || secs(s.t_nanos - t) > latency)
                && let Some(q) = self.pop()
            {
                let wheels = self.wheels_to(q.t_nanos);
                self.emit(q.t_nanos, wheels, q.gyro, q.accel, on_step);
            }
            self.queue[(self.q_head + self.q_len) % IMU_QUEUE_LEN] = s;
            self.q_len += 1;
        }
    }

    /// The stamp of the oldest queued IMU sample (the sample itself is not copied).
    fn next_stamp(&self) -> Option<i64> {
        (self.q_len > 0).then(|| self.queue[self.q_head].t_nanos)
    }

    fn pop(&mut self) -> Option<ImuSample> {
        if self.q_len == 0 {
            return None;
        }
        let s = self.queue[self.q_head];
        self.q_head = (self.q_head + 1) % IMU_QUEUE_LEN;
        self.q_len -= 1;
        Some(s)
    }

    /// The wheel increments from the state's time to `t_nanos`: cumulative distances
    /// interpolated linearly between the two latest odometry samples; beyond the latest, the rest
    /// up to it once, then `None` (the odometer has failed or not reached `t_nanos` in time).
    fn wheels_to(&mut self, t_nanos: i64) -> Option<WheelStep> {
        let last = self.odo_last?;
        if !self.params.sensors.contains(SensorKind::Odometry) {
            return None;
        }
        let (l, r) = match self.odo_prev {
            Some(p) if t_nanos < last.t_nanos && t_nanos > p.t_nanos => {
                let f = (t_nanos - p.t_nanos) as Real / (last.t_nanos - p.t_nanos) as Real;
                (p.left_m + f * (last.left_m - p.left_m), p.right_m + f * (last.right_m - p.right_m))
            }
            Some(p) if t_nanos <= p.t_nanos => (p.left_m, p.right_m),
            _ if t_nanos < last.t_nanos => return None,
            // Beyond the latest sample (the odometer is later than the steps may wait, or
            // failing), the motion up to it is applied once; after that the wheels' motion is
            // not known. Holding the latest distances would claim "not moved, not turned" with a
            // zero MSE, which overrides the gyro's heading; such steps go on without wheels
            // (and the position's uncertainty grows with the top speed).
            _ if t_nanos == last.t_nanos || (last.left_m, last.right_m) != self.odo_used => {
                (last.left_m, last.right_m)
            }
            _ => return None,
        };
        if t_nanos > last.t_nanos && !self.odometry_alive_at(t_nanos) {
            return None;
        }
        // The odometry sample period Δt_odo around this step, and the step's length.
        let period = self.odo_prev.map_or(0.0, |p| secs(last.t_nanos - p.t_nanos));
        let dt = self.t_state.map_or(0.0, |t| secs(t_nanos - t));
        let span = period.max(2.0 * self.params.odometry_error_correlation_secs);
        let mse_scale = if dt > 0.0 && span > 0.0 { span / dt } else { 1.0 };
        let step = WheelStep { ds_left_m: l - self.odo_used.0, ds_right_m: r - self.odo_used.1, mse_scale };
        self.odo_used = (l, r);
        Some(step)
    }

    fn emit(
        &mut self,
        t_nanos: i64,
        wheels: Option<WheelStep>,
        gyro: Option<Vector3<Real>>,
        accel: Option<Vector3<Real>>,
        on_step: &mut impl FnMut(&StepOutput),
    ) {
        let dt = self.t_state.map_or(0.0, |t| secs(t_nanos - t).max(0.0));
        // The body rate over the step: the trapezoid of the previous and this gyro sample (the
        // rectangle would err by ω̇·Δt²/2 per step), the sample alone after a gap.
        let gyro = gyro.map(|w| {
            let prev = self.gyro_prev.filter(|(tp, _)| secs(t_nanos - tp) <= self.params.imu_timeout_secs);
            self.gyro_prev = Some((t_nanos, w));
            prev.map_or(w, |(_, wp)| (wp + w) * 0.5)
        });
        let odometry_alive = self.odometry_alive_at(t_nanos);
        let own_accel = if odometry_alive { self.own.latest() } else { None };
        // The odometer is on but silent: the robot may have moved at up to its top speed.
        let position_noise_m2 = if self.params.sensors.contains(SensorKind::Odometry)
            && wheels.is_none()
            && self.odo_last.is_some()
        {
            let d = self.params.max_wheel_speed_m_per_s * dt;
            d * d
        } else {
            0.0
        };
        let mag = self.pending_mag.pop_due(t_nanos).map(|(tm, b)| (b, secs(t_nanos - tm)));
        let landmark = self.pending_landmark.pop_due(t_nanos).map(|(tl, f)| (f, secs(t_nanos - tl)));
        let input = StepInput {
            t_nanos,
            dt_secs: dt,
            wheels,
            gyro_rad_per_s: gyro,
            accel_m_per_s2: accel,
            own_accel,
            mag,
            landmark,
            position_noise_m2,
            odometry_in_set: self.params.sensors.contains(SensorKind::Odometry),
        };
        self.guarded_step(&input, on_step);
        // More magnetometer samples or fixes of this step: each fused in a step of dt = 0 at the
        // same stamp, aged by its own age.
        loop {
            let mag = self.pending_mag.pop_due(t_nanos).map(|(tm, b)| (b, secs(t_nanos - tm)));
            let landmark = self.pending_landmark.pop_due(t_nanos).map(|(tl, f)| (f, secs(t_nanos - tl)));
            if mag.is_none() && landmark.is_none() {
                break;
            }
            let input = StepInput {
                t_nanos,
                dt_secs: 0.0,
                own_accel,
                mag,
                landmark,
                odometry_in_set: self.params.sensors.contains(SensorKind::Odometry),
                ..StepInput::default()
            };
            self.guarded_step(&input, on_step);
        }
    }

    /// One estimator step; if it would make the estimate non-finite, the state from before it
    /// is kept and the step is reported through [`Self::push`]'s result.
    fn guarded_step(&mut self, input: &StepInput, on_step: &mut impl FnMut(&StepOutput)) {
        let Some(fused) = self.estimator.checked_step(input) else {
            self.refused = Some(input.t_nanos);
            return;
        };
        let inn = self.estimator.innovations();
        for (nis, kind) in [
            (inn.mag, SensorKind::Mag),
            (inn.landmarks, SensorKind::Landmarks),
            (inn.accel, SensorKind::Accel),
        ] {
            if let Some(n) = nis.filter(|n| n.value.is_finite()) {
                let c = &mut self.counts[kind.index()];
                c.nis_sum += n.value;
                c.nis_count += 1;
                c.nis_dof = n.dof;
            }
        }
        if input.mag.is_some() && !fused.contains(SensorKind::Mag) {
            self.gated.0 = Some(input.t_nanos - secs_to_nanos(input.mag.map_or(0.0, |m| m.1)));
        }
        if input.accel_m_per_s2.is_some() && !fused.contains(SensorKind::Accel) {
            self.gated.2 = Some(input.t_nanos);
        }
        if input.landmark.is_some() && !fused.contains(SensorKind::Landmarks) {
            self.gated.1 = Some(input.t_nanos - secs_to_nanos(input.landmark.map_or(0.0, |l| l.1)));
        }
        let pose = self.estimator.pose();
        self.t_state = Some(input.t_nanos.max(self.t_state.unwrap_or(i64::MIN)));
        let out = StepOutput { t_nanos: input.t_nanos, pose, fused };
        match (self.params.outputs, self.held) {
            (Outputs::PerStep, _) => on_step(&out),
            (Outputs::PerStamp, Some(h)) if h.t_nanos == out.t_nanos => {
                self.held = Some(StepOutput { fused: h.fused.union(fused), ..out });
            }
            (Outputs::PerStamp, h) => {
                if let Some(h) = h {
                    on_step(&h);
                }
                self.held = Some(out);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::string::ToString;

    use super::*;
    use crate::params::RobotParams;
    use crate::pose::Euler;

    /// An estimator that keeps the last input it was given (and fuses all of it).
    #[derive(Clone, Debug, Default)]
    struct LastInput {
        robot: RobotParams,
        last: Option<StepInput>,
        /// The largest wheel increment of any step (m).
        max_ds_m: Real,
        /// How many times the stream told it that the clock restarted.
        restarts: u32,
    }

    impl Estimator for LastInput {
        fn step(&mut self, input: &StepInput) -> SensorSet {
            self.last = Some(*input);
            if let Some(w) = input.wheels {
                self.max_ds_m = self.max_ds_m.max(w.ds_left_m.abs()).max(w.ds_right_m.abs());
            }
            crate::estimator::present(input)
        }
        fn set_pose(&mut self, _: PoseMse) {}
        fn restart_clock(&mut self) {
            self.restarts += 1;
        }
        fn pose(&self) -> PoseMse {
            let zero = Euler::default();
            PoseMse {
                position_m: Vector3::zeros(),
                attitude: zero,
                mse_position_m2: Vector3::zeros(),
                mse_attitude_rad2: zero,
            }
        }
        fn robot(&self) -> &RobotParams {
            &self.robot
        }
    }

    /// A rest window in which the robot moved is refused, and only the known bias subtracted
    /// from then on (a robot that drove off at once learned its turn as a bias of 0.88 rad/s):
    /// a gyro that spreads, wheels that move. At rest the mean is the bias, a large one too.
    #[test]
    fn a_rest_window_in_which_the_robot_moved_is_refused() {
        let run = |gyro: &dyn Fn(i64) -> Vector3<Real>, wheels: &dyn Fn(i64) -> Real| {
            let params = StreamParams { gyro_rest_calibration_secs: 1.0, ..StreamParams::default() };
            let mut s = Stream::new(LastInput::default(), params);
            for k in 0..400i64 {
                let tn = k * 5_000_000;
                if k % 10 == 0 {
                    let d = wheels(k);
                    s.push(tn, &Measurement::Odometry { left_m: d, right_m: d }, |_| ()).unwrap();
                }
                let imu = Measurement::Imu { gyro_rad_per_s: Some(gyro(k)), accel_m_per_s2: None };
                s.push(tn, &imu, |_| ()).unwrap();
            }
            let last = s.estimator().last.and_then(|i| i.gyro_rad_per_s).unwrap();
            (s.rest_refusal(), s.gyro_bias_estimate(), last)
        };
        let rms = RobotParams::default().gyro.rms_rad_per_s;
        // At rest: a bias of 0.01 rad/s on z and a noise of ±rms.
        let noise = |k: i64| if k % 2 == 0 { rms } else { -rms };
        let (r, b, _) = run(&|k| Vector3::new(0.0, 0.0, 0.01 + noise(k)), &|_| 0.0);
        assert_eq!(r, None);
        assert!((b.z - 0.01).abs() < 1e-4, "{b}");
        // Without wheels, a steady turn of 0.8 rad/s is not taken for a bias.
        let params = StreamParams { gyro_rest_calibration_secs: 1.0, ..StreamParams::default() };
        let mut s = Stream::new(LastInput::default(), params);
        for k in 0..400i64 {
            let imu =
                Measurement::Imu { gyro_rad_per_s: Some(Vector3::new(0.0, 0.0, 0.8)), accel_m_per_s2: None };
            s.push(k * 5_000_000, &imu, |_| ()).unwrap();
        }
        assert!(
            matches!(s.rest_refusal(), Some(RestRefusal::Turning { axis: 2, .. })),
            "{:?}",
            s.rest_refusal()
        );
        // A large bias (0.15 rad/s, a consumer MEMS gyro's) at rest is learned.
        let (r, b, _) = run(&|k| Vector3::new(0.0, 0.0, 0.15 + noise(k)), &|_| 0.0);
        assert_eq!(r, None);
        assert!((b.z - 0.15).abs() < 1e-4, "{b}");
        // Turning at 0.5 rad/s on wheels that roll: refused, and the rate then not biased.
        let (r, b, last) = run(&|_| Vector3::new(0.0, 0.0, 0.5), &|k| 0.002 * k as f64);
        assert!(matches!(r, Some(RestRefusal::WheelsMoved { .. })), "{r:?}");
        assert_eq!(b, Vector3::zeros());
        assert!((last.z - 0.5).abs() < 1e-12, "{last}");
        // A gyro that swings by ±0.05 rad/s (ten times its noise): refused.
        let (r, _, _) = run(&|k| Vector3::new(0.0, 0.0, if k % 2 == 0 { 0.05 } else { -0.05 }), &|_| 0.0);
        assert!(matches!(r, Some(RestRefusal::Spread { axis: 2, .. })), "{r:?}");
        // Wheels that creep by 0.5 mm per odometry sample (under a millimetre each, 2 cm for
        // both in the window) while the gyro is still: refused; a tick of jitter (3 mm) is not.
        let (r, _, _) = run(&|_| Vector3::zeros(), &|k| 0.00005 * k as f64);
        assert!(matches!(r, Some(RestRefusal::WheelsMoved { .. })), "{r:?}");
        let (r, _, _) = run(&|_| Vector3::zeros(), &|k| if (k / 10) % 2 == 0 { 0.0 } else { 0.003 });
        assert_eq!(r, None);
    }

    /// The stream's own acceleration (Eq. (63)) uses the axle width of the estimator's robot:
    /// there is no second copy to forget. A wide robot (0.5 m) on a circle of 2 m at 1 m/s has
    /// a radial acceleration of 0.5 m/s² (with the default 0.053 m it would read 4.7 m/s²).
    #[test]
    fn the_stream_reads_the_axle_width_of_the_estimators_robot() {
        let (b, radius, v) = (0.5, 2.0, 1.0);
        let mut robot = RobotParams::default();
        robot.odometry.axle_width_m = b;
        let mut s = Stream::new(LastInput { robot, ..LastInput::default() }, StreamParams::default());
        for k in 0..200i64 {
            let t = k as f64 * 0.005;
            let th = v * t / radius;
            let tn = k * 5_000_000;
            let odo =
                Measurement::Odometry { left_m: (radius + b / 2.0) * th, right_m: (radius - b / 2.0) * th };
            let imu = Measurement::Imu {
                gyro_rad_per_s: Some(Vector3::new(0.0, 0.0, v / radius)),
                accel_m_per_s2: None,
            };
            s.push(tn, &odo, |_| ()).unwrap();
            s.push(tn, &imu, |_| ()).unwrap();
        }
        let own = s.estimator().last.and_then(|i| i.own_accel).unwrap();
        assert!((own.radial_m_per_s2 - v * v / radius).abs() < 1e-9, "{own:?}");
        assert!((own.yaw_rate_rad_per_s - v / radius).abs() < 1e-9, "{own:?}");
    }

    const MS: i64 = 1_000_000;

    fn imu() -> Measurement {
        Measurement::Imu {
            gyro_rad_per_s: Some(Vector3::new(0.0, 0.0, 0.1)),
            accel_m_per_s2: Some(Vector3::new(0.0, 0.0, 9.81)),
        }
    }

    /// Feed IMU samples every 5 ms from `t0` and odometry every 50 ms (the robot at 0.2 m/s);
    /// the results and the stamps of the outputs.
    fn feed(
        s: &mut Stream<LastInput>,
        t0: i64,
        n: i64,
    ) -> (std::vec::Vec<Result<Outcome, Rejection>>, std::vec::Vec<i64>) {
        let (mut results, mut outs) = (std::vec::Vec::new(), std::vec::Vec::new());
        for k in 0..n {
            let t = t0 + 5 * MS * k;
            if k % 10 == 0 {
                let d = 0.2 * 0.005 * k as Real;
                let odo = Measurement::Odometry { left_m: d, right_m: d };
                results.push(s.push(t, &odo, |o| outs.push(o.t_nanos)));
            }
            results.push(s.push(t, &imu(), |o| outs.push(o.t_nanos)));
        }
        s.flush(|o| outs.push(o.t_nanos));
        (results, outs)
    }

    fn params(n: u32) -> StreamParams {
        StreamParams { clock_restart_samples: n, ..StreamParams::default() }
    }

    /// A log whose first sample is stamped on another clock (0 s, the rest at 1.7·10⁹ s): the
    /// stream restarts on the clock of the rest after `clock_restart_samples` of them, and its
    /// steps there are the usual 5 ms with the wheels' increments of 5 ms, not of the jump.
    #[test]
    fn a_first_sample_on_another_clock_restarts_the_stream() {
        let t0 = 1_700_000_000 * 1000 * MS;
        let mut s = Stream::new(LastInput::default(), params(10));
        assert_eq!(s.push(0, &imu(), |_| ()), Ok(Outcome::Accepted));
        let (results, outs) = feed(&mut s, t0, 400);
        let rejected = results.iter().take_while(|r| r.is_err()).count();
        assert_eq!(rejected, 9, "{results:?}");
        assert!(results[..9].iter().all(|r| matches!(r, Err(Rejection::TimeJump { .. }))));
        let to = t0 + 5 * MS * 8; // the tenth sample: odometry and IMU at 0, 5, …, 40 ms
        let restart = ClockRestart { from_nanos: Some(0), to_nanos: to, rejected_before: 9 };
        assert_eq!(results[9], Ok(Outcome::ClockRestarted(restart)));
        assert_eq!(s.clock_restarts(), (1, Some(restart)));
        assert_eq!(s.estimator().restarts, 1, "the estimator is told");
        assert!(results[10..].iter().all(|r| *r == Ok(Outcome::Accepted)), "{results:?}");
        // The output of the first sample, then one per IMU stamp of the new clock from the
        // restart on.
        assert_eq!(outs[0], 0);
        assert_eq!(outs[1..].len(), 400 - 8, "{outs:?}");
        assert!(outs[1..].windows(2).all(|w| w[1] - w[0] == 5 * MS));
        let last = s.estimator().last.expect("a step");
        assert!((last.dt_secs - 0.005).abs() < 1e-12, "{last:?}");
        // No step carries more than 5 ms of the wheels' travel (0.2 m/s).
        assert!(s.estimator().max_ds_m <= 0.2 * 0.005 + 1e-9, "{}", s.estimator().max_ds_m);
        assert!(s.counts()[SensorKind::Odometry.index()].used > 30);
        // The samples before the restart stay rejected, the rest used.
        let c = s.counts();
        assert_eq!(c[SensorKind::Gyro.index()].rejected + c[SensorKind::Odometry.index()].rejected, 9);
    }

    /// The negative control: with `clock_restart_samples = 0` every sample of the new clock is
    /// rejected, as before the restart existed.
    #[test]
    fn without_restarts_a_clock_jump_rejects_the_rest() {
        let mut s = Stream::new(LastInput::default(), params(0));
        s.push(0, &imu(), |_| ()).expect("the first sample");
        let (results, outs) = feed(&mut s, 1_700_000_000 * 1000 * MS, 400);
        assert!(results.iter().all(|r| matches!(r, Err(Rejection::TimeJump { .. }))));
        assert_eq!(outs, [0]);
    }

    /// A sensor clock reset mid-run (the stamps start again from 0 after 2 s): the samples are
    /// not newer than their sensors' last ones, and after ten of them the stream restarts.
    #[test]
    fn a_clock_reset_mid_run_restarts_the_stream() {
        let mut s = Stream::new(LastInput::default(), params(10));
        let (before, _) = feed(&mut s, 0, 400);
        assert!(before.iter().all(|r| *r == Ok(Outcome::Accepted)));
        let (after, outs) = feed(&mut s, 0, 400);
        assert!(after[..9].iter().all(|r| matches!(r, Err(Rejection::NotNewer { .. }))), "{after:?}");
        let restart = ClockRestart { from_nanos: Some(1995 * MS), to_nanos: 40 * MS, rejected_before: 9 };
        assert_eq!(after[9], Ok(Outcome::ClockRestarted(restart)));
        assert!(after[10..].iter().all(|r| *r == Ok(Outcome::Accepted)));
        assert_eq!(outs.first(), Some(&(40 * MS)));
        assert_eq!(outs.last(), Some(&(1995 * MS)));
    }

    /// Every sensor's clock goes back, and the magnetometer (2 Hz), heard 0.2 s before, sends its
    /// first sample of the new clock 0.3 s after it: the stream restarts only there, with the
    /// 68 samples before it rejected.
    #[test]
    fn a_restart_waits_for_every_sensor_heard_on_the_old_clock() {
        let mut s = Stream::new(LastInput::default(), params(10));
        let (before, _) = feed(&mut s, 0, 400);
        assert!(before.iter().all(|r| *r == Ok(Outcome::Accepted)));
        let mag = Measurement::Mag { field_ut: Vector3::new(20.0, 0.0, 40.0) };
        let _ = s.push(1800 * MS, &mag, |_| ());
        let mut results = std::vec::Vec::new();
        for k in 0..=60i64 {
            let t = 5 * MS * k;
            if k % 10 == 0 {
                let d = 0.2 * 0.005 * k as Real;
                results.push(s.push(t, &Measurement::Odometry { left_m: d, right_m: d }, |_| ()));
            }
            results.push(s.push(t, &imu(), |_| ()));
        }
        assert_eq!(results.len(), 68);
        assert!(results.iter().all(|r| matches!(r, Err(Rejection::NotNewer { .. }))), "{results:?}");
        assert_eq!(s.clock_restarts(), (0, None));
        let r = s.push(300 * MS, &mag, |_| ());
        let restart = ClockRestart { from_nanos: Some(1995 * MS), to_nanos: 300 * MS, rejected_before: 68 };
        assert_eq!(r, Ok(Outcome::ClockRestarted(restart)));
        assert_eq!(s.clock_restarts(), (1, Some(restart)));
    }

    /// One sensor's clock alone goes back (the IMU's stamps start again from 0 while the
    /// odometer's go on): the IMU's samples are rejected, ten and more of them in a row between
    /// two odometry samples, but the clock stays, and the odometry is fused on it.
    #[test]
    fn one_sensors_clock_going_back_does_not_restart_the_stream() {
        let mut s = Stream::new(LastInput::default(), params(10));
        let (before, _) = feed(&mut s, 0, 400);
        assert!(before.iter().all(|r| *r == Ok(Outcome::Accepted)));
        for k in 0..400i64 {
            let r = s.push(5 * MS * k, &imu(), |_| ());
            assert!(matches!(r, Err(Rejection::NotNewer { sensor: SensorKind::Gyro, .. })), "{r:?}");
            if k % 10 == 0 {
                let t = 2000 * MS + 5 * MS * k;
                let d = 0.2 * 0.005 * (400 + k) as Real;
                let odo = Measurement::Odometry { left_m: d, right_m: d };
                assert_eq!(s.push(t, &odo, |_| ()), Ok(Outcome::Accepted), "{k}");
            }
        }
        assert_eq!(s.clock_restarts(), (0, None));
        assert!(s.time_nanos().is_some_and(|t| t >= 3900 * MS), "{:?}", s.time_nanos());
    }

    /// Repeated stamps (a stuck clock: the same stamp on many samples in a row) and samples a
    /// little late (half a second behind) are rejected, and do not restart the clock however
    /// many come in a row.
    #[test]
    fn repeated_or_late_stamps_do_not_restart_the_clock() {
        let mut s = Stream::new(LastInput::default(), params(10));
        let (before, _) = feed(&mut s, 0, 400);
        assert!(before.iter().all(|r| *r == Ok(Outcome::Accepted)));
        let t = 1995 * MS;
        for _ in 0..50 {
            assert!(matches!(s.push(t, &imu(), |_| ()), Err(Rejection::NotNewer { .. })));
        }
        for k in 0..50 {
            let r = s.push(t - 500 * MS + k, &imu(), |_| ());
            assert!(matches!(r, Err(Rejection::NotNewer { .. })), "{r:?}");
        }
        assert_eq!(s.clock_restarts(), (0, None));
        assert_eq!(s.push(t + 5 * MS, &imu(), |_| ()), Ok(Outcome::Accepted));
    }

    /// Stamps of another clock between good samples, even many that agree with one another, or
    /// a run of them one short of the limit, do not move the clock.
    #[test]
    fn stray_stamps_do_not_restart_the_clock() {
        let far = 1_700_000_000 * 1000 * MS;
        let mut s = Stream::new(LastInput::default(), params(10));
        for k in 0..400 {
            let t = 5 * MS * k;
            assert_eq!(s.push(t, &imu(), |_| ()), Ok(Outcome::Accepted));
            if k % 2 == 0 {
                assert!(matches!(s.push(far + t, &imu(), |_| ()), Err(Rejection::TimeJump { .. })));
            }
            if k == 200 {
                // With the one above, nine in a row.
                for j in 1..9 {
                    let r = s.push(far + t + j, &imu(), |_| ());
                    assert!(matches!(r, Err(Rejection::TimeJump { .. })), "{r:?}");
                }
            }
        }
        assert_eq!(s.time_nanos(), Some(5 * MS * 399));
    }

    #[test]
    fn stamps_read_as_exact_seconds() {
        for (ns, text) in [
            (990_000_000, "0.99"),
            (-1_500_000_000, "-1.5"),
            (3_000_000_000, "3.0"),
            (1, "0.000000001"),
            (1_700_000_000_005_000_000, "1700000000.005"),
            (i64::MIN, "-9223372036.854775808"),
        ] {
            assert_eq!(Secs(ns).to_string(), text);
        }
    }
}
