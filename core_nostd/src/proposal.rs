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
/// Invariant: `1 ≤ samples ≤ MAX_PROPOSAL_SAMPLES`; `0 < δ ≤ MAX_DELTA_SIGMAS`; `0 <
/// max_delta_xy ≤ MAX_DELTA_XY_M`, `0 < max_delta_theta ≤ π`; each floor between
/// `MIN_FLOOR_RATIO` times its radius and the radius. The bounds keep every sample offset
/// finite, and the floor large enough against the samples' spread (at most the radius) that
/// `Σ_t` stays positive-definite in `f32`. Checked by [`ProposalParams::is_valid`].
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

/// Largest `δ` of [`ProposalParams`], in standard deviations.
pub const MAX_DELTA_SIGMAS: f32 = 10.0;
/// Largest sampling radius in position of [`ProposalParams`] (m).
pub const MAX_DELTA_XY_M: f32 = 10.0;
/// Smallest floor of [`ProposalParams`] as a fraction of its radius: below about 10⁻³ of the
/// samples' spread, the floor is under `f32`'s resolution of the weighted covariance and a
/// peaked likelihood can leave `Σ_t` singular (a property test found it at 1e-5 of the spread).
pub const MIN_FLOOR_RATIO: f32 = 1e-3;

impl ProposalParams {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let within = |v: f32, hi: f32| v.is_finite() && v > 0.0 && v <= hi;
        let floor =
            |f: f32, radius: f32| f.is_finite() && f >= MIN_FLOOR_RATIO * radius && f <= radius;
        (1..=MAX_PROPOSAL_SAMPLES).contains(&(self.samples as usize))
            && within(self.delta_sigmas, MAX_DELTA_SIGMAS)
            && within(self.max_delta_xy, MAX_DELTA_XY_M)
            && within(self.max_delta_theta, core::f32::consts::PI)
            && floor(self.min_sigma_xy, self.max_delta_xy)
            && floor(self.min_sigma_theta, self.max_delta_theta)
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
    use proptest::prelude::*;
    use std::vec::Vec;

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

    /// Log-uniform positive magnitudes over `10^lo ..= 10^hi`.
    fn magnitude(lo: f32, hi: f32) -> impl Strategy<Value = f32> {
        (lo..=hi).prop_map(|e| libm::powf(10.0, e))
    }

    /// Parameters of the magnitudes a configuration uses.
    fn usual_params() -> impl Strategy<Value = ProposalParams> {
        (
            1u8..=64,
            0.5f32..4.0,
            0.01f32..1.0,
            0.01f32..0.5,
            // Floors as fractions of their radii, from the invariant's least (1e-3) to 0.1.
            magnitude(-2.99, -1.0),
            magnitude(-2.99, -1.0),
        )
            .prop_map(
                |(
                    samples,
                    delta_sigmas,
                    max_delta_xy,
                    max_delta_theta,
                    min_sigma_xy,
                    min_sigma_theta,
                )| {
                    ProposalParams {
                        samples,
                        delta_sigmas,
                        max_delta_xy,
                        max_delta_theta,
                        min_sigma_xy: min_sigma_xy * max_delta_xy,
                        min_sigma_theta: min_sigma_theta * max_delta_theta,
                    }
                },
            )
    }

    /// Any parameters `is_valid` accepts: every float from 10⁻³⁰ to 10³⁰.
    fn any_valid_params() -> impl Strategy<Value = ProposalParams> {
        // Every field across the whole range the invariant allows, down to 10⁻³⁰.
        (
            1u8..=64,
            magnitude(-30.0, 1.0),
            magnitude(-30.0, 1.0),
            magnitude(-30.0, 0.49),
            magnitude(-2.99, 0.0),
            magnitude(-2.99, 0.0),
        )
            .prop_map(
                |(samples, delta_sigmas, max_delta_xy, max_delta_theta, fxy, ftheta)| {
                    ProposalParams {
                        samples,
                        delta_sigmas,
                        max_delta_xy,
                        max_delta_theta,
                        min_sigma_xy: (fxy * max_delta_xy).min(max_delta_xy),
                        min_sigma_theta: (ftheta * max_delta_theta).min(max_delta_theta),
                    }
                },
            )
    }

