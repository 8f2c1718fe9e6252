//! In-memory writers of the two ROS recording formats the mission reads: ROS 2 MCAP files with
//! CDR-encoded messages ([`ros2`]) and ROS 1 bags of format 2.0 ([`ros1`]). One writer each,
//! shared by the integration tests (`tests/mcap_replay.rs`, `tests/rosbag_replay.rs`), the
//! fuzz bodies that build valid containers from structured input (`replay_fuzz`), and the
//! generators of their seed corpora. They write what the readers' module docs describe, from
//! the formats' specifications, not from the readers' code.
//!
//! The writers take any payload bytes (a malformed message is a test case too) and never
//! panic on the values they are given: a stamp outside what a format holds wraps, as the
//! `as` casts below say.

use contextslam_mission::carmen::LaserRecord;
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::timestamp::Timestamp;

/// ROS 2: plain CDR payloads and MCAP files.
pub mod ros2 {
    use super::{LaserRecord, Pose2d, Timestamp};
    use contextslam_mission::mcap_replay::mcap;
    use std::collections::BTreeMap;
    use std::io::Cursor;
    use std::path::Path;

    /// A plain-CDR (XCDR1) writer: the 4-byte encapsulation header, then every primitive
    /// aligned to its size relative to the first byte after the header.
    pub struct Cdr {
        bytes: Vec<u8>,
        big_endian: bool,
    }

    impl Cdr {
        /// An empty message in the given byte order.
        #[must_use]
        pub fn new(big_endian: bool) -> Self {
            Cdr {
                bytes: vec![0, u8::from(!big_endian), 0, 0],
                big_endian,
            }
        }
        fn put<const N: usize>(&mut self, mut le: [u8; N]) {
            while !(self.bytes.len() - 4).is_multiple_of(N) {
                self.bytes.push(0);
            }
            if self.big_endian {
                le.reverse();
            }
            self.bytes.extend(le);
        }
        /// A `uint32`.
        pub fn u32(&mut self, v: u32) {
            self.put(v.to_le_bytes());
        }
        /// An `int32`.
        pub fn i32(&mut self, v: i32) {
            self.put(v.to_le_bytes());
        }
        /// A `float32`.
        pub fn f32(&mut self, v: f32) {
            self.put(v.to_le_bytes());
        }
        /// A `float64`.
        pub fn f64(&mut self, v: f64) {
            self.put(v.to_le_bytes());
        }
        /// A string: its length counting the NUL, the text, the NUL.
        pub fn string(&mut self, s: &str) {
            self.u32(s.len() as u32 + 1);
            self.bytes.extend(s.as_bytes());
            self.bytes.push(0);
        }
        /// `std_msgs/msg/Header` (a stamp outside an `int32` of seconds wraps).
        pub fn header(&mut self, t: Timestamp, frame: &str) {
            self.i32(t.0.div_euclid(1_000_000) as i32);
            self.u32((t.0.rem_euclid(1_000_000) * 1000) as u32);
            self.string(frame);
        }
        /// A planar pose as position and quaternion.
        pub fn pose(&mut self, p: &Pose2d) {
            for v in [
                p.x,
                p.y,
                0.0,
                0.0,
                0.0,
                (p.theta / 2.0).sin(),
                (p.theta / 2.0).cos(),
            ] {
                self.f64(v);
            }
        }
        /// The payload.
        #[must_use]
        pub fn into_bytes(self) -> Vec<u8> {
            self.bytes
        }
    }

    /// A `sensor_msgs/msg/LaserScan` of the reading `l` (frame `laser`, no intensities).
    #[must_use]
    pub fn laser_scan(
        l: &LaserRecord,
        range_min: f32,
        range_max: f32,
        big_endian: bool,
    ) -> Vec<u8> {
        let mut c = Cdr::new(big_endian);
        c.header(l.ipc_timestamp, "laser");
        let n = l.ranges.len();
        c.f32(l.angle_min);
        c.f32(l.angle_min + l.angle_increment * n.saturating_sub(1) as f32);
        c.f32(l.angle_increment);
        c.f32(0.0);
        c.f32(0.0);
        c.f32(range_min);
        c.f32(range_max);
        c.u32(n as u32);
        for &r in &l.ranges {
            c.f32(r);
        }
        c.u32(0);
        c.into_bytes()
    }

