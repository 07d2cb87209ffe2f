//! Running an estimator on a simulation in memory, with the errors against the truth: what the
//! reproduction, the benchmarks and the consistency tests share.

use locfuse_core::estimator::{Outputs, StreamParams};
use locfuse_core::fusion::angle_diff;
use locfuse_core::landmark::fix_from_detection;
use locfuse_core::{Measurement, Outcome, Rejection, SensorSet, StepOutput, Stream};
use locfuse_sim::{Event, SimConfig, Simulator, TruthSample};

use crate::log::RobotConfig;
use crate::setup::{AnyEstimator, Method, estimator, stream_params};
use crate::simulate::robot_config;
use crate::single::Stream32;

/// Sums of squared errors of one run, Eq. (82), over the steps that have a truth sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorSums {
    /// Steps compared.
    pub n: u64,
    /// Σ |p − p_true|² (m²).
    pub xyz: f64,
    /// Σ (roll error)², wrapped (rad²).
    pub roll: f64,
    /// Σ (pitch error)² (rad²).
    pub pitch: f64,
    /// Σ (yaw error)², wrapped (rad²).
    pub yaw: f64,
    /// Measurements the stream refused for a reason other than an estimator's verdict on the
    /// sample: none in a sound simulated run.
    pub refused: u64,
    /// The stamp of the first of them (ns).
    pub first_refused_nanos: Option<i64>,
}

/// How honest an estimator's reported uncertainty is: over the compared steps after the first
/// second, how often the true error lies within 3 reported standard deviations, and the mean
/// normalised squared error of (x, y, ψ) with the reported variances (the NEES with a diagonal
/// covariance; 3 for a consistent estimator with independent errors).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Consistency {
    /// Steps compared.
    pub n: u64,
    /// Steps with |error| ≤ 3σ, in x, y and yaw.
    pub within_3_sigma: [u64; 3],
    /// Σ of the normalised squared errors of (x, y, ψ).
    pub nees_sum: f64,
}

impl Consistency {
    /// Add one comparison (steps in the first second are skipped: the start is known exactly).
    pub fn add(&mut self, est: &StepOutput, truth: &TruthSample) {
        if est.t_nanos <= 1_000_000_000 {
            return;
        }
        let p = est.pose;
        let e = [
            p.position_m.x - truth.position_m.x,
            p.position_m.y - truth.position_m.y,
            angle_diff(p.attitude.yaw_rad, truth.attitude.yaw_rad),
        ];
        let var = [p.mse_position_m2.x, p.mse_position_m2.y, p.mse_attitude_rad2.yaw_rad];
        self.n += 1;
        for ((w, e), v) in self.within_3_sigma.iter_mut().zip(e).zip(var) {
            if e * e <= 9.0 * v {
                *w += 1;
            }
        }
        self.nees_sum += e.iter().zip(var).map(|(e, v)| e * e / v.max(1e-300)).sum::<f64>();
    }

    /// Merge another run's figures.
    pub fn merge(&mut self, o: &Self) {
        self.n += o.n;
        for (a, b) in self.within_3_sigma.iter_mut().zip(o.within_3_sigma) {
            *a += b;
        }
        self.nees_sum += o.nees_sum;
    }

    /// The shares within 3σ in x, y and yaw.
    pub fn coverage(&self) -> [f64; 3] {
        self.within_3_sigma.map(|w| w as f64 / self.n.max(1) as f64)
    }

    /// The mean NEES of (x, y, ψ).
    pub fn nees(&self) -> f64 {
        self.nees_sum / self.n.max(1) as f64
    }
}

/// RMS errors of one run, Eq. (82).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Rmse {
    /// Position (m).
    pub xyz_m: f64,
    /// Roll (rad).
    pub roll_rad: f64,
    /// Pitch (rad).
    pub pitch_rad: f64,
    /// Yaw (rad).
    pub yaw_rad: f64,
}

