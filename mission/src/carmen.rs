//! A streaming reader for CARMEN log files (`.clf`).
//!
//! [`CarmenReader`] reads a log line by line and yields its laser scans, odometry and
//! parameters as [`Record`]s **in file order**. It never sorts: in real logs the laser
//! timestamps are not monotonic (`intel.clf` steps backwards 631 times) and the messages
//! must be processed as they come.
//!
//! Recognised lines (fields are separated by spaces or tabs):
//!
//! * `FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname
//!   logger_timestamp`: a front laser scan, see [`LaserRecord`] for the beam geometry.
//! * `ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range
//!   accuracy remission_mode n r1..rn m e1..em laser_x laser_y laser_theta robot_x robot_y
//!   robot_theta laser_tv laser_rv forward_safety_dist side_safety_dist turn_axis
//!   ipc_timestamp ipc_hostname logger_timestamp`: a front laser scan in the newer format.
//! * `ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp`.
//! * `PARAM name value ...`: the trailing host and time fields, which differ between CARMEN
//!   versions, are not read. `robot_frontlaser_offset`, `robot_frontlaser_side_offset` and
//!   `robot_frontlaser_angular_offset` set the laser offset of the `FLASER` scans after them.
//! * Lines starting with `#` and blank lines are skipped. Every other message type (`RLASER`,
//!   `SYNC`, `TRUEPOS`, `NMEA-GGA`, `RAWLASER1`, `ROBOTLASER2`, ...) is skipped and counted,
//!   see [`CarmenReader::skipped_counts`].
//!
//! Range readings are kept as the raw numbers, including `nan` and `inf`; what a reading
//! means (no return, maximum range) is for the mapping code to decide. Every other numeric
//! field must be a finite number.

use std::collections::BTreeMap;
use std::f32::consts::{FRAC_PI_2, PI};
use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use crate::pose2d::Pose2d;
use crate::timestamp::{Timestamp, excerpt};

/// The largest reading count (`n`, and `m` for remissions) accepted on one line.
const MAX_READINGS: usize = 100_000;

/// The longest line accepted, in bytes. 100000 readings take about 1 MB of text.
const MAX_LINE_BYTES: usize = 16 << 20;

/// One message of a CARMEN log.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A front laser scan (`FLASER` or `ROBOTLASER1`).
    Laser(LaserRecord),
    /// An odometry reading (`ODOM`).
    Odometry(OdomRecord),
    /// A `PARAM` line.
    Param {
        /// 1-based line number in the log.
        line: usize,
        /// The parameter's name, e.g. `robot_frontlaser_offset`.
        name: String,
        /// The value as written, e.g. `0.0` or `on`.
        value: String,
    },
}

impl Record {
    /// The 1-based line number of the record in the log.
    pub fn line(&self) -> usize {
        match self {
            Record::Laser(r) => r.line,
            Record::Odometry(r) => r.line,
            Record::Param { line, .. } => *line,
        }
    }
}

/// A laser scan.
///
/// Beam `i` points at `angle_min + i · angle_increment` radians in the laser's frame, which
/// sits at `laser_offset` in the robot's frame.
///
/// `FLASER` lines give no field of view; the geometry follows CARMEN's convention for the
/// old format (as GMapping's CARMEN reader does): 180 or 181 beams start at −π/2 with 1°
/// steps and 360 or 361 beams start at −π/2 with 0.5° steps. Any other count `n` is taken
/// to span 180° from −π/2 to +π/2 in `n − 1` steps of π/(n − 1) (a single beam, or none,
/// gets increment 0). (GMapping itself starts 181 beams at −90.5°; −π/2 is the SICK's
/// actual first beam.)
#[derive(Debug, Clone, PartialEq)]
pub struct LaserRecord {
    /// 1-based line number in the log.
    pub line: usize,
    /// The range readings in metres, as written (may hold NaN, infinities, negatives).
    pub ranges: Vec<f32>,
    /// Angle of the first beam, radians, in the laser's frame.
    pub angle_min: f32,
    /// Angle between neighbouring beams, radians.
    pub angle_increment: f32,
    /// The sensor's maximum range in metres, when the line gives it (`ROBOTLASER1`).
    pub max_range: Option<f32>,
    /// The laser's pose in the robot's frame.
    pub laser_offset: Pose2d,
    /// The robot's raw odometry pose at the reading.
    pub odometry: Pose2d,
    /// The IPC timestamp (the one relations files refer to).
    pub ipc_timestamp: Timestamp,
    /// The logger's timestamp, seconds since logging started.
    pub logger_timestamp: f64,
}

