//! The saved context map: what one search learned about a store, for the next visit (issue 8;
//! the paper's claim that contextSLAM "can update the context map to accommodate regularly
//! changing grocery store layouts", §1).
//!
//! A saved map holds the best particle's occupancy grid (every level of the pyramid, as the
//! filter's own tiles of log-odds), its text landmarks with their EKF means and covariances
//! (§3.4, Eqs. 11–19), the aisles found (§3.5), the product locations found (Eq. 1 and the tag
//! camera), the home pose, how many visits made it, and the hash of the configuration that
//! made it: a map is only read with the configuration that wrote it (the grid's resolution,
//! extent and log-odds scale must match).
//!
//! # File format, version 1 (`.cslam`)
//!
//! | bytes | content |
//! | --- | --- |
//! | 0..8 | magic `CSLAMMAP` |
//! | 8..12 | format version, `u32` little-endian (1) |
//! | 12..20 | payload length `n`, `u64` little-endian |
//! | 20..20+n | payload: [`SavedMap`] in postcard encoding |
//! | 20+n..52+n | SHA-256 of bytes 0..20+n |
//!
//! Nothing may follow. A file that is not a map, of another version, truncated, corrupted
//! (checksum), undecodable or semantically wrong (a tile of the wrong size or beyond the
//! map, a landmark whose covariance is not positive-definite, …) is rejected with a
//! [`MapFileError`] naming the file and what is wrong. Saving writes a temporary file and
//! renames it ([`crate::atomic_file`]): an interrupted save leaves the previous map whole.
//! The ROS map_server pair (PGM + YAML) of the finest level is written beside it for people
//! and ROS tools; the robot reads only the `.cslam`.
//!
//! Encoding is deterministic (fields in declaration order, vectors in order), so a map saved,
//! loaded and saved again is byte-identical.

use crate::atomic_file::{OutputError, write_atomic};
use contextslam_core::config::SlamConfig;
use contextslam_core::context_ekf::ContextEkf;
use contextslam_core::tile_arena::{TILE_CELLS, TILE_SIDE, Tile};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The file's first bytes.
pub const MAGIC: [u8; 8] = *b"CSLAMMAP";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Header length: magic, version, payload length.
const HEADER: usize = 20;
/// Checksum length (SHA-256).
const CHECKSUM: usize = 32;
/// The largest payload read (bytes): 64 MiB, ten times a 100 × 100 m store mapped at 5 cm
/// (≈ 5.5 MB of tiles over the pyramid). Decoded, a payload takes up to ≈ 18× its size in
/// memory (an empty tile is 2 bytes in the file, 32 in memory), so this also bounds what a
/// crafted file can make the reader allocate (≈ 1.2 GB).
pub const MAX_PAYLOAD: u64 = 64 << 20;

/// The finest grid level as one array (see [`SavedMap::finest_grid`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DenseGrid {
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell side (m).
    pub resolution: f32,
    /// World coordinates of the lower-left corner of cell (0, 0) (m).
    pub origin: [f32; 2],
    /// Stored log-odds, row-major from cell (0, 0): 0 unknown, > 0 occupied, < 0 free.
    pub log_odds: Vec<i8>,
}

impl DenseGrid {
    /// The cell holding `p`, if inside.
    #[must_use]
    pub fn cell_of(&self, p: [f32; 2]) -> Option<(u32, u32)> {
        let x = ((p[0] - self.origin[0]) / self.resolution).floor();
        let y = ((p[1] - self.origin[1]) / self.resolution).floor();
        (x >= 0.0 && y >= 0.0 && x < self.width as f32 && y < self.height as f32)
            .then_some((x as u32, y as u32))
    }

    /// The log-odds at cell (cx, cy); 0 outside.
    #[must_use]
    pub fn at(&self, cx: u32, cy: u32) -> i8 {
        if cx >= self.width || cy >= self.height {
            return 0;
        }
        self.log_odds
            .get(cy as usize * self.width as usize + cx as usize)
            .copied()
            .unwrap_or(0)
    }
}

