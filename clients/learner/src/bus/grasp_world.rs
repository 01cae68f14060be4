//! The grasp task through the real processes: [`BusWorld`] runs the
//! experiments of [`crate::iedl::experiment`] with each primitive executed
//! by the daemon on the servo and judged by `apprentice-sim-world`, and
//! with demonstrations asked for on the bus (answered by the simulated
//! teacher or a person through `apprentice teach grasp`).
//!
//! A trial (docs/SCHEMAS.md, "Grasp task"): move to the primitive's first
//! pose; `GraspTrial` BEGIN (the scene places the object and watches the
//! hand); publish the primitive as a `PosePath` and `FollowPath` it; when
//! the motion has arrived, CLOSE; the scene's `GraspOutcome` is the reward.
//! A primitive the daemon refuses or cannot finish counts as a failure
//! (reward -1), like an invalid primitive in the headless mode.
//!
//! Every trial is also evaluated headless (the same scene on the poses the
//! primitive generates): [`BusWorld::log`] keeps both rewards, the measure
//! of agreement between the two modes.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use apprentice_daemon::rt::monotonic_ns;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::Serialize;
use shm_schemas::{
    CommandKind, CommandRequest, DemoRequest, GraspDemonstration, GraspOutcome, GraspTrial,
    PosePath, demo_status, grasp_phase, services,
};

use crate::iedl::arm_world::ArmWorld;
use crate::iedl::experiment::{DemoAsk, ExperimentError, GraspWorld};
use crate::iedl::grasp::{GraspResult, GraspScene, Trial};
use crate::iedl::imitation::Demonstrated;
use crate::iedl::primitive::{Generation, Pose, Primitive};
use crate::iedl::tracking::TrackingModel;
use crate::iedl::trial::{
    BusTrial, MAX_RUNS, TRACKING_TOLERANCE_M, accepted_dt_s, approach_request, fill_path,
    is_system_fault, joints_request,
};

use super::daemon_client::{ClientError, DaemonClient};
use super::teacher_ports::demonstrated;
use super::{bus, port};

type Svc = ipc::Service;

/// How the bus world waits.
#[derive(Debug, Clone, PartialEq)]
pub struct BusOptions {
    /// Bus prefix (None: `$APPRENTICE_BUS_PREFIX`, else `apprentice_`).
    pub prefix: Option<String>,
    /// How long to wait for a demonstration (None: as long as it takes).
    pub demo_timeout: Option<Duration>,
    /// How long to wait for the scene (at start and for each outcome).
    pub scene_timeout: Duration,
}

impl Default for BusOptions {
    fn default() -> Self {
        Self {
            prefix: None,
            demo_timeout: None,
            scene_timeout: Duration::from_secs(5),
        }
    }
}

/// A demonstration request as the learner made it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BusRequest {
    /// The request id on the bus.
    pub request_id: u64,
    /// The trial that asked.
    pub trial: usize,
    /// The robot's object, m.
    pub object_m: [f64; 2],
    /// Answered with a demonstration (false: declined or refused).
    pub answered: bool,
    /// Why an answer was not used.
    pub refused: Option<String>,
    /// How long the answer took, s.
    pub wait_s: f64,
}

/// Why the daemon did not run a primitive to its end: the message and the
/// daemon's code.
type RunError = (String, Option<shm_schemas::ErrorCode>);

/// The grasp world of the real processes.
pub struct BusWorld {
    daemon: DaemonClient,
    _node: Node<Svc>,
    path_pub: Publisher<Svc, PosePath, ()>,
    trial_pub: Publisher<Svc, GraspTrial, ()>,
    outcome_sub: Subscriber<Svc, GraspOutcome, ()>,
    request_pub: Publisher<Svc, DemoRequest, ()>,
    demo_sub: Subscriber<Svc, GraspDemonstration, ()>,
    options: BusOptions,
    /// Ids of paths, trials and requests (unique per process and start).
    next_id: u64,
    /// Sample counters per topic: paths, trials, requests (each topic's
    /// `seq` rises by one, as docs/SCHEMAS.md promises).
    seq: [u64; 3],
    path: Box<PosePath>,
    /// The daemon's IK cycle, to slow a path down until the arm follows it.
    tracking: TrackingModel,
    /// The stretch and predicted deviation of the last path sent.
    last_tracking: Option<(f64, f64)>,
    /// The joints when the world attached: where a failed trial resets to.
    home_q_rad: Vec<f64>,
    log: Vec<BusTrial>,
    requests: Vec<BusRequest>,
}

