//! The navigation costmap (§3.6.1: the paper's robot used ROS move_base, whose costmaps "plan
//! navigation paths around dynamic obstacles"): the context map's planning grid with the
//! people the leg detector sees drawn in as obstacles, inflated the way costmap_2d's inflation
//! layer inflates.
//!
//! Costs, as in costmap_2d: [`LETHAL`] on an occupied cell or a person's disc; [`INSCRIBED`]
//! where the robot's centre would put its footprint on a lethal cell (distance ≤ robot
//! radius); `⌊252 · exp(−k (d − r))⌋` out to the inflation radius (costmap_2d's
//! `(INSCRIBED_INFLATED_OBSTACLE − 1) · exp(−cost_scaling_factor · (d − inscribed_radius))`);
//! [`FREE`] beyond. An unknown cell costs at least `unknown_cost`: passable, so the planner can
//! reach frontiers through partly unseen space, but dearer than seen floor.
//!
//! `d` is the exact Euclidean distance between cell centres to the nearest lethal cell, from
//! the separable squared-distance transform of Felzenszwalb and Huttenlocher (2012): two 1-D
//! passes of lower envelopes of parabolas, linear in the number of cells whatever the
//! inflation radius.

use contextslam_core::planning_grid::{CellState, PlanningGrid};

/// An occupied cell or a person's disc.
pub const LETHAL: u8 = 254;
/// Within the robot's radius of a lethal cell: the robot's centre may not go there.
pub const INSCRIBED: u8 = 253;
/// Beyond the inflation radius of every lethal cell, and seen.
pub const FREE: u8 = 0;

/// How the costmap is built.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostmapParams {
    /// Radius of the robot's footprint (the inscribed radius) (m).
    pub robot_radius_m: f32,
    /// Distance from a lethal cell out to which costs decay (m), ≥ the robot radius.
    pub inflation_radius_m: f32,
    /// Exponential decay rate `k` of the inflation costs (1/m).
    pub cost_scaling: f32,
    /// Least cost of an unknown cell, ≤ [`INSCRIBED`] (253 makes unknown space impassable).
    pub unknown_cost: u8,
    /// A person seen by the leg detector is a lethal disc of this radius, then inflated like
    /// a wall (m).
    pub person_radius_m: f32,
}

impl Default for CostmapParams {
    fn default() -> Self {
        CostmapParams {
            robot_radius_m: 0.22,
            inflation_radius_m: 0.55,
            cost_scaling: 10.0,
            unknown_cost: 60,
            person_radius_m: 0.35,
        }
    }
}

/// Why a costmap cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CostmapError {
    /// A parameter is out of range.
    #[error("costmap parameter `{field}` {requirement}")]
    BadParam {
        /// The field.
        field: &'static str,
        /// What it must be.
        requirement: &'static str,
    },
    /// The planning grid does not hold its invariant.
    #[error("the planning grid is not valid")]
    BadGrid,
    /// A person's position is NaN or infinite.
    #[error("person {index} has a non-finite position")]
    NonFinitePerson {
        /// Index in the people slice.
        index: usize,
    },
}

impl CostmapParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`CostmapError::BadParam`] naming the first bad field.
    pub fn validate(&self) -> Result<(), CostmapError> {
        let bad = |field, requirement| Err(CostmapError::BadParam { field, requirement });
        if !(self.robot_radius_m.is_finite() && self.robot_radius_m >= 0.0) {
            return bad("robot_radius_m", "must be finite and ≥ 0");
        }
        if !(self.inflation_radius_m.is_finite() && self.inflation_radius_m >= self.robot_radius_m)
        {
            return bad("inflation_radius_m", "must be finite and ≥ robot_radius_m");
        }
        if !(self.cost_scaling.is_finite() && self.cost_scaling >= 0.0) {
            return bad("cost_scaling", "must be finite and ≥ 0");
        }
        if self.unknown_cost > INSCRIBED {
            return bad("unknown_cost", "must be ≤ 253 (lethal is for obstacles)");
        }
        if !(self.person_radius_m.is_finite() && self.person_radius_m >= 0.0) {
            return bad("person_radius_m", "must be finite and ≥ 0");
        }
        Ok(())
    }
}

