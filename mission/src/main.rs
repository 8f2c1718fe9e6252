//! The `contextslam` command.

use clap::{Args, Parser, Subcommand};
use contextslam_mission::eval::evaluate;
use contextslam_mission::log_replay::ReplayOptions;
use contextslam_mission::relations::read_relations;
use contextslam_mission::settings::{Settings, default_config_path};
use contextslam_mission::tum::read_tum;
use std::path::PathBuf;
use std::process::ExitCode;

/// contextSLAM: a grocery robot's mapping and product search (see README.md).
#[derive(Parser)]
#[command(name = "contextslam", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Map a CARMEN log, a ROS 2 MCAP recording or a ROS 1 bag (with the `rosbag` feature)
    /// with contextSLAM and write trajectory, map and statistics.
    Map(MapArgs),
    /// Evaluate results.
    #[command(subcommand)]
    Eval(EvalCommand),
    /// Benchmarks that produce the project's figures.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Drive a scripted path in the simulator with contextSLAM running live; write truth,
    /// estimate, map, the run's CARMEN log and summary.json.
    #[cfg(feature = "sim")]
    Sim(SimArgs),
    /// Train a model from simulated data.
    #[cfg(feature = "sim")]
    #[command(subcommand)]
    Train(TrainCommand),
    /// The grocery robot's job: put the robot at home in a store it has never seen, give it a
    /// shopping list, and run the whole architecture (explore, read signs, find aisles, search
    /// them among shoppers, find each product, come home) in the simulator; writes
    /// DIR/report.json, context_map.svg, map.png, map.pgm/yaml, truth.tum, estimate.tum.
    #[cfg(feature = "sim")]
    Search(SearchArgs),
}

#[cfg(feature = "sim")]
#[derive(Args)]
struct SearchArgs {
    /// A built-in store (store-like, real-store, …), `generated:SEED` (a seeded random store), or
    /// a world file.
    #[arg(long, default_value = "store-like")]
    world: String,
    /// The shopping list, comma-separated: products or categories of the catalogue.
    #[arg(long, default_value = "tea,cereal,pasta", value_delimiter = ',')]
    products: Vec<String>,
    /// Shoppers in the store (built-in and generated stores; default: the world's own).
    #[arg(long)]
    people: Option<usize>,
    /// The filter's random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The world's seed (sensor noise, shoppers' walks).
    #[arg(long, default_value_t = 1)]
    world_seed: u64,
    /// Output directory (created if missing).
    #[arg(long, default_value = "out/search")]
    out: PathBuf,
    /// Stop after this much simulated time (s), a safety net beyond the mission's own budget.
    #[arg(long, default_value_t = 2400.0)]
    max_seconds: f64,
    /// The product catalogue (default: config/products.toml).
    #[arg(long, value_name = "FILE")]
    catalogue: Option<PathBuf>,
    /// Configuration file (default: config/contextslam.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulator configuration file (default: config/sim.toml).
    #[arg(long, value_name = "FILE")]
    sim_config: Option<PathBuf>,
    /// Feed the filter the raw scans, without the leg detector's weights.
    #[arg(long)]
    no_legs: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Start from a saved context map (the `context_map.cslam` an earlier search wrote): the
    /// robot localizes in it from its home pose, goes to the aisles the map associates with the
    /// list, and keeps mapping; the updated map is written to the output directory.
    #[arg(long, value_name = "FILE")]
    map: Option<PathBuf>,
    /// Re-arrange the store before the search with random changes drawn from SEED (signs
    /// swapped or repainted, a product and a shelf moved): the store of a second visit.
    #[arg(long, value_name = "SEED", conflicts_with = "changed")]
    change: Option<u64>,
    /// Apply the world file's own `[[changes]]` before the search.
    #[arg(long)]
    changed: bool,
    /// Put the robot at X,Y,THETA (m, m, rad) instead of at home without telling it: it turns
    /// in place and relocalizes globally in the --map first.
    #[arg(
        long,
        value_name = "X,Y,THETA",
        value_delimiter = ',',
        requires = "map",
        allow_negative_numbers = true
    )]
    start: Option<Vec<f32>>,
    /// Record the mission to FILE (MCAP, for Foxglove Studio): scans, map, pose, people,
    /// aisles, landmarks, plan, state, and the estimated and true paths.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    #[command(flatten)]
    live: LiveArgs,
    /// Pace the simulation to the wall clock (it otherwise runs as fast as it computes, several
    /// times real time): for watching --live at the robot's own speed.
    #[arg(long)]
    realtime: bool,
    /// Where the robot's strings and tags come from: the simulator's geometric cameras, or
    /// rendered frames read by Tesseract and searched by the AprilTag detector (needs a build
    /// with `--features ocr,apriltag`).
    #[arg(long, value_enum, default_value = "geometric")]
    perception: contextslam_mission::search::search_command::Perception,
}

