"""ctypes mirrors of the Apprentice bus payloads (shm_schemas, docs/SCHEMAS.md).

Every class has the same field names, order, sizes and alignment as the Rust
`#[repr(C)]` struct of the same name, and a `type_name()` static method that
returns the exact Rust `#[type_name("...")]` string. iceoryx2's Python
bindings (`iceoryx2.get_type_name`) call `type_name()` when the payload type
has one, and compare that name, `ctypes.sizeof` and `ctypes.alignment` with
what the Rust creator of the service registered.

Importing this module asserts every size, so a layout drift fails loudly.
Only the standard library is needed here; iceoryx2 is imported by the client.
"""

import ctypes
import enum

#: Joint slots in every joint array on the bus.
MAX_JOINTS = 8

#: Environment variable that selects the bus prefix (iceoryx2 `global.prefix`).
PREFIX_ENV = "APPRENTICE_BUS_PREFIX"
#: Bus prefix when neither `--bus-prefix` nor the environment says otherwise.
DEFAULT_PREFIX = "apprentice_"

# Service names (shm_schemas::services).
JOINT_STATE = "apprentice/joint_state"
JOINT_STATE_EVENT = "apprentice/joint_state/event"
JOINT_COMMAND = "apprentice/joint_command"
JOINT_COMMAND_EVENT = "apprentice/joint_command/event"
TASK_SETPOINT = "apprentice/task_setpoint"
OBSTACLE_TRACKS = "apprentice/obstacle_tracks"
MPC_PLAN = "apprentice/mpc_plan"
STATUS = "apprentice/status"
COMMAND = "apprentice/command"
LIMITS = "apprentice/limits"
CAMERA_TOP = "apprentice/camera/top"
CAMERA_TOP_EVENT = "apprentice/camera/top/event"
WORLD_TRUTH = "apprentice/world/truth"
TASK_MODEL = "apprentice/task_model"
POSE_PATH = "apprentice/motion/path"
GRASP_TRIAL = "apprentice/grasp/trial"
GRASP_OUTCOME = "apprentice/grasp/outcome"
DEMO_REQUEST = "apprentice/grasp/demo_request"
GRASP_DEMONSTRATION = "apprentice/grasp/demonstration"
TRACE_IK = "apprentice/trace/ik"
TRACE_TASK = "apprentice/trace/task"

#: `CameraFrameHeader.encoding`: 8-bit R, G, B per pixel, row-major.
ENCODING_RGB8 = 1
#: Obstacle slots in `WorldTruth`.
MAX_OBSTACLES = 10
#: Point slots in `TaskModel.base_p_nominal_m` (x, y, z each) and `point_flags`.
MAX_MODEL_POINTS = 2048
#: Class slots in `TaskModel.classes`.
MAX_MODEL_CLASSES = 8
MAX_DMP_WEIGHTS_PER_DIM = 64
#: Pose slots in `PosePath.poses` (10.24 s at 20 ms).
MAX_PATH_POSES = 512
#: Sample slots in `GraspDemonstration.samples` (10.24 s at 100 Hz).
MAX_DEMO_SAMPLES = 1024
#: Mode request slots in `IkCycleTrace.mode_requests`.
MAX_TRACED_MODE_REQUESTS = 4

_f64 = ctypes.c_double
_u64 = ctypes.c_uint64
_u32 = ctypes.c_uint32
_i32 = ctypes.c_int32
_joints = ctypes.c_double * MAX_JOINTS


# --------------------------------------------------------------------------
# Enums (u32 on the wire) and flag bits
# --------------------------------------------------------------------------


class JointCommandMode(enum.IntEnum):
    """`JointCommand.mode`."""

    POSITION = 0
    HOLD = 1


class DaemonMode(enum.IntEnum):
    """`DaemonStatus.mode`."""

    STARTING = 0
    IDLE = 1
    TRACKING = 2
    HOLD = 3
    FAULT_HOLD = 4
    ESTOP = 5


class MotionState(enum.IntEnum):
    """`DaemonStatus.motion_state`."""

    NONE = 0
    MOVING = 1
    ARRIVED = 2
    FAILED = 3


