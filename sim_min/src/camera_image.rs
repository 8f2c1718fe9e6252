//! Rendered camera images: the simulator's text camera as an RGB-D camera (issue 7: "signs and
//! tags projected through a pinhole model, text drawn with a real font"), so Context
//! Identification (§3.2) can run real OCR on what the robot would see.
//!
//! # The scene
//! Built once from a [`World`]: every sign side and poster is a flat board facing its
//! `facing` direction, white with its strings drawn in black with a TrueType font (the
//! world's `letter_height` is the font's capital height; strings are drawn as written, centred
//! on the same heights as [`crate::sensors::text_targets`] places them, a line too wide for
//! its board is narrowed to fit; a sign's board has a border of half a letter height around
//! the `size` its strings are spaced over). Walls (to their height), shelves (boxes to their height) and
//! pillars (cylinders) are flat-shaded occluders; the floor is a grey plane. Product tags are
//! drawn when the caller gives their printed patterns ([`SceneRenderer::add_tags`]: the
//! simulator does not hold a tag family's codebook; the detector's library does). People are
//! drawn when the caller gives where they are at the frame's time
//! ([`SceneRenderer::render_with_people`]): each as the upright cylinder that encloses both
//! legs, to the person's height, in the colour of clothes — the body the geometric text
//! camera's line of sight already stops at ([`crate::raycast::PersonBody::bounding_circle`]),
//! so a shopper hides a sign in a rendered frame where it hides it from that camera.
//!
//! # The camera
//! A pinhole camera ([`PinholeIntrinsics`], no lens distortion) at a [`CameraPose`] (position, yaw,
//! upward pitch). Each pixel's ray, through the pixel's centre, is intersected with every
//! primitive; the nearest hit gives the colour and the depth. A board is seen from its front
//! only. Depth is the z-depth along the optical axis (m), as RGB-D cameras report it, `NaN`
//! where the ray meets nothing within [`Look::max_depth_m`] or where a dropout removed it.
//! Board textures are sampled bilinearly from a box-filtered pyramid at the level of the
//! pixel's footprint, so far text is averaged, not aliased.
//!
//! # The look
//! [`Look`] sets the lighting (a gain on every colour), a Gaussian blur (optics and motion),
//! Gaussian pixel noise and a fraction of depth pixels dropped at random — all seeded, so a
//! frame is a function of the scene, the pose and the look.

use crate::world::World;
pub use ab_glyph::FontVec;
use ab_glyph::{Font, PxScale, ScaleFont, point};
use contextslam_core::rng::SlamRng;
pub use contextslam_hal::{CameraPose, PinholeIntrinsics};
use image::{GrayImage, Luma, RgbImage};
use std::f32::consts::PI;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// A bold sans-serif from Debian's `fonts-dejavu-core` (installed by `scripts/setup`).
pub const DEFAULT_FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf";

/// Board texture resolution (texels per metre): 1 mm texels.
pub const TEXELS_PER_M: f32 = 1000.0;

/// Largest board texture side (texels): a board larger than 8 m is drawn coarser.
pub const MAX_TEXTURE_SIDE: u32 = 8192;

/// Errors building a scene or loading its font.
#[derive(Debug, Error)]
pub enum RenderError {
    /// The font file could not be read.
    #[error("font {path}: {source} (Debian package fonts-dejavu-core, installed by scripts/setup)")]
    FontRead {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The font file is not a font.
    #[error("font {path}: not a TrueType/OpenType font")]
    FontParse {
        /// The file.
        path: PathBuf,
    },
    /// A world element with non-finite or non-positive geometry.
    #[error("{what}: {reason}")]
    BadElement {
        /// Which element (`sign 3`, `poster 0`).
        what: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// A product tag that cannot be drawn.
    #[error("tag {id}: {reason}")]
    BadTag {
        /// The tag's id.
        id: u32,
        /// What is wrong.
        reason: String,
    },
    /// Intrinsics that describe no camera.
    #[error("camera intrinsics {0:?}: need 1..=8192 px sides, finite positive focal lengths")]
    BadIntrinsics(PinholeIntrinsics),
}

/// Loads a font file.
///
/// # Errors
/// [`RenderError::FontRead`] or [`RenderError::FontParse`], naming the file.
pub fn load_font(path: &Path) -> Result<FontVec, RenderError> {
    let bytes = std::fs::read(path).map_err(|source| RenderError::FontRead {
        path: path.to_path_buf(),
        source,
    })?;
    FontVec::try_from_vec(bytes).map_err(|_| RenderError::FontParse {
        path: path.to_path_buf(),
    })
}

/// The camera of [`crate::sensors::LegibilityCameraConfig`]: square pixels, principal point at
/// the centre.
#[must_use]
pub fn legibility_intrinsics(c: &crate::sensors::LegibilityCameraConfig) -> PinholeIntrinsics {
    let f = c.focal_px();
    PinholeIntrinsics {
        width: c.width_px,
        height: c.height_px,
        fx: f,
        fy: f,
        cx: c.width_px as f32 * 0.5,
        cy: c.height_px as f32 * 0.5,
    }
}

/// One of the torso cameras the tag camera models (`c.hfov_rad` is all three together: one
/// ahead, one to each side), rendered at 640 × 480 with square pixels.
#[must_use]
pub fn tag_camera_intrinsics(c: &crate::sensors::TagCameraConfig) -> PinholeIntrinsics {
    let (w, h) = (640_u32, 480_u32);
    let f = 0.5 * w as f32 / (c.hfov_rad / 6.0).tan();
    PinholeIntrinsics {
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: w as f32 * 0.5,
        cy: h as f32 * 0.5,
    }
}

/// Lighting, blur, noise and depth dropouts of a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Look {
    /// Gain on every colour (1 = the scene's own light; 0.3 dim, 1.6 over-exposed).
    pub gain: f32,
    /// Gaussian blur σ (px); 0 = none.
    pub blur_sigma_px: f32,
    /// Gaussian noise σ on each 8-bit channel.
    pub noise_sigma: f32,
    /// Fraction of depth pixels removed (`NaN`), at random.
    pub depth_dropout: f32,
    /// Farthest depth reported (m).
    pub max_depth_m: f32,
    /// Seed of the noise and the dropouts.
    pub seed: u64,
}

impl Default for Look {
    /// Even light, a slight blur (σ 0.6 px), noise σ 2, no dropouts, depth to 10 m.
    fn default() -> Self {
        Look {
            gain: 1.0,
            blur_sigma_px: 0.6,
            noise_sigma: 2.0,
            depth_dropout: 0.0,
            max_depth_m: 10.0,
            seed: 1,
        }
    }
}

/// A named look, for the tables.
#[derive(Clone, Copy, Debug)]
pub struct NamedLook {
    /// Its name in the tables.
    pub name: &'static str,
    /// The look.
    pub look: Look,
}

/// The looks of the image figures (OCR and tags): even light, dim and noisy, over-exposed, blurred.
#[must_use]
pub fn standard_looks() -> Vec<NamedLook> {
    let even = Look::default();
    vec![
        NamedLook {
            name: "even",
            look: even,
        },
        NamedLook {
            name: "dim",
            look: Look {
                gain: 0.35,
                noise_sigma: 4.0,
                ..even
            },
        },
        NamedLook {
            name: "bright",
            look: Look { gain: 1.6, ..even },
        },
        NamedLook {
            name: "blur",
            look: Look {
                blur_sigma_px: 1.5,
                ..even
            },
        },
    ]
}

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    /// The colour image.
    pub rgb: RgbImage,
    /// Row-major z-depth (m), `NaN` where none.
    pub depth: Vec<f32>,
    /// The camera it was taken with.
    pub intrinsics: PinholeIntrinsics,
    /// Where it was taken from.
    pub pose: CameraPose,
}

