"""kalman + ekf: the error-state model, the Joseph update, and the filter's covariance.

Specification:
- the structured velocity update equals the general Joseph update and the textbook
  P - K H P form, and keeps P symmetric positive semi-definite;
- the EKF's covariance equals an independent covariance-only propagation of the same linear model
  (Phi = I + A dt built here from scratch, standard-form updates), for 9 and 15 states;
- the filter corrects the nominal state with the error estimate (ZUPT drives velocity to ~0).
"""

import numpy as np
import pytest

from zupt_ros.core import kalman
from zupt_ros.core.ekf import ZuptEkf
from zupt_ros.core.sim import ImuNoise, simulate_walk
from zupt_ros.core.so3 import dcm_to_quaternion


def _spd(n, seed):
    a = np.random.default_rng(seed).normal(size=(n, n))
    return a @ a.T + n * np.eye(n) * 1e-3


def test_structured_velocity_update_equals_the_general_joseph_update():
    for n in (9, 15):
        p = _spd(n, n)
        y = np.array([0.1, -0.2, 0.05])
        h = np.zeros((3, n))
        h[:, 3:6] = np.eye(3)
        dx1, p1, nis1 = kalman.velocity_update(p, y, 0.01**2)
        dx2, p2, nis2 = kalman.joseph_update(p, h, np.eye(3) * 0.01**2, y)
        assert np.allclose(dx1, dx2, rtol=1e-10, atol=1e-14)
        assert np.allclose(p1, p2, rtol=1e-9, atol=1e-14)
        assert nis1 == pytest.approx(nis2, rel=1e-10)
        # textbook form P - K H P
        s = h @ p @ h.T + np.eye(3) * 1e-4
        k = p @ h.T @ np.linalg.inv(s)
        assert np.allclose(p1, p - k @ h @ p, rtol=1e-8, atol=1e-12)
        assert np.array_equal(p1, p1.T)
        assert np.linalg.eigvalsh(p1).min() > -1e-12


def test_velocity_update_of_a_degenerate_covariance_is_the_general_joseph_update():
    """An indefinite velocity block (a diverged filter) gives no math error: the structured
    update hands over to the general Joseph form."""
    p = np.eye(15) * 1e-3
    p[3:6, 3:6] = [[1.0, 1.0000001, 0.0], [1.0000001, 1.0, 0.0], [0.0, 0.0, 1.0]]
    h = np.zeros((3, 15))
    h[:, 3:6] = np.eye(3)
    y = np.array([0.1, -0.2, 0.05])
    dx1, p1, nis1 = kalman.velocity_update(p, y, 1e-8)
    dx2, p2, nis2 = kalman.joseph_update(p, h, np.eye(3) * 1e-8, y)
    assert np.array_equal(dx1, dx2) and np.array_equal(p1, p2) and nis1 == nis2


def test_transition_matrix_blocks():
    f = np.array([1.0, -2.0, -9.8])
    c = np.eye(3)
    phi = kalman.transition_matrix(f, c, 0.01, 15)
    skew_f = np.array([[0, -f[2], f[1]], [f[2], 0, -f[0]], [-f[1], f[0], 0]])
    assert np.allclose(phi[3:6, 0:3], -skew_f * 0.01)
    assert np.allclose(phi[6:9, 3:6], np.eye(3) * 0.01)
    assert np.allclose(phi[0:3, 9:12], -c * 0.01)
    assert np.allclose(phi[3:6, 12:15], -c * 0.01)
    assert np.allclose(np.diag(phi), 1.0)


def test_process_noise_is_density_squared_times_dt():
    q = kalman.process_noise(0.01, 2e-4, 3e-3, 15, 1e-5, 2e-4)
    assert np.allclose(np.diag(q), np.array([4e-8] * 3 + [9e-6] * 3 + [0] * 3 + [1e-10] * 3
                                            + [4e-8] * 3) * 0.01)


