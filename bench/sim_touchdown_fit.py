"""The touchdown fit (`clip_repair`) on simulated clipped gaits: where its error comes from.

For each case (gait, gyro clip level) and seed: the simulated walk (40 s, 200 Hz, 0.5 deg/sqrt(h),
0.2 mg/sqrt(Hz), the mounting of test_pipeline) navigated with the fit (the default) and without
(filter.clip_touchdown_max_ms = 0), the gyro range either learnt by the gate (the default, no range
configured) or given (imu.gyro_range_rad_s at the clip level, so every clip is flagged from the
first one). Printed per case, means over the seeds:

- all: RMSE over every output row after alignment (test_pipeline's metric). A row whose sample is
  held by `PeakRepair` reports the last navigated state, so the fit's longer hold (until the
  footfall) shows here as output latency, not as a worse trajectory;
- foot: RMSE at the middle sample of each true stance (the foot-prints, as the accuracy bench);
- end: the final horizontal error;
- dA: per fitted clip, mean |A - A_true| (deg) of the parabola's excess rotation and of the fitted
  one, A_true = the true rate's excess over the reading summed over the clip's samples (first
  fit of each run apart: `first`, when the state it starts from is still wrong).

    PYTHONPATH=. python bench/sim_touchdown_fit.py [--seeds 6] [--only jog:600,run:1000]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from zupt_ros.core import clip_repair
from zupt_ros.core.config import NavConfig
from zupt_ros.core.pipeline import Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk

NOISE = ImuNoise(math.radians(0.5) / 60.0, 0.2e-3 * 9.80665)
CASES = (("jog", 600.0), ("jog", 800.0), ("run", 700.0), ("run", 850.0), ("run", 1000.0),
         ("fast_walk", 400.0))


def _instrument(records, walk):
    """Wrap `PeakRepair._fit` to record (parabola A, fitted A, true A) per clip (rad)."""
    original = clip_repair.PeakRepair._fit
    rate = walk.rate_hz

    def fit(self, rows, runs, first, last):
        def area(axis, readings, rates):
            return sum(abs(rates(j)[axis] - readings[j]) for j in readings) / rate

        true = [area(a, r, lambda j: walk.true_gyro_rad_s[int(round(rows[j][0] * rate))])
                for a, r in runs]
        par = [area(a, r, lambda j: rows[j][1]) for a, r in runs]
        ok = original(self, rows, runs, first, last)
        fitted = [area(a, r, lambda j: rows[j][1]) for a, r in runs]
        records.extend(zip(par, fitted, true, strict=True))
        return ok

    return original, fit


def _one(gait, clip_deg_s, seed, touchdown_ms, known_range):
    w = simulate_walk(40, rate_hz=200.0, gait=gait, noise=NOISE, seed=seed,
                      gyro_range_rad_s=math.radians(clip_deg_s),
                      mounting_rpy_rad=(0.05, -0.1, 0.0))
    over = {"filter.clip_touchdown_max_ms": touchdown_ms}
    if known_range:
        over["imu.gyro_range_rad_s"] = math.radians(clip_deg_s) * 0.9999
    records = []
    original, fit = _instrument(records, w)
    clip_repair.PeakRepair._fit = fit
    try:
        res = Navigator(NavConfig().replace(**over)).run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    finally:
        clip_repair.PeakRepair._fit = original
    first = int(np.argmax(res.aligned))
    truth = w.position_m[:, :2] - w.position_m[first, :2]
    err = np.hypot(*(res.position[:, :2] - truth).T)
    edges = np.flatnonzero(np.diff(np.r_[0, w.stance.astype(int), 0]))
    mids = np.array([(s + e) // 2 for s, e in zip(edges[::2], edges[1::2], strict=True)])
    mids = mids[mids > first]
    rec = np.degrees(np.array(records)) if records else np.zeros((0, 3))
    return (float(np.sqrt(np.mean(err[first:] ** 2))), float(np.sqrt(np.mean(err[mids] ** 2))),
            float(err[-1]), rec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--only", default="", help="gait:clip_deg_s,... (default: all cases)")
    args = ap.parse_args()
    cases = CASES if not args.only else [
        (c.split(":")[0], float(c.split(":")[1])) for c in args.only.split(",")]
    print("case              range  | all fit/off   | foot fit/off  | end fit/off   | "
          "dA par/fit (deg)  first par/fit")
    for known in (False, True):
        for gait, clip in cases:
            rows, recs, firsts = [], [], []
            for seed in range(1, args.seeds + 1):
                on = _one(gait, clip, seed, 800.0, known)
                off = _one(gait, clip, seed, 0.0, known)
                rows.append(on[:3] + off[:3])
                if len(on[3]):
                    firsts.append(on[3][0])
                    recs.append(on[3][1:])
            a = np.mean(rows, axis=0)
            r = np.concatenate(recs) if recs else np.zeros((0, 3))
            f = np.array(firsts) if firsts else np.full((1, 3), np.nan)
            da_par, da_fit = np.mean(np.abs(r[:, 0] - r[:, 2])), np.mean(np.abs(r[:, 1] - r[:, 2]))
            print(f"{gait:9s} {clip:5.0f}  {'given' if known else 'learnt'} | "
                  f"{a[0]:5.2f} {a[3]:5.2f} | {a[1]:5.2f} {a[4]:5.2f} | {a[2]:5.2f} {a[5]:5.2f} | "
                  f"{da_par:5.2f} {da_fit:5.2f}   {np.mean(np.abs(f[:, 0] - f[:, 2])):5.2f} "
                  f"{np.mean(np.abs(f[:, 1] - f[:, 2])):5.2f}", flush=True)


if __name__ == "__main__":
    main()
