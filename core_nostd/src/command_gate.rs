//! The command gate: every velocity command passes through it on its way to the base.
//!
//! It is the last check before the wheels, small enough to be read in one sitting (and to
//! run on a safety monitor of its own). It stops the robot at once when the request is not
//! finite, when the lidar or the odometry is stale, or when the raw scan shows a return in the
//! stop zone of the motion; otherwise it clamps the request to the speed limits and limits its
//! change from the previous output by the accelerations. The planners above it (§3.6.1:
//! costmap, global planner, local controller) are expected never to trip it; the gate is what
//! holds when they are wrong.

use crate::laser_scan::LaserScan;
use crate::time::Timestamp;

/// A velocity command for a differential base.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist {
    /// Forward speed (m/s); negative is reverse.
    pub linear_mps: f32,
    /// Turn rate, counter-clockwise positive (rad/s).
    pub angular_rps: f32,
}

impl Twist {
    /// Standing still.
    pub const ZERO: Twist = Twist {
        linear_mps: 0.0,
        angular_rps: 0.0,
    };

    /// True when both components are finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.linear_mps.is_finite() && self.angular_rps.is_finite()
    }
}

/// The gate's limits.
///
/// Invariant ([`GateLimits::is_valid`]): every field finite; speeds, accelerations, timeouts
/// and the robot radius > 0; the reverse speed, stop distance and side margin ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GateLimits {
    /// Forward speed limit (m/s).
    pub max_linear_mps: f32,
    /// Reverse speed limit (m/s, a magnitude; 0 forbids reversing).
    pub max_reverse_mps: f32,
    /// Turn-rate limit (rad/s, a magnitude).
    pub max_angular_rps: f32,
    /// Linear acceleration limit (m/s²).
    pub max_linear_accel_mps2: f32,
    /// Angular acceleration limit (rad/s²).
    pub max_angular_accel_rps2: f32,
    /// A lidar stamp further than this from `now` (either way) is stale (µs).
    pub lidar_timeout_us: u64,
    /// An odometry stamp further than this from `now` (either way) is stale (µs). Also the
    /// longest gap between two calls that counts for the acceleration limit.
    pub odometry_timeout_us: u64,
    /// Length of the stop zone beyond the robot's radius, ahead of (or behind) it (m).
    pub stop_distance_m: f32,
    /// Radius of the robot's footprint disc (m). The gate lets a turn in place through beside a
    /// touching return because a disc turning about its centre comes no closer to anything: a
    /// base of another shape must give its circumscribed radius here.
    pub robot_radius_m: f32,
    /// Half-width of the stop zone beyond the radius, and margin of the touching disc (m).
    pub side_margin_m: f32,
}

impl Default for GateLimits {
    fn default() -> Self {
        GateLimits {
            max_linear_mps: 0.4,
            max_reverse_mps: 0.15,
            max_angular_rps: 1.2,
            max_linear_accel_mps2: 0.6,
            max_angular_accel_rps2: 2.5,
            lidar_timeout_us: 500_000,
            odometry_timeout_us: 200_000,
            stop_distance_m: 0.12,
            robot_radius_m: 0.22,
            side_margin_m: 0.03,
        }
    }
}

/// The field of [`GateLimits`] that is out of range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GateLimitsError {
    /// `max_linear_mps` not finite and > 0.
    MaxLinear,
    /// `max_reverse_mps` not finite and ≥ 0.
    MaxReverse,
    /// `max_angular_rps` not finite and > 0.
    MaxAngular,
    /// `max_linear_accel_mps2` not finite and > 0.
    MaxLinearAccel,
    /// `max_angular_accel_rps2` not finite and > 0.
    MaxAngularAccel,
    /// `lidar_timeout_us` is 0.
    LidarTimeout,
    /// `odometry_timeout_us` is 0.
    OdometryTimeout,
    /// `stop_distance_m` not finite and ≥ 0.
    StopDistance,
    /// `robot_radius_m` not finite and > 0.
    RobotRadius,
    /// `side_margin_m` not finite and ≥ 0.
    SideMargin,
}

fn positive(v: f32) -> bool {
    v.is_finite() && v > 0.0
}

fn non_negative(v: f32) -> bool {
    v.is_finite() && v >= 0.0
}

impl GateLimits {
    /// Checks the invariant, naming the first field that breaks it.
    ///
    /// # Errors
    /// The [`GateLimitsError`] of the first bad field, in declaration order.
    pub fn validate(&self) -> Result<(), GateLimitsError> {
        use GateLimitsError as E;
        let checks = [
            (positive(self.max_linear_mps), E::MaxLinear),
            (non_negative(self.max_reverse_mps), E::MaxReverse),
            (positive(self.max_angular_rps), E::MaxAngular),
            (positive(self.max_linear_accel_mps2), E::MaxLinearAccel),
            (positive(self.max_angular_accel_rps2), E::MaxAngularAccel),
            (self.lidar_timeout_us > 0, E::LidarTimeout),
            (self.odometry_timeout_us > 0, E::OdometryTimeout),
            (non_negative(self.stop_distance_m), E::StopDistance),
            (positive(self.robot_radius_m), E::RobotRadius),
            (non_negative(self.side_margin_m), E::SideMargin),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some(&(_, e)) => Err(e),
            None => Ok(()),
        }
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.validate().is_ok()
    }
}

