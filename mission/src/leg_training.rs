//! `contextslam train legs`: labelled scans from the simulator, a random forest trained on them,
//! validated on held-out world seeds and on a held-out people model, and written as the core's
//! model file (`core_nostd/src/leg_model.rs`, generated Rust the core evaluates without alloc).
//!
//! A scan is taken from a random free pose in a world whose people have walked for a random
//! while; every cluster of the core's `cluster_scan` is labelled a leg when at least half of its
//! beams hit a person's leg (the simulator's ground truth), and its features are the sample.

use crate::atomic_file::{OutputError, write_atomic};
use crate::random_forest::{ForestParams, Sample, TrainError, TrainedForest, train};
use contextslam_core::leg_detector::{
    ClusterParams, ClusterSet, FEATURE_NAMES, Forest, LEAF, MAX_CLUSTERS, beam_weights, classify,
    cluster_scan,
};
use contextslam_core::rng::SlamRng;
use contextslam_core::{LaserScan, Pose2, Timestamp};
use contextslam_sim::builtin_worlds;
use contextslam_sim::people::People;
use contextslam_sim::raycast::Scene;
use contextslam_sim::sensors::{BeamTruth, LidarConfig, LidarSensor};
use contextslam_sim::store_generator::FreeSpace;
use contextslam_sim::world::World;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use thiserror::Error;

use crate::log_replay::MAX_BEAMS;

/// The worlds the forest learns from and is validated in: the §5.1 worlds with 45 people and the
/// two stores with shoppers.
pub const WORLDS: [&str; 6] = [
    "mixed",
    "dead-ends",
    "loops",
    "circles",
    "store-like-people",
    "real-store-people",
];

/// Errors of `train legs`.
#[derive(Debug, Error)]
pub enum LegTrainingError {
    /// A world could not be loaded or simulated.
    #[error("world {world}: {message}")]
    World {
        /// The world's name.
        world: String,
        /// What went wrong.
        message: String,
    },
    /// Training failed.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// The trained forest does not pass the core's checks (a bug).
    #[error("the trained forest is not valid for the core: {0}")]
    Forest(String),
    /// Writing an output failed.
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// How people are changed from the worlds' own (the held-out model).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum PeopleModel {
    /// As the world file says.
    AsWorld,
    /// Other leg radii (0.04–0.09 m) and spacings (0.1–0.4 m, legs touching included), and one
    /// person in five in a long skirt (one wide blob of 0.18–0.25 m radius).
    HeldOut,
}

/// Labelled clusters and per-beam truth from a set of scans.
#[derive(Clone, Debug, Default)]
pub struct LabelledData {
    /// One per cluster.
    pub samples: Vec<Sample>,
    /// Per scan: the scan, which beams hit a person, and the true pose it was taken from.
    pub scans: Vec<(LaserScan<MAX_BEAMS>, Vec<bool>, Pose2)>,
}

