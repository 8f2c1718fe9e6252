//! `contextslam map --mcap`: a real CARMEN log, converted here to a ROS 2 MCAP recording
//! (LaserScan on /scan, Odometry on /odom, the laser's mounting on /tf_static, CDR written by
//! `contextslam_tests::recordings::ros2`, alternately little- and big-endian), maps to the same trajectory as
//! the log itself; and recordings that cannot be read are refused, naming the file (and, for a
//! bad message, its topic and field).

use contextslam_mission::carmen::{CarmenReader, LaserRecord, Record};
use contextslam_mission::log_replay::{RecordSource, ReplayError, ReplayOptions};
use contextslam_mission::map_command::{MapCommandError, MapSource, run_map};
use contextslam_mission::mcap_replay::{McapError, McapRecords, McapTopics, replay_mcap};
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::timestamp::Timestamp;
use contextslam_tests::recordings::ros2::{Recording, laser_scan, odometry, tf_message};
use contextslam_tests::{committed_settings, shared_data};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Converts a CARMEN log to an MCAP recording, every record a message in file order. Only for
/// a log whose laser lines carry the odometry of the `ODOM` line before them (as ACES's do):
/// a LaserScan has no pose, so the reader gives a reading the last odometry message's pose,
/// and the conversion is faithful only if that is what the log's line says.
fn convert(clf: &Path, mcap_path: &Path) -> usize {
    let settings = committed_settings();
    let mut out = Recording::new();
    out.ros_channels();
    let mut last_odometry = None;
    let mut laser_offset = None;
    let mut n = 0usize;
    for record in CarmenReader::open(clf).unwrap() {
        let big_endian = n % 2 == 1;
        match record.unwrap() {
            Record::Laser(l) => {
                assert_eq!(
                    Some(l.odometry),
                    last_odometry,
                    "line {}: the laser's odometry is the last ODOM's (the conversion relies on it)",
                    l.line
                );
                if laser_offset.is_none() {
                    // The laser's mounting, once, before the first scan (as a robot's static
                    // transform publisher does).
                    let tf = tf_message(
                        l.ipc_timestamp,
                        &[("base_link", "laser", l.laser_offset)],
                        big_endian,
                    );
                    out.message("/tf_static", l.ipc_timestamp, &tf);
                    laser_offset = Some(l.laser_offset);
                }
                assert_eq!(Some(l.laser_offset), laser_offset, "one mounting per log");
                let scan = laser_scan(
                    &l,
                    settings.carmen.min_range_m,
                    settings.carmen.flaser_max_range_m,
                    big_endian,
                );
                out.message("/scan", l.ipc_timestamp, &scan);
                n += 1;
            }
            Record::Odometry(o) => {
                let data = odometry(o.ipc_timestamp, &o.pose, o.tv, o.rv, big_endian);
                out.message("/odom", o.ipc_timestamp, &data);
                last_odometry = Some(o.pose);
                n += 1;
            }
            Record::Param { .. } => {}
        }
    }
    out.write(mcap_path);
    n
}

fn mcap_err(e: ReplayError) -> McapError {
    match e {
        ReplayError::Mcap(m) => m,
        other => panic!("expected an MCAP error, got {other}"),
    }
}

#[test]
fn aces_as_mcap_maps_like_the_carmen_log() {
    let clf = shared_data("aces/aces.clf");
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("aces.mcap");
    let messages = convert(&clf, &recording);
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
    let (from_mcap, mcap_stats) = run_map(
        MapSource::Mcap(&recording, &McapTopics::default()),
        &dir.path().join("mcap"),
        &settings,
        &options,
    )
    .expect("MCAP map");
    let mcap_s = t0.elapsed().as_secs_f64();

    assert_eq!(
        messages,
        7374 + 7375,
        "every FLASER and ODOM became a message"
    );
    assert_eq!(carmen.trajectory.len(), 7374);
    assert_eq!(mcap_stats.readings, carmen_stats.readings);
    let (identical, worst) = contextslam_tests::assert_replays_alike(&carmen, &from_mcap);
    println!(
        "ACES seed 7: CARMEN {carmen_s:.2} s (loop {:.2} s), MCAP {mcap_s:.2} s (loop {:.2} s); \
         {identical} of {} poses bit-identical, largest difference {worst:.3e} m",
        carmen.wall_seconds,
        from_mcap.wall_seconds,
        carmen.trajectory.len()
    );
    for name in ["trajectory.tum", "map.pgm", "stats.json"] {
        assert!(
            dir.path().join("mcap").join(name).exists(),
            "{name} written"
        );
    }
}

