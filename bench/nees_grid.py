"""Benchmark: NEES of the default filter over IMU grades, sample rates, gaits and walk lengths.

Each cell is `bench/nees_monte_carlo.py`'s default case (`one_walk`: a loop walked from the
filter's own model: biases from the configured priors, bias random walks, ARW / VRW, the gyro
scale error as the filter carries it, the stance velocity w / s), with the configuration's
imu.* datasheet values set to the simulated IMU's (the walk is drawn from them and the filter
is told them; every other key is the default). The grid:
- IMU grade: ARW 0.1 / 0.5 / 2 / 5 deg/sqrt(h), VRW, bias priors and bias random walks the
  default's (ARW 2: VRW 1 mg/sqrt(Hz), gyro bias 100 deg/h, its walk 10 deg/h/sqrt(h),
  accelerometer bias 5000 micro-g, its walk 1000 micro-g/sqrt(h)) scaled by ARW / 2, so
  tactical (0.1: VRW 0.05, 5 deg/h) to consumer MEMS (5: VRW 2.5, 250 deg/h);
- rate 100 / 200 / 800 Hz; gait: the simulator's walk / fast_walk / jog (`sim.GAITS`: heel
  strikes, stance rocking and slide); length 60 s and 300 s (one closed loop each).
Printed per cell: the mean NEES of the final horizontal position over the seeds against the
chi-square 95 % band of that mean (2 dof, N seeds: chi2(2N) / N), the fraction of seeds inside
3 sigma (NEES <= 9), the variance ratio trace(mean P) / mean |e|^2 (1 matched, > 1
conservative), and the largest relative decrease of the heading sigma after alignment, sample
to sample and stance end to stance end, over the seeds (0: it never decreases).

Stance velocity (``--velocity``): ``truth`` (default) moves the foot (`sim.with_stance_velocity`)
and the ZUPT measures zero, as in real use, on the compiled kernel; ``z`` hands it to the ZUPT as
its measurement as `bench/nees_monte_carlo.py` does by default (Python ZUPTs, ~12x slower; the
invariant ZUPT then reads z as a heading reference, which shrinks the heading sigma; README).
Stance: the simulator's true stance (``--stance true``, the filter's consistency alone; the
detector does not see the truth-velocity foot as still).

    python bench/nees_grid.py [--seeds 50] [--long-seeds 20] [--grades 0.1,0.5,2,5]
        [--rates 100,200,800] [--gaits walk,fast_walk,jog] [--seconds 60,300]
        [--sim-off w --set zupt.sigma_mps=0.05] [--out grid.jsonl]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))
import nees_monte_carlo as mc  # noqa: E402  (the machinery: one_walk, its draws and sources)

from zupt_ros import NavConfig  # noqa: E402

DEFAULT_ARW = 2.0  # deg/sqrt(h): the grade whose datasheet values are the configuration's
SCALED = ("accel_vrw_mg_rt_hz", "gyro_bias_sigma_deg_h", "gyro_bias_rw_deg_h_rt_h",
          "accel_bias_sigma_ug", "accel_bias_rw_ug_rt_h")


def grade_keys(arw_deg_rt_h: float) -> dict:
    """The imu.* datasheet values of the grade of ARW ``arw_deg_rt_h`` (deg/sqrt(h)): the
    default's, scaled by ARW / 2."""
    imu = NavConfig().imu
    k = arw_deg_rt_h / DEFAULT_ARW
    return {"imu.gyro_arw_deg_rt_h": arw_deg_rt_h,
            **{f"imu.{name}": getattr(imu, name) * k for name in SCALED}}


def _walk(job):
    cell, seed, args = job
    return cell, mc.one_walk(*args)


