//! Harnesses for `contextslam_core::weights::normalize`.
//!
//! Both harnesses check the same contract ([`check_normalize`]); they differ in their domain:
//! [`verify_normalize_weights`] draws arbitrary `f32` log-weights for up to
//! [`SAMPLED_MAX_N`] particles, [`verify_normalize_weights_edge_grid`] enumerates every vector
//! of up to 4 log-weights from [`EDGE_LOG_WEIGHTS`].

use crate::cover;
use crate::shim::{any, any_f32_in, any_in, any_of};
use contextslam_core::weights::normalize;

/// Most particles of the sampled harness (Kani: few, the body is full of `libm` floats).
pub const SAMPLED_MAX_N: usize = if cfg!(kani) { 3 } else { 64 };

/// Most particles of the exhaustive harness.
pub const GRID_MAX_N: usize = 4;

/// The grid of the exhaustive harness: the non-finite values, signed zeros, the extremes, and
/// the log-weights where `expf` underflows (−88 is near the smallest normal result, −104 gives
/// 0 or a subnormal).
pub const EDGE_LOG_WEIGHTS: [f32; 12] = [
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    0.0,
    -0.0,
    1.0,
    -88.0,
    -104.0,
    1e30,
    -1e30,
    f32::MAX,
    f32::MIN,
];

/// Capacity of the fixed buffers: the largest `n`, one more entry in the longer slice, and a
/// slot past both.
const CAP: usize = if SAMPLED_MAX_N > GRID_MAX_N {
    SAMPLED_MAX_N
} else {
    GRID_MAX_N
} + 2;

/// What `weights` holds before the call: a value `normalize` never writes.
const SENTINEL: f32 = -7.25;

/// Runs `normalize` on `lw_in` (`lw_in.len() < CAP`) with a weights slice of `w_len < CAP`
/// entries and asserts its contract:
///
/// "Normalises log-weights in place (log-sum-exp: `lw_i ← lw_i − max − ln Σ exp(lw_j − max)`)
/// and writes the weights `w_i = exp(lw_i)` into `weights` (the common prefix of the two slices
/// is used). Postcondition: every weight is finite and in [0, 1], they sum to 1 within
/// `n · 2⁻²²`, and `N_eff` lies in [1, n] (exactly: the quotient is clamped to the range). A
/// NaN or infinite log-weight counts as weight 0; if every log-weight is non-finite the weights
/// are reset to uniform."
///
/// Also: `non_finite` counts the non-finite log-weights of the prefix; `reset` is true exactly
/// when none of them is finite; for `n = 0` nothing is written and `N_eff = 0`; entries past the
/// common prefix are not touched.
pub fn check_normalize(lw_in: &[f32], w_len: usize) -> contextslam_core::weights::Normalized {
    let n_lw = lw_in.len();
    assert!(n_lw < CAP && w_len < CAP);
    let mut lw = [0.0f32; CAP];
    let mut w = [SENTINEL; CAP];
    // Bound: n_lw < CAP.
    for (d, s) in lw.iter_mut().zip(lw_in) {
        *d = *s;
    }
    let r = normalize(&mut lw[..n_lw], &mut w[..w_len]);
    let n = n_lw.min(w_len);

    // Past the common prefix nothing changes (bit for bit: NaN inputs included).
    for i in n..n_lw {
        assert_eq!(
            lw[i].to_bits(),
            lw_in[i].to_bits(),
            "log-weight {i} past the prefix"
        );
    }
    for (i, x) in w.iter().enumerate().take(w_len).skip(n) {
        assert_eq!(
            x.to_bits(),
            SENTINEL.to_bits(),
            "weight {i} past the prefix"
        );
    }

    let mut non_finite = 0u32;
    for v in &lw_in[..n] {
        if !v.is_finite() {
            non_finite += 1;
        }
    }
    assert_eq!(r.non_finite, non_finite);
    if n == 0 {
        assert_eq!(r.n_eff, 0.0);
        assert!(!r.reset);
        return r;
    }
    assert_eq!(
        r.reset,
        non_finite as usize == n,
        "reset iff no finite log-weight"
    );

    let eps = n as f64 * libm::ldexp(1.0, -22);
    let mut sum = 0.0f64;
    for i in 0..n {
        let x = w[i];
        assert!(
            x.is_finite() && (0.0..=1.0).contains(&x),
            "weight {i} = {x}"
        );
        sum += f64::from(x);
        if r.reset {
            // "reset to uniform": w = 1/n, and the log-weight agrees.
            assert_eq!(x, 1.0 / n as f32);
            assert_eq!(lw[i], -libm::logf(n as f32));
        } else if !lw_in[i].is_finite() {
            // "A NaN or infinite log-weight counts as weight 0".
            assert_eq!(x, 0.0, "non-finite log-weight {i} got weight {x}");
        }
        // "the weights w_i = exp(lw_i)" (to the rounding of the two roads to it).
        let e = libm::expf(lw[i]);
        assert!(
            libm::fabsf(e - x) <= 1e-6,
            "w[{i}] = {x} but exp(lw[{i}] = {}) = {e}",
            lw[i]
        );
    }
    assert!((sum - 1.0).abs() <= eps, "weights sum to {sum}, n = {n}");
    let n_eff = f64::from(r.n_eff);
    // Exactly in [1, n] once there is a weight (the core clamps the rounded quotient; before
    // it did, 27 equal weights gave 27.000008, beyond the tolerance the doc then stated).
    if n > 0 {
        assert!(
            (1.0..=n as f64).contains(&n_eff),
            "N_eff = {n_eff} outside [1, {n}]"
        );
    }
    r
}

