//! What the two ROS recording readers share: the ROS 2 MCAP reader ([`crate::mcap_replay`])
//! and the ROS 1 bag reader (`crate::rosbag_replay`, with the `rosbag` feature) differ only in
//! their container and in how a message's fields are laid out in bytes (CDR or ROS 1
//! serialization). Everything above that is here, written once:
//!
//! * the three messages the replay reads (`sensor_msgs/LaserScan`, `nav_msgs/Odometry`,
//!   `tf2_msgs/TFMessage`), decoded field by field through a [`FieldReader`] that each wire
//!   format implements, with the stamp and the quaternion's yaw converted the same way;
//! * the first pass over a recording (every channel's type checked against its topic's role,
//!   the transforms collected, the odometry's base frame found, missing topics refused) and the
//!   laser's mounting looked up through the chain of transforms;
//! * the record stream the replay loop reads ([`RosRecords`], a [`RecordSource`]): messages in
//!   file order, each scan with the last odometry before it (interpolated at its stamp later by
//!   [`crate::odometry_sync::OdometrySync`], as a CARMEN log's are), `+Inf` ranges as the
//!   maximum range, the warnings for scans without odometry or without a mounting.

use crate::carmen::{LaserRecord, OdomRecord, Record};
use crate::log_replay::{RecordSource, ReplayError, ReplayOptions, ReplayOutput};
use crate::pose2d::Pose2d;
use crate::settings::Settings;
use crate::timestamp::Timestamp;
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::path::Path;

/// The topics the laser's pose on the robot is looked up in.
pub const TF_TOPICS: [&str; 2] = ["/tf_static", "/tf"];

/// The base frame assumed when the odometry's `child_frame_id` is empty (REP 105's name).
const DEFAULT_BASE_FRAME: &str = "base_link";

/// Longest chain of transforms followed from the laser's frame to the base frame: a robot
/// description is a few links deep; a longer chain is a loop in the tree.
const MAX_TF_DEPTH: usize = 64;

/// Which topics hold the scans and the odometry.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RosTopics {
    /// The laser scan topic.
    pub scan: String,
    /// The odometry topic.
    pub odom: String,
}

impl Default for RosTopics {
    fn default() -> Self {
        RosTopics {
            scan: "/scan".into(),
            odom: "/odom".into(),
        }
    }
}

/// What a topic's messages are to the replay.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Laser scans.
    Scan,
    /// Odometry.
    Odometry,
    /// Transforms (`/tf`, `/tf_static`).
    Transforms,
}

impl RosTopics {
    /// The role of `topic`, if the replay reads it.
    #[must_use]
    pub fn role(&self, topic: &str) -> Option<Role> {
        if topic == self.scan {
            Some(Role::Scan)
        } else if topic == self.odom {
            Some(Role::Odometry)
        } else if TF_TOPICS.contains(&topic) {
            Some(Role::Transforms)
        } else {
            None
        }
    }
}

/// A problem in one message's payload, before the message it is in is known.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    /// The field being read, as a path into the message (`ranges`, `header.stamp.nanosec`).
    pub field: String,
    /// What is wrong.
    pub problem: String,
}

impl FieldError {
    /// A problem with `field`.
    pub fn new(field: &str, problem: impl Into<String>) -> Self {
        FieldError {
            field: field.to_string(),
            problem: problem.into(),
        }
    }
}

/// A problem in one message, placed in the recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageError {
    /// The message's topic.
    pub topic: String,
    /// 1-based position of the message in the file, counting messages of every topic.
    pub index: usize,
    /// The field and what is wrong with it.
    pub error: FieldError,
}

/// A ROS time (seconds and nanoseconds, `nanosec` below 10⁹) as the project's integer
/// microseconds, rounded to the nearest (half up): exact for stamps that were whole
/// microseconds, as CARMEN's are. ROS 2's seconds are signed 32-bit, ROS 1's unsigned: both
/// fit the `i64` taken here.
pub fn stamp_micros(sec: i64, nanosec: u32) -> Result<Timestamp, String> {
    if nanosec >= 1_000_000_000 {
        return Err(format!("{nanosec} is not below 1000000000"));
    }
    Ok(Timestamp(
        sec * 1_000_000 + (i64::from(nanosec) + 500) / 1000,
    ))
}

