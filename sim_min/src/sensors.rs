//! The robot's sensors, simulated from the true pose and the scene:
//!
//! - [`LidarSensor`]: a 2D lidar at the robot's centre; each beam's ground truth (what it hit,
//!   static or which person) is kept beside the noisy readings;
//! - [`TextCameraSensor`]: strings on signs and posters, with one of two models:
//!   [`TextCameraModel::Paper`], the §5.1 model (within 3 m and 1.0 rad of the heading, line
//!   of sight clear), or [`TextCameraModel::Legibility`], a pinhole camera whose letters must
//!   cover enough pixels;
//! - [`TagCameraSensor`]: product tags on shelf faces, close, facing the camera.
//!
//! Every observation is range and bearing from the true pose in the robot's frame, plus
//! Gaussian noise — never a world coordinate.

use crate::raycast::{Hit, RayFilter, Scene};
use crate::world::{ShelfFace, World};
use contextslam_core::context_ekf::{
    MIN_TEXT_RANGE, RangeBearing, SIGMA_BEARING_BOUNDS, SIGMA_RANGE_BOUNDS,
};
use contextslam_core::context_map::TEXT_MAX_BYTES;
use contextslam_core::geometry::{Pose2, wrap_angle};
use contextslam_core::laser_scan::{BeamReading, ScanGeometry};
use contextslam_core::rng::SlamRng;
use serde::{Deserialize, Serialize};
use std::f32::consts::PI;
use thiserror::Error;

/// A sensor configuration or world content a sensor cannot use.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SensorError {
    /// A configuration value out of range.
    #[error("sensor config `{field}` = {value}: {reason}")]
    BadValue {
        /// Field name.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// A string on a sign or poster that the text channel cannot carry.
    #[error("{source_desc}: string {text:?} {reason}")]
    BadText {
        /// Where it is (`sign 3 front`, `poster 1`).
        source_desc: String,
        /// The string.
        text: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// A sign, poster or tag with a non-finite position, facing or size.
    #[error("{0}: non-finite or non-positive geometry")]
    BadTarget(String),
    /// A tag names a shelf that does not exist.
    #[error("tag {tag} refers to shelf {shelf:?}, which no shelf has as its id")]
    UnknownShelf {
        /// The tag's id.
        tag: u32,
        /// The shelf named.
        shelf: String,
    },
}

fn check(
    field: &'static str,
    value: f32,
    ok: bool,
    reason: &'static str,
) -> Result<(), SensorError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(SensorError::BadValue {
            field,
            value: f64::from(value),
            reason,
        })
    }
}

fn check_sigma(field: &'static str, v: f32, (lo, hi): (f32, f32)) -> Result<(), SensorError> {
    check(
        field,
        v,
        v >= lo && v <= hi,
        "outside the core's sigma bounds",
    )
}

/// The range and bearing of a point seen from a pose, in the pose's frame.
#[must_use]
pub fn range_bearing(pose: &Pose2, point: [f32; 2]) -> (f32, f32) {
    let dx = point[0] - pose.x;
    let dy = point[1] - pose.y;
    (dx.hypot(dy), wrap_angle(dy.atan2(dx) - pose.theta))
}

// ---------------------------------------------------------------------------------------------
// Lidar

/// A 2D lidar.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct LidarConfig {
    /// Number of beams.
    pub beams: usize,
    /// Bearing of beam 0 in the sensor frame (rad).
    pub angle_min: f32,
    /// Angle covered (rad); beams are `fov / beams` apart.
    pub fov: f32,
    /// Minimum range (m).
    pub min_range: f32,
    /// Maximum range (m): nothing nearer is a [`BeamReading::NoReturn`].
    pub max_range: f32,
    /// Standard deviation of the Gaussian range noise (m).
    pub sigma_m: f32,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            beams: 360,
            angle_min: -PI,
            fov: 2.0 * PI,
            min_range: 0.05,
            max_range: 20.0,
            sigma_m: 0.01,
        }
    }
}

/// The lidar's maximum number of beams.
pub const MAX_BEAMS: usize = 16_384;

impl LidarConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`SensorError::BadValue`] for the first bad field.
    pub fn validate(&self) -> Result<(), SensorError> {
        if self.beams == 0 || self.beams > MAX_BEAMS {
            return Err(SensorError::BadValue {
                field: "beams",
                value: self.beams as f64,
                reason: "must be in 1..=16384",
            });
        }
        check("angle_min", self.angle_min, true, "must be finite")?;
        check(
            "fov",
            self.fov,
            self.fov > 0.0 && self.fov <= 2.0 * PI + 1e-5,
            "must be in (0, 2π]",
        )?;
        check(
            "min_range",
            self.min_range,
            self.min_range >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            "max_range",
            self.max_range,
            self.max_range > self.min_range,
            "must exceed min_range",
        )?;
        check("sigma_m", self.sigma_m, self.sigma_m >= 0.0, "must be ≥ 0")
    }

    /// The scan geometry the HAL reports (sensor at the robot's centre).
    #[must_use]
    pub fn geometry(&self) -> ScanGeometry {
        ScanGeometry {
            angle_min: self.angle_min,
            angle_increment: self.fov / self.beams as f32,
            min_range: self.min_range,
            max_range: self.max_range,
            sensor_pose: Pose2::IDENTITY,
        }
    }
}

/// What one beam really hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamTruth {
    /// The true hit within max range, or `None` (no return).
    pub hit: Option<Hit>,
}

impl BeamTruth {
    /// The person whose leg the beam hit.
    #[must_use]
    pub fn person(&self) -> Option<usize> {
        self.hit.and_then(|h| h.kind.person())
    }

    /// True when the beam hit a wall, shelf or pillar.
    #[must_use]
    pub fn is_static(&self) -> bool {
        self.hit.is_some_and(|h| h.kind.is_static())
    }
}

/// The lidar and its noise stream.
#[derive(Clone, Debug)]
pub struct LidarSensor {
    config: LidarConfig,
    rng: SlamRng,
}

