"""Benchmark: `Navigator.run` per CPU second for one or more checkouts side by side (prints
figures; not a test).

The same simulated walk (10 min at 100 Hz by default, saved once as .npy) is run in a child
process per checkout (``PYTHONPATH`` = the checkout, so its code and its built kernel are the
ones imported), the checkouts alternating over ``--rounds`` rounds; each child reports the best
of ``--repeats`` runs in CPU time (time.process_time, the steadier figure on a shared machine)
and the part of it spent in the compiled filter loop (`_kernel.run`).

Usage: python bench/bench_run_cpu.py [--trees /work/main,.] [--states 15] [--minutes 10]
       [--rate 100] [--rounds 3] [--repeats 7]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
from zupt_ros import NavConfig, Navigator
from zupt_ros.core import kernel
d, states, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
t, gyro, accel = (np.load(f"{d}/{k}.npy") for k in ("t", "gyro", "accel"))
cfg = NavConfig().replace(**{"filter.states": states})
spent = [0.0]
if kernel.BACKEND == "c":
    run = kernel._kernel.run
    def timed(*args):
        c0 = time.process_time()
        try:
            return run(*args)
        finally:
            spent[0] += time.process_time() - c0
    kernel._kernel.run = timed
best, best_kernel = float("inf"), float("inf")
for _ in range(repeats):
    spent[0] = 0.0
    c0 = time.process_time()
    Navigator(cfg).run(t, gyro, accel)
    best = min(best, time.process_time() - c0)
    best_kernel = min(best_kernel, spent[0])
print(json.dumps({"n": int(t.shape[0]), "cpu_s": best, "kernel_s": best_kernel,
                  "backend": kernel.BACKEND}))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", default=".", help="comma-separated checkouts (PYTHONPATH each)")
    ap.add_argument("--states", type=int, default=15)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    import numpy as np

    from zupt_ros import NavConfig
    from zupt_ros.core.sim import ImuNoise, simulate_walk

    cfg = NavConfig()
    w = simulate_walk(args.minutes * 60, rate_hz=args.rate, path="loop", seed=1,
                      noise=ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s))
    trees = [str(Path(p).resolve()) for p in args.trees.split(",")]
    with tempfile.TemporaryDirectory() as d:
        for name, arr in (("t", w.t_s), ("gyro", w.gyro_rad_s), ("accel", w.accel_m_s2)):
            np.save(Path(d) / f"{name}.npy", np.ascontiguousarray(arr))
        print(f"walk: {w.t_s.shape[0]} samples, {args.minutes:g} min at {args.rate:g} Hz, "
              f"{args.states} states; best of {args.repeats} per child, CPU time")
        for r in range(args.rounds):
            for tree in trees:
                env = {**os.environ, "PYTHONPATH": tree}
                env.pop("ZUPT_ROS_KERNEL", None)
                # cwd: the data directory, so that `-c`'s '' on sys.path holds no checkout
                out = subprocess.run([sys.executable, "-c", CHILD, d, str(args.states),
                                      str(args.repeats)], env=env, capture_output=True,
                                     text=True, cwd=d)
                if out.returncode != 0:
                    raise SystemExit(f"child failed ({tree}): {out.stderr[-2000:]}")
                m = json.loads(out.stdout.strip().splitlines()[-1])
                print(f"round {r + 1} {tree}: {m['n'] / m['cpu_s']:9.0f} samples per CPU "
                      f"second ({m['backend']}; kernel {m['kernel_s'] / m['n'] * 1e6:.2f} us/"
                      f"sample, {100 * m['kernel_s'] / m['cpu_s']:.0f} % of the run)")


if __name__ == "__main__":
    main()
