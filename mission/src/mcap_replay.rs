//! Reads a ROS 2 recording (MCAP with CDR-encoded messages) as the same laser and odometry
//! records a CARMEN log gives, so `contextslam map --mcap` maps it through the one replay loop
//! of [`crate::log_replay`]. All but the container and the CDR layout is shared with the ROS 1
//! bag reader, in [`crate::ros_replay`].
//!
//! What is read, without a ROS installation:
//!
//! * the scan topic (default `/scan`), `sensor_msgs/msg/LaserScan`: one laser reading per
//!   message, stamped with its header stamp;
//! * the odometry topic (default `/odom`), `nav_msgs/msg/Odometry`: the robot's odometry pose
//!   (x, y and the yaw of its quaternion) and velocities, stamped with its header stamp;
//! * `/tf` and `/tf_static`, `tf2_msgs/msg/TFMessage`: only for the laser's pose on the robot
//!   (the chain of transforms from the odometry's `child_frame_id` to the scan's `frame_id`,
//!   projected to the plane). Without one the laser is taken to sit at the robot's origin and a
//!   warning says for how many readings.
//!
//! Messages are taken in file order, which is the order a recorder received them in, like the
//! lines of a CARMEN log; nothing is sorted. A reading gets the odometry of the last odometry
//! message before it in the file (what a CARMEN `FLASER` line carries), and
//! [`crate::odometry_sync::OdometrySync`] then interpolates it at the reading's own stamp when
//! the odometry messages around it bracket that stamp. Readings before the first odometry
//! message have no pose at all and are dropped (counted in a warning).
//!
//! CDR: the 4-byte encapsulation header selects big- (`00 00`) or little-endian (`00 01`)
//! plain CDR (XCDR1, what ROS 2's middlewares write); every primitive is aligned to its own size
//! (8-byte ones to 8) relative to the first byte after that header. Other encapsulations
//! (parameter lists, XCDR2) are refused. Chunks must be uncompressed: this build of the `mcap`
//! crate has no decompressor, and a compressed file is refused naming the compression.

use crate::log_replay::{ReplayError, ReplayOptions, ReplayOutput};
use crate::ros_replay::{
    Bytes, ChannelType, FieldError, FieldReader, MessageError, OdomMessage, PlanarTransform,
    RawMessage, Role, RosMessages, RosRecords, RosTopics, ScanMessage, laser_scan, odometry,
    replay_ros, tf_message,
};
use crate::settings::Settings;
use std::cell::Cell;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;
use std::rc::Rc;

/// The `mcap` crate this reader is built against, for writers that must produce files it reads
/// (the integration tests write their recordings with its `Writer`).
pub use mcap;

/// The schema name of a laser scan message.
pub const LASER_SCAN: &str = "sensor_msgs/msg/LaserScan";
/// The schema name of an odometry message.
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
/// The schema name of a transform message.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
pub use crate::ros_replay::TF_TOPICS;

/// Which topics hold the scans (`sensor_msgs/msg/LaserScan`) and the odometry
/// (`nav_msgs/msg/Odometry`).
pub type McapTopics = RosTopics;

/// Why an MCAP recording cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum McapError {
    /// The file cannot be opened or read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The recording.
        file: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file's chunks are compressed.
    #[error(
        "{file}: its chunks are compressed with `{compression}`, and this build reads uncompressed MCAP only; write the recording again without chunk compression (for example with the mcap CLI's `decompress` command)"
    )]
    Compressed {
        /// The recording.
        file: String,
        /// The chunk compression named in the file.
        compression: String,
    },
    /// The file is not a well-formed MCAP file (not MCAP at all, truncated, corrupt).
    #[error("{file}: not a readable MCAP file: {reason}")]
    Container {
        /// The recording.
        file: String,
        /// What the MCAP reader found.
        reason: String,
    },
    /// A topic's messages are not CDR or not of the type expected.
    #[error("{file}: topic `{topic}`: {problem}")]
    Topic {
        /// The recording.
        file: String,
        /// The topic.
        topic: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A topic the replay needs has no message in the file.
    #[error("{file}: no messages on topic `{topic}` (topics with messages: {present})")]
    MissingTopic {
        /// The recording.
        file: String,
        /// The topic looked for.
        topic: String,
        /// The topics the file has messages on, comma-separated.
        present: String,
    },
    /// One message's CDR payload is malformed.
    #[error("{file}: topic `{topic}` message {index}: field `{field}`: {problem}")]
    Message {
        /// The recording.
        file: String,
        /// The message's topic.
        topic: String,
        /// 1-based position of the message in the file, counting messages of every topic.
        index: usize,
        /// The field, as a path into the message (`ranges`, `header.stamp.nanosec`, ...).
        field: String,
        /// What is wrong with it.
        problem: String,
    },
}

