//! Global relocalization in a saved context map (issue 8), in the store of identical aisles
//! (`sim_min/worlds/identical-aisles.toml`).
//!
//! Two maps of the store: the one a blind search made (the robot's own SLAM map and the text
//! landmarks it read, with the filter's errors: about 20 s of wall time, so it is built once for
//! all tests), and one surveyed from the world's geometry ([`surveyed_map`]: exactly symmetric,
//! so the ambiguity without text is the store's and not a map error's). The trials are the
//! simulator's: noisy lidar, noisy odometry, the §5.1 text camera.
//!
//! - with text, ≥ 95 % of seeded random starts are relocalized (accepted and within 0.3 m and
//!   0.1 rad), each within 30 s of simulated time, and no wrong answer is accepted;
//! - the same trials without text are ambiguous: the laser cannot tell an aisle from its
//!   half-turn image, so answers are not accepted (and about half are wrong);
//! - bad input is refused with typed errors, never a panic (a property test over random input);
//! - the same input gives bit-identical output.

// The trials run the simulator: a robot build (`--no-default-features`) has none.
#![cfg(feature = "sim")]

use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::geometry::Pose2;
use contextslam_mission::context_map_file::{DenseGrid, SavedLandmark, SavedMap};
use contextslam_mission::search::relocalization::{
    Relocalization, RelocalizationError, RelocalizationParams, ScanSample, TextSample, TurnOptions,
    relocalize,
};
use contextslam_mission::search::relocalization_trials::{
    RelocalizationTrial, TrialOptions, TrialSummary, run_relocalization_trials,
    run_relocalization_trials_with, surveyed_map,
};
use contextslam_mission::search::search_command::{SearchOptions, run_search};
use contextslam_mission::settings::{Settings, default_config_path};
use contextslam_mission::sim_run::load_sim_config;
use contextslam_sim::world::World;
use proptest::prelude::*;
use std::path::PathBuf;
use std::sync::OnceLock;

const TRIALS: usize = 20;
const SEED: u64 = 8;

fn settings() -> Settings {
    Settings::load(&default_config_path()).expect("the committed configuration loads")
}

fn world() -> World {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../sim_min/worlds/identical-aisles.toml");
    World::load(&path).expect("identical-aisles.toml loads and validates")
}

/// The store, and its two maps (the blind search's, the surveyed one), built once for all tests.
struct Fixture {
    world: World,
    searched: SavedMap,
    surveyed: SavedMap,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let s = settings();
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../sim_min/worlds/identical-aisles.toml");
        // Every aisle's categories on the list, so the search maps all four aisles and reads
        // every sign.
        let options = SearchOptions {
            world: path.to_string_lossy().into_owned(),
            products: [
                "tea",
                "coffee",
                "cereal",
                "oatmeal",
                "pasta",
                "rice",
                "household",
                "cleaning",
            ]
            .iter()
            .map(|p| (*p).to_owned())
            .collect(),
            ..SearchOptions::default()
        };
        let t0 = std::time::Instant::now();
        let run = run_search(&s, &options).expect("the blind search runs");
        println!(
            "blind search: {:.0} s simulated, {:.1} s wall, {} landmarks, {}",
            run.report.total_time_s,
            t0.elapsed().as_secs_f64(),
            run.updated_map.landmarks.len(),
            run.report.terminal_state
        );
        assert_eq!(run.report.terminal_state, "done: all found");
        let world = world();
        let surveyed = surveyed_map(&s, &world).expect("the surveyed map builds");
        Fixture {
            world,
            searched: run.updated_map,
            surveyed,
        }
    })
}

