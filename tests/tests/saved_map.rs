//! The filter started from a saved map (issue 8, the second visit): `ContextSlam::start_from_map`
//! takes any tiles and landmarks without panicking and keeps its invariant; the map it starts
//! from is the map it was given; a robot started in a saved map of a room localizes in it
//! where odometry alone drifts; `revise_landmarks` weakens and removes in every particle.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::panic
)]

use contextslam_core::context_ekf::{ContextEkf, RangeBearing};
use contextslam_core::context_map::TextObservation;
use contextslam_core::context_slam::{LandmarkFate, PriorLandmark};
use contextslam_core::rng::SlamRng;
use contextslam_core::tile_arena::{TILE_CELLS, Tile};
use contextslam_core::{
    BeamReading, ContextSlam, LaserScan, Pose2, ScanGeometry, SlamConfig, SlamError, Timestamp,
};
use contextslam_mission::filter_memory::FilterMemory;
use contextslam_tests::committed_settings;
use contextslam_tests::synthetic::{Segment, ray_cast, rectangle};
use proptest::prelude::*;
use std::f32::consts::PI;

const BEAMS: usize = 360;

fn config() -> SlamConfig {
    let mut c = committed_settings().slam;
    c.particles = 8;
    // Centred on the start pose, which is 3.2 m off the room's centre: 24 m hold the room.
    c.grid.width_m = 24.0;
    c.grid.height_m = 24.0;
    c.capacity.trajectory_nodes = 4096;
    c.capacity.landmarks_per_particle = 16;
    c.capacity.texts = 16;
    c.capacity.beams = BEAMS as u16;
    let tiles_per_map = c.buffer_sizes().unwrap().tiles_per_map;
    c.capacity.map_tiles = u32::try_from(usize::from(c.particles) * tiles_per_map + 1).unwrap();
    c.validate().unwrap();
    c
}

fn geometry() -> ScanGeometry {
    ScanGeometry {
        angle_min: -PI,
        angle_increment: 2.0 * PI / BEAMS as f32,
        min_range: 0.05,
        max_range: 12.0,
        sensor_pose: Pose2::IDENTITY,
    }
}

/// A 10 × 8 m room with two boxes: corners enough to localize.
fn room() -> Vec<Segment> {
    let mut w = rectangle(-5.0, -4.0, 5.0, 4.0);
    w.extend(rectangle(-2.5, 1.5, -1.5, 2.3));
    w.extend(rectangle(2.0, -2.6, 2.8, -1.6));
    w
}

fn scan_at(pose: &Pose2, walls: &[Segment], rng: &mut SlamRng, stamp: i64) -> LaserScan<BEAMS> {
    let g = geometry();
    let readings: Vec<BeamReading> = (0..BEAMS)
        .map(|i| {
            let a = pose.theta + g.angle_min + g.angle_increment * i as f32;
            let r = ray_cast([pose.x, pose.y], a, walls);
            if r < g.max_range {
                BeamReading::Range((r + rng.normal(0.0, 0.01)).max(g.min_range))
            } else {
                BeamReading::NoReturn
            }
        })
        .collect();
    LaserScan::new(Timestamp(stamp), g, &readings, None).unwrap()
}

/// The true path: an ellipse round the room's centre, `steps` poses.
fn path(steps: usize, phase: f32) -> Vec<Pose2> {
    (0..steps)
        .map(|k| {
            let t = phase + 2.0 * PI * k as f32 / steps as f32;
            Pose2::new(3.2 * t.cos(), 2.6 * t.sin(), t + PI / 2.0)
        })
        .collect()
}

/// Odometry of a path with a heading bias per step (a slipping wheel): it drifts.
fn odometry_of(truth: &[Pose2], bias_rad: f32) -> Vec<Pose2> {
    let mut odo = vec![truth[0]];
    for w in truth.windows(2) {
        let step = w[0].between(&w[1]);
        let biased = Pose2::new(step.x, step.y, step.theta + bias_rad);
        let last = *odo.last().unwrap();
        odo.push(last.compose(&biased));
    }
    odo
}

