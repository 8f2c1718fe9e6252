//! The mission loop: the paper's architecture (§3, Figure 1) at a fixed 10 Hz control tick,
//! talking only to the robot's devices through [`RobotHost`] (the HAL traits), so the same loop
//! runs on the simulator and on a robot.
//!
//! One tick:
//! 1. poll odometry, text and tag cameras and the lidar; a new scan goes to the filter thread
//!    ([`FilterWorker`]) with the odometry of its time and the text seen since the last scan;
//!    the filter's answer to the previous scan (pose, people, context map) is taken first;
//! 2. the pose estimate is the filter's best pose at its last update composed with the
//!    odometry since;
//! 3. about once a second (and whenever a goal needs it): the costmap from the context map with
//!    the people seen as obstacles, a Dijkstra field from the robot, Aisle Detection (§3.5) and
//!    Eq. (20), the product function (Eq. 1) on each aisle's context, and — when exploring —
//!    Frontier Detection (§3.6.1);
//! 4. Action Deliberation (§3.6) takes the events of the tick and says what to do;
//! 5. the navigator plans (A*) to the current goal and the QP local controller computes the
//!    velocity, which passes the command gate before it reaches the base.
//!
//! The tick's own compute is measured (wall clock) apart from the time spent waiting for the
//! filter thread, which on a robot runs concurrently.

use crate::context_map_file::SavedMap;
use crate::filter_worker::SavedGrid;
use crate::filter_worker::{
    FilterWorker, MAX_BEAMS, MapSnapshot, PendingText, ScanJob, Snapshot, SnapshotOutcome,
    WorkerError,
};
use crate::mcap_recording::Recorder;
use crate::navigation::costmap::{Costmap, CostmapParams};
use crate::navigation::global_planner::{CostField, PlannerParams, plan};
use crate::navigation::local_controller::{ControlStatus, ControllerParams, LocalController};
use crate::search::catalogue::Query;
use crate::search::host::{MissionEvent, RobotHost};
use crate::search::revisit::{RevisitParams, VisitMemory};
use contextslam_core::action_deliberation::{
    AisleCandidate, Command, Deliberation, DeliberationLimits, Event, FailReason, State,
};
use contextslam_core::aisle_detection::{
    Aisle, AisleParams, AisleScratch, AisleTracker, detect_aisles,
};
use contextslam_core::command_gate::{CommandGate, GateLimits, Twist};
use contextslam_core::config::SlamConfig;
use contextslam_core::frontier_detection::{
    Blacklist, Frontier, FrontierParams, detect_frontiers, select_goal,
};
use contextslam_core::planning_grid::PlanningGrid;
use contextslam_core::product_match::aisle_interest;
use contextslam_core::time::Timestamp;
use contextslam_core::{BeamReading, LaserScan, Pose2};
use contextslam_hal::{TagSighting, TextSighting, VelocityCommand};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

/// The control tick (µs): 10 Hz.
pub const TICK_US: i64 = 100_000;
/// How often the planners refresh from the context map (µs).
pub const PLAN_PERIOD_US: i64 = 1_000_000;
/// A goal this near an aisle's entrance is that entrance (m).
const ENTRANCE_MATCH_M: f32 = 0.5;
/// No frontier (and no unread aisle) for this long before exploration is declared over (µs):
/// three planning refreshes, so an aisle just mapped is detected first.
pub const NO_FRONTIERS_CONFIRM_US: i64 = 3 * PLAN_PERIOD_US;
/// Most aisles tracked.
pub const MAX_AISLES: usize = 32;
/// Frontiers the blacklist holds.
pub const BLACKLIST: usize = 64;
/// A goal is reached within this distance (m).
pub const GOAL_TOLERANCE_M: f32 = 0.35;
/// A frontier goal the robot cannot reach is avoided this long (µs).
pub const FRONTIER_BLACKLIST_US: i64 = 60_000_000;
/// No progress toward a goal for this long means it is blocked (µs).
pub const STALL_US: i64 = 25_000_000;
/// An unread aisle whose middle could not be reached is retried after this long (µs).
pub const AISLE_RETRY_US: i64 = 15_000_000;
/// … and given up (counted as read) after this many failed visits.
pub const AISLE_VISIT_TRIES: u8 = 3;
/// Spacing of the points a traverse passes on the aisle's axis (m).
pub const TRAVERSE_STEP_M: f32 = 1.0;
/// A traverse's far end that has moved out along the aisle's axis by more than this (m) since
/// the traverse began is followed (the aisle grew with the map).
pub const TRAVERSE_EXTEND_M: f32 = 0.5;
/// A via point is passed within this distance (m).
pub const VIA_TOLERANCE_M: f32 = 0.6;
/// An aisle's signs count as read once the robot has been this close to its middle (m).
pub const AISLE_VIEW_RADIUS_M: f32 = 1.0;
/// Spacing of the points of the robot's trail, against which aisles are checked as read (m).
pub const TRAIL_SPACING_M: f32 = 0.25;
/// Most points the trail holds; a full trail drops every other point (its spacing doubles).
pub const TRAIL_CAPACITY: usize = 8192;
/// An exploration goal gives way to an unread aisle's middle at most this fraction of its
/// travel time away …
pub const RECONSIDER_RATIO: f32 = 0.5;
/// … and at least this much nearer (s).
pub const RECONSIDER_SAVING_S: f32 = 3.0;
/// A point of an aisle's axis counts as driven past when the trail comes this close (m).
pub const DRIVEN_PAST_M: f32 = 0.5;
/// Consecutive failed plans before the goal is reported unreachable.
pub const PLAN_FAILURES: u32 = 4;

/// Everything the loop is configured with.
#[derive(Clone, Debug)]
pub struct MissionConfig {
    /// The filter.
    pub slam: SlamConfig,
    /// The filter's seed.
    pub seed: u64,
    /// Weight scans by the leg detector.
    pub legs: bool,
    /// Action deliberation's limits.
    pub limits: DeliberationLimits,
    /// The command gate.
    pub gate: GateLimits,
    /// The local controller.
    pub controller: ControllerParams,
    /// The costmap.
    pub costmap: CostmapParams,
    /// The global planner.
    pub planner: PlannerParams,
    /// Aisle detection.
    pub aisles: AisleParams,
    /// Frontier detection.
    pub frontiers: FrontierParams,
    /// The product function's φ_min.
    pub phi_min: f32,
    /// The robot's start (home) pose in the map frame.
    pub home: Pose2,
    /// A saved context map to start from (the second visit); `None`: a blind search.
    pub prior: Option<Arc<SavedMap>>,
    /// Where the robot starts in the map frame when that is not home (found by global
    /// relocalization in `prior`); `None`: at home.
    pub start: Option<Pose2>,
    /// How the second visit checks the saved map.
    pub revisit: RevisitParams,
}

impl MissionConfig {
    /// The one configuration every search uses: the modules' defaults, the given filter
    /// configuration, seed and home.
    #[must_use]
    pub fn standard(slam: SlamConfig, seed: u64, legs: bool, home: Pose2) -> Self {
        MissionConfig {
            slam,
            seed,
            legs,
            limits: DeliberationLimits::default(),
            gate: GateLimits::default(),
            // The global planner already keeps the path off walls (costmap inflation); the
            // controller's soft margin to static points is kept below the clearance its
            // paths give at shelf corners (≈ 0.45 m from the centre), or it stops short of a
            // corner it must pass. People keep the controller's full distance.
            controller: ControllerParams {
                safety_distance_m: STATIC_SAFETY_M,
                ..ControllerParams::default()
            },
            costmap: CostmapParams::default(),
            planner: PlannerParams::default(),
            aisles: AisleParams::default(),
            frontiers: FrontierParams::default(),
            phi_min: DEFAULT_PHI_MIN,
            home,
            prior: None,
            start: None,
            revisit: RevisitParams::default(),
        }
    }
}

/// Candidates up to which the second visit's tour is planned over every order (6! = 720).
pub const TOUR_EXHAUSTIVE: usize = 6;

/// Calls `visit` with every order of `items[k..]` (Heap's recursion; `items.len() − k` levels).
fn permute(items: &mut [usize], k: usize, visit: &mut impl FnMut(&[usize])) {
    if k + 1 >= items.len() {
        visit(items);
        return;
    }
    for i in k..items.len() {
        items.swap(k, i);
        permute(items, k + 1, visit);
        items.swap(k, i);
    }
}

/// How far outside an aisle's corridor a remembered tag still belongs to it (m).
pub const REMEMBERED_TAG_MARGIN_M: f32 = 0.3;

/// The local controller's soft margin to static obstacle points, beyond the footprint (m).
pub const STATIC_SAFETY_M: f32 = 0.15;

/// The product function's φ_min (see `contextslam_core::product_match`).
pub const DEFAULT_PHI_MIN: f32 = 0.7;

/// What the loop measured and decided.
#[derive(Clone, Debug, Default)]
pub struct MissionOutcome {
    /// The terminal state's name.
    pub terminal_state: String,
    /// Returned home.
    pub returned_home: bool,
    /// Items found by the robot's own account: (item, time s).
    pub found: Vec<(usize, f64)>,
    /// Ticks run.
    pub ticks: u64,
    /// Laser scans the lidar delivered to the loop.
    pub scans: u64,
    /// Compute of every tick (ms), waiting for the filter excluded.
    pub tick_ms: Vec<f64>,
    /// Ticks that took a filter answer with a new map, their compute (ms) — reported apart.
    pub map_tick_ms: Vec<f64>,
    /// Time spent waiting for the filter thread (ms), per wait.
    pub filter_wait_ms: Vec<f64>,
    /// The filter's own compute per update (ms).
    pub filter_update_ms: Vec<f64>,
    /// Ticks whose compute exceeded the tick period.
    pub deadline_misses: u64,
    /// The estimated path, one pose per tick: (time µs, pose).
    pub estimate: Vec<(i64, Pose2)>,
    /// The last context map.
    pub map: Option<Arc<MapSnapshot>>,
    /// The aisles at the end, with the strings associated with each (Eq. 20).
    pub aisles: Vec<AisleReport>,
    /// Navigation goals by kind: frontier, aisle entrance, traverse, home.
    pub goals: [u32; 4],
    /// Plans that failed.
    pub plan_failures: u64,
    /// Plans of an aisle traverse that went round (the aisle blocked: re-planned around).
    pub detours: u64,
    /// QP solves that ended in braking.
    pub brakes: u64,
    /// Recoveries from a controller stuck before its path.
    pub recoveries: u64,
    /// Gate interventions that zeroed the command.
    pub gate_stops: u64,
    /// Final speed command (m/s, rad/s).
    pub last_command: (f32, f32),
    /// Device errors seen (first few).
    pub device_errors: Vec<String>,
    /// The filter's final map at full resolution.
    pub final_map: Option<crate::map_output::OccupancyImage>,
    /// One row per tick: what the robot believed and did.
    pub trace: Vec<TraceRow>,
    /// The best particle's grid and landmarks at the end, for the saved map.
    pub grid: SavedGrid,
    /// (particle, landmark) pairs the revisions removed from the filter.
    pub removed_landmarks: usize,
    /// What this visit confirmed and contradicted of the saved map.
    pub visit: VisitMemory,
}

