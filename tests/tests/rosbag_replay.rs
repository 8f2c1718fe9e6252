//! `contextslam map --bag`: a real CARMEN log, converted here to a ROS 1 bag (format 2.0,
//! written by `contextslam_tests::recordings::ros1`: uncompressed chunks, index records, connection and chunk
//! info records after the chunks; LaserScan on /scan, Odometry on /odom, the laser's mounting on
//! /tf_static), maps to the same trajectory as the log itself; and bags that cannot be read are
//! refused, naming the file (and, for a bad message, its topic and field; for a wrong type, both
//! types).

use contextslam_mission::carmen::{CarmenReader, LaserRecord, Record};
use contextslam_mission::log_replay::{RecordSource, ReplayError, ReplayOptions};
use contextslam_mission::map_command::{MapCommandError, MapSource, run_map};
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::rosbag_replay::{
    BagError, BagRecords, BagTopics, LASER_SCAN, LASER_SCAN_MD5, ODOMETRY, ODOMETRY_MD5,
    TF_MESSAGE_BEFORE_TF2, TF_MESSAGE_MD5, replay_bag,
};
use contextslam_mission::timestamp::Timestamp;
use contextslam_tests::recordings::ros1::{
    BagWriter, FIRST_CHUNK, INDEX_POS_AT, odometry_payload, scan_payload, transforms_payload,
};
use contextslam_tests::{committed_settings, shared_data};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Converts a CARMEN log to a bag, every record a message in file order, in chunks of about
/// `rosbag record`'s default size (768 KiB). Only for a log whose laser lines carry the
/// odometry of the `ODOM` line before them (as ACES's do): a LaserScan has no pose, so the
/// reader gives a reading the last odometry message's pose, and the conversion is faithful
/// only if that is what the log's line says.
fn convert(clf: &Path, bag: &Path) -> (usize, usize) {
    let settings = committed_settings();
    let mut out = BagWriter::new(768 * 1024);
    out.ros_connections();
    let mut last_odometry = None;
    let mut laser_offset = None;
    let mut n = 0usize;
    for record in CarmenReader::open(clf).unwrap() {
        match record.unwrap() {
            Record::Laser(l) => {
                assert_eq!(
                    Some(l.odometry),
                    last_odometry,
                    "line {}: the laser's odometry is the last ODOM's (the conversion relies on it)",
                    l.line
                );
                if laser_offset.is_none() {
                    // The mounting, once, before the first scan (as a static transform
                    // publisher's latched message is recorded).
                    let links = [("base_link", "laser", l.laser_offset)];
                    let tf = transforms_payload(l.ipc_timestamp, &links);
                    out.message("/tf_static", l.ipc_timestamp, &tf);
                    laser_offset = Some(l.laser_offset);
                }
                assert_eq!(Some(l.laser_offset), laser_offset, "one mounting per log");
                let scan = scan_payload(
                    &l,
                    settings.carmen.min_range_m,
                    settings.carmen.flaser_max_range_m,
                );
                out.message("/scan", l.ipc_timestamp, &scan);
                n += 1;
            }
            Record::Odometry(o) => {
                let data = odometry_payload(o.ipc_timestamp, &o.pose, o.tv, o.rv);
                out.message("/odom", o.ipc_timestamp, &data);
                last_odometry = Some(o.pose);
                n += 1;
            }
            Record::Param { .. } => {}
        }
    }
    out.close_chunk();
    let chunks = out.chunks();
    out.write(bag);
    (n, chunks)
}

#[test]
fn aces_as_a_bag_maps_like_the_carmen_log() {
    let clf = shared_data("aces/aces.clf");
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("aces.bag");
    let (messages, chunks) = convert(&clf, &bag);
    let settings = committed_settings();
    let options = ReplayOptions {
        seed: 7,
        ..ReplayOptions::default()
    };

    let t0 = Instant::now();
    let (carmen, carmen_stats) = run_map(
        MapSource::Carmen(&clf),
        &dir.path().join("carmen"),
        &settings,
        &options,
    )
    .expect("CARMEN map");
    let carmen_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let (from_bag, bag_stats) = run_map(
        MapSource::Bag(&bag, &BagTopics::default()),
        &dir.path().join("bag"),
        &settings,
        &options,
    )
    .expect("bag map");
    let bag_s = t0.elapsed().as_secs_f64();

    assert_eq!(
        messages,
        7374 + 7375,
        "every FLASER and ODOM became a message"
    );
    assert!(chunks > 1, "the log spans several chunks ({chunks})");
    assert_eq!(carmen.trajectory.len(), 7374);
    assert_eq!(bag_stats.readings, carmen_stats.readings);
    let (identical, worst) = contextslam_tests::assert_replays_alike(&carmen, &from_bag);
    println!(
        "ACES seed 7: CARMEN {carmen_s:.2} s (loop {:.2} s), bag {bag_s:.2} s (loop {:.2} s, {chunks} chunks, {} bytes); \
         {identical} of {} poses bit-identical, largest difference {worst:.3e} m",
        carmen.wall_seconds,
        from_bag.wall_seconds,
        std::fs::metadata(&bag).unwrap().len(),
        carmen.trajectory.len()
    );
    for name in ["trajectory.tum", "map.pgm", "stats.json"] {
        assert!(dir.path().join("bag").join(name).exists(), "{name} written");
    }
}

