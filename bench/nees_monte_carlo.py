"""Benchmark: Monte-Carlo NEES of the final horizontal position, paper setting and default.

Per seed: a ``--seconds`` loop at 100 Hz (sensor mounted at roll 0.1, pitch -0.2 rad), the
horizontal position NEES e^T P^-1 e at the end; printed per case: the mean over ``--seeds``
against its chi-square 95 % band (2 dof), with the simulator's true stance and with the
configured detector (end to end), and the ratio of the filter's mean horizontal variance to the
seeds' mean squared error (trace; 1 = matched, above 1 = conservative). Cases:
- paper: 9 states, independent ZUPTs of w = 0.01 m/s, no heading or stance-velocity terms, ARW
  2 deg/sqrt(h), VRW 0.5 mg/sqrt(Hz); the ZUPT sees a white stance velocity of sigma w (the
  paper's measurement model made real);
- default: `NavConfig()` on walks drawn from its own model: biases from the configured prior,
  bias random walks, ARW / VRW, the gyro scale error as the filter models it (a scale error of
  the rate about the vertical, `sim.ImuNoise.heading_rate_scale`: one constant e ~ N(0, s^2)
  for the walk plus one e_k ~ N(0, s^2) per stride, s = `filter.gyro_scale_sigma`), a stance
  velocity of sigma w held for `zupt.correlation_s` plus one of sigma
  `zupt.stance_velocity_sigma_mps` common to each stance (as test/test_pipeline.py);
- default-M: the same, but the gyro scale error a constant scale / misalignment matrix M with
  entries N(0, s^2) (a physical sensor) instead: the filter's scale term is a bound for it, so
  NEES low by the factor ||A||_F^2 / D^2 of the gait (A = int u w^T dt, u the vertical in the
  sensor frame; 0.77 on this loop, whose foot turns while pitched by up to 30 deg);
- default-plain: `NavConfig()` on the plain simulator (ARW / VRW only, foot exactly still):
  the sources the default models for real feet are absent, so it is conservative (NEES low).

Diagnosis: ``--sim-off`` leaves sources out of the default cases' draw (comma-separated: gbias,
abias, grw, arw_bias (the bias random walks), scale (both scale draws), step (the per-stride
scale part), w (the fast stance velocity), s (the stance-common velocity), arw, vrw), and
``--set section.key=value`` changes the filter's configuration (not the draw): a source left out
of both shows whether its pairing is what moves the NEES.

    python bench/nees_monte_carlo.py [--seeds 50] [--seconds 30] [--cases default,default-M]
        [--stance true,detector] [--sim-off scale --set filter.gyro_scale_sigma=0]
        [--velocity truth]

``--velocity truth``: the default cases' stance velocity (w, s) is the foot's own motion
(`sim.with_stance_velocity`), the ZUPT measuring zero as in real use, instead of the ZUPT's
measurement z (whose heading reference through the invariant H = [-[z x] I 0] is the bench's,
not the world's; README); the detector then sees the foot move, so ``--stance true`` only.
"""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy import stats

from zupt_ros import NavConfig, Navigator
from zupt_ros.core.sim import GAITS, GaitSpec, ImuNoise, simulate_walk, with_stance_velocity

PAPER = NavConfig().replace(**{"filter.states": 9, "zupt.sigma_mps": 0.01,
                               "zupt.correlation_s": 0.0, "filter.gyro_scale_sigma": 0.0,
                               "imu.gyro_arw_deg_rt_h": 2.0, "imu.accel_vrw_mg_rt_hz": 0.5})