/// One tick of the mission trace (`trace.csv`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct TraceRow {
    /// Time from the start (s).
    pub t_s: f64,
    /// The deliberation state.
    pub state: &'static str,
    /// The estimated pose.
    pub x: f32,
    /// The estimated pose.
    pub y: f32,
    /// The estimated pose.
    pub theta: f32,
    /// The goal being driven to, if any.
    pub goal_x: Option<f32>,
    /// The goal being driven to, if any.
    pub goal_y: Option<f32>,
    /// What the controller asked for (m/s, rad/s).
    pub asked_v: f32,
    /// What the controller asked for.
    pub asked_w: f32,
    /// What the gate let through.
    pub sent_v: f32,
    /// What the gate let through.
    pub sent_w: f32,
    /// The controller's status.
    pub control: String,
    /// The gate's reasons (bits, see `GateReasons`).
    pub gate: u8,
    /// People seen.
    pub people: usize,
}

/// One aisle as reported.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AisleReport {
    /// Its number (order of detection).
    pub number: u16,
    /// End points of its axis (m).
    pub axis: [[f32; 2]; 2],
    /// Width (m).
    pub width_m: f32,
    /// Entrances (m).
    pub entrances: [[f32; 2]; 2],
    /// Strings associated with it (Eq. 20).
    pub context: Vec<String>,
    /// The list items its context matches (Eq. 1).
    pub interest: Vec<String>,
}

/// Why the loop stopped early.
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The configuration is invalid.
    #[error("mission configuration: {0}")]
    Config(String),
    /// The filter failed.
    #[error(transparent)]
    Filter(#[from] WorkerError),
}

/// The navigation goal being driven to.
#[derive(Clone, Copy, Debug, PartialEq)]
enum GoalKind {
    Frontier,
    Entrance,
    Traverse,
    Home,
}

#[derive(Clone, Debug)]
struct Goal {
    kind: GoalKind,
    point: [f32; 2],
    /// Points to pass on the way, in order (a traverse follows the aisle's axis).
    via: VecDeque<[f32; 2]>,
    path: Vec<[f32; 2]>,
    /// Length of the last plan to the current target (m): progress is measured along the
    /// way, so a detour round a blocked aisle is not taken for a stall.
    plan_length: Option<f32>,
    planned_at: i64,
    plan_failures: u32,
    best_distance: f32,
    progress_at: i64,
    /// An aisle entrance goal has switched to the aisle's other end (once).
    other_end_tried: bool,
}

fn distance(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Where the robot has been: a point each time it is `spacing` from the last one kept.
///
/// Invariant: at most `capacity` points (≥ 2), all finite. A full trail drops every other
/// point (the first is kept), so memory stays bounded and the trail still covers the whole
/// path: with steps of at most `s` between pushes and `h` halvings so far, every point pushed
/// lies within `spacing + (2^h − 1)(spacing + s)` of a kept one ([`Trail::halvings`]).
#[derive(Clone, Debug)]
struct Trail {
    points: Vec<[f32; 2]>,
    spacing: f32,
    capacity: usize,
    halvings: u32,
}

impl Trail {
    fn new(spacing: f32, capacity: usize) -> Trail {
        Trail {
            points: Vec::new(),
            spacing,
            capacity: capacity.max(2),
            halvings: 0,
        }
    }

    /// Adds `p` when it is `spacing` or more from the last point kept; a non-finite point is
    /// ignored.
    fn push(&mut self, p: [f32; 2]) {
        if !(p[0].is_finite() && p[1].is_finite())
            || self
                .points
                .last()
                .is_some_and(|q| distance(*q, p) < self.spacing)
        {
            return;
        }
        if self.points.len() >= self.capacity {
            let mut keep = false;
            self.points.retain(|_| {
                keep = !keep;
                keep
            });
            self.halvings = self.halvings.saturating_add(1);
        }
        self.points.push(p);
    }

    /// True when a kept point lies within `radius` of `c`.
    fn passes_within(&self, c: [f32; 2], radius: f32) -> bool {
        self.points.iter().any(|p| distance(*p, c) < radius)
    }

    /// How many times the full trail dropped every other point.
    #[cfg(test)]
    fn halvings(&self) -> u32 {
        self.halvings
    }

    /// True when the invariant holds.
    #[cfg(test)]
    fn is_valid(&self) -> bool {
        self.points.len() <= self.capacity
            && self
                .points
                .iter()
                .all(|p| p[0].is_finite() && p[1].is_finite())
    }
}

/// The loop's state between ticks.
struct Loop<'q> {
    config: MissionConfig,
    query: &'q Query,
    worker: FilterWorker,
    deliberation: Deliberation,
    gate: CommandGate,
    controller: LocalController,
    tracker: AisleTracker<MAX_AISLES>,
    scratch: Box<AisleScratch>,
    blacklist: Blacklist<BLACKLIST>,
    odometry: VecDeque<(i64, Pose2)>,
    last_lidar: Option<Timestamp>,
    last_odometry: Option<Timestamp>,
    raw_scan: Option<Box<LaserScan<MAX_BEAMS>>>,
    pending_texts: Vec<PendingText>,
    snapshot: Option<Snapshot>,
    map: Option<Arc<MapSnapshot>>,
    costmap: Option<Costmap>,
    field: Option<CostField>,
    frontier_labels: Vec<u32>,
    frontier_queue: Vec<u32>,
    frontiers: Vec<Frontier>,
    /// Where the robot has been (see `aisle_read`).
    trail: Trail,
    /// Per aisle (tracker index): given up as unreachable after [`AISLE_VISIT_TRIES`].
    aisle_given_up: Vec<bool>,
    /// Per aisle (tracker index): the interest kept from signs and remembered tags, the items
    /// whose evidence there was withdrawn since (see `refresh_planning`), and the interest
    /// last sent to Action Deliberation.
    kept_interest: Vec<u32>,
    withdrawn: Vec<u32>,
    sent_interest: Vec<u32>,
    aisle_visit_failures: Vec<u8>,
    planned_at: i64,
    command: Option<Command>,
    goal: Option<Goal>,
    unhealthy_updates: u32,
    healthy: bool,
    stale: bool,
    velocity: (f32, f32),
    last_control: String,
    stuck: StuckWatch,
    recover_until: i64,
    /// Since when exploration has found no goal (µs), while that is being confirmed.
    no_frontiers_since: Option<i64>,
    outcome: MissionOutcome,
    start_us: i64,
    memory: VisitMemory,
}

impl Loop<'_> {
    fn pose(&self) -> Pose2 {
        let Some(s) = &self.snapshot else {
            return self.config.start.unwrap_or(self.config.home);
        };
        let Some(&(_, odo)) = self.odometry.back() else {
            return s.pose_at_update;
        };
        let delta = s.odometry_at_update.inverse().compose(&odo);
        s.pose_at_update.compose(&delta)
    }

    fn odometry_at(&self, t: i64) -> Option<Pose2> {
        let mut before = None;
        for &(ti, p) in self.odometry.iter().rev() {
            if ti <= t {
                before = Some((ti, p));
                break;
            }
        }
        let after = self.odometry.iter().find(|(ti, _)| *ti >= t).copied();
        match (before, after) {
            (Some((t0, p0)), Some((t1, p1))) if t1 > t0 => {
                let f = (t - t0) as f32 / (t1 - t0) as f32;
                let d = p0.inverse().compose(&p1);
                Some(p0.compose(&Pose2::new(d.x * f, d.y * f, d.theta * f)))
            }
            (Some((_, p)), _) | (None, Some((_, p))) => Some(p),
            (None, None) => None,
        }
    }
}

/// Runs the search for `query` on `host` until Action Deliberation reaches a terminal state
/// (or `max_ticks` ticks pass, a safety net the deliberation's own budget stays inside).
///
/// # Errors
/// [`MissionError`] when the configuration is invalid or the filter fails.
pub fn run_mission<H: RobotHost>(
    host: &mut H,
    config: MissionConfig,
    query: &Query,
    max_ticks: u64,
    progress: &indicatif::ProgressBar,
) -> Result<MissionOutcome, MissionError> {
    run_mission_recorded(host, config, query, max_ticks, progress, None)
}

