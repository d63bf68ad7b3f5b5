"""What the touchdown fit leaves (`clip_repair.PeakRepair._fit`), and what predicts it.

For each recording with foot-print truth (default: the Koroglu runs; ``--only`` for others),
navigated with `Navigator.run` and ``NavConfig()`` (plus ``--set``), every touchdown fit is
logged (``PeakRepair.last_fit``): per clipped axis run the fitted excess rotation A, the
parabola's A0, the bound W T, the fit's sigma of A (`clip_repair._fitted_covariance`), the
window-mean touchdown velocity before / after the fit, and the position sigma b its errors leave
at the footfall; and, where the filter adds the clip's noise, the clipped body axis's vertical
component n_z = e_z . C_bn e_axis. The track is placed by the accuracy bench's consistency fit
(`accuracy_real_walks.consistency_fit`); per stride (foot-print k-1 -> k) the displacement error
is split along / across the true stride, and the heading kick is the change of the stride
direction's error from the previous stride.

Printed per run: fits, clipped runs, the median of A / A0, of |v| before -> after, of sigma_A
against its prior W T / sqrt(12); the clipped strides' along-track error (mean and RMS: one
sign or not) against the clean strides'; and per candidate heading sigma of a stride (root sum
over its clips of n_z^2 var_A, deg) the correlation with |kick| and the share of |kick| <= 3
sigma (the clean strides' kick RMS, the foot-prints' own noise, added in quadrature):
``fit`` (the fit's posterior), ``dA`` (|A - A0|), ``prior`` ((W T)^2 / 12), ``ST`` ((S T)^2,
S = filter.clip_fit_rate_sigma_deg_s). ``--strides`` lists the clipped strides.

    python bench/clip_fit_noise.py [--data DIR] [--only KEYS] [--set KEY=VALUE] [--strides]
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import accuracy_real_walks as accuracy  # noqa: E402  (the bench's fits and truth handling)
import footprint_runs  # noqa: E402  (bench/: the shared command line)

from zupt_ros.core import clip_repair, pipeline  # noqa: E402
from zupt_ros.core import ekf as ekf_module  # noqa: E402
from zupt_ros.io import datasets  # noqa: E402

FITS = []  # PeakRepair.last_fit of every fit
NZ = {}  # row time -> (e_z . C_bn e_i, i = 0..2) where a clip's noise was added
T_NOW = [None]
MODELS = ("fit", "dA", "prior", "ST")


def _install():
    """Log every fit and the attitude at each clip's noise (this process only)."""
    fit_release = clip_repair.PeakRepair._fit_and_release
    add_noise = ekf_module.ZuptEkf.add_body_rotation_noise
    step = pipeline.Navigator._step

    def logged_fit(self, first, last):
        self.last_fit = None
        out = fit_release(self, first, last)
        if self.last_fit is not None:
            FITS.append(self.last_fit)
        return out

    def logged_noise(self, variances_rad2, unknown_rad2=None):
        c = ekf_module.quaternion_to_dcm_tuple(self.q)
        NZ[T_NOW[0]] = (c[2, 0], c[2, 1], c[2, 2])
        return add_noise(self, variances_rad2, unknown_rad2)

    def timed_step(self, t, *a, **k):
        T_NOW[0] = t
        return step(self, t, *a, **k)

    clip_repair.PeakRepair._fit_and_release = logged_fit
    ekf_module.ZuptEkf.add_body_rotation_noise = logged_noise
    pipeline.Navigator._step = timed_step


def _runs(w_rad_s, s_rad_s):
    """One dict per fitted clip run; candidate variances of its excess A (rad^2)."""
    out = []
    for f in FITS:
        for i, axis in enumerate(f["axes"]):
            t = f["t_s"][i]
            a, a0, wt, sig = (f[k][i] for k in ("fitted_rad", "parabola_rad", "bound_rad",
                                                  "sigma_rad"))
            duration = wt / w_rad_s if w_rad_s > 0 else 0.0
            out.append({
                "t": t, "axis": axis, "A": a, "A0": a0, "WT": wt, "sig": sig,
                "nz": NZ.get(t, (0.0, 0.0, 0.0))[axis],
                "v0": float(np.linalg.norm(f["velocity_before_mps"])),
                "v1": float(np.linalg.norm(f["velocity_after_mps"])),
                "var": {"fit": sig * sig, "dA": (a - a0) ** 2, "prior": wt * wt / 12.0,
                        "ST": (s_rad_s * duration) ** 2}})
    return out


