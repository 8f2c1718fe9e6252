//! `contextslam bench logs`: the accuracy figures of the core issue in one command — every log
//! (Intel, ACES) × seed, mapped with one configuration, evaluated against the ground-truth
//! relations (Kümmerle et al. 2009), summarised as the median and the worst seed. Runs on all
//! cores; writes `figures.json` and each run's outputs.

use crate::eval::{EvalReport, evaluate};
use crate::log_replay::ReplayOptions;
use crate::map_command::{MapCommandError, MapSource, run_map_source};
use crate::relations::{RelationsError, read_relations};
use crate::settings::Settings;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// One run's figures.
#[derive(Clone, Debug, Serialize)]
pub struct RunFigures {
    /// Log name.
    pub log: String,
    /// Seed.
    pub seed: u64,
    /// Mean absolute translational error (m).
    pub trans_mean_m: f64,
    /// Mean squared translational error (m²).
    pub trans_sq_mean_m2: f64,
    /// Mean absolute rotational error (deg).
    pub rot_mean_deg: f64,
    /// Mean squared rotational error (deg²).
    pub rot_sq_mean_deg2: f64,
    /// Real-time factor (log time / wall time).
    pub real_time_factor: f64,
    /// Per-update time, median (ms).
    pub update_median_ms: f64,
    /// Peak resident set size of the process (bytes); runs share the process, so this is an
    /// upper bound for one run.
    pub peak_rss_bytes: Option<u64>,
    /// Filter memory in use at the peak (bytes).
    pub filter_peak_used_bytes: usize,
    /// Full evaluation.
    pub eval: EvalReport,
}

/// Median and worst over the seeds of one log.
#[derive(Clone, Debug, Serialize)]
pub struct LogSummary {
    /// Log name.
    pub log: String,
    /// Median of the per-seed mean translational errors (m).
    pub trans_median_m: f64,
    /// Worst of them (m).
    pub trans_worst_m: f64,
    /// Median rotational error (deg).
    pub rot_median_deg: f64,
    /// Slowest real-time factor.
    pub real_time_factor_min: f64,
    /// Runs.
    pub runs: Vec<RunFigures>,
}

/// Why the benchmark failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A map run failed.
    #[error(transparent)]
    Map(#[from] MapCommandError),
    /// Relations could not be read.
    #[error(transparent)]
    Relations(#[from] RelationsError),
    /// A run found no matching relations.
    #[error("{0}: no relation matched the trajectory")]
    NoMatch(String),
    /// Output failed.
    #[error(transparent)]
    Output(#[from] crate::atomic_file::OutputError),
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Runs every `(log, seed)`; `data` holds `<log>/<log>.clf` and `.relations`. With `record`,
/// each run is recorded for Foxglove as `OUT/LOG_seedN/recording.mcap`.
#[allow(clippy::too_many_arguments)] // The command's options, each its own meaning.
pub fn bench_logs(
    data: &Path,
    logs: &[String],
    seeds: &[u64],
    out: &Path,
    settings: &Settings,
    base: &ReplayOptions,
    threads: usize,
    record: bool,
) -> Result<Vec<LogSummary>, BenchError> {
    let jobs: Vec<(String, u64)> = logs
        .iter()
        .flat_map(|l| seeds.iter().map(move |&s| (l.clone(), s)))
        .collect();
    let next = Mutex::new(0usize);
    let results: Mutex<Vec<Result<RunFigures, BenchError>>> = Mutex::new(Vec::new());
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {msg} [{bar:30}] {pos}/{len} runs {elapsed_precise}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message("bench logs");
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| {
                loop {
                    let job = {
                        let mut n = next
                            .lock()
                            .unwrap_or_else(std::sync::PoisonError::into_inner);
                        let j = jobs.get(*n).cloned();
                        *n += 1;
                        j
                    };
                    let Some((log, seed)) = job else { break };
                    let r = run_one(data, &log, seed, out, settings, base, record);
                    bar.inc(1);
                    results
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .push(r);
                }
            });
        }
    });
    bar.finish_and_clear();
    let mut runs = Vec::new();
    for r in results
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
    {
        runs.push(r?);
    }
    let summaries: Vec<LogSummary> = logs
        .iter()
        .map(|log| {
            let mut rs: Vec<RunFigures> = runs.iter().filter(|r| &r.log == log).cloned().collect();
            rs.sort_by_key(|r| r.seed);
            LogSummary {
                log: log.clone(),
                trans_median_m: median(rs.iter().map(|r| r.trans_mean_m).collect()),
                trans_worst_m: rs.iter().map(|r| r.trans_mean_m).fold(f64::NAN, f64::max),
                rot_median_deg: median(rs.iter().map(|r| r.rot_mean_deg).collect()),
                real_time_factor_min: rs
                    .iter()
                    .map(|r| r.real_time_factor)
                    .fold(f64::NAN, f64::min),
                runs: rs,
            }
        })
        .collect();
    let json = serde_json::to_vec_pretty(&summaries).unwrap_or_default();
    crate::atomic_file::write_atomic(&out.join("figures.json"), &json)?;
    Ok(summaries)
}

fn run_one(
    data: &Path,
    log: &str,
    seed: u64,
    out: &Path,
    settings: &Settings,
    base: &ReplayOptions,
    record: bool,
) -> Result<RunFigures, BenchError> {
    let clf = data.join(log).join(format!("{log}.clf"));
    let rel = read_relations(&data.join(log).join(format!("{log}.relations")))?;
    let dir: PathBuf = out.join(format!("{log}_seed{seed}"));
    let options = ReplayOptions {
        seed,
        progress: false,
        ..*base
    };
    let recording = dir.join("recording.mcap");
    let (replay, stats, _) = run_map_source(
        MapSource::Carmen(&clf),
        &dir,
        settings,
        &options,
        record.then_some(recording.as_path()),
        None,
    )?;
    let eval = evaluate(&replay.trajectory, &rel);
    let (Some(t), Some(r)) = (eval.translational, eval.rotational) else {
        return Err(BenchError::NoMatch(log.to_string()));
    };
    Ok(RunFigures {
        log: log.to_string(),
        seed,
        trans_mean_m: t.mean,
        trans_sq_mean_m2: t.mean_squared,
        rot_mean_deg: r.mean,
        rot_sq_mean_deg2: r.mean_squared,
        real_time_factor: stats.real_time_factor,
        update_median_ms: stats.update_time.median_ms,
        peak_rss_bytes: stats.peak_rss_bytes,
        filter_peak_used_bytes: stats.memory.filter_peak_used_bytes,
        eval,
    })
}
