#!/usr/bin/env python3
"""Self-test of the Python client (no pytest; exit code 0 = pass).

    python test_client.py                 # layouts vs docs/SCHEMAS.md (needs no iceoryx2)
    python test_client.py --live PREFIX   # also read one status and one joint state
                                          # from a daemon + servo running on PREFIX

The offline part parses the layout, enum, value, flag and service tables of
docs/SCHEMAS.md (the same tables shm_schemas/tests/layout_doc.rs checks
against the Rust structs) and compares every size, offset, alignment, type
name, enum value, value constant, flag bit and service name with the ctypes
mirrors in apprentice/schemas.py. Together the two tests pin
Rust == doc == Python.
"""

import argparse
import ctypes
import os
import re
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from apprentice import schemas as s  # noqa: E402

DEFAULT_DOC = os.path.join(HERE, "..", "..", "docs", "SCHEMAS.md")

CTYPE_OF_DOC = {"u64": ctypes.c_uint64, "u32": ctypes.c_uint32, "i32": ctypes.c_int32, "f64": ctypes.c_double}

ENUMS = {
    "JointCommandMode": s.JointCommandMode,
    "DaemonMode": s.DaemonMode,
    "MotionState": s.MotionState,
    "CommandKind": s.CommandKind,
    "ErrorCode": s.ErrorCode,
    "ClassDims": s.ClassDims,
    "ModelRejection": s.ModelRejection,
    "GraspResult": s.GraspResult,
    "TaskStage": s.TaskStage,
}
#: `### values module` tables (Rust constant modules) -> their Python IntEnum.
VALUES = {
    "grasp_phase": s.GraspPhase,
    "demo_status": s.DemoStatus,
    "traced_mode_request": s.TracedModeRequest,
    "traced_motion": s.TracedMotion,
}
#: Service name -> the payload classes its row in the services table names.
SERVICES = {
    s.JOINT_STATE: (s.JointState,),
    s.JOINT_STATE_EVENT: (),
    s.JOINT_COMMAND: (s.JointCommand,),
    s.JOINT_COMMAND_EVENT: (),
    s.TASK_SETPOINT: (s.TaskSetpoint,),
    s.OBSTACLE_TRACKS: (s.ObstacleTracks,),
    s.MPC_PLAN: (s.MpcPlan,),
    s.STATUS: (s.DaemonStatus,),
    s.COMMAND: (s.CommandRequest, s.CommandResponse),
    s.LIMITS: (s.DaemonLimits,),
    s.CAMERA_TOP: (),
    s.CAMERA_TOP_EVENT: (),
    s.WORLD_TRUTH: (s.WorldTruth,),
    s.TASK_MODEL: (s.TaskModel,),
    s.POSE_PATH: (s.PosePath,),
    s.GRASP_TRIAL: (s.GraspTrial,),
    s.GRASP_OUTCOME: (s.GraspOutcome,),
    s.DEMO_REQUEST: (s.DemoRequest,),
    s.GRASP_DEMONSTRATION: (s.GraspDemonstration,),
    s.TRACE_IK: (s.IkCycleTrace,),
    s.TRACE_TASK: (s.TaskCycleTrace,),
}
FLAGS = {
    "joint_state_flags": s.JointStateFlags,
    "target_flags": s.TargetFlags,
    "setpoint_flags": s.SetpointFlags,
    "safety_flags": s.SafetyFlags,
    "ik_flags": s.IkFlags,
    "world_flags": s.WorldFlags,
    "model_point_flags": s.ModelPointFlags,
    "trace_flags": s.TraceFlags,
    "plan_flags": s.PlanFlags,
}


def camel_to_upper_snake(name):
    """`OutsideWorkspace` -> `OUTSIDE_WORKSPACE`, `EStop` -> `ESTOP`, `FaultHold` -> `FAULT_HOLD`."""
    special = {"EStop": "ESTOP", "EStopLatched": "ESTOP_LATCHED"}
    if name in special:
        return special[name]
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).upper()


def cells(line):
    t = line.strip()
    if not (t.startswith("|") and t.endswith("|") and len(t) > 1):
        return None
    c = [x.strip().strip("`") for x in t[1:-1].split("|")]
    if all(x and set(x) <= set("-:") for x in c):
        return None
    return c