impl LidarSensor {
    /// A lidar drawing its noise from `seed`.
    ///
    /// # Errors
    /// [`SensorError`] for a bad configuration.
    pub fn new(config: LidarConfig, seed: u64) -> Result<LidarSensor, SensorError> {
        config.validate()?;
        Ok(LidarSensor {
            config,
            rng: SlamRng::from_seed(seed),
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &LidarConfig {
        &self.config
    }

    /// One scan from `pose`: `readings` and `truth` are cleared and refilled, one entry per
    /// beam. A hit gives the true range plus noise (one normal draw per beam, hit or not, so
    /// the stream does not depend on the scene); a noisy range beyond max range, or no hit,
    /// is [`BeamReading::NoReturn`].
    pub fn scan(
        &mut self,
        scene: &Scene,
        pose: &Pose2,
        readings: &mut Vec<BeamReading>,
        truth: &mut Vec<BeamTruth>,
    ) {
        readings.clear();
        truth.clear();
        let c = self.config;
        let inc = c.fov / c.beams as f32;
        for i in 0..c.beams {
            let angle = pose.theta + c.angle_min + inc * i as f32;
            let hit = scene.cast([pose.x, pose.y], angle, c.max_range, RayFilter::ALL);
            let noise = self.rng.normal(0.0, c.sigma_m);
            let reading = match hit {
                Some(h) => {
                    let r = h.distance + noise;
                    if r > c.max_range {
                        BeamReading::NoReturn
                    } else {
                        BeamReading::Range(r)
                    }
                }
                None => BeamReading::NoReturn,
            };
            readings.push(reading);
            truth.push(BeamTruth { hit });
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Text

/// Where a string is in the world.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TextSource {
    /// `World::signs[i].front`.
    SignFront(usize),
    /// `World::signs[i].back`.
    SignBack(usize),
    /// `World::posters[i]`.
    Poster(usize),
}

/// A string in the world, as a camera can see it.
#[derive(Clone, Debug, PartialEq)]
pub struct TextTarget {
    /// The string.
    pub text: String,
    /// Its centre `[x, y, z]` (m).
    pub position: [f32; 3],
    /// The direction its surface faces (rad): readable only from that half-plane.
    pub facing: f32,
    /// Letter height (m).
    pub letter_height: f32,
    /// Where it came from.
    pub source: TextSource,
}

fn check_text(source_desc: &str, text: &str) -> Result<(), SensorError> {
    let bad = |reason| SensorError::BadText {
        source_desc: source_desc.to_string(),
        text: text.to_string(),
        reason,
    };
    if text.is_empty() {
        return Err(bad("is empty"));
    }
    if text.len() > TEXT_MAX_BYTES {
        return Err(bad("is longer than TEXT_MAX_BYTES (48 bytes)"));
    }
    Ok(())
}

/// Every string of the world's signs (front and back) and posters. Strings of one board are
/// stacked: on a sign evenly over its height, on a poster 1.5 letter heights apart around
/// its centre.
///
/// # Errors
/// [`SensorError`] for empty or over-long strings or non-finite geometry.
pub fn text_targets(world: &World) -> Result<Vec<TextTarget>, SensorError> {
    let mut out = Vec::new();
    for (i, s) in world.signs.iter().enumerate() {
        let finite = s.position.iter().chain(&s.size).all(|v| v.is_finite())
            && s.height.is_finite()
            && s.facing.is_finite()
            && s.letter_height.is_finite()
            && s.letter_height > 0.0;
        if !finite {
            return Err(SensorError::BadTarget(format!("sign {i}")));
        }
        for (strings, facing, source, side) in [
            (&s.front, s.facing, TextSource::SignFront(i), "front"),
            (&s.back, s.facing + PI, TextSource::SignBack(i), "back"),
        ] {
            let n = strings.len();
            for (k, text) in strings.iter().enumerate() {
                check_text(&format!("sign {i} {side}"), text)?;
                let z = s.height + s.size[1] * ((n - k) as f32 - 0.5) / n as f32;
                out.push(TextTarget {
                    text: text.clone(),
                    position: [s.position[0], s.position[1], z],
                    facing: wrap_angle(facing),
                    letter_height: s.letter_height,
                    source,
                });
            }
        }
    }
    for (i, p) in world.posters.iter().enumerate() {
        let finite = p.position.iter().all(|v| v.is_finite())
            && p.height.is_finite()
            && p.facing.is_finite()
            && p.letter_height.is_finite()
            && p.letter_height > 0.0;
        if !finite {
            return Err(SensorError::BadTarget(format!("poster {i}")));
        }
        let n = p.text.len() as f32;
        for (k, text) in p.text.iter().enumerate() {
            check_text(&format!("poster {i}"), text)?;
            let z = p.height + ((n - 1.0) * 0.5 - k as f32) * 1.5 * p.letter_height;
            out.push(TextTarget {
                text: text.clone(),
                position: [p.position[0], p.position[1], z],
                facing: wrap_angle(p.facing),
                letter_height: p.letter_height,
                source: TextSource::Poster(i),
            });
        }
    }
    Ok(out)
}

/// §5.1's camera: a string is seen when within `max_range_m` and `half_angle_rad` of the
/// heading, and the line of sight from the camera to it is clear.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct PaperCameraConfig {
    /// Range limit (m).
    pub max_range_m: f32,
    /// Bearing limit either side of the heading (rad).
    pub half_angle_rad: f32,
    /// σ_r (m).
    pub sigma_range: f32,
    /// σ_θ (rad).
    pub sigma_bearing: f32,
    /// Camera height for the line of sight (m).
    pub height_m: f32,
}

impl Default for PaperCameraConfig {
    /// 3 m, 1.0 rad, and the noise of the paper's Figure 8 (0.015 m, 0.025 rad).
    fn default() -> Self {
        PaperCameraConfig {
            max_range_m: 3.0,
            half_angle_rad: 1.0,
            sigma_range: 0.015,
            sigma_bearing: 0.025,
            height_m: 1.2,
        }
    }
}

/// A pinhole camera that reads letters covering enough pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct LegibilityCameraConfig {
    /// Horizontal field of view (rad).
    pub hfov_rad: f32,
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px); with square pixels gives the vertical field of view.
    pub height_px: u32,
    /// Upward tilt of the optical axis (rad).
    pub pitch_rad: f32,
    /// Camera height above the floor (m).
    pub height_m: f32,
    /// Least letter height in pixels that can be read.
    pub min_letter_px: f32,
    /// σ_r at zero range (m).
    pub range_sigma_base: f32,
    /// Growth of σ_r per metre of range.
    pub range_sigma_per_m: f32,
    /// σ_θ at zero range (rad).
    pub bearing_sigma_base: f32,
    /// Growth of σ_θ per metre of range (rad/m).
    pub bearing_sigma_per_m: f32,
}

impl Default for LegibilityCameraConfig {
    fn default() -> Self {
        LegibilityCameraConfig {
            hfov_rad: 1.2,
            width_px: 1280,
            height_px: 960,
            pitch_rad: 0.0,
            height_m: 1.2,
            min_letter_px: 12.0,
            range_sigma_base: 0.02,
            range_sigma_per_m: 0.01,
            bearing_sigma_base: 0.005,
            bearing_sigma_per_m: 0.002,
        }
    }
}

impl LegibilityCameraConfig {
    /// Focal length in pixels.
    #[must_use]
    pub fn focal_px(&self) -> f32 {
        (self.width_px as f32 * 0.5) / (self.hfov_rad * 0.5).tan()
    }

    /// Vertical field of view (rad).
    #[must_use]
    pub fn vfov_rad(&self) -> f32 {
        2.0 * ((self.height_px as f32 * 0.5) / self.focal_px()).atan()
    }
}

/// Which text model a camera uses.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum TextCameraModel {
    /// §5.1's range-and-angle cone.
    Paper(PaperCameraConfig),
    /// Letters legible in pixels.
    Legibility(LegibilityCameraConfig),
}

impl Default for TextCameraModel {
    fn default() -> Self {
        TextCameraModel::Paper(PaperCameraConfig::default())
    }
}

impl TextCameraModel {
    /// Checks every field.
    ///
    /// # Errors
    /// [`SensorError::BadValue`] for the first bad field.
    pub fn validate(&self) -> Result<(), SensorError> {
        match self {
            TextCameraModel::Paper(c) => {
                check(
                    "max_range_m",
                    c.max_range_m,
                    c.max_range_m > 0.0,
                    "must be > 0",
                )?;
                check(
                    "half_angle_rad",
                    c.half_angle_rad,
                    c.half_angle_rad > 0.0 && c.half_angle_rad <= PI,
                    "must be in (0, π]",
                )?;
                check_sigma("sigma_range", c.sigma_range, SIGMA_RANGE_BOUNDS)?;
                check_sigma("sigma_bearing", c.sigma_bearing, SIGMA_BEARING_BOUNDS)?;
                check("height_m", c.height_m, true, "must be finite")
            }
            TextCameraModel::Legibility(c) => {
                check(
                    "hfov_rad",
                    c.hfov_rad,
                    c.hfov_rad > 0.0 && c.hfov_rad < 3.0,
                    "must be in (0, 3)",
                )?;
                for (field, px) in [("width_px", c.width_px), ("height_px", c.height_px)] {
                    if px == 0 {
                        return Err(SensorError::BadValue {
                            field,
                            value: 0.0,
                            reason: "must be > 0",
                        });
                    }
                }
                check(
                    "pitch_rad",
                    c.pitch_rad,
                    c.pitch_rad.abs() < 1.5,
                    "must be in (−1.5, 1.5)",
                )?;
                check("height_m", c.height_m, true, "must be finite")?;
                check(
                    "min_letter_px",
                    c.min_letter_px,
                    c.min_letter_px > 0.0,
                    "must be > 0",
                )?;
                for (f, v) in [
                    ("range_sigma_base", c.range_sigma_base),
                    ("range_sigma_per_m", c.range_sigma_per_m),
                    ("bearing_sigma_base", c.bearing_sigma_base),
                    ("bearing_sigma_per_m", c.bearing_sigma_per_m),
                ] {
                    check(f, v, v >= 0.0, "must be ≥ 0")?;
                }
                check_sigma("range_sigma_base", c.range_sigma_base, SIGMA_RANGE_BOUNDS)?;
                check_sigma(
                    "bearing_sigma_base",
                    c.bearing_sigma_base,
                    SIGMA_BEARING_BOUNDS,
                )
            }
        }
    }
}

/// One string seen: which target (ground truth) and the measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextObservation {
    /// Index into [`TextCameraSensor::targets`].
    pub target: usize,
    /// Range and bearing in the robot frame, with noise.
    pub measurement: RangeBearing,
}

