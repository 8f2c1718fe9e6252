//! The occupancy grid `M_occ` of Eq. (9) and Algorithm 1's `integrateScan`.
//!
//! Cells hold scaled log-odds of occupancy in an `i8` (unknown = 0). A particle's grid is a
//! table of [`TileRef`]s over a shared [`TileArena`]; its extent is fixed by a [`GridLayout`]
//! chosen when the filter starts, and a beam that would reach past it is an error naming the
//! extent that is needed, never a silent clip.

use crate::geometry::Pose2;
use crate::laser_scan::{BeamClass, LaserScan};
use crate::tile_arena::{ArenaError, TILE_MASK, TILE_SHIFT, TILE_SIDE, Tile, TileArena, TileRef};

/// Real log-odds per unit of the stored `i8` (so ±127 is ±6.35, probability 0.0017 / 0.9983).
pub const LOG_ODDS_UNIT: f32 = 0.05;

/// Fixed geometry shared by every particle's grid: origin, resolution and extent in tiles.
///
/// Invariant: `resolution` finite and > 0, `origin` finite, `1 ≤ tiles_x, tiles_y` and
/// `tiles_x · TILE_SIDE`, `tiles_y · TILE_SIDE` ≤ 2²⁰ cells, so every cell coordinate and
/// every tile index fits an `i32` with room to spare. Checked by [`GridLayout::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridLayout {
    resolution: f32,
    inv_resolution: f32,
    origin: [f32; 2],
    tiles_x: u32,
    tiles_y: u32,
}

/// Largest grid side in cells.
pub const MAX_GRID_CELLS_PER_SIDE: u32 = 1 << 20;

/// Errors of the occupancy grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GridError {
    /// Resolution or extent not positive and finite, or more than
    /// [`MAX_GRID_CELLS_PER_SIDE`] cells per side.
    BadLayout,
    /// The tile table given for a particle has the wrong length.
    BadTable,
    /// A beam reaches outside the map. The map would need to span at least
    /// `[needed_min, needed_max]` (world metres) around its current extent.
    OutOfBounds {
        /// Lower-left corner the map would need (m).
        needed_min: [f32; 2],
        /// Upper-right corner the map would need (m).
        needed_max: [f32; 2],
        /// The map's current lower-left corner (m).
        map_min: [f32; 2],
        /// The map's current upper-right corner (m).
        map_max: [f32; 2],
    },
    /// The tile arena failed (full: the map needs more tiles than it was given).
    Arena(ArenaError),
    /// The update parameters break their invariant ([`GridUpdateParams::is_valid`]).
    BadParams,
}

impl From<ArenaError> for GridError {
    fn from(e: ArenaError) -> Self {
        GridError::Arena(e)
    }
}

impl GridLayout {
    /// A layout of at least `width_m × height_m` centred on `center`, rounded up to whole tiles.
    pub fn new(
        resolution: f32,
        center: [f32; 2],
        width_m: f32,
        height_m: f32,
    ) -> Result<Self, GridError> {
        if !(resolution.is_finite()
            && resolution > 0.0
            && width_m.is_finite()
            && width_m > 0.0
            && height_m.is_finite()
            && height_m > 0.0
            && center[0].is_finite()
            && center[1].is_finite())
        {
            return Err(GridError::BadLayout);
        }
        let tile_m = resolution * TILE_SIDE as f32;
        let tiles = |extent: f32| -> Result<u32, GridError> {
            let n = libm::ceilf(extent / tile_m);
            let max_tiles = (MAX_GRID_CELLS_PER_SIDE >> TILE_SHIFT) as f32;
            if !(n >= 1.0 && n <= max_tiles) {
                return Err(GridError::BadLayout);
            }
            Ok(n as u32)
        };
        let tiles_x = tiles(width_m)?;
        let tiles_y = tiles(height_m)?;
        let origin = [
            center[0] - 0.5 * tiles_x as f32 * tile_m,
            center[1] - 0.5 * tiles_y as f32 * tile_m,
        ];
        let layout = GridLayout {
            resolution,
            inv_resolution: 1.0 / resolution,
            origin,
            tiles_x,
            tiles_y,
        };
        if layout.is_valid() {
            Ok(layout)
        } else {
            Err(GridError::BadLayout)
        }
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let max_tiles = MAX_GRID_CELLS_PER_SIDE >> TILE_SHIFT;
        self.resolution.is_finite()
            && self.resolution > 0.0
            && self.inv_resolution.is_finite()
            && self.origin[0].is_finite()
            && self.origin[1].is_finite()
            && (1..=max_tiles).contains(&self.tiles_x)
            && (1..=max_tiles).contains(&self.tiles_y)
    }

    /// Cell side (m).
    #[must_use]
    pub fn resolution(&self) -> f32 {
        self.resolution
    }

    /// World coordinates of the lower-left corner of cell (0, 0).
    #[must_use]
    pub fn origin(&self) -> [f32; 2] {
        self.origin
    }

    /// Cells along x.
    #[must_use]
    pub fn cells_x(&self) -> u32 {
        self.tiles_x << TILE_SHIFT
    }

    /// Cells along y.
    #[must_use]
    pub fn cells_y(&self) -> u32 {
        self.tiles_y << TILE_SHIFT
    }

    /// Tiles along x.
    #[must_use]
    pub fn tiles_x(&self) -> u32 {
        self.tiles_x
    }

    /// Tiles along y.
    #[must_use]
    pub fn tiles_y(&self) -> u32 {
        self.tiles_y
    }

