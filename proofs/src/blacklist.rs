//! Harnesses for `contextslam_core::frontier_detection::Blacklist<N>`: any sequence of adds
//! and expiries keeps the invariant, never holds more than `N` entries, and agrees with a
//! model of the documented rules — entries, replacements and `contains`.

use crate::cover;
use crate::shim::{any, any_f32_in, any_in};
use contextslam_core::frontier_detection::{
    Blacklist, BlacklistAdd, BlacklistEntry, BlacklistError,
};
use contextslam_core::time::Timestamp;

/// Largest capacity of the harnesses.
pub const MAX_N: usize = 4;

/// The documented rules, on a plain array.
#[derive(Clone, Copy, Debug)]
struct Model<const N: usize> {
    entries: [BlacklistEntry; N],
    len: usize,
    replacements: u32,
}

impl<const N: usize> Model<N> {
    fn new() -> Self {
        Model {
            entries: [BlacklistEntry::default(); N],
            len: 0,
            replacements: 0,
        }
    }

    /// "Drops the entries with `until ≤ now`, keeping the others in order."
    fn expire(&mut self, now: Timestamp) {
        let mut kept = 0;
        for k in 0..self.len {
            if self.entries[k].until > now {
                self.entries[kept] = self.entries[k];
                kept += 1;
            }
        }
        self.len = kept;
    }

    /// "Blacklists the disc of `radius_m` around `point` for `duration_us` from `now`. Expired
    /// entries are dropped first; when the list is still full, the entry that expires first
    /// (the lowest slot among equals) is replaced and counted in `Blacklist::replacements`."
    /// Errors: "`BlacklistError::BadEntry` for a non-finite point, a radius not finite and > 0
    /// or a duration ≤ 0; `BlacklistError::NoCapacity` when `N = 0`."
    fn add(
        &mut self,
        point: [f32; 2],
        radius_m: f32,
        now: Timestamp,
        duration_us: i64,
    ) -> Result<BlacklistAdd, BlacklistError> {
        let ok = point[0].is_finite()
            && point[1].is_finite()
            && radius_m.is_finite()
            && radius_m > 0.0
            && duration_us > 0;
        if !ok {
            return Err(BlacklistError::BadEntry);
        }
        if N == 0 {
            return Err(BlacklistError::NoCapacity);
        }
        self.expire(now);
        let e = BlacklistEntry {
            point,
            radius_m,
            until: now.saturating_add_micros(duration_us),
        };
        if self.len < N {
            self.entries[self.len] = e;
            self.len += 1;
            return Ok(BlacklistAdd::Added);
        }
        let mut first = 0;
        for k in 1..N {
            if self.entries[k].until < self.entries[first].until {
                first = k;
            }
        }
        self.entries[first] = e;
        self.replacements += 1;
        Ok(BlacklistAdd::Replaced)
    }

    /// "True when an unexpired entry (`now < until`) covers `p`. A non-finite `p` is never
    /// covered." — covered: within `radius_m` of the entry's point.
    fn contains(&self, p: [f32; 2], now: Timestamp) -> bool {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return false;
        }
        let mut any = false;
        for e in &self.entries[..self.len] {
            let (dx, dy) = (p[0] - e.point[0], p[1] - e.point[1]);
            any |= now < e.until && dx * dx + dy * dy <= e.radius_m * e.radius_m;
        }
        any
    }
}

/// What a run saw, for cover points.
#[derive(Clone, Copy, Debug, Default)]
pub struct BlacklistTrace {
    /// An add replaced an unexpired entry.
    pub replaced: bool,
    /// An add found room only after dropping expired entries.
    pub expired_made_room: bool,
    /// An add was refused.
    pub refused: bool,
    /// `contains` was true for a probe.
    pub contained: bool,
}

/// One operation: add (with its entry, time and duration) or expire (with its time).
#[derive(Clone, Copy, Debug)]
pub enum BlOp {
    /// `add(point, radius, now, duration)`.
    Add([f32; 2], f32, Timestamp, i64),
    /// `expire(now)`.
    Expire(Timestamp),
}

