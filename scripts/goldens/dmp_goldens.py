#!/usr/bin/env python3
"""Golden reference for clients/learner/src/lfd/dmp.rs (discrete DMP).

Reference: ``movement_primitives.dmp.DMP`` of movement_primitives 0.9.1
(DFKI), with its compiled ``dmp_fast`` extension, so ``open_loop`` runs its
default step function ``rk4-cython``. Versions used for the committed file:
Python 3.11, numpy 2.4.6, movement_primitives 0.9.1, pytransform3d 3.18.0
(only needed because ``movement_primitives.dmp`` imports it at package import),
scipy 1.17.1.

    python3 -m venv /tmp/dmpvenv
    /tmp/dmpvenv/bin/pip install numpy==2.4.6 scipy movement_primitives==0.9.1
    /tmp/dmpvenv/bin/pip install --no-deps pytransform3d==3.18.0
    /tmp/dmpvenv/bin/python scripts/goldens/dmp_goldens.py
    # writes clients/learner/tests/data/dmp_golden.json

(pytransform3d can also live in a separate ``pip install --target DIR``
folder put on PYTHONPATH; that is how the committed file was made.) Without
the compiled ``dmp_fast`` the default step function is the pure-Python
``rk4``; it agreed with ``rk4-cython`` to 3e-17 m in a trial on a path like this, so
the goldens would only move by rounding.

What it records, for one smooth 3-D pick-and-place path (lift bump in z, a
sideways bump in y; 201 samples over 2 s, i.e. exactly the 0.01 s grid of
the default DMP step):

* the reference defaults (``DMP.__init__`` / ``DMP.imitate`` signatures);
* per config: the learned weights (``forcing_term.weights_``, shape
  n_dims x n_weights_per_dim) and the start/goal that ``imitate`` configured;
* per rollout: times, positions (``open_loop``), velocities and accelerations.
  ``open_loop`` only returns positions, so the rollout loop of
  ``dmp_open_loop`` is repeated here with the same step function to read the
  velocity state, and the positions are asserted bit-equal to ``open_loop``'s.
  Accelerations are the reference's transformation system (``_dmp_acc``)
  evaluated at each sample's time and state (not an RK stage);
* the reference's max reproduction error against the demonstration at
  dt = 0.001 s.

Inputs (demonstration, starts, goals, durations) and the values that must
agree to the bit (learned start/goal, rollout times) are also stored as
IEEE-754 bit patterns (``bits``, u64) because serde_json's default float
parser may be one ulp off for 17-digit decimals; the other outputs are plain
floats (repr precision).
"""

import inspect
import json
import math
import pathlib
import platform
import struct

import numpy as np
import movement_primitives
from movement_primitives.dmp import DMP
from movement_primitives.dmp import _dmp as dmp_module
from movement_primitives.dmp._dmp import DEFAULT_DMP_STEP_FUNCTION, DMP_STEP_FUNCTIONS

OUT = pathlib.Path(__file__).resolve().parents[2] / "clients" / "learner" / "tests" / "data" / "dmp_golden.json"

DEMO_DURATION_S = 2.0
DEMO_SAMPLES = 201


def bits(x):
    return struct.unpack("<Q", struct.pack("<d", float(x)))[0]


def exact_vec(a):
    a = np.asarray(a, dtype=float)
    return {"values": [float(x) for x in a], "bits": [bits(x) for x in a]}


def mat(a):
    return [[float(x) for x in row] for row in np.asarray(a, dtype=float)]


def demonstration():
    """Min-jerk transfer between two table points with a lift bump (z) and a
    sideways bump (y): smooth, non-trivial in every dimension."""
    t = np.linspace(0.0, DEMO_DURATION_S, DEMO_SAMPLES)
    s = t / DEMO_DURATION_S
    mj = 10.0 * s**3 - 15.0 * s**4 + 6.0 * s**5
    p0 = np.array([0.45, -0.20, 0.12])
    p1 = np.array([0.60, 0.25, 0.08])
    y = p0 + np.outer(mj, p1 - p0)
    y[:, 2] += 0.15 * np.sin(np.pi * mj) ** 2
    y[:, 1] += 0.03 * np.exp(-(((s - 0.4) / 0.12) ** 2))
    return t, y