/// An odometry reading.
#[derive(Debug, Clone, PartialEq)]
pub struct OdomRecord {
    /// 1-based line number in the log.
    pub line: usize,
    /// The robot's odometry pose.
    pub pose: Pose2d,
    /// Translational velocity, m/s.
    pub tv: f64,
    /// Rotational velocity, rad/s.
    pub rv: f64,
    /// The IPC timestamp.
    pub ipc_timestamp: Timestamp,
}

/// A line of a CARMEN log that could not be read.
///
/// Displayed as `file:line: field: message`, for example
///
/// ```text
/// intel.clf:123: FLASER field 7 (range reading 5): expected a number, found `abc`
/// ```
///
/// Fields are numbered like awk's `$N`: the message name is field 1.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct CarmenError {
    /// The file name given to the reader.
    pub file: String,
    /// 1-based line number; 0 when the error concerns the whole file (it could not be
    /// opened).
    pub line: usize,
    /// Which field is wrong, e.g. `FLASER field 7 (range reading 5)`; empty when the error
    /// concerns the whole line or file.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

impl fmt::Display for CarmenError {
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

/// Reads a CARMEN log as a stream of [`Record`]s; see the [module docs](self) for the
/// format.
///
/// The reader is an iterator of `Result<Record, CarmenError>`. A bad line yields an error
/// and iteration can go on: the next call to `next` continues with the following line, so a
/// caller may stop at the first error or skip and count bad lines. After an I/O error the
/// iterator ends.
#[derive(Debug)]
pub struct CarmenReader<R> {
    reader: R,
    file: String,
    line: usize,
    bytes_read: u64,
    buf: Vec<u8>,
    front_laser_offset: Pose2d,
    skipped: BTreeMap<String, usize>,
    done: bool,
}

impl CarmenReader<BufReader<File>> {
    /// Opens the log at `path`; messages name the file as `path` is written.
    pub fn open(path: &Path) -> Result<Self, CarmenError> {
        let file = File::open(path).map_err(|e| CarmenError {
            file: path.display().to_string(),
            line: 0,
            field: String::new(),
            message: format!("cannot open: {e}"),
        })?;
        Ok(CarmenReader::new(
            BufReader::with_capacity(1 << 16, file),
            &path.display().to_string(),
        ))
    }
}

impl<R: BufRead> CarmenReader<R> {
    /// Reads a log from `reader`; errors name it `file_name`.
    pub fn new(reader: R, file_name: &str) -> Self {
        CarmenReader {
            reader,
            file: file_name.to_owned(),
            line: 0,
            bytes_read: 0,
            buf: Vec::new(),
            front_laser_offset: Pose2d::IDENTITY,
            skipped: BTreeMap::new(),
            done: false,
        }
    }

    /// How many bytes have been consumed so far (for a progress bar).
    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }

    /// How many lines of each unhandled message type (`RLASER`, `SYNC`, ...) were skipped so
    /// far. Comments, blank lines and lines that gave errors are not counted.
    pub fn skipped_counts(&self) -> &BTreeMap<String, usize> {
        &self.skipped
    }

    fn error(&self, field: String, message: String) -> CarmenError {
        CarmenError {
            file: self.file.clone(),
            line: self.line,
            field,
            message,
        }
    }

    /// Reads the next line into `self.buf` and counts it.
    fn read_line(&mut self) -> std::io::Result<LineRead> {
        self.buf.clear();
        // Counted first, so that a read error names the line being read.
        self.line += 1;
        let limit = MAX_LINE_BYTES as u64 + 1;
        let n = (&mut self.reader)
            .take(limit)
            .read_until(b'\n', &mut self.buf)?;
        if n == 0 {
            return Ok(LineRead::End);
        }
        self.bytes_read += n as u64;
        if self.buf.len() > MAX_LINE_BYTES && self.buf.last() != Some(&b'\n') {
            let rest = self.reader.skip_until(b'\n')?;
            self.bytes_read += rest as u64;
            self.buf.clear();
            return Ok(LineRead::TooLong);
        }
        Ok(LineRead::Line)
    }

