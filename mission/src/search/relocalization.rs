//! Global relocalization in a saved context map (issue 8): where is the robot, when it does not
//! know where it starts (carried, or rebooted mid-store)?
//!
//! The input is what the robot gathers while it turns in place (and on the short probe it
//! drives between turns, [`turn_and_relocalize`]): lidar scans (robot-frame hit points) and
//! text sightings (string, range and bearing), each stamped with the odometry pose at its time; and the map of an earlier visit ([`crate::context_map_file::SavedMap`]): its
//! finest occupancy level and its text landmarks. The output is the map pose of the odometry
//! frame, with the score of the best hypothesis, that of the best *distinct* one, and whether
//! the margin between them is clear enough to act on.
//!
//! In a store of identical aisles the walls alone are ambiguous — the contextSLAM paper's point
//! is that the text makes such places distinct. The method therefore scores every hypothesis
//! twice: against the walls (a likelihood field) and against the text landmarks.
//!
//! # Method
//!
//! 1. **Likelihood field.** The grid is cropped to its known cells (plus a margin), and the
//!    exact Euclidean distance from every cell to the nearest occupied cell is computed (the
//!    two-pass separable transform of Felzenszwalb & Huttenlocher), capped at
//!    [`RelocalizationParams::field_cap_m`]. Per cell, the log-likelihood of a scan point there
//!    is `ln(f + (1 − f)·exp(−d²/2σ²))` with a floor `f` ([`RelocalizationParams::floor`]) for
//!    points that fall far from any wall (people, changes, clutter) or off the map.
//! 2. **Scan points.** The most recent [`RelocalizationParams::max_scans`] scans are merged into
//!    the robot frame of the last scan through their odometry, and decimated, evenly in bearing,
//!    to at most [`RelocalizationParams::max_points`].
//! 3. **Coarse search.** Every free cell (log-odds < 0, at least
//!    [`RelocalizationParams::min_clearance_m`] from an occupied one) on a lattice of
//!    [`RelocalizationParams::lattice_m`], times headings every
//!    [`RelocalizationParams::heading_step_rad`], is scored with a wide σ
//!    ([`RelocalizationParams::coarse_sigma_m`], tolerant of the lattice's offset). The best
//!    [`RelocalizationParams::keep`] are kept with non-maximum suppression, so they are distinct
//!    places rather than the neighbours of one.
//! 4. **Refinement.** Each is hill-climbed on (x, y, θ) with shrinking steps, first on the wide
//!    field, then on the narrow one ([`RelocalizationParams::fine_sigma_m`]), both interpolated
//!    bilinearly so the score is continuous below the cell size.
//! 5. **Text.** Each sighting is carried into the map by the hypothesis
//!    (`frame ⊕ odometry ⊕ (r cos b, r sin b)`) and compared, by Mahalanobis distance, with the
//!    nearest saved landmark of the same string; the covariance is the landmark's, plus the
//!    measurement's (range and bearing noise rotated into the map), plus an allowance for the
//!    pose's own error (position and heading × range). Its log-likelihood is `−½ m²`, floored at
//!    `−½ gate` — the miss penalty, also when no landmark has the string.
//! 6. **Decision.** `score = scan_weight · mean scan log-likelihood + text_weight · mean text
//!    log-likelihood`. The best hypothesis wins; the runner-up is the best hypothesis more than
//!    [`RelocalizationParams::distinct_m`] or [`RelocalizationParams::distinct_rad`] from it.
//!    The result is **accepted** when (a) at least [`RelocalizationParams::min_inlier_fraction`]
//!    of the scan points lie within [`RelocalizationParams::inlier_m`] of a wall (the robot is
//!    in this map), and (b) there is no runner-up, or the best beats it by at least
//!    [`RelocalizationParams::accept_margin`].
//!
//! Means rather than sums make the two terms independent of how many points and sightings there
//! are: consecutive sightings of one sign, like neighbouring beams, are not independent evidence,
//! and counting them as such would let whichever sensor fires more often decide.
//!
//! # Cost
//!
//! With `G` cells in the cropped grid, `C` free lattice cells, `H` headings, `N` points, `K` kept
//! hypotheses, `I` refinement iterations, `T` sightings and `L` landmarks: the field is `O(G)`,
//! the coarse search `O(C·H·N)` (bounded by [`RelocalizationParams::max_candidates`] poses), the
//! refinement `O(K·I·N)`, the text `O(K·T·L)`. Memory is `O(G + C·H)`.
//!
//! # Guarantees
//!
//! No panics on any input: a grid, a scan or parameters that cannot be used give a
//! [`RelocalizationError`]; non-finite points, sightings and landmarks are left out (and
//! counted). Every loop has a bound (the sizes above, the parameters' iteration counts). The
//! result is deterministic: no hash maps, no randomness, sorts with total orders and index
//! tie-breaks, so the same input gives bit-identical output on one build.

use crate::context_map_file::{DenseGrid, SavedLandmark};
use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::geometry::{Pose2, wrap_angle};
use std::f32::consts::PI;

/// The tuning of [`relocalize`]: one set for every store (the defaults), each value's reason
/// given beside it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelocalizationParams {
    /// Most scans merged, the most recent ones. A 360° lidar sees everything from one place in
    /// one scan; older scans add redundancy but also the odometry's heading drift, which grows
    /// with the rotation since they were taken, so only the last few are merged.
    pub max_scans: usize,
    /// Most points scored (after merging). 240 keeps the coarse search cheap while leaving every
    /// wall of a store many points.
    pub max_points: usize,
    /// Points farther than this from the robot are left out (m): beyond any store's extent,
    /// and it keeps the arithmetic on cell indices far from f32's limits.
    pub max_point_range_m: f32,
    /// Distance cap of the likelihood field (m): beyond it every point scores the floor anyway.
    pub field_cap_m: f32,
    /// Likelihood floor `f` of a point far from every wall, in (0, 1): the share of points
    /// expected to hit something the map does not hold (people, moved shelves).
    pub floor: f32,
    /// σ of the coarse search and of the first refinement stage (m): wide enough that a
    /// lattice offset of half a step and half a heading step still scores near the truth.
    pub coarse_sigma_m: f32,
    /// σ of the final stage and of the reported scan score (m): the map's cell plus the
    /// lidar's noise.
    pub fine_sigma_m: f32,
    /// Spacing of the candidate positions (m).
    pub lattice_m: f32,
    /// Spacing of the candidate headings (rad).
    pub heading_step_rad: f32,
    /// A candidate position must be at least this far from an occupied cell (m): the robot's
    /// body does not fit closer (its radius is 0.22 m; less, to allow for the map's error).
    pub min_clearance_m: f32,
    /// Coarse candidates kept for refinement.
    pub keep: usize,
    /// Non-maximum suppression of the coarse search: a kept candidate is at least this far
    /// from every better one (m) …
    pub nms_m: f32,
    /// … or turned at least this much from it (rad).
    pub nms_rad: f32,
    /// Most hill-climbing iterations per refinement stage.
    pub refine_iterations: usize,
    /// Smallest position step of the hill climbing (m): below it the map's cells decide.
    pub refine_min_step_m: f32,
    /// Smallest heading step of the hill climbing (rad).
    pub refine_min_step_rad: f32,
    /// Weight of the mean scan log-likelihood in the score.
    pub scan_weight: f32,
    /// Weight of the mean text log-likelihood in the score.
    pub text_weight: f32,
    /// Position error allowed for in the text term (m, one σ): the hypothesis' own error.
    pub text_position_sigma_m: f32,
    /// Heading error allowed for in the text term (rad, one σ), times the range: the
    /// hypothesis' heading error and the odometry's drift since the sighting.
    pub text_heading_sigma_rad: f32,
    /// Mahalanobis² beyond which a sighting counts as a miss; the miss costs `½ gate`. 9.21 is
    /// the 99 % point of χ² with two degrees of freedom (the filter's association gate).
    pub text_gate: f32,
    /// Two hypotheses farther apart than this are distinct places (m) …
    pub distinct_m: f32,
    /// … or distinct headings (rad).
    pub distinct_rad: f32,
    /// A point within this of a wall counts as an inlier (m).
    pub inlier_m: f32,
    /// Least inlier fraction for an accepted result: below it the scan does not fit the map.
    pub min_inlier_fraction: f32,
    /// Least margin of the best score over the runner-up's for an accepted result. The text
    /// term of a hypothesis in the wrong aisle is up to `text_weight · ½ gate` (9.2) below the
    /// right one's; the weighted scan terms of an aisle and its image differed by less than 0.1
    /// in the identical-aisles trials.
    pub accept_margin: f32,
    /// Most coarse candidate poses (positions × headings): the bound on the coarse search's
    /// time and memory (16 bytes each). A larger map needs a coarser lattice.
    pub max_candidates: usize,
    /// Most cells of the cropped grid.
    pub max_cells: usize,
}