/// The heading of a quaternion's rotation about the vertical (ZYX yaw). Written with the
/// squared components rather than `1 − 2(y² + z²)` so a quaternion that is not exactly unit
/// (rounded on the way to the file) gives the same angle.
pub fn yaw(x: f64, y: f64, z: f64, w: f64, field: &str) -> Result<f64, FieldError> {
    let norm2 = x * x + y * y + z * z + w * w;
    if !(norm2.is_finite() && norm2 > 1e-12) {
        return Err(FieldError::new(
            field,
            format!("quaternion ({x}, {y}, {z}, {w}) is not a rotation"),
        ));
    }
    Ok((2.0 * (w * z + x * y)).atan2(w * w + x * x - y * y - z * z))
}

/// The bytes of one serialized message and the read position in them: the primitives both
/// wire formats share (CDR aligns each to its own size, ROS 1 packs them).
pub struct Bytes<'a> {
    body: &'a [u8],
    pos: usize,
    big_endian: bool,
    aligned: bool,
}

impl<'a> Bytes<'a> {
    /// `body` read in the given byte order, each primitive aligned to its size (relative to
    /// the first byte of `body`) when `aligned`.
    #[must_use]
    pub fn new(body: &'a [u8], big_endian: bool, aligned: bool) -> Self {
        Bytes {
            body,
            pos: 0,
            big_endian,
            aligned,
        }
    }

    /// Bytes not read yet.
    #[must_use]
    pub fn left(&self) -> usize {
        self.body.len() - self.pos
    }

    /// Takes `n` bytes, after padding to `align` if this format aligns.
    pub fn take(&mut self, n: usize, align: usize, field: &str) -> Result<&'a [u8], FieldError> {
        let start = if self.aligned {
            self.pos.next_multiple_of(align)
        } else {
            self.pos
        };
        let end = start.checked_add(n).filter(|&e| e <= self.body.len());
        let Some(end) = end else {
            return Err(FieldError::new(
                field,
                format!(
                    "needs {n} bytes at offset {start} but the payload ends at {}",
                    self.body.len()
                ),
            ));
        };
        self.pos = end;
        Ok(&self.body[start..end])
    }

    /// `N` bytes of one primitive, little-endian whatever the file's order.
    pub fn array<const N: usize>(&mut self, field: &str) -> Result<[u8; N], FieldError> {
        let bytes = self.take(N, N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(bytes);
        if self.big_endian {
            a.reverse();
        }
        Ok(a)
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &str) -> Result<u32, FieldError> {
        self.array::<4>(field).map(u32::from_le_bytes)
    }
}

