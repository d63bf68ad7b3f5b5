"""Benchmark: the cost of the touchdown fit (`clip_repair.PeakRepair._fit`) on real recordings
(prints figures; not a test).

For each recording, `Navigator.run` over the whole file with the fit on (the default
``filter.clip_touchdown_max_ms``) and off (0), the fit's strapdown compiled
(`kernel.strapdown_velocities`, ``kernel.STRAPDOWN_BACKEND`` "c") and in Python
(`ekf.ZuptEkf.strapdown_velocities`): CPU samples/s (time.process_time, best of ``--repeats``),
the CPU time spent inside the fit, the clips fitted and the strapdown calls they made, and the
largest position difference between the two strapdowns (they are the same code: 0). Then,
once more untimed, what fewer strapdown calls could save (item 2 of the PERF brief): the calls
whose rows repeat an earlier call's of the same fit (a line search clamped at a bound), and the
rows before the first one that differs from the fit's first call (a reusable prefix). Last,
`Navigator.feed` one sample at a time (the node's path; wall time per call, fit on): a swing
released after its fit is the longest call.
Heavily clipped runs (Koroglu running 30, 53) and a clip-free walk (Koroglu 32) by default.

Usage: PYTHONPATH=. python bench/bench_touchdown_fit.py [--data /work/shared/data]
       [--only koroglu_32,koroglu_running_30,koroglu_running_53] [--repeats 3]
"""

import argparse
import time

import numpy as np

from zupt_ros.core import clip_repair, kernel
from zupt_ros.core.config import NavConfig
from zupt_ros.core.pipeline import Navigator
from zupt_ros.io import datasets
from zupt_ros.io.datasets import DATASETS

DEFAULT_ONLY = "koroglu_32,koroglu_running_30,koroglu_running_53"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="/work/shared/data")
    ap.add_argument("--only", default=DEFAULT_ONLY)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    keys = args.only.split(",")
    backends = ["c", "python"] if kernel.STRAPDOWN_BACKEND == "c" else ["python"]
    print(f"kernel: run {kernel.BACKEND}, strapdown {kernel.STRAPDOWN_BACKEND}")

    fit_cpu, calls = [0.0], [0]
    original_fit = clip_repair.PeakRepair._fit

    def timed_fit(self, rows, runs, first, last):
        solver = self.solver

        def counted(*a):
            calls[0] += 1
            return solver(*a)

        self.solver = counted
        c0 = time.process_time()
        try:
            return original_fit(self, rows, runs, first, last)
        finally:
            fit_cpu[0] += time.process_time() - c0
            self.solver = solver

    clip_repair.PeakRepair._fit = timed_fit
    print(f"{'recording':22s} {'fit':>4s} {'strapdown':>9s} {'samples/s CPU':>14s} "
          f"{'fit ms':>8s} {'fits':>5s} {'calls':>6s} {'max |dpos| m':>13s}")
    for e in DATASETS:
        if e.key not in keys:
            continue
        rec = datasets.load_preset(e.preset, e.path(args.data), **e.kwargs)
        n = len(rec.t_s)
        for td in (None, 0.0):
            tracks = {}
            for backend in backends:
                kernel.STRAPDOWN_BACKEND = backend
                best = None
                for _ in range(args.repeats):
                    cfg = NavConfig()
                    if td is not None:
                        cfg = cfg.replace(**{"filter.clip_touchdown_max_ms": td})
                    nav = Navigator(cfg)
                    fit_cpu[0], calls[0] = 0.0, 0
                    c0 = time.process_time()
                    res = nav.run(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
                    cpu = time.process_time() - c0
                    if best is None or cpu < best[0]:
                        best = (cpu, fit_cpu[0], calls[0], nav.repair.touchdown_fits)
                tracks[backend] = np.asarray(res.position)
                cpu, fcpu, ncalls, fits = best
                diff = np.nanmax(np.abs(tracks[backend] - tracks[backends[0]]))
                print(f"{e.key:22s} {'on' if td is None else 'off':>4s} {backend:>9s} "
                      f"{n / cpu:14,.0f} {1e3 * fcpu:8.1f} {fits:5d} {ncalls:6d} {diff:13.3g}")
    clip_repair.PeakRepair._fit = original_fit
    kernel.STRAPDOWN_BACKEND = backends[0]
    print("\nrepeated strapdown calls and reusable prefix rows (fit on):")
    tally = {}

    def counting_fit(self, rows, runs, first, last):
        solver, seen, base = self.solver, set(), []

        def counted(t, gyros, accels, a, b):
            key = tuple(map(tuple, gyros))
            if not base:
                base.append(gyros)
            else:
                ref = base[0]
                tally["prefix"] += next((k for k in range(len(gyros)) if gyros[k] != ref[k]),
                                        len(gyros))
            tally["calls"] += 1
            tally["rows"] += len(gyros)
            tally["repeats"] += key in seen
            seen.add(key)
            return solver(t, gyros, accels, a, b)

        self.solver = counted
        try:
            return original_fit(self, rows, runs, first, last)
        finally:
            self.solver = solver

    clip_repair.PeakRepair._fit = counting_fit
    for e in DATASETS:
        if e.key not in keys:
            continue
        rec = datasets.load_preset(e.preset, e.path(args.data), **e.kwargs)
        tally.update(calls=0, rows=0, repeats=0, prefix=0)
        Navigator(NavConfig()).run(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
        if tally["calls"]:
            print(f"{e.key:22s} calls {tally['calls']:5d}, repeats {tally['repeats']:4d} "
                  f"({100 * tally['repeats'] / tally['calls']:.0f} %), prefix rows "
                  f"{100 * tally['prefix'] / tally['rows']:.0f} % of {tally['rows']}")
    clip_repair.PeakRepair._fit = original_fit
    print("\nNavigator.feed per call (us, wall, fit on):")
    for e in DATASETS:
        if e.key not in keys:
            continue
        rec = datasets.load_preset(e.preset, e.path(args.data), **e.kwargs)
        rate = 1.0 / float(np.median(np.diff(rec.t_s[:100])))
        nav = Navigator(NavConfig(), rate_hz=rate)
        t, g, a = rec.t_s.tolist(), rec.gyro_rad_s.tolist(), rec.accel_m_s2.tolist()
        d = np.empty(len(t))
        for k in range(len(t)):
            c0 = time.perf_counter()
            nav.feed(t[k], g[k], a[k])
            d[k] = time.perf_counter() - c0
        d *= 1e6
        print(f"{e.key:22s} median {np.median(d):6.1f}, p99 {np.percentile(d, 99):7.0f}, "
              f"p99.9 {np.percentile(d, 99.9):7.0f}, max {d.max():7.0f}, total "
              f"{d.sum() / 1e3:6.0f} ms")


if __name__ == "__main__":
    main()
