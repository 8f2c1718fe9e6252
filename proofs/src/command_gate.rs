//! Harnesses for `contextslam_core::command_gate::CommandGate`: every output within the speed
//! limits and the acceleration ramp, and zero at once for stale input, an obstacle in the stop
//! zone, a non-finite request or a clock that went backwards.
//!
//! [`GateModel`] follows the gate through a sequence of calls, keeping what the documentation
//! says the gate keeps (the previous output and the previous call's time), and checks every
//! output against the documented rules ([`GateModel::apply_and_check`]).

use crate::cover;
use crate::shim::{any, any_f32_in, any_in, any_of};
use contextslam_core::command_gate::{
    CommandGate, GateLimits, GateOutput, GateReasons, Twist, blocked,
};
use contextslam_core::geometry::Pose2;
use contextslam_core::laser_scan::{BeamReading, LaserScan, ScanGeometry};
use contextslam_core::time::Timestamp;
use core::f32::consts::PI;

/// Beams of the harnesses' scans: 8, 45° apart, beam 0 pointing backwards, beam 4 ahead.
pub const BEAMS: usize = 8;

/// The scans' geometry: a full circle, the sensor 5 cm ahead of the base centre.
pub fn geometry() -> ScanGeometry {
    ScanGeometry {
        angle_min: -PI,
        angle_increment: 2.0 * PI / BEAMS as f32,
        min_range: 0.02,
        max_range: 20.0,
        sensor_pose: Pose2::new(0.05, 0.0, 0.0),
    }
}

/// A scan with `ranges` (`None`: no return) taken at `stamp`.
pub fn scan(stamp: Timestamp, ranges: &[Option<f32>; BEAMS]) -> LaserScan<BEAMS> {
    let mut r = [BeamReading::NoReturn; BEAMS];
    for (d, s) in r.iter_mut().zip(ranges) {
        if let Some(v) = s {
            *d = BeamReading::Range(*v);
        }
    }
    match LaserScan::new(stamp, geometry(), &r, None) {
        Ok(s) => s,
        Err(e) => panic!("the harness's scan is refused: {e:?}"),
    }
}

/// Scenes for the default limits (radius 0.22, stop distance 0.12, side margin 0.03): open;
/// a return ahead in the stop zone (x = 0.30); ahead but beyond it (x = 1.05); behind in the
/// zone (x = −0.28); inside the footprint on the right (0.206 m from the centre); on the
/// left beside the zone (y = 0.40); ahead-left at the zone's corner (0.297, 0.247); touching
/// the footprint on the right, a little ahead (0.05, −0.23), 0.235 m from the centre; touching
/// it behind on the right (−0.139, −0.189), 0.235 m.
pub const SCENES: [[Option<f32>; BEAMS]; 9] = {
    const N: Option<f32> = None;
    [
        [N; BEAMS],
        [N, N, N, N, Some(0.25), N, N, N],
        [N, N, N, N, Some(1.0), N, N, N],
        [Some(0.33), N, N, N, N, N, N, N],
        [N, N, Some(0.2), N, N, N, N, N],
        [N, N, N, N, N, N, Some(0.4), N],
        [N, N, N, N, N, Some(0.35), N, N],
        [N, N, Some(0.23), N, N, N, N, N],
        [N, Some(0.2676), N, N, N, N, N, N],
    ]
};

/// The limits of the exhaustive harnesses: the defaults; no reversing and slow ramps; a ramp
/// so steep that `accel · dt` overflows to +∞.
pub const LIMITS: [GateLimits; 3] = [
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
    },
    GateLimits {
        max_linear_mps: 1.0,
        max_reverse_mps: 0.0,
        max_angular_rps: 0.5,
        max_linear_accel_mps2: 0.1,
        max_angular_accel_rps2: 0.05,
        lidar_timeout_us: 1_000,
        odometry_timeout_us: 1_000_000,
        stop_distance_m: 0.0,
        robot_radius_m: 0.3,
        side_margin_m: 0.0,
    },
    GateLimits {
        max_linear_mps: 3.0,
        max_reverse_mps: 3.0,
        max_angular_rps: 10.0,
        max_linear_accel_mps2: f32::MAX,
        max_angular_accel_rps2: f32::MAX,
        lidar_timeout_us: u64::MAX,
        odometry_timeout_us: u64::MAX,
        stop_distance_m: 1.0,
        robot_radius_m: 0.5,
        side_margin_m: 0.5,
    },
];

