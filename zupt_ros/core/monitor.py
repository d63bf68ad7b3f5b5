"""The reference downstream covariance monitor, ROS-free (numpy only): an estimator's horizontal
position covariance against the path-aware analytic bound, along and across the walking
direction.

Inputs, per stamp (integer ns): the estimator's horizontal pose covariance (2x2, m^2, in the
world frame, ENU for ROS messages), the bound's (the horizontal block of ``~/analytic_pose``)
and the walking direction (a horizontal unit vector in the same frame). `CovarianceMonitor`
pairs them by exact stamp in a bounded cache (`add_pose`, `add_bound`, `add_direction`; the
order of arrival does not matter) and, per complete triple, computes

- sigma_parallel_m / sigma_perpendicular_m: sqrt(u^T C u), sqrt(q^T C q), q = u turned 90 deg;
- bound_parallel_m / bound_perpendicular_m: the same of the bound;
- ratio_parallel / ratio_perpendicular: sigma / bound.

Level (diagnostic_msgs: OK 0, WARN 1, ERROR 2) from the discrepancy d = the largest of r and
1 / r over both ratios (a covariance far below the bound is overconfident, one far above it
runs away from the model): a level L is entered once d has stayed above its threshold
(``warn_ratio``, ``error_ratio``) for ``min_duration_s`` of stamp time, and left once d has stayed
below ``hysteresis`` x that threshold for as long. Independently, WARN while an input is stale:
no message for ``stale_timeout_s`` of the caller's clock (wall time in the node; offline runs
pass no clock and are never stale). `evaluate` takes the sigmas directly (the offline path used
by zupt_replay's trajectory.csv).

The bound's model may not apply (the validity flags of `zupt_ros.core.analytic`: VRW not
negligible, high ARW; zupt_node publishes them on ``~/analytic_validity``): `set_bound_model`
(False, reason) makes ``bound_valid`` false and suppresses the ratio levels (the level returns
to OK, the hold timers restart) until the model applies again; the ratios are still computed
and the message says why the levels are suppressed.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

__all__ = ["ERROR", "OK", "WARN", "CovarianceMonitor", "MonitorConfig", "MonitorStatus",
           "directional_sigmas_m", "monitor_columns"]

OK, WARN, ERROR = 0, 1, 2
_LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}
_NS_PER_S = 1_000_000_000
INPUTS = ("pose", "bound", "direction")


@dataclass(frozen=True)
class MonitorConfig:
    """Thresholds (dimensionless ratios), durations (s) and the pairing cache size (stamps)."""

    warn_ratio: float = 3.0
    error_ratio: float = 10.0
    hysteresis: float = 0.8  # a level is left below this fraction of its threshold
    min_duration_s: float = 1.0  # stamp time a condition must hold before the level changes
    stale_timeout_s: float = 5.0  # clock time without an input before WARN
    cache_size: int = 400  # stamps waiting for their partners

    def __post_init__(self):
        for name in ("warn_ratio", "error_ratio", "hysteresis", "min_duration_s",
                     "stale_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if not self.warn_ratio > 1.0:
            raise ValueError(f"warn_ratio must be > 1, got {self.warn_ratio!r}")
        if not self.error_ratio >= self.warn_ratio:
            raise ValueError(f"error_ratio ({self.error_ratio!r}) must be >= warn_ratio "
                             f"({self.warn_ratio!r})")
        if not 0.0 < self.hysteresis <= 1.0:
            raise ValueError(f"hysteresis must be in (0, 1], got {self.hysteresis!r}")
        if not (isinstance(self.cache_size, int) and self.cache_size >= 1):
            raise ValueError(f"cache_size must be an integer >= 1, got {self.cache_size!r}")


@dataclass(frozen=True)
class MonitorStatus:
    """The monitor's verdict now: level, message and the key-values of the last pair."""

    level: int
    message: str
    values: dict

    @property
    def level_name(self) -> str:
        return _LEVEL_NAMES[self.level]


