//! The CARMEN reader on the real benchmark logs and on malformed input.

use std::f32::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};

use contextslam_mission::carmen::{CarmenError, CarmenReader, LaserRecord, Record};
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::timestamp::Timestamp;
use proptest::prelude::*;

/// A data file of `shared/data/slam`; fails (never skips) when it is missing.
fn data(relative: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/slam")
        .join(relative);
    assert!(
        path.is_file(),
        "test data `{}` is missing: the real logs must be in shared/data/slam beside the workspace",
        path.display()
    );
    path
}

#[derive(Default, Debug)]
struct Summary {
    lasers: Vec<LaserRecord>,
    odometry: usize,
    params: Vec<(String, String)>,
}

fn read_all(path: &Path) -> (Summary, CarmenReader<std::io::BufReader<std::fs::File>>) {
    let mut reader = CarmenReader::open(path).unwrap();
    let mut summary = Summary::default();
    for record in reader.by_ref() {
        match record.unwrap_or_else(|e| panic!("{e}")) {
            Record::Laser(laser) => summary.lasers.push(laser),
            Record::Odometry(_) => summary.odometry += 1,
            Record::Param { name, value, .. } => summary.params.push((name, value)),
        }
    }
    (summary, reader)
}

fn read_text(text: &str) -> Vec<Result<Record, CarmenError>> {
    CarmenReader::new(text.as_bytes(), "test.clf").collect()
}

fn only_error(text: &str) -> CarmenError {
    let results = read_text(text);
    let errors: Vec<&CarmenError> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert_eq!(errors.len(), 1, "{results:?}");
    errors[0].clone()
}

fn backwards_steps(lasers: &[LaserRecord]) -> usize {
    lasers
        .windows(2)
        .filter(|w| w[1].ipc_timestamp < w[0].ipc_timestamp)
        .count()
}

#[test]
fn intel_log() {
    let path = data("intel/intel.clf");
    let (s, reader) = read_all(&path);
    assert_eq!(s.lasers.len(), 13631);
    assert_eq!(s.odometry, 26915);
    assert_eq!(
        s.params,
        [
            ("robot_frontlaser_offset".to_owned(), "0.0".to_owned()),
            ("robot_rearlaser_offset".to_owned(), "0.0".to_owned()),
        ]
    );
    assert!(
        reader.skipped_counts().is_empty(),
        "{:?}",
        reader.skipped_counts()
    );
    assert_eq!(reader.bytes_read(), std::fs::metadata(&path).unwrap().len());
    // File order is kept, timestamps going backwards included.
    assert_eq!(backwards_steps(&s.lasers), 631);
    assert!(s.lasers.windows(2).all(|w| w[0].line < w[1].line));

    for laser in &s.lasers {
        assert_eq!(laser.ranges.len(), 180, "line {}", laser.line);
        assert_eq!(laser.angle_min, -FRAC_PI_2);
        assert_eq!(laser.angle_increment, PI / 180.0);
        assert_eq!(laser.max_range, None);
        assert_eq!(laser.laser_offset, Pose2d::IDENTITY);
    }
    let first = &s.lasers[0];
    assert_eq!(first.line, 13);
    assert_eq!(&first.ranges[..3], &[1.07, 1.07, 1.08]);
    assert_eq!(first.ipc_timestamp, Timestamp(976_052_857_337_530));
    assert_eq!(first.ipc_timestamp.to_string(), "976052857.337530");
    // README: readings of 81.83 m mean "no return", the largest real one is 26.37 m.
    let max = s
        .lasers
        .iter()
        .flat_map(|l| l.ranges.iter().copied())
        .filter(|&r| r < 81.0)
        .fold(0.0f32, f32::max);
    assert_eq!(max, 26.37);
}

#[test]
fn aces_log() {
    let path = data("aces/aces.clf");
    let (s, reader) = read_all(&path);
    assert_eq!(s.lasers.len(), 7374);
    assert_eq!(s.odometry, 7375);
    assert_eq!(s.params.len(), 4);
    assert!(
        s.params
            .contains(&("robot_use_laser".to_owned(), "on".to_owned()))
    );
    assert!(reader.skipped_counts().is_empty());
    assert!(s.lasers.iter().all(|l| l.ranges.len() == 180));
    assert_eq!(s.lasers[0].ipc_timestamp, Timestamp(70_289_900));
    assert_eq!(s.lasers[0].logger_timestamp, 0.110201);
    // The first scan's odometry as written in the file: `-0.000602 0.012727 -1.570796`.
    let theta: f64 = "-1.570796".parse().unwrap();
    assert_eq!(
        s.lasers[0].odometry,
        Pose2d::new(-0.000602, 0.012727, theta)
    );
    assert_eq!(backwards_steps(&s.lasers), 0);
}