impl ErrorSums {
    /// Add one comparison.
    pub fn add(&mut self, est: &StepOutput, truth: &TruthSample) {
        let p = est.pose;
        self.n += 1;
        self.xyz += (p.position_m - truth.position_m).norm_squared();
        self.roll += angle_diff(p.attitude.roll_rad, truth.attitude.roll_rad).powi(2);
        self.pitch += angle_diff(p.attitude.pitch_rad, truth.attitude.pitch_rad).powi(2);
        self.yaw += angle_diff(p.attitude.yaw_rad, truth.attitude.yaw_rad).powi(2);
    }

    /// The RMS errors.
    pub fn rmse(&self) -> Rmse {
        let n = self.n.max(1) as f64;
        Rmse {
            xyz_m: (self.xyz / n).sqrt(),
            roll_rad: (self.roll / n).sqrt(),
            pitch_rad: (self.pitch / n).sqrt(),
            yaw_rad: (self.yaw / n).sqrt(),
        }
    }
}

/// The simulation's events as estimator measurements (`None` for truth samples and detections
/// of unknown marks).
pub fn measurement(sim: &Simulator, e: &Event) -> Option<(i64, Measurement)> {
    match *e {
        Event::Truth(_) => None,
        Event::Odometry { t_nanos, left_m, right_m } => {
            Some((t_nanos, Measurement::Odometry { left_m, right_m }))
        }
        Event::Imu { t_nanos, gyro_rad_per_s, accel_m_per_s2 } => Some((
            t_nanos,
            Measurement::Imu { gyro_rad_per_s: Some(gyro_rad_per_s), accel_m_per_s2: Some(accel_m_per_s2) },
        )),
        Event::Mag { t_nanos, field_ut } => Some((t_nanos, Measurement::Mag { field_ut })),
        Event::Landmark { t_nanos, fix } => Some((t_nanos, Measurement::Landmark(fix))),
        Event::Marker { t_nanos, detection } => fix_from_detection(&detection, sim.marks(), &sim.camera())
            .ok()
            .map(|f| (t_nanos, Measurement::Landmark(f))),
        // The ideal detector: the exact projection of the mark nearest the image's centre.
        Event::Frame { t_nanos, position_m, attitude } => {
            let d = sim.config().pinhole().ideal_detection(attitude, &position_m, sim.marks())?;
            let mark = *sim.marks().iter().find(|m| m.id == d.id)?;
            Some((t_nanos, Measurement::Sighting { mark, detection: d }))
        }
    }
}

/// The precision of the core that runs the estimators.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Precision {
    /// `locfuse-core`, `Real = f64`.
    #[default]
    F64,
    /// `locfuse-core-f32`, `Real = f32`: the simulator's samples are rounded to f32 where they
    /// enter the core ([`crate::single`]).
    F32,
}

impl Precision {
    /// `f64` or `f32`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::F64 => "f64",
            Self::F32 => "f32",
        }
    }
}

/// One estimator's stream in either precision, fed the simulator's double-precision samples.
#[expect(clippy::large_enum_variant, reason = "one per run, stepped in place")]
enum SimStream {
    F64(Stream<AnyEstimator>),
    F32(Stream32),
}

impl SimStream {
    fn new(robot: &RobotConfig, method: Method, sensors: SensorSet, precision: Precision) -> Self {
        fn bad(e: &dyn std::fmt::Display) -> ! {
            panic!("simulator parameters out of range: {e}")
        }
        let params = per_step(stream_params(robot, sensors));
        match precision {
            Precision::F64 => {
                Self::F64(Stream::new(estimator(robot, method).unwrap_or_else(|e| bad(&e)), params))
            }
            Precision::F32 => Self::F32(Stream32::new(robot, method, &params).unwrap_or_else(|e| bad(&e))),
        }
    }

