"""Rotations: skew matrices, the SO(3) exponential map, Euler angles, quaternions.

Conventions: a direction cosine matrix ``C_bn`` maps body-frame vectors into the navigation frame
(``v_n = C_bn @ v_b``). Euler angles are roll, pitch, yaw (rad) in the aerospace Z-Y-X sequence,
``C_bn = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. Quaternions are (w, x, y, z) unless a name
says ``xyzw``.
"""

from __future__ import annotations

import math

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """3x3 matrix [v x] such that skew(v) @ u == cross(v, u)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def exp_so3(rotation_vector_rad) -> np.ndarray:
    """Exact exponential map (Rodrigues) of a rotation vector (rad) to a rotation matrix."""
    x, y, z = float(rotation_vector_rad[0]), float(rotation_vector_rad[1]), float(
        rotation_vector_rad[2])
    angle_sq = x * x + y * y + z * z
    if angle_sq < 1e-12:
        # Taylor series to second order; exact to double precision for |angle| < 1e-6.
        a = 1.0 - angle_sq / 6.0
        b = 0.5 - angle_sq / 24.0
    else:
        angle = math.sqrt(angle_sq)
        a = math.sin(angle) / angle
        b = (1.0 - math.cos(angle)) / angle_sq
    return np.array([
        [1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y],
        [b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x],
        [b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)],
    ])


def euler_to_dcm(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """C_bn from Z-Y-X Euler angles (rad)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def dcm_to_euler(c_bn: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles (roll, pitch, yaw) in rad from C_bn (arrays of shape (..., 3, 3) too)."""
    c = np.asarray(c_bn)
    roll = np.arctan2(c[..., 2, 1], c[..., 2, 2])
    pitch = -np.arcsin(np.clip(c[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(c[..., 1, 0], c[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def dcm_to_quaternion(c_bn: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, from rotation matrices of shape (..., 3, 3).

    Vectorised Shepperd method: each matrix uses the largest of the four squared components.
    """
    c = np.asarray(c_bn, dtype=float)
    m = c.reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([1.0 + tr, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22,
                     1.0 - m00 - m11 + m22], axis=1)
    pick = np.argmax(cand, axis=1)
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(m.shape[0]), pick], 1e-300))
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s01, s02, s12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    q = np.empty((m.shape[0], 4))
    rows = [
        (0.25 * s, d21 / s, d02 / s, d10 / s),
        (d21 / s, 0.25 * s, s01 / s, s02 / s),
        (d02 / s, s01 / s, 0.25 * s, s12 / s),
        (d10 / s, s02 / s, s12 / s, 0.25 * s),
    ]
    for case, comps in enumerate(rows):
        sel = pick == case
        for j in range(4):
            q[sel, j] = comps[j][sel]
    q[q[:, 0] < 0] *= -1.0
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(c.shape[:-2] + (4,))


def quaternion_to_dcm(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from quaternions (..., 4) in (w, x, y, z) order."""
    q = np.asarray(q_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    c = np.empty(q.shape[:-1] + (3, 3))
    c[..., 0, 0] = 1 - 2 * (y * y + z * z)
    c[..., 0, 1] = 2 * (x * y - w * z)
    c[..., 0, 2] = 2 * (x * z + w * y)
    c[..., 1, 0] = 2 * (x * y + w * z)
    c[..., 1, 1] = 1 - 2 * (x * x + z * z)
    c[..., 1, 2] = 2 * (y * z - w * x)
    c[..., 2, 0] = 2 * (x * z - w * y)
    c[..., 2, 1] = 2 * (y * z + w * x)
    c[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return c


def orthonormalize(c: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (polar decomposition via SVD)."""
    u, _, vt = np.linalg.svd(c)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1.0
        r = u @ vt
    return r
