//! AprilTag detection on rendered shelf images at distances, angles, heights, blur and lighting
//! (issue 7's tag figures and tests): a product tag on a shelf face, rendered by the simulator
//! (`contextslam_sim::camera_image`) and found by Product Detection
//! ([`crate::product_detection`]).
//!
//! # The rig
//! One shelf (2.4 × 0.5 m, 1.8 m high) with one tag36h11 tag on its front face, its black
//! square [`PRODUCT_TAG_SIZE_M`] on a side, centred at `height`. The camera is one of the tag
//! camera's torso cameras ([`tag_camera_intrinsics`]: 640 × 480, 1.2 rad across) at the tag
//! camera's height, `distance` from the tag's centre on the floor plane and `angle` off the
//! tag's normal, aimed at the tag and then turned `offset` rad to the side, so the tag is seen
//! off the image centre as well as on it.
//!
//! # Scores
//! A tag is **detected** when a detection carries its id; any other id is a **wrong id**. Its
//! **position error** is the distance between the detection's centre (lifted with the pose
//! estimate) and the tag's true centre, its **facing error** the angle between the estimated and
//! true outward normals on the floor plane. Time per frame is the detector's alone (one
//! thread), rendering excluded.

use crate::product_detection::{
    ProductDetectionConfig, TagDetectionError, TagDetector, TagFamilyPrints,
};
use contextslam_core::geometry::wrap_angle;
use contextslam_sim::camera_image::{
    CameraPose, FontVec, NamedLook, RenderError, SceneRenderer, TagPrint, tag_camera_intrinsics,
};
use contextslam_sim::sensors::{TagCameraConfig, tag_targets};
use contextslam_sim::world::{PRODUCT_TAG_SIZE_M, ProductTag, Shelf, ShelfFace, World};
use std::time::Instant;
use thiserror::Error;

/// Errors of a trial.
#[derive(Debug, Error)]
pub enum TagTrialError {
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Detection failed.
    #[error(transparent)]
    Detect(#[from] TagDetectionError),
    /// The rig's tag could not be placed.
    #[error("rig: {0}")]
    Rig(String),
}

/// Where the camera stands in a trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagView {
    /// Distance from the tag's centre on the floor plane (m).
    pub distance_m: f32,
    /// Angle off the tag's normal (degrees).
    pub angle_deg: f32,
    /// The tag's height above the floor (m).
    pub height_m: f32,
    /// How far the camera is turned away from the tag (rad).
    pub offset_rad: f32,
}

/// One frame's outcome.
#[derive(Clone, Debug)]
pub struct TagImageResult {
    /// The tag's id.
    pub id: u32,
    /// Where the camera stood.
    pub view: TagView,
    /// The look's name.
    pub look: &'static str,
    /// Whether a detection carries the tag's id.
    pub detected: bool,
    /// Detections with another id.
    pub wrong_ids: usize,
    /// Position error of the detection (m).
    pub position_error_m: Option<f32>,
    /// Facing error of the detection (degrees).
    pub facing_error_deg: Option<f32>,
    /// Quads decoded, dropped as weak, dropped for their pose.
    pub decoded: usize,
    /// Dropped as weak.
    pub weak: usize,
    /// Dropped for their pose.
    pub bad_pose: usize,
    /// The detector's time (ms).
    pub detect_ms: f64,
    /// The frame, for a caller that wants to write it.
    pub image: image::RgbImage,
}

/// The rig's world: one shelf, one tag `id` at `height` on its front face.
fn rig(id: u32, height: f32) -> World {
    let mut w = World::empty("tag-rig", [-10.0, -10.0, 10.0, 10.0], [0.0, 0.0, 0.0]);
    w.shelves.push(Shelf {
        id: Some("S".to_owned()),
        center: [0.0, 0.0],
        size: [2.4, 0.5],
        yaw: 0.0,
        height: 1.8,
    });
    w.tags.push(ProductTag {
        id,
        product: "rig".to_owned(),
        shelf: "S".to_owned(),
        face: ShelfFace::Front,
        offset: 0.0,
        height,
    });
    w
}

/// Renders tag `id` at each view and look, and detects it (`font` draws the scene's text: the
/// rig has none).
///
/// # Errors
/// [`TagTrialError`] when the rig cannot be rendered or the detector fails.
pub fn tag_trials(
    detector: &mut TagDetector,
    font: &FontVec,
    prints: &TagFamilyPrints,
    id: u32,
    views: &[TagView],
    looks: &[NamedLook],
) -> Result<Vec<TagImageResult>, TagTrialError> {
    let k = tag_camera_intrinsics(&TagCameraConfig::default());
    let camera_height = TagCameraConfig::default().height_m;
    let print = |id| {
        prints.cells(id).map(|c| TagPrint {
            cells: c.cells,
            black_cells: c.black_cells,
            black: c.black,
        })
    };
    let mut out = Vec::new();
    let mut heights: Vec<f32> = views.iter().map(|v| v.height_m).collect();
    heights.sort_by(f32::total_cmp);
    heights.dedup();
    for height in heights {
        let world = rig(id, height);
        let mut scene = SceneRenderer::new(&world, font)?;
        scene.add_tags(&world, PRODUCT_TAG_SIZE_M, print)?;
        let target = *tag_targets(&world)
            .map_err(|e| TagTrialError::Rig(e.to_string()))?
            .first()
            .ok_or_else(|| TagTrialError::Rig("no tag".to_owned()))?;
        for v in views.iter().filter(|v| v.height_m == height) {
            let dir = target.facing + v.angle_deg.to_radians();
            let position = [
                target.position[0] + v.distance_m * dir.cos(),
                target.position[1] + v.distance_m * dir.sin(),
                camera_height,
            ];
            let pose = CameraPose {
                position,
                yaw: dir + std::f32::consts::PI + v.offset_rad,
                pitch: (target.position[2] - camera_height).atan2(v.distance_m),
            };
            for nl in looks {
                let frame = scene.render(&pose, &k, &nl.look)?;
                let t0 = Instant::now();
                let found = detector.detect_rgb(&frame.rgb, &k, &pose)?;
                let detect_ms = t0.elapsed().as_secs_f64() * 1e3;
                let mine = found.detections.iter().find(|d| d.id == id);
                let position_error_m = mine.map(|d| {
                    (0..3)
                        .map(|i| (d.position[i] - target.position[i]).powi(2))
                        .sum::<f32>()
                        .sqrt()
                });
                let facing_error_deg =
                    mine.map(|d| wrap_angle(d.facing - target.facing).abs().to_degrees());
                out.push(TagImageResult {
                    id,
                    view: *v,
                    look: nl.name,
                    detected: mine.is_some(),
                    wrong_ids: found.detections.iter().filter(|d| d.id != id).count(),
                    position_error_m,
                    facing_error_deg,
                    decoded: found.decoded,
                    weak: found.weak,
                    bad_pose: found.bad_pose,
                    detect_ms,
                    image: frame.rgb,
                });
            }
        }
    }
    Ok(out)
}

/// The detector the figures and tests use: [`ProductDetectionConfig::default`], whose tag size
/// is the simulator's.
///
/// # Errors
/// As [`TagDetector::new`].
pub fn default_detector() -> Result<TagDetector, TagDetectionError> {
    TagDetector::new(ProductDetectionConfig {
        tag_size_m: PRODUCT_TAG_SIZE_M,
        ..ProductDetectionConfig::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_detector_and_the_simulator_print_tags_at_one_size() {
        assert_eq!(
            ProductDetectionConfig::default().tag_size_m,
            PRODUCT_TAG_SIZE_M
        );
    }
}