/// Why the output differs from the request: a small bit set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GateReasons(u8);

impl GateReasons {
    /// Nothing changed the request.
    pub const NONE: GateReasons = GateReasons(0);
    /// The request exceeded a speed limit and was clamped.
    pub const CLAMPED_SPEED: GateReasons = GateReasons(1);
    /// The change from the previous output was limited by an acceleration.
    pub const ACCEL_LIMITED: GateReasons = GateReasons(1 << 1);
    /// No lidar, no scan, or a lidar stamp older (or newer) than the timeout: stopped.
    pub const STALE_LIDAR: GateReasons = GateReasons(1 << 2);
    /// No odometry, or an odometry stamp older (or newer) than the timeout: stopped.
    pub const STALE_ODOMETRY: GateReasons = GateReasons(1 << 3);
    /// A return in the stop zone of the motion, touching the footprint on the side the motion
    /// goes, or inside the footprint: stopped.
    pub const OBSTACLE: GateReasons = GateReasons(1 << 4);
    /// The request was not finite: stopped.
    pub const NON_FINITE: GateReasons = GateReasons(1 << 5);
    /// `now` went back before the previous call's: stopped, the ramp restarts from zero.
    pub const CLOCK_BACKWARDS: GateReasons = GateReasons(1 << 6);

    /// The raw bits.
    #[must_use]
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// True when no reason is set.
    #[must_use]
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// True when every reason of `other` is set in `self`.
    #[must_use]
    pub const fn contains(self, other: GateReasons) -> bool {
        self.0 & other.0 == other.0
    }

    /// `self` with the reasons of `other` added.
    #[must_use]
    pub const fn with(self, other: GateReasons) -> GateReasons {
        GateReasons(self.0 | other.0)
    }

    /// True when a reason that forces a stop is set (stale input, obstacle, non-finite
    /// request, clock backwards).
    #[must_use]
    pub const fn is_stop(self) -> bool {
        self.0 & STOP_REASONS.0 != 0
    }
}

const STOP_REASONS: GateReasons = GateReasons(
    GateReasons::STALE_LIDAR.0
        | GateReasons::STALE_ODOMETRY.0
        | GateReasons::OBSTACLE.0
        | GateReasons::NON_FINITE.0
        | GateReasons::CLOCK_BACKWARDS.0,
);

/// What the gate lets through, and why it differs from the request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GateOutput {
    /// The command for the base.
    pub twist: Twist,
    /// Why it differs from the request (empty when it does not).
    pub reasons: GateReasons,
}

/// The gate between the controllers and the base.
///
/// Invariant ([`CommandGate::is_valid`]): the limits are valid, and every output — hence the
/// stored previous output — is finite, within `[−max_reverse, max_linear]` ×
/// `[−max_angular, max_angular]`, and differs from the previous output by at most
/// `accel · dt` on each axis (`dt` the time since the previous call, at most
/// `odometry_timeout_us`; 0 on the first call), except when it is zero: stopping is always
/// allowed at once. On the first call and after the clock went backwards the previous output
/// counts as zero.
#[derive(Clone, Debug)]
pub struct CommandGate {
    limits: GateLimits,
    previous: Twist,
    previous_now: Option<Timestamp>,
}

/// True when `stamp` is missing or further than `timeout_us` from `now`, either way.
fn stale(now: Timestamp, stamp: Option<Timestamp>, timeout_us: u64) -> bool {
    stamp.is_none_or(|s| now.0.abs_diff(s.0) > timeout_us)
}

/// Moves `from` towards `to` by at most `step` (≥ 0, possibly +∞).
fn step_towards(from: f32, to: f32, step: f32) -> f32 {
    // max/min, not clamp: they never panic, and `from ± step` keeps lo ≤ hi anyway.
    to.max(from - step).min(from + step)
}

impl CommandGate {
    /// A gate with these limits, at rest.
    ///
    /// # Errors
    /// The [`GateLimitsError`] of the first bad field.
    pub fn new(limits: GateLimits) -> Result<Self, GateLimitsError> {
        limits.validate()?;
        Ok(CommandGate {
            limits,
            previous: Twist::ZERO,
            previous_now: None,
        })
    }

    /// The limits.
    #[must_use]
    pub fn limits(&self) -> &GateLimits {
        &self.limits
    }

    /// The last output (zero before the first call).
    #[must_use]
    pub fn previous_output(&self) -> Twist {
        self.previous
    }

