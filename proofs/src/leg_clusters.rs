//! Harnesses for `contextslam_core::leg_detector::cluster_scan`: the clusters partition the
//! scan's linked runs of hits as documented — maximal runs, the size and range rules, the
//! join across the seam of a full circle, scan order, and the capacity overflow accounting —
//! checked against an independent model of those rules ([`expected_clusters`]).

use crate::cover;
use crate::shim::{any, any_f32_in, any_in, any_of};
use contextslam_core::geometry::Pose2;
use contextslam_core::laser_scan::{BeamReading, LaserScan, ScanGeometry};
use contextslam_core::leg_detector::{
    ClusterParams, ClusterSet, MAX_CLUSTER_POINTS, MAX_CLUSTERS, cluster_scan,
};
use contextslam_core::time::Timestamp;

/// Beams of the exhaustive scans (at most).
pub const GRID_BEAMS: usize = 7;
/// Most beams of the sampled scans (also the size of the model's buffers).
pub const SAMPLED_BEAMS: usize = if cfg!(kani) { GRID_BEAMS } else { 200 };
const _: () = assert!(GRID_BEAMS <= SAMPLED_BEAMS);
/// Most runs the model keeps: one per beam (neighbouring hits too far apart are two runs).
const MAX_RUNS: usize = SAMPLED_BEAMS;

/// One candidate cluster of the model.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Run {
    /// First beam.
    pub first: usize,
    /// Beams.
    pub len: usize,
    /// Centroid of the endpoints (`Cluster::centroid`: "Centroid of the endpoints"), summed in
    /// run order: the same order keeps the range test's rounding the same.
    pub centroid: [f32; 2],
}

/// The candidates in the documented order, and their count.
pub struct Expected {
    /// Candidates (the first `count`).
    pub runs: [Run; MAX_RUNS],
    /// How many.
    pub count: usize,
}

/// `|len · angle_increment| ≥ 2π − |angle_increment|/2`, the doc's full-circle test.
fn full_circle(g: &ScanGeometry, n: usize) -> bool {
    let inc = libm::fabsf(g.angle_increment);
    inc > 0.0 && n as f32 * inc >= core::f32::consts::TAU - 0.5 * inc
}

