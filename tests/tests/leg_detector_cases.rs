//! The leg detector with the committed model on hand-made scenes: one person, and the case the
//! paper reports failing (§5.2.1, trials 3–4: two people standing close, legs merged).

use contextslam_core::laser_scan::ScanGeometry;
use contextslam_core::leg_detector::{
    ClusterParams, ClusterSet, MAX_CLUSTERS, beam_weights, classify, cluster_scan,
};
use contextslam_core::leg_model;
use contextslam_core::{BeamReading, LaserScan, Pose2, Timestamp};
use std::f32::consts::PI;

const BEAMS: usize = 360;

/// A 360-beam, 1° scan from the origin of a scene of leg circles in front of a wall 6 m ahead.
fn scan(legs: &[([f32; 2], f32)]) -> LaserScan<BEAMS> {
    let g = ScanGeometry {
        angle_min: -PI,
        angle_increment: 2.0 * PI / BEAMS as f32,
        min_range: 0.05,
        max_range: 20.0,
        sensor_pose: Pose2::IDENTITY,
    };
    let readings: Vec<BeamReading> = (0..BEAMS)
        .map(|i| {
            let a = g.angle_min + i as f32 * g.angle_increment;
            let d = [a.cos(), a.sin()];
            let mut best = if d[0] > 0.2 {
                6.0 / d[0]
            } else {
                f32::INFINITY
            };
            for &(c, r) in legs {
                let b = d[0] * c[0] + d[1] * c[1];
                let q = c[0] * c[0] + c[1] * c[1] - r * r;
                let disc = b * b - q;
                if disc >= 0.0 && b - disc.sqrt() > 0.0 {
                    best = best.min(b - disc.sqrt());
                }
            }
            if best.is_finite() && best <= 20.0 {
                BeamReading::Range(best)
            } else {
                BeamReading::NoReturn
            }
        })
        .collect();
    LaserScan::new(Timestamp(0), g, &readings, None).unwrap()
}

/// (leg clusters, leg-cluster probabilities, weights of the beams that hit a leg circle).
fn detect(legs: &[([f32; 2], f32)]) -> (usize, Vec<f32>, Vec<f32>) {
    let s = scan(legs);
    let forest = leg_model::forest().unwrap();
    let mut set = ClusterSet::new();
    cluster_scan(&s, &ClusterParams::default(), &mut set);
    let mut p = [0.0f32; MAX_CLUSTERS];
    classify(&forest, &set, &mut p);
    let mut w = [1.0f32; BEAMS];
    beam_weights(&s, &set, &p, &mut w);
    let probs: Vec<f32> = p[..set.len()].to_vec();
    let leg_beams: Vec<f32> = (0..BEAMS)
        .filter(|&i| {
            let Some(q) = s.hit_point(i) else {
                return false;
            };
            legs.iter()
                .any(|&(c, r)| ((q[0] - c[0]).hypot(q[1] - c[1]) - r).abs() < 0.03)
        })
        .map(|i| w[i])
        .collect();
    (
        probs.iter().filter(|&&x| x >= 0.5).count(),
        probs,
        leg_beams,
    )
}

#[test]
fn one_person_gives_two_legs_and_keeps_them_out_of_the_map() {
    let (legs, probs, w) = detect(&[([1.5, -0.125], 0.06), ([1.5, 0.125], 0.06)]);
    println!("one person: {probs:?}, leg-beam weights {w:?}");
    assert_eq!(legs, 2, "{probs:?}");
    assert!(w.iter().all(|&x| x < 0.5), "{w:?}");
}

/// Two people side by side whose inner legs touch (centres 0.12 m apart): seen from 1.5 m,
/// those two legs make one cluster, the merged case of §5.2.1. What the committed model makes of
/// it is printed and bounded here, not hidden: the test asserts what holds today.
#[test]
fn two_people_standing_close() {
    let scene = |x: f32| {
        [
            ([x, -0.31], 0.06),
            ([x, -0.06], 0.06),
            ([x, 0.06], 0.06),
            ([x, 0.31], 0.06),
        ]
    };
    // How far it holds: printed for 1–4 m (1° beams: beyond ≈ 2.3 m a single leg spans fewer
    // than the three beams a cluster needs).
    for x in [1.0f32, 1.5, 2.0, 2.5, 3.0, 4.0] {
        let (legs, probs, w) = detect(&scene(x));
        let caught = w.iter().filter(|&&v| v < 0.5).count();
        println!(
            "two people close at {x} m: {legs} leg clusters of {}, {caught} of {} leg beams weighted < 0.5",
            probs.len(),
            w.len()
        );
    }
    // At 1.5 m: both outer legs and the merged pair are legs, and every leg beam is kept out.
    let (legs, probs, w) = detect(&scene(1.5));
    assert_eq!(legs, 3, "{probs:?}");
    assert!(w.iter().all(|&v| v < 0.5), "{w:?}");
}
