//! The laser scan `z_t` of Algorithm 1: validated beams, each with a weight in [0, 1].
//!
//! The weight is the Obstacle Detection output of §3.3 (1 − the confidence that the beam hit a
//! person's leg); until the leg detector exists every beam has weight 1. The grid update
//! (`integrateScan`) and the scan matcher (Eq. 8) both scale each beam's contribution by it.

use crate::geometry::Pose2;
use crate::time::Timestamp;

/// One reading as the sensor reported it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BeamReading {
    /// A measured range in metres (may be NaN, infinite or negative: then it is invalid).
    Range(f32),
    /// The sensor saw nothing along this beam ("no return", max-range code).
    NoReturn,
}

/// What a beam may be used for, decided once when the scan is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BeamClass {
    /// A finite range in `[min_range, max_range]`: an obstacle was hit at `range`.
    Hit,
    /// The sensor reported no return: the beam saw free space up to some distance.
    NoReturn,
    /// NaN, infinite, negative, below `min_range` or beyond `max_range`, or a beam whose
    /// bearing or endpoint is not finite (a huge increment, a sensor far out): never used.
    #[default]
    Invalid,
}

/// The scan's fixed geometry, in the robot's base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScanGeometry {
    /// Bearing of beam 0 in the sensor frame (rad).
    pub angle_min: f32,
    /// Bearing step between consecutive beams (rad).
    pub angle_increment: f32,
    /// Readings below this are invalid (m).
    pub min_range: f32,
    /// Readings beyond this are invalid (m).
    pub max_range: f32,
    /// Pose of the sensor in the robot's base frame.
    pub sensor_pose: Pose2,
}

impl ScanGeometry {
    /// True when every field is finite, `0 ≤ min_range < max_range` and the sensor pose is valid.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.angle_min.is_finite()
            && self.angle_increment.is_finite()
            && self.min_range.is_finite()
            && self.max_range.is_finite()
            && self.min_range >= 0.0
            && self.max_range > self.min_range
            && self.sensor_pose.is_valid()
    }
}

/// Counts of the beam classes of one scan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BeamCounts {
    /// Beams classed [`BeamClass::Hit`].
    pub hits: u32,
    /// Beams classed [`BeamClass::NoReturn`].
    pub no_return: u32,
    /// Beams classed [`BeamClass::Invalid`].
    pub invalid: u32,
    /// Weights given as NaN or outside [0, 1], clamped (NaN to 0).
    pub weights_clamped: u32,
}

/// Error building a scan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScanError {
    /// More readings than the scan's capacity `N`.
    TooManyBeams {
        /// Readings given.
        given: usize,
        /// Capacity.
        capacity: usize,
    },
    /// The geometry is not [`ScanGeometry::is_valid`].
    InvalidGeometry,
    /// The weights slice has a different length from the readings.
    WeightCountMismatch,
}

/// A validated laser scan of at most `N` beams.
///
/// Invariant: `len ≤ N`; for every beam `i < len`, `weight[i]` is in [0, 1]; a beam classed
/// [`BeamClass::Hit`] has a finite range in `[min_range, max_range]` and finite robot-frame
/// endpoint; a beam classed [`BeamClass::NoReturn`] has a finite direction; the counts add up
/// to `len`. Checked by [`LaserScan::is_valid`].
#[derive(Clone, Debug)]
pub struct LaserScan<const N: usize> {
    stamp: Timestamp,
    geometry: ScanGeometry,
    len: usize,
    class: [BeamClass; N],
    range: [f32; N],
    weight: [f32; N],
    /// Unit direction of each beam in the robot frame.
    dir: [[f32; 2]; N],
    counts: BeamCounts,
}

/// Clamps a weight to [0, 1]; NaN becomes 0. Returns the weight and whether it changed.
fn sanitize_weight(w: f32) -> (f32, bool) {
    if w.is_nan() || w < 0.0 {
        (0.0, true)
    } else if w > 1.0 {
        (1.0, true)
    } else {
        (w, false)
    }
}

