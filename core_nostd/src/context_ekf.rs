//! One context landmark's EKF `κ` (Eqs. 12–19): a static 2D point observed in range and
//! bearing from the robot.
//!
//! The measurement model is Eq. (14) as corrected in DESIGN.md's errata: range
//! `r = ‖o_xy − x_xy‖` (not its square) and bearing `atan2(o_y − x_y, o_x − x_x) − x_θ`, wrapped
//! to (−π, π]. The covariance update is the Joseph form `(I − KJ) Σ (I − KJ)ᵀ + K R Kᵀ` (Eq. 19
//! corrected), which keeps Σ symmetric positive-definite.

use crate::geometry::{Pose2, wrap_angle};
use crate::motion_model::LN_TWO_PI;
use nalgebra::{Matrix2, Matrix2x3, Vector2};

/// Ranges below this are too close for a bearing to mean anything (m).
pub const MIN_TEXT_RANGE: f32 = 0.05;
/// Ranges above this are no camera's (m); the bound keeps `r²` and `1/r²` finite.
pub const MAX_TEXT_RANGE: f32 = 1000.0;
/// Range standard deviations accepted (m): outside, `ln det R` or `R⁻¹` leave `f32`'s range.
pub const SIGMA_RANGE_BOUNDS: (f32, f32) = (1e-4, 1e3);
/// Bearing standard deviations accepted (rad).
pub const SIGMA_BEARING_BOUNDS: (f32, f32) = (1e-5, 10.0);

/// A range-bearing measurement with its noise.
///
/// Invariant: range in [[`MIN_TEXT_RANGE`], [`MAX_TEXT_RANGE`]], bearing finite, the standard
/// deviations within [`SIGMA_RANGE_BOUNDS`] and [`SIGMA_BEARING_BOUNDS`] (so the likelihood of
/// any valid measurement is finite). Checked by [`RangeBearing::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeBearing {
    /// Range (m).
    pub range: f32,
    /// Bearing in the robot frame (rad).
    pub bearing: f32,
    /// Range standard deviation (m).
    pub sigma_range: f32,
    /// Bearing standard deviation (rad).
    pub sigma_bearing: f32,
}

impl RangeBearing {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let within = |v: f32, (lo, hi): (f32, f32)| v >= lo && v <= hi;
        within(self.range, (MIN_TEXT_RANGE, MAX_TEXT_RANGE))
            && self.bearing.is_finite()
            && within(self.sigma_range, SIGMA_RANGE_BOUNDS)
            && within(self.sigma_bearing, SIGMA_BEARING_BOUNDS)
    }

    /// The range and bearing of the point `(x, y)` of the robot's frame (a sighting lifted
    /// from an image onto the floor plane), with these σ; `None` for a point that is not
    /// finite or within 1 mm of the robot's vertical axis. The σ are not checked here:
    /// [`RangeBearing::is_valid`] does.
    #[must_use]
    pub fn of_point(x: f32, y: f32, sigma_range: f32, sigma_bearing: f32) -> Option<Self> {
        let range = libm::hypotf(x, y);
        (range.is_finite() && range > 1e-3).then(|| RangeBearing {
            range,
            bearing: libm::atan2f(y, x),
            sigma_range,
            sigma_bearing,
        })
    }

    /// The measurement noise `R` (Eq. 16).
    #[must_use]
    pub fn noise(&self) -> Matrix2<f32> {
        Matrix2::new(
            self.sigma_range * self.sigma_range,
            0.0,
            0.0,
            self.sigma_bearing * self.sigma_bearing,
        )
    }
}

/// `h(o, x)` of Eq. (14), with its Jacobians with respect to the landmark (`J` of Eq. 16) and
/// to the pose. `None` when the landmark is closer than [`MIN_TEXT_RANGE`] or input is not
/// finite.
#[must_use]
pub fn predict_measurement(
    landmark: [f32; 2],
    pose: &Pose2,
) -> Option<(Vector2<f32>, Matrix2<f32>, Matrix2x3<f32>)> {
    let dx = landmark[0] - pose.x;
    let dy = landmark[1] - pose.y;
    let q = dx * dx + dy * dy;
    let r = libm::sqrtf(q);
    if !(r.is_finite() && r >= MIN_TEXT_RANGE) {
        return None;
    }
    let bearing = wrap_angle(libm::atan2f(dy, dx) - pose.theta);
    let j_landmark = Matrix2::new(dx / r, dy / r, -dy / q, dx / q);
    let j_pose = Matrix2x3::new(-dx / r, -dy / r, 0.0, dy / q, -dx / q, -1.0);
    Some((Vector2::new(r, bearing), j_landmark, j_pose))
}

