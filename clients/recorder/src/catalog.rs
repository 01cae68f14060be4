//! The bus services the recorder knows, their MCAP topics and selection by
//! pattern.
//!
//! Every pub/sub service of `shm_schemas::services` is here (the
//! request/response `apprentice/command` and the event services carry no
//! samples to record). Each service gets one exact topic (the service name
//! with a leading `/`) and the Foxglove views listed by [`Service::views`].

use std::fmt;

use shm_schemas::services;

/// A recordable pub/sub service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Service {
    /// `apprentice/joint_state`.
    JointState,
    /// `apprentice/joint_command`.
    JointCommand,
    /// `apprentice/task_setpoint`.
    TaskSetpoint,
    /// `apprentice/obstacle_tracks` (the task loop's tracked obstacles).
    ObstacleTracks,
    /// `apprentice/status`.
    Status,
    /// `apprentice/camera/top` (`[u8]` pixels + `CameraFrameHeader`).
    CameraTop,
    /// `apprentice/world/truth`.
    WorldTruth,
    /// `apprentice/task_model`.
    TaskModel,
    /// `apprentice/motion/path`.
    PosePath,
    /// `apprentice/grasp/trial`.
    GraspTrial,
    /// `apprentice/grasp/outcome`.
    GraspOutcome,
    /// `apprentice/grasp/demo_request`.
    DemoRequest,
    /// `apprentice/grasp/demonstration`.
    GraspDemonstration,
    /// `apprentice/trace/ik` (the daemon's IK cycle traces).
    TraceIk,
    /// `apprentice/trace/task` (the daemon's task cycle traces).
    TraceTask,
    /// `apprentice/mpc_plan` (the MPC's plan while a task runs).
    MpcPlan,
}

/// Number of [`Service`]s.
pub const SERVICE_COUNT: usize = 16;

/// A Foxglove view: a JSON channel derived from a service's samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum View {
    /// `foxglove.JointStates` of the measured joints.
    MeasuredJoints,
    /// `foxglove.PoseInFrame` of the flange (FK of the measured joints).
    FlangePose,
    /// `foxglove.FrameTransforms` of the arm's links (FK of the measured
    /// joints) and of the camera.
    Transforms,
    /// `foxglove.JointStates` of the commanded joints.
    CommandedJoints,
    /// `foxglove.PoseInFrame` of the task-space setpoint.
    SetpointPose,
    /// `foxglove.RawImage` of the camera.
    Image,
    /// `foxglove.CameraCalibration` of the camera.
    Calibration,
    /// `foxglove.SceneUpdate` of the table, object, goal and obstacles.
    Scene,
    /// `foxglove.SceneUpdate` of the task model's nominal path.
    NominalPath,
    /// `foxglove.PosesInFrame` of a client's pose path.
    PathPoses,
    /// `foxglove.SceneUpdate` of a client's pose path (a line strip).
    PathScene,
    /// `apprentice.GraspOutcome`: a trial's reward and result, for plots.
    GraspOutcome,
    /// `foxglove.SceneUpdate` of a demonstrated grasp (the hand's line strip).
    DemonstrationScene,
    /// `foxglove.SceneUpdate` of the task loop's obstacle estimates: each
    /// track, its uncertainty and its constant-velocity prediction.
    TrackScene,
    /// `foxglove.SceneUpdate` of the MPC's plan (a line strip).
    PlanScene,
}

impl View {
    /// Every view, in channel order.
    pub const ALL: [View; 15] = [
        View::MeasuredJoints,
        View::FlangePose,
        View::Transforms,
        View::CommandedJoints,
        View::SetpointPose,
        View::Image,
        View::Calibration,
        View::Scene,
        View::NominalPath,
        View::PathPoses,
        View::PathScene,
        View::GraspOutcome,
        View::DemonstrationScene,
        View::TrackScene,
        View::PlanScene,
    ];