/// [`run_mission`], recording what the loop saw and decided into `recorder` (see
/// [`crate::mcap_recording`]): each scan, the map (at most once a second), the pose every
/// tick, people, aisles, the plan and the state, and the estimated path at the end. The
/// recorder only observes: the mission runs the same with and without it.
///
/// # Errors
/// [`MissionError`] when the configuration is invalid or the filter fails (a recording that
/// fails does not stop the mission: [`Recorder::finish`] reports it).
pub fn run_mission_recorded<H: RobotHost>(
    host: &mut H,
    config: MissionConfig,
    query: &Query,
    max_ticks: u64,
    progress: &indicatif::ProgressBar,
    mut recorder: Option<&mut Recorder>,
) -> Result<MissionOutcome, MissionError> {
    let geometry = host.geometry();
    let start = host.now();
    let worker = FilterWorker::start(
        config.slam,
        geometry,
        config.start.unwrap_or(config.home),
        config.seed,
        config.legs,
        config.prior.clone(),
    )?;
    let memory = VisitMemory::new(config.prior.as_deref(), config.revisit);
    let deliberation = Deliberation::new(config.limits, query.len() as u8, start)
        .map_err(|e| MissionError::Config(format!("action deliberation: {e:?}")))?;
    let gate = CommandGate::new(config.gate)
        .map_err(|e| MissionError::Config(format!("command gate: {e:?}")))?;
    let controller = LocalController::new(config.controller.clone())
        .map_err(|e| MissionError::Config(format!("local controller: {e}")))?;
    let mut lp = Loop {
        query,
        worker,
        deliberation,
        gate,
        controller,
        tracker: AisleTracker::new(),
        scratch: Box::new(AisleScratch::new()),
        blacklist: Blacklist::new(),
        odometry: VecDeque::new(),
        last_lidar: None,
        last_odometry: None,
        raw_scan: None,
        pending_texts: Vec::new(),
        snapshot: None,
        map: None,
        costmap: None,
        field: None,
        frontier_labels: Vec::new(),
        frontier_queue: Vec::new(),
        frontiers: Vec::new(),
        trail: Trail::new(TRAIL_SPACING_M, TRAIL_CAPACITY),
        aisle_given_up: Vec::new(),
        kept_interest: Vec::new(),
        withdrawn: Vec::new(),
        sent_interest: Vec::new(),
        aisle_visit_failures: Vec::new(),
        planned_at: i64::MIN / 2,
        command: None,
        goal: None,
        unhealthy_updates: 0,
        healthy: true,
        stale: false,
        velocity: (0.0, 0.0),
        last_control: String::new(),
        stuck: StuckWatch::default(),
        recover_until: i64::MIN / 2,
        no_frontiers_since: None,
        outcome: MissionOutcome::default(),
        start_us: start.micros(),
        memory,
        config,
    };
    let mut readings = vec![BeamReading::NoReturn; MAX_BEAMS];
    let mut texts = vec![TextSighting::default(); 256];
    let mut tags = vec![
        TagSighting {
            id: 0,
            measurement: contextslam_core::context_ekf::RangeBearing {
                range: 1.0,
                bearing: 0.0,
                sigma_range: 1.0,
                sigma_bearing: 1.0
            },
            stamp: Timestamp(0)
        };
        64
    ];
    // The machine's first command (Begin Exploration) is issued at its creation.
    lp.command = Some(lp.deliberation.command());
    let mut last_state = "";
    // Bounded by `max_ticks`.
    for tick in 0..max_ticks {
        let t_tick = Timestamp(lp.start_us + (tick as i64 + 1) * TICK_US);
        host.wait_until(t_tick);
        let now = host.now();
        let t0 = Instant::now();
        let mut waited = std::time::Duration::ZERO;
        let mut new_map = false;

        // 1. Devices.
        match host.poll_odometry() {
            Ok(Some(o)) => {
                lp.odometry.push_back((o.stamp.micros(), o.pose));
                while lp.odometry.len() > 200 {
                    lp.odometry.pop_front();
                }
                lp.last_odometry = Some(o.stamp);
            }
            Ok(None) => {}
            Err(e) => device_error(&mut lp.outcome, "base", &e),
        }
        match host.poll_texts(&mut texts) {
            Ok(p) => {
                let here = lp.pose();
                let mut revisions = Vec::new();
                for s in texts.iter().take(p.written) {
                    revisions.extend(lp.memory.record_text(
                        s.text.as_str(),
                        point_seen(&here, &s.measurement),
                        [here.x, here.y],
                        s.stamp.micros(),
                    ));
                    if let Some(odometry) = lp.odometry_at(s.stamp.micros()) {
                        lp.pending_texts.push(PendingText {
                            text: s.text.as_str().to_owned(),
                            measurement: s.measurement,
                            stamp: s.stamp.micros(),
                            odometry,
                        });
                    }
                }
                // Weakened is evidence enough against a remembered product: the sign over it
                // reads other strings now, and the signs still lead to it if it is there.
                for r in &revisions {
                    lp.forget_products_under(&r.text, r.near);
                }
                if !revisions.is_empty() {
                    lp.worker.revise_landmarks(revisions)?;
                }
            }
            Err(e) => device_error(&mut lp.outcome, "text camera", &e),
        }
        let mut found_items = Vec::new();
        let mut tags_seen = Vec::new();
        match host.poll_tags(&mut tags) {
            Ok(p) => {
                let here = lp.pose();
                for s in tags.iter().take(p.written) {
                    tags_seen.push((
                        s.id,
                        point_seen(&here, &s.measurement),
                        query.tag_product(s.id).unwrap_or_default(),
                    ));
                    let remaining = lp.deliberation.remaining();
                    for item in query.items_satisfied_by_tag(s.id) {
                        if remaining & (1u32 << item) != 0 && !found_items.contains(&item) {
                            found_items.push(item);
                            let time_s = (now.micros() - lp.start_us) as f64 * 1e-6;
                            lp.outcome.found.push((item, time_s));
                            host.notify(&MissionEvent::ProductFound {
                                item,
                                tag: s.id,
                                product: query.tag_product(s.id).unwrap_or_default(),
                                time_s,
                            });
                        }
                    }
                }
            }
            Err(e) => device_error(&mut lp.outcome, "tag camera", &e),
        }
        match host.poll_scan(&mut readings) {
            Ok(Some(header)) => {
                let t = header.stamp.micros();
                let beams = readings.get(..header.beams).unwrap_or(&[]);
                lp.outcome.scans += 1;
                if let Some(r) = recorder.as_deref_mut() {
                    r.scan(t, &geometry, beams);
                }
                lp.last_lidar = Some(header.stamp);
                lp.raw_scan = LaserScan::<MAX_BEAMS>::new(header.stamp, geometry, beams, None)
                    .ok()
                    .map(Box::new);
                if lp.worker.is_pending() {
                    let w0 = Instant::now();
                    let answer = lp.worker.collect()?;
                    waited += w0.elapsed();
                    if let Some(s) = answer {
                        new_map |= lp.apply_snapshot(s);
                    }
                }
                if let Some(odometry) = lp.odometry_at(t) {
                    lp.worker.submit(ScanJob {
                        stamp: t,
                        readings: beams.to_vec(),
                        odometry,
                        texts: std::mem::take(&mut lp.pending_texts),
                    })?;
                }
            }
            Ok(None) => {}
            Err(e) => device_error(&mut lp.outcome, "lidar", &e),
        }
        let pose = lp.pose();
        for (tag, at) in lp
            .memory
            .record_tick(pose, TICK_US as f64 * 1e-6, &tags_seen)
        {
            let items = query
                .items_satisfied_by_tag(tag)
                .into_iter()
                .fold(0u32, |m, i| m | (1u32 << i));
            lp.withdraw(items, |a| a.distance_to(at) < REMEMBERED_TAG_MARGIN_M);
        }
        lp.outcome.estimate.push((now.micros(), pose));
        lp.trail.push([pose.x, pose.y]);
        if let Some(r) = recorder.as_deref_mut() {
            if new_map && let Some(m) = &lp.map {
                r.map(now.micros(), m);
            }
            r.transform(now.micros(), pose);
            if let Some(s) = &lp.snapshot {
                r.people(now.micros(), &s.people);
            }
        }

        // 2. Events for Action Deliberation.
        let mut events: Vec<Event<'_>> = Vec::new();
        let stale = lp
            .last_lidar
            .is_none_or(|t| now.micros() - t.micros() > lp.config.gate.lidar_timeout_us as i64)
            || lp.last_odometry.is_none_or(|t| {
                now.micros() - t.micros() > lp.config.gate.odometry_timeout_us as i64
            });
        // Give the devices their first second before calling them stale.
        let stale = stale && now.micros() - lp.start_us > 1_000_000;
        if stale != lp.stale {
            lp.stale = stale;
            events.push(if stale {
                Event::SensorsStale { now }
            } else {
                Event::SensorsFresh { now }
            });
        }
        let healthy = lp.unhealthy_updates < 5;
        if healthy != lp.healthy {
            lp.healthy = healthy;
            events.push(Event::Localization { now, healthy });
        }
        for &item in &found_items {
            events.push(Event::ProductFound {
                now,
                item: item as u8,
            });
        }
        let candidates = if (new_map && now.micros() - lp.planned_at >= PLAN_PERIOD_US)
            || lp.costmap.is_none()
        {
            lp.refresh_planning(now, pose)
        } else {
            None
        };
        if candidates.is_some() {
            lp.reconsider_exploration(now, pose);
        }
        if let Some(c) = &candidates {
            events.push(Event::Aisles {
                now,
                candidates: c.as_slice(),
            });
        }
        // Navigation progress.
        if let Some(ev) = lp.check_goal(now, pose) {
            events.push(ev);
        }
        events.push(Event::Tick { now });
        let commands = deliberate(&mut lp.deliberation, events);
        drop(candidates);
        for c in commands {
            lp.begin(c, now, pose);
        }
        // Exploration without a goal asks for one (at the start, once the map exists; after
        // a frontier was reached or blacklisted).
        if matches!(lp.command, Some(Command::ExploreFrontier))
            && lp.goal.is_none()
            && lp.map.is_some()
        {
            lp.begin(Command::ExploreFrontier, now, pose);
        }
        let name = state_name(&lp.deliberation.state());
        if let Some(r) = recorder.as_deref_mut() {
            // After this tick's planning refresh and deliberation: the aisles and the state
            // the motion below acts on (each written only when it changed).
            r.aisles(now.micros(), lp.tracker.aisles());
            r.state(now.micros(), name);
        }
        if name != last_state {
            last_state = name;
            host.notify(&MissionEvent::State(name));
            progress.set_message(format!(
                "{name}, {} of {} found",
                query.len() - lp.deliberation.remaining().count_ones() as usize,
                query.len()
            ));
        }
        if tick % 10 == 0 {
            progress.set_position((now.micros() - lp.start_us).max(0) as u64 / 1_000_000);
        }

        // 3. Motion.
        let twist = lp.motion(now, pose);
        let out = lp.gate.apply(
            now,
            twist,
            lp.last_lidar,
            lp.last_odometry,
            lp.raw_scan.as_deref(),
        );
        if out.twist.linear_mps == 0.0
            && out.twist.angular_rps == 0.0
            && (twist.linear_mps != 0.0 || twist.angular_rps != 0.0)
        {
            lp.outcome.gate_stops += 1;
        }
        lp.velocity = (out.twist.linear_mps, out.twist.angular_rps);
        if let Some(r) = recorder.as_deref_mut() {
            // The path `motion` drove on (re-planned at most once a second; written when it
            // changed; empty without a goal).
            r.plan(
                now.micros(),
                lp.goal.as_ref().map_or(&[], |g| g.path.as_slice()),
            );
        }
        lp.outcome.trace.push(TraceRow {
            t_s: (now.micros() - lp.start_us) as f64 * 1e-6,
            state: name,
            x: pose.x,
            y: pose.y,
            theta: pose.theta,
            goal_x: lp.goal.as_ref().map(|g| g.point[0]),
            goal_y: lp.goal.as_ref().map(|g| g.point[1]),
            asked_v: twist.linear_mps,
            asked_w: twist.angular_rps,
            sent_v: out.twist.linear_mps,
            sent_w: out.twist.angular_rps,
            control: lp.last_control.clone(),
            gate: out.reasons.bits(),
            people: lp.snapshot.as_ref().map_or(0, |s| s.people.len()),
        });
        lp.outcome.last_command = lp.velocity;
        if let Err(e) = host.send_velocity(VelocityCommand {
            linear_mps: out.twist.linear_mps,
            angular_rps: out.twist.angular_rps,
        }) {
            device_error(&mut lp.outcome, "base", &e);
        }
        let ms = (t0.elapsed().saturating_sub(waited)).as_secs_f64() * 1e3;
        lp.outcome.ticks += 1;
        if ms > TICK_US as f64 * 1e-3 {
            lp.outcome.deadline_misses += 1;
        }
        if new_map {
            lp.outcome.map_tick_ms.push(ms);
        } else {
            lp.outcome.tick_ms.push(ms);
        }
        if waited > std::time::Duration::ZERO {
            lp.outcome.filter_wait_ms.push(waited.as_secs_f64() * 1e3);
        }
        if lp.deliberation.is_terminal() {
            break;
        }
    }
    // Come to rest: a stop command every tick for a second (the base decelerates at its own
    // limit; a real base holds the last command, so it is repeated).
    let end = host.now().micros();
    for k in 1..=10 {
        let _ = host.send_velocity(VelocityCommand::STOP);
        host.wait_until(Timestamp(end + k * TICK_US));
    }
    lp.outcome.last_command = (0.0, 0.0);
    lp.outcome.terminal_state = state_name(&lp.deliberation.state()).to_owned();
    lp.outcome.returned_home = matches!(
        lp.deliberation.state(),
        State::Done {
            returned_home: true,
            ..
        }
    );
    lp.outcome.map = lp.map.clone();
    lp.outcome.aisles = lp.aisle_reports();
    if let Some(r) = recorder {
        r.trajectory(host.now().micros(), &lp.outcome.estimate);
    }
    let last = lp.worker.final_map()?;
    lp.outcome.final_map = last.map;
    lp.outcome.grid = last.grid;
    lp.outcome.removed_landmarks = last.removed_landmarks;
    lp.outcome.visit = lp.memory;
    Ok(lp.outcome)
}

