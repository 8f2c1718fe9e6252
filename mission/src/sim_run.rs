//! `contextslam sim`: one run of §5.1's experiment in the simulator. The robot drives a
//! scripted path ([`crate::sim_paths`]) with a pure-pursuit follower through the HAL's
//! [`DifferentialBase`]; contextSLAM runs live on the sim's lidar scans, odometry and text
//! sightings (or without text: the laser-only baseline); the outputs go into a directory.
//!
//! The follower steers on the true pose, as the paper's human driver did (§5.1: "we manually
//! navigated the robot"); the filter only ever sees the noisy sensors and odometry.
//!
//! Outputs: `truth.tum`, `estimate.tum` (the final best particle's path, one pose per laser
//! reading), `map.pgm`/`map.yaml`/`map.png`, `run.clf` (the run's odometry and laser as a
//! CARMEN log) and `summary.json` (RMSE of Eq. (21), path length, collisions, counts, times).
//!
//! The simulator's rates, robot, odometry noise and sensors come from a configuration file,
//! by default the committed `config/sim.toml` ([`default_sim_config_path`]), the same for
//! every world; only the text camera's σ's are set per run, from [`SimOptions`].

use crate::atomic_file::{OutputError, write_atomic};
use crate::carmen_writer::CarmenLog;
use crate::filter_memory::FilterMemory;
use crate::log_replay::describe;
use crate::map_output::OccupancyImage;
use crate::odometry_sync::interpolate;
use crate::pose2d::{Pose2d, normalize_angle};
use crate::settings::{Settings, default_sim_config_path};
use crate::sim_paths::{PathError, ScriptedPath, polyline_length, scripted_path};
use crate::timestamp::Timestamp;
use crate::tum::write_tum;
use contextslam_core::config::ConfigError;
use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::context_map::TextObservation;
use contextslam_core::leg_detector::{
    ClusterParams, ClusterSet, MAX_CLUSTERS, beam_weights, classify, cluster_scan, suppress_static,
};
use contextslam_core::leg_model;
use contextslam_core::{BeamReading, ContextSlam, LaserScan, Outcome, Pose2, SlamError};
use contextslam_hal::{DifferentialBase, Lidar, TextCamera, TextSighting, VelocityCommand};
use contextslam_sim::builtin_worlds;
use contextslam_sim::sensors::TextCameraModel;
use contextslam_sim::sim::{Sim, SimConfig, SimError};
use contextslam_sim::sim_config_file::SimConfigError;
use contextslam_sim::world::World;
use contextslam_sim::world_file::WorldError;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::log_replay::MAX_BEAMS;

/// Top speed of the follower (m/s): the paper's 0.4 m/s.
pub const MAX_SPEED_MPS: f32 = 0.4;

