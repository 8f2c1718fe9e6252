//! Action Deliberation (§3.6): the finite state machine of Figure 3 — Explore, Aisle Found,
//! Search Aisle, Finish Search — with the safety states a robot needs around it (Safe Stop,
//! Localization Lost) and the budgets that make it end.
//!
//! The mission runs [`Deliberation::step`] every control tick, feeds it [`Event`]s and executes
//! the [`Command`] a step returns; it keeps executing the last command until another one comes
//! ([`Deliberation::command`] always tells which one is in force). The machine owns the search's
//! logic: which aisle to search, how often, when to give up, when to go home.
//!
//! The paper's search (§3.6.1–3.6.4): `Q_cp = Q` tracks the unfound products. In Explore the
//! robot follows frontiers until an aisle "of interest" (its context matches a product of
//! `Q_cp`, Eq. 1 with Levenshtein distance < 2) is found; in Aisle Found it drives to the
//! aisle's entrance; in Search Aisle it drives through the aisle, `Q_cp ← Q_cp \ p_gr` and
//! `P_gr ← P_gr \ p_gr` as products are seen, until `|P_gr| = 0` or the aisle has been searched
//! `n` times; then Explore again if `|Q_cp| > 0`, else Finish Search, which returns home. The
//! search ends when all products are found, no frontiers remain, or the attempts are used up.
//!
//! Termination is the point of this module: see [`Deliberation`] for the variant.

use crate::time::Timestamp;

/// Largest shopping list: the query is a bitmask `u32`, item `k` is bit `k`.
pub const MAX_QUERY_ITEMS: usize = 32;
/// Aisle identifiers are `0..MAX_AISLES`; candidates with larger identifiers are ignored.
pub const MAX_AISLES: usize = 32;
/// Largest value of any duration in [`DeliberationLimits`]: 7 days, so deadlines never
/// saturate for any realistic clock.
pub const MAX_DURATION_US: i64 = 7 * 24 * 3600 * 1_000_000;
/// Largest `max_goals` (so [`Deliberation::max_transitions`] cannot saturate).
pub const MAX_GOALS_LIMIT: u32 = 1_000_000;

const SECOND: i64 = 1_000_000;

/// The budgets of one mission.
///
/// Invariant: `attempts_per_aisle ≥ 1`, `home_goals ≥ 1`, `1 ≤ max_goals ≤ MAX_GOALS_LIMIT`,
/// every duration in `1..=MAX_DURATION_US`. Checked by [`DeliberationLimits::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DeliberationLimits {
    /// The paper's `n`: how many times an aisle is searched (driven through) at most.
    pub attempts_per_aisle: u8,
    /// Every navigation goal must be reached within this (µs); otherwise it counts as failed
    /// with [`FailReason::Timeout`].
    pub goal_timeout_us: i64,
    /// Time from the start after which the search stops and the robot goes home (µs).
    pub mission_budget_us: i64,
    /// Goals issued while searching (Explore, Aisle Found, Search Aisle): navigation goals and
    /// holds. When none are left the robot goes home ([`Outcome::BudgetExhausted`]).
    pub max_goals: u32,
    /// Finish Search's own reserve: how many `GoHome` goals may be issued (the first, and
    /// retries after failures), independent of `max_goals`.
    pub home_goals: u8,
    /// Time to get home once Finish Search begins (µs); never later than
    /// `start + mission_budget_us + home_timeout_us`.
    pub home_timeout_us: i64,
    /// Sensors stale for longer than this end the mission in Safe Stop (µs).
    pub safe_stop_timeout_us: i64,
    /// Localization lost for longer than this ends the mission (µs).
    pub localization_timeout_us: i64,
    /// A blocked aisle is deferred this long before it may be chosen again (µs).
    pub retry_later_us: i64,
    /// How many times Safe Stop or Localization Lost may resume the mission.
    pub max_resumes: u16,
}

impl Default for DeliberationLimits {
    /// `n = 2`; 120 s per goal; 1800 s of search; 400 goals; 3 goals and 300 s to get home;
    /// 5 s of stale sensors; 30 s of lost localization; 60 s before a blocked aisle is retried;
    /// 50 resumes.
    fn default() -> Self {
        DeliberationLimits {
            attempts_per_aisle: 2,
            goal_timeout_us: 120 * SECOND,
            mission_budget_us: 1800 * SECOND,
            max_goals: 400,
            home_goals: 3,
            home_timeout_us: 300 * SECOND,
            safe_stop_timeout_us: 5 * SECOND,
            localization_timeout_us: 30 * SECOND,
            retry_later_us: 60 * SECOND,
            max_resumes: 50,
        }
    }
}

impl DeliberationLimits {
    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let d = |v: i64| (1..=MAX_DURATION_US).contains(&v);
        self.attempts_per_aisle >= 1
            && self.home_goals >= 1
            && (1..=MAX_GOALS_LIMIT).contains(&self.max_goals)
            && d(self.goal_timeout_us)
            && d(self.mission_budget_us)
            && d(self.home_timeout_us)
            && d(self.safe_stop_timeout_us)
            && d(self.localization_timeout_us)
            && d(self.retry_later_us)
    }
}

/// How the mission ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Every product of the query was found.
    AllFound,
    /// Exploration ran out of reachable frontiers and no remaining product was ever matched
    /// to an aisle.
    NoFrontiers,
    /// No frontiers remain, and products remain whose aisles were all searched `n` times.
    AttemptsExhausted,
    /// The mission time or the goal budget ran out.
    BudgetExhausted,
    /// Sensors stayed stale past the Safe-Stop timeout (or no resume was left).
    SafeStopped,
    /// Localization stayed lost past its timeout (or no resume was left).
    LocalizationFailed,
    /// The mission reported a fault.
    Fault,
}

/// A state the robot acts in (the ones Safe Stop and Localization Lost resume).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActiveState {
    /// Following frontiers (or holding still until a deferred aisle may be retried).
    Explore,
    /// Driving to the entrance of `aisle`.
    AisleFound {
        /// The aisle.
        aisle: u8,
    },
    /// Driving through `aisle` to its far end.
    SearchAisle {
        /// The aisle.
        aisle: u8,
    },
    /// Returning home.
    FinishSearch,
}

/// The machine's state (Figure 3, plus the safety states).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Following frontiers (or holding still until a deferred aisle may be retried).
    Explore,
    /// Driving to the entrance of `aisle`.
    AisleFound {
        /// The aisle.
        aisle: u8,
    },
    /// Driving through `aisle` to its far end, looking for products.
    SearchAisle {
        /// The aisle.
        aisle: u8,
    },
    /// Returning home.
    FinishSearch,
    /// Stopped because the sensors are stale; `resume` is continued when they are fresh.
    SafeStop {
        /// The state to continue.
        resume: ActiveState,
        /// When the stop began.
        since: Timestamp,
    },
    /// Turning in place to re-acquire localization; `resume` is continued when it is healthy.
    LocalizationLost {
        /// The state to continue.
        resume: ActiveState,
        /// When localization was lost.
        since: Timestamp,
    },
    /// Terminal.
    Done {
        /// How the mission ended.
        outcome: Outcome,
        /// True when the last `GoHome` goal was reached.
        returned_home: bool,
    },
}

impl From<ActiveState> for State {
    fn from(a: ActiveState) -> State {
        match a {
            ActiveState::Explore => State::Explore,
            ActiveState::AisleFound { aisle } => State::AisleFound { aisle },
            ActiveState::SearchAisle { aisle } => State::SearchAisle { aisle },
            ActiveState::FinishSearch => State::FinishSearch,
        }
    }
}

/// What the mission is told to do. Issued only when a new goal begins; the mission keeps
/// executing the last command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Pick the frontier goal of least travel time (Frontier Detection) and drive there.
    ExploreFrontier,
    /// Drive to the entrance of `aisle`.
    GoToAisleEntrance {
        /// The aisle.
        aisle: u8,
    },
    /// Drive through `aisle` from the entrance the robot is at to the opposite one.
    TraverseAisle {
        /// The aisle.
        aisle: u8,
    },
    /// Drive to the home location.
    GoHome,
    /// Stand still and wait.
    Hold,
    /// Stop (safe stop; also the final command of every mission).
    Stop,
    /// Turn slowly in place to re-acquire localization.
    RecoverLocalization,
}

