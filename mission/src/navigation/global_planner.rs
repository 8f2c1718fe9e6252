//! The global planner over the [`Costmap`] (§3.6.1; the paper's robot used move_base's global
//! planner), and the travel-time field the mission ranks goals by: "the point with the minimum
//! estimated travel time is provided to the Navigation module".
//!
//! One metric serves both: 8-connected moves between cell centres, a move into a cell of cost
//! `c` costing `step length (m) · (1 + cost_weight · c / 252)`; cells of cost ≥ [`INSCRIBED`]
//! are impassable, and a diagonal move needs both cells it cuts past to be passable. The
//! [`CostField`] is Dijkstra's algorithm from the robot over the whole map; [`plan`] is A* to
//! one goal with the octile distance as heuristic (the cheapest a move can be is its length,
//! so it never overestimates and the A* cost equals the field's value at the goal). Ties are
//! broken by cell index, so both are deterministic.
//!
//! When people block an aisle (§5.2.1) their discs are lethal in the costmap, and re-planning
//! on the new costmap sends the robot round through another aisle.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::costmap::{Costmap, INSCRIBED};

const SQRT_2: f64 = std::f64::consts::SQRT_2;

/// How the planner weighs cost and where it may move the start and the goal.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerParams {
    /// Weight of the cell cost in a move's cost: a move through cost 252 costs
    /// `1 + cost_weight` times its length.
    pub cost_weight: f32,
    /// Speed that turns a cost (weighted metres) into a travel time (m/s).
    pub nominal_speed_mps: f32,
    /// When the start cell is not traversable (the robot brushed an inflated zone), the
    /// search starts from the nearest traversable cell within this distance (m).
    pub start_escape_m: f32,
    /// When the goal cell is not traversable, the plan goes to the nearest traversable cell
    /// within this distance of the goal (m).
    pub goal_tolerance_m: f32,
    /// A straight shortcut between path cells is taken only over cells of cost below this,
    /// so shortcuts keep clear of walls; ≤ [`INSCRIBED`].
    pub shortcut_max_cost: u8,
    /// Largest distance between consecutive output points (m).
    pub max_spacing_m: f32,
}

impl Default for PlannerParams {
    fn default() -> Self {
        PlannerParams {
            cost_weight: 3.0,
            nominal_speed_mps: 0.3,
            start_escape_m: 0.5,
            goal_tolerance_m: 0.4,
            // With the default costmap, cost 64 is 0.36 m from a wall (0.14 m of clearance);
            // above the default unknown cost (60), so shortcuts may cross unseen floor.
            shortcut_max_cost: 64,
            max_spacing_m: 0.5,
        }
    }
}

/// Why no plan (or field) was made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A parameter is out of range.
    #[error("planner parameter `{field}` {requirement}")]
    BadParam {
        /// The field.
        field: &'static str,
        /// What it must be.
        requirement: &'static str,
    },
    /// The costmap does not hold its invariant.
    #[error("the costmap is not valid")]
    BadCostmap,
    /// The costmap's diagonal `resolution · √2` exceeds `max_spacing_m`: consecutive points
    /// could not be kept that close.
    #[error("costmap resolution {resolution} m too coarse for a spacing of {max_spacing} m")]
    TooCoarse {
        /// The costmap's resolution (m).
        resolution: f32,
        /// The spacing asked for (m).
        max_spacing: f32,
    },
    /// The start is not finite or not on the map.
    #[error("start {0:?} is not on the map")]
    StartOutsideMap([f32; 2]),
    /// The goal is not finite or not on the map.
    #[error("goal {0:?} is not on the map")]
    GoalOutsideMap([f32; 2]),
    /// No traversable cell within `start_escape_m` of the start.
    #[error("start {0:?} is blocked: no traversable cell within the escape distance")]
    StartBlocked([f32; 2]),
    /// No traversable cell within `goal_tolerance_m` of the goal.
    #[error("goal {0:?} is blocked: no traversable cell within the goal tolerance")]
    GoalBlocked([f32; 2]),
    /// The goal cannot be reached from the start.
    #[error("no path from {start:?} to {goal:?}")]
    NoPath {
        /// The start asked for.
        start: [f32; 2],
        /// The goal asked for.
        goal: [f32; 2],
    },
}

impl PlannerParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`PlanError::BadParam`] naming the first bad field.
    pub fn validate(&self) -> Result<(), PlanError> {
        let bad = |field, requirement| Err(PlanError::BadParam { field, requirement });
        let non_negative = |v: f32| v.is_finite() && v >= 0.0;
        if !non_negative(self.cost_weight) {
            return bad("cost_weight", "must be finite and ≥ 0");
        }
        if !(self.nominal_speed_mps.is_finite() && self.nominal_speed_mps > 0.0) {
            return bad("nominal_speed_mps", "must be finite and > 0");
        }
        if !non_negative(self.start_escape_m) {
            return bad("start_escape_m", "must be finite and ≥ 0");
        }
        if !non_negative(self.goal_tolerance_m) {
            return bad("goal_tolerance_m", "must be finite and ≥ 0");
        }
        if self.shortcut_max_cost > INSCRIBED {
            return bad("shortcut_max_cost", "must be ≤ 253");
        }
        if !(self.max_spacing_m.is_finite() && self.max_spacing_m > 0.0) {
            return bad("max_spacing_m", "must be finite and > 0");
        }
        Ok(())
    }
}