    /// Length of a particle's tile table.
    #[must_use]
    pub fn tile_count(&self) -> usize {
        (self.tiles_x as usize).saturating_mul(self.tiles_y as usize)
    }

    /// Upper-right corner of the map (m).
    #[must_use]
    pub fn max_corner(&self) -> [f32; 2] {
        [
            self.origin[0] + self.cells_x() as f32 * self.resolution,
            self.origin[1] + self.cells_y() as f32 * self.resolution,
        ]
    }

    /// Continuous cell coordinates of a world point: cell (i, j) covers [i, i+1) × [j, j+1).
    #[must_use]
    pub fn to_cell_coords(&self, p: [f32; 2]) -> [f32; 2] {
        [
            (p[0] - self.origin[0]) * self.inv_resolution,
            (p[1] - self.origin[1]) * self.inv_resolution,
        ]
    }

    /// The cell containing a world point; `None` outside the map or for non-finite input.
    #[must_use]
    pub fn cell_of(&self, p: [f32; 2]) -> Option<(u32, u32)> {
        let c = self.to_cell_coords(p);
        // NaN fails both comparisons; the upper bounds are exact in f32 (≤ 2²⁰). For the
        // non-negative values that pass, truncation is the floor.
        if c[0] >= 0.0
            && c[1] >= 0.0
            && c[0] < self.cells_x() as f32
            && c[1] < self.cells_y() as f32
        {
            Some((c[0] as u32, c[1] as u32))
        } else {
            None
        }
    }

    /// Index into a particle's tile table of the tile holding cell (cx, cy), if in range.
    #[must_use]
    pub fn tile_index(&self, cx: u32, cy: u32) -> Option<usize> {
        let tx = cx >> TILE_SHIFT;
        let ty = cy >> TILE_SHIFT;
        if tx >= self.tiles_x || ty >= self.tiles_y {
            return None;
        }
        // tx < tiles_x, ty < tiles_y ≤ 2¹⁵: the product fits usize on every target.
        (ty as usize)
            .checked_mul(self.tiles_x as usize)
            .and_then(|row| row.checked_add(tx as usize))
    }
}

/// Most levels a map pyramid may have.
pub const MAX_LEVELS: usize = 4;

/// The layouts of one particle's map pyramid, as Hector SLAM keeps it: level `L` is a full
/// occupancy grid of cells `2^L` times the finest, integrated from the same scans, so a coarse
/// read costs what a fine one does. A particle's tile table holds the levels one after another.
///
/// Invariant: `1 ≤ levels ≤ MAX_LEVELS`, every used layout valid, `offsets` the running sums
/// of the levels' tile counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PyramidLayout {
    levels: usize,
    layouts: [GridLayout; MAX_LEVELS],
    offsets: [usize; MAX_LEVELS + 1],
}

impl PyramidLayout {
    /// A pyramid of `levels` grids of at least `width_m × height_m` around `center`, the finest
    /// at `resolution`.
    pub fn new(
        resolution: f32,
        center: [f32; 2],
        width_m: f32,
        height_m: f32,
        levels: usize,
    ) -> Result<Self, GridError> {
        if !(1..=MAX_LEVELS).contains(&levels) {
            return Err(GridError::BadLayout);
        }
        let finest = GridLayout::new(resolution, center, width_m, height_m)?;
        let mut layouts = [finest; MAX_LEVELS];
        let mut offsets = [0usize; MAX_LEVELS + 1];
        let mut scale = 1.0f32;
        for l in 0..levels {
            let layout = GridLayout::new(resolution * scale, center, width_m, height_m)?;
            if let Some(slot) = layouts.get_mut(l) {
                *slot = layout;
            }
            let prev = offsets.get(l).copied().unwrap_or(0);
            if let Some(next) = offsets.get_mut(l.saturating_add(1)) {
                *next = prev.saturating_add(layout.tile_count());
            }
            scale *= 2.0;
        }
        Ok(PyramidLayout {
            levels,
            layouts,
            offsets,
        })
    }

    /// Number of levels.
    #[must_use]
    pub fn levels(&self) -> usize {
        self.levels
    }

    /// The layout of a level (0 is the finest).
    #[must_use]
    pub fn layout(&self, level: usize) -> Option<&GridLayout> {
        if level < self.levels {
            self.layouts.get(level)
        } else {
            None
        }
    }

    /// Length of a particle's tile table (all levels).
    #[must_use]
    pub fn tile_count(&self) -> usize {
        self.offsets.get(self.levels).copied().unwrap_or(0)
    }

    /// The part of a particle's table that holds `level`.
    #[must_use]
    pub fn level_range(&self, level: usize) -> core::ops::Range<usize> {
        let a = self.offsets.get(level).copied().unwrap_or(0);
        let b = self
            .offsets
            .get(level.saturating_add(1))
            .copied()
            .unwrap_or(a);
        a..b
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        (1..=MAX_LEVELS).contains(&self.levels)
            && (0..self.levels).all(|l| {
                let r = self.level_range(l);
                self.layouts.get(l).is_some_and(|g| {
                    g.is_valid() && r.end.saturating_sub(r.start) == g.tile_count()
                })
            })
    }
}

/// Index of cell (cx, cy) inside its tile.
#[inline]
fn in_tile_offset(cx: u32, cy: u32) -> usize {
    (((cy & TILE_MASK) << TILE_SHIFT) | (cx & TILE_MASK)) as usize
}

/// The probability the scan matcher gives an unknown cell. Not ½: at the edge of the known map
/// that would make unknown space look more occupied than known free space, and pull the beams
/// that reach the edge outwards — a bias that grows with every update along a corridor.
/// Unknown reads as free, as Cartographer's probability grid does; only observed walls attract.
pub const UNKNOWN_MATCH_PROBABILITY: f32 = 0.0067;

