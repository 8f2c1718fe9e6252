//! What the mission loop runs on: the robot's devices (the HAL traits) and a way to let time
//! pass. On a robot, [`RobotHost::wait_until`] sleeps; in the simulator ([`SimHost`]) it steps
//! the physics and lets the referee look after every step.

use contextslam_core::time::Timestamp;
use contextslam_hal::{Clock, DifferentialBase, Lidar, TagCamera, TextCamera};

/// Something the user should hear about.
#[derive(Clone, Debug, PartialEq)]
pub enum MissionEvent {
    /// A list item was found: its index, the tag that showed it, the product, when (s).
    ProductFound {
        /// Index in the list.
        item: usize,
        /// The tag seen.
        tag: u32,
        /// The product on the tag.
        product: String,
        /// Time from the start (s).
        time_s: f64,
    },
    /// The action-deliberation state changed (its name).
    State(&'static str),
}

/// The robot as the mission loop sees it.
pub trait RobotHost: Lidar + DifferentialBase + TextCamera + TagCamera + Clock {
    /// Lets time pass until `t` (a robot sleeps; the simulator steps its physics).
    fn wait_until(&mut self, t: Timestamp);
    /// Tells the user (and, in the simulator, the referee) what happened.
    fn notify(&mut self, event: &MissionEvent);
}

#[cfg(feature = "sim")]
pub use sim_host::SimHost;

#[cfg(feature = "sim")]
mod sim_host {
    use super::{MissionEvent, RobotHost};
    use contextslam_core::laser_scan::{BeamReading, ScanGeometry};
    use contextslam_core::time::Timestamp;
    use contextslam_hal::{
        Clock, DifferentialBase, Lidar, OdometrySample, Polled, ScanHeader, TagCamera, TagSighting,
        TextCamera, TextSighting, VelocityCommand,
    };
    use contextslam_sim::search_judge::SearchJudge;
    use contextslam_sim::sim::{Sim, SimDeviceError};
    use contextslam_sim::world::World;

    /// The simulator with its referee. Everything the mission sees goes through the HAL
    /// traits; the referee reads the truth.
    pub struct SimHost {
        /// The simulator.
        pub sim: Sim,
        /// Its world.
        pub world: World,
        /// The referee.
        pub judge: SearchJudge,
        /// The true path, every 100 ms: (time µs, x, y, θ).
        pub truth: Vec<(i64, f32, f32, f32)>,
        /// Silence the lidar from this time on (µs): a fault for the tests.
        pub lidar_dies_at_us: Option<i64>,
        /// Print what the user is told.
        pub print_events: bool,
        /// `--realtime`: the wall-clock instant and simulated time (µs) the pacing counts
        /// from; simulated time is then never ahead of the wall clock (for watching `--live`).
        /// The mission's results do not change: the loop waits for each filter answer anyway.
        pub pace_from: Option<(std::time::Instant, i64)>,
        /// `--perception images`: the text camera of rendered frames and OCR, in place of the
        /// simulator's geometric one.
        #[cfg(feature = "ocr")]
        pub image_text: Option<crate::search::image_text_camera::ImageTextCamera>,
        /// `--perception images`: the tag camera of rendered frames and the AprilTag detector,
        /// in place of the simulator's geometric one.
        #[cfg(feature = "apriltag")]
        pub image_tags: Option<crate::search::image_tag_camera::ImageTagCamera>,
        next_truth: i64,
    }

    impl SimHost {
        /// A host for `sim` in `world`, refereed by `judge`.
        #[must_use]
        pub fn new(sim: Sim, world: World, judge: SearchJudge) -> SimHost {
            SimHost {
                sim,
                world,
                judge,
                truth: Vec::new(),
                lidar_dies_at_us: None,
                print_events: false,
                pace_from: None,
                #[cfg(feature = "ocr")]
                image_text: None,
                #[cfg(feature = "apriltag")]
                image_tags: None,
                next_truth: 0,
            }
        }
    }

    impl Clock for SimHost {
        fn now(&self) -> Timestamp {
            self.sim.now()
        }
    }

