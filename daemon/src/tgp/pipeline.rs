//! The 50 Hz task-generation pipeline (paper 002, sections 5-6, Fig. 6b):
//! camera frame -> [`Tracker`] -> the [`ObstacleEstimator`]: one Kalman track per confirmed track
//! (filtered position `y_hat_{j,0}` and `t_p x n_s` feed-forward samples) ->
//! [`Mpc`] over the cotangent space of the nominal pick-and-place trajectory
//! -> one validated task-space setpoint per period.
//!
//! Lifecycle: [`TaskGenerator::new`] (allocates everything) ->
//! [`TaskGenerator::start`] -> per camera frame [`TaskGenerator::on_frame`],
//! per period [`TaskGenerator::step`].
//!
//! # Nominal trajectory
//!
//! `zeta^N` is a chain of minimum-jerk segments between the waypoints of
//! `[task]` (peak speed `cruise_speed_m_s`, at least `min_segment_s`),
//! sampled at `period_s`, each waypoint held for its `dwell_s`. Index 0 is
//! waypoint 0. The flange orientation is not planned: it stays fixed
//! (pointing down, as at the ready pose); the pipeline outputs positions.
//!
//! The nominal index advances by one per elapsed period, except at a
//! waypoint marked `wait`: there it is held until the setpoint is within
//! `arrival_tolerance_m` of the waypoint (the sim grasps / releases only
//! close to it), or `wait_timeout_s` passed. The task is finished when the
//! index is at the end and the setpoint within `arrival_tolerance_m` of the
//! last waypoint.
//!
//! # Start
//!
//! [`TaskGenerator::start`] requires the current flange position within
//! `start_tolerance_m` of waypoint 0 and refuses otherwise
//! ([`StartError::FarFromStart`]): bringing the arm to the ready pose is the
//! point-to-point generator's job ([`super::MinJerkMotion`]), not the MPC's.
//!
//! # Setpoint validation
//!
//! A setpoint is output only if it is finite, inside the MPC workspace box
//! and within the per-axis action bound of the previous setpoint; otherwise
//! the previous setpoint is held ([`TaskStatus::HoldingLastPlan`], counted
//! in [`TaskDiagnostics::rejected_setpoints`]).
//!
//! Pure: no IPC, no OS.

mod config;
mod model;
pub use config::{
    EMBEDDED_TASK_TOML, MAX_WAYPOINTS, MpcSection, ObstacleTermConfig, TRANSFER_WAYPOINTS,
    TaskConfig, TaskConfigError, TaskSection, Waypoint,
};
pub use model::*;

use nalgebra::Vector3;
use shm_schemas::CameraFrameHeader;

use super::estimator::ObstacleEstimator;
use super::kalman::KalmanConfigError;
use super::mpc::{Mpc, MpcError, MpcInput, MpcStatus, PredictedObstacles};
use super::tracker::{FrameError, Tracker, TrackerConfigError, TrackerOutput};

/// Most periods a single [`TaskGenerator::step`] predicts the obstacles
/// ahead (a longer gap is treated as this many periods); the nominal
/// advances one period per step however late it is.
const MAX_ADVANCE: u64 = 5;

// ----------------------------------------------------------------- errors --

/// Setting up a [`TaskGenerator`] failed.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] TaskConfigError),
    /// The tracker refused its configuration.
    #[error("tracker: {0}")]
    Tracker(#[from] TrackerConfigError),
    /// The Kalman stage refused its configuration.
    #[error("kalman: {0}")]
    Kalman(#[from] KalmanConfigError),
    /// The MPC refused its configuration or the nominal trajectory.
    #[error("mpc: {0}")]
    Mpc(#[from] MpcError),
}

/// Why [`TaskGenerator::start`] refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StartError {
    /// The current position is not finite.
    #[error("current position is not finite")]
    NotFinite,
    /// The current position is too far from the nominal start.
    #[error(
        "current position is {distance_m:.3} m from the nominal start (tolerance {tolerance_m} m)"
    )]
    FarFromStart {
        /// Distance, m.
        distance_m: f64,
        /// `task.start_tolerance_m`.
        tolerance_m: f64,
    },
}

// ----------------------------------------------------------------- output --