/// Occupancy probability for every stored log-odds value: `1 / (1 + exp(−l · unit))`.
///
/// Invariant: entry `k` is the probability of the stored value `k − 128`, in (0, 1).
#[derive(Clone, Debug)]
pub struct ProbabilityLut {
    p: [f32; 256],
}

impl Default for ProbabilityLut {
    fn default() -> Self {
        Self::new()
    }
}

impl ProbabilityLut {
    /// Builds the table.
    #[must_use]
    pub fn new() -> Self {
        let mut p = [0.5f32; 256];
        for (k, v) in p.iter_mut().enumerate() {
            let l = (k as f32 - 128.0) * LOG_ODDS_UNIT;
            *v = 1.0 / (1.0 + libm::expf(-l));
        }
        if let Some(u) = p.get_mut(128) {
            *u = UNKNOWN_MATCH_PROBABILITY;
        }
        ProbabilityLut { p }
    }

    /// Probability of a stored log-odds value.
    #[inline]
    #[must_use]
    pub fn probability(&self, l: i8) -> f32 {
        // (l as u8) ^ 0x80 maps −128..=127 onto 0..=255.
        let k = ((l as u8) ^ 0x80) as usize;
        self.p.get(k).copied().unwrap_or(0.5)
    }
}

/// Read-only view of one particle's grid.
#[derive(Clone, Copy)]
pub struct GridReader<'g, 'a> {
    layout: &'g GridLayout,
    arena: &'g TileArena<'a>,
    table: &'g [TileRef],
    lut: &'g ProbabilityLut,
}

impl<'g, 'a> GridReader<'g, 'a> {
    /// A view of the grid given by `table`.
    #[must_use]
    pub fn new(
        layout: &'g GridLayout,
        arena: &'g TileArena<'a>,
        table: &'g [TileRef],
        lut: &'g ProbabilityLut,
    ) -> Self {
        GridReader {
            layout,
            arena,
            table,
            lut,
        }
    }

    /// The layout.
    #[must_use]
    pub fn layout(&self) -> &GridLayout {
        self.layout
    }

    /// Stored log-odds of a cell; 0 (unknown) outside the map.
    #[inline]
    #[must_use]
    pub fn log_odds(&self, cx: u32, cy: u32) -> i8 {
        self.layout
            .tile_index(cx, cy)
            .and_then(|t| self.table.get(t))
            .and_then(|&r| self.arena.tile_data(r))
            .and_then(|tile| tile.get(in_tile_offset(cx, cy)))
            .copied()
            .unwrap_or(0)
    }

    /// Occupancy probability of a cell (½ when unknown or outside).
    #[inline]
    #[must_use]
    pub fn probability(&self, cx: u32, cy: u32) -> f32 {
        self.lut.probability(self.log_odds(cx, cy))
    }

    /// The log-odds of the four cells (i, j), (i+1, j), (i, j+1), (i+1, j+1); unknown (0) outside
    /// the map. One tile lookup when the four share a tile (31 times in 32).
    #[inline(always)]
    fn quad(&self, i: i32, j: i32) -> [i8; 4] {
        let mask = TILE_MASK as i32;
        if i >= 0 && j >= 0 && (i & mask) != mask && (j & mask) != mask {
            let tile = self
                .layout
                .tile_index(i as u32, j as u32)
                .and_then(|t| self.table.get(t))
                .and_then(|&r| self.arena.tile_data(r));
            let Some(tile) = tile else {
                return [0; 4];
            };
            let base = in_tile_offset(i as u32, j as u32);
            let at = |o: usize| tile.get(base.wrapping_add(o)).copied().unwrap_or(0);
            return [at(0), at(1), at(TILE_SIDE), at(TILE_SIDE + 1)];
        }
        let cell = |x: i32, y: i32| {
            if x < 0 || y < 0 {
                0
            } else {
                self.log_odds(x as u32, y as u32)
            }
        };
        let (i1, j1) = (i.saturating_add(1), j.saturating_add(1));
        [cell(i, j), cell(i1, j), cell(i, j1), cell(i1, j1)]
    }

    /// The log-odds of the 4 × 4 fine cells `(i − 1 … i + 2) × (j − 1 … j + 2)`, row-major from
    /// the bottom; unknown (0) outside the map. One tile lookup when the block lies in one tile.
    #[inline(always)]
    fn block4(&self, i: i32, j: i32) -> [i8; 16] {
        let x0 = i.saturating_sub(1);
        let y0 = j.saturating_sub(1);
        let mask = TILE_MASK as i32;
        let mut out = [0i8; 16];
        // mask − 3 = 28: the four cells x0 … x0 + 3 share a tile.
        if x0 >= 0
            && y0 >= 0
            && (x0 & mask) <= mask.wrapping_sub(3)
            && (y0 & mask) <= mask.wrapping_sub(3)
        {
            let tile = self
                .layout
                .tile_index(x0 as u32, y0 as u32)
                .and_then(|t| self.table.get(t))
                .and_then(|&r| self.arena.tile_data(r));
            let Some(tile) = tile else {
                return out;
            };
            let base = in_tile_offset(x0 as u32, y0 as u32);
            for (r, row) in out.chunks_exact_mut(4).enumerate() {
                let start = base.wrapping_add(r << TILE_SHIFT);
                if let Some(src) = tile.get(start..start.wrapping_add(4)) {
                    row.copy_from_slice(src);
                }
            }
            return out;
        }
        // The block straddles tiles (or the map's edge): look each tile up once.
        let mut cached: (usize, Option<&Tile>) = (usize::MAX, None);
        for (k, o) in out.iter_mut().enumerate() {
            let x = x0.saturating_add((k & 3) as i32);
            let y = y0.saturating_add((k >> 2) as i32);
            if x < 0 || y < 0 {
                continue;
            }
            let Some(t) = self.layout.tile_index(x as u32, y as u32) else {
                continue;
            };
            if t != cached.0 {
                let tile = self.table.get(t).and_then(|&r| self.arena.tile_data(r));
                cached = (t, tile);
            }
            if let Some(tile) = cached.1 {
                *o = tile
                    .get(in_tile_offset(x as u32, y as u32))
                    .copied()
                    .unwrap_or(0);
            }
        }
        out
    }

