#!/usr/bin/env python3
"""Independent eq. 3 demonstrations for clients/learner/tests/learner/emulation_independent.rs.

Written from paper 002 (section 4, eq. 1-4 and footnote 2) with numpy,
scipy and dtaidistance; it calls none of our Rust. It makes, per case (a
known theta and a noise seed), a demonstration store the learner reads
(`<out>/<case>/eq3/manifest.toml` and one CSV per demonstration), the true
nominal trajectory, and the figures of footnote 2 at the true theta.

    python -m venv /tmp/gvenv
    /tmp/gvenv/bin/pip install numpy==2.4.6 scipy==1.17.1 dtaidistance==2.5.1
    /tmp/gvenv/bin/python scripts/goldens/eq3_demos.py
    # writes clients/learner/tests/data/eq3/

The reading of eq. 3 (docs/RESULTS.md, "The reading of eq. 3"): at sample
k of the nominal zeta^N, x_k lies in the normal plane of zeta^N at k and
minimises

    U(x_k) = w_a |x_k - x_k^N|^2 + sum_j w_j exp(-1/2 f_j^T theta_j^-1 f_j)

with f_j the table-plane (x, y) offset of x_k from obstacle j's foot (a
column taller than the path: beside it the term does not depend on z), and
theta_j in m^2. w_a and w_j are the task's (config/task.toml:
mpc.attraction_per_m2 and the class's weight); the paper's own figures use
w_a = w_j = 1 and no 1/2, which is the same family with theta scaled by 2
and the weights' ratio fixed.

Each solution is found by BFGS in the plane, warm-started at the previous
sample's solution (a person's path is continuous; the minimiser is not
allowed to jump: the script fails if a step exceeds 3 times the nominal's
largest step). Demonstrations are resampled at 100 Hz with their own
duration and a smooth time warp, plus Gaussian noise on every coordinate.

Footnote 2, as we compute it (and the Rust report must agree): the
demonstration and a trajectory (the nominal, or zeta_U) are aligned by DTW
(squared Euclidean, dtaidistance's warping_path); each demonstration sample
k gets the mean squared distance over the path's pairs that contain it,
MSE = 1/t_d sum_k of those; MSE_R is the mean over demonstrations of
MSE_U, Pr = (sum MSE_d - sum MSE_U) / sum MSE_d * 100.
"""

import json
import math
import os
import pathlib
import tomllib

import numpy as np
from dtaidistance import dtw_ndim
from scipy.optimize import minimize

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = pathlib.Path(os.environ.get("EQ3_OUT", ROOT / "clients/learner/tests/data/eq3"))
# EQ3_READING=paper generates with the paper's literal exp(-f^T theta^-1 f)
# (no 1/2) into EQ3_OUT, to measure what the other reading does to the
# learner (docs/RESULTS.md); the goldens use the documented reading.
HALF = 1.0 if os.environ.get("EQ3_READING") == "paper" else 0.5
TASK = "eq3"
CLASS = "red"
RATE_HZ = 100.0
NOISE_M = 0.0005
PATH_Z_M = 0.13
NOMINAL_DURATION_S = 2.4
NOMINAL_SAMPLES = 241

# Per avoiding demonstration: phase of the nominal the obstacle sits beside,
# side (+1 left of the direction of travel, the inside of the bend), distance
# from the path in sigmas along the path's lateral normal. Where the
# minimiser would jump (a fold: the strongly elongated class on the inside
# of the bend, or closer than about 2 sigma) no person moves like that, so
# the spots avoid it.
SPOTS = [(0.38, +1, 2.0), (0.52, -1, 2.4), (0.62, +1, 2.7), (0.46, -1, 3.0)]
SPOTS_OUTSIDE = [(0.46, -1, 2.0), (0.52, -1, 2.4), (0.62, -1, 2.7), (0.56, -1, 3.0)]
# (case name, major sigma m, minor sigma m, major axis deg from base x, spots).
THETAS = [
    ("iso4", 0.04, 0.04, 0.0, SPOTS),
    ("aniso5x3_30", 0.05, 0.03, 30.0, SPOTS),
    ("long10x2p5_100", 0.10, 0.025, 100.0, SPOTS_OUTSIDE),
]
SEEDS = [0, 1]
# Data that cannot determine theta, which the learner must say instead of
# returning a number (seed 0 only): every obstacle so far from the path
# that it bends nothing; and (for the record of what one demonstration
# can do) a single avoiding demonstration, as in the paper's YuMi task.
DEGENERATE = [
    ("far_iso4", 0.04, 0.04, 0.0, [(0.38, +1, 7.0), (0.52, -1, 7.5), (0.62, +1, 8.0), (0.46, -1, 8.0)]),
    ("weak_iso4", 0.04, 0.04, 0.0, [(0.38, +1, 4.5), (0.52, -1, 5.0), (0.62, +1, 5.0), (0.46, -1, 5.5)]),
    ("single_aniso5x3_30", 0.05, 0.03, 30.0, [(0.52, -1, 2.4)]),
]
PLAIN = 4