impl RenderedFrame {
    /// The depth at pixel `(u, v)`, `None` outside the image or where there is none.
    #[must_use]
    pub fn depth_at(&self, u: u32, v: u32) -> Option<f32> {
        if u >= self.intrinsics.width || v >= self.intrinsics.height {
            return None;
        }
        let i = v as usize * self.intrinsics.width as usize + u as usize;
        self.depth.get(i).copied().filter(|d| d.is_finite())
    }
}

/// A board's texture as a pyramid of box-filtered levels (level 0 = full resolution).
#[derive(Clone, Debug)]
struct Pyramid {
    levels: Vec<GrayImage>,
}

impl Pyramid {
    fn new(base: GrayImage) -> Self {
        let mut levels = vec![base];
        while let Some(last) = levels.last() {
            let (w, h) = last.dimensions();
            if w < 4 || h < 4 {
                break;
            }
            let (nw, nh) = (w / 2, h / 2);
            let mut next = GrayImage::new(nw, nh);
            for y in 0..nh {
                for x in 0..nw {
                    let s: u32 = [(0, 0), (1, 0), (0, 1), (1, 1)]
                        .iter()
                        .map(|&(dx, dy)| u32::from(last.get_pixel(2 * x + dx, 2 * y + dy)[0]))
                        .sum();
                    next.put_pixel(x, y, Luma([(s / 4) as u8]));
                }
            }
            levels.push(next);
        }
        Pyramid { levels }
    }

    /// Bilinear sample at texture coordinates `(s, t)` in [0, 1]² of the level whose texel
    /// matches `footprint` level-0 texels.
    fn sample(&self, s: f32, t: f32, footprint: f32) -> f32 {
        let level = if footprint > 1.0 {
            (footprint.log2().floor() as usize).min(self.levels.len() - 1)
        } else {
            0
        };
        let img = &self.levels[level];
        let (w, h) = img.dimensions();
        let x = (s * w as f32 - 0.5).clamp(0.0, (w - 1) as f32);
        let y = (t * h as f32 - 0.5).clamp(0.0, (h - 1) as f32);
        let (x0, y0) = (x.floor() as u32, y.floor() as u32);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let g = |xx, yy| f32::from(img.get_pixel(xx, yy)[0]);
        let top = g(x0, y0) * (1.0 - fx) + g(x1, y0) * fx;
        let bottom = g(x0, y1) * (1.0 - fx) + g(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// A textured board, seen from the side its normal points to.
#[derive(Clone, Debug)]
struct Board {
    center: [f32; 3],
    /// Unit vector along the board's width, left to right as its reader sees it.
    u: [f32; 3],
    /// Unit vector up the board.
    v: [f32; 3],
    normal: [f32; 3],
    half: [f32; 2],
    texture: Pyramid,
}

/// The corners of the square [−1, 1]², counter-clockwise.
const UNIT_SQUARE: [[f32; 2]; 4] = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];

/// A flat-shaded occluder.
#[derive(Clone, Copy, Debug)]
enum Solid {
    /// A vertical rectangle from `a` to `b`, floor to `height`.
    Wall {
        a: [f32; 2],
        b: [f32; 2],
        height: f32,
    },
    /// An upright box: centre, half sizes, yaw, height, and its footprint's corners.
    Block {
        footprint: [[f32; 2]; 4],
        center: [f32; 2],
        half: [f32; 2],
        yaw: f32,
        height: f32,
    },
    /// An upright cylinder: a pillar, or a person's body (`person`, drawn in clothes' colour).
    Column {
        center: [f32; 2],
        radius: f32,
        height: f32,
        person: bool,
    },
}

/// A product tag as printed, for [`SceneRenderer::add_tags`]: `cells × cells` squares,
/// row-major from the top left as the tag is seen from its front, `true` for black. The tag's
/// size (the edge its pose is estimated from) is that of its central black square, `black_cells`
/// cells on a side.
///
/// Invariant: `black.len() == cells²`, `0 < black_cells <= cells`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TagPrint {
    /// Cells on a side of the whole print.
    pub cells: u32,
    /// Cells on a side of the black square.
    pub black_cells: u32,
    /// The cells, row-major from the top left, `true` black.
    pub black: Vec<bool>,
}

impl TagPrint {
    /// Whether the invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.black_cells > 0
            && self.black_cells <= self.cells
            && self.cells <= 64
            && self.black.len() == (self.cells * self.cells) as usize
    }
}

