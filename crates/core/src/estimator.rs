//! The interface of every estimator: one [`StepInput`] in (everything that happened over one
//! interval `dt`, assembled by [`crate::Stream`] from stamped measurements), the sensors it fused
//! out, its pose and the robot it was built with; or, for a caller that drives it as a filter,
//! [`Estimator::propagate`] with the relative sensors ([`Propagation`]) and
//! [`Estimator::correct`] with one absolute measurement at a time ([`Correction`]). The paper's method
//! ([`crate::mse_fusion::MseFusion`]) and the EKF ([`crate::ekf::Ekf`]) implement it.
//!
//! The measurement and stream types are re-exported here, where earlier versions defined them.

use crate::Real;
use nalgebra::Vector3;

use crate::landmark::LandmarkFix;
use crate::odometry::OwnAcceleration;
use crate::params::RobotParams;
use crate::pose::PoseMse;

pub use crate::measurement::{Measurement, SensorKind, SensorSet};
pub use crate::stream::{
    CLOCK_RESET_MIN_SECS, ClockRestart, IMU_QUEUE_LEN, MAG_LEARN_SAMPLES, Outcome, Outputs, PENDING_LEN,
    Rejection, Secs, SensorCounts, Stream, StreamParams,
};

/// Wheel distances travelled during one step (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WheelStep {
    /// Left wheel (m).
    pub ds_left_m: Real,
    /// Right wheel (m).
    pub ds_right_m: Real,
    /// The factor on the wheel distances' MSE `δ²·Δs²` of Eqs. (19)–(21) for this step (-):
    /// 1 when the step is one whole odometry sample whose error is independent of the others.
    /// A step that is a fraction of an odometry sample carries the same relative error as the
    /// whole sample (its distances are interpolated from it), and errors correlated over
    /// several samples add up faster than independent ones; [`Stream`] sets
    /// `max(Δt_odo, 2·τ)/Δt_step` ([`StreamParams::odometry_error_correlation_secs`]).
    pub mse_scale: Real,
}

impl WheelStep {
    /// A whole odometry sample with independent errors (`mse_scale` 1).
    pub const fn new(ds_left_m: Real, ds_right_m: Real) -> Self {
        Self { ds_left_m, ds_right_m, mse_scale: 1.0 }
    }
}

/// Everything an estimator fuses in one step; `None` means the sensor has no sample for it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInput {
    /// The step's end (ns).
    pub t_nanos: i64,
    /// The step's length (s) (0 for the first step).
    pub dt_secs: Real,
    /// Wheel increments over the step.
    pub wheels: Option<WheelStep>,
    /// Mean body rate over the step (rad/s) (the [`Stream`] gives the trapezoid of the gyro
    /// samples at the step's two ends).
    pub gyro_rad_per_s: Option<Vector3<Real>>,
    /// Specific force at the step's end (m/s²).
    pub accel_m_per_s2: Option<Vector3<Real>>,
    /// The robot's own acceleration from odometry, Eqs. (60)–(63), while the odometer works.
    pub own_accel: Option<OwnAcceleration>,
    /// A magnetometer sample (µT) and its age at the step's end (s).
    pub mag: Option<(Vector3<Real>, Real)>,
    /// A landmark fix and its age at the step's end (s).
    pub landmark: Option<(LandmarkFix, Real)>,
    /// Motion no sensor observed during the step (m², added to the MSE of each position
    /// component): while the odometer has failed, the robot may have moved at up to its top
    /// speed (beyond the paper, which has no such state).
    pub position_noise_m2: Real,
    /// Whether odometry is among the stream's sensors (its samples may still be missing): the
    /// default method uses its attitude stage only when it is not
    /// ([`crate::mse_fusion::MseFusionParams::attitude_stage`]).
    pub odometry_in_set: bool,
}

/// The relative sensors over one interval, what an estimator propagates with
/// ([`Estimator::propagate`]): the part of a [`StepInput`] that moves the estimate forward in
/// time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Propagation {
    /// The interval's end (ns).
    pub t_nanos: i64,
    /// The interval's length (s).
    pub dt_secs: Real,
    /// Wheel increments over the interval.
    pub wheels: Option<WheelStep>,
    /// Mean body rate over the interval (rad/s).
    pub gyro_rad_per_s: Option<Vector3<Real>>,
    /// Motion no sensor observed (m², added to each position component's MSE); see
    /// [`StepInput::position_noise_m2`].
    pub position_noise_m2: Real,
    /// Whether the robot has an odometer at all ([`StepInput::odometry_in_set`]).
    pub odometry_in_set: bool,
}

impl Propagation {
    /// The step that propagates and corrects nothing.
    pub fn step_input(&self) -> StepInput {
        StepInput {
            t_nanos: self.t_nanos,
            dt_secs: self.dt_secs,
            wheels: self.wheels,
            gyro_rad_per_s: self.gyro_rad_per_s,
            position_noise_m2: self.position_noise_m2,
            odometry_in_set: self.odometry_in_set,
            ..StepInput::default()
        }
    }
}

/// One absolute measurement, taken at the estimate's current time ([`Estimator::correct`]). It
/// has no age: a step ages a late sample by the step's own rates (Eq. (51)), which a correction
/// of zero length does not have; propagate to the sample's time first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Correction {
    /// The accelerometer's specific force (m/s²) and, with a working odometer, the robot's own
    /// acceleration from it, Eqs. (60)–(63).
    Accel {
        /// Specific force in body FRD (m/s²).
        specific_force_m_per_s2: Vector3<Real>,
        /// The own acceleration to remove, if known.
        own_accel: Option<OwnAcceleration>,
    },
    /// A magnetometer sample: the field in body FRD (µT).
    Mag(Vector3<Real>),
    /// A landmark fix.
    Landmark(LandmarkFix),
}

