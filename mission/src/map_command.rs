//! `contextslam map`: replay a recording, then write the trajectory, the causal trajectory,
//! the map (PGM + YAML + PNG) and `stats.json` into the output directory.

use crate::atomic_file::{OutputError, write_atomic};
use crate::carmen::CarmenReader;
use crate::foxglove_live::LiveOptions;
use crate::log_replay::{ReplayError, ReplayOptions, ReplayOutput, replay_recorded};
use crate::mcap_recording::{RecordError, Recorded, Recorder};
use crate::mcap_replay::{McapFile, McapTopics};
use crate::ros_replay::replay_ros_recorded;
#[cfg(feature = "rosbag")]
use crate::rosbag_replay::{BagFile, BagTopics};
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
    /// The recording (`--record`) could not be written, or the live server (`--live`) could
    /// not start.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The output directory could not be created.
    #[error("cannot create the output directory `{path}`: {source}")]
    OutDir {
        /// The directory.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// What `contextslam map` reads.
#[derive(Clone, Copy, Debug)]
pub enum MapSource<'a> {
    /// A CARMEN log.
    Carmen(&'a Path),
    /// A ROS 2 MCAP recording, scans and odometry on the topics.
    Mcap(&'a Path, &'a McapTopics),
    /// A ROS 1 bag, scans and odometry on the topics.
    #[cfg(feature = "rosbag")]
    Bag(&'a Path, &'a BagTopics),
}

impl MapSource<'_> {
    /// The recording's file.
    #[must_use]
    pub fn path(&self) -> &Path {
        match self {
            MapSource::Carmen(p) | MapSource::Mcap(p, _) => p,
            #[cfg(feature = "rosbag")]
            MapSource::Bag(p, _) => p,
        }
    }
}

/// Log time between two maps in a `map --record` recording (µs): a long log's recording stays
/// tens of megabytes (one map a second, as a search records, would be a gigabyte for the
/// 45-minute Intel log).
pub const MAP_RECORD_PERIOD_US: i64 = 10_000_000;

/// Replays `source`, writes every output into `out_dir` and, with `record`, an MCAP recording
/// of the replay for Foxglove (scans, the causal pose, the best particle's map and landmarks,
/// the final trajectory). Returns the statistics written and the recording's summary.
pub fn run_map_source(
    source: MapSource<'_>,
    out_dir: &Path,
    settings: &Settings,
    options: &ReplayOptions,
    record: Option<&Path>,
    live: Option<&LiveOptions>,
) -> Result<(ReplayOutput, MapRunStats, Option<Recorded>), MapCommandError> {
    std::fs::create_dir_all(out_dir).map_err(|source| MapCommandError::OutDir {
        path: out_dir.display().to_string(),
        source,
    })?;
    let mut recorder =
        Recorder::open(record, live)?.map(|r| r.with_map_period(MAP_RECORD_PERIOD_US));
    let rec = recorder.as_mut();
    let out = match source {
        MapSource::Carmen(log) => replay_recorded(
            log,
            settings,
            options,
            || CarmenReader::open(log).map_err(ReplayError::from),
            rec,
        )?,
        MapSource::Mcap(path, topics) => {
            replay_ros_recorded::<McapFile>(path, topics, settings, options, rec)?
        }
        #[cfg(feature = "rosbag")]
        MapSource::Bag(path, topics) => {
            replay_ros_recorded::<BagFile>(path, topics, settings, options, rec)?
        }
    };
    let stats = write_outputs(source.path(), out_dir, &out, options.seed)?;
    let summary = match recorder {
        Some(r) => Some(r.finish()?),
        None => None,
    };
    Ok((out, stats, summary))
}

/// [`run_map_source`] without a recording or a live server: replays `source` and writes
/// every output into `out_dir`. Returns the statistics written.
pub fn run_map(
    source: MapSource<'_>,
    out_dir: &Path,
    settings: &Settings,
    options: &ReplayOptions,
) -> Result<(ReplayOutput, MapRunStats), MapCommandError> {
    run_map_source(source, out_dir, settings, options, None, None).map(|(o, s, _)| (o, s))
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