fn print_summary(label: &str, trials: &[RelocalizationTrial]) -> TrialSummary {
    let s = TrialSummary::of(trials);
    println!(
        "{label}: {} trials, success {:.0} %, accepted {:.0} %, correct {:.0} %, false accepts {}, \
         time mean {:.1} s max {:.1} s, compute mean {:.0} ms max {:.0} ms",
        s.trials,
        100.0 * s.success_rate,
        100.0 * s.accepted_rate,
        100.0 * s.correct_rate,
        s.false_accepts,
        s.mean_time_s,
        s.max_time_s,
        s.mean_compute_ms,
        s.max_compute_ms
    );
    for t in trials {
        println!(
            "  start ({:5.2}, {:5.2}, {:5.2}) err {:5.2} m {:5.3} rad accepted {} turns {} probes {} score {:7.2} runner-up {:?} inliers {:.2} texts {} points {} candidates {} hypotheses {}",
            t.start[0],
            t.start[1],
            t.start[2],
            t.error_m,
            t.error_rad,
            t.accepted,
            t.turns,
            t.probes,
            t.answer.score,
            t.answer.runner_up,
            t.answer.inlier_fraction,
            t.answer.texts_used,
            t.answer.points_used,
            t.answer.candidates,
            t.answer.hypotheses
        );
    }
    s
}

/// What the figure rests on: the walls and shelves are symmetric under the half-turn about
/// the store's centre, the aisles' signs name different categories, and from every place a
/// trial may start some sign is within the text camera's 3 m.
#[test]
fn the_world_is_symmetric_for_the_laser_and_distinct_in_text() {
    let w = world();
    let c = [
        0.5 * (w.bounds[0] + w.bounds[2]),
        0.5 * (w.bounds[1] + w.bounds[3]),
    ];
    let turn = |p: [f32; 2]| [2.0 * c[0] - p[0], 2.0 * c[1] - p[1]];
    let close = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-4;
    for s in &w.shelves {
        assert!(
            w.shelves
                .iter()
                .any(|t| close(t.center, turn(s.center)) && t.size == s.size),
            "shelf {:?} has no half-turn image",
            s.id
        );
    }
    for wall in &w.walls {
        assert!(
            w.walls
                .iter()
                .any(|v| (close(v.a, turn(wall.a)) && close(v.b, turn(wall.b)))
                    || (close(v.b, turn(wall.a)) && close(v.a, turn(wall.b)))),
            "wall {wall:?} has no half-turn image"
        );
    }
    assert!(w.people.is_empty() && w.pillars.is_empty());
    // A sign and its half-turn image name different strings.
    for s in &w.signs {
        let image = w
            .signs
            .iter()
            .find(|t| close(t.position, turn(s.position)))
            .expect("every sign has a sign at its image");
        assert!(
            s.front.iter().all(|x| !image.front.contains(x)),
            "{:?} and its image share a string",
            s.front
        );
    }
    // Every admissible start has a sign within 2.5 m (the camera reads to 3 m).
    let free = contextslam_sim::store_generator::FreeSpace::new(&w, 0.05, 0.4);
    let reach = free.reachable_from([w.home[0], w.home[1]]);
    let mut checked = 0;
    let mut y = w.bounds[1];
    while y < w.bounds[3] {
        let mut x = w.bounds[0];
        while x < w.bounds[2] {
            if reach.contains([x, y]) {
                let nearest = w
                    .signs
                    .iter()
                    .map(|s| (s.position[0] - x).hypot(s.position[1] - y))
                    .fold(f32::INFINITY, f32::min);
                assert!(nearest <= 2.5, "({x}, {y}): nearest sign {nearest} m");
                checked += 1;
            }
            x += 0.1;
        }
        y += 0.1;
    }
    assert!(checked > 1000, "{checked}");
}

fn with_text(map: &SavedMap, label: &str) {
    let f = fixture();
    let trials =
        run_relocalization_trials(&settings(), &f.world, map, TRIALS, SEED).expect("trials run");
    let s = print_summary(label, &trials);
    assert_eq!(s.trials, TRIALS);
    assert!(s.success_rate >= 0.95, "success {}", s.success_rate);
    assert!(s.max_time_s <= 30.0, "time {}", s.max_time_s);
    assert_eq!(s.false_accepts, 0, "a wrong pose was accepted");
    // A start left ambiguous by its first turn (an aisle's middle, where the half-turned pose
    // sees the same) drives a probe before it turns again — this store has a free corridor
    // of the probe's length from every start.
    for t in &trials {
        if t.turns >= 2 {
            assert!(t.probes >= 1, "turned twice in place from {:?}", t.start);
        }
    }
    // The starts cover the store: the aisles and the open areas.
    let in_aisle = |t: &&RelocalizationTrial| t.start[1] > 2.0 && t.start[1] < 8.0;
    assert!(trials.iter().filter(in_aisle).count() >= TRIALS / 4);
    assert!(trials.iter().filter(|t| !in_aisle(t)).count() >= 2);
}

