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

_dot, _array = np.dot, np.array  # np.dot has less per-call overhead than @ on small arrays

ATTITUDE = slice(0, 3)
VELOCITY = slice(3, 6)
POSITION = slice(6, 9)
GYRO_BIAS = slice(9, 12)
ACCEL_BIAS = slice(12, 15)


def _transition_indices_15() -> np.ndarray:
    """Flat indices of the 15-state Phi's time-varying entries, in `transition_matrix`'s order."""
    cells = [(3, 1), (3, 2), (4, 0), (4, 2), (5, 0), (5, 1), (6, 3), (7, 4), (8, 5)]
    cells += [(r, 9 + c) for r in range(3) for c in range(3)]
    cells += [(3 + r, 12 + c) for r in range(3) for c in range(3)]
    return np.array([r * 15 + c for r, c in cells])


_TRANSITION_INDICES_15 = _transition_indices_15()


def transition_matrix(specific_force_nav_m_s2, c_bn, dt_s: float, n_states: int = 9,
                      out: np.ndarray | None = None) -> np.ndarray:
    """Discrete error-state transition Phi = I + A dt (first order) for one sample.

    specific_force_nav_m_s2: f in NED (m/s^2, any 3-sequence); c_bn: body-to-NED rotation as a
    3x3 array or its 9 entries row by row (used by the 15-state model only); dt_s: step (s).
    ``out`` may be a reused (n, n) array holding a previous result of this function (or the
    identity); only the time-varying entries are written.
    """
    if out is None:
        out = np.eye(n_states)
    fx, fy, fz = (float(specific_force_nav_m_s2[0]) * dt_s,
                  float(specific_force_nav_m_s2[1]) * dt_s,
                  float(specific_force_nav_m_s2[2]) * dt_s)
    if n_states == 9:  # nine scalar stores beat one indexed assignment here
        out[3, 1], out[3, 2], out[4, 0], out[4, 2], out[5, 0], out[5, 1] = (
            fz, -fy, -fz, fx, fy, -fx)
        out[6, 3] = out[7, 4] = out[8, 5] = dt_s
        return out
    c = c_bn.ravel().tolist() if isinstance(c_bn, np.ndarray) else c_bn
    write_transition_15(out.reshape(-1), fx, fy, fz, dt_s, tuple(-x * dt_s for x in c))
    return out


def write_transition_15(phi_flat: np.ndarray, fx_dt: float, fy_dt: float, fz_dt: float,
                        dt_s: float, c_bn_times_minus_dt: tuple) -> None:
    """The hot path of `transition_matrix` for 15 states, in one indexed store.

    phi_flat: a flat (225,) view of a Phi array; f_dt: specific force (NED) times dt (m/s);
    c_bn_times_minus_dt: the 9 entries of -C_bn dt row by row, a tuple. Writes the
    velocity-from-attitude block -[f x] dt, the position-from-velocity block I dt, and -C dt for
    both the gyro and the accelerometer biases.
    """
    phi_flat[_TRANSITION_INDICES_15] = ((fz_dt, -fy_dt, -fz_dt, fx_dt, fy_dt, -fx_dt,
                                         dt_s, dt_s, dt_s)
                                        + c_bn_times_minus_dt + c_bn_times_minus_dt)


def process_noise_diagonal_rate(arw_rad_per_sqrt_s: float, vrw_m_s_per_sqrt_s: float,
                                n_states: int = 9, gyro_bias_rw_rad_s_per_sqrt_s: float = 0.0,
                                accel_bias_rw_m_s2_per_sqrt_s: float = 0.0) -> np.ndarray:
    """Diagonal of Q per second of propagation (Q = diag(rate) * dt)."""
    diag = [arw_rad_per_sqrt_s**2] * 3 + [vrw_m_s_per_sqrt_s**2] * 3 + [0.0] * 3
    if n_states == 15:
        diag += [gyro_bias_rw_rad_s_per_sqrt_s**2] * 3 + [accel_bias_rw_m_s2_per_sqrt_s**2] * 3
    return np.array(diag)


def process_noise(dt_s: float, arw_rad_per_sqrt_s: float, vrw_m_s_per_sqrt_s: float,
                  n_states: int = 9, gyro_bias_rw_rad_s_per_sqrt_s: float = 0.0,
                  accel_bias_rw_m_s2_per_sqrt_s: float = 0.0) -> np.ndarray:
    """Discrete process noise Q (first order) for one step of ``dt_s`` seconds."""
    return np.diag(process_noise_diagonal_rate(
        arw_rad_per_sqrt_s, vrw_m_s_per_sqrt_s, n_states, gyro_bias_rw_rad_s_per_sqrt_s,
        accel_bias_rw_m_s2_per_sqrt_s) * dt_s)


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


def velocity_update(p: np.ndarray, innovation_mps, variance_m2_s2: float):
    """Joseph-form update for a direct velocity measurement (H = [0 I 0 ...], R = w^2 I).

    The same arithmetic as `joseph_update` for that H and R, written with the block structure
    (and a closed-form 3x3 inverse) so one update costs a few small products. P must be
    symmetric: its velocity columns are read as the transpose of its (contiguous) velocity rows,
    and the gain is handled as K^T (3 x n). Returns (dx, P_posterior, nis).
    """
    (a, b, c), (d, e, f), (g, h, i) = p[3:6, 3:6].tolist()
    a += variance_m2_s2
    e += variance_m2_s2
    i += variance_m2_s2
    # S = H P H^T + R and S^-1 by the adjugate (S is symmetric positive definite: R > 0).
    co_a, co_b, co_c = e * i - f * h, f * g - d * i, d * h - e * g
    inv_det = 1.0 / (a * co_a + b * co_b + c * co_c)
    s00, s01, s02 = co_a * inv_det, (c * h - b * i) * inv_det, (b * f - c * e) * inv_det
    s10, s11, s12 = co_b * inv_det, (a * i - c * g) * inv_det, (c * d - a * f) * inv_det
    s20, s21, s22 = co_c * inv_det, (b * g - a * h) * inv_det, (a * e - b * d) * inv_det
    p_rows = p[3:6]  # H P = (P H^T)^T
    k_t = _dot(_array(((s00, s01, s02), (s10, s11, s12), (s20, s21, s22))), p_rows)
    dx = _dot(innovation_mps, k_t)
    # Joseph form (I - KH) P (I - KH)^T + K R K^T, regrouped with M = (I - KH) P:
    #   M = P - K (H P);   result = M - N K^T,  N = M H^T - K R,  N^T = H P - S K^T
    # (N vanishes in exact arithmetic; keeping it keeps the Joseph form's tolerance to K).
    m = p - _dot(k_t.T, p_rows)
    n_t = p_rows - _dot(_array(((a, b, c), (d, e, f), (g, h, i))), k_t)
    p_new = m - _dot(n_t.T, k_t)
    p_new += p_new.T
    p_new *= 0.5
    y0, y1, y2 = innovation_mps
    nis = (y0 * (s00 * y0 + s01 * y1 + s02 * y2) + y1 * (s10 * y0 + s11 * y1 + s12 * y2)
           + y2 * (s20 * y0 + s21 * y1 + s22 * y2))
    return dx, p_new, nis


_IDENTITIES = {}


def _identity(n: int) -> np.ndarray:
    eye = _IDENTITIES.get(n)
    if eye is None:
        eye = _IDENTITIES[n] = np.eye(n)
    return eye.copy()
