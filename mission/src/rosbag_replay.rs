//! Reads a ROS 1 recording (bag format 2.0) as the same laser and odometry records a CARMEN log
//! gives, so `contextslam map --bag` maps it through the one replay loop of
//! [`crate::log_replay`]. Only the container and the ROS 1 byte layout are here; what is read
//! and how it becomes records is shared with the MCAP reader ([`crate::ros_replay`]):
//!
//! * the scan topic (default `/scan`), `sensor_msgs/LaserScan`: one laser reading per
//!   message, stamped with its header stamp;
//! * the odometry topic (default `/odom`), `nav_msgs/Odometry`: x, y and the yaw of the pose's
//!   quaternion, the forward and yaw velocities;
//! * `/tf` and `/tf_static`, `tf2_msgs/TFMessage` (or `tf/tfMessage`, its pre-tf2 name with
//!   the same definition): only for the laser's pose on the robot.
//!
//! Every connection on those topics must declare the expected type, with the MD5 of its
//! standard definition (a bag stores both): another type, or another definition under the same
//! name, is refused naming the topic and both.
//!
//! Order: messages are taken as the bag's chunks hold them, chunk after chunk in file order,
//! which is the order the recorder received them in (each message's record time is that
//! receipt time, so this is also its time order for a bag written by `rosbag record`). Nothing
//! is sorted, as for a CARMEN log or an MCAP file: a bag rewritten out of time order by another
//! tool is replayed as written, and each scan still gets its odometry interpolated at its own
//! stamp where the odometry messages around it in the file bracket it
//! ([`crate::odometry_sync::OdometrySync`]).
//!
//! ROS 1 serialization: little-endian, packed (no alignment), strings a `uint32` length and
//! their bytes (no NUL), arrays a `uint32` count, `Header` = `seq`, `stamp` (`uint32` seconds
//! and nanoseconds), `frame_id`. A message must end with its last field.
//!
//! The container is read by the `rosbag` crate (chunks compressed with bz2 or lz4 included).
//! It maps the file into memory, so the bag must not be written to while it is replayed.

use crate::log_replay::{ReplayError, ReplayOptions, ReplayOutput};
use crate::ros_replay::{
    Bytes, ChannelType, FieldError, FieldReader, MessageError, RawMessage, Role, RosMessages,
    RosRecords, RosTopics, replay_ros,
};
use crate::settings::Settings;
use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};
use std::collections::{HashMap, VecDeque};
use std::fs::File;
use std::io::Read;
use std::path::Path;

/// The type name of a laser scan message.
pub const LASER_SCAN: &str = "sensor_msgs/LaserScan";
/// The type name of an odometry message.
pub const ODOMETRY: &str = "nav_msgs/Odometry";
/// The type name of a transform message.
pub const TF_MESSAGE: &str = "tf2_msgs/TFMessage";
/// The name of the transform message before tf2 (ROS Groovy and earlier bags), with the same
/// definition and MD5 as [`TF_MESSAGE`].
pub const TF_MESSAGE_BEFORE_TF2: &str = "tf/tfMessage";

/// The MD5 sums of the standard definitions (what `rosmsg md5` prints; unchanged since the
/// messages were introduced).
pub const LASER_SCAN_MD5: &str = "90c7ef2dc6895d81024acba2ac42f369";
/// See [`LASER_SCAN_MD5`].
pub const ODOMETRY_MD5: &str = "cd5e73d190d741a2f92e81eda573aca7";
/// See [`LASER_SCAN_MD5`].
pub const TF_MESSAGE_MD5: &str = "94810edda583a504dfda3829e70d7eec";

/// The first line of a bag of format 2.0.
const VERSION_LINE: &[u8] = b"#ROSBAG V2.0\n";

/// How much of the file's start is read to find the bag header record (4096 bytes in every
/// bag `rosbag` writes; a longer header is refused as not a bag).
const HEADER_LIMIT: u64 = 1 << 16;

/// Which topics hold the scans (`sensor_msgs/LaserScan`) and the odometry
/// (`nav_msgs/Odometry`).
pub type BagTopics = RosTopics;

