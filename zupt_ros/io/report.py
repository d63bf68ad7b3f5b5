"""``report.png`` of a replay: plan view with 3-sigma ellipses, position sigma, height, stance.

Top left: the track in the ENU world frame (x east, y north, m) with the filter's 3-sigma
horizontal position ellipses at evenly spaced times (magnified by a stated factor when they
would be too small to see). Top right: sigma along (par) and across (perp) the walking direction
versus time: the filter's, eqs. (11)/(12) of Wang et al. 2018 from the online gait, and the
exact covariance predictor of `zupt_ros.core.analytic` for a straight walk with the same gait
when available. Bottom left: height (ENU z, m) with its 3-sigma band versus time. Bottom right:
the stance timeline (detected stance intervals, `stance_intervals`) versus time.

matplotlib (Agg backend) is imported only when a report is written. `ReportProcess` draws it
in a child Python process started early, so that importing matplotlib overlaps other work
(replay's filter); it falls back to drawing in this process.
"""

from __future__ import annotations

import math
import pickle
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np

#: Mahalanobis radius of the drawn ellipses (for 2 dof, P(d <= 3) = 1 - exp(-4.5) = 0.9889).
ELLIPSE_SIGMA = 3.0


def ellipse_axes(cov_2x2: np.ndarray, n_sigma: float = ELLIPSE_SIGMA):
    """(width_m, height_m, angle_deg) of the n-sigma ellipse of a 2x2 covariance (x, y)."""
    vals, vecs = np.linalg.eigh(0.5 * (cov_2x2 + cov_2x2.T))
    vals = np.maximum(vals, 0.0)
    angle = math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
    return 2 * n_sigma * math.sqrt(vals[1]), 2 * n_sigma * math.sqrt(vals[0]), angle


