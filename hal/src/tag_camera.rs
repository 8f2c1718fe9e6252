//! The product tag camera (the paper's AprilTags on the shelves).

use crate::Polled;
use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::time::Timestamp;

/// One tag seen: its id and where, in the robot's base frame at capture time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagSighting {
    /// The tag's id (the product it labels is the mission's to look up).
    pub id: u32,
    /// Where, with its noise.
    pub measurement: RangeBearing,
    /// Capture time.
    pub stamp: Timestamp,
}

/// A camera that detects product tags.
pub trait TagCamera {
    /// The device's error.
    type Error: core::fmt::Debug;

    /// The tags seen since the previous call, written into `out` from its start.
    fn poll_tags(&mut self, out: &mut [TagSighting]) -> Result<Polled, Self::Error>;
}
