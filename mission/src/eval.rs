//! The relative-pose error metric of Kümmerle et al. (2009), "On measuring the accuracy of
//! SLAM algorithms", Autonomous Robots 27(4).
//!
//! For each reference [`Relation`] between the poses at times `t1` and `t2`, the estimated
//! relative motion is `δ = x(t1)⁻¹ ⊕ x(t2)`; its translational error is the distance between
//! the translations of `δ` and of the reference `δ*`, and its rotational error the absolute
//! difference of their headings, wrapped to [0, π]. [`evaluate`] summarises these errors
//! over all relations whose two timestamps are in the trajectory.

use std::collections::HashMap;
use std::collections::hash_map::Entry;
use std::fmt;

use crate::pose2d::{Pose2d, normalize_angle};
use crate::relations::Relation;
use crate::timestamp::Timestamp;

/// Summary statistics of one kind of error.
///
/// Standard deviations are population standard deviations (dividing by `n`, not `n − 1`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ErrorStats {
    /// Mean of the absolute errors.
    pub mean: f64,
    /// Standard deviation of the absolute errors.
    pub std: f64,
    /// Mean of the squared errors.
    pub mean_squared: f64,
    /// Standard deviation of the squared errors.
    pub std_squared: f64,
    /// Largest absolute error.
    pub max: f64,
    /// Median absolute error (the mean of the two middle values for an even count). Not in
    /// Kümmerle's tables, but robust to the few long loop-closing relations that dominate
    /// the mean of a drifting trajectory.
    pub median: f64,
}

impl ErrorStats {
    /// Statistics of `errors` (absolute values), or `None` when there are none.
    fn of(mut errors: Vec<f64>) -> Option<ErrorStats> {
        if errors.is_empty() {
            return None;
        }
        let (mean, std) = mean_and_std(errors.iter().copied());
        let (mean_squared, std_squared) = mean_and_std(errors.iter().map(|e| e * e));
        errors.sort_by(f64::total_cmp);
        let n = errors.len();
        let median = if n % 2 == 1 {
            errors[n / 2]
        } else {
            f64::midpoint(errors[n / 2 - 1], errors[n / 2])
        };
        Some(ErrorStats {
            mean,
            std,
            mean_squared,
            std_squared,
            max: errors[n - 1],
            median,
        })
    }
}

/// Mean and population standard deviation (two passes, for accuracy).
fn mean_and_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count() as f64;
    let mean = values.clone().sum::<f64>() / n;
    let variance = values.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, variance.sqrt())
}

/// The result of [`evaluate`]: counts and error statistics.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// Number of relations given.
    pub relations: usize,
    /// Relations whose two timestamps were both found in the trajectory.
    pub matched: usize,
    /// Relations with at least one timestamp not in the trajectory; they are left out of the
    /// statistics.
    pub unmatched: usize,
    /// Number of poses in the trajectory.
    pub trajectory_poses: usize,
    /// Trajectory poses whose timestamp had already appeared (the first one is used).
    pub duplicate_timestamps: usize,
    /// Translational errors, metres (squared: m²). `None` when no relation matched.
    pub translational: Option<ErrorStats>,
    /// Rotational errors, degrees (squared: deg²). `None` when no relation matched.
    pub rotational: Option<ErrorStats>,
}

