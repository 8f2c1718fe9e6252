//! Phase "gate": the command gate (`command_gate.rs`) on a scripted sequence of requests,
//! sensor ages and scans that trips every one of its reasons, each output checked against the
//! gate's own invariant.

use crate::ScenarioError;
use crate::checksum::Fnv64;
use crate::world::{self, BEAMS};
use contextslam_core::command_gate::{CommandGate, GateLimits, GateOutput, GateReasons, Twist};
use contextslam_core::{BeamReading, LaserScan, Pose2, Timestamp};

/// The scan a step shows the gate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum View {
    /// The room from its centre: nothing within 2 m.
    Clear,
    /// A person's legs 0.30 m straight ahead (beams within ±5°): in the forward stop zone.
    PersonAhead,
    /// A return 0.20 m to the left (80°): inside the 0.22 m footprint, so not even turning is
    /// allowed.
    Touching,
    /// No scan at all.
    Missing,
}

/// One step of the script.
#[derive(Clone, Copy, Debug)]
struct GateStep {
    /// Time since the previous step (ms); negative runs the clock backwards.
    dt_ms: i64,
    request: Twist,
    /// Age of the last lidar message (ms); `None`: there is none.
    lidar_age_ms: Option<i64>,
    /// Age of the last odometry message (ms); `None`: there is none.
    odometry_age_ms: Option<i64>,
    view: View,
}

const fn step(dt_ms: i64, linear: f32, angular: f32, view: View) -> GateStep {
    GateStep {
        dt_ms,
        request: Twist {
            linear_mps: linear,
            angular_rps: angular,
        },
        lidar_age_ms: Some(20),
        odometry_age_ms: Some(10),
        view,
    }
}

const fn with_ages(mut s: GateStep, lidar: Option<i64>, odometry: Option<i64>) -> GateStep {
    s.lidar_age_ms = lidar;
    s.odometry_age_ms = odometry;
    s
}

use View::{Clear, Missing, PersonAhead, Touching};

/// Number of steps of the script.
pub const GATE_STEPS: usize = 46;

/// 20 Hz requests: a ramp up to the speed limit under a too-fast request (clamped and
/// acceleration-limited, then clamped only), a turn, then each stop reason in turn with normal
/// driving between them, a late call (its `dt` capped at the odometry timeout) and a reverse
/// past a person in front (allowed: the stop zone is ahead).
const SCRIPT: [GateStep; GATE_STEPS] = [
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.5, 0.0, Clear),
    step(50, 0.3, 2.0, Clear),
    step(50, 0.3, 2.0, Clear),
    step(50, 0.3, 2.0, Clear),
    step(50, 0.3, 2.0, Clear),
    with_ages(step(50, 0.3, 0.0, Clear), Some(600), Some(10)),
    step(50, 0.3, 0.0, Clear),
    step(50, 0.3, 0.0, Clear),
    step(50, 0.3, 0.0, Clear),
    step(50, f32::NAN, 0.0, Clear),
    step(50, 0.3, 0.0, PersonAhead),
    step(50, 0.3, 0.0, PersonAhead),
    step(50, 0.3, 0.0, PersonAhead),
    step(50, -0.3, 0.0, PersonAhead),
    step(50, -0.3, 0.0, PersonAhead),
    step(50, -0.3, 0.0, PersonAhead),
    step(50, -0.3, 0.0, PersonAhead),
    step(50, 0.0, 0.5, Touching),
    with_ages(step(50, 0.1, 0.0, Clear), Some(20), None),
    step(-100, 0.1, 0.0, Clear),
    step(50, 0.2, -0.4, Clear),
    step(50, 0.2, -0.4, Clear),
    step(50, 0.2, -0.4, Clear),
    step(50, 0.2, -0.4, Clear),
    step(50, 0.2, -0.4, Clear),
    step(50, 0.2, -0.4, Clear),
    step(1000, 0.4, 0.0, Clear),
    step(50, 0.4, 0.0, Missing),
    step(50, 0.1, 0.1, Clear),
    step(50, f32::INFINITY, 0.0, Clear),
    with_ages(step(50, 0.1, 0.0, Clear), None, Some(10)),
];

/// The reasons, in bit order, for counting.
pub const REASONS: [GateReasons; 7] = [
    GateReasons::CLAMPED_SPEED,
    GateReasons::ACCEL_LIMITED,
    GateReasons::STALE_LIDAR,
    GateReasons::STALE_ODOMETRY,
    GateReasons::OBSTACLE,
    GateReasons::NON_FINITE,
    GateReasons::CLOCK_BACKWARDS,
];

/// What the gate phase did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GateSummary {
    /// Steps run.
    pub steps: u32,
    /// Outputs that were a stop (a stop reason set).
    pub stops: u32,
    /// How often each of [`REASONS`] was set.
    pub reason_counts: [u32; 7],
    /// Outputs that broke the gate's invariant (see [`check`]); 0 when it held.
    pub violations: u32,
    /// Largest |linear| output (m/s).
    pub max_abs_linear: f32,
    /// Largest |angular| output (rad/s).
    pub max_abs_angular: f32,
    /// Every output, in order.
    pub outputs: [GateOutput; GATE_STEPS],
}

/// Relative slack of the acceleration check: the gate computes `accel · dt` with `dt` from an
/// f64 product rounded to f32, and the step with one f32 addition.
const ACCEL_SLACK: f32 = 1e-5;

