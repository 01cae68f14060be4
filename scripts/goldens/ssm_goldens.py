#!/usr/bin/env python3
"""Golden reference for daemon/src/safety/ssm.rs (speed and separation
monitoring, ISO/TS 15066:2016 5.5.4).

Independent implementation, written from the standard's formula, not from
the Rust code:

- the separation: scipy's bounded minimiser (L-BFGS-B) finds the point of
  the solid cylinder nearest to the flange centre (the Rust code clamps in
  closed form); the separation is that distance minus the flange radius and
  the direction is the unit vector from that point to the flange centre;
- the protective separation distance
  S_p(s) = v_h (T_r + s T_s1) + s v_r T_r + s v_r s T_s1 / 2 + C + Z_d + Z_r
  with v_h = obstacle speed (+ k sigma_v once measured, else the ISO 13855
  bound) times the horizontal part of the direction, v_r the flange's speed
  towards the obstacle;
- the scale: the largest s in [0, 1] with S_p(s) <= S for every obstacle,
  by scipy's brentq root finder (the Rust code solves the quadratic).

Writes daemon/tests/data/ssm_cases.json (floats at full repr precision):

    python3 -m venv /tmp/ssmvenv
    /tmp/ssmvenv/bin/pip install numpy==2.4.6 scipy==1.17.1
    /tmp/ssmvenv/bin/python scripts/goldens/ssm_goldens.py
"""

import json
import pathlib

import numpy as np
from scipy.optimize import brentq, minimize

OUT = pathlib.Path(__file__).resolve().parents[2] / "daemon" / "tests" / "data" / "ssm_cases.json"

CONFIG = {
    "human_speed_bound_m_s": 1.6,
    "measured_velocity_sigma_max_m_s": 0.3,
    "sigma_factor": 2.0,
    "intrusion_distance_m": 0.01,
    "sensing_uncertainty_m": 0.01,
    "robot_uncertainty_m": 0.01,
    "robot_radius_m": 0.04,
    "drive_latency_s": 0.004,
    "ik_period_s": 0.004,
}


def nearest_on_cylinder(p, base, r, h):
    """Nearest point of the solid cylinder to p (p outside), numerically."""
    def dist2(x):
        rho, phi, z = x
        q = np.array([base[0] + rho * np.cos(phi), base[1] + rho * np.sin(phi), base[2] + z])
        return float(np.sum((q - p) ** 2))

    phi0 = np.arctan2(p[1] - base[1], p[0] - base[0])
    best = None
    for start in ([r * 0.5, phi0, h * 0.5], [r, phi0, h], [r, phi0, 0.0], [0.0, phi0, h]):
        res = minimize(dist2, start, method="L-BFGS-B",
                       bounds=[(0.0, r), (phi0 - np.pi, phi0 + np.pi), (0.0, h)],
                       options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 2000})
        if best is None or res.fun < best.fun:
            best = res
    rho, phi, z = best.x
    return np.array([base[0] + rho * np.cos(phi), base[1] + rho * np.sin(phi), base[2] + z])


def obstacle_terms(p, v, obstacle, age_s, c):
    base = np.array(obstacle["base_p_m"])
    q = nearest_on_cylinder(p, base, obstacle["radius_m"], obstacle["height_m"])
    d = np.linalg.norm(p - q)
    n = (p - q) / d
    separation = d - c["robot_radius_m"]
    speed = float(np.linalg.norm(obstacle["base_v_m_s"]))
    if obstacle["velocity_sigma_m_s"] <= c["measured_velocity_sigma_max_m_s"]:
        v_h = speed + c["sigma_factor"] * obstacle["velocity_sigma_m_s"]
    else:
        v_h = max(c["human_speed_bound_m_s"], speed)
    human = v_h * float(np.hypot(n[0], n[1]))
    approach = max(0.0, -float(np.dot(v, n)))
    reaction = age_s + c["ik_period_s"] + c["drive_latency_s"]
    margin = (c["intrusion_distance_m"] + c["sensing_uncertainty_m"]
              + c["sigma_factor"] * obstacle["position_sigma_m"] + c["robot_uncertainty_m"])
    return separation, human, approach, reaction, margin


def s_p(s, human, approach, reaction, t_s1, margin):
    t_s = s * t_s1
    return human * (reaction + t_s) + s * approach * reaction + s * approach * t_s / 2.0 + margin


def scale_for(separation, human, approach, reaction, t_s1, margin):
    f = lambda s: s_p(s, human, approach, reaction, t_s1, margin) - separation
    if f(0.0) > 0.0:
        return 0.0
    if f(1.0) <= 0.0:
        return 1.0
    return brentq(f, 0.0, 1.0, xtol=1e-15, rtol=1e-15, maxiter=500)


def main():
    rng = np.random.default_rng(15066)
    cases = []
    for i in range(60):
        p = np.array([rng.uniform(0.2, 0.6), rng.uniform(-0.4, 0.4), rng.uniform(0.05, 0.6)])
        v = rng.normal(0.0, 0.4, 3)
        t_s1 = rng.uniform(0.0, 0.3)
        obstacles = []
        for j in range(int(rng.integers(1, 4))):
            r = rng.uniform(0.03, 0.08)
            h = rng.uniform(0.1, 0.5)
            # Outside the cylinder grown by the flange radius, 0-50 cm away.
            ang = rng.uniform(-np.pi, np.pi)
            reach = r + CONFIG["robot_radius_m"] + rng.uniform(0.005, 0.5)
            base = [p[0] + reach * np.cos(ang), p[1] + reach * np.sin(ang), 0.0]
            measured = rng.uniform() < 0.7
            obstacles.append({
                "base_p_m": base,
                "base_v_m_s": [float(x) for x in list(rng.normal(0.0, 0.6, 2)) + [0.0]],
                "position_sigma_m": float(rng.uniform(0.0, 0.01)),
                "velocity_sigma_m_s": float(rng.uniform(0.01, 0.25) if measured else rng.uniform(0.35, 1.0)),
                "radius_m": float(r),
                "height_m": float(h),
                "age_s": float(rng.uniform(0.0, 0.08)),
            })
        best = None
        for o in obstacles:
            sep, human, approach, reaction, margin = obstacle_terms(p, v, o, o["age_s"], CONFIG)
            s = scale_for(sep, human, approach, reaction, t_s1, margin)
            at_rest = s_p(0.0, human, approach, reaction, 0.0, margin)
            key = (s, sep - at_rest)
            if best is None or key < best[0]:
                best = (key, s, sep, s_p(s, human, approach, reaction, t_s1, margin))
        _, s, sep, sp = best
        cases.append({
            "p_m": p.tolist(),
            "v_m_s": v.tolist(),
            "stop_time_s": t_s1,
            "obstacles": obstacles,
            "scale": s,
            "separation_m": sep,
            "protective_distance_m": sp,
        })
    OUT.write_text(json.dumps({"config": CONFIG, "cases": cases}, indent=1))
    stops = sum(1 for c in cases if c["scale"] == 0.0)
    scaled = sum(1 for c in cases if 0.0 < c["scale"] < 1.0)
    print(f"wrote {OUT}: {len(cases)} cases, {stops} stops, {scaled} scaled")


if __name__ == "__main__":
    main()