#[cfg(feature = "sim")]
fn search(a: SearchArgs) -> Result<(), String> {
    use contextslam_mission::search::search_command::{
        SearchOptions, result_table, run_search, write_search_outputs,
    };
    let config = a.config.unwrap_or_else(default_config_path);
    let settings = Settings::load(&config).map_err(|e| e.to_string())?;
    let options = SearchOptions {
        world: a.world,
        products: a.products,
        people: a.people,
        seed: a.seed,
        world_seed: a.world_seed,
        max_seconds: a.max_seconds,
        catalogue: a.catalogue,
        sim_config: a.sim_config,
        legs: !a.no_legs,
        lidar_dies_at_s: None,
        progress: !a.quiet,
        map: a.map,
        change: a.change,
        apply_changes: a.changed,
        start: match a.start.as_deref() {
            None => None,
            Some(&[x, y, theta]) if [x, y, theta].iter().all(|v| v.is_finite()) => {
                Some([x, y, theta])
            }
            Some(v) => {
                return Err(format!(
                    "--start {v:?}: three finite numbers X,Y,THETA (m, m, rad) are needed"
                ));
            }
        },
        record: a.record,
        live: a.live.options()?,
        realtime: a.realtime,
        perception: a.perception,
    };
    let run = run_search(&settings, &options).map_err(|e| e.to_string())?;
    write_search_outputs(&run, &a.out).map_err(|e| e.to_string())?;
    out(&result_table(&run.report))?;
    if let Some(r) = &run.recording {
        out(&r.to_string())?;
    }
    out(&format!("wrote {}", a.out.join("report.json").display()))
}

#[cfg(feature = "sim")]
#[derive(Subcommand)]
enum TrainCommand {
    /// The leg detector's random forest: labelled scans from the built-in worlds with people,
    /// trained on some world seeds, validated on held-out seeds and a held-out people model;
    /// writes the core's model file and DIR/report.json.
    Legs(TrainLegsArgs),
}

#[cfg(feature = "sim")]
#[derive(Args)]
struct TrainLegsArgs {
    /// Output directory for report.json.
    #[arg(long)]
    out: PathBuf,
    /// The model file to write (the core's generated source).
    #[arg(long, default_value = "core_nostd/src/leg_model.rs")]
    model: PathBuf,
    /// Scans per world and seed.
    #[arg(long, default_value_t = 200)]
    scans: usize,
    /// Simulator configuration (its lidar) (default: config/sim.toml).
    #[arg(long, value_name = "FILE")]
    sim_config: Option<PathBuf>,
}

