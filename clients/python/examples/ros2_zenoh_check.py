#!/usr/bin/env python3
"""Check apprentice-link's ROS 2 topics as a ROS 2 host running rmw_zenoh would see them, without ROS 2.

An independent check of the link's `[ros2]` peer: it uses only
`eclipse-zenoh` (PyPI, 1.10.2, the link's zenoh release) and `rosbags`
(PyPI: the ROS 2 Jazzy message definitions, RIHS01 type hashes and a CDR
codec), and builds what it expects from rmw_zenoh_cpp's docs/design.md
(jazzy 0.2.x = rolling), nothing from the link's code:

    pip install eclipse-zenoh==1.10.2 rosbags==0.11.9
    python3 clients/python/examples/ros2_zenoh_check.py --connect tcp/127.0.0.1:7447

It connects to the link's endpoint only (peer mode, listening nowhere,
multicast and gossip scouting off) and checks:

* the liveliness tokens (`session.liveliness().get("@ros2_lv/**")`): the
  node `@ros2_lv/<domain>/<session id>/<node id>/<node id>/NN/<enclave>/
  <namespace>/<node name>` and one publisher per topic
  `@ros2_lv/<domain>/<session id>/<node id>/<entity id>/MP/<enclave>/
  <namespace>/<node name>/<topic>/<type>/<type hash>/<qos>` (names with
  `/` mangled as `%`, the session id the link's Zenoh id, the type
  `pkg::msg::dds_::Type_`, the hash rosbags' RIHS01 of the type, the QoS
  in rmw_zenoh's compact form: reliable, volatile, keep last N);
* every sample under `<domain>/**`: its key `<domain>/<topic without the
  leading slash>/<type>/<type hash>`, its payload decoded by rosbags'
  `deserialize_cdr` and re-encoded by `serialize_cdr` to the same bytes,
  its fields (joint names, 7 positions, frame ids, one DiagnosticStatus),
  and its attachment (33 bytes, read with zenoh.ext's deserializer as
  (int64 sequence number, int64 source timestamp, uint8[16] gid):
  sequence numbers increasing, the timestamp near the wall clock, one gid
  per publisher; where the `xxhash` package is installed, the gid is
  XXH3-128 of the publisher's token as rmw_zenoh computes it).

Prints one JSON object (the summary); exit 0 when every check passed, 1
when one failed or too few samples came within --timeout, 2 on bad
arguments or a missing package.
"""

import argparse
import json
import math
import queue
import re
import sys
import time
from collections import Counter

try:
    import zenoh
    import zenoh.ext as zext
    from rosbags.typesys import Stores, get_typestore
except ImportError as e:  # pragma: no cover - depends on the host
    sys.stderr.write(
        f"ros2_zenoh_check: {e}: pip install eclipse-zenoh==1.10.2 rosbags==0.11.9\n"
    )
    sys.exit(2)

try:  # optional: the gid's hash
    import xxhash
except ImportError:  # pragma: no cover - depends on the host
    xxhash = None

ADMIN_SPACE = "@ros2_lv"
# rmw_zenoh's default QoS (qos.cpp): what an empty field in a token means.
DEFAULT_DEPTH = 42
RMW_RELIABILITY = {"1": "reliable", "2": "best_effort"}
RMW_DURABILITY = {"1": "transient_local", "2": "volatile"}
RMW_HISTORY = {"1": "keep_last", "2": "keep_all"}

# The link's topics (docs/MULTIHOST.md, "ROS 2 peers"): name as given
# (relative names resolve in the namespace), type, KEEP_LAST depth.
TOPICS = [
    ("joint_states", "sensor_msgs/msg/JointState", 10),
    ("/tf", "tf2_msgs/msg/TFMessage", 100),
    ("apprentice/status", "diagnostic_msgs/msg/DiagnosticArray", 10),
]
STATUS_NAME = "apprentice_daemon"

_HASH = re.compile(r"^RIHS01_[0-9a-f]{64}$")
_DATA_KEY = re.compile(
    r"^(?P<domain>[0-9]+)/(?P<topic>.+)/(?P<type>[A-Za-z0-9_]+::(msg|srv)::dds_::[A-Za-z0-9_]+_)"
    r"/(?P<hash>RIHS01_[0-9a-f]{64})$"
)