/// Why a navigation goal failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FailReason {
    /// The way is blocked (e.g. by people) even after re-planning around.
    Blocked,
    /// The planner finds no path.
    NoPath,
    /// The goal took too long (the mission's own timeout; the machine has one too).
    Timeout,
}

/// One aisle as Aisle Detection (§3.5) and the product function (Eq. 1) see it now.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AisleCandidate {
    /// The aisle's identifier, `< MAX_AISLES`.
    pub aisle: u8,
    /// The query items its context matches (bit `k` = item `k`; bits past the query are
    /// ignored).
    pub interest: u32,
    /// Estimated travel time to its entrance (s); non-finite or negative sorts last.
    pub travel_time_s: f32,
}

/// What happened. Every event carries the time it happened; time never runs backwards inside
/// the machine (an earlier `now` is read as the latest time seen).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event<'a> {
    /// Every control tick: checks the deadlines and timeouts.
    Tick {
        /// Time.
        now: Timestamp,
    },
    /// The current aisles of interest (sent every time aisle detection runs). Each candidate
    /// overwrites what the machine knows of that aisle; aisles not listed keep their last
    /// values (send `interest: 0` to clear one).
    Aisles {
        /// Time.
        now: Timestamp,
        /// The candidates.
        candidates: &'a [AisleCandidate],
    },
    /// The goal of the last command was reached.
    GoalReached {
        /// Time.
        now: Timestamp,
    },
    /// The goal of the last command failed.
    GoalFailed {
        /// Time.
        now: Timestamp,
        /// Why.
        reason: FailReason,
    },
    /// A tag satisfying query item `item` was seen.
    ProductFound {
        /// Time.
        now: Timestamp,
        /// The query item, `< query_len`.
        item: u8,
    },
    /// Frontier Detection found no reachable frontier.
    NoFrontiers {
        /// Time.
        now: Timestamp,
    },
    /// The sensors' data is stale.
    SensorsStale {
        /// Time.
        now: Timestamp,
    },
    /// The sensors' data is fresh again.
    SensorsFresh {
        /// Time.
        now: Timestamp,
    },
    /// The filter's health (`N_eff`, match score).
    Localization {
        /// Time.
        now: Timestamp,
        /// True when localization is trustworthy.
        healthy: bool,
    },
    /// Something the mission cannot recover from.
    Fault {
        /// Time.
        now: Timestamp,
    },
}

impl Event<'_> {
    /// The time the event carries.
    #[must_use]
    pub fn now(&self) -> Timestamp {
        match *self {
            Event::Tick { now }
            | Event::Aisles { now, .. }
            | Event::GoalReached { now }
            | Event::GoalFailed { now, .. }
            | Event::ProductFound { now, .. }
            | Event::NoFrontiers { now }
            | Event::SensorsStale { now }
            | Event::SensorsFresh { now }
            | Event::Localization { now, .. }
            | Event::Fault { now } => now,
        }
    }
}

/// What a step did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[must_use]
pub struct Step {
    /// The new command, when a new goal (or stop) begins; `None`: keep executing the last one.
    pub command: Option<Command>,
    /// True when the state changed or a command was issued (exactly when `command` is
    /// `Some`). Updates of data alone (`Q_cp`, an aisle's interest) are not changes.
    pub changed: bool,
}

/// Why a machine cannot be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeliberationError {
    /// The limits' invariant does not hold.
    BadLimits,
    /// `query_len` is not in `1..=MAX_QUERY_ITEMS`.
    BadQueryLen,
}

/// The Action Deliberation state machine.
///
/// **Invariant** ([`Deliberation::is_valid`]): the limits are valid; `Q_cp` ⊆ the query mask
/// and every stored interest ⊆ the query mask; `attempts[a] ≤ n` for every aisle; counters
/// within their budgets (search goals ≤ `max_goals`, home goals ≤ `home_goals`, resumes ≤
/// `max_resumes`); no home goal before Finish Search and at least one in it; an aisle being
/// searched has been attempted; an active aisle state has `P_gr = interest ∩ Q_cp ≠ ∅`; an
/// active search state has `Q_cp ≠ ∅`; for the search outcomes (`AllFound`, `NoFrontiers`,
/// `AttemptsExhausted`, `BudgetExhausted`), `AllFound ⇔ Q_cp = ∅`; no goal is timed and nothing
/// is held when terminal.
///
/// **Termination.** The variant ([`Deliberation::variant`]) is the tuple
/// `(phase, resumes_left, goals_left, mode)`, where `phase` is 2 while searching (Explore,
/// Aisle Found, Search Aisle, or a safety state resuming one), 1 while finishing (Finish
/// Search, or a safety state resuming it) and 0 when done; `goals_left` is what is left of
/// `max_goals` while searching and of `home_goals` while finishing; `mode` is 2 when acting,
/// 1 in Localization Lost and 0 in Safe Stop. Every step with `changed == true` decreases it
/// strictly in lexicographic order: a new goal or hold spends one of `goals_left`; entering a
/// safety state lowers `mode`; resuming spends one of `resumes_left`; going home and ending
/// lower `phase`. Every other step leaves it unchanged. As the tuple is bounded below, at most
/// [`Deliberation::max_transitions`] changes can follow — a bound that itself decreases by at
/// least one on every change.
///
/// With time: let `T = start + mission_budget + home_timeout + max(safe_stop_timeout,
/// localization_timeout)` ([`Deliberation::final_deadline`]). A `Tick` at `now ≥ T` makes any
/// state terminal: while searching, the budget sends the robot home with a home deadline of at
/// most `start + mission_budget + home_timeout ≤ now`, which ends it; a safety state ends at
/// `min(since + its timeout, T)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Deliberation {
    limits: DeliberationLimits,
    query_len: u8,
    query_mask: u32,
    remaining: u32,
    state: State,
    command: Command,
    start: Timestamp,
    now: Timestamp,
    attempts: [u8; MAX_AISLES],
    interest: [u32; MAX_AISLES],
    travel_s: [f32; MAX_AISLES],
    deferred_until: [Timestamp; MAX_AISLES],
    search_goals: u32,
    home_goals: u8,
    resumes: u16,
    /// When the navigation goal in flight was issued; `None` when none is (hold, safety
    /// states, done).
    goal_since: Option<Timestamp>,
    /// Explore is holding still until this time (a deferred aisle may then be retried).
    hold_until: Option<Timestamp>,
    /// The outcome Finish Search will end with.
    finish_outcome: Outcome,
    home_deadline: Timestamp,
}

fn query_mask(len: u8) -> u32 {
    1u32.checked_shl(u32::from(len))
        .map_or(u32::MAX, |b| b.wrapping_sub(1))
}

/// Non-finite or negative travel times sort last.
fn travel_key(t: f32) -> f32 {
    if t.is_finite() && t >= 0.0 {
        t
    } else {
        f32::INFINITY
    }
}

impl Deliberation {
    /// A machine for a query of `query_len` items (`Q_cp` = all of them), started at `start`
    /// in Explore with [`Command::ExploreFrontier`] as its first goal ("Begin Exploration").
    ///
    /// # Errors
    /// [`DeliberationError`] for invalid limits or a query length outside `1..=32`.
    pub fn new(
        limits: DeliberationLimits,
        query_len: u8,
        start: Timestamp,
    ) -> Result<Self, DeliberationError> {
        if !limits.is_valid() {
            return Err(DeliberationError::BadLimits);
        }
        if query_len == 0 || usize::from(query_len) > MAX_QUERY_ITEMS {
            return Err(DeliberationError::BadQueryLen);
        }
        let mask = query_mask(query_len);
        let mut d = Deliberation {
            limits,
            query_len,
            query_mask: mask,
            remaining: mask,
            state: State::Explore,
            command: Command::Hold,
            start,
            now: start,
            attempts: [0; MAX_AISLES],
            interest: [0; MAX_AISLES],
            travel_s: [f32::INFINITY; MAX_AISLES],
            deferred_until: [Timestamp(i64::MIN); MAX_AISLES],
            search_goals: 0,
            home_goals: 0,
            resumes: 0,
            goal_since: None,
            hold_until: None,
            finish_outcome: Outcome::AllFound,
            home_deadline: Timestamp(i64::MAX),
        };
        // max_goals ≥ 1: this issues ExploreFrontier.
        d.issue_search(Command::ExploreFrontier);
        Ok(d)
    }

