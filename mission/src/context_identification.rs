//! Context Identification (§3.2) on RGB-D images: the strings a camera frame shows, each with
//! the 3D point it sits at, as the `(string, point)` observations contextSLAM consumes.
//!
//! Per frame:
//! 1. **OCR** ([`TesseractReader`], feature `ocr`): Tesseract (Debian's libtesseract through
//!    `leptess`, LSTM engine, page segmentation 11 "sparse text", as scene text needs) reads the
//!    RGB image; its TSV output gives every word with its box, confidence and line.
//!    [`parse_tesseract_tsv`] turns that into [`OcrWord`]s, refusing malformed output with the
//!    line and field at fault. A second pass reads the image at half resolution
//!    ([`SECOND_PASS_SCALE`]): Tesseract misses some lines of a near board (large letters,
//!    slanted by perspective) that it reads when they are half the size, and the other way
//!    round (measured on the rendered signs at 1 m: 89.0 % of strings read by the full-size
//!    pass, 88.4 % by the half-size one, 92.8 % by either). [`merge_pass`] keeps a
//!    second-pass line unless the first pass read the same text over it, so one sign line
//!    seen by both passes is one observation, not two. Then, with the depth image
//!    ([`TesseractReader::read_rgbd`]), each oblique vertical plane the frame shows (at most
//!    two, seen 15–65° off their normal) is read once more from a virtual camera turned to
//!    face it ([`crate::plane_rectification`]): its lines level, its letters no longer
//!    foreshortened. The view's words are mapped back into the frame's pixels and merged the
//!    same way.
//! 2. **Lines**: the words of one Tesseract line, in reading order, make one string (a sign's
//!    line "home care" is one landmark string, as in the world file and the filter).
//! 3. **Dictionary filter**: a line is kept when a term of the product dictionary matches it
//!    by the rule of Eq. (1) (`contextslam_core::product_match::term_matches`: normalised case,
//!    spacing and punctuation, Levenshtein distance < 2 against each window of words, similarity
//!    ≥ `φ_min`), and its least word confidence reaches [`IdentificationConfig::min_confidence`].
//!    OCR's misreadings of shelf edges and packaging become nothing, not landmarks. The string
//!    kept is the line as read (the filter's landmarks are strings as seen). A line that may be
//!    a fragment — its box within [`IdentificationConfig::edge_margin_px`] of the image's edge,
//!    or a fifth of a strip beside it (two box heights wide left and right, one high above and
//!    below) [`IdentificationConfig::occluder_step_m`] nearer in the depth image (a shelf's top
//!    or end hiding part of a sign) — is dropped and counted: "ice" read off
//!    "juice" would match "rice", and put rice in the tea aisle.
//! 4. **Lifting**: the line box's depth is the median of the finite depth pixels inside it
//!    (the board behind printed letters is at the letters' depth); with none (a hole in the
//!    depth image: glare, dark ink on some sensors, range limits), the box grows by half its
//!    height on every side, up to [`IdentificationConfig::depth_search_steps`] times; still none,
//!    the line is dropped and counted. The box centre at that depth is unprojected with the
//!    intrinsics and carried into the robot's base frame by the camera's extrinsics
//!    ([`contextslam_hal::CameraPose`]).
//! 5. **Measurement**: as range and bearing on the floor plane (the filter's landmark model),
//!    with σ_r = `sigma_range_base` + `sigma_range_per_m2`·z² (stereo and structured-light depth
//!    error grows with the square of depth) and σ_θ = `sigma_bearing`.
//!
//! Everything but step 1 is plain code, built without the `ocr` feature and tested on its own.

use crate::plane_rectification::RectificationConfig;
#[cfg(feature = "ocr")]
use crate::plane_rectification::{mul3, oblique_planes};
use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::context_map::TEXT_MAX_BYTES;
use contextslam_core::product_match::term_matches;
use contextslam_core::time::Timestamp;
use contextslam_hal::{CameraPose, PinholeIntrinsics, TextSighting};
use thiserror::Error;

/// Errors of OCR and of its output.
#[derive(Debug, Error)]
pub enum OcrError {
    /// Tesseract's TSV output is malformed.
    #[error("Tesseract TSV line {line}: field `{field}`: {reason}")]
    Tsv {
        /// 1-based line of the TSV text.
        line: usize,
        /// The column.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Tesseract could not start (no `eng` traineddata: Debian's tesseract-ocr-eng).
    #[error(
        "Tesseract: cannot initialise language `{lang}` (data path {data_path:?}; Debian package tesseract-ocr-{lang}, installed by scripts/setup)"
    )]
    Init {
        /// The language.
        lang: String,
        /// The data path asked for (`None`: Tesseract's default).
        data_path: Option<String>,
    },
    /// Tesseract refused a setting or an image.
    #[error("Tesseract: {0}")]
    Engine(String),
    /// A depth image whose size does not match the intrinsics.
    #[error("depth image: {got} pixels for a {width}×{height} camera")]
    DepthSize {
        /// Pixels given.
        got: usize,
        /// The camera's width.
        width: u32,
        /// The camera's height.
        height: u32,
    },
    /// An RGB image whose size does not match the intrinsics.
    #[error("RGB image: {got_width}×{got_height} pixels for a {width}×{height} camera")]
    ImageSize {
        /// The image's width.
        got_width: u32,
        /// The image's height.
        got_height: u32,
        /// The camera's width.
        width: u32,
        /// The camera's height.
        height: u32,
    },
    /// Intrinsics that describe no camera.
    #[error("camera intrinsics {0:?}: need 1..=8192 px sides, finite positive focal lengths")]
    BadIntrinsics(PinholeIntrinsics),
}