/// The map-frame point seen at `z` from `pose`.
fn point_seen(pose: &Pose2, z: &contextslam_core::context_ekf::RangeBearing) -> [f32; 2] {
    let a = pose.theta + z.bearing;
    [pose.x + z.range * a.cos(), pose.y + z.range * a.sin()]
}

fn device_error(outcome: &mut MissionOutcome, device: &str, e: &impl std::fmt::Debug) {
    if outcome.device_errors.len() < 20 {
        outcome.device_errors.push(format!("{device}: {e:?}"));
    }
}

/// A short name of a deliberation state.
#[must_use]
pub fn state_name(state: &State) -> &'static str {
    match state {
        State::Explore => "explore",
        State::AisleFound { .. } => "aisle found",
        State::SearchAisle { .. } => "search aisle",
        State::FinishSearch => "finish search",
        State::SafeStop { .. } => "safe stop",
        State::LocalizationLost { .. } => "localization lost",
        State::Done { outcome, .. } => outcome_name(*outcome),
    }
}

fn outcome_name(o: contextslam_core::action_deliberation::Outcome) -> &'static str {
    use contextslam_core::action_deliberation::Outcome as O;
    match o {
        O::AllFound => "done: all found",
        O::NoFrontiers => "done: no frontiers left",
        O::AttemptsExhausted => "done: attempts exhausted",
        O::BudgetExhausted => "done: budget exhausted",
        O::SafeStopped => "done: safe stop",
        O::LocalizationFailed => "done: localization failed",
        O::Fault => "done: fault",
    }
}