fn tiny_scan(ranges: Vec<f32>, t: Timestamp) -> LaserRecord {
    LaserRecord {
        line: 0,
        ranges,
        angle_min: -0.5,
        angle_increment: 0.5,
        max_range: None,
        laser_offset: Pose2d::IDENTITY,
        odometry: Pose2d::IDENTITY,
        ipc_timestamp: t,
        logger_timestamp: 0.0,
    }
}

fn records(path: &Path) -> (Vec<Record>, Vec<String>) {
    let mut source = BagRecords::open(path, &BagTopics::default()).expect("opens");
    let mut out = Vec::new();
    while let Some(r) = source.next_record() {
        out.push(r.expect("record"));
    }
    (out, source.warnings())
}

#[test]
fn the_mounting_comes_from_a_tf_chain_and_scans_get_the_last_odometry() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.bag");
    // One message a chunk: the order across chunks is the file's.
    let mut out = BagWriter::new(1);
    out.ros_connections();
    // The pre-tf2 type name on /tf, as older bags have it.
    out.connect("/tf", TF_MESSAGE_BEFORE_TF2, TF_MESSAGE_MD5);
    out.connect(
        "/camera",
        "sensor_msgs/Image",
        "060021388200f6f0f447d0fcd9c64743",
    );
    let t = Timestamp;
    let mount = Pose2d::new(0.25, -0.1, std::f64::consts::FRAC_PI_2);
    out.message(
        "/tf_static",
        t(0),
        &transforms_payload(t(0), &[("base_link", "mount", mount)]),
    );
    out.message(
        "/tf",
        t(100_000),
        &transforms_payload(
            t(100_000),
            &[("mount", "laser", Pose2d::new(0.5, 0.0, 0.0))],
        ),
    );
    out.message("/camera", t(200_000), b"not read");
    let scan = tiny_scan(vec![1.0, f32::INFINITY, 3.0], t(1_500_000));
    out.message("/scan", t(900_000), &scan_payload(&scan, 0.1, 30.0));
    let p = Pose2d::new(1.0, 2.0, 0.5);
    out.message(
        "/odom",
        t(1_000_000),
        &odometry_payload(t(1_000_000), &p, 0.1, 0.0),
    );
    out.message("/scan", t(1_500_000), &scan_payload(&scan, 0.1, 30.0));
    out.write(&path);

    let (recs, warnings) = records(&path);
    // The scan before any odometry is dropped and counted; the other follows the odometry.
    assert_eq!(recs.len(), 2, "{recs:?}");
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("1 scans") && warnings[0].contains("before the first odometry"));
    let Record::Odometry(o) = &recs[0] else {
        panic!("{recs:?}")
    };
    assert_eq!((o.tv, o.ipc_timestamp), (0.1, t(1_000_000)));
    let Record::Laser(l) = &recs[1] else {
        panic!("{recs:?}")
    };
    // laser in mount (0.5, 0) → mount's x is the base's y: (0.25, 0.4), turned a quarter.
    assert!(
        (l.laser_offset.x - 0.25).abs() < 1e-12 && (l.laser_offset.y - 0.4).abs() < 1e-12,
        "{:?}",
        l.laser_offset
    );
    assert!((l.laser_offset.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert_eq!(l.odometry.x, 1.0);
    assert!((l.odometry.theta - 0.5).abs() < 1e-15);
    assert_eq!(l.ipc_timestamp, t(1_500_000));
    // Logger time counts from the bag's first message (the mounting, at time 0).
    assert!(
        (l.logger_timestamp - 1.5).abs() < 1e-12,
        "{}",
        l.logger_timestamp
    );
    // The 6th message: /tf_static, /tf, /camera, /scan, /odom, /scan.
    assert_eq!(l.line, 6);
    // +Inf ("no return", REP 117) becomes the maximum range, which the replay reads as such.
    assert_eq!(l.ranges, vec![1.0, 30.0, 3.0]);
    assert_eq!(l.max_range, Some(30.0));
}

fn write(path: &Path, bytes: &[u8]) -> PathBuf {
    std::fs::write(path, bytes).unwrap();
    path.to_path_buf()
}

fn refuse(path: &Path) -> BagError {
    let e = replay_bag(
        path,
        &BagTopics::default(),
        &committed_settings(),
        &ReplayOptions::default(),
    )
    .err()
    .expect("refused");
    let ReplayError::Bag(e) = e else {
        panic!("expected a bag error, got {e}");
    };
    let message = e.to_string();
    assert!(
        message.starts_with(&path.display().to_string()),
        "names the file: {message}"
    );
    e
}

fn container_reason(e: &BagError) -> &str {
    match e {
        BagError::Container { reason, .. } => reason,
        other => panic!("expected a container error, got {other}"),
    }
}

/// A small readable bag: mounting, odometry, two scans, in two chunks.
fn small_bag() -> Vec<u8> {
    let mut out = BagWriter::new(600);
    out.ros_connections();
    let t = Timestamp;
    out.message(
        "/tf_static",
        t(0),
        &transforms_payload(t(0), &[("base_link", "laser", Pose2d::IDENTITY)]),
    );
    out.message(
        "/odom",
        t(1_000_000),
        &odometry_payload(t(1_000_000), &Pose2d::IDENTITY, 0.0, 0.0),
    );
    for i in 0..2 {
        let scan = tiny_scan(vec![2.0; 10], t(1_100_000 + i));
        out.message("/scan", scan.ipc_timestamp, &scan_payload(&scan, 0.1, 30.0));
    }
    let bytes = out.finish();
    assert!(bytes.len() > 4096 + 600, "{}", bytes.len());
    bytes
}

#[test]
fn truncated_unindexed_corrupt_and_foreign_files_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = small_bag();
    // The bag itself opens (so what is refused below is refused for what was done to it).
    let good = write(&dir.path().join("good.bag"), &bytes);
    assert_eq!(records(&good).0.len(), 3);

    let index_pos = u64::from_le_bytes(bytes[INDEX_POS_AT..][..8].try_into().unwrap()) as usize;
    assert!(index_pos > FIRST_CHUNK + 600 && index_pos < bytes.len());

    // Cut in its chunks (as a copy that stopped, or a recorder that was killed).
    let cut = write(&dir.path().join("cut.bag"), &bytes[..index_pos - 50]);
    let e = refuse(&cut);
    assert!(container_reason(&e).contains("truncated"), "{e}");

    // Cut in its index: the last chunk info record is incomplete.
    let short = write(&dir.path().join("short.bag"), &bytes[..bytes.len() - 10]);
    let e = refuse(&short);
    assert!(container_reason(&e).contains("its index"), "{e}");

    // Never closed: `rosbag record` leaves index_pos at 0 until it closes the bag.
    let mut open = bytes.clone();
    open[INDEX_POS_AT..][..8].copy_from_slice(&0u64.to_le_bytes());
    let open = write(&dir.path().join("open.bag"), &open);
    let e = refuse(&open);
    assert!(container_reason(&e).contains("rosbag reindex"), "{e}");
    // An index said to start inside the bag header record.
    let mut inside = bytes.clone();
    inside[INDEX_POS_AT..][..8].copy_from_slice(&100u64.to_le_bytes());
    let inside = write(&dir.path().join("inside.bag"), &inside);
    let e = refuse(&inside);
    let end = format!("header's own end at byte {FIRST_CHUNK}");
    assert!(container_reason(&e).contains(&end), "{e}");

    // Garbage over the first chunk.
    let mut garbled = bytes.clone();
    for b in &mut garbled[FIRST_CHUNK..FIRST_CHUNK + 200] {
        *b = 0xA5;
    }
    let garbled = write(&dir.path().join("garbled.bag"), &garbled);
    let e = refuse(&garbled);
    let at = format!("chunk at byte {FIRST_CHUNK}");
    assert!(container_reason(&e).contains(&at), "{e}");

    // A CARMEN log given as a bag.
    let clf = write(
        &dir.path().join("log.bag"),
        b"ODOM 0 0 0 0 0 0 1.0 h 0\nFLASER 1 1.0 0 0 0 0 0 0 1.0 h 0\n",
    );
    let e = refuse(&clf);
    assert!(container_reason(&e).contains("#ROSBAG V2.0"), "{e}");

    // An older bag format, and an empty file.
    let old = write(&dir.path().join("old.bag"), b"#ROSRECORD V1.2\n\0\0\0\0");
    let e = refuse(&old);
    assert!(container_reason(&e).contains("#ROSRECORD V1.2"), "{e}");
    let empty = write(&dir.path().join("empty.bag"), b"");
    container_reason(&refuse(&empty));

    // A file that does not exist.
    assert!(matches!(
        refuse(&dir.path().join("absent.bag")),
        BagError::Io { .. }
    ));
}