#[test]
fn reads_incrementally() {
    let path = data("intel/intel.clf");
    let size = std::fs::metadata(&path).unwrap().len();
    let mut reader = CarmenReader::open(&path).unwrap();
    let first = reader.next().unwrap().unwrap();
    assert!(matches!(first, Record::Param { line: 10, .. }));
    assert!(reader.bytes_read() > 0 && reader.bytes_read() < size / 100);
}

#[test]
fn missing_file_is_an_error_naming_it() {
    let err = CarmenReader::open(Path::new("/nonexistent/intel.clf")).unwrap_err();
    assert_eq!(err.line, 0);
    assert!(
        err.to_string()
            .starts_with("/nonexistent/intel.clf: cannot open"),
        "{err}"
    );
}

fn flaser(ranges: &str, n: usize, tail: &str) -> String {
    format!("FLASER {n} {ranges} {tail}\n")
}

// The corrected pose (9, 9, 0.1) differs from the odometry (1, 2, 0.5): the reader must use the odometry.
const TAIL: &str = "9.0 9.0 0.1 1.0 2.0 0.5 976052857.337916 nohost 0.000632";

#[test]
fn message_example_from_the_spec() {
    let text = format!(
        "# comment\nPARAM a b nohost 0\n{}",
        flaser("1 2 3 4 abc 6", 6, TAIL)
    );
    let err = only_error(&text);
    assert_eq!(
        err.to_string(),
        "test.clf:3: FLASER field 7 (range reading 5): expected a number, found `abc`"
    );
    assert_eq!((err.line, err.file.as_str()), (3, "test.clf"));
}

#[test]
fn truncated_flaser_names_the_first_missing_field() {
    let full = flaser("1 2 3", 3, TAIL);
    let tokens: Vec<&str> = full.split_whitespace().collect();
    // Cut after the odom_x field (field 9 of 14): odom_y, field 10, is the first missing.
    let cut = tokens[..9].join(" ");
    let err = only_error(&format!("ODOM 0 0 0 0 0 0 1.0 h 0\n{cut}\n"));
    assert_eq!(err.line, 2);
    assert_eq!(err.field, "FLASER field 10 (odom_y)");
    assert_eq!(err.message, "expected 14 fields for 3 readings, found 9");

    // Cut inside the readings.
    let err = only_error("FLASER 180 1.0 2.0\n");
    assert_eq!(err.field, "FLASER field 5 (range reading 3)");
    // A line ending after the message name.
    let err = only_error("FLASER\n");
    assert_eq!(err.field, "FLASER field 2 (num_readings)");
    assert!(err.message.contains("ends early"), "{err}");
    // Extra fields.
    let err = only_error(&flaser("1 2 3", 3, &format!("{TAIL} extra")));
    assert_eq!(err.field, "FLASER field 15 (extra field)");
}

#[test]
fn letter_in_a_pose_field() {
    let err = only_error(&flaser(
        "1 2 3",
        3,
        "1.0 2.0 0.5 1.0 2.O 0.5 976052857.337916 nohost 0.000632",
    ));
    assert_eq!(
        err.to_string(),
        "test.clf:1: FLASER field 10 (odom_y): expected a number, found `2.O`"
    );
    let err = only_error("ODOM 0 0 x 0 0 0 1.0 h 0\n");
    assert_eq!(
        err.to_string(),
        "test.clf:1: ODOM field 4 (theta): expected a number, found `x`"
    );
}

#[test]
fn non_finite_pose_fields_are_rejected() {
    for bad in ["nan", "inf", "-inf", "NaN", "1e999"] {
        let tail = format!("1.0 2.0 0.5 {bad} 2.0 0.5 976052857.337916 nohost 0.000632");
        let err = only_error(&flaser("1 2 3", 3, &tail));
        assert_eq!(err.field, "FLASER field 9 (odom_x)");
        assert!(err.message.contains("finite"), "{err}");
    }
}

#[test]
fn absurd_reading_counts() {
    let err = only_error("FLASER 99999999 1 2 3\n");
    assert_eq!(err.line, 1);
    assert_eq!(err.field, "FLASER field 2 (num_readings)");
    assert!(err.message.contains("99999999"), "{err}");
    for bad in ["-3", "3.0", "x", "18446744073709551616"] {
        let err = only_error(&format!("FLASER {bad} 1 2 3\n"));
        assert_eq!(err.field, "FLASER field 2 (num_readings)", "{bad}: {err}");
    }
}