/// A tiny recording: the mounting (when given), one odometry message, a scan, more odometry.
fn tiny(path: &Path, mounting: Option<Pose2d>, scan_first: bool) {
    let mut out = Recording::new();
    out.ros_channels();
    if let Some(m) = mounting {
        out.message(
            "/tf_static",
            Timestamp(0),
            &tf_message(Timestamp(0), &[("base_link", "laser", m)], true),
        );
    }
    let scan = LaserRecord {
        line: 0,
        ranges: vec![1.0, f32::INFINITY, 3.0],
        angle_min: -0.5,
        angle_increment: 0.5,
        max_range: None,
        laser_offset: Pose2d::IDENTITY,
        odometry: Pose2d::IDENTITY,
        ipc_timestamp: Timestamp(1_500_000),
        logger_timestamp: 0.0,
    };
    if scan_first {
        out.message(
            "/scan",
            Timestamp(900_000),
            &laser_scan(&scan, 0.1, 30.0, false),
        );
    }
    let p = Pose2d::new(1.0, 2.0, 0.5);
    out.message(
        "/odom",
        Timestamp(1_000_000),
        &odometry(Timestamp(1_000_000), &p, 0.1, 0.0, false),
    );
    out.message(
        "/scan",
        Timestamp(1_500_000),
        &laser_scan(&scan, 0.1, 30.0, true),
    );
    out.write(path);
}

fn records(path: &Path) -> (Vec<Record>, Vec<String>) {
    let mut source = McapRecords::open(path, &McapTopics::default()).expect("opens");
    let mut out = Vec::new();
    while let Some(r) = source.next_record() {
        out.push(r.expect("record"));
    }
    (out, source.warnings())
}

#[test]
fn the_mounting_comes_from_tf_and_scans_get_the_last_odometry() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.mcap");
    tiny(&path, Some(Pose2d::new(0.25, -0.1, 0.0)), true);
    let (recs, warnings) = records(&path);
    // The scan before any odometry is dropped and counted; the other follows the odometry.
    assert_eq!(recs.len(), 2, "{recs:?}");
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("1 scans") && warnings[0].contains("before the first odometry"));
    let Record::Laser(l) = &recs[1] else {
        panic!("{recs:?}")
    };
    assert_eq!(l.laser_offset, Pose2d::new(0.25, -0.1, 0.0));
    assert_eq!(l.odometry.x, 1.0);
    assert!((l.odometry.theta - 0.5).abs() < 1e-15);
    assert_eq!(l.ipc_timestamp, Timestamp(1_500_000));
    // Logger time counts from the file's first message (the mounting, at log time 0).
    assert!(
        (l.logger_timestamp - 1.5).abs() < 1e-12,
        "{}",
        l.logger_timestamp
    );
    // The 4th message in the file: /tf_static, /scan, /odom, /scan.
    assert_eq!(l.line, 4);
    // +Inf ("no return", REP 117) becomes the maximum range, which the replay reads as such.
    assert_eq!(l.ranges, vec![1.0, 30.0, 3.0]);
    assert_eq!(l.max_range, Some(30.0));

    tiny(&path, None, false);
    let (recs, warnings) = records(&path);
    let Record::Laser(l) = &recs[1] else {
        panic!("{recs:?}")
    };
    assert_eq!(l.laser_offset, Pose2d::IDENTITY);
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].contains("`base_link`") && warnings[0].contains("`laser`"),
        "{}",
        warnings[0]
    );
    assert!(warnings[0].contains("1 scans"), "{}", warnings[0]);
}

