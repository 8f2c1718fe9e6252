//! Harnesses for `contextslam_core::aisle_detection::AisleTracker<N>`: any sequence of
//! updates keeps the invariant, accounts for every detection once, numbers aisles in order of
//! first detection and never removes or renumbers one, and drops new aisles only when full.

use crate::cover;
use crate::shim::{any, any_f32_in, any_in};
use contextslam_core::aisle_detection::{Aisle, AisleTracker, TrackerUpdate};

/// An aisle along the segment `a → b`, `width` wide, with entrances 1 m beyond each end.
pub fn aisle(a: [f32; 2], b: [f32; 2], width: f32) -> Aisle {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = libm::hypotf(dx, dy);
    let (ux, uy) = if len > 0.0 {
        (dx / len, dy / len)
    } else {
        (0.0, 0.0)
    };
    Aisle {
        number: 1,
        axis: [a, b],
        width_m: width,
        entrances: [[a[0] - ux, a[1] - uy], [b[0] + ux, b[1] + uy]],
        wall_support: [1.0, 0.9],
        free_fraction: 0.8,
        score: len * 0.72,
    }
}

/// Detections of the exhaustive harness (by design): `A` along y = 0 from 0 to 10; `A2` the
/// same aisle seen longer and slightly shifted; `B` parallel 5 m away (another aisle); `C`
/// across `A` (not parallel: another aisle); `F` on `A`'s line but beyond its end (another
/// aisle); `E` spanning `A` and `F` (matches both once both are tracked); and one that is not
/// `Aisle::is_valid` (NaN width).
pub fn detections() -> [Aisle; 7] {
    [
        aisle([0.0, 0.0], [10.0, 0.0], 2.0),
        aisle([-1.0, 0.1], [12.0, 0.1], 2.2),
        aisle([0.0, 5.0], [10.0, 5.0], 2.0),
        aisle([5.0, -5.0], [5.0, 5.0], 2.0),
        aisle([13.0, 0.0], [20.0, 0.0], 2.0),
        aisle([0.0, 0.0], [20.0, 0.0], 2.0),
        aisle([0.0, 0.0], [10.0, 0.0], f32::NAN),
    ]
}

/// What a run saw, for cover points.
#[derive(Clone, Copy, Debug, Default)]
pub struct TrackerTrace {
    /// The sum of every update's summary.
    pub total: TrackerUpdate,
    /// A tracked aisle's geometry was refined.
    pub refined: bool,
    /// The most aisles tracked.
    pub peak: usize,
}

