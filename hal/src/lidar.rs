//! A 2D lidar.

use contextslam_core::laser_scan::{BeamReading, ScanGeometry};
use contextslam_core::time::Timestamp;

/// What arrived with one scan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScanHeader {
    /// Capture time of the scan (the middle of the sweep, or the device's stated reference).
    pub stamp: Timestamp,
    /// Readings written, from the start of the caller's buffer.
    pub beams: usize,
}

/// A 2D lidar: readings in the order of [`ScanGeometry`]'s bearings (beam `i` at
/// `angle_min + i · angle_increment` in the sensor frame, the sensor at `sensor_pose` on the
/// base). Ranges are passed through as measured, NaN and negative included; the core's
/// `LaserScan` validates them.
pub trait Lidar {
    /// The device's error.
    type Error: core::fmt::Debug;

    /// The scan's fixed geometry.
    fn geometry(&self) -> ScanGeometry;

    /// The newest complete scan since the previous call, written into `readings`, or `None`.
    /// A scan with more beams than `readings` holds is an error of the device's type, not a
    /// silent truncation.
    fn poll_scan(
        &mut self,
        readings: &mut [BeamReading],
    ) -> Result<Option<ScanHeader>, Self::Error>;
}