class CommandKind(enum.IntEnum):
    """`CommandRequest.kind` (0 is not a valid kind)."""

    MOVE_CARTESIAN = 1
    MOVE_JOINTS = 2
    HOLD = 3
    RESUME = 4
    ESTOP = 5
    RESET = 6
    RUN_TASK = 7
    FOLLOW_PATH = 8


class ErrorCode(enum.IntEnum):
    """`CommandResponse.error` and `DaemonStatus.motion_error`."""

    OK = 0
    NON_FINITE = 1
    OUTSIDE_WORKSPACE = 2
    OUTSIDE_JOINT_LIMITS = 3
    UNREACHABLE = 4
    ESTOP_LATCHED = 5
    NOT_READY = 6
    INVALID_QUATERNION = 7
    UNKNOWN_COMMAND = 8
    WRONG_JOINT_COUNT = 9
    JOINT_STATE_STALE = 10
    CANCELLED = 11
    INTERNAL = 12
    ON_HOLD = 13
    INVALID_SPEED = 14
    COMMAND_REJECTED = 15
    FOLLOWING_ERROR = 16
    UNKNOWN_PATH = 17
    BAD_PATH = 18
    PATH_TOO_FAST = 19
    REPLAYED_REQUEST = 20
    STALE_REQUEST = 21
    PERCEPTION_STALE = 22
    LINK_DOWN = 23


class ClassDims(enum.IntEnum):
    """`ObstacleClassModel.dims`."""

    PLANAR = 2
    SPATIAL = 3


class TaskStage(enum.IntEnum):
    """`DaemonStatus.task_worst_stage`: the longest part of the slowest task cycle."""

    NONE = 0
    INGEST = 1
    PLAN = 2
    PUBLISH = 3
    OUTSIDE = 4


class ModelRejection(enum.IntEnum):
    """`DaemonStatus.model_rejection`: why the daemon refused a `TaskModel`."""

    NONE = 0
    INVALID_ID = 1
    WRONG_PERIOD = 2
    TOO_FEW_POINTS = 3
    TOO_MANY_POINTS = 4
    NON_FINITE_POINT = 5
    OUTSIDE_WORKSPACE = 6
    STEP_TOO_LARGE = 7
    UNKNOWN_POINT_FLAGS = 8
    WRONG_CLASS_COUNT = 9
    BAD_DIMS = 10
    THETA_NOT_FINITE = 11
    THETA_NOT_SYMMETRIC = 12
    THETA_NOT_POSITIVE_DEFINITE = 13
    BAD_WEIGHT = 14
    SOLVER_SETUP = 15
    NO_PIPELINE = 16
    BAD_TOP = 17
    NOT_NEWER = 18
    BAD_DMP = 19
    CLEARANCE_UNREACHABLE = 20


class GraspResult(enum.IntEnum):
    """`GraspOutcome.result` (0 is not a valid result)."""

    GRASPED = 1
    MISSED = 2
    COLLISION = 3
    WORKSPACE = 4
    NO_SAMPLES = 5


class GraspPhase(enum.IntEnum):
    """`GraspTrial.phase` (Rust: the `grasp_phase` constants)."""

    BEGIN = 1
    CLOSE = 2
    ABORT = 3


class DemoStatus(enum.IntEnum):
    """`GraspDemonstration.status` (Rust: the `demo_status` constants)."""

    OK = 0
    DECLINED = 1


class TracedModeRequest(enum.IntEnum):
    """`IkCycleTrace.mode_requests` (Rust: the `traced_mode_request` constants)."""

    HOLD = 1
    RESUME = 2
    ESTOP = 3
    RESET = 4


class TracedMotion(enum.IntEnum):
    """`TaskCycleTrace.motion_kind` (Rust: the `traced_motion` constants)."""

    CARTESIAN = 1
    JOINT = 2
    TASK = 3
    PATH = 4


class ModelPointFlags(enum.IntFlag):
    """`TaskModel.point_flags` bits."""

    WAIT = 1 << 0


class JointStateFlags(enum.IntFlag):
    """`JointState.status_flags` bits."""

    WATCHDOG_HOLD = 1 << 0
    FAULT_INJECTION_ACTIVE = 1 << 1
    SATURATED = 1 << 2
    NO_COMMAND_YET = 1 << 3


