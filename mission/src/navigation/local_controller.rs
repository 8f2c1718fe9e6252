//! The local controller: a small quadratic program (QP), solved with clarabel each control tick.
//!
//! The paper's robot drove with ROS move_base (§3.6.1): a global planner over costmaps with
//! people as obstacles, and a local planner turning the plan into velocity commands, at up to
//! 0.4 m/s (§5.2) among up to three moving shoppers in 1.8 m aisles (§5.2.1). We keep the
//! costmap and the global planner (the sibling modules) and replace the local planner with a
//! model-predictive QP. Each tick [`LocalController::step`] takes the robot's pose in the map
//! frame, its current velocity `(v, ω)`, the global path (map frame), and nearby obstacle and
//! people points (base frame), and returns one velocity command, which then passes the
//! separate safety gate. `step` is meant to be called every [`ControllerParams::dt_s`].
//!
//! # Formulation
//!
//! Everything is expressed in the robot's base frame at this tick (robot at the origin,
//! heading 0). With `N` = [`ControllerParams::horizon`] steps of `dt`:
//!
//! * **Variables** (`5N + S`): controls `v_k, ω_k` (`k = 0..N−1`), predicted states
//!   `θ_k, x_k, y_k` (`k = 1..N`), and one obstacle slack `σ_k` for each step that has obstacle
//!   rows (`S ≤ N`): 50 to 60 variables by default. Every constraint row has at most five
//!   non-zeros and the Hessian is diagonal plus the first off-diagonal of the controls, so the
//!   KKT system is banded and clarabel's sparse LDLᵀ factors it cheaply (this is why the
//!   states are kept rather than condensed away, which would make every row dense).
//! * **Dynamics** (equality rows): the unicycle `x_{k+1} = x_k + dt·v_k·cos θ_k`,
//!   `y_{k+1} = y_k + dt·v_k·sin θ_k`, `θ_{k+1} = θ_k + dt·ω_k`, linearised about a nominal
//!   rollout `(v̄_k, θ̄_k)`: `v cos θ ≈ v cos θ̄ − v̄ sin θ̄ (θ − θ̄)`, likewise for `sin`. The
//!   nominal controls are the previous tick's plan shifted by one step (its last control
//!   repeated), a real-time-iteration scheme; after a tick without a plan they are a rollout
//!   that accelerates toward the reference speed and steers toward the reference heading
//!   within the limits.
//! * **Limits** (inequality rows): `−max_reverse ≤ v_k ≤ max_linear`, `|ω_k| ≤ max_angular`,
//!   `|v_0 − v_cur| ≤ a·dt`, `|v_k − v_{k−1}| ≤ a·dt`, likewise for `ω` with the angular
//!   acceleration. The measured velocity is first clamped into the limits (a speed measured a
//!   little above the top speed must not make the QP infeasible).
//! * **Reference** (a carrot): `s₀` is the arc length of the path point nearest the robot
//!   (over the whole path, earliest on ties); step `k`'s reference is the path point at
//!   `s₀ + k·dt·v_ref`, so the robot follows the path at the reference speed rather than
//!   chasing its end. `v_ref` is the top speed scaled by the heading error `e` (the bearing of
//!   the path point [`ControllerParams::lookahead_m`] ahead): full below
//!   [`ControllerParams::slow_heading_rad`], zero above [`ControllerParams::turn_in_place_rad`]
//!   (70°), linear between; capped by `√(2·(a/2)·d)` with `d` the remaining arc length (a
//!   smooth arrival), and by `0.6·ω_max·L/Δψ` where `Δψ` is the path's change of direction
//!   over the look-ahead `L` (slow in sharp corners). Above the turn-in-place angle the
//!   position terms are dropped and every heading reference is `e`: the robot brakes and turns
//!   in place ([`ControlStatus::TurningInPlace`]).
//! * **Detour** (moving the carrot aside): a point of the path is moved sideways by the
//!   smallest lateral offset (up to [`ControllerParams::max_detour_m`], with a hysteresis
//!   against switching sides) that keeps it out of every in-range point's disc of its soft
//!   distance plus 5 cm, the disc stretched up to 0.6 m ahead of the point so the detour starts
//!   early; failing that with the hard distances (a tight passage); failing that, not at all
//!   (the robot then stops before the point and waits). A point beside or behind a path point
//!   cannot be detoured past (a shelf, not something ahead to go around), and a person walking
//!   across the path bars the side they walk to (the robot waits rather than cutting in front).
//!   People are predicted at constant velocity (below). This is what makes the robot pass an
//!   obstacle slightly off its path and step aside for a person walking toward it: the
//!   1 s horizon alone cannot see that going around pays.
//! * **Cost**: `Σ_k w_pos‖p_k − r_k‖² + w_head(θ_k − θ_ref,k)² + w_v(v_k − v_ref)² + w_ω ω_k² +
//!   w_Δv(v_k − v_{k−1})² + w_Δω(ω_k − ω_{k−1})²` (`v_{−1}, ω_{−1}` the current velocity)
//!   `+ Σ_k w_σ2 σ_k² + w_σ1 σ_k`.
//! * **Obstacles** (half-plane rows): for each kept point `o` and each step `k` whose reachable
//!   disc (`2·k·dt·v_max`, twice the true reach to cover the linearisation) can come within the
//!   soft distance, `n_k·(p_k − o_k) ≥ d_soft − σ_k`, where `o_k` is the point's predicted
//!   position and `n_k` the unit vector from `o_k` to the nominal `p̄_k`. A point satisfying it
//!   is at least `d_soft − σ_k` from `o_k`. Where the nominal comes closer to `o` than its hard
//!   distance (there its direction from `o` no longer tells the robot's side), the normal is
//!   frozen at its last value before (at worst the direction from `o` to the robot).
//!
//!   **Soft, with a hard core**: `d_soft = radius + safety_distance` (people: `radius +
//!   person_distance`), `0 ≤ σ_k ≤ d_soft − d_hard` with `d_hard = radius + hard_margin`
//!   (people: `radius + person_hard_margin`; a row whose own band is narrower than its step's
//!   widest also gets its own hard row). The slack is heavy (a linear term above the
//!   multipliers the tracking cost produces), so the soft distance holds whenever it can,
//!   while a passage narrower than twice the soft distance (a 1 m gap leaves 0.28 m to each
//!   side, inside the 0.30 m safety distance) stays feasible. The slack is one per *step*, not
//!   per point: it prices the deepest intrusion at each step, so driving along a tight
//!   passage costs the same at any speed (a slack per point charges every new shelf point
//!   ahead again, and the robot crawled). If the robot is already inside a point's hard
//!   distance (a person stepped close), that point's hard distance becomes its present
//!   distance along the normal: the plan may not go closer, and standing still stays
//!   feasible.
//! * **Points kept**: points within [`ControllerParams::obstacle_range_m`], ranked by their
//!   distance to the nominal rollout minus their soft distance (most constraining first; ties
//!   by input order, people first), thinned greedily (a point closer than
//!   [`ControllerParams::thinning_spacing_m`] to a kept one is dropped; only a person drops a
//!   person), at most [`ControllerParams::max_obstacles`]. A kept point `o` that stands for a
//!   dropped `q` has its distances raised to at least `q`'s plus `‖o − q‖`: since
//!   `‖p − q‖ ≥ ‖p − o‖ − ‖o − q‖`, the plan keeps every distance of every thinned-out point
//!   too. Points beyond the first `max_obstacles` kept are not constrained (the most
//!   constraining are kept; the detour still sees every point in range).
//! * **People**: each person point is matched to the nearest unmatched person of the previous
//!   tick within [`PERSON_GATE_M`]; its velocity is the displacement over `dt`, averaged with
//!   the previous estimate and capped at [`MAX_PERSON_SPEED_MPS`] (below
//!   [`PERSON_STILL_MPS`]: standing). Rows and detour use the predicted positions
//!   `o_k = o + k·dt·u`.
//!
//! # Solver and status
//!
//! clarabel runs with `verbose = false`, `max_iter` = [`ControllerParams::max_iterations`],
//! no time limit (a tick's result depends on its inputs and state only, never on the
//! machine's speed), gap and feasibility tolerances of 10⁻⁶ (velocities to a µm/s; the
//! default 10⁻⁸ costs two more iterations), and no iterative refinement of the KKT solves
//! (it changed no status over the tests' ~25 000 ticks and cost a third of the solve). `Solved` and `AlmostSolved` (reduced tolerances,
//! still a usable plan) give the first step `(v_0, ω_0)`, clamped to the limits (and zero
//! below 10⁻⁴, so a stopped robot gets exactly 0 rather than solver dust);
//! `PrimalInfeasible`, `DualInfeasible` and their "almost" forms give
//! [`BrakeReason::Infeasible`]; `MaxIterations`/`MaxTime` give
//! [`BrakeReason::IterationLimit`]; a non-finite value anywhere in the solution gives
//! [`BrakeReason::NonFinite`]; any other status or a setup error gives
//! [`BrakeReason::SolverError`]. QP data beyond 10⁹ in magnitude (finite but absurd input,
//! such as a path a light-year away) never reaches the solver: [`BrakeReason::BadInput`].
//!
//! # Braking and arrival
//!
//! A braking command decelerates: `v` moves toward 0 by at most `a·dt` (not an abrupt stop
//! unless `v` is already small), and `ω` moves, within the angular acceleration and rate
//! limits, toward `1.5·e` (the path's direction), or toward 0 when that turn would swing the
//! robot's front toward the side whose nearest point ahead is the nearer one, when the path
//! is empty, or when the input is unusable. Non-finite input gives [`BrakeReason::BadInput`]
//! (from the last command when the measured velocity itself is not finite) and never panics.
//! Within [`ControllerParams::goal_tolerance_m`] of the path's last point the robot stops
//! smoothly ([`ControlStatus::Arrived`]); arrival holds out to twice the tolerance so that
//! the stop's small overshoot does not restart the approach.
//!
//! # Timing
//!
//! The controller measures no time (that would make its output depend on the machine); the
//! caller times the tick. [`ControlOutput::iterations`] reports the solver's iterations.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
    ZeroConeT,
};
use contextslam_core::geometry::Pose2;

/// Arc length (m) over which the path's direction is taken for the heading reference.
pub const HEADING_BASE_M: f64 = 0.25;

/// Gain (1/s) of the braking turn toward the path's direction.
const BRAKE_TURN_GAIN: f64 = 1.5;

/// Fraction of the turn rate limit a curve of the path may ask for: the reference speed is at
/// most `CURVE_GAIN · max_angular · lookahead / turn`, where `turn` is the path's net change of
/// direction over the look-ahead.
const CURVE_GAIN: f64 = 0.6;

/// Gain (1/s) of the nominal rollout's turn toward the reference heading.
const NOMINAL_TURN_GAIN: f64 = 2.0;

/// Largest distance (m) a person moves between two ticks and is still the same person.
pub const PERSON_GATE_M: f64 = 0.4;
/// A person whose estimated speed is below this (m/s) is predicted standing.
pub const PERSON_STILL_MPS: f64 = 0.1;
/// Largest person speed (m/s) the velocity estimate gives.
pub const MAX_PERSON_SPEED_MPS: f64 = 1.5;
/// Extra clearance (m) the detour keeps beyond a point's soft distance.
const DETOUR_MARGIN_M: f64 = 0.05;
/// Lateral speed (m/s, relative to the path) above which a person counts as crossing it.
const CROSSING_SPEED_MPS: f64 = 0.15;
/// A detour switches sides only for an offset this much (m) shorter.
const DETOUR_HYSTERESIS_M: f64 = 0.15;
/// Length (m) over which the detour ramps in ahead of a point.
const DETOUR_RAMP_M: f64 = 0.6;