    fn parse_line(&mut self, text: &str) -> Result<Option<Record>, CarmenError> {
        let tokens: Vec<&str> = text.split_ascii_whitespace().collect();
        let Some(&kind) = tokens.first() else {
            return Ok(None);
        };
        if kind.starts_with('#') {
            return Ok(None);
        }
        let fields = Fields {
            kind,
            tokens: &tokens,
        };
        let line = self.line;
        let result = match kind {
            "FLASER" => parse_flaser(&fields, line, self.front_laser_offset).map(Record::Laser),
            "ROBOTLASER1" => parse_robotlaser1(&fields, line).map(Record::Laser),
            "ODOM" => parse_odom(&fields, line).map(Record::Odometry),
            "PARAM" => self.parse_param(&fields),
            _ => {
                *self.skipped.entry(excerpt(kind)).or_insert(0) += 1;
                return Ok(None);
            }
        };
        result.map(Some).map_err(|e| self.error(e.field, e.message))
    }

    fn parse_param(&mut self, f: &Fields<'_>) -> Result<Record, FieldError> {
        let name = f.get(1, "parameter name")?;
        let value = f.get(2, "parameter value")?;
        let slot = match name {
            "robot_frontlaser_offset" => Some(0),
            "robot_frontlaser_side_offset" => Some(1),
            "robot_frontlaser_angular_offset" => Some(2),
            _ => None,
        };
        if let Some(slot) = slot {
            let what = format!("value of {name}");
            let v = f.number(2, &what)?;
            let offset = &mut self.front_laser_offset;
            match slot {
                0 => offset.x = v,
                1 => offset.y = v,
                _ => offset.theta = v,
            }
        }
        Ok(Record::Param {
            line: self.line,
            name: name.to_owned(),
            value: value.to_owned(),
        })
    }
}

impl<R: BufRead> Iterator for CarmenReader<R> {
    type Item = Result<Record, CarmenError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            match self.read_line() {
                Ok(LineRead::End) => self.done = true,
                Ok(LineRead::TooLong) => {
                    return Some(Err(self.error(
                        String::new(),
                        format!("line is longer than {MAX_LINE_BYTES} bytes"),
                    )));
                }
                Ok(LineRead::Line) => {
                    let buf = std::mem::take(&mut self.buf);
                    // Invalid UTF-8 becomes U+FFFD: harmless in a host name, and reported
                    // as a bad number in any numeric field.
                    let text = String::from_utf8_lossy(&buf);
                    let result = self.parse_line(&text);
                    drop(text);
                    self.buf = buf;
                    match result {
                        Ok(None) => {}
                        Ok(Some(record)) => return Some(Ok(record)),
                        Err(e) => return Some(Err(e)),
                    }
                }
                Err(e) => {
                    self.done = true;
                    return Some(Err(self.error(String::new(), format!("read error: {e}"))));
                }
            }
        }
        None
    }
}

impl<R: BufRead> std::iter::FusedIterator for CarmenReader<R> {}

/// What [`CarmenReader::read_line`] found.
enum LineRead {
    /// The end of the input.
    End,
    /// A line, now in the buffer.
    Line,
    /// A line longer than [`MAX_LINE_BYTES`]; it was skipped.
    TooLong,
}

/// A field error before the file name and line are attached.
struct FieldError {
    field: String,
    message: String,
}

/// The whitespace-separated fields of one line; indices are 0-based, messages 1-based.
struct Fields<'a> {
    kind: &'a str,
    tokens: &'a [&'a str],
}

impl<'a> Fields<'a> {
    fn error(&self, index: usize, what: &str, message: String) -> FieldError {
        FieldError {
            field: format!("{} field {} ({what})", self.kind, index + 1),
            message,
        }
    }

