//! Frontier Detection (§3.6.1): the boundary between explored free space and unexplored space in
//! the context map, clustered into frontiers, and the choice of "the point with the minimum
//! estimated travel time" as the next exploration goal.
//!
//! A *frontier cell* is a [`CellState::Free`] cell with at least one 4-neighbour that is
//! [`CellState::Unknown`] (cells outside the grid count as unknown). Frontier cells are clustered
//! by 8-connectivity with a breadth-first search over a caller-provided queue; clusters smaller
//! than [`FrontierParams::min_cells`] are dropped. [`select_goal`] asks the caller's travel-time
//! function (the mission's Dijkstra over its costmap) for every frontier cell that is not
//! [`Blacklist`]ed and returns the cell of least travel time.
//!
//! Everything runs over caller storage: the grid, a `labels` slice of one `u32` per cell, a
//! `queue` slice, and the output slice of [`Frontier`]s.

use crate::planning_grid::{CellState, PlanningGrid};
use crate::time::Timestamp;

/// Label of a frontier cell not yet visited by the clustering (never left in the output).
const UNVISITED: u32 = u32::MAX;
/// Label of a cell of the cluster being grown (never left in the output).
const PENDING: u32 = u32::MAX - 1;
/// Largest number of cells a grid may have: cell indices, and the two marks above, fit a `u32`.
const MAX_CELLS: usize = (u32::MAX - 2) as usize;

/// How frontiers are detected.
///
/// Invariant: `min_cells ≥ 1`. Checked by [`FrontierParams::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrontierParams {
    /// Clusters with fewer cells than this are dropped (noise at the edge of the map).
    pub min_cells: u32,
}

impl Default for FrontierParams {
    /// Five cells (half a metre of frontier at the 10 cm planning resolution).
    fn default() -> Self {
        FrontierParams { min_cells: 5 }
    }
}

impl FrontierParams {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.min_cells >= 1
    }
}

/// An inclusive rectangle of cells.
///
/// Invariant: `x_min ≤ x_max` and `y_min ≤ y_max`. Checked by [`CellBox::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct CellBox {
    /// Smallest cell x.
    pub x_min: u32,
    /// Smallest cell y.
    pub y_min: u32,
    /// Largest cell x (inclusive).
    pub x_max: u32,
    /// Largest cell y (inclusive).
    pub y_max: u32,
}

impl CellBox {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.x_min <= self.x_max && self.y_min <= self.y_max
    }

    /// True when the cell lies inside the box.
    #[must_use]
    pub fn contains(&self, cx: u32, cy: u32) -> bool {
        cx >= self.x_min && cx <= self.x_max && cy >= self.y_min && cy <= self.y_max
    }
}

/// One cluster of 8-connected frontier cells.
///
/// Invariant: `label ≥ 1`, `cells ≥ 1`, `bbox` valid, `centroid` finite. Checked by
/// [`Frontier::is_valid`]. As written by [`detect_frontiers`], `label` is the frontier's index
/// in the output plus one, and the labels slice holds `label` exactly at the cluster's cells.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Frontier {
    /// The value the cluster's cells carry in the labels slice.
    pub label: u32,
    /// Number of cells in the cluster.
    pub cells: u32,
    /// Mean of the cells' centres, world coordinates (m). It need not lie on a frontier cell.
    pub centroid: [f32; 2],
    /// The cells' bounding box.
    pub bbox: CellBox,
}

impl Frontier {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.label >= 1
            && self.cells >= 1
            && self.bbox.is_valid()
            && self.centroid[0].is_finite()
            && self.centroid[1].is_finite()
    }
}

/// What [`detect_frontiers`] found.
///
/// Invariant: `frontier_cells = kept_cells + small_cells + overflow_cells`, `kept_cells ≥
/// clusters`, `small_cells ≥ dropped_small`, `overflow_cells ≥ overflow` (every cluster has a
/// cell). Checked by [`FrontierSummary::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct FrontierSummary {
    /// Clusters written to the output slice (labels `1..=clusters`).
    pub clusters: u32,
    /// Frontier cells in the grid, in any cluster.
    pub frontier_cells: u32,
    /// Cells of the written clusters (the cells left labelled).
    pub kept_cells: u32,
    /// Clusters dropped for having fewer than `min_cells` cells.
    pub dropped_small: u32,
    /// Cells of those clusters.
    pub small_cells: u32,
    /// Clusters large enough that did not fit in the output slice (labels reset to 0).
    pub overflow: u32,
    /// Cells of those clusters.
    pub overflow_cells: u32,
}

impl FrontierSummary {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let sum = self
            .kept_cells
            .checked_add(self.small_cells)
            .and_then(|s| s.checked_add(self.overflow_cells));
        sum == Some(self.frontier_cells)
            && self.kept_cells >= self.clusters
            && self.small_cells >= self.dropped_small
            && self.overflow_cells >= self.overflow
    }
}

/// Why frontiers cannot be detected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrontierError {
    /// The grid's own invariant does not hold.
    InvalidGrid,
    /// `min_cells` is zero.
    BadParams,
    /// The grid has more than `u32::MAX − 2` cells (cell indices are stored as `u32`).
    GridTooLarge,
    /// The labels slice is shorter than `width · height`.
    LabelsTooShort {
        /// Entries needed.
        needed: usize,
        /// Entries given.
        given: usize,
    },
    /// The queue is shorter than the number of frontier cells (`width · height` always
    /// suffices). The labels are left all 0.
    QueueTooShort {
        /// Entries needed: the number of frontier cells.
        needed: usize,
        /// Entries given.
        given: usize,
    },
}