/// Half-width (m) of the lateral interval a point at `along` metres ahead (negative: behind)
/// of a path point bars from the detour, for a disc of radius `radius`: the disc's chord
/// behind and beside the point, the full radius up to `radius` ahead, then a linear ramp to
/// zero over [`DETOUR_RAMP_M`] (so the detour starts before the point is reached).
fn detour_half_width(along: f64, radius: f64) -> f64 {
    if along < -radius {
        0.0
    } else if along < 0.0 {
        (radius * radius - along * along).max(0.0).sqrt()
    } else if along <= radius {
        radius
    } else {
        radius * (1.0 - (along - radius) / DETOUR_RAMP_M).max(0.0)
    }
}

/// Largest magnitude of any QP coefficient handed to the solver (beyond it the tick brakes
/// with [`BrakeReason::BadInput`]).
const MAX_QP_DATA: f64 = 1e9;

/// Commands smaller than this (m/s, rad/s) from the QP are zero.
const COMMAND_DEADBAND: f64 = 1e-4;

/// Clarabel's gap and feasibility tolerances.
const SOLVER_TOLERANCE: f64 = 1e-6;

/// Below this length (m) a vector has no usable direction.
const TINY: f64 = 1e-6;

/// The controller's parameters. [`ControllerParams::validate`] states what is accepted.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerParams {
    /// Steps in the prediction horizon `N` (1..=[`MAX_HORIZON`]).
    pub horizon: usize,
    /// Control period and step of the prediction (s).
    pub dt_s: f32,
    /// Top forward speed (m/s); the paper's robot drove at up to 0.4 m/s.
    pub max_linear_mps: f32,
    /// Top reverse speed (m/s, ≥ 0; 0 = never reverse).
    pub max_reverse_mps: f32,
    /// Top turn rate magnitude (rad/s).
    pub max_angular_rps: f32,
    /// Linear acceleration (and deceleration) limit (m/s²).
    pub max_linear_accel_mps2: f32,
    /// Angular acceleration limit (rad/s²).
    pub max_angular_accel_rps2: f32,
    /// Radius of the robot's disc footprint (m).
    pub robot_radius_m: f32,
    /// Soft clearance between the footprint and an obstacle point (m).
    pub safety_distance_m: f32,
    /// Hard clearance between the footprint and an obstacle point (m), `< safety_distance_m`.
    pub hard_margin_m: f32,
    /// Soft clearance between the footprint and a person point (m).
    pub person_distance_m: f32,
    /// Hard clearance between the footprint and a person point (m), `< person_distance_m`.
    pub person_hard_margin_m: f32,
    /// Points further than this from the robot's centre are ignored (m).
    pub obstacle_range_m: f32,
    /// Obstacle and people points kept after thinning (1..=[`MAX_OBSTACLES`]).
    pub max_obstacles: usize,
    /// A point closer than this to an already kept point is dropped (m, ≥ 0).
    pub thinning_spacing_m: f32,
    /// Largest lateral offset (m) of the detour around points near the path (0 = none).
    pub max_detour_m: f32,
    /// Interior-point iterations allowed per solve (≥ 1).
    pub max_iterations: u32,
    /// Distance to the path's last point under which the robot has arrived (m).
    pub goal_tolerance_m: f32,
    /// Arc length ahead of the nearest path point whose direction gives the heading error (m).
    pub lookahead_m: f32,
    /// Heading error above which the reference speed is zero and the robot turns in place (rad).
    pub turn_in_place_rad: f32,
    /// Heading error below which the reference speed is the top speed (rad),
    /// `< turn_in_place_rad`.
    pub slow_heading_rad: f32,
    /// Weight of the squared distance between a predicted position and its reference (1/m²).
    pub position_weight: f32,
    /// Weight of the squared heading error to the path's direction (1/rad²).
    pub heading_weight: f32,
    /// Weight of `(v_k − v_ref)²` (s²/m²).
    pub speed_weight: f32,
    /// Weight of `ω_k²` (s²/rad²).
    pub angular_weight: f32,
    /// Weight of `(v_k − v_{k−1})²` (s²/m²).
    pub linear_smoothness_weight: f32,
    /// Weight of `(ω_k − ω_{k−1})²` (s²/rad²).
    pub angular_smoothness_weight: f32,
    /// Quadratic weight of an obstacle slack (1/m²).
    pub slack_quadratic_weight: f32,
    /// Linear weight of an obstacle slack (1/m).
    pub slack_linear_weight: f32,
}

/// Largest accepted horizon (steps).
pub const MAX_HORIZON: usize = 100;
/// Largest accepted number of kept obstacle points.
pub const MAX_OBSTACLES: usize = 64;

impl Default for ControllerParams {
    fn default() -> Self {
        ControllerParams {
            horizon: 10,
            dt_s: 0.1,
            max_linear_mps: 0.4,
            max_reverse_mps: 0.0,
            max_angular_rps: 1.2,
            max_linear_accel_mps2: 0.6,
            max_angular_accel_rps2: 2.5,
            robot_radius_m: 0.22,
            safety_distance_m: 0.30,
            hard_margin_m: 0.05,
            person_distance_m: 0.45,
            person_hard_margin_m: 0.25,
            obstacle_range_m: 1.5,
            max_obstacles: 12,
            thinning_spacing_m: 0.08,
            max_detour_m: 0.8,
            max_iterations: 40,
            goal_tolerance_m: 0.15,
            lookahead_m: 0.5,
            turn_in_place_rad: 70.0_f32.to_radians(),
            slow_heading_rad: 35.0_f32.to_radians(),
            position_weight: 10.0,
            heading_weight: 1.0,
            speed_weight: 1.0,
            angular_weight: 0.05,
            linear_smoothness_weight: 5.0,
            angular_smoothness_weight: 0.5,
            slack_quadratic_weight: 2000.0,
            slack_linear_weight: 200.0,
        }
    }
}

/// A parameter set [`ControllerParams::validate`] rejects.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    /// One parameter is out of its range.
    #[error("controller parameter `{name}` = {value} is invalid: {reason}")]
    InvalidParameter {
        /// The field's name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is required of it.
        reason: &'static str,
    },
}

fn check(
    ok: bool,
    name: &'static str,
    value: f64,
    reason: &'static str,
) -> Result<(), ControllerError> {
    if ok {
        Ok(())
    } else {
        Err(ControllerError::InvalidParameter {
            name,
            value,
            reason,
        })
    }
}

impl ControllerParams {
    /// Accepts the parameters when every float is finite and: `horizon` in
    /// 1..=[`MAX_HORIZON`]; `dt_s`, the speed, rate and acceleration limits (except
    /// `max_reverse_mps ≥ 0`), `obstacle_range_m`, `goal_tolerance_m`, `lookahead_m` > 0;
    /// `robot_radius_m`, `thinning_spacing_m`, the margins and the weights ≥ 0;
    /// `hard_margin_m < safety_distance_m`; `person_hard_margin_m < person_distance_m`;
    /// `0 ≤ slow_heading_rad < turn_in_place_rad ≤ π`; `max_obstacles` in
    /// 1..=[`MAX_OBSTACLES`]; `max_iterations ≥ 1`; `slack_quadratic_weight > 0`.
    ///
    /// # Errors
    /// [`ControllerError::InvalidParameter`] naming the first parameter that fails.
    pub fn validate(&self) -> Result<(), ControllerError> {
        let p = self;
        #[allow(clippy::cast_precision_loss)] // small counts, exact in f64
        let (horizon, max_obstacles) = (p.horizon as f64, p.max_obstacles as f64);
        check(
            (1..=MAX_HORIZON).contains(&p.horizon),
            "horizon",
            horizon,
            "must be in 1..=100",
        )?;
        let positive = [
            ("dt_s", p.dt_s),
            ("max_linear_mps", p.max_linear_mps),
            ("max_angular_rps", p.max_angular_rps),
            ("max_linear_accel_mps2", p.max_linear_accel_mps2),
            ("max_angular_accel_rps2", p.max_angular_accel_rps2),
            ("obstacle_range_m", p.obstacle_range_m),
            ("goal_tolerance_m", p.goal_tolerance_m),
            ("lookahead_m", p.lookahead_m),
            ("slack_quadratic_weight", p.slack_quadratic_weight),
        ];
        for (name, value) in positive {
            check(
                value.is_finite() && value > 0.0,
                name,
                f64::from(value),
                "must be finite and > 0",
            )?;
        }
        let non_negative = [
            ("max_reverse_mps", p.max_reverse_mps),
            ("robot_radius_m", p.robot_radius_m),
            ("safety_distance_m", p.safety_distance_m),
            ("hard_margin_m", p.hard_margin_m),
            ("person_distance_m", p.person_distance_m),
            ("person_hard_margin_m", p.person_hard_margin_m),
            ("thinning_spacing_m", p.thinning_spacing_m),
            ("max_detour_m", p.max_detour_m),
            ("slow_heading_rad", p.slow_heading_rad),
            ("position_weight", p.position_weight),
            ("heading_weight", p.heading_weight),
            ("speed_weight", p.speed_weight),
            ("angular_weight", p.angular_weight),
            ("linear_smoothness_weight", p.linear_smoothness_weight),
            ("angular_smoothness_weight", p.angular_smoothness_weight),
            ("slack_linear_weight", p.slack_linear_weight),
        ];
        for (name, value) in non_negative {
            check(
                value.is_finite() && value >= 0.0,
                name,
                f64::from(value),
                "must be finite and >= 0",
            )?;
        }
        check(
            p.hard_margin_m < p.safety_distance_m,
            "hard_margin_m",
            f64::from(p.hard_margin_m),
            "must be < safety_distance_m",
        )?;
        check(
            p.person_hard_margin_m < p.person_distance_m,
            "person_hard_margin_m",
            f64::from(p.person_hard_margin_m),
            "must be < person_distance_m",
        )?;
        check(
            p.turn_in_place_rad.is_finite()
                && p.turn_in_place_rad > p.slow_heading_rad
                && p.turn_in_place_rad <= core::f32::consts::PI,
            "turn_in_place_rad",
            f64::from(p.turn_in_place_rad),
            "must be > slow_heading_rad and <= pi",
        )?;
        check(
            (1..=MAX_OBSTACLES).contains(&p.max_obstacles),
            "max_obstacles",
            max_obstacles,
            "must be in 1..=64",
        )?;
        check(
            p.max_iterations >= 1,
            "max_iterations",
            f64::from(p.max_iterations),
            "must be >= 1",
        )?;
        Ok(())
    }
}

/// Why a tick's command is a braking command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BrakeReason {
    /// The QP has no solution within the hard limits (e.g. an obstacle suddenly inside the
    /// stopping distance).
    Infeasible,
    /// The solver stopped at [`ControllerParams::max_iterations`].
    IterationLimit,
    /// The solver returned a non-finite value.
    NonFinite,
    /// The solver failed otherwise (numerical error, no progress, setup error).
    SolverError,
    /// An input (pose, velocity, path, obstacle or person point) is not finite.
    BadInput,
    /// The path is empty: the robot stops.
    EmptyPath,
}

/// What the command of a tick is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlStatus {
    /// Following the path: the first step of the QP's plan.
    Tracking,
    /// The heading error exceeds [`ControllerParams::turn_in_place_rad`]: the QP's plan with a
    /// zero reference speed (braking and turning toward the path).
    TurningInPlace,
    /// Within the goal tolerance of the path's last point: a smooth stop (no solve).
    Arrived,
    /// A decelerating command, for the reason given.
    Braking(BrakeReason),
}

/// One tick's command.
///
/// Invariant: `linear_mps` and `angular_rps` are finite and within the parameters' speed and
/// rate limits, and differ from the (clamped) current velocity by at most the acceleration
/// limits times `dt` ([`ControlOutput::is_valid`] checks the finiteness).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlOutput {
    /// Forward speed command (m/s).
    pub linear_mps: f32,
    /// Turn rate command (rad/s, counter-clockwise positive).
    pub angular_rps: f32,
    /// What the command is.
    pub status: ControlStatus,
    /// Interior-point iterations of this tick's solve (0 when nothing was solved).
    pub iterations: u32,
}