/// The innovation of a measurement against a landmark (Eqs. 15–16).
#[derive(Clone, Copy, Debug)]
pub struct Innovation {
    /// `y = z − h(o, x)`, bearing wrapped (Eq. 15).
    pub residual: Vector2<f32>,
    /// `Q = J Σ Jᵀ + R` (Eq. 16).
    pub q: Matrix2<f32>,
    /// `Q⁻¹`.
    pub q_inv: Matrix2<f32>,
    /// Squared Mahalanobis distance `yᵀ Q⁻¹ y` (the `d_m` of Eq. 11, squared).
    pub mahalanobis2: f32,
    /// `J`, the Jacobian of `h` with respect to the landmark.
    pub j_landmark: Matrix2<f32>,
    /// Jacobian of `h` with respect to the pose.
    pub j_pose: Matrix2x3<f32>,
}

impl Innovation {
    /// `ln N(y; 0, Q)`, the measurement's log-likelihood `ln Pr(o | κ, x)`.
    #[must_use]
    pub fn log_likelihood(&self) -> f32 {
        let det = self.q.determinant();
        -0.5 * self.mahalanobis2 - 0.5 * libm::logf(det) - LN_TWO_PI
    }
}

/// Why an EKF update was not applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EkfError {
    /// Measurement not [`RangeBearing::is_valid`], or the landmark sits on the robot.
    Degenerate,
    /// The update would leave Σ not symmetric positive-definite (numerically); the EKF is
    /// left unchanged.
    NotPositiveDefinite,
}

/// The EKF of one context landmark: mean position and 2 × 2 covariance.
///
/// Invariant: mean finite; covariance stored as (xx, xy, yy), so symmetric by construction, and
/// positive-definite (`xx > 0`, `yy > 0`, `xx·yy − xy² > 0`), all finite. Checked by
/// [`ContextEkf::is_valid`]; every operation that would break it is refused.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ContextEkf {
    mean: [f32; 2],
    cov: [f32; 3],
}

fn symmetric_pd(c: [f32; 3]) -> bool {
    c.iter().all(|v| v.is_finite()) && c[0] > 0.0 && c[2] > 0.0 && c[0] * c[2] - c[1] * c[1] > 0.0
}

impl ContextEkf {
    /// A landmark from its mean and covariance (xx, xy, yy); `None` unless valid.
    #[must_use]
    pub fn new(mean: [f32; 2], cov: [f32; 3]) -> Option<Self> {
        let e = ContextEkf { mean, cov };
        e.is_valid().then_some(e)
    }

    /// Initialises a landmark from its first observation: the inverse measurement model, with
    /// the covariance `G R Gᵀ` plus a floor of `min_sigma²` on each axis.
    #[must_use]
    pub fn from_observation(pose: &Pose2, z: &RangeBearing, min_sigma: f32) -> Option<Self> {
        if !z.is_valid() || !pose.is_valid() {
            return None;
        }
        let (s, c) = libm::sincosf(pose.theta + z.bearing);
        let mean = [pose.x + z.range * c, pose.y + z.range * s];
        let g = Matrix2::new(c, -z.range * s, s, z.range * c);
        let cov = g * z.noise() * g.transpose();
        let floor = min_sigma * min_sigma;
        Self::new(
            mean,
            [cov.m11 + floor, 0.5 * (cov.m12 + cov.m21), cov.m22 + floor],
        )
    }