/// What a [`TaskGenerator::step`] produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskStatus {
    /// Not started: the setpoint is meaningless.
    Idle,
    /// A new validated plan; the setpoint is its first point. Includes the
    /// MPC's `MaxIterations` (real-time iteration: the plan is valid,
    /// validated by the MPC and is its last good plan).
    Planned,
    /// The MPC failed (its shifted last good plan is used) or the setpoint
    /// failed validation (the previous setpoint is held).
    HoldingLastPlan,
    /// At the end of the nominal trajectory: the setpoint is its last point.
    Finished,
}

/// Diagnostics of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskDiagnostics {
    /// MPC status this step (`None` when the MPC did not run).
    pub mpc_status: Option<MpcStatus>,
    /// MPC cost (NaN when it failed or did not run).
    pub mpc_cost: f64,
    /// SQP iterations this step.
    pub sqp_iterations: u32,
    /// QP solves this step.
    pub qp_solves: u32,
    /// Kalman tracks fed to the MPC.
    pub tracks: u32,
    /// Smallest planar distance (m) between a plan point and an obstacle's
    /// predicted mean at that step, minus the obstacle radius and the
    /// flange radius; plan points above an obstacle's top (plus the flange
    /// radius) do not count (infinite without obstacles).
    pub min_predicted_clearance_m: f64,
    /// Progress rate along the nominal chosen by the time scaling.
    pub progress_rate: ProgressRate,
    /// Nominal index of the setpoint.
    pub nominal_index: usize,
    /// Setpoints rejected by validation since start.
    pub rejected_setpoints: u64,
    /// Tracks not fed to the MPC because it was full, since start.
    pub dropped_tracks: u64,
}

/// How fast the nominal index moves, per task period (time scaling).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressRate {
    /// One sample per period: the nominal's own timing.
    Normal,
    /// Two samples per period (at most twice the nominal speed).
    Double,
    /// The index holds.
    Pause,
    /// One sample back per period.
    Reverse,
}

/// One setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskOutput {
    /// Status.
    pub status: TaskStatus,
    /// Flange position setpoint for the end of this period, base frame, m.
    pub base_p_ee_m: Vector3<f64>,
    /// Flange velocity, (setpoint - previous setpoint) / period, m/s.
    pub base_v_ee_m_s: Vector3<f64>,
    /// Diagnostics.
    pub diag: TaskDiagnostics,
}

// -------------------------------------------------------------- generator --

/// Square root of the larger eigenvalue of the symmetric 2x2 `[a b; b d]`.
fn largest_sigma(a: f64, b: f64, d: f64) -> f64 {
    let mean = 0.5 * (a + d);
    let half = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (mean + half).max(0.0).sqrt()
}

/// The pipeline; see the module docs.
#[derive(Debug)]
pub struct TaskGenerator {
    period_ns: u64,
    period_s: f64,
    table_z_m: f64,
    flange_radius_m: f64,
    radii_m: Vec<f64>,
    /// Per class: the clearance a model's term must keep, flange centre to
    /// obstacle axis (radius + flange radius + `min_clearance_margin_m`), m.
    clearance_need_m: Vec<f64>,
    heights_m: Vec<f64>,
    /// Height of the flange centre above which an obstacle of the class
    /// cannot be touched (table + obstacle height + flange radius), m.
    over_top_m: Vec<f64>,
    retime_below_m: f64,
    max_retime_cycles: u64,
    /// Consecutive cycles of re-timed progress.
    retimed_cycles: u64,
    /// The last step held its setpoint (the next one does not advance).
    held: bool,
    /// The last step had a plan (solved, or the last good one shifted).
    plan_valid: bool,
    /// The last step's MPC solved.
    plan_solved: bool,
    /// Predicted separation of the last plan, m.
    last_plan_separation_m: f64,
    arrival_tol_m: f64,
    start_tol_m: f64,
    wait_timeout_cycles: u64,
    workspace_min: Vector3<f64>,
    workspace_max: Vector3<f64>,
    max_action: Vector3<f64>,
    tracker: Tracker,
    tracker_out: Box<TrackerOutput>,
    estimator: ObstacleEstimator,
    obstacles: PredictedObstacles,
    mpc: Mpc,
    gates: Vec<Option<usize>>,
    len: usize,
    // Run state.
    started: bool,
    finished: bool,
    last_step_ns: u64,
    index: usize,
    waited_cycles: u64,
    setpoint: Vector3<f64>,
    rejected: u64,
    /// The Kalman tracks are predicted up to here (ns; 0: not yet).
    tracks_ns: u64,
    /// Progress per period the separation monitor allows (`[0, 1]`).
    progress_scale: f64,
    /// Progress owed at that scale, periods (the index moves when >= 1).
    progress_credit: f64,
}

