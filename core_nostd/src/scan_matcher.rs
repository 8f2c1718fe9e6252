//! The mode search of Eq. (8): `x_t* = argmax_x Pr(x | M_{t−1}, x_t⁺, z_t, o_t)`.
//!
//! The objective is the negative log of the three factors of the proposal's target (Eqs. 5, 9):
//!
//! * the scan: every matchable beam endpoint `p_b` (robot frame, weight `w_b`) should land on an
//!   occupied cell of the smooth occupancy map `M` (bilinear on the coarse levels, a cubic
//!   B-spline on the finest, so the gradient is continuous where Gauss–Newton converges; Hector
//!   SLAM climbs a bilinear map the same way): `E_z = λ_z Σ_b w_b · ½ (1 − M(x ⊕ p_b))²`, with `λ_z` the scan's weight (the
//!   beams of one scan are not independent, so their joint log-likelihood is tempered, as
//!   GMapping's gain does);
//! * the text: every observation associated with a landmark contributes
//!   `E_o = λ_o · ½ yᵀ Q⁻¹ y` (Eqs. 15–16) at the pose of its capture time;
//! * the motion prior around `x_t⁺`: `½ eᵀ Λ e`.
//!
//! It is minimised by a correlative search (Olson's brute force) on the coarsest level needed
//! for the prior's width, then Levenberg–Marquardt down a coarse-to-fine pyramid of the map
//! (coarse cells take the largest log-odds of their block, so walls survive). The search fails — and Algorithm
//! 1 falls back to the motion model — when too few beams fall on known map, when the result is
//! not finite, or when it moved further than a stated bound from `x_t⁺`.

use crate::context_ekf::{ContextEkf, RangeBearing};
use crate::geometry::{Pose2, wrap_angle};
use crate::motion_model::{LN_TWO_PI, world_error};
use crate::occupancy_grid::{GridReader, MAX_LEVELS, UNKNOWN_MATCH_PROBABILITY};
use nalgebra::{Matrix3, Vector2, Vector3};

/// A beam endpoint in the robot frame, with the beam's weight in (0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MatchPoint {
    /// Endpoint in the robot frame (m).
    pub p: [f32; 2],
    /// Weight in (0, 1].
    pub w: f32,
}

/// A text observation associated with a landmark, as a term of the objective.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextTerm {
    /// Pose of capture time in the frame of the pose being estimated (from odometry).
    pub delta: Pose2,
    /// The measurement.
    pub z: RangeBearing,
    /// The landmark it is associated with.
    pub landmark: ContextEkf,
}

/// Parameters of the mode search.
///
/// Invariant: `max_iterations ≥ 1`, weights finite and ≥ 0, fractions in [0, 1], bounds finite
/// and > 0. Checked by [`MatcherParams::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct MatcherParams {
    /// Levenberg–Marquardt iterations per level.
    pub max_iterations: u8,
    /// `λ_z`: weight of the scan's log-likelihood.
    pub scan_weight: f32,
    /// `λ_o`: weight of the text log-likelihood.
    pub text_weight: f32,
    /// Fewer beams than this fraction of the matchable ones on known map: failure.
    pub min_known_fraction: f32,
    /// Fewer known beams than this: failure.
    pub min_known_points: u16,
    /// A mode further than this from `x_t⁺` is a failure (m).
    pub max_correction_xy: f32,
    /// A mode turned further than this from `x_t⁺` is a failure (rad).
    pub max_correction_theta: f32,
    /// Half-width of the correlative search window in standard deviations of the motion
    /// prior; 0 disables the search.
    pub search_sigmas: f32,
    /// Smallest half-width of the correlative search in position (m), however small the motion
    /// prior: wide enough to pull a drifted particle back onto the map it made on an earlier
    /// visit (the motion prior in the score keeps it from jumping without cause).
    pub search_min_xy_m: f32,
    /// The same in heading (rad).
    pub search_min_theta_rad: f32,
    /// Beams longer than this are not matched (m). It must stay below the mapping range
    /// (`grid.max_usable_range_m`): the map then reaches past every matched endpoint. Were the
    /// two equal, the farthest endpoints of every new scan would land just beyond where the map
    /// of the previous scans ends — and pull the match back toward the known part of the wall,
    /// a lag that adds up along every corridor.
    pub max_range_m: f32,
    /// Hits whose incidence on their surface exceeds this (rad from the normal, judged from the
    /// neighbouring endpoints; see `LaserScan::is_grazing`) and whose neighbours land more
    /// than two cells away are not matched (they are still mapped); π/2 matches every hit.
    ///
    /// Measured trade (README, "Corner-poor corridors"): at 75° a corridor three times the
    /// lidar's reach no longer makes the filter diverge (23 m → 1.06 m RMSE with text), and
    /// Intel gains (median 0.055 → 0.040 m), but ACES loses (0.039 → 0.085 m) and at GMapping's
    /// 1 m gates three Intel seeds of eight diverge; so the committed configuration keeps π/2.
    pub max_incidence_rad: f32,
}

