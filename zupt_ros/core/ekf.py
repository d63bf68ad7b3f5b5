"""Error-state EKF for a foot-mounted strapdown INS with zero-velocity updates.

Nominal state (navigation frame NED, SI): attitude of the sensor body as a unit quaternion
q_bn (w, x, y, z; C_bn maps body to NED), velocity (m/s), position (m), and with 15 states gyro
bias (rad/s) and accelerometer bias (m/s^2). The error models are those of `kalman`:
``standard`` (paper Sec. II, eqs. 1-5) or ``invariant`` (right-invariant EKF on SE_2(3)). Either
way `cov` is the standard NED error covariance (attitude, velocity, position[, biases]); the
invariant filter's covariance of xi is J^-1 cov J^-T (`kalman.ned_to_invariant`).

Why the invariant filter can keep P in NED coordinates: with J_k = J(v_k, p_k), the standard
first-order Phi (f_n the trapezoid mean, v_k+1 = v_k + (f_n + g_n) dt) equals J_k+1 Phi_xi J_k^-1
except an O(dt^2) position-from-attitude entry, and the standard Q equals J Q_xi J^T exactly
(the gyro noise's [v x], [p x] terms are J's); position errors are unobservable with ZUPTs, so
that entry cannot leak information. Propagation is therefore the standard fast path. The
invariant filter differs in its updates: they are made on xi (ZUPT: H = [0 I 0]), the
correction is X <- exp(dx) X on SE_2(3), and the covariance returns to NED coordinates at the
corrected estimate (J(v+, p+), the reset the standard EKF omits). That keeps the direction of
a rotation about gravity, (e_z, -[v x] e_z, -[p x] e_z) in NED coordinates, exactly out of
reach of every ZUPT.

Mechanization per sample (second order): attitude by the exact exponential map of the rotation
vector of a linearly varying rate over the step (trapezoid + coning term, q <- q * exp(theta)),
velocity by the trapezoid of the specific force in NED plus gravity (0, 0, g), position by the
trapezoid of velocity. After each update the
estimated errors are fed back (`ZuptEkf._apply`) and the error mean is reset to zero.

The nominal state is kept in plain Python floats: for 3- and 4-vectors that is several times
faster than small numpy arrays, and the filter runs once per IMU sample.
"""

from __future__ import annotations

import math

import numpy as np

from zupt_ros.core import kalman

_dot, _array = np.dot, np.array  # less per-call overhead than @ on small arrays
#: The longest stride period of human gait, s (`config.FOOTFALL_MAX_PERIOD_S`): the stride
#: length T of the common stance-velocity noise is capped there (`zero_velocity_update`).
MAX_STRIDE_S = 2.0


def _rotated_quaternion(q, rx: float, ry: float, rz: float, on_the_left: bool):
    """The unit quaternion q * exp(r), or exp(r) * q with ``on_the_left`` (q = (w, x, y, z),
    r a rotation vector in rad), normalised with w >= 0. exp(r) is exact; below 1e-6 rad its
    Taylor series is, to double precision."""
    angle_sq = rx * rx + ry * ry + rz * rz
    if angle_sq < 1e-12:
        s = 0.5 - angle_sq / 48.0
        ew = 1.0 - angle_sq / 8.0
    else:
        angle = math.sqrt(angle_sq)
        s = math.sin(0.5 * angle) / angle
        ew = math.cos(0.5 * angle)
    if on_the_left:
        (aw, ax, ay, az), (bw, bx, by, bz) = (ew, rx * s, ry * s, rz * s), q
    else:
        (aw, ax, ay, az), (bw, bx, by, bz) = q, (ew, rx * s, ry * s, rz * s)
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    return (w * n, x * n, y * n, z * n)


def _qnormalize(q):
    w, x, y, z = q
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    return (w * n, x * n, y * n, z * n)


def _rotate(q, vx, vy, vz):
    """C(q) @ v for a unit quaternion q (w, x, y, z)."""
    w, x, y, z = q
    # t = 2 * (q_vec x v); v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


def _turn_about_vertical(q, q_then) -> float:
    """The rotation about the NED vertical (rad, in [-pi, pi]) from attitude ``q_then`` to
    ``q`` (unit quaternions (w, x, y, z) of C_bn): the twist about z of the nav-frame change
    d = q * conj(q_then) (C_bn C_bn_then^T), 2 atan2(d_z, d_w). It reads no body axis: the
    same for any mounting of the sensor (b' = R b leaves d unchanged), and a tilt of the foot
    about a horizontal axis is no turn (the yaw of one sensor axis swings in a tilt when that
    axis is near vertical). For a pure rotation about the vertical it is the yaw change."""
    w1, x1, y1, z1 = q
    w0, x0, y0, z0 = q_then
    dw = w1 * w0 + x1 * x0 + y1 * y0 + z1 * z0
    dz = w0 * z1 - w1 * z0 - x1 * y0 + y1 * x0
    return math.remainder(2.0 * math.atan2(dz, dw), 2.0 * math.pi)


def _small_rotation(rx: float, ry: float, rz: float, u) -> tuple:
    """Exp(r) u (r a rotation vector, rad): u + r x u + (r x (r x u)) / 2 for |r| < 1e-2 (a
    filter correction; the neglected term is below 2e-7 |u|), else exactly."""
    if rx * rx + ry * ry + rz * rz > 1e-4:
        return _rotate(_rotated_quaternion((1.0, 0.0, 0.0, 0.0), rx, ry, rz, True), *u)
    ux, uy, uz = u
    cx, cy, cz = ry * uz - rz * uy, rz * ux - rx * uz, rx * uy - ry * ux
    return (ux + cx + 0.5 * (ry * cz - rz * cy), uy + cy + 0.5 * (rz * cx - rx * cz),
            uz + cz + 0.5 * (rx * cy - ry * cx))


def _left_jacobian_apply(rx: float, ry: float, rz: float, ux: float, uy: float,
                         uz: float) -> tuple:
    """J(r) u for the left Jacobian of SO(3), J(r) = I + (1 - cos a) / a^2 [r x]
    + (a - sin a) / a^3 [r x]^2 with a = |r| (rad); the Taylor series below a = 1e-3 rad."""
    a2 = rx * rx + ry * ry + rz * rz
    if a2 < 1e-6:
        c1, c2 = 0.5 - a2 / 24.0, 1.0 / 6.0 - a2 / 120.0
    else:
        a = math.sqrt(a2)
        c1, c2 = (1.0 - math.cos(a)) / a2, (a - math.sin(a)) / (a2 * a)
    cx, cy, cz = ry * uz - rz * uy, rz * ux - rx * uz, rx * uy - ry * ux
    return (ux + c1 * cx + c2 * (ry * cz - rz * cy), uy + c1 * cy + c2 * (rz * cx - rx * cz),
            uz + c1 * cz + c2 * (rx * cy - ry * cx))


def _dcm_entries(q, scale: float = 1.0) -> tuple:
    """The 9 entries of scale * C(q), row by row, as Python floats."""
    w, x, y, z = q
    xx, yy, zz, xy, xz, yz, wx, wy, wz = (x * x, y * y, z * z, x * y, x * z, y * z, w * x,
                                          w * y, w * z)
    t = 2.0 * scale
    return (scale - t * (yy + zz), t * (xy - wz), t * (xz + wy),
            t * (xy + wz), scale - t * (xx + zz), t * (yz - wx),
            t * (xz - wy), t * (yz + wx), scale - t * (xx + yy))


