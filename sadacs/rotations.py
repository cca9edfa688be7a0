"""Rotation utilities: skew matrices, quaternions [w, x, y, z], rotation vectors.

Conventions (used throughout sadacs):

* A rotation matrix ``R_ab`` maps components in frame b to components in frame a
  (``v_a = R_ab @ v_b``); its columns are b's axes expressed in a.
* A quaternion ``[w, x, y, z]`` (scalar first, as in the scenario contract) represents the same
  active rotation as ``R_ab``; ``quat_to_matrix`` gives ``R_ab``.
* A rotation vector ``phi`` (rad) is axis times angle; ``exp_so3(phi)`` is the rotation matrix.

Every function is plain numpy on small arrays so that it can also be compiled by numba.
"""
from __future__ import annotations

import numpy as np


def skew(v):
    """(3,) -> (3, 3) cross-product matrix, ``skew(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def quat_to_matrix(q):
    """Unit quaternion [w, x, y, z] -> rotation matrix (3, 3). The quaternion is normalised first."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q / np.sqrt(q @ q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R):
    """Rotation matrix (3, 3) -> unit quaternion [w, x, y, z] with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cand = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(cand))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    if q[0] < 0:
        q = -q
    return q / np.sqrt(q @ q)


def quat_multiply(a, b):
    """Hamilton product a * b of quaternions [w, x, y, z] (rotation a after... i.e. R(a) @ R(b))."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def exp_so3(phi):
    """Rotation vector (3,) rad -> rotation matrix (3, 3) (Rodrigues)."""
    phi = np.asarray(phi, dtype=float)
    th2 = phi @ phi
    K = skew(phi)
    if th2 < 1e-12:
        # series to O(th^4): exact to rounding for |phi| < 1e-6
        return np.eye(3) + K + 0.5 * (K @ K)
    th = np.sqrt(th2)
    return np.eye(3) + (np.sin(th) / th) * K + ((1.0 - np.cos(th)) / th2) * (K @ K)


def log_so3(R):
    """Rotation matrix (3, 3) -> rotation vector (3,) rad with angle in [0, pi]."""
    q = matrix_to_quat(R)
    return quat_to_rotvec(q)


def quat_to_rotvec(q):
    """Unit quaternion [w, x, y, z] -> rotation vector (3,) rad, angle in [0, pi]."""
    q = np.asarray(q, dtype=float)
    if q[0] < 0:
        q = -q
    v = q[1:]
    s = np.sqrt(v @ v)
    if s < 1e-12:
        return 2.0 * v / q[0]
    ang = 2.0 * np.arctan2(s, q[0])
    return v * (ang / s)


def rotvec_to_quat(phi):
    """Rotation vector (3,) rad -> unit quaternion [w, x, y, z]."""
    phi = np.asarray(phi, dtype=float)
    th = np.sqrt(phi @ phi)
    if th < 1e-12:
        q = np.array([1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]])
        return q / np.sqrt(q @ q)
    s = np.sin(0.5 * th) / th
    return np.array([np.cos(0.5 * th), s * phi[0], s * phi[1], s * phi[2]])


def dexpinv_so3(phi, w):
    """Inverse right Jacobian of SO(3) applied to w.

    If ``R(t) = R0 exp(phi(t))`` and the body angular velocity is ``w`` (``R_dot = R skew(w)``) then
    ``phi_dot = dexpinv_so3(phi, w)`` (exact closed form, used by the Munthe-Kaas integrator):
    ``w + phi x w / 2 + (1 - (th/2) cot(th/2)) / th^2 * phi x (phi x w)``.
    """
    th2 = phi @ phi
    c = np.cross(phi, w)
    if th2 < 1e-8:
        coef = 1.0 / 12.0 + th2 / 720.0
    else:
        th = np.sqrt(th2)
        coef = (1.0 - 0.5 * th / np.tan(0.5 * th)) / th2
    return w + 0.5 * c + coef * np.cross(phi, c)