impl MatcherParams {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        self.max_iterations >= 1
            && self.scan_weight.is_finite()
            && self.scan_weight >= 0.0
            && self.text_weight.is_finite()
            && self.text_weight >= 0.0
            && (0.0..=1.0).contains(&self.min_known_fraction)
            && pos(self.max_correction_xy)
            && pos(self.max_correction_theta)
            && self.search_sigmas.is_finite()
            && self.search_sigmas >= 0.0
            && pos(self.max_range_m)
            && self.search_min_xy_m.is_finite()
            && self.search_min_xy_m >= 0.0
            && self.search_min_theta_rad.is_finite()
            && self.search_min_theta_rad >= 0.0
            && self.max_incidence_rad > 0.0
            && self.max_incidence_rad <= core::f32::consts::FRAC_PI_2
    }
}

/// Why the mode search failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatchFailure {
    /// Too few beams on known map (an empty map, or the robot drove into the unknown).
    NotEnoughOverlap,
    /// The optimiser produced a non-finite pose or cost.
    NotFinite,
    /// The mode is further from `x_t⁺` than the configured bound.
    TooFar,
}

/// A successful mode search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchResult {
    /// `x_t*`.
    pub pose: Pose2,
    /// The objective at the mode.
    pub cost: f32,
    /// Accepted iterations over all levels.
    pub iterations: u32,
    /// Objective evaluations over all levels (each is one pass over the beams).
    pub evaluations: u32,
    /// Beams on known map at the mode (fine level).
    pub known_points: u32,
    /// Gauss–Newton Hessian of the objective at the mode (fine level, prior and text
    /// included): the information of the Laplace approximation of the target there.
    pub hessian: Matrix3<f32>,
}

/// The motion prior: `x_t⁺` and the information matrix of the world-frame error.
#[derive(Clone, Copy, Debug)]
pub struct MotionPrior {
    /// `x_t⁺`.
    pub mean: Pose2,
    /// Inverse covariance of `(x − x⁺, y − y⁺, θ − θ⁺)`.
    pub information: Matrix3<f32>,
    /// Standard deviations of the prior in position (m) and heading (rad): they size the
    /// correlative search window.
    pub sigma_xy: f32,
    /// Heading standard deviation (rad).
    pub sigma_theta: f32,
}

/// Largest half-width of the correlative search in translation, in cells of the level searched.
pub const SEARCH_MAX_STEPS_XY: i32 = 2;
/// Largest half-width of the correlative search in rotation, in angular steps.
pub const SEARCH_MAX_STEPS_THETA: i32 = 15;

#[derive(Clone, Copy)]
struct Eval {
    cost: f32,
    g: Vector3<f32>,
    h: Matrix3<f32>,
    known: u32,
}

/// The objective of Eq. (8) for one particle.
pub struct Objective<'o, 'g, 'a> {
    /// The particle's map pyramid, finest first; the search runs from the coarsest present
    /// level down to level 0.
    pub grids: [Option<GridReader<'g, 'a>>; MAX_LEVELS],
    /// Matchable beam endpoints.
    pub points: &'o [MatchPoint],
    /// Associated text observations.
    pub texts: &'o [TextTerm],
    /// Search parameters.
    pub params: &'o MatcherParams,
}