    /// The MCAP topic.
    pub fn topic(self) -> &'static str {
        match self {
            Self::MeasuredJoints => "/apprentice/joint_state/joints",
            Self::FlangePose => "/apprentice/joint_state/flange_pose",
            Self::Transforms => "/tf",
            Self::CommandedJoints => "/apprentice/joint_command/joints",
            Self::SetpointPose => "/apprentice/task_setpoint/pose",
            Self::Image => "/apprentice/camera/top/image",
            Self::Calibration => "/apprentice/camera/top/calibration",
            Self::Scene => "/apprentice/world/truth/scene",
            Self::NominalPath => "/apprentice/task_model/nominal_path",
            Self::PathPoses => "/apprentice/motion/path/poses",
            Self::PathScene => "/apprentice/motion/path/scene",
            Self::GraspOutcome => "/apprentice/grasp/outcome/view",
            Self::DemonstrationScene => "/apprentice/grasp/demonstration/scene",
            Self::TrackScene => "/apprentice/obstacle_tracks/scene",
            Self::PlanScene => "/apprentice/mpc_plan/scene",
        }
    }

    /// The Foxglove schema name.
    pub fn schema_name(self) -> &'static str {
        match self {
            Self::MeasuredJoints | Self::CommandedJoints => "foxglove.JointStates",
            Self::FlangePose | Self::SetpointPose => "foxglove.PoseInFrame",
            Self::Transforms => "foxglove.FrameTransforms",
            Self::Image => "foxglove.RawImage",
            Self::Calibration => "foxglove.CameraCalibration",
            Self::Scene
            | Self::NominalPath
            | Self::PathScene
            | Self::DemonstrationScene
            | Self::TrackScene
            | Self::PlanScene => "foxglove.SceneUpdate",
            Self::PathPoses => "foxglove.PosesInFrame",
            Self::GraspOutcome => "apprentice.GraspOutcome",
        }
    }
}

impl Service {
    /// Every service, in channel order.
    pub const ALL: [Service; SERVICE_COUNT] = [
        Service::JointState,
        Service::JointCommand,
        Service::TaskSetpoint,
        Service::ObstacleTracks,
        Service::Status,
        Service::CameraTop,
        Service::WorldTruth,
        Service::TaskModel,
        Service::PosePath,
        Service::GraspTrial,
        Service::GraspOutcome,
        Service::DemoRequest,
        Service::GraspDemonstration,
        Service::TraceIk,
        Service::TraceTask,
        Service::MpcPlan,
    ];

    /// Index into per-service arrays (0..[`SERVICE_COUNT`]).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The iceoryx2 service name (`apprentice/joint_state`).
    pub fn service_name(self) -> &'static str {
        match self {
            Self::JointState => services::JOINT_STATE,
            Self::JointCommand => services::JOINT_COMMAND,
            Self::TaskSetpoint => services::TASK_SETPOINT,
            Self::ObstacleTracks => services::OBSTACLE_TRACKS,
            Self::Status => services::STATUS,
            Self::CameraTop => services::CAMERA_TOP,
            Self::WorldTruth => services::WORLD_TRUTH,
            Self::TaskModel => services::TASK_MODEL,
            Self::PosePath => services::POSE_PATH,
            Self::GraspTrial => services::GRASP_TRIAL,
            Self::GraspOutcome => services::GRASP_OUTCOME,
            Self::DemoRequest => services::DEMO_REQUEST,
            Self::GraspDemonstration => services::GRASP_DEMONSTRATION,
            Self::TraceIk => services::TRACE_IK,
            Self::TraceTask => services::TRACE_TASK,
            Self::MpcPlan => services::MPC_PLAN,
        }
    }

    /// The service name without the `apprentice/` prefix (`joint_state`).
    pub fn short_name(self) -> &'static str {
        let n = self.service_name();
        n.strip_prefix("apprentice/").unwrap_or(n)
    }

    /// The exact topic: `/` + the service name.
    pub fn exact_topic(self) -> &'static str {
        match self {
            Self::JointState => "/apprentice/joint_state",
            Self::JointCommand => "/apprentice/joint_command",
            Self::TaskSetpoint => "/apprentice/task_setpoint",
            Self::ObstacleTracks => "/apprentice/obstacle_tracks",
            Self::Status => "/apprentice/status",
            Self::CameraTop => "/apprentice/camera/top",
            Self::WorldTruth => "/apprentice/world/truth",
            Self::TaskModel => "/apprentice/task_model",
            Self::PosePath => "/apprentice/motion/path",
            Self::GraspTrial => "/apprentice/grasp/trial",
            Self::GraspOutcome => "/apprentice/grasp/outcome",
            Self::DemoRequest => "/apprentice/grasp/demo_request",
            Self::GraspDemonstration => "/apprentice/grasp/demonstration",
            Self::TraceIk => "/apprentice/trace/ik",
            Self::TraceTask => "/apprentice/trace/task",
            Self::MpcPlan => "/apprentice/mpc_plan",
        }
    }

    /// The Foxglove views derived from this service.
    pub fn views(self) -> &'static [View] {
        match self {
            Self::JointState => &[View::MeasuredJoints, View::FlangePose, View::Transforms],
            Self::JointCommand => &[View::CommandedJoints],
            Self::TaskSetpoint => &[View::SetpointPose],
            Self::ObstacleTracks => &[View::TrackScene],
            Self::Status => &[],
            // The camera also adds its pose to `/tf`.
            Self::CameraTop => &[View::Image, View::Calibration],
            Self::WorldTruth => &[View::Scene],
            Self::TaskModel => &[View::NominalPath],
            Self::PosePath => &[View::PathPoses, View::PathScene],
            Self::GraspTrial | Self::DemoRequest | Self::TraceIk | Self::TraceTask => &[],
            Self::GraspOutcome => &[View::GraspOutcome],
            Self::GraspDemonstration => &[View::DemonstrationScene],
            Self::MpcPlan => &[View::PlanScene],
        }
    }

    /// The service whose exact topic is `topic` (`/apprentice/joint_state`).
    pub fn from_exact_topic(topic: &str) -> Option<Service> {
        Service::ALL.into_iter().find(|s| s.exact_topic() == topic)
    }
}

