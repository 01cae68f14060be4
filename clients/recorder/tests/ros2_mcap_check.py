#!/usr/bin/env python3
"""Independent check of an `apprentice-recorder --format ros2` file with the
rosbags PyPI package (not the Rust code that wrote it): the file opens as a
rosbag2 and every message deserialises as the ROS 2 type its channel names.

    pip install rosbags==0.11.9
    python3 clients/recorder/tests/ros2_mcap_check.py run.mcap [--expect EXPECT.json] [--json]

What it checks:

- rosbags.rosbag2.Reader opens the bare .mcap (rosbags, like `ros2 bag`,
  reads a single MCAP file without metadata.yaml; it insists on the header
  profile `ros2`); every connection is `cdr` with a `ros2msg` definition and
  offered QoS profiles that parse;
- rosbags.highlevel.AnyReader builds its typestore from the definitions
  embedded in the file; each type and every type it uses has the same fields
  (names, types, constants) as rosbags' ROS 2 Humble typestore, and the
  same RIHS01 hash;
- every message deserialises with the embedded definitions and with the
  Humble typestore, and the Humble typestore serialises it back to the very
  same bytes (so the CDR alignment and padding are exactly ROS 2's);
- the message log times do not decrease;
- with --expect: the JSON file's expectations hold (written by the Rust test
  clients/recorder/tests/ros2.rs):

      {"topics": {"/joint_states": {"type": "sensor_msgs/msg/JointState", "count": 40}, ...},
       "exact_topics": true,                # no other topic in the file
       "messages": [{"topic": "/joint_states", "index": 0,
                     "fields": {"name": [...], "header.stamp.sec": 12, "position": [...]}}],
       "stamps": {"/joint_states": [[sec, nanosec], ...]}}   # every header stamp, in order

  A field path is dotted attribute names with [i] indices
  (`transforms[0].header.frame_id`); floats compare exactly.

Prints the message count per topic (--json: one JSON object). Exit code 0
when every check passed and at least one message was read, 1 when a check
failed, 2 when rosbags is missing or the arguments are bad.
"""

import argparse
import json
import re
import sys
from pathlib import Path

try:
    import numpy as np
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.store import Nodetype
except ImportError as e:  # pragma: no cover
    print(f"ros2_mcap_check: {e}; pip install rosbags==0.11.9", file=sys.stderr)
    sys.exit(2)

REFERENCE_STORE = Stores.ROS2_HUMBLE