    /// A `nav_msgs/msg/Odometry` (frames `odom` and `base_link`, zero covariances).
    #[must_use]
    pub fn odometry(t: Timestamp, pose: &Pose2d, tv: f64, rv: f64, big_endian: bool) -> Vec<u8> {
        let mut c = Cdr::new(big_endian);
        c.header(t, "odom");
        c.string("base_link");
        c.pose(pose);
        for _ in 0..36 {
            c.f64(0.0);
        }
        for v in [tv, 0.0, 0.0, 0.0, 0.0, rv] {
            c.f64(v);
        }
        for _ in 0..36 {
            c.f64(0.0);
        }
        c.into_bytes()
    }

    /// A `tf2_msgs/msg/TFMessage` of (parent, child, child's pose in the parent) links.
    #[must_use]
    pub fn tf_message(
        t: Timestamp,
        transforms: &[(&str, &str, Pose2d)],
        big_endian: bool,
    ) -> Vec<u8> {
        let mut c = Cdr::new(big_endian);
        c.u32(transforms.len() as u32);
        for (parent, child, pose) in transforms {
            c.header(t, parent);
            c.string(child);
            c.pose(pose);
        }
        c.into_bytes()
    }

    /// An MCAP file being written in memory: channels by topic, messages in the order given,
    /// chunks uncompressed (the reader's build has no decompressor).
    pub struct Recording {
        writer: mcap::Writer<Cursor<Vec<u8>>>,
        channels: BTreeMap<String, u16>,
        sequence: u32,
    }

    impl Default for Recording {
        fn default() -> Self {
            Self::new()
        }
    }

    impl Recording {
        /// An empty recording.
        ///
        /// # Panics
        /// If the `mcap` writer refuses to start (it writes to memory, so it does not).
        #[must_use]
        pub fn new() -> Self {
            let writer = mcap::WriteOptions::new()
                .compression(None)
                .create(Cursor::new(Vec::new()))
                .expect("an MCAP writer in memory");
            Recording {
                writer,
                channels: BTreeMap::new(),
                sequence: 0,
            }
        }
        /// A channel on `topic` with the schema name `schema` and the message encoding
        /// `encoding` (a second one on the same topic replaces the first for new messages).
        ///
        /// # Panics
        /// If the `mcap` writer refuses the schema or channel.
        pub fn channel(&mut self, topic: &str, schema: &str, encoding: &str) {
            let schema = self
                .writer
                .add_schema(schema, "ros2msg", b"(definition not needed by the reader)")
                .expect("a schema");
            let id = self
                .writer
                .add_channel(schema, topic, encoding, &BTreeMap::new())
                .expect("a channel");
            self.channels.insert(topic.to_string(), id);
        }
        /// `/scan`, `/odom` and `/tf_static` with their ROS 2 types, CDR-encoded.
        pub fn ros_channels(&mut self) {
            self.channel("/scan", "sensor_msgs/msg/LaserScan", "cdr");
            self.channel("/odom", "nav_msgs/msg/Odometry", "cdr");
            self.channel("/tf_static", "tf2_msgs/msg/TFMessage", "cdr");
        }
        /// A message on `topic` (whose channel was added) logged at `t` (wrapping to the
        /// format's unsigned nanoseconds).
        ///
        /// # Panics
        /// If `topic` has no channel, or the writer refuses the message.
        pub fn message(&mut self, topic: &str, t: Timestamp, data: &[u8]) {
            self.sequence += 1;
            let header = mcap::records::MessageHeader {
                channel_id: self.channels[topic],
                sequence: self.sequence,
                log_time: t.0.wrapping_mul(1000) as u64,
                publish_time: t.0.wrapping_mul(1000) as u64,
            };
            self.writer
                .write_to_known_channel(&header, data)
                .expect("a message");
        }
        /// The finished file's bytes.
        ///
        /// # Panics
        /// If the writer cannot finish (it writes to memory, so it does not).
        #[must_use]
        pub fn finish(mut self) -> Vec<u8> {
            self.writer.finish().expect("the MCAP summary and footer");
            self.writer.into_inner().into_inner()
        }
        /// Finishes the file and writes it to `path`.
        ///
        /// # Panics
        /// If the file cannot be written.
        pub fn write(self, path: &Path) {
            std::fs::write(path, self.finish()).expect("the recording is written");
        }
    }
}