#[test]
fn a_topic_of_another_type_is_refused_naming_both_types() {
    let dir = tempfile::tempdir().unwrap();
    let t = Timestamp(1_000_000);

    // /scan carries point clouds.
    let typed = dir.path().join("typed.bag");
    let mut out = BagWriter::new(1 << 20);
    out.connect(
        "/scan",
        "sensor_msgs/PointCloud2",
        "1158d486dd51d683ce2f1be655c3c181",
    );
    out.connect("/odom", ODOMETRY, ODOMETRY_MD5);
    out.message(
        "/odom",
        t,
        &odometry_payload(t, &Pose2d::IDENTITY, 0.0, 0.0),
    );
    out.message("/scan", t, b"a point cloud");
    out.write(&typed);
    let e = refuse(&typed);
    assert!(
        matches!(&e, BagError::Topic { topic, .. } if topic == "/scan"),
        "{e}"
    );
    let message = e.to_string();
    assert!(
        message.contains("`sensor_msgs/PointCloud2`")
            && message.contains("`sensor_msgs/LaserScan`"),
        "{message}"
    );

    // /odom under its name but with another definition.
    let redefined = dir.path().join("redefined.bag");
    let mut out = BagWriter::new(1 << 20);
    out.connect("/scan", LASER_SCAN, LASER_SCAN_MD5);
    out.connect("/odom", ODOMETRY, "0123456789abcdef0123456789abcdef");
    out.message(
        "/odom",
        t,
        &odometry_payload(t, &Pose2d::IDENTITY, 0.0, 0.0),
    );
    out.write(&redefined);
    let e = refuse(&redefined);
    assert!(
        matches!(&e, BagError::Topic { topic, .. } if topic == "/odom"),
        "{e}"
    );
    assert!(
        e.to_string().contains("0123456789abcdef0123456789abcdef"),
        "{e}"
    );

    // No odometry at all.
    let no_odom = dir.path().join("no_odom.bag");
    let mut out = BagWriter::new(1 << 20);
    out.ros_connections();
    let scan = tiny_scan(vec![1.0], t);
    out.message("/scan", t, &scan_payload(&scan, 0.1, 30.0));
    out.write(&no_odom);
    let e = refuse(&no_odom);
    assert!(
        matches!(&e, BagError::MissingTopic { topic, present, .. } if topic == "/odom" && present == "/scan"),
        "{e}"
    );
}

