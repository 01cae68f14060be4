#!/usr/bin/env python3
"""Closed loop through the real processes: runs `apprentice demo pick-place`
(daemon + sim-servo + sim-world, a fresh stack per run) over seeded runs,
the obstacle modes in turn, and prints a table per mode plus one JSON line.

    cargo build --release
    python3 scripts/pick_place_campaign.py --runs 200 --speed 0.45
    python3 scripts/pick_place_campaign.py --runs 200 --speed 1.0

Exit status 1 when any run collided or did not place the object (so the
campaign can gate a release); 2 on a usage or start-up error.
"""

import argparse
import json
import os
import subprocess
import sys
import time

MODES = ["line", "sine", "walk", "adversarial"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs in total (modes in turn)")
    ap.add_argument("--speed", type=float, default=0.45, help="obstacle speed, m/s")
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--modes", default=",".join(MODES), help="comma-separated obstacle modes")
    ap.add_argument("--timeout-s", type=float, default=60.0, help="per-run task timeout")
    ap.add_argument("--daemon-config", default=None,
                    help="daemon config file passed to the demo (e.g. a relaxed stale_cycles "
                         "on a busy machine)")
    ap.add_argument(
        "--cli",
        default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "apprentice"),
        help="path of the apprentice CLI (release build)",
    )
    args = ap.parse_args()
    modes = [m for m in args.modes.split(",") if m]
    bad = [m for m in modes if m not in MODES]
    if bad or args.runs < 1:
        print(f"pick_place_campaign: bad --modes {bad} or --runs {args.runs}", file=sys.stderr)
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
        p = subprocess.run(cmd, capture_output=True, text=True)
        line = next((l for l in reversed(p.stdout.splitlines()) if l.startswith("{")), None)
        if line is None:
            print(f"run {i} ({mode}, seed {seed}): no JSON; exit {p.returncode}\n{p.stderr[-2000:]}",
                  file=sys.stderr)
            r = {"obstacle": mode, "seed": seed, "placed": False, "collisions": -1,
                 "min_separation_m": float("nan"), "task_finished": False, "error": "no output"}
        else:
            r = json.loads(line)
        results.append(r)
        print(f"run {i + 1:>3}/{args.runs}  {mode:<11} seed {seed}  placed {r['placed']!s:<5}  "
              f"collisions {r['collisions']:>2}  min separation {r['min_separation_m'] * 1e3:+7.1f} mm  "
              f"{r.get('duration_s', 0.0):5.1f} s", flush=True)

    print(f"\nclosed loop through the real processes at {args.speed} m/s, {args.runs} runs "
          f"({time.monotonic() - t0:.0f} s):")
    summary = {"runs": args.runs, "speed_m_s": args.speed, "first_seed": args.first_seed}
    for mode in modes:
        rs = [r for r in results if r["obstacle"] == mode]
        if not rs:
            continue
        coll = sum(max(r["collisions"], 0) for r in rs)
        coll_runs = sum(1 for r in rs if r["collisions"] != 0)
        placed = sum(1 for r in rs if r["placed"])
        seps = [r["min_separation_m"] for r in rs if r["min_separation_m"] == r["min_separation_m"]]
        min_sep = min(seps) if seps else float("nan")
        print(f"  {mode:<11} runs {len(rs):>3}  collisions {coll:>3} (in {coll_runs} runs)  "
              f"placed {placed:>3}  min separation {min_sep * 1e3:+.1f} mm")
        summary[f"{mode}_runs"] = len(rs)
        summary[f"{mode}_collisions"] = coll
        summary[f"{mode}_collision_runs"] = coll_runs
        summary[f"{mode}_placed"] = placed
        summary[f"{mode}_min_separation_m"] = min_sep
    failed = [r["seed"] for r in results if r["collisions"] != 0 or not r["placed"]]
    summary["failed_seeds"] = failed
    print(json.dumps(summary, sort_keys=True))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
