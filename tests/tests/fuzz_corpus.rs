//! Replays the committed fuzz corpora (`fuzz/corpus/<target>/`) through the same bodies the
//! fuzz targets run (`contextslam_tests::fuzz_bodies`), so every input the fuzzer kept — seeds
//! from real logs and worlds, and the inputs that reached new code — is checked by `cargo test`
//! without a fuzzer. A missing or empty corpus folder fails: a renamed target must not silently
//! replay nothing.

// A test may index and panic: a failing test is supposed to stop.
#![allow(clippy::indexing_slicing, clippy::panic, clippy::expect_used)]

use contextslam_core::tile_arena::TILE_CELLS;
use contextslam_mission::carmen::LaserRecord;
use contextslam_mission::context_map_file::{
    MAX_PAYLOAD, SavedAisle, SavedLandmark, SavedMap, SavedProduct, SavedTile,
};
use contextslam_mission::log_replay::{RecordSource, ReplayError, ReplayOptions, ReplayOutput};
use contextslam_mission::mcap_replay::{McapFile, replay_mcap};
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::ros_replay::{RosMessages, RosRecords, RosTopics};
use contextslam_mission::rosbag_replay::{BagFile, replay_bag};
use contextslam_mission::settings::Settings;
use contextslam_mission::timestamp::Timestamp;
use contextslam_tests::committed_settings;
use contextslam_tests::fuzz_bodies::{self, TARGETS, map_frame};
use contextslam_tests::recordings::{ros1, ros2};
use contextslam_tests::replay_fuzz::mcap_replay::Mcap;
use contextslam_tests::replay_fuzz::rosbag_replay::Bag;
use contextslam_tests::replay_fuzz::{MAX_INPUT, interpolates};
use std::path::{Path, PathBuf};

/// Runs `body` on every file of `fuzz/corpus/<target>/`, naming the file that fails.
fn replay(target: &str, body: fn(&[u8])) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("corpus folder {} for target `{target}`: {e}", dir.display()))
        .map(|entry| entry.expect("a directory entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(
        !files.is_empty(),
        "corpus folder {} of target `{target}` is empty",
        dir.display()
    );
    for file in &files {
        let data = std::fs::read(file).expect("a corpus file reads");
        let run = std::panic::catch_unwind(|| body(&data));
        assert!(
            run.is_ok(),
            "fuzz target `{target}` fails on {} (replay it with `cd fuzz && cargo fuzz run {target} {}`)",
            file.display(),
            file.display()
        );
    }
}

/// The target list has one `replay_*` test per entry below: this keeps the two in step.
#[test]
fn every_target_has_a_replay_test() {
    let names: Vec<&str> = TARGETS.iter().map(|(n, _)| *n).collect();
    let tested = [
        "carmen_reader",
        "world_file",
        "relations",
        "tum",
        "settings",
        "sim_config",
        "map_file",
        "filter_update",
        "leg_detector",
        "deliberation",
        "command_gate",
        "hokuyo_scip2",
        "kobuki",
        "rplidar",
        "velodyne_vlp16",
        "mcap_replay",
        "rosbag_replay",
    ];
    assert_eq!(names, tested);
    // And one fuzz target file per entry, so `cargo fuzz run <name>` exists.
    for name in names {
        let target = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../fuzz/fuzz_targets")
            .join(format!("{name}.rs"));
        let text = std::fs::read_to_string(&target)
            .unwrap_or_else(|e| panic!("fuzz target {}: {e}", target.display()));
        assert!(
            text.contains(&format!("fuzz_bodies::{name}(data)")),
            "{} does not run the body `{name}`",
            target.display()
        );
    }
}

#[test]
fn replay_carmen_reader() {
    replay("carmen_reader", fuzz_bodies::carmen_reader);
}

#[test]
fn replay_world_file() {
    replay("world_file", fuzz_bodies::world_file);
}

#[test]
fn replay_relations() {
    replay("relations", fuzz_bodies::relations);
}

#[test]
fn replay_tum() {
    replay("tum", fuzz_bodies::tum);
}