/// Draws a noisy range-bearing measurement of a true one; `None` when the noisy range falls
/// below the core's minimum.
fn noisy(rng: &mut SlamRng, range: f32, bearing: f32, sr: f32, sb: f32) -> Option<RangeBearing> {
    let sr = sr.clamp(SIGMA_RANGE_BOUNDS.0, SIGMA_RANGE_BOUNDS.1);
    let sb = sb.clamp(SIGMA_BEARING_BOUNDS.0, SIGMA_BEARING_BOUNDS.1);
    let r = range + rng.normal(0.0, sr);
    let b = wrap_angle(bearing + rng.normal(0.0, sb));
    let m = RangeBearing {
        range: r,
        bearing: b,
        sigma_range: sr,
        sigma_bearing: sb,
    };
    (r >= MIN_TEXT_RANGE && m.is_valid()).then_some(m)
}

/// The text camera and its noise stream.
#[derive(Clone, Debug)]
pub struct TextCameraSensor {
    model: TextCameraModel,
    targets: Vec<TextTarget>,
    rng: SlamRng,
}

impl TextCameraSensor {
    /// A camera reading the world's strings, its noise drawn from `seed`.
    ///
    /// # Errors
    /// [`SensorError`] for a bad model or bad strings.
    pub fn new(
        model: TextCameraModel,
        world: &World,
        seed: u64,
    ) -> Result<TextCameraSensor, SensorError> {
        model.validate()?;
        Ok(TextCameraSensor {
            model,
            targets: text_targets(world)?,
            rng: SlamRng::from_seed(seed),
        })
    }

