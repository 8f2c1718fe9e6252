//! The bodies of the fuzz targets (`fuzz/fuzz_targets/<target>.rs`), shared with the corpus
//! replay test (`tests/tests/fuzz_corpus.rs`), so the fuzzer and `cargo test` run the same code.
//!
//! Each `pub fn <target>(data: &[u8])` decodes the bytes (text, or a structured input through
//! [`arbitrary`]), runs the code under test, and asserts the invariants that code documents. An
//! assertion failure is what the fuzzer reports as a crash; input that cannot be decoded simply
//! returns. The oracles are written from the documentation of the code under test, not copied
//! from its implementation: where one must agree with the core bit for bit (cluster membership,
//! the stop zone) it repeats the documented formula with the same `f32` operations.
//!
//! Every body is bounded (input lengths are capped below), so one execution stays in the
//! milliseconds and a corpus replays in seconds.

use std::path::Path;
use std::sync::OnceLock;

use arbitrary::{Arbitrary, Unstructured};
use contextslam_core::action_deliberation::{
    AisleCandidate, Command, Deliberation, DeliberationError, DeliberationLimits, Event,
    FailReason, MAX_QUERY_ITEMS, State,
};
use contextslam_core::command_gate::{
    CommandGate, GateLimits, GateReasons, Twist, blocked, nearest_in_path,
};
use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::context_map::TextObservation;
use contextslam_core::context_slam::FilterStats;
use contextslam_core::laser_scan::BeamClass;
use contextslam_core::leg_detector::{
    self, ClusterParams, ClusterSet, EDGE_DROP, MAX_CLUSTER_POINTS, MAX_CLUSTERS, MAX_PEOPLE,
    Person, UNCLASSIFIED_WEIGHT,
};
use contextslam_core::occupancy_grid::GridError;
use contextslam_core::tile_arena::TILE_CELLS;
use contextslam_core::{
    BeamReading, ContextSlam, FilterBuffers, LaserScan, Outcome, Pose2, ScanGeometry, SlamConfig,
    SlamError, Timestamp,
};
use contextslam_mission::carmen::{CarmenError, CarmenReader, LaserRecord, Record};
use contextslam_mission::context_map_file::{
    FORMAT_VERSION, MAGIC, MAX_PAYLOAD, MapFileError, SavedMap,
};
use contextslam_mission::filter_memory::FilterMemory;
use contextslam_mission::log_replay::{self, MAX_BEAMS, ReplayError};
use contextslam_mission::relations::parse_relations;
use contextslam_mission::settings::{Settings, SettingsError};
use contextslam_mission::timestamp::Timestamp as LogTimestamp;
use contextslam_mission::tum::parse_tum;
use contextslam_sim::sim::SimConfig;
use contextslam_sim::sim_config_file::SimConfigError;
use contextslam_sim::world::World;
use contextslam_sim::world_file::WorldError;
use sha2::{Digest, Sha256};

/// A fuzz body: decodes the bytes, runs the code under test, panics on a broken invariant.
pub type Body = fn(&[u8]);

pub use crate::codec_fuzz::hokuyo_scip2::hokuyo_scip2;
pub use crate::codec_fuzz::kobuki::kobuki;
pub use crate::codec_fuzz::rplidar::rplidar;
/// Every target, by name: the fuzz target of that name and the corpus folder
/// `fuzz/corpus/<name>/` replay this body.
/// The device codec bodies live in `codec_fuzz`, one file per codec.
pub use crate::codec_fuzz::velodyne_vlp16::velodyne_vlp16;
pub use crate::replay_fuzz::{mcap_replay::mcap_replay, rosbag_replay::rosbag_replay};

pub const TARGETS: [(&str, Body); 17] = [
    ("carmen_reader", carmen_reader),
    ("world_file", world_file),
    ("relations", relations),
    ("tum", tum),
    ("settings", settings),
    ("sim_config", sim_config),
    ("map_file", map_file),
    ("filter_update", filter_update),
    ("leg_detector", leg_detector),
    ("deliberation", deliberation),
    ("command_gate", command_gate),
    ("hokuyo_scip2", hokuyo_scip2),
    ("kobuki", kobuki),
    ("rplidar", rplidar),
    ("velodyne_vlp16", velodyne_vlp16),
    ("mcap_replay", mcap_replay),
    ("rosbag_replay", rosbag_replay),
];

// ---------------------------------------------------------------------------------------------
// Shared helpers
// ---------------------------------------------------------------------------------------------

/// The committed configuration, parsed once (the fuzzer calls a body millions of times).
fn committed_settings() -> &'static Settings {
    static SETTINGS: OnceLock<Settings> = OnceLock::new();
    SETTINGS.get_or_init(|| {
        Settings::parse(
            include_str!("../../config/contextslam.toml"),
            Path::new("config/contextslam.toml"),
        )
        .expect("the committed configuration parses")
    })
}

/// The input's lines as the line readers count them: line `k` (1-based) is `lines[k - 1]`.
/// A trailing newline leaves an empty last piece, which no reader counts as a line; it is
/// blank, so no check below can name it.
fn split_lines(data: &[u8]) -> Vec<&[u8]> {
    data.split(|&b| b == b'\n').collect()
}

/// The whitespace-separated tokens of one line, as the readers split it (invalid UTF-8
/// becomes U+FFFD first).
fn tokens_of(line: &[u8]) -> Vec<String> {
    String::from_utf8_lossy(line)
        .split_ascii_whitespace()
        .map(str::to_owned)
        .collect()
}

/// A line the line-oriented readers must read: neither blank nor a `#` comment.
fn is_data_line(line: &[u8]) -> bool {
    tokens_of(line).first().is_some_and(|t| !t.starts_with('#'))
}

/// The field number `N` of a message `... field N ...` (fields numbered from 1).
fn field_number(field: &str, prefix: &str) -> Option<usize> {
    let rest = field.strip_prefix(prefix)?;
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().ok()
}

/// The documented invariant of [`LaserScan`]: [`LaserScan::is_valid`], the class counts add up
/// to the length, every hit has a finite range within the geometry's limits and a finite
/// robot-frame endpoint. (The endpoint clause once failed: a finite but huge `angle_increment`
/// made a beam's bearing overflow and its endpoint NaN; the core now marks such beams invalid.)
fn assert_scan_valid<const N: usize>(scan: &LaserScan<N>) {
    assert!(scan.is_valid(), "an invalid scan was built: {scan:?}");
    let c = scan.counts();
    assert_eq!(
        c.hits as usize + c.no_return as usize + c.invalid as usize,
        scan.len(),
        "beam counts do not add up"
    );
    let g = scan.geometry();
    for (i, b) in scan.beams().enumerate() {
        assert!(
            (0.0..=1.0).contains(&b.weight),
            "beam {i}: weight {}",
            b.weight
        );
        if b.class == BeamClass::Hit {
            assert!(
                b.range.is_finite() && b.range >= g.min_range && b.range <= g.max_range,
                "beam {i}: hit at range {}",
                b.range
            );
            let p = scan.hit_point(i).expect("a hit has an endpoint");
            assert!(
                p[0].is_finite() && p[1].is_finite(),
                "beam {i}: hit at range {} has the endpoint {p:?} (geometry {g:?}): the \
                 LaserScan invariant promises a finite robot-frame endpoint",
                b.range
            );
        } else {
            assert!(
                scan.hit_point(i).is_none(),
                "beam {i}: a non-hit has an endpoint"
            );
        }
    }
}

/// A reading decoded from fuzz bytes: mostly plausible ranges, so that clusters, matches and
/// stop zones happen, and raw bits for NaN, infinities, negatives and huge values.
#[derive(Arbitrary, Debug, Clone, Copy)]
enum RangeInput {
    /// Centimetres, 0 to 2.55 m (near the robot: stop zones, legs).
    Near(u8),
    /// Millimetres, 0 to 65.5 m.
    Millimetres(u16),
    /// The previous beam's range plus this many centimetres (runs of close endpoints).
    Step(i8),
    /// Any `f32` at all.
    Bits(u32),
    /// The sensor saw nothing.
    NoReturn,
}

/// Turns [`RangeInput`]s into readings; `Step` continues from the previous range (2 m first).
fn readings_of(inputs: &[RangeInput]) -> Vec<BeamReading> {
    let mut previous = 2.0f32;
    inputs
        .iter()
        .map(|r| {
            let v = match *r {
                RangeInput::Near(cm) => f32::from(cm) * 0.01,
                RangeInput::Millimetres(mm) => f32::from(mm) * 0.001,
                RangeInput::Step(cm) => previous + f32::from(cm) * 0.01,
                RangeInput::Bits(b) => f32::from_bits(b),
                RangeInput::NoReturn => return BeamReading::NoReturn,
            };
            previous = v;
            BeamReading::Range(v)
        })
        .collect()
}

/// A scan's geometry: a usual laser's, or any `f32`s at all.
#[derive(Arbitrary, Debug, Clone, Copy)]
enum GeometryInput {
    /// 180° in front, `beams` beams (the increment follows the count), 8 m.
    Half,
    /// A full circle at the increment that closes it for the count, 8 m.
    Full,
    /// Every field raw.
    Raw {
        angle_min: f32,
        angle_increment: f32,
        min_range: f32,
        max_range: f32,
        sensor: [f32; 3],
    },
}

impl GeometryInput {
    fn geometry(self, beams: usize) -> ScanGeometry {
        let steps = beams.saturating_sub(1).max(1) as f32;
        match self {
            GeometryInput::Half => ScanGeometry {
                angle_min: -std::f32::consts::FRAC_PI_2,
                angle_increment: std::f32::consts::PI / steps,
                min_range: 0.05,
                max_range: 8.0,
                sensor_pose: Pose2::new(0.1, 0.0, 0.0),
            },
            GeometryInput::Full => ScanGeometry {
                angle_min: -std::f32::consts::PI,
                angle_increment: std::f32::consts::TAU / beams.max(1) as f32,
                min_range: 0.05,
                max_range: 8.0,
                sensor_pose: Pose2::IDENTITY,
            },
            GeometryInput::Raw {
                angle_min,
                angle_increment,
                min_range,
                max_range,
                sensor,
            } => ScanGeometry {
                angle_min,
                angle_increment,
                min_range,
                max_range,
                // Not `Pose2::new`: a raw heading outside (−π, π] must be seen by the core.
                sensor_pose: Pose2 {
                    x: sensor[0],
                    y: sensor[1],
                    theta: sensor[2],
                },
            },
        }
    }
}