    /// The same landmark with its covariance multiplied by `factor` (less trusted when
    /// `factor > 1`); `None` when the result would break the invariant (a non-finite or
    /// non-positive factor, or an overflow to infinity).
    #[must_use]
    pub fn inflated(&self, factor: f32) -> Option<Self> {
        if !(factor.is_finite() && factor > 0.0) {
            return None;
        }
        Self::new(
            self.mean,
            [
                self.cov[0] * factor,
                self.cov[1] * factor,
                self.cov[2] * factor,
            ],
        )
    }

    /// Mean position.
    #[must_use]
    pub fn mean(&self) -> [f32; 2] {
        self.mean
    }

    /// Covariance as a matrix.
    #[must_use]
    pub fn covariance(&self) -> Matrix2<f32> {
        Matrix2::new(self.cov[0], self.cov[1], self.cov[1], self.cov[2])
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.mean[0].is_finite() && self.mean[1].is_finite() && symmetric_pd(self.cov)
    }

    /// The innovation of `z` taken at `pose` (Eqs. 12–16: the prediction is the last estimate).
    #[must_use]
    pub fn innovation(&self, pose: &Pose2, z: &RangeBearing) -> Option<Innovation> {
        if !z.is_valid() {
            return None;
        }
        let (h, j, j_pose) = predict_measurement(self.mean, pose)?;
        let residual = Vector2::new(z.range - h.x, wrap_angle(z.bearing - h.y));
        let q = j * self.covariance() * j.transpose() + z.noise();
        let off = 0.5 * (q.m12 + q.m21);
        let q = Matrix2::new(q.m11, off, off, q.m22);
        let q_inv = q.try_inverse()?;
        let m2 = residual.dot(&(q_inv * residual));
        if !m2.is_finite() || m2 < 0.0 {
            return None;
        }
        Some(Innovation {
            residual,
            q,
            q_inv,
            mahalanobis2: m2,
            j_landmark: j,
            j_pose,
        })
    }