/// Texels per printed cell of a tag's texture: its edges stay sharp down to the closest range a
/// tag camera focuses at.
const TEXELS_PER_TAG_CELL: u32 = 16;

/// The world as the renderer draws it.
#[derive(Clone, Debug)]
pub struct SceneRenderer {
    boards: Vec<Board>,
    solids: Vec<Solid>,
}

/// A primitive's pixel rectangle in a frame: `[u0, u1, v0, v1]`, inclusive; the whole image
/// when a corner is behind the camera (the projection is then unbounded).
type ScreenBox = [i64; 4];

/// The pixel rectangle of the convex hull of `corners`.
fn screen_box(corners: &[[f32; 3]], pose: &CameraPose, k: &PinholeIntrinsics) -> ScreenBox {
    let whole = [0, i64::from(k.width) - 1, 0, i64::from(k.height) - 1];
    let mut b = [i64::MAX, i64::MIN, i64::MAX, i64::MIN];
    for &c in corners {
        let q = pose.to_optical(c);
        if q[2] < 0.01 {
            return whole;
        }
        let Some([u, v]) = k.project(q) else {
            return whole;
        };
        b[0] = b[0].min(u.floor() as i64 - 1);
        b[1] = b[1].max(u.ceil() as i64 + 1);
        b[2] = b[2].min(v.floor() as i64 - 1);
        b[3] = b[3].max(v.ceil() as i64 + 1);
    }
    b
}

/// Lays out and draws `lines` (top to bottom) on a white board of `size` metres, each line's
/// capital-height band centred at `centers` (m from the board's bottom).
fn draw_board(
    font: &FontVec,
    lines: &[String],
    centers: &[f32],
    size: [f32; 2],
    letter_height: f32,
) -> GrayImage {
    let ppm = TEXELS_PER_M.min(MAX_TEXTURE_SIDE as f32 / size[0].max(size[1]));
    let w = ((size[0] * ppm).round() as u32).max(2);
    let h = ((size[1] * ppm).round() as u32).max(2);
    let mut img = GrayImage::from_pixel(w, h, Luma([235]));
    // The font's capital height per unit of PxScale, measured on 'H'.
    let probe = PxScale::from(100.0);
    let cap_per_scale = font
        .outline_glyph(
            font.glyph_id('H')
                .with_scale_and_position(probe, point(0.0, 0.0)),
        )
        .map_or(0.7, |g| g.px_bounds().height() / 100.0)
        .max(0.1);
    for (line, &zc) in lines.iter().zip(centers) {
        let mut scale = PxScale::from(letter_height * ppm / cap_per_scale);
        let width_at = |scale: PxScale| {
            let sf = font.as_scaled(scale);
            let mut x = 0.0;
            let mut prev = None;
            for ch in line.chars() {
                let id = font.glyph_id(ch);
                if let Some(p) = prev {
                    x += sf.kern(p, id);
                }
                x += sf.h_advance(id);
                prev = Some(id);
            }
            x
        };
        let mut width = width_at(scale);
        let room = 0.95 * w as f32;
        if width > room {
            scale = PxScale::from(scale.y * room / width);
            width = room;
        }
        let cap_px = scale.y * cap_per_scale;
        let baseline = h as f32 - zc * ppm + 0.5 * cap_px;
        let sf = font.as_scaled(scale);
        let mut x = 0.5 * (w as f32 - width);
        let mut prev = None;
        for ch in line.chars() {
            let id = font.glyph_id(ch);
            if let Some(p) = prev {
                x += sf.kern(p, id);
            }
            let glyph = id.with_scale_and_position(scale, point(x, baseline));
            x += sf.h_advance(id);
            prev = Some(id);
            let Some(outline) = font.outline_glyph(glyph) else {
                continue;
            };
            let bounds = outline.px_bounds();
            outline.draw(|gx, gy, coverage| {
                let px = bounds.min.x as i64 + i64::from(gx);
                let py = bounds.min.y as i64 + i64::from(gy);
                if px < 0 || py < 0 || px >= i64::from(w) || py >= i64::from(h) {
                    return;
                }
                let p = img.get_pixel_mut(px as u32, py as u32);
                let ink = 20.0;
                let c = f32::from(p[0]) * (1.0 - coverage) + ink * coverage;
                p[0] = c.round().clamp(0.0, 255.0) as u8;
            });
        }
    }
    img
}

fn finite(vals: &[f32]) -> bool {
    vals.iter().all(|v| v.is_finite())
}