class TargetFlags(enum.IntFlag):
    """`CartesianTarget.flags` bits."""

    HAS_ORIENTATION = 1 << 0


class SetpointFlags(enum.IntFlag):
    """`TaskSetpoint.flags` bits."""

    POSTURE_VALID = 1 << 0
    FINAL = 1 << 1
    PERCEPTION_STALE = 1 << 2


class SafetyFlags(enum.IntFlag):
    """`DaemonStatus.safety_flags` bits."""

    JOINT_STATE_STALE = 1 << 0
    SETPOINT_STALE = 1 << 1
    COMMAND_REJECTED = 1 << 2
    ESTOP_LATCHED = 1 << 3
    NO_RT_PRIORITY = 1 << 4
    BAD_PEER_SAMPLE = 1 << 5
    FOLLOWING_ERROR = 1 << 6
    PERCEPTION_STALE = 1 << 7
    SEPARATION_STOP = 1 << 8
    SPEED_SCALED = 1 << 9
    SIMULATION_RELAXED = 1 << 10


class WorldFlags(enum.IntFlag):
    """`WorldTruth.flags` bits."""

    GRASPED = 1 << 0
    PLACED = 1 << 1
    DROPPED = 1 << 2
    IN_COLLISION = 1 << 3
    MOVING = 1 << 4


class IkFlags(enum.IntFlag):
    """`DaemonStatus.ik_flags` bits."""

    NEAR_SINGULAR = 1 << 0
    JOINT_LIMIT_ACTIVE = 1 << 1
    VELOCITY_LIMITED = 1 << 2
    TARGET_NOT_REACHED = 1 << 3


class TraceFlags(enum.IntFlag):
    """`IkCycleTrace.flags` and `TaskCycleTrace.flags` bits (Rust: `trace_flags`)."""

    HAS_JOINT_STATE = 1 << 0
    HAS_SETPOINT = 1 << 1
    HAS_OUTPUT = 1 << 2
    INCOMPLETE = 1 << 3
    HAS_MODEL = 1 << 4
    HAS_MOTION = 1 << 5
    MOTION_HAS_ORIENTATION = 1 << 6
    MOTION_HAS_SPEED = 1 << 7
    PATH_FOUND = 1 << 8
    HAS_TRACKS = 1 << 9


class PlanFlags(enum.IntFlag):
    """`MpcPlan.flags` bits (Rust: `plan_flags`)."""

    SOLVED = 1 << 0


def enum_name(enum_type, value):
    """Lower-case name of a wire value, or `unknown(<value>)`."""
    try:
        return enum_type(value).name.lower()
    except ValueError:
        return f"unknown({value})"


def flag_names(flag_type, value):
    """Names of the set bits, `|`-joined, or `-` when none."""
    names = [f.name.lower() for f in flag_type if value & f.value]
    unknown = value & ~sum(f.value for f in flag_type)
    if unknown:
        names.append(hex(unknown))
    return "|".join(names) or "-"


# --------------------------------------------------------------------------
# Payloads
# --------------------------------------------------------------------------