/// Reads the fields of one serialized message in order. Each wire format (CDR, ROS 1) gives
/// its [`Bytes`] and the few things in which it differs; the message decoders below are
/// written once against it.
pub trait FieldReader<'a> {
    /// The names of a `Time`'s seconds and nanoseconds in this ROS version.
    const TIME_FIELDS: [&'static str; 2];
    /// Whether a string's length counts a terminating NUL that follows its text.
    const NUL_TERMINATED: bool;

    /// The message's bytes.
    fn bytes(&mut self) -> &mut Bytes<'a>;
    /// Reads what a `Header` holds before its stamp (`prefix.header.` is its path).
    fn before_stamp(&mut self, prefix: &str) -> Result<(), FieldError>;
    /// A `Time`'s seconds.
    fn seconds(&mut self, field: &str) -> Result<i64, FieldError>;
    /// Checks what follows the last field.
    fn end(&mut self) -> Result<(), FieldError>;

    /// `std_msgs/Header`: its stamp (as microseconds) and `frame_id`; `prefix` is the path to
    /// the header in the message (`transforms[0].`), for the field names of errors.
    fn header(&mut self, prefix: &str) -> Result<(Timestamp, String), FieldError> {
        self.before_stamp(prefix)?;
        let [sec, nsec] = Self::TIME_FIELDS;
        let nsec_field = format!("{prefix}header.stamp.{nsec}");
        let sec = self.seconds(&format!("{prefix}header.stamp.{sec}"))?;
        let nanosec = self.bytes().u32(&nsec_field)?;
        let stamp = stamp_micros(sec, nanosec).map_err(|p| FieldError::new(&nsec_field, p))?;
        let frame = self.string(&format!("{prefix}header.frame_id"))?;
        Ok((stamp, frame))
    }

    /// A string: a `uint32` length, then the text (and its NUL where the format has one; a
    /// length of 0, which some CDR writers use for the empty string, is accepted too).
    fn string(&mut self, field: &str) -> Result<String, FieldError> {
        let n = self.count(field, 1)?;
        let bytes = self.bytes().take(n, 1, field)?;
        let text = match bytes.split_last() {
            _ if !Self::NUL_TERMINATED => bytes,
            None => &[][..],
            Some((0, text)) => text,
            Some(_) => {
                return Err(FieldError::new(
                    field,
                    format!("string of length {n} does not end with a NUL byte"),
                ));
            }
        };
        String::from_utf8(text.to_vec()).map_err(|_| FieldError::new(field, "string is not UTF-8"))
    }

    /// A `float32`.
    fn f32(&mut self, field: &str) -> Result<f32, FieldError> {
        self.bytes().array::<4>(field).map(f32::from_le_bytes)
    }

    /// A `float64`.
    fn f64(&mut self, field: &str) -> Result<f64, FieldError> {
        self.bytes().array::<8>(field).map(f64::from_le_bytes)
    }

    /// A sequence's or string's element count, checked against the bytes left (at least
    /// `element_bytes` each) so that a bad length is reported as such and never allocates.
    fn count(&mut self, field: &str, element_bytes: usize) -> Result<usize, FieldError> {
        let bytes = self.bytes();
        let n = bytes.u32(field)? as usize;
        let needed = n.saturating_mul(element_bytes);
        if needed > bytes.left() {
            return Err(FieldError::new(
                field,
                format!(
                    "length {n} needs at least {needed} bytes but only {} are left in the message",
                    bytes.left()
                ),
            ));
        }
        Ok(n)
    }

    /// Passes over `n` primitives of `size` bytes each (an array kept unread).
    fn skip(&mut self, n: usize, size: usize, field: &str) -> Result<(), FieldError> {
        self.bytes()
            .take(n.saturating_mul(size), size, field)
            .map(|_| ())
    }

    /// A `float32[]`.
    fn f32_sequence(&mut self, field: &str) -> Result<Vec<f32>, FieldError> {
        let n = self.count(field, 4)?;
        (0..n).map(|_| self.f32(field)).collect()
    }

    /// `geometry_msgs/Quaternion` as a yaw.
    fn quaternion_yaw(&mut self, field: &str) -> Result<f64, FieldError> {
        let x = self.f64(field)?;
        let y = self.f64(field)?;
        let z = self.f64(field)?;
        let w = self.f64(field)?;
        yaw(x, y, z, w, field)
    }
}

/// The fields of a `sensor_msgs/LaserScan` the replay uses.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanMessage {
    /// Header stamp.
    pub stamp: Timestamp,
    /// The laser's frame.
    pub frame_id: String,
    /// Angle of the first beam (rad).
    pub angle_min: f32,
    /// Angle between beams (rad).
    pub angle_increment: f32,
    /// The sensor's maximum range (m).
    pub range_max: f32,
    /// The readings (m).
    pub ranges: Vec<f32>,
}

