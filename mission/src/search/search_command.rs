//! `contextslam search`: one product search in the simulator, end to end — the robot at home in
//! a store it has never seen, a shopping list, the mission loop until it is done, then the
//! report (`report.json`), the result table and the pictures.

use crate::atomic_file::{OutputError, write_atomic};
use crate::context_map_file::{MapFileError, SavedMap};
use crate::foxglove_live::LiveOptions;
use crate::mcap_recording::{RecordError, Recorded, Recorder};
use crate::pose2d::Pose2d;
use crate::search::catalogue::{
    Catalogue, CatalogueError, Query, QueryError, default_catalogue_path,
};
use crate::search::context_map_svg::ContextMapPicture;
use crate::search::host::SimHost;
use crate::search::mission_loop::{
    AisleReport, MissionConfig, MissionError, TICK_US, run_mission_recorded,
};
use crate::search::relocalization::{RelocalizationParams, TurnOptions, turn_and_relocalize};
use crate::settings::Settings;
use crate::sim_run::{SimRunError, load_sim_config, load_world};
use crate::timestamp::Timestamp;
use crate::tum::write_tum;
use contextslam_core::Pose2;
use contextslam_sim::search_judge::{JudgeError, SearchJudge, Verdict};
use contextslam_sim::sim::{Sim, SimError};
use contextslam_sim::store_generator::{StoreParams, generate_store};
use contextslam_sim::world::World;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The bare command's list: three of §5.2.1's four products.
pub const DEFAULT_PRODUCTS: &[&str] = &["tea", "cereal", "pasta"];

/// Options of one search.
#[derive(Clone, Debug)]
pub struct SearchOptions {
    /// A built-in world, `generated:SEED`, or a world file.
    pub world: String,
    /// The shopping list.
    pub products: Vec<String>,
    /// Shoppers (built-in stores and generated stores only): replaces the world's people.
    pub people: Option<usize>,
    /// The filter's seed.
    pub seed: u64,
    /// The world's seed (sensor noise, people).
    pub world_seed: u64,
    /// Simulated-time limit (s); the mission's own budget ends it first.
    pub max_seconds: f64,
    /// The product catalogue.
    pub catalogue: Option<PathBuf>,
    /// The simulator configuration.
    pub sim_config: Option<PathBuf>,
    /// Weight scans by the leg detector.
    pub legs: bool,
    /// The lidar falls silent at this time (s): the fault of the safe-stop test.
    pub lidar_dies_at_s: Option<f64>,
    /// Draw progress and print what is found.
    pub progress: bool,
    /// Start from this saved context map (the second visit).
    pub map: Option<PathBuf>,
    /// Change the store first: random changes drawn from this seed (`--change SEED`).
    pub change: Option<u64>,
    /// Change the store first by the world file's own `[[changes]]` (`--changed`).
    pub apply_changes: bool,
    /// Put the robot here `[x, y, θ]` instead of at home, without telling it: it relocalizes
    /// globally in the saved map (`--start`; needs `map`).
    pub start: Option<[f32; 3]>,
    /// Record the mission to this MCAP file for Foxglove Studio (`--record FILE`; see
    /// [`crate::mcap_recording`]).
    pub record: Option<PathBuf>,
    /// Serve the same live to Foxglove (`--live [ADDR]`; see [`crate::foxglove_live`]).
    pub live: Option<LiveOptions>,
    /// Pace the simulation to the wall clock (`--realtime`), for watching it live.
    pub realtime: bool,
    /// Where the robot's strings come from (`--perception`).
    pub perception: Perception,
}

/// The text camera of a search.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Perception {
    /// The simulator's camera: the strings legible from the robot's pose, with noise.
    #[default]
    Geometric,
    /// Rendered frames: RGB-D read by Tesseract as the text camera
    /// (`search::image_text_camera`), RGB searched by the AprilTag detector as the tag camera
    /// (`search::image_tag_camera`); the `ocr` and `apriltag` features.
    Images,
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions {
            world: "store-like".into(),
            products: DEFAULT_PRODUCTS.iter().map(|s| (*s).to_owned()).collect(),
            people: None,
            seed: 1,
            world_seed: 1,
            max_seconds: 2400.0,
            catalogue: None,
            sim_config: None,
            legs: true,
            lidar_dies_at_s: None,
            progress: false,
            map: None,
            change: None,
            apply_changes: false,
            start: None,
            record: None,
            live: None,
            realtime: false,
            perception: Perception::Geometric,
        }
    }
}

