//! Obstacle Detection (§3.3 of the paper, Figure 2): per-beam weights that keep people out of
//! the map.
//!
//! The pipeline of Figure 2: the beams of a scan are clustered by the distance between
//! consecutive endpoints, and a cluster needs at least three members; a random forest gives
//! each cluster a confidence of being a person's leg; the members of a cluster nearer its
//! centre get a higher leg confidence than those at its edges (an edge beam may have hit the
//! background beside the leg); and the scan, each beam weighted by 1 − its leg confidence, goes
//! to mapping (`integrateScan` and the scan matcher scale each beam by its weight, see
//! [`crate::laser_scan`]).
//!
//! The cluster features are those of Arras, Martínez Mozos and Burgard, "Using Boosted
//! Features for the Detection of People in 2D Range Data" (ICRA 2007), as used by Leigh,
//! Pineau, Olmedo and Zhang, "Person Tracking and Following with 2D Laser Scanners" (ICRA 2015;
//! the ROS `leg_tracker`), the detector the paper's reference \[56\] uses: see [`FEATURE_NAMES`].
//! A forest trained on them offline is evaluated here from a flat node table ([`Forest`]).
//!
//! Steps, each with caller-provided storage:
//! 1. [`cluster_scan`] — clusters and their features into a [`ClusterSet`];
//! 2. [`classify`] — leg probability of every cluster with a [`Forest`];
//! 3. [`suppress_static`] — optionally, clusters on long-occupied map cells are wall, not legs
//!    (a detector without a map sees "ghost" legs at wall corners and posts);
//! 4. [`beam_weights`] — the weight of every beam, for [`LaserScan::set_weights`];
//! 5. [`pair_legs`] — optionally, legs paired into [`Person`]s.
//!
//! Everything is bounded: a scan is walked a constant number of times, a cluster has at most
//! [`MAX_CLUSTER_POINTS`] beams, a set at most [`MAX_CLUSTERS`] clusters, a tree descent at most
//! the forest's node count steps. No input panics; every feature and weight is finite.

use crate::geometry::Pose2;
use crate::laser_scan::{BeamClass, LaserScan, ScanGeometry};
use crate::occupancy_grid::GridReader;
use nalgebra::{Matrix3, Vector3};

/// Number of features per cluster.
pub const FEATURES: usize = 13;

/// The features of a cluster, in the order of [`Cluster::features`]. All lengths in metres;
/// `p_0 … p_{m−1}` are the endpoints in beam order, `c` their centroid.
///
/// - `points`: the number of beams `m`.
/// - `width`: `‖p_{m−1} − p_0‖`.
/// - `linearity`: RMS residual of the orthogonal least-squares line fit.
/// - `circularity`: RMS residual (geometric distance to the circle) of the algebraic (Kåsa)
///   least-squares circle fit; the `linearity` value when that fit is degenerate (fewer than 3
///   points, collinear or coincident points).
/// - `radius`: the fitted circle's radius clamped to [0, 1]; 1 when the fit is degenerate.
/// - `boundary_length`: `Σ ‖p_{i+1} − p_i‖`.
/// - `boundary_regularity`: standard deviation of those consecutive distances.
/// - `mean_curvature`: mean over interior triples `(a, b, c)` of `4·Area/(|ab||bc||ca|)`
///   (the inverse radius of the circle through them; 0 for a triple with a repeated point).
/// - `mean_angular_difference`: mean absolute turning angle (rad) between consecutive segments.
/// - `range`: distance of the centroid from the sensor origin.
/// - `jump_prev`, `jump_next`: range of the nearest hit outside the cluster before its first
///   (after its last) beam, minus the range of that edge beam, clamped to [−5, 5]: positive
///   when the background lies behind the cluster. Invalid beams are skipped; a no-return beam,
///   or no beam at all, means nothing behind within range: 5.
/// - `std_from_centroid`: `sqrt(Σ ‖p_i − c‖² / (m − 1))` (Arras et al.'s "standard deviation";
///   0 for one point).
///
/// A feature that would come out NaN or infinite (only possible for extreme geometry such as
/// ranges near `f32::MAX`) is replaced by 0.
pub const FEATURE_NAMES: [&str; FEATURES] = [
    "points",
    "width",
    "linearity",
    "circularity",
    "radius",
    "boundary_length",
    "boundary_regularity",
    "mean_curvature",
    "mean_angular_difference",
    "range",
    "jump_prev",
    "jump_next",
    "std_from_centroid",
];

/// Largest number of beams a cluster can have (`ClusterParams::max_points` is clamped to it).
pub const MAX_CLUSTER_POINTS: usize = 64;
/// Capacity of a [`ClusterSet`].
pub const MAX_CLUSTERS: usize = 64;
/// Capacity of the output of [`pair_legs`].
pub const MAX_PEOPLE: usize = 32;
/// Weight of the beams of a cluster that was never classified (it did not fit in the
/// [`ClusterSet`], or no probability was given for it).
///
/// Such a cluster is as likely a leg as a shelf post, as far as we know. Weight 1 would write a
/// possible person into the map as if it were a wall; weight 0 would throw away a possibly
/// static structure the matcher could use. 0.5 — the weight of a beam whose leg confidence is
/// the uninformed 0.5 — maps it at half strength: a static object still builds up over repeated
/// scans, while a passer-by leaves only a faint trace.
pub const UNCLASSIFIED_WEIGHT: f32 = 0.5;
/// How much less leg confidence the edge beams of a cluster get than its centre:
/// `profile(t) = 1 − EDGE_DROP · (2t − 1)²` for a beam at relative position `t ∈ [0, 1]`.
/// The paper gives the shape (higher near the centre), not the number. 0.25: a sure leg's edge
/// beams (which may be a mixed return of leg and background) still get weight 0.25, so a
/// passing person leaves at most a quarter-strength trace where its edges land.
pub const EDGE_DROP: f32 = 0.25;
/// The `feature` of a leaf [`ForestNode`].
pub const LEAF: u8 = u8::MAX;

/// Bound of `jump_prev` / `jump_next` (m), and their value when nothing is behind.
const JUMP_LIMIT: f32 = 5.0;
/// Beams beyond this index are never clustered (a cluster's `first` is a `u16`).
const MAX_BEAMS: usize = u16::MAX as usize + 1;

/// Clustering parameters.
///
/// Invariant: `max_gap_m` and `max_range_m` finite and positive;
/// `1 ≤ min_points ≤ max_points` and `min_points ≤ MAX_CLUSTER_POINTS` (`max_points` above
/// [`MAX_CLUSTER_POINTS`] is used as [`MAX_CLUSTER_POINTS`]). Checked by
/// [`ClusterParams::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterParams {
    /// Largest distance between consecutive endpoints of one cluster (m).
    pub max_gap_m: f32,
    /// Fewest beams of a cluster (the paper: 3).
    pub min_points: u16,
    /// Most beams of a cluster; longer runs are walls.
    pub max_points: u16,
    /// Runs whose centroid lies farther from the sensor are not clusters (m).
    pub max_range_m: f32,
}

const DEFAULT_PARAMS: ClusterParams = ClusterParams {
    max_gap_m: 0.13,
    min_points: 3,
    max_points: 40,
    max_range_m: 12.0,
};

impl Default for ClusterParams {
    /// 0.13 m gap, 3 to 40 beams, 12 m range.
    fn default() -> Self {
        DEFAULT_PARAMS
    }
}

impl ClusterParams {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.max_gap_m.is_finite()
            && self.max_gap_m > 0.0
            && self.max_range_m.is_finite()
            && self.max_range_m > 0.0
            && self.min_points >= 1
            && self.min_points <= self.max_points
            && usize::from(self.min_points) <= MAX_CLUSTER_POINTS
    }

    /// `max_points` clamped to [`MAX_CLUSTER_POINTS`].
    fn effective_max_points(&self) -> usize {
        usize::from(self.max_points).min(MAX_CLUSTER_POINTS)
    }
}

/// One cluster: a maximal run of consecutive hit beams, its centroid and its features.
///
/// Its beams are `(first + k) % scan_len` for `k < len` (a cluster may wrap past the last beam
/// of a full-circle scan).
///
/// Invariant: `1 ≤ len ≤ MAX_CLUSTER_POINTS`; `features[0] == len`; the centroid and every
/// feature finite. Checked by [`Cluster::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cluster {
    /// Index of the first beam.
    pub first: u16,
    /// Number of beams.
    pub len: u16,
    /// Centroid of the endpoints, robot frame (m).
    pub centroid: [f32; 2],
    /// Features, in the order of [`FEATURE_NAMES`].
    pub features: [f32; FEATURES],
}

impl Cluster {
    const EMPTY: Cluster = Cluster {
        first: 0,
        len: 0,
        centroid: [0.0; 2],
        features: [0.0; FEATURES],
    };

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.len >= 1
            && usize::from(self.len) <= MAX_CLUSTER_POINTS
            && self.features.first().copied() == Some(f32::from(self.len))
            && self.centroid.iter().all(|v| v.is_finite())
            && self.features.iter().all(|v| v.is_finite())
    }
}