impl TaskGenerator {
    /// Validates the pieces and allocates everything (tracker buffers, the
    /// Kalman slots, the sampler, the prediction scratch, the obstacle
    /// buffer, the MPC with the nominal trajectory).
    pub fn new(cfg: &TaskConfig) -> Result<Self, TaskError> {
        cfg.validate("task config")?;
        let tracker = Tracker::new(cfg.tracker.clone())?;
        let estimator = ObstacleEstimator::new(&cfg.kalman, cfg.tracker.classes.len())?;
        let mut mpc = Mpc::new(cfg.mpc_config(), &cfg.obstacle_classes())?;
        let (nominal, gates) = cfg.nominal();
        mpc.set_nominal(&nominal)?;
        mpc.set_anchors(
            gates
                .iter()
                .enumerate()
                .filter(|(_, g)| g.is_some())
                .map(|(i, _)| i),
        );
        let obstacles = mpc.obstacle_buffer(cfg.kalman.samples_per_step);
        Ok(Self {
            period_ns: (cfg.period_s * 1e9).round() as u64,
            period_s: cfg.period_s,
            table_z_m: cfg.tracker.table_z_m,
            flange_radius_m: cfg.task.flange_radius_m,
            radii_m: cfg.tracker.classes.iter().map(|c| c.radius_m).collect(),
            clearance_need_m: cfg
                .tracker
                .classes
                .iter()
                .map(|c| c.radius_m + cfg.task.flange_radius_m + cfg.task.min_clearance_margin_m)
                .collect(),
            heights_m: cfg.tracker.classes.iter().map(|c| c.height_m).collect(),
            over_top_m: cfg
                .tracker
                .classes
                .iter()
                .map(|c| cfg.tracker.table_z_m + c.height_m + cfg.task.flange_radius_m)
                .collect(),
            retime_below_m: cfg.task.retime_below_separation_m,
            max_retime_cycles: (cfg.task.max_retime_s / cfg.period_s).round() as u64,
            retimed_cycles: 0,
            held: false,
            plan_valid: false,
            plan_solved: false,
            last_plan_separation_m: f64::INFINITY,
            arrival_tol_m: cfg.task.arrival_tolerance_m,
            start_tol_m: cfg.task.start_tolerance_m,
            wait_timeout_cycles: (cfg.task.wait_timeout_s / cfg.period_s).ceil() as u64,
            workspace_min: Vector3::from(cfg.mpc.workspace_min_m),
            workspace_max: Vector3::from(cfg.mpc.workspace_max_m),
            max_action: Vector3::from(cfg.mpc.max_action_m),
            tracker,
            tracker_out: Box::default(),
            estimator,
            obstacles,
            len: nominal.len(),
            gates,
            mpc,
            started: false,
            finished: false,
            last_step_ns: 0,
            index: 0,
            waited_cycles: 0,
            setpoint: nominal[0],
            rejected: 0,
            tracks_ns: 0,
            progress_scale: 1.0,
            progress_credit: 0.0,
        })
    }

    /// The nominal trajectory zeta^N.
    pub fn nominal(&self) -> &[Vector3<f64>] {
        self.mpc.nominal()
    }

    /// The MPC (plan, deviations, config).
    pub fn mpc(&self) -> &Mpc {
        &self.mpc
    }

    /// The tracker's output of the last accepted frame.
    pub fn tracker_output(&self) -> &TrackerOutput {
        &self.tracker_out
    }

    /// The obstacles fed to the MPC in the last step.
    pub fn obstacles(&self) -> &PredictedObstacles {
        &self.obstacles
    }

