//! contextSLAM on its own thread, so a filter update never blocks the control tick (issue 5;
//! DESIGN.md's data flow: Obstacle Detection → contextSLAM → the best particle's context map).
//!
//! The control loop hands each lidar scan, with the odometry of its time and the text
//! sightings since the previous scan, to [`FilterWorker::submit`]; the worker weights the scan
//! by the leg detector (§3.3; a cluster on long-occupied cells of the best particle's map is
//! wall, not a leg), runs Algorithm 1 and answers with a [`Snapshot`]: the best particle's
//! pose, the people it saw, and — after an update — the context map as the planners read it
//! (a [`PlanningGrid`] window and the landmarks).
//!
//! **Determinism.** [`FilterWorker::collect`] takes the answer to the previous job, and the
//! loop calls it just before it submits the next scan: the answer to a scan is applied one
//! lidar period after the scan, whatever the machine's speed. On a robot that is a fixed 100 ms
//! latency of the map; in the simulator it makes every run bit-identical from its seeds. The
//! time the loop spends waiting in `collect` (zero when the filter keeps up) is measured apart
//! from the control tick's compute.

use crate::context_map_file::{SavedLandmark, SavedMap, SavedTile};
use crate::filter_memory::FilterMemory;
use crate::log_replay::describe;
use crate::map_output::OccupancyImage;
use crate::pose2d::Pose2d;
use contextslam_core::config::SlamConfig;
use contextslam_core::context_ekf::ContextEkf;
use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::context_map::TextObservation;
use contextslam_core::context_slam::{FilterStats, LandmarkFate, PriorLandmark};
use contextslam_core::leg_detector::{
    ClusterParams, ClusterSet, MAX_CLUSTERS, MAX_PEOPLE, Person, beam_weights, classify,
    cluster_scan, pair_legs, suppress_static,
};
use contextslam_core::leg_model;
use contextslam_core::planning_grid::{CellState, DownsampleParams, downsample};
use contextslam_core::{
    BeamReading, ContextSlam, LaserScan, Outcome, Pose2, ScanGeometry, SlamError,
};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;

pub use crate::log_replay::MAX_BEAMS;
/// A leg cluster of at least this probability is a person for the costmap.
pub const PERSON_PROBABILITY: f32 = 0.5;
/// Margin added around the seen area when the planning window is cut (m).
const WINDOW_MARGIN_M: f32 = 1.0;

/// One text sighting waiting for the next update.
#[derive(Clone, Debug)]
pub struct PendingText {
    /// The string.
    pub text: String,
    /// Range and bearing in the base frame.
    pub measurement: RangeBearing,
    /// Capture time (µs).
    pub stamp: i64,
    /// Odometry at capture time.
    pub odometry: Pose2,
}

/// A scan for the filter.
#[derive(Clone, Debug)]
pub struct ScanJob {
    /// Capture time (µs).
    pub stamp: i64,
    /// The readings, in the geometry's order.
    pub readings: Vec<BeamReading>,
    /// Odometry at the scan's time.
    pub odometry: Pose2,
    /// Text seen since the previous scan.
    pub texts: Vec<PendingText>,
}

/// The context map as the planners read it, after an update.
#[derive(Clone, Debug)]
pub struct MapSnapshot {
    /// Cells of the window, row-major.
    pub cells: Vec<CellState>,
    /// Window size (cells).
    pub width: u32,
    /// Window size (cells).
    pub height: u32,
    /// Cell side (m).
    pub resolution: f32,
    /// Window corner (m).
    pub origin: [f32; 2],
    /// The best particle's landmarks: string, mean, and covariance trace.
    pub landmarks: Vec<(String, [f32; 2], f32)>,
}

