//! `contextslam bench slam`: the paper's §5.1 experiment on our code — contextSLAM against the
//! same filter without text, on the four §5.1 worlds, four scripted paths each, the 13 noise
//! settings of the text camera and three repeats (Figures 6–8).
//!
//! Both methods of a pair see the same sensor data: the world seed is a function of (world,
//! path, setting, repeat) only, and the filter seed of the repeat only. The RMSE is Eq. (21):
//! the final best particle's path against the ground truth at every reading, no alignment (both
//! start at the known home pose). The reporting half is [`crate::slam_experiment_report`].

use crate::atomic_file::OutputError;
use crate::settings::Settings;
use crate::sim_paths::PATHS;
use crate::sim_run::{SimOptions, SimOutput, SimRunError, load_sim_config, run_sim_with};
use crate::slam_experiment_report::{
    Method, ReportError, RunRow, box_plot_svg, print_table, summarize, write_runs_csv,
    write_summary_json,
};
use contextslam_sim::sim::SimConfig;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The variances Ξ of §5.1 (m² for range, rad² for bearing).
pub const XI: [f32; 5] = [0.005, 0.015, 0.025, 0.035, 0.045];

/// The §5.1 worlds.
pub const WORLDS: [&str; 4] = ["mixed", "dead-ends", "loops", "circles"];

/// The 13 noise settings `(σ_r², σ_θ²)`: `(a, a)` for every `a ∈ Ξ`, then `(0.005, b)` and
/// `(b, 0.005)` for the four other values `b`.
#[must_use]
pub fn noise_settings() -> Vec<(f32, f32)> {
    let mut out: Vec<(f32, f32)> = XI.iter().map(|&a| (a, a)).collect();
    out.extend(XI.iter().skip(1).map(|&b| (XI[0], b)));
    out.extend(XI.iter().skip(1).map(|&b| (b, XI[0])));
    out
}

/// What to run.
#[derive(Clone, Debug)]
pub struct ExperimentPlan {
    /// World names (built-in) or world files.
    pub worlds: Vec<String>,
    /// Path indices.
    pub paths: Vec<usize>,
    /// Indices into [`noise_settings`].
    pub settings: Vec<usize>,
    /// Repeats `0..repeats`.
    pub repeats: u32,
    /// Each run stops after this much simulated time (s); `None`: the path's end (within the
    /// runner's own limit).
    pub max_seconds: Option<f64>,
    /// Runs in parallel.
    pub threads: usize,
    /// The simulator's parameters (`None`: the committed `config/sim.toml`).
    pub sim_config: Option<PathBuf>,
}

impl ExperimentPlan {
    /// The whole §5.1 experiment: 4 worlds × 4 paths × 13 settings × 3 repeats, both methods.
    #[must_use]
    pub fn full(threads: usize) -> Self {
        ExperimentPlan {
            worlds: WORLDS.iter().map(|s| (*s).to_string()).collect(),
            paths: (0..PATHS).collect(),
            settings: (0..noise_settings().len()).collect(),
            repeats: 3,
            max_seconds: None,
            threads,
            sim_config: None,
        }
    }

    /// `--quick`: one world with few corners, one path, the least noisy setting, one repeat,
    /// 60 simulated seconds: a smoke test of the whole pipeline that CI runs.
    #[must_use]
    pub fn quick(threads: usize) -> Self {
        ExperimentPlan {
            worlds: vec!["dead-ends".to_string()],
            paths: vec![0],
            settings: vec![0],
            repeats: 1,
            max_seconds: Some(60.0),
            threads,
            sim_config: None,
        }
    }

    /// The (world, path, setting, repeat) cells, in a fixed order.
    fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for (wi, w) in self.worlds.iter().enumerate() {
            for &p in &self.paths {
                for &s in &self.settings {
                    for r in 0..self.repeats {
                        out.push(Cell {
                            world: w.clone(),
                            world_index: wi,
                            path: p,
                            setting: s,
                            repeat: r,
                        });
                    }
                }
            }
        }
        out
    }
}

#[derive(Clone, Debug)]
struct Cell {
    world: String,
    world_index: usize,
    path: usize,
    setting: usize,
    repeat: u32,
}

impl Cell {
    /// The world's seed: sensors, odometry and people; the same for both methods of a pair.
    fn world_seed(&self) -> u64 {
        1 + self.world_index as u64 * 1_000_000
            + self.path as u64 * 10_000
            + self.setting as u64 * 100
            + u64::from(self.repeat)
    }

    /// The filter's seed.
    fn filter_seed(&self) -> u64 {
        1 + u64::from(self.repeat)
    }
}