impl Objective<'_, '_, '_> {
    fn evaluate(&self, level: u32, x: &Pose2, prior: Option<&MotionPrior>) -> Eval {
        let grid = self.grids.get(level as usize).copied().flatten();
        let (s, c) = libm::sincosf(x.theta);
        let mut cost = 0.0f32;
        let mut known = 0u32;
        let lz = self.params.scan_weight;
        // Upper triangle of H and g, accumulated by hand (the hot loop).
        let (mut h11, mut h12, mut h13, mut h22, mut h23, mut h33) =
            (0.0f32, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut g1, mut g2, mut g3) = (0.0f32, 0.0, 0.0);
        for mp in self.points {
            let [px, py] = mp.p;
            let wx = x.x + c * px - s * py;
            let wy = x.y + s * px + c * py;
            let (m, dmx, dmy, is_known) = match (level, grid) {
                (0, Some(g)) => g.spline([wx, wy]),
                (_, Some(g)) => g.interpolate([wx, wy]),
                (_, None) => (UNKNOWN_MATCH_PROBABILITY, 0.0, 0.0, false),
            };
            if is_known {
                known = known.saturating_add(1);
            }
            let r = 1.0 - m;
            let w = lz * mp.w;
            cost += 0.5 * w * r * r;
            // ∂r/∂x = −∇M · ∂(x ⊕ p)/∂x.
            let dth = dmx * (-s * px - c * py) + dmy * (c * px - s * py);
            let (j1, j2, j3) = (-dmx, -dmy, -dth);
            let wr = w * r;
            g1 += j1 * wr;
            g2 += j2 * wr;
            g3 += j3 * wr;
            let (wj1, wj2) = (w * j1, w * j2);
            h11 += wj1 * j1;
            h12 += wj1 * j2;
            h13 += wj1 * j3;
            h22 += wj2 * j2;
            h23 += wj2 * j3;
            h33 += w * j3 * j3;
        }
        let mut g = Vector3::new(g1, g2, g3);
        let mut h = Matrix3::new(h11, h12, h13, h12, h22, h23, h13, h23, h33);
        let lo = self.params.text_weight;
        for t in self.texts {
            if let Some((y, jy, q_inv)) = text_residual(t, x) {
                let qy = q_inv * y;
                cost += 0.5 * lo * y.dot(&qy);
                g += jy.transpose() * qy * lo;
                h += jy.transpose() * q_inv * jy * lo;
            }
        }
        if let Some(p) = prior {
            let e = world_error(x, &p.mean);
            let e = Vector3::new(e[0], e[1], e[2]);
            let ie = p.information * e;
            cost += 0.5 * e.dot(&ie);
            g += ie;
            h += p.information;
        }
        Eval { cost, g, h, known }
    }

    /// `(ln Pr(z | M, x) · λ_z, ln Pr(o | K, x) · λ_o)` on the fine map, for the associated
    /// text terms only (the caller adds the constant of the unassociated ones).
    #[must_use]
    pub fn log_likelihood(&self, x: &Pose2) -> (f32, f32) {
        let (s, c) = libm::sincosf(x.theta);
        let mut ez = 0.0f32;
        let fine = self.grids.first().copied().flatten();
        for mp in self.points {
            let [px, py] = mp.p;
            let p = [x.x + c * px - s * py, x.y + s * px + c * py];
            let m = fine.map_or(UNKNOWN_MATCH_PROBABILITY, |g| g.spline(p).0);
            let r = 1.0 - m;
            ez += 0.5 * mp.w * r * r;
        }
        let mut lo = 0.0f32;
        for t in self.texts {
            if let Some((y, _, q_inv)) = text_residual(t, x) {
                let det_q_inv = q_inv.determinant();
                lo += -0.5 * y.dot(&(q_inv * y)) + 0.5 * libm::logf(det_q_inv) - LN_TWO_PI;
            }
        }
        (-self.params.scan_weight * ez, self.params.text_weight * lo)
    }

    /// Eq. (8): the mode, searched from `init` with the motion prior.
    pub fn find_mode(
        &self,
        init: &Pose2,
        prior: &MotionPrior,
    ) -> Result<MatchResult, MatchFailure> {
        let p = self.params;
        let matchable = u32::try_from(self.points.len()).unwrap_or(u32::MAX);
        let start = self.evaluate(0, init, Some(prior));
        let need = (p.min_known_fraction * matchable as f32).max(f32::from(p.min_known_points));
        if (start.known as f32) < need {
            return Err(MatchFailure::NotEnoughOverlap);
        }
        let available = self.grids.iter().take_while(|g| g.is_some()).count().max(1) as u32;
        let levels = self.levels_needed(available, prior);
        let (mut x, searched) = self.correlative_search(levels.saturating_sub(1), init, prior);
        let mut iterations = 0u32;
        let mut evaluations = 1u32.saturating_add(searched);
        let mut final_eval = start;
        for level in (0..levels).rev() {
            let mut cur = if level == 0 && iterations == 0 && searched == 0 {
                start
            } else {
                evaluations = evaluations.saturating_add(1);
                self.evaluate(level, &x, Some(prior))
            };
            let mut damping = 1e-3f32;
            // Coarse levels only bring the pose into the fine basin: a few iterations suffice.
            let max_it = if level == 0 {
                p.max_iterations
            } else {
                p.max_iterations.min(4)
            };
            for _ in 0..max_it {
                let mut a = cur.h;
                a.m11 += damping * a.m11.max(1e-6) + 1e-9;
                a.m22 += damping * a.m22.max(1e-6) + 1e-9;
                a.m33 += damping * a.m33.max(1e-6) + 1e-9;
                let Some(ch) = a.cholesky() else {
                    damping *= 10.0;
                    continue;
                };
                let step = ch.solve(&(-cur.g));
                if !(step.x.is_finite() && step.y.is_finite() && step.z.is_finite()) {
                    return Err(MatchFailure::NotFinite);
                }
                let cand = Pose2::new(x.x + step.x, x.y + step.y, x.theta + step.z);
                let e = self.evaluate(level, &cand, Some(prior));
                evaluations = evaluations.saturating_add(1);
                if e.cost.is_finite() && e.cost <= cur.cost {
                    let decrease = cur.cost - e.cost;
                    x = cand;
                    cur = e;
                    iterations = iterations.saturating_add(1);
                    damping = (damping * 0.3).max(1e-7);
                    // Sub-millimetre steps: the proposal's samples refine the rest.
                    let tiny_step =
                        libm::hypotf(step.x, step.y) < 5e-4 && libm::fabsf(step.z) < 2e-4;
                    if tiny_step || decrease <= 1e-4 * cur.cost.max(1e-6) {
                        break;
                    }
                } else {
                    // A rejected step near the optimum is rounding noise; three in a row end
                    // the level.
                    damping *= 10.0;
                    if damping > 1.0 {
                        break;
                    }
                }
            }
            final_eval = cur;
        }
        if !(x.is_valid() && final_eval.cost.is_finite()) {
            return Err(MatchFailure::NotFinite);
        }
        let d = world_error(&x, &prior.mean);
        if libm::hypotf(d[0], d[1]) > p.max_correction_xy
            || libm::fabsf(d[2]) > p.max_correction_theta
        {
            return Err(MatchFailure::TooFar);
        }
        Ok(MatchResult {
            pose: x,
            cost: final_eval.cost,
            iterations,
            evaluations,
            known_points: final_eval.known,
            hessian: final_eval.h,
        })
    }
}

