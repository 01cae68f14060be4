#!/usr/bin/env python3
"""Golden data of apprentice-link's ROS 2 peer, from rosbags (PyPI) alone.

Writes clients/link/src/ros2/golden.json, which the link's unit tests read:

* `type_hashes`: the RIHS01 type hash (REP 2011) of every ROS 2 type the
  link publishes, as rosbags' `Typestore.hash_rihs01` computes it from the
  ROS 2 Jazzy interface definitions (`Stores.ROS2_JAZZY`). The link keeps
  them as constants (src/ros2/mod.rs, `Ros2Type`); its test
  `type_hashes_match_rosbags_jazzy` compares the two. `std_msgs/msg/String`
  is there as a cross-check against rmw_zenoh's docs/design.md, whose
  examples spell its hash RIHS01_df668c74...1a18.
* `cdr_cases`: messages and their CDR bytes as rosbags' serialiser writes
  them (`serialize_cdr`), the reference of the link's CDR writer
  (src/ros2/cdr.rs, `the_writer_matches_rosbags_bytes`). Every float is a
  binary fraction, so JSON carries it exactly; the cases cover the
  alignment rules (strings of each length modulo 4 before float64 fields,
  empty sequences, sequences of messages, a UTF-8 string, a negative time).

    pip install rosbags==0.11.9
    python3 rt_tests/ros2_golden.py           # rewrites the file
    python3 rt_tests/ros2_golden.py --check   # exit 1 if it differs

Geometry vectors are spelled as arrays ([x, y, z], [x, y, z, w]).
"""

import argparse
import json
import sys
from importlib.metadata import version
from pathlib import Path

try:
    import numpy as np
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.store import Nodetype
except ImportError as e:  # pragma: no cover - depends on the host
    sys.stderr.write(f"ros2_golden: {e}: pip install rosbags==0.11.9\n")
    sys.exit(2)

STORE = Stores.ROS2_JAZZY
OUT = Path(__file__).resolve().parent.parent / "clients" / "link" / "src" / "ros2" / "golden.json"

# What the link publishes (src/ros2/mod.rs), and the cross-check type.
TYPES = [
    "sensor_msgs/msg/JointState",
    "tf2_msgs/msg/TFMessage",
    "diagnostic_msgs/msg/DiagnosticArray",
    "std_msgs/msg/String",
]


def stamp(sec, nanosec, frame):
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame}


def transform(sec, nanosec, parent, child, p, q):
    return {
        "header": stamp(sec, nanosec, parent),
        "child_frame_id": child,
        "transform": {"translation": p, "rotation": q},
    }


CASES = [
    ("joint_states_panda", "sensor_msgs/msg/JointState", {
        "header": stamp(1234, 500000000, ""),
        "name": [f"panda_joint{i}" for i in range(1, 8)],
        "position": [0.0, -0.78515625, 0.0, -2.35546875, 0.0, 1.5703125, 0.78515625],
        "velocity": [0.0, 0.0078125, -0.0078125, 0.0, 0.25, 0.0, -1.5],
        "effort": [0.5, -0.5, 1.0, -1.0, 2.0, -2.0, 0.0],
    }),
    ("joint_states_no_effort_odd_names", "sensor_msgs/msg/JointState", {
        "header": stamp(3, 7, "ab"),
        "name": ["j", "jo", "joi", "join"],
        "position": [0.125, 0.25, 0.375, 0.5],
        "velocity": [],
        "effort": [],
    }),
    ("joint_states_utf8_negative_time", "sensor_msgs/msg/JointState", {
        "header": stamp(-2, 999999999, "b\u00e4sis"),
        "name": ["gelenk_\u00e4"],
        "position": [-0.5],
        "velocity": [1.0],
        "effort": [],
    }),
    ("tf_flange", "tf2_msgs/msg/TFMessage", {
        "transforms": [
            transform(1234, 500000000, "panda_link0", "panda_link8",
                      [0.306640625, 0.0, 0.486328125], [1.0, 0.0, 0.0, 0.0]),
        ],
    }),
    ("tf_two_and_empty_frame", "tf2_msgs/msg/TFMessage", {
        "transforms": [
            transform(1, 2, "a", "bcd", [0.5, -0.25, 0.125], [0.0, 0.0, 0.5, 0.75]),
            transform(3, 4, "", "x", [0.0, 0.0, 0.0], [0.5, 0.5, 0.5, 0.5]),
        ],
    }),
    ("tf_empty", "tf2_msgs/msg/TFMessage", {"transforms": []}),
    ("status", "diagnostic_msgs/msg/DiagnosticArray", {
        "header": stamp(99, 1000, ""),
        "status": [
            {
                "level": 1,
                "name": "apprentice_daemon",
                "message": "mode hold; separation_stop",
                "hardware_id": "panda",
                "values": [
                    {"key": "mode_name", "value": "hold"},
                    {"key": "q_measured_rad", "value": "[0.0,-0.785]"},
                    {"key": "empty", "value": ""},
                ],
            },
            {"level": 3, "name": "b", "message": "", "hardware_id": "", "values": []},
        ],
    }),
    ("status_empty", "diagnostic_msgs/msg/DiagnosticArray", {
        "header": stamp(0, 0, "f"),
        "status": [],
    }),
]


