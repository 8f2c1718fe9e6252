//! The simulated trials behind issue 8's figure: global relocalization in a saved context map,
//! from an unknown pose (success ≥ 95 %, time ≤ 30 s).
//!
//! One trial: a seeded random start in the world's free space (reachable from home, at least
//! [`TrialOptions::clearance_m`] from every obstacle, any heading); the simulator started there;
//! the robot turns in place at [`TrialOptions::turn_rate_rps`] for one full turn (measured by its
//! own odometry), collecting lidar scans (robot-frame hit points) and text sightings, each with
//! the odometry at its time; then [`relocalize`]. When the answer is not accepted and a further
//! turn still ends within [`TrialOptions::budget_s`], the robot turns once more and tries again
//! with everything gathered ([`TrialOptions::max_turns`]); the last answer is declared either
//! way.
//!
//! **Success** is an *accepted* answer whose pose, at the last scan, is within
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
    Relocalization, RelocalizationError, RelocalizationParams, ScanSample, TextSample, relocalize,
};
use crate::settings::Settings;
use crate::sim_run::{SimRunError, load_sim_config};
use contextslam_core::geometry::{Pose2, wrap_angle};
use contextslam_core::laser_scan::{BeamReading, ScanGeometry};
use contextslam_core::occupancy_grid::LOG_ODDS_UNIT;
use contextslam_core::rng::SlamRng;
use contextslam_core::tile_arena::{TILE_CELLS, TILE_SIDE};
use contextslam_hal::{DifferentialBase, Lidar, TextCamera, TextSighting, VelocityCommand};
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
    /// Turn rate of the turn in place (rad/s): slow enough that the 5 Hz text camera, ±1 rad
    /// wide, sees every sign in range ≈ 16 times per turn.
    pub turn_rate_rps: f32,
    /// Most turns (each ends with an attempt).
    pub max_turns: u32,
    /// Simulated-time budget (s): a further turn is started only if it ends within it.
    pub budget_s: f64,
    /// Pass the text sightings to the method (false: the laser alone, to show the ambiguity).
    pub use_text: bool,
    /// Least distance of a start from every wall, shelf and pillar (m).
    pub clearance_m: f32,
}

impl Default for TrialOptions {
    fn default() -> Self {
        TrialOptions {
            params: RelocalizationParams::default(),
            turn_rate_rps: 0.6,
            max_turns: 2,
            budget_s: 30.0,
            use_text: true,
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
    if !(options.turn_rate_rps.is_finite() && options.turn_rate_rps > 0.0) {
        return Err(TrialError::BadOption("turn_rate_rps"));
    }
    if !(options.budget_s.is_finite() && options.budget_s > 0.0) {
        return Err(TrialError::BadOption("budget_s"));
    }
    if options.max_turns == 0 {
        return Err(TrialError::BadOption("max_turns"));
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

/// Robot-frame hit points of one scan: finite ranges within the lidar's limits, through the
/// sensor's mounting pose.
fn scan_points(geometry: &ScanGeometry, readings: &[BeamReading]) -> Vec<[f32; 2]> {
    readings
        .iter()
        .enumerate()
        .filter_map(|(k, r)| match r {
            BeamReading::Range(d)
                if d.is_finite() && *d >= geometry.min_range && *d <= geometry.max_range =>
            {
                let a = geometry.angle_min + k as f32 * geometry.angle_increment;
                let (s, c) = a.sin_cos();
                Some(geometry.sensor_pose.transform_point([d * c, d * s]))
            }
            _ => None,
        })
        .collect()
}

fn one_trial(
    mut sim: Sim,
    grid: &DenseGrid,
    landmarks: &[SavedLandmark],
    start: Pose2,
    options: &TrialOptions,
    trial: usize,
) -> Result<RelocalizationTrial, TrialError> {
    let geometry = sim.geometry();
    let dt_us = sim.config().physics_dt_us.max(1);
    let budget_us = (options.budget_s * 1e6) as i64;
    let turn = 2.0 * PI;
    // Time of one turn (with a margin for the acceleration), to decide whether another fits.
    let turn_us = (f64::from(turn / options.turn_rate_rps) * 1e6 * 1.05) as i64;
    let mut readings = vec![BeamReading::NoReturn; contextslam_sim::sensors::MAX_BEAMS];
    let mut sightings = vec![TextSighting::default(); sim.config().camera_queue.max(1)];
    let mut scans: Vec<ScanSample> = Vec::new();
    let mut texts: Vec<TextSample> = Vec::new();
    let mut odometry: Option<Pose2> = None;
    let mut turned = 0.0f32;
    let mut turns = 0u32;
    let mut truth_at_scan = start;
    let mut time_at_scan = 0i64;
    let spin = VelocityCommand {
        linear_mps: 0.0,
        angular_rps: options.turn_rate_rps,
    };
    // A finite command is always taken; an error here would be a simulator bug, and the turn
    // would then simply not happen (the trial fails, it does not stop the others).
    let _ = sim.send_velocity(spin);
    let max_steps = budget_us / dt_us + 1;
    let mut declared: Option<(Relocalization, f64)> = None;
    for _ in 0..max_steps {
        sim.step();
        if let Ok(Some(o)) = sim.poll_odometry() {
            if let Some(prev) = odometry {
                turned += wrap_angle(o.pose.theta - prev.theta).abs();
            }
            odometry = Some(o.pose);
        }
        let Some(odo) = odometry else { continue };
        if let Ok(Some(header)) = sim.poll_scan(&mut readings) {
            scans.push(ScanSample {
                odometry: odo,
                points: scan_points(&geometry, readings.get(..header.beams).unwrap_or(&[])),
            });
            truth_at_scan = sim.truth();
            time_at_scan = sim.time().micros();
        }
        if let Ok(polled) = sim.poll_texts(&mut sightings) {
            for s in sightings.iter().take(polled.written) {
                texts.push(TextSample {
                    odometry: odo,
                    text: s.text.as_str().to_owned(),
                    measurement: s.measurement,
                });
            }
        }
        let done_turns = (turned / turn) as u32;
        if done_turns > turns && !scans.is_empty() {
            turns = done_turns;
            let used: &[TextSample] = if options.use_text { &texts } else { &[] };
            let t0 = std::time::Instant::now();
            let answer = relocalize(grid, landmarks, &scans, used, &options.params)
                .map_err(|source| TrialError::Relocalization { trial, source })?;
            let compute_ms = t0.elapsed().as_secs_f64() * 1e3;
            let another_fits = sim.time().micros() + turn_us <= budget_us;
            declared = Some((answer, compute_ms));
            if answer.accepted || turns >= options.max_turns || !another_fits {
                break;
            }
        }
    }
    let _ = sim.send_velocity(VelocityCommand::STOP);
    let Some((answer, compute_ms)) = declared else {
        // The budget ended before one turn: the last scans are used as they are.
        let used: &[TextSample] = if options.use_text { &texts } else { &[] };
        let t0 = std::time::Instant::now();
        let answer = relocalize(grid, landmarks, &scans, used, &options.params)
            .map_err(|source| TrialError::Relocalization { trial, source })?;
        return Ok(judge(
            start,
            answer,
            truth_at_scan,
            time_at_scan,
            t0.elapsed().as_secs_f64() * 1e3,
            turns,
        ));
    };
    Ok(judge(
        start,
        answer,
        truth_at_scan,
        time_at_scan,
        compute_ms,
        turns,
    ))
}

fn judge(
    start: Pose2,
    answer: Relocalization,
    truth: Pose2,
    time_us: i64,
    compute_ms: f64,
    turns: u32,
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