#[cfg(all(feature = "ocr", feature = "apriltag"))]
fn image_camera_stats(host: &SimHost) -> Option<serde_json::Value> {
    host.image_text
        .as_ref()
        .and_then(|c| serde_json::to_value(&c.stats).ok())
}

#[cfg(all(feature = "ocr", feature = "apriltag"))]
fn image_tag_camera_stats(host: &SimHost) -> Option<serde_json::Value> {
    host.image_tags
        .as_ref()
        .and_then(|c| serde_json::to_value(&c.stats).ok())
}

#[cfg(not(all(feature = "ocr", feature = "apriltag")))]
fn image_camera_stats(_host: &SimHost) -> Option<serde_json::Value> {
    None
}

#[cfg(not(all(feature = "ocr", feature = "apriltag")))]
fn image_tag_camera_stats(_host: &SimHost) -> Option<serde_json::Value> {
    None
}

/// Why a search could not run.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    /// The world could not be had.
    #[error(transparent)]
    World(#[from] SimRunError),
    /// A generated or re-peopled store could not be built.
    #[error("--world {world}: {message}")]
    Store {
        /// What was asked.
        world: String,
        /// Why.
        message: String,
    },
    /// `--people` for a world file.
    #[error(
        "--people applies to the built-in stores and generated:SEED, not to `{0}` (put people in the world file)"
    )]
    PeopleForFile(String),
    /// The catalogue could not be read.
    #[error(transparent)]
    Catalogue(#[from] CatalogueError),
    /// The shopping list does not resolve.
    #[error(transparent)]
    Query(#[from] QueryError),
    /// The simulator could not be built.
    #[error("the simulator cannot be built: {0}")]
    Sim(#[from] SimError),
    /// The referee could not be set up.
    #[error(transparent)]
    Judge(#[from] JudgeError),
    /// The mission failed.
    #[error(transparent)]
    Mission(#[from] MissionError),
    /// An option is out of range.
    #[error("{0}")]
    BadOption(String),
    /// An output could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The saved map cannot be read or written.
    #[error("--map: {0}")]
    Map(#[from] MapFileError),
    /// Global relocalization gave no pose clear enough to act on: the robot stays where it is.
    #[error(
        "--start: the robot could not tell where it is in the saved map after {turns} turns ({time_s:.1} s): {reason}"
    )]
    NotRelocalized {
        /// Turns made.
        turns: u32,
        /// Time spent (s).
        time_s: f64,
        /// Why.
        reason: String,
    },
    /// The recording (`--record`) could not be written, or the live server (`--live`) could
    /// not start.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The output directory cannot be created.
    #[error("cannot create the output directory `{}`: {source}", path.display())]
    OutDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Tick compute statistics (ms).
#[derive(Clone, Debug, Default, Serialize)]
pub struct TickStats {
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub max: f64,
    /// Samples.
    pub count: usize,
}

impl TickStats {
    /// Of the samples.
    #[must_use]
    pub fn of(samples: &[f64]) -> TickStats {
        if samples.is_empty() {
            return TickStats::default();
        }
        let mut v = samples.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        TickStats {
            median: at(0.5),
            p95: at(0.95),
            max: at(1.0),
            count: v.len(),
        }
    }
}

/// `tick_ms` of the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TickReport {
    /// Median over the control ticks that did not apply a new map (ms).
    pub median: f64,
    /// 95th percentile of the same (ms).
    pub p95: f64,
    /// Largest of the same (ms).
    pub max: f64,
    /// Ticks (of all) whose compute exceeded the 100 ms period.
    pub deadline_misses: u64,
    /// Ticks that applied a new map from the filter (and re-planned on it), reported apart.
    pub map_ticks: TickStats,
    /// The filter's own compute per update, on its thread (ms).
    pub filter_update: TickStats,
    /// Waits of the control loop for the filter thread (ms): nonzero when the filter did not
    /// keep up with the 100 ms lidar period.
    pub filter_wait: TickStats,
}

/// One list item in the report.
#[derive(Clone, Debug, Serialize)]
pub struct ProductReport {
    /// As listed.
    pub name: String,
    /// Judged found.
    pub found: bool,
    /// Judged attempts.
    pub attempts: u32,
    /// Judged time from the start to found (s).
    pub time_s: Option<f64>,
}

/// `report.json`.
#[derive(Clone, Debug, Serialize)]
pub struct SearchReport {
    /// The world.
    pub world: String,
    /// Shoppers in it.
    pub people: usize,
    /// The list, judged.
    pub products: Vec<ProductReport>,
    /// Start to back home, or to the end (s).
    pub total_time_s: f64,
    /// Ended within the goal tolerance of home, by the referee.
    pub returned_home: bool,
    /// The deliberation's own account of getting home.
    pub believed_home: bool,
    /// Distance driven (m).
    pub distance_m: f64,
    /// Collisions (referee).
    pub collisions: u64,
    /// Contacts people made with a still robot (referee).
    pub person_contacts: u64,
    /// Least clearance between the robot's footprint and a person (m); null without people.
    pub min_person_clearance_m: Option<f32>,
    /// Reports of a product that the truth contradicts.
    pub false_reports: u64,
    /// The final deliberation state.
    pub terminal_state: String,
    /// Control tick compute.
    pub tick_ms: TickReport,
    /// The aisles found, with their context.
    pub aisles: Vec<AisleReport>,
    /// Text landmarks in the final map.
    pub landmarks: usize,
    /// Navigation goals by kind.
    pub goals: GoalCounts,
    /// Plans that failed.
    pub plan_failures: u64,
    /// Plans of an aisle traverse that went round something blocking the aisle.
    pub detours: u64,
    /// QP solves that ended in braking.
    pub brakes: u64,
    /// Recoveries from a local controller stuck before its path (slow pure pursuit).
    pub recoveries: u64,
    /// Ticks in which the gate zeroed the command.
    pub gate_stops: u64,
    /// RMSE of the estimated path against the truth (m), every tick.
    pub localization_rmse_m: f64,
    /// Seeds.
    pub seed: u64,
    /// World seed.
    pub world_seed: u64,
    /// Wall time (s).
    pub wall_seconds: f64,
    /// The filter configuration's hash.
    pub config_hash: String,
    /// Device errors (first few).
    pub device_errors: Vec<String>,
    /// Final velocity command (m/s, rad/s).
    pub final_command: (f32, f32),
    /// Final true speed (m/s).
    pub final_speed_mps: f32,
    /// The saved map's visits before this one (0: a blind search).
    pub visits_before: u32,
    /// What this visit made of the saved map (only with `--map`).
    pub revisit: Option<RevisitReport>,
    /// Global relocalization at the start (only with `--start`).
    pub relocalization: Option<RelocalizationReport>,
    /// Where the strings came from.
    pub perception: Perception,
    /// With `--perception images`: frames, strings and times of the image camera
    /// (`search::image_text_camera::ImageCameraStats`).
    pub image_camera: Option<serde_json::Value>,
    /// With `--perception images`: frames, tags and times of the image tag camera
    /// (`search::image_tag_camera::ImageTagCameraStats`).
    pub image_tag_camera: Option<serde_json::Value>,
}

/// `report.json` → `relocalization`: how the robot found itself in the saved map.
#[derive(Clone, Debug, Serialize)]
pub struct RelocalizationReport {
    /// Time from the start to the declared pose (s).
    pub time_s: f64,
    /// Turns in place.
    pub turns: u32,
    /// The declared pose `[x, y, θ]` (map frame).
    pub pose: [f32; 3],
    /// Its position error against the truth (m; the simulator's referee).
    pub error_m: f32,
    /// Its heading error (rad).
    pub error_rad: f32,
    /// Wall time of the method (ms).
    pub compute_ms: f64,
}

/// `report.json` → `revisit`: what a second visit confirmed and contradicted.
#[derive(Clone, Debug, Serialize)]
pub struct RevisitReport {
    /// Saved landmarks: no evidence against them.
    pub landmarks_kept: usize,
    /// … read again at their place.
    pub landmarks_confirmed: usize,
    /// … weakened (their place looked at, their string not read).
    pub landmarks_weakened: usize,
    /// … removed.
    pub landmarks_removed: usize,
    /// Remembered products not checked.
    pub products_remembered: usize,
    /// … seen again.
    pub products_confirmed: usize,
    /// … not where remembered: forgotten.
    pub products_forgotten: usize,
}

/// Navigation goals by kind.
#[derive(Clone, Debug, Serialize)]
pub struct GoalCounts {
    /// Frontier goals.
    pub frontier: u32,
    /// Aisle entrances.
    pub aisle_entrance: u32,
    /// Aisle traversals.
    pub traverse: u32,
    /// Home.
    pub home: u32,
}

/// A finished search: the report and what the pictures need.
pub struct SearchRun {
    /// The report.
    pub report: SearchReport,
    /// The referee's verdict.
    pub verdict: Verdict,
    /// The true path.
    pub truth: Vec<(i64, f32, f32, f32)>,
    /// The estimated path.
    pub estimate: Vec<(i64, Pose2)>,
    /// The final map.
    pub final_map: Option<crate::map_output::OccupancyImage>,
    /// The last planning snapshot's landmarks.
    pub landmarks: Vec<(String, [f32; 2], f32)>,
    /// The world's home.
    pub home: [f32; 2],
    /// Where each found item was found (estimate).
    pub found_at: Vec<(String, [f32; 2])>,
    /// The mission trace.
    pub trace: Vec<crate::search::mission_loop::TraceRow>,
    /// The context map to save for the next visit.
    pub updated_map: SavedMap,
    /// What the visit made of the saved map.
    pub visit: crate::search::revisit::VisitMemory,
    /// Laser scans the mission loop took from the lidar.
    pub scans: u64,
    /// The MCAP recording (with `record`) and the live server's summary (with `live`).
    pub recording: Option<Recorded>,
}

/// The world of a search.
///
/// # Errors
/// [`SearchError`] for an unknown world or bad `--people`.
pub fn search_world(world: &str, people: Option<usize>) -> Result<World, SearchError> {
    let store_err = |message: String| SearchError::Store {
        world: world.to_owned(),
        message,
    };
    if let Some(seed) = world.strip_prefix("generated:") {
        let seed: u64 = seed
            .parse()
            .map_err(|_| store_err("generated:SEED needs an integer seed".into()))?;
        let params = StoreParams::random(seed, people.unwrap_or(0));
        return generate_store(&params, seed).map_err(|e| store_err(e.to_string()));
    }
    let params = match world {
        "store-like" | "store-like-people" => Some(StoreParams::store_like(0)),
        "real-store" | "real-store-people" => Some(StoreParams::real_store(0)),
        _ => None,
    };
    match (people, params) {
        (None, _) => Ok(load_world(world)?),
        (Some(n), Some(mut p)) => {
            p.shoppers = n;
            let seed = contextslam_sim::builtin_worlds::seed(world).unwrap_or(1);
            let mut w = generate_store(&p, seed).map_err(|e| store_err(e.to_string()))?;
            if n > 0 {
                w.name = format!("{}-{n}-people", world.trim_end_matches("-people"));
            }
            Ok(w)
        }
        (Some(_), None) => Err(SearchError::PeopleForFile(world.to_owned())),
    }
}

/// The store as this visit finds it: `options.change` draws random changes (a re-arranged
/// store: signs swapped or repainted, products and shelves moved), `options.apply_changes`
/// applies the world file's own `[[changes]]`.
///
/// # Errors
/// [`SearchError::Store`] when the changes cannot be drawn or applied (naming the change).
pub fn changed_world(world: World, options: &SearchOptions) -> Result<World, SearchError> {
    let store_err = |message: String| SearchError::Store {
        world: options.world.clone(),
        message,
    };
    let world = match options.change {
        Some(seed) => contextslam_sim::with_random_changes(world, seed)
            .map_err(|e| store_err(format!("--change {seed}: {e}")))?,
        None if options.apply_changes => {
            if world.changes.is_empty() {
                return Err(store_err(
                    "--changed: the world lists no [[changes]]".into(),
                ));
            }
            world
        }
        None => return Ok(world),
    };
    world.changed().map_err(|e| store_err(e.to_string()))
}

/// Runs one search.
///
/// # Errors
/// [`SearchError`].
pub fn run_search(settings: &Settings, options: &SearchOptions) -> Result<SearchRun, SearchError> {
    let catalogue = Catalogue::load(
        options
            .catalogue
            .clone()
            .unwrap_or_else(default_catalogue_path)
            .as_path(),
    )?;
    run_search_with(settings, options, catalogue)
}

/// Runs one search with a catalogue already loaded.
///
/// # Errors
/// [`SearchError`].
pub fn run_search_with(
    settings: &Settings,
    options: &SearchOptions,
    catalogue: &'static Catalogue,
) -> Result<SearchRun, SearchError> {
    if !(options.max_seconds.is_finite() && options.max_seconds > 0.0) {
        return Err(SearchError::BadOption(format!(
            "--max-seconds {}: must be > 0",
            options.max_seconds
        )));
    }
    // Opened first, so a destination that cannot be written fails before the mission runs.
    let mut recorder = Recorder::open(options.record.as_deref(), options.live.as_ref())?;
    let world = changed_world(search_world(&options.world, options.people)?, options)?;
    let tags: Vec<(u32, String)> = world
        .tags
        .iter()
        .map(|t| (t.id, t.product.clone()))
        .collect();
    let query = Query::resolve(catalogue, &options.products, &tags)?;
    let mut sim_config = load_sim_config(options.sim_config.as_deref())?;
    if let Some([x, y, theta]) = options.start {
        if options.map.is_none() {
            return Err(SearchError::BadOption(
                "--start puts the robot where it does not know it is: it needs --map to relocalize in"
                    .into(),
            ));
        }
        let clearance = world.obstacle_distance([x, y]);
        if !world.in_bounds([x, y]) || clearance <= sim_config.robot.radius_m {
            return Err(SearchError::BadOption(format!(
                "--start {x},{y},{theta}: the robot (radius {} m) does not fit there: {clearance:.2} m from the nearest wall, shelf or pillar",
                sim_config.robot.radius_m
            )));
        }
        sim_config.start = Some(Pose2::new(x, y, theta));
    }
    let judge_items: Vec<(String, Vec<String>)> = (0..query.len())
        .map(|i| (query.name(i).to_owned(), query.satisfying_products(i)))
        .collect();
    let judge = SearchJudge::new(&world, &judge_items, sim_config.robot.radius_m)?;
    let sim = Sim::new(&world, sim_config, options.world_seed)?;
    let home = Pose2::new(world.home[0], world.home[1], world.home[2]);
    let mut host = SimHost::new(sim, world.clone(), judge);
    match options.perception {
        Perception::Geometric => {}
        #[cfg(all(feature = "ocr", feature = "apriltag"))]
        Perception::Images => {
            use crate::search::image_tag_camera::{ImageTagCamera, ImageTagCameraConfig};
            use crate::search::image_text_camera::{ImageCameraConfig, ImageTextCamera};
            let camera = ImageTextCamera::new(
                &world,
                catalogue.dictionary(),
                ImageCameraConfig::default(),
                options.world_seed,
            )
            .map_err(|e| SearchError::BadOption(format!("--perception images: {e}")))?;
            host.image_text = Some(camera);
            let tags =
                ImageTagCamera::new(&world, ImageTagCameraConfig::default(), options.world_seed)
                    .map_err(|e| SearchError::BadOption(format!("--perception images: {e}")))?;
            host.image_tags = Some(tags);
        }
        #[cfg(not(all(feature = "ocr", feature = "apriltag")))]
        Perception::Images => {
            return Err(SearchError::BadOption(
                "--perception images: this build has no OCR or no AprilTag detector (build with `--features ocr,apriltag`)".into(),
            ));
        }
    }
    host.print_events = options.progress;
    if options.realtime {
        host.pace_from = Some((std::time::Instant::now(), host.sim.time().micros()));
    }
    host.lidar_dies_at_us = options.lidar_dies_at_s.map(|s| (s * 1e6) as i64);
    let mut config = MissionConfig::standard(settings.slam, options.seed, options.legs, home);
    if let Some(path) = &options.map {
        let prior = SavedMap::load(path)?;
        prior.check_config(&settings.slam, &settings.hash(), path)?;
        config.prior = Some(std::sync::Arc::new(prior));
    }
    let visits_before = config.prior.as_ref().map_or(0, |p| p.visits);
    let mut relocalization = None;
    if let (Some(_), Some(prior)) = (options.start, config.prior.clone()) {
        let grid = prior.finest_grid(&settings.slam)?;
        let d = turn_and_relocalize(
            &mut host,
            &grid,
            &prior.landmarks,
            &RelocalizationParams::default(),
            &TurnOptions::default(),
        )
        .map_err(|e| SearchError::NotRelocalized {
            turns: 0,
            time_s: host.sim.time().micros() as f64 * 1e-6,
            reason: e.to_string(),
        })?;
        let pose = d.answer.frame.compose(&d.odometry);
        if !d.answer.accepted {
            return Err(SearchError::NotRelocalized {
                turns: d.turns,
                time_s: d.time_us as f64 * 1e-6,
                reason: format!(
                    "the best pose ({:.2}, {:.2}, {:.2}) scores {:.2}, the best other {:?}: no clear margin",
                    pose.x, pose.y, pose.theta, d.answer.score, d.answer.runner_up
                ),
            });
        }
        let truth = host.sim.truth();
        relocalization = Some(RelocalizationReport {
            time_s: d.time_us as f64 * 1e-6,
            turns: d.turns,
            pose: [pose.x, pose.y, pose.theta],
            error_m: (pose.x - truth.x).hypot(pose.y - truth.y),
            error_rad: contextslam_core::geometry::wrap_angle(pose.theta - truth.theta).abs(),
            compute_ms: d.compute_ms,
        });
        config.start = Some(pose);
    }
    let max_ticks = (options.max_seconds * 1e6 / TICK_US as f64) as u64;
    let bar = if options.progress {
        let b = indicatif::ProgressBar::new(config.limits.mission_budget_us as u64 / 1_000_000);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} search {msg} [{bar:30}] {pos}/{len} s simulated (budget) {elapsed_precise}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let wall0 = std::time::Instant::now();
    let outcome = run_mission_recorded(
        &mut host,
        config,
        &query,
        max_ticks,
        &bar,
        recorder.as_mut(),
    )?;
    bar.finish_and_clear();
    let recording = match recorder {
        Some(mut r) => {
            r.truth(host.sim.time().micros(), &host.truth);
            Some(r.finish()?)
        }
        None => None,
    };
    let wall_seconds = wall0.elapsed().as_secs_f64();
    let verdict = host.judge.verdict();
    let truth_pose = host.sim.truth();
    let returned_home = (truth_pose.x - home.x).hypot(truth_pose.y - home.y)
        < crate::search::mission_loop::GOAL_TOLERANCE_M + 0.15
        && outcome.returned_home;
    let total_time_s = host.sim.time().micros() as f64 * 1e-6;
    let rmse = {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (t, e) in &outcome.estimate {
            if let Some((_, x, y, _)) = host.truth.iter().min_by_key(|(tt, ..)| (tt - t).abs()) {
                sum += f64::from((e.x - x).powi(2) + (e.y - y).powi(2));
                n += 1;
            }
        }
        if n == 0 {
            f64::NAN
        } else {
            (sum / n as f64).sqrt()
        }
    };
    let found_at = outcome
        .found
        .iter()
        .filter_map(|(item, t)| {
            let at = outcome
                .estimate
                .iter()
                .min_by(|a, b| {
                    ((a.0 as f64 * 1e-6 - t).abs()).total_cmp(&(b.0 as f64 * 1e-6 - t).abs())
                })?
                .1;
            Some((query.name(*item).to_owned(), [at.x, at.y]))
        })
        .collect();
    let landmarks = outcome
        .map
        .as_ref()
        .map(|m| m.landmarks.clone())
        .unwrap_or_default();
    let report = SearchReport {
        world: world.name.clone(),
        people: world.people.len(),
        products: verdict
            .items
            .iter()
            .map(|v| ProductReport {
                name: v.name.clone(),
                found: v.found,
                attempts: v.attempts,
                time_s: v.time_s,
            })
            .collect(),
        total_time_s,
        returned_home,
        believed_home: outcome.returned_home,
        distance_m: verdict.distance_m,
        collisions: verdict.collisions,
        person_contacts: verdict.person_contacts,
        min_person_clearance_m: verdict
            .min_person_clearance_m
            .is_finite()
            .then_some(verdict.min_person_clearance_m),
        false_reports: verdict.false_reports,
        terminal_state: outcome.terminal_state.clone(),
        tick_ms: {
            let s = TickStats::of(&outcome.tick_ms);
            TickReport {
                median: s.median,
                p95: s.p95,
                max: s.max,
                deadline_misses: outcome.deadline_misses,
                map_ticks: TickStats::of(&outcome.map_tick_ms),
                filter_update: TickStats::of(&outcome.filter_update_ms),
                filter_wait: TickStats::of(&outcome.filter_wait_ms),
            }
        },
        aisles: outcome.aisles.clone(),
        landmarks: landmarks.len(),
        goals: GoalCounts {
            frontier: outcome.goals[0],
            aisle_entrance: outcome.goals[1],
            traverse: outcome.goals[2],
            home: outcome.goals[3],
        },
        plan_failures: outcome.plan_failures,
        detours: outcome.detours,
        brakes: outcome.brakes,
        recoveries: outcome.recoveries,
        gate_stops: outcome.gate_stops,
        localization_rmse_m: rmse,
        seed: options.seed,
        world_seed: options.world_seed,
        wall_seconds,
        config_hash: settings.hash(),
        device_errors: outcome.device_errors.clone(),
        final_command: outcome.last_command,
        final_speed_mps: host.sim.robot_state().v,
        visits_before,
        relocalization,
        perception: options.perception,
        image_camera: image_camera_stats(&host),
        image_tag_camera: image_tag_camera_stats(&host),
        revisit: (visits_before > 0).then(|| {
            let l = outcome.visit.landmark_verdicts();
            let p = outcome.visit.product_verdicts();
            RevisitReport {
                landmarks_kept: l[0],
                landmarks_confirmed: l[1],
                landmarks_weakened: l[2],
                landmarks_removed: l[3],
                products_remembered: p[0],
                products_confirmed: p[1],
                products_forgotten: p[2],
            }
        }),
    };
    let updated_map = outcome.visit.updated_map(
        outcome.grid.clone(),
        &outcome.aisles,
        home,
        &settings.hash(),
        settings.slam.grid.resolution_m,
    );
    Ok(SearchRun {
        report,
        verdict,
        truth: host.truth,
        estimate: outcome.estimate,
        final_map: outcome.final_map,
        landmarks,
        home: [home.x, home.y],
        found_at,
        trace: outcome.trace,
        updated_map,
        visit: outcome.visit,
        scans: outcome.scans,
        recording,
    })
}

/// The result table printed after a search.
#[must_use]
pub fn result_table(report: &SearchReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:<24} {:>6} {:>9} {:>9}\n",
        "product", "found", "attempts", "time (s)"
    ));
    for p in &report.products {
        s.push_str(&format!(
            "{:<24} {:>6} {:>9} {:>9}\n",
            p.name,
            if p.found { "yes" } else { "no" },
            p.attempts,
            p.time_s.map_or("-".to_owned(), |t| format!("{t:.1}"))
        ));
    }
    s.push_str(&format!(
        "total {:.1} s, home: {}, {:.1} m driven, collisions {}, person contacts {}, least clearance to a person {}, end: {}\n",
        report.total_time_s,
        if report.returned_home { "yes" } else { "no" },
        report.distance_m,
        report.collisions,
        report.person_contacts,
        report
            .min_person_clearance_m
            .map_or("-".to_owned(), |c| format!("{c:.2} m")),
        report.terminal_state
    ));
    s.push_str(&format!(
        "control tick: median {:.2} ms, p95 {:.2} ms, max {:.2} ms, {} deadline misses; filter update median {:.1} ms\n",
        report.tick_ms.median,
        report.tick_ms.p95,
        report.tick_ms.max,
        report.tick_ms.deadline_misses,
        report.tick_ms.filter_update.median
    ));
    s
}

