//! Properties of the whole filter (`ContextSlam`, §3.4 of the paper, Algorithm 1) on synthetic
//! data built here, without the simulator:
//!
//! * text landmarks improve the pose in a corner-poor corridor (the case of §5.1), and repeated
//!   strings become separate landmarks (Eq. 11);
//! * the weights stay normalised, and nothing panics, under arbitrary input;
//! * resampling keeps the particle count and every particle's trajectory;
//! * one seed gives bit-identical results, another seed a different one.

// A test may unwrap, index, do plain arithmetic and panic: a failing test is supposed to stop.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::panic
)]

use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::context_map::TextObservation;
use contextslam_core::context_slam::FilterStats;
use contextslam_core::geometry::wrap_angle;
use contextslam_core::occupancy_grid::GridError;
use contextslam_core::rng::SlamRng;
use contextslam_core::{
    BeamReading, ContextSlam, LaserScan, Outcome, Pose2, ScanGeometry, SlamConfig, SlamError,
    Timestamp,
};
use contextslam_mission::filter_memory::FilterMemory;
use contextslam_tests::synthetic::{Segment, ray_cast, rectangle};
use contextslam_tests::{committed_settings, filter_counters};
use proptest::prelude::*;
use std::f32::consts::{FRAC_PI_2, PI};
use std::time::Instant;

// ---------------------------------------------------------------------------------------------
// Configuration and memory
// ---------------------------------------------------------------------------------------------

/// The `[slam]` part of the committed `config/contextslam.toml`.
fn config() -> SlamConfig {
    committed_settings().slam
}

/// Smaller capacities for a test's scenario.
#[derive(Clone, Copy)]
struct Shrink {
    particles: u16,
    width_m: f32,
    height_m: f32,
    trajectory_nodes: u32,
    landmarks_per_particle: u16,
    texts: u16,
    beams: u16,
}

/// [`config`] with the particle count, the map's extent and the capacities shrunk; everything
/// else as committed. The tile arena gets `N × tiles_per_map` tiles, as many as the particles'
/// maps can hold at once, so it cannot run out.
fn shrunk(s: Shrink) -> SlamConfig {
    let mut c = config();
    c.particles = s.particles;
    c.grid.width_m = s.width_m;
    c.grid.height_m = s.height_m;
    c.capacity.trajectory_nodes = s.trajectory_nodes;
    c.capacity.landmarks_per_particle = s.landmarks_per_particle;
    c.capacity.texts = s.texts;
    c.capacity.beams = s.beams;
    let tiles_per_map = c.buffer_sizes().unwrap().tiles_per_map;
    c.capacity.map_tiles = u32::try_from(usize::from(s.particles) * tiles_per_map + 1).unwrap();
    c.validate().unwrap();
    c
}

// ---------------------------------------------------------------------------------------------
// A synthetic world: wall segments, a ray-cast laser, odometry with noise
// ---------------------------------------------------------------------------------------------

/// Beams of the test laser: 181 beams over ±90° in 1° steps (180 one-degree intervals).
const BEAMS: usize = 181;

fn laser(max_range: f32) -> ScanGeometry {
    ScanGeometry {
        angle_min: -FRAC_PI_2,
        angle_increment: PI / 180.0,
        min_range: 0.05,
        max_range,
        sensor_pose: Pose2::IDENTITY,
    }
}

/// The laser's readings at `pose`: ray-cast ranges plus Gaussian noise (σ = 1 cm); nothing
/// within `max_range` is "no return".
fn scan_readings(
    pose: &Pose2,
    segments: &[Segment],
    geometry: &ScanGeometry,
    rng: &mut SlamRng,
) -> Vec<BeamReading> {
    (0..BEAMS)
        .map(|i| {
            let a = pose.theta + geometry.angle_min + geometry.angle_increment * i as f32;
            let r = ray_cast([pose.x, pose.y], a, segments);
            if r < geometry.max_range {
                BeamReading::Range((r + rng.normal(0.0, 0.01)).max(geometry.min_range))
            } else {
                BeamReading::NoReturn
            }
        })
        .collect()
}

/// Noisy odometry along a true path: each true step `d` (robot frame) is reported as
/// `d · (1 + scale_error)` plus Gaussian noise growing with the step. The odometry frame
/// starts at an arbitrary pose, unrelated to the map frame.
fn odometry_along(truth: &[Pose2], scale_error: f32, rng: &mut SlamRng) -> Vec<Pose2> {
    let mut odom = vec![Pose2::new(-3.0, 7.0, 2.0)];
    for w in truth.windows(2) {
        let d = w[0].between(&w[1]);
        let dist = d.translation_norm();
        let sxy = 0.02 * dist + 0.0002;
        let st = 0.02 * d.theta.abs() + 0.02 * dist + 0.0002;
        let noisy = Pose2::new(
            d.x * (1.0 + scale_error) + rng.normal(0.0, sxy),
            d.y * (1.0 + scale_error) + rng.normal(0.0, sxy),
            d.theta + rng.normal(0.0, st),
        );
        let last = *odom.last().unwrap();
        odom.push(last.compose(&noisy));
    }
    odom
}

