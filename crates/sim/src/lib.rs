//! # locfuse-sim
//!
//! A simulator of the paper's evaluation (Nemec et al. 2019, Section 3): random trajectories of a
//! differential-drive robot (e-puck by default) on flat ground, a tilted plane or rolling hills,
//! with sensor models set to the datasheets of Tables 1–3 and the odometry error the paper
//! describes. Everything the paper leaves unstated is a named parameter of [`SimConfig`] with a
//! documented default.
//!
//! The simulator is a time-ordered stream of [`Event`]s ([`Simulator::next_event`]), so a 10 000 s
//! run needs no memory beyond its state. Frames and units as in `locfuse-core`: world NED, body
//! FRD, SI units and radians, stamps in integer nanoseconds.
//!
//! ## Determinism
//! One seed per run; each random process (trajectory, odometry slip, each sensor, landmarks)
//! draws from its own ChaCha8 stream of that seed, so switching one sensor off does not change
//! the others' noise, and nothing depends on threads. All trigonometry goes through `libm`.

pub mod camera;
pub mod config;
pub mod sensors;
pub mod terrain;
pub mod trajectory;

pub use config::{DEFAULT_TICK_HZ, LandmarkMode, MAX_TICKS, Scenario, SimConfig};
pub use trajectory::{Event, Simulator, TruthSample};