    /// The occupancy probability at a world point as a uniform cubic B-spline over the fine
    /// cells, with its gradient per metre: `(M, ∂M/∂x, ∂M/∂y, known)`. Unlike bilinear
    /// interpolation, whose maxima sit on cell centres, the spline's ridge follows the balance of
    /// neighbouring cells, so a wall is located to a fraction of a cell; it is C², smooths the map
    /// over about half a cell and never overshoots [0, 1]. `known` is false when the 4 × 4 support
    /// is all unknown. This is the fine level of the scan matcher's map (Eq. 8).
    #[inline]
    #[must_use]
    pub fn spline(&self, p: [f32; 2]) -> (f32, f32, f32, bool) {
        let c = self.layout.to_cell_coords(p);
        let u = c[0] - 0.5;
        let v = c[1] - 0.5;
        let limit = MAX_GRID_CELLS_PER_SIDE as f32;
        if !(u >= -1.0 && v >= -1.0 && u < limit && v < limit) {
            return (UNKNOWN_MATCH_PROBABILITY, 0.0, 0.0, false);
        }
        let i = ((u + 1.0) as i32).saturating_sub(1);
        let j = ((v + 1.0) as i32).saturating_sub(1);
        let ([a0, a1, a2, a3], [da0, da1, da2, da3]) = bspline_weights(u - i as f32);
        let ([b0, b1, b2, b3], [db0, db1, db2, db3]) = bspline_weights(v - j as f32);
        let block = self.block4(i, j);
        let known = block.iter().any(|&l| l != 0);
        let [
            p00,
            p01,
            p02,
            p03,
            p10,
            p11,
            p12,
            p13,
            p20,
            p21,
            p22,
            p23,
            p30,
            p31,
            p32,
            p33,
        ] = block.map(|l| self.lut.probability(l));
        // Row sums of the x-weights (and their derivatives), then the y-weights.
        let row = |q0: f32, q1: f32, q2: f32, q3: f32| {
            (
                a0 * q0 + a1 * q1 + a2 * q2 + a3 * q3,
                da0 * q0 + da1 * q1 + da2 * q2 + da3 * q3,
            )
        };
        let (r0, d0) = row(p00, p01, p02, p03);
        let (r1, d1) = row(p10, p11, p12, p13);
        let (r2, d2) = row(p20, p21, p22, p23);
        let (r3, d3) = row(p30, p31, p32, p33);
        let m = b0 * r0 + b1 * r1 + b2 * r2 + b3 * r3;
        let du = b0 * d0 + b1 * d1 + b2 * d2 + b3 * d3;
        let dv = db0 * r0 + db1 * r1 + db2 * r2 + db3 * r3;
        let k = self.layout.inv_resolution;
        (m, du * k, dv * k, known)
    }

    /// Bilinear interpolation of the occupancy probability at a world point, with its gradient
    /// per metre: `(M, ∂M/∂x, ∂M/∂y, known)`, where `known` is false when all four cells are
    /// unknown. The smooth map of Hector SLAM, used on the coarse levels of the pyramid.
    #[inline]
    #[must_use]
    pub fn interpolate(&self, p: [f32; 2]) -> (f32, f32, f32, bool) {
        let c = self.layout.to_cell_coords(p);
        // Cell centres sit at integer + ½.
        let u = c[0] - 0.5;
        let v = c[1] - 0.5;
        let limit = MAX_GRID_CELLS_PER_SIDE as f32;
        // Also false for NaN.
        if !(u >= -1.0 && v >= -1.0 && u < limit && v < limit) {
            return (UNKNOWN_MATCH_PROBABILITY, 0.0, 0.0, false);
        }
        // floor for u ≥ −1 by truncation of u + 1 (non-negative), exact in range.
        let i = ((u + 1.0) as i32).saturating_sub(1);
        let j = ((v + 1.0) as i32).saturating_sub(1);
        let ax = u - i as f32;
        let ay = v - j as f32;
        let q = self.quad(i, j);
        let known = q.iter().any(|&l| l != 0);
        let [m00, m10, m01, m11] = q.map(|l| self.lut.probability(l));
        let m = (1.0 - ay) * ((1.0 - ax) * m00 + ax * m10) + ay * ((1.0 - ax) * m01 + ax * m11);
        let du = (1.0 - ay) * (m10 - m00) + ay * (m11 - m01);
        let dv = (1.0 - ax) * (m01 - m00) + ax * (m11 - m10);
        let k = self.layout.inv_resolution;
        (m, du * k, dv * k, known)
    }
}