/// True when cell `(cx, cy)` is a frontier cell: free with an unknown 4-neighbour (outside the
/// grid counts as unknown).
#[must_use]
pub fn is_frontier_cell(grid: &PlanningGrid<'_>, cx: u32, cy: u32) -> bool {
    if grid.state(cx, cy) != CellState::Free {
        return false;
    }
    let unknown = |s: CellState| s == CellState::Unknown;
    // `None` from a subtraction is the row or column left of / below the grid: unknown.
    cx.checked_sub(1).is_none_or(|x| unknown(grid.state(x, cy)))
        || cy.checked_sub(1).is_none_or(|y| unknown(grid.state(cx, y)))
        || cx.checked_add(1).is_none_or(|x| unknown(grid.state(x, cy)))
        || cy.checked_add(1).is_none_or(|y| unknown(grid.state(cx, y)))
}

/// Finds the frontier cells of `grid`, clusters them by 8-connectivity, drops clusters of fewer
/// than `params.min_cells` cells, and writes the rest to `out` in the order of their first cell
/// (row-major), labelled `1, 2, …`.
///
/// Postcondition (`Ok`): `labels[i]` (for `i < width · height`) is the label of cell `i`'s
/// cluster if that cluster was written to `out`, else 0 — non-frontier cells, dropped clusters
/// and clusters that did not fit all read 0. Entries of `labels` past `width · height` are not
/// touched. On `Err` the first `width · height` labels are 0 (when the slice was long enough).
///
/// Cost: one pass over the cells, then each frontier cell enters the queue exactly once and its
/// 8 neighbours are read once; two more passes over each cluster's cells (relabelling).
///
/// # Errors
/// [`FrontierError`] for an invalid grid or parameters, or slices too short.
pub fn detect_frontiers(
    grid: &PlanningGrid<'_>,
    params: &FrontierParams,
    labels: &mut [u32],
    queue: &mut [u32],
    out: &mut [Frontier],
) -> Result<FrontierSummary, FrontierError> {
    if !grid.is_valid() {
        return Err(FrontierError::InvalidGrid);
    }
    if !params.is_valid() {
        return Err(FrontierError::BadParams);
    }
    let (w, h) = (grid.width(), grid.height());
    let n = (w as usize)
        .checked_mul(h as usize)
        .ok_or(FrontierError::GridTooLarge)?;
    if n > MAX_CELLS {
        return Err(FrontierError::GridTooLarge);
    }
    let given = labels.len();
    let labels = labels
        .get_mut(..n)
        .ok_or(FrontierError::LabelsTooShort { needed: n, given })?;

    // Pass 1: mark the frontier cells, row by row over slices (the same test as
    // `is_frontier_cell`; a missing neighbour is outside the grid, hence unknown).
    let cells = grid.cells().get(..n).ok_or(FrontierError::InvalidGrid)?;
    let wu = w as usize;
    let row_at = |y: usize| {
        let a = y.checked_mul(wu)?;
        cells.get(a..a.checked_add(wu)?)
    };
    let unknown = |c: Option<&CellState>| c.is_none_or(|s| *s == CellState::Unknown);
    let mut frontier_cells: u32 = 0;
    // Bound: h rows of w cells (chunks_exact: wu ≥ 1).
    for (y, (row, lrow)) in cells
        .chunks_exact(wu)
        .zip(labels.chunks_exact_mut(wu))
        .enumerate()
    {
        let below = y.checked_sub(1).and_then(row_at);
        let above = y.checked_add(1).and_then(row_at);
        for (x, (s, l)) in row.iter().zip(lrow.iter_mut()).enumerate() {
            let f = *s == CellState::Free
                && (unknown(x.checked_sub(1).and_then(|xl| row.get(xl)))
                    || unknown(x.checked_add(1).and_then(|xr| row.get(xr)))
                    || unknown(below.and_then(|r| r.get(x)))
                    || unknown(above.and_then(|r| r.get(x))));
            *l = if f { UNVISITED } else { 0 };
            // At most n ≤ u32::MAX − 2 frontier cells.
            frontier_cells = frontier_cells.saturating_add(u32::from(f));
        }
    }
    if queue.len() < frontier_cells as usize {
        labels.iter_mut().for_each(|l| *l = 0);
        return Err(FrontierError::QueueTooShort {
            needed: frontier_cells as usize,
            given: queue.len(),
        });
    }

    let mut summary = FrontierSummary {
        frontier_cells,
        ..FrontierSummary::default()
    };
    // Pass 2: grow a cluster from every unvisited frontier cell. Bound: n seeds; every cell is
    // relabelled from UNVISITED when it enters the queue, so it enters at most once overall.
    for seed in 0..n {
        if labels.get(seed) != Some(&UNVISITED) {
            continue;
        }
        let size = grow_cluster(grid, labels, queue, seed);
        let cluster_cells = queue.get(..size as usize).unwrap_or(&[]);
        let slot = summary.clusters as usize;
        let label = if size < params.min_cells {
            summary.dropped_small = summary.dropped_small.saturating_add(1);
            summary.small_cells = summary.small_cells.saturating_add(size);
            0
        } else if let Some(f) = out.get_mut(slot) {
            // clusters < out.len() here and out.len() ≤ isize::MAX, but also clusters ≤ n.
            let label = summary.clusters.saturating_add(1);
            *f = describe(grid, cluster_cells, label, size);
            summary.clusters = label;
            summary.kept_cells = summary.kept_cells.saturating_add(size);
            label
        } else {
            summary.overflow = summary.overflow.saturating_add(1);
            summary.overflow_cells = summary.overflow_cells.saturating_add(size);
            0
        };
        // Bound: the cluster's cells.
        for &i in cluster_cells {
            if let Some(l) = labels.get_mut(i as usize) {
                *l = label;
            }
        }
    }
    Ok(summary)
}

/// Enqueues cell `i` if it is an unvisited frontier cell, marking it PENDING.
fn push(labels: &mut [u32], queue: &mut [u32], tail: &mut usize, i: usize) {
    if let (Some(l), Some(q)) = (labels.get_mut(i), queue.get_mut(*tail))
        && *l == UNVISITED
    {
        *l = PENDING;
        // i < n ≤ u32::MAX − 2 (checked by detect_frontiers).
        *q = i as u32;
        *tail = tail.saturating_add(1);
    }
}

