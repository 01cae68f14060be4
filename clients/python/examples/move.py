#!/usr/bin/env python3
"""Move the flange to a point (base frame, m) and back, waiting for each arrival.

    pip install ./clients/python
    python clients/python/examples/move.py [--bus-prefix P] X Y Z
"""

import argparse
import sys

import numpy as np

import apprentice


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bus-prefix", default=None)
    p.add_argument("xyz", type=float, nargs=3)
    args = p.parse_args()
    try:
        arm = apprentice.Client(args.bus_prefix)
        start = arm.status().position_m
        for target in (np.array(args.xyz), start):
            st = arm.move(target, timeout_s=30.0)
            error_mm = float(np.linalg.norm(st.position_m - target)) * 1e3
            print(f"arrived at {np.round(st.position_m, 4).tolist()} m ({error_mm:.2f} mm from the target)")
    except apprentice.NoDaemon as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (apprentice.Refused, apprentice.MotionFailed, TimeoutError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
