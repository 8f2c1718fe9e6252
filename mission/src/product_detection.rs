//! Product Detection (§3.6.3) on camera images: the paper's AprilTags on the shelves, found in
//! an RGB image, decoded (tag36h11) and located from their known size and the camera's
//! intrinsics and pose, as the [`TagSighting`]s the mission consumes.
//!
//! # The pipeline
//! [`TagDetector::detect`] takes a grayscale image (or [`TagDetector::detect_rgb`] an RGB one),
//! the camera's [`PinholeIntrinsics`] and its [`CameraPose`] in the robot's base frame.
//! `kornia-apriltag` (a pure-Rust port of the AprilRobotics detector: adaptive threshold, union
//! find, quad fitting on a 2× decimated image, edge refinement and decoding at full resolution)
//! finds the quads and their codes; it runs in a one-thread rayon pool of this detector's own,
//! so a detection costs one core and never competes with the control tick's threads.
//! `kornia-3d`'s planar pose (homography, then orthogonal iteration) gives each tag's rotation
//! and translation in the camera's optical frame from the four corners and the tag's size.
//!
//! # What is kept
//! A decoded quad is kept when its code is within [`ProductDetectionConfig::max_hamming`] bits
//! of a tag36h11 code, its decision margin is at least
//! [`ProductDetectionConfig::min_decision_margin`], its pose puts the tag in front of the
//! camera with its printed side towards it, and the four corners reproject within
//! [`ProductDetectionConfig::max_reprojection_px`] (root mean square). Each kept tag becomes a
//! [`TagDetection`]: id, corners, the tag's centre and outward normal in the base frame.
//!
//! # Noise for the filter
//! [`TagDetection::sighting`] turns the centre into a range and bearing on the floor plane,
//! with σ_r = `sigma_range_base + sigma_range_per_m2 · z²` (a planar pose's depth error grows
//! with the square of the depth, as for stereo and RGB-D) and a fixed σ_θ.
//!
//! # The printed pattern
//! [`TagFamilyPrints`] draws a tag36h11 id as printed (the codebook and bit layout of the
//! library that decodes it), for the simulator to render, and for a user to check a print.

use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::time::Timestamp;
use contextslam_hal::{CameraPose, PinholeIntrinsics, TagSighting};
use image::{GrayImage, RgbImage};
use kornia_apriltag::family::{TagFamily, TagFamilyKind};
use kornia_apriltag::{AprilTagDecoder, DecodeTagsConfig};
use kornia_image::{Image, ImageSize};
use thiserror::Error;

/// Errors of Product Detection.
#[derive(Debug, Error)]
pub enum TagDetectionError {
    /// A configuration field out of its range.
    #[error("product detection configuration: `{field}` = {value}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f32,
        /// What it must be.
        reason: &'static str,
    },
    /// Intrinsics that describe no camera, or that do not match the image.
    #[error("camera intrinsics {k:?} for a {width}×{height} image")]
    Intrinsics {
        /// The intrinsics.
        k: PinholeIntrinsics,
        /// The image's width.
        width: u32,
        /// The image's height.
        height: u32,
    },
    /// The detector library refused the image or its set-up.
    #[error("AprilTag detector: {0}")]
    Detector(String),
    /// The one-thread pool could not be made.
    #[error("AprilTag detector thread pool: {0}")]
    Pool(String),
}

/// What is kept of a decoded quad, and the noise of a kept tag.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProductDetectionConfig {
    /// Edge of a tag's black square (m), as printed: what the pose is scaled by.
    pub tag_size_m: f32,
    /// Most bits a code may differ from a tag36h11 code (0..=3; the family's codes are ≥ 11
    /// apart, so up to 3 corrected bits cannot confuse two tags... but every corrected bit
    /// lets more noise through as a tag: 2 is the library's default).
    pub max_hamming: u8,
    /// Least decision margin (the mean contrast of the weakest bits, on the 0–255 scale).
    pub min_decision_margin: f32,
    /// Largest root-mean-square corner reprojection error of the pose (px).
    pub max_reprojection_px: f32,
    /// Decimation of the image quads are searched in (1..=4; AprilTag's `quad_decimate`).
    /// Codes are always read at full resolution. 1 (the default) finds tags that 2 loses: on
    /// the rendered rig (`examples/apriltag_images.rs`, 0.5–1.5 m, every angle, height and
    /// look) 91.8 % with a threshold split of 0.5, against 86.2 % at decimation 2 (and 74.4 %
    /// with kornia's defaults, 2 and 0.33), for 19 ms a frame against 6 (3.8).
    pub decimate: u8,
    /// Where the adaptive threshold splits each tile's darkest and brightest pixel (0..1; 0.5,
    /// the default, is AprilTag's midpoint; kornia's 0.33 loses blurred and oblique tags on the
    /// rig: 84.2 % at decimation 1).
    pub threshold_split: f32,
    /// σ_r at zero depth (m).
    pub sigma_range_base: f32,
    /// Growth of σ_r with the square of the depth (1/m).
    pub sigma_range_per_m2: f32,
    /// σ_θ (rad).
    pub sigma_bearing: f32,
}