    /// Push one measurement; whether the stream refused it for any reason other than an
    /// estimator's verdict on the sample (a defect in a simulated run).
    fn push(&mut self, t_nanos: i64, m: &Measurement, on_output: impl FnMut(&StepOutput)) -> bool {
        match self {
            Self::F64(s) => !is_verdict(&s.push(t_nanos, m, on_output)),
            Self::F32(s) => s.push(t_nanos, m, on_output).is_some_and(|(_, verdict)| !verdict),
        }
    }
}

/// Run each of `methods` with `sensors` on one simulation of `cfg` with `seed` (one pass of the
/// simulator feeds them all); `on_step(method index, output, truth)` sees every step that has a
/// truth sample. Returns the error sums per method.
///
/// # Panics
/// Never for the simulator's parameters (they are valid by construction).
pub fn run_sim(
    cfg: &SimConfig,
    seed: u64,
    sensors: SensorSet,
    methods: &[Method],
    on_step: impl FnMut(usize, &StepOutput, &TruthSample),
) -> Vec<ErrorSums> {
    run_sim_in(Precision::F64, cfg, seed, sensors, methods, on_step)
}

/// [`run_sim`] with the core of `precision`.
///
/// # Panics
/// Never for the simulator's parameters (they are valid by construction).
pub fn run_sim_in(
    precision: Precision,
    cfg: &SimConfig,
    seed: u64,
    sensors: SensorSet,
    methods: &[Method],
    mut on_step: impl FnMut(usize, &StepOutput, &TruthSample),
) -> Vec<ErrorSums> {
    let mut sim = Simulator::new(cfg, seed);
    let robot = robot_config(&sim);
    let mut streams: Vec<SimStream> =
        methods.iter().map(|&m| SimStream::new(&robot, m, sensors, precision)).collect();
    let mut sums = vec![ErrorSums::default(); methods.len()];
    // The last output at each stamp counts (`LastPerStamp`).
    let mut last = vec![LastPerStamp::<(StepOutput, TruthSample)>::default(); methods.len()];
    let mut truth: Option<TruthSample> = None;
    while let Some(e) = sim.next_event() {
        if let Event::Truth(t) = e {
            truth = Some(t);
            continue;
        }
        let Some((t, m)) = measurement(&sim, &e) else { continue };
        for (i, s) in streams.iter_mut().enumerate() {
            let (sum, keep) = (&mut sums[i], &mut last[i]);
            let refused = s.push(t, &m, |o| {
                if let Some(tr) = truth.as_ref().filter(|tr| tr.t_nanos == o.t_nanos)
                    && let Some((p, tr)) = keep.offer(o.t_nanos, (*o, *tr))
                {
                    sum.add(&p, &tr);
                    on_step(i, &p, &tr);
                }
            });
            if refused {
                sum.refused += 1;
                sum.first_refused_nanos.get_or_insert(t);
            }
        }
    }
    for (i, keep) in last.iter_mut().enumerate() {
        if let Some((p, tr)) = keep.finish() {
            sums[i].add(&p, &tr);
            on_step(i, &p, &tr);
        }
    }
    sums
}

/// The simulated runs pair each step's output with the truth sample current when the step is
/// computed, so they take every step's output ([`Outputs::PerStep`]) and keep the last one of
/// each stamp here (what the stream's [`Outputs::PerStamp`] gives other consumers).
fn per_step(p: StreamParams) -> StreamParams {
    StreamParams { outputs: Outputs::PerStep, ..p }
}

/// Keeps the last of the values offered at each stamp.
#[derive(Clone, Copy, Debug)]
struct LastPerStamp<T: Copy> {
    held: Option<(i64, T)>,
}

impl<T: Copy> Default for LastPerStamp<T> {
    fn default() -> Self {
        Self { held: None }
    }
}

impl<T: Copy> LastPerStamp<T> {
    /// Offer the output `v` of stamp `t_nanos`; returns the previous stamp's last output once a
    /// later stamp arrives.
    fn offer(&mut self, t_nanos: i64, v: T) -> Option<T> {
        let done = self.held.filter(|(t, _)| *t != t_nanos).map(|(_, p)| p);
        self.held = Some((t_nanos, v));
        done
    }