impl<const N: usize> LaserScan<N> {
    /// Builds and validates a scan. `weights`, when given, must have one entry per reading;
    /// otherwise every weight is 1.
    pub fn new(
        stamp: Timestamp,
        geometry: ScanGeometry,
        readings: &[BeamReading],
        weights: Option<&[f32]>,
    ) -> Result<Self, ScanError> {
        if readings.len() > N {
            return Err(ScanError::TooManyBeams {
                given: readings.len(),
                capacity: N,
            });
        }
        if !geometry.is_valid() {
            return Err(ScanError::InvalidGeometry);
        }
        if let Some(w) = weights
            && w.len() != readings.len()
        {
            return Err(ScanError::WeightCountMismatch);
        }
        let mut scan = LaserScan {
            stamp,
            geometry,
            len: readings.len(),
            class: [BeamClass::Invalid; N],
            range: [0.0; N],
            weight: [0.0; N],
            dir: [[0.0; 2]; N],
            counts: BeamCounts::default(),
        };
        let sensor_theta = geometry.sensor_pose.theta;
        for (i, reading) in readings.iter().enumerate() {
            // Bearing from the index, not a running sum, so no error accumulates.
            let bearing = geometry.angle_min + geometry.angle_increment * i as f32;
            let (s, c) = libm::sincosf(sensor_theta + bearing);
            // A finite geometry can still give a non-finite bearing (a huge increment times
            // the index) or endpoint (a sensor far out): such a beam has no direction or no
            // place, so it is invalid, whatever it reads.
            let finite_dir = s.is_finite() && c.is_finite();
            let (ox, oy) = (geometry.sensor_pose.x, geometry.sensor_pose.y);
            let (class, range) = match *reading {
                BeamReading::NoReturn if finite_dir => (BeamClass::NoReturn, geometry.max_range),
                BeamReading::Range(r)
                    if finite_dir
                        && r.is_finite()
                        && r >= geometry.min_range
                        && r <= geometry.max_range
                        && (ox + r * c).is_finite()
                        && (oy + r * s).is_finite() =>
                {
                    (BeamClass::Hit, r)
                }
                _ => (BeamClass::Invalid, 0.0),
            };
            let w_in = weights.and_then(|w| w.get(i)).copied().unwrap_or(1.0);
            let (w, clamped) = sanitize_weight(w_in);
            match class {
                BeamClass::Hit => scan.counts.hits = scan.counts.hits.saturating_add(1),
                BeamClass::NoReturn => {
                    scan.counts.no_return = scan.counts.no_return.saturating_add(1)
                }
                BeamClass::Invalid => scan.counts.invalid = scan.counts.invalid.saturating_add(1),
            }
            if clamped {
                scan.counts.weights_clamped = scan.counts.weights_clamped.saturating_add(1);
            }
            if let (Some(cl), Some(rg), Some(wt), Some(d)) = (
                scan.class.get_mut(i),
                scan.range.get_mut(i),
                scan.weight.get_mut(i),
                scan.dir.get_mut(i),
            ) {
                *cl = class;
                *rg = range;
                *wt = w;
                *d = [c, s];
            }
        }
        Ok(scan)
    }

    /// Replaces the per-beam weights (the leg detector's output). Values are clamped to
    /// [0, 1] (NaN to 0) and counted in [`BeamCounts::weights_clamped`].
    pub fn set_weights(&mut self, weights: &[f32]) -> Result<(), ScanError> {
        if weights.len() != self.len {
            return Err(ScanError::WeightCountMismatch);
        }
        for (dst, &w) in self.weight.iter_mut().zip(weights) {
            let (v, clamped) = sanitize_weight(w);
            *dst = v;
            if clamped {
                self.counts.weights_clamped = self.counts.weights_clamped.saturating_add(1);
            }
        }
        Ok(())
    }

    /// Capture time of the scan.
    #[must_use]
    pub fn stamp(&self) -> Timestamp {
        self.stamp
    }

    /// Geometry the scan was built with.
    #[must_use]
    pub fn geometry(&self) -> &ScanGeometry {
        &self.geometry
    }

