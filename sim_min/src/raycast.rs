//! The world's geometry as the sensors and the robot's body see it: a static scene (walls,
//! shelves as rotated rectangles of four segments, round pillars) built once from a
//! [`World`] into a uniform grid, plus the people's legs, replaced every physics step.
//!
//! Queries:
//! - [`Scene::cast`]: the nearest surface along a 2D ray (the lidar's beam);
//! - [`Scene::line_of_sight`]: whether a 3D segment (camera → text) is clear, respecting the
//!   heights of walls, shelves, pillars and people;
//! - [`Scene::nearest_obstacle`]: the closest surface to a point within a radius (the robot's
//!   collision test).
//!
//! The grid holds, for each cell, every static item whose geometry may touch the cell (a
//! conservative superset), so a ray walks the cells in order (Amanatides–Woo) and stops at the
//! first cell whose exit lies beyond the best hit found so far. People are few (tens) and move,
//! so they are tested directly, each behind a bounding circle.

use crate::world::World;
use thiserror::Error;

/// What a ray or a body hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HitKind {
    /// `World::walls[i]`.
    Wall(usize),
    /// `World::shelves[i]`.
    Shelf(usize),
    /// `World::pillars[i]`.
    Pillar(usize),
    /// Leg `leg` (0 or 1) of `World::people[person]`.
    Leg {
        /// Index of the person.
        person: usize,
        /// Which leg.
        leg: usize,
    },
}

impl HitKind {
    /// True for walls, shelves and pillars.
    #[must_use]
    pub fn is_static(&self) -> bool {
        !matches!(self, HitKind::Leg { .. })
    }

    /// The person's index when a leg was hit.
    #[must_use]
    pub fn person(&self) -> Option<usize> {
        match self {
            HitKind::Leg { person, .. } => Some(*person),
            _ => None,
        }
    }
}

/// The nearest surface along a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance from the ray's origin (m).
    pub distance: f32,
    /// What was hit.
    pub kind: HitKind,
}

/// Which kinds of geometry a query considers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RayFilter {
    /// Walls.
    pub walls: bool,
    /// Shelves.
    pub shelves: bool,
    /// Pillars.
    pub pillars: bool,
    /// People (legs for rays and bodies, cylinders for line of sight).
    pub people: bool,
}

impl RayFilter {
    /// Everything.
    pub const ALL: RayFilter = RayFilter {
        walls: true,
        shelves: true,
        pillars: true,
        people: true,
    };
    /// Walls, shelves and pillars, no people.
    pub const STATIC: RayFilter = RayFilter {
        walls: true,
        shelves: true,
        pillars: true,
        people: false,
    };
}

/// A person as geometry: two leg circles and a height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PersonBody {
    /// Leg centres `[x, y]` (m).
    pub legs: [[f32; 2]; 2],
    /// Leg radius (m).
    pub leg_radius: f32,
    /// Height (m).
    pub height: f32,
}