#[cfg(feature = "sim")]
#[derive(Args)]
struct SimArgs {
    /// A built-in world (mixed, dead-ends, loops, circles, store-like, ...) or a world file.
    #[arg(long)]
    world: String,
    /// Scripted path, 0..3.
    #[arg(long, default_value_t = 0)]
    path: usize,
    /// The filter's random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The world's seed (sensor, odometry and people noise), separate from the filter's.
    #[arg(long, default_value_t = 1)]
    world_seed: u64,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Run the same filter without text (the laser-only baseline).
    #[arg(long)]
    no_text: bool,
    /// Range variance of the text camera, σ_r² (m²).
    #[arg(long, default_value_t = 0.005)]
    sigma_r2: f32,
    /// Bearing variance of the text camera, σ_θ² (rad²).
    #[arg(long, default_value_t = 0.005)]
    sigma_theta2: f32,
    /// Stop after this much simulated time (s) if the path is not done.
    #[arg(long, default_value_t = 1800.0)]
    max_seconds: f64,
    /// Number of particles (default: the configuration's).
    #[arg(long)]
    particles: Option<u16>,
    /// Configuration file (default: config/contextslam.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulator configuration file: rates, robot, odometry noise, sensors, faults
    /// (default: config/sim.toml).
    #[arg(long, value_name = "FILE")]
    sim_config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Feed the filter the raw scans, without the leg detector's weights.
    #[arg(long)]
    no_legs: bool,
}

#[cfg(feature = "sim")]
fn sim(a: SimArgs) -> Result<(), String> {
    use contextslam_mission::sim_run::{SimOptions, load_sim_config, run_sim_to_dir_with};
    let config = a.config.unwrap_or_else(default_config_path);
    let settings = Settings::load(&config).map_err(|e| e.to_string())?;
    let sim_config = load_sim_config(a.sim_config.as_deref()).map_err(|e| e.to_string())?;
    let options = SimOptions {
        world: a.world,
        path: a.path,
        seed: a.seed,
        world_seed: a.world_seed,
        text: !a.no_text,
        sigma_r2: a.sigma_r2,
        sigma_theta2: a.sigma_theta2,
        max_seconds: a.max_seconds,
        particles: a.particles,
        progress: !a.quiet,
        legs: !a.no_legs,
    };
    let o =
        run_sim_to_dir_with(&settings, &sim_config, &options, &a.out).map_err(|e| e.to_string())?;
    let s = &o.summary;
    out(&format!(
        "{} path {} ({}): path length {:.1} m, driven {:.1} m{}, {} readings, {} updates, {} text sightings, {} collisions; RMSE {:.3} m (odometry {:.3} m); {:.1} s simulated in {:.1} s",
        s.world,
        s.path,
        s.method,
        s.path_length_m,
        s.driven_length_m,
        if s.finished { "" } else { " (time limit)" },
        s.readings,
        s.updates,
        s.text_sightings,
        s.collisions,
        s.rmse_m,
        s.odometry_rmse_m,
        s.sim_seconds,
        s.wall_seconds,
    ))?;
    out(&format!("wrote {}", a.out.display()))
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Map every real log for every seed and evaluate against the ground-truth relations:
    /// median and worst seed (writes DIR/figures.json and every run's outputs).
    Logs(BenchLogsArgs),
    /// The paper's §5.1 experiment: contextSLAM against the same filter without text on the
    /// four §5.1 worlds × 4 paths × 13 noise settings × 3 repeats (writes DIR/runs.csv,
    /// summary.json, rmse_boxplot.svg, trajectories_*.png, map_*.png).
    #[cfg(feature = "sim")]
    Slam(BenchSlamArgs),
    /// The leg detector with the committed model on held-out world seeds: per-beam and
    /// per-cluster precision and recall, ghost walls in maps built from the true poses with and
    /// without its weights (writes DIR/legs.json).
    #[cfg(feature = "sim")]
    Legs(BenchLegsArgs),
    /// The paper's §5.2 product searches (store-like and real store, with and without
    /// shoppers; Tables 1 and 2) and searches in generated stores, judged by the simulator
    /// (writes DIR/search.json and DIR/tables.md).
    #[cfg(feature = "sim")]
    Search(BenchSearchArgs),
    /// The second visit: in generated stores, a blind search, a search of the unchanged store
    /// from its saved map, and of the store re-arranged (blind and from the map); time per
    /// product, products found, stale landmarks (writes DIR/revisit.json and every search's
    /// outputs under DIR/stores/).
    #[cfg(feature = "sim")]
    Revisit(BenchRevisitArgs),
}

