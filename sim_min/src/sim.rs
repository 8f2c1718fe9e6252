//! The simulator: a world's scene, its people, the robot, its sensors and faults, stepped at
//! a fixed physics rate on an integer-microsecond clock, behind the HAL traits.
//!
//! Sensors fire on their own periods (lidar 10 Hz, cameras 5 Hz, odometry 50 Hz by default)
//! and hold what they produced until polled: the newest scan and odometry sample replace
//! unpolled ones (counted), camera sightings queue up to a bound (the oldest dropped, counted).
//! Everything random comes from streams derived from one `world_seed`, so the same seed and
//! the same commands give the same sensor streams, bit for bit.

use crate::faults::{FaultConfig, FaultCounts, FaultError, Faults, ScanFate};
use crate::people::{People, PeopleError};
use crate::raycast::{Scene, SceneError};
use crate::robot::{DiffDrive, Odometer, RobotConfig, RobotError, RobotState};
use crate::sensors::{
    BeamTruth, LidarConfig, LidarSensor, SensorError, TagCameraConfig, TagCameraSensor,
    TagObservation, TagTarget, TextCameraModel, TextCameraSensor, TextObservation, TextTarget,
};
use crate::world::{Motion, Person, Poster, Shelf, Wall, World};
use contextslam_core::geometry::Pose2;
use contextslam_core::laser_scan::{BeamReading, ScanGeometry};
use contextslam_core::rng::SlamRng;
use contextslam_core::time::Timestamp;
use contextslam_hal::{
    Clock, DifferentialBase, Lidar, OdometrySample, Polled, ScanHeader, TagCamera, TagSighting,
    TextCamera, TextSighting, VelocityCommand,
};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use thiserror::Error;

/// A simulator that cannot be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    /// The scene's geometry.
    #[error("scene: {0}")]
    Scene(#[from] SceneError),
    /// A person.
    #[error("people: {0}")]
    People(#[from] PeopleError),
    /// The robot's configuration.
    #[error("robot: {0}")]
    Robot(#[from] RobotError),
    /// A sensor's configuration or the world's text and tags.
    #[error("sensor: {0}")]
    Sensor(#[from] SensorError),
    /// The fault configuration.
    #[error("faults: {0}")]
    Faults(#[from] FaultError),
    /// A period or step that is not positive (or too long).
    #[error("timing `{field}` = {value} µs: must be in 1..=1_000_000 (physics) or ≥ 1 (periods)")]
    BadTiming {
        /// Field name.
        field: &'static str,
        /// The value given.
        value: i64,
    },
    /// The start pose (the world's home, or the configured start) is not finite.
    #[error("start pose is not finite")]
    BadStart,
    /// The camera queue bound is zero.
    #[error("camera_queue must be > 0")]
    BadQueue,
}

/// What a HAL call on the simulator can fail with.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum SimDeviceError {
    /// The caller's buffer holds fewer readings than a scan has (the scan stays pending).
    #[error("scan has {needed} beams, buffer holds {available}")]
    BufferTooSmall {
        /// Beams in the scan.
        needed: usize,
        /// Buffer length.
        available: usize,
    },
    /// A velocity command with a NaN or infinite speed: ignored (the previous one holds) and
    /// counted.
    #[error("velocity command not finite: ignored")]
    InvalidCommand,
}

/// Rates, devices and faults. The experiment's values are committed in `config/sim.toml`
/// (read by [`SimConfig::load`]); they equal these defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct SimConfig {
    /// Physics step (µs).
    pub physics_dt_us: i64,
    /// Lidar period (µs).
    pub lidar_period_us: i64,
    /// Text camera period (µs).
    pub text_camera_period_us: i64,
    /// Tag camera period (µs).
    pub tag_camera_period_us: i64,
    /// Odometry period (µs).
    pub odometry_period_us: i64,
    /// The robot.
    pub robot: RobotConfig,
    /// The lidar.
    pub lidar: LidarConfig,
    /// The text camera's model.
    pub text_camera: TextCameraModel,
    /// The tag camera.
    pub tag_camera: TagCameraConfig,
    /// Faults to inject.
    pub faults: FaultConfig,
    /// Most camera sightings held between polls (per camera).
    pub camera_queue: usize,
    /// Start pose; `None` (the key left out) is the world's home.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<Pose2>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            physics_dt_us: 10_000,
            lidar_period_us: 100_000,
            text_camera_period_us: 200_000,
            tag_camera_period_us: 200_000,
            odometry_period_us: 20_000,
            robot: RobotConfig::default(),
            lidar: LidarConfig::default(),
            text_camera: TextCameraModel::default(),
            tag_camera: TagCameraConfig::default(),
            faults: FaultConfig::default(),
            camera_queue: 256,
            start: None,
        }
    }
}