impl BusWorld {
    /// Attaches to the daemon and the scene; fails within
    /// `options.scene_timeout` if either is missing.
    pub fn connect(options: BusOptions) -> Result<Self, ExperimentError> {
        let mut daemon = DaemonClient::connect(options.prefix.as_deref()).map_err(bus)?;
        let mut status = daemon.status(Duration::from_secs(2)).map_err(bus)?;
        // Home is a measured posture: wait out the daemon's start.
        let start = Instant::now();
        while status.mode == shm_schemas::DaemonMode::Starting as u32 {
            if start.elapsed() > options.scene_timeout {
                return Err(ExperimentError::World(
                    "the daemon has no joint state (is the servo running?)".into(),
                ));
            }
            status = daemon
                .status_after(status.stamp_ns, Duration::from_secs(2))
                .map_err(bus)?;
        }
        let n = (status.joint_count as usize).min(shm_schemas::MAX_JOINTS);
        let home_q_rad = status.q_measured_rad[..n].to_vec();
        let prefix = daemon.prefix().to_owned();
        let config = services::bus_config(Some(&prefix)).map_err(bus)?;
        let name = format!("apprentice-grasp-learner-{}", std::process::id());
        let node = services::node::<Svc>(&name, &config).map_err(bus)?;
        let trial_service = services::grasp_trial(&node).map_err(bus)?;
        let world = Self {
            path_pub: services::pose_path(&node)
                .map_err(bus)?
                .publisher_builder()
                .create()
                .map_err(port("path publisher"))?,
            trial_pub: trial_service
                .publisher_builder()
                .create()
                .map_err(port("grasp trial publisher"))?,
            outcome_sub: services::grasp_outcome(&node)
                .map_err(bus)?
                .subscriber_builder()
                .create()
                .map_err(port("grasp outcome subscriber"))?,
            request_pub: services::demo_request(&node)
                .map_err(bus)?
                .publisher_builder()
                .create()
                .map_err(port("demonstration request publisher"))?,
            demo_sub: services::grasp_demonstration(&node)
                .map_err(bus)?
                .subscriber_builder()
                .create()
                .map_err(port("demonstration subscriber"))?,
            daemon,
            _node: node,
            next_id: (u64::from(std::process::id()) << 32) | (monotonic_ns() & 0xffff) << 16,
            seq: [0; 3],
            path: Box::default(),
            tracking: TrackingModel::embedded().map_err(ExperimentError::World)?,
            last_tracking: None,
            home_q_rad,
            options,
            log: Vec::new(),
            requests: Vec::new(),
        };
        // The scene subscribes to trials; without it no trial is judged.
        let start = Instant::now();
        while trial_service.dynamic_config().number_of_subscribers() == 0 {
            if start.elapsed() > world.options.scene_timeout {
                return Err(ExperimentError::World(format!(
                    "no grasp scene on bus prefix '{prefix}' (nothing subscribes to {} within {} s): start apprentice-sim-world",
                    services::GRASP_TRIAL,
                    world.options.scene_timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(world)
    }

    /// Every trial executed so far.
    pub fn log(&self) -> &[BusTrial] {
        &self.log
    }

    /// Every demonstration request so far.
    pub fn requests(&self) -> &[BusRequest] {
        &self.requests
    }

    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    fn stamp(&mut self, topic: usize) -> (u64, u64) {
        self.seq[topic] += 1;
        (monotonic_ns(), self.seq[topic])
    }

    fn send_trial(
        &mut self,
        trial_id: u64,
        phase: u32,
        scene: &GraspScene,
    ) -> Result<(), ExperimentError> {
        let (stamp_ns, seq) = self.stamp(TRIALS);
        let t = GraspTrial {
            stamp_ns,
            seq,
            trial_id,
            phase,
            reserved: 0,
            scene: scene.to_spec(),
        };
        self.trial_pub
            .send_copy(t)
            .map(|_| ())
            .map_err(port("sending a grasp trial"))
    }

    fn outcome(&mut self, trial_id: u64) -> Result<GraspOutcome, ExperimentError> {
        let start = Instant::now();
        loop {
            while let Some(o) = self
                .outcome_sub
                .receive()
                .map_err(port("receiving a grasp outcome"))?
            {
                if o.trial_id == trial_id {
                    return Ok(*o);
                }
            }
            if start.elapsed() > self.options.scene_timeout {
                return Err(ExperimentError::World(format!(
                    "no grasp outcome for trial {trial_id} within {} s: is apprentice-sim-world still running?",
                    self.options.scene_timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The path of `poses` at a multiple of their interval that fits.
    fn fill_path(&mut self, poses: &[Pose], dt_s: f64) -> Result<u64, ExperimentError> {
        let path_id = self.id();
        let (stamp_ns, seq) = self.stamp(PATHS);
        let p = &mut *self.path;
        p.stamp_ns = stamp_ns;
        p.seq = seq;
        p.path_id = path_id;
        fill_path(p, poses, dt_s);
        Ok(path_id)
    }

    fn run_on_daemon(
        &mut self,
        scene: &GraspScene,
        poses: &[Pose],
        dt_s: f64,
    ) -> Result<Result<GraspOutcome, RunError>, ExperimentError> {
        let approach = approach_request(&poses[0]);
        let refused = |e: ClientError| -> Result<Result<GraspOutcome, RunError>, ExperimentError> {
            match e {
                ClientError::MotionFailed { code, .. } => Ok(Err((e.to_string(), Some(code)))),
                ClientError::Refused { code, .. } => Ok(Err((e.to_string(), Some(code)))),
                ClientError::Timeout { .. } => Ok(Err((e.to_string(), None))),
                other => Err(bus(other)),
            }
        };
        match self
            .daemon
            .request(approach, Duration::from_secs(3))
            .and_then(|r| {
                self.daemon
                    .wait_motion(r.motion_id, Duration::from_secs(20))
            }) {
            Ok(_) => {}
            Err(e) => return refused(e),
        }
        // Where the approach left the joints: the path is tried through the
        // daemon's IK from there and slowed down until the arm follows it
        // within TRACKING_TOLERANCE_M (the same poses: the same reward).
        let status = self.daemon.status(Duration::from_secs(2)).map_err(bus)?;
        let n = (status.joint_count as usize).min(shm_schemas::MAX_JOINTS);
        let path_id = self.fill_path(poses, dt_s)?;
        let (stretch, tracked) = self.tracking.stretch(
            &self.path,
            &status.q_measured_rad[..n],
            TRACKING_TOLERANCE_M,
        );
        self.path.dt_ns = (self.path.dt_ns as f64 * stretch).round() as u64;
        self.last_tracking = Some((stretch, tracked.deviation_m()));
        let trial_id = self.id();
        self.send_trial(trial_id, grasp_phase::BEGIN, scene)?;
        self.path_pub
            .send_copy(*self.path)
            .map_err(port("sending the path"))?;
        let duration_s = (self.path.pose_count as f64 - 1.0) * self.path.dt_ns as f64 * 1e-9;
        let follow = CommandRequest {
            kind: CommandKind::FollowPath as u32,
            path_id,
            ..CommandRequest::default()
        };
        let timeout = Duration::from_secs_f64(duration_s + 15.0);
        if let Err(e) = self
            .daemon
            .request(follow, Duration::from_secs(3))
            .and_then(|r| self.daemon.wait_motion(r.motion_id, timeout))
        {
            self.send_trial(trial_id, grasp_phase::ABORT, scene)?;
            return refused(e);
        }
        self.send_trial(trial_id, grasp_phase::CLOSE, scene)?;
        Ok(Ok(self.outcome(trial_id)?))
    }
}

const PATHS: usize = 0;
const TRIALS: usize = 1;
const REQUESTS: usize = 2;

impl BusWorld {
    /// Moves the joints to the posture the arm had when the world attached.
    fn go_home(&mut self) -> Result<(), ExperimentError> {
        let req = joints_request(&self.home_q_rad);
        let mut runs = 0;
        loop {
            runs += 1;
            // The daemon stopped the failed run by itself and holds until
            // resumed: the experimenter resumes it (the trial's log entry
            // already says why the run failed).
            self.daemon
                .resume_after_fault(Duration::from_secs(5))
                .map_err(|e| {
                    ExperimentError::World(format!(
                        "cannot resume the daemon after a failed trial: {e}"
                    ))
                })?;
            match self
                .daemon
                .request(req, Duration::from_secs(3))
                .and_then(|r| {
                    self.daemon
                        .wait_motion(r.motion_id, Duration::from_secs(20))
                }) {
                Ok(_) => return Ok(()),
                // A host stall stops this motion like any other, or has the
                // daemon refuse it while it recovers (not ready): again.
                Err(ClientError::MotionFailed { code, .. } | ClientError::Refused { code, .. })
                    if is_system_fault(code) && runs < MAX_RUNS =>
                {
                    std::thread::sleep(Duration::from_millis(500));
                }
                Err(e) => {
                    return Err(ExperimentError::World(format!(
                        "cannot bring the arm home after a failed trial: {e}"
                    )));
                }
            }
        }
    }
}

impl BusWorld {
    /// [`Self::run_on_daemon`], repeated (up to [`MAX_RUNS`]) when the
    /// daemon stopped the motion for a reason that says nothing about the
    /// primitive: the reward model must not learn a host stall as a bad
    /// action.
    fn run_retrying(
        &mut self,
        scene: &GraspScene,
        poses: &[Pose],
        dt_s: f64,
        entry: &mut BusTrial,
    ) -> Result<Result<GraspOutcome, String>, ExperimentError> {
        loop {
            let run = self.run_on_daemon(scene, poses, dt_s)?;
            if run.is_err() {
                // Wherever the failed motion left the arm (at a joint
                // limit, far from any start), the next run begins at home,
                // as an experimenter would reset the robot.
                self.go_home()?;
            }
            match run {
                Err((why, Some(code))) if is_system_fault(code) && entry.retries + 1 < MAX_RUNS => {
                    entry.retries += 1;
                    entry.retry_reason = Some(why);
                    // The daemon recovered into a hold by itself and
                    // `go_home` resumed it explicitly.
                    std::thread::sleep(Duration::from_millis(500));
                }
                Err((why, _)) => return Ok(Err(why)),
                Ok(o) => return Ok(Ok(o)),
            }
        }
    }
}

impl GraspWorld for BusWorld {
    fn demonstrate(
        &mut self,
        object_m: [f64; 2],
        seed: u64,
        ask: &DemoAsk,
    ) -> Result<Option<Demonstrated>, ExperimentError> {
        let request_id = self.id();
        let start = Instant::now();
        let mut last_sent: Option<Instant> = None;
        let mut record = BusRequest {
            request_id,
            trial: ask.trial,
            object_m,
            answered: false,
            refused: None,
            wait_s: 0.0,
        };
        let answer = loop {
            // Repeated every 2 s (same id): a teacher that attaches late, or
            // missed it, still sees it.
            if last_sent.is_none_or(|t| t.elapsed() > Duration::from_secs(2)) {
                let (stamp_ns, seq) = self.stamp(REQUESTS);
                self.request_pub
                    .send_copy(DemoRequest {
                        stamp_ns,
                        seq,
                        request_id,
                        object_base_p_m: object_m,
                        trial: ask.trial as u64,
                        degraded_value: ask.degraded_value,
                        teacher_seed: seed,
                    })
                    .map_err(port("sending a demonstration request"))?;
                last_sent = Some(Instant::now());
            }
            let mut found = None;
            while let Some(d) = self
                .demo_sub
                .receive()
                .map_err(port("receiving a demonstration"))?
            {
                if d.request_id == request_id {
                    found = Some(Box::new(*d));
                }
            }
            if let Some(d) = found {
                break d;
            }
            if let Some(limit) = self.options.demo_timeout
                && start.elapsed() > limit
            {
                return Err(ExperimentError::World(format!(
                    "no demonstration for request {request_id} within {} s: is a teacher (`apprentice teach grasp`) attached?",
                    limit.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        record.wait_s = start.elapsed().as_secs_f64();
        let result = if answer.status == demo_status::DECLINED {
            record.refused = Some("declined by the teacher".into());
            None
        } else {
            let d = demonstrated(&answer);
            match d.check() {
                Ok(()) => {
                    record.answered = true;
                    Some(d)
                }
                Err(e) => {
                    // A bad sample from a peer is refused, never imitated.
                    let why = format!("refused the answer to request {request_id}: {e}");
                    eprintln!("apprentice-learner: {why}");
                    record.refused = Some(why);
                    None
                }
            }
        };
        self.requests.push(record);
        Ok(result)
    }

    fn execute(
        &mut self,
        scene: &GraspScene,
        prim: &Primitive,
        g: &Generation,
    ) -> Result<Trial, ExperimentError> {
        let t0 = Instant::now();
        let mut entry = BusTrial::new(self.log.len(), scene, prim, g);
        let trial = match prim.generate(g) {
            Err(_) => Trial::invalid(),
            Ok(poses) if poses.len() < 2 => Trial::invalid(),
            Ok(poses) => {
                let dt_s = accepted_dt_s(&poses, g);
                match self.run_retrying(scene, &poses, dt_s, &mut entry)? {
                    Ok(o) => {
                        entry.path_poses = self.path.pose_count as usize;
                        entry.path_dt_s = self.path.dt_ns as f64 * 1e-9;
                        if let Some((s, e)) = self.last_tracking {
                            entry.tracking_stretch = s;
                            entry.tracking_error_m = e;
                        }
                        let result = wire_result(&o).ok_or_else(|| {
                        ExperimentError::World(format!(
                            "the scene judged trial {} without a hand sample (result {}): does apprentice-sim-world receive the joint state?",
                            o.trial_id, o.result
                        ))
                    })?;
                        Trial::from_result(Some(result))
                    }
                    Err(why) => {
                        entry.daemon_error = Some(why);
                        Trial::invalid()
                    }
                }
            }
        };
        entry.reward = trial.reward;
        entry.result = trial.result.name();
        entry.wall_s = t0.elapsed().as_secs_f64();
        self.log.push(entry);
        Ok(trial)
    }
}

/// The scene's verdict from the wire (`None`: no sample, or an unknown
/// code).
fn wire_result(o: &GraspOutcome) -> Option<GraspResult> {
    use shm_schemas::GraspResult as W;
    Some(match W::from_u32(o.result)? {
        W::Grasped => GraspResult::Grasped {
            displacement_m: o.value_m,
        },
        W::Missed => GraspResult::Missed {
            distance_m: o.value_m,
        },
        W::Collision => GraspResult::Collision {
            sample: o.sample_index as usize,
        },
        W::Workspace => GraspResult::WorkspaceFailure {
            sample: o.sample_index as usize,
        },
        W::NoSamples => return None,
    })
}

/// How the two modes agreed on the same primitives.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Agreement {
    /// Trials compared.
    pub trials: usize,
    /// Mean |reward on the bus - headless reward of the same primitive|.
    pub mean_abs_reward_diff: f64,
    /// The largest such difference.
    pub max_abs_reward_diff: f64,
    /// Trials whose outcome (grasped, missed, collision, ...) differed.
    pub outcome_mismatches: usize,
    /// Primitives the daemon refused or could not finish.
    pub daemon_refusals: usize,
    /// Mean wall time per trial, s.
    pub mean_trial_wall_s: f64,
}

impl Agreement {
    /// Of a bus world's log.
    pub fn of(log: &[BusTrial]) -> Self {
        let n = log.len().max(1) as f64;
        let diffs: Vec<f64> = log
            .iter()
            .map(|t| (t.reward - t.headless_reward).abs())
            .collect();
        Self {
            trials: log.len(),
            mean_abs_reward_diff: diffs.iter().sum::<f64>() / n,
            max_abs_reward_diff: diffs.iter().copied().fold(0.0, f64::max),
            outcome_mismatches: log.iter().filter(|t| t.result != t.headless_result).count(),
            daemon_refusals: log.iter().filter(|t| t.daemon_error.is_some()).count(),
            mean_trial_wall_s: log.iter().map(|t| t.wall_s).sum::<f64>() / n,
        }
    }
}

/// Two runs of the same seeds compared trial by trial (the bus and the
/// arm in the loop). The learner decides from the rewards, so the actions
/// drift apart as the runs' small reward differences reach the GP, and
/// once a decision differs in kind (a perturbed second search in one run
/// only) the runs draw their object places differently too. Trials are
/// compared up to the first object place that differs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunAgreement {
    /// Trials in the shorter run.
    pub trials: usize,
    /// Trials before the first one whose object stood elsewhere: those
    /// compared below.
    pub aligned_trials: usize,
    /// Aligned trials with different outcomes.
    pub outcome_mismatches: usize,
    /// Mean |reward difference| over the aligned trials.
    pub mean_abs_reward_diff: f64,
    /// Largest |reward difference| over the aligned trials.
    pub max_abs_reward_diff: f64,
    /// Aligned trials whose offsets agree within 1 um.
    pub same_action: usize,
    /// Largest distance between the two runs' offsets, aligned trials, m.
    pub max_action_diff_m: f64,
}

impl RunAgreement {
    /// `a` against `b`, trial by trial.
    pub fn of(a: &[BusTrial], b: &[BusTrial]) -> Self {
        let dist = |x: [f64; 2], y: [f64; 2]| (x[0] - y[0]).hypot(x[1] - y[1]);
        let trials = a.len().min(b.len());
        let aligned = a
            .iter()
            .zip(b)
            .position(|(x, y)| dist(x.object_m, y.object_m) > 1e-9)
            .unwrap_or(trials);
        let pairs = || a.iter().zip(b).take(aligned);
        let diffs: Vec<f64> = pairs().map(|(x, y)| (x.reward - y.reward).abs()).collect();
        Self {
            trials,
            aligned_trials: aligned,
            outcome_mismatches: pairs().filter(|(x, y)| x.result != y.result).count(),
            mean_abs_reward_diff: diffs.iter().sum::<f64>() / aligned.max(1) as f64,
            max_abs_reward_diff: diffs.iter().copied().fold(0.0, f64::max),
            same_action: pairs()
                .filter(|(x, y)| dist(x.offset_m, y.offset_m) < 1e-6)
                .count(),
            max_action_diff_m: pairs()
                .map(|(x, y)| dist(x.offset_m, y.offset_m))
                .fold(0.0, f64::max),
        }
    }
}

#[cfg(test)]
mod run_agreement_tests {
    use super::*;

    fn trial(
        object_m: [f64; 2],
        offset_m: [f64; 2],
        reward: f64,
        result: &'static str,
    ) -> BusTrial {
        BusTrial {
            index: 0,
            object_m,
            offset_m,
            reward,
            result,
            headless_reward: reward,
            headless_result: result,
            daemon_error: None,
            retries: 0,
            retry_reason: None,
            path_poses: 0,
            path_dt_s: 0.0,
            tracking_stretch: 1.0,
            tracking_error_m: 0.0,
            wall_s: 0.0,
        }
    }

    #[test]
    fn runs_are_compared_until_their_object_places_part() {
        let a = [
            trial([0.5, 0.0], [0.1, 0.0], 0.9, "grasped"),
            trial([0.5, 0.1], [0.1, 0.0], 0.8, "grasped"),
            trial([0.5, 0.2], [0.1, 0.0], 0.7, "grasped"),
        ];
        let b = [
            trial([0.5, 0.0], [0.1, 0.0], 0.9, "grasped"),
            trial([0.5, 0.1], [0.1, 0.002], -1.0, "invalid"),
            // Elsewhere: not compared.
            trial([0.4, 0.2], [0.1, 0.0], 0.0, "missed"),
        ];
        let r = RunAgreement::of(&a, &b);
        assert_eq!((r.trials, r.aligned_trials), (3, 2));
        assert_eq!(r.outcome_mismatches, 1);
        assert!((r.mean_abs_reward_diff - 0.9).abs() < 1e-12);
        assert!((r.max_abs_reward_diff - 1.8).abs() < 1e-12);
        assert_eq!(r.same_action, 1);
        assert!((r.max_action_diff_m - 0.002).abs() < 1e-12);
    }
}

/// One seed of the fixed-object experiment in the three modes (ours only:
/// the random searches are compared headless). Each pair of figures is:
/// full system, headless on the poses, headless with the arm in the loop
/// ([`crate::iedl::arm_world`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FixedObjectRun {
    /// The seed.
    pub seed: u64,
    /// Reward of the imitated demonstration.
    pub imitation_reward: [f64; 3],
    /// First trial whose best reward so far reached 0.995.
    pub trials_to_0995: [Option<usize>; 3],
    /// Mean reward of the last 10 trials.
    pub mean_reward_last_10: [f64; 3],
    /// Trials with a reward <= 0.
    pub failed_trials: [usize; 3],
    /// Every trial on the bus.
    pub trials: Vec<crate::iedl::experiment::TrialRecord>,
}

/// One seed of the workspace experiment in the three modes: each triple
/// is full system, headless on the poses, headless with the arm in the
/// loop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkspaceRun {
    /// The seed.
    pub seed: u64,
    /// Demonstrations asked for.
    pub demonstrations: [usize; 3],
    /// The trial of the last demonstration.
    pub last_demonstration_trial: [Option<usize>; 3],
    /// Median reward of the last 100 trials (or all, if fewer).
    pub median_reward_last_100: [f64; 3],
    /// Trials with a reward <= 0.
    pub failed_trials: [usize; 3],
    /// Every trial on the bus.
    pub trials: Vec<crate::iedl::experiment::WorkspaceTrial>,
}

/// An experiment through the real processes, with the headless run of the
/// same seeds beside it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FullSystemReport<R> {
    /// Per seed.
    pub runs: Vec<R>,
    /// The same primitives judged on the bus and on their poses.
    pub agreement: Agreement,
    /// The bus run against the run with the arm in the loop, trial by
    /// trial.
    pub arm_agreement: RunAgreement,
    /// The demonstration requests.
    pub requests: Vec<BusRequest>,
    /// Every trial's two rewards.
    pub log: Vec<BusTrial>,
}

fn mean_last(r: &[f64], k: usize) -> f64 {
    let tail = &r[r.len().saturating_sub(k)..];
    tail.iter().sum::<f64>() / tail.len().max(1) as f64
}

fn median_last(r: &[f64], k: usize) -> f64 {
    crate::iedl::experiment::median(&mut r[r.len().saturating_sub(k)..].to_vec())
}

/// The fixed-object experiment (ours) on the bus and headless, per seed;
/// `tick` after each bus trial.
pub fn fixed_object_full_system(
    cfg: &crate::iedl::experiment::FixedObject,
    seeds: &[u64],
    world: &mut BusWorld,
    mut tick: impl FnMut(&crate::iedl::experiment::TrialRecord),
) -> Result<FullSystemReport<FixedObjectRun>, ExperimentError> {
    use crate::iedl::experiment::{Headless, Strategy, run_fixed_object, trials_to_level};
    let arm_log = Rc::new(RefCell::new(Vec::new()));
    let mut runs = Vec::new();
    for &seed in seeds {
        let bus = run_fixed_object(cfg, Strategy::ExpectedDeviation, seed, world, &mut tick)?;
        let mut headless = Headless {
            teacher: cfg.teacher,
        };
        let local = run_fixed_object(
            cfg,
            Strategy::ExpectedDeviation,
            seed,
            &mut headless,
            |_| {},
        )?;
        let mut arm = ArmWorld::embedded(cfg.teacher, arm_log.clone())?;
        let with_arm = run_fixed_object(cfg, Strategy::ExpectedDeviation, seed, &mut arm, |_| {})?;
        let modes = [&bus, &local, &with_arm];
        let rewards: Vec<Vec<f64>> = modes
            .iter()
            .map(|r| r.iter().map(|t| t.reward).collect())
            .collect();
        runs.push(FixedObjectRun {
            seed,
            imitation_reward: [0, 1, 2].map(|m| rewards[m][0]),
            trials_to_0995: [0, 1, 2].map(|m| trials_to_level(modes[m], 0.995)),
            mean_reward_last_10: [0, 1, 2].map(|m| mean_last(&rewards[m], 10)),
            failed_trials: [0, 1, 2].map(|m| rewards[m].iter().filter(|r| **r <= 0.0).count()),
            trials: bus,
        });
    }
    Ok(FullSystemReport {
        runs,
        agreement: Agreement::of(world.log()),
        arm_agreement: RunAgreement::of(world.log(), &arm_log.borrow()),
        requests: world.requests().to_vec(),
        log: world.log().to_vec(),
    })
}

/// The workspace experiment on the bus and headless, per seed; `tick`
/// after each bus trial.
pub fn workspace_full_system(
    cfg: &crate::iedl::experiment::Workspace,
    seeds: &[u64],
    world: &mut BusWorld,
    mut tick: impl FnMut(&crate::iedl::experiment::WorkspaceTrial),
) -> Result<FullSystemReport<WorkspaceRun>, ExperimentError> {
    use crate::iedl::experiment::{Headless, WorkspaceTrial, run_workspace};
    let arm_log = Rc::new(RefCell::new(Vec::new()));
    let mut runs = Vec::new();
    for &seed in seeds {
        let bus = run_workspace(cfg, seed, world, &mut tick)?;
        let mut headless = Headless {
            teacher: cfg.teacher,
        };
        let local = run_workspace(cfg, seed, &mut headless, |_| {})?;
        let mut arm = ArmWorld::embedded(cfg.teacher, arm_log.clone())?;
        let with_arm = run_workspace(cfg, seed, &mut arm, |_| {})?;
        let summary = |t: &[WorkspaceTrial]| {
            let r: Vec<f64> = t.iter().map(|x| x.reward).collect();
            (
                t.iter().filter(|x| x.demonstrated).count(),
                t.iter().filter(|x| x.demonstrated).map(|x| x.trial).max(),
                median_last(&r, 100),
                r.iter().filter(|v| **v <= 0.0).count(),
            )
        };
        let (b, l, a) = (summary(&bus), summary(&local), summary(&with_arm));
        runs.push(WorkspaceRun {
            seed,
            demonstrations: [b.0, l.0, a.0],
            last_demonstration_trial: [b.1, l.1, a.1],
            median_reward_last_100: [b.2, l.2, a.2],
            failed_trials: [b.3, l.3, a.3],
            trials: bus,
        });
    }
    Ok(FullSystemReport {
        runs,
        agreement: Agreement::of(world.log()),
        arm_agreement: RunAgreement::of(world.log(), &arm_log.borrow()),
        requests: world.requests().to_vec(),
        log: world.log().to_vec(),
    })
}
