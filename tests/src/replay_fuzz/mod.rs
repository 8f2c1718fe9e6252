//! Fuzz bodies of the recorded-input readers: the ROS 2 MCAP reader
//! (`contextslam_mission::mcap_replay`) and the ROS 1 bag reader
//! (`contextslam_mission::rosbag_replay`), with the message decoders they share
//! (`contextslam_mission::ros_replay`). One file per target; what both assert is here:
//!
//! * [`check_fields`]: a decoder's [`FieldError`] names a field of the message it decodes;
//! * [`drain`]: a file opened as [`RosRecords`] (what `map --mcap`/`--bag` replay) and read to
//!   its end, with the invariants of the record stream the module docs give;
//! * [`Plan`]: a valid container built from structured input ([`RecordingInput`]), so the
//!   fuzzer reaches the decoders, the mounting look-up and the odometry interpolation through
//!   the file path, and the records can be compared with what was written;
//! * [`check_replay`]: the same file replayed by `replay_ros` (what `replay_mcap` and
//!   `replay_bag` call) on a small filter, agreeing with the record stream.

pub mod mcap_replay;
pub mod rosbag_replay;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use arbitrary::Arbitrary;
use contextslam_mission::carmen::{LaserRecord, Record};
use contextslam_mission::log_replay::{RecordSource, ReplayError, ReplayOptions};
use contextslam_mission::pose2d::{Pose2d, normalize_angle};
use contextslam_mission::ros_replay::{
    FieldError, OdomMessage, PlanarTransform, RosMessages, RosRecords, RosTopics, ScanMessage,
    TF_TOPICS, replay_ros,
};
use contextslam_mission::settings::Settings;
use contextslam_mission::timestamp::Timestamp;

/// Longest raw input a body takes (a recording's container and three payloads are read from
/// it; longer inputs add nothing the fuzzer cannot reach with these).
pub const MAX_INPUT: usize = 16 * 1024;

/// Most messages a structured recording holds.
const MAX_MESSAGES: usize = 24;

/// Most beams of a structured scan (the replay's limit is 1081; a few dozen reach every branch
/// of the reader while the small filter below stays fast).
const MAX_SCAN_BEAMS: usize = 48;

/// Most links of a structured transform message.
const MAX_LINKS: usize = 4;

/// A file under [`std::env::temp_dir`] unique to this process and call, removed when dropped
/// (the readers take a path: the bytes must be a file).
pub struct TempFile(PathBuf);

impl TempFile {
    /// Writes `bytes` to a new file named `contextslam-fuzz-<pid>-<n>.<ext>`.
    ///
    /// # Panics
    /// If the temporary directory cannot be written.
    #[must_use]
    pub fn new(ext: &str, bytes: &[u8]) -> Self {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let path =
            std::env::temp_dir().join(format!("contextslam-fuzz-{}-{n}.{ext}", std::process::id()));
        std::fs::write(&path, bytes).expect("the temporary recording is written");
        TempFile(path)
    }

    /// Its path.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        // Nothing to do if it is already gone.
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The committed configuration with a filter small enough to run per execution: 2
/// particles, a 40 m map of at most 512 tiles, short trajectory and text stores. The
/// reader does not see the filter's size; what the replay loop does with the records is the
/// same.
fn small_settings() -> &'static Settings {
    static SETTINGS: OnceLock<Settings> = OnceLock::new();
    SETTINGS.get_or_init(|| {
        let mut s = Settings::parse(
            include_str!("../../../config/contextslam.toml"),
            Path::new("config/contextslam.toml"),
        )
        .expect("the committed configuration parses");
        s.slam.particles = 2;
        s.slam.grid.width_m = 40.0;
        s.slam.grid.height_m = 40.0;
        s.slam.capacity.map_tiles = 512;
        s.slam.capacity.trajectory_nodes = 4096;
        s.slam.capacity.landmarks_per_particle = 8;
        s.slam.capacity.texts = 8;
        s.slam.validate().expect("the small configuration is valid");
        s
    })
}

/// The message kinds the replay decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `LaserScan`.
    Scan,
    /// `Odometry`.
    Odometry,
    /// `TFMessage`.
    Transforms,
}

