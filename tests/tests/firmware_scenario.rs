//! The firmware's scenario (`firmware/scenario`, `contextslam-scenario`) on the host.
//!
//! The same code runs on a Cortex-M4F under QEMU (`firmware/m4f`, run by
//! `scripts/firmware-check`). Here it runs on x86-64, and:
//!
//! * its behaviour is checked on its own: the filter keeps its invariants and localises, Eq. 11
//!   keeps repeated strings apart, both missions reach their terminal states through the
//!   expected commands with the variant decreasing, and the gate never lets a command through
//!   that breaks its limits;
//! * it is deterministic, and its checksums follow what it computes;
//! * when `CONTEXTSLAM_FIRMWARE_OUTPUT` names a file holding the firmware's output, the host's
//!   checksums (each phase's, and the total) and summary lines must equal the target's, bit
//!   for bit: `libm` must give the same `f32` on both.

// A test may unwrap, index, do plain arithmetic and panic: a failing test is supposed to stop.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::panic
)]

use contextslam_core::action_deliberation::{Command, Outcome, State};
use contextslam_core::command_gate::{GateLimits, GateOutput, GateReasons, Twist};
use contextslam_scenario::text::{LINE_CAPACITY, Line, ParseError, Sink, parse_checksums};
use contextslam_scenario::world::{self, READINGS, SIGNS};
use contextslam_scenario::{
    MAP_TILES, NoMeter, PARTICLES, Report, SEEDS, ScenarioMemory, Seeds, TRAJECTORY_NODES, gate,
    run, run_seeded, slam_config,
};
use contextslam_tests::committed_settings;

/// The environment variable naming the firmware's saved output.
const FIRMWARE_OUTPUT: &str = "CONTEXTSLAM_FIRMWARE_OUTPUT";

struct Lines(Vec<u8>);

impl Sink for Lines {
    fn write_line(&mut self, line: &[u8]) {
        self.0.extend_from_slice(line);
    }
}

fn rendered(report: &Report) -> String {
    let mut out = Lines(Vec::new());
    report.render(&mut out);
    String::from_utf8(out.0).unwrap()
}

fn run_host(seeds: Seeds) -> Report {
    // 119 KB: on the heap, as the firmware has it in a static.
    let mut memory = Box::new(ScenarioMemory::new());
    run_seeded(&mut memory, &mut NoMeter, seeds).unwrap()
}