/// Breadth-first search from `seed` over UNVISITED cells, 8-connected. On return
/// `queue[..size]` holds the cluster's cells (marked PENDING). Bound: each cell is enqueued once
/// (it is marked when enqueued) and `queue` holds at least every frontier cell (checked by the
/// caller), so `tail` never passes `queue.len()`.
fn grow_cluster(
    grid: &PlanningGrid<'_>,
    labels: &mut [u32],
    queue: &mut [u32],
    seed: usize,
) -> u32 {
    let w = grid.width();
    let h = grid.height();
    let mut head: usize = 0;
    let mut tail: usize = 0;
    push(labels, queue, &mut tail, seed);
    // Bound: head increases by one per iteration and never passes tail ≤ queue.len().
    while head < tail {
        let Some(&i) = queue.get(head) else { break };
        head = head.saturating_add(1);
        let cx = i.checked_rem(w).unwrap_or(0);
        let cy = i.checked_div(w).unwrap_or(0);
        for dy in -1i32..=1 {
            for dx in -1i32..=1 {
                if dx == 0 && dy == 0 {
                    continue;
                }
                let (Some(nx), Some(ny)) = (cx.checked_add_signed(dx), cy.checked_add_signed(dy))
                else {
                    continue;
                };
                if nx >= w || ny >= h {
                    continue;
                }
                if let Some(j) = grid.index(nx, ny) {
                    push(labels, queue, &mut tail, j);
                }
            }
        }
    }
    // tail ≤ number of frontier cells ≤ u32::MAX − 2.
    u32::try_from(tail).unwrap_or(u32::MAX)
}

/// The [`Frontier`] record of a cluster whose cell indices are `cells`.
fn describe(grid: &PlanningGrid<'_>, cells: &[u32], label: u32, size: u32) -> Frontier {
    let w = grid.width();
    let mut bbox = CellBox {
        x_min: u32::MAX,
        y_min: u32::MAX,
        x_max: 0,
        y_max: 0,
    };
    let (mut sx, mut sy) = (0u64, 0u64);
    // Bound: the cluster's cells.
    for &i in cells {
        let cx = i.checked_rem(w).unwrap_or(0);
        let cy = i.checked_div(w).unwrap_or(0);
        bbox.x_min = bbox.x_min.min(cx);
        bbox.y_min = bbox.y_min.min(cy);
        bbox.x_max = bbox.x_max.max(cx);
        bbox.y_max = bbox.y_max.max(cy);
        // At most 2³² cells of coordinate < 2³²: the sums fit in 64 bits.
        sx = sx.saturating_add(u64::from(cx));
        sy = sy.saturating_add(u64::from(cy));
    }
    let count = f64::from(size.max(1));
    let r = f64::from(grid.resolution());
    let o = grid.origin();
    Frontier {
        label,
        cells: size,
        centroid: [
            (f64::from(o[0]) + (sx as f64 / count + 0.5) * r) as f32,
            (f64::from(o[1]) + (sy as f64 / count + 0.5) * r) as f32,
        ],
        bbox,
    }
}

/// One blacklisted region: points within `radius_m` of `point` until `until`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct BlacklistEntry {
    /// Centre of the region, world coordinates (m).
    pub point: [f32; 2],
    /// Radius of the region (m).
    pub radius_m: f32,
    /// The entry applies while `now < until`.
    pub until: Timestamp,
}

impl BlacklistEntry {
    const EMPTY: BlacklistEntry = BlacklistEntry {
        point: [0.0; 2],
        radius_m: 0.0,
        until: Timestamp(i64::MIN),
    };

    /// True when `point` is finite and `radius_m` finite and > 0.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.point[0].is_finite()
            && self.point[1].is_finite()
            && self.radius_m.is_finite()
            && self.radius_m > 0.0
    }

    fn covers(&self, p: [f32; 2], now: Timestamp) -> bool {
        let dx = p[0] - self.point[0];
        let dy = p[1] - self.point[1];
        // NaN in p fails the comparison: not covered.
        now < self.until && dx * dx + dy * dy <= self.radius_m * self.radius_m
    }
}

/// Why an entry cannot be added to a [`Blacklist`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlacklistError {
    /// Non-finite point, radius not finite and > 0, or duration ≤ 0.
    BadEntry,
    /// The blacklist has capacity 0.
    NoCapacity,
}

/// What [`Blacklist::add`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlacklistAdd {
    /// Stored in a free slot.
    Added,
    /// The list was full of unexpired entries; the one that expires first was replaced.
    Replaced,
}

/// Regions of the map where frontier goals are not chosen for a while, typically around a
/// frontier the robot failed to reach: it is not chosen again at once (no loop), but the entry
/// expires and the frontier is retried later (exploration does not stop early).
///
/// Invariant: `len ≤ N` and every stored entry (`entries()[..len]`) is
/// [`BlacklistEntry::is_valid`]. Checked by [`Blacklist::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blacklist<const N: usize> {
    entries: [BlacklistEntry; N],
    len: usize,
    replacements: u32,
}

impl<const N: usize> Default for Blacklist<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Blacklist<N> {
    /// An empty blacklist.
    #[must_use]
    pub const fn new() -> Self {
        Blacklist {
            entries: [BlacklistEntry::EMPTY; N],
            len: 0,
            replacements: 0,
        }
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.len <= N && self.entries().iter().all(BlacklistEntry::is_valid)
    }

    /// The stored entries (some may have expired; see [`Blacklist::expire`]).
    #[must_use]
    pub fn entries(&self) -> &[BlacklistEntry] {
        self.entries.get(..self.len).unwrap_or(&[])
    }