/// The model, from the doc of `cluster_scan`: "A cluster is a maximal run of consecutive hit
/// beams whose consecutive endpoints are at most `max_gap_m` apart, with `min_points ..=
/// max_points` beams and its centroid within `max_range_m` of the sensor (`max_points` clamped
/// to `MAX_CLUSTER_POINTS`); no-return and invalid beams end a run. In a full-circle scan
/// (`|len · angle_increment| ≥ 2π − |angle_increment|/2`) the run ending at the last beam and
/// the run starting at beam 0 join when their endpoints are within the gap." — in the order of
/// `ClusterSet` as `walk_candidates` states it: "in the order of its lowest-numbered beam (the
/// order of `ClusterSet`): the walk starts at beam 0, except in a full-circle scan whose last
/// beam is linked to beam 0, where it starts at the first beam of the run through the seam (the
/// run that holds beam 0), so that no run is split"; for scans of at least 2 beams (`n ≥ 2`
/// for the join).
pub fn expected_clusters<const N: usize>(scan: &LaserScan<N>, p: &ClusterParams) -> Expected {
    let mut e = Expected {
        runs: [Run::default(); MAX_RUNS],
        count: 0,
    };
    let n = scan.len();
    assert!(n <= SAMPLED_BEAMS);
    let linked = |i: usize, j: usize| match (scan.hit_point(i), scan.hit_point(j)) {
        (Some(a), Some(b)) => libm::hypotf(b[0] - a[0], b[1] - a[1]) <= p.max_gap_m,
        _ => false,
    };
    // Linear runs of hits 0..n.
    let mut runs = [(0usize, 0usize); MAX_RUNS];
    let mut k = 0;
    let mut i = 0;
    while i < n {
        if scan.hit_point(i).is_none() {
            i += 1;
            continue;
        }
        let first = i;
        while i + 1 < n && linked(i, i + 1) {
            i += 1;
        }
        runs[k] = (first, i + 1 - first);
        k += 1;
        i += 1;
    }
    let wrap = n >= 2 && full_circle(scan.geometry(), n);
    // The seam: the last run ends at n − 1, the first starts at 0, and they link.
    let join =
        wrap && k >= 1 && runs[0].0 == 0 && runs[k - 1].0 + runs[k - 1].1 == n && linked(n - 1, 0);
    // In walk order: the joined run first (from the last run's start), then the others.
    let mut order = [(0usize, 0usize); MAX_RUNS];
    let mut m = 0;
    if join && k == 1 {
        // Every beam linked to the next, the last to the first: one run of the whole ring.
        order[0] = (0, n);
        m = 1;
    } else if join {
        order[0] = (runs[k - 1].0, runs[k - 1].1 + runs[0].1);
        m = 1;
        for r in &runs[1..k - 1] {
            order[m] = *r;
            m += 1;
        }
    } else {
        for r in &runs[..k] {
            order[m] = *r;
            m += 1;
        }
    }
    let max_points = usize::from(p.max_points).min(MAX_CLUSTER_POINTS);
    let origin = scan.origin();
    for &(first, len) in &order[..m] {
        if len < usize::from(p.min_points) || len > max_points {
            continue;
        }
        let (mut sx, mut sy) = (0.0f32, 0.0f32);
        for j in 0..len {
            let q = scan.hit_point((first + j) % n);
            assert!(q.is_some());
            let q = q.unwrap_or([0.0; 2]);
            sx += q[0];
            sy += q[1];
        }
        let c = [sx / len as f32, sy / len as f32];
        if libm::hypotf(c[0] - origin[0], c[1] - origin[1]) <= p.max_range_m {
            e.runs[e.count] = Run {
                first,
                len,
                centroid: c,
            };
            e.count += 1;
        }
    }
    e
}

/// What a check saw, for cover points.
#[derive(Clone, Copy, Debug, Default)]
pub struct ClusterTrace {
    /// Clusters stored.
    pub clusters: usize,
    /// Candidates that did not fit.
    pub overflow: u32,
    /// A cluster ran across the seam of a full circle.
    pub wrapped: bool,
    /// A run was too short or too long, or too far.
    pub rejected_runs: bool,
}

