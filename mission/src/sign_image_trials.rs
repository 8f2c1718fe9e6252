//! OCR on rendered sign images at distances, angles, blur and lighting (issue 7's OCR figures
//! and tests): every sign side of a world file, alone in front of the camera, rendered by the
//! simulator (`contextslam_sim::camera_image`) and read by Context Identification
//! ([`crate::context_identification`]) with Tesseract.
//!
//! # The rig
//! A sign is taken from its world file (board size, letter height, strings) into an otherwise
//! empty world, so what is measured is reading, not occlusion by shelves. The camera (the
//! simulator's legibility camera: 1280 × 960, 1.2 rad horizontal field of view) stands at
//! `distance` from the board's centre on the floor plane, `angle` off the board's normal,
//! level with the board's centre and aimed at it.
//!
//! # Scores
//! A string on the board is **read** when an OCR line, normalised as the product function
//! normalises (case, spacing, punctuation), equals it exactly — no dictionary correction.
//! A read string's **point error** is the distance between its lifted point and the centre the
//! simulator gives the string (`sensors::text_targets`). Time per image is Tesseract's alone
//! (one thread: run with `OMP_THREAD_LIMIT=1`), rendering excluded.

use crate::context_identification::{IdentificationConfig, OcrError, TesseractReader, read_lines};
use contextslam_core::product_match::NormalizedText;
use contextslam_sim::camera_image::{
    CameraPose, RenderError, SceneRenderer, legibility_intrinsics,
};
pub use contextslam_sim::camera_image::{NamedLook, standard_looks};
use contextslam_sim::sensors::{LegibilityCameraConfig, TextSource, text_targets};
use contextslam_sim::world::{Sign, World};
use std::time::Instant;
use thiserror::Error;

/// Errors of a trial.
#[derive(Debug, Error)]
pub enum TrialError {
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// OCR failed.
    #[error(transparent)]
    Ocr(#[from] OcrError),
    /// The world's text is malformed.
    #[error("world text: {0}")]
    Text(String),
}

/// One image's outcome.
#[derive(Clone, Debug)]
pub struct SignImageResult {
    /// Which sign (index in its world) and side.
    pub sign: usize,
    /// `true` for the back.
    pub back: bool,
    /// Camera distance from the board's centre (m).
    pub distance_m: f32,
    /// Angle off the board's normal (degrees).
    pub angle_deg: f32,
    /// The look's name.
    pub look: &'static str,
    /// Strings on the board.
    pub expected: usize,
    /// Of them, read.
    pub read: usize,
    /// The strings not read.
    pub missed: Vec<String>,
    /// Point errors of the strings read (m).
    pub point_errors_m: Vec<f32>,
    /// Lines OCR gave that are on no board (false text).
    pub spurious: usize,
    /// Tesseract's time (ms).
    pub ocr_ms: f64,
    /// The frame, for a caller that wants to write it.
    pub image: image::RgbImage,
}

fn normalized(s: &str) -> String {
    NormalizedText::new(s).as_str().to_string()
}

/// Renders `sign` (side `back` or front) of `world` alone at each distance, angle and look, and
/// reads it with `cfg` (its rectification included: `max_planes` 0 reads without views).
///
/// # Errors
/// [`TrialError`] when the sign cannot be rendered or Tesseract fails.
#[allow(clippy::too_many_arguments)]
pub fn sign_trials(
    reader: &mut TesseractReader,
    font: &contextslam_sim::camera_image::FontVec,
    world: &World,
    sign: usize,
    back: bool,
    distances_m: &[f32],
    angles_deg: &[f32],
    looks: &[NamedLook],
    cfg: &IdentificationConfig,
) -> Result<Vec<SignImageResult>, TrialError> {
    let Some(s) = world.signs.get(sign) else {
        return Ok(Vec::new());
    };
    let one = Sign {
        back: if back { s.back.clone() } else { Vec::new() },
        front: if back { Vec::new() } else { s.front.clone() },
        ..s.clone()
    };
    let rig = World {
        signs: vec![one],
        walls: Vec::new(),
        shelves: Vec::new(),
        pillars: Vec::new(),
        tags: Vec::new(),
        posters: Vec::new(),
        people: Vec::new(),
        changes: Vec::new(),
        ..world.clone()
    };
    let targets: Vec<_> = text_targets(&rig)
        .map_err(|e| TrialError::Text(e.to_string()))?
        .into_iter()
        .filter(|t| matches!(t.source, TextSource::SignFront(_) | TextSource::SignBack(_)))
        .collect();
    let scene = SceneRenderer::new(&rig, font)?;
    let cam = LegibilityCameraConfig::default();
    let k = legibility_intrinsics(&cam);
    let facing = if back {
        s.facing + std::f32::consts::PI
    } else {
        s.facing
    };
    let centre = s.board_centre();
    let mut out = Vec::new();
    for &d in distances_m {
        for &a in angles_deg {
            let dir = facing + a.to_radians();
            let pose = CameraPose {
                position: [
                    centre[0] + d * dir.cos(),
                    centre[1] + d * dir.sin(),
                    centre[2],
                ],
                yaw: dir + std::f32::consts::PI,
                pitch: 0.0,
            };
            for nl in looks {
                let frame = scene.render(&pose, &k, &nl.look)?;
                let t0 = Instant::now();
                let words = reader.read_rgbd(&frame.rgb, &frame.depth, &k, &pose, cfg)?;
                let ocr_ms = t0.elapsed().as_secs_f64() * 1e3;
                // Every line, not only the dictionary's: the score is of reading.
                let lines = read_lines(&words, &frame.depth, &k, &pose, cfg)?;
                let mut read = 0;
                let mut missed = Vec::new();
                let mut errors = Vec::new();
                let mut used = vec![false; lines.len()];
                for t in &targets {
                    let want = normalized(&t.text);
                    let hit = lines
                        .iter()
                        .enumerate()
                        .find(|(i, l)| !used[*i] && normalized(&l.text) == want);
                    match hit {
                        Some((i, l)) => {
                            used[i] = true;
                            read += 1;
                            if let Some(p) = l.point {
                                let e = ((p[0] - t.position[0]).powi(2)
                                    + (p[1] - t.position[1]).powi(2)
                                    + (p[2] - t.position[2]).powi(2))
                                .sqrt();
                                errors.push(e);
                            }
                        }
                        None => missed.push(t.text.clone()),
                    }
                }
                out.push(SignImageResult {
                    sign,
                    back,
                    distance_m: d,
                    angle_deg: a,
                    look: nl.name,
                    expected: targets.len(),
                    read,
                    missed,
                    point_errors_m: errors,
                    spurious: used.iter().filter(|u| !**u).count(),
                    ocr_ms,
                    image: frame.rgb,
                });
            }
        }
    }
    Ok(out)
}