#[test]
fn replay_settings() {
    replay("settings", fuzz_bodies::settings);
}

#[test]
fn replay_sim_config() {
    replay("sim_config", fuzz_bodies::sim_config);
}

#[test]
fn replay_map_file() {
    replay("map_file", fuzz_bodies::map_file);
}

#[test]
fn replay_hokuyo_scip2() {
    replay("hokuyo_scip2", fuzz_bodies::hokuyo_scip2);
}

#[test]
fn replay_kobuki() {
    replay("kobuki", fuzz_bodies::kobuki);
}

#[test]
fn replay_rplidar() {
    replay("rplidar", fuzz_bodies::rplidar);
}

#[test]
fn replay_velodyne_vlp16() {
    replay("velodyne_vlp16", fuzz_bodies::velodyne_vlp16);
}

// ---------------------------------------------------------------------------------------------
// The `map_file` seeds
// ---------------------------------------------------------------------------------------------

fn map_corpus() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/map_file")
}

/// A map with every part: two tiles inside the committed pyramid, landmarks with and without a
/// side, an aisle, products with and without a side; made with the committed configuration.
fn small_map() -> SavedMap {
    SavedMap {
        config_hash: committed_settings().hash(),
        resolution_m: 0.05,
        center: [0.0, 0.0],
        home: [1.0, 1.0, 0.5],
        visits: 2,
        tiles: vec![
            SavedTile {
                index: 7,
                cells: (0..TILE_CELLS).map(|i| (i % 50) as i8 - 25).collect(),
            },
            SavedTile {
                index: 9,
                cells: vec![-3; TILE_CELLS],
            },
        ],
        landmarks: vec![
            SavedLandmark {
                text: "tea".into(),
                mean: [3.0, 4.0],
                cov: [0.01, 0.001, 0.02],
                observations: 12,
                seen_from: Some(1.5),
            },
            SavedLandmark {
                text: "cereal oatmeal".into(),
                mean: [-2.0, 6.5],
                cov: [0.04, -0.01, 0.03],
                observations: 1,
                seen_from: None,
            },
        ],
        aisles: vec![SavedAisle {
            number: 1,
            axis: [[0.0, 0.0], [0.0, 9.0]],
            width_m: 1.8,
            entrances: [[0.0, -0.5], [0.0, 9.5]],
            context: vec!["tea".into(), "coffee".into()],
        }],
        products: vec![
            SavedProduct {
                tag: 4,
                product: "earl grey".into(),
                position: [0.9, 3.0],
                seen_on_visit: 1,
                seen_from: Some(-3.1),
            },
            SavedProduct {
                tag: 11,
                product: "green tea".into(),
                position: [-0.9, 2.0],
                seen_on_visit: 2,
                seen_from: None,
            },
        ],
    }
}

/// The valid seeds, by file name: `from_bytes` accepts each (`check_config` refuses the last
/// two: another configuration, a tile beyond the pyramid).
fn valid_map_seeds() -> Vec<(&'static str, SavedMap)> {
    let empty = SavedMap {
        tiles: vec![],
        landmarks: vec![],
        aisles: vec![],
        products: vec![],
        visits: 1,
        ..small_map()
    };
    let mut far_tile = small_map();
    far_tile.tiles[1].index = u32::MAX;
    vec![
        ("valid-empty.cslam", empty),
        ("valid-small.cslam", small_map()),
        (
            "valid-other-configuration.cslam",
            SavedMap {
                config_hash: "0000000000000000".into(),
                ..small_map()
            },
        ),
        ("valid-tile-beyond-the-pyramid.cslam", far_tile),
    ]
}