    fn get(&self, index: usize, what: &str) -> Result<&'a str, FieldError> {
        self.tokens.get(index).copied().ok_or_else(|| {
            self.error(
                index,
                what,
                format!(
                    "the line ends early: it has only {} field(s)",
                    self.tokens.len()
                ),
            )
        })
    }

    /// Checks the field count against `expected` once the layout is known, naming the first
    /// missing or extra field.
    fn expect_len(
        &self,
        expected: usize,
        name_of: impl Fn(usize) -> String,
        layout: &str,
    ) -> Result<(), FieldError> {
        let found = self.tokens.len();
        if found == expected {
            return Ok(());
        }
        let (index, what) = if found < expected {
            (found, name_of(found))
        } else {
            (expected, "extra field".to_owned())
        };
        Err(self.error(
            index,
            &what,
            format!("expected {expected} fields for {layout}, found {found}"),
        ))
    }

    /// A finite `f64`.
    fn number(&self, index: usize, what: &str) -> Result<f64, FieldError> {
        self.finite(index, what, f64::is_finite)
    }

    /// A number that is finite as an `f32`.
    fn number_f32(&self, index: usize, what: &str) -> Result<f32, FieldError> {
        self.finite(index, what, f32::is_finite)
    }

    fn finite<T: std::str::FromStr + Copy>(
        &self,
        index: usize,
        what: &str,
        is_finite: impl Fn(T) -> bool,
    ) -> Result<T, FieldError> {
        let token = self.get(index, what)?;
        let message = match token.parse::<T>() {
            Ok(v) if is_finite(v) => return Ok(v),
            Ok(_) => "expected a finite number",
            Err(_) => "expected a number",
        };
        Err(self.error(
            index,
            what,
            format!("{message}, found `{}`", excerpt(token)),
        ))
    }

    /// A pose from three consecutive finite numbers.
    fn pose(&self, index: usize, names: [&str; 3]) -> Result<Pose2d, FieldError> {
        Ok(Pose2d::new(
            self.number(index, names[0])?,
            self.number(index + 1, names[1])?,
            self.number(index + 2, names[2])?,
        ))
    }

    /// A reading count, at most [`MAX_READINGS`].
    fn count(&self, index: usize, what: &str) -> Result<usize, FieldError> {
        let token = self.get(index, what)?;
        let n = token.parse::<usize>().map_err(|_| {
            self.error(
                index,
                what,
                format!("expected a whole number, found `{}`", excerpt(token)),
            )
        })?;
        if n > MAX_READINGS {
            return Err(self.error(
                index,
                what,
                format!("{n} readings is not plausible (at most {MAX_READINGS} are accepted)"),
            ));
        }
        Ok(n)
    }

    fn timestamp(&self, index: usize, what: &str) -> Result<Timestamp, FieldError> {
        let token = self.get(index, what)?;
        token
            .parse::<Timestamp>()
            .map_err(|e| self.error(index, what, e.to_string()))
    }

    /// `n` readings starting at `index`, as raw `f32` (NaN and infinities allowed).
    fn readings(&self, index: usize, n: usize, name: &str) -> Result<Vec<f32>, FieldError> {
        let tokens = self.tokens.get(index..index + n).unwrap_or(&[]);
        let mut values = Vec::with_capacity(tokens.len());
        for (k, token) in tokens.iter().enumerate() {
            match token.parse::<f32>() {
                Ok(v) => values.push(v),
                Err(_) => {
                    return Err(self.error(
                        index + k,
                        &format!("{name} {}", k + 1),
                        format!("expected a number, found `{}`", excerpt(token)),
                    ));
                }
            }
        }
        Ok(values)
    }
}

const FLASER_TAIL: [&str; 9] = [
    "x",
    "y",
    "theta",
    "odom_x",
    "odom_y",
    "odom_theta",
    "ipc_timestamp",
    "ipc_hostname",
    "logger_timestamp",
];

fn parse_flaser(
    f: &Fields<'_>,
    line: usize,
    laser_offset: Pose2d,
) -> Result<LaserRecord, FieldError> {
    let n = f.count(1, "num_readings")?;
    let tail = 2 + n;
    f.expect_len(
        tail + FLASER_TAIL.len(),
        |i| {
            if i < tail {
                format!("range reading {}", i - 1)
            } else {
                FLASER_TAIL[i - tail].to_owned()
            }
        },
        &format!("{n} readings"),
    )?;
    let ranges = f.readings(2, n, "range reading")?;
    // The corrected pose `x y theta` is checked but not used: these are raw logs.
    f.pose(tail, ["x", "y", "theta"])?;
    let odometry = f.pose(tail + 3, ["odom_x", "odom_y", "odom_theta"])?;
    let ipc_timestamp = f.timestamp(tail + 6, "ipc_timestamp")?;
    let logger_timestamp = f.number(tail + 8, "logger_timestamp")?;
    let (angle_min, angle_increment) = flaser_geometry(n);
    Ok(LaserRecord {
        line,
        ranges,
        angle_min,
        angle_increment,
        max_range: None,
        laser_offset,
        odometry,
        ipc_timestamp,
        logger_timestamp,
    })
}

/// `(angle_min, angle_increment)` of an `FLASER` scan with `n` beams; see [`LaserRecord`].
fn flaser_geometry(n: usize) -> (f32, f32) {
    let increment = match n {
        180 | 181 => PI / 180.0,
        360 | 361 => PI / 360.0,
        0 | 1 => 0.0,
        _ => PI / (n - 1) as f32,
    };
    (-FRAC_PI_2, increment)
}

