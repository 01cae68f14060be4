#!/usr/bin/env python3
"""Golden data for the expected-deviation GP (clients/learner/src/iedl/gp.rs).

Reference: scikit-learn's GaussianProcessRegressor with
ConstantKernel(s_f^2) * RBF(length_scale=[w_d...]) (anisotropic, "ARD"),
fixed (optimizer=None), observation noise as `alpha` = s_n^2 (so the
predicted std is the latent f's, as in the Rust code), normalize_y=False,
trained on y - m_0 (the prior mean m_0 added back to the mean).

Inputs: a 2-D object location on a 10 x 60 cm table plus a 2-D action (the
two offsets of paper 000's first experiment), with the paper's widths for
successful trials (0.2 location, 0.02 motion parameters); targets a smooth
reward-like surface plus noise. Two cases: the paper's widths with a small
noise, and a narrow-width, noise-free case (the failed-trial widths 0.02 /
0.002) that stresses the factorisation.

Run: python3 scripts/goldens/iedl_gp_goldens.py  (numpy 2.4.6,
scikit-learn 1.9.1; scripts/requirements.txt). Writes
clients/learner/tests/data/iedl_gp_golden.json.
"""
import json
import pathlib

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel

OUT = pathlib.Path(__file__).resolve().parents[2] / "clients/learner/tests/data/iedl_gp_golden.json"


def reward(x):
    loc, off = x[:, :2], x[:, 2:]
    # Best offsets depend smoothly on the location (a kinematic mismatch).
    best = np.stack([0.15 + 0.1 * loc[:, 1], -0.05 + 0.2 * loc[:, 0]], axis=1)
    return 1.0 - 4.0 * np.sum((off - best) ** 2, axis=1)


def case(rng, name, widths, signal_variance, noise_variance, prior_mean, n, m):
    def sample(k):
        loc = np.stack([rng.uniform(0.3, 0.4, k), rng.uniform(-0.3, 0.3, k)], axis=1)
        off = np.stack([rng.uniform(0.05, 0.25, k), rng.uniform(-0.05, 0.1, k)], axis=1)
        return np.concatenate([loc, off], axis=1)

    x = sample(n)
    y = reward(x) + rng.normal(0.0, max(noise_variance, 1e-6) ** 0.5, n)
    xq = np.concatenate([sample(m - 5), x[:5] + 1e-3], axis=0)  # some near the data
    kernel = ConstantKernel(signal_variance, "fixed") * RBF(length_scale=widths, length_scale_bounds="fixed")
    alpha = noise_variance if noise_variance > 0 else 1e-10
    gp = GaussianProcessRegressor(kernel=kernel, alpha=alpha, optimizer=None, normalize_y=False)
    gp.fit(x, y - prior_mean)
    mean, std = gp.predict(xq, return_std=True)
    return {
        "name": name,
        "widths": list(widths),
        "signal_variance": signal_variance,
        "noise_variance": alpha,
        "prior_mean": prior_mean,
        "x": x.tolist(),
        "y": y.tolist(),
        "query": xq.tolist(),
        "mean": (mean + prior_mean).tolist(),
        "std": std.tolist(),
    }


def main():
    rng = np.random.default_rng(20261216)
    cases = [
        case(rng, "paper_success_widths", [0.2, 0.2, 0.02, 0.02], 1.0, 1e-4, 0.0, 60, 40),
        case(rng, "narrow_noise_free", [0.02, 0.02, 0.002, 0.002], 0.5, 0.0, 0.3, 40, 30),
    ]
    OUT.write_text(
        json.dumps(
            {"versions": {"sklearn": sklearn.__version__, "numpy": np.__version__}, "cases": cases}
        )
    )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