/// ROS 1: serialized messages and bags of format 2.0.
pub mod ros1 {
    use super::{LaserRecord, Pose2d, Timestamp};
    use contextslam_mission::rosbag_replay::{
        LASER_SCAN, LASER_SCAN_MD5, ODOMETRY, ODOMETRY_MD5, TF_MESSAGE, TF_MESSAGE_MD5,
    };
    use std::collections::{BTreeMap, BTreeSet};
    use std::path::Path;

    /// ROS 1 serialization: little-endian, packed; strings and arrays carry a `uint32` length.
    #[derive(Default)]
    pub struct Ros1(pub Vec<u8>);

    impl Ros1 {
        /// A `uint32`.
        pub fn u32(&mut self, v: u32) -> &mut Self {
            self.0.extend(v.to_le_bytes());
            self
        }
        /// `float32`s, packed (a fixed-size array, or the elements of a sequence).
        pub fn f32s(&mut self, vs: &[f32]) -> &mut Self {
            vs.iter().for_each(|v| self.0.extend(v.to_le_bytes()));
            self
        }
        /// `float64`s, packed.
        pub fn f64s(&mut self, vs: &[f64]) -> &mut Self {
            vs.iter().for_each(|v| self.0.extend(v.to_le_bytes()));
            self
        }
        /// A string: its length, its bytes (no NUL).
        pub fn text(&mut self, s: &str) -> &mut Self {
            self.u32(s.len() as u32);
            self.0.extend(s.as_bytes());
            self
        }
        /// `std_msgs/Header`: seq, stamp (seconds, nanoseconds), frame.
        pub fn stamped(&mut self, seq: u32, t: Timestamp, frame: &str) -> &mut Self {
            let (secs, nsecs) = ros_time(t);
            self.u32(seq).u32(secs).u32(nsecs).text(frame)
        }
        /// A planar pose as `geometry_msgs/Point` and `Quaternion`.
        pub fn planar(&mut self, p: &Pose2d) -> &mut Self {
            let half = p.theta / 2.0;
            self.f64s(&[p.x, p.y, 0.0, 0.0, 0.0, half.sin(), half.cos()])
        }
    }

    /// A ROS 1 `time` (unsigned seconds, nanoseconds); a stamp before 1970 or past 2106
    /// wraps.
    #[must_use]
    pub fn ros_time(t: Timestamp) -> (u32, u32) {
        (
            t.0.div_euclid(1_000_000) as u32,
            (t.0.rem_euclid(1_000_000) * 1000) as u32,
        )
    }

    /// A `sensor_msgs/LaserScan` of the reading `l` (frame `laser`, `seq` its line, no
    /// intensities).
    #[must_use]
    pub fn scan_payload(l: &LaserRecord, range_min: f32, range_max: f32) -> Vec<u8> {
        let n = l.ranges.len();
        let angle_max = l.angle_min + l.angle_increment * n.saturating_sub(1) as f32;
        let mut m = Ros1::default();
        m.stamped(l.line as u32, l.ipc_timestamp, "laser")
            .f32s(&[l.angle_min, angle_max, l.angle_increment, 0.0, 0.0])
            .f32s(&[range_min, range_max])
            .u32(n as u32)
            .f32s(&l.ranges)
            .u32(0);
        m.0
    }

    /// A `nav_msgs/Odometry` (frames `odom` and `base_link`, zero covariances).
    #[must_use]
    pub fn odometry_payload(t: Timestamp, pose: &Pose2d, tv: f64, rv: f64) -> Vec<u8> {
        let mut m = Ros1::default();
        m.stamped(0, t, "odom")
            .text("base_link")
            .planar(pose)
            .f64s(&[0.0; 36])
            .f64s(&[tv, 0.0, 0.0, 0.0, 0.0, rv])
            .f64s(&[0.0; 36]);
        m.0
    }

    /// A `tf2_msgs/TFMessage` of (parent, child, child's pose in the parent) links.
    #[must_use]
    pub fn transforms_payload(t: Timestamp, links: &[(&str, &str, Pose2d)]) -> Vec<u8> {
        let mut m = Ros1::default();
        m.u32(links.len() as u32);
        for (parent, child, pose) in links {
            m.stamped(0, t, parent).text(child).planar(pose);
        }
        m.0
    }