/// The worker's answer to one scan.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// The scan's time (µs).
    pub stamp: i64,
    /// What the filter did.
    pub outcome: SnapshotOutcome,
    /// The best particle's pose at its last update (map frame).
    pub pose_at_update: Pose2,
    /// The odometry at that update.
    pub odometry_at_update: Pose2,
    /// People seen in this scan, map frame.
    pub people: Vec<[f32; 2]>,
    /// Beams the leg detector weighted as dynamic (< 0.5).
    pub dynamic_beams: usize,
    /// Filter updates so far.
    pub updates: u32,
    /// `N_eff / N` after the update.
    pub n_eff_fraction: f32,
    /// Share of the particles whose scan match failed in the last update.
    pub match_failure_fraction: f32,
    /// The map after an update (`None` when the scan was skipped).
    pub map: Option<Arc<MapSnapshot>>,
    /// Wall time the filter took for this scan (µs).
    pub compute_us: u64,
}

/// What the filter did with a scan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SnapshotOutcome {
    /// The first scan: the map begins.
    Initialized,
    /// Algorithm 1 ran.
    Updated,
    /// Not moved enough: nothing changed.
    Skipped,
    /// Odometry jumped: the step was not applied.
    OdometryJump,
    /// The odometry was not finite.
    InvalidOdometry,
}

/// The filter failed.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The configuration is invalid.
    #[error("the filter configuration is invalid: {0}")]
    Config(String),
    /// The filter refused a scan (bad scan, map too small, memory full).
    #[error("filter at t = {time_s:.3} s: {message}")]
    Filter {
        /// Scan time (s).
        time_s: f64,
        /// What happened.
        message: String,
    },
    /// The worker thread is gone.
    #[error("the filter thread stopped")]
    Gone,
}

enum Job {
    Scan(Box<ScanJob>),
    FinalMap(Sender<FinalMap>),
    Revise(Vec<LandmarkRevision>),
}

/// A change to the landmarks of every particle: the landmarks with this string whose mean lies
/// within `radius_m` of `near` are weakened (covariance × `inflate`) or removed
/// (`inflate == None`).
#[derive(Clone, Debug)]
pub struct LandmarkRevision {
    /// The string.
    pub text: String,
    /// Where the landmark is believed to be (m).
    pub near: [f32; 2],
    /// How far from `near` a landmark of the string still counts as this one (m).
    pub radius_m: f32,
    /// `Some(factor)`: weaken; `None`: remove.
    pub inflate: Option<f32>,
}

/// The best particle's map and path at the end, at the filter's full resolution.
#[derive(Clone, Debug)]
pub struct FinalMap {
    /// The occupancy map (known cells and a margin).
    pub map: Option<OccupancyImage>,
    /// The best particle's path: one pose per filter update.
    pub path: Vec<Pose2>,
    /// The filter's counters.
    pub stats: FilterStats,
    /// The best particle's grid tiles and landmarks, as a saved map holds them.
    pub grid: SavedGrid,
    /// (particle, landmark) pairs removed by [`FilterWorker::revise_landmarks`].
    pub removed_landmarks: usize,
}

/// The parts of a [`SavedMap`] the filter holds.
#[derive(Clone, Debug, Default)]
pub struct SavedGrid {
    /// The centre the pyramid is laid out on.
    pub center: [f32; 2],
    /// Every known tile of the pyramid.
    pub tiles: Vec<SavedTile>,
    /// The landmarks.
    pub landmarks: Vec<SavedLandmark>,
}

/// The filter's thread.
pub struct FilterWorker {
    jobs: Option<Sender<Job>>,
    answers: Receiver<Result<Snapshot, WorkerError>>,
    pending: usize,
    handle: Option<JoinHandle<()>>,
}

