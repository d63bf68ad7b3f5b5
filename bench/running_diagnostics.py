"""Where the running error is made: per stride of the Koroglu runs (foot-print truth).

For every recording with foot-print truth (koroglu-running, and the Koroglu walks for
comparison) the recording is navigated with `Navigator.run` and ``NavConfig()`` (plus
``--set`` overrides), and per stride (foot-print k-1 -> k) the script prints:
- the heading error of the stride's direction (estimated minus true, deg) after the whole-track
  rigid fit, and its change from the previous stride (the heading kick of that stride);
- the stance found near the foot-print (samples, s), the ZUPT count and the largest ZUPT NIS of
  the stance (chi-square, 3 dof), the heading sigma (deg) at the foot-print;
- the stride's clipped gyro samples, its peak |gyro| (deg/s) and peak |f| (m/s^2), and the
  yaw change (deg, turns).

Then per run: the RMSE, the containment, and the correlation of |heading kick| with each
candidate regressor (peak |f|, peak |w|, clipped samples, |turn|), the quantities a per-step
heading noise could be scaled by. And two splits of the error:
- along / cross track: the fitted error at each foot-print projected on the true walking
  direction there and across it (RMS, m), the estimated / true path length, and the median
  along-track |error| / sigma (sigma: the filter's covariance in that direction);
- what a gyro scale-factor / misalignment matrix M would do: to first order a constant M
  (w_m = (I + M) w) turns the heading by sum_ij M_ij A_ij, A = int g_b w^T dt, g_b = C_bn^T e_z
  the vertical in the sensor frame (trace A is the heading change). Printed: ||A|| at the end
  (Frobenius, rad) and the root sum of squares of its per-stride increments; times the
  entries' sigma (e.g. 0.01) they are the heading sigma (rad) of a constant M and of one
  redrawn every stride.

The ZUPT NIS are logged from `ZuptEkf.zero_velocity_update`, which the compiled kernel does
not call, so the script runs the Python loop (``ZUPT_ROS_KERNEL=python``; same numbers).

    python bench/running_diagnostics.py [--data DIR] [--only KEYS] [--set KEY=VALUE] [--strides]
"""

from __future__ import annotations

import math
import os
import sys

os.environ["ZUPT_ROS_KERNEL"] = "python"  # before zupt_ros: the NIS log needs the Python loop

import footprint_runs  # noqa: E402  (bench/: the shared command line)
import numpy as np

from zupt_ros.core.pipeline import Navigator  # noqa: E402
from zupt_ros.io import datasets  # noqa: E402

D_MAX = 3.0


def _fit(est, ref):
    ms, md = est.mean(axis=0), ref.mean(axis=0)
    u, _, vt = np.linalg.svd((est - ms).T @ (ref - md))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, d]) @ u.T
    return r, md - r @ ms


def _yaw_deg(q):
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.degrees(np.unwrap(np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))))