    /// Number of stored entries.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is stored.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// How many times [`Blacklist::add`] replaced an unexpired entry because the list was full.
    #[must_use]
    pub fn replacements(&self) -> u32 {
        self.replacements
    }

    /// Blacklists the disc of `radius_m` around `point` for `duration_us` from `now`. Expired
    /// entries are dropped first; when the list is still full, the entry that expires first
    /// (the lowest slot among equals) is replaced and counted in [`Blacklist::replacements`].
    ///
    /// # Errors
    /// [`BlacklistError::BadEntry`] for a non-finite point, a radius not finite and > 0 or a
    /// duration ≤ 0; [`BlacklistError::NoCapacity`] when `N = 0`.
    pub fn add(
        &mut self,
        point: [f32; 2],
        radius_m: f32,
        now: Timestamp,
        duration_us: i64,
    ) -> Result<BlacklistAdd, BlacklistError> {
        let entry = BlacklistEntry {
            point,
            radius_m,
            until: now.saturating_add_micros(duration_us),
        };
        if !entry.is_valid() || duration_us <= 0 {
            return Err(BlacklistError::BadEntry);
        }
        if N == 0 {
            return Err(BlacklistError::NoCapacity);
        }
        self.expire(now);
        if let Some(slot) = self.entries.get_mut(self.len) {
            *slot = entry;
            // len < N here.
            self.len = self.len.saturating_add(1);
            return Ok(BlacklistAdd::Added);
        }
        // Full: replace the entry that expires first. Bound: N entries.
        let mut first = 0usize;
        let mut first_until = Timestamp(i64::MAX);
        for (k, e) in self.entries.iter().enumerate() {
            if e.until < first_until {
                first_until = e.until;
                first = k;
            }
        }
        if let Some(slot) = self.entries.get_mut(first) {
            *slot = entry;
        }
        self.replacements = self.replacements.saturating_add(1);
        Ok(BlacklistAdd::Replaced)
    }

    /// True when an unexpired entry (`now < until`) covers `p`. A non-finite `p` is never
    /// covered.
    #[must_use]
    pub fn contains(&self, p: [f32; 2], now: Timestamp) -> bool {
        self.entries().iter().any(|e| e.covers(p, now))
    }

    /// Drops the entries with `until ≤ now`, keeping the others in order.
    pub fn expire(&mut self, now: Timestamp) {
        let mut kept = 0usize;
        // Bound: len ≤ N entries; kept ≤ k < len.
        for k in 0..self.len {
            let Some(e) = self.entries.get(k).copied() else {
                break;
            };
            if e.until > now {
                if let Some(slot) = self.entries.get_mut(kept) {
                    *slot = e;
                }
                kept = kept.saturating_add(1);
            }
        }
        self.len = kept;
    }
}

/// The chosen exploration goal.
///
/// Invariant: `travel_time_s` finite and ≥ 0, `point` finite. Checked by
/// [`FrontierGoal::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrontierGoal {
    /// Index of the goal's cluster in the `frontiers` slice.
    pub frontier: usize,
    /// The goal cell.
    pub cell: (u32, u32),
    /// The goal cell's centre, world coordinates (m).
    pub point: [f32; 2],
    /// The travel time the caller's function gave for the cell (s).
    pub travel_time_s: f32,
}

impl FrontierGoal {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.travel_time_s.is_finite()
            && self.travel_time_s >= 0.0
            && self.point[0].is_finite()
            && self.point[1].is_finite()
    }
}

/// What [`select_goal`] saw.
///
/// Invariant: `unreachable_clusters + blacklisted_clusters + stale_clusters ≤` the number of
/// frontiers given (each cluster is counted at most once) — not checkable from the record
/// alone; [`GoalStats::is_valid`] checks `reachable_cells ≤ evaluated_cells`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct GoalStats {
    /// Frontier cells for which the travel-time function was asked.
    pub evaluated_cells: u32,
    /// Of those, the cells with a finite, non-negative travel time.
    pub reachable_cells: u32,
    /// Frontier cells skipped because they are blacklisted.
    pub blacklisted_cells: u32,
    /// Clusters with admissible (non-blacklisted) cells, none of them reachable: skipped.
    pub unreachable_clusters: u32,
    /// Clusters all of whose cells are blacklisted: skipped.
    pub blacklisted_clusters: u32,
    /// Entries of `frontiers` whose label marks no frontier cell of the grid (stale input).
    pub stale_clusters: u32,
}

impl GoalStats {
    /// True when the record is self-consistent.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.reachable_cells <= self.evaluated_cells
    }
}

