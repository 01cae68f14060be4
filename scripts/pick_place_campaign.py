#!/usr/bin/env python3
"""Closed loop through the real processes: runs `apprentice demo pick-place`
(daemon + sim-servo + sim-world, a fresh stack per run) over seeded runs,
the obstacle modes in turn, and prints a table per mode plus one JSON line.

    cargo build --release
    python3 scripts/pick_place_campaign.py --runs 200 --speed 0.45
    python3 scripts/pick_place_campaign.py --runs 200 --speed 1.0

Per mode and in total (the JSON line: `<mode>_<key>` and `<key>`):
runs; `placed_pct`; `placed_without_stop_pct` (placed with no separation
stop: the issue's completion criterion); `contacts_while_moving` (summed over the runs: contact,
i.e. separation < 0, while the robot moved); `contacts_at_standstill`
(summed: contacts while it stood still, which speed-and-separation
monitoring allows); `min_separation_while_moving_m` and `min_separation_m`
(the smallest over the runs; null when no run has one, e.g. the robot never
moved); `protective_stop_runs_pct` and `protective_stop_s` (the share of
the runs reporting `ssm_protective_stops` that had at least one, and the
summed `ssm_protective_stop_s`; null when no run reports them);
`mean_task_time_s` (of the runs' `task_time_s`; null when none reports it);
`not_started`. Every run that did not place the object is listed
with its seed and the demo's `reason` (`not_placed`).

Exit status 1 when any run had a contact while the robot moved (contacts at
standstill do not count) or a run failed to start (no JSON from the demo,
or `started` false); a run that started but did not place is listed, not a
failure of the campaign. 2 on a usage error or a missing CLI.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

MODES = ["line", "sine", "walk", "adversarial"]


def num(v):
    """A finite float, or None (JSON null for NaN / infinity, missing keys)."""
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return float(v)
    return None


def fmt_mm(v):
    return "-" if v is None else f"{v * 1e3:+.1f} mm"


def summarize(rs):
    """The statistics of runs `rs` (see the module docstring)."""
    started = [r for r in rs if r.get("started", True) and not r.get("no_output")]
    placed = sum(1 for r in rs if r.get("placed"))
    moving = sum(r.get("contacts_while_moving") or 0 for r in started)
    standstill = sum(r.get("contacts_at_standstill") or 0 for r in started)
    sep_moving = [x for x in (num(r.get("min_separation_while_moving_m")) for r in started)
                  if x is not None]
    sep = [x for x in (num(r.get("min_separation_m")) for r in started) if x is not None]
    stops = [r["ssm_protective_stops"] for r in started
             if isinstance(r.get("ssm_protective_stops"), (int, float))]
    stop_s = [x for x in (num(r.get("ssm_protective_stop_s")) for r in started) if x is not None]
    task_t = [x for x in (num(r.get("task_time_s")) for r in started) if x is not None]
    return {
        "runs": len(rs),
        "not_started": len(rs) - len(started),
        "placed_pct": 100.0 * placed / len(rs) if rs else None,
        # Placed with no separation stop (runs that report the monitor).
        "placed_without_stop_pct": (
            100.0 * sum(1 for r in started if r.get("placed")
                        and r.get("ssm_protective_stops") == 0) / len(rs)
            if rs else None),
        "contacts_while_moving": moving,
        "contact_while_moving_runs": sum(1 for r in started if (r.get("contacts_while_moving") or 0) > 0),
        "contacts_at_standstill": standstill,
        "min_separation_while_moving_m": min(sep_moving) if sep_moving else None,
        "min_separation_m": min(sep) if sep else None,
        "protective_stop_runs_pct": (100.0 * sum(1 for n in stops if n > 0) / len(stops)
                                     if stops else None),
        "protective_stop_s": sum(stop_s) if stop_s else None,
        "mean_task_time_s": sum(task_t) / len(task_t) if task_t else None,
    }


def line_of(name, s):
    pct = lambda v: "-" if v is None else f"{v:.0f} %"
    secs = lambda v: "-" if v is None else f"{v:.1f} s"
    return (f"  {name:<11} runs {s['runs']:>3}  placed {pct(s['placed_pct']):>5} "
            f"(without a stop {pct(s['placed_without_stop_pct'])})  "
            f"contacts while moving {s['contacts_while_moving']:>3} "
            f"(in {s['contact_while_moving_runs']} runs)  at standstill {s['contacts_at_standstill']:>3}  "
            f"min separation moving {fmt_mm(s['min_separation_while_moving_m'])}, "
            f"overall {fmt_mm(s['min_separation_m'])}  protective stops "
            f"{pct(s['protective_stop_runs_pct'])} of runs, {secs(s['protective_stop_s'])}  "
            f"mean task time {secs(s['mean_task_time_s'])}"
            + (f"  NOT STARTED {s['not_started']}" if s["not_started"] else ""))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs in total (modes in turn)")
    ap.add_argument("--speed", type=float, default=0.45, help="obstacle speed, m/s")
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--modes", default=",".join(MODES), help="comma-separated obstacle modes")
    ap.add_argument("--timeout-s", type=float, default=60.0, help="per-run task timeout")
    ap.add_argument("--daemon-config", default=None,
                    help="daemon config file passed to the demo (e.g. a larger stale_cycles "
                         "with [simulation] relaxed = true on a busy machine)")
    ap.add_argument("--task-config", default=None,
                    help="daemon task file passed to the demo (e.g. config/task.toml with the "
                         "transfer at 0.13 m, below the columns' tops)")
    ap.add_argument("--keep-clear", type=float, default=None,
                    help="the person's distance from the pick spot and the goal, m (demo "
                         "--keep-clear; 0 lets an adversary reach the arm where it comes down)")
    ap.add_argument("--out", default=None,
                    help="also write every run's JSON (with its mode and seed) to this JSONL file")
    ap.add_argument(
        "--cli",
        default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "apprentice"),
        help="path of the apprentice CLI (release build)",
    )
    args = ap.parse_args()
    modes = [m for m in args.modes.split(",") if m]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes or args.runs < 1:
        print(f"pick_place_campaign: bad --modes {bad or args.modes!r} or --runs {args.runs}",
              file=sys.stderr)
        return 2
    if not os.access(args.cli, os.X_OK):
        print(f"pick_place_campaign: {args.cli} not found; run `cargo build --release` first",
              file=sys.stderr)
        return 2

    results = []
    t0 = time.monotonic()
    for i in range(args.runs):
        mode = modes[i % len(modes)]
        seed = args.first_seed + i
        cmd = [args.cli, "demo", "pick-place", "--obstacle", mode, "--speed", str(args.speed),
               "--seed", str(seed), "--timeout", str(args.timeout_s), "--json"]
        if args.daemon_config:
            cmd += ["--config", args.daemon_config]
        if args.task_config:
            cmd += ["--task-config", args.task_config]
        if args.keep_clear is not None:
            cmd += ["--keep-clear", str(args.keep_clear)]
        p = subprocess.run(cmd, capture_output=True, text=True)
        line = next((l for l in reversed(p.stdout.splitlines()) if l.startswith("{")), None)
        r = None
        if line is not None:
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                r = None
        if r is None:
            tail = p.stderr.strip().splitlines()[-1:] or [""]
            print(f"run {i} ({mode}, seed {seed}): no JSON; exit {p.returncode}\n{p.stderr[-2000:]}",
                  file=sys.stderr)
            r = {"started": False, "no_output": True, "placed": False,
                 "reason": f"no JSON from the demo (exit {p.returncode}): {tail[0]}"}
        r["obstacle"], r["seed"] = mode, seed
        results.append(r)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(r, sort_keys=True) + "\n")
        if r.get("started", True) and not r.get("no_output"):
            msg = (f"placed {r.get('placed')!s:<5}  moving contacts "
                   f"{r.get('contacts_while_moving', '?'):>2}  standstill "
                   f"{r.get('contacts_at_standstill', '?'):>2}  min separation moving "
                   f"{fmt_mm(num(r.get('min_separation_while_moving_m')))}, overall "
                   f"{fmt_mm(num(r.get('min_separation_m')))}  {num(r.get('duration_s')) or 0.0:5.1f} s")
        else:
            msg = "NOT STARTED"
        if r.get("reason"):
            msg += f"  ({r['reason']})"
        print(f"run {i + 1:>3}/{args.runs}  {mode:<11} seed {seed}  {msg}", flush=True)

    print(f"\nclosed loop through the real processes at {args.speed} m/s, {args.runs} runs "
          f"({time.monotonic() - t0:.0f} s):")
    summary = {"runs": args.runs, "speed_m_s": args.speed, "first_seed": args.first_seed,
               "keep_clear_m": args.keep_clear, "task_config": args.task_config}
    for mode in modes:
        rs = [r for r in results if r["obstacle"] == mode]
        if not rs:
            continue
        s = summarize(rs)
        print(line_of(mode, s))
        for k, v in s.items():
            summary[f"{mode}_{k}"] = v
    total = summarize(results)
    print(line_of("all", total))
    summary.update(total)
    not_placed = [{"seed": r["seed"], "obstacle": r["obstacle"], "reason": r.get("reason")}
                  for r in results if not r.get("placed")]
    if not_placed:
        print("  not placed:")
        for n in not_placed:
            print(f"    seed {n['seed']} ({n['obstacle']}): {n['reason']}")
    summary["not_placed"] = not_placed
    moving_seeds = [r["seed"] for r in results if (r.get("contacts_while_moving") or 0) > 0]
    not_started = [r["seed"] for r in results if not r.get("started", True) or r.get("no_output")]
    summary["contact_while_moving_seeds"] = moving_seeds
    summary["not_started_seeds"] = not_started
    print(json.dumps(summary, sort_keys=True))
    return 1 if moving_seeds or not_started else 0


if __name__ == "__main__":
    sys.exit(main())
