#!/usr/bin/env python3
"""Record a demonstration: move the flange through waypoints (base frame, m)
while recording its path, and write it as a demonstration CSV that
`apprentice teach import` stores for learning.

    pip install ./clients/python
    python clients/python/examples/record_demo.py [--bus-prefix P] -o demo.csv \\
        0.45,0.1,0.4 0.45,-0.1,0.4
    apprentice teach import demo.csv --task reach

The path is the daemon's FK of the measured joints at its status rate
(`Client.record_flange`); `apprentice teach record` records the same at the
joint state's rate, from any mover (a person guiding the arm, a task).
"""

import argparse
import sys
import threading

import numpy as np

import apprentice


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bus-prefix", default=None)
    p.add_argument("-o", "--output", required=True, help="demonstration CSV to write")
    p.add_argument("waypoints", nargs="+", help="x,y,z in the base frame, m")
    args = p.parse_args()
    try:
        waypoints = [np.array([float(v) for v in w.split(",")]) for w in args.waypoints]
    except ValueError as err:
        print(f"error: a waypoint is x,y,z: {err}", file=sys.stderr)
        return 2
    if any(w.shape != (3,) for w in waypoints):
        print("error: a waypoint is x,y,z (three numbers)", file=sys.stderr)
        return 2
    try:
        arm = apprentice.Client(args.bus_prefix)
        recorder = apprentice.Client(args.bus_prefix, node_name="apprentice-py-recorder")
        start = arm.status().position_m
        done = threading.Event()
        path = []

        def record() -> None:
            while not done.is_set():
                path.append(recorder.record_flange(0.5))

        thread = threading.Thread(target=record)
        thread.start()
        try:
            for target in [*waypoints, start]:
                arm.move(target, timeout_s=30.0)
        finally:
            done.set()
            thread.join()
    except apprentice.NoDaemon as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (apprentice.Refused, apprentice.MotionFailed, TimeoutError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    # The chunks each start at 0: rebuild one time axis from their order.
    rows, t_end = [], 0.0
    for chunk in path:
        if len(chunk):
            chunk = chunk.copy()
            chunk[:, 0] += t_end
            t_end = chunk[-1, 0] + 0.1
            rows.append(chunk)
    samples = np.vstack(rows) if rows else np.zeros((0, 8))
    keep = np.concatenate([[True], np.diff(samples[:, 0]) > 0]) if len(samples) else []
    samples = samples[keep]
    if len(samples) < 2:
        print("error: fewer than 2 flange samples recorded", file=sys.stderr)
        return 1
    with open(args.output, "w", encoding="utf-8") as f:
        f.write("# recorded by clients/python/examples/record_demo.py (daemon status rate)\n")
        f.write("t_s,x_m,y_m,z_m,qx,qy,qz,qw\n")
        for r in samples:
            f.write(",".join(repr(float(v)) for v in r) + "\n")
    print(f"wrote {len(samples)} samples over {samples[-1, 0]:.2f} s to {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