/// Reads one plain-CDR (XCDR1) payload: every primitive aligned to its own size relative to
/// the first byte after the encapsulation header, in the byte order that header gives.
pub struct Cdr<'a>(Bytes<'a>);

impl<'a> Cdr<'a> {
    /// A reader of `payload`, after checking its encapsulation header.
    pub fn new(payload: &'a [u8]) -> Result<Self, FieldError> {
        let Some((header, body)) = payload.split_first_chunk::<4>() else {
            return Err(FieldError::new(
                "encapsulation header",
                format!(
                    "the message has {} bytes, fewer than the 4 of the header",
                    payload.len()
                ),
            ));
        };
        let big_endian = match [header[0], header[1]] {
            [0, 0] => true,
            [0, 1] => false,
            other => {
                return Err(FieldError::new(
                    "encapsulation header",
                    format!(
                        "encapsulation {:02x} {:02x} is not plain CDR (00 00 big-endian or 00 01 little-endian)",
                        other[0], other[1]
                    ),
                ));
            }
        };
        Ok(Cdr(Bytes::new(body, big_endian, true)))
    }
}

impl<'a> FieldReader<'a> for Cdr<'a> {
    /// `builtin_interfaces/msg/Time`.
    const TIME_FIELDS: [&'static str; 2] = ["sec", "nanosec"];
    const NUL_TERMINATED: bool = true;

    fn bytes(&mut self) -> &mut Bytes<'a> {
        &mut self.0
    }

    fn before_stamp(&mut self, _prefix: &str) -> Result<(), FieldError> {
        // ROS 2's `std_msgs/msg/Header` starts with its stamp.
        Ok(())
    }

    fn seconds(&mut self, field: &str) -> Result<i64, FieldError> {
        self.0
            .array::<4>(field)
            .map(|b| i64::from(i32::from_le_bytes(b)))
    }

    fn end(&mut self) -> Result<(), FieldError> {
        // Writers pad a CDR payload to a multiple of 4 (or more): bytes after the last field
        // are not an error here.
        Ok(())
    }
}

/// Decodes a `sensor_msgs/msg/LaserScan` CDR payload (intensities are checked, not kept).
pub fn decode_laser_scan(payload: &[u8]) -> Result<ScanMessage, FieldError> {
    laser_scan(&mut Cdr::new(payload)?)
}

/// Decodes a `nav_msgs/msg/Odometry` CDR payload (covariances are checked, not kept).
pub fn decode_odometry(payload: &[u8]) -> Result<OdomMessage, FieldError> {
    odometry(&mut Cdr::new(payload)?)
}

/// Decodes a `tf2_msgs/msg/TFMessage` CDR payload.
pub fn decode_tf_message(payload: &[u8]) -> Result<Vec<PlanarTransform>, FieldError> {
    tf_message(&mut Cdr::new(payload)?)
}

/// Counts the bytes a reader has handed out (the progress bar's position).
struct Counting<R> {
    inner: R,
    read: Rc<Cell<u64>>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read.set(self.read.get() + n as u64);
        Ok(n)
    }
}

type Messages = mcap::io::MessageReader<Counting<BufReader<File>>>;

fn container_error(file: &str, e: mcap::McapError) -> McapError {
    match e {
        mcap::McapError::UnsupportedCompression(compression) => McapError::Compressed {
            file: file.to_string(),
            compression,
        },
        mcap::McapError::Io(source) => McapError::Io {
            file: file.to_string(),
            source,
        },
        other => McapError::Container {
            file: file.to_string(),
            reason: other.to_string(),
        },
    }
}