/// The field paths a decoder may name, besides the per-transform ones of [`Kind::Transforms`]
/// (`transforms[i].` + a header field, `child_frame_id`, `transform.translation` or
/// `transform.rotation`). `time` is the wire format's pair of `Time` field names and
/// `ros1` whether it has a `header.seq` and an `(end)` check (ROS 1) or an
/// `encapsulation header` (CDR); `count` the transform count indices must be below.
fn known_field(kind: Kind, field: &str, time: [&str; 2], ros1: bool, count: Option<u32>) -> bool {
    let header = |f: &str| {
        f == format!("header.stamp.{}", time[0])
            || f == format!("header.stamp.{}", time[1])
            || f == "header.frame_id"
            || (ros1 && f == "header.seq")
    };
    if (ros1 && field == "(end)") || (!ros1 && field == "encapsulation header") {
        return true;
    }
    match kind {
        Kind::Scan => {
            header(field)
                || [
                    "angle_min",
                    "angle_max",
                    "angle_increment",
                    "time_increment",
                    "scan_time",
                    "range_min",
                    "range_max",
                    "ranges",
                    "intensities",
                ]
                .contains(&field)
        }
        Kind::Odometry => {
            header(field)
                || [
                    "child_frame_id",
                    "pose.pose.position.x",
                    "pose.pose.position.y",
                    "pose.pose.position.z",
                    "pose.pose.orientation",
                    "pose.covariance",
                    "twist.twist.linear.x",
                    "twist.twist.linear.y",
                    "twist.twist.linear.z",
                    "twist.twist.angular.x",
                    "twist.twist.angular.y",
                    "twist.twist.angular.z",
                    "twist.covariance",
                ]
                .contains(&field)
        }
        Kind::Transforms => {
            if field == "transforms" {
                return true;
            }
            let Some(rest) = field.strip_prefix("transforms[") else {
                return false;
            };
            let Some((index, sub)) = rest.split_once("].") else {
                return false;
            };
            // The index is one the message's count allows.
            let in_count = index
                .parse::<u32>()
                .is_ok_and(|i| count.is_some_and(|n| i < n));
            in_count
                && (header(sub)
                    || [
                        "child_frame_id",
                        "transform.translation",
                        "transform.rotation",
                    ]
                    .contains(&sub))
        }
    }
}

/// A decoder's error names a field of the message it decodes and says what is wrong.
///
/// # Panics
/// When it does not (the fuzz failure).
pub fn check_fields(
    kind: Kind,
    e: &FieldError,
    time: [&str; 2],
    ros1: bool,
    transform_count: Option<u32>,
) {
    assert!(!e.problem.is_empty(), "{e:?}");
    assert!(
        known_field(kind, &e.field, time, ros1, transform_count),
        "{kind:?}: the error names `{}`, not a field of the message: {e:?}",
        e.field
    );
}