/// A heap entry ordered so that [`BinaryHeap`] pops the least key first, ties by the least
/// cell index.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Entry {
    key: f64,
    cell: usize,
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .key
            .total_cmp(&self.key)
            .then_with(|| other.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The search's view of the costmap: the move metric and the neighbours.
struct Graph<'a> {
    map: &'a Costmap,
    w: usize,
    h: usize,
    res: f64,
    weight: f64,
}

/// The 8 neighbour offsets, orthogonal first.
const MOVES: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (-1, 1),
    (1, -1),
    (-1, -1),
];

impl<'a> Graph<'a> {
    fn new(map: &'a Costmap, params: &PlannerParams) -> Result<Self, PlanError> {
        params.validate()?;
        if !map.is_valid() {
            return Err(PlanError::BadCostmap);
        }
        let res = f64::from(map.resolution());
        if res * SQRT_2 > f64::from(params.max_spacing_m) {
            return Err(PlanError::TooCoarse {
                resolution: map.resolution(),
                max_spacing: params.max_spacing_m,
            });
        }
        Ok(Graph {
            map,
            w: map.width() as usize,
            h: map.height() as usize,
            res,
            weight: f64::from(params.cost_weight),
        })
    }

    fn cells(&self) -> usize {
        self.w.saturating_mul(self.h)
    }

    fn xy(&self, cell: usize) -> (i64, i64) {
        ((cell % self.w) as i64, (cell / self.w) as i64)
    }

    fn cell(&self, x: i64, y: i64) -> Option<usize> {
        let (x, y) = (usize::try_from(x).ok()?, usize::try_from(y).ok()?);
        (x < self.w && y < self.h).then(|| y * self.w + x)
    }

    fn cost(&self, cell: usize) -> u8 {
        self.map.costs().get(cell).copied().unwrap_or(u8::MAX)
    }

    fn passable(&self, cell: usize) -> bool {
        self.cost(cell) < INSCRIBED
    }

    fn passable_xy(&self, x: i64, y: i64) -> bool {
        self.cell(x, y).is_some_and(|c| self.passable(c))
    }