/// How the `mcap` crate reads a file of `len` bytes: no record longer than the file. Without
/// a limit (its default) the crate sizes its buffer from a record's or a chunk's length field
/// before reading the bytes, so a corrupt length in a small file (a channel record whose length
/// field says 2.7 TB in a 1109-byte file, found by the `mcap_replay` fuzz target) aborted the
/// process on a failed allocation instead of giving an error. No record of a well-formed file
/// is longer than the file, so nothing readable is refused.
fn read_options(len: u64) -> mcap::sans_io::LinearReaderOptions {
    mcap::sans_io::LinearReaderOptions::default()
        .with_record_length_limit(usize::try_from(len).unwrap_or(usize::MAX))
}

/// MCAP opcodes the chunk check below reads (specification, "Records").
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0F;

/// Checks what the `mcap` crate (0.26) takes on trust in an uncompressed chunk: that every
/// record inside it ends within the chunk's records (its `compressed_size`). The crate
/// subtracts each record's length from what is left of the chunk without checking, which
/// overflows — a panic in builds with overflow checks (the tests, the fuzzer), a wrapped count
/// otherwise — for a chunk whose last record claims more bytes than the chunk has left (found
/// by the `mcap_replay` fuzz target). Everything else a corrupt file can hold (lengths past
/// the end of the file, a chunk header longer than its record, a compressed chunk) is left to
/// the crate, which reports it: this walk stops there.
fn check_chunks(path: &Path, file: &str) -> Result<(), McapError> {
    let io = |source| McapError::Io {
        file: file.to_string(),
        source,
    };
    let f = BufReader::new(File::open(path).map_err(io)?);
    let len = f.get_ref().metadata().map_err(io)?.len();
    let mut f = Walker { f, pos: 0 };
    // After the 8-byte magic: records of opcode, u64 length, body.
    let mut at = 8u64;
    loop {
        let Some([op, l @ ..]) = f.read_at::<9>(at, len).map_err(io)? else {
            return Ok(());
        };
        let Some(end) = (at + 9)
            .checked_add(u64::from_le_bytes(l))
            .filter(|&e| e <= len)
        else {
            return Ok(());
        };
        match op {
            OP_CHUNK => check_chunk(&mut f, at, end, file)?,
            OP_DATA_END | OP_FOOTER => return Ok(()),
            _ => {}
        }
        at = end;
    }
}

/// The records of the chunk record at `at` (ending at `end`) end within its records.
fn check_chunk(f: &mut Walker, at: u64, end: u64, file: &str) -> Result<(), McapError> {
    let io = |source| McapError::Io {
        file: file.to_string(),
        source,
    };
    // Start and end times, uncompressed size and CRC (28 bytes), then the compression's name.
    let Some(name_len) = f.read_at::<4>(at + 9 + 28, end).map_err(io)? else {
        return Ok(());
    };
    let name_len = u32::from_le_bytes(name_len);
    if name_len != 0 {
        // Compressed: refused by the crate's reader (this build has no decompressor).
        return Ok(());
    }
    let size_at = at + 9 + 28 + 4;
    let Some(size) = f.read_at::<8>(size_at, end).map_err(io)? else {
        return Ok(());
    };
    let records_at = size_at + 8;
    let size = u64::from_le_bytes(size);
    if size > end - records_at {
        // The crate refuses a chunk whose records do not fit it.
        return Ok(());
    }
    let records_end = records_at + size;
    let mut p = records_at;
    while p < records_end {
        let past = |what: String| McapError::Container {
            file: file.to_string(),
            reason: format!(
                "the chunk at byte {at}: {what}, past the end of its records at byte {records_end}"
            ),
        };
        let Some([_, l @ ..]) = f.read_at::<9>(p, records_end).map_err(io)? else {
            return Err(past(format!("the record header at byte {p} runs")));
        };
        let record_len = u64::from_le_bytes(l);
        match (p + 9)
            .checked_add(record_len)
            .filter(|&e| e <= records_end)
        {
            Some(next) => p = next,
            None => {
                return Err(past(format!(
                    "the record at byte {p} claims {record_len} bytes"
                )));
            }
        }
    }
    Ok(())
}

/// A file read forward from known offsets: a seek within the buffer keeps the buffer (a
/// recording of thousands of messages is walked one record header at a time).
struct Walker {
    f: BufReader<File>,
    /// Where the next byte read comes from.
    pos: u64,
}

