//! The text camera: strings read in the scene, each with where it was seen (Context
//! Identification, §3.2). A camera that reports strings directly (the simulator's geometric
//! one) implements it; the image path — RGB-D frames read by OCR (`contextslam-mission`'s
//! `context_identification`, with the geometry of [`crate::camera_model`]) — produces the same
//! sightings, and the simulator's host delivers them through this trait (`--perception images`).

use crate::Polled;
use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::context_map::TEXT_MAX_BYTES;
use contextslam_core::time::Timestamp;

/// One string seen: the `(string, point)` observation of §3.2 as range and bearing in the
/// robot's base frame at capture time, never a world coordinate.
#[derive(Clone, Debug, PartialEq)]
pub struct TextSighting {
    /// The string read (at most `TEXT_MAX_BYTES`).
    pub text: heapless::String<TEXT_MAX_BYTES>,
    /// Where, with its noise.
    pub measurement: RangeBearing,
    /// Capture time.
    pub stamp: Timestamp,
}

impl Default for TextSighting {
    fn default() -> Self {
        TextSighting {
            text: heapless::String::new(),
            measurement: RangeBearing {
                range: 1.0,
                bearing: 0.0,
                sigma_range: 1.0,
                sigma_bearing: 1.0,
            },
            stamp: Timestamp(0),
        }
    }
}

/// A camera that reads text.
pub trait TextCamera {
    /// The device's error.
    type Error: core::fmt::Debug;

    /// The strings read since the previous call, written into `out` from its start.
    fn poll_texts(&mut self, out: &mut [TextSighting]) -> Result<Polled, Self::Error>;
}
