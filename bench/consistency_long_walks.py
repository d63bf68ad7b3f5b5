"""Benchmark: covariance consistency of the default filter on long simulated loops (prints).

Per seed: a loop walk of ``--minutes`` at ``--rate`` Hz, IMU noise equal to the configuration's
datasheet values (ARW, VRW; no bias; ``--scale-sigma`` adds a constant gyro scale-factor /
misalignment matrix M, entries N(0, sigma^2), `sim.ImuNoise.gyro_scale_misalignment`),
navigated end to end by `Navigator` with the configured detector (``--stance detector``, the
default) or with the simulator's true stance (``--stance true``: the filter's consistency
alone). Printed per formulation: the fraction of seeds whose final horizontal error lies
inside the 3-sigma ellipse (Mahalanobis d <= 3, 2 dof), the median d, the mean NEES d^2 against
its chi-square 95 % band (2 dof, mean over the seeds), the heading error and sigma at the end,
the largest relative drop of the heading sigma from one aligned sample to the next (0 when it
never decreases), and the vertical gyro bias estimate.

    python bench/consistency_long_walks.py [--minutes 120] [--seeds 20] [--formulation both]
        [--stance detector|true] [--scale-sigma 0.01] [--gait walk]
"""

from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from zupt_ros import NavConfig, Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk
from zupt_ros.core.so3 import dcm_to_euler, quaternion_to_dcm


def long_loop(seed: int, minutes: float, rate_hz: float, flat: dict, stance: str = "detector",
              scale_sigma: float = 0.0, gait: str | None = None) -> dict:
    """One seeded loop: the figures `main` prints (errors m, angles deg, bias deg/h)."""
    cfg = NavConfig().replace(**flat)
    m = np.random.default_rng(1000 + seed).normal(0.0, scale_sigma, 9) if scale_sigma else ()
    noise = ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s,
                     gyro_scale_misalignment=tuple(m))
    walk = simulate_walk(minutes * 60.0, rate_hz=rate_hz, path="loop", seed=seed, noise=noise,
                         gait=gait)
    nav = Navigator(cfg)
    res = nav.run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                  stance=walk.stance if stance == "true" else None)
    e = res.position[-1, :2] - walk.position_m[-1, :2]
    d = math.sqrt(float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e)))
    yaw_est = dcm_to_euler(quaternion_to_dcm(res.attitude[-1]))[2]
    yaw_true = dcm_to_euler(quaternion_to_dcm(walk.attitude_q_wxyz[-1]))[2]
    yaw_var = res.attitude_covariance[:, 2, 2]
    first = int(np.argmax(res.aligned))
    sig = np.sqrt(yaw_var[first + 1:])
    drop = float(np.max((sig[:-1] - sig[1:]) / sig[1:], initial=0.0))
    return dict(d=d, err_m=float(np.hypot(*e)),
                yaw_err_deg=math.degrees(math.remainder(yaw_est - yaw_true, 2 * math.pi)),
                yaw_sigma0_deg=math.degrees(math.sqrt(yaw_var[first + 1])),
                yaw_sigma_deg=math.degrees(math.sqrt(yaw_var[-1])),
                yaw_sigma_max_drop=max(drop, 0.0),
                bias_z_deg_h=math.degrees(nav.ekf.bg[2]) * 3600.0)


def run_seeds(seeds, minutes: float, rate_hz: float, flat: dict, workers: int = 2,
              **kwargs) -> list:
    with ProcessPoolExecutor(workers) as pool:
        futures = [pool.submit(long_loop, s, minutes, rate_hz, flat, **kwargs) for s in seeds]
        return [f.result() for f in futures]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=120.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--formulation", choices=("both", "invariant", "standard"), default="both")
    ap.add_argument("--stance", choices=("detector", "true"), default="detector")
    ap.add_argument("--scale-sigma", type=float, default=0.0,
                    help="sigma of each entry of a constant gyro scale/misalignment matrix M")
    ap.add_argument("--gait", default=None, help="a sim.GAITS preset (default: GaitSpec())")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a configuration key changed for the run (YAML value)")
    args = ap.parse_args()
    import yaml
    from scipy import stats

    flat = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.set)}
    forms = ("invariant", "standard") if args.formulation == "both" else (args.formulation,)
    print(f"{args.seeds} seeds, {args.minutes:g}-min loops at {args.rate:g} Hz, {args.stance} "
          f"stance, gait {args.gait or 'GaitSpec()'}, IMU noise = the configuration's ARW / VRW, "
          f"no bias, gyro M sigma {args.scale_sigma:g}; changed keys: {flat or 'none'}")
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * args.seeds) / args.seeds
    for form in forms:
        rows = run_seeds(range(args.seeds), args.minutes, args.rate,
                         {**flat, "filter.formulation": form}, stance=args.stance,
                         scale_sigma=args.scale_sigma, gait=args.gait)
        col = {k: np.array([r[k] for r in rows]) for k in rows[0]}
        print(f"\n{form}: final horizontal error inside 3 sigma in "
              f"{100 * np.mean(col['d'] <= 3.0):.0f} % of seeds (target >= 90 %); median d "
              f"{np.median(col['d']):.2f}, max {col['d'].max():.2f}; error median "
              f"{np.median(col['err_m']):.2f} m")
        print(f"  NEES (2 dof) mean {np.mean(col['d'] ** 2):.2f}, chi-square 95 % band "
              f"[{lo:.2f}, {hi:.2f}]")
        print(f"  heading error at the end: rms {np.sqrt(np.mean(col['yaw_err_deg']**2)):.2f} "
              f"deg; heading sigma {np.median(col['yaw_sigma0_deg']):.2f} deg at alignment -> "
              f"{np.median(col['yaw_sigma_deg']):.2f} deg (median); largest relative drop "
              f"sample to sample {col['yaw_sigma_max_drop'].max():.2e}")
        print(f"  vertical gyro bias estimate (truth 0): rms "
              f"{np.sqrt(np.mean(col['bias_z_deg_h']**2)):.2f} deg/h, max |.| "
              f"{np.abs(col['bias_z_deg_h']).max():.2f} deg/h")


if __name__ == "__main__":
    main()