    /// The last output held, at the end of the stream.
    fn finish(&mut self) -> Option<T> {
        self.held.take().map(|(_, v)| v)
    }
}

/// In a simulated run the only rejections are the estimators' own verdicts on a sample (a gate,
/// a disturbed field); any other (a step refused for a non-finite result, an implausible value)
/// is a defect of the simulator, the stream or an estimator: [`ErrorSums::refused`] counts them
/// and `reproduce` reports them beside the tables.
fn is_verdict(r: &Result<Outcome, Rejection>) -> bool {
    matches!(r, Ok(_) | Err(Rejection::Gated { .. } | Rejection::MagDisturbed { .. }))
}

/// The tests' form of [`is_verdict`].
#[cfg(test)]
fn debug_assert_simulated(r: &Result<Outcome, Rejection>, t_nanos: i64) {
    assert!(is_verdict(r), "a simulated measurement at {t_nanos} ns was rejected: {r:?}");
}

#[cfg(test)]
mod tests {
    use super::*;
    use locfuse_core::SensorKind;
    use locfuse_core::ekf::{Ekf, IDX_X, IDX_Y, IDX_YAW};
    use locfuse_core::mse_fusion::Variant;
    use locfuse_sim::Scenario;
    use nalgebra::{Matrix3, Vector3};

    use crate::setup::{ekf_params, initial_pose};

    /// A simulation whose errors are exactly those the EKF assumes: white slip per odometry
    /// sample (RMS δ), white gyro and magnetometer noise, no bias, no scale error, no
    /// quantisation.
    fn matched(duration_s: f64) -> SimConfig {
        let mut c = SimConfig::new(Scenario::Flat, duration_s);
        c.tick_hz = 200.0;
        c.odometry_rate_hz = 200.0;
        c.slip_correlation_s = 0.0;
        c.ticks_per_turn = u32::MAX;
        for s in [&mut c.gyro, &mut c.accel, &mut c.mag] {
            s.bias_max = 0.0;
            s.sensitivity_error_max = 0.0;
            s.bits = 31;
        }
        c
    }

    /// Mean over `runs` runs and over time of the NEES of (x, y, ψ) of the EKF.
    fn ekf_nees(cfg: &SimConfig, runs: u64, sensors: SensorSet) -> f64 {
        let (mut sum, mut n) = (0.0, 0.0);
        for seed in 0..runs {
            let mut sim = Simulator::new(cfg, seed);
            let robot = robot_config(&sim);
            let mut s = Stream::new(
                Ekf::new(ekf_params(&robot), initial_pose(&robot)).unwrap(),
                per_step(stream_params(&robot, sensors)),
            );
            let mut truth = None;
            while let Some(e) = sim.next_event() {
                if let Event::Truth(t) = e {
                    truth = Some(t);
                    continue;
                }
                let Some((t, m)) = measurement(&sim, &e) else { continue };
                let mut done = None;
                let r = s.push(t, &m, |o| done = Some(o.t_nanos));
                debug_assert_simulated(&r, t);
                if let (Some(t_out), Some(tr)) = (done, truth)
                    && t_out == tr.t_nanos
                    && t_out > 1_000_000_000
                {
                    let ekf = s.estimator();
                    let x = ekf.state();
                    let e = Vector3::new(
                        x[IDX_X] - tr.position_m.x,
                        x[IDX_Y] - tr.position_m.y,
                        angle_diff(x[IDX_YAW], tr.attitude.yaw_rad),
                    );
                    // x, y and yaw of the pose's covariance ([x, y, z, roll, pitch, yaw]).
                    let (c, idx) = (ekf.pose_covariance(), [0, 1, 5]);
                    let p = Matrix3::from_fn(|i, j| c[(idx[i], idx[j])]);
                    sum += (e.transpose() * p.try_inverse().unwrap() * e)[0];
                    n += 1.0;
                }
            }
        }
        sum / n
    }

