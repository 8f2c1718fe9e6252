//! # contextslam-scenario
//!
//! One fixed, deterministic scenario through `contextslam-core`, written once and run on two
//! instruction sets: on the host by `tests/tests/firmware_scenario.rs` of the main workspace,
//! and on a Cortex-M4F under QEMU by `firmware/m4f`. Both print the same checksums when every
//! floating-point operation gives the same bits on both (`libm` is the point: DESIGN.md).
//!
//! Phases, each with its own checksum so that a mismatch points at it:
//!
//! | phase | what | hashed |
//! | --- | --- | --- |
//! | `inputs` | the world of [`world`]: ray-cast scans, noisy odometry, text observations | every range, odometry pose and measurement |
//! | `filter` | [`PARTICLES`] particles of contextSLAM over [`world::READINGS`] readings | every outcome, particle pose and weight after each reading; the counters, the best trajectory and landmarks at the end |
//! | `map` | the best particle's finest grid | every cell's log-odds after each update |
//! | `deliberation` | Action Deliberation on two scripted missions ([`missions`]) | every step's command, state, variant and counters |
//! | `gate` | the command gate on a scripted sequence ([`gate`]) | every output twist and its reasons |
//!
//! All memory is fixed: the bulk (map tiles, tile tables, free lists) in a [`ScenarioMemory`]
//! the caller provides (a `static` on the target), the rest as locals of [`run`] (their size is
//! [`STACK_BUFFER_BYTES`], part of the firmware's measured stack peak).

#![no_std]
#![forbid(unsafe_code)]

pub mod checksum;
pub mod gate;
pub mod missions;
pub mod text;
pub mod world;

use checksum::Fnv64;
use contextslam_core::action_deliberation::DeliberationError;
use contextslam_core::ancestry::AncestryNode;
use contextslam_core::command_gate::GateLimitsError;
use contextslam_core::config::{
    Capacities, ConfigError, GridConfig, OdometryLimits, TextParams, UpdatePolicy,
};
use contextslam_core::context_map::{InternedText, Landmark, TextObservation};
use contextslam_core::context_slam::{FilterStats, Particle};
use contextslam_core::laser_scan::ScanError;
use contextslam_core::motion_model::MotionNoise;
use contextslam_core::proposal::ProposalParams;
use contextslam_core::rng::SlamRng;
use contextslam_core::scan_matcher::{MatchPoint, MatcherParams};
use contextslam_core::tile_arena::{Tile, TileRef, UNKNOWN_TILE};
use contextslam_core::{
    BeamReading, ContextSlam, FilterBuffers, LaserScan, Outcome, Pose2, SlamConfig, SlamError,
};
use core::mem::size_of;
use text::{Line, Sink};
use world::{BEAMS, READINGS};

pub use gate::GateSummary;
pub use missions::MissionSummary;

/// Particles of the filter.
pub const PARTICLES: u16 = 8;
const N: usize = PARTICLES as usize;
const SLOTS: usize = N.saturating_mul(2);
/// Tiles of one particle's map pyramid: 8 × 8 m at 10 cm is 80 × 80 cells, 3 × 3 tiles of
/// 32 × 32; at 20 cm 2 × 2; at 40 cm 1. [`run`] checks this against the core's own count.
pub const TILES_PER_MAP: usize = 9 + 4 + 1;
/// Arena tiles: every particle's map unshared at once, plus the one a copy-on-write takes
/// before it releases the shared tile; the arena cannot run out.
pub const MAP_TILES: usize = N.saturating_mul(TILES_PER_MAP).saturating_add(1);
/// Trajectory nodes: one per particle per reading (a reading updates at most once) and the
/// root; the store cannot run out.
pub const TRAJECTORY_NODES: usize = N.saturating_mul(READINGS).saturating_add(1);
/// Landmarks each particle can hold (the scenario has four signs).
pub const LANDMARKS_PER_PARTICLE: u16 = 8;
/// Distinct strings (the scenario has three).
pub const TEXTS: u16 = 8;
const LANDMARKS: usize = SLOTS.saturating_mul(LANDMARKS_PER_PARTICLE as usize);
/// Text observations waiting for the next update; a skipped reading keeps its own, so at most
/// two readings' worth (four signs each) wait at once.
const MAX_PENDING: usize = 16;