    /// True once [`step`](Self::step) reported [`TaskStatus::Finished`].
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// Begins the task at nominal index 0 from `current_base_p_m` (must be
    /// within `task.start_tolerance_m` of waypoint 0, see the module docs).
    /// Forgets the MPC warm start; keeps the tracks.
    ///
    /// # Real-time
    /// No allocation.
    pub fn start(&mut self, now_ns: u64, current_base_p_m: Vector3<f64>) -> Result<(), StartError> {
        if !current_base_p_m.iter().all(|v| v.is_finite()) {
            return Err(StartError::NotFinite);
        }
        let start = self.mpc.nominal()[0];
        let d = (current_base_p_m - start).norm();
        let tol = self.start_tol_m;
        if d > tol {
            return Err(StartError::FarFromStart {
                distance_m: d,
                tolerance_m: tol,
            });
        }
        self.mpc.reset();
        self.started = true;
        self.finished = false;
        self.last_step_ns = now_ns;
        if self.tracks_ns == 0 {
            self.tracks_ns = now_ns;
        }
        self.index = 0;
        self.waited_cycles = 0;
        self.retimed_cycles = 0;
        self.held = false;
        self.plan_valid = false;
        self.plan_solved = false;
        self.last_plan_separation_m = f64::INFINITY;
        self.setpoint = current_base_p_m;
        self.rejected = 0;
        self.estimator.reset_dropped();
        Ok(())
    }

    /// Processes one camera frame: the tracker, then the Kalman bookkeeping
    /// (a track the tracker confirmed gets a Kalman track under the same
    /// id, started at its measurement; a track the tracker dropped loses
    /// its Kalman track; a measurement is kept for the next
    /// [`step`](Self::step) to fuse). A refused frame changes nothing.
    ///
    /// # Real-time
    /// No allocation, no lock, no syscall.
    pub fn on_frame(
        &mut self,
        header: &CameraFrameHeader,
        pixels: &[u8],
    ) -> Result<(), FrameError> {
        self.tracker
            .process(header, pixels, &mut self.tracker_out)?;
        self.estimator.absorb(&self.tracker_out);
        Ok(())
    }

    /// Kalman bookkeeping for tracker output produced elsewhere (tests,
    /// replay): as [`on_frame`](Self::on_frame) after the tracker ran.
    ///
    /// # Real-time
    /// No allocation.
    pub fn on_tracker_output(&mut self, out: &TrackerOutput) {
        (*self.tracker_out).clone_from(out);
        self.estimator.absorb(&self.tracker_out);
    }

    /// The MPC's plan as the last [`step`](Self::step) left it: its points
    /// (the first is the setpoint it chose), and whether that step solved
    /// (else the last good plan, shifted). Empty before a first plan.
    pub fn plan(&self) -> (&[Vector3<f64>], bool) {
        if self.plan_valid {
            (self.mpc.plan(), self.plan_solved)
        } else {
            (&[], false)
        }
    }

