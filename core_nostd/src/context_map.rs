//! The context part `K` of the map (Eqs. 9, 11–19): per particle, a fixed-capacity set of
//! (string, EKF) landmarks; strings interned once and shared by every particle; association by
//! least Mahalanobis distance among the landmarks with the same string (Eq. 11), so strings
//! need not be unique; and Algorithm 1's `integrateText`.

use crate::context_ekf::{ContextEkf, EkfError, Innovation, RangeBearing};
use crate::geometry::Pose2;
use crate::motion_model::LN_TWO_PI;
use crate::time::Timestamp;

/// Longest string, in bytes of UTF-8, that the interner stores.
pub const TEXT_MAX_BYTES: usize = 48;

/// Index of an interned string.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct TextId(pub u16);

/// One interned string.
///
/// Invariant: `len ≤ TEXT_MAX_BYTES` and `bytes[..len]` is valid, non-empty UTF-8.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InternedText {
    len: u8,
    bytes: [u8; TEXT_MAX_BYTES],
}

impl Default for InternedText {
    fn default() -> Self {
        InternedText {
            len: 0,
            bytes: [0; TEXT_MAX_BYTES],
        }
    }
}

impl InternedText {
    fn as_bytes(&self) -> &[u8] {
        self.bytes.get(..self.len as usize).unwrap_or(&[])
    }
}

/// Why a string could not be interned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TextError {
    /// The empty string is not a landmark.
    Empty,
    /// Longer than [`TEXT_MAX_BYTES`].
    TooLong {
        /// Its length in bytes.
        len: usize,
    },
    /// Every slot of the interner is taken.
    InternerFull {
        /// Slots it holds.
        capacity: usize,
    },
}

/// The strings seen so far, each stored once, shared by every particle's landmarks.
///
/// Invariant: the first `len` entries are distinct valid [`InternedText`]s and `len ≤
/// capacity ≤ u16::MAX`. Checked by [`TextInterner::is_valid`].
#[derive(Debug)]
pub struct TextInterner<'a> {
    entries: &'a mut [InternedText],
    len: usize,
}

impl<'a> TextInterner<'a> {
    /// An empty interner over caller-provided storage (at most `u16::MAX` entries are used).
    #[must_use]
    pub fn new(entries: &'a mut [InternedText]) -> Self {
        TextInterner { entries, len: 0 }
    }

    fn capacity(&self) -> usize {
        self.entries.len().min(u16::MAX as usize)
    }

    /// Strings interned.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is interned.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The id of `text` if it was interned before.
    #[must_use]
    pub fn find(&self, text: &str) -> Option<TextId> {
        let b = text.as_bytes();
        self.entries
            .iter()
            .take(self.len)
            .position(|e| e.as_bytes() == b)
            .and_then(|i| u16::try_from(i).ok())
            .map(TextId)
    }

    /// The id of `text`, interning it if it is new.
    pub fn intern(&mut self, text: &str) -> Result<TextId, TextError> {
        if text.is_empty() {
            return Err(TextError::Empty);
        }
        if text.len() > TEXT_MAX_BYTES {
            return Err(TextError::TooLong { len: text.len() });
        }
        if let Some(id) = self.find(text) {
            return Ok(id);
        }
        let capacity = self.capacity();
        if self.len >= capacity {
            return Err(TextError::InternerFull { capacity });
        }
        let id = u16::try_from(self.len).map_err(|_| TextError::InternerFull { capacity })?;
        let slot = self
            .entries
            .get_mut(self.len)
            .ok_or(TextError::InternerFull { capacity })?;
        let mut entry = InternedText::default();
        for (d, s) in entry.bytes.iter_mut().zip(text.as_bytes()) {
            *d = *s;
        }
        // text.len() ≤ TEXT_MAX_BYTES = 48 fits a u8.
        entry.len = text.len() as u8;
        *slot = entry;
        self.len = self.len.saturating_add(1);
        Ok(TextId(id))
    }