impl SceneRenderer {
    /// Builds the scene of `world` with `font`.
    ///
    /// # Errors
    /// [`RenderError::BadElement`] for a sign, poster, wall, shelf or pillar whose geometry is
    /// not finite or not positive.
    pub fn new(world: &World, font: &FontVec) -> Result<Self, RenderError> {
        let bad = |what: String, reason| RenderError::BadElement { what, reason };
        let mut boards = Vec::new();
        for (i, s) in world.signs.iter().enumerate() {
            let ok = finite(&[s.position[0], s.position[1], s.height, s.facing])
                && finite(&s.size)
                && s.size[0] > 0.0
                && s.size[1] > 0.0
                && s.letter_height.is_finite()
                && s.letter_height > 0.0;
            if !ok {
                return Err(bad(format!("sign {i}"), "geometry not finite and positive"));
            }
            for (lines, facing, offset) in
                [(&s.front, s.facing, 0.001), (&s.back, s.facing + PI, 0.001)]
            {
                if lines.is_empty() {
                    continue;
                }
                let n = lines.len();
                // The strings are spaced over the world's `size`; the board is drawn with a
                // border of half a letter height around it, as printed signs have.
                let border = 0.5 * s.letter_height;
                let drawn = [s.size[0] + 2.0 * border, s.size[1] + 2.0 * border];
                let centers: Vec<f32> = (0..n)
                    .map(|k| border + s.size[1] * ((n - k) as f32 - 0.5) / n as f32)
                    .collect();
                let texture = draw_board(font, lines, &centers, drawn, s.letter_height);
                boards.push(Board::facing(
                    s.board_centre(),
                    facing,
                    offset,
                    [0.5 * drawn[0], 0.5 * drawn[1]],
                    texture,
                ));
            }
        }
        for (i, p) in world.posters.iter().enumerate() {
            let ok = finite(&[p.position[0], p.position[1], p.height, p.facing])
                && p.letter_height.is_finite()
                && p.letter_height > 0.0;
            if !ok {
                return Err(bad(
                    format!("poster {i}"),
                    "geometry not finite and positive",
                ));
            }
            if p.text.is_empty() {
                continue;
            }
            let n = p.text.len();
            let lh = p.letter_height;
            let longest = p.text.iter().map(|t| t.chars().count()).max().unwrap_or(1);
            // Posters have no size in the world file: as wide as their longest line in a
            // typical bold face (0.75 of the capital height per character), with a margin.
            let size = [
                (longest as f32 * 0.75 * lh / 0.73 + 2.0 * lh).max(4.0 * lh),
                n as f32 * 1.5 * lh + 1.5 * lh,
            ];
            let centers: Vec<f32> = (0..n)
                .map(|k| 0.5 * size[1] + ((n as f32 - 1.0) * 0.5 - k as f32) * 1.5 * lh)
                .collect();
            let texture = draw_board(font, &p.text, &centers, size, lh);
            boards.push(Board::facing(
                [p.position[0], p.position[1], p.height],
                p.facing,
                0.002,
                [0.5 * size[0], 0.5 * size[1]],
                texture,
            ));
        }
        let mut solids = Vec::new();
        for (i, w) in world.walls.iter().enumerate() {
            if !finite(&[w.a[0], w.a[1], w.b[0], w.b[1], w.height]) {
                return Err(bad(format!("wall {i}"), "geometry not finite"));
            }
            solids.push(Solid::Wall {
                a: w.a,
                b: w.b,
                height: w.height,
            });
        }
        for (i, s) in world.shelves.iter().enumerate() {
            if !finite(&[
                s.center[0],
                s.center[1],
                s.size[0],
                s.size[1],
                s.yaw,
                s.height,
            ]) {
                return Err(bad(format!("shelf {i}"), "geometry not finite"));
            }
            solids.push(Solid::Block {
                footprint: s.corners(),
                center: s.center,
                half: [0.5 * s.size[0], 0.5 * s.size[1]],
                yaw: s.yaw,
                height: s.height,
            });
        }
        for (i, p) in world.pillars.iter().enumerate() {
            if !finite(&[p.center[0], p.center[1], p.radius, p.height]) {
                return Err(bad(format!("pillar {i}"), "geometry not finite"));
            }
            solids.push(Solid::Column {
                center: p.center,
                radius: p.radius,
                height: p.height,
                person: false,
            });
        }
        Ok(SceneRenderer { boards, solids })
    }