/// Draws `scans` labelled scans of `world` with world seed `seed`.
///
/// # Errors
/// [`LegTrainingError::World`].
pub fn collect(
    world_name: &str,
    seed: u64,
    scans: usize,
    lidar: LidarConfig,
    model: PeopleModel,
    clusters: &ClusterParams,
) -> Result<LabelledData, LegTrainingError> {
    let err = |m: String| LegTrainingError::World {
        world: world_name.to_string(),
        message: m,
    };
    let mut world: World = builtin_worlds::load(world_name).map_err(|e| err(e.to_string()))?;
    let mut rng = SlamRng::from_seed(seed.wrapping_mul(0x9E37_79B9).wrapping_add(17));
    if model == PeopleModel::HeldOut {
        for p in &mut world.people {
            if rng.uniform() < 0.2 {
                p.leg_radius = 0.18 + 0.07 * rng.uniform();
                p.leg_spacing = 0.0;
            } else {
                p.leg_radius = 0.04 + 0.05 * rng.uniform();
                p.leg_spacing = (0.1 + 0.3 * rng.uniform()).max(2.0 * p.leg_radius);
            }
        }
    }
    let mut scene = Scene::from_world(&world).map_err(|e| err(e.to_string()))?;
    let mut people = People::new(&world.people).map_err(|e| err(e.to_string()))?;
    let free = FreeSpace::new(&world, 0.1, 0.3);
    let mut lidar = LidarSensor::new(lidar, seed).map_err(|e| err(e.to_string()))?;
    let geometry = lidar.config().geometry();
    let [x0, y0, x1, y1] = world.bounds;
    let mut out = LabelledData::default();
    let mut readings = Vec::new();
    let mut truth: Vec<BeamTruth> = Vec::new();
    let mut set = ClusterSet::new();
    for _ in 0..scans {
        // People walk 0.2–2 s between scans, in 0.05 s steps.
        let steps = 4 + (rng.uniform() * 36.0) as usize;
        for _ in 0..steps {
            people.advance(0.05);
        }
        scene.set_people(people.bodies());
        let mut pose = None;
        for _ in 0..1000 {
            let p = [
                x0 + (x1 - x0) * rng.uniform(),
                y0 + (y1 - y0) * rng.uniform(),
            ];
            if free.is_free(p) && !scene.people().iter().any(|b| near_body(b, p)) {
                let theta = (rng.uniform() * 2.0 - 1.0) * std::f32::consts::PI;
                pose = Some(Pose2::new(p[0], p[1], theta));
                break;
            }
        }
        let Some(pose) = pose else {
            return Err(err("no free pose found in 1000 draws".into()));
        };
        lidar.scan(&scene, &pose, &mut readings, &mut truth);
        let scan = LaserScan::<MAX_BEAMS>::new(Timestamp(0), geometry, &readings, None)
            .map_err(|e| err(format!("bad scan: {e:?}")))?;
        let person_hit: Vec<bool> = truth.iter().map(|t| t.person().is_some()).collect();
        cluster_scan(&scan, clusters, &mut set);
        for c in set.as_slice() {
            let n = usize::from(c.len);
            let legs = (0..n)
                .filter(|k| {
                    person_hit
                        .get((usize::from(c.first) + k) % scan.len().max(1))
                        .copied()
                        .unwrap_or(false)
                })
                .count();
            out.samples.push(Sample {
                x: c.features,
                leg: 2 * legs >= n,
            });
        }
        out.scans.push((scan, person_hit, pose));
    }
    Ok(out)
}

fn near_body(b: &contextslam_sim::raycast::PersonBody, p: [f32; 2]) -> bool {
    let (c, r) = b.bounding_circle();
    (c[0] - p[0]).hypot(c[1] - p[1]) < r + 0.3
}

/// Precision and recall, per cluster and per beam.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Scores {
    /// Of the clusters called legs, the fraction that are.
    pub cluster_precision: f64,
    /// Of the leg clusters, the fraction called legs.
    pub cluster_recall: f64,
    /// Of the beams weighted as dynamic (weight < ½), the fraction that hit a person.
    pub beam_precision: f64,
    /// Of the beams that hit a person, the fraction weighted as dynamic.
    pub beam_recall: f64,
    /// Clusters scored.
    pub clusters: usize,
    /// Beams that hit a person.
    pub person_beams: usize,
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 1.0 } else { a as f64 / b as f64 }
}

/// Scores `forest` on `data` with the core's own classify and weighting.
#[must_use]
pub fn score(forest: &Forest<'_>, data: &LabelledData, clusters: &ClusterParams) -> Scores {
    let (mut tp, mut fp, mut fn_) = (0usize, 0usize, 0usize);
    for s in &data.samples {
        let called = forest.leg_probability(&s.x) >= 0.5;
        match (called, s.leg) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fn_ += 1,
            _ => {}
        }
    }
    let (mut btp, mut bfp, mut bfn, mut person_beams) = (0usize, 0usize, 0usize, 0usize);
    let mut set = ClusterSet::new();
    let mut probs = [0.0f32; MAX_CLUSTERS];
    let mut weights = vec![1.0f32; MAX_BEAMS];
    for (scan, hit, _) in &data.scans {
        cluster_scan(scan, clusters, &mut set);
        classify(forest, &set, &mut probs);
        beam_weights(scan, &set, &probs, &mut weights);
        for (i, &h) in hit.iter().enumerate().take(scan.len()) {
            let dynamic = weights.get(i).is_some_and(|&w| w < 0.5);
            person_beams += usize::from(h);
            match (dynamic, h) {
                (true, true) => btp += 1,
                (true, false) => bfp += 1,
                (false, true) => bfn += 1,
                _ => {}
            }
        }
    }
    Scores {
        cluster_precision: ratio(tp, tp + fp),
        cluster_recall: ratio(tp, tp + fn_),
        beam_precision: ratio(btp, btp + bfp),
        beam_recall: ratio(btp, btp + bfn),
        clusters: data.samples.len(),
        person_beams,
    }
}