    /// The moves out of cell `(x, y)`: (neighbour, its x, its y, move cost).
    fn moves(&self, x: i64, y: i64) -> impl Iterator<Item = (usize, i64, i64, f64)> + '_ {
        MOVES.iter().filter_map(move |&(dx, dy)| {
            let (nx, ny) = (x + dx, y + dy);
            let n = self.cell(nx, ny)?;
            if !self.passable(n) {
                return None;
            }
            let diagonal = dx != 0 && dy != 0;
            if diagonal && !(self.passable_xy(nx, y) && self.passable_xy(x, ny)) {
                return None;
            }
            let length = if diagonal {
                self.res * SQRT_2
            } else {
                self.res
            };
            let c = f64::from(self.cost(n));
            Some((n, nx, ny, length * (1.0 + self.weight * c / 252.0)))
        })
    }

    /// Octile distance between two cells (m): a lower bound of every path's cost.
    fn octile(&self, (ax, ay): (i64, i64), (bx, by): (i64, i64)) -> f64 {
        let dx = (ax - bx).unsigned_abs() as f64;
        let dy = (ay - by).unsigned_abs() as f64;
        let (lo, hi) = if dx < dy { (dx, dy) } else { (dy, dx) };
        self.res * (hi - lo + SQRT_2 * lo)
    }

    fn center(&self, cell: usize) -> [f32; 2] {
        let (x, y) = self.xy(cell);
        self.map.center(x as u32, y as u32)
    }

    /// The traversable cell nearest to `p` whose centre is within `radius` of it (ties by
    /// index), and that distance.
    fn nearest_traversable(&self, p: [f32; 2], radius: f32) -> Option<(usize, f64)> {
        let (cx, cy) = self.map.cell_of(p)?;
        let own = self.cell(i64::from(cx), i64::from(cy))?;
        if self.passable(own) {
            return Some((own, 0.0));
        }
        let reach = (f64::from(radius) / self.res).ceil() as i64 + 1;
        let (px, py) = (f64::from(p[0]), f64::from(p[1]));
        let mut best: Option<(usize, f64)> = None;
        // Bounded by the (2 · reach + 1)² window.
        for y in i64::from(cy) - reach..=i64::from(cy) + reach {
            for x in i64::from(cx) - reach..=i64::from(cx) + reach {
                let Some(c) = self.cell(x, y).filter(|&c| self.passable(c)) else {
                    continue;
                };
                let q = self.center(c);
                let d = (f64::from(q[0]) - px).hypot(f64::from(q[1]) - py);
                if d <= f64::from(radius) && best.is_none_or(|(bc, bd)| (d, c) < (bd, bc)) {
                    best = Some((c, d));
                }
            }
        }
        best
    }

    /// The start cell the searches begin from and its initial cost (the straight distance
    /// escaped, m).
    fn start(&self, start: [f32; 2], params: &PlannerParams) -> Result<(usize, f64), PlanError> {
        if self.map.cell_of(start).is_none() {
            return Err(PlanError::StartOutsideMap(start));
        }
        self.nearest_traversable(start, params.start_escape_m)
            .map(|(c, _)| {
                let own = self
                    .map
                    .cell_of(start)
                    .and_then(|(x, y)| self.cell(x.into(), y.into()));
                let escape = own.map_or(0.0, |o| self.distance(o, c));
                (c, escape)
            })
            .ok_or(PlanError::StartBlocked(start))
    }

    /// Distance between two cell centres (m).
    fn distance(&self, a: usize, b: usize) -> f64 {
        let (ax, ay) = self.xy(a);
        let (bx, by) = self.xy(b);
        self.res * ((ax - bx) as f64).hypot((ay - by) as f64)
    }

    /// Runs the search from `(start, g0)`: A* towards `goal`, Dijkstra over everything when
    /// `goal` is `None`. Returns the cost of every settled cell and each one's predecessor.
    fn search(&self, start: usize, g0: f64, goal: Option<usize>) -> (Vec<f64>, Vec<usize>) {
        let n = self.cells();
        let mut g = vec![f64::INFINITY; n];
        let mut parent = vec![usize::MAX; n];
        let mut done = vec![false; n];
        let target = goal.map(|t| self.xy(t));
        let h = |xy: (i64, i64)| target.map_or(0.0, |t| self.octile(xy, t));
        let mut heap = BinaryHeap::new();
        if let Some(s) = g.get_mut(start) {
            *s = g0;
            heap.push(Entry {
                key: g0 + h(self.xy(start)),
                cell: start,
            });
        }
        // Each cell is settled once and then pushes at most 8 entries: at most 8n + 1 pops.
        let bound = n.saturating_mul(8).saturating_add(1);
        for _ in 0..bound {
            let Some(Entry { cell, .. }) = heap.pop() else {
                break;
            };
            if done.get(cell).copied().unwrap_or(true) {
                continue;
            }
            if let Some(d) = done.get_mut(cell) {
                *d = true;
            }
            if Some(cell) == goal {
                break;
            }
            let gc = g.get(cell).copied().unwrap_or(f64::INFINITY);
            let (x, y) = self.xy(cell);
            for (nb, nx, ny, step) in self.moves(x, y) {
                let cand = gc + step;
                if done.get(nb).copied().unwrap_or(true) {
                    continue;
                }
                if let Some(gn) = g.get_mut(nb)
                    && cand < *gn
                {
                    *gn = cand;
                    if let Some(p) = parent.get_mut(nb) {
                        *p = cell;
                    }
                    heap.push(Entry {
                        key: cand + h((nx, ny)),
                        cell: nb,
                    });
                }
            }
        }
        // Unsettled cells (A* stopped early) keep a tentative cost; report only settled ones.
        for (gi, &d) in g.iter_mut().zip(&done) {
            if !d {
                *gi = f64::INFINITY;
            }
        }
        (g, parent)
    }
}

/// Dijkstra's cost from the robot to every cell of a costmap, in the planner's metric.
///
/// Invariant: `cost` has one entry per costmap cell, each ≥ 0 or +∞ (unreachable); the start
/// cell's entry is the distance escaped to reach a traversable cell (0 when the robot stands
/// on one). Checked by [`CostField::is_valid`].
#[derive(Clone, Debug)]
pub struct CostField {
    width: u32,
    height: u32,
    start_cell: (u32, u32),
    nominal_speed_mps: f32,
    cost: Vec<f64>,
}

impl CostField {
    /// The field from `start` (map frame, m) over `costmap`.
    ///
    /// Cost: Dijkstra over every reachable cell, `O(n log n)`.
    ///
    /// # Errors
    /// [`PlanError`] for bad parameters, a bad costmap, a start off the map or blocked.
    pub fn from_start(
        costmap: &Costmap,
        start: [f32; 2],
        params: &PlannerParams,
    ) -> Result<CostField, PlanError> {
        let graph = Graph::new(costmap, params)?;
        let (s, g0) = graph.start(start, params)?;
        let (cost, _) = graph.search(s, g0, None);
        let (x, y) = graph.xy(s);
        Ok(CostField {
            width: costmap.width(),
            height: costmap.height(),
            start_cell: (x as u32, y as u32),
            nominal_speed_mps: params.nominal_speed_mps,
            cost,
        })
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        (self.width as usize).checked_mul(self.height as usize) == Some(self.cost.len())
            && self.cost.iter().all(|&c| c >= 0.0)
            && self.start_cell.0 < self.width
            && self.start_cell.1 < self.height
            && self.nominal_speed_mps.is_finite()
            && self.nominal_speed_mps > 0.0
    }