/// A poster on the room's wall, read whenever in front.
const POSTER: ([f32; 2], &str) = ([0.0, 3.9], "tea");

fn poster_seen(pose: &Pose2) -> Option<RangeBearing> {
    let (dx, dy) = (POSTER.0[0] - pose.x, POSTER.0[1] - pose.y);
    let range = dx.hypot(dy);
    let bearing = contextslam_core::geometry::wrap_angle(dy.atan2(dx) - pose.theta);
    (range < 6.0 && bearing.abs() < 1.0).then_some(RangeBearing {
        range,
        bearing,
        sigma_range: 0.05,
        sigma_bearing: 0.02,
    })
}

/// Drives `truth` with `odometry` through `filter`; returns the filter's final pose.
fn drive(filter: &mut ContextSlam<'_>, truth: &[Pose2], odometry: &[Pose2], seed: u64) -> Pose2 {
    let walls = room();
    let mut rng = SlamRng::from_seed(seed);
    for (k, (t, o)) in truth.iter().zip(odometry).enumerate() {
        let stamp = k as i64 * 100_000;
        let scan = scan_at(t, &walls, &mut rng, stamp);
        let texts: Vec<TextObservation<'_>> = poster_seen(t)
            .map(|z| TextObservation {
                text: POSTER.1,
                measurement: z,
                stamp: Timestamp(stamp),
                odometry: *o,
            })
            .into_iter()
            .collect();
        filter.process(&scan, *o, &texts).unwrap();
    }
    let best = filter.best_particle();
    filter.particle(best).unwrap().pose
}

type SavedTiles = Vec<(usize, Box<Tile>)>;

fn saved(filter: &ContextSlam<'_>) -> (SavedTiles, Vec<(String, ContextEkf, u32)>) {
    let best = filter.best_particle();
    let tiles = filter
        .map_tiles(best)
        .map(|(i, t)| (i, Box::new(*t)))
        .collect();
    let landmarks = filter
        .landmarks(best)
        .iter()
        .map(|l| {
            (
                filter.text(l.text).unwrap().to_owned(),
                l.ekf,
                l.observations,
            )
        })
        .collect();
    (tiles, landmarks)
}

fn prior<'s>(
    landmarks: &'s [(String, ContextEkf, u32)],
) -> impl Iterator<Item = PriorLandmark<'s>> {
    landmarks.iter().map(|(t, e, n)| PriorLandmark {
        text: t,
        ekf: *e,
        observations: *n,
    })
}

fn error(a: &Pose2, b: &Pose2) -> f32 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// First visit maps the room; the second starts in that map, on another part of the loop,
/// from a start pose 18 cm and 2.3° off the truth, with odometry that drifts (a heading bias of
/// 0.4° per step): the saved map pulls it onto the truth. The same drive without the saved map
/// (a map of its first scan) keeps the start's error, as SLAM must: its frame is its start.
#[test]
fn a_robot_started_in_a_saved_map_localizes_in_it() {
    let c = config();
    let truth1 = path(160, 0.0);
    let mut m1 = FilterMemory::for_config(&c).unwrap();
    let mut first = ContextSlam::new(c, m1.buffers(), truth1[0], 1).unwrap();
    let end1 = drive(&mut first, &truth1, &truth1, 11);
    assert!(error(&end1, truth1.last().unwrap()) < 0.1);
    let (tiles, landmarks) = saved(&first);
    assert!(!tiles.is_empty());
    assert_eq!(landmarks.len(), 1, "the poster is one landmark");
    let center = first.map_center();
    drop(first);

    let truth2 = path(120, 1.3);
    let odometry2 = odometry_of(&truth2, 0.4f32.to_radians());
    let drift = error(odometry2.last().unwrap(), truth2.last().unwrap());
    let start2 = truth2[0].compose(&Pose2::new(0.15, -0.1, 0.04));
    let mut m2 = FilterMemory::for_config(&c).unwrap();
    let mut second = ContextSlam::new(c, m2.buffers(), start2, 2).unwrap();
    let dropped = second
        .start_from_map(
            center,
            tiles.iter().map(|(i, t)| (*i, &**t)),
            prior(&landmarks),
        )
        .unwrap();
    assert_eq!(dropped, 0);
    assert!(second.is_valid());
    // The map it starts from is the map it was given, tile for tile.
    let again: Vec<(usize, Tile)> = second.map_tiles(0).map(|(i, t)| (i, *t)).collect();
    assert_eq!(again.len(), tiles.len());
    for ((i, t), (j, u)) in again.iter().zip(&tiles) {
        assert_eq!((i, &t[..]), (j, &u[..]));
    }
    assert_eq!(second.landmarks(3).len(), 1);
    let end2 = drive(&mut second, &truth2, &odometry2, 12);
    assert!(second.is_valid());
    let e = error(&end2, truth2.last().unwrap());
    let mut m3 = FilterMemory::for_config(&c).unwrap();
    let mut blind = ContextSlam::new(c, m3.buffers(), start2, 2).unwrap();
    let end3 = drive(&mut blind, &truth2, &odometry2, 12);
    let e_blind = error(&end3, truth2.last().unwrap());
    assert!(drift > 0.5, "the odometry drifts {drift:.2} m");
    assert!(
        e < 0.06,
        "started in the saved map: {e:.3} m off (odometry {drift:.2} m)"
    );
    assert!(
        e_blind > 0.1,
        "without the map the start's error stays: {e_blind:.3} m"
    );
}