/// The other seeds: payloads alone, cut, flipped and foreign files, and well-framed files whose
/// content `validate` refuses (one field each).
fn other_map_seeds() -> Vec<(String, Vec<u8>)> {
    let small = small_map().to_bytes().expect("encodes");
    let payload = |b: &[u8]| b[20..b.len() - 32].to_vec();
    let mut out: Vec<(String, Vec<u8>)> = vec![
        ("payload-small".into(), payload(&small)),
        (
            "payload-empty".into(),
            payload(&valid_map_seeds()[0].1.to_bytes().expect("encodes")),
        ),
    ];
    for cut in [7, 19, 20, 21, small.len() / 2, small.len() - 1] {
        out.push((format!("cut-at-{cut}.cslam"), small[..cut].to_vec()));
    }
    let edit = |name: &str, f: &dyn Fn(&mut Vec<u8>)| {
        let mut b = small.clone();
        f(&mut b);
        (name.to_owned(), b)
    };
    let len_field = |b: &mut Vec<u8>, n: u64| b[12..20].copy_from_slice(&n.to_le_bytes());
    out.extend([
        edit("flip-magic.cslam", &|b| b[0] ^= 0x20),
        edit("version-2.cslam", &|b| b[8] = 2),
        edit("length-plus-one.cslam", &|b| {
            let n = b.len() as u64 - 52 + 1;
            len_field(b, n);
        }),
        edit("length-minus-one.cslam", &|b| {
            let n = b.len() as u64 - 52 - 1;
            len_field(b, n);
        }),
        edit("length-u64-max.cslam", &|b| len_field(b, u64::MAX)),
        edit("length-over-max-payload.cslam", &|b| {
            len_field(b, MAX_PAYLOAD + 1);
        }),
        edit("flip-payload.cslam", &|b| {
            let mid = b.len() / 2;
            b[mid] ^= 1;
        }),
        edit("flip-checksum.cslam", &|b| {
            let last = b.len() - 1;
            b[last] ^= 0x80;
        }),
        edit("trailing-byte.cslam", &|b| b.push(0)),
    ]);
    out.push(("foreign-empty".into(), Vec::new()));
    out.push(("foreign-magic-only".into(), b"CSLAMMAP".to_vec()));
    out.push((
        "foreign-pgm".into(),
        b"P5\n4 2\n255\n\0\x7f\xff\0\0\x7f\xff\0".to_vec(),
    ));
    out.push((
        "foreign-toml".into(),
        b"[slam]\nparticles = 30\nresample_threshold = 0.5\n".to_vec(),
    ));
    type Edit = fn(&mut SavedMap);
    let bad: [(&str, Edit); 12] = [
        ("tile-short", |m| m.tiles[1].cells.truncate(TILE_CELLS - 1)),
        ("tile-twice", |m| m.tiles[1].index = 7),
        ("cov-not-positive-definite", |m| {
            m.landmarks[0].cov = [0.01, 0.5, 0.02];
        }),
        ("text-empty", |m| m.landmarks[1].text.clear()),
        ("observations-0", |m| m.landmarks[0].observations = 0),
        ("landmark-seen-from-inf", |m| {
            m.landmarks[0].seen_from = Some(f32::INFINITY);
        }),
        ("home-nan", |m| m.home[2] = f32::NAN),
        ("center-inf", |m| m.center[0] = f32::NEG_INFINITY),
        ("resolution-0", |m| m.resolution_m = 0.0),
        ("aisle-nan", |m| m.aisles[0].width_m = f32::NAN),
        ("product-position-inf", |m| {
            m.products[1].position[1] = f32::INFINITY;
        }),
        ("landmark-mean-nan", |m| m.landmarks[1].mean[0] = f32::NAN),
    ];
    for (name, f) in bad {
        let mut m = small_map();
        f(&mut m);
        out.push((format!("bad-{name}.cslam"), m.to_bytes().expect("encodes")));
    }
    out
}

/// Files of version 1 written earlier still read, as the same maps: the committed `valid-*`
/// seeds decode to what the seed maps are today and re-encode byte for byte. A change to the
/// encoding of [`SavedMap`] without a new format version fails here.
#[test]
fn committed_version_1_maps_still_read_as_the_same_maps() {
    for (name, map) in valid_map_seeds() {
        let path = map_corpus().join(name);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let read = SavedMap::from_bytes(&bytes, &path)
            .unwrap_or_else(|e| panic!("a committed version-1 map is refused: {e}"));
        assert_eq!(read, map, "{name} reads as another map");
        assert_eq!(read.to_bytes().expect("encodes"), bytes, "{name}");
    }
    // The body's frame is the writer's frame.
    let small = small_map().to_bytes().expect("encodes");
    assert_eq!(map_frame(&small[20..small.len() - 32]), small);
}