def stance_intervals(t_s, stance) -> list:
    """[(start_s, duration_s), ...] of the stance runs of a sampled flag: a run lasts from its
    first stance sample to the next non-stance sample (or its own last sample at the end)."""
    t = np.asarray(t_s, dtype=float)
    st = np.asarray(stance, dtype=bool)
    if t.size == 0:
        return []
    edges = np.diff(np.concatenate([[0], st.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    out = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        stop = t[b] if b < t.size else t[-1]
        out.append((float(t[a]), float(stop - t[a])))
    return out


def write_report(path, data: dict, title: str = "", n_ellipses: int = 12) -> Path:
    """Draw the report from decimated replay samples.

    ``data``: t_s (K,), aligned (K,), position_enu (K, 3) m, covariance_en (K, 2, 2) m^2 (ENU
    horizontal), sigmas (K, 4) m (filter par, perp, analytic par, perp); optional
    ``sigma_up_m`` (K,) (height sigma), ``stance_t_s`` / ``stance`` (M,) (the stance flag at
    least at each of its changes) and ``exact`` = (t_s, sigma_par_m, sigma_perp_m).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    path = Path(path)
    t = np.asarray(data["t_s"], dtype=float)
    aligned = np.asarray(data["aligned"], dtype=bool)
    pos = np.asarray(data["position_enu"], dtype=float)
    cov = np.asarray(data["covariance_en"], dtype=float)
    sig = np.asarray(data["sigmas"], dtype=float)
    fig, axs = plt.subplots(2, 2, figsize=(13, 9),
                            gridspec_kw={"width_ratios": [1.1, 1], "height_ratios": [1.6, 1]})
    (ax_map, ax_sig), (ax_up, ax_st) = axs
    t0 = t[aligned][0] if aligned.any() else (t[0] if t.size else 0.0)
    _height_and_stance(ax_up, ax_st, data, t, aligned, pos, t0)
    if aligned.any():
        idx = np.flatnonzero(aligned)
        ax_map.plot(pos[idx, 0], pos[idx, 1], "-", color="tab:blue", lw=1.0, label="track")
        ax_map.plot(pos[idx[0], 0], pos[idx[0], 1], "o", color="tab:green", label="start")
        ax_map.plot(pos[idx[-1], 0], pos[idx[-1], 1], "s", color="tab:red", label="end")
        # Evenly spaced along the walked path (not in time: walks start and end standing).
        step = np.hypot(np.diff(pos[idx, 0]), np.diff(pos[idx, 1]))
        along = np.concatenate([[0.0], np.cumsum(step)])
        marks = np.linspace(0.0, along[-1], n_ellipses + 1)[1:]
        picks = idx[np.unique(np.minimum(np.searchsorted(along, marks), idx.size - 1))]
        axes = [ellipse_axes(cov[k]) for k in picks]
        extent = max(float(np.ptp(pos[idx, 0])), float(np.ptp(pos[idx, 1])), 1e-3)
        largest = max((a[0] for a in axes), default=0.0)
        scale = 1.0
        if 0 < largest < 0.04 * extent:  # magnify to ~4 % of the track extent, stated
            scale = 10 ** math.floor(math.log10(0.04 * extent / largest))
        for k, (w, h, ang) in zip(picks, axes, strict=True):
            ax_map.add_patch(Ellipse((pos[k, 0], pos[k, 1]), w * scale, h * scale, angle=ang,
                                     fill=False, color="tab:orange", lw=1.0))
        label = "3-sigma ellipses" + (f" (x{scale:g})" if scale != 1 else "")
        ax_map.plot([], [], "-", color="tab:orange", label=label)
        tn = t - t0
        ok = aligned
        ax_sig.plot(tn[ok], sig[ok, 0], "-", color="tab:blue", label="filter, along")
        ax_sig.plot(tn[ok], sig[ok, 1], "-", color="tab:red", label="filter, across")
        ax_sig.plot(tn[ok], sig[ok, 2], "--", color="tab:blue", label="eq. (11), along")
        ax_sig.plot(tn[ok], sig[ok, 3], "--", color="tab:red", label="eq. (12), across")
        exact = data.get("exact")
        if exact is not None:
            te = np.asarray(exact[0], float) - t0
            ax_sig.plot(te, exact[1], ":", color="tab:blue", lw=2,
                        label="exact predictor (straight walk, same gait), along")
            ax_sig.plot(te, exact[2], ":", color="tab:red", lw=2,
                        label="exact predictor (straight walk, same gait), across")
        else:
            ax_sig.plot([], [], " ", label="(exact predictor: not available)")
    else:
        ax_map.text(0.5, 0.5, "never aligned (no rest found)", ha="center",
                    transform=ax_map.transAxes)
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.set_xlabel("x east (m)")
    ax_map.set_ylabel("y north (m)")
    ax_map.set_title("plan view (ENU)")
    ax_map.grid(True, alpha=0.3)
    ax_map.legend(loc="best", fontsize=8)
    ax_sig.set_xlabel("time since alignment (s)")
    ax_sig.set_ylabel("position sigma (m)")
    ax_sig.set_title("sigma along / across the walking direction")
    ax_sig.grid(True, alpha=0.3)
    ax_sig.legend(loc="upper left", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _height_and_stance(ax_up, ax_st, data, t, aligned, pos, t0) -> None:
    """The bottom row: height with its 3-sigma band, and the stance timeline."""
    tn = t - t0
    if aligned.any():
        ax_up.plot(tn[aligned], pos[aligned, 2], "-", color="tab:green", lw=1.0,
                   label="height (ENU z)")
        sig_up = data.get("sigma_up_m")
        if sig_up is not None:
            s_up = np.asarray(sig_up, dtype=float)[aligned]
            z = pos[aligned, 2]
            ax_up.fill_between(tn[aligned], z - ELLIPSE_SIGMA * s_up, z + ELLIPSE_SIGMA * s_up,
                               color="tab:green", alpha=0.2, lw=0, label="3-sigma band")
        ax_up.legend(loc="upper left", fontsize=8)
    ax_up.set_xlabel("time since alignment (s)")
    ax_up.set_ylabel("height (m)")
    ax_up.set_title("height")
    ax_up.grid(True, alpha=0.3)
    st_t = data.get("stance_t_s")
    if st_t is not None and len(st_t):
        spans = [(a - t0, d) for a, d in stance_intervals(st_t, data["stance"])]
        ax_st.broken_barh(spans, (0.1, 0.8), color="tab:purple")
        ax_st.set_title(f"stance timeline ({len(spans)} stance intervals)")
    else:
        ax_st.set_title("stance timeline (not recorded)")
    ax_st.set_ylim(0, 1)
    ax_st.set_yticks([0.5], ["stance"])
    ax_st.set_xlabel("time since alignment (s)")
    ax_st.grid(True, axis="x", alpha=0.3)


def _import_matplotlib() -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot  # noqa: F401
    from matplotlib.patches import Ellipse  # noqa: F401


def _serve() -> None:
    """The child of `ReportProcess` (this file run by ``python -c``): import matplotlib, read
    one pickled job (path, data, title) from stdin (nothing: no report), draw it, and write to
    stdout the pickled answer: (None or the error, the warnings raised while drawing)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    # (the child is in its own session too; its parent ending closes stdin: it ends)
    answer_to, sys.stdout = sys.stdout.buffer, sys.stderr  # stdout carries the answer only
    _import_matplotlib()
    raw = sys.stdin.buffer.read()
    if not raw:
        return
    with warnings.catch_warnings(record=True) as caught:
        try:
            write_report(*pickle.loads(raw))
            error = None
        except Exception as err:  # the parent raises it
            error = err
    notes = [(str(w.message), w.category) for w in caught]
    try:
        answer = pickle.dumps((error, notes))
    except Exception as err:  # an error that does not pickle: its text
        answer = pickle.dumps((RuntimeError(f"{type(error).__name__}: {error} ({err})"), notes))
    answer_to.write(answer)
    answer_to.flush()


class ReportProcess:
    """`write_report` in a child Python process that imports matplotlib as soon as it starts
    (a fresh interpreter running this file alone: nothing of the caller's script is re-run);
    `draw` sends it the data and waits. If the child cannot be started or does not answer,
    `draw` draws in this process: the same report either way. Errors of `write_report` (e.g.
    OSError, an unwritable path) are raised by `draw`, its warnings re-issued."""

    def __init__(self):
        # this file run alone (numpy and matplotlib only): not the zupt_ros package's imports
        code = ("import importlib.util as u, sys\n"
                f"spec = u.spec_from_file_location('_zupt_report_child', {__file__!r})\n"
                "module = sys.modules[spec.name] = u.module_from_spec(spec)\n"
                "spec.loader.exec_module(module)\n"
                "module._serve()\n")
        self.drawn_in_child = False  # whether `draw` was answered by the child
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                start_new_session=True)  # a terminal's Ctrl-C is the parent's alone
        except OSError:
            self._proc = None

    def draw(self, path, data: dict, title: str = "") -> Path:
        """Draw ``data`` into ``path`` (as `write_report`) and wait until it is written."""
        proc, self._proc = self._proc, None
        answer = None
        if proc is not None:
            try:
                out, _ = proc.communicate(pickle.dumps((Path(path), data, title)))
                answer = pickle.loads(out) if proc.returncode == 0 and out else None
            except (OSError, pickle.UnpicklingError, EOFError, ValueError):
                answer = None
            except BaseException:  # e.g. Ctrl-C: the child is not waited for
                _stop(proc, kill=True)
                raise
            _stop(proc)
        if answer is None:  # no child, or it died: draw here
            return write_report(path, data, title=title)
        error, notes = answer
        self.drawn_in_child = True
        for message, category in notes:
            warnings.warn(message, category, stacklevel=2)
        if error is not None:
            raise error
        return Path(path)

    def close(self) -> None:
        """End the child if it has not drawn (idempotent; it has written nothing)."""
        proc, self._proc = self._proc, None
        if proc is not None:
            _stop(proc, kill=True)


def _stop(proc, kill: bool = False) -> None:
    if kill and proc.poll() is None:
        proc.kill()
    for pipe in (proc.stdin, proc.stdout):
        if pipe is not None and not pipe.closed:
            try:
                pipe.close()
            except OSError:
                pass
    try:
        proc.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
