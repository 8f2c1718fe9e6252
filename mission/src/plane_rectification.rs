//! Plane rectification before OCR (Context Identification §3.2, step 1): a sign board seen
//! obliquely is read from a virtual camera that faces it.
//!
//! Tesseract reads text that runs level across the image. A board seen 40° off its normal
//! from a metre away does not: its lines converge toward the vanishing point, its letters are
//! foreshortened by the cosine of the angle and grow toward the near edge (measured on the
//! rendered signs at 1 m: 82–89 % of strings read at ±40°, 100 % at 0°). A camera *turned
//! about its own centre* to face the board would see it undistorted, and a pure rotation needs
//! no knowledge of the scene to re-render: every pixel maps through the homography
//! `H = K' Rᵀ K⁻¹` (`R` the rotation from the virtual camera to the real one), whatever its
//! depth. The depth image is needed only to find the rotation — the board's plane.
//!
//! # Method
//!
//! 1. **Normals.** On a lattice of [`RectificationConfig::sample_step_px`], each pixel with
//!    depth and its neighbours [`RectificationConfig::baseline_px`] to the right and below are
//!    unprojected; where the three lie on one surface (depths within
//!    [`RectificationConfig::max_depth_jump`] of each other, relatively) their cross product is
//!    the surface normal, turned toward the camera and carried into the parent frame by the
//!    camera's pose.
//! 2. **Vertical planes.** Sign boards, shelf faces and walls are vertical: a normal within
//!    [`RectificationConfig::max_tilt_rad`] of horizontal gives the *heading* a camera facing
//!    that surface would have, relative to the real camera's. The floor and ceilings give none.
//! 3. **Planes.** The headings are histogrammed in bins of [`RectificationConfig::bin_rad`];
//!    the fullest bin and its two neighbours are one orientation, and among its samples the
//!    densest window of plane offsets (the distance of the plane from the camera along its
//!    normal, [`RectificationConfig::offset_window_m`] wide) is one plane. Its samples are
//!    taken out and the next plane is sought, at most [`RectificationConfig::max_planes`]
//!    oblique ones from at most `2 × max_planes + 2` rounds. A plane is kept when it has
//!    [`RectificationConfig::min_support`] of the frame's samples and is seen between
//!    [`RectificationConfig::min_obliqueness_rad`] (nearer to head-on the image is already
//!    what Tesseract reads) and [`RectificationConfig::max_obliqueness_rad`] (beyond it the
//!    letters are too foreshortened to recover, and the view runs to the vanishing point).
//! 4. **View.** The virtual camera sits at the real one's centre, level, facing the plane.
//!    Its image is the bounding box of the plane's samples, plus
//!    [`RectificationConfig::margin_px`]; its focal length keeps the letters at the plane's
//!    centre the height the real camera sees them, and shrinks further if the view would
//!    exceed [`RectificationConfig::max_pixels`].
//!
//! The OCR pass over a view (in [`crate::context_identification::TesseractReader::read_rgbd`])
//! maps each word's box back through `H⁻¹` — the bounding box of its four corners — so depth
//! look-up, the fragment tests and the merge with the other passes all work in the real
//! image's pixels.
//!
//! # Cost and guarantees
//!
//! `O(S log S)` for `S = (W / step)·(H / step)` samples (19 200 for a 1280 × 960 frame at
//! 8 px), a few milliseconds; the warp is `O(view pixels)`. No panics on any input: the frame
//! is checked, non-finite points are skipped, and every loop is bounded by the lattice or the
//! round count. Deterministic: no hashing, sorts with total orders.

use contextslam_core::geometry::wrap_angle;
use contextslam_hal::{CameraPose, PinholeIntrinsics};
use std::f32::consts::{FRAC_PI_2, PI};