/// Options of one run.
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// A built-in world name or a world file.
    pub world: String,
    /// Path index (0..4).
    pub path: usize,
    /// The filter's seed.
    pub seed: u64,
    /// The world's seed (sensor, odometry and people noise).
    pub world_seed: u64,
    /// Use text (false: the laser-only baseline).
    pub text: bool,
    /// σ_r² of the text camera (m²).
    pub sigma_r2: f32,
    /// σ_θ² of the text camera (rad²).
    pub sigma_theta2: f32,
    /// Stop after this much simulated time (s).
    pub max_seconds: f64,
    /// Overrides the configuration's particle count.
    pub particles: Option<u16>,
    /// Draw a progress bar.
    pub progress: bool,
    /// Weight every scan by the leg detector (Obstacle Detection, §3.3) before the filter, so
    /// people neither enter the map nor pull the pose; false feeds the raw scan.
    pub legs: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            world: "dead-ends".into(),
            path: 0,
            seed: 1,
            world_seed: 1,
            text: true,
            sigma_r2: 0.005,
            sigma_theta2: 0.005,
            max_seconds: 1800.0,
            particles: None,
            progress: false,
            legs: true,
        }
    }
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum SimRunError {
    /// The world could not be read.
    #[error("--world {world}: {source}")]
    World {
        /// What was given.
        world: String,
        /// Why (boxed: a world error is large).
        source: Box<WorldError>,
    },
    /// A command-line value is out of range.
    #[error("{flag} = {value}: {reason}")]
    BadOption {
        /// The flag.
        flag: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// The simulator's configuration file could not be read or is invalid (boxed: large).
    #[error(transparent)]
    SimConfig(Box<SimConfigError>),
    /// The simulator's configuration has a text camera model other than §5.1's.
    #[error(
        "the simulator configuration's text camera must be §5.1's model (`[text_camera.paper]`): its σ's are set by --sigma-r2 and --sigma-theta2"
    )]
    TextModel,
    /// The simulator could not be built.
    #[error("world `{world}`: the simulator cannot be built: {source}")]
    Sim {
        /// World name.
        world: String,
        /// Why.
        source: SimError,
    },
    /// No path could be planned.
    #[error(transparent)]
    Path(#[from] PathError),
    /// The configuration (with overrides) is invalid.
    #[error("configuration field `slam.{}` is out of range (after command-line overrides)", .0.field)]
    Config(ConfigError),
    /// A device call failed.
    #[error("simulated {device} at t = {time}: {message}")]
    Device {
        /// Which device.
        device: &'static str,
        /// Sim time.
        time: Timestamp,
        /// What happened.
        message: String,
    },
    /// The filter stopped.
    #[error("the filter stopped at t = {time}: {message}")]
    Filter {
        /// Sim time.
        time: Timestamp,
        /// What happened.
        message: String,
    },
    /// The output directory could not be created.
    #[error("cannot create the output directory `{path}`: {source}")]
    OutDir {
        /// The directory.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// An output could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct SimSummary {
    /// World name.
    pub world: String,
    /// Path index.
    pub path: usize,
    /// Filter seed.
    pub seed: u64,
    /// World seed.
    pub world_seed: u64,
    /// `contextslam` or `laser_only`.
    pub method: &'static str,
    /// σ_r² (m²).
    pub sigma_r2: f32,
    /// σ_θ² (rad²).
    pub sigma_theta2: f32,
    /// RMSE of Eq. (21): final best particle's path against the truth at every reading, no
    /// alignment (m).
    pub rmse_m: f64,
    /// RMSE of the raw odometry against the truth at every reading (m), for reference.
    pub odometry_rmse_m: f64,
    /// Length of the scripted path (m).
    pub path_length_m: f64,
    /// Length actually driven (true poses at the readings) (m).
    pub driven_length_m: f64,
    /// Whether the follower reached the last waypoint (false: the time limit hit first).
    pub finished: bool,
    /// Contacts begun between the robot and anything (people may bump into it).
    pub collisions: u64,
    /// Laser readings.
    pub readings: usize,
    /// Filter updates.
    pub updates: u32,
    /// Text sightings received from the camera.
    pub text_sightings: usize,
    /// Whether the leg detector weighted the scans.
    pub legs: bool,
    /// Beams the leg detector weighted below ½ (taken for people), over all scans.
    pub dynamic_beams: u64,
    /// Of the beams that really hit a person, how many were weighted below ½.
    pub person_beams_caught: u64,
    /// Beams that really hit a person, over all scans.
    pub person_beams: u64,
    /// Clusters the forest called legs that sat on long-occupied map cells (taken as wall).
    pub static_clusters: u64,
    /// Landmarks of the final best particle.
    pub landmarks: usize,
    /// Simulated time (s).
    pub sim_seconds: f64,
    /// Wall time (s).
    pub wall_seconds: f64,
    /// Particles.
    pub particles: u16,
    /// Configuration hash.
    pub config_hash: String,
}

/// What a run produced (also written to the output directory).
pub struct SimOutput {
    /// The summary.
    pub summary: SimSummary,
    /// The scripted path.
    pub path: ScriptedPath,
    /// Truth at each reading.
    pub truth: Vec<(Timestamp, Pose2d)>,
    /// The final best particle's path at each reading.
    pub estimate: Vec<(Timestamp, Pose2d)>,
    /// The run's CARMEN log.
    pub log: CarmenLog,
    /// The best particle's map.
    pub map: Option<OccupancyImage>,
}

/// Loads a built-in world by name, or a world file (a name ending in `.toml` or holding a
/// path separator).
///
/// # Errors
/// [`SimRunError::World`].
pub fn load_world(world: &str) -> Result<World, SimRunError> {
    // A file when it looks like one (a `.toml` name or a path); otherwise a built-in name, so
    // a mistyped name lists the known ones.
    let looks_like_file = world.ends_with(".toml") || world.contains(std::path::MAIN_SEPARATOR);
    let r = if builtin_worlds::NAMES.contains(&world) || !looks_like_file {
        builtin_worlds::load(world)
    } else {
        World::load(PathBuf::from(world))
    };
    r.map_err(|source| SimRunError::World {
        world: world.to_string(),
        source: Box::new(source),
    })
}

fn positive(flag: &'static str, v: f64) -> Result<(), SimRunError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SimRunError::BadOption {
            flag,
            value: v,
            reason: "must be a finite number > 0",
        })
    }
}