/// Decodes a `sensor_msgs/LaserScan` (intensities are checked, not kept).
pub fn laser_scan<'a, R: FieldReader<'a>>(r: &mut R) -> Result<ScanMessage, FieldError> {
    let (stamp, frame_id) = r.header("")?;
    let angle_min = r.f32("angle_min")?;
    let _angle_max = r.f32("angle_max")?;
    let angle_increment = r.f32("angle_increment")?;
    let _time_increment = r.f32("time_increment")?;
    let _scan_time = r.f32("scan_time")?;
    let _range_min = r.f32("range_min")?;
    let range_max = r.f32("range_max")?;
    let ranges = r.f32_sequence("ranges")?;
    let n_intensities = r.count("intensities", 4)?;
    r.skip(n_intensities, 4, "intensities")?;
    r.end()?;
    Ok(ScanMessage {
        stamp,
        frame_id,
        angle_min,
        angle_increment,
        range_max,
        ranges,
    })
}

/// The fields of a `nav_msgs/Odometry` the replay uses.
#[derive(Clone, Debug, PartialEq)]
pub struct OdomMessage {
    /// Header stamp.
    pub stamp: Timestamp,
    /// The robot's frame (the pose is of this frame).
    pub child_frame_id: String,
    /// x, y and yaw of the pose.
    pub pose: Pose2d,
    /// Forward velocity (m/s).
    pub tv: f64,
    /// Yaw rate (rad/s).
    pub rv: f64,
}

/// Decodes a `nav_msgs/Odometry` (the two 6×6 covariances are checked, not kept).
pub fn odometry<'a, R: FieldReader<'a>>(r: &mut R) -> Result<OdomMessage, FieldError> {
    let (stamp, _frame) = r.header("")?;
    let child_frame_id = r.string("child_frame_id")?;
    let x = r.f64("pose.pose.position.x")?;
    let y = r.f64("pose.pose.position.y")?;
    let _z = r.f64("pose.pose.position.z")?;
    let theta = r.quaternion_yaw("pose.pose.orientation")?;
    r.skip(36, 8, "pose.covariance")?;
    let tv = r.f64("twist.twist.linear.x")?;
    let _vy = r.f64("twist.twist.linear.y")?;
    let _vz = r.f64("twist.twist.linear.z")?;
    let _wx = r.f64("twist.twist.angular.x")?;
    let _wy = r.f64("twist.twist.angular.y")?;
    let rv = r.f64("twist.twist.angular.z")?;
    r.skip(36, 8, "twist.covariance")?;
    r.end()?;
    Ok(OdomMessage {
        stamp,
        child_frame_id,
        pose: Pose2d::new(x, y, theta),
        tv,
        rv,
    })
}

/// One transform of a `tf2_msgs/TFMessage`, projected to the plane.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarTransform {
    /// The parent frame.
    pub parent: String,
    /// The child frame.
    pub child: String,
    /// The child's pose in the parent.
    pub pose: Pose2d,
}

/// Decodes a `tf2_msgs/TFMessage`.
pub fn tf_message<'a, R: FieldReader<'a>>(r: &mut R) -> Result<Vec<PlanarTransform>, FieldError> {
    // A TransformStamped takes at least 4 + 4 + 4 (stamp, frame length) + 4 (child length)
    // + 56 (seven doubles) bytes in either format: the bound that keeps a bad count from
    // allocating.
    let n = r.count("transforms", 72)?;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let prefix = format!("transforms[{i}].");
        let (_stamp, parent) = r.header(&prefix)?;
        let child = r.string(&format!("{prefix}child_frame_id"))?;
        let field = format!("{prefix}transform.translation");
        let x = r.f64(&field)?;
        let y = r.f64(&field)?;
        let _z = r.f64(&field)?;
        let theta = r.quaternion_yaw(&format!("{prefix}transform.rotation"))?;
        out.push(PlanarTransform {
            parent,
            child,
            pose: Pose2d::new(x, y, theta),
        });
    }
    r.end()?;
    Ok(out)
}

/// What a channel (MCAP) or connection (bag) declares its messages to be.
pub trait ChannelType {
    /// Why this channel cannot carry the messages of `role` (its encoding or type), if so.
    fn type_problem(&self, role: Role) -> Option<String>;
}