#[test]
fn bad_timestamp_is_an_error() {
    let err = only_error(&flaser(
        "1 2 3",
        3,
        "1.0 2.0 0.5 1.0 2.0 0.5 9760528x7.3 nohost 0.000632",
    ));
    assert_eq!(err.field, "FLASER field 12 (ipc_timestamp)");
}

#[test]
fn nan_and_inf_ranges_are_kept() {
    let results = read_text(&flaser("nan inf -1 0.5", 4, TAIL));
    let Ok(Record::Laser(laser)) = &results[0] else {
        panic!("{results:?}");
    };
    assert!(laser.ranges[0].is_nan());
    assert_eq!(laser.ranges[1], f32::INFINITY);
    assert_eq!(laser.ranges[2..], [-1.0, 0.5]);
    // Four beams: 180° in three steps.
    assert_eq!(laser.angle_increment, PI / 3.0);
    assert_eq!(laser.odometry, Pose2d::new(1.0, 2.0, 0.5));
    assert_eq!(laser.ipc_timestamp, Timestamp(976_052_857_337_916));
}

#[test]
fn beam_geometry_conventions() {
    let geometry = |n: usize| {
        let ranges = vec!["1"; n].join(" ");
        match &read_text(&flaser(&ranges, n, TAIL))[0] {
            Ok(Record::Laser(l)) => (l.angle_min, l.angle_increment),
            other => panic!("{other:?}"),
        }
    };
    assert_eq!(geometry(180), (-FRAC_PI_2, PI / 180.0));
    assert_eq!(geometry(181), (-FRAC_PI_2, PI / 180.0));
    assert_eq!(geometry(360), (-FRAC_PI_2, PI / 360.0));
    assert_eq!(geometry(361), (-FRAC_PI_2, PI / 360.0));
    assert_eq!(geometry(541), (-FRAC_PI_2, PI / 540.0));
    assert_eq!(geometry(1), (-FRAC_PI_2, 0.0));
    assert_eq!(geometry(0), (-FRAC_PI_2, 0.0));
}

#[test]
fn errors_do_not_stop_the_reader() {
    let text = format!(
        "ODOM 1 2 3 0.1 0.2 0 5.5 h 0\nFLASER 2 1\nODOM 1 2 oops 0 0 0 6 h 0\n{}ODOM 4 5 6 0 0 0 7.25 h 1\n",
        flaser("1 2", 2, TAIL)
    );
    let results = read_text(&text);
    let lines: Vec<(usize, bool)> = results
        .iter()
        .map(|r| match r {
            Ok(record) => (record.line(), true),
            Err(e) => (e.line, false),
        })
        .collect();
    assert_eq!(
        lines,
        [(1, true), (2, false), (3, false), (4, true), (5, true)]
    );
    let Ok(Record::Odometry(odom)) = &results[0] else {
        panic!()
    };
    assert_eq!(odom.pose, Pose2d::new(1.0, 2.0, 3.0));
    assert_eq!((odom.tv, odom.rv), (0.1, 0.2));
    assert_eq!(odom.ipc_timestamp, Timestamp(5_500_000));
}

#[test]
fn unknown_messages_are_skipped_and_counted() {
    let text = "SYNC tag 1 h 2\nRLASER 2 1 1 0 0 0 0 0 0 1 h 1\nRLASER x\nTRUEPOS 1 2 3\n\n   \n# c\n   # indented comment\nNMEA-GGA 1 2\nROBOTLASER2 a\n";
    let mut reader = CarmenReader::new(text.as_bytes(), "t.clf");
    assert!(reader.next().is_none());
    let counts: Vec<(&str, usize)> = reader
        .skipped_counts()
        .iter()
        .map(|(k, v)| (k.as_str(), *v))
        .collect();
    assert_eq!(
        counts,
        [
            ("NMEA-GGA", 1),
            ("RLASER", 2),
            ("ROBOTLASER2", 1),
            ("SYNC", 1),
            ("TRUEPOS", 1)
        ]
    );
    assert_eq!(reader.bytes_read(), text.len() as u64);
}

