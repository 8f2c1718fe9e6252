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
    /// Stored log-odds at or above which a fine cell is occupied.
    pub occupied_at: i8,
    /// Stored log-odds at or below which a fine cell is free; below `occupied_at`.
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
    if params.factor == 0 || params.free_at >= params.occupied_at {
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
    use super::*;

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
}