/// The filter's configuration: the committed `config/contextslam.toml` (`[slam]`) with the
/// capacities shrunk for a microcontroller — [`PARTICLES`] particles, an 8 × 8 m map at 10 cm
/// (the committed 5 cm would need four times the tiles) — and the rest as committed. The host
/// test checks that only these fields differ.
#[must_use]
pub fn slam_config() -> SlamConfig {
    SlamConfig {
        particles: PARTICLES,
        resample_threshold: 0.5,
        weight_temperature: 0.01,
        update: UpdatePolicy {
            linear_m: 0.1,
            angular_rad: 0.05,
        },
        grid: GridConfig {
            resolution_m: 0.1,
            levels: 3,
            width_m: 8.0,
            height_m: 8.0,
            hit_log_odds: 0.9,
            miss_log_odds: -0.4,
            clamp_log_odds: 5.0,
            max_usable_range_m: 30.0,
            no_return_free_range_m: 0.0,
        },
        odometry: OdometryLimits {
            max_step_m: 0.5,
            max_step_rad: 0.5,
            max_speed_mps: 2.0,
            max_turn_rate_rps: 3.0,
        },
        motion: MotionNoise {
            alpha1: 0.01,
            alpha2: 0.005,
            alpha3: 0.01,
            alpha4: 0.001,
            min_sigma_xy: 0.005,
            min_sigma_theta: 0.003,
        },
        matcher: MatcherParams {
            max_iterations: 12,
            scan_weight: 30.0,
            text_weight: 1.0,
            min_known_fraction: 0.2,
            min_known_points: 20,
            max_correction_xy: 0.5,
            max_correction_theta: 0.4,
            search_sigmas: 3.0,
            search_min_xy_m: 0.4,
            search_min_theta_rad: 0.05,
            max_range_m: 20.0,
            max_incidence_rad: core::f32::consts::FRAC_PI_2,
        },
        proposal: ProposalParams {
            samples: 20,
            delta_sigmas: 2.0,
            max_delta_xy: 0.2,
            max_delta_theta: 0.1,
            min_sigma_xy: 0.0005,
            min_sigma_theta: 0.0002,
        },
        text: TextParams {
            association_gate: 9.21,
            min_landmark_sigma_m: 0.02,
        },
        capacity: Capacities {
            map_tiles: MAP_TILES as u32,
            trajectory_nodes: TRAJECTORY_NODES as u32,
            landmarks_per_particle: LANDMARKS_PER_PARTICLE,
            texts: TEXTS,
            beams: BEAMS as u16,
        },
    }
}

/// The bulk of the filter's memory: plain arrays of integers, so it is `const`-constructible
/// and a `static` of it lands in `.bss`. Its contents need not be reset between runs: the
/// arena and the trajectory store ignore what is there, and [`run`] clears the tile tables.
pub struct ScenarioMemory {
    tiles: [Tile; MAP_TILES],
    tile_refcounts: [u32; MAP_TILES],
    tile_free_list: [u32; MAP_TILES],
    tile_tables: [TileRef; SLOTS.saturating_mul(TILES_PER_MAP)],
    trajectory_free_list: [u32; TRAJECTORY_NODES],
}

impl Default for ScenarioMemory {
    fn default() -> Self {
        Self::new()
    }
}

impl ScenarioMemory {
    /// Zeroed memory.
    #[must_use]
    pub const fn new() -> Self {
        ScenarioMemory {
            tiles: [UNKNOWN_TILE; MAP_TILES],
            tile_refcounts: [0; MAP_TILES],
            tile_free_list: [0; MAP_TILES],
            tile_tables: [TileRef::NONE; SLOTS.saturating_mul(TILES_PER_MAP)],
            trajectory_free_list: [0; TRAJECTORY_NODES],
        }
    }
}

/// Bytes of [`ScenarioMemory`].
pub const MEMORY_BYTES: usize = size_of::<ScenarioMemory>();

