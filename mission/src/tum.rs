//! TUM trajectory files: `timestamp tx ty tz qx qy qz qw` per line.
//!
//! The format of the TUM RGB-D benchmark, read by common trajectory tools. Files written here
//! start with a `#` header line; planar poses are written with `tz = 0` and a pure yaw
//! quaternion. Reading accepts `#` comment lines and blank lines, drops `tz` and takes the yaw
//! of the full quaternion.

use std::fmt;
use std::fs::File;
use std::io::{self, BufRead, BufReader, Write};
use std::path::Path;

use crate::atomic_file::{OutputError, write_atomic_with};
use crate::pose2d::{Pose2d, normalize_angle};
use crate::timestamp::{Timestamp, excerpt};

/// A line of a TUM file that could not be read.
///
/// Displayed as `file:line: field N (name): message`; fields are numbered from 1.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct TumError {
    /// The file name given to the reader.
    pub file: String,
    /// 1-based line number; 0 when the whole file is concerned (it could not be opened).
    pub line: usize,
    /// Which field is wrong, e.g. `field 7 (qz)`; empty when the whole line or file is
    /// concerned.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

impl fmt::Display for TumError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if self.line > 0 {
            write!(f, ":{}", self.line)?;
        }
        if !self.field.is_empty() {
            write!(f, ": {}", self.field)?;
        }
        write!(f, ": {}", self.message)
    }
}

const COLUMNS: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];

/// Writes `poses` to `path` as a TUM trajectory, atomically (through
/// [`write_atomic_with`]).
///
/// Timestamps are printed to the microsecond, positions with 6 decimals (µm) and the
/// quaternion with 9. A pose with a NaN or infinite field is an error (of kind
/// [`io::ErrorKind::InvalidInput`]) and nothing is written.
pub fn write_tum(path: &Path, poses: &[(Timestamp, Pose2d)]) -> Result<(), OutputError> {
    write_atomic_with(path, |w| write_lines(w, poses))
}

fn write_lines(w: &mut dyn Write, poses: &[(Timestamp, Pose2d)]) -> io::Result<()> {
    writeln!(w, "# {}", COLUMNS.join(" "))?;
    for (i, (t, pose)) in poses.iter().enumerate() {
        if !pose.is_finite() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("pose {} (timestamp {t}) is not finite: {pose:?}", i + 1),
            ));
        }
        let (qz, qw) = (normalize_angle(pose.theta) / 2.0).sin_cos();
        writeln!(
            w,
            "{t} {:.6} {:.6} 0.000000 0.000000000 0.000000000 {qz:.9} {qw:.9}",
            pose.x, pose.y
        )?;
    }
    Ok(())
}

/// Reads the TUM trajectory at `path`; errors name the file as `path` is written.
pub fn read_tum(path: &Path) -> Result<Vec<(Timestamp, Pose2d)>, TumError> {
    let name = path.display().to_string();
    let file = File::open(path).map_err(|e| TumError {
        file: name.clone(),
        line: 0,
        field: String::new(),
        message: format!("cannot open: {e}"),
    })?;
    parse_tum(BufReader::new(file), &name)
}

/// Reads a TUM trajectory from `reader`, in file order; errors name it `file_name`.
///
/// Each line needs exactly 8 fields. The timestamp is parsed exactly (see [`Timestamp`]),
/// the other fields must be finite numbers, and the yaw is that of the whole quaternion
/// (which need not be normalised, but must not be zero).
pub fn parse_tum<R: BufRead>(
    reader: R,
    file_name: &str,
) -> Result<Vec<(Timestamp, Pose2d)>, TumError> {
    let error = |line: usize, field: String, message: String| TumError {
        file: file_name.to_owned(),
        line,
        field,
        message,
    };
    let mut poses = Vec::new();
    for (index, bytes) in reader.split(b'\n').enumerate() {
        let line = index + 1;
        let bytes = bytes.map_err(|e| error(line, String::new(), format!("read error: {e}")))?;
        let text = String::from_utf8_lossy(&bytes);
        let tokens: Vec<&str> = text.split_ascii_whitespace().collect();
        match tokens.first() {
            None => continue,
            Some(first) if first.starts_with('#') => continue,
            Some(_) => {}
        }
        let pose =
            parse_pose_line(&tokens).map_err(|(field, message)| error(line, field, message))?;
        poses.push(pose);
    }
    Ok(poses)
}