def parse_doc(path):
    layouts, enums, values, flags = {}, {}, {}, {}
    section = None
    heading = re.compile(r"^### (\w+) \((\d+) bytes, align (\d+)\)$")
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            line = line.rstrip("\n")
            if line.startswith("### "):
                m = heading.match(line)
                if line.startswith("### enum "):
                    section = ("enum", line[9:].strip())
                    enums[section[1]] = []
                elif line.startswith("### values "):
                    section = ("values", line[11:].strip())
                    values[section[1]] = []
                elif line.startswith("### flags "):
                    section = ("flags", line[10:].strip())
                    flags[section[1]] = []
                elif m:
                    section = ("layout", m.group(1))
                    layouts[m.group(1)] = {"size": int(m.group(2)), "align": int(m.group(3)), "rows": [], "type_name": None}
                else:
                    section = None
                continue
            if line.startswith("## "):
                section = None
                continue
            if section is None:
                continue
            kind, name = section
            if kind == "layout" and line.startswith("Type name: `"):
                layouts[name]["type_name"] = line.split("`")[1]
                continue
            c = cells(line)
            if c is None or c[0] in ("offset", "value", "bit"):
                continue
            if kind == "layout":
                layouts[name]["rows"].append((int(c[0]), int(c[1]), c[2], c[3], n))
            elif kind == "enum":
                enums[name].append((int(c[0]), c[1], n))
            elif kind == "values":
                values[name].append((int(c[0]), c[1], n))
            else:
                bit = re.fullmatch(r"1 << (\d+)", c[0])
                assert bit, f"line {n}: flag bit {c[0]!r} is not `1 << N`"
                flags[name].append((1 << int(bit.group(1)), c[1], n))
    return layouts, enums, values, flags


def service_rows(text):
    """Rows of the services table (section "## Services" only: other tables,
    such as the recordings', name services too): service name -> the type
    names in its third cell."""
    rows = {}
    section = None
    for line in text.splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
        if section != "Services":
            continue
        c = cells(line)
        if c and c[0].startswith("apprentice/") and len(c) > 2:
            rows[c[0]] = [n.strip().strip("`") for n in c[2].split(" / ")]
    return rows


def expected_ctype(doc_type):
    m = re.fullmatch(r"(\w+)\[(\d+)\]", doc_type)
    if m:
        element = CTYPE_OF_DOC.get(m.group(1)) or getattr(s, m.group(1))
        return element * int(m.group(2))
    if doc_type in CTYPE_OF_DOC:
        return CTYPE_OF_DOC[doc_type]
    return getattr(s, doc_type)


def same_ctype(a, b):
    if a is b:
        return True
    if issubclass(a, ctypes.Array) and issubclass(b, ctypes.Array):
        return a._length_ == b._length_ and same_ctype(a._type_, b._type_)
    return False


def check_offline(doc_path):
    problems = []
    layouts, enums, values, flags = parse_doc(doc_path)
    if not layouts:
        return [f"{doc_path}: no layout tables found (nothing to check is a failure)"]
    mirrored = {t.__name__ for t, _, _ in s.LAYOUTS}
    for name in sorted(set(layouts) | mirrored):
        if name not in layouts:
            problems.append(f"{name} is mirrored in Python but has no layout table in the doc")
            continue
        d = layouts[name]
        t = getattr(s, name, None)
        if t is None:
            problems.append(f"{name} is documented but has no ctypes mirror")
            continue
        if (ctypes.sizeof(t), ctypes.alignment(t)) != (d["size"], d["align"]):
            problems.append(
                f"{name}: doc {d['size']} bytes align {d['align']}, ctypes {ctypes.sizeof(t)} align {ctypes.alignment(t)}"
            )
        if t.type_name() != d["type_name"]:
            problems.append(f"{name}: doc type name {d['type_name']!r}, ctypes type_name() {t.type_name()!r}")
        fields = [f[0] for f in t._fields_]
        doc_fields = [r[3] for r in d["rows"]]
        if fields != doc_fields:
            problems.append(f"{name}: field order differs\n    doc:    {doc_fields}\n    ctypes: {fields}")
        for offset, size, doc_type, field, line in d["rows"]:
            desc = getattr(t, field, None)
            if desc is None:
                continue
            if (desc.offset, desc.size) != (offset, size):
                problems.append(
                    f"line {line}: {name}.{field} doc offset {offset} size {size}, ctypes offset {desc.offset} size {desc.size}"
                )
            ctype = dict(t._fields_)[field]
            if not same_ctype(ctype, expected_ctype(doc_type)):
                problems.append(f"line {line}: {name}.{field} doc type {doc_type}, ctypes {ctype.__name__}")
    for name, enum_type in ENUMS.items():
        rows = enums.get(name)
        if rows is None:
            problems.append(f"no `### enum {name}` table")
            continue
        doc_values = {v: camel_to_upper_snake(n) for v, n, _ in rows}
        py_values = {m.value: m.name for m in enum_type}
        if doc_values != py_values:
            problems.append(f"enum {name}: doc {doc_values} != python {py_values}")
    for name in set(enums) - set(ENUMS):
        problems.append(f"enum {name} is documented but not checked here (add it to ENUMS)")
    for name, value_type in VALUES.items():
        rows = values.get(name)
        if rows is None:
            problems.append(f"no `### values {name}` table")
            continue
        doc_values = {v: n for v, n, _ in rows}
        py_values = {m.value: m.name for m in value_type}
        if doc_values != py_values:
            problems.append(f"values {name}: doc {doc_values} != python {py_values}")
    for name in set(values) - set(VALUES):
        problems.append(f"values {name} is documented but not checked here (add it to VALUES)")
    for name, flag_type in FLAGS.items():
        rows = flags.get(name)
        if rows is None:
            problems.append(f"no `### flags {name}` table")
            continue
        doc_values = {n: v for v, n, _ in rows}
        py_values = {f.name: f.value for f in flag_type}
        if doc_values != py_values:
            problems.append(f"flags {name}: doc {doc_values} != python {py_values}")
    if s.MAX_JOINTS != 8:
        problems.append(f"MAX_JOINTS is {s.MAX_JOINTS}, the doc says 8")
    with open(doc_path, encoding="utf-8") as f:
        text = f.read()
    for name in (
        "MAX_MODEL_POINTS",
        "MAX_MODEL_CLASSES",
        "MAX_DMP_WEIGHTS_PER_DIM",
        "MAX_PATH_POSES",
        "MAX_DEMO_SAMPLES",
        "MAX_TRACED_MODE_REQUESTS",
    ):
        if f"{name} = {getattr(s, name)}" not in text:
            problems.append(f"{name} is {getattr(s, name)} in Python; the doc does not say `{name} = {getattr(s, name)}`")
    rows = service_rows(text)
    for service, payloads in SERVICES.items():
        if service not in rows:
            problems.append(f"service {service} is missing from the services table")
            continue
        for cls in payloads:
            if cls.type_name() not in rows[service]:
                problems.append(f"service {service}: the table names {rows[service]}, not {cls.type_name()!r}")
    for service in set(rows) - set(SERVICES):
        problems.append(f"service {service} is in the services table but has no Python constant here")
    print(
        f"offline: {len(layouts)} layouts, {len(enums)} enums, {len(values)} value sets, {len(flags)} flag sets,"
        f" {len(rows)} services checked against {doc_path}"
    )
    return problems