/// Readings are 0.1 s apart.
fn stamp(i: usize) -> Timestamp {
    Timestamp(1_000_000 + 100_000 * i as i64)
}

fn scan(i: usize, geometry: &ScanGeometry, readings: &[BeamReading]) -> LaserScan<BEAMS> {
    LaserScan::new(stamp(i), *geometry, readings, None).unwrap()
}

fn distance(a: &Pose2, b: [f32; 2]) -> f32 {
    (a.x - b[0]).hypot(a.y - b[1])
}

// ---------------------------------------------------------------------------------------------
// 1. Text landmarks improve the pose in a corner-poor corridor
// ---------------------------------------------------------------------------------------------

/// The corridor: x ∈ [0, 40] m, y ∈ [−1.25, 1.25] m, walls only.
const CORRIDOR_LENGTH: f32 = 40.0;
const CORRIDOR_HALF_WIDTH: f32 = 1.25;
/// The laser's reach: the end walls are out of it along most of the corridor.
const CORRIDOR_LASER_RANGE: f32 = 12.0;

/// Text on the walls: 12 strings at 15 places, "EXIT" three times and "TEA" twice, alternating
/// between the walls every 2.5 m.
const SIGNS: [(&str, f32, f32); 15] = [
    ("EXIT", 3.0, CORRIDOR_HALF_WIDTH),
    ("COFFEE", 5.5, -CORRIDOR_HALF_WIDTH),
    ("TEA", 8.0, CORRIDOR_HALF_WIDTH),
    ("PASTA", 10.5, -CORRIDOR_HALF_WIDTH),
    ("CEREAL", 13.0, CORRIDOR_HALF_WIDTH),
    ("BREAD", 15.5, -CORRIDOR_HALF_WIDTH),
    ("MILK", 18.0, CORRIDOR_HALF_WIDTH),
    ("EXIT", 20.5, -CORRIDOR_HALF_WIDTH),
    ("RICE", 23.0, CORRIDOR_HALF_WIDTH),
    ("SOUP", 25.5, -CORRIDOR_HALF_WIDTH),
    ("TEA", 28.0, CORRIDOR_HALF_WIDTH),
    ("JAM", 30.5, -CORRIDOR_HALF_WIDTH),
    ("OIL", 33.0, CORRIDOR_HALF_WIDTH),
    ("SUGAR", 35.5, -CORRIDOR_HALF_WIDTH),
    ("EXIT", 38.0, CORRIDOR_HALF_WIDTH),
];

/// Text is read within this range (m) …
const TEXT_RANGE: f32 = 3.0;
/// … and this bearing (rad).
const TEXT_FOV: f32 = 1.0;
const TEXT_SIGMA_RANGE: f32 = 0.05;
const TEXT_SIGMA_BEARING: f32 = 0.03;

/// One reading of the corridor data set.
struct Frame {
    truth: Pose2,
    odometry: Pose2,
    readings: Vec<BeamReading>,
    /// Signs read at this reading: index into [`SIGNS`] and the measurement.
    seen: Vec<(usize, RangeBearing)>,
}

/// The true path: from x = 1 m to x = 39 m along the corridor in 5 cm steps, weaving ±0.2 m
/// across it, a turn on the spot, and back the same way.
fn corridor_path() -> Vec<Pose2> {
    let (a, k) = (0.2f32, 2.0 * PI / 10.0);
    let at = |x: f32, back: bool| {
        let t = (a * k * (k * (x - 1.0)).cos()).atan();
        Pose2::new(x, a * (k * (x - 1.0)).sin(), if back { t + PI } else { t })
    };
    let steps = 760;
    let mut path: Vec<Pose2> = (0..=steps)
        .map(|i| at(1.0 + 0.05 * i as f32, false))
        .collect();
    let end = *path.last().unwrap();
    let turn_steps = 79;
    for i in 1..turn_steps {
        path.push(Pose2::new(
            end.x,
            end.y,
            end.theta + PI * i as f32 / turn_steps as f32,
        ));
    }
    path.extend((0..=steps).rev().map(|i| at(1.0 + 0.05 * i as f32, true)));
    path
}

fn corridor_frames(seed: u64) -> Vec<Frame> {
    let mut rng = SlamRng::from_seed(seed);
    let walls = rectangle(
        0.0,
        -CORRIDOR_HALF_WIDTH,
        CORRIDOR_LENGTH,
        CORRIDOR_HALF_WIDTH,
    );
    let geometry = laser(CORRIDOR_LASER_RANGE);
    let truth = corridor_path();
    // Odometry over-reports every distance by 3 %.
    let odometry = odometry_along(&truth, 0.03, &mut rng);
    truth
        .iter()
        .zip(&odometry)
        .map(|(t, o)| {
            let readings = scan_readings(t, &walls, &geometry, &mut rng);
            let seen = SIGNS
                .iter()
                .enumerate()
                .filter_map(|(j, &(_, x, y))| {
                    let range = distance(t, [x, y]);
                    let bearing = wrap_angle((y - t.y).atan2(x - t.x) - t.theta);
                    // The walls are straight: nothing occludes a sign in front of the robot.
                    (range <= TEXT_RANGE && bearing.abs() <= TEXT_FOV).then(|| {
                        (
                            j,
                            RangeBearing {
                                range: range + rng.normal(0.0, TEXT_SIGMA_RANGE),
                                bearing: wrap_angle(bearing + rng.normal(0.0, TEXT_SIGMA_BEARING)),
                                sigma_range: TEXT_SIGMA_RANGE,
                                sigma_bearing: TEXT_SIGMA_BEARING,
                            },
                        )
                    })
                })
                .collect();
            Frame {
                truth: *t,
                odometry: *o,
                readings,
                seen,
            }
        })
        .collect()
}

