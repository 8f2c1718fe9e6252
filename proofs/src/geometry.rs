//! Harnesses for `contextslam_core::geometry::wrap_angle`.

use crate::cover;
use crate::shim::{any, any_in, any_of};
use contextslam_core::geometry::wrap_angle;
use core::f32::consts::PI;

/// The `f32` value `2π` that `wrap_angle` reduces by.
const TWO_PI: f32 = 2.0 * PI;

/// Asserts the contract of `wrap_angle` for `a`:
///
/// "Wraps an angle into (−π, π]. Non-finite input gives NaN (callers validate before use: a
/// [`Pose2`](contextslam_core::geometry::Pose2) with a NaN angle is not `Pose2::is_valid`).
/// Finite input of any magnitude is reduced exactly with `remainderf` first, so the result is
/// in range even for angles like 1e30."
///
/// Read as: finite `a` gives a finite result in `(−PI, PI]` (`PI` the `f32` constant); an `a`
/// already in that interval is returned unchanged; for `|a| ≤ 2²⁰`, `a − result` is a whole
/// multiple of the `f32` value `2π` up to the rounding of the final `+ 2π` (4 · 10⁻⁷).
/// Returns the result.
pub fn check_wrap(a: f32) -> f32 {
    let r = wrap_angle(a);
    if !a.is_finite() {
        assert!(r.is_nan(), "wrap_angle({a}) = {r}, not NaN");
        return r;
    }
    assert!(r.is_finite() && r > -PI && r <= PI, "wrap_angle({a}) = {r}");
    if a > -PI && a <= PI {
        assert_eq!(
            r.to_bits(),
            a.to_bits(),
            "an angle in range is returned as it is"
        );
    }
    if libm::fabsf(a) <= 1_048_576.0 {
        // In f64 every quantity here is exact but the multiple k·2π, whose error is far below
        // the tolerance for |k| ≤ 2²⁰.
        let d = f64::from(a) - f64::from(r);
        let k = libm::round(d / f64::from(TWO_PI));
        let off = d - k * f64::from(TWO_PI);
        assert!(
            libm::fabs(off) <= 4e-7,
            "wrap_angle({a}) = {r}: off a multiple of 2π by {off}"
        );
    }
    r
}

/// **Sampled** over all `f32` bit patterns (a test, not a proof); Kani: every `f32` (unwind
/// 280: `remainderf` loops once per binary exponent between the operands, at most 277).
///
/// Invariant, from `geometry::wrap_angle`: "Wraps an angle into (−π, π]. Non-finite input
/// gives NaN … Finite input of any magnitude is reduced exactly with `remainderf` first, so the
/// result is in range even for angles like 1e30." (as read in [`check_wrap`]).
///
/// Domain: uniformly random 32-bit patterns (so every exponent, sign and NaN payload is equally
/// likely), half of the draws; the shim's edge-biased `f32`s, the other half.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(280))]
pub fn verify_wrap_angle() {
    let a = if any::<bool>() {
        f32::from_bits(any::<u32>())
    } else {
        any::<f32>()
    };
    let r = check_wrap(a);
    cover!(a.is_nan(), "NaN in");
    cover!(a.is_finite() && libm::fabsf(a) > 1e30, "huge angle");
    cover!(a.is_finite() && a != r, "an angle that needed wrapping");
    cover!(a.is_subnormal(), "subnormal angle");
}

/// The bases of the exhaustive harness: the wrap boundaries ±π, ±3π (as `f32`), multiples of
/// 2π, zero, ±π/2 and a large angle.
pub const WRAP_BASES: [f32; 9] = [
    0.0,
    PI,
    -PI,
    3.0 * PI,
    -3.0 * PI,
    TWO_PI,
    -TWO_PI,
    core::f32::consts::FRAC_PI_2,
    1_000_000.0,
];

/// Ulps on each side of each base in the exhaustive harness.
pub const WRAP_ULPS: i32 = 1 << 15;