/// A costmap over the cells of a planning grid (same size, resolution and origin; row-major,
/// x fastest).
///
/// Invariant ([`Costmap::is_valid`]): `width, height ≥ 1`; `cost` and `distance` hold
/// `width · height` cells; `resolution` finite and > 0; `origin` finite; a cell is [`LETHAL`]
/// exactly when its distance is 0; every distance is ≥ 0 (+∞ when there is no lethal cell).
#[derive(Clone, Debug)]
pub struct Costmap {
    width: u32,
    height: u32,
    resolution: f32,
    origin: [f32; 2],
    cost: Vec<u8>,
    distance: Vec<f32>,
}

/// Marks the cells whose centre lies within `radius` of `p` (and the cell holding `p`).
fn mark_disc(lethal: &mut [bool], grid: &PlanningGrid<'_>, p: [f32; 2], radius: f32) -> Option<()> {
    let res = f64::from(grid.resolution());
    let o = grid.origin();
    // Cell coordinates of p, as continuous numbers: cell c covers [c, c + 1).
    let px = (f64::from(p[0]) - f64::from(o[0])) / res;
    let py = (f64::from(p[1]) - f64::from(o[1])) / res;
    let r = f64::from(radius) / res;
    let (w, h) = (i64::from(grid.width()), i64::from(grid.height()));
    // `as` saturates for huge values; the clamps keep the range inside the grid.
    let x0 = ((px - r).floor() as i64).max(0);
    let x1 = ((px + r).ceil() as i64).min(w.checked_sub(1)?);
    let y0 = ((py - r).floor() as i64).max(0);
    let y1 = ((py + r).ceil() as i64).min(h.checked_sub(1)?);
    let own = (px.floor() as i64, py.floor() as i64);
    // Bounded by the disc's bounding box clipped to the grid.
    for cy in y0..=y1 {
        for cx in x0..=x1 {
            let dx = cx as f64 + 0.5 - px;
            let dy = cy as f64 + 0.5 - py;
            if dx * dx + dy * dy <= r * r || (cx, cy) == own {
                let i = usize::try_from(cy.checked_mul(w)?.checked_add(cx)?).ok()?;
                if let Some(slot) = lethal.get_mut(i) {
                    *slot = true;
                }
            }
        }
    }
    Some(())
}

/// One pass of the squared Euclidean distance transform (Felzenszwalb–Huttenlocher): `out[q] =
/// min_p (q − p)² + f[p]` over the finite `f[p]` (+∞ when there is none). `v`, `z` are scratch.
fn edt_1d(f: &[f64], out: &mut [f64], v: &mut Vec<usize>, z: &mut Vec<f64>) {
    v.clear();
    z.clear();
    let sq = |q: usize| (q as f64) * (q as f64);
    // Lower envelope of the parabolas rooted at the finite samples; z[k] is where parabola k
    // starts being the lowest. Each q is pushed once and popped at most once.
    for (q, &fq) in f.iter().enumerate() {
        if !fq.is_finite() {
            continue;
        }
        let s = loop {
            let (Some(&p), Some(&zp)) = (v.last(), z.last()) else {
                break f64::NEG_INFINITY;
            };
            let fp = f.get(p).copied().unwrap_or(f64::INFINITY);
            let s = ((fq + sq(q)) - (fp + sq(p))) / (2.0 * (q as f64 - p as f64));
            if s <= zp {
                v.pop();
                z.pop();
            } else {
                break s;
            }
        };
        v.push(q);
        z.push(s);
    }
    let mut k = 0usize;
    for (q, slot) in out.iter_mut().enumerate() {
        // k only moves forward: bounded by v.len() over the whole pass.
        while z.get(k.saturating_add(1)).is_some_and(|&zn| zn < q as f64) {
            k = k.saturating_add(1);
        }
        *slot = match v.get(k) {
            Some(&p) => {
                let d = q as f64 - p as f64;
                d * d + f.get(p).copied().unwrap_or(f64::INFINITY)
            }
            None => f64::INFINITY,
        };
    }
}

