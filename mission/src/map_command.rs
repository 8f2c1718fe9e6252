//! `contextslam map`: replay a recording, then write the trajectory, the causal trajectory,
//! the map (PGM + YAML + PNG) and `stats.json` into the output directory.

use crate::atomic_file::{OutputError, write_atomic};
use crate::log_replay::{ReplayError, ReplayOptions, ReplayOutput, replay_carmen};
use crate::mcap_replay::{McapTopics, replay_mcap};
#[cfg(feature = "rosbag")]
use crate::rosbag_replay::{BagTopics, replay_bag};
use crate::run_stats::MapRunStats;
use crate::settings::Settings;
use crate::tum::write_tum;
use std::path::Path;

/// Why `contextslam map` failed.
#[derive(Debug, thiserror::Error)]
pub enum MapCommandError {
    /// The replay failed.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// An output could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The output directory could not be created.
    #[error("cannot create the output directory `{path}`: {source}")]
    OutDir {
        /// The directory.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// Replays the CARMEN log `log` and writes every output into `out_dir`. Returns the
/// statistics written.
pub fn run_map(
    log: &Path,
    out_dir: &Path,
    settings: &Settings,
    options: &ReplayOptions,
) -> Result<(ReplayOutput, MapRunStats), MapCommandError> {
    map_with(log, out_dir, options, || {
        replay_carmen(log, settings, options)
    })
}

/// Replays the ROS 2 MCAP recording `recording` (scans and odometry on `topics`) and writes
/// the same outputs as [`run_map`].
pub fn run_map_mcap(
    recording: &Path,
    topics: &McapTopics,
    out_dir: &Path,
    settings: &Settings,
    options: &ReplayOptions,
) -> Result<(ReplayOutput, MapRunStats), MapCommandError> {
    map_with(recording, out_dir, options, || {
        replay_mcap(recording, topics, settings, options)
    })
}

/// Replays the ROS 1 bag `bag` (scans and odometry on `topics`) and writes the same outputs
/// as [`run_map`].
#[cfg(feature = "rosbag")]
pub fn run_map_bag(
    bag: &Path,
    topics: &BagTopics,
    out_dir: &Path,
    settings: &Settings,
    options: &ReplayOptions,
) -> Result<(ReplayOutput, MapRunStats), MapCommandError> {
    map_with(bag, out_dir, options, || {
        replay_bag(bag, topics, settings, options)
    })
}

fn map_with(
    recording: &Path,
    out_dir: &Path,
    options: &ReplayOptions,
    replay: impl FnOnce() -> Result<ReplayOutput, ReplayError>,
) -> Result<(ReplayOutput, MapRunStats), MapCommandError> {
    std::fs::create_dir_all(out_dir).map_err(|source| MapCommandError::OutDir {
        path: out_dir.display().to_string(),
        source,
    })?;
    let out = replay()?;
    write_outputs(recording, out_dir, &out, options.seed).map(|stats| (out, stats))
}

/// Writes the outputs of a finished replay.
pub fn write_outputs(
    log: &Path,
    out_dir: &Path,
    out: &ReplayOutput,
    seed: u64,
) -> Result<MapRunStats, MapCommandError> {
    write_tum(&out_dir.join("trajectory.tum"), &out.trajectory)?;
    write_tum(&out_dir.join("trajectory_online.tum"), &out.online)?;
    if let Some(map) = &out.map {
        map.write_map_server(out_dir, "map")?;
        map.write_png(&out_dir.join("map.png"), &out.trajectory)?;
    }
    let stats = MapRunStats::new(&log.display().to_string(), out, seed);
    let json = serde_json::to_vec_pretty(&stats).unwrap_or_default();
    write_atomic(&out_dir.join("stats.json"), &json)?;
    Ok(stats)
}
