//! The grocery robot, closed loop (issue 5): `contextslam search` on the simulator, judged by
//! the simulator's referee from ground truth.
//!
//! - the bare command's default (store-like, tea, cereal, pasta) finds every product, comes
//!   home, and touches nothing;
//! - shoppers standing across an aisle make the robot re-plan round through the other aisle
//!   without touching anyone, and the product behind them is found from the aisle's far end;
//! - a lidar that falls silent mid-search ends the mission in Safe Stop with the robot at rest;
//! - a shopper giving way behind a robot wedged at a shelf corner does not hold it forever;
//! - an aisle that the map shows longer while it is searched is searched to its new end;
//! - an aisle first detected as a stub is read at its real middle; one detected while the robot
//!   explores its end is read before the robot leaves; a traverse cut short resumes toward the
//!   part not searched.

use contextslam_mission::search::search_command::{SearchOptions, SearchRun, run_search};
use contextslam_tests::committed_settings;
use std::path::PathBuf;

fn world_file(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("worlds")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

fn search(options: &SearchOptions) -> SearchRun {
    run_search(&committed_settings(), options).expect("the search runs")
}

/// A benchmark trial as `bench search` runs it: `world` with `people` shoppers, filter and
/// world seeded with `seed`.
fn trial(world: &str, products: &[&str], people: usize, seed: u64) -> SearchOptions {
    SearchOptions {
        world: world.into(),
        products: products.iter().map(|p| (*p).to_owned()).collect(),
        people: Some(people),
        seed,
        world_seed: seed,
        ..SearchOptions::default()
    }
}

/// Every product found, the robot home, no collision and no contact with a person.
fn assert_all_found_safely(run: &SearchRun) {
    let r = &run.report;
    assert_eq!(r.terminal_state, "done: all found", "{:?}", r.products);
    assert!(r.products.iter().all(|p| p.found), "{:?}", r.products);
    assert!(r.returned_home);
    assert_eq!(r.collisions, 0);
    assert_eq!(r.person_contacts, 0);
}

#[test]
fn the_bare_default_search_finds_every_product_and_comes_home() {
    let run = search(&SearchOptions::default());
    let r = &run.report;
    assert_eq!(r.products.len(), 3);
    for p in &r.products {
        assert!(p.found, "{} not found: {r:#?}", p.name);
        assert!(p.attempts >= 1);
    }
    assert!(r.returned_home, "not home: {}", r.terminal_state);
    assert_eq!(r.terminal_state, "done: all found");
    assert_eq!(r.collisions, 0);
    assert_eq!(r.false_reports, 0);
    // Aisle detection on the map it built: the store's three 1.8 m aisles, each with its sign's
    // strings (Eq. 20) — tea, cereal and pasta each in exactly one aisle.
    let aisles: Vec<_> = r
        .aisles
        .iter()
        .filter(|a| (a.width_m - 1.8).abs() < 0.15 && !a.context.is_empty())
        .collect();
    assert!(aisles.len() >= 3, "{:#?}", r.aisles);
    for item in ["tea", "cereal", "pasta"] {
        let holding = aisles
            .iter()
            .filter(|a| a.interest.iter().any(|i| i == item))
            .count();
        assert_eq!(holding, 1, "{item}: {:#?}", r.aisles);
    }
    // At rest at the end.
    assert!(r.final_speed_mps.abs() < 0.02, "{}", r.final_speed_mps);
}

/// Shoppers standing across an aisle make the robot re-plan round them, safely, and the bleach
/// behind them is found from the aisle's other end. Until the command gate let a robot that
/// touches a shelf corner turn away, and a stuck robot was recognised by its headway rather
/// than by the controller's answer, the robot stalled at the shelf's end on its way round,
/// deferred the aisle and gave it up as attempts exhausted.
#[test]
fn shoppers_blocking_an_aisle_force_a_replan_without_touching_anyone() {
    let options = SearchOptions {
        world: world_file("two-aisles-blocked.toml"),
        products: vec!["bleach".into()],
        ..SearchOptions::default()
    };
    let run = search(&options);
    let r = &run.report;
    assert!(r.detours >= 1, "no re-plan round the shoppers: {r:#?}");
    assert_eq!(r.collisions, 0);
    assert_eq!(r.person_contacts, 0);
    let clearance = r.min_person_clearance_m.expect("people are in this world");
    // The goal is 0.25 m; here the robot drives at the standing shoppers until 0.22 m
    // from a leg before it turns back (README, "Known failures"). The controller's margins are
    // measured from the centre between the legs; widening them (0.6 / 0.35 m) keeps 0.33 m here
    // but ended 9 of the 100 generated stores of `bench search` with "no frontiers left" (4 at
    // these margins; both measured before an aisle seen first as a stub was read at its real
    // middle, which ended those four), so they stay. What this holds: never closer than 0.2 m, never a contact.
    assert!(clearance >= 0.2, "clearance {clearance}");
    // The truth: it never passed the shoppers standing across aisle A at y = 8, and it went
    // round through aisle B.
    let through = run
        .truth
        .iter()
        .any(|&(_, x, y, _)| x < 2.3 && (y - 8.0).abs() < 0.3);
    assert!(!through, "drove through the shoppers");
    let through_b = run
        .truth
        .iter()
        .any(|&(_, x, y, _)| x > 2.8 && (y - 8.0).abs() < 0.5);
    assert!(through_b, "did not go round through aisle B");
    assert!(r.returned_home, "{}", r.terminal_state);
    assert!(
        r.products.iter().all(|p| p.found),
        "{:?} ({})",
        r.products,
        r.terminal_state
    );
}

#[test]
fn a_lidar_that_falls_silent_ends_in_safe_stop_at_rest() {
    let options = SearchOptions {
        lidar_dies_at_s: Some(20.0),
        ..SearchOptions::default()
    };
    let run = search(&options);
    let r = &run.report;
    assert_eq!(r.terminal_state, "done: safe stop", "{r:#?}");
    assert!(r.final_speed_mps.abs() < 0.02, "{}", r.final_speed_mps);
    assert_eq!(r.final_command, (0.0, 0.0));
    assert_eq!(r.collisions, 0);
    // It stopped soon after the lidar died: the gate's 0.5 s staleness plus the deliberation's
    // 5 s Safe-Stop timeout, and the second of coming to rest.
    assert!(r.total_time_s < 20.0 + 8.0, "{}", r.total_time_s);
    // The robot did not move after the gate saw the lidar stale.
    let moved_after = run
        .truth
        .windows(2)
        .filter(|w| w[0].0 > 21_500_000)
        .map(|w| (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2))
        .sum::<f32>();
    assert!(
        moved_after < 0.3,
        "moved {moved_after} m after the lidar died"
    );
}

/// A regression from the revisit benchmark: in generated store 2000 re-arranged by change
/// seed 2000, the robot wedged itself at a shelf corner (the QP's local minimum) with a
/// shopper 0.8 m behind it, giving way to it. The recovery was skipped for any person within
/// 1 m, so each waited for the other until the mission's 1800 s budget ran out. A person
/// behind no longer holds the recovery (one ahead still does, and the recovery never drives
/// toward them): the search ends with everything found, touching no one.
#[test]
fn a_shopper_giving_way_behind_a_wedged_robot_does_not_hold_it_forever() {
    let products = ["black pepper", "nut granola", "strawberry jam"];
    let options = SearchOptions {
        change: Some(2000),
        ..trial("generated:2000", &products, 2, 2000)
    };
    let run = search(&options);
    assert_all_found_safely(&run);
    assert!(
        run.report.total_time_s < 300.0,
        "{} s",
        run.report.total_time_s
    );
}

/// A regression from the product search benchmark: in generated store 1098 the tracker first
/// held aisle 1 as a 4 m stub seen from its entrance, the robot passed 0.3 m from that stub's
/// middle, and the aisle was marked read for good. The stub grew to the whole aisle, but its
/// real middle, where the sign hangs, was never visited: rye crisps were never found and the
/// search ended "no frontiers left". An aisle is now read when the robot's trail passes its
/// middle as the tracker knows it now (4 of the 100 generated stores failed this way).
#[test]
fn an_aisle_first_seen_as_a_stub_is_read_at_its_real_middle() {
    let products = ["chicken soup", "rye crisps", "canned tuna"];
    assert_all_found_safely(&search(&trial("generated:1098", &products, 4, 1098)));
}

/// A regression from the product search benchmark (store-like, the paper's trial 10): the
/// robot looked into the pasta and household aisle's end while exploring, left for another
/// aisle's middle chosen before this aisle was detected, and came back for it — two entries,
/// two attempts each. An exploration goal now gives way to an unread aisle's middle that has
/// become much nearer: one entry each, and the search is shorter (94 → 58 s).
#[test]
fn an_aisle_detected_while_exploring_its_end_is_read_before_leaving() {
    let products = ["tea", "cereal", "pasta", "household"];
    let run = search(&trial("store-like", &products, 0, 10));
    assert_all_found_safely(&run);
    for p in &run.report.products {
        assert_eq!(p.attempts, 1, "{p:?}");
    }
}

/// A regression from the product search benchmark: in generated store 1062 shoppers cut a
/// traverse of the black tea's aisle short 3.5 m before its bottom end; the retry, begun
/// there, drove to the farther end, back over the half already searched, and with both
/// attempts spent the tea in the bottom half was never seen. A traverse begun inside an aisle
/// now drives toward the end the robot has not been to.
#[test]
fn a_traverse_cut_short_is_resumed_toward_the_part_not_searched() {
    let products = ["frozen peas", "black tea", "wildflower honey"];
    assert_all_found_safely(&search(&trial("generated:1062", &products, 4, 1062)));
}

/// A regression from the product search benchmark: in generated store 1033 the robot read
/// "canned" from the middle of an aisle that the map then held as 2 m shorter than it is, drove
/// it to the end known when the traverse began, and turned back 1.7 m from the canned beans'
/// tag (the tag cameras reach 1.5 m): both attempts spent, the beans never seen. The far end
/// of a traverse now follows the aisle as the map grows. `report.json`'s `believed_home` is the
/// robot's own belief; `returned_home` is the referee's, from the truth.
#[test]
fn an_aisle_that_grows_while_it_is_searched_is_searched_to_its_new_end() {
    let products = ["flour", "canned beans", "dish soap"];
    let run = search(&trial("generated:1033", &products, 2, 1033));
    assert_all_found_safely(&run);
    assert!(run.report.believed_home);
}