/// The doc of `blocked`, re-read: "The footprint is the disc of `radius` about the base
/// centre; `half_width = radius + side_margin`." … "A hit *inside the footprint* (`|p| <
/// radius`" … "forbids any motion, rotation in place included." … "A hit *touching* it (`|p| ≤
/// half_width`) forbids linear motion towards it: forward when `x ≥ 0`, reverse when `x ≤ 0`,
/// whatever the turn rate." … "Forward motion (`linear_mps > 0`): a hit in `x ∈ [0, radius +
/// stop_distance]`, `|y| ≤ half_width`; reverse motion: the mirrored rectangle behind." …
/// "Every hit counts".
pub fn stop_zone_hit(scan: &LaserScan<BEAMS>, l: &GateLimits, linear_mps: f32) -> bool {
    let radius = l.robot_radius_m;
    let half_width = radius + l.side_margin_m;
    let length = radius + l.stop_distance_m;
    let mut hit = false;
    for i in 0..BEAMS {
        if let Some(p) = scan.hit_point(i) {
            let r2 = p[0] * p[0] + p[1] * p[1];
            let inside = r2 < radius * radius;
            let touching = r2 <= half_width * half_width;
            let forward = linear_mps > 0.0 && p[0] >= 0.0;
            let reverse = linear_mps < 0.0 && -p[0] >= 0.0;
            let beside_ok = libm::fabsf(p[1]) <= half_width;
            let ahead = forward && p[0] <= length && beside_ok;
            let behind = reverse && -p[0] <= length && beside_ok;
            hit |= inside || ((forward || reverse) && touching) || ahead || behind;
        }
    }
    hit
}

/// What one call did, for cover points.
#[derive(Clone, Copy, Debug)]
pub struct Seen {
    /// The gate's output.
    pub out: GateOutput,
    /// The previous output (before the call).
    pub previous: Twist,
}

/// The gate and what its documentation says it remembers.
pub struct GateModel {
    gate: CommandGate,
    limits: GateLimits,
    previous: Twist,
    previous_now: Option<Timestamp>,
}

/// True when `stamp` is missing or further than `timeout_us` from `now`, either way (the
/// docs of `GateLimits::lidar_timeout_us` / `odometry_timeout_us`).
fn stale(now: Timestamp, stamp: Option<Timestamp>, timeout_us: u64) -> bool {
    match stamp {
        None => true,
        Some(s) => now.0.abs_diff(s.0) > timeout_us,
    }
}

impl GateModel {
    /// A fresh gate with valid `limits`.
    pub fn new(limits: GateLimits) -> Self {
        assert!(limits.is_valid());
        let gate = match CommandGate::new(limits) {
            Ok(g) => g,
            Err(e) => panic!("valid limits refused ({e:?}): {limits:?}"),
        };
        assert!(gate.is_valid());
        assert_eq!(gate.previous_output(), Twist::ZERO);
        GateModel {
            gate,
            limits,
            previous: Twist::ZERO,
            previous_now: None,
        }
    }

