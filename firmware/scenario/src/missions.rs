//! Phase "deliberation": the Action Deliberation state machine (`action_deliberation.rs`,
//! Figure 3) driven by two scripted event sequences, every step checked against the machine's
//! invariant and its termination variant.
//!
//! Mission A searches for three products and finds them all: an aisle of interest, a product
//! seen, a safe stop and a lost localization (both resumed), a blocked aisle deferred, an
//! adjacent aisle searched, a hold until the deferred aisle may be retried, a second pass
//! through it, then home. Mission B runs out of its goal budget and then of its time to get
//! home.

use crate::ScenarioError;
use crate::checksum::Fnv64;
use contextslam_core::Timestamp;
use contextslam_core::action_deliberation::{
    ActiveState, AisleCandidate, Command, Deliberation, DeliberationLimits, Event, FailReason,
    Outcome, State,
};

/// Most events of one mission's script (and so most commands it can issue).
pub const MAX_EVENTS: usize = 32;

/// What one mission did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MissionSummary {
    /// Events fed.
    pub steps: u32,
    /// Steps with `changed == true`.
    pub changes: u32,
    /// Steps that broke the invariant, the variant's strict decrease on a change (or its
    /// constancy otherwise), `changed ⇔ command issued`, or the bound on changes; 0 when
    /// every step kept them.
    pub violations: u32,
    /// [`Deliberation::max_transitions`] at the start.
    pub initial_bound: u32,
    /// The commands issued, in order (the first one by `Deliberation::new`).
    pub commands: [Command; MAX_EVENTS],
    /// How many of `commands` are used.
    pub command_count: u32,
    /// The final state.
    pub final_state: State,
    /// Goals issued in all.
    pub goals_issued: u32,
    /// Resumes used.
    pub resumes: u16,
}

impl MissionSummary {
    /// The issued commands.
    #[must_use]
    pub fn issued(&self) -> &[Command] {
        self.commands
            .get(..self.command_count as usize)
            .unwrap_or(&[])
    }
}

const SECOND: i64 = 1_000_000;

fn at(start: Timestamp, seconds: i64) -> Timestamp {
    start.saturating_add_micros(seconds.saturating_mul(SECOND))
}

/// Mission A's candidates: aisle 2 holds item 0 (tea); aisle 4 nothing of interest.
const AISLES_FIRST: [AisleCandidate; 2] = [
    AisleCandidate {
        aisle: 2,
        interest: 0b001,
        travel_time_s: 20.0,
    },
    AisleCandidate {
        aisle: 4,
        interest: 0,
        travel_time_s: 5.0,
    },
];

/// Later: aisle 5 holds items 1 and 2 and is nearer; aisle 3 holds item 1.
const AISLES_SECOND: [AisleCandidate; 2] = [
    AisleCandidate {
        aisle: 5,
        interest: 0b110,
        travel_time_s: 12.0,
    },
    AisleCandidate {
        aisle: 3,
        interest: 0b010,
        travel_time_s: 30.0,
    },
];

/// Mission B's only aisle.
const AISLES_B: [AisleCandidate; 1] = [AisleCandidate {
    aisle: 1,
    interest: 0b1,
    travel_time_s: 5.0,
}];

/// Mission A: query of 3 items, default limits, started at 5 s.
pub const A_START: Timestamp = Timestamp(5 * SECOND);
/// Mission A's query length.
pub const A_QUERY: u8 = 3;