fn field_name(index: usize) -> String {
    format!("field {} ({})", index + 1, COLUMNS[index])
}

fn parse_pose_line(tokens: &[&str]) -> Result<(Timestamp, Pose2d), (String, String)> {
    if tokens.len() != COLUMNS.len() {
        let index = tokens.len().min(COLUMNS.len());
        let field = if tokens.len() < COLUMNS.len() {
            field_name(index)
        } else {
            format!("field {}", index + 1)
        };
        return Err((
            field,
            format!(
                "expected 8 fields (timestamp tx ty tz qx qy qz qw), found {}",
                tokens.len()
            ),
        ));
    }
    let timestamp = tokens[0]
        .parse::<Timestamp>()
        .map_err(|e| (field_name(0), e.to_string()))?;
    let mut values = [0.0f64; 8];
    for (index, value) in values.iter_mut().enumerate().skip(1) {
        *value = finite(tokens[index]).map_err(|m| (field_name(index), m))?;
    }
    let [_, x, y, _z, qx, qy, qz, qw] = values;
    let norm_squared = qx * qx + qy * qy + qz * qz + qw * qw;
    if norm_squared < 1e-12 {
        return Err((
            "fields 5-8 (quaternion)".to_owned(),
            "the quaternion has zero length".to_owned(),
        ));
    }
    // The yaw does not depend on the quaternion's scale; dividing a large one by its largest
    // component keeps the products below finite (1e200 would give ∞ − ∞ = NaN).
    let largest = qx.abs().max(qy.abs()).max(qz.abs()).max(qw.abs());
    let s = if largest > 1.0 { largest } else { 1.0 };
    let (qx, qy, qz, qw) = (qx / s, qy / s, qz / s, qw / s);
    let yaw = f64::atan2(
        2.0 * (qw * qz + qx * qy),
        qw * qw + qx * qx - qy * qy - qz * qz,
    );
    Ok((timestamp, Pose2d::new(x, y, yaw)))
}

