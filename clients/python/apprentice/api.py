"""The typed API (see the package doc): numpy arrays over apprentice.schemas."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from . import schemas
from .client import Bus, NoDaemon, receive_newest, send_command, wait_for_sample

__all__ = [
    "Client",
    "JointState",
    "Status",
    "ObstacleTerm",
    "NoDaemon",
    "MotionFailed",
    "Refused",
    "ModelRefused",
]


class Refused(Exception):
    """The daemon refused a command: `code` is the ErrorCode's name."""

    def __init__(self, code: str, detail: str):
        super().__init__(f"refused: {code} ({detail})")
        self.code = code


class MotionFailed(Exception):
    """An accepted motion ended without arriving: `code` is the ErrorCode's name."""

    def __init__(self, motion_id: int, code: str):
        super().__init__(f"motion {motion_id} failed: {code}")
        self.motion_id = motion_id
        self.code = code


class ModelRefused(Exception):
    """The daemon refused a task model: `reason` is the ModelRejection's name,
    `index` / `axis` / `value` / `limit` say where (docs/SCHEMAS.md)."""

    def __init__(self, model_id: int, st: schemas.DaemonStatus):
        self.model_id = model_id
        self.reason = schemas.enum_name(schemas.ModelRejection, st.model_rejection)
        self.index, self.axis = st.model_rejection_index, st.model_rejection_axis
        self.value, self.limit = st.model_rejection_value, st.model_rejection_limit
        super().__init__(
            f"model {model_id} refused: {self.reason} (index {self.index}, axis {self.axis}, "
            f"value {self.value:g}, limit {self.limit:g})"
        )


@dataclass(frozen=True)
class ObstacleTerm:
    """One obstacle class's utility term of a task model:
    `weight * exp(-0.5 d^T theta^-1 d)`, `d` the flange minus the obstacle
    (base x, y only when `dims` is PLANAR)."""

    theta_m2: np.ndarray
    weight: float
    dims: schemas.ClassDims = schemas.ClassDims.PLANAR
    top_m: float = 0.0

    @staticmethod
    def isotropic(sigma_m: float, weight: float) -> "ObstacleTerm":
        """A planar term with theta = sigma^2 I."""
        return ObstacleTerm(np.diag([sigma_m**2, sigma_m**2, 1.0]), weight)


@dataclass(frozen=True)
class JointState:
    """One `apprentice/joint_state` sample (the servo's measurement)."""

    seq: int
    stamp_ns: int
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    tau_nm: np.ndarray
    status_flags: int
    last_command_seq: int


@dataclass(frozen=True)
class Status:
    """The parts of `apprentice/status` a client acts on (`raw` has all)."""

    seq: int
    stamp_ns: int
    mode: str
    safety_flags: list
    motion_id: int
    motion_state: str
    motion_error: str
    position_m: np.ndarray
    orientation_xyzw: np.ndarray
    q_measured_rad: np.ndarray
    q_command_rad: np.ndarray
    raw: schemas.DaemonStatus


def _array(values, n: int) -> np.ndarray:
    return np.array(list(values)[:n], dtype=np.float64)