/// The tuning of [`oblique_planes`]: one set for every store and camera, each value's reason
/// beside it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RectificationConfig {
    /// Spacing of the sampled pixels (px): a board a few tens of pixels wide still gets
    /// samples, and a 1280 × 960 frame costs 19 200.
    pub sample_step_px: u32,
    /// Distance to the neighbours a normal is taken from (px): longer than the sample step so
    /// a depth sensor's noise is averaged over more surface.
    pub baseline_px: u32,
    /// The sample, its neighbours one and two baselines away (right, and below) must lie on
    /// straight lines that bend by at most this (rad): where they do not, the lattice crosses
    /// an edge (a shelf in front of a board) and gives no normal. A test of straightness, not
    /// of depth steps, so a plane seen at any obliqueness passes.
    pub max_bend_rad: f32,
    /// A normal at most this far from horizontal is a vertical surface's (rad).
    pub max_tilt_rad: f32,
    /// Width of a heading bin (rad).
    pub bin_rad: f32,
    /// Width of the window of plane offsets that makes one plane (m): parallel shelf faces
    /// of one aisle side are one plane, a wall behind the board is another.
    pub offset_window_m: f32,
    /// Share of the frame's samples with depth that a plane needs.
    pub min_support: f32,
    /// Planes seen nearer to head-on than this are left to the plain passes (rad).
    pub min_obliqueness_rad: f32,
    /// Planes seen more obliquely than this are not rectified (rad).
    pub max_obliqueness_rad: f32,
    /// Most oblique planes per frame (each costs an OCR pass).
    pub max_planes: usize,
    /// Border around the plane's samples in the view (px).
    pub margin_px: u32,
    /// Most pixels of a view.
    pub max_pixels: u32,
}

impl Default for RectificationConfig {
    fn default() -> Self {
        RectificationConfig {
            sample_step_px: 8,
            baseline_px: 16,
            max_bend_rad: 0.17,
            // 20°: boards hang plumb; a normal tilted more is the floor's, a shelf's top, or
            // noise at an edge.
            max_tilt_rad: 0.35,
            // 4°: finer than the 15° threshold below, coarser than a noisy normal's scatter.
            bin_rad: 0.07,
            offset_window_m: 0.1,
            // 2 %: a sign board 0.4 m wide at 3 m is about 3 % of a 1280 × 960 frame.
            min_support: 0.02,
            // 15°: at 20° Tesseract already misses lines of a near board.
            min_obliqueness_rad: 0.26,
            // 65°: foreshortened to 0.42 of its width, a letter is still a few pixels wide.
            max_obliqueness_rad: 1.13,
            max_planes: 2,
            margin_px: 24,
            // About a 1280 × 960 frame: a view costs Tesseract no more than the frame itself.
            max_pixels: 1_300_000,
        }
    }
}

/// A virtual camera facing one oblique plane of a frame, and the homographies between its
/// image and the frame's (both in the crate's pixel convention: pixel `(0, 0)`'s centre at
/// `(0.5, 0.5)`; row-major 3 × 3, `p' ~ H p`).
///
/// Invariant ([`PlaneView::is_valid`]): `width` and `height` in
/// `1..=`[`PinholeIntrinsics::MAX_SIDE`], both homographies finite, `to_image · to_view` the
/// identity up to scale (within f32 rounding of their entries' sizes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneView {
    /// Frame pixel → view pixel.
    pub to_view: [f32; 9],
    /// View pixel → frame pixel.
    pub to_image: [f32; 9],
    /// View width (px).
    pub width: u32,
    /// View height (px).
    pub height: u32,
    /// The virtual camera's heading relative to the real camera's (rad, + to the left).
    pub heading_rad: f32,
    /// Samples of the plane.
    pub support: usize,
}

