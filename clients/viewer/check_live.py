#!/usr/bin/env python3
"""Independent check of `apprentice-view` with the `websockets` PyPI
package, written from the Foxglove WebSocket protocol spec
(https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md), not from
the server's code.

It connects (subprotocol `foxglove.sdk.v1`), reads `serverInfo` and
`advertise`, subscribes to the measured joints, `/tf` and the status
fields, fetches the URDF asset, and for `--seconds` decodes every binary
`messageData` frame (opcode 1: u32 subscription id, u64 log time, JSON).
It checks:

- the joint channel is `foxglove.JointStates`, JSON over `jsonschema`;
- joint states arrive at the servo's rate (`--rate-hz`, within 30 %),
  with timestamps that never go back, log times on today's wall clock,
  and positions equal to `--expect-q` (the servo's `--q0`; the daemon
  holds it) within 1e-3 rad;
- every `/tf` transform of a joint equals the transform this script
  computes from the served URDF (joint origin `xyz`/`rpy`, then the
  rotation about `axis` by the joint's decoded position) within 1e-9;
- the status fields parse and carry the daemon's mode.

    python3 -m venv .venv && .venv/bin/pip install -r clients/viewer/requirements.txt
    .venv/bin/python clients/viewer/check_live.py ws://127.0.0.1:8765 --expect-q 0,...

Prints one JSON line with the figures last. Exit code 0 when every check
passed, 1 otherwise.
"""

import argparse
import asyncio
import json
import math
import struct
import sys
import time
import xml.etree.ElementTree as ET

import websockets

SUBPROTOCOLS = ["foxglove.sdk.v1"]
JOINTS_TOPIC = "/apprentice/joint_state/joints"
TF_TOPIC = "/tf"
STATUS_TOPIC = "/apprentice/status/fields"
OP_MESSAGE_DATA = 1
OP_FETCH_ASSET_RESPONSE = 4


# --- rotations as quaternions (x, y, z, w) --------------------------------


def q_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def q_axis_angle(axis, angle):
    n = math.sqrt(sum(c * c for c in axis))
    s = math.sin(angle / 2) / n
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


def q_rpy(r, p, y):
    # URDF: fixed-axis roll about x, then pitch about y, then yaw about z.
    return q_mul(q_axis_angle((0, 0, 1), y), q_mul(q_axis_angle((0, 1, 0), p), q_axis_angle((1, 0, 0), r)))


def q_close(a, b, tol):
    # q and -q are the same rotation.
    d1 = max(abs(x - y) for x, y in zip(a, b))
    d2 = max(abs(x + y) for x, y in zip(a, b))
    return min(d1, d2) <= tol


def urdf_joints(text):
    """child link -> (parent, xyz, rpy quaternion, axis, type, joint name)."""
    root = ET.fromstring(text)
    out = {}
    for j in root.iter("joint"):
        origin = j.find("origin")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        axis_el = j.find("axis")
        axis = [float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()]
        out[j.find("child").get("link")] = (
            j.find("parent").get("link"),
            xyz,
            q_rpy(*rpy),
            axis,
            j.get("type"),
            j.get("name"),
        )
    return out


# --- the protocol ----------------------------------------------------------


