//! `--perception images`: the simulator's text camera replaced by rendered RGB-D frames read by
//! Tesseract, so the closed loop runs on Context Identification (§3.2) as a robot would, not on
//! the simulator's list of legible strings.
//!
//! Every [`ImageCameraConfig::period_us`] of simulated time the host renders a frame from the
//! robot's true pose (`contextslam_sim::camera_image`: the legibility camera's 1280 × 960
//! pinhole at its height, tilted up by [`ImageCameraConfig::pitch_rad`] so a sign 2.7 m up is in
//! view from 2 m on), reads it with Tesseract and keeps the dictionary's strings with their
//! points ([`crate::context_identification::identify`]). Their sightings, stamped with the
//! capture time, are delivered [`ImageCameraConfig::latency_us`] later — a fixed latency in
//! simulated time, so the run stays a function of its seeds however long OCR takes on the
//! machine. OCR runs while the host advances the simulation (between the mission's ticks), so
//! it never counts in a tick's compute: on a robot it runs on a thread of its own, as the
//! filter does.
//!
//! The shoppers are drawn where they are at the capture (`SceneRenderer::render_with_people`),
//! so one between the camera and a sign hides it. Not drawn: product tags (the image tag
//! camera, `search::image_tag_camera`, renders frames of its own with them).

use crate::context_identification::{IdentificationConfig, OcrError, TesseractReader, identify};
use crate::search::delivery_queue::DeliveryQueue;
use contextslam_core::geometry::Pose2;
use contextslam_core::time::Timestamp;
use contextslam_hal::{CameraPose, PinholeIntrinsics, Polled, TextSighting};
use contextslam_sim::camera_image::{
    DEFAULT_FONT_PATH, Look, RenderError, SceneRenderer, legibility_intrinsics, load_font,
};
use contextslam_sim::sensors::LegibilityCameraConfig;
use contextslam_sim::world::World;
use serde::Serialize;
use std::time::Instant;

/// The image camera's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageCameraConfig {
    /// Time between frames (µs).
    pub period_us: i64,
    /// Capture-to-delivery latency (µs).
    pub latency_us: i64,
    /// Upward tilt of the camera (rad).
    pub pitch_rad: f32,
}

impl Default for ImageCameraConfig {
    /// 2 frames/s (Tesseract's pace on a robot's computer), 0.4 s latency, 0.3 rad tilt.
    fn default() -> Self {
        ImageCameraConfig {
            period_us: 500_000,
            latency_us: 400_000,
            pitch_rad: 0.3,
        }
    }
}

/// What the image camera did, for the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ImageCameraStats {
    /// Frames rendered and read.
    pub frames: u64,
    /// Lines OCR read, over all frames.
    pub lines: u64,
    /// Strings kept by the dictionary and delivered.
    pub strings: u64,
    /// Lines the dictionary (or the confidence) rejected.
    pub rejected: u64,
    /// Kept lines perhaps cut by the image's edge or an occluder.
    pub cut: u64,
    /// Kept lines without depth.
    pub no_depth: u64,
    /// Frames OCR failed on.
    pub errors: u64,
    /// Views of oblique boards read besides the frames (`plane_rectification`).
    pub views: u64,
    /// Mean render time (ms).
    pub render_ms_mean: f64,
    /// Mean Tesseract time (ms).
    pub ocr_ms_mean: f64,
}

/// The rendered-image text camera of one search.
pub struct ImageTextCamera {
    scene: SceneRenderer,
    reader: TesseractReader,
    intrinsics: PinholeIntrinsics,
    /// The camera in the robot's base frame (strings are lifted there).
    in_base: CameraPose,
    config: ImageCameraConfig,
    ident: IdentificationConfig,
    dictionary: Vec<&'static str>,
    next_capture_us: i64,
    queue: DeliveryQueue<TextSighting>,
    seed: u64,
    /// What it did.
    pub stats: ImageCameraStats,
}

