//! Replays a recording through contextSLAM (the `contextslam map` command): every laser
//! reading, in file order, goes to the filter with the odometry pose of that reading.
//!
//! One loop, [`replay_with`], replays any [`RecordSource`]: a CARMEN log ([`replay_carmen`]),
//! a ROS 2 MCAP recording ([`crate::mcap_replay::replay_mcap`]) or, with the `rosbag` feature,
//! a ROS 1 bag (`crate::rosbag_replay::replay_bag`), so every format is mapped by the same
//! code.
//!
//! Outputs, as GMapping gives them: the final best particle's path at every reading (the
//! particle's corrected pose at the last update composed with the odometry since), the causal
//! estimate at every reading, and the best particle's map.

use crate::carmen::{CarmenError, CarmenReader, LaserRecord, Record};
use crate::filter_memory::FilterMemory;
use crate::filter_worker::map_snapshot;
use crate::map_output::OccupancyImage;
use crate::mcap_recording::Recorder;
use crate::odometry_sync::{OdometrySync, SyncCounts};
use crate::pose2d::Pose2d;
use crate::settings::Settings;
use crate::timestamp::Timestamp;
use contextslam_core::config::ConfigError;
use contextslam_core::{
    BeamReading, ContextSlam, LaserScan, Outcome, Pose2, ScanGeometry, SlamError,
};
use std::cell::Cell;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Largest scan any command of the mission accepts (a Hokuyo UTM-30LX has 1081 beams): the log
/// replay, the simulator runs, the filter's thread and the leg trainer share it.
pub const MAX_BEAMS: usize = 1081;

/// Choices of one replay (all have defaults from the configuration file).
#[derive(Clone, Copy, Debug, Default)]
pub struct ReplayOptions {
    /// Overrides the configuration's particle count.
    pub particles: Option<u16>,
    /// The filter's seed.
    pub seed: u64,
    /// Overrides the linear update gate (m).
    pub linear_update: Option<f32>,
    /// Overrides the angular update gate (rad).
    pub angular_update: Option<f32>,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Skip malformed log lines (counted) instead of stopping at the first.
    pub skip_bad_lines: bool,
}

