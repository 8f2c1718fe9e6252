//! # contextslam-proofs
//!
//! Bounded proofs of the invariants of `contextslam-core`, in the style of the Kani harnesses
//! of Firecracker and s2n-quic: each `pub fn verify_*()` states, in its doc comment, the
//! invariant it checks (quoted from the core's doc comment), its domain and its label.
//!
//! * Under `cargo kani -p contextslam-proofs` every `verify_*` marked `#[kani::proof]` is
//!   checked by Kani for every value of its symbolic choices.
//! * Under `cargo test -p contextslam-proofs` every `verify_*` is run by the [`shim`]'s
//!   drivers: **exhaustive** ones enumerate every combination of their bounded choices (a proof
//!   for that finite domain), **sampled** ones run many seeded, edge-biased draws (a test).
//!
//! The crate is `no_std` so that the harness bodies cannot reach for `std` (Kani's bodies must
//! not need it); only the shim's driver, which Kani never compiles, uses `std`. The bodies use
//! fixed arrays, no heap, and loops with named bounds.
//!
//! | module | core module | harnesses |
//! | --- | --- | --- |
//! | [`weights`] | `weights` | normalisation of log-weights, `N_eff` |
//! | [`resampling`] | `resampling` | low-variance resampling |
//! | [`action_deliberation`] | `action_deliberation` | termination of the mission state machine |
//! | [`command_gate`] | `command_gate` | speed and acceleration limits, stops |
//! | [`grid_index`] | `occupancy_grid`, `planning_grid` | world point → cell, tile and slice indices |
//! | [`geometry`] | `geometry` | `wrap_angle` |
//! | [`tile_arena`] | `tile_arena` | the copy-on-write tile arena |
//! | [`blacklist`] | `frontier_detection` | the frontier `Blacklist<N>` |
//! | [`aisle_tracker`] | `aisle_detection` | the `AisleTracker<N>` |
//! | [`leg_clusters`] | `leg_detector` | beam clustering |

#![no_std]
#![forbid(unsafe_code)]

pub mod shim;

pub mod action_deliberation;
pub mod aisle_tracker;
pub mod blacklist;
pub mod command_gate;
pub mod geometry;
pub mod grid_index;
pub mod leg_clusters;
pub mod resampling;
pub mod tile_arena;
pub mod weights;
