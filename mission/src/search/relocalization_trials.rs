//! The simulated trials behind issue 8's figure: global relocalization in a saved context map,
//! from an unknown pose (success ≥ 95 %, time ≤ 30 s).
//!
//! One trial: a seeded random start in the world's free space (reachable from home, at least
//! [`TrialOptions::clearance_m`] from every obstacle, any heading); the simulator started there;
//! the robot relocalizes as it would on a real base, by [`turn_and_relocalize`]: it turns in
//! place ([`TurnOptions`]), collecting lidar scans and text sightings with the odometry of their
//! time, calls [`relocalize`](crate::search::relocalization::relocalize) after each full turn
//! until an answer is accepted or the turns or the budget run out, and comes to rest.
//!
//! **Success** is an *accepted* answer whose pose, once the robot is at rest, is within
//! [`POSITION_TOLERANCE_M`] and [`HEADING_TOLERANCE_RAD`] of the simulator's truth: a robot does
//! not act on an answer it did not accept, so a right guess that was not accepted is not a
//! success (it is counted in [`RelocalizationTrial::correct`]). **time_s** is the simulated time
//! from the start to the last scan of the declared attempt; the computation itself takes
//! [`RelocalizationTrial::compute_ms`] of wall time on top (measured, not simulated, so that the
//! trials stay deterministic).
//!
//! [`surveyed_map`] builds a saved map straight from a world's geometry (for tests and trials
//! that must not wait for a search to map the store first).

use crate::context_map_file::{DenseGrid, MapFileError, SavedLandmark, SavedMap, SavedTile};
use crate::search::relocalization::{
    Relocalization, RelocalizationError, RelocalizationParams, TurnOptions, turn_and_relocalize,
};
use crate::settings::Settings;
use crate::sim_run::{SimRunError, load_sim_config};
use contextslam_core::geometry::{Pose2, wrap_angle};
use contextslam_core::occupancy_grid::LOG_ODDS_UNIT;
use contextslam_core::rng::SlamRng;
use contextslam_core::tile_arena::{TILE_CELLS, TILE_SIDE};
use contextslam_sim::sensors::{SensorError, text_targets};
use contextslam_sim::sim::{Sim, SimConfig, SimError};
use contextslam_sim::store_generator::FreeSpace;
use contextslam_sim::world::{World, point_segment_distance};
use std::f32::consts::PI;
use std::path::Path;

/// Largest position error of a success (m).
pub const POSITION_TOLERANCE_M: f32 = 0.3;
/// Largest heading error of a success (rad).
pub const HEADING_TOLERANCE_RAD: f32 = 0.1;

/// Most start poses drawn per trial before giving up (the world has no admissible free space).
const START_ATTEMPTS: usize = 100_000;

/// How the trials run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialOptions {
    /// The method's parameters.
    pub params: RelocalizationParams,
    /// How the robot turns and when it declares.
    pub turn: TurnOptions,
    /// Least distance of a start from every wall, shelf and pillar (m).
    pub clearance_m: f32,
}

impl Default for TrialOptions {
    fn default() -> Self {
        TrialOptions {
            params: RelocalizationParams::default(),
            turn: TurnOptions::default(),
            clearance_m: 0.4,
        }
    }
}

/// One trial's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelocalizationTrial {
    /// The true start pose `[x, y, θ]`.
    pub start: [f32; 3],
    /// Position error of the declared pose at the last scan (m).
    pub error_m: f32,
    /// Heading error (rad, absolute).
    pub error_rad: f32,
    /// Accepted and within both tolerances.
    pub success: bool,
    /// Within both tolerances, accepted or not.
    pub correct: bool,
    /// Simulated time from the start to the last scan of the declared attempt (s).
    pub time_s: f64,
    /// Whether the declared answer was accepted.
    pub accepted: bool,
    /// Wall time of the declared attempt's [`relocalize`] (ms).
    pub compute_ms: f64,
    /// Turns made.
    pub turns: u32,
    /// Probes driven between them.
    pub probes: u32,
    /// The declared answer.
    pub answer: Relocalization,
}