/// Tesseract's `(block, paragraph, line)` numbers of a word.
pub type LineKey = (u32, u32, u32);

/// The second OCR pass's scale of the image (see the [module docs](self)).
pub const SECOND_PASS_SCALE: f32 = 0.5;

/// Block numbers of the words of pass `p` (0 the full-size one, 1 the half-size one, 2… the
/// rectified views) start at `p ×` this, so one pass's lines never join another's.
pub const SECOND_PASS_BLOCK: u32 = 1 << 20;

/// One line of OCR words: Tesseract's key, its words left to right and their box.
struct WordLine<'a> {
    key: LineKey,
    words: Vec<&'a OcrWord>,
    /// `[x0, y0, x1, y1]` (px), `i64` so the box grown or cut by callers cannot overflow.
    bbox: [i64; 4],
}

impl WordLine<'_> {
    /// The words joined by single spaces.
    fn text(&self) -> String {
        self.words
            .iter()
            .map(|w| w.text.as_str())
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// The lines of `words` (words sharing a [`LineKey`]), in order of first appearance: the one
/// grouping that both the second-pass merge and [`read_lines`] read.
fn group_lines(words: &[OcrWord]) -> Vec<WordLine<'_>> {
    let mut lines: Vec<WordLine<'_>> = Vec::new();
    for w in words {
        let b = [
            i64::from(w.left),
            i64::from(w.top),
            i64::from(w.left) + i64::from(w.width),
            i64::from(w.top) + i64::from(w.height),
        ];
        match lines.iter_mut().find(|l| l.key == w.line) {
            Some(l) => {
                l.bbox = [
                    l.bbox[0].min(b[0]),
                    l.bbox[1].min(b[1]),
                    l.bbox[2].max(b[2]),
                    l.bbox[3].max(b[3]),
                ];
                l.words.push(w);
            }
            None => lines.push(WordLine {
                key: w.line,
                words: vec![w],
                bbox: b,
            }),
        }
    }
    for l in &mut lines {
        l.words.sort_by_key(|w| w.left);
    }
    lines
}

/// The words of `second` (a further pass over the same image, its boxes already in the first
/// pass's pixels) to add to `first`'s (the words of the passes before it): every line of it
/// except one whose text a line of `first` with an overlapping box has too (the same sign
/// line, read twice). Its block numbers are moved past `pass ×` [`SECOND_PASS_BLOCK`], so
/// its lines stay its own.
#[must_use]
pub fn merge_pass(first: &[OcrWord], second: Vec<OcrWord>, pass: u32) -> Vec<OcrWord> {
    let seen: Vec<([i64; 4], String)> = group_lines(first)
        .iter()
        .map(|l| (l.bbox, l.text().to_lowercase()))
        .collect();
    let overlaps =
        |a: &[i64; 4], b: &[i64; 4]| a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
    let repeated: Vec<LineKey> = group_lines(&second)
        .iter()
        .filter(|l| {
            let text = l.text().to_lowercase();
            seen.iter()
                .any(|(fb, ft)| *ft == text && overlaps(&l.bbox, fb))
        })
        .map(|l| l.key)
        .collect();
    second
        .into_iter()
        .filter(|w| !repeated.contains(&w.line))
        .map(|mut w| {
            w.line.0 = w
                .line
                .0
                .saturating_add(SECOND_PASS_BLOCK.saturating_mul(pass));
            w
        })
        .collect()
}

/// One word as OCR read it.
#[derive(Clone, Debug, PartialEq)]
pub struct OcrWord {
    /// The word.
    pub text: String,
    /// Box left, top (px).
    pub left: u32,
    /// Box top (px).
    pub top: u32,
    /// Box width (px).
    pub width: u32,
    /// Box height (px).
    pub height: u32,
    /// Tesseract's confidence (0–100).
    pub confidence: f32,
    /// `(block, paragraph, line)`: words sharing it are one line.
    pub line: LineKey,
}

