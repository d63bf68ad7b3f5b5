"""Why the estimated running paths are short: per-stride length, estimated vs foot-print truth.

For each recording with foot-print truth (default the Koroglu runs; ``--only`` any keys with
foot-print truth, e.g. the Koroglu walks) the recording is navigated with `Navigator.run` and
``NavConfig()`` (plus ``--set`` overrides), the Python loop (``ZUPT_ROS_KERNEL=python``: the
ZUPTs are logged from `ZuptEkf.zero_velocity_update`; same numbers as the kernel). Per stride
(foot-print k-1 -> k, IMU samples `strideIndex`) it measures:
- L_true, L_est: the horizontal distance between the two foot-prints and between the estimated
  positions at their samples (no fit: a length does not depend on the track's placement), and
  the ratio; the stride speed L_true / dt;
- the stance around foot-print k (the detector's stance run holding the sample, or the nearest
  within 0.2 s): its duration, the ZUPTs applied in it, where the foot-print sample lies in it;
- the first ZUPT of that stance: the filter velocity it removes (the innovation, m/s) along
  the stride's direction and vertical, and the position correction that ZUPT and the
  stance's others make along the stride (m);
- the estimated stride split into the integrated velocity and the ZUPT position corrections.

Per run: the path ratio sum L_est / sum L_true, the median stride ratio, the median shortfall
(m) and its regression on the stride speed, and the medians of the first-ZUPT innovation and of
the correction; the foot-print RMSE after the rigid fit, after it with the strides scaled to
their right median length, and after a similarity fit. Over all recordings: the median
shortfall by stride speed. ``--erode N`` / ``--erode-end N`` re-run with the detector's
stance shortened by N samples at its start / end (stance given to `Navigator.run`),
``--dilate-end N`` lengthened: if ZUPTs are applied while the foot still moves, dropping the
edge ZUPTs lengthens the strides. Mocap truth (gaitmap, UMN): the marker at the middle of each
detected stance stands in for the foot-print. ``--contact-height H_M``: the rolling-foot test
(`rolling_contact`). ``--scale-consider KAPPA``: the containment a
stride-scale consider term would give (`scale_consider`; offline, the estimate unchanged).

    python bench/stride_length_diagnostics.py [--only KEYS] [--set K=V] [--strides]
        [--erode N] [--erode-end N] [--dilate-end N] [--contact-height H_M]
        [--scale-consider KAPPA]
"""

from __future__ import annotations

import math
import os
import sys

os.environ["ZUPT_ROS_KERNEL"] = "python"  # before zupt_ros: the ZUPT log needs the Python loop

import footprint_runs  # noqa: E402  (bench/: the shared command line)
import numpy as np

from zupt_ros.core.pipeline import Navigator  # noqa: E402
from zupt_ros.io import datasets  # noqa: E402


