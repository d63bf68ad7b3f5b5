"""Benchmark: Monte-Carlo NEES of the final horizontal position, paper setting and default.

Per seed: a ``--seconds`` loop at 100 Hz (sensor mounted at roll 0.1, pitch -0.2 rad), the
horizontal position NEES e^T P^-1 e at the end; printed per case: the mean over ``--seeds``
against its chi-square 95 % band (2 dof), with the simulator's true stance and with the
configured detector (end to end). Cases:
- paper: 9 states, independent ZUPTs of w = 0.01 m/s, no heading or stance-velocity terms, ARW
  2 deg/sqrt(h), VRW 0.5 mg/sqrt(Hz); the ZUPT sees a white stance velocity of sigma w (the
  paper's measurement model made real);
- default: `NavConfig()` on walks drawn from its own model: biases from the configured prior,
  bias random walks, ARW / VRW, a constant gyro scale-factor / misalignment matrix M with
  entries N(0, `filter.gyro_scale_sigma`^2), a stance velocity of sigma w held for
  `zupt.correlation_s` plus one of sigma `zupt.stance_velocity_sigma_mps` common to each
  stance (the test of the same name in test/test_pipeline.py, there with M);
- default-plain: `NavConfig()` on the plain simulator (ARW / VRW only, foot exactly still):
  the sources the default models for real feet are absent, so it is conservative (NEES low).

    python bench/nees_monte_carlo.py [--seeds 50] [--seconds 30]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy import stats

from zupt_ros import NavConfig, Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk

PAPER = NavConfig().replace(**{"filter.states": 9, "zupt.sigma_mps": 0.01,
                               "zupt.correlation_s": 0.0, "filter.gyro_scale_sigma": 0.0,
                               "imu.gyro_arw_deg_rt_h": 2.0, "imu.accel_vrw_mg_rt_hz": 0.5})
MOUNT = (0.1, -0.2, 0.0)


def one_walk(case: str, seed: int, seconds: float, detector: bool) -> float:
    """The final horizontal NEES of one seeded walk."""
    rate = 100.0
    cfg = PAPER if case == "paper" else NavConfig()
    imu = cfg.imu
    rng = np.random.default_rng(2000 + seed)
    svel = None
    if case == "default":
        m = rng.normal(0.0, cfg.filter.gyro_scale_sigma, 9)
        noise = ImuNoise(imu.arw_rad_per_sqrt_s, imu.vrw_m_s_per_sqrt_s,
                         gyro_bias_rad_s=tuple(rng.normal(0, imu.gyro_bias_sigma_rad_s, 3)),
                         accel_bias_m_s2=tuple(rng.normal(0, imu.accel_bias_sigma_m_s2, 3)),
                         gyro_bias_rw_rad_s_per_sqrt_s=imu.gyro_bias_rw_rad_s_per_sqrt_s,
                         accel_bias_rw_m_s2_per_sqrt_s=imu.accel_bias_rw_m_s2_per_sqrt_s,
                         gyro_scale_misalignment=tuple(m))
    else:
        noise = ImuNoise(imu.arw_rad_per_sqrt_s, imu.vrw_m_s_per_sqrt_s)
    walk = simulate_walk(seconds, rate_hz=rate, noise=noise, seed=seed, mounting_rpy_rad=MOUNT,
                         path="loop")
    n = len(walk.t_s)
    if case == "paper":
        svel = rng.normal(0.0, cfg.zupt.sigma_mps, (n, 3))
    elif case == "default":
        hold = max(1, int(round(cfg.zupt.correlation_s * rate)))
        svel = np.repeat(rng.normal(0.0, cfg.zupt.sigma_mps, (n // hold + 1, 3)), hold,
                         axis=0)[:n]
        stance_index = np.cumsum(np.diff(walk.stance.astype(int), prepend=0) == 1)
        svel += rng.normal(0.0, cfg.zupt.stance_velocity_sigma_mps, (n, 3))[stance_index]
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                             stance=None if detector else walk.stance, stance_velocity_mps=svel)
    e = res.position[-1, :2] - walk.position_m[-1, :2]
    return float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--cases", default="paper,default,default-plain")
    args = ap.parse_args(argv)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * args.seeds) / args.seeds
    print(f"{args.seeds} seeds, {args.seconds:g}-s loops at 100 Hz; chi-square 95 % band of the "
          f"mean NEES (2 dof): [{lo:.2f}, {hi:.2f}]")
    for case in args.cases.split(","):
        for detector in (False, True):
            with ProcessPoolExecutor(2) as pool:
                nees = np.array(list(pool.map(one_walk, [case] * args.seeds, range(args.seeds),
                                              [args.seconds] * args.seeds,
                                              [detector] * args.seeds)))
            verdict = "in band" if lo < nees.mean() < hi else "OUT"
            print(f"{case:14s} {'detector' if detector else 'true':8s} stance: mean NEES "
                  f"{nees.mean():.2f} ({verdict}), median {np.median(nees):.2f}, "
                  f"inside 3 sigma {100 * np.mean(nees <= 9.0):.0f} %", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
