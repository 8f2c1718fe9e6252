//! Fuzz body `mcap_replay`: the ROS 2 MCAP reader (`contextslam_mission::mcap_replay`) and its
//! CDR decoders on arbitrary bytes.
//!
//! Input: at most [`super::MAX_INPUT`] bytes, read three ways —
//! 1. as one CDR payload, through [`decode_laser_scan`], [`decode_odometry`] and
//!    [`decode_tf_message`];
//! 2. as a whole file (written to a unique temporary path, removed after), opened and read to
//!    its end as [`McapRecords`], what `contextslam map --mcap` replays;
//! 3. through [`arbitrary`] as a [`super::RecordingInput`]: up to 24 messages on `/scan`,
//!    `/odom`, `/tf`, `/tf_static` and `/camera` with stamps stepping by fuzzed milliseconds,
//!    payloads built by `contextslam_tests::recordings::ros2` from fuzzed fields (scans of up
//!    to 48 readings with any angles, increments, maximum ranges and `f32` readings;
//!    odometry; transforms between a few frames) or raw, each possibly cut, flipped or
//!    lengthened, in either byte order, one channel possibly of another type — written as a
//!    valid MCAP file, read as records and replayed by `replay_ros` (what
//!    [`contextslam_mission::mcap_replay::replay_mcap`] runs) on a two-particle filter.
//!
//! Asserted (besides "never panics, never aborts on an allocation"): for 1,
//! [`super::check_decoders`] (errors name a field of the message; accepted messages hold the
//! fields found at their specified places, readings as many as the count says, bit for bit;
//! headings finite); for 2 and 3, [`super::drain`] (every error and warning names the file;
//! records in file order; a scan carries the last odometry before it; `+Inf` becomes the
//! maximum range; a message error names a later message, its topic and one of its fields;
//! nothing after a container error); for 3 also [`super::check_plan`] (records hold what was
//! written; a well-formed message is never refused; a recording of well-formed messages opens
//! iff it has scans and odometry and then gives every record, dropping and counting the scans
//! before the first odometry) and [`super::check_replay`] (one pose per reading, the
//! documented interpolation count, errors that name the file and agree with the records).

use super::{Format, Probe, Topic};
use crate::recordings::ros2::{self, Recording};
use contextslam_mission::carmen::LaserRecord;
use contextslam_mission::log_replay::ReplayError;
#[cfg(doc)]
use contextslam_mission::mcap_replay::McapRecords;
use contextslam_mission::mcap_replay::{
    LASER_SCAN, McapError, McapFile, ODOMETRY, TF_MESSAGE, decode_laser_scan, decode_odometry,
    decode_tf_message,
};
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::ros_replay::{FieldError, OdomMessage, PlanarTransform, ScanMessage};
use contextslam_mission::timestamp::Timestamp;

/// The MCAP reader as the shared checks see it.
pub struct Mcap;

impl Format for Mcap {
    type M = McapFile;
    const TIME: [&'static str; 2] = ["sec", "nanosec"];
    const ROS1: bool = false;
    const EXT: &'static str = "mcap";

    fn message_error(e: &McapError) -> Option<(String, usize, String)> {
        match e {
            McapError::Message {
                topic,
                index,
                field,
                ..
            } => Some((topic.clone(), *index, field.clone())),
            _ => None,
        }
    }

    fn own_error(e: &ReplayError) -> bool {
        matches!(e, ReplayError::Mcap(_))
    }

    fn scan(l: &LaserRecord, range_max: f32, big_endian: bool) -> Vec<u8> {
        ros2::laser_scan(l, 0.1, range_max, big_endian)
    }

    fn odometry(t: Timestamp, pose: &Pose2d, tv: f64, rv: f64, big_endian: bool) -> Vec<u8> {
        ros2::odometry(t, pose, tv, rv, big_endian)
    }

    fn transforms(t: Timestamp, links: &[(&str, &str, Pose2d)], big_endian: bool) -> Vec<u8> {
        ros2::tf_message(t, links, big_endian)
    }

    fn container(
        messages: &[(Topic, Timestamp, Vec<u8>)],
        wrong_type: Option<Topic>,
        _chunk: u16,
    ) -> Vec<u8> {
        let mut out = Recording::new();
        for topic in [
            Topic::Scan,
            Topic::Odom,
            Topic::Tf,
            Topic::TfStatic,
            Topic::Camera,
        ] {
            let schema = match topic {
                _ if wrong_type == Some(topic) => "sensor_msgs/msg/PointCloud2",
                Topic::Scan => LASER_SCAN,
                Topic::Odom => ODOMETRY,
                Topic::Tf | Topic::TfStatic => TF_MESSAGE,
                Topic::Camera => "sensor_msgs/msg/Image",
            };
            out.channel(topic.name(), schema, "cdr");
        }
        for (topic, t, data) in messages {
            out.message(topic.name(), *t, data);
        }
        out.finish()
    }

    fn probe(payload: &[u8]) -> Option<Probe<'_>> {
        let (header, body) = payload.split_first_chunk::<4>()?;
        Some(Probe::new(body, header[1] == 0, true))
    }

    fn decode_scan(payload: &[u8]) -> Result<ScanMessage, FieldError> {
        decode_laser_scan(payload)
    }

    fn decode_odometry(payload: &[u8]) -> Result<OdomMessage, FieldError> {
        decode_odometry(payload)
    }

    fn decode_transforms(payload: &[u8]) -> Result<Vec<PlanarTransform>, FieldError> {
        decode_tf_message(payload)
    }
}

/// See the module doc.
pub fn mcap_replay(data: &[u8]) {
    super::body::<Mcap>(data);
}