impl FilterWorker {
    /// Starts the filter at `start` (map frame) with `seed`; in the saved map `prior` when
    /// given (the second visit), else in a map of its first scan.
    ///
    /// # Errors
    /// [`WorkerError::Config`] when the configuration is invalid, the memory cannot be had or
    /// the saved map does not fit the filter.
    pub fn start(
        config: SlamConfig,
        geometry: ScanGeometry,
        start: Pose2,
        seed: u64,
        legs: bool,
        prior: Option<Arc<SavedMap>>,
    ) -> Result<FilterWorker, WorkerError> {
        config
            .validate()
            .map_err(|e| WorkerError::Config(format!("field `slam.{}`", e.field)))?;
        let forest = leg_model::forest()
            .map_err(|e| WorkerError::Config(format!("the committed leg model: {e:?}")))?;
        let (job_tx, job_rx) = channel::<Job>();
        let (ans_tx, ans_rx) = channel();
        let (ready_tx, ready_rx) = channel::<Result<(), WorkerError>>();
        let handle = std::thread::Builder::new()
            .name("contextslam-filter".into())
            .spawn(move || {
                let mut memory = match FilterMemory::for_config(&config) {
                    Ok(m) => m,
                    Err(e) => {
                        let _ = ready_tx.send(Err(WorkerError::Config(format!(
                            "field `slam.{}`",
                            e.field
                        ))));
                        return;
                    }
                };
                let mut filter = match ContextSlam::new(config, memory.buffers(), start, seed) {
                    Ok(f) => f,
                    Err(e) => {
                        let _ = ready_tx.send(Err(WorkerError::Config(describe(&e))));
                        return;
                    }
                };
                let mut bbox = None;
                if let Some(prior) = &prior {
                    match start_in_saved_map(&mut filter, prior) {
                        Ok(b) => bbox = b,
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    }
                }
                let _ = ready_tx.send(Ok(()));
                let mut state = WorkerState {
                    filter,
                    geometry,
                    legs,
                    forest,
                    set: ClusterSet::new(),
                    probs: [0.0; MAX_CLUSTERS],
                    weights: vec![1.0; MAX_BEAMS],
                    anchor: start,
                    odometry_at_update: start,
                    bbox,
                    last_failures: 0,
                    saturated: config.grid_update_params().max,
                    removed_landmarks: 0,
                };
                // Bounded by the job stream: the loop ends when the sender is dropped.
                while let Ok(job) = job_rx.recv() {
                    let job = match job {
                        Job::Scan(job) => job,
                        Job::FinalMap(reply) => {
                            let _ = reply.send(state.final_map());
                            continue;
                        }
                        Job::Revise(revisions) => {
                            state.removed_landmarks += state.revise(&revisions);
                            continue;
                        }
                    };
                    let t0 = std::time::Instant::now();
                    let mut answer = state.process(&job);
                    if let Ok(a) = answer.as_mut() {
                        a.compute_us = t0.elapsed().as_micros() as u64;
                    }
                    let failed = answer.is_err();
                    if ans_tx.send(answer).is_err() || failed {
                        break;
                    }
                }
            })
            .map_err(|e| WorkerError::Config(format!("cannot start the filter thread: {e}")))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(WorkerError::Gone),
        }
        Ok(FilterWorker {
            jobs: Some(job_tx),
            answers: ans_rx,
            pending: 0,
            handle: Some(handle),
        })
    }

    /// Hands a scan to the filter. Call [`FilterWorker::collect`] first if a job is pending.
    ///
    /// # Errors
    /// [`WorkerError::Gone`] when the thread has stopped.
    pub fn submit(&mut self, job: ScanJob) -> Result<(), WorkerError> {
        let tx = self.jobs.as_ref().ok_or(WorkerError::Gone)?;
        tx.send(Job::Scan(Box::new(job)))
            .map_err(|_| WorkerError::Gone)?;
        self.pending += 1;
        Ok(())
    }

    /// The final map and path (after every pending job has been collected).
    ///
    /// # Errors
    /// [`WorkerError::Gone`] when the thread has stopped.
    pub fn final_map(&mut self) -> Result<FinalMap, WorkerError> {
        // Bounded: one answer per pending job.
        while self.pending > 0 {
            let _ = self.collect()?;
        }
        let tx = self.jobs.as_ref().ok_or(WorkerError::Gone)?;
        let (reply_tx, reply_rx) = channel();
        tx.send(Job::FinalMap(reply_tx))
            .map_err(|_| WorkerError::Gone)?;
        reply_rx.recv().map_err(|_| WorkerError::Gone)
    }

    /// Weakens or removes landmarks in every particle, after the jobs already submitted and
    /// before the next; does not wait (the count of removals comes with the final map).
    ///
    /// # Errors
    /// [`WorkerError::Gone`] when the thread has stopped.
    pub fn revise_landmarks(
        &mut self,
        revisions: Vec<LandmarkRevision>,
    ) -> Result<(), WorkerError> {
        let tx = self.jobs.as_ref().ok_or(WorkerError::Gone)?;
        tx.send(Job::Revise(revisions))
            .map_err(|_| WorkerError::Gone)
    }

    /// True when a job awaits collection.
    #[must_use]
    pub fn is_pending(&self) -> bool {
        self.pending > 0
    }

    /// Waits for the answer to the oldest pending job; `None` when none is pending.
    ///
    /// # Errors
    /// The filter's error, or [`WorkerError::Gone`].
    pub fn collect(&mut self) -> Result<Option<Snapshot>, WorkerError> {
        if self.pending == 0 {
            return Ok(None);
        }
        self.pending -= 1;
        match self.answers.recv() {
            Ok(Ok(s)) => Ok(Some(s)),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(WorkerError::Gone),
        }
    }
}

