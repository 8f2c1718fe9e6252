//! The differential-drive robot: true state `(x, y, θ, v, ω)`, velocity and acceleration
//! limits, fixed-step integration along exact arcs, collisions with the scene, and wheel
//! odometry that drifts by the α1–α4 model of Probabilistic Robotics
//! (`sample_motion_model_odometry`, Thrun, Burgard & Fox 2005, Table 5.6).

use crate::raycast::{HitKind, RayFilter, Scene};
use contextslam_core::geometry::{Pose2, wrap_angle};
use contextslam_core::rng::SlamRng;
use contextslam_hal::VelocityCommand;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A robot configuration that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RobotError {
    /// A value that must be finite and positive (or ≥ 0) is not.
    #[error("robot config `{field}` = {value}: {reason}")]
    BadValue {
        /// Field name.
        field: &'static str,
        /// The value given.
        value: f32,
        /// What is required.
        reason: &'static str,
    },
    /// The starting pose is not finite.
    #[error("robot start pose is not finite")]
    BadStart,
}

/// A contact ends only when the body is this far (m) beyond touching, so creeping against an
/// obstacle counts as one collision.
pub const CONTACT_MARGIN_M: f32 = 0.02;

/// The α1–α4 parameters of the odometry model: each is a variance per squared unit of motion.
///
/// `rot1` and `rot2` noise have variance `α1·rot² + α2·trans²`, `trans` noise
/// `α3·trans² + α4·(rot1² + rot2²)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct OdometryNoise {
    /// Rotation variance from rotation (rad²/rad²).
    pub alpha1: f32,
    /// Rotation variance from translation (rad²/m²).
    pub alpha2: f32,
    /// Translation variance from translation (m²/m²).
    pub alpha3: f32,
    /// Translation variance from rotation (m²/rad²).
    pub alpha4: f32,
}

impl Default for OdometryNoise {
    /// Noise applied per odometry interval (20 ms at 50 Hz); the drift over a path shrinks as
    /// the rate grows, since each interval's variance scales with its motion squared.
    fn default() -> Self {
        OdometryNoise {
            alpha1: 0.05,
            alpha2: 0.05,
            alpha3: 0.1,
            alpha4: 0.01,
        }
    }
}

/// Limits and size of the robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct RobotConfig {
    /// Maximum forward/backward speed (m/s).
    pub max_linear_mps: f32,
    /// Maximum turn rate (rad/s).
    pub max_angular_rps: f32,
    /// Maximum linear acceleration (m/s²).
    pub max_linear_accel: f32,
    /// Maximum angular acceleration (rad/s²).
    pub max_angular_accel: f32,
    /// Body radius for collisions (m).
    pub radius_m: f32,
    /// Odometry noise.
    pub odometry_noise: OdometryNoise,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            max_linear_mps: 0.4,
            max_angular_rps: 1.0,
            max_linear_accel: 0.5,
            max_angular_accel: 2.0,
            radius_m: 0.22,
            odometry_noise: OdometryNoise::default(),
        }
    }
}

impl RobotConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`RobotError::BadValue`] naming the first bad field.
    pub fn validate(&self) -> Result<(), RobotError> {
        let pos = |field, value: f32| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(RobotError::BadValue {
                    field,
                    value,
                    reason: "must be finite and > 0",
                })
            }
        };
        let nonneg = |field, value: f32| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(RobotError::BadValue {
                    field,
                    value,
                    reason: "must be finite and ≥ 0",
                })
            }
        };
        pos("max_linear_mps", self.max_linear_mps)?;
        pos("max_angular_rps", self.max_angular_rps)?;
        pos("max_linear_accel", self.max_linear_accel)?;
        pos("max_angular_accel", self.max_angular_accel)?;
        pos("radius_m", self.radius_m)?;
        let n = &self.odometry_noise;
        nonneg("alpha1", n.alpha1)?;
        nonneg("alpha2", n.alpha2)?;
        nonneg("alpha3", n.alpha3)?;
        nonneg("alpha4", n.alpha4)
    }
}

