"""Kalman filter building blocks as pure functions (no state, no ROS).

Error-state model of a strapdown INS in the NED navigation frame (paper Sec. II).
State order: attitude error phi (rad, 0:3), velocity error (m/s, 3:6), position error (m, 6:9),
and with 15 states gyro bias error (rad/s, 9:12) and accelerometer bias error (m/s^2, 12:15).
Errors are truth minus estimate; the attitude error is defined by C_true = (I + [phi x]) C_est.

Continuous dynamics (white noise densities n_g ~ ARW, n_a ~ VRW, bias random walks):
    phi_dot = -C (b_g + n_g)        v_dot = -[f_n x] phi - C (b_a + n_a)        p_dot = v
Discretised to first order in dt, as the paper's analysis does (eqs. 1-5):
    Phi = I + A dt,  Q = diag(ARW^2, VRW^2, 0, sigma_bg^2, sigma_ba^2) * dt
(the body-to-nav rotation leaves isotropic white noise isotropic, so Q needs no C).
"""

from __future__ import annotations

import numpy as np

ATTITUDE = slice(0, 3)
VELOCITY = slice(3, 6)
POSITION = slice(6, 9)
GYRO_BIAS = slice(9, 12)
ACCEL_BIAS = slice(12, 15)


def transition_matrix(specific_force_nav_m_s2, c_bn, dt_s: float, n_states: int = 9,
                      out: np.ndarray | None = None) -> np.ndarray:
    """Discrete error-state transition Phi = I + A dt (first order) for one sample.

    specific_force_nav_m_s2: f in NED (m/s^2); c_bn: body-to-NED rotation; dt_s: step (s).
    ``out`` may be a reused (n, n) array whose constant entries already hold the identity and
    dt blocks; only the time-varying blocks are written then.
    """
    if out is None:
        out = np.eye(n_states)
        out[POSITION, VELOCITY] = np.eye(3) * dt_s
    f = specific_force_nav_m_s2
    fx, fy, fz = f[0] * dt_s, f[1] * dt_s, f[2] * dt_s
    # -[f x] dt
    out[3, 0] = 0.0
    out[3, 1] = fz
    out[3, 2] = -fy
    out[4, 0] = -fz
    out[4, 1] = 0.0
    out[4, 2] = fx
    out[5, 0] = fy
    out[5, 1] = -fx
    out[5, 2] = 0.0
    out[POSITION, VELOCITY] = np.eye(3) * dt_s
    if n_states == 15:
        out[ATTITUDE, GYRO_BIAS] = -c_bn * dt_s
        out[VELOCITY, ACCEL_BIAS] = -c_bn * dt_s
    return out


def process_noise(dt_s: float, arw_rad_per_sqrt_s: float, vrw_m_s_per_sqrt_s: float,
                  n_states: int = 9, gyro_bias_rw_rad_s_per_sqrt_s: float = 0.0,
                  accel_bias_rw_m_s2_per_sqrt_s: float = 0.0) -> np.ndarray:
    """Discrete process noise Q (first order) for one step of ``dt_s`` seconds."""
    diag = [arw_rad_per_sqrt_s**2] * 3 + [vrw_m_s_per_sqrt_s**2] * 3 + [0.0] * 3
    if n_states == 15:
        diag += [gyro_bias_rw_rad_s_per_sqrt_s**2] * 3 + [accel_bias_rw_m_s2_per_sqrt_s**2] * 3
    return np.diag(np.array(diag) * dt_s)


def propagate_covariance(p: np.ndarray, phi: np.ndarray, q: np.ndarray) -> np.ndarray:
    """P <- Phi P Phi^T + Q."""
    return phi @ p @ phi.T + q


def joseph_update(p: np.ndarray, h: np.ndarray, r: np.ndarray, innovation: np.ndarray):
    """Kalman update in Joseph form.

    Returns (dx, P_posterior, normalized_innovation_squared). The Joseph form
    (I - KH) P (I - KH)^T + K R K^T keeps P symmetric positive semi-definite.
    """
    s = h @ p @ h.T + r
    ph_t = p @ h.T
    k = np.linalg.solve(s, ph_t.T).T
    dx = k @ innovation
    i_kh = np.eye(p.shape[0]) - k @ h
    p_new = i_kh @ p @ i_kh.T + k @ r @ k.T
    p_new = 0.5 * (p_new + p_new.T)
    nis = float(innovation @ np.linalg.solve(s, innovation))
    return dx, p_new, nis


def velocity_update(p: np.ndarray, innovation_mps: np.ndarray, variance_m2_s2: float):
    """Joseph-form update for a direct velocity measurement (H = [0 I 0 ...], R = w^2 I).

    The same arithmetic as `joseph_update` for that H and R, written with the block structure
    so one update costs a few small products. Returns (dx, P_posterior, nis).
    """
    n = p.shape[0]
    s = p[VELOCITY, VELOCITY] + np.eye(3) * variance_m2_s2
    s_inv = np.linalg.inv(s)
    k = p[:, VELOCITY] @ s_inv
    dx = k @ innovation_mps
    i_kh = np.eye(n)
    i_kh[:, VELOCITY] -= k
    p_new = i_kh @ p @ i_kh.T + (variance_m2_s2 * k) @ k.T
    p_new = 0.5 * (p_new + p_new.T)
    nis = float(innovation_mps @ s_inv @ innovation_mps)
    return dx, p_new, nis
