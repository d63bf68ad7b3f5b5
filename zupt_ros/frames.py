"""NED <-> ENU at the ROS boundary: the one place the node converts frames (numpy only).

The numerical core works in NED (x north, y east, z down); ROS topics are ENU (REP-103: x east,
y north, z up). Both are right-handed, so the change of frame is the proper rotation

    R = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]     (x_enu = y_ned, y_enu = x_ned, z_enu = -z_ned),

which is its own inverse (R = R^T = R^-1). Vectors map as R v, covariances as R P R^T, and
the sensor attitude C_bn (body -> NED; body = the sensor's own axes, unchanged) as R C_bn
(body -> ENU).

Attitude error: the filter's phi is a small rotation vector in the world frame,
C_true = (I + [phi x]) C_est. Because R is a proper rotation, R [phi x] R^T = [(R phi) x], so
the ENU world-frame rotation vector is R phi and its covariance R P_phi R^T.

ROS covariance layout (`PoseWithCovariance`, `TwistWithCovariance`): 6x6 row-major in the order
(x, y, z, rot x, rot y, rot z), m^2, m*rad, rad^2 (or m/s, rad/s for twists).
"""

from __future__ import annotations

import math

import numpy as np

from .so3 import dcm_to_quaternion, quaternion_to_dcm, skew

#: NED -> ENU (and ENU -> NED) rotation; symmetric, orthogonal, det +1.
R_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
R_ENU_TO_NED = R_NED_TO_ENU.T

# Error-state layout of the navigator's covariance (zupt_ros.kalman / pipeline.NavState).
_ATT = slice(0, 3)
_VEL = slice(3, 6)
_POS = slice(6, 9)


def ned_to_enu_vector(v_ned) -> np.ndarray:
    """(north, east, down) -> (east, north, up); works on (..., 3) arrays (positions m,
    velocities m/s, rotation vectors rad)."""
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned_vector(v_enu) -> np.ndarray:
    """(east, north, up) -> (north, east, down); the inverse of `ned_to_enu_vector`."""
    return ned_to_enu_vector(v_enu)


def ned_to_enu_covariance(p_ned) -> np.ndarray:
    """3x3 covariance of a NED vector -> covariance of the same vector in ENU: R P R^T."""
    p = np.asarray(p_ned, dtype=float)
    return R_NED_TO_ENU @ p @ R_NED_TO_ENU.T


def enu_to_ned_covariance(p_enu) -> np.ndarray:
    """Inverse of `ned_to_enu_covariance`."""
    p = np.asarray(p_enu, dtype=float)
    return R_ENU_TO_NED @ p @ R_ENU_TO_NED.T