/// Bytes of the filter buffers that [`run`] keeps as locals (particles, weights, landmarks,
/// strings, trajectory nodes, match points): included in the firmware's stack peak.
pub const STACK_BUFFER_BYTES: usize = size_of::<[Particle; SLOTS]>()
    + size_of::<[f32; N]>() * 2
    + size_of::<[u16; N]>()
    + size_of::<[Landmark; LANDMARKS]>()
    + size_of::<[InternedText; TEXTS as usize]>()
    + size_of::<[AncestryNode; TRAJECTORY_NODES]>()
    + size_of::<[MatchPoint; BEAMS]>();

/// Told when each `ContextSlam::process` call begins and ends, so the firmware can time the
/// filter updates; the host passes [`NoMeter`].
pub trait Meter {
    /// Right before `process`.
    fn begin(&mut self);
    /// Right after it; `updated` when it ran Algorithm 1 (an update, not a skip).
    fn end(&mut self, updated: bool);
}

/// A meter that measures nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoMeter;

impl Meter for NoMeter {
    fn begin(&mut self) {}
    fn end(&mut self, _updated: bool) {}
}

/// The seeds: of the world's noise, and of the filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Seeds {
    /// Laser, odometry and text noise.
    pub data: u64,
    /// The filter's ChaCha stream.
    pub filter: u64,
}

/// The scenario's seeds.
pub const SEEDS: Seeds = Seeds {
    data: 7,
    filter: 11,
};

/// Why the scenario could not run to its end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScenarioError {
    /// The filter's configuration is invalid.
    Config(ConfigError),
    /// A buffer constant disagrees with the core's `buffer_sizes` (names it).
    Memory(&'static str),
    /// A scan could not be built.
    Scan(ScanError),
    /// The filter stopped.
    Slam(SlamError),
    /// The state machine could not be built.
    Deliberation(DeliberationError),
    /// The gate could not be built.
    Gate(GateLimitsError),
}

/// The five phases' checksums and the total over them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Checksums {
    /// Phase `inputs`.
    pub inputs: u64,
    /// Phase `filter`.
    pub filter: u64,
    /// Phase `map`.
    pub map: u64,
    /// Phase `deliberation`.
    pub deliberation: u64,
    /// Phase `gate`.
    pub gate: u64,
    /// FNV-1a over the five, in this order.
    pub total: u64,
}

impl Checksums {
    /// Number of phases.
    pub const PHASES: usize = 5;
    /// Their names, in order.
    pub const PHASE_NAMES: [&'static str; Self::PHASES] =
        ["inputs", "filter", "map", "deliberation", "gate"];

    /// The phases' checksums, in the order of [`Checksums::PHASE_NAMES`].
    #[must_use]
    pub fn phases(&self) -> [u64; Self::PHASES] {
        [
            self.inputs,
            self.filter,
            self.map,
            self.deliberation,
            self.gate,
        ]
    }

    fn from_phases(p: [u64; Self::PHASES]) -> Self {
        let mut h = Fnv64::new();
        for v in p {
            h.u64(v);
        }
        let [inputs, filter, map, deliberation, gate] = p;
        Checksums {
            inputs,
            filter,
            map,
            deliberation,
            gate,
            total: h.value(),
        }
    }
}

/// One landmark of the best particle at the end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkSummary {
    /// Its string (one of [`world::SIGNS`]; `"?"` if the filter reported another).
    pub text: &'static str,
    /// Its mean (m).
    pub mean: [f32; 2],
    /// Measurements fused into it.
    pub observations: u32,
}

