//! Scripted paths through a simulated world, derived from its geometry (no per-world tuning),
//! so they work on the built-in worlds, on generated stores and on hand-written files alike.
//!
//! They live in the mission, not in `sim_min`: which places a run visits is the experiment's
//! choice, not a property of the world.
//!
//! How a path is made:
//! 1. The world is rasterised ([`FreeSpace`], 0.2 m cells, obstacles inflated by the robot's
//!    radius plus a margin) and the cells reachable from home are found.
//! 2. Goals: farthest-point sampling over the reachable cells with enough clearance, starting
//!    from home: each goal is the reachable cell farthest from home and every earlier goal.
//!    Such points sit at the ends of dead-ends and in the far corners of loops, so visiting all
//!    of them covers both. Their number grows with the free area (one per ~25 m², 4 to 16).
//! 3. Path `k` visits a subset of the goals: goal `i` always when `i % 4 == k` (so the four
//!    paths together visit every goal), each other one with probability ¼ from a stream seeded
//!    by `k`; first its own goal nearest home, then in nearest-neighbour order, then back home (closing the loop).
//! 4. Between consecutive goals, A* on the 8-connected grid, with a step cost that grows near
//!    obstacles (so the route keeps to the middle of corridors), then simplified to waypoints:
//!    a stretch of the route becomes one segment while every cell of it stays within 0.15 m of
//!    the segment.

use contextslam_core::rng::SlamRng;
use contextslam_sim::store_generator::FreeSpace;
use contextslam_sim::world::World;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Number of distinct paths per world.
pub const PATHS: usize = 4;

/// Grid cell (m).
const CELL_M: f32 = 0.2;
/// Obstacles are grown by this (m): the robot's radius (0.22 m) and a margin.
const INFLATION_M: f32 = 0.42;
/// A goal needs this much clearance (m) to the inflated obstacles.
const GOAL_CLEARANCE_M: f32 = 0.3;
/// Free area per goal (m²).
const AREA_PER_GOAL_M2: f32 = 25.0;
/// Simplification tolerance (m).
const SIMPLIFY_TOL_M: f32 = 0.15;
/// Cost weight of nearness to obstacles.
const CLEARANCE_WEIGHT: f32 = 1.5;

/// Why a path could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    /// Path index out of range.
    #[error("--path {index}: there are {PATHS} paths per world, numbered 0..{}", PATHS - 1)]
    BadIndex {
        /// The index given.
        index: usize,
    },
    /// Home is not in free space.
    #[error(
        "world `{world}`: the home pose ({x:.2}, {y:.2}) is not in free space (too near an obstacle for the path planner)"
    )]
    HomeBlocked {
        /// World name.
        world: String,
        /// Home x.
        x: f32,
        /// Home y.
        y: f32,
    },
    /// Too little free space to plan.
    #[error("world `{world}`: too little free space reachable from home to plan a path")]
    NoGoals {
        /// World name.
        world: String,
    },
}

/// A scripted path: waypoints from home back to home.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedPath {
    /// Which path (0..PATHS).
    pub index: usize,
    /// Waypoints (m, world frame); the first is home.
    pub waypoints: Vec<[f32; 2]>,
    /// The goals visited, in order.
    pub goals: Vec<[f32; 2]>,
}

impl ScriptedPath {
    /// Length of the polyline through the waypoints (m).
    #[must_use]
    pub fn length_m(&self) -> f32 {
        polyline_length(&self.waypoints)
    }
}

