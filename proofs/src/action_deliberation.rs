//! Harnesses for `contextslam_core::action_deliberation::Deliberation`: from every reachable
//! state, under every event sequence, the machine keeps its invariant, its variant decreases
//! on every change, and it ends within `max_transitions()` changes — at the latest on a `Tick`
//! at the final deadline.

use crate::cover;
use crate::shim::{any, any_f32_in, any_in, any_of};
use contextslam_core::action_deliberation::{
    AisleCandidate, Command, Deliberation, DeliberationLimits, Event, FailReason, Outcome, State,
};
use contextslam_core::time::Timestamp;

const S: i64 = 1_000_000;

/// What a checked run saw, for cover points.
#[derive(Clone, Copy, Debug, Default)]
pub struct Trace {
    /// Steps that changed the state or issued a command.
    pub changes: u32,
    /// The bound `max_transitions()` of the initial state.
    pub bound: u32,
    /// Reached `Done` within the event sequence itself (not only at the final `Tick`).
    pub ended: bool,
    /// The outcome when `ended`.
    pub outcome: Option<Outcome>,
    /// Entered Safe Stop or Localization Lost and resumed from it.
    pub resumed: bool,
    /// Searched an aisle (entered Search Aisle).
    pub searched: bool,
    /// Reached Finish Search.
    pub finishing: bool,
    /// Held still in Explore (a deferred aisle).
    pub held: bool,
    /// Steps before the machine was terminal.
    pub live_steps: u32,
    /// The outcome after the final `Tick`.
    pub final_outcome: Option<Outcome>,
}

/// A machine under check: every step goes through [`Checked::step`].
pub struct Checked {
    /// The machine.
    pub d: Deliberation,
    /// What was seen.
    pub trace: Trace,
    deadline: Timestamp,
}

impl Checked {
    /// A new machine; asserts it is valid and in Explore with `ExploreFrontier` in force.
    pub fn new(limits: DeliberationLimits, query_len: u8, start: Timestamp) -> Self {
        let d = match Deliberation::new(limits, query_len, start) {
            Ok(d) => d,
            Err(e) => panic!("the harness's limits are refused ({e:?}): {limits:?}"),
        };
        assert!(d.is_valid());
        assert_eq!(d.state(), State::Explore);
        assert_eq!(d.command(), Command::ExploreFrontier);
        let bound = d.max_transitions();
        let deadline = d.final_deadline();
        Checked {
            d,
            trace: Trace {
                bound,
                ..Trace::default()
            },
            deadline,
        }
    }

    /// Feeds `event` and asserts the machine's contract (the doc of `Deliberation`):
    ///
    /// "**Invariant** (`Deliberation::is_valid`) …" after the step; of the variant, "Every
    /// step with `changed == true` decreases it strictly in lexicographic order … Every other
    /// step leaves it unchanged. As the tuple is bounded below, at most
    /// `Deliberation::max_transitions` changes can follow — a bound that itself decreases by
    /// at least one on every change."; "A `Tick` at `now ≥ T` makes any state terminal"
    /// (probed from every state reached, on a copy); and of `Step::changed`: "True when the
    /// state changed or a command was issued (exactly when `command` is `Some`)", and the
    /// command issued is the one in force. A terminal machine never changes again and stops
    /// the robot.
    pub fn step(&mut self, event: Event<'_>, late_us: i64) {
        let before = self.d.state();
        let (v0, m0, was_done) = (
            self.d.variant(),
            self.d.max_transitions(),
            self.d.is_terminal(),
        );
        let s = self.d.step(event);
        assert!(self.d.is_valid(), "invalid after {event:?}: {:?}", self.d);
        assert_eq!(
            s.changed,
            s.command.is_some(),
            "changed iff a command on {event:?}"
        );
        assert!(
            s.changed || self.d.state() == before,
            "state changed without `changed`"
        );
        if let Some(c) = s.command {
            assert_eq!(
                self.d.command(),
                c,
                "the command issued is the one in force"
            );
        }
        if s.changed {
            assert!(!was_done, "a terminal machine changed on {event:?}");
            self.trace.changes += 1;
            assert!(
                self.d.variant() < v0,
                "variant {v0:?} → {:?} on {event:?}",
                self.d.variant()
            );
            assert!(
                self.d.max_transitions() < m0,
                "bound {m0} → {} on {event:?}",
                self.d.max_transitions()
            );
        } else {
            assert_eq!(
                self.d.variant(),
                v0,
                "variant moved without a change on {event:?}"
            );
            assert_eq!(self.d.max_transitions(), m0);
        }
        assert!(
            self.trace.changes <= self.trace.bound,
            "{} changes > bound {}",
            self.trace.changes,
            self.trace.bound
        );
        assert_eq!(
            self.d.final_deadline(),
            self.deadline,
            "the final deadline moved"
        );
        if self.d.is_terminal() {
            assert_eq!(self.d.command(), Command::Stop, "terminal but not stopped");
            assert_eq!(self.d.max_transitions(), 0);
            if let State::Done {
                outcome: Outcome::AllFound,
                ..
            } = self.d.state()
            {
                assert_eq!(self.d.remaining(), 0, "AllFound with products left");
            }
        }
        // "A `Tick` at `now ≥ T` makes any state terminal."
        let mut probe = self.d.clone();
        let _ = probe.step(Event::Tick {
            now: self.deadline.saturating_add_micros(late_us),
        });
        assert!(
            probe.is_terminal(),
            "not terminal after the final deadline: {probe:?}"
        );
        assert!(probe.is_valid());
        self.note(before);
    }