impl SimConfig {
    /// Checks the periods, the physics step and the camera queue bound (the devices check
    /// their own fields).
    ///
    /// # Errors
    /// [`SimError::BadTiming`] or [`SimError::BadQueue`] for the first bad one.
    pub(crate) fn check_timing(&self) -> Result<(), SimError> {
        for (field, value) in [
            ("lidar_period_us", self.lidar_period_us),
            ("text_camera_period_us", self.text_camera_period_us),
            ("tag_camera_period_us", self.tag_camera_period_us),
            ("odometry_period_us", self.odometry_period_us),
        ] {
            if value < 1 {
                return Err(SimError::BadTiming { field, value });
            }
        }
        if !(1..=1_000_000).contains(&self.physics_dt_us) {
            return Err(SimError::BadTiming {
                field: "physics_dt_us",
                value: self.physics_dt_us,
            });
        }
        if self.camera_queue == 0 {
            return Err(SimError::BadQueue);
        }
        Ok(())
    }
}

/// Counters of what happened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimStats {
    /// Physics steps taken.
    pub steps: u64,
    /// Contacts begun between the robot and anything.
    pub collisions: u64,
    /// Steps whose translation was refused.
    pub blocked_steps: u64,
    /// Velocity commands ignored as non-finite.
    pub invalid_commands: u64,
    /// Scans produced (delivered or overwritten, not dropped).
    pub scans: u64,
    /// Scans replaced by a newer one before being polled.
    pub scans_overwritten: u64,
    /// Odometry samples replaced before being polled.
    pub odometry_overwritten: u64,
    /// Text sightings lost to a full queue or a small poll buffer.
    pub text_dropped: u64,
    /// Tag sightings lost to a full queue or a small poll buffer.
    pub tags_dropped: u64,
    /// Injected faults.
    pub faults: FaultCounts,
}

fn derive_seed(master: &mut SlamRng) -> u64 {
    master.next_u64()
}

/// The simulator.
///
/// Invariant: `now` advances by `physics_dt_us` per step; each sensor's next due time is
/// after `now`.
#[derive(Clone, Debug)]
pub struct Sim {
    config: SimConfig,
    scene: Scene,
    people: People,
    robot: DiffDrive,
    odometer: Odometer,
    lidar: LidarSensor,
    text_camera: TextCameraSensor,
    tag_camera: TagCameraSensor,
    faults: Faults,
    now: Timestamp,
    next_lidar: i64,
    next_text: i64,
    next_tag: i64,
    next_odom: i64,
    scan: Vec<BeamReading>,
    scan_truth: Vec<BeamTruth>,
    scan_stamp: Option<Timestamp>,
    delivered_truth: Vec<BeamTruth>,
    text_queue: VecDeque<(TextSighting, usize)>,
    last_text_truth: Vec<usize>,
    tag_queue: VecDeque<TagSighting>,
    odometry: Option<OdometrySample>,
    text_buf: Vec<TextObservation>,
    tag_buf: Vec<TagObservation>,
    stats: SimStats,
}