def task_weights():
    cfg = tomllib.loads((ROOT / "config/task.toml").read_text())
    w_a = cfg["mpc"]["attraction_per_m2"]
    term = next(t for t in cfg["obstacle_term"] if t["class"] == CLASS)
    return w_a, term["weight"], term["top_m"]


def theta_of(major, minor, deg):
    a = math.radians(deg)
    r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return r @ np.diag([major**2, minor**2]) @ r.T


def nominal():
    """Minimum-jerk along a quadratic Bezier at PATH_Z_M, NOMINAL_SAMPLES."""
    p0 = np.array([0.32, -0.22])
    c = np.array([0.58, -0.02])
    p2 = np.array([0.46, 0.24])
    s = np.linspace(0.0, 1.0, NOMINAL_SAMPLES)
    m = 10 * s**3 - 15 * s**4 + 6 * s**5
    xy = ((1 - m) ** 2)[:, None] * p0 + (2 * (1 - m) * m)[:, None] * c + (m**2)[:, None] * p2
    return np.column_stack([xy, np.full(len(s), PATH_Z_M)])


def tangents(path):
    t = np.gradient(path, axis=0)
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def plane_basis(t):
    """Lateral (horizontal, left of travel) and the second normal."""
    n1 = np.cross([0.0, 0.0, 1.0], t)
    n1 /= np.linalg.norm(n1)
    n2 = np.cross(t, n1)
    return n1, n2


def solve(path, obstacles, theta, w_a, w):
    """zeta_U: per sample the minimiser of eq. 3 in the normal plane."""
    inv = np.linalg.inv(theta)
    ts = tangents(path)
    u = np.zeros(2)
    out = []
    for k, (xn, t) in enumerate(zip(path, ts)):
        n1, n2 = plane_basis(t)
        b = np.column_stack([n1, n2])

        def f(v):
            x = xn + b @ v
            val = w_a * v @ v
            grad = 2 * w_a * v
            for y in obstacles:
                d = (x - y)[:2]
                e = w * math.exp(-HALF * d @ inv @ d)
                val += e
                g3 = np.zeros(3)
                g3[:2] = -2.0 * HALF * e * (inv @ d)
                grad = grad + b.T @ g3
            return val, grad

        r = minimize(f, u, jac=True, method="BFGS", options={"gtol": 1e-11, "maxiter": 500})
        u = r.x
        out.append(xn + b @ u)
    out = np.array(out)
    step = np.linalg.norm(np.diff(out, axis=0), axis=1).max()
    nominal_step = np.linalg.norm(np.diff(path, axis=0), axis=1).max()
    if step > 3 * nominal_step:
        raise SystemExit(f"the minimiser jumps {step * 1e3:.1f} mm: move the obstacle")
    return out


def resample(path, rng):
    """At RATE_HZ over its own duration, with a smooth time warp and noise."""
    duration = NOMINAL_DURATION_S * rng.uniform(0.9, 1.1)
    warp = rng.uniform(-0.25, 0.25)
    n = int(round(duration * RATE_HZ)) + 1
    t = np.arange(n) / RATE_HZ
    s = np.clip(t / t[-1] + warp * np.sin(math.pi * t / t[-1]) / math.pi, 0.0, 1.0)
    x = s * (len(path) - 1)
    k = np.minimum(np.floor(x).astype(int), len(path) - 2)
    f = (x - k)[:, None]
    p = path[k] * (1 - f) + path[k + 1] * f
    return t, p + rng.normal(0.0, NOISE_M, p.shape)


def per_sample_mse(traj, demo):
    """Footnote 2 over the DTW alignment: per demonstration sample the mean
    squared distance over its pairs, averaged over the samples; and the
    largest per-sample RMS."""
    path = dtw_ndim.warping_path(traj, demo)
    sq = np.zeros(len(demo))
    cnt = np.zeros(len(demo))
    for i, j in path:
        sq[j] += float(np.sum((traj[i] - demo[j]) ** 2))
        cnt[j] += 1
    e = sq / cnt
    return float(e.mean()), float(math.sqrt(e.max()))


