"""Datasheet units to SI, in one place.

Every conversion the project needs happens here, once, at the configuration boundary.
Inside the numerical core all quantities are SI: rad, rad/s, m, m/s, m/s^2, s, Hz.
Noise densities are continuous-time white-noise densities:

- angle random walk (ARW), rad/sqrt(s)          (datasheets: deg/sqrt(h))
- velocity random walk (VRW), (m/s)/sqrt(s)     (datasheets: mg/sqrt(Hz), or m/s/sqrt(h))
- bias instability: rad/s (gyro), m/s^2 (accel) (datasheets: deg/h, micro-g)
"""

from __future__ import annotations

import math

STANDARD_GRAVITY_M_S2 = 9.80665
DEG_TO_RAD = math.pi / 180.0
RAD_TO_DEG = 180.0 / math.pi
SECONDS_PER_HOUR = 3600.0


def deg_to_rad(angle_deg: float) -> float:
    """Degrees to radians."""
    return angle_deg * DEG_TO_RAD


def arw_deg_per_sqrt_h_to_rad_per_sqrt_s(arw_deg_per_sqrt_h: float) -> float:
    """Angle random walk, deg/sqrt(h) -> rad/sqrt(s) (1 deg/sqrt(h) = 2.909e-4 rad/sqrt(s))."""
    return arw_deg_per_sqrt_h * DEG_TO_RAD / math.sqrt(SECONDS_PER_HOUR)


def arw_rad_per_sqrt_s_to_deg_per_sqrt_h(arw_rad_per_sqrt_s: float) -> float:
    """Angle random walk, rad/sqrt(s) -> deg/sqrt(h)."""
    return arw_rad_per_sqrt_s * RAD_TO_DEG * math.sqrt(SECONDS_PER_HOUR)


def vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(vrw_mg_per_sqrt_hz: float) -> float:
    """Velocity random walk, mg/sqrt(Hz) -> (m/s)/sqrt(s).

    An accelerometer noise density of 1 mg/sqrt(Hz) is 9.80665e-3 (m/s^2)*sqrt(s), which is the
    same quantity as (m/s)/sqrt(s).
    """
    return vrw_mg_per_sqrt_hz * 1e-3 * STANDARD_GRAVITY_M_S2


def vrw_m_s_per_sqrt_h_to_m_s_per_sqrt_s(vrw_m_s_per_sqrt_h: float) -> float:
    """Velocity random walk, (m/s)/sqrt(h) -> (m/s)/sqrt(s)."""
    return vrw_m_s_per_sqrt_h / math.sqrt(SECONDS_PER_HOUR)


def gyro_bias_deg_per_h_to_rad_per_s(bias_deg_per_h: float) -> float:
    """Gyro bias (instability), deg/h -> rad/s."""
    return bias_deg_per_h * DEG_TO_RAD / SECONDS_PER_HOUR


def accel_bias_micro_g_to_m_s2(bias_micro_g: float) -> float:
    """Accelerometer bias (instability), micro-g -> m/s^2."""
    return bias_micro_g * 1e-6 * STANDARD_GRAVITY_M_S2


def noise_density_to_sample_sigma(density_per_sqrt_s: float, rate_hz: float) -> float:
    """Standard deviation of one sample of white noise of a given density at a sample rate.

    sigma_sample = density * sqrt(rate). E.g. ARW rad/sqrt(s) -> gyro sample sigma rad/s.
    """
    return density_per_sqrt_s * math.sqrt(rate_hz)