#[test]
fn a_scan_with_a_bad_length_is_refused_naming_topic_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad_length.bag");
    let mut out = BagWriter::new(1 << 20);
    out.ros_connections();
    let t = Timestamp(1_000_000);
    out.message(
        "/odom",
        t,
        &odometry_payload(t, &Pose2d::IDENTITY, 0.0, 0.0),
    );
    let scan = tiny_scan(vec![2.0; 10], Timestamp(1_100_000));
    let mut bad = scan_payload(&scan, 0.1, 30.0);
    // The ranges' count sits after the header (seq, stamp, "laser": 21 bytes) and the seven
    // floats: claim 1000 readings where there are 10.
    let count_at = 21 + 28;
    assert_eq!(bad[count_at..count_at + 4], 10u32.to_le_bytes());
    bad[count_at..count_at + 4].copy_from_slice(&1000u32.to_le_bytes());
    out.message("/scan", scan.ipc_timestamp, &bad);
    out.write(&path);

    let e = refuse(&path);
    match &e {
        BagError::Message {
            topic,
            index,
            field,
            ..
        } => {
            assert_eq!(topic, "/scan");
            assert_eq!(field, "ranges");
            assert_eq!(*index, 2, "the second message of the bag");
        }
        other => panic!("expected a message error, got {other}"),
    }
    assert!(e.to_string().contains("length 1000"), "{e}");

    // Skipping bad messages instead: counted, and here nothing is left to map.
    let options = ReplayOptions {
        skip_bad_lines: true,
        ..ReplayOptions::default()
    };
    let err = replay_bag(
        &path,
        &BagTopics::default(),
        &committed_settings(),
        &options,
    )
    .err()
    .expect("no readings left");
    assert!(
        matches!(&err, ReplayError::NoReadings { wanted, .. } if wanted.contains("/scan") && wanted.contains(LASER_SCAN)),
        "{err}"
    );
    // Through the map command, the error keeps its type.
    let err = run_map(
        MapSource::Bag(&path, &BagTopics::default()),
        &dir.path().join("out"),
        &committed_settings(),
        &ReplayOptions::default(),
    )
    .err()
    .expect("refused");
    assert!(matches!(
        err,
        MapCommandError::Replay(ReplayError::Bag(BagError::Message { .. }))
    ));
}
