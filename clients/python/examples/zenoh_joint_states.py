#!/usr/bin/env python3
"""Read the joint states that cross an apprentice link, with eclipse-zenoh alone.

An independent check of the link's wire format: it uses only `eclipse-zenoh`
(PyPI, 1.x; tested with 1.10.2 against the link's Rust zenoh 1.10) and the
standard library, and decodes the bytes from the JointState table in
docs/SCHEMAS.md (nothing from clients/python/apprentice).

    pip install eclipse-zenoh==1.10.2
    apprentice-link --role robot --listen tcp/127.0.0.1:7447   # on the robot's host
    python3 clients/python/examples/zenoh_joint_states.py --connect tcp/127.0.0.1:7447 --count 5

One JSON object per joint state on stdout; progress and errors on stderr.
Exit 0 after --count joint states, 1 on a timeout or a malformed sample,
2 on bad arguments.

Where the bytes are (iceoryx2 0.10.0 link tunnel over the zenoh carrier):

* The robot's link copies `apprentice/joint_state` to its staging service
  `apprentice/link/apprentice/joint_state` (docs/MULTIHOST.md); the tunnel
  exports that service as soon as it exists on the robot's bus and puts
  every sample on the zenoh key

      iox2/v1/channel/<service hash>/<fingerprint>

  (iceoryx2-integrations-zenoh-link-carrier, src/keys.rs `channel`), where
  <service hash> = lowercase hex SHA-1 of "0" + the service name (the "0" is
  MessagingPattern::PublishSubscribe; iceoryx2 src/service/service_hash.rs)
  and <fingerprint> = lowercase hex SHA-1 of the postcard encoding of the
  tunnel's ServiceDescriptor {name, hash, types} (carrier src/fingerprint.rs;
  iceoryx2-link-backend src/service_description/descriptor.rs, types.rs).
* Each zenoh payload is one frame: the user header bytes, then the payload
  bytes (iceoryx2-link-carrier src/frame.rs `Frame::to_bytes`). The user
  header is `()` (0 bytes), so the payload is exactly the 224-byte
  JointState, no iceoryx2 sample header, no zenoh attachment, no encoding.
* No remote link is needed: the robot's tunnel publishes with
  `allowed_destination(Remote)`, so any zenoh peer that subscribes to the
  key gets the samples.
* The stamps are the robot host's CLOCK_MONOTONIC (an outgoing sample is
  copied unchanged; only the receiving link translates stamps).
"""

import argparse
import hashlib
import json
import queue
import re
import struct
import sys
import time

try:
    import zenoh
except ImportError:  # pragma: no cover - depends on the host
    sys.stderr.write(
        "zenoh_joint_states: the Python package eclipse-zenoh is missing: "
        "pip install eclipse-zenoh==1.10.2\n"
    )
    sys.exit(1)

# --- docs/SCHEMAS.md, "Services" and "JointState (224 bytes, align 8)" -------

SERVICE = "apprentice/joint_state"
STAGE_PREFIX = "apprentice/link/"
STAGE = STAGE_PREFIX + SERVICE
TYPE_NAME = "apprentice::JointState/1"
ALIGNMENT = 8
MAX_JOINTS = 8
# iceoryx2's "no header": type name "()", size 0, alignment 1.
USER_HEADER = ("()", 0, 1)

# Little-endian, no padding: the table's rows in offset order.
#   0 u64 stamp_ns | 8 u64 seq | 16 f64[8] q_rad | 80 f64[8] qd_rad_s
# 144 f64[8] tau_nm | 208 u32 joint_count | 212 u32 status_flags
# 216 u64 last_command_seq
LAYOUT = [
    ("stamp_ns", 0, "Q"),
    ("seq", 8, "Q"),
    ("q_rad", 16, "8d"),
    ("qd_rad_s", 80, "8d"),
    ("tau_nm", 144, "8d"),
    ("joint_count", 208, "I"),
    ("status_flags", 212, "I"),
    ("last_command_seq", 216, "Q"),
]
JOINT_STATE = struct.Struct("<" + "".join(code for _, _, code in LAYOUT))
SIZE = 224
ARRAYS = ("q_rad", "qd_rad_s", "tau_nm")


def _check_layout() -> None:
    """The struct format reproduces the doc's offsets and size."""
    fmt = "<"
    for name, offset, code in LAYOUT:
        got = struct.calcsize(fmt)
        if got != offset:
            raise AssertionError(f"JointState.{name}: offset {got}, docs/SCHEMAS.md says {offset}")
        fmt += code
    if JOINT_STATE.size != SIZE:
        raise AssertionError(f"JointState: {JOINT_STATE.size} bytes, docs/SCHEMAS.md says {SIZE}")


