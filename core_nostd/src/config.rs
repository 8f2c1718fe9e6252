//! The filter's configuration: one value serves every recording (no per-log tuning), read from
//! a committed file by the std side.

use crate::motion_model::MotionNoise;
use crate::occupancy_grid::{
    GridError, GridUpdateParams, LOG_ODDS_UNIT, MAX_LEVELS, PyramidLayout,
};
use crate::proposal::ProposalParams;
use crate::scan_matcher::MatcherParams;

/// When the filter updates (GMapping's `linearUpdate` / `angularUpdate`): after the odometry
/// moved this far or turned this much since the last update.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct UpdatePolicy {
    /// Translation that triggers an update (m); 0 updates on every reading that moved at all.
    pub linear_m: f32,
    /// Rotation that triggers an update (rad).
    pub angular_rad: f32,
}

/// The occupancy grid's size and sensor model.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct GridConfig {
    /// Cell side of the finest level (m).
    pub resolution_m: f32,
    /// Levels of the map pyramid (1 to 4); each doubles the cell. The scan matcher starts on
    /// the coarsest, so more levels widen its reach.
    pub levels: u8,
    /// Extent along x, centred on the start pose (m).
    pub width_m: f32,
    /// Extent along y, centred on the start pose (m).
    pub height_m: f32,
    /// Log-odds added where a beam ends.
    pub hit_log_odds: f32,
    /// Log-odds added (negative) where a beam passes.
    pub miss_log_odds: f32,
    /// Log-odds are clamped to ± this.
    pub clamp_log_odds: f32,
    /// Beams longer than this mark free space up to it and no hit (m).
    pub max_usable_range_m: f32,
    /// No-return beams mark free space up to this (m); 0 leaves them out of the map.
    pub no_return_free_range_m: f32,
}

/// Odometry sanity limits.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct OdometryLimits {
    /// A step between two consecutive readings longer than this, plus what the top speed covers
    /// in the time between them, is a jump, not motion (m).
    pub max_step_m: f32,
    /// The same for turns (rad).
    pub max_step_rad: f32,
    /// Top speed of the robot (m/s): a recording with a gap of seconds may move far legally.
    pub max_speed_mps: f32,
    /// Top turn rate (rad/s).
    pub max_turn_rate_rps: f32,
}

/// Text landmarks (Eqs. 11–19).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct TextParams {
    /// Chi-square gate on the squared Mahalanobis distance (2 degrees of freedom).
    pub association_gate: f32,
    /// Standard-deviation floor of a new landmark (m).
    pub min_landmark_sigma_m: f32,
}

/// Fixed capacities: the filter's whole memory follows from these and the grid's extent.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Capacities {
    /// Map tiles shared by all particles (32 × 32 cells, 1 KiB each).
    pub map_tiles: u32,
    /// Trajectory nodes shared by all particles.
    pub trajectory_nodes: u32,
    /// Text landmarks per particle.
    pub landmarks_per_particle: u16,
    /// Distinct strings.
    pub texts: u16,
    /// Beams per scan.
    pub beams: u16,
}

/// Everything the filter needs to know.
///
/// Invariant: [`SlamConfig::validate`] succeeds.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct SlamConfig {
    /// Number of particles `N`.
    pub particles: u16,
    /// Resample when `N_eff < resample_threshold · N` (`T` of Algorithm 1).
    pub resample_threshold: f32,
    /// Exponent `τ ∈ (0, 1]` of the laser-and-motion part of the weight update (Eq. 10 is
    /// τ = 1): `W_t = W_{t−1} · mean_j [Pr(z|M,x_j) Pr(x_j|x_{t−1},y)]^τ Pr(o|K,x_j)`.
    /// Consecutive scans overlap almost entirely, so their likelihoods are far from
    /// independent; counting each at full weight collapses the particle set within a few
    /// updates. τ discounts that double counting (GMapping's likelihood gain plays the same
    /// role). The text observations are independent evidence and are not discounted; the
    /// proposal itself uses the undiscounted target.
    pub weight_temperature: f32,
    /// When to update.
    pub update: UpdatePolicy,
    /// The grid.
    pub grid: GridConfig,
    /// Odometry limits.
    pub odometry: OdometryLimits,
    /// Motion model.
    pub motion: MotionNoise,
    /// Mode search (Eq. 8).
    pub matcher: MatcherParams,
    /// Proposal (Eqs. 7, 10).
    pub proposal: ProposalParams,
    /// Text landmarks.
    pub text: TextParams,
    /// Capacities.
    pub capacity: Capacities,
}

/// A configuration value out of range: names the field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConfigError {
    /// Dotted path of the offending field, e.g. `grid.resolution_m`.
    pub field: &'static str,
}

fn check(ok: bool, field: &'static str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError { field })
    }
}

fn finite_pos(v: f32) -> bool {
    v.is_finite() && v > 0.0
}

fn finite_nonneg(v: f32) -> bool {
    v.is_finite() && v >= 0.0
}

/// Lengths of the buffers a filter of a given configuration needs (see `FilterBuffers`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BufferSizes {
    /// Particle slots (2N: the current set and the one resampling builds).
    pub particle_slots: usize,
    /// Tiles per particle's table.
    pub tiles_per_map: usize,
    /// Arena tiles.
    pub tiles: usize,
    /// Landmark slots (particle slots × landmarks per particle).
    pub landmarks: usize,
    /// Interned strings.
    pub texts: usize,
    /// Trajectory nodes.
    pub trajectory_nodes: usize,
    /// Beams per scan.
    pub beams: usize,
}

