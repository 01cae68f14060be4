#!/usr/bin/env python3
"""Golden reference for daemon/src/tgp/kalman.rs (constant-velocity obstacle filter).

Independent implementation: filterpy's KalmanFilter (predict; Joseph-form
update) with Q from filterpy's Q_discrete_white_noise. Runs seeded noisy
measurement sequences (straight line, sinusoid, random walk), some with
missing measurements where only predict runs, and writes every step's x and P
after predict and after update, plus the squared Mahalanobis distance of the
innovation, to daemon/tests/data/kalman_cv.json (floats at full repr
precision).

    python3 -m venv /tmp/kfvenv
    /tmp/kfvenv/bin/pip install -r scripts/requirements.txt   # or: filterpy numpy
    /tmp/kfvenv/bin/python scripts/goldens/kalman_goldens.py

State [x, y, vx, vy] (m, m/s), measurement [x, y] (m), table frame.
"""

import json
import pathlib

import filterpy
import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

OUT = pathlib.Path(__file__).resolve().parents[2] / "daemon" / "tests" / "data" / "kalman_cv.json"


def mat(a):
    return [[float(v) for v in row] for row in np.asarray(a)]


def vec(a):
    return [float(v) for v in np.asarray(a).ravel()]


def make_filter(cfg, z0):
    dt = cfg["dt_s"]
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F = np.array(
        [[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )
    kf.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    kf.Q = Q_discrete_white_noise(
        dim=2, dt=dt, var=cfg["process_accel_std_m_s2"] ** 2, block_size=2, order_by_dim=False
    )
    sm2 = cfg["measurement_std_m"] ** 2
    sv2 = cfg["initial_velocity_std_m_s"] ** 2
    kf.R = np.eye(2) * sm2
    kf.x = np.array([[z0[0]], [z0[1]], [0.0], [0.0]])
    kf.P = np.diag([sm2, sm2, sv2, sv2])
    return kf


def run_case(name, cfg, truth, rng, missing):
    """truth: (N, 2) true positions; measurement 0 starts the track."""
    z = truth + rng.normal(0.0, cfg["measurement_std_m"], size=truth.shape)
    kf = make_filter(cfg, z[0])
    case = {
        "name": name,
        "config": cfg,
        "F": mat(kf.F),
        "H": mat(kf.H),
        "Q": mat(kf.Q),
        "R": mat(kf.R),
        "z0": vec(z[0]),
        "x0": vec(kf.x),
        "P0": mat(kf.P),
        "steps": [],
    }
    for k in range(1, len(z)):
        kf.predict()
        step = {"x_prior": vec(kf.x), "P_prior": mat(kf.P)}
        if k in missing:
            kf.update(None)
            step["z"] = None
            step["mahalanobis2"] = None
        else:
            kf.update(z[k])
            step["z"] = vec(z[k])
            # y and SI are filterpy's innovation and inverse innovation
            # covariance of this update (computed from the prior).
            step["mahalanobis2"] = float((kf.y.T @ kf.SI @ kf.y)[0, 0])
        step["x_post"] = vec(kf.x)
        step["P_post"] = mat(kf.P)
        case["steps"].append(step)
    return case


def main():
    rng = np.random.default_rng(20240613)
    cases = []

    # 50 Hz, hand-moved object.
    cfg = {
        "dt_s": 0.02,
        "process_accel_std_m_s2": 2.0,
        "measurement_std_m": 0.005,
        "initial_velocity_std_m_s": 0.5,
    }
    n = 120
    t = np.arange(n) * cfg["dt_s"]
    line = np.stack([0.2 + 0.3 * t, -0.1 + 0.15 * t], axis=1)
    cases.append(run_case("straight_line", cfg, line, rng, missing={10, 11, 57}))

    sinus = np.stack([0.4 + 0.1 * np.sin(2.0 * np.pi * 0.5 * t), 0.05 * np.cos(2.0 * np.pi * 0.5 * t)], axis=1)
    cases.append(run_case("sinusoid", cfg, sinus, rng, missing={30, 31, 32, 90}))

    # Random walk of the velocity at a coarser rate and larger noise.
    cfg_rw = {
        "dt_s": 0.05,
        "process_accel_std_m_s2": 0.8,
        "measurement_std_m": 0.02,
        "initial_velocity_std_m_s": 1.0,
    }
    n = 100
    acc = rng.normal(0.0, cfg_rw["process_accel_std_m_s2"], size=(n, 2))
    vel = np.cumsum(acc * cfg_rw["dt_s"], axis=0)
    pos = np.cumsum(vel * cfg_rw["dt_s"], axis=0) + np.array([0.5, 0.0])
    cases.append(run_case("random_walk", cfg_rw, pos, rng, missing={5, 40, 41, 99}))

    out = {
        "generator": "scripts/goldens/kalman_goldens.py",
        "filterpy_version": filterpy.__version__,
        "numpy_version": np.__version__,
        "model": "constant velocity, state [x, y, vx, vy], Joseph-form update",
        "cases": cases,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    # Compact, one filter step per line.
    text = json.dumps(out, separators=(",", ":")).replace('{"x_prior"', '\n{"x_prior"')
    OUT.write_text(text + "\n")
    print(f"wrote {OUT} ({sum(len(c['steps']) for c in cases)} steps in {len(cases)} cases)")


if __name__ == "__main__":
    main()
