//! Benchmarks of one local-controller tick (`LocalController::step`: build the QP, solve it
//! with clarabel, extract the command).
//!
//! * `local_controller_step_curved_12_obstacles`: the tick of the brief: a curved path (a
//!   quarter circle of radius 2 m, waypoints 0.26 m apart) and 12 obstacle points in range
//!   (a shelf face on the right, three returns on the left), the controller warmed by one tick
//!   so that it has a previous plan, as in steady driving.
//! * `local_controller_step_aisle_scan_person`: a raw 360-beam scan of a 1.8 m aisle (about
//!   200 returns within the 1.5 m range, thinned by the controller to 12) and one person
//!   ahead: the tick as the mission runs it on a lidar scan.
//!
//! Before criterion runs, a closed loop (the robot driving 6 m down the aisle past the
//! person, 150 ticks, repeated 5 times) prints the median, 95th percentile and largest tick
//! time: the control tick's budget is median ≤ 2 ms and p95 ≤ 10 ms.

use contextslam_core::geometry::Pose2;
use contextslam_mission::navigation::local_controller::{
    ControlOutput, ControlStatus, ControllerParams, LocalController,
};
use criterion::{BatchSize, Criterion, criterion_group};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// A quarter circle of radius 2 m from the robot, turning left (map frame = base frame).
fn curved_path() -> Vec<[f32; 2]> {
    (0..=12)
        .map(|i| {
            let a = i as f32 * std::f32::consts::FRAC_PI_2 / 12.0;
            [2.0 * a.sin(), 2.0 - 2.0 * a.cos()]
        })
        .collect()
}

/// Twelve points (base frame): a shelf face on the right, three returns on the left.
fn twelve_obstacles() -> Vec<[f32; 2]> {
    let mut o: Vec<[f32; 2]> = (0..9).map(|i| [0.15 * i as f32, -0.62]).collect();
    o.extend([[0.3, 0.75], [0.6, 0.8], [1.1, 0.55]]);
    o
}

/// The returns (base frame) of a 360-beam lidar at height `y` and heading `theta` in an
/// aisle whose shelf faces are the lines `y = ±0.9`, up to 10 m.
fn aisle_scan(y: f32, theta: f32) -> Vec<[f32; 2]> {
    (0..360)
        .filter_map(|i| {
            let a = (i as f32).to_radians();
            let world = theta + a;
            let s = world.sin();
            let wall = if s > 1e-3 {
                0.9 - y
            } else if s < -1e-3 {
                -0.9 - y
            } else {
                return None;
            };
            let r = wall / s;
            (r > 0.0 && r < 10.0).then(|| [r * a.cos(), r * a.sin()])
        })
        .collect()
}

fn controller() -> LocalController {
    match LocalController::new(ControllerParams::default()) {
        Ok(c) => c,
        Err(e) => panic!("default parameters: {e}"),
    }
}

fn bench_step(c: &mut Criterion) {
    let path = curved_path();
    let obs = twelve_obstacles();
    let pose = Pose2::new(0.05, 0.0, 0.05);
    let velocity = (0.3, 0.1);
    let warmed = || {
        let mut ctrl = controller();
        let _ = ctrl.step(pose, velocity, &path, &obs, &[]);
        ctrl
    };
    let probe = warmed().step(pose, velocity, &path, &obs, &[]);
    assert_eq!(probe.status, ControlStatus::Tracking, "{probe:?}");
    c.bench_function("local_controller_step_curved_12_obstacles", |b| {
        b.iter_batched_ref(
            warmed,
            |ctrl| {
                black_box(ctrl.step(
                    black_box(pose),
                    black_box(velocity),
                    black_box(&path),
                    black_box(&obs),
                    black_box(&[]),
                ))
            },
            BatchSize::SmallInput,
        );
    });

    let aisle: Vec<[f32; 2]> = (0..=24).map(|i| [0.25 * i as f32, 0.0]).collect();
    let scan = aisle_scan(0.0, 0.0);
    let person = [[1.3f32, 0.35]];
    let warmed = || {
        let mut ctrl = controller();
        let _ = ctrl.step(Pose2::IDENTITY, (0.3, 0.0), &aisle, &scan, &person);
        ctrl
    };
    let probe = warmed().step(Pose2::IDENTITY, (0.3, 0.0), &aisle, &scan, &person);
    assert_eq!(probe.status, ControlStatus::Tracking, "{probe:?}");
    c.bench_function("local_controller_step_aisle_scan_person", |b| {
        b.iter_batched_ref(
            warmed,
            |ctrl| {
                black_box(ctrl.step(
                    black_box(Pose2::IDENTITY),
                    black_box((0.3, 0.0)),
                    black_box(&aisle),
                    black_box(&scan),
                    black_box(&person),
                ))
            },
            BatchSize::SmallInput,
        );
    });
}

/// Closed loop down the aisle past a person standing 0.35 m off the path: tick times.
fn closed_loop_percentiles() {
    let path: Vec<[f32; 2]> = (0..=24).map(|i| [0.25 * i as f32, 0.0]).collect();
    let person_world = [3.0f32, 0.35];
    let mut times: Vec<Duration> = Vec::new();
    let mut statuses = std::collections::BTreeMap::<String, usize>::new();
    for _ in 0..5 {
        let mut ctrl = controller();
        let (mut x, mut y, mut th, mut v, mut w) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for _ in 0..150 {
            let scan = aisle_scan(y, th);
            let (s, c) = th.sin_cos();
            let (dx, dy) = (person_world[0] - x, person_world[1] - y);
            let person = [[c * dx + s * dy, -s * dx + c * dy]];
            let start = Instant::now();
            let out: ControlOutput = ctrl.step(Pose2::new(x, y, th), (v, w), &path, &scan, &person);
            times.push(start.elapsed());
            *statuses.entry(format!("{:?}", out.status)).or_default() += 1;
            (v, w) = (out.linear_mps, out.angular_rps);
            x += 0.1 * v * th.cos();
            y += 0.1 * v * th.sin();
            th += 0.1 * w;
        }
    }
    times.sort();
    let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
    eprintln!(
        "closed loop, {} ticks: median {:?}, p95 {:?}, max {:?}; statuses {statuses:?}",
        times.len(),
        at(0.5),
        at(0.95),
        at(1.0)
    );
}

criterion_group!(benches, bench_step);

fn main() {
    closed_loop_percentiles();
    benches();
    Criterion::default().configure_from_args().final_summary();
}