/// What the filter phase did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterSummary {
    /// Readings fed.
    pub readings: u32,
    /// Updates (Algorithm 1 runs).
    pub updates: u32,
    /// Updates after which `ContextSlam::is_valid` was false; 0 when the invariant held.
    pub invalid_after_update: u32,
    /// Text observations dropped because the pending buffer was full.
    pub text_dropped: u32,
    /// The best particle's pose after the last reading, and the true one.
    pub final_pose: Pose2,
    /// The true pose after the last reading.
    pub true_final_pose: Pose2,
    /// Position error of the best particle after the last update (m).
    pub final_error_m: f32,
    /// Largest position error of the best particle after any update (m).
    pub max_error_m: f32,
    /// Position error of dead reckoning (the odometry alone, from the true start) after the
    /// last reading (m): what the filter improves on.
    pub dead_reckoning_error_m: f32,
    /// Trajectory length of the best particle (nodes walked).
    pub trajectory_len: u32,
    /// The best particle's landmarks.
    pub landmarks: [LandmarkSummary; LANDMARKS_PER_PARTICLE as usize],
    /// How many of `landmarks` are used.
    pub landmark_count: u32,
    /// Map tiles: in use at the end, and at most.
    pub tiles: (u32, u32),
    /// Trajectory nodes: in use at the end, and at most.
    pub trajectory_nodes: (u32, u32),
    /// The filter's counters.
    pub stats: FilterStats,
}

impl FilterSummary {
    /// The best particle's landmarks.
    #[must_use]
    pub fn landmarks(&self) -> &[LandmarkSummary] {
        self.landmarks
            .get(..self.landmark_count as usize)
            .unwrap_or(&[])
    }
}

/// Everything the scenario computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Report {
    /// The checksums.
    pub checksums: Checksums,
    /// The filter phase.
    pub filter: FilterSummary,
    /// Missions A and B.
    pub missions: [MissionSummary; 2],
    /// The gate phase.
    pub gate: GateSummary,
}

fn u32_of(v: usize) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}

fn hash_pose(h: &mut Fnv64, p: &Pose2) {
    h.f32(p.x);
    h.f32(p.y);
    h.f32(p.theta);
}

fn hash_outcome(h: &mut Fnv64, o: &Outcome) {
    match *o {
        Outcome::Initialized => h.u8(0),
        Outcome::Skipped => h.u8(1),
        Outcome::OdometryJump => h.u8(2),
        Outcome::Updated { n_eff, resampled } => {
            h.u8(3);
            h.f32(n_eff);
            h.bool(resampled);
        }
    }
}

fn hash_stats(h: &mut Fnv64, s: &FilterStats) {
    for v in [
        s.readings,
        s.skipped,
        s.matcher_evaluations,
        s.sample_evaluations,
        s.match_failures,
        s.match_failures_overlap,
        s.match_failures_too_far,
        s.proposal_failures,
        s.non_finite_weights,
        s.beams_hit,
        s.beams_no_return,
        s.beams_invalid,
        s.beam_weights_clamped,
        s.beams_over_capacity,
        s.text_observations,
        s.text_invalid,
        s.text_too_long,
        s.text_interner_full,
        s.text_over_capacity,
        s.landmarks_updated,
        s.landmarks_created,
        s.landmarks_full,
        s.landmark_updates_rejected,
    ] {
        h.u64(v);
    }
    for v in [
        s.updates,
        s.odometry_jumps,
        s.invalid_odometry,
        s.weight_resets,
        s.resamples,
    ] {
        h.u32(v);
    }
    h.f64(s.proposal_sigma_x_sum);
    h.f64(s.proposal_sigma_theta_sum);
}

fn distance(a: &Pose2, b: &Pose2) -> f32 {
    libm::hypotf(a.x - b.x, a.y - b.y)
}

const NO_TEXT: TextObservation<'static> = TextObservation {
    text: "",
    measurement: contextslam_core::context_ekf::RangeBearing {
        range: 1.0,
        bearing: 0.0,
        sigma_range: 1.0,
        sigma_bearing: 1.0,
    },
    stamp: contextslam_core::Timestamp(0),
    odometry: Pose2::IDENTITY,
};

/// The hashes of the three filter-side phases.
struct FilterHashes {
    inputs: Fnv64,
    filter: Fnv64,
    map: Fnv64,
}

