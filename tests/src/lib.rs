//! Workspace integration tests (in `tests/tests/`) and the helpers they share.

use std::path::PathBuf;

/// The bodies of the fuzz targets in `fuzz/`, shared with the corpus replay test.
pub mod codec_fuzz;
pub mod fuzz_bodies;
/// In-memory writers of ROS 2 MCAP files and ROS 1 bags (tests, fuzz bodies, seeds).
pub mod recordings;
pub mod replay_fuzz;

/// A file of the shared real data, `../shared/data/slam/<rel>` from the workspace root. Panics
/// with a clear message when it is missing: these tests must not silently skip.
#[must_use]
pub fn shared_data(rel: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/slam")
        .join(rel);
    assert!(
        p.exists(),
        "missing real data file {} (see ../shared/data/slam/README.md)",
        p.display()
    );
    p
}

/// The committed configuration.
#[must_use]
pub fn committed_settings() -> contextslam_mission::settings::Settings {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/contextslam.toml");
    contextslam_mission::settings::Settings::load(&path).expect("committed configuration loads")
}

/// Every counter of the filter's [`FilterStats`](contextslam_core::context_slam::FilterStats), in one list, for the checks that none goes
/// backwards (the property tests and the `filter_update` fuzz target).
#[must_use]
pub fn filter_counters(s: &contextslam_core::context_slam::FilterStats) -> [f64; 30] {
    [
        s.readings as f64,
        f64::from(s.updates),
        s.skipped as f64,
        f64::from(s.odometry_jumps),
        f64::from(s.invalid_odometry),
        s.matcher_evaluations as f64,
        s.sample_evaluations as f64,
        s.proposal_sigma_x_sum,
        s.proposal_sigma_theta_sum,
        s.match_failures as f64,
        s.match_failures_overlap as f64,
        s.match_failures_too_far as f64,
        s.proposal_failures as f64,
        s.non_finite_weights as f64,
        f64::from(s.weight_resets),
        f64::from(s.resamples),
        s.beams_hit as f64,
        s.beams_no_return as f64,
        s.beams_invalid as f64,
        s.beam_weights_clamped as f64,
        s.beams_over_capacity as f64,
        s.text_observations as f64,
        s.text_invalid as f64,
        s.text_too_long as f64,
        s.text_interner_full as f64,
        s.text_over_capacity as f64,
        s.landmarks_updated as f64,
        s.landmarks_created as f64,
        s.landmarks_full as f64,
        s.landmark_updates_rejected as f64,
    ]
}

/// A synthetic world for the filter tests: wall segments and an exact ray caster.
pub mod synthetic {
    /// A wall segment.
    pub type Segment = ([f32; 2], [f32; 2]);

    /// The rectangle's four walls.
    pub fn rectangle(x0: f32, y0: f32, x1: f32, y1: f32) -> Vec<Segment> {
        vec![
            ([x0, y0], [x1, y0]),
            ([x1, y0], [x1, y1]),
            ([x1, y1], [x0, y1]),
            ([x0, y1], [x0, y0]),
        ]
    }

    /// Distance from `origin` along `angle` to the nearest segment (∞ if none).
    pub fn ray_cast(origin: [f32; 2], angle: f32, segments: &[Segment]) -> f32 {
        let (dy, dx) = angle.sin_cos();
        let mut best = f32::INFINITY;
        for (p, q) in segments {
            let (ex, ey) = (q[0] - p[0], q[1] - p[1]);
            let den = dx * ey - dy * ex;
            if den.abs() < 1e-9 {
                continue;
            }
            let (wx, wy) = (p[0] - origin[0], p[1] - origin[1]);
            let t = (wx * ey - wy * ex) / den;
            let u = (wx * dy - wy * dx) / den;
            if t > 0.0 && (0.0..=1.0).contains(&u) {
                best = best.min(t);
            }
        }
        best
    }
}

/// Asserts that `other`, the replay of a recording converted from a CARMEN log, went as
/// `carmen`, the replay of the log itself: the same readings at the same stamps in the same
/// order, the same odometry interpolations and filter updates, no warnings, the same headings
/// within 1e-6 rad and positions within 1e-6 m. The quaternion's yaw is the CARMEN heading to
/// within rounding (about 1e-16 rad), so the f64 poses may differ in their last bits; the
/// filter sees them as f32, where they agree. Returns how many poses are bit-identical and the
/// largest position difference (m).
pub fn assert_replays_alike(
    carmen: &contextslam_mission::log_replay::ReplayOutput,
    other: &contextslam_mission::log_replay::ReplayOutput,
) -> (usize, f64) {
    assert_eq!(other.trajectory.len(), carmen.trajectory.len());
    assert_eq!(other.odometry_sync, carmen.odometry_sync);
    assert!(other.warnings.is_empty(), "{:?}", other.warnings);
    assert_eq!(
        other.filter_stats.updates, carmen.filter_stats.updates,
        "the filter updated at the same readings"
    );
    let mut worst = 0.0f64;
    let mut identical = 0usize;
    for (a, b) in carmen.trajectory.iter().zip(&other.trajectory) {
        assert_eq!(a.0, b.0, "same reading stamps in the same order");
        worst = worst.max((a.1.x - b.1.x).hypot(a.1.y - b.1.y));
        identical += usize::from(a.1 == b.1);
        assert!(
            (a.1.theta - b.1.theta).abs() < 1e-6,
            "{}: heading {} vs {}",
            a.0,
            a.1.theta,
            b.1.theta
        );
    }
    assert!(worst <= 1e-6, "trajectories differ by {worst} m");
    (identical, worst)
}
