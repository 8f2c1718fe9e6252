//! The leg detector's committed model (`core_nostd/src/leg_model.rs`): it loads, it is exactly
//! what `contextslam train legs` makes from the committed simulator configuration, and it still
//! gives the validation figures it was saved with.

use contextslam_core::leg_detector::ClusterParams;
use contextslam_core::leg_model;
use contextslam_mission::leg_training::{
    PeopleModel, TrainOptions, gather, model_source, score, train_legs,
};
use contextslam_mission::settings::default_sim_config_path;
use contextslam_sim::sim::SimConfig;

const COMMITTED: &str = include_str!("../../core_nostd/src/leg_model.rs");

#[test]
fn the_committed_model_loads() {
    let f = leg_model::forest().unwrap();
    assert!(f.is_valid());
    assert!(f.tree_count() >= 10 && f.node_count() > f.tree_count());
}

#[test]
fn the_committed_model_is_what_training_makes_and_keeps_its_validation_figures() {
    let lidar = SimConfig::load(default_sim_config_path()).unwrap().lidar;
    let options = TrainOptions::default();
    let (forest, report) = train_legs(&options, lidar).unwrap();
    let source = model_source(
        &forest,
        &report,
        &format!(
            "contextslam train legs --out DIR --scans {}",
            options.scans_per_world
        ),
    );
    assert!(
        source == COMMITTED,
        "core_nostd/src/leg_model.rs is stale: run `contextslam train legs --out DIR`"
    );
    // The committed forest, on freshly drawn held-out data, gives the saved figures.
    let committed = leg_model::forest().unwrap();
    let clusters = ClusterParams::default();
    let data = gather(
        &options.validation_seeds,
        &options,
        lidar,
        PeopleModel::AsWorld,
        &clusters,
    )
    .unwrap();
    let s = score(&committed, &data, &clusters);
    let [p, r] = leg_model::VALIDATION_CLUSTER_PRECISION_RECALL;
    assert_eq!((s.cluster_precision, s.cluster_recall), (p, r));
    // The goal for clusters holds on the worlds' people.
    assert!(p >= 0.95 && r >= 0.90, "cluster precision {p}, recall {r}");
}