    fn note(&mut self, before: State) {
        let t = &mut self.trace;
        if !matches!(before, State::Done { .. }) {
            t.live_steps += 1;
        }
        match (before, self.d.state()) {
            (State::SafeStop { .. } | State::LocalizationLost { .. }, after)
                if !matches!(
                    after,
                    State::SafeStop { .. } | State::LocalizationLost { .. } | State::Done { .. }
                ) =>
            {
                t.resumed = true;
            }
            (_, State::SearchAisle { .. }) => t.searched = true,
            (_, State::FinishSearch) => t.finishing = true,
            (_, State::Done { outcome, .. }) => {
                t.ended = true;
                t.outcome = Some(outcome);
            }
            _ => {}
        }
        if self.d.holding_until().is_some() {
            t.held = true;
        }
    }

    /// The last step of every run: a `Tick` at the final deadline ends the mission, and the
    /// changes stayed within the initial bound.
    pub fn finish(&mut self) {
        let now = self.deadline;
        self.step(Event::Tick { now }, 0);
        assert!(self.d.is_terminal(), "not terminal at the final deadline");
        assert!(self.trace.changes <= self.trace.bound);
        self.trace.final_outcome = self.d.outcome();
    }
}

// ----- the exhaustive domain -----

/// Small limits, so the budgets, timeouts and resumes all run out within a few events.
pub const SMALL_LIMITS: [DeliberationLimits; 3] = [
    // n = 1, four search goals, one home goal, no resume.
    DeliberationLimits {
        attempts_per_aisle: 1,
        goal_timeout_us: 5 * S,
        mission_budget_us: 20 * S,
        max_goals: 4,
        home_goals: 1,
        home_timeout_us: 10 * S,
        safe_stop_timeout_us: 3 * S,
        localization_timeout_us: 4 * S,
        retry_later_us: 2 * S,
        max_resumes: 0,
    },
    // n = 2, five search goals, two home goals, one resume.
    DeliberationLimits {
        attempts_per_aisle: 2,
        goal_timeout_us: 3 * S,
        mission_budget_us: 30 * S,
        max_goals: 5,
        home_goals: 2,
        home_timeout_us: 5 * S,
        safe_stop_timeout_us: 2 * S,
        localization_timeout_us: 6 * S,
        retry_later_us: 5 * S,
        max_resumes: 1,
    },
    // Only the first goal: every further goal goes home; one resume.
    DeliberationLimits {
        attempts_per_aisle: 1,
        goal_timeout_us: 4 * S,
        mission_budget_us: 8 * S,
        max_goals: 1,
        home_goals: 2,
        home_timeout_us: 3 * S,
        safe_stop_timeout_us: S,
        localization_timeout_us: S,
        retry_later_us: S,
        max_resumes: 1,
    },
];

