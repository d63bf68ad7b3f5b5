"""Diagnostic: why the default filter's NEES is over-confident on longer loops of the NEES bench.

The default case of `bench/nees_monte_carlo.py` with the gyro scale error left out of both the
draw and the filter (it would mask the rest), over ``--seconds`` loops: at the end, the heading
error (deg RMS over the seeds) against the filter's heading sigma, the vertical gyro bias error
against its sigma (deg/h), the NEES of the (heading, vertical bias) pair (2 dof, ~2 when
consistent), the horizontal position NEES, and the gated ZUPTs per walk.

The stance velocity the bench hands the ZUPT as its measurement z (``--draw``: ``ws`` both parts,
``w`` the fast part, ``s`` the stance-common part, ``none`` z = 0, the real use) has two effects
on the heading:
- the invariant ZUPT's H = [-[z x] I 0] reads z as a known world-frame velocity, so as a heading
  reference; ``--no-z-rotation`` runs the Python filter with H = [0 I 0] instead, as a z = 0
  ZUPT has (the bench's z is noise, not a velocity of the world);
- every gated ZUPT (NIS above ``zupt.innovation_gate``, about 1 in 1000 of a consistent filter's)
  zeroes the cross-covariance of the navigation states with the biases
  (`ekf._bias_held_update`), so also the heading's with the vertical gyro bias, after which the
  heading variance grows as (sigma_b tau)^2 from the gate on, not as sigma_b^2 (t + tau)^2;
  ``--gate-off`` (zupt.innovation_gate = 0) shows the heading without it.

    python bench/nees_heading_diagnostics.py [--seeds 40] [--seconds 120] [--draw ws]
        [--no-z-rotation] [--gate-off]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

MOUNT = (0.1, -0.2, 0.0)


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


def one_walk(args) -> tuple:
    """(heading error (rad), vertical bias error (rad/s), 2x2 covariance of the pair, gated
    ZUPTs, pair NEES, horizontal position NEES) of one seeded walk."""
    seed, seconds, draw, gate_off = args
    from zupt_ros import NavConfig, Navigator
    from zupt_ros.core.sim import ImuNoise, simulate_walk
    cfg = NavConfig().replace(**{"filter.gyro_scale_sigma": 0.0,
                                 **({"zupt.innovation_gate": 0.0} if gate_off else {})})
    imu, rate = cfg.imu, 100.0
    rng = np.random.default_rng(2000 + seed)  # the draws of nees_monte_carlo's default case
    rng.normal(0.0, 0.01, 9)
    gb = rng.normal(0, imu.gyro_bias_sigma_rad_s, 3)
    ab = rng.normal(0, imu.accel_bias_sigma_m_s2, 3)
    noise = ImuNoise(imu.arw_rad_per_sqrt_s, imu.vrw_m_s_per_sqrt_s, gyro_bias_rad_s=tuple(gb),
                     accel_bias_m_s2=tuple(ab),
                     gyro_bias_rw_rad_s_per_sqrt_s=imu.gyro_bias_rw_rad_s_per_sqrt_s,
                     accel_bias_rw_m_s2_per_sqrt_s=imu.accel_bias_rw_m_s2_per_sqrt_s)
    walk = simulate_walk(seconds, rate_hz=rate, noise=noise, seed=seed, mounting_rpy_rad=MOUNT,
                         path="loop")
    n = len(walk.t_s)
    hold = max(1, int(round(cfg.zupt.correlation_s * rate)))
    fast = np.repeat(rng.normal(0.0, cfg.zupt.sigma_mps, (n // hold + 1, 3)), hold, axis=0)[:n]
    stance_index = np.cumsum(np.diff(walk.stance.astype(int), prepend=0) == 1)
    common = rng.normal(0.0, cfg.zupt.stance_velocity_sigma_mps, (n, 3))[stance_index]
    svel = fast * ("w" in draw) + common * ("s" in draw)
    nav = Navigator(cfg)
    res = nav.run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance,
                  stance_velocity_mps=svel)
    up = walk.attitude_dcm[-1][2]  # the NED vertical in the sensor frame
    psi = math.remainder(_yaw(res.attitude[-1]) - _yaw(walk.attitude_q_wxyz[-1]), 2 * math.pi)
    dbz = float(up @ (res.gyro_bias[-1] - gb))  # the truth's bias random walk left aside
    rows = np.zeros((2, 15))
    rows[0, 2], rows[1, 9:12] = 1.0, up
    pair = rows @ nav.ekf.cov @ rows.T
    x = np.array([psi, dbz])
    e = res.position[-1, :2] - walk.position_m[-1, :2]
    return (psi, dbz, pair, nav.ekf.gated_zupts, float(x @ np.linalg.solve(pair, x)),
            float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e)))


def _no_z_rotation() -> None:
    """The invariant ZUPT with a given z takes H = [0 I 0] (a z = 0 ZUPT's): the Python filter,
    with `ekf.kalman._skew` returning zeros there."""
    os.environ["ZUPT_ROS_KERNEL"] = "python"  # before the kernel is imported
    import types

    from zupt_ros.core import ekf, kalman
    names = {k: getattr(kalman, k) for k in dir(kalman) if not k.startswith("__")}
    ekf.kalman = types.SimpleNamespace(**{**names, "_skew": lambda z: np.zeros((3, 3))})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--draw", choices=("ws", "w", "s", "none"), default="ws")
    ap.add_argument("--no-z-rotation", action="store_true")
    ap.add_argument("--gate-off", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    if args.no_z_rotation:
        _no_z_rotation()  # forked workers inherit it
    jobs = [(seed, args.seconds, args.draw, args.gate_off) for seed in range(args.seeds)]
    with ProcessPoolExecutor(args.workers) as pool:
        out = list(pool.map(one_walk, jobs))
    psi = np.array([o[0] for o in out])
    dbz = np.array([o[1] for o in out])
    pair = np.mean([o[2] for o in out], axis=0)
    deg_h = math.degrees(1.0) * 3600.0
    print(f"{args.seeds} seeds, {args.seconds:g}-s loops, z draw {args.draw}"
          f"{', H = [0 I 0]' if args.no_z_rotation else ''}{', gate off' if args.gate_off else ''}"
          f": heading error {math.degrees(np.sqrt(np.mean(psi ** 2))):.2f} deg RMS, sigma "
          f"{math.degrees(math.sqrt(pair[0, 0])):.2f}; vertical bias error "
          f"{np.sqrt(np.mean(dbz ** 2)) * deg_h:.1f} deg/h RMS, sigma "
          f"{math.sqrt(pair[1, 1]) * deg_h:.1f}; pair NEES {np.mean([o[4] for o in out]):.2f}; "
          f"position NEES {np.mean([o[5] for o in out]):.2f}; gated ZUPTs per walk "
          f"{np.mean([o[3] for o in out]):.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
