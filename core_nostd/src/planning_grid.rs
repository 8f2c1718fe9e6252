//! The context map's occupancy as the planning modules read it: a coarse grid of
//! unknown / free / occupied cells, cut from the best particle's `M_occ` (Eq. 9) over a window,
//! for Frontier Detection (§3.6.1), Aisle Detection (§3.5) and the navigation costmap.
//!
//! The fine grid holds log-odds at the filter's resolution (5 cm); planning wants fewer cells
//! and three states. [`downsample`] maps each coarse cell to the fine cells it covers:
//! occupied if any of them is at or above the occupied threshold, else free if any is at or
//! below the free threshold, else unknown. Taking "any occupied" keeps thin walls and shelf
//! faces closed at the coarse resolution.

use crate::occupancy_grid::GridReader;

/// What the map says about a cell.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CellState {
    /// Never observed (or observed both ways equally).
    #[default]
    Unknown,
    /// Observed free.
    Free,
    /// Observed occupied.
    Occupied,
}

/// Why a planning grid cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanningGridError {
    /// Width or height is zero, or their product overflows.
    BadSize,
    /// The cell slice is shorter than `width · height`.
    SliceTooShort {
        /// Cells needed.
        needed: usize,
        /// Cells given.
        given: usize,
    },
    /// Resolution not finite and > 0, or origin not finite.
    BadGeometry,
    /// The downsampling factor is zero or the thresholds are inverted.
    BadParams,
}

/// A rectangular grid of cell states over a caller's slice, row-major (x fastest): cell
/// `(cx, cy)` is `cells[cy · width + cx]` and covers world `[origin + c · resolution,
/// origin + (c + 1) · resolution)` on each axis.
///
/// Invariant: `width ≥ 1`, `height ≥ 1`, `width · height ≤ cells.len()` (no overflow),
/// `resolution` finite and > 0, `origin` finite. Checked by [`PlanningGrid::is_valid`].
#[derive(Clone, Copy, Debug)]
pub struct PlanningGrid<'a> {
    cells: &'a [CellState],
    width: u32,
    height: u32,
    resolution: f32,
    origin: [f32; 2],
}

impl<'a> PlanningGrid<'a> {
    /// A grid over `cells`.
    ///
    /// # Errors
    /// [`PlanningGridError`] when the invariant would not hold.
    pub fn new(
        cells: &'a [CellState],
        width: u32,
        height: u32,
        resolution: f32,
        origin: [f32; 2],
    ) -> Result<Self, PlanningGridError> {
        let needed = cell_count(width, height).ok_or(PlanningGridError::BadSize)?;
        if cells.len() < needed {
            return Err(PlanningGridError::SliceTooShort {
                needed,
                given: cells.len(),
            });
        }
        let geometry_ok = resolution.is_finite()
            && resolution > 0.0
            && origin[0].is_finite()
            && origin[1].is_finite();
        if !geometry_ok {
            return Err(PlanningGridError::BadGeometry);
        }
        Ok(PlanningGrid {
            cells,
            width,
            height,
            resolution,
            origin,
        })
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        cell_count(self.width, self.height).is_some_and(|n| n <= self.cells.len())
            && self.resolution.is_finite()
            && self.resolution > 0.0
            && self.origin[0].is_finite()
            && self.origin[1].is_finite()
    }

    /// Cells along x.
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Cells along y.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Cell side (m).
    #[must_use]
    pub fn resolution(&self) -> f32 {
        self.resolution
    }

    /// World position of the corner of cell (0, 0) (m).
    #[must_use]
    pub fn origin(&self) -> [f32; 2] {
        self.origin
    }

    /// Index of a cell in the slice, `None` outside the grid.
    #[must_use]
    pub fn index(&self, cx: u32, cy: u32) -> Option<usize> {
        if cx >= self.width || cy >= self.height {
            return None;
        }
        // Both factors are below width/height, whose product fits (invariant).
        (cy as usize)
            .checked_mul(self.width as usize)?
            .checked_add(cx as usize)
    }