def _runs(mask):
    """(start, end) index pairs of the True runs of ``mask`` (end exclusive)."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def navigate(rec, cfg, stance=None, stance_velocity=None):
    """`Navigator.run` with a log of every applied ZUPT: (sample index, the velocity the update
    removes (3,): the filter's minus the measured stance velocity, position correction (3,),
    NIS)."""
    nav = Navigator(cfg, rate_hz=rec.rate_hz)
    log = []
    zupt = nav.ekf.zero_velocity_update

    def logged(*a, **k):
        v0 = np.array(nav.ekf.vel, dtype=float)
        if a and a[0] is not None:
            v0 = v0 - np.asarray(a[0], dtype=float)
        p0 = np.array(nav.ekf.pos, dtype=float)
        nis = zupt(*a, **k)
        if math.isfinite(nis):
            log.append((nav._steps - 1, v0, np.array(nav.ekf.pos, dtype=float) - p0, nis))
        return nis

    nav.ekf.zero_velocity_update = logged
    res = nav.run(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2, stance=stance,
                  stance_velocity_mps=stance_velocity)
    return res, log


class _Points:
    """Truth foot positions (K, 2) m at times (K,) s."""

    def __init__(self, t_s, xy_m):
        self.t_s, self.xy_m = t_s, xy_m


def _truth(entry, data_root, res):
    """The foot-prints; for mocap truth (gaitmap heel marker, UMN foot) the marker at the
    middle sample of each detected stance of at least 3 samples, where it is seen."""
    if entry.truth == "gcp_wcf":
        return datasets.load_koroglu_running_gcp(entry.truth_path(data_root))
    if entry.truth == "gcp":
        return datasets.load_koroglu_gcp(entry.truth_path(data_root))
    load = datasets.load_umn_mocap if entry.truth == "umn_mocap" else datasets.load_gaitmap_mocap
    truth = load(entry.truth_path(data_root), entry.kwargs["foot"])
    s0, s1 = _runs(res.stance & res.aligned)
    keep = s1 - s0 >= 3
    t_mid = res.t_s[(s0[keep] + s1[keep] - 1) // 2]
    xy = np.column_stack([np.interp(t_mid, truth.t_s, truth.position_m[:, i]) for i in (0, 1)])
    j = np.clip(np.searchsorted(truth.t_s, t_mid), 0, truth.t_s.size - 1)
    seen = np.isfinite(truth.position_m[j, :2]).all(axis=1) & np.isfinite(xy).all(axis=1)
    return _Points(t_mid[seen], xy[seen])


def strides(entry, data_root, cfg, stance=None, stance_velocity=None):
    rec = entry.load(data_root)
    res, log = navigate(rec, cfg, stance, stance_velocity)
    gcp = _truth(entry, data_root, res)
    t = res.t_s
    idx = np.clip(np.searchsorted(t, gcp.t_s), 0, t.size - 1)
    ok = res.aligned[idx]
    pos = res.position[:, :2]  # (north, east)
    z_i = np.array([i for i, *_ in log], dtype=int)
    z_v = np.array([v for _, v, _, _ in log]).reshape(-1, 3)
    z_dp = np.array([dp for _, _, dp, _ in log]).reshape(-1, 3)
    z_nis = np.array([q for *_, q in log])
    s0, s1 = _runs(res.stance)
    clip = (res.clipped_gyro.any(axis=1) if res.clipped_gyro is not None
            else np.zeros(t.size, bool))
    w_nav = np.einsum("nij,nj->ni", _dcm(res.attitude), rec.gyro_rad_s)
    rows = []
    for k in range(1, idx.size):
        a, b = idx[k - 1], idx[k]
        if not (ok[k - 1] and ok[k]):
            continue
        dr = gcp.xy_m[k] - gcp.xy_m[k - 1]
        l_true = float(np.hypot(*dr))
        if l_true < 0.3:
            continue
        de = pos[b] - pos[a]
        l_est = float(np.hypot(*de))
        u = de / max(l_est, 1e-9)
        # the stance run holding b, else the nearest within 0.2 s
        j = np.flatnonzero((s0 <= b) & (s1 > b))
        if j.size == 0:
            dist = np.minimum(np.abs(s0 - b), np.abs(s1 - 1 - b))
            j = np.array([int(np.argmin(dist))]) if dist.size else j
            if j.size and dist[j[0]] * (t[1] - t[0]) > 0.2:
                j = np.array([], int)
        row = {"k": k, "t": float(t[b]), "l_true": l_true, "l_est": l_est, "clips": int(
                   clip[a:b].sum()),
               "ratio": l_est / l_true, "speed": l_true / max(t[b] - t[a], 1e-9),
               "dt": float(t[b] - t[a])}
        # ZUPT corrections along the stride between the two foot-prints
        inz = (z_i > a) & (z_i <= b)
        row["corr_along"] = float(np.sum(z_dp[inz, :2] @ u)) if inz.any() else 0.0
        if j.size:
            lo, hi = s0[j[0]], s1[j[0]]
            inst = (z_i >= lo) & (z_i < hi)
            row.update({"stance_s": float((hi - lo) * (t[1] - t[0])),
                        "zupts": int(inst.sum()), "fp_in_stance": float((b - lo) / (hi - lo))})
            if inst.any():
                f = np.flatnonzero(inst)[0]
                row.update({"v_along": float(z_v[f, :2] @ u), "v_down": float(z_v[f, 2]),
                            "v_cross": float(z_v[f, 0] * u[1] - z_v[f, 1] * u[0]),
                            "nis_first": float(z_nis[f]),
                            "dp_first": float(z_dp[f, :2] @ u),
                            "dp_stance": float(np.sum(z_dp[inst, :2] @ u))})
        # the roll proxy: minus the mean rate about the horizontal axis across the stride (+ =
        # heel rising) over the stances at its two ends (at most 80 samples), times the stride
        # period: rad; a foot whose contact is h below the IMU loses about h x this
        lat = np.array([-u[1], u[0]])
        rates = []
        for i in (a, b):
            jj = np.flatnonzero((s0 <= i) & (s1 > i))
            if jj.size and s1[jj[0]] - s0[jj[0]] <= 80:
                rates.append(float(np.mean(w_nav[s0[jj[0]]:s1[jj[0]], :2] @ lat)))
        row["roll_proxy"] = -np.mean(rates) * row["dt"] if len(rates) == 2 else math.nan
        rows.append(row)
    ratio = float(np.median([r["ratio"] for r in rows])) if rows else 1.0
    fits = _fits(pos[idx][ok][:, ::-1], gcp.xy_m[ok], 1.0 / ratio)
    return rows, res, fits


def _fits(est, ref, stride_scale):
    """RMSE (m) at the foot-prints after the rigid 2-D fit (rotation + translation); after the
    rigid fit of the track scaled by ``stride_scale`` (1 / the median stride ratio: what right
    stride lengths would leave, the heading errors kept); after the similarity fit (rotation,
    translation and the best scale s, which also shrinks a track bent by heading errors), s."""
    ms, md = est.mean(axis=0), ref.mean(axis=0)
    a, b = est - ms, ref - md
    u, sv, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, d]) @ u.T
    scale = float((sv[0] + d * sv[1]) / np.sum(a * a))
    rigid = a @ r.T - b
    sim = scale * (a @ r.T) - b
    rms = lambda e: float(np.sqrt(np.mean(np.sum(e * e, axis=1))))  # noqa: E731
    a2 = a * stride_scale
    u2, _, vt2 = np.linalg.svd(a2.T @ b)
    d2 = np.sign(np.linalg.det(vt2.T @ u2.T)) or 1.0
    r2 = vt2.T @ np.diag([1.0, d2]) @ u2.T
    return {"rmse_rigid": rms(rigid), "rmse_similarity": rms(sim), "scale": scale,
            "rmse_stride_scaled": rms(a2 @ r2.T - b), "stride_scale": stride_scale}


def _med(rows, key):
    x = np.array([r.get(key, math.nan) for r in rows], dtype=float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else math.nan


def summary(key, rows, label="", fits=None):
    lt = np.array([r["l_true"] for r in rows])
    le = np.array([r["l_est"] for r in rows])
    sp = np.array([r["speed"] for r in rows])
    short = lt - le
    slope, icpt = np.polyfit(sp, short / lt, 1) if sp.size > 2 else (math.nan, math.nan)
    print(f"{key}{label}: {len(rows)} strides, path est/true {le.sum():.1f}/{lt.sum():.1f} m "
          f"({100 * (le.sum() / lt.sum() - 1):+.1f} %), median ratio "
          f"{np.median(le / lt):.3f}, median shortfall {np.median(short) * 100:.1f} cm, "
          f"shortfall/L = {icpt * 100:+.1f} % {slope * 100:+.1f} %/(m/s) x speed "
          f"(median speed {np.median(sp):.2f} m/s), median stance {_med(rows, 'stance_s'):.3f} s "
          f"{_med(rows, 'zupts'):.0f} ZUPTs, first ZUPT v_along {_med(rows, 'v_along'):+.3f} "
          f"v_down {_med(rows, 'v_down'):+.3f} m/s NIS {_med(rows, 'nis_first'):.0f}, "
          f"ZUPT corr along: first {_med(rows, 'dp_first') * 100:+.1f} cm, stance "
          f"{_med(rows, 'dp_stance') * 100:+.1f} cm, stride {_med(rows, 'corr_along') * 100:+.1f}"
          " cm", flush=True)
    q = np.array([r.get("roll_proxy", math.nan) for r in rows])
    if np.isfinite(q).sum() > 2:
        k = np.isfinite(q)
        print(f"  shortfall / roll proxy (stance roll rate x stride period): median "
              f"{np.median(short[k]) / np.median(q[k]):.3f} m (a height above the contact)",
              flush=True)
    if fits:
        print(f"  foot-print RMSE: rigid fit {fits['rmse_rigid']:.2f} m; strides scaled by "
              f"1 / median ratio = {fits['stride_scale']:.3f}: "
              f"{fits['rmse_stride_scaled']:.2f} m; "
              f"similarity fit {fits['rmse_similarity']:.2f} m (scale {fits['scale']:.3f})",
              flush=True)


def scale_consider(entry, data_root, res, kappa):
    """What a stride-scale consider term would do to the containment (offline, the estimate
    unchanged): one unknown scale error e ~ N(0, 1) for the whole walk, stride k (stance start
    to stance start, at most 2 s) of displacement dp_k and speed v_k off by e kappa v_k dp_k, so
    the horizontal position covariance gains u u^T, u = kappa sum_k v_k dp_k over the strides
    so far (the measured shortfall grows about linearly with speed). Returns the fraction of
    foot-prints inside 3 sigma after the rigid fit and after the consistency fit, without and
    with it, and the end sigma (m) without and with it."""
    import accuracy_real_walks as acc

    t = res.t_s
    gcp = _truth(entry, data_root, res)
    s0, _ = _runs(res.stance & res.aligned)
    u = np.zeros((t.size, 2))
    total = np.zeros(2)
    for a, b in zip(s0[:-1], s0[1:], strict=True):
        dp = res.position[b, :2] - res.position[a, :2]
        period = t[b] - t[a]
        if period <= 2.0:
            total = total + kappa * (np.linalg.norm(dp) / period) * dp
        u[b:] = total
    idx = np.clip(np.searchsorted(t, gcp.t_s), 0, t.size - 1)
    ok = res.aligned[idx]
    est, ref = res.position[idx][ok][:, [1, 0]], gcp.xy_m[ok]  # (east, north)
    cov = res.position_covariance[idx][ok][:, :2, :2][:, ::-1, ::-1]
    ue = u[idx][ok][:, [1, 0]]
    out = []
    for c in (cov, cov + np.einsum("ni,nj->nij", ue, ue)):
        _, d, _ = acc.fit_errors(est, ref, c)
        _, dc, _ = acc.consistency_fit(est, ref, c)
        out.append((float(np.mean(d <= 3.0)), float(np.mean(dc <= 3.0)),
                    math.sqrt(float(np.trace(c[-1])))))
    return out


def _dcm(q):
    """C_bn (N, 3, 3) of quaternions (w, x, y, z) (N, 4)."""
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def rolling_contact(entry, data_root, cfg, res, height_m):
    """The rolling-foot test. During a detected stance the foot still rolls about its ground
    contact (the lateral-axis rate is about -10 deg/s walking, -40 deg/s running, heel rising
    throughout), so the IMU, h above the contact, moves at w x r (r = h u_b, u_b the body's up
    axis: the mean specific force direction over the stances), not zero: a ZUPT that pins it
    loses about w h per second of every stride, the same at both ends of a stance (no
    touchdown innovation). Re-run with the detector's stance of ``res`` and the ZUPT measuring
    z = C_bn (w x r) (`Navigator.run`'s ``stance_velocity_mps``; C_bn from ``res``: an offline
    approximation of the filter's own attitude). Returns the rows, the result and the fits."""
    rec = entry.load(data_root)
    st = res.stance & res.aligned
    up_b = rec.accel_m_s2[st].mean(axis=0)
    up_b /= np.linalg.norm(up_b)
    v_b = np.cross(rec.gyro_rad_s, height_m * up_b)
    z = np.einsum("nij,nj->ni", _dcm(res.attitude), v_b) * st[:, None]
    return strides(entry, data_root, cfg, stance=res.stance, stance_velocity=z)


def stance_roll_rates(rec, res):
    """Median rate (deg/s) about the horizontal axis across the walking direction (NED, + =
    toe up) at the first, middle and last sample of each detected stance (3 to 80 samples)."""
    wn = np.einsum("nij,nj->ni", _dcm(res.attitude), rec.gyro_rad_s)
    s0, s1 = _runs(res.stance & res.aligned)
    out = []
    for lo, hi in zip(s0, s1, strict=True):
        if hi - lo < 3 or hi - lo > 80 or lo < 1:
            continue
        v = res.position[lo, :2] - res.position[max(lo - 100, 0), :2]
        if np.linalg.norm(v) < 0.3:
            continue
        u = v / np.linalg.norm(v)
        rate = wn[:, :2] @ np.array([-u[1], u[0]])
        out.append((rate[lo], np.median(rate[lo:hi]), rate[hi - 1]))
    return np.degrees(np.median(np.array(out), axis=0)) if out else np.full(3, math.nan)


SPEED_BINS_MPS = (0.0, 1.4, 1.9, 2.3, 2.7, 3.2, 6.0)


def by_speed(rows):
    """The pooled strides (at most 1.6 s: no stand) binned by stride speed: median shortfall
    1 - L_est / L_true, all strides and those without a clipped gyro sample."""
    rows = [r for r in rows if r["dt"] <= 1.6]
    q = np.array([r.get("roll_proxy", math.nan) for r in rows])
    k = np.isfinite(q)
    if k.sum() > 2:
        sh_m = np.array([r["l_true"] - r["l_est"] for r in rows])
        h_m = float(np.sum(q[k] * sh_m[k]) / np.sum(q[k] * q[k]))
        print(f"pooled: shortfall (m) vs roll proxy (rad) over {k.sum()} strides: correlation "
              f"{np.corrcoef(q[k], sh_m[k])[0, 1]:+.2f}, least squares through 0: h = "
              f"{h_m:.3f} m")
    sp = np.array([r["speed"] for r in rows])
    sh = 1.0 - np.array([r["ratio"] for r in rows])
    clean = np.array([r["clips"] == 0 for r in rows])
    print("pooled strides by speed: speed m/s | strides | median shortfall | without clips: "
          "strides, median shortfall")
    for lo, hi in zip(SPEED_BINS_MPS[:-1], SPEED_BINS_MPS[1:], strict=True):
        k = (sp >= lo) & (sp < hi)
        if not k.any():
            continue
        kc = k & clean
        clean_text = f"{kc.sum():3d}, {100 * np.median(sh[kc]):.1f} %" if kc.any() else "0"
        print(f"  {lo:.1f}-{hi:.1f} | {k.sum():3d} | {100 * np.median(sh[k]):.1f} % | "
              f"{clean_text}")


def _edit_stance(stance, erode_start, erode_end, dilate_end):
    out = stance.copy()
    s0, s1 = _runs(stance)
    for lo, hi in zip(s0, s1, strict=True):
        if erode_start or erode_end:
            a, b = lo + erode_start, hi - erode_end
            out[lo:hi] = False
            if b > a:
                out[a:b] = True
        if dilate_end:
            out[hi:hi + dilate_end] = True
    return out


TRUTHS = ("gcp", "gcp_wcf", "mocap", "umn_mocap")


def config_and_entries(sets, only_text):
    """``--set`` / ``--only``: the configuration and the recordings with foot-print or mocap
    truth (`footprint_runs.config_and_entries`)."""
    return footprint_runs.config_and_entries(sets, only_text, TRUTHS)


def main(argv=None) -> int:
    ap = footprint_runs.parser(__doc__.splitlines()[0])
    ap.add_argument("--strides", action="store_true")
    ap.add_argument("--erode", type=int, default=0, help="stance samples dropped at its start")
    ap.add_argument("--erode-end", type=int, default=0, help="stance samples dropped at its end")
    ap.add_argument("--dilate-end", type=int, default=0, help="samples added at a stance's end")
    ap.add_argument("--contact-height", type=float, default=0.0, metavar="H_M",
                    help="re-run with the ZUPT measuring the rolling contact's w x r, r = H_M up")
    ap.add_argument("--scale-consider", type=float, default=0.0, metavar="KAPPA",
                    help="containment with a stride-scale consider term, kappa per m/s")
    args = ap.parse_args(argv)
    cfg, entries = config_and_entries(args.set, args.only)
    pooled = []
    for entry in entries:
        rows, res, fits = strides(entry, args.data, cfg)
        pooled += rows
        summary(entry.key, rows, fits=fits)
        rec = entry.load(args.data)
        first, middle, last = stance_roll_rates(rec, res)
        print(f"  roll rate across the track at stance first / middle / last sample (median): "
              f"{first:+.0f} / {middle:+.0f} / {last:+.0f} deg/s", flush=True)
        if args.contact_height:
            rows2, res2, fits2 = rolling_contact(entry, args.data, cfg, res,
                                                 args.contact_height)
            summary(entry.key, rows2, fits=fits2,
                    label=f" [ZUPT at the rolling contact, h {args.contact_height} m]")
            (a0, c0, _), _ = scale_consider(entry, args.data, res, 1e-9)
            (a1, c1, _), _ = scale_consider(entry, args.data, res2, 1e-9)
            print(f"  inside 3 sigma {100 * a0:.0f} -> {100 * a1:.0f} % (consistency fit "
                  f"{100 * c0:.0f} -> {100 * c1:.0f} %)", flush=True)
        if args.scale_consider:
            (a0, c0, s0), (a1, c1, s1) = scale_consider(entry, args.data, res,
                                                        args.scale_consider)
            print(f"  stride-scale consider term, kappa {args.scale_consider} per m/s: inside "
                  f"3 sigma {100 * a0:.0f} -> {100 * a1:.0f} % (consistency fit {100 * c0:.0f} "
                  f"-> {100 * c1:.0f} %), end sigma {s0:.2f} -> {s1:.2f} m", flush=True)
        if args.strides:
            print("   k      t  L_true  L_est ratio speed stance zupts fp_pos v_along v_down "
                  "NIS_1 dp_1cm dp_st_cm corr_cm")
            for r in rows:
                print(f"  {r['k']:3d} {r['t']:6.2f} {r['l_true']:6.3f} {r['l_est']:6.3f} "
                      f"{r['ratio']:5.3f} {r['speed']:5.2f} {r.get('stance_s', math.nan):6.3f} "
                      f"{r.get('zupts', 0):4d} {r.get('fp_in_stance', math.nan):5.2f} "
                      f"{r.get('v_along', math.nan):+7.3f} {r.get('v_down', math.nan):+6.3f} "
                      f"{r.get('nis_first', math.nan):6.0f} "
                      f"{r.get('dp_first', math.nan) * 100:+6.1f} "
                      f"{r.get('dp_stance', math.nan) * 100:+6.1f} {r['corr_along'] * 100:+6.1f}")
        if args.erode or args.erode_end or args.dilate_end:
            st = _edit_stance(res.stance, args.erode, args.erode_end, args.dilate_end)
            rows2, _, fits2 = strides(entry, args.data, cfg, stance=st)
            label = (f" [stance -{args.erode} start -{args.erode_end} end "
                     f"+{args.dilate_end} end]")
            summary(entry.key, rows2, fits=fits2, label=label)
    if len(entries) > 1:
        by_speed(pooled)
    return 0


if __name__ == "__main__":
    sys.exit(main())