def rollout(dmp, start, goal, execution_time_s, dt_s):
    """dmp_open_loop's loop with the default step function, keeping yd."""
    dmp.configure(start_y=np.array(start, dtype=float), goal_y=np.array(goal, dtype=float))
    dmp.execution_time_ = execution_time_s
    dmp.dt_ = dt_s
    T_ref, Y_ref = dmp.open_loop()

    step = DMP_STEP_FUNCTIONS[DEFAULT_DMP_STEP_FUNCTION]
    zeros = np.zeros(dmp.n_dims)
    y = np.copy(dmp.start_y)
    yd = np.zeros(dmp.n_dims)
    T = np.arange(0.0, execution_time_s + dt_s, dt_s)
    assert np.array_equal(T, T_ref)
    Y = np.empty((len(T), dmp.n_dims))
    Yd = np.empty((len(T), dmp.n_dims))
    Y[0], Yd[0] = y, yd
    for i in range(1, len(T)):
        step(
            T[i - 1], T[i], y, yd,
            goal_y=dmp.goal_y, goal_yd=zeros, goal_ydd=zeros,
            start_y=dmp.start_y, start_yd=zeros, start_ydd=zeros,
            goal_t=dmp.execution_time_, start_t=0.0,
            alpha_y=dmp.alpha_y, beta_y=dmp.beta_y,
            forcing_term=dmp.forcing_term, coupling_term=None,
            int_dt=dmp.int_dt, smooth_scaling=dmp.smooth_scaling)
        Y[i], Yd[i] = y, yd
    assert np.array_equal(Y, Y_ref), "manual loop differs from open_loop"

    Z = dmp.forcing_term.phase(T)
    F = dmp.forcing_term.forcing_term(Z)  # n_dims x n_steps
    Ydd = np.empty_like(Y)
    for i in range(len(T)):
        Ydd[i] = dmp_module._dmp_acc(
            Y[i], Yd[i], zeros, dmp.alpha_y, dmp.beta_y, dmp.goal_y, zeros, zeros,
            dmp.start_y, Z[i], dmp.execution_time_, F[:, i], None, 0.0, False)
    return T, Y, Yd, Ydd


def make_dmp(cfg, T, Y):
    dmp = DMP(
        n_dims=Y.shape[1], execution_time=float(T[-1] - T[0]),
        n_weights_per_dim=cfg["n_weights_per_dim"],
        alpha_y=cfg["alpha_y"], beta_y=cfg["beta_y"])
    dmp.imitate(T, Y, regularization_coefficient=cfg["regularization"],
                allow_final_velocity=cfg["allow_final_velocity"])
    return dmp


def run_case(name, cfg, T, Y, rollouts, reproduction_dt_s=None):
    dmp = make_dmp(cfg, T, Y)
    case = {
        "name": name,
        "config": cfg,
        "weights": mat(dmp.forcing_term.weights_),
        "start": exact_vec(dmp.start_y),
        "goal": exact_vec(dmp.goal_y),
        "execution_time_s": float(dmp.execution_time_),
        "rollouts": [],
    }
    demo_start, demo_goal, demo_tau = np.copy(dmp.start_y), np.copy(dmp.goal_y), dmp.execution_time_
    for r in rollouts:
        start = demo_start if r["start"] is None else np.array(r["start"])
        goal = demo_goal if r["goal"] is None else np.array(r["goal"])
        tau = demo_tau * r["time_scale"]
        T_r, Y_r, Yd_r, Ydd_r = rollout(dmp, start, goal, tau, r["dt_s"])
        case["rollouts"].append({
            "name": r["name"],
            "start": exact_vec(start),
            "goal": exact_vec(goal),
            "execution_time_s": {"value": float(tau), "bits": bits(tau)},
            "dt_s": {"value": float(r["dt_s"]), "bits": bits(r["dt_s"])},
            "times_s": exact_vec(T_r),
            "positions": mat(Y_r),
            "velocities": mat(Yd_r),
            "accelerations": mat(Ydd_r),
        })
    if reproduction_dt_s is not None:
        # Every k-th rollout sample is a demonstration sample time.
        T_r, Y_r, _, _ = rollout(dmp, demo_start, demo_goal, demo_tau, reproduction_dt_s)
        k = int(round((T[1] - T[0]) / reproduction_dt_s))
        idx = np.arange(len(T)) * k
        assert np.allclose(T_r[idx], T, rtol=0.0, atol=1e-12)
        err = np.linalg.norm(Y_r[idx] - Y, axis=1)
        case["reproduction"] = {
            "dt_s": {"value": reproduction_dt_s, "bits": bits(reproduction_dt_s)},
            "max_error_m": float(err.max()),
            "final_position": [float(x) for x in Y_r[-1]],
        }
    return case


