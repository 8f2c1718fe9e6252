//! Criterion benchmarks of the core's hot paths on a synthetic 20 × 12 m room with pillars (so
//! the numbers need no data file): one pass of the scan likelihood over a 360-beam scan, the
//! mode search of Eq. (8), `integrateScan` on a three-level pyramid, and the leg detector
//! (clustering, features, the committed forest, beam weights) with eight people in the room. The
//! whole filter update on real data is benchmarked in `mission/benches/filter_update.rs`.

// A benchmark is not the core: it may stop on a setup error, index and do arithmetic freely.
#![allow(
    clippy::expect_used,
    clippy::unwrap_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects
)]

use contextslam_core::geometry::Pose2;
use contextslam_core::laser_scan::{BeamReading, LaserScan, ScanGeometry};
use contextslam_core::leg_detector::{
    ClusterParams, ClusterSet, MAX_CLUSTERS, beam_weights, classify, cluster_scan,
};
use contextslam_core::leg_model;
use contextslam_core::occupancy_grid::{
    GridUpdateParams, ProbabilityLut, PyramidLayout, integrate_scan_pyramid, pyramid_readers,
};
use contextslam_core::scan_matcher::{MatchPoint, MatcherParams, MotionPrior, Objective};
use contextslam_core::tile_arena::{TILE_CELLS, TileArena, TileRef};
use contextslam_core::time::Timestamp;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3, Vector3};
use std::hint::black_box;

const BEAMS: usize = 360;

fn world() -> Vec<([f32; 2], [f32; 2])> {
    let mut segs = vec![
        ([-10.0, -6.0], [10.0, -6.0]),
        ([10.0, -6.0], [10.0, 6.0]),
        ([10.0, 6.0], [-10.0, 6.0]),
        ([-10.0, 6.0], [-10.0, -6.0]),
    ];
    for k in 0..6 {
        let x = -7.5 + 3.0 * k as f32;
        let y = if k % 2 == 0 { 2.0 } else { -2.5 };
        segs.extend([
            ([x, y], [x + 0.6, y]),
            ([x + 0.6, y], [x + 0.6, y + 0.6]),
            ([x + 0.6, y + 0.6], [x, y + 0.6]),
            ([x, y + 0.6], [x, y]),
        ]);
    }
    let rot = Pose2::new(0.0, 0.0, 0.2);
    segs.into_iter()
        .map(|(p, q)| (rot.transform_point(p), rot.transform_point(q)))
        .collect()
}

fn scan_at(pose: &Pose2, segs: &[([f32; 2], [f32; 2])]) -> LaserScan<BEAMS> {
    let readings: Vec<BeamReading> = (0..BEAMS)
        .map(|i| {
            let a = pose.theta - core::f32::consts::PI
                + i as f32 * 2.0 * core::f32::consts::PI / BEAMS as f32;
            let (dx, dy) = (a.cos(), a.sin());
            let mut best = f32::INFINITY;
            for (p, q) in segs {
                let (ex, ey) = (q[0] - p[0], q[1] - p[1]);
                let den = dx * ey - dy * ex;
                if den.abs() < 1e-9 {
                    continue;
                }
                let (wx, wy) = (p[0] - pose.x, p[1] - pose.y);
                let t = (wx * ey - wy * ex) / den;
                let u = (wx * dy - wy * dx) / den;
                if t > 0.0 && (0.0..=1.0).contains(&u) {
                    best = best.min(t);
                }
            }
            BeamReading::Range(best)
        })
        .collect();
    let g = ScanGeometry {
        angle_min: -core::f32::consts::PI,
        angle_increment: 2.0 * core::f32::consts::PI / BEAMS as f32,
        min_range: 0.05,
        max_range: 30.0,
        sensor_pose: Pose2::IDENTITY,
    };
    LaserScan::new(Timestamp(0), g, &readings, None).expect("scan")
}

fn grid_params() -> GridUpdateParams {
    GridUpdateParams {
        hit: 18,
        miss: -8,
        min: -100,
        max: 100,
        max_usable_range: 30.0,
        no_return_free_range: 0.0,
    }
}

