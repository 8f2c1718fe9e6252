//! `contextslam bench search`: the paper's §5.2 product searches (Tables 1 and 2) and
//! randomized trials in generated stores, every trial judged by the simulator's referee.
//!
//! **Time per product** = a trial's total time (start to back home) ÷ the products on its list,
//! averaged over the trials. The paper's own tables are recomputed with the same formula and
//! printed beside ours (DESIGN.md's errata: the paper's 79.5 s is a different sum).

use crate::atomic_file::write_atomic;
use crate::search::catalogue::Catalogue;
use crate::search::search_command::{
    SearchError, SearchOptions, SearchReport, TickStats, run_search_with,
};
use crate::settings::Settings;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The paper's Table 1 (store-like): per trial, the attempts per product (tea, cereal, pasta,
/// household; `None` = not on the list) and the total time (s). No people, then people.
pub const PAPER_TABLE1: [[([Option<u8>; 4], f64); 10]; 2] = {
    const N: Option<u8> = None;
    const fn s(v: u8) -> Option<u8> {
        Some(v)
    }
    [
        [
            ([s(1), s(1), s(2), N], 230.0),
            ([s(1), s(1), s(1), N], 170.0),
            ([N, s(1), s(1), s(1)], 240.0),
            ([N, s(1), s(1), s(1)], 285.0),
            ([s(1), N, s(2), s(1)], 250.0),
            ([s(1), N, s(1), s(1)], 205.0),
            ([s(1), s(1), N, s(1)], 230.0),
            ([s(1), s(1), N, s(1)], 270.0),
            ([s(1), s(1), s(1), s(1)], 270.0),
            ([s(1), s(1), s(1), s(1)], 235.0),
        ],
        [
            ([s(1), s(1), s(1), N], 225.0),
            ([s(1), s(1), s(1), N], 200.0),
            ([N, s(1), s(3), s(1)], 835.0),
            ([N, s(2), s(3), s(1)], 519.0),
            ([s(1), N, s(1), s(3)], 390.0),
            ([s(1), N, s(2), s(2)], 346.0),
            ([s(1), s(2), N, s(1)], 282.0),
            ([s(1), s(2), N, s(1)], 320.0),
            ([s(1), s(1), s(1), s(1)], 360.0),
            ([s(1), s(1), s(1), s(1)], 303.0),
        ],
    ]
};

/// The paper's Table 2 (real store): crackers, cereal, granola, honey; no people, then two
/// people; five trials each.
pub const PAPER_TABLE2: [[([Option<u8>; 4], f64); 5]; 2] = {
    const N: Option<u8> = None;
    const fn s(v: u8) -> Option<u8> {
        Some(v)
    }
    [
        [
            ([s(1), s(1), s(1), N], 400.0),
            ([N, s(1), s(2), s(1)], 364.0),
            ([s(1), N, s(1), s(1)], 405.0),
            ([s(1), s(1), N, s(1)], 290.0),
            ([s(1), s(1), s(1), s(1)], 424.0),
        ],
        [
            ([s(2), s(2), s(1), N], 396.0),
            ([N, s(1), s(2), s(1)], 390.0),
            ([s(2), N, s(2), s(1)], 240.0),
            ([s(1), s(2), N, s(1)], 395.0),
            ([s(1), s(2), s(1), s(1)], 420.0),
        ],
    ]
};

/// Mean attempts per product and mean time per product of a paper table.
#[must_use]
pub fn paper_figures(trials: &[([Option<u8>; 4], f64)]) -> (f64, f64) {
    let (mut attempts, mut products, mut tpp) = (0.0, 0.0, 0.0);
    for (row, time) in trials {
        let n = row.iter().flatten().count() as f64;
        attempts += row.iter().flatten().map(|&a| f64::from(a)).sum::<f64>();
        products += n;
        tpp += time / n.max(1.0);
    }
    (
        attempts / products.max(1.0),
        tpp / trials.len().max(1) as f64,
    )
}

