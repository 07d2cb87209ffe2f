//! The ROS 2 messages locfuse reads and writes, as serde types for the `cdr-encoding` crate,
//! and their `ros2msg` schemas (for writing bags that Foxglove and `ros2 bag` open).
//!
//! A ROS 2 message in a bag is a 4-byte encapsulation header (`00 01 00 00`: plain CDR, little
//! endian; `00 00 …`: big endian) followed by the CDR body, whose alignment counts from the end
//! of that header. Fixed-size arrays (`float64[9]`) have no length prefix, sequences and strings
//! a `uint32` one; serde's tuples and `Vec` map onto exactly that.

use byteorder::{BigEndian, LittleEndian};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, < 10⁹.
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the epoch.
    pub fn nanos(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }
    /// From nanoseconds since the epoch; `None` outside the range of `int32` seconds.
    pub fn from_nanos(t: i64) -> Option<Self> {
        let sec = i32::try_from(t.div_euclid(1_000_000_000)).ok()?;
        let nanosec = u32::try_from(t.rem_euclid(1_000_000_000)).ok()?;
        Some(Self { sec, nanosec })
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Stamp.
    pub stamp: Time,
    /// Frame.
    pub frame_id: String,
}

/// `geometry_msgs/Vector3` (also `geometry_msgs/Point`, which has the same layout).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl Vector3 {
    /// As nalgebra.
    pub fn na(self) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new(self.x, self.y, self.z)
    }
    /// From nalgebra.
    pub fn of(v: &nalgebra::Vector3<f64>) -> Self {
        Self { x: v.x, y: v.y, z: v.z }
    }
}

/// `geometry_msgs/Quaternion`, `(x, y, z, w)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

impl Quaternion {
    /// The rotation matrix (normalised).
    ///
    /// # Errors
    /// Zero norm or a non-finite component.
    pub fn rotation(&self) -> Result<nalgebra::Matrix3<f64>, locfuse_core::frames::QuaternionError> {
        locfuse_core::frames::rotation_from_quaternion(self.x, self.y, self.z, self.w)
    }
    /// Of a rotation matrix.
    pub fn of(r: &nalgebra::Matrix3<f64>) -> Self {
        let [x, y, z, w] = locfuse_core::frames::quaternion_from_rotation(r);
        Self { x, y, z, w }
    }
}

/// `sensor_msgs/msg/Imu`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    /// Header; `frame_id` is the IMU's frame.
    pub header: Header,
    /// Orientation of the IMU frame in the world (an AHRS output; all zeros if none).
    pub orientation: Quaternion,
    /// Its covariance; `[0] = −1` means no orientation.
    pub orientation_covariance: [f64; 9],
    /// Angular rate (rad/s), IMU axes.
    pub angular_velocity: Vector3,
    /// Its covariance.
    pub angular_velocity_covariance: [f64; 9],
    /// Specific force (m/s²), IMU axes: +g up at rest.
    pub linear_acceleration: Vector3,
    /// Its covariance.
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/msg/MagneticField`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MagneticField {
    /// Header; `frame_id` is the magnetometer's frame.
    pub header: Header,
    /// Field (T), sensor axes.
    pub magnetic_field: Vector3,
    /// Its covariance (T²).
    pub magnetic_field_covariance: [f64; 9],
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad for revolute joints).
    pub position: Vec<f64>,
    /// Velocities.
    pub velocity: Vec<f64>,
    /// Efforts.
    pub effort: Vec<f64>,
}

/// `geometry_msgs/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity (m/s), child frame.
    pub linear: Vector3,
    /// Angular velocity (rad/s), child frame.
    pub angular: Vector3,
}

/// A row-major 6×6 covariance, `float64[36]` (as six rows: serde's arrays stop at 32).
pub type Covariance6 = [[f64; 6]; 6];

/// `geometry_msgs/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// Pose.
    pub pose: Pose,
    /// Covariance of (x, y, z, rotation about x, y, z).
    pub covariance: Covariance6,
}

