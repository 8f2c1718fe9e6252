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
    /// `δ`, in standard deviations of the Laplace approximation at the mode: the samples lie in
    /// the ellipsoid `‖L⁻¹(x − x*)‖ < δ`, `L Lᵀ = H⁻¹`.
    pub delta_sigmas: f32,
    /// Largest sampling radius in position (m), for directions the scan does not constrain.
    pub max_delta_xy: f32,
    /// Largest sampling radius in heading (rad).
    pub max_delta_theta: f32,
    /// Standard-deviation floor of the sampling shape and of `Σ_t` in x and y (m).
    pub min_sigma_xy: f32,
    /// Standard-deviation floor in θ (rad).
    pub min_sigma_theta: f32,
}

impl ProposalParams {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        (1..=MAX_PROPOSAL_SAMPLES).contains(&(self.samples as usize))
            && pos(self.delta_sigmas)
            && pos(self.max_delta_xy)
            && pos(self.max_delta_theta)
            && pos(self.min_sigma_xy)
            && pos(self.min_sigma_theta)
    }
}

/// The region the samples of Algorithm 1 are drawn from: `x* + L z`, `‖z‖ < δ`.
#[derive(Clone, Copy, Debug)]
pub struct SampleRegion {
    /// Lower-triangular shape: `L Lᵀ` is the floored, capped inverse Hessian.
    shape: Matrix3<f32>,
    /// `ln |det L|`, the log-volume of the region up to a constant: the Monte Carlo estimate of
    /// the integral of Eq. (7) is the sample mean times the volume.
    pub log_volume: f32,
}

impl SampleRegion {
    /// The region for a mode with Hessian `hessian` (the information of the Laplace
    /// approximation). Its covariance `H⁻¹` gets the floors added and each axis capped at the
    /// maximum radii (over `δ`); `None` if it cannot be factored.
    #[must_use]
    pub fn from_hessian(hessian: &Matrix3<f32>, params: &ProposalParams) -> Option<SampleRegion> {
        let floor = Vector3::new(
            params.min_sigma_xy * params.min_sigma_xy,
            params.min_sigma_xy * params.min_sigma_xy,
            params.min_sigma_theta * params.min_sigma_theta,
        );
        // Regularise before inverting: directions with no information get the cap.
        let cap_xy = params.max_delta_xy / params.delta_sigmas;
        let cap_t = params.max_delta_theta / params.delta_sigmas;
        let weakest = Vector3::new(
            1.0 / (cap_xy * cap_xy),
            1.0 / (cap_xy * cap_xy),
            1.0 / (cap_t * cap_t),
        );
        let h = 0.5 * (hessian + hessian.transpose()) + Matrix3::from_diagonal(&weakest);
        let cov = h.cholesky()?.inverse() + Matrix3::from_diagonal(&floor);
        let shape = cov.cholesky()?.l();
        let log_volume = libm::logf(shape.m11 * shape.m22 * shape.m33);
        if !(log_volume.is_finite() && shape.iter().all(|v| v.is_finite())) {
            return None;
        }
        Some(SampleRegion { shape, log_volume })
    }

    /// A region that is a fixed ellipsoid with the given radii (used where no Hessian is at
    /// hand, e.g. in tests).
    #[must_use]
    pub fn fixed(radius_xy: f32, radius_theta: f32, params: &ProposalParams) -> SampleRegion {
        let k = params.delta_sigmas;
        let shape = Matrix3::from_diagonal(&Vector3::new(
            radius_xy / k,
            radius_xy / k,
            radius_theta / k,
        ));
        SampleRegion {
            shape,
            log_volume: libm::logf(shape.m11 * shape.m22 * shape.m33),
        }
    }
}

/// Offsets `x_{s,j} − x_t*` (world frame; θ additive) of the `n_s` samples: the first is the
/// mode, the others uniform in the region (direction from a normalised Gaussian vector, radius
/// from the cube root of a uniform, so no rejection loop). Returns the number written.
pub fn sample_offsets(
    params: &ProposalParams,
    region: &SampleRegion,
    rng: &mut SlamRng,
    out: &mut [[f32; 3]],
) -> usize {
    let n = (params.samples as usize).min(out.len());
    for (j, o) in out.iter_mut().take(n).enumerate() {
        if j == 0 {
            *o = [0.0; 3];
            continue;
        }
        let g = Vector3::new(
            rng.standard_normal(),
            rng.standard_normal(),
            rng.standard_normal(),
        );
        let norm = g.norm();
        let radius = params.delta_sigmas * libm::cbrtf(rng.uniform());
        let z = if norm > 1e-12 {
            g * (radius / norm)
        } else {
            Vector3::zeros()
        };
        let d = region.shape * z;
        *o = [d.x, d.y, d.z];
    }
    n
}