def _unexplained_variance(hph, innovation, variance_m2_s2: float, gate: float) -> float:
    """The velocity variance a >= 0 (m^2/s^2, on each axis) that makes the NIS
    y^T (H P H^T + (r + a) I)^-1 y equal ``gate`` (0 when it is already at most that): the
    part of the innovation y that the prior covariance and the noise r cannot explain. The NIS
    decreases monotonically in a; solved by bisection in the eigenbasis of H P H^T + r I."""
    s = np.asarray(hph, dtype=float)
    s = 0.5 * (s + s.T) + variance_m2_s2 * np.eye(3)
    lam, u = np.linalg.eigh(s)
    c = (u.T @ np.asarray(innovation, dtype=float)) ** 2
    lam = np.maximum(lam, 1e-300)
    if float(np.sum(c / lam)) <= gate:
        return 0.0
    lo, hi = 0.0, float(np.sum(c)) / gate  # at a = hi the NIS is below the gate
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if float(np.sum(c / (lam + mid))) > gate:
            lo = mid
        else:
            hi = mid
    return hi


def heading_position_moment(heading_var_rad2: float, c_n: float, c_e: float, s_nn: float,
                            s_ne: float, s_ee: float, p_n: float, p_e: float) -> tuple:
    """E[e e^T] (nn, ne, ee; m^2) of the horizontal position error that a heading error psi
    (rad, about NED down) makes through the exact rotation, not its first order.

    The invariant filter's belief is X = exp(-xi) X_est with xi Gaussian; for a heading error
    psi the horizontal position error is e = (R(psi) - I) p + J(psi) x (NED north / east, m):
    R(psi) the rotation about down, J(psi) = (sin psi / psi) I + ((1 - cos psi) / psi) [e_z x]
    the left Jacobian in the plane, p the estimated position, x = dp + [p x] phi (the invariant
    position error, first two rows). Given psi ~ N(0, v), x | psi ~ N(c psi / v, S) with c the
    covariance of x with psi and S the rest of x's (m^2). To first order e = psi e_z x p + x,
    whose second moment is the NED covariance; at large v the rotation moves p along a circle:
    e gets a radial part (cos psi - 1) p, and the tangential one is sin psi p, not psi p.
    Integrated over psi by the trapezoid rule on x = psi / sqrt(v) in [-9, 9], spacing
    2 pi / (sqrt(v) + 9) (the integrand's frequency is at most sqrt(v) + the Gaussian's:
    aliasing below 1e-17, for any v)."""
    sig = math.sqrt(heading_var_rad2)
    step = 2.0 * math.pi / (sig + 9.0)
    half = int(math.ceil(9.0 / step))
    nodes = np.arange(-half, half + 1) * step
    w = np.exp(-0.5 * nodes * nodes)
    w /= w.sum()
    psi = nodes * sig
    cos, sin = np.cos(psi), np.sin(psi)
    small = np.abs(psi) < 1e-4
    safe = np.where(small, 1.0, psi)
    alpha = np.where(small, 1.0 - psi * psi / 6.0, sin / safe)
    beta = np.where(small, 0.5 * psi, (1.0 - cos) / safe)
    # m = (R - I) p + J c x / sig; J = alpha I + beta K, K = [[0, -1], [1, 0]]
    kx = nodes / sig if sig > 0.0 else nodes * 0.0
    cn, ce = c_n * kx, c_e * kx
    m_n = (cos - 1.0) * p_n - sin * p_e + alpha * cn - beta * ce
    m_e = sin * p_n + (cos - 1.0) * p_e + beta * cn + alpha * ce
    # J S J^T = a^2 S + a b (K S + S K^T) + b^2 K S K^T
    a2, ab, b2 = alpha * alpha, alpha * beta, beta * beta
    j_nn = a2 * s_nn - 2.0 * ab * s_ne + b2 * s_ee
    j_ne = a2 * s_ne + ab * (s_nn - s_ee) - b2 * s_ne
    j_ee = a2 * s_ee + 2.0 * ab * s_ne + b2 * s_nn
    return (float(w @ (m_n * m_n + j_nn)), float(w @ (m_n * m_e + j_ne)),
            float(w @ (m_e * m_e + j_ee)))


def _psd_part(a: float, b: float, d: float) -> tuple:
    """The positive semi-definite part [A]_+ (nn, ne, ee) of the symmetric 2x2 A =
    [[a, b], [b, d]]: A with its negative eigenvalue(s) set to zero."""
    mean, rad = 0.5 * (a + d), math.hypot(0.5 * (a - d), b)
    hi, lo = mean + rad, mean - rad
    if lo >= 0.0:
        return (a, b, d)
    if hi <= 0.0:
        return (0.0, 0.0, 0.0)
    f = hi / (hi - lo)  # hi v v^T = hi / (hi - lo) (A - lo I)
    return (f * (a - lo), f * b, f * (d - lo))


def quaternion_to_dcm_tuple(q) -> np.ndarray:
    """C(q) as a 3x3 array, for a quaternion (w, x, y, z) of Python floats."""
    return np.array(_dcm_entries(q)).reshape(3, 3)


def relevel_quaternion(q_bn, mean_specific_force_body):
    """Rotate attitude q_bn (w, x, y, z) by the smallest rotation that makes the measured
    specific force at rest point straight up (NED -z); the heading is left as it was."""
    c = quaternion_to_dcm_tuple(q_bn)
    up = c @ np.asarray(mean_specific_force_body, dtype=float)
    up /= np.linalg.norm(up)
    target = np.array([0.0, 0.0, -1.0])
    axis = np.cross(up, target)
    sin_angle = float(np.linalg.norm(axis))
    if sin_angle < 1e-15:
        return tuple(q_bn)
    angle = math.atan2(sin_angle, float(up @ target))
    rx, ry, rz = (float(v) for v in axis * (angle / sin_angle))
    return _rotated_quaternion(q_bn, rx, ry, rz, on_the_left=True)


def _bias_held_update(cov, h, var, innovation):
    """The ZUPT update of an impossible innovation with the bias states held: the Kalman gain
    K = P H^T S^-1 (S = H P H^T + var I; H = [0 I 0 ...] when ``h`` is None) with its bias
    rows (`kalman.BG`, `kalman.BA`) set to zero, the covariance by the Joseph form
    (I - K H) P (I - K H)^T + K R K^T, exact for any gain (a Schmidt consider update: the bias
    block is unchanged), then the cross-covariance between the navigation states and the
    biases set to zero (the block-diagonal of a PSD matrix is PSD; no variance changes).
    Returns (dx, P_posterior, the dropped covariance of the heading (rad) with the gyro biases
    (rad/s), (3,) rad^2/s; `ZuptEkf.zero_velocity_update` books its part about the vertical).

    Why: an innovation beyond the gate is an error the model does not carry (a clipped swing
    the gate did not flag yet: its hidden rotation, hundreds of degrees per second over tens
    of ms, is no bias), and the full gain puts it into the bias states as if it were one: on
    the Koroglu runs a stream's first unflagged clipped strides left a gyro bias of -0.2 to
    -2.7 deg/s and an accelerometer bias of 0.3-3.5 m/s^2 with small sigmas, which every later
    stride then started from (`bench/clip_startup_oracle.py`). The velocity and attitude still
    take the update (the foot is at rest: its velocity is zero, the tilt it shows is real).
    The cross-covariance is dropped because the innovation refuted it: it said how a bias error
    would show in the velocity and tilt, and they now hold mostly the unmodelled error; kept,
    it let the stance's next ZUPTs (within the gate, the velocity partly reset) read that
    error's residue as bias, as the full gain did. Measured (`bench/accuracy_real_walks.py`,
    branch su README): Koroglu runs mean RMSE 2.318 -> 2.179 m, Koroglu 35 0.453 -> 0.269 m
    (the bias hold alone: 2.254 m, 0.420 m); simulated clipped gaits with the range learnt
    (`bench/sim_touchdown_fit.py`) 0.42-5.51 -> 0.18-4.84 m (README)."""
    n = cov.shape[0]
    if h is None:
        h = np.zeros((3, n))
        h[:, kalman.VEL] = np.eye(3)
    y = np.asarray(innovation, dtype=float)
    r = np.eye(3) * var
    s = h @ cov @ h.T + r
    k = np.linalg.solve(s, h @ cov).T  # P H^T S^-1 (S, P symmetric)
    k[kalman.BG] = 0.0
    k[kalman.BA] = 0.0
    i_kh = np.eye(n) - k @ h
    p_new = i_kh @ cov @ i_kh.T + k @ r @ k.T
    p_new = 0.5 * (p_new + p_new.T)
    dropped = p_new[2, kalman.BG].copy()
    p_new[:9, 9:] = 0.0
    p_new[9:, :9] = 0.0
    return k @ y, p_new, dropped