/// Builds a scan and checks that `LaserScan::new` accepts exactly what its doc says it
/// accepts: no more readings than `N`, a valid geometry, one weight per reading.
fn build_scan<const N: usize>(
    stamp: Timestamp,
    geometry: ScanGeometry,
    readings: &[BeamReading],
    weights: Option<&[f32]>,
) -> Option<LaserScan<N>> {
    let result = LaserScan::<N>::new(stamp, geometry, readings, weights);
    let should_fail = readings.len() > N
        || !geometry.is_valid()
        || weights.is_some_and(|w| w.len() != readings.len());
    match result {
        Ok(scan) => {
            assert!(!should_fail, "LaserScan::new accepted {geometry:?}");
            assert_eq!(scan.len(), readings.len());
            assert_scan_valid(&scan);
            Some(scan)
        }
        Err(e) => {
            assert!(should_fail, "LaserScan::new refused a valid scan: {e:?}");
            None
        }
    }
}

// ---------------------------------------------------------------------------------------------
// carmen_reader
// ---------------------------------------------------------------------------------------------

const CARMEN_FILE: &str = "fuzz.clf";
const CARMEN_KINDS: [&str; 4] = ["FLASER", "ROBOTLASER1", "ODOM", "PARAM"];

/// The CARMEN log reader (`mission/src/carmen.rs`) on any bytes.
///
/// Invariants: no panic; items come in file order, at most one per line, each naming a line
/// that exists; a record comes from a line of its kind and holds what the line says (ranges
/// bit for bit, counts, timestamps), every value finite; the scan the replay builds from it is
/// a valid [`LaserScan`] (or a typed error naming the same line); an error names the file,
/// the line and a field of that line, and only a line of a read message type can give one;
/// every other message type is skipped and counted; all bytes are consumed.
pub fn carmen_reader(data: &[u8]) {
    let lines = split_lines(data);
    let mut reader = CarmenReader::new(data, CARMEN_FILE);
    let mut last_line = 0usize;
    let mut readings = Vec::new();
    for item in reader.by_ref() {
        let line = match &item {
            Ok(r) => r.line(),
            Err(e) => e.line,
        };
        assert!(
            line > last_line && line <= lines.len(),
            "item at line {line} after line {last_line}, {} lines: {item:?}",
            lines.len()
        );
        last_line = line;
        let tokens = tokens_of(lines[line - 1]);
        let kind = tokens.first().map_or("", String::as_str);
        match item {
            Ok(Record::Laser(r)) => check_laser_record(&r, &tokens, &mut readings),
            Ok(Record::Odometry(o)) => {
                assert_eq!(kind, "ODOM", "an odometry record from line {line}");
                assert_eq!(tokens.len(), 10, "ODOM has 10 fields");
                assert!(o.pose.is_finite() && o.tv.is_finite() && o.rv.is_finite());
                assert_eq!(o.pose.x, tokens[1].parse::<f64>().unwrap());
                assert_eq!(o.tv, tokens[4].parse::<f64>().unwrap());
                assert_eq!(Ok(o.ipc_timestamp), tokens[7].parse::<LogTimestamp>());
            }
            Ok(Record::Param { name, value, .. }) => {
                assert_eq!(kind, "PARAM", "a parameter from line {line}");
                assert_eq!((name.as_str(), value.as_str()), (&*tokens[1], &*tokens[2]));
            }
            Err(e) => check_carmen_error(&e, &tokens),
        }
    }
    assert!(reader.next().is_none(), "the reader is fused");
    assert_eq!(
        reader.bytes_read(),
        data.len() as u64,
        "every byte is consumed"
    );
    let expected_skipped = lines
        .iter()
        .filter(|l| {
            tokens_of(l)
                .first()
                .is_some_and(|k| !k.starts_with('#') && !CARMEN_KINDS.contains(&k.as_str()))
        })
        .count();
    let skipped: usize = reader.skipped_counts().values().sum();
    assert_eq!(skipped, expected_skipped, "skipped message lines");
}

fn check_laser_record(r: &LaserRecord, tokens: &[String], readings: &mut Vec<BeamReading>) {
    let kind = tokens.first().map_or("", String::as_str);
    let count = |i: usize| tokens[i].parse::<usize>().expect("a count");
    // The reading count, where the ranges start, where the timestamp is and how many fields
    // the line has, from the layouts in the module doc.
    let (n, first_range, ipc_index, fields) = match kind {
        "FLASER" => {
            let n = count(1);
            (n, 2, 2 + n + 6, 2 + n + 9)
        }
        "ROBOTLASER1" => {
            let n = count(8);
            let m = count(9 + n);
            let tail = 9 + n + 1 + m;
            (n, 9, tail + 11, tail + 14)
        }
        other => panic!("a laser record from a `{other}` line"),
    };
    assert_eq!(tokens.len(), fields, "{kind} field count");
    assert_eq!(r.ranges.len(), n, "range count");
    for (k, &v) in r.ranges.iter().enumerate() {
        let written: f32 = tokens[first_range + k].parse().expect("a range");
        assert!(
            v.to_bits() == written.to_bits() || (v.is_nan() && written.is_nan()),
            "range {k}: read {v}, written {written}"
        );
    }
    assert_eq!(
        Ok(r.ipc_timestamp),
        tokens[ipc_index].parse::<LogTimestamp>()
    );
    assert!(r.angle_min.is_finite() && r.angle_increment.is_finite());
    assert_eq!(r.max_range.is_some(), kind == "ROBOTLASER1");
    assert!(r.max_range.is_none_or(f32::is_finite));
    assert!(
        r.laser_offset.is_finite() && r.odometry.is_finite() && r.logger_timestamp.is_finite(),
        "a record with a non-finite value: {r:?}"
    );

    // The scan the replay (`contextslam map`) builds from it.
    let settings = committed_settings();
    match log_replay::build_scan(r, settings, readings, CARMEN_FILE) {
        Ok(scan) => {
            assert_eq!(scan.len(), r.ranges.len());
            assert_scan_valid(&*scan);
        }
        Err(ReplayError::TooManyBeams { line, beams, .. }) => {
            assert_eq!((line, beams), (r.line, r.ranges.len()));
            assert!(beams > MAX_BEAMS.min(usize::from(settings.slam.capacity.beams)));
        }
        Err(ReplayError::Filter { line, message, .. }) => {
            assert_eq!(line, r.line, "{message}");
            // Only a geometry the core's types cannot hold may be refused: a maximum range
            // not above the minimum, or a laser offset beyond f32.
            let max_range = r.max_range.unwrap_or(settings.carmen.flaser_max_range_m);
            let fits = |v: f64| v.abs() < f64::from(f32::MAX);
            let o = &r.laser_offset;
            assert!(
                !(max_range > settings.carmen.min_range_m
                    && fits(o.x)
                    && fits(o.y)
                    && fits(o.theta)),
                "line {line}: a representable geometry was refused: {message}"
            );
        }
        Err(other) => panic!("build_scan: unexpected error {other}"),
    }
}

fn check_carmen_error(e: &CarmenError, tokens: &[String]) {
    let kind = tokens.first().map_or("", String::as_str);
    assert_eq!(e.file, CARMEN_FILE);
    assert!(
        CARMEN_KINDS.contains(&kind),
        "an error on a `{kind}` line, which should be skipped: {e}"
    );
    assert!(!e.message.is_empty(), "{e:?}");
    assert!(
        e.to_string()
            .starts_with(&format!("{CARMEN_FILE}:{}: {kind} field ", e.line)),
        "the message names the file, the line and the field: {e}"
    );
    // Lines are far shorter than the reader's limit, so every error names a field of the line:
    // one that is there, or the first one missing.
    let n = field_number(&e.field, &format!("{kind} field ")).expect("a field number");
    assert!(
        (2..=tokens.len() + 1).contains(&n),
        "field {n} of a {}-field line: {e}",
        tokens.len()
    );
}

// ---------------------------------------------------------------------------------------------
// relations, tum
// ---------------------------------------------------------------------------------------------

/// The relations reader (`mission/src/relations.rs`) on any bytes.
///
/// Invariants: no panic; an accepted file gives one relation per data line, in order, each
/// holding its line's timestamps exactly and finite values equal to the written ones; a refused
/// file names a data line that exists and a field of it.
pub fn relations(data: &[u8]) {
    const FILE: &str = "fuzz.relations";
    let lines = split_lines(data);
    let data_lines: Vec<usize> = (1..=lines.len())
        .filter(|&k| is_data_line(lines[k - 1]))
        .collect();
    match parse_relations(data, FILE) {
        Ok(rels) => {
            assert_eq!(rels.len(), data_lines.len(), "one relation per data line");
            for (r, &k) in rels.iter().zip(&data_lines) {
                let t = tokens_of(lines[k - 1]);
                assert_eq!(r.line, k);
                assert_eq!(t.len(), 8);
                assert_eq!(Ok(r.t1), t[0].parse::<LogTimestamp>());
                assert_eq!(Ok(r.t2), t[1].parse::<LogTimestamp>());
                assert!(r.delta.is_finite(), "{r:?}");
                assert_eq!(r.delta.x, t[2].parse::<f64>().unwrap());
                assert_eq!(r.delta.y, t[3].parse::<f64>().unwrap());
                assert_eq!(r.delta.theta, t[7].parse::<f64>().unwrap());
            }
        }
        Err(e) => {
            assert_eq!(e.file, FILE);
            assert!(
                data_lines.contains(&e.line),
                "error on line {}: {e}",
                e.line
            );
            let n = field_number(&e.field, "field ").expect("a field number");
            assert!((1..=9).contains(&n), "{e}");
            assert!(
                e.to_string()
                    .starts_with(&format!("{FILE}:{}: field ", e.line))
            );
        }
    }
}

