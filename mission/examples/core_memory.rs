//! The core's static memory for the default capacities: what a reviewer asks before the core
//! goes on a controller. The core allocates nothing, so every byte it uses is either a value
//! the caller holds (the state machine, the gate, the trackers, the scratch areas) or a buffer
//! the caller provides (the filter's, sized exactly by `SlamConfig::buffer_sizes`).
//!
//! Run: `cargo run --release -p contextslam-mission --example core_memory`
//! (reads `config/contextslam.toml`, the committed configuration).

use contextslam_core::action_deliberation::{Deliberation, MAX_AISLES};
use contextslam_core::aisle_detection::{AisleScratch, AisleTracker};
use contextslam_core::command_gate::CommandGate;
use contextslam_core::frontier_detection::Blacklist;
use contextslam_core::laser_scan::LaserScan;
use contextslam_core::leg_detector::ClusterSet;
use contextslam_mission::filter_memory::FilterMemory;
use contextslam_mission::filter_worker::MAX_BEAMS;
use contextslam_mission::search::mission_loop::BLACKLIST;
use contextslam_mission::settings::Settings;
use std::mem::size_of;
use std::path::Path;
use std::process::ExitCode;

fn main() -> ExitCode {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/contextslam.toml");
    let settings = match Settings::load(&path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("core_memory: {e}");
            return ExitCode::FAILURE;
        }
    };
    let config = &settings.slam;
    let memory = match FilterMemory::for_config(config) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("core_memory: {}: {e:?}", path.display());
            return ExitCode::FAILURE;
        }
    };
    let sizes = match config.buffer_sizes() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("core_memory: {}: {e:?}", path.display());
            return ExitCode::FAILURE;
        }
    };
    println!("# core memory for the committed configuration (config/contextslam.toml)");
    println!();
    println!("| item | bytes |");
    println!("| --- | ---: |");
    println!(
        "| filter buffers, {} particles ({} slots), {} tiles, {} landmarks, {} trajectory nodes, {} beams | {} |",
        config.particles,
        sizes.particle_slots,
        sizes.tiles,
        sizes.landmarks,
        sizes.trajectory_nodes,
        sizes.beams,
        memory.reserved_bytes()
    );
    let rows: [(&str, usize); 7] = [
        ("`Deliberation` (state machine)", size_of::<Deliberation>()),
        ("`CommandGate`", size_of::<CommandGate>()),
        (
            "`LaserScan<1081>` (one scan, per-beam weights)",
            size_of::<LaserScan<MAX_BEAMS>>(),
        ),
        ("`ClusterSet` (leg clusters)", size_of::<ClusterSet>()),
        ("`AisleTracker<32>`", size_of::<AisleTracker<MAX_AISLES>>()),
        ("`AisleScratch` (default)", size_of::<AisleScratch>()),
        (
            "`Blacklist<64>` (frontier blacklist)",
            size_of::<Blacklist<BLACKLIST>>(),
        ),
    ];
    for (name, bytes) in rows {
        println!("| {name} | {bytes} |");
    }
    ExitCode::SUCCESS
}
