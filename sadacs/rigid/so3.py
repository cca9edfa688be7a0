"""Allocation-free SO(3) helpers for the numba kernels, shared by the integrator and the channel
recovery of the compiled loop (all tested equal to the numpy versions of :mod:`sadacs.rotations`):

* ``_exp_so3_into``, ``_dexpinv_into``: the closed forms of ``exp_so3`` / ``dexpinv_so3``;
* ``_quat_to_R``: the root quaternion of a state vector ``q`` (at ``q[3:7]``) to a matrix;
* ``quat_of(R, out)``: rotation matrix -> quaternion [w, x, y, z], w >= 0 (Shepperd), as
  ``matrix_to_quat``; ``rotvec_of_composition(R, phi, out)``: the rotation vector of
  ``R @ exp_so3(phi)``, as ``log_so3(R @ exp_so3(phi))``."""
from __future__ import annotations

import math

import numba as nb

_JIT = dict(cache=True, error_model="numpy", fastmath={"contract"})   # as kernels._JIT


@nb.njit(**_JIT)
def _exp_so3_into(px, py, pz, E):
    """E = rotations.exp_so3([px, py, pz]) (same formula, same small-angle branch)."""
    th2 = px * px + py * py + pz * pz
    if th2 < 1e-12:
        a = 1.0
        b = 0.5
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    # I + a K + b K K,  K K = p p^T - th2 I
    E[0, 0] = 1.0 + b * (px * px - th2)
    E[1, 1] = 1.0 + b * (py * py - th2)
    E[2, 2] = 1.0 + b * (pz * pz - th2)
    E[0, 1] = -a * pz + b * px * py
    E[1, 0] = a * pz + b * px * py
    E[0, 2] = a * py + b * px * pz
    E[2, 0] = -a * py + b * px * pz
    E[1, 2] = -a * px + b * py * pz
    E[2, 1] = a * px + b * py * pz


@nb.njit(**_JIT)
def _dexpinv_into(px, py, pz, wx, wy, wz, out, o):
    """out[o:o+3] = rotations.dexpinv_so3([px,py,pz], [wx,wy,wz])."""
    th2 = px * px + py * py + pz * pz
    cx = py * wz - pz * wy
    cy = pz * wx - px * wz
    cz = px * wy - py * wx
    if th2 < 1e-8:
        coef = 1.0 / 12.0 + th2 / 720.0
    else:
        th = math.sqrt(th2)
        coef = (1.0 - 0.5 * th / math.tan(0.5 * th)) / th2
    out[o] = wx + 0.5 * cx + coef * (py * cz - pz * cy)
    out[o + 1] = wy + 0.5 * cy + coef * (pz * cx - px * cz)
    out[o + 2] = wz + 0.5 * cz + coef * (px * cy - py * cx)


@nb.njit(**_JIT)
def _quat_to_R(q, R):
    w0 = q[3]
    x = q[4]
    y = q[5]
    z = q[6]
    n2 = w0 * w0 + x * x + y * y + z * z
    s = 2.0 / n2
    R[0, 0] = 1 - s * (y * y + z * z)
    R[0, 1] = s * (x * y - w0 * z)
    R[0, 2] = s * (x * z + w0 * y)
    R[1, 0] = s * (x * y + w0 * z)
    R[1, 1] = 1 - s * (x * x + z * z)
    R[1, 2] = s * (y * z - w0 * x)
    R[2, 0] = s * (x * z - w0 * y)
    R[2, 1] = s * (y * z + w0 * x)
    R[2, 2] = 1 - s * (x * x + y * y)


@nb.njit(**_JIT)
def _quat_of_s(R):
    """The unit quaternion (w, x, y, z), w >= 0, of rotation matrix R (Shepperd), as scalars."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    k = 0
    best = tr
    for i in range(3):
        if R[i, i] > best:
            best = R[i, i]
            k = i + 1
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


@nb.njit(**_JIT)
def quat_of(R, out):
    out[0], out[1], out[2], out[3] = _quat_of_s(R)


@nb.njit(**_JIT)
def _quat_mul(aw, ax, ay, az, bw, bx, by, bz):
    """The Hamilton product a * b of quaternions [w, x, y, z] (as scalars, allocation-free)."""
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@nb.njit(**_JIT)
def rotvec_of_composition(R, phi, out):
    aw, ax, ay, az = _quat_of_s(R)
    # quaternion of exp(phi)
    th = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if th < 1e-12:
        bw, bx, by, bz = 1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]
        nb_ = math.sqrt(bw * bw + bx * bx + by * by + bz * bz)
        bw, bx, by, bz = bw / nb_, bx / nb_, by / nb_, bz / nb_
    else:
        s = math.sin(0.5 * th) / th
        bw, bx, by, bz = math.cos(0.5 * th), s * phi[0], s * phi[1], s * phi[2]
    w, x, y, z = _quat_mul(aw, ax, ay, az, bw, bx, by, bz)
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    v = math.sqrt(x * x + y * y + z * z)
    if v < 1e-12:
        out[0] = 2.0 * x / w
        out[1] = 2.0 * y / w
        out[2] = 2.0 * z / w
        return
    ang = 2.0 * math.atan2(v, w)
    out[0] = x * ang / v
    out[1] = y * ang / v
    out[2] = z * ang / v