#[test]
fn a_saved_map_is_refused_once_the_filter_has_started_and_bad_tiles_leave_no_map() {
    let c = config();
    let mut m = FilterMemory::for_config(&c).unwrap();
    let mut f = ContextSlam::new(c, m.buffers(), Pose2::IDENTITY, 1).unwrap();
    let tile: Tile = [40; TILE_CELLS];
    let tiles_per_map = c.buffer_sizes().unwrap().tiles_per_map;
    // A tile beyond the table, a tile given twice: refused, nothing kept.
    for bad in [vec![(tiles_per_map, &tile)], vec![(3, &tile), (3, &tile)]] {
        let e = f
            .start_from_map([0.0, 0.0], bad, std::iter::empty())
            .unwrap_err();
        assert!(matches!(e, SlamError::PriorMap(_)), "{e:?}");
        assert_eq!(f.map_tiles(0).count(), 0);
        assert_eq!(f.tiles_in_use().0, 0, "every tile released");
    }
    // The filter still starts from its first scan.
    let mut rng = SlamRng::from_seed(1);
    let scan = scan_at(&Pose2::IDENTITY, &room(), &mut rng, 0);
    f.process(&scan, Pose2::IDENTITY, &[]).unwrap();
    assert!(f.map_tiles(0).count() > 0);
    assert!(matches!(
        f.start_from_map([0.0, 0.0], [(0, &tile)], std::iter::empty()),
        Err(SlamError::PriorMap(_))
    ));
}

#[test]
fn revisions_weaken_and_remove_in_every_particle() {
    let c = config();
    let ekf = |x: f32| ContextEkf::new([x, 1.0], [0.01, 0.0, 0.01]).unwrap();
    let landmarks = vec![
        ("tea".to_owned(), ekf(1.0), 3),
        ("rice".to_owned(), ekf(2.0), 3),
        ("tea".to_owned(), ekf(6.0), 3),
    ];
    let mut m = FilterMemory::for_config(&c).unwrap();
    let mut f = ContextSlam::new(c, m.buffers(), Pose2::IDENTITY, 1).unwrap();
    f.start_from_map([0.0, 0.0], std::iter::empty(), prior(&landmarks))
        .unwrap();
    let n = f.particle_count();
    let removed = f.revise_landmarks(|text, l| match (text, l.ekf.mean()[0] < 3.0) {
        ("tea", true) => LandmarkFate::Remove,
        ("rice", _) => LandmarkFate::Inflate(4.0),
        ("tea", false) => LandmarkFate::Inflate(f32::NAN),
        _ => LandmarkFate::Keep,
    });
    assert_eq!(removed, n);
    for k in 0..n {
        let ls = f.landmarks(k);
        assert_eq!(ls.len(), 2);
        assert_eq!(f.text(ls[0].text), Some("rice"));
        assert!((ls[0].ekf.covariance()[(0, 0)] - 0.04).abs() < 1e-6);
        // A NaN factor keeps the landmark unchanged.
        assert_eq!(ls[1].ekf, ekf(6.0));
        assert!(ls.iter().all(|l| l.is_valid()));
    }
    assert!(f.is_valid());
}

