//! The odometry motion model `Pr(x_t | x_{t−1}, y_{t−1})` of Algorithm 1: the prediction
//! `x_t⁺ = x_{t−1} ⊕ y_{t−1}` (Eq. 8) and a Gaussian around it, in the frame of `x_t⁺`, whose
//! standard deviations grow with the motion as in Probabilistic Robotics' α1–α4 model
//! (rotation noise from rotation and translation, translation noise from translation and
//! rotation).

use crate::geometry::{Pose2, wrap_angle};
use crate::rng::SlamRng;
use nalgebra::Matrix3;

/// Noise parameters of the odometry motion model.
///
/// Invariant: every field finite and ≥ 0, and the two floors > 0, so the covariance is always
/// positive-definite. Checked by [`MotionNoise::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct MotionNoise {
    /// Rotation variance per squared radian of rotation (rad²/rad²).
    pub alpha1: f32,
    /// Rotation variance per squared metre of translation (rad²/m²).
    pub alpha2: f32,
    /// Translation variance per squared metre of translation (m²/m²).
    pub alpha3: f32,
    /// Translation variance per squared radian of rotation (m²/rad²).
    pub alpha4: f32,
    /// Standard deviation floor of x and y (m).
    pub min_sigma_xy: f32,
    /// Standard deviation floor of θ (rad).
    pub min_sigma_theta: f32,
}

impl MotionNoise {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let nonneg = |v: f32| v.is_finite() && v >= 0.0;
        nonneg(self.alpha1)
            && nonneg(self.alpha2)
            && nonneg(self.alpha3)
            && nonneg(self.alpha4)
            && self.min_sigma_xy.is_finite()
            && self.min_sigma_xy > 0.0
            && self.min_sigma_theta.is_finite()
            && self.min_sigma_theta > 0.0
    }

    /// Standard deviations (along, across, heading) of the pose after the odometry motion `u`,
    /// in the frame of the predicted pose.
    #[must_use]
    pub fn sigmas(&self, u: &Pose2) -> [f32; 3] {
        let d2 = u.x * u.x + u.y * u.y;
        let t2 = u.theta * u.theta;
        let s_xy = libm::sqrtf(
            self.alpha3 * d2 + self.alpha4 * t2 + self.min_sigma_xy * self.min_sigma_xy,
        );
        let s_t = libm::sqrtf(
            self.alpha1 * t2 + self.alpha2 * d2 + self.min_sigma_theta * self.min_sigma_theta,
        );
        [s_xy, s_xy, s_t]
    }

    /// `x_t⁺ = x_{t−1} ⊕ u`.
    #[must_use]
    pub fn predict(x_prev: &Pose2, u: &Pose2) -> Pose2 {
        x_prev.compose(u)
    }

    /// Draws `x_t ~ Pr(x_t | x_{t−1}, u)`.
    pub fn sample(&self, x_prev: &Pose2, u: &Pose2, rng: &mut SlamRng) -> Pose2 {
        let s = self.sigmas(u);
        let noise = Pose2::new(
            rng.normal(0.0, s[0]),
            rng.normal(0.0, s[1]),
            rng.normal(0.0, s[2]),
        );
        Self::predict(x_prev, u).compose(&noise)
    }

    /// `ln Pr(x | x_{t−1}, u)` for the Gaussian with standard deviations `sigmas` around
    /// `x_plus`, the error taken in the frame of `x_plus`.
    #[must_use]
    pub fn log_density(x: &Pose2, x_plus: &Pose2, sigmas: [f32; 3]) -> f32 {
        let d = x_plus.between(x);
        let e = [d.x / sigmas[0], d.y / sigmas[1], d.theta / sigmas[2]];
        let ln_norm = libm::logf(sigmas[0] * sigmas[1] * sigmas[2]) + 1.5 * LN_TWO_PI;
        -0.5 * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) - ln_norm
    }

    /// Information matrix (inverse covariance) of the motion Gaussian for a world-frame error
    /// `(x − x⁺, y − y⁺, wrap(θ − θ⁺))`: the local axes rotated by `θ⁺`.
    #[must_use]
    pub fn world_information(x_plus: &Pose2, sigmas: [f32; 3]) -> Matrix3<f32> {
        let (s, c) = libm::sincosf(x_plus.theta);
        let a = 1.0 / (sigmas[0] * sigmas[0]);
        let b = 1.0 / (sigmas[1] * sigmas[1]);
        let t = 1.0 / (sigmas[2] * sigmas[2]);
        let xx = c * c * a + s * s * b;
        let xy = c * s * (a - b);
        let yy = s * s * a + c * c * b;
        Matrix3::new(xx, xy, 0.0, xy, yy, 0.0, 0.0, 0.0, t)
    }
}

/// ln(2π).
pub const LN_TWO_PI: f32 = 1.837_877_1;

/// World-frame error `x − x⁺` with the angle wrapped.
#[must_use]
pub fn world_error(x: &Pose2, x_plus: &Pose2) -> [f32; 3] {
    [
        x.x - x_plus.x,
        x.y - x_plus.y,
        wrap_angle(x.theta - x_plus.theta),
    ]
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    fn noise() -> MotionNoise {
        MotionNoise {
            alpha1: 0.05,
            alpha2: 0.01,
            alpha3: 0.02,
            alpha4: 0.01,
            min_sigma_xy: 0.005,
            min_sigma_theta: 0.002,
        }
    }

    #[test]
    fn sampling_matches_the_density() {
        let n = noise();
        let x0 = Pose2::new(1.0, 2.0, 0.7);
        let u = Pose2::new(0.5, 0.0, 0.2);
        let xp = MotionNoise::predict(&x0, &u);
        let s = n.sigmas(&u);
        let mut rng = SlamRng::from_seed(4);
        let count = 50_000;
        let mut sq = [0.0f64; 3];
        for _ in 0..count {
            let x = n.sample(&x0, &u, &mut rng);
            let d = xp.between(&x);
            sq[0] += f64::from(d.x * d.x);
            sq[1] += f64::from(d.y * d.y);
            sq[2] += f64::from(d.theta * d.theta);
        }
        for k in 0..3 {
            let sd = (sq[k] / f64::from(count)).sqrt() as f32;
            assert!((sd / s[k] - 1.0).abs() < 0.03, "axis {k}: {sd} vs {}", s[k]);
        }
        // The density peaks at the prediction.
        assert!(MotionNoise::log_density(&xp, &xp, s) > MotionNoise::log_density(&x0, &xp, s));
    }

    #[test]
    fn information_is_symmetric_positive_definite() {
        let s = noise().sigmas(&Pose2::new(0.3, 0.1, 0.4));
        let info = MotionNoise::world_information(&Pose2::new(0.0, 0.0, 1.1), s);
        assert!((info - info.transpose()).norm() < 1e-3);
        assert!(info.cholesky().is_some());
    }
}