impl PlaneView {
    /// The invariant of the type's doc.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let side = 1..=PinholeIntrinsics::MAX_SIDE;
        if !(side.contains(&self.width) && side.contains(&self.height)) {
            return false;
        }
        if !self
            .to_view
            .iter()
            .chain(&self.to_image)
            .all(|v| v.is_finite())
        {
            return false;
        }
        let p = mul3(&self.to_image, &self.to_view);
        let s = p[8];
        // f32 rounding of the product grows with the factors' sizes (a view far off the
        // frame's axis has entries in the tens of thousands): the tolerance follows them.
        let norm = |m: &[f32; 9]| m.iter().map(|v| v * v).sum::<f32>().sqrt();
        let tol = (1e-5 * norm(&self.to_image) * norm(&self.to_view) / s.abs()).max(1e-3);
        s.abs() > f32::EPSILON
            && tol.is_finite()
            && p.iter().enumerate().all(|(i, v)| {
                let want = if i % 4 == 0 { 1.0 } else { 0.0 };
                (v / s - want).abs() < tol
            })
    }

    /// A point of the view in the frame; `None` where it maps to infinity or behind.
    #[must_use]
    pub fn image_point(&self, x: f32, y: f32) -> Option<[f32; 2]> {
        apply(&self.to_image, x, y)
    }

    /// The frame-pixel bounding box `[x0, y0, x1, y1]` of the view-pixel box `[x0, y0, x1,
    /// y1]`: its four corners mapped back. `None` when a corner does not map.
    #[must_use]
    pub fn image_box(&self, b: [f32; 4]) -> Option<[f32; 4]> {
        let corners = [[b[0], b[1]], [b[2], b[1]], [b[0], b[3]], [b[2], b[3]]];
        let mut out = [
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ];
        for [x, y] in corners {
            let [u, v] = self.image_point(x, y)?;
            out = [out[0].min(u), out[1].min(v), out[2].max(u), out[3].max(v)];
        }
        Some(out)
    }
}

/// `a · b` of row-major 3 × 3 matrices (homographies).
#[must_use]
pub fn mul3(a: &[f32; 9], b: &[f32; 9]) -> [f32; 9] {
    let mut m = [0.0f32; 9];
    for (i, out) in m.iter_mut().enumerate() {
        let (r, c) = (i / 3, i % 3);
        *out = (0..3).map(|k| a[r * 3 + k] * b[k * 3 + c]).sum();
    }
    m
}