    /// Calls the gate and asserts the invariant of `CommandGate`:
    ///
    /// "every output — hence the stored previous output — is finite, within `[−max_reverse,
    /// max_linear]` × `[−max_angular, max_angular]`, and differs from the previous output by at
    /// most `accel · dt` on each axis (`dt` the time since the previous call, at most
    /// `odometry_timeout_us`; 0 on the first call), except when it is zero: stopping is always
    /// allowed at once. On the first call and after the clock went backwards the previous
    /// output counts as zero."
    ///
    /// and the contract of `apply`: "Zero at once when the request is not finite, the lidar
    /// (or `scan`, or the scan's own stamp) or the odometry is missing or stale, the clock went
    /// backwards, or a hit of the raw scan lies in the stop zone of the motion (see `blocked`).
    /// Otherwise the request clamped to the speed limits, then moved from the previous output
    /// by at most `accel · dt` per axis." — with the reasons set exactly for the conditions
    /// that hold, the stop zone of the motion being that of the request or of the previous
    /// output (the output moves between them), and the move towards the clamped request being
    /// the full `accel · dt` when that falls short of it.
    pub fn apply_and_check(
        &mut self,
        now: Timestamp,
        requested: Twist,
        lidar: Option<Timestamp>,
        odometry: Option<Timestamp>,
        scan: Option<&LaserScan<BEAMS>>,
    ) -> Seen {
        let l = self.limits;
        let previous = self.previous;
        let out = self.gate.apply(now, requested, lidar, odometry, scan);
        assert!(
            self.gate.is_valid(),
            "gate invalid after {requested:?} at {now:?}"
        );
        let twist = out.twist;
        assert!(twist.is_finite(), "output {twist:?} not finite");
        assert!(
            twist.linear_mps <= l.max_linear_mps
                && twist.linear_mps >= -l.max_reverse_mps
                && libm::fabsf(twist.angular_rps) <= l.max_angular_rps,
            "output {twist:?} beyond the speed limits"
        );
        assert_eq!(
            self.gate.previous_output(),
            twist,
            "the stored previous output"
        );

        let backwards = self.previous_now.is_some_and(|p| now.0 < p.0);
        let dt_us = match self.previous_now {
            None => 0,
            Some(p) => now.0.abs_diff(p.0).min(l.odometry_timeout_us),
        };
        self.previous_now = Some(now);
        let mut expect = GateReasons::NONE;
        if backwards {
            expect = GateReasons::CLOCK_BACKWARDS;
        } else {
            if !requested.is_finite() {
                expect = expect.with(GateReasons::NON_FINITE);
            }
            if stale(now, lidar, l.lidar_timeout_us)
                || stale(now, scan.map(|s| s.stamp()), l.lidar_timeout_us)
            {
                expect = expect.with(GateReasons::STALE_LIDAR);
            }
            if stale(now, odometry, l.odometry_timeout_us) {
                expect = expect.with(GateReasons::STALE_ODOMETRY);
            }
            if let Some(s) = scan {
                let req_linear = if requested.linear_mps.is_finite() {
                    requested.linear_mps
                } else {
                    0.0
                };
                let zone =
                    stop_zone_hit(s, &l, req_linear) || stop_zone_hit(s, &l, previous.linear_mps);
                // `blocked` is the documented stop-zone test: it agrees with the re-reading.
                assert_eq!(blocked(s, &l, req_linear), stop_zone_hit(s, &l, req_linear));
                if zone {
                    expect = expect.with(GateReasons::OBSTACLE);
                }
            }
        }
        if expect.is_stop() {
            assert_eq!(twist, Twist::ZERO, "not stopped for {expect:?}");
            assert_eq!(out.reasons, expect, "reasons of a stop");
            self.previous = Twist::ZERO;
            return Seen { out, previous };
        }

        // Clamp, then ramp.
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
            expect = expect.with(GateReasons::CLAMPED_SPEED);
        }
        if twist != clamped {
            expect = expect.with(GateReasons::ACCEL_LIMITED);
        }
        assert_eq!(out.reasons, expect, "reasons of {requested:?} → {twist:?}");
        let dt_s = dt_us as f64 * 1e-6;
        if twist != Twist::ZERO {
            for (o, p, c, a) in [
                (
                    twist.linear_mps,
                    previous.linear_mps,
                    clamped.linear_mps,
                    l.max_linear_accel_mps2,
                ),
                (
                    twist.angular_rps,
                    previous.angular_rps,
                    clamped.angular_rps,
                    l.max_angular_accel_rps2,
                ),
            ] {
                let (o, p, c) = (f64::from(o), f64::from(p), f64::from(c));
                let step = f64::from(a) * dt_s;
                // The f32 rounding of `accel · dt` and of `previous ± step`.
                let tol = 4.0 * f64::from(f32::EPSILON) * (p.abs() + step.min(1e30) + c.abs());
                assert!(
                    (o - p).abs() <= step + tol,
                    "moved {} > accel · dt = {step}",
                    (o - p).abs()
                );
                assert!(
                    o >= p.min(c) - tol && o <= p.max(c) + tol,
                    "{o} not between {p} and {c}"
                );
                if (c - p).abs() <= step - tol {
                    assert_eq!(o, c, "within reach of the request but not at it");
                } else {
                    assert!(
                        (o - p).abs() >= step - tol,
                        "moved {} < the step {step}",
                        (o - p).abs()
                    );
                }
            }
        }
        self.previous = twist;
        Seen { out, previous }
    }
}