fn corridor_config() -> SlamConfig {
    shrunk(Shrink {
        // The committed particle count.
        particles: committed_settings().slam.particles,
        // Centred on the start (x = 1 m): reaches the far end wall and beyond.
        width_m: 84.0,
        height_m: 8.0,
        trajectory_nodes: 20_000,
        landmarks_per_particle: 64,
        texts: 32,
        beams: BEAMS as u16,
    })
}

struct CorridorRun {
    /// RMS position error of the best particle over the updates after the first metre (m).
    rms_error: f32,
    /// Position error at the last update (m).
    final_error: f32,
    /// The best particle's landmarks at the end: string and mean.
    landmarks: Vec<(String, [f32; 2])>,
    stats: FilterStats,
}

/// Runs the filter over the corridor data, with the text observations or without.
fn run_corridor(frames: &[Frame], with_text: bool, seed: u64) -> CorridorRun {
    let config = corridor_config();
    let mut memory = FilterMemory::for_config(&config).unwrap();
    let geometry = laser(CORRIDOR_LASER_RANGE);
    let mut filter = ContextSlam::new(config, memory.buffers(), frames[0].truth, seed).unwrap();
    // Observations not yet used: a skipped reading does not use its text (see
    // `Outcome::Skipped`), so they are passed again with the next reading, each with the stamp
    // and odometry of its own capture. The first reading only starts the map and uses no text
    // either, so its observations wait for the first update too.
    let mut pending: Vec<TextObservation<'static>> = Vec::new();
    let mut travelled = 0.0f32;
    let (mut sum_sq, mut count) = (0.0f64, 0usize);
    let mut final_error = f32::NAN;
    for (i, f) in frames.iter().enumerate() {
        if i > 0 {
            travelled += frames[i - 1].truth.between(&f.truth).translation_norm();
        }
        if with_text {
            pending.extend(f.seen.iter().map(|&(j, z)| TextObservation {
                text: SIGNS[j].0,
                measurement: z,
                stamp: stamp(i),
                odometry: f.odometry,
            }));
        }
        let s = scan(i, &geometry, &f.readings);
        match filter.process(&s, f.odometry, &pending).unwrap() {
            Outcome::Updated { .. } => {
                pending.clear();
                let best = filter.particle(filter.best_particle()).unwrap().pose;
                let e = distance(&best, [f.truth.x, f.truth.y]);
                final_error = e;
                if travelled > 1.0 {
                    sum_sq += f64::from(e * e);
                    count += 1;
                }
            }
            Outcome::Initialized | Outcome::Skipped => {}
            Outcome::OdometryJump => panic!("reading {i}: the corridor's odometry has no jumps"),
        }
    }
    assert!(filter.is_valid());
    let best = filter.best_particle();
    let landmarks = filter
        .landmarks(best)
        .iter()
        .map(|l| (filter.text(l.text).unwrap().to_string(), l.ekf.mean()))
        .collect();
    CorridorRun {
        rms_error: (sum_sq / count.max(1) as f64).sqrt() as f32,
        final_error,
        landmarks,
        stats: *filter.stats(),
    }
}

/// Seeds of the corridor data (odometry, laser and text noise), and of the filter.
const CORRIDOR_DATA_SEEDS: [u64; 5] = [1, 2, 3, 4, 5];
const CORRIDOR_FILTER_SEED: u64 = 5;
/// With text, the RMS position error, averaged over the data seeds, stays under this (m) (the
/// laser-only filter's is about 1 m here: the corridor has nothing to fix the along-track
/// position but the end walls) …
const MAX_MEAN_RMS_WITH_TEXT: f32 = 0.6;
/// … and under this fraction of the average without text; and no seed is worse with text.
const MAX_RATIO_WITH_TEXT: f32 = 0.7;
/// A landmark of a repeated string counts for a sign within this distance (m): the EXIT signs
/// are 17 m apart, so a landmark near each of two of them is two landmarks for one string.
const EXIT_TOLERANCE: f32 = 1.0;