/// Odometry history: the pose at any stamp, interpolated between samples.
#[derive(Default)]
struct OdometryHistory {
    samples: Vec<(i64, Pose2d)>,
}

impl OdometryHistory {
    fn push(&mut self, t: i64, p: Pose2d) {
        if self.samples.last().is_none_or(|&(l, _)| t > l) {
            self.samples.push((t, p));
        }
    }

    /// The pose at `t`: interpolated between the samples around it; the nearest end sample
    /// outside them.
    fn at(&self, t: i64) -> Option<Pose2d> {
        let i = self.samples.partition_point(|&(s, _)| s < t);
        match (
            i.checked_sub(1).and_then(|j| self.samples.get(j)),
            self.samples.get(i),
        ) {
            (_, Some(&(s, p))) if s == t => Some(p),
            (Some(&(ta, a)), Some(&(tb, b))) => {
                let f = (t - ta) as f64 / (tb - ta) as f64;
                Some(interpolate(&a, &b, f))
            }
            (Some(&(_, a)), None) => Some(a),
            (None, Some(&(_, b))) => Some(b),
            (None, None) => None,
        }
    }
}

/// Pure pursuit along a polyline.
struct Follower {
    waypoints: Vec<[f32; 2]>,
    /// Current segment (from waypoint `seg` to `seg + 1`).
    seg: usize,
    lookahead: f32,
}

/// Heading error (rad) beyond which the robot turns in place.
const TURN_IN_PLACE_RAD: f32 = 0.6;
/// Half-width of the cone ahead watched for obstacles (rad).
const FRONT_HALF_ANGLE_RAD: f32 = 0.5;
/// Forward motion stops when a return ahead is nearer than this (m)…
const STOP_DISTANCE_M: f32 = 0.45;
/// … and slows over this much more distance (m).
const SLOW_DISTANCE_M: f32 = 0.5;
/// Longest wait for the way ahead to clear before creeping on (µs).
const MAX_WAIT_US: i64 = 1_000_000;
/// Distance to the last waypoint that finishes the path (m).
const GOAL_TOLERANCE_M: f32 = 0.2;

impl Follower {
    fn new(waypoints: Vec<[f32; 2]>) -> Follower {
        Follower {
            waypoints,
            seg: 0,
            lookahead: 0.5,
        }
    }