/// Uniform cubic B-spline weights of the four nodes `−1, 0, 1, 2` at `t ∈ [0, 1)`, and their
/// derivatives in `t`.
#[inline(always)]
fn bspline_weights(t: f32) -> ([f32; 4], [f32; 4]) {
    const SIXTH: f32 = 1.0 / 6.0;
    let t2 = t * t;
    let t3 = t2 * t;
    let s = 1.0 - t;
    (
        [
            s * s * s * SIXTH,
            (3.0 * t3 - 6.0 * t2 + 4.0) * SIXTH,
            (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) * SIXTH,
            t3 * SIXTH,
        ],
        [
            -0.5 * s * s,
            1.5 * t2 - 2.0 * t,
            -1.5 * t2 + t + 0.5,
            0.5 * t2,
        ],
    )
}

/// Read-only views of every level of a particle's pyramid (`table` holds all levels), finest
/// first; `None` past the pyramid's levels.
#[must_use]
pub fn pyramid_readers<'g, 'a>(
    pyramid: &'g PyramidLayout,
    arena: &'g TileArena<'a>,
    table: &'g [TileRef],
    lut: &'g ProbabilityLut,
) -> [Option<GridReader<'g, 'a>>; MAX_LEVELS] {
    core::array::from_fn(|l| {
        let layout = pyramid.layout(l)?;
        let part = table.get(pyramid.level_range(l))?;
        Some(GridReader::new(layout, arena, part, lut))
    })
}

/// Parameters of the grid update, in stored log-odds units.
///
/// Invariant: `hit > 0`, `miss < 0`, `min < 0 < max`; ranges finite and ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridUpdateParams {
    /// Increment of the cell a beam ends in.
    pub hit: i8,
    /// Increment (negative) of each cell a beam crosses.
    pub miss: i8,
    /// Lower clamp.
    pub min: i8,
    /// Upper clamp.
    pub max: i8,
    /// Beams longer than this mark free space up to it and no hit (m).
    pub max_usable_range: f32,
    /// No-return beams mark free space up to this range (m); 0 disables.
    pub no_return_free_range: f32,
}

impl GridUpdateParams {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.hit > 0
            && self.miss < 0
            && self.min < 0
            && self.max > 0
            && self.max_usable_range.is_finite()
            && self.max_usable_range > 0.0
            && self.no_return_free_range.is_finite()
            && self.no_return_free_range >= 0.0
    }
}

/// What one `integrateScan` did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IntegrateStats {
    /// Cell updates applied (a cell crossed by two beams counts twice).
    pub cell_updates: u32,
    /// Beams that carved free space without a hit (too long, or no return).
    pub free_only_beams: u32,
}

/// One beam's ray in world cell coordinates.
#[derive(Clone, Copy)]
struct Ray {
    end: (u32, u32),
    /// Where its free space ends (exclusive): the endpoint, or short of it at grazing incidence.
    free_end: Option<(u32, u32)>,
    hit: bool,
    weight: f32,
}

/// Writes cells of one particle's grid through copy-on-write, caching the current tile.
struct GridWriter<'w, 'a> {
    layout: &'w GridLayout,
    arena: &'w mut TileArena<'a>,
    table: &'w mut [TileRef],
    cached_tile: usize,
    cached_index: usize,
    updates: u32,
}

impl GridWriter<'_, '_> {
    #[inline]
    fn add(&mut self, cx: u32, cy: u32, delta: i8, min: i8, max: i8) -> Result<(), GridError> {
        let t = self.layout.tile_index(cx, cy).ok_or(GridError::BadTable)?;
        if t != self.cached_tile {
            let slot = self.table.get_mut(t).ok_or(GridError::BadTable)?;
            self.cached_index = self.arena.make_unique(slot)?;
            self.cached_tile = t;
        }
        let cells = self
            .arena
            .cells_mut(self.cached_index)
            .ok_or(GridError::Arena(ArenaError::DanglingRef))?;
        if let Some(c) = cells.get_mut(in_tile_offset(cx, cy)) {
            // `max(min).min(max)`, not `clamp`: clamp panics when min > max. The callers
            // check `GridUpdateParams::is_valid` first, so min < 0 < max here anyway.
            *c = c.saturating_add(delta).max(min).min(max);
        }
        self.updates = self.updates.saturating_add(1);
        Ok(())
    }

    /// Applies `delta` to every cell from `start` up to but excluding `end` (Bresenham).
    fn trace_free(
        &mut self,
        start: (u32, u32),
        end: (u32, u32),
        delta: i8,
        min: i8,
        max: i8,
    ) -> Result<(), GridError> {
        // Coordinates are < 2²⁰, so these i32 values and their sums cannot overflow.
        let (x0, y0) = (start.0 as i32, start.1 as i32);
        let (x1, y1) = (end.0 as i32, end.1 as i32);
        let dx = x1.abs_diff(x0) as i32;
        let dy = 0i32.saturating_sub(y1.abs_diff(y0) as i32);
        let sx = if x0 < x1 { 1 } else { -1 };
        let sy = if y0 < y1 { 1 } else { -1 };
        let (mut x, mut y) = (x0, y0);
        let mut err = dx.saturating_add(dy);
        // Bresenham visits at most dx + |dy| + 1 cells.
        let bound = dx.saturating_sub(dy).saturating_add(1);
        for _ in 0..bound {
            if x == x1 && y == y1 {
                break;
            }
            self.add(x as u32, y as u32, delta, min, max)?;
            let e2 = err.saturating_mul(2);
            if e2 >= dy {
                err = err.saturating_add(dy);
                x = x.saturating_add(sx);
            }
            if e2 <= dx {
                err = err.saturating_add(dx);
                y = y.saturating_add(sy);
            }
        }
        Ok(())
    }
}