#[derive(Clone, Debug)]
struct PriorInput {
    tiles: Vec<(usize, i8, i8)>,
    landmarks: Vec<(u8, [f32; 2], [f32; 3], u32)>,
    center: [f32; 2],
}

fn prior_input() -> impl Strategy<Value = PriorInput> {
    let value = prop_oneof![Just(0i8), any::<i8>(), Just(i8::MIN), Just(i8::MAX)];
    let coord = prop_oneof![
        -20.0f32..20.0,
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(1e30f32)
    ];
    (
        prop::collection::vec((0usize..330, value.clone(), value), 0..12),
        prop::collection::vec(
            (
                0u8..24,
                [coord.clone(), coord.clone()],
                [0.0f32..1.0, -1.0f32..1.0, 0.0f32..1.0],
                0u32..3,
            ),
            0..40,
        ),
        [coord.clone(), coord],
    )
        .prop_map(|(tiles, landmarks, center)| PriorInput {
            tiles,
            landmarks,
            center,
        })
}

proptest! {
    /// Any tiles and landmarks: no panic; on success the invariant holds, every particle has
    /// the same landmarks (each valid), and the map holds exactly the given non-empty tiles,
    /// saturated into the grid's limits; on failure no tile stays in use.
    #[test]
    fn any_saved_map_is_taken_or_refused_cleanly(input in prior_input()) {
        let c = config();
        let params = c.grid_update_params();
        let mut m = FilterMemory::for_config(&c).unwrap();
        let mut f = ContextSlam::new(c, m.buffers(), Pose2::IDENTITY, 5).unwrap();
        let tiles: Vec<(usize, Tile)> = input
            .tiles
            .iter()
            .map(|&(i, a, b)| {
                let mut t = [0i8; TILE_CELLS];
                for (k, v) in t.iter_mut().enumerate() {
                    *v = if k % 3 == 0 { a } else { b };
                }
                (i, t)
            })
            .collect();
        let texts: Vec<String> = (0..24).map(|k| if k == 0 { String::new() } else { format!("s{k}") }).collect();
        let lms: Vec<PriorLandmark<'_>> = input
            .landmarks
            .iter()
            .filter_map(|(t, mean, cov, n)| {
                Some(PriorLandmark {
                    text: &texts[usize::from(*t)],
                    ekf: ContextEkf::new(*mean, *cov)?,
                    observations: *n,
                })
            })
            .collect();
        match f.start_from_map(input.center, tiles.iter().map(|(i, t)| (*i, t)), lms.iter().copied()) {
            Ok(dropped) => {
                prop_assert!(f.is_valid());
                let n = f.landmarks(0).len();
                prop_assert_eq!(n + dropped, lms.len());
                for k in 0..f.particle_count() {
                    prop_assert_eq!(f.landmarks(k), f.landmarks(0));
                    prop_assert!(f.landmarks(k).iter().all(|l| l.is_valid()));
                }
                let mut expected: Vec<(usize, Tile)> = tiles
                    .iter()
                    .filter(|(_, t)| t.iter().any(|&v| v != 0))
                    .map(|(i, t)| (*i, t.map(|v| v.max(params.min).min(params.max))))
                    .collect();
                expected.sort_by_key(|(i, _)| *i);
                let got: Vec<(usize, Tile)> = f.map_tiles(0).map(|(i, t)| (i, *t)).collect();
                prop_assert_eq!(got, expected);
            }
            Err(e) => {
                prop_assert!(matches!(e, SlamError::PriorMap(_) | SlamError::Map(_)), "{:?}", e);
                prop_assert_eq!(f.map_tiles(0).count(), 0);
                prop_assert_eq!(f.tiles_in_use().0, 0);
            }
        }
    }
}