impl Default for RelocalizationParams {
    fn default() -> Self {
        RelocalizationParams {
            max_scans: 3,
            max_points: 240,
            max_point_range_m: 40.0,
            field_cap_m: 1.0,
            floor: 0.05,
            coarse_sigma_m: 0.25,
            fine_sigma_m: 0.06,
            lattice_m: 0.2,
            heading_step_rad: 5.0_f32.to_radians(),
            min_clearance_m: 0.15,
            keep: 24,
            nms_m: 0.5,
            nms_rad: 0.35,
            refine_iterations: 60,
            refine_min_step_m: 0.005,
            refine_min_step_rad: 0.002,
            scan_weight: 20.0,
            text_weight: 2.0,
            text_position_sigma_m: 0.15,
            text_heading_sigma_rad: 0.05,
            text_gate: 9.21,
            distinct_m: 1.0,
            distinct_rad: 0.5,
            inlier_m: 0.1,
            min_inlier_fraction: 0.5,
            accept_margin: 2.0,
            max_candidates: 4_000_000,
            max_cells: 16_000_000,
        }
    }
}

/// One lidar scan: the robot-frame hit points and the odometry pose at its time.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanSample {
    /// The odometry pose when the scan was taken.
    pub odometry: Pose2,
    /// Hit points in the robot frame (m).
    pub points: Vec<[f32; 2]>,
}

/// One text sighting: the string, its range and bearing, and the odometry pose at its time.
#[derive(Clone, Debug, PartialEq)]
pub struct TextSample {
    /// The odometry pose when the string was read.
    pub odometry: Pose2,
    /// The string.
    pub text: String,
    /// Where, in the robot frame, with its noise.
    pub measurement: RangeBearing,
}

/// The answer of [`relocalize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relocalization {
    /// Map pose of the odometry frame: `map_pose = frame ⊕ odometry_pose`.
    pub frame: Pose2,
    /// The map pose at the last scan (`frame ⊕` its odometry).
    pub pose: Pose2,
    /// The best hypothesis' score (higher is better; at most 0).
    pub score: f32,
    /// The best distinct hypothesis' score (more than `distinct_m` or `distinct_rad` away).
    pub runner_up: Option<f32>,
    /// The best hypothesis' scan part (mean log-likelihood, before the weight).
    pub scan_score: f32,
    /// The best hypothesis' text part (mean log-likelihood, before the weight; 0 without text).
    pub text_score: f32,
    /// Fraction of the scan points within `inlier_m` of a wall at the best pose.
    pub inlier_fraction: f32,
    /// Refined hypotheses compared (mutually distinct).
    pub hypotheses: usize,
    /// Coarse candidate poses scored.
    pub candidates: usize,
    /// Scan points used (after merging and decimation).
    pub points_used: usize,
    /// Text sightings used (valid ones).
    pub texts_used: usize,
    /// Whether the margin is clear and the scan fits (see the [module docs](self)).
    pub accepted: bool,
}

/// Input [`relocalize`] cannot use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RelocalizationError {
    /// No scans.
    #[error("no scans: relocalization needs at least one lidar scan")]
    NoScans,
    /// The last scan's odometry is not a valid pose, so there is no frame to answer in.
    #[error("the last scan's odometry pose is not finite")]
    BadOdometry,
    /// No usable point in the merged scans.
    #[error("no usable scan point: every point is non-finite or beyond {max_range_m} m")]
    NoPoints {
        /// The range limit in force.
        max_range_m: f32,
    },
    /// The grid has no cells.
    #[error("the map grid is empty ({width} × {height} cells)")]
    EmptyGrid {
        /// Cells along x.
        width: u32,
        /// Cells along y.
        height: u32,
    },
    /// The grid's cell array does not match its size, or its geometry is not finite.
    #[error("the map grid is malformed: {0}")]
    BadGrid(String),
    /// No occupied cell: nothing to match against.
    #[error("the map has no occupied cell")]
    NoOccupiedCells,
    /// No free cell with clearance: nowhere the robot could be.
    #[error("the map has no free cell at least {clearance_m} m from a wall")]
    NoFreeCells {
        /// The clearance asked for.
        clearance_m: f32,
    },
    /// The known part of the grid is larger than allowed.
    #[error("the map's known part has {cells} cells, more than the {max} allowed")]
    GridTooLarge {
        /// Cells after cropping.
        cells: usize,
        /// The limit.
        max: usize,
    },
    /// The coarse search would score more poses than allowed.
    #[error(
        "{count} candidate poses, more than the {max} allowed: use a coarser lattice or heading step"
    )]
    TooManyCandidates {
        /// Candidates.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A parameter out of range.
    #[error("relocalization parameter `{field}`: {reason}")]
    BadParams {
        /// The field.
        field: &'static str,
        /// What is required.
        reason: &'static str,
    },
    /// Every refined hypothesis left the free space.
    #[error("no hypothesis stayed in free space after refinement")]
    NoHypothesis,
}

