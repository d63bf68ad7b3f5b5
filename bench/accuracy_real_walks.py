"""Accuracy of the ZUPT navigator on the real foot-IMU walks, with ONE default configuration.

Every recording of `zupt_ros.io.datasets.DATASETS` is imported (its preset), written to a ROS 2 bag
(`bagio.write_recording_bag`) and replayed with `zupt_ros.cli.replay.replay_bag` and `NavConfig()`
(no per-file tuning). Per-walk outputs (trajectory.csv, summary.json, output_bag/, report.png,
truth_fit.png) go to ``bench/out/accuracy/<key>/``; the tables to
``bench/out/accuracy/results.md`` and ``results.csv``.

Metrics (horizontal = 2-D; all positions ENU, m):
- closed loops (x-io short / long, OpenShoe figure-eight): end - start, horizontal and 3-D, and
  in % of the walked distance (sum of stride lengths of the online gait estimate);
- gaitmap walk (left and right foot, heel marker FCC of the optical motion capture, at the mocap
  times while the navigator is aligned): position error after a rigid 2-D fit (rotation +
  translation, no scale, no reflection) of the WHOLE track (primary), and after a fit of the
  start only (translation at the first point, rotation from the first 8 s of walking);
- Koroglu walks 31-36 (surveyed footsteps, `.mat` GCP_meters): RMSE at the footsteps after a
  rigid 2-D fit of the whole track (primary; as the author's figures), and with the start pinned
  (rotation only about the start). The `.mat` frame and ENU are related by a proper rotation: the
  reflected fit is computed too and is far worse (the stride CSV copy is the mirrored one);
- koroglu-running 30-66 (measured foot-prints `GCP_wcf` at the IMU samples `strideIndex`) as
  the Koroglu walks; UMN left / right foot (60 Hz, reference foot position at every sample) as
  the gaitmap walk;
- stair recordings (no truth): distance and net displacement (horizontal, vertical);
- containment: fraction of truth points whose error lies inside the filter's 3-sigma ellipse,
  i.e. Mahalanobis distance d <= 3 with the horizontal position covariance rotated by the fit
  (for 2 dof, P(d <= 3) = 1 - exp(-4.5) = 0.9889: the same test as chi-square 2-dof at
  p = 0.9889). For loops the only truth point is the end (true end = start);
- containment (consistency fit): the same test after the rigid 2-D transform that makes the
  track most consistent with its own covariance (minimum sum of d^2, `consistency_fit`), with a
  reference error of REFERENCE_SIGMA_M added to the covariance. The whole-track least-squares
  fit is unfair to a covariance: the navigation starts at a known pose (covariance ~0), but the
  Euclidean fit spreads the end's drift over the whole track, so the start is moved off by up to
  the track's RMSE and almost every point of the first seconds lands outside its (tiny)
  ellipse. The consistency fit keeps the start where the covariance says it is, and still
  frees the three unknowns (heading, origin) that no IMU observes;
- the ratio of filter sigma to analytic sigma (eqs. 11, 12) at the end, along and across;
- by gait class (walk / fast walk / run, `gait_class`): mean and worst RMSE (loops: closure) and
  the containment of all the class's truth points pooled, next to issue 10's targets.

    python bench/accuracy_real_walks.py [--data DIR] [--out DIR]

The recordings are read from ``--data DIR`` (default: ``shared/data`` beside the repository,
with each folder's PROVENANCE.md); without it the bench says so in one line and exits 2.
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from zupt_ros import ConfigError
from zupt_ros.cli import replay
from zupt_ros.core.config import NavConfig
from zupt_ros.io import bagio, datasets

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parent.parent / "shared" / "data"
DEFAULT_OUT = HERE / "out" / "accuracy"
D_MAX = 3.0  # Mahalanobis radius of the 3-sigma ellipse (2 dof: p = 0.9889)
START_FIT_WALK_S = 8.0
FOOTSTEP_WINDOW_S = 0.2  # a surveyed footstep counts as detected with a stance within +-0.2 s
#: The author's published SHS RMSE per walk (koroglu-gcp/PROVENANCE.md), m.
PUBLISHED_RMSE_M = {"koroglu_31": 0.31, "koroglu_32": 0.54, "koroglu_33": 1.17,
                    "koroglu_36": 1.24}
#: x-io's own tracker, 3-D end error (xio-gait-tracking/PROVENANCE.md), m.
PUBLISHED_CLOSURE_M = {"xio_short_walk": 0.082, "xio_long_walk": 0.421}
TARGETS = {"xio_short_walk": 0.06, "xio_long_walk": 0.25}
#: Issue 10's per-recording limits (m): RMSE, or horizontal loop closure for the x-io loops.
TARGET_MAX_M = {"koroglu_31": 0.32, "koroglu_32": 0.35, "koroglu_33": 0.41, "koroglu_36": 0.66,
                "umn_right": 1.31, "umn_left": 3.34, "xio_short_walk": 0.028,
                "xio_long_walk": 0.079, "gaitmap_walk_left": 0.25, "gaitmap_walk_right": 0.25}
KOROGLU_MEAN_TARGET_M = 0.5
CONTAINMENT_TARGET = 0.90
#: Error of the reference point itself, m (1 sigma per horizontal axis): the mocap marker
#: (gaitmap heel, UMN foot) and the surveyed footprint are not the IMU, and their offset turns
#: with the foot (heading, and pitch in swing), which no rigid fit removes.
REFERENCE_SIGMA_M = 0.02


# ---------------------------------------------------------------------------------------------
# Fits and statistics
# ---------------------------------------------------------------------------------------------


def rigid_fit_2d(src: np.ndarray, dst: np.ndarray, reflect: bool = False, pin_origin=False):
    """(R (2x2), t (2,)) minimising sum |R src + t - dst|^2 (Kabsch). ``reflect`` forces
    det R = -1; ``pin_origin`` fixes t = 0 (rotation about the origin only)."""
    if pin_origin:
        ms, md = np.zeros(2), np.zeros(2)
    else:
        ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    flip = np.diag([1.0, -1.0]) if reflect else np.eye(2)
    u, _, vt = np.linalg.svd((a @ flip).T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, d]) @ u.T @ flip
    return r, md - r @ ms


def mahalanobis(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """sqrt(e^T P^-1 e) per row; inf where P is singular and e is not zero."""
    out = np.empty(err.shape[0])
    for k in range(err.shape[0]):
        try:
            out[k] = math.sqrt(float(err[k] @ np.linalg.solve(cov[k], err[k])))
        except np.linalg.LinAlgError:
            out[k] = 0.0 if not err[k].any() else math.inf
    return out


def _at_times(arrays, times_s):
    """ENU horizontal positions (linear interpolation) and 2x2 ENU covariances (nearest sample)
    of the replay at ``times_s``, plus a mask of the times where the navigator was aligned."""
    t = arrays["t_s"]
    pos = arrays["position"]
    east = np.interp(times_s, t, pos[:, 1])
    north = np.interp(times_s, t, pos[:, 0])
    idx = np.clip(np.searchsorted(t, times_s), 0, t.size - 1)
    p = arrays["position_covariance"][idx]
    cov_en = np.stack([np.stack([p[:, 1, 1], p[:, 1, 0]], -1),
                       np.stack([p[:, 0, 1], p[:, 0, 0]], -1)], -2)
    aligned = arrays["aligned"][idx] & (times_s >= t[0]) & (times_s <= t[-1])
    return np.column_stack([east, north]), cov_en, aligned


def consistency_fit(est, truth, cov, reference_sigma_m=REFERENCE_SIGMA_M):
    """The rigid 2-D transform (R, t) minimising sum d_k^2, d_k the Mahalanobis distance of
    R est_k + t - truth_k under C_k = R P_k R^T + s^2 I (s = ``reference_sigma_m``): the
    placement of the track that agrees best with its own covariance. For a given R, t is
    the weighted least-squares solution; R by a scan of the whole circle (0.25 deg steps, from
    the Euclidean fit's rotation) and a bounded 1-D search about its best. (A scan of +-20 deg
    about the Euclidean fit missed the minimum where a large heading error mid-track makes
    the two fits differ by more: koroglu_running_30, 46 % inside at its true minimum, 2 % at
    the window's edge.) Returns the errors (N,) m, the distances d and (R, t)."""
    from scipy.optimize import minimize_scalar

    r0, _ = rigid_fit_2d(est, truth)
    theta0 = math.atan2(r0[1, 0], r0[0, 0])
    floor = max(reference_sigma_m**2, 1e-12) * np.eye(2)

    def solve(theta):
        c, s = math.cos(theta), math.sin(theta)
        r = np.array([[c, -s], [s, c]])
        w = np.linalg.inv(r @ cov @ r.T + floor)
        t = np.linalg.solve(w.sum(axis=0), np.einsum("nij,nj->i", w, truth - est @ r.T))
        err = est @ r.T + t - truth
        return float(np.einsum("ni,nij,nj->", err, w, err)), r, t, err, w

    scan = theta0 + np.radians(np.arange(-720, 720) * 0.25)
    best = scan[int(np.argmin([solve(th)[0] for th in scan]))]
    step = math.radians(0.25)
    theta = minimize_scalar(lambda th: solve(th)[0], bounds=(best - step, best + step),
                            method="bounded").x
    _, r, t, err, w = solve(theta)
    d = np.sqrt(np.einsum("ni,nij,nj->n", err, w, err))
    return np.hypot(err[:, 0], err[:, 1]), d, (r, t)


def _consistency(row, est, ref, cov):
    """Containment and median d after the consistency fit, into ``row``."""
    _, d, _ = consistency_fit(est, ref, cov)
    row.update({"truth_inside_cfit": int(np.sum(d <= D_MAX)),
                "containment_cfit": float(np.mean(d <= D_MAX)),
                "median_d_cfit": float(np.median(d)),
                "nees_cfit": float(np.mean(d**2) / 2.0)})  # per dof; 1 when consistent


def fit_errors(est, truth, cov, **fit_kw):
    """Errors (N,) m after the fit, the Mahalanobis distances, and the fit."""
    r, t = rigid_fit_2d(est, truth, **fit_kw)
    err = est @ r.T + t - truth
    cov_fit = r @ cov @ r.T
    return np.hypot(err[:, 0], err[:, 1]), mahalanobis(err, cov_fit), (r, t)


# ---------------------------------------------------------------------------------------------
# Per-walk evaluation
# ---------------------------------------------------------------------------------------------


def evaluate(entry, data_root: Path, out_root: Path, work: Path, cfg: NavConfig,
             transform=None, name: str | None = None) -> dict:
    """One recording's row. ``transform`` (rec -> (t_s, gyro, accel) arrays, e.g. a decimated or
    re-stamped copy, bench/rate_robustness.py) replaces the samples written to the bag; the
    truth is compared in the recording's own time base. ``name``: the output folder (default
    the key)."""
    row = {"key": entry.key, "truth": entry.truth, "description": entry.description,
           "gait_class": gait_class(entry.key)}
    try:
        rec = entry.load(data_root)
    except (OSError, ValueError) as err:
        row["error"] = f"load failed: {err}"
        return row
    name = name or entry.key
    if transform is None:
        bag = bagio.write_recording_bag(work / name, rec)
    else:
        bag = bagio.write_imu_bag(work / name, *transform(rec))
    out = out_root / name
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    res = replay.replay_bag(bag, out, cfg, keep_arrays=True)
    s, arrays = res.summary, res.arrays
    closure = s["loop_closure_m"]
    end = arrays["position"][-1]
    row.update({
        "samples": s["samples"], "duration_s": s["duration_s"], "rate_hz": s["rate_hz"],
        "strides": s["strides"], "distance_m": s["distance_m"],
        "closure_h_m": closure["horizontal"], "closure_3d_m": closure["3d"],
        "closure_h_pct": closure["horizontal_percent_of_distance"],
        "closure_3d_pct": closure["3d_percent_of_distance"],
        "net_vertical_m": -float(end[2]),
        "ratio_par": s["final_sigma_ratio_filter_to_analytic"]["par"],
        "ratio_perp": s["final_sigma_ratio_filter_to_analytic"]["perp"],
        "sigma_par_m": s["final_sigma_m"]["filter"]["par"],
        "sigma_perp_m": s["final_sigma_m"]["filter"]["perp"],
        "sigma_par_analytic_m": s["final_sigma_m"]["analytic"]["par"],
        "sigma_perp_analytic_m": s["final_sigma_m"]["analytic"]["perp"],
        "stride_period_s": s["gait"]["stride_period_s"], "stance_s": s["gait"]["stance_s"],
        "samples_per_s": s["samples_per_s"], "clipped": sum(s["clipped"].values()),
    })
    if entry.truth == "closed_loop":
        err = np.array([[end[1], end[0]]])  # ENU horizontal; the true end is the start
        p = arrays["position_covariance"][-1]
        cov = np.array([[[p[1, 1], p[1, 0]], [p[0, 1], p[0, 0]]]])
        d = mahalanobis(err, cov)
        row.update({"truth_points": 1, "truth_inside": int(d[0] <= D_MAX),
                    "truth_inside_start": int(d[0] <= D_MAX),
                    "containment": float(d[0] <= D_MAX),
                    "end_mahalanobis": float(d[0]), "truth_inside_cfit": int(d[0] <= D_MAX),
                    "containment_cfit": float(d[0] <= D_MAX), "median_d_cfit": float(d[0])})
    elif entry.truth in ("mocap", "umn_mocap"):
        _mocap(entry, data_root, arrays, row, out)
    elif entry.truth in ("gcp", "gcp_wcf"):
        _gcp(entry, data_root, arrays, row, out)
    return row


def _mocap(entry, data_root, arrays, row, out):
    """Metrics of a mocap / UMN walk into ``row``; ``out`` None: no truth_fit.png."""
    load = datasets.load_umn_mocap if entry.truth == "umn_mocap" else datasets.load_gaitmap_mocap
    truth = load(entry.truth_path(data_root), entry.kwargs["foot"])
    seen = np.isfinite(truth.position_m).all(axis=1)
    est, cov, aligned = _at_times(arrays, truth.t_s)
    ok = seen & aligned
    est, cov, ref, times = est[ok], cov[ok], truth.position_m[ok, :2], truth.t_s[ok]
    err, d, fit = fit_errors(est, ref, cov)
    row.update({"truth_points": int(ok.sum()), "truth_inside": int(np.sum(d <= D_MAX)),
                "rmse_m": _rms(err),
                "max_err_m": float(err.max()), "end_err_m": float(err[-1]),
                "containment": float(np.mean(d <= D_MAX)), "median_d": float(np.median(d))})
    _consistency(row, est, ref, cov)
    # Start fit: translation at the first point, rotation from the first seconds of walking.
    moving = arrays["t_s"][np.argmax(arrays["aligned"] & ~arrays["stance"])]
    early = times <= moving + START_FIT_WALK_S
    r, _ = rigid_fit_2d(est[early] - est[0], ref[early] - ref[0], pin_origin=True)
    e2 = (est - est[0]) @ r.T + ref[0] - ref
    d2 = mahalanobis(e2, r @ cov @ r.T)
    e2n = np.hypot(e2[:, 0], e2[:, 1])
    row.update({"rmse_start_fit_m": _rms(e2n), "max_err_start_fit_m": float(e2n.max()),
                "containment_start_fit": float(np.mean(d2 <= D_MAX)),
                "truth_inside_start": int(np.sum(d2 <= D_MAX))})
    if out is not None:
        _plot_fit(out / "truth_fit.png", entry.key, est, ref, fit, f"reference ({truth.marker})",
                  cov)


def _gcp(entry, data_root, arrays, row, out):
    """Metrics of a footprint (GCP) walk into ``row``; ``out`` None: no truth_fit.png."""
    if entry.truth == "gcp_wcf":
        gcp = datasets.load_koroglu_running_gcp(entry.truth_path(data_root))
    else:
        gcp = datasets.load_koroglu_gcp(entry.truth_path(data_root))
    if gcp.frame not in ("gcp_mat", "gcp_wcf") or not np.isfinite(gcp.t_s).all():
        row["error"] = f"GCP without stride times ({gcp.frame})"
        return
    est, cov, aligned = _at_times(arrays, gcp.t_s)
    est, cov, ref = est[aligned], cov[aligned], gcp.xy_m[aligned]
    err, d, fit = fit_errors(est, ref, cov)
    err_ref, _, _ = fit_errors(est, ref, cov, reflect=True)
    t, stance = arrays["t_s"], arrays["stance"]
    lo = np.searchsorted(t, gcp.t_s[1:] - FOOTSTEP_WINDOW_S)
    hi = np.searchsorted(t, gcp.t_s[1:] + FOOTSTEP_WINDOW_S)
    seen = [bool(stance[a:b].any()) for a, b in zip(lo, hi, strict=True)]
    err_pin, d_pin, _ = fit_errors(est - est[0], ref - ref[0], cov, pin_origin=True)
    row.update({
        "truth_points": int(aligned.sum()), "truth_inside": int(np.sum(d <= D_MAX)),
        "gcp_points": int(gcp.xy_m.shape[0]),
        "rmse_m": _rms(err), "max_err_m": float(err.max()), "end_err_m": float(err[-1]),
        "containment": float(np.mean(d <= D_MAX)), "rmse_reflected_fit_m": _rms(err_ref),
        "rmse_start_fit_m": _rms(err_pin), "max_err_start_fit_m": float(err_pin.max()),
        "containment_start_fit": float(np.mean(d_pin <= D_MAX)),
        "truth_inside_start": int(np.sum(d_pin <= D_MAX)),
        "published_rmse_m": PUBLISHED_RMSE_M.get(entry.key), "median_d": float(np.median(d)),
        "footsteps_with_stance": float(np.mean(seen)),
        "stride_period_truth_s": float(np.median(np.diff(gcp.t_s[1:]))),
    })
    _consistency(row, est, ref, cov)
    if out is not None:
        _plot_fit(out / "truth_fit.png", entry.key, est, ref, fit, "surveyed footsteps (GCP)",
                  cov)


def _rms(err) -> float:
    return float(np.sqrt(np.mean(np.asarray(err) ** 2)))


def _plot_fit(path, key, est, ref, fit, label, cov):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    from zupt_ros.io.report import ellipse_axes

    r, t = fit
    fitted = est @ r.T + t
    cov_fit = r @ cov @ r.T
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(ref[:, 0], ref[:, 1], "k.", ms=3, label=label)
    ax.plot(fitted[:, 0], fitted[:, 1], "-", color="tab:blue", lw=1, label="ZUPT (rigid fit)")
    for k in np.linspace(0, len(ref) - 1, 15).astype(int):
        w, h, ang = ellipse_axes(cov_fit[k])
        ax.add_patch(Ellipse(tuple(fitted[k]), w, h, angle=ang, fill=False, color="tab:orange"))
    ax.plot([], [], "-", color="tab:orange", label="3-sigma (filter)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{key}: truth vs fitted track (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------


CSV_COLUMNS = (
    "key", "truth", "samples", "duration_s", "rate_hz", "strides", "distance_m", "closure_h_m",
    "closure_3d_m", "closure_h_pct", "closure_3d_pct", "net_vertical_m", "truth_points",
    "gcp_points", "rmse_m", "max_err_m", "end_err_m", "rmse_start_fit_m", "max_err_start_fit_m",
    "rmse_reflected_fit_m", "published_rmse_m", "containment", "containment_start_fit",
    "end_mahalanobis", "median_d", "containment_cfit", "median_d_cfit",
    "footsteps_with_stance", "stride_period_truth_s",
    "sigma_par_m", "sigma_perp_m", "sigma_par_analytic_m",
    "sigma_perp_analytic_m", "ratio_par", "ratio_perp", "stride_period_s", "stance_s",
    "clipped", "samples_per_s", "truth_inside", "truth_inside_start", "gait_class", "error",
)


def _f(x, fmt="{:.3f}"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return fmt.format(x)


def _pct(x):
    return _f(None if x is None else 100 * x, "{:.0f} %")


def write_tables(rows, out_root: Path, cfg: NavConfig, elapsed_s: float) -> str:
    with open(out_root / "results.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for row in rows:
            w.writerow(["" if row.get(c) is None else (f"{row[c]:.6g}" if isinstance(
                row.get(c), float) else row[c]) for c in CSV_COLUMNS])
    by = {r["key"]: r for r in rows}
    lines = ["# Accuracy on real walks — one default configuration", ""]
    flat = cfg.to_flat()
    lines += [
        "Configuration: `NavConfig()` (config/zupt.yaml defaults) for every file, no tuning: "
        f"{flat['filter.states']}-state filter, detector {flat['detector.type']} (threshold "
        f"{flat['detector.threshold'] or 'type default'}, window {flat['detector.window_s']} s), "
        f"ZUPT sigma {flat['zupt.sigma_mps']} m/s, ARW {flat['imu.gyro_arw_deg_rt_h']} "
        f"deg/sqrt(h), VRW {flat['imu.accel_vrw_mg_rt_hz']} mg/sqrt(Hz), zaru "
        f"{flat['zupt.zaru']}. Each recording goes CSV -> bag (bagio) -> `zupt_replay` "
        f"(zupt_ros.cli.replay.replay_bag). Run time {elapsed_s:.0f} s.", "",
        "Containment: a truth point is inside when its error after the fit has Mahalanobis "
        "distance d <= 3 under the filter's horizontal position covariance (rotated by the fit);"
        " for 2 dof this is the chi-square 2-dof test at p = 1 - exp(-4.5) = 0.9889 (the two "
        "readings coincide). Ratio = filter sigma / analytic sigma (eq. 11 along, eq. 12 across)"
        " at the end.", ""]

    lines += gait_class_lines(rows)
    lines += ["## Closed loops (true end = start)", "",
              "| walk | distance | strides | end-start horiz. | 3-D | horiz. % | 3-D % | target |"
              " end d (3-sigma) | ratio along / across | published |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in ("xio_short_walk", "xio_long_walk", "openshoe_figure8"):
        r = by.get(key)
        if not r or "closure_h_m" not in r:
            lines.append(f"| {key} | {r.get('error') if r else 'missing'} |")
            continue
        target = TARGETS.get(key)
        tgt = "—" if target is None else (f"< {target} m: " + (
            "**met**" if r["closure_h_m"] < target else "**NOT met**"))
        pub = PUBLISHED_CLOSURE_M.get(key)
        lines.append(
            f"| {key} | {_f(r['distance_m'], '{:.1f} m')} | {r['strides']} | "
            f"{_f(r['closure_h_m'])} m | {_f(r['closure_3d_m'])} m | "
            f"{_f(r['closure_h_pct'], '{:.2f}')} | {_f(r['closure_3d_pct'], '{:.2f}')} | {tgt} | "
            f"{_f(r['end_mahalanobis'], '{:.1f}')} ({'in' if r['containment'] else 'out'}) | "
            f"{_f(r['ratio_par'], '{:.2f}')} / "
            f"{_f(r['ratio_perp'], '{:.2f}')} | "
            f"{'x-io tracker ' + _f(pub) + ' m (3-D)' if pub else '—'} |")
    lines += ["", "## Motion capture (gaitmap heel marker, 2 x 20 m with a turn; UMN foot, "
              "60 Hz, 120 s with turns)", "",
              "| foot | mocap points | RMSE (whole-track fit) | max | end | inside 3-sigma | "
              "median d | RMSE (start fit) | max (start fit) | inside 3-sigma (start fit) | "
              "inside (consistency fit) | median d (consistency fit) | ratio along / across |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in ("gaitmap_walk_left", "gaitmap_walk_right", "umn_left", "umn_right"):
        r = by.get(key, {})
        if "rmse_m" not in r:
            lines.append(f"| {key} | {r.get('error', 'missing')} |")
            continue
        lines.append(
            f"| {key} | {r['truth_points']} | {_f(r['rmse_m'])} m | {_f(r['max_err_m'])} m | "
            f"{_f(r['end_err_m'])} m | {_pct(r['containment'])} | {_f(r['median_d'], '{:.1f}')} | "
            f"{_f(r['rmse_start_fit_m'])} m "
            f"| {_f(r['max_err_start_fit_m'])} m | {_pct(r['containment_start_fit'])} | "
            f"{_pct(r['containment_cfit'])} | {_f(r['median_d_cfit'], '{:.1f}')} | "
            f"{_f(r['ratio_par'], '{:.2f}')} / {_f(r['ratio_perp'], '{:.2f}')} |")
    lines += ["", "## Koroglu hallway walks (surveyed footsteps, `.mat` GCP_meters)", "",
              "| walk | footsteps | stride period | footsteps with a stance | strides detected | "
              "distance | RMSE (rigid fit) | max | published | RMSE (reflected fit) | RMSE (start "
              "pinned) | inside 3-sigma | inside (start pinned) | median d | inside "
              "(consistency fit) | median d (consistency fit) | ratio along / across |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    kor = [by[k] for k in sorted(by) if k.startswith("koroglu_") and "running" not in k]
    for r in kor:
        if "rmse_m" not in r:
            lines.append(f"| {r['key']} | {r.get('error', 'missing')} |")
            continue
        lines.append(
            f"| {r['key']} | {r['gcp_points']} | {_f(r['stride_period_truth_s'], '{:.2f} s')} | "
            f"{_pct(r['footsteps_with_stance'])} | {r['strides']} | "
            f"{_f(r['distance_m'], '{:.1f} m')} | {_f(r['rmse_m'])} m | {_f(r['max_err_m'])} m | "
            f"{_f(r['published_rmse_m'], '{:.2f} m')} | {_f(r['rmse_reflected_fit_m'])} m | "
            f"{_f(r['rmse_start_fit_m'])} m | {_pct(r['containment'])} | "
            f"{_pct(r['containment_start_fit'])} | {_f(r['median_d'], '{:.1f}')} | "
            f"{_pct(r['containment_cfit'])} | {_f(r['median_d_cfit'], '{:.1f}')} | "
            f"{_f(r['ratio_par'], '{:.2f}')} / {_f(r['ratio_perp'], '{:.2f}')} |")
    rmse_all = [r["rmse_m"] for r in kor if "rmse_m" in r]
    rmse_pub = [by[k]["rmse_m"] for k in PUBLISHED_RMSE_M if "rmse_m" in by.get(k, {})]
    mean_all = float(np.mean(rmse_all)) if rmse_all else math.nan
    mean_pub = float(np.mean(rmse_pub)) if rmse_pub else math.nan
    lines += ["", f"Mean RMSE, walks 31-36: {_f(mean_all)} m (target < {KOROGLU_MEAN_TARGET_M} m:"
              f" {'met' if mean_all < KOROGLU_MEAN_TARGET_M else 'NOT met'}); walks with a "
              f"published value (31, 32, 33, 36): {_f(mean_pub)} m vs the author's "
              f"{np.mean(list(PUBLISHED_RMSE_M.values())):.3f} m "
              f"({'met' if mean_pub < KOROGLU_MEAN_TARGET_M else 'NOT met'} against the target)."]
    lines += ["", "## Without ground truth (gaitmap stairs)", "",
              "| recording | distance | strides | net horizontal | net vertical | "
              "ratio along / across |", "|---|---|---|---|---|---|"]
    for key in sorted(k for k in by if "stair" in k):
        r = by[key]
        if "closure_h_m" not in r:
            lines.append(f"| {key} | {r.get('error', 'missing')} |")
            continue
        lines.append(f"| {key} | {_f(r['distance_m'], '{:.1f} m')} | {r['strides']} | "
                     f"{_f(r['closure_h_m'])} m | {_f(r['net_vertical_m'], '{:+.2f}')} m | "
                     f"{_f(r['ratio_par'], '{:.2f}')} / {_f(r['ratio_perp'], '{:.2f}')} |")
    truth_rows = [r for r in rows if r.get("containment") is not None]
    n_in = sum(1 for r in truth_rows if r["containment"] >= CONTAINMENT_TARGET)
    lines += ["", "## Targets", "",
              "- x-io short walk horizontal closure < 0.06 m: "
              + _target_text(by, "xio_short_walk"),
              "- x-io long walk horizontal closure < 0.25 m: " + _target_text(by, "xio_long_walk"),
              f"- Koroglu mean RMSE < 0.5 m: {_f(mean_all)} m over 31-36, {_f(mean_pub)} m over "
              "31, 32, 33, 36",
              f"- 3-sigma containment >= 90 % wherever ground truth exists: {n_in} of "
              f"{len(truth_rows)} walks (" + ", ".join(
                  f"{r['key']} {_pct(r['containment'])}" for r in truth_rows) + ")", ""]
    lines += _notes(by, kor)
    text = "\n".join(lines) + "\n"
    (out_root / "results.md").write_text(text)
    return text


def gait_class(key: str) -> str | None:
    """'walk', 'fast walk' or 'run' of a recording with truth (None: no truth, stairs)."""
    if key.startswith("koroglu_running_"):
        return "run"
    if key in ("koroglu_34", "koroglu_35"):
        return "fast walk"
    if "stair" in key:
        return None
    return "walk"


def _rmse_target_text(by, key):
    r = by.get(key, {})
    value = r.get("rmse_m", r.get("closure_h_m")) if key in TARGET_MAX_M else None
    if value is None:
        return f"{key}: not run"
    # "no worse than" at the precision the limit is stated with (0.32 m: 2 decimals)
    decimals = len(repr(TARGET_MAX_M[key]).partition(".")[2])
    ok = round(value, decimals) <= TARGET_MAX_M[key]
    return (f"{key} {value:.3f} m (<= {TARGET_MAX_M[key]} m: {'met' if ok else 'NOT met'})")


def gait_class_lines(rows) -> list[str]:
    """The table by gait class (RMSE at truth points, worst, pooled 3-sigma containment) and
    every numerical target of issue 10 next to its value."""
    by = {r["key"]: r for r in rows}
    out = ["## By gait class", "",
           "RMSE: per recording at its truth points after the whole-track rigid 2-D fit (loops: "
           "horizontal end - start). Containment: all truth points of the class pooled (loops: "
           "the end point).", "",
           "Consistency fit: the same after the rigid fit most consistent with the covariance "
           "(module docstring); per recording: the mean of the recordings' containments. Start "
           "fit: the same with the track's start pinned to the truth's and only its initial "
           "heading fitted, the frame the covariance is stated in (as in the tables below: "
           "mocap from the first 8 s of walking, foot-prints from the whole track; loops: the "
           "end point).", "",
           "| class | recordings | mean RMSE | worst | containment | containment (consistency "
           "fit) | per recording (consistency fit) | containment (start fit) | targets "
           "(issue 10) |",
           "|---|---|---|---|---|---|---|---|---|"]
    targets = {"walk": "containment >= 90 %", "fast walk": "Koroglu 31-36 mean <= 0.5 m",
               "run": "mean <= 2.0 m, worst <= 5.0 m, containment >= 80 %"}
    for cls in ("walk", "fast walk", "run"):
        rs = [r for r in rows if r.get("gait_class") == cls and r.get("truth_points")]
        pairs = [(r.get("rmse_m", r.get("closure_h_m")), r["key"]) for r in rs]
        pairs = [(e, k) for e, k in pairs if e is not None and math.isfinite(e)]
        errs = [e for e, _ in pairs]
        n_pts = sum(r["truth_points"] for r in rs)
        n_in = sum(r.get("truth_inside", 0) for r in rs)
        n_in_c = sum(r.get("truth_inside_cfit", 0) for r in rs)
        n_in_s = sum(r.get("truth_inside_start", 0) for r in rs)
        per = [r["containment_cfit"] for r in rs if r.get("containment_cfit") is not None]
        worst = max(pairs, default=(math.nan, ""))
        out.append(f"| {cls} | {len(rs)} | {_f(float(np.mean(errs)) if errs else math.nan)} m | "
                   f"{_f(worst[0])} m ({worst[1]}) | "
                   f"{_pct(n_in / n_pts if n_pts else None)} of {n_pts} | "
                   f"{_pct(n_in_c / n_pts if n_pts else None)} | "
                   f"{_pct(float(np.mean(per)) if per else None)} | "
                   f"{_pct(n_in_s / n_pts if n_pts else None)} | {targets[cls]} |")
    kor = [by[f"koroglu_{n}"]["rmse_m"] for n in range(31, 37)
           if "rmse_m" in by.get(f"koroglu_{n}", {})]
    run = [r["rmse_m"] for r in rows if r.get("gait_class") == "run" and "rmse_m" in r]
    out += ["", "Per target:", ""]
    if run:
        out.append(f"- koroglu-running: mean {np.mean(run):.3f} m (<= 2.0: "
                   f"{'met' if np.mean(run) <= 2.0 else 'NOT met'}), worst {max(run):.3f} m "
                   f"(<= 5.0: {'met' if max(run) <= 5.0 else 'NOT met'})")
    if kor:
        out.append(f"- Koroglu 31-36 mean {np.mean(kor):.3f} m over {len(kor)} walks (<= 0.5: "
                   f"{'met' if np.mean(kor) <= 0.5 and len(kor) == 6 else 'NOT met'})")
    out += [f"- {_rmse_target_text(by, k)}" for k in TARGET_MAX_M]
    return [*out, ""]


def _notes(by, kor) -> list[str]:
    """Why targets are met or not, with this run's numbers."""
    out = ["## Notes", ""]
    missed = [r for r in kor if r.get("footsteps_with_stance", 1.0) < 0.5]
    good = [r for r in kor if r.get("footsteps_with_stance", 0.0) >= 0.5]
    if missed:
        out.append(
            "- Koroglu " + ", ".join(r["key"][-2:] for r in missed) + ": only " + ", ".join(
                _pct(r["footsteps_with_stance"]) for r in missed)
            + " of the surveyed footsteps have a detected stance within 0.2 s (the others: "
            + ", ".join(_pct(r["footsteps_with_stance"]) for r in good) + "). These walks are "
            "faster (median stride period " + ", ".join(
                _f(r["stride_period_truth_s"], "{:.2f} s") for r in missed) + " vs "
            + ", ".join(_f(r["stride_period_truth_s"], "{:.2f} s") for r in good)
            + "): the foot barely stops and the SHOE statistic stays above the default "
            "threshold, so the INS runs free between the few stances it finds and the error "
            "grows to tens of metres. A lower or adaptive threshold for these files would be "
            "per-file tuning, which this evaluation excludes. They dominate the 31-36 mean.")
    out.append(
        "- Frames: the `.mat` GCP_meters and the ENU track differ by a proper rotation (the "
        "reflected fit is several times worse on every usable walk); the stride CSV copy of "
        "the footsteps is the mirrored one and is not used.")
    out.append(
        "- Containment: the covariance models the IMU noise (ARW, VRW, bias random walks), "
        "correlated ZUPTs of sigma w, the stance velocity common to each stance (position "
        "noise per stride) and heading kicks in turns; it leaves out the reference's own "
        "errors (the mocap marker and the footprints are not the IMU; the consistency fit "
        f"allows {REFERENCE_SIGMA_M} m for them) and gyro clipping beyond its model (runs). "
        "Loops constrain only the end point; the OpenShoe figure-eight ends "
        + _f(by.get("openshoe_figure8", {}).get("end_mahalanobis"), "{:.1f}")
        + " sigma out. UMN: `positionGt.csv` is north-east-down, read east-north-up "
        "(`datasets.load_umn_mocap`); compared as read, the tracks were mirror images.")
    out.append(
        "- Fits: 'whole-track' is the best rigid 2-D fit (rotation + translation) over all truth"
        " points, optimistic for the RMSE but unfair to a covariance that starts at zero (the "
        "fit moves the start off by up to the RMSE); 'start fit' / 'start pinned' only removes "
        "the unknown initial heading (and position), so its errors show the drift the filter "
        "has to cover; 'consistency fit' is the rigid transform most consistent with the "
        "covariance (the fairest containment test; module docstring).")
    out.append(
        "- Ratio filter / analytic sigma: eqs. (11)-(12) assume a straight walk, every stance "
        "informative and a perfectly known initial heading; the real walks turn and their "
        "online gait estimate changes, so ratios far from 1 are expected.")
    return [*out, ""]


def _target_text(by, key):
    r = by.get(key, {})
    if "closure_h_m" not in r:
        return "not run"
    ok = r["closure_h_m"] < TARGETS[key]
    return f"{r['closure_h_m']:.3f} m, {'met' if ok else 'NOT met'}"


def parse_overrides(items) -> dict:
    """``--set`` items ``section.key=value`` -> {key: value} (YAML values; "1e5", a string to
    YAML 1.1, as a float)."""
    overrides = {}
    for item in items:
        key, _, text = item.partition("=")
        value = yaml.safe_load(text)
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                pass
        overrides[key] = value
    return overrides


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", "--data-root", dest="data_root", type=Path, default=DEFAULT_DATA,
                    help="folder holding the recordings of datasets.DATASETS")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a configuration key for a what-if run, e.g. "
                         "--set detector.type=adaptive (the reported targets use the defaults)")
    ap.add_argument("--only", default="", help="comma list of dataset keys to run")
    args = ap.parse_args(argv)
    if not args.data_root.is_dir():
        print(f"accuracy_real_walks: recordings not found at {args.data_root} "
              "(give --data DIR: the folder holding xio-gait-tracking/, gaitmap/, ...)",
              file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        cfg = NavConfig().replace(**parse_overrides(args.set))
    except ConfigError as err:
        print(f"accuracy_real_walks: {err}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory(prefix="accuracy_bags_") as work:
        only = set(filter(None, args.only.split(",")))
        for entry in datasets.DATASETS:
            if only and entry.key not in only:
                continue
            rows.append(evaluate(entry, args.data_root, args.out, Path(work), cfg))
            r = rows[-1]
            print(f"{entry.key}: " + (r["error"] if "error" in r else
                                      f"{r['distance_m']:.1f} m, closure {r['closure_h_m']:.3f} m"
                                      + (f", RMSE {r['rmse_m']:.3f} m" if "rmse_m" in r else "")
                                      + (f", inside {100 * r['containment']:.0f} %"
                                         if r.get("containment") is not None else "")),
                  flush=True)
    text = write_tables(rows, args.out, cfg, time.perf_counter() - t0)
    print()
    print(text)
    print(f"written: {args.out / 'results.md'}, {args.out / 'results.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