/// One message of a recording, as its container gives it.
pub struct RawMessage<'a> {
    /// The channel's (connection's) id: each is checked once.
    pub channel: u32,
    /// The topic.
    pub topic: &'a str,
    /// When the recorder received it (ns).
    pub log_time: u64,
    /// The serialized message.
    pub data: &'a [u8],
    /// What the channel declares.
    pub declared: &'a dyn ChannelType,
}

/// A recording's container: its messages in file order, and the errors of its format.
pub trait RosMessages: Sized {
    /// Why the recording cannot be read.
    type Error: std::error::Error + Into<ReplayError>;
    /// Reads one payload's fields.
    type Reader<'a>: FieldReader<'a>;
    /// The laser scan type's name in this ROS version (for messages to a person).
    const LASER_SCAN: &'static str;

    /// Opens the recording at `path` (named `file` in errors) at its first message.
    fn open(path: &Path, file: &str) -> Result<Self, Self::Error>;
    /// A reader of one message's payload.
    fn reader(payload: &[u8]) -> Result<Self::Reader<'_>, FieldError>;
    /// The next message in file order, `None` at the end.
    fn next_message(&mut self) -> Option<Result<RawMessage<'_>, Self::Error>>;
    /// Bytes of the file read so far (the progress bar's position).
    fn bytes_read(&self) -> u64;
    /// A topic whose channel cannot carry what the replay reads from it.
    fn topic_error(file: &str, topic: &str, problem: String) -> Self::Error;
    /// A topic the replay needs without a message; `present` lists the topics with some.
    fn missing_topic(file: &str, topic: &str, present: String) -> Self::Error;
    /// One message that cannot be decoded.
    fn message_error(file: &str, e: MessageError) -> Self::Error;
    /// Whether the replay may go on past this error (with `skip_bad_lines`).
    fn skippable(error: &Self::Error) -> bool;

    /// Decodes a laser scan payload.
    fn decode_scan(payload: &[u8]) -> Result<ScanMessage, FieldError> {
        laser_scan(&mut Self::reader(payload)?)
    }
    /// Decodes an odometry payload.
    fn decode_odometry(payload: &[u8]) -> Result<OdomMessage, FieldError> {
        odometry(&mut Self::reader(payload)?)
    }
    /// Decodes a transform payload.
    fn decode_transforms(payload: &[u8]) -> Result<Vec<PlanarTransform>, FieldError> {
        tf_message(&mut Self::reader(payload)?)
    }
}

/// The pose of `frame` in `base` through the transform tree (child → (parent, pose in the
/// parent)), if a chain links them.
#[must_use]
pub fn extrinsic(
    parents: &HashMap<String, (String, Pose2d)>,
    base: &str,
    frame: &str,
) -> Option<Pose2d> {
    let mut pose = Pose2d::IDENTITY;
    let mut at = frame;
    for _ in 0..MAX_TF_DEPTH {
        if at == base {
            return Some(pose);
        }
        let (parent, in_parent) = parents.get(at)?;
        pose = in_parent.compose(&pose);
        at = parent;
    }
    None
}

/// The laser's pose on the robot, from what the first pass found.
struct Mounting {
    /// child frame → (parent frame, child's pose in the parent); the first transform given
    /// for a child is kept (the mounting of a sensor does not move).
    parents: HashMap<String, (String, Pose2d)>,
    /// The odometry's `child_frame_id` in its first message.
    base_frame: String,
    /// Laser frame → its pose on the robot (`None`: no transform, identity used).
    found: HashMap<String, Option<Pose2d>>,
    /// Scans taken at the robot's origin for want of a transform, per laser frame.
    without: BTreeMap<String, usize>,
}

