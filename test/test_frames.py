"""Specification of zupt_ros.ros.frames: NED (navigator) <-> ENU (ROS topics), done once.

x_enu = y_ned, y_enu = x_ned, z_enu = -z_ned; covariances R P R^T; attitude R C_bn; the
6x6 ROS pose covariance (x, y, z, rot x, rot y, rot z) from the navigator's error state.
Every function takes one sample or a stack (leading axes); stacks equal one by one.
"""

import math

import numpy as np
import pytest

from zupt_ros.core.config import NavConfig
from zupt_ros.core.pipeline import Navigator
from zupt_ros.core.sim import simulate_walk
from zupt_ros.core.so3 import euler_to_dcm, exp_so3, quaternion_to_dcm, skew
from zupt_ros.ros import frames

RNG = np.random.default_rng(20240611)


def _random_spd(n, rng):
    a = rng.normal(size=(n, n))
    return a @ a.T + 1e-3 * np.eye(n)


def _random_rotation(rng):
    return euler_to_dcm(*rng.uniform(-math.pi, math.pi, 3) * np.array([1.0, 0.5, 1.0]))


def test_rotation_is_proper_and_its_own_inverse():
    """R is orthogonal with det +1 (ENU and NED are both right-handed) and R = R^-1."""
    r = frames.R_NED_TO_ENU
    np.testing.assert_array_equal(r @ r, np.eye(3))
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_array_equal(frames.R_ENU_TO_NED, r)


def test_vector_mapping_and_round_trip():
    """(north, east, down) -> (east, north, up), element-wise, and back exactly; (N, 3) too."""
    v = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(frames.ned_to_enu_vector(v), [2.0, 1.0, -3.0])
    many = RNG.normal(size=(50, 3))
    np.testing.assert_array_equal(frames.enu_to_ned_vector(frames.ned_to_enu_vector(many)), many)


def test_walker_heading_north_in_ned_moves_along_plus_y_in_enu():
    """The navigator's track of a simulated walk north ends at +y (north) in ENU, x ~ 0."""
    walk = simulate_walk(n_strides=6, rate_hz=100.0, heading_rad=0.0)
    res = Navigator(NavConfig()).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    end_enu = frames.ned_to_enu_vector(res.position[-1])
    assert end_enu[1] == pytest.approx(6 * walk.gait.stride_length_m, rel=0.02)
    assert abs(end_enu[0]) < 0.05
    assert abs(end_enu[2]) < 0.05


def test_covariance_round_trip_and_stays_spd():
    """R P R^T keeps symmetry and positive definiteness; its inverse gives P back."""
    for _ in range(20):
        p = _random_spd(3, RNG)
        q = frames.ned_to_enu_covariance(p)
        np.testing.assert_allclose(q, q.T, atol=0)
        assert np.all(np.linalg.eigvalsh(q) > 0)
        np.testing.assert_allclose(frames.enu_to_ned_covariance(q), p, rtol=0, atol=1e-15)


def test_covariance_swaps_north_east_variances():
    """A variance of 4 m^2 north and 1 m^2 east becomes 1 m^2 on ENU x and 4 m^2 on ENU y."""
    q = frames.ned_to_enu_covariance(np.diag([4.0, 1.0, 9.0]))
    np.testing.assert_array_equal(q, np.diag([1.0, 4.0, 9.0]))


def test_quaternion_of_ned_aligned_sensor_is_180_deg_about_ne_diagonal():
    """A sensor whose axes are north, east, down (C_bn = I) has, in ENU, the rotation that maps
    x->y, y->x, z->-z: 180 deg about (1, 1, 0)/sqrt(2), i.e. (x, y, z, w) = (s, s, 0, 0)."""
    q = frames.c_bn_to_enu_quaternion_xyzw(np.eye(3))
    s = math.sqrt(0.5)
    np.testing.assert_allclose(q, [s, s, 0.0, 0.0], atol=1e-15)


def test_quaternion_of_flu_sensor_facing_east_is_identity():
    """A REP-103 body (x forward, y left, z up) facing east is aligned with ENU: q = (0,0,0,1).
    In NED its axes are east, north, up: C_bn = R itself."""
    q = frames.c_bn_to_enu_quaternion_xyzw(frames.R_NED_TO_ENU)
    np.testing.assert_allclose(q, [0.0, 0.0, 0.0, 1.0], atol=1e-15)