/// What `train legs` does and reports.
#[derive(Clone, Debug, Serialize)]
pub struct TrainingReport {
    /// World seeds trained on.
    pub train_seeds: Vec<u64>,
    /// World seeds held out.
    pub validation_seeds: Vec<u64>,
    /// Scans per world and seed.
    pub scans_per_world: usize,
    /// Training clusters (legs, others).
    pub train_clusters: (usize, usize),
    /// Trees, nodes.
    pub forest_size: (usize, usize),
    /// On held-out seeds, the worlds' people.
    pub validation: Scores,
    /// On held-out seeds, the held-out people model.
    pub validation_held_out_people: Scores,
    /// Feature names, in order.
    pub features: Vec<&'static str>,
}

/// Options of `train legs`.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// World seeds to train on.
    pub train_seeds: Vec<u64>,
    /// World seeds held out for validation.
    pub validation_seeds: Vec<u64>,
    /// Scans per world and seed.
    pub scans_per_world: usize,
    /// The forest.
    pub forest: ForestParams,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            train_seeds: vec![1, 2, 3, 4],
            validation_seeds: vec![101, 102],
            scans_per_world: 200,
            forest: ForestParams::default(),
        }
    }
}

/// Labelled scans of every world in [`WORLDS`] for every seed in `seeds`.
///
/// # Errors
/// [`LegTrainingError::World`].
pub fn gather(
    seeds: &[u64],
    options: &TrainOptions,
    lidar: LidarConfig,
    model: PeopleModel,
    clusters: &ClusterParams,
) -> Result<LabelledData, LegTrainingError> {
    let mut all = LabelledData::default();
    for &seed in seeds {
        for w in WORLDS {
            let d = collect(w, seed, options.scans_per_world, lidar, model, clusters)?;
            all.samples.extend(d.samples);
            all.scans.extend(d.scans);
        }
    }
    Ok(all)
}

/// Trains, validates, and returns the forest with its report.
///
/// # Errors
/// [`LegTrainingError`].
pub fn train_legs(
    options: &TrainOptions,
    lidar: LidarConfig,
) -> Result<(TrainedForest, TrainingReport), LegTrainingError> {
    let clusters = ClusterParams::default();
    let train_data = gather(
        &options.train_seeds,
        options,
        lidar,
        PeopleModel::AsWorld,
        &clusters,
    )?;
    let trained = train(&train_data.samples, &options.forest)?;
    let forest = Forest::new(&trained.nodes, &trained.roots)
        .map_err(|e| LegTrainingError::Forest(format!("{e:?}")))?;
    let val = gather(
        &options.validation_seeds,
        options,
        lidar,
        PeopleModel::AsWorld,
        &clusters,
    )?;
    let held = gather(
        &options.validation_seeds,
        options,
        lidar,
        PeopleModel::HeldOut,
        &clusters,
    )?;
    let legs = train_data.samples.iter().filter(|s| s.leg).count();
    let report = TrainingReport {
        train_seeds: options.train_seeds.clone(),
        validation_seeds: options.validation_seeds.clone(),
        scans_per_world: options.scans_per_world,
        train_clusters: (legs, train_data.samples.len() - legs),
        forest_size: (trained.roots.len(), trained.nodes.len()),
        validation: score(&forest, &val, &clusters),
        validation_held_out_people: score(&forest, &held, &clusters),
        features: FEATURE_NAMES.to_vec(),
    };
    Ok((trained, report))
}