    /// The cell the search started from (the start's own, or the one escaped to).
    #[must_use]
    pub fn start_cell(&self) -> (u32, u32) {
        self.start_cell
    }

    /// Cost of reaching a cell (weighted metres), `None` when unreachable or outside.
    #[must_use]
    pub fn cost(&self, cx: u32, cy: u32) -> Option<f32> {
        if cx >= self.width || cy >= self.height {
            return None;
        }
        let i = (cy as usize)
            .checked_mul(self.width as usize)?
            .checked_add(cx as usize)?;
        self.cost
            .get(i)
            .copied()
            .filter(|c| c.is_finite())
            .map(|c| c as f32)
    }

    /// Estimated travel time to a cell: its cost over the nominal speed (s), `None` when
    /// unreachable or outside.
    #[must_use]
    pub fn travel_time_s(&self, cx: u32, cy: u32) -> Option<f32> {
        self.cost(cx, cy).map(|c| c / self.nominal_speed_mps)
    }
}

/// A path from the start to the goal.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedPath {
    /// Waypoints (map frame, m): the start cell's centre first, the goal cell's last, each on
    /// a traversable cell, consecutive points at most `max_spacing_m` apart, and the straight
    /// segment between them only over cells below `shortcut_max_cost` (or between adjacent
    /// cells of the A* path).
    pub points: Vec<[f32; 2]>,
    /// Length of the polyline through `points` (m).
    pub length_m: f32,
    /// The A* cost of the cell path (weighted metres, the [`CostField`] metric).
    pub cost: f32,
    /// The cells of the A* path, start to goal.
    pub cells: Vec<(u32, u32)>,
    /// The start cell was not traversable and the path starts from the nearest one that is.
    pub start_moved: bool,
    /// The goal cell was not traversable and the path ends at the nearest one that is.
    pub goal_moved: bool,
}

impl PlannedPath {
    /// Estimated travel time along the path: its cost over the nominal speed (s).
    #[must_use]
    pub fn travel_time_s(&self, params: &PlannerParams) -> f32 {
        self.cost / params.nominal_speed_mps
    }
}

/// Plans from `start` to `goal` (map frame, m) over `costmap`.
///
/// A* from the start cell (or the nearest traversable cell within `start_escape_m`) to the goal
/// cell (or the nearest traversable cell within `goal_tolerance_m`), then line-of-sight
/// shortcuts over cells below `shortcut_max_cost`, then points inserted so that none are more
/// than `max_spacing_m` apart.
///
/// Cost: at most every cell settled once, `O(n log n)`; the shortcutting is quadratic in the
/// path's length in cells at worst.
///
/// # Errors
/// [`PlanError`]: bad parameters or costmap, start or goal off the map or blocked, no path.
pub fn plan(
    costmap: &Costmap,
    start: [f32; 2],
    goal: [f32; 2],
    params: &PlannerParams,
) -> Result<PlannedPath, PlanError> {
    let graph = Graph::new(costmap, params)?;
    let (s, g0) = graph.start(start, params)?;
    let goal_own = costmap
        .cell_of(goal)
        .and_then(|(x, y)| graph.cell(x.into(), y.into()))
        .ok_or(PlanError::GoalOutsideMap(goal))?;
    let (t, _) = graph
        .nearest_traversable(goal, params.goal_tolerance_m)
        .ok_or(PlanError::GoalBlocked(goal))?;
    let (g, parent) = graph.search(s, g0, Some(t));
    let cost = g.get(t).copied().unwrap_or(f64::INFINITY);
    if !cost.is_finite() {
        return Err(PlanError::NoPath { start, goal });
    }
    // Walk back from the goal; a path has at most n cells.
    let mut cells = vec![t];
    let mut c = t;
    for _ in 0..graph.cells() {
        if c == s {
            break;
        }
        match parent.get(c).copied() {
            Some(p) if p != usize::MAX => {
                cells.push(p);
                c = p;
            }
            _ => break,
        }
    }
    cells.reverse();
    if cells.first() != Some(&s) {
        // Unreachable by construction: the goal was settled from the start.
        return Err(PlanError::NoPath { start, goal });
    }
    let points = simplify(&graph, &cells, params);
    let length_m = points
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum();
    let start_own = costmap
        .cell_of(start)
        .and_then(|(x, y)| graph.cell(x.into(), y.into()));
    Ok(PlannedPath {
        points,
        length_m,
        cost: cost as f32,
        cells: cells
            .iter()
            .map(|&c| {
                let (x, y) = graph.xy(c);
                (x as u32, y as u32)
            })
            .collect(),
        start_moved: start_own != Some(s),
        goal_moved: goal_own != t,
    })
}