/// The clusters of one scan, at most [`MAX_CLUSTERS`], in the order of their lowest-numbered
/// beam (the order in which a walk from beam 0 meets them). In a full-circle scan the cluster
/// joined through the seam holds beam 0, so it comes first, although its `first` (its beam
/// before the seam) is the highest of all.
///
/// Candidate clusters beyond the capacity, the last ones in that order, are not stored but
/// counted in `overflow_clusters` and `overflow_beams`; [`beam_weights`] finds them again and
/// gives their beams [`UNCLASSIFIED_WEIGHT`].
///
/// Invariant: `count ≤ MAX_CLUSTERS`; the stored clusters are [`Cluster::is_valid`], have
/// `min_points ≤ len ≤ max_points` of the (valid) parameters they were built with, start within
/// the scan and share no beam; `overflow_clusters > 0` only when the set is full, and
/// `overflow_beams` is 0 exactly when `overflow_clusters` is. Checked by
/// [`ClusterSet::is_valid`].
#[derive(Clone, Debug, PartialEq)]
pub struct ClusterSet {
    clusters: [Cluster; MAX_CLUSTERS],
    count: usize,
    /// Beams of the candidate clusters that did not fit.
    pub overflow_beams: u32,
    /// Candidate clusters that did not fit.
    pub overflow_clusters: u32,
    /// Parameters the set was built with (the defaults if those given were invalid).
    params: ClusterParams,
    /// Number of beams of the scan, modulo which cluster members are indexed.
    scan_len: usize,
}

impl Default for ClusterSet {
    fn default() -> Self {
        Self::new()
    }
}

impl ClusterSet {
    /// An empty set.
    #[must_use]
    pub const fn new() -> Self {
        ClusterSet {
            clusters: [Cluster::EMPTY; MAX_CLUSTERS],
            count: 0,
            overflow_beams: 0,
            overflow_clusters: 0,
            params: DEFAULT_PARAMS,
            scan_len: 0,
        }
    }

    /// The stored clusters, in scan order.
    #[must_use]
    pub fn as_slice(&self) -> &[Cluster] {
        self.clusters.get(..self.count).unwrap_or(&[])
    }

    /// Number of stored clusters.
    #[must_use]
    pub fn len(&self) -> usize {
        self.as_slice().len()
    }

    /// True when no cluster is stored.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn clear(&mut self) {
        *self = Self::new();
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        if self.count > MAX_CLUSTERS || !self.params.is_valid() {
            return false;
        }
        if (self.overflow_clusters > 0 && self.count != MAX_CLUSTERS)
            || ((self.overflow_clusters == 0) != (self.overflow_beams == 0))
        {
            return false;
        }
        let n = self.scan_len;
        let min = usize::from(self.params.min_points);
        let max = self.params.effective_max_points();
        let clusters = self.as_slice();
        for (ai, a) in clusters.iter().enumerate() {
            let (first, len) = (usize::from(a.first), usize::from(a.len));
            if !a.is_valid() || first >= n || len > n || len < min || len > max {
                return false;
            }
            for b in clusters.iter().skip(ai.saturating_add(1)) {
                let (bf, bl) = (usize::from(b.first), usize::from(b.len));
                if forward_distance(first, bf, n) < len || forward_distance(bf, first, n) < bl {
                    return false;
                }
            }
        }
        true
    }
}

/// Steps from beam `from` forward to beam `to` on a ring of `n` beams (`from`, `to` < `n`).
fn forward_distance(from: usize, to: usize, n: usize) -> usize {
    if to >= from {
        to.saturating_sub(from)
    } else {
        to.saturating_add(n).saturating_sub(from)
    }
}

/// `(i + k) mod n` for `i < n`, `k ≤ n`.
fn ring_add(i: usize, k: usize, n: usize) -> usize {
    let j = i.saturating_add(k);
    if j >= n { j.saturating_sub(n) } else { j }
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    libm::hypotf(b[0] - a[0], b[1] - a[1])
}

fn finite_or_zero(x: f32) -> f32 {
    if x.is_finite() { x } else { 0.0 }
}

/// Clamps to [0, 1]; NaN gives 0.
fn clamp01(x: f32) -> f32 {
    if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) }
}

/// True when the scan's beams cover a full circle:
/// `|len · angle_increment| ≥ 2π − |angle_increment|/2`.
fn is_full_circle(g: &ScanGeometry, len: usize) -> bool {
    let inc = libm::fabsf(g.angle_increment);
    inc > 0.0 && len as f32 * inc >= core::f32::consts::TAU - 0.5 * inc
}

/// The beams that can be clustered (at most [`MAX_BEAMS`]) and whether the last one neighbours
/// beam 0 (a full-circle scan of at most [`MAX_BEAMS`] beams).
fn extent<const N: usize>(scan: &LaserScan<N>) -> (usize, bool) {
    let n = scan.len().min(MAX_BEAMS);
    (
        n,
        n == scan.len() && n >= 2 && is_full_circle(scan.geometry(), n),
    )
}

/// A candidate cluster found by [`walk_candidates`].
struct Candidate<'a> {
    first: usize,
    len: usize,
    points: &'a [[f32; 2]],
    centroid: [f32; 2],
}

/// Calls `f` for every candidate cluster of the scan, in the order of its lowest-numbered beam
/// (the order of [`ClusterSet`]): the walk starts at beam 0, except in a full-circle scan whose
/// last beam is linked to beam 0, where it starts at the first beam of the run through the seam
/// (the run that holds beam 0), so that no run is split. Invalid parameters give no
/// candidates. Two passes over the scan at most.
fn walk_candidates<const N: usize, F: FnMut(&Candidate<'_>)>(
    scan: &LaserScan<N>,
    params: &ClusterParams,
    mut f: F,
) {
    if !params.is_valid() {
        return;
    }
    let (n, wrap) = extent(scan);
    let gap = params.max_gap_m;
    let linked = |i: usize, j: usize| match (scan.hit_point(i), scan.hit_point(j)) {
        (Some(a), Some(b)) => dist(a, b) <= gap,
        _ => false,
    };
    // In a full-circle scan, start the walk at the beginning of the run through the seam, so
    // that no run is split. If every beam is linked to the next, the ring is one run from 0.
    let mut start = 0usize;
    if wrap
        && let Some(last) = n.checked_sub(1)
        && linked(last, 0)
    {
        let mut s = last;
        for _ in 0..n {
            match s.checked_sub(1) {
                Some(prev) if linked(prev, s) => s = prev,
                _ => break,
            }
        }
        start = s;
    }
    let min_points = usize::from(params.min_points);
    let max_points = params.effective_max_points();
    let origin = scan.origin();
    let mut points = [[0.0f32; 2]; MAX_CLUSTER_POINTS];
    let mut run_first = 0usize;
    let mut run_len = 0usize;
    let mut prev: Option<[f32; 2]> = None;
    // k == n is a sentinel that closes the last run.
    for k in 0..=n {
        let here = if k < n {
            let i = ring_add(start, k, n);
            scan.hit_point(i).map(|p| (i, p))
        } else {
            None
        };
        let extends = match (here, prev) {
            (Some((_, p)), Some(q)) => run_len > 0 && dist(q, p) <= gap,
            _ => false,
        };
        if !extends && run_len > 0 {
            if run_len >= min_points
                && run_len <= max_points
                && let Some(pts) = points.get(..run_len)
            {
                let centroid = centroid_of(pts);
                if dist(origin, centroid) <= params.max_range_m {
                    f(&Candidate {
                        first: run_first,
                        len: run_len,
                        points: pts,
                        centroid,
                    });
                }
            }
            run_len = 0;
        }
        if let Some((i, p)) = here {
            if run_len == 0 {
                run_first = i;
            }
            if let Some(slot) = points.get_mut(run_len) {
                *slot = p;
            }
            run_len = run_len.saturating_add(1);
        }
        prev = here.map(|(_, p)| p);
    }
}

fn centroid_of(points: &[[f32; 2]]) -> [f32; 2] {
    if points.is_empty() {
        return [0.0; 2];
    }
    let m = points.len() as f32;
    let (sx, sy) = points
        .iter()
        .fold((0.0f32, 0.0f32), |(sx, sy), p| (sx + p[0], sy + p[1]));
    [sx / m, sy / m]
}

/// Range of the nearest hit outside a cluster, walking from beam `edge` backwards or forwards
/// over at most `outside` beams (those not in the cluster). Invalid beams are skipped; a
/// no-return beam or the end of a non-wrapping scan gives `None`.
fn neighbour_range<const N: usize>(
    scan: &LaserScan<N>,
    (n, wrap): (usize, bool),
    edge: usize,
    backwards: bool,
    outside: usize,
) -> Option<f32> {
    let mut i = edge;
    for _ in 0..outside {
        i = if backwards {
            match i.checked_sub(1) {
                Some(j) => j,
                None if wrap => n.checked_sub(1)?,
                None => return None,
            }
        } else {
            let j = i.saturating_add(1);
            if j < n {
                j
            } else if wrap {
                0
            } else {
                return None;
            }
        };
        let b = scan.beam(i)?;
        match b.class {
            BeamClass::Hit => return Some(b.range),
            BeamClass::NoReturn => return None,
            BeamClass::Invalid => {}
        }
    }
    None
}

fn jump(neighbour: Option<f32>, edge_range: f32) -> f32 {
    match neighbour {
        Some(r) => {
            let d = r - edge_range;
            if d.is_nan() {
                JUMP_LIMIT
            } else {
                d.clamp(-JUMP_LIMIT, JUMP_LIMIT)
            }
        }
        None => JUMP_LIMIT,
    }
}