/// Why a bag cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file cannot be opened or read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The bag.
        file: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a well-formed bag of format 2.0 (not a bag, truncated, unindexed,
    /// corrupt).
    #[error("{file}: not a readable ROS bag: {reason}")]
    Container {
        /// The bag.
        file: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A topic's connection declares another message type than the replay reads there.
    #[error("{file}: topic `{topic}`: {problem}")]
    Topic {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
        /// What is wrong with it (both types named).
        problem: String,
    },
    /// A topic the replay needs has no message in the bag.
    #[error("{file}: no messages on topic `{topic}` (topics with messages: {present})")]
    MissingTopic {
        /// The bag.
        file: String,
        /// The topic looked for.
        topic: String,
        /// The topics the bag has messages on, comma-separated.
        present: String,
    },
    /// One message's payload is malformed.
    #[error("{file}: topic `{topic}` message {index}: field `{field}`: {problem}")]
    Message {
        /// The bag.
        file: String,
        /// The message's topic.
        topic: String,
        /// 1-based position of the message in the bag, counting messages of every topic.
        index: usize,
        /// The field, as a path into the message (`ranges`, `header.stamp.nsecs`, ...).
        field: String,
        /// What is wrong with it.
        problem: String,
    },
}

/// Reads one ROS 1 serialized message.
pub struct Ros1<'a>(Bytes<'a>);

impl<'a> Ros1<'a> {
    /// A reader of `payload`.
    #[must_use]
    pub fn new(payload: &'a [u8]) -> Self {
        Ros1(Bytes::new(payload, false, false))
    }
}

impl<'a> FieldReader<'a> for Ros1<'a> {
    /// ROS 1's `time`.
    const TIME_FIELDS: [&'static str; 2] = ["secs", "nsecs"];
    const NUL_TERMINATED: bool = false;

    fn bytes(&mut self) -> &mut Bytes<'a> {
        &mut self.0
    }

    fn before_stamp(&mut self, prefix: &str) -> Result<(), FieldError> {
        self.0.u32(&format!("{prefix}header.seq")).map(|_| ())
    }

    fn seconds(&mut self, field: &str) -> Result<i64, FieldError> {
        self.0.u32(field).map(i64::from)
    }

    fn end(&mut self) -> Result<(), FieldError> {
        // Nothing pads a ROS 1 message: bytes after its last field mean the lengths inside it
        // do not describe it.
        match self.0.left() {
            0 => Ok(()),
            n => Err(FieldError::new(
                "(end)",
                format!("{n} bytes follow the last field"),
            )),
        }
    }
}

/// A connection record: the topic and what it declares.
struct Connection {
    topic: String,
    message_type: String,
    /// Lower-case hex, as `rosbag info` prints it.
    md5sum: String,
}

impl Connection {
    fn new(c: &rosbag::record_types::Connection<'_>) -> Self {
        Connection {
            topic: c.topic.to_string(),
            message_type: c.tp.to_string(),
            md5sum: c.md5sum.iter().map(|b| format!("{b:02x}")).collect(),
        }
    }
}

impl ChannelType for Connection {
    fn type_problem(&self, role: Role) -> Option<String> {
        let (expected, md5) = match role {
            Role::Scan => (LASER_SCAN, LASER_SCAN_MD5),
            Role::Odometry => (ODOMETRY, ODOMETRY_MD5),
            Role::Transforms => (TF_MESSAGE, TF_MESSAGE_MD5),
        };
        let t = &self.message_type;
        let named = t == expected || (role == Role::Transforms && t == TF_MESSAGE_BEFORE_TF2);
        if !named {
            Some(format!("carries `{t}`, expected `{expected}`"))
        } else if self.md5sum != md5 {
            Some(format!(
                "carries `{t}` with definition MD5 {}, but the standard `{expected}` has {md5}: another definition under the same name, which this reader cannot decode",
                self.md5sum
            ))
        } else {
            None
        }
    }
}

/// One message of the chunk being read.
struct Pending {
    connection: u32,
    time: u64,
    data: Vec<u8>,
}