/// Why a replay stopped.
///
/// `line` is where in the recording: the 1-based line of a CARMEN log, the 1-based position of
/// the message (all topics counted) in an MCAP file or a bag.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A log line could not be read.
    #[error(transparent)]
    Log(#[from] CarmenError),
    /// An MCAP recording could not be read.
    #[error(transparent)]
    Mcap(#[from] crate::mcap_replay::McapError),
    /// A ROS 1 bag could not be read.
    #[cfg(feature = "rosbag")]
    #[error(transparent)]
    Bag(#[from] crate::rosbag_replay::BagError),
    /// The configuration with the command line's overrides is invalid.
    #[error("configuration field `slam.{}` is out of range (after command-line overrides)", .0.field)]
    Config(ConfigError),
    /// A scan has more beams than the replay accepts.
    #[error("{file}:{line}: laser reading has {beams} beams; at most {max} are supported")]
    TooManyBeams {
        /// The log.
        file: String,
        /// Its line.
        line: usize,
        /// Beams given.
        beams: usize,
        /// The limit.
        max: usize,
    },
    /// The filter stopped.
    #[error("{file}:{line}: the filter stopped: {message}")]
    Filter {
        /// The log.
        file: String,
        /// Line of the reading being processed.
        line: usize,
        /// What happened.
        message: String,
    },
    /// The recording holds no laser reading.
    #[error("{file}: no laser readings ({wanted}) in the recording")]
    NoReadings {
        /// The recording.
        file: String,
        /// What was looked for, e.g. `FLASER or ROBOTLASER1`.
        wanted: String,
    },
}

/// A recording as the replay loop reads it: laser and odometry records in recording order,
/// each laser record carrying the last odometry before it (CARMEN's `FLASER` convention; the
/// loop interpolates it at the reading's time, see [`OdometrySync`]).
pub trait RecordSource {
    /// Why a record could not be read.
    type Error: std::error::Error + Into<ReplayError>;
    /// The next record, `None` at the end.
    fn next_record(&mut self) -> Option<Result<Record, Self::Error>>;
    /// Bytes of the recording read so far (the progress bar's position).
    fn bytes_read(&self) -> u64;
    /// Whether the replay may skip past this error (with `skip_bad_lines`).
    fn skippable(&self, error: &Self::Error) -> bool;
    /// What laser readings are called in this format (for the "no readings" error).
    fn readings_wanted(&self) -> String;
    /// Things the reader had to assume or drop, for the person running the replay.
    fn warnings(&self) -> Vec<String>;
}

impl<R: BufRead> RecordSource for CarmenReader<R> {
    type Error = CarmenError;

    fn next_record(&mut self) -> Option<Result<Record, CarmenError>> {
        self.next()
    }

    fn bytes_read(&self) -> u64 {
        CarmenReader::bytes_read(self)
    }

    fn skippable(&self, _: &CarmenError) -> bool {
        // The reader goes on with the next line (and ends by itself after an I/O error).
        true
    }

    fn readings_wanted(&self) -> String {
        "FLASER or ROBOTLASER1".into()
    }

    fn warnings(&self) -> Vec<String> {
        Vec::new()
    }
}

/// Feeds a [`RecordSource`] to [`OdometrySync`], whose input is CARMEN's record stream: a
/// source error waits here, typed, while a stand-in goes through the aligner (which passes
/// errors on at once, so the one waiting is always the one that stand-in stands for).
struct HeldErrors<S: RecordSource> {
    source: S,
    held: Cell<Option<S::Error>>,
}

impl<S: RecordSource> HeldErrors<S> {
    fn take(&self) -> Option<S::Error> {
        self.held.take()
    }
}

impl<S: RecordSource> Iterator for HeldErrors<S> {
    type Item = Result<Record, CarmenError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self.source.next_record()? {
            Ok(r) => Some(Ok(r)),
            Err(e) => {
                let stand_in = CarmenError {
                    file: String::new(),
                    line: 0,
                    field: String::new(),
                    message: e.to_string(),
                };
                self.held.set(Some(e));
                Some(Err(stand_in))
            }
        }
    }
}

/// Where the filter's memory went.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct MemoryReport {
    /// Bytes reserved for the filter at start (all of its memory, fixed).
    pub filter_reserved_bytes: usize,
    /// Bytes of it in use at the peak (tile and trajectory pools at their peaks).
    pub filter_peak_used_bytes: usize,
    /// Map tiles in use at the peak, of the configured capacity.
    pub peak_tiles: usize,
    /// Trajectory nodes in use at the peak.
    pub peak_trajectory_nodes: usize,
}

/// Everything a replay produced.
pub struct ReplayOutput {
    /// The final best particle's path, one pose per laser reading.
    pub trajectory: Vec<(Timestamp, Pose2d)>,
    /// The causal estimate at each reading (best particle at the time, composed with odometry).
    pub online: Vec<(Timestamp, Pose2d)>,
    /// The best particle's map.
    pub map: Option<OccupancyImage>,
    /// Wall time of each filter update (s).
    pub update_seconds: Vec<f64>,
    /// Log time spanned by the readings: last − first in file order is misleading when
    /// timestamps go backwards, so this is max − min (s).
    pub log_seconds: f64,
    /// Wall time of the replay loop (s).
    pub wall_seconds: f64,
    /// CPU time of the process during the loop (s).
    pub cpu_seconds: f64,
    /// Memory.
    pub memory: MemoryReport,
    /// The filter's counters.
    pub filter_stats: contextslam_core::context_slam::FilterStats,
    /// Malformed lines skipped (with `skip_bad_lines`).
    pub skipped_lines: usize,
    /// The first skipped line's error, if any.
    pub first_skipped: Option<String>,
    /// The configuration used (after overrides).
    pub settings: Settings,
    /// How each reading's odometry was obtained.
    pub odometry_sync: SyncCounts,
    /// What the reader had to assume or drop (e.g. an MCAP recording without the laser's
    /// transform), one sentence each.
    pub warnings: Vec<String>,
}

/// Per reading: its time, the update it follows, and the odometry since that update's anchor.
struct ReadingMeta {
    stamp: Timestamp,
    update: u32,
    since_update: Pose2d,
}

fn to_core(p: &Pose2d) -> Pose2 {
    Pose2::new(p.x as f32, p.y as f32, p.theta as f32)
}

fn from_core(p: &Pose2) -> Pose2d {
    Pose2d::new(f64::from(p.x), f64::from(p.y), f64::from(p.theta))
}