#[test]
fn text_landmarks_improve_the_pose() {
    let started = Instant::now();
    let seeds: Vec<u64> = match std::env::var("CORRIDOR_SEEDS") {
        // A development aid: `CORRIDOR_SEEDS=1,2,3` runs the check for other noise seeds.
        Ok(list) => list.split(',').map(|s| s.trim().parse().unwrap()).collect(),
        Err(_) => CORRIDOR_DATA_SEEDS.to_vec(),
    };
    // All seeds first (two at a time), then the checks, so that every seed's numbers print.
    let run_seed = |data_seed: u64| {
        let frames = corridor_frames(data_seed);
        let (with, without) = std::thread::scope(|s| {
            let w = s.spawn(|| run_corridor(&frames, true, CORRIDOR_FILTER_SEED));
            let wo = run_corridor(&frames, false, CORRIDOR_FILTER_SEED);
            (w.join().unwrap(), wo)
        });
        (with, without)
    };
    let runs: Vec<(u64, CorridorRun, CorridorRun)> = seeds
        .iter()
        .map(|&data_seed| {
            let (with, without) = run_seed(data_seed);
            println!(
                "corridor, data seed {data_seed}: RMS position error {:.3} m with text, {:.3} m \
                 without (final {:.3} m / {:.3} m); {} landmarks created in {} particles for {} \
                 signs, {} corrections; {:.1} s",
                with.rms_error,
                without.rms_error,
                with.final_error,
                without.final_error,
                with.stats.landmarks_created,
                corridor_config().particles,
                SIGNS.len(),
                with.stats.landmarks_updated,
                started.elapsed().as_secs_f32(),
            );
            (data_seed, with, without)
        })
        .collect();
    let truth_exits: Vec<[f32; 2]> = SIGNS
        .iter()
        .filter(|s| s.0 == "EXIT")
        .map(|s| [s.1, s.2])
        .collect();
    // Every failed check of every seed is collected, then reported together.
    let mut failures: Vec<String> = Vec::new();
    for (data_seed, with, without) in &runs {
        assert!(without.stats.text_observations == 0 && without.landmarks.is_empty());
        assert!(with.stats.text_observations > 0 && with.stats.text_invalid == 0);
        if with.rms_error > without.rms_error {
            failures.push(format!(
                "seed {data_seed}: RMS error with text {:.3} m is above the {:.3} m without",
                with.rms_error, without.rms_error
            ));
        }

        // Eq. (11): the same string at different places makes different landmarks, each near
        // its own sign. (Duplicates of one sign — an observation that fell outside the gate of
        // its landmark — are reported, not failed: they cost memory, not correctness.)
        let exits: Vec<[f32; 2]> = with
            .landmarks
            .iter()
            .filter(|(t, _)| t == "EXIT")
            .map(|(_, m)| *m)
            .collect();
        let mut matched: Vec<usize> = Vec::new();
        for m in &exits {
            let (k, d) = truth_exits
                .iter()
                .map(|t| (m[0] - t[0]).hypot(m[1] - t[1]))
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            if d < EXIT_TOLERANCE {
                matched.push(k);
            }
        }
        matched.sort_unstable();
        matched.dedup();
        println!(
            "seed {data_seed}: {} EXIT landmarks of the best particle for {} signs, {} signs \
             found within {EXIT_TOLERANCE} m: {exits:?}",
            exits.len(),
            truth_exits.len(),
            matched.len()
        );
        if matched.len() < 2 {
            failures.push(format!(
                "seed {data_seed}: repeated string EXIT: only {} of its {} signs have a landmark \
                 within {EXIT_TOLERANCE} m: {exits:?}",
                matched.len(),
                truth_exits.len()
            ));
        }
    }
    let mean = |f: fn(&(u64, CorridorRun, CorridorRun)) -> f32| {
        runs.iter().map(f).sum::<f32>() / runs.len() as f32
    };
    let with_mean = mean(|r| r.1.rms_error);
    let without_mean = mean(|r| r.2.rms_error);
    println!("corridor: mean RMS {with_mean:.3} m with text, {without_mean:.3} m without");
    if with_mean >= MAX_MEAN_RMS_WITH_TEXT {
        failures.push(format!(
            "mean RMS error with text {with_mean:.3} m ≥ {MAX_MEAN_RMS_WITH_TEXT} m"
        ));
    }
    if with_mean >= MAX_RATIO_WITH_TEXT * without_mean {
        failures.push(format!(
            "mean RMS error with text {with_mean:.3} m is not below {MAX_RATIO_WITH_TEXT} × \
             {without_mean:.3} m without"
        ));
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

// ---------------------------------------------------------------------------------------------
// Rooms for the other tests
// ---------------------------------------------------------------------------------------------

/// A 10 × 8 m room with two boxes in it.
fn room() -> Vec<Segment> {
    let mut walls = rectangle(-5.0, -4.0, 5.0, 4.0);
    walls.extend(rectangle(-2.5, 1.5, -1.5, 2.3));
    walls.extend(rectangle(2.0, -2.6, 2.8, -1.6));
    walls
}

/// A loop around the room's centre (a 6 × 3.6 m rectangle with rounded corners), `laps`
/// times, ~5 cm per reading.
fn room_path(laps: usize) -> Vec<Pose2> {
    let mut path = Vec::new();
    let mut pose = Pose2::new(-3.0, -1.8, 0.0);
    path.push(pose);
    for _ in 0..laps {
        for straight in [6.0f32, 3.6, 6.0, 3.6] {
            let n = (straight / 0.05).round() as usize;
            for _ in 0..n {
                pose = pose.compose(&Pose2::new(0.05, 0.0, 0.0));
                path.push(pose);
            }
            // A turn on a 0.4 m radius.
            let m = 16;
            for _ in 0..m {
                let dt = FRAC_PI_2 / m as f32;
                let r = 0.4;
                pose = pose.compose(&Pose2::new(r * dt.sin(), r * (1.0 - dt.cos()), dt));
                path.push(pose);
            }
        }
    }
    path
}

struct RoomData {
    truth: Vec<Pose2>,
    odometry: Vec<Pose2>,
    readings: Vec<Vec<BeamReading>>,
}

fn room_data(laps: usize, seed: u64) -> RoomData {
    let mut rng = SlamRng::from_seed(seed);
    let walls = room();
    let geometry = laser(12.0);
    let truth = room_path(laps);
    let odometry = odometry_along(&truth, 0.03, &mut rng);
    let readings = truth
        .iter()
        .map(|t| scan_readings(t, &walls, &geometry, &mut rng))
        .collect();
    RoomData {
        truth,
        odometry,
        readings,
    }
}

fn room_config(particles: u16) -> SlamConfig {
    shrunk(Shrink {
        particles,
        width_m: 30.0,
        height_m: 30.0,
        trajectory_nodes: 40_000,
        landmarks_per_particle: 8,
        texts: 8,
        beams: BEAMS as u16,
    })
}

// ---------------------------------------------------------------------------------------------
// 3. Resampling keeps the particle count and the trajectories
// ---------------------------------------------------------------------------------------------

#[test]
fn resampling_keeps_the_particle_count_and_trajectories() {
    let config = room_config(8);
    let data = room_data(3, 21);
    let geometry = laser(12.0);
    let mut memory = FilterMemory::for_config(&config).unwrap();
    let mut filter = ContextSlam::new(config, memory.buffers(), data.truth[0], 3).unwrap();
    let trajectories = |f: &ContextSlam<'_>| -> Vec<Vec<(u32, Pose2)>> {
        (0..f.particle_count())
            .map(|k| {
                let mut t = Vec::new();
                f.walk_trajectory(k, |u, p| t.push((u, p)));
                t
            })
            .collect()
    };
    let mut first_resampling = None;
    for i in 0..data.truth.len() {
        let before = trajectories(&filter);
        let s = scan(i, &geometry, &data.readings[i]);
        let outcome = filter.process(&s, data.odometry[i], &[]).unwrap();
        assert!(filter.is_valid(), "reading {i}");
        if let Outcome::Updated {
            resampled: true, ..
        } = outcome
        {
            first_resampling.get_or_insert(i);
            // Every particle after resampling is one of those before, moved by this update: its
            // trajectory is that particle's plus the new pose; and the weights are uniform.
            for (k, t) in trajectories(&filter).iter().enumerate() {
                assert_eq!(t[0].1, filter.particle(k).unwrap().pose);
                assert!(
                    before.iter().any(|b| b[..] == t[1..]),
                    "reading {i}: particle {k}'s past is no particle's trajectory"
                );
                assert_eq!(filter.weight(k), Some(1.0 / 8.0));
            }
            // Go on a little: updates after a resampling extend the resampled trajectories.
            if filter.stats().resamples >= 2 {
                break;
            }
        }
    }
    let stats = *filter.stats();
    println!(
        "resampling: {} resamplings in {} updates (the first at reading {first_resampling:?})",
        stats.resamples, stats.updates
    );
    assert!(
        stats.resamples > 0,
        "no resampling in {} updates",
        stats.updates
    );
    assert_eq!(filter.particle_count(), 8);
    assert!(filter.is_valid());
    let n = filter.particle_count();
    let weights: Vec<f32> = (0..n).map(|k| filter.weight(k).unwrap()).collect();
    assert!(
        (weights.iter().sum::<f32>() - 1.0).abs() < 1e-4,
        "{weights:?}"
    );
    assert!(filter.particle(n).is_none() && filter.weight(n).is_none());
    for k in 0..n {
        let pose = filter.particle(k).unwrap().pose;
        let mut visited: Vec<(u32, Pose2)> = Vec::new();
        let count = filter.walk_trajectory(k, |u, p| visited.push((u, p)));
        assert_eq!(count, visited.len());
        assert_eq!(
            count,
            stats.updates as usize + 1,
            "particle {k}: one pose per update and the initial one"
        );
        let indices: Vec<u32> = visited.iter().map(|v| v.0).collect();
        let expected: Vec<u32> = (0..=stats.updates).rev().collect();
        assert_eq!(indices, expected, "particle {k}: update indices");
        assert_eq!(
            visited[0].1, pose,
            "particle {k}: the newest node is its pose"
        );
        assert_eq!(
            visited.last().unwrap().1,
            data.truth[0],
            "particle {k}: the root is the initial pose"
        );
        assert!(visited.iter().all(|v| v.1.is_valid()));
    }
    // Eight particles, one trajectory each, sharing their common past: never more nodes than
    // one per particle and update plus the root.
    let (live, _) = filter.trajectory_nodes_in_use();
    assert!(
        live <= n * stats.updates as usize + 1,
        "{live} trajectory nodes"
    );
}

// ---------------------------------------------------------------------------------------------
// 4. Determinism
// ---------------------------------------------------------------------------------------------

/// Poses and weights of every particle as bits, after the room data.
fn room_run_bits(data: &RoomData, seed: u64) -> (Vec<[u32; 4]>, FilterStats) {
    let config = room_config(6);
    let geometry = laser(12.0);
    let mut memory = FilterMemory::for_config(&config).unwrap();
    let mut filter = ContextSlam::new(config, memory.buffers(), data.truth[0], seed).unwrap();
    // Text too, so the landmark EKFs are part of the result.
    let sign = [0.0f32, 4.0];
    for i in 0..data.truth.len() {
        let t = data.truth[i];
        let z = RangeBearing {
            range: distance(&t, sign),
            bearing: wrap_angle((sign[1] - t.y).atan2(sign[0] - t.x) - t.theta),
            sigma_range: TEXT_SIGMA_RANGE,
            sigma_bearing: TEXT_SIGMA_BEARING,
        };
        let obs = [TextObservation {
            text: "TEA",
            measurement: z,
            stamp: stamp(i),
            odometry: data.odometry[i],
        }];
        let texts: &[TextObservation<'_>] = if z.range < 3.0 && z.bearing.abs() < 1.0 {
            &obs
        } else {
            &[]
        };
        let s = scan(i, &geometry, &data.readings[i]);
        filter.process(&s, data.odometry[i], texts).unwrap();
    }
    assert!(filter.is_valid());
    let mut bits: Vec<[u32; 4]> = (0..filter.particle_count())
        .map(|k| {
            let p = filter.particle(k).unwrap().pose;
            let w = filter.weight(k).unwrap();
            [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits(), w.to_bits()]
        })
        .collect();
    for k in 0..filter.particle_count() {
        for l in filter.landmarks(k) {
            let m = l.ekf.mean();
            bits.push([
                m[0].to_bits(),
                m[1].to_bits(),
                l.observations,
                l.text.0.into(),
            ]);
        }
    }
    (bits, *filter.stats())
}

#[test]
fn determinism_same_seed_same_bits() {
    let data = room_data(1, 8);
    let (a, stats_a) = room_run_bits(&data, 42);
    let (b, stats_b) = room_run_bits(&data, 42);
    let (c, _) = room_run_bits(&data, 43);
    assert!(stats_a.updates > 100, "{} updates", stats_a.updates);
    assert!(stats_a.landmarks_created > 0);
    assert_eq!(a, b, "same seed, same input: the same bits");
    assert_eq!(stats_a, stats_b);
    assert_ne!(a, c, "another seed draws other samples");
}

// ---------------------------------------------------------------------------------------------
// 2. Weights stay normalised under any input
// ---------------------------------------------------------------------------------------------

/// An odometry step between two readings.
#[derive(Clone, Debug)]
enum Step {
    Zero,
    /// Micrometres and microradians: under every gate.
    Tiny(f32, f32, f32),
    /// A plausible step.
    Normal(f32, f32, f32),
    /// Up to a few metres and radians: over the gates, often over the jump limit.
    Large(f32, f32, f32),
    /// Kilometres: a jump.
    Absurd(f32, f32, f32),
    /// A non-finite odometry pose.
    NotFinite(f32),
}

fn step() -> impl Strategy<Value = Step> {
    prop_oneof![
        2 => Just(Step::Zero),
        2 => (-1e-5f32..1e-5, -1e-5f32..1e-5, -1e-5f32..1e-5)
            .prop_map(|(x, y, t)| Step::Tiny(x, y, t)),
        8 => (-0.3f32..0.3, -0.1f32..0.1, -0.3f32..0.3)
            .prop_map(|(x, y, t)| Step::Normal(x, y, t)),
        2 => (-3.0f32..3.0, -3.0f32..3.0, -7.0f32..7.0)
            .prop_map(|(x, y, t)| Step::Large(x, y, t)),
        1 => (-1e4f32..1e4, -1e4f32..1e4, -1e3f32..1e3)
            .prop_map(|(x, y, t)| Step::Absurd(x, y, t)),
        1 => prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)]
            .prop_map(Step::NotFinite),
    ]
}