    /// With errors matched to its models, the EKF is consistent: the NEES of (x, y, ψ), 3
    /// degrees of freedom, averaged over 20 runs lies in the two-sided 95 % band of χ²(60)/20,
    /// [2.02, 4.16] (a single time; averaging over time only narrows the spread).
    #[test]
    fn ekf_is_consistent_when_its_models_hold() {
        let sensors = SensorSet::ALL.without(SensorKind::Accel);
        let nees = ekf_nees(&matched(40.0), 20, sensors);
        eprintln!("EKF NEES (x, y, ψ), matched simulation: {nees:.3}");
        assert!((2.02..=4.16).contains(&nees), "NEES {nees}");
    }

    /// On the default simulation (slip correlated over 40 ms, a constant gyro bias and scale
    /// error, encoder quantisation) the EKF with its bias and scale states and the odometry
    /// error's correlation in its noise model (`WheelStep::mse_scale`) is consistent too: its
    /// NEES lies in the same band. Without those models it was 46.7 here (docs/reliability.md).
    #[test]
    fn ekf_is_consistent_on_the_default_simulation() {
        let nees = ekf_nees(&SimConfig::new(Scenario::Flat, 40.0), 20, SensorSet::ALL);
        eprintln!("EKF NEES (x, y, ψ), default simulation: {nees:.3}");
        assert!((2.02..=4.16).contains(&nees), "NEES {nees}");
    }

    /// Both estimators' reported 3σ cover at least 95 % of the true errors in x, y and yaw on
    /// the default simulation (flat and the 30° plane, 6 runs of 40 s each, every sensor); the
    /// paper's method as printed does not (its Eq. (24) position MSE and its double-counted
    /// heading prior), which keeps the test able to fail.
    #[test]
    fn reported_uncertainty_covers_the_error_on_the_default_simulation() {
        let methods = [Method::Ekf, Method::Mse(Variant::Consistent), Method::Mse(Variant::Paper)];
        let mut cons = [Consistency::default(); 3];
        for scenario in [Scenario::Flat, Scenario::Slope30] {
            for seed in 0..6 {
                let sums = run_sim(
                    &SimConfig::new(scenario, 40.0),
                    100 + seed,
                    SensorSet::ALL,
                    &methods,
                    |i, o, t| {
                        cons[i].add(o, t);
                    },
                );
                assert!(sums.iter().all(|s| s.refused == 0), "a simulated step was refused: {sums:?}");
            }
        }
        for (m, c) in methods.iter().zip(&cons) {
            eprintln!("{}: within 3σ {:?}, NEES {:.2}", m.name(), c.coverage(), c.nees());
        }
        for c in &cons[..2] {
            assert!(c.coverage().iter().all(|&f| f >= 0.95), "{:?}", c.coverage());
        }
        assert!(cons[2].coverage().iter().any(|&f| f < 0.5), "{:?}", cons[2].coverage());
    }

    #[test]
    fn run_sim_gives_zero_tilt_error_on_flat_ground_without_inertial_sensors() {
        let cfg = SimConfig::new(Scenario::Flat, 20.0);
        let methods = [Method::Ekf, Method::Mse(Variant::Paper), Method::Mse(Variant::Consistent)];
        let sums = run_sim(&cfg, 3, SensorSet::cumulative(1), &methods, |_, _, _| ());
        for s in &sums {
            let r = s.rmse();
            assert!(r.roll_rad == 0.0 && r.pitch_rad == 0.0, "{r:?}");
            assert!(r.xyz_m > 0.0 && r.yaw_rad > 0.0);
            assert_eq!(s.n, sums[0].n);
            assert_eq!((s.refused, s.first_refused_nanos), (0, None), "a simulated step was refused");
        }
        // The odometer-only rows agree between the methods.
        let (a, b) = (sums[0].rmse(), sums[2].rmse());
        assert!((a.xyz_m - b.xyz_m).abs() < 1e-4 && (a.yaw_rad - b.yaw_rad).abs() < 1e-6, "{a:?} {b:?}");
    }
}