/// `H (x, y, 1)` dehomogenised; `None` at or behind the line at infinity, or non-finite.
fn apply(h: &[f32; 9], x: f32, y: f32) -> Option<[f32; 2]> {
    let w = h[6] * x + h[7] * y + h[8];
    if w.is_nan() || w <= 1e-9 {
        return None;
    }
    let p = [
        (h[0] * x + h[1] * y + h[2]) / w,
        (h[3] * x + h[4] * y + h[5]) / w,
    ];
    (p[0].is_finite() && p[1].is_finite()).then_some(p)
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// One sampled surface point: its pixel, its point in the optical frame, its relative heading
/// and its plane offset (m).
#[derive(Clone, Copy, Debug)]
struct Sample {
    point: [f32; 3],
    heading: f32,
    /// Distance of the surface's plane from the camera centre along its normal (m).
    offset: f32,
}

/// Steps 1–2: every lattice sample on a vertical surface, with how many had depth at all.
fn vertical_samples(
    depth: &[f32],
    k: &PinholeIntrinsics,
    camera: &CameraPose,
    cfg: &RectificationConfig,
) -> (Vec<Sample>, usize) {
    let (w, h) = (k.width, k.height);
    let step = cfg.sample_step_px.max(1);
    let base = cfg.baseline_px.max(1);
    let at = |u: u32, v: u32| -> Option<[f32; 3]> {
        if u >= w || v >= h {
            return None;
        }
        let i = usize::try_from(u64::from(v) * u64::from(w) + u64::from(u)).ok()?;
        let z = *depth.get(i)?;
        (z.is_finite() && z > 0.0).then(|| k.unproject(u as f32 + 0.5, v as f32 + 0.5, z))
    };
    let (right, down, forward) = camera.axes();
    // The parent frame's axes in the optical frame, to carry a normal over.
    let to_parent = |n: [f32; 3]| {
        [
            n[0] * right[0] + n[1] * down[0] + n[2] * forward[0],
            n[0] * right[1] + n[1] * down[1] + n[2] * forward[1],
            n[0] * right[2] + n[1] * down[2] + n[2] * forward[2],
        ]
    };
    let sin_tilt = cfg.max_tilt_rad.clamp(0.0, FRAC_PI_2).sin();
    let sin_bend = cfg.max_bend_rad.clamp(0.0, FRAC_PI_2).sin();
    let mut out = Vec::new();
    let mut with_depth = 0usize;
    for v in (0..h).step_by(step as usize) {
        for u in (0..w).step_by(step as usize) {
            let Some(p0) = at(u, v) else { continue };
            with_depth += 1;
            let (Some(pr), Some(pd)) =
                (at(u.saturating_add(base), v), at(u, v.saturating_add(base)))
            else {
                continue;
            };
            let (Some(prr), Some(pdd)) = (
                at(u.saturating_add(2 * base), v),
                at(u, v.saturating_add(2 * base)),
            ) else {
                continue;
            };
            let (er, ed) = (sub(pr, p0), sub(pd, p0));
            if !(straight(er, sub(prr, pr), sin_bend) && straight(ed, sub(pdd, pd), sin_bend)) {
                continue;
            }
            let mut n = cross(er, ed);
            let len = dot(n, n).sqrt();
            if !(len.is_finite() && len > 0.0) {
                continue;
            }
            n = [n[0] / len, n[1] / len, n[2] / len];
            if dot(n, p0) > 0.0 {
                n = [-n[0], -n[1], -n[2]];
            }
            let np = to_parent(n);
            if np[2].abs() > sin_tilt {
                continue;
            }
            // A camera facing the surface looks along −n.
            let heading = wrap_angle(np[1].atan2(np[0]) + PI - camera.yaw);
            if heading.abs() >= FRAC_PI_2 {
                continue;
            }
            out.push(Sample {
                point: p0,
                heading,
                offset: -dot(n, p0),
            });
        }
    }
    (out, with_depth)
}

/// `b` continues `a` in the same direction, within the angle whose sine is `sin_bend`.
fn straight(a: [f32; 3], b: [f32; 3], sin_bend: f32) -> bool {
    let c = cross(a, b);
    dot(a, b) > 0.0 && dot(c, c) <= sin_bend * sin_bend * dot(a, a) * dot(b, b)
}

/// The oblique planes of a frame (see the [module docs](self)), each as the view that faces
/// it; most supported first. Empty for a frame whose depth does not match `k` or that has no
/// oblique plane.
#[must_use]
pub fn oblique_planes(
    depth: &[f32],
    k: &PinholeIntrinsics,
    camera: &CameraPose,
    cfg: &RectificationConfig,
) -> Vec<PlaneView> {
    if !k.is_valid() || depth.len() != k.width as usize * k.height as usize {
        return Vec::new();
    }
    let (mut samples, with_depth) = vertical_samples(depth, k, camera, cfg);
    let min_support = ((cfg.min_support.clamp(0.0, 1.0) * with_depth as f32) as usize).max(8);
    let bin = if cfg.bin_rad.is_finite() && cfg.bin_rad > 1e-3 {
        cfg.bin_rad
    } else {
        RectificationConfig::default().bin_rad
    };
    let bins = ((PI / bin).ceil() as usize).max(1);
    let bin_of = |h: f32| (((h + FRAC_PI_2) / bin) as usize).min(bins - 1);
    let mut views = Vec::new();
    for _round in 0..2 * cfg.max_planes + 2 {
        if views.len() >= cfg.max_planes || samples.len() < min_support {
            break;
        }
        let mut hist = vec![0usize; bins];
        for s in &samples {
            if let Some(c) = hist.get_mut(bin_of(s.heading)) {
                *c += 1;
            }
        }
        let window = |b: usize| b.saturating_sub(1)..=(b + 1).min(bins - 1);
        let support_at = |b: usize| window(b).filter_map(|i| hist.get(i)).sum::<usize>();
        let Some(peak) = (0..bins).max_by_key(|&b| (support_at(b), std::cmp::Reverse(b))) else {
            break;
        };
        // The samples of this orientation, then its densest window of offsets.
        let (mut oriented, rest): (Vec<Sample>, Vec<Sample>) = samples
            .into_iter()
            .partition(|s| window(peak).contains(&bin_of(s.heading)));
        oriented.sort_by(|a, b| a.offset.total_cmp(&b.offset));
        let (mut best, mut lo) = ((0usize, 0usize), 0usize);
        for hi in 0..oriented.len() {
            let Some(top) = oriented.get(hi).map(|s| s.offset) else {
                break;
            };
            while oriented
                .get(lo)
                .is_some_and(|s| top - s.offset > cfg.offset_window_m)
            {
                lo += 1;
            }
            if hi + 1 - lo > best.1 - best.0 {
                best = (lo, hi + 1);
            }
        }
        let plane: Vec<Sample> = oriented.drain(best.0..best.1).collect();
        samples = rest;
        samples.extend(oriented);
        if plane.len() < min_support {
            continue;
        }
        let heading = plane.iter().map(|s| s.heading).sum::<f32>() / plane.len() as f32;
        if heading.abs() < cfg.min_obliqueness_rad || heading.abs() > cfg.max_obliqueness_rad {
            continue;
        }
        if let Some(view) = view_of(&plane, heading, k, camera, cfg) {
            views.push(view);
        }
    }
    views
}

/// Step 4: the view facing a plane of `samples` from the heading `heading` relative to the
/// real camera.
fn view_of(
    samples: &[Sample],
    heading: f32,
    k: &PinholeIntrinsics,
    camera: &CameraPose,
    cfg: &RectificationConfig,
) -> Option<PlaneView> {
    let (r, d, f) = camera.axes();
    let virt = CameraPose {
        position: camera.position,
        yaw: camera.yaw + heading,
        pitch: 0.0,
    };
    let (vr, vd, vf) = virt.axes();
    // a[i][j] = real axis i · virtual axis j: a virtual optical vector q' is q = a q' in the
    // real optical frame.
    let real = [r, d, f];
    let vaxes = [vr, vd, vf];
    let mut a = [0.0f32; 9];
    for (i, ra) in real.iter().enumerate() {
        for (j, va) in vaxes.iter().enumerate() {
            *a.get_mut(i * 3 + j)? = dot(*ra, *va);
        }
    }
    let to_virtual = |q: [f32; 3]| {
        [
            a[0] * q[0] + a[3] * q[1] + a[6] * q[2],
            a[1] * q[0] + a[4] * q[1] + a[7] * q[2],
            a[2] * q[0] + a[5] * q[1] + a[8] * q[2],
        ]
    };
    // Normalised virtual image coordinates of the samples, and the scale that keeps the
    // letters at the plane's centre their real height.
    let mut bounds = [
        f32::INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NEG_INFINITY,
    ];
    let mut ratios = Vec::with_capacity(samples.len());
    for s in samples {
        let q = to_virtual(s.point);
        if q[2].is_nan() || q[2] <= 1e-3 {
            continue;
        }
        let (x, y) = (q[0] / q[2], q[1] / q[2]);
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        bounds = [
            bounds[0].min(x),
            bounds[1].min(y),
            bounds[2].max(x),
            bounds[3].max(y),
        ];
        ratios.push(q[2] / s.point[2]);
    }
    if ratios.is_empty() {
        return None;
    }
    let mid = ratios.len() / 2;
    let (_, ratio, _) = ratios.select_nth_unstable_by(mid, f32::total_cmp);
    let mut scale = ratio.clamp(0.5, 1.0);
    let margin = cfg.margin_px as f32;
    let size = |s: f32| {
        (
            s * k.fx * (bounds[2] - bounds[0]) + 2.0 * margin,
            s * k.fy * (bounds[3] - bounds[1]) + 2.0 * margin,
        )
    };
    let (w0, h0) = size(scale);
    let limit = cfg.max_pixels.max(1) as f32;
    if w0 * h0 > limit {
        scale *= (limit / (w0 * h0)).sqrt();
    }
    let (wf, hf) = size(scale);
    let side = PinholeIntrinsics::MAX_SIDE as f32;
    if !(wf.is_finite() && hf.is_finite()) || wf > side || hf > side {
        return None;
    }
    let (fx, fy) = (scale * k.fx, scale * k.fy);
    let (cx, cy) = (margin - fx * bounds[0], margin - fy * bounds[1]);
    // to_view = K' aᵀ K⁻¹, to_image = K a K'⁻¹.
    let kv = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0];
    let kv_inv = [
        1.0 / fx,
        0.0,
        -cx / fx,
        0.0,
        1.0 / fy,
        -cy / fy,
        0.0,
        0.0,
        1.0,
    ];
    let kr = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0];
    let kr_inv = [
        1.0 / k.fx,
        0.0,
        -k.cx / k.fx,
        0.0,
        1.0 / k.fy,
        -k.cy / k.fy,
        0.0,
        0.0,
        1.0,
    ];
    let at = [a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]];
    let view = PlaneView {
        to_view: mul3(&kv, &mul3(&at, &kr_inv)),
        to_image: mul3(&kr, &mul3(&a, &kv_inv)),
        width: wf.ceil().max(1.0) as u32,
        height: hf.ceil().max(1.0) as u32,
        heading_rad: heading,
        support: samples.len(),
    };
    view.is_valid().then_some(view)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn camera_k() -> PinholeIntrinsics {
        PinholeIntrinsics {
            width: 320,
            height: 240,
            fx: 250.0,
            fy: 250.0,
            cx: 160.0,
            cy: 120.0,
        }
    }

    /// The depth image of a camera at the origin of its parent frame, heading `yaw`, pitched
    /// `pitch`, looking at the vertical plane through `(d, 0)` whose normal is turned `angle`
    /// from the camera's back-facing direction (a board seen `angle` off its normal); `NaN`
    /// where the ray misses it or meets it behind.
    fn plane_depth(
        k: &PinholeIntrinsics,
        cam: &CameraPose,
        centre: [f32; 2],
        normal_yaw: f32,
    ) -> Vec<f32> {
        let n = [normal_yaw.cos(), normal_yaw.sin(), 0.0];
        let c = [centre[0], centre[1], cam.position[2]];
        let mut depth = vec![f32::NAN; (k.width * k.height) as usize];
        for v in 0..k.height {
            for u in 0..k.width {
                let ray = cam.ray(k, u as f32 + 0.5, v as f32 + 0.5);
                let denom = dot(ray, n);
                if denom.abs() < 1e-6 {
                    continue;
                }
                let t = dot(sub(c, cam.position), n) / denom;
                if t > 0.0 {
                    depth[(v * k.width + u) as usize] = t;
                }
            }
        }
        depth
    }

    const LEVEL: CameraPose = CameraPose {
        position: [0.0, 0.0, 1.2],
        yaw: 0.0,
        pitch: 0.0,
    };

    #[test]
    fn a_board_seen_forty_degrees_off_gives_a_view_turned_forty_degrees_toward_it() {
        let k = camera_k();
        for turn in [-0.7f32, 0.7] {
            // The board is 1 m ahead; its normal points back at the camera, turned by `turn`.
            let depth = plane_depth(&k, &LEVEL, [1.0, 0.0], PI + turn);
            let views = oblique_planes(&depth, &k, &LEVEL, &RectificationConfig::default());
            assert_eq!(views.len(), 1, "{views:?}");
            let v = views[0];
            assert!(v.is_valid());
            // Facing the plane means heading along −n: turned by `turn`.
            assert!(
                (v.heading_rad - turn).abs() < 0.02,
                "{} vs {turn}",
                v.heading_rad
            );
            // The frame's centre (on the plane) maps into the view and back.
            let p = apply(&v.to_view, 160.0, 120.0).unwrap();
            assert!(
                p[0] >= 0.0 && p[0] <= v.width as f32 && p[1] >= 0.0 && p[1] <= v.height as f32
            );
            let back = v.image_point(p[0], p[1]).unwrap();
            assert!((back[0] - 160.0).abs() < 0.05 && (back[1] - 120.0).abs() < 0.05);
        }
    }

    #[test]
    fn in_the_view_a_vertical_line_of_the_plane_is_vertical_and_a_level_one_level() {
        // A tilted camera (pitch 0.3 rad, as on the robot) and a board 35° off: the view
        // undoes both, so the board's vertical edges are vertical and its lines horizontal.
        let k = camera_k();
        let cam = CameraPose {
            position: [0.0, 0.0, 1.2],
            yaw: 0.4,
            pitch: 0.3,
        };
        let centre = [2.0 * 0.4f32.cos(), 2.0 * 0.4f32.sin()];
        let normal = 0.4 + PI + 0.6;
        let depth = plane_depth(&k, &cam, centre, normal);
        let views = oblique_planes(&depth, &k, &cam, &RectificationConfig::default());
        assert_eq!(views.len(), 1);
        let v = views[0];
        // Points of the plane: centre, ±0.2 m along it, ±0.2 m up.
        let along = [-(normal.sin()), normal.cos()];
        let pixel_of = |s: f32, z: f32| {
            let p = [
                centre[0] + s * along[0],
                centre[1] + s * along[1],
                1.2 + 0.5 + z,
            ];
            let uv = k.project(cam.to_optical(p)).unwrap();
            apply(&v.to_view, uv[0], uv[1]).unwrap()
        };
        let (lo, hi) = (pixel_of(0.0, -0.2), pixel_of(0.0, 0.2));
        assert!((lo[0] - hi[0]).abs() < 0.05, "vertical: {lo:?} {hi:?}");
        let (l, r) = (pixel_of(-0.2, 0.0), pixel_of(0.2, 0.0));
        assert!((l[1] - r[1]).abs() < 0.05, "level: {l:?} {r:?}");
        // And equal lengths on the plane are equal lengths in the view (no foreshortening).
        let (a, b) = (pixel_of(-0.2, 0.0), pixel_of(0.0, 0.0));
        let c = pixel_of(0.2, 0.0);
        assert!(((b[0] - a[0]) - (c[0] - b[0])).abs() < 0.05);
    }

    #[test]
    fn a_board_seen_head_on_or_the_floor_alone_gives_no_view() {
        let k = camera_k();
        let head_on = plane_depth(&k, &LEVEL, [1.0, 0.0], PI + 0.1);
        assert!(oblique_planes(&head_on, &k, &LEVEL, &RectificationConfig::default()).is_empty());
        // The floor: a camera pitched down at a horizontal plane 1.2 m below.
        let down = CameraPose {
            pitch: -0.6,
            ..LEVEL
        };
        let mut floor = vec![f32::NAN; (k.width * k.height) as usize];
        for v in 0..k.height {
            for u in 0..k.width {
                let dz = down.ray(&k, u as f32 + 0.5, v as f32 + 0.5)[2];
                if dz < -1e-3 {
                    floor[(v * k.width + u) as usize] = 1.2 / -dz;
                }
            }
        }
        assert!(oblique_planes(&floor, &k, &down, &RectificationConfig::default()).is_empty());
    }

    proptest! {
        /// No panic, and every view valid, on any depth image (NaN, negative, huge values).
        #[test]
        fn any_depth_image_gives_valid_views(
            values in prop::collection::vec(
                prop_oneof![Just(f32::NAN), Just(f32::INFINITY), -1.0f32..50.0, Just(1e30f32)],
                48 * 32,
            ),
            yaw in -4.0f32..4.0,
            pitch in -1.0f32..1.0,
        ) {
            let k = PinholeIntrinsics { width: 48, height: 32, fx: 40.0, fy: 40.0, cx: 24.0, cy: 16.0 };
            let cam = CameraPose { position: [0.0, 0.0, 1.0], yaw, pitch };
            let cfg = RectificationConfig { sample_step_px: 2, baseline_px: 2, ..RectificationConfig::default() };
            for v in oblique_planes(&values, &k, &cam, &cfg) {
                prop_assert!(v.is_valid());
                prop_assert!(v.heading_rad.abs() <= cfg.max_obliqueness_rad);
            }
        }

        /// Over random oblique boards and camera poses the view's heading is the board's.
        #[test]
        fn the_view_faces_the_board(
            turn in prop_oneof![-1.0f32..-0.35, 0.35f32..1.0],
            dist in 0.8f32..4.0,
            yaw in -3.0f32..3.0,
            pitch in -0.3f32..0.4,
        ) {
            let k = camera_k();
            let cam = CameraPose { position: [0.5, -0.2, 1.2], yaw, pitch };
            let centre = [0.5 + dist * yaw.cos(), -0.2 + dist * yaw.sin()];
            let depth = plane_depth(&k, &cam, centre, yaw + PI + turn);
            let views = oblique_planes(&depth, &k, &cam, &RectificationConfig::default());
            prop_assert_eq!(views.len(), 1);
            prop_assert!((views[0].heading_rad - turn).abs() < 0.03);
        }
    }

    #[test]
    fn a_wrong_sized_depth_image_gives_no_view() {
        let k = camera_k();
        assert!(oblique_planes(&[1.0; 10], &k, &LEVEL, &RectificationConfig::default()).is_empty());
    }
}