impl Mounting {
    fn laser_offset(&mut self, frame: &str) -> Pose2d {
        let found = match self.found.get(frame) {
            Some(found) => *found,
            None => {
                let found = extrinsic(&self.parents, &self.base_frame, frame);
                self.found.insert(frame.to_string(), found);
                found
            }
        };
        found.unwrap_or_else(|| {
            *self.without.entry(frame.to_string()).or_default() += 1;
            Pose2d::IDENTITY
        })
    }
}

/// The first pass: every channel's type checked against its topic's role, every transform,
/// the base frame, and the scan and odometry topics required (so a foreign or truncated file
/// is refused before any mapping).
fn survey<M: RosMessages>(
    path: &Path,
    file: &str,
    topics: &RosTopics,
) -> Result<Mounting, M::Error> {
    let mut messages = M::open(path, file)?;
    let mut parents = HashMap::new();
    let mut base_frame = None;
    let mut seen_scan = false;
    let mut present = BTreeSet::new();
    let mut checked = HashSet::new();
    let mut index = 0usize;
    while let Some(m) = messages.next_message() {
        let m = m?;
        index += 1;
        if !present.contains(m.topic) {
            present.insert(m.topic.to_string());
        }
        let role = topics.role(m.topic);
        if let Some(role) = role
            && checked.insert(m.channel)
            && let Some(problem) = m.declared.type_problem(role)
        {
            return Err(M::topic_error(file, m.topic, problem));
        }
        let failed = |error| {
            M::message_error(
                file,
                MessageError {
                    topic: m.topic.to_string(),
                    index,
                    error,
                },
            )
        };
        match role {
            Some(Role::Scan) => seen_scan = true,
            Some(Role::Odometry) if base_frame.is_none() => {
                base_frame = Some(M::decode_odometry(m.data).map_err(failed)?.child_frame_id);
            }
            Some(Role::Transforms) => {
                for t in M::decode_transforms(m.data).map_err(failed)? {
                    parents.entry(t.child).or_insert((t.parent, t.pose));
                }
            }
            Some(Role::Odometry) | None => {}
        }
    }
    let missing = |topic: &str| {
        let present = if present.is_empty() {
            "none".into()
        } else {
            present.iter().cloned().collect::<Vec<_>>().join(", ")
        };
        M::missing_topic(file, topic, present)
    };
    if !seen_scan {
        return Err(missing(&topics.scan));
    }
    let Some(base_frame) = base_frame else {
        return Err(missing(&topics.odom));
    };
    Ok(Mounting {
        parents,
        base_frame: if base_frame.is_empty() {
            DEFAULT_BASE_FRAME.into()
        } else {
            base_frame
        },
        found: HashMap::new(),
        without: BTreeMap::new(),
    })
}

/// The state of the record stream apart from the container.
struct Stream {
    file: String,
    topics: RosTopics,
    mounting: Mounting,
    /// 1-based position of the current message (all topics counted).
    index: usize,
    /// The first message's log time (ns): CARMEN's logger time counts from the start.
    first_log_time: Option<u64>,
    last_odometry: Option<Pose2d>,
    before_odometry: usize,
}

impl Stream {
    /// The record a message gives, if any.
    fn record<M: RosMessages>(&mut self, m: &RawMessage<'_>) -> Result<Option<Record>, M::Error> {
        self.index += 1;
        let start = *self.first_log_time.get_or_insert(m.log_time);
        let failed = |error| {
            M::message_error(
                &self.file,
                MessageError {
                    topic: m.topic.to_string(),
                    index: self.index,
                    error,
                },
            )
        };
        match self.topics.role(m.topic) {
            Some(Role::Scan) => {
                let scan = M::decode_scan(m.data).map_err(failed)?;
                // Seconds since the first message (negative if the log time steps back).
                let since_start = (i128::from(m.log_time) - i128::from(start)) as f64 * 1e-9;
                Ok(self.laser(scan, since_start).map(Record::Laser))
            }
            Some(Role::Odometry) => {
                let o = M::decode_odometry(m.data).map_err(failed)?;
                self.last_odometry = Some(o.pose);
                Ok(Some(Record::Odometry(OdomRecord {
                    line: self.index,
                    pose: o.pose,
                    tv: o.tv,
                    rv: o.rv,
                    ipc_timestamp: o.stamp,
                })))
            }
            Some(Role::Transforms) | None => Ok(None),
        }
    }