/// What happens to one beam of a ray-cast scan.
#[derive(Clone, Debug)]
enum BeamEdit {
    Keep,
    Range(f32),
    NoReturn,
}

fn special_range() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(0.0f32),
        Just(-0.0f32),
        Just(f32::MIN_POSITIVE),
        Just(f32::MAX),
        -100.0f32..0.0,
        0.0f32..0.05,
        12.0f32..1e6,
        0.05f32..12.0,
        proptest::num::f32::ANY,
    ]
}

fn beam_edit() -> impl Strategy<Value = BeamEdit> {
    prop_oneof![
        6 => Just(BeamEdit::Keep),
        2 => special_range().prop_map(BeamEdit::Range),
        1 => Just(BeamEdit::NoReturn),
    ]
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        3 => 0.0f32..=1.0,
        1 => Just(f32::NAN),
        1 => proptest::num::f32::ANY,
    ]
}

/// A measurement field: mostly plausible, sometimes anything.
fn measurement_value(lo: f32, hi: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => lo..hi,
        1 => special_range(),
        1 => proptest::num::f32::ANY,
    ]
}

#[derive(Clone, Debug)]
struct TextInput {
    text: String,
    range: f32,
    bearing: f32,
    sigma_range: f32,
    sigma_bearing: f32,
    /// Capture this many readings back (0: now); `None`: a non-finite capture odometry.
    captured_back: Option<usize>,
}