/// What a format gives the generic checks below.
pub trait Format {
    /// The container reader.
    type M: RosMessages;
    /// The names of a `Time`'s two fields.
    const TIME: [&'static str; 2];
    /// ROS 1 serialization (`header.seq`, the `(end)` check) rather than CDR.
    const ROS1: bool;
    /// The file name extension (for the temporary file).
    const EXT: &'static str;
    /// The (topic, index, field) of a message error, `None` for any other error.
    fn message_error(e: &<Self::M as RosMessages>::Error) -> Option<(String, usize, String)>;
    /// The replay's error wrapping this format's error, if `e` is one.
    fn own_error(e: &ReplayError) -> bool;
    /// A `LaserScan` payload of `l` with `range_max`.
    fn scan(l: &LaserRecord, range_max: f32, big_endian: bool) -> Vec<u8>;
    /// An `Odometry` payload.
    fn odometry(t: Timestamp, pose: &Pose2d, tv: f64, rv: f64, big_endian: bool) -> Vec<u8>;
    /// A `TFMessage` payload.
    fn transforms(t: Timestamp, links: &[(&str, &str, Pose2d)], big_endian: bool) -> Vec<u8>;
    /// The container: the given messages, in order, on channels (connections) of the
    /// standard types for `/scan`, `/odom`, `/tf` and `/tf_static`, and an image type for
    /// `/camera`, except `wrong_type`'s, declared as another type; `chunk` is a chunk size
    /// hint for formats that have chunks.
    fn container(
        messages: &[(Topic, Timestamp, Vec<u8>)],
        wrong_type: Option<Topic>,
        chunk: u16,
    ) -> Vec<u8>;
    /// A probe of a payload's fields after any encapsulation header, `None` without one.
    fn probe(payload: &[u8]) -> Option<Probe<'_>>;
    /// The format's `LaserScan` decoder.
    fn decode_scan(payload: &[u8]) -> Result<ScanMessage, FieldError>;
    /// The format's `Odometry` decoder.
    fn decode_odometry(payload: &[u8]) -> Result<OdomMessage, FieldError>;
    /// The format's `TFMessage` decoder.
    fn decode_transforms(payload: &[u8]) -> Result<Vec<PlanarTransform>, FieldError>;
}

/// What the record stream of a file gave.
#[derive(Debug, Default)]
pub struct Drained {
    /// The records, in order.
    pub records: Vec<Record>,
    /// Each error's message (`Display`), in order, and whether the replay may skip it.
    pub errors: Vec<(String, bool)>,
    /// The stream's warnings at its end.
    pub warnings: Vec<String>,
    /// `RosRecords::open` refused the file with this message.
    pub open_error: Option<String>,
}

/// Opens `path` as the replay does and reads every record, asserting what holds for any file:
///
/// * an error (at open or later) and every warning starts with the path;
/// * records come in file order (their message positions strictly increase), a message error
///   names a later message than the last record, a topic and a field of the message kind read
///   there; after an error that cannot be skipped the stream ends;
/// * a laser record carries exactly the pose of the last odometry record before it (there is
///   one: scans before any odometry are dropped), `max_range` only when finite and positive
///   and then no `+Inf` reading left, a finite logger time and mounting heading;
/// * an odometry record's heading is finite, in [−π, π].
///
/// # Panics
/// When one of those fails (the fuzz failure).
pub fn drain<F: Format>(path: &Path, topics: &RosTopics) -> Drained {
    let file = path.display().to_string();
    let mut out = Drained::default();
    let mut source = match RosRecords::<F::M>::open(path, topics) {
        Ok(s) => s,
        Err(e) => {
            let message = e.to_string();
            assert!(message.starts_with(&file), "names the file: {message}");
            if let Some((topic, _, field)) = F::message_error(&e) {
                // The first pass decodes the first odometry message and every transform
                // message (whose count the error does not give: any index is allowed).
                let kind = if topic == topics.odom {
                    Kind::Odometry
                } else {
                    assert!(TF_TOPICS.contains(&topic.as_str()), "{message}");
                    Kind::Transforms
                };
                assert!(
                    known_field(kind, &field, F::TIME, F::ROS1, Some(u32::MAX)),
                    "{message}"
                );
            }
            out.open_error = Some(message);
            return out;
        }
    };
    let mut last_line = 0usize;
    let mut last_odometry: Option<Pose2d> = None;
    while let Some(item) = source.next_record() {
        match item {
            Ok(r) => {
                let line = match &r {
                    Record::Laser(l) => {
                        assert_eq!(
                            Some(l.odometry),
                            last_odometry,
                            "a scan carries the last odometry before it: {l:?}"
                        );
                        assert!(
                            l.max_range.is_none_or(|m| m.is_finite() && m > 0.0),
                            "{l:?}"
                        );
                        if l.max_range.is_some() {
                            assert!(!l.ranges.contains(&f32::INFINITY), "+Inf left: {l:?}");
                        }
                        assert!(l.logger_timestamp.is_finite(), "{l:?}");
                        assert!(l.laser_offset.theta.is_finite(), "{l:?}");
                        l.line
                    }
                    Record::Odometry(o) => {
                        assert!(
                            o.pose.theta.is_finite() && o.pose.theta.abs() <= std::f64::consts::PI,
                            "{o:?}"
                        );
                        last_odometry = Some(o.pose);
                        o.line
                    }
                    Record::Param { .. } => panic!("a ROS recording gave a CARMEN parameter"),
                };
                assert!(
                    line > last_line,
                    "record at message {line} after {last_line}"
                );
                last_line = line;
                out.records.push(r);
            }
            Err(e) => {
                let message = e.to_string();
                assert!(message.starts_with(&file), "names the file: {message}");
                let skippable = source.skippable(&e);
                if let Some((topic, index, field)) = F::message_error(&e) {
                    assert!(skippable, "a message error can be skipped: {message}");
                    assert!(index > last_line, "{message} after message {last_line}");
                    last_line = index;
                    // After the first pass only scans and odometry are decoded.
                    let kind = if topic == topics.scan {
                        Kind::Scan
                    } else {
                        assert_eq!(topic, topics.odom, "{message}");
                        Kind::Odometry
                    };
                    assert!(
                        known_field(kind, &field, F::TIME, F::ROS1, None),
                        "{message}"
                    );
                }
                out.errors.push((message, skippable));
                if !skippable {
                    assert!(
                        source.next_record().is_none(),
                        "nothing after a container error"
                    );
                    break;
                }
            }
        }
    }
    out.warnings = source.warnings();
    for w in &out.warnings {
        assert!(w.starts_with(&file), "a warning names the file: {w}");
    }
    out
}

/// A topic of a structured recording.
#[derive(Arbitrary, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// `/scan`.
    Scan,
    /// `/odom`.
    Odom,
    /// `/tf`.
    Tf,
    /// `/tf_static`.
    TfStatic,
    /// `/camera`, which the replay does not read.
    Camera,
}

impl Topic {
    /// Its name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Topic::Scan => "/scan",
            Topic::Odom => "/odom",
            Topic::Tf => "/tf",
            Topic::TfStatic => "/tf_static",
            Topic::Camera => "/camera",
        }
    }

    fn kind(self) -> Option<Kind> {
        match self {
            Topic::Scan => Some(Kind::Scan),
            Topic::Odom => Some(Kind::Odometry),
            Topic::Tf | Topic::TfStatic => Some(Kind::Transforms),
            Topic::Camera => None,
        }
    }
}

/// One reading of a structured scan.
#[derive(Arbitrary, Debug, Clone, Copy)]
enum RangeInput {
    /// Millimetres, 0 to 65.5 m.
    Millimetres(u16),
    /// REP 117's "no return".
    Infinity,
    /// Any `f32`.
    Bits(u32),
}

/// A frame name of a transform: the ones the messages use, or another.
#[derive(Arbitrary, Debug, Clone, Copy)]
enum FrameInput {
    BaseLink,
    Laser,
    Mount,
    Odom,
    Empty,
}

impl FrameInput {
    fn name(self) -> &'static str {
        match self {
            FrameInput::BaseLink => "base_link",
            FrameInput::Laser => "laser",
            FrameInput::Mount => "mount",
            FrameInput::Odom => "odom",
            FrameInput::Empty => "",
        }
    }
}

/// A pose in centimetres and milliradians (finite, any heading).
#[derive(Arbitrary, Debug, Clone, Copy)]
struct PoseInput {
    x_cm: i16,
    y_cm: i16,
    theta_mrad: i16,
}