class Client:
    """A connection to one Apprentice bus (prefix)."""

    def __init__(self, prefix: Optional[str] = None, node_name: str = "apprentice-py"):
        self.prefix = prefix or os.environ.get(schemas.PREFIX_ENV, schemas.DEFAULT_PREFIX)
        self._bus = Bus(self.prefix, node_name=node_name)
        self._js = None
        self._status = None
        self._seq = 0

    def joint_state(self, timeout_s: float = 2.0) -> JointState:
        """The newest joint state (NoDaemon if none within `timeout_s`)."""
        if self._js is None:
            self._js = self._bus.subscriber(schemas.JOINT_STATE, schemas.JointState)
        js = wait_for_sample(self._js, "joint state", timeout_s)
        n = js.joint_count
        return JointState(
            seq=js.seq,
            stamp_ns=js.stamp_ns,
            q_rad=_array(js.q_rad, n),
            qd_rad_s=_array(js.qd_rad_s, n),
            tau_nm=_array(js.tau_nm, n),
            status_flags=js.status_flags,
            last_command_seq=js.last_command_seq,
        )

    def _status_sub(self):
        if self._status is None:
            self._status = self._bus.subscriber(schemas.STATUS, schemas.DaemonStatus)
        return self._status

    def status(self, timeout_s: float = 2.0) -> Status:
        """The daemon's newest status (NoDaemon if none within `timeout_s`)."""
        return _status_of(wait_for_sample(self._status_sub(), "daemon status", timeout_s))

    def move(
        self,
        position_m: Sequence[float],
        orientation_xyzw: Optional[Sequence[float]] = None,
        speed_m_s: float = 0.0,
        timeout_s: float = 30.0,
    ) -> Status:
        """Moves the flange to `position_m` (base frame, m), waiting until it
        arrives; returns the status then. Raises Refused, MotionFailed or
        TimeoutError."""
        status_sub = self._status_sub()
        self._seq += 1
        req = schemas.CommandRequest()
        req.stamp_ns = time.monotonic_ns()
        req.seq = self._seq
        req.kind = schemas.CommandKind.MOVE_CARTESIAN
        t = req.target
        t.stamp_ns, t.seq = req.stamp_ns, req.seq
        t.base_p_target_m[:] = [float(v) for v in position_m]
        t.base_quat_target_xyzw[:] = list(orientation_xyzw) if orientation_xyzw else [0.0, 0.0, 0.0, 1.0]
        t.flags = schemas.TargetFlags.HAS_ORIENTATION if orientation_xyzw else 0
        t.max_speed_m_s = speed_m_s
        r = send_command(self._bus, req, 5.0)
        if r.error != schemas.ErrorCode.OK:
            raise Refused(
                schemas.enum_name(schemas.ErrorCode, r.error),
                f"detail_index {r.detail_index}, detail_value {r.detail_value:g}",
            )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = receive_newest(status_sub)
            if st is not None and st.motion_id == r.motion_id:
                if st.motion_state == schemas.MotionState.ARRIVED:
                    return _status_of(st)
                if st.motion_state == schemas.MotionState.FAILED:
                    raise MotionFailed(r.motion_id, schemas.enum_name(schemas.ErrorCode, st.motion_error))
            time.sleep(0.01)
        raise TimeoutError(f"motion {r.motion_id} neither arrived nor failed within {timeout_s:.1f} s")


    def limits(self, timeout_s: float = 2.0) -> schemas.DaemonLimits:
        """What the daemon enforces (`apprentice/limits`: workspace box, task
        period, tracker class count, ...), as the raw structure."""
        sub = self._bus.subscriber(schemas.LIMITS, schemas.DaemonLimits)
        return wait_for_sample(sub, "daemon limits", timeout_s)

    def record_flange(self, duration_s: float, poll_s: float = 0.01) -> np.ndarray:
        """The flange pose for `duration_s`, one row per daemon status (the
        daemon's FK of the measured joints, at its status rate):
        `t_s, x_m, y_m, z_m, qx, qy, qz, qw`, `t_s` from the first row.
        `apprentice teach record` records at the joint state's rate instead."""
        sub = self._status_sub()
        rows, last_seq = [], None
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            st = receive_newest(sub)
            if st is not None and st.seq != last_seq:
                last_seq = st.seq
                rows.append([st.stamp_ns * 1e-9, *st.base_p_ee_m, *st.base_quat_ee_xyzw])
            time.sleep(poll_s)
        out = np.array(rows, dtype=np.float64).reshape(-1, 8)
        if len(out):
            out[:, 0] -= out[0, 0]
        return out

    def push_model(
        self,
        points_m: np.ndarray,
        terms: Sequence[ObstacleTerm],
        model_id: Optional[int] = None,
        timeout_s: float = 10.0,
    ) -> int:
        """Hands the daemon a task model (docs/SCHEMAS.md, "Model hand-off"):
        the nominal `points_m` (N x 3, base frame, m, one per task period) and
        one term per tracker class. Waits until the daemon adopts it (or holds
        it pending while a task runs) and returns its id; raises ModelRefused
        with the daemon's reason, or TimeoutError."""
        pts = np.asarray(points_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or not 2 <= len(pts) <= schemas.MAX_MODEL_POINTS:
            raise ValueError(f"points_m must be N x 3 with 2 <= N <= {schemas.MAX_MODEL_POINTS}, not {pts.shape}")
        if len(terms) > schemas.MAX_MODEL_CLASSES:
            raise ValueError(f"{len(terms)} obstacle terms, at most {schemas.MAX_MODEL_CLASSES}")
        limits = self.limits()
        sub = self._status_sub()
        before = wait_for_sample(sub, "daemon status", 2.0)
        if model_id is None:
            model_id = max(before.model_id, before.model_pending_id) + 1
        m = schemas.TaskModel()
        m.stamp_ns = time.monotonic_ns()
        m.seq = 1
        m.model_id = model_id
        m.period_ns = limits.task_period_ns
        m.base_p_nominal_m[: 3 * len(pts)] = [float(v) for v in pts.reshape(-1)]
        m.point_count = len(pts)
        m.class_count = len(terms)
        for k, t in enumerate(terms):
            c = m.classes[k]
            c.theta_m2[:] = [float(v) for v in np.asarray(t.theta_m2, dtype=np.float64).reshape(9)]
            c.weight, c.dims, c.top_m = float(t.weight), int(t.dims), float(t.top_m)
        publisher = self._bus.publisher(schemas.TASK_MODEL, schemas.TaskModel)
        # Kept alive until the daemon answers: it is served from this
        # publisher's history (a daemon subscribing late connects in
        # update_connections).
        publisher.send_copy(m)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            publisher.update_connections()
            st = receive_newest(sub)
            if st is not None:
                if st.model_id == model_id or st.model_pending_id == model_id:
                    return model_id
                if st.models_rejected > before.models_rejected and st.model_rejected_id == model_id:
                    raise ModelRefused(model_id, st)
            time.sleep(0.02)
        raise TimeoutError(f"the daemon did not answer model {model_id} within {timeout_s:.1f} s")


def _status_of(st: schemas.DaemonStatus) -> Status:
    n = st.joint_count
    return Status(
        seq=st.seq,
        stamp_ns=st.stamp_ns,
        mode=schemas.enum_name(schemas.DaemonMode, st.mode),
        safety_flags=schemas.flag_names(schemas.SafetyFlags, st.safety_flags),
        motion_id=st.motion_id,
        motion_state=schemas.enum_name(schemas.MotionState, st.motion_state),
        motion_error=schemas.enum_name(schemas.ErrorCode, st.motion_error),
        position_m=np.array(list(st.base_p_ee_m), dtype=np.float64),
        orientation_xyzw=np.array(list(st.base_quat_ee_xyzw), dtype=np.float64),
        q_measured_rad=_array(st.q_measured_rad, n),
        q_command_rad=_array(st.q_command_rad, n),
        raw=st,
    )