/// The line fit's RMS orthogonal residual: residuals along the normal of the principal axis.
fn line_residual(points: &[[f32; 2]], c: [f32; 2]) -> f32 {
    let m = points.len() as f32;
    if points.len() < 2 {
        return 0.0;
    }
    let (sxx, sxy, syy) = points.iter().fold((0.0f32, 0.0f32, 0.0f32), |acc, p| {
        let (u, v) = (p[0] - c[0], p[1] - c[1]);
        (acc.0 + u * u, acc.1 + u * v, acc.2 + v * v)
    });
    let phi = 0.5 * libm::atan2f(2.0 * sxy, sxx - syy);
    let (s, co) = libm::sincosf(phi);
    let normal = [-s, co];
    let ss = points.iter().fold(0.0f32, |acc, p| {
        let r = normal[0] * (p[0] - c[0]) + normal[1] * (p[1] - c[1]);
        acc + r * r
    });
    libm::sqrtf(ss / m)
}

/// Kåsa circle fit: minimises `Σ (x² + y² + a x + b y + c)²` in coordinates centred on the
/// centroid and scaled to unit RMS spread. Returns `(rms geometric residual, radius)`, or
/// `None` when the fit is degenerate.
fn circle_fit(points: &[[f32; 2]], c: [f32; 2]) -> Option<(f32, f32)> {
    if points.len() < 3 {
        return None;
    }
    let m = points.len() as f32;
    let spread = points.iter().fold(0.0f32, |acc, p| {
        let (u, v) = (p[0] - c[0], p[1] - c[1]);
        acc + u * u + v * v
    });
    let scale = libm::sqrtf(spread / m);
    if !scale.is_finite() || scale <= 1e-9 {
        return None;
    }
    let inv = 1.0 / scale;
    let mut a = Matrix3::<f32>::zeros();
    let mut rhs = Vector3::<f32>::zeros();
    for p in points {
        let (u, v) = ((p[0] - c[0]) * inv, (p[1] - c[1]) * inv);
        let row = Vector3::new(u, v, 1.0);
        a += row * row.transpose();
        rhs -= row * (u * u + v * v);
    }
    let sol = a.cholesky()?.solve(&rhs);
    let (ca, cb, cc) = (sol.x, sol.y, sol.z);
    let r2 = 0.25 * (ca * ca + cb * cb) - cc;
    if !r2.is_finite() || r2 <= 0.0 {
        return None;
    }
    let r = libm::sqrtf(r2);
    let centre = [-0.5 * ca, -0.5 * cb];
    let ss = points.iter().fold(0.0f32, |acc, p| {
        let (u, v) = ((p[0] - c[0]) * inv, (p[1] - c[1]) * inv);
        // d² − r² = (d − r)(d + r): the algebraic residual divided by d + r is the geometric
        // one, without the cancellation of d − r when the centre is far away.
        let algebraic = u * u + v * v + ca * u + cb * v + cc;
        let d = libm::hypotf(u - centre[0], v - centre[1]);
        let e = algebraic / (d + r);
        acc + e * e
    });
    let residual = scale * libm::sqrtf(ss / m);
    let radius = scale * r;
    (residual.is_finite() && radius.is_finite()).then_some((residual, radius))
}

/// The features of one cluster (see [`FEATURE_NAMES`]).
fn cluster_features(
    points: &[[f32; 2]],
    c: [f32; 2],
    origin: [f32; 2],
    jump_prev: f32,
    jump_next: f32,
) -> [f32; FEATURES] {
    let m = points.len();
    let width = match (points.first(), points.last()) {
        (Some(&a), Some(&b)) => dist(a, b),
        _ => 0.0,
    };
    let linearity = line_residual(points, c);
    let (circularity, radius) = match circle_fit(points, c) {
        Some((e, r)) => (e, r.clamp(0.0, 1.0)),
        None => (linearity, 1.0),
    };
    // Consecutive distances.
    let segments = m.saturating_sub(1);
    let boundary_length = points.windows(2).fold(0.0f32, |acc, w| match w {
        [a, b] => acc + dist(*a, *b),
        _ => acc,
    });
    let boundary_regularity = if segments > 0 {
        let mean = boundary_length / segments as f32;
        let ss = points.windows(2).fold(0.0f32, |acc, w| match w {
            [a, b] => {
                let d = dist(*a, *b) - mean;
                acc + d * d
            }
            _ => acc,
        });
        libm::sqrtf(ss / segments as f32)
    } else {
        0.0
    };
    // Interior triples.
    let triples = m.saturating_sub(2);
    let (curv_sum, angle_sum) = points
        .windows(3)
        .fold((0.0f32, 0.0f32), |(cs, an), w| match w {
            [a, b, cc] => {
                let ab = [b[0] - a[0], b[1] - a[1]];
                let bc = [cc[0] - b[0], cc[1] - b[1]];
                let ac = [cc[0] - a[0], cc[1] - a[1]];
                let cross_abc = ab[0] * ac[1] - ab[1] * ac[0];
                let denom = dist(*a, *b) * dist(*b, *cc) * dist(*a, *cc);
                // 4·Area = 2·|cross|.
                let k = if denom > 0.0 {
                    finite_or_zero(2.0 * libm::fabsf(cross_abc) / denom)
                } else {
                    0.0
                };
                let turn = ab[0] * bc[1] - ab[1] * bc[0];
                let dot = ab[0] * bc[0] + ab[1] * bc[1];
                let ang = if turn == 0.0 && dot == 0.0 {
                    0.0
                } else {
                    finite_or_zero(libm::fabsf(libm::atan2f(turn, dot)))
                };
                (cs + k, an + ang)
            }
            _ => (cs, an),
        });
    let (mean_curvature, mean_angular_difference) = if triples > 0 {
        (curv_sum / triples as f32, angle_sum / triples as f32)
    } else {
        (0.0, 0.0)
    };
    let std_from_centroid = if m >= 2 {
        let ss = points.iter().fold(0.0f32, |acc, p| {
            let (u, v) = (p[0] - c[0], p[1] - c[1]);
            acc + u * u + v * v
        });
        libm::sqrtf(ss / segments as f32)
    } else {
        0.0
    };
    [
        m as f32,
        width,
        linearity,
        circularity,
        radius,
        boundary_length,
        boundary_regularity,
        mean_curvature,
        mean_angular_difference,
        dist(origin, c),
        jump_prev,
        jump_next,
        std_from_centroid,
    ]
    .map(finite_or_zero)
}

/// Clusters the scan into `out` (cleared first) and computes every cluster's features.
///
/// A cluster is a maximal run of consecutive hit beams whose consecutive endpoints are at most
/// `max_gap_m` apart, with `min_points ..= max_points` beams and its centroid within
/// `max_range_m` of the sensor (`max_points` clamped to [`MAX_CLUSTER_POINTS`]); no-return and
/// invalid beams end a run. In a full-circle scan (`|len · angle_increment| ≥ 2π −
/// |angle_increment|/2`) the run ending at the last beam and the run starting at beam 0 join
/// when their endpoints are within the gap. The first [`MAX_CLUSTERS`] clusters in the order of
/// their lowest-numbered beam (see [`ClusterSet`]: a cluster through the seam comes first) are
/// stored, the rest counted in `overflow_*`. Invalid parameters give an empty set; a scan
/// longer than 65536 beams does not wrap, and its beams past index 65535 are never clustered.
pub fn cluster_scan<const N: usize>(
    scan: &LaserScan<N>,
    params: &ClusterParams,
    out: &mut ClusterSet,
) {
    out.clear();
    let ext = extent(scan);
    out.scan_len = ext.0;
    if !params.is_valid() {
        return;
    }
    out.params = *params;
    let origin = scan.origin();
    walk_candidates(scan, params, |cand| {
        if out.count >= MAX_CLUSTERS {
            out.overflow_clusters = out.overflow_clusters.saturating_add(1);
            out.overflow_beams = out
                .overflow_beams
                .saturating_add(u32::try_from(cand.len).unwrap_or(u32::MAX));
            return;
        }
        let (Ok(first), Ok(len)) = (u16::try_from(cand.first), u16::try_from(cand.len)) else {
            return;
        };
        let last = ring_add(cand.first, cand.len.saturating_sub(1), ext.0);
        let outside = ext.0.saturating_sub(cand.len);
        let edge_range = |i: usize| scan.beam(i).map_or(0.0, |b| b.range);
        let jump_prev = jump(
            neighbour_range(scan, ext, cand.first, true, outside),
            edge_range(cand.first),
        );
        let jump_next = jump(
            neighbour_range(scan, ext, last, false, outside),
            edge_range(last),
        );
        let features = cluster_features(cand.points, cand.centroid, origin, jump_prev, jump_next);
        if let Some(slot) = out.clusters.get_mut(out.count) {
            *slot = Cluster {
                first,
                len,
                centroid: cand.centroid.map(finite_or_zero),
                features,
            };
            out.count = out.count.saturating_add(1);
        }
    });
}

/// One node of a [`Forest`]'s flat node table.
///
/// A leaf when `feature == LEAF`: `value` is P(leg). Otherwise a split: a feature vector `x`
/// goes to `left` when `x[feature] <= threshold`, else to `right` (so a NaN feature goes
/// right); `left`, `right` are absolute indices into the node table. Leaves ignore
/// `threshold`, `left`, `right`; splits ignore `value`. [`Forest::new`] checks the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForestNode {
    /// Feature index (< [`FEATURES`]), or [`LEAF`].
    pub feature: u8,
    /// Split threshold.
    pub threshold: f32,
    /// Child for `x[feature] <= threshold`.
    pub left: u16,
    /// Child otherwise.
    pub right: u16,
    /// Leaf value: P(leg) in [0, 1].
    pub value: f32,
}

