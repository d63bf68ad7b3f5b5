"""Throughput of ``zupt_replay`` (offline) on a long bag: messages per second, whole run.

Generates a 10-minute 800 Hz walk (`sim.simulate_walk`, a closed loop, datasheet noise of the
default config) into a ROS 2 mcap bag (`bagio.write_walk_bag`), replays it with
``zupt_replay BAG --out DIR --quiet`` (decoding, navigator, trajectory.csv, output bag,
summary, exact predictor and report.png included) and prints the figures, with the split
decode / filter / write / report from summary.json and, for comparison, `Navigator.run` alone
on the same samples. Target (issue 13): >= 100,000 messages/s end to end, with CSV, bag and
report (a 10-minute 800 Hz bag in < 5 s).

    python bench/bench_replay.py [--duration-s 600] [--rate-hz 800] [--keep DIR]

Wall-clock figures depend on the machine's load; CPU time (process_time) is printed too.
"""

from __future__ import annotations

import argparse
import json
import os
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--rate-hz", type=float, default=800.0)
    ap.add_argument("--keep", type=Path, help="keep the bag and the replay output here")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench_replay_"))
    try:
        bag = work / "walk_bag"
        t0 = time.perf_counter()
        n = make_bag(bag, args.duration_s, args.rate_hz)
        size_mb = sum(p.stat().st_size for p in bag.iterdir()) / 1e6
        print(f"bag: {n} Imu messages, {args.duration_s:g} s at {args.rate_hz:g} Hz, "
              f"{size_mb:.0f} MB mcap (made in {time.perf_counter() - t0:.1f} s)")

        out = work / "replay"
        wall0, cpu0 = time.perf_counter(), time.process_time()
        status = replay_main([str(bag), "--out", str(out), "--quiet"])
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        if status != 0:
            print(f"zupt_replay failed with status {status}")
            return 1
        s = json.loads((out / "summary.json").read_text())
        tm = s["timings_s"]
        met = "met" if n / wall >= TARGET_MSGS_PER_S else "NOT met"
        print(f"zupt_replay, whole run: {wall:.2f} s wall, {cpu:.2f} s CPU -> "
              f"{n / wall:,.0f} messages/s (wall), {n / cpu:,.0f} messages/s (CPU); "
              f"target {TARGET_MSGS_PER_S:,}/s (wall): {met}")
        total = sum(tm.values())
        print("split (wall): " + ", ".join(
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
            for p in (bag, out):
                shutil.move(str(p), args.keep / p.name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
