#!/usr/bin/env python3
"""The bus side of the Apprentice Python client, and its command line.

    apprentice-py [--bus-prefix P] status          (or: python -m apprentice.client)
    apprentice-py [--bus-prefix P] joint-state [--count N]
    apprentice-py [--bus-prefix P] move X Y Z [--speed M_S]
                  [--quat QX QY QZ QW] [--timeout S]

Exit codes: 0 done; 1 the daemon refused the command or the motion failed;
2 no daemon answered (service missing, no sample, no response) or bad input.

The client only *opens* services (never creates them): if the daemon is not
running on the bus prefix, opening fails at once with a clear message instead
of creating an empty service nobody serves.
"""

import argparse
import os
import sys
import time

from . import schemas as s

try:
    import iceoryx2 as iox2
except ImportError:  # pragma: no cover - depends on the environment
    sys.exit("error: the iceoryx2 Python package is missing: pip install ./clients/python")


class NoDaemon(Exception):
    """Nothing answered on the bus (exit code 2)."""


def copy_of(ptr):
    """Copies a payload out of shared memory (a ctypes POINTER) into a Python-owned struct."""
    value = ptr.contents
    return type(value).from_buffer_copy(value)


class Bus:
    """One iceoryx2 node on an Apprentice bus prefix, opening existing services."""

    def __init__(self, prefix, node_name="apprentice-py-client"):
        self.prefix = prefix
        config = iox2.config.default()
        # `global_cfg` is a live view: setting `prefix` on it changes `config`.
        # Same as shm_schemas::services::bus_config: only the prefix differs
        # from the iceoryx2 defaults (root path /tmp/iceoryx2/).
        config.global_cfg.prefix = iox2.FileName.new(prefix)
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(node_name))
            .config(config)
            # Leave SIGINT to Python (KeyboardInterrupt), as the Rust peers do.
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )

    def _missing(self, service, err):
        return NoDaemon(
            f"cannot open '{service}' on bus prefix '{self.prefix}' ({type(err).__name__}: {err}); "
            f"is apprentice-daemon running with {s.PREFIX_ENV}={self.prefix} (or --bus-prefix {self.prefix})?"
        )

    def _pubsub(self, service, payload):
        try:
            return (
                self.node.service_builder(iox2.ServiceName.new(service))
                .publish_subscribe(payload)
                .open()
            )
        except iox2.PublishSubscribeOpenError as err:
            raise self._missing(service, err) from err

    def subscriber(self, service, payload):
        """A subscriber on an existing pub/sub service of `payload`."""
        return self._pubsub(service, payload).subscriber_builder().create()

    def publisher(self, service, payload):
        """A publisher on an existing pub/sub service of `payload`."""
        return self._pubsub(service, payload).publisher_builder().create()

    def command_client(self):
        """A client of `apprentice/command`."""
        try:
            factory = (
                self.node.service_builder(iox2.ServiceName.new(s.COMMAND))
                .request_response(s.CommandRequest, s.CommandResponse)
                .open()
            )
        except iox2.RequestResponseOpenError as err:
            raise self._missing(s.COMMAND, err) from err
        return factory.client_builder().create()


def receive_newest(subscriber):
    """Drains `subscriber` and returns a copy of the newest sample, or None."""
    newest = None
    while True:
        sample = subscriber.receive()
        if sample is None:
            return newest
        newest = copy_of(sample.payload())
        sample.delete()