/// Aisle detection reports of the exhaustive alphabet: aisle 0 of interest for item 0; aisle
/// 1 of interest for both items with an undefined travel time and aisle 0 cleared; an aisle
/// identifier past `MAX_AISLES` with every interest bit (ignored).
const CANDS_A: [AisleCandidate; 1] = [AisleCandidate {
    aisle: 0,
    interest: 0b01,
    travel_time_s: 2.0,
}];
const CANDS_B: [AisleCandidate; 2] = [
    AisleCandidate {
        aisle: 1,
        interest: 0b11,
        travel_time_s: f32::NAN,
    },
    AisleCandidate {
        aisle: 0,
        interest: 0,
        travel_time_s: 1.0,
    },
];
const CANDS_C: [AisleCandidate; 1] = [AisleCandidate {
    aisle: 40,
    interest: u32::MAX,
    travel_time_s: -1.0,
}];

/// Number of symbols of the exhaustive event alphabet.
pub const ALPHABET: u8 = 17;

/// Symbol `sym < ALPHABET` of the exhaustive alphabet, at the time before it, as the event
/// and the time it carries. Every `Event` variant is in it; `Tick` comes with three time
/// steps (1 s; 4 s, past the short timeouts; 1000 s, past every deadline), the others happen
/// at the current time. `GoalFailed`'s reason does not influence the machine (every reason
/// is read alike), so one reason stands for all.
pub fn event(sym: u8, now: Timestamp) -> (Event<'static>, Timestamp) {
    let at = |dt: i64| now.saturating_add_micros(dt);
    match sym {
        0 => (Event::Tick { now: at(S) }, at(S)),
        1 => (Event::Tick { now: at(4 * S) }, at(4 * S)),
        2 => (Event::Tick { now: at(1000 * S) }, at(1000 * S)),
        3 => (
            Event::Aisles {
                now,
                candidates: &CANDS_A,
            },
            now,
        ),
        4 => (
            Event::Aisles {
                now,
                candidates: &CANDS_B,
            },
            now,
        ),
        5 => (
            Event::Aisles {
                now,
                candidates: &CANDS_C,
            },
            now,
        ),
        6 => (Event::GoalReached { now }, now),
        7 => (
            Event::GoalFailed {
                now,
                reason: FailReason::Blocked,
            },
            now,
        ),
        8 => (Event::ProductFound { now, item: 0 }, now),
        9 => (Event::ProductFound { now, item: 1 }, now),
        10 => (Event::ProductFound { now, item: 40 }, now),
        11 => (Event::NoFrontiers { now }, now),
        12 => (Event::SensorsStale { now }, now),
        13 => (Event::SensorsFresh { now }, now),
        14 => (
            Event::Localization {
                now,
                healthy: false,
            },
            now,
        ),
        15 => (Event::Localization { now, healthy: true }, now),
        _ => (Event::Fault { now }, now),
    }
}

/// Events per sequence of the exhaustive harness.
pub const EXHAUSTIVE_EVENTS: usize = 4;

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 33: the machine's
/// loops over its `MAX_AISLES` = 32 aisles).
///
/// Invariant, from `Deliberation`: "Every step with `changed == true` decreases it strictly in
/// lexicographic order: … Every other step leaves it unchanged. As the tuple is bounded below,
/// at most `Deliberation::max_transitions` changes can follow — a bound that itself decreases
/// by at least one on every change." and "A `Tick` at `now ≥ T` makes any state terminal";
/// with the invariant `Deliberation::is_valid` after every step (all of [`Checked::step`]).
///
/// Domain: the 3 [`SMALL_LIMITS`] × query lengths 1 and 2 × start 0 or `i64::MAX − 10 s`
/// (saturating clocks) × every sequence of up to 4 events from the 17-symbol alphabet of
/// [`event`] — a sequence stops early when the machine is terminal (nothing can change it
/// any more) — then the `Tick` at the final deadline. From every state reached a `Tick` at the
/// final deadline is also probed on a copy.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(33))]
pub fn verify_deliberation_terminates() {
    let limits = any_of(&SMALL_LIMITS);
    let q: u8 = any_in(1..=2);
    let start = any_of(&[Timestamp(0), Timestamp(i64::MAX - 10 * S)]);
    let mut m = Checked::new(limits, q, start);
    let mut now = start;
    for _ in 0..EXHAUSTIVE_EVENTS {
        if m.d.is_terminal() {
            break;
        }
        let (e, t) = event(any_in(0..ALPHABET), now);
        now = t;
        m.step(e, 0);
    }
    let within = m.trace;
    m.finish();
    let trace = m.trace;
    let ended = |o: Outcome| within.ended && within.outcome == Some(o);
    cover!(ended(Outcome::AllFound), "all found within the events");
    cover!(
        ended(Outcome::BudgetExhausted),
        "budget exhausted within the events"
    );
    cover!(
        trace.final_outcome == Some(Outcome::AttemptsExhausted),
        "attempts exhausted"
    );
    cover!(
        ended(Outcome::NoFrontiers),
        "no frontiers, home reached within the events"
    );
    cover!(
        ended(Outcome::SafeStopped),
        "safe stopped within the events"
    );
    cover!(
        ended(Outcome::LocalizationFailed),
        "localization failed within the events"
    );
    cover!(ended(Outcome::Fault), "fault");
    cover!(trace.resumed, "resumed from a safety state");
    cover!(trace.searched, "an aisle searched");
    cover!(trace.held, "held for a deferred aisle");
}

