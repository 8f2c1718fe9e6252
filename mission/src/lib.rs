//! contextslam mission layer: reads recordings, runs the contextSLAM core, writes results.

pub mod atomic_file;
pub mod carmen;
pub mod eval;
pub mod pose2d;
pub mod relations;
pub mod timestamp;
pub mod tum;
