"""Clipped gyro peaks reconstructed, causally, with a bounded latency.

A gyro axis that saturates (flagged by `input_gate`: the range or the learnt ceiling) hides a
smooth peak under a flat top; integrating the flat top loses part of the swing's rotation on
every running stride. `PeakRepair` holds the samples from the first clipped one until the clip
has ended on every axis and `NEIGHBOURS` unclipped samples have followed it, then releases them
with each clipped axis rebuilt from a parabola g(t) = a + b tau + c tau^2 fitted (least squares)
to the `NEIGHBOURS` unclipped samples either side of that axis's clip (tau = t - the clip's mid
time). A rebuilt sample is never below its reading (the true rate was at least that) and at
most ``excess_cap_rad_s`` above it. Unclipped samples inside the hold are released as read.

Uncertainty: a rebuilt clip of duration T (s, the sum of its samples' steps) carries rotation
noise of variance (S T)^2 about the clipped body axis on its last sample, S =
``fit_rate_sigma_rad_s``: the rebuilt rate is off by S on average over the clip (one bounded
angle per clip, not a rate variance integrated per sample). S comes from real peaks clipped
artificially (`bench/clip_repair_calibration.py`): the parabola's excess-rotation error grows
with T (RMS 0.24 deg for clips up to 12 ms, 1.6 deg at 25-50 ms, 5.6 deg at 100-150 ms), not
with the rebuilt excess A (|error| / A has RMS 1.26 and is unbounded where A ~ 0).
A clip held longer than ``max_hold_s`` (or one without neighbours on a side) is released as
read, with the noise of an unknown excess uniform in [0, W] over its duration T: variance
(W T)^2 / 3, the angle capped at `MAX_UNKNOWN_ANGLE_RAD` (a first-order update is meaningless
beyond it).

Touchdown fit (``touchdown_max_s`` > 0 and a ``solver``, which `Navigator` provides): a swing's
rebuilt samples are held further, until the next stance has lasted ``stance_window_s`` (or
ended), at most ``touchdown_max_s`` after the hold began. The foot is still at a footfall (the
ZUPT's premise), so the velocity the strapdown reaches over the stance's first samples measures
the rotation the clips hid: each clip's excess rotation A (rad, one per clipped axis and run) is
fitted, Gauss-Newton with a backtracking line search, to make those velocities smallest, within
the physical bounds 0 <= A <= W T, starting from the parabola's. The excess keeps the
parabola's profile over the clip (its timing), scaled to A and capped at W per sample (even,
A / T, where the parabola adds nothing). Why fit the amount: the parabola's flanks are read
below the true rate on a real sensor (the flat top is rounded by its output filter), so it
under-states the peak; on the Koroglu runs the fitted excess is a median 1.4-6x the parabola's,
and the run RMSE goes 4.0 -> 2.4 m. On simulated clips whose gate flags them from the first
(the range given) the fitted excess is within 0.01-0.02 deg of the truth per clip, the
parabola's 0.14-4.85 deg off (`bench/sim_touchdown_fit.py`); where the range is learnt, the
first clipped stride goes unflagged and its touchdown is impossible (the filter then holds
its biases, `ekf._bias_held_update`; before, they took the lost rotation and every later fit
absorbed that state error, 0.2-3.4 deg off): the first fit is up to 20 deg off, the later
ones 0.01-0.14 deg (the ceiling learnt from one flat top, `input_gate.CEILING_TOPS`). The
rotation noise in the filter's attitude block stays the rebuild's (S T)^2 (more there lets
the touchdown innovations turn the heading). The fit's own uncertainty (`_fitted_covariance`:
the least-squares posterior of A from the Jacobian of the stance window's mean velocity, its
error ``filter.clip_fit_velocity_sigma_mps`` plus the fit's residual, within the uniform prior
on [0, W T]) is booked as consider terms (`ekf.ZuptEkf.add_body_rotation_noise`): its heading
part as a heading kick, and the position error it leaves at the footfall (through d p / d A)
with the unexplained touchdowns' errors. On the Koroglu runs most fitted excesses stay near
their prior (`bench/clip_fit_noise.py`). Without a solver, or where it returns None (not
aligned, a gap) or non-finite velocities on any of the fit's calls, or no stance comes within
``touchdown_max_s``, the parabola's rebuild is released as it is (counted unfitted).

Latency: a released sample comes out late by the hold (at most ``max_hold_s`` plus
`NEIGHBOURS` samples; with the touchdown fit, until the fit, at most ``touchdown_max_s`` plus
``stance_window_s``). `Navigator` runs every path (push, feed, run, hence node and replay)
through one `PeakRepair`, so batch and streaming navigate the same samples.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

#: Unclipped samples fitted on each side of a clip: 3 give the parabola's 3 parameters twice
#: over (noise averaging) while staying on the peak's flanks (15 ms at 200 Hz).
NEIGHBOURS = 3
#: Largest angle noise (1 sigma) of a clip that is not reconstructed: 10 degrees.
MAX_UNKNOWN_ANGLE_RAD = math.radians(10.0)
#: Gauss-Newton iterations of the touchdown fit, and halvings of each step's line search.
TOUCHDOWN_ITERATIONS = 6
TOUCHDOWN_HALVINGS = 6
#: Step (rad) of the fit's numerical Jacobian: the velocities are near linear in A over it.
TOUCHDOWN_DIFF_RAD = 0.01


def fit_parabola(tau_s, values):
    """Least-squares (a, b, c) of a + b tau + c tau^2 through the points (None if fewer than
    3 points or a degenerate spread)."""
    n = len(tau_s)
    if n < 3:
        return None
    s1 = s2 = s3 = s4 = y0 = y1 = y2 = 0.0
    for x, y in zip(tau_s, values, strict=True):
        x2 = x * x
        s1 += x
        s2 += x2
        s3 += x2 * x
        s4 += x2 * x2
        y0 += y
        y1 += x * y
        y2 += x2 * y
    # normal equations [[n s1 s2] [s1 s2 s3] [s2 s3 s4]] (a b c) = (y0 y1 y2), Cramer's rule
    det = n * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
    if abs(det) < 1e-300 or not math.isfinite(det):
        return None
    da = y0 * (s2 * s4 - s3 * s3) - s1 * (y1 * s4 - s3 * y2) + s2 * (y1 * s3 - s2 * y2)
    db = n * (y1 * s4 - y2 * s3) - y0 * (s1 * s4 - s3 * s2) + s2 * (s1 * y2 - y1 * s2)
    dc = n * (s2 * y2 - s3 * y1) - s1 * (s1 * y2 - s3 * y0) + y0 * (s1 * s3 - s2 * s2)
    return da / det, db / det, dc / det


class PeakRepair:
    """The hold-and-rebuild stage between the input gate and the filter (module docstring).

    `add` takes one accepted sample (t s, gyro rad/s, accel m/s^2, the stance decision, the
    stance velocity or None, the gate's gyro clip flags or None) and returns the samples ready
    to navigate, in order, each as (t, gyro, accel, stance, stance velocity, rotation noise):
    the rotation noise is None or six variances (rad^2): the first three about the three body
    axes (the clip's model above), the last three the mean square (W T)^2 / 3 of each axis's
    excess rotation had it not been rebuilt (the excess unknown, uniform in [0, W]; what
    `ekf.ZuptEkf.add_body_rotation_noise` keeps for a stride whose touchdown says the rebuild
    failed). A clip the touchdown fit fitted adds four: the variance of each axis's fitted
    excess (rad^2, `_fitted_covariance`), and, on the fit's last clipped sample, the position
    variance per axis its errors leave at the footfall (m^2; trace(J_p C J_p^T) / 2, C the fitted
    excesses' covariance, J_p = d p_h / d A, p_h the horizontal strapdown position at the stance
    window's end).
    """

    def __init__(self, max_hold_s: float, excess_cap_rad_s: float, fit_rate_sigma_rad_s: float,
                 touchdown_max_s: float = 0.0, stance_window_s: float = 0.02,
                 touchdown_velocity_sigma_mps: float = 0.0):
        self.max_hold_s = float(max_hold_s)
        self.touchdown_max_s = float(touchdown_max_s)
        self.stance_window_s = float(stance_window_s)
        #: callable(t, gyros, accels, first, last) -> the NED velocities (m/s, a flat list of
        #: 3 per sample) the strapdown reaches at the samples first..last of the rows, from the
        #: filter's state before the first row; or None (module docstring). Set by `Navigator`.
        self.solver = None
        self.waiting = []  # released by the parabola, waiting for the touchdown fit
        self._runs = []  # (axis, {index in waiting: reading}) of the rebuilt clips waiting
        self._released_runs = []  # the same, indices in the rows `_release` just returned
        self.touchdown_fits = 0  # clips whose excess the touchdown fitted
        self.touchdown_unfitted = 0  # rebuilt clips released without a fit
        #: sigma (m/s per axis) of the stance window's mean velocity from all but the clips:
        #: the floor of the fitted excess's posterior (`_fitted_covariance`)
        self.touchdown_velocity_var = float(touchdown_velocity_sigma_mps) ** 2
        #: the last touchdown fit, for diagnostics: per clipped run its axis, the time of its
        #: last sample, the parabola's and the fitted excess (rad), the bound W T (rad), the
        #: fitted excess's sigma (rad); and the window-mean velocity before / after (m/s)
        self.last_fit = None
        self.excess_cap_rad_s = float(excess_cap_rad_s)
        self.fit_rate_sigma_rad_s = float(fit_rate_sigma_rad_s)
        self.last_excess_rad = 0.0  # the excess rotation of the last rebuilt clip (rad)
        self.last_duration_s = 0.0  # and its duration T (s)
        self.holding = []  # [t, gyro, accel, stance, svel, clip] of the samples held
        self.history = deque(maxlen=NEIGHBOURS)  # (t, gyro, clip) of the last released
        self._after = [0, 0, 0]  # unclipped samples since the last clipped one, per axis
        self._clipped_axes = [False, False, False]  # axes clipped in the hold
        self.rebuilt = 0  # clips reconstructed
        self.unresolved = 0  # clips released as read (too long, no neighbours)

    @property
    def held(self) -> list:
        """The samples taken and not yet released: the clip's hold, then those waiting for the
        touchdown fit (empty: a sample may bypass the repair)."""
        if self.waiting and self.holding:  # a new clip while a swing waits: rare
            return self.waiting + self.holding
        return self.waiting or self.holding  # no copy per sample

    @property
    def idle(self) -> bool:
        return not self.holding and not self.waiting

    def add(self, t, gyro, accel, stance, svel, clip) -> list:
        """One sample in; the samples released by it out (see the class docstring)."""
        out = self._hold(t, gyro, accel, stance, svel, clip)
        if self.solver is None or self.touchdown_max_s <= 0.0:
            return out
        if not self.waiting and not self._released_runs:
            return out
        return self._wait_for_touchdown(out)

    def _wait_for_touchdown(self, out) -> list:
        """Queue the released rows ``out`` behind the waiting ones; fit and release them all
        once the touchdown's stance window is complete (module docstring)."""
        base = len(self.waiting)
        for axis, readings in self._released_runs:
            self._runs.append((axis, {base + j: r for j, r in readings.items()}))
        self._released_runs = []
        waiting = self.waiting
        waiting.extend(out)
        if not waiting:
            return []
        if not self._runs:  # nothing to fit (the clips were released as read)
            self.waiting = []
            return waiting
        after = max(max(readings) for _, readings in self._runs) + 1
        first = next((k for k in range(after, len(waiting)) if waiting[k][3]), None)
        if first is not None:
            last = len(waiting) - 1
            if not waiting[last][3]:
                return self._fit_and_release(first, last - 1)  # the stance has ended
            if waiting[last][0] - waiting[first][0] >= self.stance_window_s:
                return self._fit_and_release(first, last)
            return []
        if not self.holding and waiting[-1][0] - waiting[0][0] > self.touchdown_max_s:
            return self._fit_and_release(None, None)  # no footfall: released as rebuilt
        return []

    def _fit_and_release(self, first, last) -> list:
        """Fit the waiting clips' excess rotations to the stance samples first..last (None:
        no fit) and release every waiting row."""
        rows, runs = self.waiting, self._runs
        self.waiting, self._runs = [], []
        fitted = first is not None and self._fit(rows, runs, first, last)
        if fitted:
            self.touchdown_fits += len(runs)
        else:
            self.touchdown_unfitted += len(runs)
        return rows

    def _fit(self, rows, runs, first, last) -> bool:
        """Set the gyro of the runs' clipped samples in ``rows`` (in place) to the reading plus
        the fitted excess; False (rows unchanged) when the solver gives no velocities."""
        cap = self.excess_cap_rad_s
        spans = []  # per run: axis, sample indices, sign, excess rate per unit A (1/s), A0, W T
        for axis, readings in runs:
            idx = sorted(readings)
            steps = [rows[j][0] - rows[j - 1][0] if j > 0 else
                     (rows[1][0] - rows[0][0] if len(rows) > 1 else 0.0) for j in idx]
            duration = sum(steps)
            if duration <= 0.0:
                continue
            excess = [abs(rows[j][1][axis] - readings[j]) for j in idx]
            area = sum(e * dt for e, dt in zip(excess, steps, strict=True))
            if area > 1e-3 * cap * duration:  # the parabola's profile: the peak's timing
                profile = [e / area for e in excess]
            else:  # the parabola adds nothing: even
                profile = [1.0 / duration] * len(idx)
            sign = 1.0 if readings[idx[0]] >= 0.0 else -1.0
            spans.append((axis, idx, sign, profile, [readings[j] for j in idx],
                          min(area, cap * duration), cap * duration))
        if not spans:
            return False
        base = [list(row[1]) for row in rows[:last + 1]]
        t = [row[0] for row in rows[:last + 1]]
        accels = [row[2] for row in rows[:last + 1]]

        def gyros(amounts):
            g = [list(row) for row in base]
            for (axis, idx, sign, profile, read, _, _), a in zip(spans, amounts, strict=True):
                for j, p, r in zip(idx, profile, read, strict=True):
                    g[j][axis] = r + sign * min(a * p, cap)
            return g

        def velocities(amounts, start):
            # None (no velocities: not navigating, a gap, a diverged state) on any call ends
            # the fit unfitted, the rows unchanged
            v = self.solver(t, gyros(amounts), accels, start, last)
            if v is None or not math.isfinite(sum(v)):
                raise _NoVelocities
            return v

        def cost(amounts):
            v = velocities(amounts, first)
            return v, sum(c * c for c in v)

        try:
            return self._fitted(rows, spans, first, last, t, gyros, cost, velocities)
        except _NoVelocities:
            return False

    def _fitted(self, rows, spans, first, last, t, gyros, cost, velocities) -> bool:
        """`_fit` past its set-up: the Gauss-Newton fit of the runs ``spans``, then ``rows``
        set to it (``cost``, ``velocities``: the solver's, raising `_NoVelocities`)."""
        amounts = [s[5] for s in spans]
        bounds = [s[6] for s in spans]
        v, c = cost(amounts)
        v0 = list(v)
        n = len(spans)
        for _ in range(TOUCHDOWN_ITERATIONS):
            jac = []  # d v / d A_i, one column per run
            for i in range(n):
                probe = list(amounts)
                probe[i] += TOUCHDOWN_DIFF_RAD
                vp, _ = cost(probe)
                jac.append([(a - b) / TOUCHDOWN_DIFF_RAD for a, b in zip(vp, v, strict=True)])
            step = _gauss_newton_step(jac, v)
            if step is None:
                break
            scale, better = 1.0, None
            for _ in range(TOUCHDOWN_HALVINGS):
                trial = [min(max(a + scale * d, 0.0), b)
                         for a, d, b in zip(amounts, step, bounds, strict=True)]
                vt, ct = cost(trial)
                if ct < c:
                    better = (trial, vt, ct)
                    break
                scale *= 0.5
            if better is None:
                break
            moved = max(abs(a - b) for a, b in zip(better[0], amounts, strict=True))
            amounts, v, c = better
            if moved < 1e-6:
                break
        # d v / d A_i at the fitted amounts (the stance window), and d p / d A_i at its end
        jac, jac_p = [], []
        v_all = velocities(amounts, 0)
        for i in range(n):
            probe = list(amounts)
            probe[i] += TOUCHDOWN_DIFF_RAD
            vp = velocities(probe, 0)
            dv = [(a - b) / TOUCHDOWN_DIFF_RAD for a, b in zip(vp, v_all, strict=True)]
            jac.append(dv[3 * first:])
            jac_p.append(_integrated(dv, t))
        window = last - first + 1
        cov_a = _fitted_covariance(jac, v, window, bounds, self.touchdown_velocity_var)
        var_a = [float(x) for x in np.diag(cov_a)]
        jp_h = np.array([jp[:2] for jp in jac_p], dtype=float)  # n x 2, horizontal
        pos_var = float(np.trace(jp_h.T @ cov_a @ jp_h)) / 2.0
        self.last_fit = {
            "axes": [s[0] for s in spans], "t_s": [rows[s[1][-1]][0] for s in spans],
            "parabola_rad": [s[5] for s in spans], "fitted_rad": list(amounts),
            "bound_rad": bounds, "sigma_rad": [math.sqrt(x) for x in var_a],
            "velocity_before_mps": _window_mean(v0, window),
            "velocity_after_mps": _window_mean(v, window), "position_var_m2": pos_var,
            "window_t_s": (rows[first][0], rows[last][0]),
            "window_rate_rad_s": sum(math.sqrt(sum(x * x for x in rows[k][1]))
                                     for k in range(first, last + 1)) / window}
        g = gyros(amounts)
        for (axis, idx, *_), var in zip(spans, var_a, strict=True):
            for j in idx:
                row = rows[j]
                gyro = list(row[1])
                gyro[axis] = g[j][axis]
                rows[j] = (row[0], tuple(gyro), *row[2:])
            row = rows[idx[-1]]
            noise = list(row[5]) if row[5] is not None else [0.0] * 6
            noise += [0.0] * (10 - len(noise))
            noise[6 + axis] += var
            rows[idx[-1]] = (*row[:5], tuple(noise))
        row = rows[spans[-1][1][-1]]
        noise = list(row[5])
        noise[9] += pos_var
        rows[spans[-1][1][-1]] = (*row[:5], tuple(noise))
        return True

    def _hold(self, t, gyro, accel, stance, svel, clip) -> list:
        """The clip's hold: one sample in, the samples it releases out."""
        if not self.holding:
            if clip is None:
                self.history.append((t, gyro, None))
                return [(t, gyro, accel, stance, svel, None)]
            self._after = [0, 0, 0]
            self._clipped_axes = [False, False, False]
        self.holding.append((t, gyro, accel, stance, svel, clip))
        after, axes = self._after, self._clipped_axes
        for i in range(3):
            if clip is not None and clip[i]:
                axes[i] = True
                after[i] = 0
            else:
                after[i] += 1
        if self.max_hold_s <= 0.0 or t - self.holding[0][0] > self.max_hold_s:
            return self._release(rebuild=False)
        if all(after[i] >= NEIGHBOURS for i in range(3) if axes[i]):
            return self._release(rebuild=True)
        return []

    def _release(self, rebuild: bool) -> list:
        held, self.holding = self.holding, []
        gyro = [list(row[1]) for row in held]
        noise = [None] * len(held)
        self._released_runs = []
        for axis in range(3):
            if not self._clipped_axes[axis]:
                continue
            idx = [j for j, row in enumerate(held) if row[5] is not None and row[5][axis]]
            var = self._rebuild_axis(axis, held, idx, gyro) if rebuild else None
            if var is not None:
                self._released_runs.append((axis, {j: held[j][1][axis] for j in idx}))
            if var is None:
                self.unresolved += 1
                var = self._unknown_variance(held, idx)
            else:
                self.rebuilt += 1
            last = idx[-1]
            if noise[last] is None:
                noise[last] = [0.0] * 6
            noise[last][axis] += var
            noise[last][3 + axis] += self._unknown_variance(held, idx, capped=False)
        out = []
        for j, row in enumerate(held):
            g = tuple(gyro[j])
            out.append((row[0], g, row[2], row[3], row[4],
                        None if noise[j] is None else tuple(noise[j])))
            self.history.append((row[0], g, row[5]))
        return out

    def _rebuild_axis(self, axis, held, idx, gyro):
        """Rebuild the clipped samples ``idx`` of one axis in place (``gyro`` rows); return the
        rotation-noise variance, or None if there are not enough clean neighbours."""
        first, last = idx[0], idx[-1]
        left = [(t, g[axis]) for t, g, c in self.history if c is None or not c[axis]]
        if len(self.history) < NEIGHBOURS or len(left) < NEIGHBOURS:
            return None  # a clip at the start of the stream, or right after another one
        left += [(held[j][0], held[j][1][axis]) for j in range(first)
                 if held[j][5] is None or not held[j][5][axis]]
        left = left[-NEIGHBOURS:]
        right = [(held[j][0], held[j][1][axis]) for j in range(last + 1, len(held))]
        right = right[:NEIGHBOURS]
        if len(right) < NEIGHBOURS:
            return None
        t_mid = 0.5 * (held[first][0] + held[last][0])
        pts = left + right
        fit = fit_parabola([t - t_mid for t, _ in pts], [v for _, v in pts])
        if fit is None:
            return None
        a, b, c = fit
        cap = self.excess_cap_rad_s
        excess_angle = duration = 0.0
        t_prev = left[-1][0]
        for j in range(first, last + 1):
            t_j = held[j][0]
            dt = t_j - t_prev
            t_prev = t_j
            clip = held[j][5]
            if clip is None or not clip[axis]:
                continue
            read = held[j][1][axis]
            tau = t_j - t_mid
            model = a + (b + c * tau) * tau
            if read >= 0.0:
                value = min(max(read, model), read + cap)
            else:
                value = max(min(read, model), read - cap)
            gyro[j][axis] = value
            excess_angle += abs(value - read) * dt
            duration += dt
        self.last_excess_rad, self.last_duration_s = excess_angle, duration
        return (self.fit_rate_sigma_rad_s * duration) ** 2

    def _unknown_variance(self, held, idx, capped: bool = True) -> float:
        """(W T)^2 / 3 for a clip of duration T not rebuilt, the angle capped (``capped``:
        the rotation noise of a first-order update) or not (the mean square of the excess
        rotation were the clip's excess unknown: `ekf.ZuptEkf.add_body_rotation_noise`)."""
        dt = held[idx[-1]][0] - held[idx[0]][0]
        if len(held) > 1:
            dt += (held[-1][0] - held[0][0]) / (len(held) - 1)  # one sample's share
        sigma = self.excess_cap_rad_s * dt / math.sqrt(3.0)
        if capped:
            sigma = min(sigma, MAX_UNKNOWN_ANGLE_RAD)
        return sigma * sigma


class _NoVelocities(Exception):
    """The touchdown fit's solver gave no (finite) velocities: the fit ends unfitted."""


def _integrated(velocities, t):
    """The trapezoid integral (m) of flat NED velocities at the times t (s) to the last."""
    out = [0.0, 0.0, 0.0]
    for k in range(1, len(t)):
        dt = 0.5 * (t[k] - t[k - 1])
        for i in range(3):
            out[i] += (velocities[3 * (k - 1) + i] + velocities[3 * k + i]) * dt
    return out


def _window_mean(velocities, window):
    """The mean 3-vector (m/s) of ``window`` NED velocities given flat (3 per sample)."""
    return [sum(velocities[3 * k + i] for k in range(window)) / window for i in range(3)]


def _fitted_covariance(jac_columns, residual, window, bounds, floor_var):
    """The covariance (rad^2) of the touchdown fit's excess rotations A_i, one per clipped run.

    Model: the stance window's mean velocity is v(A) + e, the strapdown's at the amounts A plus
    e, the velocity error of everything but the clips, isotropic, variance s^2 per axis; the
    fit makes v(A) + e smallest. Linearised at the fit, with J = d v / d A (3 x n, the window
    mean of the columns; the window's samples share one error, so they count once), the least-
    squares posterior is s^2 (J^T J)^-1. s^2 is the stated floor (``floor_var``,
    ``filter.clip_fit_velocity_sigma_mps`` squared) plus the fit's residual r (the window-mean
    velocity left at the fit) per remaining degree of freedom, |r|^2 / max(3 - n, 1). Each
    amount is also bounded, 0 <= A_i <= W T_i: uniform, variance (W T_i)^2 / 12, combined with
    the likelihood as information, C = (J^T J / s^2 + diag(12 / (W T_i)^2))^-1, so a run the
    touchdown does not see (J ~ 0), or cannot tell from another (J^T J singular), keeps about
    its prior. Returns C (n x n, rad^2)."""
    n = len(jac_columns)
    j = np.array([_window_mean(col, window) for col in jac_columns], dtype=float).T
    r = np.array(_window_mean(residual, window), dtype=float)
    s2 = max(floor_var + float(r @ r) / max(3 - n, 1), 1e-30)
    prior_info = [1.0 / (b * b / 12.0) if b > 0.0 else 1e30 for b in bounds]
    info = j.T @ j / s2 + np.diag(prior_info)
    if not np.all(np.isfinite(info)):
        return np.diag([b * b / 12.0 for b in bounds])
    return np.linalg.inv(info)


def _gauss_newton_step(jac_columns, residual):
    """The least-squares step d minimising |r + J d| (``jac_columns``: J's columns), or None
    where J^T J is singular."""
    j = np.array(jac_columns, dtype=float).T
    jtj = j.T @ j
    if not np.all(np.isfinite(jtj)) or np.linalg.cond(jtj) > 1e12:
        return None
    return list(np.linalg.solve(jtj, -(j.T @ np.asarray(residual, dtype=float))))
