//! Low-variance (systematic) resampling of Algorithm 1, run when `N_eff < T`, with the
//! cumulative sums in integer fixed point: a running `f32` sum loses the guarantee that a
//! particle of weight ≥ 1/N survives, integers keep it.

use crate::rng::SlamRng;

/// Why resampling could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResampleError {
    /// No weights, or more than `u16::MAX` of them or of outputs.
    BadSize,
}

/// Fills `out` with indices into `weights` by low-variance resampling.
///
/// Each weight is quantised to `q_i = ⌊clamp(w_i, 0, 1) · 2³²⌋` (NaN counts as 0) and
/// `S = Σ q_i`. With `M = out.len()` pointers `r + k·S` (`r` uniform in `[0, S)`, `k < M`)
/// against the cumulative sums scaled by `M`, index `i` is chosen once for every pointer in
/// `[M·C_{i−1}, M·C_i)`.
///
/// Postcondition: exactly `M` indices, each `< weights.len()`; every particle with
/// `M · q_i ≥ S` (quantised weight at least 1/M) appears at least once. When some weight
/// quantises above 0 the indices are in non-decreasing order; when every weight quantises to
/// 0 the output is `0, 1, 2, …` cyclically (so it decreases where it wraps, if `M > n`).
pub fn low_variance(
    weights: &[f32],
    out: &mut [u16],
    rng: &mut SlamRng,
) -> Result<(), ResampleError> {
    let n = weights.len();
    let m = out.len();
    if n == 0 || n > u16::MAX as usize || m > u16::MAX as usize {
        return Err(ResampleError::BadSize);
    }
    let quant = |w: f32| -> u64 {
        if w.is_nan() || w <= 0.0 {
            0
        } else if w >= 1.0 {
            1u64 << 32
        } else {
            // w · 2³² is exact in f32 (a power-of-two scale); the cast truncates.
            (w * 4_294_967_296.0) as u64
        }
    };
    let total: u64 = weights
        .iter()
        .map(|&w| quant(w))
        .fold(0u64, u64::saturating_add);
    if total == 0 {
        for (k, o) in out.iter_mut().enumerate() {
            // n ≤ u16::MAX, so k % n fits a u16.
            *o = (k.checked_rem(n).unwrap_or(0)) as u16;
        }
        return Ok(());
    }
    let m64 = m as u64;
    let r = rng.below_u64(total);
    let mut i = 0usize;
    // m · C_i ≤ 2¹⁶ · 2³² · 2¹⁶: no overflow in u64 (saturating regardless).
    let mut cum_scaled = quant(weights.first().copied().unwrap_or(0.0)).saturating_mul(m64);
    for (k, o) in out.iter_mut().enumerate() {
        let pointer = r.saturating_add((k as u64).saturating_mul(total));
        // Advance to the interval that holds the pointer; i moves at most n − 1 times overall.
        while pointer >= cum_scaled && i.saturating_add(1) < n {
            i = i.saturating_add(1);
            let q = quant(weights.get(i).copied().unwrap_or(0.0));
            cum_scaled = cum_scaled.saturating_add(q.saturating_mul(m64));
        }
        *o = i as u16;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Resampling keeps the particle count, yields only valid indices, and keeps every
        /// particle whose weight is at least 1/N.
        #[test]
        fn keeps_count_and_heavy_particles(raw in proptest::collection::vec(0.0f32..1.0, 1..100), seed in any::<u64>()) {
            let s: f32 = raw.iter().sum();
            let w: std::vec::Vec<f32> = if s > 0.0 { raw.iter().map(|x| x / s).collect() } else { raw.clone() };
            let n = w.len();
            let mut out = std::vec![0u16; n];
            low_variance(&w, &mut out, &mut SlamRng::from_seed(seed)).unwrap();
            prop_assert_eq!(out.len(), n);
            prop_assert!(out.iter().all(|&i| (i as usize) < n));
            prop_assert!(out.windows(2).all(|p| p[0] <= p[1]));
            let total: u64 = w.iter().map(|&x| (x * 4_294_967_296.0) as u64).sum();
            for (i, &x) in w.iter().enumerate() {
                let q = (x * 4_294_967_296.0) as u64;
                if total > 0 && q * n as u64 >= total {
                    prop_assert!(out.contains(&(i as u16)), "particle {} of weight {} lost", i, x);
                }
            }
        }
    }

    #[test]
    fn degenerate_inputs() {
        let mut rng = SlamRng::from_seed(1);
        let mut out = [0u16; 4];
        assert_eq!(
            low_variance(&[], &mut out, &mut rng),
            Err(ResampleError::BadSize)
        );
        low_variance(&[0.0, f32::NAN], &mut out, &mut rng).unwrap();
        assert_eq!(out, [0, 1, 0, 1]);
        low_variance(&[0.0, 1.0, 0.0], &mut out, &mut rng).unwrap();
        assert_eq!(out, [1, 1, 1, 1]);
    }
}