def analyse(entry, data_root, cfg, show):
    FITS.clear()
    NZ.clear()
    rec = entry.load(data_root)
    nav = pipeline.Navigator(cfg, rate_hz=rec.rate_hz)
    res = nav.run(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
    runs = _runs(cfg.filter.clip_excess_rate_rad_s, cfg.filter.clip_fit_rate_sigma_rad_s)
    if entry.truth == "gcp_wcf":
        gcp = datasets.load_koroglu_running_gcp(entry.truth_path(data_root))
    else:
        gcp = datasets.load_koroglu_gcp(entry.truth_path(data_root))
    arrays = {"t_s": res.t_s, "position": res.position,
              "position_covariance": res.position_covariance, "aligned": res.aligned}
    est, cov, ok = accuracy._at_times(arrays, gcp.t_s)
    est, cov, ref, times = est[ok], cov[ok], gcp.xy_m[ok], gcp.t_s[ok]
    _, d, (r_fit, t_fit) = accuracy.consistency_fit(est, ref, cov)
    placed = est @ r_fit.T + t_fit
    strides = []
    herr_prev = None
    for k in range(1, len(times)):
        dr, de = ref[k] - ref[k - 1], placed[k] - placed[k - 1]
        length = float(np.hypot(*dr))
        if length < 0.3:
            herr_prev = None
            continue
        u = dr / length
        ev = de - dr
        herr = math.remainder(math.atan2(de[1], de[0]) - math.atan2(dr[1], dr[0]), 2 * math.pi)
        kick = math.degrees(herr - herr_prev) if herr_prev is not None else math.nan
        herr_prev = herr
        mine = [r for r in runs if times[k - 1] < r["t"] <= times[k]]
        strides.append({"k": k, "t": times[k], "L": length, "along": float(ev @ u),
                        "cross": float(u[0] * ev[1] - u[1] * ev[0]), "kick": kick,
                        "runs": mine, "d": float(d[k])})
    clipped = [s for s in strides if s["runs"]]
    clean = [s for s in strides if not s["runs"]]
    kick_clean = [s["kick"] for s in clean if math.isfinite(s["kick"])]
    floor = float(np.sqrt(np.mean(np.square(kick_clean)))) if kick_clean else 0.0

    def med(key, rs=runs):
        return float(np.median([r[key] for r in rs])) if rs else math.nan

    def along(ss):
        a = np.array([s["along"] for s in ss])
        return (f"{a.mean():+.2f} / {np.sqrt(np.mean(a ** 2)):.2f} m ({a.size})" if a.size
                else "-")

    ratio = np.median([r["A"] / max(r["A0"], 1e-9) for r in runs]) if runs else math.nan
    prior_deg = math.degrees(med("WT")) / math.sqrt(12.0)
    b = [math.sqrt(f["position_var_m2"]) for f in FITS]
    print(f"{entry.key}: inside 3 sigma (consistency fit) {np.mean(d <= 3):.0%}; fits "
          f"{len(FITS)}, clip runs {len(runs)}; median A / A0 {ratio:.1f}, "
          f"|v| {med('v0'):.2f} -> {med('v1'):.2f} m/s, sigma_A {math.degrees(med('sig')):.1f} "
          f"deg (prior {prior_deg:.1f}), b per fit {np.median(b) if b else math.nan:.3f} m "
          f"(sum {sum(b):.2f} m)")
    print(f"   along-track error per stride, mean / RMS: clipped {along(clipped)}, clean "
          f"{along(clean)}; kick RMS clipped "
          f"{np.sqrt(np.nanmean([s['kick'] ** 2 for s in clipped])) if clipped else math.nan:.1f}"
          f" deg, clean {floor:.1f} deg")
    kc = np.array([abs(s["kick"]) for s in clipped])
    good = np.isfinite(kc)
    for m in MODELS:
        sig = np.array([math.degrees(math.sqrt(sum(r["nz"] ** 2 * r["var"][m]
                                                  for r in s["runs"]))) for s in clipped])
        if not good.any():
            break
        z = kc[good] / np.hypot(sig[good], floor)
        corr = float(np.corrcoef(kc[good], sig[good])[0, 1]) if np.std(sig[good]) > 0 else \
            math.nan
        print(f"   heading sigma {m:5s}: median {np.median(sig):5.2f} deg, corr with |kick| "
              f"{corr:+.2f}, |kick| <= 3 sigma {np.mean(z <= 3):.0%}")
    if show:
        for s in clipped:
            print(f"    k {s['k']:3d} t {s['t']:6.2f} along {s['along']:+5.2f} cross "
                  f"{s['cross']:+5.2f} kick {s['kick']:+6.1f} d {s['d']:4.1f} | " + "; ".join(
                      f"ax{r['axis']} A0 {math.degrees(r['A0']):4.1f} A "
                      f"{math.degrees(r['A']):4.1f} WT {math.degrees(r['WT']):4.1f} sig "
                      f"{math.degrees(r['sig']):4.1f} nz {r['nz']:+.2f} v {r['v0']:.2f}->"
                      f"{r['v1']:.2f}" for r in s["runs"]))


def main(argv=None) -> int:
    ap = footprint_runs.parser(__doc__.splitlines()[0])
    ap.add_argument("--strides", action="store_true")
    args = ap.parse_args(argv)
    _install()
    cfg, entries = footprint_runs.config_and_entries(args.set, args.only, ("gcp", "gcp_wcf"))
    for entry in entries:
        analyse(entry, args.data, cfg, args.strides)
    return 0


if __name__ == "__main__":
    sys.exit(main())
