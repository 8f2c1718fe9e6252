//! Harnesses for the world → cell → index maps of the grids: `GridLayout::cell_of` and
//! `GridLayout::tile_index` (`occupancy_grid`), `PlanningGrid::cell_of`, `index`, `state` and
//! `state_i` (`planning_grid`). The safety claim: no world coordinate, however large or NaN,
//! and no cell coordinate reaches an index outside the storage.

use crate::cover;
use crate::shim::{any, any_f32_in, any_in, any_of};
use contextslam_core::occupancy_grid::{GridLayout, MAX_GRID_CELLS_PER_SIDE};
use contextslam_core::planning_grid::{CellState, PlanningGrid};
use contextslam_core::tile_arena::TILE_SHIFT;

/// World coordinates of every kind: zeros, subnormals, cell-sized values, the grid sizes
/// (2²⁰ cells, 2²⁴ where `f32` stops holding every integer), huge values, infinities, NaNs.
pub const EDGE_COORDS: [f32; 40] = [
    0.0,
    -0.0,
    f32::from_bits(1),
    -f32::from_bits(1),
    f32::MIN_POSITIVE,
    -f32::MIN_POSITIVE,
    1e-30,
    -1e-30,
    0.05,
    -0.05,
    0.999_999_94,
    1.0,
    -1.0,
    5.0,
    -5.0,
    5.6,
    -5.6,
    10.0,
    100.0,
    -100.0,
    1e6,
    -1e6,
    524_288.0,
    -524_288.0,
    1_048_576.0,
    -1_048_576.0,
    16_777_216.0,
    -16_777_216.0,
    3.2e31,
    -3.2e31,
    1e30,
    -1e30,
    3e38,
    -3e38,
    f32::MAX,
    f32::MIN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::NAN,
    -f32::NAN,
];

/// `(resolution, center, width_m, height_m)` of the occupancy-grid layouts: the filter's 5 cm
/// grid, a far-away origin, the widest (2²⁰ cells per side) grids, one huge and one tiny
/// resolution, an origin near `f32::MAX`, a one-tile-wide grid.
pub const LAYOUTS: [(f32, [f32; 2], f32, f32); 8] = [
    (0.05, [0.0, 0.0], 10.0, 10.0),
    (0.05, [1e6, -1e6], 1.6, 100.0),
    (1e-3, [0.0, 0.0], 1048.0, 0.001),
    (1.0, [0.0, 0.0], 1_048_576.0, 1_048_576.0),
    (1e30, [0.0, 0.0], 3e31, 3e31),
    (1e-30, [0.0, 0.0], 1e-28, 1e-28),
    (1.0, [3e38, -3e38], 64.0, 64.0),
    (0.1, [-5.0, 7.5], 0.05, 320.0),
];

fn layout(i: usize) -> GridLayout {
    let (res, center, w, h) = LAYOUTS[i];
    let l = match GridLayout::new(res, center, w, h) {
        Ok(l) => l,
        Err(e) => panic!("layout {i} of the harness is not accepted: {e:?}"),
    };
    assert!(l.is_valid());
    l
}

/// The coordinates a layout makes special on one axis: its lower and upper edge and their
/// neighbours, and the middle.
fn layout_coords(lo: f32, hi: f32) -> [f32; 7] {
    [
        lo,
        lo.next_down(),
        lo.next_up(),
        hi,
        hi.next_down(),
        hi.next_up(),
        0.5 * lo + 0.5 * hi,
    ]
}