impl RelocalizationParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`RelocalizationError::BadParams`] naming the first bad field.
    pub fn validate(&self) -> Result<(), RelocalizationError> {
        let bad = |field, reason| Err(RelocalizationError::BadParams { field, reason });
        let positive = [
            ("max_point_range_m", self.max_point_range_m),
            ("field_cap_m", self.field_cap_m),
            ("coarse_sigma_m", self.coarse_sigma_m),
            ("fine_sigma_m", self.fine_sigma_m),
            ("lattice_m", self.lattice_m),
            ("heading_step_rad", self.heading_step_rad),
            ("nms_m", self.nms_m),
            ("nms_rad", self.nms_rad),
            ("refine_min_step_m", self.refine_min_step_m),
            ("refine_min_step_rad", self.refine_min_step_rad),
            ("text_position_sigma_m", self.text_position_sigma_m),
            ("text_heading_sigma_rad", self.text_heading_sigma_rad),
            ("text_gate", self.text_gate),
            ("distinct_m", self.distinct_m),
            ("distinct_rad", self.distinct_rad),
            ("inlier_m", self.inlier_m),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, "must be a finite number > 0");
            }
        }
        let non_negative = [
            ("min_clearance_m", self.min_clearance_m),
            ("scan_weight", self.scan_weight),
            ("text_weight", self.text_weight),
            ("accept_margin", self.accept_margin),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, "must be a finite number ≥ 0");
            }
        }
        if !(self.floor > 0.0 && self.floor < 1.0) {
            return bad("floor", "must be in (0, 1)");
        }
        if !(0.0..=1.0).contains(&self.min_inlier_fraction) {
            return bad("min_inlier_fraction", "must be in [0, 1]");
        }
        // Candidates are indexed by u32 in the coarse search.
        if self.max_candidates > u32::MAX as usize {
            return bad("max_candidates", "must be at most 2³² − 1");
        }
        if self.heading_step_rad > PI {
            return bad("heading_step_rad", "must be at most π");
        }
        let counts = [
            ("max_scans", self.max_scans),
            ("max_points", self.max_points),
            ("keep", self.keep),
            ("max_candidates", self.max_candidates),
            ("max_cells", self.max_cells),
        ];
        for (field, v) in counts {
            if v == 0 {
                return bad(field, "must be at least 1");
            }
        }
        Ok(())
    }
}

/// Finds the robot's pose in the map `grid` with `landmarks`, from `scans` and `texts` taken
/// in one odometry frame. See the [module docs](self) for the method, its cost and its rule of
/// acceptance.
///
/// # Errors
/// [`RelocalizationError`] for parameters, a grid or scans that cannot be used.
pub fn relocalize(
    grid: &DenseGrid,
    landmarks: &[SavedLandmark],
    scans: &[ScanSample],
    texts: &[TextSample],
    params: &RelocalizationParams,
) -> Result<Relocalization, RelocalizationError> {
    params.validate()?;
    let last = scans.last().ok_or(RelocalizationError::NoScans)?;
    let odo_last = last.odometry;
    if !odo_last.is_valid() {
        return Err(RelocalizationError::BadOdometry);
    }
    let points = merged_points(scans, odo_last, params);
    if points.is_empty() {
        return Err(RelocalizationError::NoPoints {
            max_range_m: params.max_point_range_m,
        });
    }
    let field = Field::new(grid, params)?;
    let texts = usable_texts(texts);
    let marks = usable_landmarks(landmarks);

    let (coarse, candidates) = coarse_search(&field, &points, params)?;

    let mut refined: Vec<Hypothesis> = Vec::with_capacity(coarse.len());
    for c in &coarse {
        let stage1 = hill_climb(&field, &field.coarse, &points, *c, params);
        let pose = hill_climb(&field, &field.fine, &points, stage1, params);
        if !field.is_free_at(pose.x, pose.y) {
            continue;
        }
        let scan = field.mean_ll(&field.fine, &points, &pose);
        let frame = pose.compose(&odo_last.inverse());
        let text = text_score(&frame, &texts, &marks, params);
        let score = params.scan_weight * scan + params.text_weight * text;
        refined.push(Hypothesis {
            pose,
            frame,
            scan,
            text,
            score,
        });
    }
    // Best first; equal scores keep the coarse ranking (a stable sort), so the order is total.
    refined.sort_by(|a, b| b.score.total_cmp(&a.score));
    // Several coarse candidates often climb to one optimum: keep each place once.
    let mut distinct: Vec<Hypothesis> = Vec::with_capacity(refined.len());
    for h in refined {
        if distinct
            .iter()
            .all(|d| is_distinct(&d.pose, &h.pose, params))
        {
            distinct.push(h);
        }
    }
    let best = *distinct.first().ok_or(RelocalizationError::NoHypothesis)?;
    let runner_up = distinct.get(1).map(|h| h.score);
    let inlier_fraction = field.inlier_fraction(&points, &best.pose, params.inlier_m);
    let clear = runner_up.is_none_or(|r| best.score - r >= params.accept_margin);
    Ok(Relocalization {
        frame: best.frame,
        pose: best.pose,
        score: best.score,
        runner_up,
        scan_score: best.scan,
        text_score: best.text,
        inlier_fraction,
        hypotheses: distinct.len(),
        candidates,
        points_used: points.len(),
        texts_used: texts.len(),
        accepted: clear && inlier_fraction >= params.min_inlier_fraction,
    })
}

#[derive(Clone, Copy, Debug)]
struct Hypothesis {
    pose: Pose2,
    frame: Pose2,
    scan: f32,
    text: f32,
    score: f32,
}

/// Distinct places: more than `distinct_m` apart or more than `distinct_rad` turned.
fn is_distinct(a: &Pose2, b: &Pose2, params: &RelocalizationParams) -> bool {
    (a.x - b.x).hypot(a.y - b.y) > params.distinct_m
        || wrap_angle(a.theta - b.theta).abs() > params.distinct_rad
}

/// The last `max_scans` scans' finite points within range, in the last scan's robot frame,
/// decimated evenly in bearing to `max_points`.
fn merged_points(
    scans: &[ScanSample],
    odo_last: Pose2,
    params: &RelocalizationParams,
) -> Vec<[f32; 2]> {
    let first = scans.len().saturating_sub(params.max_scans);
    let mut pts: Vec<[f32; 2]> = Vec::new();
    for s in scans.get(first..).unwrap_or(&[]) {
        if !s.odometry.is_valid() {
            continue;
        }
        let rel = odo_last.between(&s.odometry);
        for p in &s.points {
            if !(p[0].is_finite() && p[1].is_finite())
                || p[0].hypot(p[1]) > params.max_point_range_m
            {
                continue;
            }
            let q = rel.transform_point(*p);
            if q[0].is_finite() && q[1].is_finite() {
                pts.push(q);
            }
        }
    }
    if pts.len() <= params.max_points {
        return pts;
    }
    // Even in bearing: sort by bearing (then range, then x), take evenly spaced ranks.
    let mut keyed: Vec<(f32, f32, [f32; 2])> = pts
        .iter()
        .map(|p| (p[1].atan2(p[0]), p[0].hypot(p[1]), *p))
        .collect();
    keyed.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1.total_cmp(&b.1))
            .then(a.2[0].total_cmp(&b.2[0]))
    });
    let n = keyed.len();
    let m = params.max_points;
    // Rank of the i-th kept point, the middle of its share; in u128 so no size can overflow.
    (0..m)
        .filter_map(|i| {
            let rank = (2 * i as u128 + 1) * n as u128 / (2 * m as u128);
            keyed.get(usize::try_from(rank).ok()?).map(|k| k.2)
        })
        .collect()
}