/// Not a check: writes the hand-made `map_file` seeds into `fuzz/corpus/map_file/`
/// (`cargo test -p contextslam-tests --test fuzz_corpus -- --ignored write_map_file_seeds`).
#[test]
#[ignore = "writes the seed files; run by hand after changing the seeds"]
fn write_map_file_seeds() {
    let dir = map_corpus();
    std::fs::create_dir_all(&dir).expect("the corpus folder");
    let mut files: Vec<(String, Vec<u8>)> = valid_map_seeds()
        .into_iter()
        .map(|(n, m)| (n.to_owned(), m.to_bytes().expect("encodes")))
        .collect();
    files.extend(other_map_seeds());
    for (name, bytes) in files {
        std::fs::write(dir.join(&name), &bytes).expect("a seed is written");
        // Every seed is one the body is happy with.
        fuzz_bodies::map_file(&bytes);
    }
    assert!(Path::new(&dir).join("valid-small.cslam").is_file());
}

#[test]
fn replay_filter_update() {
    replay("filter_update", fuzz_bodies::filter_update);
}

#[test]
fn replay_leg_detector() {
    replay("leg_detector", fuzz_bodies::leg_detector);
}

#[test]
fn replay_deliberation() {
    replay("deliberation", fuzz_bodies::deliberation);
}

#[test]
fn replay_command_gate() {
    replay("command_gate", fuzz_bodies::command_gate);
}

#[test]
fn replay_mcap_replay() {
    replay("mcap_replay", fuzz_bodies::mcap_replay);
}

#[test]
fn replay_rosbag_replay() {
    replay("rosbag_replay", fuzz_bodies::rosbag_replay);
}

/// Some committed input of each ROS target, read as a structured recording, is built into a
/// file that replays with interpolated odometry: the corpora reach the end of the file path.
#[test]
fn the_replay_corpora_reach_an_interpolated_replay() {
    let reaching = |target: &str, interpolates: fn(&[u8]) -> bool| {
        let dir = corpus(target);
        std::fs::read_dir(&dir)
            .expect("the corpus folder")
            .map(|e| std::fs::read(e.expect("an entry").path()).expect("a corpus file"))
            .filter(|data| interpolates(data))
            .count()
    };
    let mcap = reaching("mcap_replay", interpolates::<Mcap>);
    let bag = reaching("rosbag_replay", interpolates::<Bag>);
    assert!(
        mcap > 0 && bag > 0,
        "mcap_replay {mcap}, rosbag_replay {bag}"
    );
}

// ---------------------------------------------------------------------------------------------
// The `mcap_replay` and `rosbag_replay` seeds
// ---------------------------------------------------------------------------------------------

fn corpus(target: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target)
}

/// A scan of `n` readings 2 m away but the second (no return), 0.1 rad apart.
fn seed_scan(n: usize, t: Timestamp) -> LaserRecord {
    let mut ranges = vec![2.0; n];
    if n > 1 {
        ranges[1] = f32::INFINITY;
    }
    LaserRecord {
        line: 0,
        ranges,
        angle_min: -0.5,
        angle_increment: 0.1,
        max_range: None,
        laser_offset: Pose2d::IDENTITY,
        odometry: Pose2d::IDENTITY,
        ipc_timestamp: t,
        logger_timestamp: 0.0,
    }
}

/// The messages of a small valid recording, in order: the mounting, a scan before any
/// odometry, then odometry and scans alternating (scans stamped between the odometry around
/// them, so the replay interpolates), the robot moving 5 cm and 0.02 rad a step.
fn seed_messages(steps: usize) -> Vec<(&'static str, Timestamp, Kind)> {
    let t = |ms: i64| Timestamp(1_000_000 + ms * 1000);
    let mut m = vec![
        ("/tf_static", t(0), Kind::Mounting),
        ("/scan", t(10), Kind::Scan),
    ];
    for i in 0..steps as i64 {
        m.push(("/odom", t(100 * i + 50), Kind::Odometry(i)));
        m.push(("/scan", t(100 * i + 100), Kind::Scan));
    }
    m.push((
        "/odom",
        t(100 * steps as i64 + 50),
        Kind::Odometry(steps as i64),
    ));
    m
}