def dds_name(ros_type: str) -> str:
    """`sensor_msgs/msg/JointState` -> `sensor_msgs::msg::dds_::JointState_`."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def qualify(namespace: str, name: str) -> str:
    if name.startswith("/"):
        return name
    return f"/{name}" if namespace == "/" else f"{namespace}/{name}"


def mangle(name: str) -> str:
    return name.replace("/", "%")


def parse_qos(text: str) -> dict:
    """rmw_zenoh's keyexpr_to_qos: six ':' fields, (history, depth),
    (deadline s, ns), (lifespan s, ns), (liveliness, lease s, ns); an empty
    value is the default."""
    parts = text.split(":")
    if len(parts) != 6:
        raise ValueError(f"QoS {text!r}: {len(parts)} ':' fields, rmw_zenoh writes 6")
    history, deadline, lifespan, liveliness = (p.split(",") for p in parts[2:])
    for what, got, want in (("history", history, 2), ("deadline", deadline, 2),
                            ("lifespan", lifespan, 2), ("liveliness", liveliness, 3)):
        if len(got) != want:
            raise ValueError(f"QoS {text!r}: {what} has {len(got)} ',' fields, expected {want}")
    for v in [parts[0], parts[1], *history, *deadline, *lifespan, *liveliness]:
        if v and not v.isdigit():
            raise ValueError(f"QoS {text!r}: {v!r} is not a number")
    return {
        "reliability": RMW_RELIABILITY.get(parts[0], "reliable" if not parts[0] else f"?{parts[0]}"),
        "durability": RMW_DURABILITY.get(parts[1], "volatile" if not parts[1] else f"?{parts[1]}"),
        "history": RMW_HISTORY.get(history[0], "keep_last" if not history[0] else f"?{history[0]}"),
        "depth": int(history[1]) if history[1] else DEFAULT_DEPTH,
        "default_deadline_lifespan_liveliness": all(v == "" for v in [*deadline, *lifespan, *liveliness]),
    }


class Checks:
    """Failed checks, each message counted once."""

    def __init__(self):
        self.failed = Counter()

    def expect(self, ok: bool, message: str) -> bool:
        if not ok:
            self.failed[message] += 1
        return ok

    def summary(self) -> list:
        return [f"{m} (x{n})" if n > 1 else m for m, n in self.failed.items()]


def parse_token(key: str) -> dict:
    p = key.split("/")
    if len(p) not in (9, 13):
        raise ValueError(f"{len(p)} chunks (a node has 9, a publisher 13)")
    if any(not c for c in p):
        raise ValueError("an empty chunk")
    t = {
        "admin": p[0], "domain": p[1], "zid": p[2], "node_id": p[3], "entity_id": p[4],
        "kind": p[5], "enclave": p[6], "namespace": p[7], "node_name": p[8],
    }
    if len(p) == 13:
        t.update({"topic": p[9], "type": p[10], "hash": p[11], "qos": p[12]})
    return t


def check_tokens(keys, args, link_zids, store, checks: Checks):
    """The node's token and its publishers' (topic -> token), by the format
    of design.md "Graph Cache"."""
    ns = mangle(args.namespace)
    node = None
    pubs = {}
    for key in keys:
        try:
            t = parse_token(key)
        except ValueError as e:
            checks.expect(False, f"token {key}: {e}")
            continue
        if t["node_name"] != args.node_name or t["zid"] not in link_zids:
            continue  # another ROS 2 node on the network
        checks.expect(t["admin"] == ADMIN_SPACE, f"token {key}: admin space {t['admin']!r}")
        checks.expect(t["domain"] == str(args.domain), f"token {key}: domain {t['domain']}, expected {args.domain}")
        checks.expect(re.fullmatch(r"[0-9a-f]+", t["zid"]) is not None, f"token {key}: session id not lowercase hex")
        checks.expect(t["node_id"].isdigit() and t["entity_id"].isdigit(), f"token {key}: ids not decimal")
        checks.expect(t["enclave"] == "%", f"token {key}: enclave {t['enclave']!r}, expected '%'")
        checks.expect(t["namespace"] == ns, f"token {key}: namespace {t['namespace']!r}, expected {ns!r}")
        if t["kind"] == "NN":
            checks.expect("topic" not in t, f"token {key}: a node token with topic chunks")
            checks.expect(t["entity_id"] == t["node_id"], f"token {key}: a node's entity id is its node id")
            checks.expect(node is None, f"two node tokens for {args.node_name}: {key}")
            node = key
        elif t["kind"] == "MP":
            if "topic" not in t:
                checks.expect(False, f"token {key}: a publisher token without topic chunks")
                continue
            pubs[t["topic"]] = (key, t)
        else:
            checks.expect(False, f"token {key}: kind {t['kind']!r}, the link declares NN and MP only")
    checks.expect(node is not None, f"no node token for {args.node_name} in {sorted(keys)}")
    node_id = parse_token(node)["node_id"] if node else None
    found = {}
    entity_ids = set()
    for name, ros_type, depth in TOPICS:
        fq = qualify(args.namespace, name)
        got = pubs.get(mangle(fq))
        if not checks.expect(got is not None, f"no publisher token for {fq} ({ros_type})"):
            continue
        key, t = got
        checks.expect(t["node_id"] == node_id, f"token {key}: node id {t['node_id']}, the node's is {node_id}")
        checks.expect(t["entity_id"] not in entity_ids and t["entity_id"] != node_id,
                      f"token {key}: entity id {t['entity_id']} not unique")
        entity_ids.add(t["entity_id"])
        checks.expect(t["type"] == dds_name(ros_type), f"token {key}: type {t['type']}, expected {dds_name(ros_type)}")
        want_hash = store.hash_rihs01(ros_type)
        checks.expect(_HASH.match(t["hash"]) is not None, f"token {key}: {t['hash']} is not an RIHS01 hash")
        checks.expect(t["hash"] == want_hash, f"token {key}: hash {t['hash']}, rosbags says {want_hash}")
        try:
            qos = parse_qos(t["qos"])
        except ValueError as e:
            checks.expect(False, f"token {key}: {e}")
            qos = None
        if qos:
            want = {"reliability": "reliable", "durability": "volatile", "history": "keep_last", "depth": depth,
                    "default_deadline_lifespan_liveliness": True}
            checks.expect(qos == want, f"token {key}: QoS {qos}, expected {want}")
        found[fq] = {"token": key, "type": ros_type, "qos": qos,
                     "key": f"{args.domain}/{fq.strip('/')}/{dds_name(ros_type)}/{want_hash}"}
    return node, found


def finite(values) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class Topic:
    def __init__(self, fq, info):
        self.fq = fq
        self.info = info
        self.samples = 0
        self.seqs = []
        self.gids = set()
        self.stamps = []
        self.last = None
        self.bytes = 0


def check_sample(sample, topics, args, store, checks: Checks, state) -> None:
    key = str(sample.key_expr)
    m = _DATA_KEY.match(key)
    if not checks.expect(m is not None, f"key {key}: not <domain>/<topic>/<pkg::msg::dds_::Type_>/<RIHS01 hash>"):
        return
    checks.expect(m["domain"] == str(args.domain), f"key {key}: domain {m['domain']}")
    topic = next((t for t in topics.values() if t.info["key"] == key), None)
    if not checks.expect(topic is not None, f"key {key}: no publisher token announces it"):
        return
    ros_type = topic.info["type"]
    payload = sample.payload.to_bytes()
    try:
        msg = store.deserialize_cdr(payload, ros_type)
    except Exception as e:  # rosbags raises several kinds
        checks.expect(False, f"{topic.fq}: rosbags cannot decode the payload as {ros_type}: {e}")
        return
    again = bytes(store.serialize_cdr(msg, ros_type))
    checks.expect(again == payload, f"{topic.fq}: rosbags re-encodes the message to other bytes")
    topic.samples += 1
    topic.bytes = len(payload)

    # The attachment: rmw_zenoh's (int64, int64, uint8[16]) by zenoh.ext.
    att = sample.attachment
    if checks.expect(att is not None, f"{topic.fq}: a sample without attachment"):
        raw = att.to_bytes()
        checks.expect(len(raw) == 33, f"{topic.fq}: attachment of {len(raw)} bytes, rmw_zenoh's is 33")
        try:
            seq, ts, gid = zext.z_deserialize(tuple[zext.Int64, zext.Int64, list[zext.UInt8]], att)
        except Exception as e:
            checks.expect(False, f"{topic.fq}: attachment not (int64, int64, uint8[]): {e}")
        else:
            checks.expect(len(gid) == 16, f"{topic.fq}: gid of {len(gid)} bytes")
            checks.expect(not topic.seqs or seq > topic.seqs[-1],
                          f"{topic.fq}: sequence number {seq} after {topic.seqs[-1] if topic.seqs else None}")
            checks.expect(seq >= 1, f"{topic.fq}: sequence number {seq} < 1")
            skew = abs(ts - time.time_ns()) / 1e9
            checks.expect(skew < args.max_clock_skew_s,
                          f"{topic.fq}: source timestamp {ts} is {skew:.1f} s from this host's wall clock")
            topic.seqs.append(seq)
            topic.gids.add(bytes(gid))

    # The fields.
    if ros_type == "sensor_msgs/msg/JointState":
        n = len(args.joint_names)
        checks.expect(list(msg.name) == args.joint_names, f"{topic.fq}: names {list(msg.name)}")
        checks.expect(len(msg.position) == n and finite(msg.position),
                      f"{topic.fq}: {len(msg.position)} positions (expected {n} finite)")
        checks.expect(len(msg.velocity) in (0, n) and len(msg.effort) in (0, n),
                      f"{topic.fq}: {len(msg.velocity)} velocities, {len(msg.effort)} efforts")
        checks.expect(msg.header.frame_id == "", f"{topic.fq}: frame_id {msg.header.frame_id!r}")
        s = stamp_ns(msg.header)
        checks.expect(not topic.stamps or s > topic.stamps[-1], f"{topic.fq}: stamps not increasing")
        topic.stamps.append(s)
        state["joint_stamps"].add(s)
        topic.last = {"stamp_ns": s, "name": list(msg.name), "position": [float(v) for v in msg.position]}
    elif ros_type == "tf2_msgs/msg/TFMessage":
        checks.expect(len(msg.transforms) == 1, f"{topic.fq}: {len(msg.transforms)} transforms, expected 1")
        if msg.transforms:
            t = msg.transforms[0]
            checks.expect(t.header.frame_id == args.base_frame, f"{topic.fq}: parent {t.header.frame_id!r}")
            checks.expect(t.child_frame_id == args.flange_frame, f"{topic.fq}: child {t.child_frame_id!r}")
            p = [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]
            q = [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]
            checks.expect(finite(p) and math.hypot(*p) < 3.0, f"{topic.fq}: translation {p}")
            checks.expect(finite(q) and abs(math.sqrt(sum(v * v for v in q)) - 1.0) < 1e-6,
                          f"{topic.fq}: rotation {q} is not a unit quaternion")
            s = stamp_ns(t.header)
            # Published with a joint state's stamp (that joint state came first).
            if state["joint_stamps"]:
                checks.expect(s in state["joint_stamps"], f"{topic.fq}: stamp {s} of no joint state seen")
            topic.stamps.append(s)
            topic.last = {"stamp_ns": s, "parent": t.header.frame_id, "child": t.child_frame_id,
                          "translation": [float(v) for v in p], "rotation": [float(v) for v in q]}
    else:
        checks.expect(len(msg.status) == 1, f"{topic.fq}: {len(msg.status)} DiagnosticStatus, expected 1")
        if msg.status:
            d = msg.status[0]
            values = {kv.key: kv.value for kv in d.values}
            checks.expect(d.name == STATUS_NAME, f"{topic.fq}: name {d.name!r}")
            checks.expect(int(d.level) in (0, 1, 2, 3), f"{topic.fq}: level {d.level}")
            checks.expect(d.hardware_id != "", f"{topic.fq}: empty hardware_id")
            checks.expect(d.message.startswith("mode "), f"{topic.fq}: message {d.message!r}")
            for k in ("mode_name", "q_measured_rad", "base_p_ee_m", "stamp_ns"):
                checks.expect(k in values, f"{topic.fq}: no value {k!r}")
            s = stamp_ns(msg.header)
            topic.stamps.append(s)
            try:
                base_p_ee_m = json.loads(values.get("base_p_ee_m", "null"))
            except ValueError:
                base_p_ee_m = None
                checks.expect(False, f"{topic.fq}: base_p_ee_m {values.get('base_p_ee_m')!r} is not a list")
            topic.last = {"stamp_ns": s, "level": int(d.level), "message": d.message,
                          "hardware_id": d.hardware_id, "mode_name": values.get("mode_name"),
                          "base_p_ee_m": base_p_ee_m}
    if args.stamps != "any" and topic.stamps:
        now = time.monotonic_ns() if args.stamps == "monotonic" else time.time_ns()
        skew = abs(topic.stamps[-1] - now) / 1e9
        checks.expect(skew < args.max_clock_skew_s,
                      f"{topic.fq}: header stamp {skew:.1f} s from this host's {args.stamps} clock")


def endpoint(text: str) -> str:
    if not re.match(r"^[a-z][a-z0-9-]*/\S+$", text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a Zenoh endpoint such as tcp/127.0.0.1:7447")
    return text


def positive(kind):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind.__name__}") from None
        if not v > 0 or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{text!r} is not positive and finite")
        return v
    return parse


def domain(text: str) -> int:
    if not text.isdigit() or int(text) > 232:
        raise argparse.ArgumentTypeError(f"{text!r} is not a ROS domain id (0..232)")
    return int(text)


def namespace(text: str) -> str:
    if text != "/" and not re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a ROS namespace such as / or /arm")
    return text


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", required=True, type=endpoint, metavar="ENDPOINT",
                   help="Zenoh endpoint of the robot's apprentice-link (e.g. tcp/127.0.0.1:7447)")
    p.add_argument("--domain", type=domain, default=0, help="ROS domain id (default 0)")
    p.add_argument("--namespace", type=namespace, default="/", help="the node's namespace (default /)")
    p.add_argument("--node-name", default="apprentice", help="the node's name (default apprentice)")
    p.add_argument("--count", type=positive(int), default=20, metavar="N",
                   help="samples to check per topic (default 20)")
    p.add_argument("--timeout", type=positive(float), default=30.0, metavar="S",
                   help="fail if a topic has fewer than N samples after S seconds (default 30)")
    p.add_argument("--joint-names", default=",".join(f"panda_joint{i}" for i in range(1, 8)),
                   help="expected joint names, comma-separated (default panda_joint1..7)")
    p.add_argument("--base-frame", default="panda_link0")
    p.add_argument("--flange-frame", default="panda_link8")
    p.add_argument("--stamps", choices=("any", "monotonic", "wall"), default="any",
                   help="check header stamps against this host's clock (monotonic: the link on this host)")
    p.add_argument("--max-clock-skew-s", type=positive(float), default=60.0, metavar="S",
                   help="largest distance of a stamp from this host's clock (default 60)")
    args = p.parse_args(argv)
    args.joint_names = [n for n in args.joint_names.split(",") if n]
    return args


def zenoh_config(connect: str) -> "zenoh.Config":
    conf = zenoh.Config()
    for key, value in [
        ("mode", '"peer"'),
        ("connect/endpoints", json.dumps([connect])),
        ("listen/endpoints", "[]"),
        # No traffic to 224.0.0.224 or any address but the endpoint.
        ("scouting/multicast/enabled", "false"),
        ("scouting/gossip/enabled", "false"),
    ]:
        conf.insert_json5(key, value)
    try:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    except Exception:
        pass
    return conf


def main(argv=None) -> int:
    args = parse_args(argv)
    store = get_typestore(Stores.ROS2_JAZZY)
    checks = Checks()
    summary = {"connect": args.connect, "domain": args.domain, "namespace": args.namespace,
               "node_name": args.node_name}
    try:
        session = zenoh.open(zenoh_config(args.connect))
    except Exception as e:
        summary.update(ok=False, errors=[f"cannot open a zenoh session to {args.connect}: {e}"])
        print(json.dumps(summary))
        return 1
    deadline = time.monotonic() + args.timeout
    try:
        link_zids = set()
        while not link_zids and time.monotonic() < deadline:
            link_zids = {str(z) for z in session.info.peers_zid()}
            if not link_zids:
                time.sleep(0.05)
        if not checks.expect(bool(link_zids), f"never connected to {args.connect}"):
            raise TimeoutError

        # The graph, as rmw_zenoh's context reads it at start.
        node, topics_info, keys = None, {}, []
        while time.monotonic() < deadline:
            keys = [str(r.ok.key_expr) for r in session.liveliness().get(f"{ADMIN_SPACE}/**", timeout=2.0)
                    if r.ok is not None]
            attempt = Checks()
            node, topics_info = check_tokens(keys, args, link_zids, store, attempt)
            if not attempt.failed or time.monotonic() + 0.2 >= deadline:
                checks.failed.update(attempt.failed)
                break
            time.sleep(0.2)
        summary["link_zid"] = sorted(link_zids)
        summary["node_token"] = node
        summary["tokens"] = sorted(keys)
        topics = {fq: Topic(fq, info) for fq, info in topics_info.items()}

        samples = queue.Queue()
        sub = session.declare_subscriber(f"{args.domain}/**", samples.put)
        state = {"joint_stamps": set()}
        while time.monotonic() < deadline and (
                len(topics) < len(TOPICS) or any(t.samples < args.count for t in topics.values())):
            try:
                sample = samples.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            check_sample(sample, topics, args, store, checks, state)
        sub.undeclare()
        for t in topics.values():
            checks.expect(t.samples >= args.count,
                          f"{t.fq}: {t.samples} samples in {args.timeout:g} s, expected {args.count}")
            checks.expect(len(t.gids) <= 1, f"{t.fq}: {len(t.gids)} gids, one publisher has one")
        gids = [g for t in topics.values() for g in t.gids]
        checks.expect(len(gids) == len(set(gids)), "two publishers share a gid")
        gid_hash = "not checked (pip install xxhash)"
        if xxhash is not None and gids:
            gid_hash = "checked"
            for t in topics.values():
                want = xxhash.xxh3_128_intdigest(t.info["token"].encode()).to_bytes(16, "little")
                if t.gids and not checks.expect(t.gids == {want},
                                                f"{t.fq}: gid is not XXH3-128 of its token"):
                    gid_hash = "failed"
        summary["gid_hash"] = gid_hash
        summary["topics"] = {
            t.fq: {
                "key": t.info["key"], "token": t.info["token"], "type": t.info["type"], "qos": t.info["qos"],
                "samples": t.samples, "payload_bytes": t.bytes,
                "seq_first": t.seqs[0] if t.seqs else None, "seq_last": t.seqs[-1] if t.seqs else None,
                "seq_gaps": sum(1 for a, b in zip(t.seqs, t.seqs[1:]) if b != a + 1),
                "gid": next(iter(t.gids)).hex() if t.gids else None,
                "last": t.last,
            }
            for t in topics.values()
        }
        tf = topics.get("/tf")
        status = topics.get(qualify(args.namespace, "apprentice/status"))
        if tf and status and tf.last and status.last and status.last.get("base_p_ee_m"):
            summary["tf_vs_status_flange_m"] = math.dist(tf.last["translation"], status.last["base_p_ee_m"])
    except TimeoutError:
        pass
    except KeyboardInterrupt:
        checks.expect(False, "interrupted")
    finally:
        try:
            session.close()
        except Exception:
            pass
    summary["ok"] = not checks.failed
    summary["errors"] = checks.summary()
    print(json.dumps(summary))
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
