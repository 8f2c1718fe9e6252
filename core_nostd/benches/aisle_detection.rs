//! Criterion benchmarks of Aisle Detection (§3.5) on rasterised stores at 0.1 m: the real-store
//! layout of §5.2.2 (8 × 14 m, three 2.1 m aisles) and a larger 30 × 40 m store with eight
//! 2.8 m aisles, both turned by 0.3 rad in the map frame (a store is not axis-aligned on a
//! real robot). The rasters are what a lidar would see: the floor free, the shelf faces and the
//! walls occupied, the shelf interiors unknown.

// A benchmark is not the core: it may stop on a setup error, index and do arithmetic freely.
#![allow(
    clippy::expect_used,
    clippy::unwrap_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects
)]

use contextslam_core::aisle_detection::{Aisle, AisleParams, AisleScratch, detect_aisles};
use contextslam_core::geometry::Pose2;
use contextslam_core::planning_grid::{CellState, PlanningGrid};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

/// `[x0, y0, x1, y1]`.
type Rect = [f32; 4];

struct Raster {
    cells: Vec<CellState>,
    w: u32,
    h: u32,
    origin: [f32; 2],
}

const RES: f32 = 0.1;

fn inside(r: &Rect, p: [f32; 2]) -> bool {
    p[0] > r[0] && p[0] < r[2] && p[1] > r[1] && p[1] < r[3]
}

fn edges(r: &Rect) -> [([f32; 2], [f32; 2]); 4] {
    [
        ([r[0], r[1]], [r[2], r[1]]),
        ([r[2], r[1]], [r[2], r[3]]),
        ([r[2], r[3]], [r[0], r[3]]),
        ([r[0], r[3]], [r[0], r[1]]),
    ]
}

fn raster(bounds: Rect, shelves: &[Rect], pose: Pose2) -> Raster {
    let corners = [
        [bounds[0], bounds[1]],
        [bounds[2], bounds[1]],
        [bounds[2], bounds[3]],
        [bounds[0], bounds[3]],
    ]
    .map(|p| pose.transform_point(p));
    let lo = corners
        .iter()
        .fold([f32::MAX; 2], |m, p| [m[0].min(p[0]), m[1].min(p[1])]);
    let hi = corners
        .iter()
        .fold([f32::MIN; 2], |m, p| [m[0].max(p[0]), m[1].max(p[1])]);
    let origin = [lo[0] - 0.5, lo[1] - 0.5];
    let w = ((hi[0] - origin[0] + 0.5) / RES).ceil() as u32;
    let h = ((hi[1] - origin[1] + 0.5) / RES).ceil() as u32;
    let mut cells = vec![CellState::Unknown; (w * h) as usize];
    let inv = pose.inverse();
    for cy in 0..h {
        for cx in 0..w {
            let c = [
                origin[0] + (cx as f32 + 0.5) * RES,
                origin[1] + (cy as f32 + 0.5) * RES,
            ];
            let q = inv.transform_point(c);
            if inside(&bounds, q) && !shelves.iter().any(|s| inside(s, q)) {
                cells[(cy * w + cx) as usize] = CellState::Free;
            }
        }
    }
    let all_edges = edges(&bounds)
        .into_iter()
        .chain(shelves.iter().flat_map(edges));
    for (p, q) in all_edges {
        let len = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
        let n = (len / (RES / 8.0)).ceil() as usize + 1;
        for k in 0..=n {
            let f = k as f32 / n as f32;
            let m = pose.transform_point([p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]);
            let fx = ((m[0] - origin[0]) / RES).floor();
            let fy = ((m[1] - origin[1]) / RES).floor();
            if fx >= 0.0 && fy >= 0.0 && (fx as u32) < w && (fy as u32) < h {
                cells[(fy as u32 * w + fx as u32) as usize] = CellState::Occupied;
            }
        }
    }
    Raster {
        cells,
        w,
        h,
        origin,
    }
}

/// §5.2.2: 8 × 14 m, a 4 m front area, three 2.1 m aisles between 8.6 m shelves.
fn real_store() -> Raster {
    let shelf = |x0: f32, x1: f32| [x0, 4.0, x1, 12.6];
    let shelves = [
        shelf(0.0, 0.3),
        shelf(2.4, 2.9),
        shelf(5.0, 5.6),
        shelf(7.7, 8.0),
    ];
    raster([0.0, 0.0, 8.0, 14.0], &shelves, Pose2::new(2.0, -1.0, 0.3))
}

/// 30 × 40 m: eight 2.8 m aisles between 30 m shelves (1 m deep; 0.3 m against the side walls),
/// a 6 m front area and a 4 m back aisle.
fn big_store() -> Raster {
    let mut shelves = vec![[0.0, 6.0, 0.3, 36.0]];
    let mut x = 0.3;
    for k in 0..8 {
        x += 2.8;
        if k < 7 {
            shelves.push([x, 6.0, x + 1.0, 36.0]);
            x += 1.0;
        }
    }
    shelves.push([29.7, 6.0, 30.0, 36.0]);
    raster([0.0, 0.0, 30.0, 40.0], &shelves, Pose2::new(2.0, -1.0, 0.3))
}

fn bench(c: &mut Criterion) {
    if std::env::var("AISLE_STATS").is_ok() {
        print_stats();
        return;
    }
    let params = AisleParams::default();
    let mut scratch: Box<AisleScratch> = Box::default();
    let mut out = [Aisle::default(); 32];
    for (name, r, expected) in [
        ("detect_aisles/real_store_8x14m", real_store(), 3),
        ("detect_aisles/store_30x40m_8_aisles", big_store(), 8),
    ] {
        let grid = PlanningGrid::new(&r.cells, r.w, r.h, RES, r.origin).expect("grid");
        let n = detect_aisles(&grid, &params, &mut scratch, &mut out).expect("detect");
        assert_eq!(n, expected, "{name}: {:?}", scratch.stats());
        c.bench_function(name, |b| {
            b.iter(|| detect_aisles(black_box(&grid), &params, &mut scratch, &mut out))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);

#[allow(dead_code)]
fn print_stats() {
    let params = AisleParams::default();
    let mut scratch: Box<AisleScratch> = Box::default();
    let mut out = [Aisle::default(); 32];
    for r in [real_store(), big_store()] {
        let grid = PlanningGrid::new(&r.cells, r.w, r.h, RES, r.origin).unwrap();
        let t = std::time::Instant::now();
        let n = detect_aisles(&grid, &params, &mut scratch, &mut out).unwrap();
        eprintln!(
            "{}x{} n={n} {:?} {:?}",
            r.w,
            r.h,
            t.elapsed(),
            scratch.stats()
        );
    }
}
