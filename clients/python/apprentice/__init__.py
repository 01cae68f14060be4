"""Apprentice's Python client: attach to the controller's iceoryx2 bus.

A typed API over the ctypes layouts of `apprentice.schemas` (written from
docs/SCHEMAS.md and checked against it in CI), returning numpy arrays:

    import apprentice
    arm = apprentice.Client()                 # $APPRENTICE_BUS_PREFIX or apprentice_
    js = arm.joint_state()                    # JointState: q_rad, qd_rad_s, tau_nm (np.ndarray)
    st = arm.status()                         # Status: mode, position_m, q_measured_rad, ...
    arm.move([0.4, 0.1, 0.45])                # waits until it arrives; MotionFailed if not
    path = arm.record_flange(5.0)             # rows t_s, x, y, z, qx, qy, qz, qw
    arm.push_model(points, terms)             # a task model; ModelRefused with the reason

The client only opens services (never creates them): without a daemon on
the prefix it raises NoDaemon at once. iceoryx2 must be 0.10.0, the
release every peer of the bus runs.
"""

# The layouts import without iceoryx2 or numpy (the CI's doc check runs on
# a bare Python); the API loads them on first use (PEP 562).
from . import schemas

_API = {
    "Client",
    "JointState",
    "Status",
    "ObstacleTerm",
    "NoDaemon",
    "MotionFailed",
    "Refused",
    "ModelRefused",
}

__all__ = sorted(_API) + ["schemas"]


def __getattr__(name):
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'apprentice' has no attribute {name!r}")