    /// True when the type's invariant holds for the stored state.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let l = &self.limits;
        let p = self.previous;
        l.is_valid()
            && p.is_finite()
            && p.linear_mps <= l.max_linear_mps
            && p.linear_mps >= -l.max_reverse_mps
            && p.angular_rps.abs() <= l.max_angular_rps
    }

    /// Passes `requested` through the gate at time `now`.
    ///
    /// Zero at once when the request is not finite, the lidar (or `scan`, or the scan's own
    /// stamp) or the odometry is missing or stale, the clock went backwards, or a hit of the
    /// raw scan lies in the stop zone of the motion (see [`blocked`]). Otherwise the request
    /// clamped to the speed limits, then moved from the previous output by at most
    /// `accel · dt` per axis.
    pub fn apply<const N: usize>(
        &mut self,
        now: Timestamp,
        requested: Twist,
        last_lidar: Option<Timestamp>,
        last_odometry: Option<Timestamp>,
        scan: Option<&LaserScan<N>>,
    ) -> GateOutput {
        let l = self.limits;
        let mut reasons = GateReasons::NONE;
        // dt since the previous call, capped at the odometry timeout so a late call cannot
        // jump; `None` on the first call, and after the clock went backwards.
        let dt_us = match self.previous_now {
            None => Some(0),
            Some(p) if now.0 < p.0 => None,
            Some(p) => Some(now.0.abs_diff(p.0).min(l.odometry_timeout_us)),
        };
        self.previous_now = Some(now);
        let Some(dt_us) = dt_us else {
            reasons = reasons.with(GateReasons::CLOCK_BACKWARDS);
            return self.stop(reasons);
        };
        if !requested.is_finite() {
            reasons = reasons.with(GateReasons::NON_FINITE);
        }
        let scan_stamp = scan.map(LaserScan::stamp);
        if stale(now, last_lidar, l.lidar_timeout_us) || stale(now, scan_stamp, l.lidar_timeout_us)
        {
            reasons = reasons.with(GateReasons::STALE_LIDAR);
        }
        if stale(now, last_odometry, l.odometry_timeout_us) {
            reasons = reasons.with(GateReasons::STALE_ODOMETRY);
        }
        if let Some(s) = scan {
            // The output lies between the previous output and the clamped request, so it moves
            // in the direction of one of them (or not at all): check both.
            let moving = |v: f32| if v.is_finite() { v } else { 0.0 };
            if blocked(s, &l, moving(requested.linear_mps))
                || blocked(s, &l, self.previous.linear_mps)
            {
                reasons = reasons.with(GateReasons::OBSTACLE);
            }
        }
        if reasons.is_stop() {
            return self.stop(reasons);
        }
        let clamped = Twist {
            linear_mps: requested
                .linear_mps
                .max(-l.max_reverse_mps)
                .min(l.max_linear_mps),
            angular_rps: requested
                .angular_rps
                .max(-l.max_angular_rps)
                .min(l.max_angular_rps),
        };
        if clamped != requested {
            reasons = reasons.with(GateReasons::CLAMPED_SPEED);
        }
        // Any u64 of microseconds is a finite f32 of seconds.
        let dt = (dt_us as f64 * 1e-6) as f32;
        let out = Twist {
            linear_mps: step_towards(
                self.previous.linear_mps,
                clamped.linear_mps,
                l.max_linear_accel_mps2 * dt,
            ),
            angular_rps: step_towards(
                self.previous.angular_rps,
                clamped.angular_rps,
                l.max_angular_accel_rps2 * dt,
            ),
        };
        if out != clamped {
            reasons = reasons.with(GateReasons::ACCEL_LIMITED);
        }
        self.previous = out;
        GateOutput {
            twist: out,
            reasons,
        }
    }

    fn stop(&mut self, reasons: GateReasons) -> GateOutput {
        self.previous = Twist::ZERO;
        GateOutput {
            twist: Twist::ZERO,
            reasons,
        }
    }
}

/// True when a hit of `scan` (base frame) forbids moving at `linear_mps`. The footprint is
/// the disc of `radius` about the base centre; `half_width = radius + side_margin`.
///
/// - A hit *inside the footprint* (`|p| < radius`: the disc model is wrong, or something rests
///   against the robot's body) forbids any motion, rotation in place included.
/// - A hit *touching* it (`|p| ≤ half_width`) forbids linear motion towards it: forward when
///   `x ≥ 0`, reverse when `x ≤ 0`, whatever the turn rate. Under any `(v, ω)` the gap between
///   the disc and a point `p` closes at `v · x / |p|` — turning moves the disc's outline only
///   along itself — so rotation in place, and moving away from every touching hit, stay
///   allowed: a robot that came to touch a shelf corner turns and leaves instead of freezing
///   there for good (an earlier version forbade every motion on a touching hit, and the robot
///   stayed wedged at the corner for its whole mission budget).
/// - Forward motion (`linear_mps > 0`): a hit in `x ∈ [0, radius + stop_distance]`,
///   `|y| ≤ half_width`; reverse motion: the mirrored rectangle behind.
///
/// Every hit counts, whatever its leg-detector weight: people are obstacles here too.
#[must_use]
pub fn blocked<const N: usize>(scan: &LaserScan<N>, limits: &GateLimits, linear_mps: f32) -> bool {
    let radius = limits.robot_radius_m;
    let half_width = radius + limits.side_margin_m;
    let length = radius + limits.stop_distance_m;
    // NaN is neither > 0 nor < 0: no direction of motion, only the footprint itself.
    let ahead = if linear_mps > 0.0 {
        1.0
    } else if linear_mps < 0.0 {
        -1.0
    } else {
        0.0
    };
    // Bounded by the scan's length ≤ N.
    (0..scan.len()).filter_map(|i| scan.hit_point(i)).any(|p| {
        let r2 = p[0] * p[0] + p[1] * p[1];
        let inside = r2 < radius * radius;
        let touching = r2 <= half_width * half_width;
        let x = p[0] * ahead;
        let towards = ahead != 0.0 && x >= 0.0;
        let in_zone = towards && x <= length && p[1].abs() <= half_width;
        inside || (towards && touching) || in_zone
    })
}