/// One trial to run.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    /// Which group of the figures.
    pub group: String,
    /// The world.
    pub world: String,
    /// The list.
    pub products: Vec<String>,
    /// Shoppers.
    pub people: usize,
    /// Seed of filter and world.
    pub seed: u64,
}

/// One trial's result.
#[derive(Clone, Debug, Serialize)]
pub struct TrialResult {
    /// The trial.
    pub trial: Trial,
    /// Its report (`None` when it could not run: see `error`).
    pub report: Option<SearchReport>,
    /// Why it could not run.
    pub error: Option<String>,
}

/// The figures of one group.
#[derive(Clone, Debug, Serialize)]
pub struct GroupFigures {
    /// The group.
    pub group: String,
    /// Trials.
    pub trials: usize,
    /// Trials that ran.
    pub ran: usize,
    /// Items found / items listed.
    pub found_fraction: f64,
    /// Mean attempts per found product.
    pub mean_attempts: f64,
    /// Mean over trials of total time ÷ products listed (s).
    pub time_per_product_s: f64,
    /// Trials that ended back home.
    pub returned_home: usize,
    /// Collisions over all trials.
    pub collisions: u64,
    /// Person contacts over all trials.
    pub person_contacts: u64,
    /// Least clearance to a person over all trials (m).
    pub min_person_clearance_m: Option<f32>,
    /// Control tick compute over all trials' ticks: the medians' median, the largest p95 and
    /// max, and the deadline misses summed.
    pub tick_median_ms: f64,
    /// Largest per-trial p95 (ms).
    pub tick_p95_ms: f64,
    /// Largest tick (ms).
    pub tick_max_ms: f64,
    /// Deadline misses summed.
    pub deadline_misses: u64,
    /// Median over trials of the per-trial median filter update (ms), on its own thread.
    pub filter_update_median_ms: f64,
    /// Terminal states and how often.
    pub terminal_states: Vec<(String, usize)>,
}

fn group_figures(group: &str, results: &[&TrialResult]) -> GroupFigures {
    let reports: Vec<&SearchReport> = results.iter().filter_map(|r| r.report.as_ref()).collect();
    let listed: usize = reports.iter().map(|r| r.products.len()).sum();
    let found: usize = reports
        .iter()
        .map(|r| r.products.iter().filter(|p| p.found).count())
        .sum();
    let attempts: u32 = reports
        .iter()
        .flat_map(|r| r.products.iter().filter(|p| p.found).map(|p| p.attempts))
        .sum();
    let tpp: f64 = reports
        .iter()
        .map(|r| r.total_time_s / r.products.len().max(1) as f64)
        .sum::<f64>()
        / reports.len().max(1) as f64;
    let medians: Vec<f64> = reports.iter().map(|r| r.tick_ms.median).collect();
    let filter: Vec<f64> = reports
        .iter()
        .map(|r| r.tick_ms.filter_update.median)
        .collect();
    let mut states: Vec<(String, usize)> = Vec::new();
    for r in &reports {
        match states.iter_mut().find(|(s, _)| *s == r.terminal_state) {
            Some(e) => e.1 += 1,
            None => states.push((r.terminal_state.clone(), 1)),
        }
    }
    GroupFigures {
        group: group.to_owned(),
        trials: results.len(),
        ran: reports.len(),
        found_fraction: found as f64 / listed.max(1) as f64,
        mean_attempts: f64::from(attempts) / found.max(1) as f64,
        time_per_product_s: tpp,
        returned_home: reports.iter().filter(|r| r.returned_home).count(),
        collisions: reports.iter().map(|r| r.collisions).sum(),
        person_contacts: reports.iter().map(|r| r.person_contacts).sum(),
        min_person_clearance_m: reports
            .iter()
            .filter_map(|r| r.min_person_clearance_m)
            .reduce(f32::min),
        tick_median_ms: TickStats::of(&medians).median,
        tick_p95_ms: reports.iter().map(|r| r.tick_ms.p95).fold(0.0, f64::max),
        tick_max_ms: reports.iter().map(|r| r.tick_ms.max).fold(0.0, f64::max),
        deadline_misses: reports.iter().map(|r| r.tick_ms.deadline_misses).sum(),
        filter_update_median_ms: TickStats::of(&filter).median,
        terminal_states: states,
    }
}