impl Walker {
    /// `N` bytes at `at`, `None` if they do not end by `end` (the caller's bound, within the
    /// file).
    fn read_at<const N: usize>(&mut self, at: u64, end: u64) -> std::io::Result<Option<[u8; N]>> {
        if at.checked_add(N as u64).is_none_or(|e| e > end) {
            return Ok(None);
        }
        match i64::try_from(at.wrapping_sub(self.pos)) {
            Ok(delta) if at >= self.pos => self.f.seek_relative(delta)?,
            _ => {
                self.f.seek(SeekFrom::Start(at))?;
            }
        }
        let mut b = [0u8; N];
        self.f.read_exact(&mut b)?;
        self.pos = at + N as u64;
        Ok(Some(b))
    }
}

/// A channel must carry CDR messages of the type its topic's role reads.
impl ChannelType for mcap::Channel<'_> {
    fn type_problem(&self, role: Role) -> Option<String> {
        let expected = match role {
            Role::Scan => LASER_SCAN,
            Role::Odometry => ODOMETRY,
            Role::Transforms => TF_MESSAGE,
        };
        if self.message_encoding != "cdr" {
            return Some(format!(
                "message encoding is `{}`; only `cdr` (ROS 2) is read",
                self.message_encoding
            ));
        }
        match self.schema.as_deref() {
            Some(s) if s.name == expected => None,
            Some(s) => Some(format!("carries `{}`, expected `{expected}`", s.name)),
            None => Some(format!("has no schema, expected `{expected}`")),
        }
    }
}

/// An MCAP file's messages, in file order.
pub struct McapFile {
    file: String,
    messages: Messages,
    bytes_read: Rc<Cell<u64>>,
    /// The message last handed out (the container gives owned messages).
    current: Option<mcap::Message<'static>>,
}

impl RosMessages for McapFile {
    type Error = McapError;
    type Reader<'a> = Cdr<'a>;
    const LASER_SCAN: &'static str = LASER_SCAN;

    fn open(path: &Path, file: &str) -> Result<Self, McapError> {
        let io = |source| McapError::Io {
            file: file.to_string(),
            source,
        };
        check_chunks(path, file)?;
        let f = File::open(path).map_err(io)?;
        let len = f.metadata().map_err(io)?.len();
        let read = Rc::new(Cell::new(0));
        let reader = Counting {
            inner: BufReader::with_capacity(1 << 16, f),
            read: Rc::clone(&read),
        };
        Ok(McapFile {
            file: file.to_string(),
            messages: mcap::io::MessageReader::new_with_options(reader, read_options(len)),
            bytes_read: read,
            current: None,
        })
    }

    fn reader(payload: &[u8]) -> Result<Cdr<'_>, FieldError> {
        Cdr::new(payload)
    }

    fn next_message(&mut self) -> Option<Result<RawMessage<'_>, McapError>> {
        let m = match self.messages.next()? {
            Ok(m) => m,
            Err(e) => return Some(Err(container_error(&self.file, e))),
        };
        let m = self.current.insert(m);
        Some(Ok(RawMessage {
            channel: u32::from(m.channel.id),
            topic: &m.channel.topic,
            log_time: m.log_time,
            data: &m.data,
            declared: &*m.channel,
        }))
    }

    fn bytes_read(&self) -> u64 {
        self.bytes_read.get()
    }

    fn topic_error(file: &str, topic: &str, problem: String) -> McapError {
        McapError::Topic {
            file: file.to_string(),
            topic: topic.to_string(),
            problem,
        }
    }

    fn missing_topic(file: &str, topic: &str, present: String) -> McapError {
        McapError::MissingTopic {
            file: file.to_string(),
            topic: topic.to_string(),
            present,
        }
    }

    fn message_error(file: &str, e: MessageError) -> McapError {
        McapError::Message {
            file: file.to_string(),
            topic: e.topic,
            index: e.index,
            field: e.error.field,
            problem: e.error.problem,
        }
    }

    fn skippable(error: &McapError) -> bool {
        // One bad message can be skipped; a broken file cannot be read past.
        matches!(error, McapError::Message { .. })
    }
}

/// The laser and odometry records of an MCAP recording, in file order (see the module docs);
/// [`RosRecords::open`] opens one.
pub type McapRecords = RosRecords<McapFile>;

