#!/usr/bin/env python3
"""Writes tests/data/ros2_cdr_golden.json: ROS 2 messages and their CDR bytes
as rosbags' serialiser writes them, the reference of the recorder's own CDR
encoder (src/ros2/cdr.rs, test `encoder_matches_rosbags_golden_bytes`), and
the RIHS01 type hashes of the recorded types (src/ros2/mod.rs, `type_hash`).

    pip install rosbags==0.11.9
    python3 clients/recorder/tests/ros2_cdr_golden.py   # rewrites the file

The messages are spelled as JSON objects with the ROS 2 field names; every
float is a binary fraction, so JSON carries it exactly. The cases cover the
alignment rules: strings of every length modulo 4 before 8-byte fields,
empty sequences (also an empty float64[] last), nested sequences of
messages, a multi-byte UTF-8 string and a negative time.
"""

import json
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Nodetype

STORE = Stores.ROS2_HUMBLE
OUT = Path(__file__).resolve().parent / "data" / "ros2_cdr_golden.json"


def t(sec, nanosec):
    return {"sec": sec, "nanosec": nanosec}


def hdr(sec, nanosec, frame):
    return {"stamp": t(sec, nanosec), "frame_id": frame}


def tf(sec, parent, child, p, q):
    return {
        "header": hdr(sec, 250000000, parent),
        "child_frame_id": child,
        "transform": {"translation": p, "rotation": q},
    }


CASES = [
    ("joint_state_panda", "sensor_msgs/msg/JointState", {
        "header": hdr(12, 345678901, ""),
        "name": [f"panda_joint{i}" for i in range(1, 8)],
        "position": [0.0, -0.78515625, 0.0, -2.35546875, 0.0, 1.5703125, 0.78515625],
        "velocity": [0.0, 0.015625, 0.03125, 0.046875, 0.0625, 0.078125, 0.09375],
        "effort": [-0.0, -0.5, -1.0, -1.5, -2.0, -2.5, -3.0],
    }),
    ("joint_command_without_effort", "sensor_msgs/msg/JointState", {
        "header": hdr(7, 1, "a"),
        "name": ["j1", "joint_22"],
        "position": [0.25, -0.125],
        "velocity": [1.5, 2.0],
        "effort": [],
    }),
    ("joint_state_empty", "sensor_msgs/msg/JointState", {
        "header": hdr(0, 0, "abc"),
        "name": [],
        "position": [],
        "velocity": [],
        "effort": [],
    }),
    ("joint_state_utf8_negative_time", "sensor_msgs/msg/JointState", {
        "header": hdr(-3, 999999999, "b\u00e4se"),
        "name": ["gelenk_\u00e4"],
        "position": [0.5],
        "velocity": [],
        "effort": [4.0],
    }),
    ("tf_two_links", "tf2_msgs/msg/TFMessage", {
        "transforms": [
            tf(5, "panda_link0", "panda_link1", [0.0, 0.0, 0.3330078125], [0.0, 0.0, 0.5, 0.75]),
            tf(5, "panda_link1", "panda_link22", [0.5, -0.25, 0.0], [0.5, 0.5, 0.5, 0.5]),
        ],
    }),
    ("tf_empty", "tf2_msgs/msg/TFMessage", {"transforms": []}),
    ("pose_stamped", "geometry_msgs/msg/PoseStamped", {
        "header": hdr(100, 20000000, "panda_link0"),
        "pose": {"position": [0.40625, 0.0625, 0.3125], "orientation": [1.0, 0.0, 0.0, 0.0]},
    }),
    ("diagnostic_array", "diagnostic_msgs/msg/DiagnosticArray", {
        "header": hdr(42, 7, ""),
        "status": [
            {
                "level": 1,
                "name": "apprentice_daemon",
                "message": "mode hold; separation_stop",
                "hardware_id": "panda",
                "values": [
                    {"key": "stamp_ns", "value": "42000000007"},
                    {"key": "q_measured_rad", "value": "[0.0,0.5]"},
                    {"key": "e", "value": ""},
                ],
            },
            {"level": 3, "name": "x", "message": "", "hardware_id": "", "values": []},
        ],
    }),
    ("diagnostic_array_empty", "diagnostic_msgs/msg/DiagnosticArray", {
        "header": hdr(1, 2, "frame"),
        "status": [],
    }),
]

# How the JSON spells the geometry types (arrays, for brevity).
XYZ = ("x", "y", "z")
XYZW = ("x", "y", "z", "w")


def build(ts, typename, value):
    """A rosbags message object of `typename` from its JSON spelling."""
    cls = ts.types[typename]
    _, fields = ts.fielddefs[typename]
    if isinstance(value, list):
        names = XYZW if len(value) == 4 else XYZ
        value = dict(zip(names, value))
    args = {}
    for name, desc in fields:
        v = value[name]
        kind, rest = desc
        if kind == Nodetype.NAME:
            args[name] = build(ts, rest, v)
        elif kind == Nodetype.SEQUENCE:
            (elem_kind, elem), _ = rest
            if elem_kind == Nodetype.NAME:
                args[name] = [build(ts, elem, x) for x in v]
            elif elem[0] == "string":
                args[name] = list(v)
            else:
                args[name] = np.array(v, dtype=np.dtype(elem[0]))
        else:
            args[name] = v
    return cls(**args)


def main():
    ts = get_typestore(STORE)
    cases = []
    for name, typename, message in CASES:
        raw = bytes(ts.serialize_cdr(build(ts, typename, message), typename))
        cases.append({"name": name, "type": typename, "message": message, "cdr_hex": raw.hex()})
    types = sorted({c[1] for c in CASES})
    golden = {
        "generator": f"clients/recorder/tests/ros2_cdr_golden.py with rosbags {version('rosbags')}, typestore {STORE.name}",
        "cases": cases,
        "type_hashes": {ty: ts.hash_rihs01(ty) for ty in types},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(golden, indent=1, ensure_ascii=False) + "\n")
    print(f"wrote {len(cases)} cases to {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
