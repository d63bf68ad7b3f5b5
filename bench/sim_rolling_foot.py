"""Benchmark: the rolling foot's consider term (`zupt.roll_lever_sigma_m`) on simulated walks
whose IMU sits h above the point the foot rolls about (`GaitSpec.roll_lever_m`).

Per gait preset (walk, fast walk, jog, run: `sim.GAITS`, stance roll 5-30 deg/s), per true lever
h (--levers, m) and per filter sigma of h (--sigmas, m; 0 = the term off), ``--seeds`` seeded
``--seconds`` walks at 200 Hz (--path straight north by default, mounting roll 0.05, pitch -0.1
rad), navigated end to end with `NavConfig()` (the default detector; --true-stance: the
simulator's stance) but for that sigma. The IMU
is drawn from the filter's own model, as `bench/nees_monte_carlo.py`'s default case: ARW / VRW,
biases from the configured prior, bias random walks, a constant gyro scale / misalignment matrix
with entries N(0, `filter.gyro_scale_sigma`^2) (--no-scale-error: none); the foot's own stance
motion is the preset's.

Printed per row (pooled over the seeds):
- short %: the stride shortfall, 100 (1 - sum |d p_est| / sum |d p_true|) over the strides from
  mid-stance to mid-stance; pred %: its first-order prediction 100 h R T / L (R the preset's
  stance roll rate, T its stride period, L its stride length);
- end / rms: the final and all-row horizontal error (m, mean over the seeds);
- in3s all / end: the truth inside the 3-sigma ellipse (Mahalanobis radius 3, 2 dof:
  p = 0.989 for a consistent filter) over all rows after alignment, and at the end;
- NEES: the mean horizontal NEES at the end (2 for a consistent filter; its chi-square 95 %
  band over the seeds is printed in the header).

--scale-transfer N: instead, N seeded 30-s jogs (h = 0, true stance) whose only IMU error is a
gyro scale / misalignment matrix M (entries N(0, 0.01^2)), and the least-squares slope of the
stride shortfall on each entry of M (% per 1 % entry): which of them lengthen the strides.

    PYTHONPATH=. python bench/sim_rolling_foot.py [--seeds 8] [--seconds 40] \
        [--gaits walk,fast_walk,jog,run] [--levers 0,0.05,0.1] [--sigmas 0.1,0] \
        [--path straight] [--true-stance] [--no-scale-error] [--scale-transfer N]
"""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy import stats

from zupt_ros import NavConfig, Navigator
from zupt_ros.core.sim import GAITS, ImuNoise, noise_from_model, simulate_walk

RATE_HZ = 200.0
MOUNT = (0.05, -0.1, 0.0)
D_MAX = 3.0  # Mahalanobis radius of the 3-sigma ellipse (2 dof: p = 0.9889)


def rolling_walk(gait: str, lever_m: float, seed: int, seconds: float, path: str = "straight",
                 scale_error: bool = True):
    """One seeded simulated walk of ``gait`` with the IMU ``lever_m`` above the rolling point,
    its IMU errors drawn from the default configuration's own model (``scale_error`` False:
    without the gyro scale / misalignment matrix)."""
    cfg = NavConfig()
    noise = noise_from_model(cfg.imu, np.random.default_rng(3000 + seed),
                             cfg.filter.gyro_scale_sigma if scale_error else 0.0)
    spec = dataclasses.replace(GAITS[gait], roll_lever_m=lever_m)
    return simulate_walk(seconds, rate_hz=RATE_HZ, gait=spec, noise=noise, seed=seed, path=path,
                         mounting_rpy_rad=MOUNT)


def mahalanobis(walk, res):
    """Per row from the first aligned one whose horizontal position covariance is regular (at
    the alignment itself it is zero: the start is the origin): horizontal error (m) against the
    truth moved to the start, and its Mahalanobis distance under that covariance."""
    aligned = int(np.argmax(res.aligned))
    det = np.linalg.det(res.position_covariance[:, :2, :2])
    first = aligned + int(np.argmax(det[aligned:] > 0.0))
    truth = walk.position_m[first:, :2] - walk.position_m[aligned, :2]
    e = res.position[first:, :2] - res.position[aligned, :2] - truth
    p = res.position_covariance[first:, :2, :2]
    d2 = np.einsum("ni,ni->n", e, np.linalg.solve(p, e[:, :, None])[:, :, 0])
    return first, e, np.sqrt(d2)