    /// Adds the world's product tags, each printed as `print(id)` with its black square
    /// `tag_size_m` on a side, centred where [`crate::sensors::tag_targets`] places it (on its
    /// shelf face, facing out), upright. Returns how many were added.
    ///
    /// # Errors
    /// [`RenderError::BadTag`] for a tag that names a missing shelf or has non-finite geometry,
    /// whose id has no print, or whose print breaks [`TagPrint`]'s invariant; a `tag_size_m`
    /// that is not finite and positive is reported against the first tag. Nothing is added then.
    pub fn add_tags(
        &mut self,
        world: &World,
        tag_size_m: f32,
        print: impl Fn(u32) -> Option<TagPrint>,
    ) -> Result<usize, RenderError> {
        let targets = crate::sensors::tag_targets(world).map_err(|e| RenderError::BadTag {
            id: match &e {
                crate::sensors::SensorError::UnknownShelf { tag, .. } => *tag,
                _ => world.tags.first().map_or(0, |t| t.id),
            },
            reason: e.to_string(),
        })?;
        let mut boards = Vec::with_capacity(targets.len());
        for t in &targets {
            if !(tag_size_m.is_finite() && tag_size_m > 0.0) {
                return Err(RenderError::BadTag {
                    id: t.id,
                    reason: format!("tag size {tag_size_m} m is not finite and positive"),
                });
            }
            let Some(p) = print(t.id) else {
                return Err(RenderError::BadTag {
                    id: t.id,
                    reason: "the tag family has no code for this id".to_owned(),
                });
            };
            if !p.is_valid() {
                return Err(RenderError::BadTag {
                    id: t.id,
                    reason: format!(
                        "print of {} cells with a {}-cell black square and {} values",
                        p.cells,
                        p.black_cells,
                        p.black.len()
                    ),
                });
            }
            let side = p.cells * TEXELS_PER_TAG_CELL;
            let texture = GrayImage::from_fn(side, side, |x, y| {
                let cell = (y / TEXELS_PER_TAG_CELL) * p.cells + x / TEXELS_PER_TAG_CELL;
                let black = p.black.get(cell as usize).copied().unwrap_or(false);
                Luma([if black { 20 } else { 235 }])
            });
            let half = 0.5 * tag_size_m * p.cells as f32 / p.black_cells as f32;
            boards.push(Board::facing(
                t.position,
                t.facing,
                0.0,
                [half, half],
                texture,
            ));
        }
        let n = boards.len();
        self.boards.extend(boards);
        Ok(n)
    }

    /// Renders one frame.
    ///
    /// # Errors
    /// [`RenderError::BadIntrinsics`] for intrinsics that describe no camera.
    pub fn render(
        &self,
        pose: &CameraPose,
        k: &PinholeIntrinsics,
        look: &Look,
    ) -> Result<RenderedFrame, RenderError> {
        self.render_culled(pose, k, look, &[], true)
    }

    /// [`SceneRenderer::render`] with `people` where they are at the frame's time (see the
    /// [module docs](self)); a person whose body is not finite or not positive is left out.
    ///
    /// # Errors
    /// As [`SceneRenderer::render`].
    pub fn render_with_people(
        &self,
        pose: &CameraPose,
        k: &PinholeIntrinsics,
        look: &Look,
        people: &[crate::raycast::PersonBody],
    ) -> Result<RenderedFrame, RenderError> {
        self.render_culled(pose, k, look, people, true)
    }

    /// [`SceneRenderer::render`], with the pixel rectangles of the primitives (`cull`) or
    /// every primitive tested at every pixel (the tests' reference: both give the same frame).
    fn render_culled(
        &self,
        pose: &CameraPose,
        k: &PinholeIntrinsics,
        look: &Look,
        people: &[crate::raycast::PersonBody],
        cull: bool,
    ) -> Result<RenderedFrame, RenderError> {
        if !k.is_valid() {
            return Err(RenderError::BadIntrinsics(*k));
        }
        let bodies = people.iter().filter_map(|p| {
            let (center, radius) = p.bounding_circle();
            (finite(&[center[0], center[1], radius, p.height]) && radius > 0.0 && p.height > 0.0)
                .then_some(Solid::Column {
                    center,
                    radius,
                    height: p.height,
                    person: true,
                })
        });
        let solids: Vec<Solid> = self.solids.iter().cloned().chain(bodies).collect();
        let (w, h) = (k.width, k.height);
        let (right, down, forward) = pose.axes();
        let mut rgb = RgbImage::new(w, h);
        let mut depth = vec![f32::NAN; w as usize * h as usize];
        let light = normalize([0.3, 0.5, 0.8]);
        // Each primitive's pixel rectangle: a pixel tests only those whose rectangle holds it.
        let whole: ScreenBox = [0, i64::from(w) - 1, 0, i64::from(h) - 1];
        let cull_box = |corners: &[[f32; 3]]| {
            if cull {
                screen_box(corners, pose, k)
            } else {
                whole
            }
        };
        let board_boxes: Vec<ScreenBox> =
            self.boards.iter().map(|b| cull_box(&b.corners())).collect();
        let solid_boxes: Vec<ScreenBox> = solids.iter().map(|s| cull_box(&s.corners())).collect();
        let mut row_boards = Vec::with_capacity(self.boards.len());
        let mut row_solids = Vec::with_capacity(solids.len());
        let mut px_boards = Vec::with_capacity(self.boards.len());
        let mut px_solids = Vec::with_capacity(solids.len());
        for v in 0..h {
            let vi = i64::from(v);
            row_boards.clear();
            row_boards.extend((0..self.boards.len()).filter(|&i| {
                let b = board_boxes[i];
                b[2] <= vi && vi <= b[3]
            }));
            row_solids.clear();
            row_solids.extend((0..solids.len()).filter(|&i| {
                let b = solid_boxes[i];
                b[2] <= vi && vi <= b[3]
            }));
            let b = (v as f32 + 0.5 - k.cy) / k.fy;
            for u in 0..w {
                let ui = i64::from(u);
                px_boards.clear();
                px_boards.extend(row_boards.iter().copied().filter(|&i| {
                    let bb = board_boxes[i];
                    bb[0] <= ui && ui <= bb[1]
                }));
                px_solids.clear();
                px_solids.extend(row_solids.iter().copied().filter(|&i| {
                    let bb = solid_boxes[i];
                    bb[0] <= ui && ui <= bb[1]
                }));
                let a = (u as f32 + 0.5 - k.cx) / k.fx;
                // Not normalised: its forward component is 1, so a hit's ray parameter is
                // its z-depth.
                let ray = [
                    forward[0] + a * right[0] + b * down[0],
                    forward[1] + a * right[1] + b * down[1],
                    forward[2] + a * right[2] + b * down[2],
                ];
                let (t, shade) = self.trace(
                    pose.position,
                    ray,
                    light,
                    k.fx,
                    &px_boards,
                    (&solids, &px_solids),
                );
                let i = v as usize * w as usize + u as usize;
                let colour = shade.map(|c| (c * look.gain).clamp(0.0, 255.0));
                rgb.put_pixel(u, v, image::Rgb(colour.map(|c| c.round() as u8)));
                if t < look.max_depth_m {
                    depth[i] = t;
                }
            }
        }
        if look.blur_sigma_px > 0.0 {
            rgb = image::imageops::blur(&rgb, look.blur_sigma_px);
        }
        let mut rng = SlamRng::from_seed(look.seed);
        if look.noise_sigma > 0.0 {
            for p in rgb.pixels_mut() {
                for c in &mut p.0 {
                    *c = (f32::from(*c) + rng.normal(0.0, look.noise_sigma))
                        .round()
                        .clamp(0.0, 255.0) as u8;
                }
            }
        }
        if look.depth_dropout > 0.0 {
            for d in &mut depth {
                if rng.uniform() < look.depth_dropout {
                    *d = f32::NAN;
                }
            }
        }
        Ok(RenderedFrame {
            rgb,
            depth,
            intrinsics: *k,
            pose: *pose,
        })
    }