MOUNT = (0.1, -0.2, 0.0)
CASES = ("paper", "default", "default-M", "default-plain")
SOURCES = ("gbias", "abias", "grw", "arw_bias", "scale", "step", "w", "s", "arw", "vrw")


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def one_walk(case: str, seed: int, seconds: float, detector: bool, off=frozenset(),
             overrides=None, rate_hz: float = 100.0, gait=None, imu_keys=None,
             velocity: str = "z", impact_s: float | None = None) -> tuple:
    """(final horizontal error (2,), its covariance (2, 2), heading sigma drops) of one seeded
    walk.

    ``rate_hz``, ``gait`` (a `sim.GAITS` name; None: `GaitSpec()`) and ``imu_keys`` (imu.*
    datasheet values, of the model the walk is drawn from and so of the filter too; then
    ``overrides`` on the filter) vary the walk (`bench/nees_grid.py`). ``velocity``: how the
    default cases' stance velocity is made real: ``z`` handed to the ZUPT as its measurement
    (truth still; the invariant ZUPT reads z as a heading reference, README), ``truth`` the
    foot moves at it (`sim.with_stance_velocity`; the ZUPT measures zero, as in real use).
    Heading sigma drops: the largest relative decrease of the filter's heading sigma from one
    sample to the next after alignment, and from one stance's last sample to the next's."""
    rate = rate_hz
    model = PAPER if case == "paper" else NavConfig()  # the model the walk is drawn from
    if imu_keys:
        model = model.replace(**imu_keys)
    cfg = model.replace(**overrides) if overrides else model
    imu, s = model.imu, model.filter.gyro_scale_sigma
    spec = GAITS[gait] if gait else GaitSpec()
    if impact_s is not None:
        spec = dataclasses.replace(spec, impact_s=impact_s)
    rng = np.random.default_rng(2000 + seed)
    svel = None
    if case in ("default", "default-M"):
        m = rng.normal(0.0, s, 9)
        gb = rng.normal(0, imu.gyro_bias_sigma_rad_s, 3)
        ab = rng.normal(0, imu.accel_bias_sigma_m_s2, 3)
        strides = int(seconds / spec.stride_period_s) + 2
        heading = np.random.default_rng(3000 + seed)  # apart: the other draws as before
        e = heading.normal(0.0, s)
        e_k = heading.normal(0.0, s, strides)
        scale = {}
        if "scale" not in off and case == "default-M":
            scale = {"gyro_scale_misalignment": tuple(m)}
        elif "scale" not in off:
            scale = {"heading_rate_scale": e,
                     "heading_rate_scale_per_stride": () if "step" in off else tuple(e_k)}
        noise = ImuNoise(
            0.0 if "arw" in off else imu.arw_rad_per_sqrt_s,
            0.0 if "vrw" in off else imu.vrw_m_s_per_sqrt_s,
            gyro_bias_rad_s=(0.0,) * 3 if "gbias" in off else tuple(gb),
            accel_bias_m_s2=(0.0,) * 3 if "abias" in off else tuple(ab),
            gyro_bias_rw_rad_s_per_sqrt_s=(0.0 if "grw" in off
                                           else imu.gyro_bias_rw_rad_s_per_sqrt_s),
            accel_bias_rw_m_s2_per_sqrt_s=(0.0 if "arw_bias" in off
                                           else imu.accel_bias_rw_m_s2_per_sqrt_s), **scale)
    else:
        noise = ImuNoise(imu.arw_rad_per_sqrt_s, imu.vrw_m_s_per_sqrt_s)
    walk = simulate_walk(seconds, rate_hz=rate, noise=noise, seed=seed, mounting_rpy_rad=MOUNT,
                         path="loop", gait=spec)
    n = len(walk.t_s)
    if case == "paper":
        svel = rng.normal(0.0, model.zupt.sigma_mps, (n, 3))
    elif case in ("default", "default-M") and velocity == "truth":
        walk = with_stance_velocity(
            walk, rng, 0.0 if "w" in off else model.zupt.sigma_mps, model.zupt.correlation_s,
            0.0 if "s" in off else model.zupt.stance_velocity_sigma_mps)
    elif case in ("default", "default-M"):
        hold = max(1, int(round(model.zupt.correlation_s * rate)))
        svel = np.repeat(rng.normal(0.0, model.zupt.sigma_mps, (n // hold + 1, 3)), hold,
                         axis=0)[:n]
        if "w" in off:
            svel[:] = 0.0
        stance_index = np.cumsum(np.diff(walk.stance.astype(int), prepend=0) == 1)
        common = rng.normal(0.0, model.zupt.stance_velocity_sigma_mps, (n, 3))[stance_index]
        if "s" not in off:
            svel += common
    nav = Navigator(cfg)
    res = nav.run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                  stance=None if detector else walk.stance, stance_velocity_mps=svel)
    err = res.position[-1, :2] - walk.position_m[-1, :2]
    return err, res.position_covariance[-1, :2, :2], (*heading_sigma_drops(res),
                                                       nav.ekf.gated_zupts)


def heading_sigma_drops(res) -> tuple:
    """(sample to sample, stance end to stance end): the largest relative decrease of the
    heading sigma (NED yaw block of the attitude covariance) after the first aligned sample;
    0 when it never decreases."""
    first = int(np.argmax(res.aligned))
    sig = np.sqrt(np.maximum(res.attitude_covariance[first + 1:, 2, 2], 0.0))
    stance = res.stance[first + 1:]

    def worst(x):
        x = x[x > 0.0]
        return float(np.max((x[:-1] - x[1:]) / x[1:], initial=0.0))

    ends = np.flatnonzero(stance & ~np.append(stance[1:], False))
    return worst(sig), worst(sig[ends])


def _walk(job):
    return one_walk(*job)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--cases", default="paper,default,default-M,default-plain")
    ap.add_argument("--stance", default="true,detector", help="true and / or detector")
    ap.add_argument("--sim-off", default="", help=f"sources not drawn: {','.join(SOURCES)}")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--velocity", choices=("z", "truth"), default="z",
                    help="default cases' stance velocity: the ZUPT's z, or the foot's motion")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    off = frozenset(x for x in args.sim_off.split(",") if x)
    cases = args.cases.split(",")
    if off - set(SOURCES) or set(cases) - set(CASES):
        ap.error(f"sources are {SOURCES}, cases {CASES}")
    overrides = dict((k, _value(v)) for k, v in (x.split("=", 1) for x in args.set))
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * args.seeds) / args.seeds
    print(f"{args.seeds} seeds, {args.seconds:g}-s loops at 100 Hz; chi-square 95 % band of the "
          f"mean NEES (2 dof): [{lo:.2f}, {hi:.2f}]"
          + (f"; not drawn: {','.join(sorted(off))}" if off else "")
          + (f"; filter: {overrides}" if overrides else "")
          + ("; stance velocity in the truth" if args.velocity == "truth" else ""))
    for case in cases:
        for stance in args.stance.split(","):
            jobs = [(case, seed, args.seconds, stance == "detector", off, overrides, 100.0,
                     None, None, args.velocity) for seed in range(args.seeds)]
            with ProcessPoolExecutor(args.workers) as pool:
                out = list(pool.map(_walk, jobs, chunksize=2))
            err = np.array([o[0] for o in out])
            cov = np.array([o[1] for o in out])
            nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err)
            ratio = np.trace(cov.mean(axis=0)) / np.mean(np.sum(err * err, axis=1))
            verdict = "in band" if lo < nees.mean() < hi else "OUT"
            print(f"{case:14s} {stance:8s} stance: mean NEES {nees.mean():.2f} ({verdict}), "
                  f"median {np.median(nees):.2f}, inside 3 sigma {100 * np.mean(nees <= 9.0):.0f} "
                  f"%, variance ratio P / e^2 {ratio:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