impl PersonBody {
    /// The vertical cylinder that encloses both legs: centre and radius. Used for line of
    /// sight (a person's body occludes text behind it up to its height) and for culling.
    #[must_use]
    pub fn bounding_circle(&self) -> ([f32; 2], f32) {
        let [a, b] = self.legs;
        let c = [(a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5];
        let half = 0.5 * (b[0] - a[0]).hypot(b[1] - a[1]);
        (c, half + self.leg_radius)
    }

    fn is_finite(&self) -> bool {
        self.legs.iter().flatten().all(|v| v.is_finite())
            && self.leg_radius.is_finite()
            && self.height.is_finite()
    }
}

/// A scene that cannot be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SceneError {
    /// A wall, shelf or pillar with a non-finite or impossible value.
    #[error("{what} {index}: {reason}")]
    BadGeometry {
        /// `wall`, `shelf` or `pillar`.
        what: &'static str,
        /// Its index in the world.
        index: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// The grid's cell size is not finite and positive.
    #[error("grid cell size must be finite and > 0, got {0}")]
    BadCellSize(f32),
}

/// Default grid cell (m).
pub const DEFAULT_CELL_M: f32 = 0.5;
/// Line of sight ignores crossings this close to the target (m): text sits on its own surface.
pub const LOS_END_MARGIN_M: f32 = 0.02;
/// At most this many cells along each axis (the cell grows for huge worlds).
const MAX_CELLS_PER_AXIS: usize = 2048;

#[derive(Clone, Copy, Debug)]
enum Owner {
    Wall(usize),
    Shelf(usize),
}

#[derive(Clone, Copy, Debug)]
struct Segment {
    a: [f32; 2],
    e: [f32; 2],
    height: f32,
    owner: Owner,
}

#[derive(Clone, Copy, Debug)]
struct Disc {
    c: [f32; 2],
    r: f32,
    height: f32,
    index: usize,
}

/// The static world in a uniform grid, plus the current people.
///
/// Invariant: every stored coordinate is finite; `cell_start` has `nx·ny + 1` non-decreasing
/// entries ending at `cell_items.len()`; each cell lists every item that may touch it.
#[derive(Clone, Debug)]
pub struct Scene {
    segments: Vec<Segment>,
    pillars: Vec<Disc>,
    origin: [f32; 2],
    cell: f32,
    nx: usize,
    ny: usize,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    people: Vec<PersonBody>,
    bounds: Vec<([f32; 2], f32)>,
}

fn cross(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[1] - a[1] * b[0]
}
fn dot(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}
fn sub(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// Distance along the unit ray `o + t·d` to the segment `a + s·e`, `s ∈ [0, 1]`, `t ≥ 0`.
fn ray_segment(o: [f32; 2], d: [f32; 2], a: [f32; 2], e: [f32; 2]) -> Option<f32> {
    let denom = cross(d, e);
    if denom.abs() < 1e-12 {
        return None; // parallel (a grazing, collinear ray sees the segment's end on-edge)
    }
    let w = sub(a, o);
    let t = cross(w, e) / denom;
    let s = cross(w, d) / denom;
    if t >= 0.0 && (0.0..=1.0).contains(&s) {
        Some(t)
    } else {
        None
    }
}

/// Both parameters where the line `o + t·d` (unit `d`) crosses the circle, `t0 ≤ t1`.
fn line_circle(o: [f32; 2], d: [f32; 2], c: [f32; 2], r: f32) -> Option<(f32, f32)> {
    let m = sub(o, c);
    let b = dot(m, d);
    let cc = dot(m, m) - r * r;
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    Some((-b - sq, -b + sq))
}

/// Distance along the ray to the circle: the entry point, or the exit when the origin is
/// inside (the sensor sees the inside of the surface). Tangent rays hit.
fn ray_circle(o: [f32; 2], d: [f32; 2], c: [f32; 2], r: f32) -> Option<f32> {
    let (t0, t1) = line_circle(o, d, c, r)?;
    if t0 >= 0.0 {
        Some(t0)
    } else if t1 >= 0.0 {
        Some(t1)
    } else {
        None
    }
}

fn point_segment_distance(p: [f32; 2], a: [f32; 2], e: [f32; 2]) -> f32 {
    let len2 = dot(e, e);
    let w = sub(p, a);
    let s = if len2 > 0.0 {
        (dot(w, e) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + s * e[0], a[1] + s * e[1]];
    (p[0] - q[0]).hypot(p[1] - q[1])
}

/// The four corners of a shelf, counter-clockwise.
#[must_use]
pub fn shelf_corners(center: [f32; 2], size: [f32; 2], yaw: f32) -> [[f32; 2]; 4] {
    let (s, c) = yaw.sin_cos();
    let hl = size[0] * 0.5;
    let hd = size[1] * 0.5;
    let local = [[-hl, -hd], [hl, -hd], [hl, hd], [-hl, hd]];
    local.map(|[x, y]| [center[0] + c * x - s * y, center[1] + s * x + c * y])
}

impl Scene {
    /// Builds the static scene with the default cell size and no people.
    ///
    /// # Errors
    /// [`SceneError`] when a wall, shelf or pillar has a non-finite value, a negative size or
    /// height, or a non-positive radius.
    pub fn from_world(world: &World) -> Result<Scene, SceneError> {
        Scene::with_cell_size(world, DEFAULT_CELL_M)
    }

    /// Builds the static scene with a given grid cell (m).
    ///
    /// # Errors
    /// As [`Scene::from_world`], and [`SceneError::BadCellSize`].
    pub fn with_cell_size(world: &World, cell_m: f32) -> Result<Scene, SceneError> {
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(SceneError::BadCellSize(cell_m));
        }
        let bad = |what, index, reason| SceneError::BadGeometry {
            what,
            index,
            reason,
        };
        let mut segments = Vec::new();
        for (i, w) in world.walls.iter().enumerate() {
            if !(w.a.iter().chain(&w.b).all(|v| v.is_finite()) && w.height.is_finite()) {
                return Err(bad("wall", i, "non-finite value"));
            }
            if w.height < 0.0 {
                return Err(bad("wall", i, "negative height"));
            }
            segments.push(Segment {
                a: w.a,
                e: sub(w.b, w.a),
                height: w.height,
                owner: Owner::Wall(i),
            });
        }
        for (i, s) in world.shelves.iter().enumerate() {
            let finite = s.center.iter().chain(&s.size).all(|v| v.is_finite())
                && s.yaw.is_finite()
                && s.height.is_finite();
            if !finite {
                return Err(bad("shelf", i, "non-finite value"));
            }
            if s.size[0] < 0.0 || s.size[1] < 0.0 || s.height < 0.0 {
                return Err(bad("shelf", i, "negative size or height"));
            }
            let k = shelf_corners(s.center, s.size, s.yaw);
            for j in 0..4 {
                let a = k[j];
                let b = k[(j + 1) % 4];
                segments.push(Segment {
                    a,
                    e: sub(b, a),
                    height: s.height,
                    owner: Owner::Shelf(i),
                });
            }
        }
        let mut pillars = Vec::new();
        for (i, p) in world.pillars.iter().enumerate() {
            if !(p.center.iter().all(|v| v.is_finite())
                && p.radius.is_finite()
                && p.height.is_finite())
            {
                return Err(bad("pillar", i, "non-finite value"));
            }
            if p.radius <= 0.0 || p.height < 0.0 {
                return Err(bad("pillar", i, "radius must be > 0 and height ≥ 0"));
            }
            pillars.push(Disc {
                c: p.center,
                r: p.radius,
                height: p.height,
                index: i,
            });
        }

        // Extent of the geometry, padded by a cell.
        let mut lo = [f32::INFINITY; 2];
        let mut hi = [f32::NEG_INFINITY; 2];
        let mut grow = |p: [f32; 2], r: f32| {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k] - r);
                hi[k] = hi[k].max(p[k] + r);
            }
        };
        for s in &segments {
            grow(s.a, 0.0);
            grow([s.a[0] + s.e[0], s.a[1] + s.e[1]], 0.0);
        }
        for p in &pillars {
            grow(p.c, p.r);
        }
        if !(lo[0].is_finite() && hi[0].is_finite()) {
            lo = [0.0, 0.0];
            hi = [1.0, 1.0];
        }
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let cell = cell_m.max(span / (MAX_CELLS_PER_AXIS as f32 - 2.0));
        let origin = [lo[0] - cell, lo[1] - cell];
        let nx = (((hi[0] - origin[0]) / cell).floor() as usize + 2).clamp(1, MAX_CELLS_PER_AXIS);
        let ny = (((hi[1] - origin[1]) / cell).floor() as usize + 2).clamp(1, MAX_CELLS_PER_AXIS);