/// Length of a polyline (m).
#[must_use]
pub fn polyline_length(points: &[[f32; 2]]) -> f32 {
    points
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

/// The planning grid: free cells and their clearance.
struct Grid {
    nx: usize,
    ny: usize,
    fs: FreeSpace,
    /// Per cell: distance to the nearest blocked cell (m); 0 when blocked.
    clearance: Vec<f32>,
}

impl Grid {
    fn new(world: &World) -> Grid {
        let fs = FreeSpace::new(world, CELL_M, INFLATION_M);
        let (nx, ny) = fs.dims();
        // Chamfer distance transform (two passes, 8 neighbours) from the blocked cells.
        let big = f32::INFINITY;
        let mut d: Vec<f32> = (0..nx * ny)
            .map(|k| {
                if fs.is_free(fs.centre(k % nx, k / nx)) {
                    big
                } else {
                    0.0
                }
            })
            .collect();
        let cell = cell_size(&fs);
        let diag = cell * std::f32::consts::SQRT_2;
        let relax = |d: &mut Vec<f32>, k: usize, i: isize, j: isize, w: f32| {
            if i >= 0 && j >= 0 && (i as usize) < nx && (j as usize) < ny {
                let n = j as usize * nx + i as usize;
                let cand = d[n] + w;
                if cand < d[k] {
                    d[k] = cand;
                }
            }
        };
        for j in 0..ny {
            for i in 0..nx {
                let k = j * nx + i;
                let (ii, jj) = (i as isize, j as isize);
                relax(&mut d, k, ii - 1, jj, cell);
                relax(&mut d, k, ii, jj - 1, cell);
                relax(&mut d, k, ii - 1, jj - 1, diag);
                relax(&mut d, k, ii + 1, jj - 1, diag);
            }
        }
        for j in (0..ny).rev() {
            for i in (0..nx).rev() {
                let k = j * nx + i;
                let (ii, jj) = (i as isize, j as isize);
                relax(&mut d, k, ii + 1, jj, cell);
                relax(&mut d, k, ii, jj + 1, cell);
                relax(&mut d, k, ii + 1, jj + 1, diag);
                relax(&mut d, k, ii - 1, jj + 1, diag);
            }
        }
        Grid {
            nx,
            ny,
            fs,
            clearance: d,
        }
    }

    fn free(&self, k: usize) -> bool {
        self.clearance.get(k).is_some_and(|&c| c > 0.0)
    }

    fn centre(&self, k: usize) -> [f32; 2] {
        self.fs.centre(k % self.nx, k / self.nx)
    }

    fn index(&self, p: [f32; 2]) -> Option<usize> {
        self.fs.cell_of(p).map(|(i, j)| j * self.nx + i)
    }

    fn neighbours(&self, k: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let (i, j) = ((k % self.nx) as isize, (k / self.nx) as isize);
        const STEPS: [(isize, isize, f32); 8] = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, std::f32::consts::SQRT_2),
            (1, -1, std::f32::consts::SQRT_2),
            (-1, 1, std::f32::consts::SQRT_2),
            (-1, -1, std::f32::consts::SQRT_2),
        ];
        STEPS.iter().filter_map(move |&(di, dj, w)| {
            let (ni, nj) = (i + di, j + dj);
            if ni < 0 || nj < 0 || ni as usize >= self.nx || nj as usize >= self.ny {
                return None;
            }
            let n = nj as usize * self.nx + ni as usize;
            // No corner cutting: both side cells of a diagonal step must be free.
            let side_a = j as usize * self.nx + ni as usize;
            let side_b = nj as usize * self.nx + i as usize;
            (self.free(n) && self.free(side_a) && self.free(side_b)).then_some((n, w))
        })
    }

    /// Cells 8-connected to `start` through free cells (BFS), as a mask.
    fn reachable(&self, start: usize) -> Vec<bool> {
        let mut seen = vec![false; self.nx * self.ny];
        let mut queue = std::collections::VecDeque::new();
        if self.free(start) {
            seen[start] = true;
            queue.push_back(start);
        }
        while let Some(k) = queue.pop_front() {
            for (n, _) in self.neighbours(k) {
                if !seen[n] {
                    seen[n] = true;
                    queue.push_back(n);
                }
            }
        }
        seen
    }

    /// A* from `a` to `b`; cells of the route, `a` first.
    fn astar(&self, a: usize, b: usize) -> Option<Vec<usize>> {
        #[derive(PartialEq)]
        struct Open(f32, usize);
        impl Eq for Open {}
        impl Ord for Open {
            fn cmp(&self, o: &Self) -> Ordering {
                o.0.total_cmp(&self.0).then_with(|| o.1.cmp(&self.1))
            }
        }
        impl PartialOrd for Open {
            fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
                Some(self.cmp(o))
            }
        }
        let cell = cell_size(&self.fs);
        let goal = self.centre(b);
        let h = |k: usize| {
            let p = self.centre(k);
            (p[0] - goal[0]).hypot(p[1] - goal[1]) / cell
        };
        let mut g = vec![f32::INFINITY; self.nx * self.ny];
        let mut from = vec![usize::MAX; self.nx * self.ny];
        let mut heap = BinaryHeap::new();
        g[a] = 0.0;
        heap.push(Open(h(a), a));
        while let Some(Open(_, k)) = heap.pop() {
            if k == b {
                let mut route = vec![b];
                let mut c = b;
                while c != a {
                    c = from[c];
                    route.push(c);
                }
                route.reverse();
                return Some(route);
            }
            let gk = g[k];
            for (n, w) in self.neighbours(k) {
                // Nearness penalty: 1 + weight · (cell / clearance), clearance in cells ≥ 1.
                let c = self.clearance[n].max(cell);
                let cost = w * (1.0 + CLEARANCE_WEIGHT * cell / c);
                if gk + cost < g[n] {
                    g[n] = gk + cost;
                    from[n] = k;
                    heap.push(Open(g[n] + h(n), n));
                }
            }
        }
        None
    }
}