fn text_input() -> impl Strategy<Value = TextInput> {
    let text = prop_oneof![
        4 => prop::sample::select(vec!["TEA", "EXIT", "PASTA", "TEA"]).prop_map(String::from),
        1 => Just(String::new()),
        1 => Just("X".repeat(48)),
        1 => Just("Y".repeat(49)),
        1 => Just("Ü".repeat(30)),
        2 => "[a-z]{1,60}",
    ];
    (
        text,
        measurement_value(0.05, 6.0),
        measurement_value(-4.0, 4.0),
        measurement_value(1e-4, 1.0),
        measurement_value(1e-4, 0.5),
        prop_oneof![8 => (0usize..4).prop_map(Some), 1 => Just(None)],
    )
        .prop_map(
            |(text, range, bearing, sigma_range, sigma_bearing, captured_back)| TextInput {
                text,
                range,
                bearing,
                sigma_range,
                sigma_bearing,
                captured_back,
            },
        )
}

/// A valid observation of one of a few strings: many of them in one reading exceed
/// `MAX_TEXT_PER_UPDATE`.
fn plausible_text_input() -> impl Strategy<Value = TextInput> {
    (
        prop::sample::select(vec!["TEA", "EXIT", "PASTA", "OIL", "JAM"]),
        0.05f32..6.0,
        -1.5f32..1.5,
        0.01f32..0.3,
        0.005f32..0.1,
        0usize..3,
    )
        .prop_map(
            |(text, range, bearing, sigma_range, sigma_bearing, back)| TextInput {
                text: text.to_string(),
                range,
                bearing,
                sigma_range,
                sigma_bearing,
                captured_back: Some(back),
            },
        )
}

