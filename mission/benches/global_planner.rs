//! Costmap build, travel-time field (Dijkstra) and A* plan on a 30 × 40 m store at 0.1 m
//! (300 × 400 = 120 000 cells): an open front area, ten double-sided shelf rows 1.2 m deep with
//! 1.8 m aisles between them, a cross-aisle halfway down and one at the back, three people.
//!
//! `cargo bench -p contextslam-mission --bench global_planner`

use std::hint::black_box;

use contextslam_core::planning_grid::{CellState, PlanningGrid};
use contextslam_mission::navigation::costmap::{Costmap, CostmapParams};
use contextslam_mission::navigation::global_planner::{CostField, PlannerParams, plan};
use criterion::{Criterion, criterion_group, criterion_main};

const RES: f32 = 0.1;
const W: u32 = 300;
const H: u32 = 400;

/// The store's cells: walls round the outside, shelves, the rest seen free except a strip of
/// unknown floor along the right-hand wall (not yet explored).
fn store() -> Vec<CellState> {
    let shelf = |x: f32, y: f32| {
        // Rows start at x = 2.0, one every 3.0 m (1.2 m shelf + 1.8 m aisle).
        let k = ((x - 2.0) / 3.0).floor();
        let within = x - 2.0 - k * 3.0;
        (0.0..10.0).contains(&k)
            && within < 1.2
            && ((6.0..21.0).contains(&y) || (23.0..38.0).contains(&y))
    };
    (0..H)
        .flat_map(|cy| (0..W).map(move |cx| (cx, cy)))
        .map(|(cx, cy)| {
            let (x, y) = ((cx as f32 + 0.5) * RES, (cy as f32 + 0.5) * RES);
            let wall = !(0.2..=29.8).contains(&x) || !(0.2..=39.8).contains(&y);
            if wall || shelf(x, y) {
                CellState::Occupied
            } else if x > 27.0 {
                CellState::Unknown
            } else {
                CellState::Free
            }
        })
        .collect()
}

const PEOPLE: [[f32; 2]; 3] = [[3.7, 12.0], [9.7, 30.0], [15.0, 22.0]];
const HOME: [f32; 2] = [1.0, 1.0];
/// The far end of the last aisle but one.
const GOAL: [f32; 2] = [28.4, 36.0];

fn bench(c: &mut Criterion) {
    let cells = store();
    let grid = PlanningGrid::new(&cells, W, H, RES, [0.0, 0.0]).expect("grid");
    let cp = CostmapParams::default();
    let pp = PlannerParams::default();
    let costmap = Costmap::build(&grid, &PEOPLE, &cp).expect("costmap");
    let path = plan(&costmap, HOME, GOAL, &pp).expect("plan");
    eprintln!(
        "store 30 x 40 m at 0.1 m: path {:.1} m, {} points, {} cells, cost {:.1}",
        path.length_m,
        path.points.len(),
        path.cells.len(),
        path.cost
    );

    let mut g = c.benchmark_group("global_planner");
    g.sample_size(20);
    g.bench_function("costmap_build", |b| {
        b.iter(|| Costmap::build(black_box(&grid), black_box(&PEOPLE), &cp))
    });
    g.bench_function("cost_field_dijkstra", |b| {
        b.iter(|| CostField::from_start(black_box(&costmap), black_box(HOME), &pp))
    });
    g.bench_function("plan_astar", |b| {
        b.iter(|| plan(black_box(&costmap), black_box(HOME), black_box(GOAL), &pp))
    });
    g.bench_function("total_costmap_field_plan", |b| {
        b.iter(|| {
            let m = Costmap::build(black_box(&grid), black_box(&PEOPLE), &cp).expect("costmap");
            let f = CostField::from_start(&m, HOME, &pp).expect("field");
            let p = plan(&m, HOME, GOAL, &pp).expect("plan");
            (f.start_cell(), p.cost)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
