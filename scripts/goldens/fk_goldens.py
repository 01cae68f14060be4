#!/usr/bin/env python3
"""Generate the forward-kinematics goldens for daemon/tests/daemon/robot_fk.rs.

The reference is an implementation independent of the daemon:
roboticstoolbox-python's DH models (its own DH forward kinematics, with DH
parameters from the manufacturers' documentation), not our URDF parser.

    python scripts/goldens/fk_goldens.py   # writes daemon/tests/data/fk_*.json

Frame conventions handled here (see also robots/*.urdf):

* Panda: ``rtb.models.DH.Panda()`` (modified DH, Franka's table). Its last DH
  frame already includes d7 = 0.107 m, i.e. it *is* panda_link8. The model
  carries a default ``tool`` (0.103 m along z, -45 deg about z: the Franka
  hand's TCP); we remove it (tool = identity) so the frame equals
  panda_link8. Cross-checked against the URDF model ``rtb.models.Panda()``
  (franka_description) fkine to panda_link8 at every golden q.
* UR5: ``rtb.models.DH.UR5()`` (standard DH) ships d1 = 0.089459 m; UR's
  published table and ur_description use d1 = 0.089159 m, so d1 is set to
  that. The DH base frame is ur_description's ``base`` frame, which is
  base_link rotated by pi about z; the DH flange frame 6 is ur_description's
  ``tool0``. So  T(base_link -> ee_link) = Rz(pi) * T_dh(q) * T(tool0 -> ee_link)
  with T(tool0 -> ee_link) = Rx(-pi/2)^-1 * Rz(pi/2) (both frames sit at
  wrist_3_link xyz 0 0.0823 0, tool0 rpy -pi/2 0 0, ee_link rpy 0 0 pi/2).
  The rtb URDF UR5 model needs a network download, so these two constants
  are instead cross-checked against a plain numpy evaluation of the
  published ur_description joint origins at every golden q.
"""

import json
import math
import pathlib

import numpy as np
import roboticstoolbox as rtb
from spatialmath import SE3
from spatialmath.base import r2q

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = ROOT / "daemon" / "tests" / "data"
SEED = 20240611
N_RANDOM = 50
HALF_PI = math.pi / 2


def quat_xyzw(R):
    s, v = r2q(R)[0], r2q(R)[1:]  # spatialmath: [s, vx, vy, vz]
    q = np.array([v[0], v[1], v[2], s])
    return q if q[3] >= 0 else -q


def case(q, T):
    return {
        "q": [float(x) for x in q],
        "position_m": [float(x) for x in T.t],
        "orientation_xyzw": [float(x) for x in quat_xyzw(T.R)],
    }


def rpy(xyz, r=0.0, p=0.0, y=0.0):
    return SE3(*xyz) * SE3.RPY(r, p, y, order="zyx")


def ur5_description_chain(q):
    """ur_description ur5 (legacy) joint origins, evaluated with numpy/SE3."""
    T = SE3()
    joints = [
        ((0, 0, 0.089159), (0, 0, 0), "z"),
        ((0, 0.13585, 0), (0, HALF_PI, 0), "y"),
        ((0, -0.1197, 0.425), (0, 0, 0), "y"),
        ((0, 0, 0.39225), (0, HALF_PI, 0), "y"),
        ((0, 0.093, 0), (0, 0, 0), "z"),
        ((0, 0, 0.09465), (0, 0, 0), "y"),
    ]
    for (xyz, (r, p, y), axis), qi in zip(joints, q):
        rot = SE3.Rz(qi) if axis == "z" else SE3.Ry(qi)
        T = T * rpy(xyz, r, p, y) * rot
    return T * rpy((0, 0.0823, 0), 0, 0, HALF_PI)


def random_qs(rng, lo, hi):
    return [rng.uniform(lo, hi) for _ in range(N_RANDOM)]


def check_close(A, B, what, q):
    dp = np.linalg.norm(A.t - B.t)
    dr = np.linalg.norm(A.R - B.R)
    if dp > 1e-12 or dr > 1e-12:
        raise SystemExit(f"{what} disagree at q={list(q)}: |dp|={dp}, |dR|={dr}")


def panda():
    dh = rtb.models.DH.Panda()
    dh.tool = SE3()  # drop the hand TCP: the frame is panda_link8
    urdf = rtb.models.Panda()
    lo = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    hi = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    rng = np.random.default_rng(SEED)
    qs = [dh.qz, dh.qr] + random_qs(rng, lo, hi)
    cases = []
    for q in qs:
        T = dh.fkine(q)
        check_close(T, urdf.fkine(q, end="panda_link8"), "DH.Panda and URDF Panda", q)
        cases.append(case(q, T))
    return {
        "source": "roboticstoolbox-python %s rtb.models.DH.Panda() (modified DH, Franka docs), "
        "tool removed so the frame is panda_link8; cross-checked against rtb.models.Panda() "
        "(franka_description URDF) fkine to panda_link8 to 1e-12; "
        "cases: qz, qr, then %d uniform random q in the limits, numpy seed %d"
        % (rtb.__version__, N_RANDOM, SEED),
        "robot": "panda",
        "flange_link": "panda_link8",
        "cases": cases,
    }


def ur5():
    dh = rtb.models.DH.UR5()
    dh.links[0].d = 0.089159  # UR's published d1 (rtb ships 0.089459)
    base = SE3.Rz(math.pi)  # base_link -> DH base ("base" in ur_description)
    tool0_to_ee = SE3.Rx(-HALF_PI).inv() * SE3.Rz(HALF_PI)
    lo = np.array([-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi])
    rng = np.random.default_rng(SEED + 1)
    qs = [dh.qz, dh.qr] + random_qs(rng, lo, -lo)
    cases = []
    for q in qs:
        T = base * dh.fkine(q) * tool0_to_ee
        check_close(T, ur5_description_chain(q), "DH.UR5 (+ frame constants) and ur_description", q)
        cases.append(case(q, T))
    return {
        "source": "roboticstoolbox-python %s rtb.models.DH.UR5() (standard DH) with d1 = 0.089159 "
        "(UR published; rtb ships 0.089459), expressed as base_link -> ee_link: "
        "Rz(pi) * T_dh(q) * Rx(pi/2) * Rz(pi/2); constants cross-checked against the "
        "ur_description joint origins to 1e-12; cases: qz, qr, then %d uniform random q "
        "in the limits, numpy seed %d" % (rtb.__version__, N_RANDOM, SEED + 1),
        "robot": "ur5",
        "flange_link": "ee_link",
        "cases": cases,
    }


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for name, make in [("panda", panda), ("ur5", ur5)]:
        data = make()
        # json.dumps writes floats with repr(): shortest round-trip form.
        path = OUT / f"fk_{name}.json"
        path.write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {path} ({len(data['cases'])} cases)")


if __name__ == "__main__":
    main()