    /// The command at `pose`, or `None` when the path is done.
    fn command(&mut self, pose: &Pose2) -> Option<VelocityCommand> {
        let p = [pose.x, pose.y];
        let last = *self.waypoints.last()?;
        let n = self.waypoints.len();
        // Advance past segments whose end is reached (or passed).
        while self.seg + 2 < n {
            let (a, b) = (self.waypoints[self.seg], self.waypoints[self.seg + 1]);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let len2 = (ab[0] * ab[0] + ab[1] * ab[1]).max(1e-9);
            let t = ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2;
            let to_end = (b[0] - p[0]).hypot(b[1] - p[1]);
            if t >= 1.0 || to_end < self.lookahead * 0.5 {
                self.seg += 1;
            } else {
                break;
            }
        }
        let dist_last = (last[0] - p[0]).hypot(last[1] - p[1]);
        if self.seg + 2 >= n && dist_last < GOAL_TOLERANCE_M {
            return None;
        }
        // Look-ahead point: on the current segment `lookahead` past the projection, carried
        // onto the next segments when the current one ends sooner.
        let target = self.lookahead_point(p);
        let heading = (target[1] - p[1]).atan2(target[0] - p[0]);
        let err = normalize_angle(f64::from(heading - pose.theta)) as f32;
        let cmd = if err.abs() > TURN_IN_PLACE_RAD {
            VelocityCommand {
                linear_mps: 0.0,
                angular_rps: (1.5 * err).clamp(-1.0, 1.0),
            }
        } else {
            let slow = (dist_last / 0.8).clamp(0.25, 1.0);
            let v = MAX_SPEED_MPS * (1.0 - 0.6 * err.abs() / TURN_IN_PLACE_RAD) * slow;
            let d = (target[0] - p[0]).hypot(target[1] - p[1]).max(0.05);
            let w = (2.0 * v * err.sin() / d + 0.8 * err).clamp(-1.0, 1.0);
            VelocityCommand {
                linear_mps: v,
                angular_rps: w,
            }
        };
        Some(cmd)
    }

    fn lookahead_point(&self, p: [f32; 2]) -> [f32; 2] {
        let (a, b) = (self.waypoints[self.seg], self.waypoints[self.seg + 1]);
        let ab = [b[0] - a[0], b[1] - a[1]];
        let len = ab[0].hypot(ab[1]).max(1e-6);
        let t = (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len).clamp(0.0, len);
        let mut remaining = self.lookahead;
        let mut s = self.seg;
        let mut from_t = t;
        loop {
            let (a, b) = (self.waypoints[s], self.waypoints[s + 1]);
            let len = (b[0] - a[0]).hypot(b[1] - a[1]).max(1e-6);
            if from_t + remaining <= len || s + 2 >= self.waypoints.len() {
                let u = ((from_t + remaining) / len).min(1.0);
                return [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])];
            }
            // Do not carry the look-ahead around a sharp corner: aim at the corner.
            let (c, d) = (self.waypoints[s + 1], self.waypoints[s + 2]);
            let h1 = (b[1] - a[1]).atan2(b[0] - a[0]);
            let h2 = (d[1] - c[1]).atan2(d[0] - c[0]);
            if (normalize_angle(f64::from(h2 - h1)) as f32).abs() > TURN_IN_PLACE_RAD {
                return b;
            }
            remaining -= len - from_t;
            from_t = 0.0;
            s += 1;
        }
    }
}

/// Per reading: its time, the update it follows, and the odometry since that update's anchor.
struct ReadingMeta {
    stamp: Timestamp,
    update: u32,
    since_update: Pose2d,
}

/// Text sighting not yet used by the filter (a skipped reading does not use its text).
struct PendingText {
    text: String,
    measurement: RangeBearing,
    stamp: i64,
    odometry: Pose2,
}

fn device(device: &'static str, time: i64, e: impl std::fmt::Debug) -> SimRunError {
    SimRunError::Device {
        device,
        time: Timestamp(time),
        message: format!("{e:?}"),
    }
}

/// Reads and validates the simulator configuration at `path`, or the committed
/// `config/sim.toml` ([`default_sim_config_path`]) when `None`.
///
/// # Errors
/// [`SimRunError::SimConfig`].
pub fn load_sim_config(path: Option<&Path>) -> Result<SimConfig, SimRunError> {
    let path = path.map_or_else(default_sim_config_path, Path::to_path_buf);
    SimConfig::load(&path).map_err(|e| SimRunError::SimConfig(Box::new(e)))
}

/// Runs one simulation with the committed simulator configuration (no files written; see
/// [`run_sim_to_dir`]; [`run_sim_with`] takes the configuration).
///
/// # Errors
/// [`SimRunError`].
pub fn run_sim(settings: &Settings, options: &SimOptions) -> Result<SimOutput, SimRunError> {
    let sim_config = load_sim_config(None)?;
    run_sim_with(settings, &sim_config, options)
}