    /// The EKF correction (Eqs. 15–19, Joseph form). On error the EKF is unchanged.
    pub fn update(&mut self, pose: &Pose2, z: &RangeBearing) -> Result<(), EkfError> {
        let inn = self.innovation(pose, z).ok_or(EkfError::Degenerate)?;
        let sigma = self.covariance();
        let k = sigma * inn.j_landmark.transpose() * inn.q_inv; // Eq. (17)
        let mean = Vector2::new(self.mean[0], self.mean[1]) + k * inn.residual; // Eq. (18)
        let a = Matrix2::identity() - k * inn.j_landmark;
        let cov = a * sigma * a.transpose() + k * z.noise() * k.transpose(); // Eq. (19), Joseph
        let c = [cov.m11, 0.5 * (cov.m12 + cov.m21), cov.m22];
        let m = [mean.x, mean.y];
        if !(symmetric_pd(c) && m[0].is_finite() && m[1].is_finite()) {
            return Err(EkfError::NotPositiveDefinite);
        }
        self.mean = m;
        self.cov = c;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_point_gives_its_range_and_bearing_and_the_origin_none() {
        let m = RangeBearing::of_point(0.0, 2.0, 0.05, 0.01).unwrap();
        assert!((m.range - 2.0).abs() < 1e-6);
        assert!((m.bearing - core::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!(m.is_valid());
        assert!(RangeBearing::of_point(0.0, 0.0005, 0.05, 0.01).is_none());
        assert!(RangeBearing::of_point(f32::NAN, 1.0, 0.05, 0.01).is_none());
        assert!(RangeBearing::of_point(f32::INFINITY, 1.0, 0.05, 0.01).is_none());
    }

    #[test]
    fn measurement_model_matches_geometry() {
        let pose = Pose2::new(1.0, 1.0, core::f32::consts::FRAC_PI_2);
        let (h, _, _) = predict_measurement([1.0, 3.0], &pose).unwrap();
        assert!(
            (h[0] - 2.0).abs() < 1e-6,
            "range is a distance, not its square"
        );
        assert!(h[1].abs() < 1e-6, "straight ahead");
        let (h2, _, _) = predict_measurement([0.0, 1.0], &pose).unwrap();
        assert!(
            (h2[1] - core::f32::consts::FRAC_PI_2).abs() < 1e-5,
            "to the left"
        );
        assert!(predict_measurement([1.0, 1.0], &pose).is_none());
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let pose = Pose2::new(0.3, -0.2, 0.4);
        let lm = [2.0, 1.5];
        let (h, jl, jp) = predict_measurement(lm, &pose).unwrap();
        let e = 1e-3;
        for k in 0..2 {
            let mut l2 = lm;
            l2[k] += e;
            let (h2, _, _) = predict_measurement(l2, &pose).unwrap();
            for r in 0..2 {
                assert!(((h2[r] - h[r]) / e - jl[(r, k)]).abs() < 2e-2);
            }
        }
        for k in 0..3 {
            let mut p = [pose.x, pose.y, pose.theta];
            p[k] += e;
            let (h2, _, _) = predict_measurement(lm, &Pose2::new(p[0], p[1], p[2])).unwrap();
            for r in 0..2 {
                assert!(((h2[r] - h[r]) / e - jp[(r, k)]).abs() < 2e-2);
            }
        }
    }

    proptest! {
        /// A measurement accepted by `is_valid` has a finite likelihood from a landmark it
        /// started; extreme noise (1e-12, 1e12) is rejected, not turned into non-finite weights.
        #[test]
        fn valid_measurements_have_finite_likelihoods(
            r in -1.0f32..2000.0, b in -4.0f32..4.0,
            sr_exp in -12.0f32..12.0, sb_exp in -12.0f32..12.0,
        ) {
            let z = RangeBearing {
                range: r,
                bearing: b,
                sigma_range: libm::powf(10.0, sr_exp),
                sigma_bearing: libm::powf(10.0, sb_exp),
            };
            if z.is_valid() {
                let pose = Pose2::new(1.0, -2.0, 0.5);
                if let Some(ekf) = ContextEkf::from_observation(&pose, &z, 1e-3) {
                    prop_assert!(ekf.is_valid());
                    let moved = Pose2::new(1.3, -1.8, 0.4);
                    if let Some(inn) = ekf.innovation(&moved, &z) {
                        prop_assert!(inn.log_likelihood().is_finite());
                    }
                }
            } else {
                prop_assert!(
                    !(MIN_TEXT_RANGE..=MAX_TEXT_RANGE).contains(&r)
                        || !(SIGMA_RANGE_BOUNDS.0..=SIGMA_RANGE_BOUNDS.1).contains(&z.sigma_range)
                        || !(SIGMA_BEARING_BOUNDS.0..=SIGMA_BEARING_BOUNDS.1).contains(&z.sigma_bearing)
                );
            }
        }
    }

    #[test]
    fn repeated_observations_converge() {
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let z = RangeBearing {
            range: 3.0,
            bearing: 0.3,
            sigma_range: 0.1,
            sigma_bearing: 0.05,
        };
        let mut ekf = ContextEkf::from_observation(&pose, &z, 0.01).unwrap();
        let before = ekf.covariance().determinant();
        for _ in 0..20 {
            ekf.update(&pose, &z).unwrap();
        }
        assert!(ekf.covariance().determinant() < before / 10.0);
        assert!(ekf.is_valid());
    }

    proptest! {
        /// Any sequence of valid measurements from any poses keeps Σ symmetric positive-definite.
        #[test]
        fn covariance_stays_spd(
            seq in proptest::collection::vec(
                (-20.0f32..20.0, -20.0f32..20.0, -4.0f32..4.0, 0.05f32..30.0, -4.0f32..4.0, 1e-4f32..2.0, 1e-4f32..1.0),
                1..40)
        ) {
            let (x, y, t, r, b, sr, sb) = seq[0];
            let z0 = RangeBearing { range: r, bearing: b, sigma_range: sr, sigma_bearing: sb };
            let Some(mut ekf) = ContextEkf::from_observation(&Pose2::new(x, y, t), &z0, 1e-3) else {
                return Ok(());
            };
            prop_assert!(ekf.is_valid());
            for &(x, y, t, r, b, sr, sb) in &seq[1..] {
                let z = RangeBearing { range: r, bearing: b, sigma_range: sr, sigma_bearing: sb };
                let _ = ekf.update(&Pose2::new(x, y, t), &z);
                prop_assert!(ekf.is_valid(), "{:?}", ekf);
            }
        }
    }
}