fn finite(token: &str) -> Result<f64, String> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!(
            "expected a finite number, found `{}`",
            excerpt(token)
        )),
        Err(_) => Err(format!("expected a number, found `{}`", excerpt(token))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn parse(text: &str) -> Result<Vec<(Timestamp, Pose2d)>, TumError> {
        parse_tum(text.as_bytes(), "traj.tum")
    }

    #[test]
    fn writes_the_documented_layout() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.tum");
        let poses = [
            (
                Timestamp(976_052_905_167_303),
                Pose2d::new(1.5, -2.25, PI / 2.0),
            ),
            (Timestamp(70_180_000), Pose2d::new(0.0, 0.0, 0.0)),
        ];
        write_tum(&path, &poses).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "# timestamp tx ty tz qx qy qz qw");
        assert_eq!(
            lines[1],
            "976052905.167303 1.500000 -2.250000 0.000000 0.000000000 0.000000000 0.707106781 0.707106781"
        );
        assert_eq!(
            lines[2],
            "70.180000 0.000000 0.000000 0.000000 0.000000000 0.000000000 0.000000000 1.000000000"
        );
        assert_eq!(lines.len(), 3);
    }

    #[test]
    fn a_huge_quaternion_gives_its_yaw_not_nan() {
        // Found by the `tum` fuzz target: 1e200² overflows to ∞ and the yaw came out NaN.
        let poses = parse("2.0 1 2 3 0 0 1e200 1e200\n").unwrap();
        assert!(
            (poses[0].1.theta - PI / 2.0).abs() < 1e-12,
            "{:?}",
            poses[0]
        );
        let poses = parse("2.0 1 2 3 0 0 -1e308 1e308\n").unwrap();
        assert!(
            (poses[0].1.theta + PI / 2.0).abs() < 1e-12,
            "{:?}",
            poses[0]
        );
    }

    #[test]
    fn reads_yaw_from_a_general_quaternion() {
        // Yaw 0.3 then roll 0.2 (z-y-x order): the quaternion has a non-zero qx and qy.
        let (yaw, roll) = (0.3f64, 0.2f64);
        let (sy, cy) = (yaw / 2.0).sin_cos();
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (qw, qx, qy, qz) = (cy * cr, cy * sr, sy * sr, sy * cr);
        let text = format!("1.0 0 0 0 {qx} {qy} {qz} {qw}\n");
        let poses = parse(&text).unwrap();
        assert!((poses[0].1.theta - yaw).abs() < 1e-12, "{poses:?}");
        // A scaled quaternion means the same rotation.
        let poses = parse("1.0 0 0 0 0 0 2 0\n").unwrap();
        assert!((poses[0].1.theta.abs() - PI).abs() < 1e-12);
    }

    #[test]
    fn skips_comments_and_blank_lines() {
        let poses = parse("# header\n\n  \n2.5 1 2 3 0 0 0 1\n# end\n").unwrap();
        assert_eq!(poses, [(Timestamp(2_500_000), Pose2d::new(1.0, 2.0, 0.0))]);
    }

    #[test]
    fn bad_lines_name_line_and_field() {
        let cases = [
            (
                "1 0 0 0 0 0 0 1\n2 0 x 0 0 0 0 1\n",
                "traj.tum:2: field 3 (ty): expected a number, found `x`",
            ),
            (
                "1e3 0 0 0 0 0 0 1\n",
                "traj.tum:1: field 1 (timestamp): expected a timestamp",
            ),
            (
                "1 0 0 0 0 0 0\n",
                "traj.tum:1: field 8 (qw): expected 8 fields",
            ),
            (
                "1 0 0 0 0 0 0 1 9\n",
                "traj.tum:1: field 9: expected 8 fields",
            ),
            (
                "1 0 0 0 0 0 nan 1\n",
                "traj.tum:1: field 7 (qz): expected a finite number, found `nan`",
            ),
            (
                "# c\n1 0 0 0 0 0 0 0\n",
                "traj.tum:2: fields 5-8 (quaternion): the quaternion has zero length",
            ),
        ];
        for (text, expected) in cases {
            let message = parse(text).unwrap_err().to_string();
            assert!(
                message.starts_with(expected),
                "{message:?} should start with {expected:?}"
            );
        }
    }

    #[test]
    fn non_finite_pose_is_not_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.tum");
        let poses = [
            (Timestamp(1), Pose2d::new(0.0, 0.0, 0.0)),
            (Timestamp(2), Pose2d::new(f64::NAN, 0.0, 0.0)),
        ];
        let err = write_tum(&path, &poses).unwrap_err();
        assert_eq!(err.io_error().kind(), io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("pose 2"), "{err}");
        assert!(!path.exists());
    }

    #[test]
    fn missing_file_is_named() {
        let err = read_tum(Path::new("/nonexistent/dir/traj.tum")).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("/nonexistent/dir/traj.tum: cannot open"),
            "{err}"
        );
    }

    proptest! {
        #[test]
        fn write_then_read_round_trips(
            raw in proptest::collection::vec(
                (any::<i64>(), -1e5..1e5f64, -1e5..1e5f64, -10.0..10.0f64), 0..50)
        ) {
            let poses: Vec<(Timestamp, Pose2d)> = raw
                .iter()
                .map(|&(t, x, y, th)| (Timestamp(t), Pose2d::new(x, y, th)))
                .collect();
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("t.tum");
            write_tum(&path, &poses).unwrap();
            let back = read_tum(&path).unwrap();
            prop_assert_eq!(back.len(), poses.len());
            for ((t0, p0), (t1, p1)) in poses.iter().zip(&back) {
                prop_assert_eq!(t0, t1);
                prop_assert!((p0.x - p1.x).abs() <= 5.1e-7);
                prop_assert!((p0.y - p1.y).abs() <= 5.1e-7);
                prop_assert!(normalize_angle(p0.theta - p1.theta).abs() < 1e-8);
            }
        }

        #[test]
        fn reader_never_panics(text in "[0-9a-z .+\\-#\n]{0,200}") {
            let _ = parse(&text);
        }
    }
}