/// Runs `update(dets)` and asserts the contract of `AisleTracker`:
///
/// "Invariant: `len ≤ N`; `aisles[i].number == i + 1` and each is `Aisle::is_valid` for
/// `i < len`; `max_parallel_rad` in [0, π/4]. Checked by `AisleTracker::is_valid`." and of an
/// update: "the tracked aisle takes the detection's geometry … and keeps its number. A
/// detection that matches none becomes a new aisle with the next number; when the tracker is
/// full it is dropped and counted. Aisles are never removed or reordered, so
/// `aisles()[i].number == i + 1` and an index stays a stable id." — read as: every detection is
/// counted once, as matched, added, dropped or invalid (`TrackerUpdate`); `invalid` counts the
/// detections that are not `Aisle::is_valid`; `ambiguous ≤ matched`; the tracker grows by
/// `added` and its `dropped()` by `dropped`; a drop only when full; every aisle tracked before
/// is still tracked under its number, its geometry unchanged or that of one of this update's
/// detections, and every new aisle has the geometry of one.
pub fn checked_update<const N: usize>(
    t: &mut AisleTracker<N>,
    dets: &[Aisle],
    trace: &mut TrackerTrace,
) -> TrackerUpdate {
    let before = t.clone();
    let u = t.update(dets);
    assert!(t.is_valid(), "tracker invalid after an update: {t:?}");
    let n = dets.len() as u32;
    assert_eq!(
        u.matched + u.added + u.dropped + u.invalid,
        n,
        "detections unaccounted: {u:?}"
    );
    let invalid = dets.iter().filter(|d| !d.is_valid()).count() as u32;
    assert_eq!(u.invalid, invalid);
    assert!(u.ambiguous <= u.matched);
    let (len0, len1) = (before.aisles().len(), t.aisles().len());
    assert!(len1 <= N);
    assert_eq!(len1, len0 + u.added as usize);
    assert_eq!(t.dropped(), before.dropped() + u.dropped);
    if u.dropped > 0 {
        assert_eq!(len1, N, "dropped a new aisle with room left");
    }
    let same_geometry = |a: &Aisle, d: &Aisle| {
        Aisle {
            number: a.number,
            ..*d
        } == *a
    };
    for (i, a) in t.aisles().iter().enumerate() {
        assert_eq!(usize::from(a.number), i + 1);
        assert_eq!(t.get(a.number), Some(a));
        match before.aisles().get(i) {
            Some(old) => {
                assert_eq!(old.number, a.number);
                let refined = old != a;
                assert!(
                    !refined || dets.iter().any(|d| d.is_valid() && same_geometry(a, d)),
                    "aisle {} changed to a geometry no detection had",
                    a.number
                );
                trace.refined |= refined;
            }
            None => assert!(
                dets.iter().any(|d| d.is_valid() && same_geometry(a, d)),
                "new aisle {} is no detection",
                a.number
            ),
        }
    }
    assert_eq!(t.get(0), None);
    assert_eq!(t.get(len1 as u16 + 1), None);
    let s = &mut trace.total;
    s.matched += u.matched;
    s.added += u.added;
    s.dropped += u.dropped;
    s.ambiguous += u.ambiguous;
    s.invalid += u.invalid;
    trace.peak = trace.peak.max(len1);
    u
}

/// Updates per sequence of the exhaustive harness.
pub const EXHAUSTIVE_UPDATES: usize = 3;
/// Most detections per update of the exhaustive harness.
pub const EXHAUSTIVE_DETECTIONS: usize = 2;

fn exhaustive_run<const N: usize>() -> TrackerTrace {
    let all = detections();
    let mut t = AisleTracker::<N>::new();
    assert!(t.is_valid() && t.aisles().is_empty());
    let mut trace = TrackerTrace::default();
    for _ in 0..EXHAUSTIVE_UPDATES {
        let k: usize = any_in(0..=EXHAUSTIVE_DETECTIONS);
        let mut dets = [all[0]; EXHAUSTIVE_DETECTIONS];
        for d in dets.iter_mut().take(k) {
            *d = all[any_in(0..all.len())];
        }
        checked_update(&mut t, &dets[..k], &mut trace);
    }
    trace
}

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 5).
///
/// Invariant, from `AisleTracker`: "Invariant: `len ≤ N`; `aisles[i].number == i + 1` and
/// each is `Aisle::is_valid` for `i < len`; `max_parallel_rad` in [0, π/4]." — with the update
/// rules as read in [`checked_update`].
///
/// Domain: capacities `N` = 0 … 3 × every sequence of 3 updates, each of 0, 1 or 2 detections
/// from the 7 of [`detections`] (57 choices): 4 · 57³ = 740 772 sequences.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(5))]
pub fn verify_aisle_tracker_updates() {
    let n: usize = any_in(0..=3);
    let t = match n {
        0 => exhaustive_run::<0>(),
        1 => exhaustive_run::<1>(),
        2 => exhaustive_run::<2>(),
        _ => exhaustive_run::<3>(),
    };
    cover!(
        t.total.dropped > 0 && n > 0,
        "a new aisle dropped by a full tracker"
    );
    cover!(
        t.total.ambiguous > 0,
        "a detection matching two tracked aisles"
    );
    cover!(t.refined, "a tracked aisle refined");
    cover!(t.peak == 3, "three aisles tracked");
    cover!(t.total.invalid > 0, "an invalid detection refused");
}

