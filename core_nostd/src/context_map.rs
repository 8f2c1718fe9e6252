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
    use crate::context_ekf::{SIGMA_BEARING_BOUNDS, SIGMA_RANGE_BOUNDS};
    use proptest::prelude::*;
    use std::string::String;
    use std::vec;
    use std::vec::Vec;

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

    /// Strings over a small alphabet (so they repeat) with one- to four-byte characters, from
    /// empty to past [`TEXT_MAX_BYTES`] bytes, so every outcome of `intern` is drawn.
    fn text() -> impl Strategy<Value = String> {
        prop_oneof![
            4 => "[ab]{0,3}",
            2 => "[aé€𝄞]{0,14}",
            1 => "[x]{45,52}",
            1 => "[é]{22,26}",
        ]
    }

    proptest! {
        /// Model-based: `intern` returns the same id for the same string every time, ids in
        /// order of first appearance, `find(s)` and `get(id)` invert each other, the errors
        /// come exactly when documented (empty, too long in bytes, full) and change nothing,
        /// and the Invariant (`is_valid`) holds throughout.
        #[test]
        fn interning_is_idempotent_and_invertible(
            capacity in 0usize..8,
            texts in proptest::collection::vec(text(), 1..60),
        ) {
            let mut store = vec![InternedText::default(); capacity];
            let mut t = TextInterner::new(&mut store);
            let mut model: Vec<String> = Vec::new();
            for s in &texts {
                let got = t.intern(s);
                if s.is_empty() {
                    prop_assert_eq!(got, Err(TextError::Empty));
                } else if s.len() > TEXT_MAX_BYTES {
                    prop_assert_eq!(got, Err(TextError::TooLong { len: s.len() }));
                } else if let Some(i) = model.iter().position(|m| m == s) {
                    prop_assert_eq!(got, Ok(TextId(u16::try_from(i).unwrap())));
                } else if model.len() == capacity {
                    prop_assert_eq!(got, Err(TextError::InternerFull { capacity }));
                } else {
                    prop_assert_eq!(got, Ok(TextId(u16::try_from(model.len()).unwrap())));
                    model.push(s.clone());
                }
                prop_assert!(t.is_valid());
                prop_assert_eq!(t.len(), model.len());
                prop_assert_eq!(t.is_empty(), model.is_empty());
                for (i, m) in model.iter().enumerate() {
                    let id = TextId(u16::try_from(i).unwrap());
                    prop_assert_eq!(t.find(m), Some(id));
                    prop_assert_eq!(t.get(id), Some(m.as_str()));
                    // Idempotent: interning a known string again changes nothing.
                    prop_assert_eq!(t.intern(m), Ok(id));
                }
                prop_assert_eq!(t.len(), model.len());
                if !model.contains(s) {
                    prop_assert_eq!(t.find(s), None);
                }
                prop_assert_eq!(t.get(TextId(u16::try_from(model.len()).unwrap())), None);
            }
        }
    }

    /// Floats of every kind: the usual, the huge, the tiny, zero and the non-finite.
    fn any_f32(usual: core::ops::Range<f32>) -> impl Strategy<Value = f32> {
        prop_oneof![
            8 => usual,
            1 => (-38.0f32..38.0, any::<bool>()).prop_map(|(e, neg)| {
                let m = libm::powf(10.0, e);
                if neg { -m } else { m }
            }),
            1 => prop_oneof![
                Just(f32::NAN),
                Just(f32::INFINITY),
                Just(f32::NEG_INFINITY),
                Just(0.0f32),
                Just(f32::MAX),
                Just(1e-45f32),
            ],
        ]
    }

    /// One observation as `integrate_text` gets it: string, capture pose (raw bits, so NaN
    /// and non-wrapped headings too), measurement.
    #[derive(Clone, Copy, Debug)]
    struct Obs {
        text: TextId,
        pose: Pose2,
        z: RangeBearing,
    }

    /// Two signs per string, 3 m apart: strings repeat, so association has to choose.
    const SIGNS: [[f32; 2]; 2] = [[2.0, 1.0], [-1.0, -1.5]];

    /// Observations of the signs from poses around the origin, with a little noise, so that
    /// landmarks are re-observed and associated; one in four has arbitrary values (NaN, ±∞,
    /// huge, tiny, out of range) in place of the geometric ones.
    fn obs() -> impl Strategy<Value = Obs> {
        let geometric = (
            0u16..3,
            0usize..2,
            (-1.0f32..1.0, -1.0f32..1.0, -3.2f32..3.2),
            (-0.05f32..0.05, -0.03f32..0.03),
            (0.01f32..0.3, 0.005f32..0.1),
        )
            .prop_map(|(t, k, (x, y, theta), (dr, db), (sr, sb))| {
                let [sx, sy] = SIGNS[k];
                let (dx, dy) = (sx - x, sy - y);
                Obs {
                    text: TextId(t),
                    pose: Pose2::new(x, y, theta),
                    z: RangeBearing {
                        range: libm::hypotf(dx, dy) + dr,
                        bearing: libm::atan2f(dy, dx) - theta + db,
                        sigma_range: sr,
                        sigma_bearing: sb,
                    },
                }
            });
        let arbitrary = (
            0u16..3,
            (any_f32(-3.0..3.0), any_f32(-3.0..3.0), any_f32(-4.0..4.0)),
            (
                any_f32(0.05..8.0),
                any_f32(-3.2..3.2),
                any_f32(0.01..0.5),
                any_f32(0.005..0.2),
            ),
        )
            .prop_map(|(t, (x, y, theta), (range, bearing, sr, sb))| Obs {
                text: TextId(t),
                pose: Pose2 { x, y, theta },
                z: RangeBearing {
                    range,
                    bearing,
                    sigma_range: sr,
                    sigma_bearing: sb,
                },
            });
        prop_oneof![3 => geometric, 1 => arbitrary]
    }

    /// Eq. (11) checked from its definition: `Existing` names a landmark of the same string,
    /// under the gate, whose squared Mahalanobis distance no other landmark of that string
    /// beats; `New` means no landmark of the string is under the gate.
    fn check_association(
        lms: &[Landmark],
        o: &Obs,
        gate: f32,
        assoc: &Association,
    ) -> Result<(), TestCaseError> {
        let same: Vec<(usize, f32)> = lms
            .iter()
            .enumerate()
            .filter(|(_, l)| l.text == o.text)
            .filter_map(|(i, l)| {
                l.ekf
                    .innovation(&o.pose, &o.z)
                    .map(|inn| (i, inn.mahalanobis2))
            })
            .collect();
        match assoc {
            Association::Existing { index, innovation } => {
                prop_assert_eq!(lms[*index].text, o.text);
                prop_assert!(innovation.mahalanobis2 < gate);
                for &(i, m2) in &same {
                    prop_assert!(
                        innovation.mahalanobis2 <= m2,
                        "landmark {} is closer ({} < {})",
                        i,
                        m2,
                        innovation.mahalanobis2
                    );
                }
            }
            Association::New => {
                for &(i, m2) in &same {
                    // A NaN gate admits nothing, so "under the gate" is `<`, not `≥` negated.
                    let under = m2 < gate;
                    prop_assert!(
                        !under,
                        "landmark {} is under the gate ({} < {})",
                        i,
                        m2,
                        gate
                    );
                }
            }
        }
        Ok(())
    }

    proptest! {
        /// Any observations (any poses, measurements, gates and floors, NaN and ±∞ included),
        /// integrated into a set of any capacity, keep every live landmark valid (covariance
        /// symmetric positive-definite, at least one observation), never exceed the capacity,
        /// associate by Eq. (11), and do what the outcome says: `Created` appends one landmark
        /// of the string with one observation, `Updated` changes only the associated landmark
        /// and counts the observation, `LandmarksFull` and `Rejected` change nothing.
        #[test]
        fn integrating_text_keeps_every_landmark_valid(
            capacity in 0usize..8,
            gate in prop_oneof![6 => 0.5f32..20.0, 1 => any_f32(0.0..1e3)],
            floor in prop_oneof![6 => 0.001f32..0.1, 1 => any_f32(0.0..1.0)],
            seq in proptest::collection::vec(obs(), 1..40),
        ) {
            let mut lms = vec![Landmark::default(); capacity];
            let mut count = 0usize;
            for o in &seq {
                let before = lms.clone();
                let n0 = count;
                let assoc = associate(&lms[..count], o.text, &o.pose, &o.z, gate);
                check_association(&lms[..count], o, gate, &assoc)?;
                let out = integrate_text(&mut lms, &mut count, o.text, &o.pose, &o.z, gate, floor);
                prop_assert!(count <= capacity);
                prop_assert!(lms[..count].iter().all(Landmark::is_valid), "{:?}", lms);
                match out {
                    TextOutcome::Created => {
                        prop_assert!(matches!(assoc, Association::New));
                        prop_assert_eq!(count, n0 + 1);
                        prop_assert_eq!(&lms[..n0], &before[..n0]);
                        prop_assert_eq!(lms[n0].text, o.text);
                        prop_assert_eq!(lms[n0].observations, 1);
                    }
                    TextOutcome::Updated => {
                        let Association::Existing { index, .. } = assoc else {
                            return Err(TestCaseError::fail("updated without an association"));
                        };
                        prop_assert_eq!(count, n0);
                        for i in 0..count {
                            if i == index {
                                prop_assert_eq!(lms[i].text, before[i].text);
                                prop_assert_eq!(lms[i].observations, before[i].observations + 1);
                            } else {
                                prop_assert_eq!(lms[i], before[i]);
                            }
                        }
                    }
                    TextOutcome::LandmarksFull => {
                        prop_assert!(matches!(assoc, Association::New));
                        prop_assert_eq!(count, capacity);
                        prop_assert_eq!(&lms, &before);
                    }
                    TextOutcome::Rejected => {
                        prop_assert_eq!(count, n0);
                        prop_assert_eq!(&lms, &before);
                    }
                }
            }
            // A valid observation from a valid pose into a set with room is never rejected for
            // want of a landmark: it either updates one or creates one.
            let o = Obs { text: TextId(0), pose: Pose2::new(0.5, -0.5, 0.3), z: z(2.0, 0.4) };
            let mut roomy = vec![Landmark::default(); count + 1];
            roomy[..count].copy_from_slice(&lms[..count]);
            let mut n = count;
            let out = integrate_text(&mut roomy, &mut n, o.text, &o.pose, &o.z, 9.21, 0.01);
            prop_assert!(matches!(out, TextOutcome::Created | TextOutcome::Updated), "{:?}", out);
        }

        /// The likelihood of a new landmark is the Gaussian density under the measurement noise
        /// `R` at squared Mahalanobis distance `gate` (computed here in `f64`): finite for every
        /// valid measurement, and lower for a wider gate.
        #[test]
        fn new_landmark_likelihood_is_the_density_at_the_gate(
            sr_exp in -4.0f32..3.0, sb_exp in -5.0f32..1.0,
            gate in 0.0f32..100.0, wider in 0.01f32..100.0,
        ) {
            let z = RangeBearing {
                range: 1.0,
                bearing: 0.0,
                sigma_range: libm::powf(10.0, sr_exp)
                    .clamp(SIGMA_RANGE_BOUNDS.0, SIGMA_RANGE_BOUNDS.1),
                sigma_bearing: libm::powf(10.0, sb_exp)
                    .clamp(SIGMA_BEARING_BOUNDS.0, SIGMA_BEARING_BOUNDS.1),
            };
            prop_assert!(z.is_valid());
            let l = new_landmark_log_likelihood(&z, gate);
            let (sr, sb) = (f64::from(z.sigma_range), f64::from(z.sigma_bearing));
            let want = -0.5 * f64::from(gate) - (2.0 * core::f64::consts::PI * sr * sb).ln();
            prop_assert!(l.is_finite());
            let err = (f64::from(l) - want).abs();
            prop_assert!(err <= 1e-5 * (1.0 + want.abs()), "{} vs {}", l, want);
            prop_assert!(new_landmark_log_likelihood(&z, gate + wider) < l);
        }
    }
}