_check_layout()

# --- the tunnel's key -------------------------------------------------------


def _varint(n: int) -> bytes:
    """postcard's unsigned LEB128 varint (usize, enum variant index, length)."""
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _postcard_str(s: str) -> bytes:
    data = s.encode("utf-8")
    return _varint(len(data)) + data


def service_hash(name: str) -> str:
    """iceoryx2 ServiceHash of a publish-subscribe service: SHA-1 hex of
    "0" (MessagingPattern::PublishSubscribe as u32) + the name."""
    return hashlib.sha1(("0" + name).encode("utf-8")).hexdigest()


def fingerprint(name: str) -> str:
    """SHA-1 hex of postcard(ServiceDescriptor) for the JointState stage:
    name: str, hash: str, types: ServiceTypes::PublishSubscribe (variant 0)
    { payload, user_header: TypeDescription { variant: FixedSize (0),
    type_name: str, size: usize, alignment: usize } }."""

    def type_description(type_name: str, size: int, alignment: int) -> bytes:
        return _varint(0) + _postcard_str(type_name) + _varint(size) + _varint(alignment)

    encoded = (
        _postcard_str(name)
        + _postcard_str(service_hash(name))
        + _varint(0)
        + type_description(TYPE_NAME, SIZE, ALIGNMENT)
        + type_description(*USER_HEADER)
    )
    return hashlib.sha1(encoded).hexdigest()


def channel_key(name: str) -> str:
    return f"iox2/v1/channel/{service_hash(name)}/{fingerprint(name)}"


def offers_key(name: str) -> str:
    """Liveliness tokens of the peers offering the service:
    iox2/v1/offer/<hash>/<fingerprint>/<peer id>."""
    return f"iox2/v1/offer/{service_hash(name)}/*/*"


# --- decoding ----------------------------------------------------------------


class Malformed(Exception):
    pass


def decode(payload: bytes) -> dict:
    if len(payload) != SIZE:
        raise Malformed(
            f"a payload of {len(payload)} bytes on the joint state key; "
            f"a JointState is {SIZE} bytes (docs/SCHEMAS.md)"
        )
    values = JOINT_STATE.unpack(payload)
    fields = {}
    i = 0
    for name, _, code in LAYOUT:
        if code == "8d":
            fields[name] = list(values[i : i + MAX_JOINTS])
            i += MAX_JOINTS
        else:
            fields[name] = values[i]
            i += 1
    n = fields["joint_count"]
    if n > MAX_JOINTS:
        raise Malformed(f"joint_count {n} exceeds MAX_JOINTS = {MAX_JOINTS} (seq {fields['seq']})")
    for name in ARRAYS:
        fields[name] = fields[name][:n]
    return {
        "stamp_ns": fields["stamp_ns"],
        "seq": fields["seq"],
        "joint_count": n,
        "q_rad": fields["q_rad"],
        "qd_rad_s": fields["qd_rad_s"],
        "tau_nm": fields["tau_nm"],
        "status_flags": fields["status_flags"],
        "last_command_seq": fields["last_command_seq"],
    }


# --- arguments ---------------------------------------------------------------

_ENDPOINT = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<addr>[^#?\s]+)(?P<rest>[#?]\S*)?$")
_HOST_PORT = re.compile(r"^(?P<host>\[[0-9A-Fa-f:.]+\]|[^:\[\]]+):(?P<port>[0-9]+)$")


def endpoint(text: str) -> str:
    m = _ENDPOINT.match(text)
    if not m:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a Zenoh endpoint; expected <protocol>/<address>, "
            "for example tcp/127.0.0.1:7447"
        )
    if m["proto"] in ("tcp", "udp", "tls", "quic", "ws"):
        hp = _HOST_PORT.match(m["addr"])
        if not hp:
            raise argparse.ArgumentTypeError(
                f"{text!r}: a {m['proto']} endpoint needs <host>:<port>, for example tcp/127.0.0.1:7447"
            )
        port = int(hp["port"])
        if not 1 <= port <= 65535:
            raise argparse.ArgumentTypeError(f"{text!r}: port {port} is not in 1..65535")
    return text


def positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} is not a positive count (>= 1)")
    return n


