//! `contextslam bench revisit`: the second visit measured (issue 8). For each generated store
//! (seeds `first_seed …`, 2–4 shoppers, a random list of three products as in
//! `bench search`) four searches run, each judged by the simulator's referee:
//!
//! 1. **first**: blind, in the store as generated; its updated map is saved;
//! 2. **unchanged**: the same list, the same store, from the saved map (other sensor noise and
//!    shoppers' walks: world seed + 1);
//! 3. **changed, blind**: the store re-arranged by `--change SEED` (signs swapped with their
//!    products, a product moved, a sign repainted with a new category, a shelf moved), searched
//!    blind;
//! 4. **changed, from the map**: the re-arranged store searched from the first visit's map.
//!
//! Figures (`revisit.json` → `figures`):
//! - time per product = a search's total time (start to back home) ÷ its list's length; each
//!   ratio is the mean over stores of the second visit's time per product ÷ the mean of the
//!   reference's (a ratio of means, so one quick store does not dominate), with the median of
//!   the per-store ratios beside it;
//! - found = products the referee judged found ÷ products listed, over all stores;
//! - stale landmarks = landmarks of the changed visit's updated map whose string is on no text
//!   of the changed store within [`STALE_TOLERANCE_M`]; counted in all, and among those whose
//!   place the visit looked at (the visit that should remove them; goal 0);
//! - valid landmarks lost = landmarks of the first visit's map that a text of the store
//!   explains (same string within [`STALE_TOLERANCE_M`]) and that the unchanged visit's
//!   updated map no longer holds (no landmark of that string within the tolerance): what the
//!   change test removes wrongly, the price of the stale figure (no goal; 0 is right);
//! - global relocalization: in `sim_min/worlds/identical-aisles.toml` (four identical aisles,
//!   symmetric under a half-turn; signs of different categories), mapped by a blind search of
//!   every category on its signs, then seeded random starts where the robot turns in place and
//!   [`crate::search::relocalization::relocalize`] declares its pose: success = accepted and
//!   within 0.3 m and 0.1 rad; time = simulated time to the declaration (the same trials
//!   without the text, beside it, show the ambiguity the text resolves).

use crate::atomic_file::write_atomic;
use crate::context_map_file::SavedMap;
use crate::search::bench_search::{generated_list, progress_bar, run_parallel};
use crate::search::catalogue::Catalogue;
use crate::search::search_command::{
    SearchError, SearchOptions, SearchReport, SearchRun, changed_world, run_search_with,
    search_world, write_search_outputs,
};
use crate::settings::Settings;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A landmark farther than this from every text of its string in the store is stale (m): the
/// filter's landmarks sit within a few centimetres of their text when localized; 1 m is above
/// any localization error of a search that finds its products and below the 2 m between two
/// signs.
pub const STALE_TOLERANCE_M: f32 = 1.0;

/// Options of the benchmark.
#[derive(Clone, Debug)]
pub struct BenchRevisitOptions {
    /// Output directory.
    pub out: PathBuf,
    /// Generated stores.
    pub stores: usize,
    /// The first store's seed; store `k` is `generated:first_seed + k`, changed by seed
    /// `first_seed + k`.
    pub first_seed: u64,
    /// Stores run at once.
    pub threads: usize,
    /// The catalogue.
    pub catalogue: Option<PathBuf>,
    /// Draw progress.
    pub progress: bool,
    /// Relocalization trials in the store of identical aisles (0: none).
    pub relocalization_trials: usize,
    /// Record every search for Foxglove, as `VISIT/recording.mcap` beside its outputs.
    pub record: bool,
}

