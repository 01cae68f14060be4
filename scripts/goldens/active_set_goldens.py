#!/usr/bin/env python3
"""Golden reference for daemon/src/tgp/mpc/active_set.rs (the MPC's dual
active-set QP solver).

Independent implementation: the `quadprog` package (Turlach and
Weingessel's Fortran implementation of Goldfarb and Idnani 1983), which
solves min 1/2 x^T G x - a^T x subject to C^T x >= b. The QPs have the
MPC's shape: G banded positive definite (3 sub-diagonals, as the 2x2
blocks of the horizon couple neighbours), rows of one or two non-zeros on
neighbouring unknowns (action and trust-region bounds), some of them
active. For each: G (its lower band by column), the gradient g, the rows
`a^T x <= b`, the minimiser, the active rows and their multipliers, to
daemon/tests/data/active_set_qps.json (floats at full repr precision).

    python3 -m venv /tmp/gvenv
    /tmp/gvenv/bin/pip install numpy quadprog
    /tmp/gvenv/bin/python scripts/goldens/active_set_goldens.py
"""

import json
import pathlib

import numpy as np
import quadprog

OUT = pathlib.Path(__file__).resolve().parents[2] / "daemon" / "tests" / "data" / "active_set_qps.json"
BAND = 3


def u(rng, lo, hi):
    """A uniform draw rounded to 1e-6: the inputs are exact as written."""
    return round(float(rng.uniform(lo, hi)), 6)


def banded_pd(rng, n):
    """G = B B^T + I with B lower banded (bandwidth 2): banded within BAND;
    rounded to 1e-6 (still positive definite: the rounding is far below
    the smallest eigenvalue, 1)."""
    b = np.zeros((n, n))
    for c in range(n):
        for r in range(c, min(n, c + 2)):
            b[r, c] = rng.uniform(-1, 1)
    return np.round(b @ b.T + np.eye(n), 6)


def case(rng, n, m, scale_g):
    g_mat = banded_pd(rng, n)
    grad = np.array([u(rng, -scale_g, scale_g) for _ in range(n)])
    rows = []
    for _ in range(m):
        i = int(rng.integers(0, n - 1))
        if rng.uniform() < 0.3:
            entries = [(i, u(rng, -1, 1))]
        else:
            entries = [(i, u(rng, -1, 1)), (i + 1, u(rng, -1, 1))]
        # Through a point near 0: feasible.
        rows.append({"index": [e[0] for e in entries], "value": [e[1] for e in entries],
                     "b": u(rng, 0.02, 0.22)})
    a_mat = np.zeros((m, n))
    b_vec = np.zeros(m)
    for k, r in enumerate(rows):
        for i, v in zip(r["index"], r["value"]):
            a_mat[k, i] = v
        b_vec[k] = r["b"]
    # quadprog: min 1/2 x G x - a x, C^T x >= b  <=>  -A x >= -b.
    x, _f, _xu, _it, lagr, iact = quadprog.solve_qp(g_mat, -grad, -a_mat.T, -b_vec, 0)
    active = sorted(int(i) - 1 for i in iact if i > 0)
    return {
        "n": n,
        # Column c: G[c][c], G[c+1][c], ... down to the band (G symmetric).
        "g_lower_band": [[float(g_mat[r, c]) for r in range(c, min(n, c + BAND + 1))]
                         for c in range(n)],
        "gradient": [float(v) for v in grad],
        "rows": rows,
        "x": [float(v) for v in x],
        "active": active,
        "multipliers": [float(lagr[i]) for i in active],
    }


def main():
    rng = np.random.default_rng(20261224)
    cases = []
    for n, m, s, count in [(6, 10, 1.0, 10), (12, 40, 3.0, 10), (30, 80, 3.0, 6), (30, 150, 5.0, 6)]:
        for _ in range(count):
            cases.append(case(rng, n, m, s))
    out = {
        "generator": "scripts/goldens/active_set_goldens.py",
        "reference": "quadprog (Goldfarb-Idnani, Fortran)",
        "band": BAND,
        "cases": cases,
    }
    OUT.write_text(json.dumps(out) + "\n")
    act = [len(c["active"]) for c in cases]
    print(f"{len(cases)} QPs to {OUT}; active rows per QP {min(act)}..{max(act)}")


if __name__ == "__main__":
    main()