#[derive(Clone, Copy)]
enum Kind {
    Mounting,
    Scan,
    Odometry(i64),
}

const MOUNT: Pose2d = Pose2d::new(0.2, 0.0, 0.0);

fn odometry_at(i: i64) -> Pose2d {
    Pose2d::new(0.05 * i as f64, 0.0, 0.02 * i as f64)
}

fn mcap_recording(steps: usize, big_endian: bool) -> Vec<u8> {
    let mut out = ros2::Recording::new();
    out.ros_channels();
    for (topic, t, kind) in seed_messages(steps) {
        let data = match kind {
            Kind::Mounting => ros2::tf_message(t, &[("base_link", "laser", MOUNT)], big_endian),
            Kind::Scan => ros2::laser_scan(&seed_scan(8, t), 0.1, 30.0, big_endian),
            Kind::Odometry(i) => ros2::odometry(t, &odometry_at(i), 0.5, 0.2, big_endian),
        };
        out.message(topic, t, &data);
    }
    out.finish()
}

fn bag_recording(steps: usize, chunk_bytes: usize) -> Vec<u8> {
    let mut out = ros1::BagWriter::new(chunk_bytes);
    out.ros_connections();
    for (topic, t, kind) in seed_messages(steps) {
        let data = match kind {
            Kind::Mounting => ros1::transforms_payload(t, &[("base_link", "laser", MOUNT)]),
            Kind::Scan => ros1::scan_payload(&seed_scan(8, t), 0.1, 30.0),
            Kind::Odometry(i) => ros1::odometry_payload(t, &odometry_at(i), 0.5, 0.2),
        };
        out.message(topic, t, &data);
    }
    out.finish()
}

/// Cut, flipped and lengthened copies of a valid file, by name.
fn damaged(name: &str, bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let n = bytes.len();
    let mut out = vec![
        (format!("cut-half-{name}"), bytes[..n / 2].to_vec()),
        (format!("cut-last-byte-{name}"), bytes[..n - 1].to_vec()),
        (format!("cut-at-16-{name}"), bytes[..16].to_vec()),
    ];
    for at in [n / 3, 2 * n / 3, n - 20] {
        let mut b = bytes.to_vec();
        b[at] ^= 0x5A;
        out.push((format!("flip-at-{at}-{name}"), b));
    }
    let mut b = bytes.to_vec();
    b.push(0);
    out.push((format!("trailing-byte-{name}"), b));
    out
}