/// Updates per sampled sequence.
pub const SAMPLED_UPDATES: usize = if cfg!(kani) { 2 } else { 10 };
/// Most detections per sampled update.
pub const SAMPLED_DETECTIONS: usize = if cfg!(kani) { 2 } else { 6 };

fn sampled_run<const N: usize>() -> TrackerTrace {
    let mut t = AisleTracker::<N>::new();
    let mut trace = TrackerTrace::default();
    for _ in 0..SAMPLED_UPDATES {
        let k: usize = any_in(0..=SAMPLED_DETECTIONS);
        let mut dets = [Aisle::default(); SAMPLED_DETECTIONS];
        for d in dets.iter_mut().take(k) {
            // Aisles on a 3 × 3 grid of places, in two directions, of varied lengths — so they
            // match, overlap and miss each other — sometimes with any f32 in a field.
            let (x, y) = (any_in(0u8..=2) as f32 * 4.0, any_in(0u8..=2) as f32 * 4.0);
            let along_x: bool = any();
            let len = any_f32_in(0.5, 9.0);
            let (dx, dy) = (any_f32_in(-0.3, 0.3), any_f32_in(-0.3, 0.3));
            let a = [x + dx, y + dy];
            let b = if along_x {
                [a[0] + len, a[1] + dy]
            } else {
                [a[0] + dx, a[1] + len]
            };
            *d = aisle(a, b, any_f32_in(0.8, 3.0));
            if any_in(0u8..=9) == 0 {
                d.width_m = any();
            }
            if any_in(0u8..=19) == 0 {
                d.axis[1][0] = any();
            }
        }
        checked_update(&mut t, &dets[..k], &mut trace);
    }
    trace
}

/// **Sampled** (a test, not a proof); Kani: two symbolic updates (unwind 33: `N` up to 32).
///
/// Invariant: as [`verify_aisle_tracker_updates`].
///
/// Domain: capacities 0 … 4, 8 and 32; 10 updates of up to 6 detections, placed on a
/// 3 × 3 grid with jitter, along x or y, 0.5–9 m long, 0.8–3 m wide, a tenth with any `f32`
/// width and a twentieth with any `f32` end coordinate.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(33))]
pub fn verify_aisle_tracker_sampled() {
    let n: usize = any_in(0..=6);
    let t = match n {
        0 => sampled_run::<0>(),
        1 => sampled_run::<1>(),
        2 => sampled_run::<2>(),
        3 => sampled_run::<3>(),
        4 => sampled_run::<4>(),
        5 => sampled_run::<8>(),
        _ => sampled_run::<32>(),
    };
    cover!(t.total.dropped > 0, "new aisles dropped");
    cover!(t.total.ambiguous > 0, "an ambiguous detection");
    cover!(t.peak >= 8, "many aisles tracked");
}

#[cfg(all(test, not(kani)))]
mod tests {
    use super::*;
    use crate::shim::driver;

    /// The detections are what their doc says.
    #[test]
    fn detections_are_as_described() {
        let d = detections();
        assert!(d[..6].iter().all(Aisle::is_valid));
        assert!(!d[6].is_valid());
        let mut t = AisleTracker::<8>::new();
        let u = t.update(&[d[0], d[2], d[3], d[4]]);
        assert_eq!((u.added, u.matched), (4, 0), "A, B, C, F are four aisles");
        let u = t.update(&[d[1]]);
        assert_eq!((u.matched, u.ambiguous), (1, 0), "A2 is A");
        let u = t.update(&[d[5]]);
        assert_eq!((u.matched, u.ambiguous), (1, 1), "E matches A and F");
    }

    #[test]
    fn verify_aisle_tracker_updates() {
        let r = driver::exhaustive(
            "verify_aisle_tracker_updates",
            5,
            super::verify_aisle_tracker_updates,
        );
        assert_eq!(r.cases, 4 * 57 * 57 * 57);
    }

    #[test]
    fn verify_aisle_tracker_sampled() {
        driver::sampled(
            "verify_aisle_tracker_sampled",
            20_000,
            3,
            super::verify_aisle_tracker_sampled,
        );
    }
}