/// The model as the core's generated source file.
#[must_use]
pub fn model_source(forest: &TrainedForest, report: &TrainingReport, command: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "//! The leg detector's random forest, generated by `{command}` — do not edit.\n\
         //!\n\
         //! {} trees, {} nodes; trained on world seeds {:?} of {:?}, {} scans per world and seed.\n\
         //! Held-out seeds {:?}: cluster precision {:.4}, recall {:.4}; beam precision {:.4},\n\
         //! recall {:.4}. Held-out people model: cluster precision {:.4}, recall {:.4}; beam\n\
         //! precision {:.4}, recall {:.4}.\n",
        report.forest_size.0,
        report.forest_size.1,
        report.train_seeds,
        WORLDS,
        report.scans_per_world,
        report.validation_seeds,
        report.validation.cluster_precision,
        report.validation.cluster_recall,
        report.validation.beam_precision,
        report.validation.beam_recall,
        report.validation_held_out_people.cluster_precision,
        report.validation_held_out_people.cluster_recall,
        report.validation_held_out_people.beam_precision,
        report.validation_held_out_people.beam_recall,
    );
    let _ = writeln!(
        s,
        "use crate::leg_detector::{{Forest, ForestError, ForestNode}};\n\n\
         /// The committed forest, checked by [`Forest::new`].\n\
         ///\n\
         /// # Errors\n\
         /// Only if this file was edited by hand into an invalid forest (a test prevents that).\n\
         pub fn forest() -> Result<Forest<'static>, ForestError> {{\n    Forest::new(&NODES, &ROOTS)\n}}\n\n\
         /// Validation figures the model was saved with: held-out seeds, the worlds' people —\n\
         /// cluster precision, cluster recall (a test checks the model still gives them).\n\
         pub const VALIDATION_CLUSTER_PRECISION_RECALL: [f64; 2] =\n    [{:?}, {:?}];\n",
        report.validation.cluster_precision, report.validation.cluster_recall
    );
    let _ = writeln!(s, "/// The trees' roots.");
    let _ = writeln!(
        s,
        "pub static ROOTS: [u16; {}] = {:?};\n",
        forest.roots.len(),
        forest.roots
    );
    let _ = writeln!(
        s,
        "const fn n(feature: u8, threshold: f32, left: u16, right: u16, value: f32) -> ForestNode {{\n    ForestNode {{ feature, threshold, left, right, value }}\n}}\n"
    );
    let _ = writeln!(s, "/// Every tree's nodes.");
    let _ = writeln!(s, "#[rustfmt::skip]");
    let _ = writeln!(
        s,
        "pub static NODES: [ForestNode; {}] = [",
        forest.nodes.len()
    );
    for node in &forest.nodes {
        if node.feature == LEAF {
            let _ = writeln!(s, "n({LEAF},0.0,0,0,{:?}),", node.value);
        } else {
            let _ = writeln!(
                s,
                "n({},{:?},{},{},{:?}),",
                node.feature, node.threshold, node.left, node.right, node.value
            );
        }
    }
    let _ = writeln!(s, "];");
    s
}

/// Writes the model file and `report.json` beside the run's outputs.
///
/// # Errors
/// [`LegTrainingError::Output`].
pub fn write_outputs(
    model_path: &Path,
    out_dir: &Path,
    forest: &TrainedForest,
    report: &TrainingReport,
    command: &str,
) -> Result<(), LegTrainingError> {
    write_atomic(model_path, model_source(forest, report, command).as_bytes())?;
    let json = serde_json::to_string_pretty(report).unwrap_or_default();
    write_atomic(&out_dir.join("report.json"), json.as_bytes())?;
    Ok(())
}

/// Ghost walls: maps built from the true poses of a world's scans, with and without the leg
/// detector's weights, against the reference map of the same scans with every beam that hit a
/// person left out (so only static structure).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct GhostFigures {
    /// Occupied cells of the weighted map that are not within one cell of an occupied cell
    /// of the reference map.
    pub ghost_cells_weighted: u64,
    /// The same for the map of the raw scans.
    pub ghost_cells_unweighted: u64,
    /// Occupied cells of the reference map.
    pub static_cells: u64,
    /// Of those, the fraction occupied in the weighted map.
    pub static_cells_recall: f64,
    /// Of those, the fraction occupied in the map of the raw scans.
    pub static_cells_recall_unweighted: f64,
}

