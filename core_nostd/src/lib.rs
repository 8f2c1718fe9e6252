//! # contextslam-core
//!
//! Every algorithm of the grocery robot that decides, as `no_std`, no-alloc, no-unsafe,
//! panic-free code: SE(2) geometry, the occupancy grid and its copy-on-write tile arena, the scan
//! matcher, the context EKFs, and contextSLAM — the Rao-Blackwellized particle filter of §3.4 of
//! the paper (Eqs. 2–19, Algorithm 1).
//!
//! Rules (DESIGN.md): no `std`, no `alloc`, `#![forbid(unsafe_code)]`; every loop has a bound;
//! all storage is caller-provided; all randomness comes from one seeded ChaCha stream; `f32`
//! maths goes through `libm` so every target computes the same bits. Clippy denies `unwrap`,
//! `expect`, `panic!`, unchecked indexing and arithmetic that can overflow (see `Cargo.toml`).
//!
//! | paper | module |
//! | --- | --- |
//! | SE(2), the ⊕ of Eq. 8 | [`geometry`] |
//! | `z_t`, per-beam weights of §3.3 | [`laser_scan`] |
//! | `M_occ`, `integrateScan` | [`occupancy_grid`], [`tile_arena`] |
//! | Eq. 8, mode search | [`scan_matcher`] |
//! | `Pr(x_t \| x_{t−1}, y_{t−1})` | [`motion_model`] |
//! | Eqs. 7, 10, Gaussian proposal | [`proposal`] |
//! | Eqs. 12–19, one landmark EKF | [`context_ekf`] |
//! | Eq. 11, `K`, `integrateText` | [`context_map`] |
//! | weights, `N_eff` | [`weights`] |
//! | resampling | [`resampling`] |
//! | trajectories `x_{1:t}` | [`ancestry`] |
//! | Algorithm 1 | [`context_slam`] |

#![no_std]
#![forbid(unsafe_code)]
// Tests may unwrap, index and panic: a failing test is supposed to stop.
#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects
    )
)]

pub mod ancestry;
pub mod config;
pub mod context_ekf;
pub mod context_map;
pub mod context_slam;
pub mod geometry;
pub mod laser_scan;
pub mod motion_model;
pub mod occupancy_grid;
pub mod proposal;
pub mod resampling;
pub mod rng;
pub mod scan_matcher;
pub mod tile_arena;
pub mod time;
pub mod weights;

pub use config::SlamConfig;
pub use context_slam::{ContextSlam, FilterBuffers, Outcome, SlamError};
pub use geometry::Pose2;
pub use laser_scan::{BeamReading, LaserScan, ScanGeometry};
/// nalgebra, whose fixed-size types appear in this crate's API.
pub use nalgebra;
pub use time::Timestamp;