/// Applies `op` to the blacklist and the model and asserts the invariant of `Blacklist`:
/// "`len ≤ N` and every stored entry (`entries()[..len]`) is `BlacklistEntry::is_valid`.
/// Checked by `Blacklist::is_valid`." — and that results, entries (in order), `len`,
/// `replacements` and `contains` at `probes × times` agree with the documented rules.
fn apply<const N: usize>(
    b: &mut Blacklist<N>,
    m: &mut Model<N>,
    op: BlOp,
    probes: &[[f32; 2]],
    times: &[Timestamp],
    t: &mut BlacklistTrace,
) {
    match op {
        BlOp::Add(p, r, now, d) => {
            let full_before = b.len() == N;
            let got = b.add(p, r, now, d);
            let want = m.add(p, r, now, d);
            assert_eq!(got, want, "add({p:?}, {r}, {now:?}, {d})");
            t.replaced |= got == Ok(BlacklistAdd::Replaced);
            t.expired_made_room |= full_before && got == Ok(BlacklistAdd::Added);
            t.refused |= got.is_err();
        }
        BlOp::Expire(now) => {
            b.expire(now);
            m.expire(now);
        }
    }
    assert!(b.is_valid(), "invalid after {op:?}: {b:?}");
    assert!(b.len() <= N);
    assert_eq!(b.is_empty(), m.len == 0);
    assert_eq!(b.entries(), &m.entries[..m.len], "entries after {op:?}");
    assert_eq!(b.replacements(), m.replacements);
    for &p in probes {
        for &now in times {
            let c = b.contains(p, now);
            assert_eq!(c, m.contains(p, now), "contains({p:?}, {now:?})");
            t.contained |= c;
        }
    }
}

/// Entries of the exhaustive harness: two valid discs (overlapping probes differently), a NaN
/// point, an infinite coordinate, a zero and a NaN radius.
pub const ENTRIES: [([f32; 2], f32); 6] = [
    ([0.0, 0.0], 1.0),
    ([2.5, 0.0], 0.6),
    ([f32::NAN, 0.0], 1.0),
    ([0.0, f32::INFINITY], 1.0),
    ([0.0, 0.0], 0.0),
    ([1.0, 1.0], f32::NAN),
];
/// Times of the exhaustive harness: the start, later, the end of time.
pub const NOWS: [Timestamp; 3] = [Timestamp(0), Timestamp(5), Timestamp(i64::MAX)];
/// Durations of the exhaustive harness: short (entries added at 0 expire at 3, before 5),
/// zero (refused), saturating.
pub const DURATIONS: [i64; 3] = [3, 0, i64::MAX];
/// Probe points: inside the first disc, on its rim, inside the second, outside both, NaN.
pub const PROBES: [[f32; 2]; 5] = [
    [0.2, 0.0],
    [1.0, 0.0],
    [2.6, 0.1],
    [5.0, 5.0],
    [f32::NAN, 0.0],
];
/// Probe times: every time of [`NOWS`], and around the short entries' expiry.
pub const PROBE_TIMES: [Timestamp; 6] = [
    Timestamp(0),
    Timestamp(2),
    Timestamp(3),
    Timestamp(5),
    Timestamp(i64::MAX - 1),
    Timestamp(i64::MAX),
];

/// Operations per sequence of the exhaustive harness.
pub const EXHAUSTIVE_OPS: usize = 3;

fn exhaustive_run<const N: usize>() -> BlacklistTrace {
    let mut b = Blacklist::<N>::new();
    let mut m = Model::<N>::new();
    assert!(b.is_valid() && b.is_empty());
    let mut t = BlacklistTrace::default();
    for _ in 0..EXHAUSTIVE_OPS {
        let k: usize = any_in(0..ENTRIES.len() * NOWS.len() * DURATIONS.len() + NOWS.len());
        let op = if k < NOWS.len() {
            BlOp::Expire(NOWS[k])
        } else {
            let k = k - NOWS.len();
            let (p, r) = ENTRIES[k % ENTRIES.len()];
            let k = k / ENTRIES.len();
            BlOp::Add(p, r, NOWS[k % NOWS.len()], DURATIONS[k / NOWS.len()])
        };
        apply(&mut b, &mut m, op, &PROBES, &PROBE_TIMES, &mut t);
    }
    t
}

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 7: 6 probe times).
///
/// Invariant, from `Blacklist`: "Invariant: `len ≤ N` and every stored entry
/// (`entries()[..len]`) is `BlacklistEntry::is_valid`." — and `add`'s "Expired entries are
/// dropped first; when the list is still full, the entry that expires first (the lowest slot
/// among equals) is replaced and counted in `Blacklist::replacements`", `expire`'s "Drops the
/// entries with `until ≤ now`, keeping the others in order" and `contains`' "True when an
/// unexpired entry (`now < until`) covers `p`. A non-finite `p` is never covered." (all of the
/// model in this file).
///
/// Domain: capacities `N` = 0 … 3 × every sequence of 3 operations, each an `expire` at one of
/// [`NOWS`] or an `add` of one of [`ENTRIES`] at one of [`NOWS`] for one of [`DURATIONS`]
/// (57 operations): 4 · 57³ = 740 772 sequences; after each operation `contains` at every
/// [`PROBES`] × [`PROBE_TIMES`].
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(7))]
pub fn verify_blacklist_operations() {
    let n: usize = any_in(0..=3);
    let t = match n {
        0 => exhaustive_run::<0>(),
        1 => exhaustive_run::<1>(),
        2 => exhaustive_run::<2>(),
        _ => exhaustive_run::<3>(),
    };
    cover!(t.replaced, "a full list replaced its first-expiring entry");
    cover!(t.expired_made_room, "expired entries made room");
    cover!(t.refused && n == 0, "no capacity");
    cover!(t.contained, "a point blacklisted");
}