/// Errors of the experiment.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A noise-setting index outside the 13.
    #[error("--settings: index {0} is not one of the 13 noise settings (0..=12)")]
    BadSetting(usize),
    /// A path index outside the four.
    #[error("--paths: index {0} is not one of the {PATHS} paths (0..{PATHS})")]
    BadPath(usize),
    /// Nothing to run.
    #[error("the plan is empty (no world, path, setting or repeat)")]
    Empty,
    /// One run failed.
    #[error("{world} path {path} setting {setting} repeat {repeat} ({method}): {source}")]
    Run {
        /// World.
        world: String,
        /// Path.
        path: usize,
        /// Setting index.
        setting: usize,
        /// Repeat.
        repeat: u32,
        /// Method.
        method: &'static str,
        /// Why.
        source: Box<SimRunError>,
    },
    /// The output directory.
    #[error("cannot create {path}: {source}")]
    OutDir {
        /// Directory.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Writing an output.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// Writing the report.
    #[error(transparent)]
    Report(#[from] ReportError),
    /// The simulator's configuration file.
    #[error(transparent)]
    SimConfig(Box<SimRunError>),
}

/// One job's row, with the whole run kept when it feeds a figure.
type JobResult = Result<(RunRow, Option<SimOutput>), ExperimentError>;

/// What the experiment wrote.
pub struct ExperimentOutput {
    /// Every run.
    pub rows: Vec<RunRow>,
    /// The Markdown table of the summary.
    pub table: String,
    /// Wall time (s).
    pub wall_seconds: f64,
}

/// Runs the plan on `threads` threads and writes into `out`: `runs.csv`, `summary.json`,
/// `rmse_boxplot.svg` (Figure 6), per world `trajectories_<world>.png` (Figure 7: truth red,
/// contextSLAM blue, laser-only black, on contextSLAM's map) and `map_<world>_<method>.png`
/// (Figure 8), both for the first path, setting and repeat of the plan.
pub fn run_experiment(
    settings: &Settings,
    plan: &ExperimentPlan,
    out: &Path,
    progress: bool,
) -> Result<ExperimentOutput, ExperimentError> {
    let all = noise_settings();
    if let Some(&s) = plan.settings.iter().find(|&&s| s >= all.len()) {
        return Err(ExperimentError::BadSetting(s));
    }
    if let Some(&p) = plan.paths.iter().find(|&&p| p >= PATHS) {
        return Err(ExperimentError::BadPath(p));
    }
    let cells = plan.cells();
    if cells.is_empty() {
        return Err(ExperimentError::Empty);
    }
    let sim_config = load_sim_config(plan.sim_config.as_deref())
        .map_err(|e| ExperimentError::SimConfig(Box::new(e)))?;
    std::fs::create_dir_all(out).map_err(|source| ExperimentError::OutDir {
        path: out.display().to_string(),
        source,
    })?;
    let started = std::time::Instant::now();
    // Jobs: every cell × both methods; a pair's runs are independent jobs.
    let jobs: Vec<(usize, Method)> = (0..cells.len())
        .flat_map(|i| [(i, Method::ContextSlam), (i, Method::LaserOnly)])
        .collect();
    let bar = progress.then(|| {
        let b = indicatif::ProgressBar::new(jobs.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<JobResult>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let threads = plan.threads.clamp(1, 64);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let j = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(ci, method)) = jobs.get(j) else {
                        break;
                    };
                    let cell = &cells[ci];
                    let r = run_one(settings, &sim_config, plan, cell, method, &all);
                    // Keep whole outputs only for the figure runs (first path/setting/repeat).
                    let r = r.map(|(row, output)| {
                        let keep = cell.path == plan.paths[0]
                            && cell.setting == plan.settings[0]
                            && cell.repeat == 0;
                        (row, keep.then_some(output))
                    });
                    if let Ok(mut guard) = results.lock()
                        && let Some(slot) = guard.get_mut(j)
                    {
                        *slot = Some(r);
                    }
                    if let Some(b) = &bar {
                        b.inc(1);
                    }
                }
            });
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let results = results.into_inner().unwrap_or_default();
    let mut rows = Vec::with_capacity(results.len());
    let mut figure_runs: Vec<(usize, Method, SimOutput)> = Vec::new();
    for (j, r) in results.into_iter().enumerate() {
        // Every job ran (the loop above takes each index once); a missing slot is a bug of
        // this function, reported as an empty plan rather than a panic.
        let (row, output) = r.ok_or(ExperimentError::Empty)??;
        if let (Some(o), Some(&(ci, m))) = (output, jobs.get(j)) {
            figure_runs.push((cells[ci].world_index, m, o));
        }
        rows.push(row);
    }
    write_runs_csv(&out.join("runs.csv"), &rows)?;
    let summary = summarize(&rows);
    write_summary_json(&out.join("summary.json"), &summary)?;
    crate::atomic_file::write_atomic(
        &out.join("rmse_boxplot.svg"),
        box_plot_svg(&rows).as_bytes(),
    )?;
    write_figures(out, plan, &figure_runs)?;
    Ok(ExperimentOutput {
        rows,
        table: print_table(&summary),
        wall_seconds: started.elapsed().as_secs_f64(),
    })
}