/// Parses Tesseract's TSV output (`level page_num block_num par_num line_num word_num left
/// top width height conf text`): the word rows (level 5) with non-empty text.
///
/// # Errors
/// [`OcrError::Tsv`] naming the line and column of a row that is short or not a number.
pub fn parse_tesseract_tsv(tsv: &str) -> Result<Vec<OcrWord>, OcrError> {
    const FIELDS: [&str; 12] = [
        "level",
        "page_num",
        "block_num",
        "par_num",
        "line_num",
        "word_num",
        "left",
        "top",
        "width",
        "height",
        "conf",
        "text",
    ];
    let mut out = Vec::new();
    for (i, row) in tsv.lines().enumerate() {
        let line = i + 1;
        if row.is_empty() || row.starts_with("level") {
            continue;
        }
        let cols: Vec<&str> = row.splitn(12, '\t').collect();
        if cols.len() < 11 {
            return Err(OcrError::Tsv {
                line,
                field: FIELDS.get(cols.len()).copied().unwrap_or("text"),
                reason: format!("missing: the row has {} of 12 columns", cols.len()),
            });
        }
        let int = |k: usize| -> Result<u32, OcrError> {
            let field = FIELDS.get(k).copied().unwrap_or("?");
            let s = cols.get(k).copied().unwrap_or("");
            s.trim().parse::<u32>().map_err(|e| OcrError::Tsv {
                line,
                field,
                reason: format!("`{s}`: {e}"),
            })
        };
        if int(0)? != 5 {
            continue;
        }
        let text = cols.get(11).map_or("", |t| t.trim());
        if text.is_empty() {
            continue;
        }
        let conf_s = cols.get(10).copied().unwrap_or("");
        let confidence: f32 = conf_s.trim().parse().map_err(|e| OcrError::Tsv {
            line,
            field: "conf",
            reason: format!("`{conf_s}`: {e}"),
        })?;
        if !confidence.is_finite() {
            return Err(OcrError::Tsv {
                line,
                field: "conf",
                reason: format!("`{conf_s}` is not finite"),
            });
        }
        out.push(OcrWord {
            text: text.to_string(),
            left: int(6)?,
            top: int(7)?,
            width: int(8)?,
            height: int(9)?,
            confidence,
            line: (int(2)?, int(3)?, int(4)?),
        });
    }
    Ok(out)
}

/// The settings of step 1's rectified views and of steps 3–5.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdentificationConfig {
    /// Which oblique planes get a view of their own, read as from in front
    /// ([`crate::plane_rectification`]).
    pub rectification: RectificationConfig,
    /// `φ_min` of the dictionary match (as the product function's).
    pub phi_min: f32,
    /// Least Tesseract word confidence (0–100) for a line to count.
    pub min_confidence: f32,
    /// Box growths searched for depth when the box has none.
    pub depth_search_steps: u32,
    /// A line whose box comes this close to the image's edge may be cut by it (px).
    pub edge_margin_px: u32,
    /// A line with something this much nearer (m) right beside its box may be cut by an
    /// occluder (a shelf's end, a pillar).
    pub occluder_step_m: f32,
    /// σ_r at zero depth (m).
    pub sigma_range_base: f32,
    /// σ_r growth per square metre of depth (1/m).
    pub sigma_range_per_m2: f32,
    /// σ_θ (rad).
    pub sigma_bearing: f32,
}

impl Default for IdentificationConfig {
    /// `φ_min` 0.7 (the product function's default), confidence 40, three depth searches, a
    /// 2 px edge margin, a 0.3 m occluder step, a RealSense-class depth error (0.02 m +
    /// 0.005 z²) and 0.01 rad.
    fn default() -> Self {
        IdentificationConfig {
            rectification: RectificationConfig::default(),
            phi_min: 0.7,
            min_confidence: 40.0,
            depth_search_steps: 3,
            edge_margin_px: 2,
            occluder_step_m: 0.3,
            sigma_range_base: 0.02,
            sigma_range_per_m2: 0.005,
            sigma_bearing: 0.01,
        }
    }
}

/// One string identified in a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct TextObservation {
    /// The line as read.
    pub text: String,
    /// The dictionary term it matched.
    pub term: String,
    /// Where it is, in the camera's parent frame (the robot's base) (m).
    pub point: [f32; 3],
    /// Its box centre (px).
    pub pixel: [f32; 2],
    /// The z-depth used (m).
    pub depth: f32,
    /// Least word confidence of the line (0–100).
    pub confidence: f32,
}

impl TextObservation {
    /// As the filter's range-bearing sighting on the floor plane; `None` for a string longer
    /// than the filter's `TEXT_MAX_BYTES` or a point on the robot's own vertical axis.
    #[must_use]
    pub fn sighting(&self, stamp: Timestamp, cfg: &IdentificationConfig) -> Option<TextSighting> {
        if self.text.len() > TEXT_MAX_BYTES {
            return None;
        }
        let measurement = RangeBearing::of_point(
            self.point[0],
            self.point[1],
            cfg.sigma_range_base + cfg.sigma_range_per_m2 * self.depth * self.depth,
            cfg.sigma_bearing,
        )?;
        let mut text = heapless::String::new();
        text.push_str(&self.text).ok()?;
        Some(TextSighting {
            text,
            measurement,
            stamp,
        })
    }
}