    /// The string of an id.
    #[must_use]
    pub fn get(&self, id: TextId) -> Option<&str> {
        let i = id.0 as usize;
        if i >= self.len {
            return None;
        }
        core::str::from_utf8(self.entries.get(i)?.as_bytes()).ok()
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        if self.len > self.capacity() {
            return false;
        }
        let live = self.entries.get(..self.len).unwrap_or(&[]);
        live.iter().enumerate().all(|(i, e)| {
            e.len as usize <= TEXT_MAX_BYTES
                && e.len > 0
                && core::str::from_utf8(e.as_bytes()).is_ok()
                && live
                    .iter()
                    .skip(i.saturating_add(1))
                    .all(|o| o.as_bytes() != e.as_bytes())
        })
    }
}

/// One context landmark `(κ_k, s_k)`: a string and the EKF of where it is.
///
/// Invariant: the EKF is [`ContextEkf::is_valid`] and `observations ≥ 1`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Landmark {
    /// The string.
    pub text: TextId,
    /// Its position estimate.
    pub ekf: ContextEkf,
    /// Measurements fused into it.
    pub observations: u32,
}

impl Landmark {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.ekf.is_valid() && self.observations >= 1
    }
}

/// A text observation from Context Identification (§3.2): a string seen at a range and
/// bearing from the robot's base, when it was seen, and the odometry pose at that moment, so
/// the filter applies it at the pose of its capture time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextObservation<'s> {
    /// The string read.
    pub text: &'s str,
    /// Where it was seen, in the robot frame at capture time.
    pub measurement: RangeBearing,
    /// Capture time.
    pub stamp: Timestamp,
    /// Odometry pose of the robot at capture time.
    pub odometry: Pose2,
}

/// The outcome of Eq. (11) for one observation.
#[derive(Clone, Copy, Debug)]
pub enum Association {
    /// The landmark with least Mahalanobis distance among those with the same string, under
    /// the gate.
    Existing {
        /// Index in the particle's landmark set.
        index: usize,
        /// The innovation against it.
        innovation: Innovation,
    },
    /// No landmark of this string under the gate: the observation starts a new one.
    New,
}

/// Eq. (11): among `landmarks` with string `text`, the one of least Mahalanobis distance to the
/// measurement `z` taken at `pose`, if its squared distance is under `gate`.
#[must_use]
pub fn associate(
    landmarks: &[Landmark],
    text: TextId,
    pose: &Pose2,
    z: &RangeBearing,
    gate: f32,
) -> Association {
    let mut best: Option<(usize, Innovation)> = None;
    for (i, lm) in landmarks.iter().enumerate() {
        if lm.text != text {
            continue;
        }
        if let Some(inn) = lm.ekf.innovation(pose, z) {
            let better = best
                .as_ref()
                .is_none_or(|(_, b)| inn.mahalanobis2 < b.mahalanobis2);
            if better {
                best = Some((i, inn));
            }
        }
    }
    match best {
        Some((index, innovation)) if innovation.mahalanobis2 < gate => {
            Association::Existing { index, innovation }
        }
        _ => Association::New,
    }
}

/// `ln Pr(o | K, x)` for an observation that starts a new landmark: the density of a
/// measurement at the edge of the gate under its own noise, the same for every particle, so a
/// particle gains over another only by associating better.
#[must_use]
pub fn new_landmark_log_likelihood(z: &RangeBearing, gate: f32) -> f32 {
    let det = z.sigma_range * z.sigma_range * z.sigma_bearing * z.sigma_bearing;
    -0.5 * gate - 0.5 * libm::logf(det) - LN_TWO_PI
}

/// What `integrateText` did with one observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TextOutcome {
    /// An existing landmark was corrected (Eqs. 15–19).
    Updated,
    /// A new landmark was appended.
    Created,
    /// No landmark matched and the set is full: the observation was dropped.
    LandmarksFull,
    /// The measurement was degenerate or the update would have broken the EKF's invariant.
    Rejected,
}

