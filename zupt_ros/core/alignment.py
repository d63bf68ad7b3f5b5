"""Coarse alignment at a rest: which samples to level on, and whether the rest is plausible.

`Aligner` collects the samples of a detected stance (specific force m/s^2 and angular rate
rad/s, sensor frame) until either ``rest_s`` of stance has been seen, or the stance ends after
at least ``min_rest_s``. A recording that starts with a rest aligns on (up to) its first
``rest_s``; one that starts in motion aligns at its first detected stance, however short (a
running stance lasts 0.1-0.2 s). It then reports a `Rest`: the mean specific force, which
levels the sensor (f = -C_nb g at rest: roll = atan2(-f_y, -f_z),
pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))), the mean angular rate (a gyro bias estimate) and
the spread of the specific force about its mean, from which the tilt uncertainty follows.

A rest whose mean specific force magnitude lies outside the gravity band (9.0-10.6 m/s^2
by default: the Earth's 9.78-9.83 m/s^2 plus accelerometer scale and bias errors) cannot be a
rest; it is refused, counted in ``refusals['gravity_implausible']``, and the aligner waits for
the next stance.

Sample-by-sample and causal; the Navigator owns one and calls `update` until it aligns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

REFUSAL_REASONS = ("gravity_implausible",)


@dataclass(frozen=True)
class Rest:
    """A rest accepted for alignment (sensor frame, SI)."""

    mean_specific_force_m_s2: tuple
    mean_angular_rate_rad_s: tuple
    samples: int
    duration_s: float
    full: bool  # True when the rest lasted ``rest_s`` (a stand, not a short stance)
    specific_force_rms_dev_m_s2: float  # rms of |f_j - mean f| over the rest

    @property
    def gravity_m_s2(self) -> float:
        """|mean f|: the gravity magnitude this rest measures."""
        return math.sqrt(sum(c * c for c in self.mean_specific_force_m_s2))

    def roll_pitch_rad(self) -> tuple:
        """Roll and pitch (rad, NED Z-Y-X Euler) of the sensor that levels this rest."""
        fx, fy, fz = self.mean_specific_force_m_s2
        return math.atan2(-fy, -fz), math.atan2(fx, math.hypot(fy, fz))

    def tilt_sigma_rad(self, vrw_m_s_per_sqrt_s: float, rate_hz: float,
                       floor_rad: float = 0.0) -> float:
        """1-sigma roll/pitch uncertainty: white accelerometer noise averaged over the rest
        (VRW sqrt(rate) / (g sqrt(n))), or, when larger, the foot's own residual motion: its
        specific force spread about the mean, which does not average out (correlated within one
        stance), divided by g; never below ``floor_rad``."""
        g = self.gravity_m_s2
        white = vrw_m_s_per_sqrt_s * math.sqrt(rate_hz) / (g * math.sqrt(self.samples))
        motion = self.specific_force_rms_dev_m_s2 / g if not self.full else 0.0
        return max(white, motion, floor_rad)


class Aligner:
    """Collects stance samples and returns a `Rest` when one is complete (see module doc)."""

    def __init__(self, rest_s: float, min_rest_s: float, gravity_band_m_s2=(9.0, 10.6)):
        self.rest_s = float(rest_s)
        self.min_rest_s = float(min_rest_s)
        self.gravity_band_m_s2 = (float(gravity_band_m_s2[0]), float(gravity_band_m_s2[1]))
        self.refusals = dict.fromkeys(REFUSAL_REASONS, 0)
        self.reset()

    def reset(self) -> None:
        """Forget the samples collected so far (a gap, or after an alignment)."""
        self._n = 0
        self._sum_f = [0.0, 0.0, 0.0]
        self._sum_f2 = 0.0
        self._sum_w = [0.0, 0.0, 0.0]
        self._t0 = None
        self._t_last = None

    def update(self, t_s: float, gyro_rad_s, accel_m_s2, stance: bool) -> Rest | None:
        """Add one sample with its stance decision; a `Rest` when an alignment is due, at this
        sample (a full rest, including it) or at the end of a stance (this sample is the first
        after it and is not included)."""
        if stance:
            if self._t0 is None:
                self._t0 = t_s
            self._n += 1
            sf, sw = self._sum_f, self._sum_w
            for i in range(3):
                sf[i] += float(accel_m_s2[i])
                sw[i] += float(gyro_rad_s[i])
            self._sum_f2 += sum(float(a) * float(a) for a in accel_m_s2)
            self._t_last = t_s
            if t_s - self._t0 >= self.rest_s:
                return self._finish(full=True)
            return None
        rest = None
        if self._t0 is not None and self._n > 1 and self._t_last - self._t0 >= self.min_rest_s:
            rest = self._finish(full=False)
        self.reset()
        return rest

    def _finish(self, full: bool) -> Rest | None:
        n = self._n
        mean_f = tuple(c / n for c in self._sum_f)
        mean_sq = sum(c * c for c in mean_f)
        rest = Rest(mean_specific_force_m_s2=mean_f,
                    mean_angular_rate_rad_s=tuple(c / n for c in self._sum_w), samples=n,
                    duration_s=self._t_last - self._t0, full=full,
                    specific_force_rms_dev_m_s2=math.sqrt(max(self._sum_f2 / n - mean_sq, 0.0)))
        self.reset()
        lo, hi = self.gravity_band_m_s2
        if not lo <= rest.gravity_m_s2 <= hi:
            self.refusals["gravity_implausible"] += 1
            return None
        return rest
