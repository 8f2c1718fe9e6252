//! Relations files of the SLAM benchmark of Kümmerle et al. (2009).
//!
//! Each line is `timestamp1 timestamp2 x y z roll pitch yaw` (8 fields, no header): the pose
//! of the robot at `timestamp2` seen from the robot's frame at `timestamp1`, metres and
//! radians. The timestamps are the logs' laser `ipc_timestamp`s and are parsed exactly.
//! `z`, `roll` and `pitch` must be numbers but are not used (they are 0 in the 2D
//! benchmark). `#` comment lines and blank lines are skipped.

use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use crate::pose2d::Pose2d;
use crate::timestamp::{Timestamp, excerpt};

/// One reference relation between two poses of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relation {
    /// 1-based line number in the relations file.
    pub line: usize,
    /// Time of the first pose.
    pub t1: Timestamp,
    /// Time of the second pose.
    pub t2: Timestamp,
    /// The second pose in the frame of the first: `(x, y, yaw)`.
    pub delta: Pose2d,
}

/// A line of a relations file that could not be read.
///
/// Displayed as `file:line: field N (name): message`; fields are numbered from 1.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct RelationsError {
    /// The file name given to the reader.
    pub file: String,
    /// 1-based line number; 0 when the whole file is concerned (it could not be opened).
    pub line: usize,
    /// Which field is wrong, e.g. `field 8 (yaw)`; empty when the whole line or file is
    /// concerned.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

impl fmt::Display for RelationsError {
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

const COLUMNS: [&str; 8] = [
    "timestamp1",
    "timestamp2",
    "x",
    "y",
    "z",
    "roll",
    "pitch",
    "yaw",
];

/// Reads the relations file at `path`; errors name the file as `path` is written.
pub fn read_relations(path: &Path) -> Result<Vec<Relation>, RelationsError> {
    let name = path.display().to_string();
    let file = File::open(path).map_err(|e| RelationsError {
        file: name.clone(),
        line: 0,
        field: String::new(),
        message: format!("cannot open: {e}"),
    })?;
    parse_relations(BufReader::new(file), &name)
}

/// Reads relations from `reader`, in file order; errors name it `file_name`. Stops at the
/// first bad line.
pub fn parse_relations<R: BufRead>(
    reader: R,
    file_name: &str,
) -> Result<Vec<Relation>, RelationsError> {
    let error = |line: usize, field: String, message: String| RelationsError {
        file: file_name.to_owned(),
        line,
        field,
        message,
    };
    let mut relations = Vec::new();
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
        let relation =
            parse_line(&tokens, line).map_err(|(field, message)| error(line, field, message))?;
        relations.push(relation);
    }
    Ok(relations)
}

fn field_name(index: usize) -> String {
    format!("field {} ({})", index + 1, COLUMNS[index])
}

fn parse_line(tokens: &[&str], line: usize) -> Result<Relation, (String, String)> {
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
                "expected 8 fields (timestamp1 timestamp2 x y z roll pitch yaw), found {}",
                tokens.len()
            ),
        ));
    }
    let timestamp = |index: usize| {
        tokens[index]
            .parse::<Timestamp>()
            .map_err(|e| (field_name(index), e.to_string()))
    };
    let t1 = timestamp(0)?;
    let t2 = timestamp(1)?;
    let mut values = [0.0f64; 8];
    for (index, value) in values.iter_mut().enumerate().skip(2) {
        let token = tokens[index];
        *value = match token.parse::<f64>() {
            Ok(v) if v.is_finite() => v,
            Ok(_) => {
                return Err((
                    field_name(index),
                    format!("expected a finite number, found `{}`", excerpt(token)),
                ));
            }
            Err(_) => {
                return Err((
                    field_name(index),
                    format!("expected a number, found `{}`", excerpt(token)),
                ));
            }
        };
    }
    Ok(Relation {
        line,
        t1,
        t2,
        delta: Pose2d::new(values[2], values[3], values[7]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn parse(text: &str) -> Result<Vec<Relation>, RelationsError> {
        parse_relations(text.as_bytes(), "intel.relations")
    }

    #[test]
    fn parses_lines_exactly() {
        let text = "976052905.167303 976052911.885496 -0.056990 -0.128430 0.000000 0.000000 0.000000 -1.682210\n\
                    # a comment\n\
                    \n\
                    90.239599 90.719599 0.422330 -0.000750 0 0 0 0.017260";
        let relations = parse(text).unwrap();
        assert_eq!(relations.len(), 2);
        assert_eq!(
            relations[0],
            Relation {
                line: 1,
                t1: Timestamp(976_052_905_167_303),
                t2: Timestamp(976_052_911_885_496),
                delta: Pose2d::new(-0.056990, -0.128430, -1.682210),
            }
        );
        assert_eq!(relations[1].line, 4);
        assert_eq!(relations[1].t1, Timestamp(90_239_599));
    }

    #[test]
    fn bad_lines_are_rejected_with_line_and_field() {
        let good = "1.0 2.0 0 0 0 0 0 0\n";
        let cases = [
            ("1.0 2.0 0 0 0 0 0\n", 1, "field 8 (yaw): expected 8 fields"),
            ("1.0 2.0 0 0 0 0 0 0 0\n", 1, "field 9: expected 8 fields"),
            (
                "1.0 2.0 0 abc 0 0 0 0\n",
                1,
                "field 4 (y): expected a number, found `abc`",
            ),
            (
                "1.0 2.0 0 0 0 0 0 inf\n",
                1,
                "field 8 (yaw): expected a finite number",
            ),
            (
                "1.0 2,0 0 0 0 0 0 0\n",
                1,
                "field 2 (timestamp2): expected a timestamp",
            ),
            (
                "x 2.0 0 0 0 0 0 0\n",
                1,
                "field 1 (timestamp1): expected a timestamp",
            ),
        ];
        for (bad, line, expected) in cases {
            // The bad line comes after two good ones and a comment.
            let text = format!("{good}# c\n{good}{bad}");
            let err = parse(&text).unwrap_err();
            assert_eq!(err.line, line + 3, "{err}");
            let expected = format!("intel.relations:{}: {expected}", line + 3);
            assert!(
                err.to_string().starts_with(&expected),
                "{err} vs {expected}"
            );
        }
    }

    #[test]
    fn missing_file_is_an_error() {
        let err = read_relations(Path::new("/nonexistent/x.relations")).unwrap_err();
        assert_eq!(err.line, 0);
        assert!(
            err.to_string().contains("/nonexistent/x.relations"),
            "{err}"
        );
    }

    proptest! {
        #[test]
        fn never_panics(text in "[0-9a-z .+\\-#\n]{0,300}") {
            let _ = parse(&text);
        }
    }
}