def test_quaternion_yaw_convention():
    """A level NED-style sensor with yaw psi (clockwise from north, seen from above) has its
    x axis at ENU heading 90 deg - psi (counter-clockwise from east)."""
    for yaw_deg in (0.0, 30.0, 90.0, -120.0):
        q = frames.c_bn_to_enu_quaternion_xyzw(euler_to_dcm(0.0, 0.0, math.radians(yaw_deg)))
        x, y, z, w = q
        c_b_enu = quaternion_to_dcm(np.array([w, x, y, z]))
        x_axis = c_b_enu[:, 0]
        heading_enu_deg = math.degrees(math.atan2(x_axis[1], x_axis[0]))
        assert heading_enu_deg == pytest.approx((90.0 - yaw_deg + 180.0) % 360.0 - 180.0)
        assert x_axis[2] == pytest.approx(0.0, abs=1e-15)


def test_quaternion_round_trip_and_unit_norm():
    """C_bn -> (x, y, z, w) -> C_bn is exact to rounding and the quaternion has norm 1, w >= 0."""
    for _ in range(50):
        c = _random_rotation(RNG)
        q = frames.c_bn_to_enu_quaternion_xyzw(c)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
        assert q[3] >= 0.0
        np.testing.assert_allclose(frames.enu_quaternion_xyzw_to_c_bn(q), c, atol=1e-13)


def test_quaternion_rotates_body_vectors_into_enu():
    """The ROS quaternion maps a body vector to ENU as R (C_bn v): same direction both ways."""
    c = _random_rotation(RNG)
    v_body = RNG.normal(size=3)
    x, y, z, w = frames.c_bn_to_enu_quaternion_xyzw(c)
    via_q = quaternion_to_dcm(np.array([w, x, y, z])) @ v_body
    np.testing.assert_allclose(via_q, frames.ned_to_enu_vector(c @ v_body), atol=1e-13)


def test_pose_covariance_layout_and_cross_terms():
    """Pose 6x6 = [[R P_pp R^T, R P_pphi R^T], [R P_phip R^T, R P_phiphi R^T]] from the 9-state
    covariance (phi 0:3, v 3:6, p 6:9); velocity terms do not enter."""
    p9 = _random_spd(9, RNG)
    out = frames.pose_covariance_enu(p9)
    r = frames.R_NED_TO_ENU
    np.testing.assert_allclose(out[0:3, 0:3], r @ p9[6:9, 6:9] @ r.T, atol=1e-14)
    np.testing.assert_allclose(out[3:6, 3:6], r @ p9[0:3, 0:3] @ r.T, atol=1e-14)
    np.testing.assert_allclose(out[0:3, 3:6], r @ p9[6:9, 0:3] @ r.T, atol=1e-14)
    np.testing.assert_allclose(out[3:6, 0:3], out[0:3, 3:6].T, atol=0)
    assert out[0, 0] == pytest.approx(p9[7, 7])  # ENU x = NED east
    assert out[5, 5] == pytest.approx(p9[2, 2])  # rot z = -(rot down): same variance


def test_pose_covariance_of_15_state_filter_and_spd():
    """The 15-state covariance (biases after position) gives the same 6x6, SPD."""
    p15 = _random_spd(15, RNG)
    out = frames.pose_covariance_enu(p15)
    np.testing.assert_allclose(out, frames.pose_covariance_enu(p15[:9, :9]), atol=1e-14)
    assert np.all(np.linalg.eigvalsh(out) > 0)


def test_attitude_error_maps_as_a_world_frame_rotation_vector():
    """phi in NED with C_true = exp([phi x]) C_est equals, in ENU, the rotation vector R phi:
    R exp([phi x]) C = exp([(R phi) x]) R C, so the rot x/y/z of the ROS covariance are the
    components of R phi."""
    c = _random_rotation(RNG)
    phi = RNG.normal(size=3) * 0.1
    left = frames.R_NED_TO_ENU @ exp_so3(phi) @ c
    right = exp_so3(frames.ned_to_enu_vector(phi)) @ frames.R_NED_TO_ENU @ c
    np.testing.assert_allclose(left, right, atol=1e-14)


