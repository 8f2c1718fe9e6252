//! Criterion benchmark of Frontier Detection (§3.6.1) on a partially explored store: a 400 × 300
//! planning grid (40 × 30 m at 10 cm), unknown except for the rectangles the robot has seen —
//! the open area at the front, the first stretch of six aisles and the whole of one — with the
//! walls and shelf faces bounding them occupied. Measured: `detect_frontiers` alone, and
//! `detect_frontiers` + `select_goal` with a cheap travel-time closure (straight-line distance
//! at 0.4 m/s, the paper's top speed) and a blacklist of four entries.

// A benchmark is not the core: it may stop on a setup error, index and do arithmetic freely.
#![allow(
    clippy::expect_used,
    clippy::unwrap_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects
)]

use contextslam_core::frontier_detection::{
    Blacklist, Frontier, FrontierParams, detect_frontiers, select_goal,
};
use contextslam_core::planning_grid::{CellState, PlanningGrid};
use contextslam_core::time::Timestamp;
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

const W: u32 = 400;
const H: u32 = 300;
const RES: f32 = 0.1;

fn fill(cells: &mut [CellState], x0: u32, y0: u32, x1: u32, y1: u32, s: CellState) {
    for y in y0..y1.min(H) {
        for x in x0..x1.min(W) {
            cells[(y * W + x) as usize] = s;
        }
    }
}

/// Free rectangles with an occupied one-cell rim where they border unknown space on a wall
/// side, as a laser map of a store looks after some exploration.
fn store() -> Vec<CellState> {
    let mut c = vec![CellState::Unknown; (W * H) as usize];
    // Outer wall along the front (y = 0) and the left side (x = 0).
    fill(&mut c, 0, 0, W, 2, CellState::Occupied);
    fill(&mut c, 0, 0, 2, H, CellState::Occupied);
    // Open area at the front: 30 × 5 m seen, the right part still unknown.
    fill(&mut c, 2, 2, 300, 52, CellState::Free);
    // Six aisles of 2 m between 1 m shelves, each seen for its first 4–12 m.
    for k in 0..6u32 {
        let x = 10 + k * 45;
        let depth = 40 + 20 * (k % 5);
        // Shelf faces (occupied) on both sides of the aisle, as far as it was seen.
        fill(&mut c, x, 52, x + 10, 52 + depth, CellState::Occupied);
        fill(&mut c, x + 30, 52, x + 40, 52 + depth, CellState::Occupied);
        fill(&mut c, x + 10, 52, x + 30, 52 + depth, CellState::Free);
    }
    // One aisle driven through: free to the back, with the back corridor partly seen.
    fill(&mut c, 100, 52, 120, 260, CellState::Free);
    fill(&mut c, 60, 260, 200, 285, CellState::Free);
    fill(&mut c, 60, 285, 200, 287, CellState::Occupied);
    // A few people-shaped unknown holes in the open area (occluded by shoppers).
    for (x, y) in [(50, 20), (120, 30), (200, 15), (260, 40)] {
        fill(&mut c, x, y, x + 4, y + 4, CellState::Unknown);
    }
    c
}

fn bench(c: &mut Criterion) {
    let cells = store();
    let grid = PlanningGrid::new(&cells, W, H, RES, [0.0, 0.0]).unwrap();
    let n = (W * H) as usize;
    let mut labels = vec![0u32; n];
    let mut queue = vec![0u32; n];
    let mut out = vec![Frontier::default(); 64];
    let params = FrontierParams::default();
    let now = Timestamp(10_000_000);
    let mut blacklist = Blacklist::<16>::new();
    for p in [[5.0f32, 5.0], [12.0, 9.0], [20.0, 4.0], [29.0, 3.0]] {
        blacklist.add(p, 1.0, now, 60_000_000).unwrap();
    }
    let robot = [10.0f32, 2.5];
    let travel = |cx: u32, cy: u32| {
        let p = grid.center(cx, cy);
        Some(libm::hypotf(p[0] - robot[0], p[1] - robot[1]) / 0.4)
    };

    let s = detect_frontiers(&grid, &params, &mut labels, &mut queue, &mut out).unwrap();
    let (goal, stats) = select_goal(
        &grid,
        &labels,
        &out[..s.clusters as usize],
        travel,
        &blacklist,
        now,
    );
    eprintln!("store 400 × 300: {s:?}");
    eprintln!("goal {goal:?}, {stats:?}");

    c.bench_function("detect_frontiers 400x300 store", |b| {
        b.iter(|| {
            black_box(
                detect_frontiers(black_box(&grid), &params, &mut labels, &mut queue, &mut out)
                    .unwrap(),
            )
        });
    });
    c.bench_function("detect_frontiers + select_goal 400x300 store", |b| {
        b.iter(|| {
            let s = detect_frontiers(black_box(&grid), &params, &mut labels, &mut queue, &mut out)
                .unwrap();
            black_box(select_goal(
                &grid,
                &labels,
                &out[..s.clusters as usize],
                travel,
                &blacklist,
                now,
            ))
        });
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
