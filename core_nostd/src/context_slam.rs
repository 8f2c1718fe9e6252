//! contextSLAM (§3.4, Algorithm 1): the Rao-Blackwellized particle filter whose particles each
//! carry a pose, a log-weight, an occupancy grid and a set of context EKFs.
//!
//! One call of [`ContextSlam::process`] per laser reading. When the odometry has moved past the
//! update policy's gates, every particle goes through Algorithm 1:
//!
//! 1. motion model `x_t⁺ = x_{t−1} ⊕ y_{t−1}`;
//! 2. mode search `x_t*` (Eq. 8) on its own grid, text landmarks in the objective;
//! 3. `n_s` samples within `δ` of the mode, the Gaussian proposal of their weighted likelihoods,
//!    `x_t ~ N(μ_t, Σ_t)` and `W_t = W_{t−1} · n_μ` (Eq. 10), in log space;
//!    — or, when the mode search fails, `x_t ~ Pr(x_t | x_{t−1}, y_{t−1})` and
//!    `W_t = W_{t−1} · Pr(z_t | M, x_t) · Pr(o_t | K, x_t)` (DESIGN.md errata);
//! 4. `integrateScan` and `integrateText` at `x_t`;
//!
//! then the weights are normalised, `N_eff` computed, and low-variance resampling runs when
//! `N_eff < T`. All storage is caller-provided ([`FilterBuffers`]); nothing is allocated.

use crate::ancestry::{Ancestry, AncestryError, AncestryNode, NodeId};
use crate::config::{ConfigError, SlamConfig};
use crate::context_ekf::{ContextEkf, RangeBearing};
use crate::context_map::{
    self, Association, InternedText, Landmark, TextError, TextId, TextInterner, TextObservation,
    TextOutcome,
};
use crate::geometry::Pose2;
use crate::laser_scan::{BeamClass, LaserScan};
use crate::motion_model::MotionNoise;
use crate::occupancy_grid::{
    GridError, GridLayout, GridReader, GridUpdateParams, ProbabilityLut, PyramidLayout,
    integrate_scan_pyramid, pyramid_readers,
};
use crate::proposal::{
    GaussianProposal, MAX_PROPOSAL_SAMPLES, SampleRegion, log_mean_exp, sample_offsets,
};
use crate::resampling::low_variance;
use crate::rng::SlamRng;
use crate::scan_matcher::{MatchFailure, MatchPoint, MotionPrior, Objective, TextTerm};
use crate::tile_arena::{ArenaError, Tile, TileArena, TileRef};
use crate::time::Timestamp;
use crate::weights::normalize;

/// Text observations used per update; more are dropped and counted.
pub const MAX_TEXT_PER_UPDATE: usize = 32;

/// One particle `Φ^{(i)}`: its pose, its trajectory leaf and how many landmarks it has. Its
/// grid and landmark set live in the filter's buffers at the particle's slot.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Particle {
    /// Current pose `x_t^{(i)}`.
    pub pose: Pose2,
    leaf: NodeId,
    landmarks: u16,
}

/// The storage of a filter, provided by the caller (heap on a computer, statics on a
/// microcontroller). [`SlamConfig::buffer_sizes`] gives every length.
pub struct FilterBuffers<'a> {
    /// Arena tiles (`tiles`).
    pub tiles: &'a mut [Tile],
    /// Tile reference counts (`tiles`).
    pub tile_refcounts: &'a mut [u32],
    /// Tile free list (`tiles`).
    pub tile_free_list: &'a mut [u32],
    /// Tile tables (`particle_slots × tiles_per_map`).
    pub tile_tables: &'a mut [TileRef],
    /// Particles (`particle_slots`).
    pub particles: &'a mut [Particle],
    /// Log-weights (`particle_slots / 2`).
    pub log_weights: &'a mut [f32],
    /// Normalised weights (`particle_slots / 2`).
    pub weights: &'a mut [f32],
    /// Resampling indices (`particle_slots / 2`).
    pub resample_indices: &'a mut [u16],
    /// Landmark sets (`landmarks`).
    pub landmarks: &'a mut [Landmark],
    /// Interned strings (`texts`).
    pub texts: &'a mut [InternedText],
    /// Trajectory nodes (`trajectory_nodes`).
    pub trajectory_nodes: &'a mut [AncestryNode],
    /// Trajectory free list (`trajectory_nodes`).
    pub trajectory_free_list: &'a mut [u32],
    /// Matchable beam endpoints of the current scan (`beams`).
    pub match_points: &'a mut [MatchPoint],
}

/// Landmarks beyond a particle's capacity that [`ContextSlam::start_from_map`] still reads
/// (to count them) before it stops reading.
pub const MAX_PRIOR_DROPS: usize = 1024;

/// One landmark of a saved map, for [`ContextSlam::start_from_map`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PriorLandmark<'s> {
    /// The string.
    pub text: &'s str,
    /// Where it is.
    pub ekf: ContextEkf,
    /// Measurements fused into it (≥ 1, or the landmark is dropped).
    pub observations: u32,
}

/// What [`ContextSlam::revise_landmarks`] does with one landmark.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LandmarkFate {
    /// Left as it is.
    Keep,
    /// Its covariance multiplied by the factor: less trusted.
    Inflate(f32),
    /// Dropped from the set.
    Remove,
}

/// Errors of the filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SlamError {
    /// The configuration is invalid (names the field).
    Config(ConfigError),
    /// A buffer has the wrong length (names which).
    BufferSize(&'static str),
    /// The initial pose or an odometry pose is not finite. Nothing changed.
    InvalidOdometry,
    /// The map outgrew its extent or the tile arena (names what it needs).
    Map(GridError),
    /// The trajectory store is full.
    Trajectory(AncestryError),
    /// An earlier error left the filter unable to continue; it keeps reporting it.
    Stopped,
    /// A saved map could not be started from (names what is wrong). Nothing was kept: the
    /// filter starts from its first scan as usual.
    PriorMap(&'static str),
}

impl From<GridError> for SlamError {
    fn from(e: GridError) -> Self {
        SlamError::Map(e)
    }
}

impl From<ArenaError> for SlamError {
    fn from(e: ArenaError) -> Self {
        SlamError::Map(GridError::Arena(e))
    }
}

impl From<AncestryError> for SlamError {
    fn from(e: AncestryError) -> Self {
        SlamError::Trajectory(e)
    }
}

/// What one [`ContextSlam::process`] call did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    /// The first reading: the map was started at the initial pose. Text observations were not
    /// used: pass them again with the next reading.
    Initialized,
    /// The odometry had not moved past the gates; nothing changed. Text observations were not
    /// used: pass them again with the next reading.
    Skipped,
    /// The odometry step was larger than the configured limit: it was not applied as motion
    /// (the reference was moved), counted in [`FilterStats::odometry_jumps`]. Text observations
    /// were not used.
    OdometryJump,
    /// Algorithm 1 ran.
    Updated {
        /// `N_eff` after the update.
        n_eff: f32,
        /// Whether resampling ran.
        resampled: bool,
    },
}

