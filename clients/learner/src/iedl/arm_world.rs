//! The grasp experiment's headless world with the arm in the loop: each
//! trial runs exactly as on the bus ([`crate::bus::grasp_world::BusWorld`]), but
//! through the daemon's own loops and the sim-servo's dynamics stepped in
//! lockstep in this process ([`apprentice_daemon::lockstep`]), and the
//! scene judges the measured flange as sim-world does.
//!
//! The pose-judging headless world ([`crate::iedl::experiment::Headless`])
//! knows nothing of the arm: a primitive the arm cannot finish (a last
//! pose out of the IK's reach, a posture that ends at a joint limit)
//! scores as a grasp there. Here it fails as it does on the bus, in about
//! 1/100 of the bus's wall time.
//!
//! Per trial, as on the bus: the move to the primitive's start, the path
//! slowed down until the IK follows it ([`crate::iedl::tracking`]), the
//! scene watching from BEGIN to CLOSE, a system fault repeated, and the arm
//! brought home after any failed run.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::lockstep::{Lockstep, MotionEnd};
use apprentice_daemon::robot::{PANDA_READY_RAD, RobotModel};
use apprentice_sim_servo::dynamics::Servo;
use apprentice_sim_world::grasp::GraspWatch;
use shm_schemas::{CommandKind, CommandRequest, ErrorCode, PosePath};

use crate::iedl::experiment::{DemoAsk, ExperimentError, GraspTeacher, GraspWorld, Headless};
use crate::iedl::grasp::{GraspScene, Trial};
use crate::iedl::imitation::Demonstrated;
use crate::iedl::primitive::{Generation, Pose, Primitive};
use crate::iedl::tracking::TrackingModel;
use crate::iedl::trial::{
    BusTrial, MAX_RUNS, TRACKING_TOLERANCE_M, accepted_dt_s, approach_request, fill_path,
    is_system_fault, joints_request,
};

/// Simulated time the approach and the move home may take, ns (as the
/// bus world waits).
const MOVE_TIMEOUT_NS: u64 = 20_000_000_000;
/// Simulated time a path may take after its last pose is due, ns.
const PATH_SLACK_NS: u64 = 15_000_000_000;

/// The headless world with the daemon's loops and the servo in the loop.
pub struct ArmWorld {
    teacher: Headless,
    stack: Lockstep<Servo>,
    tracking: TrackingModel,
    home_q_rad: Vec<f64>,
    path: Box<PosePath>,
    next_path_id: u64,
    next_seq: u64,
    log: Rc<RefCell<Vec<BusTrial>>>,
}

/// Why a run on the arm did not finish: the daemon's reason and its code.
type RunError = (String, Option<ErrorCode>);

impl ArmWorld {
    /// The daemon's embedded configuration and robot, the sim-servo's
    /// default servo at the Panda's ready pose (as `apprentice demo` starts
    /// them).
    ///
    /// Every trial is appended to `log`, as the bus world logs it
    /// (`reward` is the arm's, `headless_reward` the poses'); worlds of
    /// several seeds may share one.
    ///
    /// # Errors
    /// The embedded robot or servo does not build (a build defect).
    pub fn embedded(
        teacher: GraspTeacher,
        log: Rc<RefCell<Vec<BusTrial>>>,
    ) -> Result<Self, ExperimentError> {
        let world = |e: String| ExperimentError::World(e);
        let config = DaemonConfig::embedded();
        let model = RobotModel::load(&config.robot).map_err(|e| world(e.to_string()))?;
        let servo = apprentice_sim_servo::lockstep::default_servo(&model, &PANDA_READY_RAD)
            .map_err(|e| world(e.to_string()))?;
        let task = apprentice_daemon::tgp::pipeline::TaskConfig::embedded()
            .map_err(|e| world(e.to_string()))?;
        let mut stack = Lockstep::new(&model, &config, &task, servo, 1_000_000_000)
            .map_err(|e| world(e.to_string()))?;
        // Out of Starting: the first joint states.
        for _ in 0..5 {
            stack.step();
        }
        Ok(Self {
            teacher: Headless { teacher },
            stack,
            tracking: TrackingModel::new(&model, &config).map_err(|e| world(e.to_string()))?,
            home_q_rad: PANDA_READY_RAD.to_vec(),
            path: Box::default(),
            next_path_id: 1,
            next_seq: 1,
            log,
        })
    }

    fn measured(&self) -> Vec<f64> {
        let n = self.stack.model().joint_count();
        self.stack
            .q_measured()
            .map_or_else(|| self.home_q_rad.clone(), |q| q.as_slice()[..n].to_vec())
    }

    fn flange_m(&self) -> Option<nalgebra::Vector3<f64>> {
        let q = self.stack.q_measured()?;
        Some(self.stack.model().fk(q).translation.vector)
    }