/// `geometry_msgs/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// Twist.
    pub twist: Twist,
    /// Covariance.
    pub covariance: Covariance6,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Header; `frame_id` is the pose's frame (e.g. `odom`).
    pub header: Header,
    /// The twist's frame (e.g. `base_link`).
    pub child_frame_id: String,
    /// Pose of the child frame in `frame_id`.
    pub pose: PoseWithCovariance,
    /// Twist in the child frame.
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Pose.
    pub pose: Pose,
}

/// `sensor_msgs/NavSatStatus`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NavSatStatus {
    /// −1 no fix, 0 fix, 1 SBAS, 2 GBAS.
    pub status: i8,
    /// Constellations.
    pub service: u16,
}

/// `sensor_msgs/msg/NavSatFix`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NavSatFix {
    /// Header.
    pub header: Header,
    /// Fix status.
    pub status: NavSatStatus,
    /// Latitude (degrees).
    pub latitude: f64,
    /// Longitude (degrees).
    pub longitude: f64,
    /// Altitude above the WGS 84 ellipsoid (m).
    pub altitude: f64,
    /// Position covariance (m², ENU).
    pub position_covariance: [f64; 9],
    /// How the covariance is known.
    pub position_covariance_type: u8,
}

/// `geometry_msgs/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation `parent_from_child`.
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Header; `frame_id` is the parent.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's pose in the parent.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// Transforms.
    pub transforms: Vec<TransformStamped>,
}

/// Decode a CDR-encoded message with its encapsulation header.
///
/// # Errors
/// Too short, an encapsulation other than plain CDR, or a body that does not decode.
pub fn decode<T: DeserializeOwned>(data: &[u8]) -> Result<T, String> {
    let Some((head, body)) = data.split_first_chunk::<4>() else {
        return Err(format!("{} bytes: too short for a CDR message", data.len()));
    };
    let r = match head[..2] {
        [0, 1] => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        [0, 0] => cdr_encoding::from_bytes::<T, BigEndian>(body),
        _ => {
            return Err(format!(
                "encapsulation {:02x} {:02x} is not plain CDR (XCDR2 and parameter lists are not supported)",
                head[0], head[1]
            ));
        }
    };
    r.map(|(v, _)| v).map_err(|e| format!("does not decode as CDR: {e}"))
}

/// The parts of `Imu` and `Odometry` the import needs, read in place without the covariance
/// arrays it does not use (most of those messages' bytes) and without copying the strings.
/// CDR aligns each primitive to its size from the start of the body: the header is the stamp
/// (int32, uint32) and the frame id (uint32 length with its NUL, then the bytes); every field
/// after the strings is a `float64`, so each part starts 8-byte aligned and its offset follows
/// from the message definition: `Imu`: orientation (4), its covariance (9; the first is read),
/// angular velocity (3), covariance (9), linear acceleration (3), covariance (9); `Odometry`:
/// pose (7), covariance (36), twist (6), covariance (36). The tests check every part against
/// the full serde decoding.
pub mod fast {
    use super::{Pose, Quaternion, Time, Twist, Vector3};