    /// The state of a cell; [`CellState::Unknown`] outside the grid.
    #[must_use]
    pub fn state(&self, cx: u32, cy: u32) -> CellState {
        self.index(cx, cy)
            .and_then(|i| self.cells.get(i))
            .copied()
            .unwrap_or(CellState::Unknown)
    }

    /// The state at signed coordinates; [`CellState::Unknown`] outside (and for negatives).
    #[must_use]
    pub fn state_i(&self, cx: i64, cy: i64) -> CellState {
        match (u32::try_from(cx), u32::try_from(cy)) {
            (Ok(x), Ok(y)) => self.state(x, y),
            _ => CellState::Unknown,
        }
    }

    /// The cell holding world point `p`, `None` outside the grid or for a non-finite point.
    #[must_use]
    pub fn cell_of(&self, p: [f32; 2]) -> Option<(u32, u32)> {
        let fx = libm::floorf((p[0] - self.origin[0]) / self.resolution);
        let fy = libm::floorf((p[1] - self.origin[1]) / self.resolution);
        // NaN fails the comparisons. The upper bound is checked on the integers: `width as
        // f32` rounds for widths above 2²⁴, which would turn away points of the last cells.
        // A float cast to u32 saturates (2³² and above give u32::MAX ≥ width, also refused).
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (cx, cy) = (fx as u32, fy as u32);
        (cx < self.width && cy < self.height).then_some((cx, cy))
    }

    /// World position of a cell's centre (m).
    #[must_use]
    pub fn center(&self, cx: u32, cy: u32) -> [f32; 2] {
        [
            self.origin[0] + (cx as f32 + 0.5) * self.resolution,
            self.origin[1] + (cy as f32 + 0.5) * self.resolution,
        ]
    }

    /// The cells, row-major.
    #[must_use]
    pub fn cells(&self) -> &'a [CellState] {
        self.cells
    }
}

fn cell_count(width: u32, height: u32) -> Option<usize> {
    if width == 0 || height == 0 {
        return None;
    }
    (width as usize).checked_mul(height as usize)
}

/// How [`downsample`] reads the fine grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DownsampleParams {
    /// Fine cells per coarse cell side, ≥ 1.
    pub factor: u32,
    /// Stored log-odds at or above which a fine cell is occupied; > 0, so a cell never
    /// observed (log-odds 0) is not occupied.
    pub occupied_at: i8,
    /// Stored log-odds at or below which a fine cell is free; < 0, so a cell never observed is
    /// not free (exploration must not take unknown space for free space).
    pub free_at: i8,
}

impl Default for DownsampleParams {
    /// 2 × 2 fine cells per coarse cell (10 cm from the filter's 5 cm); occupied from
    /// probability ≈ 0.65 (log-odds 0.6), free below ≈ 0.4 (log-odds −0.4).
    fn default() -> Self {
        DownsampleParams {
            factor: 2,
            occupied_at: 12,
            free_at: -8,
        }
    }
}

