//! Fault injection: the device failures a mission must survive, each with a probability,
//! drawn from its own seeded stream and counted.
//!
//! - lidar dropout: a whole scan never arrives;
//! - NaN beams: single readings replaced by `Range(NaN)`;
//! - stale stamps: a scan arrives on time but its stamp lags its capture by a fixed delay
//!   (the data is newer than the stamp says);
//! - wheel slip: an odometry interval reports only a fraction of the true motion.

use contextslam_core::laser_scan::BeamReading;
use contextslam_core::rng::SlamRng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A fault configuration that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FaultError {
    /// A probability outside [0, 1] or not finite.
    #[error("fault `{field}` = {value}: a probability must be in [0, 1]")]
    BadProbability {
        /// Field name.
        field: &'static str,
        /// The value given.
        value: f32,
    },
    /// A delay below zero.
    #[error("fault `stale_delay_us` = {0}: must be ≥ 0")]
    BadDelay(i64),
    /// A slip fraction outside [0, 1] or not finite.
    #[error("fault `wheel_slip_reported_fraction` = {0}: must be in [0, 1]")]
    BadSlipFraction(f32),
}

/// What to inject. All probabilities default to 0 (no faults).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct FaultConfig {
    /// Probability that a scan is lost entirely.
    pub lidar_dropout_p: f32,
    /// Probability, per beam, that a reading is NaN.
    pub nan_beam_p: f32,
    /// Probability that a scan's stamp is stale.
    pub stale_stamp_p: f32,
    /// How far a stale stamp lags the capture (µs).
    pub stale_delay_us: i64,
    /// Probability, per odometry interval, that the wheels slip.
    pub wheel_slip_p: f32,
    /// The fraction of the true motion a slipping interval reports.
    pub wheel_slip_reported_fraction: f32,
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            lidar_dropout_p: 0.0,
            nan_beam_p: 0.0,
            stale_stamp_p: 0.0,
            stale_delay_us: 200_000,
            wheel_slip_p: 0.0,
            wheel_slip_reported_fraction: 0.5,
        }
    }
}

impl FaultConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`FaultError`] for the first bad field.
    pub fn validate(&self) -> Result<(), FaultError> {
        for (field, value) in [
            ("lidar_dropout_p", self.lidar_dropout_p),
            ("nan_beam_p", self.nan_beam_p),
            ("stale_stamp_p", self.stale_stamp_p),
            ("wheel_slip_p", self.wheel_slip_p),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(FaultError::BadProbability { field, value });
            }
        }
        if self.stale_delay_us < 0 {
            return Err(FaultError::BadDelay(self.stale_delay_us));
        }
        if !(0.0..=1.0).contains(&self.wheel_slip_reported_fraction) {
            return Err(FaultError::BadSlipFraction(
                self.wheel_slip_reported_fraction,
            ));
        }
        Ok(())
    }
}

/// How many faults were injected.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultCounts {
    /// Scans dropped.
    pub dropped_scans: u64,
    /// Beams made NaN.
    pub nan_beams: u64,
    /// Scans with a stale stamp.
    pub stale_scans: u64,
    /// Odometry intervals that slipped.
    pub slip_intervals: u64,
}

/// The injector: a configuration, its random stream, its counts.
#[derive(Clone, Debug)]
pub struct Faults {
    config: FaultConfig,
    rng: SlamRng,
    counts: FaultCounts,
}

/// The fate of one scan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScanFate {
    /// Lost.
    Dropped,
    /// Delivered, its stamp shifted back by this many µs (0: on time).
    Delivered {
        /// Lag of the stamp (µs).
        stamp_lag_us: i64,
    },
}