def write_csv(path, t, p):
    with path.open("w") as f:
        f.write("t_s,x_m,y_m,z_m\n")
        for ti, pi in zip(t, p):
            f.write(f"{float(ti)!r},{float(pi[0])!r},{float(pi[1])!r},{float(pi[2])!r}\n")


def main():
    w_a, w, top_m = task_weights()
    assert PATH_Z_M < top_m, "the path must pass beside the column, below its top"
    zn = nominal()
    ts = tangents(zn)
    cases = []
    runs = [(t, seed, False) for t in THETAS for seed in SEEDS]
    runs += [(t, 0, True) for t in DEGENERATE]
    for (name, major, minor, deg, spots), seed, degenerate in runs:
        theta = theta_of(major, minor, deg)
        inv = np.linalg.inv(theta)
        if True:
            rng = np.random.default_rng(1000 * seed + len(cases))
            case = f"{name}_s{seed}"
            store = OUT / case / TASK
            store.mkdir(parents=True, exist_ok=True)
            entries = []
            figures = []
            for i in range(PLAIN):
                t, p = resample(zn, rng)
                demo = f"plain_{i + 1}"
                write_csv(store / f"{demo}.csv", t, p)
                entries.append((demo, t, []))
            for i, (phase, side, n_sigma) in enumerate(spots):
                k = int(round(phase * (len(zn) - 1)))
                n1, _ = plane_basis(ts[k])
                sigma_n = 1.0 / math.sqrt(n1[:2] @ inv @ n1[:2])
                y = zn[k] + side * n_sigma * sigma_n * n1
                y[2] = 0.0
                zu = solve(zn, [y], theta, w_a, w)
                t, p = resample(zu, rng)
                demo = f"red_{i + 1}"
                write_csv(store / f"{demo}.csv", t, p)
                entries.append((demo, t, [y.tolist()]))
                mse_d, _ = per_sample_mse(zn, p)
                mse_u, worst = per_sample_mse(zu, p)
                figures.append(
                    {
                        "demo": demo,
                        "obstacle_m": y.tolist(),
                        "max_deviation_m": float(np.linalg.norm(zu - zn, axis=1).max()),
                        "mse_d_m2": mse_d,
                        "mse_u_m2": mse_u,
                        "max_error_m": worst,
                    }
                )
            with (store / "manifest.toml").open("w") as f:
                f.write("version = 1\n")
                for demo, t, obs in entries:
                    f.write("\n[[demonstrations]]\n")
                    f.write(f'name = "{demo}"\nfile = "{demo}.csv"\n')
                    f.write(f'source = "import:scripts/goldens/eq3_demos.py {case}"\n')
                    f.write("stored_unix_s = 1798156800\n")
                    f.write(f"samples = {len(t)}\nduration_s = {float(t[-1])!r}\n")
                    f.write("obstacles = []\n" if not obs else "")
                    for o in obs:
                        f.write(f'\n[[demonstrations.obstacles]]\nclass = "{CLASS}"\n')
                        f.write(f"base_p_m = [{float(o[0])!r}, {float(o[1])!r}, {float(o[2])!r}]\n")
            d_sum = sum(x["mse_d_m2"] for x in figures)
            u_sum = sum(x["mse_u_m2"] for x in figures)
            cases.append(
                {
                    "case": case,
                    "sigma_major_m": major,
                    "sigma_minor_m": minor,
                    "major_axis_deg": deg,
                    "theta_m2": theta.tolist(),
                    "seed": seed,
                    "degenerate": degenerate,
                    "at_true_theta": {
                        "demos": figures,
                        "mse_r_m2": u_sum / len(figures),
                        "pr_percent": (d_sum - u_sum) / d_sum * 100.0,
                    },
                }
            )
            print(case, f"MSE_R {u_sum / len(figures):.3g}", f"Pr {(d_sum - u_sum) / d_sum * 100:.2f}")
    np.savetxt(OUT / "nominal.csv", zn, delimiter=",", header="x_m,y_m,z_m", comments="", fmt="%.17g")
    meta = {
        "generator": "scripts/goldens/eq3_demos.py",
        "reading": "U = w_a |x - x^N|^2 + w exp(-%g f_xy^T theta^-1 f_xy), x in the normal plane" % HALF,
        "attraction_per_m2": w_a,
        "weight": w,
        "class": CLASS,
        "task": TASK,
        "noise_m": NOISE_M,
        "rate_hz": RATE_HZ,
        "cases": cases,
    }
    (OUT / "cases.json").write_text(json.dumps(meta, indent=1) + "\n")


if __name__ == "__main__":
    main()