fn write(path: &Path, bytes: &[u8]) -> PathBuf {
    std::fs::write(path, bytes).unwrap();
    path.to_path_buf()
}

fn refuse(path: &Path) -> McapError {
    let e = replay_mcap(
        path,
        &McapTopics::default(),
        &committed_settings(),
        &ReplayOptions::default(),
    )
    .err()
    .expect("refused");
    let e = mcap_err(e);
    let message = e.to_string();
    assert!(
        message.starts_with(&path.display().to_string()),
        "names the file: {message}"
    );
    e
}

#[test]
fn corrupt_truncated_and_foreign_files_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    tiny(&good, Some(Pose2d::IDENTITY), false);
    let bytes = std::fs::read(&good).unwrap();

    // Truncated in the middle of its data.
    let cut = write(&dir.path().join("cut.mcap"), &bytes[..bytes.len() / 2]);
    assert!(matches!(refuse(&cut), McapError::Container { .. }));

    // Garbage over the records after the header.
    let mut garbled = bytes.clone();
    for b in &mut garbled[40..bytes.len() / 2] {
        *b = 0xA5;
    }
    let garbled = write(&dir.path().join("garbled.mcap"), &garbled);
    assert!(matches!(refuse(&garbled), McapError::Container { .. }));

    // A CARMEN log given as an MCAP.
    let clf = write(
        &dir.path().join("log.mcap"),
        b"ODOM 0 0 0 0 0 0 1.0 h 0\nFLASER 1 1.0 0 0 0 0 0 0 1.0 h 0\n",
    );
    let e = refuse(&clf);
    assert!(matches!(e, McapError::Container { .. }), "{e}");

    // A file that does not exist.
    assert!(matches!(
        refuse(&dir.path().join("absent.mcap")),
        McapError::Io { .. }
    ));

    // An MCAP whose /scan is JSON (a Foxglove-style recording, not ROS 2).
    let json = dir.path().join("json.mcap");
    let mut out = Recording::new();
    out.channel("/scan", "foxglove.LaserScan", "json");
    out.message("/scan", Timestamp(1), b"{}");
    out.write(&json);
    let e = refuse(&json);
    assert!(
        matches!(&e, McapError::Topic { topic, .. } if topic == "/scan"),
        "{e}"
    );
    assert!(e.to_string().contains("`json`"), "{e}");

    // A /scan of another type.
    let typed = dir.path().join("typed.mcap");
    let mut out = Recording::new();
    out.channel("/scan", "sensor_msgs/msg/PointCloud2", "cdr");
    out.message("/scan", Timestamp(1), &[0, 1, 0, 0]);
    out.write(&typed);
    let e = refuse(&typed);
    assert!(e.to_string().contains("sensor_msgs/msg/PointCloud2"), "{e}");

    // No odometry at all.
    let no_odom = dir.path().join("no_odom.mcap");
    let mut out = Recording::new();
    out.ros_channels();
    let scan = LaserRecord {
        line: 0,
        ranges: vec![1.0],
        angle_min: 0.0,
        angle_increment: 0.0,
        max_range: None,
        laser_offset: Pose2d::IDENTITY,
        odometry: Pose2d::IDENTITY,
        ipc_timestamp: Timestamp(1),
        logger_timestamp: 0.0,
    };
    out.message("/scan", Timestamp(1), &laser_scan(&scan, 0.1, 30.0, false));
    out.write(&no_odom);
    let e = refuse(&no_odom);
    assert!(
        matches!(&e, McapError::MissingTopic { topic, present, .. } if topic == "/odom" && present == "/scan"),
        "{e}"
    );
}

/// An MCAP record: opcode, little-endian u64 length, body.
fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut r = vec![op];
    r.extend((body.len() as u64).to_le_bytes());
    r.extend(body);
    r
}

fn mcap_string(s: &str) -> Vec<u8> {
    let mut b = (s.len() as u32).to_le_bytes().to_vec();
    b.extend(s.as_bytes());
    b
}

