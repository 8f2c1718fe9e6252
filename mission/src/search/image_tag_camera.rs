//! `--perception images`: the simulator's geometric tag camera replaced by rendered frames in
//! which the AprilTag detector finds the product tags (Product Detection, §3.6.3), as the
//! paper's torso cameras do.
//!
//! Every [`ImageTagCameraConfig::period_us`] of simulated time the host renders one frame from
//! each of the tag camera's three torso cameras (`contextslam_sim::camera_image`: 640 × 480
//! pinholes, one ahead and one to each side, together spanning the tag camera's field of view,
//! at its height, tilted up by [`ImageTagCameraConfig::pitch_rad`] so tags from the bottom
//! shelf to 1.6 m are in view from 1 m), finds the tags in each
//! ([`crate::product_detection::TagDetector`], one thread) and hands their sightings, stamped
//! with the capture time, over [`ImageTagCameraConfig::latency_us`] later (a fixed latency in
//! simulated time, so a run stays a function of its seeds). Detection runs while the host
//! advances the simulation, never inside a tick.
//!
//! The shoppers are drawn where they are at the capture (`SceneRenderer::render_with_people`):
//! one standing in front of a shelf hides its tags.

use crate::product_detection::{
    ProductDetectionConfig, TagDetectionError, TagDetector, TagFamilyPrints,
};
use crate::search::delivery_queue::DeliveryQueue;
use contextslam_core::geometry::Pose2;
use contextslam_core::time::Timestamp;
use contextslam_hal::{CameraPose, PinholeIntrinsics, Polled, TagSighting};
use contextslam_sim::camera_image::{
    DEFAULT_FONT_PATH, Look, RenderError, SceneRenderer, TagPrint, load_font, tag_camera_intrinsics,
};
use contextslam_sim::sensors::TagCameraConfig;
use contextslam_sim::world::{PRODUCT_TAG_SIZE_M, World};
use serde::Serialize;
use std::time::Instant;

/// The image tag camera's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageTagCameraConfig {
    /// Time between frames (µs).
    pub period_us: i64,
    /// Capture-to-delivery latency (µs).
    pub latency_us: i64,
    /// Upward tilt of the cameras (rad).
    pub pitch_rad: f32,
}

impl Default for ImageTagCameraConfig {
    /// 2.5 frames/s per camera, 0.1 s latency, 0.35 rad tilt.
    fn default() -> Self {
        ImageTagCameraConfig {
            period_us: 400_000,
            latency_us: 100_000,
            pitch_rad: 0.35,
        }
    }
}

/// What the image tag camera did, for the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ImageTagCameraStats {
    /// Frames rendered and searched (three per capture).
    pub frames: u64,
    /// Tags delivered.
    pub tags: u64,
    /// Quads the library decoded.
    pub decoded: u64,
    /// Dropped as weak codes.
    pub weak: u64,
    /// Dropped for their pose.
    pub bad_pose: u64,
    /// Frames rendering or detection failed on.
    pub errors: u64,
    /// Mean render time per frame (ms).
    pub render_ms_mean: f64,
    /// Mean detection time per frame (ms).
    pub detect_ms_mean: f64,
}