/// Distance along the motion (from the base centre, m) to the nearest hit in the corridor
/// `|y| ≤ radius + side_margin` ahead of the robot (`forward`) or behind it; `f32::INFINITY`
/// when there is none. For slowing down before the gate stops the robot.
#[must_use]
pub fn nearest_in_path<const N: usize>(
    scan: &LaserScan<N>,
    limits: &GateLimits,
    forward: bool,
) -> f32 {
    let half_width = limits.robot_radius_m + limits.side_margin_m;
    let ahead = if forward { 1.0 } else { -1.0 };
    // Bounded by the scan's length ≤ N.
    (0..scan.len())
        .filter_map(|i| scan.hit_point(i))
        .filter(|p| p[1].abs() <= half_width && p[0] * ahead >= 0.0)
        .map(|p| p[0] * ahead)
        .fold(f32::INFINITY, f32::min)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::geometry::Pose2;
    use crate::laser_scan::{BeamReading, ScanGeometry};
    use core::f32::consts::PI;
    use proptest::prelude::*;
    use std::vec::Vec;

    const BEAMS: usize = 72;

    /// 72 beams at 5° all round, beam 0 pointing backwards (−π), sensor 5 cm ahead of the centre.
    fn geometry() -> ScanGeometry {
        ScanGeometry {
            angle_min: -PI,
            angle_increment: 2.0 * PI / BEAMS as f32,
            min_range: 0.02,
            max_range: 20.0,
            sensor_pose: Pose2::new(0.05, 0.0, 0.0),
        }
    }

    fn scan(stamp: i64, ranges: &[Option<f32>]) -> LaserScan<BEAMS> {
        let r: Vec<BeamReading> = ranges
            .iter()
            .map(|r| r.map_or(BeamReading::NoReturn, BeamReading::Range))
            .collect();
        LaserScan::new(Timestamp(stamp), geometry(), &r, None).unwrap()
    }

    /// No returns at all: an open hall.
    fn open(stamp: i64) -> LaserScan<BEAMS> {
        scan(stamp, &[None; BEAMS])
    }

    /// One return at `range` along beam `i`, nothing else.
    fn one_hit(stamp: i64, i: usize, range: f32) -> LaserScan<BEAMS> {
        let mut r = [None; BEAMS];
        r[i] = Some(range);
        scan(stamp, &r)
    }

    const FORWARD_BEAM: usize = BEAMS / 2;

    fn tw(l: f32, a: f32) -> Twist {
        Twist {
            linear_mps: l,
            angular_rps: a,
        }
    }

    /// A gate that has been called once at t = 0 (so the next call has a dt).
    fn started() -> CommandGate {
        let mut g = CommandGate::new(GateLimits::default()).unwrap();
        let s = open(0);
        let o = g.apply(
            Timestamp(0),
            Twist::ZERO,
            Some(Timestamp(0)),
            Some(Timestamp(0)),
            Some(&s),
        );
        assert_eq!(o.twist, Twist::ZERO);
        g
    }

    /// One call at `t` with an open scan taken at `t`.
    fn step_open(g: &mut CommandGate, t: i64, req: Twist) -> GateOutput {
        step(g, t, req, &open(t))
    }

    fn step(g: &mut CommandGate, t: i64, req: Twist, s: &LaserScan<BEAMS>) -> GateOutput {
        g.apply(
            Timestamp(t),
            req,
            Some(Timestamp(t)),
            Some(Timestamp(t)),
            Some(s),
        )
    }

    #[test]
    fn limits_are_validated_field_by_field() {
        assert!(GateLimits::default().is_valid());
        let bad = [
            (
                GateLimits {
                    max_linear_mps: 0.0,
                    ..Default::default()
                },
                GateLimitsError::MaxLinear,
            ),
            (
                GateLimits {
                    max_reverse_mps: -0.1,
                    ..Default::default()
                },
                GateLimitsError::MaxReverse,
            ),
            (
                GateLimits {
                    max_angular_rps: f32::NAN,
                    ..Default::default()
                },
                GateLimitsError::MaxAngular,
            ),
            (
                GateLimits {
                    max_linear_accel_mps2: f32::INFINITY,
                    ..Default::default()
                },
                GateLimitsError::MaxLinearAccel,
            ),
            (
                GateLimits {
                    max_angular_accel_rps2: -1.0,
                    ..Default::default()
                },
                GateLimitsError::MaxAngularAccel,
            ),
            (
                GateLimits {
                    lidar_timeout_us: 0,
                    ..Default::default()
                },
                GateLimitsError::LidarTimeout,
            ),
            (
                GateLimits {
                    odometry_timeout_us: 0,
                    ..Default::default()
                },
                GateLimitsError::OdometryTimeout,
            ),
            (
                GateLimits {
                    stop_distance_m: f32::NAN,
                    ..Default::default()
                },
                GateLimitsError::StopDistance,
            ),
            (
                GateLimits {
                    robot_radius_m: 0.0,
                    ..Default::default()
                },
                GateLimitsError::RobotRadius,
            ),
            (
                GateLimits {
                    side_margin_m: -0.01,
                    ..Default::default()
                },
                GateLimitsError::SideMargin,
            ),
        ];
        for (l, e) in bad {
            assert_eq!(l.validate(), Err(e));
            assert!(!l.is_valid());
            assert_eq!(CommandGate::new(l).err(), Some(e));
        }
        // Zero reverse speed and zero margins are allowed.
        let l = GateLimits {
            max_reverse_mps: 0.0,
            stop_distance_m: 0.0,
            side_margin_m: 0.0,
            ..Default::default()
        };
        assert!(l.is_valid());
    }

    #[test]
    fn first_call_outputs_zero_then_ramps_at_the_acceleration() {
        let mut g = CommandGate::new(GateLimits::default()).unwrap();
        let o = step_open(&mut g, 0, tw(0.3, 0.0));
        assert_eq!(o.twist, Twist::ZERO);
        assert_eq!(o.reasons, GateReasons::ACCEL_LIMITED);
        // 0.1 s later: 0.6 m/s² · 0.1 s = 0.06 m/s.
        let o = step_open(&mut g, 100_000, tw(0.3, 0.0));
        assert!((o.twist.linear_mps - 0.06).abs() < 1e-6);
        assert_eq!(o.reasons, GateReasons::ACCEL_LIMITED);
        // Long after: reaches the request exactly, no reason.
        let mut t = 100_000;
        let mut o = o;
        for _ in 0..10 {
            t += 100_000;
            o = step_open(&mut g, t, tw(0.3, 0.0));
        }
        assert_eq!(o.twist, tw(0.3, 0.0));
        assert!(o.reasons.is_empty());
        assert!(g.is_valid());
    }

    #[test]
    fn a_late_call_counts_at_most_the_odometry_timeout() {
        let mut g = started();
        let s = open(10_000_000);
        // 10 s gap: dt counts as 0.2 s → 0.12 m/s, 0.5 rad/s.
        let o = step(&mut g, 10_000_000, tw(0.4, 1.2), &s);
        assert!((o.twist.linear_mps - 0.12).abs() < 1e-6, "{o:?}");
        assert!((o.twist.angular_rps - 0.5).abs() < 1e-6, "{o:?}");
        assert_eq!(o.reasons, GateReasons::ACCEL_LIMITED);
    }

    #[test]
    fn speed_is_clamped() {
        let mut g = started();
        let mut o = step_open(&mut g, 0, Twist::ZERO);
        for k in 1..=20 {
            o = step_open(&mut g, k * 100_000, tw(2.0, -5.0));
        }
        assert_eq!(o.twist, tw(0.4, -1.2));
        assert_eq!(o.reasons, GateReasons::CLAMPED_SPEED);
        for k in 21..=40 {
            o = step_open(&mut g, k * 100_000, tw(-2.0, 5.0));
        }
        assert_eq!(o.twist, tw(-0.15, 1.2));
        assert_eq!(o.reasons, GateReasons::CLAMPED_SPEED);
    }

    /// Drives the gate up to `v` forward over an open scan; returns the time reached.
    fn cruise(g: &mut CommandGate, v: f32) -> i64 {
        let mut t = 0;
        for _ in 0..20 {
            t += 100_000;
            step_open(g, t, tw(v, 0.0));
        }
        assert_eq!(g.previous_output(), tw(v, 0.0));
        t
    }

    #[test]
    fn stale_or_missing_lidar_stops_at_once() {
        for case in 0..5 {
            let mut g = started();
            let t = cruise(&mut g, 0.3);
            let now = t + 100_000;
            let fresh = open(now);
            let old = open(now - 500_001);
            let (lidar, sc): (Option<Timestamp>, Option<&LaserScan<BEAMS>>) = match case {
                0 => (None, Some(&fresh)),
                1 => (Some(Timestamp(now - 500_001)), Some(&fresh)),
                2 => (Some(Timestamp(now + 500_001)), Some(&fresh)),
                3 => (Some(Timestamp(now)), None),
                // A scan whose own stamp is stale counts too.
                _ => (Some(Timestamp(now)), Some(&old)),
            };
            let o = g.apply(
                Timestamp(now),
                tw(0.3, 0.0),
                lidar,
                Some(Timestamp(now)),
                sc,
            );
            assert_eq!(o.twist, Twist::ZERO, "case {case}");
            assert_eq!(o.reasons, GateReasons::STALE_LIDAR, "case {case}");
        }
        // Exactly at the timeout is still fresh.
        let mut g = started();
        let s = open(500_000);
        let o = g.apply(
            Timestamp(1_000_000),
            tw(0.1, 0.0),
            Some(Timestamp(500_000)),
            Some(Timestamp(1_000_000)),
            Some(&s),
        );
        assert!(!o.reasons.contains(GateReasons::STALE_LIDAR));
        assert!(o.twist.linear_mps > 0.0);
    }

    #[test]
    fn stale_or_missing_odometry_stops_at_once() {
        for odo in [None, Some(-1), Some(1)] {
            let mut g = started();
            let t = cruise(&mut g, 0.3);
            let now = t + 100_000;
            let s = open(now);
            let stamp = odo.map(|sign| Timestamp(now + sign * 200_001));
            let o = g.apply(
                Timestamp(now),
                tw(0.3, 0.0),
                Some(Timestamp(now)),
                stamp,
                Some(&s),
            );
            assert_eq!(o.twist, Twist::ZERO);
            assert_eq!(o.reasons, GateReasons::STALE_ODOMETRY);
        }
    }

    #[test]
    fn non_finite_request_stops_at_once() {
        for req in [
            tw(f32::NAN, 0.0),
            tw(0.1, f32::INFINITY),
            tw(f32::NEG_INFINITY, f32::NAN),
        ] {
            let mut g = started();
            let t = cruise(&mut g, 0.3);
            let o = step(&mut g, t + 100_000, req, &open(t + 100_000));
            assert_eq!(o.twist, Twist::ZERO);
            assert_eq!(o.reasons, GateReasons::NON_FINITE);
        }
    }

    #[test]
    fn clock_backwards_stops_then_ramps_from_zero() {
        let mut g = started();
        let t = cruise(&mut g, 0.3);
        let s = open(t);
        let o = step(&mut g, t - 1, tw(0.3, 0.0), &s);
        assert_eq!(o.twist, Twist::ZERO);
        assert_eq!(o.reasons, GateReasons::CLOCK_BACKWARDS);
        let o = step(&mut g, t - 1 + 100_000, tw(0.3, 0.0), &open(t + 100_000));
        assert!((o.twist.linear_mps - 0.06).abs() < 1e-6);
    }

    #[test]
    fn obstacle_ahead_stops_forward_but_not_reverse_or_rotation() {
        // The zone reaches x = 0.22 + 0.12 = 0.34 m; the sensor sits at x = 0.05, so a hit at
        // range 0.25 on the forward beam is at x = 0.30 (inside, not touching).
        let s = one_hit(0, FORWARD_BEAM, 0.25);
        let l = GateLimits::default();
        assert!(blocked(&s, &l, 0.1));
        assert!(!blocked(&s, &l, -0.1));
        assert!(!blocked(&s, &l, 0.0));
        assert!((nearest_in_path(&s, &l, true) - 0.30).abs() < 1e-5);
        assert_eq!(nearest_in_path(&s, &l, false), f32::INFINITY);
        let mut g = started();
        let o = step(&mut g, 100_000, tw(0.2, 0.0), &s);
        assert_eq!(o.twist, Twist::ZERO);
        assert_eq!(o.reasons, GateReasons::OBSTACLE);
        let o = step(&mut g, 200_000, tw(0.0, 1.0), &s);
        assert!(o.twist.angular_rps > 0.0);
        assert!(!o.reasons.contains(GateReasons::OBSTACLE));
        // Just beyond the zone (x = 0.35): allowed.
        let far = one_hit(0, FORWARD_BEAM, 0.30);
        assert!(!blocked(&far, &l, 0.1));
    }

    #[test]
    fn obstacle_behind_stops_reverse() {
        // Beam 0 points backwards from the sensor at x = 0.05: range 0.33 → x = −0.28.
        let s = one_hit(0, 0, 0.33);
        let l = GateLimits::default();
        assert!(blocked(&s, &l, -0.05));
        assert!(!blocked(&s, &l, 0.05));
        assert!((nearest_in_path(&s, &l, false) - 0.28).abs() < 1e-5);
        let mut g = started();
        let o = step(&mut g, 100_000, tw(-0.1, 0.0), &s);
        assert_eq!(o.twist, Twist::ZERO);
        assert_eq!(o.reasons, GateReasons::OBSTACLE);
    }

    #[test]
    fn a_hit_inside_the_footprint_stops_even_rotation() {
        // Beam 18 points to the right (−90°): range 0.2 → (0.05, −0.2), |p| ≈ 0.206 < 0.22.
        let s = one_hit(0, BEAMS / 4, 0.2);
        let mut g = started();
        let o = step(&mut g, 100_000, tw(0.0, 1.0), &s);
        assert_eq!(o.twist, Twist::ZERO);
        assert_eq!(o.reasons, GateReasons::OBSTACLE);
    }

    #[test]
    fn a_touching_hit_allows_turning_and_moving_away_only() {
        let l = GateLimits::default();
        // Beam 18, range 0.22 → (0.05, −0.22), |p| ≈ 0.226: in the touching ring, a little ahead
        // of the centre. Forward would close the gap; turning in place or reversing does not.
        let right = one_hit(0, BEAMS / 4, 0.22);
        assert!(blocked(&right, &l, 0.1));
        assert!(!blocked(&right, &l, 0.0));
        assert!(!blocked(&right, &l, -0.1));
        let mut g = started();
        let o = step(&mut g, 100_000, tw(0.0, 1.0), &right);
        assert!(!o.reasons.contains(GateReasons::OBSTACLE));
        assert!((o.twist.angular_rps - 0.25).abs() < 1e-6, "{o:?}");
        let mut g = started();
        let o = step(&mut g, 100_000, tw(-0.1, 0.0), &right);
        assert!(!o.reasons.contains(GateReasons::OBSTACLE));
        assert!(o.twist.linear_mps < 0.0, "{o:?}");
        // Beam 63 (135°, behind on the left), range 0.27 → about (−0.14, 0.19), |p| ≈ 0.237:
        // touching behind, so reverse is refused and forward is free.
        let behind = one_hit(0, 63, 0.27);
        let p = behind.hit_point(63).unwrap();
        let r = libm::hypotf(p[0], p[1]);
        assert!(p[0] < 0.0 && (0.22..=0.25).contains(&r), "{p:?}");
        assert!(blocked(&behind, &l, -0.1));
        assert!(!blocked(&behind, &l, 0.1));
        assert!(!blocked(&behind, &l, 0.0));
    }

    #[test]
    fn decelerating_from_forward_checks_the_forward_zone() {
        // Moving forward at 0.3, asked to reverse with an obstacle ahead: the output would still
        // be forward for a while, so the gate stops.
        let mut g = started();
        let t = cruise(&mut g, 0.3);
        let s = one_hit(t + 100_000, FORWARD_BEAM, 0.25);
        let o = step(&mut g, t + 100_000, tw(-0.1, 0.0), &s);
        assert_eq!(o.twist, Twist::ZERO);
        assert!(o.reasons.contains(GateReasons::OBSTACLE));
    }

    #[test]
    fn stopping_without_a_reason_ramps_down() {
        let mut g = started();
        let t = cruise(&mut g, 0.3);
        let o = step_open(&mut g, t + 100_000, Twist::ZERO);
        assert!((o.twist.linear_mps - 0.24).abs() < 1e-6);
        assert_eq!(o.reasons, GateReasons::ACCEL_LIMITED);
    }

    fn any_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            12 => -3.0f32..3.0,
            1 => proptest::num::f32::ANY,
            1 => Just(0.0f32),
        ]
    }

    fn any_range() -> impl Strategy<Value = Option<f32>> {
        prop_oneof![
            8 => Just(None),
            8 => (0.3f32..6.0).prop_map(Some),
            1 => (0.0f32..1.0).prop_map(Some),
            1 => proptest::num::f32::ANY.prop_map(Some),
        ]
    }

    fn in_limits(t: Twist, l: &GateLimits) -> bool {
        t.is_finite()
            && t.linear_mps <= l.max_linear_mps
            && t.linear_mps >= -l.max_reverse_mps
            && t.angular_rps.abs() <= l.max_angular_rps
    }

    /// One call's inputs: time step (µs, may be negative), request (linear, angular), lidar
    /// and odometry stamp offsets from `now`, whether a scan is given, its ranges.
    type Call = (
        i64,
        f32,
        f32,
        Option<i64>,
        Option<i64>,
        bool,
        Vec<Option<f32>>,
    );

    fn call() -> impl Strategy<Value = Call> {
        (
            prop_oneof![20 => 0i64..150_000, 1 => -100_000i64..0, 1 => proptest::num::i64::ANY],
            any_f32(),
            any_f32(),
            proptest::option::weighted(
                0.97,
                prop_oneof![20 => -100_000i64..100_000, 1 => proptest::num::i64::ANY],
            ),
            proptest::option::weighted(
                0.97,
                prop_oneof![20 => -100_000i64..100_000, 1 => proptest::num::i64::ANY],
            ),
            proptest::bool::weighted(0.97),
            proptest::collection::vec(any_range(), 0..=BEAMS),
        )
    }

    proptest! {
        #[test]
        fn every_output_is_finite_within_limits_and_acceleration_bounded(
            calls in proptest::collection::vec(call(), 1..40),
        ) {
            let l = GateLimits::default();
            let mut g = CommandGate::new(l).unwrap();
            let mut now: i64 = 0;
            let mut prev_now: Option<i64> = None;
            let mut prev = Twist::ZERO;
            for (dt, lin, ang, lid, odo, with_scan, ranges) in calls {
                now = now.saturating_add(dt);
                let s = scan(now.saturating_add(lid.unwrap_or(0)), &ranges);
                let lidar = lid.map(|o| Timestamp(now.saturating_add(o)));
                let odom = odo.map(|o| Timestamp(now.saturating_add(o)));
                let req = tw(lin, ang);
                let o = g.apply(Timestamp(now), req, lidar, odom, with_scan.then_some(&s));
                prop_assert!(in_limits(o.twist, &l), "{:?}", o);
                prop_assert!(g.is_valid());
                // Stale inputs give zero.
                // (From the stamps as given: the offsets saturate near the ends of the range.)
                let stale_lidar = !with_scan
                    || lidar.is_none_or(|s| now.abs_diff(s.0) > l.lidar_timeout_us);
                let stale_odo = odom.is_none_or(|s| now.abs_diff(s.0) > l.odometry_timeout_us);
                if stale_lidar || stale_odo || !req.is_finite() {
                    prop_assert_eq!(o.twist, Twist::ZERO);
                }
                // A return in the stop zone of the requested motion gives zero.
                if with_scan && req.is_finite() && blocked(&s, &l, req.linear_mps) {
                    prop_assert_eq!(o.twist, Twist::ZERO);
                }
                // The acceleration limit between consecutive outputs, unless the new one is zero.
                if o.twist != Twist::ZERO {
                    let p = prev_now.unwrap_or(now);
                    prop_assert!(now >= p);
                    let dt_s = (now.abs_diff(p).min(l.odometry_timeout_us) as f64 * 1e-6) as f32;
                    let dl = (o.twist.linear_mps - prev.linear_mps).abs();
                    let da = (o.twist.angular_rps - prev.angular_rps).abs();
                    prop_assert!(dl <= l.max_linear_accel_mps2 * dt_s * (1.0 + 1e-5) + 1e-6, "{dl} {dt_s}");
                    prop_assert!(da <= l.max_angular_accel_rps2 * dt_s * (1.0 + 1e-5) + 1e-6, "{da} {dt_s}");
                }
                prev = o.twist;
                prev_now = Some(now);
            }
        }

        #[test]
        fn any_valid_hit_in_the_forward_zone_stops_forward_motion(
            x in 0.0f32..0.34,
            y in -0.25f32..0.25,
            v in 0.001f32..1.0,
            w in -2.0f32..2.0,
        ) {
            // Build a scan whose single hit lands at (x, y): beam angle and range from the sensor.
            let g0 = geometry();
            let (dx, dy) = (x - 0.05, y);
            let bearing = libm::atan2f(dy, dx);
            let i = libm::roundf((bearing - g0.angle_min) / g0.angle_increment) as usize % BEAMS;
            // Snap the hit onto beam i's direction at the same range; keep it if still in the zone.
            let range = libm::hypotf(dx, dy).max(0.03);
            let s = one_hit(0, i, range);
            let p = s.hit_point(i).unwrap();
            let l = GateLimits::default();
            let in_zone = p[0] >= 0.0 && p[0] <= 0.34 && p[1].abs() <= 0.25;
            prop_assume!(in_zone);
            prop_assert!(blocked(&s, &l, v));
            let mut gate = started();
            let o = step(&mut gate, 100_000, tw(v, w), &s);
            prop_assert_eq!(o.twist, Twist::ZERO);
            prop_assert!(o.reasons.contains(GateReasons::OBSTACLE));
            // The mirrored hit stops reverse motion.
            let sb = one_hit(0, (i + BEAMS / 2) % BEAMS, range);
            let q = sb.hit_point((i + BEAMS / 2) % BEAMS).unwrap();
            if q[0] <= 0.0 && q[0] >= -0.34 && q[1].abs() <= 0.25 {
                prop_assert!(blocked(&sb, &l, -v));
            }
        }

        /// The footprint is a disc: under any `(v, ω)` the gap to a point `p` closes at
        /// `v · p_x / |p|`. With one hit touching the disc (or inside it), whatever the gate lets
        /// through never closes that gap, and a turn in place is let through unless the hit is
        /// inside the footprint.
        #[test]
        fn no_output_closes_the_gap_to_a_touching_hit(
            bearing in -PI..PI,
            gap in -0.05f32..0.03,
            v in -0.3f32..0.5,
            w in -1.5f32..1.5,
            turn_only in any::<bool>(),
        ) {
            let l = GateLimits::default();
            let radius = l.robot_radius_m;
            let touching = radius + l.side_margin_m;
            let target = [(radius + gap) * libm::cosf(bearing), (radius + gap) * libm::sinf(bearing)];
            let g0 = geometry();
            let (dx, dy) = (target[0] - 0.05, target[1]);
            let a = libm::atan2f(dy, dx);
            let i = libm::roundf((a - g0.angle_min) / g0.angle_increment) as usize % BEAMS;
            let s = one_hit(0, i, libm::hypotf(dx, dy).max(0.03));
            let p = s.hit_point(i).unwrap();
            let r = libm::hypotf(p[0], p[1]);
            prop_assume!(r <= touching);
            let req = tw(if turn_only { 0.0 } else { v }, w);
            let mut gate = started();
            let o = step(&mut gate, 100_000, req, &s);
            prop_assert!(o.twist.linear_mps * p[0] <= 0.0, "{:?} closes on {:?}", o, p);
            if r < radius {
                prop_assert_eq!(o.twist, Twist::ZERO);
            } else if turn_only {
                prop_assert!(!o.reasons.contains(GateReasons::OBSTACLE), "{:?} at {:?}", o, p);
            }
        }
    }
}