    /// A header read in place.
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub struct HeaderRef<'a> {
        /// Stamp.
        pub stamp: Time,
        /// Frame, borrowed from the message.
        pub frame_id: &'a str,
    }

    /// What the import reads of an `Imu`.
    #[derive(Clone, Debug, PartialEq)]
    pub struct ImuPart<'a> {
        /// Header.
        pub header: HeaderRef<'a>,
        /// Orientation.
        pub orientation: Quaternion,
        /// `orientation_covariance[0]` (−1: no orientation).
        pub orientation_covariance0: f64,
        /// Angular velocity.
        pub angular_velocity: Vector3,
        /// Linear acceleration.
        pub linear_acceleration: Vector3,
    }

    /// What the import reads of an `Odometry`.
    #[derive(Clone, Debug, PartialEq)]
    pub struct OdometryPart<'a> {
        /// Header.
        pub header: HeaderRef<'a>,
        /// Child frame.
        pub child_frame_id: &'a str,
        /// Pose.
        pub pose: Pose,
        /// Twist.
        pub twist: Twist,
    }

    struct Cdr<'a> {
        body: &'a [u8],
        little: bool,
    }

    const SHORT: &str = "message too short";

    impl<'a> Cdr<'a> {
        fn new(data: &'a [u8]) -> Result<Self, String> {
            let Some((head, body)) = data.split_first_chunk::<4>() else {
                return Err(format!("{} bytes: too short for a CDR message", data.len()));
            };
            match head[..2] {
                [0, 1] => Ok(Self { body, little: true }),
                [0, 0] => Ok(Self { body, little: false }),
                _ => Err(format!(
                    "encapsulation {:02x} {:02x} is not plain CDR (XCDR2 and parameter lists are not supported)",
                    head[0], head[1]
                )),
            }
        }

        fn bytes<const N: usize>(&self, offset: usize) -> Result<[u8; N], String> {
            self.body
                .get(offset..)
                .and_then(|b| b.first_chunk::<N>())
                .copied()
                .ok_or_else(|| SHORT.to_owned())
        }

        fn u32_at(&self, offset: usize) -> Result<u32, String> {
            let b = self.bytes::<4>(offset)?;
            Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
        }

        fn f64_at(&self, offset: usize) -> Result<f64, String> {
            let b = self.bytes::<8>(offset)?;
            Ok(if self.little { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) })
        }

        fn f64s<const N: usize>(&self, offset: usize) -> Result<[f64; N], String> {
            let mut v = [0.0; N];
            for (i, x) in v.iter_mut().enumerate() {
                *x = self.f64_at(offset + 8 * i)?;
            }
            Ok(v)
        }

        /// A string at `offset` (4-aligned): its text and the offset after it.
        fn str_at(&self, offset: usize) -> Result<(&'a str, usize), String> {
            let n = usize::try_from(self.u32_at(offset)?).map_err(|_| SHORT.to_owned())?;
            let start = offset + 4;
            let raw = self.body.get(start..start + n).ok_or_else(|| SHORT.to_owned())?;
            // The length counts the terminating NUL.
            let text = match raw.split_last() {
                Some((0, text)) => text,
                Some(_) => return Err("a string without its terminating NUL".to_owned()),
                None => raw,
            };
            let text = core::str::from_utf8(text).map_err(|e| format!("a string that is not UTF-8: {e}"))?;
            Ok((text, start + n))
        }

        /// A `std_msgs/Header` at the start of the body, and the offset after it.
        fn header(&self) -> Result<(HeaderRef<'a>, usize), String> {
            let sec = i32::from_ne_bytes(self.u32_at(0)?.to_ne_bytes());
            let nanosec = self.u32_at(4)?;
            let (frame_id, end) = self.str_at(8)?;
            Ok((HeaderRef { stamp: Time { sec, nanosec }, frame_id }, end))
        }

        fn vector3(&self, offset: usize) -> Result<Vector3, String> {
            let [x, y, z] = self.f64s::<3>(offset)?;
            Ok(Vector3 { x, y, z })
        }

        fn quaternion(&self, offset: usize) -> Result<Quaternion, String> {
            let [x, y, z, w] = self.f64s::<4>(offset)?;
            Ok(Quaternion { x, y, z, w })
        }
    }

    fn align8(n: usize) -> usize {
        n.div_ceil(8) * 8
    }

    fn align4(n: usize) -> usize {
        n.div_ceil(4) * 4
    }

    /// Decode the parts of an `Imu`.
    ///
    /// # Errors
    /// As [`super::decode`].
    pub fn imu(data: &[u8]) -> Result<ImuPart<'_>, String> {
        let c = Cdr::new(data)?;
        let (header, n) = c.header()?;
        let o = align8(n);
        let orientation = c.quaternion(o)?;
        let cov0 = c.f64_at(o + 32)?;
        let angular_velocity = c.vector3(o + 32 + 72)?;
        let linear_acceleration = c.vector3(o + 32 + 72 + 24 + 72)?;
        c.f64_at(o + 32 + 72 + 24 + 72 + 24 + 64)?; // the message is complete
        Ok(ImuPart {
            header,
            orientation,
            orientation_covariance0: cov0,
            angular_velocity,
            linear_acceleration,
        })
    }

    /// Decode the parts of an `Odometry`.
    ///
    /// # Errors
    /// As [`super::decode`].
    pub fn odometry(data: &[u8]) -> Result<OdometryPart<'_>, String> {
        let c = Cdr::new(data)?;
        let (header, n) = c.header()?;
        let (child_frame_id, n) = c.str_at(align4(n))?;
        let o = align8(n);
        let pose = Pose { position: c.vector3(o)?, orientation: c.quaternion(o + 24)? };
        let t = o + 56 + 288;
        let twist = Twist { linear: c.vector3(t)?, angular: c.vector3(t + 24)? };
        c.f64_at(t + 48 + 280)?; // the message is complete
        Ok(OdometryPart { header, child_frame_id, pose, twist })
    }
}