    /// One task period at `now_ns`: runs the Kalman predict / update and
    /// the feed-forward sampling, chooses the progress rate (time scaling),
    /// advances the nominal index, runs the MPC and validates the setpoint
    /// (module docs).
    ///
    /// # Real-time
    /// No allocation in this crate's code. The MPC's exact QP paths do not
    /// allocate; its clarabel fallback makes one small allocation per solve
    /// (its solve timer), which the task thread's pool serves
    /// (`claim_task_pool`; tests/task_step_alloc.rs). No lock, no syscall.
    /// Bounded: the MPC's SQP iterations (see `Mpc::step`).
    pub fn step(&mut self, now_ns: u64) -> TaskOutput {
        // A plan only from this step (not a finished or idle one's).
        self.plan_valid = false;
        let mut diag = TaskDiagnostics {
            mpc_status: None,
            mpc_cost: f64::NAN,
            sqp_iterations: 0,
            qp_solves: 0,
            tracks: 0,
            min_predicted_clearance_m: f64::INFINITY,
            progress_rate: ProgressRate::Normal,
            nominal_index: self.index,
            rejected_setpoints: self.rejected,
            dropped_tracks: self.estimator.dropped(),
        };
        if !self.started {
            return TaskOutput {
                status: TaskStatus::Idle,
                base_p_ee_m: self.setpoint,
                base_v_ee_m_s: Vector3::zeros(),
                diag,
            };
        }
        let last = self.len - 1;
        if self.finished {
            diag.nominal_index = last;
            return TaskOutput {
                status: TaskStatus::Finished,
                base_p_ee_m: self.setpoint,
                base_v_ee_m_s: Vector3::zeros(),
                diag,
            };
        }
        // Periods elapsed since the last step (at least one: a step is a
        // period), capped: no catching up in a burst.
        let elapsed = now_ns.saturating_sub(self.last_step_ns);
        let periods = ((elapsed + self.period_ns / 2) / self.period_ns).clamp(1, MAX_ADVANCE);
        self.last_step_ns = now_ns;
        // The Kalman tracks may have been predicted between tasks
        // ([`Self::track`]): from where they are.
        let periods = if self.tracks_ns == 0 {
            periods
        } else {
            let elapsed = now_ns.saturating_sub(self.tracks_ns);
            ((elapsed + self.period_ns / 2) / self.period_ns).clamp(1, MAX_ADVANCE)
        };
        self.tracks_ns = now_ns;
        self.fill_obstacles(now_ns, periods);
        // After a held cycle the setpoint did not move: the nominal waits
        // for it (else the gap along the path grows past what the action
        // bound can close, and every later plan fails).
        let mut rate = if self.held {
            ProgressRate::Pause
        } else {
            self.choose_rate()
        };
        // The separation monitor slows the arm: the nominal moves on at the
        // same scale (on average), and waits while the arm is stopped.
        if self.progress_scale < 1.0 && rate != ProgressRate::Reverse {
            self.progress_credit += self.progress_scale;
            if self.progress_credit >= 1.0 {
                self.progress_credit -= 1.0;
            } else {
                rate = ProgressRate::Pause;
            }
        } else {
            self.progress_credit = 0.0;
        }
        diag.progress_rate = rate;
        // One period of progress per step, however late the step: a late
        // loop slows the task down instead of jumping the nominal ahead of
        // the setpoint (the obstacles' prediction does use the elapsed
        // periods).
        match rate {
            ProgressRate::Normal => self.advance_index(),
            ProgressRate::Double => {
                self.advance_index();
                // Not twice at a `wait` waypoint: its timeout counts
                // periods, not calls.
                if self.gates[self.index].is_none() {
                    self.advance_index();
                }
            }
            ProgressRate::Pause => {}
            ProgressRate::Reverse => self.retreat_index(),
        }
        diag.nominal_index = self.index;

        diag.tracks = self.obstacles.len() as u32;

        let prev = self.setpoint;
        let out = self.mpc.step(&MpcInput {
            index: self.index,
            current_m: prev,
            obstacles: &self.obstacles,
        });
        diag.mpc_status = Some(out.status);
        diag.mpc_cost = out.cost;
        diag.sqp_iterations = out.sqp_iterations;
        diag.qp_solves = out.qp_solves;
        let mut status = if out.status.is_ok() {
            TaskStatus::Planned
        } else {
            TaskStatus::HoldingLastPlan
        };
        let have_plan = out.status.is_ok() || self.mpc.last_good_plan().is_some();
        let candidate = if have_plan { self.mpc.plan()[0] } else { prev };
        if self.valid_setpoint(&prev, &candidate) {
            self.setpoint = candidate;
        } else {
            self.rejected += 1;
            status = TaskStatus::HoldingLastPlan;
        }
        if !have_plan {
            status = TaskStatus::HoldingLastPlan;
        }
        self.held = status == TaskStatus::HoldingLastPlan;
        self.plan_valid = have_plan;
        self.plan_solved = out.status.is_ok();
        diag.rejected_setpoints = self.rejected;
        diag.dropped_tracks = self.estimator.dropped();
        diag.min_predicted_clearance_m = self.min_predicted_clearance();
        self.last_plan_separation_m = diag.min_predicted_clearance_m;

        if self.index == last
            && (self.setpoint - self.mpc.nominal()[last]).norm() <= self.arrival_tol_m
        {
            self.finished = true;
            status = TaskStatus::Finished;
        }
        TaskOutput {
            status,
            base_p_ee_m: self.setpoint,
            base_v_ee_m_s: (self.setpoint - prev) / self.period_s,
            diag,
        }
    }