/// The `mcap_replay` seeds: valid recordings in both byte orders (the mounting, a scan
/// before any odometry, scans between odometry), one with a scan whose count claims 1000
/// readings, one without odometry, one with `/scan` of another type; cut and flipped
/// copies; bare CDR payloads of each message (for the decoders); a non-MCAP file.
fn mcap_seeds() -> Vec<(String, Vec<u8>)> {
    let le = mcap_recording(3, false);
    let mut out = vec![
        ("valid-little-endian.mcap".to_owned(), le.clone()),
        ("valid-big-endian.mcap".to_owned(), mcap_recording(3, true)),
    ];
    out.extend(damaged("little-endian.mcap", &le));

    let t = Timestamp(1_000_000);
    let scan = ros2::laser_scan(&seed_scan(10, t), 0.1, 30.0, false);
    let mut long = scan.clone();
    // The count after the header (20 bytes) and seven floats.
    long[4 + 20 + 28..4 + 20 + 32].copy_from_slice(&1000u32.to_le_bytes());
    let odom = ros2::odometry(t, &Pose2d::new(1.0, 2.0, 0.5), 0.1, 0.0, false);
    let mut bad = ros2::Recording::new();
    bad.ros_channels();
    bad.message("/odom", t, &odom);
    bad.message("/scan", t, &long);
    out.push(("scan-count-1000.mcap".into(), bad.finish()));

    let mut no_odom = ros2::Recording::new();
    no_odom.ros_channels();
    no_odom.message("/scan", t, &scan);
    out.push(("no-odometry.mcap".into(), no_odom.finish()));

    let mut typed = ros2::Recording::new();
    typed.channel("/scan", "sensor_msgs/msg/PointCloud2", "cdr");
    typed.channel("/odom", "nav_msgs/msg/Odometry", "json");
    typed.message("/odom", t, b"{}");
    typed.message("/scan", t, &[0, 1, 0, 0]);
    out.push(("foreign-types.mcap".into(), typed.finish()));

    let tf = ros2::tf_message(
        t,
        &[("base_link", "mount", MOUNT), ("mount", "laser", MOUNT)],
        true,
    );
    out.extend([
        ("payload-scan.cdr".to_owned(), scan),
        ("payload-scan-count-1000.cdr".to_owned(), long),
        ("payload-odometry.cdr".to_owned(), odom),
        ("payload-tf-big-endian.cdr".to_owned(), tf),
        (
            "payload-tf-count-max.cdr".to_owned(),
            vec![0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff],
        ),
        (
            "foreign-carmen.mcap".to_owned(),
            b"ODOM 0 0 0 0 0 0 1.0 h 0\nFLASER 1 1.0 0 0 0 0 0 0 1.0 h 0\n".to_vec(),
        ),
    ]);
    out
}

/// The `rosbag_replay` seeds: valid bags in one chunk and in one chunk a message, one with a
/// scan whose count claims 1000 readings, one without odometry; a bag never closed
/// (`index_pos` 0), one whose index is said to start inside its header, one whose header
/// counts a chunk its index does not list; cut and flipped copies; bare ROS 1 payloads (for
/// the decoders); an old-format header and a non-bag file.
fn bag_seeds() -> Vec<(String, Vec<u8>)> {
    let one_chunk = bag_recording(3, 1 << 20);
    let mut out = vec![
        ("valid-one-chunk.bag".to_owned(), one_chunk.clone()),
        (
            "valid-chunk-per-message.bag".to_owned(),
            bag_recording(3, 1),
        ),
    ];
    out.extend(damaged("one-chunk.bag", &one_chunk));
    let index_pos = |b: &mut Vec<u8>, v: u64| {
        b[ros1::INDEX_POS_AT..][..8].copy_from_slice(&v.to_le_bytes());
    };
    let mut open = one_chunk.clone();
    index_pos(&mut open, 0);
    out.push(("index-pos-0.bag".into(), open));
    let mut inside = one_chunk.clone();
    index_pos(&mut inside, 100);
    out.push(("index-pos-in-header.bag".into(), inside));
    let mut beyond = one_chunk.clone();
    index_pos(&mut beyond, u64::MAX);
    out.push(("index-pos-u64-max.bag".into(), beyond));

    let t = Timestamp(1_000_000);
    let scan = ros1::scan_payload(&seed_scan(10, t), 0.1, 30.0);
    let mut long = scan.clone();
    // The count after the header (seq, stamp, "laser": 21 bytes) and seven floats.
    long[21 + 28..21 + 32].copy_from_slice(&1000u32.to_le_bytes());
    let odom = ros1::odometry_payload(t, &Pose2d::new(1.0, 2.0, 0.5), 0.1, 0.0);
    let mut bad = ros1::BagWriter::new(1 << 20);
    bad.ros_connections();
    bad.message("/odom", t, &odom);
    bad.message("/scan", t, &long);
    out.push(("scan-count-1000.bag".into(), bad.finish()));
    let mut no_odom = ros1::BagWriter::new(1 << 20);
    no_odom.ros_connections();
    no_odom.message("/scan", t, &scan);
    out.push(("no-odometry.bag".into(), no_odom.finish()));

    let tf = ros1::transforms_payload(
        t,
        &[("base_link", "mount", MOUNT), ("mount", "laser", MOUNT)],
    );
    let mut trailing = odom.clone();
    trailing.push(0);
    out.extend([
        ("payload-scan.ros1".to_owned(), scan),
        ("payload-scan-count-1000.ros1".to_owned(), long),
        ("payload-odometry.ros1".to_owned(), odom),
        ("payload-odometry-trailing-byte.ros1".to_owned(), trailing),
        ("payload-tf.ros1".to_owned(), tf),
        (
            "foreign-rosrecord-1.2.bag".to_owned(),
            b"#ROSRECORD V1.2\n\0\0\0\0".to_vec(),
        ),
        (
            "foreign-carmen.bag".to_owned(),
            b"ODOM 0 0 0 0 0 0 1.0 h 0\nFLASER 1 1.0 0 0 0 0 0 0 1.0 h 0\n".to_vec(),
        ),
    ]);
    out
}