def directional_sigmas_m(cov_xx, cov_xy, cov_yy, dir_x, dir_y):
    """(sigma along, sigma across) (m) of a horizontal covariance (m^2) and a unit direction in
    the same frame. Floats or arrays."""
    var_u = dir_x * dir_x * cov_xx + 2.0 * dir_x * dir_y * cov_xy + dir_y * dir_y * cov_yy
    var_q = dir_y * dir_y * cov_xx - 2.0 * dir_x * dir_y * cov_xy + dir_x * dir_x * cov_yy
    return np.sqrt(np.maximum(var_u, 0.0)), np.sqrt(np.maximum(var_q, 0.0))


def _finite_cov(c) -> bool:
    return all(math.isfinite(x) for x in c) and c[0] >= 0.0 and c[2] >= 0.0


class CovarianceMonitor:
    """Pairing, ratios and levels (see the module docstring). Not thread-safe."""

    def __init__(self, config: MonitorConfig | None = None, start_clock_s: float | None = None):
        self.config = config or MonitorConfig()
        self._cache = OrderedDict()  # stamp_ns -> {input: value}
        self._last_seen = dict.fromkeys(INPUTS)  # clock s of the last message per input
        self._start_clock_s = start_clock_s
        self.pairs = 0
        self.dropped_unpaired = 0  # stamps pushed out of the cache before completion
        self.rejected = dict.fromkeys(INPUTS, 0)  # non-finite / zero-direction messages
        self.level = OK  # the ratio level (hysteresis state), staleness not included
        # stamp time (s) since when the discrepancy is above each level's threshold / below
        # its hysteresis fraction (None: not now)
        self._above_since = {WARN: None, ERROR: None}
        self._below_since = {WARN: None, ERROR: None}
        self.last = None  # key-values of the last pair
        self.last_stamp_ns = None
        self.bound_model_applies = True  # False: the bound's validity flags are raised
        self.bound_model_reason = ""
        self.last_reason = ""  # bound_model_reason at the last pair

    def set_bound_model(self, applies: bool, reason: str = "") -> None:
        """Whether the bound's model applies now (its validity flags down), with the reason
        when it does not. While it does not, pairs have ``bound_valid`` false and the ratio
        level stays OK."""
        self.bound_model_applies = bool(applies)
        self.bound_model_reason = "" if applies else str(reason)
        if not applies:
            self.level = OK
            self._above_since = {WARN: None, ERROR: None}
            self._below_since = {WARN: None, ERROR: None}

    # -- inputs ------------------------------------------------------------------------------
    def add_pose(self, stamp_ns: int, cov_xx, cov_xy, cov_yy, clock_s=None):
        """The estimator's horizontal covariance (m^2). Returns the values of a completed pair
        (a dict) or None."""
        return self._add("pose", stamp_ns, (float(cov_xx), float(cov_xy), float(cov_yy)),
                         clock_s)

    def add_bound(self, stamp_ns: int, cov_xx, cov_xy, cov_yy, clock_s=None):
        """The bound's horizontal covariance (m^2); see `add_pose`."""
        return self._add("bound", stamp_ns, (float(cov_xx), float(cov_xy), float(cov_yy)),
                         clock_s)

    def add_direction(self, stamp_ns: int, dir_x, dir_y, clock_s=None):
        """The walking direction (any nonzero horizontal vector, normalised here)."""
        x, y = float(dir_x), float(dir_y)
        n = math.hypot(x, y)
        if not (math.isfinite(n) and n > 0.0):
            self._seen("direction", clock_s)
            self.rejected["direction"] += 1
            return None
        return self._add("direction", stamp_ns, (x / n, y / n), clock_s)

    def _seen(self, kind, clock_s):
        if clock_s is not None:
            self._last_seen[kind] = clock_s

    def _add(self, kind, stamp_ns, value, clock_s):
        self._seen(kind, clock_s)
        if kind != "direction" and not _finite_cov(value):
            self.rejected[kind] += 1
            return None
        stamp_ns = int(stamp_ns)
        entry = self._cache.get(stamp_ns)
        if entry is None:
            entry = self._cache[stamp_ns] = {}
            while len(self._cache) > self.config.cache_size:
                self._cache.popitem(last=False)
                self.dropped_unpaired += 1
        entry[kind] = value
        if len(entry) < len(INPUTS):
            return None
        del self._cache[stamp_ns]
        p, b, (ux, uy) = entry["pose"], entry["bound"], entry["direction"]
        sp, sq = directional_sigmas_m(*p, ux, uy)
        bp, bq = directional_sigmas_m(*b, ux, uy)
        return self.evaluate(stamp_ns, float(sp), float(sq), float(bp), float(bq))

    # -- the per-pair computation -------------------------------------------------------------
    def evaluate(self, stamp_ns: int, sigma_par_m, sigma_perp_m, bound_par_m, bound_perp_m):
        """One pair from its sigmas (m): the key-values, and the level state advanced."""
        rp = sigma_par_m / bound_par_m if bound_par_m > 0 else math.nan
        rq = sigma_perp_m / bound_perp_m if bound_perp_m > 0 else math.nan
        valid = (math.isfinite(rp) and math.isfinite(rq) and rp > 0 and rq > 0
                 and self.bound_model_applies)
        values = {"sigma_parallel_m": sigma_par_m, "sigma_perpendicular_m": sigma_perp_m,
                  "bound_parallel_m": bound_par_m, "bound_perpendicular_m": bound_perp_m,
                  "ratio_parallel": rp, "ratio_perpendicular": rq, "bound_valid": valid,
                  "bound_model_applies": self.bound_model_applies}
        self.pairs += 1
        self.last, self.last_stamp_ns = values, int(stamp_ns)
        self.last_reason = self.bound_model_reason
        if valid:
            self._advance(int(stamp_ns) / _NS_PER_S, max(rp, 1.0 / rp, rq, 1.0 / rq))
        return values

    def _advance(self, t_s, d) -> None:
        """Move the level with the discrepancy d at stamp time t_s (s): up to the highest level
        whose threshold d has exceeded for ``min_duration_s``, down while d has stayed below
        ``hysteresis`` x the current level's threshold for as long."""
        c = self.config
        above, below = self._above_since, self._below_since
        for lvl, threshold in ((WARN, c.warn_ratio), (ERROR, c.error_ratio)):
            above[lvl] = (above[lvl] if above[lvl] is not None else t_s) if d > threshold \
                else None
            below[lvl] = ((below[lvl] if below[lvl] is not None else t_s)
                          if d < c.hysteresis * threshold else None)
        hold = c.min_duration_s
        for lvl in (ERROR, WARN):
            since = above[lvl]
            if lvl > self.level and since is not None and t_s - since >= hold:
                self.level = lvl
                return
        while self.level > OK:
            since = below[self.level]
            if since is None or t_s - since < hold:
                break
            self.level -= 1

    # -- verdict ------------------------------------------------------------------------------
    def stale_inputs(self, clock_s=None) -> dict:
        """{input: seconds since its last message (inf if never)} of the stale inputs."""
        if clock_s is None:
            return {}
        out = {}
        for kind, seen in self._last_seen.items():
            ref = seen if seen is not None else self._start_clock_s
            age = math.inf if ref is None else clock_s - ref
            if age > self.config.stale_timeout_s:
                out[kind] = clock_s - seen if seen is not None else math.inf
        return out

    def status(self, clock_s=None, names: dict | None = None) -> MonitorStatus:
        """Level and message now; ``names`` maps an input to its topic for the message."""
        names = names or {}
        nan = math.nan
        values = dict(self.last or {"sigma_parallel_m": nan, "sigma_perpendicular_m": nan,
                                    "bound_parallel_m": nan, "bound_perpendicular_m": nan,
                                    "ratio_parallel": nan, "ratio_perpendicular": nan,
                                    "bound_valid": False,
                                    "bound_model_applies": self.bound_model_applies})
        values["stamp_s"] = (self.last_stamp_ns / _NS_PER_S if self.last_stamp_ns is not None
                             else nan)  # the pair the values are of
        values["pairs"] = self.pairs
        values["dropped_unpaired"] = self.dropped_unpaired
        values["rejected"] = sum(self.rejected.values())
        parts = []
        level = self.level
        if self.last is not None and self.last["bound_valid"]:
            rp, rq = values["ratio_parallel"], values["ratio_perpendicular"]
            text = f"sigma / bound {rp:.2f} along, {rq:.2f} across"
            if self.level > OK:
                c = self.config
                limit = c.error_ratio if self.level == ERROR else c.warn_ratio
                text = f"{text} (beyond x{limit:g} or 1/{limit:g})"
            parts.append(text)
        elif self.last is not None and not self.last.get("bound_model_applies", True):
            rp, rq = values["ratio_parallel"], values["ratio_perpendicular"]
            reason = f" ({self.last_reason})" if self.last_reason else ""
            parts.append(f"ratio levels suppressed: the bound's model does not apply{reason}; "
                         f"sigma / bound {rp:.2f} along, {rq:.2f} across")
        elif self.pairs:
            parts.append("bound not valid (non-positive or non-finite)")
        else:
            parts.append("no pose/bound/direction with a common stamp yet")
        for kind, age in self.stale_inputs(clock_s).items():
            what = names.get(kind, kind)
            parts.append(f"{what} stale (no message for {age:.0f} s)" if math.isfinite(age)
                         else f"no message on {what} yet")
            level = max(level, WARN)
        return MonitorStatus(level=level, message="; ".join(parts), values=values)