/// Errors starting the image tag camera.
#[derive(Debug, thiserror::Error)]
pub enum ImageTagCameraError {
    /// The scene could not be built (font, world geometry, a tag without a print).
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The detector could not start.
    #[error(transparent)]
    Detector(#[from] TagDetectionError),
}

/// The rendered-image tag camera of one search.
pub struct ImageTagCamera {
    scene: SceneRenderer,
    detector: TagDetector,
    intrinsics: PinholeIntrinsics,
    /// The three cameras in the robot's base frame.
    in_base: [CameraPose; 3],
    config: ImageTagCameraConfig,
    next_capture_us: i64,
    queue: DeliveryQueue<TagSighting>,
    seed: u64,
    /// What it did.
    pub stats: ImageTagCameraStats,
}

impl ImageTagCamera {
    /// The camera for `world`; frames' noise seeded by `seed`.
    ///
    /// # Errors
    /// [`ImageTagCameraError`] when the font, the world's geometry, a tag's print or the
    /// detector fails.
    pub fn new(
        world: &World,
        config: ImageTagCameraConfig,
        seed: u64,
    ) -> Result<Self, ImageTagCameraError> {
        let font = load_font(std::path::Path::new(DEFAULT_FONT_PATH))?;
        let prints = TagFamilyPrints::tag36h11()?;
        let mut scene = SceneRenderer::new(world, &font)?;
        scene.add_tags(world, PRODUCT_TAG_SIZE_M, |id| {
            prints.cells(id).map(|c| TagPrint {
                cells: c.cells,
                black_cells: c.black_cells,
                black: c.black,
            })
        })?;
        let camera = TagCameraConfig::default();
        let detector = TagDetector::new(ProductDetectionConfig {
            tag_size_m: PRODUCT_TAG_SIZE_M,
            ..ProductDetectionConfig::default()
        })?;
        let third = camera.hfov_rad / 3.0;
        Ok(ImageTagCamera {
            scene,
            detector,
            intrinsics: tag_camera_intrinsics(&camera),
            in_base: [-third, 0.0, third].map(|yaw| CameraPose {
                position: [0.0, 0.0, camera.height_m],
                yaw,
                pitch: config.pitch_rad,
            }),
            config,
            next_capture_us: 0,
            queue: DeliveryQueue::default(),
            seed,
            stats: ImageTagCameraStats::default(),
        })
    }

    /// Called by the host after each physics step, with the people where they are now:
    /// captures and searches the three frames when they are due.
    pub fn step(&mut self, now_us: i64, truth: Pose2, people: &contextslam_sim::people::People) {
        if now_us < self.next_capture_us {
            return;
        }
        self.next_capture_us = now_us.saturating_add(self.config.period_us.max(1));
        let release = now_us.saturating_add(self.config.latency_us);
        let bodies: Vec<_> = people.bodies().collect();
        for (i, cam) in self.in_base.iter().enumerate() {
            let [x, y] = truth.transform_point([cam.position[0], cam.position[1]]);
            let world_pose = CameraPose {
                position: [x, y, cam.position[2]],
                yaw: truth.theta + cam.yaw,
                pitch: cam.pitch,
            };
            let look = Look {
                seed: self.seed ^ (now_us as u64) ^ ((i as u64) << 56),
                ..Look::default()
            };
            let t0 = Instant::now();
            let Ok(frame) =
                self.scene
                    .render_with_people(&world_pose, &self.intrinsics, &look, &bodies)
            else {
                self.stats.errors += 1;
                continue;
            };
            let render_ms = t0.elapsed().as_secs_f64() * 1e3;
            let t1 = Instant::now();
            let Ok(found) = self.detector.detect_rgb(&frame.rgb, &self.intrinsics, cam) else {
                self.stats.errors += 1;
                continue;
            };
            let detect_ms = t1.elapsed().as_secs_f64() * 1e3;
            let n = self.stats.frames as f64;
            self.stats.render_ms_mean = (self.stats.render_ms_mean * n + render_ms) / (n + 1.0);
            self.stats.detect_ms_mean = (self.stats.detect_ms_mean * n + detect_ms) / (n + 1.0);
            self.stats.frames += 1;
            self.stats.decoded += found.decoded as u64;
            self.stats.weak += found.weak as u64;
            self.stats.bad_pose += found.bad_pose as u64;
            for d in &found.detections {
                if let Some(sighting) = d.sighting(Timestamp(now_us), self.detector.config()) {
                    self.stats.tags += 1;
                    self.queue.push(release, sighting);
                }
            }
        }
    }

    /// The sightings released by `now_us`, into `out` from its start.
    pub fn poll(&mut self, now_us: i64, out: &mut [TagSighting]) -> Polled {
        self.queue.poll(now_us, out)
    }
}