#[cfg(feature = "sim")]
#[derive(Args)]
struct BenchRevisitArgs {
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Generated stores (seeds FIRST_SEED, FIRST_SEED + 1, …).
    #[arg(long, default_value_t = 20)]
    stores: usize,
    /// The first store's seed.
    #[arg(long, default_value_t = 2000)]
    first_seed: u64,
    /// Global relocalization trials in the store of identical aisles (0: none).
    #[arg(long, default_value_t = 20)]
    relocalization_trials: usize,
    #[command(flatten)]
    run: BenchRunArgs,
}

/// What the search benchmarks share: how many searches at once, the configuration, the
/// catalogue, the progress bar.
#[cfg(feature = "sim")]
#[derive(Args)]
struct BenchRunArgs {
    /// Searches run at once.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Configuration file (default: config/contextslam.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The product catalogue (default: config/products.toml).
    #[arg(long, value_name = "FILE")]
    catalogue: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Record every search for Foxglove (MCAP, as `search --record`): bench search writes
    /// DIR/recordings/GROUP-K.mcap, bench revisit DIR/stores/SEED/VISIT/recording.mcap.
    #[arg(long)]
    record: bool,
}

#[cfg(feature = "sim")]
fn bench_revisit(a: BenchRevisitArgs) -> Result<(), String> {
    use contextslam_mission::search::bench_revisit::{
        BenchRevisitOptions, figures_table, run_bench_revisit,
    };
    let config = a.run.config.unwrap_or_else(default_config_path);
    let settings = Settings::load(&config).map_err(|e| e.to_string())?;
    let options = BenchRevisitOptions {
        out: a.out.clone(),
        stores: a.stores,
        first_seed: a.first_seed,
        threads: a.run.threads,
        catalogue: a.run.catalogue,
        progress: !a.run.quiet,
        relocalization_trials: a.relocalization_trials,
        record: a.run.record,
    };
    let figures = run_bench_revisit(&settings, &options).map_err(|e| e.to_string())?;
    out(&figures_table(&figures))?;
    out(&format!("wrote {}", a.out.join("revisit.json").display()))
}

#[cfg(feature = "sim")]
#[derive(Args)]
struct BenchSearchArgs {
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Groups to run, comma-separated (default all): store-like, store-like-people,
    /// real-store, real-store-people, generated.
    #[arg(long, value_delimiter = ',')]
    groups: Vec<String>,
    /// Number of generated stores (fixed seeds 1000, 1001, …).
    #[arg(long, default_value_t = 100)]
    generated: usize,
    /// The text camera of every trial (as `search --perception`).
    #[arg(long, value_enum, default_value = "geometric")]
    perception: contextslam_mission::search::search_command::Perception,
    #[command(flatten)]
    run: BenchRunArgs,
}

#[cfg(feature = "sim")]
fn bench_search(a: BenchSearchArgs) -> Result<(), String> {
    use contextslam_mission::search::bench_search::{
        BenchSearchOptions, figures_table, run_bench_search,
    };
    let config = a.run.config.unwrap_or_else(default_config_path);
    let settings = Settings::load(&config).map_err(|e| e.to_string())?;
    let options = BenchSearchOptions {
        out: a.out.clone(),
        groups: a.groups,
        generated: a.generated,
        threads: a.run.threads,
        catalogue: a.run.catalogue,
        progress: !a.run.quiet,
        perception: a.perception,
        record: a.run.record,
    };
    let value = run_bench_search(&settings, &options).map_err(|e| e.to_string())?;
    out(&figures_table(&value))?;
    out(&format!("wrote {}", a.out.join("search.json").display()))
}

#[cfg(feature = "sim")]
#[derive(Args)]
struct BenchLegsArgs {
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// World seeds (held out from training: train legs uses 1–4): a range or a list.
    #[arg(long, default_value = "101,102")]
    seeds: String,
    /// Scans per world and seed.
    #[arg(long, default_value_t = 200)]
    scans: usize,
    /// Configuration file, for the grid's update (default: config/contextslam.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulator configuration (its lidar) (default: config/sim.toml).
    #[arg(long, value_name = "FILE")]
    sim_config: Option<PathBuf>,
}