fn cell_size(fs: &FreeSpace) -> f32 {
    let a = fs.centre(0, 0);
    let b = fs.centre(1, 0);
    (b[0] - a[0]).abs().max(1e-3)
}

/// The goals of `world`: farthest-point samples of the free space reachable from home.
fn goals(grid: &Grid, home_cell: usize, reach: &[bool]) -> Vec<usize> {
    let cell = cell_size(&grid.fs);
    let candidates: Vec<usize> = (0..reach.len())
        .filter(|&k| reach[k] && grid.clearance[k] >= GOAL_CLEARANCE_M)
        .collect();
    let free_area = reach.iter().filter(|&&r| r).count() as f32 * cell * cell;
    let n = ((free_area / AREA_PER_GOAL_M2).round() as usize).clamp(4, 16);
    let home = grid.centre(home_cell);
    let mut nearest: Vec<f32> = candidates
        .iter()
        .map(|&k| {
            let p = grid.centre(k);
            (p[0] - home[0]).hypot(p[1] - home[1])
        })
        .collect();
    let mut out = Vec::new();
    for _ in 0..n.min(candidates.len()) {
        let Some((best, &d)) = nearest
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1).then_with(|| b.0.cmp(&a.0)))
        else {
            break;
        };
        if d < 1.0 {
            break;
        }
        let k = candidates[best];
        out.push(k);
        let p = grid.centre(k);
        for (m, &c) in nearest.iter_mut().zip(&candidates) {
            let q = grid.centre(c);
            *m = m.min((p[0] - q[0]).hypot(p[1] - q[1]));
        }
    }
    out
}

/// Keeps route points while the route stays within the tolerance of one segment.
fn simplify(points: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let Some(&first) = points.first() else {
        return Vec::new();
    };
    let mut out = vec![first];
    let mut anchor = 0;
    let mut j = 1;
    while j < points.len() {
        // Can the segment anchor → j+1 stand for every point between?
        let next = j + 1;
        if next < points.len() {
            let (a, b) = (points[anchor], points[next]);
            let ok = points[anchor + 1..next]
                .iter()
                .all(|&p| segment_distance(p, a, b) <= SIMPLIFY_TOL_M);
            if ok {
                j = next;
                continue;
            }
        }
        out.push(points[j]);
        anchor = j;
        j += 1;
    }
    out
}

fn segment_distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * ab[0]).hypot(p[1] - a[1] - t * ab[1])
}