/// Points strictly between `a` and `b`, evenly spaced, so that no gap exceeds `spacing`.
fn between(a: [f32; 2], b: [f32; 2], spacing: f32) -> impl Iterator<Item = [f32; 2]> {
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    // 0.999: rounding may not push a gap over the spacing. Bounded: len ≤ the map's diagonal.
    let pieces = (f64::from(len) / (f64::from(spacing) * 0.999))
        .ceil()
        .max(1.0) as usize;
    (1..pieces).map(move |k| {
        let t = k as f32 / pieces as f32;
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    })
}

/// True when the straight segment between the centres of cells `a` and `b` crosses only
/// cells of cost below `max_cost` (every cell it touches; at an exact corner both side cells),
/// and so do the points [`between`] puts on it.
fn clear(graph: &Graph<'_>, a: usize, b: usize, max_cost: u8, spacing: f32) -> bool {
    let ok = |c: usize| graph.cost(c) < max_cost;
    let (mut x, mut y) = graph.xy(a);
    let (x1, y1) = graph.xy(b);
    let (nx, ny) = ((x1 - x).abs(), (y1 - y).abs());
    let (sx, sy) = ((x1 - x).signum(), (y1 - y).signum());
    if !graph.cell(x, y).is_some_and(ok) {
        return false;
    }
    let (mut ix, mut iy) = (0i64, 0i64);
    // Supercover walk (cells as unit squares around integer centres): nx + ny steps at most.
    while ix < nx || iy < ny {
        // In i128: the products of two cell counts cannot overflow.
        let decision =
            (1 + 2 * i128::from(ix)) * i128::from(ny) - (1 + 2 * i128::from(iy)) * i128::from(nx);
        if decision == 0 {
            // Through a corner: both side cells are touched.
            if !(graph.cell(x + sx, y).is_some_and(ok) && graph.cell(x, y + sy).is_some_and(ok)) {
                return false;
            }
            x += sx;
            y += sy;
            ix += 1;
            iy += 1;
        } else if decision < 0 {
            x += sx;
            ix += 1;
        } else {
            y += sy;
            iy += 1;
        }
        if !graph.cell(x, y).is_some_and(ok) {
            return false;
        }
    }
    between(graph.center(a), graph.center(b), spacing).all(|p| {
        graph
            .map
            .cell_of(p)
            .and_then(|(px, py)| graph.cell(px.into(), py.into()))
            .is_some_and(ok)
    })
}