/// What a frame gave, and what it lost where.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Identified {
    /// The strings kept.
    pub observations: Vec<TextObservation>,
    /// Words OCR read.
    pub words: usize,
    /// Lines they made.
    pub lines: usize,
    /// Lines no dictionary term matched, or below the confidence.
    pub rejected: usize,
    /// Lines kept by the dictionary but perhaps cut by the image's edge or an occluder.
    pub cut: usize,
    /// Lines kept by the dictionary but with no depth anywhere near them.
    pub no_depth: usize,
}

/// The depth pixels of the box `[x0, x1) × [y0, y1)` clipped to the image, `None` where the
/// image has no depth (not finite, or ≤ 0).
fn box_depths<'a>(
    depth: &'a [f32],
    k: &PinholeIntrinsics,
    b: [i64; 4],
) -> impl Iterator<Item = Option<f32>> + 'a {
    let (w, h) = (i64::from(k.width), i64::from(k.height));
    let (x0, y0) = (b[0].clamp(0, w), b[1].clamp(0, h));
    let (x1, y1) = (b[2].clamp(0, w), b[3].clamp(0, h));
    (y0..y1).flat_map(move |y| {
        (x0..x1).map(move |x| {
            usize::try_from(y * w + x)
                .ok()
                .and_then(|i| depth.get(i).copied())
                .filter(|d| d.is_finite() && *d > 0.0)
        })
    })
}

/// The median depth inside the box; `None` when it has none.
fn median_depth(depth: &[f32], k: &PinholeIntrinsics, b: [i64; 4]) -> Option<f32> {
    let mut vals: Vec<f32> = box_depths(depth, k, b).flatten().collect();
    if vals.is_empty() {
        return None;
    }
    let mid = vals.len() / 2;
    let (_, m, _) = vals.select_nth_unstable_by(mid, f32::total_cmp);
    Some(*m)
}

/// The share of the box's pixels with a depth below `limit`; 0 for an empty box.
fn nearer_share(depth: &[f32], k: &PinholeIntrinsics, b: [i64; 4], limit: f32) -> f32 {
    let (mut near, mut all) = (0u32, 0u32);
    for d in box_depths(depth, k, b) {
        all += 1;
        near += u32::from(d.is_some_and(|d| d < limit));
    }
    if all == 0 {
        0.0
    } else {
        near as f32 / all as f32
    }
}

/// One line of a frame, as read, with where it is.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadLine {
    /// Its words, left to right, joined by single spaces.
    pub text: String,
    /// Least word confidence (0–100).
    pub confidence: f32,
    /// Its box centre (px).
    pub pixel: [f32; 2],
    /// The z-depth found for it (m), `None` where the depth image has none near it.
    pub depth: Option<f32>,
    /// Its point in the camera's parent frame (m), with the depth.
    pub point: Option<[f32; 3]>,
    /// Its box touches the image's edge, or something nearer stands right beside it: the
    /// line may be a fragment of a longer string ("ice" of "juice").
    pub maybe_cut: bool,
}

fn check_frame(depth: &[f32], k: &PinholeIntrinsics) -> Result<(), OcrError> {
    if !k.is_valid() {
        return Err(OcrError::BadIntrinsics(*k));
    }
    if depth.len() != k.width as usize * k.height as usize {
        return Err(OcrError::DepthSize {
            got: depth.len(),
            width: k.width,
            height: k.height,
        });
    }
    Ok(())
}

/// Steps 2 and 4 on one frame's OCR words, its depth image (row-major z-depth, m; `NaN` or
/// ≤ 0 for none), the camera's intrinsics and its pose in the parent frame: every line, in
/// order of first appearance, with its point where there is depth.
///
/// # Errors
/// [`OcrError::DepthSize`] when the depth image does not match the intrinsics,
/// [`OcrError::BadIntrinsics`] for intrinsics that describe no camera.
pub fn read_lines(
    words: &[OcrWord],
    depth: &[f32],
    k: &PinholeIntrinsics,
    camera: &CameraPose,
    cfg: &IdentificationConfig,
) -> Result<Vec<ReadLine>, OcrError> {
    check_frame(depth, k)?;
    let lines = group_lines(words);
    let mut out = Vec::with_capacity(lines.len());
    for line in lines {
        let text = line.text();
        let confidence = line
            .words
            .iter()
            .map(|w| w.confidence)
            .fold(f32::INFINITY, f32::min);
        let [x0, y0, x1, y1] = line.bbox;
        let grow = ((y1 - y0) / 2).max(1);
        let z = (0..=i64::from(cfg.depth_search_steps)).find_map(|s| {
            let g = grow * s;
            median_depth(depth, k, [x0 - g, y0 - g, x1 + g, y1 + g])
        });
        let pixel = [0.5 * (x0 + x1) as f32, 0.5 * (y0 + y1) as f32];
        let m = i64::from(cfg.edge_margin_px);
        let at_edge =
            x0 <= m || y0 <= m || x1 >= i64::from(k.width) - m || y1 >= i64::from(k.height) - m;
        // The strips around the box, two box heights wide left and right, one high above
        // and below: cut when a fifth of one is nearer by the step.
        let hgt = (y1 - y0).max(1);
        let occluded = z.is_some_and(|z| {
            [
                [x0 - 2 * hgt, y0, x0, y1],
                [x1, y0, x1 + 2 * hgt, y1],
                [x0, y0 - hgt, x1, y0],
                [x0, y1, x1, y1 + hgt],
            ]
            .into_iter()
            .any(|b| nearer_share(depth, k, b, z - cfg.occluder_step_m) >= 0.2)
        });
        out.push(ReadLine {
            text,
            confidence,
            pixel,
            depth: z,
            point: z.map(|z| camera.to_parent(k.unproject(pixel[0], pixel[1], z))),
            maybe_cut: at_edge || occluded,
        });
    }
    Ok(out)
}