/// Runs one simulation with `sim_config` (its text camera's σ's replaced by the options').
///
/// # Errors
/// [`SimRunError`].
pub fn run_sim_with(
    settings: &Settings,
    sim_config: &SimConfig,
    options: &SimOptions,
) -> Result<SimOutput, SimRunError> {
    positive("--sigma-r2", f64::from(options.sigma_r2))?;
    positive("--sigma-theta2", f64::from(options.sigma_theta2))?;
    positive("--max-seconds", options.max_seconds)?;
    let world = load_world(&options.world)?;
    let mut settings = *settings;
    if let Some(n) = options.particles {
        settings.slam.particles = n;
    }
    settings.slam.validate().map_err(SimRunError::Config)?;
    let path = scripted_path(&world, options.path)?;

    let TextCameraModel::Paper(camera) = sim_config.text_camera else {
        return Err(SimRunError::TextModel);
    };
    let mut camera = camera;
    camera.sigma_range = options.sigma_r2.sqrt();
    camera.sigma_bearing = options.sigma_theta2.sqrt();
    let config = SimConfig {
        text_camera: TextCameraModel::Paper(camera),
        ..*sim_config
    };
    let mut sim =
        Sim::new(&world, config, options.world_seed).map_err(|source| SimRunError::Sim {
            world: world.name.clone(),
            source,
        })?;
    let geometry = sim.geometry();
    let start = sim.truth();

    let mut memory = FilterMemory::for_config(&settings.slam).map_err(SimRunError::Config)?;
    let mut filter = ContextSlam::new(settings.slam, memory.buffers(), start, options.seed)
        .map_err(|e| SimRunError::Filter {
            time: Timestamp(0),
            message: describe(&e),
        })?;

    let mut log = CarmenLog::new(&[
        &format!(
            "contextslam sim: world `{}`, path {}, world seed {}",
            world.name, options.path, options.world_seed
        ),
        "ODOM: the robot's noisy odometry; ROBOTLASER1: the 360-degree lidar with that odometry",
    ]);
    let limit_us = (options.max_seconds * 1e6).min(i64::MAX as f64 / 2.0) as i64;
    let bar = if options.progress {
        let b = indicatif::ProgressBar::new(limit_us.max(1) as u64 / 1_000_000);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} sim {msg} [{bar:40}] {pos}/{len} s (limit) {elapsed_precise}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_message(format!("{} path {}", world.name, options.path));
        b
    } else {
        indicatif::ProgressBar::hidden()
    };

    let mut follower = Follower::new(path.waypoints.clone());
    let mut history = OdometryHistory::default();
    let mut readings = vec![BeamReading::NoReturn; MAX_BEAMS.max(geometry_beams(&sim))];
    let mut sightings = vec![TextSighting::default(); 256];
    let mut pending: Vec<PendingText> = Vec::new();
    let mut metas: Vec<ReadingMeta> = Vec::new();
    let mut truth: Vec<(Timestamp, Pose2d)> = Vec::new();
    let mut odo_at_reading: Vec<Pose2d> = Vec::new();
    let mut anchor = Pose2d::from(&start);
    let mut last_odom = anchor;
    let mut text_sightings = 0usize;
    let leg_forest = leg_model::forest().map_err(|e| SimRunError::Filter {
        time: Timestamp(0),
        message: format!("the committed leg model is invalid: {e:?}"),
    })?;
    let leg_params = ClusterParams::default();
    let mut leg_set = ClusterSet::new();
    let mut leg_probs = [0.0f32; MAX_CLUSTERS];
    let mut leg_weights = vec![1.0f32; MAX_BEAMS];
    let (mut dynamic_beams, mut person_beams, mut person_beams_caught) = (0u64, 0u64, 0u64);
    let mut static_clusters = 0u64;
    // Saturated cells: occupied over many scans.
    let long_occupied = settings.slam.grid_update_params().max;
    let mut finished = false;
    let mut last_odom_sample: Option<(i64, Pose2d)> = None;
    let control_period_us = 50_000;
    // Nearest lidar return ahead (m), and since when the way has been blocked (µs).
    let mut front_clear = f32::INFINITY;
    let mut blocked_since: Option<i64> = None;
    let mut next_control = 0i64;
    let wall0 = Instant::now();

    while sim.time().micros() < limit_us {
        let now = sim.time().micros();
        if now >= next_control {
            next_control = now + control_period_us;
            match follower.command(&sim.truth()) {
                Some(mut cmd) => {
                    // Yield to whatever is just ahead (people), but not for ever: a person
                    // circling in a corridor would block it for the whole run.
                    let scale = ((front_clear - STOP_DISTANCE_M) / SLOW_DISTANCE_M).clamp(0.0, 1.0);
                    if scale <= 0.0 && cmd.linear_mps > 0.0 {
                        let since = *blocked_since.get_or_insert(now);
                        if now - since < MAX_WAIT_US {
                            cmd.linear_mps = 0.0;
                        } else {
                            cmd.linear_mps = cmd.linear_mps.min(0.1);
                        }
                    } else {
                        blocked_since = None;
                        cmd.linear_mps *= scale.max(0.25);
                    }
                    sim.send_velocity(cmd).map_err(|e| device("base", now, e))?;
                }
                None => {
                    sim.send_velocity(VelocityCommand::STOP)
                        .map_err(|e| device("base", now, e))?;
                    finished = true;
                    break;
                }
            }
        }
        sim.step();
        let now = sim.time().micros();
        if now % 1_000_000 == 0 {
            bar.set_position((now / 1_000_000) as u64);
        }
        if let Some(o) = sim.poll_odometry().map_err(|e| device("base", now, e))? {
            let p = Pose2d::from(&o.pose);
            let t = o.stamp.micros();
            let (tv, rv) = match last_odom_sample {
                Some((lt, lp)) if t > lt => {
                    let dt = (t - lt) as f64 * 1e-6;
                    let d = Pose2d::between(&lp, &p);
                    (d.x / dt, d.theta / dt)
                }
                _ => (0.0, 0.0),
            };
            last_odom_sample = Some((t, p));
            history.push(t, p);
            log.odom(Timestamp(t), &p, tv, rv);
        }
        let polled = sim
            .poll_texts(&mut sightings)
            .map_err(|e| device("text camera", now, e))?;
        text_sightings += polled.written;
        if options.text {
            for s in sightings.iter().take(polled.written) {
                let t = s.stamp.micros();
                let Some(odometry) = history.at(t) else {
                    continue;
                };
                pending.push(PendingText {
                    text: s.text.as_str().to_string(),
                    measurement: s.measurement,
                    stamp: t,
                    odometry: odometry.to_core(),
                });
            }
        }
        let Some(header) = sim
            .poll_scan(&mut readings)
            .map_err(|e| device("lidar", now, e))?
        else {
            continue;
        };
        let t = header.stamp.micros();
        let beams = readings.get(..header.beams).unwrap_or(&[]);
        front_clear = front_clearance(&geometry, beams);
        let odo = history.at(t).unwrap_or(last_odom);
        log.robot_laser(Timestamp(t), &geometry, beams, &odo);
        let mut scan =
            LaserScan::<MAX_BEAMS>::new(header.stamp, geometry, beams, None).map_err(|e| {
                SimRunError::Filter {
                    time: Timestamp(t),
                    message: format!("bad scan: {e:?}"),
                }
            })?;
        if options.legs {
            cluster_scan(&scan, &leg_params, &mut leg_set);
            classify(&leg_forest, &leg_set, &mut leg_probs);
            // What the map already knows: the best particle's map, at its pose predicted to
            // this scan by the odometry since its last update.
            let best = filter.best_particle();
            if let (Some(grid), Some(particle)) = (filter.grid(best), filter.particle(best)) {
                let delta = anchor.between(&odo).to_core();
                let pose = particle.pose.compose(&delta);
                static_clusters += u64::from(suppress_static(
                    &leg_set,
                    &grid,
                    &pose,
                    long_occupied,
                    &mut leg_probs,
                ));
            }
            let n = scan.len().min(leg_weights.len());
            beam_weights(&scan, &leg_set, &leg_probs, &mut leg_weights);
            let w = leg_weights.get(..n).unwrap_or(&[]);
            scan.set_weights(w).map_err(|e| SimRunError::Filter {
                time: Timestamp(t),
                message: format!("bad leg weights: {e:?}"),
            })?;
            let truth = sim.last_scan_truth();
            for (i, &wi) in w.iter().enumerate() {
                let person = truth.get(i).is_some_and(|b| b.person().is_some());
                let dynamic = wi < 0.5;
                dynamic_beams += u64::from(dynamic);
                person_beams += u64::from(person);
                person_beams_caught += u64::from(dynamic && person);
            }
        }
        let texts: Vec<TextObservation<'_>> = pending
            .iter()
            .map(|p| TextObservation {
                text: &p.text,
                measurement: p.measurement,
                stamp: contextslam_core::Timestamp(p.stamp),
                odometry: p.odometry,
            })
            .collect();
        let outcome = filter.process(&scan, odo.to_core(), &texts);
        drop(texts);
        match outcome {
            Ok(Outcome::Initialized) => anchor = odo,
            Ok(Outcome::Updated { .. }) => {
                anchor = odo;
                pending.clear();
            }
            Ok(Outcome::OdometryJump) => {
                let since = Pose2d::between(&anchor, &last_odom);
                anchor = odo.compose(&since.inverse());
                pending.clear();
            }
            Ok(Outcome::Skipped) | Err(SlamError::InvalidOdometry) => {}
            Err(e) => {
                return Err(SimRunError::Filter {
                    time: Timestamp(t),
                    message: describe(&e),
                });
            }
        }
        last_odom = odo;
        metas.push(ReadingMeta {
            stamp: Timestamp(t),
            update: filter.stats().updates,
            since_update: Pose2d::between(&anchor, &odo),
        });
        // The scan's stamp is the current time (no stamp faults are configured).
        truth.push((Timestamp(t), Pose2d::from(&sim.truth())));
        odo_at_reading.push(odo);
    }
    let _ = sim.send_velocity(VelocityCommand::STOP);
    bar.finish_and_clear();
    let wall_seconds = wall0.elapsed().as_secs_f64();

    let best = filter.best_particle();
    let mut at_update: Vec<Option<Pose2d>> = vec![None; filter.stats().updates as usize + 1];
    filter.walk_trajectory(best, |u, p| {
        if let Some(slot) = at_update.get_mut(u as usize) {
            *slot = Some(Pose2d::from(&p));
        }
    });
    let estimate: Vec<(Timestamp, Pose2d)> = metas
        .iter()
        .map(|m| {
            let base = at_update
                .get(m.update as usize)
                .copied()
                .flatten()
                .unwrap_or(Pose2d::from(&start));
            (m.stamp, base.compose(&m.since_update))
        })
        .collect();
    let rmse = |est: &mut dyn Iterator<Item = Pose2d>| {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (e, (_, t)) in est.zip(&truth) {
            sum += (e.x - t.x).powi(2) + (e.y - t.y).powi(2);
            n += 1;
        }
        if n == 0 {
            f64::NAN
        } else {
            (sum / n as f64).sqrt()
        }
    };
    let rmse_m = rmse(&mut estimate.iter().map(|(_, p)| *p));
    let odometry_rmse_m = rmse(&mut odo_at_reading.iter().copied());
    let driven: Vec<[f32; 2]> = truth
        .iter()
        .map(|(_, p)| [p.x as f32, p.y as f32])
        .collect();
    let map = filter
        .grid(best)
        .and_then(|g| OccupancyImage::from_grid(&g, 10));
    let summary = SimSummary {
        world: world.name.clone(),
        path: options.path,
        seed: options.seed,
        world_seed: options.world_seed,
        method: if options.text {
            "contextslam"
        } else {
            "laser_only"
        },
        sigma_r2: options.sigma_r2,
        sigma_theta2: options.sigma_theta2,
        rmse_m,
        odometry_rmse_m,
        path_length_m: f64::from(path.length_m()),
        driven_length_m: f64::from(polyline_length(&driven)),
        finished,
        collisions: sim.collisions(),
        readings: estimate.len(),
        updates: filter.stats().updates,
        text_sightings,
        legs: options.legs,
        dynamic_beams,
        person_beams_caught,
        person_beams,
        static_clusters,
        landmarks: filter.landmarks(best).len(),
        sim_seconds: sim.time().micros() as f64 * 1e-6,
        wall_seconds,
        particles: settings.slam.particles,
        config_hash: settings.hash(),
    };
    drop(filter);
    Ok(SimOutput {
        summary,
        path,
        truth,
        estimate,
        log,
        map,
    })
}