/// The twist components of the ramp harness: beyond every limit both ways, small, zero.
pub const RAMP_LINEAR: [f32; 5] = [-1e30, -0.1, 0.0, 0.3, 5.0];
/// Turn rates of the ramp harness.
pub const RAMP_ANGULAR: [f32; 5] = [-1e30, -0.5, 0.0, 2.0, 1e30];
/// Time steps of the ramp harness (µs): none, short, the default odometry timeout (200 ms),
/// beyond it (capped).
pub const RAMP_DT_US: [i64; 5] = [0, 10_000, 100_000, 200_000, 1_000_000];

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 9: 8 beams).
///
/// Invariant, from `CommandGate`: "every output — hence the stored previous output — is
/// finite, within `[−max_reverse, max_linear]` × `[−max_angular, max_angular]`, and differs
/// from the previous output by at most `accel · dt` on each axis (`dt` the time since the
/// previous call, at most `odometry_timeout_us`; 0 on the first call), except when it is zero:
/// stopping is always allowed at once." (all of [`GateModel::apply_and_check`]).
///
/// Domain: the 3 [`LIMITS`]; a first call at t = 0 with a zero request; then two calls, each
/// with a request from [`RAMP_LINEAR`] × [`RAMP_ANGULAR`] after a step from [`RAMP_DT_US`],
/// fresh lidar and odometry, an open scan: 3 · 125² = 46 875 sequences.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(9))]
pub fn verify_command_gate_limits() {
    let limits = any_of(&LIMITS);
    let mut g = GateModel::new(limits);
    let mut now = Timestamp(0);
    let open = scan(now, &SCENES[0]);
    g.apply_and_check(now, Twist::ZERO, Some(now), Some(now), Some(&open));
    let mut ramped = false;
    let mut clamped = false;
    for _ in 0..2 {
        now = now.saturating_add_micros(any_of(&RAMP_DT_US));
        let req = Twist {
            linear_mps: any_of(&RAMP_LINEAR),
            angular_rps: any_of(&RAMP_ANGULAR),
        };
        let s = scan(now, &SCENES[0]);
        let seen = g.apply_and_check(now, req, Some(now), Some(now), Some(&s));
        ramped |= seen.out.reasons.contains(GateReasons::ACCEL_LIMITED)
            && seen.out.twist != seen.previous;
        clamped |= seen.out.reasons.contains(GateReasons::CLAMPED_SPEED)
            && seen.out.twist
                == Twist {
                    linear_mps: req
                        .linear_mps
                        .max(-limits.max_reverse_mps)
                        .min(limits.max_linear_mps),
                    angular_rps: req
                        .angular_rps
                        .max(-limits.max_angular_rps)
                        .min(limits.max_angular_rps),
                };
    }
    cover!(ramped, "a ramp step short of the request");
    cover!(clamped, "a request clamped and reached");
}

/// Lidar and odometry stamps of the stop harness, relative to `now` (µs); `None`: missing.
/// The default timeouts are 500 ms (lidar) and 200 ms (odometry): at the timeout is fresh.
pub const STAMP_OFFSETS: [Option<i64>; 7] = [
    None,
    Some(0),
    Some(-500_000),
    Some(-500_001),
    Some(500_001),
    Some(-200_001),
    Some(200_001),
];

