#!/usr/bin/env python3
"""Push a task model: a minimum-jerk nominal path through waypoints (base
frame, m) with one isotropic obstacle term per tracker class, handed to the
daemon; prints the id it adopted or its reason for refusing.

    pip install ./clients/python
    python clients/python/examples/push_model.py [--bus-prefix P] \\
        0.307,0,0.45 0.45,0.2,0.2 0.45,-0.25,0.2

The daemon's task loop runs the adopted model at the next RunTask command
(`CommandKind.RUN_TASK`). A learner publishes its models the same way
(docs/SCHEMAS.md, "Model hand-off").
"""

import argparse
import sys

import numpy as np

import apprentice


def minimum_jerk(a: np.ndarray, b: np.ndarray, speed_m_s: float, period_s: float) -> np.ndarray:
    """Points from a to b, one per period, at about `speed_m_s` on average."""
    distance = float(np.linalg.norm(b - a))
    n = max(2, int(np.ceil(distance / speed_m_s / period_s)) + 1)
    s = np.linspace(0.0, 1.0, n)
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return a + np.outer(blend, b - a)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bus-prefix", default=None)
    p.add_argument("--speed", type=float, default=0.15, help="mean speed along each segment, m/s")
    p.add_argument("--sigma", type=float, default=0.05, help="obstacle terms' sigma, m")
    p.add_argument("--weight", type=float, default=12.0, help="obstacle terms' weight")
    p.add_argument("--model-id", type=int, default=None, help="default: the next free id")
    p.add_argument("waypoints", nargs="+", help="x,y,z in the base frame, m (two or more)")
    args = p.parse_args()
    try:
        waypoints = [np.array([float(v) for v in w.split(",")]) for w in args.waypoints]
    except ValueError as err:
        print(f"error: a waypoint is x,y,z: {err}", file=sys.stderr)
        return 2
    if len(waypoints) < 2 or any(w.shape != (3,) for w in waypoints):
        print("error: two or more waypoints, each x,y,z", file=sys.stderr)
        return 2
    if not 0.01 <= args.speed <= 0.5:
        print(f"error: --speed {args.speed}: 0.01 to 0.5 m/s", file=sys.stderr)
        return 2
    try:
        arm = apprentice.Client(args.bus_prefix)
        limits = arm.limits()
        period_s = limits.task_period_ns * 1e-9
        segments = [
            minimum_jerk(a, b, args.speed, period_s) for a, b in zip(waypoints, waypoints[1:])
        ]
        points = np.vstack([segments[0]] + [s[1:] for s in segments[1:]])
        terms = [
            apprentice.ObstacleTerm.isotropic(args.sigma, args.weight)
            for _ in range(limits.tracker_class_count)
        ]
        model_id = arm.push_model(points, terms, model_id=args.model_id)
    except apprentice.NoDaemon as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except apprentice.ModelRefused as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except (ValueError, TimeoutError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"model {model_id} adopted: {len(points)} points ({len(points) * period_s:.2f} s), {len(terms)} obstacle terms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