impl Loop<'_> {
    /// Takes the filter's answer; true when it carried a new map.
    fn apply_snapshot(&mut self, s: Snapshot) -> bool {
        let mut new_map = false;
        if matches!(s.outcome, SnapshotOutcome::Updated) {
            self.outcome
                .filter_update_ms
                .push(s.compute_us as f64 * 1e-3);
            if s.match_failure_fraction > 0.8 {
                self.unhealthy_updates += 1;
            } else {
                self.unhealthy_updates = 0;
            }
        }
        if let Some(m) = &s.map {
            self.map = Some(Arc::clone(m));
            new_map = true;
        }
        self.snapshot = Some(s);
        new_map
    }

    fn people(&self) -> Vec<[f32; 2]> {
        self.snapshot
            .as_ref()
            .map(|s| s.people.clone())
            .unwrap_or_default()
    }

    /// Costmap, Dijkstra field and aisles from the current map; returns the aisle candidates.
    fn refresh_planning(&mut self, now: Timestamp, pose: Pose2) -> Option<Vec<AisleCandidate>> {
        self.planned_at = now.micros();
        let people = self.people();
        let map = self.map.clone()?;
        let (costmap, aisles_found) = {
            let grid = PlanningGrid::new(
                &map.cells,
                map.width,
                map.height,
                map.resolution,
                map.origin,
            )
            .ok()?;
            let costmap = Costmap::build(&grid, &people, &self.config.costmap).ok()?;
            let mut found = [Aisle::default(); MAX_AISLES];
            let n = detect_aisles(&grid, &self.config.aisles, &mut *self.scratch, &mut found)
                .unwrap_or(0);
            (costmap, found.into_iter().take(n).collect::<Vec<_>>())
        };
        self.tracker.update(&aisles_found);
        let field = CostField::from_start(&costmap, [pose.x, pose.y], &self.config.planner).ok();
        self.costmap = Some(costmap);
        self.field = field;
        let remaining = self.deliberation.remaining();
        // Items whose products the saved map places in an aisle: that place, more specific
        // than any sign, is where they are looked for; the signs lead to them again only once
        // the place turns out wrong (forgotten, see `revisit`).
        let remembered: Vec<u32> = self
            .tracker
            .aisles()
            .iter()
            .map(|a| self.remembered_interest(a, remaining))
            .collect();
        let placed = remembered.iter().fold(0u32, |m, r| m | r);
        let interests: Vec<u32> = self
            .tracker
            .aisles()
            .iter()
            .zip(&remembered)
            .map(|(aisle, here)| {
                let context = self.aisle_context(aisle);
                (aisle_interest(
                    self.query.items(),
                    context.iter().map(String::as_str),
                    remaining,
                    self.config.phi_min,
                ) & !placed)
                    | here
            })
            .collect();
        // An aisle keeps the interest it was sent until its evidence is withdrawn: a sign's
        // landmark drifting a few centimetres out of Eq. (20)'s reach, or a particle with a
        // string not yet read becoming the best, must not make the robot leave an aisle it is
        // searching. What withdraws it: a string over the aisle weakened or removed by the
        // second visit's checks, a remembered product not where the map put it.
        let n = interests.len();
        for v in [
            &mut self.kept_interest,
            &mut self.withdrawn,
            &mut self.sent_interest,
        ] {
            v.resize(n.max(v.len()), 0);
        }
        let interests: Vec<u32> = interests
            .iter()
            .zip(self.kept_interest.iter().zip(&self.withdrawn))
            .map(|(now, (kept, gone))| (now | (kept & !gone)) & remaining)
            .collect();
        for ((kept, gone), now) in self
            .kept_interest
            .iter_mut()
            .zip(self.withdrawn.iter_mut())
            .zip(&interests)
        {
            *kept = *now;
            *gone = 0;
        }
        // Items no sign and no remembered tag places anywhere: in a store changed since the
        // map was saved (signs swapped or repainted), their category may be on a sign this
        // visit has not checked yet, so each aisle with such a sign is of interest for them —
        // a surer lead than the map's frontiers, which a saved map has few of. A first visit
        // has nothing unchecked.
        let orphans = remaining & !interests.iter().fold(placed, |m, i| m | i);
        let reach = self.config.aisles.min_width_m * 0.5;
        let mut candidates = Vec::new();
        let mut cleared = Vec::new();
        for (index, (aisle, &interest)) in self.tracker.aisles().iter().zip(&interests).enumerate()
        {
            let unchecked =
                orphans != 0 && self.memory.unchecked_in(|p| aisle.distance_to(p) < reach); // Eq. (20)
            // Orphans' interest lasts while the sign is unchecked: it is not kept.
            let interest = interest | if unchecked { orphans } else { 0 };
            let sent = self.sent_interest.get(index).copied().unwrap_or(0);
            if let Some(s) = self.sent_interest.get_mut(index) {
                *s = interest;
            }
            if interest == 0 {
                // Sent as such once it was withdrawn: Action Deliberation keeps an aisle's
                // last interest until told otherwise, and would search an aisle whose sign
                // turned out to name nothing of the list.
                if sent != 0 {
                    cleared.push(AisleCandidate {
                        aisle: index as u8,
                        interest: 0,
                        travel_time_s: f32::INFINITY,
                    });
                }
                continue;
            }
            let travel = self.aisle_access(aisle, [pose.x, pose.y]).1;
            candidates.push(AisleCandidate {
                aisle: index as u8,
                interest,
                travel_time_s: travel,
            });
        }
        if self.config.prior.is_some() {
            self.plan_tour(&mut candidates);
        }
        candidates.extend(cleared);
        Some(candidates)
    }

    /// The second visit knows every aisle of interest at once, so it plans the round: each
    /// candidate's travel time becomes the time of the shortest tour that starts with it,
    /// visits the other candidates and ends at home (the tail at straight-line distance ÷ top
    /// speed, between the remembered products of each aisle, or its entrance), and Action
    /// Deliberation's least-time choice takes the tour's first aisle. A first visit finds
    /// aisles one at a time; there the greedy choice is all there is.
    ///
    /// Exhaustive over orders for up to [`TOUR_EXHAUSTIVE`] candidates, else nearest-next.
    fn plan_tour(&self, candidates: &mut [AisleCandidate]) {
        let remaining = self.deliberation.remaining();
        let sites: Vec<[f32; 2]> = candidates
            .iter()
            .map(|c| {
                let Some(a) = self.tracker.aisles().get(usize::from(c.aisle)) else {
                    return [f32::NAN; 2];
                };
                let at = self.remembered_in(a, remaining);
                if at.is_empty() {
                    a.entrances[0]
                } else {
                    let n = at.len() as f32;
                    [
                        at.iter().map(|p| p[0]).sum::<f32>() / n,
                        at.iter().map(|p| p[1]).sum::<f32>() / n,
                    ]
                }
            })
            .collect();
        let home = [self.config.home.x, self.config.home.y];
        let speed = self.config.controller.max_linear_mps.max(0.05);
        let tail = |from: usize, rest: &[usize]| -> f32 {
            let mut best = f32::INFINITY;
            let mut order: Vec<usize> = rest.to_vec();
            let leg = |a: [f32; 2], b: [f32; 2]| distance(a, b) / speed;
            let length = |order: &[usize]| {
                let mut t = 0.0;
                let mut at = sites[from];
                for &k in order {
                    t += leg(at, sites[k]);
                    at = sites[k];
                }
                t + leg(at, home)
            };
            if order.len() <= TOUR_EXHAUSTIVE {
                permute(&mut order, 0, &mut |o| best = best.min(length(o)));
            } else {
                // Nearest next.
                let mut left = order.clone();
                let mut seq = Vec::new();
                let mut at = sites[from];
                while !left.is_empty() {
                    let (i, _) = left
                        .iter()
                        .enumerate()
                        .min_by(|a, b| {
                            distance(at, sites[*a.1]).total_cmp(&distance(at, sites[*b.1]))
                        })
                        .unwrap_or((0, &0));
                    let k = left.swap_remove(i);
                    at = sites[k];
                    seq.push(k);
                }
                best = length(&seq);
            }
            best
        };
        let tours: Vec<f32> = (0..candidates.len())
            .map(|c| {
                let rest: Vec<usize> = (0..candidates.len()).filter(|&k| k != c).collect();
                candidates[c].travel_time_s + tail(c, &rest)
            })
            .collect();
        for (c, t) in candidates.iter_mut().zip(tours) {
            if t.is_finite() {
                c.travel_time_s = t;
            }
        }
    }

    fn aisle_context(&self, aisle: &contextslam_core::aisle_detection::Aisle) -> Vec<String> {
        let Some(m) = self.map.as_deref() else {
            return Vec::new();
        };
        m.landmarks
            .iter()
            .filter(|(_, p, _)| aisle.distance_to(*p) < self.config.aisles.min_width_m * 0.5) // Eq. (20)
            .filter(|(s, p, _)| !self.memory.doubted(s, *p))
            .map(|(s, _, _)| s.clone())
            .collect()
    }

    /// The list items (of `remaining`) whose products the saved map places in `aisle`: a
    /// remembered tag is as good a reason to go there as a sign. Tags hang on the shelf faces,
    /// the edges of the aisle's corridor; the margin beyond them is under any shelf's depth, so
    /// a tag is never taken for the aisle behind its shelf.
    fn remembered_interest(
        &self,
        aisle: &contextslam_core::aisle_detection::Aisle,
        remaining: u32,
    ) -> u32 {
        let mut mask = 0u32;
        for (tag, at) in self.memory.known_products() {
            if aisle.distance_to(at) < REMEMBERED_TAG_MARGIN_M {
                for item in self.query.items_satisfied_by_tag(tag) {
                    mask |= 1u32 << item;
                }
            }
        }
        mask & remaining
    }

    /// The entrance of `aisle` to drive to from `here` and the time it costs (s): least time
    /// to the aisle's remembered products of the list through it (the second visit), else
    /// least time to reach it. Infinite when neither entrance can be reached.
    fn aisle_access(
        &self,
        aisle: &contextslam_core::aisle_detection::Aisle,
        here: [f32; 2],
    ) -> ([f32; 2], f32) {
        let inside = self.remembered_in(aisle, self.deliberation.remaining());
        let speed = self.config.controller.max_linear_mps.max(0.05);
        let e = aisle.entrances;
        let cost = |p: [f32; 2]| {
            let on = inside
                .iter()
                .map(|q| distance(p, *q))
                .fold(0.0f32, f32::max);
            self.travel_time(p)
                .map_or(f32::INFINITY, |t| t + on / speed)
        };
        let (c0, c1) = (cost(e[0]), cost(e[1]));
        if c0.is_infinite() && c1.is_infinite() {
            // Neither reachable on the costmap: the nearer, for a plan that may yet succeed.
            let near = if distance(here, e[0]) <= distance(here, e[1]) {
                e[0]
            } else {
                e[1]
            };
            return (near, f32::INFINITY);
        }
        if c0 <= c1 { (e[0], c0) } else { (e[1], c1) }
    }

    /// A string weakened or removed from the sign at `at`: the products it named (Eq. 1) that the map
    /// places in the aisle under that sign (Eq. 20) are not to be trusted there any more — a
    /// sign swap or a repaint moves a category's products with it.
    fn forget_products_under(&mut self, text: &str, at: [f32; 2]) {
        let named = aisle_interest(
            self.query.items(),
            core::iter::once(text),
            u32::MAX,
            self.config.phi_min,
        );
        if named == 0 {
            return;
        }
        let reach = self.config.aisles.min_width_m * 0.5;
        let aisles: Vec<Aisle> = self
            .tracker
            .aisles()
            .iter()
            .filter(|a| a.distance_to(at) < reach)
            .copied()
            .collect();
        self.withdraw(named, |a| a.distance_to(at) < reach);
        let query = self.query;
        self.memory.forget_products(|tag, p| {
            aisles
                .iter()
                .any(|a| a.distance_to(p) < REMEMBERED_TAG_MARGIN_M)
                && query
                    .items_satisfied_by_tag(tag)
                    .into_iter()
                    .any(|i| named & (1u32 << i) != 0)
        });
    }

    /// The evidence for `items` in the aisles where `here` holds was withdrawn (a string over
    /// them weakened or removed, a remembered product not where the map put it): their interest
    /// there is no longer kept from earlier refreshes.
    fn withdraw(&mut self, items: u32, here: impl Fn(&Aisle) -> bool) {
        let n = self.tracker.aisles().len();
        if self.withdrawn.len() < n {
            self.withdrawn.resize(n, 0);
        }
        for (w, a) in self.withdrawn.iter_mut().zip(self.tracker.aisles()) {
            if here(a) {
                *w |= items;
            }
        }
    }

    /// Where the saved map places products of `remaining` items in `aisle`.
    fn remembered_in(
        &self,
        aisle: &contextslam_core::aisle_detection::Aisle,
        remaining: u32,
    ) -> Vec<[f32; 2]> {
        self.memory
            .known_products()
            .filter(|(tag, at)| {
                aisle.distance_to(*at) < REMEMBERED_TAG_MARGIN_M
                    && self
                        .query
                        .items_satisfied_by_tag(*tag)
                        .into_iter()
                        .any(|i| remaining & (1u32 << i) != 0)
            })
            .map(|(_, at)| at)
            .collect()
    }

    fn travel_time(&self, p: [f32; 2]) -> Option<f32> {
        let (costmap, field) = (self.costmap.as_ref()?, self.field.as_ref()?);
        let (cx, cy) = costmap.cell_of(p)?;
        field.travel_time_s(cx, cy)
    }

    fn aisle_reports(&self) -> Vec<AisleReport> {
        self.tracker
            .aisles()
            .iter()
            .map(|a| {
                let context = self.aisle_context(a);
                let mask = aisle_interest(
                    self.query.items(),
                    context.iter().map(String::as_str),
                    u32::MAX,
                    self.config.phi_min,
                );
                AisleReport {
                    number: a.number,
                    axis: a.axis,
                    width_m: a.width_m,
                    entrances: a.entrances,
                    interest: (0..self.query.len())
                        .filter(|i| mask & (1u32 << i) != 0)
                        .map(|i| self.query.name(i).to_owned())
                        .collect(),
                    context,
                }
            })
            .collect()
    }

    /// Starts executing a deliberation command.
    fn begin(&mut self, command: Command, now: Timestamp, pose: Pose2) {
        self.command = Some(command);
        self.goal = None;
        let here = [pose.x, pose.y];
        let target = match command {
            Command::ExploreFrontier => {
                if self.costmap.is_none() || now.micros() - self.planned_at > PLAN_PERIOD_US {
                    let _ = self.refresh_planning(now, pose);
                }
                match self.frontier_goal(now) {
                    Some(p) => {
                        self.no_frontiers_since = None;
                        Some((GoalKind::Frontier, p))
                    }
                    // Only unread aisles that failed a moment ago are left: wait for their
                    // retry instead of ending the search (the loop asks again every tick).
                    None if self.unread_aisle_waiting(now) => return,
                    // The last frontier has just been seen into: the aisle behind it may not
                    // be detected yet (the filter's map and aisle detection lag the lidar by
                    // a refresh or two), and ending the search now would leave it unread.
                    // Exploration is over only when no frontier has been seen for a while.
                    None if now.micros() - *self.no_frontiers_since.get_or_insert(now.micros())
                        < NO_FRONTIERS_CONFIRM_US =>
                    {
                        return;
                    }
                    None => {
                        self.no_frontiers_since = None;
                        let step = self.deliberation.step(Event::NoFrontiers { now });
                        if let Some(c) = step.command
                            && c != Command::ExploreFrontier
                        {
                            self.begin(c, now, pose);
                        }
                        return;
                    }
                }
            }
            Command::GoToAisleEntrance { aisle } => {
                // Already in the aisle (it was being explored when its sign was read): it is
                // searched from here, not left to be entered again.
                if self
                    .tracker
                    .aisles()
                    .get(usize::from(aisle))
                    .is_some_and(|a| a.contains(here))
                {
                    let step = self.deliberation.step(Event::GoalReached { now });
                    if let Some(c) = step.command
                        && !matches!(c, Command::GoToAisleEntrance { .. })
                    {
                        self.begin(c, now, pose);
                    }
                    return;
                }
                self.tracker
                    .aisles()
                    .get(usize::from(aisle))
                    .map(|a| (GoalKind::Entrance, self.aisle_access(a, here).0))
            }
            Command::TraverseAisle { aisle } => self
                .tracker
                .aisles()
                .get(usize::from(aisle))
                .map(|a| (GoalKind::Traverse, self.traverse_end(a.entrances, here))),
            Command::GoHome => Some((GoalKind::Home, [self.config.home.x, self.config.home.y])),
            Command::Hold | Command::Stop | Command::RecoverLocalization => None,
        };
        if let Some((kind, point)) = target {
            self.outcome.goals[kind as usize] += 1;
            // A traverse drives the aisle end to end along its axis (§3.6.3), not the
            // cheapest way to the far entrance, which may go round through another aisle: it
            // passes points every TRAVERSE_STEP_M on the axis. When people block the aisle, the
            // planner's way to the next point goes round and into the aisle from its other end.
            let via = if kind == GoalKind::Traverse {
                let far = point;
                // From the robot's place on the axis (an entrance, or inside the aisle) on.
                let start = self
                    .tracker
                    .aisles()
                    .iter()
                    .find(|a| a.entrances.contains(&far))
                    .map_or(here, |a| {
                        let near = if a.entrances[0] == far {
                            a.entrances[1]
                        } else {
                            a.entrances[0]
                        };
                        let (dx, dy) = (far[0] - near[0], far[1] - near[1]);
                        let l2 = (dx * dx + dy * dy).max(1e-6);
                        let t = (((here[0] - near[0]) * dx + (here[1] - near[1]) * dy) / l2)
                            .clamp(0.0, 1.0);
                        [near[0] + t * dx, near[1] + t * dy]
                    });
                axis_points(start, far)
            } else {
                VecDeque::new()
            };
            self.goal = Some(Goal {
                kind,
                point,
                via,
                path: Vec::new(),
                plan_length: None,
                planned_at: i64::MIN / 2,
                plan_failures: 0,
                best_distance: distance(here, point),
                progress_at: now.micros(),
                other_end_tried: false,
            });
        } else if !matches!(
            command,
            Command::Hold | Command::Stop | Command::RecoverLocalization
        ) {
            // The aisle vanished from the tracker: report the goal as failed.
            let _ = self.deliberation.step(Event::GoalFailed {
                now,
                reason: FailReason::NoPath,
            });
        }
    }

    /// The exploration goal of least estimated travel time (§3.6.1) among the frontier cells
    /// and the *context frontiers*: the middles of detected aisles whose signs have not been
    /// read. The lidar maps a store's aisles from afar long before the text camera (3 m reach)
    /// has read their signs, so frontier exploration alone would end with aisles mapped but
    /// unread; an aisle counts as read once the robot has been within [`AISLE_VIEW_RADIUS_M`] of
    /// its middle, where the paper's stores hang their signs (§5.2). (Our addition to the
    /// paper's Explore state.)
    fn frontier_goal(&mut self, now: Timestamp) -> Option<[f32; 2]> {
        let m = self.map.clone()?;
        let grid = PlanningGrid::new(&m.cells, m.width, m.height, m.resolution, m.origin).ok()?;
        let n = m.cells.len();
        self.frontier_labels.resize(n, 0);
        self.frontier_queue.resize(n, 0);
        self.frontiers.resize(256, Frontier::default());
        let summary = detect_frontiers(
            &grid,
            &self.config.frontiers,
            &mut self.frontier_labels,
            &mut self.frontier_queue,
            &mut self.frontiers,
        )
        .ok()?;
        let (costmap, field) = (self.costmap.as_ref()?, self.field.as_ref()?);
        let kept = (summary.clusters as usize).min(self.frontiers.len());
        let (goal, _) = select_goal(
            &grid,
            &self.frontier_labels,
            self.frontiers.get(..kept).unwrap_or(&[]),
            |cx, cy| {
                let p = grid.center(cx, cy);
                let (kx, ky) = costmap.cell_of(p)?;
                field.travel_time_s(kx, ky)
            },
            &self.blacklist,
            now,
        );
        let best = goal.map(|g| (g.travel_time_s, g.point));
        match (best, self.nearest_unread_aisle(now)) {
            (Some(f), Some(a)) if a.0 < f.0 => Some(a.1),
            (None, Some(a)) => Some(a.1),
            (f, _) => f.map(|(_, p)| p),
        }
    }

    /// The unread, not blacklisted aisle whose middle is the least travel time away: (s, point).
    fn nearest_unread_aisle(&self, now: Timestamp) -> Option<(f32, [f32; 2])> {
        let mut best: Option<(f32, [f32; 2])> = None;
        for (k, aisle) in self.tracker.aisles().iter().enumerate() {
            // Context near an aisle is not proof its sign was read: posters and packaging
            // (the real store's clutter) stand near every aisle.
            let centre = aisle.center();
            if self.aisle_read(k) || self.blacklist.contains(centre, now) {
                continue;
            }
            let Some(t) = self.travel_time(centre) else {
                continue;
            };
            if best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, centre));
            }
        }
        best
    }

    /// After a planning refresh, an exploration goal gives way to an unread aisle's middle
    /// that has become much nearer (at most [`RECONSIDER_RATIO`] of the goal's travel time and
    /// [`RECONSIDER_SAVING_S`] less): typically the aisle the robot has just looked into from
    /// its end, detected only once the map holds both its walls. Driving on to the goal chosen
    /// before would leave the aisle and come back for it — two entries where one does
    /// (store-like trial 10: pasta and household, 2 attempts each). The ratio keeps the
    /// choice from flapping: from one place two goals cannot each be half the other.
    fn reconsider_exploration(&mut self, now: Timestamp, pose: Pose2) {
        if !matches!(self.command, Some(Command::ExploreFrontier)) {
            return;
        }
        let Some(goal) = self.goal.as_ref().filter(|g| g.kind == GoalKind::Frontier) else {
            return;
        };
        let Some(current) = self.travel_time(goal.point) else {
            return;
        };
        let Some((t, point)) = self.nearest_unread_aisle(now) else {
            return;
        };
        if distance(point, goal.point) > GOAL_TOLERANCE_M
            && t <= current * RECONSIDER_RATIO
            && current - t >= RECONSIDER_SAVING_S
        {
            self.goal = None;
            self.begin(Command::ExploreFrontier, now, pose);
        }
    }

    /// The end a traverse of the aisle with `entrances` drives to from `here`: the one with
    /// more of the axis between it and the robot not yet driven past (points every
    /// [`TRAVERSE_STEP_M`], the end included, farther than [`DRIVEN_PAST_M`] from the trail);
    /// on a tie, the farther. A traverse begun at an entrance goes to the other end, as it
    /// always did; one begun inside the aisle goes where the robot has not been. Farther alone
    /// sent a second attempt back over the half already searched (generated store 1062: a
    /// traverse from the top cut short 3.5 m from the bottom by shoppers, retried from there
    /// toward the top, its two attempts spent and the black tea in the bottom half unseen).
    fn traverse_end(&self, entrances: [[f32; 2]; 2], here: [f32; 2]) -> [f32; 2] {
        let [e0, e1] = entrances;
        let (dx, dy) = (e1[0] - e0[0], e1[1] - e0[1]);
        let l2 = (dx * dx + dy * dy).max(1e-6);
        let t = (((here[0] - e0[0]) * dx + (here[1] - e0[1]) * dy) / l2).clamp(0.0, 1.0);
        let on_axis = [e0[0] + t * dx, e0[1] + t * dy];
        let unseen = |end: [f32; 2]| {
            axis_points(on_axis, end)
                .into_iter()
                .chain(core::iter::once(end))
                .filter(|p| !self.trail.passes_within(*p, DRIVEN_PAST_M))
                .count()
        };
        let (u0, u1) = (unseen(e0), unseen(e1));
        let farther = if distance(here, e0) > distance(here, e1) {
            e0
        } else {
            e1
        };
        match u0.cmp(&u1) {
            core::cmp::Ordering::Greater => e0,
            core::cmp::Ordering::Less => e1,
            core::cmp::Ordering::Equal => farther,
        }
    }

    /// True when an unread aisle is only blacklisted for now (it will be retried).
    fn unread_aisle_waiting(&self, now: Timestamp) -> bool {
        self.tracker
            .aisles()
            .iter()
            .enumerate()
            .any(|(k, a)| !self.aisle_read(k) && self.blacklist.contains(a.center(), now))
    }

    /// True when aisle `k` (tracker index) counts as read: the robot's trail passes within
    /// [`AISLE_VIEW_RADIUS_M`] of the aisle's middle as the tracker knows it *now*, or the aisle
    /// was given up. The middle is checked against the whole trail, not marked once as the
    /// robot passes: an aisle first detected from its entrance is short, its "middle" a metre
    /// inside, and a mark made there would leave the real middle, where the sign hangs, unseen
    /// (generated store 1028: the honey aisle marked read at 0.9 m from the middle of a 3.4 m
    /// detection of a 10.4 m aisle, its sign never read, honeycomb not found).
    fn aisle_read(&self, k: usize) -> bool {
        if self.aisle_given_up.get(k).copied().unwrap_or(false) {
            return true;
        }
        self.tracker.aisles().get(k).is_some_and(|a| {
            let c = a.center();
            self.trail.passes_within(c, AISLE_VIEW_RADIUS_M)
        })
    }

    /// Checks the current goal: reached, stalled, or unreachable.
    fn check_goal(&mut self, now: Timestamp, pose: Pose2) -> Option<Event<'static>> {
        let here = [pose.x, pose.y];
        let goal = self.goal.as_mut()?;
        // Bounded by the via points.
        while goal
            .via
            .front()
            .is_some_and(|v| distance(here, *v) < VIA_TOLERANCE_M)
        {
            goal.via.pop_front();
            goal.path.clear();
            goal.plan_length = None;
            goal.best_distance = goal
                .via
                .front()
                .map_or(distance(here, goal.point), |v| distance(here, *v));
            goal.progress_at = now.micros();
        }
        // The far end of a traverse follows the aisle as the map grows. An aisle first
        // detected from its middle is shorter than it is; driven only to the end known when
        // the traverse began, its last metres go unseen (generated store 1033: a tag 0.9 m
        // beyond that end, 1.7 m from where the robot turned back, never in the 1.5 m of the
        // tag cameras).
        if goal.kind == GoalKind::Traverse
            && goal.via.is_empty()
            && let Some(Command::TraverseAisle { aisle }) = self.command
            && let Some(a) = self.tracker.aisles().get(usize::from(aisle))
        {
            let [e0, e1] = a.entrances;
            let (far, near) = if distance(e0, goal.point) <= distance(e1, goal.point) {
                (e0, e1)
            } else {
                (e1, e0)
            };
            // Farther out along the axis than the goal by a useful step: extend.
            if distance(near, far) > distance(near, goal.point) + TRAVERSE_EXTEND_M {
                goal.via = axis_points(goal.point, far);
                goal.via.push_front(goal.point);
                goal.point = far;
                goal.path.clear();
                goal.plan_length = None;
                goal.progress_at = now.micros();
            }
        }
        let target = goal.via.front().copied().unwrap_or(goal.point);
        let d = distance(here, target);
        let along = goal.plan_length.unwrap_or(d);
        if along < goal.best_distance - 0.2 {
            goal.best_distance = along;
            goal.progress_at = now.micros();
        }
        let tolerance = if goal.kind == GoalKind::Frontier {
            // A frontier is reached once the robot is near enough to see past it.
            GOAL_TOLERANCE_M * 2.0
        } else {
            GOAL_TOLERANCE_M
        };
        if d < tolerance && goal.via.is_empty() {
            self.goal = None;
            return Some(Event::GoalReached { now });
        }
        if goal.plan_failures >= PLAN_FAILURES
            && goal.kind == GoalKind::Entrance
            && !goal.other_end_tried
            && let Some(other) = self.tracker.aisles().iter().find_map(|a| {
                // The tracker refines an aisle as the map grows: its entrance may have
                // moved a little since the goal was set.
                let [e0, e1] = a.entrances;
                let (d0, d1) = (distance(e0, goal.point), distance(e1, goal.point));
                (d0.min(d1) < ENTRANCE_MATCH_M).then_some(if d0 <= d1 { e1 } else { e0 })
            })
        {
            // No way to this end of the aisle (shoppers stand on it): the aisle is entered
            // from its other end before it is given up for now — the traverse then runs the
            // other way. Progress is measured to the new end afresh.
            goal.other_end_tried = true;
            goal.point = other;
            goal.path.clear();
            goal.plan_length = None;
            goal.plan_failures = 0;
            goal.planned_at = i64::MIN / 2;
            goal.best_distance = distance(here, other);
            goal.progress_at = now.micros();
            return None;
        }
        let failed = if goal.plan_failures >= PLAN_FAILURES {
            Some(FailReason::NoPath)
        } else if now.micros() - goal.progress_at > STALL_US {
            Some(FailReason::Blocked)
        } else {
            None
        };
        if let Some(reason) = failed {
            if goal.kind == GoalKind::Frontier {
                // An unread aisle's middle is retried sooner (a shopper was in the way) and
                // given up after AISLE_VISIT_TRIES; a frontier cell is avoided longer.
                let aisle = self
                    .tracker
                    .aisles()
                    .iter()
                    .position(|a| distance(a.center(), goal.point) < 0.05);
                let duration = match aisle {
                    Some(k) => {
                        if self.aisle_visit_failures.len() <= k {
                            self.aisle_visit_failures.resize(k + 1, 0);
                        }
                        if let Some(f) = self.aisle_visit_failures.get_mut(k) {
                            *f = f.saturating_add(1);
                            if *f >= AISLE_VISIT_TRIES {
                                if self.aisle_given_up.len() <= k {
                                    self.aisle_given_up.resize(k + 1, false);
                                }
                                if let Some(g) = self.aisle_given_up.get_mut(k) {
                                    *g = true;
                                }
                            }
                        }
                        AISLE_RETRY_US
                    }
                    None => FRONTIER_BLACKLIST_US,
                };
                // A full blacklist replaces its oldest entry; a bad point is not listed.
                let _ = self.blacklist.add(goal.point, 0.5, now, duration);
            }
            self.goal = None;
            return Some(Event::GoalFailed { now, reason });
        }
        None
    }

    /// The velocity the controller asks for this tick.
    fn motion(&mut self, now: Timestamp, pose: Pose2) -> Twist {
        self.last_control = String::from("-");
        match self.command {
            Some(Command::Hold | Command::Stop) | None => return Twist::ZERO,
            Some(Command::RecoverLocalization) => {
                return Twist {
                    linear_mps: 0.0,
                    angular_rps: 0.3,
                };
            }
            _ => {}
        }
        let inverse = pose.inverse();
        let obstacles: Vec<[f32; 2]> = self
            .raw_scan
            .as_deref()
            .map(|s| {
                (0..s.len())
                    .filter_map(|i| s.hit_point(i))
                    .filter(|p| p[0].hypot(p[1]) < self.config.controller.obstacle_range_m)
                    .collect()
            })
            .unwrap_or_default();
        let people: Vec<[f32; 2]> = self
            .people()
            .iter()
            .map(|p| inverse.transform_point(*p))
            .collect();
        let Some(goal) = self.goal.as_mut() else {
            return Twist::ZERO;
        };
        if now.micros() - goal.planned_at >= PLAN_PERIOD_US || goal.path.is_empty() {
            goal.planned_at = now.micros();
            match self.costmap.as_ref().map(|c| {
                let target = goal.via.front().copied().unwrap_or(goal.point);
                plan(c, [pose.x, pose.y], target, &self.config.planner)
            }) {
                Some(Ok(p)) => {
                    // A way to the next point of a traverse much longer than the straight
                    // line goes round: something blocks the aisle.
                    let target = goal.via.front().copied().unwrap_or(goal.point);
                    if goal.kind == GoalKind::Traverse
                        && p.length_m > 1.5 * distance([pose.x, pose.y], target) + 1.0
                    {
                        self.outcome.detours += 1;
                    }
                    if goal.plan_length.is_none() {
                        // The first way to this target sets the yardstick of progress.
                        goal.best_distance = p.length_m;
                        goal.progress_at = now.micros();
                    }
                    goal.plan_length = Some(p.length_m);
                    goal.path = p.points;
                    goal.plan_failures = 0;
                }
                Some(Err(_)) => {
                    self.outcome.plan_failures += 1;
                    if goal.via.pop_front().is_some() {
                        // A point on the axis that cannot be reached (a person stands on it):
                        // go on to the next one; re-plan at once; progress is measured to it
                        // afresh.
                        goal.planned_at = i64::MIN / 2;
                        goal.plan_length = None;
                        goal.best_distance = f32::INFINITY;
                        goal.progress_at = now.micros();
                    } else {
                        goal.plan_failures += 1;
                    }
                }
                None => {}
            }
        }
        if goal.path.is_empty() {
            return Twist::ZERO;
        }
        let out = self
            .controller
            .step(pose, self.velocity, &goal.path, &obstacles, &people);
        if matches!(out.status, ControlStatus::Braking(_)) {
            self.outcome.brakes += 1;
        }
        self.last_control = format!("{:?}", out.status);
        // Recovery (move_base has its own): a QP that keeps the robot in place while a path
        // lies ahead is caught in a local minimum of its soft margins (a shelf corner the
        // path passes). After STUCK_US of that (`StuckWatch`: no headway, whatever the QP
        // answers), a slow pure-pursuit step along the path for
        // RECOVERY_US; the command gate's stop zone still guards every command. A person near
        // and ahead is a reason to wait, not a local minimum; one behind is not (a shopper who
        // gives way to a robot wedged at a shelf corner would otherwise wait for it forever,
        // and it for them), and the recovery never drives toward a near person.
        let moving_on = matches!(out.status, ControlStatus::Tracking);
        let person_ahead = people.iter().any(|p| near_ahead(*p));
        if self
            .stuck
            .update([pose.x, pose.y], now.micros(), moving_on && !person_ahead)
        {
            self.recover_until = now.micros() + RECOVERY_US;
            self.outcome.recoveries += 1;
        }
        if now.micros() < self.recover_until {
            self.last_control = String::from("Recovery");
            let step = pure_pursuit(pose, &goal.path);
            return if person_ahead {
                Twist {
                    linear_mps: 0.0,
                    ..step
                }
            } else {
                step
            };
        }
        Twist {
            linear_mps: out.linear_mps,
            angular_rps: out.angular_rps,
        }
    }
}