/// Algorithm 1's `integrateText` for one observation at `pose` (the pose of its capture
/// time): update the associated landmark, or create one. `count` is the number of live
/// entries of `landmarks`.
pub fn integrate_text(
    landmarks: &mut [Landmark],
    count: &mut usize,
    text: TextId,
    pose: &Pose2,
    z: &RangeBearing,
    gate: f32,
    min_landmark_sigma: f32,
) -> TextOutcome {
    let live = (*count).min(landmarks.len());
    let assoc = associate(landmarks.get(..live).unwrap_or(&[]), text, pose, z, gate);
    match assoc {
        Association::Existing { index, .. } => match landmarks.get_mut(index) {
            Some(lm) => match lm.ekf.update(pose, z) {
                Ok(()) => {
                    lm.observations = lm.observations.saturating_add(1);
                    TextOutcome::Updated
                }
                Err(EkfError::Degenerate | EkfError::NotPositiveDefinite) => TextOutcome::Rejected,
            },
            None => TextOutcome::Rejected,
        },
        Association::New => {
            let Some(ekf) = ContextEkf::from_observation(pose, z, min_landmark_sigma) else {
                return TextOutcome::Rejected;
            };
            match landmarks.get_mut(live) {
                Some(slot) => {
                    *slot = Landmark {
                        text,
                        ekf,
                        observations: 1,
                    };
                    *count = live.saturating_add(1);
                    TextOutcome::Created
                }
                None => TextOutcome::LandmarksFull,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec;

    fn z(range: f32, bearing: f32) -> RangeBearing {
        RangeBearing {
            range,
            bearing,
            sigma_range: 0.05,
            sigma_bearing: 0.03,
        }
    }

    #[test]
    fn interner_dedups_and_rejects() {
        let mut store = vec![InternedText::default(); 2];
        let mut t = TextInterner::new(&mut store);
        let a = t.intern("tea").unwrap();
        assert_eq!(t.intern("tea").unwrap(), a);
        let b = t.intern("pasta").unwrap();
        assert_ne!(a, b);
        assert_eq!(
            t.intern("cereal"),
            Err(TextError::InternerFull { capacity: 2 })
        );
        assert_eq!(t.intern(""), Err(TextError::Empty));
        let long = "x".repeat(TEXT_MAX_BYTES + 1);
        assert_eq!(
            t.intern(&long),
            Err(TextError::TooLong {
                len: TEXT_MAX_BYTES + 1
            })
        );
        assert_eq!(t.get(b), Some("pasta"));
        assert!(t.is_valid());
    }

    #[test]
    fn repeated_strings_make_separate_landmarks() {
        let mut lms = vec![Landmark::default(); 4];
        let mut n = 0;
        let id = TextId(0);
        let pose = Pose2::IDENTITY;
        // The same string, seen in two places 4 m apart.
        assert_eq!(
            integrate_text(&mut lms, &mut n, id, &pose, &z(2.0, 0.5), 9.21, 0.01),
            TextOutcome::Created
        );
        assert_eq!(
            integrate_text(&mut lms, &mut n, id, &pose, &z(2.0, -1.5), 9.21, 0.01),
            TextOutcome::Created
        );
        // A second look at the first one updates it, not the other.
        assert_eq!(
            integrate_text(&mut lms, &mut n, id, &pose, &z(2.02, 0.49), 9.21, 0.01),
            TextOutcome::Updated
        );
        assert_eq!(n, 2);
        assert_eq!(lms[0].observations, 2);
        assert_eq!(lms[1].observations, 1);
        // A different string at the same place is a new landmark.
        assert_eq!(
            integrate_text(&mut lms, &mut n, TextId(1), &pose, &z(2.0, 0.5), 9.21, 0.01),
            TextOutcome::Created
        );
        assert_eq!(
            integrate_text(&mut lms, &mut n, TextId(2), &pose, &z(2.0, 0.5), 9.21, 0.01),
            TextOutcome::Created
        );
        assert_eq!(
            integrate_text(&mut lms, &mut n, TextId(3), &pose, &z(2.0, 0.5), 9.21, 0.01),
            TextOutcome::LandmarksFull
        );
        assert!(lms[..n].iter().all(Landmark::is_valid));
    }
}