/// A bag's messages, chunk after chunk in file order.
pub struct BagFile {
    file: String,
    bag: RosBag,
    /// Where each chunk record starts, in file order.
    chunks: Vec<u64>,
    next_chunk: usize,
    /// Where the index section starts (the end of the chunks).
    index_pos: u64,
    connections: HashMap<u32, Connection>,
    /// The current chunk's messages not handed out yet (copied out: a compressed chunk's
    /// bytes live only as long as its record).
    pending: VecDeque<Pending>,
    /// The message last handed out.
    current: Option<Pending>,
}

impl BagFile {
    fn container(&self, reason: String) -> BagError {
        BagError::Container {
            file: self.file.clone(),
            reason,
        }
    }

    /// Reads the chunk record at `pos` into `pending`.
    fn load_chunk(&mut self, pos: u64) -> Result<(), BagError> {
        let mut records = self.bag.chunk_records();
        let chunk = match records.seek(pos).map(|()| records.next()) {
            Ok(Some(Ok(ChunkRecord::Chunk(chunk)))) => chunk,
            Ok(Some(Ok(ChunkRecord::IndexData(_)))) => {
                return Err(self.container(format!(
                    "the index puts a chunk at byte {pos}, where an index record is"
                )));
            }
            Ok(Some(Err(e))) | Err(e) => {
                return Err(self.container(format!("the chunk at byte {pos}: {e}")));
            }
            Ok(None) => {
                return Err(self.container(format!(
                    "the index puts a chunk at byte {pos}, after the last one"
                )));
            }
        };
        for record in chunk.messages() {
            match record {
                Ok(MessageRecord::MessageData(m)) => self.pending.push_back(Pending {
                    connection: m.conn_id,
                    time: m.time,
                    data: m.data.to_vec(),
                }),
                Ok(MessageRecord::Connection(c)) => {
                    self.connections
                        .entry(c.id)
                        .or_insert_with(|| Connection::new(&c));
                }
                Err(e) => {
                    return Err(BagError::Container {
                        file: self.file.clone(),
                        reason: format!("in the chunk at byte {pos}: {e}"),
                    });
                }
            }
        }
        Ok(())
    }
}