#[derive(Args)]
struct BenchLogsArgs {
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Directory holding <log>/<log>.clf and <log>/<log>.relations.
    #[arg(long, default_value = "../shared/data/slam")]
    data: PathBuf,
    /// Logs, comma-separated.
    #[arg(long, default_value = "intel,aces", value_delimiter = ',')]
    logs: Vec<String>,
    /// Seeds: a range `1-8` or a list `1,2,5`.
    #[arg(long, default_value = "1-8")]
    seeds: String,
    /// Runs in parallel (default: the machine's cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Number of particles (default: the configuration's).
    #[arg(long)]
    particles: Option<u16>,
    /// Update after this much translation (m), overriding the configuration.
    #[arg(long)]
    linear_update: Option<f32>,
    /// Update after this much rotation (rad), overriding the configuration.
    #[arg(long)]
    angular_update: Option<f32>,
    /// Configuration file (default: config/contextslam.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Record every run for Foxglove (MCAP, as `map --record`) as DIR/LOG_seedN/recording.mcap.
    #[arg(long)]
    record: bool,
}

#[cfg(feature = "sim")]
#[derive(Args)]
struct BenchSlamArgs {
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// A smoke subset (one world, path, setting, repeat; 60 simulated seconds) for CI.
    #[arg(long)]
    quick: bool,
    /// Worlds, comma-separated (default: mixed,dead-ends,loops,circles).
    #[arg(long, value_delimiter = ',')]
    worlds: Option<Vec<String>>,
    /// Path indices, comma-separated (default: 0,1,2,3).
    #[arg(long, value_delimiter = ',')]
    paths: Option<Vec<usize>>,
    /// Noise-setting indices 0..=12, comma-separated (default: all 13).
    #[arg(long, value_delimiter = ',')]
    settings: Option<Vec<usize>>,
    /// Repeats (default: 3).
    #[arg(long)]
    repeats: Option<u32>,
    /// Stop each run after this much simulated time (s).
    #[arg(long)]
    max_seconds: Option<f64>,
    /// Runs in parallel (default: the machine's cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Configuration file (default: config/contextslam.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The simulator's parameters (default: config/sim.toml).
    #[arg(long)]
    sim_config: Option<PathBuf>,
}

#[cfg(feature = "sim")]
fn bench_slam(a: BenchSlamArgs) -> Result<(), String> {
    use contextslam_mission::slam_experiment::{ExperimentPlan, run_experiment};
    let config = a.config.unwrap_or_else(default_config_path);
    let settings = Settings::load(&config).map_err(|e| e.to_string())?;
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let mut plan = if a.quick {
        ExperimentPlan::quick(threads)
    } else {
        ExperimentPlan::full(threads)
    };
    if let Some(w) = a.worlds {
        plan.worlds = w;
    }
    if let Some(p) = a.paths {
        plan.paths = p;
    }
    if let Some(s) = a.settings {
        plan.settings = s;
    }
    if let Some(r) = a.repeats {
        plan.repeats = r;
    }
    if a.max_seconds.is_some() {
        plan.max_seconds = a.max_seconds;
    }
    plan.sim_config = a.sim_config;
    let result = run_experiment(&settings, &plan, &a.out, true).map_err(|e| e.to_string())?;
    out(&result.table)?;
    out(&format!(
        "{} runs in {:.0} s wall time; wrote {}",
        result.rows.len(),
        result.wall_seconds,
        a.out.display()
    ))
}

/// `1-8` or `1,2,5`.
fn parse_seeds(s: &str) -> Result<Vec<u64>, String> {
    let bad = || format!("--seeds: expected a range like 1-8 or a list like 1,2,5, found `{s}`");
    if let Some((a, b)) = s.split_once('-') {
        let (a, b): (u64, u64) = (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        );
        if a > b || b - a > 10_000 {
            return Err(bad());
        }
        return Ok((a..=b).collect());
    }
    s.split(',')
        .map(|x| x.trim().parse().map_err(|_| bad()))
        .collect()
}