/// Issue 8's figure, on the robot's own map of the store.
#[test]
fn with_text_at_least_95_percent_are_relocalized_within_30_s_in_the_searched_map() {
    with_text(&fixture().searched, "searched map, with text");
}

#[test]
fn with_text_at_least_95_percent_are_relocalized_within_30_s_in_the_surveyed_map() {
    with_text(&fixture().surveyed, "surveyed map, with text");
}

fn without_text(map: &SavedMap, label: &str) {
    let f = fixture();
    let sim_config = load_sim_config(None).expect("sim config");
    let options = TrialOptions {
        turn: TurnOptions {
            use_text: false,
            ..TurnOptions::default()
        },
        ..TrialOptions::default()
    };
    let trials = run_relocalization_trials_with(
        &settings(),
        &sim_config,
        &f.world,
        map,
        TRIALS,
        SEED,
        &options,
    )
    .expect("trials run");
    let s = print_summary(label, &trials);
    // The laser finds a pose that fits (the right one, or its image in another aisle) …
    assert!(trials.iter().all(|t| t.answer.inlier_fraction >= 0.5));
    // … but cannot choose: a distinct runner-up is within the margin, so nothing is accepted …
    assert_eq!(s.accepted_rate, 0.0, "accepted {}", s.accepted_rate);
    assert_eq!(s.success_rate, 0.0);
    for t in &trials {
        let r = t
            .answer
            .runner_up
            .expect("another aisle is a distinct hypothesis");
        assert!(t.answer.score - r < 2.0, "{t:?}");
    }
    // … and the pose it would have given is often wrong.
    assert!(s.correct_rate <= 0.8, "correct {}", s.correct_rate);
}

/// The text does the work: the same trials with the laser alone accept nothing.
#[test]
fn without_text_the_identical_aisles_are_ambiguous_in_the_searched_map() {
    without_text(&fixture().searched, "searched map, without text");
}

#[test]
fn without_text_the_identical_aisles_are_ambiguous_in_the_surveyed_map() {
    without_text(&fixture().surveyed, "surveyed map, without text");
}

// ---------------------------------------------------------------------------------------------
// Bad input.

fn one_scan(points: Vec<[f32; 2]>) -> Vec<ScanSample> {
    vec![ScanSample {
        odometry: Pose2::IDENTITY,
        points,
    }]
}

/// A scan of a 4 × 3 m room from (1, 1), in the robot frame, and its grid.
fn room() -> (DenseGrid, Vec<ScanSample>) {
    let res = 0.05;
    let (w, h) = (100u32, 80u32);
    let mut log_odds = vec![0i8; (w * h) as usize];
    for cy in 0..h {
        for cx in 0..w {
            let x = (cx as f32 + 0.5) * res;
            let y = (cy as f32 + 0.5) * res;
            let inside = (0.5..4.5).contains(&x) && (0.5..3.5).contains(&y);
            // The outer walls, one cell thick, and a stub wall from the bottom wall at x = 3
            // that breaks the rectangle's half-turn symmetry.
            let outer = !(0.55..=4.45).contains(&x) || !(0.55..=3.45).contains(&y);
            let stub = (3.0..3.05).contains(&x) && y < 1.5;
            let wall = inside && (outer || stub);
            log_odds[(cy * w + cx) as usize] = if wall {
                100
            } else if inside {
                -100
            } else {
                0
            };
        }
    }
    let grid = DenseGrid {
        width: w,
        height: h,
        resolution: res,
        origin: [0.0, 0.0],
        log_odds,
    };
    // Hit points of the walls seen from (1.5, 1.5), heading 0.
    let mut pts = Vec::new();
    for k in 0..360 {
        let a = (k as f32).to_radians();
        let (s, c) = a.sin_cos();
        let mut r = 0.05f32;
        while r < 10.0 {
            let (x, y) = (1.5 + r * c, 1.5 + r * s);
            let (cx, cy) = ((x / res) as u32, (y / res) as u32);
            if grid.at(cx, cy) > 0 {
                pts.push([r * c, r * s]);
                break;
            }
            r += 0.01;
        }
    }
    (grid, one_scan(pts))
}

