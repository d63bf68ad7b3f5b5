"""Reproduce Wang et al. 2018, Figs. 2, 3 and 4, with the real Navigator and a Monte-Carlo study.

For every setup point it compares, at the end of a straight walk north (along track = north,
cross track = east):

- eq. (11) / eq. (12) as published (s_N read as mean speed), at the walking time;
- the exact covariance predictor (`zupt_ros.core.analytic.ExactPredictor`) started from the
  Navigator's own initial covariance, with the same rest before the walk;
- the EKF's reported sigma (mean over the runs) north / east, i.e. along / across the true path
  like the predictions, from `Navigator.run(...).position_covariance`; and as the Navigator
  reports it, `sigma_par` / `sigma_perp` along / across its own estimated walking direction
  (the last stride's), which at high ARW mixes some cross-track sigma into the along-track one;
- the Monte-Carlo spread of the position error (truth minus estimate, north = along, east =
  across) over ``--runs`` seeded runs (IMU white noise of the stated ARW / VRW, and real ZUPT
  noise: the foot velocity seen by the ZUPT is white noise of sigma w): its standard deviation
  about the mean of the runs (with a 95 % chi-square interval), which is what the filter's sigma
  should match, and its RMS about the truth, which adds the deterministic error of the
  mechanisation on this gait; that error is measured by a noise-free run and reported as "bias".

Setups (gait: 1.12 s strides of 1.4 m, 0.44 s stance, i.e. 1.25 m/s; 2 s rest before the walk;
w = 0.01 m/s; VRW 0.14 mg/sqrt(Hz); 9-state filter; the true stance is given to the filter):
  Fig. 2  100 Hz, 95 strides (~107 s), ARW 0.01 .. 10 deg/sqrt(h), 11 log-spaced points;
  Fig. 4  VN-200 (ARW 0.21 deg/sqrt(h)), 142 strides (~160 s, ~200 m), 25 .. 800 Hz;
  Fig. 3  the 800 Hz point of Fig. 4 as time series (sigma vs t, exponent fits early / late).

Writes results.md, fig2_arw_sweep.csv, fig4_rate_sweep.csv, fig3_vn200_time.csv and the PNGs
fig2_arw_sweep.png, fig3_vn200_time.png, fig4_rate_sweep.png under --out, and prints the times.

    .venv/bin/python bench/paper_figures.py [--out bench/out/paper] [--runs 100] [--workers 2]
        [--figures fig2,fig3,fig4] [--arw-deg 0.01,1,10] [--rates 25,100,800]
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from zupt_ros import NavConfig, Navigator
from zupt_ros.core import analytic as an
from zupt_ros.core.sim import GaitSpec, simulate_walk
from zupt_ros.core.units import (
    arw_deg_per_sqrt_h_to_rad_per_sqrt_s,
    vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s,
)

REPO = Path(__file__).resolve().parents[1]

GAIT = GaitSpec(stride_period_s=1.12, stance_s=0.44, stride_length_m=1.4)
SPEED_MPS = GAIT.mean_speed_mps
ZUPT_SIGMA_MPS = 0.01
VRW_MG_RT_HZ = 0.14
INITIAL_REST_S = 2.0
FIG2_RATE_HZ = 100.0
FIG2_STRIDES = 95  # 106.4 s of strides + the final stance: ~107 s
FIG34_ARW_DEG = 0.21  # VN-200
FIG34_STRIDES = 142  # 159 s + final stance, 198.8 m: ~200 m in ~160 s
FIG2_ARW_DEFAULT = tuple(np.logspace(-2, 1, 11))
FIG4_RATES_DEFAULT = (25.0, 50.0, 100.0, 200.0, 400.0, 800.0)
EARLY_FIT_S = (2.0, 6.0)
LATE_FIT_S = (80.0, 160.0)


@dataclass(frozen=True)
class Point:
    """One setup point of a figure."""

    figure: str
    rate_hz: float
    arw_deg_rt_h: float
    n_strides: int
    series: bool = False  # record the error / sigma at every end of stance (Fig. 3)


# ---------------------------------------------------------------------------------------------
# one Monte-Carlo run (in a worker process)


@lru_cache(maxsize=4)
def truth_walk(rate_hz: float, n_strides: int):
    """Noise-free walk (truth and ideal sensor samples), cached per worker process."""
    return simulate_walk(n_strides=n_strides, rate_hz=rate_hz, gait=GAIT,
                         initial_rest_s=INITIAL_REST_S, final_rest_s=0.0, seed=None)


def record_indices(walk, series: bool) -> np.ndarray:
    """The final sample, or (series) every last stance sample of the walk and the final one."""
    n = walk.stance.size
    if not series:
        return np.array([n - 1])
    ends = np.flatnonzero(walk.stance[:-1] & ~walk.stance[1:])
    ends = ends[walk.t_s[ends] > INITIAL_REST_S]
    return np.append(ends, n - 1)


def nav_config(arw_deg_rt_h: float) -> NavConfig:
    return NavConfig.from_flat({
        "imu.gyro_arw_deg_rt_h": arw_deg_rt_h, "imu.accel_vrw_mg_rt_hz": VRW_MG_RT_HZ,
        "zupt.sigma_mps": ZUPT_SIGMA_MPS, "filter.states": 9,
        "alignment.initial_heading_sigma_deg": 0.0,
        # the paper's model: independent ZUPTs, no heading kicks
        "zupt.correlation_s": 0.0, "filter.gyro_scale_sigma": 0.0})


def run_one(task):
    """Simulate one noisy walk (seeded; seed None = noise-free) and run the Navigator on it.

    The IMU noise is the simulator's model (white gyro / accelerometer noise of density ARW /
    VRW, per-sample sigma density * sqrt(rate)) added to the cached noise-free samples.
    Returns (point, seed, errors (K, 2) m, filter sigmas (K, 2) m, p0 (9, 9), aligned index).
    """
    point, seed = task
    walk = truth_walk(point.rate_hz, point.n_strides)
    n = walk.t_s.size
    gyro, accel, stance_velocity = walk.gyro_rad_s, walk.accel_m_s2, None
    if seed is not None:
        rng = np.random.default_rng(seed)
        root_rate = math.sqrt(point.rate_hz)
        arw = arw_deg_per_sqrt_h_to_rad_per_sqrt_s(point.arw_deg_rt_h)
        vrw = vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(VRW_MG_RT_HZ)
        gyro = gyro + rng.standard_normal((n, 3)) * (arw * root_rate)
        accel = accel + rng.standard_normal((n, 3)) * (vrw * root_rate)
        stance_velocity = rng.standard_normal((n, 3)) * ZUPT_SIGMA_MPS
    out = Navigator(nav_config(point.arw_deg_rt_h)).run(
        walk.t_s, gyro, accel, stance=walk.stance, stance_velocity_mps=stance_velocity)
    idx = record_indices(walk, point.series)
    err = walk.position_m[idx, :2] - out.position[idx, :2]
    pcov = out.position_covariance[idx]
    sig = np.stack([np.sqrt(pcov[:, 0, 0]), np.sqrt(pcov[:, 1, 1]), out.sigma_par[idx],
                    out.sigma_perp[idx]], axis=1)
    i0 = int(np.argmax(out.aligned))
    p0 = np.zeros((9, 9))
    p0[0:3, 0:3] = out.attitude_covariance[i0]
    p0[3:6, 3:6] = out.velocity_covariance[i0]
    p0[6:9, 6:9] = out.position_covariance[i0]
    return point, seed, err, sig, p0, i0


# ---------------------------------------------------------------------------------------------
# predictions for a point


def exact_prediction(point: Point, p0: np.ndarray, i_align: int):
    """Exact predictor along the same sample grid as the Navigator, from its initial P.

    Returns per-sample (N,) arrays sigma_north, sigma_east indexed like the walk's samples
    (NaN before alignment).
    """
    walk = truth_walk(point.rate_hz, point.n_strides)
    n = walk.t_s.size
    walk_start = int(round(INITIAL_REST_S * point.rate_hz))
    arw = arw_deg_per_sqrt_h_to_rad_per_sqrt_s(point.arw_deg_rt_h)
    vrw = vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(VRW_MG_RT_HZ)
    pred = an.ExactPredictor.from_gait(GAIT, point.rate_hz, arw, vrw, ZUPT_SIGMA_MPS)
    out = pred.predict((n - walk_start) / point.rate_hz, p0=p0,
                       lead_in_rest_s=(walk_start - i_align - 1) / point.rate_hz,
                       per_sample=True)
    sig = np.full((n, 2), np.nan)
    sig[i_align + 1:] = np.sqrt(np.stack([out.position_covariance_m2[:, 0, 0],
                                          out.position_covariance_m2[:, 1, 1]], axis=1))
    return sig


def published(point: Point, walking_time_s):
    """eq. (11), eq. (12) at the walking time(s) (s since the walk started)."""
    arw = arw_deg_per_sqrt_h_to_rad_per_sqrt_s(point.arw_deg_rt_h)
    gait = (GAIT.stride_period_s, GAIT.stance_s, point.rate_hz, ZUPT_SIGMA_MPS)
    return (an.sigma_parallel_m(walking_time_s, *gait),
            an.sigma_perpendicular_m(walking_time_s, *gait, arw, SPEED_MPS))


def std_interval(errors: np.ndarray):
    """Standard deviation over runs (axis 0) and its 95 % chi-square interval (Gaussian)."""
    from scipy.stats import chi2

    n = errors.shape[0]
    std = np.std(errors, axis=0, ddof=1)
    lo = std * math.sqrt((n - 1) / chi2.ppf(0.975, n - 1))
    hi = std * math.sqrt((n - 1) / chi2.ppf(0.025, n - 1))
    return std, lo, hi


# ---------------------------------------------------------------------------------------------
# driver


def run_points(points, runs, workers, seed_base=2018):
    """All Monte-Carlo runs of all points over a process pool; results grouped per point."""
    tasks = [(p, (seed_base, i_point, run)) for i_point, p in enumerate(points)
             for run in range(runs)]
    tasks += [(p, None) for p in points]  # the noise-free runs (deterministic error)
    grouped = {p: {"err": [], "sig": [], "p0": None, "i0": None, "bias": None} for p in points}
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(run_one, tasks, chunksize=max(1, runs // 4)))
    else:
        results = [run_one(t) for t in tasks]
    for point, seed, err, sig, p0, i0 in results:
        g = grouped[point]
        if seed is None:
            g["bias"] = err
            continue
        g["err"].append(err)
        g["sig"].append(sig)
        if g["p0"] is None:
            g["p0"], g["i0"] = p0, i0
    return grouped


def summarize(point, g):
    """Final-time comparison row for one point (dict of floats)."""
    walk = truth_walk(point.rate_hz, point.n_strides)
    err = np.array(g["err"])[:, -1, :]  # (runs, 2)
    sig = np.array(g["sig"])[:, -1, :]
    t_walk = float(walk.t_s[-1] - INITIAL_REST_S)
    eq11, eq12 = published(point, t_walk)
    exact = exact_prediction(point, g["p0"], g["i0"])[-1]
    std, lo, hi = std_interval(err)
    rms = np.sqrt(np.mean(err**2, axis=0))
    bias = g["bias"][-1]
    ekf = sig.mean(axis=0)
    arw = arw_deg_per_sqrt_h_to_rad_per_sqrt_s(point.arw_deg_rt_h)
    vrw = vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(VRW_MG_RT_HZ)
    return {
        "arw_deg_rt_h": point.arw_deg_rt_h, "rate_hz": point.rate_hz, "runs": err.shape[0],
        "walking_time_s": t_walk,
        "eq11_m": eq11, "exact_par_m": exact[0], "ekf_par_m": ekf[0], "mc_std_par_m": std[0],
        "mc_par_lo_m": lo[0], "mc_par_hi_m": hi[0], "mc_rms_par_m": rms[0],
        "bias_par_m": bias[0],
        "eq12_m": eq12, "exact_perp_m": exact[1], "ekf_perp_m": ekf[1], "mc_std_perp_m": std[1],
        "mc_perp_lo_m": lo[1], "mc_perp_hi_m": hi[1], "mc_rms_perp_m": rms[1],
        "bias_perp_m": bias[1],
        "eq11_over_ekf": eq11 / ekf[0], "exact_over_ekf_par": exact[0] / ekf[0],
        "mc_over_ekf_par": std[0] / ekf[0],
        "eq12_over_ekf": eq12 / ekf[1], "exact_over_ekf_perp": exact[1] / ekf[1],
        "mc_over_ekf_perp": std[1] / ekf[1],
        "mean_err_par_m": float(err[:, 0].mean()), "mean_err_perp_m": float(err[:, 1].mean()),
        "ekf_own_dir_par_m": ekf[2], "ekf_own_dir_perp_m": ekf[3],
        "vrw_ratio": an.vrw_negligibility_ratio(vrw, GAIT.swing_s, ZUPT_SIGMA_MPS, GAIT.stance_s,
                                                point.rate_hz),
        "high_arw_ratio": an.high_arw_ratio(arw, GAIT.swing_s, ZUPT_SIGMA_MPS),
    }


def series_table(point, g):
    """Fig. 3 time series: per end of stance, the four sigmas of both axes."""
    walk = truth_walk(point.rate_hz, point.n_strides)
    idx = record_indices(walk, True)
    t_walk = walk.t_s[idx] - INITIAL_REST_S
    err = np.array(g["err"])  # (runs, K, 2)
    sig = np.array(g["sig"]).mean(axis=0)
    std = np.std(err, axis=0, ddof=1)
    exact = exact_prediction(point, g["p0"], g["i0"])[idx]
    eq11, eq12 = published(point, t_walk)
    return {"walking_time_s": t_walk, "eq11_m": eq11, "exact_par_m": exact[:, 0],
            "ekf_par_m": sig[:, 0], "mc_std_par_m": std[:, 0], "eq12_m": eq12,
            "exact_perp_m": exact[:, 1], "ekf_perp_m": sig[:, 1], "mc_std_perp_m": std[:, 1]}


def exponents(series):
    """Fitted exponents of the cross-track sigmas over the early and late windows."""
    t = series["walking_time_s"]
    fits = {}
    for name in ("eq12_m", "exact_perp_m", "ekf_perp_m", "mc_std_perp_m"):
        row = {}
        for label, (lo, hi) in (("early", EARLY_FIT_S), ("late", LATE_FIT_S)):
            sel = (t >= lo) & (t <= hi)
            row[label] = (an.power_law_exponent(t[sel], series[name][sel]) if sel.sum() >= 2
                          else math.nan)
        fits[name] = row
    return fits


# ---------------------------------------------------------------------------------------------
# output


def write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def markdown_table(rows, key, key_label):
    """Two tables (along, across track): the four predictions side by side, and their ratios."""
    lines = []
    for axis, eq, label in (("par", "eq11", "along track (north)"),
                            ("perp", "eq12", "across track (east)")):
        lines += [f"{label}, m:", "",
                  f"| {key_label} | eq. {eq[2:]} | exact | EKF | EKF own dir | MC std [95 %] | "
                  f"MC RMS | bias | {eq}/EKF | exact/EKF | MC std/EKF |", "|" + "---|" * 11]
        for r in rows:
            lines.append(
                f"| {r[key]:.4g} | {r[eq + '_m']:.4g} | {r[f'exact_{axis}_m']:.4g}"
                f" | {r[f'ekf_{axis}_m']:.4g} | {r[f'ekf_own_dir_{axis}_m']:.4g}"
                f" | {r[f'mc_std_{axis}_m']:.4g}"
                f" [{r[f'mc_{axis}_lo_m']:.3g}, {r[f'mc_{axis}_hi_m']:.3g}]"
                f" | {r[f'mc_rms_{axis}_m']:.4g} | {r[f'bias_{axis}_m']:+.3g}"
                f" | {r[eq + '_over_ekf']:.3f} | {r[f'exact_over_ekf_{axis}']:.3f}"
                f" | {r[f'mc_over_ekf_{axis}']:.3f} |")
        lines.append("")
    lines += [f"| {key_label} | VRW ratio | high-ARW ratio |", "|---|---|---|"]
    lines += [f"| {r[key]:.4g} | {r['vrw_ratio']:.3g} | {r['high_arw_ratio']:.3g} |"
              for r in rows]
    return "\n".join(lines)


def plot_sweep(path, rows, key, xlabel, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.array([r[key] for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    for ax, axis, eq in ((axes[0], "par", "eq11_m"), (axes[1], "perp", "eq12_m")):
        get = lambda name: np.array([r[name] for r in rows])  # noqa: E731
        ax.loglog(x, get(eq), "r--", label=f"eq. ({11 if axis == 'par' else 12})")
        ax.loglog(x, get(f"exact_{axis}_m"), "b-", label="exact predictor")
        ax.loglog(x, get(f"ekf_{axis}_m"), "ko", mfc="none", label="EKF reported sigma")
        std = get(f"mc_std_{axis}_m")
        yerr = np.vstack([std - get(f"mc_{axis}_lo_m"), get(f"mc_{axis}_hi_m") - std])
        ax.errorbar(x, std, yerr=yerr, fmt="gs", ms=4, capsize=2, label="Monte-Carlo std")
        ax.loglog(x, get(f"mc_rms_{axis}_m"), "gx", ms=5, label="Monte-Carlo RMS (with bias)")
        if key == "rate_hz":
            from matplotlib.ticker import NullFormatter

            ax.set_xticks(x, [f"{v:g}" for v in x])
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"sigma {'along' if axis == 'par' else 'across'} track [m]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_series(path, series, fits, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = series["walking_time_s"]
    fig, ax = plt.subplots(figsize=(7.5, 5))
    styles = (("eq11_m", "r--", "eq. (11)"), ("exact_par_m", "b-", "exact, along"),
              ("ekf_par_m", "b:", "EKF, along"), ("mc_std_par_m", "bs", "MC std, along"),
              ("eq12_m", "m--", "eq. (12)"), ("exact_perp_m", "c-", "exact, across"),
              ("ekf_perp_m", "c:", "EKF, across"), ("mc_std_perp_m", "co", "MC std, across"))
    for name, style, label in styles:
        kw = {"ms": 2.5, "mfc": "none"} if style[-1] in "so" else {}
        if name in fits:
            label += f" (t^{fits[name]['early']:.2f} early, t^{fits[name]['late']:.2f} late)"
        ax.loglog(t, series[name], style, label=label, **kw)
    for lo, hi, color in ((*EARLY_FIT_S, "tab:green"), (*LATE_FIT_S, "tab:orange")):
        ax.axvspan(lo, min(hi, t[-1]), color=color, alpha=0.08)
    ax.set_xlabel("walking time [s]")
    ax.set_ylabel("position sigma [m]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _floats(text):
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of numbers: {text!r}") \
            from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"need positive numbers: {text!r}")
    return values


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=REPO / "bench" / "out" / "paper")
    p.add_argument("--runs", type=int, default=100, help="Monte-Carlo runs per point")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--figures", default="fig2,fig3,fig4",
                   help="comma list of fig2, fig3, fig4")
    p.add_argument("--arw-deg", type=_floats, default=FIG2_ARW_DEFAULT,
                   help="Fig. 2 ARW points, deg/sqrt(h) (default 11 from 0.01 to 10)")
    p.add_argument("--rates", type=_floats, default=FIG4_RATES_DEFAULT,
                   help="Fig. 4 sample rates, Hz (default 25,50,100,200,400,800)")
    p.add_argument("--fig2-strides", type=int, default=FIG2_STRIDES)
    p.add_argument("--fig34-strides", type=int, default=FIG34_STRIDES)
    args = p.parse_args(argv)
    figures = {f.strip() for f in args.figures.split(",") if f.strip()}
    if not figures or not figures <= {"fig2", "fig3", "fig4"}:
        p.error(f"--figures: use fig2, fig3, fig4, got {args.figures!r}")
    if args.runs < 2 or args.workers < 1 or args.fig2_strides < 2 or args.fig34_strides < 2:
        p.error("--runs >= 2, --workers >= 1, strides >= 2")
    args.figures = figures
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    report = ["# Paper reproduction: Wang et al. 2018, Figs. 2-4", "",
              f"Runs per point: {args.runs}; workers: {args.workers}; gait {GAIT.stride_period_s}"
              f" s / {GAIT.stance_s} s stance / {GAIT.stride_length_m} m ({SPEED_MPS:.3g} m/s);"
              f" w = {ZUPT_SIGMA_MPS} m/s; VRW {VRW_MG_RT_HZ} mg/sqrt(Hz); {INITIAL_REST_S} s"
              " rest before the walk. Sigmas in m at the end of the walk (final stance).", "",
              "Columns: eq. 11 / eq. 12 as published (s_N = mean speed) at the walking time; "
              "exact = `ExactPredictor` from the Navigator's initial covariance; EKF = the "
              "filter's sigma north / east (mean over runs); EKF own dir = the Navigator's "
              "sigma_par / sigma_perp along / across its estimated walking direction; MC std = "
              "spread of the true error over the runs (95 % interval); MC RMS = RMS of the true "
              "error, which adds the bias; bias = error of a noise-free run (mechanisation "
              "error on this gait, truth minus estimate).", ""]
    timings = {}

    if "fig2" in args.figures:
        t0 = time.perf_counter()
        points = [Point("fig2", FIG2_RATE_HZ, float(a), args.fig2_strides) for a in args.arw_deg]
        grouped = run_points(points, args.runs, args.workers)
        rows = [summarize(p, grouped[p]) for p in points]
        write_csv(args.out / "fig2_arw_sweep.csv", rows)
        plot_sweep(args.out / "fig2_arw_sweep.png", rows, "arw_deg_rt_h", "ARW [deg/sqrt(h)]",
                   f"Fig. 2: {FIG2_RATE_HZ:g} Hz, {rows[0]['walking_time_s']:.1f} s walk")
        high = [r for r in rows if r["arw_deg_rt_h"] >= 1.0]
        report += ["## Fig. 2: position sigma vs ARW", "", markdown_table(rows, "arw_deg_rt_h",
                                                                          "ARW deg/sqrt(h)"), ""]
        report += verdicts(rows, high)
        timings["fig2"] = time.perf_counter() - t0
        print(f"fig2: {len(points)} points x {args.runs} runs in {timings['fig2']:.1f} s",
              flush=True)

    if args.figures & {"fig3", "fig4"}:
        t0 = time.perf_counter()
        rates = args.rates if "fig4" in args.figures else (800.0,)
        if "fig3" in args.figures and 800.0 not in rates:
            rates = (*rates, 800.0)
        points = [Point("fig4", float(f), FIG34_ARW_DEG, args.fig34_strides,
                        series=("fig3" in args.figures and f == 800.0)) for f in rates]
        grouped = run_points(points, args.runs, args.workers)
        if "fig4" in args.figures:
            rows = [summarize(p, grouped[p]) for p in points if p.rate_hz in args.rates]
            write_csv(args.out / "fig4_rate_sweep.csv", rows)
            plot_sweep(args.out / "fig4_rate_sweep.png", rows, "rate_hz", "sample rate [Hz]",
                       f"Fig. 4: VN-200 (ARW {FIG34_ARW_DEG} deg/sqrt(h)), "
                       f"{rows[0]['walking_time_s']:.1f} s walk")
            report += ["## Fig. 4: position sigma vs sample rate (VN-200)", "",
                       markdown_table(rows, "rate_hz", "rate Hz"), ""]
            report += verdicts(rows, None)
        if "fig3" in args.figures:
            point = next(p for p in points if p.series)
            series = series_table(point, grouped[point])
            fits = exponents(series)
            names = list(series)
            write_csv(args.out / "fig3_vn200_time.csv",
                      [{k: float(series[k][i]) for k in names}
                       for i in range(series["walking_time_s"].size)])
            plot_series(args.out / "fig3_vn200_time.png", series, fits,
                        "Fig. 3 analogue: VN-200, 800 Hz, sigma vs time")
            report += ["## Fig. 3 analogue: VN-200 at 800 Hz, sigma vs time", "",
                       f"Cross-track exponents fitted over {EARLY_FIT_S[0]:g}-{EARLY_FIT_S[1]:g}"
                       f" s (early) and {LATE_FIT_S[0]:g}-{LATE_FIT_S[1]:g} s (late):", "",
                       "| curve | early | late |", "|---|---|---|"]
            report += [f"| {k} | {v['early']:.3f} | {v['late']:.3f} |" for k, v in fits.items()]
            report.append("")
        timings["fig3/fig4"] = time.perf_counter() - t0
        print(f"fig3/fig4: {len(points)} points x {args.runs} runs in "
              f"{timings['fig3/fig4']:.1f} s", flush=True)

    total = time.perf_counter() - t_start
    report += ["## Timing", ""] + [f"- {k}: {v:.1f} s" for k, v in timings.items()]
    report += [f"- total: {total:.1f} s ({os.cpu_count()} CPUs seen, {args.workers} workers)", ""]
    (args.out / "results.md").write_text("\n".join(report))
    print(f"total {total:.1f} s; results in {args.out}")
    return 0


def verdicts(rows, high):
    """Plain statements of the measured agreement (no fudging: these are the numbers)."""

    def span(name, sel):
        values = [r[name] for r in sel]
        return f"{min(values):.3f} .. {max(values):.3f}"

    lines = [
        f"- exact predictor / EKF reported sigma: along {span('exact_over_ekf_par', rows)}, "
        f"across {span('exact_over_ekf_perp', rows)}",
        f"- eq. (11) / EKF (along track): {span('eq11_over_ekf', rows)}",
        f"- eq. (12) / EKF (across track): {span('eq12_over_ekf', rows)}",
    ]
    if high:
        lines.append(f"- eq. (12) / EKF at ARW >= 1 deg/sqrt(h): {span('eq12_over_ekf', high)}")
    lines += [
        f"- Monte-Carlo std / EKF sigma: along {span('mc_over_ekf_par', rows)}, "
        f"across {span('mc_over_ekf_perp', rows)}",
        f"- deterministic error of a noise-free run (bias), along: "
        f"{span('bias_par_m', rows)} m, across: {span('bias_perp_m', rows)} m", ""]
    return lines


if __name__ == "__main__":
    sys.exit(main())
