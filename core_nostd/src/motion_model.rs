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
/// Invariant: every α in `[0, MAX_ALPHA]`, the floor of x and y in `[MIN_SIGMA_FLOOR,
/// MAX_SIGMA_XY_FLOOR]` and the floor of θ in `[MIN_SIGMA_FLOOR, π]`, so that for any odometry
/// step the filter accepts the standard deviations are finite and > 0 in `f32` (σ² neither
/// underflows nor overflows) and the covariance is always positive-definite. Checked by
/// [`MotionNoise::is_valid`].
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

/// Largest α of [`MotionNoise`] (variance per squared unit of motion; real odometry is below 1).
pub const MAX_ALPHA: f32 = 100.0;
/// Smallest standard-deviation floor of [`MotionNoise`] (m or rad): its square, 10⁻¹², and the
/// information 10¹² stay well inside `f32`.
pub const MIN_SIGMA_FLOOR: f32 = 1e-6;
/// Largest floor of x and y of [`MotionNoise`] (m).
pub const MAX_SIGMA_XY_FLOOR: f32 = 100.0;

impl MotionNoise {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let alpha = |v: f32| (0.0..=MAX_ALPHA).contains(&v);
        alpha(self.alpha1)
            && alpha(self.alpha2)
            && alpha(self.alpha3)
            && alpha(self.alpha4)
            && (MIN_SIGMA_FLOOR..=MAX_SIGMA_XY_FLOOR).contains(&self.min_sigma_xy)
            && (MIN_SIGMA_FLOOR..=core::f32::consts::PI).contains(&self.min_sigma_theta)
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
    use core::f32::consts::PI;
    use proptest::prelude::*;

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

    /// Noise of the magnitudes a configuration uses: each α zero or up to 1, floors from 10⁻⁵.
    fn realistic_noise() -> impl Strategy<Value = MotionNoise> {
        let alpha = prop_oneof![1 => Just(0.0f32), 4 => 1e-6f32..1.0];
        (
            alpha.clone(),
            alpha.clone(),
            alpha.clone(),
            alpha,
            1e-5f32..1.0,
            1e-5f32..1.0,
        )
            .prop_map(
                |(alpha1, alpha2, alpha3, alpha4, min_sigma_xy, min_sigma_theta)| MotionNoise {
                    alpha1,
                    alpha2,
                    alpha3,
                    alpha4,
                    min_sigma_xy,
                    min_sigma_theta,
                },
            )
    }

    /// Noises around the bounds of `is_valid` (callers keep the valid ones).
    fn any_valid_noise() -> impl Strategy<Value = MotionNoise> {
        // Exponents reaching past the invariant's bounds on both sides, so `is_valid` is
        // exercised at its edges (about a third of the draws are refused and skipped).
        let mag = |lo: f32, hi: f32| (lo..hi).prop_map(|e| libm::powf(10.0, e));
        let alpha = prop_oneof![1 => Just(0.0f32), 4 => mag(-8.0, 3.0)];
        (
            alpha.clone(),
            alpha.clone(),
            alpha.clone(),
            alpha,
            mag(-7.0, 3.0),
            mag(-7.0, 1.0),
        )
            .prop_map(
                |(alpha1, alpha2, alpha3, alpha4, min_sigma_xy, min_sigma_theta)| MotionNoise {
                    alpha1,
                    alpha2,
                    alpha3,
                    alpha4,
                    min_sigma_xy,
                    min_sigma_theta,
                },
            )
    }

    /// An odometry step: mostly what one reading moves, sometimes far.
    fn step() -> impl Strategy<Value = Pose2> {
        prop_oneof![
            3 => (-2.0f32..2.0, -2.0f32..2.0, -PI..PI),
            1 => (-100.0f32..100.0, -100.0f32..100.0, -PI..=PI),
        ]
        .prop_map(|(x, y, t)| Pose2::new(x, y, t))
    }

    /// A pose anywhere on a map, heading any finite angle (wrapped by the constructor).
    fn pose(extent: f32) -> impl Strategy<Value = Pose2> {
        (-extent..extent, -extent..extent, -1e4f32..1e4).prop_map(|(x, y, t)| Pose2::new(x, y, t))
    }