/// Asserts, for the layout `l` and the world point `p`, the contracts of `cell_of`: "The cell
/// containing a world point; `None` outside the map or for non-finite input." with "cell (i, j)
/// covers [i, i+1) × [j, j+1)" of `to_cell_coords`, and of `tile_index`; and the invariant
/// of `GridLayout`: "`tiles_x · TILE_SIDE`, `tiles_y · TILE_SIDE` ≤ 2²⁰ cells, so every cell
/// coordinate and every tile index fits an `i32` with room to spare".
///
/// That is: a returned cell is inside `cells_x × cells_y`, its tile index is inside the tile
/// table, the point is finite and lies in the cell by `to_cell_coords`; conversely a finite
/// point whose cell coordinates lie in `[0, cells)` gets its cell; a non-finite point gets
/// none. Returns the cell.
pub fn check_cell_of(l: &GridLayout, p: [f32; 2]) -> Option<(u32, u32)> {
    let cell = l.cell_of(p);
    let c = l.to_cell_coords(p);
    let inside =
        c[0] >= 0.0 && c[1] >= 0.0 && c[0] < l.cells_x() as f32 && c[1] < l.cells_y() as f32;
    match cell {
        Some((cx, cy)) => {
            assert!(
                p[0].is_finite() && p[1].is_finite(),
                "cell {cell:?} for {p:?}"
            );
            assert!(
                cx < l.cells_x() && cy < l.cells_y(),
                "cell ({cx}, {cy}) out of the map"
            );
            assert!(
                l.cells_x() <= MAX_GRID_CELLS_PER_SIDE && l.cells_y() <= MAX_GRID_CELLS_PER_SIDE
            );
            // "cell (i, j) covers [i, i+1) × [j, j+1)".
            assert!(
                libm::floorf(c[0]) == cx as f32 && libm::floorf(c[1]) == cy as f32,
                "cell ({cx}, {cy}) for cell coordinates {c:?}"
            );
            let t = l.tile_index(cx, cy);
            let expect =
                (cy >> TILE_SHIFT) as usize * l.tiles_x() as usize + (cx >> TILE_SHIFT) as usize;
            assert_eq!(t, Some(expect));
            assert!(expect < l.tile_count());
        }
        None => assert!(
            !inside,
            "{p:?} has cell coordinates {c:?} inside the map but no cell"
        ),
    }
    if !(p[0].is_finite() && p[1].is_finite()) {
        assert_eq!(cell, None);
    }
    cell
}

/// Asserts the contract of `tile_index`, "Index into a particle's tile table of the tile
/// holding cell (cx, cy), if in range.", for any cell coordinates: `Some` exactly for cells of
/// the map, and then the row-major tile index, below `tile_count()`.
pub fn check_tile_index(l: &GridLayout, cx: u32, cy: u32) -> Option<usize> {
    let t = l.tile_index(cx, cy);
    if cx < l.cells_x() && cy < l.cells_y() {
        let expect =
            (cy >> TILE_SHIFT) as usize * l.tiles_x() as usize + (cx >> TILE_SHIFT) as usize;
        assert_eq!(t, Some(expect));
        assert!(expect < l.tile_count());
    } else {
        assert_eq!(t, None, "cell ({cx}, {cy}) outside the map has a tile");
    }
    t
}

/// **Exhaustive** proof for its domain; Kani: the same domain.
///
/// Invariant, from `GridLayout::cell_of`: "The cell containing a world point; `None` outside
/// the map or for non-finite input." — with the cell's tile index inside the tile table (as
/// read in [`check_cell_of`]).
///
/// Domain: the 8 [`LAYOUTS`] × x from [`EDGE_COORDS`] and the layout's 7 special x values ×
/// y likewise: 8 · 47² = 17 672 points.
#[cfg_attr(kani, kani::proof)]
pub fn verify_grid_index_cell_of() {
    let l = layout(any_in(0..LAYOUTS.len()));
    let lo = l.origin();
    let hi = l.max_corner();
    let xs = layout_coords(lo[0], hi[0]);
    let ys = layout_coords(lo[1], hi[1]);
    let pick = |extra: &[f32; 7]| {
        let k: usize = any_in(0..EDGE_COORDS.len() + extra.len());
        if k < EDGE_COORDS.len() {
            EDGE_COORDS[k]
        } else {
            extra[k - EDGE_COORDS.len()]
        }
    };
    let p = [pick(&xs), pick(&ys)];
    let cell = check_cell_of(&l, p);
    cover!(cell.is_some(), "a point in the map");
    cover!(
        cell.is_some_and(|(cx, cy)| cx == l.cells_x() - 1 || cy == l.cells_y() - 1),
        "a point in the last row or column"
    );
    cover!(
        cell.is_none() && p[0].is_finite() && p[1].is_finite(),
        "a finite point outside"
    );
    cover!(p[0].is_nan() || p[1].is_nan(), "NaN coordinates");
}