/// Squared distance (in cells², between centres) from every cell to the nearest `true` cell.
fn squared_distance(lethal: &[bool], w: usize, h: usize) -> Vec<f64> {
    let n = w.saturating_mul(h);
    let mut d: Vec<f64> = lethal
        .iter()
        .take(n)
        .map(|&l| if l { 0.0 } else { f64::INFINITY })
        .collect();
    let mut v = Vec::new();
    let mut z = Vec::new();
    // Columns (along y), through a buffer.
    let mut col = vec![0.0; h];
    let mut col_out = vec![0.0; h];
    for x in 0..w {
        for (y, c) in col.iter_mut().enumerate() {
            *c = d.get(y * w + x).copied().unwrap_or(f64::INFINITY);
        }
        edt_1d(&col, &mut col_out, &mut v, &mut z);
        for (y, &c) in col_out.iter().enumerate() {
            if let Some(slot) = d.get_mut(y * w + x) {
                *slot = c;
            }
        }
    }
    // Rows (along x).
    let mut row_out = vec![0.0; w];
    for row in d.chunks_mut(w) {
        edt_1d(row, &mut row_out, &mut v, &mut z);
        row.copy_from_slice(&row_out);
    }
    d
}

impl Costmap {
    /// The costmap of `grid` with `people` (map-frame positions) drawn in as lethal discs.
    ///
    /// Cost: two distance-transform passes over the cells plus the people's discs.
    ///
    /// # Errors
    /// [`CostmapError`] for bad parameters, an invalid grid or a non-finite person.
    pub fn build(
        grid: &PlanningGrid<'_>,
        people: &[[f32; 2]],
        params: &CostmapParams,
    ) -> Result<Costmap, CostmapError> {
        params.validate()?;
        if !grid.is_valid() {
            return Err(CostmapError::BadGrid);
        }
        let (w, h) = (grid.width() as usize, grid.height() as usize);
        let n = w.checked_mul(h).ok_or(CostmapError::BadGrid)?;
        let cells = grid.cells().get(..n).ok_or(CostmapError::BadGrid)?;
        let mut lethal: Vec<bool> = cells.iter().map(|&c| c == CellState::Occupied).collect();
        for (index, p) in people.iter().enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(CostmapError::NonFinitePerson { index });
            }
            // None only for an empty grid, which `is_valid` excludes.
            mark_disc(&mut lethal, grid, *p, params.person_radius_m)
                .ok_or(CostmapError::BadGrid)?;
        }
        let d2 = squared_distance(&lethal, w, h);
        let res = f64::from(grid.resolution());
        let r = f64::from(params.robot_radius_m);
        let infl = f64::from(params.inflation_radius_m);
        let k = f64::from(params.cost_scaling);
        let mut cost = Vec::with_capacity(n);
        let mut distance = Vec::with_capacity(n);
        for (&d2, &state) in d2.iter().zip(cells) {
            let d = d2.sqrt() * res;
            let inflated = if d2 == 0.0 {
                LETHAL
            } else if d <= r {
                INSCRIBED
            } else if d <= infl {
                // In (0, 252): the exponent is negative. Truncated, as costmap_2d does.
                (f64::from(INSCRIBED - 1) * (-k * (d - r)).exp()) as u8
            } else {
                FREE
            };
            let c = if state == CellState::Unknown && inflated != LETHAL {
                inflated.max(params.unknown_cost)
            } else {
                inflated
            };
            cost.push(c);
            distance.push(d as f32);
        }
        Ok(Costmap {
            width: grid.width(),
            height: grid.height(),
            resolution: grid.resolution(),
            origin: grid.origin(),
            cost,
            distance,
        })
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let n = (self.width as usize).checked_mul(self.height as usize);
        self.width >= 1
            && self.height >= 1
            && n == Some(self.cost.len())
            && n == Some(self.distance.len())
            && self.resolution.is_finite()
            && self.resolution > 0.0
            && self.origin[0].is_finite()
            && self.origin[1].is_finite()
            && self
                .cost
                .iter()
                .zip(&self.distance)
                .all(|(&c, &d)| d >= 0.0 && ((c == LETHAL) == (d == 0.0)))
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

    /// All costs, row-major (x fastest).
    #[must_use]
    pub fn costs(&self) -> &[u8] {
        &self.cost
    }

    /// Index of a cell, `None` outside.
    #[must_use]
    pub fn index(&self, cx: u32, cy: u32) -> Option<usize> {
        if cx >= self.width || cy >= self.height {
            return None;
        }
        (cy as usize)
            .checked_mul(self.width as usize)?
            .checked_add(cx as usize)
    }

    /// The cell holding world point `p`; `None` outside or for a non-finite point (the same
    /// rule as [`PlanningGrid::cell_of`]).
    #[must_use]
    pub fn cell_of(&self, p: [f32; 2]) -> Option<(u32, u32)> {
        let fx = ((p[0] - self.origin[0]) / self.resolution).floor();
        let fy = ((p[1] - self.origin[1]) / self.resolution).floor();
        if !(fx >= 0.0 && fy >= 0.0 && fx < self.width as f32 && fy < self.height as f32) {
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

    /// The cost of a cell, `None` outside.
    #[must_use]
    pub fn cost(&self, cx: u32, cy: u32) -> Option<u8> {
        self.index(cx, cy).and_then(|i| self.cost.get(i)).copied()
    }

    /// The cost at a world point, `None` outside.
    #[must_use]
    pub fn cost_at(&self, p: [f32; 2]) -> Option<u8> {
        self.cell_of(p).and_then(|(cx, cy)| self.cost(cx, cy))
    }

    /// True when the robot's centre may be on the cell (cost below [`INSCRIBED`]); false
    /// outside the map.
    #[must_use]
    pub fn is_traversable(&self, cx: u32, cy: u32) -> bool {
        self.cost(cx, cy).is_some_and(|c| c < INSCRIBED)
    }

    /// Exact distance between this cell's centre and the nearest lethal cell's (m); +∞ when
    /// there is no lethal cell; `None` outside.
    #[must_use]
    pub fn distance_to_lethal(&self, cx: u32, cy: u32) -> Option<f32> {
        self.index(cx, cy)
            .and_then(|i| self.distance.get(i))
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A `w × h` grid at 0.1 m, origin (0, 0), states from `f(cx, cy)`.
    fn cells(w: u32, h: u32, f: impl Fn(u32, u32) -> CellState) -> Vec<CellState> {
        (0..h)
            .flat_map(|cy| (0..w).map(move |cx| (cx, cy)))
            .map(|(cx, cy)| f(cx, cy))
            .collect()
    }

    fn build(c: &[CellState], w: u32, h: u32, people: &[[f32; 2]]) -> Costmap {
        let g = PlanningGrid::new(c, w, h, 0.1, [0.0, 0.0]).unwrap();
        let m = Costmap::build(&g, people, &CostmapParams::default()).unwrap();
        assert!(m.is_valid());
        m
    }

    /// `⌊252 · exp(−10 (d − 0.22))⌋`, the formula with the default parameters.
    fn decay(d: f64) -> u8 {
        (252.0 * (-10.0 * (d - 0.22)).exp()) as u8
    }

    #[test]
    fn a_wall_is_lethal_inscribed_within_the_radius_then_decays_then_free() {
        // A wall along x = 10 (column), free elsewhere.
        let (w, h) = (30, 20);
        let c = cells(w, h, |cx, _| {
            if cx == 10 {
                CellState::Occupied
            } else {
                CellState::Free
            }
        });
        let m = build(&c, w, h, &[]);
        let row = 10;
        let expect = [
            (10, LETHAL),
            (11, INSCRIBED), // 0.1 m
            (12, INSCRIBED), // 0.2 m ≤ 0.22
            (13, decay(0.3)),
            (14, decay(0.4)),
            (15, decay(0.5)),
            (16, FREE), // 0.6 m > 0.55
            (20, FREE), // and its mirror, cell 0
        ];
        assert_eq!(decay(0.3), 113);
        assert_eq!(decay(0.4), 41);
        assert_eq!(decay(0.5), 15);
        for (cx, want) in expect {
            assert_eq!(m.cost(cx, row), Some(want), "cell {cx}");
            // Symmetric on the other side.
            let mirrored = 20 - cx;
            assert_eq!(m.cost(mirrored, row), Some(want), "cell {mirrored}");
        }
        assert!((m.distance_to_lethal(13, row).unwrap() - 0.3).abs() < 1e-6);
        assert!(m.is_traversable(13, row));
        assert!(!m.is_traversable(12, row));
        assert!(!m.is_traversable(10, row));
        assert!(!m.is_traversable(w, row));
        // World lookups.
        assert_eq!(m.cost_at([1.05, 1.05]), Some(LETHAL));
        assert_eq!(m.cost_at([-0.01, 1.0]), None);
        assert_eq!(m.cost_at([f32::NAN, 1.0]), None);
    }

    #[test]
    fn a_diagonal_distance_is_euclidean() {
        // One obstacle cell; the cell (3, 4) cells away is 0.5 m from it.
        let (w, h) = (20, 20);
        let c = cells(w, h, |cx, cy| {
            if (cx, cy) == (5, 5) {
                CellState::Occupied
            } else {
                CellState::Free
            }
        });
        let m = build(&c, w, h, &[]);
        assert!((m.distance_to_lethal(8, 9).unwrap() - 0.5).abs() < 1e-6);
        assert_eq!(m.cost(8, 9), Some(decay(0.5)));
        assert_eq!(m.cost(6, 6), Some(INSCRIBED)); // 0.141 m
        assert_eq!(m.cost(7, 6), Some(decay(0.05f64.sqrt())));
    }

    #[test]
    fn a_person_is_a_lethal_disc_in_free_space() {
        let (w, h) = (40, 40);
        let c = cells(w, h, |_, _| CellState::Free);
        let empty = build(&c, w, h, &[]);
        assert!(empty.costs().iter().all(|&c| c == FREE));
        assert_eq!(empty.distance_to_lethal(0, 0), Some(f32::INFINITY));
        let m = build(&c, w, h, &[[2.0, 2.0]]);
        for cy in 0..h {
            for cx in 0..w {
                let p = m.center(cx, cy);
                let d = ((p[0] - 2.0).powi(2) + (p[1] - 2.0).powi(2)).sqrt();
                let cost = m.cost(cx, cy).unwrap();
                if d <= 0.35 - 1e-4 {
                    assert_eq!(cost, LETHAL, "({cx}, {cy}) at {d}");
                } else if d > 0.35 + 1e-4 {
                    assert_ne!(cost, LETHAL, "({cx}, {cy}) at {d}");
                }
                if d > 0.35 + 0.55 + 0.01 {
                    assert_eq!(cost, FREE, "({cx}, {cy}) at {d}");
                }
            }
        }
        // The disc's outermost cell on the row y = 2.05 is centred at x = 2.25; the inscribed
        // ring reaches 0.2 m beyond it, then the costs decay.
        assert_eq!(m.cost_at([2.25, 2.05]), Some(LETHAL));
        assert_eq!(m.cost_at([2.45, 2.05]), Some(INSCRIBED));
        assert_eq!(m.cost_at([2.55, 2.05]), Some(decay(0.3)));
        // A person partly off the map is clipped; one far away changes nothing.
        let edge = build(&c, w, h, &[[-0.2, 2.0]]);
        assert_eq!(edge.cost(0, 20), Some(LETHAL));
        let far = build(&c, w, h, &[[1e30, -1e30]]);
        assert!(far.costs().iter().all(|&c| c == FREE));
        // A person with a tiny radius still marks the cell it stands in.
        let g = PlanningGrid::new(&c, w, h, 0.1, [0.0, 0.0]).unwrap();
        let p = CostmapParams {
            person_radius_m: 0.0,
            ..Default::default()
        };
        let tiny = Costmap::build(&g, &[[2.03, 2.07]], &p).unwrap();
        assert_eq!(tiny.cost(20, 20), Some(LETHAL));
        assert_eq!(tiny.costs().iter().filter(|&&c| c == LETHAL).count(), 1);
    }

    #[test]
    fn unknown_cells_get_the_unknown_cost_at_least() {
        let (w, h) = (30, 10);
        // Unknown right half, a wall at column 0.
        let c = cells(w, h, |cx, _| match cx {
            0 => CellState::Occupied,
            15.. => CellState::Unknown,
            _ => CellState::Free,
        });
        let m = build(&c, w, h, &[]);
        assert_eq!(m.cost(20, 5), Some(60));
        assert_eq!(m.cost(10, 5), Some(FREE));
        assert!(m.is_traversable(20, 5));
        // Unknown near a wall: the larger of the two.
        let c = cells(w, h, |cx, _| match cx {
            0 => CellState::Occupied,
            _ => CellState::Unknown,
        });
        let m = build(&c, w, h, &[]);
        assert_eq!(m.cost(1, 5), Some(INSCRIBED));
        assert_eq!(m.cost(3, 5), Some(decay(0.3).max(60)));
        assert_eq!(m.cost(5, 5), Some(60));
    }

    #[test]
    fn bad_params_and_people_are_rejected() {
        let c = cells(4, 4, |_, _| CellState::Free);
        let g = PlanningGrid::new(&c, 4, 4, 0.1, [0.0, 0.0]).unwrap();
        let d = CostmapParams::default();
        let bad = [
            (
                CostmapParams {
                    robot_radius_m: -0.1,
                    ..d
                },
                "robot_radius_m",
            ),
            (
                CostmapParams {
                    robot_radius_m: f32::NAN,
                    ..d
                },
                "robot_radius_m",
            ),
            (
                CostmapParams {
                    inflation_radius_m: 0.1,
                    ..d
                },
                "inflation_radius_m",
            ),
            (
                CostmapParams {
                    inflation_radius_m: f32::INFINITY,
                    ..d
                },
                "inflation_radius_m",
            ),
            (
                CostmapParams {
                    cost_scaling: -1.0,
                    ..d
                },
                "cost_scaling",
            ),
            (
                CostmapParams {
                    unknown_cost: 254,
                    ..d
                },
                "unknown_cost",
            ),
            (
                CostmapParams {
                    person_radius_m: f32::NAN,
                    ..d
                },
                "person_radius_m",
            ),
        ];
        for (p, name) in bad {
            match Costmap::build(&g, &[], &p) {
                Err(CostmapError::BadParam { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        assert_eq!(
            Costmap::build(&g, &[[0.0, 0.0], [f32::NAN, 1.0]], &d).err(),
            Some(CostmapError::NonFinitePerson { index: 1 })
        );
    }

    /// Brute force: distance from each cell centre to the nearest lethal centre.
    fn brute(lethal: &[bool], w: usize, h: usize) -> Vec<f64> {
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| {
                let mut best = f64::INFINITY;
                for (j, &l) in lethal.iter().enumerate() {
                    if l {
                        let (lx, ly) = (j % w, j / w);
                        let dx = x as f64 - lx as f64;
                        let dy = y as f64 - ly as f64;
                        best = best.min(dx * dx + dy * dy);
                    }
                }
                best
            })
            .collect()
    }

    proptest! {
        #[test]
        fn the_distance_transform_is_exact(
            w in 1usize..24,
            h in 1usize..24,
            bits in proptest::collection::vec(proptest::bool::weighted(0.08), 24 * 24),
        ) {
            let lethal = &bits[..w * h];
            let fast = squared_distance(lethal, w, h);
            let slow = brute(lethal, w, h);
            prop_assert_eq!(fast, slow);
        }

        #[test]
        fn costs_follow_distances(
            w in 1u32..30,
            h in 1u32..30,
            states in proptest::collection::vec(0u8..3, 900),
            people in proptest::collection::vec((-1.0f32..4.0, -1.0f32..4.0), 0..3),
        ) {
            let c: Vec<CellState> = states[..(w * h) as usize]
                .iter()
                .map(|s| match s { 0 => CellState::Free, 1 => CellState::Unknown, _ => CellState::Occupied })
                .collect();
            let people: Vec<[f32; 2]> = people.iter().map(|&(x, y)| [x, y]).collect();
            let g = PlanningGrid::new(&c, w, h, 0.1, [0.0, 0.0]).unwrap();
            let m = Costmap::build(&g, &people, &CostmapParams::default()).unwrap();
            prop_assert!(m.is_valid());
            for cy in 0..h {
                for cx in 0..w {
                    let cost = m.cost(cx, cy).unwrap();
                    let d = m.distance_to_lethal(cx, cy).unwrap();
                    let state = g.state(cx, cy);
                    if state == CellState::Occupied {
                        prop_assert_eq!(cost, LETHAL);
                    }
                    if cost != LETHAL {
                        prop_assert!(d >= 0.1 - 1e-6);
                    }
                    prop_assert_eq!(cost == INSCRIBED, d > 0.0 && d <= 0.22);
                    if d > 0.55 {
                        let want = if state == CellState::Unknown { 60 } else { FREE };
                        prop_assert_eq!(cost, want);
                    }
                    if state == CellState::Unknown && cost != LETHAL {
                        prop_assert!(cost >= 60);
                    }
                }
            }
        }
    }
}