def build(ts, typename, value):
    """A rosbags message of `typename` from its JSON spelling."""
    cls = ts.types[typename]
    _, fields = ts.fielddefs[typename]
    if isinstance(value, list):  # a geometry vector spelled as an array
        value = dict(zip(("x", "y", "z", "w"), value))
    args = {}
    for name, (kind, rest) in fields:
        v = value[name]
        if kind == Nodetype.NAME:
            args[name] = build(ts, rest, v)
        elif kind == Nodetype.SEQUENCE:
            (elem_kind, elem), _bound = rest
            if elem_kind == Nodetype.NAME:
                args[name] = [build(ts, elem, x) for x in v]
            elif elem[0] == "string":
                args[name] = list(v)
            else:
                args[name] = np.array(v, dtype=np.dtype(elem[0]))
        else:
            args[name] = v
    return cls(**args)


def golden() -> dict:
    ts = get_typestore(STORE)
    cases = []
    for name, typename, message in CASES:
        raw = bytes(ts.serialize_cdr(build(ts, typename, message), typename))
        # The bytes decode back to the same message (rosbags round trip).
        again = bytes(ts.serialize_cdr(ts.deserialize_cdr(raw, typename), typename))
        if again != raw:
            raise SystemExit(f"ros2_golden: {name}: rosbags does not round-trip its own bytes")
        cases.append({"name": name, "type": typename, "message": message, "cdr_hex": raw.hex()})
    return {
        "generator": f"rt_tests/ros2_golden.py with rosbags {version('rosbags')}, typestore {STORE.name}",
        "type_hashes": {ty: ts.hash_rihs01(ty) for ty in TYPES},
        "cdr_cases": cases,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true",
                   help=f"compare with {OUT.name} instead of writing it (exit 1 if it differs)")
    args = p.parse_args(argv)
    g = golden()
    if args.check:
        try:
            have = json.loads(OUT.read_text())
        except (OSError, ValueError) as e:
            sys.stderr.write(f"ros2_golden: {OUT}: {e}\n")
            return 1
        # The generator line names the rosbags version; the data must agree.
        diff = [k for k in ("type_hashes", "cdr_cases") if have.get(k) != g[k]]
        if diff:
            sys.stderr.write(f"ros2_golden: {OUT} differs from rosbags in {', '.join(diff)}\n")
            return 1
        print(json.dumps({"ok": True, "type_hashes": g["type_hashes"], "cases": len(g["cdr_cases"])}))
        return 0
    OUT.write_text(json.dumps(g, indent=1, ensure_ascii=False) + "\n")
    sys.stderr.write(f"ros2_golden: wrote {len(g['cdr_cases'])} cases and {len(TYPES)} hashes to {OUT}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