/// Clusters `scan` and asserts the invariant of `ClusterSet` —
/// "`count ≤ MAX_CLUSTERS`; the stored clusters are `Cluster::is_valid`, have
/// `min_points ≤ len ≤ max_points` of the (valid) parameters they were built with, start within
/// the scan and share no beam; `overflow_clusters > 0` only when the set is full, and
/// `overflow_beams` is 0 exactly when `overflow_clusters` is. Checked by
/// `ClusterSet::is_valid`." — and the contract of `cluster_scan`: the stored
/// clusters are the first `MAX_CLUSTERS` candidates of [`expected_clusters`] (first beam,
/// length and centroid), every member a hit, and "the rest counted in `overflow_*`":
/// `overflow_clusters` the candidates past the capacity and `overflow_beams` their beams.
/// "Invalid parameters give an empty set."
pub fn check_clusters<const N: usize>(scan: &LaserScan<N>, p: &ClusterParams) -> ClusterTrace {
    let mut set = ClusterSet::new();
    cluster_scan(scan, p, &mut set);
    assert!(set.is_valid(), "cluster set invalid: {set:?}");
    let mut t = ClusterTrace::default();
    if !p.is_valid() {
        assert!(set.is_empty() && set.overflow_clusters == 0 && set.overflow_beams == 0);
        return t;
    }
    let e = expected_clusters(scan, p);
    let stored = set.as_slice();
    assert!(stored.len() <= MAX_CLUSTERS);
    assert_eq!(stored.len(), e.count.min(MAX_CLUSTERS), "clusters stored");
    let n = scan.len();
    let mut owner = [usize::MAX; SAMPLED_BEAMS];
    for (ci, (c, r)) in stored.iter().zip(&e.runs[..e.count]).enumerate() {
        assert!(c.is_valid());
        assert_eq!(
            (usize::from(c.first), usize::from(c.len)),
            (r.first, r.len),
            "cluster {ci}"
        );
        assert_eq!(c.centroid, r.centroid, "centroid of cluster {ci}");
        for j in 0..r.len {
            let b = (r.first + j) % n;
            assert!(
                scan.hit_point(b).is_some(),
                "beam {b} of cluster {ci} is no hit"
            );
            assert_eq!(owner[b], usize::MAX, "beam {b} in two clusters");
            owner[b] = ci;
        }
        t.wrapped |= r.first + r.len > n;
    }
    let over = e.count.saturating_sub(MAX_CLUSTERS);
    assert_eq!(
        set.overflow_clusters as usize, over,
        "overflowed candidates"
    );
    let mut over_beams = 0;
    for r in e.runs.iter().take(e.count).skip(MAX_CLUSTERS) {
        over_beams += r.len;
    }
    assert_eq!(set.overflow_beams as usize, over_beams, "overflowed beams");
    t.clusters = stored.len();
    t.overflow = set.overflow_clusters;
    // Runs of hits that are not candidates (size or range): any hit owned by no candidate.
    let mut candidate_beams = 0;
    for r in &e.runs[..e.count] {
        candidate_beams += r.len;
    }
    t.rejected_runs = candidate_beams < scan.counts().hits as usize;
    t
}

/// A scan of `readings` with geometry `g`.
fn scan_of<const N: usize>(g: ScanGeometry, readings: &[BeamReading]) -> LaserScan<N> {
    match LaserScan::<N>::new(Timestamp(0), g, readings, None) {
        Ok(s) => s,
        Err(e) => panic!("the harness's scan is refused: {e:?}"),
    }
}

/// The exhaustive geometries: a narrow fan (0.01 rad steps), never a full circle; seven beams
/// 2π/7 apart, a full circle at seven beams, the sensor off the base centre and turned.
pub fn grid_geometry(full: bool) -> ScanGeometry {
    if full {
        ScanGeometry {
            angle_min: 0.0,
            angle_increment: core::f32::consts::TAU / GRID_BEAMS as f32,
            min_range: 0.01,
            max_range: 10.0,
            sensor_pose: Pose2::new(0.05, -0.02, 0.3),
        }
    } else {
        ScanGeometry {
            angle_min: -0.03,
            angle_increment: 0.01,
            min_range: 0.01,
            max_range: 10.0,
            sensor_pose: Pose2::IDENTITY,
        }
    }
}

/// Readings of the exhaustive harness, per geometry: NaN (invalid), no return, and three
/// ranges of which the first two link to each other and to themselves and the third to
/// neither of them — and to itself only in the fan (fan: 1.0, 1.05, 3.0 m, neighbours 1–3 cm
/// apart; circle: 0.05, 0.1, 0.5 m, chords of about the range).
pub fn grid_readings(full: bool) -> [BeamReading; 5] {
    let r = if full {
        [0.05, 0.1, 0.5]
    } else {
        [1.0, 1.05, 3.0]
    };
    [
        BeamReading::Range(f32::NAN),
        BeamReading::NoReturn,
        BeamReading::Range(r[0]),
        BeamReading::Range(r[1]),
        BeamReading::Range(r[2]),
    ]
}

