"""Error-state EKF for a foot-mounted strapdown INS with zero-velocity updates.

Nominal state (navigation frame NED, SI): attitude of the sensor body as a unit quaternion
q_bn (w, x, y, z; C_bn maps body to NED), velocity (m/s), position (m), and with 15 states gyro
bias (rad/s) and accelerometer bias (m/s^2). The error state, its dynamics and discretisation
are those of `kalman` (paper Sec. II, eqs. 1-5).

Mechanization per sample (second order): attitude by the exact exponential map of the rotation
vector of a linearly varying rate over the step (trapezoid + coning term, q <- q * exp(theta)),
velocity by the trapezoid of the specific force in NED plus gravity (0, 0, g), position by the
trapezoid of velocity. After each update the
estimated errors are fed back (q <- exp(phi / 2) * q, v += dv, p += dp, b += db) and the error
mean is reset to zero.

The nominal state is kept in plain Python floats: for 3- and 4-vectors that is several times
faster than small numpy arrays, and the filter runs once per IMU sample.
"""

from __future__ import annotations

import math

import numpy as np

from zupt_ros.core import kalman

_dot = np.dot  # less per-call overhead than @ on small arrays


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


def _dcm_entries(q, scale: float = 1.0) -> tuple:
    """The 9 entries of scale * C(q), row by row, as Python floats."""
    w, x, y, z = q
    xx, yy, zz, xy, xz, yz, wx, wy, wz = (x * x, y * y, z * z, x * y, x * z, y * z, w * x,
                                          w * y, w * z)
    t = 2.0 * scale
    return (scale - t * (yy + zz), t * (xy - wz), t * (xz + wy),
            t * (xy + wz), scale - t * (xx + zz), t * (yz - wx),
            t * (xz - wy), t * (yz + wx), scale - t * (xx + yy))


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


class ZuptEkf:
    """The filter core: knows samples, time steps and pseudo-measurements; no ROS, no I/O."""

    def __init__(self, *, n_states: int, arw_rad_per_sqrt_s: float, vrw_m_s_per_sqrt_s: float,
                 zupt_sigma_mps: float, gyro_bias_rw_rad_s_per_sqrt_s: float = 0.0,
                 accel_bias_rw_m_s2_per_sqrt_s: float = 0.0, zaru_sigma_rad_s: float = 0.0):
        if n_states not in (9, 15):
            raise ValueError("n_states must be 9 or 15")
        self.n = n_states
        self.zupt_var = zupt_sigma_mps**2
        self.zaru_var = zaru_sigma_rad_s**2
        self._q_rate = kalman.process_noise_diagonal_rate(
            arw_rad_per_sqrt_s, vrw_m_s_per_sqrt_s, n_states, gyro_bias_rw_rad_s_per_sqrt_s,
            accel_bias_rw_m_s2_per_sqrt_s)
        self._q_per_s = np.diag(self._q_rate)
        self._q_dt, self._q_step = None, None  # Q of the last step length
        self._phi = np.eye(n_states)
        self._phi_flat = self._phi.reshape(-1)  # a view, for the one indexed store per step
        self._phi_p = np.empty((n_states, n_states))  # scratch for Phi P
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
                   position_m=None, velocity_mps=None, gyro_bias_rad_s=None) -> None:
        """Start the nominal state with the last raw sample (the trapezoid's first point)."""
        self.q = _qnormalize(tuple(float(c) for c in q_bn))
        self.gravity_m_s2 = float(gravity_m_s2)
        self.pos = (0.0,) * 3 if position_m is None else tuple(float(c) for c in position_m)
        self.vel = (0.0,) * 3 if velocity_mps is None else tuple(float(c) for c in velocity_mps)
        if gyro_bias_rad_s is not None:
            self.bg = tuple(float(c) for c in gyro_bias_rad_s)
        self.cov = np.array(cov0, dtype=float)
        self._w_prev = tuple(float(gyro_rad_s[i]) - self.bg[i] for i in range(3))
        self._f_body_prev = tuple(float(accel_m_s2[i]) - self.ba[i] for i in range(3))
        self._f_nav_prev = _rotate(self.q, *self._f_body_prev)

    # -- prediction ---------------------------------------------------------------------------
    def propagate(self, dt_s: float, gyro_rad_s, accel_m_s2, clipped_gyro_axes=None) -> None:
        """Strapdown step over ``dt_s`` to this sample, and P <- Phi P Phi^T + Q (eqs. 1-5).
        ``clipped_gyro_axes``: (3,) bools of the gyro axes at full scale, or None (not used
        yet: the noise model for clipped samples goes here)."""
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
        phi = self._phi
        if self.n == 15:
            kalman.write_transition_15(self._phi_flat, fmx * dt_s, fmy * dt_s, fmz * dt_s, dt_s,
                                       _dcm_entries(q, -dt_s))  # -C(q) dt
        else:
            kalman.transition_matrix((fmx, fmy, fmz), None, dt_s, 9, out=phi)
        cov = _dot(_dot(phi, self.cov, out=self._phi_p), phi.T)
        if dt_s != self._q_dt:
            self._q_dt, self._q_step = dt_s, self._q_per_s * dt_s
        cov += self._q_step
        self.cov = cov
        self._w_prev = (wx, wy, wz)
        self._f_body_prev = (fbx, fby, fbz)
        self._f_nav_prev = f_nav

    # -- updates ------------------------------------------------------------------------------
    def zero_velocity_update(self, stance_velocity_mps=None) -> float:
        """ZUPT: the foot's velocity is measured as zero (or a given stance velocity), noise w.

        Innovation y = z - v_est, H = [0 I 0 ...], R = w^2 I (Joseph form). Returns the NIS.
        """
        v = self.vel
        if stance_velocity_mps is None:
            innovation = (-v[0], -v[1], -v[2])
        else:
            z = stance_velocity_mps
            innovation = (z[0] - v[0], z[1] - v[1], z[2] - v[2])
        dx, self.cov, nis = kalman.velocity_update(self.cov, innovation, self.zupt_var)
        self._apply(dx.tolist())
        return nis

    def zero_angular_rate_update(self, gyro_rad_s) -> float:
        """ZARU (15 states): at rest the gyro reads its bias; y = gyro - b_g, H picks b_g."""
        h = np.zeros((3, self.n))
        h[:, kalman.GYRO_BIAS] = np.eye(3)
        innovation = np.asarray(gyro_rad_s, dtype=float) - np.array(self.bg)
        dx, self.cov, nis = kalman.joseph_update(self.cov, h, np.eye(3) * self.zaru_var,
                                                 innovation)
        self._apply(dx.tolist())
        return nis

    def _apply(self, dx) -> None:
        """Feed the error estimate back: q <- exp(phi) q, v += dv, p += dp, b += db."""
        self.q = _rotated_quaternion(self.q, dx[0], dx[1], dx[2], True)
        v, p = self.vel, self.pos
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
