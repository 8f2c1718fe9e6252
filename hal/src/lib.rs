//! The robot's devices as traits, `no_std` and without `alloc`, so the same mission loop runs on
//! the simulator (`contextslam-sim`) and, later, on real drivers (DESIGN.md: `hal/`).
//!
//! Every device is polled: a call never blocks, returns what arrived since the previous call
//! (or nothing), and stamps it with the capture time in integer microseconds
//! ([`Timestamp`]), so the mission can hand observations to the filter with the odometry of
//! their own time. Each device has its own error type; a device that stops answering is the
//! mission's to detect (by the stamps), not the trait's.

#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]

pub mod base;
pub mod camera_model;
pub mod clock;
pub mod codecs;
pub mod lidar;
pub mod tag_camera;
pub mod text_camera;

pub use base::{DifferentialBase, OdometrySample, VelocityCommand};
pub use camera_model::{CameraPose, PinholeIntrinsics};
pub use clock::Clock;
pub use contextslam_core::time::Timestamp;
pub use lidar::{Lidar, ScanHeader};
pub use tag_camera::{TagCamera, TagSighting};
pub use text_camera::{TextCamera, TextSighting};

/// What one poll of a camera wrote into the caller's buffer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Polled {
    /// Entries written, from the start of the buffer.
    pub written: usize,
    /// Entries that arrived but did not fit in the buffer: dropped, not kept for later.
    pub dropped: usize,
}
