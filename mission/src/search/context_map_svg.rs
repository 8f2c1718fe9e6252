//! The context map as a picture (the paper's Figures 10 and 12): the occupancy map under the
//! aisles (green, numbered in order of detection when they hold context), the text landmarks
//! (black; red when associated with an aisle by Eq. 20), the robot's path (blue: estimate; red:
//! truth when known), home (green) and where each product was found (orange).
//!
//! SVG, so text is drawn by the viewer: the occupancy map is the PNG beside it, referenced by
//! file name.

use crate::atomic_file::{OutputError, write_atomic};
use crate::search::mission_loop::AisleReport;
use std::fmt::Write as _;
use std::path::Path;

/// What to draw.
pub struct ContextMapPicture<'a> {
    /// The occupancy PNG's file name (beside the SVG), its size (px), resolution (m/px) and
    /// origin (m): the frame of everything else.
    pub background: Option<(&'a str, u32, u32, f64, [f64; 2])>,
    /// Aisles.
    pub aisles: &'a [AisleReport],
    /// Text landmarks: string and position (m).
    pub landmarks: &'a [(String, [f32; 2], f32)],
    /// The estimated path (m).
    pub estimate: &'a [[f32; 2]],
    /// The true path (m), if known.
    pub truth: &'a [[f32; 2]],
    /// Home (m).
    pub home: [f32; 2],
    /// Products found: name and where the robot was (m).
    pub found: &'a [(String, [f32; 2])],
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

impl ContextMapPicture<'_> {
    /// Writes the SVG atomically.
    ///
    /// # Errors
    /// [`OutputError`] when the file cannot be written.
    pub fn write(&self, path: &Path) -> Result<(), OutputError> {
        // Frame: the background's, or the bounding box of everything drawn.
        let (w_px, h_px, res, origin) = match self.background {
            Some((_, w, h, r, o)) => (f64::from(w), f64::from(h), r, o),
            None => {
                let pts = self.estimate.iter().chain(self.truth).copied();
                let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
                for p in pts.chain(std::iter::once(self.home)) {
                    for k in 0..2 {
                        lo[k] = lo[k].min(f64::from(p[k]));
                        hi[k] = hi[k].max(f64::from(p[k]));
                    }
                }
                let res = 0.05;
                (
                    ((hi[0] - lo[0]) / res + 40.0).max(10.0),
                    ((hi[1] - lo[1]) / res + 40.0).max(10.0),
                    res,
                    [lo[0] - 1.0, lo[1] - 1.0],
                )
            }
        };
        let px = |p: [f32; 2]| -> (f64, f64) {
            (
                (f64::from(p[0]) - origin[0]) / res,
                h_px - (f64::from(p[1]) - origin[1]) / res,
            )
        };
        let scale = (0.05 / res).max(0.2);
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="{w_px:.0}" height="{h_px:.0}" viewBox="0 0 {w_px:.0} {h_px:.0}">"#
        );
        if let Some((file, ..)) = self.background {
            let _ = writeln!(
                s,
                r#"<image href="{}" xlink:href="{}" x="0" y="0" width="{w_px:.0}" height="{h_px:.0}"/>"#,
                esc(file),
                esc(file)
            );
        } else {
            let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#a0a0a0"/>"##);
        }
        for a in self.aisles {
            let (x0, y0) = px(a.axis[0]);
            let (x1, y1) = px(a.axis[1]);
            let (dx, dy) = (x1 - x0, y1 - y0);
            let len = dx.hypot(dy).max(1e-9);
            let (nx, ny) = (-dy / len, dx / len);
            let hw = f64::from(a.width_m) * 0.5 / res;
            let corners = [
                (x0 + nx * hw, y0 + ny * hw),
                (x1 + nx * hw, y1 + ny * hw),
                (x1 - nx * hw, y1 - ny * hw),
                (x0 - nx * hw, y0 - ny * hw),
            ];
            let pts: Vec<String> = corners
                .iter()
                .map(|(x, y)| format!("{x:.1},{y:.1}"))
                .collect();
            let _ = writeln!(
                s,
                r##"<polygon points="{}" fill="none" stroke="#18a028" stroke-width="{:.1}"/>"##,
                pts.join(" "),
                3.0 * scale
            );
            if !a.context.is_empty() {
                let _ = writeln!(
                    s,
                    r##"<text x="{:.1}" y="{:.1}" font-family="sans-serif" font-size="{:.0}" font-weight="bold" fill="#18a028" text-anchor="middle">{}</text>"##,
                    (x0 + x1) * 0.5 + nx * (hw + 14.0 * scale),
                    (y0 + y1) * 0.5 + ny * (hw + 14.0 * scale),
                    28.0 * scale,
                    a.number
                );
            }
        }
        for (text, p, _) in self.landmarks {
            let matched = self.aisles.iter().any(|a| a.context.contains(text));
            let (x, y) = px(*p);
            let colour = if matched { "#d01010" } else { "#101010" };
            let _ = writeln!(
                s,
                r#"<circle cx="{x:.1}" cy="{y:.1}" r="{:.1}" fill="{colour}"/><text x="{:.1}" y="{:.1}" font-family="sans-serif" font-size="{:.0}" fill="{colour}">{}</text>"#,
                2.5 * scale,
                x + 4.0 * scale,
                y - 3.0 * scale,
                12.0 * scale,
                esc(text)
            );
        }
        for (path, colour) in [(self.truth, "#dc1e1e"), (self.estimate, "#1e50dc")] {
            if path.len() >= 2 {
                let pts: Vec<String> = path
                    .iter()
                    .map(|p| {
                        let (x, y) = px(*p);
                        format!("{x:.1},{y:.1}")
                    })
                    .collect();
                let _ = writeln!(
                    s,
                    r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="{:.1}" stroke-opacity="0.8"/>"#,
                    pts.join(" "),
                    2.0 * scale
                );
            }
        }
        let (hx, hy) = px(self.home);
        let _ = writeln!(
            s,
            r##"<circle cx="{hx:.1}" cy="{hy:.1}" r="{:.1}" fill="#14aa28"/><text x="{:.1}" y="{:.1}" font-family="sans-serif" font-size="{:.0}" fill="#14aa28">home</text>"##,
            6.0 * scale,
            hx + 8.0 * scale,
            hy + 4.0 * scale,
            14.0 * scale
        );
        for (name, p) in self.found {
            let (x, y) = px(*p);
            let _ = writeln!(
                s,
                r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="#f08c00"/><text x="{:.1}" y="{:.1}" font-family="sans-serif" font-size="{:.0}" font-weight="bold" fill="#f08c00">{}</text>"##,
                x - 5.0 * scale,
                y - 5.0 * scale,
                10.0 * scale,
                10.0 * scale,
                x + 7.0 * scale,
                y + 14.0 * scale,
                14.0 * scale,
                esc(name)
            );
        }
        s.push_str("</svg>\n");
        write_atomic(path, s.as_bytes())
    }
}
