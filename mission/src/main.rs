//! The `contextslam` command.

use clap::{Args, Parser, Subcommand};
use contextslam_mission::eval::evaluate;
use contextslam_mission::log_replay::ReplayOptions;
use contextslam_mission::map_command::run_map;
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
    /// Map a CARMEN recording with contextSLAM and write trajectory, map and statistics.
    Map(MapArgs),
    /// Evaluate results.
    #[command(subcommand)]
    Eval(EvalCommand),
}

#[derive(Args)]
struct MapArgs {
    /// The CARMEN log (.clf).
    #[arg(long)]
    log: PathBuf,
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
    /// Skip malformed log lines (counted in stats.json) instead of stopping at the first.
    #[arg(long)]
    skip_bad_lines: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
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
            let (_, s) = run_map(&a.log, &a.out, &settings, &options).map_err(|e| e.to_string())?;
            println!(
                "{}: {} readings, {} filter updates, {:.1} s of log in {:.2} s ({:.0}x real time), update median {:.2} ms / p95 {:.2} ms, filter memory {:.1} MiB reserved / {:.1} MiB used, peak RSS {}",
                a.log.display(),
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
            );
            println!("wrote {}", a.out.display());
            Ok(())
        }
        Command::Eval(EvalCommand::Relations {
            trajectory,
            relations,
            json,
        }) => {
            let t = read_tum(&trajectory).map_err(|e| e.to_string())?;
            let r = read_relations(&relations).map_err(|e| e.to_string())?;
            let report = evaluate(&t, &r);
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?
                );
            } else {
                println!("{report}");
            }
            Ok(())
        }
    }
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