#[test]
fn param_offsets_apply_to_later_scans() {
    let text = format!(
        "{}PARAM robot_frontlaser_offset 0.25 nohost 0\nPARAM robot_frontlaser_side_offset -0.1 nohost 0\nPARAM robot_frontlaser_angular_offset 0.05 nohost 0\n{}",
        flaser("1", 1, TAIL),
        flaser("1", 1, TAIL)
    );
    let lasers: Vec<LaserRecord> = read_text(&text)
        .into_iter()
        .filter_map(|r| match r.unwrap() {
            Record::Laser(l) => Some(l),
            _ => None,
        })
        .collect();
    assert_eq!(lasers[0].laser_offset, Pose2d::IDENTITY);
    assert_eq!(lasers[1].laser_offset, Pose2d::new(0.25, -0.1, 0.05));

    let err = only_error("PARAM robot_frontlaser_offset far nohost 0\n");
    assert_eq!(
        err.to_string(),
        "test.clf:1: PARAM field 3 (value of robot_frontlaser_offset): expected a number, found `far`"
    );
    let err = only_error("PARAM lonely\n");
    assert_eq!(err.field, "PARAM field 3 (parameter value)");
}

#[test]
fn robotlaser1() {
    let line = "ROBOTLASER1 0 -1.25 2.5 0.017453 81.9 0.01 0 3 1.5 nan 2.5 2 10 20 \
                1.0 2.0 0.5 0.8 2.1 0.4 0.3 0.1 0.5 0.2 0.0 1234.500001 host 0.5\n";
    let results = read_text(line);
    let Ok(Record::Laser(laser)) = &results[0] else {
        panic!("{results:?}")
    };
    assert_eq!(laser.ranges.len(), 3);
    assert_eq!(laser.ranges[0], 1.5);
    assert!(laser.ranges[1].is_nan());
    assert_eq!(laser.angle_min, -1.25);
    assert_eq!(laser.angle_increment, 0.017453);
    assert_eq!(laser.max_range, Some(81.9));
    assert_eq!(laser.odometry, Pose2d::new(0.8, 2.1, 0.4));
    let expected = Pose2d::new(0.8, 2.1, 0.4).between(&Pose2d::new(1.0, 2.0, 0.5));
    assert_eq!(laser.laser_offset, expected);
    // The robot pose composed with the offset gives the laser pose back.
    let back = laser.odometry.compose(&laser.laser_offset);
    assert!((back.x - 1.0).abs() < 1e-12 && (back.y - 2.0).abs() < 1e-12);
    assert_eq!(laser.ipc_timestamp, Timestamp(1_234_500_001));
    assert_eq!(laser.logger_timestamp, 0.5);

    // Missing remission count, and a missing tail field.
    let err = only_error("ROBOTLASER1 0 -1.5 3.1 0.01 81.9 0.01 0 3 1 2 3\n");
    assert_eq!(err.field, "ROBOTLASER1 field 13 (num_remissions)");
    let short: Vec<&str> = line.split_whitespace().collect();
    let err = only_error(&short[..short.len() - 1].join(" "));
    assert_eq!(err.field, "ROBOTLASER1 field 29 (logger_timestamp)");
    // Finite as f64 but not as f32.
    let err = only_error(&line.replace(" 81.9 ", " 1e300 "));
    assert_eq!(err.field, "ROBOTLASER1 field 6 (maximum_range)");
    assert!(err.message.contains("finite"), "{err}");
    let err = only_error("ROBOTLASER1 0 -1.5 3.1 0.01 81.9 0.01 0 200000\n");
    assert_eq!(err.field, "ROBOTLASER1 field 9 (num_readings)");
}

#[test]
fn awkward_bytes() {
    // CRLF endings, tabs, no final newline.
    let text = "ODOM\t1 2 3 0 0 0 1.5 h 0\r\nODOM 1 2 3 0 0 0 2.5 h 0";
    let results = read_text(text);
    assert_eq!(results.len(), 2);
    assert!(results.iter().all(Result::is_ok), "{results:?}");

    // Invalid UTF-8 in a host name is harmless; in a number it is an error for that field.
    let mut bytes = b"ODOM 1 2 3 0 0 0 1.5 h\xff 0\nODOM 1 2 \xff 0 0 0 1.5 h 0\n".to_vec();
    bytes.extend_from_slice(b"FLASER 1 1 0 0 0 0 0 0 1 h 0\n");
    let results: Vec<_> = CarmenReader::new(&bytes[..], "b.clf").collect();
    assert!(results[0].is_ok());
    let err = results[1].as_ref().unwrap_err();
    assert_eq!((err.line, err.field.as_str()), (2, "ODOM field 4 (theta)"));
    assert!(results[2].is_ok());
}

#[test]
fn very_long_line_is_rejected_and_skipped() {
    let mut text = String::from("ODOM 1 2 3 0 0 0 1.5 h 0\n");
    text.push_str(&"9 ".repeat(9 << 20));
    text.push_str("\nODOM 1 2 3 0 0 0 2.5 h 0\n");
    let results = read_text(&text);
    assert_eq!(results.len(), 3);
    let err = results[1].as_ref().unwrap_err();
    assert_eq!(err.line, 2);
    assert!(err.message.contains("longer than"), "{err}");
    assert_eq!(results[2].as_ref().unwrap().line(), 3);
}

