//! Writes CARMEN logs (`.clf`) that [`crate::carmen::CarmenReader`] reads back: `ODOM` lines
//! and `ROBOTLASER1` scans (the newer format, which carries the scan's start angle, angular
//! resolution and maximum range, so a 360° lidar needs no convention), in time order.
//!
//! A beam without a return is written as the maximum range (CARMEN's convention, which the
//! reader maps back to "no return"); ranges are written with millimetre-and-below precision
//! (6 decimals), poses with 6 decimals, timestamps to the microsecond.

use crate::atomic_file::{OutputError, write_atomic};
use crate::pose2d::Pose2d;
use crate::timestamp::Timestamp;
use contextslam_core::laser_scan::{BeamReading, ScanGeometry};
use std::fmt::Write as _;
use std::path::Path;

/// The host name written in every line.
const HOST: &str = "contextslam-sim";

/// A CARMEN log being built in memory, line by line.
#[derive(Clone, Debug, Default)]
pub struct CarmenLog {
    text: String,
    odometry_lines: usize,
    laser_lines: usize,
}

impl CarmenLog {
    /// An empty log with a comment header (`header` lines are prefixed with `# `).
    #[must_use]
    pub fn new(header: &[&str]) -> CarmenLog {
        let mut text = String::new();
        for h in header {
            let _ = writeln!(text, "# {h}");
        }
        CarmenLog {
            text,
            ..CarmenLog::default()
        }
    }

    /// Appends `ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp`.
    pub fn odom(&mut self, stamp: Timestamp, pose: &Pose2d, tv: f64, rv: f64) {
        let _ = writeln!(
            self.text,
            "ODOM {:.6} {:.6} {:.6} {:.6} {:.6} 0.000000 {stamp} {HOST} {stamp}",
            pose.x, pose.y, pose.theta, tv, rv
        );
        self.odometry_lines += 1;
    }

    /// Appends a `ROBOTLASER1` line: the scan `readings` with `geometry`, taken when the
    /// odometry pose was `odometry`. The laser's pose is the odometry composed with the
    /// geometry's sensor offset.
    pub fn robot_laser(
        &mut self,
        stamp: Timestamp,
        geometry: &ScanGeometry,
        readings: &[BeamReading],
        odometry: &Pose2d,
    ) {
        let n = readings.len();
        let fov = geometry.angle_increment * n as f32;
        let _ = write!(
            self.text,
            "ROBOTLASER1 0 {:.9} {:.9} {:.9} {:.6} 0.01 0 {n}",
            geometry.angle_min, fov, geometry.angle_increment, geometry.max_range
        );
        for r in readings {
            match r {
                BeamReading::Range(v) if v.is_finite() => {
                    let _ = write!(self.text, " {v:.6}");
                }
                BeamReading::Range(v) => {
                    let _ = write!(self.text, " {v}");
                }
                BeamReading::NoReturn => {
                    let _ = write!(self.text, " {:.6}", geometry.max_range);
                }
            }
        }
        let s = geometry.sensor_pose;
        let offset = Pose2d::new(f64::from(s.x), f64::from(s.y), f64::from(s.theta));
        let laser = odometry.compose(&offset);
        let _ = writeln!(
            self.text,
            " 0 {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} 0.000000 0.000000 0.000000 0.000000 0.000000 {stamp} {HOST} {stamp}",
            laser.x, laser.y, laser.theta, odometry.x, odometry.y, odometry.theta
        );
        self.laser_lines += 1;
    }

    /// `ODOM` lines written so far.
    #[must_use]
    pub fn odometry_lines(&self) -> usize {
        self.odometry_lines
    }

    /// Laser lines written so far.
    #[must_use]
    pub fn laser_lines(&self) -> usize {
        self.laser_lines
    }

    /// The log's text.
    #[must_use]
    pub fn as_str(&self) -> &str {
        &self.text
    }

    /// Writes the log to `path` atomically.
    ///
    /// # Errors
    /// [`OutputError`] naming the file.
    pub fn write(&self, path: &Path) -> Result<(), OutputError> {
        write_atomic(path, self.text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carmen::{CarmenReader, Record};
    use contextslam_core::Pose2;

    #[test]
    fn round_trip_through_the_reader() {
        let geometry = ScanGeometry {
            angle_min: -std::f32::consts::PI,
            angle_increment: 2.0 * std::f32::consts::PI / 4.0,
            min_range: 0.05,
            max_range: 20.0,
            sensor_pose: Pose2::new(0.1, 0.0, 0.0),
        };
        let mut log = CarmenLog::new(&["test"]);
        let odo = Pose2d::new(1.5, -2.25, 0.5);
        log.odom(Timestamp(1_000_000), &odo, 0.3, -0.1);
        let readings = [
            BeamReading::Range(1.25),
            BeamReading::NoReturn,
            BeamReading::Range(3.5),
            BeamReading::Range(f32::NAN),
        ];
        log.robot_laser(Timestamp(1_020_000), &geometry, &readings, &odo);
        let reader = CarmenReader::new(log.as_str().as_bytes(), "mem.clf");
        let records: Vec<Record> = reader.collect::<Result<_, _>>().expect("readable");
        assert_eq!(records.len(), 2);
        let Record::Odometry(o) = &records[0] else {
            panic!("first record is not ODOM: {:?}", records[0]);
        };
        assert_eq!(o.ipc_timestamp, Timestamp(1_000_000));
        assert!((o.pose.x - 1.5).abs() < 1e-9 && (o.pose.theta - 0.5).abs() < 1e-9);
        let Record::Laser(l) = &records[1] else {
            panic!("second record is not a laser: {:?}", records[1]);
        };
        assert_eq!(l.ipc_timestamp, Timestamp(1_020_000));
        assert_eq!(l.ranges.len(), 4);
        assert!((l.ranges[0] - 1.25).abs() < 1e-6);
        assert!(l.ranges[1] >= 20.0);
        assert!(l.ranges[3].is_nan());
        assert!((l.angle_min + std::f32::consts::PI).abs() < 1e-6);
        assert!((l.angle_increment - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(l.max_range, Some(20.0));
        assert!((l.laser_offset.x - 0.1).abs() < 1e-5 && l.laser_offset.y.abs() < 1e-5);
        assert!((l.odometry.y + 2.25).abs() < 1e-9);
    }
}