def check_live(prefix):
    from apprentice import client

    problems = []
    bus = client.Bus(prefix, node_name="apprentice-py-selftest")
    try:
        status = client.wait_for_sample(bus.subscriber(s.STATUS, s.DaemonStatus), "daemon status", 3.0)
        js = client.wait_for_sample(bus.subscriber(s.JOINT_STATE, s.JointState), "joint state", 3.0)
    except client.NoDaemon as err:
        return [f"live: {err}"]
    now = time.monotonic_ns()
    if not 1 <= status.joint_count <= s.MAX_JOINTS:
        problems.append(f"live: status joint_count {status.joint_count} out of 1..{s.MAX_JOINTS}")
    if status.mode not in s.DaemonMode._value2member_map_:
        problems.append(f"live: status mode {status.mode} is not a DaemonMode")
    if js.joint_count != status.joint_count:
        problems.append(f"live: joint state has {js.joint_count} joints, the status {status.joint_count}")
    for what, stamp in (("status", status.stamp_ns), ("joint state", js.stamp_ns)):
        # Same CLOCK_MONOTONIC: a stamp from the future or hours old means a clock or layout mix-up.
        if not now - 3_600_000_000_000 < stamp <= now:
            problems.append(f"live: {what} stamp_ns {stamp} is not a recent CLOCK_MONOTONIC time (now {now})")
    n = js.joint_count
    if any(v != 0.0 for v in js.q_rad[n:]):
        problems.append(f"live: unused joint slots are not zero: {list(js.q_rad)}")
    print(
        f"live: status seq {status.seq} mode {s.enum_name(s.DaemonMode, status.mode)} joints {status.joint_count}"
        f" ik {status.ik_rate_hz:.1f} Hz; joint state seq {js.seq} q_rad {[round(q, 4) for q in js.q_rad[:n]]}"
    )
    return problems


def main():
    p = argparse.ArgumentParser(description="Self-test of the Apprentice Python client")
    p.add_argument("--doc", default=DEFAULT_DOC, help="path of docs/SCHEMAS.md")
    p.add_argument("--live", metavar="PREFIX", help="also read from a daemon + servo on this bus prefix")
    args = p.parse_args()
    if not os.path.isfile(args.doc):
        print(f"FAIL: {args.doc} not found", file=sys.stderr)
        return 1
    problems = check_offline(args.doc)
    if args.live:
        problems += check_live(args.live)
    for prob in problems:
        print(f"FAIL: {prob}", file=sys.stderr)
    print("FAILED" if problems else "ok")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