/// Evaluates `trajectory` against the reference `relations` (see the [module docs](self)).
///
/// Timestamps are matched exactly. If a timestamp appears more than once in the trajectory,
/// its first pose is used and the others are counted in
/// [`duplicate_timestamps`](EvalReport::duplicate_timestamps).
#[must_use]
pub fn evaluate(trajectory: &[(Timestamp, Pose2d)], relations: &[Relation]) -> EvalReport {
    let mut poses: HashMap<i64, Pose2d> = HashMap::with_capacity(trajectory.len());
    let mut duplicate_timestamps = 0;
    for (t, pose) in trajectory {
        match poses.entry(t.0) {
            Entry::Vacant(slot) => {
                slot.insert(*pose);
            }
            Entry::Occupied(_) => duplicate_timestamps += 1,
        }
    }

    let mut translational = Vec::with_capacity(relations.len());
    let mut rotational = Vec::with_capacity(relations.len());
    for relation in relations {
        let (Some(a), Some(b)) = (poses.get(&relation.t1.0), poses.get(&relation.t2.0)) else {
            continue;
        };
        let delta = a.between(b);
        let reference = &relation.delta;
        translational.push((delta.x - reference.x).hypot(delta.y - reference.y));
        rotational.push(
            normalize_angle(delta.theta - reference.theta)
                .abs()
                .to_degrees(),
        );
    }

    let matched = translational.len();
    EvalReport {
        relations: relations.len(),
        matched,
        unmatched: relations.len() - matched,
        trajectory_poses: trajectory.len(),
        duplicate_timestamps,
        translational: ErrorStats::of(translational),
        rotational: ErrorStats::of(rotational),
    }
}