        let mut scene = Scene {
            segments,
            pillars,
            origin,
            cell,
            nx,
            ny,
            cell_start: Vec::new(),
            cell_items: Vec::new(),
            people: Vec::new(),
            bounds: Vec::new(),
        };
        scene.build_grid();
        Ok(scene)
    }

    fn cell_range(&self, lo: [f32; 2], hi: [f32; 2]) -> ([usize; 2], [usize; 2]) {
        let idx = |v: f32, o: f32, n: usize| -> usize {
            let c = ((v - o) / self.cell).floor();
            if c.is_nan() || c < 0.0 {
                0
            } else {
                (c as usize).min(n.saturating_sub(1))
            }
        };
        (
            [
                idx(lo[0], self.origin[0], self.nx),
                idx(lo[1], self.origin[1], self.ny),
            ],
            [
                idx(hi[0], self.origin[0], self.nx),
                idx(hi[1], self.origin[1], self.ny),
            ],
        )
    }

    fn cell_center(&self, ix: usize, iy: usize) -> [f32; 2] {
        [
            self.origin[0] + (ix as f32 + 0.5) * self.cell,
            self.origin[1] + (iy as f32 + 0.5) * self.cell,
        ]
    }

    fn build_grid(&mut self) {
        let half_diag = self.cell * std::f32::consts::FRAC_1_SQRT_2 * 1.001 + 1e-4;
        let mut pairs: Vec<(u32, u32)> = Vec::new();
        let n_seg = self.segments.len();
        for (k, s) in self.segments.iter().enumerate() {
            let b = [s.a[0] + s.e[0], s.a[1] + s.e[1]];
            let lo = [s.a[0].min(b[0]), s.a[1].min(b[1])];
            let hi = [s.a[0].max(b[0]), s.a[1].max(b[1])];
            let (l, h) = self.cell_range(lo, hi);
            for iy in l[1]..=h[1] {
                for ix in l[0]..=h[0] {
                    if point_segment_distance(self.cell_center(ix, iy), s.a, s.e) <= half_diag {
                        pairs.push(((iy * self.nx + ix) as u32, k as u32));
                    }
                }
            }
        }
        for (k, p) in self.pillars.iter().enumerate() {
            let (l, h) =
                self.cell_range([p.c[0] - p.r, p.c[1] - p.r], [p.c[0] + p.r, p.c[1] + p.r]);
            for iy in l[1]..=h[1] {
                for ix in l[0]..=h[0] {
                    let cc = self.cell_center(ix, iy);
                    if (cc[0] - p.c[0]).hypot(cc[1] - p.c[1]) <= p.r + half_diag {
                        pairs.push(((iy * self.nx + ix) as u32, (n_seg + k) as u32));
                    }
                }
            }
        }
        pairs.sort_unstable();
        let n_cells = self.nx * self.ny;
        let mut start = vec![0u32; n_cells + 1];
        for &(c, _) in &pairs {
            start[c as usize + 1] += 1;
        }
        for i in 0..n_cells {
            start[i + 1] += start[i];
        }
        self.cell_start = start;
        self.cell_items = pairs.into_iter().map(|(_, item)| item).collect();
    }

    /// Replaces the people (legs) in the scene. Bodies with non-finite values are skipped.
    pub fn set_people<I: IntoIterator<Item = PersonBody>>(&mut self, bodies: I) {
        self.people.clear();
        self.bounds.clear();
        for b in bodies {
            // Keep indices aligned with the world's people: a bad body becomes a body far away
            // that nothing can hit.
            let body = if b.is_finite() {
                b
            } else {
                PersonBody {
                    legs: [[f32::MAX, f32::MAX]; 2],
                    leg_radius: 0.0,
                    height: 0.0,
                }
            };
            self.bounds.push(if b.is_finite() {
                body.bounding_circle()
            } else {
                ([0.0, 0.0], -1.0)
            });
            self.people.push(body);
        }
    }

    /// The people currently in the scene.
    #[must_use]
    pub fn people(&self) -> &[PersonBody] {
        &self.people
    }

    /// Number of static segments (walls, and four per shelf).
    #[must_use]
    pub fn segment_count(&self) -> usize {
        self.segments.len()
    }

    fn items_in(&self, cell: usize) -> &[u32] {
        let (Some(&s), Some(&e)) = (self.cell_start.get(cell), self.cell_start.get(cell + 1))
        else {
            return &[];
        };
        self.cell_items.get(s as usize..e as usize).unwrap_or(&[])
    }

    /// Walks the grid cells along the ray `o + t·d` for `t ∈ [0, t_max]`, in order, calling
    /// `visit(cell, t_exit_of_cell)`; stops when `visit` returns true.
    fn walk<F: FnMut(usize, f32) -> bool>(
        &self,
        o: [f32; 2],
        d: [f32; 2],
        t_max: f32,
        mut visit: F,
    ) {
        let gmin = self.origin;
        let gmax = [
            self.origin[0] + self.nx as f32 * self.cell,
            self.origin[1] + self.ny as f32 * self.cell,
        ];
        // Slab test for the grid's box.
        let mut t0 = 0.0f32;
        let mut t1 = t_max;
        for k in 0..2 {
            if d[k].abs() < 1e-12 {
                if o[k] < gmin[k] || o[k] > gmax[k] {
                    return;
                }
            } else {
                let inv = 1.0 / d[k];
                let (mut a, mut b) = ((gmin[k] - o[k]) * inv, (gmax[k] - o[k]) * inv);
                if a > b {
                    std::mem::swap(&mut a, &mut b);
                }
                t0 = t0.max(a);
                t1 = t1.min(b);
            }
        }
        if t0 > t1 || t0.is_nan() || t1.is_nan() {
            return;
        }
        let p = [o[0] + t0 * d[0], o[1] + t0 * d[1]];
        let n = [self.nx, self.ny];
        let mut i = [0usize; 2];
        let mut step = [0isize; 2];
        let mut t_next = [f32::INFINITY; 2];
        let mut t_delta = [f32::INFINITY; 2];
        for k in 0..2 {
            let c = ((p[k] - gmin[k]) / self.cell).floor();
            i[k] = if c < 0.0 {
                0
            } else {
                (c as usize).min(n[k] - 1)
            };
            if d[k] > 1e-12 {
                step[k] = 1;
                let edge = gmin[k] + (i[k] + 1) as f32 * self.cell;
                t_next[k] = (edge - o[k]) / d[k];
                t_delta[k] = self.cell / d[k];
            } else if d[k] < -1e-12 {
                step[k] = -1;
                let edge = gmin[k] + i[k] as f32 * self.cell;
                t_next[k] = (edge - o[k]) / d[k];
                t_delta[k] = -self.cell / d[k];
            }
        }
        for _ in 0..(self.nx + self.ny + 2) {
            let t_exit = t_next[0].min(t_next[1]);
            if visit(i[1] * self.nx + i[0], t_exit) || t_exit > t1 {
                return;
            }
            let k = usize::from(t_next[1] < t_next[0]);
            match step[k] {
                1 if i[k] + 1 < n[k] => i[k] += 1,
                -1 if i[k] > 0 => i[k] -= 1,
                _ => return,
            }
            t_next[k] += t_delta[k];
        }
    }

    fn wants(&self, owner: Owner, filter: RayFilter) -> bool {
        match owner {
            Owner::Wall(_) => filter.walls,
            Owner::Shelf(_) => filter.shelves,
        }
    }

    /// The nearest surface along the ray from `origin` at `angle` (world frame), up to
    /// `max_range`, among the kinds `filter` admits. A ray starting inside a pillar or a leg
    /// reports the circle's far side. Non-finite input gives `None`.
    #[must_use]
    pub fn cast(
        &self,
        origin: [f32; 2],
        angle: f32,
        max_range: f32,
        filter: RayFilter,
    ) -> Option<Hit> {
        if !(origin[0].is_finite() && origin[1].is_finite() && angle.is_finite())
            || max_range.is_nan()
            || max_range < 0.0
        {
            return None;
        }
        let (s, c) = angle.sin_cos();
        let d = [c, s];
        let mut best: Option<Hit> = None;
        let mut best_t = max_range;
        let n_seg = self.segments.len();
        if filter.walls || filter.shelves || filter.pillars {
            self.walk(origin, d, max_range, |cell, t_exit| {
                for &item in self.items_in(cell) {
                    let item = item as usize;
                    if let Some(seg) = self.segments.get(item) {
                        if !self.wants(seg.owner, filter) {
                            continue;
                        }
                        if let Some(t) = ray_segment(origin, d, seg.a, seg.e)
                            && t <= best_t
                        {
                            best_t = t;
                            best = Some(Hit {
                                distance: t,
                                kind: match seg.owner {
                                    Owner::Wall(i) => HitKind::Wall(i),
                                    Owner::Shelf(i) => HitKind::Shelf(i),
                                },
                            });
                        }
                    } else if let Some(p) = self.pillars.get(item - n_seg) {
                        if !filter.pillars {
                            continue;
                        }
                        if let Some(t) = ray_circle(origin, d, p.c, p.r)
                            && t <= best_t
                        {
                            best_t = t;
                            best = Some(Hit {
                                distance: t,
                                kind: HitKind::Pillar(p.index),
                            });
                        }
                    }
                }
                best.is_some() && best_t <= t_exit
            });
        }
        if filter.people {
            for (person, (body, &(bc, br))) in self.people.iter().zip(&self.bounds).enumerate() {
                if br < 0.0 {
                    continue;
                }
                let m = sub(origin, bc);
                let b = dot(m, d);
                let mm = dot(m, m);
                if (b > 0.0 && mm > br * br) || mm - b * b > br * br || -b - br > best_t {
                    continue;
                }
                for (leg, &lc) in body.legs.iter().enumerate() {
                    if let Some(t) = ray_circle(origin, d, lc, body.leg_radius)
                        && t <= best_t
                    {
                        best_t = t;
                        best = Some(Hit {
                            distance: t,
                            kind: HitKind::Leg { person, leg },
                        });
                    }
                }
            }
        }
        best
    }

    /// True when the straight segment from `from` to `to` (3D points `[x, y, z]`, z above the
    /// floor) is clear: no wall or shelf side it crosses is taller than the segment at the
    /// crossing, and it passes through no pillar and no person's cylinder (centred between the
    /// legs, enclosing both) below their height. Crossings within [`LOS_END_MARGIN_M`] of `to` are ignored (the target's
    /// own surface). Non-finite input is never clear.
    #[must_use]
    pub fn line_of_sight(&self, from: [f32; 3], to: [f32; 3], filter: RayFilter) -> bool {
        if !from.iter().chain(&to).all(|v| v.is_finite()) {
            return false;
        }
        let delta = [to[0] - from[0], to[1] - from[1]];
        let len = delta[0].hypot(delta[1]);
        if len < 1e-6 {
            return true;
        }
        let d = [delta[0] / len, delta[1] / len];
        let t_end = len - LOS_END_MARGIN_M;
        if t_end <= 0.0 {
            return true;
        }
        let z_at = |t: f32| from[2] + (t / len) * (to[2] - from[2]);
        // A cylinder [t_in, t_out] ∩ [0, t_end] blocks when the line is below `height` anywhere
        // in it; z is linear in t, so its minimum is at an end of the interval.
        let cylinder_blocks = |c: [f32; 2], r: f32, height: f32| -> bool {
            match line_circle([from[0], from[1]], d, c, r) {
                Some((t0, t1)) => {
                    let a = t0.max(0.0);
                    let b = t1.min(t_end);
                    a <= b && z_at(a).min(z_at(b)) < height
                }
                None => false,
            }
        };
        let o = [from[0], from[1]];
        let n_seg = self.segments.len();
        let mut blocked = false;
        if filter.walls || filter.shelves || filter.pillars {
            self.walk(o, d, len, |cell, _| {
                for &item in self.items_in(cell) {
                    let item = item as usize;
                    if let Some(seg) = self.segments.get(item) {
                        if !self.wants(seg.owner, filter) {
                            continue;
                        }
                        if let Some(t) = ray_segment(o, d, seg.a, seg.e)
                            && t < t_end
                            && z_at(t) < seg.height
                        {
                            blocked = true;
                            return true;
                        }
                    } else if let Some(p) = self.pillars.get(item - n_seg)
                        && filter.pillars
                        && cylinder_blocks(p.c, p.r, p.height)
                    {
                        blocked = true;
                        return true;
                    }
                }
                false
            });
        }
        if blocked {
            return false;
        }
        if filter.people {
            for (body, &(bc, br)) in self.people.iter().zip(&self.bounds) {
                if br >= 0.0 && cylinder_blocks(bc, br, body.height) {
                    return false;
                }
            }
        }
        true
    }

    /// The closest surface to `p` whose distance is below `radius` (m), among the kinds
    /// `filter` admits: `(distance, what)`; negative distance means `p` is inside a circle.
    /// `None` when nothing is that close or input is not finite.
    #[must_use]
    pub fn nearest_obstacle(
        &self,
        p: [f32; 2],
        radius: f32,
        filter: RayFilter,
    ) -> Option<(f32, HitKind)> {
        if !(p[0].is_finite() && p[1].is_finite() && radius.is_finite() && radius >= 0.0) {
            return None;
        }
        let mut best: Option<(f32, HitKind)> = None;
        let mut consider = |dist: f32, kind: HitKind| {
            if dist < radius && best.is_none_or(|(b, _)| dist < b) {
                best = Some((dist, kind));
            }
        };
        let (l, h) = self.cell_range(
            [p[0] - radius, p[1] - radius],
            [p[0] + radius, p[1] + radius],
        );
        let n_seg = self.segments.len();
        for iy in l[1]..=h[1] {
            for ix in l[0]..=h[0] {
                for &item in self.items_in(iy * self.nx + ix) {
                    let item = item as usize;
                    if let Some(seg) = self.segments.get(item) {
                        if self.wants(seg.owner, filter) {
                            let kind = match seg.owner {
                                Owner::Wall(i) => HitKind::Wall(i),
                                Owner::Shelf(i) => HitKind::Shelf(i),
                            };
                            consider(point_segment_distance(p, seg.a, seg.e), kind);
                        }
                    } else if let Some(c) = self.pillars.get(item - n_seg)
                        && filter.pillars
                    {
                        consider(
                            (p[0] - c.c[0]).hypot(p[1] - c.c[1]) - c.r,
                            HitKind::Pillar(c.index),
                        );
                    }
                }
            }
        }
        if filter.people {
            for (person, (body, &(_, br))) in self.people.iter().zip(&self.bounds).enumerate() {
                if br < 0.0 {
                    continue;
                }
                for (leg, lc) in body.legs.iter().enumerate() {
                    let dist = (p[0] - lc[0]).hypot(p[1] - lc[1]) - body.leg_radius;
                    consider(dist, HitKind::Leg { person, leg });
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Pillar, Shelf, Wall};
    use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn empty() -> World {
        World::empty("t", [-10.0, -10.0, 10.0, 10.0], [0.0, 0.0, 0.0])
    }

    fn wall(a: [f32; 2], b: [f32; 2], height: f32) -> Wall {
        Wall { a, b, height }
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-4
    }

    #[test]
    fn segment_hits_and_misses() {
        let mut w = empty();
        w.walls.push(wall([3.0, -1.0], [3.0, 1.0], 2.5));
        let s = Scene::from_world(&w).unwrap();
        let h = s.cast([0.0, 0.0], 0.0, 20.0, RayFilter::ALL).unwrap();
        assert!(close(h.distance, 3.0));
        assert_eq!(h.kind, HitKind::Wall(0));
        // Diagonal to the segment's end: distance 3/cos(atan(1/3)).
        let a = (1.0f32 / 3.0).atan();
        let h = s.cast([0.0, 0.0], a * 0.999, 20.0, RayFilter::ALL).unwrap();
        assert!((h.distance - 10.0f32.sqrt()).abs() < 1e-2);
        // Just past the end, behind, parallel: miss.
        assert!(s.cast([0.0, 0.0], a * 1.01, 20.0, RayFilter::ALL).is_none());
        assert!(s.cast([0.0, 0.0], PI, 20.0, RayFilter::ALL).is_none());
        assert!(
            s.cast([0.0, 2.0], FRAC_PI_2, 20.0, RayFilter::ALL)
                .is_none()
        );
        // Beyond max range, exactly at it.
        assert!(s.cast([0.0, 0.0], 0.0, 2.9, RayFilter::ALL).is_none());
        assert!(s.cast([0.0, 0.0], 0.0, 3.0, RayFilter::ALL).is_some());
        // Filter.
        let f = RayFilter {
            walls: false,
            ..RayFilter::ALL
        };
        assert!(s.cast([0.0, 0.0], 0.0, 20.0, f).is_none());
        // Origin outside the grid, ray entering it.
        let h = s.cast([-50.0, 0.5], 0.0, 100.0, RayFilter::ALL).unwrap();
        assert!(close(h.distance, 53.0));
        // Non-finite input.
        assert!(s.cast([f32::NAN, 0.0], 0.0, 20.0, RayFilter::ALL).is_none());
        assert!(
            s.cast([0.0, 0.0], f32::INFINITY, 20.0, RayFilter::ALL)
                .is_none()
        );
    }

    #[test]
    fn nearest_of_many_segments_through_grid() {
        // A box of walls 10 × 6 centred at the origin, seen from many origins and angles:
        // the grid result equals the brute-force analytic one.
        let mut w = empty();
        let k = [[-5.0, -3.0], [5.0, -3.0], [5.0, 3.0], [-5.0, 3.0]];
        for i in 0..4 {
            w.walls.push(wall(k[i], k[(i + 1) % 4], 2.5));
        }
        let s = Scene::with_cell_size(&w, 0.37).unwrap();
        for step in 0..360 {
            let ang = step as f32 * PI / 180.0;
            let o = [1.3, -0.7];
            let (sn, cs) = ang.sin_cos();
            let tx = if cs > 0.0 {
                (5.0 - o[0]) / cs
            } else if cs < 0.0 {
                (-5.0 - o[0]) / cs
            } else {
                f32::INFINITY
            };
            let ty = if sn > 0.0 {
                (3.0 - o[1]) / sn
            } else if sn < 0.0 {
                (-3.0 - o[1]) / sn
            } else {
                f32::INFINITY
            };
            let h = s.cast(o, ang, 20.0, RayFilter::ALL).unwrap();
            assert!((h.distance - tx.min(ty)).abs() < 1e-3, "angle {step}");
        }
    }

    #[test]
    fn circles_tangent_inside_and_miss() {
        let mut w = empty();
        w.pillars.push(Pillar {
            center: [5.0, 0.0],
            radius: 1.0,
            height: 2.0,
        });
        let s = Scene::from_world(&w).unwrap();
        let h = s.cast([0.0, 0.0], 0.0, 20.0, RayFilter::ALL).unwrap();
        assert!(close(h.distance, 4.0));
        assert_eq!(h.kind, HitKind::Pillar(0));
        // Tangent at y = 1: touches at x = 5.
        let h = s.cast([0.0, 1.0], 0.0, 20.0, RayFilter::ALL).unwrap();
        assert!(close(h.distance, 5.0));
        assert!(s.cast([0.0, 1.001], 0.0, 20.0, RayFilter::ALL).is_none());
        // Inside: the far side.
        let h = s.cast([5.0, 0.0], FRAC_PI_2, 20.0, RayFilter::ALL).unwrap();
        assert!(close(h.distance, 1.0));
        let h = s.cast([4.5, 0.0], 0.0, 20.0, RayFilter::ALL).unwrap();
        assert!(close(h.distance, 1.5));
        // Behind.
        assert!(s.cast([0.0, 0.0], PI, 20.0, RayFilter::ALL).is_none());
    }

    #[test]
    fn legs_are_hit_with_person_index() {
        let mut s = Scene::from_world(&empty()).unwrap();
        let body = |x: f32| PersonBody {
            legs: [[x, -0.125], [x, 0.125]],
            leg_radius: 0.06,
            height: 1.7,
        };
        s.set_people([body(4.0), body(2.0)]);
        let h = s.cast([0.0, 0.125], 0.0, 20.0, RayFilter::ALL).unwrap();
        assert!(close(h.distance, 1.94));
        assert_eq!(h.kind, HitKind::Leg { person: 1, leg: 1 });
        assert!(s.cast([0.0, 0.125], 0.0, 20.0, RayFilter::STATIC).is_none());
        // Between the legs: miss.
        assert!(s.cast([0.0, 0.0], 0.0, 20.0, RayFilter::ALL).is_none());
        let n = s.nearest_obstacle([2.0, 0.5], 0.5, RayFilter::ALL).unwrap();
        assert!(close(n.0, 0.375 - 0.06));
    }

    #[test]
    fn rotated_rectangle_shelf() {
        let mut w = empty();
        // A 2 × 2 square rotated 45°, centred at (5, 0): its near corner is at x = 5 − √2.
        w.shelves.push(Shelf {
            id: None,
            center: [5.0, 0.0],
            size: [2.0, 2.0],
            yaw: FRAC_PI_4,
            height: 1.0,
        });
        let s = Scene::from_world(&w).unwrap();
        assert_eq!(s.segment_count(), 4);
        let h = s.cast([0.0, 0.0], 0.0, 20.0, RayFilter::ALL).unwrap();
        assert!((h.distance - (5.0 - 2.0f32.sqrt())).abs() < 1e-3);
        assert_eq!(h.kind, HitKind::Shelf(0));
        // From above the corner, straight down: the face y = −x + (5 − √2)… hits at the edge.
        let h = s
            .cast([5.0, 5.0], -FRAC_PI_2, 20.0, RayFilter::ALL)
            .unwrap();
        assert!((h.distance - (5.0 - 2.0f32.sqrt())).abs() < 1e-3);
        // A face hit at 45° incidence: from (0, 5 − ...) along −x … the face from corner
        // (5, −√2) to (5 + √2, 0) is the line y = x − 5 − √2; a ray along +y from (5.5, −5).
        let h = s
            .cast([5.5, -5.0], FRAC_PI_2, 20.0, RayFilter::ALL)
            .unwrap();
        let expect = (5.5 - 5.0 - 2.0f32.sqrt()) + 5.0;
        assert!(
            (h.distance - expect).abs() < 1e-3,
            "{} vs {expect}",
            h.distance
        );
        assert!(
            s.cast([8.0, -5.0], FRAC_PI_2, 20.0, RayFilter::ALL)
                .is_none()
        );
        // A point inside the box is near its sides.
        assert!(
            s.nearest_obstacle([5.0, 1.2], 0.3, RayFilter::ALL)
                .is_some()
        );
        assert!(
            s.nearest_obstacle([0.0, 0.0], 0.3, RayFilter::ALL)
                .is_none()
        );
    }

    #[test]
    fn line_of_sight_respects_heights() {
        let mut w = empty();
        w.shelves.push(Shelf {
            id: None,
            center: [2.0, 0.0],
            size: [0.5, 2.0],
            yaw: 0.0,
            height: 1.0,
        });
        w.walls.push(wall([6.0, -5.0], [6.0, 5.0], 2.5));
        let s = Scene::from_world(&w).unwrap();
        // Camera at 1.2 m looking at a sign at 2.7 m over a 1 m shelf: clear.
        assert!(s.line_of_sight([0.0, 0.0, 1.2], [4.0, 0.0, 2.7], RayFilter::ALL));
        // Target low behind the shelf: the line crosses the shelf below its top.
        assert!(!s.line_of_sight([0.0, 0.0, 1.2], [4.0, 0.0, 0.5], RayFilter::ALL));
        // A taller shelf blocks the high sign too.
        let mut w2 = w.clone();
        w2.shelves[0].height = 2.2;
        let s2 = Scene::from_world(&w2).unwrap();
        assert!(!s2.line_of_sight([0.0, 0.0, 1.2], [4.0, 0.0, 2.7], RayFilter::ALL));
        // The wall (2.5 m) blocks a target behind it at 2.0 m but not one at 3.5 m seen from
        // high up.
        assert!(!s.line_of_sight([5.0, 3.0, 1.2], [7.0, 3.0, 2.0], RayFilter::ALL));
        assert!(s.line_of_sight([5.0, 3.0, 3.0], [7.0, 3.0, 3.5], RayFilter::ALL));
        // A poster on the wall's face is its own surface: clear.
        assert!(s.line_of_sight([5.0, 3.0, 1.2], [6.0, 3.0, 1.5], RayFilter::ALL));
        // Static filter off: nothing blocks.
        let none = RayFilter {
            walls: false,
            shelves: false,
            pillars: false,
            people: false,
        };
        assert!(s2.line_of_sight([0.0, 0.0, 1.2], [4.0, 0.0, 0.5], none));
        assert!(!s.line_of_sight([f32::NAN, 0.0, 1.2], [4.0, 0.0, 2.7], RayFilter::ALL));
    }

    #[test]
    fn line_of_sight_pillars_and_people() {
        let mut w = empty();
        w.pillars.push(Pillar {
            center: [2.0, 2.0],
            radius: 0.3,
            height: 2.0,
        });
        let mut s = Scene::from_world(&w).unwrap();
        assert!(!s.line_of_sight([0.0, 2.0, 1.2], [4.0, 2.0, 1.5], RayFilter::ALL));
        // Passing beside it is clear; passing over it (both ends above 2 m) is clear.
        assert!(s.line_of_sight([0.0, 2.5, 1.2], [4.0, 2.5, 1.5], RayFilter::ALL));
        assert!(s.line_of_sight([0.0, 2.0, 2.1], [4.0, 2.0, 2.2], RayFilter::ALL));
        s.set_people([PersonBody {
            legs: [[2.0, -0.1], [2.0, 0.1]],
            leg_radius: 0.06,
            height: 1.7,
        }]);
        assert!(!s.line_of_sight([0.0, 0.0, 1.2], [4.0, 0.0, 1.5], RayFilter::ALL));
        assert!(s.line_of_sight([0.0, 0.0, 1.2], [4.0, 0.0, 1.5], RayFilter::STATIC));
        // Over the person's head.
        assert!(s.line_of_sight([0.0, 0.0, 1.8], [4.0, 0.0, 2.7], RayFilter::ALL));
    }

    #[test]
    fn bad_geometry_is_an_error() {
        let mut w = empty();
        w.walls.push(wall([0.0, f32::NAN], [1.0, 0.0], 2.5));
        assert!(matches!(
            Scene::from_world(&w),
            Err(SceneError::BadGeometry { what: "wall", .. })
        ));
        let mut w = empty();
        w.pillars.push(Pillar {
            center: [0.0, 0.0],
            radius: 0.0,
            height: 1.0,
        });
        assert!(Scene::from_world(&w).is_err());
        assert!(matches!(
            Scene::with_cell_size(&empty(), 0.0),
            Err(SceneError::BadCellSize(_))
        ));
    }
}