#[derive(Args)]
struct MapArgs {
    /// The CARMEN log (.clf).
    #[cfg_attr(
        not(feature = "rosbag"),
        arg(long, required_unless_present = "mcap", conflicts_with = "mcap")
    )]
    #[cfg_attr(
        feature = "rosbag",
        arg(
            long,
            required_unless_present_any = ["mcap", "bag"],
            conflicts_with_all = ["mcap", "bag"]
        )
    )]
    log: Option<PathBuf>,
    /// A ROS 2 recording (.mcap, uncompressed chunks, CDR messages): LaserScan on
    /// --scan-topic, Odometry on --odom-topic, the laser's mounting from /tf_static or /tf.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// A ROS 1 recording (.bag, format 2.0, chunks uncompressed, bz2 or lz4): sensor_msgs/LaserScan on
    /// --scan-topic, nav_msgs/Odometry on --odom-topic, the laser's mounting from /tf_static
    /// or /tf.
    #[cfg(feature = "rosbag")]
    #[arg(long, conflicts_with = "mcap")]
    bag: Option<PathBuf>,
    /// With --mcap or --bag: the LaserScan topic.
    #[arg(long, default_value = "/scan")]
    scan_topic: String,
    /// With --mcap or --bag: the Odometry topic.
    #[arg(long, default_value = "/odom")]
    odom_topic: String,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Number of particles (default: the configuration's).
    #[arg(long)]
    particles: Option<u16>,
    /// The filter's random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Configuration file (default: config/contextslam.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Update after this much translation (m), overriding the configuration.
    #[arg(long)]
    linear_update: Option<f32>,
    /// Update after this much rotation (rad), overriding the configuration.
    #[arg(long)]
    angular_update: Option<f32>,
    /// Skip malformed log lines or MCAP or bag messages (counted in stats.json) instead of
    /// stopping at the first.
    #[arg(long)]
    skip_bad_lines: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Record the replay to FILE (MCAP, for Foxglove Studio): every scan, the causal pose, the
    /// best particle's map and landmarks every 10 s of log, and the final trajectory.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    #[command(flatten)]
    live: LiveArgs,
}

/// `--live [ADDR]` and `--live-wait SECS`, for every command that can record.
#[derive(Args)]
struct LiveArgs {
    /// Serve what --record writes live, over Foxglove's WebSocket protocol, on ADDR (a
    /// loopback address; 127.0.0.1:8765 when no ADDR is given) while the run goes: open
    /// Foxglove → "Open connection" → Foxglove WebSocket → ws://ADDR. Needs a build with
    /// `--features live`.
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = contextslam_mission::foxglove_live::DEFAULT_ADDR
    )]
    live: Option<String>,
    /// With --live: before starting, wait up to SECS for a client to subscribe.
    #[arg(long, value_name = "SECS", default_value_t = 0.0, requires = "live")]
    live_wait: f64,
}

impl LiveArgs {
    fn options(&self) -> Result<Option<contextslam_mission::foxglove_live::LiveOptions>, String> {
        self.live
            .as_deref()
            .map(|addr| {
                contextslam_mission::foxglove_live::LiveOptions::parse(addr, self.live_wait)
            })
            .transpose()
            .map_err(|e| e.to_string())
    }
}