/// One tile of the grid pyramid: its index in the pyramid's tile table and its cells'
/// log-odds (`TILE_CELLS` of them, row-major).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedTile {
    /// Index in the tile table of the pyramid laid out on [`SavedMap::center`].
    pub index: u32,
    /// The cells' stored log-odds.
    pub cells: Vec<i8>,
}

/// One text landmark: its string and EKF.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedLandmark {
    /// The string.
    pub text: String,
    /// EKF mean (m, map frame).
    pub mean: [f32; 2],
    /// EKF covariance (xx, xy, yy) (m²).
    pub cov: [f32; 3],
    /// Measurements fused into it, over every visit.
    pub observations: u32,
    /// The direction (rad, map frame) from the landmark toward where it was read from (the
    /// circular mean over the sightings of the visit that last read it), if known: the side
    /// it can be read from. A second visit counts "should have been read" only from that side.
    pub seen_from: Option<f32>,
}

/// One aisle as detected (§3.5), with the strings associated with it (Eq. 20).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedAisle {
    /// Its number (order of detection on the visit that saved it).
    pub number: u16,
    /// End points of its axis (m).
    pub axis: [[f32; 2]; 2],
    /// Width (m).
    pub width_m: f32,
    /// Entrances (m).
    pub entrances: [[f32; 2]; 2],
    /// Strings associated with it.
    pub context: Vec<String>,
}

/// Where a product's tag was found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedProduct {
    /// The tag's id.
    pub tag: u32,
    /// The product it labels.
    pub product: String,
    /// The tag's position (m, map frame), from the pose at the sighting and the measurement.
    pub position: [f32; 2],
    /// The visit (1-based) that last saw it there.
    pub seen_on_visit: u32,
    /// The direction (rad) from the tag toward where the robot saw it from: the shelf face's
    /// side. A later visit checks the place only from that side.
    pub seen_from: Option<f32>,
}

/// A saved context map. See the [module docs](self) for the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedMap {
    /// `Settings::hash` of the configuration that made it.
    pub config_hash: String,
    /// Finest cell side (m), for a reader without the configuration.
    pub resolution_m: f32,
    /// The centre the grid pyramid is laid out on (m).
    pub center: [f32; 2],
    /// The robot's home pose in the map frame `[x, y, θ]`.
    pub home: [f32; 3],
    /// Visits that made and updated it.
    pub visits: u32,
    /// The known tiles of every pyramid level, by index.
    pub tiles: Vec<SavedTile>,
    /// The text landmarks.
    pub landmarks: Vec<SavedLandmark>,
    /// The aisles.
    pub aisles: Vec<SavedAisle>,
    /// The products found.
    pub products: Vec<SavedProduct>,
}

/// A map file that cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum MapFileError {
    /// The file cannot be read.
    #[error("{}: cannot read the map: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file does not start with the magic bytes.
    #[error("{}: not a contextslam map (its first bytes are not `CSLAMMAP`)", path.display())]
    NotAMap {
        /// The file.
        path: PathBuf,
    },
    /// Another format version.
    #[error("{}: map format version {found}; this build reads version {FORMAT_VERSION}", path.display())]
    Version {
        /// The file.
        path: PathBuf,
        /// The file's version.
        found: u32,
    },
    /// Shorter than its header says.
    #[error("{}: truncated: {expected} bytes expected, the file has {actual}", path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// What the header announces.
        expected: u64,
        /// The file's length.
        actual: u64,
    },
    /// Longer than its header says.
    #[error("{}: {extra} bytes after the end of the map", path.display())]
    TrailingBytes {
        /// The file.
        path: PathBuf,
        /// How many.
        extra: u64,
    },
    /// The checksum does not match.
    #[error("{}: corrupted: the SHA-256 checksum does not match the content", path.display())]
    Checksum {
        /// The file.
        path: PathBuf,
    },
    /// The payload does not decode.
    #[error("{}: the map's content cannot be decoded: {message}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// A field's value is wrong.
    #[error("{}: field `{field}`: {problem}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field (`tiles[3].index`, `landmarks[0].cov`, …).
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// Made with another configuration.
    #[error(
        "{}: made with configuration {found}, but this run uses {expected}: a map is read only with the configuration that made it (grid resolution, extent and log-odds must match)",
        path.display()
    )]
    ConfigMismatch {
        /// The file.
        path: PathBuf,
        /// The file's configuration hash.
        found: String,
        /// This run's.
        expected: String,
    },
    /// Writing failed (nothing was replaced).
    #[error(transparent)]
    Write(#[from] OutputError),
    /// The map cannot be encoded.
    #[error("cannot encode the map: {0}")]
    Encode(String),
}