/// Scripted path `index` (0..[`PATHS`]) through `world`, from its home back to it.
///
/// # Errors
/// [`PathError`] for a bad index, a home in an obstacle, or too little free space.
pub fn scripted_path(world: &World, index: usize) -> Result<ScriptedPath, PathError> {
    if index >= PATHS {
        return Err(PathError::BadIndex { index });
    }
    let grid = Grid::new(world);
    let home = [world.home[0], world.home[1]];
    let blocked = || PathError::HomeBlocked {
        world: world.name.clone(),
        x: home[0],
        y: home[1],
    };
    let home_cell = grid.index(home).ok_or_else(blocked)?;
    // The home cell itself may be inside the inflation: start from the nearest free cell.
    let home_cell = if grid.free(home_cell) {
        home_cell
    } else {
        (0..grid.clearance.len())
            .filter(|&k| grid.free(k))
            .map(|k| {
                let p = grid.centre(k);
                (k, (p[0] - home[0]).hypot(p[1] - home[1]))
            })
            .filter(|&(_, d)| d < 0.5)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, _)| k)
            .ok_or_else(blocked)?
    };
    let reach = grid.reachable(home_cell);
    let all = goals(&grid, home_cell, &reach);
    if all.len() < PATHS {
        return Err(PathError::NoGoals {
            world: world.name.clone(),
        });
    }
    // This path's subset.
    let mut rng = SlamRng::from_seed(0x5EED_0000 + index as u64);
    let mut subset: Vec<usize> = all
        .iter()
        .enumerate()
        .filter(|&(i, _)| i % PATHS == index || rng.next_u64().is_multiple_of(4))
        .map(|(_, &k)| k)
        .collect();
    // First this path's own goal nearest home (so two paths with the same subset still
    // differ), then nearest-neighbour order.
    let mut order = Vec::with_capacity(subset.len());
    let mut here = grid.centre(home_cell);
    let dist = |a: [f32; 2], k: usize| {
        let p = grid.centre(k);
        (p[0] - a[0]).hypot(p[1] - a[1])
    };
    if let Some(pos) = subset
        .iter()
        .enumerate()
        .filter(|&(_, k)| {
            all.iter()
                .position(|g| g == k)
                .is_some_and(|i| i % PATHS == index)
        })
        .min_by(|a, b| dist(here, *a.1).total_cmp(&dist(here, *b.1)))
        .map(|(i, _)| i)
    {
        let k = subset.swap_remove(pos);
        here = grid.centre(k);
        order.push(k);
    }
    while !subset.is_empty() {
        let (pos, _) = subset
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let p = grid.centre(k);
                (i, (p[0] - here[0]).hypot(p[1] - here[1]))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        let k = subset.swap_remove(pos);
        here = grid.centre(k);
        order.push(k);
    }
    order.push(home_cell);
    let mut route_pts = vec![home];
    let mut at = home_cell;
    let mut goals_visited = Vec::new();
    for &g in &order {
        // Every goal is reachable from home (same component), so A* finds a route.
        let Some(route) = grid.astar(at, g) else {
            continue;
        };
        route_pts.extend(route.iter().skip(1).map(|&k| grid.centre(k)));
        if g != home_cell {
            goals_visited.push(grid.centre(g));
        }
        at = g;
    }
    route_pts.push(home);
    let mut waypoints = simplify(&route_pts);
    waypoints.dedup();
    Ok(ScriptedPath {
        index,
        waypoints,
        goals: goals_visited,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use contextslam_sim::builtin_worlds;

    #[test]
    fn four_distinct_collision_free_paths_per_paper_world() {
        for name in ["mixed", "dead-ends", "loops", "circles", "store-like"] {
            let world = builtin_worlds::load(name).expect("built-in");
            let fs = FreeSpace::new(&world, 0.05, 0.22);
            let mut seen: Vec<Vec<[f32; 2]>> = Vec::new();
            for k in 0..PATHS {
                let p = scripted_path(&world, k).expect("path");
                assert!(p.waypoints.len() >= 3, "{name} {k}");
                assert!(p.length_m() > 10.0, "{name} {k}: {}", p.length_m());
                // Every segment stays in free space (sampled every 5 cm).
                for w in p.waypoints.windows(2) {
                    let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                    let n = (len / 0.05).ceil() as usize + 1;
                    for s in 0..=n {
                        let t = s as f32 / n as f32;
                        let q = [
                            w[0][0] + t * (w[1][0] - w[0][0]),
                            w[0][1] + t * (w[1][1] - w[0][1]),
                        ];
                        assert!(fs.is_free(q), "{name} path {k}: {q:?} not free");
                    }
                }
                assert!(!seen.contains(&p.waypoints), "{name} path {k} repeats");
                seen.push(p.waypoints);
            }
        }
    }

    #[test]
    fn bad_index_is_an_error() {
        let world = builtin_worlds::load("circles").expect("built-in");
        assert_eq!(
            scripted_path(&world, 4),
            Err(PathError::BadIndex { index: 4 })
        );
    }
}