impl Drop for FilterWorker {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

struct WorkerState<'a> {
    filter: ContextSlam<'a>,
    geometry: ScanGeometry,
    legs: bool,
    forest: contextslam_core::leg_detector::Forest<'static>,
    set: ClusterSet,
    probs: [f32; MAX_CLUSTERS],
    weights: Vec<f32>,
    /// The odometry of the filter's last update (or start).
    anchor: Pose2,
    odometry_at_update: Pose2,
    /// Seen area: min x, min y, max x, max y (map frame, m).
    bbox: Option<[f32; 4]>,
    last_failures: u64,
    saturated: i8,
    /// (particle, landmark) pairs removed by revisions.
    removed_landmarks: usize,
}

impl WorkerState<'_> {
    fn process(&mut self, job: &ScanJob) -> Result<Snapshot, WorkerError> {
        let time_s = job.stamp as f64 * 1e-6;
        let fail = |message: String| WorkerError::Filter { time_s, message };
        let mut scan = LaserScan::<MAX_BEAMS>::new(
            contextslam_core::Timestamp(job.stamp),
            self.geometry,
            &job.readings,
            None,
        )
        .map_err(|e| fail(format!("bad scan: {e:?}")))?;
        // Pose of this scan predicted from the best particle's last update by odometry.
        let best = self.filter.best_particle();
        let delta = Pose2d::from(&self.anchor)
            .between(&Pose2d::from(&job.odometry))
            .to_core();
        let predicted = self
            .filter
            .particle(best)
            .map(|p| p.pose.compose(&delta))
            .unwrap_or(job.odometry);
        let mut people = Vec::new();
        let mut dynamic_beams = 0usize;
        if self.legs {
            cluster_scan(&scan, &ClusterParams::default(), &mut self.set);
            classify(&self.forest, &self.set, &mut self.probs);
            if let Some(grid) = self.filter.grid(best) {
                suppress_static(
                    &self.set,
                    &grid,
                    &predicted,
                    self.saturated,
                    &mut self.probs,
                );
            }
            let n = scan.len().min(self.weights.len());
            beam_weights(&scan, &self.set, &self.probs, &mut self.weights);
            let w = self.weights.get(..n).unwrap_or(&[]);
            dynamic_beams = w.iter().filter(|&&x| x < 0.5).count();
            scan.set_weights(w)
                .map_err(|e| fail(format!("bad leg weights: {e:?}")))?;
            let mut found = [Person::default(); MAX_PEOPLE];
            let k = pair_legs(&self.set, &self.probs, PERSON_PROBABILITY, 0.5, &mut found);
            for p in found.iter().take(k) {
                people.push(predicted.transform_point(p.position));
            }
        }
        let texts: Vec<TextObservation<'_>> = job
            .texts
            .iter()
            .map(|p| TextObservation {
                text: &p.text,
                measurement: p.measurement,
                stamp: contextslam_core::Timestamp(p.stamp),
                odometry: p.odometry,
            })
            .collect();
        let outcome = match self.filter.process(&scan, job.odometry, &texts) {
            Ok(Outcome::Initialized) => {
                self.anchor = job.odometry;
                self.odometry_at_update = job.odometry;
                SnapshotOutcome::Initialized
            }
            Ok(Outcome::Updated { .. }) => {
                self.anchor = job.odometry;
                self.odometry_at_update = job.odometry;
                SnapshotOutcome::Updated
            }
            Ok(Outcome::OdometryJump) => {
                // Re-anchor so the jump is not applied later either.
                self.anchor = job.odometry;
                SnapshotOutcome::OdometryJump
            }
            Ok(Outcome::Skipped) => SnapshotOutcome::Skipped,
            Err(SlamError::InvalidOdometry) => SnapshotOutcome::InvalidOdometry,
            Err(e) => return Err(fail(describe(&e))),
        };
        drop(texts);
        let best = self.filter.best_particle();
        let pose_at_update = self.filter.particle(best).map_or(predicted, |p| p.pose);
        let stats = *self.filter.stats();
        let particles = self.filter.particle_count().max(1);
        let mut match_failure_fraction = 0.0;
        let mut map = None;
        if matches!(
            outcome,
            SnapshotOutcome::Updated | SnapshotOutcome::Initialized
        ) {
            let failures = stats.match_failures.saturating_sub(self.last_failures);
            self.last_failures = stats.match_failures;
            match_failure_fraction = failures as f32 / particles as f32;
            self.grow_bbox(&scan, &pose_at_update);
            map = self.snapshot_map(best);
        }
        Ok(Snapshot {
            stamp: job.stamp,
            outcome,
            pose_at_update,
            odometry_at_update: self.odometry_at_update,
            people,
            dynamic_beams,
            updates: stats.updates,
            n_eff_fraction: self.filter.n_eff() / particles as f32,
            match_failure_fraction,
            map,
            compute_us: 0,
        })
    }

    fn final_map(&self) -> FinalMap {
        let best = self.filter.best_particle();
        let map = self
            .filter
            .grid(best)
            .and_then(|g| OccupancyImage::from_grid(&g, 10));
        let mut nodes = Vec::new();
        self.filter.walk_trajectory(best, |u, p| nodes.push((u, p)));
        nodes.sort_by_key(|(u, _)| *u);
        let path = nodes.into_iter().map(|(_, p)| p).collect();
        let tiles = self
            .filter
            .map_tiles(best)
            .map(|(index, cells)| SavedTile {
                index: index as u32,
                cells: cells.to_vec(),
            })
            .collect();
        let landmarks = self
            .filter
            .landmarks(best)
            .iter()
            .filter_map(|l| {
                let c = l.ekf.covariance();
                Some(SavedLandmark {
                    text: self.filter.text(l.text)?.to_owned(),
                    mean: l.ekf.mean(),
                    cov: [c.m11, 0.5 * (c.m12 + c.m21), c.m22],
                    observations: l.observations,
                    seen_from: None,
                })
            })
            .collect();
        FinalMap {
            map,
            path,
            stats: *self.filter.stats(),
            grid: SavedGrid {
                center: self.filter.map_center(),
                tiles,
                landmarks,
            },
            removed_landmarks: self.removed_landmarks,
        }
    }

    fn revise(&mut self, revisions: &[LandmarkRevision]) -> usize {
        let filter = &mut self.filter;
        filter.revise_landmarks(|text, l| {
            let m = l.ekf.mean();
            let hit = revisions.iter().find(|r| {
                r.text == text && (m[0] - r.near[0]).hypot(m[1] - r.near[1]) <= r.radius_m
            });
            match hit {
                None => LandmarkFate::Keep,
                Some(LandmarkRevision {
                    inflate: Some(f), ..
                }) => LandmarkFate::Inflate(*f),
                Some(_) => LandmarkFate::Remove,
            }
        })
    }

    fn grow_bbox(&mut self, scan: &LaserScan<MAX_BEAMS>, pose: &Pose2) {
        let mut b = self.bbox.unwrap_or([pose.x, pose.y, pose.x, pose.y]);
        for i in 0..scan.len() {
            if let Some(h) = scan.hit_point(i) {
                let p = pose.transform_point(h);
                if p[0].is_finite() && p[1].is_finite() {
                    b = [
                        b[0].min(p[0]),
                        b[1].min(p[1]),
                        b[2].max(p[0]),
                        b[3].max(p[1]),
                    ];
                }
            }
        }
        self.bbox = Some(b);
    }

    fn snapshot_map(&self, best: usize) -> Option<Arc<MapSnapshot>> {
        map_snapshot(&self.filter, best, self.bbox?).map(Arc::new)
    }
}

