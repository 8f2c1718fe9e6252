//! Harnesses for `contextslam_core::resampling::low_variance`.
//!
//! The contract is checked black-box by [`check_low_variance`]: the output must be the one of
//! the documented pointer rule for *some* offset `r` in `[0, S)`. The random offset is drawn
//! inside the function from the caller's generator, so the harnesses cover offsets by
//! enumerating (exhaustive) or drawing (sampled) seeds; the rule is then checked for whatever
//! offset the seed produced, without knowing how it was drawn.

use crate::cover;
use crate::shim::{any, any_f32_in, any_in, any_of};
use contextslam_core::resampling::{ResampleError, low_variance};
use contextslam_core::rng::SlamRng;

/// Most weights of the sampled harness.
pub const SAMPLED_MAX_N: usize = if cfg!(kani) { 4 } else { 200 };
/// Most outputs of the sampled harness.
pub const SAMPLED_MAX_M: usize = if cfg!(kani) { 4 } else { 256 };

/// Most weights and outputs of the exhaustive harness.
pub const GRID_MAX_N: usize = 4;
/// Most outputs of the exhaustive harness.
pub const GRID_MAX_M: usize = 5;
/// Seeds of the exhaustive harness: `0..GRID_SEEDS`.
pub const GRID_SEEDS: u64 = 4;

/// The weights of the exhaustive harness: zero, NaN and negative (all quantise to 0), a weight
/// too small to quantise above 0, fractions, and 1 and more (quantised to 2³²).
pub const GRID_WEIGHTS: [f32; 8] = [0.0, f32::NAN, -1.0, 1e-10, 0.2, 1.0 / 3.0, 0.5, 1.0];

/// Largest capacity the checker's buffers need.
const CAP: usize = if SAMPLED_MAX_M > GRID_MAX_M {
    SAMPLED_MAX_M
} else {
    GRID_MAX_M
} + 1;

/// Largest number of weights the checker's buffers need.
const CAP_N: usize = if SAMPLED_MAX_N > GRID_MAX_N {
    SAMPLED_MAX_N
} else {
    GRID_MAX_N
};

/// What `out` holds before the call: never a valid index of the harnesses' weights.
const SENTINEL: u16 = u16::MAX;

/// The documented quantisation: "`q_i = ⌊clamp(w_i, 0, 1) · 2³²⌋` (NaN counts as 0)",
/// computed in `f64`, where `w · 2³²` is exact.
pub fn quantise(w: f32) -> u64 {
    if w.is_nan() || w <= 0.0 {
        0
    } else if w >= 1.0 {
        1 << 32
    } else {
        libm::floor(f64::from(w) * 4_294_967_296.0) as u64
    }
}

/// Runs `low_variance(weights, out[..m], SlamRng::from_seed(seed))` and asserts its contract:
///
/// "Each weight is quantised to `q_i = ⌊clamp(w_i, 0, 1) · 2³²⌋` (NaN counts as 0) and `S = Σ q_i`.
/// With `M = out.len()` pointers `r + k·S` (`r` uniform in `[0, S)`, `k < M`) against the
/// cumulative sums scaled by `M`, index `i` is chosen once for every pointer in `[M·C_{i−1},
/// M·C_i)`. Postcondition: exactly `M` indices, each `< weights.len()`; every particle with `M ·
/// q_i ≥ S` (quantised weight at least 1/M) appears at least once. When some weight quantises above
/// 0 the indices are in non-decreasing order; when every weight quantises to 0 the output is `0, 1,
/// 2, …` cyclically (so it decreases where it wraps, if `M > n`)."
///
/// and "No weights, or more than `u16::MAX` of them or of outputs" is `BadSize`. Also: the
/// output is the same for the same seed (the generator's "the stream depends on the seed and
/// on the sequence of calls only"), and nothing past `out[..m]` is written.
///
/// Returns `(S, heavy particles)` for the harnesses' cover points.
pub fn check_low_variance(weights: &[f32], m: usize, seed: u64) -> (u64, usize) {
    let n = weights.len();
    assert!(m < CAP && n <= CAP_N);
    let mut out = [SENTINEL; CAP];
    let res = low_variance(weights, &mut out[..m], &mut SlamRng::from_seed(seed));
    // Bound: CAP.
    for (k, o) in out.iter().enumerate().skip(m) {
        assert_eq!(*o, SENTINEL, "out[{k}] past the output written");
    }
    if n == 0 {
        assert_eq!(res, Err(ResampleError::BadSize));
        for o in &out[..m] {
            assert_eq!(*o, SENTINEL, "output written despite BadSize");
        }
        return (0, 0);
    }
    assert_eq!(res, Ok(()));
    let out = &out[..m];

    // Determinism: the same seed gives the same output.
    let mut again = [SENTINEL; CAP];
    assert_eq!(
        low_variance(weights, &mut again[..m], &mut SlamRng::from_seed(seed)),
        Ok(())
    );
    assert_eq!(out, &again[..m]);

    assert_output(weights, out)
}

