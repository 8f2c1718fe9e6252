//! The Gaussian proposal of Algorithm 1 (Eqs. 7 and 10): `n_s` poses sampled within `δ` of the
//! mode `x_t*`, weighted by `Pr(z_t | M, x_{s,j}) · Pr(o_t | K, x_{s,j}) · Pr(x_{s,j} | x_{t−1},
//! y)`, give the mean `μ_t`, the covariance `Σ_t` and the normaliser `n_μ` of the weight update
//! `W_t = W_{t−1} · n_μ`. Everything is done in log space (log-sum-exp), and `Σ_t` is floored
//! before it is factored, so a very peaked likelihood cannot make it singular.

use crate::geometry::Pose2;
use crate::rng::SlamRng;
use nalgebra::{Matrix3, Vector3};

/// Largest `n_s` supported.
pub const MAX_PROPOSAL_SAMPLES: usize = 64;

/// Parameters of the proposal.
///
/// Invariant: `1 ≤ samples ≤ MAX_PROPOSAL_SAMPLES`; radii and floors finite and > 0.
/// Checked by [`ProposalParams::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ProposalParams {
    /// `n_s`: poses sampled around the mode (the mode itself is the first).
    pub samples: u8,
    /// `δ` in position (m): samples lie in the ellipsoid of these radii.
    pub delta_xy: f32,
    /// `δ` in heading (rad).
    pub delta_theta: f32,
    /// Standard-deviation floor of `Σ_t` in x and y (m).
    pub min_sigma_xy: f32,
    /// Standard-deviation floor of `Σ_t` in θ (rad).
    pub min_sigma_theta: f32,
}

impl ProposalParams {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        (1..=MAX_PROPOSAL_SAMPLES).contains(&(self.samples as usize))
            && pos(self.delta_xy)
            && pos(self.delta_theta)
            && pos(self.min_sigma_xy)
            && pos(self.min_sigma_theta)
    }
}