#[derive(Subcommand)]
enum EvalCommand {
    /// The relative-displacement metric of Kümmerle et al. (2009).
    Relations {
        /// Trajectory in TUM format.
        #[arg(long)]
        trajectory: PathBuf,
        /// Relations file (timestamp1 timestamp2 x y z roll pitch yaw).
        #[arg(long)]
        relations: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Writes a line to stdout; a closed pipe (`contextslam … | head`) is not an error.
fn out(line: &str) -> Result<(), String> {
    use std::io::Write;
    match writeln!(std::io::stdout().lock(), "{line}") {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(format!("cannot write to stdout: {e}"))
        }
        _ => Ok(()),
    }
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Map(a) => {
            let config = a.config.unwrap_or_else(default_config_path);
            let settings = Settings::load(&config).map_err(|e| e.to_string())?;
            let options = ReplayOptions {
                particles: a.particles,
                seed: a.seed,
                linear_update: a.linear_update,
                angular_update: a.angular_update,
                progress: !a.quiet,
                skip_bad_lines: a.skip_bad_lines,
            };
            let topics = contextslam_mission::ros_replay::RosTopics {
                scan: a.scan_topic.clone(),
                odom: a.odom_topic.clone(),
            };
            #[cfg(feature = "rosbag")]
            let bag = a.bag.as_ref();
            #[cfg(not(feature = "rosbag"))]
            let bag: Option<&PathBuf> = None;
            use contextslam_mission::map_command::{MapSource, run_map_source};
            let source = match (&a.log, &a.mcap, bag) {
                (Some(log), _, _) => MapSource::Carmen(log),
                (None, Some(mcap), _) => MapSource::Mcap(mcap, &topics),
                #[cfg(feature = "rosbag")]
                (None, None, Some(bag)) => MapSource::Bag(bag, &topics),
                // clap requires one of them.
                _ if cfg!(feature = "rosbag") => return Err("give --log, --mcap or --bag".into()),
                _ => return Err("give --log or --mcap".into()),
            };
            let recording = source.path().to_path_buf();
            let (replay, s, recorded) = run_map_source(
                source,
                &a.out,
                &settings,
                &options,
                a.record.as_deref(),
                a.live.options()?.as_ref(),
            )
            .map_err(|e| e.to_string())?;
            for w in &replay.warnings {
                eprintln!("warning: {w}");
            }
            out(&format!(
                "{}: {} readings, {} filter updates, {:.1} s of log in {:.2} s ({:.0}x real time), update median {:.2} ms / p95 {:.2} ms, filter memory {:.1} MiB reserved / {:.1} MiB used, peak RSS {}",
                recording.display(),
                s.readings,
                s.filter_updates,
                s.log_seconds,
                s.wall_seconds,
                s.real_time_factor,
                s.update_time.median_ms,
                s.update_time.p95_ms,
                s.memory.filter_reserved_bytes as f64 / 1048576.0,
                s.memory.filter_peak_used_bytes as f64 / 1048576.0,
                s.peak_rss_bytes
                    .map(|b| format!("{:.1} MiB", b as f64 / 1048576.0))
                    .unwrap_or_else(|| "n/a".into()),
            ))?;
            if let Some(r) = &recorded {
                out(&r.to_string())?;
            }
            out(&format!("wrote {}", a.out.display()))?;
            Ok(())
        }
        Command::Bench(cmd) => bench(cmd),
        #[cfg(feature = "sim")]
        Command::Sim(a) => sim(a),
        #[cfg(feature = "sim")]
        Command::Search(a) => search(a),
        #[cfg(feature = "sim")]
        Command::Train(TrainCommand::Legs(a)) => train_legs(a),
        Command::Eval(EvalCommand::Relations {
            trajectory,
            relations,
            json,
        }) => {
            let t = read_tum(&trajectory).map_err(|e| e.to_string())?;
            let r = read_relations(&relations).map_err(|e| e.to_string())?;
            let report = evaluate(&t, &r);
            if json {
                out(&serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?)?;
            } else {
                out(&report.to_string())?;
            }
            Ok(())
        }
    }
}

#[cfg(feature = "sim")]
fn train_legs(a: TrainLegsArgs) -> Result<(), String> {
    use contextslam_mission::leg_training::{TrainOptions, train_legs, write_outputs};
    let sim_config = contextslam_mission::sim_run::load_sim_config(a.sim_config.as_deref())
        .map_err(|e| e.to_string())?;
    let options = TrainOptions {
        scans_per_world: a.scans,
        ..TrainOptions::default()
    };
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let (forest, report) = train_legs(&options, sim_config.lidar).map_err(|e| e.to_string())?;
    let command = format!(
        "contextslam train legs --out DIR --scans {}{}",
        a.scans,
        a.sim_config
            .as_ref()
            .map(|p| format!(" --sim-config {}", p.display()))
            .unwrap_or_default()
    );
    write_outputs(&a.model, &a.out, &forest, &report, &command).map_err(|e| e.to_string())?;
    out(&serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?)?;
    out(&format!(
        "wrote {} and {}",
        a.model.display(),
        a.out.join("report.json").display()
    ))
}

