//! The shim's drivers: they run a harness body over and over, answering its choices.
//!
//! * [`exhaustive`]: an odometer over the *choice sequence*. Each run records the choices the
//!   body made and how many options each had; the next run replays the same prefix with the
//!   last choice that still has options advanced by one (later choices start again from 0).
//!   Because a deterministic body's options at a choice depend only on the choices before it,
//!   this visits every combination of the body's bounded choices exactly once — the same
//!   technique as the `exhaustigen` crate (written here from that description). A body that
//!   completes every run without a failed assertion is thereby proved for its finite domain.
//! * [`sampled`]: `runs` runs, each with its own ChaCha8 stream seeded from the harness name
//!   and the run index (set `PROOFS_SEED` to explore other streams). Draws are edge-biased
//!   (see [`Arbitrary`]). A test, not a proof.
//!
//! Both drivers catch the abandoned runs of [`assume`](crate::shim::assume)(false), tally the
//! cover points of the runs that were not abandoned, and fail if a cover point was never hit
//! or if the number of cover points differs from what the harness's test states (a cover
//! point placed where no run reaches it would otherwise go unnoticed). On a failed assertion
//! they print the failing case's choices, replay it with every choice printed, and re-raise.

extern crate std;

use core::any::type_name;
use core::fmt::Debug;
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use std::boxed::Box;
use std::cell::RefCell;
use std::panic::{self, AssertUnwindSafe};
use std::string::String;
use std::time::{Duration, Instant};
use std::vec::Vec;
use std::{eprintln, format, println};

/// An exhaustive harness that runs more cases than this has a domain larger than it states.
const MAX_EXHAUSTIVE_CASES: u64 = 200_000_000;
/// Widest integer range an exhaustive body may choose from in one call.
const MAX_EXHAUSTIVE_SPAN: u128 = 1 << 32;

/// The unwinding payload of an abandoned run (`assume(false)`).
struct Rejected;

/// Abandons the current run (raised without the panic hook, so nothing is printed).
pub(crate) fn reject() -> ! {
    panic::resume_unwind(Box::new(Rejected))
}

/// The choice-sequence odometer of the exhaustive driver: `(choice, options)` per call.
#[derive(Clone, Debug, Default)]
struct Odometer {
    choices: Vec<(u64, u64)>,
    pos: usize,
}

impl Odometer {
    /// The next choice among `options ≥ 1`.
    fn choose(&mut self, options: u64) -> u64 {
        assert!(options >= 1, "a choice needs at least one option");
        let v = match self.choices.get(self.pos) {
            Some(&(v, before)) => {
                assert_eq!(
                    before, options,
                    "the harness body is not deterministic: choice #{} had {} options, now {}",
                    self.pos, before, options
                );
                v
            }
            None => {
                self.choices.push((0, options));
                0
            }
        };
        self.pos += 1;
        v
    }

    /// Moves to the next choice sequence; false when every sequence has been run.
    fn advance(&mut self) -> bool {
        // Choices the last run did not reach are not part of its sequence.
        self.choices.truncate(self.pos);
        self.pos = 0;
        while let Some((v, options)) = self.choices.pop() {
            if v + 1 < options {
                self.choices.push((v + 1, options));
                return true;
            }
        }
        false
    }
}

/// The random source of the sampled driver.
pub struct Sampler(ChaCha8Rng);

impl Sampler {
    /// 32 random bits.
    pub fn u32(&mut self) -> u32 {
        self.0.next_u32()
    }

