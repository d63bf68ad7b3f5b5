"""ekf: the two error formulations, their models, and what makes the invariant one consistent.

Specification:
- the fast unrolled transition (`kalman.transition_matrix`, used by `ZuptEkf.propagate`) equals
  the reference `kalman.continuous_model` discretised by `kalman.discrete_model`;
- Phi is the Jacobian of the mechanisation: a finite-difference Jacobian of one propagation step
  of perturbed states agrees with it to first order (the residual shrinks as dt^2), for the
  standard errors and for the invariant errors on SE_2(3);
- the invariant filter keeps its covariance in NED coordinates: J Phi_xi J^-1 is the standard
  Phi (but for an O(dt^2) position-from-attitude entry) and J Q_xi J^T the standard Q;
- a ZUPT of the invariant filter cannot touch the direction of a rotation about gravity, for any
  estimate; the standard EKF's ZUPT does, and its heading sigma shrinks on a walk while the
  invariant filter's never decreases from one stance to the next;
- the gyro scale error's per-step heading noise takes the step's turn as the foot's rotation
  about the vertical between stances, for any mounting of the sensor (x up included): a roll
  of the foot about a horizontal axis is no turn;
- clipped gyro samples add rotation noise about the clipped body axis, growing with the length
  of the clipped run as (2k - 1) dt^2 W^2 / 3 (the per-sample model; the navigator now rebuilds
  clipped peaks instead and adds one noise per clip: body-axis variances rotated into NED).
- the stance velocity common to a stance (sigma s) adds s^2 T^2 per axis to the position
  covariance at the next stance, T the stride (at most 2 s), and changes nothing else;
- the invariant correction is the exact SE_2(3) exponential (exact left Jacobian): a pure
  re-expression of a rotation about the origin leaves v and p unchanged for corrections of
  up to 2 rad;
- the innovation gate: a ZUPT within it is the ordinary update; an impossible one is still
  made in full (same estimates) and only the position covariance grows (the unexplained
  velocity over the swing, then the heading kick's consider term as the track moves on); the
  position errors of successive impossible innovations add coherently (sum of their sigmas);
  on walks from the filter's own model it fires at its design rate, 1e-3; a stride with a
  rebuilt gyro clip whose touchdown is impossible books the heading part of the clip's unknown
  excess rotation as its kick (a consider term: same estimates), a consistent touchdown drops it;
- a large heading uncertainty (unobservable heading, e.g. the vertical gyro bias prior over
  hours): the horizontal position covariance covers the second moment of the position error
  through the exact rotation (radial (cos psi - 1) p, tangential sin psi p), drawn from the
  filter's own invariant belief, where the first-order covariance does not; the term is only
  added (never below first order) and leaves the estimates and every other entry unchanged.
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from zupt_ros.core import kalman
from zupt_ros.core.ekf import ZuptEkf, quaternion_to_dcm_tuple
from zupt_ros.core.kalman import ATT, BA, BG, POS, VEL
from zupt_ros.core.sim import ImuNoise, simulate_walk
from zupt_ros.core.so3 import dcm_to_quaternion, euler_to_dcm, exp_so3, skew

G = 9.80665


def _first_order(ekf):
    """The filter's covariance without the heading's exact-rotation consider term
    (`ZuptEkf._grow_heading_moment`): the first-order covariance the other terms are stated in."""
    cov = ekf.cov.copy()
    cov[6:8, 6:8] -= ekf.heading_rotation_covariance_m2
    return cov


def _ekf(n, formulation, **kw):
    args = dict(n_states=n, arw_rad_per_sqrt_s=3e-4, vrw_m_s_per_sqrt_s=2e-3,
                zupt_sigma_mps=0.01, gyro_bias_rw_rad_s_per_sqrt_s=1e-5,
                accel_bias_rw_m_s2_per_sqrt_s=1e-4, formulation=formulation)
    args.update(kw)
    return ZuptEkf(**args)


def _moving_state(rng):
    """A swing-like state: tilted, moving, away from the origin, with biases."""
    c = euler_to_dcm(0.3, -0.4, 1.1)
    return dict(q=dcm_to_quaternion(c), v=rng.normal(0, 1.0, 3), p=rng.normal(0, 20.0, 3),
                bg=rng.normal(0, 1e-3, 3), ba=rng.normal(0, 0.05, 3))


def _set(ekf, st, gyro, accel):
    ekf.initialize(st["q"], G, gyro, accel, np.eye(ekf.n) * 1e-6, position_m=st["p"],
                   velocity_mps=st["v"], gyro_bias_rad_s=st["bg"])
    ekf.ba = tuple(float(x) for x in st["ba"])
    ekf.initialize(st["q"], G, gyro, accel, np.eye(ekf.n) * 1e-6, position_m=st["p"],
                   velocity_mps=st["v"])  # again, so the stored previous sample uses ba


@pytest.mark.parametrize("n", [9, 15])
def test_fast_transition_equals_the_reference_blocks(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        f = rng.normal(0, 5, 3)
        c = exp_so3(rng.normal(0, 1, 3))
        phi_ref, q_ref = kalman.discrete_model(
            *kalman.continuous_model(n, "standard", c, f),
            kalman.noise_densities(n, 3e-4, 2e-3, 1e-5, 1e-4), 0.01)
        assert np.allclose(kalman.transition_matrix(f, c, 0.01, n), phi_ref, rtol=0,
                           atol=1e-15)
        assert np.allclose(kalman.process_noise(0.01, 3e-4, 2e-3, n, 1e-5, 1e-4), q_ref,
                           rtol=0, atol=1e-12 * q_ref.max())  # C C^T = I up to rounding
        # and the filter's own step writes that Phi
        ekf = _ekf(n, "standard")
        ekf.initialize(dcm_to_quaternion(c), G, [0, 0, 0], [0, 0, -G], np.zeros((n, n)))
        ekf.propagate(0.01, [0.0, 0.0, 0.0], (c.T @ f).tolist())
        phi_f, _ = kalman.discrete_model(*kalman.continuous_model(
            n, "standard", ekf.c_bn, ekf.last_specific_force_nav_m_s2),
            kalman.noise_densities(n, 0, 0), 0.01)
        assert np.allclose(ekf._phi, phi_f, rtol=0, atol=1e-15)


def _standard_error(truth: ZuptEkf, est: ZuptEkf) -> np.ndarray:
    """Truth minus estimate, attitude by C_true = (I + [phi x]) C_est (to first order)."""
    d = truth.c_bn @ est.c_bn.T
    phi = 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
    e = [phi, truth.v - est.v, truth.p - est.p]
    if est.n == 15:
        e += [np.array(truth.bg) - est.bg, np.array(truth.ba) - est.ba]
    return np.concatenate(e)


def _invariant_error(truth: ZuptEkf, est: ZuptEkf) -> np.ndarray:
    """dx = -xi with exp(dx) = X_true X_est^-1 (first order), and b_true - b_est."""
    d = truth.c_bn @ est.c_bn.T
    r = 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
    e = [r, truth.v - d @ est.v, truth.p - d @ est.p]
    if est.n == 15:
        e += [np.array(truth.bg) - est.bg, np.array(truth.ba) - est.ba]
    return np.concatenate(e)


def _perturbed(st, formulation, dx):
    """The state exp(dx) X (invariant) or X + dx (standard), with biases b + db."""
    out = dict(st)
    c = quaternion_to_dcm_tuple(st["q"])
    rot = exp_so3(dx[ATT])
    out["q"] = dcm_to_quaternion(rot @ c)
    if formulation == "invariant":
        out["v"] = rot @ st["v"] + dx[VEL]
        out["p"] = rot @ st["p"] + dx[POS]
    else:
        out["v"] = st["v"] + dx[VEL]
        out["p"] = st["p"] + dx[POS]
    if len(dx) == 15:
        out["bg"], out["ba"] = st["bg"] + dx[BG], st["ba"] + dx[BA]
    return out


def _fd_residual(formulation, dt, seed=3):
    rng = np.random.default_rng(seed)
    st = _moving_state(rng)
    gyro0, accel0 = rng.normal(0, 2, 3), np.array([1.0, -2.0, -G]) + rng.normal(0, 1, 3)
    gyro1, accel1 = gyro0 + rng.normal(0, 0.2, 3), accel0 + rng.normal(0, 0.5, 3)
    n, eps = 15, 1e-6
    errors = _invariant_error if formulation == "invariant" else _standard_error
    est = _ekf(n, formulation)
    _set(est, st, gyro0, accel0)
    est.propagate(dt, gyro1.tolist(), accel1.tolist())
    jac = np.empty((n, n))
    for i in range(n):
        dx = np.zeros(n)
        dx[i] = eps
        tru = _ekf(n, formulation)
        _set(tru, _perturbed(st, formulation, dx), gyro0, accel0)
        tru.propagate(dt, gyro1.tolist(), accel1.tolist())
        jac[:, i] = errors(tru, est) / eps
    if formulation == "invariant":
        phi, _ = kalman.discrete_model(*kalman.continuous_model(
            n, "invariant", est.c_bn, velocity_mps=est.v, position_m=est.p, gravity_m_s2=G),
            kalman.noise_densities(n, 0, 0), dt)
    else:
        phi, _ = kalman.discrete_model(*kalman.continuous_model(
            n, "standard", est.c_bn, est.last_specific_force_nav_m_s2),
            kalman.noise_densities(n, 0, 0), dt)
    return float(np.abs(jac - phi).max())


@pytest.mark.parametrize("formulation", ["standard", "invariant"])
def test_phi_is_the_first_order_jacobian_of_the_mechanisation(formulation):
    r1 = _fd_residual(formulation, 0.01)
    r2 = _fd_residual(formulation, 0.005)
    # first order in dt: the neglected terms, e.g. -[f x] dt^2 / 2 from attitude to position,
    # are of order 10 m/s^2 * dt^2; halving dt quarters them
    assert r1 < 20.0 * 0.01**2, r1
    assert 3.0 < r1 / r2 < 5.0, (r1, r2)


def test_invariant_model_in_ned_coordinates_is_the_standard_model():
    rng = np.random.default_rng(7)
    st = _moving_state(rng)
    ekf = _ekf(15, "invariant")
    _set(ekf, st, [0.1, 0.2, -0.3], [0.5, 1.0, -G])
    v0, p0 = ekf.v, ekf.p
    dt = 0.01
    ekf.propagate(dt, [0.2, 0.1, -0.2], [0.8, 1.5, -G + 0.5])
    qc = kalman.noise_densities(15, 3e-4, 2e-3, 1e-5, 1e-4)
    phi_xi, q_xi = kalman.discrete_model(*kalman.continuous_model(
        15, "invariant", ekf.c_bn, velocity_mps=ekf.v, position_m=ekf.p, gravity_m_s2=G), qc, dt)
    phi_std, q_std = kalman.discrete_model(*kalman.continuous_model(
        15, "standard", ekf.c_bn, ekf.last_specific_force_nav_m_s2), qc, dt)
    j1 = kalman._readout_jacobian(ekf.v, ekf.p, 15)
    j0_inv = np.linalg.inv(kalman._readout_jacobian(v0, p0, 15))
    mapped = j1 @ phi_xi @ j0_inv
    diff = mapped - phi_std
    # the only difference: position from attitude, -[(v1 - v0) x] dt / 2 = O(dt^2)
    assert np.allclose(diff[POS, ATT], -skew(ekf.v - v0) * dt / 2, atol=1e-12)
    diff[POS, ATT] = 0.0
    assert np.abs(diff).max() < 1e-12
    assert np.allclose(j1 @ q_xi @ j1.T, q_std, rtol=1e-9, atol=1e-20)
    # the readout and its inverse
    p_ned = np.cov(rng.normal(size=(15, 40)))
    assert np.allclose(kalman.invariant_to_ned(kalman.ned_to_invariant(p_ned, ekf.v, ekf.p),
                                               ekf.v, ekf.p), p_ned, atol=1e-12)


def _yaw_direction_ned(v, p, n=15):
    """A rotation about gravity in NED error coordinates: J (e_z, 0, 0, ...)."""
    return kalman._readout_jacobian(v, p, n)[:, 2]


@pytest.mark.parametrize("formulation", ["invariant", "standard"])
def test_a_zupt_observes_no_rotation_about_gravity_only_in_the_invariant_filter(formulation):
    """Information form: the update adds H^T R^-1 H in the coordinates of the filter's own
    linearisation. The yaw direction N (NED coordinates, at the estimate) is unobservable iff
    the information added along N is zero: N^T (P+^-1 - P-^-1) N = 0."""
    rng = np.random.default_rng(11)
    st = _moving_state(rng)
    st["v"] = np.array([0.05, -0.03, 0.02])  # a stance's small residual velocity
    ekf = _ekf(15, formulation)
    _set(ekf, st, [0, 0, 0], [0, 0, -G])
    a = rng.normal(size=(15, 15))
    ekf.cov = a @ a.T * 1e-3 + np.eye(15) * 1e-4
    n_before = _yaw_direction_ned(ekf.v, ekf.p)
    info_before = np.linalg.inv(ekf.cov)
    ekf.zero_velocity_update()
    n_after = _yaw_direction_ned(ekf.v, ekf.p)
    info_after = np.linalg.inv(_first_order(ekf))  # the update's own information
    gained = n_after @ info_after @ n_after - n_before @ info_before @ n_before
    scale = n_before @ info_before @ n_before
    if formulation == "invariant":
        assert abs(gained) < 1e-6 * scale
    else:
        assert gained > 1e-3 * scale


def _walk_heading_sigma(formulation, minutes=5.0, seed=2):
    cfg_arw, cfg_vrw = 1e-3, 3e-3
    walk = simulate_walk(minutes * 60, rate_hz=100.0, path="loop", seed=seed,
                         noise=ImuNoise(cfg_arw, cfg_vrw))
    ekf = _ekf(15, formulation, arw_rad_per_sqrt_s=cfg_arw, vrw_m_s_per_sqrt_s=cfg_vrw,
               zupt_sigma_mps=0.02)
    k0 = 50
    p0 = np.diag([1e-6, 1e-6, 0.0] + [4e-4] * 3 + [0.0] * 3 + [math.radians(0.03) ** 2] * 3
                 + [1e-4] * 3)
    ekf.initialize(walk.attitude_q_wxyz[k0], walk.gravity_m_s2, walk.gyro_rad_s[k0],
                   walk.accel_m_s2[k0], p0)
    stance_end = []
    for k in range(k0 + 1, len(walk.t_s)):
        ekf.propagate(walk.t_s[k] - walk.t_s[k - 1], walk.gyro_rad_s[k].tolist(),
                      walk.accel_m_s2[k].tolist())
        if walk.stance[k]:
            ekf.zero_velocity_update()
        if walk.stance[k - 1] and not walk.stance[k]:
            stance_end.append(math.sqrt(ekf.cov[2, 2]))
    return np.array(stance_end)


def test_heading_sigma_never_decreases_from_stance_to_stance_in_the_invariant_filter():
    inv = _walk_heading_sigma("invariant")
    std = _walk_heading_sigma("standard")
    assert len(inv) > 200
    assert np.all(np.diff(inv) >= -1e-12 * inv[1:])
    assert inv[-1] > 2.0 * inv[len(inv) // 10]  # and it grows (gyro noise, vertical bias)
    # the standard EKF gains heading information it does not have
    assert np.diff(std).min() < -1e-3 * std.max()
    assert std[-1] < 0.7 * inv[-1]


@pytest.mark.parametrize("formulation", ["invariant", "standard"])
def test_clipped_gyro_samples_add_rotation_noise_about_the_clipped_axis(formulation):
    w = math.radians(500.0)
    ekf = _ekf(15, formulation, gyro_clip_excess_rad_s=w)
    ref = _ekf(15, formulation, gyro_clip_excess_rad_s=w)
    c = euler_to_dcm(0.2, 0.1, 0.7)
    for e in (ekf, ref):
        e.initialize(dcm_to_quaternion(c), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
    dt = 0.01
    for k in range(1, 4):
        ekf.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G], clipped_gyro_axes=(False, True, False))
        ref.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
        added = ekf.cov - ref.cov  # at rest, the attitude block just accumulates the noise
        axis = ekf.c_bn[:, 1]  # the body y axis in NED
        expected = (k * dt) ** 2 * w**2 / 3.0  # the angle error's mean square after k samples
        assert axis @ added[ATT, ATT] @ axis == pytest.approx(expected, rel=0.02)
        assert np.allclose(added[ATT, ATT], np.outer(axis, axis) * expected,
                           atol=0.02 * expected)
    # a sample without clipping ends the run: the next clipped sample starts at k = 1 again
    ekf.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G], clipped_gyro_axes=(False, False, False))
    before = ekf.cov.copy()
    ekf.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G], clipped_gyro_axes=(True, False, False))
    ref2 = _ekf(15, formulation)
    ref2.initialize(ekf.q, G, [0, 0, 0], [0, 0, -G], before)
    ref2.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
    axis = ekf.c_bn[:, 0]
    assert axis @ (ekf.cov - ref2.cov)[ATT, ATT] @ axis == pytest.approx(dt**2 * w**2 / 3,
                                                                          rel=0.02)


def _stance_zupts(ekf, n_samples, dt):
    """NIS of ``n_samples`` consecutive stance samples (NaN where a ZUPT was decimated)."""
    out = []
    for _ in range(n_samples):
        ekf.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
        out.append(ekf.zero_velocity_update())
    return np.array(out)


@pytest.mark.parametrize("rate_hz, every", [(100.0, 2), (400.0, 8), (50.0, 1)])
def test_correlated_zupts_are_decimated_to_one_per_correlation_time(rate_hz, every):
    dt = 1.0 / rate_hz
    ekf = _ekf(15, "invariant", zupt_correlation_s=0.02, zupt_sigma_mps=0.05)
    ekf.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-4)
    nis = _stance_zupts(ekf, 3 * every + 1, dt)
    applied = np.flatnonzero(np.isfinite(nis))
    assert applied.tolist() == list(range(0, 3 * every + 1, every))
    # a step without a ZUPT (swing) ends the stance: the next stance starts with a ZUPT
    ekf.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
    assert np.isfinite(_stance_zupts(ekf, 1, dt)[0])
    # the information per second of stance does not depend on the rate: velocity variance
    # after 0.5 s of stance from a wide velocity prior is that of 0.5 s / tau ZUPTs of sigma w
    ekf = _ekf(15, "invariant", zupt_correlation_s=0.02, zupt_sigma_mps=0.05,
               vrw_m_s_per_sqrt_s=0.0)
    p0 = np.eye(15) * 1e-14
    p0[VEL, VEL] = np.eye(3)
    ekf.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], p0)
    _stance_zupts(ekf, int(round(0.5 * rate_hz)), dt)
    n_eff = 0.5 / max(0.02, dt)
    assert ekf.cov[5, 5] == pytest.approx(0.05**2 / n_eff, rel=0.15)


def test_each_stance_adds_heading_noise_for_the_steps_turn():
    s = 0.01
    ekf = _ekf(15, "invariant", gyro_scale_sigma=s)
    ref = _ekf(15, "invariant")
    for e in (ekf, ref):
        e.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
    turn = math.radians(90.0)
    dt = 0.01
    for e in (ekf, ref):
        for _ in range(100):  # a swing that turns by 90 deg about the vertical
            e.propagate(dt, [0.0, 0.0, turn], [0.0, 0.0, -G])
        e.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
        e.cov[BG, :] = e.cov[:, BG] = 0.0  # isolate the kick from the bias's heading drift
        before = e.cov[2, 2]
        e.zero_velocity_update()
        e.kick = e.cov[2, 2] - before
    assert ekf.kick - ref.kick == pytest.approx((s * turn) ** 2, rel=0.01)


def _swing_kick(mounting_dcm, axis_ned, angle_rad, s=0.01, dt=0.01):
    """Heading variance the scale error adds at the stance after a swing that rotates the foot
    by ``angle_rad`` about the NED unit vector ``axis_ned`` (foot still at both stances), the
    sensor mounted with C_bn = ``mounting_dcm`` at the first: the kick over a filter without
    the scale error."""
    kicks = []
    for var in (s, 0.0):
        e = _ekf(15, "invariant", gyro_scale_sigma=var)
        c = np.asarray(mounting_dcm, float)
        e.initialize(dcm_to_quaternion(c), G, [0, 0, 0], c.T @ [0, 0, -G], np.eye(15) * 1e-6)
        rate_n = np.asarray(axis_ned, float) * angle_rad  # 1 s swing at a constant rate
        for _ in range(100):
            cb = quaternion_to_dcm_tuple(e.q)
            e.propagate(dt, cb.T @ rate_n, cb.T @ [0.0, 0.0, -G])
        cb = quaternion_to_dcm_tuple(e.q)
        e.propagate(dt, [0.0, 0.0, 0.0], cb.T @ [0.0, 0.0, -G])
        e.cov[BG, :] = e.cov[:, BG] = 0.0  # isolate the kick from the bias's heading drift
        before = e.cov[2, 2]
        e.zero_velocity_update()
        kicks.append(e.cov[2, 2] - before)
    return kicks[0] - kicks[1]


# Sensor x along the foot (level), x 2 deg from vertical (strapped to the heel's side, x up),
# and a tilted mounting: C_bn of each (sensor -> NED).
_MOUNTINGS = {"x forward": np.eye(3), "x up": euler_to_dcm(0.3, math.radians(-88.0), 0.7),
              "tilted": euler_to_dcm(2.0, 0.5, -1.0)}


@pytest.mark.parametrize("mounting", sorted(_MOUNTINGS))
def test_the_steps_turn_is_the_rotation_about_the_vertical_for_any_mounting(mounting):
    """The scale error's heading noise at a stance, (s dpsi)^2, takes dpsi as the foot's
    rotation about the vertical since the last stance, whichever sensor axis points where: a
    turn of 90 deg about the vertical gives (s pi/2)^2, a 10 deg roll of the foot about a
    horizontal axis (no turn) gives nothing. (The Euler yaw of the sensor x axis, near
    vertical when the IMU is strapped x up, swings by tens of degrees in that roll.)"""
    s = 0.01
    c = _MOUNTINGS[mounting]
    assert _swing_kick(c, (0.0, 0.0, 1.0), math.radians(90.0), s) == pytest.approx(
        (s * math.radians(90.0)) ** 2, rel=0.01)
    assert abs(_swing_kick(c, (1.0, 0.0, 0.0), math.radians(10.0), s)) < 1e-3 * (s * 0.1) ** 2
    assert abs(_swing_kick(c, (0.6, 0.8, 0.0), math.radians(-10.0), s)) < 1e-3 * (s * 0.1) ** 2


def test_a_constant_scale_error_is_carried_as_the_net_turns_consider_term():
    """A constant scale error e turns the heading by e D after a net turn D = sum_k dpsi_k and
    rotates the track after each turn about the place p_k of the turn: the horizontal position
    covariance gets s^2 u u^T, u = e_z x sum_k dpsi_k (p - p_k) (turns the same way add up,
    a turn back cancels, a wobble cancels), on top of what the per-step kicks give; the
    estimates and the attitude block are those of the per-step model alone."""
    s, dt = 0.01, 0.01
    ekf = _ekf(15, "invariant", gyro_scale_sigma=s)
    ref = _ekf(15, "invariant", gyro_scale_sigma=s)
    for e in (ekf, ref):
        e.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
    ref.gyro_scale_var = 0.0  # no consider term; the per-step kicks added by hand below
    quarter = math.radians(90.0)
    turns, places = [], []
    for turn in (quarter, quarter, -quarter, math.radians(5.0), -math.radians(5.0), quarter):
        for e in (ekf, ref):
            yaw0 = e.yaw_rad
            for _ in range(100):  # a swing: 1 m forward along the heading, turning by ``turn``
                psi = e.yaw_rad
                e.vel = (math.cos(psi), math.sin(psi), 0.0)
                e.propagate(dt, [0.0, 0.0, turn], [0.0, 0.0, -G])
            e.vel = (0.0, 0.0, 0.0)
            e.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
            if e is ref:
                e.add_heading_noise((s * math.remainder(e.yaw_rad - yaw0, 2 * math.pi)) ** 2)
            e.zero_velocity_update()
        turns.append(math.remainder(ekf.yaw_rad - yaw0, 2 * math.pi))
        places.append(ekf.p[:2])
    np.testing.assert_allclose(ekf.p, ref.p, atol=1e-12)  # estimates unchanged
    np.testing.assert_allclose(ekf.cov[:6, :6], ref.cov[:6, :6], rtol=1e-9, atol=1e-18)
    w = sum(t * (ekf.p[:2] - pk) for t, pk in zip(turns, places, strict=True))
    u = np.array([-w[1], w[0]])
    diff = _first_order(ekf) - _first_order(ref)
    np.testing.assert_allclose(diff[6:8, 6:8], s * s * np.outer(u, u),
                               rtol=1e-6, atol=1e-12)
    assert sum(turns) == pytest.approx(2 * quarter, abs=1e-9)
    assert ekf.heading_scale_variance_rad2 == pytest.approx((s * 2 * quarter) ** 2, rel=1e-6)


def test_body_rotation_noise_is_the_body_variances_rotated_into_ned():
    """`add_body_rotation_noise` (a rebuilt clipped peak, `clip_repair`): the attitude block
    gets C_bn diag(v) C_bn^T, nothing else changes."""
    ekf = _ekf(15, "invariant")
    c = euler_to_dcm(0.3, -0.4, 1.1)
    ekf.initialize(dcm_to_quaternion(c), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
    before = ekf.cov.copy()
    ekf.add_body_rotation_noise((0.0, 0.04, 0.01))
    added = ekf.cov - before
    c_bn = ekf.c_bn
    assert np.allclose(added[ATT, ATT], c_bn @ np.diag([0.0, 0.04, 0.01]) @ c_bn.T, atol=1e-15)
    added[ATT, ATT] = 0.0
    assert not added.any()


def test_a_fitted_clips_uncertainty_is_booked_as_consider_terms():
    """`add_body_rotation_noise` with a touchdown-fitted clip (`clip_repair._fitted_covariance`:
    three fitted-excess variances f_i and a position variance p after the three unknown ones
    u_i): the heading part sum_i f_i (e_z . C_bn e_i)^2 is booked at once as a heading kick,
    the stride's pending clip heading is the unknown's heading part less it, and p joins the
    booked position errors as one sum (a second p' adds 2 sqrt(p p') + p' per axis). Only the
    attitude block (the rebuild's body noise) and the position block change; the estimates
    do not."""
    ekf = _ekf(15, "invariant")
    ekf.initialize(dcm_to_quaternion(euler_to_dcm(0.3, -0.4, 1.1)), G, [0, 0, 0], [0, 0, -G],
                   np.eye(15) * 1e-6)
    state = (ekf.q, ekf.vel, ekf.pos, ekf.bg, ekf.ba)
    c = ekf.c_bn
    vert = c[2, :] ** 2
    u, f, p = (0.04, 0.09, 0.01), (0.01, 0.02, 0.0), 0.0025
    before = ekf.cov.copy()
    ekf.add_body_rotation_noise((0.0, 1e-4, 0.0), (*u, *f, p))
    assert ekf.heading_kick_variance_rad2 == pytest.approx(float(np.dot(f, vert)), rel=1e-12)
    assert ekf._clip_heading_var == pytest.approx(float(np.dot(u, vert) - np.dot(f, vert)),
                                                  rel=1e-12)
    added = ekf.cov - before
    assert np.allclose(added[ATT, ATT], c @ np.diag([0.0, 1e-4, 0.0]) @ c.T, atol=1e-15)
    np.testing.assert_allclose(added[POS, POS], p * np.eye(3), rtol=1e-12)
    added[ATT, ATT] = 0.0
    added[POS, POS] = 0.0
    assert not added.any()
    before = ekf.cov.copy()
    ekf.add_body_rotation_noise((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4 * p))
    np.testing.assert_allclose((ekf.cov - before)[POS, POS],
                               (2 * math.sqrt(p * 4 * p) + 4 * p) * np.eye(3), rtol=1e-12)
    assert (ekf.q, ekf.vel, ekf.pos, ekf.bg, ekf.ba) == state


@pytest.mark.parametrize("swing_samples, stride_s", [(70, 1.0), (270, 2.0)])
def test_each_stride_adds_the_stance_common_velocity_to_the_position_only(swing_samples,
                                                                          stride_s):
    """At the first ZUPT of a stance the position covariance gets s^2 T^2 per NED axis, T the
    time since the previous stance began (at most 2 s); nothing else changes: the estimates
    and every other covariance entry equal those of the filter without the term."""
    s, dt = 0.03, 0.01
    ekf = _ekf(15, "invariant", stance_velocity_sigma_mps=s, zupt_correlation_s=0.02,
               zupt_sigma_mps=0.05)
    ref = _ekf(15, "invariant", zupt_correlation_s=0.02, zupt_sigma_mps=0.05)
    for e in (ekf, ref):
        e.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
        _stance_zupts(e, 30, dt)  # the first stance: no previous stride, nothing added
        for k in range(swing_samples):
            e.propagate(dt, [0.3, -0.2, 0.1], [1.0 * math.sin(k / 10), 0.2, -G + 0.5])
        _stance_zupts(e, 1, dt)
    diff = _first_order(ekf) - _first_order(ref)
    np.testing.assert_allclose(diff[POS, POS], (s * stride_s) ** 2 * np.eye(3), rtol=1e-9,
                               atol=1e-12)
    diff[POS, POS] = 0.0
    assert np.abs(diff).max() < 1e-12
    for name in ("q", "vel", "pos", "bg", "ba"):
        np.testing.assert_allclose(getattr(ekf, name), getattr(ref, name), rtol=0, atol=1e-12)


def _rolling_strides(ekf, pitch_rates, dt, stance_samples=10, swing_samples=60):
    """Strides whose stances roll at the given pitch rates (rad/s, body y; specific force
    straight up), each followed by a swing that pitches the foot back; returns, per stance,
    the mean over its ZUPTs of w = C_nb (omega_b x up_b) (north / east, 1/s), and the
    stride periods T_k (first ZUPT to the next stance's first ZUPT)."""
    means, periods, t_first = [], [], None
    t = 0.0
    for rate in pitch_rates:
        ws = []
        for k in range(stance_samples):
            ekf.propagate(dt, [0.0, rate, 0.0], [0.0, 0.0, -G])
            t += dt
            if k == 0:
                if t_first is not None:
                    periods.append(t - t_first)
                t_first = t
            up_b = np.array(ekf._f_body_prev) / np.linalg.norm(ekf._f_body_prev)
            ws.append((ekf.c_bn @ np.cross(ekf._w_prev, up_b))[:2])
            ekf.zero_velocity_update()
        means.append(np.mean(ws, axis=0))
        back = -rate * stance_samples / swing_samples  # the swing pitches the foot back
        for _ in range(swing_samples):
            ekf.propagate(dt, [0.0, back, 0.0], [0.0, 0.0, -G])
            t += dt
    return means, periods


@pytest.mark.parametrize("rates, cancels", [((0.7, 0.7, 0.7, 0.7), False),
                                            ((0.7, -0.7, 0.7, -0.7), True)])
def test_a_rolling_foot_is_carried_as_one_lever_for_the_whole_walk(rates, cancels):
    """A foot that rolls at omega in stance moves the IMU, h above the contact, at
    omega x (h up_b) while the ZUPTs pin it: the horizontal position covariance gets the
    consider term h^2 u u^T, u = sum_k w_k T_k (w_k: stance k's mean C_nb (omega_b x up_b),
    T_k its stride period), booked at the next stance's first ZUPT. One lever for the whole
    walk: strides rolling the same way add up (the variance grows with the square of the
    stride count), opposite rolls cancel; the estimates and every other covariance entry
    are those of the filter without the term."""
    h, dt = 0.1, 0.01
    ekf = _ekf(15, "invariant", roll_lever_sigma_m=h)
    ref = _ekf(15, "invariant")
    for e in (ekf, ref):
        e.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
    means, periods = _rolling_strides(ekf, rates + (0.0,), dt)
    _rolling_strides(ref, rates + (0.0,), dt)
    u = sum(w * period for w, period in zip(means[:-1], periods, strict=True))
    diff = _first_order(ekf) - _first_order(ref)
    np.testing.assert_allclose(diff[6:8, 6:8], h * h * np.outer(u, u), rtol=1e-9, atol=1e-15)
    diff[6:8, 6:8] = 0.0
    assert np.abs(diff).max() < 1e-12
    for name in ("q", "vel", "pos", "bg", "ba"):
        np.testing.assert_allclose(getattr(ekf, name), getattr(ref, name), rtol=0, atol=1e-12)
    # the pitch rate about body y, level foot, specific force up: w points along -north
    assert means[0][0] == pytest.approx(-0.7, rel=1e-3)
    sigma_along = math.sqrt(h * h * u @ u)
    same_way = 4 * h * 0.7 * 0.7  # four strides of h w T = 0.1 m * 0.7 / s * 0.7 s
    if cancels:
        assert sigma_along < 0.01 * same_way
    else:
        assert sigma_along == pytest.approx(same_way, rel=0.01)


def test_a_re_initialisation_on_the_same_track_keeps_the_rolling_foots_lever():
    """After a gap the navigator re-initialises on the same track (position and covariance
    kept, `pipeline.Navigator._initialize`): the lever h is still the one of the whole walk, so
    the strides after it add to the stride sum u of those before, h^2 (u1 + u2)(u1 + u2)^T
    (not h^2 (u1 u1^T + u2 u2^T), two independent levers); the stance cut by the gap is
    not booked (its stride has no end)."""
    h, dt = 0.1, 0.01
    ekf = _ekf(15, "standard", roll_lever_sigma_m=h)
    ref = _ekf(15, "standard")
    for e in (ekf, ref):
        e.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
    u = np.zeros(2)
    for rates in ((0.7,) * 4, (0.7,) * 4 + (0.0,)):
        means, periods = _rolling_strides(ekf, rates, dt)
        _rolling_strides(ref, rates, dt)
        u += sum(w * period for w, period in zip(means[:-1], periods, strict=True))
        for e in (ekf, ref):  # the gap
            e.initialize(e.q, G, [0, 0, 0], [0, 0, -G], e.cov, position_m=e.pos,
                         same_track=True)
    diff = ekf.cov - ref.cov
    np.testing.assert_allclose(diff[6:8, 6:8], h * h * np.outer(u, u), rtol=1e-9, atol=1e-15)
    assert u[0] == pytest.approx(-7 * 0.7 * 0.7, rel=0.02)  # 3 + 4 strides booked
    diff[6:8, 6:8] = 0.0
    assert np.abs(diff).max() < 1e-12
    ekf.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
    assert ekf._roll_u == [0.0, 0.0]  # a first alignment: a new walk


def test_a_zupt_without_specific_force_books_no_rolling_velocity():
    """The rolling foot's w needs the body's up direction, f / |f|: a stance sample reading
    no specific force (a zeroed accelerometer row) gives none, no NaN, and the stance's
    mean is that of its other ZUPTs."""
    ekf = _ekf(15, "standard", roll_lever_sigma_m=0.1)
    ekf.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
    ekf.propagate(0.01, [0.0, 0.5, 0.0], [0.0, 0.0, 0.0])
    ekf.zero_velocity_update()
    assert ekf._roll == [0.0, 0.0, 0.0]
    ekf.propagate(0.01, [0.0, 0.5, 0.0], [0.0, 0.0, -G])
    ekf.zero_velocity_update()
    assert ekf._roll[2] == 1.0 and ekf._roll[0] == pytest.approx(-0.5, rel=1e-3)
    assert np.isfinite(ekf.cov).all()


def test_a_still_foot_adds_no_rolling_term():
    """No rotation in stance, no rolling term: the covariance equals the filter's without."""
    ekf = _ekf(15, "standard", roll_lever_sigma_m=0.1)
    ref = _ekf(15, "standard")
    for e in (ekf, ref):
        e.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], np.eye(15) * 1e-6)
        _rolling_strides(e, (0.0, 0.0, 0.0), 0.01)
    np.testing.assert_allclose(ekf.cov, ref.cov, rtol=0, atol=1e-15)


