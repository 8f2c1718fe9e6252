//! Fuzz body `rosbag_replay`: the ROS 1 bag reader (`contextslam_mission::rosbag_replay`)
//! and its ROS 1 decoders on arbitrary bytes.
//!
//! Input: at most [`super::MAX_INPUT`] bytes, read three ways —
//! 1. as one ROS 1 serialized message, through `BagFile::decode_scan`, `decode_odometry` and
//!    `decode_transforms`;
//! 2. as a whole file (written to a unique temporary path, removed after), opened and read to
//!    its end as [`BagRecords`], what `contextslam map --bag` replays;
//! 3. through [`arbitrary`] as a [`super::RecordingInput`]: up to 24 messages on `/scan`,
//!    `/odom`, `/tf` (declared `tf/tfMessage`, the pre-tf2 name), `/tf_static` and `/camera`,
//!    payloads built by `contextslam_tests::recordings::ros1` from fuzzed fields or raw, each
//!    possibly cut, flipped or lengthened, one connection possibly of another type, in chunks
//!    closed at a fuzzed size (1 byte: one message a chunk) — written as a valid bag (index,
//!    connection and chunk info records), read as records and replayed by `replay_ros` (what
//!    [`contextslam_mission::rosbag_replay::replay_bag`] runs) on a two-particle filter.
//!
//! Asserted: as for `mcap_replay` (see [`super::mcap_replay`]), with ROS 1's field names
//! (`header.seq`, `secs`/`nsecs`, `(end)`) and its rule that a message ends with its last
//! field (an accepted message has no byte after its intensities).

use super::{Format, Probe, Topic};
use crate::recordings::ros1::{self, BagWriter};
use contextslam_mission::carmen::LaserRecord;
use contextslam_mission::log_replay::ReplayError;
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::ros_replay::{
    FieldError, OdomMessage, PlanarTransform, RosMessages, ScanMessage,
};
#[cfg(doc)]
use contextslam_mission::rosbag_replay::BagRecords;
use contextslam_mission::rosbag_replay::{
    BagError, BagFile, LASER_SCAN, LASER_SCAN_MD5, ODOMETRY, ODOMETRY_MD5, TF_MESSAGE,
    TF_MESSAGE_BEFORE_TF2, TF_MESSAGE_MD5,
};
use contextslam_mission::timestamp::Timestamp;

/// `sensor_msgs/PointCloud2`'s definition MD5 (the type a wrong connection declares).
const POINT_CLOUD_MD5: &str = "1158d486dd51d683ce2f1be655c3c181";
/// `sensor_msgs/Image`'s definition MD5.
const IMAGE_MD5: &str = "060021388200f6f0f447d0fcd9c64743";

/// The bag reader as the shared checks see it.
pub struct Bag;

impl Format for Bag {
    type M = BagFile;
    const TIME: [&'static str; 2] = ["secs", "nsecs"];
    const ROS1: bool = true;
    const EXT: &'static str = "bag";

    fn message_error(e: &BagError) -> Option<(String, usize, String)> {
        match e {
            BagError::Message {
                topic,
                index,
                field,
                ..
            } => Some((topic.clone(), *index, field.clone())),
            _ => None,
        }
    }

    fn own_error(e: &ReplayError) -> bool {
        matches!(e, ReplayError::Bag(_))
    }

    fn scan(l: &LaserRecord, range_max: f32, _big_endian: bool) -> Vec<u8> {
        ros1::scan_payload(l, 0.1, range_max)
    }

    fn odometry(t: Timestamp, pose: &Pose2d, tv: f64, rv: f64, _big_endian: bool) -> Vec<u8> {
        ros1::odometry_payload(t, pose, tv, rv)
    }

    fn transforms(t: Timestamp, links: &[(&str, &str, Pose2d)], _big_endian: bool) -> Vec<u8> {
        ros1::transforms_payload(t, links)
    }

    fn container(
        messages: &[(Topic, Timestamp, Vec<u8>)],
        wrong_type: Option<Topic>,
        chunk: u16,
    ) -> Vec<u8> {
        let mut out = BagWriter::new(usize::from(chunk.max(1)));
        for topic in [
            Topic::Scan,
            Topic::Odom,
            Topic::Tf,
            Topic::TfStatic,
            Topic::Camera,
        ] {
            let (message_type, md5) = match topic {
                _ if wrong_type == Some(topic) => ("sensor_msgs/PointCloud2", POINT_CLOUD_MD5),
                Topic::Scan => (LASER_SCAN, LASER_SCAN_MD5),
                Topic::Odom => (ODOMETRY, ODOMETRY_MD5),
                Topic::Tf => (TF_MESSAGE_BEFORE_TF2, TF_MESSAGE_MD5),
                Topic::TfStatic => (TF_MESSAGE, TF_MESSAGE_MD5),
                Topic::Camera => ("sensor_msgs/Image", IMAGE_MD5),
            };
            out.connect(topic.name(), message_type, md5);
        }
        for (topic, t, data) in messages {
            out.message(topic.name(), *t, data);
        }
        out.finish()
    }

    fn probe(payload: &[u8]) -> Option<Probe<'_>> {
        Some(Probe::new(payload, false, false))
    }

    fn decode_scan(payload: &[u8]) -> Result<ScanMessage, FieldError> {
        BagFile::decode_scan(payload)
    }

    fn decode_odometry(payload: &[u8]) -> Result<OdomMessage, FieldError> {
        BagFile::decode_odometry(payload)
    }

    fn decode_transforms(payload: &[u8]) -> Result<Vec<PlanarTransform>, FieldError> {
        BagFile::decode_transforms(payload)
    }
}

/// See the module doc.
pub fn rosbag_replay(data: &[u8]) {
    super::body::<Bag>(data);
}