impl fmt::Display for Service {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.service_name())
    }
}

/// A `--services` pattern matched nothing.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "--services {pattern:?} matches no service; known: {}",
    Service::ALL.iter().map(|s| s.service_name()).collect::<Vec<_>>().join(", ")
)]
pub struct NoMatch {
    /// The pattern.
    pub pattern: String,
}

/// `*` matches any run of characters (also `/`), everything else itself.
fn glob(pattern: &str, text: &str) -> bool {
    let (p, t) = (pattern.as_bytes(), text.as_bytes());
    let (mut pi, mut ti) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while ti < t.len() {
        if pi < p.len() && p[pi] == b'*' {
            star = Some((pi, ti));
            pi += 1;
        } else if pi < p.len() && p[pi] == t[ti] {
            pi += 1;
            ti += 1;
        } else if let Some((sp, st)) = star {
            pi = sp + 1;
            ti = st + 1;
            star = Some((sp, st + 1));
        } else {
            return false;
        }
    }
    p[pi..].iter().all(|&c| c == b'*')
}

/// The services selected by `patterns` (all when empty). A pattern matches
/// the full service name (`apprentice/camera/top`), the name without the
/// `apprentice/` prefix (`camera/top`) or the exact topic, with `*` as a
/// wildcard (`camera/*`, `joint_*`).
///
/// # Errors
/// [`NoMatch`] for the first pattern that matches no service.
pub fn select(patterns: &[String]) -> Result<Vec<Service>, NoMatch> {
    if patterns.is_empty() {
        return Ok(Service::ALL.to_vec());
    }
    let mut chosen = Vec::new();
    for p in patterns {
        let hits: Vec<Service> = Service::ALL
            .into_iter()
            .filter(|s| {
                glob(p, s.service_name()) || glob(p, s.short_name()) || glob(p, s.exact_topic())
            })
            .collect();
        if hits.is_empty() {
            return Err(NoMatch { pattern: p.clone() });
        }
        chosen.extend(hits);
    }
    chosen.sort();
    chosen.dedup();
    Ok(chosen)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_match_full_short_and_wildcard_names() {
        let s = |v: &[&str]| select(&v.iter().map(|x| x.to_string()).collect::<Vec<_>>());
        assert_eq!(s(&[]).unwrap().len(), SERVICE_COUNT);
        assert_eq!(
            s(&["apprentice/joint_state"]).unwrap(),
            [Service::JointState]
        );
        assert_eq!(
            s(&["joint_*"]).unwrap(),
            [Service::JointState, Service::JointCommand]
        );
        assert_eq!(s(&["camera/*"]).unwrap(), [Service::CameraTop]);
        assert_eq!(
            s(&["grasp/*"]).unwrap(),
            [
                Service::GraspTrial,
                Service::GraspOutcome,
                Service::DemoRequest,
                Service::GraspDemonstration
            ]
        );
        assert_eq!(s(&["motion/path"]).unwrap(), [Service::PosePath]);
        assert_eq!(
            s(&["/apprentice/status", "status"]).unwrap(),
            [Service::Status]
        );
        let e = s(&["joint_state", "cameras"]).unwrap_err();
        assert_eq!(e.pattern, "cameras");
        assert!(e.to_string().contains("apprentice/camera/top"), "{e}");
    }

    #[test]
    fn glob_handles_stars_anywhere() {
        assert!(glob("*", ""));
        assert!(glob("a*c", "abbbc"));
        assert!(glob("*top", "camera/top"));
        assert!(!glob("a*c", "abcd"));
        assert!(glob("a**", "a"));
    }

    #[test]
    fn exact_topics_are_the_service_names() {
        for s in Service::ALL {
            assert_eq!(&s.exact_topic()[1..], s.service_name());
            assert_eq!(Service::ALL[s.index()], s);
            assert_eq!(Service::from_exact_topic(s.exact_topic()), Some(s));
        }
        assert_eq!(Service::from_exact_topic("/tf"), None);
        let views: std::collections::BTreeSet<&str> = View::ALL.iter().map(|v| v.topic()).collect();
        assert_eq!(views.len(), View::ALL.len(), "view topics are distinct");
    }
}
