//! Planar rigid-body poses (SE(2)).

use contextslam_core::Pose2;
use std::f64::consts::{PI, TAU};

/// A pose in the plane: position `x`, `y` (metres) and heading `theta` (radians,
/// counter-clockwise from the x axis).
///
/// As a transform it maps a point `p` in the pose's own frame to `R(theta)·p + (x, y)`.
/// [`compose`](Pose2d::compose), [`inverse`](Pose2d::inverse) and
/// [`between`](Pose2d::between) return headings normalised to (−π, π].
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2d {
    /// Position along the x axis, metres.
    pub x: f64,
    /// Position along the y axis, metres.
    pub y: f64,
    /// Heading, radians.
    pub theta: f64,
}

impl Pose2d {
    /// The identity transform (origin, heading 0).
    pub const IDENTITY: Pose2d = Pose2d::new(0.0, 0.0, 0.0);

    /// A pose from its parts, stored as given (the heading is not normalised).
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose2d { x, y, theta }
    }

    /// `self ⊕ other`: the pose `other`, given in the frame of `self`, expressed in the frame
    /// `self` is given in.
    #[must_use]
    pub fn compose(&self, other: &Pose2d) -> Pose2d {
        let (s, c) = self.theta.sin_cos();
        Pose2d {
            x: self.x + c * other.x - s * other.y,
            y: self.y + s * other.x + c * other.y,
            theta: normalize_angle(self.theta + other.theta),
        }
    }

    /// `self⁻¹`, so that `self ⊕ self⁻¹` and `self⁻¹ ⊕ self` are the identity.
    #[must_use]
    pub fn inverse(&self) -> Pose2d {
        let (s, c) = self.theta.sin_cos();
        Pose2d {
            x: -c * self.x - s * self.y,
            y: s * self.x - c * self.y,
            theta: normalize_angle(-self.theta),
        }
    }

    /// `self⁻¹ ⊕ other`: the pose `other` seen from the frame of `self` (the relative motion
    /// from `self` to `other`). Written `Pose2d::between(&a, &b)` it reads as in the
    /// literature.
    #[must_use]
    pub fn between(&self, other: &Pose2d) -> Pose2d {
        let (s, c) = self.theta.sin_cos();
        let dx = other.x - self.x;
        let dy = other.y - self.y;
        Pose2d {
            x: c * dx + s * dy,
            y: -s * dx + c * dy,
            theta: normalize_angle(other.theta - self.theta),
        }
    }

    /// Whether all three fields are finite (no NaN or infinity).
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }

    /// The core's `f32` pose, the heading normalised in `f64` first (so a large heading keeps
    /// its precision instead of being wrapped after the cast).
    #[must_use]
    pub fn to_core(&self) -> Pose2 {
        Pose2::new(
            self.x as f32,
            self.y as f32,
            normalize_angle(self.theta) as f32,
        )
    }
}

impl From<&Pose2> for Pose2d {
    /// The core's pose in `f64` (exact).
    fn from(p: &Pose2) -> Self {
        Pose2d::new(f64::from(p.x), f64::from(p.y), f64::from(p.theta))
    }
}

/// The angle equal to `angle` modulo 2π that lies in (−π, π]. NaN and infinities give NaN.
#[must_use]
pub fn normalize_angle(angle: f64) -> f64 {
    if angle > -PI && angle <= PI {
        return angle;
    }
    // `rem_euclid` is exact and lies in [0, 2π] (2π itself only by rounding of a tiny
    // negative input); subtracting 2π from a value in (π, 2π] is exact (Sterbenz), so the
    // result is never −π.
    let r = angle.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const EPS: f64 = 1e-9;

    fn close(a: &Pose2d, b: &Pose2d, eps: f64) -> bool {
        (a.x - b.x).abs() <= eps
            && (a.y - b.y).abs() <= eps
            && normalize_angle(a.theta - b.theta).abs() <= eps
    }

    fn pose() -> impl Strategy<Value = Pose2d> {
        (-1e3..1e3f64, -1e3..1e3f64, -10.0..10.0f64).prop_map(|(x, y, t)| Pose2d::new(x, y, t))
    }

    #[test]
    fn known_composition() {
        let a = Pose2d::new(1.0, 2.0, PI / 2.0);
        let b = Pose2d::new(3.0, 0.0, PI / 2.0);
        let ab = a.compose(&b);
        assert!(close(&ab, &Pose2d::new(1.0, 5.0, PI), EPS), "{ab:?}");
        assert!(close(&Pose2d::between(&a, &ab), &b, EPS));
    }

    #[test]
    fn normalization_edges() {
        assert_eq!(normalize_angle(PI), PI);
        assert_eq!(normalize_angle(-PI), PI);
        assert_eq!(normalize_angle(0.0), 0.0);
        assert_eq!(normalize_angle(TAU), 0.0);
        assert!((normalize_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((normalize_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert!(normalize_angle(-1e-300) == -1e-300);
        assert!(normalize_angle(f64::NAN).is_nan());
        assert!(normalize_angle(f64::INFINITY).is_nan());
        let just_above = f64::next_up(PI);
        let wrapped = normalize_angle(just_above);
        assert!(wrapped > -PI && wrapped < -PI + 1e-15, "{wrapped}");
        let just_below = f64::next_down(-PI);
        let wrapped = normalize_angle(just_below);
        assert!(wrapped > -PI && wrapped <= PI, "{wrapped}");
    }

    proptest! {
        #[test]
        fn compose_with_inverse_is_identity(p in pose()) {
            prop_assert!(close(&p.compose(&p.inverse()), &Pose2d::IDENTITY, 1e-9));
            prop_assert!(close(&p.inverse().compose(&p), &Pose2d::IDENTITY, 1e-9));
        }

        #[test]
        fn between_undoes_compose(a in pose(), d in pose()) {
            prop_assert!(close(&a.between(&a.compose(&d)), &d, 1e-8));
            prop_assert!(close(&a.between(&d), &a.inverse().compose(&d), 1e-8));
        }

        #[test]
        fn compose_is_associative(a in pose(), b in pose(), c in pose()) {
            let left = a.compose(&b).compose(&c);
            let right = a.compose(&b.compose(&c));
            prop_assert!(close(&left, &right, 1e-8));
        }

        #[test]
        fn normalized_angle_is_in_range_and_equivalent(angle in -1e6..1e6f64) {
            let n = normalize_angle(angle);
            prop_assert!(n > -PI && n <= PI, "{} -> {}", angle, n);
            let turns = (angle - n) / TAU;
            prop_assert!((turns - turns.round()).abs() < 1e-6, "{} -> {}", angle, n);
        }

        #[test]
        fn results_have_normalized_headings(a in pose(), b in pose()) {
            for p in [a.compose(&b), a.inverse(), a.between(&b)] {
                prop_assert!(p.theta > -PI && p.theta <= PI);
            }
        }
    }
}