/// The `f32` `k` representable steps from `base` (`|k|` small enough not to leave the finite
/// range). The bit pattern of a finite `f32` moves monotonically with its magnitude, so away
/// from zero this is integer arithmetic on the bits; from zero, `k` steps are the `|k|`-th
/// subnormal with the sign of `k`.
pub fn ulps_from(base: f32, k: i32) -> f32 {
    if base == 0.0 {
        let v = f32::from_bits(k.unsigned_abs());
        return if k < 0 { -v } else { v };
    }
    let step = if base > 0.0 {
        i64::from(k)
    } else {
        -i64::from(k)
    };
    f32::from_bits((i64::from(base.to_bits()) + step) as u32)
}

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 280).
///
/// Invariant, from `geometry::wrap_angle`: "Wraps an angle into (−π, π]." and the rest of the
/// doc comment, as read in [`check_wrap`].
///
/// Domain: every `f32` within ±2¹⁵ representable steps of each of [`WRAP_BASES`] — where the
/// remainder's ties and the `−π → +π` mapping decide — 9 · (2¹⁶ + 1) = 589 833 angles.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(280))]
pub fn verify_wrap_angle_near_boundaries() {
    let base = any_of(&WRAP_BASES);
    let k: i32 = any_in(-WRAP_ULPS..=WRAP_ULPS);
    let a = ulps_from(base, k);
    let r = check_wrap(a);
    cover!(a == -PI && r == PI, "−π maps to +π");
    cover!(a == PI && r == PI, "+π stays");
    cover!(a > PI && r < 0.0, "just above π wraps to near −π");
    cover!(a == 3.0 * PI, "the base 3π itself");
}

/// The angles where every wrapping goes wrong once: non-finite, zeros, extremes, subnormals,
/// the boundaries and their neighbours, and 1e30 (the doc's example).
pub const EDGE_ANGLES: [f32; 24] = [
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    0.0,
    -0.0,
    f32::MAX,
    f32::MIN,
    f32::MIN_POSITIVE,
    -f32::MIN_POSITIVE,
    f32::from_bits(1),
    -f32::from_bits(1),
    1e30,
    -1e30,
    PI,
    -PI,
    TWO_PI,
    -TWO_PI,
    3.0 * PI,
    -3.0 * PI,
    1e-30,
    16_777_216.0,
    -16_777_216.0,
    f32::EPSILON,
    1.0,
];

/// **Exhaustive** proof over the edge set; Kani: the same set (unwind 280).
///
/// Invariant, from `geometry::wrap_angle`: "Wraps an angle into (−π, π]. Non-finite input
/// gives NaN … the result is in range even for angles like 1e30." (as read in
/// [`check_wrap`]).
///
/// Domain: the 24 values of [`EDGE_ANGLES`].
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(280))]
pub fn verify_wrap_angle_edges() {
    let a = any_of(&EDGE_ANGLES);
    let r = check_wrap(a);
    cover!(a.is_infinite() && r.is_nan(), "infinity gives NaN");
    cover!(a == 1e30, "the doc's 1e30");
}

#[cfg(all(test, not(kani)))]
mod tests {
    extern crate std;
    use crate::shim::driver;
    use std::vec::Vec;

    #[test]
    fn verify_wrap_angle() {
        driver::sampled("verify_wrap_angle", 1_000_000, 4, super::verify_wrap_angle);
    }

    #[test]
    fn verify_wrap_angle_near_boundaries() {
        let r = driver::exhaustive(
            "verify_wrap_angle_near_boundaries",
            4,
            super::verify_wrap_angle_near_boundaries,
        );
        assert_eq!(r.cases, 9 * ((1 << 16) + 1));
    }

    #[test]
    fn verify_wrap_angle_edges() {
        let r = driver::exhaustive("verify_wrap_angle_edges", 2, super::verify_wrap_angle_edges);
        assert_eq!(r.cases, 24);
    }

    /// Every one of the 2³² bit patterns through [`check_wrap`](super::check_wrap): the sampled
    /// harness made complete, an exhaustive proof over all of `f32`. Minutes, not seconds
    /// (207 s measured on this two-core machine), so not part of the default run:
    /// `cargo test -p contextslam-proofs -- --ignored wrap_angle_every_bit_pattern`.
    #[test]
    #[ignore = "minutes; run on demand"]
    fn wrap_angle_every_bit_pattern() {
        let threads = std::thread::available_parallelism().map_or(2, |n| n.get()) as u64;
        let chunk = (1u64 << 32).div_ceil(threads);
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                std::thread::spawn(move || {
                    let end = ((t + 1) * chunk).min(1 << 32);
                    for bits in t * chunk..end {
                        super::check_wrap(f32::from_bits(bits as u32));
                    }
                })
            })
            .collect();
        for h in handles {
            h.join().unwrap();
        }
    }

    /// `ulps_from` agrees with stepping by `next_up` / `next_down`, across zero too.
    #[test]
    fn ulps_from_agrees_with_stepping() {
        for base in super::WRAP_BASES {
            for k in [-300i32, -3, -1, 0, 1, 5, 300] {
                let mut v = base;
                for _ in 0..k.unsigned_abs() {
                    v = if k > 0 { v.next_up() } else { v.next_down() };
                }
                let got = super::ulps_from(base, k);
                // -0.0 and 0.0 are the same step.
                assert!(
                    got == v && (got != 0.0 || k == 0),
                    "{base} {k}: {got} vs {v}"
                );
            }
        }
    }
}