impl PoseInput {
    fn pose(self) -> Pose2d {
        Pose2d::new(
            f64::from(self.x_cm) * 0.01,
            f64::from(self.y_cm) * 0.01,
            f64::from(self.theta_mrad) * 0.001,
        )
    }
}

/// A message's payload.
#[derive(Arbitrary, Debug, Clone)]
enum PayloadInput {
    /// A `LaserScan`: the first beam's angle (mrad), the increment (hundredths of a degree,
    /// or raw `f32` bits), the maximum range (30 m or raw bits), the readings.
    Scan {
        angle_min_mrad: i16,
        increment: Result<u8, u32>,
        range_max: Option<u32>,
        ranges: Vec<RangeInput>,
    },
    /// An `Odometry`: pose, forward and yaw velocity (cm/s, mrad/s).
    Odometry { pose: PoseInput, tv: i16, rv: i16 },
    /// A `TFMessage` of (parent, child, pose) links.
    Transforms(Vec<(FrameInput, FrameInput, PoseInput)>),
    /// Any bytes.
    Raw(Vec<u8>),
}

/// What is done to a built payload.
#[derive(Arbitrary, Debug, Clone, Copy)]
enum Damage {
    None,
    /// Cut to this many bytes (modulo its length).
    Truncate(u16),
    /// One byte (modulo the length) XORed with a non-zero mask.
    Flip(u16, u8),
    /// One byte too many.
    Append(u8),
}

/// One message of a structured recording.
#[derive(Arbitrary, Debug, Clone)]
struct MessageInput {
    topic: Topic,
    /// Milliseconds since the previous message (stamps go backwards too).
    step_ms: i16,
    big_endian: bool,
    payload: PayloadInput,
    damage: Damage,
}

/// A structured recording: messages on the known topics with fuzzed payloads and stamps.
#[derive(Arbitrary, Debug, Clone)]
pub struct RecordingInput {
    /// Seconds of the first stamp.
    start_s: u16,
    messages: Vec<MessageInput>,
    /// A topic whose channel is declared with another type.
    wrong_type: Option<Topic>,
    /// The chunk size hint (bags: chunks close at this many bytes).
    chunk: u16,
    /// Replay with `skip_bad_lines`.
    skip_bad_lines: bool,
    /// The filter's seed.
    seed: u8,
}

/// What a well-formed message of the right kind for its topic must read back as.
#[derive(Debug, Clone)]
enum Expected {
    Scan {
        stamp: Timestamp,
        angle_min: f32,
        angle_increment: f32,
        range_max: f32,
        ranges: Vec<f32>,
    },
    Odometry {
        stamp: Timestamp,
        pose: Pose2d,
        tv: f64,
        rv: f64,
    },
    /// A well-formed transform message (finite poses).
    Transforms,
}

/// A structured recording as written: the file and, per message, its topic and (when it is a
/// well-formed message of its topic's kind) what it must read back as.
pub struct Plan {
    /// The container's bytes.
    pub bytes: Vec<u8>,
    messages: Vec<(Topic, Option<Expected>)>,
    wrong_type: Option<Topic>,
    skip_bad_lines: bool,
    seed: u8,
}

impl Plan {
    /// Builds the file `input` describes, at most [`MAX_MESSAGES`] messages.
    #[must_use]
    pub fn build<F: Format>(input: &RecordingInput) -> Plan {
        let mut t = i64::from(input.start_s) * 1_000_000;
        let mut written = Vec::new();
        let mut messages = Vec::new();
        for m in input.messages.iter().take(MAX_MESSAGES) {
            // Stamps stay at or after 1970 so ROS 1's unsigned seconds hold them.
            t = (t + i64::from(m.step_ms) * 1000).max(0);
            let stamp = Timestamp(t);
            let (mut bytes, expected) = payload::<F>(&m.payload, stamp, m.big_endian);
            let damaged = damage(&mut bytes, m.damage);
            let matches = matches!(
                (&expected, m.topic.kind()),
                (Some(Expected::Scan { .. }), Some(Kind::Scan))
                    | (Some(Expected::Odometry { .. }), Some(Kind::Odometry))
                    | (Some(Expected::Transforms), Some(Kind::Transforms))
            );
            let clean = matches && !damaged && input.wrong_type != Some(m.topic);
            messages.push((m.topic, expected.filter(|_| clean)));
            written.push((m.topic, stamp, bytes));
        }
        Plan {
            bytes: F::container(&written, input.wrong_type, input.chunk),
            messages,
            wrong_type: input.wrong_type,
            skip_bad_lines: input.skip_bad_lines,
            seed: input.seed,
        }
    }

    /// Every message is well formed for its topic and every channel of the standard type.
    fn all_clean(&self) -> bool {
        self.wrong_type.is_none()
            && self
                .messages
                .iter()
                .all(|(topic, e)| *topic == Topic::Camera || e.is_some())
    }
}