/// Chooses the exploration goal: among the cells of every frontier in `frontiers` (found through
/// `labels` as written by [`detect_frontiers`]), skipping cells that are not frontier cells of
/// `grid` and cells whose centre the blacklist contains at `now`, the cell of least
/// `travel_time(cx, cy)`; ties go to the lowest cell index, so the choice is deterministic.
/// "The point with the minimum estimated travel time" (§3.6.1).
///
/// `travel_time` returns seconds, `None` for an unreachable cell; a non-finite or negative
/// value also counts as unreachable. A cluster with no reachable admissible cell is skipped and
/// counted in [`GoalStats`]. Returns `None` when no cell is admissible and reachable.
///
/// Cost: for each frontier, one read of each label in its bounding box (clamped to the grid),
/// and for each of its cells a frontier test, a blacklist test (`N` entries) and one call of
/// `travel_time`.
pub fn select_goal<F, const N: usize>(
    grid: &PlanningGrid<'_>,
    labels: &[u32],
    frontiers: &[Frontier],
    travel_time: F,
    blacklist: &Blacklist<N>,
    now: Timestamp,
) -> (Option<FrontierGoal>, GoalStats)
where
    F: Fn(u32, u32) -> Option<f32>,
{
    let mut stats = GoalStats::default();
    // (travel time, cell index, frontier, cell)
    let mut best: Option<(f32, usize, usize, (u32, u32))> = None;
    let (w, h) = (grid.width(), grid.height());
    if !grid.is_valid() {
        return (None, stats);
    }
    // Bound: frontiers.len() clusters.
    for (k, f) in frontiers.iter().enumerate() {
        if f.label == 0 || !f.bbox.is_valid() || f.bbox.x_min >= w || f.bbox.y_min >= h {
            stats.stale_clusters = stats.stale_clusters.saturating_add(1);
            continue;
        }
        let x_max = f.bbox.x_max.min(w.saturating_sub(1));
        let y_max = f.bbox.y_max.min(h.saturating_sub(1));
        let (mut found, mut admissible, mut reachable) = (false, false, false);
        // Bound: the bounding box, clamped to the grid.
        for cy in f.bbox.y_min..=y_max {
            for cx in f.bbox.x_min..=x_max {
                let Some(i) = grid.index(cx, cy) else {
                    continue;
                };
                if labels.get(i) != Some(&f.label) || !is_frontier_cell(grid, cx, cy) {
                    continue;
                }
                found = true;
                let point = grid.center(cx, cy);
                if blacklist.contains(point, now) {
                    stats.blacklisted_cells = stats.blacklisted_cells.saturating_add(1);
                    continue;
                }
                admissible = true;
                stats.evaluated_cells = stats.evaluated_cells.saturating_add(1);
                let Some(t) = travel_time(cx, cy).filter(|t| t.is_finite() && *t >= 0.0) else {
                    continue;
                };
                reachable = true;
                stats.reachable_cells = stats.reachable_cells.saturating_add(1);
                let better = match best {
                    None => true,
                    Some((bt, bi, _, _)) => t < bt || (t == bt && i < bi),
                };
                if better {
                    best = Some((t, i, k, (cx, cy)));
                }
            }
        }
        if !found {
            stats.stale_clusters = stats.stale_clusters.saturating_add(1);
        } else if !admissible {
            stats.blacklisted_clusters = stats.blacklisted_clusters.saturating_add(1);
        } else if !reachable {
            stats.unreachable_clusters = stats.unreachable_clusters.saturating_add(1);
        }
    }
    let goal = best.map(|(t, _, k, (cx, cy))| FrontierGoal {
        frontier: k,
        cell: (cx, cy),
        point: grid.center(cx, cy),
        travel_time_s: t,
    });
    (goal, stats)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    /// A random grid: a per-case mix of states, plus a few free rectangles so that frontiers
    /// have shape (long boundaries, large clusters) and not only single cells.
    fn grid_cells() -> impl Strategy<Value = (u32, u32, Vec<CellState>)> {
        (
            1u32..=48,
            1u32..=48,
            any::<u64>(),
            0u32..=100,
            0u32..=100,
            0usize..6,
        )
            .prop_map(|(w, h, seed, p_free, p_occ, rects)| {
                let mut s = seed | 1;
                let mut next = move || {
                    // xorshift64
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    s
                };
                let mut cells: Vec<CellState> = (0..w * h)
                    .map(|_| {
                        let r = (next() % 200) as u32;
                        if r < p_free {
                            CellState::Free
                        } else if r < p_free + p_occ {
                            CellState::Occupied
                        } else {
                            CellState::Unknown
                        }
                    })
                    .collect();
                for _ in 0..rects {
                    let x0 = (next() % u64::from(w)) as u32;
                    let y0 = (next() % u64::from(h)) as u32;
                    let x1 = (x0 + (next() % 20) as u32).min(w - 1);
                    let y1 = (y0 + (next() % 20) as u32).min(h - 1);
                    for y in y0..=y1 {
                        for x in x0..=x1 {
                            cells[(y * w + x) as usize] = CellState::Free;
                        }
                    }
                }
                (w, h, cells)
            })
    }

    /// Brute-force frontier test, independent of `is_frontier_cell`.
    fn brute_frontier(cells: &[CellState], w: u32, h: u32, x: i64, y: i64) -> bool {
        let st = |x: i64, y: i64| {
            if x < 0 || y < 0 || x >= i64::from(w) || y >= i64::from(h) {
                CellState::Unknown
            } else {
                cells[(y * i64::from(w) + x) as usize]
            }
        };
        st(x, y) == CellState::Free
            && [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|(dx, dy)| st(x + dx, y + dy) == CellState::Unknown)
    }

    /// Connected components (8-connected) of the frontier cells by depth-first search, each as
    /// a sorted list of cell indices, in the order of their smallest index.
    fn brute_components(cells: &[CellState], w: u32, h: u32) -> Vec<Vec<usize>> {
        let n = (w * h) as usize;
        let fr: Vec<bool> = (0..n)
            .map(|i| brute_frontier(cells, w, h, (i as u32 % w).into(), (i as u32 / w).into()))
            .collect();
        let mut seen = vec![false; n];
        let mut comps = Vec::new();
        for s in 0..n {
            if !fr[s] || seen[s] {
                continue;
            }
            let mut comp = Vec::new();
            let mut stack = vec![s];
            seen[s] = true;
            while let Some(i) = stack.pop() {
                comp.push(i);
                let (x, y) = ((i as u32 % w) as i64, (i as u32 / w) as i64);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (nx, ny) = (x + dx, y + dy);
                        if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                            continue;
                        }
                        let j = (ny * w as i64 + nx) as usize;
                        if fr[j] && !seen[j] {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
            }
            comp.sort_unstable();
            comps.push(comp);
        }
        comps
    }

    fn detect(
        cells: &[CellState],
        w: u32,
        h: u32,
        min_cells: u32,
        cap: usize,
    ) -> (Vec<u32>, Vec<Frontier>, FrontierSummary) {
        let grid = PlanningGrid::new(cells, w, h, 0.1, [-1.0, 2.0]).unwrap();
        let n = (w * h) as usize;
        // Garbage in the labels: detection must overwrite every entry.
        let mut labels = vec![0xdead_beef_u32; n];
        let mut queue = vec![0u32; n];
        let mut out = vec![Frontier::default(); cap];
        let s = detect_frontiers(
            &grid,
            &FrontierParams { min_cells },
            &mut labels,
            &mut queue,
            &mut out,
        )
        .unwrap();
        out.truncate(s.clusters as usize);
        (labels, out, s)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Labels are exactly the kept brute-force components; the records describe them; the
        /// summary's counts add up and match the brute force.
        #[test]
        fn clusters_are_the_components((w, h, cells) in grid_cells(), min_cells in 1u32..8, cap in 0usize..10) {
            let (labels, out, s) = detect(&cells, w, h, min_cells, cap);
            prop_assert!(s.is_valid(), "{:?}", s);
            let comps = brute_components(&cells, w, h);
            let total: usize = comps.iter().map(Vec::len).sum();
            prop_assert_eq!(s.frontier_cells as usize, total);
            let big: Vec<&Vec<usize>> = comps.iter().filter(|c| c.len() >= min_cells as usize).collect();
            let small = comps.len() - big.len();
            prop_assert_eq!(s.dropped_small as usize, small);
            prop_assert_eq!(s.clusters as usize, big.len().min(cap));
            prop_assert_eq!(s.overflow as usize, big.len() - big.len().min(cap));
            // Every labelled cell is a frontier cell of a kept cluster.
            for (i, &l) in labels.iter().enumerate() {
                if l != 0 {
                    prop_assert!(brute_frontier(&cells, w, h, (i as u32 % w).into(), (i as u32 / w).into()));
                    prop_assert!(l as usize <= out.len());
                }
            }
            // Kept clusters are the first `cap` big components in order of their first cell,
            // labelled 1, 2, …; every other component is unlabelled.
            let mut k = 0usize;
            for c in &comps {
                let want = if c.len() >= min_cells as usize && k < cap { k += 1; k as u32 } else { 0 };
                for &i in c {
                    prop_assert_eq!(labels[i], want, "cell {} of a component of {}", i, c.len());
                }
                if want != 0 {
                    let f = out[want as usize - 1];
                    prop_assert!(f.is_valid());
                    prop_assert_eq!(f.label, want);
                    prop_assert_eq!(f.cells as usize, c.len());
                    let xs = c.iter().map(|&i| i as u32 % w);
                    let ys = c.iter().map(|&i| i as u32 / w);
                    prop_assert_eq!(f.bbox, CellBox {
                        x_min: xs.clone().min().unwrap(), x_max: xs.max().unwrap(),
                        y_min: ys.clone().min().unwrap(), y_max: ys.max().unwrap(),
                    });
                    let mx = c.iter().map(|&i| f64::from(i as u32 % w) + 0.5).sum::<f64>() / c.len() as f64;
                    let my = c.iter().map(|&i| f64::from(i as u32 / w) + 0.5).sum::<f64>() / c.len() as f64;
                    prop_assert!((f64::from(f.centroid[0]) - (-1.0 + 0.1 * mx)).abs() < 1e-4);
                    prop_assert!((f64::from(f.centroid[1]) - (2.0 + 0.1 * my)).abs() < 1e-4);
                }
            }
            let kept: usize = labels.iter().filter(|&&l| l != 0).count();
            prop_assert_eq!(kept, s.kept_cells as usize);
        }

        /// The goal is admissible (a labelled frontier cell, not blacklisted, reachable) and has
        /// the least travel time among admissible cells, ties to the lowest index; the cluster
        /// counts match a brute force.
        #[test]
        fn goal_is_the_admissible_minimum(
            (w, h, cells) in grid_cells(),
            salt in any::<u32>(),
            bl in proptest::collection::vec((0.0f32..5.0, 0.0f32..5.0, 0.05f32..1.5, -5i64..5), 0..5),
        ) {
            let (labels, out, _) = detect(&cells, w, h, 3, 16);
            let grid = PlanningGrid::new(&cells, w, h, 0.1, [-1.0, 2.0]).unwrap();
            let now = Timestamp(1_000);
            let mut blacklist = Blacklist::<4>::new();
            for &(x, y, r, d) in &bl {
                // Durations of −5..5 µs: some refused, some expired by `now + 1`.
                let _ = blacklist.add([x - 1.0, y + 2.0], r, now, d);
            }
            prop_assert!(blacklist.is_valid());
            let when = Timestamp(now.0 + 1);
            // Quantised times, so ties occur; some cells unreachable in each way.
            let tt = |cx: u32, cy: u32| -> Option<f32> {
                let v = (cx.wrapping_mul(7919) ^ cy.wrapping_mul(104_729) ^ salt) % 23;
                match v {
                    0 => None,
                    1 => Some(f32::NAN),
                    2 => Some(-1.0),
                    3 => Some(f32::INFINITY),
                    _ => Some((v % 6) as f32 * 0.5),
                }
            };
            let (goal, stats) = select_goal(&grid, &labels, &out, tt, &blacklist, when);
            prop_assert!(stats.is_valid());
            // Brute force over all cells.
            let mut best: Option<(f32, usize)> = None;
            let mut per_cluster = vec![(false, false); out.len()]; // (admissible, reachable)
            for (i, &l) in labels.iter().enumerate() {
                if l == 0 { continue; }
                let (cx, cy) = (i as u32 % w, i as u32 / w);
                let p = grid.center(cx, cy);
                if bl_contains(&blacklist, p, when) { continue; }
                per_cluster[l as usize - 1].0 = true;
                let Some(t) = tt(cx, cy).filter(|t| t.is_finite() && *t >= 0.0) else { continue };
                per_cluster[l as usize - 1].1 = true;
                if best.is_none_or(|(bt, _)| t < bt) { best = Some((t, i)); }
            }
            match (goal, best) {
                (None, None) => {}
                (Some(g), Some((t, i))) => {
                    prop_assert!(g.is_valid());
                    prop_assert_eq!(g.travel_time_s, t);
                    prop_assert_eq!(g.cell, (i as u32 % w, i as u32 / w));
                    prop_assert_eq!(labels[i], out[g.frontier].label);
                    prop_assert!(!blacklist.contains(g.point, when));
                    prop_assert_eq!(g.point, grid.center(g.cell.0, g.cell.1));
                }
                (g, b) => prop_assert!(false, "goal {:?} brute {:?}", g, b),
            }
            let unreachable = per_cluster.iter().filter(|(a, r)| *a && !*r).count();
            let blacklisted = per_cluster.iter().filter(|(a, _)| !*a).count();
            prop_assert_eq!(stats.unreachable_clusters as usize, unreachable);
            prop_assert_eq!(stats.blacklisted_clusters as usize, blacklisted);
            prop_assert_eq!(stats.stale_clusters, 0);
        }

        /// Blacklist: stays valid, never over capacity, `contains` agrees with a brute force over
        /// the entries added and not yet expired, replacements are counted.
        #[test]
        fn blacklist_matches_brute_force(
            ops in proptest::collection::vec((0.0f32..10.0, 0.0f32..10.0, 0.1f32..3.0, 1i64..100, 0i64..30), 1..40),
            probe in (0.0f32..10.0, 0.0f32..10.0),
        ) {
            let mut b = Blacklist::<3>::new();
            let mut now = Timestamp(0);
            let mut model: Vec<BlacklistEntry> = Vec::new();
            let mut replaced = 0u32;
            for &(x, y, r, d, dt) in &ops {
                now = Timestamp(now.0 + dt);
                model.retain(|e| e.until > now);
                let e = BlacklistEntry { point: [x, y], radius_m: r, until: Timestamp(now.0 + d) };
                let res = b.add([x, y], r, now, d).unwrap();
                if model.len() == 3 {
                    prop_assert_eq!(res, BlacklistAdd::Replaced);
                    let k = (0..3).min_by_key(|&k| (model[k].until, k)).unwrap();
                    model[k] = e;
                    replaced += 1;
                } else {
                    prop_assert_eq!(res, BlacklistAdd::Added);
                    model.push(e);
                }
                prop_assert!(b.is_valid() && b.len() <= 3);
                prop_assert_eq!(b.entries(), &model[..]);
                prop_assert_eq!(b.replacements(), replaced);
                let p = [probe.0, probe.1];
                let want = model.iter().any(|e| e.until > now && (p[0]-e.point[0]).powi(2) + (p[1]-e.point[1]).powi(2) <= e.radius_m * e.radius_m);
                prop_assert_eq!(b.contains(p, now), want);
            }
        }
    }

    fn bl_contains<const N: usize>(b: &Blacklist<N>, p: [f32; 2], now: Timestamp) -> bool {
        b.entries().iter().any(|e| {
            now < e.until
                && (p[0] - e.point[0]).powi(2) + (p[1] - e.point[1]).powi(2)
                    <= e.radius_m * e.radius_m
        })
    }

    #[test]
    fn uniform_grids_never_panic() {
        let blacklist = Blacklist::<2>::new();
        for (w, h) in [(1u32, 1u32), (1, 7), (7, 1), (30, 20)] {
            for s in [CellState::Free, CellState::Unknown, CellState::Occupied] {
                let cells = vec![s; (w * h) as usize];
                let (labels, out, sum) = detect(&cells, w, h, 1, 4);
                assert!(sum.is_valid());
                let grid = PlanningGrid::new(&cells, w, h, 0.1, [0.0; 2]).unwrap();
                let (goal, _) = select_goal(
                    &grid,
                    &labels,
                    &out,
                    |_, _| Some(1.0),
                    &blacklist,
                    Timestamp(0),
                );
                match s {
                    // All free: the border ring is frontier (outside counts as unknown).
                    CellState::Free => {
                        let ring = if w <= 2 || h <= 2 {
                            w * h
                        } else {
                            2 * (w + h) - 4
                        };
                        assert_eq!(sum.frontier_cells, ring);
                        assert_eq!(sum.clusters, 1);
                        // Lowest index wins the tie: cell (0, 0).
                        assert_eq!(goal.unwrap().cell, (0, 0));
                    }
                    _ => {
                        assert_eq!(sum, FrontierSummary::default());
                        assert!(labels.iter().all(|&l| l == 0));
                        assert!(goal.is_none());
                    }
                }
            }
        }
    }

    #[test]
    fn short_slices_and_bad_params_are_errors() {
        // A free 4 × 1 strip: 4 frontier cells.
        let cells = [CellState::Free; 4];
        let grid = PlanningGrid::new(&cells, 4, 1, 0.1, [0.0; 2]).unwrap();
        let mut out = [Frontier::default(); 2];
        let mut labels = [7u32; 4];
        let mut queue = [0u32; 3];
        assert_eq!(
            detect_frontiers(
                &grid,
                &FrontierParams::default(),
                &mut labels,
                &mut queue,
                &mut out
            ),
            Err(FrontierError::QueueTooShort {
                needed: 4,
                given: 3
            })
        );
        assert_eq!(labels, [0; 4]);
        let mut short = [0u32; 3];
        let mut queue = [0u32; 4];
        assert_eq!(
            detect_frontiers(
                &grid,
                &FrontierParams::default(),
                &mut short,
                &mut queue,
                &mut out
            ),
            Err(FrontierError::LabelsTooShort {
                needed: 4,
                given: 3
            })
        );
        assert_eq!(
            detect_frontiers(
                &grid,
                &FrontierParams { min_cells: 0 },
                &mut labels,
                &mut queue,
                &mut out
            ),
            Err(FrontierError::BadParams)
        );
        // Long enough: the strip is one cluster of 4 < 5 cells, dropped.
        let s = detect_frontiers(
            &grid,
            &FrontierParams::default(),
            &mut labels,
            &mut queue,
            &mut out,
        )
        .unwrap();
        assert_eq!((s.clusters, s.dropped_small, s.small_cells), (0, 1, 4));
        // Zero-capacity output: counted as overflow.
        let s = detect_frontiers(
            &grid,
            &FrontierParams { min_cells: 1 },
            &mut labels,
            &mut queue,
            &mut [],
        )
        .unwrap();
        assert_eq!((s.clusters, s.overflow, s.overflow_cells), (0, 1, 4));
    }

    #[test]
    fn stale_frontiers_are_counted_not_trusted() {
        let cells = [CellState::Unknown; 9];
        let grid = PlanningGrid::new(&cells, 3, 3, 0.1, [0.0; 2]).unwrap();
        let labels = [1u32; 9];
        let bogus = [
            Frontier {
                label: 1,
                cells: 9,
                centroid: [0.0; 2],
                bbox: CellBox {
                    x_min: 0,
                    y_min: 0,
                    x_max: 99,
                    y_max: 99,
                },
            },
            Frontier {
                label: 0,
                ..Frontier::default()
            },
            Frontier {
                label: 1,
                bbox: CellBox {
                    x_min: 5,
                    y_min: 0,
                    x_max: 9,
                    y_max: 0,
                },
                ..Frontier::default()
            },
        ];
        let (goal, stats) = select_goal(
            &grid,
            &labels,
            &bogus,
            |_, _| Some(0.0),
            &Blacklist::<1>::new(),
            Timestamp(0),
        );
        assert!(goal.is_none());
        assert_eq!(stats.stale_clusters, 3);
    }

    #[test]
    fn blacklist_expiry_and_replacement() {
        let mut b = Blacklist::<2>::new();
        let t0 = Timestamp(1_000_000);
        assert_eq!(
            b.add([0.0, 0.0], 0.5, t0, 10_000_000),
            Ok(BlacklistAdd::Added)
        );
        assert_eq!(
            b.add([5.0, 0.0], 0.5, t0, 5_000_000),
            Ok(BlacklistAdd::Added)
        );
        assert!(b.contains([0.3, 0.3], t0));
        assert!(!b.contains([0.4, 0.4], t0)); // 0.566 m > 0.5 m
        assert!(b.contains([5.0, 0.2], t0.saturating_add_micros(4_999_999)));
        // Expired at `until` exactly.
        assert!(!b.contains([5.0, 0.2], t0.saturating_add_micros(5_000_000)));
        // Full of live entries: the one expiring first ([5, 0]) is replaced.
        assert_eq!(
            b.add([9.0, 9.0], 1.0, t0, 1_000_000),
            Ok(BlacklistAdd::Replaced)
        );
        assert_eq!(b.replacements(), 1);
        assert!(!b.contains([5.0, 0.0], t0));
        assert!(b.contains([9.0, 9.0], t0) && b.contains([0.0, 0.0], t0));
        // Once [9, 9] has expired, adding reuses its slot without replacing.
        let t1 = t0.saturating_add_micros(2_000_000);
        assert_eq!(
            b.add([3.0, 3.0], 1.0, t1, 1_000_000),
            Ok(BlacklistAdd::Added)
        );
        assert_eq!(b.replacements(), 1);
        b.expire(t0.saturating_add_micros(10_000_000));
        assert!(b.is_empty());
        // Bad entries and zero capacity.
        assert_eq!(
            b.add([f32::NAN, 0.0], 1.0, t0, 1),
            Err(BlacklistError::BadEntry)
        );
        assert_eq!(b.add([0.0, 0.0], 0.0, t0, 1), Err(BlacklistError::BadEntry));
        assert_eq!(
            b.add([0.0, 0.0], f32::INFINITY, t0, 1),
            Err(BlacklistError::BadEntry)
        );
        assert_eq!(b.add([0.0, 0.0], 1.0, t0, 0), Err(BlacklistError::BadEntry));
        assert!(!b.contains([f32::NAN, 0.0], t0));
        assert_eq!(
            Blacklist::<0>::new().add([0.0, 0.0], 1.0, t0, 1),
            Err(BlacklistError::NoCapacity)
        );
        // Saturating expiry time.
        assert_eq!(
            b.add([0.0, 0.0], 1.0, Timestamp(i64::MAX - 1), 10),
            Ok(BlacklistAdd::Added)
        );
        assert!(b.is_valid());
    }

    #[test]
    fn blacklisted_goal_is_skipped_and_retried_after_expiry() {
        // A free 10 × 3 room in unknown space: its whole border ring is one frontier.
        let cells = [CellState::Free; 30];
        let (labels, out, _) = detect(&cells, 10, 3, 5, 4);
        let grid = PlanningGrid::new(&cells, 10, 3, 0.1, [-1.0, 2.0]).unwrap();
        let tt = |cx: u32, _cy: u32| Some(cx as f32);
        let mut b = Blacklist::<4>::new();
        let now = Timestamp(0);
        let (g, _) = select_goal(&grid, &labels, &out, tt, &b, now);
        assert_eq!(g.unwrap().cell, (0, 0));
        // Blacklist the left end (x < 0.25 m from the left edge): the goal moves right.
        b.add([-0.95, 2.15], 0.25, now, 1_000).unwrap();
        let (g, _) = select_goal(&grid, &labels, &out, tt, &b, now);
        let g = g.unwrap();
        assert!(g.cell.0 >= 2, "{:?}", g);
        // After expiry the left end is chosen again.
        let (g, _) = select_goal(&grid, &labels, &out, tt, &b, Timestamp(1_000));
        assert_eq!(g.unwrap().cell, (0, 0));
        // Everything unreachable: no goal, the one cluster is counted.
        let (g, s) = select_goal(&grid, &labels, &out, |_, _| None, &b, now);
        assert!(g.is_none());
        assert_eq!(s.unreachable_clusters, 1);
    }
}