/// What is wrong with a forest's tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForestError {
    /// No roots: a forest needs at least one tree.
    NoTrees,
    /// More than 65535 nodes (indices are `u16`).
    TooManyNodes {
        /// Nodes given.
        count: usize,
    },
    /// Tree `tree`'s root is not a node index.
    RootOutOfRange {
        /// Index into the roots.
        tree: usize,
        /// The root given.
        root: u16,
    },
    /// A split's feature is neither < [`FEATURES`] nor [`LEAF`].
    BadFeature {
        /// The node.
        node: usize,
        /// Its feature.
        feature: u8,
    },
    /// A split's threshold is NaN or infinite.
    BadThreshold {
        /// The node.
        node: usize,
    },
    /// A leaf's value is not in [0, 1].
    BadLeafValue {
        /// The node.
        node: usize,
    },
    /// A child index is not a node index.
    ChildOutOfRange {
        /// The node.
        node: usize,
        /// The child given.
        child: u16,
    },
    /// A child index is not greater than the node's own (the tables must be acyclic).
    ChildNotAfterParent {
        /// The node.
        node: usize,
        /// The child given.
        child: u16,
    },
}

/// A random forest over cluster features, borrowed from a flat node table and a root list.
///
/// Invariant: 1 ≤ trees; at most 65535 nodes; every root is a node index; every split has a
/// feature < [`FEATURES`], a finite threshold and both children in range and greater than its
/// own index (so every descent ends at a leaf within `node_count` steps); every leaf value is
/// in [0, 1]. Established by [`Forest::new`], checked by [`Forest::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forest<'m> {
    nodes: &'m [ForestNode],
    roots: &'m [u16],
}

fn validate(nodes: &[ForestNode], roots: &[u16]) -> Result<(), ForestError> {
    if nodes.len() > usize::from(u16::MAX) {
        return Err(ForestError::TooManyNodes { count: nodes.len() });
    }
    if roots.is_empty() {
        return Err(ForestError::NoTrees);
    }
    for (tree, &root) in roots.iter().enumerate() {
        if usize::from(root) >= nodes.len() {
            return Err(ForestError::RootOutOfRange { tree, root });
        }
    }
    for (node, n) in nodes.iter().enumerate() {
        if n.feature == LEAF {
            if !(0.0..=1.0).contains(&n.value) {
                return Err(ForestError::BadLeafValue { node });
            }
            continue;
        }
        if usize::from(n.feature) >= FEATURES {
            return Err(ForestError::BadFeature {
                node,
                feature: n.feature,
            });
        }
        if !n.threshold.is_finite() {
            return Err(ForestError::BadThreshold { node });
        }
        for child in [n.left, n.right] {
            if usize::from(child) >= nodes.len() {
                return Err(ForestError::ChildOutOfRange { node, child });
            }
            if usize::from(child) <= node {
                return Err(ForestError::ChildNotAfterParent { node, child });
            }
        }
    }
    Ok(())
}

impl<'m> Forest<'m> {
    /// Validates the tables (see the type's invariant); the first problem found is returned.
    pub fn new(nodes: &'m [ForestNode], roots: &'m [u16]) -> Result<Self, ForestError> {
        validate(nodes, roots)?;
        Ok(Forest { nodes, roots })
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        validate(self.nodes, self.roots).is_ok()
    }

    /// Number of trees.
    #[must_use]
    pub fn tree_count(&self) -> usize {
        self.roots.len()
    }

    /// Number of nodes.
    #[must_use]
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// P(leg) for a feature vector: the mean of the trees' leaf values, in [0, 1]. A NaN
    /// feature goes right at every split on it; infinities compare as usual.
    #[must_use]
    pub fn leg_probability(&self, x: &[f32; FEATURES]) -> f32 {
        let mut sum = 0.0f32;
        for &root in self.roots {
            let mut idx = usize::from(root);
            // Children are after their parents, so a descent visits at most node_count nodes.
            // A broken table (impossible after `new`) would count as 0.5.
            let mut value = 0.5f32;
            for _ in 0..self.nodes.len() {
                let Some(node) = self.nodes.get(idx) else {
                    break;
                };
                if node.feature == LEAF {
                    value = node.value;
                    break;
                }
                let xf = x
                    .get(usize::from(node.feature))
                    .copied()
                    .unwrap_or(f32::NAN);
                idx = usize::from(if xf <= node.threshold {
                    node.left
                } else {
                    node.right
                });
            }
            sum += value;
        }
        clamp01(sum / self.roots.len().max(1) as f32)
    }
}

/// Leg probability of every cluster of the set into `out[..set.len()]` (the rest set to 0).
/// Returns the number of clusters.
pub fn classify(forest: &Forest<'_>, set: &ClusterSet, out: &mut [f32; MAX_CLUSTERS]) -> usize {
    out.fill(0.0);
    for (o, c) in out.iter_mut().zip(set.as_slice()) {
        *o = forest.leg_probability(&c.features);
    }
    set.len()
}

/// Uses what the map already knows: a cluster whose centroid, placed in the world at `pose`
/// (the robot's pose for this scan), lies on a map cell with log-odds at least `min_log_odds` —
/// a cell the map has held occupied over many scans — is static structure, and its leg
/// probability becomes 0. The centroid's own cell, not a window: a person who stands still is
/// mapped only by the edge beams (weight `EDGE_DROP` at p = 1), which do saturate their cells
/// over time, while the beams at the centre carry weight 0 and never do — a window would turn
/// every person who stops into wall. What does saturate the centre is structure seen before, e.g.
/// from afar where it had too few beams to be a cluster. Returns how many clusters were
/// suppressed.
pub fn suppress_static(
    set: &ClusterSet,
    grid: &GridReader<'_, '_>,
    pose: &Pose2,
    min_log_odds: i8,
    probabilities: &mut [f32],
) -> u32 {
    let mut suppressed = 0u32;
    for (c, p) in set.as_slice().iter().zip(probabilities.iter_mut()) {
        if *p <= 0.0 {
            continue;
        }
        let w = pose.transform_point(c.centroid);
        let Some((cx, cy)) = grid.layout().cell_of(w) else {
            continue;
        };
        if grid.log_odds(cx, cy) >= min_log_odds {
            *p = 0.0;
            suppressed = suppressed.saturating_add(1);
        }
    }
    suppressed
}

/// What [`beam_weights`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WeightStats {
    /// Beams written that belong to a candidate cluster (stored or overflowed).
    pub clustered_beams: u32,
    /// Of those, beams given [`UNCLASSIFIED_WEIGHT`] (overflowed cluster, or no finite
    /// probability given for the cluster).
    pub unclassified_beams: u32,
    /// Stored clusters with a probability ≥ 0.5.
    pub leg_clusters: u32,
    /// Beams of the scan that did not fit in the output slice.
    pub unwritten_beams: u32,
}

/// Leg confidence profile along a cluster: 1 at the centre, `1 − EDGE_DROP` at the edges.
fn profile(t: f32) -> f32 {
    let s = 2.0 * t - 1.0;
    1.0 - EDGE_DROP * s * s
}

/// The weight of every beam of `scan` into `out[..scan.len()]`, from the clusters of `set`
/// (built by [`cluster_scan`] from this scan) and their leg probabilities (`probabilities[c]`
/// for cluster `c`, e.g. from [`classify`]).
///
/// A beam outside every cluster gets 1. The beam at relative position `t` along cluster `c`
/// (`t = k/(len − 1)`; 0.5 for a one-beam cluster) gets `1 − p · profile(t)` with
/// `profile(t) = 1 − EDGE_DROP · (2t − 1)²` and `p = probabilities[c]` clamped to [0, 1]; a
/// cluster without a finite probability, and every overflowed cluster, gets
/// [`UNCLASSIFIED_WEIGHT`]. Every weight is in [0, 1]. When `out` is shorter than the scan, the
/// beams that fit are written and the others counted in [`WeightStats::unwritten_beams`].
pub fn beam_weights<const N: usize>(
    scan: &LaserScan<N>,
    set: &ClusterSet,
    probabilities: &[f32],
    out: &mut [f32],
) -> WeightStats {
    let n = scan.len();
    let mut stats = WeightStats {
        unwritten_beams: u32::try_from(n.saturating_sub(out.len())).unwrap_or(u32::MAX),
        ..WeightStats::default()
    };
    for o in out.iter_mut().take(n) {
        *o = 1.0;
    }
    for (ci, c) in set.as_slice().iter().enumerate() {
        let p = probabilities
            .get(ci)
            .copied()
            .filter(|p| p.is_finite())
            .map(clamp01);
        if p.is_some_and(|p| p >= 0.5) {
            stats.leg_clusters = stats.leg_clusters.saturating_add(1);
        }
        let len = usize::from(c.len).min(n);
        let span = len.saturating_sub(1) as f32;
        for k in 0..len {
            let i = ring_add(usize::from(c.first), k, n);
            let Some(o) = out.get_mut(i) else {
                continue;
            };
            stats.clustered_beams = stats.clustered_beams.saturating_add(1);
            *o = match p {
                Some(p) => {
                    let t = if span > 0.0 { k as f32 / span } else { 0.5 };
                    clamp01(1.0 - p * profile(t))
                }
                None => {
                    stats.unclassified_beams = stats.unclassified_beams.saturating_add(1);
                    UNCLASSIFIED_WEIGHT
                }
            };
        }
    }
    if set.overflow_clusters > 0 {
        // Find the overflowed candidates again: the walk is deterministic, and they are the
        // candidates after the stored ones.
        let mut seen = 0usize;
        walk_candidates(scan, &set.params, |cand| {
            seen = seen.saturating_add(1);
            if seen <= set.len() {
                return;
            }
            for k in 0..cand.len {
                if let Some(o) = out.get_mut(ring_add(cand.first, k, n)) {
                    *o = UNCLASSIFIED_WEIGHT;
                    stats.clustered_beams = stats.clustered_beams.saturating_add(1);
                    stats.unclassified_beams = stats.unclassified_beams.saturating_add(1);
                }
            }
        });
    }
    stats
}