async def run(args):
    failures = []

    def check(ok, what):
        if not ok:
            failures.append(what)
        return ok

    async with websockets.connect(args.url, subprotocols=SUBPROTOCOLS, max_size=1 << 26) as ws:
        check(ws.subprotocol in SUBPROTOCOLS, f"subprotocol {ws.subprotocol!r}")
        server_info, channels = None, {}
        deadline = time.monotonic() + 5
        # serverInfo first, then advertise (the spec's order); collect until
        # the three channels are known.
        while time.monotonic() < deadline and not {JOINTS_TOPIC, TF_TOPIC, STATUS_TOPIC} <= channels.keys():
            msg = await asyncio.wait_for(ws.recv(), timeout=5)
            if isinstance(msg, bytes):
                continue
            m = json.loads(msg)
            if m.get("op") == "serverInfo":
                server_info = m
            elif m.get("op") == "advertise":
                for c in m["channels"]:
                    channels[c["topic"]] = c
        if not check(server_info is not None, "no serverInfo"):
            return failures, {}
        for topic in (JOINTS_TOPIC, TF_TOPIC, STATUS_TOPIC):
            if not check(topic in channels, f"{topic} not advertised ({sorted(channels)})"):
                return failures, {}
        jc = channels[JOINTS_TOPIC]
        check(jc["schemaName"] == "foxglove.JointStates", f"joints schema {jc['schemaName']}")
        check(jc["encoding"] == "json", f"joints encoding {jc['encoding']}")
        check(jc.get("schemaEncoding") == "jsonschema", f"joints schema encoding {jc.get('schemaEncoding')}")
        check(json.loads(jc["schema"]).get("type") == "object", "joints schema is not a JSON schema")
        check(channels[TF_TOPIC]["schemaName"] == "foxglove.FrameTransforms", "tf schema")
        check("assets" in server_info.get("capabilities", []), f"no assets capability: {server_info}")

        urdf_uri = server_info.get("metadata", {}).get("urdf")
        await ws.send(json.dumps({"op": "fetchAsset", "uri": urdf_uri, "requestId": 7}))
        subs = {1: JOINTS_TOPIC, 2: TF_TOPIC, 3: STATUS_TOPIC}
        await ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()],
                }
            )
        )
        joints, tfs, statuses, urdf = [], [], [], None
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if not isinstance(msg, bytes):
                continue
            op = msg[0]
            if op == OP_MESSAGE_DATA:
                sub, log_time = struct.unpack_from("<IQ", msg, 1)
                payload = json.loads(msg[13:])
                topic = subs.get(sub)
                if topic == JOINTS_TOPIC:
                    joints.append((log_time, payload))
                elif topic == TF_TOPIC:
                    tfs.append(payload)
                elif topic == STATUS_TOPIC:
                    statuses.append(payload)
            elif op == OP_FETCH_ASSET_RESPONSE:
                request_id, status, err_len = struct.unpack_from("<IBI", msg, 1)
                check(request_id == 7, f"asset request id {request_id}")
                if check(status == 0, f"asset {urdf_uri}: {msg[10:10 + err_len]!r}"):
                    urdf = msg[10 + err_len :].decode()

    figures = {"joint_messages": len(joints), "tf_messages": len(tfs), "status_messages": len(statuses)}
    if not check(len(joints) >= 10, f"{len(joints)} joint states in {args.seconds} s"):
        return failures, figures
    stamps = [p["timestamp"]["sec"] * 1e9 + p["timestamp"]["nsec"] for _, p in joints]
    check(all(b > a for a, b in zip(stamps, stamps[1:])), "joint timestamps go back or repeat")
    rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
    figures["joint_rate_hz"] = round(rate, 1)
    check(abs(rate - args.rate_hz) <= 0.3 * args.rate_hz, f"joint states at {rate:.1f} Hz, not {args.rate_hz}")
    gaps = [(b - a) * 1e-6 for a, b in zip(stamps, stamps[1:])]
    figures["joint_max_gap_ms"] = round(max(gaps), 2)
    now_ns = time.time_ns()
    log_age_s = (now_ns - joints[-1][0]) * 1e-9
    figures["last_log_time_age_s"] = round(log_age_s, 3)
    check(-1 <= log_age_s <= args.seconds + 5, f"log time {joints[-1][0]} is not on the wall clock")
    names = [j["name"] for j in joints[-1][1]["joints"]]
    q = [j["position"] for j in joints[-1][1]["joints"]]
    if args.expect_q:
        want = [float(v) for v in args.expect_q.split(",")]
        check(len(q) == len(want), f"{len(q)} joints, expected {len(want)}")
        err = max(abs(a - b) for a, b in zip(q, want))
        figures["q_error_rad"] = err
        check(err <= 1e-3, f"positions {q} are not {want} (max error {err})")

    if check(urdf is not None, "the URDF asset was not served") and check(tfs, "no /tf"):
        by_child = urdf_joints(urdf)
        worst = 0.0
        checked = 0
        # The last /tf messages against the joint states of the same stamp.
        q_at = {s: [j["position"] for j in p["joints"]] for s, (_, p) in zip(stamps, joints)}
        for tf in tfs[-20:]:
            for t in tf["transforms"]:
                stamp = t["timestamp"]["sec"] * 1e9 + t["timestamp"]["nsec"]
                child = t["child_frame_id"]
                # The joints' transforms (the camera's and a merged flange
                # offset are not URDF joints).
                if child not in by_child or stamp not in q_at:
                    continue
                parent, xyz, rot, axis, kind, name = by_child[child]
                if kind not in ("revolute", "continuous"):
                    continue
                check(t["parent_frame_id"] == parent, f"/tf {child}: parent {t['parent_frame_id']}, URDF {parent}")
                qj = dict(zip(names, q_at[stamp]))[name]
                want_rot = q_mul(rot, q_axis_angle(axis, qj))
                got_t = [t["translation"][k] for k in "xyz"]
                got_r = tuple(t["rotation"][k] for k in "xyzw")
                worst = max(worst, max(abs(a - b) for a, b in zip(got_t, xyz)))
                if not q_close(got_r, want_rot, 1e-9):
                    failures.append(f"/tf {child}: rotation {got_r}, URDF and q give {want_rot}")
                checked += 1
        figures["tf_transforms_checked"] = checked
        check(checked > 0, "no /tf transform matched a joint state's stamp")
        check(worst <= 1e-9, f"/tf translation off the URDF by {worst}")

    if check(statuses, "no status fields"):
        check("mode" in statuses[-1], f"status fields without mode: {sorted(statuses[-1])[:10]}")
    return failures, figures


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("url")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--rate-hz", type=float, default=250.0)
    ap.add_argument("--expect-q", help="comma-separated joint positions the arm holds, rad")
    args = ap.parse_args()
    failures, figures = asyncio.run(run(args))
    for f in failures:
        print(f"FAIL: {f}")
    figures["failures"] = len(failures)
    print(json.dumps(figures))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
