#!/usr/bin/env python3
"""Mutation round: hostile inputs through Apprentice's real binaries.

Mutated inputs are generated from the file formats (TOML, URDF XML, CSV,
MCAP, numbers on the command line) and the documented limits
(docs/LIMITS.md, the comments of config/*.toml, the binaries' --help),
not from the Rust code. Each case runs the command that reads the input
(under `nice -n 10`, in its own process group, 30 s at most) and is
classified:

  panic                 "panicked", "memory allocation of", "capacity overflow"
                        on stderr, exit code 101, or death by a signal
  hang                  still running after the limit (process group killed)
  silent_acceptance     the mutation makes the input invalid but the command
                        accepted it (exit 0, or a long-running reader kept
                        running, or it went on to wait for a daemon) without
                        mentioning the damage
  error_without_location  non-zero exit whose message names no location
                        (line, TOML key, element/joint/link name, byte offset,
                        argument name, file path)
  clean_error           non-zero exit naming a location
  accepted_with_warning accepted, and the output names the damage
  accepted_ok           a valid (or in-range) mutation accepted
  accepted_doubtful     accepted, but whether the mutation is invalid is
                        doubtful (e.g. a value without a documented range)

Standard library only. Usage:

  scripts/mutation_round.py --seed 1 --out docs/results/mutation_round.jsonl \
      --cases-dir /tmp/mutation_cases [--bin-dir /work/mutbin] \
      [--recording /tmp/mut_rec.mcap] [--kinds urdf,daemon_config,...]

The MCAP kinds need a recording made by
`apprentice demo pick-place ... --record FILE` (see --recording).
"""

import argparse
import hashlib
import io
import json
import math
import os
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import time
import tomllib
import xml.etree.ElementTree as ET

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

LIMIT_S = 30.0
PREFIX_ROOT = "mutr_"  # every bus prefix of this script starts with it

PANIC_RE = re.compile(r"panicked|memory allocation of|capacity overflow")
NODAEMON_RE = re.compile(r"no daemon is running|no status within|no daemon answered|"
                         r"is the daemon's servo running")
# Output showing that a command got past its argument and file checks and
# went on to do its work (then failed for a reason unrelated to the input).
RAN_RE = re.compile(
    r"starting apprentice-daemon|waiting for the daemon|published \(|"
    r"recording \d+ service|apprentice-daemon: panda|apprentice-daemon: ur5"
)
WARN_WORDS = re.compile(
    r"warn|ignor|clamp|damag|truncat|refus|invalid|not finite|out of range|"
    r"crc|corrupt|malformed|stops|unexpected|error", re.I)
LOC_RE = re.compile(
    r"line \d+|column \d+|\.(?:toml|urdf|csv|mcap):\d+|offset \d+|byte \d+|row \d+|at \d+ bytes|"
    r"record \d+|pair \d+|\bpoint \d+|\bclass \d+|\b[a-z_]+\[\d+\]|`[A-Za-z_][\w.\[\]-]*`|"
    r"\b[a-z][a-z0-9]*(?:[_.][a-z0-9]+)+ = ", re.I)
NONFINITE_OUT_RE = re.compile(r"(?<![A-Za-z_])(nan|NaN|-?inf|-?Infinity)(?![A-Za-z_])")

NUM_VALUES = ["NaN", "inf", "-inf", "1e308", "-1", "0", "1e20", "", "0x10", "1,5"]


# --------------------------------------------------------------------------
# running and classifying


def now():
    return time.monotonic()