/// The valid seeds of both targets open and give every odometry message and every scan
/// after the first odometry as a record, the scans' odometry interpolated; the seeds that
/// are bad in one place are refused there. So the committed corpora keep reaching the
/// decoders and the interpolation, not only the container's errors.
#[test]
fn committed_replay_seeds_reach_records_and_their_errors() {
    committed_seeds_of::<McapFile>("mcap_replay", "mcap", replay_mcap);
    committed_seeds_of::<BagFile>("rosbag_replay", "bag", replay_bag);
}

type Replay = fn(&Path, &RosTopics, &Settings, &ReplayOptions) -> Result<ReplayOutput, ReplayError>;

/// The checks of [`committed_replay_seeds_reach_records_and_their_errors`] for one target:
/// each of its valid seeds (three odometry steps) gives 7 records and replays with its 3
/// scans interpolated; its scan whose count claims 1000 readings is refused naming `ranges`.
fn committed_seeds_of<M: RosMessages>(target: &str, ext: &str, replay: Replay) {
    let topics = RosTopics::default();
    let settings = committed_settings();
    let options = ReplayOptions::default();
    let dir = corpus(target);
    let valid: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("the corpus folder")
        .map(|e| e.expect("an entry").path())
        .filter(|p| {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
            name.is_some_and(|n| n.starts_with("valid-") && n.ends_with(ext))
        })
        .collect();
    assert_eq!(valid.len(), 2, "{valid:?}");
    for path in &valid {
        let mut r = RosRecords::<M>::open(path, &topics).expect("opens");
        let mut n = 0;
        while let Some(record) = r.next_record() {
            record.expect("a record");
            n += 1;
        }
        assert_eq!(n, 7, "{}", path.display());
        let out = replay(path, &topics, &settings, &options).expect("replays");
        let sync = (out.trajectory.len(), out.odometry_sync.interpolated);
        assert_eq!(sync, (3, 3), "{}", path.display());
    }
    let bad = dir.join(format!("scan-count-1000.{ext}"));
    let e = replay(&bad, &topics, &settings, &options)
        .err()
        .expect("refused");
    assert!(e.to_string().contains("field `ranges`"), "{e}");
}

/// Not a check: writes the hand-made `mcap_replay` and `rosbag_replay` seeds into
/// `fuzz/corpus/` (`cargo test -p contextslam-tests --test fuzz_corpus -- --ignored
/// write_replay_seeds`).
#[test]
#[ignore = "writes the seed files; run by hand after changing the seeds"]
fn write_replay_seeds() {
    for (target, seeds, body) in [
        (
            "mcap_replay",
            mcap_seeds(),
            fuzz_bodies::mcap_replay as fn(&[u8]),
        ),
        ("rosbag_replay", bag_seeds(), fuzz_bodies::rosbag_replay),
    ] {
        let dir = corpus(target);
        std::fs::create_dir_all(&dir).expect("the corpus folder");
        for (name, bytes) in seeds {
            // Every seed is one the body is happy with, and within its input cap.
            assert!(bytes.len() <= MAX_INPUT, "{name}: {} bytes", bytes.len());
            body(&bytes);
            std::fs::write(dir.join(&name), &bytes).expect("a seed is written");
        }
    }
}