/// Counters of everything the filter refused, dropped, clamped or fell back on.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct FilterStats {
    /// Readings passed to `process`.
    pub readings: u64,
    /// Filter updates (Algorithm 1 runs).
    pub updates: u32,
    /// Readings skipped by the update gates.
    pub skipped: u64,
    /// Odometry steps over the limit, not applied.
    pub odometry_jumps: u32,
    /// Odometry poses rejected as non-finite.
    pub invalid_odometry: u32,
    /// Objective evaluations of the mode search (one pass over the beams each).
    pub matcher_evaluations: u64,
    /// Likelihood evaluations of proposal samples (one pass over the beams each).
    pub sample_evaluations: u64,
    /// Sum over proposals of the standard deviation of `Σ_t` in x (m), for its mean.
    pub proposal_sigma_x_sum: f64,
    /// Sum over proposals of the standard deviation of `Σ_t` in θ (rad).
    pub proposal_sigma_theta_sum: f64,
    /// Particle updates whose mode search failed (motion-model fall-back).
    pub match_failures: u64,
    /// … of which: too few beams on known map.
    pub match_failures_overlap: u64,
    /// … of which: the mode was further from `x_t⁺` than allowed.
    pub match_failures_too_far: u64,
    /// Particle updates whose proposal could not be fitted (motion-model fall-back).
    pub proposal_failures: u64,
    /// Log-weights found non-finite at normalisation (weight 0).
    pub non_finite_weights: u64,
    /// Normalisations where every weight was non-finite (reset to uniform).
    pub weight_resets: u32,
    /// Resampling runs.
    pub resamples: u32,
    /// Beams with a hit, over all readings.
    pub beams_hit: u64,
    /// No-return beams, over all readings.
    pub beams_no_return: u64,
    /// Invalid beams (NaN, infinite, negative, out of range), over all readings; never used.
    pub beams_invalid: u64,
    /// Beam weights clamped into [0, 1].
    pub beam_weights_clamped: u64,
    /// Matchable beams beyond the scan buffer's capacity, not used for matching.
    pub beams_over_capacity: u64,
    /// Text observations offered in updates.
    pub text_observations: u64,
    /// Text observations with an invalid measurement or odometry, or an empty string.
    pub text_invalid: u64,
    /// Strings longer than `TEXT_MAX_BYTES`, dropped.
    pub text_too_long: u64,
    /// Strings dropped because the interner was full.
    pub text_interner_full: u64,
    /// Text observations beyond `MAX_TEXT_PER_UPDATE` in one update, dropped.
    pub text_over_capacity: u64,
    /// Landmark corrections.
    pub landmarks_updated: u64,
    /// Landmarks created.
    pub landmarks_created: u64,
    /// Observations dropped because a particle's landmark set was full.
    pub landmarks_full: u64,
    /// EKF updates refused as degenerate.
    pub landmark_updates_rejected: u64,
}

/// What every particle's step of one update shares: the map layout, the scan and its prepared
/// points, the odometry increment, the prepared text observations and the update's index.
#[derive(Clone, Copy)]
struct UpdateInputs<'s, const N: usize> {
    layout: &'s PyramidLayout,
    scan: &'s LaserScan<N>,
    u: &'s Pose2,
    n_points: usize,
    prepared: &'s [PreparedText],
    update_index: u32,
}

#[derive(Clone, Copy)]
struct PreparedText {
    id: TextId,
    z: RangeBearing,
    delta: Pose2,
}

/// The contextSLAM filter.
///
/// Invariant: exactly `N` particles are live, in bank `bank`; each live particle's tile table
/// references only live tiles and its leaf is a live trajectory node; the log-weights are
/// normalised after every update. [`ContextSlam::is_valid`] checks the parts that can be
/// checked from outside.
pub struct ContextSlam<'a> {
    config: SlamConfig,
    grid_params: GridUpdateParams,
    layout: Option<PyramidLayout>,
    lut: ProbabilityLut,
    arena: TileArena<'a>,
    tables: &'a mut [TileRef],
    particles: &'a mut [Particle],
    log_weights: &'a mut [f32],
    weights: &'a mut [f32],
    resample_indices: &'a mut [u16],
    landmarks: &'a mut [Landmark],
    texts: TextInterner<'a>,
    ancestry: Ancestry<'a>,
    points: &'a mut [MatchPoint],
    n: usize,
    tiles_per_map: usize,
    landmarks_per_particle: usize,
    bank: usize,
    rng: SlamRng,
    initial_pose: Pose2,
    /// The centre the map pyramid was laid out on (the first visit's start; a saved map's).
    center: [f32; 2],
    odom_last: Option<Pose2>,
    stamp_last: Timestamp,
    odom_at_update: Pose2,
    stopped: bool,
    last_n_eff: f32,
    stats: FilterStats,
}

fn len_ok(actual: usize, expected: usize, name: &'static str) -> Result<(), SlamError> {
    if actual == expected {
        Ok(())
    } else {
        Err(SlamError::BufferSize(name))
    }
}