    /// Sends `req` and runs its motion to the end; `watch` sees the flange
    /// after every IK cycle.
    fn run(
        &mut self,
        mut req: CommandRequest,
        timeout_ns: u64,
        mut watch: Option<&mut GraspWatch>,
    ) -> Result<(), RunError> {
        req.seq = self.next_seq;
        self.next_seq += 1;
        let id = self.stack.request(&req).map_err(|r| {
            (
                format!(
                    "the daemon refused the request: {} (index {}, value {})",
                    r.code.name(),
                    r.index,
                    r.value
                ),
                Some(r.code),
            )
        })?;
        let end = self.stack.run_motion(id, timeout_ns, |s| {
            if let (Some(w), Some(q)) = (watch.as_deref_mut(), s.q_measured()) {
                w.observe(&s.model().fk(q).translation.vector);
            }
        });
        match end {
            MotionEnd::Arrived => Ok(()),
            MotionEnd::Failed(code) => {
                Err((format!("motion {id} failed: {}", code.name()), Some(code)))
            }
            MotionEnd::TimedOut => Err((format!("motion {id} did not end in time"), None)),
        }
    }

    /// One run of the trial: approach, slowed path, the scene's verdict.
    fn run_once(
        &mut self,
        scene: &GraspScene,
        poses: &[Pose],
        dt_s: f64,
        entry: &mut BusTrial,
    ) -> Result<Trial, RunError> {
        self.run(approach_request(&poses[0]), MOVE_TIMEOUT_NS, None)?;
        self.path.path_id = self.next_path_id;
        self.next_path_id += 1;
        fill_path(&mut self.path, poses, dt_s);
        let (stretch, tracked) =
            self.tracking
                .stretch(&self.path, &self.measured(), TRACKING_TOLERANCE_M);
        self.path.dt_ns = (self.path.dt_ns as f64 * stretch).round() as u64;
        entry.tracking_stretch = stretch;
        entry.tracking_error_m = tracked.deviation_m();
        entry.path_poses = self.path.pose_count as usize;
        entry.path_dt_s = self.path.dt_ns as f64 * 1e-9;
        self.stack.set_path(&self.path);
        // BEGIN: the scene watches from here.
        let mut watch = GraspWatch::new(*scene);
        if let Some(p) = self.flange_m() {
            watch.observe(&p);
        }
        let follow = CommandRequest {
            kind: CommandKind::FollowPath as u32,
            path_id: self.path.path_id,
            ..CommandRequest::default()
        };
        let duration_ns = (self.path.pose_count.saturating_sub(1) as u64) * self.path.dt_ns;
        self.run(follow, duration_ns + PATH_SLACK_NS, Some(&mut watch))?;
        // CLOSE.
        Ok(Trial::from_result(watch.close()))
    }

    /// Moves the joints home (as the bus world does after a failed run).
    fn go_home(&mut self) -> Result<(), ExperimentError> {
        // A failed run may have left the daemon holding (a refused IK
        // output): only an explicit resume moves the arm again, and the
        // experimenter gives it, as the bus world does.
        if self.stack.mode() == shm_schemas::DaemonMode::Hold {
            self.stack
                .mode_request(apprentice_daemon::safety::ModeRequest::Resume)
                .map_err(|code| {
                    ExperimentError::World(format!(
                        "cannot resume the daemon after a failed trial: {}",
                        code.name()
                    ))
                })?;
        }
        let req = joints_request(&self.home_q_rad);
        self.run(req, MOVE_TIMEOUT_NS, None).map_err(|(why, _)| {
            ExperimentError::World(format!(
                "cannot bring the arm home after a failed trial: {why}"
            ))
        })
    }
}

impl GraspWorld for ArmWorld {
    fn demonstrate(
        &mut self,
        object_m: [f64; 2],
        seed: u64,
        ask: &DemoAsk,
    ) -> Result<Option<Demonstrated>, ExperimentError> {
        // The headless teacher: the arm does not change what a person shows.
        self.teacher.demonstrate(object_m, seed, ask)
    }

    fn execute(
        &mut self,
        scene: &GraspScene,
        prim: &Primitive,
        g: &Generation,
    ) -> Result<Trial, ExperimentError> {
        let t0 = Instant::now();
        let index = self.log.borrow().len();
        let mut entry = BusTrial::new(index, scene, prim, g);
        let trial = match prim.generate(g) {
            Err(_) => Trial::invalid(),
            Ok(poses) if poses.len() < 2 => Trial::invalid(),
            Ok(poses) => {
                let dt_s = accepted_dt_s(&poses, g);
                loop {
                    let run = self.run_once(scene, &poses, dt_s, &mut entry);
                    if run.is_err() {
                        self.go_home()?;
                    }
                    match run {
                        Ok(t) => break t,
                        Err((why, Some(code)))
                            if is_system_fault(code) && entry.retries + 1 < MAX_RUNS =>
                        {
                            entry.retries += 1;
                            entry.retry_reason = Some(why);
                        }
                        Err((why, _)) => {
                            entry.daemon_error = Some(why);
                            break Trial::invalid();
                        }
                    }
                }
            }
        };
        entry.reward = trial.reward;
        entry.result = trial.result.name();
        entry.wall_s = t0.elapsed().as_secs_f64();
        self.log.borrow_mut().push(entry);
        Ok(trial)
    }
}