/// Particle `best`'s context map over `bbox` (min x, min y, max x, max y, m) with a margin of
/// [`WINDOW_MARGIN_M`], at the planning grid's resolution: what the planners and the recording
/// read. `None` for a particle without a grid or a window outside it.
#[must_use]
pub fn map_snapshot(filter: &ContextSlam<'_>, best: usize, bbox: [f32; 4]) -> Option<MapSnapshot> {
    let grid = filter.grid(best)?;
    let layout = *grid.layout();
    let b = bbox;
    let params = DownsampleParams::default();
    let res = layout.resolution();
    let o = layout.origin();
    let lo = |v: f32, o: f32| (((v - WINDOW_MARGIN_M - o) / res).floor().max(0.0)) as u32;
    let x0 = lo(b[0], o[0]) / params.factor * params.factor;
    let y0 = lo(b[1], o[1]) / params.factor * params.factor;
    let x1 = (((b[2] + WINDOW_MARGIN_M - o[0]) / res).ceil().max(0.0) as u32).min(layout.cells_x());
    let y1 = (((b[3] + WINDOW_MARGIN_M - o[1]) / res).ceil().max(0.0) as u32).min(layout.cells_y());
    let width = (x1.saturating_sub(x0)).div_ceil(params.factor).max(1);
    let height = (y1.saturating_sub(y0)).div_ceil(params.factor).max(1);
    let mut cells = vec![CellState::Unknown; (width as usize) * (height as usize)];
    let g = downsample(&grid, x0, y0, width, height, &params, &mut cells).ok()?;
    let (resolution, origin) = (g.resolution(), g.origin());
    let landmarks = filter
        .landmarks(best)
        .iter()
        .filter_map(|l| {
            let text = filter.text(l.text)?;
            let m = l.ekf.mean();
            let c = l.ekf.covariance();
            Some((text.to_owned(), [m[0], m[1]], c[(0, 0)] + c[(1, 1)]))
        })
        .collect();
    Some(MapSnapshot {
        cells,
        width,
        height,
        resolution,
        origin,
        landmarks,
    })
}