const ROBOTLASER1_HEAD: [&str; 8] = [
    "message name",
    "laser_type",
    "start_angle",
    "field_of_view",
    "angular_resolution",
    "maximum_range",
    "accuracy",
    "remission_mode",
];

const ROBOTLASER1_TAIL: [&str; 14] = [
    "laser_pose_x",
    "laser_pose_y",
    "laser_pose_theta",
    "robot_pose_x",
    "robot_pose_y",
    "robot_pose_theta",
    "laser_tv",
    "laser_rv",
    "forward_safety_dist",
    "side_safety_dist",
    "turn_axis",
    "ipc_timestamp",
    "ipc_hostname",
    "logger_timestamp",
];

fn parse_robotlaser1(f: &Fields<'_>, line: usize) -> Result<LaserRecord, FieldError> {
    for (index, name) in ROBOTLASER1_HEAD.iter().enumerate().skip(1) {
        f.number(index, name)?;
    }
    let n = f.count(8, "num_readings")?;
    let m_index = 9 + n;
    let name_of_early = |i: usize| {
        if i < m_index {
            format!("range reading {}", i - 8)
        } else {
            "num_remissions".to_owned()
        }
    };
    // The remission count's position depends on n: check that it is there first.
    if f.tokens.len() <= m_index {
        let index = f.tokens.len();
        return Err(f.error(
            index,
            &name_of_early(index),
            format!(
                "the line ends early: it has only {} field(s) for {n} readings",
                f.tokens.len()
            ),
        ));
    }
    let m = f.count(m_index, "num_remissions")?;
    let tail = m_index + 1 + m;
    f.expect_len(
        tail + ROBOTLASER1_TAIL.len(),
        |i| {
            if i <= m_index {
                name_of_early(i)
            } else if i < tail {
                format!("remission {}", i - m_index)
            } else {
                ROBOTLASER1_TAIL[i - tail].to_owned()
            }
        },
        &format!("{n} readings and {m} remissions"),
    )?;
    let start_angle = f.number_f32(2, "start_angle")?;
    let angular_resolution = f.number_f32(4, "angular_resolution")?;
    let maximum_range = f.number_f32(5, "maximum_range")?;
    let ranges = f.readings(9, n, "range reading")?;
    f.readings(m_index + 1, m, "remission")?;
    let laser_pose = f.pose(tail, ["laser_pose_x", "laser_pose_y", "laser_pose_theta"])?;
    let robot_pose = f.pose(
        tail + 3,
        ["robot_pose_x", "robot_pose_y", "robot_pose_theta"],
    )?;
    for (k, name) in ROBOTLASER1_TAIL.iter().enumerate().take(11).skip(6) {
        f.number(tail + k, name)?;
    }
    let ipc_timestamp = f.timestamp(tail + 11, "ipc_timestamp")?;
    let logger_timestamp = f.number(tail + 13, "logger_timestamp")?;
    // Two finite poses can still be too far apart for their difference to be finite.
    let laser_offset = robot_pose.between(&laser_pose);
    if !laser_offset.is_finite() {
        return Err(f.error(
            tail,
            "laser_pose_x",
            "the laser pose is too far from the robot pose: the offset between them is not finite"
                .to_owned(),
        ));
    }
    Ok(LaserRecord {
        line,
        ranges,
        angle_min: start_angle,
        angle_increment: angular_resolution,
        max_range: Some(maximum_range),
        laser_offset,
        odometry: robot_pose,
        ipc_timestamp,
        logger_timestamp,
    })
}

const ODOM_FIELDS: [&str; 10] = [
    "message name",
    "x",
    "y",
    "theta",
    "tv",
    "rv",
    "accel",
    "ipc_timestamp",
    "ipc_hostname",
    "logger_timestamp",
];

fn parse_odom(f: &Fields<'_>, line: usize) -> Result<OdomRecord, FieldError> {
    f.expect_len(
        ODOM_FIELDS.len(),
        |i| ODOM_FIELDS[i].to_owned(),
        "an ODOM message",
    )?;
    let pose = f.pose(1, ["x", "y", "theta"])?;
    let tv = f.number(4, "tv")?;
    let rv = f.number(5, "rv")?;
    f.number(6, "accel")?;
    let ipc_timestamp = f.timestamp(7, "ipc_timestamp")?;
    f.number(9, "logger_timestamp")?;
    Ok(OdomRecord {
        line,
        pose,
        tv,
        rv,
        ipc_timestamp,
    })
}
