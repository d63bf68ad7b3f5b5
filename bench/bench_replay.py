"""Throughput of ``zupt_replay`` (offline) on a long bag: messages per second, whole run.

Generates a 10-minute 800 Hz walk (`sim.simulate_walk`, a closed loop, datasheet noise of the
default config) into a ROS 2 mcap bag (`bagio.write_walk_bag`), replays it with
``zupt_replay BAG --out DIR --quiet`` (decoding, navigator, trajectory.csv, output bag,
summary, exact predictor and report.png included) and prints the figures, with the split
decode / filter / write / report from summary.json and, for comparison, `Navigator.run` alone
on the same samples. Target (issue 13): >= 100,000 messages/s end to end, with CSV, bag and
report (a 10-minute 800 Hz bag in < 5 s).

    python bench/bench_replay.py [--duration-s 600] [--rate-hz 800] [--keep DIR]
                                 [--bag BAG] [--repeat N]

``--bag`` replays an existing bag (e.g. one kept with --keep) instead of generating one;
``--repeat N`` replays it N times and prints each run and the best. Wall-clock figures depend
on the machine's load; CPU time is printed too: this process's, and with its children (the
report is drawn in a child process, `report.ReportProcess`).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

from zupt_ros.cli.replay_cli import main as replay_main
from zupt_ros.core import sim
from zupt_ros.core.config import NavConfig
from zupt_ros.core.pipeline import Navigator
from zupt_ros.io import bagio

TARGET_MSGS_PER_S = 100_000


def make_bag(path: Path, duration_s: float, rate_hz: float) -> int:
    cfg = NavConfig()
    noise = sim.ImuNoise(arw_rad_per_sqrt_s=cfg.imu.arw_rad_per_sqrt_s,
                         vrw_m_s_per_sqrt_s=cfg.imu.vrw_m_s_per_sqrt_s)
    walk = sim.simulate_walk(duration_s, rate_hz=rate_hz, path="loop", noise=noise, seed=1)
    bagio.write_walk_bag(walk, path)
    return walk.t_s.shape[0]


def _cpu_s(who) -> float:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def _timed_replay(bag: Path, out: Path):
    """(wall s, CPU s of this process, CPU s with the children, exit status) of one replay."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    kids0 = _cpu_s(resource.RUSAGE_CHILDREN)
    status = replay_main([str(bag), "--out", str(out), "--quiet"])
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return wall, cpu, cpu + _cpu_s(resource.RUSAGE_CHILDREN) - kids0, status


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--rate-hz", type=float, default=800.0)
    ap.add_argument("--keep", type=Path, help="keep the bag and the replay output here")
    ap.add_argument("--bag", type=Path, help="replay this bag instead of generating one")
    ap.add_argument("--repeat", type=int, default=1, help="replays (the best is reported)")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench_replay_"))
    try:
        if args.bag is not None:
            bag = args.bag
            n = bagio.read_imu_bag(bag).t_s.shape[0]
            print(f"bag: {bag}, {n} Imu messages")
        else:
            bag = work / "walk_bag"
            t0 = time.perf_counter()
            n = make_bag(bag, args.duration_s, args.rate_hz)
            size_mb = sum(p.stat().st_size for p in bag.iterdir()) / 1e6
            print(f"bag: {n} Imu messages, {args.duration_s:g} s at {args.rate_hz:g} Hz, "
                  f"{size_mb:.0f} MB mcap (made in {time.perf_counter() - t0:.1f} s)")

        runs = []
        for k in range(max(1, args.repeat)):
            out = work / "replay"
            shutil.rmtree(out, ignore_errors=True)
            wall, cpu, cpu_all, status = _timed_replay(bag, out)
            if status != 0:
                print(f"zupt_replay failed with status {status}")
                return 1
            runs.append((wall, cpu, cpu_all))
            if args.repeat > 1:
                print(f"run {k + 1}: {wall:.2f} s wall, {cpu:.2f} s CPU, {cpu_all:.2f} s CPU "
                      "with children")
        wall, cpu, cpu_all = min(runs)
        s = json.loads((out / "summary.json").read_text())
        tm = s["timings_s"]
        met = "met" if n / wall >= TARGET_MSGS_PER_S else "NOT met"
        best = f" (best of {len(runs)})" if len(runs) > 1 else ""
        print(f"zupt_replay, whole run{best}: "
              f"{wall:.2f} s wall, {cpu:.2f} s CPU ({cpu_all:.2f} s with children) -> "
              f"{n / wall:,.0f} messages/s (wall), {n / cpu_all:,.0f} messages/s (CPU with "
              f"children); target {TARGET_MSGS_PER_S:,}/s (wall): {met}")
        total = sum(tm.values())
        print(f"split (wall{', last run' if len(runs) > 1 else ''}): " + ", ".join(
            f"{k} {v:.2f} s ({100 * v / total:.0f} %, {n / v / 1000:.0f}k msg/s)"
            for k, v in tm.items() if v > 0))
        csv_mb = (out / "trajectory.csv").stat().st_size / 1e6
        print(f"outputs: trajectory.csv {csv_mb:.0f} MB, output bag "
              f"{sum(s['output_messages'].values())} messages, loop closure "
              f"{s['loop_closure_m']['horizontal']:.3f} m after {s['distance_m']:.0f} m")

        rec = bagio.read_imu_bag(bag)
        c0 = time.process_time()
        Navigator().run(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
        nav_cpu = time.process_time() - c0
        print(f"Navigator.run alone (one batch): {n / nav_cpu:,.0f} samples/s (CPU)")
        print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for p in (bag, out) if args.bag is None else (out,):
                shutil.move(str(p), args.keep / p.name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