impl Objective<'_, '_, '_> {
    /// How many pyramid levels the search needs: the fine level, and coarser ones until a cell
    /// covers twice the prior's uncertainty at a beam endpoint `σ_xy + σ_θ · r` (`r` = 5 m). A
    /// small prior (frequent updates) matches on the fine levels only; a large one (long update
    /// intervals) starts coarse, where the basin is wide.
    fn levels_needed(&self, available: u32, prior: &MotionPrior) -> u32 {
        let Some(fine) = self.grids.first().copied().flatten() else {
            return 1;
        };
        let reach = 2.0 * (prior.sigma_xy + 5.0 * prior.sigma_theta);
        let mut cell = fine.layout().resolution();
        let mut levels = 1u32;
        while levels < available && cell < reach {
            cell *= 2.0;
            levels = levels.saturating_add(1);
        }
        levels
    }

    /// Correlative search (Olson's brute force, on one level of the pyramid): every pose on a
    /// grid of ±`search_sigmas`·σ of the motion prior — translation in cells of `level`, rotation in steps that
    /// move a beam at the median range by one cell, each half-width capped by
    /// [`SEARCH_MAX_STEPS_XY`] / [`SEARCH_MAX_STEPS_THETA`] — is scored by the objective with
    /// nearest-cell lookups, and the best is the start of the local search. A small prior skips
    /// it. This is what lets the mode search recover from the large odometry errors of long
    /// update intervals. Returns the start and the number of candidates scored (in units of one
    /// pass over the beams).
    fn correlative_search(&self, level: u32, init: &Pose2, prior: &MotionPrior) -> (Pose2, u32) {
        let Some(grid) = self.grids.get(level as usize).copied().flatten() else {
            return (*init, 0);
        };
        let cell = grid.layout().resolution();
        // Median range of the beams, from a bounded sample, for the angular step.
        let mut sample = [0.0f32; 64];
        let stride = self
            .points
            .len()
            .checked_div(sample.len())
            .unwrap_or(1)
            .max(1);
        let mut n_sample = 0usize;
        for (slot, mp) in sample.iter_mut().zip(self.points.iter().step_by(stride)) {
            *slot = libm::hypotf(mp.p[0], mp.p[1]);
            n_sample = n_sample.saturating_add(1);
        }
        let used = sample.get_mut(..n_sample).unwrap_or(&mut []);
        // Insertion sort of at most 64 values: `sort_unstable_by` keeps a panic path for an
        // inconsistent order (the optimiser cannot see that `total_cmp` is total).
        insertion_sort(used);
        let median = used.get(n_sample / 2).copied().unwrap_or(1.0).max(1.0);
        let d_theta = cell / median;
        let steps = |half: f32, step: f32, cap: i32| -> i32 {
            let n = libm::floorf(half / step + 0.5);
            if n.is_finite() && n > 0.0 {
                (n as i32).min(cap)
            } else {
                0
            }
        };
        let k = self.params.search_sigmas;
        let half_xy = (k * prior.sigma_xy).max(self.params.search_min_xy_m);
        let half_th = (k * prior.sigma_theta).max(self.params.search_min_theta_rad);
        let n_xy = steps(half_xy, cell, SEARCH_MAX_STEPS_XY);
        let n_th = steps(half_th, d_theta, SEARCH_MAX_STEPS_THETA);
        if n_xy == 0 && n_th == 0 {
            return (*init, 0);
        }
        const SIDE: usize = (2 * SEARCH_MAX_STEPS_XY + 1) as usize;
        // n_xy ≤ SEARCH_MAX_STEPS_XY, so the side fits the arrays.
        let side = (n_xy as usize)
            .saturating_mul(2)
            .saturating_add(1)
            .min(SIDE);
        let shift = |i: usize| (i as f32 - n_xy as f32) * cell;
        let lz = self.params.scan_weight;
        let mut best = (f32::INFINITY, *init);
        let mut candidates = 0u32;
        for kt in n_th.saturating_neg()..=n_th {
            let theta = init.theta + kt as f32 * d_theta;
            let (s, c) = libm::sincosf(theta);
            let mut cost = [[0.0f32; SIDE]; SIDE];
            for mp in self.points {
                let [px, py] = mp.p;
                let wx = init.x + c * px - s * py;
                let wy = init.y + s * px + c * py;
                for (iy, row) in cost.iter_mut().enumerate().take(side) {
                    let dy = shift(iy);
                    for (ix, acc) in row.iter_mut().enumerate().take(side) {
                        let dx = shift(ix);
                        let pr = grid
                            .layout()
                            .cell_of([wx + dx, wy + dy])
                            .map_or(UNKNOWN_MATCH_PROBABILITY, |(cx, cy)| {
                                grid.probability(cx, cy)
                            });
                        let r = 1.0 - pr;
                        *acc += 0.5 * lz * mp.w * r * r;
                    }
                }
            }
            for (iy, row) in cost.iter().enumerate().take(side) {
                for (ix, acc) in row.iter().enumerate().take(side) {
                    let cand = Pose2::new(init.x + shift(ix), init.y + shift(iy), theta);
                    let e = world_error(&cand, &prior.mean);
                    let e = Vector3::new(e[0], e[1], e[2]);
                    let total = acc + 0.5 * e.dot(&(prior.information * e));
                    candidates = candidates.saturating_add(1);
                    if total < best.0 {
                        best = (total, cand);
                    }
                }
            }
        }
        (best.1, candidates)
    }
}