def monitor_columns(stamps_ns, sigma_par_m, sigma_perp_m, bound_par_m, bound_perp_m,
                    config: MonitorConfig | None = None, monitor: CovarianceMonitor | None = None,
                    model_applies=None):
    """Offline: (ratio_par (N,), ratio_perp (N,), level (N,) int8) over per-sample sigmas, e.g.
    the columns of zupt_replay's trajectory.csv. Rows without a finite bound keep the level and
    have NaN ratios. ``model_applies`` (N,) bool: rows where the bound's model does not apply
    (`CovarianceMonitor.set_bound_model`) keep their ratios but put the level to OK. Pass
    ``monitor`` to continue over chunks.

    The same levels as `CovarianceMonitor.evaluate` row by row (and the same state left in
    ``monitor``), vectorised: the hold timers are numpy over the rows, the level moves in a
    loop over its changes only (`_advance_rows`)."""
    mon = monitor or CovarianceMonitor(config)
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    sp, sq = np.asarray(sigma_par_m, float), np.asarray(sigma_perp_m, float)
    bp, bq = np.asarray(bound_par_m, float), np.asarray(bound_perp_m, float)
    n = stamps.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        rp = np.where(bp > 0, sp / bp, np.nan)
        rq = np.where(bq > 0, sq / bq, np.nan)
    level = np.empty(n, dtype=np.int8)
    ok = np.isfinite(rp) & np.isfinite(rq) & (rp > 0) & (rq > 0)
    applies = (np.ones(n, dtype=bool) if model_applies is None
               else np.asarray(model_applies, dtype=bool).reshape(n))
    edges = [0, *(np.flatnonzero(applies[1:] != applies[:-1]) + 1).tolist(), n]
    for a, b in zip(edges[:-1], edges[1:], strict=True):  # runs of constant model_applies
        app = bool(applies[a])
        if app != mon.bound_model_applies:
            mon.set_bound_model(app, "" if app else "validity flags raised")
        if app:
            _advance_rows(mon, stamps[a:b], ok[a:b], rp[a:b], rq[a:b], level[a:b])
        else:
            level[a:b] = mon.level
    ok &= applies
    good = np.flatnonzero(ok)
    if good.size:  # the monitor's last pair: the last row with a bound
        k = int(good[-1])
        mon.pairs += int(good.size)
        mon.last_stamp_ns = int(stamps[k])
        mon.last = {"sigma_parallel_m": float(sp[k]), "sigma_perpendicular_m": float(sq[k]),
                    "bound_parallel_m": float(bp[k]), "bound_perpendicular_m": float(bq[k]),
                    "ratio_parallel": float(rp[k]), "ratio_perpendicular": float(rq[k]),
                    "bound_valid": True, "bound_model_applies": True}
    return rp, rq, level