/// **Exhaustive** proof for its domain; Kani: every `u32` pair.
///
/// Invariant, from `GridLayout::tile_index`: "Index into a particle's tile table of the tile
/// holding cell (cx, cy), if in range." (as read in [`check_tile_index`]).
///
/// Domain: the 8 [`LAYOUTS`] × cx and cy each from 0, 1, 31, 32, 33, `cells − 1`, `cells`,
/// `cells + 1`, 2²⁰, 2²⁰ + 1, `u32::MAX − 31`, `u32::MAX`: 8 · 12² = 1152 cases.
#[cfg_attr(kani, kani::proof)]
pub fn verify_grid_index_tile_index() {
    let l = layout(any_in(0..LAYOUTS.len()));
    let edges = |cells: u32| {
        [
            0,
            1,
            31,
            32,
            33,
            cells - 1,
            cells,
            cells + 1,
            1 << 20,
            (1 << 20) + 1,
            u32::MAX - 31,
            u32::MAX,
        ]
    };
    let (cx, cy) = if cfg!(kani) {
        (any::<u32>(), any::<u32>())
    } else {
        (any_of(&edges(l.cells_x())), any_of(&edges(l.cells_y())))
    };
    let t = check_tile_index(&l, cx, cy);
    cover!(t.is_some_and(|t| t + 1 == l.tile_count()), "the last tile");
    cover!(t.is_none() && cx < l.cells_x(), "a row past the map");
}

/// **Sampled** (a test, not a proof); Kani: any layout parameters and point.
///
/// Invariant, from `GridLayout`: "Invariant: `resolution` finite and > 0, `origin` finite,
/// `1 ≤ tiles_x, tiles_y` and `tiles_x · TILE_SIDE`, `tiles_y · TILE_SIDE` ≤ 2²⁰ cells …
/// Checked by `GridLayout::is_valid`." for every layout `GridLayout::new` accepts; and
/// `cell_of`'s "The cell containing a world point; `None` outside the map or for non-finite
/// input." for any point (as read in [`check_cell_of`]).
///
/// Domain: resolution, centre, width and height each any `f32` or a plausible value; points
/// from arbitrary bit patterns, edge-biased `f32`s, or near the map.
#[cfg_attr(kani, kani::proof)]
pub fn verify_grid_index_sampled() {
    let plausible = any::<bool>();
    let (res, center, w, h) = if plausible {
        (
            any_f32_in(1e-4, 10.0),
            [any_f32_in(-1e7, 1e7), any_f32_in(-1e7, 1e7)],
            any_f32_in(0.0, 2e4),
            any_f32_in(0.0, 2e4),
        )
    } else {
        (any(), [any(), any()], any(), any())
    };
    let Ok(l) = GridLayout::new(res, center, w, h) else {
        cover!(true, "a layout refused");
        return;
    };
    assert!(
        l.is_valid(),
        "GridLayout::new accepted an invalid layout: {l:?}"
    );
    let (lo, hi) = (l.origin(), l.max_corner());
    let coord = |a: usize| match any_in(0u8..=2) {
        0 => f32::from_bits(any::<u32>()),
        1 => any::<f32>(),
        _ => any_f32_in(lo[a] - 1.0, hi[a] + 1.0),
    };
    let p = [coord(0), coord(1)];
    let cell = check_cell_of(&l, p);
    check_tile_index(&l, any(), any());
    cover!(cell.is_some(), "a point in the map");
    cover!(cell.is_none(), "a point outside");
}

// ----- the planning grid -----

/// Cells of the planning grids: a pattern of all three states, so `state` is checked against
/// the right slot.
const fn pattern<const N: usize>() -> [CellState; N] {
    let mut a = [CellState::Unknown; N];
    let mut i = 0;
    while i < N {
        a[i] = match i % 3 {
            0 => CellState::Free,
            1 => CellState::Occupied,
            _ => CellState::Unknown,
        };
        i += 1;
    }
    a
}

/// The cells of the planning grids of at most 4096 cells: free, occupied, unknown, repeating.
pub static CELLS: [CellState; 4096] = pattern::<4096>();

/// Planning grids wider than 2²⁴ cells, where `width as f32` is no longer exact: only under
/// the shim (a 16 MiB array is no object for Kani).
#[cfg(not(kani))]
pub static WIDE_CELLS: [CellState; (1 << 24) + 4] = [CellState::Unknown; (1 << 24) + 4];

/// `(width, height, resolution, origin, wide)` of the planning grids; `wide` grids use
/// [`WIDE_CELLS`] (and are skipped under Kani).
pub const PLANNING: [(u32, u32, f32, [f32; 2], bool); 9] = [
    (8, 8, 0.1, [0.0, 0.0], false),
    (64, 64, 0.05, [-1.6, -1.6], false),
    (1, 1, 1e-30, [0.0, 0.0], false),
    (3, 5, 1e30, [-1e30, 2e30], false),
    (4096, 1, 1.0, [1e6, 0.0], false),
    (1, 4096, 0.25, [0.0, -512.0], false),
    (64, 64, 1.0, [3e38, -3e38], false),
    ((1 << 24) + 1, 1, 1.0, [0.0, 0.0], true),
    ((1 << 24) + 3, 1, 1.0, [0.0, 0.0], true),
];

