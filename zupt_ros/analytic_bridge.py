"""Per-sample uncertainty along and across the walking direction: filter and analytic.

Works on floats (one sample, `Navigator.push`) and on arrays (`Navigator.run`) alike.
"""

from __future__ import annotations

import numpy as np


def directional_sigmas(p_nn, p_ne, p_ee, dir_n, dir_e):
    """Filter sigma along (par) and across (perp) a horizontal unit direction (NED), m."""
    var_par = dir_n * dir_n * p_nn + 2.0 * dir_n * dir_e * p_ne + dir_e * dir_e * p_ee
    var_perp = dir_e * dir_e * p_nn - 2.0 * dir_n * dir_e * p_ne + dir_n * dir_n * p_ee
    return np.sqrt(np.maximum(var_par, 0.0)), np.sqrt(np.maximum(var_perp, 0.0))


def analytic_sigmas(time_s, stride_period_s, stance_s, rate_hz, zupt_sigma_mps,
                    arw_rad_per_sqrt_s, mean_speed_mps):
    """Eqs. (11) and (12) as published, s_N read as the mean speed (m/s); NaN where the gait
    is not yet estimated (NaN inputs) or before navigation started (time_s < 0)."""
    var_par = ((2.0 - stride_period_s / 4.0) * stride_period_s * zupt_sigma_mps**2
               / (stance_s * rate_hz) * time_s)
    var_perp = var_par + arw_rad_per_sqrt_s**2 * mean_speed_mps**2 * time_s**3 / 3.0
    valid = time_s >= 0
    return (np.where(valid, np.sqrt(np.abs(var_par)), np.nan),
            np.where(valid, np.sqrt(np.abs(var_perp)), np.nan))
