"""sim: simulated foot-IMU walks with exact truth, reproducible seeds and honest noise."""

import math

import numpy as np
import pytest

from zupt_ros.core import sim
from zupt_ros.core.so3 import quaternion_to_dcm


def _walk(**kw):
    kw.setdefault("rate_hz", 400.0)
    return sim.simulate_walk(n_strides=kw.pop("n_strides", 6), **kw)


def test_truth_velocity_is_the_derivative_of_truth_position():
    w = _walk(path="loop", n_strides=12)
    dt = 1.0 / w.rate_hz
    dp = np.diff(w.position_m, axis=0)
    trapezoid = 0.5 * (w.velocity_mps[1:] + w.velocity_mps[:-1]) * dt
    assert np.abs(dp - trapezoid).max() < 1e-5


def test_foot_is_exactly_still_during_stance_and_moves_in_swing():
    w = _walk()
    assert np.all(w.velocity_mps[w.stance] == 0.0)
    assert np.all(np.linalg.norm(w.velocity_mps[~w.stance], axis=1)[1:-1] > 0)
    # about half of each 1.1 s cycle is stance by default
    assert 0.5 < w.stance.mean() < 0.7


def test_specific_force_at_rest_is_gravity_up_in_any_mounting():
    w = _walk(mounting_rpy_rad=(0.4, -0.3, 1.0))
    c = quaternion_to_dcm(w.attitude_q_wxyz[0])
    f_nav = c @ w.accel_m_s2[0]
    assert np.allclose(f_nav, [0.0, 0.0, -9.80665], atol=1e-12)
    assert np.allclose(w.gyro_rad_s[w.stance], 0.0, atol=1e-12)


def test_gyro_integrates_to_the_truth_attitude():
    w = _walk(path="loop", n_strides=8, mounting_rpy_rad=(0.1, 0.2, 0.3))
    c = quaternion_to_dcm(w.attitude_q_wxyz)
    dt = 1.0 / w.rate_hz
    # relative rotation over one step equals exp(mean body rate * dt) to second order
    rel = np.einsum("nji,njk->nik", c[:-1], c[1:])
    omega_mean = 0.5 * (w.gyro_rad_s[1:] + w.gyro_rad_s[:-1]) * dt
    skew_part = 0.5 * (rel - np.transpose(rel, (0, 2, 1)))
    approx = np.stack([skew_part[:, 2, 1], skew_part[:, 0, 2], skew_part[:, 1, 0]], axis=1)
    assert np.abs(approx - omega_mean).max() < 1e-5


def test_loop_closes_and_straight_walk_heads_north():
    loop = _walk(path="loop", n_strides=16)
    assert np.allclose(loop.position_m[-1], 0.0, atol=1e-12)
    assert loop.distance_m() == pytest.approx(16 * 1.4, rel=1e-6)
    straight = _walk(n_strides=5)
    assert straight.position_m[-1, 0] == pytest.approx(5 * 1.4)
    assert straight.position_m[-1, 1] == 0.0


def test_noise_has_the_datasheet_density_and_seeds_reproduce():
    noise = sim.ImuNoise(arw_rad_per_sqrt_s=1e-3, vrw_m_s_per_sqrt_s=2e-3)
    a = _walk(noise=noise, seed=7, n_strides=20)
    b = _walk(noise=noise, seed=7, n_strides=20)
    clean = _walk(n_strides=20)
    assert np.array_equal(a.gyro_rad_s, b.gyro_rad_s)
    gyro_err = (a.gyro_rad_s - clean.gyro_rad_s).ravel()
    accel_err = (a.accel_m_s2 - clean.accel_m_s2).ravel()
    # per-sample sigma = density * sqrt(rate); 3 x ~10^4 samples give < 2 % sampling error
    assert gyro_err.std() == pytest.approx(1e-3 * math.sqrt(400), rel=0.03)
    assert accel_err.std() == pytest.approx(2e-3 * math.sqrt(400), rel=0.03)
    c = _walk(noise=noise, seed=8, n_strides=20)
    assert not np.array_equal(a.gyro_rad_s, c.gyro_rad_s)


def test_biases_are_added():
    noise = sim.ImuNoise(gyro_bias_rad_s=(0.01, 0.0, 0.0), accel_bias_m_s2=(0.0, 0.05, 0.0))
    a, clean = _walk(noise=noise), _walk()
    assert np.allclose(a.gyro_rad_s - clean.gyro_rad_s, [0.01, 0.0, 0.0])
    assert np.allclose(a.accel_m_s2 - clean.accel_m_s2, [0.0, 0.05, 0.0])


def test_gait_cycle_profile_is_one_cycle_starting_in_stance():
    gait = sim.GaitSpec()
    t, f, stance = sim.gait_cycle_profile(100.0, gait)
    assert len(t) == 110 and f.shape == (110, 3)
    assert stance[0] and not stance[-1]
    assert stance.sum() == pytest.approx(gait.stance_s * 100, abs=1)
    assert np.allclose(f[stance], [0.0, 0.0, -9.80665])


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="stance_s"):
        sim.simulate_walk(10, gait=sim.GaitSpec(stride_period_s=1.0, stance_s=1.2))
    with pytest.raises(ValueError, match="path"):
        sim.simulate_walk(10, path="zigzag")
    with pytest.raises(ValueError, match="duration_s or n_strides"):
        sim.simulate_walk()


def test_walk_is_written_as_a_real_ros2_bag_with_truth(tmp_path):
    from zupt_ros.io import bagio

    w = _walk(rate_hz=100.0, n_strides=3, noise=sim.ImuNoise(1e-4, 1e-3))
    bag = tmp_path / "walk"
    truth = tmp_path / "truth.csv"
    bagio.write_walk_bag(w, bag, truth, stamp_offset_s=1000.0)
    rec = bagio.read_imu_bag(bag)
    assert np.allclose(rec.t_s, w.t_s + 1000.0, atol=1e-9)
    assert np.array_equal(rec.gyro_rad_s, w.gyro_rad_s)
    assert np.array_equal(rec.accel_m_s2, w.accel_m_s2)
    table = np.loadtxt(truth, delimiter=",", skiprows=1)
    assert table.shape == (len(w.t_s), 12)
    assert np.allclose(table[:, 1:4], w.position_m, atol=1e-9)