/// Writes `report.json`, the paths (TUM), and the pictures into `out`.
///
/// # Errors
/// [`SearchError::Output`].
pub fn write_search_outputs(run: &SearchRun, out: &Path) -> Result<(), SearchError> {
    std::fs::create_dir_all(out).map_err(|source| SearchError::OutDir {
        path: out.to_path_buf(),
        source,
    })?;
    let json = serde_json::to_vec_pretty(&run.report)
        .map_err(|e| SearchError::BadOption(format!("report: {e}")))?;
    write_atomic(&out.join("report.json"), &json)?;
    let truth: Vec<(Timestamp, Pose2d)> = run
        .truth
        .iter()
        .map(|(t, x, y, th)| {
            (
                Timestamp(*t),
                Pose2d::new(f64::from(*x), f64::from(*y), f64::from(*th)),
            )
        })
        .collect();
    let estimate: Vec<(Timestamp, Pose2d)> = run
        .estimate
        .iter()
        .map(|(t, p)| {
            (
                Timestamp(*t),
                Pose2d::new(f64::from(p.x), f64::from(p.y), f64::from(p.theta)),
            )
        })
        .collect();
    write_tum(&out.join("truth.tum"), &truth)?;
    let mut csv = String::from(
        "t_s,state,x,y,theta,goal_x,goal_y,asked_v,asked_w,sent_v,sent_w,control,gate,people\n",
    );
    for r in &run.trace {
        let opt = |v: Option<f32>| v.map_or(String::new(), |v| format!("{v:.3}"));
        csv.push_str(&format!(
            "{:.1},{},{:.3},{:.3},{:.3},{},{},{:.3},{:.3},{:.3},{:.3},{},{},{}\n",
            r.t_s,
            r.state,
            r.x,
            r.y,
            r.theta,
            opt(r.goal_x),
            opt(r.goal_y),
            r.asked_v,
            r.asked_w,
            r.sent_v,
            r.sent_w,
            r.control,
            r.gate,
            r.people
        ));
    }
    write_atomic(&out.join("trace.csv"), csv.as_bytes())?;
    write_tum(&out.join("estimate.tum"), &estimate)?;
    let mut background = None;
    if let Some(map) = &run.final_map {
        map.write_png_with_paths(
            &out.join("map.png"),
            &[(&truth, [220, 30, 30]), (&estimate, [30, 80, 220])],
        )?;
        map.write_map_server(out, "map")?;
        background = Some(("map.png", map.width, map.height, map.resolution, map.origin));
    }
    // The saved context map for the next visit (`--map DIR/context_map.cslam`); the
    // map_server pair `map.pgm` + `map.yaml` is its finest level.
    run.updated_map.save(&out.join("context_map.cslam"))?;
    let est: Vec<[f32; 2]> = run.estimate.iter().map(|(_, p)| [p.x, p.y]).collect();
    let tru: Vec<[f32; 2]> = run.truth.iter().map(|(_, x, y, _)| [*x, *y]).collect();
    ContextMapPicture {
        background,
        aisles: &run.report.aisles,
        landmarks: &run.landmarks,
        estimate: &est,
        truth: &tru,
        home: run.home,
        found: &run.found_at,
    }
    .write(&out.join("context_map.svg"))?;
    Ok(())
}