    /// 64 random bits.
    pub fn u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, n)` for `n ≥ 1` (widening multiply; the bias is below 2⁻³²).
    pub fn below(&mut self, n: u64) -> u64 {
        ((u128::from(self.u64()) * u128::from(n)) >> 64) as u64
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

enum Source {
    Idle,
    Exhaustive(Odometer),
    Sampled(Box<Sampler>),
}

/// Where a cover point is written, and its message.
type CoverKey = (&'static str, u32, &'static str);

struct Ctx {
    source: Source,
    /// Print every choice as it is made (the replay of a failing case).
    verbose: bool,
    /// Choices made in the current run (for the verbose listing).
    made: u64,
    /// Cover points evaluated in the current run, and whether each was true at least once.
    run_covers: Vec<(CoverKey, bool)>,
}

std::thread_local! {
    static CTX: RefCell<Ctx> = const {
        RefCell::new(Ctx {
            source: Source::Idle,
            verbose: false,
            made: 0,
            run_covers: Vec::new(),
        })
    };
}

fn with<R>(f: impl FnOnce(&mut Ctx) -> R) -> R {
    CTX.with(|c| f(&mut c.borrow_mut()))
}

const NO_DRIVER: &str = "a harness body was called outside a shim driver (run it through \
                         driver::exhaustive or driver::sampled, or under cargo kani)";

/// Prints a choice when a failing case is replayed.
pub(crate) fn note<T: Debug>(v: &T) {
    let (verbose, k) = with(|c| {
        c.made += 1;
        (c.verbose, c.made)
    });
    if verbose {
        eprintln!("    choice {k}: {v:?}");
    }
}

/// Types the shim can choose: enumerable when their domain is small, sampled always.
pub trait Arbitrary: Copy + Debug {
    /// Number of values when small enough to enumerate (`None`: the exhaustive driver refuses
    /// the type, the body must use [`any_in`](crate::shim::any_in) or
    /// [`any_of`](crate::shim::any_of)).
    const DOMAIN: Option<u64>;
    /// Value number `i < DOMAIN`.
    fn nth(i: u64) -> Self;
    /// An edge-biased random value.
    fn sample(s: &mut Sampler) -> Self;
}

impl Arbitrary for bool {
    const DOMAIN: Option<u64> = Some(2);
    fn nth(i: u64) -> Self {
        i == 1
    }
    fn sample(s: &mut Sampler) -> Self {
        s.u32() & 1 == 1
    }
}

macro_rules! arbitrary_int {
    ($($t:ty => $domain:expr),*) => {$(
        impl Arbitrary for $t {
            const DOMAIN: Option<u64> = $domain;
            fn nth(i: u64) -> Self {
                // Value number i counted from the type's minimum (only for enumerable types).
                (<$t>::MIN as i128 + i as i128) as $t
            }
            fn sample(s: &mut Sampler) -> Self {
                // A quarter of the draws from the values where integer code goes wrong.
                const EDGES: [i128; 9] = [
                    0,
                    1,
                    2,
                    -1,
                    <$t>::MIN as i128,
                    <$t>::MAX as i128,
                    <$t>::MAX as i128 - 1,
                    <$t>::MIN as i128 + 1,
                    <$t>::MAX as i128 / 2 + 1,
                ];
                if s.below(4) == 0 {
                    let e = EDGES[s.below(EDGES.len() as u64) as usize];
                    // -1 of an unsigned type wraps to its maximum: an edge as well.
                    e as $t
                } else {
                    s.u64() as $t
                }
            }
        }
    )*};
}
arbitrary_int!(
    u8 => Some(1 << 8), i8 => Some(1 << 8), u16 => Some(1 << 16), i16 => Some(1 << 16),
    u32 => None, i32 => None, u64 => None, i64 => None, usize => None
);

/// The `f32` values where floating-point code goes wrong, drawn often by [`sample_f32`].
pub const EDGE_F32: [f32; 32] = [
    f32::NAN,
    -f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    0.0,
    -0.0,
    f32::MIN_POSITIVE,
    -f32::MIN_POSITIVE,
    // Smallest and largest subnormals.
    f32::from_bits(1),
    -f32::from_bits(1),
    f32::from_bits(0x007f_ffff),
    -f32::from_bits(0x007f_ffff),
    f32::MAX,
    f32::MIN,
    f32::EPSILON,
    1.0,
    -1.0,
    0.5,
    -0.5,
    1e30,
    -1e30,
    1e-30,
    -1e-30,
    core::f32::consts::PI,
    -core::f32::consts::PI,
    core::f32::consts::TAU,
    16_777_216.0,
    -16_777_216.0,
    1e6,
    -1e6,
    0.1,
    -88.0,
];

/// An edge-biased `f32`: 20 % from [`EDGE_F32`], 20 % an arbitrary bit pattern (every NaN
/// payload, subnormals, huge magnitudes), 40 % a log-uniform magnitude in [1e-6, 1e6] with a
/// random sign, 20 % a small integer.
pub fn sample_f32(s: &mut Sampler) -> f32 {
    match s.below(10) {
        0 | 1 => EDGE_F32[s.below(EDGE_F32.len() as u64) as usize],
        2 | 3 => f32::from_bits(s.u32()),
        4..=7 => {
            let m = libm::pow(10.0, -6.0 + 12.0 * s.unit());
            let v = if s.u32() & 1 == 1 { -m } else { m };
            v as f32
        }
        _ => (s.below(41) as i32 - 20) as f32,
    }
}

impl Arbitrary for f32 {
    const DOMAIN: Option<u64> = None;
    fn nth(_: u64) -> Self {
        // DOMAIN is None: the exhaustive driver never asks.
        f32::NAN
    }
    fn sample(s: &mut Sampler) -> Self {
        sample_f32(s)
    }
}

/// Driver side of [`any`](crate::shim::any).
pub fn any<T: Arbitrary>() -> T {
    let v = with(|c| match &mut c.source {
        Source::Exhaustive(o) => match T::DOMAIN {
            Some(n) => T::nth(o.choose(n)),
            None => panic!(
                "any::<{}>() in an exhaustive harness: its domain cannot be enumerated; \
                 choose with any_in or any_of",
                type_name::<T>()
            ),
        },
        Source::Sampled(s) => T::sample(s),
        Source::Idle => panic!("{NO_DRIVER}"),
    });
    note(&v);
    v
}

/// Driver side of [`any_in`](crate::shim::any_in): an integer of `[lo, hi]`, `lo ≤ hi`.
pub(crate) fn int_in(lo: i128, hi: i128) -> i128 {
    // Ranges of the shim's integer types span at most 2⁶⁴ values.
    let span = (hi - lo) as u128 + 1;
    with(|c| match &mut c.source {
        Source::Exhaustive(o) => {
            assert!(
                span <= MAX_EXHAUSTIVE_SPAN,
                "any_in over {span} values in an exhaustive harness: too many to enumerate"
            );
            lo + i128::from(o.choose(span as u64))
        }
        Source::Sampled(s) => match s.below(8) {
            0 => lo,
            1 => hi,
            _ if span > u128::from(u64::MAX) => lo + i128::from(s.u64()),
            _ => lo + i128::from(s.below(span as u64)),
        },
        Source::Idle => panic!("{NO_DRIVER}"),
    })
}

/// Driver side of [`any_of`](crate::shim::any_of): an index below `len` (`usize::MAX` for an
/// empty slice, which the caller rejects).
pub(crate) fn index_below(len: usize) -> usize {
    if len == 0 {
        return usize::MAX;
    }
    with(|c| match &mut c.source {
        Source::Exhaustive(o) => o.choose(len as u64) as usize,
        Source::Sampled(s) => s.below(len as u64) as usize,
        Source::Idle => panic!("{NO_DRIVER}"),
    })
}

/// Driver side of [`any_f32_in`](crate::shim::any_f32_in).
pub(crate) fn f32_in(lo: f32, hi: f32) -> f32 {
    if lo.is_nan() || hi.is_nan() || lo > hi {
        reject();
    }
    let v = with(|c| match &mut c.source {
        Source::Exhaustive(_) => panic!(
            "any_f32_in in an exhaustive harness: the domain cannot be enumerated; \
             choose from a table with any_of"
        ),
        Source::Sampled(s) => {
            let uniform = |s: &mut Sampler| {
                let t = s.unit();
                (f64::from(lo) + t * (f64::from(hi) - f64::from(lo))) as f32
            };
            let v = match s.below(16) {
                0 | 1 => lo,
                2 | 3 => hi,
                4 if lo <= 0.0 && hi >= 0.0 => 0.0,
                5 => lo.next_up(),
                6 => hi.next_down(),
                7..=9 => {
                    // A log-uniform magnitude, for ranges that span many decades.
                    let top = f64::from(libm::fabsf(lo).max(libm::fabsf(hi))).max(1e-6);
                    let m = libm::pow(10.0, -6.0 + (libm::log10(top) + 6.0) * s.unit());
                    let v = (if s.u32() & 1 == 1 { -m } else { m }) as f32;
                    if v >= lo && v <= hi { v } else { uniform(s) }
                }
                _ => uniform(s),
            };
            v.max(lo).min(hi)
        }
        Source::Idle => panic!("{NO_DRIVER}"),
    });
    note(&v);
    v
}

/// Driver side of [`cover!`](crate::cover).
pub fn cover_point(cond: bool, msg: &'static str, file: &'static str, line: u32) {
    let key = (file, line, msg);
    with(|c| match c.run_covers.iter_mut().find(|(k, _)| *k == key) {
        Some((_, hit)) => *hit |= cond,
        None => c.run_covers.push((key, cond)),
    });
}

/// What a driver ran.
#[derive(Clone, Debug)]
pub struct Report {
    /// The harness.
    pub name: &'static str,
    /// `exhaustive proof` or `sampled test`.
    pub label: &'static str,
    /// Runs of the body, rejected ones included.
    pub cases: u64,
    /// Runs abandoned by `assume(false)`.
    pub rejected: u64,
    /// Every cover point: message and the number of runs in which it was true.
    pub covers: Vec<(String, u64)>,
    /// Wall time.
    pub elapsed: Duration,
}

#[derive(Default)]
struct Tally {
    covers: Vec<(CoverKey, u64)>,
}

impl Tally {
    fn merge(&mut self, run: &[(CoverKey, bool)]) {
        for &(key, hit) in run {
            match self.covers.iter_mut().find(|(k, _)| *k == key) {
                Some((_, n)) => *n += u64::from(hit),
                None => self.covers.push((key, u64::from(hit))),
            }
        }
    }
}

/// Outcome of one run.
enum Run {
    Passed(Vec<(CoverKey, bool)>),
    Rejected,
    Failed(Box<dyn core::any::Any + Send>),
}

fn run_once(source: Source, verbose: bool, body: fn()) -> (Run, Source) {
    with(|c| {
        c.source = source;
        c.verbose = verbose;
        c.made = 0;
        c.run_covers.clear();
    });
    let r = panic::catch_unwind(AssertUnwindSafe(body));
    let (source, covers) = with(|c| {
        (
            core::mem::replace(&mut c.source, Source::Idle),
            core::mem::take(&mut c.run_covers),
        )
    });
    let run = match r {
        Ok(()) => Run::Passed(covers),
        Err(p) if p.is::<Rejected>() => Run::Rejected,
        Err(p) => Run::Failed(p),
    };
    (run, source)
}

fn finish(
    name: &'static str,
    label: &'static str,
    expected_covers: usize,
    cases: u64,
    rejected: u64,
    tally: Tally,
    start: Instant,
) -> Report {
    let covers: Vec<(String, u64)> = tally
        .covers
        .iter()
        .map(|&((file, line, msg), n)| (format!("{msg} ({file}:{line})"), n))
        .collect();
    let report = Report {
        name,
        label,
        cases,
        rejected,
        covers,
        elapsed: start.elapsed(),
    };
    let hit = report.covers.iter().filter(|(_, n)| *n > 0).count();
    println!(
        "{name}: {label}, {cases} cases ({rejected} rejected by assume), {hit}/{} cover points \
         hit, {:.2} s",
        report.covers.len(),
        report.elapsed.as_secs_f64()
    );
    for (msg, n) in &report.covers {
        println!("    cover {msg}: {n} runs");
    }
    assert!(
        cases > rejected,
        "{name}: every run was rejected by assume: the harness checked nothing"
    );
    assert_eq!(
        report.covers.len(),
        expected_covers,
        "{name}: {} cover points were reached, the test states {expected_covers} \
         (a cover point no run reaches is vacuous): {:?}",
        report.covers.len(),
        report.covers
    );
    for (msg, n) in &report.covers {
        assert!(*n > 0, "{name}: cover point never hit: {msg}");
    }
    report
}

/// Runs `body` on every sequence of its bounded choices (see the module docs); panics on the
/// first failing case, on a cover point never hit, or when the number of cover points is not
/// `expected_covers`.
pub fn exhaustive(name: &'static str, expected_covers: usize, body: fn()) -> Report {
    let start = Instant::now();
    let mut tally = Tally::default();
    let mut odometer = Odometer::default();
    let (mut cases, mut rejected) = (0u64, 0u64);
    loop {
        let (run, source) = run_once(Source::Exhaustive(odometer), false, body);
        odometer = match source {
            Source::Exhaustive(o) => o,
            _ => unreachable!("the driver's source is replaced only by the driver"),
        };
        cases += 1;
        match run {
            Run::Passed(covers) => tally.merge(&covers),
            Run::Rejected => rejected += 1,
            Run::Failed(payload) => {
                let made = odometer.choices.get(..odometer.pos).unwrap_or(&[]).to_vec();
                eprintln!(
                    "{name}: exhaustive case {cases} failed; choices (choice, options): {made:?}"
                );
                eprintln!("  replaying it with every choice printed:");
                let replay = Odometer {
                    choices: made,
                    pos: 0,
                };
                let _ = run_once(Source::Exhaustive(replay), true, body);
                panic::resume_unwind(payload);
            }
        }
        assert!(
            cases <= MAX_EXHAUSTIVE_CASES,
            "{name}: more than {MAX_EXHAUSTIVE_CASES} cases: the domain is larger than stated"
        );
        if !odometer.advance() {
            break;
        }
    }
    finish(
        name,
        "exhaustive proof",
        expected_covers,
        cases,
        rejected,
        tally,
        start,
    )
}

/// SplitMix64: spreads consecutive run indices into unrelated seeds.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The base seed of a sampled harness: FNV-1a of its name, xor `PROOFS_SEED` when set.
fn base_seed(name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    let extra = std::env::var("PROOFS_SEED")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .unwrap_or(0);
    h ^ extra
}

/// Runs `body` `runs` times with seeded random choices; panics on the first failing run, on a
/// cover point never hit, or when the number of cover points is not `expected_covers`.
pub fn sampled(name: &'static str, runs: u64, expected_covers: usize, body: fn()) -> Report {
    let start = Instant::now();
    let base = base_seed(name);
    let mut tally = Tally::default();
    let (mut cases, mut rejected) = (0u64, 0u64);
    for i in 0..runs {
        let seed = splitmix64(base.wrapping_add(i));
        let source = Source::Sampled(Box::new(Sampler(ChaCha8Rng::seed_from_u64(seed))));
        let (run, _) = run_once(source, false, body);
        cases += 1;
        match run {
            Run::Passed(covers) => tally.merge(&covers),
            Run::Rejected => rejected += 1,
            Run::Failed(payload) => {
                eprintln!("{name}: sampled run {i} (stream seed {seed:#018x}) failed");
                eprintln!("  replaying it with every choice printed:");
                let source = Source::Sampled(Box::new(Sampler(ChaCha8Rng::seed_from_u64(seed))));
                let _ = run_once(source, true, body);
                panic::resume_unwind(payload);
            }
        }
    }
    finish(
        name,
        "sampled test",
        expected_covers,
        cases,
        rejected,
        tally,
        start,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shim::{any, any_in, any_of, assume};

    std::thread_local! {
        static SEEN: RefCell<Vec<(u8, bool, u16)>> = const { RefCell::new(Vec::new()) };
    }

    fn record() {
        let a: u8 = any_in(0..3);
        let b: bool = any();
        // The second choice's range depends on the first, as in the harnesses.
        let c: u16 = any_in(0..=u16::from(a));
        SEEN.with(|s| s.borrow_mut().push((a, b, c)));
    }

    /// The odometer runs every combination exactly once, including dependent ranges.
    #[test]
    fn exhaustive_visits_every_combination_once() {
        SEEN.with(|s| s.borrow_mut().clear());
        let r = exhaustive("record", 0, record);
        let mut seen = SEEN.with(|s| s.borrow().clone());
        // a = 0: 2 × 1, a = 1: 2 × 2, a = 2: 2 × 3.
        assert_eq!(r.cases, 12);
        assert_eq!(seen.len(), 12);
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), 12);
        assert!(seen.iter().all(|&(a, _, c)| a < 3 && c <= u16::from(a)));
    }

    fn rejecting() {
        let a: u8 = any_in(0..=9);
        assume(a.is_multiple_of(2));
        crate::cover!(a == 8, "eight");
    }

    #[test]
    fn assume_rejects_runs_and_covers_count_accepted_runs() {
        let r = exhaustive("rejecting", 1, rejecting);
        assert_eq!((r.cases, r.rejected), (10, 5));
        assert_eq!(r.covers.len(), 1);
        assert_eq!(r.covers[0].1, 1);
    }

    fn never_covered() {
        let a: u8 = any_in(0..=3);
        crate::cover!(a > 3, "impossible");
    }

    #[test]
    #[should_panic(expected = "cover point never hit")]
    fn a_cover_point_never_hit_fails() {
        let _ = exhaustive("never_covered", 1, never_covered);
    }

    #[test]
    #[should_panic(expected = "cover points were reached")]
    fn a_cover_point_never_reached_fails() {
        // `rejecting` has one reachable cover point; claiming two is caught.
        let _ = exhaustive("rejecting", 2, rejecting);
    }

    fn failing() {
        let a: u8 = any_in(0..=200);
        assert!(a != 117, "found the planted failure");
    }

    #[test]
    #[should_panic(expected = "found the planted failure")]
    fn exhaustive_finds_a_planted_failure() {
        let _ = exhaustive("failing", 0, failing);
    }

    #[test]
    #[should_panic(expected = "its domain cannot be enumerated")]
    fn exhaustive_refuses_unbounded_types() {
        fn body() {
            let _: f32 = any();
        }
        let _ = exhaustive("unbounded", 0, body);
    }

    fn sample_edges() {
        let x: f32 = any();
        crate::cover!(x.is_nan(), "NaN");
        crate::cover!(x.is_infinite(), "infinite");
        crate::cover!(x == 0.0, "zero");
        crate::cover!(x.is_subnormal(), "subnormal");
        crate::cover!(x.is_finite() && libm::fabsf(x) > 1e30, "huge");
        let k: u32 = any_in(5..=9);
        assert!((5..=9).contains(&k));
        crate::cover!(k == 5, "low end");
        crate::cover!(k == 9, "high end");
        let y = crate::shim::any_f32_in(-2.0, 3.0);
        assert!((-2.0..=3.0).contains(&y));
        let z = any_of(&[1u8, 2, 3]);
        assert!((1..=3).contains(&z));
    }

    /// The sampled driver reaches every class of f32 and both ends of a range in few runs.
    #[test]
    fn sampled_draws_are_edge_biased() {
        let r = sampled("sample_edges", 2_000, 7, sample_edges);
        assert_eq!(r.cases, 2_000);
        for (msg, n) in &r.covers {
            assert!(*n >= 10, "{msg} drawn only {n} times in 2000 runs");
        }
    }
}