/// The alphabet of the deep harness: the symbols of [`event`] that drive a search (the 4 s
/// `Tick`, aisle 0 reported, goal reached and failed, item 0 found, no frontiers) and the
/// safety events (stale, fresh, localization lost and back).
pub const DEEP_ALPHABET: [u8; 10] = [1, 3, 6, 7, 8, 11, 12, 13, 14, 15];

/// Events per sequence of the deep harness.
pub const DEEP_EVENTS: usize = 6;

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 33).
///
/// Invariant: as [`verify_deliberation_terminates`] (all of [`Checked::step`]).
///
/// Domain: the limits with resumes and `n = 2` (`SMALL_LIMITS[1]`), one query item, start 0,
/// every sequence of up to 6 events from [`DEEP_ALPHABET`] (stopping early when terminal),
/// then the `Tick` at the final deadline.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(33))]
pub fn verify_deliberation_terminates_deep() {
    let mut m = Checked::new(SMALL_LIMITS[1], 1, Timestamp(0));
    let mut now = Timestamp(0);
    for _ in 0..DEEP_EVENTS {
        if m.d.is_terminal() {
            break;
        }
        let (e, t) = event(any_of(&DEEP_ALPHABET), now);
        now = t;
        m.step(e, 0);
    }
    let within = m.trace;
    m.finish();
    let trace = m.trace;
    cover!(
        trace.searched && trace.resumed,
        "an aisle searched and a resume"
    );
    cover!(within.changes >= 6, "a change on every event");
    cover!(
        within.ended && within.outcome == Some(Outcome::AttemptsExhausted),
        "attempts exhausted after two passes, home reached"
    );
}

// ----- the sampled domain -----

/// Random valid limits: budgets from tiny to the defaults' size.
fn sampled_limits() -> DeliberationLimits {
    let dur = |max_s: i64| any_in(1..=max_s * S);
    DeliberationLimits {
        attempts_per_aisle: any_in(1..=3),
        goal_timeout_us: dur(200),
        mission_budget_us: dur(3000),
        max_goals: any_in(1..=60),
        home_goals: any_in(1..=4),
        home_timeout_us: dur(400),
        safe_stop_timeout_us: dur(20),
        localization_timeout_us: dur(60),
        retry_later_us: dur(120),
        max_resumes: any_in(0..=6),
    }
}

/// Most candidates in one sampled aisle report.
const MAX_CANDIDATES: usize = 4;

/// Events per sampled stream.
pub const SAMPLED_EVENTS: usize = if cfg!(kani) { 3 } else { 300 };

