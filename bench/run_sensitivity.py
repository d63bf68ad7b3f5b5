"""How much one recording's figures move when the recording starts a few samples later.

A small, realistic perturbation: the same recording navigated from sample k (k = 0 .. K-1; at
200 Hz, 0-45 ms later), everything else the default configuration. If the accuracy figures of
`accuracy_real_walks.py` were smooth in the data, they would barely move; where they jump, the
figure quoted for that recording is one draw of a spread, and a change to the filter should be
judged on the spread (or on many recordings), not on that one number.

Per recording with foot-print truth (default: the Koroglu runs and the fast walks 34 / 35):
the foot-print RMSE after the rigid fit and the 3-sigma containment (the accuracy bench's
metric functions), for each start offset, then min / median / max, and the gated ZUPTs.

``--dither S``: instead, seeded white noise far below the sensor's own (S rad/s, 10 S m/s^2).
``--compare A,B``: where draws A and B of each recording part (heading, clip flags, stance).

    PYTHONPATH=. python bench/run_sensitivity.py [--only KEYS] [--offsets 10] [--dither S]
        [--compare A,B] [--set K=V]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import accuracy_real_walks as acc  # noqa: E402  (bench/: the metric functions)

from zupt_ros.core.config import ConfigError, NavConfig  # noqa: E402
from zupt_ros.core.pipeline import Navigator  # noqa: E402
from zupt_ros.io import datasets  # noqa: E402

DEFAULT_KEYS = ("koroglu_running_30,koroglu_running_51,koroglu_running_53,koroglu_running_56,"
                "koroglu_running_60,koroglu_running_66,koroglu_34,koroglu_35")


def _draw(rec, offset, dither):
    """(t, gyro, accel) of the recording from sample ``offset``, or from 0 with the seeded
    dither of `one`."""
    gyro, accel = rec.gyro_rad_s, rec.accel_m_s2
    if dither > 0.0:
        rng = np.random.default_rng(offset)
        flat = np.zeros_like(gyro, dtype=bool)
        flat[1:] |= gyro[1:] == gyro[:-1]
        flat[:-1] |= gyro[1:] == gyro[:-1]
        gyro = gyro + np.where(flat, 0.0, rng.normal(0.0, dither, gyro.shape))
        accel = accel + rng.normal(0.0, 10.0 * dither, accel.shape)
        offset = 0
    return rec.t_s[offset:], gyro[offset:], accel[offset:]


def _yaw_deg(q):
    return np.degrees(np.arctan2(2.0 * (q[:, 1] * q[:, 2] + q[:, 0] * q[:, 3]),
                                 1.0 - 2.0 * (q[:, 2] ** 2 + q[:, 3] ** 2)))


def compare(rec, cfg, seeds, dither):
    """Where two draws part: the first time their headings differ by 0.5 / 2 / 5 deg, and the
    samples whose stance or gyro clip flags differ up to then."""
    res = []
    for seed in seeds:
        nav = Navigator(cfg, rate_hz=rec.rate_hz)
        res.append(nav.run(*_draw(rec, seed, dither)))
    a, b = res
    dy = np.abs((_yaw_deg(a.attitude) - _yaw_deg(b.attitude) + 180.0) % 360.0 - 180.0)
    for limit in (0.5, 2.0, 5.0):
        k = np.flatnonzero(dy > limit)
        print(f"  headings differ by > {limit:g} deg first at "
              + (f"{a.t_s[k[0]]:.3f} s" if k.size else "never"))
        if limit == 5.0 and k.size:
            upto = slice(0, k[0] + 1)
            clip = np.flatnonzero((a.clipped_gyro[upto] != b.clipped_gyro[upto]).any(axis=1))
            st = np.flatnonzero(a.stance[upto] != b.stance[upto])
            for name, idx in (("gyro clip flags", clip), ("stance", st)):
                print(f"  {name} differ before it at: "
                      + (" ".join(f"{a.t_s[i]:.3f}" for i in idx[-8:]) or "none"))
            for i in clip[-3:]:
                print(f"    {a.t_s[i]:.3f} s: read {np.degrees(rec.gyro_rad_s[i]).round(1)} deg/s,"
                      f" flags {a.clipped_gyro[i].astype(int)} / {b.clipped_gyro[i].astype(int)}")


def one(entry, rec, gcp, cfg, offset, dither):
    """(RMSE m, containment, gated ZUPTs) of the recording navigated from sample ``offset``;
    with ``dither`` > 0 instead from sample 0 with seeded white noise added (seed ``offset``):
    ``dither`` rad/s on the gyro, 10 x ``dither`` m/s^2 on the accelerometer (clipped samples
    keep their flat tops: the noise is not added where the gyro sits at its ceiling)."""
    nav = Navigator(cfg, rate_hz=rec.rate_hz)
    res = nav.run(*_draw(rec, offset, dither))
    t = res.t_s
    ok = res.aligned & np.isfinite(res.position).all(axis=1)
    t0 = t[ok][0]
    use = (gcp.t_s >= t0) & (gcp.t_s <= t[-1])
    idx = np.clip(np.searchsorted(t, gcp.t_s[use]), 0, t.size - 1)
    # ENU (east, north) from NED (north, east): a proper fit needs the right handedness
    est = np.column_stack([np.interp(gcp.t_s[use], t, res.position[:, 1]),
                           np.interp(gcp.t_s[use], t, res.position[:, 0])])
    pc = res.position_covariance[idx]
    cov = np.stack([np.stack([pc[:, 1, 1], pc[:, 0, 1]], -1),
                    np.stack([pc[:, 0, 1], pc[:, 0, 0]], -1)], -2)
    err, d, _ = acc.fit_errors(est, gcp.xy_m[use], cov)
    return (float(np.sqrt(np.mean(err ** 2))), float(np.mean(d <= acc.D_MAX)),
            nav.ekf.gated_zupts, d.size)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=acc.DEFAULT_DATA)
    ap.add_argument("--only", default=DEFAULT_KEYS)
    ap.add_argument("--offsets", type=int, default=10, help="start offsets (or dither seeds)")
    ap.add_argument("--dither", type=float, default=0.0, metavar="RAD_S",
                    help="instead of start offsets: seeded white noise of this sigma (rad/s; "
                         "10x in m/s^2 on the accelerometer), e.g. 1e-4, far below the sensor's")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--compare", default="", metavar="A,B",
                    help="print where draws A and B part instead of the figures")
    args = ap.parse_args(argv)
    try:
        cfg = NavConfig().replace(**acc.parse_overrides(args.set))
    except ConfigError as err:
        print(f"run_sensitivity: {err}", file=sys.stderr)
        return 2
    entries = {e.key: e for e in datasets.DATASETS}
    runs_rmse, runs_in, runs_n = [], [], []
    what = (f"dither {args.dither:g} rad/s, seeds 0..{args.offsets - 1}" if args.dither > 0
            else f"start offsets 0..{args.offsets - 1} samples")
    print(f"{what}; RMSE (m) and containment: first | min / median / max")
    for key in args.only.split(","):
        entry = entries[key]
        rec = entry.load(args.data)
        loader = (datasets.load_koroglu_running_gcp if entry.truth == "gcp_wcf"
                  else datasets.load_koroglu_gcp)
        gcp = loader(entry.truth_path(args.data))
        if args.compare:
            print(key)
            compare(rec, cfg, [int(x) for x in args.compare.split(",")], args.dither)
            continue
        rows = np.array([one(entry, rec, gcp, cfg, k, args.dither) for k in range(args.offsets)])
        r, c, g, m = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
        if key.startswith("koroglu_running"):
            runs_rmse.append(r)
            runs_in.append(c * m)
            runs_n.append(m)
        print(f"{key:20s} RMSE {r[0]:.2f} | {r.min():.2f} / {np.median(r):.2f} / {r.max():.2f}"
              f"   inside {c[0]:.0%} | {c.min():.0%} / {np.median(c):.0%} / {c.max():.0%}"
              f"   gated ZUPTs {int(g.min())}-{int(g.max())}")
    if runs_rmse:
        mean_rmse = np.mean(runs_rmse, axis=0)  # per draw, over the runs
        pooled = np.sum(runs_in, axis=0) / np.sum(runs_n, axis=0)
        print(f"runs ({len(runs_rmse)}) per draw: mean RMSE {mean_rmse.min():.2f} / "
              f"{np.median(mean_rmse):.2f} / {mean_rmse.max():.2f} m (mean of draws "
              f"{mean_rmse.mean():.3f}); worst RMSE median "
              f"{np.median(np.max(runs_rmse, axis=0)):.2f} m;"
              f" pooled inside {pooled.min():.1%} / {np.median(pooled):.1%} / {pooled.max():.1%}"
              f" (mean {pooled.mean():.1%})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
