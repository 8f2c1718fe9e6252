//! The Kümmerle et al. (2009) metric on the raw odometry of the benchmark logs.
//!
//! The expected values were computed independently (in Python) from the same files.

use std::path::{Path, PathBuf};

use contextslam_mission::carmen::{CarmenReader, Record};
use contextslam_mission::eval::{EvalReport, evaluate};
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::relations::read_relations;
use contextslam_mission::timestamp::Timestamp;
use contextslam_mission::tum::{read_tum, write_tum};

/// A data file of `shared/data/slam`; fails (never skips) when it is missing.
fn data(relative: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/slam")
        .join(relative);
    assert!(
        path.is_file(),
        "test data `{}` is missing: the real logs must be in shared/data/slam beside the workspace",
        path.display()
    );
    path
}

/// `(ipc_timestamp, odometry)` of every laser scan, in file order.
fn laser_odometry(log: &Path) -> Vec<(Timestamp, Pose2d)> {
    CarmenReader::open(log)
        .unwrap()
        .filter_map(|record| match record.unwrap_or_else(|e| panic!("{e}")) {
            Record::Laser(laser) => Some((laser.ipc_timestamp, laser.odometry)),
            _ => None,
        })
        .collect()
}

fn odometry_report(dataset: &str) -> EvalReport {
    let trajectory = laser_odometry(&data(&format!("{dataset}/{dataset}.clf")));
    let relations = read_relations(&data(&format!("{dataset}/{dataset}.relations")))
        .unwrap_or_else(|e| panic!("{e}"));
    evaluate(&trajectory, &relations)
}

#[test]
fn intel_raw_odometry() {
    let report = odometry_report("intel");
    println!("{report}");
    assert_eq!(report.relations, 2984);
    assert_eq!(report.matched, 2984);
    assert_eq!(report.unmatched, 0);
    assert_eq!(report.trajectory_poses, 13631);
    assert_eq!(report.duplicate_timestamps, 0);
    let t = report.translational.unwrap();
    assert!((t.mean - 7.370).abs() < 0.005, "{t:?}");
    assert!((t.median - 0.0500).abs() < 0.00005, "{t:?}");
    // Independently computed: population std 14.3491, max 70.0215, mean squared 260.218 m²,
    // rotational mean 39.1663° and max 179.750°.
    assert!((t.std - 14.3491).abs() < 1e-3, "{t:?}");
    assert!((t.max - 70.0215).abs() < 1e-3, "{t:?}");
    assert!((t.mean_squared - 260.218).abs() < 1e-2, "{t:?}");
    let r = report.rotational.unwrap();
    assert!((r.mean - 39.1663).abs() < 1e-3, "{r:?}");
    assert!((r.max - 179.750).abs() < 1e-3, "{r:?}");
}

#[test]
fn aces_raw_odometry() {
    let report = odometry_report("aces");
    println!("{report}");
    assert_eq!(report.relations, 1279);
    assert_eq!(report.matched, 1279);
    assert_eq!(report.unmatched, 0);
    let t = report.translational.unwrap();
    assert!((t.mean - 0.5493).abs() < 5e-4, "{t:?}");
    assert!((t.max - 18.8991).abs() < 1e-3, "{t:?}");
    let r = report.rotational.unwrap();
    assert!((r.mean - 2.32754).abs() < 1e-3, "{r:?}");
}

#[test]
fn a_trajectory_survives_a_tum_round_trip_without_changing_the_metric() {
    let trajectory = laser_odometry(&data("aces/aces.clf"));
    let relations = read_relations(&data("aces/aces.relations")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("aces_odometry.tum");
    write_tum(&path, &trajectory).unwrap();
    let back = read_tum(&path).unwrap();
    assert_eq!(back.len(), trajectory.len());
    let before = evaluate(&trajectory, &relations);
    let after = evaluate(&back, &relations);
    assert_eq!(after.matched, 1279);
    let (b, a) = (before.translational.unwrap(), after.translational.unwrap());
    assert!((b.mean - a.mean).abs() < 1e-5, "{b:?} {a:?}");
}