/// Errors starting the image camera.
#[derive(Debug, thiserror::Error)]
pub enum ImageCameraError {
    /// The scene could not be built (font, world geometry).
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Tesseract could not start.
    #[error(transparent)]
    Ocr(#[from] OcrError),
}

impl ImageTextCamera {
    /// The camera for `world`, keeping strings of `dictionary`; frames' noise seeded by `seed`.
    ///
    /// # Errors
    /// [`ImageCameraError`] when the font, the world's geometry or Tesseract fails.
    pub fn new(
        world: &World,
        dictionary: Vec<&'static str>,
        config: ImageCameraConfig,
        seed: u64,
    ) -> Result<Self, ImageCameraError> {
        let font = load_font(std::path::Path::new(DEFAULT_FONT_PATH))?;
        let camera = LegibilityCameraConfig::default();
        Ok(ImageTextCamera {
            scene: SceneRenderer::new(world, &font)?,
            reader: TesseractReader::new(None)?,
            intrinsics: legibility_intrinsics(&camera),
            in_base: CameraPose {
                position: [0.0, 0.0, camera.height_m],
                yaw: 0.0,
                pitch: config.pitch_rad,
            },
            config,
            ident: IdentificationConfig::default(),
            dictionary,
            next_capture_us: 0,
            queue: DeliveryQueue::default(),
            seed,
            stats: ImageCameraStats::default(),
        })
    }

    /// Called by the host after each physics step, with the people where they are now:
    /// captures and reads a frame when one is due.
    pub fn step(&mut self, now_us: i64, truth: Pose2, people: &contextslam_sim::people::People) {
        if now_us < self.next_capture_us {
            return;
        }
        self.next_capture_us = now_us.saturating_add(self.config.period_us.max(1));
        let world_pose = CameraPose {
            position: [truth.x, truth.y, self.in_base.position[2]],
            yaw: truth.theta,
            pitch: self.in_base.pitch,
        };
        let look = Look {
            seed: self.seed ^ (now_us as u64),
            ..Look::default()
        };
        let t0 = Instant::now();
        let Ok(frame) = self.scene.render_with_people(
            &world_pose,
            &self.intrinsics,
            &look,
            &people.bodies().collect::<Vec<_>>(),
        ) else {
            self.stats.errors += 1;
            return;
        };
        let render_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = Instant::now();
        let words = match self.reader.read_rgbd(
            &frame.rgb,
            &frame.depth,
            &self.intrinsics,
            &self.in_base,
            &self.ident,
        ) {
            Ok(w) => w,
            Err(_) => {
                self.stats.errors += 1;
                return;
            }
        };
        let ocr_ms = t1.elapsed().as_secs_f64() * 1e3;
        let Ok(found) = identify(
            &words,
            &frame.depth,
            &self.intrinsics,
            &self.in_base,
            &self.dictionary,
            &self.ident,
        ) else {
            self.stats.errors += 1;
            return;
        };
        let n = self.stats.frames as f64;
        self.stats.render_ms_mean = (self.stats.render_ms_mean * n + render_ms) / (n + 1.0);
        self.stats.ocr_ms_mean = (self.stats.ocr_ms_mean * n + ocr_ms) / (n + 1.0);
        self.stats.frames += 1;
        self.stats.views = self.reader.views_read();
        self.stats.lines += found.lines as u64;
        self.stats.rejected += found.rejected as u64;
        self.stats.no_depth += found.no_depth as u64;
        self.stats.cut += found.cut as u64;
        let release = now_us.saturating_add(self.config.latency_us);
        for o in &found.observations {
            if let Some(s) = o.sighting(Timestamp(now_us), &self.ident) {
                self.stats.strings += 1;
                self.queue.push(release, s);
            }
        }
    }

    /// The sightings released by `now_us`, into `out` from its start.
    pub fn poll(&mut self, now_us: i64, out: &mut [TextSighting]) -> Polled {
        self.queue.poll(now_us, out)
    }
}