/// True when `out` keeps the gate's invariant given the previous output and the time since
/// the previous call (`None`: first call or the clock ran backwards, so no ramp is owed): a
/// finite twist within the speed limits; zero whenever a stop reason is set; otherwise within
/// `accel · min(dt, odometry_timeout)` of the previous output on each axis, unless it is zero
/// (stopping is always allowed).
#[must_use]
pub fn check(l: &GateLimits, prev: Twist, dt_us: Option<u64>, out: &GateOutput) -> bool {
    let t = out.twist;
    let within = t.is_finite()
        && t.linear_mps <= l.max_linear_mps
        && t.linear_mps >= -l.max_reverse_mps
        && libm::fabsf(t.angular_rps) <= l.max_angular_rps;
    if !within {
        return false;
    }
    if out.reasons.is_stop() {
        return t == Twist::ZERO;
    }
    if t == Twist::ZERO {
        return true;
    }
    // The gate treats the first call (and the call after the clock ran backwards) as dt = 0.
    let dt_s = dt_us.map_or(0.0, |d| d.min(l.odometry_timeout_us) as f32 * 1e-6);
    let ok = |from: f32, to: f32, accel: f32| {
        let allowed = accel * dt_s;
        libm::fabsf(to - from) <= allowed * (1.0 + ACCEL_SLACK) + 1e-7
    };
    ok(prev.linear_mps, t.linear_mps, l.max_linear_accel_mps2)
        && ok(prev.angular_rps, t.angular_rps, l.max_angular_accel_rps2)
}

fn readings_for(view: View, out: &mut [BeamReading; BEAMS]) {
    let g = world::laser();
    // The room seen from a point near its centre, facing +x: walls 2 m or more away.
    let pose = Pose2::new(0.3, 0.3, 0.0);
    for (i, r) in out.iter_mut().enumerate() {
        let bearing = g.angle_min + g.angle_increment * i as f32;
        let wall = world::ray_cast([pose.x, pose.y], pose.theta + bearing, &world::WALLS);
        let deg = bearing * (180.0 / core::f32::consts::PI);
        let range = match view {
            PersonAhead if libm::fabsf(deg) <= 5.5 => 0.30,
            Touching if libm::fabsf(deg - 80.0) <= 0.5 => 0.20,
            _ => wall,
        };
        *r = if range < g.max_range {
            BeamReading::Range(range)
        } else {
            BeamReading::NoReturn
        };
    }
}

fn code(h: &mut Fnv64, out: &GateOutput) {
    h.f32(out.twist.linear_mps);
    h.f32(out.twist.angular_rps);
    h.u8(out.reasons.bits());
}

fn ms(v: i64) -> i64 {
    v.saturating_mul(1000)
}

/// Runs the script; hashes every output into `h`.
pub fn run(h: &mut Fnv64) -> Result<GateSummary, ScenarioError> {
    let limits = GateLimits::default();
    let mut gate = CommandGate::new(limits).map_err(ScenarioError::Gate)?;
    let geometry = world::laser();
    let mut clear = [BeamReading::NoReturn; BEAMS];
    let mut person = [BeamReading::NoReturn; BEAMS];
    let mut touching = [BeamReading::NoReturn; BEAMS];
    readings_for(Clear, &mut clear);
    readings_for(PersonAhead, &mut person);
    readings_for(Touching, &mut touching);
    let mut summary = GateSummary {
        steps: 0,
        stops: 0,
        reason_counts: [0; 7],
        violations: 0,
        max_abs_linear: 0.0,
        max_abs_angular: 0.0,
        outputs: [GateOutput {
            twist: Twist::ZERO,
            reasons: GateReasons::NONE,
        }; GATE_STEPS],
    };
    let mut now = Timestamp(10_000_000);
    let mut previous_now: Option<Timestamp> = None;
    for (s, slot) in SCRIPT.iter().zip(summary.outputs.iter_mut()) {
        now = now.saturating_add_micros(ms(s.dt_ms));
        let lidar = s
            .lidar_age_ms
            .map(|a| now.saturating_add_micros(ms(a).saturating_neg()));
        let odometry = s
            .odometry_age_ms
            .map(|a| now.saturating_add_micros(ms(a).saturating_neg()));
        let readings = match s.view {
            Clear | Missing => &clear,
            PersonAhead => &person,
            Touching => &touching,
        };
        // The scan was taken when the last lidar message came (or now when there is none, so
        // only the missing message makes the lidar stale).
        let scan = LaserScan::<BEAMS>::new(lidar.unwrap_or(now), geometry, readings, None)
            .map_err(ScenarioError::Scan)?;
        let scan = (s.view != Missing).then_some(&scan);
        let prev = gate.previous_output();
        let dt_us = match previous_now {
            None => Some(0),
            Some(p) if now.0 < p.0 => None,
            Some(p) => Some(now.0.abs_diff(p.0)),
        };
        previous_now = Some(now);
        let out = gate.apply(now, s.request, lidar, odometry, scan);
        if !check(&limits, prev, dt_us, &out) || !gate.is_valid() {
            summary.violations = summary.violations.saturating_add(1);
        }
        if out.reasons.is_stop() {
            summary.stops = summary.stops.saturating_add(1);
        }
        for (count, reason) in summary.reason_counts.iter_mut().zip(REASONS) {
            if out.reasons.contains(reason) {
                *count = count.saturating_add(1);
            }
        }
        summary.max_abs_linear = summary
            .max_abs_linear
            .max(libm::fabsf(out.twist.linear_mps));
        summary.max_abs_angular = summary
            .max_abs_angular
            .max(libm::fabsf(out.twist.angular_rps));
        summary.steps = summary.steps.saturating_add(1);
        code(h, &out);
        *slot = out;
    }
    Ok(summary)
}
