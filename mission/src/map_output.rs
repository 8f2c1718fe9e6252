//! Maps as files people and tools read: ROS map_server's PGM + YAML, and a PNG with the
//! trajectory drawn on it. Every file is written to a temporary name and renamed.

use crate::atomic_file::{OutputError, write_atomic, write_atomic_with};
use crate::pose2d::Pose2d;
use crate::timestamp::Timestamp;
use contextslam_core::occupancy_grid::GridReader;
use std::path::Path;

/// map_server's default threshold above which a cell is occupied.
pub const OCCUPIED_THRESH: f32 = 0.65;
/// map_server's default threshold below which a cell is free.
pub const FREE_THRESH: f32 = 0.196;

/// An occupancy map cropped to its known cells, row 0 at the smallest y.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyImage {
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell side (m).
    pub resolution: f64,
    /// World coordinates of the lower-left corner of cell (0, 0) (m).
    pub origin: [f64; 2],
    /// Occupancy probability of each cell, `None` where unknown; row-major, row 0 at min y.
    pub cells: Vec<Option<f32>>,
}

impl OccupancyImage {
    /// The known part of a grid, with a margin of `margin` cells. `None` when nothing is known.
    #[must_use]
    pub fn from_grid(grid: &GridReader<'_, '_>, margin: u32) -> Option<OccupancyImage> {
        let layout = grid.layout();
        let (nx, ny) = (layout.cells_x(), layout.cells_y());
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0u32, 0u32);
        for cy in 0..ny {
            for cx in 0..nx {
                if grid.log_odds(cx, cy) != 0 {
                    x0 = x0.min(cx);
                    x1 = x1.max(cx);
                    y0 = y0.min(cy);
                    y1 = y1.max(cy);
                }
            }
        }
        if x0 > x1 {
            return None;
        }
        let x0 = x0.saturating_sub(margin);
        let y0 = y0.saturating_sub(margin);
        let x1 = (x1 + margin).min(nx - 1);
        let y1 = (y1 + margin).min(ny - 1);
        let (width, height) = (x1 - x0 + 1, y1 - y0 + 1);
        let mut cells = Vec::with_capacity(width as usize * height as usize);
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                let l = grid.log_odds(cx, cy);
                cells.push((l != 0).then(|| grid.probability(cx, cy)));
            }
        }
        let res = f64::from(layout.resolution());
        let o = layout.origin();
        Some(OccupancyImage {
            width,
            height,
            resolution: res,
            origin: [
                f64::from(o[0]) + f64::from(x0) * res,
                f64::from(o[1]) + f64::from(y0) * res,
            ],
            cells,
        })
    }

    fn cell(&self, x: u32, y: u32) -> Option<f32> {
        self.cells
            .get(y as usize * self.width as usize + x as usize)
            .copied()
            .flatten()
    }

    /// map_server's trinary value of a cell: 0 occupied, 254 free, 205 unknown.
    fn trinary(&self, x: u32, y: u32) -> u8 {
        match self.cell(x, y) {
            Some(p) if p > OCCUPIED_THRESH => 0,
            Some(p) if p < FREE_THRESH => 254,
            _ => 205,
        }
    }

    /// Writes `stem.pgm` and `stem.yaml` into `dir` (map_server format: trinary image, top row
    /// first).
    pub fn write_map_server(&self, dir: &Path, stem: &str) -> Result<(), OutputError> {
        let pgm = dir.join(format!("{stem}.pgm"));
        write_atomic_with(&pgm, |w| {
            write!(
                w,
                "P5\n# contextslam map, {} m/cell\n{} {}\n255\n",
                self.resolution, self.width, self.height
            )?;
            let mut row = Vec::with_capacity(self.width as usize);
            for y in (0..self.height).rev() {
                row.clear();
                row.extend((0..self.width).map(|x| self.trinary(x, y)));
                w.write_all(&row)?;
            }
            Ok(())
        })?;
        let yaml = format!(
            "image: {stem}.pgm\nresolution: {}\norigin: [{:.6}, {:.6}, 0.0]\nnegate: 0\noccupied_thresh: {}\nfree_thresh: {}\nmode: trinary\n",
            self.resolution, self.origin[0], self.origin[1], OCCUPIED_THRESH, FREE_THRESH
        );
        write_atomic(&dir.join(format!("{stem}.yaml")), yaml.as_bytes())
    }

    /// Writes a PNG: occupancy in grey (white free, black occupied, mid-grey unknown) with the
    /// trajectory in red and its start in green.
    pub fn write_png(
        &self,
        path: &Path,
        trajectory: &[(Timestamp, Pose2d)],
    ) -> Result<(), OutputError> {
        self.write_png_with_paths(path, &[(trajectory, [220, 30, 30])])
    }

    /// Writes a PNG of the map with several trajectories, each in its colour (RGB), drawn in
    /// order (the last on top); the first one's start is marked in green.
    pub fn write_png_with_paths(
        &self,
        path: &Path,
        trajectories: &[ColouredPath<'_>],
    ) -> Result<(), OutputError> {
        let (w, h) = (self.width, self.height);
        let mut img = image::RgbImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let v = match self.cell(x, y) {
                    Some(p) => (255.0 * (1.0 - p)).round().clamp(0.0, 255.0) as u8,
                    None => 160,
                };
                img.put_pixel(x, h - 1 - y, image::Rgb([v, v, v]));
            }
        }
        let to_px = |p: &Pose2d| -> (f64, f64) {
            (
                (p.x - self.origin[0]) / self.resolution,
                f64::from(h) - (p.y - self.origin[1]) / self.resolution,
            )
        };
        let mut plot = |x: f64, y: f64, c: image::Rgb<u8>| {
            if x >= 0.0 && y >= 0.0 && x < f64::from(w) && y < f64::from(h) {
                img.put_pixel(x as u32, y as u32, c);
            }
        };
        for (trajectory, colour) in trajectories {
            for pair in trajectory.windows(2) {
                let (a, b) = (to_px(&pair[0].1), to_px(&pair[1].1));
                let steps =
                    ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 10_000);
                for s in 0..=steps {
                    let t = s as f64 / steps as f64;
                    plot(
                        a.0 + t * (b.0 - a.0),
                        a.1 + t * (b.1 - a.1),
                        image::Rgb(*colour),
                    );
                }
            }
        }
        if let Some((_, p)) = trajectories.first().and_then(|t| t.0.first()) {
            let (cx, cy) = to_px(p);
            for dy in -3..=3 {
                for dx in -3..=3 {
                    plot(
                        cx + f64::from(dx),
                        cy + f64::from(dy),
                        image::Rgb([20, 170, 40]),
                    );
                }
            }
        }
        write_atomic_png(path, &img)
    }
}

/// A trajectory to draw and its colour (RGB).
pub type ColouredPath<'a> = (&'a [(Timestamp, Pose2d)], [u8; 3]);

/// Encodes an RGB image as PNG and writes it atomically.
pub fn write_atomic_png(path: &Path, img: &image::RgbImage) -> Result<(), OutputError> {
    use image::ImageEncoder;
    write_atomic_with(path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(
                img.as_raw(),
                img.width(),
                img.height(),
                image::ExtendedColorType::Rgb8,
            )
            .map_err(std::io::Error::other)
    })
}