/// A person: two leg clusters close together, or one leg whose partner is hidden.
///
/// Invariant: `position` finite, `confidence` in [0, 1], both legs < [`MAX_CLUSTERS`], and
/// `legs[0] == legs[1]` exactly when `single_leg`. Checked by [`Person::is_valid`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Person {
    /// Midpoint of the two legs' centroids, or the single leg's centroid (robot frame, m).
    pub position: [f32; 2],
    /// Cluster indices of the legs, the more probable first; the same twice for a single leg.
    pub legs: [u8; 2],
    /// True when only one leg was seen (the other occluded).
    pub single_leg: bool,
    /// Mean leg probability of the legs.
    pub confidence: f32,
}

impl Person {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.position.iter().all(|v| v.is_finite())
            && (0.0..=1.0).contains(&self.confidence)
            && self.legs.iter().all(|&l| usize::from(l) < MAX_CLUSTERS)
            && (self.legs[0] == self.legs[1]) == self.single_leg
    }
}

/// Pairs leg clusters into people, writing them to `out` in order of decreasing confidence of
/// their more probable leg; returns how many were written (at most [`MAX_PEOPLE`]; the least
/// confident are dropped beyond that).
///
/// A leg is a cluster with `probabilities[c] ≥ min_probability` (NaN is never a leg). Greedy,
/// most confident pairs first: the unpaired leg of highest probability takes, among the unpaired
/// legs whose centroid is within `max_leg_distance_m`, the one of highest probability (the
/// nearer on a tie) — the same pairs as taking pairs in order of decreasing mean probability —
/// and they make a person at their midpoint; a leg with no partner left is a single-leg person
/// at its centroid. O(MAX_CLUSTERS²).
pub fn pair_legs(
    set: &ClusterSet,
    probabilities: &[f32],
    min_probability: f32,
    max_leg_distance_m: f32,
    out: &mut [Person; MAX_PEOPLE],
) -> usize {
    let clusters = set.as_slice();
    let mut available = [false; MAX_CLUSTERS];
    let mut prob = [0.0f32; MAX_CLUSTERS];
    for (i, (a, p)) in available
        .iter_mut()
        .zip(prob.iter_mut())
        .enumerate()
        .take(clusters.len())
    {
        if let Some(&q) = probabilities.get(i)
            && q >= min_probability
        {
            *a = true;
            *p = clamp01(q);
        }
    }
    let best = |available: &[bool; MAX_CLUSTERS], from: Option<[f32; 2]>| {
        let mut best: Option<(usize, f32, f32)> = None;
        for (i, ((&a, &p), c)) in available.iter().zip(&prob).zip(clusters).enumerate() {
            if !a {
                continue;
            }
            let d = match from {
                Some(f) => {
                    let d = dist(f, c.centroid);
                    // NaN distance or reach: not within reach.
                    let within = d <= max_leg_distance_m;
                    if !within {
                        continue;
                    }
                    d
                }
                None => 0.0,
            };
            if best.is_none_or(|(_, bp, bd)| p > bp || (p == bp && d < bd)) {
                best = Some((i, p, d));
            }
        }
        best
    };
    let mut count = 0usize;
    for _ in 0..MAX_CLUSTERS {
        if count >= MAX_PEOPLE {
            break;
        }
        let Some((a, pa, _)) = best(&available, None) else {
            break;
        };
        let (Some(ca), Some(slot)) = (clusters.get(a), available.get_mut(a)) else {
            break;
        };
        *slot = false;
        let la = u8::try_from(a).unwrap_or(u8::MAX);
        let person = match best(&available, Some(ca.centroid)) {
            Some((b, pb, _)) => {
                if let Some(slot) = available.get_mut(b) {
                    *slot = false;
                }
                let cb = clusters.get(b).map_or(ca.centroid, |c| c.centroid);
                Person {
                    position: [
                        0.5 * ca.centroid[0] + 0.5 * cb[0],
                        0.5 * ca.centroid[1] + 0.5 * cb[1],
                    ],
                    legs: [la, u8::try_from(b).unwrap_or(u8::MAX)],
                    single_leg: false,
                    confidence: clamp01(0.5 * (pa + pb)),
                }
            }
            None => Person {
                position: ca.centroid,
                legs: [la, la],
                single_leg: true,
                confidence: pa,
            },
        };
        if let Some(o) = out.get_mut(count) {
            *o = person;
            count = count.saturating_add(1);
        }
    }
    count
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::geometry::Pose2;
    use crate::laser_scan::BeamReading;
    use crate::time::Timestamp;
    use core::f32::consts::PI;
    use proptest::prelude::*;
    use std::vec::Vec;

    const F_POINTS: usize = 0;
    const F_WIDTH: usize = 1;
    const F_LINEARITY: usize = 2;
    const F_CIRCULARITY: usize = 3;
    const F_RADIUS: usize = 4;
    const F_RANGE: usize = 9;
    const F_JUMP_PREV: usize = 10;
    const F_JUMP_NEXT: usize = 11;

    /// −90°…90° at 0.5° (beam 180 along +x), 30 m.
    fn half_circle() -> ScanGeometry {
        ScanGeometry {
            angle_min: -PI / 2.0,
            angle_increment: PI / 360.0,
            min_range: 0.05,
            max_range: 30.0,
            sensor_pose: Pose2::IDENTITY,
        }
    }

    /// −180°… at 1° per beam: 360 beams cover the circle.
    fn full_circle() -> ScanGeometry {
        ScanGeometry {
            angle_min: -PI,
            angle_increment: 2.0 * PI / 360.0,
            ..half_circle()
        }
    }

    /// First intersection of the ray at bearing `th` with a circle (f64 for exact test data).
    fn ray_circle(th: f64, centre: [f64; 2], r: f64) -> Option<f64> {
        let d = [th.cos(), th.sin()];
        let b = d[0] * centre[0] + d[1] * centre[1];
        let disc = b * b - (centre[0] * centre[0] + centre[1] * centre[1]) + r * r;
        (disc >= 0.0 && b - disc.sqrt() > 0.0).then(|| b - disc.sqrt())
    }

    /// Readings of `n` beams, each the nearest of `world(θ)`'s ranges, else no return.
    fn readings(
        g: &ScanGeometry,
        n: usize,
        world: impl Fn(f64) -> Option<f64>,
    ) -> Vec<BeamReading> {
        (0..n)
            .map(|i| {
                let th = f64::from(g.angle_min) + f64::from(g.angle_increment) * i as f64;
                world(th).map_or(BeamReading::NoReturn, |r| BeamReading::Range(r as f32))
            })
            .collect()
    }

    fn circles(list: &[([f64; 2], f64)]) -> impl Fn(f64) -> Option<f64> + '_ {
        move |th| {
            list.iter()
                .filter_map(|&(c, r)| ray_circle(th, c, r))
                .min_by(f64::total_cmp)
        }
    }

    fn scan<const N: usize>(g: ScanGeometry, r: &[BeamReading]) -> LaserScan<N> {
        LaserScan::<N>::new(Timestamp(0), g, r, None).unwrap()
    }

    fn clusters_of<const N: usize>(s: &LaserScan<N>) -> ClusterSet {
        let mut set = ClusterSet::new();
        cluster_scan(s, &ClusterParams::default(), &mut set);
        assert!(set.is_valid());
        set
    }

    fn members(c: &Cluster, n: usize) -> impl Iterator<Item = usize> + '_ {
        (0..usize::from(c.len)).map(move |k| (usize::from(c.first) + k) % n)
    }

    #[test]
    fn names_and_defaults() {
        assert_eq!(FEATURE_NAMES[F_POINTS], "points");
        assert_eq!(FEATURE_NAMES[F_RADIUS], "radius");
        assert_eq!(FEATURE_NAMES[F_JUMP_NEXT], "jump_next");
        assert_eq!(FEATURE_NAMES[FEATURES - 1], "std_from_centroid");
        let p = ClusterParams::default();
        assert!(p.is_valid());
        assert_eq!((p.min_points, p.max_points), (3, 40));
        assert!(!ClusterParams { min_points: 0, ..p }.is_valid());
        assert!(
            !ClusterParams {
                min_points: 41,
                ..p
            }
            .is_valid()
        );
        assert!(
            !ClusterParams {
                max_gap_m: f32::NAN,
                ..p
            }
            .is_valid()
        );
        assert!(ClusterSet::new().is_valid());
    }

    #[test]
    fn scans_without_hits_have_no_clusters_and_unit_weights() {
        let g = half_circle();
        let cases: [Vec<BeamReading>; 3] = [
            Vec::new(),
            std::vec![BeamReading::Range(f32::NAN); 50],
            std::vec![BeamReading::NoReturn; 50],
        ];
        for r in &cases {
            let s = scan::<64>(g, r);
            let set = clusters_of(&s);
            assert!(set.is_empty());
            let mut w = [0.0f32; 64];
            let stats = beam_weights(&s, &set, &[], &mut w);
            assert!(w[..r.len()].iter().all(|&x| x == 1.0));
            assert_eq!(stats, WeightStats::default());
        }
    }

    #[test]
    fn a_leg_is_one_round_cluster() {
        let g = half_circle();
        let world = [([2.0, 0.0], 0.06)];
        let r = readings(&g, 361, circles(&world));
        let s = scan::<361>(g, &r);
        let set = clusters_of(&s);
        assert_eq!(set.len(), 1);
        let c = set.as_slice()[0];
        let f = c.features;
        let hits: Vec<usize> = (0..361).filter(|&i| s.hit_point(i).is_some()).collect();
        assert_eq!(usize::from(c.first), hits[0]);
        assert_eq!(usize::from(c.len), hits.len());
        assert!(f[F_POINTS] >= 5.0, "{f:?}");
        assert!((f[F_RADIUS] - 0.06).abs() < 0.02, "radius {}", f[F_RADIUS]);
        assert!(f[F_CIRCULARITY] < 0.005, "circularity {}", f[F_CIRCULARITY]);
        // The chord between the first and last hits, from the f64 geometry.
        let end = |i: usize| {
            let th = f64::from(g.angle_min) + f64::from(g.angle_increment) * i as f64;
            let t = ray_circle(th, [2.0, 0.0], 0.06).unwrap();
            [t * th.cos(), t * th.sin()]
        };
        let (a, b) = (end(hits[0]), end(*hits.last().unwrap()));
        let chord = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() as f32;
        assert!(
            (f[F_WIDTH] - chord).abs() < 1e-4,
            "{} vs {chord}",
            f[F_WIDTH]
        );
        assert!((f[F_RANGE] - 1.96).abs() < 0.03, "range {}", f[F_RANGE]);
        assert_eq!((f[F_JUMP_PREV], f[F_JUMP_NEXT]), (5.0, 5.0));
    }

    #[test]
    fn a_leg_in_front_of_a_wall_jumps_to_the_wall() {
        let g = half_circle();
        let leg = circles(&[([2.0, 0.0], 0.06)]);
        // A wall at x = 4 seen over ±34°: long runs, not clusters, but the leg's background.
        let world = |th: f64| leg(th).or_else(|| (th.abs() < 0.6).then(|| 4.0 / th.cos()));
        let r = readings(&g, 361, world);
        let s = scan::<361>(g, &r);
        let set = clusters_of(&s);
        assert_eq!(set.len(), 1);
        let f = set.as_slice()[0].features;
        assert!((f[F_JUMP_PREV] - 2.0).abs() < 0.1, "{}", f[F_JUMP_PREV]);
        assert!((f[F_JUMP_NEXT] - 2.0).abs() < 0.1, "{}", f[F_JUMP_NEXT]);
    }

    #[test]
    fn a_wall_segment_is_a_line() {
        let g = half_circle();
        let world = |th: f64| ((2.0 * th.tan()).abs() <= 0.2).then(|| 2.0 / th.cos());
        let r = readings(&g, 361, world);
        let s = scan::<361>(g, &r);
        let set = clusters_of(&s);
        assert_eq!(set.len(), 1);
        let f = set.as_slice()[0].features;
        assert!(f[F_POINTS] >= 20.0);
        assert!(f[F_LINEARITY] < 1e-4, "linearity {}", f[F_LINEARITY]);
        assert!(f[F_RADIUS] > 0.99, "radius {}", f[F_RADIUS]);
        assert!((f[F_WIDTH] - 0.4).abs() < 0.03, "width {}", f[F_WIDTH]);
    }

    #[test]
    fn a_run_through_the_seam_of_a_full_circle_joins() {
        let g = full_circle();
        // Behind the robot: bearing ±180° is the seam between beams 359 and 0.
        let world = [([-2.0, 0.0], 0.1)];
        let r = readings(&g, 360, circles(&world));
        let s = scan::<360>(g, &r);
        let hits: Vec<usize> = (0..360).filter(|&i| s.hit_point(i).is_some()).collect();
        assert!(hits.contains(&0) && hits.contains(&359), "{hits:?}");
        let set = clusters_of(&s);
        assert_eq!(set.len(), 1);
        let c = set.as_slice()[0];
        assert_eq!(usize::from(c.len), hits.len());
        let m: Vec<usize> = members(&c, 360).collect();
        assert_eq!(
            m.first(),
            Some(&hits.iter().copied().find(|&i| i > 180).unwrap())
        );
        assert!(m.iter().all(|i| hits.contains(i)));
        assert!((c.centroid[0] + 1.93).abs() < 0.05 && c.centroid[1].abs() < 0.01);
        // Weights follow the cluster through the seam.
        let mut w = [0.0f32; 360];
        let stats = beam_weights(&s, &set, &[1.0], &mut w);
        assert_eq!(stats.clustered_beams as usize, hits.len());
        assert!(hits.iter().all(|&i| w[i] < 1.0));

        // The same readings without the last beam do not cover the circle: no join.
        let s = scan::<360>(g, &r[..359]);
        let set = clusters_of(&s);
        assert!(
            set.as_slice()
                .iter()
                .all(|c| usize::from(c.first) + usize::from(c.len) <= 359)
        );
    }

    #[test]
    fn a_fully_linked_ring_is_one_cluster() {
        // 12 beams all around at 0.1 m: neighbours 5 cm apart, the whole ring one run.
        let g = ScanGeometry {
            angle_min: 0.0,
            angle_increment: 2.0 * PI / 12.0,
            ..half_circle()
        };
        let s = scan::<12>(g, &[BeamReading::Range(0.1); 12]);
        let set = clusters_of(&s);
        assert_eq!(set.len(), 1);
        assert_eq!((set.as_slice()[0].first, set.as_slice()[0].len), (0, 12));
    }

    /// Three hits, one no-return, repeated over a half circle: 90 objects of 3 beams (and one
    /// lone beam), more than [`MAX_CLUSTERS`].
    fn many_small_objects() -> LaserScan<361> {
        let r: Vec<BeamReading> = (0..361)
            .map(|i| {
                if i % 4 == 3 {
                    BeamReading::NoReturn
                } else {
                    BeamReading::Range(2.0)
                }
            })
            .collect();
        scan::<361>(half_circle(), &r)
    }

    #[test]
    fn clusters_beyond_capacity_are_unclassified() {
        let s = many_small_objects();
        let set = clusters_of(&s);
        assert_eq!(set.len(), MAX_CLUSTERS);
        assert_eq!(set.overflow_clusters, 90 - 64);
        assert_eq!(set.overflow_beams, 3 * (90 - 64));
        let mut w = [0.0f32; 361];
        let stats = beam_weights(&s, &set, &[0.0; MAX_CLUSTERS], &mut w);
        assert_eq!(stats.unclassified_beams, 3 * 26);
        assert_eq!(stats.clustered_beams, 3 * 90);
        for (i, &wi) in w.iter().enumerate() {
            let expect = if i % 4 == 3 || i == 360 || i < 256 {
                1.0
            } else {
                UNCLASSIFIED_WEIGHT
            };
            assert_eq!(wi, expect, "beam {i}");
        }
        // A probability missing for a stored cluster: unclassified as well.
        let stats = beam_weights(&s, &set, &[0.0; 10], &mut w);
        assert_eq!(stats.unclassified_beams, 3 * (26 + 54));
        assert_eq!(w[40], UNCLASSIFIED_WEIGHT);
        assert_eq!(w[0], 1.0);
    }

    #[test]
    fn the_seam_cluster_comes_first_when_the_set_overflows() {
        // A full circle of 264 beams at 2 m (neighbours 4.8 cm apart), every beam i ≡ 2 (mod 4)
        // a no-return: 66 three-beam objects, one of them {263, 0, 1} through the seam. In the
        // documented order (lowest-numbered beam) the seam object is first and the two
        // objects with the highest beams, {255..257} and {259..261}, are the ones left over.
        // Ordering by `first` instead would overflow the seam object and keep {259..261}.
        const N: usize = 264;
        let g = ScanGeometry {
            angle_min: 0.0,
            angle_increment: 2.0 * PI / N as f32,
            ..half_circle()
        };
        let r: Vec<BeamReading> = (0..N)
            .map(|i| {
                if i % 4 == 2 {
                    BeamReading::NoReturn
                } else {
                    BeamReading::Range(2.0)
                }
            })
            .collect();
        let s = scan::<N>(g, &r);
        let set = clusters_of(&s);
        assert_eq!(set.len(), MAX_CLUSTERS);
        assert_eq!((set.overflow_clusters, set.overflow_beams), (2, 6));
        let firsts: Vec<u16> = set.as_slice().iter().map(|c| c.first).collect();
        assert_eq!(firsts[0], 263);
        assert!(set.as_slice().iter().all(|c| c.len == 3));
        // After the seam object, the others in beam order: 3, 7, …, 251.
        let rest: Vec<u16> = (0..63).map(|j| 3 + 4 * j).collect();
        assert_eq!(&firsts[1..], &rest[..]);
        // Sure legs: a stored object's beams weigh 0.25, 0, 0.25; the overflowed ones 0.5.
        let mut w = [f32::NAN; N];
        let stats = beam_weights(&s, &set, &[1.0; MAX_CLUSTERS], &mut w);
        assert_eq!(stats.clustered_beams, 3 * 66);
        assert_eq!(stats.unclassified_beams, 6);
        for (i, &wi) in w.iter().enumerate() {
            let expect = match i % 4 {
                2 => 1.0,
                _ if (255..=261).contains(&i) => UNCLASSIFIED_WEIGHT,
                3 | 1 => 0.25,
                _ => 0.0,
            };
            assert_eq!(wi, expect, "beam {i}");
        }
    }

    #[test]
    fn weights_are_lowest_at_the_centre_of_a_leg() {
        let g = half_circle();
        let r = readings(&g, 361, circles(&[([2.0, 0.0], 0.06)]));
        let s = scan::<361>(g, &r);
        let set = clusters_of(&s);
        let c = set.as_slice()[0];
        let (first, len) = (usize::from(c.first), usize::from(c.len));
        assert_eq!(len % 2, 1, "the test needs a centre beam");
        let mut w = [0.0f32; 361];
        let stats = beam_weights(&s, &set, &[1.0], &mut w);
        assert_eq!(stats.leg_clusters, 1);
        assert_eq!(stats.clustered_beams as usize, len);
        assert!(w[first + len / 2].abs() < 1e-6);
        assert!((w[first] - EDGE_DROP).abs() < 1e-6);
        assert!((w[first + len - 1] - EDGE_DROP).abs() < 1e-6);
        assert_eq!(w[first - 1], 1.0);
        for k in 1..=len / 2 {
            assert!(w[first + k] < w[first + k - 1]);
        }
        beam_weights(&s, &set, &[0.0], &mut w);
        assert!(w.iter().all(|&x| x == 1.0));
        // A short output slice is filled as far as it goes.
        let mut short = [0.0f32; 100];
        let stats = beam_weights(&s, &set, &[1.0], &mut short);
        assert_eq!(stats.unwritten_beams, 261);
        assert!(short.iter().all(|&x| x == 1.0));
    }

    fn leaf(value: f32) -> ForestNode {
        ForestNode {
            feature: LEAF,
            threshold: 0.0,
            left: 0,
            right: 0,
            value,
        }
    }

    fn split(feature: usize, threshold: f32, left: u16, right: u16) -> ForestNode {
        ForestNode {
            feature: feature as u8,
            threshold,
            left,
            right,
            value: 0.0,
        }
    }

    /// Tree 0: radius ≤ 0.1 → 0.9, else 0.1. Tree 1: points ≤ 5 → (width ≤ 0.2 → 1, else 0.4),
    /// else 0.2.
    fn two_trees() -> ([ForestNode; 8], [u16; 2]) {
        (
            [
                split(F_RADIUS, 0.1, 1, 2),
                leaf(0.9),
                leaf(0.1),
                split(F_POINTS, 5.0, 4, 5),
                split(F_WIDTH, 0.2, 6, 7),
                leaf(0.2),
                leaf(1.0),
                leaf(0.4),
            ],
            [0, 3],
        )
    }

    #[test]
    fn a_hand_built_forest_averages_its_trees() {
        let (nodes, roots) = two_trees();
        let f = Forest::new(&nodes, &roots).unwrap();
        assert!(f.is_valid());
        assert_eq!((f.tree_count(), f.node_count()), (2, 8));
        let mut x = [0.0f32; FEATURES];
        x[F_RADIUS] = 0.05;
        x[F_POINTS] = 4.0;
        x[F_WIDTH] = 0.1;
        assert!((f.leg_probability(&x) - 0.95).abs() < 1e-6);
        x[F_WIDTH] = 0.3;
        assert!((f.leg_probability(&x) - 0.65).abs() < 1e-6);
        x[F_POINTS] = 9.0;
        x[F_RADIUS] = 0.5;
        assert!((f.leg_probability(&x) - 0.15).abs() < 1e-6);
        // NaN goes right.
        x[F_RADIUS] = f32::NAN;
        x[F_POINTS] = f32::NAN;
        assert!((f.leg_probability(&x) - 0.15).abs() < 1e-6);
        // A single leaf is a forest too.
        let one = [leaf(0.3)];
        assert_eq!(Forest::new(&one, &[0]).unwrap().leg_probability(&x), 0.3);
        // Classify the clusters of a scan.
        let g = half_circle();
        let s = scan::<361>(g, &readings(&g, 361, circles(&[([2.0, 0.0], 0.06)])));
        let set = clusters_of(&s);
        let mut p = [9.0f32; MAX_CLUSTERS];
        assert_eq!(classify(&f, &set, &mut p), 1);
        // Radius 0.06 → 0.9; 7 points > 5 → 0.2.
        assert!((p[0] - 0.55).abs() < 1e-6, "{}", p[0]);
        assert!(p[1..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn bad_forests_are_rejected_by_node() {
        let (nodes, roots) = two_trees();
        let bad = |i: usize, n: ForestNode| {
            let mut t = nodes;
            t[i] = n;
            Forest::new(&t, &roots).err()
        };
        assert_eq!(
            bad(3, split(F_POINTS, 5.0, 3, 5)),
            Some(ForestError::ChildNotAfterParent { node: 3, child: 3 })
        );
        assert_eq!(
            bad(4, split(F_WIDTH, 0.2, 6, 2)),
            Some(ForestError::ChildNotAfterParent { node: 4, child: 2 })
        );
        assert_eq!(
            bad(0, split(F_RADIUS, 0.1, 1, 8)),
            Some(ForestError::ChildOutOfRange { node: 0, child: 8 })
        );
        assert_eq!(
            bad(4, split(FEATURES, 0.2, 6, 7)),
            Some(ForestError::BadFeature {
                node: 4,
                feature: FEATURES as u8
            })
        );
        assert_eq!(
            bad(0, split(F_RADIUS, f32::NAN, 1, 2)),
            Some(ForestError::BadThreshold { node: 0 })
        );
        assert_eq!(
            bad(0, split(F_RADIUS, f32::INFINITY, 1, 2)),
            Some(ForestError::BadThreshold { node: 0 })
        );
        assert_eq!(
            bad(6, leaf(1.5)),
            Some(ForestError::BadLeafValue { node: 6 })
        );
        assert_eq!(
            bad(2, leaf(-0.1)),
            Some(ForestError::BadLeafValue { node: 2 })
        );
        assert_eq!(
            bad(2, leaf(f32::NAN)),
            Some(ForestError::BadLeafValue { node: 2 })
        );
        assert_eq!(Forest::new(&nodes, &[]).err(), Some(ForestError::NoTrees));
        assert_eq!(
            Forest::new(&nodes, &[0, 8]).err(),
            Some(ForestError::RootOutOfRange { tree: 1, root: 8 })
        );
        let many = std::vec![leaf(0.5); 65536];
        assert_eq!(
            Forest::new(&many, &[0]).err(),
            Some(ForestError::TooManyNodes { count: 65536 })
        );
        assert!(Forest::new(&many[..65535], &[65534]).is_ok());
    }

    fn two_legs(separation: f64) -> (LaserScan<361>, ClusterSet) {
        let g = half_circle();
        let h = separation / 2.0;
        let world = [([2.0, -h], 0.05), ([2.0, h], 0.05)];
        let s = scan::<361>(g, &readings(&g, 361, circles(&world)));
        let set = clusters_of(&s);
        assert_eq!(set.len(), 2);
        (s, set)
    }

    #[test]
    fn close_legs_make_one_person() {
        let (_, set) = two_legs(0.3);
        let mut people = [Person::default(); MAX_PEOPLE];
        assert_eq!(pair_legs(&set, &[0.8, 0.9], 0.5, 0.6, &mut people), 1);
        let p = people[0];
        assert!(p.is_valid());
        assert!(!p.single_leg);
        assert_eq!(p.legs, [1, 0]);
        let (a, b) = (set.as_slice()[0].centroid, set.as_slice()[1].centroid);
        assert!((p.position[0] - 0.5 * (a[0] + b[0])).abs() < 1e-6);
        assert!((p.position[1] - 0.5 * (a[1] + b[1])).abs() < 1e-6);
        assert!(p.position[1].abs() < 1e-3);
        assert!((p.confidence - 0.85).abs() < 1e-6);
        // One of them not a leg: a single-leg person.
        assert_eq!(pair_legs(&set, &[0.8, 0.1], 0.5, 0.6, &mut people), 1);
        assert!(people[0].single_leg && people[0].legs == [0, 0]);
        assert_eq!(people[0].position, a);
        // Nothing is a leg.
        assert_eq!(pair_legs(&set, &[0.1, f32::NAN], 0.5, 0.6, &mut people), 0);
    }

    #[test]
    fn far_legs_make_two_single_leg_people() {
        let (_, set) = two_legs(1.5);
        let mut people = [Person::default(); MAX_PEOPLE];
        assert_eq!(pair_legs(&set, &[0.9, 0.8], 0.5, 0.6, &mut people), 2);
        assert!(people[..2].iter().all(|p| p.single_leg && p.is_valid()));
        assert_eq!(people[0].legs, [0, 0]);
        assert_eq!(people[1].legs, [1, 1]);
        assert_eq!(people[1].position, set.as_slice()[1].centroid);
    }

    #[test]
    fn pairing_takes_the_most_confident_pairs_first() {
        // Four legs 0.25 m apart on a line: 0–1, 1–2, 2–3 within reach. The most probable
        // leg (2) takes its most probable neighbour (1); 0 and 3 are left single.
        let g = half_circle();
        let world: Vec<([f64; 2], f64)> = (0..4)
            .map(|i| ([2.0, -0.375 + 0.25 * f64::from(i)], 0.04))
            .collect();
        let s = scan::<361>(g, &readings(&g, 361, circles(&world)));
        let set = clusters_of(&s);
        assert_eq!(set.len(), 4);
        let mut people = [Person::default(); MAX_PEOPLE];
        let n = pair_legs(&set, &[0.6, 0.8, 0.9, 0.7], 0.5, 0.3, &mut people);
        assert_eq!(n, 3);
        assert_eq!((people[0].legs, people[0].single_leg), ([2, 1], false));
        assert_eq!((people[1].legs, people[1].single_leg), ([3, 3], true));
        assert_eq!((people[2].legs, people[2].single_leg), ([0, 0], true));
    }

    #[test]
    fn many_single_legs_fill_the_people_array() {
        let s = many_small_objects();
        let set = clusters_of(&s);
        let mut people = [Person::default(); MAX_PEOPLE];
        // Neighbouring objects are 7 cm apart: with a 1 mm reach, nobody pairs.
        let n = pair_legs(&set, &[1.0; MAX_CLUSTERS], 0.5, 0.001, &mut people);
        assert_eq!(n, MAX_PEOPLE);
        // With reach, 32 pairs.
        let n = pair_legs(&set, &[1.0; MAX_CLUSTERS], 0.5, 0.1, &mut people);
        assert_eq!(n, MAX_PEOPLE);
        assert!(people.iter().all(|p| !p.single_leg && p.is_valid()));
    }

    fn reading() -> impl Strategy<Value = BeamReading> {
        prop_oneof![
            1 => proptest::num::f32::ANY.prop_map(BeamReading::Range),
            1 => Just(BeamReading::NoReturn),
            6 => (0.9f32..1.1).prop_map(BeamReading::Range),
            1 => (0.0f32..31.0).prop_map(BeamReading::Range),
        ]
    }

    fn params() -> impl Strategy<Value = ClusterParams> {
        prop_oneof![
            3 => Just(ClusterParams::default()),
            1 => (
                proptest::num::f32::ANY,
                0u16..70,
                0u16..300,
                proptest::num::f32::ANY
            )
                .prop_map(|(max_gap_m, min_points, max_points, max_range_m)| ClusterParams {
                    max_gap_m,
                    min_points,
                    max_points,
                    max_range_m,
                }),
            1 => (0.0f32..0.5, 1u16..5, 1u16..80, 0.5f32..20.0)
                .prop_map(|(max_gap_m, min_points, max_points, max_range_m)| ClusterParams {
                    max_gap_m,
                    min_points,
                    max_points,
                    max_range_m,
                }),
        ]
    }

    #[test]
    fn a_cluster_on_long_occupied_cells_is_wall() {
        use crate::occupancy_grid::{GridLayout, ProbabilityLut};
        use crate::tile_arena::{TileArena, TileRef, UNKNOWN_TILE};
        let g = half_circle();
        let r = readings(&g, 361, circles(&[([2.0, 0.0], 0.06)]));
        let s = scan::<361>(g, &r);
        let set = clusters_of(&s);
        assert_eq!(set.len(), 1);
        let layout = GridLayout::new(0.05, [0.0, 0.0], 8.0, 8.0).unwrap();
        let n = layout.tile_count();
        let (mut tiles, mut refs, mut free) = (
            std::vec![UNKNOWN_TILE; n],
            std::vec![0u32; n],
            std::vec![0u32; n],
        );
        let mut arena = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
        let mut table = std::vec![TileRef::NONE; n];
        let pose = Pose2::new(0.5, -0.5, 0.3);
        let at = pose.transform_point(set.as_slice()[0].centroid);
        // Saturate the cells under the leg: the map has seen something there for long.
        let ray = crate::laser_scan::ScanGeometry {
            angle_min: 0.0,
            angle_increment: 0.01,
            min_range: 0.05,
            max_range: 10.0,
            sensor_pose: Pose2::IDENTITY,
        };
        let d = libm::hypotf(at[0], at[1]);
        let aim = Pose2::new(0.0, 0.0, libm::atan2f(at[1], at[0]));
        let one = LaserScan::<1>::new(
            crate::time::Timestamp(0),
            ray,
            &[BeamReading::Range(d)],
            None,
        )
        .unwrap();
        let params = crate::occupancy_grid::GridUpdateParams {
            hit: 18,
            miss: -8,
            min: -100,
            max: 100,
            max_usable_range: 10.0,
            no_return_free_range: 0.0,
        };
        let lut = ProbabilityLut::new();
        let mut probs = [1.0f32];
        {
            let reader = GridReader::new(&layout, &arena, &table, &lut);
            assert_eq!(suppress_static(&set, &reader, &pose, 90, &mut probs), 0);
            assert_eq!(probs[0], 1.0);
        }
        for _ in 0..8 {
            crate::occupancy_grid::integrate_scan(
                &layout, &mut arena, &mut table, &aim, &one, &params,
            )
            .unwrap();
        }
        let reader = GridReader::new(&layout, &arena, &table, &lut);
        assert_eq!(suppress_static(&set, &reader, &pose, 90, &mut probs), 1);
        assert_eq!(probs[0], 0.0);
    }

    proptest! {
        #[test]
        fn clusters_partition_hits_and_weights_stay_in_range(
            mut r in proptest::collection::vec(reading(), 0..=200),
            pad in proptest::collection::vec(reading(), 200),
            full in any::<bool>(),
            pose in (-1.0f32..1.0, -1.0f32..1.0, -3.0f32..3.0),
            params in params(),
            probs in proptest::collection::vec(proptest::num::f32::ANY, 0..=MAX_CLUSTERS),
        ) {
            let g = ScanGeometry {
                angle_increment: if full { 2.0 * PI / 200.0 } else { PI / 360.0 },
                sensor_pose: Pose2::new(pose.0, pose.1, pose.2),
                ..half_circle()
            };
            // A full-circle geometry wraps only with all 200 beams: fill them.
            if full {
                let missing = 200 - r.len();
                r.extend_from_slice(&pad[..missing]);
            }
            let s = LaserScan::<200>::new(Timestamp(0), g, &r, None).unwrap();
            let n = s.len();
            let wraps = n >= 2 && is_full_circle(&g, n);
            prop_assert_eq!(wraps, full);
            let mut set = ClusterSet::new();
            cluster_scan(&s, &params, &mut set);
            prop_assert!(set.is_valid());
            let mut owner = [usize::MAX; 200];
            let max = usize::from(params.max_points).min(MAX_CLUSTER_POINTS);
            for (ci, c) in set.as_slice().iter().enumerate() {
                prop_assert!(params.is_valid());
                let len = usize::from(c.len);
                prop_assert!(len >= usize::from(params.min_points) && len <= max);
                prop_assert!(c.features.iter().all(|f| f.is_finite()));
                prop_assert!(c.centroid.iter().all(|f| f.is_finite()));
                let m: Vec<usize> = members(c, n).collect();
                for &i in &m {
                    prop_assert!(s.hit_point(i).is_some());
                    prop_assert_eq!(owner[i], usize::MAX, "beam {} in two clusters", i);
                    owner[i] = ci;
                }
                for w in m.windows(2) {
                    let (a, b) = (s.hit_point(w[0]).unwrap(), s.hit_point(w[1]).unwrap());
                    prop_assert!(dist(a, b) <= params.max_gap_m);
                    // Only a full circle joins the last beam to the first.
                    prop_assert!(w[1] == w[0] + 1 || (wraps && w[0] == n - 1 && w[1] == 0));
                }
                // Maximal: the beam before the first is not linked to it.
                if len < n {
                    let first = usize::from(c.first);
                    let before = if first > 0 { Some(first - 1) } else if wraps { Some(n - 1) } else { None };
                    if let Some(b) = before
                        && let (Some(p), Some(q)) = (s.hit_point(b), s.hit_point(first))
                    {
                        prop_assert!(dist(p, q) > params.max_gap_m);
                    }
                }
            }
            let mut w = [f32::NAN; 200];
            let stats = beam_weights(&s, &set, &probs, &mut w);
            prop_assert!(w[..n].iter().all(|x| (0.0..=1.0).contains(x)));
            if set.overflow_clusters == 0 {
                for (&o, &wi) in owner.iter().zip(&w).take(n) {
                    if o == usize::MAX {
                        prop_assert_eq!(wi, 1.0);
                    }
                }
            }
            prop_assert!(stats.unclassified_beams <= stats.clustered_beams);
            prop_assert!(stats.clustered_beams as usize <= n);
            let mut people = [Person::default(); MAX_PEOPLE];
            let k = pair_legs(&set, &probs, 0.5, 0.6, &mut people);
            prop_assert!(k <= MAX_PEOPLE);
            prop_assert!(people[..k].iter().all(Person::is_valid));
        }

        #[test]
        fn leg_probability_is_a_probability(
            x in proptest::array::uniform13(prop_oneof![
                proptest::num::f32::ANY,
                Just(f32::NAN),
                Just(f32::INFINITY),
                Just(f32::NEG_INFINITY),
            ]),
        ) {
            let (nodes, roots) = two_trees();
            let f = Forest::new(&nodes, &roots).unwrap();
            let p = f.leg_probability(&x);
            prop_assert!((0.0..=1.0).contains(&p));
        }

        #[test]
        fn any_accepted_forest_gives_probabilities(
            raw in proptest::collection::vec(
                (0u8..16, proptest::num::f32::ANY, 0u16..24, 0u16..24, proptest::num::f32::ANY),
                1..24,
            ),
            leaves in proptest::collection::vec(any::<bool>(), 24),
            roots in proptest::collection::vec(0u16..24, 0..4),
            x in proptest::array::uniform13(proptest::num::f32::ANY),
        ) {
            let nodes: Vec<ForestNode> = raw
                .iter()
                .zip(&leaves)
                .map(|(&(feature, threshold, left, right, value), &l)| ForestNode {
                    feature: if l { LEAF } else { feature },
                    threshold,
                    left,
                    right,
                    value,
                })
                .collect();
            if let Ok(f) = Forest::new(&nodes, &roots) {
                prop_assert!(f.is_valid());
                prop_assert!((0.0..=1.0).contains(&f.leg_probability(&x)));
            }
        }
    }
}