    impl Lidar for SimHost {
        type Error = SimDeviceError;
        fn geometry(&self) -> ScanGeometry {
            self.sim.geometry()
        }
        fn poll_scan(
            &mut self,
            readings: &mut [BeamReading],
        ) -> Result<Option<ScanHeader>, Self::Error> {
            let scan = self.sim.poll_scan(readings)?;
            let dead = self
                .lidar_dies_at_us
                .is_some_and(|t| self.sim.time().micros() >= t);
            Ok(if dead { None } else { scan })
        }
    }

    impl DifferentialBase for SimHost {
        type Error = SimDeviceError;
        fn poll_odometry(&mut self) -> Result<Option<OdometrySample>, Self::Error> {
            self.sim.poll_odometry()
        }
        fn send_velocity(&mut self, command: VelocityCommand) -> Result<(), Self::Error> {
            self.sim.send_velocity(command)
        }
    }

    impl TextCamera for SimHost {
        type Error = SimDeviceError;
        fn poll_texts(&mut self, out: &mut [TextSighting]) -> Result<Polled, Self::Error> {
            #[cfg(feature = "ocr")]
            if let Some(camera) = &mut self.image_text {
                // The geometric camera's sightings are drained and dropped.
                self.sim.poll_texts(out)?;
                return Ok(camera.poll(self.sim.time().micros(), out));
            }
            self.sim.poll_texts(out)
        }
    }

    impl TagCamera for SimHost {
        type Error = SimDeviceError;
        fn poll_tags(&mut self, out: &mut [TagSighting]) -> Result<Polled, Self::Error> {
            #[allow(unused_mut)]
            let mut polled = self.sim.poll_tags(out)?;
            #[cfg(feature = "apriltag")]
            if let Some(camera) = &mut self.image_tags {
                // The geometric camera's sightings (just polled) are dropped.
                polled = camera.poll(self.sim.time().micros(), out);
            }
            for s in out.iter().take(polled.written) {
                self.judge.tag_delivered(s.id);
            }
            Ok(polled)
        }
    }

    /// The bare simulator as a robot: time passes by its physics steps, and nobody referees
    /// (the relocalization trials, which judge by the truth themselves).
    impl RobotHost for Sim {
        fn wait_until(&mut self, t: Timestamp) {
            // Bounded: the clock advances one physics step per pass.
            while self.time() < t {
                self.step();
            }
        }

        fn notify(&mut self, _event: &MissionEvent) {}
    }

    impl RobotHost for SimHost {
        fn wait_until(&mut self, t: Timestamp) {
            // Bounded: the clock advances one physics step per pass.
            while self.sim.time() < t {
                self.sim.step();
                self.judge.observe(&self.sim, &self.world);
                let now = self.sim.time().micros();
                #[cfg(feature = "ocr")]
                if let Some(camera) = &mut self.image_text {
                    camera.step(now, self.sim.truth(), self.sim.people());
                }
                #[cfg(feature = "apriltag")]
                if let Some(camera) = &mut self.image_tags {
                    camera.step(now, self.sim.truth(), self.sim.people());
                }
                if now >= self.next_truth {
                    self.next_truth = now + 100_000;
                    let p = self.sim.truth();
                    self.truth.push((now, p.x, p.y, p.theta));
                }
            }
            if let Some((wall0, sim0)) = self.pace_from {
                let ahead = std::time::Duration::from_micros(
                    u64::try_from(self.sim.time().micros().saturating_sub(sim0)).unwrap_or(0),
                );
                if let Some(wait) = ahead.checked_sub(wall0.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
        }

        fn notify(&mut self, event: &MissionEvent) {
            if let MissionEvent::ProductFound {
                item, tag, time_s, ..
            } = event
            {
                self.judge.report_found(*item, *tag, *time_s);
            }
            if self.print_events
                && let MissionEvent::ProductFound {
                    product, time_s, ..
                } = event
            {
                println!("found {product} at t = {time_s:.1} s");
            }
        }
    }
}