/// What a set of trials adds up to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialSummary {
    /// Trials.
    pub trials: usize,
    /// Fraction of successes.
    pub success_rate: f64,
    /// Fraction accepted.
    pub accepted_rate: f64,
    /// Fraction within tolerance, accepted or not.
    pub correct_rate: f64,
    /// Accepted but wrong: the dangerous outcome.
    pub false_accepts: usize,
    /// Mean and largest `time_s`.
    pub mean_time_s: f64,
    /// Largest `time_s`.
    pub max_time_s: f64,
    /// Mean and largest `compute_ms`.
    pub mean_compute_ms: f64,
    /// Largest `compute_ms`.
    pub max_compute_ms: f64,
}

impl TrialSummary {
    /// The summary of `trials` (all zero for none).
    #[must_use]
    pub fn of(trials: &[RelocalizationTrial]) -> TrialSummary {
        let n = trials.len();
        let frac = |f: &dyn Fn(&RelocalizationTrial) -> bool| {
            if n == 0 {
                0.0
            } else {
                trials.iter().filter(|t| f(t)).count() as f64 / n as f64
            }
        };
        let mean = |f: &dyn Fn(&RelocalizationTrial) -> f64| {
            if n == 0 {
                0.0
            } else {
                trials.iter().map(f).sum::<f64>() / n as f64
            }
        };
        let max =
            |f: &dyn Fn(&RelocalizationTrial) -> f64| trials.iter().map(f).fold(0.0, f64::max);
        TrialSummary {
            trials: n,
            success_rate: frac(&|t| t.success),
            accepted_rate: frac(&|t| t.accepted),
            correct_rate: frac(&|t| t.correct),
            false_accepts: trials.iter().filter(|t| t.accepted && !t.correct).count(),
            mean_time_s: mean(&|t| t.time_s),
            max_time_s: max(&|t| t.time_s),
            mean_compute_ms: mean(&|t| t.compute_ms),
            max_compute_ms: max(&|t| t.compute_ms),
        }
    }
}

