//! What the sensors report: [`Measurement`]s, each of one [`SensorKind`], and sets of sensors
//! ([`SensorSet`]). Units: SI and radians, body FRD, world NED.

use crate::Real;
use nalgebra::Vector3;

use crate::camera::ImageDetection;
use crate::landmark::{LandmarkFix, Mark};

/// The sensors of the paper's robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SensorKind {
    /// Wheel encoders (cumulative wheel distances).
    Odometry,
    /// Three-axis gyroscope.
    Gyro,
    /// Three-axis accelerometer.
    Accel,
    /// Three-axis magnetometer.
    Mag,
    /// Landmark pose fixes (from ceiling marks or any external positioning).
    Landmarks,
}

impl SensorKind {
    /// How many kinds there are: the length of every per-sensor array ([`Self::index`]). A new
    /// kind goes into the enum, [`Self::ALL`] (a constant check below ties their orders) and
    /// [`Self::name`]; the arrays follow.
    pub const COUNT: usize = 5;

    /// All kinds, in the order of the paper's tables.
    pub const ALL: [Self; Self::COUNT] =
        [Self::Odometry, Self::Gyro, Self::Accel, Self::Mag, Self::Landmarks];

    /// The kind's place in [`Self::ALL`] and in every per-sensor array.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The lower-case name used on the command line (`odometry`, `gyro`, `accel`, `mag`,
    /// `landmarks`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Odometry => "odometry",
            Self::Gyro => "gyro",
            Self::Accel => "accel",
            Self::Mag => "mag",
            Self::Landmarks => "landmarks",
        }
    }

    const fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

// `ALL` lists every kind once, in the order of their indices.
const _: () = {
    let mut i = 0;
    while i < SensorKind::COUNT {
        assert!(SensorKind::ALL[i].index() == i, "SensorKind::ALL out of order");
        i += 1;
    }
};

impl core::fmt::Display for SensorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// A set of sensors: which are switched on, or which were fused in a step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct SensorSet(u8);

impl SensorSet {
    /// No sensor.
    pub const NONE: Self = Self(0);
    /// Every sensor.
    pub const ALL: Self = Self(0b1_1111);

    /// The paper's cumulative sensor sets of Tables 4–5: 1 = odometer, 2 = + gyroscope,
    /// 3 = + accelerometer, 4 = + magnetometer, 5 = + landmarks.
    pub const fn cumulative(n: usize) -> Self {
        let n = if n > 5 { 5 } else { n };
        Self((1u8 << n) - 1)
    }
    /// `self` with `kind` added.
    #[must_use]
    pub const fn with(self, kind: SensorKind) -> Self {
        Self(self.0 | kind.bit())
    }
    /// `self` with `kind` removed.
    #[must_use]
    pub const fn without(self, kind: SensorKind) -> Self {
        Self(self.0 & !kind.bit())
    }
    /// The sensors of `self` and of `other`.
    #[must_use]
    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
    /// Whether `kind` is in the set.
    pub const fn contains(self, kind: SensorKind) -> bool {
        self.0 & kind.bit() != 0
    }
    /// Whether the set is empty.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// The set as bits: bit `k` is the kind of [`SensorKind::index`] `k`.
    pub const fn bits(self) -> u8 {
        self.0
    }
    /// The set of `bits` ([`Self::bits`]); bits beyond the kinds are dropped.
    #[must_use]
    pub const fn from_bits(bits: u8) -> Self {
        Self(bits & Self::ALL.0)
    }
    pub(crate) fn insert(&mut self, kind: SensorKind) {
        self.0 |= kind.bit();
    }
}

/// One measurement of one sensor. Units: SI and radians, body FRD, world NED.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Measurement {
    /// Cumulative wheel distances since any fixed origin (m) (positive forward).
    Odometry {
        /// Left wheel (m).
        left_m: Real,
        /// Right wheel (m).
        right_m: Real,
    },
    /// An IMU sample: gyro and/or accelerometer sampled at the same instant.
    Imu {
        /// Body angular rate (rad/s).
        gyro_rad_per_s: Option<Vector3<Real>>,
        /// Specific force (m/s²) (level at rest ≈ `[0, 0, −9.81]`).
        accel_m_per_s2: Option<Vector3<Real>>,
    },
    /// Magnetic field in body axes (µT).
    Mag {
        /// The field (µT).
        field_ut: Vector3<Real>,
    },
    /// A landmark pose fix in world coordinates.
    Landmark(LandmarkFix),
    /// A ceiling mark seen in a camera image: the stream turns it into a fix with the
    /// camera of [`StreamParams::camera`](crate::stream::StreamParams::camera) and the estimator's current roll, pitch and height
    /// ([`PinholeCamera::fix`](crate::camera::PinholeCamera::fix)).
    Sighting {
        /// The mark, from the map.
        mark: Mark,
        /// Where the camera saw it.
        detection: ImageDetection,
    },
}

impl Measurement {
    /// The sensor that produced it (the gyro for an IMU sample that has a gyro part).
    pub fn kind(&self) -> SensorKind {
        match self {
            Self::Odometry { .. } => SensorKind::Odometry,
            Self::Imu { gyro_rad_per_s: Some(_), .. } => SensorKind::Gyro,
            Self::Imu { .. } => SensorKind::Accel,
            Self::Mag { .. } => SensorKind::Mag,
            Self::Landmark(_) | Self::Sighting { .. } => SensorKind::Landmarks,
        }
    }

    pub(crate) fn is_finite(&self) -> bool {
        // `x·0` is 0 for every finite x and NaN for ±∞ and NaN: one comparison, no branches.
        let v = |x: &Vector3<Real>| x.x * 0.0 + x.y * 0.0 + x.z * 0.0 == 0.0;
        match self {
            Self::Odometry { left_m, right_m } => left_m.is_finite() && right_m.is_finite(),
            Self::Imu { gyro_rad_per_s, accel_m_per_s2 } => {
                gyro_rad_per_s.as_ref().is_none_or(v) && accel_m_per_s2.as_ref().is_none_or(v)
            }
            Self::Mag { field_ut } => v(field_ut),
            Self::Landmark(f) => {
                [f.x_m, f.y_m, f.yaw_rad].iter().all(|c| c.is_finite())
                    && [f.mse_x_m2, f.mse_y_m2, f.mse_yaw_rad2].iter().all(|m| *m >= 0.0)
            }
            Self::Sighting { detection: d, .. } => [d.u_px, d.v_px, d.psi_rad].iter().all(|c| c.is_finite()),
        }
    }
}