    /// One `name=value` field of a record header.
    fn field(name: &str, value: &[u8]) -> Vec<u8> {
        let mut f = ((name.len() + 1 + value.len()) as u32)
            .to_le_bytes()
            .to_vec();
        f.extend(name.as_bytes());
        f.push(b'=');
        f.extend(value);
        f
    }

    /// A bag record: header length, header fields, data length, data.
    fn record(fields: &[Vec<u8>], data: &[u8]) -> Vec<u8> {
        let header = fields.concat();
        let mut r = (header.len() as u32).to_le_bytes().to_vec();
        r.extend(header);
        r.extend((data.len() as u32).to_le_bytes());
        r.extend(data);
        r
    }

    fn time_field(name: &str, t: Timestamp) -> Vec<u8> {
        let (secs, nsecs) = ros_time(t);
        field(name, &[secs.to_le_bytes(), nsecs.to_le_bytes()].concat())
    }

    /// A connection: id, topic, type, MD5 of the definition.
    #[derive(Clone)]
    struct Connection {
        id: u32,
        topic: String,
        message_type: String,
        md5: String,
    }

    impl Connection {
        fn record(&self) -> Vec<u8> {
            let op = field("op", &[0x07]);
            let conn = field("conn", &self.id.to_le_bytes());
            let data = [
                field("topic", self.topic.as_bytes()),
                field("type", self.message_type.as_bytes()),
                field("md5sum", self.md5.as_bytes()),
                field("message_definition", b"(not needed by the reader)"),
                field("callerid", b"/rosbag_replay_test"),
                field("latching", b"0"),
            ]
            .concat();
            record(&[op, conn, field("topic", self.topic.as_bytes())], &data)
        }
    }

    /// A chunk written: where, its time span, its messages per connection.
    struct ChunkInfo {
        pos: u64,
        start: Timestamp,
        end: Timestamp,
        counts: BTreeMap<u32, u32>,
    }

    /// The bag header record's fixed size (`rosbag` pads it so it can be rewritten in place).
    pub const BAG_HEADER_BYTES: usize = 4096;

    /// Where the first chunk starts: after the version line and the bag header record.
    pub const FIRST_CHUNK: usize = 13 + BAG_HEADER_BYTES;

    /// Where the bag header's `index_pos` value is in the files written here: after the
    /// version line, the header's length, the `op` field (length, `op=`, 1 byte) and
    /// `index_pos=`'s length and name.
    pub const INDEX_POS_AT: usize = 13 + 4 + (4 + 4) + (4 + 10);

    /// A bag 2.0 being written in memory: messages go into the open chunk, which is closed
    /// (with its index records) once it holds `chunk_bytes`; the connection records, chunk
    /// info records and the bag header's `index_pos` are written by [`BagWriter::finish`].
    pub struct BagWriter {
        file: Vec<u8>,
        chunk_bytes: usize,
        connections: BTreeMap<String, Connection>,
        written: BTreeSet<u32>,
        chunk: Vec<u8>,
        /// Per connection of the open chunk: (time, offset in the chunk) of each message.
        index: BTreeMap<u32, Vec<(Timestamp, u32)>>,
        span: Option<(Timestamp, Timestamp)>,
        infos: Vec<ChunkInfo>,
    }

    impl BagWriter {
        /// An empty bag whose chunks close at `chunk_bytes`.
        #[must_use]
        pub fn new(chunk_bytes: usize) -> Self {
            let mut file = b"#ROSBAG V2.0\n".to_vec();
            file.resize(file.len() + BAG_HEADER_BYTES, 0);
            BagWriter {
                file,
                chunk_bytes,
                connections: BTreeMap::new(),
                written: BTreeSet::new(),
                chunk: Vec::new(),
                index: BTreeMap::new(),
                span: None,
                infos: Vec::new(),
            }
        }

        /// A connection on `topic` declaring `message_type` with the definition MD5 `md5`.
        pub fn connect(&mut self, topic: &str, message_type: &str, md5: &str) {
            let id = self.connections.len() as u32;
            let c = Connection {
                id,
                topic: topic.into(),
                message_type: message_type.into(),
                md5: md5.into(),
            };
            self.connections.insert(topic.into(), c);
        }

        /// `/scan`, `/odom` and `/tf_static` with their standard types and MD5s.
        pub fn ros_connections(&mut self) {
            self.connect("/scan", LASER_SCAN, LASER_SCAN_MD5);
            self.connect("/odom", ODOMETRY, ODOMETRY_MD5);
            self.connect("/tf_static", TF_MESSAGE, TF_MESSAGE_MD5);
        }

