"""What predicts the heading kick left after the touchdown fit (`clip_repair.PeakRepair._fit`)?

For each recording with foot-print truth (default: the Koroglu runs; ``--only`` for others),
navigated by `bench/running_diagnostics.py` (``NavConfig()`` plus ``--set``), every touchdown fit
is logged: per clipped axis run the fitted excess rotation A, the parabola's A0, the bound W T,
the clip's duration T, the clipped body axis's vertical component n_z = e_z . C_bn e_axis at the
clip's last sample, and the Jacobian J = d v_bar / d A of the mean strapdown velocity over the
stance window (m/s per rad) with the window-mean velocity before and after the fit. Per stride
(foot-print k-1 -> k) the fits of its swing give candidate heading sigmas (deg, root sum over
its clips of n_z^2 var_A):
- ``post``: var_A = diag(sigma_v^2 (J^T J)^-1), the least-squares posterior of A with a stated
  velocity sigma ``--sigma-v`` (m/s) of the mean touchdown velocity;
- ``resid``: the same with sigma_v^2 = |v_bar after the fit|^2 / 3 (the fit's own residual);
- ``dA``: var_A = (A - A0)^2 (how far the fit moved the parabola's amount);
- ``prior``: var_A = (W T)^2 / 12 (A uniform in [0, W T]);
- ``ST``: var_A = (S T)^2 (today's rule, S = filter.clip_fit_rate_sigma_deg_s).
Printed per run: the stride kicks' RMS on strides with / without fitted clips; per model the
correlation of |kick| with its sigma, the RMS of kick / sigma over the clipped strides, and the
share of |kick| <= 3 sigma (the unclipped strides' kick RMS, the foot-print noise floor, is
added in quadrature to every sigma). ``--strides`` lists the clipped strides.

    python bench/clip_fit_noise.py [--only KEYS] [--set KEY=VALUE] [--sigma-v 0.1] [--strides]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import running_diagnostics as rd  # noqa: E402  (sets ZUPT_ROS_KERNEL=python first)

from zupt_ros.core import clip_repair, pipeline  # noqa: E402
from zupt_ros.core import ekf as ekf_module  # noqa: E402

FITS = []  # dicts from PeakRepair.last_fit, plus n_z per run
NZ = {}  # t of the row -> e_z . C_bn e_i (i = 0..2) when a body rotation noise was added
T_NOW = [None]


def _install():
    fit_release = clip_repair.PeakRepair._fit_and_release
    add_noise = ekf_module.ZuptEkf.add_body_rotation_noise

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

    step = pipeline.Navigator._step

    def timed_step(self, t, *a, **k):
        T_NOW[0] = t
        return step(self, t, *a, **k)

    clip_repair.PeakRepair._fit_and_release = logged_fit
    ekf_module.ZuptEkf.add_body_rotation_noise = logged_noise
    pipeline.Navigator._step = timed_step


def _per_run(fit, sigma_v, s_rad_s):
    """Per clipped run of one fit: (t_last, n_z, var_A per model)."""
    n, m = len(fit["amounts"]), fit["window"]
    jac = np.array(fit["jac"]).reshape(n, m, 3).mean(axis=1).T  # 3 x n, window mean
    v0 = np.array(fit["residual0"]).reshape(m, 3).mean(axis=0)
    v1 = np.array(fit["residual"]).reshape(m, 3).mean(axis=0)
    jtj = jac.T @ jac
    inv = np.linalg.pinv(jtj) if np.all(np.isfinite(jtj)) else np.full((n, n), np.inf)
    out = []
    for i in range(n):
        wt, dur = fit["bounds"][i], fit["durations"][i]
        prior = wt * wt / 12.0
        post = sigma_v ** 2 * inv[i, i]
        resid = float(v1 @ v1) / 3.0 * inv[i, i]
        out.append({
            "t": fit["t_last"][i], "axis": fit["axes"][i], "A": fit["amounts"][i],
            "A0": fit["parabola"][i], "WT": wt, "T": dur, "v0": float(np.linalg.norm(v0)),
            "v1": float(np.linalg.norm(v1)), "jn": float(np.linalg.norm(jac[:, i])),
            "var": {"post": 1.0 / (1.0 / post + 1.0 / prior) if post > 0 else 0.0,
                    "resid": 1.0 / (1.0 / resid + 1.0 / prior) if resid > 0 else 0.0,
                    "dA": (fit["amounts"][i] - fit["parabola"][i]) ** 2,
                    "prior": prior, "ST": (s_rad_s * dur) ** 2}})
    return out


MODELS = ("post", "resid", "dA", "prior", "ST")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=rd.DEFAULT_DATA)
    ap.add_argument("--only", default="")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--sigma-v", type=float, default=0.1)
    ap.add_argument("--strides", action="store_true")
    args = ap.parse_args(argv)
    _install()
    cfg, entries = rd.config_and_entries(args.set, args.only)
    s_rad_s = cfg.filter.clip_fit_rate_sigma_rad_s
    pooled = {m: [] for m in MODELS}
    for entry in entries:
        FITS.clear()
        NZ.clear()
        rows = rd.analyse(entry, args.data, cfg, False)
        runs = [r for f in FITS for r in _per_run(f, args.sigma_v, s_rad_s)]
        for r in runs:
            r["nz"] = NZ.get(r["t"], (None,) * 3)[r["axis"]]
        kick_clipped, kick_clean, sig = [], [], {m: [] for m in MODELS}
        listing = []
        t_prev = None
        for q in rows:
            if t_prev is None or not math.isfinite(q["kick"]):
                t_prev = q["t"]
                continue
            mine = [r for r in runs if t_prev < r["t"] <= q["t"]]
            t_prev = q["t"]
            if not mine:
                kick_clean.append(q["kick"])
                continue
            kick_clipped.append(q["kick"])
            for m in MODELS:
                sig[m].append(math.degrees(math.sqrt(sum((r["nz"] or 0.0) ** 2 * r["var"][m]
                                                         for r in mine))))
            listing.append((q, mine))
        floor = float(np.sqrt(np.mean(np.square(kick_clean)))) if kick_clean else 0.0
        kc = np.abs(np.array(kick_clipped))
        print(f"{entry.key}: fits {len(FITS)}, clip runs {len(runs)}, kick RMS clipped strides "
              f"{np.sqrt(np.mean(kc ** 2)):.1f} deg ({kc.size}), clean {floor:.1f} deg "
              f"({len(kick_clean)}); median |nz| {np.median([abs(r['nz'] or 0) for r in runs]):.2f}"
              f", A/A0 median {np.median([r['A'] / max(r['A0'], 1e-9) for r in runs]):.1f}, "
              f"|v0| {np.median([r['v0'] for r in runs]):.2f} -> |v1| "
              f"{np.median([r['v1'] for r in runs]):.2f} m/s, |J| "
              f"{np.median([r['jn'] for r in runs]):.2f} m/s/rad")
        for m in MODELS:
            s = np.hypot(np.array(sig[m]), floor)
            z = kc / s
            corr = float(np.corrcoef(kc, sig[m])[0, 1]) if np.std(sig[m]) > 0 else math.nan
            pooled[m].append((kc, np.array(sig[m]), floor))
            print(f"   {m:6s} sigma median {np.median(sig[m]):6.2f} deg, corr {corr:+.2f}, "
                  f"RMS z {np.sqrt(np.mean(z ** 2)):5.2f}, inside 3 sigma {np.mean(z <= 3):.0%}")
        if args.strides:
            for q, mine in listing:
                print(f"    k {q['k']:3d} t {q['t']:6.2f} kick {q['kick']:+6.1f} " + "; ".join(
                    f"ax{r['axis']} T {1e3 * r['T']:4.0f}ms A0 {math.degrees(r['A0']):5.1f} A "
                    f"{math.degrees(r['A']):5.1f} WT {math.degrees(r['WT']):5.1f} nz "
                    f"{(r['nz'] or 0):+.2f} v {r['v0']:.2f}->{r['v1']:.2f} J {r['jn']:.1f}"
                    for r in mine))
    print("pooled:")
    for m in MODELS:
        kc = np.concatenate([p[0] for p in pooled[m]])
        s = np.concatenate([np.hypot(p[1], p[2]) for p in pooled[m]])
        raw = np.concatenate([p[1] for p in pooled[m]])
        print(f"   {m:6s} corr {np.corrcoef(kc, raw)[0, 1]:+.2f}, RMS z "
              f"{np.sqrt(np.mean((kc / s) ** 2)):5.2f}, inside 3 sigma {np.mean(kc / s <= 3):.0%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