/// The planning grid `i`, or `None` for a wide one under Kani.
fn planning(i: usize) -> Option<PlanningGrid<'static>> {
    let (w, h, res, origin, wide) = PLANNING[i];
    #[cfg(not(kani))]
    let cells: &'static [CellState] = if wide { &WIDE_CELLS } else { &CELLS };
    #[cfg(kani)]
    let cells: &'static [CellState] = if wide { return None } else { &CELLS };
    let g = match PlanningGrid::new(cells, w, h, res, origin) {
        Ok(g) => g,
        Err(e) => panic!("planning grid {i} of the harness is not accepted: {e:?}"),
    };
    assert!(g.is_valid());
    Some(g)
}

/// Asserts, for the planning grid `g` and any world point `p`, the contracts of
/// `PlanningGrid::cell_of` ("The cell holding world point `p`, `None` outside the grid or for
/// a non-finite point."), `index` ("Index of a cell in the slice, `None` outside the grid.")
/// and `state` ("The state of a cell; `CellState::Unknown` outside the grid."), with the cell
/// geometry of the type: "cell `(cx, cy)` is `cells[cy · width + cx]` and covers world
/// `[origin + c · resolution, origin + (c + 1) · resolution)` on each axis".
///
/// Safety (every grid): a returned cell is inside the grid, its index is `cy · width + cx`
/// and inside the slice, and the point is finite. Completeness and containment, read with the
/// `f32` rounding of `(p − origin) / resolution`: when the exact (f64) cell coordinate and its
/// `f32` evaluation agree on the cell and it is inside the grid, that cell is returned;
/// otherwise no cell, or a cell one step away at a boundary the rounding crossed.
///
/// `complete` turns the completeness half off (for callers that check safety alone).
pub fn check_planning_cell_of(
    g: &PlanningGrid<'_>,
    p: [f32; 2],
    complete: bool,
) -> Option<(u32, u32)> {
    let cell = g.cell_of(p);
    let o = g.origin();
    let res = g.resolution();
    let axis = |a: usize, n: u32| -> (Option<u32>, Option<f64>) {
        // The cell by f32 evaluation of the documented geometry, and the exact coordinate.
        let f = libm::floorf((p[a] - o[a]) / res);
        let exact = (f64::from(p[a]) - f64::from(o[a])) / f64::from(res);
        let exact = exact.is_finite().then_some(exact);
        let cell_f = (f.is_finite() && f >= 0.0 && f64::from(f) < f64::from(n)).then_some(f as u32);
        (cell_f, exact)
    };
    let (fx, ex) = axis(0, g.width());
    let (fy, ey) = axis(1, g.height());
    if let Some((cx, cy)) = cell {
        assert!(
            p[0].is_finite() && p[1].is_finite(),
            "cell {cell:?} for {p:?}"
        );
        assert!(
            cx < g.width() && cy < g.height(),
            "cell ({cx}, {cy}) outside the grid"
        );
        let i = g.index(cx, cy);
        let expect = cy as usize * g.width() as usize + cx as usize;
        assert_eq!(i, Some(expect));
        assert!(expect < g.cells().len());
        assert_eq!(g.state(cx, cy), g.cells()[expect]);
        // Containment: within one cell of the exact coordinate (rounding at a boundary).
        for (c, e) in [(cx, ex), (cy, ey)] {
            if let Some(e) = e {
                assert!(
                    f64::from(c) - 1.0 <= e && e < f64::from(c) + 2.0,
                    "cell {c} for exact coordinate {e} of {p:?}"
                );
            }
        }
    }
    if !(p[0].is_finite() && p[1].is_finite()) {
        assert_eq!(cell, None);
    }
    if complete {
        let agrees = |f: Option<u32>, e: Option<f64>| match (f, e) {
            (Some(f), Some(e)) => libm::floor(e) == f64::from(f),
            _ => false,
        };
        if agrees(fx, ex) && agrees(fy, ey) {
            assert_eq!(
                cell,
                fx.zip(fy),
                "{p:?} lies in a cell of the grid but got {cell:?}"
            );
        }
    }
    cell
}