/// Parameters of the exhaustive harness: the paper's (3–40 beams), single beams allowed with
/// a tight range (fan: a run of 1.05 m beams is too far), and pairs only.
pub fn grid_params(full: bool) -> [ClusterParams; 3] {
    [
        ClusterParams::default(),
        ClusterParams {
            max_gap_m: 0.13,
            min_points: 1,
            max_points: 64,
            max_range_m: if full { 0.3 } else { 1.02 },
        },
        ClusterParams {
            max_gap_m: 0.13,
            min_points: 2,
            max_points: 2,
            max_range_m: 12.0,
        },
    ]
}

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 65: the checker skips
/// past the `MAX_CLUSTERS` = 64 stored candidates).
///
/// Invariant, from `ClusterSet`: "the stored clusters are `Cluster::is_valid`, have
/// `min_points ≤ len ≤ max_points` of the (valid) parameters they were built with, start within
/// the scan and share no beam; `overflow_clusters > 0` only when the set is full, and
/// `overflow_beams` is 0 exactly when `overflow_clusters` is." — and `cluster_scan`'s rules (all
/// of [`check_clusters`]).
///
/// Domain: 2 geometries ([`grid_geometry`]) × 3 parameter sets ([`grid_params`]) × every scan
/// of 0 … 7 beams, each beam one of the 5 readings of [`grid_readings`]: 6 · (1 + 5 + … + 5⁷) =
/// 585 936 scans. (7 beams cannot overflow 64 clusters: the overflow is the sampled harness's.)
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(65))]
pub fn verify_leg_clusters_partition() {
    let full: bool = any();
    let g = grid_geometry(full);
    let params = any_of(&grid_params(full));
    let readings_set = grid_readings(full);
    let n: usize = any_in(0..=GRID_BEAMS);
    let mut r = [BeamReading::NoReturn; GRID_BEAMS];
    for v in r.iter_mut().take(n) {
        *v = any_of(&readings_set);
    }
    let scan = scan_of::<GRID_BEAMS>(g, &r[..n]);
    let t = check_clusters(&scan, &params);
    cover!(t.wrapped, "a cluster across the seam of the circle");
    cover!(t.clusters >= 2, "two clusters in one scan");
    cover!(
        t.rejected_runs && t.clusters > 0,
        "a rejected run beside a cluster"
    );
    cover!(
        full && n == GRID_BEAMS && t.clusters == 1 && scan.counts().hits as usize == n,
        "the whole ring one cluster"
    );
}

/// **Sampled** (a test, not a proof); Kani: 7 symbolic beams (unwind 65).
///
/// Invariant: as [`verify_leg_clusters_partition`] (all of [`check_clusters`]), and invalid
/// parameters give an empty set.
///
/// Domain: scans of 0 … 200 beams over a fan or a full circle (with or without the seam
/// beam), the sensor anywhere near the base; beams from a palette of ranges that link, gaps
/// of no return or invalid readings, any `f32` ranges, or alternating hits and gaps (up to 100
/// one-beam clusters: the capacity of 64 overflows); parameters valid (gap 0.01–1 m, 1–5 to
/// 1–70 beams, range 0.5–15 m) or, a tenth of the time, any.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(65))]
pub fn verify_leg_clusters_sampled() {
    let n: usize = any_in(0..=SAMPLED_BEAMS);
    let full: bool = any();
    let inc = if full {
        // A full circle of n beams, or one beam short of it (no join).
        let k = if any() { n.max(1) } else { n + 1 };
        core::f32::consts::TAU / k as f32
    } else {
        any_f32_in(0.001, 0.03)
    };
    let g = ScanGeometry {
        angle_min: any_f32_in(-3.2, 3.2),
        angle_increment: if any() { inc } else { -inc },
        min_range: 0.01,
        max_range: 20.0,
        sensor_pose: Pose2::new(
            any_f32_in(-0.2, 0.2),
            any_f32_in(-0.2, 0.2),
            any_f32_in(-3.2, 3.2),
        ),
    };
    let mode = any_in(0u8..=3);
    let palette = [
        any_f32_in(0.05, 3.0),
        any_f32_in(0.05, 3.0),
        any_f32_in(0.05, 3.0),
    ];
    let mut r = [BeamReading::NoReturn; SAMPLED_BEAMS];
    for (i, v) in r.iter_mut().enumerate().take(n) {
        *v = match mode {
            // Alternating hits and gaps: many short clusters.
            0 => {
                if i % 2 == 0 {
                    BeamReading::Range(palette[0])
                } else {
                    BeamReading::NoReturn
                }
            }
            // Any f32 range.
            1 if any_in(0u8..=2) == 0 => BeamReading::Range(any()),
            // The palette with some jitter, and gaps.
            _ => match any_in(0u8..=9) {
                0 => BeamReading::NoReturn,
                1 => BeamReading::Range(f32::NAN),
                k => BeamReading::Range(palette[usize::from(k % 3)] + any_f32_in(-0.02, 0.02)),
            },
        };
    }
    let params = if any_in(0u8..=9) == 0 {
        ClusterParams {
            max_gap_m: any(),
            min_points: any(),
            max_points: any(),
            max_range_m: any(),
        }
    } else {
        let min_points = if mode == 0 { 1 } else { any_in(1..=5) };
        ClusterParams {
            max_gap_m: any_f32_in(0.01, 1.0),
            min_points,
            max_points: any_in(min_points..=70),
            max_range_m: any_f32_in(0.5, 15.0),
        }
    };
    let scan = scan_of::<SAMPLED_BEAMS>(g, &r[..n]);
    let t = check_clusters(&scan, &params);
    cover!(t.overflow > 0, "more candidates than the capacity");
    cover!(t.wrapped, "a cluster across the seam");
    cover!(!params.is_valid(), "invalid parameters");
    cover!(
        t.clusters >= 10 && t.overflow == 0,
        "many clusters within the capacity"
    );
}

