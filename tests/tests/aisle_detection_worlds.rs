//! Aisle Detection (§3.5) and Eq. (20) on the simulator's stores: every built-in store and
//! generated stores, rasterised from their ground truth the way a lidar map shows them (shelf
//! faces and walls occupied, floor free, shelf interiors never seen), must give every aisle —
//! the corridor between two neighbouring shelves — once, with its width and entrances, and each
//! aisle sign must fall in its own aisle by Eq. (20) and in no other.

use contextslam_core::aisle_detection::{
    Aisle, AisleParams, AisleScratch, DEFAULT_CANDIDATES, DEFAULT_RHO_BINS, DEFAULT_SEGMENTS,
    detect_aisles,
};
use contextslam_core::planning_grid::{CellState, PlanningGrid};
use contextslam_sim::builtin_worlds;
use contextslam_sim::store_generator::{StoreParams, generate_store};
use contextslam_sim::world::World;

const CELL: f32 = 0.1;

/// The world as a lidar map sees it.
fn raster(world: &World) -> (Vec<CellState>, u32, u32, [f32; 2]) {
    let [x0, y0, x1, y1] = world.bounds;
    let w = ((x1 - x0) / CELL).ceil() as u32 + 2;
    let h = ((y1 - y0) / CELL).ceil() as u32 + 2;
    let origin = [x0 - CELL, y0 - CELL];
    let mut cells = vec![CellState::Unknown; (w * h) as usize];
    for cy in 0..h {
        for cx in 0..w {
            let p = [
                origin[0] + (cx as f32 + 0.5) * CELL,
                origin[1] + (cy as f32 + 0.5) * CELL,
            ];
            let inside_shelf = world.shelves.iter().any(|s| s.contains(p));
            let d = world.obstacle_distance(p);
            let state = if !world.in_bounds(p) {
                CellState::Unknown
            } else if inside_shelf {
                // The face is what a lidar hits; the inside is never seen.
                let deep = world.shelves.iter().filter(|s| s.contains(p)).all(|s| {
                    let l = s.to_local(p);
                    l[0].abs() < s.size[0] * 0.5 - CELL && l[1].abs() < s.size[1] * 0.5 - CELL
                });
                if deep {
                    CellState::Unknown
                } else {
                    CellState::Occupied
                }
            } else if d < CELL * 0.6 {
                CellState::Occupied
            } else {
                CellState::Free
            };
            cells[(cy * w + cx) as usize] = state;
        }
    }
    (cells, w, h, origin)
}

/// The true aisles: corridors between shelves that are neighbours across x (every store of
/// the generator has its shelves along y).
fn true_aisles(world: &World) -> Vec<([f32; 2], f32, [f32; 2])> {
    let mut shelves: Vec<_> = world.shelves.iter().collect();
    shelves.sort_by(|a, b| a.center[0].total_cmp(&b.center[0]));
    let extent = |s: &contextslam_sim::world::Shelf| {
        let c = s.corners();
        let xs = c.iter().map(|p| p[0]);
        let ys = c.iter().map(|p| p[1]);
        (
            xs.clone().fold(f32::MAX, f32::min),
            xs.fold(f32::MIN, f32::max),
            ys.clone().fold(f32::MAX, f32::min),
            ys.fold(f32::MIN, f32::max),
        )
    };
    shelves
        .windows(2)
        .map(|pair| {
            let (_, ax1, ay0, ay1) = extent(pair[0]);
            let (bx0, _, by0, by1) = extent(pair[1]);
            let (lo, hi) = (ay0.max(by0), ay1.min(by1));
            let x = (ax1 + bx0) * 0.5;
            ([x, (lo + hi) * 0.5], bx0 - ax1, [lo, hi])
        })
        .collect()
}

fn check(world: &World) {
    let (cells, w, h, origin) = raster(world);
    let grid = PlanningGrid::new(&cells, w, h, CELL, origin).unwrap();
    let params = AisleParams::default();
    let mut scratch: Box<AisleScratch<DEFAULT_RHO_BINS, DEFAULT_SEGMENTS, DEFAULT_CANDIDATES>> =
        Box::new(AisleScratch::new());
    let mut out = [Aisle::default(); 32];
    let n = detect_aisles(&grid, &params, &mut scratch, &mut out).unwrap();
    let found = &out[..n];
    let truth = true_aisles(world);
    for (centre, width, span) in &truth {
        let matches: Vec<&Aisle> = found
            .iter()
            .filter(|a| {
                let c = a.center();
                (c[0] - centre[0]).abs() < 0.3 && a.direction()[1].abs() > 0.99
            })
            .collect();
        assert_eq!(
            matches.len(),
            1,
            "{}: aisle at x = {:.2}: {matches:?} of {found:?}",
            world.name,
            centre[0]
        );
        let a = matches[0];
        assert!(
            (a.width_m - width).abs() < 0.15,
            "{}: width {} vs {width}",
            world.name,
            a.width_m
        );
        // Entrances: on the axis, `entrance_offset_m` beyond each end of the corridor.
        let mut ys = [a.entrances[0][1], a.entrances[1][1]];
        ys.sort_by(f32::total_cmp);
        let want = [
            span[0] - params.entrance_offset_m,
            span[1] + params.entrance_offset_m,
        ];
        for k in 0..2 {
            assert!(
                (ys[k] - want[k]).abs() < 0.35,
                "{}: entrance {k} at y = {} vs {}",
                world.name,
                ys[k],
                want[k]
            );
            assert!((a.entrances[k][0] - centre[0]).abs() < 0.3);
        }
    }
    // Nothing else is an aisle of the store's shape (the corridor along the front or back may
    // be found too: it is a corridor between parallel walls, but across the aisles).
    let along: Vec<&Aisle> = found
        .iter()
        .filter(|a| a.direction()[1].abs() > 0.99)
        .collect();
    assert_eq!(along.len(), truth.len(), "{}: {found:?}", world.name);
    // Eq. (20): each sign is in its own aisle and no other.
    for sign in &world.signs {
        let holding: Vec<&&Aisle> = along
            .iter()
            .filter(|a| a.distance_to(sign.position) < params.min_width_m * 0.5)
            .collect();
        assert_eq!(
            holding.len(),
            1,
            "{}: sign at {:?} in {holding:?}",
            world.name,
            sign.position
        );
    }
}

#[test]
fn built_in_stores_have_their_aisles_found() {
    for name in ["store-like", "real-store"] {
        check(&builtin_worlds::load(name).unwrap());
    }
}

#[test]
fn generated_stores_have_their_aisles_found() {
    for seed in 0..20 {
        let params = StoreParams::random(seed, 0);
        check(&generate_store(&params, seed).unwrap());
    }
}