/// Starts `filter` in the saved map; returns the map's known area (min x, min y, max x, max y)
/// for the planning window.
fn start_in_saved_map(
    filter: &mut ContextSlam<'_>,
    prior: &SavedMap,
) -> Result<Option<[f32; 4]>, WorkerError> {
    let tiles: Vec<(usize, contextslam_core::tile_arena::Tile)> = prior.core_tiles().collect();
    let landmarks = prior.landmarks.iter().filter_map(|l| {
        Some(PriorLandmark {
            text: &l.text,
            ekf: ContextEkf::new(l.mean, l.cov)?,
            observations: l.observations,
        })
    });
    let dropped = filter
        .start_from_map(prior.center, tiles.iter().map(|(i, t)| (*i, t)), landmarks)
        .map_err(|e| WorkerError::Config(format!("the saved map: {}", describe(&e))))?;
    if dropped > 0 {
        return Err(WorkerError::Config(format!(
            "the saved map: {dropped} landmarks do not fit the filter (raise slam.capacity.landmarks_per_particle / texts)"
        )));
    }
    // The known area: every known cell of the finest level.
    let Some(grid) = filter.grid(0) else {
        return Ok(None);
    };
    let layout = *grid.layout();
    let (mut b, mut any) = (
        [
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ],
        false,
    );
    let res = layout.resolution();
    let o = layout.origin();
    for cy in 0..layout.cells_y() {
        for cx in 0..layout.cells_x() {
            if grid.log_odds(cx, cy) != 0 {
                let (x, y) = (
                    o[0] + (cx as f32 + 0.5) * res,
                    o[1] + (cy as f32 + 0.5) * res,
                );
                b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
                any = true;
            }
        }
    }
    Ok(any.then_some(b))
}