@pytest.mark.parametrize("angle_rad", [1e-4, 0.3, 1.0, 2.0])
def test_the_invariant_correction_is_the_exact_se23_exponential(angle_rad):
    """X <- exp(dx) X with the exact left Jacobian J(r): Exp(r) = I + J(r) [r x], so the
    correction (r, -r x v, -r x p), a pure re-expression of a rotation about the origin, leaves
    v and p exactly where they were for any size of r (after a clipped running swing the
    corrections reach 1-2 rad; J ~ I + [r x] / 2 moved p by ~|r|^3 |p| / 6 there)."""
    rng = np.random.default_rng(5)
    ekf = _ekf(15, "invariant")
    st = _moving_state(rng)
    _set(ekf, st, [0, 0, 0], [0, 0, -G])
    v0, p0 = np.array(ekf.vel), np.array(ekf.pos)
    axis = rng.normal(size=3)
    r = axis / np.linalg.norm(axis) * angle_rad
    dx = np.zeros(15)
    dx[ATT], dx[VEL], dx[POS] = r, -np.cross(r, v0), -np.cross(r, p0)
    ekf._apply(dx.tolist())
    np.testing.assert_allclose(ekf.vel, v0, rtol=0, atol=1e-12 * (1 + np.abs(v0).max()))
    np.testing.assert_allclose(ekf.pos, p0, rtol=0, atol=1e-12 * np.abs(p0).max())
    # the attitude did turn by r on the left (NED)
    np.testing.assert_allclose(ekf.c_bn, exp_so3(r) @ quaternion_to_dcm_tuple(st["q"]),
                               atol=1e-12)