/// Builds the core's scan from a CARMEN reading: readings at or beyond the laser's maximum
/// range are "no return" (CARMEN's convention); the rest, NaN and infinities included, are
/// ranges the core validates (and counts as invalid). `readings` is scratch space, reused.
pub fn build_scan(
    rec: &LaserRecord,
    settings: &Settings,
    readings: &mut Vec<BeamReading>,
    file: &str,
) -> Result<Box<LaserScan<MAX_BEAMS>>, ReplayError> {
    if rec.ranges.len() > MAX_BEAMS || rec.ranges.len() > usize::from(settings.slam.capacity.beams)
    {
        return Err(ReplayError::TooManyBeams {
            file: file.to_string(),
            line: rec.line,
            beams: rec.ranges.len(),
            max: MAX_BEAMS.min(usize::from(settings.slam.capacity.beams)),
        });
    }
    let max_range = rec.max_range.unwrap_or(settings.carmen.flaser_max_range_m);
    readings.clear();
    readings.extend(rec.ranges.iter().map(|&r| {
        if r.is_finite() && r >= max_range {
            BeamReading::NoReturn
        } else {
            BeamReading::Range(r)
        }
    }));
    let geometry = ScanGeometry {
        angle_min: rec.angle_min,
        angle_increment: rec.angle_increment,
        min_range: settings.carmen.min_range_m,
        max_range,
        sensor_pose: to_core(&rec.laser_offset),
    };
    LaserScan::new(
        contextslam_core::Timestamp(rec.ipc_timestamp.0),
        geometry,
        readings,
        None,
    )
    .map(Box::new)
    .map_err(|e| ReplayError::Filter {
        file: file.to_string(),
        line: rec.line,
        message: format!("bad scan geometry: {e:?}"),
    })
}

/// Describes a filter error for a person.
#[must_use]
pub fn describe(e: &SlamError) -> String {
    use contextslam_core::occupancy_grid::GridError;
    use contextslam_core::tile_arena::ArenaError;
    match e {
        SlamError::Map(GridError::OutOfBounds {
            needed_min,
            needed_max,
            map_min,
            map_max,
        }) => format!(
            "a beam reaches outside the map: the map spans x {:.1}..{:.1}, y {:.1}..{:.1} m but needs at least x {:.1}..{:.1}, y {:.1}..{:.1} m; raise slam.grid.width_m / height_m",
            map_min[0],
            map_max[0],
            map_min[1],
            map_max[1],
            needed_min[0].min(map_min[0]),
            needed_max[0].max(map_max[0]),
            needed_min[1].min(map_min[1]),
            needed_max[1].max(map_max[1]),
        ),
        SlamError::Map(GridError::Arena(ArenaError::Full { capacity })) => format!(
            "the map needs more than its {capacity} tiles ({} MiB); raise slam.capacity.map_tiles",
            capacity / 1024
        ),
        SlamError::Trajectory(contextslam_core::ancestry::AncestryError::Full { capacity }) => {
            format!(
                "the trajectory store needs more than its {capacity} nodes; raise slam.capacity.trajectory_nodes"
            )
        }
        other => format!("{other:?}"),
    }
}

fn cpu_now() -> f64 {
    cpu_time::ProcessTime::try_now()
        .map(|t| t.as_duration().as_secs_f64())
        .unwrap_or(0.0)
}

/// Replays the CARMEN log at `path`.
pub fn replay_carmen(
    path: &Path,
    settings: &Settings,
    options: &ReplayOptions,
) -> Result<ReplayOutput, ReplayError> {
    replay_with(path, settings, options, || {
        CarmenReader::open(path).map_err(ReplayError::from)
    })
}

/// Replays the recording at `path`, read by the source `open` gives (called once the
/// configuration with the options' overrides is known to be valid).
pub fn replay_with<S: RecordSource>(
    path: &Path,
    settings: &Settings,
    options: &ReplayOptions,
    open: impl FnOnce() -> Result<S, ReplayError>,
) -> Result<ReplayOutput, ReplayError> {
    replay_recorded(path, settings, options, open, None)
}

/// How far past the robot's path the recorded map window reaches (m): the range of walls a
/// 2D lidar maps from inside a building.
const RECORDED_MAP_REACH_M: f32 = 10.0;