#[cfg(all(test, not(kani)))]
mod tests {
    use super::*;
    use crate::shim::driver;

    /// The grid's readings link as their doc says, in both geometries.
    #[test]
    fn grid_readings_link_as_described() {
        for full in [false, true] {
            let g = grid_geometry(full);
            let rs = grid_readings(full);
            let gap = ClusterParams::default().max_gap_m;
            let pair = |a: usize, b: usize| {
                let s = scan_of::<2>(g, &[rs[a], rs[b]]);
                let (p, q) = (s.hit_point(0).unwrap(), s.hit_point(1).unwrap());
                libm::hypotf(p[0] - q[0], p[1] - q[1]) <= gap
            };
            assert!(pair(2, 2) && pair(2, 3) && pair(3, 3) && pair(3, 2));
            assert!(!pair(2, 4) && !pair(4, 3) && !pair(3, 4));
            assert_eq!(pair(4, 4), !full);
        }
        assert!(!full_circle(&grid_geometry(true), GRID_BEAMS - 1));
        assert!(full_circle(&grid_geometry(true), GRID_BEAMS));
    }

    /// The model on hand-made scans: the seam join and the overflow count.
    #[test]
    fn model_joins_the_seam_and_counts() {
        let g = grid_geometry(true);
        let rs = grid_readings(true);
        // hit hit gap hit hit hit hit: the last four and the first two are one run of 6 from 3.
        let s = scan_of::<7>(g, &[rs[2], rs[2], rs[1], rs[3], rs[2], rs[3], rs[2]]);
        let p = ClusterParams {
            min_points: 1,
            ..ClusterParams::default()
        };
        let e = expected_clusters(&s, &p);
        assert_eq!(e.count, 1);
        assert_eq!((e.runs[0].first, e.runs[0].len), (3, 6));
    }

    #[test]
    fn verify_leg_clusters_partition() {
        let r = driver::exhaustive(
            "verify_leg_clusters_partition",
            4,
            super::verify_leg_clusters_partition,
        );
        assert_eq!(r.cases, 6 * (1 + 5 + 25 + 125 + 625 + 3125 + 15625 + 78125));
    }

    #[test]
    fn verify_leg_clusters_sampled() {
        driver::sampled(
            "verify_leg_clusters_sampled",
            50_000,
            4,
            super::verify_leg_clusters_sampled,
        );
    }
}