fn script_a() -> [Event<'static>; 25] {
    let t = |s| at(A_START, s);
    [
        Event::Tick { now: t(1) },
        Event::Aisles {
            now: t(2),
            candidates: &AISLES_FIRST,
        },
        Event::Tick { now: t(10) },
        Event::GoalReached { now: t(15) },
        Event::ProductFound {
            now: t(20),
            item: 0,
        },
        Event::SensorsStale { now: t(22) },
        Event::Tick { now: t(24) },
        Event::SensorsFresh { now: t(25) },
        Event::Localization {
            now: t(30),
            healthy: false,
        },
        Event::Localization {
            now: t(35),
            healthy: true,
        },
        Event::Aisles {
            now: t(40),
            candidates: &AISLES_SECOND,
        },
        Event::GoalFailed {
            now: t(50),
            reason: FailReason::Blocked,
        },
        Event::GoalReached { now: t(70) },
        Event::ProductFound {
            now: t(80),
            item: 1,
        },
        Event::NoFrontiers { now: t(90) },
        Event::Tick { now: t(100) },
        Event::Tick { now: t(110) },
        Event::GoalReached { now: t(130) },
        Event::GoalReached { now: t(150) },
        Event::ProductFound {
            now: t(160),
            item: 2,
        },
        Event::ProductFound {
            now: t(161),
            item: 2,
        },
        Event::Tick { now: t(170) },
        Event::GoalReached { now: t(200) },
        Event::Tick { now: t(300) },
        Event::Fault { now: t(301) },
    ]
}

/// Mission B: one item, 60 s of search, 5 goals, 2 home goals and 30 s to get home.
pub const B_START: Timestamp = Timestamp(0);

/// Mission B's limits.
#[must_use]
pub fn limits_b() -> DeliberationLimits {
    DeliberationLimits {
        goal_timeout_us: 20 * SECOND,
        mission_budget_us: 60 * SECOND,
        max_goals: 5,
        home_goals: 2,
        home_timeout_us: 30 * SECOND,
        ..DeliberationLimits::default()
    }
}

fn script_b() -> [Event<'static>; 10] {
    let t = |s| at(B_START, s);
    [
        Event::Tick { now: t(10) },
        Event::Tick { now: t(20) },
        Event::GoalFailed {
            now: t(25),
            reason: FailReason::NoPath,
        },
        Event::Aisles {
            now: t(30),
            candidates: &AISLES_B,
        },
        Event::GoalFailed {
            now: t(35),
            reason: FailReason::Blocked,
        },
        Event::GoalReached { now: t(40) },
        Event::GoalFailed {
            now: t(50),
            reason: FailReason::Blocked,
        },
        Event::Tick { now: t(65) },
        Event::Tick { now: t(70) },
        Event::Tick { now: t(80) },
    ]
}

fn outcome_code(o: Outcome) -> u8 {
    match o {
        Outcome::AllFound => 0,
        Outcome::NoFrontiers => 1,
        Outcome::AttemptsExhausted => 2,
        Outcome::BudgetExhausted => 3,
        Outcome::SafeStopped => 4,
        Outcome::LocalizationFailed => 5,
        Outcome::Fault => 6,
    }
}

/// A stable name of an outcome, for the text output.
#[must_use]
pub fn outcome_name(o: Option<Outcome>) -> &'static str {
    match o {
        None => "none",
        Some(Outcome::AllFound) => "AllFound",
        Some(Outcome::NoFrontiers) => "NoFrontiers",
        Some(Outcome::AttemptsExhausted) => "AttemptsExhausted",
        Some(Outcome::BudgetExhausted) => "BudgetExhausted",
        Some(Outcome::SafeStopped) => "SafeStopped",
        Some(Outcome::LocalizationFailed) => "LocalizationFailed",
        Some(Outcome::Fault) => "Fault",
    }
}

fn active_code(a: ActiveState) -> (u8, u8) {
    match a {
        ActiveState::Explore => (0, 0),
        ActiveState::AisleFound { aisle } => (1, aisle),
        ActiveState::SearchAisle { aisle } => (2, aisle),
        ActiveState::FinishSearch => (3, 0),
    }
}