def analyse(entry, data_root, cfg, show_strides):
    rec = entry.load(data_root)
    if entry.truth == "gcp_wcf":
        gcp = datasets.load_koroglu_running_gcp(entry.truth_path(data_root))
    else:
        gcp = datasets.load_koroglu_gcp(entry.truth_path(data_root))
    nav = Navigator(cfg, rate_hz=rec.rate_hz)
    nis_log = []  # (sample index, nis)
    zupt = nav.ekf.zero_velocity_update
    counter = {"i": 0}

    def logged(*a, **k):
        nis = zupt(*a, **k)
        nis_log.append((nav._steps - 1, nis))
        return nis

    nav.ekf.zero_velocity_update = logged
    res = nav.run(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2, keep_full_covariance=True)
    del counter
    t = res.t_s
    idx = np.clip(np.searchsorted(t, gcp.t_s), 0, t.size - 1)
    ok = res.aligned[idx]
    pos = res.position[:, :2][:, ::-1]  # (east, north)
    est, ref = pos[idx][ok], gcp.xy_m[ok]
    r, tr = _fit(est, ref)
    fitted = est @ r.T + tr
    err = np.hypot(*(fitted - ref).T)
    cov = res.position_covariance[idx][ok][:, :2, :2][:, ::-1, ::-1]
    cf = np.einsum("ij,njk,lk->nil", r, cov, r)
    e = fitted - ref
    d = np.sqrt(np.einsum("ni,nij,nj->n", e, np.linalg.inv(cf), e))
    yaw = _yaw_deg(res.attitude)
    head_sig = np.degrees(np.sqrt(res.covariance[:, 2, 2])) if hasattr(res, "covariance") \
        else np.full(t.size, np.nan)
    nis_i = np.array([i for i, _ in nis_log], dtype=int)
    nis_v = np.array([v for _, v in nis_log])
    wmag = np.degrees(np.linalg.norm(rec.gyro_rad_s, axis=1))
    fmag = np.linalg.norm(rec.accel_m_s2, axis=1)
    clip = res.clipped_gyro.any(axis=1) if res.clipped_gyro is not None else np.zeros(t.size)
    ii = idx[ok]
    rows = []
    herr_prev = None
    for k in range(1, len(ii)):
        a, b = ii[k - 1], ii[k]
        de, dr = fitted[k] - fitted[k - 1], ref[k] - ref[k - 1]
        if np.hypot(*dr) < 0.3:
            herr_prev = None
            continue
        herr = math.degrees(math.remainder(math.atan2(de[1], de[0]) - math.atan2(dr[1], dr[0]),
                                           2 * math.pi))
        kick = herr - herr_prev if herr_prev is not None else math.nan
        herr_prev = herr
        st = res.stance[a:b + 1]
        # the stance run around the foot-print b (+-0.2 s)
        lo, hi = max(0, b - 40), min(t.size, b + 40)
        sw = res.stance[lo:hi]
        n_st = int(sw.sum())
        in_z = (nis_i >= lo) & (nis_i < hi)
        z_nis = nis_v[in_z]
        z_nis = z_nis[np.isfinite(z_nis)]
        rows.append({
            "k": k, "t": t[b], "herr": herr, "kick": kick, "stance_n": n_st,
            "stride_stance": int(st.sum()),
            "zupts": int(z_nis.size), "nis_max": float(z_nis.max()) if z_nis.size else math.nan,
            "nis_first": float(z_nis[0]) if z_nis.size else math.nan,
            "hsig": float(head_sig[b]), "clip": int(clip[a:b].sum()),
            "wpk": float(wmag[a:b].max()), "fpk": float(fmag[a:b].max()),
            "turn": float(yaw[b] - yaw[a]), "err": float(err[k]), "d": float(d[k])})
    if show_strides:
        print(f"\n{entry.key}  k  t_s  herr kick stance zupts nis_max nis_first hsig clip "
              "wpk fpk turn err d")
        for q in rows:
            print(f"  {q['k']:3d} {q['t']:6.2f} {q['herr']:+6.1f} {q['kick']:+6.1f} "
                  f"{q['stance_n']:3d} {q['zupts']:3d} {q['nis_max']:8.1f} {q['nis_first']:8.1f} "
                  f"{q['hsig']:5.2f} {q['clip']:3d} {q['wpk']:5.0f} {q['fpk']:5.0f} "
                  f"{q['turn']:+7.1f} {q['err']:5.2f} {q['d']:5.1f}")
    kicks = np.array([q["kick"] for q in rows])
    good = np.isfinite(kicks)
    corr = {}
    for name in ("fpk", "wpk", "clip", "turn"):
        x = np.abs(np.array([q[name] for q in rows]))[good]
        y = np.abs(kicks[good])
        corr[name] = float(np.corrcoef(x, y)[0, 1]) if x.std() > 0 else math.nan
    nis_all = nis_v[np.isfinite(nis_v)]
    # along / cross track (true direction by central differences of the foot-prints)
    u = np.gradient(ref, axis=0)
    u /= np.linalg.norm(u, axis=1)[:, None] + 1e-12
    along = np.sum(e * u, axis=1)
    cross = u[:, 0] * e[:, 1] - u[:, 1] * e[:, 0]
    sig_along = np.sqrt(np.einsum("ni,nij,nj->n", u, cf, u))
    len_est = np.linalg.norm(np.diff(fitted, axis=0), axis=1).sum()
    len_ref = np.linalg.norm(np.diff(ref, axis=0), axis=1).sum()
    # the scale / misalignment transfer A = int g_b w^T dt over the aligned samples
    w_, x_, y_, z_ = res.attitude.T
    g_b = np.stack([2 * (x_ * z_ - w_ * y_), 2 * (y_ * z_ + w_ * x_), 1 - 2 * (x_ * x_ + y_ * y_)],
                   axis=1)
    omega = rec.gyro_rad_s - (res.gyro_bias if res.gyro_bias is not None else 0.0)
    dt = np.diff(t, prepend=t[0]) * res.aligned
    dt[1:] *= res.aligned[:-1]
    # trapezoid: step k from k-1 (a rectangle rule is 30 % off on a simulated run at 200 Hz)
    g_m = np.concatenate([g_b[:1], 0.5 * (g_b[1:] + g_b[:-1])])
    w_m = np.concatenate([omega[:1], 0.5 * (omega[1:] + omega[:-1])])
    d_a = np.einsum("ni,nj->nij", g_m, w_m) * dt[:, None, None]
    st = res.stance & res.aligned
    starts = np.flatnonzero(st[1:] & ~st[:-1]) + 1
    per_stride = np.array([d_a[a:b].sum(axis=0)
                           for a, b in zip(starts[:-1], starts[1:], strict=True)])
    a_end = float(np.linalg.norm(d_a.sum(axis=0)))
    a_rss = float(np.sqrt(np.sum(per_stride**2))) if per_stride.size else math.nan
    print(f"{entry.key}: RMSE {math.sqrt(np.mean(err**2)):.2f} m, inside "
          f"{100 * np.mean(d <= D_MAX):.0f} %, final heading sigma {head_sig[-1]:.2f} deg, "
          f"stride heading err rms {np.sqrt(np.mean([q['herr']**2 for q in rows])):.1f} deg, "
          f"kick rms {np.sqrt(np.nanmean(kicks**2)):.1f} deg, "
          f"footprints w/o stance {np.mean([q['stance_n'] == 0 for q in rows]) * 100:.0f} %, "
          f"median stance {np.median([q['stance_n'] for q in rows]):.0f} samples, "
          f"ZUPT NIS median {np.median(nis_all):.1f} p99 {np.percentile(nis_all, 99):.0f} "
          f"max {nis_all.max():.0f}, |kick| corr " +
          " ".join(f"{k} {v:+.2f}" for k, v in corr.items()), flush=True)
    print(f"  along / cross track RMS {np.sqrt(np.mean(along**2)):.2f} / "
          f"{np.sqrt(np.mean(cross**2)):.2f} m, path est / true {len_est:.1f} / {len_ref:.1f} m "
          f"({100 * (len_est / len_ref - 1):+.1f} %), median |along| / sigma_along "
          f"{np.median(np.abs(along) / sig_along):.1f}; scale/misalignment transfer ||A|| "
          f"{a_end:.1f} rad (per-stride RSS {a_rss:.1f} rad)", flush=True)
    return rows


def main(argv=None) -> int:
    ap = footprint_runs.parser(__doc__.splitlines()[0])
    ap.add_argument("--strides", action="store_true")
    args = ap.parse_args(argv)
    cfg, entries = config_and_entries(args.set, args.only)
    for entry in entries:
        analyse(entry, args.data, cfg, args.strides)
    return 0


def config_and_entries(sets, only_text):
    """``--set`` / ``--only``: the configuration and the recordings with foot-print truth
    (`footprint_runs.config_and_entries`)."""
    return footprint_runs.config_and_entries(sets, only_text, ("gcp", "gcp_wcf"))


if __name__ == "__main__":
    sys.exit(main())