/// **Sampled** (a test, not a proof); Kani: three symbolic events (unwind 33).
///
/// Invariant, from `Deliberation`: "Every step with `changed == true` decreases it strictly in
/// lexicographic order … at most `Deliberation::max_transitions` changes can follow" and "A
/// `Tick` at `now ≥ T` makes any state terminal", with `is_valid` after every step (all of
/// [`Checked::step`]).
///
/// Domain: the default limits (half of the streams) or random valid ones; query lengths
/// 1–32; starts from −10⁹ to 10¹² µs; streams of 300 events of every kind (aisle reports of up
/// to 4 candidates with identifiers up to 40, any interest, travel times NaN, negative or ∞
/// included; product items up to 40; any failure reason), each after 0–2 s, 0–60 s or
/// 0–600 s; the probe `Tick` up to 1000 s past the final deadline.
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(33))]
pub fn verify_deliberation_sampled() {
    let limits = if any() {
        DeliberationLimits::default()
    } else {
        sampled_limits()
    };
    let q: u8 = if any() { any_in(1..=4) } else { any_in(1..=32) };
    let start = Timestamp(any_in(-1_000_000_000i64..=1_000_000_000_000));
    let mut m = Checked::new(limits, q, start);
    let mut now = start;
    let calm: bool = any();
    let mut cands = [AisleCandidate {
        aisle: 0,
        interest: 0,
        travel_time_s: 0.0,
    }; MAX_CANDIDATES];
    for _ in 0..SAMPLED_EVENTS {
        let dt = match any_in(0u8..=if calm { 29 } else { 9 }) {
            0..=5 | 10.. => any_in(0..=2 * S),
            6..=8 => any_in(0..=60 * S),
            _ => any_in(0..=600 * S),
        };
        now = now.saturating_add_micros(dt);
        // Calm streams have no faults and few safety events, so they run long.
        let kind: u8 = if calm { any_in(0..=89) } else { any_in(0..=99) };
        let n_cands: usize = any_in(0..=MAX_CANDIDATES);
        let e = match kind {
            0..=29 => Event::Tick { now },
            30..=44 => {
                for c in cands.iter_mut().take(n_cands) {
                    *c = AisleCandidate {
                        aisle: if any_in(0u8..=6) == 0 {
                            any_in(0..=40)
                        } else {
                            any_in(0..=4)
                        },
                        interest: if any_in(0u8..=4) == 0 {
                            any()
                        } else {
                            any_in(0..=15)
                        },
                        travel_time_s: if any_in(0u8..=7) == 0 {
                            any()
                        } else {
                            any_f32_in(0.0, 100.0)
                        },
                    };
                }
                Event::Aisles {
                    now,
                    candidates: &cands[..n_cands],
                }
            }
            45..=64 => Event::GoalReached { now },
            65..=74 => Event::GoalFailed {
                now,
                reason: any_of(&[FailReason::Blocked, FailReason::NoPath, FailReason::Timeout]),
            },
            75..=86 => Event::ProductFound {
                now,
                item: any_in(0..=40),
            },
            87..=89 => Event::NoFrontiers { now },
            90..=91 => Event::SensorsStale { now },
            92..=95 => Event::SensorsFresh { now },
            96..=98 => Event::Localization {
                now,
                healthy: any(),
            },
            _ => Event::Fault { now },
        };
        m.step(e, any_in(0..=1000 * S));
        if m.d.is_terminal() && any_in(0u8..=3) == 0 {
            // Keep feeding a terminal machine sometimes: it must stay put.
            break;
        }
    }
    let within = m.trace;
    m.finish();
    let trace = m.trace;
    cover!(
        within.ended && within.outcome == Some(Outcome::AllFound),
        "all found"
    );
    cover!(trace.searched && trace.resumed, "searched and resumed");
    cover!(trace.changes >= 20, "long runs of changes");
    cover!(
        trace.live_steps >= 200,
        "a stream of 200 events before the end"
    );
}

#[cfg(all(test, not(kani)))]
mod tests {
    use super::*;
    use crate::shim::driver;

    /// The alphabet has every `Event` variant.
    #[test]
    fn alphabet_has_every_event_kind() {
        let mut kinds = [false; 10];
        for sym in 0..ALPHABET {
            let k = match event(sym, Timestamp(0)).0 {
                Event::Tick { .. } => 0,
                Event::Aisles { .. } => 1,
                Event::GoalReached { .. } => 2,
                Event::GoalFailed { .. } => 3,
                Event::ProductFound { .. } => 4,
                Event::NoFrontiers { .. } => 5,
                Event::SensorsStale { .. } => 6,
                Event::SensorsFresh { .. } => 7,
                Event::Localization { .. } => 8,
                Event::Fault { .. } => 9,
            };
            kinds[k] = true;
        }
        assert!(kinds.iter().all(|k| *k));
    }

    #[test]
    fn verify_deliberation_terminates() {
        driver::exhaustive(
            "verify_deliberation_terminates",
            10,
            super::verify_deliberation_terminates,
        );
    }

    #[test]
    fn verify_deliberation_terminates_deep() {
        driver::exhaustive(
            "verify_deliberation_terminates_deep",
            3,
            super::verify_deliberation_terminates_deep,
        );
    }

    #[test]
    fn verify_deliberation_sampled() {
        driver::sampled(
            "verify_deliberation_sampled",
            50_000,
            4,
            super::verify_deliberation_sampled,
        );
    }
}