impl<'a> ContextSlam<'a> {
    /// A filter over `buffers`, starting at `initial_pose` (the map frame's pose of the robot
    /// at the first reading), its randomness fixed by `seed`.
    pub fn new(
        config: SlamConfig,
        buffers: FilterBuffers<'a>,
        initial_pose: Pose2,
        seed: u64,
    ) -> Result<Self, SlamError> {
        let sizes = config.buffer_sizes().map_err(SlamError::Config)?;
        if !initial_pose.is_valid() {
            return Err(SlamError::InvalidOdometry);
        }
        let n = usize::from(config.particles);
        len_ok(buffers.tiles.len(), sizes.tiles, "tiles")?;
        len_ok(
            buffers.tile_tables.len(),
            sizes.particle_slots.saturating_mul(sizes.tiles_per_map),
            "tile_tables",
        )?;
        len_ok(buffers.particles.len(), sizes.particle_slots, "particles")?;
        len_ok(buffers.log_weights.len(), n, "log_weights")?;
        len_ok(buffers.weights.len(), n, "weights")?;
        len_ok(buffers.resample_indices.len(), n, "resample_indices")?;
        len_ok(buffers.landmarks.len(), sizes.landmarks, "landmarks")?;
        len_ok(buffers.texts.len(), sizes.texts, "texts")?;
        len_ok(
            buffers.trajectory_nodes.len(),
            sizes.trajectory_nodes,
            "trajectory_nodes",
        )?;
        len_ok(buffers.match_points.len(), sizes.beams, "match_points")?;
        let arena = TileArena::new(
            buffers.tiles,
            buffers.tile_refcounts,
            buffers.tile_free_list,
        )
        .map_err(|_| SlamError::BufferSize("tile_refcounts / tile_free_list"))?;
        let ancestry = Ancestry::new(buffers.trajectory_nodes, buffers.trajectory_free_list)
            .map_err(|_| SlamError::BufferSize("trajectory_free_list"))?;
        Ok(ContextSlam {
            config,
            grid_params: config.grid_update_params(),
            layout: None,
            lut: ProbabilityLut::new(),
            arena,
            tables: buffers.tile_tables,
            particles: buffers.particles,
            log_weights: buffers.log_weights,
            weights: buffers.weights,
            resample_indices: buffers.resample_indices,
            landmarks: buffers.landmarks,
            texts: TextInterner::new(buffers.texts),
            ancestry,
            points: buffers.match_points,
            n,
            tiles_per_map: sizes.tiles_per_map,
            landmarks_per_particle: usize::from(config.capacity.landmarks_per_particle),
            bank: 0,
            rng: SlamRng::from_seed(seed),
            initial_pose,
            center: [initial_pose.x, initial_pose.y],
            odom_last: None,
            stamp_last: Timestamp(0),
            odom_at_update: Pose2::IDENTITY,
            stopped: false,
            last_n_eff: n as f32,
            stats: FilterStats::default(),
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &SlamConfig {
        &self.config
    }

    /// Counters.
    #[must_use]
    pub fn stats(&self) -> &FilterStats {
        &self.stats
    }

    /// Number of particles `N`.
    #[must_use]
    pub fn particle_count(&self) -> usize {
        self.n
    }

    /// `N_eff` after the last update.
    #[must_use]
    pub fn n_eff(&self) -> f32 {
        self.last_n_eff
    }

    /// The finest grid's layout, once the first reading has started the map.
    #[must_use]
    pub fn layout(&self) -> Option<&GridLayout> {
        self.layout.as_ref().and_then(|p| p.layout(0))
    }

    /// Map tiles in use now, and at most so far.
    #[must_use]
    pub fn tiles_in_use(&self) -> (usize, usize) {
        (self.arena.live(), self.arena.peak_live())
    }

    /// Trajectory nodes in use now, and at most so far.
    #[must_use]
    pub fn trajectory_nodes_in_use(&self) -> (usize, usize) {
        (self.ancestry.live(), self.ancestry.peak_live())
    }

    fn slot(&self, k: usize) -> usize {
        // bank ∈ {0, 1} and k < n, so the slot is < 2n.
        self.bank.saturating_mul(self.n).saturating_add(k)
    }

    /// Particle `k` (`k < N`).
    #[must_use]
    pub fn particle(&self, k: usize) -> Option<&Particle> {
        if k >= self.n {
            return None;
        }
        self.particles.get(self.slot(k))
    }

    /// Normalised weight of particle `k`.
    #[must_use]
    pub fn weight(&self, k: usize) -> Option<f32> {
        self.weights.get(k).copied()
    }

    /// The particle of largest weight (the first of equals): the filter's estimate.
    #[must_use]
    pub fn best_particle(&self) -> usize {
        let mut best = 0usize;
        let mut best_w = f32::NEG_INFINITY;
        for (k, &lw) in self.log_weights.iter().enumerate() {
            if lw > best_w {
                best_w = lw;
                best = k;
            }
        }
        best
    }

    /// Calls `visit(update, pose)` along particle `k`'s whole trajectory, newest first.
    pub fn walk_trajectory(&self, k: usize, visit: impl FnMut(u32, Pose2)) -> usize {
        match self.particle(k) {
            Some(p) if self.layout.is_some() => self.ancestry.walk(p.leaf, visit),
            _ => 0,
        }
    }

    fn table_range(&self, slot: usize) -> core::ops::Range<usize> {
        let start = slot.saturating_mul(self.tiles_per_map);
        start..start.saturating_add(self.tiles_per_map)
    }

    fn landmark_range(&self, slot: usize) -> core::ops::Range<usize> {
        let start = slot.saturating_mul(self.landmarks_per_particle);
        start..start.saturating_add(self.landmarks_per_particle)
    }

    /// A read-only view of particle `k`'s finest grid (once the map has started).
    #[must_use]
    pub fn grid(&self, k: usize) -> Option<GridReader<'_, 'a>> {
        let pyramid = self.layout.as_ref()?;
        if k >= self.n {
            return None;
        }
        let table = self.tables.get(self.table_range(self.slot(k)))?;
        pyramid_readers(pyramid, &self.arena, table, &self.lut)
            .into_iter()
            .next()
            .flatten()
    }

    /// Particle `k`'s landmarks.
    #[must_use]
    pub fn landmarks(&self, k: usize) -> &[Landmark] {
        let Some(p) = self.particle(k) else {
            return &[];
        };
        let r = self.landmark_range(self.slot(k));
        let live = r.start..r.start.saturating_add(usize::from(p.landmarks)).min(r.end);
        self.landmarks.get(live).unwrap_or(&[])
    }

    /// The string of a landmark's id.
    #[must_use]
    pub fn text(&self, id: TextId) -> Option<&str> {
        self.texts.get(id)
    }

    /// Checks the invariant: arena and trajectory store consistent, weights normalised,
    /// particles' poses valid.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        if !(self.arena.is_valid() && self.ancestry.is_valid() && self.texts.is_valid()) {
            return false;
        }
        if self.layout.is_none() {
            return true;
        }
        let sum: f32 = self.weights.iter().sum();
        let eps = self.n as f32 * 2.4e-7 + 1e-5;
        let weights_ok = self.weights.iter().all(|w| w.is_finite() && *w >= 0.0)
            && libm::fabsf(sum - 1.0) <= eps;
        let poses_ok = (0..self.n).all(|k| self.particle(k).is_some_and(|p| p.pose.is_valid()));
        let landmarks_ok = (0..self.n).all(|k| self.landmarks(k).iter().all(Landmark::is_valid));
        weights_ok && poses_ok && landmarks_ok
    }

    /// Feeds one laser reading with the odometry pose at its time and any text observations
    /// since the last update. See [`Outcome`] for what happens; after an `Err` other than
    /// `InvalidOdometry` the filter stops and keeps returning [`SlamError::Stopped`].
    pub fn process<const N: usize>(
        &mut self,
        scan: &LaserScan<N>,
        odometry: Pose2,
        texts: &[TextObservation<'_>],
    ) -> Result<Outcome, SlamError> {
        if self.stopped {
            return Err(SlamError::Stopped);
        }
        self.stats.readings = self.stats.readings.saturating_add(1);
        if !odometry.is_valid() {
            self.stats.invalid_odometry = self.stats.invalid_odometry.saturating_add(1);
            return Err(SlamError::InvalidOdometry);
        }
        self.count_beams(scan);
        let result = self.process_inner(scan, odometry, texts);
        if let Err(e) = result
            && e != SlamError::InvalidOdometry
        {
            self.stopped = true;
        }
        result
    }

    fn process_inner<const N: usize>(
        &mut self,
        scan: &LaserScan<N>,
        odometry: Pose2,
        texts: &[TextObservation<'_>],
    ) -> Result<Outcome, SlamError> {
        let Some(last) = self.odom_last else {
            // Started from a saved map: the first reading only fixes the odometry reference;
            // its scan is matched against that map from the first update on.
            if self.layout.is_none() {
                self.initialize(scan)?;
            }
            self.odom_last = Some(odometry);
            self.stamp_last = scan.stamp();
            self.odom_at_update = odometry;
            return Ok(Outcome::Initialized);
        };
        let step = last.between(&odometry);
        // Time between the readings; logs may run backwards, so its magnitude.
        let dt = libm::fabsf(scan.stamp().seconds_since(self.stamp_last));
        self.stamp_last = scan.stamp();
        let lim = &self.config.odometry;
        if step.translation_norm() > lim.max_step_m + lim.max_speed_mps * dt
            || libm::fabsf(step.theta) > lim.max_step_rad + lim.max_turn_rate_rps * dt
        {
            // Keep the motion since the last update, drop the jump.
            let since = self.odom_at_update.between(&last);
            self.odom_at_update = odometry.compose(&since.inverse());
            self.odom_last = Some(odometry);
            self.stats.odometry_jumps = self.stats.odometry_jumps.saturating_add(1);
            return Ok(Outcome::OdometryJump);
        }
        self.odom_last = Some(odometry);
        let u = self.odom_at_update.between(&odometry);
        let gate = &self.config.update;
        let moved = u.translation_norm() >= gate.linear_m && u.translation_norm() > 0.0;
        let turned = libm::fabsf(u.theta) >= gate.angular_rad && u.theta != 0.0;
        if !(moved || turned) {
            self.stats.skipped = self.stats.skipped.saturating_add(1);
            return Ok(Outcome::Skipped);
        }
        let outcome = self.update(scan, &u, odometry, texts)?;
        self.odom_at_update = odometry;
        Ok(outcome)
    }

    /// Starts every particle at the initial pose with a map of the first scan (integrated once
    /// and shared by all particles' tables).
    fn initialize<const N: usize>(&mut self, scan: &LaserScan<N>) -> Result<(), SlamError> {
        let layout = self
            .config
            .pyramid([self.initial_pose.x, self.initial_pose.y])?;
        let first = self.table_range(0);
        let table0 = self
            .tables
            .get_mut(first.clone())
            .ok_or(SlamError::BufferSize("tile_tables"))?;
        integrate_scan_pyramid(
            &layout,
            &mut self.arena,
            table0,
            &self.initial_pose,
            scan,
            &self.grid_params,
        )?;
        self.share_first_map()?;
        self.layout = Some(layout);
        Ok(())
    }

    /// Starts every particle at the initial pose in a saved map (the second visit) instead of
    /// a map of the first scan: the grid pyramid laid out on `center` (the saved map's), the
    /// given tiles `(index in the pyramid's tile table, cells)` written into one table that all
    /// particles share copy-on-write, and the given landmarks in every particle's set. Cells
    /// are saturated into the grid's log-odds limits. Returns how many landmarks were dropped
    /// (invalid EKF, no observation, an empty or over-long string, a full set or interner).
    ///
    /// Must be called before the first reading. On `Err` the filter holds no map and starts
    /// from its first scan as usual (strings already interned stay in the interner, unused).
    ///
    /// Bounded: at most `tiles_per_map` tiles and `landmarks_per_particle` landmarks are taken
    /// from the iterators (more tiles is an error; more landmarks are dropped and counted).
    pub fn start_from_map<'t, 's>(
        &mut self,
        center: [f32; 2],
        tiles: impl IntoIterator<Item = (usize, &'t Tile)>,
        landmarks: impl IntoIterator<Item = PriorLandmark<'s>>,
    ) -> Result<usize, SlamError> {
        if self.layout.is_some() || self.odom_last.is_some() {
            return Err(SlamError::PriorMap("the filter has already started"));
        }
        if !(center[0].is_finite() && center[1].is_finite()) {
            return Err(SlamError::PriorMap("the map centre is not finite"));
        }
        let layout = self.config.pyramid(center)?;
        let result = self.write_prior(tiles, landmarks);
        if result.is_err() {
            self.clear_table(0)?;
            return result;
        }
        self.center = center;
        self.share_first_map()?;
        self.layout = Some(layout);
        result
    }

    fn write_prior<'t, 's>(
        &mut self,
        tiles: impl IntoIterator<Item = (usize, &'t Tile)>,
        landmarks: impl IntoIterator<Item = PriorLandmark<'s>>,
    ) -> Result<usize, SlamError> {
        let (lo, hi) = (self.grid_params.min, self.grid_params.max);
        let first = self.table_range(0);
        let tpm = self.tiles_per_map;
        // One more than fits, to tell "exactly full" from "too many".
        for (taken, (i, cells)) in tiles.into_iter().take(tpm.saturating_add(1)).enumerate() {
            if taken >= tpm {
                return Err(SlamError::PriorMap("more tiles than the map holds"));
            }
            if cells.iter().all(|&c| c == 0) {
                continue;
            }
            let table = self
                .tables
                .get_mut(first.clone())
                .ok_or(SlamError::BufferSize("tile_tables"))?;
            let slot = table.get_mut(i).ok_or(SlamError::PriorMap(
                "a tile index beyond the map's tile table",
            ))?;
            if !slot.is_none() {
                return Err(SlamError::PriorMap("a tile given twice"));
            }
            let index = self.arena.make_unique(slot)?;
            let dst = self
                .arena
                .cells_mut(index)
                .ok_or(SlamError::Map(GridError::Arena(ArenaError::DanglingRef)))?;
            for (d, &c) in dst.iter_mut().zip(cells.iter()) {
                *d = c.max(lo).min(hi);
            }
        }
        let lm = self.landmark_range(0);
        let mut count = 0usize;
        let mut dropped = 0usize;
        let lpp = self.landmarks_per_particle;
        for l in landmarks
            .into_iter()
            .take(lpp.saturating_add(MAX_PRIOR_DROPS))
        {
            if count >= lpp || !l.ekf.is_valid() || l.observations == 0 {
                dropped = dropped.saturating_add(1);
                continue;
            }
            let Ok(text) = self.texts.intern(l.text) else {
                dropped = dropped.saturating_add(1);
                continue;
            };
            let slot = self
                .landmarks
                .get_mut(lm.clone())
                .and_then(|set| set.get_mut(count))
                .ok_or(SlamError::BufferSize("landmarks"))?;
            *slot = Landmark {
                text,
                ekf: l.ekf,
                observations: l.observations,
            };
            count = count.saturating_add(1);
        }
        if let Some(p) = self.particles.get_mut(0) {
            p.landmarks = u16::try_from(count).unwrap_or(u16::MAX);
        }
        Ok(dropped)
    }

    /// Releases every tile of slot `slot`'s table.
    fn clear_table(&mut self, slot: usize) -> Result<(), SlamError> {
        let range = self.table_range(slot);
        let table = self
            .tables
            .get_mut(range)
            .ok_or(SlamError::BufferSize("tile_tables"))?;
        for r in table.iter_mut() {
            self.arena.release(*r)?;
            *r = TileRef::NONE;
        }
        if let Some(p) = self.particles.get_mut(slot) {
            p.landmarks = 0;
        }
        Ok(())
    }

    /// Gives every particle slot 0's table and landmarks (shared tiles), the initial pose, a
    /// root trajectory node and a uniform weight.
    fn share_first_map(&mut self) -> Result<(), SlamError> {
        let root = self.ancestry.push(None, self.initial_pose, 0)?;
        let first = self.table_range(0);
        let count = self.particles.first().map_or(0, |p| p.landmarks);
        let live = usize::from(count).min(self.landmarks_per_particle);
        for k in 1..self.n {
            let dst = self.table_range(k);
            for (i, j) in first.clone().zip(dst) {
                let r = self.tables.get(i).copied().unwrap_or(TileRef::NONE);
                self.arena.retain(r)?;
                if let Some(d) = self.tables.get_mut(j) {
                    *d = r;
                }
            }
            let src = self.landmark_range(0);
            let dst = self.landmark_range(k);
            for (i, j) in src.zip(dst).take(live) {
                let l = self.landmarks.get(i).copied().unwrap_or_default();
                if let Some(d) = self.landmarks.get_mut(j) {
                    *d = l;
                }
            }
            self.ancestry.retain(root)?;
        }
        let uniform = 1.0 / self.n as f32;
        let lu = -libm::logf(self.n as f32);
        for k in 0..self.n {
            if let Some(p) = self.particles.get_mut(k) {
                *p = Particle {
                    pose: self.initial_pose,
                    leaf: root,
                    landmarks: count,
                };
            }
            if let (Some(l), Some(w)) = (self.log_weights.get_mut(k), self.weights.get_mut(k)) {
                *l = lu;
                *w = uniform;
            }
        }
        self.bank = 0;
        Ok(())
    }

    /// The centre the map pyramid is laid out on (save it with the map: a second visit lays
    /// the same pyramid with [`ContextSlam::start_from_map`]).
    #[must_use]
    pub fn map_center(&self) -> [f32; 2] {
        self.center
    }

    /// Particle `k`'s known tiles: `(index in the pyramid's tile table, cells)`, every level,
    /// in table order. Empty before the map has started.
    pub fn map_tiles(&self, k: usize) -> impl Iterator<Item = (usize, &Tile)> + '_ {
        let range = if self.layout.is_some() && k < self.n {
            self.table_range(self.slot(k))
        } else {
            0..0
        };
        self.tables
            .get(range)
            .unwrap_or(&[])
            .iter()
            .enumerate()
            .filter_map(|(i, r)| Some((i, self.arena.tile(*r)?)))
    }

    /// Decides each landmark's fate in every particle: kept, its covariance inflated by a
    /// factor (a landmark that should have been seen and was not is weakened), or removed.
    /// `fate` sees the string and the EKF. Order of the kept landmarks is preserved. Returns
    /// how many (particle, landmark) pairs were removed. An inflation that would break the
    /// EKF's invariant (a non-finite or non-positive factor) keeps the landmark unchanged.
    ///
    /// Bounded: `N × landmarks_per_particle` calls of `fate`.
    pub fn revise_landmarks(
        &mut self,
        mut fate: impl FnMut(&str, &Landmark) -> LandmarkFate,
    ) -> usize {
        let mut removed = 0usize;
        for k in 0..self.n {
            let slot = self.slot(k);
            let live = self
                .particles
                .get(slot)
                .map_or(0, |p| usize::from(p.landmarks))
                .min(self.landmarks_per_particle);
            let range = self.landmark_range(slot);
            let Some(set) = self.landmarks.get_mut(range) else {
                continue;
            };
            let mut kept = 0usize;
            for i in 0..live {
                let Some(l) = set.get(i).copied() else {
                    break;
                };
                let text = self.texts.get(l.text).unwrap_or("");
                let next = match fate(text, &l) {
                    LandmarkFate::Keep => Some(l),
                    LandmarkFate::Inflate(f) => Some(Landmark {
                        ekf: l.ekf.inflated(f).unwrap_or(l.ekf),
                        ..l
                    }),
                    LandmarkFate::Remove => None,
                };
                match next {
                    Some(l) => {
                        if let Some(d) = set.get_mut(kept) {
                            *d = l;
                        }
                        kept = kept.saturating_add(1);
                    }
                    None => removed = removed.saturating_add(1),
                }
            }
            if let Some(p) = self.particles.get_mut(slot) {
                p.landmarks = u16::try_from(kept).unwrap_or(u16::MAX);
            }
        }
        removed
    }

    fn count_beams<const N: usize>(&mut self, scan: &LaserScan<N>) {
        let c = scan.counts();
        let s = &mut self.stats;
        s.beams_hit = s.beams_hit.saturating_add(u64::from(c.hits));
        s.beams_no_return = s.beams_no_return.saturating_add(u64::from(c.no_return));
        s.beams_invalid = s.beams_invalid.saturating_add(u64::from(c.invalid));
        s.beam_weights_clamped = s
            .beam_weights_clamped
            .saturating_add(u64::from(c.weights_clamped));
    }

    /// Copies the scan's matchable beams (hits within the usable range, weight > 0, not at
    /// grazing incidence when `matcher.max_incidence_rad` asks for that) into the point buffer
    /// as robot-frame endpoints. Returns how many.
    fn prepare_points<const N: usize>(&mut self, scan: &LaserScan<N>) -> usize {
        let o = scan.origin();
        let m = &self.config.matcher;
        let max_r = m.max_range_m.min(self.config.grid.max_usable_range_m);
        let mut count = 0usize;
        let mut over = 0u64;
        let min_gap = 2.0 * self.config.grid.resolution_m;
        for (i, b) in scan.beams().enumerate() {
            if b.class != BeamClass::Hit
                || b.range > max_r
                || b.weight <= 0.0
                || scan.is_grazing(i, min_gap, m.max_incidence_rad)
            {
                continue;
            }
            match self.points.get_mut(count) {
                Some(p) => {
                    *p = MatchPoint {
                        p: [o[0] + b.range * b.dir[0], o[1] + b.range * b.dir[1]],
                        w: b.weight,
                    };
                    count = count.saturating_add(1);
                }
                None => over = over.saturating_add(1),
            }
        }
        self.stats.beams_over_capacity = self.stats.beams_over_capacity.saturating_add(over);
        count
    }

    /// Validates and interns the text observations; fills `out`, returns how many.
    fn prepare_texts(
        &mut self,
        odometry: Pose2,
        texts: &[TextObservation<'_>],
        out: &mut [PreparedText; MAX_TEXT_PER_UPDATE],
    ) -> usize {
        let mut count = 0usize;
        for t in texts {
            self.stats.text_observations = self.stats.text_observations.saturating_add(1);
            if !(t.measurement.is_valid() && t.odometry.is_valid()) || t.text.is_empty() {
                self.stats.text_invalid = self.stats.text_invalid.saturating_add(1);
                continue;
            }
            // Full before interning: a dropped observation must not take an interner slot.
            if count >= out.len() {
                self.stats.text_over_capacity = self.stats.text_over_capacity.saturating_add(1);
                continue;
            }
            let id = match self.texts.intern(t.text) {
                Ok(id) => id,
                Err(TextError::Empty) => {
                    self.stats.text_invalid = self.stats.text_invalid.saturating_add(1);
                    continue;
                }
                Err(TextError::TooLong { .. }) => {
                    self.stats.text_too_long = self.stats.text_too_long.saturating_add(1);
                    continue;
                }
                Err(TextError::InternerFull { .. }) => {
                    self.stats.text_interner_full = self.stats.text_interner_full.saturating_add(1);
                    continue;
                }
            };
            match out.get_mut(count) {
                Some(slot) => {
                    *slot = PreparedText {
                        id,
                        z: t.measurement,
                        delta: odometry.between(&t.odometry),
                    };
                    count = count.saturating_add(1);
                }
                None => {
                    self.stats.text_over_capacity = self.stats.text_over_capacity.saturating_add(1);
                }
            }
        }
        count
    }

    fn update<const N: usize>(
        &mut self,
        scan: &LaserScan<N>,
        u: &Pose2,
        odometry: Pose2,
        texts: &[TextObservation<'_>],
    ) -> Result<Outcome, SlamError> {
        let layout = self.layout.ok_or(SlamError::Stopped)?;
        let n_points = self.prepare_points(scan);
        let mut prepared = [PreparedText {
            id: TextId(0),
            z: RangeBearing {
                range: 1.0,
                bearing: 0.0,
                sigma_range: 1.0,
                sigma_bearing: 1.0,
            },
            delta: Pose2::IDENTITY,
        }; MAX_TEXT_PER_UPDATE];
        let n_texts = self.prepare_texts(odometry, texts, &mut prepared);
        let prepared = prepared.get(..n_texts).unwrap_or(&[]);
        let update_index = self.stats.updates.saturating_add(1);
        let inputs = UpdateInputs {
            layout: &layout,
            scan,
            u,
            n_points,
            prepared,
            update_index,
        };
        for k in 0..self.n {
            self.update_particle(k, &inputs)?;
        }
        let norm = normalize(self.log_weights, self.weights);
        self.stats.non_finite_weights = self
            .stats
            .non_finite_weights
            .saturating_add(u64::from(norm.non_finite));
        if norm.reset {
            self.stats.weight_resets = self.stats.weight_resets.saturating_add(1);
        }
        self.stats.updates = update_index;
        let mut resampled = false;
        let threshold = self.config.resample_threshold * self.n as f32;
        if norm.n_eff < threshold {
            self.resample()?;
            resampled = true;
        }
        self.last_n_eff = norm.n_eff;
        Ok(Outcome::Updated {
            n_eff: norm.n_eff,
            resampled,
        })
    }

    /// Algorithm 1's loop body for particle `k`.
    fn update_particle<const N: usize>(
        &mut self,
        k: usize,
        inputs: &UpdateInputs<'_, N>,
    ) -> Result<(), SlamError> {
        let UpdateInputs {
            layout,
            scan,
            u,
            n_points,
            prepared,
            update_index,
        } = *inputs;
        let slot = self.slot(k);
        let particle = *self
            .particles
            .get(slot)
            .ok_or(SlamError::BufferSize("particles"))?;
        let motion = self.config.motion;
        let x_prev = particle.pose;
        let x_plus = MotionNoise::predict(&x_prev, u);
        let sigmas = motion.sigmas(u);
        let gate = self.config.text.association_gate;
        let text_weight = self.config.matcher.text_weight;
        let lm_range = self.landmark_range(slot);
        let lm_live = lm_range.start
            ..lm_range
                .start
                .saturating_add(usize::from(particle.landmarks))
                .min(lm_range.end);

        // Associate every text observation at x_t⁺ (Eq. 11): a term of the objective, or a new
        // landmark whose likelihood is the same constant for every particle.
        let mut terms = [TextTerm {
            delta: Pose2::IDENTITY,
            z: RangeBearing {
                range: 1.0,
                bearing: 0.0,
                sigma_range: 1.0,
                sigma_bearing: 1.0,
            },
            landmark: crate::context_ekf::ContextEkf::default(),
        }; MAX_TEXT_PER_UPDATE];
        let mut n_terms = 0usize;
        let mut new_text_ll = 0.0f32;
        {
            let lms = self.landmarks.get(lm_live.clone()).unwrap_or(&[]);
            for t in prepared {
                let capture = x_plus.compose(&t.delta);
                match context_map::associate(lms, t.id, &capture, &t.z, gate) {
                    Association::Existing { index, .. } => {
                        if let (Some(term), Some(lm)) = (terms.get_mut(n_terms), lms.get(index)) {
                            *term = TextTerm {
                                delta: t.delta,
                                z: t.z,
                                landmark: lm.ekf,
                            };
                            n_terms = n_terms.saturating_add(1);
                        }
                    }
                    Association::New => {
                        new_text_ll +=
                            text_weight * context_map::new_landmark_log_likelihood(&t.z, gate);
                    }
                }
            }
        }

        // Mode search, proposal, sample, weight.
        let mut offsets = [[0.0f32; 3]; MAX_PROPOSAL_SAMPLES];
        let mut sample_ll = [0.0f32; MAX_PROPOSAL_SAMPLES];
        // The same samples' laser-and-motion part alone, for the weight (see `weight_temperature`).
        let mut laser_ll = [0.0f32; MAX_PROPOSAL_SAMPLES];
        let tau = self.config.weight_temperature;
        let (x_t, log_weight_gain) = {
            let table = self
                .tables
                .get(self.table_range(slot))
                .ok_or(SlamError::BufferSize("tile_tables"))?;
            let objective = Objective {
                grids: pyramid_readers(layout, &self.arena, table, &self.lut),
                points: self.points.get(..n_points).unwrap_or(&[]),
                texts: terms.get(..n_terms).unwrap_or(&[]),
                params: &self.config.matcher,
            };
            let prior = MotionPrior {
                mean: x_plus,
                information: MotionNoise::world_information(&x_plus, sigmas),
                sigma_xy: sigmas[0].max(sigmas[1]),
                sigma_theta: sigmas[2],
            };
            let fitted = match objective.find_mode(&x_plus, &prior) {
                Ok(mode) => {
                    self.stats.matcher_evaluations = self
                        .stats
                        .matcher_evaluations
                        .saturating_add(u64::from(mode.evaluations));
                    let region = SampleRegion::from_hessian(&mode.hessian, &self.config.proposal)
                        .unwrap_or_else(|| {
                            let p = &self.config.proposal;
                            SampleRegion::fixed(
                                p.min_sigma_xy * p.delta_sigmas,
                                p.min_sigma_theta * p.delta_sigmas,
                                p,
                            )
                        });
                    let ns =
                        sample_offsets(&self.config.proposal, &region, &mut self.rng, &mut offsets);
                    self.stats.sample_evaluations =
                        self.stats.sample_evaluations.saturating_add(ns as u64);
                    for ((o, ll), sl) in offsets
                        .iter()
                        .zip(sample_ll.iter_mut())
                        .zip(laser_ll.iter_mut())
                        .take(ns)
                    {
                        let x = Pose2::new(
                            mode.pose.x + o[0],
                            mode.pose.y + o[1],
                            mode.pose.theta + o[2],
                        );
                        let (lz, lo) = objective.log_likelihood(&x);
                        let lm = MotionNoise::log_density(&x, &x_plus, sigmas);
                        *sl = lz + lm;
                        *ll = lz + lm + lo + new_text_ll;
                    }
                    let g = GaussianProposal::fit(
                        &mode.pose,
                        offsets.get(..ns).unwrap_or(&[]),
                        sample_ll.get(..ns).unwrap_or(&[]),
                        region.log_volume,
                        &self.config.proposal,
                    );
                    // ln W gain = τ · ln ∫ p(z|x) p(x|x', u) dx  +  ln E[p(o|x) | z, x', u]:
                    // the laser evidence tempered, the text evidence (the expectation of its
                    // likelihood under the laser posterior, estimated on the same samples) not.
                    // With log-mean-exp `L`: τ (L(s) + ln V) + L(s + t) − L(s).
                    let laser = log_mean_exp(laser_ll.get(..ns).unwrap_or(&[]));
                    let joint = log_mean_exp(sample_ll.get(..ns).unwrap_or(&[]));
                    let gain = laser
                        .zip(joint)
                        .map(|(l, j)| tau * (l + region.log_volume) + (j - l))
                        .filter(|g| g.is_finite());
                    if g.is_none() || gain.is_none() {
                        self.stats.proposal_failures =
                            self.stats.proposal_failures.saturating_add(1);
                    }
                    g.zip(gain)
                }
                Err(e) => {
                    let s = &mut self.stats;
                    s.match_failures = s.match_failures.saturating_add(1);
                    match e {
                        MatchFailure::NotEnoughOverlap => {
                            s.match_failures_overlap = s.match_failures_overlap.saturating_add(1);
                        }
                        MatchFailure::TooFar => {
                            s.match_failures_too_far = s.match_failures_too_far.saturating_add(1);
                        }
                        MatchFailure::NotFinite => {}
                    }
                    None
                }
            };
            match fitted {
                Some((g, gain)) => {
                    let s = &mut self.stats;
                    s.proposal_sigma_x_sum += f64::from(libm::sqrtf(g.covariance.m11));
                    s.proposal_sigma_theta_sum += f64::from(libm::sqrtf(g.covariance.m33));
                    (g.draw(&mut self.rng), gain)
                }
                None => {
                    let x = motion.sample(&x_prev, u, &mut self.rng);
                    let (lz, lo) = objective.log_likelihood(&x);
                    (x, tau * lz + lo + new_text_ll)
                }
            }
        };

        // integrateScan and integrateText at x_t.
        let range = self.table_range(slot);
        let table = self
            .tables
            .get_mut(range)
            .ok_or(SlamError::BufferSize("tile_tables"))?;
        integrate_scan_pyramid(
            layout,
            &mut self.arena,
            table,
            &x_t,
            scan,
            &self.grid_params,
        )?;
        let mut count = usize::from(particle.landmarks);
        {
            let lms = self.landmarks.get_mut(lm_range).unwrap_or(&mut []);
            for t in prepared {
                let capture = x_t.compose(&t.delta);
                let outcome = context_map::integrate_text(
                    lms,
                    &mut count,
                    t.id,
                    &capture,
                    &t.z,
                    gate,
                    self.config.text.min_landmark_sigma_m,
                );
                let s = &mut self.stats;
                match outcome {
                    TextOutcome::Updated => {
                        s.landmarks_updated = s.landmarks_updated.saturating_add(1)
                    }
                    TextOutcome::Created => {
                        s.landmarks_created = s.landmarks_created.saturating_add(1)
                    }
                    TextOutcome::LandmarksFull => {
                        s.landmarks_full = s.landmarks_full.saturating_add(1)
                    }
                    TextOutcome::Rejected => {
                        s.landmark_updates_rejected = s.landmark_updates_rejected.saturating_add(1);
                    }
                }
            }
        }
        let leaf = self.ancestry.push(Some(particle.leaf), x_t, update_index)?;
        if let Some(p) = self.particles.get_mut(slot) {
            *p = Particle {
                pose: x_t,
                leaf,
                landmarks: u16::try_from(count).unwrap_or(u16::MAX),
            };
        }
        if let Some(lw) = self.log_weights.get_mut(k) {
            *lw += log_weight_gain;
        }
        Ok(())
    }

    /// Low-variance resampling into the other bank. A particle chosen once moves (its tiles and
    /// trajectory change hands); each further copy adds references; an unchosen particle
    /// releases its tiles and its trajectory.
    fn resample(&mut self) -> Result<(), SlamError> {
        let n = self.n;
        let idx = self
            .resample_indices
            .get_mut(..n)
            .ok_or(SlamError::BufferSize("resample_indices"))?;
        low_variance(self.weights.get(..n).unwrap_or(&[]), idx, &mut self.rng)
            .map_err(|_| SlamError::BufferSize("weights"))?;
        let old_bank = self.bank;
        let new_bank = 1usize.saturating_sub(old_bank);
        let tpm = self.tiles_per_map;
        let lpp = self.landmarks_per_particle;
        let half_t = n.saturating_mul(tpm);
        let half_l = n.saturating_mul(lpp);
        let (t0, t1) = self
            .tables
            .split_at_mut_checked(half_t)
            .ok_or(SlamError::BufferSize("tile_tables"))?;
        let (l0, l1) = self
            .landmarks
            .split_at_mut_checked(half_l)
            .ok_or(SlamError::BufferSize("landmarks"))?;
        let (p0, p1) = self
            .particles
            .split_at_mut_checked(n)
            .ok_or(SlamError::BufferSize("particles"))?;
        let (old_t, new_t, old_l, new_l, old_p, new_p) = if old_bank == 0 {
            (&*t0, t1, &*l0, l1, &*p0, p1)
        } else {
            (&*t1, t0, &*l1, l0, &*p1, p0)
        };
        let mut prev: Option<u16> = None;
        for (k, &i) in self.resample_indices.iter().take(n).enumerate() {
            let i_us = usize::from(i);
            let first_use = prev != Some(i);
            prev = Some(i);
            let src = old_p
                .get(i_us)
                .copied()
                .ok_or(SlamError::BufferSize("particles"))?;
            let s_range = i_us.saturating_mul(tpm)..i_us.saturating_mul(tpm).saturating_add(tpm);
            let d_range = k.saturating_mul(tpm)..k.saturating_mul(tpm).saturating_add(tpm);
            let (Some(src_t), Some(dst_t)) = (old_t.get(s_range), new_t.get_mut(d_range)) else {
                return Err(SlamError::BufferSize("tile_tables"));
            };
            for (d, s) in dst_t.iter_mut().zip(src_t) {
                if !first_use {
                    self.arena.retain(*s)?;
                }
                *d = *s;
            }
            if !first_use {
                self.ancestry.retain(src.leaf)?;
            }
            let live = usize::from(src.landmarks).min(lpp);
            let s_l = i_us.saturating_mul(lpp)..i_us.saturating_mul(lpp).saturating_add(live);
            let d_l = k.saturating_mul(lpp)..k.saturating_mul(lpp).saturating_add(live);
            if let (Some(sl), Some(dl)) = (old_l.get(s_l), new_l.get_mut(d_l)) {
                // Element by element, not `copy_from_slice`: the two ranges have the same
                // length, but the compiler cannot see it and keeps a panic path for a mismatch.
                for (d, s) in dl.iter_mut().zip(sl) {
                    *d = *s;
                }
            }
            if let Some(p) = new_p.get_mut(k) {
                *p = src;
            }
        }
        // Release the particles nobody chose (indices are sorted, so walk them once).
        let mut chosen = self.resample_indices.iter().take(n).peekable();
        for i in 0..n {
            let mut selected = false;
            while let Some(&&c) = chosen.peek() {
                if usize::from(c) < i {
                    chosen.next();
                } else {
                    selected = usize::from(c) == i;
                    break;
                }
            }
            if selected {
                continue;
            }
            let s_range = i.saturating_mul(tpm)..i.saturating_mul(tpm).saturating_add(tpm);
            for r in old_t.get(s_range).unwrap_or(&[]) {
                self.arena.release(*r)?;
            }
            if let Some(p) = old_p.get(i) {
                self.ancestry.release(p.leaf)?;
            }
        }
        self.bank = new_bank;
        let uniform = 1.0 / n as f32;
        let lu = -libm::logf(n as f32);
        for (l, w) in self.log_weights.iter_mut().zip(self.weights.iter_mut()) {
            *l = lu;
            *w = uniform;
        }
        self.stats.resamples = self.stats.resamples.saturating_add(1);
        Ok(())
    }
}