class JointState(ctypes.Structure):
    """Measured joint state, servo -> daemon, 250 Hz."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("q_rad", _joints),
        ("qd_rad_s", _joints),
        ("tau_nm", _joints),
        ("joint_count", _u32),
        ("status_flags", _u32),
        ("last_command_seq", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::JointState/1"


class JointCommand(ctypes.Structure):
    """Joint position command with velocity feed-forward, daemon -> servo."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("q_rad", _joints),
        ("qd_ff_rad_s", _joints),
        ("joint_count", _u32),
        ("mode", _u32),
        ("source_frame_stamp_ns", _u64),
        ("source_state_stamp_ns", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::JointCommand/3"


class CartesianTarget(ctypes.Structure):
    """Desired flange pose in the base frame (inside CommandRequest)."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("base_p_target_m", _f64 * 3),
        ("base_quat_target_xyzw", _f64 * 4),
        ("max_speed_m_s", _f64),
        ("flags", _u32),
        ("reserved", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::CartesianTarget/1"


class TaskSetpoint(ctypes.Structure):
    """Task-space reference sample, daemon soft-RT -> daemon IK."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("motion_id", _u64),
        ("valid_for_ns", _u64),
        ("base_p_ee_m", _f64 * 3),
        ("base_quat_ee_xyzw", _f64 * 4),
        ("base_v_ee_m_s", _f64 * 3),
        ("base_w_ee_rad_s", _f64 * 3),
        ("q_posture_rad", _joints),
        ("joint_count", _u32),
        ("flags", _u32),
        ("source_frame_stamp_ns", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::TaskSetpoint/2"


MAX_TRACKED_OBSTACLES = 32


class TrackedObstacle(ctypes.Structure):
    """One tracked obstacle, base frame (inside `ObstacleTracks`)."""

    _fields_ = [
        ("base_p_m", _f64 * 3),
        ("base_v_m_s", _f64 * 3),
        ("position_sigma_m", _f64),
        ("velocity_sigma_m_s", _f64),
        ("radius_m", _f64),
        ("height_m", _f64),
        ("measured_stamp_ns", _u64),
        ("id", _u32),
        ("class_id", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]` (never a service payload on its own)."""
        return "apprentice::TrackedObstacle/1"


class ObstacleTracks(ctypes.Structure):
    """The task loop's obstacle tracks, daemon soft-RT -> daemon IK."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("source_frame_stamp_ns", _u64),
        ("tracks", TrackedObstacle * MAX_TRACKED_OBSTACLES),
        ("count", _u32),
        ("reserved", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::ObstacleTracks/1"


MAX_PLAN_POINTS = 33


class MpcPlan(ctypes.Structure):
    """The MPC's plan of one task cycle while a task runs (recorders, viewers)."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("motion_id", _u64),
        ("step_ns", _u64),
        ("base_p_m", _f64 * (3 * MAX_PLAN_POINTS)),
        ("point_count", _u32),
        ("flags", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::MpcPlan/1"


class LatencySummary(ctypes.Structure):
    """Percentiles of one latency figure, ns (inside DaemonStatus)."""

    _fields_ = [
        ("p50_ns", _u64),
        ("p99_ns", _u64),
        ("p999_ns", _u64),
        ("max_ns", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]` (never a service payload on its own)."""
        return "apprentice::LatencySummary/1"


class DaemonStatus(ctypes.Structure):
    """Daemon health and loop statistics, daemon -> anyone, 10 Hz."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("ik_cycles", _u64),
        ("ik_overruns", _u64),
        ("ik_skipped_cycles", _u64),
        ("stale_events", _u64),
        ("rejected_commands", _u64),
        ("motion_id", _u64),
        ("ik_step_allocations", _u64),
        ("ik_period_ns", _u64),
        ("ik_rate_hz", _f64),
        ("ik_lateness", LatencySummary),
        ("ik_compute", LatencySummary),
        ("q_measured_rad", _joints),
        ("q_command_rad", _joints),
        ("base_p_ee_m", _f64 * 3),
        ("base_quat_ee_xyzw", _f64 * 4),
        ("base_p_goal_m", _f64 * 3),
        ("goal_position_error_m", _f64),
        ("goal_orientation_error_rad", _f64),
        ("mode", _u32),
        ("safety_flags", _u32),
        ("ik_flags", _u32),
        ("motion_state", _u32),
        ("motion_error", _u32),
        ("joint_count", _u32),
        ("task_cycles", _u64),
        ("task_overruns", _u64),
        ("task_compute", LatencySummary),
        ("model_id", _u64),
        ("model_pending_id", _u64),
        ("models_adopted", _u64),
        ("models_rejected", _u64),
        ("model_rejected_id", _u64),
        ("model_rejection_value", _f64),
        ("model_rejection_limit", _f64),
        ("model_rejection", _u32),
        ("model_rejection_index", _i32),
        ("model_rejection_axis", _i32),
        ("reserved", _u32),
        ("ssm_separation_m", _f64),
        ("ssm_protective_distance_m", _f64),
        ("ssm_speed_scale", _f64),
        ("ssm_min_separation_m", _f64),
        ("ssm_stops", _u64),
        ("ssm_stop_cycles", _u64),
        ("ssm_scaled_cycles", _u64),
        ("perception_frame_age_ns", _u64),
        ("perception_frames_missed", _u64),
        ("perception_frames_late", _u64),
        ("task_worst_cycle", _u64),
        ("task_worst_compute_ns", _u64),
        ("task_worst_stage_ns", _u64 * 3),
        ("task_worst_frames", _u32),
        ("task_worst_stage", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::DaemonStatus/5"


class CommandRequest(ctypes.Structure):
    """A command to the daemon (request of `apprentice/command`)."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("target", CartesianTarget),
        ("q_target_rad", _joints),
        ("joint_count", _u32),
        ("kind", _u32),
        ("path_id", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::CommandRequest/2"


class CommandResponse(ctypes.Structure):
    """The daemon's answer (response of `apprentice/command`)."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("request_seq", _u64),
        ("motion_id", _u64),
        ("detail_value", _f64),
        ("detail_index", _i32),
        ("error", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::CommandResponse/1"


class DaemonLimits(ctypes.Structure):
    """The limits the daemon enforces (`apprentice/limits`, published once, history 1)."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("workspace_min_m", _f64 * 3),
        ("workspace_max_m", _f64 * 3),
        ("joint_lower_rad", _joints),
        ("joint_upper_rad", _joints),
        ("joint_velocity_rad_s", _joints),
        ("joint_limit_margin_rad", _f64),
        ("joint_accel_limit_rad_s2", _f64),
        ("setpoint_max_speed_m_s", _f64),
        ("setpoint_max_angular_speed_rad_s", _f64),
        ("following_error_limit_rad", _f64),
        ("request_max_age_ns", _u64),
        ("request_max_lead_ns", _u64),
        ("joint_state_max_age_ns", _u64),
        ("perception_max_age_ns", _u64),
        ("ik_period_ns", _u64),
        ("task_period_ns", _u64),
        ("tracker_class_count", _u32),
        ("joint_count", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::DaemonLimits/1"


class CameraFrameHeader(ctypes.Structure):
    """User header of an `apprentice/camera/top` sample (pixels: the `[u8]` payload)."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("width_px", _u32),
        ("height_px", _u32),
        ("stride_bytes", _u32),
        ("encoding", _u32),
        ("fx_px", _f64),
        ("fy_px", _f64),
        ("cx_px", _f64),
        ("cy_px", _f64),
        ("base_p_camera_m", _f64 * 3),
        ("base_quat_camera_xyzw", _f64 * 4),
        ("render_start_ns", _u64),
        ("publish_ns", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::CameraFrameHeader/2"


class ObstacleTruth(ctypes.Structure):
    """Ground truth of one obstacle (inside `WorldTruth`)."""

    _fields_ = [
        ("base_p_m", _f64 * 3),
        ("base_v_m_s", _f64 * 3),
        ("radius_m", _f64),
        ("height_m", _f64),
        ("class_id", _u32),
        ("active", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::ObstacleTruth/1"


class WorldTruth(ctypes.Structure):
    """The simulator's ground truth (evaluation only).

    Contact means separation < 0; `collisions` counts every entry into
    contact, `contacts_while_moving` those while the robot moved (see
    docs/SCHEMAS.md); `collisions - contacts_while_moving` happened at
    standstill.
    """

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("obstacles", ObstacleTruth * MAX_OBSTACLES),
        ("object_base_p_m", _f64 * 3),
        ("goal_base_p_m", _f64 * 3),
        ("ee_base_p_m", _f64 * 3),
        ("min_separation_m", _f64),
        ("obstacle_count", _u32),
        ("collisions", _u32),
        ("flags", _u32),
        ("contacts_while_moving", _u32),
        ("min_separation_while_moving_m", _f64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::WorldTruth/2"


class ObstacleClassModel(ctypes.Structure):
    """The utility term of one obstacle class (inside `TaskModel`)."""

    _fields_ = [
        ("theta_m2", _f64 * 9),
        ("weight", _f64),
        ("dims", _u32),
        ("reserved", _u32),
        ("top_m", _f64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]` (never a service payload on its own)."""
        return "apprentice::ObstacleClassModel/2"


class DmpModel(ctypes.Structure):
    """The DMP behind a task model's nominal (inside `TaskModel`)."""

    _fields_ = [
        ("execution_time_s", _f64),
        ("alpha_y", _f64),
        ("beta_y", _f64),
        ("base_p_start_m", _f64 * 3),
        ("base_p_goal_m", _f64 * 3),
        ("weights", _f64 * (3 * MAX_DMP_WEIGHTS_PER_DIM)),
        ("weights_per_dim", _u32),
        ("reserved", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]` (never a service payload on its own)."""
        return "apprentice::DmpModel/1"


class TaskModel(ctypes.Structure):
    """A complete task model (nominal, obstacle terms, DMP), learner -> daemon."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("model_id", _u64),
        ("period_ns", _u64),
        ("base_p_nominal_m", _f64 * (3 * MAX_MODEL_POINTS)),
        ("point_flags", _u32 * MAX_MODEL_POINTS),
        ("classes", ObstacleClassModel * MAX_MODEL_CLASSES),
        ("point_count", _u32),
        ("class_count", _u32),
        ("dmp", DmpModel),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::TaskModel/3"


class PathPose(ctypes.Structure):
    """One pose of a `PosePath`."""

    _fields_ = [
        ("base_p_ee_m", _f64 * 3),
        ("base_quat_ee_xyzw", _f64 * 4),
        ("hand_opening", _f64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]` (never a service payload on its own)."""
        return "apprentice::PathPose/1"


class PosePath(ctypes.Structure):
    """A timed path of flange poses, client -> daemon (then `FollowPath`)."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("path_id", _u64),
        ("dt_ns", _u64),
        ("pose_count", _u32),
        ("reserved", _u32),
        ("poses", PathPose * MAX_PATH_POSES),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::PosePath/1"


class GraspSceneSpec(ctypes.Structure):
    """The scene of one grasp trial (inside `GraspTrial`)."""

    _fields_ = [
        ("object_base_p_m", _f64 * 2),
        ("object_radius_m", _f64),
        ("object_height_m", _f64),
        ("table_z_m", _f64),
        ("hand_offset_m", _f64 * 3),
        ("table_clearance_m", _f64),
        ("capture_radius_m", _f64),
        ("workspace_min_m", _f64 * 3),
        ("workspace_max_m", _f64 * 3),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]` (never a service payload on its own)."""
        return "apprentice::GraspSceneSpec/1"


class GraspTrial(ctypes.Structure):
    """Grasp learner -> scene: set up, close or abort a trial."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("trial_id", _u64),
        ("phase", _u32),
        ("reserved", _u32),
        ("scene", GraspSceneSpec),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::GraspTrial/1"


class GraspOutcome(ctypes.Structure):
    """Scene -> grasp learner: the reward of a closed trial."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("trial_id", _u64),
        ("reward", _f64),
        ("value_m", _f64),
        ("grasp_base_p_m", _f64 * 3),
        ("samples", _u64),
        ("result", _u32),
        ("sample_index", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::GraspOutcome/1"


class DemoRequest(ctypes.Structure):
    """Grasp learner -> teachers: please demonstrate a grasp here."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("request_id", _u64),
        ("object_base_p_m", _f64 * 2),
        ("trial", _u64),
        ("degraded_value", _f64),
        ("teacher_seed", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::DemoRequest/1"


class DemoSample(ctypes.Structure):
    """One sample of a demonstrated hand trajectory (inside `GraspDemonstration`)."""

    _fields_ = [
        ("t_s", _f64),
        ("base_p_m", _f64 * 3),
        ("opening", _f64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]` (never a service payload on its own)."""
        return "apprentice::DemoSample/1"


class GraspDemonstration(ctypes.Structure):
    """A teacher -> grasp learner: the answer to one `DemoRequest`."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("request_id", _u64),
        ("sample_count", _u32),
        ("status", _u32),
        ("samples", DemoSample * MAX_DEMO_SAMPLES),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::GraspDemonstration/1"


class IkCycleTrace(ctypes.Structure):
    """What one IK cycle consumed, daemon IK thread -> recorders, every cycle."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("joint_state_seq", _u64),
        ("setpoint_seq", _u64),
        ("output_seq", _u64),
        ("mode_requests", _u32 * MAX_TRACED_MODE_REQUESTS),
        ("mode_request_count", _u32),
        ("flags", _u32),
        ("tracks_seq", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::IkCycleTrace/2"


class TaskCycleTrace(ctypes.Structure):
    """What one task cycle consumed, daemon task thread -> recorders, every cycle."""

    _fields_ = [
        ("stamp_ns", _u64),
        ("seq", _u64),
        ("joint_state_seq", _u64),
        ("first_frame_seq", _u64),
        ("last_frame_seq", _u64),
        ("frame_count", _u32),
        ("mode", _u32),
        ("fault_word", _u64),
        ("model_seq", _u64),
        ("model_stamp_ns", _u64),
        ("output_seq", _u64),
        ("motion_requests", _u32),
        ("motion_kind", _u32),
        ("motion_id", _u64),
        ("motion_path_id", _u64),
        ("motion_speed_m_s", _f64),
        ("motion_position_m", _f64 * 3),
        ("motion_quat_xyzw", _f64 * 4),
        ("motion_q_rad", _joints),
        ("flags", _u32),
        ("step_us", _u32),
        ("speed_scale", _f64),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name]`; iceoryx2 matches peers by it."""
        return "apprentice::TaskCycleTrace/3"


#: (struct, size in bytes, alignment in bytes) as in docs/SCHEMAS.md.
LAYOUTS = [
    (JointState, 224, 8),
    (JointCommand, 168, 8),
    (CartesianTarget, 88, 8),
    (TaskSetpoint, 216, 8),
    (TrackedObstacle, 96, 8),
    (ObstacleTracks, 3104, 8),
    (LatencySummary, 32, 8),
    (DaemonStatus, 648, 8),
    (CommandRequest, 184, 8),
    (CommandResponse, 40, 8),
    (DaemonLimits, 352, 8),
    (CameraFrameHeader, 136, 8),
    (ObstacleTruth, 72, 8),
    (WorldTruth, 840, 8),
    (ObstacleClassModel, 96, 8),
    (DmpModel, 1616, 8),
    (TaskModel, 59768, 8),
    (PathPose, 64, 8),
    (PosePath, 40 + 64 * MAX_PATH_POSES, 8),
    (GraspSceneSpec, 128, 8),
    (GraspTrial, 160, 8),
    (GraspOutcome, 80, 8),
    (DemoRequest, 64, 8),
    (DemoSample, 40, 8),
    (GraspDemonstration, 32 + 40 * MAX_DEMO_SAMPLES, 8),
    (IkCycleTrace, 72, 8),
    (TaskCycleTrace, 248, 8),
]

assert ctypes.sizeof(JointState) == 224
assert ctypes.sizeof(JointCommand) == 168
assert ctypes.sizeof(CartesianTarget) == 88
assert ctypes.sizeof(TaskSetpoint) == 216
assert ctypes.sizeof(LatencySummary) == 32
assert ctypes.sizeof(DaemonStatus) == 648
assert ctypes.sizeof(CameraFrameHeader) == 136
assert ctypes.sizeof(ObstacleTruth) == 72
assert ctypes.sizeof(WorldTruth) == 840
assert ctypes.sizeof(CommandRequest) == 184
assert ctypes.sizeof(CommandResponse) == 40
assert ctypes.sizeof(DaemonLimits) == 352
assert ctypes.sizeof(ObstacleClassModel) == 96
assert ctypes.sizeof(DmpModel) == 1616
assert ctypes.sizeof(TaskModel) == 59768
assert ctypes.sizeof(PathPose) == 64
assert ctypes.sizeof(PosePath) == 32808
assert ctypes.sizeof(GraspSceneSpec) == 128
assert ctypes.sizeof(GraspTrial) == 160
assert ctypes.sizeof(GraspOutcome) == 80
assert ctypes.sizeof(DemoRequest) == 64
assert ctypes.sizeof(DemoSample) == 40
assert ctypes.sizeof(GraspDemonstration) == 40992
assert ctypes.sizeof(IkCycleTrace) == 72
assert ctypes.sizeof(TaskCycleTrace) == 248
for _t, _size, _align in LAYOUTS:
    assert ctypes.sizeof(_t) == _size, _t.__name__
    assert ctypes.alignment(_t) == _align, _t.__name__
