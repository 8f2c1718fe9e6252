//! Closed loop on the simulator (issue 3): the robot drives a scripted path through a
//! corner-poor world — `tests/worlds/corridor-30m.toml`, a 30 m corridor with bare walls and a
//! poster every 2.5 m — with the filter running live on the simulated lidar, odometry and text
//! camera, and contextSLAM must beat the same filter without text.
//!
//! The filter runs the committed configuration. The simulator runs the committed one with one
//! change, stated: an 8 m lidar (small robots' lidars reach 6–12 m) instead of 20 m, so that
//! along most of the corridor no beam reaches an end wall. The laser then knows the heading and
//! the distance to the side walls but not how far along the robot is; the filter without text
//! stops while the robot drives on (README, "A known failure"), and the posters are what holds
//! contextSLAM.

use contextslam_mission::settings::default_sim_config_path;
use contextslam_mission::sim_run::{SimOptions, run_sim_with};
use contextslam_sim::sim::SimConfig;
use contextslam_tests::committed_settings;
use std::path::PathBuf;

/// Lidar reach for this test (m).
const LIDAR_RANGE_M: f32 = 8.0;

/// Measured when the test was written (seeds 1/1): contextSLAM 2.27 m, laser-only 10.62 m,
/// odometry 0.73 m; seeds 2/2 and 3/3 gave 2.02 / 10.68 m and 1.59 / 10.68 m (`contextslam sim
/// --world tests/worlds/corridor-30m.toml --sim-config FILE --seed S --world-seed S --out DIR
/// [--no-text]`, FILE the committed `config/sim.toml` with `[lidar] max_range = 8.0`).
/// contextSLAM is not better than raw odometry here; what the test holds is that text keeps the
/// filter from failing where the laser alone does.
const CONTEXTSLAM_BOUND_M: f64 = 3.0;
/// contextSLAM must be below this fraction of laser-only.
const RATIO_BOUND: f64 = 0.5;

fn options(text: bool) -> SimOptions {
    let world = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("worlds/corridor-30m.toml");
    SimOptions {
        world: world.to_string_lossy().into_owned(),
        path: 0,
        seed: 1,
        world_seed: 1,
        text,
        sigma_r2: 0.005,
        sigma_theta2: 0.005,
        max_seconds: 1800.0,
        particles: None,
        progress: false,
        legs: true,
    }
}

#[test]
fn text_landmarks_beat_laser_only_in_a_long_corridor() {
    let settings = committed_settings();
    let mut sim_config = SimConfig::load(default_sim_config_path()).unwrap();
    sim_config.lidar.max_range = LIDAR_RANGE_M;
    // Both runs at once: the same world seed, so the same sensor data.
    let (with_text, laser_only) = std::thread::scope(|s| {
        let a = s.spawn(|| run_sim_with(&settings, &sim_config, &options(true)));
        let b = s.spawn(|| run_sim_with(&settings, &sim_config, &options(false)));
        (a.join().unwrap(), b.join().unwrap())
    });
    let with_text = with_text.unwrap().summary;
    let laser_only = laser_only.unwrap().summary;
    println!(
        "contextSLAM {:.3} m, laser-only {:.3} m, odometry {:.3} m; {} text sightings, {} landmarks",
        with_text.rmse_m,
        laser_only.rmse_m,
        with_text.odometry_rmse_m,
        with_text.text_sightings,
        with_text.landmarks
    );
    assert!(
        with_text.finished && laser_only.finished,
        "the path was driven to its end"
    );
    assert_eq!(
        with_text.odometry_rmse_m, laser_only.odometry_rmse_m,
        "both methods saw the same odometry"
    );
    assert!(
        with_text.text_sightings > 100 && with_text.landmarks >= 10,
        "the posters were seen and mapped"
    );
    assert!(
        with_text.rmse_m < RATIO_BOUND * laser_only.rmse_m,
        "contextSLAM {:.3} m is not below {RATIO_BOUND} × laser-only {:.3} m",
        with_text.rmse_m,
        laser_only.rmse_m
    );
    assert!(
        with_text.rmse_m < CONTEXTSLAM_BOUND_M,
        "contextSLAM {:.3} m > {CONTEXTSLAM_BOUND_M} m",
        with_text.rmse_m
    );
}
