"""Filter uncertainty along and across the walking direction (floats or arrays alike)."""

from __future__ import annotations

import math

import numpy as np


def directional_sigmas(p_nn, p_ne, p_ee, dir_n, dir_e):
    """Filter sigma along (par) and across (perp) a horizontal unit direction (NED), m."""
    var_par = dir_n * dir_n * p_nn + 2.0 * dir_n * dir_e * p_ne + dir_e * dir_e * p_ee
    var_perp = dir_e * dir_e * p_nn - 2.0 * dir_n * dir_e * p_ne + dir_n * dir_n * p_ee
    if isinstance(var_par, float):
        return math.sqrt(max(var_par, 0.0)), math.sqrt(max(var_perp, 0.0))
    return np.sqrt(np.maximum(var_par, 0.0)), np.sqrt(np.maximum(var_perp, 0.0))