fn payload<F: Format>(
    p: &PayloadInput,
    stamp: Timestamp,
    big_endian: bool,
) -> (Vec<u8>, Option<Expected>) {
    match p {
        PayloadInput::Scan {
            angle_min_mrad,
            increment,
            range_max,
            ranges,
        } => {
            let angle_min = f32::from(*angle_min_mrad) * 0.001;
            let angle_increment = match *increment {
                Ok(centidegrees) => (f32::from(centidegrees) * 0.01).to_radians(),
                Err(bits) => f32::from_bits(bits),
            };
            let range_max = range_max.map_or(30.0, f32::from_bits);
            let ranges: Vec<f32> = ranges
                .iter()
                .take(MAX_SCAN_BEAMS)
                .map(|r| match *r {
                    RangeInput::Millimetres(mm) => f32::from(mm) * 0.001,
                    RangeInput::Infinity => f32::INFINITY,
                    RangeInput::Bits(b) => f32::from_bits(b),
                })
                .collect();
            let l = LaserRecord {
                line: 0,
                ranges: ranges.clone(),
                angle_min,
                angle_increment,
                max_range: None,
                laser_offset: Pose2d::IDENTITY,
                odometry: Pose2d::IDENTITY,
                ipc_timestamp: stamp,
                logger_timestamp: 0.0,
            };
            (
                F::scan(&l, range_max, big_endian),
                Some(Expected::Scan {
                    stamp,
                    angle_min,
                    angle_increment,
                    range_max,
                    ranges,
                }),
            )
        }
        PayloadInput::Odometry { pose, tv, rv } => {
            let pose = pose.pose();
            let (tv, rv) = (f64::from(*tv) * 0.01, f64::from(*rv) * 0.001);
            (
                F::odometry(stamp, &pose, tv, rv, big_endian),
                Some(Expected::Odometry {
                    stamp,
                    pose,
                    tv,
                    rv,
                }),
            )
        }
        PayloadInput::Transforms(links) => {
            let links: Vec<(&str, &str, Pose2d)> = links
                .iter()
                .take(MAX_LINKS)
                .map(|(p, c, pose)| (p.name(), c.name(), pose.pose()))
                .collect();
            (
                F::transforms(stamp, &links, big_endian),
                Some(Expected::Transforms),
            )
        }
        PayloadInput::Raw(bytes) => (bytes.iter().copied().take(512).collect(), None),
    }
}

/// Applies `d`; whether the payload changed.
fn damage(bytes: &mut Vec<u8>, d: Damage) -> bool {
    match d {
        Damage::None => false,
        Damage::Truncate(n) => {
            let len = bytes.len();
            if len == 0 {
                return false;
            }
            bytes.truncate(usize::from(n) % len);
            true
        }
        Damage::Flip(at, mask) => {
            let len = bytes.len();
            if len == 0 || mask == 0 {
                return false;
            }
            bytes[usize::from(at) % len] ^= mask;
            true
        }
        Damage::Append(b) => {
            bytes.push(b);
            true
        }
    }
}

/// The structured recording's records against what was written:
///
/// * a record at message `k` comes from a message of its kind's topic, and when that message
///   was well formed it holds exactly what was written (stamps, x and y, velocities and
///   readings bit for bit, `+Inf` as the maximum range, the heading within 1e-9 rad);
/// * a well-formed message is never the one a message error names;
/// * when every message is well formed: the file opens iff it has a scan and an odometry
///   message; then every odometry message and every scan after the first odometry gives its
///   record (no errors), and the warning counts the scans dropped before it.
///
/// # Panics
/// When one of those fails (the fuzz failure).
pub fn check_plan<F: Format>(plan: &Plan, drained: &Drained) {
    for r in &drained.records {
        let line = match r {
            Record::Laser(l) => l.line,
            Record::Odometry(o) => o.line,
            Record::Param { .. } => unreachable!("checked by drain"),
        };
        let (topic, expected) = &plan.messages[line - 1];
        match (r, expected) {
            (Record::Laser(_), _) => assert_eq!(*topic, Topic::Scan, "{r:?}"),
            (Record::Odometry(_), _) => assert_eq!(*topic, Topic::Odom, "{r:?}"),
            (Record::Param { .. }, _) => {}
        }
        match (r, expected) {
            (
                Record::Laser(l),
                Some(Expected::Scan {
                    stamp,
                    angle_min,
                    angle_increment,
                    range_max,
                    ranges,
                }),
            ) => {
                assert_eq!(l.ipc_timestamp, *stamp);
                assert_eq!(l.angle_min.to_bits(), angle_min.to_bits());
                assert_eq!(l.angle_increment.to_bits(), angle_increment.to_bits());
                let max = (range_max.is_finite() && *range_max > 0.0).then_some(*range_max);
                assert_eq!(l.max_range.map(f32::to_bits), max.map(f32::to_bits));
                assert_eq!(l.ranges.len(), ranges.len(), "the message's reading count");
                for (k, (read, written)) in l.ranges.iter().zip(ranges).enumerate() {
                    let want = match max {
                        Some(m) if *written == f32::INFINITY => m,
                        _ => *written,
                    };
                    assert_eq!(read.to_bits(), want.to_bits(), "reading {k}: {l:?}");
                }
            }
            (
                Record::Odometry(o),
                Some(Expected::Odometry {
                    stamp,
                    pose,
                    tv,
                    rv,
                }),
            ) => {
                assert_eq!(o.ipc_timestamp, *stamp);
                assert_eq!((o.pose.x, o.pose.y, o.tv, o.rv), (pose.x, pose.y, *tv, *rv));
                assert!(
                    normalize_angle(o.pose.theta - pose.theta).abs() < 1e-9,
                    "heading {} written as {}",
                    o.pose.theta,
                    pose.theta
                );
            }
            _ => {}
        }
    }
    if plan.all_clean() {
        let has = |t: Topic| plan.messages.iter().any(|(topic, _)| *topic == t);
        let opens = has(Topic::Scan) && has(Topic::Odom);
        assert_eq!(
            drained.open_error.is_none(),
            opens,
            "a clean recording opens iff it has scans and odometry: {:?}",
            drained.open_error
        );
        if opens {
            assert!(drained.errors.is_empty(), "{:?}", drained.errors);
            let first_odom = plan
                .messages
                .iter()
                .position(|(t, _)| *t == Topic::Odom)
                .unwrap_or(plan.messages.len());
            let dropped = plan.messages[..first_odom]
                .iter()
                .filter(|(t, _)| *t == Topic::Scan)
                .count();
            let expected_records = plan
                .messages
                .iter()
                .enumerate()
                .filter(|(i, (t, _))| *t == Topic::Odom || (*t == Topic::Scan && *i > first_odom))
                .count();
            assert_eq!(drained.records.len(), expected_records);
            let counted = drained
                .warnings
                .iter()
                .any(|w| w.contains(&format!(": {dropped} scans on `/scan` came before")));
            assert_eq!(counted, dropped > 0, "{:?}", drained.warnings);
            // The laser's mounting is found or warned about per frame: every laser record
            // has a finite one (the transforms written are finite and the chain is short).
            for r in &drained.records {
                if let Record::Laser(l) = r {
                    assert!(l.laser_offset.is_finite(), "{l:?}");
                }
            }
        }
    }
    // A well-formed message of its topic's kind is never refused.
    for (message, _) in &drained.errors {
        for (k, (topic, expected)) in plan.messages.iter().enumerate() {
            if expected.is_some() {
                let at = format!("topic `{}` message {}:", topic.name(), k + 1);
                assert!(
                    !message.contains(&at),
                    "a well-formed message refused: {message}"
                );
            }
        }
    }
}