/// Encode a message as little-endian CDR with its encapsulation header.
///
/// # Errors
/// Never for the types of this module (serde errors are passed on).
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, String> {
    let body = cdr_encoding::to_vec::<T, LittleEndian>(msg).map_err(|e| e.to_string())?;
    let mut v = Vec::with_capacity(body.len() + 4);
    v.extend_from_slice(&[0, 1, 0, 0]);
    v.extend_from_slice(&body);
    Ok(v)
}

/// The message types locfuse reads (the `schema name` of MCAP's ros2 profile).
pub mod types {
    /// IMU.
    pub const IMU: &str = "sensor_msgs/msg/Imu";
    /// Magnetometer.
    pub const MAGNETIC_FIELD: &str = "sensor_msgs/msg/MagneticField";
    /// Wheel joints.
    pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
    /// Wheel odometry (twist) or motion capture (pose).
    pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
    /// Motion capture.
    pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
    /// GNSS.
    pub const NAV_SAT_FIX: &str = "sensor_msgs/msg/NavSatFix";
    /// Transforms.
    pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
}

const SEP: &str = "================================================================================\n";

fn schema(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_owned();
    for (name, text) in deps {
        s.push_str(SEP);
        s.push_str("MSG: ");
        s.push_str(name);
        s.push('\n');
        s.push_str(text);
    }
    s
}

const HEADER: (&str, &str) = ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n");
const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
const QUATERNION: (&str, &str) = ("geometry_msgs/Quaternion", "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n");

