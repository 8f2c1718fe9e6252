//! Odometry at each laser reading's own time.
//!
//! A CARMEN `FLASER` line carries the last odometry the logger had when the scan arrived, which
//! can be a fifth of a second older than the scan (ACES logs odometry at the laser's rate, so
//! the pose attached to a scan is up to one odometry period stale: 10 cm and several degrees
//! at walking speed while turning). When the `ODOM` messages on either side of a scan in the
//! file bracket its timestamp, the pose is interpolated between them at the scan's time;
//! otherwise (no `ODOM` after it yet, timestamps out of order as in the Intel log) the line's
//! own odometry is kept. Never extrapolated. Readings stay in file order; each one waits for
//! the next `ODOM` message at most.

use crate::carmen::{CarmenError, LaserRecord, Record};
use crate::pose2d::{Pose2d, normalize_angle};
use crate::timestamp::Timestamp;
use std::collections::VecDeque;

/// Counts of what the aligner did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SyncCounts {
    /// Readings whose odometry was interpolated at their time.
    pub interpolated: usize,
    /// Readings that kept the odometry of their own line.
    pub kept: usize,
}

/// Wraps a record stream and yields laser readings with their odometry at their own time.
pub struct OdometrySync<I> {
    inner: I,
    enabled: bool,
    last_odom: Option<(Timestamp, Pose2d)>,
    pending: VecDeque<LaserRecord>,
    ready: VecDeque<LaserRecord>,
    done: bool,
    counts: SyncCounts,
}

/// The pose a fraction `f` of the way from `a` to `b` (angle along the shorter arc).
#[must_use]
pub fn interpolate(a: &Pose2d, b: &Pose2d, f: f64) -> Pose2d {
    let dth = normalize_angle(b.theta - a.theta);
    Pose2d::new(
        a.x + f * (b.x - a.x),
        a.y + f * (b.y - a.y),
        normalize_angle(a.theta + f * dth),
    )
}

impl<I: Iterator<Item = Result<Record, CarmenError>>> OdometrySync<I> {
    /// A stream of laser readings; with `enabled` false they keep their lines' odometry.
    pub fn new(inner: I, enabled: bool) -> Self {
        OdometrySync {
            inner,
            enabled,
            last_odom: None,
            pending: VecDeque::new(),
            ready: VecDeque::new(),
            done: false,
            counts: SyncCounts::default(),
        }
    }

    /// What was done so far.
    pub fn counts(&self) -> SyncCounts {
        self.counts
    }

    /// The wrapped stream.
    pub fn inner(&self) -> &I {
        &self.inner
    }

    fn resolve_pending(&mut self, t1: Timestamp, p1: &Pose2d) {
        while let Some(mut l) = self.pending.pop_front() {
            match self.last_odom {
                Some((t0, p0)) if t0 <= l.ipc_timestamp && l.ipc_timestamp <= t1 && t0 < t1 => {
                    let f = (l.ipc_timestamp.0 - t0.0) as f64 / (t1.0 - t0.0) as f64;
                    l.odometry = interpolate(&p0, p1, f);
                    self.counts.interpolated += 1;
                }
                _ => self.counts.kept += 1,
            }
            self.ready.push_back(l);
        }
    }
}

impl<I: Iterator<Item = Result<Record, CarmenError>>> Iterator for OdometrySync<I> {
    type Item = Result<LaserRecord, CarmenError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(l) = self.ready.pop_front() {
                return Some(Ok(l));
            }
            if self.done {
                let l = self.pending.pop_front()?;
                self.counts.kept += 1;
                return Some(Ok(l));
            }
            match self.inner.next() {
                None => self.done = true,
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(Record::Laser(l))) => {
                    if self.enabled {
                        self.pending.push_back(l);
                    } else {
                        self.counts.kept += 1;
                        self.ready.push_back(l);
                    }
                }
                Some(Ok(Record::Odometry(o))) => {
                    self.resolve_pending(o.ipc_timestamp, &o.pose);
                    self.last_odom = Some((o.ipc_timestamp, o.pose));
                }
                Some(Ok(Record::Param { .. })) => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carmen::CarmenReader;

    const LOG: &str = "\
ODOM 0.0 0.0 0.0 0 0 0 10.0 h 0
FLASER 3 1.0 1.0 1.0 0.0 0.0 0.0 0.0 0.0 0.0 10.5 h 0
ODOM 1.0 0.0 0.2 0 0 0 11.0 h 0
FLASER 3 1.0 1.0 1.0 1.0 0.0 0.2 1.0 0.0 0.2 10.9 h 0
FLASER 3 1.0 1.0 1.0 1.0 0.0 0.2 1.0 0.0 0.2 11.5 h 0
";

    #[test]
    fn interpolates_when_bracketed_and_keeps_otherwise() {
        let reader = CarmenReader::new(LOG.as_bytes(), "t.clf");
        let mut sync = OdometrySync::new(reader, true);
        let out: Vec<LaserRecord> = sync.by_ref().map(|r| r.unwrap()).collect();
        assert_eq!(out.len(), 3);
        // Halfway between the two ODOMs.
        assert!(
            (out[0].odometry.x - 0.5).abs() < 1e-9 && (out[0].odometry.theta - 0.1).abs() < 1e-9
        );
        // 10.9 is before the ODOM that precedes it in the file: kept.
        assert_eq!(out[1].odometry.x, 1.0);
        // Nothing after the last one: kept, never extrapolated.
        assert_eq!(out[2].odometry.x, 1.0);
        assert_eq!(
            sync.counts(),
            SyncCounts {
                interpolated: 1,
                kept: 2
            }
        );
        // Order preserved.
        assert!(out[0].line < out[1].line && out[1].line < out[2].line);
    }

    #[test]
    fn angle_takes_the_short_way() {
        let a = Pose2d::new(0.0, 0.0, 3.0);
        let b = Pose2d::new(0.0, 0.0, -3.0);
        let m = interpolate(&a, &b, 0.5);
        assert!((m.theta.abs() - std::f64::consts::PI).abs() < 1e-9);
    }
}
