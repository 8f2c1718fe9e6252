//! The committed configuration file (`config/contextslam.toml`): the filter's [`SlamConfig`]
//! and the CARMEN reader's conventions. One file serves every recording.

use contextslam_core::SlamConfig;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// How CARMEN readings are interpreted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarmenSettings {
    /// FLASER lines carry no maximum range: readings at or beyond this are "no return".
    pub flaser_max_range_m: f32,
    /// Readings below this are invalid.
    pub min_range_m: f32,
    /// Interpolate each reading's odometry at its timestamp between the `ODOM` messages around
    /// it (see `odometry_sync`), instead of the stale pose the `FLASER` line carries.
    pub interpolate_odometry: bool,
}

/// Everything in the configuration file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    /// The filter.
    pub slam: SlamConfig,
    /// The CARMEN reader.
    pub carmen: CarmenSettings,
}

/// A configuration that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    /// The file could not be read.
    #[error("{path}: cannot read the configuration: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML for a configuration (toml's message names line, column and
    /// key).
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// toml's message.
        message: String,
    },
    /// A value is out of range.
    #[error("{path}: field `{field}` is out of range")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Dotted path of the field.
        field: String,
    },
}

/// The default configuration file, relative to the workspace root.
pub const DEFAULT_CONFIG: &str = "config/contextslam.toml";

/// The workspace's default configuration file, found from the current directory or, failing
/// that, from where this crate was built.
#[must_use]
pub fn default_config_path() -> PathBuf {
    let local = PathBuf::from(DEFAULT_CONFIG);
    if local.exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(DEFAULT_CONFIG)
}

/// The simulator's configuration file (rates, robot, odometry noise, sensors, faults: the
/// experiment's, the same for every world), relative to the workspace root.
pub const DEFAULT_SIM_CONFIG: &str = "config/sim.toml";

/// The workspace's simulator configuration file, found from the current directory or,
/// failing that, from where this crate was built.
#[must_use]
pub fn default_sim_config_path() -> PathBuf {
    let local = PathBuf::from(DEFAULT_SIM_CONFIG);
    if local.exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(DEFAULT_SIM_CONFIG)
}

impl Settings {
    /// Reads and validates a configuration file.
    pub fn load(path: &Path) -> Result<Settings, SettingsError> {
        let text = std::fs::read_to_string(path).map_err(|source| SettingsError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates configuration text (`path` only names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Settings, SettingsError> {
        let s: Settings = toml::from_str(text).map_err(|e| SettingsError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        s.slam.validate().map_err(|e| SettingsError::Invalid {
            path: path.to_path_buf(),
            field: format!("slam.{}", e.field),
        })?;
        let c = &s.carmen;
        let bad = |field: &str| SettingsError::Invalid {
            path: path.to_path_buf(),
            field: field.to_string(),
        };
        if !(c.flaser_max_range_m.is_finite() && c.flaser_max_range_m > 0.0) {
            return Err(bad("carmen.flaser_max_range_m"));
        }
        if !(c.min_range_m.is_finite()
            && c.min_range_m >= 0.0
            && c.min_range_m < c.flaser_max_range_m)
        {
            return Err(bad("carmen.min_range_m"));
        }
        Ok(s)
    }

    /// A stable hash of the configuration's values (not of the file's formatting): the first
    /// 16 hex digits of the SHA-256 of its canonical TOML.
    #[must_use]
    pub fn hash(&self) -> String {
        let canonical = toml::to_string(self).unwrap_or_default();
        let digest = Sha256::digest(canonical.as_bytes());
        digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn committed() -> String {
        std::fs::read_to_string(default_config_path()).expect("committed config")
    }

    #[test]
    fn default_sim_config_path_finds_the_committed_file() {
        assert!(default_sim_config_path().is_file());
    }

    #[test]
    fn committed_config_is_valid() {
        let s = Settings::parse(&committed(), Path::new("contextslam.toml")).unwrap();
        assert_eq!(s.slam.particles, 30);
        assert_eq!(s.hash().len(), 16);
    }

    #[test]
    fn errors_name_line_and_field() {
        let text = committed().replace("particles = 30", "particles = \"many\"");
        let e = Settings::parse(&text, Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.toml") && e.contains("line") && e.contains("particles"),
            "{e}"
        );
        let text = committed().replace("resolution_m = 0.05", "resolution_m = -1.0");
        let e = Settings::parse(&text, Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("slam.grid.resolution_m"), "{e}");
        let text = committed().replace("[carmen]", "[carmen]\nbogus = 1");
        let e = Settings::parse(&text, Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bogus"), "{e}");
    }
}