/// Asserts that `out` (for `weights`, `n ≥ 1`) is an output the documented rule allows: the
/// index range, the all-zero cyclic case, the order, *some* offset `r ∈ [0, S)` consistent
/// with every index, and the heavy particles. Returns `(S, heavy particles)`.
pub fn assert_output(weights: &[f32], out: &[u16]) -> (u64, usize) {
    let (n, m) = (weights.len(), out.len());
    assert!((1..=CAP_N).contains(&n));
    for (k, &i) in out.iter().enumerate() {
        assert!(usize::from(i) < n, "out[{k}] = {i} ≥ n = {n}");
    }

    // Cumulative quantised sums: cum[i] = C_{i−1}, cum[n] = S.
    let mut cum = [0u64; CAP_N + 1];
    for (i, &w) in weights.iter().enumerate() {
        cum[i + 1] = cum[i] + quantise(w);
    }
    let s = cum[n];
    let (m64, s128) = (m as u64, i128::from(s));
    if s == 0 {
        for (k, &i) in out.iter().enumerate() {
            assert_eq!(usize::from(i), k % n, "all-zero weights: out[{k}]");
        }
        return (0, 0);
    }

    // Non-decreasing (the cyclic all-zero output above is the documented exception).
    for k in 1..m {
        assert!(out[k - 1] <= out[k], "out not non-decreasing at {k}");
    }

    // The pointer rule: out[k] = i means M·C_{i−1} ≤ r + k·S < M·C_i, i.e.
    // r ∈ [M·C_{i−1} − k·S, M·C_i − k·S). Some r ∈ [0, S) must satisfy every k at once.
    let (mut lo, mut hi) = (0i128, s128);
    for (k, &i) in out.iter().enumerate() {
        let i = usize::from(i);
        let ks = k as i128 * s128;
        lo = lo.max(i128::from(m64 * cum[i]) - ks);
        hi = hi.min(i128::from(m64 * cum[i + 1]) - ks);
    }
    assert!(
        lo < hi,
        "no offset r in [0, S) yields this output: S = {s}, r would need [{lo}, {hi})"
    );

    // Heavy particles survive.
    let mut heavy = 0usize;
    for (i, &w) in weights.iter().enumerate() {
        if m64 * quantise(w) >= s {
            heavy += 1;
            assert!(
                out.contains(&(i as u16)),
                "particle {i} with M·q = {} ≥ S = {s} lost",
                m64 * quantise(w)
            );
        }
    }
    (s, heavy)
}

/// **Exhaustive** proof for the grid domain; Kani: the same domain (unwind 65: the ChaCha
/// generator fills a buffer of 64 words).
///
/// Invariant, from `resampling::low_variance`: "Postcondition: exactly `M` indices, each `<
/// weights.len()`; every particle with `M · q_i ≥ S` (quantised weight at least 1/M) appears at
/// least once. When some weight quantises above 0 the indices are in non-decreasing order; when
/// every weight quantises to 0 the output is `0, 1, 2, …` cyclically (so it decreases where it
/// wraps, if `M > n`)." — and the pointer rule it follows (all of
/// [`check_low_variance`]).
///
/// Domain: `0 ≤ n ≤ 4` weights each from [`GRID_WEIGHTS`] (8 values, not normalised: `S` from
/// 0 to 4 · 2³²), `0 ≤ M ≤ 5` outputs, seeds `0..4`: (1 + 8 + … + 8⁴) · 6 · 4 = 112 344 cases.
/// The offset `r` is whatever each seed yields; the rule is checked for it.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(65))]
pub fn verify_resampling_keeps_heavy_particles() {
    let n: usize = any_in(0..=GRID_MAX_N);
    let mut w = [0.0f32; GRID_MAX_N];
    for v in w.iter_mut().take(n) {
        *v = any_of(&GRID_WEIGHTS);
    }
    let m: usize = any_in(0..=GRID_MAX_M);
    let seed: u64 = any_in(0..GRID_SEEDS);
    let (s, heavy) = check_low_variance(&w[..n], m, seed);
    cover!(n == 0, "no weights: BadSize");
    cover!(
        n > 0 && m > 0 && s == 0,
        "every weight quantises to 0: cyclic output"
    );
    cover!(
        heavy >= 2 && m < n,
        "several heavy particles, fewer outputs than weights"
    );
    cover!(s > 1 << 32, "unnormalised weights (S > 2³²)");
}