def _independent_model(n, f_nav, c_bn, dt, arw, vrw, bg_rw, ba_rw):
    """Phi and Q of the documented model, written out here independently of `kalman`."""
    a = np.zeros((n, n))
    fx, fy, fz = f_nav
    a[3:6, 0:3] = -np.array([[0, -fz, fy], [fz, 0, -fx], [-fy, fx, 0]])
    a[6:9, 3:6] = np.eye(3)
    qc = np.zeros(n)
    qc[0:3], qc[3:6] = arw**2, vrw**2
    if n == 15:
        a[0:3, 9:12] = -c_bn
        a[3:6, 12:15] = -c_bn
        qc[9:12], qc[12:15] = bg_rw**2, ba_rw**2
    return np.eye(n) + a * dt, np.diag(qc) * dt


@pytest.mark.parametrize("n_states", [9, 15])
def test_ekf_covariance_equals_an_independent_covariance_propagation(n_states):
    arw, vrw, w_zupt, bg_rw, ba_rw = 3e-4, 2e-3, 0.01, 1e-5, 1e-4
    walk = simulate_walk(n_strides=6, rate_hz=200.0, noise=ImuNoise(arw, vrw), seed=4,
                         path="loop")
    ekf = ZuptEkf(n_states=n_states, arw_rad_per_sqrt_s=arw, vrw_m_s_per_sqrt_s=vrw,
                  zupt_sigma_mps=w_zupt, gyro_bias_rw_rad_s_per_sqrt_s=bg_rw,
                  accel_bias_rw_m_s2_per_sqrt_s=ba_rw)
    p0 = np.diag(np.r_[[1e-6, 1e-6, 1e-8], [1e-4] * 3, [0.0] * 3, [1e-8] * (n_states - 9)])
    k0 = 10
    ekf.initialize(walk.attitude_q_wxyz[k0], 9.80665, walk.gyro_rad_s[k0], walk.accel_m_s2[k0],
                   p0)
    p = p0.copy()
    h = np.zeros((3, n_states))
    h[:, 3:6] = np.eye(3)
    worst = 0.0
    for k in range(k0 + 1, len(walk.t_s)):
        dt = walk.t_s[k] - walk.t_s[k - 1]
        ekf.propagate(dt, walk.gyro_rad_s[k].tolist(), walk.accel_m_s2[k].tolist())
        phi, q = _independent_model(n_states, ekf.last_specific_force_nav_m_s2, ekf.c_bn, dt,
                                    arw, vrw, bg_rw, ba_rw)
        p = phi @ p @ phi.T + q
        if walk.stance[k]:
            ekf.zero_velocity_update()
            s = h @ p @ h.T + np.eye(3) * w_zupt**2
            gain = p @ h.T @ np.linalg.inv(s)
            p = (np.eye(n_states) - gain @ h) @ p
            p = 0.5 * (p + p.T)
        scale = np.sqrt(np.outer(np.diag(p), np.diag(p))) + 1e-30
        worst = max(worst, float(np.max(np.abs(ekf.cov - p) / scale)))
    assert worst < 1e-7
    # and the result is a proper covariance
    assert np.linalg.eigvalsh(ekf.cov).min() > -1e-15 * np.abs(ekf.cov).max()


def test_zupt_feeds_the_error_back_into_the_nominal_state():
    ekf = ZuptEkf(n_states=9, arw_rad_per_sqrt_s=1e-4, vrw_m_s_per_sqrt_s=1e-3,
                  zupt_sigma_mps=0.01)
    c = np.eye(3)
    ekf.initialize(dcm_to_quaternion(c), 9.81, [0, 0, 0], [0, 0, -9.81],
                   np.diag([1e-4] * 3 + [1.0] * 3 + [0.0] * 3), velocity_mps=[0.3, -0.2, 0.1])
    for _ in range(50):
        ekf.propagate(0.01, [0.0, 0.0, 0.0], [0.0, 0.0, -9.81])
        ekf.zero_velocity_update()
    assert np.abs(ekf.v).max() < 1e-3
    assert ekf.cov[3, 3] < 1e-4