def run_cmd(argv, grace=None, limit=LIMIT_S, cwd=None, env=None):
    """Runs argv under nice in its own session. With grace: a reader that is
    still running after `grace` s is stopped (SIGINT, then SIGKILL) and
    reported as 'started'. Without: after `limit` s it is a 'timeout'."""
    full = ["nice", "-n", "10"] + [str(a) for a in argv]
    t0 = now()
    p = subprocess.Popen(full, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         stdin=subprocess.DEVNULL, start_new_session=True,
                         cwd=cwd, env=env)
    state = "exited"
    killed_by_us = False
    wait = grace if grace else limit
    try:
        out, err = p.communicate(timeout=wait)
    except subprocess.TimeoutExpired:
        if p.poll() is not None:
            state = "exited_children_linger"
        else:
            state = "started" if grace else "timeout"
        killed_by_us = True
        try:
            os.killpg(p.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            out, err = p.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            out, err = p.communicate()
    # whatever is left of the group (children that survived their parent)
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    return {
        "rc": p.returncode,
        "state": state,
        "killed_by_us": killed_by_us,
        "elapsed_s": round(now() - t0, 3),
        "stdout": out.decode("utf-8", "replace"),
        "stderr": err.decode("utf-8", "replace"),
    }


def excerpt(s, n=1200):
    s = re.sub(r"\x1b\[[0-9;]*m", "", s)
    if len(s) <= n:
        return s
    return s[: n // 3] + "\n[...]\n" + s[-(2 * n) // 3:]


def find_locations(text, needles):
    hits = []
    for m in LOC_RE.finditer(text):
        hits.append(m.group(0))
        if len(hits) > 3:
            break
    for n in needles:
        if n and n in text:
            hits.append(n)
    return hits


def mentions_damage(text, needles, mcap=False):
    """A line with a warning word and a location (needle or offset/line)."""
    for line in re.sub(r"\x1b\[[0-9;]*m", "", text).splitlines():
        if not WARN_WORDS.search(line):
            continue
        if mcap and re.search(r"damag|truncat|crc|corrupt|stops|offset", line, re.I):
            return True
        if any(n and n in line for n in needles):
            return True
        if LOC_RE.search(line):
            return True
    return False


def classify(case, res, baseline_nonfinite=False):
    out, err = res["stdout"], res["stderr"]
    text = out + "\n" + err
    rc = res["rc"]
    notes = []
    if PANIC_RE.search(err) or rc == 101 or (rc is not None and rc < 0 and not res["killed_by_us"]):
        return "panic", notes
    if res["state"] == "timeout":
        return "hang", notes
    if case.get("infra_re") and rc not in (0, None) and re.search(case["infra_re"], err):
        return "infrastructure_failure", notes
    accepted = rc == 0 or res["state"] in ("started",)
    ran_then_failed = False
    if not accepted and rc is not None and (NODAEMON_RE.search(err) or RAN_RE.search(text)) \
            and not case.get("no_ran_marker"):
        ran_then_failed = True
    if case.get("accept_re") and rc is not None and re.search(case["accept_re"], text):
        ran_then_failed = rc != 0
        accepted = accepted or rc != 0
    expect = case["expect"]
    needles = case.get("needles", [])
    if ran_then_failed and not accepted and (mentions_damage(text, needles)
                                             or re.search(r"exited unexpectedly", err)):
        # refused after all, by a child process the command had started
        ran_then_failed = False
        notes.append("refused after starting (a child process refused)")
    if accepted or ran_then_failed:
        if ran_then_failed:
            notes.append("accepted, then failed for another reason (rc %s)" % rc)
        nonfinite_out = (not baseline_nonfinite and res["state"] == "exited"
                         and bool(NONFINITE_OUT_RE.search(out)))
        if nonfinite_out:
            notes.append("non-finite number in the output")
        if expect == "invalid" or nonfinite_out:
            if mentions_damage(text, needles, mcap=case.get("mcap", False)):
                if case.get("mcap"):
                    if not re.search(r"offset \d+|byte \d+", text):
                        notes.append("warning names no byte offset")
                return "accepted_with_warning", notes
            return "silent_acceptance", notes
        if expect == "doubtful":
            return "accepted_doubtful", notes
        return "accepted_ok", notes
    # refused
    hits = find_locations(text, needles)
    case["_location_hits"] = hits
    paths = [n for n in needles if n and ("/" in n or n.endswith((".toml", ".urdf", ".csv", ".mcap")))]
    case["_precise"] = any(h not in paths for h in hits)
    if expect == "valid":
        notes.append("a valid mutation was refused")
    if hits:
        return "clean_error", notes
    return "error_without_location", notes


# --------------------------------------------------------------------------
# bus cleanup (only this script's prefixes)


def kill_prefix_processes(prefix, protected=()):
    me = os.getpid()
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == me or int(pid) in protected:
            continue
        try:
            with open("/proc/%s/cmdline" % pid, "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode("utf-8", "replace")
        except OSError:
            continue
        if prefix in cmd and "mutation_round.py" not in cmd:
            try:
                os.kill(int(pid), signal.SIGKILL)
            except OSError:
                pass


def cleanup_bus(prefixes):
    removed = 0
    for d in ["/dev/shm", "/tmp/iceoryx2/services"]:
        try:
            names = os.listdir(d)
        except OSError:
            continue
        for n in names:
            if any(n.startswith(p) for p in prefixes):
                try:
                    os.unlink(os.path.join(d, n))
                    removed += 1
                except OSError:
                    pass
    nodes = "/tmp/iceoryx2/nodes"
    try:
        for nd in os.listdir(nodes):
            path = os.path.join(nodes, nd)
            if any(nd.startswith(p) for p in prefixes) and not os.path.isdir(path):
                try:
                    os.unlink(path)  # node monitor files sit directly in nodes/
                    removed += 1
                except OSError:
                    pass
                continue
            try:
                files = os.listdir(path)
            except OSError:
                continue
            mine = [f for f in files if any(f.startswith(p) for p in prefixes)]
            if mine and len(mine) == len(files):
                shutil.rmtree(path, ignore_errors=True)
                removed += 1
    except OSError:
        pass
    return removed


# --------------------------------------------------------------------------
# TOML helpers (a line-oriented scanner of the subset our files use)


NUM_TOKEN = re.compile(r"(?<![\w.\"'])[-+]?(?:\d[\d_]*)(?:\.\d[\d_]*)?(?:[eE][-+]?\d+)?(?![\w.\"'])")


def split_comment(line):
    """Returns (code, comment_start) for a TOML line (strings without escapes)."""
    in_str = None
    for i, ch in enumerate(line):
        if in_str:
            if ch == in_str:
                in_str = None
        elif ch in "\"'":
            in_str = ch
        elif ch == "#":
            return line[:i], i
    return line, len(line)


def toml_scan(text):
    """Yields dicts for number tokens and key assignments:
    {'type': 'num'|'key', 'start', 'end', 'key': dotted path, 'line': n,
     'value_start', 'value_end' (for single-line key values)}."""
    items = []
    table = ""
    aot_count = {}
    depth = 0
    cur_key = None
    pos = 0
    for ln, line in enumerate(text.splitlines(keepends=True), 1):
        code, _ = split_comment(line)
        stripped = code.strip()
        if depth == 0:
            m = re.match(r"\s*\[\[\s*([\w.\-]+)\s*\]\]", code)
            m1 = re.match(r"\s*\[\s*([\w.\-]+)\s*\]", code)
            if m:
                name = m.group(1)
                aot_count[name] = aot_count.get(name, -1) + 1
                table = "%s[%d]" % (name, aot_count[name])
                items.append({"type": "table", "name": name, "line": ln, "start": pos,
                              "end": pos + len(line)})
            elif m1 and not re.match(r"\s*[\w\-]+\s*=", code):
                table = m1.group(1)
                items.append({"type": "table", "name": table, "line": ln, "start": pos,
                              "end": pos + len(line)})
            else:
                mk = re.match(r"(\s*)([\w\-]+)(\s*=\s*)", code)
                if mk:
                    cur_key = (table + "." if table else "") + mk.group(2)
                    vs = pos + mk.end()
                    ve = pos + len(code.rstrip())
                    items.append({"type": "key", "key": cur_key, "line": ln, "start": pos,
                                  "end": pos + len(line), "name": mk.group(2),
                                  "value_start": vs, "value_end": ve,
                                  "multiline": code.count("[") > code.count("]")})
                    depth = max(0, code[mk.end():].count("[") - code[mk.end():].count("]"))
                    for t in NUM_TOKEN.finditer(code, mk.end()):
                        items.append({"type": "num", "key": cur_key, "line": ln,
                                      "start": pos + t.start(), "end": pos + t.end(),
                                      "text": t.group(0)})
        else:
            for t in NUM_TOKEN.finditer(code):
                items.append({"type": "num", "key": cur_key, "line": ln,
                              "start": pos + t.start(), "end": pos + t.end(), "text": t.group(0)})
            depth += code.count("[") - code.count("]")
            depth = max(depth, 0)
        pos += len(line)
    return items


def canon(obj):
    if isinstance(obj, float):
        return ("f", repr(obj))
    if isinstance(obj, dict):
        return {k: canon(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [canon(v) for v in obj]
    return obj


def toml_parse(data):
    try:
        return tomllib.loads(data.decode("utf-8")), None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        return None, str(e)[:120]


def flatten(obj, prefix=""):
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, prefix + "." + k if prefix else k))
    elif isinstance(obj, list) and obj and all(isinstance(v, dict) for v in obj):
        for i, v in enumerate(obj):
            out.update(flatten(v, "%s[%d]" % (prefix, i)))
    else:
        out[prefix] = obj
    return out


def value_ok(v):
    """Finite numbers all the way down."""
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, list):
        return all(value_ok(x) for x in v)
    return True


def toml_semantic_expect(orig_bytes, new_bytes, all_required, unknown_is_error, optional=(),
                         lists=()):
    """Judges a structural mutation (truncation, byte flip) of a TOML file by
    comparing what it means with the seed's."""
    a, _ = toml_parse(orig_bytes)
    b, err = toml_parse(new_bytes)
    if b is None:
        return "invalid", "not TOML any more (%s)" % err
    if canon(a) == canon(b):
        return "valid", "same document (comment or whitespace changed)"
    fa, fb = flatten(a), flatten(b)
    # A list of tables (world.toml's [[obstacle]]) that lost whole entries
    # is a shorter list: a valid, smaller scene, which the reader states
    # ("N obstacle(s)"), not a damaged entry.
    def whole_entry_gone(k):
        m = re.match(r"^(\w+)\[(\d+)\]\.", k)
        return m is not None and m.group(1) in lists and not any(
            x.startswith("%s[%s]." % (m.group(1), m.group(2))) for x in fb)
    missing = [k for k in fa if k not in fb and strip_index(k) not in optional
               and not whole_entry_gone(k)]
    extra = [k for k in fb if k not in fa]
    if missing and all_required:
        return "invalid", "keys lost: %s" % ", ".join(missing[:4])
    if extra and unknown_is_error:
        return "invalid", "unknown keys: %s" % ", ".join(extra[:4])
    for k in fb:
        if k in fa:
            if type(fa[k]) is not type(fb[k]):
                return "invalid", "type of %s changed" % k
            if not value_ok(fb[k]):
                return "invalid", "%s not finite" % k
            if isinstance(fa[k], list) and isinstance(fb[k], list) and len(fa[k]) != len(fb[k]):
                return "doubtful", "length of %s changed" % k
    if missing or extra:
        return "doubtful", "keys changed: -%s +%s" % (missing[:3], extra[:3])
    gone = [k for k in fa if k not in fb and whole_entry_gone(k)]
    if gone and all(fa[k] == fb[k] for k in fb):
        return "valid", "whole list entries gone (%s): a smaller valid file" % gone[0].split(".")[0]
    return "doubtful", "a value changed"


# --------------------------------------------------------------------------
# ranges documented in docs/LIMITS.md and the comments of config/*.toml

TWO_PI = 2 * math.pi
# key -> (lo, lo_inclusive, hi, hi_inclusive, source)
DAEMON_RANGES = {
    "ik_loop.rate_hz": (50, True, 1000, True, "apprentice-daemon --help: --ik-rate-hz 50..=1000"),
    "ik_loop.stale_cycles": (1, True, 5, True, "daemon.toml: [1, 20 ms of cycles] at 250 Hz"),
    "ik_loop.joint_accel_limit_rad_s2": (0, False, 50, True, "daemon.toml (0, 50]"),
    "ik_loop.position_brake_accel_m_s2": (0, False, 10, True, "daemon.toml (0, 10]"),
    "ik_loop.orientation_brake_accel_rad_s2": (0, False, 50, True, "daemon.toml (0, 50]"),
    "ik_loop.fifo_priority": (0, True, 99, True, "the daemon's own message: 0..=99"),
    "task_loop.fifo_priority": (0, True, 79, True, "the daemon's own message: 0..=99 and below ik_loop's 80"),
    "task_loop.max_speed_m_s": (0, False, 2, True, "daemon.toml (0, 2]"),
    "task_loop.max_angular_speed_rad_s": (0, False, TWO_PI, True, "daemon.toml (0, 2 pi]"),
    "task_loop.arrival_timeout_s": (0, False, 60, True, "daemon.toml (0, 60]"),
    "task_loop.perception_max_age_s": (0, False, 0.13, True, "daemon.toml: at most 0.13 s"),
    "safety.workspace_min_m": (-2, True, 2, True, "daemon.toml [-2, 2] m"),
    "safety.workspace_max_m": (-2, True, 2, True, "daemon.toml [-2, 2] m"),
    "safety.setpoint_max_speed_m_s": (0, False, 2, True, "daemon.toml (0, 2]"),
    "safety.setpoint_max_angular_speed_rad_s": (0, False, 2 * TWO_PI, True, "daemon.toml (0, 4 pi]"),
    "safety.following_error_limit_rad": (0, False, 0.5, True, "daemon.toml (0, 0.5]"),
    "ssm.human_speed_bound_m_s": (0.1, True, 5, True, "daemon.toml [0.1, 5]"),
    "ssm.measured_velocity_sigma_max_m_s": (0, True, 2, True, "daemon.toml [0, 2]"),
    "ssm.sigma_factor": (0, True, 6, True, "daemon.toml [0, 6]"),
    "ssm.intrusion_distance_m": (0, True, 1, True, "daemon.toml [0, 1]"),
    "ssm.sensing_uncertainty_m": (0, True, 0.5, True, "daemon.toml [0, 0.5]"),
    "ssm.robot_uncertainty_m": (0, True, 0.5, True, "daemon.toml [0, 0.5]"),
    "ssm.robot_radius_m": (0, True, 0.5, True, "daemon.toml [0, 0.5]"),
    "ssm.link_radius_m": (0.03, True, 0.5, True, "daemon.toml [0.03, 0.5]"),
    "ssm.drive_latency_s": (0, True, 0.1, True, "daemon.toml [0, 0.1]"),
    "ssm.resume_margin_m": (0, True, 0.5, True, "daemon.toml [0, 0.5]"),
    "ssm.tracks_max_age_s": (0.02, True, 1, True, "daemon.toml [0.02, 1]"),
    "ssm.occlusion_radius_m": (0, True, 1, True, "daemon.toml [0, 1]"),
}
WORLD_RANGES = {
    "obstacle.speed_m_s": (0.1, True, 2.0, True, "world.toml: speed 0.1..2.0 m/s"),
    "colour_rgb": (0, True, 255, True, "world.toml: colours 0..255"),
    "wall_colour_rgb": (0, True, 255, True, "world.toml: colours 0..255"),
    "background_rgb": (0, True, 255, True, "world.toml: colours 0..255"),
    "arm.standstill_speed_m_s": (0.0001, True, 0.1, True, "world.toml: 0.0001..0.1 m/s"),
    "arm.link_radius_m": (0.03, True, 0.5, True, "world.toml [0.03, 0.5]"),
}
TASK_RANGES = {
    "tracker.classes.rgb": (0, True, 255, True, "an RGB colour, 0..255"),
}
LIFT_RANGES = {
    "learning.states": (3, True, 1001, True, "LIMITS.md: learning.states 3..=1001"),
    "experiment.iterations": (0, True, 1000000, True, "LIMITS.md: up to 1,000,000"),
}

NONNEG_WORDS = re.compile(
    r"_hz|_s$|_s2$|radius|size|height|width|_px|count|frames|steps|iterations|states|"
    r"capacity|tolerance|std|sigma|noise|uncertainty|latency|age|timeout|margin|distance|"
    r"speed|accel|limit|gain|dwell|period|length|jitter|area|samples|priority|cycles|"
    r"max_tracks|max_labels|rgb|colour|weight|scale|learning_rate|discount|window|pairs")
POSITIVE_WORDS = re.compile(r"rate_hz|period_s|dt_s|step_s|width_px|height_px|size_m|"
                            r"_per_step|max_tracks|max_labels|horizon_steps|samples_per_step|"
                            r"coarse_step|table_length")


def strip_index(key):
    return re.sub(r"\[\d+\]", "", key or "")


def range_for(key, ranges):
    k = strip_index(key)
    if k in ranges:
        return ranges[k]
    last = k.split(".")[-1]
    if last in ranges:
        return ranges[last]
    return None


def in_range(x, r):
    lo, loi, hi, hii, _ = r
    if x < lo or (x == lo and not loi):
        return False
    if x > hi or (x == hi and not hii):
        return False
    return True


def number_expect(key, new_text, seed_text, ranges):
    """Expectation for replacing the number seed_text of `key` by new_text."""
    seed_is_int = re.fullmatch(r"[-+]?\d+", seed_text) is not None
    low = new_text.lower()
    if low in ("nan", "+nan", "-nan", "inf", "+inf", "-inf"):
        return "invalid", "not finite"
    if new_text.startswith('"') or new_text in ("true", "false", "[]", "{}"):
        return "invalid", "wrong type (%s for a number)" % new_text
    try:
        x = float(new_text.replace("_", "")) if not low.startswith("0x") else float(int(low, 16))
    except ValueError:
        return "invalid", "not a TOML number"
    if seed_is_int and re.search(r"[.eE]", new_text) and not low.startswith("0x"):
        return "invalid", "wrong type (float for an integer key)"
    if seed_is_int and (x >= 2 ** 63 or x < -(2 ** 63)):
        return "invalid", "integer overflow"
    if math.isinf(x):
        return "invalid", "overflows to infinity"
    r = range_for(key, ranges)
    if r is not None:
        if in_range(x, r):
            return "valid", "within %s" % r[4]
        return "invalid", "outside %s" % r[4]
    last = strip_index(key).split(".")[-1]
    if x < 0 and NONNEG_WORDS.search(last):
        return "invalid", "negative %s" % last
    if x == 0 and POSITIVE_WORDS.search(last):
        return "invalid", "zero %s" % last
    if seed_is_int and x < 0 and re.search(r"seed|count|id$", last):
        return "invalid", "negative integer %s" % last
    if abs(x) >= 1e20:
        return "doubtful", "huge value without a documented range"
    if x <= 0 and NONNEG_WORDS.search(last):
        return "doubtful", "zero %s" % last
    return "doubtful", "value change without a documented range"


def replace_span(text, start, end, new):
    return text[:start] + new + text[end:]


def toml_replacements(seed_text):
    if re.fullmatch(r"[-+]?\d+", seed_text):
        return ["nan", "inf", "-inf", "-1", "0", "1.5", "9223372036854775808", "1e20",
                '"%s"' % seed_text, "true", "[]", "0x10"]
    return ["nan", "inf", "-inf", "1e308", "1e309", "-1.0", "0.0", "1e20", '"%s"' % seed_text,
            "true", "[]", "-0.0"]


class TomlKind:
    """Generic TOML mutations for a seed file."""

    def __init__(self, name, seed_path, ranges, all_required, unknown_is_error,
                 max_bytes, rng, optional=(), lists=()):
        self.name = name
        # Top-level lists of tables whose whole entries may be absent.
        self.lists = set(lists)
        # Keys (without indices) the reader documents as optional, with a
        # default: deleting one is a valid file.
        self.optional = set(optional)
        self.seed_path = seed_path
        with open(seed_path, "rb") as f:
            self.data = f.read()
        self.text = self.data.decode("utf-8")
        self.items = toml_scan(self.text)
        self.nums = [i for i in self.items if i["type"] == "num"]
        self.keys = [i for i in self.items if i["type"] == "key"]
        self.ranges = ranges
        self.all_required = all_required
        self.unknown_is_error = unknown_is_error
        self.max_bytes = max_bytes
        self.rng = rng

    def mut(self, text_or_bytes, desc, expect, why, key=None):
        data = text_or_bytes.encode("utf-8") if isinstance(text_or_bytes, str) else text_or_bytes
        needles = []
        if key:
            k = strip_index(key)
            needles += [key, k, k.split(".")[-1]]
        return {"data": data, "mutation": desc, "expect": expect, "why": why, "needles": needles}

    def number(self, item, new):
        expect, why = number_expect(item["key"], new, item["text"], self.ranges)
        t = replace_span(self.text, item["start"], item["end"], new)
        return self.mut(t, {"op": "number", "key": item["key"], "line": item["line"],
                            "from": item["text"], "to": new}, expect, why, item["key"])

    def set_key(self, key, new_value, expect, why):
        for it in self.keys:
            if it["key"] == key:
                t = replace_span(self.text, it["value_start"], it["value_end"], new_value)
                return self.mut(t, {"op": "set", "key": key, "line": it["line"],
                                    "to": new_value}, expect, why, key)
        raise KeyError(key)

    def random_numbers(self, n):
        out = []
        for _ in range(n):
            it = self.rng.choice(self.nums)
            new = self.rng.choice(toml_replacements(it["text"]))
            out.append(self.number(it, new))
        return out

    def ranged_boundaries(self):
        """Just outside and at each documented bound of every ranged key."""
        out = []
        seen = set()
        for it in self.nums:
            r = range_for(it["key"], self.ranges)
            k = strip_index(it["key"])
            if r is None or (k, it["line"]) in seen:
                continue
            if k in seen:
                continue
            seen.add(k)
            is_int = re.fullmatch(r"[-+]?\d+", it["text"]) is not None
            lo, loi, hi, hii, _ = r
            vals = []
            if is_int:
                vals += [str(int(lo) - 1 if loi else int(lo)), str(int(hi) + 1 if hii else int(hi))]
                vals += [str(int(hi))]
            else:
                eps = max(abs(hi - lo) * 1e-3, 1e-6)
                vals += [repr(float(lo - eps) if loi else float(lo)),
                         repr(float(hi + eps) if hii else float(hi)),
                         repr(float(hi) if hii else float(hi - eps))]
            for v in vals:
                out.append(self.number(it, v))
        return out

    def delete_key(self, it):
        t = self.text[:it["start"]] + self.text[it["end"]:]
        if it.get("multiline"):
            return None
        if strip_index(it["key"]) in self.optional:
            return self.mut(t, {"op": "delete_key", "key": it["key"], "line": it["line"]}, "valid",
                            "documented optional key (its default applies)")
        expect = "invalid" if self.all_required else "doubtful"
        return self.mut(t, {"op": "delete_key", "key": it["key"], "line": it["line"]}, expect,
                        "every key is required" if self.all_required else "optional?", it["key"])

    def rename_key(self, it):
        name = it["name"]
        t = self.text[:it["start"]] + self.text[it["start"]:it["end"]].replace(name, name + "x", 1) \
            + self.text[it["end"]:]
        expect = "invalid" if (self.all_required or self.unknown_is_error) else "doubtful"
        return self.mut(t, {"op": "rename_key", "key": it["key"], "to": name + "x",
                            "line": it["line"]}, expect, "typo in a key", it["key"])

    def extra_key(self):
        it = self.rng.choice([k for k in self.keys if not k.get("multiline")])
        line = "%sx_unknown = 1\n" % ""
        t = self.text[:it["start"]] + line + self.text[it["start"]:]
        expect = "invalid" if self.unknown_is_error else "doubtful"
        return self.mut(t, {"op": "extra_key", "before": it["key"], "line": it["line"]}, expect,
                        "unknown key" + (" (documented as an error)" if self.unknown_is_error else ""),
                        "x_unknown")

    def duplicate_key(self):
        it = self.rng.choice([k for k in self.keys if not k.get("multiline")])
        line = self.text[it["start"]:it["end"]]
        t = self.text[:it["end"]] + line + self.text[it["end"]:]
        return self.mut(t, {"op": "duplicate_key", "key": it["key"], "line": it["line"]},
                        "invalid", "duplicate key is not TOML", it["key"])

    def structural(self, n_trunc, n_flip):
        out = []
        L = len(self.data)
        for _ in range(n_trunc):
            cut = self.rng.randrange(1, L)
            d = self.data[:cut]
            expect, why = toml_semantic_expect(self.data, d, self.all_required,
                                               self.unknown_is_error, optional=self.optional,
                                               lists=self.lists)
            out.append({"data": d, "mutation": {"op": "truncate", "length": cut, "of": L},
                        "expect": expect, "why": why, "needles": []})
        for _ in range(n_flip):
            off = self.rng.randrange(L)
            bit = 1 << self.rng.randrange(8)
            d = bytearray(self.data)
            d[off] ^= bit
            d = bytes(d)
            expect, why = toml_semantic_expect(self.data, d, self.all_required,
                                               self.unknown_is_error, optional=self.optional,
                                               lists=self.lists)
            line = self.data[:off].count(b"\n") + 1
            out.append({"data": d, "mutation": {"op": "bitflip", "offset": off, "bit": bit,
                                                 "line": line},
                        "expect": expect, "why": why, "needles": []})
        return out

    def files(self):
        out = []
        out.append({"data": b"", "mutation": {"op": "empty"},
                    "expect": "invalid" if self.all_required else "doubtful",
                    "why": "empty file", "needles": []})
        pad = self.max_bytes + 1 - len(self.data)
        big = self.data + b"\n" + (b"# " + b"x" * 1021 + b"\n") * (pad // 1024 + 1)
        out.append({"data": big, "mutation": {"op": "oversize", "bytes": len(big),
                                               "limit": self.max_bytes},
                    "expect": "invalid", "why": "over the documented size limit", "needles": []})
        under = self.data + b"\n" + (b"# " + b"x" * 1021 + b"\n") * ((self.max_bytes - len(self.data)) // 1024 - 2)
        out.append({"data": under, "mutation": {"op": "just_under_size", "bytes": len(under),
                                                 "limit": self.max_bytes},
                    "expect": "valid", "why": "comments below the size limit", "needles": []})
        d = bytearray(self.data)
        i = self.data.find(b"=") + 2
        d[i:i] = b"\xff\xfe"
        out.append({"data": bytes(d), "mutation": {"op": "invalid_utf8", "offset": i},
                    "expect": "invalid", "why": "TOML must be UTF-8", "needles": []})
        it = self.rng.choice([k for k in self.keys if not k.get("multiline")])
        deep = replace_span(self.text, it["value_start"], it["value_end"], "[" * 20000 + "]" * 20000)
        out.append(self.mut(deep, {"op": "deep_array", "key": it["key"], "depth": 20000},
                            "invalid", "20000 nested arrays (wrong type)", it["key"]))
        out.append({"data": b"\xef\xbb\xbf" + self.data, "mutation": {"op": "utf8_bom"},
                    "expect": "doubtful", "why": "a BOM (TOML 1.0 does not allow it)",
                    "needles": []})
        out.append({"data": self.data.replace(b"\n", b"\r\n"), "mutation": {"op": "crlf"},
                    "expect": "valid", "why": "CRLF line ends are TOML", "needles": []})
        return out


# --------------------------------------------------------------------------
# URDF


def urdf_movable(data):
    try:
        root = ET.fromstring(data)
    except ET.ParseError:
        return None
    return sum(1 for j in root.iter("joint")
               if j.get("type") in ("revolute", "continuous", "prismatic"))


def rename_joints(root, names):
    """A copy of `root` with the one joint whose name is not in `names`
    renamed to the one name of `names` it lacks (unchanged otherwise): tells
    a pure joint rename from other damage."""
    import copy
    r = copy.deepcopy(root)
    old = {x.get("name") or "" for x in root.iter() if x.tag == "joint"}
    gone, added = sorted(old - set(names)), sorted(set(names) - old)
    if len(gone) == 1 and len(added) == 1:
        for x in r.iter():
            if x.tag == "joint" and x.get("name") == gone[0]:
                x.set("name", added[0])
    return r


def urdf_semantic_expect(orig, new):
    try:
        a = ET.fromstring(orig)
    except ET.ParseError:
        return "invalid", "seed does not parse"
    try:
        b = ET.fromstring(new)
    except ET.ParseError as e:
        return "invalid", "malformed XML (%s)" % str(e)[:60]

    def canon_el(e):
        return (e.tag, sorted(e.attrib.items()), (e.text or "").strip(),
                [canon_el(c) for c in e])
    if canon_el(a) == canon_el(b):
        return "valid", "same document (comment/whitespace changed)"
    if b.tag != "robot":
        return "invalid", "root element <%s>" % b.tag
    # Only link names are referenced (a joint's parent and child); a joint's
    # name is referenced nowhere in these URDFs, so renaming one is valid.
    names_a = sorted(x.get("name") or "" for x in a.iter() if x.tag == "link")
    names_b = sorted(x.get("name") or "" for x in b.iter() if x.tag == "link")
    if names_a != names_b:
        return "invalid", "a link name changed (parent/child references break)"
    joints_a = sorted(x.get("name") or "" for x in a.iter() if x.tag == "joint")
    joints_b = sorted(x.get("name") or "" for x in b.iter() if x.tag == "joint")
    if joints_a != joints_b and canon_el(rename_joints(a, joints_b)) == canon_el(b):
        return "valid", "a joint renamed (joint names are referenced nowhere)"
    for el in b.iter():
        for k, v in el.attrib.items():
            if k in ("xyz", "rpy", "lower", "upper", "velocity", "effort"):
                parts = v.split()
                try:
                    vals = [float(p) for p in parts]
                except ValueError:
                    return "invalid", "%s=%r not numbers" % (k, v)
                if not all(math.isfinite(x) for x in vals):
                    return "invalid", "%s=%r not finite" % (k, v)
                if k in ("xyz", "rpy") and len(vals) != 3:
                    return "invalid", "%s has %d numbers" % (k, len(vals))
    return "doubtful", "a value or tag changed"


def urdf_mutations(seed_name, data, rng, n_random, n_trunc, n_flip, structural):
    text = data.decode("utf-8")
    out = []

    def add(t, desc, expect, why, needles=()):
        b = t.encode("utf-8") if isinstance(t, str) else t
        out.append({"data": b, "mutation": desc, "expect": expect, "why": why,
                    "needles": list(needles)})

    joints = re.findall(r'<joint name="([^"]+)" type="([^"]+)">', text)
    links = re.findall(r'<link name="([^"]+)"/>', text)
    movable = [j for j, t in joints if t != "fixed"]
    # numbers in attributes
    attr_re = re.compile(r'(<(origin|axis|limit)\b[^>]*?)\b(xyz|rpy|lower|upper|velocity|effort)="([^"]*)"')
    attrs = list(attr_re.finditer(text))

    def joint_of(pos):
        js = [m for m in re.finditer(r'<joint name="([^"]+)"', text) if m.start() < pos]
        return js[-1].group(1) if js else None

    values = ["NaN", "nan", "inf", "-inf", "1e308", "1e20", "1e3", "-1", "0", "abc", "",
              "0x10", "1,5", "WHOLE:1 2", "WHOLE:1 2 3 4"]
    for _ in range(n_random):
        m = rng.choice(attrs)
        tag, attr, val = m.group(2), m.group(3), m.group(4)
        v = rng.choice(values)
        parts = val.split()
        if v.startswith("WHOLE:"):
            newval = v[6:]
            comp = None
        elif len(parts) > 1:
            comp = rng.randrange(len(parts))
            parts2 = list(parts)
            parts2[comp] = v
            newval = " ".join(p for p in parts2)
        else:
            comp = 0
            newval = v
        s, e = m.start(4), m.end(4)
        t = text[:s] + newval + text[e:]
        j = joint_of(m.start())
        expect, why = "doubtful", "value change"
        nums = newval.split()
        try:
            fl = [float(x) for x in nums]
            parse_ok = True
        except ValueError:
            parse_ok = False
        if v in ("NaN", "nan", "inf", "-inf"):
            expect, why = "invalid", "not finite"
        elif not parse_ok or v in ("abc", "0x10", "1,5"):
            expect, why = "invalid", "not a number"
        elif attr in ("xyz", "rpy") and tag == "origin" and len(nums) != 3:
            expect, why = "invalid", "%d numbers in a vector (LIMITS: three)" % len(nums)
        elif tag == "axis" and len(nums) != 3:
            expect, why = "invalid", "%d numbers in the axis" % len(nums)
        elif tag == "origin" and attr == "xyz" and any(abs(x) > 100 for x in fl):
            expect, why = "invalid", "origin beyond 100 m (LIMITS)"
        elif tag == "origin" and attr == "rpy" and any(abs(x) > 100 for x in fl):
            expect, why = "invalid", "origin beyond 100 rad (LIMITS)"
        elif tag == "origin":
            expect, why = "valid", "origin within the limits"
        elif tag == "axis":
            if all(x == 0 for x in fl):
                expect, why = "invalid", "zero axis"
            elif any(abs(x) >= 1e20 for x in fl):
                expect, why = "doubtful", "huge non-unit axis"
            else:
                n = math.sqrt(sum(x * x for x in fl))
                expect, why = ("valid", "unit axis") if abs(n - 1) < 1e-9 else ("doubtful", "non-unit axis")
        elif tag == "limit" and len(nums) != 1:
            expect, why = "invalid", "limit attribute with %d numbers" % len(nums)
        elif tag == "limit":
            lim = dict(re.findall(r'(lower|upper|velocity|effort)="([^"]*)"', m.group(0) + text[m.end():m.end() + 120].split("/>")[0]))
            lim[attr] = newval
            try:
                lo, hi = float(lim.get("lower", "0")), float(lim.get("upper", "0"))
                if lo > hi:
                    expect, why = "invalid", "lower > upper"
                elif attr in ("velocity", "effort") and fl[0] < 0:
                    expect, why = "doubtful", "negative %s limit" % attr
                elif attr in ("velocity",) and fl[0] == 0:
                    expect, why = "doubtful", "zero velocity limit"
                elif attr in ("lower", "upper") and abs(fl[0]) >= 1e20:
                    expect, why = "doubtful", "huge joint limit"
                else:
                    expect, why = "valid", "limit still ordered"
            except ValueError:
                expect, why = "invalid", "not a number"
        add(t, {"op": "attr", "joint": j, "element": tag, "attr": attr, "component": comp,
                "from": val, "to": newval}, expect, why, [j or "", tag, attr])

    L = len(data)
    for _ in range(n_trunc):
        cut = rng.randrange(1, L)
        d = data[:cut]
        expect, why = urdf_semantic_expect(data, d)
        add(d, {"op": "truncate", "length": cut, "of": L}, expect, why)
    for _ in range(n_flip):
        off = rng.randrange(L)
        bit = 1 << rng.randrange(8)
        d = bytearray(data)
        d[off] ^= bit
        d = bytes(d)
        expect, why = urdf_semantic_expect(data, d)
        add(d, {"op": "bitflip", "offset": off, "bit": bit,
                "line": data[:off].count(b"\n") + 1}, expect, why)
    if not structural:
        return out

    j0 = movable[1]
    root_link = links[0]
    add(text.replace("<robot ", "<robto ", 1).replace("</robot>", "</robto>"),
        {"op": "root_renamed", "to": "robto"}, "invalid", "wrong root element (LIMITS: <robot>)", ["robto", "robot"])
    add(text.replace("<robot ", "<sdf ", 1).replace("</robot>", "</sdf>"),
        {"op": "root_renamed", "to": "sdf"}, "invalid", "wrong root element", ["sdf", "robot"])
    add(text.replace("</robot>", ""), {"op": "no_closing_root"}, "invalid", "malformed XML", [])
    add(text + "<robot name=\"second\"/>\n", {"op": "second_root"}, "invalid", "two root elements", [])
    add(text.replace('type="revolute">', 'type="revolute>', 1), {"op": "unclosed_quote"},
        "invalid", "malformed XML", [])
    add(text.replace("<limit ", "<limit lower=\"0\" ", 1), {"op": "duplicate_attribute"},
        "invalid", "duplicate attribute is malformed XML", [])
    # tree structure
    m = re.search(r'(<joint name="%s"[\s\S]*?<parent link=")([^"]+)(")' % re.escape(j0), text)
    add(text[:m.start(2)] + "no_such_link" + text[m.end(2):],
        {"op": "parent_missing", "joint": j0}, "invalid", "parent link does not exist", [j0, "no_such_link"])
    m = re.search(r'(<joint name="%s"[\s\S]*?<child link=")([^"]+)(")' % re.escape(j0), text)
    add(text[:m.start(2)] + "no_such_link" + text[m.end(2):],
        {"op": "child_missing", "joint": j0}, "invalid", "child link does not exist", [j0, "no_such_link"])
    add(text[:m.start(2)] + root_link + text[m.end(2):],
        {"op": "cycle", "joint": j0, "child": root_link}, "invalid", "child is the root link (cycle)",
        [j0, root_link])
    jm = re.search(r'  <joint name="%s"[\s\S]*?</joint>\n' % re.escape(j0), text)
    add(text[:jm.end()] + jm.group(0) + text[jm.end():],
        {"op": "duplicate_joint", "joint": j0}, "invalid", "duplicate joint name", [j0])
    add(text[:jm.start()] + text[jm.end():], {"op": "remove_joint", "joint": j0},
        "invalid", "a link without a parent joint: two roots", [j0])
    add(text.replace('<link name="%s"/>' % links[2], "", 1), {"op": "remove_link", "link": links[2]},
        "invalid", "a joint names a missing link", [links[2]])
    add(text.replace('<link name="%s"/>' % links[2], '<link name="%s"/><link name="%s"/>' % (links[2], links[2]), 1),
        {"op": "duplicate_link", "link": links[2]}, "invalid", "duplicate link name", [links[2]])
    add(text.replace('<joint name="%s" type="revolute">' % j0, '<joint name="%s" type="revolutex">' % j0),
        {"op": "joint_type", "joint": j0, "to": "revolutex"}, "invalid", "unknown joint type", [j0, "revolutex"])
    add(text.replace('<joint name="%s" type="revolute">' % j0, '<joint name="%s" type="continuous">' % j0),
        {"op": "joint_type", "joint": j0, "to": "continuous"}, "valid", "continuous joint", [j0])
    add(text.replace('<joint name="%s" type="revolute">' % j0, '<joint name="%s" type="prismatic">' % j0),
        {"op": "joint_type", "joint": j0, "to": "prismatic"}, "valid", "prismatic joint", [j0])
    add(text.replace('<joint name="%s" type="revolute">' % j0, '<joint name="%s" type="floating">' % j0),
        {"op": "joint_type", "joint": j0, "to": "floating"}, "doubtful", "floating joint (kinematics?)", [j0, "floating"])
    add(text.replace('<joint name="%s" type="revolute">' % j0, '<joint name="%s">' % j0),
        {"op": "joint_type_missing", "joint": j0}, "invalid", "a joint without type", [j0, "type"])
    lm = re.search(r'(<joint name="%s"[\s\S]*?)(\s*<limit [^>]*/>)' % re.escape(j0), text)
    add(text[:lm.start(2)] + text[lm.end(2):], {"op": "limit_missing", "joint": j0},
        "invalid", "URDF requires <limit> on revolute joints", [j0, "limit"])
    am = re.search(r'(<joint name="%s"[\s\S]*?)(\s*<axis [^>]*/>)' % re.escape(j0), text)
    add(text[:am.start(2)] + text[am.end(2):], {"op": "axis_missing", "joint": j0},
        "valid", "URDF default axis 1 0 0", [j0])
    om = re.search(r'(<joint name="%s"[\s\S]*?)(\s*<origin [^>]*/>)' % re.escape(j0), text)
    add(text[:om.start(2)] + text[om.end(2):], {"op": "origin_missing", "joint": j0},
        "valid", "URDF default identity origin", [j0])
    # nesting, size, encoding
    ins = text.index("<link ")
    add(text[:ins] + "<g>" * 33 + "</g>" * 33 + "\n  " + text[ins:], {"op": "nesting", "levels": 34},
        "invalid", "34 levels of nesting (LIMITS: 32)", [])
    add(text[:ins] + "<g>" * 20000 + "</g>" * 20000 + "\n  " + text[ins:], {"op": "nesting", "levels": 20001},
        "invalid", "20001 levels of nesting (LIMITS: 32)", [])
    add(text[:ins] + "<g>" * 10 + "</g>" * 10 + "\n  " + text[ins:], {"op": "nesting", "levels": 11},
        "doubtful", "11 levels of an unknown element", [])
    limit = 4 * 1024 * 1024
    pad = "<!--" + "x" * (limit + 10 - len(data)) + "-->\n"
    add(text.replace("<robot ", pad + "<robot ", 1), {"op": "oversize", "bytes": len(data) + len(pad)},
        "invalid", "over 4 MiB (LIMITS)", [])
    add(b"", {"op": "empty"}, "invalid", "empty file", [])
    add(b'<?xml version="1.0"?>\n', {"op": "declaration_only"}, "invalid", "no root element", [])
    add(b"\xef\xbb\xbf" + data, {"op": "utf8_bom"}, "valid", "a BOM is allowed in XML", [])
    b2 = data.replace(b'name="%s"' % j0.encode(), b'name="%s\xff"' % j0.encode(), 1)
    add(b2, {"op": "invalid_utf8", "joint": j0}, "invalid", "not UTF-8", [j0])
    laughs = ('<?xml version="1.0"?>\n<!DOCTYPE robot [\n <!ENTITY a "aaaaaaaaaa">\n'
              + "".join(' <!ENTITY %s "%s">\n' % (chr(ord("b") + i), ("&%s;" % chr(ord("a") + i)) * 10)
                        for i in range(8))
              + ']>\n')
    body = text.split("?>", 1)[1]
    add(laughs + body.replace('<robot name="%s">' % seed_name, '<robot name="&i;">', 1),
        {"op": "entity_expansion", "levels": 9}, "doubtful", "billion-laughs entities (10^9 bytes)", [])
    xxe = '<?xml version="1.0"?>\n<!DOCTYPE robot [ <!ENTITY x SYSTEM "file:///etc/hostname"> ]>\n'
    add(xxe + body.replace('<robot name="%s">' % seed_name, '<robot name="&x;">', 1),
        {"op": "external_entity"}, "doubtful", "external entity (must not be read)", [])
    # long chains
    last_link = links[-1]
    chain = []
    for i in range(20000):
        chain.append('  <link name="x%d"/>\n  <joint name="xj%d" type="fixed"><origin xyz="0 0 0" rpy="0 0 0"/>'
                     '<parent link="%s"/><child link="x%d"/></joint>\n' % (i, i, last_link if i == 0 else "x%d" % (i - 1), i))
    add(text.replace("</robot>", "".join(chain) + "</robot>"), {"op": "long_fixed_chain", "joints": 20000},
        "doubtful", "20000 fixed joints after the flange (within 4 MiB)", [])
    return out


# --------------------------------------------------------------------------
# CSV


def parse_floats(row):
    try:
        v = [float(x) for x in row]
    except ValueError:
        return None
    return v


def demo_semantic_expect(orig_rows, new_text, ncols_ok, time_col=True):
    """Judges a structural mutation of a demonstration CSV."""
    lines = [l for l in new_text.splitlines() if l.strip() and not l.lstrip().startswith("#")]
    if not lines:
        return "invalid", "no rows"
    header = lines[0]
    orig_header = orig_rows[0]
    if header != orig_header:
        return "invalid" if not re.fullmatch(r"[\w,]+", header) else "doubtful", "header changed"
    prev = -math.inf
    for l in lines[1:]:
        cells = l.split(",")
        if len(cells) not in ncols_ok:
            return "invalid", "row with %d cells" % len(cells)
        v = parse_floats(cells)
        if v is None:
            return "invalid", "a cell is not a number"
        if not all(math.isfinite(x) for x in v):
            return "invalid", "a cell is not finite"
        if time_col and v[0] <= prev:
            return "invalid", "time not increasing"
        prev = v[0]
    if len(lines) - 1 == len(orig_rows) - 1 and new_text.strip() == "\n".join(orig_rows).strip():
        return "valid", "same rows"
    return "doubtful", "values changed"


def csv_mutations(data, rng, n_cells, n_trunc, n_flip, ncols_ok, time_col=True, comment_lines=()):
    text = data.decode("utf-8")
    lines = text.splitlines()
    comments = [l for l in lines if l.startswith("#")]
    rows = [l for l in lines if l and not l.startswith("#")]
    header, body = rows[0], rows[1:]
    cols = header.split(",")
    pre = "".join(c + "\n" for c in comments)
    out = []

    def build(hdr, rws):
        return (pre + hdr + "\n" + "".join(r + "\n" for r in rws)).encode("utf-8")

    def add(d, desc, expect, why, needles=()):
        out.append({"data": d, "mutation": desc, "expect": expect, "why": why,
                    "needles": list(needles)})

    cell_values = ["NaN", "inf", "-inf", "1e308", "-1", "0", "1e20", "", "0x10", "abc", "1e400"]
    for _ in range(n_cells):
        r = rng.randrange(len(body))
        c = rng.randrange(len(cols))
        v = rng.choice(cell_values)
        cells = body[r].split(",")
        old = cells[c]
        cells[c] = v
        nb = list(body)
        nb[r] = ",".join(cells)
        line_no = len(comments) + 2 + r
        if v in ("NaN", "inf", "-inf", "", "0x10", "abc", "1e400"):
            expect, why = "invalid", "not a finite number"
        elif time_col and c == 0:
            t = float(v)
            prev = float(body[r - 1].split(",")[0]) if r > 0 else -math.inf
            nxt = float(body[r + 1].split(",")[0]) if r + 1 < len(body) else math.inf
            if not (prev < t < nxt):
                expect, why = "invalid", "time not increasing"
            else:
                expect, why = "doubtful", "time still increasing (gap)"
        elif abs(float(v)) >= 1e20:
            expect, why = "doubtful", "a coordinate of %s m" % v
        else:
            expect, why = "doubtful", "a plausible value change"
        add(build(header, nb), {"op": "cell", "line": line_no, "column": c + 1, "column_name": cols[c],
                                "from": old, "to": v}, expect, why,
            ["line %d" % line_no, cols[c], "column %d" % (c + 1)])
    L = len(data)
    for _ in range(n_trunc):
        cut = rng.randrange(len(pre) + len(header) + 2, L)
        d = data[:cut]
        expect, why = demo_semantic_expect(rows, d.decode("utf-8", "replace"), ncols_ok, time_col)
        if d.endswith(b"\n") and expect == "doubtful":
            expect, why = "valid", "truncated at a line end: fewer rows"
        add(d, {"op": "truncate", "length": cut, "of": L}, expect, why)
    for _ in range(n_flip):
        off = rng.randrange(len(pre), L)
        bit = 1 << rng.randrange(8)
        d = bytearray(data)
        d[off] ^= bit
        d = bytes(d)
        try:
            t = d.decode("utf-8")
            expect, why = demo_semantic_expect(rows, t, ncols_ok, time_col)
        except UnicodeDecodeError:
            expect, why = "invalid", "not UTF-8"
        add(d, {"op": "bitflip", "offset": off, "bit": bit,
                "line": data[:off].count(b"\n") + 1}, expect, why)
    # structure
    r = len(body) // 2
    nb = list(body)
    nb[r], nb[r + 1] = nb[r + 1], nb[r]
    if time_col:
        add(build(header, nb), {"op": "swap_rows", "line": len(comments) + 2 + r}, "invalid",
            "time goes backwards", ["line %d" % (len(comments) + 2 + r), "line %d" % (len(comments) + 3 + r)])
        nb = list(body)
        nb.insert(r, body[r])
        add(build(header, nb), {"op": "duplicate_row", "line": len(comments) + 2 + r}, "invalid",
            "repeated time stamp", ["line %d" % (len(comments) + 3 + r)])
    nb = list(body)
    nb[r] = ",".join(nb[r].split(",")[:-1])
    add(build(header, nb), {"op": "missing_cell", "line": len(comments) + 2 + r}, "invalid",
        "a row with a cell missing", ["line %d" % (len(comments) + 2 + r)])
    nb = list(body)
    nb[r] = nb[r] + ",0.5"
    add(build(header, nb), {"op": "extra_cell", "line": len(comments) + 2 + r}, "invalid",
        "a row with an extra cell", ["line %d" % (len(comments) + 2 + r)])
    add(build(header, []), {"op": "header_only"}, "invalid", "no samples", [])
    add(build(header, body[:1]), {"op": "one_row"}, "doubtful", "one sample", [])
    add(build(header, body[:2]), {"op": "two_rows"}, "doubtful", "two samples", [])
    add((pre + "".join(r + "\n" for r in body)).encode(), {"op": "no_header"}, "doubtful",
        "header removed", [])
    hs = header.split(",")
    hs[1], hs[2] = hs[2], hs[1]
    # Columns are taken by name (documented for every CSV reader): two
    # names swapped is another well-formed file, which no reader can tell
    # from the original (rounds 4-6 judged these by hand as non-findings).
    add(build(",".join(hs), body), {"op": "header_columns_swapped"}, "valid",
        "columns are taken by name: another well-formed file", [])
    add(build(header.replace(cols[-1], cols[-1] + "x"), body), {"op": "header_renamed"},
        "invalid", "unknown column name", [cols[-1] + "x"])
    add(b"", {"op": "empty"}, "invalid", "empty file", [])
    add(data.replace(b"\n", b"\r\n"), {"op": "crlf"}, "valid", "CRLF line ends", [])
    add(b"\xef\xbb\xbf" + data, {"op": "utf8_bom"}, "doubtful", "a BOM", [])
    add(data.replace(b",", b";"), {"op": "semicolons"}, "invalid", "wrong separator", [])
    add(data.replace(b",", b", "), {"op": "spaces_after_commas"}, "doubtful", "spaces after separators", [])
    d = bytearray(data)
    i = len(pre) + len(header) + 3
    d[i:i] = b"\xff"
    add(bytes(d), {"op": "invalid_utf8", "line": len(comments) + 2}, "invalid", "not UTF-8", [])
    return out


# --------------------------------------------------------------------------
# MCAP


MCAP_MAGIC = b"\x89MCAP0\r\n"
OPNAMES = {1: "header", 2: "footer", 3: "schema", 4: "channel", 5: "message", 6: "chunk",
           7: "message_index", 8: "chunk_index", 9: "attachment", 10: "attachment_index",
           11: "statistics", 12: "metadata", 13: "metadata_index", 14: "summary_offset",
           15: "data_end"}


def mcap_records(path):
    """Top-level records: list of (offset, opcode, length)."""
    recs = []
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if f.read(8) != MCAP_MAGIC:
            raise ValueError("%s: not MCAP" % path)
        pos = 8
        while pos < size - 8:
            f.seek(pos)
            h = f.read(9)
            if len(h) < 9:
                break
            op, ln = h[0], struct.unpack("<Q", h[1:])[0]
            recs.append((pos, op, ln))
            pos += 9 + ln
    return recs


def read_at(path, off, n):
    with open(path, "rb") as f:
        f.seek(off)
        return f.read(n)


def mcap_length_fields(path, recs):
    """(description, offset, width) of length fields outside compressed data."""
    fields = []
    size = os.path.getsize(path)
    first = {}
    for r in recs:
        first.setdefault(r[1], r)
    chunks = [r for r in recs if r[1] == 6]
    for op, r in sorted(first.items()):
        fields.append(("%s record length (record at %d)" % (OPNAMES.get(op, op), r[0]), r[0] + 1, 8))
    if len(chunks) > 2:
        mid = chunks[len(chunks) // 2]
        fields.append(("chunk record length (middle chunk at %d)" % mid[0], mid[0] + 1, 8))
        fields.append(("chunk uncompressed_size (middle chunk at %d)" % mid[0], mid[0] + 9 + 16, 8))
    c = chunks[0]
    b = c[0] + 9
    fields.append(("chunk uncompressed_size (first chunk at %d)" % c[0], b + 16, 8))
    cl = struct.unpack("<I", read_at(path, b + 28, 4))[0]
    fields.append(("chunk compression string length (first chunk at %d)" % c[0], b + 28, 4))
    fields.append(("chunk records byte length (first chunk at %d)" % c[0], b + 32 + cl, 8))
    if 12 in first:
        m = first[12][0] + 9
        nl = struct.unpack("<I", read_at(path, m, 4))[0]
        fields.append(("metadata name length (record at %d)" % first[12][0], m, 4))
        fields.append(("metadata map byte length (record at %d)" % first[12][0], m + 4 + nl, 4))
        fields.append(("metadata first key length (record at %d)" % first[12][0], m + 8 + nl, 4))
    if 9 in first:
        a = first[9][0] + 9
        nl = struct.unpack("<I", read_at(path, a + 16, 4))[0]
        fields.append(("attachment name length (record at %d)" % first[9][0], a + 16, 4))
        ml = struct.unpack("<I", read_at(path, a + 20 + nl, 4))[0]
        fields.append(("attachment media type length (record at %d)" % first[9][0], a + 20 + nl, 4))
        fields.append(("attachment data length (record at %d)" % first[9][0], a + 24 + nl + ml, 8))
    if 3 in first:
        s = first[3][0] + 9
        nl = struct.unpack("<I", read_at(path, s + 2, 4))[0]
        fields.append(("schema name length (summary record at %d)" % first[3][0], s + 2, 4))
        el = struct.unpack("<I", read_at(path, s + 6 + nl, 4))[0]
        fields.append(("schema data length (summary record at %d)" % first[3][0], s + 10 + nl + el, 4))
    if 4 in first:
        ch = first[4][0] + 9
        fields.append(("channel topic length (summary record at %d)" % first[4][0], ch + 4, 4))
    if 7 in first:
        fields.append(("message index records byte length (record at %d)" % first[7][0], first[7][0] + 9 + 2, 4))
    if 8 in first:
        ci = first[8][0] + 9
        fields.append(("chunk index chunk_start_offset (record at %d)" % first[8][0], ci + 16, 8))
        fields.append(("chunk index message_index_offsets map length (record at %d)" % first[8][0], ci + 32, 4))
    if 2 in first:
        fields.append(("footer summary_start (record at %d)" % first[2][0], first[2][0] + 9, 8))
    return fields


def region_of(recs, off):
    for (p, op, ln) in reversed(recs):
        if p <= off:
            if off < p + 9 + ln:
                part = "opcode" if off == p else ("length" if off < p + 9 else "body")
                return "%s at %d (%s)" % (OPNAMES.get(op, op), p, part)
            break
    if off < 8:
        return "leading magic"
    return "trailing magic"


# --------------------------------------------------------------------------
# the round


class Round:
    def __init__(self, args):
        self.args = args
        self.bin = args.bin_dir
        self.work = args.work_dir
        self.cases_dir = args.cases_dir
        os.makedirs(self.work, exist_ok=True)
        os.makedirs(self.cases_dir, exist_ok=True)
        self.out = open(args.out, "w")
        self.n = 0
        self.counts = {}
        self.t0 = now()
        self.prefixes = set()
        self.kept_mcap_copies = 0
        self.protected = set()
        # a snapshot of the seed files (the tree is edited concurrently)
        self.root = os.path.join(self.work, "seedroot")
        shutil.rmtree(self.root, ignore_errors=True)
        for rel in ("config", "robots", "clients/cli/models", "clients/learner/samples"):
            shutil.copytree(os.path.join(ROOT, rel), os.path.join(self.root, rel))
        self.seed_sha = {}
        for dp, _, fs in os.walk(self.root):
            for fn in fs:
                full = os.path.join(dp, fn)
                self.seed_sha[os.path.relpath(full, self.root)] = sha256_file(full)[:16]
        self.relaxed_cfg = os.path.join(self.work, "relaxed_daemon.toml")
        with open(os.path.join(self.root, "config", "daemon.toml")) as f:
            t = f.read()
        t = t.replace("stale_cycles = 3", "stale_cycles = 50", 1).replace("relaxed = false", "relaxed = true", 1)
        with open(self.relaxed_cfg, "w") as f:
            f.write(t)

    def b(self, name):
        return os.path.join(self.bin, name)

    def prefix(self, tag):
        p = "%s%s%d_" % (PREFIX_ROOT, tag, self.n)
        self.prefixes.add(p)
        return p

    def emit(self, rec):
        self.out.write(json.dumps(rec, sort_keys=False) + "\n")
        self.out.flush()

    def case(self, kind, reader, argv_fn, m, files_name=None, grace=None, extra=None,
             after=None, keep_fn=None, cwd=None):
        """Runs one case. m: mutation dict with data, mutation, expect, why,
        needles. argv_fn(case_dir, input_path) -> argv."""
        self.n += 1
        cid = "%s-%04d" % (kind, self.n)
        cdir = os.path.join(self.work, cid)
        os.makedirs(cdir, exist_ok=True)
        path = None
        if files_name is not None:
            path = os.path.join(cdir, files_name)
            with open(path, "wb") as f:
                f.write(m["data"])
        argv = argv_fn(cdir, path)
        case = {"expect": m["expect"], "needles": list(m.get("needles", [])) + ([path, os.path.basename(path)] if path else []),
                "mcap": m.get("mcap", False), "accept_re": m.get("accept_re")}
        if extra:
            case.update(extra)
        res = run_cmd(argv, grace=grace, cwd=cwd)
        klass, notes = classify(case, res, baseline_nonfinite=m.get("baseline_nonfinite", False))
        if after:
            after(cdir)
        kill_prefix_processes(PREFIX_ROOT, self.protected)
        kept = None
        nonclean = klass in ("panic", "hang", "silent_acceptance", "error_without_location",
                             "accepted_doubtful") or "a valid mutation was refused" in notes
        if nonclean:
            dest = os.path.join(self.cases_dir, cid)
            if keep_fn:
                kept = keep_fn(dest, klass)
            elif path:
                shutil.rmtree(dest, ignore_errors=True)
                os.makedirs(dest, exist_ok=True)
                shutil.copy(path, dest)
                kept = os.path.join(dest, os.path.basename(path))
            if kept:
                with open(os.path.join(dest, "case.json"), "w") as f:
                    json.dump({"id": cid, "cmd": argv, "mutation": m["mutation"]}, f, indent=1)
        shutil.rmtree(cdir, ignore_errors=True)
        rec = {
            "id": cid, "kind": kind, "reader": reader,
            "cmd": ["nice", "-n", "10"] + [str(a) for a in argv],
            "mutation": m["mutation"], "expect": m["expect"], "why": m["why"],
            "class": klass, "notes": notes, "rc": res["rc"], "state": res["state"],
            "elapsed_s": res["elapsed_s"],
            "location_hits": case.get("_location_hits", []),
            "location_beyond_path": case.get("_precise"),
            "stderr_excerpt": excerpt(res["stderr"]), "stdout_excerpt": excerpt(res["stdout"], 600),
            "kept": kept,
        }
        self.emit(rec)
        key = (kind, klass)
        self.counts[key] = self.counts.get(key, 0) + 1
        if klass in ("panic", "hang", "silent_acceptance", "error_without_location"):
            print("[%6.0fs] %s %s %s: %s" % (now() - self.t0, cid, klass, reader,
                                             json.dumps(m["mutation"])[:150]), flush=True)
        return rec

    # ---------------------------------------------------------------- kinds

    def kind_urdf(self, rng):
        A = self.b("apprentice")
        for seed_name, nq, xyz in (("panda", 7, "0.4,0.1,0.4"), ("ur5", 6, "0.3,0.1,0.4")):
            with open(os.path.join(self.root, "robots", seed_name + ".urdf"), "rb") as f:
                data = f.read()
            ms = [{"data": data, "mutation": {"op": "none", "seed": seed_name}, "expect": "valid",
                   "why": "baseline", "needles": []}]
            ms += urdf_mutations(seed_name, data, rng, n_random=30 if seed_name == "panda" else 20,
                                 n_trunc=5, n_flip=8, structural=(seed_name == "panda"))
            for m in ms:
                m["mutation"]["seed"] = "robots/%s.urdf" % seed_name
                n = urdf_movable(m["data"]) or nq
                q = ",".join(["0.1"] * n)
                self.case("urdf", "apprentice kin fk",
                          lambda d, p: [A, "--bus-prefix", self.prefix("k"), "kin", "fk",
                                        "--robot", p, "--q", q], m, files_name="robot.urdf")
                self.case("urdf", "apprentice kin ik",
                          lambda d, p: [A, "--bus-prefix", self.prefix("k"), "kin", "ik",
                                        "--robot", p, "--xyz", xyz], dict(m, accept_re=r"unreachable: IK target"),
                          files_name="robot.urdf")
        # --robot names that are not robots
        for arg, why in (("pandaa", "unknown robot"), ("/nonexistent/robot.urdf", "missing file"),
                         ("DIR", "a directory"), ("CSV", "a CSV file named .urdf")):
            m = {"data": b"t_s,x_m\n0,1\n", "mutation": {"op": "robot_arg", "to": arg},
                 "expect": "invalid", "why": why, "needles": ["pandaa", "/nonexistent/robot.urdf"]}

            def argv(d, p, arg=arg):
                r = {"DIR": d, "CSV": p}.get(arg, arg)
                return [A, "--bus-prefix", self.prefix("k"), "kin", "fk", "--robot", r, "--q", "0,0,0,-1,0,1,0"]
            self.case("urdf", "apprentice kin fk", argv, m, files_name="notarobot.urdf",
                      extra={"needles": ["pandaa", "/nonexistent/robot.urdf", self.work]})

    def kind_robot_flag(self, rng):
        """URDF through the long-running readers' --robot."""
        with open(os.path.join(self.root, "robots", "panda.urdf"), "rb") as f:
            data = f.read()
        t = data.decode()
        bad = [
            (t.replace('xyz="0 0 0.333"', 'xyz="0 NaN 0.333"', 1), "origin NaN", ["panda_joint1", "origin", "xyz"]),
            (t.replace("</robot>", ""), "malformed XML", []),
            (t.replace("<robot ", "<robto ", 1).replace("</robot>", "</robto>"), "wrong root", ["robto"]),
            (t.replace('<parent link="panda_link3"/>', '<parent link="nope"/>', 1), "parent missing", ["nope"]),
        ]
        readers = [
            ("apprentice-daemon --robot", lambda d, p: [self.b("apprentice-daemon"), "--no-rt", "--bus-prefix", self.prefix("rf"), "--robot", p]),
            ("apprentice-sim-servo --robot", lambda d, p: [self.b("apprentice-sim-servo"), "--bus-prefix", self.prefix("rf"), "--robot", p]),
            ("apprentice-sim-world --robot", lambda d, p: [self.b("apprentice-sim-world"), "--bus-prefix", self.prefix("rf"), "--robot", p]),
            ("apprentice-recorder --robot", lambda d, p: [self.b("apprentice-recorder"), "--bus-prefix", self.prefix("rf"), "-o", os.path.join(d, "r.mcap"), "--force", "--duration", "1", "--robot", p]),
            ("apprentice demo reach --robot", lambda d, p: [self.b("apprentice"), "--bus-prefix", self.prefix("rf"), "demo", "reach", "--no-rt", "--config", self.relaxed_cfg, "--robot", p]),
        ]
        for name, fn in readers:
            for txt, why, needles in bad:
                m = {"data": txt.encode(), "mutation": {"op": "robot_file", "what": why},
                     "expect": "invalid", "why": why, "needles": needles}
                self.case("robot_flag", name, fn, m, files_name="robot.urdf", grace=3.0)
            m = {"data": data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}
            self.case("robot_flag", name, fn, m, files_name="robot.urdf", grace=3.0)

    def kind_daemon_config(self, rng):
        seed = os.path.join(self.root, "config", "daemon.toml")
        K = TomlKind("daemon", seed, DAEMON_RANGES, all_required=True, unknown_is_error=False,
                     max_bytes=1024 * 1024, rng=rng)
        ms = [{"data": K.data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
        ms += K.ranged_boundaries()
        ms += K.random_numbers(14)
        for it in rng.sample(K.keys, 4):
            d = K.delete_key(it)
            if d:
                ms.append(d)
        ms += [K.rename_key(rng.choice(K.keys)), K.extra_key(), K.duplicate_key()]
        ms.append(K.set_key("safety.workspace_min_m", "[0.9, 0.9, 1.2]", "invalid",
                            "workspace min above max (empty box)"))
        ms.append(K.set_key("safety.workspace_max_m", "[0.9, 0.9]", "invalid", "two numbers for a 3-vector"))
        ms.append(K.set_key("safety.workspace_max_m", "[0.9, 0.9, 1.2, 1.0]", "invalid", "four numbers for a 3-vector"))
        ms.append(K.set_key("robot", '"pandaa"', "invalid", "unknown robot"))
        ms.append(K.set_key("robot", '"ur5"', "valid", "built-in robot"))
        ms.append(K.set_key("robot", '"/nonexistent/x.urdf"', "invalid", "missing URDF"))
        ms.append(K.set_key("robot", "1", "invalid", "wrong type"))
        ms.append(K.set_key("ik_loop.cpu_affinity", "[99]", "doubtful", "CPU 99 does not exist (2 CPUs)"))
        ms.append(K.set_key("ik_loop.cpu_affinity", "[-1]", "invalid", "negative CPU index"))
        ms.append(K.set_key("ik_loop.cpu_affinity", "[]", "doubtful", "no CPU"))
        ms.append(K.set_key("ik_loop.lock_memory", '"true"', "invalid", "wrong type"))
        ms.append(K.set_key("ssm.enabled", "false", "invalid", "ssm off without [simulation] relaxed"))
        ms.append(K.set_key("ssm.enabled", "0", "invalid", "wrong type"))
        ms.append(K.set_key("simulation.relaxed", '"yes"', "invalid", "wrong type"))
        ms.append(K.set_key("status_rate_hz", "0", "invalid", "zero status rate"))
        ms.append(K.set_key("task_loop.rate_hz", "0", "invalid", "zero task rate"))
        ms.append(K.set_key("task_loop.rate_hz", "100000", "doubtful", "task loop faster than the IK loop"))
        ms.append(K.set_key("ik_loop.position_gain_1_s", "-50.0", "invalid", "negative gain"))
        ms.append(K.set_key("task_loop.arrival_position_tolerance_m", "-0.0005", "invalid", "negative tolerance"))
        ms.append(K.set_key("safety.joint_limit_margin_rad", "-0.01", "invalid", "negative margin"))
        ms.append(K.set_key("safety.joint_limit_margin_rad", "10.0", "doubtful", "margin wider than the joint ranges"))
        # with [simulation] relaxed = true
        rt = K.text.replace("relaxed = false", "relaxed = true", 1)
        for v, exp, why in (("250", "valid", "1 s of cycles with relaxed"), ("251", "invalid", "beyond 1 s even relaxed"),
                            ("4294967296", "invalid", "u32 overflow")):
            t = rt.replace("stale_cycles = 3", "stale_cycles = " + v, 1)
            ms.append({"data": t.encode(), "mutation": {"op": "set", "key": "ik_loop.stale_cycles", "to": v,
                                                        "with": "[simulation] relaxed = true"},
                       "expect": exp, "why": why, "needles": ["stale_cycles", "ik_loop.stale_cycles"]})
        t = rt.replace("enabled = true", "enabled = false", 1)
        ms.append({"data": t.encode(), "mutation": {"op": "set", "key": "ssm.enabled", "to": "false",
                                                    "with": "[simulation] relaxed = true"},
                   "expect": "valid", "why": "allowed relaxed", "needles": ["ssm.enabled"]})
        ms += K.structural(4, 8)
        ms += K.files()
        D = self.b("apprentice-daemon")
        for m in ms:
            m["mutation"]["seed"] = "config/daemon.toml"
            self.case("daemon_config", "apprentice-daemon --config",
                      lambda d, p: [D, "--no-rt", "--bus-prefix", self.prefix("dc"), "--config", p],
                      m, files_name="daemon.toml", grace=2.5)
        # the same reader in replay --reexecute --daemon-config (a subset)
        if self.args.recording and "reexecute_config" in self.kinds:
            sub = [m for m in ms if m["mutation"]["op"] in ("none", "number", "set", "delete_key", "empty", "truncate")]
            sub = sub[:1] + rng.sample(sub[1:], min(14, len(sub) - 1))
            A = self.b("apprentice")
            for m in sub:
                self.case("reexecute_config", "apprentice replay --reexecute --daemon-config",
                          lambda d, p: [A, "replay", "--reexecute", "--daemon-config", p, self.args.recording],
                          dict(m, accept_re=r"re-executed|first difference|differ"), files_name="daemon.toml")

    def kind_world_config(self, rng):
        seed = os.path.join(self.root, "config", "world.toml")
        K = TomlKind("world", seed, WORLD_RANGES, all_required=True, unknown_is_error=True,
                     max_bytes=1024 * 1024, rng=rng,
                     optional=("obstacle.end_m", "obstacle.axis", "obstacle.amplitude_m",
                               "obstacle.turn_rate_rad_s"),
                     lists=("obstacle",))
        ms = [{"data": K.data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
        ms += K.ranged_boundaries()
        ms += K.random_numbers(14)
        sp = [k for k in K.keys if k["name"] == "speed_m_s"][0]["key"]
        for v, e, w in (("0.05", "invalid", "below 0.1 m/s (world.toml)"), ("2.1", "invalid", "above 2.0 m/s"),
                        ("2.0", "valid", "at 2.0 m/s")):
            ms.append(K.set_key(sp, v, e, w))
        col = [k for k in K.keys if k["name"] == "colour_rgb"][0]["key"]
        ms.append(K.set_key(col, "[256, 0, 0]", "invalid", "colour above 255"))
        ms.append(K.set_key(col, "[-1, 0, 0]", "invalid", "negative colour"))
        ms.append(K.set_key(col, "[1, 2]", "invalid", "two channels"))
        mo = [k for k in K.keys if k["name"] == "motion"][0]["key"]
        ms.append(K.set_key(mo, '"teleport"', "invalid", "unknown motion"))
        ms.append(K.set_key(mo, '"static"', "valid", "documented motion"))
        cl = [k for k in K.keys if k["name"] == "class" and k["key"].startswith("obstacle[")][0]["key"]
        ms.append(K.set_key(cl, '"green"', "invalid", "obstacle of an undefined class"))
        ax = [k for k in K.keys if k["name"] == "axis"][0]["key"]
        ms.append(K.set_key(ax, '"w"', "invalid", "unknown axis"))
        ms.append(K.set_key("camera.width_px", "0", "invalid", "zero width"))
        ms.append(K.set_key("camera.rate_hz", "0.0", "invalid", "zero rate"))
        ms.append(K.set_key("physics.rate_hz", "-200.0", "invalid", "negative rate"))
        ms.append(K.set_key("table.x_min_m", "0.9", "invalid", "x_min above x_max"))
        ms.append(K.set_key("object.shape", '"sphere"', "invalid", "unknown shape"))
        ms.append(K.set_key("physics.keep_clear_m", "-0.1", "invalid", "negative distance"))
        ms.append(K.set_key("seed", "-1", "invalid", "negative seed"))
        ms.append(K.set_key("object.position_m", "[5.0, 5.0]", "doubtful", "object off the table"))
        for it in rng.sample([k for k in K.keys if not k.get("multiline")], 3):
            d = K.delete_key(it)
            if d:
                ms.append(d)
        ms += [K.rename_key(rng.choice(K.keys)), K.extra_key(), K.duplicate_key()]
        ms += K.structural(4, 6)
        ms += K.files()
        W = self.b("apprentice-sim-world")
        for m in ms:
            m["mutation"]["seed"] = "config/world.toml"
            self.case("world_config", "apprentice-sim-world --config",
                      lambda d, p: [W, "--bus-prefix", self.prefix("wc"), "--config", p],
                      m, files_name="world.toml", grace=2.5)

    def kind_task_config(self, rng):
        seed = os.path.join(self.root, "config", "task.toml")
        K = TomlKind("task", seed, TASK_RANGES, all_required=True, unknown_is_error=True,
                     max_bytes=1024 * 1024, rng=rng)
        ms = [{"data": K.data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
        ms += K.random_numbers(12)
        ms.append(K.set_key("kalman.dt_s", "0.03", "invalid", "dt_s must equal period_s (task.toml)"))
        ms.append(K.set_key("kalman.horizon_steps", "10", "invalid", "must equal the MPC's horizon_steps"))
        ms.append(K.set_key("tracker.coarse_step_u_px", "10", "invalid",
                            "pi/4 (u^2+v^2) = 85 px > min_blob_area_px (task.toml)"))
        ms.append(K.set_key("obstacle_term[0].class", '"green"', "invalid", "term of an unknown class"))
        ms.append(K.set_key("tracker.classes[0].rgb", "[256, 30, 30]", "invalid", "colour above 255"))
        ms.append(K.set_key("mpc.max_action_m", "[0.011, 0.011]", "invalid", "two numbers for a 3-vector"))
        ms.append(K.set_key("mpc.workspace_min_m", "[0.8, 0.4, 0.7]", "invalid", "workspace min above max"))
        ms.append(K.set_key("task.waypoints[2].p_m", "[0.45, nan, 0.045]", "invalid", "waypoint not finite"))
        ms.append(K.set_key("task.waypoints[2].wait", '"yes"', "invalid", "wrong type"))
        ms.append(K.set_key("tracker.min_blob_area_px", "30000", "invalid", "min area above max area"))
        for it in rng.sample([k for k in K.keys if not k.get("multiline")], 2):
            d = K.delete_key(it)
            if d:
                ms.append(d)
        ms += [K.rename_key(rng.choice(K.keys)), K.extra_key(), K.duplicate_key()]
        ms += K.structural(3, 4)
        ms += K.files()[:5]
        store = os.path.join(self.work, "store_task")
        if not os.path.isdir(store):
            shutil.copytree(os.path.join(self.root, "clients/learner/samples/transfer"), os.path.join(store, "transfer"))
        L = self.b("apprentice-learner")
        for m in ms:
            m["mutation"]["seed"] = "config/task.toml"
            self.case("task_config", "apprentice-learner learn --task-config",
                      lambda d, p: [L, "learn", "--store", store, "--task", "transfer", "--task-config", p,
                                    "--model-out", os.path.join(d, "model.toml")],
                      m, files_name="task.toml")

    def kind_lift_config(self, rng):
        seed = os.path.join(self.work, "lift_seed.toml")
        with open(seed, "w") as f:
            f.write(LIFT_SEED)
        K = TomlKind("lift", seed, LIFT_RANGES, all_required=False, unknown_is_error=True,
                     max_bytes=1024 * 1024, rng=rng)
        ms = [{"data": K.data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
        ms += K.ranged_boundaries()
        ms += K.random_numbers(14)
        steps = lambda n: "[" + ", ".join("%.4f" % (-0.025 + 0.05 * i / (n - 1)) for i in range(n)) + "]"
        ms.append(K.set_key("learning.hand_steps_m", "[0.01]", "invalid", "one action (LIMITS: 2..=64)"))
        ms.append(K.set_key("learning.hand_steps_m", steps(65), "invalid", "65 actions (LIMITS: 2..=64)"))
        ms.append(K.set_key("learning.hand_steps_m", steps(64), "valid", "64 actions"))
        ms.append(K.set_key("learning.hand_steps_m", "[]", "invalid", "no actions"))
        ms.append(K.set_key("experiment.iterations", "1000001", "invalid", "over 1,000,000 (LIMITS)"))
        ms.append(K.set_key("experiment.closed_loop_s", "100001.0", "invalid",
                            "1,000,010 closed-loop steps at step_s 0.1 (LIMITS: 1,000,000)"))
        ms.append(K.set_key("learning.state_input", '"guessed"', "invalid", "unknown state input"))
        ms.append(K.set_key("learning.state_input", '"predicted"', "valid", "documented value"))
        ms.append(K.set_key("learning.learning_rate", "-0.5", "invalid", "negative learning rate"))
        ms.append(K.set_key("learning.learning_rate", "2.0", "doubtful", "learning rate above 1"))
        ms.append(K.set_key("learning.discount", "-0.1", "invalid", "negative discount"))
        ms.append(K.set_key("learning.discount", "1.5", "doubtful", "discount above 1"))
        ms.append(K.set_key("sim.step_s", "0.0", "invalid", "zero step"))
        ms.append(K.set_key("learning.inclination_bin_rad", "0.0", "invalid", "zero bin"))
        ms.append(K.set_key("experiment.curve_iterations", "[-1]", "invalid", "negative iterations"))
        ms += [K.rename_key(rng.choice(K.keys)), K.extra_key(), K.duplicate_key()]
        ms += K.structural(3, 5)
        ms += K.files()
        L = self.b("apprentice-learner")
        for m in ms:
            m["mutation"]["seed"] = "lift seed (scripts/mutation_round.py LIFT_SEED)"
            self.case("lift_config", "apprentice-learner lift --config",
                      lambda d, p: [L, "lift", "--seeds", "1", "--config", p, "--report", os.path.join(d, "r.json")],
                      m, files_name="lift.toml")

    def kind_model(self, rng):
        pfx = PREFIX_ROOT + "mp_"
        self.prefixes.add(pfx)
        cfg = self.relaxed_cfg
        dlog = open(os.path.join(self.work, "model_daemon.log"), "wb")
        daemon = subprocess.Popen(["nice", "-n", "10", self.b("apprentice-daemon"), "--no-rt", "--bus-prefix", pfx,
                                   "--config", cfg], stdout=dlog, stderr=dlog, start_new_session=True)
        self.protected.add(daemon.pid)
        time.sleep(2.0)
        try:
            seeds = [os.path.join(self.root, "clients/cli/models/pick_place.toml")]
            learned = os.path.join(self.work, "learned_model.toml")
            r = run_cmd([self.b("apprentice-learner"), "learn", "--store", self._transfer_store(), "--task", "transfer",
                         "--model-out", learned])
            if r["rc"] == 0:
                seeds.append(learned)
            A = self.b("apprentice")
            mid = [1000]
            for seed in seeds:
                K = TomlKind("model", seed, {}, all_required=False, unknown_is_error=False,
                             max_bytes=8 * 1024 * 1024, rng=rng)
                ms = [{"data": K.data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
                ms += K.random_numbers(12)
                has_path = any(k["key"].startswith("path.") for k in K.keys)
                if has_path:
                    ms.append(K.set_key("path.waypoints[3].p_m", "[0.45, 0.2, inf]", "invalid", "not finite"))
                    ms.append(K.set_key("path.waypoints[3].p_m", "[5.0, 0.2, 0.045]", "doubtful",
                                        "waypoint beyond the safety workspace"))
                    ms.append(K.set_key("path.cruise_speed_m_s", "0.0", "invalid", "zero speed"))
                    ms.append(K.set_key("path.cruise_speed_m_s", "-0.2", "invalid", "negative speed"))
                    ms.append(K.set_key("path.cruise_speed_m_s", "50.0", "doubtful", "50 m/s cruise"))
                    ms.append(K.set_key("path.waypoints[3].dwell_s", "-1.0", "invalid", "negative dwell"))
                    ms.append(K.set_key("obstacle_term[0].dims", '"cubic"', "invalid", "unknown dims"))
                    ms.append(K.set_key("obstacle_term[0].sigma_m", "0.0", "invalid", "zero sigma"))
                    ms.append(K.set_key("obstacle_term[0].sigma_m", "-0.05", "invalid", "negative sigma"))
                    ms.append(K.set_key("obstacle_term[0].weight", "-15.0", "doubtful", "negative weight"))
                    ms.append(K.set_key("obstacle_term[0].class", '"green"', "invalid", "unknown class"))
                    ms.append(K.set_key("obstacle_term[1].class", '"red"', "invalid", "two terms for red"))
                    # remove every waypoint
                    t = re.sub(r"\[\[path\.waypoints\]\][\s\S]*?wait = (true|false)\n", "", K.text)
                    ms.append({"data": t.encode(), "mutation": {"op": "no_waypoints"}, "expect": "invalid",
                               "why": "no path", "needles": ["waypoints"]})
                    t = re.sub(r"\[\[obstacle_term\]\]\nclass = \"blue\"[\s\S]*$", "", K.text)
                    ms.append({"data": t.encode(), "mutation": {"op": "term_missing", "class": "blue"},
                               "expect": "invalid", "why": "one term per tracker class (LIMITS)",
                               "needles": ["blue", "obstacle_term"]})
                else:
                    pts = re.search(r"points_m = \[\n([\s\S]*?)\]\n", K.text)
                    rows = pts.group(1).splitlines(keepends=True)
                    for n, e, w in ((4097, "invalid", "4,097 points (LIMITS: 4,096)"), (4096, "valid", "4,096 points")):
                        p0 = [float(x) for x in re.findall(r"[-\d.e]+", rows[0])]
                        p1 = [float(x) for x in re.findall(r"[-\d.e]+", rows[-1])]
                        rr = ["  [%r, %r, %r],\n" % tuple(a + (b - a) * i / (n - 1) for a, b in zip(p0, p1))
                              for i in range(n)]
                        t = K.text[:pts.start(1)] + "".join(rr) + K.text[pts.end(1):]
                        ms.append({"data": t.encode(), "mutation": {"op": "points", "count": n}, "expect": e,
                                   "why": w + " (a straight line from the first to the last point)",
                                   "needles": ["points_m", "4096", "4,096", "4097"]})
                    t = K.text[:pts.start(1)] + K.text[pts.end(1):]
                    ms.append({"data": t.encode(), "mutation": {"op": "points", "count": 0}, "expect": "invalid",
                               "why": "no points", "needles": ["points_m"]})
                    t = K.text[:pts.start(1)] + rows[0].replace("[", "[0.1, ", 1) + "".join(rows[1:]) + K.text[pts.end(1):]
                    ms.append({"data": t.encode(), "mutation": {"op": "point_with_4_numbers", "index": 0},
                               "expect": "invalid", "why": "a point with four coordinates", "needles": ["points_m"]})
                    # The learned theta's digits change with the learner, so
                    # the first theta_m2 (class red) is edited by pattern; a
                    # mutation that changes nothing would be judged valid
                    # and adopted (round 7 found two such, from literal
                    # digits of an older model).
                    th = re.search(r"(?m)^theta_m2 = \[\[([-\d.e+]+), ([-\d.e+]+), ([-\d.e+]+)\], \[([-\d.e+]+), ", K.text)
                    if th:
                        t = K.text[:th.start(1)] + "-" + K.text[th.start(1):]
                        ms.append({"data": t.encode(), "mutation": {"op": "theta_not_pd", "class": "red"},
                                   "expect": "invalid", "why": "covariance with a negative variance",
                                   "needles": ["theta_m2", "red"]})
                        t = K.text[:th.start(4)] + "0.0" + K.text[th.end(4):]
                        if th.group(2) != "0" and float(th.group(2)) != 0.0:
                            ms.append({"data": t.encode(), "mutation": {"op": "theta_not_symmetric", "class": "red"},
                                       "expect": "invalid", "why": "covariance not symmetric",
                                       "needles": ["theta_m2", "red"]})
                    t = K.text.replace('dims = "spatial"', 'dims = "temporal"', 1)
                    ms.append({"data": t.encode(), "mutation": {"op": "dims", "to": "temporal"}, "expect": "invalid",
                               "why": "unknown dims", "needles": ["dims"]})
                ms.append(K.set_key("model_id", "0", "invalid", "model id 0 (learner --help: > 0)"))
                ms.append(K.set_key("model_id", "-1", "invalid", "negative id"))
                ms.append(K.set_key("model_id", '"x"', "invalid", "wrong type"))
                ms += [K.extra_key(), K.duplicate_key()]
                ms += K.structural(3, 5)
                ms += K.files()
                for m in ms:
                    m["mutation"]["seed"] = os.path.relpath(seed, self.root) if seed.startswith(self.root) else "learned model (apprentice-learner learn, samples/transfer)"
                    d = m["data"]
                    if m["mutation"].get("key") != "model_id":
                        mid[0] += 1
                        d2 = re.sub(rb"(?m)^model_id = 1(?=\r?$)", b"model_id = %d" % mid[0], d, count=1)
                        m["data"] = d2
                        if d2 != d:
                            m["mutation"]["model_id"] = mid[0]
                    self.case("model", "apprentice model push",
                              lambda dd, p: [A, "--bus-prefix", pfx, "model", "push", "--timeout", "10", p],
                              m, files_name="model.toml",
                              extra={"no_ran_marker": True, "infra_re": NODAEMON_RE.pattern})
        finally:
            daemon.send_signal(signal.SIGINT)
            try:
                daemon.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(daemon.pid, signal.SIGKILL)
                daemon.wait()
            dlog.close()
            self.protected.discard(daemon.pid)

    def _transfer_store(self):
        store = os.path.join(self.work, "store_task")
        if not os.path.isdir(store):
            shutil.copytree(os.path.join(self.root, "clients/learner/samples/transfer"), os.path.join(store, "transfer"))
        return store

    def kind_demo_csv(self, rng):
        A = self.b("apprentice")
        seeds = [os.path.join(self.root, "clients/learner/samples/transfer/plain_1.csv"),
                 os.path.join(self.root, "clients/learner/samples/transfer/red_101.csv")]
        for si, seed in enumerate(seeds):
            with open(seed, "rb") as f:
                data = f.read()
            ms = [{"data": data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
            ms += csv_mutations(data, rng, n_cells=18 if si == 0 else 8, n_trunc=3, n_flip=5, ncols_ok=(4,))
            if si == 0:
                # the 9-column form of `teach import --help`
                lines = data.decode().splitlines()
                nine = ["t_s,x_m,y_m,z_m,qx,qy,qz,qw,gripper"] + [l + ",1,0,0,0,0.5" for l in lines[1:]]
                d9 = ("\n".join(nine) + "\n").encode()
                ms.append({"data": d9, "mutation": {"op": "nine_columns"}, "expect": "valid",
                           "why": "documented columns", "needles": []})
                for r, (q, e, w) in enumerate([("0,0,0,0", "invalid", "zero quaternion"),
                                               ("2,0,0,0", "invalid", "non-unit quaternion (norm within 1e-3 of 1, docs/LIMITS.md)"),
                                               ("nan,0,0,1", "invalid", "quaternion not finite")]):
                    ln = list(nine)
                    ln[5 + r] = ",".join(ln[5 + r].split(",")[:4]) + "," + q + ",0.5"
                    ms.append({"data": ("\n".join(ln) + "\n").encode(),
                               "mutation": {"op": "quaternion", "line": 6 + r, "to": q}, "expect": e, "why": w,
                               "needles": ["line %d" % (6 + r), "qx", "qw"]})
                ln = list(nine)
                ln[7] = ",".join(ln[7].split(",")[:8]) + ",nan"
                ms.append({"data": ("\n".join(ln) + "\n").encode(), "mutation": {"op": "gripper", "line": 8, "to": "nan"},
                           "expect": "invalid", "why": "gripper not finite", "needles": ["line 8", "gripper"]})
                ln = list(nine)
                ln[7] = ",".join(ln[7].split(",")[:8]) + ",7"
                ms.append({"data": ("\n".join(ln) + "\n").encode(), "mutation": {"op": "gripper", "line": 8, "to": "7"},
                           "expect": "doubtful", "why": "gripper outside [0, 1]?", "needles": ["line 8", "gripper"]})
                # over 64 MiB
                body = "".join("%.6f,0.45,0.2,0.13\n" % (i * 0.01) for i in range(3300000))
                big = ("t_s,x_m,y_m,z_m\n" + body).encode()
                ms.append({"data": big, "mutation": {"op": "oversize", "bytes": len(big), "limit": 64 * 1024 * 1024},
                           "expect": "invalid", "why": "over 64 MiB (LIMITS)", "needles": []})
                del body, big
            for m in ms:
                m["mutation"]["seed"] = os.path.relpath(seed, self.root)
                self.case("demo_csv", "apprentice teach import",
                          lambda d, p: [A, "--bus-prefix", self.prefix("ti"), "teach", "import", "--task", "mut",
                                        "--store", os.path.join(d, "store"), "--json", p],
                          m, files_name="demo.csv")
        # a damaged demonstration inside a store, read by the learner
        self.kind_manifest(rng)

    def kind_manifest(self, rng):
        L = self.b("apprentice-learner")
        src = os.path.join(self.root, "clients/learner/samples/transfer")
        seed = os.path.join(src, "manifest.toml")
        K = TomlKind("manifest", seed, {}, all_required=False, unknown_is_error=False,
                     max_bytes=1024 * 1024, rng=rng)
        ms = [{"data": K.data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
        ms.append(K.set_key("demonstrations[0].file", '"../../../etc/passwd"', "invalid", "path escapes the store"))
        ms.append(K.set_key("demonstrations[0].file", '"missing.csv"', "invalid", "missing file"))
        ms.append(K.set_key("version", "99", "invalid", "unknown version"))
        ms.append(K.set_key("demonstrations.obstacles[0].class", '"green"', "doubtful", "unknown class"))
        ms.append(K.set_key("demonstrations.obstacles[0].base_p_m", "[0.53, nan, 0.0]", "invalid", "not finite"))
        ms += K.structural(2, 3)
        for m in ms:
            m["mutation"]["seed"] = "clients/learner/samples/transfer/manifest.toml"

            def argv(d, p):
                st = os.path.join(d, "store", "transfer")
                shutil.copytree(src, st)
                shutil.copy(p, os.path.join(st, "manifest.toml"))
                return [L, "learn", "--store", os.path.join(d, "store"), "--task", "transfer",
                        "--model-out", os.path.join(d, "model.toml")]
            self.case("manifest", "apprentice-learner learn (store manifest)", argv, m, files_name="manifest.toml")

    def kind_calib_csv(self, rng):
        A = self.b("apprentice")
        seed = os.path.join(self.root, "clients/learner/samples/reach/calibration/pairs.csv")
        with open(seed, "rb") as f:
            data = f.read()
        ms = [{"data": data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
        ms += [m for m in csv_mutations(data, rng, n_cells=16, n_trunc=3, n_flip=5, ncols_ok=(6,), time_col=False)
               if m["mutation"]["op"] not in ("swap_rows", "duplicate_row")]
        text = data.decode()
        lines = text.splitlines()
        comments = [l for l in lines if l.startswith("#")]
        header = [l for l in lines if l and not l.startswith("#")][0]
        rows = [l for l in lines if l and not l.startswith("#")][1:]

        def build(rs):
            return ("\n".join(comments + [header] + rs) + "\n").encode()
        ms.append({"data": build(rows[:2]), "mutation": {"op": "pairs", "count": 2}, "expect": "invalid",
                   "why": "two pairs cannot fix a rigid transform", "needles": []})
        ms.append({"data": build(rows[:3]), "mutation": {"op": "pairs", "count": 3}, "expect": "doubtful",
                   "why": "three pairs (no held-out residual)", "needles": []})
        ms.append({"data": build([rows[0]] * 20), "mutation": {"op": "identical_pairs", "count": 20},
                   "expect": "invalid", "why": "degenerate: one point repeated", "needles": []})
        col = []
        for i in range(20):
            col.append("%f,0,0,%f,0,0" % (0.1 * i, 0.1 * i + 0.05))
        ms.append({"data": build(col), "mutation": {"op": "collinear_pairs", "count": 20},
                   "expect": "invalid", "why": "degenerate: collinear points (rotation about the line undetermined)",
                   "needles": []})
        r = random.Random(7)

        def gen(n):
            out = []
            for _ in range(n):
                x, y, z = r.uniform(-1, 1), r.uniform(-1, 1), r.uniform(-1, 1)
                out.append("%.6f,%.6f,%.6f,%.6f,%.6f,%.6f" % (x, y, z, x + 0.05, y, z + 0.35))
            return out
        ms.append({"data": build(gen(100001)), "mutation": {"op": "pairs", "count": 100001}, "expect": "invalid",
                   "why": "over 100,000 pairs (LIMITS)", "needles": ["100000", "100,000", "100001", "100,001"]})
        ms.append({"data": build(gen(100000)), "mutation": {"op": "pairs", "count": 100000}, "expect": "valid",
                   "why": "100,000 pairs (LIMITS: accepted, 20-fold CV)", "needles": []})
        big = build(gen(20)) + b"#" + b"x" * (16 * 1024 * 1024) + b"\n"
        ms.append({"data": big, "mutation": {"op": "oversize", "bytes": len(big)}, "expect": "invalid",
                   "why": "over 16 MiB (LIMITS)", "needles": []})
        huge = [",".join(["1e308"] * 3 + row.split(",")[3:]) if i == 0 else row for i, row in enumerate(rows)]
        ms.append({"data": build(huge), "mutation": {"op": "cell", "line": len(comments) + 2, "to": "1e308 x3"},
                   "expect": "doubtful", "why": "finite but overflows any squared distance", "needles": []})
        for m in ms:
            m["mutation"]["seed"] = "clients/learner/samples/reach/calibration/pairs.csv"
            self.case("calib_csv", "apprentice calibrate",
                      lambda d, p: [A, "--bus-prefix", self.prefix("cc"), "calibrate", p, "--out",
                                    os.path.join(d, "cal.toml"), "--json"], m, files_name="pairs.csv")

    def kind_reach(self, rng):
        """Calibration TOML and reach demonstration CSVs through demo reach-table."""
        A = self.b("apprentice")
        samples = os.path.join(self.root, "clients/learner/samples/reach")
        seed = os.path.join(samples, "calibration/calibration.toml")
        K = TomlKind("calibration", seed, {}, all_required=False, unknown_is_error=False,
                     max_bytes=1024 * 1024, rng=rng)
        ms = [{"data": K.data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
        ms += K.random_numbers(5)
        ms.append(K.set_key("method", '"affine"', "invalid", "reach-table reads rigid only (RESULTS.md)"))
        ms.append(K.set_key("method", '"magic"', "invalid", "unknown method"))
        ms.append(K.set_key("scale", "2.0", "doubtful", "scale 2 with a rigid method"))
        t = K.text.replace("[0.000000000000, 0.000000000000, 0.000000000000, 1.000000000000]",
                           "[0.0, 0.0, 0.5, 1.0]", 1)
        ms.append({"data": t.encode(), "mutation": {"op": "last_row", "to": "[0,0,0.5,1]"}, "expect": "invalid",
                   "why": "not a homogeneous transform", "needles": ["internal_from_external"]})
        t = K.text.replace("  [0.999999923130, -0.000175850097, -0.000350450878, 0.049959467487],",
                           "  [1.999999923130, -0.000175850097, -0.000350450878, 0.049959467487],", 1)
        ms.append({"data": t.encode(), "mutation": {"op": "not_rotation", "m00": 2.0}, "expect": "invalid",
                   "why": "rigid method with a non-orthonormal rotation", "needles": ["internal_from_external"]})
        t = K.text.replace("  [0.000000000000, 0.000000000000, 0.000000000000, 1.000000000000],\n", "", 1)
        ms.append({"data": t.encode(), "mutation": {"op": "matrix_3x4"}, "expect": "invalid",
                   "why": "3 rows", "needles": ["internal_from_external"]})
        ms += K.structural(2, 3)
        ms += K.files()[:2]
        base = [A, "demo", "reach-table", "--no-rt", "--config", self.relaxed_cfg]
        for m in ms:
            m["mutation"]["seed"] = "clients/learner/samples/reach/calibration/calibration.toml"
            self.case("calib_toml", "apprentice demo reach-table --calibration",
                      lambda d, p: [base[0], "--bus-prefix", self.prefix("rt")] + base[1:] +
                      ["--demos-dir", samples, "--calibration", p], m, files_name="calibration.toml")
        # reach demonstration files
        with open(os.path.join(samples, "reach_01.csv"), "rb") as f:
            data = f.read()
        text = data.decode()
        ms = [{"data": data, "mutation": {"op": "none"}, "expect": "valid", "why": "baseline", "needles": []}]
        ms.append({"data": re.sub(r"(?m)^# frame: world\n", "", text).encode(), "mutation": {"op": "no_frame_line"},
                   "expect": "invalid", "why": "a file without a frame line is refused (--help)", "needles": ["frame"]})
        ms.append({"data": text.replace("# frame: world", "# frame: moon").encode(),
                   "mutation": {"op": "frame", "to": "moon"}, "expect": "invalid", "why": "unknown frame",
                   "needles": ["frame", "moon"]})
        tw = re.search(r"# table_in_world: (.*)", text)
        vals = tw.group(1).split(", ")
        for i, v, e, w in ((1, "nan", "invalid", "not finite"), (None, None, "invalid", "six numbers"),
                           (3, "0", "doubtful", "quaternion component"), ):
            vv = list(vals)
            if i is None:
                vv = vv[:6]
            else:
                vv[i] = v
            ms.append({"data": text.replace(tw.group(1), ", ".join(vv)).encode(),
                       "mutation": {"op": "table_in_world", "to": ", ".join(vv)}, "expect": e, "why": w,
                       "needles": ["table_in_world"]})
        vv = list(vals)
        vv[3:7] = ["0", "0", "0", "0"]
        ms.append({"data": text.replace(tw.group(1), ", ".join(vv)).encode(),
                   "mutation": {"op": "table_in_world", "to": "zero quaternion"}, "expect": "invalid",
                   "why": "zero quaternion", "needles": ["table_in_world"]})
        ms.append({"data": re.sub(r"(?m)^# table_in_world: .*\n", "", text).encode(),
                   "mutation": {"op": "no_table_in_world"}, "expect": "invalid",
                   "why": "world frame without the table pose (--help)", "needles": ["table_in_world"]})
        cm = [m for m in csv_mutations(data, rng, n_cells=6, n_trunc=1, n_flip=2, ncols_ok=(4,))
              if m["mutation"]["op"] in ("cell", "truncate", "bitflip", "swap_rows", "header_only")]
        ms += cm
        others = [os.path.join(samples, "reach_0%d.csv" % i) for i in (2, 3)]
        for m in ms:
            m["mutation"]["seed"] = "clients/learner/samples/reach/reach_01.csv"
            self.case("reach_csv", "apprentice demo reach-table --demo",
                      lambda d, p: [base[0], "--bus-prefix", self.prefix("rt")] + base[1:] +
                      ["--demo", p, "--demo", others[0], "--demo", others[1]], m, files_name="reach_01.csv")

    def kind_recorder_cfg(self, rng):
        R = self.b("apprentice-recorder")
        for flag, seed in (("--config", "config/daemon.toml"), ("--world-config", "config/world.toml")):
            with open(os.path.join(self.root, seed)) as f:
                t = f.read()
            items = [(t, "valid", "baseline", {"op": "none"}),
                     (re.sub(r"(?m)^(\w+) = ", r"\1 == ", t, count=1), "invalid", "not TOML", {"op": "syntax"}),
                     (re.sub(r"(?m)^(\w+ = )[-0-9.]+$", r"\1nan", t, count=1), "invalid", "not finite", {"op": "first number nan"}),
                     (t[: len(t) // 2], "invalid", "truncated", {"op": "truncate", "length": len(t) // 2})]
            for txt, e, w, desc in items:
                m = {"data": txt.encode(), "mutation": dict(desc, seed=seed), "expect": e, "why": w, "needles": []}
                self.case("recorder_cfg", "apprentice-recorder " + flag,
                          lambda d, p: [R, "--bus-prefix", self.prefix("rc"), "-o", os.path.join(d, "r.mcap"),
                                        "--force", "--duration", "1", flag, p], m, files_name="cfg.toml")

    def kind_numeric(self, rng):
        A, L = self.b("apprentice"), self.b("apprentice-learner")
        rec = self.args.recording
        st = self._transfer_store()
        lift = os.path.join(self.work, "lift_seed.toml")
        with open(lift, "w") as f:
            f.write(LIFT_SEED)
        R = self.relaxed_cfg
        # (binary + args before the flag, flag, kind, template, args after, grace)
        specs = [
            ([A, "move", "--timeout", "1"], "--xyz", "finite_pos", "0.4,{},0.4", [], None),
            ([A, "move", "--xyz", "0.4,0,0.4", "--timeout", "1"], "--quat", "quat", "1,0,0,{}", [], None),
            ([A, "move", "--timeout", "1"], "--joints", "finite_q", "0,-0.785,0,-2.356,0,1.571,{}", [], None),
            ([A, "move", "--xyz", "0.4,0,0.4", "--timeout", "1"], "--speed", "speed", "{}", [], None),
            ([A, "move", "--xyz", "0.4,0,0.4"], "--timeout", "dur", "{}", [], None),
            ([A, "kin", "fk"], "--q", "finite_q", "0,0,0,-1,0,1,{}", [], None),
            ([A, "kin", "ik"], "--xyz", "finite_pos", "0.4,{},0.4", [], None),
            ([A, "kin", "ik", "--xyz", "0.4,0.1,0.4"], "--quat", "quat", "1,0,0,{}", [], None),
            ([A, "kin", "ik", "--xyz", "0.4,0.1,0.4"], "--seed", "finite_q", "0,0,0,-1,0,1,{}", [], None),
            ([A, "demo", "pick-place", "--no-rt", "--config", R, "--timeout", "3"], "--speed", "speed01", "{}", [], 3.0),
            ([A, "demo", "pick-place", "--no-rt", "--config", R, "--timeout", "3"], "--seed", "count", "{}", [], 3.0),
            ([A, "demo", "pick-place", "--no-rt", "--config", R], "--timeout", "dur", "{}", [], 3.0),
            ([A, "demo", "lift", "--no-rt", "--config", R, "--duration", "2"], "--seed", "count", "{}", [], 3.0),
            ([A, "demo", "lift", "--no-rt", "--config", R], "--duration", "dur", "{}", [], 3.0),
            ([A, "demo", "reach-table", "--no-rt", "--config", R], "--table-pose", "finite_pose", "0.60,{},15", [], 3.0),
            ([A, "demo", "reach-table", "--no-rt", "--config", R], "--demos", "count3", "{}", [], 3.0),
            ([A, "demo", "reach-table", "--no-rt", "--config", R], "--seed", "count", "{}", [], 3.0),
            ([A, "run", "transfer", "--store", st, "--no-rt", "--config", R, "--timeout", "3"], "--goal", "finite_pos", "0.45,{},0.13", [], 3.0),
            ([A, "run", "transfer", "--store", st, "--no-rt", "--config", R, "--timeout", "3", "--goal", "0.45,-0.25,0.13"], "--obstacle", "finite_pos", "red:0.5,{}", [], 3.0),
            ([A, "run", "transfer", "--store", st, "--no-rt", "--config", R, "--goal", "0.45,-0.25,0.13"], "--timeout", "dur", "{}", [], 3.0),
            ([A, "learn", "demos", "transfer", "--store", st, "--model-out", "{d}/m.toml"], "--start", "finite_pos", "0.45,{},0.13", [], None),
            ([A, "learn", "demos", "transfer", "--store", st, "--model-out", "{d}/m.toml"], "--goal", "finite_pos", "0.45,{},0.13", [], None),
            ([A, "learn", "demos", "transfer", "--store", st, "--model-out", "{d}/m.toml"], "--duration", "dur40", "{}", [], None),
            ([A, "learn", "grasp", "--headless", "--seeds", "1"], "--trials", "trials", "{}", [], None),
            ([A, "learn", "grasp", "--headless", "--seeds", "1", "--trials", "36"], "--seed", "count", "{}", [], None),
            ([A, "learn", "grasp", "--headless", "--trials", "36"], "--seeds", "count_nz", "{}", [], None),
            ([A, "learn", "lift", "--lift-config", lift, "--seeds", "1", "--report", "{d}/r.json", "--plot", "{d}/f.svg"], "--seed", "count", "{}", [], None),
            ([A, "learn", "lift", "--lift-config", lift, "--report", "{d}/r.json", "--plot", "{d}/f.svg"], "--seeds", "count_nz", "{}", [], None),
            ([A, "teach", "import", "--task", "t", "--store", "{d}/st", os.path.join(st, "transfer/plain_1.csv")], "--obstacle", "finite_pos", "red:0.5,{},0", [], None),
            ([A, "teach", "record", "--task", "t", "--name", "n", "--store", "{d}/st"], "--duration", "dur", "{}", [], None),
            ([A, "teach", "record", "--task", "t", "--name", "n", "--store", "{d}/st", "--duration", "1"], "--obstacle", "finite_pos", "red:0.5,{},0", [], None),
            ([A, "teach", "grasp", "--simulated", "--count", "1"], "--placement-m", "nonneg", "{}", [], 2.5),
            ([A, "teach", "grasp", "--simulated"], "--count", "count_nz", "{}", [], 2.5),
            ([A, "teach", "teacher", "--task", "t", "--store", "{d}/st", "--obstacle-demos", "0"], "--demos", "count", "{}", [], None),
            ([A, "teach", "teacher", "--task", "t", "--store", "{d}/st", "--demos", "1"], "--obstacle-demos", "count", "{}", [], None),
            ([A, "teach", "teacher", "--task", "t", "--store", "{d}/st", "--demos", "1", "--obstacle-demos", "0"], "--seed", "count", "{}", [], None),
            ([A, "model", "push", os.path.join(self.root, "clients/cli/models/pick_place.toml")], "--timeout", "dur", "{}", [], None),
            ([A, "replay", rec], "--speed", "rspeed", "{}", [], 3.0),
            ([A, "replay", "--as-fast-as-possible", rec], "--wait-for-readers", "nonneg_dur", "{}", [], 3.0),
            ([A, "record", "-o", "{d}/r.mcap", "--force"], "--duration", "dur", "{}", [], 3.0),
            ([self.b("apprentice-daemon"), "--no-rt"], "--ik-rate-hz", "ikrate", "{}", [], 2.5),
            ([L, "learn", "--store", st, "--task", "transfer", "--model-out", "{d}/m.toml"], "--model-id", "count_pos", "{}", [], None),
            ([L, "learn", "--store", st, "--task", "transfer", "--model-out", "{d}/m.toml", "--publish"], "--timeout", "dur", "{}", [], None),
            ([L, "learn", "--store", st, "--task", "transfer", "--model-out", "{d}/m.toml"], "--start", "finite_pos", "0.45,{},0.13", [], None),
            ([L, "learn", "--store", st, "--task", "transfer", "--model-out", "{d}/m.toml"], "--goal", "finite_pos", "0.45,{},0.13", [], None),
            ([L, "learn", "--store", st, "--task", "transfer", "--model-out", "{d}/m.toml"], "--duration", "dur40", "{}", [], None),
            ([L, "grasp", "--seeds", "1", "--trials", "36"], "--seed", "count", "{}", [], None),
            ([L, "grasp", "--trials", "36"], "--seeds", "count_nz", "{}", [], None),
            ([L, "grasp", "--seeds", "1"], "--trials", "trials", "{}", [], None),
            ([L, "grasp", "--bus", "--seeds", "1", "--trials", "36"], "--demo-timeout", "dur", "{}", [], 3.0),
            ([L, "lift", "--config", lift, "--seeds", "1"], "--seed", "count", "{}", [], None),
            ([L, "lift", "--config", lift], "--seeds", "count_nz", "{}", [], None),
            ([L, "lift", "--config", lift, "--seeds", "1"], "--iterations", "count_iter", "{}", [], None),
            ([L, "teach", "--store", "{d}/st", "--task", "t", "--obstacle-demos", "0"], "--demos", "count", "{}", [], None),
            ([L, "teach", "--store", "{d}/st", "--task", "t", "--demos", "1"], "--obstacle-demos", "count", "{}", [], None),
            ([L, "teach", "--store", "{d}/st", "--task", "t", "--demos", "1", "--obstacle-demos", "0"], "--seed", "count", "{}", [], None),
            ([self.b("apprentice-replay"), rec], "--speed", "rspeed", "{}", [], 3.0),
            ([self.b("apprentice-replay"), rec, "--as-fast-as-possible"], "--wait-for-readers", "nonneg_dur", "{}", [], 3.0),
            ([self.b("apprentice-replay"), rec, "--as-fast-as-possible"], "--linger", "nonneg_dur", "{}", [], 3.0),
        ]
        S = self.b("apprentice-sim-servo")
        for flag, kind, tmpl in (("--q0", "finite_q", "0,-0.785,0,-2.356,0,1.571,{}"), ("--rate-hz", "positive", "{}"),
                                 ("--publish-hz", "publish", "{}"), ("--fifo-priority", "prio", "{}"),
                                 ("--cpu-affinity", "cpus", "{}"), ("--natural-frequency-rad-s", "positive", "{}"),
                                 ("--damping-ratio", "nonneg", "{}"), ("--accel-limit-rad-s2", "positive", "{}"),
                                 ("--inertia-kgm2", "positive", "{}"), ("--watchdog-ms", "positive", "{}"),
                                 ("--fault-latency-us", "nonneg", "{}"), ("--fault-noise-rad", "nonneg", "{}"),
                                 ("--fault-drop-every", "dropevery", "{}"), ("--fault-seed", "count", "{}"),
                                 ("--fault-freeze-after-s", "dur", "{}")):
            specs.append(([S], flag, kind, tmpl, [], 2.5))
        W = self.b("apprentice-sim-world")
        for flag, kind, tmpl in (("--seed", "count", "{}"), ("--obstacle-at", "finite_pos", "0.5,{}"),
                                 ("--speed", "speed01", "{}"), ("--camera-hz", "positive", "{}"),
                                 ("--noise-std", "nonneg", "{}")):
            specs.append(([W], flag, kind, tmpl, [], 2.5))
        Rc = self.b("apprentice-recorder")
        for flag, kind in (("--duration", "dur"), ("--queue-capacity", "count_nz"), ("--chunk-period-ms", "positive"),
                           ("--retry-ms", "positive")):
            specs.append(([Rc, "-o", "{d}/r.mcap", "--force"], flag, kind, "{}", [], 2.5))
        for base, flag, kind, tmpl, after, grace in specs:
            if any(x is None for x in base):
                continue
            reader = " ".join([os.path.basename(base[0])] + [a for a in base[1:3] if not a.startswith("{") and "/" not in a]) + " " + flag
            values = [(v, False) for v in NUM_VALUES]
            if tmpl == "{}":
                # clap takes a separate "-1" for a flag; the "--flag=-1" form reaches the parser
                values += [("-1", True), ("-inf", True)]
            for v, eq in values:
                arg = v if v in ("", "1,5") else tmpl.replace("{}", v)
                expect, why = numeric_expect(kind, v)
                if kind == "finite_q" and v == "1,5" and "move" in base:
                    expect, why = "doubtful", "2 joint values: only the daemon knows the robot's joint count"
                m = {"data": b"", "mutation": {"op": "argument", "flag": flag, "value": v, "arg": arg,
                                                "form": "--flag=value" if eq else "--flag value"},
                     "expect": expect, "why": why, "needles": [flag],
                     "accept_re": r"unreachable: IK target" if "ik" in base else None}

                def argv(d, p, base=base, flag=flag, arg=arg, after=after, eq=eq):
                    b0 = [x.replace("{d}", d) for x in base]
                    pre = [b0[0]]
                    fa = [flag + "=" + arg] if eq else [flag, arg]
                    name = os.path.basename(b0[0])
                    if name in ("apprentice",):
                        pre += ["--bus-prefix", self.prefix("n")]
                        return pre + b0[1:] + fa + after
                    if name in ("apprentice-daemon", "apprentice-sim-servo", "apprentice-sim-world",
                                "apprentice-recorder", "apprentice-replay"):
                        return pre + ["--bus-prefix", self.prefix("n")] + b0[1:] + fa + after
                    if name == "apprentice-learner" and ("--bus" in b0 or "--publish" in b0):
                        return pre + b0[1:] + ["--prefix", self.prefix("n")] + fa + after
                    return pre + b0[1:] + fa + after
                self.case("numeric_args", reader, argv, m, grace=grace)

    def kind_mcap(self, rng):
        rec = self.args.recording
        if not rec:
            return
        A = self.b("apprentice")
        size = os.path.getsize(rec)
        recs = mcap_records(rec)
        base_sha = sha256_file(rec)
        base_copy = os.path.join(self.cases_dir, "mcap_base.mcap")
        if not os.path.exists(base_copy) or os.path.getsize(base_copy) != size:
            shutil.copy(rec, base_copy)
        work = os.path.join(self.work, "mcap_work.mcap")
        shutil.copy(rec, work)
        # (`--what reward` needs grasp outcomes, which a pick-place recording has none of)
        whats = ["trajectory", "latency"]
        readers = [
            ("apprentice replay", lambda d, p: [A, "--bus-prefix", PREFIX_ROOT + "rp_", "replay", "--as-fast-as-possible", p]),
            ("apprentice plot", None),
            ("apprentice replay --reexecute", lambda d, p: [A, "replay", "--reexecute", p]),
        ]
        self.prefixes.add(PREFIX_ROOT + "rp_")
        for r in readers:
            pass
        counter = [0]

        def run3(m, path, restore=None):
            for name, fn in readers:
                if fn is None:
                    w = whats[counter[0] % len(whats)]
                    counter[0] += 1
                    fn = lambda d, p, w=w: [A, "plot", "--what", w, "-o", os.path.join(d, "out.svg"), p]
                    name = "apprentice plot --what " + w

                def keep(dest, klass, m=m, path=path):
                    os.makedirs(dest, exist_ok=True)
                    recipe = {"base": base_copy, "base_sha256": base_sha, "mutation": m["mutation"],
                              "rebuild": "python3: data = open(base,'rb').read(); apply the mutation "
                                         "(bitflip: data[offset] ^= bit; set_u64/set_u32: little-endian at offset; "
                                         "truncate: data[:length])"}
                    with open(os.path.join(dest, "recipe.json"), "w") as f:
                        json.dump(recipe, f, indent=1)
                    if klass in ("panic", "hang") and self.kept_mcap_copies < 10:
                        self.kept_mcap_copies += 1
                        shutil.copy(path, os.path.join(dest, "mutated.mcap"))
                        return os.path.join(dest, "mutated.mcap")
                    return os.path.join(dest, "recipe.json")
                mm = dict(m, mcap=True, needles=[path])
                self.case("mcap", name, lambda d, p, fn=fn: fn(d, path), mm, keep_fn=keep, grace=None)

        # baseline
        run3({"mutation": {"op": "none", "size": size}, "expect": "valid", "why": "baseline", "needles": []}, work)
        # byte flips: mostly uniform, some in the small structural records
        structural = [r for r in recs if r[1] not in (6, 7)]
        offsets = []
        n_struct = min(20, self.args.mcap_flips // 7)
        for _ in range(self.args.mcap_flips - n_struct):
            offsets.append(rng.randrange(size))
        for _ in range(n_struct):
            p, op, ln = rng.choice(structural)
            offsets.append(p + rng.randrange(9 + ln))
        offsets.append(rng.randrange(4))  # leading magic
        offsets.append(size - 1 - rng.randrange(4))  # trailing magic
        with open(work, "r+b") as f:
            for off in offsets:
                bit = 1 << rng.randrange(8)
                f.seek(off)
                old = f.read(1)[0]
                f.seek(off)
                f.write(bytes([old ^ bit]))
                f.flush()
                m = {"mutation": {"op": "bitflip", "offset": off, "bit": bit, "region": region_of(recs, off)},
                     "expect": "invalid", "why": "byte-damaged file (data-section and summary CRCs cover every byte)",
                     "needles": []}
                run3(m, work)
                f.seek(off)
                f.write(bytes([old]))
                f.flush()
        # record-length fields set to huge values
        fields = mcap_length_fields(rec, recs)
        rng.shuffle(fields)
        with open(work, "r+b") as f:
            for desc, off, width in fields[: self.args.mcap_lengths]:
                f.seek(off)
                old = f.read(width)
                if width == 8:
                    val = rng.choice([2 ** 64 - 1, 2 ** 63, 2 ** 63 - 1, size + 1, 2 ** 32])
                    new = struct.pack("<Q", val)
                else:
                    val = rng.choice([2 ** 32 - 1, 2 ** 31, 2 ** 31 - 1])
                    new = struct.pack("<I", val)
                f.seek(off)
                f.write(new)
                f.flush()
                m = {"mutation": {"op": "set_u%d" % (width * 8), "field": desc, "offset": off, "value": val,
                                  "old": int.from_bytes(old, "little")},
                     "expect": "invalid", "why": "length field beyond the file", "needles": []}
                run3(m, work)
                f.seek(off)
                f.write(old)
                f.flush()
        if sha256_file(work) != base_sha:
            raise RuntimeError("the MCAP working copy was not restored")
        # truncations, longest first, on one copy
        lengths = sorted((rng.randrange(8, size) for _ in range(self.args.mcap_truncs - 3)), reverse=True)
        lengths = sorted(set(lengths + [size - 1, size - 8, 9]), reverse=True)
        for n in lengths:
            os.truncate(work, n)
            m = {"mutation": {"op": "truncate", "length": n, "of": size, "region": region_of(recs, n)},
                 "expect": "invalid", "why": "truncated file", "needles": []}
            run3(m, work)
        os.unlink(work)

    def run(self, kinds):
        self.kinds = kinds
        self.emit({"type": "meta", "seed": self.args.seed, "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                   "bin_dir": self.bin, "binaries": {n: sha256_file(self.b(n))[:16] for n in sorted(os.listdir(self.bin))},
                   "recording": self.args.recording,
                   "recording_sha256": sha256_file(self.args.recording) if self.args.recording else None,
                   "kinds": kinds, "limit_s": LIMIT_S, "seed_files_sha256": self.seed_sha,
                   "git_head": git_head()})
        order = ["urdf", "robot_flag", "daemon_config", "world_config", "task_config", "lift_config", "model",
                 "demo_csv", "calib_csv", "reach", "recorder_cfg", "numeric_args", "mcap"]
        for k in order:
            if k in kinds or (k == "reach" and ("calib_toml" in kinds or "reach_csv" in kinds)):
                t = now()
                rng = random.Random("%d-%s" % (self.args.seed, k))
                getattr(self, "kind_" + ("numeric" if k == "numeric_args" else k))(rng)
                print("[%6.0fs] kind %s done in %.0f s (%d cases so far)" % (now() - self.t0, k, now() - t, self.n),
                      flush=True)
                cleanup_bus([PREFIX_ROOT])
        removed = cleanup_bus([PREFIX_ROOT])
        summary = {}
        for (k, c), n in sorted(self.counts.items()):
            summary.setdefault(k, {})[c] = n
        self.emit({"type": "summary", "cases": self.n, "wall_s": round(now() - self.t0, 1), "counts": summary,
                   "bus_entries_removed": removed})
        self.out.close()
        print(json.dumps(summary, indent=1))


def numeric_expect(kind, v):
    """Validity of value v for an argument of the given kind (docs/LIMITS.md
    'Arguments' and each binary's --help)."""
    if v == "":
        return "invalid", "empty"
    if v == "1,5":
        if kind == "cpus":
            return "doubtful", "CPU list 1,5 on a 2-CPU host"
        return "invalid", "two numbers (or a decimal comma) where one is expected"
    if v == "0x10":
        return "doubtful", "hexadecimal (not documented either way)"
    if v in ("NaN", "inf", "-inf"):
        return "invalid", "not finite"
    x = float(v)
    whole = x == int(x) if abs(x) < 1e300 else True
    if kind == "dur":
        return ("valid", "in (0, 86400] s") if 0 < x <= 86400 else ("invalid", "outside (0, 86400] s (LIMITS)")
    if kind == "nonneg_dur":
        return ("valid", "in [0, 86400] s") if 0 <= x <= 86400 else ("invalid", "outside [0, 86400] s")
    if kind == "dur40":
        return ("valid", "in (0, 40] s") if 0 < x <= 40 else ("invalid", "outside (0, 40] s (--help)")
    if kind == "speed":
        return ("valid", "in (0, 2] m/s") if 0 < x <= 2 else ("invalid", "outside (0, 2] m/s (LIMITS)")
    if kind == "speed01":
        return ("valid", "in 0.1..=2.0") if 0.1 <= x <= 2 else ("invalid", "outside 0.1..=2.0 m/s (--help)")
    if kind == "rspeed":
        return ("valid", "in [0.001, 1e6]") if 0.001 <= x <= 1e6 else ("invalid", "outside [0.001, 1e6] (LIMITS)")
    if kind in ("count", "count_nz", "count_pos", "count3", "count_iter"):
        if x < 0 or not whole or x > 1e6:
            return "invalid", "not a whole number up to 1,000,000 (LIMITS)"
        if x == 0 and kind == "count_pos":
            return "invalid", "zero where --help says > 0"
        if x == 0 and kind == "count_nz":
            return "doubtful", "zero (nothing to do?)"
        if x < 3 and kind == "count3":
            return "doubtful", "fewer than 3 demonstrations"
        if x == 0 and kind == "count_iter":
            return "doubtful", "zero iterations"
        return "valid", "a whole number up to 1,000,000"
    if kind == "trials":
        return ("valid", "36..=10000") if 36 <= x <= 10000 and whole else ("invalid", "outside 36..=10000 (learner message)")
    if kind == "ikrate":
        return ("valid", "50..=1000") if 50 <= x <= 1000 else ("invalid", "outside 50..=1000 Hz (--help)")
    if kind == "prio":
        return ("valid", "1..=99") if 1 <= x <= 99 and whole else ("invalid", "outside 1..=99 (--help)")
    if kind == "dropevery":
        return ("valid", "0 or >= 2") if whole and (x == 0 or 2 <= x <= 1e6) else ("invalid", "not 0 or N >= 2 (--help)")
    if kind == "cpus":
        if x < 0 or not whole:
            return "invalid", "not a CPU index"
        return ("valid", "CPU 0") if x == 0 else ("doubtful", "CPU %s does not exist" % v)
    if kind == "positive":
        if x <= 0:
            return "invalid", "must be positive"
        return ("doubtful", "huge") if x >= 1e20 else ("valid", "positive")
    if kind == "nonneg":
        if x < 0:
            return "invalid", "negative std/ratio/latency"
        return ("doubtful", "huge") if x >= 1e20 else ("valid", "non-negative")
    if kind == "publish":
        if x <= 0 or x > 1000 or 1000 % x:
            return "invalid", "must divide the 1000 Hz dynamics rate (--help)"
        return "valid", "divides 1000"
    if kind == "quat":
        if x == 0:
            return "valid", "unit quaternion (1,0,0,0)"
        # numeric::unit_quaternion_xyzw: norm within 1e-3 of 1.
        return "invalid", "non-unit quaternion"
    if kind in ("finite_pos", "finite_q", "finite_pose"):
        if abs(x) >= 1e20:
            return "doubtful", "finite (LIMITS) but far outside any workspace / joint range"
        if kind == "finite_pos" and x < 0:
            return "doubtful", "finite, but the position may be outside the table / workspace"
        return "valid", "finite"
    return "doubtful", "unknown kind"


def git_head():
    try:
        return subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def sha256_file(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(1 << 20)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


LIFT_SEED = """# Lift configuration seed for the mutation round (keys from the learner's
# own "unknown field" messages; values plausible, checked by the baseline case).
[sim]
table_length_m = 1.2
step_s = 0.1
lift_height_m = 0.15
lift_height_jitter_m = 0.03
lift_duration_s = 6.0
lift_duration_jitter_s = 1.0
hold_s = 2.0
person_noise_m = 0.001
reset_inclination_rad = 0.1

[learning]
states = 5
inclination_bin_rad = 0.0125
hand_steps_m = [-0.025, -0.01, 0.0, 0.01, 0.025]
learning_rate = 0.5
discount = 0.9
state_input = "measured"
prediction_window_steps = 4

[experiment]
iterations = 10
extended_iterations = 200
closed_loop_s = 20.0
inclination_bound_rad = 0.0187
curve_iterations = [10, 20]
"""

ALL_KINDS = ["urdf", "robot_flag", "daemon_config", "reexecute_config", "world_config", "task_config",
             "lift_config", "model", "demo_csv", "calib_csv", "calib_toml", "reach_csv", "recorder_cfg",
             "numeric_args", "mcap"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--out", required=True, help="JSONL, one line per case (plus meta and summary lines)")
    ap.add_argument("--cases-dir", required=True, help="where the inputs of non-clean cases are kept")
    ap.add_argument("--bin-dir", default="/work/mutbin")
    ap.add_argument("--work-dir", default="/tmp/mutation_work")
    ap.add_argument("--recording", default="/tmp/mut_rec.mcap",
                    help="MCAP from `apprentice demo pick-place --record` (started before the daemon)")
    ap.add_argument("--kinds", default=",".join(ALL_KINDS))
    ap.add_argument("--mcap-flips", type=int, default=150)
    ap.add_argument("--mcap-truncs", type=int, default=30)
    ap.add_argument("--mcap-lengths", type=int, default=20)
    args = ap.parse_args()
    if args.recording and not os.path.exists(args.recording):
        print("no recording at %s: the MCAP kinds are skipped" % args.recording, file=sys.stderr)
        args.recording = None
    kinds = [k for k in args.kinds.split(",") if k]
    for k in kinds:
        if k not in ALL_KINDS:
            ap.error("unknown kind %s (%s)" % (k, ", ".join(ALL_KINDS)))
    if args.recording is None:
        kinds = [k for k in kinds if k not in ("mcap", "reexecute_config")]
    Round(args).run(kinds)


if __name__ == "__main__":
    main()
