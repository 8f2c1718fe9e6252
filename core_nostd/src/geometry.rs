//! SE(2) geometry: poses, composition (the ⊕ of Eq. 8 and Algorithm 1), angle wrapping.

use core::f32::consts::PI;

/// Wraps an angle into (−π, π].
///
/// Non-finite input gives NaN (callers validate before use: a [`Pose2`] with a NaN angle is
/// not [`Pose2::is_valid`]). Finite input of any magnitude is reduced exactly with `remainderf`
/// first, so the result is in range even for angles like 1e30.
#[must_use]
pub fn wrap_angle(angle: f32) -> f32 {
    if !angle.is_finite() {
        return f32::NAN;
    }
    let two_pi = 2.0 * PI;
    // remainderf gives a value in [−π, π] (ties to even); map −π (and anything rounding
    // below it) to +π so the interval is half-open on the left.
    let mut a = libm::remainderf(angle, two_pi);
    if a <= -PI {
        a += two_pi;
    }
    if a > PI {
        a = PI;
    }
    a
}

/// A rigid transform in the plane (a robot pose, or a relative motion).
///
/// Invariant: `x`, `y` and `theta` are finite and `theta` lies in (−π, π]. Every constructor
/// wraps `theta`; [`Pose2::is_valid`] checks the invariant.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pose2 {
    /// Position x (m).
    pub x: f32,
    /// Position y (m).
    pub y: f32,
    /// Heading (rad), in (−π, π].
    pub theta: f32,
}

impl Pose2 {
    /// The identity transform.
    pub const IDENTITY: Pose2 = Pose2 {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
    };

    /// A pose with its heading wrapped into (−π, π].
    #[must_use]
    pub fn new(x: f32, y: f32, theta: f32) -> Self {
        Pose2 {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.x.is_finite()
            && self.y.is_finite()
            && self.theta.is_finite()
            && self.theta > -PI
            && self.theta <= PI
    }

    /// `self ⊕ other`: `other` expressed in the frame of `self`, mapped to the outer frame.
    #[must_use]
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = libm::sincosf(self.theta);
        Pose2::new(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )
    }

    /// The inverse transform: `self ⊕ self.inverse()` is the identity.
    #[must_use]
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = libm::sincosf(self.theta);
        Pose2::new(
            -(c * self.x + s * self.y),
            s * self.x - c * self.y,
            -self.theta,
        )
    }

    /// `self⁻¹ ⊕ other`: the pose of `other` in the frame of `self`.
    #[must_use]
    pub fn between(&self, other: &Pose2) -> Pose2 {
        let (s, c) = libm::sincosf(self.theta);
        let dx = other.x - self.x;
        let dy = other.y - self.y;
        Pose2::new(c * dx + s * dy, -s * dx + c * dy, other.theta - self.theta)
    }

    /// Maps a point from this pose's frame into the outer frame.
    #[must_use]
    pub fn transform_point(&self, p: [f32; 2]) -> [f32; 2] {
        let (s, c) = libm::sincosf(self.theta);
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }

    /// Euclidean length of the translation part.
    #[must_use]
    pub fn translation_norm(&self) -> f32 {
        libm::hypotf(self.x, self.y)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;

    fn pose() -> impl Strategy<Value = Pose2> {
        (-100.0f32..100.0, -100.0f32..100.0, -10.0f32..10.0)
            .prop_map(|(x, y, t)| Pose2::new(x, y, t))
    }

    proptest! {
        #[test]
        fn wrap_stays_in_half_open_interval(a in proptest::num::f32::NORMAL | proptest::num::f32::SUBNORMAL | proptest::num::f32::ZERO) {
            let w = wrap_angle(a);
            prop_assert!(w > -PI && w <= PI, "wrap({a}) = {w}");
        }

        #[test]
        fn wrap_preserves_angle_modulo_two_pi(a in -1000.0f32..1000.0) {
            let w = wrap_angle(a);
            prop_assert!(libm::fabsf(libm::sinf(w) - libm::sinf(a)) < 1e-3);
            prop_assert!(libm::fabsf(libm::cosf(w) - libm::cosf(a)) < 1e-3);
        }

        #[test]
        fn compose_with_inverse_is_identity(p in pose()) {
            let e = p.compose(&p.inverse());
            prop_assert!(e.translation_norm() < 1e-3 && libm::fabsf(e.theta) < 1e-5);
            prop_assert!(p.is_valid());
        }

        #[test]
        fn between_matches_inverse_compose(a in pose(), b in pose()) {
            let d1 = a.between(&b);
            let d2 = a.inverse().compose(&b);
            prop_assert!(libm::fabsf(d1.x - d2.x) < 1e-2 && libm::fabsf(d1.y - d2.y) < 1e-2);
            prop_assert!(libm::fabsf(wrap_angle(d1.theta - d2.theta)) < 1e-4);
            let back = a.compose(&d1);
            prop_assert!(libm::fabsf(back.x - b.x) < 1e-2 && libm::fabsf(back.y - b.y) < 1e-2);
        }
    }

    #[test]
    fn wrap_edges() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!(wrap_angle(f32::NAN).is_nan());
        assert!(wrap_angle(f32::INFINITY).is_nan());
        let w = wrap_angle(1e30);
        assert!(w > -PI && w <= PI);
    }
}