/// The structured recording replayed by `replay_ros` (what `replay_mcap`/`replay_bag` run),
/// on [`small_settings`], against its record stream:
///
/// * accepted: one trajectory pose per laser record, at its stamp, in order; as many readings
///   interpolated as `OdometrySync`'s documented rule gives ([`bracketed`]) (the odometry
///   records just before and after a reading bracket its stamp, strictly apart), the rest
///   kept; the
///   stream's warnings; with `skip_bad_lines`, one skipped line per skippable error, and
///   without, no error at all in the stream;
/// * refused: the message starts with the path; a reader error is the stream's first error
///   that stops the replay (or the open error); a filter or beam-count error names a laser
///   record's message; "no readings" only when the stream has no laser record.
///
/// # Panics
/// When one of those fails (the fuzz failure).
pub fn check_replay<F: Format>(path: &Path, plan: &Plan, drained: &Drained, topics: &RosTopics) {
    let options = ReplayOptions {
        seed: u64::from(plan.seed),
        skip_bad_lines: plan.skip_bad_lines,
        ..ReplayOptions::default()
    };
    let settings = small_settings();
    let lasers: Vec<&LaserRecord> = drained
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Laser(l) => Some(l),
            _ => None,
        })
        .collect();
    // What stops the replay: the open error, or the first error it may not skip.
    let stopping = drained.open_error.clone().or_else(|| {
        drained
            .errors
            .iter()
            .find(|(_, skippable)| !(plan.skip_bad_lines && *skippable))
            .map(|(m, _)| m.clone())
    });
    let file = path.display().to_string();
    match replay_ros::<F::M>(path, topics, settings, &options) {
        Ok(out) => {
            assert_eq!(stopping, None, "the replay went past an error");
            let stamps: Vec<Timestamp> = out.trajectory.iter().map(|(t, _)| *t).collect();
            let want: Vec<Timestamp> = lasers.iter().map(|l| l.ipc_timestamp).collect();
            assert_eq!(stamps, want, "one pose per reading, in order");
            assert_eq!(out.skipped_lines, drained.errors.len());
            assert_eq!(out.warnings, drained.warnings);
            let c = out.odometry_sync;
            assert_eq!(c.interpolated + c.kept, lasers.len());
            assert_eq!(c.interpolated, bracketed(&drained.records), "{c:?}");
        }
        Err(e) => {
            let message = e.to_string();
            assert!(message.starts_with(&file), "names the file: {message}");
            match &e {
                ReplayError::Filter { line, .. } | ReplayError::TooManyBeams { line, .. } => {
                    assert!(lasers.iter().any(|l| l.line == *line), "{message}");
                }
                ReplayError::NoReadings { .. } => {
                    assert!(lasers.is_empty(), "{message}");
                    assert_eq!(stopping, None, "{message}");
                }
                e if F::own_error(e) => {
                    assert_eq!(
                        Some(message),
                        stopping,
                        "the reader's error stops the replay"
                    );
                }
                other => panic!("unexpected replay error: {other}"),
            }
        }
    }
}