/// Linear requests of the stop harness.
pub const STOP_LINEAR: [f32; 6] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 0.3, -0.1, 0.0];
/// Angular requests of the stop harness.
pub const STOP_ANGULAR: [f32; 3] = [0.0, f32::NAN, 1.0];

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 9: 8 beams).
///
/// Invariant, from `CommandGate::apply`: "Zero at once when the request is not finite, the
/// lidar (or `scan`, or the scan's own stamp) or the odometry is missing or stale, the clock
/// went backwards, or a hit of the raw scan lies in the stop zone of the motion (see
/// `blocked`)." — and otherwise the limits (all of [`GateModel::apply_and_check`]).
///
/// Domain: default limits; the gate moving forward, backward or standing (two warm-up calls);
/// then one call 200 ms later (or 100 ms *earlier*: the clock backwards) with a request from
/// [`STOP_LINEAR`] × [`STOP_ANGULAR`], lidar and odometry stamps from [`STAMP_OFFSETS`], and no
/// scan or one of the 9 [`SCENES`] stamped now or 501 ms ago: 3 · 2 · 18 · 7 · 7 · 19 =
/// 100 548 cases.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(9))]
pub fn verify_command_gate_stops() {
    let limits = LIMITS[0];
    let mut g = GateModel::new(limits);
    // Warm up: standing, moving forward (0.12 m/s after one ramp step) or backward (−0.1).
    let warm = any_of(&[0.0f32, 0.3, -0.1]);
    for t in [0, 200_000] {
        let now = Timestamp(t);
        let s = scan(now, &SCENES[0]);
        let req = Twist {
            linear_mps: warm,
            angular_rps: 0.0,
        };
        g.apply_and_check(now, req, Some(now), Some(now), Some(&s));
    }
    let backwards: bool = any();
    let now = Timestamp(if backwards { 100_000 } else { 400_000 });
    let req = Twist {
        linear_mps: any_of(&STOP_LINEAR),
        angular_rps: any_of(&STOP_ANGULAR),
    };
    let stamp = |o: Option<i64>| o.map(|d| now.saturating_add_micros(d));
    let lidar = stamp(any_of(&STAMP_OFFSETS));
    let odometry = stamp(any_of(&STAMP_OFFSETS));
    let scene: usize = any_in(0..=SCENES.len());
    let s = (scene < SCENES.len()).then(|| {
        let age = any_of(&[0i64, -500_001]);
        scan(now.saturating_add_micros(age), &SCENES[scene])
    });
    let seen = g.apply_and_check(now, req, lidar, odometry, s.as_ref());
    let r = seen.out.reasons;
    cover!(
        r.contains(GateReasons::OBSTACLE) && seen.previous.linear_mps < 0.0,
        "an obstacle behind while reversing"
    );
    cover!(
        r.contains(GateReasons::OBSTACLE)
            && req.linear_mps == 0.0
            && seen.previous.linear_mps == 0.0,
        "a hit inside the footprint stops a rotation in place"
    );
    cover!(
        scene == 7
            && !r.is_stop()
            && req.linear_mps == 0.0
            && seen.previous.linear_mps == 0.0
            && seen.out.twist.angular_rps != 0.0,
        "a hit touching the footprint lets a rotation in place through"
    );
    cover!(
        scene == 8 && !r.is_stop() && seen.out.twist.linear_mps > 0.0,
        "a hit touching the footprint behind lets forward motion through"
    );
    cover!(r == GateReasons::NON_FINITE, "only a non-finite request");
    cover!(r == GateReasons::STALE_LIDAR, "only stale lidar");
    cover!(r == GateReasons::STALE_ODOMETRY, "only stale odometry");
    cover!(r == GateReasons::CLOCK_BACKWARDS, "the clock backwards");
    cover!(
        !r.is_stop() && seen.out.twist != Twist::ZERO,
        "a command let through"
    );
}

/// Valid limits: plausible values, or extremes (tiny, huge, `f32::MAX`, `u64::MAX`).
fn sampled_limits() -> GateLimits {
    let pos = || {
        if any::<bool>() {
            any_f32_in(1e-3, 5.0)
        } else {
            any_f32_in(f32::MIN_POSITIVE, f32::MAX)
        }
    };
    let non_neg = || {
        if any::<bool>() {
            any_f32_in(0.0, 1.0)
        } else {
            any_f32_in(0.0, f32::MAX)
        }
    };
    let timeout = || {
        if any::<bool>() {
            any_in(1u64..=2_000_000)
        } else {
            any_in(1u64..=u64::MAX)
        }
    };
    GateLimits {
        max_linear_mps: pos(),
        max_reverse_mps: non_neg(),
        max_angular_rps: pos(),
        max_linear_accel_mps2: pos(),
        max_angular_accel_rps2: pos(),
        lidar_timeout_us: timeout(),
        odometry_timeout_us: timeout(),
        stop_distance_m: non_neg(),
        robot_radius_m: pos(),
        side_margin_m: non_neg(),
    }
}

/// A request component: mostly plausible, sometimes any `f32` (NaN, ±∞ included).
fn sampled_speed() -> f32 {
    if any_in(0u8..=4) == 0 {
        any::<f32>()
    } else {
        any_f32_in(-3.0, 3.0)
    }
}

/// A stamp near `now` (within a few timeouts), missing, or anywhere.
fn sampled_stamp(now: Timestamp) -> Option<Timestamp> {
    match any_in(0u8..=9) {
        0 => None,
        1 => Some(Timestamp(any())),
        _ => Some(now.saturating_add_micros(any_in(-1_000_000i64..=1_000_000))),
    }
}

/// Calls per sampled sequence.
pub const SAMPLED_CALLS: usize = if cfg!(kani) { 2 } else { 40 };