def _gated_pair(gate=16.27, velocity_mps=(0.02, -0.01, 0.0)):
    """Two filters with the same state, with and without the innovation gate (no IMU noise,
    so the covariance changes only through the ZUPTs and the gate's terms); velocity sigma
    0.2 m/s, tilt sigma 0.18 deg."""
    pair = [_ekf(15, "invariant", arw_rad_per_sqrt_s=0.0, vrw_m_s_per_sqrt_s=0.0,
                 gyro_bias_rw_rad_s_per_sqrt_s=0.0, accel_bias_rw_m_s2_per_sqrt_s=0.0,
                 zupt_sigma_mps=0.05, innovation_gate=g) for g in (gate, 0.0)]
    p0 = np.eye(15) * 1e-6
    p0[VEL, VEL] = np.eye(3) * 0.04
    p0[0, 0] = p0[1, 1] = 1e-5  # tilt sigma 0.18 deg
    p0[9:, 9:] = 0.0  # biases known (no gain to hold: the gate's bias hold is tested apart)
    for e in pair:
        e.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], p0,
                     position_m=[2.0, -1.0, 0.0], velocity_mps=velocity_mps)
    return pair


def test_an_impossible_zupt_holds_the_bias_states_and_still_resets_the_velocity():
    """Beyond the gate the ZUPT's gain has no bias rows (a Schmidt consider update): the bias
    estimates and their covariance block are unchanged, the velocity is reset as by the full
    update, and the Joseph covariance of that gain is a valid one (symmetric, PSD, no variance
    below the optimal posterior's), without the nav-bias cross-covariance."""
    def stride(gate, push):
        e = _ekf(15, "invariant", zupt_sigma_mps=0.05, innovation_gate=gate)
        p0 = np.eye(15) * 1e-6
        p0[VEL, VEL] = np.eye(3) * 0.04
        p0[9:12, 9:12] = np.eye(3) * math.radians(1.0) ** 2  # gyro bias sigma 1 deg/s
        p0[12:, 12:] = np.eye(3) * 0.1 ** 2  # accel bias sigma 0.1 m/s^2
        e.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], p0)
        for _ in range(40):  # a swing: the bias states correlate with velocity and tilt
            e.propagate(0.01, [0.0, 2.0, 0.3], [push, 0.5 * push, -G])
        before = (e.bg, e.ba, e.cov.copy(), e.vel)
        return e, before, e.zero_velocity_update()

    gated, (bg0, ba0, cov0, vel0), nis = stride(16.27, 30.0)
    full, _, nis_full = stride(0.0, 30.0)
    assert nis == pytest.approx(nis_full) and nis > 100 * 16.27 and gated.gated_zupts == 1
    assert gated.bg == bg0 and gated.ba == ba0
    assert np.abs(np.subtract(full.bg, bg0)).max() > 1e-4  # the full update moves them
    np.testing.assert_array_equal(gated.cov[9:, 9:], cov0[9:, 9:])
    assert np.linalg.norm(gated.vel) < 0.1 * np.linalg.norm(vel0)
    assert np.linalg.norm(np.subtract(gated.vel, full.vel)) < 0.1 * np.linalg.norm(full.vel)
    # the gated cov, booking aside (position block, heading kick terms), is PSD and >= optimal
    nav = np.r_[0:6, 9:15]
    diff = gated.cov[np.ix_(nav, nav)] - full.cov[np.ix_(nav, nav)]
    np.testing.assert_allclose(gated.cov, gated.cov.T, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(gated.cov).min() > -1e-12
    assert np.diag(diff).min() > -1e-12 and np.trace(diff) > 1e-6  # no variance below it
    # the nav-bias correlations the impossible innovation refuted are dropped
    assert np.abs(cov0[:9, 9:]).max() > 1e-6
    np.testing.assert_array_equal(gated.cov[:9, 9:], 0.0)


def _same_estimates(a, b):
    for name in ("q", "vel", "pos", "bg", "ba"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12)


def test_a_zupt_within_the_gate_is_the_ordinary_update():
    gated, plain = _gated_pair()
    for e in (gated, plain):
        e.propagate(0.01, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
        e.zero_velocity_update()
    assert gated.gated_zupts == 0
    _same_estimates(gated, plain)
    assert np.array_equal(gated.cov, plain.cov)


def test_an_impossible_zupt_is_made_in_full_and_books_the_unexplained_velocity():
    """NIS far above the gate: the estimates are those of the ordinary update (no rejection,
    no lock-out: the velocity is zeroed); the position covariance alone grows, by a T^2 / 4
    per axis (a the unexplained velocity variance, T the swing), and then, as the track
    leaves the kick's position by d, by s^2 (e_z x d)(e_z x d)^T with s^2 the smaller of
    a / (g T)^2 and the squared tilt correction of that update."""
    gate, dt, swing = 16.27, 0.01, 50
    gated, plain = _gated_pair(gate, velocity_mps=(3.0, 0.0, 0.0))  # 3 m/s off, sigma 0.2
    for e in (gated, plain):
        for _ in range(swing):
            e.propagate(dt, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
        # the update's prior, in the invariant error coordinates it is made in
        prior_vel = kalman.ned_to_invariant(e.cov, e.vel, e.pos)[VEL, VEL]
        c_before = e.c_bn
        nis = e.zero_velocity_update()
    assert nis > 5 * gate and gated.gated_zupts == 1
    kick_at = np.array(gated.pos[:2])
    _same_estimates(gated, plain)
    a = 0.0  # the unexplained variance: the NIS with it is the gate
    y = np.array([3.0, 0.0, 0.0])
    lo, hi = 0.0, 100.0
    for _ in range(200):
        a = 0.5 * (lo + hi)
        s = prior_vel + (0.05**2 + a) * np.eye(3)
        lo, hi = (a, hi) if y @ np.linalg.solve(s, y) > gate else (lo, a)
    t = swing * dt
    diff = _first_order(gated) - _first_order(plain)
    np.testing.assert_allclose(diff[POS, POS], a * t * t / 4 * np.eye(3), rtol=1e-6, atol=1e-18)
    diff[POS, POS] = 0.0
    assert np.abs(diff).max() < 1e-15
    r = Rotation.from_matrix(gated.c_bn @ c_before.T).as_rotvec()  # the correction, NED
    assert r[0] ** 2 + r[1] ** 2 > 1e-6  # a real tilt correction
    kick = min(a / (G * t) ** 2, r[0] ** 2 + r[1] ** 2)
    assert gated.heading_kick_variance_rad2 == pytest.approx(kick, rel=1e-6)
    # walk 1 m east: a push, a brake, a stance
    for e in (gated, plain):
        for k in range(200):
            e.propagate(dt, [0.0, 0.0, 0.0], [0.0, 1.0 if k < 100 else -1.0, -G])
        e.zero_velocity_update()
    _same_estimates(gated, plain)
    assert gated.gated_zupts == 1  # that stance was within the gate
    d = np.array(gated.pos[:2]) - kick_at
    assert d[1] > 0.9  # about 1 m east
    across = np.array([-d[1], d[0]])  # e_z x d
    diff = _first_order(gated) - _first_order(plain)
    np.testing.assert_allclose(diff[6:8, 6:8], a * t * t / 4 * np.eye(2)
                               + kick * np.outer(across, across), rtol=1e-6, atol=1e-12)


def _unexplained(prior_vel, y, r_m2_s2, gate):
    """The a >= 0 that makes y^T (prior_vel + (r + a) I)^-1 y = gate, by bisection."""
    lo, hi = 0.0, 100.0
    for _ in range(200):
        a = 0.5 * (lo + hi)
        s = prior_vel + (r_m2_s2 + a) * np.eye(3)
        lo, hi = (a, hi) if y @ np.linalg.solve(s, y) > gate else (lo, a)
    return a


def test_successive_impossible_zupts_book_their_position_errors_coherently():
    """Two impossible stances in a row: their unexplained position errors b_k = sqrt(a_k) T_k / 2
    share a cause (the same unmodelled error in every stride), so the booked position sigma
    per axis is b_1 + b_2, not the root sum of squares; the estimates are the ordinary ones."""
    gate, dt = 16.27, 0.01
    gated, plain = _gated_pair(gate, velocity_mps=(3.0, 0.0, 0.0))
    b = []
    for swing, push in ((50, 0.0), (40, 2.0 / 0.4)):  # 3 m/s at the first stance, 2 m/s next
        for e in (gated, plain):
            for _ in range(swing):
                e.propagate(dt, [0.0, 0.0, 0.0], [push, 0.0, -G])
            prior_vel = kalman.ned_to_invariant(e.cov, e.vel, e.pos)[VEL, VEL]
            y = -np.array(e.vel)
            e.zero_velocity_update()
        a = _unexplained(prior_vel, y, 0.05**2, gate)
        b.append(math.sqrt(a) * swing * dt / 2.0)
    assert gated.gated_zupts == 2 and b[1] > 0.3 * b[0]
    _same_estimates(gated, plain)
    booked = (gated.cov - plain.cov)[8, 8]  # down: no heading kick's consider term there
    assert booked == pytest.approx((b[0] + b[1]) ** 2, rel=1e-5)
    assert booked > 1.2 * (b[0] ** 2 + b[1] ** 2)


def _clip_stride(ekf, unknown_rad2, velocity_error_mps, dt=0.01, swing=50):
    """A swing with a rebuilt clip at its start (no rotation noise in `cov`, the clip's
    unknown excess ``unknown_rad2`` per sensor axis or None), a push that leaves the velocity
    off by ``velocity_error_mps`` east at touchdown, and the touchdown ZUPT; its NIS."""
    ekf.add_body_rotation_noise((0.0, 0.0, 0.0), unknown_rad2)
    push = velocity_error_mps / (swing * dt)
    for _ in range(swing):
        ekf.propagate(dt, [0.0, 0.0, 0.0], [0.0, push, -G])
    return ekf.zero_velocity_update()


def test_a_clips_unknown_heading_is_booked_as_a_kick_when_its_touchdown_is_impossible():
    """A stride with a rebuilt clip whose touchdown ZUPT is impossible (NIS far above the gate):
    the rebuild did not recover the rotation, so the heading part of the clip's unknown excess,
    sum_i u_i (e_z . C_bn e_i)^2 (here u about the sensor z axis, which points down: all of
    it; the x axis is horizontal: none of it), is booked as the stride's heading kick when it
    exceeds the isotropic kick of the unexplained velocity. It is a consider term: the
    estimates, and every covariance entry but the horizontal position block as the track moves
    on, are those of the same stride without the clip's unknown."""
    u_z, u_x = math.radians(20.0) ** 2, math.radians(40.0) ** 2
    clip, _ = _gated_pair(velocity_mps=(0.0, 0.0, 0.0))
    ref, _ = _gated_pair(velocity_mps=(0.0, 0.0, 0.0))
    nis = _clip_stride(clip, (u_x, 0.0, u_z), 3.0)
    _clip_stride(ref, None, 3.0)
    assert nis > 5 * clip.innovation_gate and clip.gated_zupts == ref.gated_zupts == 1
    iso = ref.heading_kick_variance_rad2
    assert 0.0 < iso < 0.5 * u_z  # the clip's kick is the larger one here
    assert clip.heading_kick_variance_rad2 == pytest.approx(u_z, rel=1e-9)
    _same_estimates(clip, ref)
    np.testing.assert_array_equal(clip.cov, ref.cov)  # at the kick's own position: no term yet
    kick_at = np.array(clip.pos[:2])
    for e in (clip, ref):  # a consistent stride, 1 m east
        for k in range(200):
            e.propagate(0.01, [0.0, 0.0, 0.0], [0.0, 1.0 if k < 100 else -1.0, -G])
        e.zero_velocity_update()
    _same_estimates(clip, ref)
    d = np.array(clip.pos[:2]) - kick_at
    across = np.array([-d[1], d[0]])  # e_z x d
    diff = _first_order(clip) - _first_order(ref)
    np.testing.assert_allclose(diff[6:8, 6:8], (u_z - iso) * np.outer(across, across),
                               rtol=1e-6, atol=1e-12)
    diff[6:8, 6:8] = 0.0
    assert np.abs(diff).max() < 1e-15


def test_a_clips_unknown_heading_is_dropped_when_its_touchdown_is_consistent():
    """A stride with a rebuilt clip whose touchdown is within the gate books nothing (the rebuild
    is trusted) and its unknown does not carry over: the next stride's impossible touchdown,
    without a clip, books only its own isotropic kick."""
    clip, _ = _gated_pair(velocity_mps=(0.0, 0.0, 0.0))
    ref, _ = _gated_pair(velocity_mps=(0.0, 0.0, 0.0))
    big = math.radians(30.0) ** 2
    assert _clip_stride(clip, (0.0, 0.0, big), 0.05) < clip.innovation_gate
    _clip_stride(ref, None, 0.05)
    assert clip.heading_kick_variance_rad2 == 0.0 and clip.gated_zupts == 0
    np.testing.assert_array_equal(clip.cov, ref.cov)
    for e in (clip, ref):
        _clip_stride(e, None, 3.0)
    assert clip.gated_zupts == ref.gated_zupts == 1
    assert 0.0 < clip.heading_kick_variance_rad2 == ref.heading_kick_variance_rad2 < 0.1 * big
    _same_estimates(clip, ref)


def test_on_walks_from_its_own_model_the_gate_fires_at_its_design_rate():
    """A consistent filter's ZUPT NIS is chi-square with 3 dof: the gate 16.27 (p = 1e-3)
    fires on about 1 ZUPT in 1000 (binomial: 2 walks, ~19000 ZUPTs, ~19 expected)."""
    arw, vrw, w, gate = 1e-3, 3e-3, 0.02, 16.27
    zupts, fired, nis_all = 0, 0, []
    for seed in range(2):
        walk = simulate_walk(180, rate_hz=100.0, path="loop", seed=seed,
                             noise=ImuNoise(arw, vrw))
        ekf = _ekf(15, "invariant", arw_rad_per_sqrt_s=arw, vrw_m_s_per_sqrt_s=vrw,
                   zupt_sigma_mps=w, innovation_gate=gate)
        k0 = 50
        p0 = np.diag([1e-6, 1e-6, 0.0] + [4e-4] * 3 + [0.0] * 3
                     + [math.radians(0.03) ** 2] * 3 + [1e-4] * 3)
        ekf.initialize(walk.attitude_q_wxyz[k0], walk.gravity_m_s2, walk.gyro_rad_s[k0],
                       walk.accel_m_s2[k0], p0)
        rng = np.random.default_rng(100 + seed)
        for k in range(k0 + 1, len(walk.t_s)):
            ekf.propagate(walk.t_s[k] - walk.t_s[k - 1], walk.gyro_rad_s[k].tolist(),
                          walk.accel_m_s2[k].tolist())
            if walk.stance[k]:  # the foot's residual velocity, white, sigma w
                nis_all.append(ekf.zero_velocity_update(rng.normal(0.0, w, 3).tolist()))
        zupts, fired = zupts + int(walk.stance[k0 + 1:].sum()), fired + ekf.gated_zupts
    assert np.mean(nis_all) == pytest.approx(3.0, rel=0.05)
    assert zupts > 15000
    assert 0.3e-3 < fired / zupts < 2e-3


def _exact_position_errors(ekf, cov_ned, n_draws, seed):
    """Horizontal position errors e = (R(psi) - I) p + J(psi) x (m) of draws from the
    invariant belief N(0, J^-1 cov J^-T) of the filter (psi the heading error, x the invariant
    position error; `ekf.heading_position_moment`)."""
    xi = kalman.ned_to_invariant(cov_ned, ekf.vel, ekf.pos)
    draws = np.random.default_rng(seed).multivariate_normal(np.zeros(ekf.n), xi, n_draws)
    psi, x = draws[:, 2], draws[:, 6:8]
    c, s = np.cos(psi), np.sin(psi)
    alpha = np.sinc(psi / np.pi)
    beta = (1.0 - c) / np.where(psi == 0.0, 1.0, psi)
    p = np.array(ekf.pos[:2])
    e_n = (c - 1.0) * p[0] - s * p[1] + alpha * x[:, 0] - beta * x[:, 1]
    e_e = s * p[0] + (c - 1.0) * p[1] + beta * x[:, 0] + alpha * x[:, 1]
    return np.stack([e_n, e_e], axis=1)


@pytest.mark.parametrize("heading_sigma_deg", [20.0, 60.0, 140.0])
def test_the_position_covariance_covers_the_exact_rotation_of_a_large_heading_error(
        heading_sigma_deg):
    rng = np.random.default_rng(5)
    ekf = _ekf(15, "invariant")
    p0 = (1500.0, -800.0, 0.5)  # km from the origin, as after an hour's loop
    a = rng.normal(size=(15, 15)) * 0.05
    cov0 = a @ a.T * 1e-2 + np.diag([1e-6, 1e-6, 0.0] + [1e-4] * 3 + [25.0] * 3 + [1e-9] * 6)
    cov0[2, 2] = math.radians(heading_sigma_deg) ** 2
    cov0 = kalman.invariant_to_ned(cov0, (0.0, 0.0, 0.0), p0)  # heading correlated with p
    ekf.initialize((1.0, 0.0, 0.0, 0.0), G, [0, 0, 0], [0, 0, -G], cov0, position_m=p0)
    ekf.propagate(0.01, [0.0, 0.0, 0.0], [0.0, 0.0, -G])
    pos_before = ekf.pos
    ekf.zero_velocity_update()  # the first ZUPT of a stance
    first = _first_order(ekf)
    cov = ekf.cov[6:8, 6:8]
    added = ekf.heading_rotation_covariance_m2
    assert np.linalg.eigvalsh(added).min() >= -1e-9 * np.abs(added).max()  # only added
    elsewhere = ekf.cov - first
    elsewhere[6:8, 6:8] = 0.0
    assert np.abs(elsewhere).max() == 0.0  # nowhere else
    np.testing.assert_allclose(ekf.pos, pos_before, atol=1e-6)  # the ZUPT's own correction
    e = _exact_position_errors(ekf, first, 400_000, seed=7)
    second_moment = e.T @ e / len(e)
    # Monte Carlo error of the second moment: 400k draws, a few per mille of its scale
    tol = 0.01 * np.abs(second_moment).max()
    assert np.linalg.eigvalsh(cov - second_moment).min() >= -tol
    # the first-order covariance misses it (radially: (1 - cos psi) |p|), by far more than tol
    assert np.linalg.eigvalsh(first[6:8, 6:8] - second_moment).min() < -3 * tol
    # and the draws' Mahalanobis distances under the published covariance: inside 3 sigma
    d2 = np.einsum("ni,ij,nj->n", e, np.linalg.inv(cov), e)
    assert np.mean(d2 <= 9.0) >= 0.95