/// One weight of the sampled harness: mostly a normalised draw, sometimes an edge value.
fn sampled_weight() -> f32 {
    match any_in(0u8..=9) {
        0 => any::<f32>(),
        1 => 0.0,
        _ => any_f32_in(0.0, 1.0),
    }
}

/// **Sampled** (a test, not a proof); Kani: symbolic weights, `n, M ≤ 4` (unwind 65).
///
/// Invariant, from `resampling::low_variance`: "Postcondition: exactly `M` indices, each `<
/// weights.len()`; every particle with `M · q_i ≥ S` (quantised weight at least 1/M) appears at
/// least once. When some weight quantises above 0 the indices are in non-decreasing order; when
/// every weight quantises to 0 the output is `0, 1, 2, …` cyclically (so it decreases where it
/// wraps, if `M > n`)." — and the pointer rule (all of [`check_low_variance`]).
///
/// Domain: `1 ≤ n ≤ 200` weights (normalised to sum 1 in `f32`, or raw: uniform in [0, 1],
/// zeros, any `f32`), `0 ≤ M ≤ 256`, any seed.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(65))]
pub fn verify_resampling_sampled() {
    let n: usize = any_in(1..=SAMPLED_MAX_N);
    let m: usize = any_in(0..=SAMPLED_MAX_M);
    let mut w = [0.0f32; SAMPLED_MAX_N];
    let mut total = 0.0f32;
    for v in w.iter_mut().take(n) {
        *v = sampled_weight();
        if v.is_finite() {
            total += *v;
        }
    }
    // Normalised as the filter's weights are (the sum then is 1 only up to rounding).
    let normalise: bool = any();
    if normalise && total.is_finite() && total > 0.0 {
        for v in w.iter_mut().take(n) {
            *v /= total;
        }
    }
    let seed: u64 = any();
    let (s, heavy) = check_low_variance(&w[..n], m, seed);
    cover!(heavy > 0 && m >= 100, "heavy particles among many outputs");
    cover!(m > 0 && s == 0, "every weight quantises to 0");
    cover!(m > n && n >= 50, "more outputs than weights");
}

#[cfg(all(test, not(kani)))]
mod tests {
    use crate::shim::driver;

    use super::assert_output;

    /// The checker accepts the outputs the rule allows: weights ½, ¼, ¼ and M = 4 give
    /// `0 0 1 2` for every offset.
    #[test]
    fn checker_accepts_a_valid_output() {
        assert_output(&[0.5, 0.25, 0.25], &[0, 0, 1, 2]);
        assert_output(&[0.0, f32::NAN], &[0, 1, 0]);
    }

    /// A heavy particle dropped (index 2 of weight ¼ with M = 4) is caught.
    #[test]
    #[should_panic(expected = "no offset r")]
    fn checker_rejects_a_lost_particle() {
        assert_output(&[0.5, 0.25, 0.25], &[0, 0, 1, 1]);
    }

    /// Sorted, in range, every heavy particle kept — but no single offset gives it: caught.
    #[test]
    #[should_panic(expected = "no offset r")]
    fn checker_rejects_an_output_of_no_offset() {
        // Weights ½, ½ with M = 3: pointers r, r + S, r + 2S against 3·C = 1.5·S, 3·S give
        // 0 0 1 or 0 1 1; `0 0 0` would need r + 2S < 1.5·S.
        assert_output(&[0.5, 0.5, 0.0], &[0, 0, 0]);
    }

    #[test]
    #[should_panic(expected = "not non-decreasing")]
    fn checker_rejects_an_unsorted_output() {
        assert_output(&[0.5, 0.5], &[1, 0]);
    }

    #[test]
    fn verify_resampling_keeps_heavy_particles() {
        let r = driver::exhaustive(
            "verify_resampling_keeps_heavy_particles",
            4,
            super::verify_resampling_keeps_heavy_particles,
        );
        assert_eq!(r.cases, 112_344);
    }

    #[test]
    fn verify_resampling_sampled() {
        driver::sampled(
            "verify_resampling_sampled",
            20_000,
            3,
            super::verify_resampling_sampled,
        );
    }
}
