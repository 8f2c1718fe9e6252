//! Reading the simulator's configuration ([`SimConfig`]) from TOML: the experiment's rates,
//! robot, sensors and faults are committed in `config/sim.toml`, the same for every world.
//!
//! The file has the shape of [`SimConfig`]: top-level periods, then the tables `[robot]`,
//! `[robot.odometry_noise]`, `[lidar]`, `[text_camera.paper]` (or
//! `[text_camera.legibility]`), `[tag_camera]` and `[faults]`. Every key is required except
//! `start` (left out: the world's home pose); unknown keys are errors. Errors name the file,
//! the line and the key path (`lidar.sigma_m`), found from the parser's spans with the world
//! file's helpers ([`crate::world_file`]).

use std::path::Path;

use toml::de::DeTable;

use crate::faults::FaultError;
use crate::robot::RobotError;
use crate::sensors::{SensorError, TextCameraModel};
use crate::sim::{SimConfig, SimError};
use crate::world_file::{error_position, key_prefix, line_of_key, location};

/// A value of a [`SimConfig`] that breaks a rule.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`{key}` = {value}: {reason}")]
pub struct InvalidSimField {
    /// The key path in the file (`robot.odometry_noise.alpha1`, `lidar.sigma_m`).
    pub key: String,
    /// The value given, as text.
    pub value: String,
    /// What is required.
    pub reason: String,
}