    /// Number of beams.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the scan has no beams.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Beam class counts.
    #[must_use]
    pub fn counts(&self) -> BeamCounts {
        self.counts
    }

    /// Beam `i`: class, range (m; `max_range` for no-return, 0 for invalid), weight, unit
    /// direction in the robot frame. `None` past the end.
    #[must_use]
    pub fn beam(&self, i: usize) -> Option<Beam> {
        if i >= self.len {
            return None;
        }
        Some(Beam {
            class: *self.class.get(i)?,
            range: *self.range.get(i)?,
            weight: *self.weight.get(i)?,
            dir: *self.dir.get(i)?,
        })
    }

    /// Iterates over the beams in order.
    pub fn beams(&self) -> impl Iterator<Item = Beam> + '_ {
        (0..self.len).filter_map(|i| self.beam(i))
    }

    /// Robot-frame endpoint of beam `i` when it is a hit.
    #[must_use]
    pub fn hit_point(&self, i: usize) -> Option<[f32; 2]> {
        let b = self.beam(i)?;
        if b.class != BeamClass::Hit {
            return None;
        }
        let o = self.origin();
        Some([o[0] + b.range * b.dir[0], o[1] + b.range * b.dir[1]])
    }

    /// True when hit `i` struck its surface at grazing incidence: on both sides, the next
    /// beam's endpoint lies more than `min_gap` (m) away, in a direction within
    /// `π/2 − max_incidence` of the beam's own (the surface runs nearly along the beam). The
    /// endpoints of such beams are spread far apart along the surface, so the map they build
    /// is a dotted line of hits with unknown gaps between; matching them rewards the pose that
    /// puts the new endpoints back on the old dots — the pose that has not moved. LOAM (Zhang
    /// and Singh, 2014) excludes such points for the same reason. A beam at an edge (one
    /// neighbour on the same surface, the other far behind) is not grazing; a hit without hit
    /// neighbours on both sides is not either.
    #[must_use]
    pub fn is_grazing(&self, i: usize, min_gap: f32, max_incidence: f32) -> bool {
        let (Some(p), Some(b)) = (self.hit_point(i), self.beam(i)) else {
            return false;
        };
        // π/2 (or more, or NaN) asks for nothing to be grazing.
        if max_incidence.is_nan() || max_incidence >= core::f32::consts::FRAC_PI_2 {
            return false;
        }
        let limit = libm::sinf(max_incidence);
        let side = |j: Option<usize>| {
            let Some(q) = j.and_then(|j| self.hit_point(j)) else {
                return false;
            };
            let t = [q[0] - p[0], q[1] - p[1]];
            let len = libm::hypotf(t[0], t[1]);
            // sin of the incidence angle (beam against the surface normal) = |cos(beam, tangent)|.
            len > min_gap && libm::fabsf(b.dir[0] * t[0] + b.dir[1] * t[1]) > limit * len
        };
        side(i.checked_sub(1)) && side(i.checked_add(1))
    }

    /// Sensor origin in the robot frame.
    #[must_use]
    pub fn origin(&self) -> [f32; 2] {
        [self.geometry.sensor_pose.x, self.geometry.sensor_pose.y]
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        if self.len > N || !self.geometry.is_valid() {
            return false;
        }
        let mut counts = BeamCounts::default();
        for b in self.beams() {
            if !(0.0..=1.0).contains(&b.weight) {
                return false;
            }
            match b.class {
                BeamClass::Hit => {
                    let o = self.origin();
                    let end = [o[0] + b.range * b.dir[0], o[1] + b.range * b.dir[1]];
                    if !(b.range.is_finite()
                        && b.range >= self.geometry.min_range
                        && b.range <= self.geometry.max_range
                        && end[0].is_finite()
                        && end[1].is_finite())
                    {
                        return false;
                    }
                    counts.hits = counts.hits.saturating_add(1);
                }
                BeamClass::NoReturn => {
                    if !(b.dir[0].is_finite() && b.dir[1].is_finite()) {
                        return false;
                    }
                    counts.no_return = counts.no_return.saturating_add(1);
                }
                BeamClass::Invalid => counts.invalid = counts.invalid.saturating_add(1),
            }
        }
        counts.hits == self.counts.hits
            && counts.no_return == self.counts.no_return
            && counts.invalid == self.counts.invalid
    }
}