impl Faults {
    /// An injector drawing from `seed`.
    ///
    /// # Errors
    /// [`FaultError`] for a bad configuration.
    pub fn new(config: FaultConfig, seed: u64) -> Result<Faults, FaultError> {
        config.validate()?;
        Ok(Faults {
            config,
            rng: SlamRng::from_seed(seed),
            counts: FaultCounts::default(),
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &FaultConfig {
        &self.config
    }

    /// The counts so far.
    #[must_use]
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    /// True with probability `p`; draws nothing when `p` is 0, so a fault-free run consumes no
    /// random numbers.
    fn chance(&mut self, p: f32) -> bool {
        p > 0.0 && self.rng.uniform() < p
    }

    /// Decides whether a scan is dropped or stale.
    pub fn scan_fate(&mut self) -> ScanFate {
        if self.chance(self.config.lidar_dropout_p) {
            self.counts.dropped_scans += 1;
            return ScanFate::Dropped;
        }
        if self.chance(self.config.stale_stamp_p) {
            self.counts.stale_scans += 1;
            return ScanFate::Delivered {
                stamp_lag_us: self.config.stale_delay_us,
            };
        }
        ScanFate::Delivered { stamp_lag_us: 0 }
    }

    /// Replaces readings by NaN with the per-beam probability; returns how many.
    pub fn corrupt_beams(&mut self, readings: &mut [BeamReading]) -> u64 {
        let mut n = 0;
        if self.config.nan_beam_p <= 0.0 {
            return 0;
        }
        for r in readings {
            if self.chance(self.config.nan_beam_p) {
                *r = BeamReading::Range(f32::NAN);
                n += 1;
            }
        }
        self.counts.nan_beams += n;
        n
    }

    /// The fraction of the true motion this odometry interval reports (1.0 unless slipping).
    pub fn odometry_fraction(&mut self) -> f32 {
        if self.chance(self.config.wheel_slip_p) {
            self.counts.slip_intervals += 1;
            self.config.wheel_slip_reported_fraction
        } else {
            1.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_match_probabilities_and_are_counted() {
        let cfg = FaultConfig {
            lidar_dropout_p: 0.1,
            nan_beam_p: 0.02,
            stale_stamp_p: 0.2,
            stale_delay_us: 150_000,
            wheel_slip_p: 0.3,
            wheel_slip_reported_fraction: 0.25,
        };
        let mut f = Faults::new(cfg, 5).unwrap();
        let n = 20_000u64;
        let mut stale = 0u64;
        for _ in 0..n {
            if let ScanFate::Delivered { stamp_lag_us } = f.scan_fate()
                && stamp_lag_us > 0
            {
                assert_eq!(stamp_lag_us, 150_000);
                stale += 1;
            }
        }
        let c = f.counts();
        assert_eq!(c.stale_scans, stale);
        let rate = |k: u64, m: u64| k as f64 / m as f64;
        assert!((rate(c.dropped_scans, n) - 0.1).abs() < 0.01);
        // Stale is drawn only for delivered scans: 0.9 · 0.2.
        assert!((rate(c.stale_scans, n) - 0.18).abs() < 0.01);
        let mut beams = vec![BeamReading::Range(1.0); 360];
        let mut nan = 0;
        for _ in 0..100 {
            beams.fill(BeamReading::Range(1.0));
            nan += f.corrupt_beams(&mut beams);
            let count = beams
                .iter()
                .filter(|b| matches!(b, BeamReading::Range(r) if r.is_nan()))
                .count() as u64;
            assert!(count <= nan);
        }
        assert_eq!(f.counts().nan_beams, nan);
        assert!((rate(nan, 36_000) - 0.02).abs() < 0.003);
        let mut slips = 0u64;
        for _ in 0..n {
            let fr = f.odometry_fraction();
            if fr < 1.0 {
                assert_eq!(fr, 0.25);
                slips += 1;
            }
        }
        assert_eq!(f.counts().slip_intervals, slips);
        assert!((rate(slips, n) - 0.3).abs() < 0.015);
    }

    #[test]
    fn no_faults_by_default_and_bad_config_rejected() {
        let mut f = Faults::new(FaultConfig::default(), 1).unwrap();
        for _ in 0..1000 {
            assert_eq!(f.scan_fate(), ScanFate::Delivered { stamp_lag_us: 0 });
            assert_eq!(f.odometry_fraction(), 1.0);
        }
        assert_eq!(f.counts(), FaultCounts::default());
        for bad in [
            FaultConfig {
                lidar_dropout_p: f32::NAN,
                ..FaultConfig::default()
            },
            FaultConfig {
                nan_beam_p: 1.5,
                ..FaultConfig::default()
            },
            FaultConfig {
                stale_delay_us: -1,
                ..FaultConfig::default()
            },
            FaultConfig {
                wheel_slip_reported_fraction: -0.1,
                ..FaultConfig::default()
            },
        ] {
            assert!(Faults::new(bad, 1).is_err());
        }
    }
}