impl SavedMap {
    /// The file's bytes (see the [module docs](self)).
    ///
    /// # Errors
    /// [`MapFileError::Encode`] when the encoder fails.
    pub fn to_bytes(&self) -> Result<Vec<u8>, MapFileError> {
        let payload = postcard::to_stdvec(self).map_err(|e| MapFileError::Encode(e.to_string()))?;
        let mut out = Vec::with_capacity(HEADER + payload.len() + CHECKSUM);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&payload);
        let digest = Sha256::digest(&out);
        out.extend_from_slice(&digest);
        Ok(out)
    }

    /// Reads a map from a file's bytes; `path` names it in errors. Checks the structure and
    /// every field that the filter relies on (see [`SavedMap::validate`]), not the
    /// configuration (see [`SavedMap::check_config`]).
    ///
    /// # Errors
    /// [`MapFileError`] naming what is wrong.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<SavedMap, MapFileError> {
        let p = || path.to_path_buf();
        if bytes.len() < MAGIC.len() || bytes.get(..MAGIC.len()) != Some(&MAGIC[..]) {
            return Err(MapFileError::NotAMap { path: p() });
        }
        let header = bytes.get(..HEADER).ok_or(MapFileError::Truncated {
            path: p(),
            expected: HEADER as u64,
            actual: bytes.len() as u64,
        })?;
        let version = u32::from_le_bytes([header[8], header[9], header[10], header[11]]);
        if version != FORMAT_VERSION {
            return Err(MapFileError::Version {
                path: p(),
                found: version,
            });
        }
        let mut len = [0u8; 8];
        len.copy_from_slice(&header[12..20]);
        let n = u64::from_le_bytes(len);
        if n > MAX_PAYLOAD {
            return Err(MapFileError::Invalid {
                path: p(),
                field: "payload length".into(),
                problem: format!("{n} bytes, more than the {MAX_PAYLOAD} a map may have"),
            });
        }
        let expected = HEADER as u64 + n + CHECKSUM as u64;
        let actual = bytes.len() as u64;
        if actual < expected {
            return Err(MapFileError::Truncated {
                path: p(),
                expected,
                actual,
            });
        }
        if actual > expected {
            return Err(MapFileError::TrailingBytes {
                path: p(),
                extra: actual - expected,
            });
        }
        let end = HEADER + n as usize;
        let digest = Sha256::digest(&bytes[..end]);
        if digest.as_slice() != &bytes[end..] {
            return Err(MapFileError::Checksum { path: p() });
        }
        let map: SavedMap =
            postcard::from_bytes(&bytes[HEADER..end]).map_err(|e| MapFileError::Decode {
                path: p(),
                message: e.to_string(),
            })?;
        map.validate(path)?;
        Ok(map)
    }

    /// Checks every field the filter relies on: finite numbers, tiles of `TILE_CELLS` cells
    /// with distinct indices, landmark strings non-empty and covariances symmetric
    /// positive-definite, at least one observation each.
    ///
    /// # Errors
    /// [`MapFileError::Invalid`] naming the first bad field.
    pub fn validate(&self, path: &Path) -> Result<(), MapFileError> {
        let bad = |field: String, problem: String| MapFileError::Invalid {
            path: path.to_path_buf(),
            field,
            problem,
        };
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !(self.resolution_m.is_finite() && self.resolution_m > 0.0) {
            return Err(bad(
                "resolution_m".into(),
                format!("{} is not a positive cell size", self.resolution_m),
            ));
        }
        if !finite(&self.center) {
            return Err(bad("center".into(), "not finite".into()));
        }
        if !finite(&self.home) {
            return Err(bad("home".into(), "not finite".into()));
        }
        let mut seen = std::collections::BTreeSet::new();
        for (i, t) in self.tiles.iter().enumerate() {
            if t.cells.len() != TILE_CELLS {
                return Err(bad(
                    format!("tiles[{i}].cells"),
                    format!("{} cells, a tile has {TILE_CELLS}", t.cells.len()),
                ));
            }
            if !seen.insert(t.index) {
                return Err(bad(
                    format!("tiles[{i}].index"),
                    format!("tile {} appears twice", t.index),
                ));
            }
        }
        for (i, l) in self.landmarks.iter().enumerate() {
            if l.text.is_empty() {
                return Err(bad(format!("landmarks[{i}].text"), "empty".into()));
            }
            if ContextEkf::new(l.mean, l.cov).is_none() {
                return Err(bad(
                    format!("landmarks[{i}]"),
                    format!(
                        "mean {:?} / covariance {:?} is not finite and positive-definite",
                        l.mean, l.cov
                    ),
                ));
            }
            if l.seen_from.is_some_and(|a| !a.is_finite()) {
                return Err(bad(
                    format!("landmarks[{i}].seen_from"),
                    "not finite".into(),
                ));
            }
            if l.observations == 0 {
                return Err(bad(
                    format!("landmarks[{i}].observations"),
                    "0; a landmark has at least one".into(),
                ));
            }
        }
        for (i, a) in self.aisles.iter().enumerate() {
            let v = [
                a.axis[0][0],
                a.axis[0][1],
                a.axis[1][0],
                a.axis[1][1],
                a.width_m,
                a.entrances[0][0],
                a.entrances[0][1],
                a.entrances[1][0],
                a.entrances[1][1],
            ];
            if !finite(&v) {
                return Err(bad(format!("aisles[{i}]"), "not finite".into()));
            }
        }
        for (i, pr) in self.products.iter().enumerate() {
            if !finite(&pr.position) {
                return Err(bad(format!("products[{i}].position"), "not finite".into()));
            }
            if pr.seen_from.is_some_and(|a| !a.is_finite()) {
                return Err(bad(format!("products[{i}].seen_from"), "not finite".into()));
            }
        }
        Ok(())
    }

    /// Checks the map against the configuration that will use it: the same configuration
    /// hash, and every tile index inside that configuration's pyramid.
    ///
    /// # Errors
    /// [`MapFileError::ConfigMismatch`] or [`MapFileError::Invalid`].
    pub fn check_config(
        &self,
        config: &SlamConfig,
        config_hash: &str,
        path: &Path,
    ) -> Result<(), MapFileError> {
        if self.config_hash != config_hash {
            return Err(MapFileError::ConfigMismatch {
                path: path.to_path_buf(),
                found: self.config_hash.clone(),
                expected: config_hash.to_owned(),
            });
        }
        let pyramid = config
            .pyramid(self.center)
            .map_err(|e| MapFileError::Invalid {
                path: path.to_path_buf(),
                field: "center".into(),
                problem: format!("no map pyramid can be laid out there: {e:?}"),
            })?;
        let count = pyramid.tile_count();
        for (i, t) in self.tiles.iter().enumerate() {
            if t.index as usize >= count {
                return Err(MapFileError::Invalid {
                    path: path.to_path_buf(),
                    field: format!("tiles[{i}].index"),
                    problem: format!("{} is beyond the map's {count} tiles", t.index),
                });
            }
        }
        Ok(())
    }

    /// Reads and checks a map file.
    ///
    /// # Errors
    /// [`MapFileError`] naming the file and what is wrong.
    pub fn load(path: &Path) -> Result<SavedMap, MapFileError> {
        let bytes = std::fs::read(path).map_err(|source| MapFileError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        SavedMap::from_bytes(&bytes, path)
    }

    /// Writes the map to `path`, atomically.
    ///
    /// # Errors
    /// [`MapFileError`]; the previous file at `path` is then untouched.
    pub fn save(&self, path: &Path) -> Result<(), MapFileError> {
        let bytes = self.to_bytes()?;
        write_atomic(path, &bytes)?;
        Ok(())
    }

    /// The finest level of the grid as one dense array of log-odds (0 unknown, > 0 occupied,
    /// < 0 free), laid out as `config` lays the pyramid on [`SavedMap::center`].
    ///
    /// # Errors
    /// [`MapFileError::Invalid`] when no pyramid can be laid out on the centre.
    pub fn finest_grid(&self, config: &SlamConfig) -> Result<DenseGrid, MapFileError> {
        let pyramid = config
            .pyramid(self.center)
            .map_err(|e| MapFileError::Invalid {
                path: PathBuf::new(),
                field: "center".into(),
                problem: format!("no map pyramid can be laid out there: {e:?}"),
            })?;
        let layout = *pyramid.layout(0).ok_or_else(|| MapFileError::Invalid {
            path: PathBuf::new(),
            field: "center".into(),
            problem: "the pyramid has no level 0".into(),
        })?;
        let (w, h) = (layout.cells_x() as usize, layout.cells_y() as usize);
        let mut log_odds = vec![0i8; w * h];
        let level0 = pyramid.level_range(0);
        let tiles_x = layout.tiles_x() as usize;
        for t in &self.tiles {
            let i = t.index as usize;
            if !level0.contains(&i) {
                continue;
            }
            let (tx, ty) = ((i - level0.start) % tiles_x, (i - level0.start) / tiles_x);
            for (k, &v) in t.cells.iter().enumerate() {
                let (cx, cy) = (
                    tx * TILE_SIDE + k % TILE_SIDE,
                    ty * TILE_SIDE + k / TILE_SIDE,
                );
                if cx < w && cy < h {
                    log_odds[cy * w + cx] = v;
                }
            }
        }
        Ok(DenseGrid {
            width: w as u32,
            height: h as u32,
            resolution: layout.resolution(),
            origin: layout.origin(),
            log_odds,
        })
    }

    /// The tiles as the filter takes them (`(index, cells)`), skipping none: every tile was
    /// checked by [`SavedMap::validate`] to have `TILE_CELLS` cells.
    pub fn core_tiles(&self) -> impl Iterator<Item = (usize, Tile)> + '_ {
        self.tiles.iter().filter_map(|t| {
            let cells: Tile = t.cells.as_slice().try_into().ok()?;
            Some((t.index as usize, cells))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> SavedMap {
        SavedMap {
            config_hash: "0123456789abcdef".into(),
            resolution_m: 0.05,
            center: [1.0, 2.0],
            home: [1.0, 2.0, 0.5],
            visits: 1,
            tiles: vec![
                SavedTile {
                    index: 7,
                    cells: (0..TILE_CELLS).map(|i| (i % 50) as i8 - 25).collect(),
                },
                SavedTile {
                    index: 9,
                    cells: vec![3; TILE_CELLS],
                },
            ],
            landmarks: vec![SavedLandmark {
                text: "tea".into(),
                mean: [3.0, 4.0],
                cov: [0.01, 0.001, 0.02],
                observations: 12,
                seen_from: Some(1.5),
            }],
            aisles: vec![SavedAisle {
                number: 1,
                axis: [[0.0, 0.0], [0.0, 9.0]],
                width_m: 1.8,
                entrances: [[0.0, -0.5], [0.0, 9.5]],
                context: vec!["tea".into()],
            }],
            products: vec![SavedProduct {
                tag: 4,
                product: "earl grey".into(),
                position: [0.9, 3.0],
                seen_on_visit: 1,
                seen_from: None,
            }],
        }
    }

    #[test]
    fn a_saved_map_reads_back_equal_and_saves_byte_identical() {
        let m = sample();
        let bytes = m.to_bytes().unwrap();
        let back = SavedMap::from_bytes(&bytes, Path::new("m.cslam")).unwrap();
        assert_eq!(back, m);
        assert_eq!(back.to_bytes().unwrap(), bytes);
    }

    #[test]
    fn every_truncation_is_rejected_naming_the_file() {
        let bytes = sample().to_bytes().unwrap();
        for cut in 0..bytes.len() {
            let e = SavedMap::from_bytes(&bytes[..cut], Path::new("cut.cslam")).unwrap_err();
            let msg = e.to_string();
            assert!(msg.starts_with("cut.cslam: "), "{msg}");
            assert!(
                matches!(
                    e,
                    MapFileError::NotAMap { .. } | MapFileError::Truncated { .. }
                ),
                "cut at {cut}: {msg}"
            );
        }
    }

    #[test]
    fn every_flipped_byte_is_rejected() {
        let bytes = sample().to_bytes().unwrap();
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x5a;
            assert!(
                SavedMap::from_bytes(&b, Path::new("x")).is_err(),
                "a flip at byte {i} was accepted"
            );
        }
    }

    #[test]
    fn foreign_files_and_other_versions_say_so() {
        let e = SavedMap::from_bytes(b"P5\n10 10\n255\n", Path::new("map.pgm")).unwrap_err();
        assert!(e.to_string().contains("not a contextslam map"), "{e}");
        let mut b = sample().to_bytes().unwrap();
        b[8] = 2;
        let e = SavedMap::from_bytes(&b, Path::new("v2")).unwrap_err();
        assert!(e.to_string().contains("version 2"), "{e}");
        let mut b = sample().to_bytes().unwrap();
        b.push(0);
        let e = SavedMap::from_bytes(&b, Path::new("t")).unwrap_err();
        assert!(e.to_string().contains("1 bytes after"), "{e}");
    }

    /// A well-formed file (checksum right) whose content is wrong names the field.
    #[test]
    fn bad_fields_are_named() {
        type Edit = Box<dyn Fn(&mut SavedMap)>;
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|m| m.tiles[1].cells.pop().map(|_| ()).unwrap()),
                "tiles[1].cells",
            ),
            (Box::new(|m| m.tiles[1].index = 7), "tiles[1].index"),
            (
                Box::new(|m| m.landmarks[0].cov = [0.01, 0.5, 0.02]),
                "landmarks[0]",
            ),
            (
                Box::new(|m| m.landmarks[0].text.clear()),
                "landmarks[0].text",
            ),
            (
                Box::new(|m| m.landmarks[0].observations = 0),
                "landmarks[0].observations",
            ),
            (Box::new(|m| m.home[2] = f32::NAN), "home"),
            (Box::new(|m| m.resolution_m = 0.0), "resolution_m"),
            (
                Box::new(|m| m.products[0].position[1] = f32::INFINITY),
                "products[0].position",
            ),
            (
                Box::new(|m| m.products[0].seen_from = Some(f32::NAN)),
                "products[0].seen_from",
            ),
        ];
        for (edit, field) in cases {
            let mut m = sample();
            edit(&mut m);
            let bytes = m.to_bytes().unwrap();
            let e = SavedMap::from_bytes(&bytes, Path::new("bad.cslam")).unwrap_err();
            assert!(
                e.to_string().contains(&format!("field `{field}`")),
                "{field}: {e}"
            );
        }
    }

    #[test]
    fn another_configuration_is_refused() {
        let m = sample();
        let config = crate::settings::Settings::load(&crate::settings::default_config_path())
            .unwrap()
            .slam;
        let e = m
            .check_config(&config, "fedcba9876543210", Path::new("m"))
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("made with configuration 0123456789abcdef"),
            "{e}"
        );
        let mut far = sample();
        far.tiles[0].index = u32::MAX;
        let e = far
            .check_config(&config, "0123456789abcdef", Path::new("m"))
            .unwrap_err();
        assert!(e.to_string().contains("tiles[0].index"), "{e}");
    }

    #[test]
    fn saving_replaces_the_file_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("store.cslam");
        let m = sample();
        m.save(&path).unwrap();
        let mut m2 = sample();
        m2.visits = 2;
        m2.save(&path).unwrap();
        assert_eq!(SavedMap::load(&path).unwrap(), m2);
        // Only the map is left in the directory: no temporary file.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // A save into a directory that does not exist fails and writes nothing.
        assert!(m.save(&dir.path().join("no/such/dir/x.cslam")).is_err());
    }
}