fn run_one(
    settings: &Settings,
    sim_config: &SimConfig,
    plan: &ExperimentPlan,
    cell: &Cell,
    method: Method,
    all: &[(f32, f32)],
) -> Result<(RunRow, SimOutput), ExperimentError> {
    let (sigma_r2, sigma_theta2) = all.get(cell.setting).copied().unwrap_or((XI[0], XI[0]));
    let defaults = SimOptions::default();
    let options = SimOptions {
        world: cell.world.clone(),
        path: cell.path,
        seed: cell.filter_seed(),
        world_seed: cell.world_seed(),
        text: method == Method::ContextSlam,
        sigma_r2,
        sigma_theta2,
        max_seconds: plan.max_seconds.unwrap_or(defaults.max_seconds),
        particles: None,
        progress: false,
        legs: defaults.legs,
    };
    let output =
        run_sim_with(settings, sim_config, &options).map_err(|source| ExperimentError::Run {
            world: cell.world.clone(),
            path: cell.path,
            setting: cell.setting,
            repeat: cell.repeat,
            method: method.as_str(),
            source: Box::new(source),
        })?;
    let s = &output.summary;
    let row = RunRow {
        world: cell.world.clone(),
        path: cell.path as u32,
        sigma_r2,
        sigma_theta2,
        repeat: cell.repeat,
        seed: cell.world_seed(),
        method,
        rmse_m: s.rmse_m,
        path_length_m: s.path_length_m,
        collisions: s.collisions,
        wall_seconds: s.wall_seconds,
    };
    Ok((row, output))
}

/// Figures 7 and 8 for each world of the plan, from its first path, setting and repeat.
fn write_figures(
    out: &Path,
    plan: &ExperimentPlan,
    runs: &[(usize, Method, SimOutput)],
) -> Result<(), ExperimentError> {
    for (wi, world) in plan.worlds.iter().enumerate() {
        let name = file_stem(world);
        let find = |m: Method| runs.iter().find(|r| r.0 == wi && r.1 == m).map(|r| &r.2);
        let (Some(ctx), Some(laser)) = (find(Method::ContextSlam), find(Method::LaserOnly)) else {
            continue;
        };
        for (m, o) in [(Method::ContextSlam, ctx), (Method::LaserOnly, laser)] {
            if let Some(map) = &o.map {
                map.write_png(
                    &out.join(format!("map_{name}_{}.png", m.as_str())),
                    &o.estimate,
                )?;
            }
        }
        if let Some(map) = &ctx.map {
            map.write_png_with_paths(
                &out.join(format!("trajectories_{name}.png")),
                &[
                    (&ctx.truth, [220, 30, 30]),
                    (&laser.estimate, [0, 0, 0]),
                    (&ctx.estimate, [30, 60, 230]),
                ],
            )?;
        }
    }
    Ok(())
}

/// A world name usable in a file name (a world file's stem).
fn file_stem(world: &str) -> String {
    let p = PathBuf::from(world);
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| world.to_string())
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thirteen_settings_as_the_paper_states() {
        let s = noise_settings();
        assert_eq!(s.len(), 13);
        for a in XI {
            assert!(s.contains(&(a, a)));
        }
        for b in &XI[1..] {
            assert!(s.contains(&(0.005, *b)) && s.contains(&(*b, 0.005)));
        }
        let mut d = s.clone();
        d.sort_by(|x, y| x.partial_cmp(y).unwrap());
        d.dedup();
        assert_eq!(d.len(), 13, "no duplicates");
    }

    #[test]
    fn both_methods_of_a_pair_share_the_world_seed_and_cells_differ() {
        let plan = ExperimentPlan::full(1);
        let cells = plan.cells();
        assert_eq!(cells.len(), 4 * 4 * 13 * 3);
        let mut seeds: Vec<u64> = cells.iter().map(Cell::world_seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), cells.len(), "every cell its own sensor data");
    }

    #[test]
    fn bad_plans_are_rejected() {
        let settings = Settings::load(&crate::settings::default_config_path()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut plan = ExperimentPlan::quick(1);
        plan.settings = vec![13];
        assert!(matches!(
            run_experiment(&settings, &plan, dir.path(), false),
            Err(ExperimentError::BadSetting(13))
        ));
        let mut plan = ExperimentPlan::quick(1);
        plan.paths = vec![4];
        assert!(matches!(
            run_experiment(&settings, &plan, dir.path(), false),
            Err(ExperimentError::BadPath(4))
        ));
        let mut plan = ExperimentPlan::quick(1);
        plan.repeats = 0;
        assert!(matches!(
            run_experiment(&settings, &plan, dir.path(), false),
            Err(ExperimentError::Empty)
        ));
    }
}