/// Options of the benchmark.
#[derive(Clone, Debug)]
pub struct BenchSearchOptions {
    /// Output directory.
    pub out: PathBuf,
    /// Groups to run (all when empty): store-like, store-like-people, real-store,
    /// real-store-people, generated.
    pub groups: Vec<String>,
    /// Number of generated stores.
    pub generated: usize,
    /// Worker threads (each trial also runs its filter on a thread of its own).
    pub threads: usize,
    /// The catalogue.
    pub catalogue: Option<PathBuf>,
    /// Draw progress.
    pub progress: bool,
    /// The trials' text camera.
    pub perception: crate::search::search_command::Perception,
    /// Record every trial for Foxglove: `DIR/recordings/GROUP-K.mcap` (K its index in the
    /// run).
    pub record: bool,
}

/// The lists of a paper table's trials, in its order (`None` columns are not on the list).
fn paper_lists(table: &[([Option<u8>; 4], f64)], columns: [&str; 4]) -> Vec<Vec<String>> {
    table
        .iter()
        .map(|(row, _)| {
            row.iter()
                .zip(columns)
                .filter(|(a, _)| a.is_some())
                .map(|(_, c)| c.to_owned())
                .collect()
        })
        .collect()
}

/// The trials of the benchmark.
#[must_use]
pub fn trials(options: &BenchSearchOptions) -> Vec<Trial> {
    let want = |g: &str| options.groups.is_empty() || options.groups.iter().any(|x| x == g);
    let mut out = Vec::new();
    // The paper's own lists, trial by trial, so our Tables 1 and 2 sit row by row beside its.
    let store_cols = ["tea", "cereal", "pasta", "household"];
    let real_cols = ["crackers", "cereal", "granola", "honey"];
    for (group, world, people, lists) in [
        (
            "store-like",
            "store-like",
            0,
            paper_lists(&PAPER_TABLE1[0], store_cols),
        ),
        (
            "store-like-people",
            "store-like",
            3,
            paper_lists(&PAPER_TABLE1[1], store_cols),
        ),
        (
            "real-store",
            "real-store",
            0,
            paper_lists(&PAPER_TABLE2[0], real_cols),
        ),
        (
            "real-store-people",
            "real-store",
            2,
            paper_lists(&PAPER_TABLE2[1], real_cols),
        ),
    ] {
        if !want(group) {
            continue;
        }
        for (k, list) in lists.into_iter().enumerate() {
            out.push(Trial {
                group: group.to_owned(),
                world: world.to_owned(),
                products: list,
                people,
                seed: k as u64 + 1,
            });
        }
    }
    if want("generated") {
        for k in 0..options.generated as u64 {
            out.push(Trial {
                group: "generated".to_owned(),
                world: format!("generated:{}", 1000 + k),
                products: Vec::new(),
                people: 2 + (k % 3) as usize,
                seed: 1000 + k,
            });
        }
    }
    out
}

/// A random list of three items for a generated store: categories on its signs or products on
/// its tags, drawn from the trial's seed.
pub fn generated_list(world: &contextslam_sim::world::World, seed: u64) -> Vec<String> {
    let mut rng = contextslam_core::rng::SlamRng::from_seed(seed ^ 0x11_57);
    let mut names: Vec<String> = world.tags.iter().map(|t| t.product.clone()).collect();
    names.sort();
    names.dedup();
    let mut pick = Vec::new();
    // Bounded: at most 3 picks from a finite list.
    while pick.len() < 3 && !names.is_empty() {
        let i = rng.below_u64(names.len() as u64) as usize;
        pick.push(names.swap_remove(i));
    }
    pick
}