/// Watches for a robot that tracks a path without getting anywhere.
///
/// Stuck is measured by headway, not by the controller's answer: a QP that alternates "stand
/// still" with 1 cm/s creeps (it did for 12 s at a real-store shelf end) would reset a timer
/// on its output every few ticks and never be recovered.
#[derive(Clone, Copy, Debug, Default)]
struct StuckWatch {
    /// Where and since when (µs) the robot has been tracking without [`STUCK_HEADWAY_M`] of
    /// headway; `None` while it is not tracking.
    anchor: Option<([f32; 2], i64)>,
}

impl StuckWatch {
    /// One control tick at `here`, `now_us`; `tracking`: the controller follows a path and no
    /// person ahead is a reason to wait. True when a recovery should start (the watch then
    /// begins afresh).
    fn update(&mut self, here: [f32; 2], now_us: i64, tracking: bool) -> bool {
        if !tracking {
            self.anchor = None;
            return false;
        }
        let (from, since) = *self.anchor.get_or_insert((here, now_us));
        if distance(here, from) > STUCK_HEADWAY_M {
            self.anchor = Some((here, now_us));
            false
        } else if now_us - since > STUCK_US {
            self.anchor = None;
            true
        } else {
            false
        }
    }
}

/// A person (base frame) that makes the robot wait rather than recover: nearer than
/// [`RECOVERY_PERSON_M`] and within [`RECOVERY_PERSON_CONE_RAD`] of the heading.
fn near_ahead(p: [f32; 2]) -> bool {
    p[0].hypot(p[1]) < RECOVERY_PERSON_M && p[1].atan2(p[0]).abs() < RECOVERY_PERSON_CONE_RAD
}