def c_bn_to_enu_quaternion_xyzw(c_bn) -> np.ndarray:
    """Sensor attitude C_bn (body -> NED) as the ROS orientation quaternion (x, y, z, w) of the
    body in ENU, i.e. of C_b_enu = R C_bn (w >= 0, unit norm).

    One matrix: R C_bn is C_bn with rows 0 and 1 swapped and row 2 negated, converted with
    Shepperd's method in plain floats (many times faster than the array version for a single
    matrix, which the node calls at every publication)."""
    c = np.asarray(c_bn, dtype=float)
    if c.shape != (3, 3):
        q = dcm_to_quaternion(R_NED_TO_ENU @ c)
        return np.stack([q[..., 1], q[..., 2], q[..., 3], q[..., 0]], axis=-1)
    (a10, a11, a12), (a00, a01, a02), (b20, b21, b22) = c.tolist()
    a20, a21, a22 = -b20, -b21, -b22
    trace = a00 + a11 + a22
    # The largest of 4 w^2, 4 x^2, 4 y^2, 4 z^2 (minus 1) picks the well-conditioned branch.
    cands = (trace, a00, a11, a22)
    k = max(range(4), key=cands.__getitem__)
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        w, x, y, z = 0.25 * s, (a21 - a12) / s, (a02 - a20) / s, (a10 - a01) / s
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + a00 - a11 - a22, 0.0))
        w, x, y, z = (a21 - a12) / s, 0.25 * s, (a01 + a10) / s, (a02 + a20) / s
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 - a00 + a11 - a22, 0.0))
        w, x, y, z = (a02 - a20) / s, (a01 + a10) / s, 0.25 * s, (a12 + a21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 - a00 - a11 + a22, 0.0))
        w, x, y, z = (a10 - a01) / s, (a02 + a20) / s, (a12 + a21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return np.array([x / n, y / n, z / n, w / n])


def enu_quaternion_xyzw_to_c_bn(q_xyzw) -> np.ndarray:
    """Inverse of `c_bn_to_enu_quaternion_xyzw`: ROS (x, y, z, w) in ENU -> C_bn (body -> NED)."""
    x, y, z, w = (float(c) for c in q_xyzw)
    return R_ENU_TO_NED @ quaternion_to_dcm(np.array([w, x, y, z]))


def pose_covariance_enu(covariance) -> np.ndarray:
    """6x6 pose covariance in ROS order (x, y, z, rot x, rot y, rot z), ENU world frame, from the
    navigator's error-state covariance (rows/cols 0:3 attitude error phi in NED, rad; 6:9
    position NED, m), cross terms included. Position m^2, rotation rad^2."""
    c = np.asarray(covariance, dtype=float)
    j = np.zeros((6, c.shape[0]))  # d(ROS pose error) / d(error state)
    j[0:3, _POS] = R_NED_TO_ENU
    j[3:6, _ATT] = R_NED_TO_ENU
    return _symmetric(j @ c @ j.T)


def body_velocity(c_bn, velocity_ned_mps) -> np.ndarray:
    """Velocity in the sensor (body) frame, m/s: v_b = C_bn^T v_ned."""
    return np.asarray(c_bn, dtype=float).T @ np.asarray(velocity_ned_mps, dtype=float)


def twist_covariance_body(covariance, c_bn, velocity_ned_mps,
                          angular_rate_variance_rad2_s2: float) -> np.ndarray:
    """6x6 twist covariance in ROS order, expressed in the sensor (body) frame.

    Linear block: first-order covariance of v_b = C_true^T v_true with C_true = (I + [phi x]) C
    and v_true = v + dv, i.e. dv_b = C^T (dv + [v x] phi), using the filter's velocity,
    attitude and cross covariances. Angular block: the gyro's per-sample white noise variance
    (rad^2/s^2) on each axis, uncorrelated with the rest.
    """
    c = np.asarray(covariance, dtype=float)
    c_bn = np.asarray(c_bn, dtype=float)
    v = np.asarray(velocity_ned_mps, dtype=float)
    j = np.zeros((3, c.shape[0]))
    j[:, _VEL] = c_bn.T
    j[:, _ATT] = c_bn.T @ skew(v)
    out = np.zeros((6, 6))
    out[0:3, 0:3] = j @ c @ j.T
    out[3:6, 3:6] = np.eye(3) * float(angular_rate_variance_rad2_s2)
    return _symmetric(out)


def analytic_horizontal_covariance_enu(sigma_par_m: float, sigma_perp_m: float,
                                       walking_direction_ne) -> np.ndarray:
    """2x2 horizontal covariance (m^2) in ENU (east, north) of the analytic bounds, eqs. (11)
    and (12): variance sigma_par^2 along the walking direction (unit (north, east)) and
    sigma_perp^2 across it, no correlation between the two (yaw-only rotation)."""
    dn, de = (float(c) for c in walking_direction_ne)
    norm = float(np.hypot(dn, de))
    if not norm > 0.0:
        raise ValueError(f"walking direction must be non-zero, got {walking_direction_ne}")
    along_en = np.array([de, dn]) / norm  # (east, north)
    across_en = np.array([dn, -de]) / norm  # to the right of the walking direction
    return (sigma_par_m**2 * np.outer(along_en, along_en)
            + sigma_perp_m**2 * np.outer(across_en, across_en))


def analytic_pose_covariance_enu(pose_covariance_6x6, sigma_par_m: float, sigma_perp_m: float,
                                 walking_direction_ne) -> np.ndarray:
    """The filter's 6x6 ENU pose covariance with its horizontal block replaced by the analytic
    one (`analytic_horizontal_covariance_enu`). The analytic bound says nothing about how x, y
    correlate with z or the attitude, so those cross terms are zero; z and the rotation block are
    the filter's. Block-diagonal of SPD blocks, hence SPD when both sigmas are > 0."""
    out = np.array(pose_covariance_6x6, dtype=float).reshape(6, 6)
    out[0:2, :] = 0.0
    out[:, 0:2] = 0.0
    out[0:2, 0:2] = analytic_horizontal_covariance_enu(sigma_par_m, sigma_perp_m,
                                                       walking_direction_ne)
    return out


def _symmetric(m: np.ndarray) -> np.ndarray:
    return 0.5 * (m + m.T)
