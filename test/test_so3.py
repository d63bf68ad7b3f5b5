"""so3: rotation helpers are exact, orthonormal and mutually consistent."""

import numpy as np
import pytest

from zupt_ros.core import so3


def _random_rotvecs(n, scale, seed=0):
    return np.random.default_rng(seed).normal(size=(n, 3)) * scale


def test_exp_map_is_orthonormal_and_matches_axis_angle():
    for r in _random_rotvecs(50, 2.0):
        c = so3.exp_so3(r)
        assert np.allclose(c @ c.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(c) == pytest.approx(1.0)
        assert np.allclose(c @ r, r, atol=1e-12)  # the axis is fixed
        angle = np.linalg.norm(r)
        assert np.arccos(np.clip((np.trace(c) - 1) / 2, -1, 1)) == pytest.approx(
            min(angle % (2 * np.pi), 2 * np.pi - angle % (2 * np.pi)), abs=1e-9)


def test_exp_map_small_angles_use_the_series_without_loss():
    r = np.array([1e-9, -2e-9, 3e-9])
    assert np.allclose(so3.exp_so3(r), np.eye(3) + so3.skew(r), atol=1e-17)


def test_skew_is_the_cross_product():
    a, b = np.array([1.0, 2.0, 3.0]), np.array([-0.5, 0.3, 2.0])
    assert np.allclose(so3.skew(a) @ b, np.cross(a, b))


def test_euler_round_trip_and_convention():
    for roll, pitch, yaw in [(0.1, -0.2, 0.3), (-2.0, 1.2, -3.0), (0.0, 0.0, 1.0)]:
        c = so3.euler_to_dcm(roll, pitch, yaw)
        assert np.allclose(so3.dcm_to_euler(c), [roll, pitch, yaw])
    # yaw 90 deg turns body x (forward) to east in NED
    assert np.allclose(so3.euler_to_dcm(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_quaternion_round_trip_vectorised():
    cs = np.stack([so3.exp_so3(r) for r in _random_rotvecs(500, 3.0, seed=1)])
    q = so3.dcm_to_quaternion(cs)
    assert q.shape == (500, 4)
    assert np.all(q[:, 0] >= 0)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(so3.quaternion_to_dcm(q), cs, atol=1e-13)


def test_orthonormalize_repairs_a_perturbed_matrix():
    c = so3.exp_so3([0.3, -0.2, 0.1]) + 1e-6 * np.random.default_rng(2).normal(size=(3, 3))
    r = so3.orthonormalize(c)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-14)
    assert np.abs(r - c).max() < 1e-5
