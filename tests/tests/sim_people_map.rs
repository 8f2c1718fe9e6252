//! Closed loop with people (issue 4): the robot maps `tests/worlds/corridor-people.toml`, a hall
//! three shoppers walk through for the whole run, with the leg detector weighting every scan; the
//! final map must not hold them. The same run without the detector is the comparison.

use contextslam_mission::sim_run::{SimOptions, run_sim};
use contextslam_tests::committed_settings;
use std::path::PathBuf;

/// The people's walking lines (from the world file): segments `[a, b]`.
const PATHS: [([f32; 2], [f32; 2]); 3] = [
    ([2.0, 1.0], [12.0, 1.0]),
    ([12.0, 3.0], [3.0, 3.0]),
    ([8.5, 0.8], [8.5, 1.1]),
];
/// Static structure to stay clear of (pillars: centre, radius + margin), so a cell counted is on
/// a person's path and nowhere near anything real.
const PILLARS: [([f32; 2], f32); 4] = [
    ([4.0, 0.6], 0.45),
    ([7.0, 3.4], 0.45),
    ([10.0, 0.6], 0.45),
    ([12.5, 3.3], 0.5),
];

/// Occupied cells (p > 0.5) within 0.15 m of a person's line, at least 0.3 m from the walls and
/// clear of the pillars.
fn cells_on_paths(map: &contextslam_mission::map_output::OccupancyImage) -> usize {
    let mut n = 0;
    for j in 0..map.height {
        for i in 0..map.width {
            let Some(Some(p)) = map.cells.get((j * map.width + i) as usize) else {
                continue;
            };
            if *p <= 0.5 {
                continue;
            }
            let x = (map.origin[0] + (f64::from(i) + 0.5) * map.resolution) as f32;
            let y = (map.origin[1] + (f64::from(j) + 0.5) * map.resolution) as f32;
            if !(0.3..=13.7).contains(&x) || !(0.3..=3.7).contains(&y) {
                continue;
            }
            if PILLARS.iter().any(|(c, r)| (x - c[0]).hypot(y - c[1]) < *r) {
                continue;
            }
            let on_path = PATHS.iter().any(|(a, b)| {
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let t = (((x - a[0]) * dx + (y - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
                (x - a[0] - t * dx).hypot(y - a[1] - t * dy) < 0.15
            });
            n += usize::from(on_path);
        }
    }
    n
}

fn run(legs: bool) -> (usize, f64, u64, u64) {
    let world = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("worlds/corridor-people.toml");
    let options = SimOptions {
        world: world.to_string_lossy().into_owned(),
        legs,
        ..SimOptions::default()
    };
    let out = run_sim(&committed_settings(), &options).unwrap();
    let map = out.map.expect("a map");
    (
        cells_on_paths(&map),
        out.summary.rmse_m,
        out.summary.person_beams_caught,
        out.summary.person_beams,
    )
}

/// Measured when the test was written (seeds 1/1): 3 cells with the detector, 7 without (the
/// standing person's legs; people who walk on are cleared by later rays either way). The edge
/// beams' quarter weight and legs beyond ≈ 3 m (too few beams to cluster) leave the 3.
const BOUND_CELLS: usize = 4;

#[test]
fn people_walking_through_do_not_enter_the_map() {
    let (with, without) = std::thread::scope(|s| {
        let a = s.spawn(|| run(true));
        let b = s.spawn(|| run(false));
        (a.join().unwrap(), b.join().unwrap())
    });
    println!(
        "occupied cells on the people's paths: {} with the leg detector, {} without; RMSE {:.3} / {:.3} m; person beams caught {} of {}",
        with.0, without.0, with.1, without.1, with.2, with.3
    );
    assert!(with.3 > 1000, "the people were in the scans");
    assert!(with.0 <= BOUND_CELLS, "{} cells > {BOUND_CELLS}", with.0);
    assert!(with.0 < without.0, "the detector made no difference here");
}
