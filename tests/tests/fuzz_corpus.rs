//! Replays the committed fuzz corpora (`fuzz/corpus/<target>/`) through the same bodies the
//! fuzz targets run (`contextslam_tests::fuzz_bodies`), so every input the fuzzer kept — seeds
//! from real logs and worlds, and the inputs that reached new code — is checked by `cargo test`
//! without a fuzzer. A missing or empty corpus folder fails: a renamed target must not silently
//! replay nothing.

// A test may index and panic: a failing test is supposed to stop.
#![allow(clippy::indexing_slicing, clippy::panic, clippy::expect_used)]

use contextslam_tests::fuzz_bodies::{self, TARGETS};
use std::path::PathBuf;

/// Runs `body` on every file of `fuzz/corpus/<target>/`, naming the file that fails.
fn replay(target: &str, body: fn(&[u8])) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("corpus folder {} for target `{target}`: {e}", dir.display()))
        .map(|entry| entry.expect("a directory entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(
        !files.is_empty(),
        "corpus folder {} of target `{target}` is empty",
        dir.display()
    );
    for file in &files {
        let data = std::fs::read(file).expect("a corpus file reads");
        let run = std::panic::catch_unwind(|| body(&data));
        assert!(
            run.is_ok(),
            "fuzz target `{target}` fails on {} (replay it with `cd fuzz && cargo fuzz run {target} {}`)",
            file.display(),
            file.display()
        );
    }
}

/// The target list has one `replay_*` test per entry below: this keeps the two in step.
#[test]
fn every_target_has_a_replay_test() {
    let names: Vec<&str> = TARGETS.iter().map(|(n, _)| *n).collect();
    let tested = [
        "carmen_reader",
        "world_file",
        "relations",
        "tum",
        "settings",
        "sim_config",
        "filter_update",
        "leg_detector",
        "deliberation",
        "command_gate",
    ];
    assert_eq!(names, tested);
    // And one fuzz target file per entry, so `cargo fuzz run <name>` exists.
    for name in names {
        let target = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../fuzz/fuzz_targets")
            .join(format!("{name}.rs"));
        let text = std::fs::read_to_string(&target)
            .unwrap_or_else(|e| panic!("fuzz target {}: {e}", target.display()));
        assert!(
            text.contains(&format!("fuzz_bodies::{name}(data)")),
            "{} does not run the body `{name}`",
            target.display()
        );
    }
}

#[test]
fn replay_carmen_reader() {
    replay("carmen_reader", fuzz_bodies::carmen_reader);
}

#[test]
fn replay_world_file() {
    replay("world_file", fuzz_bodies::world_file);
}

#[test]
fn replay_relations() {
    replay("relations", fuzz_bodies::relations);
}

#[test]
fn replay_tum() {
    replay("tum", fuzz_bodies::tum);
}

#[test]
fn replay_settings() {
    replay("settings", fuzz_bodies::settings);
}

#[test]
fn replay_sim_config() {
    replay("sim_config", fuzz_bodies::sim_config);
}

#[test]
fn replay_filter_update() {
    replay("filter_update", fuzz_bodies::filter_update);
}

#[test]
fn replay_leg_detector() {
    replay("leg_detector", fuzz_bodies::leg_detector);
}

#[test]
fn replay_deliberation() {
    replay("deliberation", fuzz_bodies::deliberation);
}

#[test]
fn replay_command_gate() {
    replay("command_gate", fuzz_bodies::command_gate);
}