#[derive(Clone, Debug)]
struct ReadingInput {
    step: Step,
    /// Microseconds since the previous reading (may be 0 or negative).
    dt_micros: i64,
    edits: Vec<BeamEdit>,
    weights: Option<Vec<f32>>,
    texts: Vec<TextInput>,
}

/// Beams of the fuzzed laser (every 3°: a smaller scan keeps the cases fast).
const FUZZ_BEAMS: usize = 61;

fn reading_input() -> impl Strategy<Value = ReadingInput> {
    (
        step(),
        prop_oneof![
            8 => Just(100_000i64),
            2 => -2_000_000i64..5_000_000,
            1 => Just(0i64),
        ],
        prop::collection::vec(beam_edit(), FUZZ_BEAMS),
        prop::option::of(prop::collection::vec(any_f32(), FUZZ_BEAMS)),
        prop_oneof![
            3 => Just(Vec::new()),
            3 => prop::collection::vec(text_input(), 1..6),
            1 => prop::collection::vec(text_input(), 30..45),
            1 => prop::collection::vec(plausible_text_input(), 30..45),
        ],
    )
        .prop_map(|(step, dt_micros, edits, weights, texts)| ReadingInput {
            step,
            dt_micros,
            edits,
            weights,
            texts,
        })
}

fn fuzz_config() -> SlamConfig {
    shrunk(Shrink {
        particles: 4,
        width_m: 48.0,
        height_m: 48.0,
        trajectory_nodes: 4 * 40 + 16,
        // Small, so that full landmark sets and a full interner are reached.
        landmarks_per_particle: 6,
        texts: 6,
        beams: FUZZ_BEAMS as u16,
    })
}

/// The default number of cases, unless `PROPTEST_CASES` says otherwise.
fn proptest_cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64)
}