/// Asserts `index`, `state` and `state_i` for any cell coordinates: `Some` / the stored state
/// exactly for cells of the grid (negative signed coordinates are outside), `Unknown` outside.
pub fn check_planning_index(g: &PlanningGrid<'_>, cx: i64, cy: i64) {
    let inside = cx >= 0 && cy >= 0 && cx < i64::from(g.width()) && cy < i64::from(g.height());
    let expected_state = if inside {
        g.cells()[cy as usize * g.width() as usize + cx as usize]
    } else {
        CellState::Unknown
    };
    assert_eq!(g.state_i(cx, cy), expected_state);
    if let (Ok(x), Ok(y)) = (u32::try_from(cx), u32::try_from(cy)) {
        let i = g.index(x, y);
        if inside {
            assert_eq!(i, Some(cy as usize * g.width() as usize + cx as usize));
        } else {
            assert_eq!(i, None);
        }
        assert_eq!(g.state(x, y), expected_state);
    }
}

/// **Exhaustive** proof for its domain; Kani: the grids of at most 4096 cells.
///
/// Invariant, from `PlanningGrid::cell_of`: "The cell holding world point `p`, `None` outside
/// the grid or for a non-finite point." with `PlanningGrid`'s "cell `(cx, cy)` is
/// `cells[cy · width + cx]`" (as read in [`check_planning_cell_of`]). Safety and completeness
/// for every grid, the two wider than 2²⁴ cells included (where the core once lost the cells
/// at `x ≥ 2²⁴`; see the regression test).
///
/// Domain: the 9 [`PLANNING`] grids × x from [`EDGE_COORDS`] and the grid's 7 special x values
/// × y likewise: 9 · 47² = 19 881 points.
#[cfg_attr(kani, kani::proof)]
pub fn verify_grid_index_planning_cell_of() {
    let Some(g) = planning(any_in(0..PLANNING.len())) else {
        return;
    };
    let o = g.origin();
    let far = [
        o[0] + g.width() as f32 * g.resolution(),
        o[1] + g.height() as f32 * g.resolution(),
    ];
    let xs = layout_coords(o[0], far[0]);
    let ys = layout_coords(o[1], far[1]);
    let pick = |extra: &[f32; 7]| {
        let k: usize = any_in(0..EDGE_COORDS.len() + extra.len());
        if k < EDGE_COORDS.len() {
            EDGE_COORDS[k]
        } else {
            extra[k - EDGE_COORDS.len()]
        }
    };
    let p = [pick(&xs), pick(&ys)];
    let cell = check_planning_cell_of(&g, p, true);
    cover!(cell.is_some(), "a point in the grid");
    cover!(
        cell.is_some() && g.width() > 1 << 24,
        "a point in a grid wider than 2²⁴ cells"
    );
    cover!(
        cell.is_none() && p[0].is_finite() && p[1].is_finite(),
        "a finite point outside"
    );
}

/// **Exhaustive** proof for its domain; Kani: any `i64` pair.
///
/// Invariant, from `PlanningGrid::index`: "Index of a cell in the slice, `None` outside the
/// grid.", `state`: "The state of a cell; `CellState::Unknown` outside the grid.", `state_i`:
/// "The state at signed coordinates; `CellState::Unknown` outside (and for negatives)." (as
/// read in [`check_planning_index`]).
///
/// Domain: the 9 [`PLANNING`] grids × cx and cy from `i64::MIN`, −1, 0, 1, `n − 1`, `n`,
/// `n + 1`, 2³² − 1, 2³², `i64::MAX` (`n` the grid's size on that axis): 9 · 10² = 900 cases.
#[cfg_attr(kani, kani::proof)]
pub fn verify_grid_index_planning_index() {
    let Some(g) = planning(any_in(0..PLANNING.len())) else {
        return;
    };
    let edges = |n: u32| {
        let n = i64::from(n);
        [
            i64::MIN,
            -1,
            0,
            1,
            n - 1,
            n,
            n + 1,
            (1 << 32) - 1,
            1 << 32,
            i64::MAX,
        ]
    };
    let (cx, cy) = if cfg!(kani) {
        (any::<i64>(), any::<i64>())
    } else {
        (any_of(&edges(g.width())), any_of(&edges(g.height())))
    };
    check_planning_index(&g, cx, cy);
    cover!(
        cx == i64::from(g.width()) - 1 && cy == i64::from(g.height()) - 1,
        "the last cell"
    );
}