def plain(v):
    """A comparable Python value of a message field."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, "__dataclass_fields__"):
        return {k: plain(getattr(v, k)) for k in v.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(v, np.generic):
        return v.item()
    return v


def resolve(msg, path):
    cur = msg
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", path):
        if part.startswith("["):
            cur = cur[int(part[1:-1])]
        else:
            cur = getattr(cur, part)
    return plain(cur)


def used_types(store, typename, seen=None):
    """The type and every message type its fields use."""
    seen = set() if seen is None else seen
    if typename in seen:
        return seen
    seen.add(typename)
    _, fields = store.fielddefs[typename]
    for _, (kind, rest) in fields:
        # NAME: rest is the type; ARRAY / SEQUENCE: ((kind, type), n).
        if kind == Nodetype.NAME:
            used_types(store, rest, seen)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) and rest[0][0] == Nodetype.NAME:
            used_types(store, rest[0][1], seen)
    return seen


def check(path, expect):
    errors = []
    counts = {}
    types = {}
    ref = get_typestore(REFERENCE_STORE)

    with Reader(path) as reader:
        for c in reader.connections:
            types[c.topic] = c.msgtype
            if c.ext.serialization_format != "cdr":
                errors.append(f"{c.topic}: serialization {c.ext.serialization_format!r}, not cdr")
            if c.msgdef.format != MessageDefinitionFormat.MSG:
                errors.append(f"{c.topic}: definition format {c.msgdef.format}, not ros2msg")
            if not c.ext.offered_qos_profiles:
                errors.append(f"{c.topic}: no offered_qos_profiles")
            for q in c.ext.offered_qos_profiles:
                if q.reliability.name != "RELIABLE" or q.durability.name != "VOLATILE":
                    errors.append(f"{c.topic}: QoS {q}")
        rosbag2_count = reader.message_count

    with AnyReader([path]) as reader:
        embedded = reader.typestore
        for topic, typename in sorted(types.items()):
            if typename not in ref.fielddefs:
                errors.append(f"{topic}: {typename} is not a ROS 2 Humble type")
                continue
            for t in sorted(used_types(embedded, typename)):
                if embedded.fielddefs.get(t) != ref.fielddefs.get(t):
                    errors.append(
                        f"{topic}: the file's definition of {t} differs from ROS 2's: "
                        f"{embedded.fielddefs.get(t)} != {ref.fielddefs.get(t)}"
                    )
            if embedded.hash_rihs01(typename) != ref.hash_rihs01(typename):
                errors.append(f"{topic}: the RIHS01 hash of {typename} differs")
        by_topic = {}
        last_time = None
        for conn, timestamp, raw in reader.messages():
            if last_time is not None and timestamp < last_time:
                errors.append(f"{conn.topic}: log time {timestamp} before {last_time}")
            last_time = timestamp
            try:
                msg = reader.deserialize(raw, conn.msgtype)
                again = ref.deserialize_cdr(raw, conn.msgtype)
                back = bytes(ref.serialize_cdr(again, conn.msgtype))
            except Exception as e:  # noqa: BLE001 - report every failure
                errors.append(f"{conn.topic}: message {counts.get(conn.topic, 0)}: {e!r}")
                continue
            if back != bytes(raw):
                errors.append(
                    f"{conn.topic}: message {counts.get(conn.topic, 0)}: rosbags writes "
                    f"{back.hex()} for the recorded {bytes(raw).hex()}"
                )
            if plain(msg) != plain(again):
                errors.append(f"{conn.topic}: the embedded and the Humble definitions decode differently")
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            by_topic.setdefault(conn.topic, []).append(msg)

    if sum(counts.values()) != rosbag2_count:
        errors.append(f"the summary counts {rosbag2_count} messages, {sum(counts.values())} were read")

    if expect:
        for topic, want in expect.get("topics", {}).items():
            if types.get(topic) != want["type"]:
                errors.append(f"{topic}: type {types.get(topic)!r}, expected {want['type']!r}")
            if "count" in want and counts.get(topic, 0) != want["count"]:
                errors.append(f"{topic}: {counts.get(topic, 0)} messages, expected {want['count']}")
        if expect.get("exact_topics"):
            extra = sorted(set(types) - set(expect.get("topics", {})))
            if extra:
                errors.append(f"unexpected topics {extra}")
        for m in expect.get("messages", []):
            msgs = by_topic.get(m["topic"], [])
            if m["index"] >= len(msgs):
                errors.append(f"{m['topic']}: no message {m['index']}")
                continue
            for field, value in m["fields"].items():
                try:
                    got = resolve(msgs[m["index"]], field)
                except (AttributeError, IndexError, TypeError) as e:
                    errors.append(f"{m['topic']}[{m['index']}].{field}: {e!r}")
                    continue
                if got != value:
                    errors.append(f"{m['topic']}[{m['index']}].{field}: {got!r}, expected {value!r}")
        for topic, stamps in expect.get("stamps", {}).items():
            got = [[x.header.stamp.sec, x.header.stamp.nanosec] for x in by_topic.get(topic, [])]
            if got != stamps:
                first = next((i for i, (a, b) in enumerate(zip(got, stamps)) if a != b), min(len(got), len(stamps)))
                errors.append(
                    f"{topic}: header stamps differ from message {first} on "
                    f"({len(got)} read, {len(stamps)} expected)"
                )

    if not counts:
        errors.append("no message was read")
    return counts, types, errors


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", type=Path)
    ap.add_argument("--expect", type=Path, help="JSON file of expectations")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    expect = json.loads(a.expect.read_text()) if a.expect else None
    try:
        counts, types, errors = check(a.file, expect)
    except Exception as e:  # noqa: BLE001 - a file rosbags cannot open fails the check
        counts, types, errors = {}, {}, [f"rosbags cannot read {a.file}: {e!r}"]
    from importlib.metadata import version

    result = {
        "file": str(a.file),
        "rosbags": version("rosbags"),
        "ok": not errors,
        "topics": {t: {"type": types.get(t), "count": counts.get(t, 0)} for t in sorted(types)},
        "errors": errors,
    }
    if a.json:
        print(json.dumps(result))
    else:
        for t, v in result["topics"].items():
            print(f"{t:<32} {v['type']:<40} {v['count']:>7}")
        for e in errors:
            print(f"FAIL: {e}")
        print("ok" if not errors else f"{len(errors)} check(s) failed")
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())