#[test]
fn an_asymmetric_room_is_found_by_the_laser_alone() {
    let (grid, scans) = room();
    let r = relocalize(&grid, &[], &scans, &[], &RelocalizationParams::default()).unwrap();
    assert!(r.accepted, "{r:?}");
    assert!((r.pose.x - 1.5).hypot(r.pose.y - 1.5) < 0.1, "{r:?}");
    assert!(r.pose.theta.abs() < 0.05, "{r:?}");
    assert!(r.inlier_fraction > 0.9);
}

#[test]
fn bad_input_is_refused_with_typed_errors() {
    let (grid, scans) = room();
    let p = RelocalizationParams::default();
    assert_eq!(
        relocalize(&grid, &[], &[], &[], &p),
        Err(RelocalizationError::NoScans)
    );
    let nan = one_scan(vec![
        [f32::NAN, 1.0],
        [f32::INFINITY, 0.0],
        [0.0, f32::NEG_INFINITY],
    ]);
    assert!(matches!(
        relocalize(&grid, &[], &nan, &[], &p),
        Err(RelocalizationError::NoPoints { .. })
    ));
    let empty = one_scan(Vec::new());
    assert!(matches!(
        relocalize(&grid, &[], &empty, &[], &p),
        Err(RelocalizationError::NoPoints { .. })
    ));
    let bad_odometry = vec![ScanSample {
        odometry: Pose2 {
            x: f32::NAN,
            y: 0.0,
            theta: 0.0,
        },
        points: vec![[1.0, 0.0]],
    }];
    assert_eq!(
        relocalize(&grid, &[], &bad_odometry, &[], &p),
        Err(RelocalizationError::BadOdometry)
    );
    let no_cells = DenseGrid {
        width: 0,
        height: 0,
        resolution: 0.05,
        origin: [0.0, 0.0],
        log_odds: Vec::new(),
    };
    assert!(matches!(
        relocalize(&no_cells, &[], &scans, &[], &p),
        Err(RelocalizationError::EmptyGrid { .. })
    ));
    let unknown = DenseGrid {
        log_odds: vec![0; grid.log_odds.len()],
        ..grid.clone()
    };
    assert_eq!(
        relocalize(&unknown, &[], &scans, &[], &p),
        Err(RelocalizationError::NoOccupiedCells)
    );
    let short = DenseGrid {
        log_odds: vec![1; 10],
        ..grid.clone()
    };
    assert!(matches!(
        relocalize(&short, &[], &scans, &[], &p),
        Err(RelocalizationError::BadGrid(_))
    ));
    let nan_res = DenseGrid {
        resolution: f32::NAN,
        ..grid.clone()
    };
    assert!(matches!(
        relocalize(&nan_res, &[], &scans, &[], &p),
        Err(RelocalizationError::BadGrid(_))
    ));
    let all_walls = DenseGrid {
        log_odds: vec![100; grid.log_odds.len()],
        ..grid.clone()
    };
    assert!(matches!(
        relocalize(&all_walls, &[], &scans, &[], &p),
        Err(RelocalizationError::NoFreeCells { .. })
    ));
    let fine = RelocalizationParams {
        lattice_m: 0.05,
        heading_step_rad: 0.001,
        max_candidates: 1000,
        ..p
    };
    assert!(matches!(
        relocalize(&grid, &[], &scans, &[], &fine),
        Err(RelocalizationError::TooManyCandidates { .. })
    ));
    for bad in [
        RelocalizationParams { floor: 0.0, ..p },
        RelocalizationParams {
            lattice_m: -1.0,
            ..p
        },
        RelocalizationParams {
            fine_sigma_m: f32::NAN,
            ..p
        },
        RelocalizationParams { keep: 0, ..p },
        RelocalizationParams {
            min_inlier_fraction: 1.5,
            ..p
        },
    ] {
        assert!(matches!(
            relocalize(&grid, &[], &scans, &[], &bad),
            Err(RelocalizationError::BadParams { .. })
        ));
    }
}