def summarise(out: list, seeds: int) -> dict:
    """The printed figures of one cell from its `one_walk` results."""
    err = np.array([o[0] for o in out])
    cov = np.array([o[1] for o in out])
    nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * seeds) / seeds
    mean = float(nees.mean())
    return dict(seeds=seeds, band=[float(lo), float(hi)], nees=mean,
                verdict="in" if lo < mean < hi else ("HIGH" if mean >= hi else "low"),
                median=float(np.median(nees)), inside3=float(np.mean(nees <= 9.0)),
                ratio=float(np.trace(cov.mean(axis=0)) / np.mean(np.sum(err * err, axis=1))),
                err_rms_m=float(np.sqrt(np.mean(np.sum(err * err, axis=1)))),
                drop_sample=float(max(o[2][0] for o in out)),
                drop_stance=float(max(o[2][1] for o in out)),
                gated=float(np.mean([o[2][2] for o in out])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grades", default="0.1,0.5,2,5", help="ARW values, deg/sqrt(h)")
    ap.add_argument("--rates", default="100,200,800")
    ap.add_argument("--gaits", default="walk,fast_walk,jog")
    ap.add_argument("--seconds", default="60,300")
    ap.add_argument("--seeds", type=int, default=50, help="seeds of walks up to 60 s")
    ap.add_argument("--long-seeds", type=int, default=20, help="seeds of longer walks")
    ap.add_argument("--case", default="default", choices=("default", "default-M"))
    ap.add_argument("--velocity", choices=("truth", "z"), default="truth")
    ap.add_argument("--stance", choices=("true", "detector"), default="true")
    ap.add_argument("--sim-off", default="", help=f"sources not drawn: {','.join(mc.SOURCES)}")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a filter key changed (not the draw)")
    ap.add_argument("--impact-s", type=float, default=None,
                    help="heel-strike duration replacing the gaits' (s; they have 0.03)")
    ap.add_argument("--out", default="", help="append one JSON line per cell")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    off = frozenset(x for x in args.sim_off.split(",") if x)
    if off - set(mc.SOURCES):
        ap.error(f"sources are {mc.SOURCES}")
    if args.velocity == "truth" and args.stance == "detector":
        ap.error("--velocity truth moves the foot in stance: use --stance true")
    overrides = dict((k, mc._value(v)) for k, v in (x.split("=", 1) for x in args.set))
    cells = [(float(g), float(r), gait, float(s))
             for s in args.seconds.split(",") for r in args.rates.split(",")
             for gait in args.gaits.split(",") for g in args.grades.split(",")]
    seeds = {c: args.seeds if c[3] <= 60.0 else args.long_seeds for c in cells}
    jobs = [(c, seed, (args.case, seed, c[3], args.stance == "detector", off, overrides, c[1],
                       c[2], grade_keys(c[0]), args.velocity, args.impact_s))
            for c in cells for seed in range(seeds[c])]
    jobs.sort(key=lambda j: -j[0][1] * j[0][3])  # the longest first: the pool ends evenly
    print(f"{args.case} filter, imu.* = the simulated grade's; {args.stance} stance, stance "
          f"velocity {'in the truth' if args.velocity == 'truth' else 'as the ZUPT z'}; "
          f"{args.seeds} seeds (<= 60 s), {args.long_seeds} (longer)"
          + (f"; not drawn: {','.join(sorted(off))}" if off else "")
          + (f"; filter: {overrides}" if overrides else "")
          + (f"; impact {args.impact_s:g} s" if args.impact_s is not None else ""), flush=True)
    t0 = time.time()
    results = {c: [] for c in cells}
    with ProcessPoolExecutor(args.workers) as pool:
        for cell, res in pool.map(_walk, jobs, chunksize=1):
            results[cell].append(res)
    print(f"({len(jobs)} walks in {time.time() - t0:.0f} s)")
    print(f"{'ARW':>4s} {'Hz':>4s} {'gait':9s} {'s':>4s} {'N':>3s} {'band':>12s} {'NEES':>6s} "
          f"{'':4s} {'median':>6s} {'in3s':>5s} {'P/e2':>5s} {'rms m':>6s} "
          f"{'drop/sample':>11s} {'drop/stance':>11s} {'gated':>6s}")
    for c in sorted(cells):
        row = summarise(results[c], seeds[c])
        lo, hi = row["band"]
        print(f"{c[0]:4g} {c[1]:4g} {c[2]:9s} {c[3]:4g} {row['seeds']:3d} "
              f"[{lo:.2f}, {hi:.2f}] {row['nees']:6.2f} {row['verdict']:4s} "
              f"{row['median']:6.2f} {100 * row['inside3']:4.0f}% {row['ratio']:5.2f} "
              f"{row['err_rms_m']:6.2f} {row['drop_sample']:11.1e} {row['drop_stance']:11.1e} "
              f"{row['gated']:6.1f}",
              flush=True)
        if args.out:
            with open(args.out, "a") as fh:
                fh.write(json.dumps(dict(arw=c[0], rate_hz=c[1], gait=c[2], seconds=c[3],
                                         case=args.case, velocity=args.velocity,
                                         off=sorted(off), overrides=overrides, **row)) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
