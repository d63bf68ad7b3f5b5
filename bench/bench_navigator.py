"""Benchmark: Navigator.run and Navigator.push throughput (prints figures; not a test).

Targets: run >= 50,000 samples/s on a 10-minute 100 Hz simulated walk; push median
< 50 microseconds per sample. Both the default (15-state) and the paper's 9-state filter are
measured. Usage: python bench/bench_navigator.py [--minutes 10] [--rate 100]
"""

import argparse
import statistics
import time

from zupt_ros import NavConfig, Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--push-samples", type=int, default=20000)
    args = ap.parse_args()
    cfg0 = NavConfig()
    walk = simulate_walk(args.minutes * 60, rate_hz=args.rate, path="loop", seed=1,
                         noise=ImuNoise(cfg0.imu.arw_rad_per_sqrt_s,
                                        cfg0.imu.vrw_m_s_per_sqrt_s))
    n = len(walk.t_s)
    print(f"walk: {n} samples, {args.minutes:g} min at {args.rate:g} Hz")
    for states in (15, 9):
        cfg = cfg0.replace(**{"filter.states": states})
        best = 0.0
        for _ in range(3):
            nav = Navigator(cfg)
            t0 = time.perf_counter()
            nav.run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
            best = max(best, n / (time.perf_counter() - t0))
        print(f"run  ({states:2d} states): {best:9.0f} samples/s  (target >= 50000: "
              f"{'met' if best >= 50000 else 'NOT met'})")
        nav = Navigator(cfg, rate_hz=args.rate)
        times = []
        for k in range(min(args.push_samples, n)):
            t0 = time.perf_counter()
            nav.push(walk.t_s[k], walk.gyro_rad_s[k], walk.accel_m_s2[k])
            times.append(time.perf_counter() - t0)
        times.sort()
        med = statistics.median(times) * 1e6
        p99 = times[int(0.99 * len(times))] * 1e6
        print(f"push ({states:2d} states): median {med:6.1f} us, p99 {p99:6.1f} us  "
              f"(target median < 50 us: {'met' if med < 50 else 'NOT met'})")


if __name__ == "__main__":
    main()