impl Default for ProductDetectionConfig {
    fn default() -> Self {
        ProductDetectionConfig {
            tag_size_m: 0.1,
            max_hamming: 2,
            min_decision_margin: 25.0,
            max_reprojection_px: 2.0,
            decimate: 1,
            threshold_split: 0.5,
            sigma_range_base: 0.01,
            sigma_range_per_m2: 0.01,
            sigma_bearing: 0.01,
        }
    }
}

impl ProductDetectionConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`TagDetectionError::Config`] for the first field out of range.
    pub fn validate(&self) -> Result<(), TagDetectionError> {
        let bad = |field, value, reason| {
            Err(TagDetectionError::Config {
                field,
                value,
                reason,
            })
        };
        if !(self.tag_size_m.is_finite() && self.tag_size_m > 0.0 && self.tag_size_m <= 2.0) {
            return bad("tag_size_m", self.tag_size_m, "must be in (0, 2] m");
        }
        if self.max_hamming > 3 {
            return bad(
                "max_hamming",
                f32::from(self.max_hamming),
                "must be 0..=3 (tag36h11 codes are 11 bits apart)",
            );
        }
        if !(self.min_decision_margin.is_finite() && self.min_decision_margin >= 0.0) {
            return bad(
                "min_decision_margin",
                self.min_decision_margin,
                "must be finite and ≥ 0",
            );
        }
        if !(self.max_reprojection_px.is_finite() && self.max_reprojection_px > 0.0) {
            return bad(
                "max_reprojection_px",
                self.max_reprojection_px,
                "must be finite and > 0",
            );
        }
        if !(1..=4).contains(&self.decimate) {
            return bad("decimate", f32::from(self.decimate), "must be 1..=4");
        }
        if !(self.threshold_split > 0.0 && self.threshold_split < 1.0) {
            return bad("threshold_split", self.threshold_split, "must be in (0, 1)");
        }
        for (field, v) in [
            ("sigma_range_base", self.sigma_range_base),
            ("sigma_range_per_m2", self.sigma_range_per_m2),
            ("sigma_bearing", self.sigma_bearing),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 10.0) {
                return bad(field, v, "must be in (0, 10)");
            }
        }
        Ok(())
    }
}

/// One tag found in an image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagDetection {
    /// The tag36h11 id.
    pub id: u32,
    /// Bits corrected.
    pub hamming: u8,
    /// The decoder's decision margin.
    pub decision_margin: f32,
    /// The corners in the image (px): the printed tag's top right, bottom right, bottom left
    /// and top left, as seen from its front.
    pub corners: [[f32; 2]; 4],
    /// The tag's centre in the optical frame (m): its z is the depth.
    pub center_optical: [f32; 3],
    /// The tag's centre in the camera pose's parent frame (the robot's base) (m).
    pub position: [f32; 3],
    /// Heading of the tag's outward normal in the parent frame (rad).
    pub facing: f32,
    /// Root-mean-square corner reprojection error of the pose (px).
    pub reprojection_px: f32,
}

impl TagDetection {
    /// As the filter's range-bearing sighting on the floor plane; `None` for a tag on the
    /// robot's own vertical axis.
    #[must_use]
    pub fn sighting(&self, stamp: Timestamp, cfg: &ProductDetectionConfig) -> Option<TagSighting> {
        let z = self.center_optical[2];
        Some(TagSighting {
            id: self.id,
            measurement: RangeBearing::of_point(
                self.position[0],
                self.position[1],
                cfg.sigma_range_base + cfg.sigma_range_per_m2 * z * z,
                cfg.sigma_bearing,
            )?,
            stamp,
        })
    }
}