/// The path of the store of identical aisles, from the current directory or where this crate
/// was built.
#[must_use]
pub fn identical_aisles_path() -> PathBuf {
    let rel = Path::new("sim_min")
        .join("worlds")
        .join("identical-aisles.toml");
    if rel.exists() {
        return rel;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// The relocalization figures.
#[derive(Clone, Debug, Serialize)]
pub struct RelocalizationFigures {
    /// Trials.
    pub trials: usize,
    /// Accepted and within tolerance, with the text.
    pub success_rate: f64,
    /// Mean time to the declaration (s).
    pub mean_time_s: f64,
    /// Largest.
    pub max_time_s: f64,
    /// Accepted but wrong.
    pub false_accepts: usize,
    /// Mean compute of one relocalization (ms, wall).
    pub mean_compute_ms: f64,
    /// The same trials without the text: success rate.
    pub without_text_success_rate: f64,
    /// … within tolerance, accepted or not.
    pub without_text_correct_rate: f64,
}

/// Maps the store of identical aisles blind, then runs the trials with and without text.
///
/// # Errors
/// [`SearchError`] when the store or its search fails; a trial error as
/// [`SearchError::BadOption`].
pub fn relocalization_figures(
    settings: &Settings,
    trials: usize,
    catalogue: &'static Catalogue,
) -> Result<RelocalizationFigures, SearchError> {
    use crate::search::relocalization::TurnOptions;
    use crate::search::relocalization_trials::{
        TrialOptions, TrialSummary, run_relocalization_trials_with,
    };
    let path = identical_aisles_path();
    let world = search_world(&path.to_string_lossy(), None)?;
    let mut categories: Vec<String> = world
        .signs
        .iter()
        .flat_map(|s| s.front.iter().chain(&s.back).cloned())
        .collect();
    categories.sort();
    categories.dedup();
    let options = SearchOptions {
        world: path.to_string_lossy().into_owned(),
        products: categories,
        ..SearchOptions::default()
    };
    let map = run_search_with(settings, &options, catalogue)?.updated_map;
    let sim_config = crate::sim_run::load_sim_config(None)?;
    let run = |use_text: bool| {
        run_relocalization_trials_with(
            settings,
            &sim_config,
            &world,
            &map,
            trials,
            RELOCALIZATION_SEED,
            &TrialOptions {
                turn: TurnOptions {
                    use_text,
                    ..TurnOptions::default()
                },
                ..TrialOptions::default()
            },
        )
        .map(|t| TrialSummary::of(&t))
        .map_err(|e| SearchError::BadOption(format!("relocalization trials: {e}")))
    };
    let with = run(true)?;
    let without = run(false)?;
    Ok(RelocalizationFigures {
        trials: with.trials,
        success_rate: with.success_rate,
        mean_time_s: with.mean_time_s,
        max_time_s: with.max_time_s,
        false_accepts: with.false_accepts,
        mean_compute_ms: with.mean_compute_ms,
        without_text_success_rate: without.success_rate,
        without_text_correct_rate: without.correct_rate,
    })
}

/// The relocalization trials' seed.
pub const RELOCALIZATION_SEED: u64 = 8;

/// One search's summary.
#[derive(Clone, Debug, Serialize)]
pub struct VisitSummary {
    /// Products found (referee).
    pub found: usize,
    /// Products listed.
    pub listed: usize,
    /// Start to back home (s).
    pub total_time_s: f64,
    /// Total time ÷ listed (s).
    pub time_per_product_s: f64,
    /// Back home (referee).
    pub returned_home: bool,
    /// Collisions (referee).
    pub collisions: u64,
    /// The final deliberation state.
    pub terminal_state: String,
}

impl VisitSummary {
    fn of(r: &SearchReport) -> VisitSummary {
        let listed = r.products.len();
        VisitSummary {
            found: r.products.iter().filter(|p| p.found).count(),
            listed,
            total_time_s: r.total_time_s,
            time_per_product_s: r.total_time_s / listed.max(1) as f64,
            returned_home: r.returned_home,
            collisions: r.collisions,
            terminal_state: r.terminal_state.clone(),
        }
    }
}

/// One store's four searches.
#[derive(Clone, Debug, Serialize)]
pub struct StoreResult {
    /// `generated:SEED`.
    pub world: String,
    /// The list.
    pub products: Vec<String>,
    /// Shoppers.
    pub people: usize,
    /// The changes of the re-arranged store (kinds).
    pub changes: Vec<String>,
    /// First visit, blind.
    pub first: Option<VisitSummary>,
    /// Second visit of the unchanged store, from the map.
    pub unchanged: Option<VisitSummary>,
    /// The changed store, blind.
    pub changed_blind: Option<VisitSummary>,
    /// The changed store, from the map.
    pub changed_map: Option<VisitSummary>,
    /// What the changed visit made of the map.
    pub changed_revisit: Option<crate::search::search_command::RevisitReport>,
    /// Stale landmarks left in the changed visit's updated map.
    pub stale_left: usize,
    /// … of which the visit looked at the place.
    pub stale_left_looked_at: usize,
    /// Landmarks in that map.
    pub landmarks: usize,
    /// Landmarks of the first visit's map that a text of the store explains.
    pub first_valid: usize,
    /// The stale ones: (string, position).
    pub stale: Vec<(String, [f32; 2])>,
    /// Valid landmarks of the first visit's map that the unchanged visit's map lost.
    pub unchanged_lost: Vec<(String, [f32; 2])>,
    /// Why a search could not run.
    pub error: Option<String>,
}

/// The headline figures.
#[derive(Clone, Debug, Serialize)]
pub struct RevisitFigures {
    /// Stores with all four searches run.
    pub stores: usize,
    /// Unchanged store: mean time per product from the map ÷ the first visit's.
    pub unchanged_time_ratio: f64,
    /// … median of the per-store ratios.
    pub unchanged_time_ratio_median: f64,
    /// Unchanged store from the map: found ÷ listed.
    pub unchanged_found: f64,
    /// Changed store from the map: found ÷ listed.
    pub changed_found: f64,
    /// Changed store: mean time per product from the map ÷ blind.
    pub changed_time_ratio: f64,
    /// … median of the per-store ratios.
    pub changed_time_ratio_median: f64,
    /// Changed store, blind: found ÷ listed.
    pub changed_blind_found: f64,
    /// Stale landmarks left, all stores.
    pub stale_left: usize,
    /// … at places the visit looked at.
    pub stale_left_looked_at: usize,
    /// Valid landmarks lost by the unchanged visits, all stores.
    pub unchanged_lost: usize,
    /// … of the valid landmarks in the first visits' maps.
    pub unchanged_valid: usize,
    /// Collisions over every search.
    pub collisions: u64,
    /// Searches that did not end back home.
    pub not_home: usize,
    /// Global relocalization in the store of identical aisles.
    pub relocalization: Option<RelocalizationFigures>,
}

fn ratio_of_means(pairs: &[(f64, f64)]) -> f64 {
    let (a, b) = pairs
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    if b > 0.0 { a / b } else { f64::NAN }
}

fn median_ratio(pairs: &[(f64, f64)]) -> f64 {
    let mut v: Vec<f64> = pairs
        .iter()
        .filter(|(_, b)| *b > 0.0)
        .map(|(a, b)| a / b)
        .collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn found_fraction<'a>(visits: impl Iterator<Item = &'a VisitSummary>) -> f64 {
    let (f, l) = visits.fold((0, 0), |(f, l), v| (f + v.found, l + v.listed));
    if l == 0 {
        f64::NAN
    } else {
        f as f64 / l as f64
    }
}

/// The figures of the stores that ran all four searches.
#[must_use]
pub fn figures(results: &[StoreResult]) -> RevisitFigures {
    let full: Vec<&StoreResult> = results
        .iter()
        .filter(|r| {
            r.first.is_some()
                && r.unchanged.is_some()
                && r.changed_blind.is_some()
                && r.changed_map.is_some()
        })
        .collect();
    let pair = |a: &Option<VisitSummary>, b: &Option<VisitSummary>| match (a, b) {
        (Some(a), Some(b)) => Some((a.time_per_product_s, b.time_per_product_s)),
        _ => None,
    };
    let unchanged: Vec<(f64, f64)> = full
        .iter()
        .filter_map(|r| pair(&r.unchanged, &r.first))
        .collect();
    let changed: Vec<(f64, f64)> = full
        .iter()
        .filter_map(|r| pair(&r.changed_map, &r.changed_blind))
        .collect();
    let all = |r: &&StoreResult| {
        [&r.first, &r.unchanged, &r.changed_blind, &r.changed_map]
            .into_iter()
            .flatten()
            .cloned()
            .collect::<Vec<_>>()
    };
    let every: Vec<VisitSummary> = full.iter().flat_map(all).collect();
    RevisitFigures {
        stores: full.len(),
        unchanged_time_ratio: ratio_of_means(&unchanged),
        unchanged_time_ratio_median: median_ratio(&unchanged),
        unchanged_found: found_fraction(full.iter().filter_map(|r| r.unchanged.as_ref())),
        changed_found: found_fraction(full.iter().filter_map(|r| r.changed_map.as_ref())),
        changed_time_ratio: ratio_of_means(&changed),
        changed_time_ratio_median: median_ratio(&changed),
        changed_blind_found: found_fraction(full.iter().filter_map(|r| r.changed_blind.as_ref())),
        stale_left: full.iter().map(|r| r.stale_left).sum(),
        stale_left_looked_at: full.iter().map(|r| r.stale_left_looked_at).sum(),
        unchanged_lost: full.iter().map(|r| r.unchanged_lost.len()).sum(),
        unchanged_valid: full.iter().map(|r| r.first_valid).sum(),
        collisions: every.iter().map(|v| v.collisions).sum(),
        not_home: every.iter().filter(|v| !v.returned_home).count(),
        relocalization: None,
    }
}

/// True when a text of `world` explains a landmark of `text` at `at`.
fn explained(targets: &[contextslam_sim::sensors::TextTarget], text: &str, at: [f32; 2]) -> bool {
    targets.iter().any(|t| {
        t.text == text && (t.position[0] - at[0]).hypot(t.position[1] - at[1]) <= STALE_TOLERANCE_M
    })
}

/// The landmarks of `before` that a text of `world` explains, and of those the ones `after`
/// no longer holds (no landmark of the string within [`STALE_TOLERANCE_M`]).
#[must_use]
pub fn lost_landmarks(
    before: &SavedMap,
    after: &SavedMap,
    world: &contextslam_sim::world::World,
) -> (usize, Vec<(String, [f32; 2])>) {
    let targets = contextslam_sim::sensors::text_targets(world).unwrap_or_default();
    let valid: Vec<_> = before
        .landmarks
        .iter()
        .filter(|l| explained(&targets, &l.text, l.mean))
        .collect();
    let lost = valid
        .iter()
        .filter(|l| {
            !after.landmarks.iter().any(|m| {
                m.text == l.text
                    && (m.mean[0] - l.mean[0]).hypot(m.mean[1] - l.mean[1]) <= STALE_TOLERANCE_M
            })
        })
        .map(|l| (l.text.clone(), l.mean))
        .collect();
    (valid.len(), lost)
}

/// The landmarks of `map` that no text of `world` explains: (string, position), each with
/// whether `run`'s visit looked at its place.
#[must_use]
pub fn stale_landmarks(
    map: &SavedMap,
    world: &contextslam_sim::world::World,
    run: &SearchRun,
) -> Vec<(String, [f32; 2], bool)> {
    let targets = contextslam_sim::sensors::text_targets(world).unwrap_or_default();
    map.landmarks
        .iter()
        .filter(|l| !explained(&targets, &l.text, l.mean))
        .map(|l| (l.text.clone(), l.mean, run.visit.looked_at(&l.text, l.mean)))
        .collect()
}

fn run_store(
    settings: &Settings,
    options: &BenchRevisitOptions,
    k: u64,
    catalogue: &'static Catalogue,
) -> StoreResult {
    let seed = options.first_seed + k;
    let world = format!("generated:{seed}");
    let people = 2 + (k % 3) as usize;
    let mut result = StoreResult {
        world: world.clone(),
        products: Vec::new(),
        people,
        changes: Vec::new(),
        first: None,
        unchanged: None,
        changed_blind: None,
        changed_map: None,
        changed_revisit: None,
        stale_left: 0,
        stale_left_looked_at: 0,
        landmarks: 0,
        stale: Vec::new(),
        unchanged_lost: Vec::new(),
        first_valid: 0,
        error: None,
    };
    if let Err(e) = run_store_searches(settings, options, seed, catalogue, &mut result) {
        result.error = Some(e.to_string());
    }
    result
}

fn run_store_searches(
    settings: &Settings,
    options: &BenchRevisitOptions,
    seed: u64,
    catalogue: &'static Catalogue,
    result: &mut StoreResult,
) -> Result<(), SearchError> {
    let store = search_world(&result.world, Some(result.people))?;
    result.products = generated_list(&store, seed);
    let dir = options.out.join("stores").join(seed.to_string());
    let base = SearchOptions {
        world: result.world.clone(),
        products: result.products.clone(),
        people: Some(result.people),
        seed,
        world_seed: seed,
        ..SearchOptions::default()
    };
    // With `record`, each visit's recording beside its outputs (the directory made first:
    // the recording's temporary file is created there before the search).
    let recording = |visit: &str| -> Result<Option<PathBuf>, SearchError> {
        if !options.record {
            return Ok(None);
        }
        let d = dir.join(visit);
        std::fs::create_dir_all(&d).map_err(|source| SearchError::OutDir {
            path: d.clone(),
            source,
        })?;
        Ok(Some(d.join("recording.mcap")))
    };
    let base = SearchOptions {
        record: recording("first")?,
        ..base
    };
    let first = run_search_with(settings, &base, catalogue)?;
    write_search_outputs(&first, &dir.join("first"))?;
    result.first = Some(VisitSummary::of(&first.report));
    let map = dir.join("first").join("context_map.cslam");
    let second = SearchOptions {
        map: Some(map.clone()),
        world_seed: seed + 1,
        record: recording("unchanged")?,
        ..base.clone()
    };
    let unchanged = run_search_with(settings, &second, catalogue)?;
    write_search_outputs(&unchanged, &dir.join("unchanged"))?;
    result.unchanged = Some(VisitSummary::of(&unchanged.report));
    let (valid, lost) = lost_landmarks(&first.updated_map, &unchanged.updated_map, &store);
    result.first_valid = valid;
    result.unchanged_lost = lost;
    let changed = SearchOptions {
        change: Some(seed),
        record: recording("changed-blind")?,
        ..base.clone()
    };
    let changed_store = changed_world(store.clone(), &changed)?;
    result.changes = contextslam_sim::random_changes(&store, seed)
        .map(|cs| cs.iter().map(|c| c.kind().to_owned()).collect())
        .unwrap_or_default();
    let blind = run_search_with(settings, &changed, catalogue)?;
    write_search_outputs(&blind, &dir.join("changed-blind"))?;
    result.changed_blind = Some(VisitSummary::of(&blind.report));
    let from_map = SearchOptions {
        map: Some(map),
        world_seed: seed + 1,
        record: recording("changed-map")?,
        ..changed
    };
    let revisit = run_search_with(settings, &from_map, catalogue)?;
    write_search_outputs(&revisit, &dir.join("changed-map"))?;
    result.changed_map = Some(VisitSummary::of(&revisit.report));
    result.changed_revisit = revisit.report.revisit.clone();
    let stale = stale_landmarks(&revisit.updated_map, &changed_store, &revisit);
    result.landmarks = revisit.updated_map.landmarks.len();
    result.stale_left = stale.len();
    result.stale_left_looked_at = stale.iter().filter(|s| s.2).count();
    result.stale = stale.into_iter().map(|(t, p, _)| (t, p)).collect();
    Ok(())
}

/// Runs the benchmark and writes `DIR/revisit.json` (figures and every store's searches) and
/// each search's outputs under `DIR/stores/SEED/`.
///
/// Returns the figures.
///
/// # Errors
/// [`SearchError`] for a bad catalogue or an unwritable output.
pub fn run_bench_revisit(
    settings: &Settings,
    options: &BenchRevisitOptions,
) -> Result<RevisitFigures, SearchError> {
    let catalogue = Catalogue::load(
        options
            .catalogue
            .clone()
            .unwrap_or_else(crate::search::catalogue::default_catalogue_path)
            .as_path(),
    )?;
    let stores: Vec<u64> = (0..options.stores as u64).collect();
    let bar = progress_bar(
        options.progress,
        stores.len(),
        "{spinner} bench revisit [{bar:40}] {pos}/{len} stores (4 searches each) {elapsed_precise} (eta {eta})",
    );
    let results = run_parallel(&stores, options.threads, &bar, |k| {
        run_store(settings, options, *k, catalogue)
    });
    bar.finish_and_clear();
    let mut figures = figures(&results);
    if options.relocalization_trials > 0 {
        figures.relocalization = Some(relocalization_figures(
            settings,
            options.relocalization_trials,
            catalogue,
        )?);
    }
    let value = serde_json::json!({
        "time_per_product": "a search's total time (start to back home) ÷ its list's length; ratios are of the means over stores",
        "stale_tolerance_m": STALE_TOLERANCE_M,
        "figures": &figures,
        "stores": results,
    });
    std::fs::create_dir_all(&options.out).map_err(|source| SearchError::OutDir {
        path: options.out.clone(),
        source,
    })?;
    let bytes = serde_json::to_vec_pretty(&value)
        .map_err(|e| SearchError::BadOption(format!("revisit.json: {e}")))?;
    write_atomic(&options.out.join("revisit.json"), &bytes)?;
    Ok(figures)
}

/// The figures as a table against the goals.
#[must_use]
pub fn figures_table(f: &RevisitFigures) -> String {
    let pct = |v: f64| format!("{:.1} %", v * 100.0);
    let mut s = format!("{} stores, 4 searches each\n", f.stores);
    s.push_str("| | measured | goal |\n| --- | --- | --- |\n");
    s.push_str(&format!(
        "| second visit, unchanged store: time per product ÷ first visit | {:.2} (median {:.2}) | ≤ 0.5 |\n",
        f.unchanged_time_ratio, f.unchanged_time_ratio_median
    ));
    s.push_str(&format!(
        "| second visit, unchanged store: found | {} | |\n",
        pct(f.unchanged_found)
    ));
    s.push_str(&format!(
        "| second visit after a change: found | {} (blind: {}) | 100 % |\n",
        pct(f.changed_found),
        pct(f.changed_blind_found)
    ));
    s.push_str(&format!(
        "| second visit after a change: time per product ÷ blind search | {:.2} (median {:.2}) | ≤ 0.8 |\n",
        f.changed_time_ratio, f.changed_time_ratio_median
    ));
    s.push_str(&format!(
        "| stale landmarks left where the visit looked | {} (anywhere: {}) | 0 |\n",
        f.stale_left_looked_at, f.stale_left
    ));
    s.push_str(&format!(
        "| valid landmarks lost by the unchanged visit | {} of {} | (0) |\n",
        f.unchanged_lost, f.unchanged_valid
    ));
    if let Some(r) = &f.relocalization {
        s.push_str(&format!(
            "| global relocalization, identical aisles: success / time | {} / mean {:.1} s, max {:.1} s ({} trials; {} wrong poses accepted; without text {}) | ≥ 95 % / ≤ 30 s |\n",
            pct(r.success_rate),
            r.mean_time_s,
            r.max_time_s,
            r.trials,
            r.false_accepts,
            pct(r.without_text_success_rate)
        ));
    }
    s.push_str(&format!(
        "| collisions / searches not ending home | {} / {} | |\n",
        f.collisions, f.not_home
    ));
    s
}