impl GhostFigures {
    fn add(&mut self, o: &GhostFigures) {
        let kept = self.static_cells_recall * self.static_cells as f64
            + o.static_cells_recall * o.static_cells as f64;
        let kept_u = self.static_cells_recall_unweighted * self.static_cells as f64
            + o.static_cells_recall_unweighted * o.static_cells as f64;
        self.ghost_cells_weighted += o.ghost_cells_weighted;
        self.ghost_cells_unweighted += o.ghost_cells_unweighted;
        self.static_cells += o.static_cells;
        let n = self.static_cells.max(1) as f64;
        self.static_cells_recall = kept / n;
        self.static_cells_recall_unweighted = kept_u / n;
    }
}

/// [`GhostFigures`] for the scans of one world (`world` gives the map's extent).
///
/// # Errors
/// [`LegTrainingError::World`] when the grid cannot be laid out or a scan does not fit.
pub fn ghost_figures(
    world: &World,
    data: &LabelledData,
    forest: &Forest<'_>,
    clusters: &ClusterParams,
    grid: &contextslam_core::occupancy_grid::GridUpdateParams,
    resolution: f32,
) -> Result<GhostFigures, LegTrainingError> {
    use contextslam_core::occupancy_grid::{
        GridLayout, GridReader, ProbabilityLut, integrate_scan,
    };
    use contextslam_core::tile_arena::{TileArena, TileRef, UNKNOWN_TILE};
    let err = |m: String| LegTrainingError::World {
        world: world.name.clone(),
        message: m,
    };
    let [x0, y0, x1, y1] = world.bounds;
    let layout = GridLayout::new(
        resolution,
        [0.5 * (x0 + x1), 0.5 * (y0 + y1)],
        (x1 - x0) + 2.0,
        (y1 - y0) + 2.0,
    )
    .map_err(|e| err(format!("grid: {e:?}")))?;
    let n = layout.tile_count();
    // Three maps: 0 reference (person beams left out), 1 raw, 2 weighted.
    let mut storage: Vec<_> = (0..3)
        .map(|_| (vec![UNKNOWN_TILE; n], vec![0u32; n], vec![0u32; n]))
        .collect();
    let mut tables = vec![vec![TileRef::NONE; n]; 3];
    let mut set = ClusterSet::new();
    let mut probs = [0.0f32; MAX_CLUSTERS];
    let mut weights = vec![1.0f32; MAX_BEAMS];
    {
        let mut arenas = Vec::new();
        for (tiles, refs, free) in &mut storage {
            arenas.push(TileArena::new(tiles, refs, free).map_err(|e| err(format!("{e:?}")))?);
        }
        for (scan, hit, pose) in &data.scans {
            let len = scan.len();
            cluster_scan(scan, clusters, &mut set);
            classify(forest, &set, &mut probs);
            beam_weights(scan, &set, &probs, &mut weights);
            let reference: Vec<f32> = hit
                .iter()
                .take(len)
                .map(|&h| if h { 0.0 } else { 1.0 })
                .collect();
            // `None`: the collected scan as it is (weight 1 on every beam), the raw map.
            let variants: [Option<&[f32]>; 3] = [
                Some(&reference),
                None,
                Some(weights.get(..len).unwrap_or(&[])),
            ];
            for ((arena, table), w) in arenas.iter_mut().zip(tables.iter_mut()).zip(variants) {
                let weighted;
                let input = match w {
                    Some(w) => {
                        let mut s = scan.clone();
                        s.set_weights(w).map_err(|e| err(format!("{e:?}")))?;
                        weighted = s;
                        &weighted
                    }
                    None => scan,
                };
                integrate_scan(&layout, arena, table, pose, input, grid)
                    .map_err(|e| err(format!("integrate: {e:?}")))?;
            }
        }
        let lut = ProbabilityLut::new();
        let readers: Vec<GridReader<'_, '_>> = arenas
            .iter()
            .zip(&tables)
            .map(|(a, t)| GridReader::new(&layout, a, t, &lut))
            .collect();
        let occ = |r: &GridReader<'_, '_>, x: u32, y: u32| r.log_odds(x, y) > 0;
        let mut f = GhostFigures::default();
        let (mut kept, mut kept_u) = (0u64, 0u64);
        for y in 0..layout.cells_y() {
            for x in 0..layout.cells_x() {
                let near_static = (y.saturating_sub(1)..=y.saturating_add(1)).any(|yy| {
                    (x.saturating_sub(1)..=x.saturating_add(1)).any(|xx| occ(&readers[0], xx, yy))
                });
                if occ(&readers[0], x, y) {
                    f.static_cells += 1;
                    kept += u64::from(occ(&readers[2], x, y));
                    kept_u += u64::from(occ(&readers[1], x, y));
                }
                if !near_static {
                    f.ghost_cells_unweighted += u64::from(occ(&readers[1], x, y));
                    f.ghost_cells_weighted += u64::from(occ(&readers[2], x, y));
                }
            }
        }
        let n = f.static_cells.max(1) as f64;
        f.static_cells_recall = kept as f64 / n;
        f.static_cells_recall_unweighted = kept_u as f64 / n;
        Ok(f)
    }
}