/// Tokens that make lines look like real messages with random defects.
fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        (-1e3..1e3f64).prop_map(|v| v.to_string()),
        (0u32..400).prop_map(|v| v.to_string()),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("99999999".to_owned()),
        Just("18446744073709551616".to_owned()),
        Just("-1".to_owned()),
        Just("976052857.337916".to_owned()),
        "[a-zA-Z#.\\-+]{1,5}",
        "\\PC{1,4}",
    ]
}

fn line() -> impl Strategy<Value = String> {
    let head = prop_oneof![
        Just("FLASER"),
        Just("ROBOTLASER1"),
        Just("ODOM"),
        Just("PARAM"),
        Just("RLASER"),
        Just("#"),
        Just(""),
    ];
    prop_oneof![
        (head, proptest::collection::vec(token(), 0..30))
            .prop_map(|(h, t)| format!("{h} {}", t.join(" "))),
        "\\PC{0,80}",
        (0usize..6, proptest::collection::vec(-100.0..100.0f32, 0..6)).prop_map(|(n, r)| {
            let ranges: Vec<String> = r.iter().map(f32::to_string).collect();
            format!("FLASER {n} {} {TAIL}", ranges.join(" "))
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_lines_never_panic(lines in proptest::collection::vec(line(), 0..12)) {
        let text = lines.join("\n");
        let mut reader = CarmenReader::new(text.as_bytes(), "fuzz.clf");
        let mut last_line = 0;
        for result in reader.by_ref() {
            let line = match &result {
                Ok(record) => record.line(),
                Err(e) => {
                    prop_assert!(e.to_string().starts_with("fuzz.clf:"));
                    e.line
                }
            };
            prop_assert!(line > last_line && line <= lines.len().max(1));
            last_line = line;
            if let Ok(Record::Laser(laser)) = result {
                prop_assert!(laser.odometry.is_finite());
            }
        }
        prop_assert_eq!(reader.bytes_read(), text.len() as u64);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let count = CarmenReader::new(&bytes[..], "bytes.clf").count();
        prop_assert!(count <= bytes.len());
    }

    #[test]
    fn valid_flaser_round_trips(
        ranges in proptest::collection::vec(0.0..100.0f32, 0..400),
        odom in (-1e4..1e4f64, -1e4..1e4f64, -3.0..3.0f64),
        micros in 0i64..4_000_000_000_000_000,
    ) {
        let t = Timestamp(micros);
        let text: Vec<String> = ranges.iter().map(f32::to_string).collect();
        let line = format!(
            "FLASER {} {} 0 0 0 {} {} {} {t} host 12.5",
            ranges.len(), text.join(" "), odom.0, odom.1, odom.2
        );
        let results = read_text(&line);
        prop_assert_eq!(results.len(), 1);
        let Ok(Record::Laser(laser)) = &results[0] else {
            return Err(TestCaseError::fail(format!("{results:?}")));
        };
        prop_assert_eq!(&laser.ranges, &ranges);
        prop_assert_eq!(laser.odometry, Pose2d::new(odom.0, odom.1, odom.2));
        prop_assert_eq!(laser.ipc_timestamp, t);
        prop_assert_eq!(laser.logger_timestamp, 12.5);
    }
}

/// Gives `data`, then fails.
struct FailingAfter<'a> {
    data: &'a [u8],
}

impl std::io::Read for FailingAfter<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.data.is_empty() {
            return Err(std::io::Error::other("disk on fire"));
        }
        let n = buf.len().min(self.data.len());
        buf[..n].copy_from_slice(&self.data[..n]);
        self.data = &self.data[n..];
        Ok(n)
    }
}

#[test]
fn io_error_is_reported_once_and_ends_the_stream() {
    let data = b"ODOM 1 2 3 0 0 0 1.5 h 0\nODOM 1 2 3 0 0 0 2.5 h 0\nODOM 1 2";
    let reader = std::io::BufReader::with_capacity(8, FailingAfter { data });
    let results: Vec<_> = CarmenReader::new(reader, "io.clf").collect();
    assert_eq!(results.len(), 3, "{results:?}");
    assert!(results[0].is_ok() && results[1].is_ok());
    let err = results[2].as_ref().unwrap_err();
    assert_eq!(err.line, 3);
    assert_eq!(err.to_string(), "io.clf:3: read error: disk on fire");
}