    /// The nearest hit along `origin + t·ray` (`t` > 0) and its colour; `t` = ∞ for none.
    fn trace(
        &self,
        origin: [f32; 3],
        ray: [f32; 3],
        light: [f32; 3],
        f: f32,
        boards: &[usize],
        (all_solids, solids): (&[Solid], &[usize]),
    ) -> (f32, [f32; 3]) {
        let ray_len = dot(ray, ray).sqrt();
        let mut best = f32::INFINITY;
        // Background: a pale ceiling.
        let mut colour = [200.0, 200.0, 205.0];
        // The floor.
        if ray[2] < 0.0 {
            let t = -origin[2] / ray[2];
            if t > 0.0 && t < best {
                best = t;
                let p = add(origin, scale(ray, t));
                let check = ((p[0].floor() + p[1].floor()) as i64).rem_euclid(2) == 0;
                colour = if check { [150.0; 3] } else { [135.0; 3] };
            }
        }
        for s in solids.iter().filter_map(|&i| all_solids.get(i)) {
            if let Some((t, n)) = s.hit(origin, ray)
                && t < best
            {
                best = t;
                let lambert = 0.45 + 0.55 * dot(n, light).abs();
                let base = match s {
                    Solid::Wall { .. } => [180.0, 175.0, 165.0],
                    Solid::Block { .. } => [120.0, 125.0, 140.0],
                    Solid::Column { person: false, .. } => [170.0, 170.0, 170.0],
                    Solid::Column { person: true, .. } => [95.0, 75.0, 70.0],
                };
                colour = base.map(|c| c * lambert);
            }
        }
        for b in boards.iter().filter_map(|&i| self.boards.get(i)) {
            let denom = dot(ray, b.normal);
            if denom >= 0.0 {
                continue; // seen from behind or edge-on
            }
            let t = dot(sub(b.center, origin), b.normal) / denom;
            if !(t > 0.0 && t < best) {
                continue;
            }
            let q = sub(add(origin, scale(ray, t)), b.center);
            let (x, y) = (dot(q, b.u), dot(q, b.v));
            if x.abs() > b.half[0] || y.abs() > b.half[1] {
                continue;
            }
            best = t;
            // A pixel's footprint on the board, in level-0 texels: its width at this range,
            // stretched by the obliquity.
            let range = t * ray_len;
            let cos = (-denom / ray_len).max(0.05);
            let texel_m = 2.0 * b.half[0] / b.texture.levels[0].width() as f32;
            let footprint = range / f / cos.sqrt() / texel_m;
            let s_coord = (x + b.half[0]) / (2.0 * b.half[0]);
            let t_coord = (b.half[1] - y) / (2.0 * b.half[1]);
            let g = b.texture.sample(s_coord, t_coord, footprint);
            colour = [g; 3];
        }
        (best, colour)
    }
}

impl Board {
    fn corners(&self) -> [[f32; 3]; 4] {
        UNIT_SQUARE.map(|[i, j]| {
            add(
                self.center,
                add(
                    scale(self.u, i * self.half[0]),
                    scale(self.v, j * self.half[1]),
                ),
            )
        })
    }

    fn facing(center: [f32; 3], facing: f32, offset: f32, half: [f32; 2], tex: GrayImage) -> Self {
        let (s, c) = facing.sin_cos();
        let normal = [c, s, 0.0];
        Board {
            center: add(center, scale(normal, offset)),
            u: [-s, c, 0.0],
            v: [0.0, 0.0, 1.0],
            normal,
            half,
            texture: Pyramid::new(tex),
        }
    }
}

impl Solid {
    /// The corners of a box holding it.
    fn corners(&self) -> Vec<[f32; 3]> {
        let (footprint, height): (Vec<[f32; 2]>, f32) = match *self {
            Solid::Wall { a, b, height } => (vec![a, b], height),
            Solid::Block {
                footprint, height, ..
            } => (footprint.to_vec(), height),
            Solid::Column {
                center,
                radius,
                height,
                ..
            } => (
                UNIT_SQUARE
                    .map(|[i, j]| [center[0] + i * radius, center[1] + j * radius])
                    .to_vec(),
                height,
            ),
        };
        footprint
            .iter()
            .flat_map(|p| [[p[0], p[1], 0.0], [p[0], p[1], height]])
            .collect()
    }