        /// A message on `topic` (whose connection was added) received at `t`.
        ///
        /// # Panics
        /// If `topic` has no connection.
        pub fn message(&mut self, topic: &str, t: Timestamp, data: &[u8]) {
            let c = self.connections[topic].clone();
            // A connection's record goes before its first message (in the chunk that holds it).
            if self.written.insert(c.id) {
                self.chunk.extend(c.record());
            }
            let offset = self.chunk.len() as u32;
            let header = [
                field("op", &[0x02]),
                field("conn", &c.id.to_le_bytes()),
                time_field("time", t),
            ];
            self.chunk.extend(record(&header, data));
            self.index.entry(c.id).or_default().push((t, offset));
            let (start, end) = self.span.get_or_insert((t, t));
            *start = (*start).min(t);
            *end = (*end).max(t);
            if self.chunk.len() >= self.chunk_bytes {
                self.close_chunk();
            }
        }

        /// Closes the open chunk (if it holds a message), writing it and its index records.
        pub fn close_chunk(&mut self) {
            let Some((start, end)) = self.span.take() else {
                return;
            };
            let pos = self.file.len() as u64;
            let header = [
                field("op", &[0x05]),
                field("compression", b"none"),
                field("size", &(self.chunk.len() as u32).to_le_bytes()),
            ];
            self.file.extend(record(&header, &self.chunk));
            let mut counts = BTreeMap::new();
            for (conn, entries) in std::mem::take(&mut self.index) {
                let header = [
                    field("op", &[0x04]),
                    field("ver", &1u32.to_le_bytes()),
                    field("conn", &conn.to_le_bytes()),
                    field("count", &(entries.len() as u32).to_le_bytes()),
                ];
                let mut data = Vec::new();
                for (t, offset) in &entries {
                    let (secs, nsecs) = ros_time(*t);
                    data.extend([secs, nsecs, *offset].map(u32::to_le_bytes).concat());
                }
                self.file.extend(record(&header, &data));
                counts.insert(conn, entries.len() as u32);
            }
            self.chunk.clear();
            self.infos.push(ChunkInfo {
                pos,
                start,
                end,
                counts,
            });
        }

        /// Chunks closed so far.
        #[must_use]
        pub fn chunks(&self) -> usize {
            self.infos.len()
        }

        /// The finished file: the last chunk closed, then the index section (connection
        /// records, chunk info records) and the bag header pointing at it.
        ///
        /// # Panics
        /// If the bag header's fields outgrow its fixed size (they are four short fields).
        #[must_use]
        pub fn finish(mut self) -> Vec<u8> {
            self.close_chunk();
            let index_pos = self.file.len() as u64;
            for c in self.connections.values() {
                self.file.extend(c.record());
            }
            for info in &self.infos {
                let header = [
                    field("op", &[0x06]),
                    field("ver", &1u32.to_le_bytes()),
                    field("chunk_pos", &info.pos.to_le_bytes()),
                    time_field("start_time", info.start),
                    time_field("end_time", info.end),
                    field("count", &(info.counts.len() as u32).to_le_bytes()),
                ];
                let data: Vec<u8> = info
                    .counts
                    .iter()
                    .flat_map(|(conn, n)| [conn.to_le_bytes(), n.to_le_bytes()].concat())
                    .collect();
                self.file.extend(record(&header, &data));
            }
            let fields = [
                field("op", &[0x03]),
                field("index_pos", &index_pos.to_le_bytes()),
                field("conn_count", &(self.connections.len() as u32).to_le_bytes()),
                field("chunk_count", &(self.infos.len() as u32).to_le_bytes()),
            ];
            let header_len: usize = fields.iter().map(Vec::len).sum();
            let padding = vec![b' '; BAG_HEADER_BYTES - 8 - header_len];
            let bag_header = record(&fields, &padding);
            assert_eq!(bag_header.len(), BAG_HEADER_BYTES);
            self.file[13..13 + BAG_HEADER_BYTES].copy_from_slice(&bag_header);
            self.file
        }

        /// Finishes the bag and writes it to `path`.
        ///
        /// # Panics
        /// If the file cannot be written.
        pub fn write(self, path: &Path) {
            std::fs::write(path, self.finish()).expect("the bag is written");
        }
    }
}