fn hash_state(h: &mut Fnv64, s: State) {
    let (kind, a, b, since) = match s {
        State::Explore => (0, 0, 0, 0),
        State::AisleFound { aisle } => (1, aisle, 0, 0),
        State::SearchAisle { aisle } => (2, aisle, 0, 0),
        State::FinishSearch => (3, 0, 0, 0),
        State::SafeStop { resume, since } => {
            let (k, a) = active_code(resume);
            (4, k, a, since.0)
        }
        State::LocalizationLost { resume, since } => {
            let (k, a) = active_code(resume);
            (5, k, a, since.0)
        }
        State::Done {
            outcome,
            returned_home,
        } => (6, outcome_code(outcome), u8::from(returned_home), 0),
    };
    h.u8(kind);
    h.u8(a);
    h.u8(b);
    h.i64(since);
}

fn hash_command(h: &mut Fnv64, c: Option<Command>) {
    let (kind, aisle) = match c {
        None => (255, 0),
        Some(Command::ExploreFrontier) => (0, 0),
        Some(Command::GoToAisleEntrance { aisle }) => (1, aisle),
        Some(Command::TraverseAisle { aisle }) => (2, aisle),
        Some(Command::GoHome) => (3, 0),
        Some(Command::Hold) => (4, 0),
        Some(Command::Stop) => (5, 0),
        Some(Command::RecoverLocalization) => (6, 0),
    };
    h.u8(kind);
    h.u8(aisle);
}

fn hash_machine(h: &mut Fnv64, d: &Deliberation) {
    hash_state(h, d.state());
    hash_command(h, Some(d.command()));
    let (p, r, g, m) = d.variant();
    h.u32(p);
    h.u32(r);
    h.u32(g);
    h.u32(m);
    h.u32(d.max_transitions());
    h.u32(d.remaining());
    h.u32(d.goals_issued());
    h.u16(d.resumes_used());
    h.i64(d.now().0);
    h.bool(d.is_valid());
}

fn run_one(
    h: &mut Fnv64,
    limits: DeliberationLimits,
    query_len: u8,
    start: Timestamp,
    events: &[Event<'_>],
) -> Result<MissionSummary, ScenarioError> {
    let mut d = Deliberation::new(limits, query_len, start).map_err(ScenarioError::Deliberation)?;
    let mut s = MissionSummary {
        steps: 0,
        changes: 0,
        violations: 0,
        initial_bound: d.max_transitions(),
        commands: [Command::Stop; MAX_EVENTS],
        command_count: 0,
        final_state: d.state(),
        goals_issued: 0,
        resumes: 0,
    };
    let push = |s: &mut MissionSummary, c: Command| {
        if let Some(slot) = s.commands.get_mut(s.command_count as usize) {
            *slot = c;
            s.command_count = s.command_count.saturating_add(1);
        }
    };
    push(&mut s, d.command());
    hash_machine(h, &d);
    if !d.is_valid() {
        s.violations = s.violations.saturating_add(1);
    }
    for e in events.iter().take(MAX_EVENTS) {
        let before = d.variant();
        let step = d.step(*e);
        let after = d.variant();
        s.steps = s.steps.saturating_add(1);
        let mut ok = d.is_valid() && step.changed == step.command.is_some();
        if step.changed {
            s.changes = s.changes.saturating_add(1);
            ok &= after < before;
        } else {
            ok &= after == before;
        }
        if let Some(c) = step.command {
            ok &= d.command() == c;
            push(&mut s, c);
        }
        ok &= s.changes <= s.initial_bound;
        if !ok {
            s.violations = s.violations.saturating_add(1);
        }
        h.bool(step.changed);
        hash_command(h, step.command);
        hash_machine(h, &d);
    }
    s.final_state = d.state();
    s.goals_issued = d.goals_issued();
    s.resumes = d.resumes_used();
    Ok(s)
}

/// Runs missions A and B; hashes every step into `h`.
pub fn run(h: &mut Fnv64) -> Result<[MissionSummary; 2], ScenarioError> {
    let a = run_one(
        h,
        DeliberationLimits::default(),
        A_QUERY,
        A_START,
        &script_a(),
    )?;
    let b = run_one(h, limits_b(), 1, B_START, &script_b())?;
    Ok([a, b])
}