/// Why a simulator configuration could not be read or used.
#[derive(Debug, thiserror::Error)]
pub enum SimConfigError {
    /// The file could not be read.
    #[error("{origin}: cannot read the simulator configuration: {source}")]
    Io {
        /// The file.
        origin: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The text is not TOML, or its TOML does not have [`SimConfig`]'s shape (a wrong or
    /// missing key, a wrong type).
    #[error("{origin}{}: {}{message}", location(*.line, *.column), key_prefix(.key))]
    Parse {
        /// The file.
        origin: String,
        /// 1-based line, if the parser gave a position.
        line: Option<usize>,
        /// 1-based column (in characters), if the parser gave a position.
        column: Option<usize>,
        /// The key path at the error (`lidar.beams`), if one could be found.
        key: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// The configuration parses but a value is out of range.
    #[error("{origin}{}: {field}", location(*.line, None))]
    Invalid {
        /// The file.
        origin: String,
        /// 1-based line of the key in the file, when known.
        line: Option<usize>,
        /// The key, its value and the rule.
        field: InvalidSimField,
    },
}

fn field(key: String, value: impl std::fmt::Display, reason: &str) -> InvalidSimField {
    InvalidSimField {
        key,
        value: value.to_string(),
        reason: reason.to_owned(),
    }
}

fn sensor_field(prefix: &str, e: SensorError) -> InvalidSimField {
    match e {
        SensorError::BadValue {
            field: f,
            value,
            reason,
        } => field(format!("{prefix}.{f}"), value, reason),
        other => field(prefix.to_owned(), "…", &other.to_string()),
    }
}

impl SimConfig {
    /// Checks every value: positive periods and physics step (at most 1 s), a non-empty
    /// camera queue, positive and finite robot limits, non-negative α's, the lidar's and the
    /// cameras' ranges, angles and noise, probabilities in [0, 1], finite numbers throughout.
    ///
    /// # Errors
    /// [`InvalidSimField`] for the first bad value, with its key path in the file.
    pub fn validate(&self) -> Result<(), InvalidSimField> {
        self.check_timing().map_err(|e| match e {
            SimError::BadTiming { field: f, value: v } if f == "physics_dt_us" => {
                field(f.to_owned(), v, "must be in 1..=1000000")
            }
            SimError::BadTiming { field: f, value: v } => field(f.to_owned(), v, "must be ≥ 1"),
            SimError::BadQueue => field("camera_queue".into(), 0, "must be > 0"),
            other => field(String::new(), "…", &other.to_string()),
        })?;
        self.robot.validate().map_err(|e| match e {
            RobotError::BadValue {
                field: f,
                value,
                reason,
            } if f.starts_with("alpha") => {
                field(format!("robot.odometry_noise.{f}"), value, reason)
            }
            RobotError::BadValue {
                field: f,
                value,
                reason,
            } => field(format!("robot.{f}"), value, reason),
            RobotError::BadStart => field("start".into(), "…", "must be finite"),
        })?;
        self.lidar
            .validate()
            .map_err(|e| sensor_field("lidar", e))?;
        let text = match self.text_camera {
            TextCameraModel::Paper(_) => "text_camera.paper",
            TextCameraModel::Legibility(_) => "text_camera.legibility",
        };
        self.text_camera
            .validate()
            .map_err(|e| sensor_field(text, e))?;
        self.tag_camera
            .validate()
            .map_err(|e| sensor_field("tag_camera", e))?;
        self.faults.validate().map_err(|e| match e {
            FaultError::BadProbability { field: f, value } => field(
                format!("faults.{f}"),
                value,
                "a probability must be in [0, 1]",
            ),
            FaultError::BadDelay(v) => field("faults.stale_delay_us".into(), v, "must be ≥ 0"),
            FaultError::BadSlipFraction(v) => field(
                "faults.wheel_slip_reported_fraction".into(),
                v,
                "must be in [0, 1]",
            ),
        })?;
        if let Some(p) = self.start
            && !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite())
        {
            return Err(field(
                "start".into(),
                format!("({}, {}, {})", p.x, p.y, p.theta),
                "must be finite",
            ));
        }
        Ok(())
    }

    /// Parses a simulator configuration from TOML and validates it. `origin` names the text
    /// in errors (a file name).
    ///
    /// # Errors
    /// [`SimConfigError::Parse`] for TOML or shape errors (with line, column and key);
    /// [`SimConfigError::Invalid`] for a value out of range (with its key and line).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<SimConfig, SimConfigError> {
        let parse_error = |root: Option<&DeTable<'_>>, e: &toml::de::Error| {
            let (line, column, key) = error_position(text, root, e);
            SimConfigError::Parse {
                origin: origin.to_owned(),
                line,
                column,
                key,
                message: e.message().trim().to_owned(),
            }
        };
        let root = DeTable::parse(text).map_err(|e| parse_error(None, &e))?;
        let config = <SimConfig as serde::Deserialize>::deserialize(toml::de::Deserializer::from(
            root.clone(),
        ))
        .map_err(|e| parse_error(Some(root.get_ref()), &e))?;
        config.validate().map_err(|field| SimConfigError::Invalid {
            origin: origin.to_owned(),
            line: line_of_key(text, root.get_ref(), &field.key),
            field,
        })?;
        Ok(config)
    }

    /// Reads, parses and validates the simulator configuration file at `path`
    /// (the experiment's is `config/sim.toml`).
    ///
    /// # Errors
    /// [`SimConfigError::Io`] if the file cannot be read, else as
    /// [`SimConfig::from_toml_str`].
    pub fn load(path: impl AsRef<Path>) -> Result<SimConfig, SimConfigError> {
        let path = path.as_ref();
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SimConfigError::Io {
            origin: origin.clone(),
            source,
        })?;
        SimConfig::from_toml_str(&text, &origin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::LegibilityCameraConfig;
    use std::path::PathBuf;

    fn committed_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml")
    }

    fn committed() -> String {
        std::fs::read_to_string(committed_path()).expect("config/sim.toml is committed")
    }

    fn error(text: &str) -> SimConfigError {
        match SimConfig::from_toml_str(text, "s.toml") {
            Ok(c) => panic!("accepted: {c:?}"),
            Err(e) => e,
        }
    }

    /// `text` with the first occurrence of `from` replaced (which must be there).
    fn edited(from: &str, to: &str) -> String {
        let text = committed();
        assert!(text.contains(from), "config/sim.toml has no `{from}`");
        text.replacen(from, to, 1)
    }

    /// 1-based line of the first line of the committed file starting with `start`.
    fn line_starting(text: &str, start: &str) -> usize {
        text.lines()
            .position(|l| l.starts_with(start))
            .map(|i| i + 1)
            .expect("line present")
    }

    #[test]
    fn committed_file_equals_the_code_defaults() {
        let loaded = SimConfig::load(committed_path()).expect("config/sim.toml loads");
        assert_eq!(loaded, SimConfig::default());
    }

    #[test]
    fn committed_legibility_block_equals_its_defaults() {
        // The commented-out `[text_camera.legibility]` block, uncommented, is the default.
        let text = committed();
        let body: String = text
            .lines()
            .skip_while(|l| l.trim() != "# [text_camera.legibility]")
            .skip(1)
            .take_while(|l| l.starts_with("# ") && l.contains('='))
            .map(|l| format!("{}\n", &l[2..]))
            .collect();
        assert!(body.lines().count() >= 10, "block not found:\n{body}");
        let parsed: LegibilityCameraConfig = toml::from_str(&body).expect("block parses");
        assert_eq!(parsed, LegibilityCameraConfig::default());
    }

    #[test]
    fn serialised_defaults_read_back() {
        let text = toml::to_string(&SimConfig::default()).expect("serialises");
        let back = SimConfig::from_toml_str(&text, "defaults").expect("reads back");
        assert_eq!(back, SimConfig::default());
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let text = edited("[lidar]\n", "[lidar]\nbogus = 1\n");
        let e = error(&text);
        let want = line_starting(&text, "bogus");
        match &e {
            SimConfigError::Parse { line, key, .. } => {
                assert_eq!(*line, Some(want), "{e}");
                assert_eq!(key.as_deref(), Some("lidar.bogus"), "{e}");
            }
            other => panic!("{other:?}"),
        }
        let msg = e.to_string();
        assert!(msg.starts_with(&format!("s.toml:{want}:")), "{msg}");
        assert!(msg.contains("bogus"), "{msg}");
    }

    #[test]
    fn wrong_type_names_line_and_key() {
        let text = edited("beams = 360", "beams = \"many\"");
        let e = error(&text);
        let want = line_starting(&text, "beams");
        match &e {
            SimConfigError::Parse { line, key, .. } => {
                assert_eq!(*line, Some(want), "{e}");
                assert_eq!(key.as_deref(), Some("lidar.beams"), "{e}");
            }
            other => panic!("{other:?}"),
        }
        assert!(e.to_string().contains("lidar.beams"), "{e}");
    }

    #[test]
    fn missing_key_is_an_error() {
        let text = edited("alpha4 = 0.01", "");
        let e = error(&text);
        assert!(matches!(e, SimConfigError::Parse { .. }), "{e:?}");
        assert!(e.to_string().contains("alpha4"), "{e}");
    }

    #[test]
    fn bad_values_name_line_and_key() {
        for (from, to, key, start) in [
            (
                "sigma_m = 0.01",
                "sigma_m = -0.1",
                "lidar.sigma_m",
                "sigma_m",
            ),
            (
                "alpha1 = 0.05",
                "alpha1 = nan",
                "robot.odometry_noise.alpha1",
                "alpha1",
            ),
            (
                "lidar_period_us = 100_000",
                "lidar_period_us = 0",
                "lidar_period_us",
                "lidar_period_us",
            ),
            (
                "nan_beam_p = 0.0",
                "nan_beam_p = 1.5",
                "faults.nan_beam_p",
                "nan_beam_p",
            ),
            (
                "max_linear_mps = 0.4",
                "max_linear_mps = inf",
                "robot.max_linear_mps",
                "max_linear_mps",
            ),
        ] {
            let text = edited(from, to);
            let e = error(&text);
            let want = line_starting(&text, start);
            match &e {
                SimConfigError::Invalid { line, field, .. } => {
                    assert_eq!(field.key, key, "{e}");
                    assert_eq!(*line, Some(want), "{e}");
                }
                other => panic!("{to}: {other:?}"),
            }
            let msg = e.to_string();
            assert!(
                msg.starts_with(&format!("s.toml:{want}:")) && msg.contains(key),
                "{msg}"
            );
        }
    }

    #[test]
    fn text_camera_keys_are_qualified_by_model() {
        let text = edited("half_angle_rad = 1.0", "half_angle_rad = 4.0");
        let e = error(&text);
        assert!(
            matches!(&e, SimConfigError::Invalid { field, .. }
                if field.key == "text_camera.paper.half_angle_rad"),
            "{e:?}"
        );
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let e = SimConfig::load("/nonexistent/sim.toml").err();
        assert!(matches!(e, Some(SimConfigError::Io { .. })), "{e:?}");
    }
}