/// **Sampled** (a test, not a proof); Kani: two calls, symbolic (unwind 9).
///
/// Invariant, from `CommandGate`: "every output — hence the stored previous output — is
/// finite, within `[−max_reverse, max_linear]` × `[−max_angular, max_angular]`, and differs
/// from the previous output by at most `accel · dt` on each axis …", and from `apply`: "Zero at
/// once when the request is not finite, the lidar … or the odometry is missing or stale, the
/// clock went backwards, or a hit of the raw scan lies in the stop zone of the motion" (all of
/// [`GateModel::apply_and_check`]).
///
/// Domain: any valid limits; 40 calls, each after a step of −0.1 s to 1 s (sometimes any
/// `i64`, saturating), with any request, stamps near `now`, missing or anywhere, and no scan
/// or 8 beams each a return at 0.02–2 m (or any `f32`, invalid ones dropped) or none.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(9))]
pub fn verify_command_gate_sampled() {
    let mut g = GateModel::new(sampled_limits());
    let mut now = Timestamp(any_in(-1_000_000_000i64..=1_000_000_000));
    let mut moved = false;
    let mut ramp = false;
    let mut stopped_from_motion = false;
    for _ in 0..SAMPLED_CALLS {
        let dt = if any_in(0u8..=19) == 0 {
            any::<i64>()
        } else {
            any_in(-100_000i64..=1_000_000)
        };
        now = now.saturating_add_micros(dt);
        let req = Twist {
            linear_mps: sampled_speed(),
            angular_rps: sampled_speed(),
        };
        let lidar = sampled_stamp(now);
        let odometry = sampled_stamp(now);
        let s = if any_in(0u8..=9) == 0 {
            None
        } else {
            let mut ranges = [None; BEAMS];
            for r in ranges.iter_mut() {
                *r = match any_in(0u8..=3) {
                    0 => None,
                    1 => Some(any::<f32>()),
                    _ => Some(any_f32_in(0.02, 2.0)),
                };
            }
            let stamp = sampled_stamp(now).unwrap_or(now);
            Some(scan(stamp, &ranges))
        };
        let seen = g.apply_and_check(now, req, lidar, odometry, s.as_ref());
        moved |= seen.out.twist != Twist::ZERO;
        ramp |=
            seen.out.reasons.contains(GateReasons::ACCEL_LIMITED) && seen.out.twist != Twist::ZERO;
        stopped_from_motion |= seen.out.reasons.is_stop() && seen.previous != Twist::ZERO;
    }
    cover!(moved, "the robot moved");
    cover!(ramp, "a ramp-limited nonzero output");
    cover!(stopped_from_motion, "a stop from motion");
}

#[cfg(all(test, not(kani)))]
mod tests {
    use super::*;
    use crate::shim::driver;

    /// The scenes do what their doc says for the default limits.
    #[test]
    fn scenes_block_as_described() {
        let l = LIMITS[0];
        let s = |i: usize| scan(Timestamp(0), &SCENES[i]);
        let fwd_rev_rot = |i: usize| {
            (
                stop_zone_hit(&s(i), &l, 0.1),
                stop_zone_hit(&s(i), &l, -0.1),
                stop_zone_hit(&s(i), &l, 0.0),
            )
        };
        assert_eq!(fwd_rev_rot(0), (false, false, false));
        assert_eq!(fwd_rev_rot(1), (true, false, false));
        assert_eq!(fwd_rev_rot(2), (false, false, false));
        assert_eq!(fwd_rev_rot(3), (false, true, false));
        assert_eq!(fwd_rev_rot(4), (true, true, true));
        assert_eq!(fwd_rev_rot(5), (false, false, false));
        assert_eq!(fwd_rev_rot(6), (true, false, false));
        assert_eq!(fwd_rev_rot(7), (true, false, false));
        assert_eq!(fwd_rev_rot(8), (false, true, false));
        // The model agrees with the gate's own `blocked` on every scene and direction.
        for i in 0..SCENES.len() {
            for v in [0.1, -0.1, 0.0] {
                assert_eq!(
                    stop_zone_hit(&s(i), &l, v),
                    blocked(&s(i), &l, v),
                    "scene {i} at {v}"
                );
            }
        }
    }

    #[test]
    fn verify_command_gate_limits() {
        let r = driver::exhaustive(
            "verify_command_gate_limits",
            2,
            super::verify_command_gate_limits,
        );
        assert_eq!(r.cases, 3 * 125 * 125);
    }

    #[test]
    fn verify_command_gate_stops() {
        let r = driver::exhaustive(
            "verify_command_gate_stops",
            9,
            super::verify_command_gate_stops,
        );
        assert_eq!(r.cases, 3 * 2 * 18 * 7 * 7 * 19);
    }

    #[test]
    fn verify_command_gate_sampled() {
        driver::sampled(
            "verify_command_gate_sampled",
            20_000,
            3,
            super::verify_command_gate_sampled,
        );
    }
}