def test_body_velocity_and_its_covariance_match_monte_carlo():
    """Twist covariance in the body frame = first-order covariance of C_true^T v_true, checked
    against sampled errors (phi, dv) from the filter's joint covariance."""
    rng = np.random.default_rng(7)
    c = _random_rotation(rng)
    v = np.array([1.2, -0.4, 0.1])
    p9 = np.zeros((9, 9))
    a = rng.normal(size=(6, 6)) * 0.01
    p9[0:6, 0:6] = a @ a.T
    p9[6:9, 6:9] = np.eye(3)
    twist = frames.twist_covariance_body(p9, c, v, angular_rate_variance_rad2_s2=0.25)
    np.testing.assert_allclose(frames.body_velocity(c, v), c.T @ v)
    draws = rng.multivariate_normal(np.zeros(9), p9, size=20000)
    vb = np.array([(exp_so3(d[0:3]) @ c).T @ (v + d[3:6]) for d in draws])
    sample_cov = np.cov(vb.T)
    # Sampling error of a covariance entry ~ sqrt(P_ii P_jj / N): compare on that scale.
    scale = np.sqrt(np.outer(np.diag(sample_cov), np.diag(sample_cov)))
    assert np.max(np.abs(twist[0:3, 0:3] - sample_cov) / scale) < 5.0 / math.sqrt(len(draws))
    np.testing.assert_array_equal(twist[3:6, 3:6], 0.25 * np.eye(3))
    np.testing.assert_array_equal(twist[0:3, 3:6], np.zeros((3, 3)))
    assert np.all(np.linalg.eigvalsh(twist) > 0)


def test_twist_covariance_linear_block_formula():
    """dv_b = C^T (dv + [v x] phi): the linear block is J P J^T with that Jacobian."""
    c = _random_rotation(RNG)
    v = RNG.normal(size=3)
    p9 = _random_spd(9, RNG)
    j = np.hstack([c.T @ skew(v), c.T, np.zeros((3, 3))])
    twist = frames.twist_covariance_body(p9, c, v, 0.0)
    np.testing.assert_allclose(twist[0:3, 0:3], j @ p9 @ j.T, rtol=1e-12, atol=1e-13)


def test_analytic_covariance_walking_north_is_par_on_enu_y():
    """Walking north (NED (1, 0)): sigma_par lies along ENU y (north), sigma_perp along x."""
    c = frames.analytic_horizontal_covariance_enu(0.3, 0.1, (1.0, 0.0))
    np.testing.assert_allclose(c, np.diag([0.01, 0.09]), atol=1e-16)


def test_analytic_covariance_rotates_with_walking_direction():
    """For any heading, the ENU 2x2 has eigenvalues sigma_par^2, sigma_perp^2 with the larger
    eigenvector along the walking direction (east, north); SPD; direction need not be unit."""
    for heading in np.linspace(-math.pi, math.pi, 13):
        d_ne = (2.0 * math.cos(heading), 2.0 * math.sin(heading))
        c = frames.analytic_horizontal_covariance_enu(0.5, 0.2, d_ne)
        w, vecs = np.linalg.eigh(c)
        np.testing.assert_allclose(w, [0.04, 0.25], rtol=1e-12)
        along_en = np.array([math.sin(heading), math.cos(heading)])
        assert abs(vecs[:, 1] @ along_en) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(c, c.T, atol=0)


def test_analytic_covariance_rejects_zero_direction():
    """A zero walking direction is an error, not a silent NaN covariance."""
    with pytest.raises(ValueError, match='non-zero'):
        frames.analytic_horizontal_covariance_enu(0.1, 0.1, (0.0, 0.0))


def test_analytic_pose_covariance_keeps_z_and_rotation_of_filter_and_is_spd():
    """The analytic 6x6: horizontal block from eqs. (11)/(12), x/y cross terms zero, z and the
    rotation block copied from the filter; SPD."""
    pose = frames.pose_covariance_enu(_random_spd(9, RNG))
    out = frames.analytic_pose_covariance_enu(pose, 0.4, 0.7, (0.6, 0.8))
    np.testing.assert_allclose(out[0:2, 0:2],
                               frames.analytic_horizontal_covariance_enu(0.4, 0.7, (0.6, 0.8)))
    np.testing.assert_array_equal(out[2:6, 2:6], pose[2:6, 2:6])
    np.testing.assert_array_equal(out[0:2, 2:6], np.zeros((2, 4)))
    np.testing.assert_array_equal(out[2:6, 0:2], np.zeros((4, 2)))
    assert np.all(np.linalg.eigvalsh(out) > 0)


def test_quaternion_of_a_stack_equals_one_by_one():
    """(N, 3, 3) attitudes give the same (N, 4) quaternions as converting each matrix."""
    stack = np.array([_random_rotation(RNG) for _ in range(10)])
    many = frames.c_bn_to_enu_quaternion_xyzw(stack)
    one_by_one = np.array([frames.c_bn_to_enu_quaternion_xyzw(c) for c in stack])
    np.testing.assert_allclose(many, one_by_one, atol=1e-14)