def wait_for_sample(subscriber, what, timeout_s):
    """The newest sample within `timeout_s`, else NoDaemon."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = receive_newest(subscriber)
        if value is not None:
            return value
        time.sleep(0.005)
    raise NoDaemon(f"no {what} sample within {timeout_s:.1f} s: the service exists but nobody publishes on it")


def age_ms(stamp_ns):
    """Age of a CLOCK_MONOTONIC stamp, ms (time.monotonic_ns is CLOCK_MONOTONIC on Linux)."""
    return (time.monotonic_ns() - stamp_ns) / 1e6


def fmt_vec(values, digits=4):
    return "[" + ", ".join(f"{v:+.{digits}f}" for v in values) + "]"


def print_status(st):
    n = st.joint_count
    print(f"seq {st.seq}  age {age_ms(st.stamp_ns):.1f} ms")
    print(f"mode            {s.enum_name(s.DaemonMode, st.mode)}")
    print(
        f"motion          id {st.motion_id}  {s.enum_name(s.MotionState, st.motion_state)}"
        f"  error {s.enum_name(s.ErrorCode, st.motion_error)}"
    )
    print(f"safety_flags    {s.flag_names(s.SafetyFlags, st.safety_flags)}")
    print(f"ik_flags        {s.flag_names(s.IkFlags, st.ik_flags)}")
    print(
        f"ik loop         {st.ik_rate_hz:.1f} Hz (period {st.ik_period_ns / 1e6:.3f} ms), cycles {st.ik_cycles},"
        f" overruns {st.ik_overruns}, skipped {st.ik_skipped_cycles}, allocations {st.ik_step_allocations}"
    )
    lat, comp = st.ik_lateness, st.ik_compute
    print(
        f"ik lateness us  p50 {lat.p50_ns / 1e3:.1f}  p99 {lat.p99_ns / 1e3:.1f}"
        f"  p99.9 {lat.p999_ns / 1e3:.1f}  max {lat.max_ns / 1e3:.1f}"
    )
    print(
        f"ik compute us   p50 {comp.p50_ns / 1e3:.1f}  p99 {comp.p99_ns / 1e3:.1f}"
        f"  p99.9 {comp.p999_ns / 1e3:.1f}  max {comp.max_ns / 1e3:.1f}"
    )
    print(f"stale events    {st.stale_events}, rejected commands {st.rejected_commands}")
    print(f"q_measured_rad  {fmt_vec(st.q_measured_rad[:n])}")
    print(f"q_command_rad   {fmt_vec(st.q_command_rad[:n])}")
    print(f"base_p_ee_m     {fmt_vec(st.base_p_ee_m)}  quat_xyzw {fmt_vec(st.base_quat_ee_xyzw)}")
    print(
        f"goal            {fmt_vec(st.base_p_goal_m)}  error {st.goal_position_error_m * 1e3:.2f} mm,"
        f" {st.goal_orientation_error_rad:.4f} rad"
    )
    pending = f", #{st.model_pending_id} pending" if st.model_pending_id else ""
    last = ""
    if st.models_rejected:
        last = (
            f" (last: #{st.model_rejected_id} {s.enum_name(s.ModelRejection, st.model_rejection)}"
            f" index {st.model_rejection_index} axis {st.model_rejection_axis}"
            f" value {st.model_rejection_value:g} limit {st.model_rejection_limit:g})"
        )
    print(
        f"task model      #{st.model_id}{pending}; {st.models_adopted} adopted,"
        f" {st.models_rejected} rejected{last}"
    )


def cmd_status(bus, args):
    sub = bus.subscriber(s.STATUS, s.DaemonStatus)
    print_status(wait_for_sample(sub, "daemon status", args.timeout))
    return 0


def cmd_joint_state(bus, args):
    sub = bus.subscriber(s.JOINT_STATE, s.JointState)
    last_seq = None
    shown = 0
    deadline = time.monotonic() + args.timeout
    while shown < args.count:
        sample = sub.receive()
        if sample is None:
            if time.monotonic() > deadline:
                raise NoDaemon(f"no joint state sample within {args.timeout:.1f} s: is apprentice-sim-servo running?")
            time.sleep(0.001)
            continue
        js = copy_of(sample.payload())
        sample.delete()
        if last_seq is not None and js.seq <= last_seq:
            continue  # stale or duplicated: the seq contract
        last_seq = js.seq
        n = js.joint_count
        print(
            f"seq {js.seq:>7}  age {age_ms(js.stamp_ns):6.2f} ms  joints {n}"
            f"  flags {s.flag_names(s.JointStateFlags, js.status_flags)}  last_command_seq {js.last_command_seq}"
        )
        print(f"  q_rad    {fmt_vec(js.q_rad[:n])}")
        print(f"  qd_rad_s {fmt_vec(js.qd_rad_s[:n])}")
        print(f"  tau_nm   {fmt_vec(js.tau_nm[:n])}")
        shown += 1
        deadline = time.monotonic() + args.timeout
    return 0


def send_command(bus, request, timeout_s):
    """Sends `request` and waits for its one CommandResponse."""
    client = bus.command_client()
    pending = client.send_copy(request)
    if pending.number_of_server_connections == 0:
        raise NoDaemon(
            f"'{s.COMMAND}' exists on bus prefix '{bus.prefix}' but no daemon serves it (a stale service of a dead daemon?)"
        )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        response = pending.receive()
        if response is not None:
            value = copy_of(response.payload())
            response.delete()
            if value.request_seq != request.seq:
                continue
            return value
        time.sleep(0.001)
    raise NoDaemon(f"no response to the command within {timeout_s:.1f} s")


def describe_response(r):
    code = s.enum_name(s.ErrorCode, r.error)
    if r.error == s.ErrorCode.OK:
        return f"accepted, motion_id {r.motion_id}"
    return f"refused: {code} (detail_index {r.detail_index}, detail_value {r.detail_value:g})"


def cmd_move(bus, args):
    # Subscribe first so the motion's progress is not missed.
    status_sub = bus.subscriber(s.STATUS, s.DaemonStatus)
    req = s.CommandRequest()
    req.stamp_ns = time.monotonic_ns()
    req.seq = 1
    req.kind = s.CommandKind.MOVE_CARTESIAN
    t = req.target
    t.stamp_ns = req.stamp_ns
    t.seq = req.seq
    t.base_p_target_m[:] = [args.x, args.y, args.z]
    t.base_quat_target_xyzw[:] = args.quat if args.quat else [0.0, 0.0, 0.0, 1.0]
    t.flags = s.TargetFlags.HAS_ORIENTATION if args.quat else 0
    t.max_speed_m_s = args.speed
    response = send_command(bus, req, args.response_timeout)
    print(f"move to {fmt_vec([args.x, args.y, args.z], 3)} m: {describe_response(response)}")
    if response.error != s.ErrorCode.OK:
        return 1

    deadline = time.monotonic() + args.timeout
    last_print = 0.0
    last_status = time.monotonic()
    while time.monotonic() < deadline:
        st = receive_newest(status_sub)
        now = time.monotonic()
        if st is None:
            if now - last_status > 2.0:
                raise NoDaemon("the daemon stopped publishing its status during the move")
            time.sleep(0.01)
            continue
        last_status = now
        if st.motion_id != response.motion_id:
            continue  # status from before the daemon took the move
        state = s.MotionState(st.motion_state) if st.motion_state in s.MotionState._value2member_map_ else None
        if now - last_print >= 0.5 or state in (s.MotionState.ARRIVED, s.MotionState.FAILED):
            print(
                f"  {s.enum_name(s.MotionState, st.motion_state):8}  mode {s.enum_name(s.DaemonMode, st.mode):10}"
                f"  ee {fmt_vec(st.base_p_ee_m, 3)} m  error {st.goal_position_error_m * 1e3:7.2f} mm"
            )
            last_print = now
        if state == s.MotionState.ARRIVED:
            print(f"arrived (motion {st.motion_id})")
            return 0
        if state == s.MotionState.FAILED:
            print(f"motion {st.motion_id} failed: {s.enum_name(s.ErrorCode, st.motion_error)}")
            return 1
        time.sleep(0.01)
    print(f"motion {response.motion_id} neither arrived nor failed within {args.timeout:.1f} s", file=sys.stderr)
    return 1


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--bus-prefix",
        default=os.environ.get(s.PREFIX_ENV, s.DEFAULT_PREFIX),
        help=f"iceoryx2 prefix of the bus (default: ${s.PREFIX_ENV}, else '{s.DEFAULT_PREFIX}')",
    )
    p.add_argument("--timeout", type=float, default=None, help="seconds to wait (per command default)")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("status", help="print the daemon status")
    js = sub.add_parser("joint-state", help="print a few joint states")
    js.add_argument("--count", type=int, default=3)
    mv = sub.add_parser("move", help="move the flange to X Y Z (base frame, m)")
    mv.add_argument("x", type=float)
    mv.add_argument("y", type=float)
    mv.add_argument("z", type=float)
    mv.add_argument("--speed", type=float, default=0.0, help="peak speed, m/s (0: daemon default)")
    mv.add_argument("--quat", type=float, nargs=4, metavar=("QX", "QY", "QZ", "QW"), help="orientation, x y z w")
    mv.add_argument("--response-timeout", type=float, default=5.0, help="seconds to wait for the response")
    args = p.parse_args(argv)
    if args.timeout is None:
        args.timeout = 30.0 if args.command == "move" else 2.0
    return args


COMMANDS = {"status": cmd_status, "joint-state": cmd_joint_state, "move": cmd_move}


def main(argv=None):
    args = parse_args(argv)
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    try:
        bus = Bus(args.bus_prefix)
        return COMMANDS[args.command](bus, args)
    except NoDaemon as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except iox2.NodeCreationFailure as err:
        print(f"error: cannot create an iceoryx2 node on prefix '{args.bus_prefix}': {err}", file=sys.stderr)
        return 2


def console_main():
    """The `apprentice-py` command."""
    try:
        sys.exit(main())
    except BrokenPipeError:  # output piped into `head`
        sys.stderr.close()
        sys.exit(0)


if __name__ == "__main__":
    console_main()