    fn params_strategy() -> impl Strategy<Value = ProposalParams> {
        prop_oneof![3 => usual_params(), 1 => any_valid_params()]
    }

    /// A positive semi-definite Hessian `2ᵏ · B Bᵀ` of rank 0 to 3, as a scan match gives, with
    /// `B` of small integers so that every entry is exact in `f32` and the matrix the code gets
    /// is PSD exactly (rounding a real product could make it slightly indefinite).
    fn psd_hessian(max_exp: i32) -> impl Strategy<Value = Matrix3<f32>> {
        (
            proptest::array::uniform9(-8i8..=8),
            0usize..=3,
            -8..=max_exp,
        )
            .prop_map(|(b, rank, k)| {
                let mut m = Matrix3::from_row_slice(&b.map(f32::from));
                for c in rank..3 {
                    m.set_column(c, &Vector3::zeros());
                }
                m * m.transpose() * libm::powf(2.0, k as f32)
            })
    }

    /// Any float: usual, huge, tiny, zero and non-finite.
    fn any_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            6 => -10.0f32..10.0,
            2 => (magnitude(-38.0, 38.0), any::<bool>())
                .prop_map(|(m, neg)| if neg { -m } else { m }),
            1 => prop_oneof![
                Just(f32::NAN),
                Just(f32::INFINITY),
                Just(f32::NEG_INFINITY),
                Just(0.0f32),
                Just(f32::MAX),
                Just(f32::MIN),
            ],
        ]
    }

    /// Any Hessian: a scan match's, or arbitrary entries (asymmetric, indefinite, non-finite).
    fn any_hessian() -> impl Strategy<Value = Matrix3<f32>> {
        prop_oneof![
            2 => psd_hessian(20),
            1 => proptest::array::uniform9(any_f32()).prop_map(|v| Matrix3::from_row_slice(&v)),
        ]
    }

    /// `‖L⁻¹ d‖` by forward substitution in `f64`.
    fn whitened_norm(l: &Matrix3<f32>, d: &[f32; 3]) -> f64 {
        let l = |r: usize, c: usize| f64::from(l[(r, c)]);
        let z0 = f64::from(d[0]) / l(0, 0);
        let z1 = (f64::from(d[1]) - l(1, 0) * z0) / l(1, 1);
        let z2 = (f64::from(d[2]) - l(2, 0) * z0 - l(2, 1) * z1) / l(2, 2);
        (z0 * z0 + z1 * z1 + z2 * z2).sqrt()
    }

    /// The 2-norm condition number of a matrix, in `f64`.
    fn condition(m: &Matrix3<f32>) -> f64 {
        let sv = m.map(f64::from).singular_values();
        sv.max() / sv.min()
    }

    /// Positive-definite by Sylvester's criterion, in `f64`.
    fn positive_definite(m: &Matrix3<f32>) -> bool {
        let a = |r: usize, c: usize| f64::from(m[(r, c)]);
        let d2 = a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0);
        let d3 = a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
            - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
            + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0));
        m.iter().all(|v| v.is_finite()) && a(0, 0) > 0.0 && d2 > 0.0 && d3 > 0.0
    }

    /// The region Algorithm 1 samples from: from the Hessian, or (as the filter falls back
    /// when that cannot be factored) the fixed ellipsoid of the floors.
    fn region_for(h: &Matrix3<f32>, p: &ProposalParams) -> SampleRegion {
        SampleRegion::from_hessian(h, p).unwrap_or_else(|| {
            SampleRegion::fixed(
                p.min_sigma_xy * p.delta_sigmas,
                p.min_sigma_theta * p.delta_sigmas,
                p,
            )
        })
    }

    proptest! {
        /// For any parameters of a configuration's magnitudes and any Hessian,
        /// `sample_offsets` writes `min(n_s, out.len())` offsets, the first the mode itself,
        /// every one finite and inside the region `‖L⁻¹ d‖ < δ` (checked in `f64`, to the
        /// rounding of `d = L z` in `f32`, which `L⁻¹` amplifies by the condition of `L`).
        #[test]
        fn sample_offsets_stay_in_the_region(
            p in usual_params(),
            h in any_hessian(),
            len in 0usize..=MAX_PROPOSAL_SAMPLES + 2,
            seed in any::<u64>(),
        ) {
            let region = region_for(&h, &p);
            let l = region.shape;
            prop_assume!(l.iter().all(|v| v.is_finite()) && (0..3).all(|i| l[(i, i)] > 0.0));
            let mut out = std::vec![[f32::NAN; 3]; len];
            let mut rng = SlamRng::from_seed(seed);
            let n = sample_offsets(&p, &region, &mut rng, &mut out);
            prop_assert_eq!(n, usize::from(p.samples).min(len));
            if n > 0 {
                prop_assert_eq!(out[0], [0.0; 3]);
            }
            let delta = f64::from(p.delta_sigmas);
            let tol = 1e-5 + 6.0 * f64::from(f32::EPSILON) * condition(&l);
            for d in &out[..n] {
                prop_assert!(d.iter().all(|v| v.is_finite()), "{:?}", d);
                let r = whitened_norm(&l, d);
                prop_assert!(r <= delta * (1.0 + tol), "{} > δ = {}: {:?}, {:?}", r, delta, d, l);
            }
            // What is past `n` is not written.
            prop_assert!(out[n..].iter().all(|d| d.iter().all(|v| v.is_nan())));
        }

        /// The same finiteness for every parameter set `is_valid` accepts.
        #[test]
        fn sample_offsets_are_finite_for_any_valid_params(
            p in any_valid_params(),
            h in any_hessian(),
            seed in any::<u64>(),
        ) {
            // Failing input: ProposalParams { samples: 2, delta_sigmas: 1e26, max_delta_xy: 1,
            // max_delta_theta: 1, min_sigma_xy: 1e18, min_sigma_theta: 1 } with a zero Hessian:
            // `from_hessian` gives the finite shape diag(1e18, 1e18, 1) and `sample_offsets`
            // (seed 0) writes [−∞, −∞, −5.1e25], because ‖z‖ reaches δ = 1e26 and L z
            // overflows. Nothing in `is_valid` (or `SlamConfig::validate`) bounds δ · ‖L‖.
            let region = region_for(&h, &p);
            let l = region.shape;
            prop_assume!(l.iter().all(|v| v.is_finite()) && (0..3).all(|i| l[(i, i)] > 0.0));
            let mut out = [[0.0f32; 3]; MAX_PROPOSAL_SAMPLES];
            let mut rng = SlamRng::from_seed(seed);
            let n = sample_offsets(&p, &region, &mut rng, &mut out);
            for d in &out[..n] {
                prop_assert!(d.iter().all(|v| v.is_finite()), "{:?} from {:?}", d, p);
            }
        }

        /// From a scan match's (positive semi-definite) Hessian, the region is a lower-triangular
        /// factor with a positive diagonal, its `log_volume` is `ln det L`, and each axis's
        /// variance lies between the floor and the cap: `floor² ≤ (L Lᵀ)ᵢᵢ ≤ (max_δ/δ)² + floor²`.
        #[test]
        fn region_is_floored_and_capped(p in usual_params(), h in psd_hessian(4)) {
            let r = SampleRegion::from_hessian(&h, &p).unwrap();
            let l = r.shape;
            prop_assert!(l.iter().all(|v| v.is_finite()));
            prop_assert!(l.m12 == 0.0 && l.m13 == 0.0 && l.m23 == 0.0, "{:?}", l);
            prop_assert!(l.m11 > 0.0 && l.m22 > 0.0 && l.m33 > 0.0);
            let want = (f64::from(l.m11) * f64::from(l.m22) * f64::from(l.m33)).ln();
            prop_assert!((f64::from(r.log_volume) - want).abs() <= 1e-5 * (1.0 + want.abs()));
            let c = l * l.transpose();
            let floors = [p.min_sigma_xy, p.min_sigma_xy, p.min_sigma_theta];
            let caps = [p.max_delta_xy, p.max_delta_xy, p.max_delta_theta]
                .map(|m| f64::from(m) / f64::from(p.delta_sigmas));
            // `f32` inverts `H + diag(1/cap²)`, whose condition is about ‖H‖·cap²: the
            // weakest direction is known to that many ε.
            let weakest = caps.iter().map(|&k| 1.0 / (k * k)).fold(f64::INFINITY, f64::min);
            let norm = h.iter().map(|v| f64::from(v.abs())).sum::<f64>();
            let tol = 1e-4 + 20.0 * f64::from(f32::EPSILON) * (1.0 + norm / weakest);
            for i in 0..3 {
                let (v, f, k) = (f64::from(c[(i, i)]), f64::from(floors[i]), caps[i]);
                let (lo, hi) = (f * f, k * k + f * f);
                prop_assert!(v >= lo * (1.0 - 1e-3), "axis {}: {} below the floor {}", i, v, lo);
                prop_assert!(v <= hi * (1.0 + tol), "axis {}: {} above the cap {}", i, v, hi);
            }
        }

        /// For any Hessian at all (asymmetric, indefinite, NaN, ±∞) and any valid parameters,
        /// `from_hessian` gives `None` or a usable region: finite lower-triangular factor,
        /// positive diagonal, finite `log_volume`.
        #[test]
        fn region_is_usable_or_none(p in params_strategy(), h in any_hessian()) {
            if let Some(r) = SampleRegion::from_hessian(&h, &p) {
                let l = r.shape;
                prop_assert!(l.iter().all(|v| v.is_finite()), "{:?}", l);
                prop_assert!(l.m12 == 0.0 && l.m13 == 0.0 && l.m23 == 0.0);
                prop_assert!(l.m11 > 0.0 && l.m22 > 0.0 && l.m33 > 0.0, "{:?}", l);
                prop_assert!(r.log_volume.is_finite());
            }
        }

        /// `log_mean_exp` is `ln((1/n) Σ exp vⱼ)` (computed naively in `f64`, where that is
        /// finite), over all `n` entries with −∞ counting as a zero term.
        #[test]
        fn log_mean_exp_equals_the_naive_formula(
            values in proptest::collection::vec(
                prop_oneof![8 => -60.0f32..60.0, 1 => Just(f32::NEG_INFINITY)],
                1..=MAX_PROPOSAL_SAMPLES,
            ),
        ) {
            let sum: f64 = values.iter().map(|&v| f64::from(v).exp()).sum();
            let naive = (sum / values.len() as f64).ln();
            match log_mean_exp(&values) {
                Some(r) => {
                    prop_assert!(naive.is_finite());
                    let err = (f64::from(r) - naive).abs();
                    prop_assert!(err <= 1e-5 * (1.0 + naive.abs()), "{} vs {}", r, naive);
                }
                None => prop_assert!(values.iter().all(|v| *v == f32::NEG_INFINITY)),
            }
        }

        /// For any input, `log_mean_exp` is `None` exactly when no entry is finite, and is never
        /// NaN or infinite otherwise: it lies between `max + ln(1/n)` and
        /// `max + ln(finite/n)`, `max` the largest finite entry (NaN and ±∞ ignored, as
        /// documented), whatever the magnitudes.
        #[test]
        fn log_mean_exp_is_finite_and_bounded(
            values in proptest::collection::vec(any_f32(), 0..=MAX_PROPOSAL_SAMPLES),
        ) {
            let finite: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
            let got = log_mean_exp(&values);
            if finite.is_empty() {
                prop_assert_eq!(got, None);
                return Ok(());
            }
            let r = f64::from(got.unwrap());
            prop_assert!(r.is_finite());
            let max = f64::from(finite.iter().copied().fold(f32::NEG_INFINITY, f32::max));
            let n = values.len() as f64;
            let lo = max + (1.0 / n).ln();
            let hi = max + (finite.len() as f64 / n).ln();
            let tol = 1e-6 * max.abs() + 1e-5;
            prop_assert!(r >= lo - tol && r <= hi + tol, "{} not in [{}, {}]", r, lo, hi);
        }

        /// For any mode, offsets and log-likelihoods (NaN, ±∞, huge and tiny included) and any
        /// valid parameters, `fit` gives `None` or a usable proposal: covariance exactly
        /// symmetric, finite, at least the floor on each axis, with a finite Cholesky factor
        /// (positive diagonal) that reproduces it; a valid mean; a finite normaliser; draws that
        /// are valid poses. With no finite log-likelihood it gives `None`.
        #[test]
        fn fit_gives_a_usable_proposal_or_none(
            p in params_strategy(),
            mode in (any_f32(), any_f32(), any_f32()),
            samples in proptest::collection::vec(
                (prop_oneof![
                    4 => (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0),
                    1 => (any_f32(), any_f32(), any_f32()),
                 ],
                 prop_oneof![4 => -100.0f32..10.0, 1 => any_f32()]),
                0..=MAX_PROPOSAL_SAMPLES,
            ),
            log_volume in prop_oneof![4 => -30.0f32..5.0, 1 => any_f32()],
        ) {
            let mode = Pose2::new(mode.0, mode.1, mode.2);
            prop_assume!(mode.is_valid());
            let offsets: Vec<[f32; 3]> = samples.iter().map(|s| [s.0 .0, s.0 .1, s.0 .2]).collect();
            let ll: Vec<f32> = samples.iter().map(|s| s.1).collect();
            let got = GaussianProposal::fit(&mode, &offsets, &ll, log_volume, &p);
            let Some(g) = got else {
                return Ok(());
            };
            prop_assert!(ll.iter().any(|v| v.is_finite()));
            let c = g.covariance;
            prop_assert_eq!(c, c.transpose());
            prop_assert!(c.iter().all(|v| v.is_finite()));
            let floors = [p.min_sigma_xy, p.min_sigma_xy, p.min_sigma_theta];
            for i in 0..3 {
                prop_assert!(c[(i, i)] >= floors[i] * floors[i] * (1.0 - 1e-5));
            }
            let l = g.chol;
            prop_assert!(l.iter().all(|v| v.is_finite()));
            prop_assert!(l.m12 == 0.0 && l.m13 == 0.0 && l.m23 == 0.0);
            prop_assert!(l.m11 > 0.0 && l.m22 > 0.0 && l.m33 > 0.0, "{:?}", l);
            let back = l * l.transpose();
            for i in 0..3 {
                for j in 0..3 {
                    // In f64: the product of two tiny variances underflows f32.
                    let scale = (f64::from(c[(i, i)]) * f64::from(c[(j, j)])).sqrt();
                    let err = f64::from((back[(i, j)] - c[(i, j)]).abs());
                    prop_assert!(err <= 1e-4 * scale, "{:?} vs {:?}", back, c);
                }
            }
            prop_assert!(g.mean.is_valid());
            prop_assert!(g.log_normalizer.is_finite());
            // A draw is a valid pose wherever mean plus a few deviations stays inside `f32`.
            let spread = l.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            if g.mean.x.abs().max(g.mean.y.abs()) < 1e37 && spread < 1e36 {
                let mut rng = SlamRng::from_seed(1);
                prop_assert!(g.draw(&mut rng).is_valid());
            }
        }

        /// Where the floors are not lost to `f32` next to the samples' spread (offsets within a
        /// thousand floors, as the sample region's cap and floor keep them in the committed
        /// configuration), the fit fails only for want of a finite log-likelihood, `Σ_t` is
        /// positive-definite (checked in `f64`), the mean lies in the box of the samples that
        /// carry weight, and the normaliser `max + ln(Σ wⱼ / n) + ln V` lies within
        /// `[max − ln n, max] + ln V`.
        #[test]
        fn fit_of_ordinary_samples_is_a_floored_weighted_gaussian(
            p in usual_params(),
            spread in magnitude(0.0, 3.0),
            mode in (-100.0f32..100.0, -100.0f32..100.0, -3.0f32..3.0),
            samples in proptest::collection::vec(
                ((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0),
                 prop_oneof![
                     6 => -50.0f32..10.0,
                     1 => Just(f32::NEG_INFINITY),
                     1 => Just(f32::NAN),
                 ]),
                1..=MAX_PROPOSAL_SAMPLES,
            ),
            log_volume in -30.0f32..5.0,
        ) {
            let mode = Pose2::new(mode.0, mode.1, mode.2);
            let (sxy, st) = (spread * p.min_sigma_xy, spread * p.min_sigma_theta);
            let offsets: Vec<[f32; 3]> =
                samples.iter().map(|s| [s.0 .0 * sxy, s.0 .1 * sxy, s.0 .2 * st]).collect();
            let ll: Vec<f32> = samples.iter().map(|s| s.1).collect();
            let got = GaussianProposal::fit(&mode, &offsets, &ll, log_volume, &p);
            let weighted: Vec<&[f32; 3]> = offsets
                .iter()
                .zip(&ll)
                .filter(|(_, l)| l.is_finite())
                .map(|(o, _)| o)
                .collect();
            if weighted.is_empty() {
                prop_assert!(got.is_none());
                return Ok(());
            }
            let g = got.unwrap();
            prop_assert!(positive_definite(&g.covariance), "{:?}", g.covariance);
            for (k, m) in [(0usize, g.mean.x - mode.x), (1, g.mean.y - mode.y)] {
                let lo = weighted.iter().map(|o| o[k]).fold(f32::INFINITY, f32::min);
                let hi = weighted.iter().map(|o| o[k]).fold(f32::NEG_INFINITY, f32::max);
                let tol = 1e-6 * (1.0 + mode.x.abs().max(mode.y.abs())) + 1e-5 * (hi - lo);
                let inside = m >= lo - tol && m <= hi + tol;
                prop_assert!(inside, "{}: {} not in [{}, {}]", k, m, lo, hi);
            }
            let finite = ll.iter().copied().filter(|v| v.is_finite());
            let max = f64::from(finite.fold(f32::NEG_INFINITY, f32::max));
            let n = ll.len() as f64;
            let v = f64::from(log_volume);
            let ln = f64::from(g.log_normalizer);
            let (lo, hi) = (max - n.ln() + v - 1e-4, max + v + 1e-4);
            prop_assert!(ln >= lo && ln <= hi, "{} for max {} n {} V {}", ln, max, n, v);
        }

        /// The module's promise that "a very peaked likelihood cannot make it singular", for
        /// every floor `is_valid` accepts and offsets anywhere within the sampling radii.
        #[test]
        fn a_peaked_likelihood_cannot_make_the_covariance_singular(
            p in usual_params(),
            samples in proptest::collection::vec(
                ((-0.5f32..0.5, -0.5f32..0.5, -0.2f32..0.2), -50.0f32..10.0),
                1..=MAX_PROPOSAL_SAMPLES,
            ),
        ) {
            // Failing inputs (shrunk by proptest): ProposalParams { samples: 1, delta_sigmas:
            // 0.5, max_delta_xy: 0.01, max_delta_theta: 0.01, min_sigma_xy: 1.0383645e-5,
            // min_sigma_theta: 0.01 } with the two samples ([−0.222818, −0.4370569, 0],
            // 2.7984388) and ([0.3277208, 0, 0], 6.601354), mode identity, log_volume 0: `fit`
            // gives None (the weighted covariance of two points is rank one and the floor,
            // 1.1e-10, is below f32's resolution of its 1e-2 entries, so Cholesky fails).
            // With min_sigma_xy = 2.342988e-20 (from `any_valid_params`), delta_sigmas 1, the
            // samples ([0.34975418, 0, 0], 0) and ([−0.2308604, −0.3894434, 0], −25.923855)
            // give Some with covariance [[1.858612e-12, 1.2466519e-12], [1.2466519e-12,
            // 8.3618355e-13]] in x, y, whose determinant is negative: not positive-definite,
            // though the doc of `GaussianProposal::covariance` says it is.
            // Offsets within the sampling radii, as `sample_offsets` draws them.
            let offsets: Vec<[f32; 3]> = samples
                .iter()
                .map(|s| {
                    [
                        2.0 * s.0 .0 * p.max_delta_xy,
                        2.0 * s.0 .1 * p.max_delta_xy,
                        5.0 * s.0 .2 * p.max_delta_theta,
                    ]
                })
                .collect();
            let ll: Vec<f32> = samples.iter().map(|s| s.1).collect();
            let got = GaussianProposal::fit(&Pose2::IDENTITY, &offsets, &ll, 0.0, &p);
            let Some(g) = got else {
                return Err(TestCaseError::fail(std::format!("no proposal for {:?}", p)));
            };
            prop_assert!(positive_definite(&g.covariance), "{:?}", g.covariance);
        }
    }
}