fn distance(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

// ---------------------------------------------------------------------------------------------
// The scenario's own behaviour
// ---------------------------------------------------------------------------------------------

/// The filter's configuration is the committed one with only the microcontroller's capacities
/// changed: the firmware runs the real filter, not a tuned one.
#[test]
fn the_filter_configuration_is_the_committed_one_shrunk() {
    let mut expected = committed_settings().slam;
    expected.particles = PARTICLES;
    expected.grid.resolution_m = 0.1;
    expected.grid.width_m = 8.0;
    expected.grid.height_m = 8.0;
    expected.capacity.map_tiles = MAP_TILES as u32;
    expected.capacity.trajectory_nodes = TRAJECTORY_NODES as u32;
    expected.capacity.landmarks_per_particle = contextslam_scenario::LANDMARKS_PER_PARTICLE;
    expected.capacity.texts = contextslam_scenario::TEXTS;
    expected.capacity.beams = world::BEAMS as u16;
    assert_eq!(slam_config(), expected);
}

/// Landmark means within this of their sign (m): 2.5 σ of a 5 cm range noise, after ~25 fused
/// observations and a pose error of a few centimetres.
const LANDMARK_TOLERANCE_M: f32 = 0.12;
/// The best particle's position error stays under this after every update (m); measured
/// 0.040 m (odometry alone is 3 % long over the 2.8 m driven, 0.08 m, plus its noise).
const MAX_POSITION_ERROR_M: f32 = 0.08;

#[test]
fn the_filter_keeps_its_invariants_localises_and_keeps_repeated_strings_apart() {
    let r = run_host(SEEDS);
    let f = &r.filter;
    let text = rendered(&r);
    println!("{text}");
    // No line of the output was cut (a cut line ends in `~`).
    for line in text.lines() {
        assert!(
            line.len() < LINE_CAPACITY - 1 && !line.ends_with('~'),
            "{line}"
        );
    }
    assert_eq!(f.readings as usize, READINGS);
    // 24 steps of 5 cm (12 updates at the 10 cm gate), 12 arc steps of 7.5° (each past the
    // 0.05 rad gate), 16 steps of 5 cm (8 updates); the odometry's 3 % excess moves the
    // linear gates by a step at most.
    assert!(
        (30..=33).contains(&f.updates),
        "{} updates; the script makes 32 ± 1",
        f.updates
    );
    assert_eq!(f.invalid_after_update, 0, "ContextSlam::is_valid failed");
    assert_eq!(f.stats.updates, f.updates);
    assert_eq!(f.text_dropped, 0);
    assert_eq!(f.stats.text_invalid, 0);
    assert_eq!(
        f.stats.match_failures, 0,
        "the room is fully seen: no fall-back"
    );
    assert!(f.stats.resamples >= 1, "the weights never degenerated");
    assert!(
        f.max_error_m < MAX_POSITION_ERROR_M,
        "position error {} m (final {} m)",
        f.max_error_m,
        f.final_error_m
    );
    // Better than the odometry alone (measured: 0.034 m against 0.088 m).
    assert!(
        f.final_error_m < 0.6 * f.dead_reckoning_error_m,
        "final error {} m, dead reckoning {} m",
        f.final_error_m,
        f.dead_reckoning_error_m
    );
    assert!(f.tiles.1 as usize <= MAP_TILES && f.trajectory_nodes.1 as usize <= TRAJECTORY_NODES);
    // The true drive ends at (1.7, 1.3) facing +y.
    assert!(distance([f.true_final_pose.x, f.true_final_pose.y], [1.7, 1.3]) < 1e-3);
    // Eq. (11): one landmark per sign, the two "TEA" signs (1.6 m apart) as two landmarks.
    let lms = f.landmarks();
    assert_eq!(lms.len(), SIGNS.len(), "{lms:?}");
    for sign in &SIGNS {
        let near: Vec<_> = lms
            .iter()
            .filter(|l| l.text == sign.text && distance(l.mean, sign.at) < LANDMARK_TOLERANCE_M)
            .collect();
        assert_eq!(near.len(), 1, "sign {sign:?}: landmarks {lms:?}");
        assert!(near[0].observations >= 10, "{:?}", near[0]);
    }
}

#[test]
fn both_missions_end_through_the_expected_commands_with_the_variant_decreasing() {
    let r = run_host(SEEDS);
    let [a, b] = r.missions;
    use Command::*;
    assert_eq!(
        a.issued(),
        [
            ExploreFrontier,
            GoToAisleEntrance { aisle: 2 },
            TraverseAisle { aisle: 2 },
            // Tea found: aisle 2 holds nothing else.
            ExploreFrontier,
            // Sensors stale, then fresh: the frontier goal is re-issued.
            Stop,
            ExploreFrontier,
            RecoverLocalization,
            ExploreFrontier,
            // Aisle 5 (nearer) blocked: deferred; the adjacent aisle 3 instead.
            GoToAisleEntrance { aisle: 5 },
            GoToAisleEntrance { aisle: 3 },
            TraverseAisle { aisle: 3 },
            // Cereal found; aisle 5 still deferred: explore, then hold until it may be retried.
            ExploreFrontier,
            Hold,
            GoToAisleEntrance { aisle: 5 },
            TraverseAisle { aisle: 5 },
            // Its far end reached without pasta: the second of n = 2 passes.
            TraverseAisle { aisle: 5 },
            GoHome,
            Stop,
        ]
        .as_slice()
    );
    assert_eq!(
        a.final_state,
        State::Done {
            outcome: Outcome::AllFound,
            returned_home: true
        }
    );
    assert_eq!(a.resumes, 2);
    assert_eq!(
        b.issued(),
        [
            ExploreFrontier,
            // The goal timed out, then failed.
            ExploreFrontier,
            ExploreFrontier,
            GoToAisleEntrance { aisle: 1 },
            ExploreFrontier,
            // Fifth goal reached: the goal budget is spent.
            GoHome,
            GoHome,
            // The time to get home ran out.
            Stop,
        ]
        .as_slice()
    );
    assert_eq!(
        b.final_state,
        State::Done {
            outcome: Outcome::BudgetExhausted,
            returned_home: false
        }
    );
    for m in [a, b] {
        assert_eq!(m.violations, 0, "{m:?}");
        assert!(m.changes <= m.initial_bound);
        // Every issued command after the first is a change.
        assert_eq!(m.changes + 1, m.command_count);
    }
}

#[test]
fn the_gate_never_lets_a_command_through_that_breaks_its_limits() {
    let r = run_host(SEEDS);
    let g = &r.gate;
    let l = GateLimits::default();
    assert_eq!(g.steps as usize, gate::GATE_STEPS);
    assert_eq!(g.violations, 0, "{g:?}");
    // Every reason is tripped by the script: each at least once.
    for (reason, count) in gate::REASONS.iter().zip(g.reason_counts) {
        assert!(count > 0, "{reason:?} never set");
    }
    // Stops: lidar stale / missing / absent (3), NaN and ∞ requests (2), the person ahead (3)
    // and the return inside the footprint (1), odometry absent (1), the clock backwards (1).
    assert_eq!(g.stops, 11);
    // The ramp reaches the speed limit and never passes it.
    assert_eq!(g.max_abs_linear, l.max_linear_mps);
    assert!(g.max_abs_angular <= l.max_angular_rps);
    // Reversing with a person ahead is allowed (the stop zone is in front), at most the reverse
    // limit, ramped.
    assert!(
        g.outputs
            .iter()
            .any(|o| o.twist.linear_mps < 0.0 && o.twist.linear_mps >= -l.max_reverse_mps)
    );
}

/// The invariant check the gate phase counts violations with does catch them.
#[test]
fn the_gate_check_rejects_outputs_that_break_the_invariant() {
    let l = GateLimits::default();
    let out = |linear, angular, reasons| GateOutput {
        twist: Twist {
            linear_mps: linear,
            angular_rps: angular,
        },
        reasons,
    };
    let prev = Twist::ZERO;
    let dt = Some(50_000);
    // 0.6 m/s² over 50 ms: 0.03 m/s.
    assert!(gate::check(
        &l,
        prev,
        dt,
        &out(0.03, 0.0, GateReasons::NONE)
    ));
    assert!(!gate::check(
        &l,
        prev,
        dt,
        &out(0.04, 0.0, GateReasons::NONE)
    ));
    assert!(!gate::check(
        &l,
        prev,
        None,
        &out(0.03, 0.0, GateReasons::NONE)
    ));
    assert!(!gate::check(
        &l,
        Twist {
            linear_mps: 0.4,
            angular_rps: 0.0
        },
        dt,
        &out(0.41, 0.0, GateReasons::NONE)
    ));
    assert!(!gate::check(
        &l,
        prev,
        dt,
        &out(f32::NAN, 0.0, GateReasons::NONE)
    ));
    assert!(!gate::check(
        &l,
        prev,
        dt,
        &out(0.0, 0.2, GateReasons::OBSTACLE)
    ));
    assert!(gate::check(
        &l,
        prev,
        dt,
        &out(0.0, 0.0, GateReasons::OBSTACLE)
    ));
    // A late call: dt is capped at the odometry timeout (0.2 s: 0.12 m/s).
    assert!(gate::check(
        &l,
        prev,
        Some(5_000_000),
        &out(0.12, 0.0, GateReasons::NONE)
    ));
    assert!(!gate::check(
        &l,
        prev,
        Some(5_000_000),
        &out(0.13, 0.0, GateReasons::NONE)
    ));
}

/// The firmware's number formatting (no `core::fmt` on the target) writes what `format!` does.
#[test]
fn the_line_writer_formats_numbers_as_std_does() {
    let line = |l: Line| {
        let mut out = Lines(Vec::new());
        l.emit(&mut out);
        String::from_utf8(out.0).unwrap()
    };
    for v in [0u64, 7, 10, 99, 1_000_000, u64::MAX] {
        assert_eq!(line(Line::new().str("d").dec(v)), format!("d {v}\n"));
        assert_eq!(line(Line::new().str("h").hex64(v)), format!("h {v:016x}\n"));
    }
    for v in [0i64, -1, 42, i64::MIN, i64::MAX] {
        assert_eq!(line(Line::new().str("s").signed(v)), format!("s {v}\n"));
    }
    assert_eq!(
        line(Line::new().str("x").hex32(0x00f0_0000)),
        "x 0x00f00000\n"
    );
    for v in [0.0f32, 1.5, -0.25, 2.61803, 1234.5678, -0.00004, 0.99996] {
        assert_eq!(
            line(Line::new().str("f").fixed(v, 4)),
            format!("f {:.4}\n", f64::from(v)),
            "{v}"
        );
    }
    assert_eq!(line(Line::new().str("n").fixed(f32::NAN, 2)), "n nan\n");
    assert_eq!(
        line(Line::new().str("n").fixed(f32::NEG_INFINITY, 2)),
        "n -inf\n"
    );
    // Too long: cut, marked, still one line.
    let long = line(Line::new().str(&"a".repeat(LINE_CAPACITY * 2)));
    assert_eq!(long.len(), LINE_CAPACITY);
    assert!(long.ends_with("~\n"));
}

// ---------------------------------------------------------------------------------------------
// Determinism, and checksums that follow the computation
// ---------------------------------------------------------------------------------------------

#[test]
fn the_scenario_is_deterministic_and_its_checksums_follow_the_computation() {
    let first = run_host(SEEDS);
    // A fresh memory, and one reused after a run (as a second run on the target would).
    let second = run_host(SEEDS);
    let mut reused = Box::new(ScenarioMemory::new());
    run(&mut reused, &mut NoMeter).unwrap();
    let third = run(&mut reused, &mut NoMeter).unwrap();
    assert_eq!(first, second);
    assert_eq!(first, third);

    // Another filter seed: the same inputs, missions and gate; another filter and map.
    let other_filter = run_host(Seeds {
        filter: SEEDS.filter + 1,
        ..SEEDS
    });
    let (c, o) = (first.checksums, other_filter.checksums);
    assert_eq!(
        (c.inputs, c.deliberation, c.gate),
        (o.inputs, o.deliberation, o.gate)
    );
    assert_ne!(c.filter, o.filter);
    assert_ne!(c.map, o.map);
    assert_ne!(c.total, o.total);

    // Other noise: other inputs.
    let other_data = run_host(Seeds {
        data: SEEDS.data + 1,
        ..SEEDS
    });
    assert_ne!(first.checksums.inputs, other_data.checksums.inputs);
}

// ---------------------------------------------------------------------------------------------
// The host against the firmware
// ---------------------------------------------------------------------------------------------

/// The host's output parses back to its checksums, and a missing, repeated or malformed line
/// is an error, not a default; then, with `CONTEXTSLAM_FIRMWARE_OUTPUT` set, the target's output
/// must hold exactly the host's checksums and summary lines: it computed what the host did.
#[test]
fn the_firmware_computed_exactly_what_the_host_computes() {
    let host = run_host(SEEDS);
    let text = rendered(&host);
    assert_eq!(parse_checksums(&text), Ok(host.checksums));
    let without_gate: String = text
        .lines()
        .filter(|l| !l.starts_with("phase gate"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        parse_checksums(&without_gate),
        Err(ParseError::Missing("gate"))
    );
    let twice = format!("{text}checksum 0000000000000000\n");
    assert_eq!(
        parse_checksums(&twice),
        Err(ParseError::Duplicate("checksum"))
    );
    let long = text.replacen("phase map ", "phase map 0", 1);
    assert_eq!(parse_checksums(&long), Err(ParseError::BadHex("map")));
    assert_eq!(parse_checksums(""), Err(ParseError::Missing("inputs")));

    let Ok(path) = std::env::var(FIRMWARE_OUTPUT) else {
        println!(
            "{FIRMWARE_OUTPUT} is not set: no firmware output to compare with \
             (scripts/firmware-check sets it)"
        );
        return;
    };
    let target = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{FIRMWARE_OUTPUT}={path}: cannot read: {e}"));
    let theirs = parse_checksums(&target)
        .unwrap_or_else(|e| panic!("{path}: not the firmware's output: {e:?}\n{target}"));
    let ours = host.checksums;
    let differing: Vec<String> = contextslam_scenario::Checksums::PHASE_NAMES
        .iter()
        .zip(ours.phases().iter().zip(theirs.phases()))
        .filter(|(_, (a, b))| **a != *b)
        .map(|(name, (a, b))| format!("phase {name}: host {a:016x}, target {b:016x}"))
        .collect();
    assert!(
        differing.is_empty() && ours.total == theirs.total,
        "the Cortex-M4F computed differently from the host:\n{}",
        differing.join("\n")
    );
    // The summaries (fixed-point figures, outcomes, counts) agree line for line, in order.
    let mut target_lines = target.lines();
    for line in text.lines() {
        assert!(
            target_lines.any(|t| t == line),
            "host line not in the firmware's output (in order): {line}\n--- firmware:\n{target}"
        );
    }
    assert!(
        target.lines().any(|l| l == "done ok"),
        "the firmware did not finish cleanly:\n{target}"
    );
    println!("host and Cortex-M4F agree: checksum {:016x}", ours.total);
}