/// What one image gave.
///
/// Invariant: every decoded quad is kept, weak or of a bad pose:
/// `decoded == detections.len() + weak + bad_pose`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TagsFound {
    /// The tags kept.
    pub detections: Vec<TagDetection>,
    /// Quads the library decoded.
    pub decoded: usize,
    /// Of them, dropped for too many corrected bits or too small a decision margin.
    pub weak: usize,
    /// Dropped for a pose behind the camera, seen from the back, or off its corners.
    pub bad_pose: usize,
}

impl TagsFound {
    /// Whether the invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.decoded == self.detections.len() + self.weak + self.bad_pose
    }
}

/// The smallest image side searched (px): a tag36h11 print is 10 cells across, and below a
/// pixel per cell nothing can be decoded. A smaller image has no tags.
pub const MIN_SIDE_PX: u32 = 10;

/// The AprilTag detector with its decoder (kept per image size) and its one-thread pool.
pub struct TagDetector {
    config: ProductDetectionConfig,
    decoder: Option<(ImageSize, AprilTagDecoder)>,
    pool: rayon::ThreadPool,
}

impl std::fmt::Debug for TagDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TagDetector")
            .field("config", &self.config)
            .field("decoder_size", &self.decoder.as_ref().map(|(s, _)| *s))
            .finish_non_exhaustive()
    }
}

fn detector_error(e: impl std::fmt::Display) -> TagDetectionError {
    TagDetectionError::Detector(e.to_string())
}