/// Where the bag's index starts, after checking what the `rosbag` crate takes on trust: it
/// slices the file from the end of the bag header record to `index_pos` and from there to the
/// end, which panics in a bag cut short by a crash or a copy (`index_pos` beyond the end) or
/// never closed by its recorder (`index_pos` 0).
fn index_position(path: &Path, file: &str) -> Result<u64, BagError> {
    let io = |source| BagError::Io {
        file: file.to_string(),
        source,
    };
    let container = |reason: String| BagError::Container {
        file: file.to_string(),
        reason,
    };
    let f = File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut head = Vec::new();
    f.take(HEADER_LIMIT).read_to_end(&mut head).map_err(io)?;
    let Some(rest) = head.strip_prefix(VERSION_LINE) else {
        let first_line = String::from_utf8_lossy(head.split(|&b| b == b'\n').next().unwrap_or(&[]))
            .chars()
            .take(40)
            .collect::<String>();
        return Err(container(
            if first_line.starts_with("#ROSBAG") || first_line.starts_with("#ROSRECORD") {
                format!("it is a bag of format `{first_line}`; only `#ROSBAG V2.0` is read")
            } else {
                "it does not start with `#ROSBAG V2.0`".into()
            },
        ));
    };
    let truncated = || container("it ends inside its bag header record".into());
    let u32_at = |at: usize| -> Option<usize> {
        let b = rest.get(at..at.checked_add(4)?)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    // The bag header record: header length, header fields, data length, data (padding).
    let header_len = u32_at(0).ok_or_else(truncated)?;
    let mut header = rest.get(4..4 + header_len).ok_or_else(truncated)?;
    let data_len = u32_at(4 + header_len).ok_or_else(truncated)?;
    let chunks_start = (VERSION_LINE.len() + 4 + header_len + 4 + data_len) as u64;
    let mut index_pos = None;
    while let Some((field_len, after)) = header.split_first_chunk::<4>() {
        let field_len = u32::from_le_bytes(*field_len) as usize;
        let Some(field) = after.get(..field_len) else {
            return Err(container("its bag header record is malformed".into()));
        };
        if let Some(value) = field.strip_prefix(b"index_pos=") {
            let value = <[u8; 8]>::try_from(value)
                .map_err(|_| container("its header's index_pos is not 8 bytes".into()))?;
            index_pos = Some(u64::from_le_bytes(value));
        }
        header = &after[field_len..];
    }
    let index_pos = index_pos.ok_or_else(|| container("its header has no index_pos".into()))?;
    if index_pos == 0 {
        return Err(container(
            "it has no index (index_pos 0): the recorder did not close the bag (`rosbag reindex` writes its index)".into(),
        ));
    }
    if index_pos < chunks_start {
        return Err(container(format!(
            "its header puts the index at byte {index_pos}, before the header's own end at byte {chunks_start}"
        )));
    }
    if index_pos > len {
        return Err(container(format!(
            "it is truncated: its header puts the index at byte {index_pos}, but the file has {len} bytes"
        )));
    }
    Ok(index_pos)
}

impl RosMessages for BagFile {
    type Error = BagError;
    type Reader<'a> = Ros1<'a>;
    const LASER_SCAN: &'static str = LASER_SCAN;

    fn open(path: &Path, file: &str) -> Result<Self, BagError> {
        let index_pos = index_position(path, file)?;
        let bag = RosBag::new(path).map_err(|source| match source.kind() {
            // What the crate says of a header it cannot parse.
            std::io::ErrorKind::InvalidData => BagError::Container {
                file: file.to_string(),
                reason: source.to_string(),
            },
            _ => BagError::Io {
                file: file.to_string(),
                source,
            },
        })?;
        let mut connections = HashMap::new();
        let mut chunks = Vec::new();
        for record in bag.index_records() {
            match record {
                Ok(IndexRecord::Connection(c)) => {
                    connections.insert(c.id, Connection::new(&c));
                }
                Ok(IndexRecord::ChunkInfo(info)) => chunks.push(info.chunk_pos),
                Ok(IndexRecord::IndexData(_)) => {}
                Err(e) => {
                    return Err(BagError::Container {
                        file: file.to_string(),
                        reason: format!("its index (from byte {index_pos}): {e}"),
                    });
                }
            }
        }
        // Chunks are read through the index: one it does not list would be skipped silently.
        if chunks.len() != bag.get_chunk_count() as usize {
            return Err(BagError::Container {
                file: file.to_string(),
                reason: format!(
                    "its header counts {} chunks but its index lists {}",
                    bag.get_chunk_count(),
                    chunks.len()
                ),
            });
        }
        chunks.sort_unstable();
        Ok(BagFile {
            file: file.to_string(),
            bag,
            chunks,
            next_chunk: 0,
            index_pos,
            connections,
            pending: VecDeque::new(),
            current: None,
        })
    }

    fn reader(payload: &[u8]) -> Result<Ros1<'_>, FieldError> {
        Ok(Ros1::new(payload))
    }

    fn next_message(&mut self) -> Option<Result<RawMessage<'_>, BagError>> {
        loop {
            if let Some(m) = self.pending.pop_front() {
                let Some(connection) = self.connections.get(&m.connection) else {
                    return Some(Err(self.container(format!(
                        "a message is on connection {}, which no connection record describes",
                        m.connection
                    ))));
                };
                let m = self.current.insert(m);
                return Some(Ok(RawMessage {
                    channel: m.connection,
                    topic: &connection.topic,
                    log_time: m.time,
                    data: &m.data,
                    declared: connection,
                }));
            }
            let pos = *self.chunks.get(self.next_chunk)?;
            self.next_chunk += 1;
            if let Err(e) = self.load_chunk(pos) {
                // Nothing after a broken chunk is read.
                self.next_chunk = self.chunks.len();
                self.pending.clear();
                return Some(Err(e));
            }
        }
    }

    fn bytes_read(&self) -> u64 {
        // Up to the start of the next chunk: the chunks read so far.
        self.chunks
            .get(self.next_chunk)
            .copied()
            .unwrap_or(self.index_pos)
    }

    fn topic_error(file: &str, topic: &str, problem: String) -> BagError {
        BagError::Topic {
            file: file.to_string(),
            topic: topic.to_string(),
            problem,
        }
    }

    fn missing_topic(file: &str, topic: &str, present: String) -> BagError {
        BagError::MissingTopic {
            file: file.to_string(),
            topic: topic.to_string(),
            present,
        }
    }

    fn message_error(file: &str, e: MessageError) -> BagError {
        BagError::Message {
            file: file.to_string(),
            topic: e.topic,
            index: e.index,
            field: e.error.field,
            problem: e.error.problem,
        }
    }

    fn skippable(error: &BagError) -> bool {
        // One bad message can be skipped; a broken container cannot be read past.
        matches!(error, BagError::Message { .. })
    }
}