impl Correction {
    /// The step of zero length at `t_nanos` that carries only this measurement.
    pub fn step_input(&self, t_nanos: i64, odometry_in_set: bool) -> StepInput {
        let mut s = StepInput { t_nanos, odometry_in_set, ..StepInput::default() };
        match *self {
            Self::Accel { specific_force_m_per_s2, own_accel } => {
                s.accel_m_per_s2 = Some(specific_force_m_per_s2);
                s.own_accel = own_accel;
            }
            Self::Mag(field_ut) => s.mag = Some((field_ut, 0.0)),
            Self::Landmark(fix) => s.landmark = Some((fix, 0.0)),
        }
        s
    }
}

/// A fused pose at the end of a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    /// Time (ns).
    pub t_nanos: i64,
    /// The estimate and its MSEs.
    pub pose: PoseMse,
    /// The sensors whose data entered this step.
    pub fused: SensorSet,
}

/// The normalised innovation squared (NIS) of one absolute measurement: its squared
/// innovation against the estimate, divided by the MSE the two predict for it (for several
/// components, the Mahalanobis distance). With honest MSEs its mean is `dof`; far above, the
/// MSEs claim too much; far below, too little (a diagnostic beyond the paper).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nis {
    /// The NIS (-).
    pub value: Real,
    /// Its degrees of freedom: its expected value when the MSEs are right.
    pub dof: u8,
}

/// The innovations of the absolute measurements that one step tested, whether or not the gate
/// then let them in; `None` where the step had none, or the estimator does not report them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Innovations {
    /// The magnetometer's.
    pub mag: Option<Nis>,
    /// The landmark fix's.
    pub landmarks: Option<Nis>,
    /// The accelerometer's.
    pub accel: Option<Nis>,
}

/// A pose estimator driven by steps: the paper's method and the EKF implement it. `Clone`, so
/// that a [`Stream`] can keep the state from before a step and restore it if the step would make
/// the estimate non-finite.
pub trait Estimator: Clone {
    /// Fuse one step; returns the sensors that contributed.
    fn step(&mut self, input: &StepInput) -> SensorSet;
    /// The current estimate.
    fn pose(&self) -> PoseMse;
    /// Replace the pose and its MSEs: a reset, or a relocalisation (the robot was carried, or an
    /// external fix is to be taken as it is). What the estimator learned of its sensors (the
    /// gyro's bias and scale) stays.
    fn set_pose(&mut self, pose: PoseMse);
    /// The robot's geometry and sensor models the estimator was built with: the stream reads
    /// the same values (axle width, the Earth field), so there is one place to set them.
    fn robot(&self) -> &RobotParams;
    /// Propagate the estimate over an interval with the relative sensors only, the prediction
    /// of a filter. Provided as the [`Self::step`] that carries no absolute measurement; an
    /// estimator with a cheaper prediction may override it. Returns the sensors used.
    fn propagate(&mut self, p: &Propagation) -> SensorSet {
        self.step(&p.step_input())
    }
    /// Correct the estimate at its current time (`t_nanos`, the last propagation's end) with
    /// one absolute measurement, the update of a filter. Provided as the [`Self::step`] of zero
    /// length that carries only it; `odometry_in_set` as in [`Propagation`]. Returns the
    /// sensors used: empty if the estimator's gate refused the measurement.
    ///
    /// For the EKF, a step with fresh measurements (age 0) equals `propagate` followed by
    /// `correct` for each, in the order accelerometer, magnetometer, landmark, bit for bit
    /// (tested). The paper's method rebuilds its pose at the end of a step from everything the
    /// step fused, so for it the sequence is close to the step but not identical.
    fn correct(&mut self, t_nanos: i64, c: &Correction, odometry_in_set: bool) -> SensorSet {
        self.step(&c.step_input(t_nanos, odometry_in_set))
    }
    /// [`Self::step`], unless the estimate would become non-finite: then the state is left as
    /// it was and the result is `None`. The default keeps a copy of the whole estimator; an
    /// estimator that can check before it commits overrides it.
    fn checked_step(&mut self, input: &StepInput) -> Option<SensorSet> {
        let before = self.clone();
        let fused = self.step(input);
        if self.pose().is_finite() {
            Some(fused)
        } else {
            *self = before;
            None
        }
    }
    /// The stamps of the measurements have restarted on another clock ([`crate::stream::Stream`]
    /// saw the clock jump): forget what is remembered by stamp (when a gate began to refuse
    /// samples), keep the estimate. Nothing by default.
    fn restart_clock(&mut self) {}
    /// The innovations of the last step ([`Innovations`]); none by default.
    fn innovations(&self) -> Innovations {
        Innovations::default()
    }
    /// Whether the stream may withhold magnetometer samples of a disturbed field from this
    /// estimator (default yes; the paper's method as printed fuses every sample).
    fn screens_magnetometer(&self) -> bool {
        true
    }
}

/// Record which inputs of a step are present (helper for estimators).
pub fn present(input: &StepInput) -> SensorSet {
    let mut s = SensorSet::NONE;
    if input.wheels.is_some() {
        s.insert(SensorKind::Odometry);
    }
    if input.gyro_rad_per_s.is_some() {
        s.insert(SensorKind::Gyro);
    }
    if input.accel_m_per_s2.is_some() {
        s.insert(SensorKind::Accel);
    }
    if input.mag.is_some() {
        s.insert(SensorKind::Mag);
    }
    if input.landmark.is_some() {
        s.insert(SensorKind::Landmarks);
    }
    s
}