/// The readings whose odometry `OdometrySync` interpolates, from its module doc: those whose
/// stamp the odometry records around it in the stream bracket (`t0 ≤ t ≤ t1`, `t0 < t1`).
fn bracketed(records: &[Record]) -> usize {
    let mut before: Option<Timestamp> = None;
    let mut count = 0;
    for (i, r) in records.iter().enumerate() {
        match r {
            Record::Odometry(o) => before = Some(o.ipc_timestamp),
            Record::Laser(l) => {
                let after = records[i..].iter().find_map(|r| match r {
                    Record::Odometry(o) => Some(o.ipc_timestamp),
                    _ => None,
                });
                if let (Some(t0), Some(t1)) = (before, after)
                    && t0 <= l.ipc_timestamp
                    && l.ipc_timestamp <= t1
                    && t0 < t1
                {
                    count += 1;
                }
            }
            Record::Param { .. } => {}
        }
    }
    count
}

/// An independent reader of a few fields at known places, for the decoders' oracles: the
/// layout of the wire formats as their specifications give it (CDR aligns each primitive to
/// its size from the first byte after the encapsulation header; ROS 1 packs them).
pub struct Probe<'a> {
    body: &'a [u8],
    pos: usize,
    big_endian: bool,
    aligned: bool,
}

impl<'a> Probe<'a> {
    /// A probe of `body`.
    #[must_use]
    pub fn new(body: &'a [u8], big_endian: bool, aligned: bool) -> Self {
        Probe {
            body,
            pos: 0,
            big_endian,
            aligned,
        }
    }

    /// The next `N` bytes as a little-endian primitive, `None` past the end.
    pub fn raw<const N: usize>(&mut self) -> Option<[u8; N]> {
        if self.aligned {
            self.pos = self.pos.next_multiple_of(N);
        }
        let mut a: [u8; N] = self
            .body
            .get(self.pos..self.pos.checked_add(N)?)?
            .try_into()
            .ok()?;
        self.pos += N;
        if self.big_endian {
            a.reverse();
        }
        Some(a)
    }

    /// A `uint32`.
    pub fn u32(&mut self) -> Option<u32> {
        self.raw::<4>().map(u32::from_le_bytes)
    }

    /// A `float32`'s bits.
    pub fn f32_bits(&mut self) -> Option<u32> {
        self.u32()
    }

    /// A `float64`'s bits.
    pub fn f64_bits(&mut self) -> Option<u64> {
        self.raw::<8>().map(u64::from_le_bytes)
    }

    /// A string's bytes as written (a NUL included where the format has one).
    pub fn string(&mut self) -> Option<&'a [u8]> {
        let n = self.u32()? as usize;
        let s = self.body.get(self.pos..self.pos.checked_add(n)?)?;
        self.pos += n;
        Some(s)
    }

    /// Passes over `n` bytes (no alignment).
    pub fn skip(&mut self, n: usize) -> Option<()> {
        self.pos = self.pos.checked_add(n).filter(|&p| p <= self.body.len())?;
        Some(())
    }

    /// Bytes not read yet.
    #[must_use]
    pub fn left(&self) -> usize {
        self.body.len().saturating_sub(self.pos)
    }
}

/// A ROS time as the readers' documented microseconds: rounded to the nearest, half up.
#[must_use]
pub fn micros(sec: i64, nanosec: u32) -> Timestamp {
    Timestamp(sec * 1_000_000 + (i64::from(nanosec) + 500) / 1000)
}

/// The header a probe reads: the stamp and the frame's bytes as written.
fn probe_header<F: Format>(p: &mut Probe<'_>) -> Option<(i64, u32, Vec<u8>)> {
    if F::ROS1 {
        p.u32()?;
    }
    let sec = p.u32()?;
    let sec = if F::ROS1 {
        i64::from(sec)
    } else {
        i64::from(sec as i32)
    };
    let nanosec = p.u32()?;
    let frame = p.string()?;
    Some((sec, nanosec, frame.to_vec()))
}

/// A string's text as the decoder must give it: CDR's counts a terminating NUL.
fn text<F: Format>(written: &[u8]) -> &[u8] {
    if F::ROS1 {
        written
    } else {
        written.split_last().map_or(&[][..], |(_, t)| t)
    }
}