/// The TUM trajectory reader (`mission/src/tum.rs`) on any bytes.
///
/// Invariants: no panic; an accepted file gives one pose per data line with its timestamp
/// exactly, its position as written and a finite yaw in [−π, π]; a refused file names a data
/// line that exists and a field of it.
pub fn tum(data: &[u8]) {
    const FILE: &str = "fuzz.tum";
    let lines = split_lines(data);
    let data_lines: Vec<usize> = (1..=lines.len())
        .filter(|&k| is_data_line(lines[k - 1]))
        .collect();
    match parse_tum(data, FILE) {
        Ok(poses) => {
            assert_eq!(poses.len(), data_lines.len(), "one pose per data line");
            for ((t, p), &k) in poses.iter().zip(&data_lines) {
                let tokens = tokens_of(lines[k - 1]);
                assert_eq!(Ok(*t), tokens[0].parse::<LogTimestamp>());
                assert_eq!(p.x, tokens[1].parse::<f64>().unwrap());
                assert_eq!(p.y, tokens[2].parse::<f64>().unwrap());
                assert!(
                    p.theta.is_finite() && p.theta.abs() <= std::f64::consts::PI,
                    "line {k}: yaw {} from `{}`",
                    p.theta,
                    tokens.join(" ")
                );
            }
        }
        Err(e) => {
            assert_eq!(e.file, FILE);
            assert!(
                data_lines.contains(&e.line),
                "error on line {}: {e}",
                e.line
            );
            let n = field_number(&e.field, "field ")
                .or_else(|| field_number(&e.field, "fields "))
                .expect("a field number");
            assert!((1..=9).contains(&n), "{e}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// world_file, settings, sim_config
// ---------------------------------------------------------------------------------------------

/// 1-based lines of `text` as a TOML parser counts them (a line number may point just past the
/// last newline).
fn toml_lines(text: &str) -> usize {
    text.matches('\n').count() + 1
}

/// The simulator's world-file reader (`World::from_toml_str`, which `World::load` calls).
///
/// Invariants: no panic; an accepted world passes its own validation and survives a round trip
/// through the writer unchanged; an error names the origin and a line of the text.
pub fn world_file(data: &[u8]) {
    const ORIGIN: &str = "fuzz-world.toml";
    let text = String::from_utf8_lossy(data);
    match World::from_toml_str(&text, ORIGIN) {
        Ok(world) => {
            assert!(
                world.validate(ORIGIN).is_ok(),
                "an accepted world is invalid"
            );
            let written = world
                .to_toml_string()
                .expect("a valid world can be written");
            let again = World::from_toml_str(&written, ORIGIN)
                .unwrap_or_else(|e| panic!("the written world does not read back: {e}\n{written}"));
            assert_eq!(again, world, "the world changed in a write-read round trip");
        }
        Err(e) => {
            assert!(e.to_string().starts_with(ORIGIN), "{e}");
            let line = match &e {
                WorldError::Parse { line, .. } | WorldError::Invalid { line, .. } => *line,
                other => panic!("from_toml_str gave {other:?}"),
            };
            if let Some(l) = line {
                assert!((1..=toml_lines(&text)).contains(&l), "line {l}: {e}");
            }
            if let WorldError::Invalid { item, field, .. } = &e {
                assert!(!item.is_empty() && !field.is_empty(), "{e:?}");
            }
        }
    }
}

/// The configuration reader (`Settings::parse`, which `Settings::load` calls).
///
/// Invariants: no panic; an accepted configuration is valid (the filter's config and the
/// CARMEN conventions), its canonical TOML reads back to the same values and hash; an error
/// names the file.
pub fn settings(data: &[u8]) {
    const FILE: &str = "fuzz-config.toml";
    let text = String::from_utf8_lossy(data);
    match Settings::parse(&text, Path::new(FILE)) {
        Ok(s) => {
            assert!(s.slam.validate().is_ok());
            let c = &s.carmen;
            assert!(c.flaser_max_range_m.is_finite() && c.flaser_max_range_m > 0.0);
            assert!(c.min_range_m >= 0.0 && c.min_range_m < c.flaser_max_range_m);
            let hash = s.hash();
            assert!(hash.len() == 16 && hash.bytes().all(|b| b.is_ascii_hexdigit()));
            let canonical = toml::to_string(&s).expect("a valid configuration can be written");
            let again = Settings::parse(&canonical, Path::new(FILE))
                .unwrap_or_else(|e| panic!("the written configuration does not read back: {e}"));
            assert_eq!(again, s, "the configuration changed in a round trip");
            assert_eq!(again.hash(), hash);
        }
        Err(e) => {
            assert!(e.to_string().starts_with(FILE), "{e}");
            match e {
                SettingsError::Parse { .. } => {}
                SettingsError::Invalid { field, .. } => {
                    assert!(field.starts_with("slam.") || field.starts_with("carmen."));
                }
                SettingsError::Read { .. } => panic!("parse read a file"),
            }
        }
    }
}

/// The simulator configuration reader (`SimConfig::from_toml_str`, which `SimConfig::load`
/// calls).
///
/// Invariants: no panic; an accepted configuration passes its own validation and survives a
/// write-read round trip; an error names the origin and a line of the text.
pub fn sim_config(data: &[u8]) {
    const ORIGIN: &str = "fuzz-sim.toml";
    let text = String::from_utf8_lossy(data);
    match SimConfig::from_toml_str(&text, ORIGIN) {
        Ok(c) => {
            assert!(c.validate().is_ok(), "an accepted configuration is invalid");
            let written = toml::to_string(&c).expect("a valid configuration can be written");
            let again = SimConfig::from_toml_str(&written, ORIGIN)
                .unwrap_or_else(|e| panic!("the written configuration does not read back: {e}"));
            assert_eq!(again, c, "the configuration changed in a round trip");
        }
        Err(e) => {
            assert!(e.to_string().starts_with(ORIGIN), "{e}");
            let line = match &e {
                SimConfigError::Parse { line, .. } | SimConfigError::Invalid { line, .. } => *line,
                SimConfigError::Io { .. } => panic!("from_toml_str read a file"),
            };
            if let Some(l) = line {
                assert!((1..=toml_lines(&text)).contains(&l), "line {l}: {e}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// map_file
// ---------------------------------------------------------------------------------------------

/// The path the `map_file` body names its input by; every error must start with it.
const MAP_PATH: &str = "fuzz-map.cslam";
/// Header length of a `.cslam` file (magic, version, payload length), from its format table.
const MAP_HEADER: usize = 20;
/// Checksum length of a `.cslam` file (SHA-256), from its format table.
const MAP_CHECKSUM: usize = 32;

/// The committed configuration's hash, computed once (a TOML write and a SHA-256 per call
/// would dominate the body).
fn committed_hash() -> &'static str {
    static HASH: OnceLock<String> = OnceLock::new();
    HASH.get_or_init(|| committed_settings().hash())
}

/// A `.cslam` file around `payload`, built from the module doc's table (magic, version 1,
/// length, payload, SHA-256 of everything before), independently of `SavedMap::to_bytes`.
pub fn map_frame(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(MAP_HEADER + payload.len() + MAP_CHECKSUM);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    let digest = Sha256::digest(&out);
    out.extend_from_slice(&digest);
    out
}

/// What the frame of a file (everything but the payload's content) says, by the format table:
/// the first documented layer it breaks, or `None` when the frame is sound.
#[derive(Debug, PartialEq)]
enum FrameFault {
    NotAMap,
    Truncated { expected: u64, actual: u64 },
    Version(u32),
    TooLong(u64),
    Trailing(u64),
    Checksum,
}

fn frame_fault(data: &[u8]) -> Option<FrameFault> {
    if data.get(..MAGIC.len()) != Some(&MAGIC[..]) {
        return Some(FrameFault::NotAMap);
    }
    let actual = data.len() as u64;
    let Some(header) = data.get(..MAP_HEADER) else {
        return Some(FrameFault::Truncated {
            expected: MAP_HEADER as u64,
            actual,
        });
    };
    let version = u32::from_le_bytes([header[8], header[9], header[10], header[11]]);
    if version != FORMAT_VERSION {
        return Some(FrameFault::Version(version));
    }
    let mut n = [0u8; 8];
    n.copy_from_slice(&header[12..20]);
    let n = u64::from_le_bytes(n);
    if n > MAX_PAYLOAD {
        return Some(FrameFault::TooLong(n));
    }
    let expected = (MAP_HEADER + MAP_CHECKSUM) as u64 + n;
    if actual < expected {
        return Some(FrameFault::Truncated { expected, actual });
    }
    if actual > expected {
        return Some(FrameFault::Trailing(actual - expected));
    }
    let end = MAP_HEADER + n as usize;
    (Sha256::digest(&data[..end]).as_slice() != &data[end..]).then_some(FrameFault::Checksum)
}

/// The fields `SavedMap::validate` may name (a top-level field, or an element of a list).
fn is_map_field(field: &str) -> bool {
    ["resolution_m", "center", "home"].contains(&field)
        || ["tiles[", "landmarks[", "aisles[", "products["]
            .iter()
            .any(|p| field.starts_with(p))
}

/// The checks of one `from_bytes` result. `fault` is what the frame oracle expects (`None`:
/// the frame is sound, so only the payload can be refused).
fn check_map_result(result: &Result<SavedMap, MapFileError>, fault: Option<&FrameFault>) {
    let prefix = format!("{MAP_PATH}: ");
    match (result, fault) {
        (Ok(map), None) => check_accepted_map(map),
        (Ok(map), Some(f)) => panic!("a file with the frame fault {f:?} was accepted: {map:?}"),
        (Err(e), _) => {
            let msg = e.to_string();
            assert!(
                msg.starts_with(&prefix),
                "the error does not name the file: {msg}"
            );
            match (e, fault) {
                (MapFileError::NotAMap { .. }, Some(FrameFault::NotAMap))
                | (MapFileError::Checksum { .. }, Some(FrameFault::Checksum)) => {}
                (
                    MapFileError::Truncated {
                        expected, actual, ..
                    },
                    Some(FrameFault::Truncated {
                        expected: e2,
                        actual: a2,
                    }),
                ) => assert_eq!((expected, actual), (e2, a2), "{msg}"),
                (MapFileError::Version { found, .. }, Some(FrameFault::Version(v))) => {
                    assert_eq!(found, v, "{msg}");
                }
                (MapFileError::TrailingBytes { extra, .. }, Some(FrameFault::Trailing(x))) => {
                    assert_eq!(extra, x, "{msg}");
                }
                (MapFileError::Invalid { field, .. }, Some(FrameFault::TooLong(_))) => {
                    assert_eq!(field, "payload length", "{msg}");
                }
                (MapFileError::Decode { message, .. }, None) => {
                    assert!(!message.is_empty(), "{msg}");
                }
                (MapFileError::Invalid { field, problem, .. }, None) => {
                    assert!(is_map_field(field) && !problem.is_empty(), "{msg}");
                }
                (other, f) => panic!("the frame oracle says {f:?}, from_bytes says {other:?}"),
            }
        }
    }
}

/// What an accepted map must be: valid, finite, and stable under a save–load–save.
fn check_accepted_map(map: &SavedMap) {
    let path = Path::new(MAP_PATH);
    assert!(map.validate(path).is_ok(), "an accepted map is invalid");
    // The module promises the filter finite numbers; every f32 of the file, one list.
    let mut numbers: Vec<(String, f32)> = vec![("resolution_m".into(), map.resolution_m)];
    numbers.extend(map.center.iter().map(|&v| ("center".into(), v)));
    numbers.extend(map.home.iter().map(|&v| ("home".into(), v)));
    for (i, l) in map.landmarks.iter().enumerate() {
        let name = format!("landmarks[{i}]");
        numbers.extend(l.mean.iter().chain(&l.cov).map(|&v| (name.clone(), v)));
        numbers.extend(l.seen_from.map(|v| (format!("{name}.seen_from"), v)));
        assert!(!l.text.is_empty() && l.observations > 0, "{name}: {l:?}");
        // Positive-definite: the diagonal and the determinant positive.
        let [xx, xy, yy] = l.cov;
        assert!(
            xx > 0.0 && yy > 0.0 && xx * yy - xy * xy > 0.0,
            "{name}: {l:?}"
        );
    }
    for (i, a) in map.aisles.iter().enumerate() {
        let v = a
            .axis
            .iter()
            .chain(&a.entrances)
            .flatten()
            .chain([&a.width_m]);
        numbers.extend(v.map(|&v| (format!("aisles[{i}]"), v)));
    }
    for (i, p) in map.products.iter().enumerate() {
        numbers.extend(
            p.position
                .iter()
                .map(|&v| (format!("products[{i}].position"), v)),
        );
        numbers.extend(p.seen_from.map(|v| (format!("products[{i}].seen_from"), v)));
    }
    for (field, v) in &numbers {
        assert!(v.is_finite(), "an accepted map holds {v} in `{field}`");
    }
    let mut indices = std::collections::BTreeSet::new();
    for t in &map.tiles {
        assert_eq!(t.cells.len(), TILE_CELLS, "tile {}", t.index);
        assert!(indices.insert(t.index), "tile {} twice", t.index);
    }
    assert_eq!(
        map.core_tiles().count(),
        map.tiles.len(),
        "a validated tile does not reach the filter"
    );

    // Save, load, save: equal, then byte-identical (the module doc's promise).
    let bytes = map.to_bytes().expect("an accepted map encodes");
    let again = SavedMap::from_bytes(&bytes, path)
        .unwrap_or_else(|e| panic!("a re-encoded map does not read back: {e}"));
    assert_eq!(&again, map, "the map changed in a save-load round trip");
    assert_eq!(
        again.to_bytes().expect("it encodes"),
        bytes,
        "save-load-save is not byte-identical"
    );

    // Against the committed configuration: another hash is refused naming both; with the same
    // hash, the map is taken exactly when the pyramid can be laid out on its centre and every
    // tile lies inside it.
    let slam = &committed_settings().slam;
    let hash = committed_hash();
    let verdict = map.check_config(slam, hash, path);
    if map.config_hash != hash {
        match verdict {
            Err(MapFileError::ConfigMismatch {
                found, expected, ..
            }) => assert_eq!(
                (found.as_str(), expected.as_str()),
                (map.config_hash.as_str(), hash)
            ),
            other => panic!("another configuration's map gave {other:?}"),
        }
        return;
    }
    match (slam.pyramid(map.center), verdict) {
        (Err(_), Err(MapFileError::Invalid { field, .. })) => assert_eq!(field, "center"),
        (Ok(pyramid), verdict) => {
            let count = pyramid.tile_count();
            let first_out = map.tiles.iter().position(|t| t.index as usize >= count);
            match (first_out, verdict) {
                (None, Ok(())) => {}
                (Some(i), Err(MapFileError::Invalid { field, .. })) => {
                    assert_eq!(field, format!("tiles[{i}].index"));
                }
                (out, v) => panic!("first tile outside the pyramid {out:?}, check_config {v:?}"),
            }
        }
        (p, v) => panic!("pyramid {p:?}, check_config {v:?}"),
    }
}

/// The saved context map reader (`SavedMap::from_bytes`, which `SavedMap::load` calls), and
/// the checks a map then meets before the filter takes it (`check_config`, `core_tiles`).
///
/// The SHA-256 refuses almost every mutated file before the decoder sees it, so the bytes are
/// read three ways: as a whole file; as a payload behind a correct frame (header and checksum
/// built here); and, when they start like a file, the part where a file's payload lies,
/// re-framed — so mutations of a valid file reach the postcard decoder and `validate`.
///
/// Invariants: no panic; a whole file is refused for the first layer of the format it breaks
/// (not a map, too short for a header, another version, a payload length over `MAX_PAYLOAD`,
/// truncated, trailing bytes, checksum), with the numbers of that file; behind a sound frame
/// only `Decode` or `Invalid` (naming a field of the map) is possible; every error starts with
/// the path. An accepted map passes `validate`, holds only finite numbers, SPD covariances,
/// full tiles with distinct indices that all reach the filter, reads back equal after a save
/// and saves again byte for byte; against the committed configuration it is refused for another
/// hash (naming both) and otherwise exactly when a tile lies outside the pyramid.
pub fn map_file(data: &[u8]) {
    let path = Path::new(MAP_PATH);
    let fault = frame_fault(data);
    check_map_result(&SavedMap::from_bytes(data, path), fault.as_ref());

    let framed = map_frame(data);
    check_map_result(&SavedMap::from_bytes(&framed, path), None);

    if data.starts_with(&MAGIC) && data.len() >= MAP_HEADER + MAP_CHECKSUM {
        let inner = &data[MAP_HEADER..data.len() - MAP_CHECKSUM];
        let reframed = map_frame(inner);
        check_map_result(&SavedMap::from_bytes(&reframed, path), None);
        // A sound file is its own re-framing.
        if fault.is_none() {
            assert_eq!(
                reframed, data,
                "a sound file differs from its payload re-framed"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// filter_update
// ---------------------------------------------------------------------------------------------

/// Beams per scan of the filter target (the filter's `capacity.beams`).
const FILTER_BEAMS: usize = 64;
/// Readings per execution: enough to initialise, skip, jump, update and resample.
const FILTER_MAX_READINGS: usize = 8;
/// Text observations per reading (the filter's own cap is 32).
const FILTER_MAX_TEXTS: usize = 6;

#[derive(Arbitrary, Debug)]
struct FilterInput {
    seed: u64,
    particles: u8,
    resample_threshold: Option<f32>,
    weight_temperature: Option<f32>,
    linear_update: Option<f32>,
    initial: PoseInput,
    geometry: GeometryInput,
    readings: Vec<FilterReading>,
}

/// A pose: the origin, a small one, or any `f32`s (a heading outside (−π, π] included).
#[derive(Arbitrary, Debug, Clone, Copy)]
enum PoseInput {
    Origin,
    /// Centimetres and milliradians.
    Small {
        x: i8,
        y: i8,
        theta: i16,
    },
    Raw {
        x: f32,
        y: f32,
        theta: f32,
    },
}

impl PoseInput {
    fn pose(self) -> Pose2 {
        match self {
            PoseInput::Origin => Pose2::IDENTITY,
            PoseInput::Small { x, y, theta } => Pose2::new(
                f32::from(x) * 0.01,
                f32::from(y) * 0.01,
                f32::from(theta) * 0.001,
            ),
            PoseInput::Raw { x, y, theta } => Pose2 { x, y, theta },
        }
    }
}

/// The odometry of a reading.
#[derive(Arbitrary, Debug, Clone, Copy)]
enum OdometryInput {
    /// Did not move.
    Same,
    /// Moved by (cm, cm, 10 mrad) in its own frame: up to 1.27 m and 1.27 rad.
    Step { x: i8, y: i8, theta: i8 },
    /// Any pose (the robot does not move; its odometry reports this).
    Raw { x: f32, y: f32, theta: f32 },
}

#[derive(Arbitrary, Debug)]
enum StampInput {
    /// Milliseconds after the previous reading.
    After(u16),
    /// Any time at all (backwards, far ahead).
    Raw(i64),
}

#[derive(Arbitrary, Debug)]
enum WeightsInput {
    /// No weights: every beam 1.
    None,
    /// One per beam (padded with 1, truncated to the beam count).
    Each(Vec<f32>),
    /// As given: the count may not match, which `LaserScan::new` must refuse.
    AsGiven(Vec<f32>),
}

#[derive(Arbitrary, Debug)]
struct FilterReading {
    stamp: StampInput,
    odometry: OdometryInput,
    ranges: Vec<RangeInput>,
    /// When set, the beams repeat the previous scan (a static scene, so the matcher succeeds).
    repeat_previous: bool,
    weights: WeightsInput,
    texts: Vec<TextInput>,
}

#[derive(Arbitrary, Debug)]
enum TextChoice {
    /// One of a few strings, so associations (Eq. 11) happen.
    Pick(u8),
    /// Anything (empty, longer than the interner takes, any UTF-8).
    Raw(String),
}

#[derive(Arbitrary, Debug)]
enum MeasurementInput {
    /// Range (cm), bearing (mrad), σ_r (mm), σ_b (mrad): mostly within the valid bounds.
    Sane {
        range: u16,
        bearing: i16,
        sigma_range: u8,
        sigma_bearing: u8,
    },
    Raw {
        range: f32,
        bearing: f32,
        sigma_range: f32,
        sigma_bearing: f32,
    },
}

#[derive(Arbitrary, Debug)]
enum CaptureInput {
    /// Seen at this reading's odometry.
    Now,
    /// Seen this many readings ago.
    Back(u8),
    /// Any odometry pose.
    Raw { x: f32, y: f32, theta: f32 },
}

#[derive(Arbitrary, Debug)]
struct TextInput {
    text: TextChoice,
    measurement: MeasurementInput,
    capture: CaptureInput,
}

const TEXT_PICKS: [&str; 5] = ["tea", "cereal", "pasta", "tee", "aisle 7 coffee"];

/// The committed filter configuration shrunk so that one execution takes milliseconds:
/// `particles` particles, a 20 × 20 m map, 64 beams, short beams, small stores. The tile arena
/// holds every particle's whole map and the trajectory store a node per particle and reading,
/// so neither can run out: running out would be a finding.
fn small_filter_config(input: &FilterInput) -> SlamConfig {
    let mut c = committed_settings().slam;
    c.particles = u16::from(input.particles % 4) + 1;
    c.grid.width_m = 20.0;
    c.grid.height_m = 20.0;
    c.grid.max_usable_range_m = 6.0;
    c.matcher.max_range_m = 5.5;
    c.proposal.samples = c.proposal.samples.min(8);
    c.capacity.beams = FILTER_BEAMS as u16;
    c.capacity.landmarks_per_particle = 8;
    c.capacity.texts = 8;
    let n = u32::from(c.particles);
    c.capacity.trajectory_nodes = n * (FILTER_MAX_READINGS as u32 + 2) * 2 + 2;
    if let Ok(sizes) = c.buffer_sizes() {
        c.capacity.map_tiles = u32::try_from(sizes.tiles_per_map).unwrap_or(1) * n + 1;
    }
    if let Some(v) = input.resample_threshold {
        c.resample_threshold = v;
    }
    if let Some(v) = input.weight_temperature {
        c.weight_temperature = v;
    }
    if let Some(v) = input.linear_update {
        c.update.linear_m = v;
    }
    c
}

/// A few `ContextSlam` updates (`core_nostd/src/context_slam.rs`) with arbitrary scans, odometry
/// and text observations.
///
/// Invariants: an invalid configuration or initial pose is refused with the typed error; after
/// every call the filter is `is_valid()`, its weights finite, non-negative and summing to 1,
/// its poses valid, `N_eff` in [1, N]; every particle's trajectory holds one pose per update;
/// the counters never go backwards and account for every reading; the only errors are
/// `InvalidOdometry` for an invalid pose (nothing changes), the map's `OutOfBounds` (after
/// which the filter stops) and `Stopped` after a stop.
pub fn filter_update(data: &[u8]) {
    let Ok(input) = FilterInput::arbitrary_take_rest(Unstructured::new(data)) else {
        return;
    };
    let config = small_filter_config(&input);
    let initial = input.initial.pose();
    let Ok(mut memory) = FilterMemory::for_config(&config) else {
        // An invalid configuration: the filter must refuse it by name, whatever the buffers.
        assert!(!config.is_valid());
        let result = ContextSlam::new(config, empty_buffers(), initial, input.seed);
        assert!(
            matches!(result, Err(SlamError::Config(_))),
            "an invalid configuration was not refused as such"
        );
        return;
    };
    let filter = ContextSlam::new(config, memory.buffers(), initial, input.seed);
    let mut filter = match filter {
        Ok(f) => {
            assert!(initial.is_valid(), "an invalid initial pose was accepted");
            f
        }
        Err(e) => {
            assert_eq!(e, SlamError::InvalidOdometry, "ContextSlam::new");
            assert!(!initial.is_valid(), "a valid initial pose was refused");
            return;
        }
    };
    assert!(filter.is_valid());
    let n = filter.particle_count();
    assert_eq!(n, usize::from(config.particles));

    let mut odometry = initial;
    let mut history = vec![initial];
    let mut micros = 0i64;
    let mut previous_readings: Vec<BeamReading> = Vec::new();
    let mut prev = *filter.stats();
    let mut stopped = false;
    for (i, r) in input.readings.iter().take(FILTER_MAX_READINGS).enumerate() {
        micros = match r.stamp {
            StampInput::After(ms) => micros.saturating_add(i64::from(ms) * 1000),
            StampInput::Raw(t) => t,
        };
        let reported = match r.odometry {
            OdometryInput::Same => odometry,
            OdometryInput::Step { x, y, theta } => {
                odometry = odometry.compose(&Pose2::new(
                    f32::from(x) * 0.01,
                    f32::from(y) * 0.01,
                    f32::from(theta) * 0.01,
                ));
                odometry
            }
            OdometryInput::Raw { x, y, theta } => Pose2 { x, y, theta },
        };
        history.push(odometry);
        let readings = if r.repeat_previous && !previous_readings.is_empty() {
            previous_readings.clone()
        } else {
            let mut v = readings_of(&r.ranges);
            v.truncate(FILTER_BEAMS);
            v
        };
        let weights: Option<Vec<f32>> = match &r.weights {
            WeightsInput::None => None,
            WeightsInput::Each(w) => {
                let mut w = w.clone();
                w.resize(readings.len(), 1.0);
                Some(w)
            }
            WeightsInput::AsGiven(w) => Some(w.clone()),
        };
        let geometry = input.geometry.geometry(readings.len());
        let Some(scan) =
            build_scan::<FILTER_BEAMS>(Timestamp(micros), geometry, &readings, weights.as_deref())
        else {
            continue;
        };
        previous_readings.clone_from(&readings);
        let texts: Vec<(String, RangeBearing, Pose2)> = r
            .texts
            .iter()
            .take(FILTER_MAX_TEXTS)
            .map(|t| text_observation(t, &history))
            .collect();
        let observations: Vec<TextObservation<'_>> = texts
            .iter()
            .map(|(text, measurement, odometry)| TextObservation {
                text,
                measurement: *measurement,
                stamp: Timestamp(micros),
                odometry: *odometry,
            })
            .collect();

        let result = filter.process(&scan, reported, &observations);
        let now = *filter.stats();
        check_filter_step(&filter, &result, &prev, &now, reported, &mut stopped, i);
        prev = now;
    }
}

fn empty_buffers() -> FilterBuffers<'static> {
    FilterBuffers {
        tiles: &mut [],
        tile_refcounts: &mut [],
        tile_free_list: &mut [],
        tile_tables: &mut [],
        particles: &mut [],
        log_weights: &mut [],
        weights: &mut [],
        resample_indices: &mut [],
        landmarks: &mut [],
        texts: &mut [],
        trajectory_nodes: &mut [],
        trajectory_free_list: &mut [],
        match_points: &mut [],
    }
}

fn text_observation(t: &TextInput, history: &[Pose2]) -> (String, RangeBearing, Pose2) {
    let text = match &t.text {
        TextChoice::Pick(k) => TEXT_PICKS[usize::from(*k) % TEXT_PICKS.len()].to_owned(),
        TextChoice::Raw(s) => s.clone(),
    };
    let measurement = match t.measurement {
        MeasurementInput::Sane {
            range,
            bearing,
            sigma_range,
            sigma_bearing,
        } => RangeBearing {
            range: f32::from(range) * 0.01,
            bearing: f32::from(bearing) * 0.001,
            sigma_range: f32::from(sigma_range) * 0.001,
            sigma_bearing: f32::from(sigma_bearing) * 0.001,
        },
        MeasurementInput::Raw {
            range,
            bearing,
            sigma_range,
            sigma_bearing,
        } => RangeBearing {
            range,
            bearing,
            sigma_range,
            sigma_bearing,
        },
    };
    let last = history.len().saturating_sub(1);
    let odometry = match t.capture {
        CaptureInput::Now => history[last],
        CaptureInput::Back(k) => history[last.saturating_sub(usize::from(k))],
        CaptureInput::Raw { x, y, theta } => Pose2 { x, y, theta },
    };
    (text, measurement, odometry)
}

fn check_filter_step(
    filter: &ContextSlam<'_>,
    result: &Result<Outcome, SlamError>,
    prev: &FilterStats,
    now: &FilterStats,
    reported: Pose2,
    stopped: &mut bool,
    i: usize,
) {
    let n = filter.particle_count();
    match *result {
        Ok(outcome) => {
            assert!(!*stopped, "reading {i}: Ok after the filter stopped");
            assert!(filter.is_valid(), "reading {i}: invalid after {outcome:?}");
            assert!(filter.layout().is_some());
            let w: Vec<f32> = (0..n).map(|k| filter.weight(k).unwrap()).collect();
            assert!(
                w.iter().all(|v| v.is_finite() && *v >= 0.0),
                "reading {i}: {w:?}"
            );
            let sum: f32 = w.iter().sum();
            assert!((sum - 1.0).abs() <= 1e-4, "reading {i}: Σw = {sum}");
            assert!(filter.best_particle() < n);
            for k in 0..n {
                let p = filter.particle(k).expect("a live particle");
                assert!(
                    p.pose.is_valid(),
                    "reading {i}: particle {k} at {:?}",
                    p.pose
                );
                assert!(filter.landmarks(k).iter().all(|l| l.is_valid()));
                // One pose per update on every trajectory, newest first, all valid: resampling
                // keeps whole trajectories.
                let mut expected = now.updates;
                let len = filter.walk_trajectory(k, |update, pose| {
                    assert_eq!(update, expected, "reading {i}: particle {k}'s trajectory");
                    assert!(pose.is_valid());
                    expected = expected.saturating_sub(1);
                });
                assert_eq!(len, now.updates as usize + 1, "reading {i}: particle {k}");
            }
            match outcome {
                Outcome::Updated { n_eff, resampled } => {
                    assert!(
                        n_eff.is_finite() && n_eff >= 1.0 - 1e-3 && n_eff <= n as f32 + 1e-3,
                        "reading {i}: N_eff {n_eff}"
                    );
                    assert_eq!(now.updates, prev.updates + 1);
                    assert_eq!(now.resamples, prev.resamples + u32::from(resampled));
                }
                Outcome::Skipped => assert_eq!(now.skipped, prev.skipped + 1),
                Outcome::OdometryJump => assert_eq!(now.odometry_jumps, prev.odometry_jumps + 1),
                Outcome::Initialized => assert_eq!(now.updates, 0),
            }
        }
        Err(SlamError::InvalidOdometry) => {
            assert!(!*stopped);
            assert!(
                !reported.is_valid(),
                "reading {i}: valid odometry {reported:?} refused"
            );
            assert_eq!(now.invalid_odometry, prev.invalid_odometry + 1);
            assert!(filter.is_valid());
        }
        // A legal drive (a long gap between stamps allows any step) may leave the map: the
        // documented error, after which the filter stops.
        Err(SlamError::Map(GridError::OutOfBounds { .. })) => {
            assert!(!*stopped);
            *stopped = true;
        }
        Err(SlamError::Stopped) => {
            assert!(*stopped, "reading {i}: Stopped before any error");
            assert_eq!(now, prev, "a stopped filter changes nothing");
        }
        // The arena and the trajectory store are sized so they cannot run out; nothing else
        // is documented for these inputs.
        Err(e) => panic!("reading {i}: {e:?}"),
    }
    for (k, (a, b)) in crate::filter_counters(prev)
        .iter()
        .zip(crate::filter_counters(now))
        .enumerate()
    {
        assert!(
            b.is_finite() && b >= *a,
            "reading {i}: counter {k} went {a} → {b}"
        );
    }
    if !*stopped {
        let initialized = u64::from(filter.layout().is_some());
        assert_eq!(
            now.readings,
            u64::from(now.invalid_odometry)
                + initialized
                + u64::from(now.odometry_jumps)
                + now.skipped
                + u64::from(now.updates),
            "reading {i}: every reading is accounted for once"
        );
    }
    assert!(now.match_failures_overlap + now.match_failures_too_far <= now.match_failures);
}

// ---------------------------------------------------------------------------------------------
// leg_detector
// ---------------------------------------------------------------------------------------------

/// Beams of the leg detector target: the replay's largest scan.
const LEG_BEAMS: usize = MAX_BEAMS;

#[derive(Arbitrary, Debug)]
enum ParamsInput {
    Default,
    Raw {
        max_gap_m: f32,
        min_points: u16,
        max_points: u16,
        max_range_m: f32,
    },
}

#[derive(Arbitrary, Debug)]
enum ProbabilitiesInput {
    /// The committed forest's.
    Forest,
    /// Any values (NaN, negative, above 1), any count.
    Raw(Vec<f32>),
}

#[derive(Arbitrary, Debug)]
struct LegInput {
    geometry: GeometryInput,
    ranges: Vec<RangeInput>,
    weights: WeightsInput,
    params: ParamsInput,
    probabilities: ProbabilitiesInput,
    /// When set, the weight output is this much shorter than the scan.
    short_output: Option<u16>,
    min_probability: f32,
    max_leg_distance_m: f32,
}

/// One candidate cluster found by the reference walk below.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RefCluster {
    first: usize,
    len: usize,
    centroid: [f32; 2],
}

/// The candidate clusters as `cluster_scan`'s doc defines them: maximal runs of consecutive
/// hits whose consecutive endpoints are at most `max_gap_m` apart (joined through the seam of
/// a full-circle scan), with `min_points ..= max_points` (clamped) beams and the centroid within
/// `max_range_m`. In the documented order of `ClusterSet`: by lowest-numbered beam, so a run
/// through the seam (it holds beam 0) comes first. The order decides which candidates are
/// stored and which overflow. Distances and centroids with the core's `f32` operations, so
/// membership agrees bit for bit.
fn reference_clusters<const N: usize>(
    scan: &LaserScan<N>,
    params: &ClusterParams,
) -> Vec<RefCluster> {
    let n = scan.len();
    let inc = scan.geometry().angle_increment.abs();
    let wrap = n >= 2 && inc > 0.0 && n as f32 * inc >= std::f32::consts::TAU - 0.5 * inc;
    let linked = |i: usize, j: usize| match (scan.hit_point(i), scan.hit_point(j)) {
        (Some(a), Some(b)) => libm::hypotf(b[0] - a[0], b[1] - a[1]) <= params.max_gap_m,
        _ => false,
    };
    // Runs as (first, len), walking from a run boundary.
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let start = if wrap {
        match (0..n).find(|&r| !linked((r + n - 1) % n, r)) {
            Some(r) => r,
            // Every beam linked to the next: one run round the whole ring, from beam 0.
            None => {
                runs.push((0, n));
                n
            }
        }
    } else {
        0
    };
    if start < n || !wrap {
        let mut k = 0;
        while k < n {
            let i = (start + k) % n;
            if scan.hit_point(i).is_none() {
                k += 1;
                continue;
            }
            let mut len = 1;
            while k + len < n && linked((start + k + len - 1) % n, (start + k + len) % n) {
                len += 1;
            }
            runs.push((i, len));
            k += len;
        }
    }
    // The walk above yields runs by `first` from a run boundary; the documented order is by
    // lowest-numbered beam, which differs only for the run through the seam (lowest beam 0).
    runs.sort_by_key(|&(first, len)| if first + len > n { 0 } else { first });
    let max_points = usize::from(params.max_points).min(MAX_CLUSTER_POINTS);
    let origin = scan.origin();
    runs.into_iter()
        .filter(|&(_, len)| len >= usize::from(params.min_points) && len <= max_points)
        .filter_map(|(first, len)| {
            let (sx, sy) = (0..len)
                .map(|k| scan.hit_point((first + k) % n).expect("a run holds hits"))
                .fold((0.0f32, 0.0f32), |(sx, sy), p| (sx + p[0], sy + p[1]));
            let m = len as f32;
            let centroid = [sx / m, sy / m];
            let d = libm::hypotf(centroid[0] - origin[0], centroid[1] - origin[1]);
            (d <= params.max_range_m).then_some(RefCluster {
                first,
                len,
                centroid,
            })
        })
        .collect()
}

/// Obstacle Detection (`core_nostd/src/leg_detector.rs`) on arbitrary scans: clustering, the
/// committed forest (or arbitrary probabilities), beam weights and leg pairing.
///
/// Invariants: the set is `is_valid()`; its clusters are exactly the candidate clusters of the
/// doc (stored plus counted overflow), so they partition the clustered hit beams and touch no
/// other beam; probabilities are in [0, 1]; every weight is in [0, 1] and is the documented one
/// (1 outside clusters, `1 − p·profile(t)` inside, 0.5 unclassified); the weight statistics
/// count what was written; the scan takes the weights and stays valid; people are valid, use
/// each leg once, only legs at or above the threshold, pairs within reach.
pub fn leg_detector(data: &[u8]) {
    let Ok(input) = LegInput::arbitrary_take_rest(Unstructured::new(data)) else {
        return;
    };
    let mut readings = readings_of(&input.ranges);
    readings.truncate(LEG_BEAMS);
    let weights: Option<Vec<f32>> = match &input.weights {
        WeightsInput::None => None,
        WeightsInput::Each(w) | WeightsInput::AsGiven(w) => {
            let mut w = w.clone();
            w.resize(readings.len(), 1.0);
            Some(w)
        }
    };
    let geometry = input.geometry.geometry(readings.len());
    let Some(mut scan) =
        build_scan::<LEG_BEAMS>(Timestamp(1), geometry, &readings, weights.as_deref())
    else {
        return;
    };
    let params = match input.params {
        ParamsInput::Default => ClusterParams::default(),
        ParamsInput::Raw {
            max_gap_m,
            min_points,
            max_points,
            max_range_m,
        } => ClusterParams {
            max_gap_m,
            min_points,
            max_points,
            max_range_m,
        },
    };
    let mut set = ClusterSet::new();
    leg_detector::cluster_scan(&scan, &params, &mut set);
    assert!(set.is_valid(), "an invalid cluster set: {set:?}");
    let n = scan.len();

    // The clusters are the documented candidates, in the documented order: the first
    // MAX_CLUSTERS stored, the rest counted.
    let candidates = if params.is_valid() {
        reference_clusters(&scan, &params)
    } else {
        Vec::new()
    };
    let stored = set.as_slice();
    assert_eq!(
        stored.len() + set.overflow_clusters as usize,
        candidates.len(),
        "clusters stored + overflowed vs candidates of the doc"
    );
    assert!(stored.len() == candidates.len().min(MAX_CLUSTERS));
    let mut stored_beams = 0usize;
    for (ci, (c, r)) in stored.iter().zip(&candidates).enumerate() {
        assert!(
            r.first == usize::from(c.first) && r.len == usize::from(c.len),
            "cluster {ci} {c:?} is not candidate {ci} {r:?} of the doc"
        );
        let finite = |v: f32| if v.is_finite() { v } else { 0.0 };
        assert_eq!(c.centroid, r.centroid.map(finite), "centroid of {c:?}");
        assert!(c.features.iter().all(|f| f.is_finite()));
        stored_beams += r.len;
    }
    let candidate_beams: usize = candidates.iter().map(|r| r.len).sum();
    assert_eq!(
        set.overflow_beams as usize,
        candidate_beams - stored_beams,
        "overflowed beams"
    );

    // Probabilities: the forest's, or arbitrary ones.
    let mut forest_out = [0.0f32; MAX_CLUSTERS];
    let probabilities: Vec<f32> = match &input.probabilities {
        ProbabilitiesInput::Forest => {
            let forest = contextslam_core::leg_model::forest().expect("the committed forest");
            let count = leg_detector::classify(&forest, &set, &mut forest_out);
            assert_eq!(count, stored.len());
            let p = forest_out[..count].to_vec();
            assert!(p.iter().all(|v| (0.0..=1.0).contains(v)), "P(leg) {p:?}");
            assert!(forest_out[count..].iter().all(|&v| v == 0.0));
            p
        }
        ProbabilitiesInput::Raw(p) => p.iter().copied().take(2 * MAX_CLUSTERS).collect(),
    };

    // Weights.
    let out_len = input
        .short_output
        .map_or(n, |s| n.saturating_sub(usize::from(s)));
    let mut out = vec![f32::NAN; out_len];
    let stats = leg_detector::beam_weights(&scan, &set, &probabilities, &mut out);
    let mut expected = vec![1.0f32; n];
    let mut unclassified = 0usize;
    let mut legs = 0u32;
    for (ci, c) in stored.iter().enumerate() {
        let p = probabilities
            .get(ci)
            .copied()
            .filter(|p| p.is_finite())
            .map(|p| p.clamp(0.0, 1.0));
        legs += u32::from(p.is_some_and(|p| p >= 0.5));
        let len = usize::from(c.len);
        for k in 0..len {
            let i = (usize::from(c.first) + k) % n;
            expected[i] = match p {
                Some(p) => {
                    let t = if len > 1 {
                        k as f32 / (len - 1) as f32
                    } else {
                        0.5
                    };
                    let s = 2.0 * t - 1.0;
                    (1.0 - p * (1.0 - EDGE_DROP * s * s)).clamp(0.0, 1.0)
                }
                None => {
                    unclassified += usize::from(i < out_len);
                    UNCLASSIFIED_WEIGHT
                }
            };
        }
    }
    for r in candidates.iter().skip(stored.len()) {
        for k in 0..r.len {
            let i = (r.first + k) % n;
            expected[i] = UNCLASSIFIED_WEIGHT;
            unclassified += usize::from(i < out_len);
        }
    }
    for (i, (&w, &e)) in out.iter().zip(&expected).enumerate() {
        assert!((0.0..=1.0).contains(&w), "beam {i}: weight {w}");
        assert!(
            (w - e).abs() <= 1e-6,
            "beam {i}: weight {w}, documented {e}"
        );
    }
    let clustered = candidates
        .iter()
        .flat_map(|r| (0..r.len).map(move |k| (r.first + k) % n))
        .filter(|&i| i < out_len)
        .count();
    assert_eq!(stats.clustered_beams as usize, clustered, "{stats:?}");
    assert_eq!(stats.unclassified_beams as usize, unclassified, "{stats:?}");
    assert_eq!(stats.leg_clusters, legs, "{stats:?}");
    assert_eq!(stats.unwritten_beams as usize, n - out_len, "{stats:?}");
    if out_len == n {
        scan.set_weights(&out).expect("one weight per beam");
        assert_scan_valid(&scan);
        assert_eq!(scan.counts().weights_clamped, {
            // Only the input weights may have been clamped; the detector's are in [0, 1].
            let given = weights.as_deref().unwrap_or(&[]);
            given
                .iter()
                .filter(|w| w.is_nan() || **w < 0.0 || **w > 1.0)
                .count() as u32
        });
    }

    // People.
    let mut people = [Person::default(); MAX_PEOPLE];
    let count = leg_detector::pair_legs(
        &set,
        &probabilities,
        input.min_probability,
        input.max_leg_distance_m,
        &mut people,
    );
    assert!(count <= MAX_PEOPLE);
    let is_leg = |c: usize| {
        probabilities
            .get(c)
            .is_some_and(|&q| q >= input.min_probability)
    };
    let mut used = [false; MAX_CLUSTERS];
    for p in &people[..count] {
        assert!(p.is_valid(), "{p:?}");
        let legs: &[u8] = if p.single_leg { &p.legs[..1] } else { &p.legs };
        for &l in legs {
            let l = usize::from(l);
            assert!(l < stored.len(), "{p:?}");
            assert!(
                is_leg(l),
                "{p:?} uses cluster {l}, p = {:?}",
                probabilities.get(l)
            );
            assert!(!used[l], "cluster {l} in two people");
            used[l] = true;
        }
        if !p.single_leg {
            let (a, b) = (
                stored[usize::from(p.legs[0])],
                stored[usize::from(p.legs[1])],
            );
            let d = libm::hypotf(b.centroid[0] - a.centroid[0], b.centroid[1] - a.centroid[1]);
            assert!(d <= input.max_leg_distance_m, "{p:?}: legs {d} m apart");
        }
    }
    // Every leg is in some person unless the output is full.
    if count < MAX_PEOPLE {
        for (c, &u) in used.iter().enumerate().take(stored.len()) {
            assert!(u || !is_leg(c), "leg cluster {c} in no person");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// deliberation
// ---------------------------------------------------------------------------------------------

/// Events per execution (the brief's bound).
const DELIBERATION_MAX_EVENTS: usize = 4096;

#[derive(Arbitrary, Debug)]
enum LimitsInput {
    Default,
    /// Small budgets (durations in milliseconds), so deadlines and budgets are reached.
    Small {
        attempts_per_aisle: u8,
        goal_timeout_ms: u16,
        mission_budget_ms: u16,
        max_goals: u8,
        home_goals: u8,
        home_timeout_ms: u16,
        safe_stop_timeout_ms: u16,
        localization_timeout_ms: u16,
        retry_later_ms: u16,
        max_resumes: u8,
    },
    Raw {
        attempts_per_aisle: u8,
        goal_timeout_us: i64,
        mission_budget_us: i64,
        max_goals: u32,
        home_goals: u8,
        home_timeout_us: i64,
        safe_stop_timeout_us: i64,
        localization_timeout_us: i64,
        retry_later_us: i64,
        max_resumes: u16,
    },
}

impl LimitsInput {
    fn limits(&self) -> DeliberationLimits {
        let ms = |v: u16| i64::from(v) * 1000;
        match *self {
            LimitsInput::Default => DeliberationLimits::default(),
            LimitsInput::Small {
                attempts_per_aisle,
                goal_timeout_ms,
                mission_budget_ms,
                max_goals,
                home_goals,
                home_timeout_ms,
                safe_stop_timeout_ms,
                localization_timeout_ms,
                retry_later_ms,
                max_resumes,
            } => DeliberationLimits {
                attempts_per_aisle,
                goal_timeout_us: ms(goal_timeout_ms),
                mission_budget_us: ms(mission_budget_ms),
                max_goals: u32::from(max_goals),
                home_goals,
                home_timeout_us: ms(home_timeout_ms),
                safe_stop_timeout_us: ms(safe_stop_timeout_ms),
                localization_timeout_us: ms(localization_timeout_ms),
                retry_later_us: ms(retry_later_ms),
                max_resumes: u16::from(max_resumes),
            },
            LimitsInput::Raw {
                attempts_per_aisle,
                goal_timeout_us,
                mission_budget_us,
                max_goals,
                home_goals,
                home_timeout_us,
                safe_stop_timeout_us,
                localization_timeout_us,
                retry_later_us,
                max_resumes,
            } => DeliberationLimits {
                attempts_per_aisle,
                goal_timeout_us,
                mission_budget_us,
                max_goals,
                home_goals,
                home_timeout_us,
                safe_stop_timeout_us,
                localization_timeout_us,
                retry_later_us,
                max_resumes,
            },
        }
    }
}

#[derive(Arbitrary, Debug)]
struct CandidateInput {
    /// Aisle identifier (values ≥ 32 must be ignored).
    aisle: u8,
    interest: u32,
    travel_time_s: f32,
}

#[derive(Arbitrary, Debug)]
enum EventKind {
    Tick,
    Aisles(Vec<CandidateInput>),
    GoalReached,
    GoalFailed(u8),
    ProductFound(u8),
    NoFrontiers,
    SensorsStale,
    SensorsFresh,
    Localization(bool),
    Fault,
}

#[derive(Arbitrary, Debug)]
enum TimeInput {
    /// Milliseconds later (0 to 65 s).
    Later(u16),
    /// Milliseconds earlier: time must never run backwards inside the machine.
    Earlier(u16),
    /// Any time at all.
    Raw(i64),
}

#[derive(Arbitrary, Debug)]
struct EventInput {
    time: TimeInput,
    kind: EventKind,
}

#[derive(Arbitrary, Debug)]
struct DeliberationInput {
    limits: LimitsInput,
    query_len: u8,
    start: i64,
    events: Vec<EventInput>,
}

/// Action Deliberation (`core_nostd/src/action_deliberation.rs`) under arbitrary limits and
/// event streams.
///
/// Invariants: `new` refuses exactly the invalid limits and query lengths, with the typed
/// error, and starts valid in Explore with `ExploreFrontier`; after every step the machine is
/// `is_valid()`; `changed` holds exactly when a command is issued, and the command issued is
/// the one in force; every change strictly decreases the variant (lexicographically) and the
/// bound `max_transitions()`, every other step leaves the variant alone; the number of changes
/// never exceeds the bound at the start; time never runs backwards; `Q_cp` only shrinks; a
/// terminal machine stays terminal, stopped and unchanged; a `Tick` at or after
/// `final_deadline()` leaves it terminal.
pub fn deliberation(data: &[u8]) {
    let Ok(input) = DeliberationInput::arbitrary_take_rest(Unstructured::new(data)) else {
        return;
    };
    let limits = input.limits.limits();
    let start = Timestamp(input.start);
    let machine = Deliberation::new(limits, input.query_len, start);
    let query_ok = (1..=MAX_QUERY_ITEMS).contains(&usize::from(input.query_len));
    let mut d = match machine {
        Ok(d) => {
            assert!(limits.is_valid() && query_ok, "accepted {limits:?}");
            d
        }
        Err(e) => {
            let expected = if limits.is_valid() {
                DeliberationError::BadQueryLen
            } else {
                DeliberationError::BadLimits
            };
            assert!(
                !(limits.is_valid() && query_ok),
                "refused valid input: {e:?}"
            );
            assert_eq!(e, expected);
            return;
        }
    };
    assert!(d.is_valid());
    assert_eq!(d.state(), State::Explore);
    assert_eq!(d.command(), Command::ExploreFrontier);
    assert_eq!(d.remaining(), d.query_mask());
    let bound = d.max_transitions();
    let final_deadline = d.final_deadline();
    let mut changes = 0u32;
    let mut t = input.start;
    for (i, e) in input
        .events
        .iter()
        .take(DELIBERATION_MAX_EVENTS)
        .enumerate()
    {
        t = match e.time {
            TimeInput::Later(ms) => t.saturating_add(i64::from(ms) * 1000),
            TimeInput::Earlier(ms) => t.saturating_sub(i64::from(ms) * 1000),
            TimeInput::Raw(v) => v,
        };
        let now = Timestamp(t);
        let candidates: Vec<AisleCandidate> = match &e.kind {
            EventKind::Aisles(c) => c
                .iter()
                .take(64)
                .map(|c| AisleCandidate {
                    aisle: c.aisle,
                    interest: c.interest,
                    travel_time_s: c.travel_time_s,
                })
                .collect(),
            _ => Vec::new(),
        };
        let event = match &e.kind {
            EventKind::Tick => Event::Tick { now },
            EventKind::Aisles(_) => Event::Aisles {
                now,
                candidates: &candidates,
            },
            EventKind::GoalReached => Event::GoalReached { now },
            EventKind::GoalFailed(r) => Event::GoalFailed {
                now,
                reason: [FailReason::Blocked, FailReason::NoPath, FailReason::Timeout]
                    [usize::from(*r) % 3],
            },
            EventKind::ProductFound(item) => Event::ProductFound { now, item: *item },
            EventKind::NoFrontiers => Event::NoFrontiers { now },
            EventKind::SensorsStale => Event::SensorsStale { now },
            EventKind::SensorsFresh => Event::SensorsFresh { now },
            EventKind::Localization(healthy) => Event::Localization {
                now,
                healthy: *healthy,
            },
            EventKind::Fault => Event::Fault { now },
        };
        let (v0, m0, now0, rem0, cmd0) = (
            d.variant(),
            d.max_transitions(),
            d.now(),
            d.remaining(),
            d.command(),
        );
        let terminal0 = d.is_terminal();
        let step = d.step(event);
        assert!(
            d.is_valid(),
            "event {i} ({event:?}): invalid in {:?}",
            d.state()
        );
        assert_eq!(
            step.changed,
            step.command.is_some(),
            "event {i}: `changed` holds exactly when a command is issued"
        );
        if let Some(c) = step.command {
            assert_eq!(d.command(), c, "event {i}: the issued command is in force");
        } else {
            assert_eq!(d.command(), cmd0, "event {i}: the command changed silently");
        }
        let (v1, m1) = (d.variant(), d.max_transitions());
        if step.changed {
            changes += 1;
            assert!(v1 < v0, "event {i} ({event:?}): variant {v0:?} → {v1:?}");
            assert!(m1 < m0, "event {i}: bound {m0} → {m1}");
            assert!(changes <= bound, "{changes} changes, bound {bound}");
        } else {
            assert_eq!(v1, v0, "event {i}: the variant moved without a change");
        }
        if terminal0 {
            assert!(d.is_terminal() && !step.changed && d.now() == now0);
        } else {
            assert_eq!(d.now(), now0.max(now), "event {i}: the machine's clock");
        }
        assert_eq!(d.remaining() & !rem0, 0, "event {i}: Q_cp grew");
        if d.is_terminal() {
            assert_eq!(d.command(), Command::Stop);
        }
        if matches!(event, Event::Tick { .. }) && now >= final_deadline {
            assert!(
                d.is_terminal(),
                "a Tick at or after the final deadline: {:?}",
                d.state()
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// command_gate
// ---------------------------------------------------------------------------------------------

const GATE_BEAMS: usize = 32;
const GATE_MAX_STEPS: usize = 512;

#[derive(Arbitrary, Debug)]
enum GateLimitsInput {
    Default,
    Raw {
        max_linear_mps: f32,
        max_reverse_mps: f32,
        max_angular_rps: f32,
        max_linear_accel_mps2: f32,
        max_angular_accel_rps2: f32,
        lidar_timeout_us: u64,
        odometry_timeout_us: u64,
        stop_distance_m: f32,
        robot_radius_m: f32,
        side_margin_m: f32,
    },
}

#[derive(Arbitrary, Debug)]
enum TwistInput {
    /// Hundredths of the limits, up to ±1.27 times them.
    Scaled(i8, i8),
    Raw(f32, f32),
}

#[derive(Arbitrary, Debug)]
enum SensorStampInput {
    Missing,
    /// This many µs before `now` (negative: after it).
    Age(i32),
    Raw(i64),
}

#[derive(Arbitrary, Debug)]
struct GateScanInput {
    geometry: GeometryInput,
    ranges: Vec<RangeInput>,
    age_us: i32,
}

#[derive(Arbitrary, Debug)]
struct GateStep {
    /// µs since the previous call (negative: the clock went back).
    dt_us: i32,
    request: TwistInput,
    lidar: SensorStampInput,
    odometry: SensorStampInput,
    scan: Option<GateScanInput>,
}

#[derive(Arbitrary, Debug)]
struct GateInput {
    limits: GateLimitsInput,
    start: i64,
    steps: Vec<GateStep>,
}

/// The stop zone as `blocked`'s doc defines it: a hit inside the footprint (`|p| < radius`)
/// forbids any motion; a hit touching it (`|p| ≤ radius + side_margin`) forbids linear motion
/// towards it (forward when `x ≥ 0`, reverse when `x ≤ 0`); moving forward (reverse), a hit
/// with `x` in `[0, radius + stop_distance]` (mirrored behind) and `|y| ≤ radius +
/// side_margin`.
fn in_stop_zone<const N: usize>(scan: &LaserScan<N>, l: &GateLimits, linear: f32) -> bool {
    let radius = l.robot_radius_m;
    let half_width = radius + l.side_margin_m;
    let length = radius + l.stop_distance_m;
    (0..scan.len()).filter_map(|i| scan.hit_point(i)).any(|p| {
        let r2 = p[0] * p[0] + p[1] * p[1];
        let inside = r2 < radius * radius;
        let touching = r2 <= half_width * half_width;
        // Signed distance along the motion: forward x, reverse −x; no motion, none.
        let along = if linear > 0.0 {
            Some(p[0])
        } else if linear < 0.0 {
            Some(-p[0])
        } else {
            None
        };
        let towards = along.is_some_and(|a| a >= 0.0);
        let in_rectangle =
            along.is_some_and(|a| a >= 0.0 && a <= length) && p[1].abs() <= half_width;
        inside || (towards && touching) || in_rectangle
    })
}

/// The command gate (`core_nostd/src/command_gate.rs`) under arbitrary limits and a stream of
/// requests, sensor stamps, scans and clock steps.
///
/// Invariants: `new` refuses exactly the invalid limits; every output is finite, within the
/// speed limits, and either zero or within `accel · dt` of the previous output; it is zero —
/// with the reason set — exactly when the request is not finite, the lidar, the scan or the
/// odometry is missing or stale, the clock went back, or a hit lies in the stop zone of the
/// motion; otherwise the reasons say whether it was clamped or ramped, and an output that
/// needs neither is the request itself; `blocked` agrees with the documented zone; the gate
/// stays `is_valid()`.
pub fn command_gate(data: &[u8]) {
    let Ok(input) = GateInput::arbitrary_take_rest(Unstructured::new(data)) else {
        return;
    };
    let limits = match input.limits {
        GateLimitsInput::Default => GateLimits::default(),
        GateLimitsInput::Raw {
            max_linear_mps,
            max_reverse_mps,
            max_angular_rps,
            max_linear_accel_mps2,
            max_angular_accel_rps2,
            lidar_timeout_us,
            odometry_timeout_us,
            stop_distance_m,
            robot_radius_m,
            side_margin_m,
        } => GateLimits {
            max_linear_mps,
            max_reverse_mps,
            max_angular_rps,
            max_linear_accel_mps2,
            max_angular_accel_rps2,
            lidar_timeout_us,
            odometry_timeout_us,
            stop_distance_m,
            robot_radius_m,
            side_margin_m,
        },
    };
    let mut gate = match CommandGate::new(limits) {
        Ok(g) => {
            assert!(limits.is_valid());
            g
        }
        Err(e) => {
            assert_eq!(limits.validate(), Err(e), "CommandGate::new");
            return;
        }
    };
    let l = limits;
    let mut now = input.start;
    let mut previous_now: Option<i64> = None;
    let mut previous = Twist::ZERO;
    for (i, s) in input.steps.iter().take(GATE_MAX_STEPS).enumerate() {
        now = now.saturating_add(i64::from(s.dt_us));
        let request = match s.request {
            TwistInput::Scaled(v, w) => Twist {
                linear_mps: f32::from(v) * 0.01 * l.max_linear_mps,
                angular_rps: f32::from(w) * 0.01 * l.max_angular_rps,
            },
            TwistInput::Raw(v, w) => Twist {
                linear_mps: v,
                angular_rps: w,
            },
        };
        let stamp = |s: &SensorStampInput| match *s {
            SensorStampInput::Missing => None,
            SensorStampInput::Age(a) => Some(Timestamp(now.saturating_sub(i64::from(a)))),
            SensorStampInput::Raw(t) => Some(Timestamp(t)),
        };
        let (lidar, odometry) = (stamp(&s.lidar), stamp(&s.odometry));
        let scan = s.scan.as_ref().and_then(|g| {
            let mut r = readings_of(&g.ranges);
            r.truncate(GATE_BEAMS);
            let stamp = Timestamp(now.saturating_sub(i64::from(g.age_us)));
            build_scan::<GATE_BEAMS>(stamp, g.geometry.geometry(r.len()), &r, None)
        });

        let out = gate.apply(Timestamp(now), request, lidar, odometry, scan.as_ref());
        let twist = out.twist;
        let reasons = out.reasons;
        assert!(gate.is_valid(), "step {i}");
        assert_eq!(gate.previous_output(), twist, "step {i}: the stored output");
        assert!(twist.is_finite(), "step {i}: {twist:?}");
        assert!(
            twist.linear_mps <= l.max_linear_mps
                && twist.linear_mps >= -l.max_reverse_mps
                && twist.angular_rps.abs() <= l.max_angular_rps,
            "step {i}: {twist:?} outside the limits {l:?}"
        );

        let clock_back = previous_now.is_some_and(|p| now < p);
        let dt_us = match previous_now {
            Some(p) if !clock_back => now.abs_diff(p).min(l.odometry_timeout_us),
            _ => 0,
        };
        previous_now = Some(now);
        if clock_back {
            assert_eq!(reasons, GateReasons::CLOCK_BACKWARDS, "step {i}");
            assert_eq!(twist, Twist::ZERO, "step {i}");
            previous = Twist::ZERO;
            continue;
        }
        let stale =
            |s: Option<Timestamp>, timeout: u64| s.is_none_or(|s| s.0.abs_diff(now) > timeout);
        let finite_or_zero = |v: f32| if v.is_finite() { v } else { 0.0 };
        let expected = [
            (!request.is_finite(), GateReasons::NON_FINITE),
            (
                stale(lidar, l.lidar_timeout_us)
                    || stale(scan.as_ref().map(LaserScan::stamp), l.lidar_timeout_us),
                GateReasons::STALE_LIDAR,
            ),
            (
                stale(odometry, l.odometry_timeout_us),
                GateReasons::STALE_ODOMETRY,
            ),
            (
                scan.as_ref().is_some_and(|sc| {
                    in_stop_zone(sc, &l, finite_or_zero(request.linear_mps))
                        || in_stop_zone(sc, &l, previous.linear_mps)
                }),
                GateReasons::OBSTACLE,
            ),
        ];
        if let Some(sc) = &scan {
            for v in [request.linear_mps, previous.linear_mps, 0.0, 1.0, -1.0] {
                let v = finite_or_zero(v);
                assert_eq!(
                    blocked(sc, &l, v),
                    in_stop_zone(sc, &l, v),
                    "blocked at {v}"
                );
            }
            for forward in [true, false] {
                let d = nearest_in_path(sc, &l, forward);
                assert!(d >= 0.0, "nearest_in_path {d}");
            }
        }
        for (holds, reason) in expected {
            assert_eq!(
                reasons.contains(reason),
                holds,
                "step {i}: reason {reason:?} in {reasons:?}"
            );
        }
        let stop = expected.iter().any(|(h, _)| *h);
        assert_eq!(reasons.is_stop(), stop, "step {i}: {reasons:?}");
        if stop {
            assert_eq!(twist, Twist::ZERO, "step {i}: a stop must be zero");
        } else {
            let clamped = Twist {
                linear_mps: request
                    .linear_mps
                    .clamp(-l.max_reverse_mps, l.max_linear_mps),
                angular_rps: request
                    .angular_rps
                    .clamp(-l.max_angular_rps, l.max_angular_rps),
            };
            assert_eq!(
                reasons.contains(GateReasons::CLAMPED_SPEED),
                clamped != request,
                "step {i}"
            );
            assert_eq!(
                reasons.contains(GateReasons::ACCEL_LIMITED),
                twist != clamped,
                "step {i}"
            );
            let dt = (dt_us as f64 * 1e-6) as f32;
            let ramp = |from: f32, to: f32, out: f32, accel: f32| {
                let step = accel * dt;
                let slack = 1e-6 * (1.0 + from.abs() + step);
                // Between the previous output and the clamped request, at most accel·dt away.
                out >= from.min(to) - slack
                    && out <= from.max(to) + slack
                    && (out - from).abs() <= step + slack
            };
            assert!(
                ramp(
                    previous.linear_mps,
                    clamped.linear_mps,
                    twist.linear_mps,
                    l.max_linear_accel_mps2
                ),
                "step {i}: linear {} → {} (asked {}), dt {dt}",
                previous.linear_mps,
                twist.linear_mps,
                clamped.linear_mps
            );
            assert!(
                ramp(
                    previous.angular_rps,
                    clamped.angular_rps,
                    twist.angular_rps,
                    l.max_angular_accel_rps2
                ),
                "step {i}: angular {} → {} (asked {}), dt {dt}",
                previous.angular_rps,
                twist.angular_rps,
                clamped.angular_rps
            );
        }
        previous = twist;
    }
}
