//! `stats.json` of a mapping run: what was processed, how fast, with how much memory, under
//! which configuration and code.

use crate::log_replay::{MemoryReport, ReplayOutput};
use contextslam_core::context_slam::FilterStats;
use serde::Serialize;

/// Percentiles of per-update wall times, in milliseconds.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct TimeSummary {
    /// Median.
    pub median_ms: f64,
    /// 95th percentile (nearest rank).
    pub p95_ms: f64,
    /// Maximum.
    pub max_ms: f64,
    /// Mean.
    pub mean_ms: f64,
}

impl TimeSummary {
    /// Summary of durations in seconds.
    #[must_use]
    pub fn of(seconds: &[f64]) -> TimeSummary {
        if seconds.is_empty() {
            return TimeSummary::default();
        }
        let mut v: Vec<f64> = seconds.iter().map(|s| s * 1e3).collect();
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        TimeSummary {
            median_ms: rank(0.5),
            p95_ms: rank(0.95),
            max_ms: v[v.len() - 1],
            mean_ms: v.iter().sum::<f64>() / v.len() as f64,
        }
    }
}

/// Everything in `stats.json`.
#[derive(Clone, Debug, Serialize)]
pub struct MapRunStats {
    /// The log replayed.
    pub log: String,
    /// Laser readings processed.
    pub readings: usize,
    /// Filter updates.
    pub filter_updates: u32,
    /// Per-update time.
    pub update_time: TimeSummary,
    /// Wall time of the replay (s).
    pub wall_seconds: f64,
    /// CPU time of the replay (s).
    pub cpu_seconds: f64,
    /// Log time covered (s).
    pub log_seconds: f64,
    /// Log time / wall time.
    pub real_time_factor: f64,
    /// Filter memory.
    pub memory: MemoryReport,
    /// The process's peak resident set size (bytes), where the OS reports it.
    pub peak_rss_bytes: Option<u64>,
    /// Particles.
    pub particles: u16,
    /// Seed.
    pub seed: u64,
    /// Update gates used (m, rad).
    pub linear_update_m: f32,
    /// Angular gate (rad).
    pub angular_update_rad: f32,
    /// Hash of the configuration's values.
    pub config_hash: String,
    /// Git commit of the binary.
    pub git_commit: String,
    /// The filter's counters.
    pub filter: FilterStats,
    /// Malformed log lines skipped.
    pub skipped_lines: usize,
    /// The first of them.
    pub first_skipped: Option<String>,
    /// How each reading's odometry was obtained.
    pub odometry_sync: crate::odometry_sync::SyncCounts,
}

/// Peak resident set size from `/proc/self/status` (Linux), in bytes.
#[must_use]
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The git commit this binary was built from.
#[must_use]
pub fn git_commit() -> &'static str {
    env!("CONTEXTSLAM_GIT_COMMIT")
}

impl MapRunStats {
    /// Collects the statistics of a replay.
    #[must_use]
    pub fn new(log: &str, out: &ReplayOutput, seed: u64) -> MapRunStats {
        let s = &out.settings.slam;
        MapRunStats {
            log: log.to_string(),
            readings: out.trajectory.len(),
            filter_updates: out.filter_stats.updates,
            update_time: TimeSummary::of(&out.update_seconds),
            wall_seconds: out.wall_seconds,
            cpu_seconds: out.cpu_seconds,
            log_seconds: out.log_seconds,
            real_time_factor: if out.wall_seconds > 0.0 {
                out.log_seconds / out.wall_seconds
            } else {
                0.0
            },
            memory: out.memory,
            peak_rss_bytes: peak_rss_bytes(),
            particles: s.particles,
            seed,
            linear_update_m: s.update.linear_m,
            angular_update_rad: s.update.angular_rad,
            config_hash: out.settings.hash(),
            git_commit: git_commit().to_string(),
            filter: out.filter_stats,
            skipped_lines: out.skipped_lines,
            first_skipped: out.first_skipped.clone(),
            odometry_sync: out.odometry_sync,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles() {
        let s = TimeSummary::of(&[0.001, 0.002, 0.003, 0.004]);
        assert!((s.median_ms - 2.0).abs() < 1e-9);
        assert!((s.p95_ms - 4.0).abs() < 1e-9);
        assert!((s.max_ms - 4.0).abs() < 1e-9);
    }
}