/// One log-weight of the sampled harness: arbitrary (edge-biased) `f32`s, and values in the
/// ranges where the normalisation's arithmetic is delicate, or near a shared offset so that
/// the differences — not the magnitudes — decide the weights.
fn log_weight(offset: f32, spread: f32) -> f32 {
    match any_in(0u8..=3) {
        0 => any::<f32>(),
        1 => any_f32_in(-1e3, 1e3),
        // Around the underflow of expf(lw − max).
        2 => any_f32_in(-110.0, 0.0),
        // Close to the others (which may overflow to ±∞: mixed-in non-finite values).
        _ => offset + any_f32_in(-spread, spread),
    }
}

/// The spreads of log-weights around their shared offset: equal, nearly equal, a few e-folds,
/// beyond the underflow of `expf`.
pub const SPREADS: [f32; 5] = [0.0, 0.01, 1.0, 30.0, 1e3];

/// **Sampled** (a test, not a proof); Kani: symbolic, `n ≤ 3` (unwind 7: buffers of 6).
///
/// Invariant, from `weights::normalize`: "Postcondition: every weight is finite and in [0, 1],
/// they sum to 1 within `n · 2⁻²²`, and `N_eff` lies in [1, n] (exactly: the quotient is
/// clamped to the range). A NaN or infinite log-weight counts as weight 0; if every log-weight
/// is non-finite the weights are reset to uniform." (all of [`check_normalize`]).
///
/// Domain: `0 ≤ n ≤ SAMPLED_MAX_N` (64) log-weights: either all within a spread of
/// [`SPREADS`] around a shared offset (any `f32`), or each any `f32` (NaN, ±∞, subnormal, huge
/// included), a value in [−1000, 1000], in [−110, 0], or near the offset; the weights slice
/// `n − 1`, `n` or `n + 1` long (the common-prefix rule).
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(7))]
pub fn verify_normalize_weights() {
    let n_lw: usize = any_in(0..=SAMPLED_MAX_N);
    let w_len: usize = any_in(n_lw.saturating_sub(1)..=n_lw + 1);
    let offset: f32 = any();
    let spread = any_of(&SPREADS);
    // Either every log-weight near the offset, or each from any of the ranges.
    let clustered: bool = any();
    let mut lw = [0.0f32; SAMPLED_MAX_N];
    // Bound: SAMPLED_MAX_N.
    for v in lw.iter_mut().take(n_lw) {
        *v = if clustered {
            offset + any_f32_in(-spread, spread)
        } else {
            log_weight(offset, spread)
        };
    }
    let r = check_normalize(&lw[..n_lw], w_len);
    let n = n_lw.min(w_len);
    cover!(r.reset, "every log-weight non-finite: reset to uniform");
    cover!(
        !r.reset && r.non_finite > 0,
        "non-finite log-weights mixed with finite ones"
    );
    cover!(
        n >= 8 && r.n_eff > 0.9 * n as f32,
        "many nearly equal weights (N_eff near n)"
    );
    cover!(
        n >= 8 && r.n_eff < 1.1,
        "one weight dominates (N_eff near 1)"
    );
    cover!(w_len != n_lw, "slices of different lengths");
}