/// One beam of a [`LaserScan`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Beam {
    /// How the beam may be used.
    pub class: BeamClass,
    /// Range in metres.
    pub range: f32,
    /// Weight in [0, 1].
    pub weight: f32,
    /// Unit direction in the robot frame.
    pub dir: [f32; 2],
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;

    fn geometry() -> ScanGeometry {
        ScanGeometry {
            angle_min: -core::f32::consts::FRAC_PI_2,
            angle_increment: core::f32::consts::PI / 180.0,
            min_range: 0.05,
            max_range: 30.0,
            sensor_pose: Pose2::IDENTITY,
        }
    }

    #[test]
    fn bad_readings_are_invalid_and_counted() {
        let r = [
            BeamReading::Range(f32::NAN),
            BeamReading::Range(f32::INFINITY),
            BeamReading::Range(-1.0),
            BeamReading::Range(31.0),
            BeamReading::Range(0.01),
            BeamReading::Range(5.0),
            BeamReading::NoReturn,
        ];
        let s = LaserScan::<8>::new(Timestamp(0), geometry(), &r, None).unwrap();
        assert_eq!(s.counts().invalid, 5);
        assert_eq!(s.counts().hits, 1);
        assert_eq!(s.counts().no_return, 1);
        assert!(s.is_valid());
        assert_eq!(s.beam(5).unwrap().class, BeamClass::Hit);
    }

    /// A finite geometry whose bearings overflow (the fuzzer's input through a CARMEN
    /// `ROBOTLASER1` line: increment 3e38) or a sensor so far out that an endpoint overflows:
    /// those beams are invalid and counted, so no consumer (the gate above all) meets a NaN.
    #[test]
    fn beams_without_a_finite_direction_or_endpoint_are_invalid() {
        let mut g = geometry();
        g.angle_min = 0.0;
        g.angle_increment = 3e38;
        let r = [
            BeamReading::Range(1.0),
            BeamReading::Range(1.1),
            BeamReading::Range(1.2),
            BeamReading::NoReturn,
        ];
        let s = LaserScan::<4>::new(Timestamp(0), g, &r, None).unwrap();
        assert!(s.is_valid());
        for i in 0..4 {
            if let Some(p) = s.hit_point(i) {
                assert!(p[0].is_finite() && p[1].is_finite(), "beam {i}: {p:?}");
            }
        }
        assert_eq!(
            s.counts().hits + s.counts().no_return + s.counts().invalid,
            4
        );
        assert!(s.counts().invalid >= 2, "{:?}", s.counts());
        let mut far = geometry();
        far.angle_min = 0.0;
        far.max_range = 3e38;
        far.sensor_pose = Pose2::new(2e38, 0.0, 0.0);
        let s = LaserScan::<4>::new(Timestamp(0), far, &[BeamReading::Range(2e38)], None).unwrap();
        assert!(s.is_valid());
        assert_eq!(s.counts().invalid, 1);
        assert_eq!(s.hit_point(0), None);
    }

    #[test]
    fn capacity_and_weight_errors() {
        let r = [BeamReading::Range(1.0); 3];
        assert!(matches!(
            LaserScan::<2>::new(Timestamp(0), geometry(), &r, None),
            Err(ScanError::TooManyBeams {
                given: 3,
                capacity: 2
            })
        ));
        assert_eq!(
            LaserScan::<4>::new(Timestamp(0), geometry(), &r, Some(&[1.0])).err(),
            Some(ScanError::WeightCountMismatch)
        );
        let mut g = geometry();
        g.max_range = f32::NAN;
        assert_eq!(
            LaserScan::<4>::new(Timestamp(0), g, &r, None).err(),
            Some(ScanError::InvalidGeometry)
        );
    }

    /// 181 beams over −90°…90° at 1° (beam 90 points along +x), ranges from `range_at(θ)`.
    fn scan_of(range_at: impl Fn(f32) -> Option<f32>) -> LaserScan<181> {
        let g = geometry();
        let r: std::vec::Vec<BeamReading> = (0..181)
            .map(|i| {
                let th = g.angle_min + i as f32 * g.angle_increment;
                range_at(th).map_or(BeamReading::NoReturn, BeamReading::Range)
            })
            .collect();
        LaserScan::new(Timestamp(0), g, &r, None).unwrap()
    }

    const MAX_INCIDENCE: f32 = 75.0 * core::f32::consts::PI / 180.0;

    #[test]
    fn grazing_hits_on_a_side_wall_are_found_and_steep_ones_kept() {
        // A corridor wall 1.2 m to the left, parallel to the beam at 0°: incidence 90° − θ.
        let s = scan_of(|th| (th > 0.0).then(|| 1.2 / libm::sinf(th)));
        for i in 94..180 {
            let th_deg = i as f32 - 90.0;
            let grazing = s.is_grazing(i, 0.1, MAX_INCIDENCE);
            if th_deg <= 13.0 {
                assert!(grazing, "beam at {th_deg}° (incidence {}°)", 90.0 - th_deg);
            } else if th_deg >= 17.0 {
                assert!(!grazing, "beam at {th_deg}° (incidence {}°)", 90.0 - th_deg);
            }
        }
    }

    #[test]
    fn a_far_wall_faced_squarely_is_not_grazing() {
        // A wall 20 m ahead: neighbours 35 cm apart, but across the beam.
        let s = scan_of(|th| (libm::fabsf(th) < 1.0).then(|| 20.0 / libm::cosf(th)));
        for i in 35..146 {
            assert!(!s.is_grazing(i, 0.1, MAX_INCIDENCE), "beam {i}");
        }
    }

    #[test]
    fn an_edge_in_front_of_a_far_wall_is_not_grazing() {
        // A box 1 m ahead covering −10°…10°, a wall at 10 m behind it.
        let s = scan_of(|th| Some(if libm::fabsf(th) <= 0.175 { 1.0 } else { 10.0 }));
        for i in 0..181 {
            let th = (i as f32 - 90.0).abs();
            if (9.0..=11.0).contains(&th) {
                assert!(!s.is_grazing(i, 0.1, MAX_INCIDENCE), "beam {i} at the edge");
            }
        }
    }

    proptest! {
        #[test]
        fn grazing_needs_a_hit_between_two_hits(
            raw in proptest::collection::vec(proptest::num::f32::ANY, 0..64),
            i in 0usize..70,
            gap in proptest::num::f32::ANY,
            inc in proptest::num::f32::ANY,
        ) {
            let readings: std::vec::Vec<BeamReading> = raw.iter().map(|&r| BeamReading::Range(r)).collect();
            let s = LaserScan::<64>::new(Timestamp(1), geometry(), &readings, None).unwrap();
            let hit = |j: Option<usize>| j.and_then(|j| s.beam(j)).is_some_and(|b| b.class == BeamClass::Hit);
            if s.is_grazing(i, gap, inc) {
                prop_assert!(hit(Some(i)) && hit(i.checked_sub(1)) && hit(i.checked_add(1)));
            }
        }

        #[test]
        fn any_readings_give_a_valid_scan(
            raw in proptest::collection::vec(proptest::num::f32::ANY, 0..64),
            w in proptest::collection::vec(proptest::num::f32::ANY, 64),
        ) {
            let readings: std::vec::Vec<BeamReading> = raw.iter().map(|&r| BeamReading::Range(r)).collect();
            let mut s = LaserScan::<64>::new(Timestamp(1), geometry(), &readings, Some(&w[..readings.len()])).unwrap();
            prop_assert!(s.is_valid());
            let c = s.counts();
            prop_assert_eq!((c.hits + c.no_return + c.invalid) as usize, readings.len());
            s.set_weights(&w[..readings.len()]).unwrap();
            prop_assert!(s.is_valid());
        }
    }
}