/// Greedy line-of-sight shortcutting of a cell path, then the points in between.
fn simplify(graph: &Graph<'_>, cells: &[usize], params: &PlannerParams) -> Vec<[f32; 2]> {
    let spacing = params.max_spacing_m;
    let max_cost = params.shortcut_max_cost;
    let mut anchors = Vec::new();
    let mut a = 0usize;
    if !cells.is_empty() {
        anchors.push(0);
    }
    // Each round moves `a` forward by at least one: at most cells.len() rounds.
    while a.saturating_add(1) < cells.len() {
        let mut j = a.saturating_add(1);
        while let (Some(&ca), Some(&cn)) = (cells.get(a), cells.get(j.saturating_add(1))) {
            if !clear(graph, ca, cn, max_cost, spacing) {
                break;
            }
            j = j.saturating_add(1);
        }
        anchors.push(j);
        a = j;
    }
    let mut points = Vec::new();
    for w in anchors.windows(2) {
        let (Some(&ca), Some(&cb)) = (cells.get(w[0]), cells.get(w[1])) else {
            continue;
        };
        let (pa, pb) = (graph.center(ca), graph.center(cb));
        points.push(pa);
        points.extend(between(pa, pb, spacing));
    }
    if let Some(&last) = anchors.last().and_then(|&i| cells.get(i)) {
        points.push(graph.center(last));
    }
    points
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navigation::costmap::CostmapParams;
    use contextslam_core::planning_grid::{CellState, PlanningGrid};
    use proptest::prelude::*;

    const RES: f32 = 0.1;

    /// A costmap of `w × h` cells at 0.1 m from `f(x, y)` on cell centres (m), with people.
    fn map(w: u32, h: u32, people: &[[f32; 2]], f: impl Fn(f32, f32) -> CellState) -> Costmap {
        let cells: Vec<CellState> = (0..h)
            .flat_map(|cy| (0..w).map(move |cx| (cx, cy)))
            .map(|(cx, cy)| f((cx as f32 + 0.5) * RES, (cy as f32 + 0.5) * RES))
            .collect();
        let g = PlanningGrid::new(&cells, w, h, RES, [0.0, 0.0]).unwrap();
        Costmap::build(&g, people, &CostmapParams::default()).unwrap()
    }

    fn in_box(x: f32, y: f32, x0: f32, x1: f32, y0: f32, y1: f32) -> bool {
        x >= x0 && x < x1 && y >= y0 && y < y1
    }

    /// Checks what every plan promises: points on traversable cells, spacing, ends, cost
    /// equal to the field's.
    fn check(m: &Costmap, start: [f32; 2], p: &PlannedPath, params: &PlannerParams) {
        assert!(!p.points.is_empty());
        for q in &p.points {
            let (cx, cy) = m.cell_of(*q).unwrap();
            assert!(m.is_traversable(cx, cy), "{q:?} cost {:?}", m.cost(cx, cy));
        }
        for w in p.points.windows(2) {
            let d = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            assert!(d <= params.max_spacing_m, "gap {d}");
        }
        let first = p.cells[0];
        let last = *p.cells.last().unwrap();
        assert_eq!(p.points[0], m.center(first.0, first.1));
        assert_eq!(*p.points.last().unwrap(), m.center(last.0, last.1));
        // Consecutive cells of the A* path are neighbours.
        for w in p.cells.windows(2) {
            let dx = w[0].0.abs_diff(w[1].0);
            let dy = w[0].1.abs_diff(w[1].1);
            assert!(dx <= 1 && dy <= 1 && dx + dy > 0);
        }
        let f = CostField::from_start(m, start, params).unwrap();
        assert!(f.is_valid());
        assert_eq!(f.start_cell(), first);
        let fc = f.cost(last.0, last.1).unwrap();
        assert!(
            (fc - p.cost).abs() <= 1e-4 * fc.max(1.0),
            "A* {} field {fc}",
            p.cost
        );
    }

    /// A corridor 1.6 m wide, 8 m long, with a box in its middle leaving a gap at the top.
    fn corridor() -> Costmap {
        map(90, 20, &[], |x, y| {
            let wall = !in_box(x, y, 0.1, 8.9, 0.2, 1.8);
            let obstacle = in_box(x, y, 4.0, 4.6, 0.0, 1.0);
            if wall || obstacle {
                CellState::Occupied
            } else {
                CellState::Free
            }
        })
    }

    #[test]
    fn a_path_goes_round_an_obstacle_in_a_corridor() {
        let m = corridor();
        let params = PlannerParams::default();
        let (start, goal) = ([1.0, 0.6], [8.0, 0.6]);
        let p = plan(&m, start, goal, &params).unwrap();
        check(&m, start, &p, &params);
        assert!(!p.start_moved && !p.goal_moved);
        // It passes above the box, with clearance: y ≥ 1.0 + robot radius near x ∈ [4, 4.6].
        let passing: Vec<_> = p
            .points
            .iter()
            .filter(|q| in_box(q[0], q[1], 4.0, 4.6, 0.0, 2.0))
            .collect();
        assert!(!passing.is_empty());
        assert!(passing.iter().all(|q| q[1] >= 1.0 + 0.22), "{passing:?}");
        assert!(p.length_m > 7.0 && p.length_m < 9.0, "{}", p.length_m);
        // The shortcuts leave few points: far fewer than the ~75 cells.
        assert!(p.points.len() < 40, "{}", p.points.len());
        assert!(p.travel_time_s(&params) > p.length_m / 0.3 - 1e-3);
        // Deterministic.
        assert_eq!(plan(&m, start, goal, &params).unwrap(), p);
    }

    #[test]
    fn an_unreachable_goal_is_no_path() {
        // Two rooms, a full wall between.
        let m = map(60, 20, &[], |x, y| {
            let wall = !in_box(x, y, 0.1, 5.9, 0.1, 1.9) || in_box(x, y, 2.9, 3.1, 0.0, 2.0);
            if wall {
                CellState::Occupied
            } else {
                CellState::Free
            }
        });
        let params = PlannerParams::default();
        assert_eq!(
            plan(&m, [1.0, 1.0], [5.0, 1.0], &params).err(),
            Some(PlanError::NoPath {
                start: [1.0, 1.0],
                goal: [5.0, 1.0]
            })
        );
        let f = CostField::from_start(&m, [1.0, 1.0], &params).unwrap();
        assert_eq!(f.cost(50, 10), None);
        assert_eq!(f.travel_time_s(50, 10), None);
        assert!(f.travel_time_s(15, 10).is_some());
    }

    #[test]
    fn a_goal_in_a_wall_moves_within_tolerance_or_is_blocked() {
        // A room with a thick block: 1 m square at x ∈ [3, 4], y ∈ [0.5, 1.5].
        let m = map(70, 20, &[], |x, y| {
            let wall = !in_box(x, y, 0.1, 6.9, 0.1, 1.9);
            if wall || in_box(x, y, 3.0, 4.0, 0.5, 1.5) {
                CellState::Occupied
            } else {
                CellState::Free
            }
        });
        let params = PlannerParams::default();
        let start = [1.0, 1.0];
        // Just inside the block's left face: the nearest traversable cell is ≤ 0.4 m away.
        let goal = [3.05, 1.0];
        let p = plan(&m, start, goal, &params).unwrap();
        check(&m, start, &p, &params);
        assert!(p.goal_moved);
        let end = *p.points.last().unwrap();
        let d = (end[0] - goal[0]).hypot(end[1] - goal[1]);
        assert!(d <= 0.4 + 1e-6, "{d}");
        assert!(end[0] < 3.0 - 0.22, "{end:?}");
        // The block's centre: 0.5 m to the face plus the inscribed band → blocked.
        assert_eq!(
            plan(&m, start, [3.5, 1.0], &params).err(),
            Some(PlanError::GoalBlocked([3.5, 1.0]))
        );
        assert_eq!(
            plan(&m, start, [30.0, 1.0], &params).err(),
            Some(PlanError::GoalOutsideMap([30.0, 1.0]))
        );
        assert_eq!(
            plan(&m, start, [f32::NAN, 1.0], &params)
                .err()
                .map(|e| matches!(e, PlanError::GoalOutsideMap(_))),
            Some(true)
        );
    }

    #[test]
    fn a_start_in_the_inflation_escapes_and_a_start_deep_in_a_wall_is_blocked() {
        let m = corridor();
        let params = PlannerParams::default();
        // 0.15 m from the lower wall (inscribed band): escapes to a traversable cell.
        let start = [1.0, 0.35];
        let p = plan(&m, start, [8.0, 0.6], &params).unwrap();
        assert!(p.start_moved);
        check(&m, start, &p, &params);
        assert_eq!(
            plan(&m, [4.3, 0.4], [8.0, 0.6], &params).err(),
            Some(PlanError::StartBlocked([4.3, 0.4]))
        );
        assert_eq!(
            plan(&m, [-1.0, 0.4], [8.0, 0.6], &params).err(),
            Some(PlanError::StartOutsideMap([-1.0, 0.4]))
        );
        assert!(matches!(
            CostField::from_start(&m, [4.3, 0.4], &params),
            Err(PlanError::StartBlocked(_))
        ));
    }

    #[test]
    fn bad_params_are_rejected() {
        let m = corridor();
        let d = PlannerParams::default();
        let bad = [
            (
                PlannerParams {
                    cost_weight: -1.0,
                    ..d
                },
                "cost_weight",
            ),
            (
                PlannerParams {
                    nominal_speed_mps: 0.0,
                    ..d
                },
                "nominal_speed_mps",
            ),
            (
                PlannerParams {
                    start_escape_m: f32::NAN,
                    ..d
                },
                "start_escape_m",
            ),
            (
                PlannerParams {
                    goal_tolerance_m: f32::INFINITY,
                    ..d
                },
                "goal_tolerance_m",
            ),
            (
                PlannerParams {
                    shortcut_max_cost: 254,
                    ..d
                },
                "shortcut_max_cost",
            ),
            (
                PlannerParams {
                    max_spacing_m: 0.0,
                    ..d
                },
                "max_spacing_m",
            ),
        ];
        for (p, name) in bad {
            match plan(&m, [1.0, 0.6], [8.0, 0.6], &p) {
                Err(PlanError::BadParam { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        let coarse = PlannerParams {
            max_spacing_m: 0.1,
            ..d
        };
        assert!(matches!(
            plan(&m, [1.0, 0.6], [8.0, 0.6], &coarse),
            Err(PlanError::TooCoarse { .. })
        ));
    }

    /// §5.2.1's store-like layout, 7 × 10 m: an open front area (y < 2), three aisles 1.8 m
    /// wide between shelves from y = 2 to y = 9, a cross-aisle at the back.
    fn store(people: &[[f32; 2]]) -> Costmap {
        map(70, 100, people, |x, y| {
            let outer = !in_box(x, y, 0.1, 6.9, 0.1, 9.9);
            // Shelves 0.5 m deep at x ∈ [0.1, 0.3] (the wall), [2.1, 2.6], [4.4, 4.9], [6.7, 6.9].
            let shelf = in_box(x, y, 2.1, 2.6, 2.0, 9.0) || in_box(x, y, 4.4, 4.9, 2.0, 9.0);
            if outer || shelf {
                CellState::Occupied
            } else {
                CellState::Free
            }
        })
    }

    /// Aisle 1 is x ∈ [0.1, 2.1], aisle 2 (the middle) x ∈ [2.6, 4.4], aisle 3 x ∈ [4.9, 6.9].
    fn aisle_of(x: f32) -> u8 {
        if x < 2.1 {
            1
        } else if x < 4.4 {
            2
        } else {
            3
        }
    }

    #[test]
    fn people_blocking_the_middle_aisle_send_the_plan_through_another() {
        let params = PlannerParams::default();
        let (start, goal) = ([3.5, 1.0], [3.5, 7.5]);
        let free = store(&[]);
        let direct = plan(&free, start, goal, &params).unwrap();
        check(&free, start, &direct, &params);
        let in_aisles = |p: &PlannedPath| -> Vec<u8> {
            p.points
                .iter()
                .filter(|q| q[1] > 2.0 && q[1] < 9.0)
                .map(|q| aisle_of(q[0]))
                .collect()
        };
        assert!(in_aisles(&direct).iter().all(|&a| a == 2));
        // Two people standing close together across the middle aisle at y = 5 (the paper's
        // trials 3 and 4: the leg detector took them for a static obstacle).
        let blocked = store(&[[3.2, 5.0], [3.8, 5.0]]);
        let round = plan(&blocked, start, goal, &params).unwrap();
        check(&blocked, start, &round, &params);
        let aisles = in_aisles(&round);
        assert!(aisles.iter().any(|&a| a == 1 || a == 3), "{aisles:?}");
        assert!(round.cost > direct.cost);
        // Through the back: the plan reaches the cross-aisle, then comes down aisle 2.
        assert!(round.points.iter().any(|q| q[1] > 9.0));
        // The travel-time field agrees: the goal is further in time with the people there.
        let f0 = CostField::from_start(&free, start, &params).unwrap();
        let f1 = CostField::from_start(&blocked, start, &params).unwrap();
        let (gx, gy) = free.cell_of(goal).unwrap();
        assert!(f1.travel_time_s(gx, gy).unwrap() > f0.travel_time_s(gx, gy).unwrap() + 10.0);
    }

    #[test]
    fn the_field_ranks_cells_by_travel_time() {
        let m = store(&[]);
        let params = PlannerParams::default();
        let f = CostField::from_start(&m, [3.5, 1.0], &params).unwrap();
        let t = |p: [f32; 2]| {
            let (x, y) = m.cell_of(p).unwrap();
            f.travel_time_s(x, y)
        };
        assert_eq!(t([3.5, 1.0]), Some(0.0));
        // Straight ahead in the open, no cost nearby: distance over speed.
        let ahead = t([3.5, 1.5]).unwrap();
        assert!((ahead - 0.5 / 0.3).abs() < 1e-3, "{ahead}");
        // The middle aisle's entrance is nearer in time than the side aisles'.
        assert!(t([3.5, 2.2]).unwrap() < t([1.1, 2.2]).unwrap());
        assert!(t([3.5, 2.2]).unwrap() < t([5.9, 2.2]).unwrap());
        // Shelves are unreachable.
        assert_eq!(t([2.3, 5.0]), None);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn every_plan_keeps_its_promises(
            boxes in proptest::collection::vec((0.0f32..6.0, 0.0f32..4.0, 0.1f32..1.5, 0.1f32..1.5), 0..8),
            unknown in proptest::collection::vec((0.0f32..6.0, 0.0f32..4.0, 0.1f32..2.0, 0.1f32..2.0), 0..3),
            people in proptest::collection::vec((0.0f32..6.0, 0.0f32..4.0), 0..3),
            start in (0.0f32..6.0, 0.0f32..4.0),
            goal in (0.0f32..6.0, 0.0f32..4.0),
        ) {
            let people: Vec<[f32; 2]> = people.iter().map(|&(x, y)| [x, y]).collect();
            let m = map(60, 40, &people, |x, y| {
                if boxes.iter().any(|&(bx, by, w, h)| in_box(x, y, bx, bx + w, by, by + h)) {
                    CellState::Occupied
                } else if unknown.iter().any(|&(bx, by, w, h)| in_box(x, y, bx, bx + w, by, by + h)) {
                    CellState::Unknown
                } else {
                    CellState::Free
                }
            });
            let params = PlannerParams::default();
            let (start, goal) = ([start.0, start.1], [goal.0, goal.1]);
            match plan(&m, start, goal, &params) {
                Ok(p) => check(&m, start, &p, &params),
                Err(PlanError::NoPath { .. }) => {
                    // The field agrees: the goal cell is unreachable.
                    let f = CostField::from_start(&m, start, &params).unwrap();
                    let g = Graph::new(&m, &params).unwrap();
                    let (t, _) = g.nearest_traversable(goal, params.goal_tolerance_m).unwrap();
                    let (x, y) = g.xy(t);
                    prop_assert_eq!(f.cost(x as u32, y as u32), None);
                }
                Err(PlanError::StartBlocked(_) | PlanError::GoalBlocked(_)) => {}
                Err(e) => prop_assert!(false, "unexpected {e:?}"),
            }
        }
    }
}