fn bench(cmd: BenchCommand) -> Result<(), String> {
    match cmd {
        BenchCommand::Logs(a) => bench_logs(a),
        #[cfg(feature = "sim")]
        BenchCommand::Slam(a) => bench_slam(a),
        #[cfg(feature = "sim")]
        BenchCommand::Legs(a) => bench_legs(a),
        #[cfg(feature = "sim")]
        BenchCommand::Search(a) => bench_search(a),
        #[cfg(feature = "sim")]
        BenchCommand::Revisit(a) => bench_revisit(a),
    }
}

#[cfg(feature = "sim")]
fn bench_legs(a: BenchLegsArgs) -> Result<(), String> {
    let settings =
        Settings::load(&a.config.unwrap_or_else(default_config_path)).map_err(|e| e.to_string())?;
    let sim_config = contextslam_mission::sim_run::load_sim_config(a.sim_config.as_deref())
        .map_err(|e| e.to_string())?;
    let seeds = parse_seeds(&a.seeds)?;
    let forest = contextslam_core::leg_model::forest().map_err(|e| format!("{e:?}"))?;
    let report = contextslam_mission::leg_training::bench_legs(
        &forest,
        &seeds,
        a.scans,
        sim_config.lidar,
        &settings.slam.grid_update_params(),
        settings.slam.grid.resolution_m,
    )
    .map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    let path = a.out.join("legs.json");
    contextslam_mission::atomic_file::write_atomic(&path, json.as_bytes())
        .map_err(|e| e.to_string())?;
    out(&format!(
        "beams: precision {:.4}, recall {:.4}; clusters: precision {:.4}, recall {:.4}\n\
         ghost cells: {} weighted, {} raw ({:.1} % fewer); static cells kept: {:.4} weighted, {:.4} raw\n\
         wrote {}",
        report.beam_precision,
        report.beam_recall,
        report.cluster_precision,
        report.cluster_recall,
        report.ghost_cells_weighted,
        report.ghost_cells_unweighted,
        100.0
            * (1.0
                - report.ghost_cells_weighted as f64 / report.ghost_cells_unweighted.max(1) as f64),
        report.static_cells_recall,
        report.static_cells_recall_unweighted,
        path.display()
    ))
}

fn bench_logs(a: BenchLogsArgs) -> Result<(), String> {
    let BenchLogsArgs {
        out: dir,
        data,
        logs,
        seeds,
        threads,
        particles,
        linear_update,
        angular_update,
        config,
        record,
    } = a;
    let config = config.unwrap_or_else(default_config_path);
    let settings = Settings::load(&config).map_err(|e| e.to_string())?;
    let seeds = parse_seeds(&seeds)?;
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let threads =
        threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let base = ReplayOptions {
        particles,
        linear_update,
        angular_update,
        ..ReplayOptions::default()
    };
    let summaries = contextslam_mission::bench_logs::bench_logs(
        &data, &logs, &seeds, &dir, &settings, &base, threads, record,
    )
    .map_err(|e| e.to_string())?;
    out(
        "| log | seeds | median trans. error (m) | worst (m) | median rot. error (deg) | slowest real-time factor |",
    )?;
    out("| --- | --- | --- | --- | --- | --- |")?;
    for s in &summaries {
        out(&format!(
            "| {} | {} | {:.4} | {:.4} | {:.3} | {:.0}× |",
            s.log,
            s.runs.len(),
            s.trans_median_m,
            s.trans_worst_m,
            s.rot_median_deg,
            s.real_time_factor_min
        ))?;
        let per: Vec<String> = s
            .runs
            .iter()
            .map(|r| format!("{}: {:.4}", r.seed, r.trans_mean_m))
            .collect();
        out(&format!("  {} per seed: {}", s.log, per.join(", ")))?;
    }
    out(&format!("wrote {}", dir.join("figures.json").display()))
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