/// **Sampled** (a test, not a proof); Kani: the same, symbolically.
///
/// Invariant, from `PlanningGrid::cell_of`: "The cell holding world point `p`, `None` outside
/// the grid or for a non-finite point." and from `index` / `state` / `state_i` (as read in
/// [`check_planning_cell_of`] and [`check_planning_index`]).
///
/// Domain: any grid of `CELLS` (at most 4096 cells) with any resolution and origin that
/// `PlanningGrid::new` accepts; points from arbitrary bit patterns, edge-biased `f32`s, or near
/// the grid; any signed cell coordinates.
#[cfg_attr(kani, kani::proof)]
pub fn verify_grid_index_planning_sampled() {
    let w: u32 = any_in(0..=80);
    let h: u32 = any_in(0..=80);
    let res: f32 = if any() { any_f32_in(1e-3, 10.0) } else { any() };
    let origin = [any_f32_in(-1e4, 1e4), any::<f32>()];
    let Ok(g) = PlanningGrid::new(&CELLS, w, h, res, origin) else {
        cover!(true, "a grid refused");
        return;
    };
    assert!(g.is_valid());
    let o = g.origin();
    let coord = |a: usize, n: u32| match any_in(0u8..=2) {
        0 => f32::from_bits(any::<u32>()),
        1 => any::<f32>(),
        _ => any_f32_in(o[a] - 1.0, o[a] + (n as f32 + 1.0) * g.resolution()),
    };
    let p = [coord(0, w), coord(1, h)];
    let cell = check_planning_cell_of(&g, p, true);
    check_planning_index(&g, any(), any());
    check_planning_index(&g, any_in(-2..=82), any_in(-2..=82));
    cover!(cell.is_some(), "a point in the grid");
    cover!(cell.is_none(), "a point outside");
}

#[cfg(all(test, not(kani)))]
mod tests {
    use crate::shim::driver;

    use contextslam_core::planning_grid::PlanningGrid;

    /// Regression: `PlanningGrid::cell_of` once compared the floored coordinate with `width
    /// as f32`, which rounds for widths above 2²⁴, so in a grid 2²⁴ + 1 cells wide the point
    /// (2²⁴, 0) — in cell (2²⁴, 0), which `index` accepts — gave `None`. It compares the
    /// integers now.
    #[test]
    fn wide_grid_keeps_its_last_cells() {
        let g = PlanningGrid::new(&super::WIDE_CELLS, (1 << 24) + 1, 1, 1.0, [0.0, 0.0]).unwrap();
        assert_eq!(g.index(1 << 24, 0), Some(1 << 24));
        assert_eq!(g.cell_of([16_777_215.0, 0.0]), Some(((1 << 24) - 1, 0)));
        assert_eq!(g.cell_of([16_777_216.0, 0.0]), Some((1 << 24, 0)));
        assert_eq!(g.cell_of([16_777_218.0, 0.0]), None);
    }

    #[test]
    fn verify_grid_index_cell_of() {
        let r = driver::exhaustive(
            "verify_grid_index_cell_of",
            4,
            super::verify_grid_index_cell_of,
        );
        assert_eq!(r.cases, 8 * 47 * 47);
    }

    #[test]
    fn verify_grid_index_tile_index() {
        let r = driver::exhaustive(
            "verify_grid_index_tile_index",
            2,
            super::verify_grid_index_tile_index,
        );
        assert_eq!(r.cases, 8 * 12 * 12);
    }

    #[test]
    fn verify_grid_index_sampled() {
        driver::sampled(
            "verify_grid_index_sampled",
            200_000,
            3,
            super::verify_grid_index_sampled,
        );
    }

    #[test]
    fn verify_grid_index_planning_cell_of() {
        let r = driver::exhaustive(
            "verify_grid_index_planning_cell_of",
            3,
            super::verify_grid_index_planning_cell_of,
        );
        assert_eq!(r.cases, 9 * 47 * 47);
    }

    #[test]
    fn verify_grid_index_planning_index() {
        let r = driver::exhaustive(
            "verify_grid_index_planning_index",
            1,
            super::verify_grid_index_planning_index,
        );
        assert_eq!(r.cases, 9 * 10 * 10);
    }

    #[test]
    fn verify_grid_index_planning_sampled() {
        driver::sampled(
            "verify_grid_index_planning_sampled",
            200_000,
            3,
            super::verify_grid_index_planning_sampled,
        );
    }
}