    /// Positive-definite by Sylvester's criterion, in `f64` so the check adds no rounding of
    /// its own.
    fn positive_definite(m: &Matrix3<f32>) -> bool {
        let a = |r: usize, c: usize| f64::from(m[(r, c)]);
        let d1 = a(0, 0);
        let d2 = a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0);
        let d3 = a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
            - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
            + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0));
        m.iter().all(|v| v.is_finite()) && d1 > 0.0 && d2 > 0.0 && d3 > 0.0
    }

    /// Box–Muller never draws beyond this many standard deviations (see `rng`).
    const MAX_STD_NORMAL: f32 = 5.7683;

    proptest! {
        /// `x_t⁺ = x_{t−1} ⊕ u` (Eq. 8): `predict` is `compose` bit for bit, the identity is
        /// neutral on both sides, and the prediction is a valid pose.
        #[test]
        fn prediction_is_composition(x in pose(1e6), u in step()) {
            let p = MotionNoise::predict(&x, &u);
            prop_assert_eq!(p, x.compose(&u));
            prop_assert!(p.is_valid());
            prop_assert_eq!(MotionNoise::predict(&Pose2::IDENTITY, &u), u);
            prop_assert_eq!(MotionNoise::predict(&x, &Pose2::IDENTITY), x);
        }

        /// The α1–α4 model: σ_xy = √(α3 d² + α4 θ² + floor²), σ_θ = √(α1 θ² + α2 d² + floor²)
        /// (checked in `f64`), the same along and across, never below the floors, equal to
        /// them for no motion, and never smaller for a larger motion.
        #[test]
        fn sigmas_follow_the_alpha_model(n in realistic_noise(), u in step(), k in 1.0f32..10.0) {
            let s = n.sigmas(&u);
            let f = |v: f32| f64::from(v);
            let d2 = f(u.x).powi(2) + f(u.y).powi(2);
            let t2 = f(u.theta).powi(2);
            let want_xy = (f(n.alpha3) * d2 + f(n.alpha4) * t2 + f(n.min_sigma_xy).powi(2)).sqrt();
            let want_t =
                (f(n.alpha1) * t2 + f(n.alpha2) * d2 + f(n.min_sigma_theta).powi(2)).sqrt();
            prop_assert!(s.iter().all(|v| v.is_finite()));
            prop_assert_eq!(s[0], s[1]);
            prop_assert!((f(s[0]) - want_xy).abs() <= 1e-5 * want_xy, "{} vs {}", s[0], want_xy);
            prop_assert!((f(s[2]) - want_t).abs() <= 1e-5 * want_t, "{} vs {}", s[2], want_t);
            prop_assert!(s[0] >= n.min_sigma_xy * (1.0 - 1e-6));
            prop_assert!(s[2] >= n.min_sigma_theta * (1.0 - 1e-6));
            let still = n.sigmas(&Pose2::IDENTITY);
            prop_assert!((still[0] / n.min_sigma_xy - 1.0).abs() < 1e-6);
            prop_assert!((still[2] / n.min_sigma_theta - 1.0).abs() < 1e-6);
            // Scale the step (headings kept inside (−π, π] so the motion really grows).
            let small = Pose2::new(u.x, u.y, u.theta / 10.0);
            let large = Pose2 { x: u.x * k, y: u.y * k, theta: small.theta * k };
            let (a, b) = (n.sigmas(&small), n.sigmas(&large));
            for i in 0..3 {
                prop_assert!(b[i] >= a[i] * (1.0 - 1e-6), "axis {}: {} then {}", i, a[i], b[i]);
            }
        }

        /// Samples are valid poses, and within the Box–Muller bound of `x_t⁺` along each axis of
        /// its frame (so a finite input never gives a far-away or non-finite pose).
        #[test]
        fn samples_stay_near_the_prediction(
            n in realistic_noise(), x in pose(1e3), u in step(), seed in any::<u64>(),
        ) {
            let mut rng = SlamRng::from_seed(seed);
            let xp = MotionNoise::predict(&x, &u);
            let s = n.sigmas(&u);
            for _ in 0..8 {
                let xs = n.sample(&x, &u, &mut rng);
                prop_assert!(xs.is_valid(), "{:?}", xs);
                let d = xp.between(&xs);
                let tol = 2e-6 * (1.0 + xp.x.abs() + xp.y.abs());
                prop_assert!(d.x.abs() <= MAX_STD_NORMAL * s[0] + tol, "{:?} {:?}", d, s);
                prop_assert!(d.y.abs() <= MAX_STD_NORMAL * s[1] + tol, "{:?} {:?}", d, s);
                let turn = (MAX_STD_NORMAL * s[2]).min(PI) + 1e-5;
                prop_assert!(d.theta.abs() <= turn, "{:?} {:?}", d, s);
            }
        }

        /// `ln Pr(x | x_{t−1}, u)` is a Gaussian in the frame of `x⁺`: finite, greatest at `x⁺`
        /// (where it is `−ln(σx σy σθ) − 1.5 ln 2π`), and below the peak by half the squared
        /// scaled error.
        #[test]
        fn log_density_peaks_at_the_prediction(
            n in realistic_noise(), x0 in pose(1e3), u in step(),
            e in (-1.0f32..1.0, -1.0f32..1.0, -PI..PI),
        ) {
            let xp = MotionNoise::predict(&x0, &u);
            let s = n.sigmas(&u);
            let x = xp.compose(&Pose2::new(e.0, e.1, e.2));
            let peak = MotionNoise::log_density(&xp, &xp, s);
            let at = MotionNoise::log_density(&x, &xp, s);
            let f = |v: f32| f64::from(v);
            let ln_two_pi = (2.0 * core::f64::consts::PI).ln();
            let want_peak = -(f(s[0]) * f(s[1]) * f(s[2])).ln() - 1.5 * ln_two_pi;
            prop_assert!(peak.is_finite() && at.is_finite());
            prop_assert!((f(peak) - want_peak).abs() <= 1e-5 * (1.0 + want_peak.abs()));
            prop_assert!(at <= peak);
            let d = xp.between(&x);
            let q = (f(d.x) / f(s[0])).powi(2)
                + (f(d.y) / f(s[1])).powi(2)
                + (f(d.theta) / f(s[2])).powi(2);
            let drop = f(peak) - f(at);
            let tol = 1e-4 * (1.0 + q + want_peak.abs());
            prop_assert!((drop - 0.5 * q).abs() <= tol, "{} vs {}", drop, 0.5 * q);
        }

        /// The information matrix for any realistic noise, motion and predicted pose is
        /// symmetric (exactly) and positive-definite, so the scan matcher's prior is a proper
        /// Gaussian.
        #[test]
        fn information_is_spd_for_any_realistic_noise(
            n in realistic_noise(), u in step(), xp in pose(1e6),
        ) {
            let info = MotionNoise::world_information(&xp, n.sigmas(&u));
            prop_assert_eq!(info, info.transpose());
            prop_assert!(positive_definite(&info), "{:?}", info);
            prop_assert!(info.cholesky().is_some());
        }

        /// `world_information` is the local information `diag(1/σ²)` with its position block
        /// rotated by `θ⁺` (checked in `f64` by rotating it back), for any standard deviations,
        /// anisotropic ones included, and position and heading do not mix.
        #[test]
        fn information_is_the_rotated_local_inverse_covariance(
            s in (1e-3f32..1e2, 1e-3f32..1e2, 1e-3f32..1e2),
            theta in -PI..=PI,
        ) {
            let sig = [s.0, s.1, s.2];
            let xp = Pose2::new(0.0, 0.0, theta);
            let w = MotionNoise::world_information(&xp, sig);
            let (c, sn) = (f64::from(libm::cosf(xp.theta)), f64::from(libm::sinf(xp.theta)));
            let m = |r: usize, k: usize| f64::from(w[(r, k)]);
            // Rᵀ W R with R = [[c, −s], [s, c]].
            let l00 = c * (c * m(0, 0) + sn * m(1, 0)) + sn * (c * m(0, 1) + sn * m(1, 1));
            let l01 = c * (-sn * m(0, 0) + c * m(1, 0)) + sn * (-sn * m(0, 1) + c * m(1, 1));
            let l11 = -sn * (-sn * m(0, 0) + c * m(1, 0)) + c * (-sn * m(0, 1) + c * m(1, 1));
            let inv = |v: f32| 1.0 / (f64::from(v) * f64::from(v));
            let scale = inv(sig[0]).max(inv(sig[1]));
            prop_assert!((l00 - inv(sig[0])).abs() <= 1e-5 * scale, "{} vs {}", l00, inv(sig[0]));
            prop_assert!((l11 - inv(sig[1])).abs() <= 1e-5 * scale, "{} vs {}", l11, inv(sig[1]));
            prop_assert!(l01.abs() <= 1e-5 * scale);
            prop_assert!((m(2, 2) - inv(sig[2])).abs() <= 1e-6 * inv(sig[2]));
            for k in 0..2 {
                prop_assert_eq!(w[(k, 2)], 0.0);
                prop_assert_eq!(w[(2, k)], 0.0);
            }
        }

        /// The Invariant's promise ("the covariance is always positive-definite") for every
        /// noise `is_valid` accepts, with an ordinary odometry step.
        #[test]
        fn any_valid_noise_gives_a_proper_gaussian(n in any_valid_noise(), u in step()) {
            // Regression (the committed noise with one field changed, all once `is_valid`):
            // with no motion (u = identity), min_sigma_xy = 1e-20 makes σ² underflow and the
            // information's position block NaN (∞ · 0), Cholesky fails; min_sigma_xy = 1e-25
            // gives σ_xy = 0 and log_density NaN; min_sigma_theta = 1e20 gives σ_θ = +∞, a
            // singular information and log_density −∞; alpha3 = 1e38 with a 2 m step gives
            // σ_xy = +∞. `SlamConfig::validate` accepts all four (it only asks `is_valid`).
            prop_assume!(n.is_valid());
            let s = n.sigmas(&u);
            prop_assert!(s.iter().all(|v| v.is_finite() && *v > 0.0), "{:?} from {:?}", s, n);
            let info = MotionNoise::world_information(&u, s);
            prop_assert!(positive_definite(&info), "{:?} from {:?}", info, n);
            prop_assert!(MotionNoise::log_density(&u, &u, s).is_finite());
        }
    }
}