/// The robot's true state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotState {
    /// Pose in the world.
    pub pose: Pose2,
    /// Forward speed (m/s).
    pub v: f32,
    /// Turn rate (rad/s).
    pub omega: f32,
}

/// What one step did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// The translation was refused: the robot would have moved into (or deeper into) an
    /// obstacle.
    pub blocked: Option<HitKind>,
    /// A new contact began this step (counted in [`DiffDrive::collisions`]).
    pub new_collision: bool,
}

/// The robot's body and drive.
///
/// Invariant: the pose is valid and `|v| ≤ max_linear_mps`, `|ω| ≤ max_angular_rps`.
#[derive(Clone, Debug)]
pub struct DiffDrive {
    config: RobotConfig,
    state: RobotState,
    command: VelocityCommand,
    collisions: u64,
    blocked_steps: u64,
    invalid_commands: u64,
    in_contact: bool,
}

/// Clamps `x` towards `target` by at most `max_step`, then to `±limit`.
fn approach(x: f32, target: f32, max_step: f32, limit: f32) -> f32 {
    let next = x + (target - x).clamp(-max_step, max_step);
    next.clamp(-limit, limit)
}

impl DiffDrive {
    /// A robot at rest at `start`.
    ///
    /// # Errors
    /// [`RobotError`] for a bad configuration or a non-finite start.
    pub fn new(config: RobotConfig, start: Pose2) -> Result<DiffDrive, RobotError> {
        config.validate()?;
        if !(start.x.is_finite() && start.y.is_finite() && start.theta.is_finite()) {
            return Err(RobotError::BadStart);
        }
        Ok(DiffDrive {
            config,
            state: RobotState {
                pose: Pose2::new(start.x, start.y, start.theta),
                v: 0.0,
                omega: 0.0,
            },
            command: VelocityCommand::STOP,
            collisions: 0,
            blocked_steps: 0,
            invalid_commands: 0,
            in_contact: false,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// The true state.
    #[must_use]
    pub fn state(&self) -> RobotState {
        self.state
    }

    /// The command being followed.
    #[must_use]
    pub fn command(&self) -> VelocityCommand {
        self.command
    }

    /// Contacts begun so far (a contact lasting many steps counts once; it ends when the body
    /// is [`CONTACT_MARGIN_M`] clear).
    #[must_use]
    pub fn collisions(&self) -> u64 {
        self.collisions
    }

    /// Steps whose translation was refused.
    #[must_use]
    pub fn blocked_steps(&self) -> u64 {
        self.blocked_steps
    }

    /// Commands ignored because a speed was NaN or infinite.
    #[must_use]
    pub fn invalid_commands(&self) -> u64 {
        self.invalid_commands
    }

    /// Sets the command to follow (limits apply while following it). A command with a
    /// non-finite speed is ignored, counted, and `false` returned.
    pub fn set_command(&mut self, command: VelocityCommand) -> bool {
        if command.is_valid() {
            self.command = command;
            true
        } else {
            self.invalid_commands += 1;
            false
        }
    }

    /// Advances by `dt` seconds (ignored unless finite and > 0): speeds approach the command
    /// within the acceleration limits and are clamped to the speed limits; the pose moves
    /// along the arc, in sub-steps no longer than a quarter of the radius. A sub-step that
    /// would bring the body closer to an obstacle it overlaps is refused: the robot keeps its
    /// position and its forward speed drops to 0, while rotation in place (always safe for a
    /// round body) continues.
    pub fn step(&mut self, dt: f32, scene: &Scene) -> StepOutcome {
        let mut outcome = StepOutcome {
            blocked: None,
            new_collision: false,
        };
        if !(dt.is_finite() && dt > 0.0) {
            return outcome;
        }
        let c = &self.config;
        let s = &mut self.state;
        s.v = approach(
            s.v,
            self.command.linear_mps,
            c.max_linear_accel * dt,
            c.max_linear_mps,
        );
        s.omega = approach(
            s.omega,
            self.command.angular_rps,
            c.max_angular_accel * dt,
            c.max_angular_rps,
        );
        let r = c.radius_m;
        let n = ((s.v.abs() * dt / (0.25 * r)).ceil() as usize).clamp(1, 64);
        let h = dt / n as f32;
        let search = r + 0.5;
        for _ in 0..n {
            let p = s.pose;
            let th1 = p.theta + s.omega * h;
            let (dx, dy) = if (s.omega * h).abs() < 1e-6 {
                let (sn, cs) = p.theta.sin_cos();
                (s.v * h * cs, s.v * h * sn)
            } else {
                let k = s.v / s.omega;
                (
                    k * (th1.sin() - p.theta.sin()),
                    -k * (th1.cos() - p.theta.cos()),
                )
            };
            let to = [p.x + dx, p.y + dy];
            let here = scene.nearest_obstacle([p.x, p.y], search, RayFilter::ALL);
            let there = scene.nearest_obstacle(to, search, RayFilter::ALL);
            let clear_here = here.map_or(f32::INFINITY, |(d, _)| d);
            let refused = match there {
                Some((d, kind)) if d < r && d < clear_here + 1e-6 && (dx != 0.0 || dy != 0.0) => {
                    Some(kind)
                }
                _ => None,
            };
            if let Some(kind) = refused {
                outcome.blocked = Some(kind);
                s.v = 0.0;
                s.pose = Pose2::new(p.x, p.y, th1);
            } else {
                s.pose = Pose2::new(to[0], to[1], th1);
            }
        }
        if outcome.blocked.is_some() {
            self.blocked_steps += 1;
        }
        // In contact while blocked or within the margin (a refused step leaves the body up to
        // one step short of the obstacle; creeping closer is the same contact).
        let touching = outcome.blocked.is_some()
            || scene
                .nearest_obstacle([s.pose.x, s.pose.y], r + CONTACT_MARGIN_M, RayFilter::ALL)
                .is_some();
        if touching && !self.in_contact {
            self.collisions += 1;
            outcome.new_collision = true;
        }
        self.in_contact = touching;
        outcome
    }
}

/// The three parameters of a relative motion in `sample_motion_model_odometry`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdometryDelta {
    /// Turn before moving (rad).
    pub rot1: f32,
    /// Distance moved (m); negative when driving backwards.
    pub trans: f32,
    /// Turn after moving (rad).
    pub rot2: f32,
}

impl OdometryDelta {
    /// The decomposition of the motion from `a` to `b`. Backward motion gets a negative
    /// `trans` and the rotations of the reversed direction, so reversing is not a half turn.
    #[must_use]
    pub fn between(a: &Pose2, b: &Pose2) -> OdometryDelta {
        let dx = b.x - a.x;
        let dy = b.y - a.y;
        let dist = dx.hypot(dy);
        let dtheta = wrap_angle(b.theta - a.theta);
        if dist < 1e-7 {
            return OdometryDelta {
                rot1: 0.0,
                trans: 0.0,
                rot2: dtheta,
            };
        }
        let mut rot1 = wrap_angle(dy.atan2(dx) - a.theta);
        let mut trans = dist;
        if rot1.abs() > std::f32::consts::FRAC_PI_2 {
            rot1 = wrap_angle(rot1 + std::f32::consts::PI);
            trans = -dist;
        }
        OdometryDelta {
            rot1,
            trans,
            rot2: wrap_angle(dtheta - rot1),
        }
    }

    /// What wheel encoders measure of the motion from `a` to `b`: the turn, and the distance
    /// driven along the mean heading (`a.theta` plus half the turn: the chord of a
    /// differential drive's arc); `rot1 = rot2 =` half the turn. A sideways displacement is
    /// not measured (wheels do not turn for it).
    ///
    /// The odometer uses this, not [`OdometryDelta::between`]: a step of a robot turning
    /// almost in place moves it by a micrometre or less, the size of an `f32` rounding step at
    /// 10 m from the origin, and the bearing `between` takes of such a step is noise anywhere
    /// in ±90°. Its rotation noise, `α1·rot1²`, then made a 20–30° heading error in one 20 ms
    /// interval (generated store 1058, turning at an aisle's end), which no scan matcher
    /// window is meant to absorb.
    #[must_use]
    pub fn measured(a: &Pose2, b: &Pose2) -> OdometryDelta {
        let turn = wrap_angle(b.theta - a.theta);
        let (sn, cs) = (a.theta + 0.5 * turn).sin_cos();
        OdometryDelta {
            rot1: 0.5 * turn,
            trans: (b.x - a.x) * cs + (b.y - a.y) * sn,
            rot2: 0.5 * turn,
        }
    }

    /// Applies the motion to `a`.
    #[must_use]
    pub fn apply(&self, a: &Pose2) -> Pose2 {
        let th = a.theta + self.rot1;
        Pose2::new(
            a.x + self.trans * th.cos(),
            a.y + self.trans * th.sin(),
            a.theta + self.rot1 + self.rot2,
        )
    }

    /// The noisy version: each parameter minus a zero-mean Gaussian draw of the α-model's
    /// variance (Table 5.6), drawn in the order rot1, trans, rot2.
    pub fn sample_noisy(&self, n: &OdometryNoise, rng: &mut SlamRng) -> OdometryDelta {
        let r1 = self.rot1 * self.rot1;
        let r2 = self.rot2 * self.rot2;
        let t = self.trans * self.trans;
        let sd = |var: f32| var.max(0.0).sqrt();
        let rot1 = self.rot1 - rng.normal(0.0, sd(n.alpha1 * r1 + n.alpha2 * t));
        let trans = self.trans - rng.normal(0.0, sd(n.alpha3 * t + n.alpha4 * (r1 + r2)));
        let rot2 = self.rot2 - rng.normal(0.0, sd(n.alpha1 * r2 + n.alpha2 * t));
        OdometryDelta { rot1, trans, rot2 }
    }
}

/// Wheel odometry: accumulates noisy copies of the true motion between updates.
///
/// The odometry frame coincides with the world at the start pose (so drift is the difference
/// from truth); only relative motion carries information.
#[derive(Clone, Debug)]
pub struct Odometer {
    noise: OdometryNoise,
    rng: SlamRng,
    last_truth: Pose2,
    pose: Pose2,
}

impl Odometer {
    /// Odometry starting at `start`, its noise drawn from `seed`.
    #[must_use]
    pub fn new(noise: OdometryNoise, start: Pose2, seed: u64) -> Odometer {
        Odometer {
            noise,
            rng: SlamRng::from_seed(seed),
            last_truth: start,
            pose: start,
        }
    }

    /// Integrates the true motion since the previous update and returns the odometry pose.
    /// `reported_fraction` scales the translation and rotation reported (1.0 normally; below
    /// 1 for a slipping wheel that under-reports).
    pub fn update(&mut self, truth: Pose2, reported_fraction: f32) -> Pose2 {
        let mut d = OdometryDelta::measured(&self.last_truth, &truth);
        self.last_truth = truth;
        let f = if reported_fraction.is_finite() {
            reported_fraction.clamp(0.0, 1.0)
        } else {
            1.0
        };
        d.trans *= f;
        d.rot1 *= f;
        d.rot2 *= f;
        let noisy = d.sample_noisy(&self.noise, &mut self.rng);
        self.pose = noisy.apply(&self.pose);
        self.pose
    }

    /// The current odometry pose.
    #[must_use]
    pub fn pose(&self) -> Pose2 {
        self.pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Wall, World};

    fn world(walls: Vec<Wall>) -> World {
        World {
            walls,
            ..World::empty("t", [-10.0, -10.0, 10.0, 10.0], [0.0, 0.0, 0.0])
        }
    }

    #[test]
    fn limits_are_respected() {
        let scene = Scene::from_world(&world(vec![])).unwrap();
        let cfg = RobotConfig::default();
        let mut r = DiffDrive::new(cfg, Pose2::IDENTITY).unwrap();
        r.set_command(VelocityCommand {
            linear_mps: 5.0,
            angular_rps: -9.0,
        });
        let dt = 0.01;
        let mut prev = r.state();
        for i in 0..300 {
            r.step(dt, &scene);
            let s = r.state();
            assert!(s.v.abs() <= cfg.max_linear_mps + 1e-6);
            assert!(s.omega.abs() <= cfg.max_angular_rps + 1e-6);
            assert!((s.v - prev.v).abs() <= cfg.max_linear_accel * dt + 1e-6);
            assert!((s.omega - prev.omega).abs() <= cfg.max_angular_accel * dt + 1e-6);
            // Distance moved per step never exceeds the speed limit.
            let moved = (s.pose.x - prev.pose.x).hypot(s.pose.y - prev.pose.y);
            assert!(moved <= cfg.max_linear_mps * dt + 1e-6, "step {i}");
            prev = s;
        }
        assert!((prev.v - 0.4).abs() < 1e-6 && (prev.omega + 1.0).abs() < 1e-6);
        // NaN commands are ignored and counted.
        assert!(!r.set_command(VelocityCommand {
            linear_mps: f32::NAN,
            angular_rps: 0.0
        }));
        assert_eq!(r.invalid_commands(), 1);
        assert_eq!(r.command().linear_mps, 5.0);
        r.step(f32::NAN, &scene);
        assert!(r.state().pose.is_valid());
    }

    #[test]
    fn exact_arc_integration() {
        let scene = Scene::from_world(&world(vec![])).unwrap();
        let cfg = RobotConfig {
            max_linear_accel: 1e6,
            max_angular_accel: 1e6,
            ..RobotConfig::default()
        };
        let mut r = DiffDrive::new(cfg, Pose2::IDENTITY).unwrap();
        r.set_command(VelocityCommand {
            linear_mps: 0.4,
            angular_rps: 0.4,
        });
        // Radius 1 m: after π/0.4 s it is at (0, 2) facing −x.
        let steps = (std::f32::consts::PI / 0.4 / 0.01).round() as usize;
        for _ in 0..steps {
            r.step(0.01, &scene);
        }
        let p = r.state().pose;
        assert!(p.x.abs() < 0.01 && (p.y - 2.0).abs() < 0.01, "{p:?}");
    }

    #[test]
    fn collision_with_wall_stops_and_counts() {
        let scene = Scene::from_world(&world(vec![Wall {
            a: [1.0, -2.0],
            b: [1.0, 2.0],
            height: 2.5,
        }]))
        .unwrap();
        let mut r = DiffDrive::new(RobotConfig::default(), Pose2::IDENTITY).unwrap();
        r.set_command(VelocityCommand {
            linear_mps: 0.4,
            angular_rps: 0.0,
        });
        let mut blocked = false;
        for _ in 0..1000 {
            let o = r.step(0.01, &scene);
            blocked |= o.blocked == Some(HitKind::Wall(0));
            assert!(
                r.state().pose.x <= 1.0 - 0.22 + 1e-3,
                "passed into the wall"
            );
        }
        assert!(blocked);
        assert_eq!(r.collisions(), 1, "one contact, counted once");
        assert!(r.blocked_steps() > 100);
        assert_eq!(r.state().v, 0.0);
        // It can turn away and leave.
        r.set_command(VelocityCommand {
            linear_mps: -0.2,
            angular_rps: 0.0,
        });
        for _ in 0..200 {
            r.step(0.01, &scene);
        }
        assert!(r.state().pose.x < 0.6);
        assert_eq!(r.collisions(), 1);
    }

    #[test]
    fn odometry_delta_roundtrip() {
        let a = Pose2::new(1.0, 2.0, 0.3);
        for b in [
            Pose2::new(1.5, 2.2, 0.9),
            Pose2::new(0.5, 1.9, 0.3),
            Pose2::new(1.0, 2.0, -0.4),
        ] {
            let d = OdometryDelta::between(&a, &b);
            let c = d.apply(&a);
            assert!((c.x - b.x).abs() < 1e-5 && (c.y - b.y).abs() < 1e-5);
            assert!(wrap_angle(c.theta - b.theta).abs() < 1e-5);
        }
        // Backwards: negative translation, no half turn.
        let d =
            OdometryDelta::between(&a, &Pose2::new(1.0 - 0.3f32.cos(), 2.0 - 0.3f32.sin(), 0.3));
        assert!((d.trans + 1.0).abs() < 1e-5 && d.rot1.abs() < 1e-4);
    }

    #[test]
    fn odometry_noise_matches_alpha_model() {
        let noise = OdometryNoise {
            alpha1: 0.1,
            alpha2: 0.05,
            alpha3: 0.05,
            alpha4: 0.02,
        };
        let start = Pose2::new(0.0, 0.0, 0.0);
        // An arc: 0.5 m along the mean heading 0.3 rad, turning 0.6 rad.
        let truth = Pose2::new(0.5 * 0.3f32.cos(), 0.5 * 0.3f32.sin(), 0.6);
        let d = OdometryDelta::measured(&start, &truth);
        assert!((d.trans - 0.5).abs() < 1e-6 && (d.rot1 - 0.3).abs() < 1e-6);
        let n = 40_000;
        let mut sums = [[0.0f64; 2]; 3];
        let mut rng = SlamRng::from_seed(11);
        for _ in 0..n {
            let e = d.sample_noisy(&noise, &mut rng);
            let err = [e.rot1 - d.rot1, e.trans - d.trans, e.rot2 - d.rot2];
            for k in 0..3 {
                let v = f64::from(err[k]);
                sums[k][0] += v;
                sums[k][1] += v * v;
            }
        }
        let r1 = d.rot1 * d.rot1;
        let r2 = d.rot2 * d.rot2;
        let t = d.trans * d.trans;
        let expect = [
            noise.alpha1 * r1 + noise.alpha2 * t,
            noise.alpha3 * t + noise.alpha4 * (r1 + r2),
            noise.alpha1 * r2 + noise.alpha2 * t,
        ];
        for k in 0..3 {
            let mean = sums[k][0] / f64::from(n);
            let var = sums[k][1] / f64::from(n) - mean * mean;
            let sd = f64::from(expect[k]).sqrt();
            assert!(
                mean.abs() < 4.0 * sd / f64::from(n).sqrt() + 1e-4,
                "k {k} mean {mean}"
            );
            assert!(
                (var / f64::from(expect[k]) - 1.0).abs() < 0.05,
                "k {k} var {var} expected {}",
                expect[k]
            );
        }
    }

    #[test]
    fn measured_motion_of_an_arc_reproduces_it_and_ignores_sideways_steps() {
        let a = Pose2::new(1.0, 2.0, 0.3);
        for (trans, turn) in [(0.4f32, 0.5f32), (-0.2, 0.1), (0.0, -0.7), (0.3, 0.0)] {
            let th = a.theta + 0.5 * turn;
            let b = Pose2::new(
                a.x + trans * th.cos(),
                a.y + trans * th.sin(),
                a.theta + turn,
            );
            let d = OdometryDelta::measured(&a, &b);
            assert!((d.trans - trans).abs() < 1e-5 && (d.rot1 + d.rot2 - turn).abs() < 1e-5);
            let c = d.apply(&a);
            assert!((c.x - b.x).abs() < 1e-5 && (c.y - b.y).abs() < 1e-5);
            assert!(wrap_angle(c.theta - b.theta).abs() < 1e-5);
        }
        // Pushed sideways: the wheels measure nothing.
        let side = Pose2::new(
            a.x - 0.1 * a.theta.sin(),
            a.y + 0.1 * a.theta.cos(),
            a.theta,
        );
        let d = OdometryDelta::measured(&a, &side);
        assert!(d.trans.abs() < 1e-6 && d.rot1 == 0.0 && d.rot2 == 0.0);
    }

    /// Turning in place 10 m from the origin, where the body's centre moves by `f32` rounding
    /// steps only: the heading error stays what the α-model gives for the turn. The bearing of
    /// such a step, taken as the motion's direction, made 20–30° errors in single intervals.
    #[test]
    fn turning_in_place_far_from_the_origin_adds_only_rotation_noise() {
        let noise = OdometryNoise::default();
        let start = Pose2::new(9.7, 4.5, -2.4);
        let mut odo = Odometer::new(noise, start, 5);
        let mut truth = start;
        let mut rng = SlamRng::from_seed(9);
        let (steps, turn) = (500usize, 0.02f32);
        for _ in 0..steps {
            // A centre that jitters by about one ulp, as a refused sub-step or a decelerating
            // wheel leaves it.
            let jitter = 1e-6 * rng.normal(0.0, 1.0);
            truth = Pose2::new(truth.x + jitter, truth.y - jitter, truth.theta + turn);
            odo.update(truth, 1.0);
        }
        let err = wrap_angle(odo.pose().theta - truth.theta).abs();
        // rot1 = rot2 = turn / 2 per interval: variance α1 · turn² / 2 per interval.
        let sd = (steps as f32 * noise.alpha1 * turn * turn * 0.5).sqrt();
        assert!(
            err < 4.0 * sd,
            "heading error {err} rad, α-model sd {sd} rad"
        );
        // The centre: the translation noise of turning, α4 · (rot1² + rot2²) per interval.
        let sd_xy = (steps as f32 * noise.alpha4 * turn * turn * 0.5).sqrt();
        let p = odo.pose();
        let moved = (p.x - truth.x).hypot(p.y - truth.y);
        assert!(moved < 4.0 * sd_xy, "{moved} m, α-model sd {sd_xy} m");
    }

    #[test]
    fn odometry_drifts_and_slip_under_reports() {
        let mut odo = Odometer::new(OdometryNoise::default(), Pose2::IDENTITY, 3);
        let mut truth = Pose2::IDENTITY;
        for _ in 0..500 {
            truth = Pose2::new(truth.x + 0.008, 0.0, 0.0);
            odo.update(truth, 1.0);
        }
        let p = odo.pose();
        let err = (p.x - truth.x).hypot(p.y - truth.y);
        assert!(err > 1e-4 && err < 0.5, "drift {err}");
        let mut slip = Odometer::new(OdometryNoise::default(), Pose2::IDENTITY, 3);
        let mut t = Pose2::IDENTITY;
        for _ in 0..500 {
            t = Pose2::new(t.x + 0.008, 0.0, 0.0);
            slip.update(t, 0.5);
        }
        assert!((slip.pose().x - 2.0).abs() < 0.2, "{}", slip.pose().x);
    }

    #[test]
    fn bad_config_is_an_error() {
        let cfg = RobotConfig {
            radius_m: f32::NAN,
            ..RobotConfig::default()
        };
        assert!(matches!(
            DiffDrive::new(cfg, Pose2::IDENTITY),
            Err(RobotError::BadValue {
                field: "radius_m",
                ..
            })
        ));
        let start = Pose2 {
            x: f32::INFINITY,
            y: 0.0,
            theta: 0.0,
        };
        assert_eq!(
            DiffDrive::new(RobotConfig::default(), start).unwrap_err(),
            RobotError::BadStart
        );
    }
}