/// Steps 2–5: [`read_lines`], then the dictionary filter; a kept line without depth is
/// counted, not kept.
///
/// # Errors
/// As [`read_lines`].
pub fn identify(
    words: &[OcrWord],
    depth: &[f32],
    k: &PinholeIntrinsics,
    camera: &CameraPose,
    dictionary: &[&str],
    cfg: &IdentificationConfig,
) -> Result<Identified, OcrError> {
    let lines = read_lines(words, depth, k, camera, cfg)?;
    let mut out = Identified {
        words: words.len(),
        lines: lines.len(),
        ..Identified::default()
    };
    for line in lines {
        let term = dictionary
            .iter()
            .find(|t| term_matches(t, &line.text, cfg.phi_min));
        let Some(term) = term.filter(|_| line.confidence >= cfg.min_confidence) else {
            out.rejected += 1;
            continue;
        };
        if line.maybe_cut {
            out.cut += 1;
            continue;
        }
        let (Some(depth), Some(point)) = (line.depth, line.point) else {
            out.no_depth += 1;
            continue;
        };
        out.observations.push(TextObservation {
            text: line.text,
            term: (*term).to_string(),
            point,
            pixel: line.pixel,
            depth,
            confidence: line.confidence,
        });
    }
    Ok(out)
}

/// Tesseract, set up for scene text.
#[cfg(feature = "ocr")]
pub struct TesseractReader {
    engine: leptess::LepTess,
    /// Plane views read so far ([`TesseractReader::read_rgbd`]).
    views_read: u64,
}

#[cfg(feature = "ocr")]
impl TesseractReader {
    /// Starts Tesseract with English (`data_path` `None`: Debian's tessdata).
    ///
    /// # Errors
    /// [`OcrError::Init`] without the language data, [`OcrError::Engine`] when a setting is
    /// refused.
    pub fn new(data_path: Option<&str>) -> Result<Self, OcrError> {
        let mut engine = leptess::LepTess::new(data_path, "eng").map_err(|_| OcrError::Init {
            lang: "eng".to_string(),
            data_path: data_path.map(str::to_string),
        })?;
        // 11: sparse text — words anywhere, in no particular layout (a scene, not a page).
        engine
            .set_variable(leptess::Variable::TesseditPagesegMode, "11")
            .map_err(|e| OcrError::Engine(format!("tessedit_pageseg_mode: {e}")))?;
        // Its diagnostics ("Detected 2 diacritics") would interleave with the command's output.
        engine
            .set_variable(leptess::Variable::DebugFile, "/dev/null")
            .map_err(|e| OcrError::Engine(format!("debug_file: {e}")))?;
        Ok(TesseractReader {
            engine,
            views_read: 0,
        })
    }

    /// Reads the words of an RGB image: at full size, then at [`SECOND_PASS_SCALE`] (the
    /// second pass's new lines added by [`merge_pass`], their boxes in full-size
    /// pixels).
    ///
    /// # Errors
    /// [`OcrError::Engine`] when Tesseract refuses the image or its output is not UTF-8,
    /// [`OcrError::Tsv`] when that output is malformed.
    pub fn read(&mut self, rgb: &image::RgbImage) -> Result<Vec<OcrWord>, OcrError> {
        let mut words = self.read_once(rgb)?;
        let (w, h) = rgb.dimensions();
        let (sw, sh) = (
            (w as f32 * SECOND_PASS_SCALE).round() as u32,
            (h as f32 * SECOND_PASS_SCALE).round() as u32,
        );
        if sw >= 1 && sh >= 1 {
            let small = image::imageops::resize(rgb, sw, sh, image::imageops::FilterType::Triangle);
            let up = |v: u32| (v as f32 / SECOND_PASS_SCALE).round() as u32;
            let second = self
                .read_once(&small)?
                .into_iter()
                .map(|mut word| {
                    word.left = up(word.left);
                    word.top = up(word.top);
                    word.width = up(word.width);
                    word.height = up(word.height);
                    word
                })
                .collect();
            let extra = merge_pass(&words, second, 1);
            words.extend(extra);
        }
        Ok(words)
    }