def stride_shortfall(walk, res, first: int) -> tuple[float, float]:
    """(sum |d p_est|, sum |d p_true|) over the strides between the mid-stances after ``first``."""
    st = walk.stance.astype(int)
    on = np.flatnonzero(np.diff(st) == 1) + 1
    off = np.flatnonzero(np.diff(st) == -1) + 1
    mids = [(a + off[off > a][0]) // 2 for a in on if a > first and (off > a).any()]
    if len(mids) < 2:
        return 0.0, 0.0
    est = np.diff(res.position[mids, :2], axis=0)
    true = np.diff(walk.position_m[mids, :2], axis=0)
    return float(np.hypot(*est.T).sum()), float(np.hypot(*true.T).sum())


def one(args) -> dict:
    gait, lever_m, sigma_m, seed, seconds, path, true_stance, scale_error = args
    walk = rolling_walk(gait, lever_m, seed, seconds, path, scale_error)
    cfg = NavConfig().replace(**{"zupt.roll_lever_sigma_m": sigma_m})
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                             stance=walk.stance if true_stance else None)
    first, e, d = mahalanobis(walk, res)
    est_m, true_m = stride_shortfall(walk, res, first)
    err = np.hypot(*e.T)
    return {"est_m": est_m, "true_m": true_m, "end_m": float(err[-1]),
            "rms_m": float(np.sqrt(np.mean(err**2))), "in_all": float(np.mean(d <= D_MAX)),
            "in_end": float(d[-1] <= D_MAX), "nees_end": float(d[-1] ** 2)}


def scale_transfer(seed: int) -> tuple:
    """(stride shortfall %, the 9 entries of M) of one jog whose only IMU error is M."""
    m = np.random.default_rng(500 + seed).normal(0.0, 0.01, 9)
    walk = simulate_walk(30, rate_hz=RATE_HZ, gait="jog", seed=None, mounting_rpy_rad=MOUNT,
                         noise=ImuNoise(gyro_scale_misalignment=tuple(m)))
    res = Navigator(NavConfig()).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                                     stance=walk.stance)
    first, _, _ = mahalanobis(walk, res)
    est_m, true_m = stride_shortfall(walk, res, first)
    return (100 * (1 - est_m / true_m), *m)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--gaits", default="walk,fast_walk,jog,run")
    ap.add_argument("--levers", default="0,0.05,0.1")
    ap.add_argument("--sigmas", default="0.1,0")
    ap.add_argument("--path", default="straight")
    ap.add_argument("--true-stance", action="store_true",
                    help="ZUPT the simulator's true stance instead of the default detector's")
    ap.add_argument("--no-scale-error", action="store_true",
                    help="leave the gyro scale / misalignment matrix out of the simulated IMU")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scale-transfer", type=int, default=0, metavar="N")
    args = ap.parse_args(argv)
    if args.scale_transfer:
        with ProcessPoolExecutor(args.workers) as pool:
            rows = np.array(list(pool.map(scale_transfer, range(args.scale_transfer))))
        y, x = rows[:, 0], rows[:, 1:]
        coef = np.linalg.lstsq(np.c_[np.ones(len(y)), x], y, rcond=None)[0]
        print(f"{len(y)} jogs, M only: shortfall {y.mean():.3f} % mean, {y.std():.3f} % sd; "
              f"intercept {coef[0]:.3f} %; slope per 1 % entry of M (rows = sensor axes):")
        print(np.array2string((coef[1:] * 0.01).reshape(3, 3), precision=3))
        return 0
    levers = [float(x) for x in args.levers.split(",")]
    sigmas = [float(x) for x in args.sigmas.split(",")]
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * args.seeds) / args.seeds
    stance = "true stance" if args.true_stance else "default detector"
    imu = "" if not args.no_scale_error else ", no gyro scale error"
    print(f"{args.seeds} seeds, {args.seconds:g}-s {args.path} walks at {RATE_HZ:g} Hz, {stance}"
          f"{imu}; end NEES chi-square 95 % band (2 dof): [{lo:.2f}, {hi:.2f}]; 3-sigma "
          f"containment of a consistent filter: 98.9 %")
    print(f"{'gait':9s} {'h m':>5s} {'sig m':>5s} | {'short %':>7s} {'pred %':>6s} | "
          f"{'end m':>6s} {'rms m':>6s} | {'in3s all':>8s} {'end':>5s} | {'NEES':>6s}")
    with ProcessPoolExecutor(args.workers) as pool:
        for gait in args.gaits.split(","):
            g = GAITS[gait]
            for lever in levers:
                for sigma in sigmas:
                    jobs = [(gait, lever, sigma, s, args.seconds, args.path, args.true_stance,
                             not args.no_scale_error)
                            for s in range(args.seeds)]
                    rows = list(pool.map(one, jobs))
                    est = sum(r["est_m"] for r in rows)
                    true = sum(r["true_m"] for r in rows)
                    pred = 100 * lever * g.stance_rate_rad_s * g.stride_period_s
                    pred /= g.stride_length_m
                    nees = np.mean([r["nees_end"] for r in rows])
                    flag = "" if lo <= nees <= hi else (" low" if nees < lo else " HIGH")
                    print(f"{gait:9s} {lever:5.2f} {sigma:5.2f} | {100 * (1 - est / true):7.2f} "
                          f"{pred:6.2f} | {np.mean([r['end_m'] for r in rows]):6.3f} "
                          f"{np.mean([r['rms_m'] for r in rows]):6.3f} | "
                          f"{100 * np.mean([r['in_all'] for r in rows]):7.1f}% "
                          f"{100 * np.mean([r['in_end'] for r in rows]):4.0f}% | "
                          f"{nees:6.2f}{flag}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