/// Sightings and landmarks that cannot be used are left out, not trusted.
#[test]
fn unusable_sightings_and_landmarks_are_left_out() {
    let (grid, scans) = room();
    let p = RelocalizationParams::default();
    let good = RangeBearing {
        range: 1.0,
        bearing: 0.0,
        sigma_range: 0.02,
        sigma_bearing: 0.02,
    };
    let texts = vec![
        TextSample {
            odometry: Pose2::IDENTITY,
            text: "tea".into(),
            measurement: good,
        },
        TextSample {
            odometry: Pose2::IDENTITY,
            text: "tea".into(),
            measurement: RangeBearing {
                range: f32::NAN,
                ..good
            },
        },
        TextSample {
            odometry: Pose2 {
                x: f32::INFINITY,
                y: 0.0,
                theta: 0.0,
            },
            text: "tea".into(),
            measurement: good,
        },
    ];
    let marks = vec![
        SavedLandmark {
            text: "tea".into(),
            mean: [2.5, 1.5],
            cov: [0.0025, 0.0, 0.0025],
            observations: 3,
            seen_from: None,
        },
        SavedLandmark {
            text: "tea".into(),
            mean: [f32::NAN, 1.0],
            cov: [0.0025, 0.0, 0.0025],
            observations: 3,
            seen_from: None,
        },
        SavedLandmark {
            text: "tea".into(),
            mean: [2.0, 2.0],
            cov: [0.0025, 0.5, 0.0025],
            observations: 3,
            seen_from: None,
        },
    ];
    let r = relocalize(&grid, &marks, &scans, &texts, &p).unwrap();
    assert_eq!(r.texts_used, 1);
    // The one good sighting, 1 m ahead of the right pose, lands on the good landmark.
    assert!(r.accepted && (r.pose.x - 1.5).abs() < 0.1);
    assert!(r.text_score > -1.0, "{r:?}");
}

fn bits(r: &Relocalization) -> Vec<u32> {
    let mut v = vec![
        r.frame.x.to_bits(),
        r.frame.y.to_bits(),
        r.frame.theta.to_bits(),
        r.pose.x.to_bits(),
        r.pose.y.to_bits(),
        r.pose.theta.to_bits(),
        r.score.to_bits(),
        r.scan_score.to_bits(),
        r.text_score.to_bits(),
        r.inlier_fraction.to_bits(),
        r.hypotheses as u32,
        r.candidates as u32,
        r.points_used as u32,
        r.texts_used as u32,
        u32::from(r.accepted),
    ];
    v.push(r.runner_up.map_or(u32::MAX, f32::to_bits));
    v
}

#[test]
fn the_same_input_gives_bit_identical_output() {
    let f = fixture();
    let (w, map) = (&f.world, &f.searched);
    let sim_config = load_sim_config(None).expect("sim config");
    let options = TrialOptions::default();
    let s = settings();
    let a = run_relocalization_trials_with(&s, &sim_config, w, map, 3, 77, &options).unwrap();
    let b = run_relocalization_trials_with(&s, &sim_config, w, map, 3, 77, &options).unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(bits(&x.answer), bits(&y.answer));
        assert_eq!(x.start, y.start);
        assert_eq!(x.time_s.to_bits(), y.time_s.to_bits());
    }
    // The method alone, on one input twice.
    let (g, scans) = room();
    let p = RelocalizationParams::default();
    let r1 = relocalize(&g, &map.landmarks, &scans, &[], &p).unwrap();
    let r2 = relocalize(&g, &map.landmarks, &scans, &[], &p).unwrap();
    assert_eq!(bits(&r1), bits(&r2));
}

