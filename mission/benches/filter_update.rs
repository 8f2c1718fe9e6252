//! Criterion benchmarks of one whole filter update (`ContextSlam::process` returning
//! `Outcome::Updated`) on real data: the Intel Research Lab log, replayed as `contextslam map`
//! replays it (`log_replay`), with the committed configuration.
//!
//! A filter is warmed up on the first `WARM_UP` laser readings so that its maps and trajectory
//! store are those of a real run; then the readings up to `READINGS` are fed in file order and
//! only the `process` calls that update the filter count as iterations (the readings it skips
//! between two updates, gates not passed, are fed too so the filter follows exactly the path of
//! the replay, but their time is left out). `process` mutates the filter and the filter cannot
//! be cloned (it borrows its buffers), so when the readings run out the warmed-up filter is
//! rebuilt from scratch, untimed (`iter_custom`). The filter is deterministic (seeded), so every
//! rebuild replays the same updates; the benchmark checks that it does.
//!
//! The filter and the buffers it borrows cannot both live in the state the timing closure keeps
//! between calls: a worker thread owns them in its own scopes and runs the updates criterion
//! asks for, while the benchmark's thread waits.
//!
//! Benchmarks:
//! * `filter_update_intel_30_particles_default_gates`: the committed configuration.
//! * `filter_update_intel_30_particles_1m_gates`: GMapping's gates (`--linear-update 1.0
//!   --angular-update 0.5`), like for like with GMapping's per-update cost.
//! * `filter_update_intel_1_particle`: the committed configuration with one particle (the
//!   per-particle cost).

// A benchmark may stop on a setup error (missing log, bad configuration, diverged replay).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use contextslam_core::{ContextSlam, LaserScan, Outcome, Pose2, SlamError};
use contextslam_mission::carmen::CarmenReader;
use contextslam_mission::filter_memory::FilterMemory;
use contextslam_mission::log_replay::{MAX_BEAMS, build_scan, describe};
use contextslam_mission::odometry_sync::OdometrySync;
use contextslam_mission::pose2d::Pose2d;
use contextslam_mission::settings::{Settings, default_config_path};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The Intel Research Lab log (`../shared/data/slam/intel/intel.clf` from the workspace root).
const LOG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/slam/intel/intel.clf"
);
/// Laser readings read from the log.
const READINGS: usize = 1500;
/// Readings the filter is warmed up on before any update is timed.
const WARM_UP: usize = 1000;
/// The `contextslam map` command's default seed.
const SEED: u64 = 1;

/// One laser reading, ready for the filter.
struct Reading {
    line: usize,
    scan: Box<LaserScan<MAX_BEAMS>>,
    odometry: Pose2,
}

fn to_core(p: &Pose2d) -> Pose2 {
    Pose2::new(p.x as f32, p.y as f32, p.theta as f32)
}

/// The first `READINGS` laser readings of the log, with their odometry at their own time.
fn load_readings(settings: &Settings) -> Vec<Reading> {
    assert!(
        Path::new(LOG).is_file(),
        "the filter-update benchmark replays the Intel Research Lab log, which is not at {LOG} \
         (expected at ../shared/data/slam/intel/intel.clf from the workspace root)"
    );
    let reader = CarmenReader::open(Path::new(LOG)).unwrap_or_else(|e| panic!("{e}"));
    let mut scratch = Vec::new();
    let readings: Vec<Reading> = OdometrySync::new(reader, settings.carmen.interpolate_odometry)
        .take(READINGS)
        .map(|r| {
            let rec = r.unwrap_or_else(|e| panic!("{e}"));
            Reading {
                line: rec.line,
                scan: build_scan(&rec, settings, &mut scratch, LOG)
                    .unwrap_or_else(|e| panic!("{e}")),
                odometry: to_core(&rec.odometry),
            }
        })
        .collect();
    assert!(
        readings.len() == READINGS,
        "{LOG}: only {} laser readings, the benchmark needs {READINGS}",
        readings.len()
    );
    readings
}

/// A new filter over `memory`, started at the first reading's odometry (as the replay does).
fn new_filter<'a>(
    settings: &Settings,
    memory: &'a mut FilterMemory,
    first: &Reading,
) -> ContextSlam<'a> {
    ContextSlam::new(settings.slam, memory.buffers(), first.odometry, SEED)
        .unwrap_or_else(|e| panic!("cannot start the filter: {}", describe(&e)))
}

/// What the worker did, for the report.
#[derive(Default)]
struct Summary {
    /// Readings after the warm-up that update the filter (each pass times these), counted on
    /// the first pass.
    updates_per_pass: usize,
    /// Passes begun (the warmed-up filter was built this many times).
    passes: usize,
    /// Passes that reached the last reading.
    full_passes: usize,
    /// Updates timed, in all.
    timed: u64,
    /// Their total time.
    timed_time: Duration,
}

