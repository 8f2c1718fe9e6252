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
    use super::*;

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
}