/// Feeds one fuzzed sequence and checks the filter after every call.
fn check_any_input(inputs: &[ReadingInput]) -> Result<(), TestCaseError> {
    let config = fuzz_config();
    let n = usize::from(config.particles);
    let walls = room();
    let geometry = ScanGeometry {
        angle_min: -FRAC_PI_2,
        angle_increment: PI / 60.0,
        min_range: 0.05,
        max_range: 12.0,
        sensor_pose: Pose2::new(0.1, 0.0, 0.0),
    };
    let start = Pose2::new(-3.0, -1.8, 0.3);
    let mut memory = FilterMemory::for_config(&config).unwrap();
    let mut filter = ContextSlam::new(config, memory.buffers(), start, 99).unwrap();
    // The robot is where its odometry says (odometry and map frames coincide here), so the
    // ray-cast beams mostly match the map it builds.
    let mut odometry = start;
    let mut history: Vec<Pose2> = vec![start];
    let mut micros = 0i64;
    let mut prev = *filter.stats();
    let mut stopped = false;
    for (i, input) in inputs.iter().enumerate() {
        let reported = match input.step {
            Step::Zero => odometry,
            Step::Tiny(x, y, t)
            | Step::Normal(x, y, t)
            | Step::Large(x, y, t)
            | Step::Absurd(x, y, t) => {
                odometry = odometry.compose(&Pose2::new(x, y, t));
                odometry
            }
            // The robot does not move; its odometry reports garbage.
            Step::NotFinite(v) => Pose2 {
                x: odometry.x,
                y: v,
                theta: odometry.theta,
            },
        };
        history.push(odometry);
        micros = micros.saturating_add(input.dt_micros);
        let readings: Vec<BeamReading> = (0..FUZZ_BEAMS)
            .map(|b| match &input.edits[b] {
                BeamEdit::Keep => {
                    let a =
                        odometry.theta + geometry.angle_min + geometry.angle_increment * b as f32;
                    let o = odometry.transform_point([0.1, 0.0]);
                    let r = ray_cast(o, a, &walls);
                    if r < geometry.max_range {
                        BeamReading::Range(r)
                    } else {
                        BeamReading::NoReturn
                    }
                }
                BeamEdit::Range(r) => BeamReading::Range(*r),
                BeamEdit::NoReturn => BeamReading::NoReturn,
            })
            .collect();
        let s = LaserScan::<FUZZ_BEAMS>::new(
            Timestamp(micros),
            geometry,
            &readings,
            input.weights.as_deref(),
        )
        .unwrap();
        let texts: Vec<TextObservation<'_>> = input
            .texts
            .iter()
            .map(|t| TextObservation {
                text: &t.text,
                measurement: RangeBearing {
                    range: t.range,
                    bearing: t.bearing,
                    sigma_range: t.sigma_range,
                    sigma_bearing: t.sigma_bearing,
                },
                stamp: Timestamp(micros),
                odometry: match t.captured_back {
                    Some(back) => history[history.len().saturating_sub(1 + back)],
                    None => Pose2 {
                        x: f32::NAN,
                        y: 0.0,
                        theta: 0.0,
                    },
                },
            })
            .collect();

        let result = filter.process(&s, reported, &texts);
        let now = *filter.stats();
        match result {
            Ok(outcome) => {
                prop_assert!(!stopped, "reading {i}: Ok after the filter stopped");
                prop_assert!(filter.is_valid(), "reading {i}: {outcome:?}");
                prop_assert!(filter.layout().is_some());
                let w: Vec<f32> = (0..n).map(|k| filter.weight(k).unwrap()).collect();
                prop_assert!(
                    w.iter().all(|v| v.is_finite() && *v >= 0.0),
                    "reading {i}: {w:?}"
                );
                let sum: f32 = w.iter().sum();
                prop_assert!((sum - 1.0).abs() <= 1e-4, "reading {i}: Σw = {sum}");
                prop_assert!((0..n).all(|k| filter.particle(k).unwrap().pose.is_valid()));
                match outcome {
                    Outcome::Updated { n_eff, resampled } => {
                        prop_assert!(
                            n_eff.is_finite() && n_eff >= 1.0 - 1e-3 && n_eff <= n as f32 + 1e-3,
                            "reading {i}: N_eff {n_eff}"
                        );
                        prop_assert_eq!(now.updates, prev.updates + 1);
                        prop_assert_eq!(now.resamples, prev.resamples + u32::from(resampled));
                    }
                    Outcome::Skipped => prop_assert_eq!(now.skipped, prev.skipped + 1),
                    Outcome::OdometryJump => {
                        prop_assert_eq!(now.odometry_jumps, prev.odometry_jumps + 1);
                    }
                    Outcome::Initialized => prop_assert_eq!(now.updates, 0),
                }
            }
            Err(SlamError::InvalidOdometry) => {
                prop_assert!(!reported.is_valid(), "reading {i}: valid odometry refused");
                prop_assert_eq!(now.invalid_odometry, prev.invalid_odometry + 1);
                prop_assert!(filter.is_valid());
            }
            // A legal but long drive (a long gap in the stamps allows any step) may leave the
            // map's extent: the documented error, after which the filter stops.
            Err(SlamError::Map(GridError::OutOfBounds { .. })) => {
                prop_assert!(!stopped);
                stopped = true;
            }
            Err(SlamError::Stopped) => {
                prop_assert!(stopped, "reading {i}: Stopped before any error");
                prop_assert_eq!(now, prev, "a stopped filter changes nothing");
            }
            Err(e) => {
                // The arena holds every particle's whole map and the trajectory store one node
                // per particle and reading: neither can run out here.
                return Err(TestCaseError::fail(format!("reading {i}: {e:?}")));
            }
        }
        if !stopped || matches!(result, Err(SlamError::Map(_))) {
            prop_assert_eq!(now.readings, prev.readings + 1);
        }
        let (a, b) = (filter_counters(&prev), filter_counters(&now));
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            prop_assert!(y.is_finite(), "reading {i}: counter {k} is {y}");
            prop_assert!(y >= x, "reading {i}: counter {k} went from {x} to {y}");
        }
        // Every reading so far is accounted for once (until the filter stopped).
        if !stopped {
            let initialized = u64::from(filter.layout().is_some());
            prop_assert_eq!(
                now.readings,
                u64::from(now.invalid_odometry)
                    + initialized
                    + u64::from(now.odometry_jumps)
                    + now.skipped
                    + u64::from(now.updates)
            );
        }
        prop_assert!(now.match_failures_overlap + now.match_failures_too_far <= now.match_failures);
        prev = now;
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: proptest_cases(),
        // An integration test has no source root for regression files; a failure prints the
        // minimal input instead.
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn weights_stay_normalised_under_any_input(
        inputs in prop::collection::vec(reading_input(), 5..=30)
    ) {
        check_any_input(&inputs)?;
    }
}