def test_stacked_conversions_equal_one_by_one():
    """Stacks (leading axes) give what converting each sample gives (its plain-float path),
    bit for bit: vectors, attitude matrices and quaternions, 3x3 and pose covariances (9 and
    15 states), body velocity, twist covariance, analytic pose covariance (per-sample sigmas
    and directions), walking directions (a zero one gives zeros)."""
    rng = np.random.default_rng(11)
    n = 40
    for n_states in (9, 15):
        cov = np.array([_random_spd(n_states, rng) for _ in range(n)])
        c_bn = np.array([_random_rotation(rng) for _ in range(n)])
        v = rng.normal(size=(n, 3))
        dirs = rng.normal(size=(n, 2))
        s_par, s_perp = rng.uniform(0.01, 2, n), rng.uniform(0.01, 2, n)
        q = rng.normal(size=(n, 4))
        c_q = frames.c_bn_of_quaternion(q)
        np.testing.assert_array_equal(c_q, quaternion_to_dcm(q))
        enu_q = frames.attitude_wxyz_to_enu_quaternion_xyzw(q)
        d_enu = frames.walking_direction_enu(np.vstack([dirs[:-1], [0.0, 0.0]]))
        np.testing.assert_array_equal(d_enu[-1], [0.0, 0.0, 0.0])
        pose = frames.pose_covariance_enu(cov)
        twist = frames.twist_covariance_body(cov, c_bn, v, 2.5e-5)
        ana = frames.analytic_pose_covariance_enu(pose, s_par, s_perp, dirs)
        p3 = frames.ned_to_enu_covariance(cov[:, 6:9, 6:9])
        vb = frames.body_velocity(c_bn, v)
        assert pose.shape == (n, 6, 6) and twist.shape == (n, 6, 6) and ana.shape == (n, 6, 6)
        for k in range(n):
            np.testing.assert_array_equal(pose[k], frames.pose_covariance_enu(cov[k]))
            np.testing.assert_array_equal(p3[k], frames.ned_to_enu_covariance(cov[k, 6:9, 6:9]))
            np.testing.assert_array_equal(vb[k], frames.body_velocity(c_bn[k], v[k]))
            np.testing.assert_array_equal(twist[k], frames.twist_covariance_body(
                cov[k], c_bn[k], v[k], 2.5e-5))
            np.testing.assert_array_equal(ana[k], frames.analytic_pose_covariance_enu(
                pose[k], s_par[k], s_perp[k], dirs[k]))
            np.testing.assert_array_equal(c_q[k], frames.c_bn_of_quaternion(q[k]))
            np.testing.assert_array_equal(enu_q[k], frames.attitude_wxyz_to_enu_quaternion_xyzw(
                q[k]))
            if k < n - 1:
                np.testing.assert_array_equal(d_enu[k], frames.walking_direction_enu(dirs[k]))
                assert np.linalg.norm(d_enu[k]) == pytest.approx(1.0, rel=1e-15)
        np.testing.assert_array_equal(frames.ned_to_enu_vector(v.reshape(4, 10, 3)),
                                      [[frames.ned_to_enu_vector(x) for x in row]
                                       for row in v.reshape(4, 10, 3)])


def test_quaternion_from_attitude_quaternion_equals_the_matrix_route():
    """`attitude_wxyz_to_enu_quaternion_xyzw` (the navigator's (w, x, y, z) of C_bn, stacked or
    one) gives the same ROS (x, y, z, w), w >= 0, as `c_bn_to_enu_quaternion_xyzw` of C_bn."""
    rng = np.random.default_rng(12)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    many = frames.attitude_wxyz_to_enu_quaternion_xyzw(q)
    assert np.all(many[:, 3] >= 0)
    for k in range(q.shape[0]):
        want = frames.c_bn_to_enu_quaternion_xyzw(quaternion_to_dcm(q[k]))
        np.testing.assert_allclose(many[k], want, atol=1e-12)
        np.testing.assert_array_equal(frames.attitude_wxyz_to_enu_quaternion_xyzw(q[k]), many[k])


def test_stacked_analytic_covariance_rejects_any_zero_direction():
    """One zero walking direction in a stack is an error too."""
    dirs = np.array([[1.0, 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match='non-zero'):
        frames.analytic_horizontal_covariance_enu(np.ones(2), np.ones(2), dirs)