/// [`replay_with`], writing to `record` (`map --record`) as it goes: each scan at its stamp,
/// the causal pose as `/tf`, the best particle's map and landmarks when the recorder's map
/// period has passed, and the final best particle's trajectory at the end.
pub fn replay_recorded<S: RecordSource>(
    path: &Path,
    settings: &Settings,
    options: &ReplayOptions,
    open: impl FnOnce() -> Result<S, ReplayError>,
    mut record: Option<&mut Recorder>,
) -> Result<ReplayOutput, ReplayError> {
    let file = path.display().to_string();
    let mut settings = *settings;
    if let Some(n) = options.particles {
        settings.slam.particles = n;
    }
    if let Some(l) = options.linear_update {
        settings.slam.update.linear_m = l;
    }
    if let Some(a) = options.angular_update {
        settings.slam.update.angular_rad = a;
    }
    settings.slam.validate().map_err(ReplayError::Config)?;
    let source = open()?;
    let wanted = source.readings_wanted();
    let no_readings = || ReplayError::NoReadings {
        file: file.clone(),
        wanted: wanted.clone(),
    };
    let file_len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let bar = if options.progress {
        let b = indicatif::ProgressBar::new(file_len);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} mapping {msg} [{bar:40}] {percent}% {elapsed_precise} eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_message(
            path.file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };

    let mut memory = FilterMemory::for_config(&settings.slam).map_err(ReplayError::Config)?;
    let reserved = memory.reserved_bytes();
    let mut filter: Option<ContextSlam<'_>> = None;
    let mut buffers = Some(memory.buffers());
    let mut readings = Vec::with_capacity(MAX_BEAMS);
    let mut metas: Vec<ReadingMeta> = Vec::new();
    let mut online = Vec::new();
    let mut update_seconds = Vec::new();
    let mut anchor = Pose2d::IDENTITY;
    let mut last_odom = Pose2d::IDENTITY;
    let (mut t_min, mut t_max) = (i64::MAX, i64::MIN);
    let mut skipped_lines = 0usize;
    let mut first_skipped = None;
    let wall0 = Instant::now();
    let cpu0 = cpu_now();
    let held = HeldErrors {
        source,
        held: Cell::new(None),
    };
    let mut lasers = OdometrySync::new(held, settings.carmen.interpolate_odometry);
    let mut since_bar = 0u32;
    let mut path_box: Option<[f32; 4]> = None;
    while let Some(item) = lasers.next() {
        let rec = match item {
            Ok(l) => l,
            Err(stand_in) => match lasers.inner().take() {
                Some(e) if options.skip_bad_lines && lasers.inner().source.skippable(&e) => {
                    skipped_lines += 1;
                    first_skipped.get_or_insert_with(|| e.to_string());
                    continue;
                }
                Some(e) => return Err(e.into()),
                // Only `HeldErrors` makes errors, and it always holds the one it made.
                None => return Err(stand_in.into()),
            },
        };
        since_bar += 1;
        if since_bar >= 64 {
            bar.set_position(lasers.inner().source.bytes_read());
            since_bar = 0;
        }
        let scan = build_scan(&rec, &settings, &mut readings, &file)?;
        let odo = rec.odometry;
        let f = match filter.as_mut() {
            Some(f) => f,
            None => {
                let start = to_core(&odo);
                let b = buffers.take().ok_or_else(no_readings)?;
                filter.insert(
                    ContextSlam::new(settings.slam, b, start, options.seed).map_err(|e| {
                        ReplayError::Filter {
                            file: file.clone(),
                            line: rec.line,
                            message: describe(&e),
                        }
                    })?,
                )
            }
        };
        let t0 = Instant::now();
        let outcome = f.process(&*scan, to_core(&odo), &[]);
        let dt = t0.elapsed().as_secs_f64();
        match outcome {
            Ok(Outcome::Initialized) => anchor = odo,
            Ok(Outcome::Updated { .. }) => {
                anchor = odo;
                update_seconds.push(dt);
            }
            Ok(Outcome::OdometryJump) => {
                // As the filter does: keep the motion since the update, drop the jump.
                let since = Pose2d::between(&anchor, &last_odom);
                anchor = odo.compose(&since.inverse());
            }
            Ok(Outcome::Skipped) => {}
            Err(SlamError::InvalidOdometry) => {
                // Counted by the filter; the reading gets the pose of the last one.
            }
            Err(e) => {
                return Err(ReplayError::Filter {
                    file: file.clone(),
                    line: rec.line,
                    message: describe(&e),
                });
            }
        }
        last_odom = odo;
        let update = f.stats().updates;
        let since_update = Pose2d::between(&anchor, &odo);
        let best = f.best_particle();
        let best_pose = f
            .particle(best)
            .map(|p| from_core(&p.pose))
            .unwrap_or_default();
        let causal = best_pose.compose(&since_update);
        online.push((rec.ipc_timestamp, causal));
        if let Some(r) = record.as_deref_mut() {
            let stamp = rec.ipc_timestamp.0;
            r.scan(stamp, scan.geometry(), &readings);
            r.transform(stamp, to_core(&causal));
            let p = to_core(&best_pose);
            let reach = RECORDED_MAP_REACH_M;
            let b = path_box.get_or_insert([p.x, p.y, p.x, p.y]);
            *b = [b[0].min(p.x), b[1].min(p.y), b[2].max(p.x), b[3].max(p.y)];
            let window = [b[0] - reach, b[1] - reach, b[2] + reach, b[3] + reach];
            if r.map_due(stamp)
                && let Some(m) = map_snapshot(f, best, window)
            {
                r.map(stamp, &m);
            }
        }
        metas.push(ReadingMeta {
            stamp: rec.ipc_timestamp,
            update,
            since_update,
        });
        t_min = t_min.min(rec.ipc_timestamp.0);
        t_max = t_max.max(rec.ipc_timestamp.0);
    }
    bar.finish_and_clear();
    let wall_seconds = wall0.elapsed().as_secs_f64();
    let cpu_seconds = cpu_now() - cpu0;
    let Some(f) = filter else {
        return Err(no_readings());
    };

    // The final best particle's path: its pose at every update, then every reading.
    let best = f.best_particle();
    let mut path: Vec<Option<Pose2d>> = vec![None; f.stats().updates as usize + 1];
    f.walk_trajectory(best, |u, p| {
        if let Some(slot) = path.get_mut(u as usize) {
            *slot = Some(from_core(&p));
        }
    });
    let trajectory = trajectory_of(&metas, &path).collect();
    let map = f.grid(best).and_then(|g| OccupancyImage::from_grid(&g, 10));
    if let Some(r) = record {
        let end = t_max.max(0);
        let estimate: Vec<(i64, Pose2)> = trajectory_of(&metas, &path)
            .map(|(t, p)| (t.0, to_core(&p)))
            .collect();
        r.trajectory(end, &estimate);
    }
    let (_, peak_tiles) = f.tiles_in_use();
    let (_, peak_nodes) = f.trajectory_nodes_in_use();
    let filter_stats = *f.stats();
    drop(f);
    let odometry_sync = lasers.counts();
    let warnings = lasers.inner().source.warnings();
    let memory_report = MemoryReport {
        filter_reserved_bytes: reserved,
        filter_peak_used_bytes: memory.used_bytes(peak_tiles, peak_nodes),
        peak_tiles,
        peak_trajectory_nodes: peak_nodes,
    };
    Ok(ReplayOutput {
        trajectory,
        online,
        map,
        update_seconds,
        log_seconds: if t_max >= t_min {
            (t_max - t_min) as f64 * 1e-6
        } else {
            0.0
        },
        wall_seconds,
        cpu_seconds,
        memory: memory_report,
        filter_stats,
        skipped_lines,
        first_skipped,
        settings,
        odometry_sync,
        warnings,
    })
}

/// Each reading's pose on the final best particle's path: its pose at the reading's update
/// composed with the odometry since.
fn trajectory_of<'a>(
    metas: &'a [ReadingMeta],
    path: &'a [Option<Pose2d>],
) -> impl Iterator<Item = (Timestamp, Pose2d)> + 'a {
    metas.iter().map(|m| {
        let at_update = path
            .get(m.update as usize)
            .copied()
            .flatten()
            .unwrap_or_default();
        (m.stamp, at_update.compose(&m.since_update))
    })
}

/// The default output directory for a log: `out/<log stem>`.
#[must_use]
pub fn default_out_dir(log: &Path) -> PathBuf {
    let stem = log
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "map".into());
    PathBuf::from("out").join(stem)
}
