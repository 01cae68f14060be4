#!/usr/bin/env python3
"""Golden data for the lift's GMM/GMR (clients/learner/src/lift/gmm.rs).

Paper 003, eq. 3-9: demonstrations of a human wrist reaching the same grasp
point of a table (table frame, m) from arbitrary starting points, each
normalised to 100 steps, modelled by a Gaussian mixture over
(phase, x, y, z) and regressed on the phase.

Reference: scikit-learn's GaussianMixture (covariance_type="full"), started
from exactly the Rust time-split initialisation (computed here in numpy:
point i goes to interval min(floor((t_i - t_min) / (t_max - t_min) K), K-1),
each component its interval's mean and biased covariance plus reg_covar,
weighted by its share), passed as weights_init / means_init /
precisions_init; tol tiny and max_iter fixed, so both run the same EM
iterations. The resampling is numpy's interp on linspace(t0, t1, 100); GMR
(eq. 5-9, and the mixture's law-of-total-covariance form) is computed here
in numpy from scikit-learn's fitted parameters, independently of the Rust
code.

Run (numpy 2.4.6, scikit-learn 1.9.1; scripts/requirements.txt):
    python3 -m venv /tmp/lift_venv && /tmp/lift_venv/bin/pip install numpy scikit-learn
    /tmp/lift_venv/bin/python scripts/goldens/lift_gmm_goldens.py
Writes clients/learner/tests/data/lift_gmm_golden.json (commit it).
"""
import json
import pathlib

import numpy as np
import sklearn
from sklearn.mixture import GaussianMixture

OUT = pathlib.Path(__file__).resolve().parents[2] / "clients/learner/tests/data/lift_gmm_golden.json"
STEPS = 100
GRASP_M = np.array([-0.05, 0.25, 0.02])  # table frame


def demonstration(rng, k):
    """A reach from an arbitrary start to the grasp point, min-jerk with a
    lift, 1 mm noise fading to 0.3 mm at the grasp; irregular sampling."""
    n = int(rng.integers(70, 180))
    duration = rng.uniform(1.5, 3.0)
    dt = rng.uniform(0.7, 1.3, n - 1)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    t = t / t[-1] * duration + rng.uniform(0.0, 5.0)  # any start time
    tau = (t - t[0]) / (t[-1] - t[0])
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    start = GRASP_M + np.array([-0.3, 0.2, -0.2]) + rng.uniform(-0.12, 0.12, 3)
    p = start[None, :] + (GRASP_M - start)[None, :] * s[:, None]
    p[:, 2] += rng.uniform(0.05, 0.12) * np.sin(np.pi * s) ** 2
    noise = (0.001 * (1 - tau) + 0.0003 * tau)[:, None] * rng.standard_normal((n, 3))
    return t, p + noise


def normalise(t, p):
    tq = np.linspace(t[0], t[-1], STEPS)
    return np.stack([np.interp(tq, t, p[:, a]) for a in range(3)], axis=1)


def time_split(x, k, reg):
    t = x[:, 0]
    label = np.minimum(np.floor((t - t.min()) / (t.max() - t.min()) * k).astype(int), k - 1)
    w, mu, cov = [], [], []
    for c in range(k):
        xc = x[label == c]
        m = xc.mean(axis=0)
        d = xc - m
        w.append(len(xc) / len(x))
        mu.append(m)
        cov.append(d.T @ d / len(xc) + reg * np.eye(4))
    return np.array(w), np.array(mu), np.array(cov)


def gauss1(x, m, v):
    return np.exp(-0.5 * (x - m) ** 2 / v) / np.sqrt(2 * np.pi * v)


def gmr(w, mu, cov, t):
    k = len(w)
    h = np.array([w[c] * gauss1(t, mu[c, 0], cov[c, 0, 0]) for c in range(k)])
    beta = h / h.sum()
    means, covs = [], []
    for c in range(k):
        s_st = cov[c, 1:, 0]
        means.append(mu[c, 1:] + s_st * (t - mu[c, 0]) / cov[c, 0, 0])
        covs.append(cov[c, 1:, 1:] - np.outer(s_st, s_st) / cov[c, 0, 0])
    mean = sum(beta[c] * means[c] for c in range(k))
    cov_eq9 = sum(beta[c] ** 2 * covs[c] for c in range(k))
    second = sum(beta[c] * (covs[c] + np.outer(means[c], means[c])) for c in range(k))
    return beta, mean, cov_eq9, second - np.outer(mean, mean)


def case(name, demos, k, reg, max_iter, tol):
    norm = [normalise(t, p) for t, p in demos]
    phase = np.arange(STEPS) / (STEPS - 1)
    x = np.concatenate([np.column_stack([phase, d]) for d in norm], axis=0)
    w0, mu0, cov0 = time_split(x, k, reg)
    gm = GaussianMixture(
        n_components=k,
        covariance_type="full",
        reg_covar=reg,
        tol=tol,
        max_iter=max_iter,
        init_params="random_from_data",
        weights_init=w0,
        means_init=mu0,
        precisions_init=np.linalg.inv(cov0),
        random_state=0,
    )
    gm.fit(x)
    rows = [gmr(gm.weights_, gm.means_, gm.covariances_, t) for t in phase]
    return {
        "name": name,
        "components": k,
        "reg_covar": reg,
        "max_iter": max_iter,
        "tol": tol,
        "normalised": [d.tolist() for d in norm],
        "init_weights": w0.tolist(),
        "init_means": mu0.tolist(),
        "init_covariances": cov0.tolist(),
        "n_iter": int(gm.n_iter_),
        "converged": bool(gm.converged_),
        "lower_bound": float(gm.lower_bound_),
        "log_likelihood": float(gm.score(x)),
        "weights": gm.weights_.tolist(),
        "means": gm.means_.tolist(),
        "covariances": gm.covariances_.tolist(),
        "gmr_phase": phase.tolist(),
        "gmr_beta": [r[0].tolist() for r in rows],
        "gmr_mean_m": [r[1].tolist() for r in rows],
        "gmr_cov_m2": [r[2].tolist() for r in rows],
        "gmr_mixture_cov_m2": [r[3].tolist() for r in rows],
    }


def main():
    rng = np.random.default_rng(20240603)
    demos = [demonstration(rng, k) for k in range(6)]
    out = {
        "generator": "scripts/goldens/lift_gmm_goldens.py",
        "numpy": np.__version__,
        "sklearn": sklearn.__version__,
        "steps": STEPS,
        "grasp_m": GRASP_M.tolist(),
        "demos": [{"t_s": t.tolist(), "p_m": p.tolist()} for t, p in demos],
        "cases": [
            case("k5_reg1e-6", demos, 5, 1e-6, 500, 1e-12),
            case("k3_reg1e-5", demos, 3, 1e-5, 500, 1e-12),
        ],
    }
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    for c in out["cases"]:
        print(f"{c['name']}: {c['n_iter']} iterations, converged {c['converged']}, score {c['log_likelihood']:.9f}")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