    /// Time scaling, beyond the paper: its deviations stay in the normal
    /// plane of the nominal, so an obstacle moving along the path (or
    /// crossing it where the normal-plane escape runs into a bound) cannot
    /// be evaded at the nominal's timing. When the last plan (deviations
    /// included, so a static obstacle the MPC passes sideways does not
    /// count) came within `retime_below_separation_m` of an obstacle's
    /// prediction, the rate whose nominal keeps the largest predicted
    /// separation over the horizon is taken (normal, double, pause or
    /// reverse; ties keep the earlier), for at most `max_retime_s` at a
    /// stretch. The MPC then plans around the re-timed nominal as usual.
    ///
    /// # Real-time
    /// No allocation: four passes over the horizon and the obstacles.
    fn choose_rate(&mut self) -> ProgressRate {
        if self.obstacles.is_empty() || self.retimed_cycles >= self.max_retime_cycles {
            self.retimed_cycles = 0;
            return ProgressRate::Normal;
        }
        if self.last_plan_separation_m >= self.retime_below_m {
            self.retimed_cycles = 0;
            return ProgressRate::Normal;
        }
        let normal = self.nominal_separation(1);
        let mut best = (ProgressRate::Normal, normal);
        for (rate, step) in [
            (ProgressRate::Double, 2),
            (ProgressRate::Pause, 0),
            (ProgressRate::Reverse, -1),
        ] {
            let sep = self.nominal_separation(step);
            if sep > best.1 + 1e-3 {
                best = (rate, sep);
            }
        }
        if best.0 != ProgressRate::Normal {
            self.retimed_cycles += 1;
        }
        best.0
    }

    /// Smallest predicted separation (m, as in
    /// [`TaskDiagnostics::min_predicted_clearance_m`]) between the nominal
    /// walked at `step` samples per period from the current index and the
    /// obstacles' predictions over the horizon.
    fn nominal_separation(&self, step: i64) -> f64 {
        let nominal = self.mpc.nominal();
        let last = self.len as i64 - 1;
        let horizon = self.obstacles.horizon_steps();
        let mut best = f64::INFINITY;
        for j in 0..self.obstacles.len() {
            let class = self.obstacles.class(j);
            let r = self.radii_m[class] + self.flange_radius_m;
            for t in 0..=horizon {
                let i = (self.index as i64 + step * t as i64).clamp(0, last) as usize;
                let x = nominal[i];
                if x.z > self.over_top_m[class] {
                    continue;
                }
                let y = if t == 0 {
                    *self.obstacles.filtered(j)
                } else {
                    let s = self.obstacles.samples(j, t);
                    s.iter().sum::<Vector3<f64>>() / s.len() as f64
                };
                best = best.min((x.xy() - y.xy()).norm() - r);
            }
        }
        best
    }

    /// One sample back along the nominal, never onto or past a `wait`
    /// waypoint (a grasp or a release is not undone).
    fn retreat_index(&mut self) {
        if self.index > 0
            && self.gates[self.index - 1].is_none()
            && self.gates[self.index].is_none()
        {
            self.index -= 1;
        }
    }

    fn advance_index(&mut self) {
        let last = self.len - 1;
        if self.index >= last {
            return;
        }
        if self.gates[self.index].is_some() {
            let target = self.mpc.nominal()[self.index];
            let arrived = (self.setpoint - target).norm() <= self.arrival_tol_m;
            if !arrived && self.waited_cycles < self.wait_timeout_cycles {
                self.waited_cycles += 1;
                return;
            }
        }
        self.waited_cycles = 0;
        self.index += 1;
    }

    /// Kalman predict (one per elapsed period) and update with the newest
    /// measurement (moved to `now` by the filter's velocity), then the
    /// filtered positions and feed-forward samples into the MPC buffer.
    fn fill_obstacles(&mut self, now_ns: u64, periods: u64) {
        self.estimator.advance(now_ns, periods);
        self.estimator.fill(&mut self.obstacles, self.table_z_m);
    }