fn bench_matcher(c: &mut Criterion) {
    let segs = world();
    let pyramid = PyramidLayout::new(0.05, [0.0, 0.0], 26.0, 26.0, 3).expect("layout");
    let n = 4096;
    let mut tiles = vec![[0i8; TILE_CELLS]; n];
    let mut refs = vec![0u32; n];
    let mut free = vec![0u32; n];
    let mut arena = TileArena::new(&mut tiles, &mut refs, &mut free).expect("arena");
    let mut table = vec![TileRef::NONE; pyramid.tile_count()];
    for k in 0..20 {
        let pose = Pose2::new(
            -6.0 + 0.6 * k as f32,
            0.3 * (k % 3) as f32 - 0.3,
            0.05 * k as f32,
        );
        integrate_scan_pyramid(
            &pyramid,
            &mut arena,
            &mut table,
            &pose,
            &scan_at(&pose, &segs),
            &grid_params(),
        )
        .expect("fits");
    }
    let truth = Pose2::new(0.3, -0.4, 0.3);
    let scan = scan_at(&truth, &segs);
    let points: Vec<MatchPoint> = scan
        .beams()
        .map(|b| MatchPoint {
            p: [b.range * b.dir[0], b.range * b.dir[1]],
            w: 1.0,
        })
        .collect();
    let lut = ProbabilityLut::new();
    let params = MatcherParams {
        max_iterations: 12,
        scan_weight: 30.0,
        text_weight: 1.0,
        min_known_fraction: 0.2,
        min_known_points: 20,
        max_correction_xy: 0.5,
        max_correction_theta: 0.4,
        search_sigmas: 3.0,
        search_min_xy_m: 0.0,
        search_min_theta_rad: 0.0,
        max_incidence_rad: core::f32::consts::FRAC_PI_2,
        max_range_m: 25.0,
    };
    let obj = Objective {
        grids: pyramid_readers(&pyramid, &arena, &table, &lut),
        points: &points,
        texts: &[],
        params: &params,
    };
    let init = truth.compose(&Pose2::new(0.03, -0.02, 0.01));
    let prior = MotionPrior {
        mean: init,
        information: Matrix3::from_diagonal(&Vector3::new(1e4, 1e4, 1e5)),
        sigma_xy: 0.01,
        sigma_theta: 0.003,
    };
    c.bench_function("scan_likelihood_pass_360_beams", |b| {
        b.iter(|| black_box(obj.log_likelihood(black_box(&init))))
    });
    c.bench_function("mode_search_eq8_360_beams", |b| {
        b.iter(|| black_box(obj.find_mode(black_box(&init), &prior)))
    });
    c.bench_function("integrate_scan_pyramid_360_beams", |b| {
        b.iter_batched_ref(
            || Storage::new(1024, pyramid.tile_count()),
            |st| {
                let mut arena =
                    TileArena::new(&mut st.tiles, &mut st.refs, &mut st.free).expect("arena");
                black_box(integrate_scan_pyramid(
                    &pyramid,
                    &mut arena,
                    &mut st.table,
                    &truth,
                    &scan,
                    &grid_params(),
                ))
            },
            criterion::BatchSize::LargeInput,
        )
    });
}

/// Storage of one map for the integration benchmark (integrating into an empty map).
struct Storage {
    tiles: Vec<[i8; TILE_CELLS]>,
    refs: Vec<u32>,
    free: Vec<u32>,
    table: Vec<TileRef>,
}

impl Storage {
    fn new(n: usize, table: usize) -> Self {
        Storage {
            tiles: vec![[0i8; TILE_CELLS]; n],
            refs: vec![0; n],
            free: vec![0; n],
            table: vec![TileRef::NONE; table],
        }
    }
}

/// Eight people (two 6 cm legs 25 cm apart, as 12-sided polygons) around the robot.
fn people() -> Vec<([f32; 2], [f32; 2])> {
    let mut segs = Vec::new();
    for k in 0..8 {
        let a = k as f32 * core::f32::consts::TAU / 8.0 + 0.3;
        let r = 1.2 + 0.4 * (k % 3) as f32;
        let c = [r * a.cos(), r * a.sin()];
        for leg in [-0.125f32, 0.125] {
            let (lx, ly) = (c[0] - leg * a.sin(), c[1] + leg * a.cos());
            for j in 0..12 {
                let (t0, t1) = (
                    j as f32 * core::f32::consts::TAU / 12.0,
                    (j + 1) as f32 * core::f32::consts::TAU / 12.0,
                );
                segs.push((
                    [lx + 0.06 * t0.cos(), ly + 0.06 * t0.sin()],
                    [lx + 0.06 * t1.cos(), ly + 0.06 * t1.sin()],
                ));
            }
        }
    }
    segs
}

fn bench_legs(c: &mut Criterion) {
    let mut segs = world();
    segs.extend(people());
    let scan = scan_at(&Pose2::new(0.0, 0.0, 0.1), &segs);
    let forest = leg_model::forest().expect("committed model");
    let params = ClusterParams::default();
    let mut set = ClusterSet::new();
    let mut probs = [0.0f32; MAX_CLUSTERS];
    let mut weights = [1.0f32; BEAMS];
    cluster_scan(&scan, &params, &mut set);
    classify(&forest, &set, &mut probs);
    let stats = beam_weights(&scan, &set, &probs, &mut weights);
    assert!(stats.leg_clusters >= 8, "the people are seen: {stats:?}");
    c.bench_function("leg_detector_360_beams_cluster_classify_weigh", |b| {
        b.iter(|| {
            cluster_scan(black_box(&scan), &params, &mut set);
            classify(&forest, &set, &mut probs);
            black_box(beam_weights(&scan, &set, &probs, &mut weights))
        })
    });
}

criterion_group!(benches, bench_matcher, bench_legs);
criterion_main!(benches);