impl ControlOutput {
    /// True when both commands are finite.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.linear_mps.is_finite() && self.angular_rps.is_finite()
    }
}

/// The QP local controller. See the module documentation for the formulation.
///
/// Invariant: its parameters are valid ([`ControllerParams::validate`]); the stored previous
/// plan, when present, has `horizon` finite controls within the limits; the last command is
/// finite. [`LocalController::is_valid`] checks it.
#[derive(Clone, Debug)]
pub struct LocalController {
    params: ControllerParams,
    /// The previous tick's planned controls `(v_k, ω_k)`, when that tick was solved.
    previous_plan: Option<Vec<(f64, f64)>>,
    /// The last command given (used when the measured velocity is not finite).
    last_command: (f64, f64),
    /// The goal (map frame) the robot last arrived at: arrival holds out to twice the
    /// tolerance from it, so a small overshoot does not restart the approach.
    arrived_goal: Option<[f32; 2]>,
    /// The people of the previous tick with their estimated velocities (map frame).
    tracks: Vec<PersonTrack>,
    /// Side of the last detour (−1 right, +1 left, 0 none), to keep passing on that side.
    detour_side: f64,
}

/// A kept obstacle or person point, in the base frame.
#[derive(Clone, Copy, Debug)]
struct Keep {
    /// Position now (base frame).
    point: [f64; 2],
    /// Velocity (base frame, m/s; zero for obstacle points).
    velocity: [f64; 2],
    soft: f64,
    hard: f64,
    person: bool,
}

impl Keep {
    /// The predicted position after `k` steps of `dt` (constant velocity).
    fn at(&self, k: usize, dt: f64) -> [f64; 2] {
        #[allow(clippy::cast_precision_loss)] // k ≤ MAX_HORIZON
        let t = k as f64 * dt;
        [
            self.point[0] + t * self.velocity[0],
            self.point[1] + t * self.velocity[1],
        ]
    }
}

/// A person seen on the previous tick (map frame), for the velocity estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
struct PersonTrack {
    position: [f64; 2],
    velocity: [f64; 2],
}

/// The path in the base frame with its cumulative arc lengths.
struct Path {
    points: Vec<[f64; 2]>,
    /// `arc[i]`: arc length from the first point to point `i`.
    arc: Vec<f64>,
}

impl Path {
    fn new(points: Vec<[f64; 2]>) -> Self {
        let mut arc = Vec::with_capacity(points.len());
        let mut total = 0.0;
        let mut prev: Option<[f64; 2]> = None;
        for p in &points {
            if let Some(q) = prev {
                total += dist(*p, q);
            }
            arc.push(total);
            prev = Some(*p);
        }
        Path { points, arc }
    }

    fn total(&self) -> f64 {
        self.arc.last().copied().unwrap_or(0.0)
    }