def _hold_since(cond, t_s, since0):
    """Per row, the stamp time (s) since which ``cond`` has held without a break (NaN where it
    does not hold), continuing ``since0`` (None: it did not hold before the first row); and the
    value to carry on (None if it does not hold at the last row)."""
    m = cond.shape[0]
    starts = cond.copy()
    starts[1:] &= ~cond[:-1]
    first = np.maximum.accumulate(np.where(starts, np.arange(m), 0))
    since = t_s[first]
    if since0 is not None and cond[0]:
        since[:m if cond.all() else int(np.argmin(cond))] = since0
    since[~cond] = np.nan
    return since, (float(since[-1]) if cond[-1] else None)


def _advance_rows(mon, stamps, ok, rp, rq, level) -> None:
    """`CovarianceMonitor._advance` over the rows ``ok`` of one run where the bound's model
    applies, writing each row's level into ``level`` (rows not ok keep the level before them).
    """
    good = np.flatnonzero(ok)
    level0 = mon.level
    if good.size == 0:
        level[:] = level0
        return
    c = mon.config
    # stamp time exactly as `evaluate` computes it (int / int, correctly rounded)
    t_s = np.array([s / _NS_PER_S for s in stamps[good].tolist()], dtype=np.float64)
    a, b = rp[good], rq[good]
    d = np.maximum(np.maximum(a, 1.0 / a), np.maximum(b, 1.0 / b))
    hold = c.min_duration_s
    up, down = {}, {}
    for lvl, threshold in ((WARN, c.warn_ratio), (ERROR, c.error_ratio)):
        since, mon._above_since[lvl] = _hold_since(d > threshold, t_s, mon._above_since[lvl])
        up[lvl] = t_s - since >= hold  # NaN (condition not holding) compares False
        since, mon._below_since[lvl] = _hold_since(d < c.hysteresis * threshold, t_s,
                                                   mon._below_since[lvl])
        down[lvl] = t_s - since >= hold
    # rows where the level can move from OK / WARN / ERROR, and the level it moves to there
    movers = {OK: np.flatnonzero(up[WARN] | up[ERROR]),
              WARN: np.flatnonzero(up[ERROR] | down[WARN]), ERROR: np.flatnonzero(down[ERROR])}
    at, to = [0], [level0]
    lvl, pos = level0, 0
    while True:
        rows = movers[lvl]
        k = int(np.searchsorted(rows, pos))
        if k == rows.size:
            break
        j = int(rows[k])
        if lvl == ERROR:
            lvl = OK if down[WARN][j] else WARN
        else:
            lvl = ERROR if up[ERROR][j] else (WARN if lvl == OK else OK)
        at.append(j)
        to.append(lvl)
        pos = j + 1
    mon.level = lvl
    per_good = np.asarray(to, dtype=np.int8)[
        np.searchsorted(np.asarray(at), np.arange(good.size), side="right") - 1]
    seen = np.cumsum(ok)  # good rows up to and including each row
    level[:] = np.where(seen > 0, per_good[np.maximum(seen - 1, 0)], level0)