/// A text sighting ready for scoring.
struct Sighting<'a> {
    odometry: Pose2,
    text: &'a str,
    m: RangeBearing,
}

fn usable_texts(texts: &[TextSample]) -> Vec<Sighting<'_>> {
    texts
        .iter()
        .filter(|t| t.odometry.is_valid() && t.measurement.is_valid() && !t.text.is_empty())
        .map(|t| Sighting {
            odometry: t.odometry,
            text: t.text.as_str(),
            m: t.measurement,
        })
        .collect()
}

/// A landmark ready for scoring: finite mean, covariance symmetric positive-definite.
struct Mark<'a> {
    text: &'a str,
    mean: [f32; 2],
    cov: [f32; 3],
}

fn usable_landmarks(landmarks: &[SavedLandmark]) -> Vec<Mark<'_>> {
    landmarks
        .iter()
        .filter(|l| {
            let [a, b, c] = l.cov;
            l.mean.iter().chain(&l.cov).all(|v| v.is_finite())
                && a > 0.0
                && c > 0.0
                && a * c - b * b > 0.0
                && !l.text.is_empty()
        })
        .map(|l| Mark {
            text: l.text.as_str(),
            mean: l.mean,
            cov: l.cov,
        })
        .collect()
}

/// Mean over the sightings of `max(−½ m², −½ gate)`, `m` the Mahalanobis distance to the
/// nearest landmark of the same string (see the [module docs](self)); 0 without sightings.
fn text_score(
    frame: &Pose2,
    texts: &[Sighting<'_>],
    marks: &[Mark<'_>],
    params: &RelocalizationParams,
) -> f32 {
    if texts.is_empty() {
        return 0.0;
    }
    let miss = -0.5 * params.text_gate;
    let mut sum = 0.0f32;
    for t in texts {
        let robot = frame.compose(&t.odometry);
        let dir = robot.theta + t.m.bearing;
        let (s, c) = dir.sin_cos();
        let r = t.m.range;
        let p = [robot.x + r * c, robot.y + r * s];
        // Measurement noise in the map frame: along the ray σ_r, across it r·σ_b; plus the
        // pose allowance, isotropic.
        let along = t.m.sigma_range * t.m.sigma_range;
        let across = (r * t.m.sigma_bearing).powi(2);
        let allowance =
            params.text_position_sigma_m.powi(2) + (r * params.text_heading_sigma_rad).powi(2);
        let mxx = along * c * c + across * s * s + allowance;
        let mxy = (along - across) * c * s;
        let myy = along * s * s + across * c * c + allowance;
        let mut best = params.text_gate;
        for l in marks.iter().filter(|l| l.text == t.text) {
            let (sxx, sxy, syy) = (mxx + l.cov[0], mxy + l.cov[1], myy + l.cov[2]);
            let det = sxx * syy - sxy * sxy;
            if !(det.is_finite() && det > 0.0) {
                continue;
            }
            let (dx, dy) = (p[0] - l.mean[0], p[1] - l.mean[1]);
            let m2 = (syy * dx * dx - 2.0 * sxy * dx * dy + sxx * dy * dy) / det;
            if m2.is_finite() && m2 < best {
                best = m2;
            }
        }
        sum += (-0.5 * best).max(miss);
    }
    sum / texts.len() as f32
}

// ---------------------------------------------------------------------------------------------
// The likelihood field.

/// The cropped grid: distances to the nearest occupied cell and the per-cell log-likelihoods
/// for the two σ's.
struct Field {
    w: usize,
    h: usize,
    res: f32,
    origin: [f32; 2],
    /// Distance to the nearest occupied cell (m), capped.
    dist: Vec<f32>,
    /// Cell free (log-odds < 0).
    free: Vec<bool>,
    coarse: Vec<f32>,
    fine: Vec<f32>,
    /// `ln(floor)`: the score off the map.
    floor_ll: f32,
}

impl Field {
    fn new(grid: &DenseGrid, params: &RelocalizationParams) -> Result<Field, RelocalizationError> {
        let (gw, gh) = (grid.width as usize, grid.height as usize);
        if gw == 0 || gh == 0 {
            return Err(RelocalizationError::EmptyGrid {
                width: grid.width,
                height: grid.height,
            });
        }
        if gw.checked_mul(gh) != Some(grid.log_odds.len()) {
            return Err(RelocalizationError::BadGrid(format!(
                "{} × {} cells but {} values",
                grid.width,
                grid.height,
                grid.log_odds.len()
            )));
        }
        if !(grid.resolution.is_finite() && grid.resolution > 0.0) {
            return Err(RelocalizationError::BadGrid(format!(
                "cell size {} is not a finite number > 0",
                grid.resolution
            )));
        }
        if !(grid.origin[0].is_finite() && grid.origin[1].is_finite()) {
            return Err(RelocalizationError::BadGrid("origin not finite".into()));
        }
        // Bounding box of the known cells, and whether any is occupied.
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
        let mut occupied = false;
        for (i, &v) in grid.log_odds.iter().enumerate() {
            if v != 0 {
                let (x, y) = (i % gw, i / gw);
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
                occupied |= v > 0;
            }
        }
        if !occupied {
            return Err(RelocalizationError::NoOccupiedCells);
        }
        let res = grid.resolution;
        // A margin of the field's cap round the known part: points just off the map still see
        // the distance to its walls.
        let margin = ((params.field_cap_m / res).ceil() as usize).min(4096);
        let (cx0, cy0) = (x0.saturating_sub(margin), y0.saturating_sub(margin));
        let (cx1, cy1) = (
            x1.saturating_add(margin).min(gw - 1),
            y1.saturating_add(margin).min(gh - 1),
        );
        let (w, h) = (cx1 - cx0 + 1, cy1 - cy0 + 1);
        let cells = w.saturating_mul(h);
        if cells > params.max_cells {
            return Err(RelocalizationError::GridTooLarge {
                cells,
                max: params.max_cells,
            });
        }
        let mut occ = vec![false; cells];
        let mut free = vec![false; cells];
        for y in 0..h {
            let row = (cy0 + y) * gw + cx0;
            for (x, &v) in grid
                .log_odds
                .get(row..row + w)
                .unwrap_or(&[])
                .iter()
                .enumerate()
            {
                let k = y * w + x;
                if let (Some(o), Some(f)) = (occ.get_mut(k), free.get_mut(k)) {
                    *o = v > 0;
                    *f = v < 0;
                }
            }
        }
        let dist: Vec<f32> = squared_edt(&occ, w, h)
            .into_iter()
            .map(|d2| (d2.sqrt() * res).min(params.field_cap_m))
            .collect();
        let lut = |sigma: f32| -> Vec<f32> {
            let k = 0.5 / (sigma * sigma);
            dist.iter()
                .map(|d| (params.floor + (1.0 - params.floor) * (-k * d * d).exp()).ln())
                .collect()
        };
        let coarse = lut(params.coarse_sigma_m);
        let fine = lut(params.fine_sigma_m);
        Ok(Field {
            w,
            h,
            res,
            origin: [
                grid.origin[0] + cx0 as f32 * res,
                grid.origin[1] + cy0 as f32 * res,
            ],
            dist,
            free,
            coarse,
            fine,
            floor_ll: params.floor.ln(),
        })
    }

    /// The cell holding world point `(x, y)`, if inside.
    fn cell(&self, x: f32, y: f32) -> Option<usize> {
        let u = (x - self.origin[0]) / self.res;
        let v = (y - self.origin[1]) / self.res;
        if u >= 0.0 && v >= 0.0 && u < self.w as f32 && v < self.h as f32 {
            let (i, j) = (u as usize, v as usize);
            (i < self.w && j < self.h).then_some(j * self.w + i)
        } else {
            None
        }
    }

    fn is_free_at(&self, x: f32, y: f32) -> bool {
        self.cell(x, y)
            .and_then(|k| self.free.get(k))
            .copied()
            .unwrap_or(false)
    }

    /// Bilinear interpolation of `lut` at world point `(x, y)` between cell centres; the floor
    /// off the grid.
    fn sample(&self, lut: &[f32], x: f32, y: f32) -> f32 {
        let u = (x - self.origin[0]) / self.res - 0.5;
        let v = (y - self.origin[1]) / self.res - 0.5;
        if !(u >= 0.0 && v >= 0.0 && u < (self.w - 1) as f32 && v < (self.h - 1) as f32) {
            return self
                .cell(x, y)
                .and_then(|k| lut.get(k))
                .copied()
                .unwrap_or(self.floor_ll);
        }
        let (i, j) = (u as usize, v as usize);
        let (fu, fv) = (u - i as f32, v - j as f32);
        let at = |di: usize, dj: usize| {
            lut.get((j + dj) * self.w + i + di)
                .copied()
                .unwrap_or(self.floor_ll)
        };
        let top = at(0, 0) * (1.0 - fu) + at(1, 0) * fu;
        let bottom = at(0, 1) * (1.0 - fu) + at(1, 1) * fu;
        top * (1.0 - fv) + bottom * fv
    }

    /// Mean interpolated log-likelihood of `points` (robot frame) at `pose`.
    fn mean_ll(&self, lut: &[f32], points: &[[f32; 2]], pose: &Pose2) -> f32 {
        let (s, c) = pose.theta.sin_cos();
        let sum: f32 = points
            .iter()
            .map(|p| {
                self.sample(
                    lut,
                    pose.x + c * p[0] - s * p[1],
                    pose.y + s * p[0] + c * p[1],
                )
            })
            .sum();
        sum / points.len().max(1) as f32
    }

    fn inlier_fraction(&self, points: &[[f32; 2]], pose: &Pose2, inlier_m: f32) -> f32 {
        let n = points
            .iter()
            .filter(|p| {
                let q = pose.transform_point(**p);
                self.cell(q[0], q[1])
                    .and_then(|k| self.dist.get(k))
                    .is_some_and(|d| *d <= inlier_m)
            })
            .count();
        n as f32 / points.len().max(1) as f32
    }
}

/// Squared Euclidean distance (in cells²) from every cell to the nearest `true` cell, exact:
/// the separable transform of Felzenszwalb & Huttenlocher (2012). Along each column the
/// distance to the nearest occupied cell of that column (two linear scans); then along each
/// row the lower envelope of the parabolas `(x − p)² + g(p)²` of the cells `p` that have one.
/// `O(w·h)`. Cells with no occupied cell at all get `f32::MAX`. Integer and `f64` arithmetic,
/// so the result is exact for any grid `max_cells` admits.
fn squared_edt(occ: &[bool], w: usize, h: usize) -> Vec<f32> {
    let mut col: Vec<Option<u64>> = vec![None; w.saturating_mul(h)];
    for x in 0..w {
        let mut last: Option<usize> = None;
        for y in 0..h {
            let k = y * w + x;
            if occ.get(k) == Some(&true) {
                last = Some(y);
            }
            if let Some(c) = col.get_mut(k) {
                *c = last.map(|l| (y - l) as u64);
            }
        }
        let mut next: Option<usize> = None;
        for y in (0..h).rev() {
            let k = y * w + x;
            if occ.get(k) == Some(&true) {
                next = Some(y);
            }
            if let (Some(n), Some(c)) = (next, col.get_mut(k)) {
                let d = (n - y) as u64;
                *c = Some(c.map_or(d, |old| old.min(d)));
            }
        }
    }
    let mut out = vec![f32::MAX; w.saturating_mul(h)];
    // The envelope: sites `v` (cell index, g²) and the boundaries `z` between them.
    let mut v: Vec<(u64, u64)> = Vec::with_capacity(w);
    let mut z: Vec<f64> = Vec::with_capacity(w + 1);
    for y in 0..h {
        v.clear();
        z.clear();
        z.push(f64::NEG_INFINITY);
        for q in 0..w {
            let Some(g) = col.get(y * w + q).copied().flatten() else {
                continue;
            };
            let (qi, fq) = (q as u64, g * g);
            // Bounded: each pass removes one site from the envelope, and there are at most w.
            loop {
                let Some(&(p, fp)) = v.last() else {
                    v.push((qi, fq));
                    z.push(f64::INFINITY);
                    break;
                };
                let s = ((fq + qi * qi) as f64 - (fp + p * p) as f64) / (2.0 * (qi - p) as f64);
                let zk = z.get(v.len() - 1).copied().unwrap_or(f64::NEG_INFINITY);
                if s <= zk && v.len() > 1 {
                    v.pop();
                    z.pop();
                    continue;
                }
                if let Some(last) = z.last_mut() {
                    *last = s;
                }
                v.push((qi, fq));
                z.push(f64::INFINITY);
                break;
            }
        }
        if v.is_empty() {
            continue;
        }
        let mut k = 0usize;
        for q in 0..w {
            while k + 1 < v.len() && z.get(k + 1).is_some_and(|b| *b < q as f64) {
                k += 1;
            }
            if let (Some(&(p, fp)), Some(o)) = (v.get(k), out.get_mut(y * w + q)) {
                let d = q as i64 - p as i64;
                *o = (d * d) as f32 + fp as f32;
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// The search.

/// The coarse search: every free lattice cell × every heading, scored on the wide field by
/// nearest cell; the best `keep` after non-maximum suppression, best first, and the number of
/// poses scored.
fn coarse_search(
    field: &Field,
    points: &[[f32; 2]],
    params: &RelocalizationParams,
) -> Result<(Vec<Pose2>, usize), RelocalizationError> {
    let stride = ((params.lattice_m / field.res).round() as usize).max(1);
    let mut positions: Vec<(usize, usize)> = Vec::new();
    let mut j = stride / 2;
    while j < field.h {
        let mut i = stride / 2;
        while i < field.w {
            let k = j * field.w + i;
            if field.free.get(k) == Some(&true)
                && field
                    .dist
                    .get(k)
                    .is_some_and(|d| *d >= params.min_clearance_m)
            {
                positions.push((i, j));
            }
            i += stride;
        }
        j += stride;
    }
    if positions.is_empty() {
        return Err(RelocalizationError::NoFreeCells {
            clearance_m: params.min_clearance_m,
        });
    }
    let headings = ((2.0 * PI / params.heading_step_rad).round() as usize).max(1);
    let count = positions.len().saturating_mul(headings);
    if count > params.max_candidates {
        return Err(RelocalizationError::TooManyCandidates {
            count,
            max: params.max_candidates,
        });
    }
    // The points rotated by each heading, in cells.
    let inv_res = 1.0 / field.res;
    let rotated: Vec<Vec<[f32; 2]>> = (0..headings)
        .map(|hd| {
            let th = heading_of(hd, headings);
            let (s, c) = th.sin_cos();
            points
                .iter()
                .map(|p| {
                    [
                        (c * p[0] - s * p[1]) * inv_res,
                        (s * p[0] + c * p[1]) * inv_res,
                    ]
                })
                .collect()
        })
        .collect();
    let (wf, hf) = (field.w as f32, field.h as f32);
    let mut scored: Vec<(f32, u32, u32)> = Vec::with_capacity(count);
    for (pi, &(i, j)) in positions.iter().enumerate() {
        // Cell centre, in cell units.
        let (u0, v0) = (i as f32 + 0.5, j as f32 + 0.5);
        for (hd, pts) in rotated.iter().enumerate() {
            let mut sum = 0.0f32;
            for p in pts {
                let (u, v) = (u0 + p[0], v0 + p[1]);
                sum += if u >= 0.0 && v >= 0.0 && u < wf && v < hf {
                    field
                        .coarse
                        .get(v as usize * field.w + u as usize)
                        .copied()
                        .unwrap_or(field.floor_ll)
                } else {
                    field.floor_ll
                };
            }
            scored.push((sum, pi as u32, hd as u32));
        }
    }
    // Best first; ties by position then heading index: a total order.
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut kept: Vec<Pose2> = Vec::with_capacity(params.keep);
    for (_, pi, hd) in &scored {
        if kept.len() >= params.keep {
            break;
        }
        let Some(&(i, j)) = positions.get(*pi as usize) else {
            continue;
        };
        let pose = Pose2::new(
            field.origin[0] + (i as f32 + 0.5) * field.res,
            field.origin[1] + (j as f32 + 0.5) * field.res,
            heading_of(*hd as usize, headings),
        );
        let suppressed = kept.iter().any(|k| {
            (k.x - pose.x).hypot(k.y - pose.y) < params.nms_m
                && wrap_angle(k.theta - pose.theta).abs() < params.nms_rad
        });
        if !suppressed {
            kept.push(pose);
        }
    }
    Ok((kept, count))
}

fn heading_of(index: usize, headings: usize) -> f32 {
    wrap_angle(-PI + 2.0 * PI * index as f32 / headings as f32)
}

/// Hill climbing on (x, y, θ): the best of the six axis moves while one improves, else the
/// steps halve; ends when both steps are below their minimum or after `refine_iterations`.
fn hill_climb(
    field: &Field,
    lut: &[f32],
    points: &[[f32; 2]],
    start: Pose2,
    params: &RelocalizationParams,
) -> Pose2 {
    let mut pose = start;
    let mut best = field.mean_ll(lut, points, &pose);
    let mut step_xy = 0.5 * params.lattice_m;
    let mut step_th = 0.5 * params.heading_step_rad;
    for _ in 0..params.refine_iterations {
        let moves = [
            (step_xy, 0.0, 0.0),
            (-step_xy, 0.0, 0.0),
            (0.0, step_xy, 0.0),
            (0.0, -step_xy, 0.0),
            (0.0, 0.0, step_th),
            (0.0, 0.0, -step_th),
        ];
        let mut improved: Option<(Pose2, f32)> = None;
        for (dx, dy, dt) in moves {
            let cand = Pose2::new(pose.x + dx, pose.y + dy, pose.theta + dt);
            let s = field.mean_ll(lut, points, &cand);
            if s > improved.map_or(best, |(_, b)| b) {
                improved = Some((cand, s));
            }
        }
        match improved {
            Some((p, s)) => {
                pose = p;
                best = s;
            }
            None => {
                if step_xy < params.refine_min_step_m && step_th < params.refine_min_step_rad {
                    break;
                }
                step_xy *= 0.5;
                step_th *= 0.5;
            }
        }
    }
    pose
}

/// How the robot gathers what [`relocalize`] needs: it turns in place, and between turns
/// drives a short probe to a new place.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TurnOptions {
    /// Turn rate (rad/s): slow enough that the 5 Hz text camera, ±1 rad wide, sees every sign
    /// in range about 16 times per turn.
    pub turn_rate_rps: f32,
    /// Most turns (each ends with an attempt).
    pub max_turns: u32,
    /// Time budget (s): a further turn is started only if it ends within it.
    pub budget_s: f64,
    /// Pass the text sightings to the method (false: the laser alone).
    pub use_text: bool,
    /// Length of the probe driven between two turns (m); 0: the turns are all made in place.
    /// A second turn where the first was made sees the same things again; a metre away it
    /// sees past what hid them (in a symmetric aisle, toward one end and the signs beyond).
    pub probe_m: f32,
    /// Speed of the probe (m/s): slow, as the robot does not yet know where it is.
    pub probe_speed_mps: f32,
    /// Half-width of the corridor the probe must find free in the scans (m): the robot's
    /// radius (0.22 m) and a margin.
    pub probe_half_width_m: f32,
    /// The probe stops when anything in that corridor is nearer than this, ahead (m).
    pub probe_stop_m: f32,
}

impl Default for TurnOptions {
    fn default() -> Self {
        TurnOptions {
            turn_rate_rps: 0.6,
            max_turns: 2,
            budget_s: 30.0,
            use_text: true,
            probe_m: 1.5,
            probe_speed_mps: 0.3,
            probe_half_width_m: 0.32,
            probe_stop_m: 0.5,
        }
    }
}

/// What [`turn_and_relocalize`] declared.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Declared {
    /// The method's last answer.
    pub answer: Relocalization,
    /// The odometry pose once the robot has come to rest after the turns: the map pose of the
    /// robot is `answer.frame ⊕ odometry`.
    pub odometry: Pose2,
    /// Time from the start of the turn to the last scan of the answer (µs).
    pub time_us: i64,
    /// Wall time of the answer's [`relocalize`] (ms).
    pub compute_ms: f64,
    /// Turns made.
    pub turns: u32,
    /// Probes driven between turns, and their length in all by odometry (m).
    pub probes: u32,
    /// … (m).
    pub probed_m: f32,
}

/// The heading (robot frame, rad) of the longest free corridor `half_width` wide in `points`
/// (robot frame), among every 10°, and its free length (capped at `cap`); the least turn
/// wins a tie. `None` without points.
#[must_use]
pub fn free_heading(points: &[[f32; 2]], half_width: f32, cap: f32) -> Option<(f32, f32)> {
    if points.is_empty() {
        return None;
    }
    let mut best: Option<(f32, f32)> = None;
    for k in 0..36 {
        // 0, +10°, −10°, +20°, … : the least turn first, so it wins ties.
        let step = (k + 1) / 2;
        let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
        let a = sign * step as f32 * PI / 18.0;
        let (s, c) = a.sin_cos();
        let free = points
            .iter()
            .filter_map(|p| {
                let (along, across) = (p[0] * c + p[1] * s, -p[0] * s + p[1] * c);
                (along > 0.0 && across.abs() < half_width).then_some(along)
            })
            .fold(cap, f32::min);
        if best.is_none_or(|(_, f)| free > f + 1e-3) {
            best = Some((wrap_angle(a), free));
        }
    }
    best
}

/// Robot-frame hit points of one scan: finite ranges within the lidar's limits, through the
/// sensor's mounting pose.
#[must_use]
pub fn scan_points(
    geometry: &contextslam_core::laser_scan::ScanGeometry,
    readings: &[contextslam_core::laser_scan::BeamReading],
) -> Vec<[f32; 2]> {
    use contextslam_core::laser_scan::BeamReading;
    readings
        .iter()
        .enumerate()
        .filter_map(|(k, r)| match r {
            BeamReading::Range(d)
                if d.is_finite() && *d >= geometry.min_range && *d <= geometry.max_range =>
            {
                let a = geometry.angle_min + k as f32 * geometry.angle_increment;
                let (s, c) = a.sin_cos();
                Some(geometry.sensor_pose.transform_point([d * c, d * s]))
            }
            _ => None,
        })
        .collect()
}

/// Global relocalization on a robot (the HAL traits): turns in place at the control tick,
/// gathering scans and text sightings with the odometry of their time; after each full turn
/// (by its own odometry) calls [`relocalize`] on everything gathered; declares the first
/// accepted answer, or the last one when the turns or the budget run out; then stops and waits
/// for the base to come to rest. A device error is skipped (the next tick polls again).
///
/// Between two turns, when a probe and another turn fit in the budget, the robot drives a
/// probe ([`TurnOptions::probe_m`]) along the longest free corridor its last turn's scans
/// show ([`free_heading`]: turned to face it, then straight, slowly), so the next turn is
/// made where other things are in view; everything gathered on the way keeps its odometry,
/// so one answer uses all of it. The probe never leaves what the scans show free: it needs
/// its length plus [`TurnOptions::probe_stop_m`] of free corridor to start, and stops (and
/// waits, or turns from where it is once half-way) whenever the latest scan has anything in
/// the corridor within `probe_stop_m` — a shopper stepping in.
///
/// Bounded: `budget_s` of control ticks, plus one second to stop.
///
/// # Errors
/// [`RelocalizationError`] when the method refuses what was gathered (no scan at all).
pub fn turn_and_relocalize<H: crate::search::host::RobotHost>(
    host: &mut H,
    grid: &DenseGrid,
    landmarks: &[SavedLandmark],
    params: &RelocalizationParams,
    turn: &TurnOptions,
) -> Result<Declared, RelocalizationError> {
    use crate::search::mission_loop::TICK_US;
    use contextslam_core::laser_scan::BeamReading;
    use contextslam_core::time::Timestamp;
    use contextslam_hal::{TextSighting, VelocityCommand};
    let geometry = host.geometry();
    let start = host.now().micros();
    let budget_us = (turn.budget_s.max(0.0) * 1e6) as i64;
    let full = 2.0 * core::f32::consts::PI;
    let rate = if turn.turn_rate_rps.is_finite() && turn.turn_rate_rps > 0.0 {
        turn.turn_rate_rps
    } else {
        TurnOptions::default().turn_rate_rps
    };
    // One turn with a margin for the acceleration, to decide whether another fits.
    let turn_us = (f64::from(full / rate) * 1e6 * 1.05) as i64;
    let mut readings = vec![BeamReading::NoReturn; crate::filter_worker::MAX_BEAMS];
    let mut sightings = vec![TextSighting::default(); 256];
    let mut scans: Vec<ScanSample> = Vec::new();
    let mut texts: Vec<TextSample> = Vec::new();
    let mut odometry: Option<Pose2> = None;
    let (mut turns, mut probes, mut probed_m, mut last_scan_us) = (0u32, 0u32, 0.0f32, start);
    let mut declared: Option<(Relocalization, f64)> = None;
    let probe_on = turn.probe_m.is_finite()
        && turn.probe_m > 0.0
        && turn.probe_speed_mps.is_finite()
        && turn.probe_speed_mps > 0.0;
    // A probe's time: the turn to face its heading, the drive, a margin.
    let probe_us = |a: f32| {
        (f64::from(a.abs() / rate + turn.probe_m / turn.probe_speed_mps) * 1e6 * 1.1) as i64
    };
    /// What the robot is doing.
    #[derive(Clone, Copy)]
    enum Phase {
        /// Turning; the angle turned so far, and the first scan of this turn.
        Turn { turned: f32, first_scan: usize },
        /// Turning to face the probe's heading (odometry yaw).
        Face { target: f32 },
        /// Driving the probe from `from`.
        Drive { from: Pose2 },
    }
    let mut phase = Phase::Turn {
        turned: 0.0,
        first_scan: 0,
    };
    let attempt = |scans: &[ScanSample], texts: &[TextSample]| {
        let used: &[TextSample] = if turn.use_text { texts } else { &[] };
        let t0 = std::time::Instant::now();
        relocalize(grid, landmarks, scans, used, params)
            .map(|a| (a, t0.elapsed().as_secs_f64() * 1e3))
    };
    // The latest scan's points (robot frame) nearer than `probe_stop_m` in the corridor ahead.
    let blocked = |scans: &[ScanSample]| {
        scans.last().is_some_and(|s| {
            s.points.iter().any(|p| {
                p[0] > 0.0 && p[0] < turn.probe_stop_m && p[1].abs() < turn.probe_half_width_m
            })
        })
    };
    // The scans the declared answer used, and the time of the last of them.
    let (mut used_scans, mut answer_scan_us) = (0usize, start);
    let ticks = (budget_us / TICK_US).max(1);
    for k in 1..=ticks {
        let command = match phase {
            Phase::Turn { .. } => VelocityCommand {
                linear_mps: 0.0,
                angular_rps: rate,
            },
            Phase::Face { target } => {
                let left = odometry.map_or(0.0, |o| wrap_angle(target - o.theta));
                VelocityCommand {
                    linear_mps: 0.0,
                    // Slowing over the last 0.3 rad, so it does not overshoot.
                    angular_rps: (left / 0.3).clamp(-1.0, 1.0) * rate,
                }
            }
            Phase::Drive { .. } => VelocityCommand {
                linear_mps: if blocked(&scans) {
                    0.0
                } else {
                    turn.probe_speed_mps
                },
                angular_rps: 0.0,
            },
        };
        // A base that refuses the command does not move; the budget then ends the attempt.
        let _ = host.send_velocity(command);
        host.wait_until(Timestamp(start + k * TICK_US));
        if let Ok(Some(o)) = host.poll_odometry() {
            if let (Some(prev), Phase::Turn { turned, .. }) = (odometry, &mut phase) {
                *turned += wrap_angle(o.pose.theta - prev.theta).abs();
            }
            odometry = Some(o.pose);
        }
        let Some(odo) = odometry else { continue };
        if let Ok(Some(header)) = host.poll_scan(&mut readings) {
            scans.push(ScanSample {
                odometry: odo,
                points: scan_points(&geometry, readings.get(..header.beams).unwrap_or(&[])),
            });
            last_scan_us = host.now().micros();
        }
        if let Ok(polled) = host.poll_texts(&mut sightings) {
            for s in sightings.iter().take(polled.written) {
                texts.push(TextSample {
                    odometry: odo,
                    text: s.text.as_str().to_owned(),
                    measurement: s.measurement,
                });
            }
        }
        let elapsed = host.now().micros() - start;
        match phase {
            Phase::Turn { turned, first_scan } if turned >= full && !scans.is_empty() => {
                turns += 1;
                let (answer, ms) = attempt(&scans, &texts)?;
                declared = Some((answer, ms));
                (used_scans, answer_scan_us) = (scans.len(), last_scan_us);
                // What follows is worth its time if at least half a turn fits: the lidar sees
                // all round at every instant, half a turn shows the camera half the place,
                // and the budget's end makes the last attempt on what was gathered.
                let half_turn = turn_us / 2;
                if answer.accepted || turns >= turn.max_turns || elapsed + half_turn > budget_us {
                    break;
                }
                // The probe's heading from this turn's scans, carried into the robot's
                // frame now.
                let here = odo.inverse();
                let points: Vec<[f32; 2]> = scans
                    .get(first_scan..)
                    .unwrap_or(&[])
                    .iter()
                    .flat_map(|s| {
                        let to_here = here.compose(&s.odometry);
                        s.points.iter().map(move |p| to_here.transform_point(*p))
                    })
                    .collect();
                let need = turn.probe_m + turn.probe_stop_m;
                let heading =
                    free_heading(&points, turn.probe_half_width_m, need).filter(|&(a, free)| {
                        probe_on && free >= need && elapsed + probe_us(a) + half_turn <= budget_us
                    });
                phase = match heading {
                    Some((a, _)) => Phase::Face {
                        target: wrap_angle(odo.theta + a),
                    },
                    None => Phase::Turn {
                        turned: 0.0,
                        first_scan: scans.len(),
                    },
                };
            }
            Phase::Face { target } if wrap_angle(target - odo.theta).abs() < 0.03 => {
                phase = Phase::Drive { from: odo };
            }
            Phase::Drive { from } => {
                let driven = (odo.x - from.x).hypot(odo.y - from.y);
                // Done; or blocked (a shopper stepped in) once half-way, or when waiting
                // longer would leave no room for a turn: turn again from here. Blocked
                // before that, it waits (the budget bounds it).
                let give_way = blocked(&scans)
                    && (driven >= 0.5 * turn.probe_m || elapsed + turn_us > budget_us);
                if driven >= turn.probe_m || give_way {
                    probes += 1;
                    probed_m += driven;
                    phase = Phase::Turn {
                        turned: 0.0,
                        first_scan: scans.len(),
                    };
                }
            }
            _ => {}
        }
    }
    let (answer, compute_ms) = match declared {
        Some(d) if d.0.accepted || used_scans == scans.len() => d,
        // The budget ended before a full turn, or part-way through one after a probe: what
        // was gathered is used as it is.
        _ => {
            answer_scan_us = last_scan_us;
            attempt(&scans, &texts)?
        }
    };
    // Come to rest (a second of stop commands at the tick), then read where odometry ended.
    let end = host.now().micros();
    for k in 1..=10 {
        let _ = host.send_velocity(VelocityCommand::STOP);
        host.wait_until(Timestamp(end + k * TICK_US));
        if let Ok(Some(o)) = host.poll_odometry() {
            odometry = Some(o.pose);
        }
    }
    Ok(Declared {
        answer,
        odometry: odometry.unwrap_or(Pose2::IDENTITY),
        time_us: answer_scan_us - start,
        compute_ms,
        turns,
        probes,
        probed_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// In an aisle (shelves 0.6 m to each side, an end wall 0.8 m ahead) the longest free
    /// corridor is back down the aisle; in a closet nothing is free beyond its walls; with no points
    /// there is no heading.
    #[test]
    fn the_probe_goes_down_the_longest_free_corridor() {
        let mut aisle = Vec::new();
        for i in 0..=96 {
            let x = -4.0 + 0.05 * i as f32;
            aisle.push([x, 0.6]);
            aisle.push([x, -0.6]);
        }
        for j in 0..24 {
            aisle.push([0.8, -0.6 + 0.05 * j as f32]);
        }
        // Back down the aisle: within 10° of straight back every corridor is free to the cap
        // (the least turn of those wins), and every other one meets a shelf or the wall.
        let (a, free) = free_heading(&aisle, 0.32, 1.5).unwrap();
        assert!((a.abs() - PI).abs() < 0.18, "heading {a}");
        assert!((free - 1.5).abs() < 1e-6, "capped: {free}");
        // Free corridors tie at the cap: the least turn wins.
        let open: Vec<[f32; 2]> = vec![[5.0, 5.0]];
        assert_eq!(free_heading(&open, 0.32, 1.5).unwrap().0, 0.0);
        // A closet 0.4 m each way: nothing reaches the 1.5 m a probe needs.
        let closet: Vec<[f32; 2]> = (0..72)
            .map(|k| {
                let t = k as f32 * PI / 36.0;
                [0.4 * t.cos(), 0.4 * t.sin()]
            })
            .collect();
        let (_, free) = free_heading(&closet, 0.32, 1.5).unwrap();
        assert!(free < 0.5, "{free}");
        assert!(free_heading(&[], 0.32, 1.5).is_none());
    }

    /// The exact transform against brute force on a small random pattern.
    #[test]
    fn the_distance_transform_is_exact() {
        let (w, h) = (23usize, 17usize);
        let occ: Vec<bool> = (0..w * h).map(|i| (i * 7919 + 13) % 37 == 0).collect();
        let d = squared_edt(&occ, w, h);
        for y in 0..h {
            for x in 0..w {
                let mut best = f32::INFINITY;
                for yy in 0..h {
                    for xx in 0..w {
                        if occ[yy * w + xx] {
                            let dx = x as f32 - xx as f32;
                            let dy = y as f32 - yy as f32;
                            best = best.min(dx * dx + dy * dy);
                        }
                    }
                }
                assert_eq!(d[y * w + x], best, "cell ({x}, {y})");
            }
        }
    }

    #[test]
    fn decimation_keeps_the_cap_and_spreads_over_bearings() {
        let points: Vec<[f32; 2]> = (0..1000)
            .map(|i| {
                let a = i as f32 * 0.00628;
                [2.0 * a.cos(), 2.0 * a.sin()]
            })
            .collect();
        let scans = [ScanSample {
            odometry: Pose2::IDENTITY,
            points,
        }];
        let params = RelocalizationParams::default();
        let kept = merged_points(&scans, Pose2::IDENTITY, &params);
        assert_eq!(kept.len(), params.max_points);
        // Every 30° sector of the circle keeps points.
        for s in 0..12 {
            let lo = -PI + s as f32 * PI / 6.0;
            let n = kept
                .iter()
                .filter(|p| {
                    let b = p[1].atan2(p[0]);
                    b >= lo && b < lo + PI / 6.0
                })
                .count();
            assert!(n >= 15, "sector {s}: {n}");
        }
    }
}
