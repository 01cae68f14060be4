#!/usr/bin/env python3
"""Generate the DTW goldens for clients/learner/tests/learner/dtw_golden.rs.

The reference is the Python package dtaidistance 2.5.1 (numpy 2.4.6,
CPython 3.11), not our code:

    python -m venv /tmp/gvenv
    /tmp/gvenv/bin/pip install dtaidistance==2.5.1 numpy==2.4.6
    /tmp/gvenv/bin/python scripts/goldens/dtw_goldens.py
    # writes clients/learner/tests/data/dtw_golden.json

Functions matched (all with inner_dist 'squared euclidean', no penalty,
psi, max_dist, max_step or pruning):

* ``dtw.distance(a, b, window=w)`` for 1-D series,
* ``dtw_ndim.distance(a, b, window=w)`` for 3-D series,
* ``dtw.warping_path`` / ``dtw_ndim.warping_path`` for the path.

Their default is the pure-Python code (``use_c=False`` is the DTWSettings
default); each case is computed with the default, with ``use_c=False``
explicitly (asserted identical) and with the C library (``use_c=True``). The
C distance is asserted equal to 1e-12 relative. The C path differs from the
Python one where the backtracking meets a tie (Python prefers up over left,
the C code left over up); the golden is the Python path, and each case
records whether the C path agrees. ``window=0`` is not a golden: Python
returns inf (its band is empty) while the C code and the docstring treat 0
as "no band"; the script asserts both so a change of the reference shows.

Inputs are rounded to 9 decimals so that JSON parsers without exact float
round-trip (serde_json's default) still read the same doubles: a decimal of
at most 15 digits with exponent >= -22 is parsed by one correctly rounded
division. The golden distance is also stored as its IEEE 754 bits
(``distance_bits``), for the bit-identity count.
"""

import json
import math
import pathlib
import platform
import struct

import dtaidistance
import numpy as np
from dtaidistance import dtw, dtw_ndim

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = ROOT / "clients" / "learner" / "tests" / "data" / "dtw_golden.json"

assert dtaidistance.__version__ == "2.5.1", dtaidistance.__version__


def rounded(x):
    """Round to 9 decimals and check each value prints with <= 15 digits."""
    x = np.round(np.asarray(x, dtype=np.double), 9)
    for v in x.reshape(-1):
        mantissa = repr(float(v)).lstrip("-").split("e")[0]
        assert len(mantissa.replace(".", "").strip("0")) <= 15, v
    return x


def float_bits(x):
    """IEEE 754 bits: serde_json's default parser may be 1 ulp off on 17 digits."""
    return struct.unpack("<Q", struct.pack("<d", float(x)))[0]


def path_list(p):
    return [[int(i), int(j)] for i, j in p]


def reference(a, b, window):
    """Distance and path by the reference, with the C cross-check."""
    ndim = a.ndim > 1
    mod = dtw_ndim if ndim else dtw
    d_default = mod.distance(a, b, window=window)
    d_py = mod.distance(a, b, window=window, use_c=False)
    d_c = mod.distance(a, b, window=window, use_c=True)
    p_default, pd_default = mod.warping_path(a, b, window=window, include_distance=True)
    p_py = mod.warping_path(a, b, window=window, use_c=False)
    p_c = mod.warping_path(a, b, window=window, use_c=True)
    assert d_default == d_py, (d_default, d_py)
    assert path_list(p_default) == path_list(p_py)
    assert pd_default == d_py, (pd_default, d_py)
    assert math.isfinite(d_py)
    assert abs(d_c - d_py) <= 1e-12 * max(1.0, abs(d_py)), (d_c, d_py)
    return d_py, path_list(p_py), d_c, path_list(p_c) == path_list(p_py)


def case(cases, name, a, b, window):
    a = rounded(a)
    b = rounded(b)
    d, p, d_c, c_equal = reference(a, b, window)
    dim = 1 if a.ndim == 1 else a.shape[1]
    cases.append({
        "name": name,
        "dim": dim,
        "len_a": len(a),
        "len_b": len(b),
        "window": window,
        "a": [float(v) for v in a.reshape(-1)],
        "b": [float(v) for v in b.reshape(-1)],
        "distance": d,
        "distance_bits": float_bits(d),
        "distance_c": d_c,
        "path": p,
        "path_c_equal": c_equal,
    })


def smooth_3d(n, shift_s, duration_s=1.0):
    """A pick-and-place-like curve sampled at n points, time-shifted."""
    t = np.linspace(0.0, duration_s, n) - shift_s
    return np.stack([
        0.4 + 0.2 * np.sin(2 * np.pi * t),
        -0.1 + 0.15 * np.cos(np.pi * t),
        0.3 + 0.1 * np.sin(np.pi * t) ** 2,
    ], axis=1)