impl fmt::Display for EvalReport {
    /// Three lines, laid out like the tables of Kümmerle et al.:
    ///
    /// ```text
    /// relations: 2984 total, 2984 matched, 0 unmatched (trajectory: 13631 poses, 0 duplicate timestamps)
    /// translational error: 0.0405 ± 0.0350 m (squared 0.0029 ± 0.0061 m²), max 0.31 m, median 0.0301 m
    /// rotational error: 1.2345 ± 1.1000 deg (squared 2.7340 ± 5.1000 deg²), max 8.20 deg, median 0.8000 deg
    /// ```
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "relations: {} total, {} matched, {} unmatched (trajectory: {} poses, {} duplicate timestamps)",
            self.relations,
            self.matched,
            self.unmatched,
            self.trajectory_poses,
            self.duplicate_timestamps
        )?;
        let line = |f: &mut fmt::Formatter<'_>,
                    name: &str,
                    stats: &Option<ErrorStats>,
                    unit: &str|
         -> fmt::Result {
            match stats {
                Some(s) => write!(
                    f,
                    "{name} error: {:.4} ± {:.4} {unit} (squared {:.4} ± {:.4} {unit}²), max {:.2} {unit}, median {:.4} {unit}",
                    s.mean, s.std, s.mean_squared, s.std_squared, s.max, s.median
                ),
                None => write!(f, "{name} error: n/a (no relation matched)"),
            }
        };
        line(f, "translational", &self.translational, "m")?;
        writeln!(f)?;
        line(f, "rotational", &self.rotational, "deg")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn rel(t1: i64, t2: i64, x: f64, y: f64, yaw: f64) -> Relation {
        Relation {
            line: 0,
            t1: Timestamp(t1),
            t2: Timestamp(t2),
            delta: Pose2d::new(x, y, yaw),
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn hand_made_known_answer() {
        // The robot faces +y at t=1 and moves 1 m forward (to y=1) by t=2, then turns
        // to face -x at t=3 without moving.
        let trajectory = [
            (Timestamp(1), Pose2d::new(0.0, 0.0, PI / 2.0)),
            (Timestamp(2), Pose2d::new(0.0, 1.0, PI / 2.0)),
            (Timestamp(3), Pose2d::new(0.0, 1.0, PI)),
        ];
        let relations = [
            // Exact: 1 m forward, no turn.
            rel(1, 2, 1.0, 0.0, 0.0),
            // The reference says 1 m forward and 0.75 m left: 0.75 m error; no turn.
            rel(1, 2, 1.0, 0.75, 0.0),
            // A quarter turn left, but the reference says a quarter turn right: 180°.
            rel(2, 3, 0.0, 0.0, -PI / 2.0),
            // The reference says the quarter turn left plus 3 m sideways... relative to t=1:
            // δ = (1, 0, π/2); reference (1, 3, π/2 + 0.1): 3 m and 0.1 rad.
            rel(1, 3, 1.0, 3.0, PI / 2.0 + 0.1),
            // Unmatched: no pose at t=4.
            rel(3, 4, 0.0, 0.0, 0.0),
        ];
        let report = evaluate(&trajectory, &relations);
        assert_eq!(
            (report.relations, report.matched, report.unmatched),
            (5, 4, 1)
        );
        assert_eq!(report.duplicate_timestamps, 0);

        let t = report.translational.unwrap();
        // Errors 0, 0.75, 0, 3.
        assert!(close(t.mean, 3.75 / 4.0), "{t:?}");
        let var = (0.9375f64.powi(2) * 2.0 + 0.1875f64.powi(2) + 2.0625f64.powi(2)) / 4.0;
        assert!(close(t.std, var.sqrt()), "{t:?}");
        assert!(close(t.mean_squared, (0.5625 + 9.0) / 4.0), "{t:?}");
        assert!(close(t.max, 3.0));
        assert!(close(t.median, 0.375));

        let r = report.rotational.unwrap();
        // Errors 0, 0, 180, 0.1 rad in degrees.
        let tenth = 0.1f64.to_degrees();
        assert!(close(r.mean, (180.0 + tenth) / 4.0), "{r:?}");
        assert!(close(r.max, 180.0));
        assert!(close(r.median, tenth / 2.0));
        assert!(close(
            r.mean_squared,
            (180.0f64.powi(2) + tenth * tenth) / 4.0
        ));
    }

    #[test]
    fn rotational_error_wraps() {
        let trajectory = [
            (Timestamp(1), Pose2d::new(0.0, 0.0, 3.0)),
            (Timestamp(2), Pose2d::new(0.0, 0.0, -3.0)),
        ];
        // Estimated turn: -6 rad wrapped = 2π − 6 ≈ 0.2832 rad; reference 0.2832 + 0.01.
        let turn = 2.0 * PI - 6.0;
        let report = evaluate(&trajectory, &[rel(1, 2, 0.0, 0.0, turn + 0.01 - 2.0 * PI)]);
        let r = report.rotational.unwrap();
        assert!((r.mean - 0.01f64.to_degrees()).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn duplicates_use_the_first_pose() {
        let trajectory = [
            (Timestamp(1), Pose2d::new(0.0, 0.0, 0.0)),
            (Timestamp(2), Pose2d::new(1.0, 0.0, 0.0)),
            (Timestamp(2), Pose2d::new(50.0, 0.0, 0.0)),
        ];
        let report = evaluate(&trajectory, &[rel(1, 2, 1.0, 0.0, 0.0)]);
        assert_eq!(report.duplicate_timestamps, 1);
        assert_eq!(report.translational.unwrap().max, 0.0);
    }

    #[test]
    fn nothing_matched() {
        let report = evaluate(&[], &[rel(1, 2, 0.0, 0.0, 0.0)]);
        assert_eq!((report.matched, report.unmatched), (0, 1));
        assert!(report.translational.is_none() && report.rotational.is_none());
        let text = report.to_string();
        assert!(text.contains("translational error: n/a"), "{text}");
        let json = serde_json::to_value(&report).unwrap();
        assert!(json["translational"].is_null());
    }

    #[test]
    fn text_and_json_forms() {
        let trajectory = [
            (Timestamp(1), Pose2d::new(0.0, 0.0, 0.0)),
            (Timestamp(2), Pose2d::new(1.0, 0.0, 0.0)),
        ];
        let report = evaluate(&trajectory, &[rel(1, 2, 1.0, 0.5, 0.0)]);
        let text = report.to_string();
        assert_eq!(
            text,
            "relations: 1 total, 1 matched, 0 unmatched (trajectory: 2 poses, 0 duplicate timestamps)\n\
             translational error: 0.5000 ± 0.0000 m (squared 0.2500 ± 0.0000 m²), max 0.50 m, median 0.5000 m\n\
             rotational error: 0.0000 ± 0.0000 deg (squared 0.0000 ± 0.0000 deg²), max 0.00 deg, median 0.0000 deg"
        );
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["matched"], 1);
        assert_eq!(json["translational"]["mean"], 0.5);
        assert_eq!(json["translational"]["mean_squared"], 0.25);
    }
}