#[allow(clippy::too_many_lines)]
fn run_filter(
    memory: &mut ScenarioMemory,
    meter: &mut impl Meter,
    seeds: Seeds,
    h: &mut FilterHashes,
) -> Result<FilterSummary, ScenarioError> {
    let config = slam_config();
    let sizes = config.buffer_sizes().map_err(ScenarioError::Config)?;
    if sizes.tiles_per_map != TILES_PER_MAP {
        return Err(ScenarioError::Memory("TILES_PER_MAP"));
    }
    if sizes.tiles != MAP_TILES || sizes.trajectory_nodes != TRAJECTORY_NODES {
        return Err(ScenarioError::Memory("capacities"));
    }
    // A table left from an earlier run would name tiles of an arena that no longer has them.
    memory.tile_tables.fill(TileRef::NONE);
    let mut particles = [Particle::default(); SLOTS];
    let mut log_weights = [0.0f32; N];
    let mut weights = [0.0f32; N];
    let mut resample_indices = [0u16; N];
    let mut landmarks = [Landmark::default(); LANDMARKS];
    let mut texts = [InternedText::default(); TEXTS as usize];
    let mut nodes = [AncestryNode::default(); TRAJECTORY_NODES];
    let mut points = [MatchPoint::default(); BEAMS];
    let buffers = FilterBuffers {
        tiles: &mut memory.tiles,
        tile_refcounts: &mut memory.tile_refcounts,
        tile_free_list: &mut memory.tile_free_list,
        tile_tables: &mut memory.tile_tables,
        particles: &mut particles,
        log_weights: &mut log_weights,
        weights: &mut weights,
        resample_indices: &mut resample_indices,
        landmarks: &mut landmarks,
        texts: &mut texts,
        trajectory_nodes: &mut nodes,
        trajectory_free_list: &mut memory.trajectory_free_list,
        match_points: &mut points,
    };
    // The map frame is the world frame: the filter starts at the true start pose.
    let mut truth = Pose2::IDENTITY;
    let mut filter =
        ContextSlam::new(config, buffers, truth, seeds.filter).map_err(ScenarioError::Slam)?;
    let mut rng = SlamRng::from_seed(seeds.data);
    let geometry = world::laser();
    let mut odometry = world::ODOMETRY_START;
    let mut readings = [BeamReading::NoReturn; BEAMS];
    let mut pending = [NO_TEXT; MAX_PENDING];
    let mut n_pending = 0usize;
    let mut s = FilterSummary {
        readings: 0,
        updates: 0,
        invalid_after_update: 0,
        text_dropped: 0,
        final_pose: truth,
        true_final_pose: truth,
        final_error_m: 0.0,
        max_error_m: 0.0,
        dead_reckoning_error_m: 0.0,
        trajectory_len: 0,
        landmarks: [LandmarkSummary {
            text: "?",
            mean: [0.0; 2],
            observations: 0,
        }; LANDMARKS_PER_PARTICLE as usize],
        landmark_count: 0,
        tiles: (0, 0),
        trajectory_nodes: (0, 0),
        stats: FilterStats::default(),
    };
    // Bound: READINGS readings.
    for i in 0..READINGS {
        if let Some(k) = i.checked_sub(1) {
            let step = world::true_step(k);
            truth = truth.compose(&step);
            odometry = odometry.compose(&world::odometry_step(&step, &mut rng));
        }
        world::scan_readings(&truth, &geometry, &mut rng, &mut readings);
        let stamp = world::stamp(i);
        let scan = LaserScan::<BEAMS>::new(stamp, geometry, &readings, None)
            .map_err(ScenarioError::Scan)?;
        hash_pose(&mut h.inputs, &odometry);
        for r in &readings {
            match *r {
                BeamReading::Range(v) => h.inputs.f32(v),
                BeamReading::NoReturn => h.inputs.u32(u32::MAX),
            }
        }
        // Observations wait for the next update (a skip does not use them), each with the
        // stamp and odometry of its own capture.
        for (j, sign) in world::SIGNS.iter().enumerate() {
            let Some(z) = world::see(&truth, sign, &mut rng) else {
                continue;
            };
            h.inputs.usize(j);
            h.inputs.f32(z.range);
            h.inputs.f32(z.bearing);
            match pending.get_mut(n_pending) {
                Some(slot) => {
                    *slot = TextObservation {
                        text: sign.text,
                        measurement: z,
                        stamp,
                        odometry,
                    };
                    n_pending = n_pending.saturating_add(1);
                }
                None => s.text_dropped = s.text_dropped.saturating_add(1),
            }
        }
        let texts_now = pending.get(..n_pending).unwrap_or(&[]);
        meter.begin();
        let outcome = filter.process(&scan, odometry, texts_now);
        meter.end(matches!(outcome, Ok(Outcome::Updated { .. })));
        let outcome = outcome.map_err(ScenarioError::Slam)?;
        s.readings = s.readings.saturating_add(1);
        hash_outcome(&mut h.filter, &outcome);
        for k in 0..filter.particle_count() {
            if let Some(p) = filter.particle(k) {
                hash_pose(&mut h.filter, &p.pose);
            }
            h.filter.f32(filter.weight(k).unwrap_or(f32::NAN));
        }
        if let Outcome::Updated { .. } = outcome {
            n_pending = 0;
            s.updates = s.updates.saturating_add(1);
            if !filter.is_valid() || filter.particle_count() != N {
                s.invalid_after_update = s.invalid_after_update.saturating_add(1);
            }
            let best = filter.best_particle();
            h.map.usize(best);
            if let Some(grid) = filter.grid(best) {
                let layout = *grid.layout();
                // Bound: 80 × 80 cells.
                for cy in 0..layout.cells_y() {
                    for cx in 0..layout.cells_x() {
                        h.map.bytes(&grid.log_odds(cx, cy).to_le_bytes());
                    }
                }
            }
            if let Some(p) = filter.particle(best) {
                let e = distance(&p.pose, &truth);
                s.final_error_m = e;
                s.max_error_m = s.max_error_m.max(e);
            }
        }
    }
    let best = filter.best_particle();
    if let Some(p) = filter.particle(best) {
        s.final_pose = p.pose;
    }
    s.true_final_pose = truth;
    // The map frame starts at the true start (the identity), the odometry frame elsewhere.
    let dead_reckoning = world::ODOMETRY_START.between(&odometry);
    s.dead_reckoning_error_m = distance(&dead_reckoning, &truth);
    let walked = filter.walk_trajectory(best, |update, pose| {
        h.filter.u32(update);
        hash_pose(&mut h.filter, &pose);
    });
    s.trajectory_len = u32_of(walked);
    for (l, slot) in filter.landmarks(best).iter().zip(s.landmarks.iter_mut()) {
        let text = filter.text(l.text).unwrap_or("?");
        let mean = l.ekf.mean();
        let cov = l.ekf.covariance();
        h.filter.bytes(text.as_bytes());
        h.filter.f32(mean[0]);
        h.filter.f32(mean[1]);
        h.filter.f32(cov.m11);
        h.filter.f32(cov.m12);
        h.filter.f32(cov.m22);
        h.filter.u32(l.observations);
        *slot = LandmarkSummary {
            text: world::SIGNS
                .iter()
                .find(|sg| sg.text == text)
                .map_or("?", |sg| sg.text),
            mean,
            observations: l.observations,
        };
        s.landmark_count = s.landmark_count.saturating_add(1);
    }
    let (tiles_now, tiles_peak) = filter.tiles_in_use();
    let (nodes_now, nodes_peak) = filter.trajectory_nodes_in_use();
    s.tiles = (u32_of(tiles_now), u32_of(tiles_peak));
    s.trajectory_nodes = (u32_of(nodes_now), u32_of(nodes_peak));
    for v in [tiles_now, tiles_peak, nodes_now, nodes_peak] {
        h.filter.usize(v);
    }
    s.stats = *filter.stats();
    hash_stats(&mut h.filter, &s.stats);
    Ok(s)
}