impl TagDetector {
    /// A tag36h11 detector.
    ///
    /// # Errors
    /// [`TagDetectionError::Config`] for a bad configuration; [`TagDetectionError::Pool`] when
    /// its thread cannot start.
    pub fn new(config: ProductDetectionConfig) -> Result<Self, TagDetectionError> {
        config.validate()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(|_| "apriltag".to_owned())
            .build()
            .map_err(|e| TagDetectionError::Pool(e.to_string()))?;
        Ok(TagDetector {
            config,
            decoder: None,
            pool,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &ProductDetectionConfig {
        &self.config
    }

    /// [`TagDetector::detect`] on an RGB image (its luma).
    ///
    /// # Errors
    /// As [`TagDetector::detect`].
    pub fn detect_rgb(
        &mut self,
        rgb: &RgbImage,
        k: &PinholeIntrinsics,
        pose: &CameraPose,
    ) -> Result<TagsFound, TagDetectionError> {
        let gray = image::imageops::grayscale(rgb);
        self.detect(&gray, k, pose)
    }

    /// The tags in `gray`, taken by a camera with intrinsics `k` at `pose`.
    ///
    /// # Errors
    /// [`TagDetectionError::Intrinsics`] when `k` is not valid or not the image's size;
    /// [`TagDetectionError::Detector`] when the library refuses the image.
    pub fn detect(
        &mut self,
        gray: &GrayImage,
        k: &PinholeIntrinsics,
        pose: &CameraPose,
    ) -> Result<TagsFound, TagDetectionError> {
        let (width, height) = gray.dimensions();
        if !k.is_valid() || k.width != width || k.height != height {
            return Err(TagDetectionError::Intrinsics {
                k: *k,
                width,
                height,
            });
        }
        if width < MIN_SIDE_PX || height < MIN_SIDE_PX {
            // No tag fits (and the library refuses images below its 4-px tile).
            return Ok(TagsFound::default());
        }
        let size = ImageSize {
            width: width as usize,
            height: height as usize,
        };
        let image = Image::<u8, 1>::new(size, gray.as_raw().clone()).map_err(detector_error)?;
        let decoder = match &mut self.decoder {
            Some((s, d)) if *s == size => d,
            slot => {
                let mut family = TagFamily::tag36_h11().map_err(detector_error)?;
                family
                    .set_max_hamming(self.config.max_hamming)
                    .map_err(detector_error)?;
                let mut cfg =
                    DecodeTagsConfig::new(vec![TagFamilyKind::Custom(std::sync::Arc::new(family))])
                        .map_err(detector_error)?;
                // `new` sets the smallest tag searched for at its own decimation of 2.
                cfg.min_tag_width =
                    (cfg.min_tag_width * 2 / usize::from(self.config.decimate)).max(3);
                cfg.downscale_factor = usize::from(self.config.decimate);
                cfg.threshold_split = self.config.threshold_split;
                let d = AprilTagDecoder::new(cfg, size).map_err(detector_error)?;
                &mut slot.insert((size, d)).1
            }
        };
        decoder.clear();
        let raw = self
            .pool
            .install(|| decoder.decode(&image))
            .map_err(detector_error)?;
        let camera = kornia_3d::camera::PinholeCamera {
            fx: f64::from(k.fx),
            fy: f64::from(k.fy),
            cx: f64::from(k.cx),
            cy: f64::from(k.cy),
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
        };
        let cfg = &self.config;
        let mut found = TagsFound {
            decoded: raw.len(),
            ..TagsFound::default()
        };
        for d in &raw {
            if d.hamming > cfg.max_hamming || d.decision_margin < cfg.min_decision_margin {
                found.weak += 1;
                continue;
            }
            let corners = d.quad.corners.map(|c| [c.x, c.y]);
            match tag_pose(&camera, &corners, cfg.tag_size_m, pose) {
                Some((center_optical, position, facing, reprojection_px))
                    if reprojection_px <= cfg.max_reprojection_px =>
                {
                    found.detections.push(TagDetection {
                        id: u32::from(d.id),
                        hamming: d.hamming,
                        decision_margin: d.decision_margin,
                        corners,
                        center_optical,
                        position,
                        facing,
                        reprojection_px,
                    });
                }
                _ => found.bad_pose += 1,
            }
        }
        found.detections.sort_by_key(|t| t.id);
        Ok(found)
    }
}

/// The tag's centre (optical and parent frames), outward normal heading in the parent frame and
/// RMS reprojection error, from its corners (TR, BR, BL, TL); `None` when the pose puts the
/// tag behind the camera, shows its back, or is not finite.
fn tag_pose(
    camera: &kornia_3d::camera::PinholeCamera,
    corners: &[[f32; 2]; 4],
    tag_size_m: f32,
    pose: &CameraPose,
) -> Option<([f32; 3], [f32; 3], f32, f32)> {
    use kornia_algebra::{Vec2F64, Vec3F64};
    let s = 0.5 * f64::from(tag_size_m);
    // The tag's frame: x right and y down as printed, z into the tag; corners TR, BR, BL, TL.
    let object = [
        Vec3F64::new(s, -s, 0.0),
        Vec3F64::new(s, s, 0.0),
        Vec3F64::new(-s, s, 0.0),
        Vec3F64::new(-s, -s, 0.0),
    ];
    let image = corners.map(|c| Vec2F64::new(f64::from(c[0]), f64::from(c[1])));
    let pair = kornia_3d::pose::estimate_planar_pose(&object, &image, camera, 50).ok()?;
    let best = pair.best;
    if !best.error.is_finite() {
        return None;
    }
    let t = best.pose.translation;
    let r = best.pose.rotation.to_cols_array();
    // Column 2 of the rotation is the tag's z (into the tag) in the optical frame. The printed
    // side faces the camera when that axis points away from it, along the line of sight `t`.
    let into = [r[6], r[7], r[8]];
    let printed_side_seen = into[0] * t.x + into[1] * t.y + into[2] * t.z > 0.0;
    let in_front = object.iter().all(|p| best.pose.transform_point(p).z > 0.0);
    if !(in_front && printed_side_seen && t.z > 0.0) {
        return None;
    }
    let center_optical = [t.x as f32, t.y as f32, t.z as f32];
    let position = pose.to_parent(center_optical);
    let origin = pose.to_parent([0.0, 0.0, 0.0]);
    let n = pose.to_parent([-into[0] as f32, -into[1] as f32, -into[2] as f32]);
    let facing = (n[1] - origin[1]).atan2(n[0] - origin[0]);
    let reprojection_px = (best.error / 4.0).sqrt() as f32;
    let finite = position.iter().all(|v| v.is_finite()) && facing.is_finite();
    finite.then_some((center_optical, position, facing, reprojection_px))
}

/// A tag as printed: `cells × cells` squares, row-major from the top left as seen from its
/// front, `true` black; its black square (the tag's size) is `black_cells` cells on a side.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TagCells {
    /// Cells on a side.
    pub cells: u32,
    /// Cells on a side of the black square.
    pub black_cells: u32,
    /// Row-major, `true` black.
    pub black: Vec<bool>,
}

/// A tag family's printed patterns, from the codebook and bit layout of the library that
/// decodes them.
#[derive(Clone, Debug)]
pub struct TagFamilyPrints {
    codes: Vec<u64>,
    nbits: u32,
    bit_x: Vec<i8>,
    bit_y: Vec<i8>,
    width_at_border: u32,
    total_width: u32,
    reversed_border: bool,
}

impl TagFamilyPrints {
    /// tag36h11: 587 codes of 36 bits, 10 × 10 cells with an 8-cell black square.
    ///
    /// # Errors
    /// [`TagDetectionError::Detector`] when the library cannot build the family.
    pub fn tag36h11() -> Result<Self, TagDetectionError> {
        let f = TagFamily::tag36_h11().map_err(detector_error)?;
        Ok(TagFamilyPrints {
            codes: f.code_data.iter().map(|&c| c as u64).collect(),
            nbits: f.nbits as u32,
            bit_x: f.bit_x.clone(),
            bit_y: f.bit_y.clone(),
            width_at_border: f.width_at_border as u32,
            total_width: f.total_width as u32,
            reversed_border: f.reversed_border,
        })
    }

    /// How many ids the family has.
    #[must_use]
    pub fn len(&self) -> usize {
        self.codes.len()
    }

    /// Whether it has none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.codes.is_empty()
    }

    /// The code of `id`, most significant bit first in the family's bit order.
    #[must_use]
    pub fn code(&self, id: u32) -> Option<u64> {
        self.codes.get(id as usize).copied()
    }

    /// Tag `id` as printed, `None` past the family's last id. As the AprilRobotics library's
    /// `apriltag_to_image` draws it: black everywhere, a one-cell white ring just outside the
    /// black square (inside it, for a reversed border), and each set bit white at its cell.
    #[must_use]
    pub fn cells(&self, id: u32) -> Option<TagCells> {
        let code = self.code(id)?;
        let n = self.total_width;
        let mut black = vec![true; (n * n) as usize];
        let ring = self.width_at_border + if self.reversed_border { 0 } else { 2 };
        let start = n.saturating_sub(ring) / 2;
        let mut white = |x: u32, y: u32| {
            if x < n
                && y < n
                && let Some(c) = black.get_mut((y * n + x) as usize)
            {
                *c = false;
            }
        };
        for i in 0..ring.saturating_sub(1) {
            white(start + i, start);
            white(start + ring - 1, start + i);
            white(start + ring - 1 - i, start + ring - 1);
            white(start, start + ring - 1 - i);
        }
        let border = n.saturating_sub(self.width_at_border) / 2;
        for (i, (&bx, &by)) in self.bit_x.iter().zip(&self.bit_y).enumerate() {
            let shift = self.nbits.checked_sub(1 + i as u32)?;
            if code >> shift & 1 == 1 {
                let (x, y) = (border as i64 + i64::from(bx), border as i64 + i64::from(by));
                if (0..i64::from(n)).contains(&x) && (0..i64::from(n)).contains(&y) {
                    white(x as u32, y as u32);
                }
            }
        }
        Some(TagCells {
            cells: n,
            black_cells: self.width_at_border,
            black,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tag's 100 cells as a bit mask, rotated `quarter` quarter turns.
    fn mask(c: &TagCells, quarter: u32) -> u128 {
        let n = c.cells;
        let mut m = 0u128;
        for y in 0..n {
            for x in 0..n {
                let (sx, sy) = match quarter % 4 {
                    0 => (x, y),
                    1 => (y, n - 1 - x),
                    2 => (n - 1 - x, n - 1 - y),
                    _ => (n - 1 - y, x),
                };
                if c.black[(sy * n + sx) as usize] {
                    m |= 1 << (y * n + x);
                }
            }
        }
        m
    }

    /// The codebook checked against the AprilRobotics library's published `tag36h11.c` (its
    /// first codes, written out here independently), and the family's defining property over
    /// every pair of prints and rotations: ≥ 11 cells differ.
    #[test]
    fn tag36h11_prints_are_the_published_family() {
        let f = TagFamilyPrints::tag36h11().unwrap();
        assert_eq!(f.len(), 587);
        assert_eq!(f.code(0), Some(0x0000_000d_7e00_984b));
        assert_eq!(f.code(1), Some(0x0000_000d_da66_4ca7));
        assert_eq!(f.code(2), Some(0x0000_000d_c4a1_c821));
        assert_eq!(f.code(587), None);
        let prints: Vec<TagCells> = (0..587).map(|i| f.cells(i).unwrap()).collect();
        for p in &prints {
            assert_eq!((p.cells, p.black_cells, p.black.len()), (10, 8, 100));
            // White outer ring, black ring inside it.
            for i in 0..10 {
                for (x, y) in [(i, 0), (i, 9), (0, i), (9, i)] {
                    assert!(!p.black[y * 10 + x]);
                }
                if (1..9).contains(&i) {
                    for (x, y) in [(i, 1), (i, 8), (1, i), (8, i)] {
                        assert!(p.black[y * 10 + x]);
                    }
                }
            }
        }
        let masks: Vec<[u128; 4]> = prints
            .iter()
            .map(|p| [0, 1, 2, 3].map(|q| mask(p, q)))
            .collect();
        let mut closest = u32::MAX;
        for (i, a) in masks.iter().enumerate() {
            // A tag against its own rotations (it must not look like itself turned).
            for q in 1..4 {
                closest = closest.min((a[0] ^ a[q]).count_ones());
            }
            for b in &masks[i + 1..] {
                for r in b {
                    closest = closest.min((a[0] ^ r).count_ones());
                }
            }
        }
        assert!(closest >= 11, "two prints {closest} cells apart");
    }

    #[test]
    fn a_bad_configuration_is_refused_naming_its_field() {
        for (cfg, field) in [
            (
                ProductDetectionConfig {
                    tag_size_m: 0.0,
                    ..ProductDetectionConfig::default()
                },
                "tag_size_m",
            ),
            (
                ProductDetectionConfig {
                    max_hamming: 4,
                    ..ProductDetectionConfig::default()
                },
                "max_hamming",
            ),
            (
                ProductDetectionConfig {
                    sigma_bearing: f32::NAN,
                    ..ProductDetectionConfig::default()
                },
                "sigma_bearing",
            ),
        ] {
            let e = TagDetector::new(cfg).unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
    }

    proptest::proptest! {
        /// Any image, of any size from one pixel up, blocky or noisy: the detector answers, and
        /// what it keeps adds up and lies in front of the camera.
        #[test]
        fn detect_is_total(
            w in 1u32..96,
            h in 1u32..96,
            cell in 1u32..12,
            seed in proptest::prelude::any::<u64>(),
        ) {
            let mut d = TagDetector::new(ProductDetectionConfig::default()).unwrap();
            let mut state = seed | 1;
            let mut next = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state
            };
            let blocks: Vec<u8> = (0..(w / cell + 1) * (h / cell + 1))
                .map(|_| if next() & 1 == 0 { 20 } else { 235 })
                .collect();
            let img = GrayImage::from_fn(w, h, |x, y| {
                image::Luma([blocks[((y / cell) * (w / cell + 1) + x / cell) as usize]])
            });
            let k = PinholeIntrinsics {
                width: w,
                height: h,
                fx: 50.0,
                fy: 50.0,
                cx: w as f32 * 0.5,
                cy: h as f32 * 0.5,
            };
            let pose = CameraPose { position: [0.0, 0.0, 0.6], yaw: 0.0, pitch: 0.0 };
            let found = d.detect(&img, &k, &pose).unwrap();
            proptest::prop_assert!(found.is_valid(), "{:?}", found);
            for t in &found.detections {
                proptest::prop_assert!(t.center_optical[2] > 0.0);
            }
        }
    }

    #[test]
    fn intrinsics_that_do_not_match_the_image_are_refused() {
        let mut d = TagDetector::new(ProductDetectionConfig::default()).unwrap();
        let k = PinholeIntrinsics {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
        };
        let pose = CameraPose {
            position: [0.0; 3],
            yaw: 0.0,
            pitch: 0.0,
        };
        let e = d.detect(&GrayImage::new(60, 48), &k, &pose).unwrap_err();
        assert!(matches!(e, TagDetectionError::Intrinsics { .. }), "{e}");
        // A blank image of the right size: nothing found, nothing refused.
        let found = d.detect(&GrayImage::new(64, 48), &k, &pose).unwrap();
        assert!(found.detections.is_empty());
    }
}
