"""Error-state EKF for a foot-mounted strapdown INS with zero-velocity updates.

Nominal state (navigation frame NED, SI): attitude C_bn (sensor body to NED), velocity (m/s),
position (m), and with 15 states gyro bias (rad/s) and accelerometer bias (m/s^2). The error
state, its dynamics and its discretisation are those of `kalman` (paper Sec. II, eqs. 1-5).

Mechanization per sample (second order): attitude by the exact exponential map of the mean
angular rate over the step, velocity by the trapezoid of the specific force in NED plus gravity
(0, 0, g), position by the trapezoid of velocity. After each update the estimated errors are fed
back into the nominal state and the error mean is reset to zero.
"""

from __future__ import annotations

import numpy as np

from . import kalman
from .so3 import exp_so3


class ZuptEkf:
    """The filter core: knows samples, time steps and pseudo-measurements; no ROS, no I/O."""

    def __init__(self, *, n_states: int, arw_rad_per_sqrt_s: float, vrw_m_s_per_sqrt_s: float,
                 zupt_sigma_mps: float, gyro_bias_rw_rad_s_per_sqrt_s: float = 0.0,
                 accel_bias_rw_m_s2_per_sqrt_s: float = 0.0, zaru_sigma_rad_s: float = 0.0):
        if n_states not in (9, 15):
            raise ValueError("n_states must be 9 or 15")
        self.n = n_states
        self.arw = arw_rad_per_sqrt_s
        self.vrw = vrw_m_s_per_sqrt_s
        self.bg_rw = gyro_bias_rw_rad_s_per_sqrt_s
        self.ba_rw = accel_bias_rw_m_s2_per_sqrt_s
        self.zupt_var = zupt_sigma_mps**2
        self.zaru_var = zaru_sigma_rad_s**2
        self._q_cache = (None, None)
        self._phi = np.eye(n_states)
        self.c_bn = np.eye(3)
        self.v = np.zeros(3)
        self.p = np.zeros(3)
        self.bg = np.zeros(3)
        self.ba = np.zeros(3)
        self.cov = np.zeros((n_states, n_states))
        self.gravity_n = np.zeros(3)
        self._w_prev = np.zeros(3)
        self._f_body_prev = np.zeros(3)
        self._f_nav_prev = np.zeros(3)
        self.last_nis = float("nan")

    # -- set-up -------------------------------------------------------------------------------
    def initialize(self, c_bn, gravity_m_s2: float, gyro_rad_s, accel_m_s2, cov0: np.ndarray,
                   position_m=None, velocity_mps=None, gyro_bias_rad_s=None) -> None:
        """Start the nominal state at rest with the last raw sample (for the trapezoid)."""
        self.c_bn = np.array(c_bn, dtype=float)
        self.gravity_n = np.array([0.0, 0.0, float(gravity_m_s2)])
        self.p = np.zeros(3) if position_m is None else np.array(position_m, dtype=float)
        self.v = np.zeros(3) if velocity_mps is None else np.array(velocity_mps, dtype=float)
        if gyro_bias_rad_s is not None:
            self.bg = np.array(gyro_bias_rad_s, dtype=float)
        self.cov = np.array(cov0, dtype=float)
        self._w_prev = np.asarray(gyro_rad_s, dtype=float) - self.bg
        self._f_body_prev = np.asarray(accel_m_s2, dtype=float) - self.ba
        self._f_nav_prev = self.c_bn @ self._f_body_prev

    def _process_noise(self, dt_s: float) -> np.ndarray:
        key, q = self._q_cache
        if key != dt_s:
            q = kalman.process_noise(dt_s, self.arw, self.vrw, self.n, self.bg_rw, self.ba_rw)
            self._q_cache = (dt_s, q)
        return q

    # -- prediction ---------------------------------------------------------------------------
    def propagate(self, dt_s: float, gyro_rad_s, accel_m_s2) -> None:
        """Strapdown step over ``dt_s`` to this sample, and P <- Phi P Phi^T + Q (eq. 1-5)."""
        w = gyro_rad_s - self.bg
        f_body = accel_m_s2 - self.ba
        self.c_bn = self.c_bn @ exp_so3((self._w_prev + w) * (0.5 * dt_s))
        f_nav = self.c_bn @ f_body
        f_mid = (self._f_nav_prev + f_nav) * 0.5
        v_new = self.v + (f_mid + self.gravity_n) * dt_s
        self.p = self.p + (self.v + v_new) * (0.5 * dt_s)
        self.v = v_new
        phi = kalman.transition_matrix(f_mid, self.c_bn, dt_s, self.n, out=self._phi)
        self.cov = phi @ self.cov @ phi.T + self._process_noise(dt_s)
        self._w_prev = w
        self._f_body_prev = f_body
        self._f_nav_prev = f_nav

    # -- updates ------------------------------------------------------------------------------
    def zero_velocity_update(self, stance_velocity_mps=None) -> float:
        """ZUPT: the foot's velocity is measured as zero (or a given stance velocity), noise w.

        Innovation y = z - v_est, H = [0 I 0 ...], R = w^2 I (Joseph form). Returns the NIS.
        """
        z = 0.0 if stance_velocity_mps is None else stance_velocity_mps
        innovation = z - self.v
        dx, self.cov, nis = kalman.velocity_update(self.cov, innovation, self.zupt_var)
        self._apply(dx)
        self.last_nis = nis
        return nis

    def zero_angular_rate_update(self, gyro_rad_s) -> float:
        """ZARU (15 states): at rest the gyro reads its bias; y = gyro - b_g, H picks b_g."""
        h = np.zeros((3, self.n))
        h[:, kalman.GYRO_BIAS] = np.eye(3)
        innovation = np.asarray(gyro_rad_s, dtype=float) - self.bg
        dx, self.cov, nis = kalman.joseph_update(self.cov, h, np.eye(3) * self.zaru_var,
                                                 innovation)
        self._apply(dx)
        return nis

    def _apply(self, dx: np.ndarray) -> None:
        """Feed the error estimate back (C <- exp([phi x]) C, v += dv, p += dp, b += db)."""
        self.c_bn = exp_so3(dx[0:3]) @ self.c_bn
        self.v = self.v + dx[3:6]
        self.p = self.p + dx[6:9]
        if self.n == 15:
            self.bg = self.bg + dx[9:12]
            self.ba = self.ba + dx[12:15]
            self._w_prev = self._w_prev - dx[9:12]
            self._f_body_prev = self._f_body_prev - dx[12:15]
        self._f_nav_prev = self.c_bn @ self._f_body_prev