/// Replays the MCAP recording at `path` exactly as [`crate::log_replay::replay_carmen`]
/// replays a CARMEN log.
pub fn replay_mcap(
    path: &Path,
    topics: &McapTopics,
    settings: &Settings,
    options: &ReplayOptions,
) -> Result<ReplayOutput, ReplayError> {
    replay_ros::<McapFile>(path, topics, settings, options)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose2d::Pose2d;
    use crate::ros_replay::extrinsic;
    use crate::timestamp::Timestamp;
    use std::collections::HashMap;

    /// A little-endian CDR writer, enough for the cases below.
    #[derive(Default)]
    struct Le(Vec<u8>);

    impl Le {
        fn new() -> Self {
            Le(vec![0, 1, 0, 0])
        }
        fn pad(&mut self, a: usize) {
            while !(self.0.len() - 4).is_multiple_of(a) {
                self.0.push(0);
            }
        }
        fn u32(&mut self, v: u32) {
            self.pad(4);
            self.0.extend(v.to_le_bytes());
        }
        fn f64(&mut self, v: f64) {
            self.pad(8);
            self.0.extend(v.to_le_bytes());
        }
        fn string(&mut self, s: &str) {
            self.u32(s.len() as u32 + 1);
            self.0.extend(s.as_bytes());
            self.0.push(0);
        }
    }

    fn tf(transforms: &[(&str, &str, f64, f64, f64)]) -> Vec<u8> {
        let mut w = Le::new();
        w.u32(transforms.len() as u32);
        for &(parent, child, x, y, theta) in transforms {
            w.u32(5);
            w.u32(0);
            w.string(parent);
            w.string(child);
            for v in [
                x,
                y,
                0.0,
                0.0,
                0.0,
                (theta / 2.0).sin(),
                (theta / 2.0).cos(),
            ] {
                w.f64(v);
            }
        }
        w.0
    }

    #[test]
    fn tf_message_decodes_to_a_chain_from_the_laser_up_to_the_base() {
        let payload = tf(&[
            ("base_link", "mount", 1.0, 0.0, std::f64::consts::FRAC_PI_2),
            ("mount", "laser", 0.5, 0.0, 0.0),
        ]);
        let transforms = decode_tf_message(&payload).unwrap();
        assert_eq!(transforms.len(), 2);
        assert_eq!(
            (transforms[1].parent.as_str(), transforms[1].child.as_str()),
            ("mount", "laser")
        );
        let mut parents = HashMap::new();
        for t in transforms {
            parents.insert(t.child, (t.parent, t.pose));
        }
        // The laser is 0.5 m along the mount's x, which points along the base's y.
        let p = extrinsic(&parents, "base_link", "laser").unwrap();
        assert!(
            (p.x - 1.0).abs() < 1e-12 && (p.y - 0.5).abs() < 1e-12,
            "{p:?}"
        );
        assert!((p.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn doubles_are_aligned_to_eight_after_the_header() {
        // The header's "odom" ends at offset 17, the child's "base_link" at 34: the
        // position's first double starts at 40, where 4-byte alignment would look at 36.
        let mut w = Le::new();
        w.u32(1);
        w.u32(2);
        w.string("odom");
        w.string("base_link");
        assert_eq!(w.0.len() - 4, 34);
        for v in [3.0, 4.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
            w.f64(v);
        }
        for _ in 0..36 {
            w.f64(0.0);
        }
        for v in [0.5, 0.0, 0.0, 0.0, 0.0, 0.25] {
            w.f64(v);
        }
        for _ in 0..36 {
            w.f64(0.0);
        }
        let o = decode_odometry(&w.0).unwrap();
        assert_eq!(o.pose, Pose2d::new(3.0, 4.0, 0.0));
        assert_eq!((o.tv, o.rv), (0.5, 0.25));
        assert_eq!(o.stamp, Timestamp(1_000_000));
        assert_eq!(o.child_frame_id, "base_link");
        // One byte short: the last covariance entry is reported.
        let e = decode_odometry(&w.0[..w.0.len() - 1]).unwrap_err();
        assert_eq!(e.field, "twist.covariance");
    }

    #[test]
    fn a_record_longer_than_the_file_is_an_error_not_an_allocation() {
        // Magic, a header record (profile "ros2", library ""), then a channel record whose
        // length field claims 1 TiB: the `mcap` crate's default reader grows its buffer to
        // the claimed length first, and the process aborted on the failed allocation.
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        bytes.push(0x01);
        bytes.extend(12u64.to_le_bytes());
        bytes.extend(4u32.to_le_bytes());
        bytes.extend(b"ros2");
        bytes.extend(0u32.to_le_bytes());
        bytes.push(0x04);
        bytes.extend((1u64 << 40).to_le_bytes());
        bytes.extend([0u8; 40]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("long-record.mcap");
        std::fs::write(&path, &bytes).unwrap();
        let file = path.display().to_string();
        let mut m = McapFile::open(&path, &file).unwrap();
        let e = match m.next_message() {
            Some(Err(e)) => e,
            Some(Ok(_)) => panic!("a message from a file without one"),
            None => panic!("the corrupt record is not reported"),
        };
        // Refused for its length (not for a header this test got wrong), naming the file.
        assert!(
            matches!(&e, McapError::Container { reason, .. }
                if reason.contains("opcode 04 length exceeds limit") && reason.contains("1099511627776")),
            "{e}"
        );
        assert!(e.to_string().starts_with(&file), "{e}");
    }

    #[test]
    fn a_record_past_its_chunk_is_refused_not_subtracted() {
        // Magic, a header record, then an uncompressed chunk of 30 bytes of records whose one
        // record (a schema) claims 40: the `mcap` crate subtracted 49 from 30 (a panic with
        // overflow checks). Then the data end and footer, so only the chunk is wrong.
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        let record = |bytes: &mut Vec<u8>, op: u8, body: &[u8]| {
            bytes.push(op);
            bytes.extend((body.len() as u64).to_le_bytes());
            bytes.extend(body);
        };
        record(
            &mut bytes,
            0x01,
            &[4, 0, 0, 0, b'r', b'o', b's', b'2', 0, 0, 0, 0],
        );
        let mut chunk = vec![0u8; 28];
        chunk.extend(0u32.to_le_bytes()); // compression: none
        chunk.extend(30u64.to_le_bytes()); // records: 30 bytes
        chunk.push(0x03);
        chunk.extend(40u64.to_le_bytes());
        chunk.extend([0u8; 21]);
        let chunk_at = bytes.len();
        record(&mut bytes, 0x06, &chunk);
        record(&mut bytes, 0x0F, &[0; 4]);
        record(&mut bytes, 0x02, &[0; 20]);
        bytes.extend(b"\x89MCAP0\r\n");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("long-chunk-record.mcap");
        std::fs::write(&path, &bytes).unwrap();
        let file = path.display().to_string();
        let e = McapFile::open(&path, &file).err().expect("refused");
        let records_at = chunk_at + 9 + 28 + 4 + 8;
        let expected = format!(
            "the chunk at byte {chunk_at}: the record at byte {records_at} claims 40 bytes, past the end of its records at byte {}",
            records_at + 30
        );
        assert!(
            matches!(&e, McapError::Container { reason, .. } if *reason == expected),
            "{e}"
        );
        assert!(e.to_string().starts_with(&file), "{e}");
        // The same chunk with a record that fits opens.
        let fits = records_at + 1;
        bytes[fits..fits + 8].copy_from_slice(&21u64.to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        assert!(McapFile::open(&path, &file).is_ok());
    }

    #[test]
    fn foreign_encapsulations_and_bad_strings_are_refused() {
        let e = decode_tf_message(&[0, 3, 0, 0, 0, 0, 0, 0]).unwrap_err();
        assert_eq!(e.field, "encapsulation header");
        assert!(e.problem.contains("00 03"), "{}", e.problem);
        let e = decode_tf_message(&[0, 1]).unwrap_err();
        assert_eq!(e.field, "encapsulation header");
        // A frame name without its terminating NUL.
        let mut payload = tf(&[("base_link", "laser", 0.0, 0.0, 0.0)]);
        let nul = 4 + 4 + 8 + 4 + "base_link".len();
        payload[nul] = b'!';
        let e = decode_tf_message(&payload).unwrap_err();
        assert_eq!(e.field, "transforms[0].header.frame_id");
        // A count far beyond the payload is a length error, not an allocation.
        let e = decode_tf_message(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff]).unwrap_err();
        assert_eq!(e.field, "transforms");
        assert!(e.problem.contains("4294967295"), "{}", e.problem);
    }
}