/// Why trials could not run.
#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    /// The simulator configuration.
    #[error(transparent)]
    SimConfig(#[from] SimRunError),
    /// The simulator could not be built.
    #[error("trial {trial}: the simulator cannot be built: {source}")]
    Sim {
        /// The trial.
        trial: usize,
        /// Why.
        source: SimError,
    },
    /// The map.
    #[error(transparent)]
    Map(#[from] MapFileError),
    /// The world's text cannot be read.
    #[error("the world's text: {0}")]
    Text(#[from] SensorError),
    /// No admissible start pose.
    #[error(
        "no start pose reachable from home and {clearance_m} m clear of obstacles found in {START_ATTEMPTS} draws"
    )]
    NoStart {
        /// The clearance asked for.
        clearance_m: f32,
    },
    /// The method refused its input.
    #[error("trial {trial}: relocalization: {source}")]
    Relocalization {
        /// The trial.
        trial: usize,
        /// Why.
        source: RelocalizationError,
    },
    /// An option out of range.
    #[error("trial option `{0}` out of range")]
    BadOption(&'static str),
}

/// Runs `trials` trials in `world` with `map`, the committed simulator configuration and the
/// default [`TrialOptions`]. Deterministic from `seed` (except `compute_ms`).
///
/// # Errors
/// [`TrialError`].
pub fn run_relocalization_trials(
    settings: &Settings,
    world: &World,
    map: &SavedMap,
    trials: usize,
    seed: u64,
) -> Result<Vec<RelocalizationTrial>, TrialError> {
    let sim_config = load_sim_config(None)?;
    run_relocalization_trials_with(
        settings,
        &sim_config,
        world,
        map,
        trials,
        seed,
        &TrialOptions::default(),
    )
}

/// As [`run_relocalization_trials`], with the simulator configuration and the options given.
///
/// # Errors
/// [`TrialError`].
pub fn run_relocalization_trials_with(
    settings: &Settings,
    sim_config: &SimConfig,
    world: &World,
    map: &SavedMap,
    trials: usize,
    seed: u64,
    options: &TrialOptions,
) -> Result<Vec<RelocalizationTrial>, TrialError> {
    let t = &options.turn;
    if !(t.turn_rate_rps.is_finite() && t.turn_rate_rps > 0.0) {
        return Err(TrialError::BadOption("turn.turn_rate_rps"));
    }
    if !(t.budget_s.is_finite() && t.budget_s > 0.0) {
        return Err(TrialError::BadOption("turn.budget_s"));
    }
    if t.max_turns == 0 {
        return Err(TrialError::BadOption("turn.max_turns"));
    }
    if !(options.clearance_m.is_finite() && options.clearance_m >= 0.0) {
        return Err(TrialError::BadOption("clearance_m"));
    }
    let grid = map.finest_grid(&settings.slam)?;
    let free = FreeSpace::new(world, 0.05, options.clearance_m);
    let reach = free.reachable_from([world.home[0], world.home[1]]);
    let mut master = SlamRng::from_seed(seed);
    let mut out = Vec::with_capacity(trials);
    for trial in 0..trials {
        let start = draw_start(world, &reach, &mut master, options.clearance_m)?;
        let world_seed = master.next_u64();
        let mut cfg = *sim_config;
        cfg.start = Some(start);
        let sim =
            Sim::new(world, cfg, world_seed).map_err(|source| TrialError::Sim { trial, source })?;
        out.push(one_trial(
            sim,
            &grid,
            &map.landmarks,
            start,
            options,
            trial,
        )?);
    }
    Ok(out)
}

fn draw_start(
    world: &World,
    reach: &contextslam_sim::store_generator::Reachable,
    rng: &mut SlamRng,
    clearance_m: f32,
) -> Result<Pose2, TrialError> {
    let b = world.bounds;
    for _ in 0..START_ATTEMPTS {
        let x = b[0] + (b[2] - b[0]) * rng.uniform();
        let y = b[1] + (b[3] - b[1]) * rng.uniform();
        let theta = -PI + 2.0 * PI * rng.uniform();
        // The free-space raster is checked at its cell's centre; the exact distance too, so a
        // start is never closer than asked.
        if reach.contains([x, y]) && world.obstacle_distance([x, y]) >= clearance_m {
            return Ok(Pose2::new(x, y, theta));
        }
    }
    Err(TrialError::NoStart { clearance_m })
}

fn one_trial(
    mut sim: Sim,
    grid: &DenseGrid,
    landmarks: &[SavedLandmark],
    start: Pose2,
    options: &TrialOptions,
    trial: usize,
) -> Result<RelocalizationTrial, TrialError> {
    let d = turn_and_relocalize(&mut sim, grid, landmarks, &options.params, &options.turn)
        .map_err(|source| TrialError::Relocalization { trial, source })?;
    let declared = d.answer.frame.compose(&d.odometry);
    let answer = Relocalization {
        pose: declared,
        ..d.answer
    };
    Ok(judge(
        start,
        answer,
        sim.truth(),
        d.time_us,
        d.compute_ms,
        (d.turns, d.probes),
    ))
}

fn judge(
    start: Pose2,
    answer: Relocalization,
    truth: Pose2,
    time_us: i64,
    compute_ms: f64,
    (turns, probes): (u32, u32),
) -> RelocalizationTrial {
    let error_m = (answer.pose.x - truth.x).hypot(answer.pose.y - truth.y);
    let error_rad = wrap_angle(answer.pose.theta - truth.theta).abs();
    let correct = error_m <= POSITION_TOLERANCE_M && error_rad <= HEADING_TOLERANCE_RAD;
    RelocalizationTrial {
        start: [start.x, start.y, start.theta],
        error_m,
        error_rad,
        success: correct && answer.accepted,
        correct,
        time_s: time_us as f64 * 1e-6,
        accepted: answer.accepted,
        compute_ms,
        turns,
        probes,
        answer,
    }
}

/// A saved map of `world` made from its geometry rather than by a search: the finest grid
/// level with every cell within ¾ of a cell of a wall, a shelf's edge or a pillar occupied
/// (saturated, as a well-seen wall is), every cell reachable from home free (saturated), shelf
/// interiors and the outside unknown — what a lidar sees of a store; and one landmark per
/// distinct (string, place) of the world's signs and posters, with a 5 cm standard deviation
/// (about what a search's EKFs reach after tens of sightings). Laid out, like a search's map, on
/// the pyramid centred on home, with the configuration's hash; only level 0 is filled (all that
/// [`SavedMap::finest_grid`] reads).
///
/// # Errors
/// [`TrialError::Map`] if no pyramid fits or the result does not validate; [`TrialError::Text`]
/// for bad strings.
pub fn surveyed_map(settings: &Settings, world: &World) -> Result<SavedMap, TrialError> {
    let slam = &settings.slam;
    let center = [world.home[0], world.home[1]];
    let invalid = |problem: String| MapFileError::Invalid {
        path: "surveyed".into(),
        field: "center".into(),
        problem,
    };
    let pyramid = slam
        .pyramid(center)
        .map_err(|e| invalid(format!("no map pyramid can be laid out there: {e:?}")))?;
    let layout = *pyramid
        .layout(0)
        .ok_or_else(|| invalid("the pyramid has no level 0".into()))?;
    let level0 = pyramid.level_range(0);
    let res = layout.resolution();
    let origin = layout.origin();
    let (cells_x, cells_y) = (layout.cells_x() as usize, layout.cells_y() as usize);
    let tiles_x = layout.tiles_x() as usize;
    let saturated = (slam.grid.clamp_log_odds / LOG_ODDS_UNIT)
        .round()
        .clamp(1.0, 127.0) as i8;
    // Cells blocked within one cell of an obstacle, so a thin wall closes the free space.
    let reach = FreeSpace::new(world, res, res).reachable_from(center);
    let edges: Vec<([f32; 2], [f32; 2])> = world
        .walls
        .iter()
        .map(|w| (w.a, w.b))
        .chain(world.shelves.iter().flat_map(|s| {
            let c = s.corners();
            [(c[0], c[1]), (c[1], c[2]), (c[2], c[3]), (c[3], c[0])]
        }))
        .collect();
    let near = 0.75 * res;
    let b = world.bounds;
    let to_cell = |v: f32, o: f32, n: usize| (((v - o) / res).floor().max(0.0) as usize).min(n - 1);
    let (i0, i1) = (
        to_cell(b[0] - res, origin[0], cells_x),
        to_cell(b[2] + res, origin[0], cells_x),
    );
    let (j0, j1) = (
        to_cell(b[1] - res, origin[1], cells_y),
        to_cell(b[3] + res, origin[1], cells_y),
    );
    let mut tiles: std::collections::BTreeMap<usize, Vec<i8>> = std::collections::BTreeMap::new();
    for j in j0..=j1 {
        for i in i0..=i1 {
            let p = [
                origin[0] + (i as f32 + 0.5) * res,
                origin[1] + (j as f32 + 0.5) * res,
            ];
            let occupied = edges
                .iter()
                .any(|(a, e)| point_segment_distance(p, *a, *e) <= near)
                || world.pillars.iter().any(|c| {
                    ((p[0] - c.center[0]).hypot(p[1] - c.center[1]) - c.radius).abs() <= near
                });
            let value = if occupied {
                saturated
            } else if reach.contains(p) {
                -saturated
            } else {
                continue;
            };
            let (tx, ty) = (i / TILE_SIDE, j / TILE_SIDE);
            let index = level0.start + ty * tiles_x + tx;
            let tile = tiles.entry(index).or_insert_with(|| vec![0; TILE_CELLS]);
            if let Some(c) = tile.get_mut((j % TILE_SIDE) * TILE_SIDE + i % TILE_SIDE) {
                *c = value;
            }
        }
    }
    let mut landmarks: Vec<SavedLandmark> = Vec::new();
    for t in text_targets(world)? {
        let mean = [t.position[0], t.position[1]];
        if !landmarks.iter().any(|l| l.text == t.text && l.mean == mean) {
            landmarks.push(SavedLandmark {
                text: t.text,
                mean,
                cov: [0.0025, 0.0, 0.0025],
                observations: 1,
                seen_from: None,
            });
        }
    }
    let map = SavedMap {
        config_hash: settings.hash(),
        resolution_m: slam.grid.resolution_m,
        center,
        home: world.home,
        visits: 1,
        tiles: tiles
            .into_iter()
            .map(|(index, cells)| SavedTile {
                index: index as u32,
                cells,
            })
            .collect(),
        landmarks,
        aisles: Vec::new(),
        products: Vec::new(),
    };
    map.validate(Path::new("surveyed"))?;
    map.check_config(slam, &settings.hash(), Path::new("surveyed"))?;
    Ok(map)
}