    /// The nearest entry `t` > 0 of the ray and the outward normal there.
    fn hit(&self, o: [f32; 3], r: [f32; 3]) -> Option<(f32, [f32; 3])> {
        match *self {
            Solid::Wall { a, b, height } => {
                let d = [b[0] - a[0], b[1] - a[1]];
                let n2 = [-d[1], d[0]];
                let denom = n2[0] * r[0] + n2[1] * r[1];
                if denom.abs() < 1e-9 {
                    return None;
                }
                let t = (n2[0] * (a[0] - o[0]) + n2[1] * (a[1] - o[1])) / denom;
                if t <= 0.0 {
                    return None;
                }
                let p = add(o, scale(r, t));
                let len2 = d[0] * d[0] + d[1] * d[1];
                let along = ((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2.max(1e-12);
                if !(0.0..=1.0).contains(&along) || p[2] < 0.0 || p[2] > height {
                    return None;
                }
                let n = normalize([n2[0], n2[1], 0.0]);
                Some((t, n))
            }
            Solid::Block {
                center,
                half,
                yaw,
                height,
                ..
            } => {
                // Slabs in the box's frame.
                let (s, c) = yaw.sin_cos();
                let ox = [o[0] - center[0], o[1] - center[1]];
                let lo = [c * ox[0] + s * ox[1], -s * ox[0] + c * ox[1], o[2]];
                let lr = [c * r[0] + s * r[1], -s * r[0] + c * r[1], r[2]];
                let lo_b = [-half[0], -half[1], 0.0];
                let hi_b = [half[0], half[1], height];
                let (mut t0, mut t1) = (0.0_f32, f32::INFINITY);
                let mut axis = 0;
                let mut sign = 0.0;
                for k in 0..3 {
                    if lr[k].abs() < 1e-12 {
                        if lo[k] < lo_b[k] || lo[k] > hi_b[k] {
                            return None;
                        }
                        continue;
                    }
                    let (mut ta, mut tb) = ((lo_b[k] - lo[k]) / lr[k], (hi_b[k] - lo[k]) / lr[k]);
                    let mut sg = -1.0;
                    if ta > tb {
                        std::mem::swap(&mut ta, &mut tb);
                        sg = 1.0;
                    }
                    if ta > t0 {
                        t0 = ta;
                        axis = k;
                        sign = sg;
                    }
                    t1 = t1.min(tb);
                    if t0 > t1 {
                        return None;
                    }
                }
                if t0 <= 0.0 {
                    return None; // inside the box
                }
                let n = match axis {
                    0 => [sign * c, sign * s, 0.0],
                    1 => [-sign * s, sign * c, 0.0],
                    _ => [0.0, 0.0, sign],
                };
                Some((t0, n))
            }
            Solid::Column {
                center,
                radius,
                height,
                ..
            } => {
                let ox = [o[0] - center[0], o[1] - center[1]];
                let a = r[0] * r[0] + r[1] * r[1];
                if a < 1e-12 {
                    return None;
                }
                let b = ox[0] * r[0] + ox[1] * r[1];
                let c = ox[0] * ox[0] + ox[1] * ox[1] - radius * radius;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                if t <= 0.0 {
                    return None;
                }
                let p = add(o, scale(r, t));
                if p[2] < 0.0 || p[2] > height {
                    return None;
                }
                Some((t, normalize([p[0] - center[0], p[1] - center[1], 0.0])))
            }
        }
    }
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn normalize(a: [f32; 3]) -> [f32; 3] {
    let n = dot(a, a).sqrt();
    if n > 0.0 { scale(a, 1.0 / n) } else { a }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::builtin_worlds;

    fn font() -> FontVec {
        load_font(Path::new(DEFAULT_FONT_PATH)).expect("scripts/setup installs fonts-dejavu-core")
    }

    fn small_camera() -> PinholeIntrinsics {
        PinholeIntrinsics {
            width: 320,
            height: 240,
            fx: 300.0,
            fy: 300.0,
            cx: 160.0,
            cy: 120.0,
        }
    }

    #[test]
    fn depth_is_the_z_depth_of_the_board_a_pixel_sees() {
        let world = builtin_worlds::load("store-like").expect("built in");
        let scene = SceneRenderer::new(&world, &font()).expect("valid world");
        let sign = &world.signs[0];
        let (s, c) = sign.facing.sin_cos();
        let centre = sign.board_centre();
        // 2 m in front of the sign, looking straight at its centre.
        let cam = [centre[0] + 2.0 * c, centre[1] + 2.0 * s, centre[2]];
        let pose = CameraPose {
            position: cam,
            yaw: sign.facing + PI,
            pitch: 0.0,
        };
        let k = small_camera();
        let frame = scene
            .render(
                &pose,
                &k,
                &Look {
                    noise_sigma: 0.0,
                    ..Look::default()
                },
            )
            .expect("valid camera");
        let d = frame
            .depth_at(160, 120)
            .expect("the board is at the centre");
        assert!((d - 2.0).abs() < 0.01, "depth {d}");
        // The board is white where no letter is and has dark letters somewhere.
        let lum: Vec<u8> = frame.rgb.pixels().map(|p| p[0]).collect();
        assert!(lum.iter().any(|&l| l < 80), "no ink seen");
        assert!(lum.iter().any(|&l| l > 220), "no board seen");
    }

    /// A shopper between the camera and a sign hides it: at the frame's centre the depth is
    /// the person's body and the colour their clothes'; beside the body the board is still
    /// seen; a body that is not finite is left out, not drawn.
    #[test]
    fn a_person_in_front_of_a_sign_hides_it() {
        use crate::raycast::PersonBody;
        let world = builtin_worlds::load("store-like").expect("built in");
        let scene = SceneRenderer::new(&world, &font()).expect("valid world");
        let sign = &world.signs[0];
        let (s, c) = sign.facing.sin_cos();
        let centre = sign.board_centre();
        // The camera 3 m in front of the sign at 1.2 m, tilted up at its centre; a person
        // 0.8 m away (the sign hangs high: only a person near the camera hides it).
        let cam = [centre[0] + 3.0 * c, centre[1] + 3.0 * s, 1.2];
        let pitch = (centre[2] - 1.2).atan2(3.0);
        let pose = CameraPose {
            position: cam,
            yaw: sign.facing + PI,
            pitch,
        };
        let mid = [centre[0] + 2.2 * c, centre[1] + 2.2 * s];
        // Legs 0.2 m apart across the line of sight, 0.06 m radius: a 0.16 m body radius.
        let across = [-s, c];
        let person = PersonBody {
            legs: [
                [mid[0] - 0.1 * across[0], mid[1] - 0.1 * across[1]],
                [mid[0] + 0.1 * across[0], mid[1] + 0.1 * across[1]],
            ],
            leg_radius: 0.06,
            height: 1.75,
        };
        let broken = PersonBody {
            leg_radius: f32::NAN,
            ..person
        };
        let look = Look {
            noise_sigma: 0.0,
            blur_sigma_px: 0.0,
            ..Look::default()
        };
        let k = small_camera();
        let clear = scene.render(&pose, &k, &look).expect("valid camera");
        let hidden = scene
            .render_with_people(&pose, &k, &look, &[person, broken])
            .expect("valid camera");
        // The frame's centre sees the board's: the body is 0.8 m off, the board 3 m (z-depths
        // along the tilted axis).
        let v = 120;
        let d_clear = clear.depth_at(160, v).expect("the board");
        let d_hidden = hidden.depth_at(160, v).expect("the body");
        assert!(
            (d_clear - 3.0 / pitch.cos()).abs() < 0.02,
            "board at {d_clear}"
        );
        let body = (0.8 - 0.16) / pitch.cos();
        assert!(
            (d_hidden - body).abs() < 0.03,
            "body at {d_hidden}, not {body}"
        );
        let px = hidden.rgb.get_pixel(160, v);
        assert!(px[0] > px[2] && px[0] < 140, "clothes' colour, got {px:?}");
        // 150 px to the side is 0.32 m off the line of sight at the body: clear of it.
        assert_eq!(clear.depth_at(310, v), hidden.depth_at(310, v));
        // Only the finite body is drawn: the frame with both equals the one with it alone.
        let alone = scene
            .render_with_people(&pose, &k, &look, &[person])
            .expect("valid camera");
        assert_eq!(alone.rgb, hidden.rgb);
    }

    #[test]
    fn a_board_is_not_seen_from_behind_and_bad_intrinsics_are_refused() {
        let mut world = builtin_worlds::load("store-like").expect("built in");
        world.signs.truncate(1);
        world.signs[0].back.clear();
        let scene = SceneRenderer::new(&world, &font()).expect("valid world");
        let sign = &world.signs[0];
        let (s, c) = sign.facing.sin_cos();
        let centre = sign.board_centre();
        let behind = CameraPose {
            position: [centre[0] - 2.0 * c, centre[1] - 2.0 * s, centre[2]],
            yaw: sign.facing,
            pitch: 0.0,
        };
        let frame = scene
            .render(
                &behind,
                &small_camera(),
                &Look {
                    noise_sigma: 0.0,
                    ..Look::default()
                },
            )
            .expect("valid camera");
        let d = frame.depth_at(160, 120);
        assert!(
            d.is_none_or(|d| d > 2.5),
            "the back of a one-sided sign is transparent: {d:?}"
        );
        let bad = PinholeIntrinsics {
            fx: f32::NAN,
            ..small_camera()
        };
        assert!(matches!(
            scene.render(&behind, &bad, &Look::default()),
            Err(RenderError::BadIntrinsics(_))
        ));
    }

    #[test]
    fn culling_by_pixel_rectangles_changes_no_pixel() {
        let world = builtin_worlds::load("real-store").expect("built in");
        let scene = SceneRenderer::new(&world, &font()).expect("valid world");
        let k = small_camera();
        for (x, y, yaw, pitch) in [
            (2.0, 2.0, 1.2, 0.3),
            (4.0, 9.0, -1.6, 0.0),
            (1.0, 12.0, 0.2, 0.5),
        ] {
            let pose = CameraPose {
                position: [x, y, 1.2],
                yaw,
                pitch,
            };
            let look = Look::default();
            let culled = scene
                .render_culled(&pose, &k, &look, &[], true)
                .expect("valid camera");
            let full = scene
                .render_culled(&pose, &k, &look, &[], false)
                .expect("valid camera");
            assert!(culled.rgb == full.rgb, "colour differs at {x}, {y}");
            let same = culled
                .depth
                .iter()
                .zip(&full.depth)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "depth differs at {x}, {y}");
        }
    }

    #[test]
    fn a_missing_font_is_named() {
        let e = load_font(Path::new("/nonexistent/font.ttf")).expect_err("no such file");
        assert!(e.to_string().contains("/nonexistent/font.ttf"), "{e}");
    }
}
