//! Simulation speed: a 19.6 × 29.5 m world (~320 segments, 45 circling people, 30 strings),
//! a 360-beam lidar at 10 Hz, cameras at 5 Hz, odometry at 50 Hz, physics at 100 Hz, for 600
//! simulated seconds with a simple wander pattern. Prints the real-time factor (SLAM
//! excluded).
//!
//! `cargo run --release -p contextslam-sim --example sim_speed [-- SIM_SECONDS]`

use contextslam_core::laser_scan::BeamReading;
use contextslam_hal::{DifferentialBase, Lidar, TagCamera, TagSighting, TextCamera, TextSighting};
use contextslam_sim::sim::{Sim, SimConfig, benchmark_world, wander_command};
use std::time::Instant;

fn main() {
    let seconds: i64 = match std::env::args().nth(1).map(|s| s.parse::<i64>()) {
        None => 600,
        Some(Ok(s)) if s > 0 => s,
        Some(_) => {
            eprintln!("usage: sim_speed [SIM_SECONDS > 0]");
            std::process::exit(2);
        }
    };
    let world = benchmark_world(1);
    let config = SimConfig::default();
    let mut sim = match Sim::new(&world, config, 42) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("cannot build the simulator: {e}");
            std::process::exit(1);
        }
    };
    println!(
        "world: {} segments, {} people, {} strings",
        sim.scene().segment_count(),
        sim.people().len(),
        sim.text_targets().len()
    );
    let geometry = sim.geometry();
    let mut readings = vec![BeamReading::NoReturn; config.lidar.beams];
    let mut texts = vec![TextSighting::default(); 64];
    let mut tags = vec![
        TagSighting {
            id: 0,
            measurement: TextSighting::default().measurement,
            stamp: contextslam_core::time::Timestamp(0),
        };
        16
    ];
    let (mut scans, mut sightings) = (0u64, 0u64);
    let steps = seconds * 1_000_000 / config.physics_dt_us;
    let t0 = Instant::now();
    for _ in 0..steps {
        sim.step();
        if let Ok(Some(h)) = sim.poll_scan(&mut readings) {
            scans += 1;
            let cmd = wander_command(&geometry, readings.get(..h.beams).unwrap_or(&[]), 0.4);
            let _ = sim.send_velocity(cmd);
        }
        if let Ok(p) = sim.poll_texts(&mut texts) {
            sightings += p.written as u64;
        }
        let _ = sim.poll_tags(&mut tags);
        let _ = sim.poll_odometry();
    }
    let wall = t0.elapsed().as_secs_f64();
    let stats = sim.stats();
    println!(
        "simulated {seconds} s in {wall:.3} s: real-time factor {:.0}x \
         ({scans} scans, {sightings} text sightings, {} collisions)",
        seconds as f64 / wall,
        stats.collisions
    );
}