/// `ln((1/n) Σ exp(v_j))` over the finite values, by log-sum-exp; `None` when none is finite.
#[must_use]
pub fn log_mean_exp(values: &[f32]) -> Option<f32> {
    let max = values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    if !max.is_finite() {
        return None;
    }
    let sum: f32 = values
        .iter()
        .filter(|v| v.is_finite())
        .map(|v| libm::expf(v - max))
        .sum();
    let r = max + libm::logf(sum / values.len().max(1) as f32);
    r.is_finite().then_some(r)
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
    /// `ln n_μ = ln( (V/n_s) Σ_j Pr(z|M,x_j) Pr(o|K,x_j) Pr(x_j|x_{t−1},y) )`, `V` the sample
    /// region's volume (up to a constant common to all particles).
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
        log_volume: f32,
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
        let log_normalizer = max + libm::logf(total / n as f32) + log_volume;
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
            delta_sigmas: 2.0,
            max_delta_xy: 0.2,
            max_delta_theta: 0.1,
            min_sigma_xy: 1e-3,
            min_sigma_theta: 1e-3,
        }
    }

    #[test]
    fn offsets_stay_in_the_ellipsoid() {
        let mut rng = SlamRng::from_seed(2);
        let mut o = [[0.0; 3]; MAX_PROPOSAL_SAMPLES];
        let region = SampleRegion::fixed(0.05, 0.05, &params());
        let n = sample_offsets(&params(), &region, &mut rng, &mut o);
        assert_eq!(n, 40);
        assert_eq!(o[0], [0.0; 3]);
        for v in &o[..n] {
            let r = (v[0] / 0.05).powi(2) + (v[1] / 0.05).powi(2) + (v[2] / 0.05).powi(2);
            assert!(r <= 1.0 + 1e-5);
        }
    }

    #[test]
    fn region_follows_the_hessian() {
        // Well constrained across (y) and in θ, unconstrained along x: the region is long in x,
        // capped at the maximum radius, and thin in y.
        let h = Matrix3::from_diagonal(&Vector3::new(0.0, 1e6, 1e7));
        let r = SampleRegion::from_hessian(&h, &params()).unwrap();
        assert!(
            r.shape.m11 * 2.0 > 0.09 && r.shape.m11 * 2.0 <= 0.2 + 1e-4,
            "{:?}",
            r.shape
        );
        assert!(r.shape.m22 < 0.0015);
        assert!(SampleRegion::from_hessian(&Matrix3::from_element(f32::NAN), &params()).is_none());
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
        let region = SampleRegion::fixed(0.05, 0.05, &p);
        let n = sample_offsets(&p, &region, &mut rng, &mut o);
        let ll: [f32; MAX_PROPOSAL_SAMPLES] = core::array::from_fn(|j| {
            let v = o[j];
            -0.5 * (((v[0] - 0.01) / 0.02).powi(2) + (v[1] / 0.02).powi(2) + (v[2] / 0.02).powi(2))
        });
        let g = GaussianProposal::fit(&Pose2::IDENTITY, &o[..n], &ll[..n], region.log_volume, &p)
            .unwrap();
        assert!((g.mean.x - 0.01).abs() < 0.006, "{:?}", g.mean);
        assert!(g.covariance.cholesky().is_some());
        assert!((g.covariance - g.covariance.transpose()).norm() < 1e-9);
        let mut r2 = SlamRng::from_seed(1);
        assert!(g.draw(&mut r2).is_valid());
        // All −∞ likelihoods: no proposal.
        let bad = [f32::NEG_INFINITY; MAX_PROPOSAL_SAMPLES];
        assert!(
            GaussianProposal::fit(&Pose2::IDENTITY, &o[..n], &bad[..n], region.log_volume, &p)
                .is_none()
        );
    }
}