/// Cuts the fine grid over the window whose lower-left fine cell is `(x0, y0)` into `out`,
/// `width × height` coarse cells of `factor` fine cells each, and returns the coarse grid.
/// Fine cells outside the map read as unknown.
///
/// Cost: `width · height · factor²` cell reads.
///
/// # Errors
/// [`PlanningGridError`] for bad parameters or an `out` shorter than `width · height`.
pub fn downsample<'o>(
    reader: &GridReader<'_, '_>,
    x0: u32,
    y0: u32,
    width: u32,
    height: u32,
    params: &DownsampleParams,
    out: &'o mut [CellState],
) -> Result<PlanningGrid<'o>, PlanningGridError> {
    if params.factor == 0 || params.free_at >= 0 || params.occupied_at <= 0 {
        return Err(PlanningGridError::BadParams);
    }
    let needed = cell_count(width, height).ok_or(PlanningGridError::BadSize)?;
    if out.len() < needed {
        return Err(PlanningGridError::SliceTooShort {
            needed,
            given: out.len(),
        });
    }
    let layout = reader.layout();
    let res = layout.resolution() * params.factor as f32;
    let o = layout.origin();
    let origin = [
        o[0] + x0 as f32 * layout.resolution(),
        o[1] + y0 as f32 * layout.resolution(),
    ];
    let f = params.factor;
    for cy in 0..height {
        for cx in 0..width {
            let mut any_free = false;
            let mut any_occupied = false;
            for j in 0..f {
                for i in 0..f {
                    let fx = x0.saturating_add(cx.saturating_mul(f)).saturating_add(i);
                    let fy = y0.saturating_add(cy.saturating_mul(f)).saturating_add(j);
                    let l = reader.log_odds(fx, fy);
                    any_occupied |= l >= params.occupied_at;
                    any_free |= l <= params.free_at;
                }
            }
            let s = if any_occupied {
                CellState::Occupied
            } else if any_free {
                CellState::Free
            } else {
                CellState::Unknown
            };
            // cx < width and cy < height, so the index is below `needed` ≤ out.len().
            let k = (cy as usize)
                .saturating_mul(width as usize)
                .saturating_add(cx as usize);
            if let Some(slot) = out.get_mut(k) {
                *slot = s;
            }
        }
    }
    PlanningGrid::new(out, width, height, res, origin)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::occupancy_grid::{GridLayout, ProbabilityLut};
    use crate::rng::SlamRng;
    use crate::tile_arena::{TileArena, TileRef, UNKNOWN_TILE};
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn cell_of_and_center_round_trip() {
        let cells = [CellState::Free; 12];
        let g = PlanningGrid::new(&cells, 4, 3, 0.5, [-1.0, 2.0]).unwrap();
        assert!(g.is_valid());
        for cy in 0..3 {
            for cx in 0..4 {
                assert_eq!(g.cell_of(g.center(cx, cy)), Some((cx, cy)));
            }
        }
        assert_eq!(g.cell_of([f32::NAN, 2.1]), None);
        assert_eq!(g.cell_of([1.0, 2.1]), None);
        assert_eq!(g.cell_of([-1.01, 2.1]), None);
        assert_eq!(g.state(4, 0), CellState::Unknown);
        assert_eq!(g.state_i(-1, 0), CellState::Unknown);
    }

    #[test]
    fn bad_grids_are_refused() {
        let cells = [CellState::Free; 4];
        assert_eq!(
            PlanningGrid::new(&cells, 0, 3, 1.0, [0.0; 2]).err(),
            Some(PlanningGridError::BadSize)
        );
        assert!(matches!(
            PlanningGrid::new(&cells, 3, 3, 1.0, [0.0; 2]),
            Err(PlanningGridError::SliceTooShort {
                needed: 9,
                given: 4
            })
        ));
        assert_eq!(
            PlanningGrid::new(&cells, 2, 2, f32::NAN, [0.0; 2]).err(),
            Some(PlanningGridError::BadGeometry)
        );
    }

    fn state() -> impl Strategy<Value = CellState> {
        prop_oneof![
            Just(CellState::Unknown),
            Just(CellState::Free),
            Just(CellState::Occupied)
        ]
    }

    /// Any float: usual values, huge, tiny, zero, negative and non-finite.
    fn any_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            4 => -10.0f32..10.0,
            2 => (-38.0f32..38.0, any::<bool>()).prop_map(|(e, neg)| {
                let m = libm::powf(10.0, e);
                if neg { -m } else { m }
            }),
            1 => prop_oneof![
                Just(f32::NAN),
                Just(f32::INFINITY),
                Just(f32::NEG_INFINITY),
                Just(0.0f32),
                Just(-0.0f32),
                Just(f32::MAX),
                Just(1e-45f32),
            ],
        ]
    }

    /// A valid grid's parameters: sizes up to 64 × 64, resolution from 1 mm to 1 km, origin
    /// within 2¹⁶ cells of zero (where `f32` still resolves a cell to 1/128 of its side).
    fn grid_params() -> impl Strategy<Value = (u32, u32, f32, [f32; 2])> {
        (
            1u32..=64,
            1u32..=64,
            -3.0f32..3.0,
            -1.0f32..1.0,
            -1.0f32..1.0,
        )
            .prop_map(|(w, h, e, ox, oy)| {
                let res = libm::powf(10.0, e);
                (w, h, res, [ox * 65_536.0 * res, oy * 65_536.0 * res])
            })
    }

    proptest! {
        /// `new` accepts exactly the grids of the Invariant (at least one cell each way, a
        /// slice long enough, finite positive resolution and finite origin), checked in that
        /// order, and what it accepts is `is_valid`.
        #[test]
        fn new_accepts_exactly_the_invariant(
            w in prop_oneof![0u32..12, any::<u32>()],
            h in prop_oneof![0u32..12, any::<u32>()],
            len in 0usize..150,
            res in any_f32(),
            ox in any_f32(),
            oy in any_f32(),
        ) {
            let cells = vec![CellState::Unknown; len];
            let got = PlanningGrid::new(&cells, w, h, res, [ox, oy]);
            let needed = u64::from(w) * u64::from(h);
            if w == 0 || h == 0 {
                prop_assert_eq!(got.err(), Some(PlanningGridError::BadSize));
            } else if needed > len as u64 {
                let needed = needed as usize;
                let short = PlanningGridError::SliceTooShort { needed, given: len };
                prop_assert_eq!(got.err(), Some(short));
            } else if !(res.is_finite() && res > 0.0 && ox.is_finite() && oy.is_finite()) {
                prop_assert_eq!(got.err(), Some(PlanningGridError::BadGeometry));
            } else {
                let g = got.unwrap();
                prop_assert!(g.is_valid());
                let geometry = (g.width(), g.height(), g.resolution(), g.origin());
                prop_assert_eq!(geometry, (w, h, res, [ox, oy]));
            }
        }

        /// `index` is row-major (`cy · width + cx`) and inside the slice for every cell of the
        /// grid, `None` for any coordinate outside; `state` and `state_i` read that entry, and
        /// read `Unknown` outside (negative coordinates included).
        #[test]
        fn index_is_row_major_and_inside_the_slice(
            (w, h, res, origin) in grid_params(),
            extra in 0usize..5,
            fill in proptest::collection::vec(state(), 64 * 64 + 5),
            cx in prop_oneof![0u32..80, any::<u32>()],
            cy in prop_oneof![0u32..80, any::<u32>()],
            sx in prop_oneof![-5i64..80, any::<i64>()],
            sy in prop_oneof![-5i64..80, any::<i64>()],
        ) {
            let n = (w * h) as usize + extra;
            let cells = &fill[..n];
            let g = PlanningGrid::new(cells, w, h, res, origin).unwrap();
            match g.index(cx, cy) {
                Some(i) => {
                    prop_assert!(cx < w && cy < h);
                    prop_assert_eq!(i, (cy * w + cx) as usize);
                    prop_assert!(i < (w * h) as usize);
                    prop_assert_eq!(g.state(cx, cy), cells[i]);
                }
                None => {
                    prop_assert!(cx >= w || cy >= h);
                    prop_assert_eq!(g.state(cx, cy), CellState::Unknown);
                }
            }
            let want = if (0..i64::from(w)).contains(&sx) && (0..i64::from(h)).contains(&sy) {
                cells[(sy * i64::from(w) + sx) as usize]
            } else {
                CellState::Unknown
            };
            prop_assert_eq!(g.state_i(sx, sy), want);
        }

        /// Every cell's centre maps back to that cell.
        #[test]
        fn every_centre_maps_back_to_its_cell(
            (w, h, res, origin) in grid_params(),
            cx in any::<u32>(),
            cy in any::<u32>(),
        ) {
            let cells = vec![CellState::Free; (w * h) as usize];
            let g = PlanningGrid::new(&cells, w, h, res, origin).unwrap();
            let (cx, cy) = (cx % w, cy % h);
            prop_assert_eq!(g.cell_of(g.center(cx, cy)), Some((cx, cy)));
        }

        /// For any point (NaN, ±∞ and huge ones included), `cell_of` gives either `None` or a
        /// cell of the grid that holds the point (to `f32` rounding); non-finite points give
        /// `None`, and points well inside the grid are always found.
        #[test]
        fn cell_of_finds_the_cell_that_holds_the_point(
            (w, h, res, origin) in grid_params(),
            p in (any_f32(), any_f32()),
            inside in (0.01f64..0.99, 0.01f64..0.99),
        ) {
            let cells = vec![CellState::Free; (w * h) as usize];
            let g = PlanningGrid::new(&cells, w, h, res, origin).unwrap();
            let p = [p.0, p.1];
            let local = |k: usize| (f64::from(p[k]) - f64::from(origin[k])) / f64::from(res);
            match g.cell_of(p) {
                Some((cx, cy)) => {
                    prop_assert!(cx < w && cy < h);
                    prop_assert!(g.index(cx, cy).is_some());
                    for (k, c) in [(0, cx), (1, cy)] {
                        let l = local(k);
                        // Rounding of `p − origin` and of the division, in cells.
                        let tol = 1e-5 * (1.0 + l.abs())
                            + f64::from(origin[k]).abs() / f64::from(res) * 1e-6;
                        let c = f64::from(c);
                        prop_assert!(l >= c - tol && l < c + 1.0 + tol, "{}: {} in {}", k, l, c);
                    }
                }
                None => {
                    let l = [local(0), local(1)];
                    let within = |v: f64, n: u32| v > 0.01 && v < f64::from(n) - 0.01;
                    let well_inside = within(l[0], w) && within(l[1], h);
                    let finite = p.iter().all(|v| v.is_finite());
                    prop_assert!(!(well_inside && finite), "{:?} ({:?}) not found", p, l);
                }
            }
            let q = [
                (f64::from(origin[0]) + inside.0 * f64::from(w) * f64::from(res)) as f32,
                (f64::from(origin[1]) + inside.1 * f64::from(h) * f64::from(res)) as f32,
            ];
            prop_assert!(g.cell_of(q).is_some());
            prop_assert_eq!(g.cell_of([f32::NAN, q[1]]), None);
            prop_assert_eq!(g.cell_of([q[0], f32::INFINITY]), None);
            prop_assert_eq!(g.cell_of([f32::NEG_INFINITY, q[1]]), None);
        }
    }

    /// A fine grid of `tiles_x × tiles_y` tiles at 5 cm around `center`: each tile (in table
    /// order) left unallocated (kind 0), allocated and unknown (1), or filled with log-odds,
    /// half of them 0 and the rest any `i8`, drawn from `seed` (2).
    #[derive(Clone, Debug)]
    struct FineGrid {
        tiles_x: u32,
        tiles_y: u32,
        center: [f32; 2],
        kinds: Vec<u8>,
        seed: u64,
    }

    impl FineGrid {
        /// 2 × 2 tiles, two of them never allocated and two allocated but never written: a map
        /// with no observation in it.
        fn unobserved() -> Self {
            FineGrid {
                tiles_x: 2,
                tiles_y: 2,
                center: [0.0, 0.0],
                kinds: vec![0, 1, 0, 1],
                seed: 0,
            }
        }

        fn layout(&self) -> GridLayout {
            let side = 32.0 * 0.05;
            GridLayout::new(
                0.05,
                self.center,
                (self.tiles_x as f32 - 0.5) * side,
                (self.tiles_y as f32 - 0.5) * side,
            )
            .unwrap()
        }

        /// Runs `f` with a reader over the filled grid.
        fn with_reader<R>(&self, f: impl FnOnce(&GridReader<'_, '_>) -> R) -> R {
            let layout = self.layout();
            let n = layout.tile_count();
            let (mut tiles, mut refs, mut free) =
                (vec![UNKNOWN_TILE; n], vec![0u32; n], vec![0u32; n]);
            let mut arena = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
            let mut table = vec![TileRef::NONE; n];
            let mut rng = SlamRng::from_seed(self.seed);
            for (slot, &kind) in table.iter_mut().zip(&self.kinds) {
                if kind == 0 {
                    continue;
                }
                let i = arena.make_unique(slot).unwrap();
                if kind == 2 {
                    for c in arena.cells_mut(i).unwrap().iter_mut() {
                        let r = rng.next_u32();
                        *c = if r & 1 == 0 { 0 } else { (r >> 8) as u8 as i8 };
                    }
                }
            }
            let lut = ProbabilityLut::new();
            let reader = GridReader::new(&layout, &arena, &table, &lut);
            f(&reader)
        }
    }

    /// A fine grid of 1 to 3 tiles per side around a random centre.
    fn fine_grid() -> impl Strategy<Value = FineGrid> {
        (
            1u32..=3,
            1u32..=3,
            -50.0f32..50.0,
            -50.0f32..50.0,
            any::<u64>(),
        )
            .prop_flat_map(|(tx, ty, x, y, seed)| {
                proptest::collection::vec(0u8..3, (tx * ty) as usize).prop_map(move |kinds| {
                    FineGrid {
                        tiles_x: tx,
                        tiles_y: ty,
                        center: [x, y],
                        kinds,
                        seed,
                    }
                })
            })
    }

    /// Accepted thresholds: `free_at < 0 < occupied_at`, anywhere in the `i8` range.
    fn thresholds() -> impl Strategy<Value = (i8, i8)> {
        (i8::MIN..0, 1i8..=i8::MAX)
    }

    proptest! {
        /// `downsample` keeps the rule of the module: a coarse cell is occupied if any fine
        /// cell it covers is at or above `occupied_at` (so one occupied fine cell closes it),
        /// else free if any is at or below `free_at`, else unknown — read through the grid's
        /// own reader, outside the map included. The result is a valid grid of the size asked
        /// for, cells `factor` times the fine side, each coarse centre inside the fine cells it
        /// covers.
        #[test]
        fn downsample_follows_the_any_occupied_rule(
            fine in fine_grid(),
            (free_at, occupied_at) in thresholds(),
            factor in 1u32..=6,
            (w, h) in (1u32..=24, 1u32..=24),
            (x0, y0) in (0u32..140, 0u32..140),
        ) {
            let params = DownsampleParams { factor, occupied_at, free_at };
            let layout = fine.layout();
            let mut out = vec![CellState::Unknown; (w * h) as usize];
            fine.with_reader(|reader| -> Result<(), TestCaseError> {
                let g = downsample(reader, x0, y0, w, h, &params, &mut out).unwrap();
                prop_assert!(g.is_valid());
                prop_assert_eq!((g.width(), g.height()), (w, h));
                let coarse = layout.resolution() * factor as f32;
                prop_assert!((g.resolution() / coarse - 1.0).abs() < 1e-6);
                for cy in 0..h {
                    for cx in 0..w {
                        let (mut occ, mut free) = (false, false);
                        for j in 0..factor {
                            for i in 0..factor {
                                let l = reader.log_odds(x0 + cx * factor + i, y0 + cy * factor + j);
                                occ |= l >= occupied_at;
                                free |= l <= free_at;
                            }
                        }
                        let want = if occ {
                            CellState::Occupied
                        } else if free {
                            CellState::Free
                        } else {
                            CellState::Unknown
                        };
                        prop_assert_eq!(g.state(cx, cy), want, "coarse ({}, {})", cx, cy);
                        if let Some((fx, fy)) = layout.cell_of(g.center(cx, cy)) {
                            let xs = x0 + cx * factor..x0 + (cx + 1) * factor;
                            let ys = y0 + cy * factor..y0 + (cy + 1) * factor;
                            prop_assert!(xs.contains(&fx), "x {} for coarse {}", fx, cx);
                            prop_assert!(ys.contains(&fy), "y {} for coarse {}", fy, cy);
                        }
                    }
                }
                Ok(())
            })?;
        }

        /// Requests that break the parameters' rules (factor 0, `free_at ≥ 0`, `occupied_at ≤ 0`), an
        /// empty window, or an output shorter than the window are refused with their own
        /// error, in that order, before any cell of the output is written.
        #[test]
        fn downsample_refuses_bad_requests(
            fine in fine_grid(),
            factor in 0u32..4,
            (free_at, occupied_at) in (any::<i8>(), any::<i8>()),
            (w, h) in (0u32..10, 0u32..10),
            len in 0usize..120,
        ) {
            let params = DownsampleParams { factor, occupied_at, free_at };
            let mut out = vec![CellState::Occupied; len];
            let got = fine.with_reader(|reader| {
                downsample(reader, 0, 0, w, h, &params, &mut out).map(|g| g.is_valid())
            });
            let needed = (w * h) as usize;
            if factor == 0 || free_at >= 0 || occupied_at <= 0 {
                prop_assert_eq!(got, Err(PlanningGridError::BadParams));
            } else if w == 0 || h == 0 {
                prop_assert_eq!(got, Err(PlanningGridError::BadSize));
            } else if len < needed {
                prop_assert_eq!(got, Err(PlanningGridError::SliceTooShort { needed, given: len }));
            } else {
                prop_assert_eq!(got, Ok(true));
                return Ok(());
            }
            prop_assert!(out.iter().all(|&c| c == CellState::Occupied));
        }

        /// With thresholds on either side of 0 (as the defaults are), a map nobody has observed
        /// and the space outside the map come out unknown: exploration cannot mistake them for
        /// free space.
        #[test]
        fn unobserved_space_is_unknown(
            free_at in -128i8..0,
            occupied_at in 1i8..=127,
            factor in 1u32..=4,
            (x0, y0) in (0u32..200, 0u32..200),
        ) {
            let fine = FineGrid::unobserved();
            let params = DownsampleParams { factor, occupied_at, free_at };
            let mut out = vec![CellState::Occupied; 100];
            let all_unknown = fine.with_reader(|reader| {
                let g = downsample(reader, x0, y0, 10, 10, &params, &mut out).unwrap();
                g.cells().iter().all(|&c| c == CellState::Unknown)
            });
            prop_assert!(all_unknown);
        }

        /// The same for every pair of thresholds that `downsample` accepts.
        #[test]
        fn unobserved_space_is_unknown_for_any_accepted_thresholds(
            (free_at, occupied_at) in thresholds(),
            factor in 1u32..=4,
        ) {
            // Regression: DownsampleParams { factor: 1, occupied_at: 1, free_at: 0 } over a
            // map with no observation gives every coarse cell `Free` (and outside the map too,
            // contrary to "fine cells outside the map read as unknown"); occupied_at: 0,
            // free_at: -1 gives every cell `Occupied`.
            let fine = FineGrid::unobserved();
            let params = DownsampleParams { factor, occupied_at, free_at };
            let mut out = vec![CellState::Occupied; 100];
            let states = fine.with_reader(|reader| {
                let g = downsample(reader, 0, 0, 10, 10, &params, &mut out).unwrap();
                g.cells().to_vec()
            });
            let unknown = states.iter().all(|&c| c == CellState::Unknown);
            prop_assert!(unknown, "{:?} gives {:?}", params, states[0]);
        }
    }
}