    // ----- accessors -----

    /// The current state.
    #[must_use]
    pub fn state(&self) -> State {
        self.state
    }

    /// The command in force (the last one issued).
    #[must_use]
    pub fn command(&self) -> Command {
        self.command
    }

    /// True in [`State::Done`].
    #[must_use]
    pub fn is_terminal(&self) -> bool {
        matches!(self.state, State::Done { .. })
    }

    /// The outcome, once terminal.
    #[must_use]
    pub fn outcome(&self) -> Option<Outcome> {
        match self.state {
            State::Done { outcome, .. } => Some(outcome),
            _ => None,
        }
    }

    /// `Q_cp`: the query items not found yet (bit `k` = item `k`).
    #[must_use]
    pub fn remaining(&self) -> u32 {
        self.remaining
    }

    /// The query items (bit `k` = item `k`).
    #[must_use]
    pub fn query_mask(&self) -> u32 {
        self.query_mask
    }

    /// How many times `aisle` has been searched (0 for an unknown identifier).
    #[must_use]
    pub fn attempts(&self, aisle: u8) -> u8 {
        self.attempts.get(usize::from(aisle)).copied().unwrap_or(0)
    }

    /// The time until which `aisle` is deferred (in the past when it is not).
    #[must_use]
    pub fn deferred_until(&self, aisle: u8) -> Option<Timestamp> {
        self.deferred_until.get(usize::from(aisle)).copied()
    }

    /// Goals issued: navigation goals and holds while searching, plus `GoHome` goals.
    /// Re-issuing the current goal on a resume is not a new goal (it is counted in
    /// [`Deliberation::resumes_used`]).
    #[must_use]
    pub fn goals_issued(&self) -> u32 {
        self.search_goals.saturating_add(u32::from(self.home_goals))
    }

    /// Resumes used out of `max_resumes`.
    #[must_use]
    pub fn resumes_used(&self) -> u16 {
        self.resumes
    }

    /// The limits.
    #[must_use]
    pub fn limits(&self) -> &DeliberationLimits {
        &self.limits
    }

    /// The latest time seen.
    #[must_use]
    pub fn now(&self) -> Timestamp {
        self.now
    }

    /// While Explore holds still: until when.
    #[must_use]
    pub fn holding_until(&self) -> Option<Timestamp> {
        self.hold_until
    }

    /// `T = start + mission_budget + home_timeout + max(safe_stop_timeout,
    /// localization_timeout)`: a `Tick` at or after it is terminal.
    #[must_use]
    pub fn final_deadline(&self) -> Timestamp {
        let l = &self.limits;
        self.home_cap()
            .saturating_add_micros(l.safe_stop_timeout_us.max(l.localization_timeout_us))
    }

