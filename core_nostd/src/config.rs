//! The filter's configuration: one value serves every recording (no per-log tuning), read from
//! a committed file by the std side.

use crate::motion_model::MotionNoise;
use crate::occupancy_grid::{
    GridError, GridLayout, GridUpdateParams, LOG_ODDS_UNIT, MAX_LEVELS, PyramidLayout,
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
        if self.pyramid([0.0, 0.0]).is_err() {
            // Name the extent that does not fit (each tried alone, the other side one cell).
            let fits = |w: f32, h: f32| GridLayout::new(g.resolution_m, [0.0, 0.0], w, h).is_ok();
            let field = if !fits(g.width_m, g.resolution_m) {
                "grid.width_m"
            } else if !fits(g.resolution_m, g.height_m) {
                "grid.height_m"
            } else {
                "grid.levels"
            };
            return Err(ConfigError { field });
        }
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

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use core::f32::consts::FRAC_PI_2;
    use proptest::prelude::*;
    use std::collections::BTreeMap;
    use std::string::String;
    use std::vec::Vec;

    /// The `[slam]` part of the committed `config/contextslam.toml`, value for value
    /// ([`copy_matches_the_committed_file`] keeps the two from drifting apart).
    fn committed() -> SlamConfig {
        SlamConfig {
            particles: 30,
            resample_threshold: 0.5,
            weight_temperature: 0.01,
            update: UpdatePolicy {
                linear_m: 0.1,
                angular_rad: 0.05,
            },
            grid: GridConfig {
                resolution_m: 0.05,
                levels: 3,
                width_m: 160.0,
                height_m: 160.0,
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
                max_incidence_rad: 1.570_796_4,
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
                map_tiles: 40000,
                trajectory_nodes: 400_000,
                landmarks_per_particle: 256,
                texts: 1024,
                beams: 1081,
            },
        }
    }

    /// Which values a float field refuses, as its documentation and `validate` state them.
    #[derive(Clone, Copy, Debug)]
    enum Refuses {
        /// Finite and > 0 required.
        NotPositive,
        /// Finite and ≥ 0 required.
        Negative,
        /// In [0, 1] required.
        OutsideUnit,
        /// In (0, 1] required (the weight temperature τ).
        OutsideHalfOpenUnit,
        /// At least one stored step (`LOG_ODDS_UNIT`) required.
        BelowOneStep,
        /// At most minus one stored step required.
        AboveMinusOneStep,
        /// Between the hit increment (0.9 as committed) and 127 steps required.
        OutsideClampRange,
        /// In (0, π/2] required.
        OutsideIncidence,
    }

    /// A float field: its dotted path (as in the TOML file), the name the error must carry,
    /// a way to reach it, the values it refuses, and a range of values it accepts with every
    /// other field as committed.
    struct FloatField {
        path: &'static str,
        error: &'static str,
        at: fn(&mut SlamConfig) -> &mut f32,
        refuses: Refuses,
        accepts: (f32, f32),
    }

    /// `path [as "error name"]: Refuses-kind, accepts (lo, hi);` per field; the error name
    /// defaults to the path.
    macro_rules! float_fields {
        ($(
            $($f:ident).+ $(as $error:literal)?: $refuses:ident, accepts ($lo:expr, $hi:expr);
        )+) => {
            &[$(FloatField {
                path: stringify!($($f).+),
                error: float_fields!(@error $($f).+ $(, $error)?),
                at: |c| &mut c.$($f).+,
                refuses: Refuses::$refuses,
                accepts: ($lo, $hi),
            }),+]
        };
        (@error $($f:ident).+) => { stringify!($($f).+) };
        (@error $($f:ident).+, $error:literal) => { $error };
    }

    /// Every float field of the configuration.
    const FLOATS: &[FloatField] = float_fields! {
        resample_threshold: OutsideUnit, accepts (0.0, 1.0);
        weight_temperature: OutsideHalfOpenUnit, accepts (1e-6, 1.0);
        update.linear_m: Negative, accepts (0.0, 1e3);
        update.angular_rad: Negative, accepts (0.0, 1e3);
        grid.resolution_m: NotPositive, accepts (0.01, 10.0);
        grid.width_m: NotPositive, accepts (0.01, 2000.0);
        grid.height_m: NotPositive, accepts (0.01, 2000.0);
        grid.hit_log_odds: BelowOneStep, accepts (LOG_ODDS_UNIT, 5.0);
        grid.miss_log_odds: AboveMinusOneStep, accepts (-1e6, -LOG_ODDS_UNIT);
        grid.clamp_log_odds: OutsideClampRange, accepts (0.9, 6.35);
        grid.max_usable_range_m: NotPositive, accepts (20.001, 1e6);
        grid.no_return_free_range_m: Negative, accepts (0.0, 1e6);
        odometry.max_step_m: NotPositive, accepts (1e-6, 1e6);
        odometry.max_step_rad: NotPositive, accepts (1e-6, 1e6);
        odometry.max_speed_mps: Negative, accepts (0.0, 1e6);
        odometry.max_turn_rate_rps: Negative, accepts (0.0, 1e6);
        motion.alpha1 as "motion": Negative, accepts (0.0, 10.0);
        motion.alpha2 as "motion": Negative, accepts (0.0, 10.0);
        motion.alpha3 as "motion": Negative, accepts (0.0, 10.0);
        motion.alpha4 as "motion": Negative, accepts (0.0, 10.0);
        motion.min_sigma_xy as "motion": NotPositive, accepts (1e-6, 10.0);
        motion.min_sigma_theta as "motion": NotPositive, accepts (1e-6, 3.0);
        matcher.scan_weight as "matcher": Negative, accepts (0.0, 1e6);
        matcher.text_weight as "matcher": Negative, accepts (0.0, 1e6);
        matcher.min_known_fraction as "matcher": OutsideUnit, accepts (0.0, 1.0);
        matcher.max_correction_xy as "matcher": NotPositive, accepts (1e-6, 1e6);
        matcher.max_correction_theta as "matcher": NotPositive, accepts (1e-6, 1e6);
        matcher.search_sigmas as "matcher": Negative, accepts (0.0, 1e3);
        matcher.search_min_xy_m as "matcher": Negative, accepts (0.0, 1e3);
        matcher.search_min_theta_rad as "matcher": Negative, accepts (0.0, 1e3);
        matcher.max_range_m as "matcher": NotPositive, accepts (1e-6, 29.999);
        matcher.max_incidence_rad as "matcher": OutsideIncidence, accepts (1e-6, FRAC_PI_2);
        proposal.delta_sigmas as "proposal": NotPositive, accepts (1e-3, 10.0);
        proposal.max_delta_xy as "proposal": NotPositive, accepts (5e-4, 0.49);
        proposal.max_delta_theta as "proposal": NotPositive, accepts (2e-4, 0.19);
        proposal.min_sigma_xy as "proposal": NotPositive, accepts (2.1e-4, 0.2);
        proposal.min_sigma_theta as "proposal": NotPositive, accepts (1.1e-4, 0.1);
        text.association_gate: NotPositive, accepts (1e-3, 1e3);
        text.min_landmark_sigma_m: NotPositive, accepts (1e-6, 10.0);
    };

    /// An integer field: path, error name, reader, writer, values refused (with every other
    /// field as committed) and a range accepted.
    struct IntField {
        path: &'static str,
        error: &'static str,
        get: fn(&SlamConfig) -> u64,
        set: fn(&mut SlamConfig, u64),
        refused: &'static [u64],
        accepts: (u64, u64),
    }

    /// `path: type [as "error name"], refuses [values], accepts lo..=hi;` per field; an empty
    /// error name marks a field that accepts every value of its type.
    macro_rules! int_fields {
        ($(
            $($f:ident).+: $ty:ty $(as $error:literal)?,
            refuses $refused:expr, accepts $lo:literal..=$hi:literal;
        )+) => {
            &[$(IntField {
                path: stringify!($($f).+),
                error: int_fields!(@error $($f).+ $(, $error)?),
                get: |c| u64::from(c.$($f).+),
                // The accepted and refused values are chosen to fit the field's type.
                set: |c, v| c.$($f).+ = <$ty>::try_from(v).unwrap(),
                refused: $refused,
                accepts: ($lo, $hi),
            }),+]
        };
        (@error $($f:ident).+) => { stringify!($($f).+) };
        (@error $($f:ident).+, $error:literal) => { $error };
    }

    /// Every integer field. Trajectory nodes must exceed the committed 30 particles.
    const INTS: &[IntField] = int_fields! {
        particles: u16, refuses &[0, 4097, 30000, 65535], accepts 1..=4096;
        grid.levels: u8, refuses &[0, 5, 200, 255], accepts 1..=4;
        matcher.max_iterations: u8 as "matcher", refuses &[0], accepts 1..=255;
        matcher.min_known_points: u16 as "", refuses &[], accepts 0..=65535;
        proposal.samples: u8 as "proposal", refuses &[0, 65, 128, 255], accepts 1..=64;
        capacity.map_tiles: u32, refuses &[0, 4_294_967_295], accepts 1..=4_294_967_294;
        capacity.trajectory_nodes: u32,
            refuses &[0, 1, 29, 30, 4_294_967_295], accepts 31..=4_294_967_294;
        capacity.landmarks_per_particle: u16 as "", refuses &[], accepts 0..=65535;
        capacity.texts: u16 as "", refuses &[], accepts 0..=65535;
        capacity.beams: u16, refuses &[0], accepts 1..=65535;
    };

    /// Magnitudes from 10⁻³⁸ to 10³⁸, so the huge and the tiny are drawn as often as the usual.
    fn magnitude() -> impl Strategy<Value = f32> {
        (-38.0f32..38.0).prop_map(|e| libm::powf(10.0, e))
    }

    fn non_finite() -> impl Strategy<Value = f32> {
        prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)]
    }

    /// Values a field of this kind refuses.
    fn refused(kind: Refuses) -> BoxedStrategy<f32> {
        let negative = prop_oneof![
            magnitude().prop_map(|m| -m),
            Just(-f32::MIN_POSITIVE),
            Just(-1e-45f32),
            Just(f32::MIN),
        ];
        match kind {
            Refuses::NotPositive => {
                prop_oneof![non_finite(), Just(0.0f32), Just(-0.0f32), negative].boxed()
            }
            Refuses::Negative => prop_oneof![non_finite(), negative].boxed(),
            Refuses::OutsideUnit => prop_oneof![
                non_finite(),
                negative,
                magnitude().prop_map(|m| 1.0 + m.max(1.2e-7)),
            ]
            .boxed(),
            Refuses::OutsideHalfOpenUnit => prop_oneof![
                non_finite(),
                Just(0.0f32),
                negative,
                magnitude().prop_map(|m| 1.0 + m.max(1.2e-7)),
            ]
            .boxed(),
            Refuses::BelowOneStep => {
                prop_oneof![non_finite(), negative, Just(0.0f32), 0.0f32..0.0499,].boxed()
            }
            Refuses::AboveMinusOneStep => {
                prop_oneof![non_finite(), -0.0499f32..0.0, magnitude(),].boxed()
            }
            Refuses::OutsideClampRange => prop_oneof![
                non_finite(),
                negative,
                Just(0.0f32),
                0.0f32..0.899,
                magnitude().prop_map(|m| 6.36 + m),
            ]
            .boxed(),
            Refuses::OutsideIncidence => prop_oneof![
                non_finite(),
                negative,
                Just(0.0f32),
                magnitude().prop_map(|m| FRAC_PI_2 * (1.0 + m.max(1e-6))),
            ]
            .boxed(),
        }
    }

    /// A float field's index and a value it refuses.
    fn bad_float() -> impl Strategy<Value = (usize, f32)> {
        (0..FLOATS.len()).prop_flat_map(|i| (Just(i), refused(FLOATS[i].refuses)))
    }

    /// A float field's index and a value it accepts (log-uniform over its accepted range when
    /// that spans decades, so both ends are drawn).
    fn good_float() -> impl Strategy<Value = (usize, f32)> {
        (0..FLOATS.len(), 0.0f64..=1.0, any::<bool>()).prop_map(|(i, t, ends)| {
            let (lo, hi) = FLOATS[i].accepts;
            let v = if ends {
                if t < 0.5 { lo } else { hi }
            } else if lo > 0.0 && hi / lo > 100.0 {
                let (a, b) = (f64::from(lo).ln(), f64::from(hi).ln());
                ((a + t * (b - a)).exp() as f32).clamp(lo, hi)
            } else {
                ((f64::from(lo) + t * (f64::from(hi) - f64::from(lo))) as f32).clamp(lo, hi)
            };
            (i, v)
        })
    }

    /// A valid configuration with the sizes that drive the buffers drawn over their ranges.
    fn sized_config() -> impl Strategy<Value = SlamConfig> {
        (
            1u16..=4096,
            4097u32..u32::MAX,
            1u32..u32::MAX,
            any::<u16>(),
            any::<u16>(),
            1u16..=u16::MAX,
            (0.01f32..1.0, 0.1f32..2000.0, 0.1f32..2000.0, 1u8..=4),
        )
            .prop_map(
                |(particles, nodes, tiles, lpp, texts, beams, (res, w, h, levels))| {
                    let mut c = committed();
                    c.particles = particles;
                    c.capacity = Capacities {
                        map_tiles: tiles,
                        trajectory_nodes: nodes,
                        landmarks_per_particle: lpp,
                        texts,
                        beams,
                    };
                    c.grid.resolution_m = res;
                    c.grid.width_m = w;
                    c.grid.height_m = h;
                    c.grid.levels = levels;
                    c
                },
            )
    }

    /// Reads the `[slam]` tables of a TOML file of plain `key = number` lines into dotted
    /// paths. (Enough for the committed file, which has nothing else in them.)
    fn slam_values(text: &str) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        let mut section: Option<String> = None;
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                section = match name {
                    "slam" => Some(String::new()),
                    _ => name.strip_prefix("slam.").map(|s| std::format!("{s}.")),
                };
                continue;
            }
            let (Some(prefix), Some((key, value))) = (&section, line.split_once('=')) else {
                continue;
            };
            let v: f64 = value.trim().parse().unwrap();
            out.insert(std::format!("{prefix}{}", key.trim()), v);
        }
        out
    }

    #[test]
    fn copy_matches_the_committed_file() {
        let file = slam_values(include_str!("../../config/contextslam.toml"));
        let mut c = committed();
        let mut ours: BTreeMap<String, f64> = BTreeMap::new();
        for f in FLOATS {
            ours.insert(f.path.into(), f64::from(*(f.at)(&mut c)));
        }
        for f in INTS {
            ours.insert(f.path.into(), (f.get)(&c) as f64);
        }
        let file_keys: Vec<&String> = file.keys().collect();
        let our_keys: Vec<&String> = ours.keys().collect();
        assert_eq!(file_keys, our_keys, "every field, no more, no less");
        for (k, v) in &file {
            // The file's decimal, read as the f32 the parser would store.
            let want = if k.contains("capacity") || k == "particles" {
                *v
            } else {
                f64::from(*v as f32)
            };
            assert_eq!(ours[k], want, "{k}");
        }
    }

    #[test]
    fn committed_configuration_is_valid() {
        let c = committed();
        assert_eq!(c.validate(), Ok(()));
        assert!(c.is_valid());
        assert!(c.grid_update_params().is_valid());
    }

    proptest! {
        /// Any single float field set to a value it refuses (NaN, ±∞, negative, zero or out of
        /// its range, huge and tiny) makes `validate` fail naming that field (or the sub-struct
        /// whose `is_valid` checks it), and `buffer_sizes` fail the same way.
        #[test]
        fn a_bad_float_field_is_refused_by_name((i, v) in bad_float()) {
            let f = &FLOATS[i];
            let mut c = committed();
            *(f.at)(&mut c) = v;
            let refused = Err(ConfigError { field: f.error });
            prop_assert_eq!(c.validate(), refused, "{} = {}", f.path, v);
            prop_assert!(!c.is_valid());
            prop_assert_eq!(c.buffer_sizes(), Err(ConfigError { field: f.error }));
        }

        /// Any single float field set to a value of its documented range is accepted: the
        /// checks refuse the bad values only.
        #[test]
        fn a_good_float_field_is_accepted((i, v) in good_float()) {
            let f = &FLOATS[i];
            let mut c = committed();
            *(f.at)(&mut c) = v;
            prop_assert_eq!(c.validate(), Ok(()), "{} = {}", f.path, v);
            prop_assert!(c.grid_update_params().is_valid());
        }

        /// Integer fields: each refused value is refused by name, each value of the accepted
        /// range accepted.
        #[test]
        fn integer_fields_are_checked_by_name(
            i in 0..INTS.len(),
            t in 0.0f64..=1.0,
            pick in any::<usize>(),
        ) {
            let f = &INTS[i];
            if !f.refused.is_empty() {
                let v = f.refused[pick % f.refused.len()];
                let mut c = committed();
                (f.set)(&mut c, v);
                let refused = Err(ConfigError { field: f.error });
                prop_assert_eq!(c.validate(), refused, "{} = {}", f.path, v);
            }
            let (lo, hi) = f.accepts;
            let v = lo + ((hi - lo) as f64 * t) as u64;
            let mut c = committed();
            (f.set)(&mut c, v.min(hi));
            prop_assert_eq!(c.validate(), Ok(()), "{} = {}", f.path, v);
        }

        /// The matcher must not reach as far as the map: `matcher.max_range_m` at or beyond
        /// `grid.max_usable_range_m` is refused naming the matcher's range.
        #[test]
        fn matcher_range_must_stay_below_the_mapping_range(
            usable in 0.1f32..1e4,
            excess in 0.0f32..1e4,
        ) {
            let mut c = committed();
            c.grid.max_usable_range_m = usable;
            c.matcher.max_range_m = usable + excess;
            prop_assert_eq!(c.validate(), Err(ConfigError { field: "matcher.max_range_m" }));
        }

        /// A valid configuration's buffer lengths are exact (no saturation): two particle sets,
        /// a landmark slot per particle slot and landmark, the tables of the whole pyramid
        /// (whose finest level covers the configured extent), the capacities as configured.
        #[test]
        fn buffer_sizes_are_exact(c in sized_config()) {
            prop_assert_eq!(c.validate(), Ok(()));
            let b = c.buffer_sizes().unwrap();
            let n = u64::from(c.particles);
            prop_assert_eq!(b.particle_slots as u64, 2 * n);
            let per_particle = u64::from(c.capacity.landmarks_per_particle);
            prop_assert_eq!(b.landmarks as u64, 2 * n * per_particle);
            let pyramid = c.pyramid([0.0, 0.0]).unwrap();
            prop_assert_eq!(b.tiles_per_map, pyramid.tile_count());
            prop_assert!(b.tiles_per_map >= usize::from(c.grid.levels));
            let finest = pyramid.layout(0).unwrap();
            let res = f64::from(c.grid.resolution_m);
            let covers = |cells: u32, extent: f32| {
                f64::from(cells) * res >= f64::from(extent) * (1.0 - 1e-6)
            };
            prop_assert!(covers(finest.cells_x(), c.grid.width_m));
            prop_assert!(covers(finest.cells_y(), c.grid.height_m));
            prop_assert_eq!(b.tiles as u64, u64::from(c.capacity.map_tiles));
            prop_assert_eq!(b.trajectory_nodes as u64, u64::from(c.capacity.trajectory_nodes));
            prop_assert_eq!(b.texts, usize::from(c.capacity.texts));
            prop_assert_eq!(b.beams, usize::from(c.capacity.beams));
        }

        /// More particles never need less: the per-particle buffers grow with `particles`, the
        /// shared ones stay as configured.
        #[test]
        fn buffer_sizes_grow_with_particles(c in sized_config(), more in 0u16..4096) {
            let mut bigger = c;
            bigger.particles = c.particles.saturating_add(more).min(4096);
            let (a, b) = (c.buffer_sizes().unwrap(), bigger.buffer_sizes().unwrap());
            prop_assert!(b.particle_slots >= a.particle_slots);
            prop_assert!(b.landmarks >= a.landmarks);
            prop_assert_eq!(
                (b.tiles_per_map, b.tiles, b.texts, b.trajectory_nodes, b.beams),
                (a.tiles_per_map, a.tiles, a.texts, a.trajectory_nodes, a.beams)
            );
            if bigger.particles > c.particles {
                prop_assert!(b.particle_slots > a.particle_slots);
            }
        }

        /// An extent the grid cannot hold (more than 2²⁰ cells along that side) is refused
        /// naming that extent.
        #[test]
        fn an_oversized_extent_is_refused_by_name(cells in 1.1f32..1e6, wide in any::<bool>()) {
            // Regression: grid.height_m = 1e9 (committed resolution 0.05 m) was refused as
            // "grid.width_m".
            let mut c = committed();
            let too_far = cells * 1_048_576.0 * c.grid.resolution_m;
            let field = if wide {
                c.grid.width_m = too_far;
                "grid.width_m"
            } else {
                c.grid.height_m = too_far;
                "grid.height_m"
            };
            prop_assert_eq!(c.validate(), Err(ConfigError { field }));
        }
    }
}