/// The residual `y = z − h(κ, x ⊕ δ)` of a text term, its Jacobian with respect to `x`, and
/// `Q⁻¹` (Eqs. 15–16), at pose `x`. `None` when degenerate.
fn text_residual(
    t: &TextTerm,
    x: &Pose2,
) -> Option<(
    Vector2<f32>,
    nalgebra::Matrix2x3<f32>,
    nalgebra::Matrix2<f32>,
)> {
    let capture = x.compose(&t.delta);
    let inn = t.landmark.innovation(&capture, &t.z)?;
    // ∂(x ⊕ δ)/∂x.
    let (s, c) = libm::sincosf(x.theta);
    let dp = Matrix3::new(
        1.0,
        0.0,
        -s * t.delta.x - c * t.delta.y,
        0.0,
        1.0,
        c * t.delta.x - s * t.delta.y,
        0.0,
        0.0,
        1.0,
    );
    // y = z − h, so ∂y/∂x = −∂h/∂p · ∂p/∂x.
    let jy = -(inn.j_pose * dp);
    let y = Vector2::new(inn.residual.x, wrap_angle(inn.residual.y));
    Some((y, jy, inn.q_inv))
}

/// Sorts `v` ascending by `f32::total_cmp`, in place. Quadratic: only for short slices (the
/// scan matcher's sample of at most 64 ranges). No panic path: every index is checked.
fn insertion_sort(v: &mut [f32]) {
    for i in 1..v.len() {
        let Some(&x) = v.get(i) else { break };
        let mut j = i;
        while j > 0 {
            let prev = j.saturating_sub(1);
            let Some(&a) = v.get(prev) else { break };
            if a.total_cmp(&x).is_le() {
                break;
            }
            if let Some(slot) = v.get_mut(j) {
                *slot = a;
            }
            j = prev;
        }
        if let Some(slot) = v.get_mut(j) {
            *slot = x;
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::laser_scan::{BeamReading, LaserScan, ScanGeometry};
    use crate::occupancy_grid::{
        GridUpdateParams, ProbabilityLut, PyramidLayout, integrate_scan_pyramid, pyramid_readers,
    };
    use crate::tile_arena::{TileArena, TileRef, UNKNOWN_TILE};
    use crate::time::Timestamp;

    proptest::proptest! {
        /// The matcher's insertion sort orders exactly as the standard sort by `total_cmp`,
        /// NaN and signed zeros included.
        #[test]
        fn insertion_sort_agrees_with_the_standard_sort(
            v in proptest::collection::vec(proptest::num::f32::ANY, 0..64)
        ) {
            let mut ours = v.clone();
            insertion_sort(&mut ours);
            let mut theirs = v;
            theirs.sort_by(f32::total_cmp);
            let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<std::vec::Vec<_>>();
            proptest::prop_assert_eq!(bits(&ours), bits(&theirs));
        }
    }
    use std::vec;
    use std::vec::Vec;

    /// Ranges of a 360-beam scan from `pose` inside a 6 × 4 m room with a 1 m box in it.
    pub(crate) fn room_scan(pose: &Pose2) -> Vec<BeamReading> {
        // The room is turned by 0.3 rad so its walls are not aligned with the grid.
        let rot = Pose2::new(0.0, 0.0, 0.3);
        let segs: [([f32; 2], [f32; 2]); 8] = [
            ([-3.0, -2.0], [3.0, -2.0]),
            ([3.0, -2.0], [3.0, 2.0]),
            ([3.0, 2.0], [-3.0, 2.0]),
            ([-3.0, 2.0], [-3.0, -2.0]),
            ([1.0, 0.5], [2.0, 0.5]),
            ([2.0, 0.5], [2.0, 1.5]),
            ([2.0, 1.5], [1.0, 1.5]),
            ([1.0, 1.5], [1.0, 0.5]),
        ]
        .map(|(p, q)| (rot.transform_point(p), rot.transform_point(q)));
        (0..360)
            .map(|i| {
                let a = pose.theta + (i as f32) * core::f32::consts::PI / 180.0;
                let (dx, dy) = (a.cos(), a.sin());
                let mut best = f32::INFINITY;
                for (p, q) in segs {
                    let (ex, ey) = (q[0] - p[0], q[1] - p[1]);
                    let den = dx * ey - dy * ex;
                    if den.abs() < 1e-9 {
                        continue;
                    }
                    let (wx, wy) = (p[0] - pose.x, p[1] - pose.y);
                    let t = (wx * ey - wy * ex) / den;
                    let u = (wx * dy - wy * dx) / den;
                    if t > 0.0 && (0.0..=1.0).contains(&u) {
                        best = best.min(t);
                    }
                }
                BeamReading::Range(best)
            })
            .collect()
    }

    fn geometry() -> ScanGeometry {
        ScanGeometry {
            angle_min: 0.0,
            angle_increment: core::f32::consts::PI / 180.0,
            min_range: 0.05,
            max_range: 20.0,
            sensor_pose: Pose2::IDENTITY,
        }
    }

    fn params() -> MatcherParams {
        MatcherParams {
            max_iterations: 20,
            scan_weight: 1.0,
            text_weight: 1.0,
            min_known_fraction: 0.3,
            min_known_points: 10,
            max_correction_xy: 0.5,
            max_correction_theta: 0.5,
            search_sigmas: 3.0,
            search_min_xy_m: 0.0,
            search_min_theta_rad: 0.0,
            max_incidence_rad: core::f32::consts::FRAC_PI_2,
            max_range_m: 20.0,
        }
    }

    #[test]
    fn recovers_a_displaced_pose() {
        let layout = PyramidLayout::new(0.05, [0.0, 0.0], 8.0, 6.0, 2).unwrap();
        let n = 256;
        let mut tiles = vec![UNKNOWN_TILE; n];
        let mut refs = vec![0u32; n];
        let mut free = vec![0u32; n];
        let mut arena = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
        let mut table = vec![TileRef::NONE; layout.tile_count()];
        let gp = GridUpdateParams {
            hit: 18,
            miss: -8,
            min: -100,
            max: 100,
            max_usable_range: 20.0,
            no_return_free_range: 0.0,
        };
        for k in 0..5 {
            let pose = Pose2::new(-1.0 + 0.3 * k as f32, -0.5, 0.1 * k as f32);
            let scan =
                LaserScan::<360>::new(Timestamp(0), geometry(), &room_scan(&pose), None).unwrap();
            integrate_scan_pyramid(&layout, &mut arena, &mut table, &pose, &scan, &gp).unwrap();
        }
        let truth = Pose2::new(-0.2, -0.3, 0.25);
        let scan =
            LaserScan::<360>::new(Timestamp(0), geometry(), &room_scan(&truth), None).unwrap();
        let points: Vec<MatchPoint> = scan
            .beams()
            .map(|b| MatchPoint {
                p: [b.range * b.dir[0], b.range * b.dir[1]],
                w: 1.0,
            })
            .collect();
        let lut = ProbabilityLut::new();
        let obj = Objective {
            grids: pyramid_readers(&layout, &arena, &table, &lut),
            points: &points,
            texts: &[],
            params: &params(),
        };
        let init = truth.compose(&Pose2::new(0.06, -0.05, 0.04));
        let prior = MotionPrior {
            mean: init,
            information: Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0)),
            sigma_xy: 0.05,
            sigma_theta: 0.03,
        };
        let r = obj.find_mode(&init, &prior).unwrap();
        let e = truth.between(&r.pose);
        assert!(e.translation_norm() < 0.01, "{e:?}");
        assert!(e.theta.abs() < 0.005, "{e:?}");
        // The likelihood peaks near the truth.
        assert!(obj.log_likelihood(&r.pose).0 > obj.log_likelihood(&init).0);
    }

    #[test]
    fn empty_map_is_a_failure() {
        let layout = PyramidLayout::new(0.05, [0.0, 0.0], 8.0, 6.0, 2).unwrap();
        let mut tiles = vec![UNKNOWN_TILE; 4];
        let mut refs = vec![0u32; 4];
        let mut free = vec![0u32; 4];
        let arena = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
        let table = vec![TileRef::NONE; layout.tile_count()];
        let lut = ProbabilityLut::new();
        let points = [MatchPoint {
            p: [1.0, 0.0],
            w: 1.0,
        }; 50];
        let obj = Objective {
            grids: pyramid_readers(&layout, &arena, &table, &lut),
            points: &points,
            texts: &[],
            params: &params(),
        };
        let prior = MotionPrior {
            mean: Pose2::IDENTITY,
            information: Matrix3::identity(),
            sigma_xy: 0.05,
            sigma_theta: 0.03,
        };
        assert_eq!(
            obj.find_mode(&Pose2::IDENTITY, &prior),
            Err(MatchFailure::NotEnoughOverlap)
        );
    }
}