    /// [`TesseractReader::read`], then one pass over the view of each oblique plane the depth
    /// image shows ([`crate::plane_rectification`]): a board seen from the side read as if
    /// from in front. The views' new lines are added by [`merge_pass`], their boxes mapped
    /// back into the frame's pixels.
    ///
    /// # Errors
    /// As [`TesseractReader::read`]; [`OcrError::BadIntrinsics`], [`OcrError::DepthSize`] or
    /// [`OcrError::ImageSize`] when the intrinsics describe no camera or the images do not
    /// match them.
    pub fn read_rgbd(
        &mut self,
        rgb: &image::RgbImage,
        depth: &[f32],
        k: &PinholeIntrinsics,
        camera: &CameraPose,
        cfg: &IdentificationConfig,
    ) -> Result<Vec<OcrWord>, OcrError> {
        check_frame(depth, k)?;
        let (got_width, got_height) = rgb.dimensions();
        if (got_width, got_height) != (k.width, k.height) {
            return Err(OcrError::ImageSize {
                got_width,
                got_height,
                width: k.width,
                height: k.height,
            });
        }
        let mut words = self.read(rgb)?;
        let views = oblique_planes(depth, k, camera, &cfg.rectification);
        for (pass, view) in (2u32..).zip(&views) {
            let seen = self.read_once(&warp_to_view(rgb, view)?)?;
            self.views_read += 1;
            let (w, h) = (k.width as f32, k.height as f32);
            let back: Vec<OcrWord> = seen
                .into_iter()
                .filter_map(|mut word| {
                    let b = view.image_box([
                        word.left as f32,
                        word.top as f32,
                        (word.left + word.width) as f32,
                        (word.top + word.height) as f32,
                    ])?;
                    let (x0, y0) = (b[0].clamp(0.0, w), b[1].clamp(0.0, h));
                    let (x1, y1) = (b[2].clamp(0.0, w), b[3].clamp(0.0, h));
                    // A word that maps outside the frame was read off the view's margin.
                    if x1 <= x0 || y1 <= y0 {
                        return None;
                    }
                    word.left = x0 as u32;
                    word.top = y0 as u32;
                    word.width = (x1 - x0).ceil() as u32;
                    word.height = (y1 - y0).ceil() as u32;
                    Some(word)
                })
                .collect();
            let extra = merge_pass(&words, back, pass);
            words.extend(extra);
        }
        Ok(words)
    }

    /// Plane views read since the reader started (each one Tesseract pass more).
    #[must_use]
    pub fn views_read(&self) -> u64 {
        self.views_read
    }

    /// One Tesseract pass over `rgb`.
    fn read_once(&mut self, rgb: &image::RgbImage) -> Result<Vec<OcrWord>, OcrError> {
        // Binary PNM: what Leptonica reads from memory without a codec.
        let (w, h) = rgb.dimensions();
        let mut pnm = format!("P6\n{w} {h}\n255\n").into_bytes();
        pnm.extend_from_slice(rgb.as_raw());
        self.engine
            .set_image_from_mem(&pnm)
            .map_err(|e| OcrError::Engine(format!("image: {e}")))?;
        // Scene images carry no resolution: a nominal 300 dpi silences Tesseract's guess.
        self.engine.set_source_resolution(300);
        let tsv = self
            .engine
            .get_tsv_text(0)
            .map_err(|e| OcrError::Engine(format!("TSV output: {e}")))?;
        parse_tesseract_tsv(&tsv)
    }
}