/// Nearest return (m) within ±[`FRONT_HALF_ANGLE_RAD`] of the robot's heading.
fn front_clearance(geometry: &contextslam_core::ScanGeometry, beams: &[BeamReading]) -> f32 {
    beams
        .iter()
        .enumerate()
        .filter_map(|(i, b)| {
            let BeamReading::Range(r) = *b else {
                return None;
            };
            let a = geometry.angle_min
                + geometry.angle_increment * i as f32
                + geometry.sensor_pose.theta;
            let a = normalize_angle(f64::from(a)) as f32;
            (r.is_finite() && r >= geometry.min_range && a.abs() <= FRONT_HALF_ANGLE_RAD)
                .then_some(r)
        })
        .fold(f32::INFINITY, f32::min)
}

fn geometry_beams(sim: &Sim) -> usize {
    sim.config().lidar.beams
}

/// Runs one simulation with the committed simulator configuration and writes every output
/// into `out_dir` (created if missing).
///
/// # Errors
/// [`SimRunError`].
pub fn run_sim_to_dir(
    settings: &Settings,
    options: &SimOptions,
    out_dir: &Path,
) -> Result<SimOutput, SimRunError> {
    let sim_config = load_sim_config(None)?;
    run_sim_to_dir_with(settings, &sim_config, options, out_dir)
}

