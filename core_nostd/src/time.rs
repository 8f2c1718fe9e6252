//! Time as integer microseconds: an `f32` cannot hold a Unix timestamp (it has 24 bits of
//! mantissa; 1.7e9 s would be quantised to minutes), an `i64` of microseconds spans ±292 000
//! years exactly.

/// A point in time, in integer microseconds since an arbitrary epoch (Unix time for logs).
///
/// Invariant: none beyond the integer range; arithmetic on it saturates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Timestamp(pub i64);

impl Timestamp {
    /// Microseconds since the epoch.
    #[must_use]
    pub const fn micros(self) -> i64 {
        self.0
    }

    /// `self − earlier` in seconds, as `f32` (exact enough for the differences a filter uses).
    #[must_use]
    pub fn seconds_since(self, earlier: Timestamp) -> f32 {
        // Difference computed in integers first, so large epochs lose nothing.
        let d = self.0.saturating_sub(earlier.0);
        (d as f64 * 1e-6) as f32
    }

    /// This time plus a signed number of microseconds, saturating at the integer range.
    #[must_use]
    pub const fn saturating_add_micros(self, micros: i64) -> Timestamp {
        Timestamp(self.0.saturating_add(micros))
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn differences_of_unix_times_are_exact() {
        let a = Timestamp(976_052_905_167_303);
        let b = Timestamp(976_052_911_885_496);
        let d = b.seconds_since(a);
        assert!((d - 6.718_193).abs() < 1e-6);
        assert_eq!(
            Timestamp(i64::MAX).saturating_add_micros(5),
            Timestamp(i64::MAX)
        );
    }

    /// Microsecond values: mostly the magnitudes of real logs (Unix time and steps around it),
    /// often the two ends of the range and the whole range, where saturation happens.
    fn micros() -> impl Strategy<Value = i64> {
        prop_oneof![
            3 => -2_000_000_000_000_000i64..2_000_000_000_000_000,
            2 => -10_000_000i64..10_000_000,
            2 => any::<i64>(),
            1 => prop_oneof![
                Just(i64::MIN),
                Just(i64::MIN + 1),
                Just(-1i64),
                Just(0i64),
                Just(1i64),
                Just(i64::MAX - 1),
                Just(i64::MAX),
            ],
        ]
    }

    /// The mathematically exact `a − b` in seconds, clamped the way the integer difference
    /// saturates.
    fn exact_seconds(a: i64, b: i64) -> f64 {
        let d = (i128::from(a) - i128::from(b)).clamp(i128::from(i64::MIN), i128::from(i64::MAX));
        d as f64 * 1e-6
    }

    proptest! {
        /// `saturating_add_micros` is the exact sum wherever it fits and the nearer end of the
        /// range where it does not (the Invariant: arithmetic saturates, never wraps or panics).
        #[test]
        fn adding_is_exact_or_saturates_at_the_nearer_end(t in micros(), d in micros()) {
            let exact = i128::from(t) + i128::from(d);
            let expected = exact.clamp(i128::from(i64::MIN), i128::from(i64::MAX));
            let got = Timestamp(t).saturating_add_micros(d);
            prop_assert_eq!(i128::from(got.micros()), expected);
            // Moving forward never goes back in time, and vice versa.
            if d >= 0 {
                prop_assert!(got >= Timestamp(t));
            } else {
                prop_assert!(got <= Timestamp(t));
            }
        }

        /// The ordering of timestamps and the sign of their difference agree, for every pair,
        /// including pairs whose difference saturates.
        #[test]
        fn ordering_agrees_with_the_sign_of_the_difference(a in micros(), b in micros()) {
            let (ta, tb) = (Timestamp(a), Timestamp(b));
            let s = ta.seconds_since(tb);
            prop_assert!(s.is_finite());
            prop_assert_eq!(ta.cmp(&tb), a.cmp(&b));
            prop_assert_eq!(s.partial_cmp(&0.0), Some(ta.cmp(&tb)), "{} − {} gave {}", a, b, s);
        }

        /// Swapping the arguments negates the difference exactly, even at saturation (the
        /// `i64::MIN` end is one larger, but both round to 2⁶³ µs in floating point).
        #[test]
        fn difference_is_antisymmetric(a in micros(), b in micros()) {
            let (ta, tb) = (Timestamp(a), Timestamp(b));
            prop_assert_eq!(ta.seconds_since(tb), -tb.seconds_since(ta));
        }

        /// A later time is never closer to a reference than an earlier one: `seconds_since` is
        /// monotone in its receiver (so a filter's dt never runs backwards on ordered stamps).
        #[test]
        fn difference_is_monotone_in_the_later_time(a in micros(), b in micros(), c in micros()) {
            let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
            let since = |t: i64| Timestamp(t).seconds_since(Timestamp(c));
            prop_assert!(since(lo) <= since(hi));
        }

        /// The difference is the exact one rounded once to `f32` (relative error below 2⁻²³),
        /// however large the epoch: the module's reason to hold integers.
        #[test]
        fn difference_is_correctly_rounded(a in micros(), b in micros()) {
            let got = f64::from(Timestamp(a).seconds_since(Timestamp(b)));
            let exact = exact_seconds(a, b);
            let tol = exact.abs() * f64::from(f32::EPSILON);
            prop_assert!((got - exact).abs() <= tol, "{} − {}: {} vs {}", a, b, got, exact);
        }

        /// Adding a step and taking the difference back gives the step (when nothing saturates).
        #[test]
        fn step_then_difference_round_trips(t in micros(), d in -3_600_000_000i64..3_600_000_000) {
            let later = Timestamp(t).saturating_add_micros(d);
            prop_assume!(i128::from(later.micros()) == i128::from(t) + i128::from(d));
            let s = f64::from(later.seconds_since(Timestamp(t)));
            let exact = d as f64 * 1e-6;
            prop_assert!((s - exact).abs() <= exact.abs() * f64::from(f32::EPSILON));
        }
    }
}