/// The product's path, closed loop: the robot is put in an aisle without being told;
/// `search --map --start` turns, relocalizes in the saved map, then finds its list and goes
/// home. A start inside a shelf is refused before anything moves.
///
/// The start is 1.2 m from the aisle's middle, facing its back. Inside an aisle of this
/// store the pose turned by half a turn about the aisle's own centre sees the same shelves
/// and the same strings at mirrored places (the aisle's three signs name the same two
/// categories), so only what the lidar and camera see past the aisle's ends separates the
/// two; at the aisle's exact middle (5.8, 5.0, 2.0), the start used until the simulator's
/// odometry stopped taking the bearing of micrometre steps (`sim_min/src/robot.rs`,
/// `OdometryDelta::measured`), that margin is 1.4–1.5 against the 2.0 required, for every
/// world seed 1–6, and the search refuses to move. The rate over random starts is
/// `bench revisit`'s figure (README), not this test's.
#[test]
fn a_search_from_an_unknown_start_relocalizes_and_finds_the_list() {
    let f = fixture();
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("identical-aisles.cslam");
    f.searched.save(&path).expect("the map saves");
    let world = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../sim_min/worlds/identical-aisles.toml")
        .to_string_lossy()
        .into_owned();
    let options = SearchOptions {
        world: world.clone(),
        products: vec!["rice".into(), "tea".into()],
        map: Some(path.clone()),
        start: Some([5.8, 6.2, -1.0]),
        world_seed: 3,
        ..SearchOptions::default()
    };
    let run = run_search(&settings(), &options).expect("the search runs");
    let r = run.report.relocalization.clone().expect("relocalized");
    assert!(r.error_m < 0.3 && r.error_rad < 0.1, "{r:?}");
    assert!(r.time_s <= 30.0, "{r:?}");
    assert!(
        run.report.products.iter().all(|p| p.found),
        "{:?}",
        run.report.products
    );
    assert!(run.report.returned_home);
    assert_eq!(run.report.collisions, 0);
    let inside = SearchOptions {
        start: Some([6.95, 5.0, 0.0]),
        ..options
    };
    let e = run_search(&settings(), &inside)
        .err()
        .expect("a start in a shelf is refused");
    assert!(e.to_string().contains("does not fit there"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 48,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Random points, poses and sightings: never a panic; a result is finite, an error typed.
    #[test]
    fn random_input_never_panics(
        pts in proptest::collection::vec(
            (prop_oneof![-30.0f32..30.0, Just(f32::NAN), Just(f32::INFINITY), Just(1e30f32)],
             -30.0f32..30.0), 0..80),
        odo in (-1e6f32..1e6, -1e6f32..1e6, -10.0f32..10.0),
        texts in proptest::collection::vec((0.0f32..50.0, -7.0f32..7.0, 0.0f32..2.0), 0..6),
    ) {
        let (grid, _) = room();
        let odometry = Pose2::new(odo.0, odo.1, odo.2);
        let scans = vec![ScanSample { odometry, points: pts.iter().map(|(x, y)| [*x, *y]).collect() }];
        let texts: Vec<TextSample> = texts
            .iter()
            .map(|(r, b, s)| TextSample {
                odometry,
                text: "tea".into(),
                measurement: RangeBearing { range: *r, bearing: *b, sigma_range: *s, sigma_bearing: *s },
            })
            .collect();
        let marks = vec![SavedLandmark {
            text: "tea".into(), mean: [2.0, 2.0], cov: [0.01, 0.0, 0.01], observations: 1, seen_from: None,
        }];
        match relocalize(&grid, &marks, &scans, &texts, &RelocalizationParams::default()) {
            Ok(r) => {
                prop_assert!(r.frame.is_valid() && r.pose.is_valid());
                prop_assert!(r.score.is_finite() && r.scan_score.is_finite() && r.text_score.is_finite());
                prop_assert!(r.runner_up.is_none_or(f32::is_finite));
                prop_assert!((0.0..=1.0).contains(&r.inlier_fraction));
            }
            Err(e) => {
                let typed = matches!(
                    e,
                    RelocalizationError::NoPoints { .. } | RelocalizationError::NoHypothesis
                );
                prop_assert!(typed, "unexpected error {}", e);
            }
        }
    }
}
