"""Kalman filter building blocks as pure functions (no state, no ROS).

Two error-state models of a strapdown INS in the navigation frame NED (x north, y east, z down),
state order attitude (rad, `ATT`), velocity (m/s, `VEL`), position (m, `POS`), and with 15
states gyro bias (rad/s, `BG`) and accelerometer bias (m/s^2, `BA`). Sensor model:
w_m = w + b_g + n_g, f_m = f + b_a + n_a; biases are random walks.

``standard`` (the paper, Sec. II, eqs. 1-5): errors are truth minus estimate, the attitude error
phi defined by C_true = (I + [phi x]) C_est:
    phi_dot = -C db_g - C n_g     dv_dot = -[f_n x] phi - C db_a - C n_a     dp_dot = dv

``invariant`` (right-invariant EKF on SE_2(3), Barrau & Bonnabel, IEEE TAC 2017; biases as
in their "imperfect" IEKF): with X = (C, v, p) and eta = X_est X^-1 = exp(xi), xi = (xi_R, xi_v,
xi_p), and zeta = b_est - b,
    xi_R_dot = -C zeta_g + C n_g
    xi_v_dot = [g_n x] xi_R - [v x] C zeta_g - C zeta_a + [v x] C n_g + C n_a
    xi_p_dot = xi_v - [p x] C zeta_g + [p x] C n_g
The nav block of F does not depend on the estimate, and a rotation about gravity (xi_R along g)
is in its null space, so ZUPTs (H = [0 I 0], v measured in NED) can never observe heading,
whatever the estimate. The noise enters through Ad_X (the [v x] C, [p x] C terms). To first
order the errors relate by (`invariant_to_ned`)
    phi = -xi_R,   v - v_est = [v_est x] xi_R - xi_v,   p - p_est = [p_est x] xi_R - xi_p,
    b - b_est = -zeta,
so the standard (NED) covariance is J P J^T with J = [[I 0 0] [-[v x] I 0] [-[p x] 0 I]]
(the overall sign cancels).

`continuous_model` writes both as named blocks (the reference); `discrete_model` discretises to
first order in dt, as the paper's analysis does: Phi = I + F dt, Q = G Qc G^T dt. The filter's
unrolled hot paths (`transition_matrix`, `write_transition_15`, `ekf.ZuptEkf.propagate`) are
tested against them.
"""

from __future__ import annotations

import math

import numpy as np

_dot, _array = np.dot, np.array  # np.dot has less per-call overhead than @ on small arrays

ATT = slice(0, 3)
VEL = slice(3, 6)
POS = slice(6, 9)
BG = slice(9, 12)
BA = slice(12, 15)
NAV = slice(0, 9)
# Columns of the continuous white noise w = (n_g, n_a, n_bg, n_ba) in G and Qc.
NOISE_GYRO = slice(0, 3)
NOISE_ACCEL = slice(3, 6)
NOISE_GYRO_BIAS = slice(6, 9)
NOISE_ACCEL_BIAS = slice(9, 12)
FORMULATIONS = ("invariant", "standard")


