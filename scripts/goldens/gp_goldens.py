#!/usr/bin/env python3
"""Golden data for the learner's GP regression (clients/learner/src/lfd/gp.rs).

Reference: scikit-learn's GaussianProcessRegressor with
ConstantKernel * RBF + WhiteKernel, normalize_y=True, alpha=1e-10 (defaults),
fitted per axis to three noisy demonstrations of a 3-D pick-and-place-like
path over phase s in [0, 1]. Two cases per axis:

- fixed: the initial kernel, optimizer=None (exact comparison of the
  algebra: mean, predictive std, log marginal likelihood);
- fitted: the marginal-likelihood optimum. scikit-learn stops L-BFGS-B at
  its default tolerances; the optimum is then polished with scipy's
  L-BFGS-B on scikit-learn's own log_marginal_likelihood (gtol 1e-12), so
  both implementations are compared at the true optimum, and the
  predictions there come from scikit-learn with optimizer=None.

Run: python3 scripts/goldens/gp_goldens.py  (numpy 2.4.6, scipy 1.17.1,
scikit-learn 1.9.1; see scripts/requirements.txt). Writes
clients/learner/tests/data/gp_golden.json.
"""
import json
import pathlib

import numpy as np
import scipy
import sklearn
from scipy.optimize import minimize
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

OUT = pathlib.Path(__file__).resolve().parents[2] / "clients/learner/tests/data/gp_golden.json"
BOUNDS = (1e-5, 1e5)


def path(s):
    """A minimum-jerk sweep from (0.30, -0.20, 0.25) to (0.50, 0.20, 0.15) with a lift."""
    m = 10 * s**3 - 15 * s**4 + 6 * s**5
    x = 0.30 + 0.20 * m
    y = -0.20 + 0.40 * m
    z = 0.25 - 0.10 * m + 0.08 * np.sin(np.pi * s) ** 2
    return np.stack([x, y, z], axis=1)


def main():
    rng = np.random.default_rng(20261213)
    xs, ys = [], []
    for d in range(3):
        n = 30
        s = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, n - 2)]))
        warp = s + 0.03 * (d - 1) * np.sin(np.pi * s)  # each demo a little faster or slower
        p = path(warp) + rng.normal(0.0, 0.004, (n, 3))
        xs.append(s)
        ys.append(p)
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    x_test = np.linspace(-0.1, 1.1, 49)
    init = dict(signal_variance=1.0, length_scale=0.2, noise_variance=0.01)

    def kernel(signal_variance, length_scale, noise_variance):
        return (ConstantKernel(signal_variance, BOUNDS) * RBF(length_scale, BOUNDS)
                + WhiteKernel(noise_variance, BOUNDS))

    axes = []
    for a in range(3):
        k0 = kernel(**init)
        fixed = GaussianProcessRegressor(kernel=k0, optimizer=None, normalize_y=True).fit(x[:, None], y[:, a])
        fm, fs = fixed.predict(x_test[:, None], return_std=True)
        sk = GaussianProcessRegressor(kernel=k0, normalize_y=True, n_restarts_optimizer=0, random_state=0)
        sk.fit(x[:, None], y[:, a])
        theta_sk = sk.kernel_.theta.copy()
        res = minimize(lambda t: tuple(-v for v in sk.log_marginal_likelihood(t, eval_gradient=True, clone_kernel=True)),
                       theta_sk, jac=True, method="L-BFGS-B", bounds=np.log([BOUNDS] * 3),
                       options=dict(gtol=1e-12, ftol=1e-15, maxiter=1000))
        theta = res.x
        polished = GaussianProcessRegressor(kernel=sk.kernel_.clone_with_theta(theta), optimizer=None,
                                            normalize_y=True).fit(x[:, None], y[:, a])
        pm, ps = polished.predict(x_test[:, None], return_std=True)
        lml, grad = polished.log_marginal_likelihood(theta, eval_gradient=True)
        axes.append(dict(
            y=y[:, a].tolist(),
            fixed_lml=float(fixed.log_marginal_likelihood_value_),
            fixed_mean=fm.tolist(), fixed_std=fs.tolist(),
            sklearn_theta=theta_sk.tolist(),
            sklearn_lml=float(sk.log_marginal_likelihood_value_),
            theta=theta.tolist(), lml=float(lml), lml_gradient_norm=float(np.linalg.norm(grad)),
            mean=pm.tolist(), std=ps.tolist(),
        ))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(dict(
        generator="scripts/goldens/gp_goldens.py",
        versions=dict(numpy=np.__version__, scipy=scipy.__version__, sklearn=sklearn.__version__),
        kernel="ConstantKernel * RBF + WhiteKernel, normalize_y=True, alpha=1e-10",
        bounds=list(BOUNDS), init=init, x=x.tolist(), x_test=x_test.tolist(), axes=axes,
    ), indent=1))
    print(f"wrote {OUT}")
    for a, ax in enumerate(axes):
        print(f"axis {a}: theta sklearn {np.round(ax['sklearn_theta'], 6)} polished {np.round(ax['theta'], 6)} "
              f"lml {ax['sklearn_lml']:.9f} -> {ax['lml']:.9f} |grad| {ax['lml_gradient_norm']:.2e}")


if __name__ == "__main__":
    main()