/// `bench legs`: the committed model on held-out seeds, worlds' people and the held-out people
/// model: precision, recall and ghost walls.
#[derive(Clone, Debug, Serialize)]
pub struct LegBench {
    /// Per-beam precision (the worlds' people, held-out seeds).
    pub beam_precision: f64,
    /// Per-beam recall.
    pub beam_recall: f64,
    /// Per-cluster precision.
    pub cluster_precision: f64,
    /// Per-cluster recall.
    pub cluster_recall: f64,
    /// Ghost cells of the weighted maps, all worlds.
    pub ghost_cells_weighted: u64,
    /// Ghost cells of the raw maps.
    pub ghost_cells_unweighted: u64,
    /// Static cells kept by the weighted maps.
    pub static_cells_recall: f64,
    /// Static cells kept by the raw maps.
    pub static_cells_recall_unweighted: f64,
    /// Per world: scores and ghost figures.
    pub worlds: Vec<(String, Scores, GhostFigures)>,
    /// The held-out people model: scores and ghost figures, all worlds.
    pub held_out_people: (Scores, GhostFigures),
    /// Seeds and scans per world and seed.
    pub seeds: Vec<u64>,
    /// Scans per world and seed.
    pub scans_per_world: usize,
}

/// Runs `bench legs` with the committed model.
///
/// # Errors
/// [`LegTrainingError`].
pub fn bench_legs(
    forest: &Forest<'_>,
    seeds: &[u64],
    scans: usize,
    lidar: LidarConfig,
    grid: &contextslam_core::occupancy_grid::GridUpdateParams,
    resolution: f32,
) -> Result<LegBench, LegTrainingError> {
    let clusters = ClusterParams::default();
    let mut worlds = Vec::new();
    let mut all = LabelledData::default();
    let mut ghosts = GhostFigures::default();
    let mut held_all = LabelledData::default();
    let mut held_ghosts = GhostFigures::default();
    for w in WORLDS {
        let world = builtin_worlds::load(w).map_err(|e| LegTrainingError::World {
            world: w.to_string(),
            message: e.to_string(),
        })?;
        let mut data = LabelledData::default();
        for &seed in seeds {
            let d = collect(w, seed, scans, lidar, PeopleModel::AsWorld, &clusters)?;
            data.samples.extend(d.samples);
            data.scans.extend(d.scans);
            let h = collect(w, seed, scans, lidar, PeopleModel::HeldOut, &clusters)?;
            held_ghosts.add(&ghost_figures(
                &world, &h, forest, &clusters, grid, resolution,
            )?);
            held_all.samples.extend(h.samples);
            held_all.scans.extend(h.scans);
        }
        let g = ghost_figures(&world, &data, forest, &clusters, grid, resolution)?;
        ghosts.add(&g);
        worlds.push((w.to_string(), score(forest, &data, &clusters), g));
        all.samples.extend(data.samples);
        all.scans.extend(data.scans);
    }
    let s = score(forest, &all, &clusters);
    Ok(LegBench {
        beam_precision: s.beam_precision,
        beam_recall: s.beam_recall,
        cluster_precision: s.cluster_precision,
        cluster_recall: s.cluster_recall,
        ghost_cells_weighted: ghosts.ghost_cells_weighted,
        ghost_cells_unweighted: ghosts.ghost_cells_unweighted,
        static_cells_recall: ghosts.static_cells_recall,
        static_cells_recall_unweighted: ghosts.static_cells_recall_unweighted,
        worlds,
        held_out_people: (score(forest, &held_all, &clusters), held_ghosts),
        seeds: seeds.to_vec(),
        scans_per_world: scans,
    })
}