#[test]
fn a_compressed_file_is_refused_naming_the_compression() {
    // Written by hand: the `mcap` crate here has no compressor. Header, one zstd chunk
    // (whose content is never looked at), data end, footer.
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    let mut file = MAGIC.to_vec();
    file.extend(record(
        0x01,
        &[mcap_string("ros2"), mcap_string("test")].concat(),
    ));
    let mut chunk = Vec::new();
    chunk.extend(0u64.to_le_bytes()); // message start time
    chunk.extend(1u64.to_le_bytes()); // message end time
    chunk.extend(64u64.to_le_bytes()); // uncompressed size
    chunk.extend(0u32.to_le_bytes()); // uncompressed CRC (0: not checked)
    chunk.extend(mcap_string("zstd"));
    let compressed = [0x28u8, 0xb5, 0x2f, 0xfd, 0, 0, 0, 0];
    chunk.extend((compressed.len() as u64).to_le_bytes());
    chunk.extend(compressed);
    file.extend(record(0x06, &chunk));
    file.extend(record(0x0F, &0u32.to_le_bytes()));
    file.extend(record(0x02, &[0u8; 20]));
    file.extend(MAGIC);
    let dir = tempfile::tempdir().unwrap();
    let path = write(&dir.path().join("zstd.mcap"), &file);
    let e = refuse(&path);
    assert!(
        matches!(&e, McapError::Compressed { compression, .. } if compression == "zstd"),
        "{e}"
    );
    assert!(e.to_string().contains("`zstd`"), "{e}");
}

#[test]
fn a_scan_with_a_bad_length_is_refused_naming_topic_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad_length.mcap");
    let mut out = Recording::new();
    out.ros_channels();
    let p = Pose2d::IDENTITY;
    out.message(
        "/odom",
        Timestamp(1_000_000),
        &odometry(Timestamp(1_000_000), &p, 0.0, 0.0, false),
    );
    let scan = LaserRecord {
        line: 0,
        ranges: vec![2.0; 10],
        angle_min: -0.5,
        angle_increment: 0.1,
        max_range: None,
        laser_offset: Pose2d::IDENTITY,
        odometry: Pose2d::IDENTITY,
        ipc_timestamp: Timestamp(1_100_000),
        logger_timestamp: 0.0,
    };
    let mut bad = laser_scan(&scan, 0.1, 30.0, false);
    // The ranges' count sits after the header (8 + 4 + "laser\0", padded: 20 bytes) and the
    // seven floats: claim 1000 readings where there are 10.
    let count_at = 4 + 20 + 28;
    assert_eq!(bad[count_at..count_at + 4], 10u32.to_le_bytes());
    bad[count_at..count_at + 4].copy_from_slice(&1000u32.to_le_bytes());
    out.message("/scan", Timestamp(1_100_000), &bad);
    out.write(&path);

    let e = refuse(&path);
    match &e {
        McapError::Message {
            topic,
            index,
            field,
            ..
        } => {
            assert_eq!(topic, "/scan");
            assert_eq!(field, "ranges");
            assert_eq!(*index, 2, "the second message of the file");
        }
        other => panic!("expected a message error, got {other}"),
    }
    assert!(e.to_string().contains("length 1000"), "{e}");

    // Skipping bad messages instead: counted, and here nothing is left to map.
    let options = ReplayOptions {
        skip_bad_lines: true,
        ..ReplayOptions::default()
    };
    let err = replay_mcap(
        &path,
        &McapTopics::default(),
        &committed_settings(),
        &options,
    )
    .err()
    .expect("no readings left");
    assert!(
        matches!(&err, ReplayError::NoReadings { wanted, .. } if wanted.contains("/scan")),
        "{err}"
    );
    // Through the map command, the error keeps its type.
    let err = run_map(
        MapSource::Mcap(&path, &McapTopics::default()),
        &dir.path().join("out"),
        &committed_settings(),
        &ReplayOptions::default(),
    )
    .err()
    .expect("refused");
    assert!(matches!(
        err,
        MapCommandError::Replay(ReplayError::Mcap(McapError::Message { .. }))
    ));
}