/// Runs the timed updates criterion asks for (a count of updates per request on `requests`,
/// answered with the time they took on `results`): feeds the readings in order, times every
/// `process` call after the warm-up and counts those that update the filter, and rebuilds the
/// warmed-up filter, untimed, whenever the readings run out. Sends the warm-up's description
/// on `ready` before it waits for the first request (so that criterion's own warm-up does not
/// include the first build); returns when the requests stop.
fn worker(
    settings: &Settings,
    readings: &[Reading],
    ready: &mpsc::Sender<String>,
    requests: &mpsc::Receiver<u64>,
    results: &mpsc::Sender<Duration>,
) -> Summary {
    let mut summary = Summary::default();
    // The outcome of every reading on the first pass: the later passes must repeat them.
    let mut outcomes: Vec<Result<Outcome, SlamError>> = Vec::with_capacity(readings.len());
    let mut wanted = 0u64;
    let mut answer = false;
    let mut elapsed = Duration::ZERO;
    loop {
        summary.passes += 1;
        let first_pass = summary.passes == 1;
        let t0 = Instant::now();
        let mut memory = FilterMemory::for_config(&settings.slam).expect("configuration");
        let mut filter = new_filter(settings, &mut memory, &readings[0]);
        for (i, r) in readings.iter().enumerate() {
            if i >= WARM_UP {
                if first_pass && i == WARM_UP {
                    let (tiles, _) = filter.tiles_in_use();
                    let message = format!(
                        "{} particles, gates {} m / {} rad: warmed up on {WARM_UP} readings \
                         ({} updates, {tiles} map tiles in use) in {:.2} s; timing the updates \
                         of readings {WARM_UP}..{READINGS} (log lines {}..={})",
                        settings.slam.particles,
                        settings.slam.update.linear_m,
                        settings.slam.update.angular_rad,
                        filter.stats().updates,
                        t0.elapsed().as_secs_f64(),
                        readings[WARM_UP].line,
                        readings[READINGS - 1].line,
                    );
                    if ready.send(message).is_err() {
                        return summary;
                    }
                }
                while wanted == 0 {
                    if answer && results.send(elapsed).is_err() {
                        return summary;
                    }
                    elapsed = Duration::ZERO;
                    let Ok(n) = requests.recv() else {
                        return summary;
                    };
                    wanted = n;
                    answer = true;
                }
            }
            let t = Instant::now();
            let out = filter.process(black_box(&*r.scan), black_box(r.odometry), &[]);
            let dt = t.elapsed();
            let out = black_box(out);
            if let Err(e) = out
                && e != SlamError::InvalidOdometry
            {
                panic!("{LOG}:{}: the filter stopped: {}", r.line, describe(&e));
            }
            if i >= WARM_UP && matches!(out, Ok(Outcome::Updated { .. })) {
                elapsed += dt;
                wanted -= 1;
                summary.timed += 1;
                summary.timed_time += dt;
                if first_pass {
                    summary.updates_per_pass += 1;
                }
            }
            if first_pass {
                outcomes.push(out);
            } else {
                assert!(
                    out == outcomes[i],
                    "{LOG}:{}: the rebuilt filter diverged from the first pass: {out:?}, not {:?}",
                    r.line,
                    outcomes[i]
                );
            }
        }
        assert!(
            summary.updates_per_pass > 0,
            "no reading after the warm-up updates the filter: nothing to time"
        );
        summary.full_passes += 1;
    }
}

/// Benchmarks one configuration.
fn bench_case(c: &mut Criterion, name: &str, settings: &Settings, readings: &[Reading]) {
    settings
        .slam
        .validate()
        .expect("configuration after overrides");
    let (ready_tx, ready_rx) = mpsc::channel::<String>();
    let (request_tx, request_rx) = mpsc::channel::<u64>();
    let (result_tx, result_rx) = mpsc::channel::<Duration>();
    let summary = std::thread::scope(|s| {
        let worker =
            s.spawn(move || worker(settings, readings, &ready_tx, &request_rx, &result_tx));
        let warm_up = ready_rx.recv().expect("the update worker stopped");
        eprintln!("{name}: {warm_up}");
        c.bench_function(name, |b| {
            b.iter_custom(|iters| {
                request_tx.send(iters).expect("the update worker stopped");
                result_rx.recv().expect("the update worker stopped")
            });
        });
        // Hang up: the worker returns.
        drop(request_tx);
        worker.join().expect("the update worker panicked")
    });
    let per_pass = if summary.full_passes > 0 {
        format!("{} updates per pass", summary.updates_per_pass)
    } else {
        "the first pass was not finished".to_string()
    };
    eprintln!(
        "{name}: {per_pass}; {} updates timed (criterion's warm-up included) in {} passes \
         ({} rebuilds), mean {:.3} ms\n",
        summary.timed,
        summary.passes,
        summary.passes - 1,
        1e3 * summary.timed_time.as_secs_f64() / summary.timed.max(1) as f64,
    );
}

fn bench_filter_update(c: &mut Criterion) {
    let settings = Settings::load(&default_config_path()).unwrap_or_else(|e| panic!("{e}"));
    let readings = load_readings(&settings);

    let mut thirty = settings;
    thirty.slam.particles = 30;
    bench_case(
        c,
        "filter_update_intel_30_particles_default_gates",
        &thirty,
        &readings,
    );

    let mut gates = thirty;
    gates.slam.update.linear_m = 1.0;
    gates.slam.update.angular_rad = 0.5;
    bench_case(
        c,
        "filter_update_intel_30_particles_1m_gates",
        &gates,
        &readings,
    );

    let mut one = settings;
    one.slam.particles = 1;
    bench_case(c, "filter_update_intel_1_particle", &one, &readings);
}

criterion_group! {
    name = benches;
    // An update takes milliseconds: 20 samples keep the iteration counts of criterion's linear
    // sampling (d, 2d, …, 20d) within the measurement time. The command line still overrides.
    config = Criterion::default().sample_size(20);
    targets = bench_filter_update
}
criterion_main!(benches);
