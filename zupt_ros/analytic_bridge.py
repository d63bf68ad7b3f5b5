"""Per-sample analytic bounds for the Navigator, from the online gait estimate (eqs. 11, 12)."""

from __future__ import annotations

import math


def bounds(nav, time_s: float):
    """(sigma_par, sigma_perp) of eqs. (11)/(12) at ``time_s`` after navigation start, or NaN
    while the gait is not yet estimated."""
    g = nav.gait
    if not g.ready or time_s < 0:
        return (math.nan, math.nan)
    rate = nav.rate_hz
    w = nav.cfg.zupt.sigma_mps
    t_stride, t_stance = g.stride_period_s, g.stance_s
    var_par = (2.0 - t_stride / 4.0) * t_stride * w * w / (t_stance * rate) * time_s
    arw = nav.cfg.imu.arw_rad_per_sqrt_s
    v = g.mean_speed_mps
    var_perp = var_par + arw * arw * v * v * time_s**3 / 3.0
    return (math.sqrt(max(var_par, 0.0)), math.sqrt(max(var_perp, 0.0)))
