"""Online gait estimation from stance detections.

From the stance decisions and the filter's position (NED, m) it estimates, per completed stride:
stride period (s, stance onset to stance onset), stance duration (s), stride length (m,
horizontal displacement between consecutive stance onsets), mean speed (m/s) and the walking
direction (unit NED horizontal vector of the last stride). Each reported value is the median of
the last ``history`` strides, so one missed step does not swing it. A stance interrupted by a
swing shorter than ``merge_gap_s`` (foot micro-motion, a detector flicker) counts as one
stance. These are the gait
inputs of the analytic bounds, eqs. (11) and (12).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


def median(values) -> float:
    """The median of a non-empty sequence: `statistics.median`'s rule (the middle value, or
    the mean of the two middle ones, (a + b) / 2), without its generic-type overhead."""
    data = sorted(values)
    n = len(data)
    i = n // 2
    return data[i] if n % 2 else (data[i - 1] + data[i]) / 2


class GaitEstimator:
    """Feed every sample with `update`; read the properties (NaN until a stride completes)."""

    def __init__(self, history: int = 8, min_stride_s: float = 0.3, max_stride_s: float = 5.0,
                 merge_gap_s: float = 0.15):
        self.merge_gap_s = merge_gap_s
        self._end_t = None  # end of the last stance, waiting to know whether it was final
        self.min_stride_s = min_stride_s
        self.max_stride_s = max_stride_s
        self._periods = deque(maxlen=history)
        self._stances = deque(maxlen=history)
        self._lengths = deque(maxlen=history)
        self._was_stance = False
        self._onset_t = None
        self._onset_xy = None
        self.strides = 0
        self.distance_m = 0.0
        self.stance_samples = 0
        self.samples = 0
        self.direction_ne = (1.0, 0.0)
        self.stride_period_s = math.nan
        self.stance_s = math.nan
        self.stride_length_m = math.nan
        self.mean_speed_mps = math.nan
        self.version = 0  # increments whenever an estimate changes
        self.footfalls = 0  # stance onsets so far (a flicker-split stance is one)
        self.last_footfall = None  # (t_s, north_m, east_m) of the last one

    def update(self, t_s: float, stance: bool, north_m: float, east_m: float) -> None:
        self.samples += 1
        if stance == self._was_stance and (stance or self._end_t is None):
            # the common case, mid-stance or mid-swing with nothing pending: only count
            if stance:
                self.stance_samples += 1
            return
        if stance:
            self.stance_samples += 1
        if stance and not self._was_stance:
            if self._end_t is not None and t_s - self._end_t < self.merge_gap_s:
                pass  # a flicker inside one stance: the stance goes on
            else:
                if self._end_t is not None and self._onset_t is not None:
                    self._stances.append(self._end_t - self._onset_t)
                self._new_stride(t_s, north_m, east_m)
            self._end_t = None
        elif not stance and self._was_stance and self._onset_t is not None:
            self._end_t = t_s
        elif (not stance and self._end_t is not None and self._onset_t is not None
              and t_s - self._end_t >= self.merge_gap_s):
            # the swing is real: the stance that ended at _end_t is complete
            self._stances.append(self._end_t - self._onset_t)
            self._end_t = None
            self._refresh()
        self._was_stance = stance

    def update_run(self, t_s, stance, north_m, east_m):
        """`update` for consecutive samples (arrays (M,): time s increasing, stance bool,
        north and east m), leaving the same state as calling `update` on each in turn; `update`
        itself runs only where it does more than count samples: at a stance change, and at the
        first swing sample ``merge_gap_s`` after a stance ended. A generator: yields the index
        of each sample so passed to `update`, right after it (footfalls and new estimates are
        read there)."""
        m = len(t_s)
        if m == 0:
            return
        st = np.asarray(stance, dtype=bool)
        prev = np.empty(m, dtype=bool)
        prev[0] = self._was_stance
        prev[1:] = st[:-1]
        changes = np.flatnonzero(st != prev).tolist()
        changes.append(m)
        j = 0
        for nxt in changes:
            # samples j .. nxt-1 keep the stance state self._was_stance
            if j < nxt and not self._was_stance and self._end_t is not None:
                hit = np.flatnonzero((t_s[j:nxt] - self._end_t) >= self.merge_gap_s)
                if hit.size:
                    r = j + int(hit[0])
                    self.samples += r - j
                    self.update(float(t_s[r]), False, float(north_m[r]), float(east_m[r]))
                    yield r
                    j = r + 1
            self.samples += nxt - j
            if self._was_stance:
                self.stance_samples += nxt - j
            if nxt == m:
                return
            self.update(float(t_s[nxt]), bool(st[nxt]), float(north_m[nxt]),
                        float(east_m[nxt]))
            yield nxt
            j = nxt + 1

    def _new_stride(self, t_s, north_m, east_m) -> None:
        self.footfalls += 1
        self.last_footfall = (t_s, north_m, east_m)
        if self._onset_t is not None:
            period = t_s - self._onset_t
            dn, de = north_m - self._onset_xy[0], east_m - self._onset_xy[1]
            length = math.hypot(dn, de)
            if self.min_stride_s <= period <= self.max_stride_s:
                self._periods.append(period)
                self._lengths.append(length)
                self.strides += 1
                self.distance_m += length
                if length > 0.05:
                    self.direction_ne = (dn / length, de / length)
            self._refresh()
        self._onset_t = t_s
        self._onset_xy = (north_m, east_m)

    def _refresh(self) -> None:
        self.version += 1
        if self._periods:
            self.stride_period_s = median(self._periods)
            self.stride_length_m = median(self._lengths)
            self.mean_speed_mps = self.stride_length_m / self.stride_period_s
        if self._stances:
            self.stance_s = median(self._stances)

    def snapshot(self) -> tuple:
        """(stride_period_s, stance_s, mean_speed_mps, direction_n, direction_e)."""
        return (self.stride_period_s, self.stance_s, self.mean_speed_mps, *self.direction_ne)

    @property
    def stance_fraction(self) -> float:
        return self.stance_samples / self.samples if self.samples else math.nan

    @property
    def ready(self) -> bool:
        """True once stride period, stance duration and stride length are all known."""
        return not (math.isnan(self.stride_period_s) or math.isnan(self.stance_s))