    /// The strings in the world.
    #[must_use]
    pub fn targets(&self) -> &[TextTarget] {
        &self.targets
    }

    /// The model.
    #[must_use]
    pub fn model(&self) -> &TextCameraModel {
        &self.model
    }

    /// Whether target `i` is readable from `pose`, and if so its true range and bearing and
    /// the standard deviations of its measurement.
    #[must_use]
    pub fn readable(&self, scene: &Scene, pose: &Pose2, i: usize) -> Option<(f32, f32, f32, f32)> {
        let t = self.targets.get(i)?;
        let (range, bearing) = range_bearing(pose, [t.position[0], t.position[1]]);
        match &self.model {
            TextCameraModel::Paper(c) => {
                if range > c.max_range_m || bearing.abs() > c.half_angle_rad {
                    return None;
                }
                let cam = [pose.x, pose.y, c.height_m];
                scene
                    .line_of_sight(cam, t.position, RayFilter::ALL)
                    .then_some((range, bearing, c.sigma_range, c.sigma_bearing))
            }
            TextCameraModel::Legibility(c) => {
                if bearing.abs() > c.hfov_rad * 0.5 {
                    return None;
                }
                let dz = t.position[2] - c.height_m;
                let elevation = dz.atan2(range) - c.pitch_rad;
                if elevation.abs() > c.vfov_rad() * 0.5 {
                    return None;
                }
                // Seen from the side the surface faces, foreshortened by the viewing angle.
                let (fs, fc) = t.facing.sin_cos();
                let to_cam = [pose.x - t.position[0], pose.y - t.position[1]];
                if range <= 0.0 {
                    return None;
                }
                let cos_view = (fc * to_cam[0] + fs * to_cam[1]) / range;
                if cos_view <= 0.0 {
                    return None;
                }
                let dist = range.hypot(dz);
                let px = t.letter_height * c.focal_px() / dist * cos_view;
                if px < c.min_letter_px {
                    return None;
                }
                let cam = [pose.x, pose.y, c.height_m];
                scene
                    .line_of_sight(cam, t.position, RayFilter::ALL)
                    .then_some((
                        range,
                        bearing,
                        c.range_sigma_base + c.range_sigma_per_m * range,
                        c.bearing_sigma_base + c.bearing_sigma_per_m * range,
                    ))
            }
        }
    }

    /// Every string readable from `pose`, in target order, each with fresh noise. `out` is
    /// cleared first.
    pub fn observe(&mut self, scene: &Scene, pose: &Pose2, out: &mut Vec<TextObservation>) {
        out.clear();
        for i in 0..self.targets.len() {
            if let Some((r, b, sr, sb)) = self.readable(scene, pose, i)
                && let Some(measurement) = noisy(&mut self.rng, r, b, sr, sb)
            {
                out.push(TextObservation {
                    target: i,
                    measurement,
                });
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Tags

/// A product tag's place in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagTarget {
    /// Tag id.
    pub id: u32,
    /// Centre `[x, y, z]` (m), just off the shelf face.
    pub position: [f32; 3],
    /// Direction the face (and the tag) faces (rad).
    pub facing: f32,
}

/// How far in front of its shelf face a tag is placed (m).
pub const TAG_STANDOFF_M: f32 = 0.005;

/// Every tag of the world, placed on its shelf's face.
///
/// # Errors
/// [`SensorError::UnknownShelf`] when a tag names a missing shelf; [`SensorError::BadTarget`]
/// for non-finite geometry.
pub fn tag_targets(world: &World) -> Result<Vec<TagTarget>, SensorError> {
    let mut out = Vec::with_capacity(world.tags.len());
    for tag in &world.tags {
        let Some(shelf) = world
            .shelves
            .iter()
            .find(|s| s.id.as_deref() == Some(tag.shelf.as_str()))
        else {
            return Err(SensorError::UnknownShelf {
                tag: tag.id,
                shelf: tag.shelf.clone(),
            });
        };
        if !(tag.offset.is_finite() && tag.height.is_finite()) {
            return Err(SensorError::BadTarget(format!("tag {}", tag.id)));
        }
        let [l, d] = shelf.size;
        let (local, along, normal) = match tag.face {
            ShelfFace::Front => ([0.0, d * 0.5], [1.0, 0.0], PI * 0.5),
            ShelfFace::Back => ([0.0, -d * 0.5], [1.0, 0.0], -PI * 0.5),
            ShelfFace::Left => ([-l * 0.5, 0.0], [0.0, 1.0], PI),
            ShelfFace::Right => ([l * 0.5, 0.0], [0.0, 1.0], 0.0),
        };
        let (ns, nc) = normal.sin_cos();
        let p = [
            local[0] + along[0] * tag.offset + nc * TAG_STANDOFF_M,
            local[1] + along[1] * tag.offset + ns * TAG_STANDOFF_M,
        ];
        let frame = Pose2::new(shelf.center[0], shelf.center[1], shelf.yaw);
        let w = frame.transform_point(p);
        if !(w[0].is_finite() && w[1].is_finite() && shelf.yaw.is_finite()) {
            return Err(SensorError::BadTarget(format!("tag {}", tag.id)));
        }
        out.push(TagTarget {
            id: tag.id,
            position: [w[0], w[1], tag.height],
            facing: wrap_angle(shelf.yaw + normal),
        });
    }
    Ok(out)
}

/// The tag camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct TagCameraConfig {
    /// Range limit (m).
    pub max_range_m: f32,
    /// Horizontal field of view (rad): of all the tag cameras together (one ahead, one to
    /// each side).
    pub hfov_rad: f32,
    /// Largest angle between the tag's normal and the direction to the camera (rad).
    pub max_incidence_rad: f32,
    /// Camera height (m).
    pub height_m: f32,
    /// σ_r (m).
    pub sigma_range: f32,
    /// σ_θ (rad).
    pub sigma_bearing: f32,
}

impl Default for TagCameraConfig {
    fn default() -> Self {
        TagCameraConfig {
            max_range_m: 1.5,
            hfov_rad: 3.6,
            max_incidence_rad: 1.2,
            height_m: 0.6,
            sigma_range: 0.01,
            sigma_bearing: 0.01,
        }
    }
}

impl TagCameraConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`SensorError::BadValue`] for the first bad field.
    pub fn validate(&self) -> Result<(), SensorError> {
        check(
            "max_range_m",
            self.max_range_m,
            self.max_range_m > 0.0,
            "must be > 0",
        )?;
        check(
            "hfov_rad",
            self.hfov_rad,
            self.hfov_rad > 0.0 && self.hfov_rad <= 2.0 * PI,
            "must be in (0, 2π]",
        )?;
        check(
            "max_incidence_rad",
            self.max_incidence_rad,
            self.max_incidence_rad > 0.0 && self.max_incidence_rad <= PI * 0.5,
            "must be in (0, π/2]",
        )?;
        check("height_m", self.height_m, true, "must be finite")?;
        check_sigma("sigma_range", self.sigma_range, SIGMA_RANGE_BOUNDS)?;
        check_sigma("sigma_bearing", self.sigma_bearing, SIGMA_BEARING_BOUNDS)
    }
}