/// Runs the benchmark and writes `DIR/search.json` (figures, tables, every trial's report).
///
/// # Errors
/// [`SearchError`] for a bad catalogue or an unwritable output.
pub fn run_bench_search(
    settings: &Settings,
    options: &BenchSearchOptions,
) -> Result<serde_json::Value, SearchError> {
    let catalogue = Catalogue::load(
        options
            .catalogue
            .clone()
            .unwrap_or_else(crate::search::catalogue::default_catalogue_path)
            .as_path(),
    )?;
    let trials = trials(options);
    let recordings = options.out.join("recordings");
    if options.record {
        std::fs::create_dir_all(&recordings).map_err(|source| SearchError::OutDir {
            path: recordings.clone(),
            source,
        })?;
    }
    let indexed: Vec<(usize, Trial)> = trials.iter().cloned().enumerate().collect();
    let bar = progress_bar(
        options.progress,
        trials.len(),
        "{spinner} bench search [{bar:40}] {pos}/{len} trials {elapsed_precise} (eta {eta})",
    );
    let results = run_parallel(&indexed, options.threads, &bar, |(k, trial)| {
        let record = options
            .record
            .then(|| recordings.join(format!("{}-{k:03}.mcap", trial.group)));
        run_trial(settings, trial, catalogue, options.perception, record)
    });
    bar.finish_and_clear();
    let mut groups = Vec::new();
    for g in [
        "store-like",
        "store-like-people",
        "real-store",
        "real-store-people",
        "generated",
    ] {
        let rs: Vec<&TrialResult> = results.iter().filter(|r| r.trial.group == g).collect();
        if !rs.is_empty() {
            groups.push(group_figures(g, &rs));
        }
    }
    let paper = serde_json::json!({
        "store_like_no_people": paper_figures(&PAPER_TABLE1[0]),
        "store_like_people": paper_figures(&PAPER_TABLE1[1]),
        "real_store_no_people": paper_figures(&PAPER_TABLE2[0]),
        "real_store_people": paper_figures(&PAPER_TABLE2[1]),
        "columns": ["mean attempts per product", "mean time per product (s)"],
    });
    let tables = paper_style_tables(&results);
    let value = serde_json::json!({
        "perception": options.perception,
        "time_per_product": "a trial's total time (start to back home) ÷ the products on its list, averaged over trials",
        "groups": groups,
        "paper": paper,
        "tables": tables,
        "trials": results,
    });
    std::fs::create_dir_all(&options.out).map_err(|source| SearchError::OutDir {
        path: options.out.clone(),
        source,
    })?;
    let bytes = serde_json::to_vec_pretty(&value)
        .map_err(|e| SearchError::BadOption(format!("search.json: {e}")))?;
    write_atomic(&options.out.join("search.json"), &bytes)?;
    write_atomic(
        &options.out.join("tables.md"),
        tables_markdown(&results).as_bytes(),
    )?;
    Ok(value)
}

/// A progress bar of `len` steps drawn with `template`, or a hidden one when `show` is false.
#[must_use]
pub fn progress_bar(show: bool, len: usize, template: &str) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template(template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b
}

/// Runs `f` on every item with `threads` workers (each search also runs its filter on a thread
/// of its own), ticking `bar` per item; the results in the items' order.
pub fn run_parallel<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    bar: &indicatif::ProgressBar,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    let next = Mutex::new(0usize);
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| {
                // Bounded: each pass takes one item index, until none is left.
                loop {
                    let i = {
                        let Ok(mut n) = next.lock() else { return };
                        let i = *n;
                        *n += 1;
                        i
                    };
                    let Some(item) = items.get(i) else { return };
                    let result = f(item);
                    if let Ok(mut r) = results.lock()
                        && let Some(slot) = r.get_mut(i)
                    {
                        *slot = Some(result);
                    }
                    bar.inc(1);
                }
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_default()
        .into_iter()
        .flatten()
        .collect()
}