/// A person this near (m) and ahead holds a recovery's forward motion.
pub const RECOVERY_PERSON_M: f32 = 1.0;
/// "Ahead": within this angle of the heading (rad, 75°).
pub const RECOVERY_PERSON_CONE_RAD: f32 = 1.31;

/// Tracking a path this long without [`STUCK_HEADWAY_M`] of headway starts a recovery (µs).
pub const STUCK_US: i64 = 4_000_000;
/// Headway (m, straight-line from where the count began) that shows the robot is not stuck:
/// 4 s at 1.25 cm/s, a tenth of the recovery's own speed.
pub const STUCK_HEADWAY_M: f32 = 0.05;
/// A recovery lasts this long (µs).
pub const RECOVERY_US: i64 = 3_000_000;
/// Speed of a recovery step (m/s).
pub const RECOVERY_SPEED_MPS: f32 = 0.15;

/// Pure pursuit toward the path point 0.5 m ahead of the nearest one, slowly; turns in place
/// first when that point is more than 60° off the heading.
fn pure_pursuit(pose: Pose2, path: &[[f32; 2]]) -> Twist {
    let here = [pose.x, pose.y];
    let nearest = path
        .iter()
        .enumerate()
        .min_by(|a, b| distance(here, *a.1).total_cmp(&distance(here, *b.1)))
        .map_or(0, |(i, _)| i);
    let target = path
        .iter()
        .skip(nearest)
        .find(|p| distance(here, **p) > 0.5)
        .or(path.last())
        .copied()
        .unwrap_or(here);
    let bearing = (target[1] - pose.y).atan2(target[0] - pose.x) - pose.theta;
    let bearing = bearing.sin().atan2(bearing.cos());
    let angular_rps = (1.5 * bearing).clamp(-0.8, 0.8);
    let linear_mps = if bearing.abs() > 1.05 {
        0.0
    } else {
        RECOVERY_SPEED_MPS * bearing.cos()
    };
    Twist {
        linear_mps,
        angular_rps,
    }
}