/// One tag seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagObservation {
    /// Tag id.
    pub id: u32,
    /// Index into [`TagCameraSensor::targets`].
    pub target: usize,
    /// Range and bearing in the robot frame, with noise.
    pub measurement: RangeBearing,
}

/// The tag camera and its noise stream.
#[derive(Clone, Debug)]
pub struct TagCameraSensor {
    config: TagCameraConfig,
    targets: Vec<TagTarget>,
    rng: SlamRng,
}

impl TagCameraSensor {
    /// A tag camera for the world's tags, its noise drawn from `seed`.
    ///
    /// # Errors
    /// [`SensorError`] for a bad configuration or tags.
    pub fn new(
        config: TagCameraConfig,
        world: &World,
        seed: u64,
    ) -> Result<TagCameraSensor, SensorError> {
        config.validate()?;
        Ok(TagCameraSensor {
            config,
            targets: tag_targets(world)?,
            rng: SlamRng::from_seed(seed),
        })
    }

    /// The tags in the world.
    #[must_use]
    pub fn targets(&self) -> &[TagTarget] {
        &self.targets
    }

    /// True range and bearing of tag `i` when it is visible from `pose`.
    #[must_use]
    pub fn visible(&self, scene: &Scene, pose: &Pose2, i: usize) -> Option<(f32, f32)> {
        let t = self.targets.get(i)?;
        let c = &self.config;
        let (range, bearing) = range_bearing(pose, [t.position[0], t.position[1]]);
        if range > c.max_range_m || range <= 0.0 || bearing.abs() > c.hfov_rad * 0.5 {
            return None;
        }
        let (fs, fc) = t.facing.sin_cos();
        let cos_inc = (fc * (pose.x - t.position[0]) + fs * (pose.y - t.position[1])) / range;
        if cos_inc < c.max_incidence_rad.cos() || cos_inc <= 0.0 {
            return None;
        }
        scene
            .line_of_sight([pose.x, pose.y, c.height_m], t.position, RayFilter::ALL)
            .then_some((range, bearing))
    }