fn run_trial(
    settings: &Settings,
    trial: &Trial,
    catalogue: &'static Catalogue,
    perception: crate::search::search_command::Perception,
    record: Option<PathBuf>,
) -> TrialResult {
    let products = if trial.products.is_empty() {
        match crate::search::search_command::search_world(&trial.world, Some(trial.people)) {
            Ok(w) => generated_list(&w, trial.seed),
            Err(e) => {
                return TrialResult {
                    trial: trial.clone(),
                    report: None,
                    error: Some(e.to_string()),
                };
            }
        }
    } else {
        trial.products.clone()
    };
    let options = SearchOptions {
        world: trial.world.clone(),
        products: products.clone(),
        people: Some(trial.people),
        seed: trial.seed,
        world_seed: trial.seed,
        perception,
        record,
        ..SearchOptions::default()
    };
    let mut trial = trial.clone();
    trial.products = products;
    match run_search_with(settings, &options, catalogue) {
        Ok(run) => TrialResult {
            trial,
            report: Some(run.report),
            error: None,
        },
        Err(e) => TrialResult {
            trial,
            report: None,
            error: Some(e.to_string()),
        },
    }
}

/// Our trials in the layout of the paper's Tables 1 and 2: attempts per product per trial
/// and total time, beside the paper's.
fn paper_style_tables(results: &[TrialResult]) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for (group, columns) in [
        ("store-like", ["tea", "cereal", "pasta", "household"]),
        ("store-like-people", ["tea", "cereal", "pasta", "household"]),
        ("real-store", ["crackers", "cereal", "granola", "honey"]),
        (
            "real-store-people",
            ["crackers", "cereal", "granola", "honey"],
        ),
    ] {
        let rows: Vec<serde_json::Value> = results
            .iter()
            .filter(|r| r.trial.group == group)
            .map(|r| {
                let attempts: Vec<Option<u32>> = columns
                    .iter()
                    .map(|c| {
                        r.report.as_ref().and_then(|rep| {
                            rep.products
                                .iter()
                                .find(|p| p.name == *c)
                                .map(|p| if p.found { p.attempts } else { 0 })
                        })
                    })
                    .collect();
                serde_json::json!({
                    "attempts": attempts,
                    "total_time_s": r.report.as_ref().map(|rep| rep.total_time_s),
                })
            })
            .collect();
        out.insert(group.to_owned(), serde_json::Value::Array(rows));
    }
    serde_json::Value::Object(out)
}

fn tables_markdown(results: &[TrialResult]) -> String {
    let mut s = String::new();
    let paper = [
        ("store-like", &PAPER_TABLE1[0][..]),
        ("store-like-people", &PAPER_TABLE1[1][..]),
        ("real-store", &PAPER_TABLE2[0][..]),
        ("real-store-people", &PAPER_TABLE2[1][..]),
    ];
    for (group, table) in paper {
        let columns: [&str; 4] = if group.starts_with("store") {
            ["tea", "cereal", "pasta", "household"]
        } else {
            ["crackers", "cereal", "granola", "honey"]
        };
        let ours: Vec<&TrialResult> = results.iter().filter(|r| r.trial.group == group).collect();
        if ours.is_empty() {
            continue;
        }
        s.push_str(&format!(
            "\n### {group}: attempts per product and total time (ours | paper)\n\n"
        ));
        s.push_str("| trial |");
        for c in columns {
            s.push_str(&format!(" {c} |"));
        }
        s.push_str(" total time (s) |\n|---|---|---|---|---|---|\n");
        for (k, r) in ours.iter().enumerate() {
            s.push_str(&format!("| {} |", k + 1));
            for (ci, c) in columns.iter().enumerate() {
                let mine = r.report.as_ref().and_then(|rep| {
                    rep.products.iter().find(|p| p.name == *c).map(|p| {
                        if p.found {
                            p.attempts.to_string()
                        } else {
                            "not found".to_owned()
                        }
                    })
                });
                let theirs = table
                    .get(k)
                    .and_then(|(row, _)| row.get(ci).copied().flatten())
                    .map(|a| a.to_string());
                s.push_str(&format!(
                    " {} \\| {} |",
                    mine.unwrap_or_else(|| "N/A".into()),
                    theirs.unwrap_or_else(|| "N/A".into())
                ));
            }
            let mine = r
                .report
                .as_ref()
                .map_or("-".to_owned(), |rep| format!("{:.0}", rep.total_time_s));
            let theirs = table
                .get(k)
                .map_or("-".to_owned(), |(_, t)| format!("{t:.0}"));
            s.push_str(&format!(" {mine} \\| {theirs} |\n"));
        }
    }
    s
}

