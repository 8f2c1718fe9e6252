//! sim_min: a minimal, deterministic 2D world (DESIGN.md: `sim_min/`) — walls, shelves,
//! pillars, signs, product tags, posters, moving people, a noisy differential-drive robot and
//! its sensors — behind the robot's HAL traits (`contextslam-hal`), so the mission loop that
//! drives it is the one a robot runs.
//!
//! Worlds are data ([`world`]): a documented, versioned TOML format with 3D heights, so images
//! can later be rendered from the same file. Everything random is drawn from seeded ChaCha
//! streams (`contextslam_core::rng::SlamRng`); the world's seed is separate from the filter's.

pub mod builtin_worlds;
pub mod camera_image;
pub mod faults;
pub mod people;
pub mod raycast;
pub mod robot;
pub mod search_judge;
pub mod sensors;
pub mod sim;
pub mod sim_config_file;
pub mod store_generator;
pub mod world;
pub mod world_change;
pub mod world_file;

pub use world_change::{WorldChange, random_changes, with_random_changes};