    /// A scan as a CARMEN reading, with the last odometry before it (`None` before any).
    fn laser(&mut self, scan: ScanMessage, since_start: f64) -> Option<LaserRecord> {
        let Some(odometry) = self.last_odometry else {
            self.before_odometry += 1;
            return None;
        };
        // REP 117: +Inf is "no return"; the replay's no-return test is "at or beyond the
        // maximum range", so it becomes the maximum range (when the message gives one).
        let max_range =
            (scan.range_max.is_finite() && scan.range_max > 0.0).then_some(scan.range_max);
        let mut ranges = scan.ranges;
        if let Some(m) = max_range {
            for r in ranges.iter_mut().filter(|r| **r == f32::INFINITY) {
                *r = m;
            }
        }
        Some(LaserRecord {
            line: self.index,
            ranges,
            angle_min: scan.angle_min,
            angle_increment: scan.angle_increment,
            max_range,
            laser_offset: self.mounting.laser_offset(&scan.frame_id),
            odometry,
            ipc_timestamp: scan.stamp,
            logger_timestamp: since_start,
        })
    }
}

/// The laser and odometry records of a ROS recording, in file order (see the module docs).
pub struct RosRecords<M> {
    messages: M,
    stream: Stream,
    done: bool,
}

impl<M: RosMessages> RosRecords<M> {
    /// Opens the recording at `path`, in two passes: [`survey`] reads it all first.
    pub fn open(path: &Path, topics: &RosTopics) -> Result<Self, M::Error> {
        let file = path.display().to_string();
        let mounting = survey::<M>(path, &file, topics)?;
        let messages = M::open(path, &file)?;
        Ok(RosRecords {
            messages,
            stream: Stream {
                file,
                topics: topics.clone(),
                mounting,
                index: 0,
                first_log_time: None,
                last_odometry: None,
                before_odometry: 0,
            },
            done: false,
        })
    }
}

impl<M: RosMessages> RecordSource for RosRecords<M> {
    type Error = M::Error;