/// **Exhaustive** proof over the grid; Kani: the same grid (unwind 7).
///
/// Invariant, from `weights::normalize`: "Postcondition: every weight is finite and in [0, 1],
/// they sum to 1 within `n · 2⁻²²`, and `N_eff` lies in [1, n] (exactly: the quotient is
/// clamped to the range). A NaN or infinite log-weight counts as weight 0; if every log-weight
/// is non-finite the weights are reset to uniform." (all of [`check_normalize`]).
///
/// Domain: every vector of `0 ≤ n ≤ 4` log-weights, each from [`EDGE_LOG_WEIGHTS`] (12
/// values), with a weights slice of `n` or `n + 1` entries: 2 · (1 + 12 + … + 12⁴) = 45 242
/// cases.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(7))]
pub fn verify_normalize_weights_edge_grid() {
    let n: usize = any_in(0..=GRID_MAX_N);
    let mut lw = [0.0f32; GRID_MAX_N];
    for v in lw.iter_mut().take(n) {
        *v = any_of(&EDGE_LOG_WEIGHTS);
    }
    let w_len = n + any_in(0usize..=1);
    let r = check_normalize(&lw[..n], w_len);
    cover!(r.reset && n == GRID_MAX_N, "all four non-finite: reset");
    cover!(
        n >= 2 && !r.reset && r.n_eff > 1.5,
        "weight shared by several particles"
    );
    cover!(
        n == GRID_MAX_N && lw[..n].contains(&f32::MAX) && lw[..n].contains(&f32::MIN),
        "finite log-weights whose difference overflows"
    );
}

#[cfg(all(test, not(kani)))]
mod tests {
    use crate::shim::driver;
    use contextslam_core::weights::normalize;

    /// Regression: 27 equal log-weights once gave `N_eff = 27.000008` (the f32 sum of 27
    /// squares of `1/27` rounds low), beyond the tolerance the doc then stated; the core now
    /// clamps the quotient to [1, n].
    #[test]
    fn n_eff_of_equal_weights_is_exactly_n() {
        for n in [27usize, 33, 34, 36, 39, 43, 45, 54, 56, 62] {
            let mut lw = [0.0f32; 64];
            let mut w = [0.0f32; 64];
            let r = normalize(&mut lw[..n], &mut w[..n]);
            assert_eq!(r.n_eff, n as f32, "n = {n}");
        }
    }

    #[test]
    fn verify_normalize_weights() {
        let r = driver::sampled(
            "verify_normalize_weights",
            200_000,
            5,
            super::verify_normalize_weights,
        );
        assert_eq!(r.cases, 200_000);
    }

    #[test]
    fn verify_normalize_weights_edge_grid() {
        let r = driver::exhaustive(
            "verify_normalize_weights_edge_grid",
            3,
            super::verify_normalize_weights_edge_grid,
        );
        assert_eq!(r.cases, 45_242);
    }
}