    /// The speed scale of the separation monitor (`[0, 1]`), for the next
    /// [`step`](Self::step)'s progress along the nominal.
    pub fn set_progress_scale(&mut self, scale: f64) {
        self.progress_scale = if scale.is_finite() {
            scale.clamp(0.0, 1.0)
        } else {
            0.0
        };
    }

    /// Between tasks (no [`step`](Self::step) this period): the Kalman
    /// predict (one per elapsed period) and update of every track, so the
    /// estimates stay current for the separation monitor and a task starts
    /// on filtered tracks.
    ///
    /// # Real-time
    /// No allocation.
    pub fn track(&mut self, now_ns: u64) {
        let periods = if self.tracks_ns == 0 {
            1
        } else {
            let elapsed = now_ns.saturating_sub(self.tracks_ns);
            if elapsed < self.period_ns / 2 {
                return; // already predicted to now
            }
            ((elapsed + self.period_ns / 2) / self.period_ns).clamp(1, MAX_ADVANCE)
        };
        self.tracks_ns = now_ns;
        self.estimator.advance(now_ns, periods);
    }

    /// The current Kalman tracks, for the separation monitor
    /// (`apprentice/obstacle_tracks`): estimates at the last predict, each
    /// with its largest position and velocity standard deviations.
    ///
    /// # Real-time
    /// No allocation.
    pub fn fill_tracks(&self, out: &mut shm_schemas::ObstacleTracks) {
        out.stamp_ns = self.tracks_ns;
        out.source_frame_stamp_ns = self.estimator.fused_frame_stamp_ns();
        let mut n = 0;
        for slot in self.estimator.tracks() {
            let Some(dst) = out.tracks.get_mut(n) else {
                break;
            };
            let p = slot.track.position_m();
            let v = slot.track.velocity_m_s();
            if !(p.x.is_finite() && p.y.is_finite() && v.x.is_finite() && v.y.is_finite()) {
                continue;
            }
            let cov = slot.track.covariance();
            *dst = shm_schemas::TrackedObstacle {
                base_p_m: [p.x, p.y, self.table_z_m],
                base_v_m_s: [v.x, v.y, 0.0],
                position_sigma_m: largest_sigma(cov[(0, 0)], cov[(0, 1)], cov[(1, 1)]),
                velocity_sigma_m_s: largest_sigma(cov[(2, 2)], cov[(2, 3)], cov[(3, 3)]),
                radius_m: self.radii_m[slot.class_id],
                height_m: self.heights_m[slot.class_id],
                measured_stamp_ns: slot.measured_ns,
                id: slot.id,
                class_id: slot.class_id as u32,
            };
            n += 1;
        }
        out.count = n as u32;
    }

    /// Stamp (CLOCK_MONOTONIC, ns) of the newest camera frame whose
    /// measurement has reached the plan, i.e. the newest frame the last
    /// setpoint reflects; 0 before the first.
    pub fn fused_frame_stamp_ns(&self) -> u64 {
        self.estimator.fused_frame_stamp_ns()
    }

    fn valid_setpoint(&self, prev: &Vector3<f64>, x: &Vector3<f64>) -> bool {
        const EPS: f64 = 1e-9;
        (0..3).all(|i| {
            x[i].is_finite()
                && x[i] >= self.workspace_min[i] - EPS
                && x[i] <= self.workspace_max[i] + EPS
                && (x[i] - prev[i]).abs() <= self.max_action[i] + EPS
        })
    }

    fn min_predicted_clearance(&self) -> f64 {
        let plan = self.mpc.plan();
        let mut best = f64::INFINITY;
        for j in 0..self.obstacles.len() {
            let class = self.obstacles.class(j);
            let r = self.radii_m[class] + self.flange_radius_m;
            for (t, x) in plan.iter().enumerate() {
                // Above the obstacle's top it cannot be touched.
                if x.z > self.over_top_m[class] {
                    continue;
                }
                let y = if t == 0 {
                    *self.obstacles.filtered(j)
                } else {
                    let s = self
                        .obstacles
                        .samples(j, t.min(self.obstacles.horizon_steps()));
                    s.iter().sum::<Vector3<f64>>() / s.len() as f64
                };
                best = best.min((x.xy() - y.xy()).norm() - r);
            }
        }
        best
    }
}