/// Neighbouring endpoints further apart than this are not taken as one surface (m).
const SURFACE_GAP: f32 = 10.0;
/// The smallest sine of incidence used: the margin is at most `cell / MIN_INCIDENCE_SIN`.
const MIN_INCIDENCE_SIN: f32 = 0.01;

/// How far before its endpoint a hit beam stops marking free space: `cell / sin α`, with `α`
/// the angle between the beam and the surface it hit (its tangent from the neighbouring
/// endpoints). A beam that grazes a wall runs within one cell of it for `cell / sin α` before
/// it ends; marking those cells free erodes the wall's near side, which moves the wall's
/// ridge behind the true surface — by more the more grazing the view — and biases every later
/// match (a corridor seen ahead looks wider than it is, and the heading drifts).
fn grazing_margin<const N: usize>(
    scan: &LaserScan<N>,
    i: usize,
    b: &crate::laser_scan::Beam,
    cell: f32,
) -> f32 {
    let end = |bb: &crate::laser_scan::Beam| [bb.range * bb.dir[0], bb.range * bb.dir[1]];
    let p = end(b);
    let near = |j: Option<usize>| -> Option<[f32; 2]> {
        let q = scan
            .beam(j?)
            .filter(|n| n.class == BeamClass::Hit)
            .map(|n| end(&n))?;
        (libm::hypotf(q[0] - p[0], q[1] - p[1]) < SURFACE_GAP).then_some(q)
    };
    let prev = near(i.checked_sub(1));
    let next = near(i.checked_add(1));
    let t = match (prev, next) {
        (Some(a), Some(c)) => [c[0] - a[0], c[1] - a[1]],
        (Some(a), None) => [p[0] - a[0], p[1] - a[1]],
        (None, Some(c)) => [c[0] - p[0], c[1] - p[1]],
        (None, None) => return cell,
    };
    let len = libm::hypotf(t[0], t[1]);
    if len.is_nan() || len <= 1e-6 {
        return cell;
    }
    let sin = libm::fabsf(b.dir[0] * t[1] - b.dir[1] * t[0]) / len;
    cell / sin.max(MIN_INCIDENCE_SIN)
}

/// Scales a stored increment by a beam weight in [0, 1], rounding to nearest.
#[inline]
fn weighted(step: i8, weight: f32) -> i8 {
    libm::roundf(f32::from(step) * weight) as i8
}

/// `integrateScan(M_occ, x_t, z_t)` of Algorithm 1: every beam lowers the log-odds of the cells
/// it crosses and raises the cell it ends in, each change scaled by the beam's weight. All
/// misses of a scan are applied before its hits, so a wall is not erased by the beams that
/// graze it. Before any cell changes, every ray is checked to lie inside the map: a scan that
/// does not fit changes nothing and returns [`GridError::OutOfBounds`].
pub fn integrate_scan<const N: usize>(
    layout: &GridLayout,
    arena: &mut TileArena<'_>,
    table: &mut [TileRef],
    pose: &Pose2,
    scan: &LaserScan<N>,
    params: &GridUpdateParams,
) -> Result<IntegrateStats, GridError> {
    if !params.is_valid() {
        return Err(GridError::BadParams);
    }
    if table.len() != layout.tile_count() {
        return Err(GridError::BadTable);
    }
    check_fits(layout, pose, scan, params)?;
    apply_scan(layout, arena, table, pose, scan, params)
}

/// `integrateScan` on every level of a pyramid (`table` holds all levels). Every level is
/// checked before any changes, so a scan that does not fit changes nothing.
pub fn integrate_scan_pyramid<const N: usize>(
    pyramid: &PyramidLayout,
    arena: &mut TileArena<'_>,
    table: &mut [TileRef],
    pose: &Pose2,
    scan: &LaserScan<N>,
    params: &GridUpdateParams,
) -> Result<IntegrateStats, GridError> {
    if !params.is_valid() {
        return Err(GridError::BadParams);
    }
    if table.len() != pyramid.tile_count() {
        return Err(GridError::BadTable);
    }
    for l in 0..pyramid.levels() {
        let layout = pyramid.layout(l).ok_or(GridError::BadLayout)?;
        check_fits(layout, pose, scan, params)?;
    }
    let mut total = IntegrateStats::default();
    for l in 0..pyramid.levels() {
        let layout = pyramid.layout(l).ok_or(GridError::BadLayout)?;
        let part = table
            .get_mut(pyramid.level_range(l))
            .ok_or(GridError::BadTable)?;
        let s = apply_scan(layout, arena, part, pose, scan, params)?;
        total.cell_updates = total.cell_updates.saturating_add(s.cell_updates);
        if l == 0 {
            total.free_only_beams = s.free_only_beams;
        }
    }
    Ok(total)
}

/// The ray of a beam: its length and whether it ends in a hit; `None` for beams the map does
/// not use.
fn ray_of(b: &crate::laser_scan::Beam, params: &GridUpdateParams) -> Option<(f32, bool)> {
    if b.weight <= 0.0 {
        return None;
    }
    match b.class {
        BeamClass::Hit if b.range <= params.max_usable_range => Some((b.range, true)),
        BeamClass::Hit => Some((params.max_usable_range, false)),
        BeamClass::NoReturn if params.no_return_free_range > 0.0 => Some((
            params.no_return_free_range.min(params.max_usable_range),
            false,
        )),
        _ => None,
    }
}