def _skew(v) -> np.ndarray:
    """[v x] (3x3) for a 3-sequence."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def continuous_model(n_states: int, formulation: str, c_bn, specific_force_nav_m_s2=(0, 0, 0),
                     velocity_mps=(0, 0, 0), position_m=(0, 0, 0), gravity_m_s2: float = 0.0):
    """The error dynamics x_dot = F x + G w of the module docstring, written block by block.

    c_bn: body-to-NED rotation (3x3); f: estimated specific force in NED (m/s^2, standard
    only); v, p: estimated velocity (m/s) and position (m) in NED (invariant only); g: gravity
    magnitude (m/s^2, invariant only; g_n = (0, 0, g)). Returns F (n, n) and G (n, 6 or 12)
    for w = (n_g, n_a[, n_bg, n_ba]).
    """
    if n_states not in (9, 15):
        raise ValueError("n_states must be 9 or 15")
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    c = np.asarray(c_bn, dtype=float).reshape(3, 3)
    eye = np.eye(3)
    f_mat = np.zeros((n_states, n_states))
    g_mat = np.zeros((n_states, 6 if n_states == 9 else 12))
    if formulation == "standard":
        f_mat[VEL, ATT] = -_skew(specific_force_nav_m_s2)
        f_mat[POS, VEL] = eye
        g_mat[ATT, NOISE_GYRO] = -c
        g_mat[VEL, NOISE_ACCEL] = -c
        if n_states == 15:
            f_mat[ATT, BG] = -c
            f_mat[VEL, BA] = -c
    else:
        skew_v, skew_p = _skew(velocity_mps), _skew(position_m)
        f_mat[VEL, ATT] = _skew((0.0, 0.0, gravity_m_s2))
        f_mat[POS, VEL] = eye
        g_mat[ATT, NOISE_GYRO] = c
        g_mat[VEL, NOISE_GYRO] = skew_v @ c
        g_mat[POS, NOISE_GYRO] = skew_p @ c
        g_mat[VEL, NOISE_ACCEL] = c
        if n_states == 15:
            f_mat[ATT, BG] = -c
            f_mat[VEL, BG] = -skew_v @ c
            f_mat[POS, BG] = -skew_p @ c
            f_mat[VEL, BA] = -c
    if n_states == 15:
        g_mat[BG, NOISE_GYRO_BIAS] = eye
        g_mat[BA, NOISE_ACCEL_BIAS] = eye
    return f_mat, g_mat


def noise_densities(n_states: int, arw_rad_per_sqrt_s: float, vrw_m_s_per_sqrt_s: float,
                    gyro_bias_rw_rad_s_per_sqrt_s: float = 0.0,
                    accel_bias_rw_m_s2_per_sqrt_s: float = 0.0) -> np.ndarray:
    """Qc: the power spectral densities of w = (n_g, n_a[, n_bg, n_ba]) as a diagonal matrix."""
    d = [arw_rad_per_sqrt_s**2] * 3 + [vrw_m_s_per_sqrt_s**2] * 3
    if n_states == 15:
        d += [gyro_bias_rw_rad_s_per_sqrt_s**2] * 3 + [accel_bias_rw_m_s2_per_sqrt_s**2] * 3
    return np.diag(d)


def discrete_model(f_mat: np.ndarray, g_mat: np.ndarray, qc: np.ndarray, dt_s: float):
    """First-order discretisation (paper eqs. 1-5): Phi = I + F dt, Q = G Qc G^T dt."""
    return np.eye(f_mat.shape[0]) + f_mat * dt_s, g_mat @ qc @ g_mat.T * dt_s


def _readout_jacobian(velocity_mps, position_m, n_states: int) -> np.ndarray:
    """J of the module docstring for arrays of v, p (..., 3): shape (..., n, n)."""
    v = np.asarray(velocity_mps, dtype=float)
    p = np.asarray(position_m, dtype=float)
    j = np.broadcast_to(np.eye(n_states), v.shape[:-1] + (n_states, n_states)).copy()
    for rows, x in ((VEL, v), (POS, p)):
        blk = j[..., rows, ATT]
        blk[..., 0, 1], blk[..., 0, 2] = x[..., 2], -x[..., 1]
        blk[..., 1, 0], blk[..., 1, 2] = -x[..., 2], x[..., 0]
        blk[..., 2, 0], blk[..., 2, 1] = x[..., 1], -x[..., 0]
        j[..., rows, ATT] = blk  # -[x x]
    return j


def invariant_to_ned(p_inv: np.ndarray, velocity_mps, position_m) -> np.ndarray:
    """The standard NED error covariance J P J^T of an invariant-error covariance (module
    docstring). Works on stacks: P (..., n, n), v and p (..., 3) in NED (m/s, m)."""
    p_inv = np.asarray(p_inv, dtype=float)
    j = _readout_jacobian(velocity_mps, position_m, p_inv.shape[-1])
    return j @ p_inv @ np.swapaxes(j, -1, -2)


def ned_to_invariant(p_ned: np.ndarray, velocity_mps, position_m) -> np.ndarray:
    """The inverse of `invariant_to_ned`: J^-1 P J^-T, J^-1 = [[I 0 0] [[v x] I 0] [[p x] 0 I]]."""
    p_ned = np.asarray(p_ned, dtype=float)
    j_inv = _readout_jacobian(-np.asarray(velocity_mps, float), -np.asarray(position_m, float),
                              p_ned.shape[-1])
    return j_inv @ p_ned @ np.swapaxes(j_inv, -1, -2)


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
    if not out.flags.c_contiguous:
        raise ValueError("transition_matrix: out must be a C-contiguous array")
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

    For this H the Joseph form (I - KH) P (I - KH)^T + K R K^T with K = P H^T S^-1 is exactly
        P - (HP)^T W (HP),   W = 2 S^-1 - S^-1 S S^-1,
    for whatever S^-1 is used (W = S^-1 only in exact arithmetic; an error d in S^-1 enters W
    only as -d S d, the Joseph form's insensitivity to gain errors). S^-1 comes from the
    closed-form 3x3 adjugate and W's Cholesky factor L gives (HP)^T W (HP) = G^T G, G = L^T HP,
    a product numpy evaluates symmetrically. P is symmetrised first, so the posterior is
    exactly symmetric. Returns (dx, P_posterior, nis); the arithmetic is the same as
    `joseph_update`'s for that H and R, in a few small products.
    """
    ps = p + p.T
    ps *= 0.5
    hp = ps[VEL]  # H P (3 x n, contiguous rows)
    (a, b, c), (_, e, f), (_, _, i) = hp[:, VEL].tolist()
    a += variance_m2_s2
    e += variance_m2_s2
    i += variance_m2_s2
    # S = [[a b c] [b e f] [c f i]]; S^-1 (symmetric) by the adjugate, S being positive definite
    co_a, co_b, co_c = e * i - f * f, f * c - b * i, b * f - e * c
    inv_det = 1.0 / (a * co_a + b * co_b + c * co_c)
    s00, s01, s02 = co_a * inv_det, co_b * inv_det, co_c * inv_det
    s11, s12, s22 = (a * i - c * c) * inv_det, (c * b - a * f) * inv_det, (a * e - b * b) * inv_det
    # T = S S^-1 (the identity up to rounding), then W = 2 S^-1 - S^-1 T (upper triangle)
    t00, t01, t02 = a * s00 + b * s01 + c * s02, a * s01 + b * s11 + c * s12, (
        a * s02 + b * s12 + c * s22)
    t10, t11, t12 = b * s00 + e * s01 + f * s02, b * s01 + e * s11 + f * s12, (
        b * s02 + e * s12 + f * s22)
    t20, t21, t22 = c * s00 + f * s01 + i * s02, c * s01 + f * s11 + i * s12, (
        c * s02 + f * s12 + i * s22)
    w00 = 2.0 * s00 - (s00 * t00 + s01 * t10 + s02 * t20)
    w01 = 2.0 * s01 - (s00 * t01 + s01 * t11 + s02 * t21)
    w02 = 2.0 * s02 - (s00 * t02 + s01 * t12 + s02 * t22)
    w11 = 2.0 * s11 - (s01 * t01 + s11 * t11 + s12 * t21)
    w12 = 2.0 * s12 - (s01 * t02 + s11 * t12 + s12 * t22)
    w22 = 2.0 * s22 - (s02 * t02 + s12 * t12 + s22 * t22)
    # W = L L^T. A non-positive pivot means S is not numerically positive definite (only after
    # the covariance has degenerated): then the general Joseph update does the work.
    if not w00 > 0.0:
        return _velocity_update_general(ps, innovation_mps, variance_m2_s2)
    l00 = math.sqrt(w00)
    l10, l20 = w01 / l00, w02 / l00
    d11 = w11 - l10 * l10
    if not d11 > 0.0:
        return _velocity_update_general(ps, innovation_mps, variance_m2_s2)
    l11 = math.sqrt(d11)
    l21 = (w12 - l20 * l10) / l11
    d22 = w22 - l20 * l20 - l21 * l21
    if not d22 > 0.0:
        return _velocity_update_general(ps, innovation_mps, variance_m2_s2)
    l22 = math.sqrt(d22)
    y0, y1, y2 = innovation_mps
    u0 = s00 * y0 + s01 * y1 + s02 * y2  # u = S^-1 y, so dx = K y = (HP)^T u
    u1 = s01 * y0 + s11 * y1 + s12 * y2
    u2 = s02 * y0 + s12 * y1 + s22 * y2
    g_dx = _dot(_array(((l00, l10, l20), (0.0, l11, l21), (0.0, 0.0, l22), (u0, u1, u2))), hp)
    g = g_dx[:3]
    ps -= _dot(g.T, g)
    return g_dx[3], ps, y0 * u0 + y1 * u1 + y2 * u2


def _velocity_update_general(p, innovation_mps, variance_m2_s2):
    """`velocity_update` by the general `joseph_update` (a degenerate S)."""
    h = np.zeros((3, p.shape[0]))
    h[:, VEL] = np.eye(3)
    return joseph_update(p, h, np.eye(3) * variance_m2_s2, np.asarray(innovation_mps, float))