/// The laser and odometry records of a bag, in file order (see the module docs);
/// [`RosRecords::open`] opens one.
pub type BagRecords = RosRecords<BagFile>;

/// Replays the bag at `path` exactly as [`crate::log_replay::replay_carmen`] replays a CARMEN
/// log.
pub fn replay_bag(
    path: &Path,
    topics: &BagTopics,
    settings: &Settings,
    options: &ReplayOptions,
) -> Result<ReplayOutput, ReplayError> {
    replay_ros::<BagFile>(path, topics, settings, options)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose2d::Pose2d;
    use crate::timestamp::Timestamp;

    /// A ROS 1 serializer, enough for the cases below.
    #[derive(Default)]
    struct Ser(Vec<u8>);

    impl Ser {
        fn u32(&mut self, v: u32) {
            self.0.extend(v.to_le_bytes());
        }
        fn f64(&mut self, v: f64) {
            self.0.extend(v.to_le_bytes());
        }
        fn string(&mut self, s: &str) {
            self.u32(s.len() as u32);
            self.0.extend(s.as_bytes());
        }
        fn header(&mut self, seq: u32, secs: u32, nsecs: u32, frame: &str) {
            self.u32(seq);
            self.u32(secs);
            self.u32(nsecs);
            self.string(frame);
        }
    }

    fn odometry_payload() -> Vec<u8> {
        let mut w = Ser::default();
        w.header(41, 3_000_000_000, 250_000_000, "odom");
        w.string("base_footprint");
        let q = 0.3f64;
        for v in [3.0, 4.0, 0.0, 0.0, 0.0, (q / 2.0).sin(), (q / 2.0).cos()] {
            w.f64(v);
        }
        // A covariance that is not zero, so that reading it as the twist would show.
        for i in 0..36 {
            w.f64(f64::from(i) + 100.0);
        }
        for v in [0.5, 0.0, 0.0, 0.0, 0.0, 0.25] {
            w.f64(v);
        }
        for _ in 0..36 {
            w.f64(-1.0);
        }
        w.0
    }

    #[test]
    fn odometry_is_read_packed_past_both_covariances() {
        let payload = odometry_payload();
        // Packed: 12 + 4+4 (header) + 4+14 (child) + 7·8 + 36·8 + 6·8 + 36·8 bytes.
        assert_eq!(payload.len(), 12 + 8 + 18 + 56 + 288 + 48 + 288);
        let o = BagFile::decode_odometry(&payload).unwrap();
        assert_eq!(o.child_frame_id, "base_footprint");
        assert_eq!((o.pose.x, o.pose.y), (3.0, 4.0));
        assert!((o.pose.theta - 0.3).abs() < 1e-15, "{}", o.pose.theta);
        assert_eq!((o.tv, o.rv), (0.5, 0.25));
        // ROS 1's unsigned seconds beyond an i32.
        assert_eq!(o.stamp, Timestamp(3_000_000_000_250_000));
        // One byte short: the last covariance entry is reported.
        let e = BagFile::decode_odometry(&payload[..payload.len() - 1]).unwrap_err();
        assert_eq!(e.field, "twist.covariance");
        // One byte too many: the message is not what its lengths say.
        let mut long = payload.clone();
        long.push(0);
        let e = BagFile::decode_odometry(&long).unwrap_err();
        assert_eq!(e.field, "(end)");
        assert!(e.problem.contains("1 bytes"), "{}", e.problem);
    }

    #[test]
    fn scan_and_transform_fields_and_bad_lengths() {
        let mut w = Ser::default();
        w.header(0, 5, 999_999_999, "laser");
        for v in [-1.0f32, 1.0, 0.5, 0.0, 0.1, 0.05, 30.0] {
            w.0.extend(v.to_le_bytes());
        }
        w.u32(3);
        for r in [1.0f32, f32::INFINITY, 2.5] {
            w.0.extend(r.to_le_bytes());
        }
        w.u32(0);
        let s = BagFile::decode_scan(&w.0).unwrap();
        assert_eq!(s.frame_id, "laser");
        assert_eq!(s.stamp, Timestamp(6_000_000));
        assert_eq!(
            (s.angle_min, s.angle_increment, s.range_max),
            (-1.0, 0.5, 30.0)
        );
        assert_eq!(s.ranges, vec![1.0, f32::INFINITY, 2.5]);
        // The ranges' count sits after the 21-byte header and the seven floats.
        let mut bad = w.0.clone();
        bad[21 + 28..21 + 32].copy_from_slice(&1000u32.to_le_bytes());
        let e = BagFile::decode_scan(&bad).unwrap_err();
        assert_eq!(e.field, "ranges");
        assert!(e.problem.contains("length 1000"), "{}", e.problem);
        // A nanosecond count of a second or more.
        let mut bad = w.0.clone();
        bad[8..12].copy_from_slice(&1_000_000_000u32.to_le_bytes());
        assert_eq!(
            BagFile::decode_scan(&bad).unwrap_err().field,
            "header.stamp.nsecs"
        );

        let mut t = Ser::default();
        t.u32(1);
        t.header(7, 1, 0, "base_link");
        t.string("laser");
        for v in [0.25, -0.1, 0.0, 0.0, 0.0, 0.0, 1.0] {
            t.f64(v);
        }
        let tf = BagFile::decode_transforms(&t.0).unwrap();
        assert_eq!(tf.len(), 1);
        assert_eq!(
            (tf[0].parent.as_str(), tf[0].child.as_str()),
            ("base_link", "laser")
        );
        assert_eq!(tf[0].pose, Pose2d::new(0.25, -0.1, 0.0));
        // A frame name longer than the message.
        let mut bad = t.0.clone();
        bad[4 + 12..4 + 16].copy_from_slice(&500u32.to_le_bytes());
        assert_eq!(
            BagFile::decode_transforms(&bad).unwrap_err().field,
            "transforms[0].header.frame_id"
        );
        // A count far beyond the payload is a length error, not an allocation.
        let e = BagFile::decode_transforms(&[0xff, 0xff, 0xff, 0xff]).unwrap_err();
        assert_eq!(e.field, "transforms");
    }

    #[test]
    fn connections_must_declare_the_standard_types() {
        let c = |t: &str, md5: &str| Connection {
            topic: "/x".into(),
            message_type: t.into(),
            md5sum: md5.into(),
        };
        assert_eq!(c(LASER_SCAN, LASER_SCAN_MD5).type_problem(Role::Scan), None);
        assert_eq!(c(ODOMETRY, ODOMETRY_MD5).type_problem(Role::Odometry), None);
        assert_eq!(
            c(TF_MESSAGE, TF_MESSAGE_MD5).type_problem(Role::Transforms),
            None
        );
        assert_eq!(
            c(TF_MESSAGE_BEFORE_TF2, TF_MESSAGE_MD5).type_problem(Role::Transforms),
            None
        );
        // The old tf name is a transform message only.
        let p = c(TF_MESSAGE_BEFORE_TF2, TF_MESSAGE_MD5)
            .type_problem(Role::Scan)
            .unwrap();
        assert!(
            p.contains("`tf/tfMessage`") && p.contains("`sensor_msgs/LaserScan`"),
            "{p}"
        );
        let p = c(ODOMETRY, ODOMETRY_MD5).type_problem(Role::Scan).unwrap();
        assert!(
            p.contains("`nav_msgs/Odometry`") && p.contains(LASER_SCAN),
            "{p}"
        );
        // The right name over another definition.
        let p = c(LASER_SCAN, ODOMETRY_MD5)
            .type_problem(Role::Scan)
            .unwrap();
        assert!(
            p.contains(ODOMETRY_MD5) && p.contains(LASER_SCAN_MD5),
            "{p}"
        );
    }
}
