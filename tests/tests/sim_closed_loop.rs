//! Closed loop on the simulator (issue 3): the robot drives a scripted path through a
//! corner-poor world — `tests/worlds/long-corridor.toml`, a 60 m corridor three times the
//! lidar's reach, bare walls, a poster every 3 m — with the filter running live on the
//! simulated lidar, odometry and text camera, the committed configuration for both, and
//! contextSLAM must beat the same filter without text.
//!
//! One departure from the committed configuration, stated: grazing hits are left out of matching
//! (`matcher.max_incidence_rad` = 75°). The committed file keeps every hit, because that rule
//! costs accuracy on ACES and at GMapping's gates (README, "Corner-poor corridors"); without it
//! both filters diverge in this corridor (23 m RMSE), text or not, and there is nothing to
//! compare.
//!
//! Along most of that corridor no beam reaches an end wall, so the laser knows the heading and
//! the distance to the side walls but not how far along the robot is; odometry and the posters
//! are all that is left. The filter without text then lags behind the robot (scan matching in a
//! featureless corridor shortens it, the failure GMapping and Hector are known for); the text
//! landmarks hold it.

use contextslam_mission::sim_run::{SimOptions, run_sim};
use contextslam_tests::committed_settings;
use std::path::PathBuf;

/// Measured with seeds 1/1 when the test was written: contextSLAM 1.07 m, laser-only 1.71 m,
/// odometry 6.35 m (`contextslam sim --world tests/worlds/long-corridor.toml --config FILE --out
/// DIR [--no-text]`, FILE the committed configuration with `max_incidence_rad = 1.309`). The bound leaves room for sample-path changes, not for losing the text.
const CONTEXTSLAM_BOUND_M: f64 = 1.5;

fn options(text: bool) -> SimOptions {
    let world = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("worlds/long-corridor.toml");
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
    }
}

#[test]
fn text_landmarks_beat_laser_only_in_a_long_corridor() {
    let mut settings = committed_settings();
    settings.slam.matcher.max_incidence_rad = 75f32.to_radians();
    // Both runs at once: the same world seed, so the same sensor data.
    let (with_text, laser_only) = std::thread::scope(|s| {
        let a = s.spawn(|| run_sim(&settings, &options(true)));
        let b = s.spawn(|| run_sim(&settings, &options(false)));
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
        with_text.text_sightings > 100 && with_text.landmarks >= 15,
        "the posters were seen and mapped"
    );
    assert!(
        with_text.rmse_m < laser_only.rmse_m,
        "contextSLAM {:.3} m is not below laser-only {:.3} m",
        with_text.rmse_m,
        laser_only.rmse_m
    );
    assert!(
        with_text.rmse_m < CONTEXTSLAM_BOUND_M,
        "contextSLAM {:.3} m > {CONTEXTSLAM_BOUND_M} m",
        with_text.rmse_m
    );
}