/// The points every [`TRAVERSE_STEP_M`] strictly between `start` and `far`, in order.
fn axis_points(start: [f32; 2], far: [f32; 2]) -> VecDeque<[f32; 2]> {
    let len = distance(start, far);
    let n = (len / TRAVERSE_STEP_M).floor().clamp(0.0, 200.0) as usize;
    (1..n)
        .map(|k| {
            let f = k as f32 / n as f32;
            [
                start[0] + f * (far[0] - start[0]),
                start[1] + f * (far[1] - start[1]),
            ]
        })
        .collect()
}

/// Steps the deliberation through one tick's events, in order; returns the commands issued.
///
/// A goal report (reached, failed) is about the goal of the command being executed when the
/// tick began. Once an earlier event of the same tick has issued a new command (the last
/// product found: go home), the report no longer refers to the command in flight, and the
/// deliberation, which cannot tell one goal from the next, would take it for the new goal's:
/// in generated store 1069 the traverse goal reached in the tick the last product was found
/// ended the mission "home" in the aisle, 4.4 m from home. Such a report is dropped; the
/// new command's goal is checked from the next tick.
fn deliberate(deliberation: &mut Deliberation, events: Vec<Event<'_>>) -> Vec<Command> {
    let mut commands = Vec::new();
    for ev in events {
        if !commands.is_empty()
            && matches!(ev, Event::GoalReached { .. } | Event::GoalFailed { .. })
        {
            continue;
        }
        if let Some(c) = deliberation.step(ev).command {
            commands.push(c);
        }
    }
    commands
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The trail stays within its capacity and still covers every point pushed, to the
        /// bound its doc comment states, on any path of bounded steps (a tiny capacity makes
        /// it halve many times).
        #[test]
        fn the_trail_is_bounded_and_covers_the_whole_path(
            capacity in 2usize..40,
            steps in proptest::collection::vec((-0.1f32..0.1, -0.1f32..0.1), 1..600),
        ) {
            let (spacing, max_step) = (0.25f32, 0.1f32 * core::f32::consts::SQRT_2);
            let mut trail = Trail::new(spacing, capacity);
            let mut p = [0.0f32, 0.0];
            let mut pushed = Vec::new();
            for (dx, dy) in steps {
                p = [p[0] + dx, p[1] + dy];
                pushed.push(p);
                trail.push(p);
                prop_assert!(trail.is_valid());
            }
            let h = trail.halvings().min(30);
            let bound = spacing + ((1u32 << h) - 1) as f32 * (spacing + max_step) + 1e-4;
            for q in pushed {
                prop_assert!(trail.passes_within(q, bound), "{q:?} not within {bound}");
            }
        }
    }

    #[test]
    fn the_trail_ignores_non_finite_points() {
        let mut trail = Trail::new(0.25, 8);
        trail.push([f32::NAN, 0.0]);
        trail.push([f32::INFINITY, 1.0]);
        assert!(trail.points.is_empty());
        trail.push([0.0, 0.0]);
        trail.push([0.1, 0.0]);
        trail.push([0.3, 0.0]);
        assert_eq!(trail.points, [[0.0, 0.0], [0.3, 0.0]]);
        assert!(trail.is_valid());
    }

    const S: i64 = 1_000_000;

    /// A robot that creeps at 1 cm/s while tracking — the QP alternating "stand still" and
    /// tiny steps — is recovered once STUCK_US pass without STUCK_HEADWAY_M of headway; one
    /// that moves at 2 cm/s, or stops tracking (waits for a person), is not.
    #[test]
    fn creeping_without_headway_starts_a_recovery() {
        let tick = 100_000;
        let run = |speed_mps: f32, tracking: &dyn Fn(i64) -> bool| {
            let mut w = StuckWatch::default();
            (0..100i64)
                .find(|&k| {
                    let t = k * tick;
                    // Every other tick the controller stands still: the headway is the same.
                    let x = speed_mps * (t as f32 * 1e-6);
                    w.update([x, 0.0], t, tracking(t))
                })
                .map(|k| k * tick)
        };
        let at = run(0.01, &|_| true).expect("a creeping robot is recovered");
        assert!(at > STUCK_US && at <= STUCK_US + 2 * tick, "{at}");
        assert_eq!(run(0.02, &|_| true), None);
        // Waiting for a person ahead for 1 s in every 3 s: never stuck.
        assert_eq!(run(0.0, &|t| t % (3 * S) >= S), None);
        // Standing still the whole time while tracking: recovered, then watched afresh.
        let mut w = StuckWatch::default();
        let starts = (0..200i64)
            .filter(|k| w.update([1.0, 2.0], k * tick, true))
            .count();
        assert_eq!(starts, 4, "one recovery per STUCK_US of no headway");
    }

    /// A machine searching aisle 0 for the last of its one item.
    fn searching_last_item() -> Deliberation {
        let mut d = Deliberation::new(DeliberationLimits::default(), 1, Timestamp(0)).unwrap();
        let aisles = [AisleCandidate {
            aisle: 0,
            interest: 1,
            travel_time_s: 5.0,
        }];
        let found = deliberate(
            &mut d,
            vec![Event::Aisles {
                now: Timestamp(S),
                candidates: &aisles,
            }],
        );
        assert_eq!(found, vec![Command::GoToAisleEntrance { aisle: 0 }]);
        let entered = deliberate(
            &mut d,
            vec![Event::GoalReached {
                now: Timestamp(2 * S),
            }],
        );
        assert_eq!(entered, vec![Command::TraverseAisle { aisle: 0 }]);
        assert_eq!(d.state(), State::SearchAisle { aisle: 0 });
        d
    }

    #[test]
    fn the_old_goal_reached_in_the_tick_the_last_product_is_found_is_not_home() {
        let mut d = searching_last_item();
        let now = Timestamp(3 * S);
        // The tick's events in the loop's order: the product, then the traverse goal reached.
        let issued = deliberate(
            &mut d,
            vec![
                Event::ProductFound { now, item: 0 },
                Event::GoalReached { now },
                Event::Tick { now },
            ],
        );
        assert_eq!(issued, vec![Command::GoHome]);
        assert_eq!(d.state(), State::FinishSearch, "home declared in the aisle");
        // Home is reached later, for real.
        let later = Timestamp(20 * S);
        assert_eq!(
            deliberate(&mut d, vec![Event::GoalReached { now: later }]),
            vec![Command::Stop]
        );
        assert!(matches!(
            d.state(),
            State::Done {
                returned_home: true,
                ..
            }
        ));
    }

    #[test]
    fn a_goal_report_with_no_new_command_before_it_is_taken() {
        let mut d = searching_last_item();
        let now = Timestamp(3 * S);
        // The far end reached with the item unfound: the aisle is traversed again.
        let issued = deliberate(
            &mut d,
            vec![Event::GoalReached { now }, Event::Tick { now }],
        );
        assert_eq!(issued, vec![Command::TraverseAisle { aisle: 0 }]);
    }
}