/// The figures as a printed table.
#[must_use]
pub fn figures_table(value: &serde_json::Value) -> String {
    let mut s = format!(
        "{:<20} {:>6} {:>7} {:>9} {:>10} {:>5} {:>5} {:>9} {:>8} {:>8} {:>7}\n",
        "group",
        "trials",
        "found",
        "attempts",
        "s/product",
        "home",
        "coll",
        "clearance",
        "tick med",
        "tick p95",
        "misses"
    );
    if let Some(groups) = value.get("groups").and_then(|g| g.as_array()) {
        for g in groups {
            let f = |k: &str| {
                g.get(k)
                    .and_then(serde_json::Value::as_f64)
                    .unwrap_or(f64::NAN)
            };
            s.push_str(&format!(
                "{:<20} {:>6} {:>6.1}% {:>9.2} {:>10.1} {:>5} {:>5} {:>9} {:>8.2} {:>8.2} {:>7}\n",
                g.get("group").and_then(|v| v.as_str()).unwrap_or("?"),
                f("trials"),
                100.0 * f("found_fraction"),
                f("mean_attempts"),
                f("time_per_product_s"),
                f("returned_home"),
                f("collisions"),
                g.get("min_person_clearance_m")
                    .and_then(serde_json::Value::as_f64)
                    .map_or("-".to_owned(), |c| format!("{c:.2} m")),
                f("tick_median_ms"),
                f("tick_p95_ms"),
                f("deadline_misses"),
            ));
        }
    }
    s
}

/// Where the benchmark writes by default.
#[must_use]
pub fn default_out() -> PathBuf {
    Path::new("out").join("bench-search")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_figures_recompute_from_its_tables() {
        // §5.2.1: 1.06 and 1.34 searches per product; §5.2.2: 1.06 and 1.44.
        let r = |x: f64| (x * 100.0).round() / 100.0;
        assert_eq!(r(paper_figures(&PAPER_TABLE1[0]).0), 1.06);
        assert_eq!(r(paper_figures(&PAPER_TABLE1[1]).0), 1.34);
        assert_eq!(r(paper_figures(&PAPER_TABLE2[0]).0), 1.06);
        assert_eq!(r(paper_figures(&PAPER_TABLE2[1]).0), 1.44);
        // Time per product by our formula (the paper prints 79.5 s, a sum over 30 products).
        assert!((paper_figures(&PAPER_TABLE1[0]).1 - 75.29).abs() < 0.01);
    }

    #[test]
    fn the_trials_are_the_papers_lists_and_the_generated_stores() {
        let options = BenchSearchOptions {
            out: PathBuf::from("x"),
            groups: Vec::new(),
            generated: 100,
            threads: 1,
            catalogue: None,
            progress: false,
            perception: Default::default(),
            record: false,
        };
        let t = trials(&options);
        assert_eq!(t.len(), 10 + 10 + 5 + 5 + 100);
        assert_eq!(t[0].products, ["tea", "cereal", "pasta"]);
        assert_eq!(t[2].products, ["cereal", "pasta", "household"]);
        assert_eq!(t[8].products.len(), 4);
        let real: Vec<_> = t.iter().filter(|x| x.group == "real-store").collect();
        assert_eq!(real[1].products, ["cereal", "granola", "honey"]);
    }
}