/// Operations per sampled sequence.
pub const SAMPLED_OPS: usize = if cfg!(kani) { 3 } else { 30 };

fn sampled_run<const N: usize>() -> BlacklistTrace {
    let mut b = Blacklist::<N>::new();
    let mut m = Model::<N>::new();
    let mut t = BlacklistTrace::default();
    let mut now = Timestamp(0);
    let mut probes = [[0.0f32; 2]; 3];
    for _ in 0..SAMPLED_OPS {
        now = if any_in(0u8..=19) == 0 {
            Timestamp(any())
        } else {
            now.saturating_add_micros(any_in(-2..=10))
        };
        let op = if any_in(0u8..=3) == 0 {
            BlOp::Expire(now)
        } else {
            let coord = || {
                if any_in(0u8..=9) == 0 {
                    any::<f32>()
                } else {
                    any_f32_in(-5.0, 5.0)
                }
            };
            let r = if any_in(0u8..=9) == 0 {
                any::<f32>()
            } else {
                any_f32_in(0.0, 3.0)
            };
            let d = match any_in(0u8..=9) {
                0 => any::<i64>(),
                1 => 0,
                _ => any_in(1..=20),
            };
            BlOp::Add([coord(), coord()], r, now, d)
        };
        for p in probes.iter_mut() {
            *p = [any_f32_in(-6.0, 6.0), any_f32_in(-6.0, 6.0)];
        }
        let times = [now, now.saturating_add_micros(any_in(0..=25))];
        apply(&mut b, &mut m, op, &probes, &times, &mut t);
    }
    t
}

/// **Sampled** (a test, not a proof); Kani: three symbolic operations (unwind 7).
///
/// Invariant: as [`verify_blacklist_operations`] (the model in this file).
///
/// Domain: capacities 0 … 4; 30 operations, a quarter `expire`, the rest `add` with points and
/// radii mostly plausible, sometimes any `f32`, durations 1–20 µs, 0 or any `i64`, times that
/// mostly advance by −2 … 10 µs and sometimes jump anywhere; after each, `contains` at 3 random
/// points and 2 times.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(7))]
pub fn verify_blacklist_sampled() {
    let n: usize = any_in(0..=MAX_N);
    let t = match n {
        0 => sampled_run::<0>(),
        1 => sampled_run::<1>(),
        2 => sampled_run::<2>(),
        3 => sampled_run::<3>(),
        _ => sampled_run::<4>(),
    };
    cover!(
        t.replaced && n == MAX_N,
        "the largest list replaced an entry"
    );
    cover!(t.expired_made_room, "expired entries made room");
    cover!(t.contained, "a point blacklisted");
}

#[cfg(all(test, not(kani)))]
mod tests {
    use crate::shim::driver;

    #[test]
    fn verify_blacklist_operations() {
        let r = driver::exhaustive(
            "verify_blacklist_operations",
            4,
            super::verify_blacklist_operations,
        );
        assert_eq!(r.cases, 4 * 57 * 57 * 57);
    }

    #[test]
    fn verify_blacklist_sampled() {
        driver::sampled(
            "verify_blacklist_sampled",
            20_000,
            3,
            super::verify_blacklist_sampled,
        );
    }
}
