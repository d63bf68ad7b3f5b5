"""Does a motion-scaled velocity noise explain the running touch-down innovations?

For every Koroglu recording with foot-print truth (the runs; ``--only`` for walks too) the
recording is navigated with ``NavConfig()`` (plus ``--set``), and at the first ZUPT of every
stance the script logs the innovation y = -v (m/s, NED), the filter's predicted velocity
covariance H P H^T + R before the update (m^2/s^2) and, over the swing since the previous ZUPT
(T, s), the integrals of the motion specific force a = f_n + g e_z (the measured specific force
minus the gravity reaction, NED):

    A1 = int |a| dt (m/s),   A2 = int |a|^2 dt (m^2/s^3),   W1 = int |w| dt (rad).

Per run it prints the median |y|, sigma (sqrt(trace(HPH + R) / 3)), the NIS (3 dof: 3 is its
mean), the along-track mean of y (along the estimated displacement since the previous
touch-down; y > 0: the filter's velocity lags the foot's, the track comes out short),
the median of |y| / A1 (the accelerometer scale error k that would explain y on its own,
fraction) and the NIS with an added velocity variance per NED axis of

    (k_a A1)^2 / 3 + (k_g W1 g T / 2)^2 / 3

for the ``--ka`` / ``--kg`` given: a constant scale-factor / cross-axis error k_a of the
accelerometer turns the swing's motion specific force into a velocity error of about k_a A1
(fully correlated within the swing, isotropic in direction, hence / 3 per axis); a gyro scale
error k_g tilts by about k_g W1 at the swing's end, whose velocity error grows linearly to
g k_g W1 T, mean g k_g W1 T / 2.

It also splits the swings into those with and without a gyro sample near the Koroglu flat
tops, prints the correlation of |y| with the swing's clipped samples, peak |f| and sqrt(A2),
and the median |y| at each stance's second (non-decimated) ZUPT (the first update leaves about
R / (HPH + R) of y, so this is not by itself foot motion), and the median tilt correction the
first update makes (deg, the NED rotation's horizontal part) and g theta T / 2 / |y|, the part
of y that tilt would account for. ``--book irw`` (or ``diag``) books
k_a A1 in the filter at every touch-down (`_book_motion_noise`) and the RMSE / containment it
prints show what that does; without ``--book`` the filter is the default one.

Measured (main at fdbc11d, ``--ka 0.01``: a generic MEMS scale / cross-axis figure; the
Koroglu 3DM-GX5-25 output is factory-compensated, so 1 % is generous for it):
- |y| / A1 (median per recording): normal walks 31/32/33/36 0.24-0.66 %, runs 1.6-2.7 %
  (run 53: 29 %). Whole running swings (>= 0.5 s) without a clipped gyro sample: |y|
  0.07-0.18 m/s, |y| / A1 0.63-1.37 % (run 53: one such swing), 2-3 x the walks; with a
  clipped sample |y| 0.2-4.8 m/s. One constant k cannot give both walks and clipped runs:
  the walks bound it to about 0.5 %; only the unclipped running swings fit k near 1 %.
- within a run |y| does not follow A1 (corr -0.58 to +0.58); it follows the swing's clipped
  samples (runs 30 / 51 / 66: corr +0.87 / +0.46 / +0.45).
- booked (``--book irw``, k_a 1 %): walks 0.32-0.62 m, containment +0-7 points; runs RMSE
  30/51/53/56/60/66 7.63/5.49/5.87/3.77/2.77/6.74 -> 6.20/9.64/14.09/3.18/3.12/5.43 m,
  containment 70/29/66/80/48/12 -> 67/19/66/80/29/20 %. ``diag`` (no position-velocity
  terms) also moves the runs (53: 13.5 m): a larger velocity variance shrinks the ZUPT's
  attitude gain P_av (P_vv + R)^-1, and the runs' touch-down tilt corrections are large
  (median 0.1-20 deg; walks 0.01-0.03 deg), though as g theta T / 2 they account for only
  2-24 % of |y| (walks 3-4 %). The same booking made
  inside `ZuptEkf.zero_velocity_update` (a local edit, not committed) gave in
  `bench/accuracy_real_walks.py`, walk / fast walk / run mean RMSE and pooled containment:
  default 0.258 m 95 % / 0.364 m 74 % / 5.38 m 50 %; irw 0.242 m 95 % / 0.353 m 78 % /
  6.94 m 47 % (worst 14.1 m); diag 0.327 m 96 % / 0.452 m 83 % / 6.89 m 47 %. Not adopted.

The ZUPT NIS needs the Python loop (``ZUPT_ROS_KERNEL=python``; same numbers).

    python bench/touchdown_innovation.py [--data DIR] [--only KEYS] [--ka 0.01] [--kg 0.01]
        [--book irw|diag]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

os.environ["ZUPT_ROS_KERNEL"] = "python"  # before zupt_ros: the NIS log needs the Python loop

import numpy as np

from zupt_ros.core import kalman  # noqa: E402 (after the kernel choice)
from zupt_ros.core.ekf import MAX_STRIDE_S  # noqa: E402
from zupt_ros.core.pipeline import Navigator  # noqa: E402
from zupt_ros.io import datasets  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import running_diagnostics as rd  # noqa: E402 (the same fit and containment)

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parent.parent / "shared" / "data"
#: a gyro sample this close to the Koroglu 3DM-GX5's flat tops (8.7-8.9 rad/s) counts as clipped
CLIP_NEAR_RAD_S = 8.6
#: a swing at least this long is a whole one (shorter: a stance the detector split), s
FULL_SWING_S = 0.5


def _book_motion_noise(ekf, sigma_mps: float, swing_s: float, cross: bool) -> None:
    """Book a swing's motion-scaled velocity error before its touch-down ZUPT: velocity
    variance sigma^2 / 3 per NED axis, grown as a ramp over the swing T, i.e. the integrated
    random-walk block sigma^2 / 3 [[T^2 / 3, T / 2], [T / 2, 1]] on (position, velocity) per
    axis (``cross`` False: without the T / 2 cross terms, so no ZUPT gain moves the position)."""
    t = min(swing_s, MAX_STRIDE_S)
    var = sigma_mps * sigma_mps / 3.0
    cov = ekf.cov.copy()
    for axis in range(3):
        ip, iv = kalman.POS.start + axis, kalman.VEL.start + axis
        cov[ip, ip] += var * t * t / 3.0
        cov[iv, iv] += var
        if cross:
            cov[ip, iv] += var * t / 2.0
            cov[iv, ip] += var * t / 2.0
    ekf.cov = cov


def _tilt_rad(q_before, q_after) -> float:
    """The horizontal (tilt) part of the NED rotation the update made, q_after = exp(r) q_before
    (rad): |(r_n, r_e)|."""
    w0, x0, y0, z0 = q_before
    w1, x1, y1, z1 = q_after
    # q_after * conj(q_before)
    w = w1 * w0 + x1 * x0 + y1 * y0 + z1 * z0
    x = -w1 * x0 + x1 * w0 - y1 * z0 + z1 * y0
    y = -w1 * y0 + x1 * z0 + y1 * w0 - z1 * x0
    z = -w1 * z0 - x1 * y0 + y1 * x0 + z1 * w0
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    angle = 2.0 * math.atan2(n, w)
    return angle * math.hypot(x, y) / n if n > 0.0 else 0.0


def _track_scores(entry, data_root, res):
    """RMSE (m) and 3-sigma containment (%) at the foot-prints after the whole-track rigid fit,
    as `running_diagnostics` computes them."""
    if entry.truth == "gcp_wcf":
        gcp = datasets.load_koroglu_running_gcp(entry.truth_path(data_root))
    else:
        gcp = datasets.load_koroglu_gcp(entry.truth_path(data_root))
    idx = np.clip(np.searchsorted(res.t_s, gcp.t_s), 0, res.t_s.size - 1)
    ok = res.aligned[idx]
    est, ref = res.position[:, :2][:, ::-1][idx][ok], gcp.xy_m[ok]
    r, tr = rd._fit(est, ref)
    e = est @ r.T + tr - ref
    cov = res.position_covariance[idx][ok][:, :2, :2][:, ::-1, ::-1]
    cf = np.einsum("ij,njk,lk->nil", r, cov, r)
    d = np.sqrt(np.einsum("ni,nij,nj->n", e, np.linalg.inv(cf), e))
    return math.sqrt(np.mean(np.sum(e * e, axis=1))), 100.0 * np.mean(d <= rd.D_MAX)


def analyse(entry, data_root, cfg, ka, kg, book):
    rec = entry.load(data_root)
    nav = Navigator(cfg, rate_hz=rec.rate_hz)
    ekf = nav.ekf
    acc = {"a1": 0.0, "a2": 0.0, "w1": 0.0, "t": 0.0, "clip": 0, "fpk": 0.0}
    second = []  # |y| of each stance's second (non-decimated) ZUPT, after the first's update
    log = []
    propagate, zupt = ekf.propagate, ekf.zero_velocity_update

    def logged_propagate(dt_s, gyro, accel, *a, **k):
        propagate(dt_s, gyro, accel, *a, **k)
        f = ekf.last_specific_force_nav_m_s2
        am = math.sqrt(f[0] ** 2 + f[1] ** 2 + (f[2] + ekf.gravity_m_s2) ** 2)
        acc["a1"] += am * dt_s
        acc["a2"] += am * am * dt_s
        acc["w1"] += math.sqrt(sum((gyro[i] - ekf.bg[i]) ** 2 for i in range(3))) * dt_s
        acc["t"] += dt_s
        acc["clip"] += int(max(abs(c) for c in gyro) >= CLIP_NEAR_RAD_S)
        acc["fpk"] = max(acc["fpk"], math.sqrt(sum(c * c for c in accel)))

    def logged_zupt(*a, **k):
        first = ekf._zupts_in_stance == 0
        v = np.array(ekf.vel)
        q_before = ekf.q
        cov = ekf.cov[kalman.VEL, kalman.VEL].copy()
        if first and book:
            _book_motion_noise(ekf, ka * acc["a1"], acc["t"], book == "irw")
        nis = zupt(*a, **k)
        if math.isfinite(nis):
            r = ekf._zupt_var_dt[1]
            if first:
                log.append((v, cov + r * np.eye(3), acc["a1"], acc["a2"], acc["w1"], acc["t"],
                            ekf.gravity_m_s2, acc["clip"], acc["fpk"], np.array(ekf.pos),
                            _tilt_rad(q_before, ekf.q)))
            elif ekf._zupts_in_stance == ekf._zupt_var_dt[2] + 1:
                second.append(float(np.linalg.norm(v)))
            acc.update(a1=0.0, a2=0.0, w1=0.0, t=0.0, clip=0, fpk=0.0)
        return nis

    ekf.propagate, ekf.zero_velocity_update = logged_propagate, logged_zupt
    res = nav.run(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
    rmse_m, inside = _track_scores(entry, data_root, res)
    rows = []
    pos_prev = None
    for v, s, a1, a2, w1, t, g, clip, fpk, pos, tilt in log:
        # walking direction: the estimated displacement since the previous touch-down
        step, pos_prev = (None if pos_prev is None else pos - pos_prev), pos
        if t > 2.0 or t < 0.1:  # a stand or a split stance, not a swing
            continue
        extra = ((ka * a1) ** 2 + (kg * w1 * g * t / 2.0) ** 2) / 3.0
        y = -v
        nis = float(y @ np.linalg.solve(s, y))
        nis2 = float(y @ np.linalg.solve(s + extra * np.eye(3), y))
        if step is None or np.linalg.norm(step[:2]) < 0.3:
            continue
        h = step[:2] / np.linalg.norm(step[:2])
        rows.append((np.linalg.norm(y), math.sqrt(np.trace(s) / 3), nis, nis2,
                     float(y[:2] @ h), np.linalg.norm(y) / a1, a1, w1, t, clip, fpk,
                     math.sqrt(a2), math.degrees(tilt), g * tilt * t / 2.0 / np.linalg.norm(y)))
    if not rows:
        print(f"{entry.key}: no swings")
        return None
    m = np.array(rows)
    med = np.median(m, axis=0)
    corr = float(np.corrcoef(m[:, 0], m[:, 6])[0, 1])
    noclip = (m[:, 9] == 0) & (m[:, 8] >= FULL_SWING_S)  # whole swings without a clip
    print(f"{entry.key:22s} swings {len(m):3d}  |y| {med[0]:.3f} m/s  sigma {med[1]:.3f}  "
          f"NIS med {med[2]:6.1f} mean {m[:, 2].mean():7.1f}  -> with k {med[3]:5.2f} "
          f"mean {m[:, 3].mean():6.2f} (<=7.81: {100 * np.mean(m[:, 3] <= 7.81):3.0f} %)  "
          f"|y|/A1 med {100 * med[5]:.2f} %  A1 {med[6]:5.1f} m/s  W1 {med[7]:4.1f} rad  "
          f"T {med[8]:.2f} s  corr(|y|,A1) {corr:+.2f}  RMSE {rmse_m:.2f} m  inside "
          f"{inside:.0f} %", flush=True)

    def c(j):
        return float(np.corrcoef(m[:, 0], m[:, j])[0, 1]) if m[:, j].std() > 0 else math.nan

    print(f"{'':22s} along-track mean of y {np.mean(m[:, 4]):+.3f} m/s; swings >= "
          f"{FULL_SWING_S} s without a clipped gyro sample {noclip.sum():3d}: |y| med "
          f"{np.median(m[noclip, 0]) if noclip.any() else math.nan:.3f}, |y|/A1 "
          f"{100 * np.median(m[noclip, 5]) if noclip.any() else math.nan:.2f} %; the rest: "
          f"|y| med {np.median(m[~noclip, 0]) if (~noclip).any() else math.nan:.3f}; "
          f"corr(|y|, clipped samples) {c(9):+.2f}, (|y|, peak |f|) {c(10):+.2f}, "
          f"(|y|, sqrt A2) {c(11):+.2f}; "
          f"2nd ZUPT |y| med {np.median(second) if second else math.nan:.3f} m/s; tilt "
          f"correction med {med[12]:.2f} deg, g tilt T / 2 / |y| med {med[13]:.2f}", flush=True)
    return m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--only", default="")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--ka", type=float, default=0.01, help="accel scale/cross-axis (fraction)")
    ap.add_argument("--kg", type=float, default=0.0, help="gyro scale/misalignment (fraction)")
    ap.add_argument("--book", choices=("", "irw", "diag"), default="",
                    help="book k_a A1 in the filter at each touch-down (irw: with the "
                         "position-velocity cross terms; diag: without)")
    args = ap.parse_args(argv)
    cfg, entries = rd.config_and_entries(args.set, args.only)
    for entry in entries:
        analyse(entry, args.data, cfg, args.ka, args.kg, args.book)
    return 0


if __name__ == "__main__":
    sys.exit(main())