def positive_seconds(text: str) -> float:
    try:
        s = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not s > 0 or s == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive, finite number of seconds")
    return s


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f"Subscribes to {channel_key(STAGE)} (the stage {STAGE}).",
    )
    p.add_argument(
        "--connect",
        required=True,
        type=endpoint,
        metavar="ENDPOINT",
        help="Zenoh endpoint of the robot's apprentice-link (e.g. tcp/127.0.0.1:7447); "
        "the session connects there only, listens nowhere, multicast scouting off",
    )
    p.add_argument("--count", type=positive_int, default=10, metavar="N",
                   help="stop after N decoded joint states (default 10)")
    p.add_argument("--timeout", type=positive_seconds, default=20.0, metavar="S",
                   help="fail (exit 1) if fewer than N arrive within S seconds (default 20)")
    return p.parse_args(argv)


# --- the session -------------------------------------------------------------


def zenoh_config(connect: str) -> "zenoh.Config":
    conf = zenoh.Config()
    required = [
        ("mode", '"peer"'),
        ("connect/endpoints", json.dumps([connect])),
        ("listen/endpoints", "[]"),
        # Hard rule: no traffic to 224.0.0.224 or any address but the endpoint.
        ("scouting/multicast/enabled", "false"),
        ("scouting/gossip/enabled", "false"),
    ]
    for key, value in required:
        try:
            conf.insert_json5(key, value)
        except Exception as e:
            raise SystemExit(f"zenoh_joint_states: zenoh configuration {key} = {value}: {e}")
    # Bytes over the TCP link as they would cross between hosts.
    try:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    except Exception:
        pass
    return conf


def main(argv=None) -> int:
    args = parse_args(argv)
    key = channel_key(STAGE)
    expected_fp = fingerprint(STAGE)
    try:
        session = zenoh.open(zenoh_config(args.connect))
    except Exception as e:
        sys.stderr.write(f"zenoh_joint_states: cannot open a zenoh session to {args.connect}: {e}\n")
        return 1

    samples: "queue.Queue[bytes]" = queue.Queue()
    offers = {}  # peer id -> fingerprint

    def on_sample(sample) -> None:
        samples.put(sample.payload.to_bytes())

    def on_offer(sample) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) != 6:
            return
        fp, peer = parts[4], parts[5]
        if sample.kind == zenoh.SampleKind.PUT:
            offers[peer] = fp
        else:
            offers.pop(peer, None)

    got = 0
    deadline = time.monotonic() + args.timeout
    try:
        offer_sub = session.liveliness().declare_subscriber(offers_key(STAGE), on_offer, history=True)
        sub = session.declare_subscriber(key, on_sample)
        sys.stderr.write(f"zenoh_joint_states: {args.connect}: subscribed to {key} ({STAGE}, {TYPE_NAME}, {SIZE} bytes)\n")
        while got < args.count:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                sys.stderr.write(f"zenoh_joint_states: {why_not(session, args, got, offers, expected_fp, key)}\n")
                return 1
            try:
                payload = samples.get(timeout=remaining)
            except queue.Empty:
                continue
            try:
                js = decode(payload)
            except Malformed as e:
                sys.stderr.write(f"zenoh_joint_states: {e}\n")
                return 1
            sys.stdout.write(json.dumps(js) + "\n")
            sys.stdout.flush()
            got += 1
        del sub, offer_sub
        return 0
    except KeyboardInterrupt:
        sys.stderr.write(f"zenoh_joint_states: interrupted after {got} joint states\n")
        return 130
    except BrokenPipeError:
        return 1
    finally:
        try:
            session.close()
        except Exception:
            pass


def why_not(session, args, got, offers, expected_fp, key) -> str:
    head = f"{got} of {args.count} joint states in {args.timeout:g} s on {key}"
    if not list(session.info.peers_zid()):
        return (f"{head}: never connected to {args.connect} "
                "(is apprentice-link --role robot listening there?)")
    if not offers:
        return (f"{head}: connected, but no peer offers {STAGE} "
                "(does the robot's link carry apprentice/joint_state out, and does a servo publish it?)")
    if expected_fp not in offers.values():
        seen = ", ".join(sorted(set(offers.values())))
        return (f"{head}: {STAGE} is offered with other types (fingerprint {seen}, "
                f"expected {expected_fp} for {TYPE_NAME}, {SIZE} bytes): "
                "the peer's JointState differs from docs/SCHEMAS.md")
    return (f"{head}: {STAGE} is offered with the expected types, "
            "but too few samples came (is the servo publishing joint states on the robot's bus?)")


if __name__ == "__main__":
    sys.exit(main())