def reference_defaults():
    init = inspect.signature(DMP.__init__).parameters
    imitate = inspect.signature(DMP.imitate).parameters
    probe = DMP(n_dims=1)
    return {
        "n_weights_per_dim": init["n_weights_per_dim"].default,
        "alpha_y": init["alpha_y"].default,
        "beta_y": init["beta_y"].default,
        "dt_s": init["dt"].default,
        "int_dt_s": init["int_dt"].default,
        "regularization": imitate["regularization_coefficient"].default,
        "allow_final_velocity": imitate["allow_final_velocity"].default,
        "overlap": probe.forcing_term.overlap,
        "alpha_z": {"value": probe.forcing_term.alpha_z, "bits": bits(probe.forcing_term.alpha_z)},
        "step_function": DEFAULT_DMP_STEP_FUNCTION,
    }


def main():
    T, Y = demonstration()
    new_goal = [0.50, 0.32, 0.20]
    new_start = [0.40, -0.25, 0.15]
    rollouts = [
        {"name": "original", "start": None, "goal": None, "time_scale": 1.0, "dt_s": 0.01},
        {"name": "new_goal", "start": None, "goal": new_goal, "time_scale": 1.0, "dt_s": 0.01},
        {"name": "new_start", "start": new_start, "goal": None, "time_scale": 1.0, "dt_s": 0.01},
        {"name": "new_start_and_goal", "start": new_start, "goal": new_goal, "time_scale": 1.0, "dt_s": 0.01},
        {"name": "slow_1_5x", "start": None, "goal": None, "time_scale": 1.5, "dt_s": 0.01},
        {"name": "slow_1_5x_new_goal", "start": None, "goal": new_goal, "time_scale": 1.5, "dt_s": 0.01},
        {"name": "original_dt_0_004", "start": None, "goal": None, "time_scale": 1.0, "dt_s": 0.004},
    ]
    cases = [
        run_case(
            "main",
            {"n_weights_per_dim": 20, "alpha_y": 25.0, "beta_y": 6.25,
             "regularization": 0.0, "allow_final_velocity": False},
            T, Y, rollouts, reproduction_dt_s=0.001),
        run_case(
            "regularised_final_velocity",
            {"n_weights_per_dim": 12, "alpha_y": 30.0, "beta_y": 7.5,
             "regularization": 1e-3, "allow_final_velocity": True},
            T, Y, rollouts[:2]),
        run_case(
            "reference_defaults",
            {"n_weights_per_dim": 10, "alpha_y": 25.0, "beta_y": 6.25,
             "regularization": 0.0, "allow_final_velocity": False},
            T, Y, rollouts[:1]),
    ]

    out = {
        "generator": "scripts/goldens/dmp_goldens.py",
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "movement_primitives": movement_primitives.__version__,
        },
        "reference": "movement_primitives.dmp.DMP: imitate(T, Y, regularization_coefficient, "
                     "allow_final_velocity); configure(start_y, goal_y); execution_time_ = tau; "
                     "dt_ = dt; open_loop()",
        "defaults": reference_defaults(),
        "demo": {
            "times_s": exact_vec(T),
            "positions_m": [exact_vec(row) for row in Y],
        },
        "cases": cases,
    }
    assert math.isclose(out["defaults"]["alpha_z"]["value"], -math.log(0.01))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(out, separators=(",", ":"))
    # One array of per-sample rows per line keeps diffs readable.
    for key in ('"positions"', '"velocities"', '"accelerations"', '"positions_m"', '"weights"', '"rollouts"'):
        text = text.replace(key + ":", "\n" + key + ":")
    OUT.write_text(text + "\n")
    n_roll = sum(len(c["rollouts"]) for c in cases)
    print(f"wrote {OUT} ({len(cases)} cases, {n_roll} rollouts)")
    for c in cases:
        if "reproduction" in c:
            print(f"{c['name']}: reference reproduction error {c['reproduction']['max_error_m']:.3e} m")


if __name__ == "__main__":
    main()