    /// Every tag visible from `pose`, each with fresh noise. `out` is cleared first.
    pub fn observe(&mut self, scene: &Scene, pose: &Pose2, out: &mut Vec<TagObservation>) {
        out.clear();
        for i in 0..self.targets.len() {
            if let Some((r, b)) = self.visible(scene, pose, i) {
                let (sr, sb) = (self.config.sigma_range, self.config.sigma_bearing);
                if let (Some(measurement), Some(t)) =
                    (noisy(&mut self.rng, r, b, sr, sb), self.targets.get(i))
                {
                    out.push(TagObservation {
                        id: t.id,
                        target: i,
                        measurement,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raycast::{HitKind, PersonBody};
    use crate::world::{Motion, Person, Pillar, Poster, ProductTag, Shelf, Sign, Wall};

    fn empty() -> World {
        World::empty("t", [-20.0, -20.0, 20.0, 20.0], [0.0, 0.0, 0.0])
    }

    fn poster(at: [f32; 2], facing: f32, text: &str) -> Poster {
        Poster {
            position: at,
            height: 1.2,
            facing,
            letter_height: 0.05,
            text: vec![text.into()],
        }
    }

    fn moments(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
        (m, var.sqrt())
    }

    #[test]
    fn lidar_noise_statistics_and_truth() {
        let mut w = empty();
        let k = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]];
        for i in 0..4 {
            w.walls.push(Wall {
                a: k[i],
                b: k[(i + 1) % 4],
                height: 2.5,
            });
        }
        let mut scene = Scene::from_world(&w).unwrap();
        scene.set_people([PersonBody {
            legs: [[2.0, -0.125], [2.0, 0.125]],
            leg_radius: 0.06,
            height: 1.7,
        }]);
        let cfg = LidarConfig::default();
        let mut lidar = LidarSensor::new(cfg, 9).unwrap();
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let (mut readings, mut truth) = (Vec::new(), Vec::new());
        let mut errors = Vec::new();
        let mut leg_beams = 0;
        for _ in 0..200 {
            lidar.scan(&scene, &pose, &mut readings, &mut truth);
            assert_eq!(readings.len(), 360);
            for (r, t) in readings.iter().zip(&truth) {
                let (BeamReading::Range(r), Some(h)) = (r, t.hit) else {
                    panic!("closed room: every beam returns");
                };
                errors.push(f64::from(r - h.distance));
                if t.person() == Some(0) {
                    leg_beams += 1;
                } else {
                    assert!(t.is_static());
                }
            }
        }
        let (m, s) = moments(&errors);
        assert!(m.abs() < 1e-3, "mean {m}");
        assert!((s - 0.01).abs() < 5e-4, "std {s}");
        assert!(leg_beams > 0);
        // Beam 180 (bearing 0) passes between the legs to the wall at x = 5; beam 184 (4°)
        // meets the left leg.
        lidar.scan(&scene, &pose, &mut readings, &mut truth);
        let t = truth[180].hit.unwrap();
        assert_eq!(t.kind, HitKind::Wall(1));
        assert!((t.distance - 5.0).abs() < 1e-4);
        assert_eq!(truth[184].person(), Some(0));
        assert!((truth[184].hit.unwrap().distance - 1.95).abs() < 0.05);
        // Beyond max range: no return.
        let short = LidarConfig {
            max_range: 1.0,
            ..LidarConfig::default()
        };
        let mut l2 = LidarSensor::new(short, 1).unwrap();
        l2.scan(&scene, &pose, &mut readings, &mut truth);
        assert!(readings.iter().all(|r| *r == BeamReading::NoReturn));
        assert!(truth.iter().all(|t| t.hit.is_none()));
        assert!(LidarSensor::new(LidarConfig { beams: 0, ..cfg }, 1).is_err());
        assert!(
            LidarSensor::new(
                LidarConfig {
                    sigma_m: f32::NAN,
                    ..cfg
                },
                1
            )
            .is_err()
        );
    }

    #[test]
    fn paper_camera_cone_and_noise() {
        let mut w = empty();
        w.posters.push(poster([2.0, 0.0], PI, "tea"));
        w.posters.push(poster([0.0, 2.5], 0.0, "behind-cone")); // bearing π/2 > 1.0
        w.posters.push(poster([3.5, 0.0], PI, "too-far"));
        // Facing away: the paper model ignores facing.
        w.posters.push(poster([1.0, 1.0], 0.0, "diag"));
        let scene = Scene::from_world(&w).unwrap();
        let cfg = PaperCameraConfig {
            sigma_range: 0.035,
            sigma_bearing: 0.045,
            ..PaperCameraConfig::default()
        };
        let mut cam = TextCameraSensor::new(TextCameraModel::Paper(cfg), &w, 4).unwrap();
        let pose = Pose2::IDENTITY;
        let mut out = Vec::new();
        let (mut er, mut eb) = (Vec::new(), Vec::new());
        for _ in 0..20_000 {
            cam.observe(&scene, &pose, &mut out);
            let seen: Vec<_> = out
                .iter()
                .map(|o| cam.targets()[o.target].text.as_str())
                .collect();
            assert_eq!(seen, ["tea", "diag"]);
            let m = out[0].measurement;
            assert_eq!(m.sigma_range, 0.035);
            assert_eq!(m.sigma_bearing, 0.045);
            er.push(f64::from(m.range - 2.0));
            eb.push(f64::from(m.bearing));
        }
        let (mr, sr) = moments(&er);
        let (mb, sb) = moments(&eb);
        assert!(mr.abs() < 2e-3 && (sr - 0.035).abs() < 1.5e-3, "{mr} {sr}");
        assert!(mb.abs() < 2e-3 && (sb - 0.045).abs() < 1.5e-3, "{mb} {sb}");
        // The cone edge: bearing exactly 1.0 rad at 2 m is in, 1.02 is out.
        let at = |a: f32| [2.0 * a.cos(), 2.0 * a.sin()];
        let mut w2 = empty();
        w2.posters.push(poster(at(0.999), 0.0, "in"));
        w2.posters.push(poster(at(1.02), 0.0, "out"));
        let s2 = Scene::from_world(&w2).unwrap();
        let c2 = TextCameraSensor::new(TextCameraModel::Paper(cfg), &w2, 4).unwrap();
        assert!(c2.readable(&s2, &pose, 0).is_some());
        assert!(c2.readable(&s2, &pose, 1).is_none());
    }

    #[test]
    fn occlusion_by_wall_person_and_taller_shelf() {
        let mut w = empty();
        w.posters.push(poster([2.5, 0.0], PI, "a"));
        let pose = Pose2::IDENTITY;
        let model = TextCameraModel::Paper(PaperCameraConfig::default());
        let base = Scene::from_world(&w).unwrap();
        let cam = TextCameraSensor::new(model, &w, 1).unwrap();
        assert!(cam.readable(&base, &pose, 0).is_some());
        // Wall between.
        let mut ww = w.clone();
        ww.walls.push(Wall {
            a: [1.0, -1.0],
            b: [1.0, 1.0],
            height: 2.5,
        });
        let s = Scene::from_world(&ww).unwrap();
        assert!(cam.readable(&s, &pose, 0).is_none());
        // A person between.
        let mut s = base.clone();
        s.set_people([PersonBody {
            legs: [[1.2, -0.1], [1.2, 0.1]],
            leg_radius: 0.06,
            height: 1.7,
        }]);
        assert!(cam.readable(&s, &pose, 0).is_none());
        // A shelf lower than the line does not block; a taller one does.
        let mut ws = w.clone();
        ws.shelves.push(Shelf {
            id: None,
            center: [1.2, 0.0],
            size: [0.4, 1.0],
            yaw: 0.0,
            height: 1.0,
        });
        let s = Scene::from_world(&ws).unwrap();
        assert!(cam.readable(&s, &pose, 0).is_some());
        ws.shelves[0].height = 1.8;
        let s = Scene::from_world(&ws).unwrap();
        assert!(cam.readable(&s, &pose, 0).is_none());
        // A pillar.
        let mut wp = w.clone();
        wp.pillars.push(Pillar {
            center: [1.5, 0.0],
            radius: 0.2,
            height: 2.5,
        });
        let s = Scene::from_world(&wp).unwrap();
        assert!(cam.readable(&s, &pose, 0).is_none());
    }

    fn sign(at: [f32; 2], facing: f32, front: &str, back: &str, letter: f32) -> Sign {
        Sign {
            position: at,
            height: 1.0,
            facing,
            size: [0.9, 0.4],
            letter_height: letter,
            front: vec![front.into()],
            back: if back.is_empty() {
                vec![]
            } else {
                vec![back.into()]
            },
        }
    }

    #[test]
    fn legibility_by_distance_facing_and_sides() {
        let cfg = LegibilityCameraConfig::default();
        let f = cfg.focal_px();
        let letter = 0.06;
        // Readable up to letter · f / N (the sign's strings are at z ≈ 1.2, level with the camera).
        let limit = letter * f / cfg.min_letter_px;
        let mut w = empty();
        w.signs
            .push(sign([limit - 0.1, 0.0], PI, "near", "", letter));
        let scene = Scene::from_world(&w).unwrap();
        let model = TextCameraModel::Legibility(cfg);
        let cam = TextCameraSensor::new(model, &w, 2).unwrap();
        assert!(cam.readable(&scene, &Pose2::IDENTITY, 0).is_some());
        // Moving back past the limit: not readable.
        assert!(
            cam.readable(&scene, &Pose2::new(-0.3, 0.0, 0.0), 0)
                .is_none()
        );
        // Viewing at an angle shortens the distance (cosine factor).
        let ang = 1.0f32;
        let d = (limit - 0.1) * 0.8;
        let p = Pose2::new(limit - 0.1 - d * ang.cos(), -d * ang.sin(), ang);
        let expect_px = letter * f / d * ang.cos();
        assert_eq!(
            cam.readable(&scene, &p, 0).is_some(),
            expect_px >= cfg.min_letter_px
        );
        assert!(
            expect_px < cfg.min_letter_px,
            "the test should exercise the cosine"
        );
        // Outside the horizontal field of view.
        assert!(
            cam.readable(&scene, &Pose2::new(0.0, 0.0, 0.7), 0)
                .is_none()
        );
        // From behind a one-sided sign: nothing; a two-sided sign shows its back.
        let mut w2 = empty();
        w2.signs
            .push(sign([2.0, 0.0], 0.0, "front-one", "", letter));
        w2.signs
            .push(sign([2.0, 3.0], 0.0, "front-two", "back-two", letter));
        let s2 = Scene::from_world(&w2).unwrap();
        let cam2 = TextCameraSensor::new(model, &w2, 2).unwrap();
        let mut out = Vec::new();
        let mut cam2m = cam2.clone();
        cam2m.observe(&s2, &Pose2::IDENTITY, &mut out);
        assert!(out.is_empty(), "behind a one-sided sign");
        cam2m.observe(&s2, &Pose2::new(0.0, 3.0, 0.0), &mut out);
        let seen: Vec<_> = out
            .iter()
            .map(|o| cam2.targets()[o.target].text.as_str())
            .collect();
        assert_eq!(seen, ["back-two"]);
        cam2m.observe(&s2, &Pose2::new(4.0, 3.0, PI), &mut out);
        let seen: Vec<_> = out
            .iter()
            .map(|o| cam2.targets()[o.target].text.as_str())
            .collect();
        assert_eq!(seen, ["front-two"]);
        // A high sign straight above is outside the vertical field of view.
        let mut w3 = empty();
        let mut hs = sign([1.0, 0.0], PI, "high", "", 0.2);
        hs.height = 2.7;
        w3.signs.push(hs);
        let s3 = Scene::from_world(&w3).unwrap();
        let cam3 = TextCameraSensor::new(model, &w3, 2).unwrap();
        assert!(cam3.readable(&s3, &Pose2::IDENTITY, 0).is_none());
        assert!(cam3.readable(&s3, &Pose2::new(-3.0, 0.0, 0.0), 0).is_some());
    }

    #[test]
    fn legibility_noise_grows_with_distance() {
        let cfg = LegibilityCameraConfig::default();
        let mut w = empty();
        w.signs.push(sign([1.0, 0.0], PI, "near", "", 0.1));
        w.signs.push(sign([6.0, 2.0], PI, "far", "", 0.1));
        let scene = Scene::from_world(&w).unwrap();
        let mut cam = TextCameraSensor::new(TextCameraModel::Legibility(cfg), &w, 8).unwrap();
        let mut out = Vec::new();
        let mut errs = [Vec::new(), Vec::new()];
        let truth = [1.0f32, 40.0f32.sqrt()];
        for _ in 0..20_000 {
            cam.observe(&scene, &Pose2::IDENTITY, &mut out);
            assert_eq!(out.len(), 2);
            for o in &out {
                errs[o.target].push(f64::from(o.measurement.range - truth[o.target]));
            }
        }
        for k in 0..2 {
            let (m, s) = moments(&errs[k]);
            let expect = f64::from(cfg.range_sigma_base + cfg.range_sigma_per_m * truth[k]);
            assert!(m.abs() < 2e-3, "mean {m}");
            assert!((s / expect - 1.0).abs() < 0.03, "std {s} expected {expect}");
        }
    }

    fn transform_world(w: &World, t: &Pose2) -> World {
        let p = |q: [f32; 2]| t.transform_point(q);
        let mut o = w.clone();
        for x in &mut o.walls {
            x.a = p(x.a);
            x.b = p(x.b);
        }
        for s in &mut o.shelves {
            s.center = p(s.center);
            s.yaw += t.theta;
        }
        for s in &mut o.pillars {
            s.center = p(s.center);
        }
        for s in &mut o.signs {
            s.position = p(s.position);
            s.facing += t.theta;
        }
        for s in &mut o.posters {
            s.position = p(s.position);
            s.facing += t.theta;
        }
        for s in &mut o.people {
            if let Motion::Still { at } = &mut s.motion {
                *at = p(*at);
            }
        }
        o
    }

    #[test]
    fn observations_are_robot_frame_not_world() {
        let mut w = empty();
        w.walls.push(Wall {
            a: [4.0, -3.0],
            b: [4.0, 3.0],
            height: 2.5,
        });
        w.signs.push(sign([2.0, 0.5], PI, "cereal", "pasta", 0.08));
        w.posters.push(poster([1.5, -0.5], 2.5, "tea"));
        w.shelves.push(Shelf {
            id: Some("A".into()),
            center: [1.0, 1.5],
            size: [2.0, 0.5],
            yaw: 0.0,
            height: 1.5,
        });
        w.tags.push(ProductTag {
            id: 7,
            product: "tea".into(),
            shelf: "A".into(),
            face: ShelfFace::Back,
            offset: 0.2,
            height: 0.6,
        });
        w.people.push(Person {
            motion: Motion::Still { at: [3.0, -2.0] },
            leg_radius: 0.06,
            leg_spacing: 0.25,
            height: 1.7,
        });
        let pose = Pose2::new(0.3, 0.2, 0.35);
        let rigid = Pose2::new(7.0, -3.0, 2.0);
        let w2 = transform_world(&w, &rigid);
        let pose2 = rigid.compose(&pose);
        let run = |world: &World, pose: &Pose2| {
            let scene = Scene::from_world(world).unwrap();
            let mut text = TextCameraSensor::new(
                TextCameraModel::Paper(PaperCameraConfig::default()),
                world,
                3,
            )
            .unwrap();
            let mut leg = TextCameraSensor::new(
                TextCameraModel::Legibility(LegibilityCameraConfig::default()),
                world,
                3,
            )
            .unwrap();
            let mut tags = TagCameraSensor::new(TagCameraConfig::default(), world, 3).unwrap();
            let mut lidar = LidarSensor::new(LidarConfig::default(), 3).unwrap();
            let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
            text.observe(&scene, pose, &mut a);
            leg.observe(&scene, pose, &mut b);
            tags.observe(&scene, pose, &mut c);
            let (mut r, mut t) = (Vec::new(), Vec::new());
            lidar.scan(&scene, pose, &mut r, &mut t);
            (a, b, c, r)
        };
        let (a1, b1, c1, r1) = run(&w, &pose);
        let (a2, b2, c2, r2) = run(&w2, &pose2);
        assert!(!a1.is_empty() && !b1.is_empty() && !c1.is_empty());
        let same = |x: &RangeBearing, y: &RangeBearing| {
            (x.range - y.range).abs() < 1e-4 && wrap_angle(x.bearing - y.bearing).abs() < 1e-4
        };
        assert_eq!(a1.len(), a2.len());
        assert_eq!(b1.len(), b2.len());
        assert_eq!(c1.len(), c2.len());
        for (x, y) in a1.iter().zip(&a2).chain(b1.iter().zip(&b2)) {
            assert_eq!(x.target, y.target);
            assert!(same(&x.measurement, &y.measurement), "{x:?} {y:?}");
        }
        for (x, y) in c1.iter().zip(&c2) {
            assert_eq!(x.id, y.id);
            assert!(same(&x.measurement, &y.measurement));
        }
        for (x, y) in r1.iter().zip(&r2) {
            match (x, y) {
                (BeamReading::Range(p), BeamReading::Range(q)) => assert!((p - q).abs() < 1e-3),
                (p, q) => assert_eq!(p, q),
            }
        }
        // And they are not world coordinates: the world moved by metres, the readings did not.
        let tea = a1.iter().find(|o| o.target == 2).unwrap();
        let (r, b) = range_bearing(&pose, [1.5, -0.5]);
        assert!(
            (tea.measurement.range - r).abs() < 0.1
                && wrap_angle(tea.measurement.bearing - b).abs() < 0.1
        );
    }

    #[test]
    fn tag_camera_range_facing_and_noise() {
        let mut w = empty();
        w.shelves.push(Shelf {
            id: Some("S".into()),
            center: [0.0, 1.0],
            size: [2.0, 0.4],
            yaw: 0.0,
            height: 1.8,
        });
        w.tags.push(ProductTag {
            id: 42,
            product: "pasta".into(),
            shelf: "S".into(),
            face: ShelfFace::Back,
            offset: 0.5,
            height: 0.6,
        });
        let t = tag_targets(&w).unwrap()[0];
        assert!((t.position[0] - 0.5).abs() < 1e-5);
        assert!((t.position[1] - (0.8 - TAG_STANDOFF_M)).abs() < 1e-5);
        assert!((t.facing + PI / 2.0).abs() < 1e-5);
        let scene = Scene::from_world(&w).unwrap();
        let mut cam = TagCameraSensor::new(TagCameraConfig::default(), &w, 6).unwrap();
        let look = |x: f32, y: f32| {
            let th = (t.position[1] - y).atan2(t.position[0] - x);
            Pose2::new(x, y, th)
        };
        // In front, close: seen; too far: not; from the other side of the shelf: not.
        assert!(cam.visible(&scene, &look(0.5, 0.0), 0).is_some());
        assert!(cam.visible(&scene, &look(0.5, -1.0), 0).is_none());
        assert!(cam.visible(&scene, &look(0.5, 1.5), 0).is_none());
        // Grazing angle beyond max incidence.
        assert!(cam.visible(&scene, &look(-0.9, 0.7), 0).is_none());
        let pose = look(0.5, 0.0);
        let mut out = Vec::new();
        let mut e = Vec::new();
        for _ in 0..20_000 {
            cam.observe(&scene, &pose, &mut out);
            assert_eq!(out.len(), 1);
            assert_eq!(out[0].id, 42);
            e.push(f64::from(out[0].measurement.range - (0.8 - TAG_STANDOFF_M)));
        }
        let (m, s) = moments(&e);
        assert!(m.abs() < 5e-4 && (s - 0.01).abs() < 5e-4, "{m} {s}");
        let mut bad = w.clone();
        bad.tags[0].shelf = "nope".into();
        assert!(matches!(
            tag_targets(&bad),
            Err(SensorError::UnknownShelf { tag: 42, .. })
        ));
    }

    #[test]
    fn bad_text_is_an_error() {
        let mut w = empty();
        w.posters.push(poster([1.0, 0.0], 0.0, ""));
        assert!(matches!(text_targets(&w), Err(SensorError::BadText { .. })));
        let mut w = empty();
        w.posters.push(poster([1.0, 0.0], 0.0, &"x".repeat(49)));
        assert!(text_targets(&w).is_err());
        let bad = TextCameraModel::Paper(PaperCameraConfig {
            sigma_range: 0.0,
            ..PaperCameraConfig::default()
        });
        assert!(bad.validate().is_err());
    }
}