impl SlamConfig {
    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.particles >= 1 && self.particles <= 4096, "particles")?;
        check(
            self.resample_threshold.is_finite() && (0.0..=1.0).contains(&self.resample_threshold),
            "resample_threshold",
        )?;
        check(
            self.weight_temperature.is_finite()
                && self.weight_temperature > 0.0
                && self.weight_temperature <= 1.0,
            "weight_temperature",
        )?;
        check(finite_nonneg(self.update.linear_m), "update.linear_m")?;
        check(finite_nonneg(self.update.angular_rad), "update.angular_rad")?;
        let g = &self.grid;
        check(finite_pos(g.resolution_m), "grid.resolution_m")?;
        check(finite_pos(g.width_m), "grid.width_m")?;
        check(finite_pos(g.height_m), "grid.height_m")?;
        check(
            (1..=MAX_LEVELS).contains(&usize::from(g.levels)),
            "grid.levels",
        )?;
        check(self.pyramid([0.0, 0.0]).is_ok(), "grid.width_m")?;
        check(
            finite_pos(g.hit_log_odds) && g.hit_log_odds / LOG_ODDS_UNIT >= 1.0,
            "grid.hit_log_odds",
        )?;
        check(
            g.miss_log_odds.is_finite() && g.miss_log_odds / LOG_ODDS_UNIT <= -1.0,
            "grid.miss_log_odds",
        )?;
        check(
            finite_pos(g.clamp_log_odds)
                && g.clamp_log_odds / LOG_ODDS_UNIT <= 127.0
                && g.clamp_log_odds >= g.hit_log_odds,
            "grid.clamp_log_odds",
        )?;
        check(finite_pos(g.max_usable_range_m), "grid.max_usable_range_m")?;
        check(
            finite_nonneg(g.no_return_free_range_m),
            "grid.no_return_free_range_m",
        )?;
        check(finite_pos(self.odometry.max_step_m), "odometry.max_step_m")?;
        check(
            finite_nonneg(self.odometry.max_speed_mps),
            "odometry.max_speed_mps",
        )?;
        check(
            finite_nonneg(self.odometry.max_turn_rate_rps),
            "odometry.max_turn_rate_rps",
        )?;
        check(
            finite_pos(self.odometry.max_step_rad),
            "odometry.max_step_rad",
        )?;
        check(self.motion.is_valid(), "motion")?;
        check(self.matcher.is_valid(), "matcher")?;
        check(
            self.matcher.max_range_m < self.grid.max_usable_range_m,
            "matcher.max_range_m",
        )?;
        check(self.proposal.is_valid(), "proposal")?;
        check(
            finite_pos(self.text.association_gate),
            "text.association_gate",
        )?;
        check(
            finite_pos(self.text.min_landmark_sigma_m),
            "text.min_landmark_sigma_m",
        )?;
        check(
            self.capacity.map_tiles >= 1 && self.capacity.map_tiles < u32::MAX,
            "capacity.map_tiles",
        )?;
        check(
            self.capacity.trajectory_nodes > u32::from(self.particles)
                && self.capacity.trajectory_nodes < u32::MAX,
            "capacity.trajectory_nodes",
        )?;
        check(self.capacity.beams >= 1, "capacity.beams")?;
        Ok(())
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.validate().is_ok()
    }

    /// The grid update in stored units.
    #[must_use]
    pub fn grid_update_params(&self) -> GridUpdateParams {
        let to_step = |v: f32| libm::roundf(v / LOG_ODDS_UNIT).clamp(-127.0, 127.0) as i8;
        let clamp = to_step(self.grid.clamp_log_odds).max(1);
        GridUpdateParams {
            hit: to_step(self.grid.hit_log_odds).max(1),
            miss: to_step(self.grid.miss_log_odds).min(-1),
            min: clamp.saturating_neg(),
            max: clamp,
            max_usable_range: self.grid.max_usable_range_m,
            no_return_free_range: self.grid.no_return_free_range_m,
        }
    }

    /// The map pyramid's layouts, centred on `center`.
    pub fn pyramid(&self, center: [f32; 2]) -> Result<PyramidLayout, GridError> {
        let g = &self.grid;
        PyramidLayout::new(
            g.resolution_m,
            center,
            g.width_m,
            g.height_m,
            usize::from(g.levels),
        )
    }

    /// The buffer lengths this configuration needs.
    pub fn buffer_sizes(&self) -> Result<BufferSizes, ConfigError> {
        self.validate()?;
        let layout = self.pyramid([0.0, 0.0]).map_err(|_| ConfigError {
            field: "grid.width_m",
        })?;
        let slots = usize::from(self.particles).saturating_mul(2);
        Ok(BufferSizes {
            particle_slots: slots,
            tiles_per_map: layout.tile_count(),
            tiles: self.capacity.map_tiles as usize,
            landmarks: slots.saturating_mul(usize::from(self.capacity.landmarks_per_particle)),
            texts: usize::from(self.capacity.texts),
            trajectory_nodes: self.capacity.trajectory_nodes as usize,
            beams: usize::from(self.capacity.beams),
        })
    }
}
