"""units: datasheet values convert to SI once, with the factors every INS text uses."""

import math

import pytest

from zupt_ros.core import units


def test_arw_one_degree_per_root_hour_is_2_909e_4_rad_per_root_second():
    assert units.arw_deg_per_sqrt_h_to_rad_per_sqrt_s(1.0) == pytest.approx(2.908882e-4, rel=1e-6)


def test_arw_round_trip():
    for arw in (0.01, 0.21, 10.0):
        rad = units.arw_deg_per_sqrt_h_to_rad_per_sqrt_s(arw)
        assert units.arw_rad_per_sqrt_s_to_deg_per_sqrt_h(rad) == pytest.approx(arw, rel=1e-12)


def test_vrw_mg_per_root_hz_uses_standard_gravity():
    # 0.14 mg/sqrt(Hz) (VN-200) = 1.373e-3 (m/s)/sqrt(s)
    assert units.vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(0.14) == pytest.approx(0.14e-3 * 9.80665)


def test_vrw_per_root_hour():
    assert units.vrw_m_s_per_sqrt_h_to_m_s_per_sqrt_s(0.06) == pytest.approx(0.001)


def test_bias_units():
    assert units.gyro_bias_deg_per_h_to_rad_per_s(3600.0) == pytest.approx(math.pi / 180)
    assert units.accel_bias_micro_g_to_m_s2(1e6) == pytest.approx(9.80665)


def test_sample_sigma_from_density():
    # white noise of density d sampled at f Hz has per-sample sigma d * sqrt(f)
    assert units.noise_density_to_sample_sigma(0.001, 400.0) == pytest.approx(0.02)
