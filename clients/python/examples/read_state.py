#!/usr/bin/env python3
"""Read the arm's state: joint positions and the flange pose, as numpy arrays.

    pip install ./clients/python
    python clients/python/examples/read_state.py [--bus-prefix P] [--count N]
"""

import argparse
import sys

import numpy as np

import apprentice


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bus-prefix", default=None)
    p.add_argument("--count", type=int, default=3)
    args = p.parse_args()
    try:
        arm = apprentice.Client(args.bus_prefix)
        last = None
        for _ in range(args.count):
            js = arm.joint_state()
            if last is not None and js.seq <= last:
                continue
            last = js.seq
            assert isinstance(js.q_rad, np.ndarray)
            print(f"joint state {js.seq}: q_rad {np.round(js.q_rad, 4).tolist()}")
        st = arm.status()
        print(f"mode {st.mode}, flange at {np.round(st.position_m, 4).tolist()} m")
    except apprentice.NoDaemon as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