/// The `ros2msg` schema text of a message type this module writes, `None` for others.
pub fn schema_text(type_name: &str) -> Option<String> {
    Some(match type_name {
        types::ODOMETRY => schema(
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
            &[
                HEADER,
                TIME,
                ("geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose pose\nfloat64[36] covariance\n"),
                (
                    "geometry_msgs/Pose",
                    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
                ),
                ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
                QUATERNION,
                ("geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist twist\nfloat64[36] covariance\n"),
                ("geometry_msgs/Twist", "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"),
                VECTOR3,
            ],
        ),
        types::TF_MESSAGE => schema(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                (
                    "geometry_msgs/TransformStamped",
                    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
                ),
                HEADER,
                TIME,
                (
                    "geometry_msgs/Transform",
                    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
                ),
                VECTOR3,
                QUATERNION,
            ],
        ),
        types::IMU => schema(
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
            &[HEADER, TIME, QUATERNION, VECTOR3],
        ),
        types::MAGNETIC_FIELD => schema(
            "std_msgs/Header header\ngeometry_msgs/Vector3 magnetic_field\nfloat64[9] magnetic_field_covariance\n",
            &[HEADER, TIME, VECTOR3],
        ),
        types::JOINT_STATE => schema(
            "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
            &[HEADER, TIME],
        ),
        types::POSE_STAMPED => schema(
            "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
            &[
                HEADER,
                TIME,
                (
                    "geometry_msgs/Pose",
                    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
                ),
                ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
                QUATERNION,
            ],
        ),
        types::NAV_SAT_FIX => schema(
            "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\nfloat64 longitude\nfloat64 altitude\nfloat64[9] position_covariance\nuint8 position_covariance_type\n",
            &[HEADER, TIME, ("sensor_msgs/NavSatStatus", "int8 status\nuint16 service\n")],
        ),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The byte layout of a `MagneticField`, built by hand from the CDR rules: the header's
    /// stamp, the frame string (length with its NUL), padding to 8 for the doubles, counted
    /// from the end of the encapsulation header.
    #[test]
    fn magnetic_field_layout_by_hand() {
        let mut b = vec![0u8, 1, 0, 0];
        b.extend_from_slice(&7i32.to_le_bytes());
        b.extend_from_slice(&9u32.to_le_bytes());
        b.extend_from_slice(&4u32.to_le_bytes()); // "mag" + NUL
        b.extend_from_slice(b"mag\0");
        // 16 bytes of body so far: already aligned to 8.
        for v in [1.5e-5, -2.0e-5, 4.0e-5] {
            b.extend_from_slice(&f64::to_le_bytes(v));
        }
        for i in 0..9 {
            b.extend_from_slice(&f64::to_le_bytes(f64::from(i)));
        }
        let m: MagneticField = decode(&b).unwrap();
        assert_eq!(m.header.stamp, Time { sec: 7, nanosec: 9 });
        assert_eq!(m.header.frame_id, "mag");
        assert_eq!(m.magnetic_field, Vector3 { x: 1.5e-5, y: -2.0e-5, z: 4.0e-5 });
        assert!(
            m.magnetic_field_covariance
                .iter()
                .enumerate()
                .all(|(i, c)| c.to_bits() == f64::from(u8::try_from(i).unwrap()).to_bits())
        );
        assert_eq!(encode(&m).unwrap(), b, "encoding gives the same bytes");
        // A frame name of 1 byte (length 2): 4 bytes of padding before the doubles.
        let mut c = vec![0u8, 1, 0, 0];
        c.extend_from_slice(&[0; 8]);
        c.extend_from_slice(&2u32.to_le_bytes());
        c.extend_from_slice(b"m\0");
        c.extend_from_slice(&[0; 2]);
        assert_eq!(c.len() - 4, 16);
        c.extend_from_slice(&[0; 8 * 12]);
        assert!(decode::<MagneticField>(&c).is_ok());
        c[14] = 0xAA; // ignored padding
        let big: Vec<u8> = {
            let mut d = vec![0u8, 0, 0, 0];
            d.extend_from_slice(&7i32.to_be_bytes());
            d.extend_from_slice(&9u32.to_be_bytes());
            d.extend_from_slice(&1u32.to_be_bytes());
            d.push(0);
            d.extend_from_slice(&[0; 3]);
            d.extend_from_slice(&f64::to_be_bytes(2.0));
            d.extend_from_slice(&[0; 8 * 11]);
            d
        };
        let m: MagneticField = decode(&big).unwrap();
        assert_eq!((m.header.stamp.sec, m.magnetic_field.x), (7, 2.0));
    }

    #[test]
    fn bad_messages_are_errors_not_panics() {
        let m = encode(&Odometry::default()).unwrap();
        for cut in 0..m.len() {
            assert!(decode::<Odometry>(&m[..cut]).is_err(), "cut at {cut}");
        }
        assert!(decode::<Odometry>(&m).is_ok());
        let mut x = m.clone();
        x[1] = 7;
        assert!(decode::<Odometry>(&x).unwrap_err().contains("not plain CDR"));
        // A sequence length far beyond the data.
        let mut j = encode(&JointState::default()).unwrap();
        let n = j.len();
        j[n - 16..n - 12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<JointState>(&j).is_err());
    }

    /// The fast decoders read the same values as the full ones, whatever the strings' lengths
    /// (and so the padding), in both byte orders; a cut message is an error.
    #[test]
    fn fast_decoders_agree_with_full_ones() {
        for len in 0..20 {
            let frame: String = "f".repeat(len);
            let imu = Imu {
                header: Header { stamp: Time { sec: 3, nanosec: 4 }, frame_id: frame.clone() },
                orientation: Quaternion { x: 0.1, y: 0.2, z: 0.3, w: 0.9 },
                orientation_covariance: [-1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
                angular_velocity: Vector3 { x: 1.5, y: -2.5, z: 3.5 },
                angular_velocity_covariance: [7.0; 9],
                linear_acceleration: Vector3 { x: -0.5, y: 9.5, z: 0.25 },
                linear_acceleration_covariance: [8.0; 9],
            };
            let odo = Odometry {
                header: Header { stamp: Time { sec: 5, nanosec: 6 }, frame_id: "odom".into() },
                child_frame_id: frame.clone(),
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Vector3 { x: 1.0, y: 2.0, z: 3.0 },
                        orientation: Quaternion { x: 0.5, y: 0.5, z: 0.5, w: 0.5 },
                    },
                    covariance: [[11.0; 6]; 6],
                },
                twist: TwistWithCovariance {
                    twist: Twist {
                        linear: Vector3 { x: 0.7, y: 0.0, z: 0.0 },
                        angular: Vector3 { x: 0.0, y: 0.0, z: -0.3 },
                    },
                    covariance: [[12.0; 6]; 6],
                },
            };
            for big in [false, true] {
                let (bi, bo) = if big {
                    let enc = |b: Vec<u8>| [vec![0, 0, 0, 0], b].concat();
                    (
                        enc(cdr_encoding::to_vec::<_, BigEndian>(&imu).unwrap()),
                        enc(cdr_encoding::to_vec::<_, BigEndian>(&odo).unwrap()),
                    )
                } else {
                    (encode(&imu).unwrap(), encode(&odo).unwrap())
                };
                let f = fast::imu(&bi).unwrap();
                let full: Imu = decode(&bi).unwrap();
                assert_eq!(
                    (f.header.stamp, f.header.frame_id),
                    (full.header.stamp, full.header.frame_id.as_str())
                );
                assert_eq!(
                    (f.orientation, f.angular_velocity, f.linear_acceleration),
                    (full.orientation, full.angular_velocity, full.linear_acceleration)
                );
                assert!(f.orientation_covariance0.to_bits() == full.orientation_covariance[0].to_bits());
                let g = fast::odometry(&bo).unwrap();
                let full: Odometry = decode(&bo).unwrap();
                assert_eq!(
                    (g.header.stamp, g.header.frame_id, g.child_frame_id, g.pose, g.twist),
                    (
                        full.header.stamp,
                        full.header.frame_id.as_str(),
                        full.child_frame_id.as_str(),
                        full.pose.pose,
                        full.twist.twist
                    )
                );
                assert!(
                    fast::imu(&bi[..bi.len() - 1]).is_err() && fast::odometry(&bo[..bo.len() - 1]).is_err()
                );
            }
        }
    }

    #[test]
    fn time_round_trip() {
        for t in [0i64, 1, -1, 1_432_235_498_025_043_042, -5_000_000_001] {
            assert_eq!(Time::from_nanos(t).unwrap().nanos(), t);
        }
        assert!(Time::from_nanos(i64::MAX).is_none());
    }

    #[test]
    fn schemas_name_every_dependency() {
        for t in [
            types::ODOMETRY,
            types::TF_MESSAGE,
            types::IMU,
            types::MAGNETIC_FIELD,
            types::JOINT_STATE,
            types::POSE_STAMPED,
            types::NAV_SAT_FIX,
        ] {
            let s = schema_text(t).unwrap();
            for line in s.lines().filter(|l| !l.starts_with('=') && !l.starts_with("MSG:")) {
                let ty = line.split(' ').next().unwrap().trim_end_matches("[]");
                let ty = ty.split('[').next().unwrap();
                if ty.contains('/') {
                    assert!(s.contains(&format!("MSG: {ty}\n")), "{t}: {ty} undefined");
                }
            }
        }
    }
}