    /// Arc length and distance of the path point nearest to `q` (the earliest on ties).
    fn nearest(&self, q: [f64; 2]) -> (f64, f64) {
        let mut best = (0.0, f64::INFINITY);
        if let Some(first) = self.points.first() {
            best = (0.0, dist(q, *first));
        }
        for ((a, b), s) in self
            .points
            .iter()
            .zip(self.points.iter().skip(1))
            .zip(self.arc.iter())
        {
            let ab = sub(*b, *a);
            let len2 = dot(ab, ab);
            let t = if len2 > TINY * TINY {
                (dot(sub(q, *a), ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let c = [a[0] + t * ab[0], a[1] + t * ab[1]];
            let d = dist(q, c);
            if d < best.1 {
                best = (s + t * len2.sqrt(), d);
            }
        }
        best
    }

    /// The path point at arc length `s`, clamped to the path.
    fn at(&self, s: f64) -> [f64; 2] {
        let total = self.total();
        let s = s.clamp(0.0, total);
        let mut out = self.points.last().copied().unwrap_or([0.0, 0.0]);
        for ((a, b), (sa, sb)) in self
            .points
            .iter()
            .zip(self.points.iter().skip(1))
            .zip(self.arc.iter().zip(self.arc.iter().skip(1)))
        {
            if s <= *sb {
                let len = sb - sa;
                let t = if len > TINY { (s - sa) / len } else { 0.0 };
                out = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                break;
            }
        }
        out
    }

    /// The path's direction (rad) at arc length `s`, over `base` metres; `None` on a path of
    /// (near) zero length.
    fn direction(&self, s: f64, base: f64) -> Option<f64> {
        let total = self.total();
        let (s0, s1) = if s + base <= total {
            (s, s + base)
        } else {
            ((total - base).max(0.0), total)
        };
        let d = sub(self.at(s1), self.at(s0));
        (norm(d) > TINY).then(|| d[1].atan2(d[0]))
    }
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}
fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    norm(sub(a, b))
}
/// Distance from `q` to the segment `a`–`b`.
fn segment_distance(q: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let t = if len2 > TINY * TINY {
        (dot(sub(q, a), ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(q, [a[0] + t * ab[0], a[1] + t * ab[1]])
}
/// Wraps an angle into (−π, π].
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}
/// Moves `from` toward `to` by at most `step`.
fn approach(from: f64, to: f64, step: f64) -> f64 {
    from + (to - from).clamp(-step, step)
}

/// Sparse matrix under construction, as triplets.
#[derive(Default)]
struct Triplets {
    rows: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
}

impl Triplets {
    fn push(&mut self, row: usize, col: usize, val: f64) {
        self.rows.push(row);
        self.cols.push(col);
        self.vals.push(val);
    }
    fn into_csc(self, m: usize, n: usize) -> CscMatrix<f64> {
        CscMatrix::new_from_triplets(m, n, self.rows, self.cols, self.vals)
    }
}

/// The quadratic cost `½ xᵀPx + qᵀx` under construction (P upper triangular).
struct Cost {
    p: Triplets,
    q: Vec<f64>,
}

impl Cost {
    /// Adds `w·(x_i − c)²`.
    fn square(&mut self, i: usize, c: f64, w: f64) {
        self.p.push(i, i, 2.0 * w);
        if let Some(q) = self.q.get_mut(i) {
            *q -= 2.0 * w * c;
        }
    }
    /// Adds `w·(x_i − x_j)²` (`i < j`).
    fn difference(&mut self, i: usize, j: usize, w: f64) {
        self.p.push(i, i, 2.0 * w);
        self.p.push(j, j, 2.0 * w);
        self.p.push(i.min(j), i.max(j), -2.0 * w);
    }
    /// Adds `w·x_i`.
    fn linear(&mut self, i: usize, w: f64) {
        if let Some(q) = self.q.get_mut(i) {
            *q += w;
        }
    }
}

/// Linear constraints `A x + s = b`, `s` in the cones, under construction.
struct Constraints {
    a: Triplets,
    b: Vec<f64>,
}

impl Constraints {
    /// Adds the row `Σ coef·x = rhs` (or `≤ rhs` for a nonnegative-cone row).
    fn row(&mut self, terms: &[(usize, f64)], rhs: f64) {
        let r = self.b.len();
        for &(col, val) in terms {
            self.a.push(r, col, val);
        }
        self.b.push(rhs);
    }
}

/// What one tick works with, in the base frame and in f64.
struct Tick {
    /// Current velocity clamped into the limits.
    v_cur: f64,
    w_cur: f64,
    /// Heading error to the look-ahead point (rad).
    heading_error: f64,
}

/// A solve's outcome.
enum Solve {
    Plan(Vec<(f64, f64)>, u32),
    Brake(BrakeReason, u32),
}

impl LocalController {
    /// A controller with the given parameters and no previous plan.
    ///
    /// # Errors
    /// [`ControllerError`] when the parameters are invalid ([`ControllerParams::validate`]).
    pub fn new(params: ControllerParams) -> Result<Self, ControllerError> {
        params.validate()?;
        Ok(LocalController {
            params,
            previous_plan: None,
            last_command: (0.0, 0.0),
            arrived_goal: None,
            tracks: Vec::new(),
            detour_side: 0.0,
        })
    }

    /// The parameters.
    #[must_use]
    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// Forgets the previous plan and the arrival (e.g. on a new goal).
    pub fn reset(&mut self) {
        self.previous_plan = None;
        self.arrived_goal = None;
        self.tracks.clear();
        self.detour_side = 0.0;
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let p = &self.params;
        let plan_ok = self.previous_plan.as_ref().is_none_or(|plan| {
            plan.len() == p.horizon
                && plan.iter().all(|&(v, w)| {
                    v.is_finite()
                        && w.is_finite()
                        && v <= f64::from(p.max_linear_mps) + 1e-9
                        && v >= -f64::from(p.max_reverse_mps) - 1e-9
                        && w.abs() <= f64::from(p.max_angular_rps) + 1e-9
                })
        });
        let tracks_ok = self.tracks.iter().all(|t| {
            t.position.iter().chain(&t.velocity).all(|x| x.is_finite())
                && norm(t.velocity) <= MAX_PERSON_SPEED_MPS + 1e-9
        });
        p.validate().is_ok()
            && plan_ok
            && tracks_ok
            && self.detour_side.abs() <= 1.0
            && self.last_command.0.is_finite()
            && self.last_command.1.is_finite()
    }

    /// One control tick: the velocity command for the robot at `pose` (map frame) moving at
    /// `velocity = (v m/s, ω rad/s)`, following `path` (map frame waypoints), with `obstacles`
    /// (lidar returns) and `people` (leg-detector positions) in the robot's base frame.
    ///
    /// Never panics: non-finite input gives [`BrakeReason::BadInput`], an empty path
    /// [`BrakeReason::EmptyPath`]; see the module documentation for the rest.
    pub fn step(
        &mut self,
        pose: Pose2,
        velocity: (f32, f32),
        path: &[[f32; 2]],
        obstacles: &[[f32; 2]],
        people: &[[f32; 2]],
    ) -> ControlOutput {
        let p = self.params.clone();
        let (v_max, v_rev) = (f64::from(p.max_linear_mps), f64::from(p.max_reverse_mps));
        let w_max = f64::from(p.max_angular_rps);
        let velocity_finite = velocity.0.is_finite() && velocity.1.is_finite();
        let (v_in, w_in) = if velocity_finite {
            (f64::from(velocity.0), f64::from(velocity.1))
        } else {
            self.last_command
        };
        let v_cur = v_in.clamp(-v_rev, v_max);
        let w_cur = w_in.clamp(-w_max, w_max);

        let finite2 = |q: &[f32; 2]| q[0].is_finite() && q[1].is_finite();
        let inputs_finite = velocity_finite
            && pose.x.is_finite()
            && pose.y.is_finite()
            && pose.theta.is_finite()
            && path.iter().all(finite2)
            && obstacles.iter().all(finite2)
            && people.iter().all(finite2);
        if !inputs_finite {
            self.previous_plan = None;
            self.tracks.clear();
            return self.brake(BrakeReason::BadInput, v_cur, w_cur, None, &[], 0);
        }
        let person_velocities = self.track_people(pose, people);
        let Some(goal) = path.last().copied() else {
            self.previous_plan = None;
            self.arrived_goal = None;
            return self.brake(BrakeReason::EmptyPath, v_cur, w_cur, None, &[], 0);
        };

        // Arrival (map frame), with hysteresis out to twice the tolerance.
        let to_goal = f64::from(goal[0] - pose.x).hypot(f64::from(goal[1] - pose.y));
        let tol = f64::from(p.goal_tolerance_m);
        let held = self.arrived_goal == Some(goal) && to_goal < 2.0 * tol;
        if to_goal < tol || held {
            self.previous_plan = None;
            self.arrived_goal = Some(goal);
            let out = self.smooth_stop(v_cur, w_cur, ControlStatus::Arrived);
            return out;
        }
        self.arrived_goal = None;

        // The path in the base frame.
        let (s, c) = f64::from(pose.theta).sin_cos();
        let (px, py) = (f64::from(pose.x), f64::from(pose.y));
        let base_path = Path::new(
            path.iter()
                .map(|q| {
                    let (dx, dy) = (f64::from(q[0]) - px, f64::from(q[1]) - py);
                    [c * dx + s * dy, -s * dx + c * dy]
                })
                .collect(),
        );
        let candidates = self.candidates(obstacles, people, &person_velocities);

        let (s0, _) = base_path.nearest([0.0, 0.0]);
        let s_look = s0 + f64::from(p.lookahead_m);
        let (look, _) = self.detoured(&base_path, s_look, p.horizon, &candidates, self.detour_side);
        let heading_error = if norm(look) > TINY {
            look[1].atan2(look[0])
        } else {
            base_path.direction(s0, HEADING_BASE_M).map_or(0.0, wrap)
        };
        let tick = Tick {
            v_cur,
            w_cur,
            heading_error,
        };

        let reference = self.reference(&tick, &base_path, s0, &candidates);
        self.detour_side = reference.detour_side;
        let nominal = self.nominal(&tick, &reference);
        let kept = self.keep_points(&nominal, candidates.clone());
        let all_points: Vec<[f64; 2]> = candidates.iter().map(|c| c.point).collect();
        let turning = reference.turning;
        match self.solve(&tick, &reference, &nominal, &kept) {
            Solve::Plan(plan, iterations) => {
                let (v0, w0) = plan.first().copied().unwrap_or((0.0, 0.0));
                // Solver-accuracy dust is zero: a stopped robot gets exactly 0 (always within
                // the acceleration limits, which are far wider than the deadband).
                let dust = |x: f64| if x.abs() < COMMAND_DEADBAND { 0.0 } else { x };
                let (v, w) = self.limit(dust(v0), dust(w0), v_cur, w_cur);
                self.previous_plan = Some(plan);
                self.last_command = (v, w);
                #[allow(clippy::cast_possible_truncation)] // within the f32 limits
                ControlOutput {
                    linear_mps: v as f32,
                    angular_rps: w as f32,
                    status: if turning {
                        ControlStatus::TurningInPlace
                    } else {
                        ControlStatus::Tracking
                    },
                    iterations,
                }
            }
            Solve::Brake(reason, iterations) => {
                self.previous_plan = None;
                self.brake(
                    reason,
                    v_cur,
                    w_cur,
                    Some(heading_error),
                    &all_points,
                    iterations,
                )
            }
        }
    }

    /// Clamps a command to the speed limits and to the acceleration limits from the current
    /// (clamped) velocity.
    fn limit(&self, v: f64, w: f64, v_cur: f64, w_cur: f64) -> (f64, f64) {
        let p = &self.params;
        let dt = f64::from(p.dt_s);
        let dv = f64::from(p.max_linear_accel_mps2) * dt;
        let dw = f64::from(p.max_angular_accel_rps2) * dt;
        let v = approach(v_cur, v, dv)
            .clamp(-f64::from(p.max_reverse_mps), f64::from(p.max_linear_mps));
        let w = approach(w_cur, w, dw)
            .clamp(-f64::from(p.max_angular_rps), f64::from(p.max_angular_rps));
        (v, w)
    }

    /// Decelerates both `v` and `ω` toward zero within the acceleration limits.
    fn smooth_stop(&mut self, v_cur: f64, w_cur: f64, status: ControlStatus) -> ControlOutput {
        let (v, w) = self.limit(0.0, 0.0, v_cur, w_cur);
        self.last_command = (v, w);
        #[allow(clippy::cast_possible_truncation)] // within the f32 limits
        ControlOutput {
            linear_mps: v as f32,
            angular_rps: w as f32,
            status,
            iterations: 0,
        }
    }

    /// The braking command (see the module documentation).
    fn brake(
        &mut self,
        reason: BrakeReason,
        v_cur: f64,
        w_cur: f64,
        heading_error: Option<f64>,
        points: &[[f64; 2]],
        iterations: u32,
    ) -> ControlOutput {
        let w_max = f64::from(self.params.max_angular_rps);
        let mut w_target =
            heading_error.map_or(0.0, |e| (BRAKE_TURN_GAIN * e).clamp(-w_max, w_max));
        // Nearest point ahead on each side (left: y > 0).
        let nearest = |left: bool| {
            points
                .iter()
                .filter(|q| q[0] > 0.0 && ((q[1] > 0.0) == left))
                .map(|q| norm(*q))
                .fold(f64::INFINITY, f64::min)
        };
        let (near_left, near_right) = (nearest(true), nearest(false));
        if (w_target > 0.0 && near_left < near_right) || (w_target < 0.0 && near_right < near_left)
        {
            w_target = 0.0;
        }
        let (v, w) = self.limit(0.0, w_target, v_cur, w_cur);
        self.last_command = (v, w);
        #[allow(clippy::cast_possible_truncation)] // within the f32 limits
        ControlOutput {
            linear_mps: v as f32,
            angular_rps: w as f32,
            status: ControlStatus::Braking(reason),
            iterations,
        }
    }

    /// The nominal rollout: controls `(v̄_k, ω̄_k)`, `k = 0..N−1`, and states `θ̄_k, p̄_k`,
    /// `k = 0..N` (`θ̄_0 = 0`, `p̄_0 = 0`): the previous plan shifted by one step, or a
    /// rollout that follows the reference within the limits.
    fn nominal(&self, tick: &Tick, reference: &Reference) -> Nominal {
        let n = self.params.horizon;
        let dt = f64::from(self.params.dt_s);
        let controls: Vec<(f64, f64)> = match &self.previous_plan {
            Some(plan) if plan.len() == n => {
                plan.iter().skip(1).chain(plan.last()).copied().collect()
            }
            _ => {
                // Follow the reference within the limits: accelerate toward v_ref, steer
                // toward the reference heading.
                let p = &self.params;
                let dv = f64::from(p.max_linear_accel_mps2) * dt;
                let dw = f64::from(p.max_angular_accel_rps2) * dt;
                let w_max = f64::from(p.max_angular_rps);
                let (mut v, mut w, mut th) = (tick.v_cur, tick.w_cur, 0.0_f64);
                reference
                    .headings
                    .iter()
                    .map(|h| {
                        v = approach(v, reference.v_ref, dv);
                        let w_want = (NOMINAL_TURN_GAIN * wrap(h - th)).clamp(-w_max, w_max);
                        w = approach(w, w_want, dw);
                        th += dt * w;
                        (v, w)
                    })
                    .collect()
            }
        };
        let mut theta = Vec::with_capacity(n + 1);
        let mut pos = Vec::with_capacity(n + 1);
        let (mut t, mut x, mut y) = (0.0_f64, 0.0_f64, 0.0_f64);
        theta.push(t);
        pos.push([x, y]);
        for &(v, w) in &controls {
            x += dt * v * t.cos();
            y += dt * v * t.sin();
            t += dt * w;
            theta.push(t);
            pos.push([x, y]);
        }
        Nominal {
            controls,
            theta,
            pos,
        }
    }

    /// Updates the people tracks with this tick's people (`people` in the base frame at
    /// `pose`) and returns each person's estimated velocity in the base frame.
    ///
    /// Each person is matched, in input order, to the nearest unmatched track of the previous
    /// tick within [`PERSON_GATE_M`]; the velocity is the displacement over `dt`, averaged
    /// with the track's previous estimate and capped at [`MAX_PERSON_SPEED_MPS`]; below
    /// [`PERSON_STILL_MPS`] the person is predicted standing. An unmatched person starts at
    /// rest.
    fn track_people(&mut self, pose: Pose2, people: &[[f32; 2]]) -> Vec<[f64; 2]> {
        let dt = f64::from(self.params.dt_s);
        let (s, c) = f64::from(pose.theta).sin_cos();
        let (px, py) = (f64::from(pose.x), f64::from(pose.y));
        let mut claimed = vec![false; self.tracks.len()];
        let mut tracks = Vec::with_capacity(people.len());
        let mut velocities = Vec::with_capacity(people.len());
        for q in people {
            let (bx, by) = (f64::from(q[0]), f64::from(q[1]));
            let m = [px + c * bx - s * by, py + s * bx + c * by];
            let mut best: Option<(usize, f64)> = None;
            for (i, t) in self.tracks.iter().enumerate() {
                let d = dist(t.position, m);
                let free = !claimed.get(i).copied().unwrap_or(true);
                if free && d < PERSON_GATE_M && best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((i, d));
                }
            }
            let velocity = match best.and_then(|(i, _)| {
                if let Some(cl) = claimed.get_mut(i) {
                    *cl = true;
                }
                self.tracks.get(i)
            }) {
                Some(t) => {
                    let raw = scale(sub(m, t.position), 1.0 / dt);
                    let v = scale([raw[0] + t.velocity[0], raw[1] + t.velocity[1]], 0.5);
                    let speed = norm(v);
                    if speed > MAX_PERSON_SPEED_MPS {
                        scale(v, MAX_PERSON_SPEED_MPS / speed)
                    } else {
                        v
                    }
                }
                None => [0.0, 0.0],
            };
            tracks.push(PersonTrack {
                position: m,
                velocity,
            });
            // Into the base frame; a person slower than PERSON_STILL_MPS stands (leg-detector
            // jitter is not a walk).
            velocities.push(if norm(velocity) < PERSON_STILL_MPS {
                [0.0, 0.0]
            } else {
                [
                    c * velocity[0] + s * velocity[1],
                    -s * velocity[0] + c * velocity[1],
                ]
            });
        }
        self.tracks = tracks;
        velocities
    }

    /// Every obstacle and person point within range, people first, in input order.
    fn candidates(
        &self,
        obstacles: &[[f32; 2]],
        people: &[[f32; 2]],
        person_velocities: &[[f64; 2]],
    ) -> Vec<Keep> {
        let p = &self.params;
        let r = f64::from(p.robot_radius_m);
        let range = f64::from(p.obstacle_range_m);
        let to_f64 = |q: &[f32; 2]| [f64::from(q[0]), f64::from(q[1])];
        let person = people.iter().zip(person_velocities).map(|(q, v)| Keep {
            point: to_f64(q),
            velocity: *v,
            soft: r + f64::from(p.person_distance_m),
            hard: r + f64::from(p.person_hard_margin_m),
            person: true,
        });
        let obstacle = obstacles.iter().map(|q| Keep {
            point: to_f64(q),
            velocity: [0.0, 0.0],
            soft: r + f64::from(p.safety_distance_m),
            hard: r + f64::from(p.hard_margin_m),
            person: false,
        });
        person
            .chain(obstacle)
            .filter(|k| norm(k.point) <= range)
            .collect()
    }

    /// The obstacle and people points the QP constrains (see the module documentation).
    fn keep_points(&self, nominal: &Nominal, candidates: Vec<Keep>) -> Vec<Keep> {
        let p = &self.params;
        let dt = f64::from(p.dt_s);
        let rank = |c: &Keep| {
            let d = nominal
                .pos
                .iter()
                .zip(nominal.pos.iter().skip(1))
                .enumerate()
                .map(|(k, (a, b))| segment_distance(c.at(k, dt), *a, *b))
                .fold(norm(c.point), f64::min);
            d - c.soft
        };
        // (rank, order, keep): people first in the input order.
        let mut ranked: Vec<(f64, usize, Keep)> = candidates
            .into_iter()
            .enumerate()
            .map(|(order, c)| (rank(&c), order, c))
            .collect();
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let spacing = f64::from(p.thinning_spacing_m);
        let mut kept: Vec<Keep> = Vec::with_capacity(p.max_obstacles);
        for (_, _, cand) in ranked {
            let room = kept.len() < p.max_obstacles;
            let absorber = kept
                .iter_mut()
                .find(|k| (k.person || !cand.person) && dist(k.point, cand.point) < spacing);
            match absorber {
                // The kept point stands for the dropped one: its distances grow so that any
                // position keeping them keeps the dropped point's too (triangle inequality).
                Some(k) => {
                    let gap = dist(k.point, cand.point);
                    k.soft = k.soft.max(cand.soft + gap);
                    k.hard = k.hard.max(cand.hard + gap);
                }
                None if room => kept.push(cand),
                None => {}
            }
        }
        kept
    }

    /// The path point at arc length `s`, moved sideways by the detour for step `k`, and the
    /// detour's offset there.
    fn detoured(
        &self,
        path: &Path,
        s: f64,
        k: usize,
        candidates: &[Keep],
        prefer: f64,
    ) -> ([f64; 2], f64) {
        let base = path.at(s);
        let offset = self.detour_offset(path, s, k, candidates, prefer);
        match path.direction(s, HEADING_BASE_M) {
            Some(psi) if offset != 0.0 => {
                let (sn, cs) = psi.sin_cos();
                ([base[0] - offset * sn, base[1] + offset * cs], offset)
            }
            _ => (base, 0.0),
        }
    }

    /// The lateral offset (m, left positive) of the detour at arc length `s` of the path for
    /// step `k`: the smallest offset (with a hysteresis of [`DETOUR_HYSTERESIS_M`] against
    /// leaving `prefer`'s side, the right when there is none) that keeps the point out of
    /// every candidate's disc of its soft distance plus [`DETOUR_MARGIN_M`], within
    /// [`ControllerParams::max_detour_m`]; failing that, the same with the hard distances (a
    /// tight passage: the QP's slack decides how close to go); failing that, zero.
    fn detour_offset(
        &self,
        path: &Path,
        s: f64,
        k: usize,
        candidates: &[Keep],
        prefer: f64,
    ) -> f64 {
        let dt = f64::from(self.params.dt_s);
        let max = f64::from(self.params.max_detour_m);
        let Some(psi) = path.direction(s, HEADING_BASE_M) else {
            return 0.0;
        };
        let c = path.at(s);
        let (sn, cs) = psi.sin_cos();
        let side = if prefer == 0.0 { -1.0 } else { prefer };
        let cost = |x: f64| {
            x.abs()
                + if x * side < 0.0 {
                    DETOUR_HYSTERESIS_M
                } else {
                    0.0
                }
        };
        for tight in [false, true] {
            let mut intervals: Vec<(f64, f64)> = candidates
                .iter()
                .filter_map(|cand| {
                    let radius = DETOUR_MARGIN_M + if tight { cand.hard } else { cand.soft };
                    // The hull of the point's intervals now and at step k (it moves linearly).
                    let mut lo = f64::INFINITY;
                    let mut hi = f64::NEG_INFINITY;
                    for j in [0, k] {
                        let d = sub(cand.at(j, dt), c);
                        let along = d[0] * cs + d[1] * sn;
                        let lateral = -d[0] * sn + d[1] * cs;
                        let half = detour_half_width(along, radius);
                        if half > 0.0 {
                            lo = lo.min(lateral - half);
                            hi = hi.max(lateral + half);
                            // Beside or behind the path point: the detour cannot get past it
                            // (it is a wall, not something ahead to go around).
                            let left = if lateral.abs() < DETOUR_MARGIN_M {
                                side < 0.0
                            } else {
                                lateral > 0.0
                            };
                            if along <= 0.0 && left {
                                hi = f64::INFINITY;
                            } else if along <= 0.0 {
                                lo = f64::NEG_INFINITY;
                            }
                        }
                    }
                    if lo > hi {
                        return None;
                    }
                    // A person crossing the path bars everything on the side they walk to:
                    // the robot waits for them rather than passing in front of them.
                    let v_lat = -cand.velocity[0] * sn + cand.velocity[1] * cs;
                    if cand.person && v_lat > CROSSING_SPEED_MPS {
                        hi = f64::INFINITY;
                    } else if cand.person && v_lat < -CROSSING_SPEED_MPS {
                        lo = f64::NEG_INFINITY;
                    }
                    Some((lo, hi))
                })
                .collect();
            // Merge into disjoint intervals; the one holding 0 (if any) has the two nearest
            // free offsets as its ends.
            intervals.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
            let mut holding: Option<(f64, f64)> = None;
            let mut current: Option<(f64, f64)> = None;
            for (lo, hi) in intervals {
                current = match current {
                    Some((clo, chi)) if lo <= chi => Some((clo, chi.max(hi))),
                    Some(done) => {
                        if done.0 < 0.0 && done.1 > 0.0 {
                            holding = Some(done);
                        }
                        Some((lo, hi))
                    }
                    None => Some((lo, hi)),
                };
            }
            if let Some(done) = current
                && done.0 < 0.0
                && done.1 > 0.0
            {
                holding = Some(done);
            }
            let Some((lo, hi)) = holding else {
                return 0.0;
            };
            let best = [lo, hi]
                .into_iter()
                .filter(|x| x.is_finite() && x.abs() <= max)
                .min_by(|a, b| cost(*a).total_cmp(&cost(*b)));
            if let Some(x) = best {
                return x;
            }
        }
        0.0
    }

    /// The reference speed, positions and headings of steps `1..=N` (see the module
    /// documentation).
    fn reference(&self, tick: &Tick, path: &Path, s0: f64, candidates: &[Keep]) -> Reference {
        let p = &self.params;
        let n = p.horizon;
        let dt = f64::from(p.dt_s);
        let v_max = f64::from(p.max_linear_mps);
        let w_max = f64::from(p.max_angular_rps);
        let e = tick.heading_error.abs();
        let turn = f64::from(p.turn_in_place_rad);
        let slow = f64::from(p.slow_heading_rad);
        let turning = e > turn;
        let heading_factor = ((turn - e) / (turn - slow)).clamp(0.0, 1.0);
        let remaining = (path.total() - s0).max(0.0);
        let goal_speed = (f64::from(p.max_linear_accel_mps2) * remaining).sqrt();
        // Curve: the path's net turn over the look-ahead must be done at the turn rate limit.
        let lookahead = f64::from(p.lookahead_m);
        let turn_ahead = match (
            path.direction(s0, HEADING_BASE_M),
            path.direction(s0 + lookahead, HEADING_BASE_M),
        ) {
            (Some(a), Some(b)) => wrap(b - a).abs(),
            _ => 0.0,
        };
        let curve_speed = if turn_ahead > TINY {
            CURVE_GAIN * w_max * lookahead / turn_ahead
        } else {
            f64::INFINITY
        };
        let v_ref = if turning {
            0.0
        } else {
            (v_max * heading_factor).min(goal_speed).min(curve_speed)
        };

        let mut points = Vec::with_capacity(n);
        let mut headings = Vec::with_capacity(n);
        let mut side = self.detour_side;
        let mut chosen_side = 0.0;
        for k in 1..=n {
            #[allow(clippy::cast_precision_loss)] // k ≤ 100
            let sk = s0 + (k as f64) * dt * v_ref;
            let (point, offset) = self.detoured(path, sk, k, candidates, side);
            if offset != 0.0 {
                side = offset.signum();
                if chosen_side == 0.0 {
                    chosen_side = side;
                }
            }
            points.push(point);
            let heading = if turning {
                tick.heading_error
            } else {
                // The detoured path's direction, within the slow-down angle of the path's.
                let (ahead, _) = self.detoured(path, sk + HEADING_BASE_M, k, candidates, side);
                let d = sub(ahead, point);
                match path.direction(sk, HEADING_BASE_M) {
                    Some(psi) if norm(d) > TINY => {
                        let limit = f64::from(p.slow_heading_rad);
                        psi + wrap(d[1].atan2(d[0]) - psi).clamp(-limit, limit)
                    }
                    Some(psi) => psi,
                    None => tick.heading_error,
                }
            };
            headings.push(wrap(heading));
        }
        Reference {
            v_ref,
            turning,
            points,
            headings,
            detour_side: chosen_side,
        }
    }

    /// Builds and solves the QP.
    fn solve(&self, tick: &Tick, reference: &Reference, nominal: &Nominal, kept: &[Keep]) -> Solve {
        let p = &self.params;
        let n = p.horizon;
        let dt = f64::from(p.dt_s);
        let v_max = f64::from(p.max_linear_mps);
        let v_rev = f64::from(p.max_reverse_mps);
        let w_max = f64::from(p.max_angular_rps);
        let dv = f64::from(p.max_linear_accel_mps2) * dt;
        let dw = f64::from(p.max_angular_accel_rps2) * dt;

        // Variable layout.
        let iv = |k: usize| k;
        let iw = |k: usize| n + k;
        // States of step k = 1..=n.
        let ith = |k: usize| 2 * n + k - 1;
        let ix = |k: usize| 3 * n + k - 1;
        let iy = |k: usize| 4 * n + k - 1;

        // Obstacle rows, with each obstacle's soft and (adjusted) hard distance.
        let mut pairs: Vec<Pair> = Vec::new();
        for keep in kept {
            let start = sub(
                nominal.pos.first().copied().unwrap_or([0.0, 0.0]),
                keep.point,
            );
            let mut last_good = (norm(start) > TINY).then(|| scale(start, 1.0 / norm(start)));
            let mut frozen = false;
            let mut rows: Vec<(usize, [f64; 2], [f64; 2])> = Vec::new();
            let mut hard = keep.hard;
            for k in 1..=n {
                let (Some(a), Some(b)) = (nominal.pos.get(k - 1), nominal.pos.get(k)) else {
                    break;
                };
                let o = keep.at(k, dt);
                if !frozen && segment_distance(o, *a, *b) < keep.hard {
                    frozen = true;
                }
                if !frozen {
                    let d = sub(*b, o);
                    if norm(d) > TINY {
                        last_good = Some(scale(d, 1.0 / norm(d)));
                    }
                }
                #[allow(clippy::cast_precision_loss)] // k ≤ 100
                let reach = 2.0 * (k as f64) * dt * v_max;
                if norm(o) - reach >= keep.soft {
                    continue;
                }
                if let Some(nrm) = last_good {
                    // The origin (standing still) must satisfy the hard core.
                    hard = hard.min(-dot(nrm, o));
                    rows.push((k, nrm, o));
                }
            }
            if !(keep.soft - hard).is_finite() || keep.soft - hard <= 0.0 {
                continue;
            }
            pairs.extend(rows.into_iter().map(|(k, normal, point)| Pair {
                k,
                normal,
                point,
                soft: keep.soft,
                hard,
            }));
        }
        // One slack per step that has obstacle rows: σ_k ∈ [0, B_k], B_k the widest band of
        // that step's rows; a row whose own band is narrower also gets a hard row.
        let mut slack_slot: Vec<Option<usize>> = vec![None; n + 1];
        let mut bands: Vec<f64> = Vec::new();
        for pair in &pairs {
            let band = pair.soft - pair.hard;
            if let Some(slot) = slack_slot.get_mut(pair.k) {
                match *slot {
                    Some(i) => {
                        if let Some(b) = bands.get_mut(i) {
                            *b = b.max(band);
                        }
                    }
                    None => {
                        *slot = Some(bands.len());
                        bands.push(band);
                    }
                }
            }
        }
        let is = |i: usize| 5 * n + i;
        let n_var = 5 * n + bands.len();

        // Cost.
        let mut cost = Cost {
            p: Triplets::default(),
            q: vec![0.0; n_var],
        };
        let v_ref = reference.v_ref;
        let w_pos = if reference.turning {
            0.0
        } else {
            f64::from(p.position_weight)
        };
        for (k, (r, th_ref)) in (1..=n).zip(reference.points.iter().zip(&reference.headings)) {
            cost.square(ix(k), r[0], w_pos);
            cost.square(iy(k), r[1], w_pos);
            cost.square(ith(k), *th_ref, f64::from(p.heading_weight));
        }
        for k in 0..n {
            cost.square(iv(k), v_ref, f64::from(p.speed_weight));
            cost.square(iw(k), 0.0, f64::from(p.angular_weight));
            let (wdv, wdw) = (
                f64::from(p.linear_smoothness_weight),
                f64::from(p.angular_smoothness_weight),
            );
            if k == 0 {
                cost.square(iv(0), tick.v_cur, wdv);
                cost.square(iw(0), tick.w_cur, wdw);
            } else {
                cost.difference(iv(k - 1), iv(k), wdv);
                cost.difference(iw(k - 1), iw(k), wdw);
            }
        }
        for i in 0..bands.len() {
            cost.square(is(i), 0.0, f64::from(p.slack_quadratic_weight));
            cost.linear(is(i), f64::from(p.slack_linear_weight));
        }

        // Equalities: the linearised dynamics.
        let mut cons = Constraints {
            a: Triplets::default(),
            b: Vec::new(),
        };
        for k in 0..n {
            let (vb, _) = nominal.controls.get(k).copied().unwrap_or((0.0, 0.0));
            let tb = nominal.theta.get(k).copied().unwrap_or(0.0);
            let (sb, cb) = tb.sin_cos();
            // θ_{k+1} − θ_k − dt ω_k = 0
            let mut th_row = vec![(ith(k + 1), 1.0), (iw(k), -dt)];
            let mut x_row = vec![(ix(k + 1), 1.0), (iv(k), -dt * cb)];
            let mut y_row = vec![(iy(k + 1), 1.0), (iv(k), -dt * sb)];
            let (mut x_rhs, mut y_rhs) = (0.0, 0.0);
            if k >= 1 {
                th_row.push((ith(k), -1.0));
                x_row.push((ix(k), -1.0));
                x_row.push((ith(k), dt * vb * sb));
                y_row.push((iy(k), -1.0));
                y_row.push((ith(k), -dt * vb * cb));
                x_rhs = dt * vb * sb * tb;
                y_rhs = -dt * vb * cb * tb;
            }
            cons.row(&th_row, 0.0);
            cons.row(&x_row, x_rhs);
            cons.row(&y_row, y_rhs);
        }
        let n_eq = cons.b.len();

        // Inequalities (A x ≤ b).
        for k in 0..n {
            cons.row(&[(iv(k), 1.0)], v_max);
            cons.row(&[(iv(k), -1.0)], v_rev);
            cons.row(&[(iw(k), 1.0)], w_max);
            cons.row(&[(iw(k), -1.0)], w_max);
            if k == 0 {
                cons.row(&[(iv(0), 1.0)], tick.v_cur + dv);
                cons.row(&[(iv(0), -1.0)], -tick.v_cur + dv);
                cons.row(&[(iw(0), 1.0)], tick.w_cur + dw);
                cons.row(&[(iw(0), -1.0)], -tick.w_cur + dw);
            } else {
                cons.row(&[(iv(k), 1.0), (iv(k - 1), -1.0)], dv);
                cons.row(&[(iv(k), -1.0), (iv(k - 1), 1.0)], dv);
                cons.row(&[(iw(k), 1.0), (iw(k - 1), -1.0)], dw);
                cons.row(&[(iw(k), -1.0), (iw(k - 1), 1.0)], dw);
            }
        }
        // n·(p_k − o) + σ_k ≥ soft  ⇔  −n·p_k − σ_k ≤ −(soft + n·o); n·(p_k − o) ≥ hard.
        for pair in &pairs {
            let Some(slot) = slack_slot.get(pair.k).copied().flatten() else {
                continue;
            };
            let (k, nrm, o) = (pair.k, pair.normal, pair.point);
            cons.row(
                &[(ix(k), -nrm[0]), (iy(k), -nrm[1]), (is(slot), -1.0)],
                -(pair.soft + dot(nrm, o)),
            );
            let band = bands.get(slot).copied().unwrap_or(0.0);
            if pair.soft - pair.hard < band - 1e-9 {
                cons.row(
                    &[(ix(k), -nrm[0]), (iy(k), -nrm[1])],
                    -(pair.hard + dot(nrm, o)),
                );
            }
        }
        for (i, &band) in bands.iter().enumerate() {
            cons.row(&[(is(i), -1.0)], 0.0);
            cons.row(&[(is(i), 1.0)], band);
        }
        let n_rows = cons.b.len();
        let cones: [SupportedConeT<f64>; 2] = [ZeroConeT(n_eq), NonnegativeConeT(n_rows - n_eq)];

        let p_mat = cost.p.into_csc(n_var, n_var);
        let a_mat = cons.a.into_csc(n_rows, n_var);
        let settings = DefaultSettings::<f64> {
            verbose: false,
            max_iter: p.max_iterations,
            time_limit: f64::INFINITY,
            // Velocities to 1e-6 are plenty; the default 1e-8 costs two more iterations.
            tol_gap_abs: SOLVER_TOLERANCE,
            tol_gap_rel: SOLVER_TOLERANCE,
            tol_feas: SOLVER_TOLERANCE,
            // Off: on these small, well-scaled QPs it changed no status over ~25 000 test
            // ticks, and it costs about a third of the solve. Termination is still judged on
            // the true residuals.
            iterative_refinement_enable: false,
            ..DefaultSettings::default()
        };
        // Finite input can still be absurd (a path a light-year away): keep such data out of
        // the solver.
        let sane = |x: &f64| x.is_finite() && x.abs() <= MAX_QP_DATA;
        if !(cost.q.iter().all(sane)
            && cons.b.iter().all(sane)
            && p_mat.nzval.iter().all(sane)
            && a_mat.nzval.iter().all(sane))
        {
            return Solve::Brake(BrakeReason::BadInput, 0);
        }
        let Ok(mut solver) = DefaultSolver::new(&p_mat, &cost.q, &a_mat, &cons.b, &cones, settings)
        else {
            return Solve::Brake(BrakeReason::SolverError, 0);
        };
        solver.solve();
        let sol = &solver.solution;
        let iterations = sol.iterations;
        if let Some(reason) = brake_reason(sol.status) {
            return Solve::Brake(reason, iterations);
        }
        if sol.x.len() != n_var || !sol.x.iter().all(|x| x.is_finite()) {
            return Solve::Brake(BrakeReason::NonFinite, iterations);
        }
        let plan: Vec<(f64, f64)> = (0..n)
            .map(|k| {
                let v = sol.x.get(iv(k)).copied().unwrap_or(0.0);
                let w = sol.x.get(iw(k)).copied().unwrap_or(0.0);
                (v.clamp(-v_rev, v_max), w.clamp(-w_max, w_max))
            })
            .collect();
        Solve::Plan(plan, iterations)
    }
}

/// The braking reason for a solver status, `None` for a usable solution (`Solved`, and
/// `AlmostSolved`: converged to clarabel's reduced tolerances, still a usable plan whose first
/// step is clamped to the limits anyway).
fn brake_reason(status: SolverStatus) -> Option<BrakeReason> {
    match status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => None,
        SolverStatus::PrimalInfeasible
        | SolverStatus::DualInfeasible
        | SolverStatus::AlmostPrimalInfeasible
        | SolverStatus::AlmostDualInfeasible => Some(BrakeReason::Infeasible),
        SolverStatus::MaxIterations | SolverStatus::MaxTime => Some(BrakeReason::IterationLimit),
        SolverStatus::Unsolved
        | SolverStatus::NumericalError
        | SolverStatus::InsufficientProgress
        | SolverStatus::CallbackTerminated => Some(BrakeReason::SolverError),
    }
}

/// One obstacle row: the half-plane of `point` at step `k`.
struct Pair {
    k: usize,
    normal: [f64; 2],
    point: [f64; 2],
    soft: f64,
    hard: f64,
}

/// The reference of one tick.
struct Reference {
    /// Reference speed (m/s).
    v_ref: f64,
    /// The heading error exceeds the turn-in-place angle.
    turning: bool,
    /// Reference positions of steps `1..=N` (base frame).
    points: Vec<[f64; 2]>,
    /// Reference headings of steps `1..=N` (rad, base frame).
    headings: Vec<f64>,
    /// Side of this tick's detour (−1 right, +1 left, 0 none).
    detour_side: f64,
}

/// The nominal rollout about which the dynamics are linearised.
struct Nominal {
    /// `(v̄_k, ω̄_k)`, `k = 0..N−1`.
    controls: Vec<(f64, f64)>,
    /// `θ̄_k`, `k = 0..N`.
    theta: Vec<f64>,
    /// `p̄_k`, `k = 0..N`.
    pos: Vec<[f64; 2]>,
}

fn scale(a: [f64; 2], s: f64) -> [f64; 2] {
    [a[0] * s, a[1] * s]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Slack on the limits (f32 outputs of f64 arithmetic).
    const EPS: f64 = 1e-5;

    /// A unicycle integrated finely over each tick (the commands are held over a tick).
    #[derive(Clone, Copy, Debug)]
    struct Robot {
        x: f64,
        y: f64,
        theta: f64,
        v: f64,
        w: f64,
    }

    impl Robot {
        fn new(x: f64, y: f64, theta: f64) -> Self {
            Robot {
                x,
                y,
                theta,
                v: 0.0,
                w: 0.0,
            }
        }
        fn pose(&self) -> Pose2 {
            Pose2::new(self.x as f32, self.y as f32, self.theta as f32)
        }
        fn apply(&mut self, out: &ControlOutput, dt: f64) {
            self.v = f64::from(out.linear_mps);
            self.w = f64::from(out.angular_rps);
            let sub = 20;
            let h = dt / f64::from(sub);
            for _ in 0..sub {
                self.x += h * self.v * self.theta.cos();
                self.y += h * self.v * self.theta.sin();
                self.theta += h * self.w;
            }
        }
        fn in_base(&self, q: [f64; 2]) -> [f32; 2] {
            let (s, c) = self.theta.sin_cos();
            let (dx, dy) = (q[0] - self.x, q[1] - self.y);
            [(c * dx + s * dy) as f32, (-s * dx + c * dy) as f32]
        }
    }

    /// Asserts the command is finite and within every limit, from the velocity `(v, ω)` the
    /// controller was given (clamped into the limits first, as the controller does).
    fn assert_within_limits(p: &ControllerParams, velocity: (f64, f64), out: &ControlOutput) {
        assert!(out.is_valid(), "{out:?}");
        let (v, w) = (f64::from(out.linear_mps), f64::from(out.angular_rps));
        let v_max = f64::from(p.max_linear_mps);
        let v_rev = f64::from(p.max_reverse_mps);
        let w_max = f64::from(p.max_angular_rps);
        let dt = f64::from(p.dt_s);
        assert!(v <= v_max + EPS && v >= -v_rev - EPS, "speed {out:?}");
        assert!(w.abs() <= w_max + EPS, "turn rate {out:?}");
        let v0 = velocity.0.clamp(-v_rev, v_max);
        let w0 = velocity.1.clamp(-w_max, w_max);
        let dv = f64::from(p.max_linear_accel_mps2) * dt;
        let dw = f64::from(p.max_angular_accel_rps2) * dt;
        assert!(
            (v - v0).abs() <= dv + EPS,
            "linear accel {velocity:?} -> {out:?}"
        );
        assert!(
            (w - w0).abs() <= dw + EPS,
            "angular accel {velocity:?} -> {out:?}"
        );
    }

    /// The people's world positions at a tick.
    type People<'a> = &'a dyn Fn(usize) -> Vec<[f64; 2]>;

    struct Trace {
        robots: Vec<Robot>,
        outputs: Vec<ControlOutput>,
        /// Smallest centre distance to an obstacle / a person over the run.
        min_obstacle: f64,
        min_person: f64,
    }

    /// Runs the closed loop for `ticks` ticks, checking the limits on every tick; `people(t)`
    /// gives the people's world positions at tick `t`.
    fn run(
        params: &ControllerParams,
        start: Robot,
        path: &[[f32; 2]],
        obstacles: &[[f64; 2]],
        people: People<'_>,
        ticks: usize,
    ) -> Trace {
        let mut ctrl = LocalController::new(params.clone()).unwrap();
        let dt = f64::from(params.dt_s);
        let mut robot = start;
        let mut trace = Trace {
            robots: vec![robot],
            outputs: Vec::new(),
            min_obstacle: f64::INFINITY,
            min_person: f64::INFINITY,
        };
        for t in 0..ticks {
            let obs: Vec<[f32; 2]> = obstacles.iter().map(|q| robot.in_base(*q)).collect();
            let ppl: Vec<[f32; 2]> = people(t).iter().map(|q| robot.in_base(*q)).collect();
            let velocity = (robot.v, robot.w);
            let out = ctrl.step(
                robot.pose(),
                (robot.v as f32, robot.w as f32),
                path,
                &obs,
                &ppl,
            );
            assert!(ctrl.is_valid());
            assert_within_limits(params, velocity, &out);
            robot.apply(&out, dt);
            for q in obstacles {
                trace.min_obstacle = trace.min_obstacle.min(dist([robot.x, robot.y], *q));
            }
            for q in people(t + 1) {
                trace.min_person = trace.min_person.min(dist([robot.x, robot.y], q));
            }
            trace.robots.push(robot);
            trace.outputs.push(out);
        }
        trace
    }

    /// Waypoints along the polyline `points`, at most `step` apart.
    fn polyline(points: &[[f32; 2]], step: f32) -> Vec<[f32; 2]> {
        let mut out = vec![points[0]];
        for w in points.windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            let n = (len / step).ceil().max(1.0) as usize;
            for i in 1..=n {
                let t = i as f32 / n as f32;
                out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            }
        }
        out
    }

    fn path_distance(path: &[[f32; 2]], q: [f64; 2]) -> f64 {
        path.windows(2)
            .map(|w| {
                let f = |p: [f32; 2]| [f64::from(p[0]), f64::from(p[1])];
                segment_distance(q, f(w[0]), f(w[1]))
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Points every `step` metres from `a` to `b` (a shelf face as a lidar sees it).
    fn wall(a: [f64; 2], b: [f64; 2], step: f64) -> Vec<[f64; 2]> {
        let n = (dist(a, b) / step).ceil() as usize;
        (0..=n)
            .map(|i| {
                let t = i as f64 / n as f64;
                [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
            })
            .collect()
    }

    fn nobody(_: usize) -> Vec<[f64; 2]> {
        Vec::new()
    }

    fn straight() -> Vec<[f32; 2]> {
        polyline(&[[0.0, 0.0], [5.0, 0.0]], 0.5)
    }

    /// The soft (centre) distances of the default parameters.
    fn soft_obstacle() -> f64 {
        let p = ControllerParams::default();
        f64::from(p.robot_radius_m + p.safety_distance_m)
    }
    fn hard_obstacle() -> f64 {
        let p = ControllerParams::default();
        f64::from(p.robot_radius_m + p.hard_margin_m)
    }

    /// Asserts the run ends arrived, stopped, within the goal tolerance.
    fn assert_arrived(tr: &Trace, goal: [f32; 2]) {
        let p = ControllerParams::default();
        let last = tr.outputs.last().unwrap();
        let r = tr.robots.last().unwrap();
        assert_eq!(last.status, ControlStatus::Arrived);
        assert_eq!((last.linear_mps, last.angular_rps), (0.0, 0.0));
        let d = dist([r.x, r.y], [f64::from(goal[0]), f64::from(goal[1])]);
        assert!(
            d < f64::from(p.goal_tolerance_m),
            "ended {d} m from the goal"
        );
    }

    #[test]
    fn default_parameters_are_valid_and_bad_ones_are_rejected() {
        let good = ControllerParams::default();
        assert_eq!(good.validate(), Ok(()));
        type Spoil = fn(&mut ControllerParams);
        let bad: [(&str, Spoil); 8] = [
            ("horizon", |p| p.horizon = 0),
            ("dt_s", |p| p.dt_s = f32::NAN),
            ("max_linear_mps", |p| p.max_linear_mps = -0.1),
            ("max_reverse_mps", |p| p.max_reverse_mps = f32::INFINITY),
            ("hard_margin_m", |p| p.hard_margin_m = 0.5),
            ("turn_in_place_rad", |p| p.turn_in_place_rad = 0.1),
            ("max_obstacles", |p| p.max_obstacles = 0),
            ("max_iterations", |p| p.max_iterations = 0),
        ];
        for (name, spoil) in bad {
            let mut p = good.clone();
            spoil(&mut p);
            match LocalController::new(p) {
                Err(ControllerError::InvalidParameter { name: got, .. }) => assert_eq!(got, name),
                Ok(_) => panic!("{name}: accepted"),
            }
        }
    }

    #[test]
    fn follows_a_straight_path_and_stops_at_its_end() {
        let params = ControllerParams::default();
        let path = straight();
        // Start 0.3 m off the path, heading 0.2 rad away from it.
        let tr = run(&params, Robot::new(0.0, 0.3, 0.2), &path, &[], &nobody, 200);
        // Settled after 3 s: the lateral error stays under 0.1 m.
        for r in tr.robots.iter().skip(30) {
            assert!(r.y.abs() < 0.1, "lateral error {} at x = {}", r.y, r.x);
        }
        // It drives at the top speed somewhere (it does not creep).
        assert!(tr.outputs.iter().any(|o| o.linear_mps >= 0.399));
        assert_arrived(&tr, *path.last().unwrap());
    }

    #[test]
    fn follows_an_l_shaped_path() {
        let params = ControllerParams::default();
        let path = polyline(&[[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]], 0.5);
        let tr = run(&params, Robot::new(0.0, 0.0, 0.0), &path, &[], &nobody, 250);
        let worst = tr
            .robots
            .iter()
            .map(|r| path_distance(&path, [r.x, r.y]))
            .fold(0.0, f64::max);
        assert!(worst < 0.1, "lateral error {worst}");
        assert_arrived(&tr, *path.last().unwrap());
    }

    #[test]
    fn turns_in_place_toward_a_path_behind_it() {
        let params = ControllerParams::default();
        let path = polyline(&[[0.0, 0.0], [-3.0, 0.0]], 0.5);
        let tr = run(&params, Robot::new(0.0, 0.0, 0.0), &path, &[], &nobody, 200);
        let first = tr.outputs.first().unwrap();
        assert_eq!(first.status, ControlStatus::TurningInPlace);
        // While turning in place it does not drive off (it starts at rest).
        for (r, o) in tr.robots.iter().zip(&tr.outputs) {
            if o.status == ControlStatus::TurningInPlace {
                assert!(
                    r.x.abs() < 0.05 && r.y.abs() < 0.05,
                    "drove while turning: {r:?}"
                );
            }
        }
        assert_arrived(&tr, *path.last().unwrap());
    }

    #[test]
    fn stops_before_an_obstacle_it_cannot_pass() {
        let params = ControllerParams::default();
        // A 1.2 m wide passage (shelf returns every 5 cm) with a point on the path 1 m ahead:
        // passing it would take 0.27 m to the point and 0.27 m (plus the thinning margin) to
        // a shelf 0.6 m away at once, cutting 0.25 m into both safety distances.
        let mut obstacles = wall([0.0, 0.6], [3.0, 0.6], 0.05);
        obstacles.extend(wall([0.0, -0.6], [3.0, -0.6], 0.05));
        let block = [1.0, 0.0];
        obstacles.push(block);
        let tr = run(
            &params,
            Robot::new(0.0, 0.0, 0.0),
            &straight(),
            &obstacles,
            &nobody,
            100,
        );
        let r = tr.robots.last().unwrap();
        let to_block = dist([r.x, r.y], block);
        assert!(
            tr.min_obstacle >= hard_obstacle(),
            "came within {}",
            tr.min_obstacle
        );
        // It stops at the safety distance, not short of it by much, and stays stopped.
        assert!(
            to_block >= soft_obstacle() - 0.01 && to_block < soft_obstacle() + 0.1,
            "stopped {to_block} m from the point"
        );
        for o in tr.outputs.iter().skip(60) {
            assert_eq!(o.linear_mps, 0.0);
        }
        // It slowed down on the way: no stop from full speed at the last moment.
        let before = tr.outputs.iter().position(|o| o.linear_mps == 0.0).unwrap();
        assert!(before > 10);
    }

    #[test]
    fn passes_an_obstacle_slightly_off_the_path() {
        let params = ControllerParams::default();
        let path = straight();
        let tr = run(
            &params,
            Robot::new(0.0, 0.0, 0.0),
            &path,
            &[[2.0, 0.15]],
            &nobody,
            200,
        );
        assert!(
            tr.min_obstacle >= soft_obstacle() - 0.01,
            "came within {}",
            tr.min_obstacle
        );
        // Back on the path after passing it.
        for r in tr.robots.iter().filter(|r| r.x > 3.8) {
            assert!(r.y.abs() < 0.1, "lateral error {} at x = {}", r.y, r.x);
        }
        assert_arrived(&tr, *path.last().unwrap());
    }

    #[test]
    fn passes_a_point_on_the_path_in_open_space() {
        let params = ControllerParams::default();
        let path = straight();
        let tr = run(
            &params,
            Robot::new(0.0, 0.0, 0.0),
            &path,
            &[[1.5, 0.0]],
            &nobody,
            200,
        );
        assert!(tr.min_obstacle >= soft_obstacle() - 0.01);
        assert_arrived(&tr, *path.last().unwrap());
    }

    #[test]
    fn keeps_its_distance_from_a_person_crossing_the_path() {
        let params = ControllerParams::default();
        let path = straight();
        // A shopper walking across the path 2 m ahead at 0.4 m/s.
        let people = |t: usize| vec![[2.0, -2.0 + 0.04 * t as f64]];
        let tr = run(&params, Robot::new(0.0, 0.0, 0.0), &path, &[], &people, 200);
        let clearance = tr.min_person - f64::from(params.robot_radius_m);
        assert!(
            clearance >= f64::from(params.person_distance_m) - 0.02,
            "clearance {clearance}"
        );
        assert_arrived(&tr, *path.last().unwrap());
    }

    #[test]
    fn steps_aside_for_a_person_walking_toward_it() {
        let params = ControllerParams::default();
        let path = straight();
        // A shopper walking down the path toward the robot at 0.2 m/s, 0.1 m off it.
        let people = |t: usize| vec![[4.0 - 0.02 * t as f64, 0.1]];
        let tr = run(&params, Robot::new(0.0, 0.0, 0.0), &path, &[], &people, 250);
        let clearance = tr.min_person - f64::from(params.robot_radius_m);
        assert!(
            clearance >= f64::from(params.person_distance_m) - 0.02,
            "clearance {clearance}"
        );
        // It stepped aside (to the right, away from the person's side of the path).
        assert!(tr.robots.iter().any(|r| r.y < -0.3));
        assert_arrived(&tr, *path.last().unwrap());
    }

    #[test]
    fn estimates_a_walking_persons_velocity_and_ignores_jitter() {
        let params = ControllerParams::default();
        let mut ctrl = LocalController::new(params.clone()).unwrap();
        // Robot at (1, 1) facing +y; a person walking along +x at 0.5 m/s in the map.
        let pose = Pose2::new(1.0, 1.0, std::f32::consts::FRAC_PI_2);
        let mut last = Vec::new();
        for t in 0..10 {
            let x = -1.0 + 0.05 * t as f32;
            // The person at map (x, 2): base frame (1, 1 − x) for this pose.
            last = ctrl.track_people(pose, &[[1.0, 1.0 - x]]);
        }
        let map_v = ctrl.tracks[0].velocity;
        assert!(
            (map_v[0] - 0.5).abs() < 0.01 && map_v[1].abs() < 1e-4,
            "{map_v:?}"
        );
        // In the base frame (x forward = map +y) the person moves toward −y.
        assert!(
            last[0][0].abs() < 1e-4 && (last[0][1] + 0.5).abs() < 0.01,
            "{last:?}"
        );
        // A person standing with ±1 cm of jitter is predicted standing.
        let mut ctrl = LocalController::new(params).unwrap();
        for t in 0..10 {
            let j = if t % 2 == 0 { 0.01 } else { -0.01 };
            last = ctrl.track_people(Pose2::IDENTITY, &[[1.0 + j, 0.5]]);
        }
        assert_eq!(last, vec![[0.0, 0.0]]);
    }

    #[test]
    fn sudden_obstacle_inside_the_stopping_distance_brakes_as_infeasible() {
        let params = ControllerParams::default();
        let mut ctrl = LocalController::new(params.clone()).unwrap();
        // At 0.4 m/s the robot needs 0.11 m to stop; the point is 0.30 m ahead and the hard
        // distance is 0.27 m.
        let out = ctrl.step(
            Pose2::IDENTITY,
            (0.4, 0.0),
            &straight(),
            &[[0.30, 0.0]],
            &[],
        );
        assert_eq!(out.status, ControlStatus::Braking(BrakeReason::Infeasible));
        assert!(out.iterations > 0);
        // Decelerating at the limit, not an abrupt stop; not turning (the path is ahead).
        let dv = f64::from(params.max_linear_accel_mps2 * params.dt_s);
        assert!(
            (f64::from(out.linear_mps) - (0.4 - dv)).abs() < 1e-6,
            "{out:?}"
        );
        assert_eq!(out.angular_rps, 0.0);
        assert_within_limits(&params, (0.4, 0.0), &out);
    }

    #[test]
    fn iteration_limit_brakes() {
        let params = ControllerParams {
            max_iterations: 1,
            ..ControllerParams::default()
        };
        let mut ctrl = LocalController::new(params.clone()).unwrap();
        let out = ctrl.step(Pose2::IDENTITY, (0.3, 0.2), &straight(), &[[1.0, 0.6]], &[]);
        assert_eq!(
            out.status,
            ControlStatus::Braking(BrakeReason::IterationLimit)
        );
        assert_eq!(out.iterations, 1);
        assert!(out.linear_mps < 0.3 && out.linear_mps > 0.0, "{out:?}");
        assert_within_limits(&params, (0.3, 0.2), &out);
    }

    #[test]
    fn non_finite_input_brakes_as_bad_input() {
        let params = ControllerParams::default();
        let path = straight();
        let nan = f32::NAN;
        let inf = f32::INFINITY;
        #[derive(Clone)]
        struct Case {
            pose: Pose2,
            velocity: (f32, f32),
            path: Vec<[f32; 2]>,
            obstacles: Vec<[f32; 2]>,
            people: Vec<[f32; 2]>,
        }
        let ok = Case {
            pose: Pose2::IDENTITY,
            velocity: (0.3, 0.0),
            path: path.clone(),
            obstacles: vec![],
            people: vec![],
        };
        let cases = [
            Case {
                pose: Pose2 {
                    x: nan,
                    y: 0.0,
                    theta: 0.0,
                },
                ..ok.clone()
            },
            Case {
                pose: Pose2 {
                    x: 0.0,
                    y: 0.0,
                    theta: inf,
                },
                ..ok.clone()
            },
            Case {
                velocity: (nan, 0.0),
                ..ok.clone()
            },
            Case {
                path: vec![[0.0, 0.0], [nan, 1.0]],
                ..ok.clone()
            },
            Case {
                obstacles: vec![[1.0, -inf]],
                ..ok.clone()
            },
            Case {
                people: vec![[nan, nan]],
                ..ok.clone()
            },
        ];
        for Case {
            pose,
            velocity,
            path,
            obstacles,
            people,
        } in cases
        {
            let mut ctrl = LocalController::new(params.clone()).unwrap();
            // A tick at 0.3 m/s first, so a non-finite velocity brakes from the last command.
            let first = ctrl.step(Pose2::IDENTITY, (0.3, 0.0), &straight(), &[], &[]);
            let out = ctrl.step(pose, velocity, &path, &obstacles, &people);
            assert_eq!(out.status, ControlStatus::Braking(BrakeReason::BadInput));
            assert!(out.is_valid() && ctrl.is_valid());
            assert_eq!(out.angular_rps, 0.0);
            let from = if velocity.0.is_finite() {
                0.3
            } else {
                first.linear_mps
            };
            assert!(out.linear_mps < from && out.linear_mps >= 0.0, "{out:?}");
        }
    }

    #[test]
    fn absurd_finite_input_brakes_without_panicking() {
        let params = ControllerParams::default();
        let mut ctrl = LocalController::new(params.clone()).unwrap();
        let far = vec![[3.0e38, -3.0e38], [-3.0e38, 3.0e38]];
        let out = ctrl.step(
            Pose2::new(1.0e30, -1.0e30, 0.5),
            (1e30, -1e30),
            &far,
            &[],
            &[],
        );
        assert!(matches!(out.status, ControlStatus::Braking(_)), "{out:?}");
        assert_within_limits(&params, (1e30, -1e30), &out);
    }

    #[test]
    fn empty_path_brakes_to_a_stop() {
        let params = ControllerParams::default();
        let mut ctrl = LocalController::new(params.clone()).unwrap();
        let mut velocity = (0.4, 1.0);
        for _ in 0..20 {
            let out = ctrl.step(Pose2::IDENTITY, velocity, &[], &[], &[]);
            assert_eq!(out.status, ControlStatus::Braking(BrakeReason::EmptyPath));
            assert_within_limits(
                &params,
                (f64::from(velocity.0), f64::from(velocity.1)),
                &out,
            );
            velocity = (out.linear_mps, out.angular_rps);
        }
        assert_eq!(velocity, (0.0, 0.0));
    }

    #[test]
    fn braking_does_not_turn_toward_the_nearer_obstacle() {
        let params = ControllerParams::default();
        // The path turns left; an obstacle 0.28 m ahead forces a brake (infeasible).
        let path = polyline(&[[0.0, 0.0], [0.2, 0.0], [0.2, 2.0]], 0.25);
        let ahead = [0.28, -0.02];
        let mut ctrl = LocalController::new(params.clone()).unwrap();
        let free = ctrl.step(Pose2::IDENTITY, (0.4, 0.0), &path, &[ahead], &[]);
        assert_eq!(free.status, ControlStatus::Braking(BrakeReason::Infeasible));
        assert!(free.angular_rps > 0.0, "turns toward the path: {free:?}");
        // With a nearer obstacle ahead on the left, it does not turn left.
        let mut ctrl = LocalController::new(params).unwrap();
        let out = ctrl.step(
            Pose2::IDENTITY,
            (0.4, 0.0),
            &path,
            &[ahead, [0.25, 0.1]],
            &[],
        );
        assert!(matches!(out.status, ControlStatus::Braking(_)), "{out:?}");
        assert!(out.angular_rps <= 0.0, "{out:?}");
    }

    #[test]
    fn solver_statuses_map_to_brake_reasons() {
        use SolverStatus as S;
        assert_eq!(brake_reason(S::Solved), None);
        assert_eq!(brake_reason(S::AlmostSolved), None);
        for s in [
            S::PrimalInfeasible,
            S::DualInfeasible,
            S::AlmostPrimalInfeasible,
            S::AlmostDualInfeasible,
        ] {
            assert_eq!(brake_reason(s), Some(BrakeReason::Infeasible));
        }
        for s in [S::MaxIterations, S::MaxTime] {
            assert_eq!(brake_reason(s), Some(BrakeReason::IterationLimit));
        }
        for s in [
            S::Unsolved,
            S::NumericalError,
            S::InsufficientProgress,
            S::CallbackTerminated,
        ] {
            assert_eq!(brake_reason(s), Some(BrakeReason::SolverError));
        }
    }

    #[test]
    fn the_same_inputs_give_the_same_outputs() {
        let params = ControllerParams::default();
        let obstacles = [[1.0, 0.3], [1.2, -0.5], [0.4, 0.7]];
        let people = |t: usize| vec![[2.5 - 0.03 * t as f64, 0.4]];
        let path = polyline(&[[0.0, 0.0], [2.0, 0.5], [3.0, 2.0]], 0.5);
        let a = run(
            &params,
            Robot::new(0.0, 0.0, 0.1),
            &path,
            &obstacles,
            &people,
            80,
        );
        let b = run(
            &params,
            Robot::new(0.0, 0.0, 0.1),
            &path,
            &obstacles,
            &people,
            80,
        );
        assert_eq!(a.outputs, b.outputs);
    }

    fn point() -> impl Strategy<Value = [f32; 2]> {
        [-2.5f32..2.5, -2.5f32..2.5]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]

        /// Any finite inputs: the command is finite and within every limit, whatever the
        /// status, and the controller keeps its invariant.
        #[test]
        fn one_tick_stays_within_the_limits(
            path in prop::collection::vec([-4.0f32..4.0, -4.0f32..4.0], 0..6),
            x in -3.0f32..3.0, y in -3.0f32..3.0, theta in -10.0f32..10.0,
            v in -1.0f32..1.0, w in -3.0f32..3.0,
            obstacles in prop::collection::vec(point(), 0..40),
            people in prop::collection::vec(point(), 0..4),
            reverse in 0.0f32..0.3,
            warm in 0usize..3,
        ) {
            let params = ControllerParams { max_reverse_mps: reverse, ..ControllerParams::default() };
            let mut ctrl = LocalController::new(params.clone()).unwrap();
            // Pose2 fields are public: an unwrapped heading must be handled too.
            let pose = Pose2 { x, y, theta };
            for _ in 0..warm {
                let _ = ctrl.step(pose, (v, w), &path, &obstacles, &people);
            }
            let out = ctrl.step(pose, (v, w), &path, &obstacles, &people);
            assert_within_limits(&params, (f64::from(v), f64::from(w)), &out);
            prop_assert!(ctrl.is_valid());
        }

        /// Closed loop among random static points (all at least the soft distance from the
        /// start): every tick within the limits, and the robot never comes within the hard
        /// distance of a point (less 1 cm of linearisation error).
        #[test]
        fn closed_loop_keeps_the_limits_and_the_hard_distance(
            corners in prop::collection::vec([-3.0f32..3.0, -3.0f32..3.0], 1..4),
            obstacles in prop::collection::vec([-3.0f64..3.0, -3.0f64..3.0], 0..10),
            theta in -3.1f64..3.1,
        ) {
            let params = ControllerParams::default();
            let mut waypoints = vec![[0.0f32, 0.0]];
            waypoints.extend(corners);
            let path = polyline(&waypoints, 0.5);
            let obstacles: Vec<[f64; 2]> = obstacles
                .into_iter()
                .filter(|q| norm(*q) >= soft_obstacle())
                .collect();
            let tr = run(&params, Robot::new(0.0, 0.0, theta), &path, &obstacles, &nobody, 60);
            prop_assert!(
                tr.min_obstacle >= hard_obstacle() - 0.01,
                "came within {} of a point", tr.min_obstacle
            );
        }
    }
}
