"""Soak: zupt_node under an 800 Hz IMU stream with injected faults, for an hour.

Starts the installed ``zupt_node`` (as `bench_node.py` does), publishes a simulated noisy loop
walk (one minute, repeated with continuing stamps) at ``--rate`` with sensor-data QoS, and
injects faults into about ``--fault-fraction`` (default 1 %) of the messages:

- per message (equally likely): ``nan`` (a NaN gyro value), ``future`` (a stamp 1000 s ahead),
  ``duplicate`` (the previous message again, same stamp);
- events, each about once per ``--event-period-s`` (default 20 s) of stream: ``stale`` (nothing
  published for 0.7 s, then the held messages at once), ``burst`` (the next 200 messages at
  once), ``gap`` (0.3 s of samples never published: the stamps jump).

Every minute it prints, from the node's diagnostics and /proc: messages published and
received by the node, dropped (published - received), accepted, rejections by reason, gaps,
time jumps, the receive-to-publish p99 of the minute's 1 s diagnostics windows (their median
and the worst one: a single window says little on a shared machine), the node's CPU (% of one
core) and RSS (MB).
At the end: the RSS growth from the second minute to the last (flat: < 5 %), the same from the
minute ``~/path`` is full, the least-squares RSS slope from ``--slope-from-min`` (default 10) in
all and per kind of mapping (`memmaps.py`: heap, anon, shm, file; each minute's row shows them
too), and whether the node printed a traceback. RSS rises until ~/path is full by design: it
keeps the last ``node.path_length`` footfalls (``--path-length``, default 2000: full after about
37 min of the walk's 52-55 footfalls a minute), about 0.54 kB of Python objects each, and the
serialized Path (88 bytes a pose, 10 kept by the publisher) grows the rclpy / DDS buffers: about
+3.4 MB in all at 2000 footfalls. After that, the 1-h soak of 2026-12-18 (load 12-14 on 2 CPUs):
+12 kB/min from minute 39 to 60 and 84.1 MB from minute 49 to 60, the heap flat, one anonymous
1 MiB region +8 kB/min. The same order as the IMU intake's own (rclpy / Fast DDS), measured by
controls of `soak_control.py` under the same stream (12 min each, ``--path-length 100``, RSS slope
over minutes 7-12): ``--node bare`` (the node's subscription alone, same QoS and spin) +26
kB/min, ``--node outputs`` (plus the node's publications, constant content) 0, the real node
+23 - +46 (shm: one step of 0.06-0.09 MB, in the controls too); the real node's first 7 min add
about 0.5 MB, the controls' about 0.1 MB. ``--node trimmed`` (malloc_trim every 10 s)
and ``MALLOC_ARENA_MAX=2`` change only the heap's ups and downs, not the anonymous regions.
Open: ``--tracemalloc`` (9 min, ``--path-length 100``, overloaded: 60 % dropped) saw the traced
heap +23 kB/min from minute 2 to 7, of it +9 kB/min of ~200-byte blocks allocated in the
`kernel.run_rows` call of `_kernel.run` and still alive (steady), and +6.5 kB/min in rclpy's
publish; a clean in-process loop of 3000 queued batches keeps none: a fault path, not found yet.
Ours and by design: `path_bound.PathBound` keeps one 64-byte row per
footfall for the whole navigation (3.4 kB/min), restarted by ``~/reset``.

    .venv/bin/python bench/soak_node.py                 # 60 min, as issue 11 asks
    .venv/bin/python bench/soak_node.py --minutes 3     # a quick run
    .venv/bin/python bench/soak_node.py --node bare --minutes 12 --path-length 100  # control
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from bench_node import REPO_ROOT, Bench, cpu_seconds, diag_values, node_command, stop_node
from memmaps import KINDS, format_kinds, rss_by_kind
from sensor_msgs.msg import Imu

from zupt_ros.core.config import NavConfig
from zupt_ros.core.sim import ImuNoise, simulate_walk
from zupt_ros.ros.node import ns_to_stamp

POINT_FAULTS = ("nan", "future", "duplicate")
EVENT_FAULTS = ("stale", "burst", "gap")
STALE_S, BURST_MESSAGES, GAP_S, FUTURE_S = 0.7, 200, 0.3, 1000.0


def rss_mb(pid: int) -> float:
    """Resident set size of a process, MB (VmRSS of /proc/<pid>/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class FaultStream:
    """Publishes the walk forever (stamps continue across repetitions) with faults; counts
    what it published and injected."""

    def __init__(self, bench: Bench, walk, rate_hz: float, fraction: float, event_period_s,
                 seed: int):
        self.bench, self.rate_hz = bench, rate_hz
        self.g, self.a = walk.gyro_rad_s.tolist(), walk.accel_m_s2.tolist()
        self.rng = np.random.default_rng(seed)
        self.point_p = fraction
        self.event_p = 1.0 / (event_period_s * rate_hz)  # per message, each event kind
        self.published = 0
        self.injected = dict.fromkeys(POINT_FAULTS + EVENT_FAULTS, 0)

    def _send(self, stamp_ns: int, k: int, nan: bool = False) -> None:
        m = Imu()
        m.header.stamp = ns_to_stamp(stamp_ns)
        m.header.frame_id = "imu_link"
        w, f = m.angular_velocity, m.linear_acceleration
        w.x, w.y, w.z = self.g[k]
        if nan:
            w.y = float("nan")
        f.x, f.y, f.z = self.a[k]
        self.bench.pub.publish(m)
        self.published += 1

    def run(self, epoch_ns: int, duration_s: float, stop: threading.Event) -> None:
        period_ns = round(1e9 / self.rate_hz)
        n_total, n_walk = int(duration_s * self.rate_hz), len(self.g)
        start = time.perf_counter_ns()
        hold_until = burst_left = 0
        k = 0
        while k < n_total and not stop.is_set():
            due = start + k * period_ns
            if burst_left > 0:
                burst_left -= 1
            else:
                while True:
                    wait = max(due, hold_until) - time.perf_counter_ns()
                    if wait <= 0:
                        break
                    time.sleep(wait / 1e9 if wait > 200_000 else 0)
            stamp, j = epoch_ns + k * period_ns, k % n_walk
            r = self.rng.random()
            if r < self.point_p:
                kind = POINT_FAULTS[int(self.rng.integers(len(POINT_FAULTS)))]
                self.injected[kind] += 1
                if kind == "nan":
                    self._send(stamp, j, nan=True)
                elif kind == "future":
                    self._send(stamp + int(FUTURE_S * 1e9), j)
                else:
                    self._send(stamp, j)
                    self._send(stamp, j)
                k += 1
                continue
            r = self.rng.random()
            if r < 3 * self.event_p:
                kind = EVENT_FAULTS[int(r / self.event_p)]
                self.injected[kind] += 1
                if kind == "stale":
                    hold_until = time.perf_counter_ns() + int(STALE_S * 1e9)
                elif kind == "burst":
                    burst_left = BURST_MESSAGES
                else:
                    k += int(GAP_S * self.rate_hz)
                    continue
            self._send(stamp, j)
            k += 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="stream length, min")
    ap.add_argument("--rate", type=float, default=800.0, help="IMU rate, Hz")
    ap.add_argument("--fault-fraction", type=float, default=0.01,
                    help="fraction of messages with a per-message fault")
    ap.add_argument("--event-period-s", type=float, default=20.0,
                    help="mean stream time between events of each kind (stale, burst, gap)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--path-length", type=int, default=NavConfig().node.path_length,
                    help="node.path_length: footfalls kept in ~/path")
    ap.add_argument("--tracemalloc", type=Path, default=None, metavar="DIR",
                    help="run the node under tracemalloc (traced_node.py): a snapshot a "
                         "minute in DIR")
    ap.add_argument("--node", choices=("zupt", "bare", "outputs", "trimmed"), default="zupt",
                    help="what runs under the stream: zupt_node, or a control of "
                         "soak_control.py (bare: the IMU intake only; outputs: plus the "
                         "node's publications; trimmed: zupt_node with malloc_trim)")
    ap.add_argument("--trim-every-s", type=float, default=10.0,
                    help="--node trimmed: period of malloc_trim(0), s")
    ap.add_argument("--slope-from-min", type=float, default=10.0,
                    help="the RSS slope is fitted from this minute on (default 10)")
    args = ap.parse_args(argv)
    if not (args.minutes > 0 and args.rate > 0 and 0 <= args.fault_fraction < 0.5
            and args.event_period_s > 0 and args.path_length >= 1):
        print("soak_node: --minutes, --rate and --event-period-s must be > 0 and "
              "--fault-fraction in [0, 0.5), --path-length >= 1", file=sys.stderr)
        return 2
    cfg = NavConfig()
    walk = simulate_walk(60.0, rate_hz=args.rate, path="loop", seed=12,
                         noise=ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s))
    duration_s = 60.0 * args.minutes
    print(f"soak: {args.minutes:g} min at {args.rate:g} Hz, {100 * args.fault_fraction:g} % "
          f"per-message faults {POINT_FAULTS}, events {EVENT_FAULTS} each about every "
          f"{args.event_period_s:g} s")

    rclpy.init()
    # The node's stderr goes to a file, not a pipe: nothing reads a pipe during the soak, and
    # once its 64 KB buffer is full (about 10 min of throttled warnings) the node blocks in
    # its next log write, and stops.
    node_log = tempfile.TemporaryFile(mode="w+")
    control = [sys.executable, str(Path(__file__).with_name("soak_control.py")),
               "--mode", args.node, "--rate", str(args.rate), "--path-length",
               str(args.path_length), "--trim-every-s", str(args.trim_every_s)]
    command = (control if args.node != "zupt" else node_command()
               if args.tracemalloc is None else [
                   sys.executable, str(Path(__file__).with_name("traced_node.py")),
                   str(args.tracemalloc)])
    proc = subprocess.Popen(
        command + ["--ros-args", "--params-file", str(REPO_ROOT / "config/zupt.yaml"),
                          "-p", f"input.nominal_rate_hz:={float(args.rate)}",
                          "-p", "node.diagnostics_period_s:=1.0",
                          "-p", f"node.path_length:={args.path_length}"],
        stdout=subprocess.DEVNULL, stderr=node_log, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    bench = Bench(args.rate)
    stop = threading.Event()
    rows = []
    try:
        # tracemalloc slows the imports: the node takes far longer to come up
        probes = bench.probe(proc, timeout_s=30.0 if args.tracemalloc is None else 180.0)
        stream = FaultStream(bench, walk, args.rate, args.fault_fraction, args.event_period_s,
                             args.seed)
        publisher = threading.Thread(target=stream.run,
                                     args=(time.time_ns(), duration_s, stop))
        cpu0 = cpu_seconds(proc.pid)
        t0 = time.monotonic()
        publisher.start()
        next_report = t0 + 60.0
        n_diags = len(bench.diags)
        while publisher.is_alive():
            bench.spin_for(0.05)
            if proc.poll() is not None:
                stop.set()
                raise SystemExit(f"zupt_node exited during the soak (rc {proc.returncode})")
            now = time.monotonic()
            if now >= next_report or not publisher.is_alive():
                cpu1 = cpu_seconds(proc.pid)
                d = diag_values(bench.diags[-1])
                window_p99 = [float(diag_values(m)["receive_to_publish_p99_ms"])
                              for m in bench.diags[n_diags:]]
                window_p99 = [x for x in window_p99 if np.isfinite(x)] or [float("nan")]
                n_diags = len(bench.diags)
                row = {"minute": (now - t0) / 60.0, "published": stream.published,
                       "received": int(d["messages_received"]) - probes,
                       "accepted": int(d["samples_accepted"]),
                       "rejected": {k[9:]: int(v) for k, v in d.items()
                                    if k.startswith("rejected_") and k != "rejected_total"
                                    and int(v)},
                       "gaps": int(d["gaps"]), "time_jumps": int(d.get("time_jumps", 0)),
                       "p99_ms": float(np.median(window_p99)),
                       "p99_worst_ms": max(window_p99),
                       "cpu_pct": 100.0 * (cpu1 - cpu0) / (now - t0),
                       "rss_mb": rss_mb(proc.pid), "kinds": rss_by_kind(proc.pid),
                       "level": bench.diags[-1].status[0].level}
                rows.append(row)
                print(f"min {row['minute']:5.1f}: published {row['published']}, node received "
                      f"{row['received']} (dropped {row['published'] - row['received']}), "
                      f"accepted {row['accepted']}, rejected {row['rejected']}, gaps "
                      f"{row['gaps']}, time jumps {row['time_jumps']}, receive-to-publish p99 "
                      f"{row['p99_ms']:.2f} ms (median of {len(window_p99)} windows; worst "
                      f"{row['p99_worst_ms']:.2f} ms), CPU {row['cpu_pct']:.1f} %, RSS "
                      f"{row['rss_mb']:.1f} MB ({format_kinds(row['kinds'])})", flush=True)
                next_report += 60.0
        bench.spin_for(2.0)
    finally:
        stop.set()
        stop_node(proc, bench)
        node_log.seek(0)
        err = node_log.read()
        node_log.close()
    print(f"injected: {stream.injected}")
    load = os.getloadavg()
    print(f"load average (1, 5, 15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on "
          f"{os.cpu_count()} CPUs")
    if len(rows) >= 3:
        base, last = rows[1]["rss_mb"], rows[-1]["rss_mb"]
        growth = 100.0 * (last - base) / base
        print(f"RSS: {base:.1f} MB at minute {rows[1]['minute']:.1f} -> {last:.1f} MB at "
              f"minute {rows[-1]['minute']:.1f} ({growth:+.1f} %): "
              f"{'flat' if abs(growth) < 5.0 else 'NOT flat'} (< 5 %)")
        # ~/path is full after path_length footfalls (stance onsets of the repeated walk;
        # stream time ~ wall time)
        onsets = int(np.count_nonzero(walk.stance[1:] & ~walk.stance[:-1]))
        full_min = args.path_length / max(onsets, 1)
        after = [r for r in rows if r["minute"] >= full_min + 1.0]
        if len(after) >= 2:
            base, last = after[0]["rss_mb"], after[-1]["rss_mb"]
            print(f"RSS once ~/path is full (after minute {full_min:.0f}): {base:.1f} MB at "
                  f"minute {after[0]['minute']:.1f} -> {last:.1f} MB at minute "
                  f"{after[-1]['minute']:.1f} ({100.0 * (last - base) / base:+.1f} %)")
        # the creep: least-squares slope from --slope-from-min (from minute 2 in a shorter
        # run), of the RSS and of each kind of mapping (memmaps.py), to see which one grows
        tail = [r for r in rows if r["minute"] >= args.slope_from_min - 0.01]
        tail = tail if len(tail) >= 3 else rows[1:]
        minutes = [r["minute"] for r in tail]
        slopes = {k: np.polyfit(minutes, [r["kinds"][k] / 1024.0 for r in tail], 1)[0]
                  for k in KINDS}
        rss_slope = np.polyfit(minutes, [r["rss_mb"] for r in tail], 1)[0]
        print(f"RSS slope from minute {minutes[0]:.1f} to {minutes[-1]:.1f}: "
              f"{1e3 * rss_slope:+.1f} kB/min; by mapping: "
              + ", ".join(f"{k} {1e3 * v:+.1f}" for k, v in slopes.items())
              + f" kB/min; anonymous mappings {tail[0]['kinds']['anon_maps']} -> "
              f"{tail[-1]['kinds']['anon_maps']}")
    if len(rows) >= 3:
        p99 = [r["p99_ms"] for r in rows[1:]]
        print(f"receive-to-publish p99 (median window) from minute 2: first {p99[0]:.2f} ms, "
              f"last {p99[-1]:.2f} ms, range {min(p99):.2f} - {max(p99):.2f} ms")
    print(f"node stderr: {len(err.splitlines())} lines, {len(err) / 1e3:.1f} kB")
    traceback = "Traceback" in (err or "")
    print(f"node traceback: {'YES' if traceback else 'none'}")
    return 1 if traceback else 0


if __name__ == "__main__":
    sys.exit(main())
