//! Particle weights `W_t^{(i)}` (Eq. 10) kept in log space, their normalisation, and the
//! effective sample size `N_eff` of Algorithm 1.

/// What normalisation found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalized {
    /// `N_eff = 1 / Σ w_i²`.
    pub n_eff: f32,
    /// Log-weights that were NaN or ±∞ and were given weight 0.
    pub non_finite: u32,
    /// True when no particle had a finite log-weight, so all were reset to uniform (the
    /// defined outcome when every weight underflows or is undefined).
    pub reset: bool,
}

/// Normalises log-weights in place (log-sum-exp: `lw_i ← lw_i − max − ln Σ exp(lw_j − max)`)
/// and writes the weights `w_i = exp(lw_i)` into `weights` (the common prefix of the two
/// slices is used).
///
/// Postcondition: every weight is finite and in [0, 1], they sum to 1 within `n · 2⁻²²`, and
/// `N_eff` lies in [1, n] (exactly: the quotient is clamped to the range). A NaN or infinite log-weight counts as
/// weight 0; if every log-weight is non-finite the weights are reset to uniform.
pub fn normalize(log_weights: &mut [f32], weights: &mut [f32]) -> Normalized {
    let n = log_weights.len().min(weights.len());
    let (lw, w) = (
        log_weights.get_mut(..n).unwrap_or(&mut []),
        weights.get_mut(..n).unwrap_or(&mut []),
    );
    let mut max = f32::NEG_INFINITY;
    let mut non_finite = 0u32;
    for v in lw.iter() {
        if v.is_finite() {
            if *v > max {
                max = *v;
            }
        } else {
            non_finite = non_finite.saturating_add(1);
        }
    }
    if n == 0 {
        return Normalized {
            n_eff: 0.0,
            non_finite,
            reset: false,
        };
    }
    if !max.is_finite() {
        let u = 1.0 / n as f32;
        let lu = -libm::logf(n as f32);
        for (l, x) in lw.iter_mut().zip(w.iter_mut()) {
            *l = lu;
            *x = u;
        }
        return Normalized {
            n_eff: n as f32,
            non_finite,
            reset: true,
        };
    }
    // The largest term is exp(0) = 1, so the sum is ≥ 1: it cannot underflow.
    let mut sum = 0.0f32;
    for (l, x) in lw.iter().zip(w.iter_mut()) {
        *x = if l.is_finite() {
            libm::expf(*l - max)
        } else {
            0.0
        };
        sum += *x;
    }
    let ln_sum = libm::logf(sum);
    let mut sq = 0.0f32;
    for (l, x) in lw.iter_mut().zip(w.iter_mut()) {
        *x /= sum;
        *l = if l.is_finite() {
            *l - max - ln_sum
        } else {
            f32::NEG_INFINITY
        };
        sq += *x * *x;
    }
    // N_eff lies in [1, n] by definition; rounding in Σ w² can put the f32 quotient a few
    // ulps outside (n = 27 uniform weights gives 27.000008), so it is clamped to the range.
    Normalized {
        n_eff: (1.0 / sq).max(1.0).min(n as f32),
        non_finite,
        reset: false,
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// For any log-weights, the weights are finite, non-negative, sum to 1 and N_eff is in [1, n].
        #[test]
        fn normalised_weights_sum_to_one(lw in proptest::collection::vec(proptest::num::f32::ANY, 1..64)) {
            let mut lw = lw;
            let n = lw.len();
            let mut w = std::vec![0.0f32; n];
            let r = normalize(&mut lw, &mut w);
            let eps = n as f32 * 2.4e-7 + 1e-6;
            let s: f32 = w.iter().sum();
            prop_assert!(w.iter().all(|x| x.is_finite() && *x >= 0.0 && *x <= 1.0));
            prop_assert!((s - 1.0).abs() <= eps, "sum {}", s);
            prop_assert!(r.n_eff >= 1.0 - eps && r.n_eff <= n as f32 + eps * n as f32, "n_eff {}", r.n_eff);
            // Log-weights agree with the weights where they are finite.
            for (l, x) in lw.iter().zip(&w) {
                if l.is_finite() { prop_assert!((l.exp() - x).abs() < 1e-5); }
            }
        }
    }

    #[test]
    fn all_underflow_resets_to_uniform() {
        let mut lw = [f32::NEG_INFINITY, f32::NAN, f32::NEG_INFINITY];
        let mut w = [0.0; 3];
        let r = normalize(&mut lw, &mut w);
        assert!(r.reset);
        assert!(w.iter().all(|x| (x - 1.0 / 3.0).abs() < 1e-7));
        // Very negative but finite log-weights do not underflow.
        let mut lw = [-1e30f32, -1e30 - 1e24, -2e30];
        let r = normalize(&mut lw, &mut w);
        assert!(!r.reset && (w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }
}