    fn next_record(&mut self) -> Option<Result<Record, M::Error>> {
        while !self.done {
            let m = match self.messages.next_message()? {
                Ok(m) => m,
                Err(e) => {
                    // A container error: nothing after it can be trusted to be read.
                    self.done = true;
                    return Some(Err(e));
                }
            };
            match self.stream.record::<M>(&m) {
                Ok(Some(r)) => return Some(Ok(r)),
                Ok(None) => {}
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }

    fn bytes_read(&self) -> u64 {
        self.messages.bytes_read()
    }

    fn skippable(&self, error: &M::Error) -> bool {
        M::skippable(error)
    }

    fn readings_wanted(&self) -> String {
        format!(
            "`{}` messages on `{}`",
            M::LASER_SCAN,
            self.stream.topics.scan
        )
    }

    fn warnings(&self) -> Vec<String> {
        let s = &self.stream;
        let mut w = Vec::new();
        if s.before_odometry > 0 {
            w.push(format!(
                "{}: {} scans on `{}` came before the first odometry message on `{}` and were dropped (no pose for them)",
                s.file, s.before_odometry, s.topics.scan, s.topics.odom
            ));
        }
        for (frame, n) in &s.mounting.without {
            w.push(format!(
                "{}: no transform from `{}` to the laser frame `{frame}` in {}: {n} scans taken with the laser at the robot's origin",
                s.file,
                s.mounting.base_frame,
                TF_TOPICS.join(" or ")
            ));
        }
        w
    }
}

/// Replays the ROS recording at `path` exactly as [`crate::log_replay::replay_carmen`]
/// replays a CARMEN log.
pub fn replay_ros<M: RosMessages>(
    path: &Path,
    topics: &RosTopics,
    settings: &Settings,
    options: &ReplayOptions,
) -> Result<ReplayOutput, ReplayError> {
    replay_ros_recorded::<M>(path, topics, settings, options, None)
}

/// [`replay_ros`], writing to `record` as it goes
/// ([`crate::log_replay::replay_recorded`]).
pub fn replay_ros_recorded<M: RosMessages>(
    path: &Path,
    topics: &RosTopics,
    settings: &Settings,
    options: &ReplayOptions,
    record: Option<&mut crate::mcap_recording::Recorder>,
) -> Result<ReplayOutput, ReplayError> {
    crate::log_replay::replay_recorded(
        path,
        settings,
        options,
        || RosRecords::<M>::open(path, topics).map_err(Into::into),
        record,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tf_chain_composes_from_the_laser_up_to_the_base() {
        let mut parents = HashMap::new();
        parents.insert(
            "mount".to_string(),
            (
                "base_link".to_string(),
                Pose2d::new(1.0, 0.0, std::f64::consts::FRAC_PI_2),
            ),
        );
        parents.insert(
            "laser".to_string(),
            ("mount".to_string(), Pose2d::new(0.5, 0.0, 0.0)),
        );
        // The laser is 0.5 m along the mount's x, which points along the base's y.
        let p = extrinsic(&parents, "base_link", "laser").unwrap();
        assert!(
            (p.x - 1.0).abs() < 1e-12 && (p.y - 0.5).abs() < 1e-12,
            "{p:?}"
        );
        assert!((p.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(
            extrinsic(&parents, "base_link", "base_link"),
            Some(Pose2d::IDENTITY)
        );
        assert_eq!(extrinsic(&parents, "base_link", "camera"), None);
        // A loop in the tree ends the walk instead of spinning.
        parents.insert("base_link".into(), ("laser".into(), Pose2d::IDENTITY));
        assert_eq!(extrinsic(&parents, "odom", "laser"), None);
    }

    #[test]
    fn stamps_round_to_the_nearest_microsecond() {
        assert_eq!(stamp_micros(70, 180_000_000), Ok(Timestamp(70_180_000)));
        assert_eq!(stamp_micros(1, 499), Ok(Timestamp(1_000_000)));
        assert_eq!(stamp_micros(1, 500), Ok(Timestamp(1_000_001)));
        assert_eq!(stamp_micros(1, 999_999_999), Ok(Timestamp(2_000_000)));
        assert_eq!(stamp_micros(-1, 0), Ok(Timestamp(-1_000_000)));
        // ROS 1's unsigned seconds past 2038 (beyond an i32).
        assert_eq!(
            stamp_micros(i64::from(u32::MAX), 0),
            Ok(Timestamp(4_294_967_295_000_000))
        );
        assert!(stamp_micros(0, 1_000_000_000).is_err());
    }

    #[test]
    fn yaw_of_a_scaled_quaternion_is_the_same() {
        let t = 0.7f64;
        let (s, c) = ((t / 2.0).sin(), (t / 2.0).cos());
        let a = yaw(0.0, 0.0, s, c, "q").unwrap();
        let b = yaw(0.0, 0.0, 3.0 * s, 3.0 * c, "q").unwrap();
        assert!((a - t).abs() < 1e-12 && (b - t).abs() < 1e-12);
        assert!(yaw(0.0, 0.0, 0.0, 0.0, "q").is_err());
        assert!(yaw(f64::NAN, 0.0, 0.0, 1.0, "q").is_err());
    }

    #[test]
    fn topics_have_their_roles() {
        let t = RosTopics {
            scan: "/base_scan".into(),
            odom: "/odom".into(),
        };
        assert_eq!(t.role("/base_scan"), Some(Role::Scan));
        assert_eq!(t.role("/scan"), None);
        assert_eq!(t.role("/odom"), Some(Role::Odometry));
        assert_eq!(t.role("/tf"), Some(Role::Transforms));
        assert_eq!(t.role("/tf_static"), Some(Role::Transforms));
    }
}