/// Runs the scenario with [`SEEDS`].
pub fn run(memory: &mut ScenarioMemory, meter: &mut impl Meter) -> Result<Report, ScenarioError> {
    run_seeded(memory, meter, SEEDS)
}

/// Runs the scenario with other seeds (the host test uses this to show that the checksums
/// follow the computation).
pub fn run_seeded(
    memory: &mut ScenarioMemory,
    meter: &mut impl Meter,
    seeds: Seeds,
) -> Result<Report, ScenarioError> {
    let mut h = FilterHashes {
        inputs: Fnv64::new(),
        filter: Fnv64::new(),
        map: Fnv64::new(),
    };
    let filter = run_filter(memory, meter, seeds, &mut h)?;
    let mut hd = Fnv64::new();
    let missions = missions::run(&mut hd)?;
    let mut hg = Fnv64::new();
    let gate = gate::run(&mut hg)?;
    Ok(Report {
        checksums: Checksums::from_phases([
            h.inputs.value(),
            h.filter.value(),
            h.map.value(),
            hd.value(),
            hg.value(),
        ]),
        filter,
        missions,
        gate,
    })
}

impl Report {
    /// Writes the report as lines: `phase <name> <hex>` for each phase, `checksum <hex>`,
    /// then a summary of each phase. The firmware prints exactly these lines; the host test
    /// reads the checksums back with [`text::parse_checksums`].
    pub fn render(&self, sink: &mut impl Sink) {
        for (name, v) in Checksums::PHASE_NAMES.iter().zip(self.checksums.phases()) {
            Line::new().str("phase").word(name).hex64(v).emit(sink);
        }
        Line::new()
            .str("checksum")
            .hex64(self.checksums.total)
            .emit(sink);
        let f = &self.filter;
        Line::new()
            .str("filter readings")
            .dec(f.readings.into())
            .word("updates")
            .dec(f.updates.into())
            .word("resamples")
            .dec(f.stats.resamples.into())
            .word("invalid")
            .dec(f.invalid_after_update.into())
            .word("match_failures")
            .dec(f.stats.match_failures)
            .word("landmarks")
            .dec(f.landmark_count.into())
            .word("tiles_peak")
            .dec(f.tiles.1.into())
            .word("nodes_peak")
            .dec(f.trajectory_nodes.1.into())
            .emit(sink);
        Line::new()
            .str("filter matcher_evals")
            .dec(f.stats.matcher_evaluations)
            .word("sample_evals")
            .dec(f.stats.sample_evaluations)
            .word("beams_hit")
            .dec(f.stats.beams_hit)
            .emit(sink);
        Line::new()
            .str("filter final_error_m")
            .fixed(f.final_error_m, 4)
            .word("max_error_m")
            .fixed(f.max_error_m, 4)
            .word("dead_reckoning_m")
            .fixed(f.dead_reckoning_error_m, 4)
            .word("pose")
            .fixed(f.final_pose.x, 4)
            .fixed(f.final_pose.y, 4)
            .fixed(f.final_pose.theta, 4)
            .word("truth")
            .fixed(f.true_final_pose.x, 4)
            .fixed(f.true_final_pose.y, 4)
            .fixed(f.true_final_pose.theta, 4)
            .emit(sink);
        for (name, m) in ["A", "B"].iter().zip(self.missions.iter()) {
            let (outcome, home) = match m.final_state {
                contextslam_core::action_deliberation::State::Done {
                    outcome,
                    returned_home,
                } => (Some(outcome), returned_home),
                _ => (None, false),
            };
            Line::new()
                .str("mission")
                .word(name)
                .word("steps")
                .dec(m.steps.into())
                .word("changes")
                .dec(m.changes.into())
                .word("bound")
                .dec(m.initial_bound.into())
                .word("violations")
                .dec(m.violations.into())
                .word("outcome")
                .word(missions::outcome_name(outcome))
                .word("home")
                .dec(u64::from(home))
                .emit(sink);
        }
        let g = &self.gate;
        Line::new()
            .str("gate steps")
            .dec(g.steps.into())
            .word("stops")
            .dec(g.stops.into())
            .word("violations")
            .dec(g.violations.into())
            .word("max_linear")
            .fixed(g.max_abs_linear, 4)
            .word("max_angular")
            .fixed(g.max_abs_angular, 4)
            .emit(sink);
    }
}