/// The three decoders on the raw bytes: no panic; an error names a field of the message
/// ([`check_fields`]); an accepted message holds what an independent reading of the fields
/// at their specified places ([`Probe`]) finds there: the stamp (nanoseconds below 10⁹, to
/// the nearest microsecond), the frame names, the scan's angles, maximum range and readings
/// bit for bit and as many readings as its count says (and, in ROS 1, nothing after the
/// intensities), the odometry's x, y and velocities, one transform per counted entry with its
/// frames and translation; every heading finite, in [−π, π].
///
/// # Panics
/// When one of those fails (the fuzz failure).
pub fn check_decoders<F: Format>(data: &[u8]) {
    let probe = || F::probe(data).expect("a decoded message has its header");
    let heading = |theta: f64| {
        assert!(
            theta.is_finite() && theta.abs() <= std::f64::consts::PI,
            "{theta}"
        )
    };
    match F::decode_scan(data) {
        Ok(s) => {
            let mut p = probe();
            let (sec, nanosec, frame) = probe_header::<F>(&mut p).expect("a header");
            assert!(nanosec < 1_000_000_000);
            assert_eq!(s.stamp, micros(sec, nanosec));
            assert_eq!(s.frame_id.as_bytes(), text::<F>(&frame));
            let floats: Vec<u32> = (0..7).map(|_| p.f32_bits().expect("7 floats")).collect();
            assert_eq!(s.angle_min.to_bits(), floats[0]);
            assert_eq!(s.angle_increment.to_bits(), floats[2]);
            assert_eq!(s.range_max.to_bits(), floats[6]);
            let n = p.u32().expect("the reading count");
            assert_eq!(
                s.ranges.len(),
                n as usize,
                "as many readings as the count says"
            );
            for (k, r) in s.ranges.iter().enumerate() {
                assert_eq!(r.to_bits(), p.f32_bits().expect("a reading"), "reading {k}");
            }
            let intensities = p.u32().expect("the intensity count") as usize;
            p.skip(
                intensities
                    .checked_mul(4)
                    .expect("a count within the payload"),
            )
            .expect("the intensities");
            if F::ROS1 {
                assert_eq!(p.left(), 0, "nothing follows the last field");
            }
        }
        Err(e) => check_fields(Kind::Scan, &e, F::TIME, F::ROS1, None),
    }
    match F::decode_odometry(data) {
        Ok(o) => {
            let mut p = probe();
            let (sec, nanosec, _) = probe_header::<F>(&mut p).expect("a header");
            assert_eq!(o.stamp, micros(sec, nanosec));
            let child = p.string().expect("the child frame");
            assert_eq!(o.child_frame_id.as_bytes(), text::<F>(child));
            let v: Vec<u64> = (0..7).map(|_| p.f64_bits().expect("the pose")).collect();
            assert_eq!((o.pose.x.to_bits(), o.pose.y.to_bits()), (v[0], v[1]));
            heading(o.pose.theta);
            (0..36).for_each(|_| {
                p.f64_bits().expect("the pose covariance");
            });
            let t: Vec<u64> = (0..6).map(|_| p.f64_bits().expect("the twist")).collect();
            assert_eq!((o.tv.to_bits(), o.rv.to_bits()), (t[0], t[5]));
        }
        Err(e) => check_fields(Kind::Odometry, &e, F::TIME, F::ROS1, None),
    }
    let count = F::probe(data).and_then(|mut p| p.u32());
    match F::decode_transforms(data) {
        Ok(ts) => {
            let mut p = probe();
            assert_eq!(
                Some(ts.len()),
                p.u32().map(|n| n as usize),
                "one per counted entry"
            );
            for t in &ts {
                let (_, _, parent) = probe_header::<F>(&mut p).expect("a header");
                let child = p.string().expect("the child frame").to_vec();
                assert_eq!(t.parent.as_bytes(), text::<F>(&parent));
                assert_eq!(t.child.as_bytes(), text::<F>(&child));
                let v: Vec<u64> = (0..7)
                    .map(|_| p.f64_bits().expect("the transform"))
                    .collect();
                assert_eq!((t.pose.x.to_bits(), t.pose.y.to_bits()), (v[0], v[1]));
                heading(t.pose.theta);
            }
        }
        Err(e) => check_fields(Kind::Transforms, &e, F::TIME, F::ROS1, count),
    }
}

/// The body both targets run (see the targets' docs): the decoders on the bytes, the bytes as
/// a file, and the structured recording they describe, built, drained and replayed.
pub fn body<F: Format>(data: &[u8]) {
    let data = &data[..data.len().min(MAX_INPUT)];
    let topics = RosTopics::default();
    check_decoders::<F>(data);
    let raw = TempFile::new(F::EXT, data);
    drain::<F>(raw.path(), &topics);
    drop(raw);
    let Ok(input) = RecordingInput::arbitrary_take_rest(arbitrary::Unstructured::new(data)) else {
        return;
    };
    let plan = Plan::build::<F>(&input);
    let file = TempFile::new(F::EXT, &plan.bytes);
    let drained = drain::<F>(file.path(), &topics);
    check_plan::<F>(&plan, &drained);
    check_replay::<F>(file.path(), &plan, &drained, &topics);
}

/// Whether the structured recording `data` describes (as [`body`] reads it) replays through
/// `replay_ros` with at least one reading's odometry interpolated: what the corpus test
/// asks of the committed corpus, so that it keeps reaching the decoders, the replay loop and
/// the interpolation through the file path, not only the container's errors.
#[must_use]
pub fn interpolates<F: Format>(data: &[u8]) -> bool {
    let data = &data[..data.len().min(MAX_INPUT)];
    let Ok(input) = RecordingInput::arbitrary_take_rest(arbitrary::Unstructured::new(data)) else {
        return false;
    };
    let plan = Plan::build::<F>(&input);
    let file = TempFile::new(F::EXT, &plan.bytes);
    let options = ReplayOptions {
        seed: u64::from(plan.seed),
        skip_bad_lines: plan.skip_bad_lines,
        ..ReplayOptions::default()
    };
    replay_ros::<F::M>(
        file.path(),
        &RosTopics::default(),
        small_settings(),
        &options,
    )
    .is_ok_and(|out| out.odometry_sync.interpolated > 0)
}