/// Runs one simulation with `sim_config` and writes every output into `out_dir` (created if
/// missing).
///
/// # Errors
/// [`SimRunError`].
pub fn run_sim_to_dir_with(
    settings: &Settings,
    sim_config: &SimConfig,
    options: &SimOptions,
    out_dir: &Path,
) -> Result<SimOutput, SimRunError> {
    std::fs::create_dir_all(out_dir).map_err(|source| SimRunError::OutDir {
        path: out_dir.display().to_string(),
        source,
    })?;
    let out = run_sim_with(settings, sim_config, options)?;
    write_tum(&out_dir.join("truth.tum"), &out.truth)?;
    write_tum(&out_dir.join("estimate.tum"), &out.estimate)?;
    if let Some(map) = &out.map {
        map.write_map_server(out_dir, "map")?;
        map.write_png(&out_dir.join("map.png"), &out.estimate)?;
    }
    out.log.write(&out_dir.join("run.clf"))?;
    let json = serde_json::to_vec_pretty(&out.summary).unwrap_or_default();
    write_atomic(&out_dir.join("summary.json"), &json)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_sim_config_is_the_code_default() {
        let c = load_sim_config(None).expect("config/sim.toml");
        assert_eq!(c, SimConfig::default());
    }

    #[test]
    fn bad_sim_config_file_is_a_typed_error() {
        let e = load_sim_config(Some(Path::new("/nonexistent/sim.toml"))).err();
        assert!(matches!(e, Some(SimRunError::SimConfig(_))), "{e:?}");
        assert!(e.is_some_and(|e| e.to_string().contains("/nonexistent/sim.toml")));
    }

    #[test]
    fn sim_needs_the_paper_text_model() {
        let config = SimConfig {
            text_camera: TextCameraModel::Legibility(Default::default()),
            ..SimConfig::default()
        };
        let settings = Settings::load(&crate::settings::default_config_path()).expect("config");
        let e = run_sim_with(&settings, &config, &SimOptions::default()).err();
        assert!(matches!(e, Some(SimRunError::TextModel)), "{e:?}");
    }

    #[test]
    fn odometry_history_interpolates() {
        let mut h = OdometryHistory::default();
        h.push(0, Pose2d::new(0.0, 0.0, 0.0));
        h.push(100, Pose2d::new(1.0, 0.0, 0.2));
        let p = h.at(50).expect("pose");
        assert!((p.x - 0.5).abs() < 1e-12 && (p.theta - 0.1).abs() < 1e-12);
        assert_eq!(h.at(100), Some(Pose2d::new(1.0, 0.0, 0.2)));
        assert_eq!(h.at(500), Some(Pose2d::new(1.0, 0.0, 0.2)));
    }
}