/// The image of a plane's view: `rgb` resampled (bilinear, kornia-imgproc's perspective
/// warp) through the view's homography, black where the view sees outside the frame.
#[cfg(feature = "ocr")]
fn warp_to_view(
    rgb: &image::RgbImage,
    view: &crate::plane_rectification::PlaneView,
) -> Result<image::RgbImage, OcrError> {
    use kornia_image::{Image, ImageSize};
    let engine = |e: kornia_image::ImageError| OcrError::Engine(format!("view warp: {e}"));
    let (w, h) = rgb.dimensions();
    let src = Image::<u8, 3>::new(
        ImageSize {
            width: w as usize,
            height: h as usize,
        },
        rgb.as_raw().clone(),
    )
    .map_err(engine)?;
    let mut dst = Image::<u8, 3>::from_size_val(
        ImageSize {
            width: view.width as usize,
            height: view.height as usize,
        },
        0,
    )
    .map_err(engine)?;
    // kornia's pixel (x, y) is this crate's (x + ½, y + ½): M = T(−½) · H · T(½).
    let hm = view.to_view;
    let shift = |m: [f32; 9]| {
        let t = [1.0, 0.0, 0.5, 0.0, 1.0, 0.5, 0.0, 0.0, 1.0];
        let ti = [1.0, 0.0, -0.5, 0.0, 1.0, -0.5, 0.0, 0.0, 1.0];
        mul3(&ti, &mul3(&m, &t))
    };
    kornia_imgproc::warp::warp_perspective_u8(&src, &mut dst, &shift(hm)).map_err(engine)?;
    image::RgbImage::from_raw(view.width, view.height, dst.into_vec())
        .ok_or_else(|| OcrError::Engine("view warp: wrong buffer size".to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn camera() -> PinholeIntrinsics {
        PinholeIntrinsics {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
        }
    }

    fn all_words(a: &[OcrWord], b: &[OcrWord]) -> Vec<OcrWord> {
        a.iter().chain(b).cloned().collect()
    }

    fn word(text: &str, left: u32, line: LineKey) -> OcrWord {
        OcrWord {
            text: text.to_string(),
            left,
            top: 20,
            width: 6,
            height: 4,
            confidence: 90.0,
            line,
        }
    }

    #[test]
    fn a_line_both_passes_read_is_kept_once_and_new_lines_are_added_as_their_own() {
        // First pass: "home care" on line 1 at x 10–30, "tea" on line 2 at x 40–46.
        let first = vec![
            word("home", 10, (1, 1, 1)),
            word("care", 24, (1, 1, 1)),
            word("tea", 40, (1, 1, 2)),
        ];
        let second = vec![
            // The same line, read again over the same place (case differs): dropped.
            word("Home", 11, (1, 1, 7)),
            word("Care", 25, (1, 1, 7)),
            // The same place, read differently (the first pass misread it): kept.
            word("tee", 40, (1, 1, 8)),
            // The same text elsewhere in the frame (a second sign): kept.
            word("tea", 50, (1, 1, 9)),
            // A line the first pass missed: kept.
            word("pasta", 5, (2, 1, 1)),
        ];
        let added = merge_pass(&first, second, 1);
        let texts: Vec<&str> = added.iter().map(|w| w.text.as_str()).collect();
        assert_eq!(texts, ["tee", "tea", "pasta"]);
        // Their lines are their own: none shares a key with a first-pass line.
        assert!(added.iter().all(|w| w.line.0 >= SECOND_PASS_BLOCK));
        // A third pass's lines move past the second's.
        let third = merge_pass(
            &all_words(&first, &added),
            vec![word("rice", 5, (1, 1, 1))],
            2,
        );
        assert_eq!(third[0].line.0, 1 + 2 * SECOND_PASS_BLOCK);
        assert!(added.iter().all(|w| first.iter().all(|f| f.line != w.line)));
        // So the lines of the merged words are the first pass's plus the new ones.
        let mut all = first.clone();
        all.extend(added);
        let lines = read_lines(
            &all,
            &vec![2.0; 64 * 48],
            &camera(),
            &LEVEL,
            &IdentificationConfig::default(),
        )
        .unwrap();
        let texts: Vec<&str> = lines.iter().map(|l| l.text.as_str()).collect();
        assert_eq!(texts, ["home care", "tea", "tee", "tea", "pasta"]);
    }

    const LEVEL: CameraPose = CameraPose {
        position: [0.0, 0.0, 1.0],
        yaw: 0.0,
        pitch: 0.0,
    };

    #[test]
    fn tsv_words_are_parsed_and_a_bad_field_is_named() {
        let tsv = "level\tpage_num\tblock_num\tpar_num\tline_num\tword_num\tleft\ttop\twidth\theight\tconf\ttext\n\
                   1\t1\t0\t0\t0\t0\t0\t0\t640\t480\t-1\t\n\
                   5\t1\t1\t1\t1\t1\t100\t50\t40\t12\t91.5\tCEREAL\n\
                   5\t1\t1\t1\t2\t1\t100\t70\t40\t12\t88\thome\n\
                   5\t1\t1\t1\t2\t2\t150\t70\t40\t12\t-1\t \n";
        let words = parse_tesseract_tsv(tsv).expect("well formed");
        assert_eq!(words.len(), 2);
        assert_eq!(words[0].text, "CEREAL");
        assert_eq!((words[0].left, words[0].top, words[0].width), (100, 50, 40));
        assert_eq!(words[1].line, (1, 1, 2));
        let bad = "5\t1\t1\t1\t1\t1\tleft?\t50\t40\t12\t91\tx\n";
        let e = parse_tesseract_tsv(bad).expect_err("not a number");
        let msg = e.to_string();
        assert!(msg.contains("line 1") && msg.contains("`left`"), "{msg}");
        let short = "5\t1\t1\n";
        assert!(parse_tesseract_tsv(short).is_err());
    }

    #[test]
    fn a_dictionary_line_is_lifted_to_its_point_and_noise_is_dropped() {
        let k = camera();
        let depth = vec![2.0; 64 * 48];
        let words = [
            word("home", 26, (1, 1, 1)),
            word("CARE", 33, (1, 1, 1)),
            word("xkq!", 2, (1, 1, 2)),
        ];
        let r = identify(
            &words,
            &depth,
            &k,
            &LEVEL,
            &["home care", "tea"],
            &Default::default(),
        )
        .expect("sizes match");
        assert_eq!(
            (r.words, r.lines, r.rejected, r.cut, r.no_depth),
            (3, 2, 1, 0, 0)
        );
        let o = &r.observations[0];
        assert_eq!(o.text, "home CARE");
        assert_eq!(o.term, "home care");
        // Box x 26..39, y 20..24: centre (32.5, 22) → 2 m ahead, slightly left, slightly up.
        assert!((o.point[0] - 2.0).abs() < 1e-4, "{:?}", o.point);
        assert!((o.point[1] + 0.02).abs() < 1e-4, "{:?}", o.point);
        assert!(
            (o.point[2] - (1.0 + 2.0 * 2.0 / 50.0)).abs() < 1e-4,
            "{:?}",
            o.point
        );
        let s = o
            .sighting(Timestamp(5), &Default::default())
            .expect("in front");
        assert!((s.measurement.range - o.point[0].hypot(o.point[1])).abs() < 1e-5);
        assert!((s.measurement.sigma_range - (0.02 + 0.005 * 4.0)).abs() < 1e-6);
    }

    #[test]
    fn depth_holes_are_bridged_and_a_line_without_depth_is_counted() {
        let k = camera();
        let mut depth = vec![f32::NAN; 64 * 48];
        // Depth only in a ring around the word's box.
        for y in 17..28usize {
            for x in 22..44usize {
                if !(19..25).contains(&y) || !(25..41).contains(&x) {
                    depth[y * 64 + x] = 3.0;
                }
            }
        }
        let words = [word("tea", 28, (1, 1, 1))];
        let cfg = IdentificationConfig::default();
        let r = identify(&words, &depth, &k, &LEVEL, &["tea"], &cfg).expect("sizes match");
        assert_eq!(r.observations.len(), 1);
        assert!((r.observations[0].depth - 3.0).abs() < 1e-6);
        let none = vec![f32::NAN; 64 * 48];
        let r = identify(&words, &none, &k, &LEVEL, &["tea"], &cfg).expect("sizes match");
        assert_eq!((r.observations.len(), r.no_depth), (0, 1));
        let e = identify(&words, &none[..10], &k, &LEVEL, &["tea"], &cfg).expect_err("short");
        assert!(e.to_string().contains("10 pixels"), "{e}");
    }

    #[test]
    fn a_line_at_the_image_edge_or_beside_an_occluder_is_dropped_as_maybe_cut() {
        let k = camera();
        let cfg = IdentificationConfig::default();
        let mut depth = vec![3.0; 64 * 48];
        let at_edge = [word("tea", 0, (1, 1, 1))];
        let r = identify(&at_edge, &depth, &k, &LEVEL, &["tea"], &cfg).expect("sizes match");
        assert_eq!((r.observations.len(), r.cut), (0, 1));
        // A shelf's end 1 m nearer, just right of the word's box (x 28..34).
        for y in 0..48usize {
            for x in 34..40usize {
                depth[y * 64 + x] = 2.0;
            }
        }
        let beside = [word("tea", 28, (1, 1, 1))];
        let r = identify(&beside, &depth, &k, &LEVEL, &["tea"], &cfg).expect("sizes match");
        assert_eq!((r.observations.len(), r.cut), (0, 1));
        // Farther things beside it (the wall behind a sign) do not cut it.
        for d in depth.iter_mut() {
            if *d < 2.5 {
                *d = 6.0;
            }
        }
        let r = identify(&beside, &depth, &k, &LEVEL, &["tea"], &cfg).expect("sizes match");
        assert_eq!((r.observations.len(), r.cut), (1, 0));
    }

    proptest! {
        /// Any words, boxes and depths: no panic, every count adds up, every point finite.
        #[test]
        fn identify_is_total(
            raw in proptest::collection::vec(
                ("[a-zA-Z ]{0,12}", 0u32..100, 0u32..80, 0u32..90, 0u32..60, -5.0f32..100.0, 0u32..4),
                0..20,
            ),
            depths in proptest::collection::vec(prop_oneof![Just(f32::NAN), 0.0f32..12.0], 64 * 48),
        ) {
            let words: Vec<OcrWord> = raw
                .into_iter()
                .map(|(text, left, top, width, height, confidence, l)| OcrWord {
                    text, left, top, width, height, confidence, line: (1, 1, l),
                })
                .collect();
            let r = identify(&words, &depths, &camera(), &LEVEL, &["tea", "cereal"], &Default::default())
                .expect("sizes match");
            prop_assert_eq!(r.lines, r.rejected + r.cut + r.no_depth + r.observations.len());
            for o in &r.observations {
                prop_assert!(o.point.iter().all(|v| v.is_finite()) && o.depth > 0.0);
            }
        }
    }
}