def main():
    rng = np.random.default_rng(20250)
    cases = []

    # Random 1-D, different lengths, with and without windows.
    for (n, m), windows in [
        ((5, 7), [None, 1, 2, 3]),
        ((7, 5), [None, 2]),
        ((1, 1), [None]),
        ((1, 6), [None, 1]),
        ((6, 1), [None, 2]),
        ((30, 30), [None, 1, 4]),
        ((50, 80), [None, 5, 20, 40]),
        ((80, 50), [10]),
        ((200, 150), [None, 10, 60]),
        ((150, 200), [None]),
    ]:
        a = rng.normal(size=n)
        b = rng.normal(size=m)
        for w in windows:
            case(cases, f"random1d_{n}x{m}_w{w}", a, b, w)

    # Random 3-D.
    for (n, m), windows in [
        ((5, 7), [None, 2]),
        ((50, 80), [None, 10]),
        ((64, 64), [None, 1, 8]),
        ((200, 150), [None, 20]),
    ]:
        a = rng.normal(size=(n, 3))
        b = rng.normal(size=(m, 3))
        for w in windows:
            case(cases, f"random3d_{n}x{m}_w{w}", a, b, w)

    # Smooth trajectories with a time shift (the eq. 4 use: generated vs
    # demonstrated path), different sampling.
    for w in [None, 15]:
        case(cases, f"smooth3d_shift_120x100_w{w}", smooth_3d(120, 0.0), smooth_3d(100, 0.08), w)
    t1 = np.linspace(0, 1, 90)
    t2 = np.linspace(0, 1, 110)
    for w in [None, 10]:
        case(cases, f"smooth1d_shift_90x110_w{w}",
             np.sin(2 * np.pi * t1), np.sin(2 * np.pi * (t2 - 0.1)), w)

    # Ties: small integer series, where the backtracking rule decides. Keep
    # the cases where C and Python disagree plus as many where they agree.
    disagree, agree = 0, 0
    for _ in range(4000):
        if disagree >= 24 and agree >= 12:
            break
        a = rng.integers(0, 3, size=rng.integers(1, 7)).astype(np.double)
        b = rng.integers(0, 3, size=rng.integers(1, 7)).astype(np.double)
        w = [None, 1, 2][int(rng.integers(0, 3))]
        _, _, _, c_equal = reference(a, b, w)
        if not c_equal and disagree < 24:
            disagree += 1
            case(cases, f"tie1d_{disagree}_c_differs", a, b, w)
        elif c_equal and agree < 12:
            agree += 1
            case(cases, f"tie1d_{agree}_c_agrees", a, b, w)
    assert disagree >= 24
    found = 0
    for _ in range(4000):
        if found >= 8:
            break
        a = rng.integers(0, 2, size=(int(rng.integers(2, 7)), 3)).astype(np.double)
        b = rng.integers(0, 2, size=(int(rng.integers(2, 7)), 3)).astype(np.double)
        w = [None, 2][int(rng.integers(0, 2))]
        _, _, _, c_equal = reference(a, b, w)
        if not c_equal:
            found += 1
            case(cases, f"tie3d_{found}_c_differs", a, b, w)
    assert found >= 8

    # Ties created by the square root: best_path compares sqrt of the
    # accumulated costs, and near 2**54 adjacent doubles share a sqrt. Found
    # by search; each differs from a backtracking on the squared costs.
    n26 = 2.0 ** 26
    for a, b in [
        ([2 * n26, 2 * n26 + 1, n26 - 1, 0], [3 * n26, 2 * n26 + 1, 3 * n26, 2 * n26 + 1, n26 + 1]),
        ([3 * n26, 2 * n26 + 1, n26 + 1, n26], [2 * n26, 2 * n26 + 1, 0]),
        ([n26 + 1, 0, n26 + 1], [n26, n26 - 1, 3 * n26, n26 - 1]),
        ([3 * n26, 2 * n26 + 1, 0, n26 + 1, 2 * n26 + 1], [n26 - 1, n26]),
        ([n26 + 1, 2 * n26, n26 - 1, n26 - 1, 2 * n26 + 1], [2 * n26 + 1, 2 * n26, 3 * n26]),
    ]:
        a = np.array(a)
        b = np.array(b)
        _, wps_squared = dtw.warping_paths(a, b, keep_int_repr=True)
        assert path_list(dtw.best_path(wps_squared)) != path_list(dtw.warping_path(a, b))
        idx = sum(1 for c in cases if c["name"].startswith("sqrt_tie")) + 1
        case(cases, f"sqrt_tie_{idx}", a, b, None)

    # window=0: not a golden (see the header); pin the reference behaviour.
    a = rounded(rng.normal(size=6))
    b = rounded(rng.normal(size=8))
    assert dtw.distance(a, b, window=0, use_c=False) == math.inf
    assert dtw.distance(a, b, window=0, use_c=True) == dtw.distance(a, b, use_c=True)

    doc = {
        "generator": "scripts/goldens/dtw_goldens.py",
        "reference": {
            "dtaidistance": dtaidistance.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
            "functions": "dtw.distance, dtw.warping_path (dim 1); "
                         "dtw_ndim.distance, dtw_ndim.warping_path (dim 3); "
                         "default use_c=False (pure Python)",
        },
        "layout": "a, b: row-major points (len x dim); path: [i, j] pairs, a index first",
        "cases": cases,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    print(f"{len(cases)} cases, C path differs in "
          f"{sum(not c['path_c_equal'] for c in cases)}, "
          f"{OUT.stat().st_size} bytes -> {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