/// Checks that the sensor and every ray end lie in the map.
fn check_fits<const N: usize>(
    layout: &GridLayout,
    pose: &Pose2,
    scan: &LaserScan<N>,
    params: &GridUpdateParams,
) -> Result<(), GridError> {
    let origin_w = pose.transform_point(scan.origin());
    let mut lo = origin_w;
    let mut hi = origin_w;
    let mut fits = layout.cell_of(origin_w).is_some();
    for b in scan.beams() {
        if let Some((r, _)) = ray_of(&b, params) {
            let o = scan.origin();
            let e = pose.transform_point([o[0] + r * b.dir[0], o[1] + r * b.dir[1]]);
            lo = [lo[0].min(e[0]), lo[1].min(e[1])];
            hi = [hi[0].max(e[0]), hi[1].max(e[1])];
            if layout.cell_of(e).is_none() {
                fits = false;
            }
        }
    }
    if fits {
        Ok(())
    } else {
        Err(GridError::OutOfBounds {
            needed_min: lo,
            needed_max: hi,
            map_min: layout.origin(),
            map_max: layout.max_corner(),
        })
    }
}

/// Applies a scan that [`check_fits`] accepted.
fn apply_scan<const N: usize>(
    layout: &GridLayout,
    arena: &mut TileArena<'_>,
    table: &mut [TileRef],
    pose: &Pose2,
    scan: &LaserScan<N>,
    params: &GridUpdateParams,
) -> Result<IntegrateStats, GridError> {
    let mut stats = IntegrateStats::default();
    let start = layout
        .cell_of(pose.transform_point(scan.origin()))
        .ok_or(GridError::BadLayout)?;
    let mut w = GridWriter {
        layout,
        arena,
        table,
        cached_tile: usize::MAX,
        cached_index: 0,
        updates: 0,
    };
    let cell = layout.resolution();
    // Misses along every ray, then the hits.
    for pass_hits in [false, true] {
        for (i, b) in scan.beams().enumerate() {
            let Some((r, hit)) = ray_of(&b, params) else {
                continue;
            };
            let o = scan.origin();
            let e = pose.transform_point([o[0] + r * b.dir[0], o[1] + r * b.dir[1]]);
            let Some(end) = layout.cell_of(e) else {
                continue;
            };
            let free_end = if hit {
                let free = r - grazing_margin(scan, i, &b, cell);
                if free > 0.0 {
                    layout.cell_of(
                        pose.transform_point([o[0] + free * b.dir[0], o[1] + free * b.dir[1]]),
                    )
                } else {
                    None
                }
            } else {
                Some(end)
            };
            let ray = Ray {
                end,
                free_end,
                hit,
                weight: b.weight,
            };
            if pass_hits {
                if ray.hit {
                    let d = weighted(params.hit, ray.weight);
                    if d != 0 {
                        w.add(ray.end.0, ray.end.1, d, params.min, params.max)?;
                    }
                }
            } else {
                let d = weighted(params.miss, ray.weight);
                if let (Some(free_end), true) = (ray.free_end, d != 0) {
                    w.trace_free(start, free_end, d, params.min, params.max)?;
                }
                if !ray.hit {
                    stats.free_only_beams = stats.free_only_beams.saturating_add(1);
                }
            }
        }
    }
    stats.cell_updates = w.updates;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::laser_scan::{BeamReading, ScanGeometry};
    use crate::tile_arena::UNKNOWN_TILE;
    use crate::time::Timestamp;
    use proptest::prelude::*;
    use std::vec;

    fn params() -> GridUpdateParams {
        GridUpdateParams {
            hit: 18,
            miss: -8,
            min: -100,
            max: 100,
            max_usable_range: 20.0,
            no_return_free_range: 0.0,
        }
    }

    #[test]
    fn layout_rounds_up_and_rejects_nonsense() {
        let l = GridLayout::new(0.05, [0.0, 0.0], 10.0, 5.0).unwrap();
        assert_eq!(l.tiles_x(), 7); // 10 / 1.6 = 6.25 → 7
        assert_eq!(l.tiles_y(), 4);
        assert!(GridLayout::new(0.0, [0.0, 0.0], 10.0, 5.0).is_err());
        assert!(GridLayout::new(0.05, [f32::NAN, 0.0], 10.0, 5.0).is_err());
        assert!(GridLayout::new(0.001, [0.0, 0.0], 1e9, 5.0).is_err());
    }

    proptest! {
        /// No world coordinate, however large or NaN, maps to a cell outside the grid.
        #[test]
        fn cell_of_is_in_bounds(x in proptest::num::f32::ANY, y in proptest::num::f32::ANY) {
            let l = GridLayout::new(0.05, [1.0, -2.0], 20.0, 30.0).unwrap();
            if let Some((cx, cy)) = l.cell_of([x, y]) {
                prop_assert!(cx < l.cells_x() && cy < l.cells_y());
                prop_assert!(l.tile_index(cx, cy).unwrap() < l.tile_count());
            }
        }

        /// Any pose and any beam: integration either fits and stays in bounds, or changes nothing.
        #[test]
        fn integration_in_bounds_or_untouched(
            x in -30.0f32..30.0, y in -30.0f32..30.0, th in -4.0f32..4.0,
            ranges in proptest::collection::vec(-1.0f32..40.0, 1..40),
        ) {
            let layout = GridLayout::new(0.1, [0.0, 0.0], 20.0, 20.0).unwrap();
            let mut tiles = vec![UNKNOWN_TILE; 64];
            let mut refs = vec![0u32; 64];
            let mut free = vec![0u32; 64];
            let mut arena = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
            let mut table = vec![TileRef::NONE; layout.tile_count()];
            let readings: std::vec::Vec<_> = ranges.iter().map(|&r| BeamReading::Range(r)).collect();
            let g = ScanGeometry { angle_min: -1.5, angle_increment: 0.07, min_range: 0.1, max_range: 30.0, sensor_pose: Pose2::IDENTITY };
            let scan = LaserScan::<64>::new(Timestamp(0), g, &readings, None).unwrap();
            let res = integrate_scan(&layout, &mut arena, &mut table, &Pose2::new(x, y, th), &scan, &params());
            match res {
                Ok(_) => prop_assert!(arena.is_valid()),
                Err(GridError::OutOfBounds { .. }) => prop_assert_eq!(arena.live(), 0),
                Err(GridError::Arena(ArenaError::Full { .. })) => {}
                Err(e) => prop_assert!(false, "unexpected {:?}", e),
            }
        }
    }

    /// Parameters that break their invariant (here `min > max`, which would make a clamp panic)
    /// are refused before any cell changes, by both entry points.
    #[test]
    fn invalid_update_params_are_refused_and_change_nothing() {
        let pyramid = PyramidLayout::new(0.1, [0.0, 0.0], 4.0, 4.0, 2).unwrap();
        let layout = *pyramid.layout(0).unwrap();
        let mut tiles = vec![UNKNOWN_TILE; 16];
        let mut refs = vec![0u32; 16];
        let mut free = vec![0u32; 16];
        let mut arena = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
        let g = ScanGeometry {
            angle_min: 0.0,
            angle_increment: 0.01,
            min_range: 0.1,
            max_range: 30.0,
            sensor_pose: Pose2::IDENTITY,
        };
        let scan = LaserScan::<4>::new(Timestamp(0), g, &[BeamReading::Range(1.0)], None).unwrap();
        let pose = Pose2::new(2.0, 2.0, 0.0);
        for bad in [
            GridUpdateParams {
                min: 5,
                max: -5,
                ..params()
            },
            GridUpdateParams { hit: 0, ..params() },
            GridUpdateParams {
                max_usable_range: f32::NAN,
                ..params()
            },
        ] {
            let mut table = vec![TileRef::NONE; layout.tile_count()];
            assert_eq!(
                integrate_scan(&layout, &mut arena, &mut table, &pose, &scan, &bad),
                Err(GridError::BadParams)
            );
            assert!(table.iter().all(|t| t.is_none()));
            let mut table = vec![TileRef::NONE; pyramid.tile_count()];
            assert_eq!(
                integrate_scan_pyramid(&pyramid, &mut arena, &mut table, &pose, &scan, &bad),
                Err(GridError::BadParams)
            );
            assert!(table.iter().all(|t| t.is_none()));
        }
        assert_eq!(arena.live(), 0);
    }

    #[test]
    fn a_wall_is_mapped_and_free_space_cleared() {
        let layout = GridLayout::new(0.05, [0.0, 0.0], 10.0, 10.0).unwrap();
        let mut tiles = vec![UNKNOWN_TILE; 64];
        let mut refs = vec![0u32; 64];
        let mut free = vec![0u32; 64];
        let mut arena = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
        let mut table = vec![TileRef::NONE; layout.tile_count()];
        // One beam straight ahead hitting a wall at 2 m.
        let g = ScanGeometry {
            angle_min: 0.0,
            angle_increment: 0.01,
            min_range: 0.1,
            max_range: 30.0,
            sensor_pose: Pose2::IDENTITY,
        };
        let scan = LaserScan::<4>::new(Timestamp(0), g, &[BeamReading::Range(2.0)], None).unwrap();
        for _ in 0..3 {
            integrate_scan(
                &layout,
                &mut arena,
                &mut table,
                &Pose2::IDENTITY,
                &scan,
                &params(),
            )
            .unwrap();
        }
        let lut = ProbabilityLut::new();
        let r = GridReader::new(&layout, &arena, &table, &lut);
        let (wx, wy) = layout.cell_of([2.0, 0.0]).unwrap();
        assert!(r.probability(wx, wy) > 0.9);
        let (fx, fy) = layout.cell_of([1.0, 0.0]).unwrap();
        assert!(r.probability(fx, fy) < 0.3);
        let (ux, uy) = layout.cell_of([-2.0, 1.0]).unwrap();
        assert_eq!(r.log_odds(ux, uy), 0);
        // The smooth map rises towards the wall.
        let (m, gx, _, known) = r.interpolate([1.99, 0.025]);
        assert!(known && m > 0.2 && gx > 0.0);
    }

    #[test]
    fn out_of_map_scan_changes_nothing_and_names_extent() {
        let layout = GridLayout::new(0.05, [0.0, 0.0], 4.0, 4.0).unwrap();
        let mut tiles = vec![UNKNOWN_TILE; 64];
        let mut refs = vec![0u32; 64];
        let mut free = vec![0u32; 64];
        let mut arena = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
        let mut table = vec![TileRef::NONE; layout.tile_count()];
        let g = ScanGeometry {
            angle_min: 0.0,
            angle_increment: 0.01,
            min_range: 0.1,
            max_range: 30.0,
            sensor_pose: Pose2::IDENTITY,
        };
        let scan = LaserScan::<4>::new(Timestamp(0), g, &[BeamReading::Range(9.0)], None).unwrap();
        let e = integrate_scan(
            &layout,
            &mut arena,
            &mut table,
            &Pose2::IDENTITY,
            &scan,
            &params(),
        )
        .unwrap_err();
        match e {
            GridError::OutOfBounds { needed_max, .. } => {
                assert!((needed_max[0] - 9.0).abs() < 1e-3)
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(arena.live(), 0);
    }
}