    /// True when the type's invariant holds (see [`Deliberation`]).
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let l = &self.limits;
        let n = l.attempts_per_aisle;
        let active = self.active();
        let phase = self.phase();
        let aisle_ok = |a: u8| usize::from(a) < MAX_AISLES;
        let structural = l.is_valid()
            && (1..=MAX_QUERY_ITEMS).contains(&usize::from(self.query_len))
            && self.query_mask == query_mask(self.query_len)
            && self.remaining & !self.query_mask == 0
            && self.interest.iter().all(|i| i & !self.query_mask == 0)
            && self.attempts.iter().all(|&a| a <= n)
            && self.search_goals <= l.max_goals
            && self.home_goals <= l.home_goals
            && self.resumes <= l.max_resumes
            && self.now >= self.start;
        let phase_ok = match phase {
            2 => self.home_goals == 0,
            1 => self.home_goals >= 1,
            _ => true,
        };
        let aisle_states = match self.resume_target() {
            Some(ActiveState::AisleFound { aisle }) => {
                aisle_ok(aisle) && (!active || self.p_gr(aisle) != 0)
            }
            Some(ActiveState::SearchAisle { aisle }) => {
                aisle_ok(aisle) && self.attempts(aisle) >= 1 && (!active || self.p_gr(aisle) != 0)
            }
            _ => true,
        };
        let searching_ok = !(active && phase == 2) || self.remaining != 0;
        let outcome_ok = match self.search_outcome() {
            Some(o) => (o == Outcome::AllFound) == (self.remaining == 0),
            None => true,
        };
        let hold_ok =
            self.hold_until.is_none() || matches!(self.resume_target(), Some(ActiveState::Explore));
        let goal_ok = match self.goal_since {
            Some(t) => active && self.hold_until.is_none() && t <= self.now,
            None => true,
        };
        let done_ok = !self.is_terminal()
            || (self.goal_since.is_none()
                && self.hold_until.is_none()
                && self.command == Command::Stop);
        structural
            && phase_ok
            && aisle_states
            && searching_ok
            && outcome_ok
            && hold_ok
            && goal_ok
            && done_ok
    }

    /// The termination variant `(phase, resumes_left, goals_left, mode)`; see [`Deliberation`].
    /// Every step with `changed == true` decreases it strictly (lexicographic order).
    #[must_use]
    pub fn variant(&self) -> (u32, u32, u32, u32) {
        let l = &self.limits;
        let phase = self.phase();
        let resumes_left = u32::from(l.max_resumes.saturating_sub(self.resumes));
        let goals_left = match phase {
            2 => l.max_goals.saturating_sub(self.search_goals),
            1 => u32::from(l.home_goals.saturating_sub(self.home_goals)),
            _ => 0,
        };
        let resumes_left = if phase == 0 { 0 } else { resumes_left };
        (phase, resumes_left, goals_left, self.mode())
    }

    /// A bound on the number of changes (steps with `changed == true`) from now on:
    /// `goals_left + home_goals + 3·resumes_left + mode + 2` while searching,
    /// `goals_left + 3·resumes_left + mode + 1` while finishing, 0 when done. Every change
    /// decreases it by at least one.
    #[must_use]
    pub fn max_transitions(&self) -> u32 {
        let (phase, r, g, m) = self.variant();
        // g ≤ MAX_GOALS_LIMIT, r ≤ u16::MAX, m ≤ 2: no saturation happens.
        let base = g.saturating_add(r.saturating_mul(3)).saturating_add(m);
        match phase {
            2 => base
                .saturating_add(u32::from(self.limits.home_goals))
                .saturating_add(2),
            1 => base.saturating_add(1),
            _ => 0,
        }
    }

    // ----- the step -----

    /// Feeds one event to the machine. See the module and [`Event`] docs for what each does.
    pub fn step(&mut self, event: Event<'_>) -> Step {
        let before = self.state;
        let mut issued = None;
        if !self.is_terminal() {
            self.now = self.now.max(event.now());
            issued = self.handle(event);
        }
        Step {
            command: issued,
            changed: issued.is_some() || self.state != before,
        }
    }

    fn handle(&mut self, event: Event<'_>) -> Option<Command> {
        match event {
            Event::Fault { .. } => Some(self.done(Outcome::Fault, false)),
            Event::Tick { .. } => self.on_tick(),
            Event::Aisles { candidates, .. } => self.on_aisles(candidates),
            Event::GoalReached { .. } => self.on_goal_reached(),
            Event::GoalFailed { .. } => self.on_goal_failed(),
            Event::ProductFound { item, .. } => self.on_product(item),
            Event::NoFrontiers { .. } => self.on_no_frontiers(),
            Event::SensorsStale { .. } => match self.state {
                State::SafeStop { .. } | State::Done { .. } => None,
                _ => Some(self.halt(false)),
            },
            Event::SensorsFresh { .. } => match self.state {
                State::SafeStop { resume, .. } => Some(self.resume(resume, Outcome::SafeStopped)),
                _ => None,
            },
            Event::Localization { healthy, .. } => match (self.state, healthy) {
                (State::LocalizationLost { resume, .. }, true) => {
                    Some(self.resume(resume, Outcome::LocalizationFailed))
                }
                (
                    State::Explore
                    | State::AisleFound { .. }
                    | State::SearchAisle { .. }
                    | State::FinishSearch,
                    false,
                ) => Some(self.halt(true)),
                _ => None,
            },
        }
    }

    fn on_tick(&mut self) -> Option<Command> {
        let now = self.now;
        match self.state {
            State::SafeStop { since, .. } => {
                let end = since
                    .saturating_add_micros(self.limits.safe_stop_timeout_us)
                    .min(self.final_deadline());
                (now >= end).then(|| self.done(Outcome::SafeStopped, false))
            }
            State::LocalizationLost { since, .. } => {
                let end = since
                    .saturating_add_micros(self.limits.localization_timeout_us)
                    .min(self.final_deadline());
                (now >= end).then(|| self.done(Outcome::LocalizationFailed, false))
            }
            State::Done { .. } => None,
            State::FinishSearch => {
                if now >= self.home_deadline {
                    Some(self.done(self.finish_outcome, false))
                } else if self.goal_timed_out() {
                    Some(self.home_failed())
                } else {
                    None
                }
            }
            State::Explore | State::AisleFound { .. } | State::SearchAisle { .. } => {
                let budget_end = self
                    .start
                    .saturating_add_micros(self.limits.mission_budget_us);
                if now >= budget_end {
                    Some(self.finish(Outcome::BudgetExhausted))
                } else if self.goal_timed_out() {
                    self.on_goal_failed()
                } else if self.hold_until.is_some_and(|t| now >= t) {
                    self.hold_until = None;
                    Some(self.explore())
                } else {
                    None
                }
            }
        }
    }

    fn on_aisles(&mut self, candidates: &[AisleCandidate]) -> Option<Command> {
        // Bound: the candidates slice.
        for c in candidates {
            let a = usize::from(c.aisle);
            if let (Some(i), Some(t)) = (self.interest.get_mut(a), self.travel_s.get_mut(a)) {
                *i = c.interest & self.query_mask;
                *t = travel_key(c.travel_time_s);
            }
        }
        match self.state {
            // In Explore (moving or holding) an available aisle of interest is taken at once.
            State::Explore => self.pick_aisle().map(|a| self.go_to_aisle(a)),
            // "P_gr and the map are updated as new observations become available."
            State::AisleFound { aisle } | State::SearchAisle { aisle } => {
                (self.p_gr(aisle) == 0).then(|| self.explore())
            }
            _ => None,
        }
    }

    fn on_goal_reached(&mut self) -> Option<Command> {
        // Nothing in flight (holding, stopped, or a stale report): ignored.
        self.goal_since?;
        let n = self.limits.attempts_per_aisle;
        match self.state {
            State::Explore => Some(self.explore()),
            State::AisleFound { aisle } => {
                if self.attempts(aisle) < n {
                    self.state = State::SearchAisle { aisle };
                    self.count_attempt(aisle);
                    Some(self.issue_search(Command::TraverseAisle { aisle }))
                } else {
                    Some(self.explore())
                }
            }
            // At the far end with P_gr ≠ ∅ (an empty P_gr has already left the aisle).
            State::SearchAisle { aisle } => {
                if self.attempts(aisle) < n {
                    self.count_attempt(aisle);
                    Some(self.issue_search(Command::TraverseAisle { aisle }))
                } else {
                    Some(self.explore())
                }
            }
            State::FinishSearch => Some(self.done(self.finish_outcome, true)),
            _ => None,
        }
    }

    fn on_goal_failed(&mut self) -> Option<Command> {
        self.goal_since?;
        match self.state {
            // The mission blacklists the frontier; another is tried.
            State::Explore => Some(self.explore()),
            // "Try the adjacent aisle, retry later."
            State::AisleFound { aisle } | State::SearchAisle { aisle } => {
                if let Some(d) = self.deferred_until.get_mut(usize::from(aisle)) {
                    *d = self.now.saturating_add_micros(self.limits.retry_later_us);
                }
                Some(self.explore())
            }
            State::FinishSearch => Some(self.home_failed()),
            _ => None,
        }
    }

    fn on_product(&mut self, item: u8) -> Option<Command> {
        // An item past bit 31 is no query item: ignored.
        let bit = 1u32.checked_shl(u32::from(item))?;
        if self.remaining & bit == 0 {
            return None;
        }
        // Q_cp ← Q_cp \ p_gr (and so P_gr ← P_gr \ p_gr).
        self.remaining &= !bit;
        if self.phase() == 1 && self.remaining == 0 {
            // Found on the way home: the search did find everything after all.
            self.finish_outcome = Outcome::AllFound;
        }
        match self.state {
            State::Explore | State::AisleFound { .. } | State::SearchAisle { .. }
                if self.remaining == 0 =>
            {
                Some(self.finish(Outcome::AllFound))
            }
            State::AisleFound { aisle } | State::SearchAisle { aisle } => {
                (self.p_gr(aisle) == 0).then(|| self.explore())
            }
            // Finish Search goes on home; safety states look at Q_cp when they resume.
            _ => None,
        }
    }

    fn on_no_frontiers(&mut self) -> Option<Command> {
        if self.state != State::Explore || self.hold_until.is_some() {
            return None;
        }
        if let Some(a) = self.pick_aisle() {
            return Some(self.go_to_aisle(a));
        }
        let now = self.now;
        let n = self.limits.attempts_per_aisle;
        let mut wait: Option<Timestamp> = None;
        let mut matched = false;
        // Bound: MAX_AISLES aisles.
        for a in 0..MAX_AISLES {
            let (Some(&i), Some(&att), Some(&d)) = (
                self.interest.get(a),
                self.attempts.get(a),
                self.deferred_until.get(a),
            ) else {
                continue;
            };
            if i & self.remaining == 0 {
                continue;
            }
            matched = true;
            if att < n && d > now {
                wait = Some(wait.map_or(d, |w| w.min(d)));
            }
        }
        if let Some(until) = wait {
            // Some aisle of interest is only deferred: wait until it may be retried.
            let c = self.issue_search(Command::Hold);
            if c == Command::Hold {
                self.hold_until = Some(until);
            }
            return Some(c);
        }
        Some(self.finish(if matched {
            Outcome::AttemptsExhausted
        } else {
            Outcome::NoFrontiers
        }))
    }

    // ----- transitions -----

    /// Enters Explore: an available aisle of interest is taken at once, else a frontier goal.
    /// Q_cp ≠ ∅ here (an empty Q_cp has gone to Finish Search).
    fn explore(&mut self) -> Command {
        self.state = State::Explore;
        self.hold_until = None;
        match self.pick_aisle() {
            Some(a) => self.go_to_aisle(a),
            None => self.issue_search(Command::ExploreFrontier),
        }
    }

    fn go_to_aisle(&mut self, aisle: u8) -> Command {
        self.state = State::AisleFound { aisle };
        self.hold_until = None;
        self.issue_search(Command::GoToAisleEntrance { aisle })
    }

    /// Issues a search goal (or hold), or goes home when the goal budget is spent.
    fn issue_search(&mut self, cmd: Command) -> Command {
        if self.search_goals >= self.limits.max_goals {
            return self.finish(Outcome::BudgetExhausted);
        }
        self.search_goals = self.search_goals.saturating_add(1);
        self.command = cmd;
        self.goal_since = (cmd != Command::Hold).then_some(self.now);
        cmd
    }

    /// `start + mission_budget + home_timeout`: nobody is still going home after this.
    fn home_cap(&self) -> Timestamp {
        self.start
            .saturating_add_micros(self.limits.mission_budget_us)
            .saturating_add_micros(self.limits.home_timeout_us)
    }

    /// Enters Finish Search (only from the search phase).
    fn finish(&mut self, outcome: Outcome) -> Command {
        self.finish_outcome = if self.remaining == 0 {
            Outcome::AllFound
        } else {
            outcome
        };
        self.state = State::FinishSearch;
        self.hold_until = None;
        self.home_deadline = self
            .now
            .saturating_add_micros(self.limits.home_timeout_us)
            .min(self.home_cap());
        if self.now >= self.home_deadline {
            return self.done(self.finish_outcome, false);
        }
        self.issue_home()
    }

    fn issue_home(&mut self) -> Command {
        if self.home_goals >= self.limits.home_goals {
            return self.done(self.finish_outcome, false);
        }
        self.home_goals = self.home_goals.saturating_add(1);
        self.command = Command::GoHome;
        self.goal_since = Some(self.now);
        Command::GoHome
    }

    fn home_failed(&mut self) -> Command {
        self.issue_home()
    }

    fn done(&mut self, outcome: Outcome, returned_home: bool) -> Command {
        self.state = State::Done {
            outcome,
            returned_home,
        };
        self.goal_since = None;
        self.hold_until = None;
        self.command = Command::Stop;
        Command::Stop
    }

    /// Enters Safe Stop (`localization == false`) or Localization Lost from an active state,
    /// or Safe Stop from Localization Lost (resuming the same active state).
    fn halt(&mut self, localization: bool) -> Command {
        let Some(resume) = self.resume_target() else {
            return self.command;
        };
        let since = self.now;
        self.goal_since = None;
        if localization {
            self.state = State::LocalizationLost { resume, since };
            self.command = Command::RecoverLocalization;
        } else {
            self.state = State::SafeStop { resume, since };
            self.command = Command::Stop;
        }
        self.command
    }

    /// Leaves a safety state: spends a resume and continues `resume` (re-issuing its goal),
    /// or ends with `exhausted` when no resume is left.
    fn resume(&mut self, resume: ActiveState, exhausted: Outcome) -> Command {
        if self.resumes >= self.limits.max_resumes {
            return self.done(exhausted, false);
        }
        self.resumes = self.resumes.saturating_add(1);
        self.state = resume.into();
        match resume {
            ActiveState::FinishSearch => self.reissue(Command::GoHome),
            _ if self.remaining == 0 => self.finish(Outcome::AllFound),
            ActiveState::Explore => match self.hold_until {
                Some(_) => {
                    self.command = Command::Hold;
                    Command::Hold
                }
                None => self.reissue(Command::ExploreFrontier),
            },
            ActiveState::AisleFound { aisle } | ActiveState::SearchAisle { aisle }
                if self.p_gr(aisle) == 0 =>
            {
                self.explore()
            }
            ActiveState::AisleFound { aisle } => self.reissue(Command::GoToAisleEntrance { aisle }),
            ActiveState::SearchAisle { aisle } => self.reissue(Command::TraverseAisle { aisle }),
        }
    }

    /// Re-issues the current goal after a resume (its timer restarts; no goal is spent).
    fn reissue(&mut self, cmd: Command) -> Command {
        self.command = cmd;
        self.goal_since = Some(self.now);
        cmd
    }

    // ----- helpers -----

    fn count_attempt(&mut self, aisle: u8) {
        if let Some(a) = self.attempts.get_mut(usize::from(aisle)) {
            *a = a.saturating_add(1).min(self.limits.attempts_per_aisle);
        }
    }

    fn goal_timed_out(&self) -> bool {
        self.goal_since
            .is_some_and(|t| self.now >= t.saturating_add_micros(self.limits.goal_timeout_us))
    }

    /// `P_gr = interest(aisle) ∩ Q_cp`.
    fn p_gr(&self, aisle: u8) -> u32 {
        self.interest
            .get(usize::from(aisle))
            .map_or(0, |i| i & self.remaining)
    }

    /// The aisle to search next: of interest (`P_gr ≠ ∅`), attempts < n, not deferred; least
    /// travel time, ties to the lowest identifier.
    fn pick_aisle(&self) -> Option<u8> {
        let n = self.limits.attempts_per_aisle;
        let mut best: Option<(f32, u8)> = None;
        // Bound: MAX_AISLES aisles.
        for (a, ((&i, &att), (&t, &d))) in self
            .interest
            .iter()
            .zip(self.attempts.iter())
            .zip(self.travel_s.iter().zip(self.deferred_until.iter()))
            .enumerate()
        {
            if i & self.remaining == 0 || att >= n || d > self.now {
                continue;
            }
            if best.is_none_or(|(bt, _)| t < bt) {
                // a < MAX_AISLES = 32.
                best = Some((t, u8::try_from(a).unwrap_or(u8::MAX)));
            }
        }
        best.map(|(_, a)| a)
    }

    /// The active state acted in, or resumed by a safety state; `None` when done.
    fn resume_target(&self) -> Option<ActiveState> {
        match self.state {
            State::Explore => Some(ActiveState::Explore),
            State::AisleFound { aisle } => Some(ActiveState::AisleFound { aisle }),
            State::SearchAisle { aisle } => Some(ActiveState::SearchAisle { aisle }),
            State::FinishSearch => Some(ActiveState::FinishSearch),
            State::SafeStop { resume, .. } | State::LocalizationLost { resume, .. } => Some(resume),
            State::Done { .. } => None,
        }
    }

    fn active(&self) -> bool {
        matches!(
            self.state,
            State::Explore
                | State::AisleFound { .. }
                | State::SearchAisle { .. }
                | State::FinishSearch
        )
    }

    fn phase(&self) -> u32 {
        match self.resume_target() {
            Some(ActiveState::FinishSearch) => 1,
            Some(_) => 2,
            None => 0,
        }
    }

    fn mode(&self) -> u32 {
        match self.state {
            State::LocalizationLost { .. } => 1,
            State::SafeStop { .. } | State::Done { .. } => 0,
            _ => 2,
        }
    }

    /// The outcome of the search proper, when it is decided (finishing, or done with one).
    fn search_outcome(&self) -> Option<Outcome> {
        let o = match self.state {
            State::Done { outcome, .. } => outcome,
            _ if self.phase() == 1 => self.finish_outcome,
            _ => return None,
        };
        matches!(
            o,
            Outcome::AllFound
                | Outcome::NoFrontiers
                | Outcome::AttemptsExhausted
                | Outcome::BudgetExhausted
        )
        .then_some(o)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    const S: i64 = SECOND;

    fn t(s: i64) -> Timestamp {
        Timestamp(s * S)
    }

    fn cand(aisle: u8, interest: u32, travel_time_s: f32) -> AisleCandidate {
        AisleCandidate {
            aisle,
            interest,
            travel_time_s,
        }
    }

    /// Steps and checks the per-step contract; returns the step.
    fn go(d: &mut Deliberation, e: Event<'_>) -> Step {
        let (v0, m0) = (d.variant(), d.max_transitions());
        let s = d.step(e);
        assert!(d.is_valid(), "invalid after {e:?}: {d:?}");
        assert_eq!(s.changed, s.command.is_some());
        if s.changed {
            assert!(
                d.variant() < v0,
                "variant {v0:?} -> {:?} on {e:?}",
                d.variant()
            );
            assert!(d.max_transitions() < m0);
        } else {
            assert_eq!(d.variant(), v0);
        }
        s
    }

    fn cmd(d: &mut Deliberation, e: Event<'_>) -> Option<Command> {
        go(d, e).command
    }

    fn new(limits: DeliberationLimits, q: u8) -> Deliberation {
        let d = Deliberation::new(limits, q, t(0)).unwrap();
        assert!(d.is_valid());
        assert_eq!(d.command(), Command::ExploreFrontier);
        d
    }

    #[test]
    fn construction() {
        let l = DeliberationLimits::default();
        assert!(l.is_valid());
        assert_eq!(
            Deliberation::new(l, 0, t(0)).err(),
            Some(DeliberationError::BadQueryLen)
        );
        assert_eq!(
            Deliberation::new(l, 33, t(0)).err(),
            Some(DeliberationError::BadQueryLen)
        );
        let bad = DeliberationLimits {
            attempts_per_aisle: 0,
            ..l
        };
        assert_eq!(
            Deliberation::new(bad, 3, t(0)).err(),
            Some(DeliberationError::BadLimits)
        );
        let bad = DeliberationLimits {
            goal_timeout_us: 0,
            ..l
        };
        assert!(!bad.is_valid());
        let d = new(l, 32);
        assert_eq!(d.remaining(), u32::MAX);
        let d = new(l, 3);
        assert_eq!((d.remaining(), d.goals_issued()), (0b111, 1));
        assert_eq!(d.state(), State::Explore);
        assert_eq!(d.final_deadline(), t(1800 + 300 + 30));
    }

    /// The paper's happy path (§5.2.1): three products in three aisles, each found on the first
    /// pass, then home.
    #[test]
    fn happy_path_three_aisles() {
        let mut d = new(DeliberationLimits::default(), 3);
        let aisles = [
            cand(0, 0b001, 8.0),
            cand(1, 0b010, 4.0),
            cand(2, 0b100, 12.0),
        ];
        // Aisle detection runs: the nearest aisle of interest is aisle 1.
        assert_eq!(
            cmd(
                &mut d,
                Event::Aisles {
                    now: t(20),
                    candidates: &aisles
                }
            ),
            Some(Command::GoToAisleEntrance { aisle: 1 })
        );
        assert_eq!(d.state(), State::AisleFound { aisle: 1 });
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(30) }),
            Some(Command::TraverseAisle { aisle: 1 })
        );
        assert_eq!(d.state(), State::SearchAisle { aisle: 1 });
        // A product not in this aisle (already found elsewhere) changes nothing.
        assert_eq!(
            cmd(
                &mut d,
                Event::ProductFound {
                    now: t(31),
                    item: 9
                }
            ),
            None
        );
        // Cereal found: P_gr empty, the next aisle (0, nearer than 2) is taken at once.
        assert_eq!(
            cmd(
                &mut d,
                Event::ProductFound {
                    now: t(40),
                    item: 1
                }
            ),
            Some(Command::GoToAisleEntrance { aisle: 0 })
        );
        assert_eq!(d.remaining(), 0b101);
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(50) }),
            Some(Command::TraverseAisle { aisle: 0 })
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::ProductFound {
                    now: t(60),
                    item: 0
                }
            ),
            Some(Command::GoToAisleEntrance { aisle: 2 })
        );
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(70) }),
            Some(Command::TraverseAisle { aisle: 2 })
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::ProductFound {
                    now: t(80),
                    item: 2
                }
            ),
            Some(Command::GoHome)
        );
        assert_eq!(d.state(), State::FinishSearch);
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(100) }),
            Some(Command::Stop)
        );
        assert_eq!(
            d.state(),
            State::Done {
                outcome: Outcome::AllFound,
                returned_home: true
            }
        );
        assert_eq!([d.attempts(0), d.attempts(1), d.attempts(2)], [1, 1, 1]);
        // ExploreFrontier, 3 × (entrance + traverse), GoHome.
        assert_eq!(d.goals_issued(), 8);
        // Terminal: nothing moves it any more.
        assert!(!go(&mut d, Event::Fault { now: t(101) }).changed);
        assert_eq!(d.outcome(), Some(Outcome::AllFound));
    }

    #[test]
    fn no_frontiers_outcome() {
        let mut d = new(DeliberationLimits::default(), 2);
        // A frontier reached, then none are left and no aisle ever matched.
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(10) }),
            Some(Command::ExploreFrontier)
        );
        assert_eq!(
            cmd(&mut d, Event::NoFrontiers { now: t(11) }),
            Some(Command::GoHome)
        );
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(40) }),
            Some(Command::Stop)
        );
        assert_eq!(
            d.state(),
            State::Done {
                outcome: Outcome::NoFrontiers,
                returned_home: true
            }
        );
    }

    /// Attempts are limited to n = 2: the aisle is driven through twice (entry, then back),
    /// then given up; with no frontiers left the outcome is AttemptsExhausted.
    #[test]
    fn attempts_limited_to_n() {
        let mut d = new(DeliberationLimits::default(), 1);
        let a = [cand(3, 1, 5.0)];
        assert_eq!(
            cmd(
                &mut d,
                Event::Aisles {
                    now: t(5),
                    candidates: &a
                }
            ),
            Some(Command::GoToAisleEntrance { aisle: 3 })
        );
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(10) }),
            Some(Command::TraverseAisle { aisle: 3 })
        );
        assert_eq!(d.attempts(3), 1);
        // Far end, product not seen: search it again, back the other way.
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(30) }),
            Some(Command::TraverseAisle { aisle: 3 })
        );
        assert_eq!(d.attempts(3), 2);
        // Second pass done: n reached, back to Explore; the aisle is not taken again.
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(50) }),
            Some(Command::ExploreFrontier)
        );
        assert_eq!(d.state(), State::Explore);
        assert_eq!(
            cmd(
                &mut d,
                Event::Aisles {
                    now: t(51),
                    candidates: &a
                }
            ),
            None
        );
        assert_eq!(d.attempts(3), 2);
        assert_eq!(
            cmd(&mut d, Event::NoFrontiers { now: t(60) }),
            Some(Command::GoHome)
        );
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(90) }),
            Some(Command::Stop)
        );
        assert_eq!(
            d.state(),
            State::Done {
                outcome: Outcome::AttemptsExhausted,
                returned_home: true
            }
        );
    }

    /// "Try the adjacent aisle, retry later": a blocked aisle is deferred, the other aisle of
    /// interest is tried at once; with both deferred and no frontiers the robot holds, and
    /// retries the first when its deferral ends.
    #[test]
    fn blocked_aisle_deferred_then_retried() {
        let l = DeliberationLimits::default();
        let mut d = new(l, 1);
        let a = [cand(0, 1, 3.0), cand(1, 1, 6.0)];
        assert_eq!(
            cmd(
                &mut d,
                Event::Aisles {
                    now: t(1),
                    candidates: &a
                }
            ),
            Some(Command::GoToAisleEntrance { aisle: 0 })
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::GoalFailed {
                    now: t(10),
                    reason: FailReason::Blocked
                }
            ),
            Some(Command::GoToAisleEntrance { aisle: 1 })
        );
        assert_eq!(d.deferred_until(0), Some(t(70)));
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(20) }),
            Some(Command::TraverseAisle { aisle: 1 })
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::GoalFailed {
                    now: t(25),
                    reason: FailReason::NoPath
                }
            ),
            Some(Command::ExploreFrontier)
        );
        assert_eq!(d.deferred_until(1), Some(t(85)));
        assert_eq!(d.attempts(1), 1);
        // Both deferred: aisle detection does not bring them back early.
        assert_eq!(
            cmd(
                &mut d,
                Event::Aisles {
                    now: t(30),
                    candidates: &a
                }
            ),
            None
        );
        assert_eq!(
            cmd(&mut d, Event::NoFrontiers { now: t(31) }),
            Some(Command::Hold)
        );
        assert_eq!(d.holding_until(), Some(t(70)));
        // Holding: no goal in flight, reports are ignored.
        assert_eq!(cmd(&mut d, Event::GoalReached { now: t(40) }), None);
        assert_eq!(cmd(&mut d, Event::NoFrontiers { now: t(41) }), None);
        assert_eq!(cmd(&mut d, Event::Tick { now: t(69) }), None);
        assert_eq!(
            cmd(&mut d, Event::Tick { now: t(70) }),
            Some(Command::GoToAisleEntrance { aisle: 0 })
        );
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(80) }),
            Some(Command::TraverseAisle { aisle: 0 })
        );
        assert_eq!(d.attempts(0), 1);
        assert_eq!(
            cmd(
                &mut d,
                Event::ProductFound {
                    now: t(90),
                    item: 0
                }
            ),
            Some(Command::GoHome)
        );
    }

    /// A hold interrupted by a Safe Stop is resumed as a hold (no goal is timed meanwhile), and
    /// still ends when the deferral does.
    #[test]
    fn hold_survives_a_safe_stop() {
        let mut d = new(DeliberationLimits::default(), 1);
        let _ = go(
            &mut d,
            Event::Aisles {
                now: t(0),
                candidates: &[cand(0, 1, 3.0)],
            },
        );
        let _ = go(
            &mut d,
            Event::GoalFailed {
                now: t(5),
                reason: FailReason::Blocked,
            },
        );
        assert_eq!(
            cmd(&mut d, Event::NoFrontiers { now: t(6) }),
            Some(Command::Hold)
        );
        assert_eq!(
            cmd(&mut d, Event::SensorsStale { now: t(7) }),
            Some(Command::Stop)
        );
        assert_eq!(
            cmd(&mut d, Event::SensorsFresh { now: t(8) }),
            Some(Command::Hold)
        );
        assert_eq!(d.holding_until(), Some(t(65)));
        assert_eq!(
            cmd(&mut d, Event::Tick { now: t(65) }),
            Some(Command::GoToAisleEntrance { aisle: 0 })
        );
    }

    /// An aisle that failed on its last allowed pass is deferred, but it cannot be retried: no
    /// hold for it, the search ends with AttemptsExhausted.
    #[test]
    fn exhausted_deferred_aisle_does_not_hold() {
        let l = DeliberationLimits {
            attempts_per_aisle: 1,
            ..DeliberationLimits::default()
        };
        let mut d = new(l, 1);
        let _ = go(
            &mut d,
            Event::Aisles {
                now: t(0),
                candidates: &[cand(0, 1, 3.0)],
            },
        );
        let _ = go(&mut d, Event::GoalReached { now: t(5) });
        assert_eq!(d.attempts(0), 1);
        assert_eq!(
            cmd(
                &mut d,
                Event::GoalFailed {
                    now: t(9),
                    reason: FailReason::Blocked
                }
            ),
            Some(Command::ExploreFrontier)
        );
        assert_eq!(
            cmd(&mut d, Event::NoFrontiers { now: t(10) }),
            Some(Command::GoHome)
        );
        let _ = go(&mut d, Event::GoalReached { now: t(20) });
        assert_eq!(d.outcome(), Some(Outcome::AttemptsExhausted));
    }

    #[test]
    fn goal_timeout_defers_the_aisle() {
        let l = DeliberationLimits::default();
        let mut d = new(l, 1);
        let a = [cand(4, 1, 3.0)];
        let _ = go(
            &mut d,
            Event::Aisles {
                now: t(0),
                candidates: &a,
            },
        );
        assert_eq!(cmd(&mut d, Event::Tick { now: t(119) }), None);
        assert_eq!(
            cmd(&mut d, Event::Tick { now: t(120) }),
            Some(Command::ExploreFrontier)
        );
        assert_eq!(d.deferred_until(4), Some(t(180)));
    }

    #[test]
    fn interest_update_leaves_the_aisle() {
        let mut d = new(DeliberationLimits::default(), 2);
        let _ = go(
            &mut d,
            Event::Aisles {
                now: t(0),
                candidates: &[cand(2, 0b01, 1.0)],
            },
        );
        let _ = go(&mut d, Event::GoalReached { now: t(5) });
        assert_eq!(d.state(), State::SearchAisle { aisle: 2 });
        // Other aisles and an absent current aisle: no change.
        assert_eq!(
            cmd(
                &mut d,
                Event::Aisles {
                    now: t(6),
                    candidates: &[cand(7, 0b10, 9.0)]
                }
            ),
            None
        );
        // The map now says aisle 2 matches nothing of Q_cp: leave it; aisle 7 is of interest.
        assert_eq!(
            cmd(
                &mut d,
                Event::Aisles {
                    now: t(7),
                    candidates: &[cand(2, 0, 1.0)]
                }
            ),
            Some(Command::GoToAisleEntrance { aisle: 7 })
        );
    }

    #[test]
    fn budget_exhausted_by_time_and_by_goals() {
        let l = DeliberationLimits::default();
        let mut d = new(l, 2);
        assert_eq!(cmd(&mut d, Event::Tick { now: t(100) }), None);
        // The budget is checked before the goal timeout (the goal of t = 0 is also late).
        assert_eq!(
            cmd(&mut d, Event::Tick { now: t(1800) }),
            Some(Command::GoHome)
        );
        // GoHome goals time out after 120 s and are retried from the home reserve (3 goals).
        assert_eq!(cmd(&mut d, Event::Tick { now: t(1919) }), None);
        assert_eq!(
            cmd(&mut d, Event::Tick { now: t(1920) }),
            Some(Command::GoHome)
        );
        assert_eq!(
            cmd(&mut d, Event::Tick { now: t(2040) }),
            Some(Command::GoHome)
        );
        // The home deadline: start + budget + home_timeout.
        assert_eq!(cmd(&mut d, Event::Tick { now: t(2099) }), None);
        assert_eq!(
            cmd(&mut d, Event::Tick { now: t(2100) }),
            Some(Command::Stop)
        );
        assert_eq!(
            d.state(),
            State::Done {
                outcome: Outcome::BudgetExhausted,
                returned_home: false
            }
        );

        let l = DeliberationLimits { max_goals: 3, ..l };
        let mut d = new(l, 2);
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(1) }),
            Some(Command::ExploreFrontier)
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::GoalFailed {
                    now: t(2),
                    reason: FailReason::Blocked
                }
            ),
            Some(Command::ExploreFrontier)
        );
        assert_eq!(
            cmd(&mut d, Event::GoalReached { now: t(3) }),
            Some(Command::GoHome)
        );
        // GoHome fails twice more (home_goals = 3), then the robot gives up.
        assert_eq!(
            cmd(
                &mut d,
                Event::GoalFailed {
                    now: t(4),
                    reason: FailReason::NoPath
                }
            ),
            Some(Command::GoHome)
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::GoalFailed {
                    now: t(5),
                    reason: FailReason::NoPath
                }
            ),
            Some(Command::GoHome)
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::GoalFailed {
                    now: t(6),
                    reason: FailReason::NoPath
                }
            ),
            Some(Command::Stop)
        );
        assert_eq!(
            d.state(),
            State::Done {
                outcome: Outcome::BudgetExhausted,
                returned_home: false
            }
        );
        assert_eq!(d.goals_issued(), 6);
    }

    #[test]
    fn safe_stop_resumes_then_times_out() {
        let mut d = new(
            DeliberationLimits {
                max_resumes: 1,
                ..DeliberationLimits::default()
            },
            1,
        );
        let _ = go(
            &mut d,
            Event::Aisles {
                now: t(0),
                candidates: &[cand(0, 1, 1.0)],
            },
        );
        assert_eq!(
            cmd(&mut d, Event::SensorsStale { now: t(1) }),
            Some(Command::Stop)
        );
        assert_eq!(
            d.state(),
            State::SafeStop {
                resume: ActiveState::AisleFound { aisle: 0 },
                since: t(1)
            }
        );
        assert_eq!(cmd(&mut d, Event::SensorsStale { now: t(2) }), None);
        // The goal in flight is not timed while stopped; the fresh sensors resume it.
        assert_eq!(
            cmd(&mut d, Event::SensorsFresh { now: t(3) }),
            Some(Command::GoToAisleEntrance { aisle: 0 })
        );
        assert_eq!((d.resumes_used(), d.goals_issued()), (1, 2));
        assert_eq!(
            cmd(&mut d, Event::SensorsStale { now: t(10) }),
            Some(Command::Stop)
        );
        assert_eq!(cmd(&mut d, Event::Tick { now: t(14) }), None);
        assert_eq!(cmd(&mut d, Event::Tick { now: t(15) }), Some(Command::Stop));
        assert_eq!(
            d.state(),
            State::Done {
                outcome: Outcome::SafeStopped,
                returned_home: false
            }
        );
        // No resume left: fresh sensors end the mission instead of resuming.
        let mut d = new(
            DeliberationLimits {
                max_resumes: 0,
                ..DeliberationLimits::default()
            },
            1,
        );
        let _ = go(&mut d, Event::SensorsStale { now: t(1) });
        let _ = go(&mut d, Event::SensorsFresh { now: t(2) });
        assert_eq!(d.outcome(), Some(Outcome::SafeStopped));
    }

    #[test]
    fn localization_lost_resumes_then_fails() {
        let mut d = new(DeliberationLimits::default(), 1);
        assert_eq!(
            cmd(
                &mut d,
                Event::Localization {
                    now: t(1),
                    healthy: false
                }
            ),
            Some(Command::RecoverLocalization)
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::Localization {
                    now: t(2),
                    healthy: false
                }
            ),
            None
        );
        assert_eq!(
            cmd(
                &mut d,
                Event::Localization {
                    now: t(3),
                    healthy: true
                }
            ),
            Some(Command::ExploreFrontier)
        );
        let _ = go(
            &mut d,
            Event::Localization {
                now: t(10),
                healthy: false,
            },
        );
        // Sensors stale while lost: Safe Stop, resuming the same active state.
        assert_eq!(
            cmd(&mut d, Event::SensorsStale { now: t(11) }),
            Some(Command::Stop)
        );
        assert_eq!(
            d.state(),
            State::SafeStop {
                resume: ActiveState::Explore,
                since: t(11)
            }
        );
        let _ = go(&mut d, Event::SensorsFresh { now: t(12) });
        assert_eq!(d.state(), State::Explore);
        let _ = go(
            &mut d,
            Event::Localization {
                now: t(20),
                healthy: false,
            },
        );
        assert_eq!(cmd(&mut d, Event::Tick { now: t(49) }), None);
        assert_eq!(cmd(&mut d, Event::Tick { now: t(50) }), Some(Command::Stop));
        assert_eq!(d.outcome(), Some(Outcome::LocalizationFailed));
    }

    #[test]
    fn fault_ends_at_once() {
        let mut d = new(DeliberationLimits::default(), 4);
        let _ = go(&mut d, Event::SensorsStale { now: t(1) });
        assert_eq!(cmd(&mut d, Event::Fault { now: t(2) }), Some(Command::Stop));
        assert_eq!(
            d.state(),
            State::Done {
                outcome: Outcome::Fault,
                returned_home: false
            }
        );
        assert_eq!(d.max_transitions(), 0);
    }

    #[test]
    fn final_deadline_ends_a_fresh_safe_stop() {
        let mut d = new(DeliberationLimits::default(), 1);
        let deadline = d.final_deadline();
        let _ = go(
            &mut d,
            Event::SensorsStale {
                now: Timestamp(deadline.0 - 1),
            },
        );
        assert!(!d.is_terminal());
        let _ = go(&mut d, Event::Tick { now: deadline });
        assert_eq!(d.outcome(), Some(Outcome::SafeStopped));
    }

    #[test]
    fn extreme_clock_saturates() {
        let mut d =
            Deliberation::new(DeliberationLimits::default(), 1, Timestamp(i64::MAX - 10)).unwrap();
        assert_eq!(d.final_deadline(), Timestamp(i64::MAX));
        let _ = go(
            &mut d,
            Event::Tick {
                now: Timestamp(i64::MAX),
            },
        );
        assert!(d.is_terminal());
        // Time running backwards is read as the latest time.
        let mut d = new(DeliberationLimits::default(), 1);
        let _ = go(&mut d, Event::Tick { now: t(100) });
        let _ = go(&mut d, Event::Tick { now: t(-5) });
        assert_eq!(d.now(), t(100));
    }

    // ----- property tests -----

    #[derive(Clone, Debug)]
    enum Ev {
        Tick,
        Aisles(Vec<AisleCandidate>),
        Reached,
        Failed(FailReason),
        Product(u8),
        NoFrontiers,
        Stale,
        Fresh,
        Loc(bool),
        Fault,
    }

    fn limits() -> impl Strategy<Value = DeliberationLimits> {
        (
            (1u8..=3, 1i64..200, 10i64..3000, 1u32..60, 1u8..4),
            (1i64..400, 1i64..20, 1i64..60, 1i64..120, 0u16..6),
        )
            .prop_map(
                |((n, gt, mb, mg, hg), (ht, ss, lt, rl, mr))| DeliberationLimits {
                    attempts_per_aisle: n,
                    goal_timeout_us: gt * S,
                    mission_budget_us: mb * S,
                    max_goals: mg,
                    home_goals: hg,
                    home_timeout_us: ht * S,
                    safe_stop_timeout_us: ss * S,
                    localization_timeout_us: lt * S,
                    retry_later_us: rl * S,
                    max_resumes: mr,
                },
            )
    }

    fn travel() -> impl Strategy<Value = f32> {
        prop_oneof![
            8 => 0.0f32..100.0,
            1 => Just(f32::NAN),
            1 => Just(-1.0f32),
            1 => Just(f32::INFINITY),
        ]
    }

    fn event() -> impl Strategy<Value = Ev> {
        let cands = proptest::collection::vec(
            (
                prop_oneof![6 => 0u8..5, 1 => 0u8..36],
                prop_oneof![4 => 0u32..16, 1 => any::<u32>()],
                travel(),
            )
                .prop_map(|(a, i, t)| cand(a, i, t)),
            0..5,
        );
        prop_oneof![
            60 => Just(Ev::Tick),
            30 => cands.prop_map(Ev::Aisles),
            40 => Just(Ev::Reached),
            20 => prop_oneof![
                Just(FailReason::Blocked),
                Just(FailReason::NoPath),
                Just(FailReason::Timeout)
            ]
            .prop_map(Ev::Failed),
            25 => (0u8..8).prop_map(Ev::Product),
            6 => Just(Ev::NoFrontiers),
            3 => Just(Ev::Stale),
            10 => Just(Ev::Fresh),
            6 => prop_oneof![Just(true), Just(true), Just(false)].prop_map(Ev::Loc),
            1 => Just(Ev::Fault),
        ]
    }

    fn dt() -> impl Strategy<Value = i64> {
        prop_oneof![
            6 => 0i64..2 * S,
            3 => 0i64..60 * S,
            1 => 0i64..600 * S,
        ]
    }

    fn to_event(e: &Ev, now: Timestamp) -> Event<'_> {
        match e {
            Ev::Tick => Event::Tick { now },
            Ev::Aisles(c) => Event::Aisles { now, candidates: c },
            Ev::Reached => Event::GoalReached { now },
            Ev::Failed(reason) => Event::GoalFailed {
                now,
                reason: *reason,
            },
            Ev::Product(item) => Event::ProductFound { now, item: *item },
            Ev::NoFrontiers => Event::NoFrontiers { now },
            Ev::Stale => Event::SensorsStale { now },
            Ev::Fresh => Event::SensorsFresh { now },
            Ev::Loc(healthy) => Event::Localization {
                now,
                healthy: *healthy,
            },
            Ev::Fault => Event::Fault { now },
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// Under any event sequence: no panic, the invariant holds after every step, the
        /// variant and the transition bound decrease on every change and stay put otherwise,
        /// the changes never exceed the initial bound, a Tick at the final deadline is terminal
        /// from every state reached, and a terminal machine never changes again.
        #[test]
        fn machine_always_terminates(
            l in limits(),
            q in prop_oneof![4 => 1u8..5, 1 => 1u8..=32],
            start in prop_oneof![Just(0i64), -1_000_000_000i64..1_000_000_000_000],
            evs in proptest::collection::vec((event(), dt()), 0..300),
            late in 0i64..1_000 * S,
        ) {
            let mut d = Deliberation::new(l, q, Timestamp(start)).unwrap();
            prop_assert!(d.is_valid());
            let bound = d.max_transitions();
            let deadline = d.final_deadline();
            let mut changes = 0u32;
            let mut now = Timestamp(start);
            for (e, dt) in &evs {
                now = now.saturating_add_micros(*dt);
                let (v0, m0, was_done) = (d.variant(), d.max_transitions(), d.is_terminal());
                let s = d.step(to_event(e, now));
                prop_assert!(d.is_valid(), "invalid after {:?}: {:?}", e, d);
                prop_assert_eq!(s.changed, s.command.is_some());
                if let Some(c) = s.command {
                    prop_assert_eq!(d.command(), c);
                }
                if s.changed {
                    changes += 1;
                    prop_assert!(!was_done);
                    prop_assert!(d.variant() < v0, "variant {:?} -> {:?} on {:?}", v0, d.variant(), e);
                    prop_assert!(d.max_transitions() < m0);
                } else {
                    prop_assert_eq!(d.variant(), v0);
                    prop_assert_eq!(d.max_transitions(), m0);
                }
                prop_assert!(changes <= bound, "{} changes > bound {}", changes, bound);
                prop_assert_eq!(d.final_deadline(), deadline);
                // From this state, one Tick at (or past) the final deadline is terminal.
                let mut probe = d.clone();
                let _ = probe.step(Event::Tick { now: deadline.saturating_add_micros(late) });
                prop_assert!(probe.is_terminal(), "not terminal after the deadline: {:?}", probe);
                prop_assert!(probe.is_valid());
                if d.is_terminal() {
                    prop_assert_eq!(d.command(), Command::Stop);
                }
                if let State::Done { outcome: Outcome::AllFound, .. } = d.state() {
                    prop_assert_eq!(d.remaining(), 0);
                }
            }
        }
    }
}