/// Offsets `x_{s,j} − x_t*` (world frame; θ additive) of the `n_s` samples: the first is the
/// mode, the others uniform in the ellipsoid `(dx/δ_xy)² + (dy/δ_xy)² + (dθ/δ_θ)² < 1`
/// (direction from a normalised Gaussian vector, radius from the cube root of a uniform, so no
/// rejection loop). Returns the number of offsets written.
pub fn sample_offsets(params: &ProposalParams, rng: &mut SlamRng, out: &mut [[f32; 3]]) -> usize {
    let n = (params.samples as usize).min(out.len());
    for (j, o) in out.iter_mut().take(n).enumerate() {
        if j == 0 {
            *o = [0.0; 3];
            continue;
        }
        let g = [
            rng.standard_normal(),
            rng.standard_normal(),
            rng.standard_normal(),
        ];
        let norm = libm::sqrtf(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
        let radius = libm::cbrtf(rng.uniform());
        let k = if norm > 1e-12 { radius / norm } else { 0.0 };
        *o = [
            g[0] * k * params.delta_xy,
            g[1] * k * params.delta_xy,
            g[2] * k * params.delta_theta,
        ];
    }
    n
}

/// The fitted proposal `N(μ_t, Σ_t)` and `ln n_μ`.
#[derive(Clone, Copy, Debug)]
pub struct GaussianProposal {
    /// `μ_t`.
    pub mean: Pose2,
    /// `Σ_t`, floored, symmetric positive-definite.
    pub covariance: Matrix3<f32>,
    /// Lower Cholesky factor of `Σ_t`.
    chol: Matrix3<f32>,
    /// `ln n_μ = ln( (1/n_s) Σ_j Pr(z|M,x_j) Pr(o|K,x_j) Pr(x_j|x_{t−1},y) )`.
    pub log_normalizer: f32,
}

impl GaussianProposal {
    /// Fits the proposal to samples `mode + offsets[j]` with log-likelihoods `log_lik[j]`.
    /// `None` when no sample has a finite log-likelihood or the floored covariance cannot be
    /// factored (then Algorithm 1 takes its failure branch).
    #[must_use]
    pub fn fit(
        mode: &Pose2,
        offsets: &[[f32; 3]],
        log_lik: &[f32],
        params: &ProposalParams,
    ) -> Option<GaussianProposal> {
        let n = offsets.len().min(log_lik.len());
        let max = log_lik
            .iter()
            .take(n)
            .copied()
            .filter(|v| v.is_finite())
            .fold(f32::NEG_INFINITY, f32::max);
        if !max.is_finite() {
            return None;
        }
        let mut total = 0.0f32;
        let mut mu = Vector3::zeros();
        for (o, l) in offsets.iter().zip(log_lik).take(n) {
            if !l.is_finite() {
                continue;
            }
            let w = libm::expf(*l - max);
            total += w;
            mu += Vector3::new(o[0], o[1], o[2]) * w;
        }
        // total ≥ 1: the largest sample contributes exp(0).
        mu /= total;
        let mut cov = Matrix3::zeros();
        for (o, l) in offsets.iter().zip(log_lik).take(n) {
            if !l.is_finite() {
                continue;
            }
            let w = libm::expf(*l - max);
            let d = Vector3::new(o[0], o[1], o[2]) - mu;
            cov += d * d.transpose() * (w / total);
        }
        let cov = 0.5 * (cov + cov.transpose());
        let floor = Vector3::new(
            params.min_sigma_xy * params.min_sigma_xy,
            params.min_sigma_xy * params.min_sigma_xy,
            params.min_sigma_theta * params.min_sigma_theta,
        );
        let covariance = cov + Matrix3::from_diagonal(&floor);
        let chol = covariance.cholesky()?.l();
        let mean = Pose2::new(mode.x + mu.x, mode.y + mu.y, mode.theta + mu.z);
        let log_normalizer = max + libm::logf(total / n as f32);
        if !(mean.is_valid() && log_normalizer.is_finite() && chol.iter().all(|v| v.is_finite())) {
            return None;
        }
        Some(GaussianProposal {
            mean,
            covariance,
            chol,
            log_normalizer,
        })
    }

    /// Draws `x_t ~ N(μ_t, Σ_t)`.
    pub fn draw(&self, rng: &mut SlamRng) -> Pose2 {
        let z = Vector3::new(
            rng.standard_normal(),
            rng.standard_normal(),
            rng.standard_normal(),
        );
        let d = self.chol * z;
        Pose2::new(self.mean.x + d.x, self.mean.y + d.y, self.mean.theta + d.z)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    fn params() -> ProposalParams {
        ProposalParams {
            samples: 40,
            delta_xy: 0.05,
            delta_theta: 0.05,
            min_sigma_xy: 1e-3,
            min_sigma_theta: 1e-3,
        }
    }

    #[test]
    fn offsets_stay_in_the_ellipsoid() {
        let mut rng = SlamRng::from_seed(2);
        let mut o = [[0.0; 3]; MAX_PROPOSAL_SAMPLES];
        let n = sample_offsets(&params(), &mut rng, &mut o);
        assert_eq!(n, 40);
        assert_eq!(o[0], [0.0; 3]);
        for v in &o[..n] {
            let r = (v[0] / 0.05).powi(2) + (v[1] / 0.05).powi(2) + (v[2] / 0.05).powi(2);
            assert!(r <= 1.0 + 1e-5);
        }
    }

    #[test]
    fn fit_recovers_a_gaussian_peak() {
        // Log-likelihood of a Gaussian centred at (0.01, 0, 0) with σ = 0.02.
        let mut rng = SlamRng::from_seed(5);
        let mut o = [[0.0; 3]; MAX_PROPOSAL_SAMPLES];
        let p = ProposalParams {
            samples: 64,
            ..params()
        };
        let n = sample_offsets(&p, &mut rng, &mut o);
        let ll: [f32; MAX_PROPOSAL_SAMPLES] = core::array::from_fn(|j| {
            let v = o[j];
            -0.5 * (((v[0] - 0.01) / 0.02).powi(2) + (v[1] / 0.02).powi(2) + (v[2] / 0.02).powi(2))
        });
        let g = GaussianProposal::fit(&Pose2::IDENTITY, &o[..n], &ll[..n], &p).unwrap();
        assert!((g.mean.x - 0.01).abs() < 0.006, "{:?}", g.mean);
        assert!(g.covariance.cholesky().is_some());
        assert!((g.covariance - g.covariance.transpose()).norm() < 1e-9);
        let mut r2 = SlamRng::from_seed(1);
        assert!(g.draw(&mut r2).is_valid());
        // All −∞ likelihoods: no proposal.
        let bad = [f32::NEG_INFINITY; MAX_PROPOSAL_SAMPLES];
        assert!(GaussianProposal::fit(&Pose2::IDENTITY, &o[..n], &bad[..n], &p).is_none());
    }
}