class ZuptEkf:
    """The filter core: knows samples, time steps and pseudo-measurements; no ROS, no I/O."""

    def __init__(self, *, n_states: int, arw_rad_per_sqrt_s: float, vrw_m_s_per_sqrt_s: float,
                 zupt_sigma_mps: float, gyro_bias_rw_rad_s_per_sqrt_s: float = 0.0,
                 accel_bias_rw_m_s2_per_sqrt_s: float = 0.0, zaru_sigma_rad_s: float = 0.0,
                 formulation: str = "standard", gyro_clip_excess_rad_s: float = 0.0,
                 zupt_correlation_s: float = 0.0, gyro_scale_sigma: float = 0.0,
                 stance_velocity_sigma_mps: float = 0.0, innovation_gate: float = 0.0,
                 roll_lever_sigma_m: float = 0.0):
        """``formulation``: ``standard`` or ``invariant`` (`kalman`). ``gyro_clip_excess_rad_s``
        W: how far above a clipped reading the true rate may be (see `propagate`).
        ``zupt_correlation_s``: correlation time of the foot's stance velocity (see
        `zero_velocity_update`). ``gyro_scale_sigma``: the gyro's scale-factor and
        misalignment error (fraction), per step and constant (see `zero_velocity_update`).
        ``stance_velocity_sigma_mps``: sigma of the part of the foot's residual stance velocity
        that is common to the whole stance (see `zero_velocity_update`).
        ``innovation_gate``: the ZUPT NIS beyond which an innovation is impossible under the
        model (`_book_unexplained`); 0 = off. ``roll_lever_sigma_m``: sigma of the IMU's height
        above the point the foot rolls about in stance (see `zero_velocity_update`); 0 = off."""
        if n_states not in (9, 15):
            raise ValueError("n_states must be 9 or 15")
        if formulation not in kalman.FORMULATIONS:
            raise ValueError(f"formulation must be one of {kalman.FORMULATIONS}, "
                             f"got {formulation!r}")
        self.n = n_states
        self.formulation = formulation
        self._invariant = formulation == "invariant"
        self.zupt_var = zupt_sigma_mps**2
        self.zupt_correlation_s = zupt_correlation_s
        self._zupt_var_dt = (None, self.zupt_var, 1)  # (dt, variance, decimation) last used
        self.gyro_scale_var = gyro_scale_sigma**2
        self.stance_velocity_var = stance_velocity_sigma_mps**2
        self.roll_lever_var = roll_lever_sigma_m**2
        # The rolling foot's consider term (`zero_velocity_update`): the sums over the current
        # stance's ZUPTs of the horizontal NED velocity per metre of lever, w = C_nb (omega_b x
        # up_b) (1/s, north / east), and their count; the stride sum u = sum_k w_k T_k (s/s: m
        # per metre of lever, north / east) since alignment.
        self._roll = [0.0, 0.0, 0.0]
        self._roll_u = [0.0, 0.0]
        self._zupts_in_stance = 0  # ZUPTs since the stance began (0: the last step had none)
        self._zupted = False
        self._stride_s = None  # time since the last stance began (None before a first one)
        self._last_dt_s = 0.0
        self._q_at_last_stance = None  # attitude at the last stance's first ZUPT (C_bn, w x y z)
        # The scale error's consider term (`zero_velocity_update`): the net turn D (rad) and
        # sum_k dpsi_k p_k (rad m, north / east) over the stances k since alignment.
        self._turns = [0.0, 0.0, 0.0]
        # The heading's covariance with the vertical gyro bias that gated ZUPTs dropped (rad^2/s,
        # summed; `zero_velocity_update`): booked as heading growth 2 C T per stride T.
        self._heading_bias_dropped = 0.0
        self.zaru_var = zaru_sigma_rad_s**2
        self.innovation_gate = float(innovation_gate)
        self.gated_zupts = 0  # ZUPTs whose NIS exceeded the gate
        self._since_zupt_s = 0.0  # time since the last ZUPT (the swing, at a stance's first)
        # Heading kicks carried as consider terms (`_book_unexplained`): sums over kicks k of
        # s_k^2, s_k^2 n_k, s_k^2 e_k, s_k^2 n_k^2, s_k^2 n_k e_k, s_k^2 e_k^2 (rad^2, m, m^2),
        # and the horizontal position covariance they gave at the last ZUPT.
        self._kicks = [0.0] * 6
        self._kick_cov = (0.0, 0.0, 0.0)
        # The heading's exact-rotation term of the horizontal position covariance
        # (`_grow_heading_moment`), as last added (nn, ne, ee; m^2).
        self._heading_moment = (0.0, 0.0, 0.0)
        # The heading part of the unknown excess rotation of the clips rebuilt since the
        # current stride's stance began (rad^2; `add_body_rotation_noise`).
        self._clip_heading_var = 0.0
        self._clip_excess_sq = gyro_clip_excess_rad_s**2
        self._clip_run = [0, 0, 0]  # consecutive clipped samples per gyro axis
        self._q_rate = kalman.process_noise_diagonal_rate(
            arw_rad_per_sqrt_s, vrw_m_s_per_sqrt_s, n_states, gyro_bias_rw_rad_s_per_sqrt_s,
            accel_bias_rw_m_s2_per_sqrt_s)
        self._q_per_s = np.diag(self._q_rate)
        self._q_dt, self._q_step = None, None  # Q of the last step length
        self._phi = np.eye(n_states)
        self._phi_flat = self._phi.reshape(-1)  # a view, for the one indexed store per step
        self._phi_p = np.empty((n_states, n_states))  # scratch for Phi P
        # invariant: J (NED from xi) and J^-1, identity but for [v x], [p x] in column ATT
        self._j, self._j_inv = np.eye(n_states), np.eye(n_states)
        self._j_flat, self._j_inv_flat = self._j.reshape(-1), self._j_inv.reshape(-1)
        self._j_idx = np.array([(r0 + r) * n_states + c for r0 in (3, 6)
                                for r, c in ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))])
        self.q = (1.0, 0.0, 0.0, 0.0)
        # 3-vectors as tuples of floats (immutable: a caller may keep a reference)
        self.vel = (0.0, 0.0, 0.0)
        self.pos = (0.0, 0.0, 0.0)
        self.bg = (0.0, 0.0, 0.0)
        self.ba = (0.0, 0.0, 0.0)
        self.cov = np.zeros((n_states, n_states))
        self.gravity_m_s2 = 0.0
        self._w_prev = (0.0, 0.0, 0.0)
        self._f_body_prev = (0.0, 0.0, 0.0)
        self._f_nav_prev = (0.0, 0.0, 0.0)
        self.last_specific_force_nav_m_s2 = (0.0, 0.0, 0.0)  # f used by the last transition

    def __setstate__(self, state: dict) -> None:
        """Unpickling and `copy.deepcopy`: the flat scratch views (``_phi_flat``, ``_j_flat``,
        ``_j_inv_flat``) are made again of the copied matrices (a copy of a view is not one)."""
        self.__dict__.update(state)
        self._phi_flat = self._phi.reshape(-1)
        self._j_flat, self._j_inv_flat = self._j.reshape(-1), self._j_inv.reshape(-1)

    # -- views --------------------------------------------------------------------------------
    @property
    def c_bn(self) -> np.ndarray:
        return quaternion_to_dcm_tuple(self.q)

    @property
    def p(self) -> np.ndarray:
        return np.array(self.pos)

    @property
    def v(self) -> np.ndarray:
        return np.array(self.vel)

    @property
    def yaw_rad(self) -> float:
        w, x, y, z = self.q
        return math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))

    # -- set-up -------------------------------------------------------------------------------
    def initialize(self, q_bn, gravity_m_s2: float, gyro_rad_s, accel_m_s2, cov0: np.ndarray,
                   position_m=None, velocity_mps=None, gyro_bias_rad_s=None,
                   same_track: bool = False) -> None:
        """Start the nominal state with the last raw sample (the trapezoid's first point).
        ``cov0``: the standard NED error covariance. ``same_track``: a re-initialisation that
        goes on with this filter's track (after a gap: ``cov0`` its covariance, the position
        kept). The rolling foot's stride sum u is kept then, the lever being one unknown of
        the mounting for the whole walk (`zero_velocity_update`): ``cov0`` holds h^2 u u^T
        already, so it is what the consider term last added (the other consider terms start
        again, theirs left in ``cov0`` as they are)."""
        self.q = _qnormalize(tuple(float(c) for c in q_bn))
        self.gravity_m_s2 = float(gravity_m_s2)
        self.pos = (0.0,) * 3 if position_m is None else tuple(float(c) for c in position_m)
        self.vel = (0.0,) * 3 if velocity_mps is None else tuple(float(c) for c in velocity_mps)
        if gyro_bias_rad_s is not None:
            self.bg = tuple(float(c) for c in gyro_bias_rad_s)
        self.cov = np.array(cov0, dtype=float)
        self._clip_run = [0, 0, 0]
        self._zupts_in_stance, self._zupted, self._stride_s = 0, False, None
        self._q_at_last_stance = self.q
        self._turns = [0.0, 0.0, 0.0]
        if not same_track:  # after a gap the bias error dropped goes on turning the heading
            self._heading_bias_dropped = 0.0
        self._roll = [0.0, 0.0, 0.0]
        un, ue = self._roll_u if same_track else (0.0, 0.0)
        self._roll_u = [un, ue]
        self._since_zupt_s = 0.0
        self._kicks = [0.0] * 6
        h2 = self.roll_lever_var
        self._kick_cov = (h2 * un * un, h2 * un * ue, h2 * ue * ue)
        self._heading_moment = (0.0, 0.0, 0.0)
        self._clip_heading_var = 0.0
        self._booked_sigma_m = 0.0  # the sum of the booked position sigmas (`_book_unexplained`)
        self._w_prev = tuple(float(gyro_rad_s[i]) - self.bg[i] for i in range(3))
        self._f_body_prev = tuple(float(accel_m_s2[i]) - self.ba[i] for i in range(3))
        self._f_nav_prev = _rotate(self.q, *self._f_body_prev)

    # -- prediction ---------------------------------------------------------------------------
    def propagate(self, dt_s: float, gyro_rad_s, accel_m_s2, clipped_gyro_axes=None) -> None:
        """Strapdown step over ``dt_s`` to this sample, and P <- Phi P Phi^T + Q (`kalman`,
        standard first-order Phi and Q for both formulations: module docstring).

        ``clipped_gyro_axes``: three flags, True where the gyro axis read its range limit. The
        reading is used as it is; the true rate is at least that. Model: over one run of
        consecutive clipped samples the excess rate is one unknown constant of the clip's sign,
        uniform in [0, W] (mean square W^2 / 3), so after k clipped samples the angle error on
        that body axis has mean square (k dt)^2 W^2 / 3; each sample adds the increment
        (2k - 1) dt^2 W^2 / 3 as rotation noise about that axis.
        """
        gx, gy, gz = gyro_rad_s
        ax, ay, az = accel_m_s2
        bg, ba = self.bg, self.ba
        wx, wy, wz = gx - bg[0], gy - bg[1], gz - bg[2]
        fbx, fby, fbz = ax - ba[0], ay - ba[1], az - ba[2]
        h = 0.5 * dt_s
        pwx, pwy, pwz = self._w_prev
        # Rotation vector of a rate varying linearly between the samples: the trapezoid plus
        # the second-order coning term (dt^2 / 12) w_prev x w; then q <- q * exp(theta).
        c = dt_s * dt_s / 12.0
        rx = (pwx + wx) * h + c * (pwy * wz - pwz * wy)
        ry = (pwy + wy) * h + c * (pwz * wx - pwx * wz)
        rz = (pwz + wz) * h + c * (pwx * wy - pwy * wx)
        self.q = q = _rotated_quaternion(self.q, rx, ry, rz, False)
        f_nav = _rotate(q, fbx, fby, fbz)
        pf = self._f_nav_prev
        fmx, fmy, fmz = (pf[0] + f_nav[0]) * 0.5, (pf[1] + f_nav[1]) * 0.5, (
            pf[2] + f_nav[2]) * 0.5
        v, p = self.vel, self.pos
        vx, vy, vz = v[0] + fmx * dt_s, v[1] + fmy * dt_s, v[2] + (fmz + self.gravity_m_s2) * dt_s
        self.pos = (p[0] + (v[0] + vx) * h, p[1] + (v[1] + vy) * h, p[2] + (v[2] + vz) * h)
        self.vel = (vx, vy, vz)
        self.last_specific_force_nav_m_s2 = (fmx, fmy, fmz)
        self._last_dt_s = dt_s
        if not self._zupted:
            self._zupts_in_stance = 0  # a step without a ZUPT ends the stance
        if self._stride_s is not None:
            self._stride_s += dt_s
        self._since_zupt_s += dt_s
        self._zupted = False
        phi = self._phi
        if dt_s != self._q_dt:
            self._q_dt, self._q_step = dt_s, self._q_per_s * dt_s
        if self.n == 15:
            kalman.write_transition_15(self._phi_flat, fmx * dt_s, fmy * dt_s, fmz * dt_s, dt_s,
                                       _dcm_entries(q, -dt_s))  # -C(q) dt
        else:
            kalman.transition_matrix((fmx, fmy, fmz), None, dt_s, 9, out=phi)
        cov = _dot(_dot(phi, self.cov, out=self._phi_p), phi.T)
        cov += self._q_step
        self.cov = cov
        if clipped_gyro_axes is not None:
            self._add_clipping_noise(clipped_gyro_axes, q, dt_s)
        self._w_prev = (wx, wy, wz)
        self._f_body_prev = (fbx, fby, fbz)
        self._f_nav_prev = f_nav

    def strapdown_velocities(self, dts, gyros, accels, first: int, last: int) -> list:
        """The NED velocities (m/s; a flat list, 3 per sample) the strapdown reaches at the
        samples ``first``..``last`` of the steps ``dts`` (s) with the readings ``gyros``
        (rad/s) and ``accels`` (m/s^2), from the current estimate, integrated as `propagate`
        does; the filter is not changed (`clip_repair.PeakRepair`'s touchdown fit)."""
        state = self.strapdown_start()
        out = []
        for i in range(last + 1):
            state = self.strapdown_step(state, dts[i], gyros[i], accels[i])
            if i >= first:
                out.extend(state[3])
        return out

    def strapdown_start(self) -> tuple:
        """The strapdown's state now, (q, previous bias-corrected rate (rad/s), previous
        specific force NED (m/s^2), velocity NED (m/s), position NED (m)), for
        `strapdown_step`; the filter is not changed."""
        return self.q, self._w_prev, self._f_nav_prev, self.vel, self.pos

    def strapdown_step(self, state, dt_s: float, gyro, accel) -> tuple:
        """``state`` (`strapdown_start`) after one step of ``dt_s`` (s) with the readings
        ``gyro`` (rad/s) and ``accel`` (m/s^2), integrated as `propagate` does (attitude,
        velocity, position; no covariance), with the current bias estimates."""
        q, (pwx, pwy, pwz), pf, (vx, vy, vz), p = state
        bg, ba = self.bg, self.ba
        wx, wy, wz = gyro[0] - bg[0], gyro[1] - bg[1], gyro[2] - bg[2]
        h = 0.5 * dt_s
        c = dt_s * dt_s / 12.0
        q = _rotated_quaternion(q, (pwx + wx) * h + c * (pwy * wz - pwz * wy),
                                (pwy + wy) * h + c * (pwz * wx - pwx * wz),
                                (pwz + wz) * h + c * (pwx * wy - pwy * wx), False)
        f_nav = _rotate(q, accel[0] - ba[0], accel[1] - ba[1], accel[2] - ba[2])
        nx = vx + (pf[0] + f_nav[0]) * h
        ny = vy + (pf[1] + f_nav[1]) * h
        nz = vz + ((pf[2] + f_nav[2]) * 0.5 + self.gravity_m_s2) * dt_s
        p = (p[0] + (vx + nx) * h, p[1] + (vy + ny) * h, p[2] + (vz + nz) * h)
        return q, (wx, wy, wz), f_nav, (nx, ny, nz), p

    def _add_clipping_noise(self, clipped_gyro_axes, q, dt_s: float) -> None:
        """The rotation noise of clipped gyro samples (model in `propagate`)."""
        runs = self._clip_run
        for axis in range(3):
            if not clipped_gyro_axes[axis]:
                runs[axis] = 0
                continue
            runs[axis] += 1
            var = (2 * runs[axis] - 1) * dt_s * dt_s * self._clip_excess_sq / 3.0
            body_axis = [0.0, 0.0, 0.0]
            body_axis[axis] = 1.0
            self.add_rotation_noise(_rotate(q, *body_axis), var)

    def add_rotation_noise(self, axis_ned, variance_rad2: float) -> None:
        """Add rotation noise of ``variance_rad2`` (rad^2) about a unit NED axis a: the
        attitude error covariance gets variance * a a^T (its velocity and position
        counterparts in xi follow through J)."""
        a = np.asarray(axis_ned, dtype=float)
        cov = self.cov.copy()  # a new array: callers may hold the previous one
        cov[kalman.ATT, kalman.ATT] += variance_rad2 * np.outer(a, a)
        self.cov = cov

    def add_body_rotation_noise(self, variances_rad2, unknown_rad2=None) -> None:
        """Rotation noise about the three sensor axes, variances (rad^2) each (a rebuilt
        clipped gyro peak, `clip_repair`): the attitude error covariance gets
        C_bn diag(variances) C_bn^T.

        ``unknown_rad2``: the mean square (rad^2, per sensor axis) of the same clip's excess
        rotation had it not been rebuilt, (W T)^2 / 3 (`clip_repair.PeakRepair`), then
        optionally three more: the variance of the excess the touchdown fit gave it (rad^2,
        `clip_repair._fitted_covariance`; 0 where not fitted), and a seventh: the position
        variance (m^2 per axis) that the fitted excesses' errors leave at the footfall, booked
        with the unexplained touchdowns' position errors as one sum (`_book_position_sigma`:
        the same cause, the clipped axis in the same phase of every stride, so one sign; on
        the Koroglu runs the clipped strides come out short on every run,
        `bench/clip_fit_noise.py`). Heading parts are
        h(u) = sum_i u_i (e_z . C_bn e_i)^2. The fitted excess's h is booked at once as a heading
        kick about this position (a consider term, `_book_unexplained`'s kicks): the fit read
        the touchdown velocity, which sees the tilt part of the excess, not its heading part,
        and in the attitude block the next innovations would turn the heading through it. The
        unknown excess's h, less the fitted one's, is kept for the stride (not in `cov`): if
        the stride's touchdown ZUPT is impossible under the model, the rebuild did not recover
        the rotation, and `_book_unexplained` books it as a heading kick."""
        c = quaternion_to_dcm_tuple(self.q)
        cov = self.cov.copy()
        cov[kalman.ATT, kalman.ATT] += (c * np.asarray(variances_rad2, dtype=float)) @ c.T
        self.cov = cov
        if unknown_rad2 is None:
            return
        vertical = [c[2, i] * c[2, i] for i in range(3)]
        unknown = float(sum(u * z for u, z in zip(unknown_rad2[:3], vertical, strict=True)))
        fitted = 0.0
        if len(unknown_rad2) >= 6:
            fitted = float(sum(u * z for u, z in zip(unknown_rad2[3:6], vertical, strict=True)))
        self._clip_heading_var += max(unknown - fitted, 0.0)
        if len(unknown_rad2) > 6 and unknown_rad2[6] > 0.0:
            self._book_position_sigma(math.sqrt(unknown_rad2[6]))
        if fitted > 0.0:
            self._book_heading_kick(fitted)

    def add_position_noise(self, variance_m2: float) -> None:
        """Add position noise of ``variance_m2`` (m^2) per NED axis (the same in xi: J leaves
        the position block alone)."""
        cov = self.cov.copy()  # a new array: callers may hold the previous one
        cov[kalman.POS, kalman.POS] += variance_m2 * np.eye(3)
        self.cov = cov

    def add_heading_noise(self, variance_rad2: float) -> None:
        """Rotation noise about the NED vertical (a heading kick), variance in rad^2."""
        self.add_rotation_noise((0.0, 0.0, 1.0), variance_rad2)

    # -- updates ------------------------------------------------------------------------------
    def zero_velocity_update(self, stance_velocity_mps=None) -> float:
        """ZUPT: the foot's velocity is measured as zero (or a given stance velocity z), noise w.

        Innovation y = z - v_est, R = r_k I (Joseph form). Standard: H = [0 I 0 ...].
        Invariant, on xi: y = dx_v - [z x] dx_R to first order, so H = [-[z x] I 0 ...], which
        is [0 I 0 ...] for a ZUPT (z = 0) whatever the estimate. Returns the NIS (NaN for a
        decimated sample).

        Correlated ZUPTs: a foot on the ground is never perfectly still; its residual velocity
        (sigma w) is correlated over a time tau, so the samples within tau carry about one
        measurement's information. The stance's ZUPTs are therefore decimated: the first of
        each stance and then every m-th, m = max(1, round(tau / dt)), with the variance
        r = w^2 tau / (m dt) (w^2 when tau <= dt): the information per second of stance,
        1 / (w^2 tau), does not grow with the sample rate (tau = 0: the paper's independent
        ZUPTs at every sample).

        Stance velocity common to a stance: besides its fast part (sigma w, correlated over
        tau), the foot's residual stance velocity has a part b common to the whole stance (slow
        heel-to-toe roll, slip; sigma s per axis). Every ZUPT of the stance measures b as zero,
        so the estimate moves by b through the stance (the foot did not, or the other way
        round) and leaves the ground with a velocity error b that no ZUPT of that stance could
        remove: the position drifts by about b T over the stride of length T. At the first ZUPT
        of the next stance the position covariance gets s^2 T^2 per NED axis, T the time since
        the previous stance began, at most MAX_STRIDE_S (a stand is not a footfall). Position
        only: the estimates are unchanged, since no ZUPT gain reads the position block.

        Rolling foot: a foot in stance still rolls about its ground contact (heel, then the
        ball of the foot; about -10 deg/s walking, -40 deg/s running, toe down), so the IMU,
        h above that contact, moves at omega x (h up_b) (up_b: the body's specific force
        direction, vertical at rest) while every ZUPT pins it at zero. The velocity lost is
        h w, w = C_nb (omega_b x up_b) (1/s), and it stays lost over the stride: the position
        falls short by about h w_k T_k per stride k (w_k: the mean over stance k's ZUPTs, T_k
        its stride period, at most MAX_STRIDE_S), along the walk. The lever h is one unknown of
        the mounting for the whole walk (sigma ``roll_lever_sigma_m``), so the strides' errors
        add up: the horizontal position covariance carries the rank-one consider term
        h^2 u u^T, u = sum_k w_k T_k (north / east, booked at the first ZUPT of the stance
        after stride k; `_grow_kick_cov`). Like a scale error it grows along a straight walk
        and cancels over a loop; a still foot adds nothing. Position only: the estimates are
        unchanged.

        Gyro scale factor: a scale-factor / misalignment error e about the vertical (sigma s,
        datasheet) measures a turn of dpsi as (1 + e) dpsi. Its stride-to-stride part: at the
        first ZUPT of a stance, heading noise of variance (s * dpsi)^2, dpsi the foot's rotation
        about the vertical since the previous stance's first ZUPT (`_turn_about_vertical`: no
        sensor axis is read, so any mounting gives the same dpsi). Its constant part (one e for
        the whole walk) turns the heading by e D after a net turn D = sum_k dpsi_k (signed; a
        foot's wobble cancels in it), linear in D (a 360 deg loop: s * 6.3 rad), and each turn
        rotates the track after it about the place p_k where it was made: the position is off
        by e u, u = e_z x sum_k dpsi_k (p - p_k) = e_z x (D p - sum_k dpsi_k p_k). That is
        carried as a consider term s^2 u u^T of the horizontal position covariance
        (`_grow_kick_cov`; the sums D and sum_k dpsi_k p_k are kept), not in the attitude block:
        no gain reads it, the estimates are those of the per-step model alone; its heading part
        s^2 D^2 is `heading_scale_variance_rad2`.

        Impossible innovations (NIS above ``innovation_gate``): the update is still made (the
        velocity reset, the tilt corrected) but, with 15 states, holds the bias estimates
        (`_bias_held_update`), and the error the model did not carry is booked
        (`_book_unexplained`). The held update drops the heading's covariance C with the
        vertical gyro bias (rad^2/s), which would have grown the heading variance by -2 C t
        over the time t after it (psi - b t; C < 0, the heading error being the integral of
        -b): the dropped -C's are summed and each stride of length T (stance start to stance
        start, not capped: a stand drifts too) adds heading noise -2 C T at its first ZUPT,
        about the vertical, which a z = 0 ZUPT reads only through the touchdown velocity
        (H = [0 I 0] on xi): the estimates barely move (real runs 1.700 -> 1.698 m mean RMSE).
        Measured (`bench/nees_grid.py`, 300-s loops, 20 seeds): without it the default grade's
        NEES was 4.8-5.1 on walks (heading NEES 20), the innovation gate off 2.0; with it 0.85
        (heading NEES 1.2), conservative: a random walk where the lost term is a ramp."""
        k = self._zupts_in_stance = self._zupts_in_stance + 1
        self._zupted = True
        dt_s = self._last_dt_s
        if self._zupt_var_dt[0] != dt_s:
            ratio = self.zupt_correlation_s / dt_s if dt_s > 0.0 else 0.0
            every = max(1, int(round(ratio)))
            self._zupt_var_dt = (dt_s, self.zupt_var * max(1.0, ratio / every), every)
        _, var, every = self._zupt_var_dt
        if every > 1 and (k - 1) % every:
            return math.nan
        clip_var = 0.0
        if k == 1:
            clip_var, self._clip_heading_var = self._clip_heading_var, 0.0
            stride = self._stride_s
            if stride is not None and self._heading_bias_dropped > 0.0:
                self.add_heading_noise(2.0 * self._heading_bias_dropped * stride)
            if stride is not None and self.stance_velocity_var > 0.0:
                stride = min(stride, MAX_STRIDE_S)
                self.add_position_noise(self.stance_velocity_var * stride * stride)
            roll = self._roll
            if stride is not None and roll[2] > 0.0:
                span = min(stride, MAX_STRIDE_S) / roll[2]
                u = self._roll_u
                u[0] += roll[0] * span
                u[1] += roll[1] * span
            self._roll = roll = [0.0, 0.0, 0.0]
            self._stride_s = 0.0
        if self.roll_lever_var > 0.0:
            wx, wy, wz = self._w_prev
            fx, fy, fz = self._f_body_prev
            f = math.sqrt(fx * fx + fy * fy + fz * fz)
            if f > 0.0:  # omega x up_b (1/s), up_b the body's specific force direction
                roll = self._roll
                rn, re, _ = _rotate(self.q, (wy * fz - wz * fy) / f, (wz * fx - wx * fz) / f,
                                    (wx * fy - wy * fx) / f)
                roll[0] += rn
                roll[1] += re
                roll[2] += 1.0
        if k == 1 and self.gyro_scale_var > 0.0:
            if self._q_at_last_stance is not None:
                turn = _turn_about_vertical(self.q, self._q_at_last_stance)
                self.add_heading_noise(self.gyro_scale_var * turn * turn)
                d = self._turns
                d[0] += turn
                d[1] += turn * self.pos[0]
                d[2] += turn * self.pos[1]
            self._q_at_last_stance = self.q
        v = self.vel
        if stance_velocity_mps is None or not any(stance_velocity_mps):
            innovation = (-v[0], -v[1], -v[2])
            z = None
        else:
            z = stance_velocity_mps
            innovation = (z[0] - v[0], z[1] - v[1], z[2] - v[2])
        cov = self._to_invariant() if self._invariant else self.cov
        h = None
        if self._invariant and z is not None:
            h = np.zeros((3, self.n))
            h[:, kalman.VEL] = np.eye(3)
            h[:, kalman.ATT] = -kalman._skew(z)
            dx, cov_post, nis = kalman.joseph_update(cov, h, np.eye(3) * var,
                                                     np.array(innovation))
        else:
            dx, cov_post, nis = kalman.velocity_update(cov, innovation, var)
        gate = self.innovation_gate
        unexplained, dropped = 0.0, None
        if gate > 0.0 and nis > gate:
            if self.n == 15:
                dx, cov_post, dropped = _bias_held_update(cov, h, var, innovation)
            hph = cov[kalman.VEL, kalman.VEL] if h is None else h @ cov @ h.T
            # the stance-common velocity s is in every innovation of the stance (modelled,
            # though in the position only): the gate tests against r + s^2
            unexplained = _unexplained_variance(hph, innovation,
                                                var + self.stance_velocity_var, gate)
        self._apply(dx.tolist())
        self.cov = self._to_ned(cov_post) if self._invariant else cov_post
        if dropped is not None:
            # the heading's covariance C with the vertical gyro bias b (u . b_g, u the vertical
            # in the sensor frame; the same in xi and NED) was dropped with the rest: the
            # heading error after it, psi - b t (F[ATT, BG] = -C_bn), then has variance
            # A + B t^2, not A - 2 C t + B t^2; the part -2 C t is booked as heading growth at
            # each stride (C < 0: the heading error is the integral of -b; C > 0 would shrink
            # it, and dropping that is conservative)
            c = self.c_bn[2]
            self._heading_bias_dropped += max(-float(dropped @ c), 0.0)
        swing_s, self._since_zupt_s = self._since_zupt_s, 0.0
        if unexplained > 0.0:
            self.gated_zupts += 1
            tilt_sq = dx[0] * dx[0] + dx[1] * dx[1] if k == 1 else 0.0
            self._book_unexplained(unexplained, swing_s, float(tilt_sq), clip_var)
        if self._kicks[0] > 0.0 or self.gyro_scale_var > 0.0 or self.roll_lever_var > 0.0:
            self._grow_kick_cov()
        if k == 1 and self._invariant:
            self._grow_heading_moment()
        return nis

    def _grow_heading_moment(self) -> None:
        """Invariant filter, at the first ZUPT of a stance: make the horizontal position
        covariance cover the second moment of the position error under the filter's own
        heading uncertainty through the exact rotation (`heading_position_moment`), not only
        its first order. With ZUPTs heading is unobservable and its sigma grows without bound
        (ARW, the vertical gyro bias prior: 139 deg after 2 h at 100 deg/h); the first-order
        covariance then puts all of it along e_z x p and none radially, where a heading error
        of tens of degrees moves the track by |p| (1 - cos psi) (README, consistency).

        A consider term like `_grow_kick_cov`'s: the position block gets the positive part
        [E - F]_+ of the exact second moment E minus the first-order block F (the block without
        the term last added), so it covers both E and F and the whole covariance stays positive
        semi-definite; no gain reads it (ZUPTs read velocity), the estimates are unchanged."""
        cov = self.cov
        old = self._heading_moment
        var = float(cov[2, 2])
        if not var > 0.0:
            return
        p_n, p_e, p_d = self.pos
        # rows of (psi, x_n, x_e) in the NED error state: x = dp + [p x] phi
        rows = np.zeros((3, self.n))
        rows[0, 2] = 1.0
        rows[1, 6], rows[1, 2], rows[1, 1] = 1.0, p_e, -p_d
        rows[2, 7], rows[2, 0], rows[2, 2] = 1.0, p_d, -p_n
        m = rows @ cov @ rows.T
        f_nn, f_ne, f_ee = cov[6, 6] - old[0], cov[6, 7] - old[1], cov[7, 7] - old[2]
        x_nn, x_ne, x_ee = m[1, 1] - old[0], m[1, 2] - old[1], m[2, 2] - old[2]
        c_n, c_e = m[1, 0], m[2, 0]
        e = heading_position_moment(var, c_n, c_e, x_nn - c_n * c_n / var,
                                    x_ne - c_n * c_e / var, x_ee - c_e * c_e / var, p_n, p_e)
        new = _psd_part(e[0] - f_nn, e[1] - f_ne, e[2] - f_ee)
        self._heading_moment = new
        cov = cov.copy()  # a new array: callers may hold the previous one
        cov[6, 6] += new[0] - old[0]
        cov[6, 7] += new[1] - old[1]
        cov[7, 6] += new[1] - old[1]
        cov[7, 7] += new[2] - old[2]
        self.cov = cov

    def _book_unexplained(self, variance_m2_s2: float, swing_s: float,
                          tilt_sq_rad2: float, clip_heading_var_rad2: float = 0.0) -> None:
        """Book an impossible ZUPT innovation's unexplained part a (m^2/s^2 per axis, the
        variance that, added to the velocity block, brings the NIS down to the gate; the NIS
        here counts the stance-common velocity s^2 as noise, since every ZUPT sees it;
        `_unexplained_variance`), T the swing before it (time since the previous ZUPT, at least
        one sample, at most MAX_STRIDE_S).

        The update itself is made in full (no rejection, so no lock-out: the foot is at rest
        and the tilt it reveals is needed). What the model did not carry:
        - position: that velocity error grew over the swing and moved the position by about
          b = sqrt(a) T / 2 per axis (linear growth), which no ZUPT removes. Successive
          impossible innovations share their cause (the same unmodelled error, e.g. a clipped
          axis, in the same phase of every stride), so their position errors add up with one
          sign, not at random: on the Koroglu runs the path length is off by -12 to +13 %, one
          sign per run, and the median along-track error up to 7 sigma
          (`bench/running_diagnostics.py`).
          The booked sigma per NED axis is therefore the sum S of the b_k since alignment (full
          correlation, the bound; independent bookings gave sqrt(sum b_k^2)): each booking adds
          (S + b)^2 - S^2 = 2 S b + b^2 per axis;
        - heading (at the first ZUPT of a stance only; later in the stance T is the decimation
          interval and an unexplained velocity is the foot still moving, not a rotation): the
          unmodelled rotation behind it (clipped or saturated gyro axes) has, if isotropic, a
          heading part as large as its tilt part, which no ZUPT sees. The tilt part is bounded
          twice: by the velocity it left, a / (g T)^2 (v = g theta T; other unmodelled errors,
          such as a saturated accelerometer at impact, leave velocity too), and by the tilt
          correction this update made, |r_xy|^2 (``tilt_sq_rad2``; it includes the modelled
          part): the kick's variance is the smaller. It is carried as a consider term, not in
          the filter's attitude block: the track after the kick at p_k turns about p_k, adding
          s^2 (e_z x (p - p_k)) (e_z x (p - p_k))^T to the horizontal position covariance
          (`_grow_kick_cov`) without entering any gain. (In the attitude block the later
          clipped strides' large innovations turned the heading by tens of degrees through
          it: measured on the Koroglu runs, README.)
        Estimates are unchanged: no ZUPT gain reads the position block."""
        t = min(max(swing_s, self._last_dt_s), MAX_STRIDE_S)
        g_t = self.gravity_m_s2 * t
        self._book_position_sigma(math.sqrt(variance_m2_s2) * t / 2.0)
        kick = 0.0
        if tilt_sq_rad2 > 0.0 and g_t > 0.0:
            kick = min(variance_m2_s2 / (g_t * g_t), tilt_sq_rad2)
        kick = max(kick, clip_heading_var_rad2)
        if kick > 0.0:
            self._book_heading_kick(kick)

    def _book_heading_kick(self, variance_rad2: float) -> None:
        """A heading kick of ``variance_rad2`` (rad^2) at the current position, carried in the
        position covariance only (`_grow_kick_cov`'s sums)."""
        n, e = self.pos[0], self.pos[1]
        k = self._kicks
        k[0] += variance_rad2
        k[1] += variance_rad2 * n
        k[2] += variance_rad2 * e
        k[3] += variance_rad2 * n * n
        k[4] += variance_rad2 * n * e
        k[5] += variance_rad2 * e * e

    def _book_position_sigma(self, sigma_m: float) -> None:
        """Book a position error of sigma b (m per NED axis) that shares its cause with the
        ones booked before (`_book_unexplained`, `add_body_rotation_noise`): the booked sigma is
        their sum S, so the position covariance gets (S + b)^2 - S^2 = 2 S b + b^2 per axis."""
        booked = self._booked_sigma_m
        self._booked_sigma_m = booked + sigma_m
        cov = self.cov.copy()  # a new array: callers may hold the previous one
        cov[kalman.POS, kalman.POS] += (2.0 * booked + sigma_m) * sigma_m * np.eye(3)
        self.cov = cov

    def _grow_kick_cov(self) -> None:
        """Bring the heading kicks' consider term of the horizontal position covariance to the
        current position: sum_k s_k^2 (e_z x d_k)(e_z x d_k)^T, d_k = p - p_k, from the six
        moments (O(1)), plus the gyro scale error's s^2 u u^T, u = e_z x sum_k dpsi_k d_k
        (`zero_velocity_update`), and the rolling foot's h^2 u u^T, u = sum_k w_k T_k (the
        same); the change since the last ZUPT is added (it may shrink as
        the track comes back towards the kicks; the term itself stays positive semi-definite)."""
        s0, s1n, s1e, s2nn, s2ne, s2ee = self._kicks
        n, e = self.pos[0], self.pos[1]
        m_nn = s0 * n * n - 2.0 * n * s1n + s2nn
        m_ee = s0 * e * e - 2.0 * e * s1e + s2ee
        m_ne = s0 * n * e - n * s1e - e * s1n + s2ne
        # the scale error's rank-one term: s^2 u u^T with u = e_z x (D p - sum_k dpsi_k p_k)
        d0, d1n, d1e = self._turns
        s2 = self.gyro_scale_var
        wn, we = d0 * n - d1n, d0 * e - d1e
        # e_z x (d_n, d_e, 0) = (-d_e, d_n, 0)
        new = (m_ee + s2 * we * we, -m_ne - s2 * wn * we, m_nn + s2 * wn * wn)
        # the rolling foot's rank-one term h^2 u u^T, u = sum_k w_k T_k
        h2 = self.roll_lever_var
        un, ue = self._roll_u
        new = (new[0] + h2 * un * un, new[1] + h2 * un * ue, new[2] + h2 * ue * ue)
        old = self._kick_cov
        self._kick_cov = new
        cov = self.cov.copy()
        cov[6, 6] += new[0] - old[0]
        cov[6, 7] += new[1] - old[1]
        cov[7, 6] += new[1] - old[1]
        cov[7, 7] += new[2] - old[2]
        self.cov = cov

    @property
    def heading_kick_variance_rad2(self) -> float:
        """The summed variance of the heading kicks booked as consider terms (rad^2): not in
        the attitude block of `cov` (`_book_unexplained`)."""
        return self._kicks[0]

    @property
    def heading_rotation_covariance_m2(self) -> np.ndarray:
        """The exact-rotation term of the heading uncertainty in the horizontal position
        covariance, as last added (2x2, north / east, m^2; `_grow_heading_moment`): `cov`
        minus it is the first-order covariance."""
        nn, ne, ee = self._heading_moment
        return np.array([[nn, ne], [ne, ee]])

    @property
    def heading_scale_variance_rad2(self) -> float:
        """The constant gyro scale error's heading variance s^2 D^2 (rad^2, D the net turn
        since alignment): carried in the position covariance only, not in the attitude block
        of `cov` (`zero_velocity_update`)."""
        return self.gyro_scale_var * self._turns[0] ** 2

    def zero_angular_rate_update(self, gyro_rad_s) -> float:
        """ZARU (15 states): at rest the gyro reads its bias; y = gyro - b_g, H picks b_g (in
        both formulations: J leaves the bias errors alone)."""
        h = np.zeros((3, self.n))
        h[:, kalman.BG] = np.eye(3)
        innovation = np.asarray(gyro_rad_s, dtype=float) - np.array(self.bg)
        cov = self._to_invariant() if self._invariant else self.cov
        dx, cov, nis = kalman.joseph_update(cov, h, np.eye(3) * self.zaru_var, innovation)
        self._apply(dx.tolist())
        self.cov = self._to_ned(cov) if self._invariant else cov
        return nis

    def _to_invariant(self) -> np.ndarray:
        """J^-1 cov J^-T at the current estimate: the covariance of the invariant error."""
        v, p = self.vel, self.pos
        self._j_inv_flat[self._j_idx] = (-v[2], v[1], v[2], -v[0], -v[1], v[0],
                                         -p[2], p[1], p[2], -p[0], -p[1], p[0])  # [v x], [p x]
        j_inv = self._j_inv
        return _dot(_dot(j_inv, self.cov), j_inv.T)

    def _to_ned(self, cov_invariant: np.ndarray) -> np.ndarray:
        """J P J^T at the current (corrected) estimate: back to NED error coordinates."""
        v, p = self.vel, self.pos
        self._j_flat[self._j_idx] = (v[2], -v[1], -v[2], v[0], v[1], -v[0],
                                     p[2], -p[1], -p[2], p[0], p[1], -p[0])  # -[v x], -[p x]
        j = self._j
        return _dot(_dot(j, cov_invariant), j.T)

    def _apply(self, dx) -> None:
        """Feed the error estimate dx back. Standard: q <- exp(phi) q, v += dv, p += dp.
        Invariant (dx = -xi): X <- exp(dx) X on SE_2(3), i.e. with r = dx_R, q <- exp(r) q,
        v <- Exp(r) v + J(r) dx_v, p <- Exp(r) p + J(r) dx_p, J(r) the exact left Jacobian
        (`_left_jacobian_apply`). Exact matters after a clipped running swing (corrections of
        1-2 rad): since Exp(r) = I + J(r) [r x], a position correction dx_p = -r x p (the part of
        xi_p that only re-expresses the rotation about the origin) leaves p unchanged for any r,
        whereas J ~ I + [r x] / 2 moved p by about |r|^3 |p| / 6 (tens of metres at 50 m from
        the origin) and could diverge. Both: b += db."""
        rx, ry, rz = dx[0], dx[1], dx[2]
        self.q = _rotated_quaternion(self.q, rx, ry, rz, True)
        v, p = self.vel, self.pos
        if self._invariant:
            v, p = _small_rotation(rx, ry, rz, v), _small_rotation(rx, ry, rz, p)
            jv = _left_jacobian_apply(rx, ry, rz, dx[3], dx[4], dx[5])
            jp = _left_jacobian_apply(rx, ry, rz, dx[6], dx[7], dx[8])
            self.vel = (v[0] + jv[0], v[1] + jv[1], v[2] + jv[2])
            self.pos = (p[0] + jp[0], p[1] + jp[1], p[2] + jp[2])
        else:
            self.vel = (v[0] + dx[3], v[1] + dx[4], v[2] + dx[5])
            self.pos = (p[0] + dx[6], p[1] + dx[7], p[2] + dx[8])
        if self.n == 15:
            bg, ba = self.bg, self.ba
            self.bg = (bg[0] + dx[9], bg[1] + dx[10], bg[2] + dx[11])
            self.ba = (ba[0] + dx[12], ba[1] + dx[13], ba[2] + dx[14])
            pw, pf = self._w_prev, self._f_body_prev
            self._w_prev = (pw[0] - dx[9], pw[1] - dx[10], pw[2] - dx[11])
            self._f_body_prev = (pf[0] - dx[12], pf[1] - dx[13], pf[2] - dx[14])
        # f_nav of the previous sample with the corrected attitude and bias
        self._f_nav_prev = _rotate(self.q, *self._f_body_prev)