impl Sim {
    /// A simulator of `world`, its noise fixed by `world_seed`.
    ///
    /// # Errors
    /// [`SimError`] for bad world content or configuration.
    pub fn new(world: &World, config: SimConfig, world_seed: u64) -> Result<Sim, SimError> {
        config.check_timing()?;
        let start = config
            .start
            .unwrap_or(Pose2::new(world.home[0], world.home[1], world.home[2]));
        if !(start.x.is_finite() && start.y.is_finite() && start.theta.is_finite()) {
            return Err(SimError::BadStart);
        }
        let start = Pose2::new(start.x, start.y, start.theta);
        let mut master = SlamRng::from_seed(world_seed);
        let lidar_seed = derive_seed(&mut master);
        let text_seed = derive_seed(&mut master);
        let tag_seed = derive_seed(&mut master);
        let odom_seed = derive_seed(&mut master);
        let fault_seed = derive_seed(&mut master);

        let mut scene = Scene::from_world(world)?;
        let people = People::new(&world.people)?;
        scene.set_people(people.bodies());
        let robot = DiffDrive::new(config.robot, start)?;
        Ok(Sim {
            scene,
            people,
            robot,
            odometer: Odometer::new(config.robot.odometry_noise, start, odom_seed),
            lidar: LidarSensor::new(config.lidar, lidar_seed)?,
            text_camera: TextCameraSensor::new(config.text_camera, world, text_seed)?,
            tag_camera: TagCameraSensor::new(config.tag_camera, world, tag_seed)?,
            faults: Faults::new(config.faults, fault_seed)?,
            now: Timestamp(0),
            next_lidar: config.lidar_period_us,
            next_text: config.text_camera_period_us,
            next_tag: config.tag_camera_period_us,
            next_odom: config.odometry_period_us,
            scan: Vec::with_capacity(config.lidar.beams),
            scan_truth: Vec::with_capacity(config.lidar.beams),
            scan_stamp: None,
            delivered_truth: Vec::with_capacity(config.lidar.beams),
            text_queue: VecDeque::new(),
            last_text_truth: Vec::new(),
            tag_queue: VecDeque::new(),
            odometry: None,
            text_buf: Vec::new(),
            tag_buf: Vec::new(),
            stats: SimStats::default(),
            config,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The current simulated time (also [`Clock::now`]).
    #[must_use]
    pub fn time(&self) -> Timestamp {
        self.now
    }

    /// The robot's true pose.
    #[must_use]
    pub fn truth(&self) -> Pose2 {
        self.robot.state().pose
    }

    /// The robot's true state (pose and speeds).
    #[must_use]
    pub fn robot_state(&self) -> RobotState {
        self.robot.state()
    }

    /// The odometry pose (drifting; it starts at the true start pose).
    #[must_use]
    pub fn odometry_pose(&self) -> Pose2 {
        self.odometer.pose()
    }

    /// Contacts begun between the robot and anything.
    #[must_use]
    pub fn collisions(&self) -> u64 {
        self.robot.collisions()
    }

    /// All counters.
    #[must_use]
    pub fn stats(&self) -> SimStats {
        SimStats {
            collisions: self.robot.collisions(),
            blocked_steps: self.robot.blocked_steps(),
            invalid_commands: self.robot.invalid_commands(),
            faults: self.faults.counts(),
            ..self.stats
        }
    }

    /// The scene (static geometry and the people as they stand now).
    #[must_use]
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The people.
    #[must_use]
    pub fn people(&self) -> &People {
        &self.people
    }

    /// Ground truth of the scan most recently returned by [`Lidar::poll_scan`], beam by beam
    /// (what each hit: static geometry or which person's leg).
    #[must_use]
    pub fn last_scan_truth(&self) -> &[BeamTruth] {
        &self.delivered_truth
    }

    /// The strings of the world the text camera can read.
    #[must_use]
    pub fn text_targets(&self) -> &[TextTarget] {
        self.text_camera.targets()
    }

    /// For the sightings most recently returned by [`TextCamera::poll_texts`], the index into
    /// [`Sim::text_targets`] of each.
    #[must_use]
    pub fn last_text_truth(&self) -> &[usize] {
        &self.last_text_truth
    }

    /// The world's product tags.
    #[must_use]
    pub fn tag_targets(&self) -> &[TagTarget] {
        self.tag_camera.targets()
    }

    /// One physics step: people move, the robot moves, then every sensor due fires.
    pub fn step(&mut self) {
        let dt_us = self.config.physics_dt_us;
        let dt = dt_us as f32 * 1e-6;
        self.now = self.now.saturating_add_micros(dt_us);
        let now = self.now.micros();
        self.stats.steps += 1;
        let body = (
            [self.robot.state().pose.x, self.robot.state().pose.y],
            self.config.robot.radius_m,
        );
        self.people.advance_around(dt, Some(body));
        self.scene.set_people(self.people.bodies());
        self.robot.step(dt, &self.scene);
        let pose = self.robot.state().pose;

        if now >= self.next_odom {
            self.next_odom = self
                .next_odom
                .saturating_add(self.config.odometry_period_us);
            let fraction = self.faults.odometry_fraction();
            let odom = self.odometer.update(pose, fraction);
            if self.odometry.is_some() {
                self.stats.odometry_overwritten += 1;
            }
            self.odometry = Some(OdometrySample {
                stamp: self.now,
                pose: odom,
            });
        }
        if now >= self.next_lidar {
            self.next_lidar = self.next_lidar.saturating_add(self.config.lidar_period_us);
            let fate = self.faults.scan_fate();
            // Scan even when dropped, so the noise stream does not depend on the faults.
            let mut readings = std::mem::take(&mut self.scan);
            let mut truth = std::mem::take(&mut self.scan_truth);
            self.lidar
                .scan(&self.scene, &pose, &mut readings, &mut truth);
            if let ScanFate::Delivered { stamp_lag_us } = fate {
                self.faults.corrupt_beams(&mut readings);
                if self.scan_stamp.is_some() {
                    self.stats.scans_overwritten += 1;
                }
                self.stats.scans += 1;
                self.scan_stamp = Some(self.now.saturating_add_micros(-stamp_lag_us));
            }
            self.scan = readings;
            self.scan_truth = truth;
        }
        if now >= self.next_text {
            self.next_text = self
                .next_text
                .saturating_add(self.config.text_camera_period_us);
            let mut buf = std::mem::take(&mut self.text_buf);
            self.text_camera.observe(&self.scene, &pose, &mut buf);
            for o in &buf {
                let Some(t) = self.text_camera.targets().get(o.target) else {
                    continue;
                };
                let Ok(text) = heapless::String::try_from(t.text.as_str()) else {
                    self.stats.text_dropped += 1;
                    continue;
                };
                if self.text_queue.len() >= self.config.camera_queue {
                    self.text_queue.pop_front();
                    self.stats.text_dropped += 1;
                }
                self.text_queue.push_back((
                    TextSighting {
                        text,
                        measurement: o.measurement,
                        stamp: self.now,
                    },
                    o.target,
                ));
            }
            self.text_buf = buf;
        }
        if now >= self.next_tag {
            self.next_tag = self
                .next_tag
                .saturating_add(self.config.tag_camera_period_us);
            let mut buf = std::mem::take(&mut self.tag_buf);
            self.tag_camera.observe(&self.scene, &pose, &mut buf);
            for o in &buf {
                if self.tag_queue.len() >= self.config.camera_queue {
                    self.tag_queue.pop_front();
                    self.stats.tags_dropped += 1;
                }
                self.tag_queue.push_back(TagSighting {
                    id: o.id,
                    measurement: o.measurement,
                    stamp: self.now,
                });
            }
            self.tag_buf = buf;
        }
    }

    /// Steps until at least `duration_us` more microseconds have passed.
    pub fn run_for(&mut self, duration_us: i64) {
        let end = self.now.saturating_add_micros(duration_us.max(0));
        while self.now < end {
            self.step();
        }
    }
}

impl Clock for Sim {
    fn now(&self) -> Timestamp {
        self.now
    }
}

impl Lidar for Sim {
    type Error = SimDeviceError;

    fn geometry(&self) -> ScanGeometry {
        self.lidar.config().geometry()
    }

    fn poll_scan(
        &mut self,
        readings: &mut [BeamReading],
    ) -> Result<Option<ScanHeader>, Self::Error> {
        let Some(stamp) = self.scan_stamp else {
            return Ok(None);
        };
        let n = self.scan.len();
        let Some(dst) = readings.get_mut(..n) else {
            return Err(SimDeviceError::BufferTooSmall {
                needed: n,
                available: readings.len(),
            });
        };
        dst.copy_from_slice(&self.scan);
        self.delivered_truth.clear();
        self.delivered_truth.extend_from_slice(&self.scan_truth);
        self.scan_stamp = None;
        Ok(Some(ScanHeader { stamp, beams: n }))
    }
}

impl TextCamera for Sim {
    type Error = SimDeviceError;

    fn poll_texts(&mut self, out: &mut [TextSighting]) -> Result<Polled, Self::Error> {
        let mut polled = Polled::default();
        self.last_text_truth.clear();
        let mut slots = out.iter_mut();
        for (sighting, target) in self.text_queue.drain(..) {
            if let Some(slot) = slots.next() {
                *slot = sighting;
                self.last_text_truth.push(target);
                polled.written += 1;
            } else {
                polled.dropped += 1;
            }
        }
        self.stats.text_dropped += polled.dropped as u64;
        Ok(polled)
    }
}

impl TagCamera for Sim {
    type Error = SimDeviceError;

    fn poll_tags(&mut self, out: &mut [TagSighting]) -> Result<Polled, Self::Error> {
        let mut polled = Polled::default();
        let mut slots = out.iter_mut();
        for sighting in self.tag_queue.drain(..) {
            if let Some(slot) = slots.next() {
                *slot = sighting;
                polled.written += 1;
            } else {
                polled.dropped += 1;
            }
        }
        self.stats.tags_dropped += polled.dropped as u64;
        Ok(polled)
    }
}

impl DifferentialBase for Sim {
    type Error = SimDeviceError;

    fn poll_odometry(&mut self) -> Result<Option<OdometrySample>, Self::Error> {
        Ok(self.odometry.take())
    }

    fn send_velocity(&mut self, command: VelocityCommand) -> Result<(), Self::Error> {
        if self.robot.set_command(command) {
            Ok(())
        } else {
            Err(SimDeviceError::InvalidCommand)
        }
    }
}

/// A §5.1-sized test world built in code: a 19.6 × 29.5 m store, its outer walls in ~1.2 m
/// pieces, six columns of ten shelves (aisles 2.4 m wide), 30 strings on posters on shelf
/// faces, and 45 people circling in the aisles with radius and speed uniform in (0, 1] (the
/// paper's obstacles). About 320 segments. Fixed by `seed`.
#[must_use]
pub fn benchmark_world(seed: u64) -> World {
    let (w, h) = (19.6f32, 29.5f32);
    let mut rng = SlamRng::from_seed(seed);
    let mut walls = Vec::new();
    let mut edge = |a: [f32; 2], b: [f32; 2]| {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let n = (len / 1.2).ceil().max(1.0) as usize;
        for i in 0..n {
            let s0 = i as f32 / n as f32;
            let s1 = (i + 1) as f32 / n as f32;
            let p = |s: f32| [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])];
            walls.push(Wall {
                a: p(s0),
                b: p(s1),
                height: 2.5,
            });
        }
    };
    edge([0.0, 0.0], [w, 0.0]);
    edge([w, 0.0], [w, h]);
    edge([w, h], [0.0, h]);
    edge([0.0, h], [0.0, 0.0]);
    let columns = [2.5f32, 5.5, 8.5, 11.5, 14.5, 17.5];
    let mut shelves = Vec::new();
    for (c, &x) in columns.iter().enumerate() {
        for k in 0..10 {
            shelves.push(Shelf {
                id: Some(format!("S{c}-{k}")),
                center: [x, 4.0 + 2.3 * k as f32],
                size: [2.0, 0.6],
                yaw: std::f32::consts::FRAC_PI_2,
                height: 1.6,
            });
        }
    }
    let mut posters = Vec::new();
    for i in 0..30 {
        let s = rng.below_u64(shelves.len() as u64) as usize;
        let Some(shelf) = shelves.get(s) else {
            continue;
        };
        // Shelf local +y is world −x (yaw π/2): pick a long face.
        let side = if rng.uniform() < 0.5 { 1.0f32 } else { -1.0 };
        let along = (rng.uniform() - 0.5) * 1.6;
        posters.push(Poster {
            position: [shelf.center[0] - side * 0.31, shelf.center[1] + along],
            height: 1.2,
            facing: if side > 0.0 {
                std::f32::consts::PI
            } else {
                0.0
            },
            letter_height: 0.05,
            text: vec![format!("text-{i:02}")],
        });
    }
    let aisles = [1.0f32, 4.0, 7.0, 10.0, 13.0, 16.0, 18.6];
    let mut people = Vec::new();
    for _ in 0..45 {
        let x = aisles
            .get(rng.below_u64(aisles.len() as u64) as usize)
            .copied()
            .unwrap_or(4.0);
        let y = 3.0 + rng.uniform() * 24.0;
        let radius = rng.uniform_open0();
        let speed = rng.uniform_open0() * if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
        let phase = rng.uniform() * std::f32::consts::TAU;
        people.push(Person {
            motion: Motion::Circle {
                center: [x, y],
                radius,
                speed,
                phase,
            },
            leg_radius: 0.06,
            leg_spacing: 0.25,
            height: 1.7,
        });
    }
    World {
        walls,
        shelves,
        posters,
        people,
        ..World::empty("benchmark", [0.0, 0.0, w, h], [1.2, 1.5, 0.0])
    }
}

/// A simple driving pattern for benchmarks and tests: forward at `speed` while the lidar's
/// front ±0.5 rad is clear beyond 0.9 m, else turn in place (left or right by which side is
/// more open).
#[must_use]
pub fn wander_command(
    geometry: &ScanGeometry,
    readings: &[BeamReading],
    speed: f32,
) -> VelocityCommand {
    let mut front = f32::INFINITY;
    let (mut left, mut right) = (0.0f32, 0.0f32);
    for (i, r) in readings.iter().enumerate() {
        let a = contextslam_core::geometry::wrap_angle(
            geometry.angle_min + geometry.angle_increment * i as f32,
        );
        let range = match r {
            BeamReading::Range(v) if v.is_finite() => *v,
            BeamReading::Range(_) => continue,
            BeamReading::NoReturn => geometry.max_range,
        };
        if a.abs() < 0.5 {
            front = front.min(range);
        } else if a > 0.5 && a < 1.6 {
            left += range;
        } else if a < -0.5 && a > -1.6 {
            right += range;
        }
    }
    if front > 0.9 {
        VelocityCommand {
            linear_mps: speed,
            angular_rps: 0.0,
        }
    } else {
        VelocityCommand {
            linear_mps: 0.0,
            angular_rps: if left >= right { 0.8 } else { -0.8 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults::FaultConfig;
    use crate::sensors::{LegibilityCameraConfig, PaperCameraConfig};

    fn drive_and_record(
        world: &World,
        config: SimConfig,
        seed: u64,
        seconds: i64,
    ) -> (Vec<u8>, Sim) {
        let mut sim = Sim::new(world, config, seed).unwrap();
        let geometry = sim.geometry();
        let mut readings = vec![BeamReading::NoReturn; config.lidar.beams];
        let mut texts = vec![TextSighting::default(); 64];
        let mut tags = [TagSighting {
            id: 0,
            measurement: contextslam_core::context_ekf::RangeBearing {
                range: 1.0,
                bearing: 0.0,
                sigma_range: 1.0,
                sigma_bearing: 1.0,
            },
            stamp: Timestamp(0),
        }; 16];
        let mut bytes = Vec::new();
        let rb = |bytes: &mut Vec<u8>, m: &contextslam_core::context_ekf::RangeBearing| {
            for v in [m.range, m.bearing, m.sigma_range, m.sigma_bearing] {
                bytes.extend_from_slice(&v.to_bits().to_le_bytes());
            }
        };
        let steps = seconds * 1_000_000 / config.physics_dt_us;
        for _ in 0..steps {
            sim.step();
            if let Some(h) = sim.poll_scan(&mut readings).unwrap() {
                bytes.extend_from_slice(&h.stamp.0.to_le_bytes());
                for r in &readings[..h.beams] {
                    match r {
                        BeamReading::Range(v) => {
                            bytes.extend_from_slice(&v.to_bits().to_le_bytes())
                        }
                        BeamReading::NoReturn => bytes.extend_from_slice(b"none"),
                    }
                }
                let cmd = wander_command(&geometry, &readings[..h.beams], 0.4);
                sim.send_velocity(cmd).unwrap();
            }
            let p = sim.poll_texts(&mut texts).unwrap();
            for t in &texts[..p.written] {
                bytes.extend_from_slice(t.text.as_bytes());
                bytes.extend_from_slice(&t.stamp.0.to_le_bytes());
                rb(&mut bytes, &t.measurement);
            }
            let p = sim.poll_tags(&mut tags).unwrap();
            for t in &tags[..p.written] {
                bytes.extend_from_slice(&t.id.to_le_bytes());
                rb(&mut bytes, &t.measurement);
            }
            if let Some(o) = sim.poll_odometry().unwrap() {
                bytes.extend_from_slice(&o.stamp.0.to_le_bytes());
                for v in [o.pose.x, o.pose.y, o.pose.theta] {
                    bytes.extend_from_slice(&v.to_bits().to_le_bytes());
                }
            }
        }
        (bytes, sim)
    }

    #[test]
    fn same_seed_same_streams_byte_for_byte() {
        let world = benchmark_world(3);
        let config = SimConfig {
            faults: FaultConfig {
                lidar_dropout_p: 0.05,
                nan_beam_p: 0.01,
                stale_stamp_p: 0.05,
                wheel_slip_p: 0.05,
                ..FaultConfig::default()
            },
            ..SimConfig::default()
        };
        let (a, sa) = drive_and_record(&world, config, 17, 20);
        let (b, sb) = drive_and_record(&world, config, 17, 20);
        assert!(a.len() > 100_000);
        assert!(a == b, "same seed, different streams");
        assert_eq!(sa.truth(), sb.truth());
        assert_eq!(sa.stats(), sb.stats());
        let (c, _) = drive_and_record(&world, config, 18, 20);
        assert!(a != c, "different seeds should differ");
        // The robot moved, and the odometry drifted from the truth.
        let t = sa.truth();
        let o = sa.odometry_pose();
        assert!((t.x - 1.2).hypot(t.y - 1.5) > 1.0);
        assert!((t.x - o.x).hypot(t.y - o.y) > 1e-4);
        let f = sa.stats().faults;
        assert!(
            f.dropped_scans > 0 && f.nan_beams > 0 && f.stale_scans > 0 && f.slip_intervals > 0
        );
    }

    #[test]
    fn rates_and_stamps() {
        let world = benchmark_world(1);
        let mut sim = Sim::new(&world, SimConfig::default(), 1).unwrap();
        let mut readings = vec![BeamReading::NoReturn; 360];
        let (mut scans, mut odoms) = (0, 0);
        let mut last = Timestamp(-1);
        for _ in 0..1000 {
            sim.step();
            if let Some(h) = sim.poll_scan(&mut readings).unwrap() {
                assert_eq!(h.stamp, sim.now());
                assert_eq!(h.beams, 360);
                assert!(h.stamp > last);
                last = h.stamp;
                scans += 1;
                assert_eq!(sim.last_scan_truth().len(), 360);
            }
            if sim.poll_odometry().unwrap().is_some() {
                odoms += 1;
            }
        }
        assert_eq!(sim.now(), Timestamp(10_000_000));
        assert_eq!(scans, 100);
        assert_eq!(odoms, 500);
        // A small buffer is an error and the scan stays pending.
        sim.run_for(100_000);
        let mut small = vec![BeamReading::NoReturn; 10];
        assert!(matches!(
            sim.poll_scan(&mut small),
            Err(SimDeviceError::BufferTooSmall {
                needed: 360,
                available: 10
            })
        ));
        assert!(sim.poll_scan(&mut readings).unwrap().is_some());
        // Legs are labelled in the ground truth somewhere along the way.
        let mut legs = 0;
        for _ in 0..100 {
            sim.run_for(100_000);
            sim.poll_scan(&mut readings).unwrap();
            legs += sim
                .last_scan_truth()
                .iter()
                .filter(|t| t.person().is_some())
                .count();
        }
        assert!(legs > 0);
        // NaN commands are rejected and counted.
        assert_eq!(
            sim.send_velocity(VelocityCommand {
                linear_mps: f32::NAN,
                angular_rps: 0.0
            }),
            Err(SimDeviceError::InvalidCommand)
        );
        assert_eq!(sim.stats().invalid_commands, 1);
    }

    #[test]
    fn stale_stamps_and_dropouts() {
        let world = benchmark_world(1);
        let config = SimConfig {
            faults: FaultConfig {
                stale_stamp_p: 1.0,
                stale_delay_us: 250_000,
                ..FaultConfig::default()
            },
            ..SimConfig::default()
        };
        let mut sim = Sim::new(&world, config, 1).unwrap();
        let mut readings = vec![BeamReading::NoReturn; 360];
        sim.run_for(100_000);
        let h = sim.poll_scan(&mut readings).unwrap().unwrap();
        assert_eq!(h.stamp, Timestamp(100_000 - 250_000));
        let config = SimConfig {
            faults: FaultConfig {
                lidar_dropout_p: 1.0,
                ..FaultConfig::default()
            },
            ..SimConfig::default()
        };
        let mut sim = Sim::new(&world, config, 1).unwrap();
        sim.run_for(1_000_000);
        assert!(sim.poll_scan(&mut readings).unwrap().is_none());
        assert_eq!(sim.stats().faults.dropped_scans, 10);
    }

    #[test]
    fn driving_into_a_wall_is_a_collision() {
        let mut world = benchmark_world(1);
        world.people.clear();
        let config = SimConfig {
            start: Some(Pose2::new(1.2, 1.5, std::f32::consts::PI)),
            ..SimConfig::default()
        };
        let mut sim = Sim::new(&world, config, 1).unwrap();
        sim.send_velocity(VelocityCommand {
            linear_mps: 0.4,
            angular_rps: 0.0,
        })
        .unwrap();
        sim.run_for(5_000_000);
        assert_eq!(sim.collisions(), 1);
        assert!(sim.truth().x >= 0.22 - 1e-3);
        assert!(sim.stats().blocked_steps > 0);
    }

    #[test]
    fn cameras_report_in_robot_frame_through_hal() {
        let mut world = benchmark_world(1);
        world.people.clear();
        let target = world.posters[0].clone();
        // Stand 1.5 m in front of the first poster, facing it.
        let (fs, fc) = target.facing.sin_cos();
        let start = Pose2::new(
            target.position[0] + 1.5 * fc,
            target.position[1] + 1.5 * fs,
            target.facing + std::f32::consts::PI,
        );
        for model in [
            TextCameraModel::Paper(PaperCameraConfig::default()),
            TextCameraModel::Legibility(LegibilityCameraConfig::default()),
        ] {
            let config = SimConfig {
                start: Some(start),
                text_camera: model,
                ..SimConfig::default()
            };
            let mut sim = Sim::new(&world, config, 5).unwrap();
            sim.run_for(200_000);
            let mut out = vec![TextSighting::default(); 8];
            let p = sim.poll_texts(&mut out).unwrap();
            let i = sim
                .last_text_truth()
                .iter()
                .position(|&t| sim.text_targets()[t].text == target.text[0])
                .unwrap();
            assert!(p.written >= 1);
            let m = out[i].measurement;
            assert!((m.range - 1.5).abs() < 0.15, "{m:?}");
            assert!(m.bearing.abs() < 0.1);
            assert_eq!(out[i].stamp, Timestamp(200_000));
        }
    }

    #[test]
    fn bad_configuration_is_an_error() {
        let world = benchmark_world(1);
        let bad = SimConfig {
            physics_dt_us: 0,
            ..SimConfig::default()
        };
        assert!(matches!(
            Sim::new(&world, bad, 1),
            Err(SimError::BadTiming { .. })
        ));
        let bad = SimConfig {
            start: Some(Pose2 {
                x: f32::NAN,
                y: 0.0,
                theta: 0.0,
            }),
            ..SimConfig::default()
        };
        assert_eq!(Sim::new(&world, bad, 1).unwrap_err(), SimError::BadStart);
        let bad = SimConfig {
            faults: FaultConfig {
                nan_beam_p: 2.0,
                ..FaultConfig::default()
            },
            ..SimConfig::default()
        };
        assert!(matches!(Sim::new(&world, bad, 1), Err(SimError::Faults(_))));
    }
}
