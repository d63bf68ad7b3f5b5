"""Benchmark: where a long simulated loop leaves its 3-sigma ellipse, and why (prints).

Per seed, the loop of `bench/consistency_long_walks.py` (default configuration, IMU noise = the
configuration's ARW / VRW, no bias, default detector) is navigated in chunks of ``--every``
seconds; at each chunk end the filter's full state is read: heading error and sigma (deg), the
vertical gyro bias estimate and sigma (deg/h, truth 0), the NEES of the (heading, vertical bias)
pair (2 dof), and the final horizontal error's Mahalanobis distance d with its along / across
components (m, against the walking direction of the last stride) and sigmas. ``--table`` prints
the time history of each seed; without it one line per seed at the end.

    python bench/long_loop_diagnostics.py [--minutes 120] [--seeds 20] [--every 600] [--table]
        [--set KEY=VALUE]
"""

from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from zupt_ros import NavConfig, Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk
from zupt_ros.core.so3 import dcm_to_euler, quaternion_to_dcm

DEG, DEG_H = math.degrees(1.0), math.degrees(1.0) * 3600.0


def history(seed: int, minutes: float, every_s: float, flat: dict, rate_hz: float = 100.0):
    """Rows (t_min, yaw_err_deg, yaw_sig_deg, bz_deg_h, bz_sig_deg_h, nees_yaw_bz, d,
    along_m, across_m, sig_along_m, sig_across_m, stances, true_stances)."""
    cfg = NavConfig().replace(**flat)
    noise = ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s)
    walk = simulate_walk(minutes * 60.0, rate_hz=rate_hz, path="loop", seed=seed, noise=noise)
    nav = Navigator(cfg)
    step = int(round(every_s * rate_hz))
    rows, stances, n = [], 0, len(walk.t_s)
    for a in range(0, n, step):
        b = min(n, a + step)
        res = nav.run(walk.t_s[a:b], walk.gyro_rad_s[a:b], walk.accel_m_s2[a:b])
        st = res.stance
        stances += int(np.sum(st[1:] & ~st[:-1]))
        if not nav.aligned:
            continue
        k = b - 1
        ekf = nav.ekf
        cov = ekf.cov
        yaw_err = math.remainder(
            ekf.yaw_rad - dcm_to_euler(quaternion_to_dcm(walk.attitude_q_wxyz[k]))[2],
            2 * math.pi)
        # C_true = (I + [phi x]) C_est: phi_z = yaw_true - yaw_est to first order
        err = np.array([-yaw_err, -ekf.bg[2]])  # truth minus estimate (phi_z, b_z)
        sub = cov[np.ix_([2, 11], [2, 11])]
        nees = float(err @ np.linalg.solve(sub, err))
        e = np.array(ekf.pos[:2]) - walk.position_m[k, :2]
        pc = cov[6:8, 6:8]
        d = math.sqrt(float(e @ np.linalg.solve(pc, e)))
        u = res.walking_direction_ne[-1]
        w = np.array([-u[1], u[0]])
        tru = walk.stance[:b]
        rows.append((b / rate_hz / 60.0, yaw_err * DEG, math.sqrt(cov[2, 2]) * DEG,
                     ekf.bg[2] * DEG_H, math.sqrt(cov[11, 11]) * DEG_H, nees, d,
                     float(e @ u), float(e @ w), math.sqrt(u @ pc @ u), math.sqrt(w @ pc @ w),
                     stances, int(np.sum(tru[1:] & ~tru[:-1]))))
    end = dict(cov=nav.ekf.cov.copy(), pos=np.array(nav.ekf.pos), vel=np.array(nav.ekf.vel),
               q=np.array(nav.ekf.q), true_pos=walk.position_m[-1].copy(),
               true_q=walk.attitude_q_wxyz[-1].copy())
    return rows, end


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=120.0)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--every", type=float, default=600.0, help="snapshot interval, s")
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--save", default=None, help="pickle the final filter states here")
    args = ap.parse_args()
    import yaml
    flat = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.set)}
    with ProcessPoolExecutor(2) as pool:
        out = list(pool.map(history, range(args.seeds), [args.minutes] * args.seeds,
                            [args.every] * args.seeds, [flat] * args.seeds))
    if args.save:
        import pickle
        with open(args.save, "wb") as fh:
            pickle.dump([o[1] for o in out], fh)
    out = [o[0] for o in out]
    hdr = ("  t_min  yaw_err  yaw_sig    bz_est   bz_sig  nees2     d   along  across "
           "sig_al  sig_ac  stances/true")
    fmt = ("{:7.1f} {:8.2f} {:8.2f} {:9.2f} {:8.2f} {:6.2f} {:6.2f} {:7.1f} {:7.1f} {:7.1f} "
           "{:7.1f} {:6d}/{:d}")
    print(f"{args.seeds} seeds, {args.minutes:g}-min loops; changed keys: {flat or 'none'}")
    if args.table:
        for seed, rows in enumerate(out):
            print(f"\nseed {seed}\n{hdr}")
            for r in rows:
                print(fmt.format(*r))
    print(f"\nend of each loop\nseed{hdr}")
    for seed, rows in enumerate(out):
        print(f"{seed:4d}" + fmt.format(*rows[-1]))
    last = np.array([rows[-1] for rows in out])
    print(f"inside 3 sigma: {np.mean(last[:, 6] <= 3):.0%}; NEES(heading, b_z) mean "
          f"{last[:, 5].mean():.2f} (2 dof); heading err rms {np.sqrt(np.mean(last[:, 1]**2)):.1f}"
          f" deg; b_z rms {np.sqrt(np.mean(last[:, 3]**2)):.1f} deg/h, b_z sigma median "
          f"{np.median(last[:, 4]):.1f} deg/h")


if __name__ == "__main__":
    main()
